"""``ilc-opt compare``: every update law on the paper's Hummingbird bench.

Same bench, PID and references as ``ilc-opt paper`` (see
:mod:`ilc_opt.studies.hummingbird_setup` for every documented choice). Writes a table, a
convergence figure with all laws and ``results.json`` in the schema of
``ilc-opt paper``: ``rotor_slew_limit`` (rad/s per sample, of the
constrained laws) and, per law and trial, ``commanded_rotor_speed_max``,
``commanded_rotor_speed_min`` (rad/s, the speeds the torque command asks for,
before the rotors clip them, over all rotors and samples),
``applied_rotor_speed_max`` and ``_min`` (what the clipped rotors gave),
``commanded_rotor_slew_max`` (the largest ``|ΔΩ|`` between consecutive samples
of the commanded speeds) and ``saturated_samples``. For the
constrained laws it prints and records the limit claims of
:func:`~ilc_opt.studies.hummingbird_setup.limit_claims`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ilc_opt.cli import Command, add_quiet
from ilc_opt.laws import LAWS

from .hummingbird_setup import CONSTRAINED_LAWS, StudyResult, run_laws
from .report import (
    diverged_at,
    limit_report,
    results_dict,
    table,
    write_results,
)

__all__ = ["COMMAND", "experiment_counts", "run_compare"]


def run_compare(
    trajectory: str = "sine",
    trials: int = 10,
    laws: tuple[str, ...] = tuple(LAWS),
    *,
    progress: bool = False,
) -> StudyResult:
    """Run ``laws`` for ``trials`` trials on ``trajectory`` (``"sine"`` or ``"step"``)."""
    return run_laws(laws, trials, trajectories=(trajectory,), progress=progress)


def p_type_note(result: StudyResult) -> list[str]:
    """Why a diverging P-type row stays in the table."""
    lines = []
    for traj, laws in result.laws.items():
        hist = laws.get("p_type")
        if hist is not None and diverged_at(hist) is not None:
            lines.append(
                f"{traj}: p_type, the model-free baseline, diverges on this bench (see its row); "
                f"it stays in the comparison on purpose, as what the model-based laws improve "
                f"on (leave it out with --laws)"
            )
    return lines


def experiment_counts(result: StudyResult) -> str:
    """One line per trajectory: the experiments each law ran on the bench, probes included."""
    lines = []
    for traj, laws in result.laws.items():
        counts = [
            f"{name} {h.experiments}"
            + (
                f" ({h.trials} trials + {h.experiments - h.trials} probes)"
                if h.experiments > h.trials
                else ""
            )
            for name, h in laws.items()
        ]
        lines.append(f"Trajectory {traj}: experiments on the bench: " + ", ".join(counts))
    return "\n".join(lines)


def write_outputs(result: StudyResult, out: Path, args=None) -> list[Path]:
    """``results.json`` (with the provenance of ``args``) and the convergence figure."""
    from .figures import write_convergence

    written = [write_results(out, results_dict(result), args=args)]
    for traj in result.laws:
        written.append(write_convergence(result, traj, out / f"convergence_{traj}.png"))
    return written


def _add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--trajectory", choices=("sine", "step"), default="sine")
    parser.add_argument("--trials", type=int, default=10, help="trials per law (default 10)")
    parser.add_argument(
        "--laws",
        nargs="+",
        choices=list(LAWS),
        default=list(LAWS),
        metavar="LAW",
        help=f"laws to run (default all: {' '.join(LAWS)})",
    )
    parser.add_argument("--out", type=Path, default=Path("out/compare"), help="output folder")
    add_quiet(parser)


def _run(args: argparse.Namespace) -> int:
    result = run_compare(args.trajectory, args.trials, tuple(args.laws), progress=not args.quiet)
    print(table(result, trials=range(1, args.trials + 1)))
    for line in p_type_note(result):
        print(line)
    print(experiment_counts(result))
    constrained = [law for law in CONSTRAINED_LAWS if law in args.laws]
    if constrained:
        print("\n".join(limit_report(result, args.trajectory, constrained)))
    for path in write_outputs(result, args.out, args):
        print(f"wrote {path}")
    return 0


COMMAND = Command(
    help="compare every update law on the Hummingbird bench of the paper study",
    add_arguments=_add_arguments,
    run=_run,
)

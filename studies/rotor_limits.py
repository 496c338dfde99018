"""``ilc-opt rotor-limits``: what rotor saturation does to learning, and what the QP laws do.

On the paper's step (Trajectory II, 0 → 10° on roll and pitch), aggressive
learning asks the rotors for more than they can give. The study runs two
unconstrained laws (gradient, norm-optimal) and two constrained ones
(norm-optimal as a QP, projected gradient) that bound the *predicted*
commanded rotor speeds of the next trial to ``[Ω_min, Ω_max]`` (optionally
with a margin) through the corrected eq 14, and reports per trial: the error
norm, the samples where the rotors clipped the command, and how far the
commanded speeds went past a limit (negative: the closest they came).

The bench and every value are those of :mod:`ilc_opt.studies.bench`; the
reference is not shaped to make any law look good.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from ilc_opt.cli import Command
from ilc_opt.models.hummingbird import HummingbirdParams

from .bench import (
    PaperSetup,
    StudyResult,
    commanded_rotor_speeds,
    results_dict,
    run_laws,
    saturated_samples,
    write_results,
)

__all__ = ["COMMAND", "CONSTRAINED", "UNCONSTRAINED", "claims", "limit_excess", "run_rotor_limits"]

UNCONSTRAINED = ("gradient", "norm_optimal")
CONSTRAINED = ("constrained_norm_optimal", "projected_gradient")


def run_rotor_limits(
    trials: int = 12, margin: float = 0.0, trajectory: str = "step"
) -> StudyResult:
    """Run the four laws on ``trajectory`` with the rotor limits tightened by ``margin``."""
    setup = replace(PaperSetup(), rotor_margin=margin)
    return run_laws(UNCONSTRAINED + CONSTRAINED, trials, setup, (trajectory,))


def limit_excess(history, params: HummingbirdParams | None = None) -> np.ndarray:
    """Per trial, the largest amount (rad/s) by which a commanded rotor speed passed a
    limit; negative when every command stayed inside, by that much."""
    params = HummingbirdParams() if params is None else params
    w = commanded_rotor_speeds(history)
    return np.maximum(w.max(axis=(1, 2)) - params.omega_max, params.omega_min - w.min(axis=(1, 2)))


def claims(result: StudyResult) -> dict[str, bool]:
    """What the issue expects, checked as measured (no law is tuned to pass).

    ``<law>.saturates``: some trial clipped the rotors; ``<law>.within_limits``:
    no trial's command passed a limit; ``<law>.monotone``: the total error norm
    never grew; ``<law>.below_pid``: the last trial is below the PID alone.
    """
    out = {}
    (traj,) = result.laws
    pid = result.pid[traj].error_norms[0]
    for law, hist in result.laws[traj].items():
        out[f"{law}.saturates"] = bool(saturated_samples(hist).max() > 0)
        out[f"{law}.within_limits"] = bool(np.all(limit_excess(hist) <= 1e-6))
        out[f"{law}.monotone"] = bool(np.all(np.diff(hist.error_norms) <= 0))
        out[f"{law}.below_pid"] = bool(hist.error_norms[-1] < pid)
    return out


def report(result: StudyResult) -> str:
    """A per-trial table of error norm, clipped samples and limit excess for each law."""
    (traj,) = result.laws
    lines = [
        f"Trajectory {traj}; PID alone: ‖e‖₂ = {result.pid[traj].error_norms[0]:.4f}",
        "  per trial: ‖e‖₂ / samples clipped / commanded rotor speed past a limit (rad/s)",
    ]
    for law, hist in result.laws[traj].items():
        lines.append(f"  {law}")
        for k, (e, s, x) in enumerate(
            zip(hist.error_norms, saturated_samples(hist), limit_excess(hist), strict=True), 1
        ):
            lines.append(f"    trial {k:>3}: {e:9.4f} {s:5d} {x:10.1f}")
    verdict = claims(result)
    lines.append("claims: " + ", ".join(f"{k}={'yes' if v else 'no'}" for k, v in verdict.items()))
    return "\n".join(lines)


def _add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--trials", type=int, default=12, help="trials per law (default 12)")
    parser.add_argument(
        "--margin",
        type=float,
        default=0.0,
        help="fraction of the rotor speed range kept free at each end (default 0)",
    )
    parser.add_argument("--trajectory", choices=("sine", "step"), default="step")
    parser.add_argument("--out", type=Path, default=Path("out/rotor_limits"), help="output folder")


def _run(args: argparse.Namespace) -> int:
    from .figures import write_figures

    result = run_rotor_limits(args.trials, args.margin, args.trajectory)
    print(report(result))
    args.out.mkdir(parents=True, exist_ok=True)
    doc = results_dict(result)
    (traj,) = result.laws
    for law, hist in result.laws[traj].items():
        doc["trajectories"][traj]["laws"][law]["limit_excess"] = limit_excess(hist).tolist()
    doc["claims"] = claims(result)
    path = write_results(args.out, doc)
    for p in [path, *write_figures(result, args.out)]:
        print(f"wrote {p}")
    return 0


COMMAND = Command(
    help="rotor saturation against the rotor-limited QP laws on the paper's step",
    add_arguments=_add_arguments,
    run=_run,
)

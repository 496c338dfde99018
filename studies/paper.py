"""The paper's study (Section IV): PID alone against gradient ILC on top of it.

The bench and every documented choice are in :mod:`ilc_opt.studies.hummingbird_setup`.
The paper's two laws (gradient ILC with a fixed gain and with the optimal
gain of eq 34) are run with norm-optimal ILC and its rotor-limited QP variant
as extra rows. The paper's claims are checked on the trajectory it states each for
(:mod:`ilc_opt.studies.claims`), its own figure printed beside ours.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ilc_opt.cli import Command, add_quiet

from .claims import claim_lines
from .hummingbird_setup import PaperSetup, StudyResult, run_laws
from .report import (
    check_claims,
    clipping_line,
    limit_report,
    results_dict,
    table,
    write_results,
)

__all__ = [
    "COMMAND",
    "PAPER_LAWS",
    "PaperSetup",
    "StudyResult",
    "check_claims",
    "results_dict",
    "run_study",
    "table",
]

#: The paper's laws, whose claims the study checks.
PAPER_LAWS = ("gradient", "optimal_gain")
#: Extra rows beside them.
EXTRA_LAWS = ("norm_optimal", "constrained_norm_optimal")


def run_study(
    trials: int = 16, setup: PaperSetup | None = None, *, progress: bool = False
) -> StudyResult:
    """Run the PID alone, the paper's laws and the extra rows on both trajectories
    (``progress``: bars on stderr, on a terminal only)."""
    return run_laws(PAPER_LAWS + EXTRA_LAWS, trials, setup, progress=progress)


def write_outputs(result: StudyResult, out: Path, args=None) -> list[Path]:
    """Write ``results.json`` (with the provenance of ``args``), the histories and the
    figures under ``out``."""
    from .figures import write_figures

    doc = results_dict(result, laws_for_claims=PAPER_LAWS)
    written = [write_results(out, doc, args=args)]
    for traj, laws in result.laws.items():
        for law, hist in laws.items():
            written.append(hist.save(out / f"history_{traj}_{law}.npz"))
    written += write_figures(result, out)
    return written


def report(result: StudyResult) -> str:
    """The table and, per trajectory, the paper's claims for it beside ours, with a verdict."""
    lines = [table(result)]
    for traj in result.laws:
        lines += claim_lines(result, traj)
        lines.append("  " + clipping_line(result, traj))
        bounded = [law for law in ("constrained_norm_optimal",) if law in result.laws[traj]]
        lines += ["  " + line for line in limit_report(result, traj, bounded)]
    return "\n".join(lines)


def _add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("out/paper"), help="output folder")
    parser.add_argument("--trials", type=int, default=16, help="trials per law (default 16)")
    add_quiet(parser)


def _run(args: argparse.Namespace) -> int:
    result = run_study(trials=args.trials, progress=not args.quiet)
    print(report(result))
    for path in write_outputs(result, args.out, args):
        print(f"wrote {path}")
    return 0


COMMAND = Command(
    help="reproduce the paper's study (PID vs gradient ILC on the Hummingbird bench)",
    add_arguments=_add_arguments,
    run=_run,
)

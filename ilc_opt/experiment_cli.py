"""``ilc-opt init``, ``step``, ``status`` and ``export``: ILC on a real bench, trial by trial.

::

    ilc-opt init EXP --config experiment.toml  # checks it, writes EXP/inputs/trial_0001.csv
    # run trial 1 on the bench with that input, log its outputs to measured.csv
    ilc-opt step EXP measured.csv              # records trial 1, writes inputs/trial_0002.csv
    ilc-opt status EXP                         # trial table and EXP/convergence.png
    ilc-opt export EXP --out history.npz       # the whole history as one History file

Every refusal (a bad log, a repeated log, a failing law, a bad config) is one
line on stderr with exit code 2, and changes nothing in the store but the
record of a failed law (see :mod:`ilc_opt.experiment`).

With a ``[guard]`` table, ``step`` prints one line when a trial diverged. With
``action = "stop"`` that step records the trial, writes no next input and
exits with code 3 (:data:`STOPPED`): the log is recorded, but there is nothing
left to run; later steps are refused (exit 2).
"""

from __future__ import annotations

import argparse
import contextlib
import io
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from .cli import Command
from .errors import ExperimentError
from .store import input_file

__all__ = ["EXPORT", "INIT", "STATUS", "STEP", "STOPPED", "status_table"]

#: Exit code of ``ilc-opt step`` when the divergence guard stopped the experiment.
STOPPED = 3


@contextlib.contextmanager
def _one_line_os_errors(path: Path) -> Iterator[None]:
    """A file that cannot be written is a one-line error (exit code 2), not a traceback."""
    try:
        yield
    except OSError as exc:
        from ._imports import one_line

        raise ExperimentError(f"{path}: cannot write it ({one_line(exc)})") from exc


def _norm(value: float | None) -> str:
    return "-" if value is None or not np.isfinite(value) else f"{value:.4e}"


# -- init ---------------------------------------------------------------------------
def _init_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("experiment", type=Path, metavar="EXP", help="the new experiment folder")
    parser.add_argument(
        "--config", type=Path, required=True, metavar="TOML", help="the experiment's TOML file"
    )


def _init(args: argparse.Namespace) -> int:
    from .experiment import Experiment

    exp = Experiment.create(args.experiment, args.config)
    print(
        f"created {exp.path}: law {exp.law}, {len(exp.output_names)} outputs "
        f"({', '.join(exp.output_names)}) × {exp.samples} samples, dt = {exp.dt:g} s"
    )
    print(f"run trial 1 with {exp.next_input}, then `ilc-opt step {exp.path} MEASURED.csv`")
    return 0


# -- step ---------------------------------------------------------------------------
def _step_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("experiment", type=Path, metavar="EXP", help="the experiment folder")
    parser.add_argument(
        "measured", type=Path, metavar="MEASURED.csv", help="the outputs logged in the last trial"
    )
    parser.add_argument(
        "--force", action="store_true", help="record a log identical to one recorded before"
    )
    parser.description = (
        "Record the log of the latest trial and write the next input. With a [guard] table "
        "in the TOML file, a trial whose error norm exceeds factor × the best so far is "
        "divergent: with action = 'fallback' the next input is computed from the best trial "
        "with the step scale multiplied by shrink; with action = 'stop' the trial is recorded, "
        "no next input is written, the exit code is 3, and later steps are refused (start a "
        "new experiment, e.g. with u0 = the best trial's input). Refusals exit with code 2."
    )


def _step(args: argparse.Namespace) -> int:
    from .experiment import Experiment

    exp = Experiment(args.experiment)
    result = exp.step(args.measured, force=args.force)
    norms, k = result.error_norms, result.trial
    line = f"trial {k} recorded: ‖e‖ = {norms[-1]:.4e}"
    if k > 1:
        line += f", ×{norms[-1] / norms[-2]:.3g} of trial {k - 1}"
        line += f", ×{norms[-1] / norms[0]:.3g} of trial 1" if k > 2 else ""
        best = int(np.argmin(norms)) + 1
        line += ", best so far" if best == k else f", trial {best} is best"
    print(line)
    shown = range(max(1, k - 9), k + 1)
    print("  ‖e‖ by trial: " + "  ".join(f"{j}: {norms[j - 1]:.4e}" for j in shown))
    event = result.guard_event
    if event is not None:
        print(_guard_line(event))
    if result.stopped:
        print(
            f"stopped: no next input written; `ilc-opt step` refuses from now on (start a new "
            f"experiment, e.g. with u0 = {exp.path / input_file(event['best_trial'])})"
        )
        return STOPPED
    predicted = result.predicted_error_norm
    print(
        f"next input (trial {k + 1}): {result.next_input}"
        + ("" if predicted is None else f"; {exp.law} predicts ‖e‖ = {predicted:.4e} on its model")
    )
    return 0


def _guard_line(event: dict) -> str:
    """One line on a divergence the guard acted on (an entry of ``state.json``'s guard events)."""
    line = (
        f"trial {event['trial']} diverged: ‖e‖ = {event['error_norm']:.4e} > "
        f"{event['factor']:g} × best {event['best_error_norm']:.4e} (trial {event['best_trial']})"
    )
    if event["action"] == "stop":
        return line + "; the guard stops the experiment"
    return (
        line + f"; next input from trial {event['best_trial']} with step scale {event['scale']:g}"
    )


# -- status -------------------------------------------------------------------------
def status_table(exp) -> str:
    """The trial table of ``ilc-opt status`` for an :class:`~ilc_opt.experiment.Experiment`.

    Parameters
    ----------
    exp : Experiment
        The opened experiment.

    Returns
    -------
    str
        A header line, one row per trial (total and per-channel ``‖e‖``, its
        ratio to the previous trial, the ``‖e‖`` the law predicted for it,
        the law's step and status), the divergence guard and its events, the
        next input (or that the guard stopped the experiment) and the errors
        recorded.
    """
    lines = [
        f"{exp.path}: law {exp.law}, {len(exp.output_names)} outputs × {exp.samples} samples, "
        f"dt = {exp.dt:g} s, relative degree {exp.relative_degree}, {exp.trials} trials"
    ]
    names = exp.output_names
    head = f"{'trial':>5} {'‖e‖':>11} {'×prev':>7}" + "".join(f" {n[:11]:>11}" for n in names)
    lines.append(head + f" {'predicted':>11} {'step':>11}  status")
    logs, updates = exp.logs, exp.updates
    for i, (log, update) in enumerate(zip(logs, updates, strict=True)):
        ratio = "-" if i == 0 else f"{log['error_norm'] / logs[i - 1]['error_norm']:.3g}"
        predicted = None if i == 0 else updates[i - 1]["predicted_error_norm"]
        row = f"{log['trial']:>5} {_norm(log['error_norm']):>11} {ratio:>7}"
        row += "".join(f" {_norm(v):>11}" for v in log["channel_error_norms"])
        row += f" {_norm(predicted):>11} {_norm(update['step']):>11}  {update['status']}"
        lines.append(row)
    guard = exp.config.guard
    if guard is not None:
        events = exp.guard_events
        lines.append(
            f"divergence guard: factor {guard['factor']:g}, shrink {guard['shrink']:g}, action "
            f"{guard['action']}; step scale {exp.step_scale:g}; {len(events)} events"
        )
        lines += [f"  {_guard_line(event)}" for event in events]
    if exp.stopped is not None:
        lines.append(f"stopped by the divergence guard at trial {exp.stopped['trial']}: no input")
    else:
        lines.append(f"next input (trial {exp.trials + 1}, not yet recorded): {exp.next_input}")
    errors = exp.errors
    if errors:
        last = errors[-1]
        lines.append(
            f"failed steps recorded: {len(errors)}; last: trial {last['trial']}, "
            f"{last['type']}: {last['message']}"
        )
    return "\n".join(lines)


def _status_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("experiment", type=Path, metavar="EXP", help="the experiment folder")
    parser.add_argument(
        "--figure",
        type=Path,
        default=None,
        help="where to write the convergence figure (default EXP/convergence.png)",
    )


def _status(args: argparse.Namespace) -> int:
    from ._atomic import write_atomic
    from .experiment import Experiment

    exp = Experiment(args.experiment)
    print(status_table(exp))
    if exp.trials == 0:
        return 0
    from .plotting import _pyplot

    plt = _pyplot()
    ax = exp.history().plot_convergence(channels=len(exp.output_names) > 1)
    ax.set_title(f"{exp.path.name}: {exp.law}")
    ax.xaxis.get_major_locator().set_params(integer=True)
    buffer = io.BytesIO()
    ax.figure.savefig(buffer, format="png", dpi=120)
    plt.close(ax.figure)
    figure = args.figure or exp.path / "convergence.png"
    with _one_line_os_errors(figure):
        figure.parent.mkdir(parents=True, exist_ok=True)
        print(f"wrote {write_atomic(figure, buffer.getvalue())}")
    return 0


# -- export -------------------------------------------------------------------------
def _export_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("experiment", type=Path, metavar="EXP", help="the experiment folder")
    parser.add_argument(
        "--out", type=Path, default=None, help="the History file (default EXP/history.npz)"
    )


def _export(args: argparse.Namespace) -> int:
    from .experiment import Experiment

    exp = Experiment(args.experiment)
    out = args.out or exp.path / "history.npz"
    with _one_line_os_errors(out):
        path = exp.history().save(out)
    print(f"wrote {path}: {exp.trials} trials (load it with ilc_opt.History.load)")
    return 0


INIT = Command(
    help="create a bench experiment from a TOML file and write the first input",
    add_arguments=_init_arguments,
    run=_init,
)
STEP = Command(
    help="record the log of the latest bench trial and write the next input (exit 3: the "
    "divergence guard stopped the experiment)",
    add_arguments=_step_arguments,
    run=_step,
)
STATUS = Command(
    help="print a bench experiment's trial table and write its convergence figure",
    add_arguments=_status_arguments,
    run=_status,
)
EXPORT = Command(
    help="write a bench experiment's whole history as one History file",
    add_arguments=_export_arguments,
    run=_export,
)

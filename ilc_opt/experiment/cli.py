"""``ilc-opt init``, ``step``, ``status`` and ``export``: ILC on a real rig, trial by trial.

::

    ilc-opt init EXP --config experiment.toml       # checks it, writes EXP/inputs/trial_0001.csv
    # run trial 1 on the rig with that input, log its outputs to measured.csv
    ilc-opt step EXP measured.csv --trial 1         # records trial 1, writes inputs/trial_0002.csv
    ilc-opt status EXP [--figure]                   # trial table (and EXP/convergence.png)
    ilc-opt export EXP --out history.npz            # the whole history as one History file

Every refusal (a bad log, a repeated log, a log of another trial than the
awaited one, another step running, changed user code, a failing law, a bad
config) is one line on stderr with exit code 2, and changes nothing in the
store but the record of a failed law (see :mod:`ilc_opt.experiment`). ``step``
takes the store's lock before anything else (before the numerical imports),
without waiting: a second step started while one runs is refused at once.
``init``, ``step`` and ``status`` end by printing the exact next command,
``ilc-opt step EXP MEASURED.csv --trial N``. Ctrl-C, at any point of a step
(its report included), exits with code 130 and one line saying where the
store stands: unchanged, or the trial recorded. A step that committed exits
with code 0 whatever its stdout does: a reader that closes it (``| head -1``)
silences it, a full or closed stdout is said on stderr in one line.
``status --repair`` moves recorded files that ``state.json`` does not list (an
older one restored) to ``EXP/orphaned/`` (:mod:`ilc_opt.experiment.journal`);
steps refuse them until then.

With a ``[guard]`` table, ``step`` prints one line when a trial diverged. With
``action = "stop"`` that step records the trial, writes no next input and
exits with code 3 (:data:`STOPPED`): the log is recorded, but there is nothing
left to run; later steps are refused (exit 2).
"""

from __future__ import annotations

import argparse
import contextlib
import json
from collections.abc import Iterator
from pathlib import Path

from ilc_opt.cli import Command, say
from ilc_opt.errors import ExperimentError, FileFormatError
from ilc_opt.experiment.journal import orphans_error
from ilc_opt.experiment.lock import exclusive
from ilc_opt.experiment.report import guard_line, next_command, status_table
from ilc_opt.experiment.store import MAX_JSON_BYTES, STATE, input_file, reading_log
from ilc_opt.io.atomic import check_regular, read_bounded

__all__ = ["EXPORT", "INIT", "STATUS", "STEP", "STOPPED", "next_command", "status_table"]

#: Exit code of ``ilc-opt step`` when the divergence guard stopped the experiment.
STOPPED = 3


@contextlib.contextmanager
def _one_line_os_errors(path: Path) -> Iterator[None]:
    """A file that cannot be written is a one-line error (exit code 2), not a traceback."""
    try:
        yield
    except OSError as exc:
        from ilc_opt._imports import one_line

        raise ExperimentError(f"{path}: cannot write it ({one_line(exc)})") from exc


def _committed(path: Path) -> tuple[int, int, dict | None] | None:
    """Trials, probes, awaited probe in ``state.json`` now (unchecked, for a message), or None."""
    try:
        state = json.loads(read_bounded(path / STATE, MAX_JSON_BYTES))
        return int(state["trials"]), len(state.get("probes", [])), state.get("pending")
    except (OSError, ValueError, KeyError, TypeError, AttributeError, FileFormatError):
        return None


def _trial_number(text: str) -> int:
    """``--trial N``: a positive number in ASCII digits."""
    if not (text.isascii() and text.isdigit()) or int(text) < 1:
        raise argparse.ArgumentTypeError(
            f"expected a trial number 1, 2, ... in ASCII digits, got {text!r}"
        )
    return int(text)


# -- init ---------------------------------------------------------------------------
def _init_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("experiment", type=Path, metavar="EXP", help="the new experiment folder")
    parser.add_argument(
        "--config", type=Path, required=True, metavar="TOML", help="the experiment's TOML file"
    )


def _init(args: argparse.Namespace) -> int:
    try:
        with contextlib.suppress(OSError):  # a FIFO, /dev/zero: at once (the rest: read_config)
            check_regular(args.config, "a TOML configuration")
        from ilc_opt.experiment.experiment import Experiment

        exp = Experiment.create(args.experiment, args.config)
        say(
            f"created {exp.path}: law {exp.law}, {len(exp.output_names)} outputs "
            f"({', '.join(exp.output_names)}) × {exp.samples} samples, dt = {exp.dt:g} s",
            f"next: run trial 1 with {exp.next_input}, then `{next_command(exp.path, 1)}`",
        )
    except KeyboardInterrupt:
        made = _committed(args.experiment) is not None
        raise KeyboardInterrupt(
            f"{args.experiment} was created (trial 0)" if made else "no store was created"
        ) from None
    return 0


# -- step ---------------------------------------------------------------------------
def _step_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("experiment", type=Path, metavar="EXP", help="the experiment folder")
    parser.add_argument(
        "measured", type=Path, metavar="MEASURED.csv", help="the outputs logged in the last trial"
    )
    parser.add_argument(
        "--trial",
        type=_trial_number,
        default=None,
        metavar="N",
        help="the trial the log was measured in: refused (exit 2) unless the store waits for it",
    )
    parser.add_argument(
        "--probe",
        type=_trial_number,
        default=None,
        metavar="K",
        help="the log is of probe experiment K (a law that measures with probes asked for it): "
        "refused (exit 2) unless the store waits for it",
    )
    parser.add_argument(
        "--force", action="store_true", help="record a log identical to one recorded before"
    )
    parser.add_argument(
        "--accept-changed-code",
        action="store_true",
        help="run although a module of the experiment's folder changed since init (recorded "
        "in the trial's record)",
    )
    parser.description = (
        "Record the log of the latest trial and write the next input. Only one step runs on a "
        "store at a time; a second one is refused at once. With --trial N the log is recorded "
        "only if the store waits for trial N. With a [guard] table "
        "in the TOML file, a trial whose error norm exceeds factor × the best so far is "
        "divergent: with action = 'fallback' the next input is computed from the best trial "
        "with the step scale multiplied by shrink; with action = 'stop' the trial is recorded, "
        "no next input is written, the exit code is 3, and later steps are refused (start a "
        "new experiment, e.g. with u0 = the best trial's input). Refusals exit with code 2; "
        "Ctrl-C with code 130."
    )


def _interrupted(args: argparse.Namespace, before: tuple | None) -> str:
    """Where the store stands after Ctrl-C during a step (``state.json`` is the truth)."""
    path, now = args.experiment, _committed(args.experiment)
    if now is None:
        return f"{path} could not be read"
    trials, _, pending = now
    if before is None or now[:2] == before[:2]:
        return (
            f"{path} is unchanged at trial {trials}, the log was not recorded; run "
            f"`{next_command(path, trials + 1, args.measured)}` again"
        )
    if isinstance(pending, dict) and isinstance(pending.get("probe"), int):
        upcoming = next_command(path, trials, probe=pending["probe"])
    else:
        upcoming = next_command(path, trials + 1)
    done = f"trial {trials}" if trials > before[0] else f"the probe's log (after trial {trials})"
    return f"{done} was recorded; next: `{upcoming}`"


def _step(args: argparse.Namespace) -> int:
    """``ilc-opt step``; Ctrl-C at any point, its report included, says where the store stands."""
    before: list[tuple | None] = [None]
    try:
        return _step_and_report(args, before)
    except KeyboardInterrupt:
        raise KeyboardInterrupt(_interrupted(args, before[0])) from None


def _step_and_report(args: argparse.Namespace, before: list[tuple | None]) -> int:
    with exclusive(args.experiment):  # first: before the numerical imports, without waiting
        before[0] = _committed(args.experiment)
        with reading_log(args.measured):  # a FIFO, /dev/zero: at once, before the imports
            check_regular(args.measured, "the log")  # (its size: checked by the step)
        from ilc_opt.experiment.experiment import Experiment

        exp = Experiment(args.experiment)
        result = exp.step(
            args.measured,
            force=args.force,
            trial=args.trial,
            accept_changed_code=args.accept_changed_code,
            probe=args.probe,
        )
    norms, k = result.error_norms, result.trial
    if result.recorded_probe is not None or result.probe is not None:
        done = result.recorded_probe
        lines = [f"probe {done} after trial {k} recorded"] if done is not None else []
        if done is None:
            lines.append(f"trial {k} recorded: ‖e‖ = {norms[-1]:.4e}")
        if result.probe is not None:
            say(
                *lines,
                f"the law {exp.law} asks for probe experiment {result.probe} after trial {k}: "
                f"input {result.next_input}",
                f"next: run it, then `{next_command(exp.path, k, probe=result.probe)}`",
            )
            return 0
        say(
            *lines,
            f"next input (trial {k + 1}): {result.next_input}",
            f"next: run trial {k + 1} with it, then `{next_command(exp.path, k + 1)}`",
        )
        return 0
    line = f"trial {k} recorded: ‖e‖ = {norms[-1]:.4e}"
    if k > 1:
        line += f", ×{norms[-1] / norms[-2]:.3g} of trial {k - 1}"
        line += f", ×{norms[-1] / norms[0]:.3g} of trial 1" if k > 2 else ""
        best = int(norms.argmin()) + 1
        line += ", best so far" if best == k else f", trial {best} is best"
    shown = range(max(1, k - 9), k + 1)
    lines = [line, "  ‖e‖ by trial: " + "  ".join(f"{j}: {norms[j - 1]:.4e}" for j in shown)]
    event = result.guard_event
    if event is not None:
        lines.append(guard_line(event))
    if result.stopped:
        say(
            *lines,
            f"stopped: no next input written; `ilc-opt step` refuses from now on (start a new "
            f"experiment, e.g. with u0 = {exp.path / input_file(event['best_trial'])})",
        )
        return STOPPED
    predicted = result.predicted_error_norm
    lines.append(
        f"next input (trial {k + 1}): {result.next_input}"
        + ("" if predicted is None else f"; {exp.law} predicts ‖e‖ = {predicted:.4e} on its model")
    )
    say(*lines, f"next: run trial {k + 1} with it, then `{next_command(exp.path, k + 1)}`")
    return 0


#: ``--figure`` given without a path: EXP/convergence.png.
_DEFAULT_FIGURE = Path("\0default")


def _status_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("experiment", type=Path, metavar="EXP", help="the experiment folder")
    parser.add_argument(
        "--figure",
        type=Path,
        nargs="?",
        const=_DEFAULT_FIGURE,
        default=None,
        metavar="PATH",
        help="also write the convergence figure, to PATH (default EXP/convergence.png); "
        "without it status only reads the store, and answers at once",
    )
    parser.add_argument(
        "--repair",
        action="store_true",
        help="first move the recorded files state.json does not list (left by an older "
        "state.json restored from a backup; steps refuse them) to EXP/orphaned/TIME/",
    )


def _reading(run):
    """``run`` of a command that only reads the store: Ctrl-C says the store is unchanged."""

    def guarded(args: argparse.Namespace) -> int:
        try:
            return run(args)
        except KeyboardInterrupt:
            if getattr(args, "repair", False):
                raise KeyboardInterrupt(
                    f"{args.experiment}: its trials are unchanged (--repair moves files aside "
                    f"to {args.experiment}/orphaned/, deletes none)"
                ) from None
            raise KeyboardInterrupt(
                f"{args.experiment} is unchanged ({args.command} only reads it)"
            ) from None

    return guarded


def _status(args: argparse.Namespace) -> int:
    from ilc_opt.experiment.experiment import Experiment

    exp = Experiment(args.experiment)
    if args.repair:
        moved = exp.store.repair()
        where = f" to {moved[0].parent.parent}" if moved else ""  # orphaned/TIME/folder/file
        say(f"moved {len(moved)} files not listed in {STATE}{where}")
    say(status_table(exp))
    orphans = exp.store.unlisted()[1]
    if orphans:
        say(f"warning: {orphans_error(exp.path, orphans)}")
    if exp.trials == 0 or args.figure is None:
        return 0
    from ilc_opt.loop.plots import save_figure

    ax = exp.history().plot_convergence(channels=len(exp.output_names) > 1)
    ax.set_title(f"{exp.path.name}: {exp.law}")
    ax.xaxis.get_major_locator().set_params(integer=True)
    figure = exp.path / "convergence.png" if args.figure == _DEFAULT_FIGURE else args.figure
    with _one_line_os_errors(figure):
        written = save_figure(ax.figure, figure, dpi=120)
    say(f"wrote {written}")
    return 0


# -- export -------------------------------------------------------------------------
def _export_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("experiment", type=Path, metavar="EXP", help="the experiment folder")
    parser.add_argument(
        "--out", type=Path, default=None, help="the History file (default EXP/history.npz)"
    )


def _export(args: argparse.Namespace) -> int:
    from ilc_opt.experiment.experiment import Experiment

    exp = Experiment(args.experiment)
    out = args.out or exp.path / "history.npz"
    with _one_line_os_errors(out):
        path = exp.history().save(out)
    say(f"wrote {path}: {exp.trials} trials (load it with ilc_opt.History.load)")
    return 0


INIT = Command(
    help="create an experiment from a TOML file and write the first input",
    add_arguments=_init_arguments,
    run=_init,
)
STEP = Command(
    help="record the log of the latest trial on the rig and write the next input (exit 3: the "
    "divergence guard stopped the experiment)",
    add_arguments=_step_arguments,
    run=_step,
)
STATUS = Command(
    help="print an experiment's trial table (--figure: and write its convergence figure)",
    add_arguments=_status_arguments,
    run=_reading(_status),
)
EXPORT = Command(
    help="write an experiment's whole history as one History file",
    add_arguments=_export_arguments,
    run=_reading(_export),
)

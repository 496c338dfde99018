"""What the rig commands print: the trial table, a guard's verdict, the next command."""

from __future__ import annotations

import math
import shlex
from pathlib import Path

__all__ = ["guard_line", "next_command", "status_table"]


def _norm(value: float | None) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.4e}"


def next_command(
    path: Path, trial: int, log: str | Path = "MEASURED.csv", probe: int | None = None
) -> str:
    """The exact command that records the log of ``trial`` in the store ``path``.

    Parameters
    ----------
    path : pathlib.Path
        The store.
    trial : int
        The trial the log is of.
    log : str or pathlib.Path
        The log file (a placeholder by default).
    """
    command = f"ilc-opt step {shlex.quote(str(path))} {shlex.quote(str(log))} --trial {trial}"
    return command if probe is None else f"{command} --probe {probe}"


def guard_line(event: dict) -> str:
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
        next input and the exact command that records its log (or that the
        guard stopped the experiment) and the errors recorded.
    """
    lines = [
        f"{exp.path}: law {exp.law}, {len(exp.output_names)} outputs × {exp.samples} samples, "
        f"dt = {exp.dt:g} s, relative degree {exp.relative_degree}, {exp.trials} trials"
    ]
    names = exp.output_names
    head = f"{'trial':>5} {'‖e‖':>11} {'×prev':>7}" + "".join(f" {n[:11]:>11}" for n in names)
    lines.append(head + f" {'predicted':>11} {'step':>11}  status")
    logs, updates = exp.logs, exp.updates
    awaiting = {"step": None, "status": "probes of its update running"}
    if len(updates) < len(logs):  # waiting for a probe experiment of the update after it
        updates = [*updates, awaiting]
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
        lines += [f"  {guard_line(event)}" for event in events]
    pending = exp.pending_probe
    if pending is not None:
        k, K = pending["trial"], pending["probe"]
        lines.append(f"next input (probe {K} after trial {k}, not yet recorded): {exp.next_input}")
        lines.append(f"next: run it, then `{next_command(exp.path, k, probe=K)}`")
    elif exp.stopped is not None:
        lines.append(f"stopped by the divergence guard at trial {exp.stopped['trial']}: no input")
    else:
        k = exp.trials + 1
        lines.append(f"next input (trial {k}, not yet recorded): {exp.next_input}")
        lines.append(f"next: run trial {k} with it, then `{next_command(exp.path, k)}`")
    errors = exp.errors
    if errors:
        last = errors[-1]
        lines.append(
            f"failed steps recorded: {len(errors)}; last: trial {last['trial']}, "
            f"{last['type']}: {last['message']}"
        )
    return "\n".join(lines)

"""One ``ilc-opt step``: a log checked and recorded, the next input computed and committed.

``record_step`` is the work of :meth:`Experiment.step
<ilc_opt.experiment.Experiment.step>` under the store's lock; the rules it
follows are in :mod:`ilc_opt.experiment`. What follows a log (the guard's
decision, a probe asked for, the update and its scaled step) is
:func:`~ilc_opt.loop.step.trial_step`, the step of :func:`~ilc_opt.run_trials`,
given the recorded trials; the law it updates comes from
:mod:`~ilc_opt.experiment.law_state` when it is warm-started.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ilc_opt._checks import safe_norm
from ilc_opt._imports import one_line
from ilc_opt.errors import ExperimentError, FileFormatError, ILCError, NonFiniteError
from ilc_opt.experiment.law_state import keep_law, prune, step_law
from ilc_opt.experiment.setup import changed_modules, check_model
from ilc_opt.experiment.store import (
    STATE,
    input_file,
    log_file,
    now,
    probe_input_file,
    probe_log_file,
    reading_log,
    sha256,
)
from ilc_opt.io.atomic import check_regular, read_bounded
from ilc_opt.io.csv import format_signals, max_csv_bytes
from ilc_opt.laws.base import Law
from ilc_opt.lifted.ltv import output_clock
from ilc_opt.loop.step import Trial, TrialStep, trial_step
from ilc_opt.systems.linear import LinearModel

if TYPE_CHECKING:  # pragma: no cover
    from ilc_opt.experiment.experiment import Experiment

__all__ = ["MAX_MODULE_BYTES", "StepResult", "record_step"]

#: Largest file of a user's module that a step hashes and imports.
MAX_MODULE_BYTES = 1 << 26


def _finite(value: Any) -> float | None:
    return None if value is None or not np.isfinite(value) else float(value)


@dataclass(frozen=True)
class StepResult:
    """What one :meth:`Experiment.step` recorded.

    Attributes
    ----------
    trial : int
        The trial whose log was recorded.
    error_norms : ndarray, shape (trial,)
        ``‖e‖₂`` of every trial so far, this one last.
    next_input : pathlib.Path
        The file of the next trial's input.
    predicted_error_norm : float or None
        ``‖e‖`` the law predicts for the next trial on its model.
    guard_event : dict or None
        When the divergence guard acted on this trial: its record in
        ``state.json`` (trial, error norm, best trial and norm, factor,
        action, the step scale now).
    stopped : bool
        The guard (``action = "stop"``) ended the experiment: no next input
        was written and ``next_input`` is ``None``.
    probe : int or None
        When the law asked for a probe experiment (e.g.
        :class:`~ilc_opt.ModelFreeGradientILC`): its number ``K`` after
        ``trial``; ``next_input`` is then its input
        ``inputs/trial_NNNN_probe_K.csv``, and the next step takes its log.
    recorded_probe : int or None
        The probe whose log this step recorded (``None``: a trial's log).
    """

    trial: int
    error_norms: np.ndarray
    next_input: Path | None
    predicted_error_norm: float | None
    guard_event: dict[str, Any] | None = None
    stopped: bool = False
    probe: int | None = None
    recorded_probe: int | None = None


def _check_awaited(exp: Experiment, trial: int | None, probe: int | None = None) -> None:
    """Refuse a stopped experiment, and a log of another trial or probe than the awaited one."""
    if exp.stopped is not None:
        raise ExperimentError(
            f"{exp.path}: stopped by the divergence guard at trial "
            f"{exp.stopped['trial']} ({exp.stopped['message']}); no input to run, start a "
            f"new experiment (u0 = the best trial's input)"
        )
    pending = exp.pending_probe
    if pending is not None:
        k, K = pending["trial"], pending["probe"]
        if (trial is None or trial == k) and (probe is None or probe == K):
            return
        given = f"--trial {trial}" if trial is not None else ""
        given += f" --probe {probe}" if probe is not None else ""
        raise ExperimentError(
            f"{exp.path}: {given.strip()} refused: the store waits for probe {K} after trial "
            f"{k} (input {exp.next_input}); this log is not recorded"
        )
    if probe is not None:
        raise ExperimentError(
            f"{exp.path}: --probe {probe} refused: the store waits for trial {exp.trials + 1} "
            f"(input {exp.next_input}), no probe experiment; this log is not recorded"
        )
    k = exp.trials + 1
    if trial is None or trial == k:
        return
    if trial < k:
        source = exp.logs[trial - 1]["source"] if trial >= 1 else None
        done = f"trial {trial} is recorded already (from {source})" if source else "no such trial"
        raise ExperimentError(
            f"{exp.path}: --trial {trial} refused: {done}; the store waits for trial {k} "
            f"(input {exp.next_input}); this log is not recorded"
        )
    raise ExperimentError(
        f"{exp.path}: --trial {trial} refused: the store waits for trial {k} (input "
        f"{exp.next_input}) and trial {k} is not recorded yet; this log is not recorded"
    )


def _check_code(exp: Experiment, accept: bool) -> list[dict[str, str]]:
    """The user's modules changed since init (refused unless ``accept``), checked bounded."""
    for name, entry in exp.store.state["code"].items():
        try:
            check_regular(entry["file"], f"module {name!r} of the experiment")
            size = os.stat(entry["file"]).st_size
        except FileNotFoundError:
            continue  # gone: a change, reported below
        except (OSError, FileFormatError) as exc:
            raise ExperimentError(f"{one_line(exc)}; restore it, nothing recorded") from None
        if size > MAX_MODULE_BYTES:
            raise ExperimentError(
                f"{entry['file']}: expected module {name!r} of at most {MAX_MODULE_BYTES} "
                f"bytes, got {size} bytes; restore it, nothing recorded"
            )
    changed = changed_modules(exp.store.state["code"])
    if changed and not accept:
        first = changed[0]
        what = "is gone" if first["sha256"] is None else "changed"
        more = f" (and {len(changed) - 1} more)" if len(changed) > 1 else ""
        raise ExperimentError(
            f"{first['file']}: module {first['module']!r} {what} since init{more}; an "
            f"experiment's law and model stay those of init: restore it, start a new "
            f"experiment, or pass --accept-changed-code to run the new code (recorded)"
        )
    return changed


def _read_log(exp: Experiment, measured: Path) -> tuple[bytes, np.ndarray]:
    """The log's bytes and outputs ``(p, N)``: bounded, well-formed, within the limits."""
    rows = output_clock(exp.relative_degrees, exp.samples)[1]
    size = max_csv_bytes(rows, len(exp.output_names) + 1)
    with reading_log(measured):
        raw = read_bounded(measured, size, "the log")
    return raw, exp._outputs(raw, str(measured), limits=exp.log_limits)


def record_step(
    exp: Experiment,
    measured: Path,
    force: bool,
    trial: int | None,
    accept: bool,
    probe: int | None = None,
) -> StepResult:
    """Record ``measured`` as trial ``trials + 1`` of ``exp`` and commit the next input.

    Or, when the store waits for a probe experiment of the law, record it as
    that probe's log and commit the next probe's input or, after the last,
    the next trial's. The work of :meth:`Experiment.step
    <ilc_opt.experiment.Experiment.step>`, whose parameters and errors these
    are; the caller holds the store's lock.
    """
    _check_awaited(exp, trial, probe)
    changed = _check_code(exp, accept)
    pending = exp.pending_probe
    k = exp.trials + (0 if pending is not None else 1)
    what = f"probe {pending['probe']} after trial {k}" if pending is not None else f"trial {k}"
    raw, y = _read_log(exp, measured)
    digest, data_digest = sha256(raw), sha256(np.ascontiguousarray(y).tobytes())
    for log in [*exp.logs, *exp.probe_logs] if not force else ():
        if digest == log["sha256"] or data_digest == log["data_sha256"]:
            seen = f"probe {log['probe']} after trial " if "probe" in log else "trial "
            raise ExperimentError(
                f"{measured}: the same log as {seen}{log['trial']} (from {log['source']}); "
                f"refused, pass --force to record it as {what} anyway"
            )
    if pending is not None:
        return _probe_step(exp, pending, (raw, y, digest, data_digest), measured, force, changed)
    u, reference = exp.input(k), exp.reference()
    norms = safe_norm(reference - y, axis=1)
    norm = safe_norm(norms)
    if not np.isfinite(norm):  # only with limits near the float range; never recorded
        raise NonFiniteError(
            f"{measured}: expected a finite error norm, got ‖e‖ = {norm}; this log is not "
            f"recorded (lower the [limits] of the experiment)"
        )
    guard, failure = exp.config.divergence_guard(), (k, raw, measured, f"trial {k - 1}")

    def recorded(j: int) -> Trial:
        return Trial(u, y) if j == k else Trial(exp.input(j), exp.output(j))

    so_far = [log["error_norm"] for log in exp.logs] + [norm]
    step, law = _next(exp, reference, failure, changed, so_far, recorded, exp.step_scale)
    decision, stop, base, scale = step.decision, step.stopped, step.base_trial, step.scale
    event = None
    if decision is not None and decision.diverged:
        event = {**decision.event(guard), "recorded": now()}
    _, state = exp.store.snapshot()
    state["trials"] = k
    digests = (digest, data_digest)
    state["logs"].append(
        _log_record(
            measured,
            digests,
            force,
            changed,
            trial=k,
            error_norm=norm,
            channel_error_norms=norms.tolist(),
        )
    )
    _accept_code(state, changed)
    files = {log_file(k): raw}
    state["files"][log_file(k)] = digest
    predicted, asked = None, None
    if stop:  # no update after this trial
        update = {"trial": k, "step": None, "predicted_error_norm": None}
        update.update(status="stopped by the divergence guard", solve_time=None)
    elif step.probe_input is not None:
        asked, update = 1, None
        _add_file(state, files, probe_input_file(k, 1), _signal_bytes(exp, step.probe_input))
        state["pending"] = {"trial": k, "probe": 1, "base_trial": base, "scale": scale}
    else:
        update, predicted = _update_record(exp, state, files, k, step, law)
    if guard is not None:
        if update is not None and not stop:
            update.update(base_trial=base, scale=scale)
        record = state.setdefault("guard", {"scale": 1.0, "events": []})
        record["scale"] = scale
        if event is not None:
            record["events"].append(event)
        if stop:
            state["stopped"] = {"trial": k, "message": decision.message, "recorded": now()}
    if update is not None:
        state["updates"].append(update)
    exp.store.commit(state, files)
    prune(exp)
    return StepResult(
        trial=k,
        error_norms=np.array([log["error_norm"] for log in state["logs"]]),
        next_input=exp.next_input,
        predicted_error_norm=predicted,
        guard_event=event,
        stopped=stop,
        probe=asked,
    )


def _probe_step(
    exp: Experiment,
    pending: dict[str, Any],
    log: tuple[bytes, np.ndarray, str, str],
    measured: Path,
    force: bool,
    changed: list[dict[str, str]],
) -> StepResult:
    """Record the log of the awaited probe; commit the next probe's input or the update."""
    raw, y_probe, digest, data_digest = log
    k, K, base, scale = (pending[key] for key in ("trial", "probe", "base_trial", "scale"))
    outputs = [exp.probe_output(k, j) for j in range(1, K)] + [y_probe]
    failure = (k, raw, measured, f"probe {K} after trial {k} (awaited)")
    norms = [log["error_norm"] for log in exp.logs]
    recorded = lambda j: Trial(exp.input(j), exp.output(j))  # noqa: E731
    ref, more = exp.reference(), {"base_trial": base, "probes": outputs}
    step, law = _next(exp, ref, failure, changed, norms, recorded, scale, **more)
    _, state = exp.store.snapshot()
    record = _log_record(measured, (digest, data_digest), force, changed, trial=k, probe=K)
    state.setdefault("probes", []).append(record)
    _accept_code(state, changed)
    files = {probe_log_file(k, K): raw}
    state["files"][probe_log_file(k, K)] = digest
    predicted, asked = None, None
    if step.probe_input is not None:
        asked = K + 1
        _add_file(state, files, probe_input_file(k, asked), _signal_bytes(exp, step.probe_input))
        state["pending"] = {**pending, "probe": asked}
    else:
        update, predicted = _update_record(exp, state, files, k, step, law)
        if exp.config.guard is not None:
            update.update(base_trial=base, scale=scale)
        state["updates"].append(update)
        del state["pending"]
    exp.store.commit(state, files)
    prune(exp)
    return StepResult(
        trial=k,
        error_norms=np.array([entry["error_norm"] for entry in state["logs"]]),
        next_input=exp.next_input,
        predicted_error_norm=predicted,
        probe=asked,
        recorded_probe=K,
    )


def _next(
    exp: Experiment,
    reference: np.ndarray,
    failure: tuple[int, bytes, Path, str],
    changed: list[dict[str, str]],
    error_norms: list[float],
    trial: Callable[[int], Trial],
    scale: float,
    **resumed: Any,
) -> tuple[TrialStep, Law | None]:
    """The :func:`~ilc_opt.loop.step.trial_step` after a log, and the law it updated.

    The model is checked on every step, a stopping one too; the law is built
    only when an update is due (:func:`~ilc_opt.experiment.law_state.step_law`).
    A failing law is recorded (``failure``: the trial, the log's bytes, its
    file, where the store stays) and re-raised; ``reference`` is read by the caller.
    """
    model, guard = _model(exp), exp.config.divergence_guard()
    k, raw, measured, stays = failure
    used: list[Law] = []

    def build() -> Law:
        used.append(step_law(exp, model, reference, changed))
        return used[0]

    try:
        step = trial_step(build, reference, error_norms, trial, guard=guard, scale=scale, **resumed)
    except (Exception, SystemExit) as exc:  # the law, or the user's code in it
        _record_failure(exp, k, exc, raw, measured)
        message = (
            f"trial {k}: the law {exp.law!r} failed ({type(exc).__name__}: "
            f"{one_line(exc)}); recorded in {exp.path / STATE}, the store stays at {stays}"
        )
        if isinstance(exc, ILCError):
            exc.args = (message,)
            raise
        raise ExperimentError(message) from exc
    return step, used[0] if used else None


def _log_record(
    measured: Path, digests: tuple[str, str], force: bool, changed: list, **fields: Any
) -> dict[str, Any]:
    """The record of a recorded log (a trial's or a probe's) in ``state.json``."""
    record = {
        **fields,
        "source": str(measured.resolve()),
        "sha256": digests[0],
        "data_sha256": digests[1],
        "recorded": now(),
        "forced": bool(force),
    }
    return {**record, "changed_code": changed} if changed else record


def _signal_bytes(exp: Experiment, u: np.ndarray) -> bytes:
    return format_signals(u, exp.input_names, dt=exp.dt)


def _add_file(state: dict[str, Any], files: dict[str, bytes], rel: str, data: bytes) -> None:
    files[rel] = data
    state["files"][rel] = sha256(data)


def _accept_code(state: dict[str, Any], changed: list[dict[str, str]]) -> None:
    """Accepted changed modules: the new code is the reference from now on."""
    for entry in changed:
        if entry["sha256"] is None:
            del state["code"][entry["module"]]
        else:
            state["code"][entry["module"]] = {"file": entry["file"], "sha256": entry["sha256"]}


def _update_record(
    exp: Experiment,
    state: dict[str, Any],
    files: dict[str, bytes],
    k: int,
    step: TrialStep,
    law: Law | None,
) -> tuple[dict[str, Any], float | None]:
    """The update record of trial ``k`` and its predicted norm; the next input added to files.

    A warm-started law's state after the update is added too (:func:`keep_law`).
    """
    result, probes = step.update, len(step.probes)
    predicted = _finite(result.predicted_error_norm)
    update = {
        "trial": k,
        "step": _finite(result.beta),
        "predicted_error_norm": predicted,
        "status": str(result.status),
        "solve_time": float(result.solve_time),
        **({"probes": probes} if probes else {}),
    }
    _add_file(state, files, input_file(k + 1), _signal_bytes(exp, step.next_input))
    if law is not None and law.warm_started:
        keep_law(state, files, law, len(state["updates"]) + 1)
    return update, predicted


def _model(exp: Experiment) -> LinearModel:
    """The model rebuilt from its factory, refused if it is not the model of init."""
    names = (exp.input_names, exp.output_names, exp.relative_degree)
    stored = exp._read_outputs("model_check.csv", windows=False)
    return check_model(exp.config.build_model(), exp.config, names, stored)


def _record_failure(
    exp: Experiment, k: int, exc: BaseException, raw: bytes, measured: Path
) -> None:
    _, state = exp.store.snapshot()
    rel = f"failed/error_{len(state['errors']) + 1:04d}.csv"
    state["errors"].append(
        {
            "trial": k,
            "type": type(exc).__name__,
            "message": one_line(exc, 1000),
            "source": str(measured.resolve()),
            "log": rel,
            "recorded": now(),
        }
    )
    state["files"][rel] = sha256(raw)
    try:
        exp.store.commit(state, {rel: raw})
    except ILCError as failure:  # the law's error stays the one raised
        exc.add_note(f"the failure could not be recorded: {one_line(failure)}")

"""Run ILC trial by trial: :func:`run_trials`, which returns a :class:`~ilc_opt.History`."""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import numpy as np

from ilc_opt._checks import as_signal, flag, positive_int, relative_degrees, safe_norm
from ilc_opt.errors import DimensionError, ILCError, ParameterError, SaveError
from ilc_opt.laws.base import UpdateLaw
from ilc_opt.laws.wrapper import as_law
from ilc_opt.loop.guard import DivergenceGuard
from ilc_opt.loop.history import History
from ilc_opt.loop.step import Trial, trial_step
from ilc_opt.plants.adapter import as_plant
from ilc_opt.plants.base import Plant

__all__ = ["run_trials"]


def run_trials(
    plant: Plant,
    law: UpdateLaw,
    reference: Any,
    trials: int,
    u0: Any = None,
    *,
    save_to: str | os.PathLike | None = None,
    guard: DivergenceGuard | None = None,
    progress: bool = False,
    callback: Callable[[int, History], Any] | None = None,
) -> History:
    """Run ``trials`` trials of ILC and return their :class:`History`.

    Trial 1 uses ``u0`` (zeros by default); after each trial but the last the
    law computes the next input from the trial's input, error
    ``e = reference − y``, outputs and logged signals, by the one trial step
    :func:`~ilc_opt.loop.step.trial_step` (the guard's decision, the probes,
    the update, its checks and ``u_j + s (L(u_j) − u_j)``), as ``ilc-opt step``
    does.

    Parameters
    ----------
    plant : Plant
        Runs a trial: ``plant.run(u)`` with ``u`` shaped ``(m, N)``, through
        :meth:`Plant.trial <ilc_opt.Plant.trial>` (its outputs checked); a
        user's object that is no :class:`~ilc_opt.Plant` through
        :func:`~ilc_opt.as_plant`.
    law : UpdateLaw
        Computes the next input.
    reference : array_like, shape (p, N)
        The target on the output samples of the time convention (for
        relative degree 1: ``y(1) ... y(N)``).
    trials : int
        Number of trials, at least 1.
    u0 : array_like, shape (m, N), optional
        Input of the first trial.
    save_to : path, optional
        Where to :meth:`History.save` the history when the run ends, also
        when it ends by an exception (the trials run before it, when at
        least one ran), before the exception propagates.
    guard : DivergenceGuard, optional
        Fall back to the best input so far (or stop) when the error grows;
        the trials where it acted are in ``metadata["guard_events"]`` and the
        step scale of every update in ``metadata["step_scales"]``. (A law that
        solves a QP: the backend that solved each update's in
        ``metadata["qp_backends"]``.)
    progress : bool
        Show a bar of the trials, with ``‖e‖`` of the last trial beside it
        (:func:`~ilc_opt.progress.progress_bar`: a widget in a Jupyter notebook,
        a text bar when stderr is a terminal, nothing in a log file or a pipe).
    callback : callable, optional
        ``callback(trial, history)`` after each trial, with ``history`` the
        trials run so far (``trial`` of them). Returning ``True`` stops the run
        there: the History returned then holds those trials and
        ``metadata["stopped"]`` says so.

    Raises
    ------
    ParameterError
        When ``plant`` is no plant (:func:`~ilc_opt.as_plant`: it lacks ``run``,
        ``n_inputs`` or ``n_outputs``), ``law`` is ``None`` or lacks ``update``, or
        ``guard`` is no :class:`~ilc_opt.DivergenceGuard`.
    DimensionError
        When the reference, ``u0`` or the law's model do not fit the plant
        (sizes, or the relative degree of each output: the samples the plant
        reports), or the law constrains a signal the plant does not log
        (before any trial).
    NonFiniteError
        When a trial's outputs or a law's next input hold NaN or inf; the
        run stops there instead of learning from it.
    SaveError
        When saving to ``save_to`` fails (a directory there, a full disk):
        ``error.history`` holds every trial run.
    ILCError
        Any error of the law (an infeasible QP, a solver failure) ends the
        run: the error, re-raised with the trial number in its message,
        carries the trials so far as ``error.history`` (saved to
        ``save_to`` if given).

    Notes
    -----
    Nothing measured is lost: any exception leaving ``run_trials`` (the
    plant's, the law's, the callback's, ``KeyboardInterrupt``) carries the
    trials run before it as ``error.history`` and their number as
    ``error.trial``, and they are saved to ``save_to`` first; an exception
    that is no :class:`~ilc_opt.ILCError` also gets a note (PEP 678, shown
    under its traceback) saying so.
    """
    plant = as_plant(plant)  # a user's plant object: given Plant's traits and trial check
    law = as_law(law)  # a law of the UpdateLaw protocol alone: given Law's hooks
    trials = positive_int(trials, "trials")
    model = law.model
    if model is not None and (model.n_inputs, model.n_outputs) != (plant.n_inputs, plant.n_outputs):
        raise DimensionError(
            f"run_trials: the law's model has {model.n_inputs} inputs and {model.n_outputs} "
            f"outputs, but the plant has {plant.n_inputs} inputs and {plant.n_outputs} outputs"
        )
    delays = relative_degrees(plant.relative_degree, plant.n_outputs, "plant.relative_degree")
    if model is not None and model.relative_degrees != delays:
        raise DimensionError(
            f"run_trials: the plant reports its outputs on the samples of relative degrees "
            f"{delays} (output i on y_i(r_i) ... y_i(N-1+r_i)), but the law's model has "
            f"{model.relative_degrees}: its G would be shifted against the measurements"
        )
    reference = as_signal(reference, plant.n_outputs, None, "reference")
    N = reference.shape[1]
    u = np.zeros((plant.n_inputs, N)) if u0 is None else as_signal(u0, plant.n_inputs, N, "u0")
    law.check_initial(u)  # constraint sets that cannot be met: before any trial
    law.check_plant(plant)  # constraints on signals the plant does not log: the same
    probing = law.needs_probes
    if probing and not plant.supports_probes:
        raise ParameterError(
            f"run_trials: the law {law.name!r} measures its gradient with probe experiments "
            f"(plant.run with other inputs between trials), but the plant "
            f"{type(plant).__name__} says it cannot run them (supports_probes = False)"
        )
    probes: dict[str, list] = {"inputs": [], "outputs": [], "counts": []}
    inputs, outputs, logs, updates, norms = [], [], [], [], []
    scale, events, scales, stopped = 1.0, [], [], None
    progress = flag(progress, "progress")
    if guard is not None and not isinstance(guard, DivergenceGuard):
        raise ParameterError(f"guard: expected a DivergenceGuard or None, got {guard!r}")
    if callback is not None and not callable(callback):
        raise ParameterError(f"callback: expected a callable(trial, history), got {callback!r}")

    def finish() -> History:
        """The trials so far as a History, with the guard's record."""
        history = _history(plant, law, reference, inputs, outputs, logs, updates)
        if probing:
            history.add_probes(probes["inputs"], probes["outputs"], probes["counts"])
        if guard is not None:
            history.metadata.update(guard_events=list(events), step_scales=list(scales))
        if stopped is not None:
            history.metadata["stopped"] = stopped
        return history

    def recorded(j: int) -> Trial:
        return Trial(inputs[j - 1], outputs[j - 1], logs[j - 1])

    from ilc_opt.progress import progress_bar

    bar = progress_bar(trials, law.name, progress, unit="trial", leave=False)
    try:
        for k in range(1, trials + 1):
            data = plant.trial(u, N, what=f"trial {k}")
            y = data.y
            inputs.append(u)
            outputs.append(y)
            logs.append(data.signals)
            norms.append(safe_norm(reference - y))
            bar.update(1)
            bar.set_postfix_str(f"‖e‖ {norms[-1]:.4g}")  # redrawn: trials are the slow part
            if callback is not None and _stops(callback(k, finish())):
                stopped = f"trial {k}: the callback returned True"
                break
            if k == trials:
                break
            run_probe, ran = _probe_runner(plant, reference.shape, k, probes)
            try:
                step = trial_step(
                    law, reference, norms, recorded, guard=guard, scale=scale, run_probe=run_probe
                )
            except BaseException as exc:
                if probing:  # the probes run so far are in the history, also when one fails
                    probes["counts"].append(ran())
                if isinstance(exc, ILCError):
                    exc.args = (f"update after trial {k} ({law.name}) failed: {exc}", *exc.args[1:])
                raise
            if step.decision is not None and step.decision.diverged:
                events.append(k)
            if step.stopped:
                stopped = step.message
                break
            if probing:
                probes["counts"].append(ran())
            u, scale = step.next_input, step.scale
            updates.append(step.update)
            scales.append(scale)
    except BaseException as exc:  # the plant's, the law's, the callback's, Ctrl-C: keep the trials
        _keep_trials(exc, finish, len(inputs), save_to)
        raise
    finally:
        bar.close()
    history = finish()
    if save_to is not None:
        try:
            _save(history, save_to)
        except SaveError as exc:
            exc.history, exc.trial = history, history.trials
            raise
    return history


def _save(history: History, path: str | os.PathLike) -> None:
    """:meth:`History.save`, an operating system's refusal as a :class:`SaveError`."""
    try:
        history.save(path)
    except OSError as exc:
        raise SaveError(
            f"save_to: could not save the {history.trials} trials run to {os.fspath(path)!r} "
            f"({exc.strerror or exc}); they are in error.history (save them with "
            f"error.history.save(another_path))"
        ) from exc


def _keep_trials(
    exc: BaseException, finish: Callable[[], History], trials: int, save_to: Any
) -> None:
    """Attach the trials run to an exception leaving :func:`run_trials`, and save them.

    ``exc.history`` and ``exc.trial`` (the number of trials run) are set on
    any exception; a foreign one (no :class:`ILCError`) also gets a note
    (PEP 678) saying where they are. The trials are saved to ``save_to``
    when at least one ran; a save that fails adds a note instead, so the
    original exception is the one that propagates.
    """
    try:
        history = finish()
        exc.history, exc.trial = history, trials
    except (
        Exception
    ) as failed:  # the record cannot be gathered (or the exception takes no attribute)
        exc.add_note(f"run_trials: the {trials} trials run could not be kept: {failed}")
        return
    where = ""
    if save_to is not None and trials:
        try:
            _save(history, save_to)
            where = f" and saved to {os.fspath(save_to)!r}"
        except SaveError as failed:
            exc.add_note(f"run_trials: {failed}")
    if not isinstance(exc, ILCError) or where:
        exc.add_note(
            f"run_trials: the {trials} trials run before this error are in error.history{where}"
        )


def _stops(answer: Any) -> bool:
    """A callback's answer: ``True`` (a Python or NumPy bool) stops the run, anything else not."""
    return isinstance(answer, bool | np.bool_) and bool(answer)


def _probe_runner(
    plant: Plant, shape: tuple[int, ...], k: int, record: dict[str, list]
) -> tuple[Callable[[np.ndarray, int], np.ndarray], Callable[[], int]]:
    """``run_probe(v, K)`` for the probes after trial ``k``, and the count of those it ran.

    Each probe's input and outputs are appended to ``record``.
    """
    before = len(record["inputs"])

    def run_probe(v: np.ndarray, K: int) -> np.ndarray:
        y_probe = plant.trial(v, shape[1], what=f"trial {k}, probe {K}").y
        record["inputs"].append(v)
        record["outputs"].append(y_probe)
        return y_probe

    return run_probe, lambda: len(record["inputs"]) - before


def _history(plant, law, reference, inputs, outputs, logs, updates) -> History:
    trials = len(inputs)
    nan = np.full(trials, np.nan)
    betas, predicted, times = nan.copy(), nan.copy(), nan.copy()
    for i, res in enumerate(updates):
        betas[i] = np.nan if res.beta is None else res.beta
        predicted[i] = np.nan if res.predicted_error_norm is None else res.predicted_error_norm
        times[i] = res.solve_time
    names = set.intersection(*(set(s) for s in logs)) if logs else set()
    if trials:
        inputs_arr, outputs_arr = np.stack(inputs), np.stack(outputs)
    else:  # the first trial failed: an empty record of the right sizes
        inputs_arr = np.zeros((0, plant.n_inputs, reference.shape[1]))
        outputs_arr = np.zeros((0, *reference.shape))
    return History(
        inputs=inputs_arr,
        outputs=outputs_arr,
        errors=reference[None] - outputs_arr,
        reference=reference,
        signals={n: np.stack([s[n] for s in logs]) for n in sorted(names)},
        betas=betas,
        predicted_error_norms=predicted,
        update_times=times,
        dt=plant.dt,
        relative_degree=plant.relative_degree,
        input_names=tuple(plant.input_names),
        output_names=tuple(plant.output_names),
        law=law.name,
        metadata=_qp_backends(updates, trials),
    )


def _qp_backends(updates, trials: int) -> dict:
    """``{"qp_backends": [...]}``: per trial, the backend that solved the QP of the update
    after it (a QP law's ``info["qp"].solver``, e.g. ``"stagewise"`` or a fallback's
    ``"piqp"``; ``None`` after the last trial), as ``betas``; empty when no update had one."""
    infos = [res.info if isinstance(res.info, dict) else {} for res in updates]
    names = [getattr(info.get("qp"), "solver", None) for info in infos]
    return {"qp_backends": names + [None] * (trials - len(names))} if any(names) else {}

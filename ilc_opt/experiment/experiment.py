"""A bench experiment, trial by trial: ``ilc-opt init``, ``step``, ``status`` and ``export``.

:meth:`Experiment.create` checks an experiment's TOML file
(:mod:`ilc_opt.experiment.config`) and makes its store (:mod:`ilc_opt.experiment.store`: layout
and crash safety) with the first input. :meth:`Experiment.step` validates
the log of the latest trial, computes the next input with the law, and
commits both; a bad log changes nothing, a failing law leaves the store at
the last good trial with the error recorded.

**What a step accepts.** The log must be a regular file no larger than its
``N`` rows of the outputs can take (:func:`~ilc_opt.io.csv.max_csv_bytes`),
in the CSV layout, with every value within its channel's limit (the
``[limits]`` table, by default ``1e6`` times the reference's largest
magnitude) and a finite error norm; anything else is refused with the store
unchanged. With ``trial=N`` (``ilc-opt step ... --trial N``) the step is
refused unless the store waits for trial ``N``, so a log can never be filed
under another trial than the one it was measured in.

**The law across steps.** Each ``step`` is normally a fresh process, so the
model and the law are rebuilt from the configuration every time, importing
the user's modules from their folder again. The model is checked against
``model_check.csv`` (its response to a seeded test input at init), and the
modules against their digests at init (:mod:`ilc_opt.experiment.setup`), so
an edited factory or cost cannot silently change a running experiment.
The laws hold no state between trials except caches and solver warm starts;
a warm-started law (``laws.registry.WARM_STARTED``) is first passed the
recorded trials again, so the rebuilt law computes what one kept alive by
:func:`~ilc_opt.run_trials` would. What ``init`` checks is in
:mod:`ilc_opt.experiment.setup`.

**The divergence guard.** With a ``[guard]`` table in the TOML file, each
step applies :class:`~ilc_opt.DivergenceGuard` as ``run_trials(...,
guard=...)`` does: a trial whose ``‖e‖`` exceeds ``factor`` times the best
recorded one counts as divergent. With ``action = "fallback"`` the next input
is computed from the best trial, ``u = u_best + s (L(u_best) − u_best)``, the
step scale ``s`` (kept in ``state.json``) multiplied by ``shrink`` first.
With ``action = "stop"`` the trial is recorded but no next input is written:
the experiment has ended (as the run of ``run_trials`` does), and later steps
are refused; to go on, init a new experiment with ``u0`` set to the best
trial's input. Both are recorded in ``state.json`` (``guard.events``,
``stopped``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._checks import check_finite, compact_degrees, relative_degrees, safe_norm
from .._imports import one_line
from .._ltv import channel_windows, output_clock
from ..errors import DimensionError, ExperimentError, FileFormatError, ILCError, NonFiniteError
from ..guard import scaled_step
from ..history import History
from ..io.atomic import read_bounded
from ..io.csv import format_signals, max_csv_bytes, parse_signals
from ..laws.registry import WARM_STARTED
from ..linear import LinearModel
from .config import ExperimentConfig, read_config
from .schema import CONFIG_SCHEMA, check
from .setup import CONFIG, CONFIG_FORMAT, changed_modules, check_model, initial_files
from .store import STATE, Store, input_file, log_file, now, reading_log, sha256

__all__ = ["Experiment", "StepResult"]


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
    """

    trial: int
    error_norms: np.ndarray
    next_input: Path | None
    predicted_error_norm: float | None
    guard_event: dict[str, Any] | None = None
    stopped: bool = False


class Experiment:
    """An experiment store on disk, opened (every checksum checked).

    Parameters
    ----------
    path : str or os.PathLike
        The folder made by :meth:`create`.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.store = Store(path)
        self.path = self.store.path
        meta = self.store.load_json(CONFIG, CONFIG_FORMAT)
        try:
            check(meta, CONFIG_SCHEMA)
            if len(meta["log_limits"]) != len(meta["output_names"]):
                raise ValueError("log_limits: expected one per output")
            self.config = ExperimentConfig.from_json(meta["config"])
            self.relative_degrees = relative_degrees(
                meta["relative_degree"], len(meta["output_names"]), "relative_degree"
            )
        except (FileFormatError, ValueError) as exc:
            raise FileFormatError(f"{self.path / CONFIG}: malformed ({one_line(exc)})") from None
        self.samples = meta["samples"]
        self.relative_degree = compact_degrees(self.relative_degrees)
        self.input_names = tuple(meta["input_names"])
        self.output_names = tuple(meta["output_names"])
        self.log_limits = tuple(meta["log_limits"])
        self.dt = self.config.dt

    # -- reading ------------------------------------------------------------------
    @property
    def trials(self) -> int:
        """Number of trials recorded."""
        return self.store.trials

    @property
    def law(self) -> str:
        """The law's name (a key of :data:`ilc_opt.laws.LAWS`)."""
        return self.config.law

    @property
    def logs(self) -> list[dict[str, Any]]:
        """Per recorded trial: its source file, checksums, error norms, time recorded."""
        return [dict(entry) for entry in self.store.state["logs"]]

    @property
    def updates(self) -> list[dict[str, Any]]:
        """Per recorded trial: the law's update after it (step, predicted ‖e‖, status, time)."""
        return [dict(entry) for entry in self.store.state["updates"]]

    @property
    def errors(self) -> list[dict[str, Any]]:
        """The failed steps: trial, error type, one-line message, log copy, time."""
        return [dict(entry) for entry in self.store.state["errors"]]

    @property
    def guard_events(self) -> list[dict[str, Any]]:
        """The trials where the divergence guard acted (see :class:`StepResult`)."""
        return [dict(e) for e in self.store.state.get("guard", {}).get("events", [])]

    @property
    def step_scale(self) -> float:
        """The divergence guard's current step scale (1 until it first acts)."""
        return float(self.store.state.get("guard", {}).get("scale", 1.0))

    @property
    def stopped(self) -> dict[str, Any] | None:
        """Where and why the guard stopped the experiment (``trial``, ``message``), or None."""
        stopped = self.store.state.get("stopped")
        return None if stopped is None else dict(stopped)

    @property
    def next_input(self) -> Path | None:
        """The input file of the next trial to run on the bench (None once stopped)."""
        return None if self.stopped else self.path / input_file(self.trials + 1)

    def _read(self, rel: str, names: tuple[str, ...], first_index: int) -> np.ndarray:
        return parse_signals(
            self.store.read(rel),
            names,
            self.samples,
            dt=self.dt,
            first_index=first_index,
            source=str(self.path / rel),
        )

    def _outputs(
        self, data: bytes, source: str, windows: bool = True, limits: Any = None
    ) -> np.ndarray:
        """An output file: every output on one clock, then each one's own window ``(p, N)``."""
        first, rows = output_clock(self.relative_degrees, self.samples)
        Y = parse_signals(
            data,
            self.output_names,
            rows,
            dt=self.dt,
            first_index=first,
            source=source,
            limits=limits,
        )
        return channel_windows(Y, self.relative_degrees) if windows else Y

    def _read_outputs(self, rel: str, windows: bool = True) -> np.ndarray:
        return self._outputs(self.store.read(rel), str(self.path / rel), windows)

    def reference(self) -> np.ndarray:
        """The reference, ``(p, N)``: output ``i`` on its samples ``y_i(r_i) ... y_i(N-1+r_i)``."""
        return self._read_outputs("reference.csv")

    def input(self, trial: int) -> np.ndarray:
        """The input of ``trial``, ``(m, N)``.

        Parameters
        ----------
        trial : int
            1-based trial number, up to ``trials + 1`` (the next input).
        """
        return self._read(input_file(trial), self.input_names, 0)

    def output(self, trial: int) -> np.ndarray:
        """The recorded outputs of ``trial``, ``(p, N)``.

        Parameters
        ----------
        trial : int
            1-based trial number, up to ``trials``.
        """
        return self._read_outputs(log_file(trial))

    def history(self) -> History:
        """Every recorded trial as a :class:`~ilc_opt.History` (trials ≥ 1).

        Its ``metadata`` holds the experiment folder, the resolved
        configuration, the logs' sources and checksums, and the errors; with
        a divergence guard also ``guard_events`` (trial numbers),
        ``step_scales`` (per update) and ``stopped``, as from
        :func:`~ilc_opt.run_trials`.
        """
        k = self.trials
        if k == 0:
            raise ExperimentError(f"{self.path}: no trial recorded yet")
        reference = self.reference()
        outputs = np.stack([self.output(j) for j in range(1, k + 1)])

        def column(key: str) -> np.ndarray:
            return np.array([np.nan if u[key] is None else u[key] for u in self.updates])

        return History(
            inputs=np.stack([self.input(j) for j in range(1, k + 1)]),
            outputs=outputs,
            errors=reference[None] - outputs,
            reference=reference,
            steps=column("step"),
            predicted_error_norms=column("predicted_error_norm"),
            update_times=column("solve_time"),
            dt=self.dt,
            relative_degree=self.relative_degree,
            input_names=self.input_names,
            output_names=self.output_names,
            law=self.law,
            metadata={
                "experiment": str(self.path.resolve()),
                "config": self.config.to_json(),
                "logs": self.logs,
                "errors": self.errors,
                **self._guard_metadata(),
            },
        )

    def _guard_metadata(self) -> dict[str, Any]:
        if self.config.guard is None:
            return {}
        meta: dict[str, Any] = {
            "guard_events": [e["trial"] for e in self.guard_events],
            "step_scales": [u["scale"] for u in self.updates if u.get("scale") is not None],
        }
        if self.stopped is not None:
            meta["stopped"] = self.stopped["message"]
        return meta

    # -- creating -----------------------------------------------------------------
    @classmethod
    def create(cls, path: str | os.PathLike, config: str | os.PathLike) -> Experiment:
        """Check an experiment's TOML file and make its store with the first input.

        Parameters
        ----------
        path : str or os.PathLike
            The store's folder; it must not exist (or be empty).
        config : str or os.PathLike
            The TOML file (layout in :mod:`ilc_opt.experiment.config`).

        Returns
        -------
        Experiment
            The new store at trial 0, with ``inputs/trial_0001.csv`` (zeros,
            or the configuration's ``u0``).

        Raises
        ------
        ILCError
            With a one-line message naming the file and key, when the
            configuration, reference, ``u0`` or law is refused (nothing is
            written); :class:`~ilc_opt.ExperimentError` when ``path`` is in use.
        """
        path = Path(path)
        if path.exists() and (not path.is_dir() or any(path.iterdir())):
            raise ExperimentError(f"{path}: exists and is not empty; init never overwrites it")
        files, code = initial_files(read_config(config))
        Store.create(path, files, code)
        return cls(path)

    # -- stepping -----------------------------------------------------------------
    def step(
        self,
        measured: str | os.PathLike,
        *,
        force: bool = False,
        trial: int | None = None,
        accept_changed_code: bool = False,
    ) -> StepResult:
        """Record the log of trial ``trials + 1``, compute the next input, commit.

        Parameters
        ----------
        measured : str or os.PathLike
            The bench's CSV log of the latest trial: outputs ``y(r) ...
            y(N-1+r)``, optionally with a ``time`` column.
        force : bool
            Record a log identical to one already recorded (same bytes or
            same numbers), which is otherwise refused.
        trial : int, optional
            The trial the log was measured in; the step is refused unless it
            is the one the store waits for (``trials + 1``).
        accept_changed_code : bool
            Run although a module of the user's folder changed since init
            (or the last accepted change); the change is recorded in this
            trial's log record (``changed_code``) and becomes the reference.

        Returns
        -------
        StepResult

        Raises
        ------
        CSVFormatError
            When the log is malformed or a value exceeds its limit; nothing
            in the store changes.
        ExperimentError
            When another step is running on the store, ``trial`` is not the
            awaited one, a user module changed, the log was recorded before
            (and not ``force``), cannot be read, is not a regular file, is
            too large or has a non-finite error norm; nothing changes.
        ILCError
            When the law fails (an infeasible QP, a solver failure, an
            exception in the user's code): the store stays at the last good
            trial, with the error and a copy of the log recorded (:attr:`errors`).
        """
        with self.store.locked():
            return self._step(Path(measured), force, trial, accept_changed_code)

    def _check_awaited(self, trial: int | None) -> None:
        """Refuse a stopped experiment, and a log of another trial than the awaited one."""
        if self.stopped is not None:
            raise ExperimentError(
                f"{self.path}: stopped by the divergence guard at trial "
                f"{self.stopped['trial']} ({self.stopped['message']}); no input to run, start a "
                f"new experiment (u0 = the best trial's input)"
            )
        k = self.trials + 1
        if trial is None or trial == k:
            return
        if trial < k:
            source = self.logs[trial - 1]["source"] if trial >= 1 else None
            done = (
                f"trial {trial} is recorded already (from {source})" if source else "no such trial"
            )
            raise ExperimentError(
                f"{self.path}: --trial {trial} refused: {done}; the store waits for trial {k} "
                f"(input {self.next_input}); this log is not recorded"
            )
        raise ExperimentError(
            f"{self.path}: --trial {trial} refused: the store waits for trial {k} (input "
            f"{self.next_input}) and trial {k} is not recorded yet; this log is not recorded"
        )

    def _check_code(self, accept: bool) -> list[dict[str, str]]:
        """The user's modules changed since init (refused unless ``accept``)."""
        changed = changed_modules(self.store.state["code"])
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

    def _read_log(self, measured: Path) -> tuple[bytes, np.ndarray]:
        """The log's bytes and outputs ``(p, N)``: bounded, well-formed, within the limits."""
        rows = output_clock(self.relative_degrees, self.samples)[1]
        size = max_csv_bytes(rows, len(self.output_names) + 1)
        with reading_log(measured):
            raw = read_bounded(measured, size, "the log")
        return raw, self._outputs(raw, str(measured), limits=self.log_limits)

    def _step(self, measured: Path, force: bool, trial: int | None, accept: bool) -> StepResult:
        self._check_awaited(trial)
        changed = self._check_code(accept)
        k = self.trials + 1
        raw, y = self._read_log(measured)
        digest, data_digest = sha256(raw), sha256(np.ascontiguousarray(y).tobytes())
        for log in self.logs if not force else ():
            if digest == log["sha256"] or data_digest == log["data_sha256"]:
                raise ExperimentError(
                    f"{measured}: the same log as trial {log['trial']} (from {log['source']}); "
                    f"refused, pass --force to record it as trial {k} anyway"
                )
        reference, u = self.reference(), self.input(k)
        norms = safe_norm(reference - y, axis=1)
        norm = safe_norm(norms)
        if not np.isfinite(norm):  # only with limits near the float range; never recorded
            raise NonFiniteError(
                f"{measured}: expected a finite error norm, got ‖e‖ = {norm}; this log is not "
                f"recorded (lower the [limits] of the experiment)"
            )
        guard, decision, event = self.config.divergence_guard(), None, None
        scale, base = self.step_scale, k
        if guard is not None:  # the decision of run_trials, from the recorded norms
            decision = guard.decide([log["error_norm"] for log in self.logs] + [norm], scale)
            scale, base = decision.scale, decision.base_trial
            if decision.diverged:
                event = {**decision.event(guard), "recorded": now()}
        u_base, y_base = (u, y) if base == k else (self.input(base), self.output(base))
        stop = decision is not None and decision.stop
        result, u_next = None, None
        model = self._model()  # checked on every step, a stopping one too
        if not stop:
            law = self.config.build_law(model)
            try:
                law = self._warmed(law, model, reference)
                result = law.update(u_base, reference - y_base, y=y_base, signals={})
                u_next = np.asarray(result.u, dtype=float)
                if u_next.shape != u.shape:
                    raise DimensionError(
                        f"next input: expected shape {u.shape}, got {u_next.shape}"
                    )
                check_finite(u_next, "next input")
                if guard is not None:  # as run_trials: u_base + s (L(u_base) − u_base)
                    u_next = scaled_step(u_base, u_next, scale)
            except (Exception, SystemExit) as exc:  # the law, or the user's code in it
                self._record_failure(k, exc, raw, measured)
                message = (
                    f"trial {k}: the law {self.law!r} failed ({type(exc).__name__}: "
                    f"{one_line(exc)}); recorded in {self.path / STATE}, the store stays at "
                    f"trial {k - 1}"
                )
                if isinstance(exc, ILCError):
                    exc.args = (message,)
                    raise
                raise ExperimentError(message) from exc
        _, state = self.store.snapshot()
        state["trials"] = k
        state["logs"].append(
            {
                "trial": k,
                "source": str(measured.resolve()),
                "sha256": digest,
                "data_sha256": data_digest,
                "error_norm": norm,
                "channel_error_norms": norms.tolist(),
                "recorded": now(),
                "forced": bool(force),
                **({"changed_code": changed} if changed else {}),
            }
        )
        for entry in changed:  # accepted: the new code is the reference from now on
            if entry["sha256"] is None:
                del state["code"][entry["module"]]
            else:
                state["code"][entry["module"]] = {"file": entry["file"], "sha256": entry["sha256"]}
        files = {log_file(k): raw}
        state["files"][log_file(k)] = digest
        predicted = None
        if result is None:  # stopped: no update after this trial
            update = {"trial": k, "step": None, "predicted_error_norm": None}
            update.update(status="stopped by the divergence guard", solve_time=None)
        else:
            predicted = _finite(result.predicted_error_norm)
            update = {
                "trial": k,
                "step": _finite(result.step),
                "predicted_error_norm": predicted,
                "status": str(result.status),
                "solve_time": float(result.solve_time),
            }
            next_bytes = format_signals(u_next, self.input_names, dt=self.dt)
            files[input_file(k + 1)] = next_bytes
            state["files"][input_file(k + 1)] = sha256(next_bytes)
        if guard is not None:
            if not stop:
                update.update(base_trial=base, scale=scale)
            record = state.setdefault("guard", {"scale": 1.0, "events": []})
            record["scale"] = scale
            if event is not None:
                record["events"].append(event)
            if stop:
                state["stopped"] = {"trial": k, "message": decision.message, "recorded": now()}
        state["updates"].append(update)
        self.store.commit(state, files)
        return StepResult(
            trial=k,
            error_norms=np.array([log["error_norm"] for log in state["logs"]]),
            next_input=self.next_input,
            predicted_error_norm=predicted,
            guard_event=event,
            stopped=stop,
        )

    def _model(self) -> LinearModel:
        """The model rebuilt from its factory, refused if it is not the model of init."""
        names = (self.input_names, self.output_names, self.relative_degree)
        stored = self._read_outputs("model_check.csv", windows=False)
        return check_model(self.config.build_model(), self.config, names, stored)

    def _warmed(self, law: Any, model: LinearModel, reference: np.ndarray) -> Any:
        """``law``, a warm-started one first passed the recorded trials (results discarded)."""
        if self.law in WARM_STARTED:
            try:
                for update in self.updates:  # from the trial each update was computed from
                    j = update.get("base_trial", update["trial"])
                    y = self.output(j)
                    law.update(self.input(j), reference - y, y=y, signals={})
            except ILCError:  # these updates succeeded before; if not now, start cold
                law = self.config.build_law(model)
        return law

    def _record_failure(self, k: int, exc: BaseException, raw: bytes, measured: Path) -> None:
        _, state = self.store.snapshot()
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
            self.store.commit(state, {rel: raw})
        except ILCError as failure:  # the law's error stays the one raised
            exc.add_note(f"the failure could not be recorded: {one_line(failure)}")

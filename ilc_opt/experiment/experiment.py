"""The :class:`Experiment`: a store opened (every checksum checked), read and stepped."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ilc_opt._checks import compact_degrees, relative_degrees
from ilc_opt._imports import one_line
from ilc_opt.errors import ExperimentError, FileFormatError
from ilc_opt.experiment.config import ExperimentConfig, read_config
from ilc_opt.experiment.schema import CONFIG_SCHEMA, check
from ilc_opt.experiment.setup import CONFIG, CONFIG_FORMAT, initial_files
from ilc_opt.experiment.step import StepResult, record_step
from ilc_opt.experiment.store import Store, input_file, log_file, probe_input_file, probe_log_file
from ilc_opt.io.csv import parse_signals
from ilc_opt.lifted.ltv import channel_windows, output_clock
from ilc_opt.loop.history import History

__all__ = ["Experiment", "StepResult"]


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
        """One record per recorded trial (its source file, checksums, error norms, time)."""
        return [dict(entry) for entry in self.store.state["logs"]]

    @property
    def updates(self) -> list[dict[str, Any]]:
        """One record per recorded trial of the law's update after it (step, predicted ‖e‖, …)."""
        return [dict(entry) for entry in self.store.state["updates"]]

    @property
    def errors(self) -> list[dict[str, Any]]:
        """One record per failed step (trial, error type, one-line message, log copy, time)."""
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
    def pending_probe(self) -> dict[str, Any] | None:
        """The probe experiment the store waits for (``trial``, ``probe``, ...), or None."""
        pending = self.store.state.get("pending")
        return None if pending is None else dict(pending)

    @property
    def probe_logs(self) -> list[dict[str, Any]]:
        """One record per recorded probe experiment (``trial``, ``probe``, source, checksums)."""
        return [dict(entry) for entry in self.store.state.get("probes", [])]

    @property
    def next_input(self) -> Path | None:
        """The input file of the next experiment to run on the rig (None once stopped).

        The next trial's, or ``inputs/trial_NNNN_probe_K.csv`` when the law
        asked for probe experiment ``K`` after trial ``NNNN``.
        """
        pending = self.pending_probe
        if pending is not None:
            return self.path / probe_input_file(pending["trial"], pending["probe"])
        return None if self.stopped else self.path / input_file(self.trials + 1)

    def probe_input(self, trial: int, probe: int) -> np.ndarray:
        """The input ``(m, N)`` of probe experiment ``probe`` after ``trial``.

        Parameters
        ----------
        trial : int
            The trial the probe's update follows (1-based).
        probe : int
            The probe's number ``K`` (1-based).
        """
        return self._read(probe_input_file(trial, probe), self.input_names, 0)

    def probe_output(self, trial: int, probe: int) -> np.ndarray:
        """The recorded outputs ``(p, N)`` of probe experiment ``probe`` after ``trial``.

        Parameters
        ----------
        trial : int
            The trial whose update asked for the probe, up to ``trials``.
        probe : int
            Which of its probes: 1, 2, ... (recorded ones only).
        """
        return self._read_outputs(probe_log_file(trial, probe))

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

        def column(key: str) -> np.ndarray:  # NaN for an update still waiting for probes
            values = [np.nan if u[key] is None else u[key] for u in self.updates]
            return np.array(values + [np.nan] * (k - len(values)))

        history = History(
            inputs=np.stack([self.input(j) for j in range(1, k + 1)]),
            outputs=outputs,
            errors=reference[None] - outputs,
            reference=reference,
            betas=column("step"),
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
        probes = [(p["trial"], p["probe"]) for p in self.probe_logs]
        if probes:
            counts = [sum(t == j for t, _ in probes) for j in range(1, k + 1)]
            history.add_probes(
                [self.probe_input(*key) for key in probes],
                [self.probe_output(*key) for key in probes],
                counts,
            )
        return history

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
        probe: int | None = None,
    ) -> StepResult:
        """Record the log of trial ``trials + 1``, compute the next input, commit.

        When the law measures with probe experiments
        (:class:`~ilc_opt.ModelFreeGradientILC`), the step after a trial writes
        the input of its first probe, ``inputs/trial_NNNN_probe_1.csv``
        (:attr:`next_input`), and each following step takes a probe's log
        (checked, stored and refused as a trial's) until the law has all it
        asked for and the next trial's input is written.

        Parameters
        ----------
        measured : str or os.PathLike
            The rig's CSV log of the latest trial: outputs ``y(r) ...
            y(N-1+r)``, optionally with a ``time`` column.
        force : bool
            Record a log identical to one already recorded (same bytes or
            same numbers), which is otherwise refused.
        trial : int, optional
            The trial the log was measured in; the step is refused unless it
            is the one the store waits for (``trials + 1``, or the trial
            whose probe it waits for).
        probe : int, optional
            The probe experiment the log is of; refused unless the store
            waits for that probe.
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
            return record_step(self, Path(measured), force, trial, accept_changed_code, probe)

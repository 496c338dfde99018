"""Run ILC trial by trial: :func:`run_trials` and the :class:`History` it returns."""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._checks import (
    as_signal,
    check_finite,
    compact_degrees,
    positive_int,
    relative_degrees,
    safe_norm,
)
from .errors import DimensionError, FileFormatError, ILCError, NonFiniteError, ParameterError
from .guard import DivergenceGuard
from .laws.base import UpdateLaw
from .plant import Plant

__all__ = ["History", "run_trials"]

_FORMAT = "ilc-opt-history"
_VERSION = 1
_META_KEYS = ("dt", "input_names", "output_names", "law", "signals", "metadata")
_ARRAYS = (
    "inputs",
    "outputs",
    "errors",
    "reference",
    "steps",
    "predicted_error_norms",
    "update_times",
)


@dataclass
class History:
    """Everything measured and decided over a run of trials.

    Attributes
    ----------
    inputs : ndarray, shape (trials, m, N)
        The ILC input of each trial.
    outputs : ndarray, shape (trials, p, N)
        The measured outputs of each trial.
    errors : ndarray, shape (trials, p, N)
        ``reference − outputs``.
    reference : ndarray, shape (p, N)
        The reference tracked.
    signals : dict of str to ndarray
        Logged plant signals, each shaped ``(trials, k, N)``.
    steps, predicted_error_norms, update_times : ndarray, shape (trials,)
        Per update: the gain used, the law's predicted ``‖e_{k+1}‖`` and the
        wall time; the entry of trial ``k`` describes the update made after
        it (NaN after the last trial, or where a law reports none).
    dt : float or None
        Sample time, for time axes.
    relative_degree : int or tuple of int
        ``r`` of the plant: the outputs are ``y(r) ... y(N-1+r)``; one delay
        per output channel where they differ (output ``i`` on
        ``y_i(r_i) ... y_i(N-1+r_i)``, :attr:`relative_degrees`).
    input_names, output_names : tuple of str
    law : str
        The law's ``name``.
    metadata : dict
        Free-form JSON-serialisable notes, saved with the history.
    """

    inputs: np.ndarray
    outputs: np.ndarray
    errors: np.ndarray
    reference: np.ndarray
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    steps: np.ndarray | None = None
    predicted_error_norms: np.ndarray | None = None
    update_times: np.ndarray | None = None
    dt: float | None = None
    relative_degree: int | tuple[int, ...] = 1
    input_names: tuple[str, ...] = ()
    output_names: tuple[str, ...] = ()
    law: str = ""
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        trials = self.inputs.shape[0]
        nan = np.full(trials, np.nan)
        for name in ("steps", "predicted_error_norms", "update_times"):
            if getattr(self, name) is None:
                setattr(self, name, nan.copy())
        if not self.output_names:
            self.output_names = tuple(f"y{i}" for i in range(self.outputs.shape[1]))
        if not self.input_names:
            self.input_names = tuple(f"u{i}" for i in range(self.inputs.shape[1]))
        p = self.outputs.shape[1]
        self.relative_degree = compact_degrees(
            relative_degrees(self.relative_degree, p, "relative_degree")
        )

    @property
    def relative_degrees(self) -> tuple[int, ...]:
        """The delay ``r_i`` of each output channel, ``(p,)``."""
        return relative_degrees(self.relative_degree, self.outputs.shape[1], "relative_degree")

    @property
    def trials(self) -> int:
        """Number of trials run."""
        return self.inputs.shape[0]

    @property
    def error_norms(self) -> np.ndarray:
        """2-norm of each trial's whole error (all channels and samples), ``(trials,)``.

        Computed without overflow (finite for every finite error).
        """
        return safe_norm(self.errors.reshape(self.trials, -1), axis=1)

    @property
    def channel_error_norms(self) -> np.ndarray:
        """2-norm of each channel's error per trial, ``(trials, p)`` (without overflow)."""
        return safe_norm(self.errors, axis=2)

    def time(self, channel: int | None = None) -> np.ndarray:
        """Times of the output samples ``y_i(r_i) ... y_i(N-1+r_i)`` (indices if ``dt`` is None).

        Parameters
        ----------
        channel : int, optional
            The output channel ``i``. May be left out when every channel has
            the same relative degree.

        Returns
        -------
        ndarray, shape (N,)

        Raises
        ------
        DimensionError
            When ``channel`` is left out but the channels' delays differ, or
            it is not a channel index.
        """
        degrees = self.relative_degrees
        if channel is None:
            if len(set(degrees)) > 1:
                raise DimensionError(
                    f"time: the outputs have different relative degrees {degrees}, so "
                    f"different sample times; pass channel="
                )
            channel = 0
        if isinstance(channel, bool) or not isinstance(channel, int | np.integer):
            raise DimensionError(f"channel: expected an output index, got {channel!r}")
        if not 0 <= channel < len(degrees):
            raise DimensionError(f"channel: expected 0 ... {len(degrees) - 1}, got {channel}")
        N = self.outputs.shape[2]
        return (np.arange(N) + degrees[channel]) * (self.dt if self.dt is not None else 1.0)

    # -- plots ----------------------------------------------------------------
    def plot_convergence(self, *, baseline: Any = None, channels: bool = False, ax: Any = None):
        """Error norm against trial on a log scale; returns the matplotlib Axes.

        Parameters
        ----------
        baseline : float or sequence of float, optional
            A reference level (e.g. PID alone) drawn as a dashed line; one per
            channel when ``channels`` is true.
        channels : bool
            Plot one line per output channel instead of the total norm.
        ax : matplotlib Axes, optional
        """
        from .plotting import plot_convergence

        return plot_convergence(self, baseline=baseline, channels=channels, ax=ax)

    def plot_tracking(self, trials: Any = None, *, channels: Any = None, axes: Any = None):
        """Outputs of selected trials against the reference, one panel per channel.

        Parameters
        ----------
        trials : sequence of int, optional
            1-based trial numbers; default first, a middle one and the last.
        channels : sequence of int or str, optional
            Channels to show; default all.
        axes : sequence of matplotlib Axes, optional
        """
        from .plotting import plot_tracking

        return plot_tracking(self, trials=trials, channels=channels, axes=axes)

    # -- files ----------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> Path:
        """Write the history to one ``.npz`` file (arrays plus JSON metadata).

        The file is written to a temporary name, flushed to disk and renamed,
        so an interrupted save never leaves a half-written file under
        ``path``. Returns the path written.

        Parameters
        ----------
        path : str or os.PathLike
            The file to write, replaced if it exists; written as given (no
            ``.npz`` suffix is added). Missing parent directories are created.

        Returns
        -------
        pathlib.Path
            ``path``.
        """
        path = Path(path)
        meta = {
            "format": _FORMAT,
            "version": _VERSION,
            "dt": self.dt,
            "relative_degree": (
                self.relative_degree
                if isinstance(self.relative_degree, int)
                else list(self.relative_degree)
            ),
            "input_names": list(self.input_names),
            "output_names": list(self.output_names),
            "law": self.law,
            "signals": sorted(self.signals),
            "metadata": self.metadata,
        }
        arrays = {
            "inputs": self.inputs,
            "outputs": self.outputs,
            "errors": self.errors,
            "reference": self.reference,
            "steps": self.steps,
            "predicted_error_norms": self.predicted_error_norms,
            "update_times": self.update_times,
            **{f"signal__{k}": v for k, v in self.signals.items()},
        }
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez(fh, __metadata__=np.array(json.dumps(meta)), **arrays)
                fh.flush()
                os.fsync(fh.fileno())
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; save as open() would
            os.replace(tmp, path)
            _fsync_dir(path.parent)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> History:
        """Read a file written by :meth:`save`.

        Parameters
        ----------
        path : str or os.PathLike
            The ``.npz`` file.

        Returns
        -------
        History

        Raises
        ------
        FileNotFoundError
            When ``path`` does not exist.
        FileFormatError
            When the file is not an ilc-opt History file of this format
            version, or its metadata or arrays are incomplete.
        """
        try:
            data = np.load(path, allow_pickle=False)
        except FileNotFoundError:
            raise
        except (OSError, ValueError) as exc:
            raise FileFormatError(
                f"{path}: expected an ilc-opt History .npz file ({exc})"
            ) from None
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise FileFormatError(f"{path}: expected an ilc-opt History .npz file, got an array")
        with data:
            if "__metadata__" not in data:
                raise FileFormatError(
                    f"{path}: expected an ilc-opt History file, found no metadata"
                )
            try:
                meta = json.loads(str(data["__metadata__"]))
            except ValueError:
                raise FileFormatError(
                    f"{path}: expected JSON metadata, got unreadable text"
                ) from None
            if not isinstance(meta, dict):
                raise FileFormatError(f"{path}: expected a JSON object as metadata, got {meta!r}")
            if meta.get("format") != _FORMAT or meta.get("version") != _VERSION:
                raise FileFormatError(
                    f"{path}: expected format {_FORMAT!r} version {_VERSION}, "
                    f"got {meta.get('format')!r} version {meta.get('version')!r}"
                )
            arrays = {k: data[k] for k in data.files if k != "__metadata__"}
        keys = [k for k in _META_KEYS if k not in meta]
        if keys:
            raise FileFormatError(f"{path}: the metadata lacks the keys {keys}")
        missing = [k for k in _ARRAYS if k not in arrays]
        missing += [f"signal__{n}" for n in meta.get("signals", []) if f"signal__{n}" not in arrays]
        if missing:
            raise FileFormatError(f"{path}: the file lacks the arrays {missing}")
        signals = {name: arrays.pop(f"signal__{name}") for name in meta["signals"]}
        return cls(
            **{k: arrays[k] for k in _ARRAYS},
            signals=signals,
            dt=meta["dt"],
            relative_degree=_stored_degree(path, meta.get("relative_degree", 1)),
            input_names=tuple(meta["input_names"]),
            output_names=tuple(meta["output_names"]),
            law=meta["law"],
            metadata=meta["metadata"],
        )


def _stored_degree(path: Any, value: Any) -> int | tuple[int, ...]:
    """The relative degree of a History file: an integer, or a list of one per output."""
    if isinstance(value, list) and value and all(type(r) is int and r >= 0 for r in value):
        return tuple(value)
    if type(value) is int and value >= 0:
        return value
    raise FileFormatError(
        f"{path}: expected relative_degree to be a non-negative integer or a list of them, "
        f"got {value!r}"
    )


def _fsync_dir(folder: Path) -> None:
    """Flush a folder's entry table, so a rename survives a power cut (POSIX)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # e.g. Windows: folders cannot be opened
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def run_trials(
    plant: Plant,
    law: UpdateLaw,
    reference: Any,
    trials: int,
    u0: Any = None,
    *,
    save_to: str | os.PathLike | None = None,
    guard: DivergenceGuard | None = None,
) -> History:
    """Run ``trials`` trials of ILC and return their :class:`History`.

    Trial 1 uses ``u0`` (zeros by default); after each trial but the last the
    law computes the next input from the trial's input, error
    ``e = reference − y``, outputs and logged signals.

    Parameters
    ----------
    plant : Plant
        Runs a trial: ``plant.run(u)`` with ``u`` shaped ``(m, N)``.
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
        when a law fails part-way.
    guard : DivergenceGuard, optional
        Fall back to the best input so far (or stop) when the error grows;
        the trials where it acted are in ``metadata["guard_events"]`` and the
        step scale of every update in ``metadata["step_scales"]``.

    Raises
    ------
    ParameterError
        When ``plant`` or ``law`` is ``None`` or lacks ``run`` / ``update``.
    DimensionError
        When the reference, ``u0`` or the law's model do not fit the plant
        (sizes, or the relative degree of each output: the samples the plant
        reports), or the law constrains a signal the plant does not log
        (before any trial).
    NonFiniteError
        When a trial's outputs or a law's next input hold NaN or inf; the
        run stops there instead of learning from it.
    ILCError
        Any error of the law (an infeasible QP, a solver failure) ends the
        run: the error, re-raised with the trial number in its message,
        carries the trials so far as ``error.history`` (saved to
        ``save_to`` if given).
    """
    if plant is None or not callable(getattr(plant, "run", None)):
        raise ParameterError(
            f"plant: expected a Plant (an object with run(u), n_inputs and n_outputs), "
            f"got {plant!r}"
        )
    if law is None or not callable(getattr(law, "update", None)):
        raise ParameterError(
            f"law: expected an update law (an object with update(u, e, y, signals)), got {law!r}"
        )
    trials = positive_int(trials, "trials")
    model = getattr(law, "model", None)
    if model is not None and (model.n_inputs, model.n_outputs) != (plant.n_inputs, plant.n_outputs):
        raise DimensionError(
            f"run_trials: the law's model has {model.n_inputs} inputs and {model.n_outputs} "
            f"outputs, but the plant has {plant.n_inputs} inputs and {plant.n_outputs} outputs"
        )
    delays = relative_degrees(
        getattr(plant, "relative_degree", 1), plant.n_outputs, "plant.relative_degree"
    )
    if model is not None and model.relative_degrees != delays:
        raise DimensionError(
            f"run_trials: the plant reports its outputs on the samples of relative degrees "
            f"{delays} (output i on y_i(r_i) ... y_i(N-1+r_i)), but the law's model has "
            f"{model.relative_degrees}: its G would be shifted against the measurements"
        )
    reference = as_signal(reference, plant.n_outputs, None, "reference")
    N = reference.shape[1]
    u = np.zeros((plant.n_inputs, N)) if u0 is None else as_signal(u0, plant.n_inputs, N, "u0")
    if hasattr(law, "check_initial"):
        law.check_initial(u)  # constraint sets that cannot be met: before any trial
    if hasattr(law, "check_plant"):
        law.check_plant(plant)  # constraints on signals the plant does not log: the same
    inputs, outputs, logs, updates = [], [], [], []
    best, scale, events, scales, stopped = None, 1.0, [], [], None

    def finish() -> History:
        """The trials so far as a History, with the guard's record, saved if asked."""
        history = _history(plant, law, reference, inputs, outputs, logs, updates)
        if guard is not None:
            history.metadata.update(guard_events=events, step_scales=scales)
            if stopped is not None:
                history.metadata["stopped"] = stopped
        if save_to is not None:
            history.save(save_to)
        return history

    for k in range(1, trials + 1):
        data = plant.run(u)
        y = np.asarray(data.y, dtype=float)
        if y.shape != reference.shape:
            raise DimensionError(
                f"trial {k}: expected plant outputs of shape {reference.shape}, got {y.shape}"
            )
        try:
            check_finite(y, f"trial {k} outputs")
        except NonFiniteError as exc:
            raise NonFiniteError(f"{exc}; stopping instead of learning from it") from None
        inputs.append(u)
        outputs.append(y)
        logs.append(data.signals)
        if k == trials:
            break
        base = (u, reference - y, y, data.signals)
        norm = safe_norm(base[1])
        if guard is not None and best is not None and norm > guard.factor * best[0]:
            events.append(k)
            if guard.action == "stop":
                stopped = f"trial {k}: ‖e‖ = {norm:.4g} > {guard.factor:g} × best {best[0]:.4g}"
                break
            scale *= guard.shrink
            base = best[1]
        elif best is None or norm < best[0]:
            best = (norm, base)
        try:
            result = law.update(base[0], base[1], y=base[2], signals=base[3])
            check_finite(result.u, f"next input after trial {k} ({law.name})")
        except ILCError as exc:
            exc.history, exc.trial = finish(), k
            exc.args = (f"update after trial {k} ({law.name}) failed: {exc}", *exc.args[1:])
            raise
        u = base[0] + scale * (np.asarray(result.u, dtype=float) - base[0])
        updates.append(result)
        scales.append(scale)
    return finish()


def _history(plant, law, reference, inputs, outputs, logs, updates) -> History:
    trials = len(inputs)
    nan = np.full(trials, np.nan)
    steps, predicted, times = nan.copy(), nan.copy(), nan.copy()
    for i, res in enumerate(updates):
        steps[i] = np.nan if res.step is None else res.step
        predicted[i] = np.nan if res.predicted_error_norm is None else res.predicted_error_norm
        times[i] = res.solve_time
    names = set.intersection(*(set(s) for s in logs)) if logs else set()
    outputs_arr = np.stack(outputs)
    return History(
        inputs=np.stack(inputs),
        outputs=outputs_arr,
        errors=reference[None] - outputs_arr,
        reference=reference,
        signals={n: np.stack([s[n] for s in logs]) for n in sorted(names)},
        steps=steps,
        predicted_error_norms=predicted,
        update_times=times,
        dt=getattr(plant, "dt", None),
        relative_degree=getattr(plant, "relative_degree", 1),
        input_names=tuple(getattr(plant, "input_names", ())),
        output_names=tuple(getattr(plant, "output_names", ())),
        law=getattr(law, "name", type(law).__name__),
    )

"""The record of a run of trials: :class:`History`, saved to and loaded from one file."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ilc_opt._checks import compact_degrees, relative_degrees, safe_norm
from ilc_opt.errors import DimensionError, FileFormatError, ILCError
from ilc_opt.io.atomic import write_atomic
from ilc_opt.loop._history_file import FORMAT, VERSION, check_history, read_history
from ilc_opt.loop.records import TrialRecord, history_frame, summary_line, trial_record

__all__ = ["History"]


@dataclass(repr=False)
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
    betas, predicted_error_norms, update_times : ndarray, shape (trials,)
        Per update: the gain used, the law's predicted ``‖e_{k+1}‖`` and the
        wall time; the entry of trial ``k`` describes the update made after
        it (NaN after the last trial, or where a law reports none).
    probe_inputs : ndarray, shape (probes, m, N)
        The inputs of the probe experiments a law asked for (e.g.
        :class:`~ilc_opt.ModelFreeGradientILC`), in the order run.
    probe_outputs : ndarray, shape (probes, p, N)
        Their measured outputs.
    probe_counts : ndarray of int, shape (trials,)
        How many probes were run for the update after each trial.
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

    Raises
    ------
    DimensionError
        When the arrays do not describe one run of ``K`` trials (inputs
        ``(K, m, N)``, outputs and errors ``(K, p, N)``, reference ``(p, N)``,
        one entry per trial in the per-update arrays); the message names the array.
    ParameterError
        When an array is not real numbers or ``dt`` no positive finite number.
    ArgumentError
        When ``law``, the names, ``signals`` or ``metadata`` have the wrong type.
    """

    inputs: np.ndarray
    outputs: np.ndarray
    errors: np.ndarray
    reference: np.ndarray
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    betas: np.ndarray | None = None
    predicted_error_norms: np.ndarray | None = None
    update_times: np.ndarray | None = None
    probe_inputs: np.ndarray | None = None
    probe_outputs: np.ndarray | None = None
    probe_counts: np.ndarray | None = None
    dt: float | None = None
    relative_degree: int | tuple[int, ...] = 1
    input_names: tuple[str, ...] = ()
    output_names: tuple[str, ...] = ()
    law: str = ""
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_history(self)  # every array and field: one run of K trials
        trials = self.inputs.shape[0]
        nan = np.full(trials, np.nan)
        for name in ("betas", "predicted_error_norms", "update_times"):
            if getattr(self, name) is None:
                setattr(self, name, nan.copy())
        shape = self.inputs.shape[1:]
        if self.probe_inputs is None:
            self.probe_inputs = np.zeros((0, *shape))
        if self.probe_outputs is None:
            self.probe_outputs = np.zeros((0, *self.outputs.shape[1:]))
        if self.probe_counts is None:
            self.probe_counts = np.zeros(trials, dtype=int)
        self.probe_counts = np.asarray(self.probe_counts, dtype=int)
        if self.probe_counts.sum() != len(self.probe_inputs) or len(self.probe_inputs) != len(
            self.probe_outputs
        ):
            raise DimensionError(
                f"probes: expected {int(self.probe_counts.sum())} probe inputs and outputs "
                f"(the sum of probe_counts), got {len(self.probe_inputs)} and "
                f"{len(self.probe_outputs)}"
            )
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

    def add_probes(self, inputs: list, outputs: list, counts: list) -> None:
        """Record the probe experiments of a run (``counts``: per update, in trial order).

        Parameters
        ----------
        inputs, outputs : list of ndarray
            The probes' inputs ``(m, N)`` and outputs ``(p, N)``, in the order run.
        counts : list of int
            Probes run for the update after trial 1, 2, ... (at most one per trial).
        """
        m_shape, p_shape = self.inputs.shape[1:], self.outputs.shape[1:]
        self.probe_inputs = np.array(inputs).reshape(-1, *m_shape)
        self.probe_outputs = np.array(outputs).reshape(-1, *p_shape)
        self.probe_counts = np.zeros(self.trials, dtype=int)
        self.probe_counts[: len(counts)] = counts
        self.__post_init__()

    @property
    def experiments(self) -> int:
        """The number of experiments run on the plant (the trials and every probe)."""
        return self.trials + int(self.probe_counts.sum())

    def probes(self, trial: int) -> tuple[np.ndarray, np.ndarray]:
        """Inputs ``(k, m, N)`` and outputs ``(k, p, N)`` of the probes after ``trial``.

        Parameters
        ----------
        trial : int
            1-based trial number: the probes of the update after it.
        """
        if isinstance(trial, bool) or not isinstance(trial, int | np.integer):
            raise DimensionError(f"trial: expected a trial number, got {trial!r}")
        if not 1 <= trial <= self.trials:
            raise DimensionError(f"trial: expected 1 ... {self.trials}, got {trial}")
        start = int(self.probe_counts[: trial - 1].sum())
        stop = start + int(self.probe_counts[trial - 1])
        return self.probe_inputs[start:stop], self.probe_outputs[start:stop]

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

    @property
    def time(self) -> np.ndarray:
        """Times of the output samples ``y(r) ... y(N-1+r)``, ``(N,)`` (indices if ``dt`` is None).

        As python-control's responses have ``.time``. When the channels' delays
        differ, use :meth:`sample_times` with the channel.

        Raises
        ------
        DimensionError
            When the outputs have different relative degrees.
        """
        return self.sample_times()

    def sample_times(self, channel: int | None = None) -> np.ndarray:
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
                    f"different sample times; use sample_times(channel=i)"
                )
            channel = 0
        if isinstance(channel, bool) or not isinstance(channel, int | np.integer):
            raise DimensionError(f"channel: expected an output index, got {channel!r}")
        if not 0 <= channel < len(degrees):
            raise DimensionError(f"channel: expected 0 ... {len(degrees) - 1}, got {channel}")
        N = self.outputs.shape[2]
        return (np.arange(N) + degrees[channel]) * (self.dt if self.dt is not None else 1.0)

    # -- inspection -----------------------------------------------------------
    def __repr__(self) -> str:
        """One line: the law, trials, sizes and the first and last error norm."""
        return summary_line(self)

    def __len__(self) -> int:
        """The number of trials."""
        return self.trials

    def __getitem__(self, index: int) -> TrialRecord:
        """Trial ``index`` (0-based; ``h[-1]`` is the last) as a :class:`~ilc_opt.TrialRecord`."""
        return trial_record(self, index)

    def to_dataframe(self) -> Any:
        """The run as a ``pandas.DataFrame``, one row per trial and sample (pandas optional).

        Index ``(trial, sample)``; columns ``t``, per output ``name``,
        ``e_<name>`` and ``r_<name>``, per input ``u_<name>``.

        Raises
        ------
        ILCError
            When pandas is not installed.
        """
        return history_frame(self)

    # -- plots ----------------------------------------------------------------
    def plot_convergence(
        self,
        *,
        baseline: Any = None,
        channels: bool = False,
        ax: Any = None,
        labels: Any = None,
        unit: str | None = None,
    ):
        """Error norm against trial on a log scale; returns the matplotlib ``Axes``.

        Parameters
        ----------
        baseline : float or sequence of float, optional
            A reference level (e.g. PID alone) drawn as a dashed line; one per
            channel when ``channels`` is true.
        channels : bool
            Plot one line per output channel instead of the total norm.
        ax : matplotlib.axes.Axes, optional
        labels : mapping of str to str, optional
            Legend labels of the channels (e.g. ``{"phi": "roll φ"}``).
        unit : str, optional
            The outputs' unit, for the y axis (e.g. ``"rad"``).

        Notes
        -----
        The law's colour, marker and label are those of every study figure
        (:func:`~ilc_opt.loop.plots.law_style`); the legend sits below the axes.
        """
        from ilc_opt.loop.plots import plot_convergence

        return plot_convergence(
            self, baseline=baseline, channels=channels, ax=ax, labels=labels, unit=unit
        )

    def plot_tracking(
        self, trials: Any = None, *, channels: Any = None, axes: Any = None, labels: Any = None
    ):
        """Outputs of selected trials against the reference, one panel per channel.

        Parameters
        ----------
        trials : sequence of int, optional
            1-based trial numbers; default first, a middle one and the last.
        channels : sequence of int or str, optional
            Channels to show; default all.
        axes : sequence of matplotlib.axes.Axes, optional
        labels : mapping of str to str, optional
            Axis label of each channel, with its unit (e.g. ``{"phi": "roll φ (rad)"}``).
        """
        from ilc_opt.loop.plots import plot_tracking

        return plot_tracking(self, trials=trials, channels=channels, axes=axes, labels=labels)

    # -- files ----------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> Path:
        """Write the history to one ``.npz`` file (arrays plus JSON metadata).

        The file is written atomically (:func:`~ilc_opt.io.atomic.write_atomic`:
        a temporary file, flushed to disk and renamed), so an interrupted save
        never leaves a half-written file under ``path``.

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
            "format": FORMAT,
            "version": VERSION,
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
            "betas": self.betas,
            "predicted_error_norms": self.predicted_error_norms,
            "update_times": self.update_times,
            "probe_inputs": self.probe_inputs,
            "probe_outputs": self.probe_outputs,
            "probe_counts": self.probe_counts,
            **{f"signal__{k}": v for k, v in self.signals.items()},
        }
        path.parent.mkdir(parents=True, exist_ok=True)
        return write_atomic(
            path, lambda fh: np.savez(fh, __metadata__=np.array(json.dumps(meta)), **arrays)
        )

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
            version, is cut or corrupted, holds an object array or a header
            claiming more bytes than it holds (refused before anything is
            allocated), or its metadata or arrays are incomplete or do not
            describe one run: inputs ``(K, m, N)``, outputs and errors
            ``(K, p, N)``, reference ``(p, N)``, one gain, prediction, time and
            probe count per trial, ``dt`` finite positive or ``None``, ``law``
            a string, the names lists of strings (the message names the field).
        """
        kwargs = read_history(path)
        try:
            return cls(**kwargs)
        except ILCError as exc:  # the arrays disagree (probe counts, relative degrees)
            raise FileFormatError(f"{path}: {exc}") from None

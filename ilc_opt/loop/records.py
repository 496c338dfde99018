"""Views of a :class:`~ilc_opt.History`: one trial as a small record, a one-line summary,
and the whole run as a pandas table (pandas optional)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ilc_opt.errors import DimensionError, ILCError

if TYPE_CHECKING:  # pragma: no cover
    from ilc_opt.loop.history import History

__all__ = ["TrialRecord", "history_frame", "summary_line", "trial_record"]


@dataclass(frozen=True, repr=False)
class TrialRecord:
    """One trial of a :class:`~ilc_opt.History` (``history[k]``).

    Attributes
    ----------
    trial : int
        Its 1-based number.
    u, y, e : ndarray, shape (m, N), (p, N), (p, N)
        Its ILC input, measured outputs and error ``reference − y``.
    error_norm : float
        ``‖e‖₂`` over all channels and samples.
    beta, predicted_error_norm, update_time : float
        Of the update made after it (NaN after the last trial).
    signals : dict of str to ndarray
        Its logged signals, each ``(k, N)``.
    """

    trial: int
    u: np.ndarray
    y: np.ndarray
    e: np.ndarray
    error_norm: float
    beta: float
    predicted_error_norm: float
    update_time: float
    signals: dict[str, np.ndarray] = field(default_factory=dict)

    def __repr__(self) -> str:
        return (
            f"TrialRecord(trial={self.trial}, ‖e‖={self.error_norm:.4g}, β={self.beta:.4g}, "
            f"u{self.u.shape}, y{self.y.shape}, signals={sorted(self.signals)})"
        )


def trial_record(history: History, index: Any) -> TrialRecord:
    """``history[index]``: the trial at 0-based ``index`` (negative counts from the end)."""
    n = history.trials
    if isinstance(index, bool) or not isinstance(index, int | np.integer):
        raise DimensionError(
            f"History index: expected an integer trial index (0 ... {n - 1}, or negative "
            f"from the end), got {index!r}"
        )
    k = int(index) + n if index < 0 else int(index)
    if not 0 <= k < n:
        raise IndexError(f"History index: expected -{n} ... {n - 1} ({n} trials), got {index}")
    return TrialRecord(
        trial=k + 1,
        u=history.inputs[k],
        y=history.outputs[k],
        e=history.errors[k],
        error_norm=float(history.error_norms[k]),
        beta=float(history.betas[k]),
        predicted_error_norm=float(history.predicted_error_norms[k]),
        update_time=float(history.update_times[k]),
        signals={name: value[k] for name, value in history.signals.items()},
    )


def summary_line(history: History) -> str:
    """``History(law=..., trials=..., N=..., ‖e‖ first → last)``: one line, no arrays."""
    _, p, N = history.outputs.shape
    m = history.inputs.shape[1]
    norms = history.error_norms
    err = f"‖e‖ {norms[0]:.4g} → {norms[-1]:.4g}" if len(norms) else "no trials"
    law = history.law or "?"
    return f"History(law={law!r}, trials={history.trials}, N={N}, m={m}, p={p}, {err})"


def history_frame(history: History) -> Any:
    """The run as a ``pandas.DataFrame``: one row per trial and sample.

    Index ``(trial, sample)``; columns ``t`` (when every output shares its
    relative degree), per output ``name`` its measurement, ``e_<name>`` its
    error and ``r_<name>`` the reference, per input ``u_<name>``.

    Raises
    ------
    ILCError
        When pandas is not installed (it is optional: ``pip install pandas``).
    """
    try:
        import pandas as pd
    except ImportError:
        raise ILCError(
            "History.to_dataframe: pandas is not installed (it is optional); "
            "`pip install pandas`, or use the arrays history.outputs, .errors, .inputs"
        ) from None
    trials, _, N = history.outputs.shape
    index = pd.MultiIndex.from_product(
        [np.arange(1, trials + 1), np.arange(N)], names=["trial", "sample"]
    )
    columns: dict[str, np.ndarray] = {}
    if len(set(history.relative_degrees)) == 1:
        columns["t"] = np.tile(history.time, trials)
    for i, name in enumerate(history.output_names):
        columns[name] = history.outputs[:, i].reshape(-1)
        columns[f"e_{name}"] = history.errors[:, i].reshape(-1)
        columns[f"r_{name}"] = np.tile(history.reference[i], trials)
    for i, name in enumerate(history.input_names):
        columns[f"u_{name}"] = history.inputs[:, i].reshape(-1)
    return pd.DataFrame(columns, index=index)

"""What a constrained law's bounds measure on a trial: functions of a
:class:`~ilc_opt.constraints.rows.PosedBounds`.

How far predicted signals pass their bounds (:func:`violation`), how far a
prediction and a measurement disagree (:func:`disagreement`), and how far a
rate limit's linearisation is from the limit itself (:func:`linearization_error`):
the checks the constrained laws' sequences of QPs stop on. Each reads the bounds
through their public methods (``bands``, ``logged``, ``values``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ilc_opt.constraints.rows import PosedBounds

__all__ = ["disagreement", "linearization_error", "violation"]


def violation(
    posed: PosedBounds, y: np.ndarray | None, signals: dict[str, np.ndarray] | None
) -> dict[str, float]:
    """How far predicted outputs and signals pass their bounds and rate limits.

    Each value is the largest violation of that signal's rows (in their
    units), divided by the width of the band (``upper − lower``; 1 where
    either side is infinite); a rate limit's violation is
    ``|Δ_t φ(v)| − rate`` at the same prediction, relative to the band
    of ``φ`` (``φ(upper) − φ(lower)``). Zero or negative: every bound holds.

    Parameters
    ----------
    posed : PosedBounds
        The bounds, on the models the predictions come from.
    y : ndarray (p, N) or None
        Predicted outputs (needed when they are bounded).
    signals : dict of str to ndarray or None
        Predicted signals (needed for the signal constraints).

    Returns
    -------
    dict of str to float
        ``"y"`` (when bounded) and one entry per constraint name.
    """
    out: dict[str, float] = {}
    for i, c in enumerate((None, *posed.signal_bounds)):
        if c is None:
            if not posed.bounds.bounds_outputs or y is None:
                continue
            name, v = "y", np.asarray(y, dtype=float)
        else:
            if not signals or c.signal not in signals:
                continue
            N = np.shape(signals[c.signal])[-1]
            name, v = c.name, posed.values(c, posed.logged(c, signals, N))
        _, lo, hi = posed.bands(v.shape[1])[i + 1]
        width = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
        width = np.where(width > 0, width, 1.0)
        worst = float(np.max(np.maximum(lo - v, v - hi) / width))
        rate = None if c is None else c.rate_bound(v.shape[1])
        if rate is not None:
            phi, _ = c.rated(v)
            band = c.rated(hi)[0] - c.rated(lo)[0] if np.all(np.isfinite(width)) else None
            band = np.ones_like(phi) if band is None else np.where(band > 0, band, 1.0)
            over = (np.abs(np.diff(phi, axis=1)) - rate) / band[:, 1:]
            worst = max(worst, float(np.max(over)))
        out[name] = worst
    return out


def disagreement(
    posed: PosedBounds,
    y_a: np.ndarray | None,
    s_a: dict[str, np.ndarray],
    y_b: np.ndarray | None,
    s_b: dict[str, np.ndarray],
) -> float:
    """Largest difference of the bounded rows between two predictions, relative to the band.

    The rows are the outputs (when bounded) and ``T s + c`` of every
    constraint; each difference is divided by the width of its band
    (``upper − lower``; 1 where either side is infinite).

    Parameters
    ----------
    posed : PosedBounds
        The bounds, on the models the predictions come from.
    y_a, y_b : ndarray (p, N) or None
        Outputs of the two predictions.
    s_a, s_b : dict of str to ndarray
        Their constrained signals.

    Returns
    -------
    float
    """
    worst = 0.0
    for i, c in enumerate((None, *posed.signal_bounds)):
        if c is None:
            if not posed.bounds.bounds_outputs or y_a is None or y_b is None:
                continue
            diff = np.asarray(y_a) - np.asarray(y_b)
        else:
            T, _ = c.transform()
            diff = T @ (np.asarray(s_a[c.signal]) - np.asarray(s_b[c.signal]))
        _, lo, hi = posed.bands(diff.shape[1])[i + 1]
        width = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
        width = np.where(width > 0, width, 1.0)
        worst = max(worst, float(np.max(np.abs(diff) / width)))
    return worst


def linearization_error(
    posed: PosedBounds, base: dict[str, np.ndarray], new: dict[str, np.ndarray]
) -> float:
    """How far a ``rate_of`` linearised at ``base`` is from the exact one at ``new``.

    For each constraint with ``rate_of``, the largest
    ``|Δ_t (φ(v̄) + φ'(v̄) (v − v̄)) − Δ_t φ(v)|`` with ``v̄`` the rows at
    ``base`` and ``v`` those at ``new``, relative to the band of ``φ`` as in
    :func:`violation`; 0 without such constraints. A QP posed about
    ``base`` whose solution is ``new`` solved the exact rate limit when
    this is 0.

    Parameters
    ----------
    posed : PosedBounds
        The bounds, on the models the predictions come from.
    base, new : dict of str to ndarray
        Signals at the linearisation point and at the solution.

    Returns
    -------
    float
    """
    worst = 0.0
    for i, c in enumerate(posed.signal_bounds, 1):
        if c.rate is None or c.rate_of is None:
            continue
        N = np.shape(new[c.signal])[-1]
        vb = posed.values(c, posed.logged(c, base, N))
        v = posed.values(c, posed.logged(c, new, N))
        phi_b, slope = c.rated(vb)
        phi, _ = c.rated(v)
        lin = phi_b + slope * (v - vb)
        _, lo, hi = posed.bands(N)[i + 1]
        band = c.rated(hi)[0] - c.rated(lo)[0] if np.all(np.isfinite(hi - lo)) else None
        band = np.ones_like(phi) if band is None else np.where(band > 0, band, 1.0)
        gap = np.abs(np.diff(lin - phi, axis=1)) / band[:, 1:]
        worst = max(worst, float(np.max(gap)))
    return worst

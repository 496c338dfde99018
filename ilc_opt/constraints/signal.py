"""A bound (and rate limit) on a logged signal of the closed loop: :class:`SignalConstraint`.

Used by :class:`~ilc_opt.constraints.rows.PosedBounds`, which turns it into rows
of the constrained laws' QP.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ilc_opt._checks import check_finite
from ilc_opt.errors import DimensionError, ParameterError
from ilc_opt.systems.linear import LinearModel

__all__ = ["SignalConstraint", "per_sample_bound"]


def per_sample_bound(value: Any, rows: int, N: int, name: str, fill: float) -> np.ndarray:
    """A bound given as ``None``, a scalar, one value per row or a ``(rows, N)`` array."""
    if value is None:
        return np.full((rows, N), fill)
    arr = np.asarray(value, dtype=float)
    if np.any(np.isnan(arr)):
        raise DimensionError(f"{name}: expected numbers or ±inf, got NaN")
    if arr.ndim == 0:
        return np.full((rows, N), float(arr))
    if arr.shape == (rows,):
        return np.repeat(arr[:, None], N, axis=1)
    if arr.shape == (rows, N):
        return arr
    raise DimensionError(
        f"{name}: expected a scalar, {rows} values or shape ({rows}, {N}), got shape {arr.shape}"
    )


@dataclass(frozen=True)
class SignalConstraint:
    """Bounds ``lower ≤ T s + c ≤ upper`` (and a rate limit) on a logged signal ``s``.

    With ``v(t) = T s(t) + c``, the constraint is, at every sample ``t`` of the
    next trial::

        lower ≤ v(t) ≤ upper,     |φ(v(t+1)) − φ(v(t))| ≤ rate(t),

    with ``φ`` the identity unless ``rate_of`` gives another (elementwise)
    function, e.g. ``φ(v) = sqrt(v)`` for a slew limit on rotor speeds when
    ``v`` holds their squares.

    Parameters
    ----------
    signal : str
        Name of the logged signal (a key of the plant's ``TrialData.signals``),
        shaped ``(q, N)``, e.g. ``"u_total"``.
    model : LinearModel
        Discrete model from the ILC signal to ``s``. Column ``i`` of the logged
        signal must be the sample ``s(r_s + i)``, where ``r_s`` is this model's
        own relative degree (``r = 0`` for a signal logged with each input
        sample, like ``u_total``; the outputs of the law's model may have
        another), because the prediction ``s_k + G_s Δu`` uses the lifted
        ``G_s`` of this model on that grid.
    lower, upper : float, array_like or None
        Bounds on ``T s + c``: a scalar, one value per row or ``(rows, N)``.
    matrix : array_like, optional
        ``T``, shape ``(rows, q)``; identity by default.
    offset : array_like, optional
        ``c``, shape ``(rows,)``; zero by default.
    label : str
        A name for messages.
    rate : float or array_like, optional
        Bound on ``|φ(v(t+1)) − φ(v(t))|``, non-negative: a scalar, one value
        per row or ``(rows, N-1)``.
    rate_of : callable, optional
        ``rate_of(v) -> (φ(v), φ'(v))``, both ``(rows, N)``, elementwise. The
        QP takes the rate limit linearised at the prediction ``v̄`` about
        which it is posed, ``φ(v) ≈ φ(v̄) + φ'(v̄) (v − v̄)`` (the last trial,
        or the current iterate of a :class:`~ilc_opt.NonlinearPrediction`,
        where it converges to the exact limit); ``None`` is ``φ(v) = v``,
        which is linear.
    """

    signal: str
    model: LinearModel
    lower: Any = None
    upper: Any = None
    matrix: Any = None
    offset: Any = None
    label: str = ""
    rate: Any = None
    rate_of: Any = None

    @property
    def name(self) -> str:
        """``label`` or, without one, ``signal``: the name used in messages."""
        return self.label or self.signal

    def transform(self) -> tuple[np.ndarray, np.ndarray]:
        """``(T, c)`` with defaults filled in and shapes checked."""
        q = self.model.n_outputs
        T = np.eye(q) if self.matrix is None else np.atleast_2d(np.asarray(self.matrix, float))
        if T.shape[1] != q:
            raise DimensionError(
                f"{self.name}: matrix must have {q} columns (the signal's "
                f"channels), got shape {T.shape}"
            )
        c = np.zeros(T.shape[0]) if self.offset is None else np.asarray(self.offset, float)
        if c.shape != (T.shape[0],):
            raise DimensionError(
                f"{self.name}: offset must have {T.shape[0]} values, got {c.shape}"
            )
        check_finite(T, "matrix")
        check_finite(c, "offset")
        return T, c

    def rate_bound(self, N: int) -> np.ndarray | None:
        """The rate bound ``(rows, N-1)`` for trials of ``N`` samples; ``None`` without one.

        Parameters
        ----------
        N : int
            Samples per trial.

        Raises
        ------
        ParameterError
            When it is negative or NaN.
        DimensionError
            When it has the wrong shape.
        """
        if self.rate is None:
            return None
        rows = self.transform()[0].shape[0]
        bound = per_sample_bound(self.rate, rows, N - 1, f"{self.name}.rate", np.inf)
        if np.any(bound < 0):
            raise ParameterError(f"{self.name}.rate: expected non-negative bounds, got {self.rate}")
        return bound

    def rated(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(φ(v), φ'(v))`` at the constrained rows ``v`` (identity without ``rate_of``).

        Parameters
        ----------
        values : ndarray, shape (rows, N)
            ``v = T s + c``.

        Returns
        -------
        tuple of ndarray
            ``φ(v)`` and ``φ'(v)``, each ``(rows, N)``.
        """
        if self.rate_of is None:
            return values, np.ones_like(values)
        phi, slope = (np.asarray(a, dtype=float) for a in self.rate_of(values))
        if phi.shape != values.shape or slope.shape != values.shape:
            raise DimensionError(
                f"{self.name}.rate_of: expected two arrays of shape {values.shape}, got "
                f"{phi.shape} and {slope.shape}"
            )
        return phi, slope

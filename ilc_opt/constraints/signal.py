"""A bound (and rate limit) on a logged signal of the closed loop: :class:`SignalConstraint`.

Used by :class:`~ilc_opt.constraints.rows.PosedBounds`, which turns it into rows
of the constrained laws' QP.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ilc_opt._checks import check_finite
from ilc_opt.constraints._values import bound_array, check_pair, rate_bound, real_numbers
from ilc_opt.errors import ArgumentError, DimensionError, ParameterError
from ilc_opt.systems.linear import LinearModel, require_model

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
    model : LinearModel or control system
        Discrete model from the ILC signal to ``s`` (a python-control system
        is converted). Column ``i`` of the logged signal must be the sample
        ``s(r_s + i)``, where ``r_s`` is this model's own relative degree
        (``r = 0`` for a signal logged with each input sample, like
        ``u_total``; the outputs of the law's model may have another),
        because the prediction ``s_k + G_s Δu`` uses the lifted ``G_s`` of
        this model on that grid.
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

    Raises
    ------
    ArgumentError
        When ``signal`` is no non-empty string, ``label`` no string,
        ``rate_of`` not callable, or a bound, ``matrix`` or ``offset`` not
        numbers.
    ModelError
        When ``model`` is no discrete :class:`~ilc_opt.LinearModel` or
        python-control system (:class:`~ilc_opt.ParameterError` for ``None``).
    BoundsError
        When a bound or ``rate`` holds NaN, or ``rate`` a negative value.
    InfeasibleError
        When ``lower`` holds ``+inf``, ``upper`` ``-inf``, or ``lower > upper``.
    DimensionError
        When ``matrix`` does not have one column per channel of the signal,
        ``offset`` one value per row of ``matrix``, or a bound or ``rate``
        one row per constrained row.
    NonFiniteError
        When ``matrix`` or ``offset`` hold NaN or inf.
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

    def __post_init__(self) -> None:
        if not isinstance(self.signal, str) or not self.signal:
            raise ArgumentError(
                f"signal: expected the name of a logged signal (a non-empty string), "
                f"got {self.signal!r}"
            )
        if not isinstance(self.label, str):
            raise ArgumentError(f"label: expected a string, got {self.label!r}")
        # A python-control system is converted as a law's model is; a non-model refused.
        object.__setattr__(self, "model", require_model(self.model, f"{self.name}.model"))
        if self.rate_of is not None and not callable(self.rate_of):
            raise ArgumentError(
                f"{self.name}.rate_of: expected a callable v -> (phi(v), phi'(v)) or None, "
                f"got {self.rate_of!r}"
            )
        rows = self.transform()[0].shape[0]
        low, high, rate = (
            None if value is None else self._rows(bound_array(value, f"{self.name}.{key}"), rows)
            for key, value in (("lower", self.lower), ("upper", self.upper), ("rate", self.rate))
        )
        check_pair(low, high, f"{self.name}.lower", f"{self.name}.upper")
        rate_bound(rate, f"{self.name}.rate")

    def _rows(self, bound: np.ndarray, rows: int) -> np.ndarray:
        """``bound`` when it is a scalar or has one row per constrained row."""
        if bound.ndim and bound.shape[0] != rows:
            raise DimensionError(
                f"{self.name}: expected a bound with {rows} rows (a scalar, {rows} values or "
                f"({rows}, N)), got shape {bound.shape}"
            )
        return bound

    @property
    def name(self) -> str:
        """``label`` or, without one, ``signal``: the name used in messages."""
        return self.label or self.signal

    def transform(self) -> tuple[np.ndarray, np.ndarray]:
        """``(T, c)`` with defaults filled in and shapes checked."""
        q = self.model.n_outputs
        T = np.eye(q) if self.matrix is None else np.atleast_2d(real_numbers(self.matrix, "matrix"))
        if T.shape[1] != q:
            raise DimensionError(
                f"{self.name}: matrix must have {q} columns (the signal's "
                f"channels), got shape {T.shape}"
            )
        c = np.zeros(T.shape[0]) if self.offset is None else real_numbers(self.offset, "offset")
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
        values : ndarray, shape (k, N)
            ``v = T s + c``.

        Returns
        -------
        tuple of ndarray
            ``φ(v)`` and ``φ'(v)``, each ``(rows, N)``.
        """
        if self.rate_of is None:
            return values, np.ones_like(values)
        pair = self.rate_of(values)
        if not isinstance(pair, tuple | list) or len(pair) != 2:
            raise ArgumentError(
                f"{self.name}.rate_of: expected it to return (phi(v), phi'(v)), got "
                f"{type(pair).__name__}"
            )
        phi, slope = (real_numbers(a, f"{self.name}.rate_of(v)") for a in pair)
        if phi.shape != values.shape or slope.shape != values.shape:
            raise DimensionError(
                f"{self.name}.rate_of: expected two arrays of shape {values.shape}, got "
                f"{phi.shape} and {slope.shape}"
            )
        return phi, slope

"""The checks of a bound's numbers, shared by :class:`~ilc_opt.Bounds` and signal constraints.

A bound is a scalar, one value per channel (``(rows,)``) or one per sample
(``(rows, N)``), of numbers or ``±inf`` (a free side); a pair ``low ≤ high``
must be satisfiable wherever it can be compared before ``N`` is known.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ilc_opt._checks import real_array
from ilc_opt.errors import (
    ArgumentError,
    BoundsError,
    DimensionError,
    InfeasibleError,
    ParameterError,
)


def real_numbers(value: Any, key: str) -> np.ndarray:
    """``value`` as a float array; not numbers (text, ``True``, complex): an ArgumentError."""
    if isinstance(value, bool | np.bool_):
        raise ArgumentError(f"{key}: expected a number or an array of numbers, got {value!r}")
    try:
        return real_array(value, key)
    except DimensionError:
        raise
    except ParameterError as exc:
        raise ArgumentError(str(exc)) from None


def bound_array(value: Any, key: str) -> np.ndarray:
    """``value`` as a read-only float array of at most two axes, numbers or ±inf (no NaN)."""
    arr = real_numbers(value, key)
    if np.isnan(arr).any():
        raise BoundsError(f"{key}: expected numbers or ±inf, got NaN")
    if arr.ndim > 2:
        raise DimensionError(
            f"{key}: expected a scalar, one value per channel or (channels, samples), got "
            f"shape {arr.shape}"
        )
    arr = arr.copy()
    arr.setflags(write=False)
    return arr


def rate_bound(value: np.ndarray | None, key: str) -> None:
    """Refuse a negative rate bound (``|Δ| ≤ rate`` then holds for nothing)."""
    if value is not None and np.any(value < 0):
        raise BoundsError(f"{key}: expected non-negative rate bounds, got {value}")


def check_pair(low: np.ndarray | None, high: np.ndarray | None, kl: str, kh: str) -> None:
    """Refuse bounds ``low ≤ high`` that no signal can meet or that cannot describe one signal.

    Raises
    ------
    InfeasibleError
        When ``low`` holds ``+inf``, ``high`` holds ``-inf``, or ``low > high``.
    DimensionError
        When their shapes differ other than ``(rows,)`` against ``(rows, N)``.
    """
    _reachable(low, kl, np.inf, "lower")
    _reachable(high, kh, -np.inf, "upper")
    _comparable(low, high, kl, kh)
    _ordered(low, high, kl, kh)


def _reachable(bound: np.ndarray | None, key: str, never: float, side: str) -> None:
    """Refuse a lower bound of ``+inf`` or an upper bound of ``-inf``: no number meets it."""
    if bound is None:
        return
    hit = np.argwhere(np.atleast_1d(bound) == never)
    if hit.size:
        where = tuple(int(i) for i in hit[0])
        raise InfeasibleError(
            f"{key}: {side} bound {never:g}{f' at index {where}' if bound.ndim else ''}: "
            f"expected a number or {-never:g} (unbounded); no input can meet it"
        )


def _comparable(low: np.ndarray | None, high: np.ndarray | None, kl: str, kh: str) -> None:
    """Refuse a pair of bounds whose shapes cannot describe the same signal.

    A scalar fits anything, and ``(rows,)`` fits ``(rows, N)`` (one value per
    channel against one per sample); other shapes must be equal.
    """
    if low is None or high is None or not low.ndim or not high.ndim or low.shape == high.shape:
        return
    if {low.ndim, high.ndim} == {1, 2} and low.shape[0] == high.shape[0]:
        return
    raise DimensionError(
        f"{kl}/{kh}: expected shapes that fit each other (equal, or the same rows: (rows,) "
        f"and (rows, N)), got {low.shape} and {high.shape}"
    )


def _ordered(low: np.ndarray | None, high: np.ndarray | None, kl: str, kh: str) -> None:
    """Refuse ``low > high`` where both are given and their shapes can be compared now."""
    if low is None or high is None:
        return
    if low.ndim and high.ndim and low.shape != high.shape:
        return  # (rows,) against (rows, N): PosedBounds compares them once N is known
    lo, hi = (np.atleast_1d(a) for a in np.broadcast_arrays(low, high))
    crossed = np.argwhere(lo > hi)
    if crossed.size:
        where = tuple(int(i) for i in crossed[0])
        lo, hi = lo[where], hi[where]
        where = where if low.ndim or high.ndim else ()
        raise InfeasibleError(
            f"{kl}/{kh}: expected lower <= upper, got a lower bound {lo:g} that exceeds "
            f"upper bound {hi:g}"
            f"{f' at index {where}' if where else ''}; no input can meet it"
        )

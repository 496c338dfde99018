"""Input validation shared by the whole package (never ``assert``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .errors import DimensionError, NonFiniteError, ParameterError


def as_signal(value: object, channels: int | None, samples: int | None, name: str) -> np.ndarray:
    """Return ``value`` as a finite float array shaped ``(channels, samples)``.

    A 1-D array is accepted when ``channels == 1``. ``None`` for a size means
    "any".
    """
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 1 and channels == 1:
        arr = arr[np.newaxis, :]
    if arr.ndim != 2:
        raise DimensionError(
            f"{name}: expected a 2-D array shaped (channels, N), got {arr.ndim}-D "
            f"with shape {arr.shape}"
        )
    want = (
        channels if channels is not None else arr.shape[0],
        samples if samples is not None else arr.shape[1],
    )
    if arr.shape != want:
        raise DimensionError(f"{name}: expected shape {want}, got {arr.shape}")
    check_finite(arr, name)
    return arr


def as_vector(value: object, size: int, name: str) -> np.ndarray:
    """Return ``value`` as a finite float vector of length ``size``."""
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (size,):
        raise DimensionError(f"{name}: expected {size} values, got shape {arr.shape}")
    check_finite(arr, name)
    return arr


def per_channel(value: object, channels: int, name: str) -> np.ndarray:
    """Broadcast a scalar or a length-``channels`` sequence to a vector."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(channels, float(arr))
    return as_vector(arr, channels, name)


def check_finite(arr: np.ndarray, name: str) -> None:
    """Raise :class:`NonFiniteError` if ``arr`` holds NaN or inf."""
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(np.atleast_1d(arr)))[0]
        raise NonFiniteError(
            f"{name}: expected finite values, got {np.atleast_1d(arr)[tuple(bad)]} "
            f"at index {tuple(int(i) for i in bad)}"
        )


def positive_int(value: object, name: str) -> int:
    """Return ``value`` as a positive ``int``."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value <= 0:
        raise ParameterError(f"{name}: expected a positive integer, got {value!r}")
    return int(value)


def positive_float(value: object, name: str) -> float:
    """Return ``value`` as a positive finite ``float``."""
    if isinstance(value, bool):
        raise ParameterError(f"{name}: expected a positive number, got {value!r}")
    try:
        out = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ParameterError(f"{name}: expected a positive number, got {value!r}") from None
    if not np.isfinite(out) or out <= 0:
        raise ParameterError(f"{name}: expected a positive finite number, got {value!r}")
    return out


def weight_matrix(
    value: Any, size: int, name: str, *, definite: bool
) -> tuple[np.ndarray, float | None]:
    """A weight as a symmetric ``(size, size)`` matrix, plus its value if it was a scalar.

    A scalar must be positive; a matrix symmetric and positive definite
    (``definite``) or positive semi-definite.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(
            f"{name}: expected a positive number or a ({size}, {size}) matrix, got {value!r}"
        ) from None
    if arr.ndim == 0:
        scalar = positive_float(float(arr), name)
        return scalar * np.eye(size), scalar
    if arr.shape != (size, size):
        raise DimensionError(
            f"{name}: expected a positive scalar or a ({size}, {size}) matrix, got shape "
            f"{arr.shape} (for per-channel weights pass np.diag(weights))"
        )
    check_finite(arr, name)
    asym = float(np.max(np.abs(arr - arr.T)))
    if asym > 1e-12 * max(1.0, float(np.max(np.abs(arr)))):
        raise ParameterError(
            f"{name}: expected a symmetric matrix, got max |{name} − {name}ᵀ| = {asym:.3g}"
        )
    arr = 0.5 * (arr + arr.T)
    low = float(np.linalg.eigvalsh(arr)[0])
    scale = max(float(np.max(np.abs(arr))), np.finfo(float).tiny)
    if definite and low <= 0:
        raise ParameterError(
            f"{name}: expected a positive definite matrix, got smallest eigenvalue {low:.3g}"
        )
    if not definite and low < -1e-12 * scale:
        raise ParameterError(
            f"{name}: expected a positive semi-definite matrix, got smallest eigenvalue {low:.3g}"
        )
    arr.setflags(write=False)
    return arr, None

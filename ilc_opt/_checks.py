"""Input validation shared by the whole package (never ``assert``)."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from ilc_opt.errors import ArgumentError, DimensionError, NonFiniteError, ParameterError


def real_array(value: object, name: str) -> np.ndarray:
    """Return ``value`` as a float array, refusing what numpy would convert silently or obscurely.

    ``None``, strings and complex numbers raise :class:`ParameterError` (numpy
    would give NaN, a bare ``ValueError``, or drop the imaginary part with
    only a warning); nested sequences of different lengths (a ragged array)
    raise :class:`DimensionError`.
    """
    if value is None:
        raise ParameterError(f"{name}: expected an array of real numbers, got None")
    if isinstance(value, bool | np.bool_):
        raise ParameterError(f"{name}: expected a number or an array of numbers, got {value!r}")
    if isinstance(value, str | bytes):
        raise ParameterError(f"{name}: expected an array of real numbers, got the string {value!r}")
    try:
        arr = np.asarray(value)
    except ValueError:
        raise DimensionError(
            f"{name}: expected a rectangular array of numbers, got nested sequences of "
            f"different lengths"
        ) from None
    if np.iscomplexobj(arr):
        raise ParameterError(
            f"{name}: expected real numbers, got a complex array (dtype {arr.dtype}); "
            f"pass its real part (.real) if that is what is meant"
        )
    if arr.dtype.kind in "US":
        raise ParameterError(
            f"{name}: expected an array of real numbers, got text (e.g. {str(arr.flat[-1])!r})"
        )
    if arr.dtype.kind not in "biuf":
        for x in arr.flat:
            if isinstance(x, list | tuple | np.ndarray):
                raise DimensionError(
                    f"{name}: expected a rectangular array of numbers, got nested sequences "
                    f"of different lengths"
                )
            if isinstance(x, complex | np.complexfloating):
                raise ParameterError(f"{name}: expected real numbers, got the complex value {x!r}")
            if not isinstance(x, bool | int | float | np.bool_ | np.integer | np.floating):
                raise ParameterError(f"{name}: expected an array of real numbers, got {x!r}")
    return arr.astype(float, copy=False)


def as_signal(value: object, channels: int | None, samples: int | None, name: str) -> np.ndarray:
    """Return ``value`` as a finite float array shaped ``(channels, samples)``.

    A 1-D array is accepted when ``channels == 1``. ``None`` for a size means
    "any".
    """
    arr = real_array(value, name)
    if arr.ndim == 1 and channels == 1:
        arr = arr[np.newaxis, :]
    if arr.ndim != 2:
        raise DimensionError(
            f"{name}: expected a 2-D array shaped (channels, N), got {arr.ndim}-D "
            f"with shape {arr.shape}"
        )
    if not _fits(arr.shape, channels, samples):
        raise DimensionError(
            f"{name}: expected shape ({_size(channels, 'channels')}, {_size(samples, 'N')}) "
            f"(channels, samples), got {arr.shape}{_transpose_hint(arr.shape, channels, samples)}"
        )
    check_finite(arr, name)
    return arr


def _size(value: int | None, symbol: str) -> str:
    return symbol if value is None else str(value)


def _fits(shape: tuple[int, ...], channels: int | None, samples: int | None) -> bool:
    return (channels is None or shape[0] == channels) and (samples is None or shape[1] == samples)


def _transpose_hint(shape: tuple[int, ...], channels: int | None, samples: int | None) -> str:
    """``"; its transpose (.T) fits"`` when the transposed array has the expected shape."""
    if not _fits(shape[::-1], channels, samples):
        return ""
    return f": one row per channel, one column per sample; pass its transpose (.T), {shape[::-1]}"


def as_vector(value: object, size: int, name: str) -> np.ndarray:
    """Return ``value`` as a finite float vector of length ``size``."""
    arr = real_array(value, name).reshape(-1)
    if arr.shape != (size,):
        raise DimensionError(f"{name}: expected {size} values, got shape {arr.shape}")
    check_finite(arr, name)
    return arr


def per_channel(value: object, channels: int, name: str) -> np.ndarray:
    """Broadcast a scalar or a length-``channels`` sequence to a vector."""
    arr = real_array(value, name)
    if arr.ndim == 0:
        arr = np.full(channels, float(arr))
    return as_vector(arr, channels, name)


def safe_norm(x: Any, axis: int | tuple[int, ...] | None = None) -> Any:
    """Euclidean norm ``s ‖x / s‖`` with ``s = max |x|``, so that it cannot overflow.

    ``np.linalg.norm`` squares the entries first: an error of ``1e200`` gives
    ``inf``. Scaling by the largest magnitude keeps every finite input
    finite (the result overflows only when the norm itself exceeds the
    largest float).

    Parameters
    ----------
    x : array_like
        Real numbers.
    axis : int or tuple of int, optional
        Axes to reduce; all by default (then a ``float`` is returned).
    """
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return 0.0 if axis is None else np.linalg.norm(x, axis=axis)
    s = np.max(np.abs(x), axis=axis, keepdims=True)
    safe = np.where((s > 0) & np.isfinite(s), s, 1.0)
    y = x / safe
    with np.errstate(over="ignore"):  # only when the norm itself exceeds the float range
        out = np.sqrt(np.sum(y * y, axis=axis, keepdims=True)) * safe  # a reduction, not BLAS
    out = np.where(np.isfinite(s), out, s)
    return float(out.reshape(())) if axis is None else np.squeeze(out, axis=axis)


def relative_degrees(value: object, channels: int, name: str) -> tuple[int, ...]:
    """A relative degree as one non-negative ``int`` per output channel.

    ``value`` is one integer (every channel) or a sequence of ``channels`` integers.
    """
    items = value if isinstance(value, list | tuple | np.ndarray) else [value] * channels
    if len(items) != channels:
        raise DimensionError(
            f"{name}: expected one relative degree per output ({channels}), got {len(items)}: "
            f"{value!r}"
        )
    for r in items:
        if isinstance(r, bool) or not isinstance(r, int | np.integer) or r < 0:
            raise ParameterError(
                f"{name}: expected non-negative integers (one per output or one for all), "
                f"got {value!r}"
            )
    return tuple(int(r) for r in items)


def compact_degrees(degrees: tuple[int, ...]) -> int | tuple[int, ...]:
    """One ``int`` when every channel shares its relative degree, else the tuple."""
    return degrees[0] if len(set(degrees)) == 1 else tuple(degrees)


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


def name_tuple(value: object, what: str) -> tuple[str, ...]:
    """``value`` as a tuple of names: a sequence of strings, never one string (its letters)."""
    if isinstance(value, str | bytes) or not isinstance(value, list | tuple | np.ndarray):
        raise ArgumentError(f"{what}: expected a sequence of names (strings), got {value!r}")
    names = tuple(value)
    bad = [n for n in names if not isinstance(n, str)]
    if bad:
        raise ArgumentError(f"{what}: expected names (strings), got {bad[0]!r}")
    return tuple(str(n) for n in names)


def file_path(value: Any, name: str) -> Any:
    """``value`` when it names a file: a non-empty ``str`` or an ``os.PathLike``."""
    if not isinstance(value, str | os.PathLike) or not os.fspath(value):
        raise ArgumentError(f"{name}: expected a file path (str or os.PathLike), got {value!r}")
    return value


def flag(value: object, name: str) -> bool:
    """Return ``value`` when it is a ``bool`` (or NumPy's): a switch is never a truthy object."""
    if not isinstance(value, bool | np.bool_):
        raise ArgumentError(f"{name}: expected True or False, got {value!r}")
    return bool(value)


def positive_float(value: object, name: str) -> float:
    """Return ``value`` as a positive finite ``float`` (a text, even ``"1.0"``, is refused)."""
    if isinstance(value, bool | np.bool_ | str | bytes):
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
    arr = real_array(value, name)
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


def per_sample_matrices(A: np.ndarray, B: Any, C: Any, D: Any) -> tuple[np.ndarray, ...]:
    """Per-sample matrices, each ``(T, rows, cols)``; 2-D ones are repeated over ``T``."""
    T, n, n2 = A.shape
    if n != n2:
        raise DimensionError(f"A: expected per-sample square matrices (T, n, n), got {A.shape}")

    def stack(M: Any, rows: int | None, cols: int | None, name: str) -> np.ndarray:
        M = real_array(M, name)
        if M.ndim == 2:
            M = np.broadcast_to(M, (T, *M.shape)).copy()
        if M.ndim != 3 or M.shape[0] != T:
            raise DimensionError(
                f"{name}: expected (T={T}, rows, cols) or one matrix, got {M.shape}"
            )
        if (rows is not None and M.shape[1] != rows) or (cols is not None and M.shape[2] != cols):
            raise DimensionError(f"{name}: expected ({T}, {rows}, {cols}), got {M.shape}")
        return M

    B = stack(B, n, None, "B")
    C = stack(C, None, n, "C")
    p, m = C.shape[1], B.shape[2]
    D = np.zeros((T, p, m)) if D is None else stack(D, p, m, "D")
    return A, B, C, D


def short(value: Any) -> str:
    """A value for a ``repr``: numbers as they are, arrays by shape (never their entries)."""
    if isinstance(value, np.ndarray):
        if value.ndim == 0:
            return f"{float(value):g}"
        if value.ndim == 2 and value.shape[0] == value.shape[1] and value.size:
            c = float(value[0, 0])
            if np.array_equal(value, c * np.eye(value.shape[0])):
                return f"{c:g}·I"
        return f"array{value.shape}"
    if isinstance(value, float):
        return f"{value:g}"
    if callable(value) and hasattr(value, "__qualname__"):
        return value.__qualname__
    text = repr(value)
    return text if len(text) <= 80 else f"{type(value).__name__}(...)"

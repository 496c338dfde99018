"""Per-sample (time-varying) weights of the norm-optimal laws, and point-to-point weights.

A weight is either constant (a positive scalar or a ``(size, size)`` matrix,
:func:`~ilc_opt._checks.weight_matrix`) or per sample: an array ``(size, N)``
(a diagonal weight per channel and sample) or ``(N, size, size)`` (a matrix
per sample). On the lifted vectors (time-major, :func:`~ilc_opt.to_lifted`)
a per-sample weight ``W_t`` is the block-diagonal ``W̄ = diag(W_0, ..., W_(N−1))``.
"""

from __future__ import annotations

from collections.abc import Mapping
from numbers import Integral
from typing import Any

import numpy as np

from ilc_opt._checks import check_finite, positive_int, real_array, weight_matrix
from ilc_opt.errors import DimensionError, ParameterError

__all__ = ["point_to_point", "sample_weight", "weigh", "weight_samples"]


def sample_weight(
    value: Any, size: int, name: str, *, definite: bool
) -> tuple[np.ndarray, float | None]:
    """A weight as a ``(size, size)`` matrix or an ``(N, size, size)`` stack, plus its scalar.

    A scalar or a ``(size, size)`` matrix is constant (:func:`~ilc_opt._checks.weight_matrix`;
    a ``(size, size)`` array is always read as a matrix, so a per-sample weight with
    ``N = size`` is passed as ``(N, size, size)``). An array ``(size, N)`` holds the
    diagonal per sample; ``(N, size, size)`` a symmetric matrix per sample. Every
    per-sample weight is positive definite (``definite``) or semi-definite at every sample.

    Returns
    -------
    weight : ndarray, shape (size, size) or (N, size, size)
        Read-only.
    scalar : float or None
        The value of a scalar weight, else ``None``.
    """
    arr = real_array(value, name)
    if arr.ndim == 0 or arr.shape == (size, size):
        return weight_matrix(value, size, name, definite=definite)
    expected = (
        f"a positive scalar, a ({size}, {size}) matrix, a ({size}, N) weight per channel and "
        f"sample or an (N, {size}, {size}) matrix per sample"
    )
    if arr.ndim == 2 and arr.shape[0] == size and arr.shape[1] > 0:
        check_finite(arr, name)
        low = float(arr.min())
        if (definite and low <= 0) or low < 0:
            what = "positive" if definite else "non-negative"
            raise ParameterError(
                f"{name}: expected {what} weights per channel and sample, got minimum {low:.3g}"
            )
        stack = np.zeros((arr.shape[1], size, size))
        stack[:, np.arange(size), np.arange(size)] = arr.T
    elif arr.ndim == 3 and arr.shape[1:] == (size, size) and arr.shape[0] > 0:
        check_finite(arr, name)
        asym = float(np.max(np.abs(arr - arr.transpose(0, 2, 1))))
        if asym > 1e-12 * max(1.0, float(np.max(np.abs(arr)))):
            raise ParameterError(
                f"{name}: expected a symmetric matrix per sample, got max |{name} − {name}ᵀ| = "
                f"{asym:.3g}"
            )
        stack = 0.5 * (arr + arr.transpose(0, 2, 1))
        low_t = np.linalg.eigvalsh(stack)[:, 0]
        t = int(np.argmin(low_t))
        scale = max(float(np.max(np.abs(stack))), np.finfo(float).tiny)
        if (definite and low_t[t] <= 0) or low_t[t] < -1e-12 * scale:
            what = "positive definite" if definite else "positive semi-definite"
            raise ParameterError(
                f"{name}: expected a {what} matrix at every sample, got smallest eigenvalue "
                f"{low_t[t]:.3g} at sample {t}"
            )
    else:
        raise DimensionError(f"{name}: expected {expected}, got shape {arr.shape}")
    stack.setflags(write=False)
    return stack, None


def weigh(W: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``W x`` per sample for a signal ``x`` ``(size, N)``: ``W x`` or ``[W_t x(t)]_t``."""
    if W.ndim == 2:
        return W @ x
    return np.einsum("tab,bt->at", W, x)


def weight_samples(W: np.ndarray, N: int, name: str, shape: tuple[int, ...]) -> None:
    """Raise a :class:`~ilc_opt.DimensionError` when a per-sample ``W`` is not for ``N`` samples.

    ``shape`` is the shape the user gave, named in the message.
    """
    if W.ndim == 3 and W.shape[0] != N:
        raise DimensionError(
            f"{name}: a per-sample weight given with shape {shape} holds {W.shape[0]} samples, "
            f"but the trial has N={N} (expected {name} for {N} samples)"
        )


def _indices(value: Any, N: int, what: str) -> list[int]:
    """The sample indices of one output, each an integer in ``[0, N)``, at least one."""
    if isinstance(value, str | bytes) or not hasattr(value, "__iter__"):
        raise ParameterError(f"{what}: expected a list of sample indices, got {value!r}")
    items = list(value)
    if not items:
        raise ParameterError(f"{what}: expected at least one sample index, got an empty list")
    out = []
    for k in items:
        if isinstance(k, bool) or not isinstance(k, Integral):
            raise ParameterError(f"{what}: expected integer sample indices, got {k!r}")
        if not 0 <= int(k) < N:
            raise ParameterError(f"{what}: expected sample indices in [0, {N - 1}], got {int(k)}")
        out.append(int(k))
    return out


def point_to_point(N: int, samples: Any, p: int = 1, weight: float = 1.0) -> np.ndarray:
    """The ``(p, N)`` error weight of point-to-point ILC: ``weight`` at the given samples, else 0.

    Passed as ``Q`` to :class:`~ilc_opt.NormOptimalILC`, only the error at these
    samples is penalised (Freeman, Cai, Rogers and Lewin 2011), so the input is
    free to spend as little effort as it can elsewhere::

        Q_t = weight · diag(1[t ∈ T_1], ..., 1[t ∈ T_p]).

    Parameters
    ----------
    N : int
        Samples per trial, positive.
    samples : list of int, list of lists of int, or dict
        The sample indices ``T_c`` in ``[0, N)``: one list for every output, a list of
        ``p`` lists (one per output), or a dict output index → list (outputs it does
        not name get no weight).
    p : int
        Number of outputs, positive.
    weight : float
        The weight at the points, positive.

    Returns
    -------
    ndarray, shape (p, N)

    Raises
    ------
    ParameterError
        An index not an integer or outside ``[0, N)``, an empty list, an output
        index outside ``[0, p)``, or a non-positive weight.
    DimensionError
        A list of lists whose length is not ``p``.

    References
    ----------
    C. T. Freeman, Z. Cai, E. Rogers, P. L. Lewin, "Iterative learning control for
    multiple point-to-point tracking application", IEEE Trans. Control Systems
    Technology 19(3), 590–600, 2011.
    """
    N, p = positive_int(N, "N"), positive_int(p, "p")
    w = float(weight_matrix(weight, 1, "weight", definite=True)[0][0, 0])
    if isinstance(samples, Mapping):
        if not samples:
            raise ParameterError("samples: expected at least one output, got an empty dict")
        per_output: dict[int, Any] = {}
        for c, idx in samples.items():
            if isinstance(c, bool) or not isinstance(c, Integral) or not 0 <= int(c) < p:
                raise ParameterError(f"samples: expected output indices in [0, {p - 1}], got {c!r}")
            per_output[int(c)] = idx
    else:
        items = (
            list(samples)
            if hasattr(samples, "__iter__") and not isinstance(samples, str | bytes)
            else None
        )
        if items is None:
            raise ParameterError(f"samples: expected a list of sample indices, got {samples!r}")
        nested = bool(items) and all(
            hasattr(k, "__iter__") and not isinstance(k, str | bytes) for k in items
        )
        if nested:
            if len(items) != p:
                raise DimensionError(
                    f"samples: expected one list of indices per output (p={p}), got {len(items)}"
                )
            per_output = dict(enumerate(items))
        else:
            per_output = dict.fromkeys(range(p), items)
    Q = np.zeros((p, N))
    for c, idx in per_output.items():
        Q[c, _indices(idx, N, f"samples (output {c})")] = w
    return Q

"""Discrete LTI filters for the filter-based laws: conversion, time-domain use, frequency response.

A filter is a discrete, time-invariant :class:`~ilc_opt.LinearModel`
(python-control's ``StateSpace`` and ``TransferFunction`` are converted).
It acts on a whole recorded signal *from rest*: ``y(t) = Σ_{k ≤ t} h_k v(t − k)``
with the Markov parameters ``h_0 = D, h_k = C A^(k-1) B`` (its own relative
degree plays no part: the time grid is the signal's).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ilc_opt.errors import ModelError
from ilc_opt.systems.linear import LinearModel

__all__ = [
    "as_filter",
    "filter_response",
    "grid_realization",
    "minimal",
    "run_filter",
    "series",
    "unit_circle_poles",
]


def as_filter(value: Any, what: str) -> LinearModel:
    """``value`` as a discrete LTI :class:`~ilc_opt.LinearModel`.

    Parameters
    ----------
    value : LinearModel or object
        The filter: a ``LinearModel``, or python-control's ``StateSpace`` or
        ``TransferFunction`` (python-control, optional, is imported only to
        convert a ``TransferFunction``).
    what : str
        Its name, for messages.

    Raises
    ------
    ModelError
        When ``value`` is not one of these, is continuous, or is time-varying.
    """
    if isinstance(value, LinearModel):
        model = value
    elif all(hasattr(value, k) for k in ("A", "B", "C", "D")) or (
        hasattr(value, "num") and hasattr(value, "den")
    ):
        model = LinearModel.from_statespace(value)  # as every model is taken (require_model)
    else:
        raise ModelError(
            f"{what}: expected a scalar, a gain matrix or a discrete LTI filter (LinearModel, "
            f"control.StateSpace or control.TransferFunction), got {type(value).__name__}"
        )
    if model.dt is None:
        raise ModelError(f"{what}: expected a discrete filter (a sample time dt), got continuous")
    if model.is_time_varying:
        raise ModelError(f"{what}: expected a time-invariant filter, got a time-varying model")
    return model


def transposed(model: LinearModel) -> LinearModel:
    """The system ``(Aᵀ, Cᵀ, Bᵀ, Dᵀ)``, whose Markov parameters are ``h_kᵀ``."""
    return LinearModel(model.A.T, model.C.T, model.B.T, model.D.T, model.dt)


def run_filter(model: LinearModel, v: np.ndarray) -> np.ndarray:
    """``y(t) = Σ_{k ≤ t} h_k v(t − k)``: the filter's response from rest, ``(outputs, N)``."""
    return model.simulate(v)[1]


def filter_response(model: LinearModel, omega: np.ndarray, radius: Any = 1.0) -> np.ndarray:
    """``H(z) = C (z I − A)⁻¹ B + D`` at ``z = radius e^{jω}`` (rad/sample), ``(n, p, m)``."""
    z = np.asarray(radius) * np.exp(1j * np.asarray(omega, dtype=float))
    n = model.n_states
    if n == 0:  # a static gain
        return np.broadcast_to(model.D, (len(z), *model.D.shape)).astype(complex)
    B = np.broadcast_to(model.B, (len(z), *model.B.shape))
    X = np.linalg.solve(z[:, None, None] * np.eye(n) - model.A[None], B)
    return np.einsum("pn,knm->kpm", model.C, X) + model.D[None]


def unit_circle_poles(model: LinearModel, omega: np.ndarray) -> np.ndarray:
    """Where ``e^{jω}`` is a pole of ``model`` (to rounding), ``(n,)`` of bool."""
    z = np.exp(1j * np.asarray(omega, dtype=float))
    if model.n_states == 0:  # a static gain has no poles
        return np.zeros(len(z), dtype=bool)
    M = z[:, None, None] * np.eye(model.n_states) - model.A[None]
    smallest = np.linalg.svd(M, compute_uv=False)[:, -1]
    return smallest <= 1e-10 * max(1.0, float(np.linalg.norm(model.A, 2)))


def grid_realization(model: LinearModel) -> LinearModel:
    """The model on the ILC time grid as a proper system ``(A, B, C_s, D̃)``: ``z^(r_i)`` row ``i``.

    On the grid ``y_i(r_i) ... y_i(N-1+r_i)`` the outputs are
    ``y_s(t) = C_s x(t) + D̃ u(t)``, row ``i`` of ``C_s`` that of ``C A^(r_i)``
    and row ``i`` of the decoupling matrix ``D̃`` that of ``C A^(r_i - 1) B``
    (``D`` when ``r_i = 0``): ``z^r C (zI − A)⁻¹ B = C A^(r−1) B +
    C A^r (zI − A)⁻¹ B`` when ``C A^k B = 0`` for ``k < r − 1``. Its Markov
    parameters are the blocks ``g_k`` of the lifted ``G`` (paper eq 20).
    """
    A, B, C, D = model.A, model.B, model.C, model.D
    Cs, Ds = np.empty_like(C), np.empty_like(D)
    for i, r in enumerate(model.relative_degrees):
        Cs[i] = C[i] @ np.linalg.matrix_power(A, r)
        Ds[i] = D[i] if r == 0 else C[i] @ np.linalg.matrix_power(A, r - 1) @ B
    return LinearModel(A, B, Cs, Ds, model.dt)


def series(first: LinearModel, second: LinearModel) -> LinearModel:
    """``second · first``: ``first``'s outputs into ``second``'s inputs, states ``[x_1; x_2]``."""
    n1, n2 = first.n_states, second.n_states
    A = np.block(
        [[first.A, np.zeros((n1, n2))], [second.B @ first.C, second.A]],
    )
    B = np.vstack([first.B, second.B @ first.D])
    C = np.hstack([second.D @ first.C, second.C])
    return LinearModel(A, B, C, second.D @ first.D, first.dt)


def _controllable(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, tol: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, C)`` on its controllable subspace, by the orthogonal staircase.

    Each step takes the SVD of the block that drives the states not yet
    reached (``B``, then the sub-diagonal block of ``A`` just formed) and
    rotates those states so that its range comes first; singular values
    below ``tol[0]`` (of ``B``) or ``tol[1]`` (of a block of ``A``) count as
    zero (P. Van Dooren, "The generalized
    eigenstructure problem in linear system theory", IEEE Trans. Automat.
    Control 26(1), 1981).
    """
    n = A.shape[0]
    T, k, Z = np.eye(n), 0, B
    while k < n:
        U, s, _ = np.linalg.svd(Z, full_matrices=True)
        r = int((s > tol[0 if k == 0 else 1]).sum())
        if r == 0:
            break
        P = np.eye(n)
        P[k:, k:] = U
        A, T = P.T @ A @ P, T @ P
        Z, k = A[k + r :, k : k + r], k + r
    return A[:k, :k], (T.T @ B)[:k], (C @ T)[:, :k]


def minimal(model: LinearModel, rtol: float = 1e-10) -> LinearModel:
    """``model`` without its uncontrollable and unobservable modes: the same transfer function.

    The controllable part (:func:`_controllable`), then the observable part
    of that (the same on the transposed system). A coupling below ``rtol``
    times ``‖B‖`` (``‖C‖``) or ``‖A‖`` counts as none: the modes of a
    filter's pole that cancels a model's zero, as an inverse's do, go, so
    ``L G`` is evaluated without the rounding of ``|L| |G| ≫ |L G|``.
    """
    A, B, C = model.A, model.B, model.C
    # the scales of the system as given: a part that rounding alone couples is judged by them
    scale = rtol * max(float(np.linalg.norm(A, 2)), 1.0)
    tol_in = (rtol * float(np.linalg.norm(B, 2)), scale)
    tol_out = (rtol * float(np.linalg.norm(C, 2)), scale)
    if A.shape[0]:
        A, B, C = _controllable(A, B, C, tol_in)
    if A.shape[0]:
        At, Ct, Bt = _controllable(A.T, C.T, B.T, tol_out)
        A, B, C = At.T, Bt.T, Ct.T
    return LinearModel(A, B, C, model.D, model.dt)

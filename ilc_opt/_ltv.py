"""Lifted operators of time-varying models: ``G v``, ``Gᵀ w``, free response, dense ``G``.

For ``x(t+1) = A_t x(t) + B_t u(t)``, ``y(t) = C_t x(t) + D_t u(t)`` the
block ``(i, j)`` of ``G`` is the response ``h(r+i, j)`` at output sample
``s = r + i`` to an impulse at input sample ``j``::

    h(s, j) = C_s A_(s-1) ... A_(j+1) B_j   (s > j),     h(j, j) = D_j.

A trial of ``N`` samples reads the matrices of samples ``0 ... N-1+r``, so
the model must hold at least ``N + r`` of them.
"""

from __future__ import annotations

import numpy as np

from ._sweep import StateSweep
from .errors import DimensionError
from .linear import LinearModel


def _horizon(model: LinearModel, N: int, r: int) -> int:
    need = N + r
    if model.horizon < need:
        raise DimensionError(
            f"time-varying model: a trial of N={N} samples with relative degree {r} needs "
            f"matrices for {need} samples, the model has {model.horizon}"
        )
    return need


def dense(model: LinearModel, N: int, r: int) -> np.ndarray:
    """The dense lifted ``G`` (``(N p, N m)``), one output sample at a time."""
    T = _horizon(model, N, r)
    A, B, C, D = model.matrices(T)
    n, m, p = model.n_states, model.n_inputs, model.n_outputs
    G = np.zeros((N, p, N, m))
    psi = np.zeros((0, n, m))  # psi[j] = A_(s-1) ... A_(j+1) B_j for j < s
    for s in range(N + r):
        i = s - r
        if i >= 0:
            cols = min(s, N)
            if cols:
                G[i, :, :cols, :] = np.einsum("pn,jnm->pjm", C[s], psi[:cols])
            if s < N:
                G[i, :, s, :] += D[s]
        psi = np.concatenate([np.einsum("ab,jbm->jam", A[s], psi), B[s][None]], axis=0)
    return G.reshape(N * p, N * m)


class TimeVaryingLifted:
    """Forward and adjoint sweeps of a time-varying model over ``N`` samples."""

    def __init__(self, model: LinearModel, N: int, r: int) -> None:
        self.model, self.N, self.r = model, N, r
        T = _horizon(model, N, r)
        A, B, C, D = model.matrices(T)
        self._C, self._D = C, D
        self.steps = S = max(N + r - 1, N)  # states x(1) ... x(S)
        self._forward = StateSweep(A[:S], B[:S], S)
        if len(A) < S + 1:  # r = 0: sample S is never seen (λ(S) = 0, w̃(S) = 0)
            A = np.concatenate([A, np.zeros((1, *A.shape[1:]))])
            C = np.concatenate([C, np.zeros((1, *C.shape[1:]))])
        # λ(j) = A_(j+1)ᵀ λ(j+1) + C_(j+1)ᵀ w̃(j+1), run for j = S-1 down to 0.
        idx = np.arange(S, 0, -1)
        self._adjoint = StateSweep(A[idx].transpose(0, 2, 1), C[idx].transpose(0, 2, 1), S)

    def _outputs(self, x_all: np.ndarray, v: np.ndarray | None) -> np.ndarray:
        """``y(r) ... y(N-1+r)`` from states ``x(0) ... x(S)`` (and inputs if ``r = 0``)."""
        N, r = self.N, self.r
        y = np.einsum("tpn,nt->pt", self._C[r : r + N], x_all[:, r : r + N])
        if r == 0 and v is not None:
            y = y + np.einsum("tpm,mt->pt", self._D[:N], v)
        return y

    def _states(self, x0: np.ndarray, v: np.ndarray) -> np.ndarray:
        padded = np.zeros((self.model.n_inputs, self.steps))
        padded[:, : self.N] = v
        X = self._forward(x0, padded)
        return np.concatenate([x0[:, None], X], axis=1)

    def matvec(self, v: np.ndarray) -> np.ndarray:
        """``G v`` for ``v`` shaped ``(m, N)``."""
        return self._outputs(self._states(np.zeros(self.model.n_states), v), v)

    def free_response(self, x0: np.ndarray) -> np.ndarray:
        """The response to ``x0`` with zero input."""
        return self._outputs(self._states(x0, np.zeros((self.model.n_inputs, self.N))), None)

    def rmatvec(self, w: np.ndarray) -> np.ndarray:
        """``Gᵀ w`` for ``w`` shaped ``(p, N)`` on the output samples."""
        N, r, S = self.N, self.r, self.steps
        p = self.model.n_outputs
        wt = np.zeros((p, S + 1))  # w̃(s) = w(s - r) at s = r ... N-1+r
        wt[:, r : r + N] = w
        lam_rev = self._adjoint(np.zeros(self.model.n_states), wt[:, S:0:-1])
        lam = lam_rev[:, ::-1]  # λ(0) ... λ(S-1)
        B = self.model.matrices(N)[1]
        out = np.einsum("tnm,nt->mt", B, lam[:, :N])
        if r == 0:
            out = out + np.einsum("tpm,pt->mt", self._D[:N], w)
        return out


def output_factors(model: LinearModel, N: int) -> tuple[np.ndarray, np.ndarray | None]:
    """Per-sample maps from the states to the shifted outputs.

    For ``r ≥ 1``: ``M_i = C_(r+i) A_(r+i-1) ... A_(i+1)`` with
    ``y(r+i) = M_i x(i+1)`` (the inputs ``u(i+1) ... u(r+i-1)`` do not reach
    ``y(r+i)`` because ``h_1 ... h_(r-1)`` vanish); returns ``(M, None)``.
    For ``r = 0``: ``(C_i, D_i)`` with ``y(i) = C_i x(i) + D_i u(i)``. Each is
    stacked ``(N, rows, cols)``; a constant model gives broadcast views.
    """
    r = model.relative_degree
    A, _, C, D = model.matrices(N + r)
    if r == 0:
        return C[:N], D[:N]
    M = C[r : r + N]
    for k in range(1, r):
        M = np.einsum("ipn,ink->ipk", M, A[r - k : r - k + N])
    return M, None

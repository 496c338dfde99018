"""Compiled linear recursions ``x(t+1) = A_t x(t) + B_t u(t)`` over a whole trial.

One CasADi ``mapaccum`` call runs the N steps in compiled code, so no Python
loop runs per sample; the same sweep run with transposed matrices on
time-reversed data gives the adjoint (time-reversed) simulation used for
``Gᵀ w``. Constant matrices are compiled into the step; per-sample matrices
(time-varying models) are fed as data columns.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

# Above this state dimension a dense matrix product (MX) beats scalar SX graphs.
_SX_MAX_STATES = 40


def columns(M: np.ndarray) -> np.ndarray:
    """Per-sample matrices ``(T, r, c)`` as data columns ``(r c, T)`` (column-major,
    as ``casadi.reshape`` reads them back)."""
    T = M.shape[0]
    return np.ascontiguousarray(M.transpose(0, 2, 1).reshape(T, -1).T)


class StateSweep:
    """``(x0, U) -> X`` with ``X[:, t] = x(t+1)`` for ``t = 0..N-1``.

    Parameters
    ----------
    A, B : ndarray
        ``(n, n)`` and ``(n, m)`` constant matrices, or ``(N, n, n)`` and
        ``(N, n, m)`` per-sample ones (``A_t``, ``B_t`` for ``t = 0..N-1``).
    N : int
        Steps per call.
    """

    def __init__(self, A: np.ndarray, B: np.ndarray, N: int) -> None:
        n, m = B.shape[-2:]
        sym = ca.SX if n <= _SX_MAX_STATES else ca.MX
        x, u = sym.sym("x", n), sym.sym("u", m)
        self.n, self.m, self.N = n, m, N
        self._data: list[ca.DM] = []
        if A.ndim == 2 and B.ndim == 2:
            step = ca.Function("step", [x, u], [ca.mtimes(ca.DM(A), x) + ca.mtimes(ca.DM(B), u)])
        else:
            At = np.broadcast_to(A, (N, n, n)) if A.ndim == 2 else A[:N]
            Bt = np.broadcast_to(B, (N, n, m)) if B.ndim == 2 else B[:N]
            a, b = sym.sym("a", n * n), sym.sym("b", n * m)
            nxt = ca.mtimes(ca.reshape(a, n, n), x) + ca.mtimes(ca.reshape(b, n, m), u)
            step = ca.Function("step", [x, u, a, b], [nxt])
            self._data = [ca.DM(columns(At)), ca.DM(columns(Bt))]
        self._run = step.mapaccum("sweep", N)

    def __call__(self, x0: np.ndarray, U: np.ndarray) -> np.ndarray:
        args = [ca.DM(np.asarray(x0, float).reshape(-1)), ca.DM(np.asarray(U, float))]
        out = self._run(*args, *self._data)
        return np.asarray(out).reshape(self.n, self.N)

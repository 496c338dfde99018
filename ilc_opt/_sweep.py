"""Compiled linear recursions ``x(t+1) = A x(t) + B u(t)`` over a whole trial.

One CasADi ``mapaccum`` call runs the N steps in compiled code, so no Python
loop runs per sample; the same sweep run with ``Aᵀ`` on time-reversed data
gives the adjoint (time-reversed) simulation used for ``Gᵀ w``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

# Above this state dimension a dense matrix product (MX) beats scalar SX graphs.
_SX_MAX_STATES = 40


class StateSweep:
    """``(x0, U) -> X`` with ``X[:, t] = x(t+1)`` for ``t = 0..N-1``."""

    def __init__(self, A: np.ndarray, B: np.ndarray, N: int) -> None:
        n, m = B.shape
        sym = ca.SX if n <= _SX_MAX_STATES else ca.MX
        x, u = sym.sym("x", n), sym.sym("u", m)
        step = ca.Function("step", [x, u], [ca.mtimes(ca.DM(A), x) + ca.mtimes(ca.DM(B), u)])
        self._run = step.mapaccum("sweep", N)
        self.n, self.m, self.N = n, m, N

    def __call__(self, x0: np.ndarray, U: np.ndarray) -> np.ndarray:
        out = self._run(ca.DM(np.asarray(x0, float).reshape(-1)), ca.DM(np.asarray(U, float)))
        return np.asarray(out).reshape(self.n, self.N)

"""Linear recursions ``x(t+1) = A_t x(t) + B_t u(t)`` over a whole trial, in compiled chunks.

The step runs in fixed-size CasADi chunks (:class:`~ilc_opt._jit.Chunked`),
so no Python loop runs per sample and no function of the trial length is
built. The adjoint (time-reversed) recursion ``μ(t) = A_tᵀ μ(t+1) + B_tᵀ w(t)``
used for ``Gᵀ w`` is the same step with transposed matrices run over the
samples in reverse, reading the same per-sample data (no reversed or
transposed copies). Constant matrices are compiled into the step; per-sample
matrices (time-varying models) are fed as data, one row per sample.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ilc_opt._jit import Chunked

# Above this state dimension a dense matrix product (MX) beats scalar SX graphs.
_SX_MAX_STATES = 40


def symbols(n: int) -> type:
    """The CasADi symbol type of a step with ``n`` states: scalar ``SX`` up to 40, else ``MX``."""
    return ca.SX if n <= _SX_MAX_STATES else ca.MX


def sample_matrix(v: ca.SX | ca.MX, rows: int, cols: int, transpose: bool = False):
    """The matrix ``M_t`` (or ``M_tᵀ``) of one data row ``v``: ``M_t`` ``(rows, cols)``
    flattened in numpy (C) order, i.e. ``M_t.reshape(-1)`` of a ``(T, rows, cols)`` stack."""
    Mt = ca.reshape(v, cols, rows)  # CasADi reads column-major: this is M_tᵀ
    return Mt if transpose else Mt.T


def flat(M: np.ndarray) -> np.ndarray:
    """A ``(T, rows, cols)`` stack as time-major data rows ``(T, rows cols)`` (a view if it can)."""
    return np.ascontiguousarray(M).reshape(M.shape[0], -1)


class StateSweep:
    """``(x0, U) -> X`` with ``X[:, t] = x(t+1)`` for ``t = 0..N-1`` (or the adjoint).

    Parameters
    ----------
    A, B : ndarray
        ``(n, n)`` and ``(n, m)`` constant matrices, or ``(T, n, n)`` and
        ``(T, n, m)`` per-sample ones (``A_t``, ``B_t``), ``T ≥ N``.
    adjoint : bool
        Run ``x ← A_tᵀ x + B_tᵀ u(t)`` over ``t = N-1, ..., 0`` instead; ``B``
        is then ``(k, n)`` (or ``(T, k, n)``) and ``U`` has ``k`` rows, and
        ``X[:, t]`` is the state after sample ``t``.
    jit : bool, optional
        As :class:`~ilc_opt._jit.Chunked`.
    """

    def __init__(
        self, A: np.ndarray, B: np.ndarray, *, adjoint: bool = False, jit: bool | None = None
    ) -> None:
        n = A.shape[-1]
        rows, cols = B.shape[-2:]
        m = rows if adjoint else cols
        sym = symbols(n)
        x, u = sym.sym("x", n), sym.sym("u", m)
        self.n, self.m, self.adjoint = n, m, adjoint
        self._data: list[np.ndarray] = []
        if A.ndim == 2 and B.ndim == 2:
            At, Bt = (A.T, B.T) if adjoint else (A, B)
            nxt = ca.mtimes(ca.DM(At), x) + ca.mtimes(ca.DM(Bt), u)
            step = ca.Function("step", [x, u], [nxt])
        else:
            T = max(len(M) for M in (A, B) if M.ndim == 3)
            A3 = np.broadcast_to(A, (T, n, n)) if A.ndim == 2 else A
            B3 = np.broadcast_to(B, (T, rows, cols)) if B.ndim == 2 else B
            a, b = sym.sym("a", n * n), sym.sym("b", rows * cols)
            At = sample_matrix(a, n, n, adjoint)
            Bt = sample_matrix(b, rows, cols, adjoint)
            step = ca.Function("step", [x, u, a, b], [ca.mtimes(At, x) + ca.mtimes(Bt, u)])
            self._data = [flat(A3), flat(B3)]
        self._run = Chunked(step, jit=jit)

    def __call__(self, x0: np.ndarray, U: np.ndarray) -> np.ndarray:
        """States after each sample, ``(n, N)``, from ``x0`` under ``U`` ``(m, N)``."""
        U = np.asarray(U, float)
        N = U.shape[1]
        x0 = np.asarray(x0, float).reshape(-1)
        out = self._run([U.T, *self._data], N, x0, reverse=self.adjoint)[0]
        return out.T

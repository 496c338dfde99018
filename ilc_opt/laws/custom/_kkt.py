"""Equality-constrained convex QPs with fixed matrices: the KKT system factorised once.

``min ½ zᵀ H z + qᵀ z  s.t.  J z = b`` has the minimiser given by the KKT
system ``[[H, Jᵀ], [J, 0]] [z; λ] = [−q; b]`` when the problem is strictly
convex on ``J z = b`` and ``J`` has full row rank, i.e. when the KKT matrix
has exactly ``n`` positive and ``rows(J)`` negative eigenvalues (the inertia
of the KKT matrix: Nocedal and Wright, *Numerical Optimization*, 2nd ed.,
2006, Sec. 16.2).
:class:`KKTSolver` certifies that inertia once, from the signs of ``D`` in an
``LDLᵀ`` factorisation (QDLDL, the factorisation inside OSQP) of the slightly
regularised matrix ``[[H + δI, Jᵀ], [J, −δI]]``, and keeps a sparse LU of the
exact matrix for the solves; every solve is checked by its residual. Where
any of this fails the caller uses the QP backend instead.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ilc_opt.qp.solve import QPResult

__all__ = ["RESIDUAL_TOL", "KKTSolver"]

#: Largest relative residual ``‖K x − rhs‖∞ / (1 + ‖rhs‖∞)`` accepted from a solve.
RESIDUAL_TOL = 1e-9
#: Regularisation of the inertia check, relative to the largest entry of ``H``.
_DELTA = 1e-10


class KKTSolver:
    """The KKT system of one equality-constrained QP, factorised and certified once.

    Parameters
    ----------
    H : sparse matrix (n, n)
        Symmetric Hessian.
    J : sparse matrix (k, n)
        Equality constraint matrix.

    Attributes
    ----------
    ok : bool
        ``True`` when the QP is certified strictly convex on ``J z = b`` and the
        factorisation exists; otherwise :meth:`solve` must not be used.
    """

    def __init__(self, H: sp.spmatrix, J: sp.spmatrix) -> None:
        n, k = H.shape[0], J.shape[0]
        self.n = n
        self.ok = False
        self._H = sp.csr_matrix(H)
        self._K = sp.bmat([[H, J.T], [J, None]], format="csc")
        try:
            import qdldl
        except ImportError:  # pragma: no cover - a dependency; the QP backend then solves
            return
        delta = _DELTA * max(float(abs(H).max()), 1.0)
        regularised = sp.bmat([[H + delta * sp.eye(n), J.T], [J, -delta * sp.eye(k)]], format="csc")
        try:
            d = np.asarray(qdldl.Solver(regularised).factors()[1])
            if (d > 0).sum() != n or (d < 0).sum() != k:
                return  # not convex on the constraints, or dependent rows
            self._lu = spla.splu(self._K)
        except (RuntimeError, ValueError):
            return
        self.ok = True

    def solve(self, q: np.ndarray, b: np.ndarray) -> QPResult | None:
        """The minimiser, as the QP backends report it (``None`` when the residual check fails).

        Parameters
        ----------
        q : ndarray (n,)
            Linear term.
        b : ndarray (k,)
            Right-hand side of ``J z = b``.
        """
        start = time.perf_counter()
        rhs = np.concatenate([-q, b])
        x = self._lu.solve(rhs)
        residual = np.abs(self._K @ x - rhs).max() / (1.0 + np.abs(rhs).max())
        if not (np.isfinite(residual) and residual <= RESIDUAL_TOL):
            return None
        z = x[: self.n]
        # Reductions, not BLAS dot products: a BLAS thread pool on a loaded machine makes
        # each dot of 10⁴-10⁵ numbers take milliseconds (measured: 4-6 ms against 14 µs).
        objective = float(np.sum(z * (0.5 * (self._H @ z) + q)))
        elapsed = time.perf_counter() - start
        return QPResult(z, objective, "solved (KKT)", "kkt", 0.0, elapsed)

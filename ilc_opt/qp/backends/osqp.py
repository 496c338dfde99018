"""OSQP: its defaults, its settings, and :class:`OSQPWorkspace` kept across trials.

One solve goes through qpsolvers
(:func:`~ilc_opt.qp.backends.via_qpsolvers.solve_via_qpsolvers`); a law keeps an
:class:`OSQPWorkspace` per trial length instead, which sets OSQP up once and
then only changes the vectors.
"""

from __future__ import annotations

from time import perf_counter
from typing import Any

import numpy as np
import scipy.sparse as sp

from ilc_opt.qp.backends.via_qpsolvers import generic, quiet
from ilc_opt.qp.result import Backend, QPResult, _failed, _result, _workspace_data, same_matrix

__all__ = ["OSQP", "OSQP_DEFAULTS", "OSQPWorkspace"]

#: OSQP settings used unless the user passes ``solver_settings``. ILC costs are very
#: flat in some directions, so OSQP's own tolerances can stop far from the optimum
#: while it reports "solved"; tighter tolerances with polishing and refinement steps
#: reach it, for more time. OSQP can still stop without a solution on a feasible
#: problem (``ilc-opt benchmark-qp`` counts how often), which is why it is not the
#: default.
OSQP_DEFAULTS = {
    "eps_abs": 1e-7,
    "eps_rel": 1e-7,
    "max_iter": 100_000,
    "polishing": True,
    "polish_refine_iter": 30,
}


class OSQPWorkspace:
    """One OSQP problem kept across trials: set up once, then only ``q``, ``l``, ``u`` change.

    :meth:`solve` takes the arguments of :func:`~ilc_opt.qp.solve.solve_qp` and
    preconditions them the same way. The first call sets OSQP up (scaling and
    the KKT factorisation); a later call whose matrices are unchanged only
    updates the vectors (``OSQP.update(q=, l=, u=)``) and starts from the
    previous primal and dual solution, so the factorisation is kept. Changed
    matrices set OSQP up again; so does a failed solve.

    Parameters
    ----------
    **settings
        OSQP settings (e.g. ``eps_abs``, ``max_iter``, ``polishing``).
    """

    def __init__(self, **settings: Any) -> None:
        self.settings = settings
        self.setups = 0
        self._solver: Any = None
        self._P: sp.csc_matrix | None = None
        self._A: sp.csc_matrix | None = None

    def solve(
        self, P: sp.spmatrix, q: np.ndarray, *, initvals: np.ndarray | None = None, **data: Any
    ) -> QPResult:
        """Minimise ``½ xᵀ P x + qᵀ x`` s.t. ``h_lower ≤ G x ≤ h``, ``A x = b``, ``lb ≤ x ≤ ub``.

        Returns and raises as :func:`~ilc_opt.qp.solve.solve_qp`.

        Parameters
        ----------
        P, q : sparse matrix (n, n) and ndarray (n,)
            The objective, as for :func:`~ilc_opt.qp.solve.solve_qp`.
        initvals : ndarray (n,), optional
            Warm start of a fresh set-up only (a kept workspace starts from its
            last solution).
        **data
            The constraints ``G, h, A, b, lb, ub, h_lower``, as for
            :func:`~ilc_opt.qp.solve.solve_qp`.
        """
        import osqp

        start = perf_counter()
        P, q, G, h, A, b, lb, ub, scale, h_lower = _workspace_data("OSQPWorkspace", P, q, data)
        n = q.size
        rows, lo, hi = [], [], []
        if G is not None and h is not None:
            rows, hi = [sp.csc_matrix(G)], [h]
            lo = [np.full(h.size, -np.inf) if h_lower is None else h_lower]
        if A is not None and b is not None:
            rows, lo, hi = [*rows, sp.csc_matrix(A)], [*lo, b], [*hi, b]
        if lb is not None or ub is not None:
            rows.append(sp.eye(n, format="csc"))
            lo.append(np.full(n, -np.inf) if lb is None else lb)
            hi.append(np.full(n, np.inf) if ub is None else ub)
        M = sp.vstack(rows, format="csc") if rows else sp.csc_matrix((0, n))
        lower, upper = (np.concatenate(v) if v else np.zeros(0) for v in (lo, hi))
        Pu = sp.triu(P, format="csc")
        with quiet(True):
            if self._P is not None and same_matrix(Pu, self._P) and same_matrix(M, self._A):
                self._solver.update(q=q, l=lower, u=upper)
            else:
                self._solver = osqp.OSQP()
                self._solver.setup(P=Pu, q=q, A=M, l=lower, u=upper, verbose=False, **self.settings)
                self._P, self._A = Pu, M
                self.setups += 1
                if initvals is not None:
                    self._solver.warm_start(x=initvals)
            built = perf_counter()
            res = self._solver.solve()
        status = str(res.info.status)
        if res.info.status_val != osqp.SolverStatus.OSQP_SOLVED or not np.all(np.isfinite(res.x)):
            self._solver = self._P = self._A = None  # start afresh next time
            data = {"G": G, "h": h, "A": A, "b": b, "lb": lb, "ub": ub, "h_lower": h_lower}
            raise _failed("osqp", status, data, n)
        x = np.array(res.x, dtype=float)
        m = 0 if G is None or h is None else h.size
        meq = 0 if A is None or b is None else b.size
        y = np.array(res.y, dtype=float)
        duals = {"ineq": y[:m], "eq": y[m : m + meq], "box": y[m + meq :]}
        solved = perf_counter() - built
        return _result(
            x, P, q, scale, status, "osqp", built - start, solved, duals, int(res.info.iter)
        )


def _setting_names() -> set[str]:
    import osqp

    names = {k for k in osqp.OSQP().ext.OSQPSettings.__dict__ if not k.startswith("_")}
    return names | {"verbose", "solver_type", "cg_preconditioner"}


#: OSQP (Stellato et al., "OSQP: an operator splitting solver for quadratic
#: programs", Math. Prog. Comp. 2020); settings renamed in osqp 1.0 are refused
#: with the new name.
OSQP = Backend(
    "osqp",
    "ilc-opt (osqp is a dependency)",
    generic("osqp").solve,
    workspace=lambda settings: OSQPWorkspace(**settings),
    defaults=OSQP_DEFAULTS,
    setting_names=_setting_names,
    renamed={"polish": "polishing", "warm_start": "warm_starting"},
)

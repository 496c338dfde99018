"""OSQP: its defaults, its iteration limit, its settings, and :class:`OSQPWorkspace`.

Every OSQP solve runs in an :class:`OSQPWorkspace`: a law keeps one per trial
length, which sets OSQP up once and then only changes the vectors; a single
:func:`~ilc_opt.qp.solve.solve_qp` uses a fresh one. The workspace runs OSQP
in chunks of :data:`OSQP_CHUNK` iterations (each continuing from the last
iterate, so the iterates are those of one run), up to the limit of
:func:`osqp_max_iter`, and shows a progress bar of the iterations with its
time estimate when a solve runs long (:func:`~ilc_opt.progress.progress_bar`).
"""

from __future__ import annotations

import math
from time import perf_counter
from typing import Any

import numpy as np
import scipy.sparse as sp

from ilc_opt.qp import result as qp_result
from ilc_opt.qp.backends.via_qpsolvers import quiet
from ilc_opt.qp.result import Backend, QPResult, _failed, _result, _workspace_data, same_matrix

__all__ = ["OSQP", "OSQP_DEFAULTS", "OSQPWorkspace", "osqp_max_iter"]

#: OSQP settings used unless the user passes ``solver_settings``. ILC costs are very
#: flat in some directions, so OSQP's own tolerances can stop far from the optimum
#: while it reports "solved"; tighter tolerances with polishing and refinement steps
#: reach it, for more time. OSQP can still stop without a solution on a feasible
#: problem (``ilc-opt benchmark-qp`` counts how often), which is why it is not the
#: default. ``max_iter`` is not among them: without one, the limit follows the
#: problem's size (:func:`osqp_max_iter`).
OSQP_DEFAULTS = {
    "eps_abs": 1e-7,
    "eps_rel": 1e-7,
    "polishing": True,
    "polish_refine_iter": 30,
}

#: The iteration limit without a ``max_iter`` setting, per variable of the QP, and
#: its floor and ceiling (:func:`osqp_max_iter`).
OSQP_ITER_PER_VARIABLE = 4
OSQP_MIN_ITER = 10_000
OSQP_MAX_ITER = 100_000
#: Iterations per call of OSQP's solve; between two the progress bar is updated.
OSQP_CHUNK = 500
#: Seconds a solve runs before its progress bar shows.
OSQP_BAR_DELAY = 2.0


def osqp_max_iter(n: int) -> int:
    """OSQP's iteration limit for a QP of ``n`` variables when ``max_iter`` is not set.

    ``clip(OSQP_ITER_PER_VARIABLE · n, OSQP_MIN_ITER, OSQP_MAX_ITER)`` = ``clip(4 n,
    10⁴, 10⁵)``. An OSQP iteration is a solve with the factorised KKT matrix, whose
    cost grows with the problem, so the fixed limit of 10⁵ it replaces ran for a
    minute and more on the stage-wise QP of a long trial (about 0.5 ms per iteration
    at 6,000 variables) before reporting "maximum iterations reached"; with this
    limit a solve that does not converge stops after a number of iterations in
    proportion to the problem. Solves that converge needed fewer: the trial QP of a
    lightly damped plant (6,000 variables) 7,575 iterations, 1.3 per variable; a
    1-D biharmonic QP of 6,000 variables, conditioned like ``n⁴``, 21,550, 3.6 per
    variable. No time limit is set (OSQP's ``time_limit`` would make the result
    depend on the machine's speed); pass ``solver_settings={"max_iter": ...}`` (or
    ``"time_limit"``) for another limit, or use the default solver, which does not
    stall on such problems.

    Parameters
    ----------
    n : int
        The QP's variables.

    Returns
    -------
    int
    """
    return int(min(OSQP_MAX_ITER, max(OSQP_MIN_ITER, OSQP_ITER_PER_VARIABLE * int(n))))


class OSQPWorkspace:
    """One OSQP problem kept across trials: set up once, then only ``q``, ``l``, ``u`` change.

    :meth:`solve` takes the arguments of :func:`~ilc_opt.qp.solve.solve_qp` and
    preconditions them the same way. The first call sets OSQP up (scaling and
    the KKT factorisation); a later call whose matrices are unchanged only
    updates the vectors (``OSQP.update(q=, l=, u=)``) and starts from the
    previous primal and dual solution, so the factorisation is kept. Changed
    matrices set OSQP up again; so does a failed solve.

    Each solve runs at most ``max_iter`` iterations, :func:`osqp_max_iter` of
    the QP's size unless the settings give it, in chunks of :data:`OSQP_CHUNK`
    (with ``warm_starting`` off, in one call); once it has run
    :data:`OSQP_BAR_DELAY` seconds a bar of the iterations, with the primal and
    dual residuals and the time to the limit, is shown where
    :func:`~ilc_opt.progress.progress_bar` draws bars (a terminal, a notebook).
    ``iterations`` and ``iteration_limit`` are those of the last solve, also of
    one that failed.

    Parameters
    ----------
    **settings
        OSQP settings (e.g. ``eps_abs``, ``max_iter``, ``polishing``).
    """

    def __init__(self, **settings: Any) -> None:
        self.settings = settings
        self.iterations = 0
        self.iteration_limit = 0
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
        limit = int(self.settings.get("max_iter") or osqp_max_iter(n))
        with quiet(True):
            if self._P is not None and same_matrix(Pu, self._P) and same_matrix(M, self._A):
                self._solver.update(q=q, l=lower, u=upper)
            else:
                settings = {"verbose": False, **self.settings, "max_iter": limit}
                self._solver = osqp.OSQP()
                self._solver.setup(P=Pu, q=q, A=M, l=lower, u=upper, **settings)
                self._P, self._A = Pu, M
                self.setups += 1
                if initvals is not None:
                    self._solver.warm_start(x=initvals)
            chunk = self._chunk(limit)
            self._solver.update_settings(max_iter=chunk)
            built = perf_counter()
            res = self._run(limit, chunk, n)
        status = str(res.info.status)
        if res.info.status_val != osqp.SolverStatus.OSQP_SOLVED or not np.all(np.isfinite(res.x)):
            self._solver = self._P = self._A = None  # start afresh next time
            if res.info.status_val == osqp.SolverStatus.OSQP_MAX_ITER_REACHED:
                given = "max_iter" in self.settings
                status += (
                    f" after {self.iterations:,} iterations (the limit "
                    f"{'of solver_settings' if given else f'for {n:,} variables, osqp_max_iter'}"
                    f"; the residuals were primal {res.info.prim_res:.2e}, dual "
                    f"{res.info.dual_res:.2e})"
                )
            data = {"G": G, "h": h, "A": A, "b": b, "lb": lb, "ub": ub, "h_lower": h_lower}
            raise _failed("osqp", status, data, n)
        x = np.array(res.x, dtype=float)
        m = 0 if G is None or h is None else h.size
        meq = 0 if A is None or b is None else b.size
        y = np.array(res.y, dtype=float)
        duals = {"ineq": y[:m], "eq": y[m : m + meq], "box": y[m + meq :]}
        solved = perf_counter() - built
        return _result(
            x, P, q, scale, status, "osqp", built - start, solved, duals, self.iterations
        )

    def _chunk(self, limit: int) -> int:
        """Iterations per call: about :data:`OSQP_CHUNK`, a multiple of OSQP's termination
        check and ρ-update intervals (counted from each call, so the iterates are those of
        one call); ``limit`` when ``warm_starting`` is off (a call would start afresh)."""
        settings = self._solver.settings
        if not settings.warm_starting:
            return limit
        step = math.lcm(
            max(int(settings.check_termination), 1), max(int(settings.adaptive_rho_interval), 1)
        )
        return min(limit, max(step, OSQP_CHUNK // step * step))

    def _run(self, limit: int, chunk: int, n: int) -> Any:
        """OSQP's solve called until it stops for another reason than its chunk, or ``limit``.

        Each call continues from the last iterate (``warm_starting``), so the
        iterates are those of one call with ``max_iter = limit``; the bar of the
        iterations (:func:`~ilc_opt.progress.progress_bar`) shows from
        :data:`OSQP_BAR_DELAY` seconds on.
        """
        import osqp

        from ilc_opt.progress import progress_bar

        self.iterations, self.iteration_limit = 0, limit
        bar = None
        try:
            while True:
                res = self._solver.solve()
                self.iterations += int(res.info.iter)
                left = limit - self.iterations
                if res.info.status_val != osqp.SolverStatus.OSQP_MAX_ITER_REACHED or left <= 0:
                    return res
                if bar is None:
                    bar = progress_bar(
                        limit,
                        f"osqp, {n:,} variables",
                        unit="it",
                        leave=False,
                        delay=OSQP_BAR_DELAY,
                        mininterval=0,  # a chunk is the interval
                    )
                bar.set_postfix_str(
                    f"residuals {res.info.prim_res:.1e} / {res.info.dual_res:.1e}", refresh=False
                )
                bar.update(self.iterations - bar.n)
                self._solver.update_settings(max_iter=min(chunk, left))
        finally:
            if bar is not None:
                bar.close()


def _setting_names() -> set[str]:
    import osqp

    names = {k for k in osqp.OSQP().ext.OSQPSettings.__dict__ if not k.startswith("_")}
    return names | {"verbose", "solver_type", "cg_preconditioner"}


def _solve_once(P: sp.spmatrix, q: np.ndarray, *, initvals: Any = None, **kwargs: Any) -> QPResult:
    """One solve in a fresh :class:`OSQPWorkspace`: what :func:`~ilc_opt.qp.solve.solve_qp` runs."""
    data, settings = qp_result.split_data(kwargs)
    return OSQPWorkspace(**settings).solve(P, q, initvals=initvals, **data)


#: OSQP (Stellato et al., "OSQP: an operator splitting solver for quadratic
#: programs", Math. Prog. Comp. 2020); settings renamed in osqp 1.0 are refused
#: with the new name.
OSQP = Backend(
    "osqp",
    "ilc-opt (osqp is a dependency)",
    _solve_once,
    workspace=lambda settings: OSQPWorkspace(**settings),
    defaults=OSQP_DEFAULTS,
    setting_names=_setting_names,
    renamed={"polish": "polishing", "warm_start": "warm_starting"},
)

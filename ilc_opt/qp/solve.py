"""The one front door to the QP solvers.

:func:`solve_qp` solves through `qpsolvers <https://qpsolvers.github.io>`_
(PIQP by default, :data:`DEFAULT_SOLVER`) and turns every failure into a typed
:class:`~ilc_opt.ILCError` (infeasibility decided by a feasibility LP, whichever
backend ran); PIQP's sparse backend is called directly, with opposite rows
merged into two-sided ones (:func:`paired_rows`). :class:`OSQPWorkspace` and
:class:`PIQPWorkspace` keep one problem across trials (set up once, then only
the vectors change; :func:`workspace` picks one). The result, the
preconditioning and the typed failures are shared (``ilc_opt.qp.result``). The
backends' names, defaults and settings checks are in :mod:`ilc_opt.qp.settings`,
the sparse prediction the QPs are posed with in :mod:`ilc_opt.qp.prediction`;
their names can be imported from here too.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
import warnings
from typing import Any

import numpy as np
import scipy.sparse as sp

from ilc_opt.errors import ParameterError, SolverError
from ilc_opt.qp.backends.piqp import PIQPWorkspace as PIQPWorkspace
from ilc_opt.qp.backends.piqp import paired_rows as paired_rows
from ilc_opt.qp.prediction import SparsePrediction as SparsePrediction
from ilc_opt.qp.result import INFEASIBLE_TOL as INFEASIBLE_TOL
from ilc_opt.qp.result import QPResult as QPResult
from ilc_opt.qp.result import _failed, _precondition, _result, _workspace_data
from ilc_opt.qp.result import infeasibility as infeasibility
from ilc_opt.qp.settings import CLARABEL_DEFAULTS as CLARABEL_DEFAULTS
from ilc_opt.qp.settings import DEFAULT_SOLVER, LAW_SOLVER, check_solver
from ilc_opt.qp.settings import OSQP_DEFAULTS as OSQP_DEFAULTS
from ilc_opt.qp.settings import PIQP_DEFAULTS as PIQP_DEFAULTS
from ilc_opt.qp.settings import solver_settings as solver_settings

__all__ = [
    "OSQPWorkspace",
    "PIQPWorkspace",
    "QPResult",
    "infeasibility",
    "paired_rows",
    "solve_qp",
    "workspace",
]


@contextlib.contextmanager
def _quiet_c_stdout(active: bool):
    """Silence what compiled code prints to file descriptor 1 (OSQP 1.x prints a
    line about polishing even with ``verbose=False``). The redirection is
    process-wide for the duration of the solve: output of other threads in
    that window is lost too."""
    if not active:
        yield
        return
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # no real stdout (e.g. captured)
        yield
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
            yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


def _status(solution: Any) -> str:
    extras = solution.extras or {}
    info = extras.get("info")
    status = getattr(info, "status", None)
    if status is None:
        status = extras.get("status")  # clarabel
    if status is not None:
        return str(status)
    return "solved" if solution.found else "not solved"


def solve_qp(
    P: sp.spmatrix,
    q: np.ndarray,
    *,
    G: sp.spmatrix | None = None,
    h: np.ndarray | None = None,
    A: sp.spmatrix | None = None,
    b: np.ndarray | None = None,
    lb: np.ndarray | None = None,
    ub: np.ndarray | None = None,
    solver: str = DEFAULT_SOLVER,
    initvals: np.ndarray | None = None,
    **settings: Any,
) -> QPResult:
    """Minimise ``½ xᵀ P x + qᵀ x`` s.t. ``G x ≤ h``, ``A x = b``, ``lb ≤ x ≤ ub``.

    The data are preconditioned first (unit rows in ``G`` and ``A``, the
    objective scaled to a unit largest Hessian entry), which leaves the
    solution unchanged and helps first-order solvers such as OSQP. PIQP's
    sparse backend (the default) is called directly, with opposite rows of
    ``G`` merged into two-sided ones (:class:`~ilc_opt.qp.solve.PIQPWorkspace`); the
    other backends go through qpsolvers.

    Parameters
    ----------
    P : sparse matrix, shape (n, n)
        Symmetric positive semi-definite Hessian.
    q : ndarray, shape (n,)
        Linear term.
    G, h : sparse matrix (k, n) and ndarray (k,), optional
        Inequalities ``G x ≤ h``.
    A, b : sparse matrix (l, n) and ndarray (l,), optional
        Equalities ``A x = b``.
    lb, ub : ndarray (n,), optional
        Bounds; ``±inf`` where a variable is free.
    solver : str
        A qpsolvers backend that is installed (``qpsolvers.available_solvers``);
        :data:`DEFAULT_SOLVER` by default.
    initvals : ndarray (n,), optional
        Warm start (backends that take one).
    **settings
        Passed to the solver as they are (e.g. OSQP's ``eps_abs``); see
        :func:`solver_settings` for checked defaults.

    Returns
    -------
    QPResult
        The solution; never ``None``.

    Raises
    ------
    InfeasibleError
        No point meets the constraints (decided by a feasibility LP whatever
        the backend reported, see :func:`infeasibility`).
    SolverError
        The solver stopped without a solution although the constraints can
        hold (its status is in the message), or the backend is not installed
        (the message names the extra).
    ParameterError
        When ``solver`` is not a qpsolvers backend.
    """
    import qpsolvers

    check_solver(solver)
    if solver == LAW_SOLVER:
        raise ParameterError(
            f"solver: {LAW_SOLVER!r} solves the stage-wise QP of a constrained law (it needs "
            f"the law's dynamics); solve_qp takes a qpsolvers backend, e.g. 'piqp'"
        )
    if solver == "piqp" and settings.get("backend", "sparse") == "sparse":
        settings = {k: v for k, v in settings.items() if k != "backend"}
        return PIQPWorkspace(**settings).solve(P, q, G=G, h=h, A=A, b=b, lb=lb, ub=ub)
    start = time.perf_counter()
    P, q, G, h, A, b, scale = _precondition(P, q, G, h, A, b)
    G = None if G is None else sp.csc_matrix(G)
    A = None if A is None else sp.csc_matrix(A)
    problem = qpsolvers.Problem(sp.csc_matrix(P), q, G, h, A, b, lb, ub)
    data = {"G": G, "h": h, "A": A, "b": b, "lb": lb, "ub": ub}
    with warnings.catch_warnings(), _quiet_c_stdout(solver == "osqp"):
        warnings.simplefilter("ignore")  # the status is reported below, as an error
        try:
            solution = qpsolvers.solve_problem(
                problem, solver=solver, initvals=initvals, **settings
            )
        except qpsolvers.QPError as exc:
            raise SolverError(f"{solver}: {exc}") from exc
    status = _status(solution)
    if not solution.found or solution.x is None or not np.all(np.isfinite(solution.x)):
        raise _failed(solver, status, data, q.size)
    x = np.asarray(solution.x, dtype=float)
    elapsed = time.perf_counter() - start
    solve_time = float(solution.solve_time if solution.solve_time is not None else elapsed)
    duals = {"ineq": solution.z, "eq": solution.y, "box": solution.z_box}
    return _result(x, P, q, scale, status, solver, solution.build_time or 0.0, solve_time, duals)


def _same_matrix(a: sp.csc_matrix, b: sp.csc_matrix | None) -> bool:
    return (
        b is not None
        and a.shape == b.shape
        and a.nnz == b.nnz
        and np.array_equal(a.indptr, b.indptr)
        and np.array_equal(a.indices, b.indices)
        and np.array_equal(a.data, b.data)
    )


class OSQPWorkspace:
    """One OSQP problem kept across trials: set up once, then only ``q``, ``l``, ``u`` change.

    :meth:`solve` takes the arguments of :func:`solve_qp` and preconditions
    them the same way. The first call sets OSQP up (scaling and the KKT
    factorisation); a later call whose matrices are unchanged only updates the
    vectors (``OSQP.update(q=, l=, u=)``) and starts from the previous primal
    and dual solution, so the factorisation is kept. Changed matrices set OSQP
    up again; so does a failed solve.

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
        """Minimise ``½ xᵀ P x + qᵀ x`` s.t. ``G x ≤ h``, ``A x = b``, ``lb ≤ x ≤ ub``.

        Returns and raises as :func:`solve_qp`.

        Parameters
        ----------
        P, q : sparse matrix (n, n) and ndarray (n,)
            The objective, as for :func:`solve_qp`.
        initvals : ndarray (n,), optional
            Warm start of a fresh set-up only (a kept workspace starts from its
            last solution).
        **data
            The constraints ``G, h, A, b, lb, ub``, as for :func:`solve_qp`.
        """
        import osqp

        start = time.perf_counter()
        P, q, G, h, A, b, lb, ub, scale = _workspace_data("OSQPWorkspace", P, q, data)
        n = q.size
        rows, lo, hi = [], [], []
        if G is not None and h is not None:
            rows, lo, hi = [sp.csc_matrix(G)], [np.full(h.size, -np.inf)], [h]
        if A is not None and b is not None:
            rows, lo, hi = [*rows, sp.csc_matrix(A)], [*lo, b], [*hi, b]
        if lb is not None or ub is not None:
            rows.append(sp.eye(n, format="csc"))
            lo.append(np.full(n, -np.inf) if lb is None else lb)
            hi.append(np.full(n, np.inf) if ub is None else ub)
        M = sp.vstack(rows, format="csc") if rows else sp.csc_matrix((0, n))
        lower, upper = (np.concatenate(v) if v else np.zeros(0) for v in (lo, hi))
        Pu = sp.triu(P, format="csc")
        with warnings.catch_warnings(), _quiet_c_stdout(True):
            warnings.simplefilter("ignore")
            if _same_matrix(Pu, self._P) and _same_matrix(M, self._A):
                self._solver.update(q=q, l=lower, u=upper)
            else:
                self._solver = osqp.OSQP()
                self._solver.setup(P=Pu, q=q, A=M, l=lower, u=upper, verbose=False, **self.settings)
                self._P, self._A = Pu, M
                self.setups += 1
                if initvals is not None:
                    self._solver.warm_start(x=initvals)
            built = time.perf_counter()
            res = self._solver.solve()
        status = str(res.info.status)
        if res.info.status_val != osqp.SolverStatus.OSQP_SOLVED or not np.all(np.isfinite(res.x)):
            self._solver = self._P = self._A = None  # start afresh next time
            data = {"G": G, "h": h, "A": A, "b": b, "lb": lb, "ub": ub}
            raise _failed("osqp", status, data, n)
        x = np.array(res.x, dtype=float)
        m = 0 if G is None or h is None else h.size
        meq = 0 if A is None or b is None else b.size
        y = np.array(res.y, dtype=float)
        duals = {"ineq": y[:m], "eq": y[m : m + meq], "box": y[m + meq :]}
        solved = time.perf_counter() - built
        return _result(
            x, P, q, scale, status, "osqp", built - start, solved, duals, int(res.info.iter)
        )


def workspace(solver: str, settings: dict[str, Any]) -> Any:
    """A solver object to keep across trials of one size, or ``None`` for ``solver``.

    OSQP (:class:`OSQPWorkspace`), PIQP's sparse backend
    (:class:`PIQPWorkspace`) and the constrained laws' own ``"riccati"``
    (``ilc_opt.qp.backends.stagewise.RiccatiWorkspace``, whose ``solve`` also takes
    the law's ``stages``) keep their set-up while the matrices stay the
    same; other backends are set up by every :func:`solve_qp` call.

    Parameters
    ----------
    solver : str
        The backend's name.
    settings : dict
        Its settings (:func:`solver_settings`).
    """
    if solver == LAW_SOLVER:
        from ilc_opt.qp.backends.stagewise import RiccatiWorkspace

        return RiccatiWorkspace(**settings)
    if solver == "osqp":
        return OSQPWorkspace(**settings)
    if solver == "piqp" and settings.get("backend", "sparse") == "sparse":
        return PIQPWorkspace(**{k: v for k, v in settings.items() if k != "backend"})
    return None

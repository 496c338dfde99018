"""Any installed qpsolvers backend, called through qpsolvers; Clarabel's entry.

:func:`solve_via_qpsolvers` preconditions the data (``ilc_opt.qp.result``),
hands them to ``qpsolvers.solve_problem`` and types its failures.
:data:`CLARABEL` is Clarabel's entry of the dispatch table (with
:data:`CLARABEL_DEFAULTS`); :func:`generic` makes the entry of any other
qpsolvers backend (no defaults, settings passed as they are).
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
import warnings
from functools import partial
from typing import Any

import numpy as np
import scipy.sparse as sp

from ilc_opt.errors import SolverError
from ilc_opt.qp.result import (
    CONSTRAINTS,
    Backend,
    QPResult,
    _failed,
    _precondition,
    _result,
    one_sided,
    split_data,
    two_sided_duals,
)

__all__ = ["CLARABEL", "CLARABEL_DEFAULTS", "generic", "quiet", "solve_via_qpsolvers"]

#: Clarabel settings used unless the user passes ``solver_settings``: gaps and
#: feasibility of 1e-11 (Clarabel's own defaults are 1e-8, at which it can report
#: "Solved" with a cost measurably above the optimum; ``ilc-opt benchmark-qp``).
CLARABEL_DEFAULTS = {"tol_gap_abs": 1e-11, "tol_gap_rel": 1e-11, "tol_feas": 1e-11}


@contextlib.contextmanager
def quiet(c_stdout: bool):
    """Silence a backend's warnings (its status is reported as an error instead) and,
    with ``c_stdout``, what compiled code prints to file descriptor 1 (OSQP 1.x prints
    a line about polishing even with ``verbose=False``). That redirection is
    process-wide for the duration of the solve: output of other threads in that
    window is lost too."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if c_stdout:
            with _quiet_c_stdout():
                yield
        else:
            yield


@contextlib.contextmanager
def _quiet_c_stdout():
    """File descriptor 1 sent to the null device for the duration (see :func:`quiet`)."""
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


def solve_via_qpsolvers(
    solver: str, P: sp.spmatrix, q: np.ndarray, *, initvals: Any = None, **data_and_settings: Any
) -> QPResult:
    """Minimise ``½ xᵀ P x + qᵀ x`` s.t. ``G x ≤ h``, ``A x = b``, ``lb ≤ x ≤ ub`` by qpsolvers.

    The data are preconditioned first (unit rows, unit largest Hessian
    entry); returns and raises as :func:`~ilc_opt.qp.solve.solve_qp`, whose
    arguments these are (``solver`` the qpsolvers backend; the constraints ``G``,
    ``h``, ``A``, ``b``, ``lb``, ``ub``, ``h_lower`` by keyword, the backend's settings
    beside them). Two-sided rows reach qpsolvers as one-sided pairs
    (:func:`~ilc_opt.qp.result.one_sided`).
    """
    import qpsolvers

    start = time.perf_counter()
    data, settings = split_data(data_and_settings)
    G, h, A, b, lb, ub, h_lower = (data.get(k) for k in CONSTRAINTS)
    P, q, G, h, A, b, scale, h_lower = _precondition(P, q, G, h, A, b, h_lower)
    k = 0 if h is None else h.size
    G, h, up, down = one_sided(G, h, h_lower)  # qpsolvers takes G x ≤ h only
    G = None if G is None else sp.csc_matrix(G)
    A = None if A is None else sp.csc_matrix(A)
    problem = qpsolvers.Problem(sp.csc_matrix(P), q, G, h, A, b, lb, ub)
    data = {"G": G, "h": h, "A": A, "b": b, "lb": lb, "ub": ub}
    with quiet(solver == "osqp"):  # the status is reported below, as an error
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
    z = solution.z if h_lower is None else two_sided_duals(solution.z, up, down, k)
    duals = {"ineq": z, "eq": solution.y, "box": solution.z_box}
    return _result(x, P, q, scale, status, solver, solution.build_time or 0.0, solve_time, duals)


def _clarabel_settings() -> set[str]:
    import clarabel

    settings = clarabel.DefaultSettings()
    return ({k for k in dir(settings) if not k.startswith("_")} - {"default"}) | {"verbose"}


def generic(name: str) -> Backend:
    """The entry of a qpsolvers backend the table does not list: its own defaults, any settings."""
    return Backend(name, f"the {name!r} package", partial(solve_via_qpsolvers, name))


#: Clarabel (Goulart, Chen, "Clarabel: an interior-point solver for conic programs
#: with quadratic objectives", 2024) through qpsolvers.
CLARABEL = Backend(
    "clarabel",
    "ilc-opt[solvers]",
    partial(solve_via_qpsolvers, "clarabel"),
    defaults=CLARABEL_DEFAULTS,
    setting_names=_clarabel_settings,
)

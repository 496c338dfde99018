"""What every QP backend shares: its record, the result, the preconditioning, the typed failure.

Each module of :mod:`ilc_opt.qp.backends` describes its backend in one
:class:`Backend`; :data:`ilc_opt.qp.settings.BACKENDS` gathers them by name, and
:func:`~ilc_opt.qp.solve.solve_qp` and :func:`~ilc_opt.qp.solve.workspace` look
the backend up there (qpsolvers' ``solve_function[name]`` pattern). Every backend
preconditions the data the same way, returns a :class:`QPResult` and, when a
solve ends without a solution, lets a feasibility LP (:func:`infeasibility`)
decide which error to raise; a kept workspace compares its matrices with
:func:`same_matrix`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

from ilc_opt.errors import InfeasibleError, SolverError

__all__ = [
    "CONSTRAINTS",
    "INFEASIBLE_TOL",
    "Backend",
    "QPResult",
    "infeasibility",
    "one_sided",
    "same_matrix",
    "split_data",
    "two_sided_duals",
]


@dataclass(frozen=True)
class QPResult:
    """What :func:`solve_qp` found.

    Attributes
    ----------
    x : ndarray
        The primal solution.
    objective : float
        ``½ xᵀ P x + qᵀ x`` at ``x``.
    status : str
        The solver's status string.
    solver : str
        The qpsolvers backend used.
    build_time, solve_time : float
        Seconds spent setting up and solving.
    duals : dict
        Multipliers: ``"ineq"`` (``G x ≤ h``; of two-sided rows ``h_lower ≤ G x ≤ h``
        one per row, positive where the upper side holds, negative where the
        lower one does), ``"eq"`` (``A x = b``) and ``"box"`` (``lb ≤ x ≤ ub``), as
        qpsolvers reports them.
    iterations : int or None
        The solver's iterations, where it reports them (PIQP, OSQP).
    """

    x: np.ndarray
    objective: float
    status: str
    solver: str
    build_time: float
    solve_time: float
    duals: dict[str, np.ndarray] = field(default_factory=dict)
    iterations: int | None = None


@dataclass(frozen=True)
class Backend:
    """One QP backend, as the dispatch table holds it.

    Attributes
    ----------
    name : str
        The ``solver=`` name.
    extra : str
        What to install to get it (named when it is missing).
    solve : callable
        ``solve(P, q, *, G, h, A, b, lb, ub, initvals, **settings) -> QPResult``:
        one solve of ``min ½ xᵀ P x + qᵀ x`` s.t. ``G x ≤ h``, ``A x = b``,
        ``lb ≤ x ≤ ub``; ``None`` for a backend that needs a law's stage-wise QP.
    workspace : callable or None
        ``workspace(settings)``: a solver object kept across trials of one size,
        or ``None`` when the backend is set up by every solve.
    defaults : mapping
        Settings used unless the user passes others.
    setting_names : callable
        ``setting_names() -> set of str or None``: the settings it accepts
        (``None``: it cannot be asked, nothing is checked).
    renamed : mapping
        Old setting names refused with their new name.
    """

    name: str
    extra: str
    solve: Callable[..., Any] | None
    workspace: Callable[[dict[str, Any]], Any] | None = None
    defaults: Mapping[str, Any] = field(default_factory=dict)
    setting_names: Callable[[], set[str] | None] = lambda: None
    renamed: Mapping[str, str] = field(default_factory=dict)


#: The constraint arguments of :func:`solve_qp` and of every workspace's ``solve``.
CONSTRAINTS = ("G", "h", "A", "b", "lb", "ub", "h_lower")


def split_data(kwargs: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Keyword arguments of a solve split into the constraints (:data:`CONSTRAINTS`) and
    the backend's settings."""
    data = {k: v for k, v in kwargs.items() if k in CONSTRAINTS}
    return data, {k: v for k, v in kwargs.items() if k not in CONSTRAINTS}


def _row_scaled(M: sp.spmatrix | None, rhs: np.ndarray | None, lower: np.ndarray | None = None):
    """Rows of ``M x (≤ or =) rhs`` (and ``lower ≤ M x``) divided by their largest entry
    (same solution set): ``(M, rhs, lower)``."""
    if M is None or rhs is None or M.shape[0] == 0:
        return M, rhs, lower
    M = sp.csr_matrix(M)
    norms = np.asarray(abs(M).max(axis=1).todense()).reshape(-1)
    norms[norms == 0] = 1.0
    inv = sp.diags(1.0 / norms)
    return inv @ M, rhs / norms, None if lower is None else lower / norms


def one_sided(
    G: sp.spmatrix | None, h: np.ndarray | None, h_lower: np.ndarray | None
) -> tuple[sp.csr_matrix | None, np.ndarray | None, np.ndarray, np.ndarray]:
    """Two-sided rows ``h_lower ≤ G x ≤ h`` as one-sided ones ``G₁ x ≤ h₁``, for a backend
    (or an LP) that takes only those: the rows with a finite upper side, then the
    negated rows with a finite lower side.

    Returns
    -------
    G1, h1 : sparse matrix and ndarray, or ``None``
        The one-sided rows (``None`` without rows).
    up, down : ndarray of int
        The rows of ``G`` the two parts came from: the multipliers of the two-sided
        rows are ``y[up] += z[:up.size]`` and ``y[down] −= z[up.size:]``.
    """
    if G is None or h is None:
        return None, None, np.zeros(0, int), np.zeros(0, int)
    if h_lower is None:
        return G, h, np.arange(h.size), np.zeros(0, int)
    G = sp.csr_matrix(G)
    up, down = np.flatnonzero(np.isfinite(h)), np.flatnonzero(np.isfinite(h_lower))
    return (
        sp.vstack([G[up], -G[down]], format="csr"),
        np.concatenate([h[up], -h_lower[down]]),
        up,
        down,
    )


def two_sided_duals(z: np.ndarray, up: np.ndarray, down: np.ndarray, k: int) -> np.ndarray:
    """The multipliers of ``k`` two-sided rows from those of :func:`one_sided`'s rows."""
    y = np.zeros(k)
    np.add.at(y, up, z[: up.size])
    np.subtract.at(y, down, z[up.size :])
    return y


def same_matrix(a: sp.spmatrix | None, b: sp.spmatrix | None) -> bool:
    """``True`` when two sparse matrices have the same pattern and values (or are both ``None``).

    What a workspace compares to decide whether its set-up can be kept.
    """
    if a is None or b is None:
        return a is None and b is None
    return (
        a.shape == b.shape
        and a.nnz == b.nnz
        and np.array_equal(a.indptr, b.indptr)
        and np.array_equal(a.indices, b.indices)
        and np.array_equal(a.data, b.data)
    )


def _workspace_data(who: str, P, q, data: dict):
    """A workspace's ``solve`` arguments checked and preconditioned:
    ``(P, q, G, h, A, b, lb, ub, scale)`` (see :func:`_precondition`)."""
    unknown = sorted(set(data) - set(CONSTRAINTS))
    if unknown:
        raise TypeError(f"{who}.solve: unexpected keyword arguments {unknown}")
    G, h, A, b, lb, ub, h_lower = (data.get(k) for k in CONSTRAINTS)
    P, q, G, h, A, b, scale, h_lower = _precondition(P, q, G, h, A, b, h_lower)
    return P, q, G, h, A, b, lb, ub, scale, h_lower


def _precondition(P, q, G, h, A, b, h_lower=None):
    """Equivalent, better-scaled data: unit rows in ``G`` and ``A``, objective scaled
    to a unit largest Hessian entry. Returns the data, the objective scale and the
    rows' lower sides ``h_lower`` (``h_lower ≤ G x ≤ h``; ``None`` when one-sided)."""
    G, h, h_lower = _row_scaled(G, h, h_lower)
    A, b, _ = _row_scaled(A, b)
    P = sp.csc_matrix(P)
    scale = float(abs(P).max()) if P.nnz else 1.0
    scale = scale if scale > 0 else 1.0
    return P / scale, q / scale, G, h, A, b, scale, h_lower


#: Least relative violation, in the feasibility LP of :func:`infeasibility`, that
#: counts as "the constraints cannot all hold".
INFEASIBLE_TOL = 1e-7


def infeasibility(
    G: sp.spmatrix | None,
    h: np.ndarray | None,
    A: sp.spmatrix | None,
    b: np.ndarray | None,
    lb: np.ndarray | None,
    ub: np.ndarray | None,
    n: int,
    h_lower: np.ndarray | None = None,
) -> float:
    """The least relative violation ``s`` with which the constraints can hold.

    Solves the linear program ``min s`` s.t. ``G x − s (1 + |h|) ≤ h``,
    ``A x = b``, ``lb ≤ x ≤ ub``, ``s ≥ 0`` by HiGHS (``scipy.optimize.linprog``),
    whatever QP backend failed: ``s = 0`` when a feasible point exists. Rows
    of ``G`` and ``A`` should be scaled (as :func:`solve_qp` does). Two-sided
    rows (``h_lower ≤ G x``) are taken as their one-sided pairs (:func:`one_sided`).

    HiGHS runs in a child Python process: on some infeasible problems it
    crashed the interpreter that called it (exit 139), which must never end
    the caller's.

    Returns
    -------
    float
        ``s``; ``inf`` when even the equalities and box cannot hold; ``nan``
        (unknown) when the LP ends with any other status, crashes, or does not
        finish within 10 minutes.
    """
    import io
    import subprocess
    import sys
    import textwrap

    G, h, _, _ = one_sided(G, h, h_lower)
    k = 0 if G is None or h is None else h.size
    c = np.zeros(n + 1)
    c[-1] = 1.0
    lo = np.full(n, -np.inf) if lb is None else lb
    hi = np.full(n, np.inf) if ub is None else ub
    data = {"c": c, "bounds": np.column_stack([np.append(lo, 0.0), np.append(hi, np.inf)])}
    rows = {}
    if k:
        rows["ub"] = (sp.hstack([sp.csr_matrix(G), sp.csr_matrix(-(1 + np.abs(h))[:, None])]), h)
    if A is not None and b is not None and b.size:
        rows["eq"] = (sp.hstack([sp.csr_matrix(A), sp.csr_matrix((b.size, 1))]), b)
    for kind, (matrix, rhs) in rows.items():
        matrix = sp.csr_matrix(matrix)
        data |= {f"A_{kind}_{part}": getattr(matrix, part) for part in ("data", "indices")}
        data |= {f"A_{kind}_indptr": matrix.indptr, f"A_{kind}_shape": matrix.shape}
        data[f"b_{kind}"] = rhs
    child = textwrap.dedent("""
        import io, sys
        import numpy as np, scipy.sparse as sp
        from scipy.optimize import linprog
        d = np.load(io.BytesIO(sys.stdin.buffer.read()))
        rows = {}
        for kind in ("ub", "eq"):
            if f"b_{kind}" in d.files:
                parts = tuple(d[f"A_{kind}_{p}"] for p in ("data", "indices", "indptr"))
                shape = tuple(int(m) for m in d[f"A_{kind}_shape"])
                rows[f"A_{kind}"] = sp.csr_matrix(parts, shape=shape)
                rows[f"b_{kind}"] = d[f"b_{kind}"]
        res = linprog(d["c"], bounds=d["bounds"], method="highs", **rows)
        s = float("nan") if res.x is None else float(res.x[-1])
        print(int(res.status), repr(s))
    """)
    payload = io.BytesIO()
    np.savez(payload, **data)
    try:
        done = subprocess.run(
            [sys.executable, "-P", "-c", child],  # -P: not the working folder's modules
            input=payload.getvalue(),
            capture_output=True,
            timeout=600,
            check=True,
        )
        status, s = done.stdout.decode("ascii").split()
        status, gap = int(status), float(s)
    except (OSError, subprocess.SubprocessError, ValueError, UnicodeDecodeError):
        return float("nan")  # crashed, hung, or said something else: unknown
    if status == 2:  # the equalities and box alone cannot hold
        return float("inf")
    return gap if status == 0 else float("nan")


def _failed(solver: str, status: str, data: dict[str, Any], n: int) -> SolverError:
    """The typed error for a solve that ended without a solution.

    Whatever the backend said, a feasibility LP (:func:`infeasibility`)
    decides: :class:`InfeasibleError` when no point meets the constraints,
    :class:`SolverError` (with the backend's status) when one does or when
    the LP gives no answer (then the message says feasibility is unknown).
    """
    G, h, A, b, lb, ub, h_lower = (data.get(k) for k in CONSTRAINTS)
    gap = infeasibility(G, h, A, b, lb, ub, n, h_lower)
    if np.isnan(gap):
        return SolverError(
            f"{solver}: no solution (status: {status}); whether the constraints can all hold "
            f"is unknown (the feasibility LP found no answer); try another solver= or its "
            f"solver_settings"
        )
    if gap > INFEASIBLE_TOL:
        return InfeasibleError(
            f"{solver}: the constraints cannot all hold (status: {status}; the least "
            f"relative violation with which they can is {gap:.3g})"
        )
    return SolverError(
        f"{solver}: no solution (status: {status}), although the constraints can hold; "
        f"try another solver= or its solver_settings"
    )


def _result(
    x, P, q, scale, status, solver, build_time, solve_time, duals, iterations=None
) -> QPResult:
    """The solution ``x`` of the problem with objective ``scale · (P, q)`` (``P``, ``q``
    preconditioned); the duals belong to the preconditioned problem (rows and
    objective scaled)."""
    return QPResult(
        x=x,
        objective=float(scale * (0.5 * x @ (P @ x) + q @ x)),
        status=status,
        solver=solver,
        build_time=float(build_time),
        solve_time=float(solve_time),
        duals=duals,
        iterations=iterations,
    )

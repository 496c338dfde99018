"""The front door to the QP solvers: :func:`solve_qp`, :func:`solve_trial`, :func:`workspace`.

:func:`solve_trial` solves a constrained law's trial QP
(:class:`~ilc_opt.qp.stage_form.TrialQP`): the stage-wise backend takes the value,
every other backend its flat QP (:meth:`~ilc_opt.qp.stage_form.TrialQP.flat`).
:func:`solve_qp` looks the backend up in the dispatch table
(:data:`~ilc_opt.qp.settings.BACKENDS`; PIQP by default, :data:`DEFAULT_SOLVER`)
and turns every failure into a typed :class:`~ilc_opt.ILCError` (infeasibility
decided by a feasibility LP, whichever backend ran). :func:`workspace` gives the
solver object a law keeps across trials (:class:`OSQPWorkspace`,
:class:`PIQPWorkspace`, the stage-wise backend's): set up once, then only the
vectors change. The backends, one file each, are in :mod:`ilc_opt.qp.backends`;
their names, defaults and settings checks in :mod:`ilc_opt.qp.settings`; the
sparse prediction the QPs are posed with in :mod:`ilc_opt.qp.prediction`. Those
names can be imported from here too.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp

from ilc_opt.errors import ParameterError
from ilc_opt.qp.backends.osqp import OSQPWorkspace as OSQPWorkspace
from ilc_opt.qp.backends.piqp import PIQPWorkspace as PIQPWorkspace
from ilc_opt.qp.prediction import SparsePrediction as SparsePrediction
from ilc_opt.qp.result import INFEASIBLE_TOL as INFEASIBLE_TOL
from ilc_opt.qp.result import QPResult as QPResult
from ilc_opt.qp.result import infeasibility as infeasibility
from ilc_opt.qp.settings import CLARABEL_DEFAULTS as CLARABEL_DEFAULTS
from ilc_opt.qp.settings import DEFAULT_SOLVER as DEFAULT_SOLVER
from ilc_opt.qp.settings import OSQP_DEFAULTS as OSQP_DEFAULTS
from ilc_opt.qp.settings import PIQP_DEFAULTS as PIQP_DEFAULTS
from ilc_opt.qp.settings import backend
from ilc_opt.qp.settings import check_solver as check_solver
from ilc_opt.qp.settings import solver_settings as solver_settings
from ilc_opt.qp.stage_form import TrialQP

__all__ = [
    "OSQPWorkspace",
    "PIQPWorkspace",
    "QPResult",
    "infeasibility",
    "solve_qp",
    "solve_trial",
    "workspace",
]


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
    h_lower: np.ndarray | None = None,
    solver: str = DEFAULT_SOLVER,
    initvals: np.ndarray | None = None,
    **settings: Any,
) -> QPResult:
    """Minimise ``½ xᵀ P x + qᵀ x`` s.t. ``G x ≤ h``, ``A x = b``, ``lb ≤ x ≤ ub``.

    With ``h_lower`` the rows are two-sided, ``h_lower ≤ G x ≤ h``. The data are
    preconditioned first (unit rows in ``G`` and ``A``, the objective scaled to a
    unit largest Hessian entry), which leaves the solution unchanged and helps
    first-order solvers such as OSQP. PIQP's sparse backend (the default) and
    OSQP take two-sided rows as they are (:class:`~ilc_opt.qp.solve.PIQPWorkspace`);
    the other backends go through qpsolvers, as one-sided pairs.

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
    h_lower : ndarray (k,), optional
        Lower sides of the rows of ``G`` (``−inf`` where a row has none; ``h`` is
        then ``+inf`` where one has no upper side).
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
        When ``solver`` is not a qpsolvers backend, or is the constrained laws'
        own :data:`~ilc_opt.qp.settings.LAW_SOLVER` (it needs their stages).
    """
    entry = backend(solver)
    if entry.solve is None:
        raise ParameterError(
            f"solver: {entry.name!r} solves the stage-wise QP of a constrained law (it needs "
            f"the law's dynamics); solve_qp takes a qpsolvers backend, e.g. 'piqp'"
        )
    data = {"G": G, "h": h, "A": A, "b": b, "lb": lb, "ub": ub, "h_lower": h_lower}
    return entry.solve(P, q, initvals=initvals, **data, **settings)


def solve_trial(
    trial: TrialQP,
    solver: str,
    settings: dict[str, Any],
    kept: Any = None,
    initvals: np.ndarray | None = None,
) -> QPResult:
    """Solve a constrained law's trial QP with ``solver``.

    A backend that reads the stages (``"stagewise"``: no one-off solve in the
    dispatch table) takes ``trial`` itself; every other one takes its flat sparse QP
    (:meth:`~ilc_opt.qp.stage_form.TrialQP.flat`, the one adapter), through ``kept``
    or :func:`solve_qp`.

    Parameters
    ----------
    trial : TrialQP
        The QP, as the law posed it.
    solver : str
        The backend's name.
    settings : dict
        Its settings (:func:`solver_settings`), for a solve without ``kept``.
    kept : object, optional
        The workspace (:func:`workspace`) to solve with, kept by the caller across
        trials; without one the stage-wise backend is set up for this solve alone.
    initvals : ndarray, optional
        Warm start (backends that take one).

    Returns
    -------
    QPResult
    """
    if backend(solver).solve is None:  # it reads the stages
        ws = workspace(solver, settings) if kept is None else kept
        return ws.solve(trial, initvals=initvals)
    if kept is not None:
        return kept.solve(**trial.flat(), initvals=initvals)
    return solve_qp(**trial.flat(), solver=solver, initvals=initvals, **settings)


def workspace(solver: str, settings: dict[str, Any]) -> Any:
    """A solver object to keep across trials of one size, or ``None`` for ``solver``.

    OSQP (:class:`OSQPWorkspace`), PIQP's sparse backend
    (:class:`PIQPWorkspace`) and the constrained laws' own ``"stagewise"``
    (``ilc_opt.qp.backends.stagewise.StagewiseWorkspace``, whose ``solve`` takes the
    law's :class:`~ilc_opt.qp.stage_form.TrialQP`, see :func:`solve_trial`) keep their
    set-up while the matrices stay the same; other backends are set up by every
    :func:`solve_qp` call.

    Parameters
    ----------
    solver : str
        The backend's name.
    settings : dict
        Its settings (:func:`solver_settings`).
    """
    make = backend(solver).workspace
    return None if make is None else make(settings)

"""The dispatch table of QP backends, and the checks of a user's ``solver`` and settings.

:data:`BACKENDS` holds one :class:`~ilc_opt.qp.result.Backend` per backend of
:mod:`ilc_opt.qp.backends` (qpsolvers' ``solve_function[name]`` pattern); any other
installed qpsolvers backend is served through qpsolvers
(:func:`~ilc_opt.qp.backends.via_qpsolvers.generic`). :func:`backend` looks a
name up, :func:`check_solver` refuses an unknown or missing one, and
:func:`solver_settings` fills in a backend's defaults and refuses settings it
does not know.
"""

from __future__ import annotations

from typing import Any

from ilc_opt.errors import ParameterError, SolverError
from ilc_opt.qp.backends.osqp import OSQP, OSQP_DEFAULTS
from ilc_opt.qp.backends.piqp import PIQP, PIQP_DEFAULTS
from ilc_opt.qp.backends.stagewise import STAGEWISE
from ilc_opt.qp.backends.via_qpsolvers import CLARABEL, CLARABEL_DEFAULTS, generic
from ilc_opt.qp.result import Backend

__all__ = [
    "BACKENDS",
    "CLARABEL_DEFAULTS",
    "DEFAULT_SOLVER",
    "LAW_SOLVER",
    "OSQP_DEFAULTS",
    "PIQP_DEFAULTS",
    "SOLVER_ALIASES",
    "SOLVER_EXTRAS",
    "backend",
    "check_solver",
    "solver_settings",
]

#: The backends by ``solver=`` name.
BACKENDS: dict[str, Backend] = {b.name: b for b in (STAGEWISE, PIQP, OSQP, CLARABEL)}

#: Names that scripts and experiment stores written before may hold, and the backend
#: each names now (``"riccati"`` was the stage-wise backend's name before 0.1.0).
SOLVER_ALIASES = {"riccati": "stagewise"}

#: What installs each listed backend.
SOLVER_EXTRAS = {name: b.extra for name, b in BACKENDS.items()}

#: The backend of every QP-based law unless ``solver=`` names another. PIQP
#: (Schwan, Jiang, Kuhn, Jones, "PIQP: a proximal interior-point quadratic
#: programming solver", IEEE CDC 2023) is a sparse interior-point method, so it
#: does not stop short on the flat, ill-conditioned costs of ILC the way a
#: first-order method can; ``ilc-opt benchmark-qp`` measures how often each
#: backend solves, how accurately and how fast.
DEFAULT_SOLVER = "piqp"

#: The backend of the constrained laws (every :class:`~ilc_opt.laws.constrained.base.QPLaw`) unless
#: ``solver=`` names another: ilc-opt's own interior-point method (Mehrotra's
#: predictor-corrector) with one Riccati sweep per iteration on the stage-wise trial
#: QP, PIQP (:data:`PIQP_DEFAULTS`) behind it for a QP that is not stage-wise or a
#: run that stops short (module ``ilc_opt.qp.backends.stagewise``). Its ``solver_settings``:
#: ``eps_abs`` (1e-8) and ``eps_rel`` (1e-9) on the residuals, ``eps_gap_abs`` and
#: ``eps_gap_rel`` (1e-10) on the gap, ``max_iter`` (40), and ``fallback`` (PIQP's
#: settings). It needs the law's stage structure, so :func:`~ilc_opt.qp.solve.solve_qp`
#: does not take it.
LAW_SOLVER = STAGEWISE.name


def check_solver(solver: Any) -> str:
    """The backend's name, refused when qpsolvers does not know it or it is not installed.

    Parameters
    ----------
    solver : str
        A backend name, e.g. ``"piqp"``, ``"osqp"``, ``"clarabel"``, any
        qpsolvers backend, or :data:`LAW_SOLVER` (``"stagewise"``, the
        constrained laws' own; ``"riccati"``, its name before, is read as it,
        :data:`SOLVER_ALIASES`).

    Returns
    -------
    str
        The backend's name (an alias replaced by the name).

    Raises
    ------
    ParameterError
        When there is no backend of that name.
    SolverError
        When the backend exists but is not installed (the message names the
        package to install).
    """
    import qpsolvers
    import qpsolvers.solvers

    solver = SOLVER_ALIASES.get(solver, solver) if isinstance(solver, str) else solver
    if solver == LAW_SOLVER:
        return solver
    installed = sorted(qpsolvers.available_solvers)
    if not isinstance(solver, str) or not hasattr(qpsolvers.solvers, f"{solver}_solve_problem"):
        raise ParameterError(
            f"solver: expected {LAW_SOLVER!r} or a qpsolvers backend name (installed: "
            f"{installed}), got {solver!r}"
        )
    if solver not in installed:
        extra = SOLVER_EXTRAS.get(solver, f"the {solver!r} package")
        raise SolverError(
            f"solver: {solver!r} is not installed; install {extra}. Installed: {installed}"
        )
    return solver


def backend(solver: Any) -> Backend:
    """The table's entry of ``solver`` (checked by :func:`check_solver`).

    Parameters
    ----------
    solver : str
        The backend's name.

    Returns
    -------
    Backend
        Its entry of :data:`BACKENDS`, or for another qpsolvers backend one that
        calls it through qpsolvers.
    """
    solver = check_solver(solver)
    return BACKENDS.get(solver) or generic(solver)


def solver_settings(solver: str, settings: dict[str, Any] | None) -> dict[str, Any]:
    """The backend's defaults updated by ``settings``, every key checked.

    OSQP starts from :data:`OSQP_DEFAULTS`, PIQP from :data:`PIQP_DEFAULTS`,
    Clarabel from :data:`CLARABEL_DEFAULTS`, other backends from their own.
    Keys a backend does not know are refused here rather than ignored
    (qpsolvers passes PIQP's unknown settings over in silence).

    Raises
    ------
    ParameterError
        When ``settings`` is not a dict or holds a key the backend does not
        accept (osqp 0.6 names such as ``polish`` are refused with their osqp 1.x
        name).
    """
    entry = backend(solver)
    if settings is not None and not isinstance(settings, dict):
        raise ParameterError(f"solver_settings: expected a dict, got {type(settings).__name__}")
    settings = dict(settings or {})
    old = sorted(set(settings) & set(entry.renamed))
    if old:
        new = [entry.renamed[k] for k in old]
        raise ParameterError(
            f"solver_settings: {entry.name} 1.x renamed {old} to {new}; pass the new names"
        )
    known = entry.setting_names()
    if known is not None:
        unknown = sorted(set(settings) - known)
        if unknown:
            raise ParameterError(
                f"solver_settings: {entry.name} has no settings {unknown}; it accepts "
                f"{sorted(known)}"
            )
    return {**entry.defaults, **settings}

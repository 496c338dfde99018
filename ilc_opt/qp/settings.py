"""The QP backends: their names, the extras that install them, their default settings
and the checks of a user's ``solver`` and ``solver_settings``."""

from __future__ import annotations

from typing import Any

from ilc_opt.errors import ParameterError, SolverError

__all__ = [
    "CLARABEL_DEFAULTS",
    "DEFAULT_SOLVER",
    "LAW_SOLVER",
    "OSQP_DEFAULTS",
    "PIQP_DEFAULTS",
    "SOLVER_EXTRAS",
    "check_solver",
    "solver_settings",
]

#: Extras that bring optional qpsolvers backends (pyproject ``[project.optional-dependencies]``).
SOLVER_EXTRAS = {
    "osqp": "ilc-opt (osqp is a dependency)",
    "piqp": "ilc-opt (piqp is a dependency)",
    "clarabel": "ilc-opt[solvers]",
}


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
LAW_SOLVER = "riccati"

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

#: PIQP settings used unless the user passes ``solver_settings``: a duality gap of
#: 1e-10, for one or two more interior-point iterations than PIQP's own 1e-8, which
#: can leave a box-constrained projection short of the exact clip.
PIQP_DEFAULTS = {"eps_duality_gap_abs": 1e-10, "eps_duality_gap_rel": 1e-10}

#: Clarabel settings used unless the user passes ``solver_settings``: gaps and
#: feasibility of 1e-11 (Clarabel's own defaults are 1e-8, at which it can report
#: "Solved" with a cost measurably above the optimum; ``ilc-opt benchmark-qp``).
CLARABEL_DEFAULTS = {"tol_gap_abs": 1e-11, "tol_gap_rel": 1e-11, "tol_feas": 1e-11}

#: Settings renamed in osqp 1.0, refused with the new name.
_OSQP_RENAMED = {"polish": "polishing", "warm_start": "warm_starting"}


def _setting_names(solver: str) -> set[str] | None:
    """The settings a backend accepts, or ``None`` where it cannot be asked."""
    common = {"verbose"}
    if solver == LAW_SOLVER:
        from ilc_opt.qp.backends._stage_ipm import IPM_DEFAULTS

        return set(IPM_DEFAULTS) | {"fallback"}
    if solver == "osqp":
        import osqp

        names = {k for k in osqp.OSQP().ext.OSQPSettings.__dict__ if not k.startswith("_")}
        return names | common | {"solver_type", "cg_preconditioner"}
    if solver == "piqp":
        import piqp

        settings = piqp.SparseSolver().settings
        return {k for k in dir(settings) if not k.startswith("_")} | common | {"backend"}
    if solver == "clarabel":
        import clarabel

        settings = clarabel.DefaultSettings()
        return {k for k in dir(settings) if not k.startswith("_")} - {"default"} | common
    return None


def check_solver(solver: Any) -> str:
    """Refuse a backend name that qpsolvers does not know or that is not installed.

    Parameters
    ----------
    solver : str
        A qpsolvers backend name, e.g. ``"piqp"``, ``"osqp"``, ``"clarabel"``, or
        :data:`LAW_SOLVER` (``"riccati"``, the constrained laws' own).

    Returns
    -------
    str
        ``solver``.

    Raises
    ------
    ParameterError
        When qpsolvers has no backend of that name.
    SolverError
        When the backend exists but is not installed (the message names the
        package to install).
    """
    import qpsolvers
    import qpsolvers.solvers

    if solver == LAW_SOLVER:
        return solver
    installed = sorted(qpsolvers.available_solvers)
    if not isinstance(solver, str) or not hasattr(qpsolvers.solvers, f"{solver}_solve_problem"):
        raise ParameterError(
            f"solver: expected a qpsolvers backend name (installed: {installed}), got {solver!r}"
        )
    if solver not in installed:
        extra = SOLVER_EXTRAS.get(solver, f"the {solver!r} package")
        raise SolverError(
            f"solver: {solver!r} is not installed; install {extra}. Installed: {installed}"
        )
    return solver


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
    check_solver(solver)
    if settings is not None and not isinstance(settings, dict):
        raise ParameterError(f"solver_settings: expected a dict, got {type(settings).__name__}")
    settings = dict(settings or {})
    if solver == "osqp":
        old = sorted(set(settings) & set(_OSQP_RENAMED))
        if old:
            new = [_OSQP_RENAMED[k] for k in old]
            raise ParameterError(
                f"solver_settings: osqp 1.x renamed {old} to {new}; pass the new names"
            )
    known = _setting_names(solver)
    if known is not None:
        unknown = sorted(set(settings) - known)
        if unknown:
            raise ParameterError(
                f"solver_settings: {solver} has no settings {unknown}; it accepts {sorted(known)}"
            )
    defaults = {"osqp": OSQP_DEFAULTS, "piqp": PIQP_DEFAULTS, "clarabel": CLARABEL_DEFAULTS}
    defaults = defaults.get(solver, {})
    return {**defaults, **settings}

"""The problem of :class:`~ilc_opt.CustomCostILC`: the whole next trial as CasADi expressions.

One trial length ``N`` gives one problem, built once. Its decision vector is
the sparse prediction's ``z = [Δu; X_1; X_2; ...]``
(:class:`~ilc_opt.qp.solve.SparsePrediction`): the input change ``Δu = u_{k+1} − u_k``
and, for the law's model and every signal model, its states over the trial,
tied to ``Δu`` by the dynamics as equality rows (``x(i+1) = A_i x(i) + B_i Δu(i)``,
``x(0) = 0``, per sample for a time-varying model). No dense ``G`` is formed:
the change of the outputs is ``M z`` with the sparse output map ``M``. What the
user's callbacks see is a :class:`~ilc_opt.laws.custom.context.TrialContext`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
import scipy.sparse as sp

from ilc_opt._checks import as_signal
from ilc_opt.errors import DimensionError, InfeasibleError, ModelError, SolverError
from ilc_opt.laws.custom._casadi import (
    Evaluator,
    Pattern,
    at_zero_of,
    bounds_of,
    describe,
    elementwise,
    expanded,
    quadratic_model_holds,
    vector,
)
from ilc_opt.laws.custom._kkt import KKTSolver
from ilc_opt.laws.custom.context import TrialContext, _call
from ilc_opt.qp.solve import QPResult, SparsePrediction, solve_qp
from ilc_opt.systems.linear import LinearModel

__all__ = ["NLP_DEFAULTS", "Problem", "build"]

#: IPOPT options used unless ``nlp_options`` overrides them: silent, failures
#: reported through the return status (turned into :class:`~ilc_opt.SolverError` here),
#: the problem expanded to CasADi's scalar graph (SX) when it can be (faster),
#: and a tighter tolerance than IPOPT's 1e-8 on its *scaled* error, which on
#: these problems leaves the input off by about 1e-5 (the QP path is exact to
#: rounding).
NLP_DEFAULTS: dict[str, Any] = {
    "print_time": False,
    "error_on_fail": False,
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "ipopt.tol": 1e-10,
    "expand": True,
}

#: IPOPT return statuses accepted as a solution.
_NLP_OK = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: IPOPT return statuses that mean the constraints cannot all hold.
_NLP_INFEASIBLE = ("Infeasible_Problem_Detected",)


@dataclass
class Problem:
    """The optimisation problem of one trial length, built once by :func:`build`.

    Attributes
    ----------
    kind : str
        ``"qp"`` or ``"nlp"``.
    pred : SparsePrediction
        The decision vector's layout (``Δu`` first).
    pack : Evaluator
        ``(u_k, y_k, e_k, ŷ_k, s_k...) -> p``, the solver's parameter vector
        (``ŷ_k = G u_k + w``, the model's response to the last input from scratch).
    signal_names : tuple of str
        The signals of ``pack``, in order.
    needs_y : bool
        Whether the problem reads ``y_k``.
    needs_model : bool
        Whether the problem reads ``ŷ_k`` (the callbacks use ``ctx.y_model``).
    bounds : casadi.Function
        ``p -> (lbg, ubg)``.
    qp, patterns
        ``(x, p) -> (f, ∇f, nz(∇²f), g, nz(∂g/∂x))`` and the patterns of
        ``∇²f`` and ``∂g/∂x`` (kind ``"qp"``).
    nlp : casadi.Function or None
        IPOPT (kind ``"nlp"``).
    build_time : float
        Seconds spent building.
    """

    kind: str
    pred: SparsePrediction
    pack: Evaluator
    signal_names: tuple[str, ...]
    needs_y: bool
    needs_model: bool
    bounds: ca.Function
    qp: ca.Function | None
    patterns: tuple[Pattern, Pattern] | None
    nlp: ca.Function | None
    build_time: float
    #: ``(∇²f, ∂g/∂x, p -> (f, ∇f, g, lbg, ubg) at x = 0)`` when the matrices do not
    #: depend on ``p``: then a trial only evaluates the vectors, in one call.
    _constant: tuple[sp.csc_matrix, sp.csr_matrix, Evaluator] | None = field(
        default=None, repr=False
    )
    _kkt: KKTSolver | None = field(default=None, repr=False)

    def parameters(
        self,
        u: np.ndarray,
        y: Any,
        e: np.ndarray,
        signals: Mapping[str, Any] | None,
        y_model: np.ndarray | None = None,
    ) -> np.ndarray:
        """The parameter vector of the last trial; ``y`` and each signal checked where used.

        ``y_model`` is ``G u + w`` (``None`` is taken as zeros: pass it when
        :attr:`needs_model`).

        Raises
        ------
        DimensionError
            When ``y`` or a signal the problem uses is missing or has the wrong shape.
        """
        p, N = e.shape
        if y is None and self.needs_y:
            raise DimensionError(
                "y: the cost or constraints use ctx.y_k or ctx.y_next, so update() needs the "
                "measured outputs y (p, N); got None"
            )
        y = np.zeros((p, N)) if y is None else y  # checked by Law.update
        y_model = np.zeros((p, N)) if y_model is None else y_model
        values = []
        for name, rows in zip(self.signal_names, self._signal_rows(), strict=True):
            if signals is None or name not in signals:
                got = "no signals" if not signals else f"signals {sorted(signals)}"
                raise DimensionError(f"signals: expected {name!r} (a signal model's), got {got}")
            values.append(as_signal(signals[name], rows, N, f"signals[{name!r}]"))
        return self.pack(u, y, e, y_model, *values)[0]

    def _signal_rows(self) -> list[int]:
        return [self.pack.function.size1_in(4 + i) for i in range(len(self.signal_names))]

    def solve(
        self, z0: np.ndarray | None, p: np.ndarray, solver: str, settings: dict[str, Any]
    ) -> tuple[np.ndarray, float, str, dict[str, Any]]:
        """``(z, objective, status, extra)``: the solution from the warm start ``z0``."""
        z0 = np.zeros(self.pred.size) if z0 is None else z0
        if self.kind == "qp":
            return self._solve_qp(z0, p, solver, settings)
        return self._solve_nlp(z0, p)

    def _solve_qp(self, z0, p, solver, settings):
        if self._constant is not None:
            H, J, at_zero = self._constant
            f0, grad, g0, lbg, ubg = at_zero(p)
            lbg, ubg = bounds_of(lbg, ubg)
        else:
            lbg, ubg = bounds_of(*self.bounds(p))
            f0, grad, hess, g0, jac = self.qp(np.zeros(z0.size), p)
            H, J = self.patterns[0].csc(hess), self.patterns[1].csc(jac).tocsr()
        f0, grad, g0 = float(vector(f0)[0]), vector(grad), vector(g0)
        lower, upper = lbg - g0, ubg - g0  # lbg ≤ g0 + J x ≤ ubg
        eq = lbg == ubg
        if self._constant is not None and eq.all():
            fast = self._kkt_solve(H, J, grad, lower)
            if fast is not None:
                return fast.x, f0 + fast.objective, fast.status, {"qp": fast}
        up = ~eq & np.isfinite(upper)
        low = ~eq & np.isfinite(lower)
        G = sp.vstack([J[up], -J[low]], format="csc")
        h = np.concatenate([upper[up], -lower[low]])
        result: QPResult = solve_qp(
            H,
            grad,
            G=G if G.shape[0] else None,
            h=h if G.shape[0] else None,
            A=J[eq] if eq.any() else None,
            b=lower[eq] if eq.any() else None,
            solver=solver,
            initvals=z0,
            **settings,
        )
        return result.x, f0 + result.objective, result.status, {"qp": result}

    def _kkt_solve(self, H, J, q, b):
        """Only equalities and fixed matrices: a :class:`~ilc_opt.laws.custom._kkt.KKTSolver`,
        built on first use; ``None`` when it cannot solve (the QP backend then does)."""
        if self._kkt is None:
            self._kkt = KKTSolver(H, J)
        return self._kkt.solve(q, b) if self._kkt.ok else None

    def _solve_nlp(self, z0, p):
        lbg, ubg = bounds_of(*self.bounds(p))
        try:
            sol = self.nlp(x0=z0, p=p, lbg=lbg, ubg=ubg)
        except RuntimeError as exc:
            raise SolverError(f"ipopt: the solve failed ({exc})") from exc
        stats = self.nlp.stats()
        status = str(stats.get("return_status", "unknown"))
        x = vector(sol["x"])
        if status in _NLP_INFEASIBLE:
            raise InfeasibleError(f"ipopt: the constraints cannot all hold (status: {status})")
        if status not in _NLP_OK or not np.all(np.isfinite(x)):
            raise SolverError(
                f"ipopt: no solution (status: {status}; expected one of {', '.join(_NLP_OK)})"
            )
        return x, float(sol["f"]), status, {"iterations": int(stats.get("iter_count", -1))}


def _signal(matrix: sp.spmatrix, z: ca.MX, rows: int, N: int) -> ca.MX:
    """``M z`` reshaped to a ``(rows, N)`` signal (``M z`` is time-major)."""
    return ca.reshape(ca.mtimes(ca.DM(sp.csc_matrix(matrix)), z), rows, N)


def build(
    model: LinearModel,
    N: int,
    cost: Callable[..., Any],
    constraints: Callable[..., Any] | None,
    signal_models: Mapping[str, LinearModel],
    nlp_options: dict[str, Any],
    e_now: np.ndarray | None = None,
    u_now: np.ndarray | None = None,
) -> Problem:
    """Pose the problem for trials of ``N`` samples, call the callbacks once, compile it.

    QP or NLP: ``casadi.is_quadratic`` of the cost and ``casadi.is_linear`` of the
    constraints in ``z``, confirmed numerically (the quadratic model at
    ``z = 0`` must reproduce cost and constraints at random points, which
    catches ``fabs``, ``sign`` or ``if_else`` that the structural test takes
    for quadratic). ``e_now``, ``u_now`` are the parameters of that check.
    """
    start = time.perf_counter()
    m, p = model.n_inputs, model.n_outputs
    names = tuple(signal_models)
    pred = SparsePrediction(m, N, [model, *signal_models.values()])
    opti = ca.Opti()
    z = opti.variable(pred.size)
    u_k, y_k, e_k = opti.parameter(m, N), opti.parameter(p, N), opti.parameter(p, N)
    model_k = opti.parameter(p, N)  # G u_k + w: the model's response to u_k from scratch
    s_k = [opti.parameter(signal_models[n].n_outputs, N) for n in names]
    dynamics = pred.dynamics()
    if dynamics.shape[0]:
        opti.subject_to(ca.mtimes(ca.DM(sp.csc_matrix(dynamics)), z) == 0)
    du = ca.reshape(z[: m * N], m, N)
    change = _signal(pred.output_map(model), z, p, N)
    ctx = TrialContext(
        u_next=u_k + du,
        du=du,
        y_next=y_k + change,
        e_next=e_k - change,
        y_model=model_k + change,
        u_k=u_k,
        y_k=y_k,
        e_k=e_k,
        signals={
            n: s + _signal(pred.output_map(signal_models[n]), z, s.shape[0], N)
            for n, s in zip(names, s_k, strict=True)
        },
        N=N,
        dt=model.dt,
    )
    opti.minimize(_cost_expression(cost, ctx, z))
    if constraints is not None:
        for constraint in _constraint_list(constraints, ctx, z):
            opti.subject_to(constraint)

    x, par, f, g = opti.x, opti.p, opti.f, opti.g
    pack = Evaluator(expanded(ca.Function("pack", [u_k, y_k, e_k, model_k, *s_k], [par])))
    used = ca.veccat(f, g, opti.lbg, opti.ubg)
    needs_y = bool(ca.depends_on(used, ca.vec(y_k)))
    needs_model = bool(ca.depends_on(used, ca.vec(model_k)))
    bounds = expanded(ca.Function("custom_cost_bounds", [par], [opti.lbg, opti.ubg]))
    data = patterns = constant = None
    if ca.is_quadratic(f, x) and ca.is_linear(g, x):
        hess, grad = ca.hessian(f, x)
        jac = ca.jacobian(g, x)
        # The matrices leave as their non-zeros; their patterns are fixed, kept here.
        patterns = (Pattern.of(hess), Pattern.of(jac))
        data = expanded(
            ca.Function("custom_cost_qp", [x, par], [f, grad, hess.nz[:], g, jac.nz[:]])
        )
        e_test = np.zeros((p, N)) if e_now is None else e_now
        u_test = np.zeros((m, N)) if u_now is None else u_now
        s_test = [np.zeros(s.shape) for s in s_k]
        p_test = pack(u_test, np.zeros((p, N)), e_test, np.zeros((p, N)), *s_test)[0]
        if not quadratic_model_holds(data, patterns, x.numel(), p_test):
            data = patterns = None
        elif not (ca.depends_on(hess, par) or ca.depends_on(jac, par)):
            # Matrices fixed across trials: built once (only vectors change per trial).
            _, _, h_nz, _, j_nz = data(np.zeros(x.numel()), p_test)
            at_zero = at_zero_of(x, par, [f, grad, g, opti.lbg, opti.ubg])
            constant = (patterns[0].csc(h_nz), patterns[1].csc(j_nz).tocsr(), at_zero)
    nlp = None if data is not None else _nlpsol({"x": x, "p": par, "f": f, "g": g}, nlp_options)
    return Problem(
        kind="nlp" if data is None else "qp",
        pred=pred,
        pack=pack,
        signal_names=names,
        needs_y=needs_y,
        needs_model=needs_model,
        bounds=bounds,
        qp=data,
        patterns=patterns,
        nlp=nlp,
        build_time=time.perf_counter() - start,
        _constant=constant,
    )


def _cost_expression(cost: Callable[..., Any], ctx: TrialContext, z: ca.MX) -> ca.MX:
    value, decision, _ = _call(cost, "cost", ctx)
    if not isinstance(value, ca.MX):
        raise ModelError(
            f"cost: expected a scalar CasADi expression of {decision}, got {describe(value)}"
        )
    if value.shape != (1, 1):
        raise ModelError(
            f"cost: expected a scalar (1×1) expression, got an MX of shape {value.shape} "
            "(sum it, e.g. ca.sumsqr(...) or ca.sum1(ca.sum2(...)))"
        )
    if not ca.depends_on(value, z):
        raise ModelError(f"cost: expected an expression that depends on {decision}, got a constant")
    return value


def _constraint_list(constraints: Callable[..., Any], ctx: TrialContext, z: ca.MX) -> list:
    items, decision, last = _call(constraints, "constraints", ctx)
    if not isinstance(items, list | tuple):
        raise ModelError(
            "constraints: expected a list of CasADi comparisons (u <= 0.2, ...), got "
            f"{describe(items)}"
        )
    out = []
    for i, item in enumerate(items):
        out.append(elementwise(item, f"constraints[{i}]"))
        if not ca.depends_on(item, z):
            raise ModelError(
                f"constraints[{i}]: expected a comparison involving {decision}, got one that "
                f"depends only on {last} or constants"
            )
    return out


def _nlpsol(nlp: dict[str, ca.MX], options: dict[str, Any]) -> ca.Function:
    options = dict(options)
    try:
        return ca.nlpsol("custom_cost", "ipopt", nlp, options)
    except RuntimeError as exc:
        if not options.get("expand"):
            raise SolverError(f"ipopt: could not build the NLP ({exc})") from exc
    options["expand"] = False  # an operation without a scalar (SX) form
    try:
        return ca.nlpsol("custom_cost", "ipopt", nlp, options)
    except RuntimeError as exc:
        raise SolverError(f"ipopt: could not build the NLP ({exc})") from exc

"""ILC with a user-written cost and constraints: a sparse QP (PIQP) or an NLP (IPOPT) per trial."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from ilc_opt._checks import as_signal, check_finite, positive_int, safe_norm
from ilc_opt.errors import ArgumentError, DimensionError, ModelError
from ilc_opt.laws.base import UpdateResult
from ilc_opt.laws.custom.context import TrialContext, convention
from ilc_opt.laws.custom.problem import NLP_DEFAULTS, Problem, build
from ilc_opt.laws.lifted_law import LiftedLaw
from ilc_opt.qp.solve import DEFAULT_SOLVER
from ilc_opt.qp.solve import solver_settings as checked_settings
from ilc_opt.systems.linear import LinearModel, require_model

__all__ = ["NLP_DEFAULTS", "CustomCostILC", "TrialContext"]


class CustomCostILC(LiftedLaw):
    """ILC whose next input minimises a cost written by the user, under their constraints.

    After trial ``k`` the law solves, on the model's prediction of the next trial::

        min_{u_{k+1}}  cost(ctx)      s.t.  every comparison in constraints(ctx),

    and returns ``u_{k+1}``. ``ctx``
    (:class:`~ilc_opt.laws.custom.context.TrialContext`) holds CasADi
    expressions of the whole next trial, each ``(channels, N)`` on the time
    grid of docs/conventions.md: ``ctx.u_next`` (the decision variable),
    ``ctx.du = u_next − u_k``, the prediction ``ctx.y_next = y_k + G Δu`` and
    ``ctx.e_next = e_k − G Δu``, the model's own prediction ``ctx.y_model =
    G u_next + w`` (``w`` = ``offset``), the last trial ``ctx.u_k``, ``ctx.y_k``,
    ``ctx.e_k``, the predicted logged signals ``ctx.signals[name] = s_k + G_s
    Δu`` (one per entry of ``signal_models``), ``ctx.N`` and ``ctx.dt``.
    ``cost`` returns a scalar expression; ``constraints`` a list of
    comparisons built with ``<=``, ``>=`` or ``==``, elementwise on matrices
    (``ctx.u_next <= 0.2``, ``ca.diff(ctx.u_next, 1, 1) >= -0.05``,
    ``ctx.e_next[:, -1] == 0``; a double inequality as
    ``ca.Opti.bounded(lb, x, ub)``, since Python's chained ``lb <= x <= ub``
    does not work on CasADi symbols).

    **Two calling conventions**, told apart by the callback's signature
    (:func:`~ilc_opt.laws.custom.context.convention`): a callable of one
    positional argument gets ``ctx``; one of three gets ``(e, u, u_prev) =
    (ctx.e_next, ctx.u_next, ctx.u_k)``, the original interface, unchanged.

    **Example: norm-optimal ILC as a custom cost.** With positive scalars
    ``q`` and ``w`` this gives the same update as
    :class:`~ilc_opt.NormOptimalILC` ``(model, q, w)``; the second law adds
    input bounds, a limit on the rate of change of the input and bounds on
    the predicted outputs (``update`` then needs the measured ``y``)::

        import casadi as ca

        def cost(ctx):
            return q * ca.sumsqr(ctx.e_next) + w * ca.sumsqr(ctx.du)

        law = CustomCostILC(model, cost)
        bounded = CustomCostILC(
            model,
            cost,
            lambda ctx: [
                ca.Opti.bounded(-0.2, ctx.u_next, 0.2),
                ca.Opti.bounded(-0.05, ca.diff(ctx.u_next, 1, 1), 0.05),  # u(t+1) − u(t)
                ca.Opti.bounded(-1.1, ctx.y_next, 1.1),
            ],
        )

    **Two predictions of the next outputs.** ``ctx.y_next = y_k + G Δu``
    starts from the trial just measured and trusts the model only for the
    change: its error is the model's error on ``Δu``, which vanishes as the
    input converges, so an output bound written on it comes to hold on the
    plant itself (the bounds of the built-in constrained laws are of this
    kind). ``ctx.y_model = G u_next + w`` is the model's response from scratch,
    ``w`` its response to the reference (``offset``): it ignores the
    measurement, and on a plant that differs from the model it is off by the
    model's error on the whole input, trial after trial. Use ``y_next`` for
    bounds that must hold on the plant; ``y_model`` to write a published law
    that predicts from the model (e.g. Liao-McPherson et al.'s constrained
    ILC as IterativeLearningControl2.jl implements it, ``ŷ = G v + w``), or
    where the measured ``y_k`` carries disturbances that should not be
    carried into the prediction. A cost may use one and a constraint the
    other.

    **Prediction without a dense G.** The decision vector is ``z = [Δu; X_1;
    ...]`` of :class:`~ilc_opt.qp.solve.SparsePrediction`: the input change and the
    states over the trial of the model and of each signal model, tied by the
    dynamics as equality constraints (``x(0) = 0``, ``x(i+1) = A_i x(i) + B_i
    Δu(i)``, constant or time-varying), the outputs read from the states
    (each with its own delay, :func:`~ilc_opt.lifted.ltv.next_state_output`). Every
    matrix then has O(N) non-zeros for costs that are sums over samples.

    **QP or NLP.** The problem is posed with :class:`casadi.Opti`, which also
    brings the constraints to the form ``lbg ≤ g(z) ≤ ubg``. It is solved as a
    QP when the cost is quadratic and ``g`` affine in ``z``
    (``casadi.is_quadratic`` / ``casadi.is_linear``, confirmed numerically: the
    quadratic model at ``z = 0`` must reproduce the cost and constraints at
    random points, which catches non-smooth operations such as ``fabs`` that
    the structural test takes for quadratic). The QP's Hessian and constraint
    Jacobian are built once when they do not depend on the last trial (else
    every trial); equality rows go to the solver as ``A z = b`` and the finite
    sides of the others as ``G z ≤ h``, solved by :func:`~ilc_opt.qp.solve.solve_qp`
    (PIQP by default, infeasibility decided by a feasibility LP whatever the
    backend). Otherwise IPOPT solves the NLP (``casadi.nlpsol``). Both are
    warm-started from the previous trial's solution. A quadratic cost must be
    convex for the QP solver; the NLP path needs a cost that is twice
    differentiable (smooth ``|x|`` as ``sqrt(ε + x²)``).

    **Cost of building.** The first update for a trial length ``N`` calls
    ``cost`` and ``constraints`` once on symbols, builds the problem and
    compiles its derivatives (and, for an NLP, IPOPT's interface); every
    later trial of that length only evaluates them and solves. For a QP whose
    matrices do not depend on the last trial that is one evaluation of the
    vectors at ``z = 0`` (linear term, constraint values, bounds) on the
    scalar graph, read straight into NumPy, and, without inequalities, one
    solve with the KKT factorisation kept from the first trial.
    :meth:`kind` builds ahead of the first trial and reports the choice.

    Each :meth:`~ilc_opt.Law.update`: solve this trial's problem for ``u_{k+1}``; ``y``
    and ``signals`` are read when the problem uses them (``DimensionError`` when one it
    uses is missing).

    The predicted ``‖e_k − G Δu‖`` (2-norm), the solver status and, in ``info``,
    ``"kind"`` (``"qp"`` or ``"nlp"``), ``"objective"`` (the cost at the solution),
    ``"build_time"`` (seconds spent building the problem in this call, 0 once built) and
    ``"iterations"`` (NLP) or ``"qp"`` (the :class:`~ilc_opt.qp.solve.QPResult`).

    Parameters
    ----------
    model : LinearModel or control system
        The discrete model the law trusts (ILC signal to outputs), constant
        or time-varying; a python-control system is converted
        (:class:`~ilc_opt.Law`).
    cost : callable
        ``cost(ctx)`` or ``cost(e, u, u_prev)`` returning a scalar CasADi
        expression.
    constraints : callable, optional
        ``constraints(ctx)`` or ``constraints(e, u, u_prev)`` returning a list
        (or tuple) of CasADi comparisons.
    signal_models : dict, optional
        Name to LinearModel: models from the ILC signal to logged signals (as in
        :class:`~ilc_opt.SignalConstraint`): ``ctx.signals[name]`` predicts
        each from ``signals[name]`` given to :meth:`~ilc_opt.Law.update`.
    offset : array_like, shape (p, N), optional
        ``w`` of ``ctx.y_model = G u_next + w``: the model's outputs for a zero
        ILC signal (e.g. its response to the reference, the ``offset`` of a
        :class:`~ilc_opt.LinearPlant` or :class:`~ilc_opt.ClosedLoopILC`). It
        fixes the trial length ``N``; without it ``w = 0``.
    solver : str
        The qpsolvers backend for the QP path; ``"piqp"`` (a dependency) by
        default.
    solver_settings : dict, optional
        Keyword arguments of the QP solver, checked against the backend's
        (:func:`~ilc_opt.qp.solve.solver_settings`).
    nlp_options : dict, optional
        Options of ``casadi.nlpsol`` for the NLP path (e.g. ``{"ipopt.tol":
        1e-10}``); they update :data:`~ilc_opt.laws.custom.problem.NLP_DEFAULTS`.
    allow_singular : bool
        Accept a model whose outputs cannot be steered independently
        (:func:`~ilc_opt.laws.lifted_law.check_decoupling`), with a warning.

    Attributes
    ----------
    needs_y : bool
        Whether a callback is of one argument, so may read ``ctx.y_k`` or
        ``ctx.y_next`` (the three-argument form never reads ``y``). ``y`` is
        then required by :meth:`~ilc_opt.Law.update` exactly when the
        problem built depends on it (a ``DimensionError`` otherwise).
    needs_signals : bool
        Whether ``signal_models`` are given; each one's signal is then
        required by :meth:`~ilc_opt.Law.update`.

    Raises
    ------
    ArgumentError
        When ``signal_models`` is not a dict.
    DimensionError
        When ``offset`` is not ``(p, N)``, or (from :meth:`~ilc_opt.Law.update`)
        a trial's length differs from its ``N``.
    ModelError
        When ``cost`` or ``constraints`` is not a callable of one or three
        arguments, or a signal model does not fit (here), or (from the first
        :meth:`~ilc_opt.Law.update` or :meth:`kind` for a trial length) returns something
        other than a scalar expression or a list of comparisons.
    InfeasibleError
        (from :meth:`~ilc_opt.Law.update`) when the constraints cannot all hold.
    SolverError
        When the solver stops without a solution.
    """

    name = "custom"
    warm_started = True
    callable_keys = ("cost", "constraints")

    def __init__(
        self,
        model: LinearModel,
        cost: Callable[..., Any],
        constraints: Callable[..., Any] | None = None,
        *,
        signal_models: Mapping[str, LinearModel] | None = None,
        offset: Any = None,
        solver: str = DEFAULT_SOLVER,
        solver_settings: dict[str, Any] | None = None,
        nlp_options: dict[str, Any] | None = None,
        allow_singular: bool = False,
    ) -> None:
        super().__init__(model, allow_singular=allow_singular)
        forms = [convention(cost, "cost")]
        if constraints is not None:
            forms.append(convention(constraints, "constraints"))
        self.cost, self.constraints = cost, constraints
        self.signal_models = self._signal_models(signal_models)
        self.offset = None
        if offset is not None:
            self.offset = as_signal(offset, self.model.n_outputs, None, "offset")
            check_finite(self.offset, "offset")
        self.needs_y = "context" in forms
        self.needs_signals = bool(self.signal_models)
        self.solver_settings = checked_settings(solver, solver_settings)
        self.solver = solver
        self.nlp_options = {**NLP_DEFAULTS, **(nlp_options or {})}
        self._problems: dict[int, Problem] = {}
        self._warm: dict[int, np.ndarray] = {}

    def _signal_models(self, given: Any) -> dict[str, LinearModel]:
        if given is None:
            return {}
        if not isinstance(given, Mapping):
            raise ArgumentError(
                f"signal_models: expected a dict of name to LinearModel, got {type(given).__name__}"
            )
        out = {}
        for name, model in given.items():
            model = require_model(model, f"signal_models[{name!r}]")
            if model.n_inputs != self.model.n_inputs or model.dt != self.model.dt:
                raise ModelError(
                    f"signal_models[{name!r}]: expected {self.model.n_inputs} inputs and "
                    f"dt={self.model.dt} (the law's model), got {model.n_inputs} and dt={model.dt}"
                )
            out[str(name)] = model
        return out

    def kind(self, N: int) -> str:
        """How trials of ``N`` samples are solved: ``"qp"`` or ``"nlp"``.

        Builds (and keeps) the problem for ``N`` on first use, so errors in
        ``cost`` or ``constraints`` show here.

        Parameters
        ----------
        N : int
            Samples per trial.
        """
        return self._problem(positive_int(N, "N")).kind

    def _update(self, u, e, y, signals) -> UpdateResult:
        """Solve this trial's problem for ``u_{k+1}``; ``y`` and ``signals`` are read
        when the problem uses them (``DimensionError`` when one it uses is missing).
        """
        op = self.operator(e.shape[1])
        N = op.N
        if self.offset is not None and self.offset.shape[1] != N:
            raise DimensionError(
                f"e: expected the {self.offset.shape[1]} samples of the law's offset, got {N}"
            )
        built = N not in self._problems
        problem = self._problem(N, e, u)
        y_model = None
        if problem.needs_model:  # G u_k + w, the model's response to u_k from scratch
            y_model = op.matvec(u) + (0.0 if self.offset is None else self.offset)
        p = problem.parameters(u, y, e, signals, y_model)
        z, objective, status, extra = problem.solve(
            self._warm.get(N), p, self.solver, self.solver_settings
        )
        self._warm[N] = z
        du = problem.pred.input_part(z)
        return UpdateResult(
            u=u + du,
            predicted_error_norm=safe_norm(e - op.matvec(du)),
            status=status,
            info={
                "kind": problem.kind,
                "objective": objective,
                "build_time": problem.build_time if built else 0.0,
                **extra,
            },
        )

    def _problem(self, N: int, e: np.ndarray | None = None, u: np.ndarray | None = None) -> Problem:
        if N not in self._problems:
            self._problems[N] = build(
                self.model,
                N,
                self.cost,
                self.constraints,
                self.signal_models,
                self.nlp_options,
                e,
                u,
            )
        return self._problems[N]

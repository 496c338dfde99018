"""Shared machinery of the QP-based laws: constraint set, sparse QP per trial, SQP, tightening."""

from __future__ import annotations

import warnings
from dataclasses import replace
from typing import Any

import numpy as np

from ilc_opt._checks import safe_norm
from ilc_opt.constraints import measures
from ilc_opt.constraints.bounds import Bounds, gather_bounds
from ilc_opt.constraints.rows import PosedBounds
from ilc_opt.errors import ParameterError
from ilc_opt.laws.base import UpdateResult
from ilc_opt.laws.constrained.damping import Damping
from ilc_opt.laws.constrained.posed import Posed, stage_form
from ilc_opt.laws.lifted_law import LiftedLaw
from ilc_opt.qp.nonlinear_prediction import NonlinearPrediction
from ilc_opt.qp.settings import LAW_SOLVER, check_solver
from ilc_opt.qp.solve import (
    OSQP_DEFAULTS,
    QPResult,
    SparsePrediction,
    solve_trial,
    workspace,
)
from ilc_opt.qp.solve import solver_settings as checked_settings  # an argument's name
from ilc_opt.qp.stage_form import CostTerm
from ilc_opt.systems.linear import LinearModel

__all__ = ["OSQP_DEFAULTS", "QPLaw"]

#: Feasibility tolerance (relative to a bound's band) and iteration limit when
#: a nonlinear rate limit (``SignalConstraint.rate_of``) is linearised again at
#: the linear model's prediction (no :class:`~ilc_opt.NonlinearPrediction`).
RATE_TOL, RATE_ITERATIONS = 1e-7, 30


class QPLaw(LiftedLaw):
    """Base of the laws that solve one sparse QP (or a short sequence of them) per trial.

    Subclasses give ``_cost(posed)``, the Hessian ``P`` by stage, and ``_objective(posed,
    u_k, target) -> q``: ``½ zᵀ P z + qᵀ z`` of the :class:`Posed` QP in ``z = [u' − u;
    X_1; …]``; their ``_update`` calls ``_solve(u,
    e, y, signals, target, extra, alpha)``, which poses, tightens (:meth:`margins`) and
    solves it and returns ``u + α (u* − u)``. ``_needs_outputs``: the objective reads ``posed.M``.

    Parameters
    ----------
    model : LinearModel
        The law's model.
    bounds : Bounds, optional
        What the next trial keeps within (posed on the law's model as a
        :class:`~ilc_opt.constraints.rows.PosedBounds`); nothing by default.
    solver : str
        ``"stagewise"`` (the default, :data:`~ilc_opt.qp.settings.LAW_SOLVER`: an
        interior-point method with one Riccati sweep per iteration, PIQP behind
        it; ``"riccati"``, its name before, is read as it) or a qpsolvers
        backend; checked here (:func:`~ilc_opt.qp.settings.check_solver`).
    solver_settings : dict, optional
        Checked against the backend's settings (:func:`~ilc_opt.qp.solve.solver_settings`).
    prediction : NonlinearPrediction, optional
        Predict the next trial with a nonlinear model (sequential QPs).
    tighten : bool
        Shrink the output and signal bounds by the prediction error measured
        on the last trial (see :meth:`margins`).
    """

    _needs_outputs = True
    warm_started = True
    needs_y = True
    needs_signals = True
    bounded = True

    def __init__(
        self,
        model: LinearModel,
        *,
        bounds: Bounds | None = None,
        solver: str = LAW_SOLVER,
        solver_settings: dict[str, Any] | None = None,
        allow_singular: bool = False,
        prediction: NonlinearPrediction | None = None,
        tighten: bool = False,
    ) -> None:
        super().__init__(model, allow_singular=allow_singular)
        self.bounds: Bounds = gather_bounds({"bounds": bounds}, tables=False)["bounds"]
        self.posed_bounds = PosedBounds(model, self.bounds)
        self.solver = check_solver(solver)
        self.solver_settings = checked_settings(self.solver, solver_settings)
        if prediction is not None:
            if not isinstance(prediction, NonlinearPrediction):
                raise ParameterError(
                    f"prediction: expected a NonlinearPrediction or None, got {prediction!r}"
                )
            signals = tuple(c.signal for c in self.posed_bounds.signal_bounds)
            prediction.check(signals, model.n_inputs, model.n_outputs)
        self.prediction = prediction
        if not isinstance(tighten, bool):
            raise ParameterError(f"tighten: expected True or False, got {tighten!r}")
        self.tighten = tighten
        self._qp: dict[int, Posed] = {}
        self._warm: dict[int, np.ndarray] = {}
        # One solver workspace per trial length (OSQP, PIQP), set up on the first
        # trial and then only updated (vectors), keeping its factorisation.
        self._workspaces: dict[int, Any] = {}
        self._forms: dict[int, Any] = {}  # the cost's stage form of the law's own model
        self._last: tuple[np.ndarray, np.ndarray | None, dict[str, np.ndarray]] | None = None

    def check_initial(self, u0: np.ndarray) -> None:
        """Refuse a first input that violates the input bounds (before any trial).

        :func:`~ilc_opt.run_trials` calls it before the first trial, so a
        constraint set that the first input cannot meet fails before any
        trial is run.

        Parameters
        ----------
        u0 : array_like, shape (m, N)
            The input of the first trial.

        Raises
        ------
        InfeasibleError
            When ``u0`` is outside ``[u_min, u_max]`` or its rate exceeds
            ``du_max``.
        """
        self.posed_bounds.check_initial(np.asarray(u0, dtype=float))

    def check_plant(self, plant: Any) -> None:
        """Refuse, before any trial, constraints on signals ``plant`` does not log.

        :func:`~ilc_opt.run_trials` calls it with its plant. A plant whose
        ``signal_names`` is ``None`` (the :class:`~ilc_opt.Plant` default: not
        declared) is not checked (the first update then names what is missing).

        Parameters
        ----------
        plant : Plant
            The plant the law will learn on.

        Raises
        ------
        DimensionError
            Naming the signal and the plant's logged signals.
        """
        self.posed_bounds.check_signals(plant.signal_names)

    def prepared(self, N: int) -> Posed:
        """The QP of the law's own model for trials of ``N`` samples (built once per ``N``).

        Parameters
        ----------
        N : int
            Samples per trial of the QP.

        Returns
        -------
        Posed
            Variables, constraint structure, dynamics and output map (``M``,
            ``None`` when the objective does not need it), posed about no
            trial yet (``u``, ``y``, ``e`` and ``signals`` empty).
        """
        if N not in self._qp:
            cs = self.posed_bounds
            models = ([self.model] if self._needs_outputs else []) + cs.models()
            pred = SparsePrediction(self.model.n_inputs, N, models)
            M = pred.output_map(self.model) if self._needs_outputs else None
            empty = np.zeros((0, N))
            self._qp[N] = Posed(
                pred, cs, cs.structure(pred), pred.dynamics(), M, empty, None, empty, {}, True
            )
        return self._qp[N]

    # -- to be provided by the laws ---------------------------------------------
    def _objective(self, posed: Posed, u_k: np.ndarray, target: Any) -> np.ndarray:
        """``q`` of ``½ zᵀ P z + qᵀ z`` for the QP ``posed`` (``u_k``: the last trial)."""
        raise NotImplementedError

    def _cost(self, posed: Posed) -> tuple[list[CostTerm], bool]:
        """``P = 2 Σ Lᵀ W L`` by stage (:class:`~ilc_opt.qp.stage_form.CostTerm` s) and whether
        a term couples neighbouring inputs."""
        raise NotImplementedError

    # -- the update ---------------------------------------------------------------
    def margins(
        self, u: np.ndarray, y: np.ndarray | None, signals: dict[str, np.ndarray] | None
    ) -> dict[int, np.ndarray]:
        """Adaptive tightening: how far the last trial was from what this law predicted.

        When the trial just measured ran the input this law returned last, the
        margin of each bounded signal row is ``max_t |T (s_measured − s_predicted)|``
        (outputs: ``max_t |y − ŷ|``), and the next QP shrinks the row's bounds by
        it from both sides (at most 45 % of the band). Otherwise (first update,
        or the runner applied another input) there is no margin.

        Parameters
        ----------
        u, y, signals
            The trial just measured.

        Returns
        -------
        dict of int to ndarray
            As :meth:`PosedBounds.rows` takes it (0: outputs, ``i``:
            constraint ``i − 1``); empty when there is nothing to compare.
        """
        last = self._last
        if last is None or last[0].shape != u.shape:
            return {}
        if not np.allclose(last[0], u, rtol=1e-12, atol=1e-12 * (1 + np.abs(u).max())):
            return {}
        _, y_pred, s_pred = last
        cs, out = self.posed_bounds, {}
        if cs.bounds.bounds_outputs and y is not None and y_pred is not None:
            out[0] = np.max(np.abs(np.asarray(y) - y_pred), axis=1)
        for i, c in enumerate(cs.signal_bounds, 1):
            if signals and c.signal in signals and c.signal in s_pred:
                diff = cs.values(c, np.asarray(signals[c.signal])) - cs.values(c, s_pred[c.signal])
                out[i] = np.max(np.abs(diff), axis=1)
        return out

    def _solve(
        self,
        u: np.ndarray,
        e: np.ndarray,
        y: Any,
        signals: Any,
        target: Any,
        extra: dict[str, Any],
        alpha: float = 1.0,
    ) -> UpdateResult:
        """Solve this trial's QP (or SQP) and return ``u + α (u* − u)``."""
        N = e.shape[1]
        y = None if y is None else np.asarray(y, dtype=float)
        cs = self.posed_bounds
        own = {c.signal: cs.logged(c, signals, N) for c in cs.signal_bounds}
        margins = self.margins(u, y, signals) if self.tighten else {}
        if self.prediction is None:
            u_star, qp, report, at_star = self._linear(u, e, y, own, target, margins)
        else:
            u_star, qp, report, at_star = self._sequential(u, e, y, own, target, margins)
        u_next = u + alpha * (u_star - u)
        predicted_y, predicted_s, predicted_e = self._predict(u, e, y, own, u_next, alpha, at_star)
        self._last = (u_next, predicted_y, predicted_s)
        status = qp.status if report.get("converged", True) else f"{qp.status}; SQP not converged"
        info = {
            "qp": qp,
            "prediction": report,
            "predicted_outputs": predicted_y,
            "predicted_signals": predicted_s,
            "margins": margins,
            **extra,
        }
        return UpdateResult(
            u=u_next,
            predicted_error_norm=safe_norm(predicted_e),
            status=status,
            info=info,
            beta=extra.get("beta"),
        )

    def _curvature(self, N: int) -> float:
        """A scale of the objective's curvature in the input, for the proximal term."""
        return 1.0

    def _qp_solve(
        self,
        posed: Posed,
        u_k: np.ndarray,
        target: Any,
        margins: dict,
        rho: float = 0.0,
        backoff: float = 0.0,
    ) -> tuple[np.ndarray, QPResult]:
        N = posed.pred.N
        form = stage_form(posed, self._cost, self._forms, rho)
        trial = posed.trial_qp(form, self._objective(posed, u_k, target), margins, backoff)
        # One workspace per size, kept across trials; "stagewise" keeps one for the sequential
        # QPs too (it reads their stages from the trial QP and rebuilds what changed).
        key = N if posed.cached else (-N if self.solver == LAW_SOLVER else None)
        if key is not None and key not in self._workspaces:
            self._workspaces[key] = workspace(self.solver, self.solver_settings)
        kept = self._workspaces.get(key)
        result = solve_trial(trial, self.solver, self.solver_settings, kept, self._warm.get(N))
        self._warm[N] = result.x
        return result.x, result

    def _changes(self, posed: Posed, z: np.ndarray) -> tuple[np.ndarray | None, dict]:
        """The QP's own (linear) prediction of outputs and signals at its solution ``z``."""
        pred, cs, N = posed.pred, posed.bounds, posed.pred.N
        y = None
        if posed.y is not None and (cs.bounds.bounds_outputs or posed.M is not None):
            M = posed.M if posed.M is not None else pred.output_map(cs.model)
            y = posed.y + (M @ z).reshape(N, -1).T
        signals = {}
        for c in cs.signal_bounds:
            change = (pred.output_map(c.model) @ z).reshape(N, -1).T
            signals[c.signal] = posed.signals[c.signal] + change
        return y, signals

    def _linear(self, u, e, y, signals, target, margins):
        """One QP on the law's model; repeated only to linearise a ``rate_of`` again."""
        N = e.shape[1]
        base = self.prepared(N)
        cs = self.posed_bounds
        rates = any(c.rate is not None and c.rate_of is not None for c in cs.signal_bounds)
        tol = RATE_TOL
        op = self.operator(N)
        posed = replace(base, u=u, y=y, e=e, signals=signals)
        history, damping = [], Damping(lambda: self._curvature(N))
        for _ in range(RATE_ITERATIONS if rates else 1):
            z, qp = self._qp_solve(posed, u, target, margins, damping.rho)
            du = posed.pred.input_part(z)
            y_lin, s_lin = self._changes(posed, z)
            if not rates:
                return posed.u + du, qp, {"kind": "linear", "iterations": 1}, (y_lin, s_lin)
            worst = max(measures.violation(cs, y_lin, s_lin).values(), default=0.0)
            worst = max(worst, measures.linearization_error(cs, posed.signals, s_lin))
            history.append(worst)
            u_new = posed.u + du
            if worst <= tol:
                break
            damping.update(worst)
            e_new = e - op.matvec(u_new - u)
            posed = replace(posed, u=u_new, y=y_lin, e=e_new, signals=s_lin)
        converged = bool(history[-1] <= tol)
        report = {
            "kind": "linear",
            "iterations": len(history),
            "violation": history,
            "converged": converged,
        }
        if not converged:
            _warn(f"rate limits linearised {len(history)} times, still off by {history[-1]:.3g}")
        return u_new, qp, report, (y_lin, s_lin)

    def _sequential(self, u, e, y, signals, target, margins):
        """Sequential QPs along the nonlinear prediction (see :class:`NonlinearPrediction`)."""
        pr = self.prediction
        cs0 = self.posed_bounds
        N, m = e.shape[1], self.model.n_inputs
        names = sorted({c.signal for c in cs0.signal_bounds})
        need_y = self._needs_outputs or cs0.bounds.bounds_outputs
        sim_k = pr.simulate(u)
        u_bar, sim = u, sim_k
        mismatch, violation, proximal = [], [], []
        qp, damping = None, Damping(lambda: self._curvature(N))
        for _ in range(pr.max_iterations):
            ymodel = pr.along(sim, "y") if need_y else self.model
            along = {name: pr.along(sim, name) for name in names}
            cs = cs0.with_models(ymodel, [along[c.signal] for c in cs0.signal_bounds])
            models = ([ymodel] if self._needs_outputs else []) + cs.models()
            pred = SparsePrediction(m, N, models)
            shift_y = sim.y - sim_k.y
            posed = Posed(
                pred,
                cs,
                cs.structure(pred),
                pred.dynamics(),
                pred.output_map(ymodel) if self._needs_outputs else None,
                u_bar,
                None if y is None else y + shift_y,
                e - shift_y,
                {n: signals[n] + sim.signals[n] - sim_k.signals[n] for n in names},
                False,
            )
            # Bounds backed off by twice the tolerance: a converged iterate, off by at
            # most `tol` of a band, keeps the true bound (a rotor at its limit to
            # 1e-8 otherwise clipped on the bench and the PID's anti-windup held).
            z, qp = self._qp_solve(posed, u, target, margins, damping.rho, 2 * pr.tol)
            proximal.append(damping.rho)
            u_new = u_bar + pred.input_part(z)
            y_lin, s_lin = self._changes(posed, z)
            sim = pr.simulate(u_new)
            y_nl = None if y is None else y + sim.y - sim_k.y
            s_nl = {n: signals[n] + sim.signals[n] - sim_k.signals[n] for n in names}
            gap = measures.disagreement(cs0, y_lin, s_lin, y_nl, s_nl)
            if self._needs_outputs and y_lin is not None and y_nl is not None:
                # The cost's prediction too: the outputs, relative to the error's size.
                size = max(float(np.abs(e).max()), np.finfo(float).tiny)
                gap = max(gap, float(np.abs(y_lin - y_nl).max()) / size)
            mismatch.append(gap)
            violation.append(
                max(
                    max(measures.violation(cs0, y_nl, s_nl).values(), default=0.0),
                    measures.linearization_error(cs0, posed.signals, s_nl),
                )
            )
            u_bar = u_new
            merit = max(mismatch[-1], violation[-1])
            if merit <= pr.tol:
                break
            damping.update(merit)
        converged = bool(mismatch[-1] <= pr.tol and violation[-1] <= pr.tol)
        if not converged:
            _warn(
                f"the sequential QPs did not converge in {pr.max_iterations} iterations "
                f"(prediction mismatch {mismatch[-1]:.3g}, violation {violation[-1]:.3g}, "
                f"relative to the bounds' bands; tol {pr.tol:g}): the bounds may not hold"
            )
        report = {
            "kind": "nonlinear",
            "iterations": len(mismatch),
            "mismatch": mismatch,
            "violation": violation,
            "proximal": proximal,
            "converged": converged,
            "linear_signals": s_lin,  # the last QP's own prediction, where it bounded them
        }
        return u_bar, qp, report, (sim_k, sim)

    def _predict(self, u, e, y, signals, u_next, alpha, at_star):
        """Outputs, signals and error the law predicts for the next trial at ``u_next``.

        ``at_star`` is what the solve left at its solution ``u*``: the linear
        prediction ``(y, signals)`` (exact at ``u + α (u* − u)`` by linearity), or
        the simulated trials at ``u_k`` and ``u*`` (simulated again when ``α ≠ 1``).
        """
        if self.prediction is not None:
            sim_k, sim = at_star
            if alpha != 1.0:
                sim = self.prediction.simulate(u_next)
            shift = sim.y - sim_k.y
            s = {n: signals[n] + sim.signals[n] - sim_k.signals[n] for n in signals}
            return (None if y is None else y + shift), s, e - shift
        _, s_star = at_star
        change = self.operator(e.shape[1]).matvec(u_next - u)
        s = {n: signals[n] + alpha * (s_star[n] - signals[n]) for n in signals}
        return (None if y is None else y + change), s, e - change


def _warn(message: str) -> None:
    warnings.warn(f"constrained law: {message}", UserWarning, stacklevel=4)

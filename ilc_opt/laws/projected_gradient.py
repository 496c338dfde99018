"""Projected gradient ILC: the gradient step of eq 25, then projection onto the constraints."""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.sparse as sp

from .._checks import safe_norm
from ..constraints import SignalConstraint
from ..linear import LinearModel
from ..prediction import NonlinearPrediction
from ..qp import DEFAULT_SOLVER
from ._qp import Posed, QPLaw
from .base import UpdateResult, finite_result, timed
from .gradient import checked_gain, describe_bounds, parse_beta

__all__ = ["ProjectedGradientILC"]


class ProjectedGradientILC(QPLaw):
    """``u_{k+1} = Π_C(u_k + β Gᵀ e_k)``: a gradient step, then the closest feasible input.

    The projection ``Π_C(v) = argmin_{u ∈ C} ‖u − v‖²`` onto the constraint set
    ``C`` (input bounds and rates, predicted outputs and logged signals, all
    linear in ``u``) is one sparse QP per trial. With a convex ``C`` that
    holds the solution, projected gradient descent with
    ``0 < β < 2/σ̄(G)²`` decreases ``½‖e‖²`` on the model monotonically.

    As for :class:`~ilc_opt.ConstrainedNormOptimalILC`, the bounds hold on
    the prediction of the next trial: the linear model's, or with
    ``prediction=NonlinearPrediction(plant)`` the nonlinear model's (then
    ``C`` is the set of inputs whose simulated trial keeps the bounds, and
    the projection a short sequence of QPs); ``tighten=True`` shrinks the
    bounds by the last trial's prediction error.

    Parameters
    ----------
    model : LinearModel
        The discrete model the law trusts.
    beta : float, optional
        Learning gain; default ``1/σ̄(G)²``, checked like :class:`GradientILC`.
    constraints : sequence of SignalConstraint
        Bounds on logged signals (e.g. rotor speeds through ``u_total``).
    u_min, u_max, du_max, y_min, y_max : float or array_like, optional
        As for :class:`~ilc_opt.ConstrainedNormOptimalILC`.
    allow_divergent : bool
        Accept a ``beta`` outside ``(0, 2/σ̄(G)²)``.
    allow_singular : bool
        Accept a model whose outputs cannot be steered independently
        (:func:`~ilc_opt.laws.base.check_decoupling`), with a warning.
    solver : str
        Any installed qpsolvers backend; PIQP by default.
    solver_settings : dict, optional
        Keyword arguments passed to the solver, checked against the backend's.
    prediction : NonlinearPrediction, optional
        Predict the next trial with a nonlinear model (sequential QPs).
    tighten : bool
        Adaptive tightening of the output and signal bounds (off by default).
    """

    name = "projected_gradient"
    _needs_outputs = False

    def __init__(
        self,
        model: LinearModel,
        beta: float | None = None,
        constraints: Sequence[SignalConstraint] = (),
        *,
        u_min: Any = None,
        u_max: Any = None,
        du_max: Any = None,
        y_min: Any = None,
        y_max: Any = None,
        allow_divergent: bool = False,
        solver: str = DEFAULT_SOLVER,
        solver_settings: dict[str, Any] | None = None,
        allow_singular: bool = False,
        prediction: NonlinearPrediction | None = None,
        tighten: bool = False,
    ) -> None:
        super().__init__(
            model,
            u_min=u_min,
            u_max=u_max,
            du_max=du_max,
            y_min=y_min,
            y_max=y_max,
            constraints=constraints,
            solver=solver,
            solver_settings=solver_settings,
            allow_singular=allow_singular,
            prediction=prediction,
            tighten=tighten,
        )
        self.beta, self.allow_divergent = parse_beta(beta), bool(allow_divergent)

    def __repr__(self) -> str:
        beta = "1/σ̄²" if self.beta is None else f"{self.beta:g}"
        return f"ProjectedGradientILC({self.model!r}, beta={beta}; {describe_bounds(self)})"

    def update(
        self,
        u: Any,
        e: Any,
        y: Any = None,
        signals: dict[str, np.ndarray] | None = None,
    ) -> UpdateResult:
        """Gradient step, then the projection QP; ``info["unprojected"]`` is ``u + β Gᵀ e``.

        Parameters
        ----------
        u : array_like, shape (m, N)
            The last trial's input.
        e : array_like, shape (p, N)
            Its tracking error ``reference − y`` on the output samples of the
            time convention (``y(r) ... y(N-1+r)``).
        y : array_like, shape (p, N), optional
            Its measured outputs: the output bounds constrain
            ``y + G Δu``. Required when ``y_min`` or ``y_max`` is given,
            ignored otherwise.
        signals : dict of str to ndarray, optional
            The plant's logged signals, each ``(k, N)``: every
            :class:`~ilc_opt.SignalConstraint` bounds the prediction from
            ``signals[constraint.signal]``. Required when ``constraints`` is
            not empty, ignored otherwise.

        Returns
        -------
        UpdateResult
            The projected input, the gain ``β`` as ``step``, the predicted
            error norm ``‖e − G Δu‖``, the solver status, and in ``info`` the
            solver's result (``"qp"``) and ``"unprojected"``.

        Raises
        ------
        StepSizeError
            When ``beta`` is outside ``(0, 2/σ̄(G)²)`` and ``allow_divergent``
            is false.
        InfeasibleError
            When the constraints cannot all hold.
        SolverError
            When the solver stops without a solution.
        DimensionError
            When ``y`` or a constrained signal is needed but missing.
        """
        start = time.perf_counter()
        u, e, op = self._signals(u, e)
        beta = checked_gain(op, self.beta, self.allow_divergent)
        step = beta * op.rmatvec(e)
        if self.constraint_set.empty:  # nothing to project onto: the gradient step
            predicted = e - op.matvec(step)
            plain = UpdateResult(
                u=u + step,
                step=beta,
                predicted_error_norm=safe_norm(predicted),
                status="unconstrained",
                solve_time=timed(start),
                info={"unprojected": u + step, **op.norm_bound().info()},
            )
            return finite_result(plain, self)
        result = self._solve(
            u, e, y, signals, u + step, start, {"step": beta, **op.norm_bound().info()}
        )
        result.info["unprojected"] = u + step
        return result

    def _objective(self, posed: Posed, u_k: np.ndarray, target: np.ndarray):
        """``‖ū + δ − v‖²`` on ``z = [δ; states]`` for the QP posed about ``ū``."""
        mN = posed.u.size
        n_free = posed.pred.size - mN
        P = sp.block_diag([2 * sp.eye(mN), sp.csr_matrix((n_free, n_free))], format="csc")
        q = np.concatenate([2 * (posed.u - target).T.reshape(-1), np.zeros(n_free)])
        return P, q

"""Projected gradient ILC: the gradient step of eq 25, then projection onto the constraints."""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp

from ilc_opt._checks import flag, safe_norm
from ilc_opt.constraints.bounds import Bounds
from ilc_opt.laws.base import UpdateResult
from ilc_opt.laws.constrained.base import QPLaw
from ilc_opt.laws.constrained.posed import Posed
from ilc_opt.laws.gradient import checked_gain, describe_bounds, parse_beta
from ilc_opt.qp.stage_form import CostTerm
from ilc_opt.systems.linear import LinearModel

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

    Each :meth:`~ilc_opt.Law.update`: gradient step, then the projection QP;
    ``info["unprojected"]`` is ``u + β Gᵀ e``.

    The projected input, the gain ``β`` as ``step``, the predicted error norm
    ``‖e − G Δu‖``, the solver status, and in ``info`` the solver's result (``"qp"``).
    Raises :class:`~ilc_opt.StepSizeError` when ``beta`` is outside ``(0, 2/σ̄(G)²)``
    and ``allow_divergent`` is false, and as :class:`~ilc_opt.ConstrainedNormOptimalILC`
    does for the QP.

    Parameters
    ----------
    model : LinearModel
        The discrete model the law trusts.
    beta : float, optional
        Learning gain; default ``1/σ̄(G)²``, checked like :class:`GradientILC`.
    bounds : Bounds, optional
        The constraint set ``C``, as for
        :class:`~ilc_opt.ConstrainedNormOptimalILC`.
    allow_divergent : bool
        Accept a ``beta`` outside ``(0, 2/σ̄(G)²)``.
    **options
        ``solver``, ``solver_settings``, ``allow_singular``, ``prediction``
        and ``tighten``, as for :class:`~ilc_opt.ConstrainedNormOptimalILC`.
    """

    name = "projected_gradient"
    _needs_outputs = False

    def __init__(
        self,
        model: LinearModel,
        beta: float | None = None,
        bounds: Bounds | None = None,
        *,
        allow_divergent: bool = False,
        **options: Any,
    ) -> None:
        super().__init__(model, bounds=bounds, **options)
        self.beta = parse_beta(beta)
        self.allow_divergent = flag(allow_divergent, "allow_divergent")

    def _repr_note(self) -> str:
        return f"; {describe_bounds(self)}"

    def _update(self, u, e, y, signals) -> UpdateResult:
        """Gradient step, then the projection QP; ``info["unprojected"]`` is ``u + β Gᵀ e``."""
        op = self.operator(e.shape[1])
        beta = checked_gain(op, self.beta, self.allow_divergent)
        step = beta * op.rmatvec(e)
        if self.bounds.empty:  # nothing to project onto: the gradient step
            return UpdateResult(
                u=u + step,
                beta=beta,
                predicted_error_norm=safe_norm(e - op.matvec(step)),
                status="unconstrained",
                info={"unprojected": u + step, **op.norm_bound().info()},
            )
        result = self._solve(u, e, y, signals, u + step, {"beta": beta, **op.norm_bound().info()})
        result.info["unprojected"] = u + step
        return result

    def _cost(self, posed: Posed):
        """``P = 2 I`` on ``δ``: row ``δ(t)`` in stage ``t``."""
        pred = posed.pred
        at = np.repeat(np.arange(pred.N), pred.m)
        return [CostTerm(None, sp.eye(posed.u.size, format="csr"), at, on_input=True)], False

    def _objective(self, posed: Posed, u_k: np.ndarray, target: np.ndarray) -> np.ndarray:
        """``‖ū + δ − v‖²`` on ``z = [δ; states]`` for the QP posed about ``ū``: ``q``."""
        n_free = posed.pred.size - posed.u.size
        return np.concatenate([2 * (posed.u - target).T.reshape(-1), np.zeros(n_free)])

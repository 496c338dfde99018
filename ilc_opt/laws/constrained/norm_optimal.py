"""Norm-optimal ILC under linear constraints: one sparse QP per trial (a Riccati interior point)."""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike

from ilc_opt._checks import weight_matrix
from ilc_opt.laws.base import UpdateResult
from ilc_opt.laws.constrained.base import QPLaw
from ilc_opt.laws.constrained.posed import Posed
from ilc_opt.laws.norm_optimal import relaxation
from ilc_opt.qp.stage_form import CostTerm, block_diag_weight, input_weight
from ilc_opt.systems.linear import LinearModel

__all__ = ["ConstrainedNormOptimalILC"]


class ConstrainedNormOptimalILC(QPLaw):
    """Norm-optimal ILC with constraints on the next trial::

        min_Δu  ‖e_k − G Δu‖²_Q + ‖Δu‖²_R + ‖u_k + Δu‖²_S + ‖D (u_k + Δu)‖²_W
        s.t.    u_min ≤ u_k + Δu ≤ u_max,   |Δ_t (u_k + Δu)| ≤ du_max,
                y_min ≤ y_k + G Δu ≤ y_max,
                lower ≤ T (s_k + G_s Δu) + c ≤ upper,  |Δ_t (T s + c)| ≤ rate
                (each SignalConstraint),

        u_{k+1} = u_k + α Δu*,

    where ``D`` takes first differences in time (``D u`` is
    ``u(t+1) − u(t)``), so ``W`` weights the next input's sample-to-sample
    change (a smoothness weight), and ``S`` its size (Norrlöf's
    optimisation-based ILC, "An adaptive iterative learning control
    algorithm with experiments on an industrial robot", IEEE Trans. Robotics
    and Automation 18(2), 2002). Without ``S``, ``W``, active constraints and
    with ``α = 1`` this is :class:`~ilc_opt.NormOptimalILC`.

    Every prediction starts from the last measured trial (``y_k``, ``s_k``),
    so model error in the free response does not accumulate. **Where the
    bounds hold.** With the linear model alone they hold on the model's
    prediction of the next trial; under model error the measured signals can
    pass them by the prediction error (on the Hummingbird step the hover
    model let commanded rotor speeds pass a limit by up to 318 rad/s in the
    second trial). ``prediction=NonlinearPrediction(plant)`` predicts with the
    nonlinear model instead (sequential QPs, see
    :class:`~ilc_opt.NonlinearPrediction`): then the bounds hold on the
    nonlinear model's prediction to its tolerance, which is the plant in a
    simulation study. For a plant with a linear model only, ``tighten=True``
    shrinks each bound by the prediction error measured on the last trial
    (see :meth:`~ilc_opt.laws.constrained.base.QPLaw.margins`).

    The QP is sparse: the states of each model over the trial are
    variables, tied to ``Δu`` by the dynamics as equality constraints (O(N)
    non-zeros, no dense ``G``). On the model, the cost decreases
    monotonically whenever ``u_k`` is feasible, since ``Δu = 0`` is, and
    ``u_k + α Δu*`` is feasible for ``0 < α ≤ 1`` (the set is convex).

    Each :meth:`~ilc_opt.Law.update`: solve this trial's QP (or sequence of QPs) and
    step ``u_k + α Δu*``.

    The predicted error norm, the solver status and, in ``info``: ``"qp"`` (the solver's
    result of the last QP), ``"prediction"`` (kind, iterations and, for a nonlinear
    prediction, the mismatch and violation per iteration), ``"predicted_outputs"`` and
    ``"predicted_signals"`` (the next trial as the law predicts it) and ``"margins"``
    (tightening). Raises :class:`~ilc_opt.InfeasibleError` when the constraints cannot
    all hold, :class:`~ilc_opt.SolverError` when the solver stops without a solution,
    and :class:`~ilc_opt.DimensionError` when ``y`` or a constrained signal is needed
    but missing.

    Parameters
    ----------
    model : LinearModel
        The discrete model the law trusts (ILC signal to outputs).
    Q, R : float or array_like
        Weights: positive scalars or per-sample ``(p, p)`` / ``(m, m)`` matrices.
    S : float or array_like, optional
        Weight on the next input itself, ``‖u_{k+1}‖²_S``: a positive scalar
        or a positive semi-definite ``(m, m)`` matrix.
    smoothness : float or array_like, optional
        ``W``, the weight on the next input's change from one sample to the
        next: a positive scalar or a positive semi-definite ``(m, m)`` matrix.
    alpha : float
        Relaxation ``α`` in ``(0, 1]``: the step taken towards the optimum.
    bounds : Bounds, optional
        What the next trial keeps within: input bounds and rates, output
        bounds (which need the measured ``y`` in :meth:`~ilc_opt.Law.update`) and
        :class:`~ilc_opt.SignalConstraint` s on logged signals (which need
        ``signals``, e.g. rotor speeds through ``u_total``; see
        ``ilc_opt.models.hummingbird.rotor_speed_limits``).
    **options
        Of :class:`~ilc_opt.laws.constrained.base.QPLaw`: ``solver`` (``"stagewise"`` by
        default: a Riccati interior point on the stage-wise QP, PIQP behind it;
        or any installed qpsolvers backend, refused here when unknown or not
        installed), ``solver_settings`` (checked against the backend's; for
        OSQP they update :data:`~ilc_opt.qp.solve.OSQP_DEFAULTS`),
        ``allow_singular`` (accept a model whose outputs cannot be steered
        independently, :func:`~ilc_opt.laws.lifted_law.check_decoupling`, with
        a warning), ``prediction`` (a :class:`~ilc_opt.NonlinearPrediction`:
        sequential QPs on a nonlinear model) and ``tighten`` (adaptive
        tightening of the output and signal bounds, off by default).

    Raises
    ------
    ParameterError
        When a weight, ``alpha``, ``solver`` or a setting is invalid.
    InfeasibleError
        (from :meth:`~ilc_opt.Law.update`) when the constraints cannot all hold.
    SolverError
        When the solver stops without a solution or is not installed.
    """

    name = "constrained_norm_optimal"

    def __init__(
        self,
        model: LinearModel,
        Q: ArrayLike,
        R: ArrayLike,
        *,
        S: Any = None,
        smoothness: Any = None,
        alpha: float = 1.0,
        **options: Any,
    ) -> None:
        super().__init__(model, **options)
        m = model.n_inputs
        self.Q, _ = weight_matrix(Q, model.n_outputs, "Q", definite=False)
        self.R, _ = weight_matrix(R, m, "R", definite=True)
        optional = lambda v, name: (  # noqa: E731
            None if v is None else weight_matrix(v, m, name, definite=False)[0]
        )
        self.S, self.W = optional(S, "S"), optional(smoothness, "smoothness")
        self.smoothness = self.W
        self.alpha = relaxation(alpha)
        self._kept: dict[int, tuple[sp.csr_matrix, sp.csr_matrix]] = {}

    def _curvature(self, N: int) -> float:
        """``λmax(Q) σ̄(G)² + λmax(R + S)``: the scale of the cost's curvature in ``Δu``.

        A scale for the proximal weight of the sequential QPs, not a guarantee:
        it takes ``σ̄(G)`` estimated to convergence
        (:meth:`~ilc_opt.LiftedOperator.norm_estimate`), the value
        :data:`~ilc_opt.laws.constrained.damping.PROX_START` was measured with; the certified
        bound, up to 10 % above it, changed the iterations' path.
        """
        weight = self.R if self.S is None else self.R + self.S
        q = float(np.linalg.eigvalsh(self.Q)[-1])
        sigma = self.operator(N).norm_estimate()
        return q * sigma**2 + float(np.linalg.eigvalsh(weight)[-1])

    def _cost(self, posed: Posed) -> tuple[list[CostTerm], bool]:
        """``P = 2 (Mᵀ Q̄ M + R̄ + S̄ + Dᵀ W̄ D)`` by stage (``D``: first differences of ``Δu``).

        The output rows of sample ``k`` are in the stage their map puts the earliest
        of them (:meth:`~ilc_opt.qp.prediction.SparsePrediction.output_stages`, one
        stage per sample as ``Q`` couples them), ``Δu(t)`` in stage ``t``, the change
        ``Δu(t+1) − Δu(t)`` in stage ``t + 1`` (which carries ``Δu(t)``).
        """
        pred, N, m = posed.pred, posed.pred.N, self.model.n_inputs
        own = pred.output_stages(posed.bounds.model).min(axis=1)  # the model of M
        at = np.repeat(np.arange(N), m)
        terms = [
            CostTerm(posed.M, block_diag_weight(self.Q, N), np.repeat(own, self.model.n_outputs)),
            CostTerm(None, block_diag_weight(self.R, N), at, on_input=True),
        ]
        if self.S is not None:
            terms.append(CostTerm(None, block_diag_weight(self.S, N), at, on_input=True))
        carry = self.W is not None and N > 1
        if carry:
            D = sp.kron(sp.eye(N - 1, N, k=1) - sp.eye(N - 1, N), sp.eye(m), format="csr")
            W = block_diag_weight(self.W, N - 1)
            terms.append(CostTerm(D, W, np.repeat(np.arange(1, N), m), on_input=True))
        return terms, carry

    def _weights(self, posed: Posed) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """``Mᵀ Q̄`` and ``W_u = R̄ + S̄ + Dᵀ W̄ D`` of the linear term (kept for the law's model)."""
        N = posed.pred.N
        if posed.cached and N in self._kept:
            return self._kept[N]
        MtQ = (posed.M.T @ block_diag_weight(self.Q, N)).tocsr()
        kept = (MtQ, input_weight(self._cost(posed)[0]))
        if posed.cached:
            self._kept[N] = kept
        return kept

    def _objective(self, posed: Posed, u_k: np.ndarray, target: Any) -> np.ndarray:
        """The linear term on ``z = [δ; states]`` with ``δ = u − ū`` for the QP posed about ``ū``.

        With ``e_b`` the error predicted at ``ū`` the cost is::

            ‖e_b − M z‖²_Q + ‖ū − u_k + δ‖²_R + ‖ū + δ‖²_S + ‖D (ū + δ)‖²_W,

        so ``q = −2 Mᵀ Q̄ e_b + 2 E (R̄ (ū − u_k) + (S̄ + Dᵀ W̄ D) ū)``.
        """
        MtQ, W_u = self._weights(posed)
        N, m = posed.pred.N, self.model.n_inputs
        lift = lambda s: s.T.reshape(-1)  # noqa: E731
        u_bar = lift(posed.u)
        linear = block_diag_weight(self.R, N) @ (u_bar - lift(u_k))
        linear = linear + (W_u - block_diag_weight(self.R, N)) @ u_bar
        q = -2 * (MtQ @ lift(posed.e))
        q[: m * N] += 2 * linear
        return q

    def _update(self, u, e, y, signals) -> UpdateResult:
        """Solve this trial's QP (or sequence of QPs) and step ``u_k + α Δu*``."""
        return self._solve(u, e, y, signals, None, {}, self.alpha)

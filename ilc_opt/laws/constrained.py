"""Norm-optimal ILC under linear constraints: one sparse QP per trial (OSQP via qpsolvers)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.sparse as sp

from .._checks import weight_matrix
from ..constraints import SignalConstraint
from ..linear import LinearModel
from ._qp import QPLaw, block_diag_weight
from .base import UpdateResult

__all__ = ["ConstrainedNormOptimalILC"]


class ConstrainedNormOptimalILC(QPLaw):
    """Norm-optimal ILC with constraints on the next trial::

        min_Δu  ‖e_k − G Δu‖²_Q + ‖Δu‖²_R
        s.t.    u_min ≤ u_k + Δu ≤ u_max,   |Δ_t (u_k + Δu)| ≤ du_max,
                y_min ≤ y_k + G Δu ≤ y_max,
                lower ≤ T (s_k + G_s Δu) + c ≤ upper   (each SignalConstraint)

    Without active constraints this is :class:`~ilc_opt.NormOptimalILC`.
    Every prediction starts from the last measured trial (``y_k``, ``s_k``),
    so model error in the free response does not accumulate. The constraints
    hold on the model's prediction of the next trial; under model error the
    measured signals can pass the bounds by the prediction error (on the
    Hummingbird step, rotor commands passed a limit by up to 318 rad/s in the
    second trial, shrinking as learning went on): tighten the bounds by a
    margin where that matters. The QP is sparse:
    the states of each model over the trial are variables, tied to ``Δu`` by
    the dynamics as equality constraints (O(N) non-zeros, no dense ``G``), and
    the solver is warm-started from the previous trial's solution. On the
    model, the cost ``‖e‖²_Q`` decreases monotonically whenever ``u_k`` is
    feasible, since ``Δu = 0`` is.

    Parameters
    ----------
    model : LinearModel
        The discrete model the law trusts (ILC signal to outputs).
    Q, R : float or array_like
        Weights: positive scalars or per-sample ``(p, p)`` / ``(m, m)`` matrices.
    u_min, u_max : float or array_like, optional
        Bounds on the next input: scalar, per channel or ``(m, N)``.
    du_max : float or array_like, optional
        Bound on ``|u(t+1) − u(t)|`` within the next trial, non-negative: scalar,
        per channel or ``(m, N-1)`` (one per pair of consecutive samples).
    y_min, y_max : float or array_like, optional
        Bounds on the predicted outputs.
    constraints : sequence of SignalConstraint
        Bounds on other logged signals (e.g. rotor speeds squared through
        ``u_total``; see ``ilc_opt.models.hummingbird.rotor_speed_limits``).
    solver : str
        Any installed qpsolvers backend; ``"osqp"`` (a dependency) by default.
    solver_settings : dict, optional
        Solver keyword arguments; for OSQP they update
        :data:`~ilc_opt.laws._qp.OSQP_DEFAULTS`.
    allow_singular : bool
        Accept a model whose outputs cannot be steered independently
        (:func:`~ilc_opt.laws.base.check_decoupling`), with a warning.

    Raises
    ------
    InfeasibleError
        (from :meth:`update`) when the constraints cannot all hold.
    SolverError
        When the solver stops without a solution or is not installed.
    """

    name = "constrained_norm_optimal"

    def __init__(
        self,
        model: LinearModel,
        Q: Any,
        R: Any,
        *,
        u_min: Any = None,
        u_max: Any = None,
        du_max: Any = None,
        y_min: Any = None,
        y_max: Any = None,
        constraints: Sequence[SignalConstraint] = (),
        solver: str = "osqp",
        solver_settings: dict[str, Any] | None = None,
        allow_singular: bool = False,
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
        )
        self.Q, _ = weight_matrix(Q, model.n_outputs, "Q", definite=False)
        self.R, _ = weight_matrix(R, model.n_inputs, "R", definite=True)
        self._hessians: dict[int, tuple[sp.csc_matrix, sp.csr_matrix]] = {}

    def _hessian(self, N: int) -> tuple[sp.csc_matrix, sp.csr_matrix]:
        """``P = 2 (Mᵀ Q̄ M + R̄)`` and ``Mᵀ Q̄`` for trials of ``N`` samples (built once)."""
        if N not in self._hessians:
            pred, _, _, M = self.prepared(N)
            MtQ = (M.T @ block_diag_weight(self.Q, N)).tocsr()
            mN = self.model.n_inputs * N
            Rbar = sp.block_diag(
                [
                    block_diag_weight(self.R, N),
                    sp.csr_matrix((pred.size - mN, pred.size - mN)),
                ]
            )
            self._hessians[N] = ((2 * (MtQ @ M + Rbar)).tocsc(), MtQ)
        return self._hessians[N]

    def update(
        self,
        u: Any,
        e: Any,
        y: Any = None,
        signals: dict[str, np.ndarray] | None = None,
    ) -> UpdateResult:
        """Solve this trial's QP; ``info["qp"]`` holds the solver's result.

        Parameters
        ----------
        u : array_like, shape (m, N)
            The last trial's input ``u_k``.
        e : array_like, shape (p, N)
            Its tracking error ``reference − y`` on the output samples of the
            time convention (``y(r) ... y(N-1+r)``).
        y : array_like, shape (p, N), optional
            Its measured outputs ``y_k``: the output bounds constrain
            ``y_k + G Δu``. Required when ``y_min`` or ``y_max`` is given,
            ignored otherwise.
        signals : dict of str to ndarray, optional
            The plant's logged signals, each ``(k, N)``: every
            :class:`~ilc_opt.SignalConstraint` bounds the prediction from
            ``signals[constraint.signal]`` (``s_k``). Required when
            ``constraints`` is not empty, ignored otherwise.

        Returns
        -------
        UpdateResult
            ``u_k + Δu``, the predicted error norm ``‖e − G Δu‖``, the
            solver status and, in ``info["qp"]``, the solver's result.

        Raises
        ------
        InfeasibleError
            When the constraints cannot all hold.
        SolverError
            When the solver stops without a solution.
        DimensionError
            When ``y`` or a constrained signal is needed but missing.
        """
        start = time.perf_counter()
        u, e, op = self._signals(u, e)
        P, MtQ = self._hessian(op.N)
        q = -2 * (MtQ @ e.T.reshape(-1))
        return self._solve(u, e, y, signals, (P, q), start, {})

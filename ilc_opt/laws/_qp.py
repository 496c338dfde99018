"""Shared machinery of the QP-based laws: constraint set, sparse QP per trial, warm start."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.sparse as sp

from .._checks import safe_norm
from ..constraints import ConstraintSet, SignalConstraint
from ..linear import LinearModel
from ..qp import OSQPWorkspace, QPResult, SparsePrediction, solve_qp
from .base import LiftedLaw, UpdateResult, finite_result, timed

#: OSQP settings used unless the user passes ``solver_settings``. Measured on the
#: Hummingbird rotor-limit QP (Q = 100, R = 1e-4, N = 400): OSQP's default
#: tolerances (1e-6 here) leave the update 19 % from the optimum although the
#: solver reports "solved", because the cost is very flat in some directions;
#: 1e-7 with polishing and 30 refinement steps reaches it to 3e-14 in about
#: 2.5× the time. Tighter still (1e-8 without polishing) often ends "solved
#: inaccurate".
OSQP_DEFAULTS = {
    "eps_abs": 1e-7,
    "eps_rel": 1e-7,
    "max_iter": 100_000,
    "polish": True,
    "polish_refine_iter": 30,
}


class QPLaw(LiftedLaw):
    """Base of the laws that solve one sparse QP per trial.

    Subclasses build the objective ``(P, q)`` from :meth:`prepared` and pass it
    to :meth:`_solve`; :attr:`_needs_outputs` says whether the objective needs
    the sparse prediction of the law's own outputs.
    """

    _needs_outputs = True

    def __init__(
        self,
        model: LinearModel,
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
        super().__init__(model, allow_singular=allow_singular)
        self.constraint_set = ConstraintSet(
            model,
            u_min=u_min,
            u_max=u_max,
            du_max=du_max,
            y_min=y_min,
            y_max=y_max,
            constraints=constraints,
        )
        self.solver = solver
        defaults = OSQP_DEFAULTS if solver == "osqp" else {}
        self.solver_settings = {**defaults, **(solver_settings or {})}
        self._qp: dict[int, tuple] = {}
        self._warm: dict[int, np.ndarray] = {}
        # With OSQP: one workspace per trial length, set up on the first trial and
        # then only updated (q, l, u), keeping its factorisation and warm start.
        self._osqp: dict[int, OSQPWorkspace] = {}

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
        self.constraint_set.check_initial(np.asarray(u0, dtype=float))

    def prepared(self, N: int) -> tuple:
        """Per trial length: prediction, constraint structure, dynamics, output map.

        Built on first use for each ``N`` and kept for later trials.

        Parameters
        ----------
        N : int
            Samples per trial.

        Returns
        -------
        pred : SparsePrediction
            The QP variables ``z = [Δu; X_1; ...]`` of one trial.
        structure : tuple
            The trial-independent constraint rows of
            :meth:`ConstraintSet.structure <ilc_opt.ConstraintSet.structure>`.
        dynamics : scipy.sparse.csr_matrix
            The equality rows tying the states in ``z`` to ``Δu``
            (``dynamics @ z = 0``); zero rows when no model is registered.
        M : scipy.sparse.csr_matrix or None
            ``M z = G Δu``, the lifted outputs of the law's model, shape
            ``(N p, z.size)``; ``None`` when the objective does not need
            them.
        """
        if N not in self._qp:
            models = ([self.model] if self._needs_outputs else []) + self.constraint_set.models()
            pred = SparsePrediction(self.model.n_inputs, N, models)
            M = pred.output_map(self.model) if self._needs_outputs else None
            structure = self.constraint_set.structure(pred)
            self._qp[N] = (pred, structure, pred.dynamics(), M)
        return self._qp[N]

    def _solve(
        self,
        u: np.ndarray,
        e: np.ndarray,
        y: Any,
        signals: Any,
        objective: tuple[sp.spmatrix, np.ndarray],
        start: float,
        extra: dict[str, Any],
    ) -> UpdateResult:
        """Solve ``min ½ zᵀ P z + qᵀ z`` under the constraints and return the update."""
        N = e.shape[1]
        pred, structure, Aeq, _ = self.prepared(N)
        P, q = objective
        G, h, lb, ub = self.constraint_set.rows(pred, structure, u, y, signals)
        data = {
            "G": G,
            "h": h,
            "A": Aeq if Aeq.shape[0] else None,
            "b": np.zeros(Aeq.shape[0]) if Aeq.shape[0] else None,
            "lb": lb,
            "ub": ub,
            "initvals": self._warm.get(N),
        }
        if self.solver == "osqp":
            if N not in self._osqp:
                self._osqp[N] = OSQPWorkspace(**self.solver_settings)
            result: QPResult = self._osqp[N].solve(P, q, **data)
        else:
            result = solve_qp(P, q, solver=self.solver, **data, **self.solver_settings)
        self._warm[N] = result.x
        du = pred.input_part(result.x)
        op = self.operator(N)
        predicted = e - op.matvec(du)
        update = UpdateResult(
            u=u + du,
            predicted_error_norm=safe_norm(predicted),
            status=result.status,
            solve_time=timed(start),
            info={"qp": result, **extra},
            step=extra.get("step"),
        )
        return finite_result(update, self)


def block_diag_weight(W: np.ndarray, N: int) -> sp.csr_matrix:
    """``I_N ⊗ W``: a per-sample weight repeated over the trial (time-major)."""
    return sp.kron(sp.eye(N), W, format="csr")

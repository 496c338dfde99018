"""One QP of a constrained law's update, posed about an input: :class:`Posed`, and the
trial QP it emits.

A constrained law poses each QP of an update about an input ``u`` (the last
trial's, or the last iterate of a sequence): the QP's variables, the bounds on
the models it predicts with, the dynamics and the point it is posed at are one
:class:`Posed`. :func:`stage_form` gives its cost in stage form, and
:meth:`Posed.trial_qp` the whole QP as one :class:`~ilc_opt.qp.stage_form.TrialQP`
(cost, rows and box, each row with its stage), which every backend solves
(:func:`~ilc_opt.qp.solve.solve_trial`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ilc_opt.constraints.rows import PosedBounds
from ilc_opt.qp.prediction import SparsePrediction
from ilc_opt.qp.stage_form import CostTerm, StageForm, TrialQP

__all__ = ["Posed", "stage_form"]


@dataclass(frozen=True)
class Posed:
    """One QP of an update, posed about the input ``u`` (the QP's variable is ``u' − u``).

    Attributes
    ----------
    pred : SparsePrediction
        The QP variables ``z = [δ; X_1; ...]`` with ``δ = u' − u``.
    bounds : PosedBounds
        The law's bounds, on the models the QP predicts with.
    structure : tuple
        :meth:`PosedBounds.structure` of ``pred``.
    dynamics : scipy.sparse.csr_matrix
        Equality rows tying the states in ``z`` to ``δ``.
    M : scipy.sparse.csr_matrix or None
        ``M z``: the change of the outputs, when the objective needs it.
    u, y, e : ndarray
        Input, outputs (``None`` when not given) and error at the point of the QP.
    signals : dict of str to ndarray
        The constrained signals at that point.
    cached : bool
        ``True`` for the law's own model (matrices kept across trials).
    """

    pred: SparsePrediction
    bounds: PosedBounds
    structure: tuple
    dynamics: sp.csr_matrix
    M: sp.csr_matrix | None
    u: np.ndarray
    y: np.ndarray | None
    e: np.ndarray
    signals: dict[str, np.ndarray]
    cached: bool

    def trial_qp(
        self,
        form: StageForm,
        q: np.ndarray,
        margins: dict[int, np.ndarray] | None = None,
        backoff: float = 0.0,
    ) -> TrialQP:
        """The whole QP: the cost ``form`` and ``q``, and the bounds' rows and box at this point.

        Parameters
        ----------
        form : StageForm
            The cost by stage (:func:`stage_form`) and the dynamics.
        q : ndarray
            The linear cost on ``z``.
        margins, backoff
            Tightening of the rows, as :meth:`PosedBounds.rows` takes them.

        Returns
        -------
        TrialQP
        """
        G, lower, upper, lb, ub, stage, carried = self.bounds.rows(
            self.pred, self.structure, self.u, self.y, self.signals, margins, backoff
        )
        return TrialQP(form, q, G, lower, upper, stage, lb, ub, carried)


def stage_form(
    posed: Posed,
    cost: Callable[[Posed], tuple[list[CostTerm], bool]],
    kept: dict[int, StageForm],
    rho: float,
) -> StageForm:
    """The stage form of the QP ``posed``: its cost terms, the dynamics and, with ``ρ > 0``,
    the proximal ``ρ ‖δ‖²``.

    Parameters
    ----------
    posed : Posed
        The QP.
    cost : callable
        ``cost(posed) -> (terms, carry)``: the law's Hessian ``P = 2 Σ Lᵀ W L`` by
        stage and whether a term couples neighbouring inputs.
    kept : dict
        The law's forms of its own model by trial length: read and filled for a
        ``posed.cached`` QP.
    rho : float
        The proximal weight.

    Returns
    -------
    StageForm
    """
    N = posed.pred.N
    known = kept.get(N) if posed.cached else None
    if known is None:
        terms, carry = cost(posed)
        carry = carry or posed.bounds.bounds.du_max is not None  # rate rows: Δu(t+1) − Δu(t)
        known = StageForm.of(posed.pred, terms, carry, posed.dynamics)
        if posed.cached:
            kept[N] = known
    return known.with_proximal(rho) if rho > 0 else known

"""Pieces of the QP-based laws: the posed QP, its stage form, the damping of a sequence of QPs."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import scipy.sparse as sp

from ilc_opt.constraints.rows import PosedBounds
from ilc_opt.qp.prediction import SparsePrediction
from ilc_opt.qp.stage_form import StageForm

__all__ = ["PROX_START", "Damping", "Posed", "block_diag_weight", "stage_form"]

#: First proximal weight of a sequential QP, relative to the curvature of the
#: objective in the input (``QPLaw._curvature``): measured on the Hummingbird
#: step with a rotor slew limit, where undamped iterates cycled between two
#: active sets and a weight of about 6e-4 of ``q σ̄(G)²`` made them converge.
PROX_START = 1e-4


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


class Damping:
    """The proximal weight ``ρ`` of ``ρ ‖δ‖²`` added to the next QP of a sequence.

    Zero while the iterates converge; once an iterate no longer cuts the merit
    (largest mismatch or violation) by 10 % (the iterates can cycle between
    active sets), it starts at :data:`PROX_START` times the objective's
    curvature and grows ×4 each time it fails again; it halves while they
    converge. It vanishes at a fixed point (``δ = 0``), so it does not move the
    solution, only the path to it.
    """

    def __init__(self, scale: Callable[[], float]) -> None:
        # The scale (a σ̄ estimate) is computed on first need only: a QP that is
        # solved once (no sequence) never needs it.
        self._scale, self._value = scale, None
        self.rho, self._last = 0.0, None

    @property
    def scale(self) -> float:
        """The objective's curvature scale, computed once on first use."""
        if self._value is None:
            self._value = float(self._scale())
        return self._value

    def update(self, merit: float) -> None:
        """Adapt ``rho`` to the merit of the iterate just computed."""
        if self._last is not None and merit > 0.9 * self._last:
            self.rho = PROX_START * self.scale if self.rho == 0 else 4 * self.rho
        elif self.rho > PROX_START * self.scale / 100:
            self.rho /= 2
        else:
            self.rho = 0.0
        self._last = merit


def block_diag_weight(W: np.ndarray, N: int) -> sp.csr_matrix:
    """``I_N ⊗ W``: a per-sample weight repeated over the trial (time-major)."""
    return sp.kron(sp.eye(N), W, format="csr")


def stage_form(law: Any, posed: Posed, row_stage: np.ndarray, rho: float) -> StageForm:
    """The stage form of ``law``'s QP ``posed``: its cost terms (``law._cost``), the stages
    of its inequality rows ``row_stage`` and, with ``ρ > 0``, the proximal ``ρ ‖δ‖²``.

    The form of the law's own model is kept per trial length (``law._forms``).
    """
    N = posed.pred.N
    known = law._forms.get(N) if posed.cached else None
    if known is None:
        terms, carry = law._cost(posed)
        carry = carry or posed.bounds.bounds.du_max is not None  # rate rows: Δu(t+1) − Δu(t)
        known = StageForm.of(posed.pred, terms, carry, posed.dynamics)
        if posed.cached:
            law._forms[N] = known
    form = replace(known, row_stage=row_stage)
    return form.with_proximal(rho) if rho > 0 else form

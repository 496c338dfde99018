"""The trial QP as a constrained law poses it: one value, each piece tagged with its stage.

A constrained law's QP lives on :class:`~ilc_opt.qp.prediction.SparsePrediction`'s
variables ``z = [Δu; X]`` (``v_t = Δu(t)``, the states ``x_{t+1}``). As the law
builds each piece it knows the sample it belongs to, so it says so: its
Hessian ``P = 2 Σ Lᵀ W L`` as :class:`CostTerm` s, each row of each ``L`` with
its stage (:class:`StageForm`, with the dynamics: what stays from trial to
trial), and each two-sided inequality row ``lower ≤ g z ≤ upper`` with its stage
(``−1`` for a row that fits none); the values a row of stage ``t + 1`` reads from
stage ``t`` are carried rows (:class:`CarriedRows`). :class:`TrialQP` is the whole QP of
one solve: the form, the linear cost, the rows with their stages and the box.
Every solve takes that one value: the stage-wise interior point writes its
stages from the tags (``ilc_opt.qp.stages.stage_qp``, the one conversion), and
:meth:`TrialQP.flat` is the one adapter that gives every other backend (PIQP,
OSQP, qpsolvers) and the stage-wise backend's fallback the flat sparse QP.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import scipy.sparse as sp

from ilc_opt.qp.prediction import SparsePrediction
from ilc_opt.qp.result import same_matrix

__all__ = [
    "CarriedRows",
    "CostTerm",
    "StageForm",
    "TrialQP",
    "block_diag_weight",
    "flat_hessian",
    "input_weight",
]


@dataclass(frozen=True, eq=False)
class CostTerm:
    """One part ``Lᵀ W L`` of a trial QP's Hessian, each row of ``L`` tagged with its stage.

    Attributes
    ----------
    rows : scipy.sparse matrix or None
        ``L``: on ``z``, or on ``Δu`` alone with ``on_input`` (``None``: the identity on ``Δu``).
    weight : scipy.sparse matrix
        ``W``, coupling rows of one stage only.
    stage : ndarray of int
        The stage of each row of ``L``.
    on_input : bool
        Whether ``L`` acts on ``Δu`` alone.
    """

    rows: sp.spmatrix | None
    weight: sp.spmatrix
    stage: np.ndarray
    on_input: bool = False

    def on_z(self, pred: SparsePrediction) -> sp.csr_matrix:
        """``L`` on the whole ``z`` (zero on the states for a term on ``Δu``)."""
        k = pred.m * pred.N
        L = sp.eye(k, format="csr") if self.rows is None else sp.csr_matrix(self.rows)
        if L.shape[1] == pred.size:
            return L
        return sp.hstack([L, sp.csr_matrix((L.shape[0], pred.size - k))], format="csr")

    def same(self, other: CostTerm) -> bool:
        """Whether ``other`` is this term (same rows, weight and stages)."""
        rows = (self.rows, other.rows)
        return (
            self.on_input == other.on_input
            and np.array_equal(self.stage, other.stage)
            and same_matrix(*(None if r is None else sp.csr_matrix(r) for r in rows))
            and same_matrix(sp.csr_matrix(self.weight), sp.csr_matrix(other.weight))
        )


def block_diag_weight(W: np.ndarray, N: int) -> sp.csr_matrix:
    """``I_N ⊗ W``: a per-sample weight repeated over the trial (time-major), the ``W`` of a
    :class:`CostTerm` whose rows repeat per sample."""
    return sp.kron(sp.eye(N), W, format="csr")


def input_weight(terms: Sequence[CostTerm]) -> sp.csr_matrix | None:
    """``Σ Lᵀ W L`` of the terms on ``Δu`` alone (``W`` for ``L = I``), in their order."""
    total = None
    for t in terms:
        if t.on_input:
            part = t.weight if t.rows is None else t.rows.T @ t.weight @ t.rows
            total = part if total is None else total + part
    return None if total is None else sp.csr_matrix(total)


def flat_hessian(pred: SparsePrediction, terms: Sequence[CostTerm]) -> sp.csc_matrix:
    """The flat QP's ``P = 2 (Σ Lᵀ W L)`` on ``z`` (the terms on ``Δu`` in its first block)."""
    k = pred.m * pred.N
    free = pred.size - k
    W_u = input_weight(terms)
    inputs = sp.block_diag(
        [sp.csr_matrix((k, k)) if W_u is None else W_u, sp.csr_matrix((free, free))]
    )
    P = None
    for t in terms:
        if not t.on_input:
            part = (t.rows.T @ t.weight).tocsr() @ t.rows
            P = part if P is None else P + part
    return (2 * (inputs if P is None else P + inputs)).tocsc()


@dataclass(frozen=True, eq=False)
class StageForm:
    """The cost and dynamics of a constrained law's trial QP, each cost row in its stage.

    What stays from trial to trial of one size (a law keeps the form of its own
    model); a :class:`TrialQP` adds what each solve poses. Compared by
    :meth:`same` (not ``==``): a workspace keeps its stage matrices while the
    structure stays the same.

    Attributes
    ----------
    pred : SparsePrediction
        The variables ``z = [Δu; X]`` and the dynamics that tie them.
    terms : tuple of CostTerm
        The Hessian ``P = 2 Σ Lᵀ W L``, each row of each ``L`` in its stage.
    carry : bool
        Whether a row or a cost row couples ``v_{t-1}`` and ``v_t`` (then each stage's
        state carries the last input).
    dynamics : scipy.sparse matrix
        ``pred.dynamics()``: the equality rows of the flat QP.
    hessian : scipy.sparse.csc_matrix
        The flat QP's ``P`` (:func:`flat_hessian`, plus ``2 ρ`` on ``Δu``).
    proximal : float
        ``ρ`` of a proximal term ``ρ ‖Δu‖²`` (rows ``Δu(t)`` in stage ``t``).
    """

    pred: SparsePrediction
    terms: tuple[CostTerm, ...]
    carry: bool
    dynamics: sp.spmatrix
    hessian: sp.csc_matrix
    proximal: float = 0.0

    @classmethod
    def of(
        cls, pred: SparsePrediction, terms: Sequence[CostTerm], carry: bool, dynamics: sp.spmatrix
    ) -> StageForm:
        """The form of the cost ``terms`` on ``pred`` (its flat Hessian built once)."""
        terms = tuple(terms)
        return cls(pred, terms, carry, dynamics, flat_hessian(pred, terms))

    def same(self, other: StageForm | None) -> bool:
        """Whether ``other`` is this stage structure (the same variables, cost and carry)."""
        return (
            other is not None
            and other.pred is self.pred
            and other.carry == self.carry
            and other.proximal == self.proximal
            and len(other.terms) == len(self.terms)
            and all(a is b or a.same(b) for a, b in zip(self.terms, other.terms, strict=True))
        )

    def with_proximal(self, rho: float) -> StageForm:
        """This form with ``ρ ‖Δu‖²`` added to the cost."""
        on_input = np.zeros(self.pred.size)
        on_input[: self.pred.m * self.pred.N] = 2 * rho
        return replace(self, proximal=rho, hessian=self.hessian + sp.diags(on_input))

    def all_terms(self) -> list[CostTerm]:
        """The cost terms, the proximal one included."""
        pred = self.pred
        if self.proximal <= 0:
            return list(self.terms)
        k = pred.m * pred.N
        stage = np.repeat(np.arange(pred.N), pred.m)
        return [*self.terms, CostTerm(None, self.proximal * sp.eye(k, format="csr"), stage, True)]


@dataclass(frozen=True, eq=False)
class CarriedRows:
    """Values carried from one stage to the next, and the rows that read them there.

    Each row of ``F`` is a function of the variables of its stage ``s`` (``F_s w_s``);
    the stage-wise QP holds its value in the state of stage ``s + 1``
    (``c_{s+1} = F_s w_s``), where rows of ``G`` of stage ``s + 1`` read it through
    ``U``: the whole row is ``(G + U F) z``. A signal's rate limit on an output with
    relative degree 0, ``|s(t+1) − s(t)| ≤ rate``, reads the signal at samples ``t``
    (stage ``t``) and ``t + 1`` (stage ``t + 1``): ``F`` holds the signal's rows, each
    carried one stage, and ``U`` their weights in the rate rows.

    Attributes
    ----------
    rows : scipy.sparse.csr_matrix
        ``F``, ``(k, z)``.
    stage : ndarray of int
        The stage of each row of ``F``.
    use : scipy.sparse.csr_matrix
        ``U``, ``(rows of G, k)``: row ``i`` of ``G`` (stage ``s + 1``) reads row ``j``
        of ``F`` (stage ``s``) with weight ``U[i, j]``.
    """

    rows: sp.csr_matrix
    stage: np.ndarray
    use: sp.csr_matrix

    def same(self, other: CarriedRows | None) -> bool:
        """Whether ``other`` carries the same rows, from the same stages, read the same way."""
        return (
            other is not None
            and np.array_equal(self.stage, other.stage)
            and same_matrix(self.rows, other.rows)
            and same_matrix(self.use, other.use)
        )


@dataclass(frozen=True, eq=False)
class TrialQP:
    """One QP a constrained law solves, whole: ``min ½ zᵀ P z + qᵀ z`` s.t. the dynamics,
    ``lower ≤ (G + U F) z ≤ upper`` and ``lb ≤ z ≤ ub``, each row tagged with its stage.

    Attributes
    ----------
    form : StageForm
        The variables ``z``, the cost ``P`` by stage and the dynamics ``A z = 0``.
    q : ndarray, shape (z,)
        The linear cost.
    G : scipy.sparse.csr_matrix or None
        The inequality rows on the variables of their stage (``None``: only the box
        constrains ``z``).
    lower, upper : ndarray or None
        Their two sides (``∓inf`` where a row has none); ``None`` with ``G``.
    row_stage : ndarray of int
        The stage of each row of ``G``, ``−1`` for a row that spans more than one
        stage (then the QP is not stage-wise).
    lb, ub : ndarray, shape (z,)
        The box (``∓inf`` where free).
    carried : CarriedRows or None
        Values of an earlier stage that rows of ``G`` read (``U F`` of the rows); ``None``
        when no row reads one.
    """

    form: StageForm
    q: np.ndarray
    G: sp.csr_matrix | None
    lower: np.ndarray | None
    upper: np.ndarray | None
    row_stage: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    carried: CarriedRows | None = None

    def rows(self) -> sp.csr_matrix | None:
        """The whole inequality rows on ``z``: ``G + U F`` (``G`` when nothing is carried)."""
        if self.carried is None or self.G is None:
            return self.G
        return sp.csr_matrix(self.G + self.carried.use @ self.carried.rows)

    def same_structure(self, other: TrialQP | None) -> bool:
        """Whether ``other`` has this QP's stage structure: the same form, rows, row stages
        and finite sides (only ``q`` and the finite bounds' values may differ)."""
        finite = lambda qp: tuple(  # noqa: E731
            None if b is None else np.isfinite(b).tobytes()
            for b in (qp.lower, qp.upper, qp.lb, qp.ub)
        )
        return (
            other is not None
            and self.form.same(other.form)
            and np.array_equal(self.row_stage, other.row_stage)
            and same_matrix(self.G, other.G)
            and finite(self) == finite(other)
            and (self.carried is None) == (other.carried is None)
            and (self.carried is None or self.carried.same(other.carried))
        )

    def flat(self) -> dict[str, Any]:
        """The flat sparse QP, as :func:`~ilc_opt.qp.solve.solve_qp` takes it (the adapter
        of every backend but the stage-wise one): ``P``, ``q``, the rows
        ``h_lower ≤ (G + U F) z ≤ h`` (:meth:`TrialQP.rows`), the box ``lb ≤ z ≤ ub`` and the
        dynamics ``A z = b = 0``."""
        dynamics = self.form.dynamics
        eq = dynamics.shape[0] > 0
        return dict(
            P=self.form.hessian,
            q=self.q,
            G=self.rows(),
            h=self.upper,
            h_lower=self.lower,
            lb=self.lb,
            ub=self.ub,
            A=dynamics if eq else None,
            b=np.zeros(dynamics.shape[0]) if eq else None,
        )

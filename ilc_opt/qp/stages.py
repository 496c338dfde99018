"""A constrained law's trial QP written stage by stage, for a Riccati solver.

The constrained laws pose their QP on :class:`~ilc_opt.qp.prediction.SparsePrediction`'s
variables ``z = [Δu; X]``: the input changes ``v_t = Δu(t)`` and the states
``x_{t+1}`` of every model block, tied by ``x_{t+1} = A_t x_t + B_t v_t``,
``x_0 = 0``. The law emits the QP as one value,
:class:`~ilc_opt.qp.stage_form.TrialQP`, and says in it which stage each piece
belongs to: its Hessian as cost terms ``P = 2 Σ Lᵀ W L``, each row of each ``L``
tagged with its stage, and each two-sided inequality row tagged the same way
(:meth:`~ilc_opt.constraints.rows.PosedBounds.row_stages`). :func:`stage_qp` is
the one conversion from that value to the stages of the stage-wise interior
point, ``w_t = (x_t, v_t)`` for ``t = 0 … N-1`` and ``w_N = x_N``::

    min  Σ_t ½ w_tᵀ H_t w_t + h_tᵀ w_t,    H_t = 2 E_tᵀ W_t E_t,
    s.t. x_{t+1} = A_t x_t + B_t v_t,   D_t w_t ≤ d_t,

where ``E_t``, ``D_t`` are the rows of stage ``t`` with a state of the next
stage, ``x_{t+1}``, replaced by ``A_t x_t + B_t v_t`` (the same function of
``z`` on every point that meets the dynamics, so the same problem), and each
two-sided row ``lower ≤ g z ≤ upper`` is its finite sides, ``g z ≤ upper`` and
``−g z ≤ −lower``. Every ``H_t`` is then positive semi-definite by construction,
so every Riccati step of the solver sees a convex cost-to-go. A row that couples
``v_t`` and ``v_{t+1}`` (an input-rate bound, a smoothness weight) is in stage
``t + 1`` with the state carrying the last input (``m`` more states, only when
the form says ``carry``). A row of stage ``t + 1`` that reads the variables of
stage ``t`` otherwise (a signal's rate on an output with relative degree 0 reads
``x_t``, ``v_t`` and ``x_{t+1}``, ``v_{t+1}``) reads them as values the law carries
from stage ``t`` (:class:`~ilc_opt.qp.stage_form.CarriedRows`, ``c_{t+1} = F_t w_t``,
more states again): the state is ``x̃_t = (x_t, c_t, v_{t-1})``
(``ilc_opt.qp._stage_layout``). A row tagged ``−1`` (no stage) makes the QP not
stage-wise and :func:`stage_qp` return ``None``. Nothing is inferred from the
sparsity of the flat matrices.
The flat sparse QP of the other backends comes from the same value
(:meth:`~ilc_opt.qp.stage_form.TrialQP.flat`).

Interior stages ``1 … N-1`` whose ``H_t``, ``D_t`` are one matrix (a constant
model and weights) are kept as that one matrix; stage 0 (where ``x_0 = 0``,
so only the input columns matter) and stage ``N`` apart.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from ilc_opt.errors import ParameterError
from ilc_opt.qp._stage_layout import Layout, by_stage
from ilc_opt.qp.result import one_sided
from ilc_opt.qp.stage_form import StageForm, TrialQP

__all__ = ["StageQP", "box_sides", "stage_qp"]


@dataclass
class StageQP:
    """The stage form of one QP (module docstring); ``nw = n + m`` entries per stage.

    Attributes
    ----------
    n, m, N : int
        States (all model blocks, the carried values, and the last input when carried),
        inputs, stages.
    A, B : ndarray
        ``(n, n)``, ``(n, m)`` (constant) or ``(N, n, n)``, ``(N, n, m)``.
    H : ndarray
        ``(nw, nw)`` of the interior stages (``const``) or ``(N+1, nw, nw)``.
    D : ndarray
        ``(nc, nw)`` or ``(N+1, nc, nw)``: inequality rows, padded to ``nc`` per stage.
    H0, HN, D0, DN : ndarray
        Stage 0 and ``N`` (also inside ``H``, ``D`` when those are per stage).
    h, d, mask : ndarray
        ``(N+1, nw)`` linear terms; ``(N+1, nc)`` bounds and ``True`` on real rows.
    row_of : ndarray of int
        ``(N+1, nc)``: the row of the QP's ``[G; box rows]`` each stage row is (−1: padding).
    row_scale : ndarray
        ``(N+1, nc)``: what each stage row was divided by (unit largest entry).
    x_index, v_index : ndarray of int
        ``(N, n)`` indices in ``z`` of ``x_{t+1}``; ``(N, m)`` of ``v_t``.
    const : bool
        Whether ``H`` and ``D`` are one matrix for the interior stages.
    var_stage, var_pos : ndarray of int
        Stage and position in ``w`` of every entry of ``z``.
    n_x : int
        The models' states, the first of the ``n`` (then the carried values and, when
        carried, the last input).
    up, down : ndarray of int
        The two-sided row of ``G`` each one-sided row is (its upper, then its lower
        sides; :func:`~ilc_opt.qp.result.one_sided`).
    """

    n: int
    m: int
    N: int
    A: np.ndarray
    B: np.ndarray
    H: np.ndarray
    D: np.ndarray
    H0: np.ndarray
    HN: np.ndarray
    D0: np.ndarray
    DN: np.ndarray
    h: np.ndarray
    d: np.ndarray
    mask: np.ndarray
    row_of: np.ndarray
    row_scale: np.ndarray
    x_index: np.ndarray
    v_index: np.ndarray
    const: bool
    var_stage: np.ndarray
    var_pos: np.ndarray
    n_x: int
    up: np.ndarray
    down: np.ndarray

    def with_vectors(self, trial: TrialQP, scale: float = 1.0) -> StageQP:
        """This structure with the linear term and bounds of ``trial``, a QP of the same
        structure (:meth:`~ilc_opt.qp.stage_form.TrialQP.same_structure`)."""
        hlin = np.zeros_like(self.h)
        np.add.at(hlin, (self.var_stage, self.var_pos), np.asarray(trial.q, float) / scale)
        h = None
        if trial.G is not None and trial.upper is not None:
            upper = np.asarray(trial.upper)
            h = upper if trial.lower is None else upper[self.up]
            if trial.lower is not None:
                h = np.concatenate([h, -np.asarray(trial.lower)[self.down]])
        bounds = _bounds(h, trial.lb, trial.ub)
        d = np.zeros_like(self.d)
        d[self.mask] = bounds[self.row_of[self.mask]] / self.row_scale[self.mask]
        return replace(self, h=hlin, d=d)

    def stage_matrix(self, which: str, t: int) -> np.ndarray:
        """``H_t`` or ``D_t`` (``which`` ``"H"`` or ``"D"``) of stage ``t``."""
        M = getattr(self, which)
        if not self.const:
            return M[t]
        return {0: getattr(self, which + "0"), self.N: getattr(self, which + "N")}.get(t, M)

    def apply(self, which: str, w: np.ndarray, transpose: bool = False) -> np.ndarray:
        """``M_t w_t`` (or ``M_tᵀ w_t``) for every stage, ``M`` being ``H`` or ``D``."""
        M = getattr(self, which)
        if not self.const:
            return np.einsum("tji,tj->ti" if transpose else "tij,tj->ti", M, w)
        out = w @ (M if transpose else M.T)
        for t in (0, self.N):
            Mt = self.stage_matrix(which, t)
            out[t] = (Mt.T if transpose else Mt) @ w[t]
        return out

    def to_z(self, w: np.ndarray) -> np.ndarray:
        """The QP's ``z`` of the stage variables ``w`` ``(N+1, nw)``."""
        z = np.zeros(self.x_index.size + self.v_index.size)
        z[self.v_index] = w[: self.N, self.n :]
        z[self.x_index] = w[1:, : self.n_x]
        return z


def _hessians(form: StageForm, lay: Layout, N: int, scale: float) -> np.ndarray:
    """``H_t = (2 / scale) E_tᵀ W_t E_t`` ``(N+1, nw, nw)``: the cost rows ``E_t`` of stage
    ``t`` (every term's ``L``, written in ``w_t``) and their weights ``W_t``."""
    terms = form.all_terms()
    L = sp.coo_matrix(sp.vstack([t.on_z(form.pred) for t in terms]))
    W = sp.coo_matrix(sp.block_diag([t.weight for t in terms]))
    stage = np.concatenate([np.asarray(t.stage, dtype=np.int64) for t in terms])
    apart = np.flatnonzero(stage[W.row] != stage[W.col])
    if apart.size:
        i, j = stage[W.row[apart[0]]], stage[W.col[apart[0]]]
        raise ParameterError(
            f"StageForm: expected cost weights that couple rows of one stage, got one "
            f"between stages {i} and {j}"
        )
    E = lay.in_stages(L, stage)
    _, rank, kc = by_stage(stage, N)
    Es = np.zeros((N + 1, kc, lay.n + lay.m))
    Es[stage, rank] = E
    Ws = np.zeros((N + 1, kc, kc))
    np.add.at(Ws, (stage[W.row], rank[W.row], rank[W.col]), W.data)
    return (2.0 / scale) * (np.swapaxes(Es, 1, 2) @ Ws @ Es)


def _rows(dense: np.ndarray, d: np.ndarray, stage: np.ndarray, N: int):
    """The rows ``dense w ≤ d`` (written in their stages) by stage, padded and scaled to a
    unit largest entry.

    Returns ``(D, d, mask, row_of, scale)`` per stage (see :class:`StageQP`), or
    ``None`` when a row cannot hold (``0 ≤ d < 0``).
    """
    nw = dense.shape[1]
    size = np.abs(dense).max(axis=1, initial=0.0)
    if np.any((size == 0) & (d < 0)):
        return None
    keep = np.flatnonzero(size > 0)
    first = stage[keep]
    _, rank, nc = by_stage(first, N)
    D, dd = np.zeros((N + 1, nc, nw)), np.zeros((N + 1, nc))
    mask, row_of = np.zeros((N + 1, nc), bool), np.full((N + 1, nc), -1)
    scale = np.ones((N + 1, nc))
    D[first, rank] = dense[keep] / size[keep, None]
    dd[first, rank] = d[keep] / size[keep]
    mask[first, rank], row_of[first, rank], scale[first, rank] = True, keep, size[keep]
    return D, dd, mask, row_of, scale


def _constant(M: np.ndarray) -> bool:
    """Whether stages ``1 … N-1`` of a stack ``M`` ``(N+1, ...)`` hold one matrix."""
    return bool(np.all(M[2:-1] == M[1]))


def box_sides(lb, ub):
    """``(sign, indices, bounds)`` of the finite upper, then lower bounds: the box rows
    ``sign · z_i ≤ sign · b_i`` that follow ``G``'s rows, in this order everywhere."""
    for sign, b in ((1.0, ub), (-1.0, lb)):
        if b is not None:
            b = np.asarray(b, float)
            at = np.flatnonzero(np.isfinite(b))
            yield sign, at, b[at]


def _box_rows(lb, ub, size: int) -> list:
    """The box rows (:func:`box_sides`) as sparse rows."""
    return [
        sp.coo_matrix((np.full(at.size, sign), (np.arange(at.size), at)), shape=(at.size, size))
        for sign, at, _ in box_sides(lb, ub)
    ]


def _bounds(h, lb, ub) -> np.ndarray:
    """The right-hand sides of ``[G; box rows]`` (:func:`box_sides`)."""
    parts = [] if h is None else [np.asarray(h, float)]
    parts += [sign * b for sign, _, b in box_sides(lb, ub)]
    return np.concatenate(parts) if parts else np.zeros(0)


def stage_qp(trial: TrialQP, scale: float = 1.0) -> StageQP | None:
    """The stages of the trial QP ``trial`` (the module docstring's conversion).

    Parameters
    ----------
    trial : TrialQP
        The QP as the law posed it: the variables ``z``, the cost terms
        (``P = 2 Σ Lᵀ W L``) with their stages, whether a stage carries the last
        input, the linear term, the two-sided rows with their stages and the box.
        The rows of the returned stages are the finite upper sides of ``G``, then
        its finite lower sides (:func:`~ilc_opt.qp.result.one_sided`), then the
        finite upper and lower bounds of the box (``row_of``).
    scale : float
        What the objective is divided by (``P / scale``, ``q / scale``).

    Returns
    -------
    StageQP or None
        ``None`` when a row spans more than one stage, a row cannot hold, or the
        QP has no states or fewer than 3 stages.
    """
    form, lb, ub = trial.form, trial.lb, trial.ub
    pred = form.pred
    N, m = pred.N, pred.m
    if N < 3 or not pred._models:  # no dynamics to sweep (a projection): nothing to gain
        return None
    G, h, up, down = one_sided(trial.G, trial.upper, trial.lower)
    G = None if G is None else _canonical(G)
    h = None if G is None else h
    row_stage = np.zeros(0, np.int64)
    if h is not None:
        row_stage = np.asarray(trial.row_stage, dtype=np.int64)
        row_stage = np.concatenate([row_stage[up], row_stage[down]])
    if np.any(row_stage < 0):
        return None
    lay = Layout.of(pred, N, form.carry, trial.carried)
    box = [lay.stage[at] for _, at, _ in box_sides(lb, ub)]
    rows = ([] if h is None else [sp.coo_matrix(G)]) + _box_rows(lb, ub, pred.size)
    Gall = sp.vstack(rows, format="coo") if rows else sp.coo_matrix((0, pred.size))
    stage = np.concatenate([row_stage, *box])
    dense = lay.in_stages(Gall, stage)
    if h is not None and trial.carried is not None:  # the values they read from the last stage
        U = sp.csr_matrix(trial.carried.use)
        U = sp.coo_matrix(sp.vstack([U[up], -U[down]]))
        np.add.at(dense, lay.reads(U, row_stage, trial.carried)[:2], U.data)
    grouped = _rows(dense, _bounds(h, lb, ub), stage, N)
    if grouped is None:
        return None
    D, d, mask, row_of, row_scale = grouped
    H = _hessians(form, lay, N, scale)
    hlin = np.zeros((N + 1, lay.n + m))
    np.add.at(hlin, (lay.stage, lay.pos), np.asarray(trial.q, float) / scale)
    const = lay.const_ab and _constant(H) and _constant(D)
    H0, HN, D0, DN = H[0].copy(), H[N].copy(), D[0].copy(), D[N].copy()
    if const:  # the interior stages' one matrix, and no (N+1, nw, nw) stack
        H, D = H[1].copy(), D[1].copy()
    A, B = (lay.A[0], lay.B[0]) if lay.const_ab else (lay.A, lay.B)
    return StageQP(
        lay.n,
        m,
        N,
        A,
        B,
        H,
        D,
        H0,
        HN,
        D0,
        DN,
        hlin,
        d,
        mask,
        row_of,
        row_scale,
        lay.x_index,
        lay.v_index,
        const,
        lay.stage,
        lay.pos,
        lay.n_x,
        up,
        down,
    )


def _canonical(M) -> sp.csr_matrix:
    """A CSR copy of ``M`` with sorted indices and no duplicates."""
    M = sp.csr_matrix(M, copy=True)
    M.sum_duplicates()
    return M

"""A trial's sparse QP read as a multistage (optimal-control) QP, for a Riccati solver.

The sparse QP of the constrained laws (:class:`~ilc_opt.qp.solve.SparsePrediction`)
has variables ``z = [Δu; X]``: the input changes ``v_t = Δu(t)`` and the states
``x_{t+1}`` of every model block, tied by ``x_{t+1} = A_t x_t + B_t v_t``,
``x_0 = 0``. :func:`stage_qp` regroups it by stage, ``w_t = (x_t, v_t)`` for
``t = 0 … N-1`` and ``w_N = x_N``::

    min  Σ_t ½ w_tᵀ H_t w_t + h_tᵀ w_t
    s.t. x_{t+1} = A_t x_t + B_t v_t,   D_t w_t ≤ d_t.

Each Hessian entry and each inequality row of the sparse QP belongs to the
earliest stage of the variables it touches; a state of the next stage,
``x_{t+1}``, is replaced there by ``A_t x_t + B_t v_t`` (the same function of
``z`` on every point that meets the dynamics, so the same problem). Each tail
``Σ_{s≥t}`` is then a principal part of the convex objective, so every Riccati
step of the solver sees a convex cost-to-go. An entry or row that couples
``v_t`` and ``v_{t+1}`` (an input-rate bound, a smoothness weight) goes to
stage ``t + 1`` with the state carrying the last input, ``x̃_t = (x_t,
v_{t-1})`` (``m`` more states, only when needed). A QP with an entry or row
that reaches further (a signal's rate couples ``x_t`` and ``x_{t+2}``) is
not stage-wise: :func:`stage_qp` returns ``None``.

Interior stages ``1 … N-1`` whose ``H_t``, ``D_t`` are one matrix (a constant
model and weights) are kept as that one matrix; stage 0 (where ``x_0 = 0``,
so only the input columns matter) and stage ``N`` apart.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
import scipy.sparse as sp

__all__ = ["StageQP", "box_sides", "stage_qp"]


@dataclass
class StageQP:
    """The stage form of one QP (module docstring); ``nw = n + m`` entries per stage.

    Attributes
    ----------
    n, m, N : int
        States (all model blocks, and the last input when carried), inputs, stages.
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
        The models' states (``n − m`` when the state carries the last input).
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

    def with_vectors(self, q: np.ndarray, h, lb, ub) -> StageQP:
        """This structure with another linear term ``q`` and other bounds (same finite ones)."""
        hlin = np.zeros_like(self.h)
        np.add.at(hlin, (self.var_stage, self.var_pos), np.asarray(q, float))
        bounds = _bounds(h, lb, ub)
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


@dataclass
class _Layout:
    """Where each entry of ``z`` sits in the stages, and the (augmented) dynamics.

    ``w_t = (x_t, [v_{t-1}], v_t)``: with ``memory`` the state carries the last
    input (``x̃_{t+1} = [A 0; 0 0] x̃_t + [B; I] v_t``), for entries and rows that
    couple ``v_t`` and ``v_{t+1}``.
    """

    stage: np.ndarray
    pos: np.ndarray
    is_input: np.ndarray
    x_index: np.ndarray
    v_index: np.ndarray
    n_x: int
    n: int
    m: int
    memory: bool
    A: np.ndarray
    B: np.ndarray
    const_ab: bool

    @classmethod
    def of(cls, pred, N: int, memory: bool) -> _Layout:
        m = pred.m
        blocks = [(mdl.n_states, off) for mdl, off in zip(pred._models, pred._offsets, strict=True)]
        n_x = sum(k for k, _ in blocks)
        n = n_x + (m if memory else 0)
        stage = np.empty(pred.size, dtype=np.int64)
        pos = np.empty(pred.size, dtype=np.int64)
        v_index = np.arange(m * N).reshape(N, m)
        stage[v_index] = np.arange(N)[:, None]
        pos[v_index] = n + np.arange(m)
        x_index, at = np.empty((N, n_x), dtype=np.int64), 0
        for k, off in blocks:
            x_index[:, at : at + k] = off + np.arange(k * N).reshape(N, k)
            at += k
        stage[x_index] = np.arange(1, N + 1)[:, None]
        pos[x_index] = np.arange(n_x)
        is_input = np.zeros(pred.size, bool)
        is_input[v_index] = True
        mats = [mdl.matrices(N)[:2] for mdl in pred._models]
        A, B, at = np.zeros((N, n, n)), np.zeros((N, n, m)), 0
        for Ak, Bk in mats:
            k = Ak.shape[-1]
            A[:, at : at + k, at : at + k], B[:, at : at + k] = Ak[:N], Bk[:N]
            at += k
        if memory:
            B[:, n_x:] = np.eye(m)
        const = bool(np.all(A == A[:1]) and np.all(B == B[:1]))
        return cls(stage, pos, is_input, x_index, v_index, n_x, n, m, memory, A, B, const)

    @cached_property
    def AB(self) -> np.ndarray:
        """``[A_t B_t]``: ``(n, n + m)`` for a constant model, else ``(N, n, n + m)``."""
        if self.const_ab:
            return np.concatenate([self.A[0], self.B[0]], axis=1)
        return np.concatenate([self.A, self.B], axis=2)

    def fits(self, var: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Whether ``z[var]`` can be written in stage ``s``: its own, the next stage's state,
        or (with memory) the last stage's input."""
        ahead = self.stage[var] - s
        nxt = (ahead == 1) & ~self.is_input[var]
        last = (ahead == -1) & self.is_input[var] & self.memory
        return (ahead == 0) | nxt | last

    def single(self, var: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Position in ``w_s`` of variables of stage ``s`` or (memory) inputs of ``s - 1``."""
        behind = self.stage[var] < s
        return np.where(behind, self.pos[var] - self.m, self.pos[var])

    def expand(self, s, var, val):
        """Entries on the variables ``var`` placed in stages ``s``: ``(entry, position, value)``;
        a next stage's state becomes its row of ``(A_s, B_s)`` (one triple per non-zero)."""
        nxt = np.flatnonzero(self.stage[var] - s == 1)
        single = np.setdiff1d(np.arange(var.size), nxt, assume_unique=True)
        parts = [(single, self.single(var[single], s[single]), val[single])]
        if nxt.size:
            AB, at = self.AB, self.pos[var][nxt]
            E = AB[at] if AB.ndim == 2 else AB[s[nxt], at]
            k, j = np.nonzero(E)
            parts.append((nxt[k], j, val[nxt][k] * E[k, j]))
        return tuple(np.concatenate(x) for x in zip(*parts, strict=True))

    def stages_of(self, group: np.ndarray, var: np.ndarray, groups: int) -> np.ndarray | None:
        """The stage of each group of variables (a row, a Hessian entry): the earliest
        stage of its variables if all fit there, else the next (with memory), else ``None``."""
        lo = np.full(groups, np.iinfo(np.int64).max)
        np.minimum.at(lo, group, self.stage[var])
        s = lo[group]
        bad = np.bincount(group, ~self.fits(var, s), minlength=groups) > 0
        if not np.any(bad):
            return lo
        if not self.memory:
            return None
        lo = np.where(bad, lo + 1, lo)
        if np.any(np.bincount(group, ~self.fits(var, lo[group]), minlength=groups) > 0):
            return None
        return lo


def _hessians(P: sp.coo_matrix, lay: _Layout, N: int) -> sp.csr_matrix | None:
    """``H_t`` of the (symmetric) ``P`` as the rows of a sparse ``(N+1, nw²)`` matrix (row
    ``t``: ``H_t`` flattened), or ``None`` (not stage-wise)."""
    r, c, val = P.row, P.col, P.data
    k = np.arange(r.size)
    s = lay.stages_of(np.concatenate([k, k]), np.concatenate([r, c]), r.size)
    if s is None:
        return None
    nw = lay.n + lay.m
    mine = lay.stage[r] - s != 1  # the row side is one position: expand the column side
    a = lay.expand(s[mine], c[mine], val[mine])
    b = lay.expand(s[~mine], r[~mine], val[~mine])
    rows_a = lay.single(r[mine][a[0]], s[mine][a[0]])
    cols_b = lay.single(c[~mine][b[0]], s[~mine][b[0]])
    flat = np.concatenate(
        [
            (s[mine][a[0]] * nw + rows_a) * nw + a[1],
            (s[~mine][b[0]] * nw + b[1]) * nw + cols_b,
        ]
    )
    H = sp.csr_matrix(
        (np.concatenate([a[2], b[2]]), np.divmod(flat, nw * nw)), shape=(N + 1, nw * nw)
    )
    H.sum_duplicates()
    return H


def _same_rows(M: sp.csr_matrix, N: int) -> bool:
    """Whether rows ``1 … N-1`` of a canonical CSR matrix are one row."""
    lens = np.diff(M.indptr)[1:N]
    if lens.size == 0 or np.any(lens != lens[0]):
        return lens.size == 0
    at = slice(M.indptr[1], M.indptr[N])
    idx, val = M.indices[at].reshape(N - 1, -1), M.data[at].reshape(N - 1, -1)
    return bool(np.all(idx == idx[0]) and np.all(val == val[0]))


def _rows(G: sp.coo_matrix, d: np.ndarray, lay: _Layout, N: int):
    """The rows ``G z ≤ d`` by stage, padded and scaled to a unit largest entry.

    Returns ``(D, d, mask, row_of, scale)`` per stage (see :class:`StageQP`), or
    ``None`` when a row is not stage-wise or cannot hold (``0 ≤ d < 0``).
    """
    k, nw = G.shape[0], lay.n + lay.m
    first = lay.stages_of(G.row, G.col, k)
    if first is None:
        return None
    moved = lay.expand(first[G.row], G.col, G.data)
    dense = np.zeros((k, nw))
    np.add.at(dense, (G.row[moved[0]], moved[1]), moved[2])
    size = np.abs(dense).max(axis=1)
    if np.any((size == 0) & (d < 0)):
        return None
    keep = np.flatnonzero(size > 0)
    first, order = first[keep], np.argsort(first[keep], kind="stable")
    keep, first = keep[order], first[order]
    counts = np.bincount(first, minlength=N + 1)
    nc = max(int(counts.max(initial=0)), 1)
    rank = np.arange(keep.size) - np.repeat(np.cumsum(counts) - counts, counts)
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


def stage_qp(pred, P, q, G, h, lb, ub) -> StageQP | None:
    """The stage form of ``min ½ zᵀPz + qᵀz`` s.t. ``G z ≤ h``, ``lb ≤ z ≤ ub`` and the dynamics.

    Parameters
    ----------
    pred : SparsePrediction
        Whose variables ``z`` are and whose models' dynamics tie them.
    P : sparse matrix
        The symmetric Hessian (both triangles).
    q, G, h, lb, ub
        The rest of the QP (``G``, ``h``, ``lb``, ``ub`` may be ``None``). The rows
        of the returned stages are those of ``G`` followed by the finite upper
        then lower bounds (``row_of``).

    Returns
    -------
    StageQP or None
        ``None`` when the QP is not stage-wise (module docstring), has no states
        or fewer than 3 stages.
    """
    N, m = pred.N, pred.m
    if N < 3 or not pred._models:  # no dynamics to sweep (a projection): nothing to gain
        return None
    h = None if G is None else h
    rows = ([] if h is None else [sp.coo_matrix(G)]) + _box_rows(lb, ub, pred.size)
    Gall = sp.vstack(rows, format="coo") if rows else sp.coo_matrix((0, pred.size))
    dall = _bounds(h, lb, ub)
    Pc = sp.coo_matrix(P)
    for memory in (False, True):
        lay = _Layout.of(pred, N, memory)
        H = _hessians(Pc, lay, N)
        grouped = None if H is None else _rows(Gall, dall, lay, N)
        if grouped is not None:
            break
    else:
        return None
    if lay.n_x == 0:
        return None
    D, d, mask, row_of, scale = grouped
    hlin = np.zeros((N + 1, lay.n + m))
    np.add.at(hlin, (lay.stage, lay.pos), np.asarray(q, float))
    nw = lay.n + m
    const = lay.const_ab and _same_rows(H, N) and _constant(D)
    square = lambda t: H[t].toarray().reshape(nw, nw)  # noqa: E731
    H0, HN, D0, DN = square(0), square(N), D[0].copy(), D[N].copy()
    if const:  # the interior stages' one matrix, and no (N+1, nw, nw) stack
        H, D = square(1), D[1].copy()
    else:
        H = H.toarray().reshape(N + 1, nw, nw)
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
        scale,
        lay.x_index,
        lay.v_index,
        const,
        lay.stage,
        lay.pos,
        lay.n_x,
    )

"""A trial's sparse QP read as a multistage (optimal-control) QP, for a Riccati solver.

The sparse QP of the constrained laws (:class:`~ilc_opt.qp.SparsePrediction`)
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
step of the solver sees a convex cost-to-go. A QP with an entry or row that
reaches further (an input-rate bound or a smoothness weight couples ``v_t``
and ``v_{t+1}``) is not stage-wise: :func:`stage_qp` returns ``None``.

Interior stages ``1 … N-1`` whose ``H_t``, ``D_t`` are one matrix (a constant
model and weights) are kept as that one matrix; stage 0 (where ``x_0 = 0``,
so only the input columns matter) and stage ``N`` apart.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

__all__ = ["StageQP", "stage_qp"]


@dataclass
class StageQP:
    """The stage form of one QP (module docstring); ``nw = n + m`` entries per stage.

    Attributes
    ----------
    n, m, N : int
        States (all model blocks), inputs, stages.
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
        z[self.x_index] = w[1:, : self.n]
        return z


def _locate(pred, N: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Stage and position (in ``w``) of every variable of ``z``, and the index maps."""
    m = pred.m
    blocks = [(model.n_states, off) for model, off in zip(pred._models, pred._offsets, strict=True)]
    n = sum(k for k, _ in blocks)
    stage = np.empty(pred.size, dtype=np.int64)
    pos = np.empty(pred.size, dtype=np.int64)
    v_index = np.arange(m * N).reshape(N, m)
    stage[v_index] = np.arange(N)[:, None]
    pos[v_index] = n + np.arange(m)
    x_index, at = np.empty((N, n), dtype=np.int64), 0
    for k, off in blocks:
        x_index[:, at : at + k] = off + np.arange(k * N).reshape(N, k)
        at += k
    stage[x_index] = np.arange(1, N + 1)[:, None]
    pos[x_index] = np.arange(n)
    return stage, pos, x_index, v_index, n


def _dynamics(pred, N: int) -> tuple[np.ndarray, np.ndarray, bool]:
    """``A_t``, ``B_t`` of all blocks stacked, ``(N, n, n)`` and ``(N, n, m)``; constant or not."""
    mats = [model.matrices(N)[:2] for model in pred._models]
    n = sum(A.shape[-1] for A, _ in mats)
    A, B, at = np.zeros((N, n, n)), np.zeros((N, n, pred.m)), 0
    for Ak, Bk in mats:
        k = Ak.shape[-1]
        A[:, at : at + k, at : at + k], B[:, at : at + k] = Ak[:N], Bk[:N]
        at += k
    const = bool(np.all(A == A[:1]) and np.all(B == B[:1]))
    return A, B, const


def _expand(s, var, val, stage, pos, AB, n: int):
    """Entries on the variables ``var`` placed in stages ``s``: ``(entry, position, value)``.

    A variable of stage ``s`` keeps its position in ``w_s``; a state of stage
    ``s + 1`` becomes its row of ``(A_s, B_s)`` (one triple per non-zero).
    Returns ``None`` when a variable is further ahead, or an input ahead.
    """
    ahead = stage[var] - s
    if np.any((ahead < 0) | (ahead > 1) | ((ahead == 1) & (pos[var] >= n))):
        return None
    own, nxt = np.flatnonzero(ahead == 0), np.flatnonzero(ahead == 1)
    parts = [(own, pos[var][own], val[own])]
    if nxt.size:
        at = pos[var][nxt]
        E = AB[at] if AB.ndim == 2 else AB[s[nxt], at]
        k, j = np.nonzero(E)
        parts.append((nxt[k], j, val[nxt][k] * E[k, j]))
    return tuple(np.concatenate(x) for x in zip(*parts, strict=True))


def _hessians(P: sp.coo_matrix, stage, pos, AB, n: int, nw: int, N: int) -> np.ndarray | None:
    """``H_t`` ``(N+1, nw, nw)`` of the (symmetric) ``P``, or ``None`` (not stage-wise)."""
    r, c, val = P.row, P.col, P.data
    s = np.minimum(stage[r], stage[c])
    mine = stage[r] == s  # the row variable is of the entry's stage: expand the column side
    a = _expand(s[mine], c[mine], val[mine], stage, pos, AB, n)
    b = _expand(s[~mine], r[~mine], val[~mine], stage, pos, AB, n)
    if a is None or b is None:
        return None
    rows_a, cols_b = r[mine][a[0]], c[~mine][b[0]]
    flat = np.concatenate(
        [
            (s[mine][a[0]] * nw + pos[rows_a]) * nw + a[1],
            (s[~mine][b[0]] * nw + b[1]) * nw + pos[cols_b],
        ]
    )
    H = np.bincount(flat, np.concatenate([a[2], b[2]]), minlength=(N + 1) * nw * nw)
    return H.reshape(N + 1, nw, nw)


def _rows(G: sp.coo_matrix, d: np.ndarray, stage, pos, AB, n: int, nw: int, N: int):
    """The rows ``G z ≤ d`` by stage, padded and scaled to a unit largest entry.

    Returns ``(D, d, mask, row_of, scale)`` per stage (see :class:`StageQP`), or
    ``None`` when a row is not stage-wise or cannot hold (``0 ≤ d < 0``).
    """
    k = G.shape[0]
    first = np.full(k, np.iinfo(np.int64).max)
    np.minimum.at(first, G.row, stage[G.col])
    moved = _expand(first[G.row], G.col, G.data, stage, pos, AB, n)
    if moved is None:
        return None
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


def _box_rows(lb, ub, size: int) -> list:
    """``z_i ≤ ub_i`` and ``−z_i ≤ −lb_i`` for the finite bounds, as rows."""
    rows = []
    for sign, b in ((1.0, ub), (-1.0, lb)):
        if b is not None:
            at = np.flatnonzero(np.isfinite(b))
            ones = (np.full(at.size, sign), (np.arange(at.size), at))
            rows.append(sp.coo_matrix(ones, shape=(at.size, size)))
    return rows


def _bounds(h, lb, ub) -> np.ndarray:
    """The right-hand sides of ``[G; box rows]`` (:func:`_box_rows`)."""
    parts = [] if h is None else [np.asarray(h, float)]
    for sign, b in ((1.0, ub), (-1.0, lb)):
        if b is not None:
            b = np.asarray(b, float)
            parts.append(sign * b[np.isfinite(b)])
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
    stage, pos, x_index, v_index, n = _locate(pred, N)
    if n == 0 or N < 3:  # no dynamics to sweep (a projection): nothing to gain
        return None
    nw = n + m
    A, B, const_ab = _dynamics(pred, N)
    AB = np.concatenate([A[0], B[0]], axis=1) if const_ab else np.concatenate([A, B], axis=2)
    H = _hessians(sp.coo_matrix(P), stage, pos, AB, n, nw, N)
    h = None if G is None else h
    rows = ([] if h is None else [sp.coo_matrix(G)]) + _box_rows(lb, ub, pred.size)
    Gall = sp.vstack(rows, format="coo") if rows else sp.coo_matrix((0, pred.size))
    dall = _bounds(h, lb, ub)
    grouped = _rows(Gall, dall, stage, pos, AB, n, nw, N)
    if H is None or grouped is None:
        return None
    D, d, mask, row_of, scale = grouped
    hlin = np.zeros((N + 1, nw))
    np.add.at(hlin, (stage, pos), np.asarray(q, float))
    const = const_ab and N > 2 and _constant(H) and _constant(D)
    H0, HN, D0, DN = H[0].copy(), H[N].copy(), D[0].copy(), D[N].copy()
    if const:
        H, D = H[1].copy(), D[1].copy()
    return StageQP(
        n,
        m,
        N,
        A[0] if const_ab else A,
        B[0] if const_ab else B,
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
        x_index,
        v_index,
        const,
        stage,
        pos,
    )

"""Where each variable of a trial QP sits in the stages, and the state a stage carries.

The stage-wise QP (:mod:`ilc_opt.qp.stages`) has stage variables
``w_t = (x̃_t, v_t)`` with the state ``x̃_t = (x_t, c_t, [v_{t-1}])``: the models'
states ``x_t``, the values ``c_t`` carried from stage ``t - 1``
(:class:`~ilc_opt.qp.stage_form.CarriedRows`, ``c_{t+1} = F_t w_t``) and, when the
form says ``carry``, the last input. The augmented dynamics::

    x̃_{t+1} = [A_t 0 0; F^x_t 0 0; 0 0 0] x̃_t + [B_t; F^v_t; I] v_t

(``F_t = [F^x_t F^v_t]`` the carried rows of stage ``t`` written in ``w_t``). A row
of stage ``t`` that reads a state of the next stage, ``x_{t+1}``, reads
``A_t x_t + B_t v_t`` instead (:meth:`Layout.in_stages`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from ilc_opt.errors import ParameterError
from ilc_opt.qp.stage_form import CarriedRows

__all__ = ["Layout", "by_stage"]


def by_stage(stage: np.ndarray, N: int) -> tuple[np.ndarray, np.ndarray, int]:
    """The rows sorted by stage (stable) and each one's rank in its stage, and the most
    rows a stage has (at least 1)."""
    order = np.argsort(stage, kind="stable")
    counts = np.bincount(stage, minlength=N + 1)
    rank = np.empty(stage.size, dtype=np.int64)
    rank[order] = np.arange(stage.size) - np.repeat(np.cumsum(counts) - counts, counts)
    return order, rank, max(int(counts.max(initial=0)), 1)


@dataclass
class Layout:
    """Where each entry of ``z`` sits in the stages, and the augmented dynamics (module
    docstring): ``n`` states, of which ``n_x`` the models', ``n_c`` carried values and,
    with ``memory``, ``m`` the last input."""

    stage: np.ndarray
    pos: np.ndarray
    x_index: np.ndarray
    v_index: np.ndarray
    n_x: int
    n_c: int
    n: int
    m: int
    memory: bool
    A: np.ndarray
    B: np.ndarray
    const_ab: bool
    slot: np.ndarray  # the position in c of each carried row

    @classmethod
    def of(cls, pred, N: int, memory: bool, carried: CarriedRows | None = None) -> Layout:
        """The layout of ``pred``'s variables over ``N`` stages."""
        m = pred.m
        blocks = [(mdl.n_states, off) for mdl, off in zip(pred._models, pred._offsets, strict=True)]
        n_x = sum(k for k, _ in blocks)
        slot, n_c = np.zeros(0, np.int64), 0
        if carried is not None and carried.stage.size:
            _, slot, n_c = by_stage(np.asarray(carried.stage, np.int64), N)
        n = n_x + n_c + (m if memory else 0)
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
        mats = [mdl.matrices(N)[:2] for mdl in pred._models]
        A, B, at = np.zeros((N, n, n)), np.zeros((N, n, m)), 0
        for Ak, Bk in mats:
            k = Ak.shape[-1]
            A[:, at : at + k, at : at + k], B[:, at : at + k] = Ak[:N], Bk[:N]
            at += k
        if memory:
            B[:, n - m :] = np.eye(m)
        const = bool(np.all(A == A[:1]) and np.all(B == B[:1]))
        lay = cls(stage, pos, x_index, v_index, n_x, n_c, n, m, memory, A, B, const, slot)
        if n_c:
            lay._carry(carried)
        return lay

    def _carry(self, carried: CarriedRows) -> None:
        """Fill in the rows ``c_{s+1} = F_s w_s`` of the augmented dynamics."""
        stage = np.asarray(carried.stage, np.int64)
        N = self.v_index.shape[0]
        if np.any((stage < 0) | (stage >= N)):
            raise ParameterError(
                f"CarriedRows: expected rows of stages 0 … {N - 1} (carried to the next), "
                f"got stages {sorted(set(stage[(stage < 0) | (stage >= N)].tolist()))[:5]}"
            )
        F = self.in_stages(sp.coo_matrix(carried.rows), stage)  # the models' rows only
        at = self.n_x + self.slot
        self.A[stage, at] = F[:, : self.n]
        self.B[stage, at] = F[:, self.n :]
        if N > 1:  # x_0 = 0: what A_0 reads is zero; stage 1's rows keep a constant model one
            self.A[0, self.n_x : self.n_x + self.n_c] = self.A[1, self.n_x : self.n_x + self.n_c]
        self.const_ab = bool(np.all(self.A == self.A[:1]) and np.all(self.B == self.B[:1]))
        self.__dict__.pop("AB", None)  # built again with the carried rows

    def reads(self, use: sp.coo_matrix, row_stage: np.ndarray, carried: CarriedRows):
        """``(row, position, weight)``: where rows of stage ``s + 1`` read the values
        carried from stage ``s`` (``use``: rows × carried rows)."""
        stage = np.asarray(carried.stage, np.int64)
        wrong = np.flatnonzero(row_stage[use.row] != stage[use.col] + 1)
        if wrong.size:
            i = use.row[wrong[0]]
            raise ParameterError(
                f"CarriedRows: expected a row of stage s + 1 to read values of stage s, got "
                f"row {i} of stage {row_stage[i]} reading stage {stage[use.col[wrong[0]]]}"
            )
        return use.row, self.n_x + self.slot[use.col], use.data

    @cached_property
    def AB(self) -> np.ndarray:
        """``[A_t B_t]``: ``(n, n + m)`` for a constant model, else ``(N, n, n + m)``."""
        if self.const_ab:
            return np.concatenate([self.A[0], self.B[0]], axis=1)
        return np.concatenate([self.A, self.B], axis=2)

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

    def in_stages(self, M: sp.coo_matrix, stage: np.ndarray) -> np.ndarray:
        """The rows of ``M`` written in the stage variables ``w`` of their stages ``(k, nw)``."""
        moved = self.expand(stage[M.row], M.col, M.data)
        dense = np.zeros((M.shape[0], self.n + self.m))
        np.add.at(dense, (M.row[moved[0]], moved[1]), moved[2])
        return dense

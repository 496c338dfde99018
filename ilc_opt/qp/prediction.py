"""Sparse lifted predictions: ``G Δu`` posed without the dense ``G``.

:class:`SparsePrediction` makes the states of each model over the trial QP
variables, tied to ``Δu`` by the dynamics as equality constraints, so every
matrix has O(N) non-zeros.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp

from ilc_opt.errors import ModelError
from ilc_opt.lifted.ltv import next_state_output
from ilc_opt.systems.linear import LinearModel
from ilc_opt.systems.realization import input_normal, transformed

__all__ = ["SparsePrediction"]


def _diagonal(blocks: np.ndarray) -> sp.csr_matrix:
    """Block-diagonal of a stack ``(K, rows, cols)``; a Kronecker product when the
    blocks are one repeated matrix (a constant model's broadcast view)."""
    if blocks.strides[0] == 0:
        return sp.kron(sp.eye(blocks.shape[0]), blocks[0], format="csr")
    return sp.block_diag(list(blocks), format="csr")


def _subdiagonal(blocks: np.ndarray, N: int, rows: int, cols: int) -> sp.csr_matrix:
    """``(N rows, N cols)`` sparse matrix with ``blocks[k]`` at block ``(k+1, k)``."""
    if N == 1:
        return sp.csr_matrix((rows, cols))
    body = _diagonal(blocks)
    body = sp.vstack([sp.csr_matrix((rows, (N - 1) * cols)), body])
    return sp.hstack([body, sp.csr_matrix((N * rows, cols))], format="csr")


def _same_dynamics(a: LinearModel, b: LinearModel) -> bool:
    """``True`` when ``a`` and ``b`` have the same ``A`` and ``B`` (so the same states)."""
    return (
        a.A.shape == b.A.shape
        and a.B.shape == b.B.shape
        and np.array_equal(a.A, b.A)
        and np.array_equal(a.B, b.B)
    )


class SparsePrediction:
    """Variables ``z = [Δu; X_1; X_2; ...]`` of a QP over one trial of ``N`` samples.

    ``Δu`` holds the ``m N`` input changes time-major; each registered model
    adds its states ``x(1) ... x(N)`` (time-major), bound to ``Δu`` by
    ``x(i+1) = A x(i) + B Δu(i)``, ``x(0) = 0``; models with equal ``A`` and
    ``B`` share one block of states. Each block's states are in the input-normal
    coordinates of its ``A``, ``B`` over the trial
    (``ilc_opt.systems.realization.input_normal``): the same predictions,
    a QP that the backends solve on badly scaled realisations (a transfer
    function's companion form).
    """

    def __init__(self, n_inputs: int, N: int, models: Sequence[LinearModel] = ()) -> None:
        self.m, self.N = n_inputs, N
        self._models: list[LinearModel] = []  # one per state block, in its coordinates
        self._offsets: list[int] = []
        self._transforms: list[np.ndarray | None] = []  # x = T x̃ of each block
        self._blocks: list[tuple[LinearModel, int, LinearModel]] = []  # given, block, as used
        self._maps: list[tuple[LinearModel, sp.csr_matrix]] = []
        self.size = n_inputs * N
        given: list[LinearModel] = []  # the first model of each block, as given
        for model in models:
            if any(model is known for known, _, _ in self._blocks):
                continue
            # Models with the same dynamics (e.g. one loop with outputs y and one with
            # outputs u_total) share one block of states: only C and D differ.
            block = next((i for i, known in enumerate(given) if _same_dynamics(known, model)), None)
            if block is None:
                block = len(given)
                given.append(model)
                self._transforms.append(input_normal(model, N))
                self._offsets.append(self.size)
                self.size += model.n_states * N
            T = self._transforms[block]
            used = model if T is None else transformed(model, T)
            if block == len(self._models):
                self._models.append(used)
            self._blocks.append((model, block, used))

    def _index(self, model: LinearModel) -> tuple[int, LinearModel]:
        """The block of ``model`` and the model in that block's coordinates."""
        for known, block, used in self._blocks:
            if known is model:
                return block, used
        raise ModelError("SparsePrediction: the model was not registered at construction")

    def output_map(self, model: LinearModel) -> sp.csr_matrix:
        """Sparse ``M`` with ``M z = G Δu``, the model's lifted output (eq 20 grid).

        Output ``c`` on its own samples ``y_c(r_c + k) = C̃_k[c] x(k) + D̃_k[c] Δu(k)``
        (:func:`~ilc_opt.lifted.ltv.shifted_output`), with ``x(k)`` stored in block ``k-1``:
        the grid is the model's own, whatever the other registered models'.
        Built once per model and kept.
        """
        for known, M in self._maps:
            if known is model:
                return M
        M = self._output_map(model)
        self._maps.append((model, M))
        return M

    def output_stages(self, model: LinearModel) -> np.ndarray:
        """The stage of each row of :meth:`output_map`: ``(N, p)``, sample ``k``, output ``c``.

        Row ``(k, c)`` reads ``x(k+1)`` alone when ``r_c ≥ 1`` (stage ``k + 1``, whose
        state it is), and ``x(k)``, ``Δu(k)``, ``x(k+1)`` when ``r_c = 0`` (stage ``k``,
        with ``x(k+1) = A x(k) + B Δu(k)``), as :meth:`output_map` writes it.
        """
        ahead = np.array([r >= 1 for r in model.relative_degrees], dtype=np.int64)
        return np.arange(self.N)[:, None] + ahead[None, :]

    def _output_map(self, model: LinearModel) -> sp.csr_matrix:
        i, model = self._index(model)
        N, n = self.N, model.n_states
        Cn, C0, D0 = next_state_output(model, N)
        # Outputs with r ≥ 1 read x(k+1) (stored block k) only, those with r = 0 read
        # x(k) (block k-1) and Δu(k): fewer non-zeros, and a better-conditioned QP than
        # writing every output through x(k) and Δu(k) (with which PIQP hit its
        # iteration limit on the rotor-limit QP of docs/tutorials/constraints.md).
        on_x = _diagonal(Cn)
        on_u = None
        if any(r == 0 for r in model.relative_degrees):
            on_x = on_x + _subdiagonal(C0[1:], N, *C0.shape[1:])
            on_u = _diagonal(D0)
        return self._assemble(i, on_x.tocsr(), on_u, N * model.n_outputs, n)

    def _assemble(self, i: int, on_x, on_u, rows: int, n: int) -> sp.csr_matrix:
        left = on_u if on_u is not None else sp.csr_matrix((rows, self.m * self.N))
        before = sp.csr_matrix((rows, self._offsets[i] - self.m * self.N))
        after = sp.csr_matrix((rows, self.size - self._offsets[i] - n * self.N))
        return sp.hstack([left, before, on_x, after], format="csr")

    def dynamics(self) -> sp.csr_matrix:
        """Equality rows ``x(i+1) − A x(i) − B Δu(i) = 0`` of every registered model."""
        N = self.N
        blocks = []
        for i, model in enumerate(self._models):
            n = model.n_states
            A, B = model.matrices(N)[:2]
            on_x = sp.eye(n * N) - _subdiagonal(A[1:], N, n, n)
            on_u = -_diagonal(B)
            blocks.append(self._assemble(i, on_x, on_u, n * N, n))
        if not blocks:
            return sp.csr_matrix((0, self.size))
        return sp.vstack(blocks, format="csr")

    def input_part(self, z: np.ndarray) -> np.ndarray:
        """``Δu`` as a ``(m, N)`` signal from a solution vector ``z``."""
        return z[: self.m * self.N].reshape(self.N, self.m).T

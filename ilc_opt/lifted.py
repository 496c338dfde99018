"""Lifted (supervector) form of a discrete model over one trial, paper eqs 18–20.

With relative degree ``r`` the inputs ``u(0) ... u(N-1)`` move the outputs
``y(r) ... y(N-1+r)``, so ``y = G u + (free response)`` with ``G`` square in
time and ``h_r = C A^(r-1) B`` on its block diagonal (eq 20)::

    G = [[h_r,       0,   ...,   0],
         [h_(r+1), h_r,   ...,   0],
         [  ...                   ],
         [h_(r+N-1), ...,      h_r]]

Lifted vectors stack time-major, ``[y(r); y(r+1); ...] = Y.T.reshape(-1)``.
:func:`lifted_matrix` builds the dense ``G`` (O(N²) memory, for small ``N``
and tests); :class:`LiftedOperator` applies ``G`` and ``Gᵀ`` by a forward and a
time-reversed simulation in O(N) time and memory.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse.linalg

from . import _ltv
from ._checks import as_signal, as_vector, positive_int
from ._sweep import StateSweep
from .errors import DimensionError
from .linear import LinearModel

__all__ = ["LiftedOperator", "from_lifted", "lifted_matrix", "to_lifted"]

# Largest lifted dimension for which the spectral norm is taken from a dense SVD.
_DENSE_NORM_MAX = 800


def to_lifted(signal: np.ndarray) -> np.ndarray:
    """Stack a ``(channels, N)`` signal time-major: ``[s(0); s(1); ...]``.

    Parameters
    ----------
    signal : array_like, shape (channels, N)
        One column per sample.

    Returns
    -------
    ndarray, shape (channels N,)
        ``signal.T.reshape(-1)``.
    """
    return np.asarray(signal).T.reshape(-1)


def from_lifted(vector: np.ndarray, channels: int) -> np.ndarray:
    """Inverse of :func:`to_lifted`: a lifted vector back to ``(channels, N)``.

    Parameters
    ----------
    vector : array_like, shape (channels N,)
        A time-major lifted vector ``[s(0); s(1); ...]``.
    channels : int
        Channels per sample; the length of ``vector`` must be a multiple of it.

    Returns
    -------
    ndarray, shape (channels, N)
        One column per sample.
    """
    vector = np.asarray(vector)
    if vector.ndim == 2 and vector.shape[1] == 1:  # a column, as ARPACK passes it
        vector = vector[:, 0]
    if vector.ndim != 1 or channels <= 0 or vector.size % channels:
        raise DimensionError(
            f"from_lifted: expected a 1-D vector whose length is a multiple of {channels}, "
            f"got shape {vector.shape}"
        )
    return vector.reshape(-1, channels).T


def lifted_matrix(model: LinearModel, N: int) -> np.ndarray:
    """The dense lifted matrix ``G`` of paper eq 20, shape ``(N p, N m)``.

    Block ``(i, j)`` is ``h_(r+i-j)`` for ``i >= j`` and zero above the
    diagonal, where ``h_k`` are the Markov parameters of ``model`` and ``r``
    its relative degree (the time convention of docs/conventions.md).

    Parameters
    ----------
    model : LinearModel
        A discrete model with ``m`` inputs and ``p`` outputs.
    N : int
        Samples per trial, positive.

    Returns
    -------
    ndarray, shape (N p, N m)
        ``G``, acting on time-major lifted inputs (:func:`to_lifted`).

    Raises
    ------
    ModelError
        When ``model`` is continuous.
    """
    model._require_discrete("lifted_matrix")
    N = positive_int(N, "N")
    r = model.relative_degree
    if model.is_time_varying:
        return _ltv.dense(model, N, r)
    p, m = model.n_outputs, model.n_inputs
    h = model.markov_parameters(r + N)
    lag = np.arange(N)[:, None] - np.arange(N)[None, :]
    blocks = np.where((lag >= 0)[:, :, None, None], h[r + np.clip(lag, 0, None)], 0.0)
    return blocks.transpose(0, 2, 1, 3).reshape(N * p, N * m)


class LiftedOperator:
    """Matrix-free ``G`` and ``Gᵀ`` of a discrete model over ``N`` samples.

    ``G @ v`` is a forward simulation from rest; ``Gᵀ @ w`` the adjoint
    simulation run backwards in time. Both are compiled CasADi sweeps, O(N)
    in time and memory.

    Parameters
    ----------
    model : LinearModel
        A discrete model.
    N : int
        Samples per trial.
    """

    def __init__(self, model: LinearModel, N: int) -> None:
        model._require_discrete("LiftedOperator")
        self.model = model
        self.N = positive_int(N, "N")
        self.r = r = model.relative_degree
        self._norm: float | None = None
        self._ltv = _ltv.TimeVaryingLifted(model, self.N, r) if model.is_time_varying else None
        if self._ltv is not None:
            return
        A, B, C = model.A, model.B, model.C
        # Output map onto the shifted samples: y(r+i) = C A^(r-1) x(i+1), because
        # the Markov parameters h_1 ... h_(r-1) vanish (see module docstring).
        self._Cr = C @ np.linalg.matrix_power(A, r - 1) if r >= 1 else C
        self._forward = StateSweep(A, B, self.N)
        self._adjoint = StateSweep(A.T, self._Cr.T, self.N)

    @property
    def shape(self) -> tuple[int, int]:
        """Shape of the lifted matrix, ``(N p, N m)``."""
        return (self.N * self.model.n_outputs, self.N * self.model.n_inputs)

    def matvec(self, v: np.ndarray) -> np.ndarray:
        """``G v`` for an input signal ``v`` shaped ``(m, N)``; returns ``(p, N)``.

        Parameters
        ----------
        v : array_like, shape (m, N)
            Input samples ``v(0) ... v(N-1)`` (1-D when ``m = 1``).

        Returns
        -------
        ndarray, shape (p, N)
            The response from rest on the output samples ``y(r) ... y(N-1+r)``.
        """
        v = as_signal(v, self.model.n_inputs, self.N, "v")
        if self._ltv is not None:
            return self._ltv.matvec(v)
        n = self.model.n_states
        X = self._forward(np.zeros(n), v)  # x(1) ... x(N)
        if self.r >= 1:
            return self._Cr @ X
        x = np.concatenate([np.zeros((n, 1)), X[:, :-1]], axis=1)  # x(0) ... x(N-1)
        return self.model.C @ x + self.model.D @ v

    def free_response(self, x0: np.ndarray) -> np.ndarray:
        """Outputs ``y(r) ... y(N-1+r)`` from initial state ``x0`` with zero input.

        Parameters
        ----------
        x0 : array_like, shape (n,)
            Initial state ``x(0)``.

        Returns
        -------
        ndarray, shape (p, N)
            The free response on the output samples of the time convention.
        """
        n = self.model.n_states
        x0 = as_vector(x0, n, "x0")
        if self._ltv is not None:
            return self._ltv.free_response(x0)
        X = self._forward(x0, np.zeros((self.model.n_inputs, self.N)))
        if self.r >= 1:
            return self._Cr @ X
        return self.model.C @ np.concatenate([x0[:, None], X[:, :-1]], axis=1)

    def rmatvec(self, w: np.ndarray) -> np.ndarray:
        """``Gᵀ w`` for an output signal ``w`` shaped ``(p, N)``; returns ``(m, N)``.

        The adjoint recursion ``λ(i) = Aᵀ λ(i+1) + (C A^(r-1))ᵀ w(i)`` runs from
        ``i = N-1`` down to 0 and ``(Gᵀ w)(j) = Bᵀ λ(j)``.

        Parameters
        ----------
        w : array_like, shape (p, N)
            An output-side signal on the samples ``y(r) ... y(N-1+r)`` (1-D
            when ``p = 1``), e.g. the error ``e``.

        Returns
        -------
        ndarray, shape (m, N)
            ``Gᵀ w`` as an input signal.
        """
        w = as_signal(w, self.model.n_outputs, self.N, "w")
        if self._ltv is not None:
            return self._ltv.rmatvec(w)
        n = self.model.n_states
        lam = self._adjoint(np.zeros(n), w[:, ::-1])[:, ::-1]
        if self.r >= 1:
            return self.model.B.T @ lam
        # r = 0: (Gᵀw)(j) = Dᵀ w(j) + Bᵀ μ(j) with μ(j) = λ(j+1), μ(N-1) = 0.
        mu = np.concatenate([lam[:, 1:], np.zeros((n, 1))], axis=1)
        return self.model.D.T @ w + self.model.B.T @ mu

    def as_linear_operator(self) -> scipy.sparse.linalg.LinearOperator:
        """A SciPy ``LinearOperator`` acting on lifted (time-major) vectors."""
        m, p = self.model.n_inputs, self.model.n_outputs
        return scipy.sparse.linalg.LinearOperator(
            self.shape,
            matvec=lambda x: to_lifted(self.matvec(from_lifted(x, m))),
            rmatvec=lambda x: to_lifted(self.rmatvec(from_lifted(x, p))),
            dtype=float,
        )

    def norm(self) -> float:
        """The largest singular value ``σ̄(G)`` (computed once, then cached).

        A dense SVD for small lifted sizes, otherwise ARPACK (``svds``) on the
        matrix-free operator, so no ``N × N`` matrix is formed.
        """
        if self._norm is None:
            if max(self.shape) <= _DENSE_NORM_MAX:
                G = lifted_matrix(self.model, self.N)
                self._norm = float(np.linalg.norm(G, 2))
            else:
                s = scipy.sparse.linalg.svds(
                    self.as_linear_operator(),
                    k=1,
                    which="LM",
                    return_singular_vectors=False,
                    v0=np.ones(min(self.shape)),  # deterministic start
                )
                self._norm = float(s[0])
        return self._norm

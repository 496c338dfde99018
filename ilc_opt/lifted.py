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
import scipy.fft
import scipy.optimize
import scipy.sparse.linalg

from . import _ltv
from ._checks import as_signal, as_vector, positive_int
from ._sweep import StateSweep
from .errors import DimensionError, ModelError, ParameterError
from .linear import LinearModel

__all__ = ["LiftedOperator", "from_lifted", "lifted_matrix", "to_lifted"]

# Largest lifted dimension for which the spectral norm is taken from a dense SVD.
_DENSE_NORM_MAX = 800
# Trial length from which constant models use the FFT convolution (measured: faster
# than the compiled sweeps from a few hundred samples on for n ≈ 10).
_FFT_MIN = 64
# Smallest lifted dimension for which a stable constant model's H∞ norm stands in for σ̄(G).
_HINF_MIN = 2_400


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


class _Convolution:
    """``y(i) = Σ_{j ≤ i} g_(i-j) v(j)`` and its transpose, by real FFTs."""

    def __init__(self, g: np.ndarray, N: int) -> None:
        self.N, self.L = N, scipy.fft.next_fast_len(2 * N - 1, real=True)
        self._gf = scipy.fft.rfft(g, n=self.L, axis=0)  # (L/2+1, p, m)

    def apply(self, v: np.ndarray) -> np.ndarray:
        vf = scipy.fft.rfft(v.T, n=self.L, axis=0)
        y = scipy.fft.irfft(np.einsum("fpm,fm->fp", self._gf, vf), n=self.L, axis=0)
        return np.ascontiguousarray(y[: self.N].T)

    def apply_transposed(self, w: np.ndarray) -> np.ndarray:
        # (Gᵀ w)(j) = Σ_{i ≥ j} g_(i-j)ᵀ w(i): a convolution of the time-reversed w.
        wf = scipy.fft.rfft(w[:, ::-1].T, n=self.L, axis=0)
        u = scipy.fft.irfft(np.einsum("fpm,fp->fm", self._gf, wf), n=self.L, axis=0)
        return np.ascontiguousarray(u[: self.N][::-1].T)


class LiftedOperator:
    """Matrix-free ``G`` and ``Gᵀ`` of a discrete model over ``N`` samples.

    Two implementations, chosen by ``method``:

    - ``"sweep"``: ``G @ v`` is a forward simulation from rest and ``Gᵀ @ w``
      the adjoint simulation run backwards in time, both compiled CasADi
      sweeps, O(N) time and memory; the only choice for time-varying models;
    - ``"fft"`` (constant models): ``G`` is a block Toeplitz convolution
      with the Markov parameters ``h_r ... h_(N-1+r)``, applied by FFT in
      O(N log N) time and O(N p m) memory. Faster for long trials, where the
      sweeps' per-sample interpreter cost dominates.

    ``"auto"`` takes ``"fft"`` for constant models from ``N = _FFT_MIN`` on.

    Parameters
    ----------
    model : LinearModel
        A discrete model.
    N : int
        Samples per trial.
    method : {"auto", "sweep", "fft"}
        The implementation.
    """

    def __init__(self, model: LinearModel, N: int, method: str = "auto") -> None:
        model._require_discrete("LiftedOperator")
        self.model = model
        self.N = positive_int(N, "N")
        self.r = r = model.relative_degree
        self._norm: float | None = None
        if method not in ("auto", "sweep", "fft"):
            raise ParameterError(f"method: expected 'auto', 'sweep' or 'fft', got {method!r}")
        if method == "fft" and model.is_time_varying:
            raise ModelError("LiftedOperator: method='fft' needs a time-invariant model")
        if method == "auto":
            method = "fft" if not model.is_time_varying and self.N >= _FFT_MIN else "sweep"
        self.method = method
        self._ltv = _ltv.TimeVaryingLifted(model, self.N, r) if model.is_time_varying else None
        self._fft = (
            _Convolution(model.markov_parameters(r + self.N)[r:], self.N)
            if method == "fft"
            else None
        )
        if self._ltv is not None:
            return
        A, C = model.A, model.C
        # Output map onto the shifted samples: y(r+i) = C A^(r-1) x(i+1), because
        # the Markov parameters h_1 ... h_(r-1) vanish (see module docstring).
        self._Cr = C @ np.linalg.matrix_power(A, r - 1) if r >= 1 else C
        self._sweeps: tuple[StateSweep, StateSweep] | None = None

    @property
    def _forward(self) -> StateSweep:
        return self._compiled()[0]

    @property
    def _adjoint(self) -> StateSweep:
        return self._compiled()[1]

    def _compiled(self) -> tuple[StateSweep, StateSweep]:
        # Built on first use: the FFT path needs them only for free responses.
        if self._sweeps is None:
            A, B = self.model.A, self.model.B
            self._sweeps = (StateSweep(A, B, self.N), StateSweep(A.T, self._Cr.T, self.N))
        return self._sweeps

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
        if self._fft is not None:
            return self._fft.apply(v)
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
        if self._fft is not None:
            return self._fft.apply_transposed(w)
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

        - small lifted sizes: a dense SVD (exact);
        - larger ones: ARPACK (``svds``) on the matrix-free operator, so no
          ``N × N`` matrix is formed;
        - long trials of a stable constant model (lifted size above
          ``_HINF_MIN``): the H∞ norm ``max_ω σ̄(G(e^{jω}))`` from a frequency
          sweep refined around its peak. It bounds ``σ̄(G)`` from above and
          the gap vanishes as ``N`` grows (the lifted Toeplitz operator tends
          to the system's Laurent operator), while ARPACK slows down on the
          clustered top of the spectrum of a long trial. The default gain
          ``1/σ̄²`` is then conservative by that gap.
        """
        if self._norm is None:
            if max(self.shape) <= _DENSE_NORM_MAX:
                G = lifted_matrix(self.model, self.N)
                self._norm = float(np.linalg.norm(G, 2))
            elif (
                max(self.shape) > _HINF_MIN
                and not self.model.is_time_varying
                and (np.max(np.abs(np.linalg.eigvals(self.model.A))) < 1.0)
            ):
                self._norm = hinf_norm(self.model)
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


def hinf_norm(model: LinearModel, grid: int = 2048) -> float:
    """``max_ω σ̄(C (e^{jω} I − A)⁻¹ B + D)`` of a stable constant discrete model.

    A sweep over ``grid`` frequencies in ``[0, π]``, then a bounded scalar
    search around the best one. The relative degree only multiplies the
    frequency response by ``e^{jωr}``, so this is also the norm of the
    shifted lifted system.

    Parameters
    ----------
    model : LinearModel
        Discrete, constant, with every eigenvalue of ``A`` inside the unit circle.
    grid : int
        Frequencies of the initial sweep.
    """
    model._require_discrete("hinf_norm")
    model._require_lti("hinf_norm")
    A, B, C, D = model.A, model.B, model.C, model.D
    lam, V = np.linalg.eig(A)
    VB, CV = np.linalg.solve(V, B), C @ V

    def gain(w: float) -> float:
        H = (CV / (np.exp(1j * w) - lam)) @ VB + D
        return float(np.linalg.norm(H, 2))

    if np.linalg.cond(V) > 1e8:  # defective: solve instead of diagonalising

        def gain(w: float) -> float:
            n = A.shape[0]
            H = C @ np.linalg.solve(np.exp(1j * w) * np.eye(n) - A, B) + D
            return float(np.linalg.norm(H, 2))

    ws = np.linspace(0.0, np.pi, grid)
    vals = np.array([gain(w) for w in ws])
    k = int(np.argmax(vals))
    lo, hi = ws[max(k - 1, 0)], ws[min(k + 1, grid - 1)]
    best = scipy.optimize.minimize_scalar(
        lambda w: -gain(w), bounds=(lo, hi), method="bounded", options={"xatol": 1e-12}
    )
    return max(float(vals[k]), -float(best.fun))

"""Lifted (supervector) form of a discrete model over one trial, paper eqs 18–20.

With relative degree ``r`` the inputs ``u(0) ... u(N-1)`` move the outputs
``y(r) ... y(N-1+r)``, so ``y = G u + (free response)`` with ``G`` square in
time and ``h_r = C A^(r-1) B`` on its block diagonal (eq 20)::

    G = [[h_r,       0,   ...,   0],
         [h_(r+1), h_r,   ...,   0],
         [  ...                   ],
         [h_(r+N-1), ...,      h_r]]

With several outputs each channel ``i`` has its own delay ``r_i``
(:attr:`LinearModel.relative_degrees`) and is tracked on
``y_i(r_i) ... y_i(N-1+r_i)``: row ``i`` of block ``g_k`` is row ``i`` of
``h_(r_i+k)``, and the block diagonal ``g_0`` is the decoupling matrix
(docs/conventions.md).

Lifted vectors stack time-major, ``[y(r); y(r+1); ...] = Y.T.reshape(-1)``.
:func:`lifted_matrix` builds the dense ``G`` (O(N²) memory, for small ``N``
and tests); :class:`LiftedOperator` applies ``G`` and ``Gᵀ`` by a forward and a
time-reversed simulation in O(N) time and memory, or by FFT.
"""

from __future__ import annotations

import functools
import os
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import scipy.sparse.linalg

from ilc_opt._checks import as_signal, as_vector, positive_float, positive_int, real_array
from ilc_opt.errors import DimensionError, ModelError, ParameterError
from ilc_opt.lifted import ltv, sigma
from ilc_opt.systems.linear import LinearModel, require_model

__all__ = [
    "LiftedOperator",
    "NormBound",
    "from_lifted",
    "lifted_matrix",
    "shifted_markov",
    "to_lifted",
]

NormBound = sigma.NormBound

# Trial length from which constant models use the FFT convolution (measured: faster
# than the compiled sweeps from a few hundred samples on for n ≈ 10).
_FFT_MIN = 64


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

    Raises
    ------
    ParameterError
        When ``signal`` is not real numbers (text, complex, ``None``).
    DimensionError
        When it is not 2-D, or ragged.
    """
    arr = real_array(signal, "to_lifted: signal")
    if arr.ndim != 2:
        raise DimensionError(
            f"to_lifted: expected a 2-D signal shaped (channels, N), got shape {arr.shape}"
        )
    return arr.T.reshape(-1)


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
    vector = real_array(vector, "from_lifted: vector")
    channels = positive_int(channels, "from_lifted: channels")
    if vector.ndim == 2 and vector.shape[1] == 1:  # a column, as ARPACK passes it
        vector = vector[:, 0]
    if vector.ndim != 1 or channels <= 0 or vector.size % channels:
        raise DimensionError(
            f"from_lifted: expected a 1-D vector whose length is a multiple of {channels}, "
            f"got shape {vector.shape}"
        )
    return vector.reshape(-1, channels).T


def _available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux ``MemAvailable``), or ``None``."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def shifted_markov(model: LinearModel, N: int) -> np.ndarray:
    """The blocks ``g_k`` of a constant model's ``G``: row ``i`` is that of ``h_(r_i+k)``.

    Parameters
    ----------
    model : LinearModel
        A discrete, time-invariant model with output delays ``r_i``
        (:attr:`~ilc_opt.LinearModel.relative_degrees`).
    N : int
        Blocks wanted, ``g_0 ... g_(N-1)``.

    Returns
    -------
    ndarray, shape (N, p, m)
        ``g_0`` is the decoupling matrix (the block diagonal of ``G``).
    """
    degrees = model.relative_degrees
    h = model.markov_parameters(N + max(degrees))
    if len(set(degrees)) == 1:
        return h[degrees[0] :]
    g = np.empty((N, model.n_outputs, model.n_inputs))
    for i, r in enumerate(degrees):
        g[:, i] = h[r : r + N, i]
    return g


def lifted_matrix(model: LinearModel, N: int) -> np.ndarray:
    """The dense lifted matrix ``G`` of paper eq 20, shape ``(N p, N m)``.

    Block ``(i, j)`` is ``g_(i-j)`` for ``i >= j`` and zero above the
    diagonal, where row ``c`` of ``g_k`` is row ``c`` of the Markov parameter
    ``h_(r_c+k)`` and ``r_c`` the delay of output ``c`` (the time convention
    of docs/conventions.md; :func:`shifted_markov`).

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
    ParameterError
        When ``model`` is ``None``, or ``G`` would not fit in the memory
        available (use :class:`LiftedOperator`, which needs O(N)).
    ModelError
        When ``model`` is continuous.
    """
    model = require_model(model, "lifted_matrix")
    N = positive_int(N, "N")
    p, m = model.n_outputs, model.n_inputs
    need, free = 8 * (N * p) * (N * m), _available_memory()
    if free is not None and need > free:
        raise ParameterError(
            f"lifted_matrix: G for N={N} ({N * p} × {N * m}) needs {need / 2**30:.3g} GiB, "
            f"more than the {free / 2**30:.3g} GiB of memory available; use LiftedOperator "
            f"(G v and Gᵀ w in O(N) memory) instead"
        )
    if model.is_time_varying:
        return ltv.dense(model, N)
    g = shifted_markov(model, N)
    # Block (i, j) is g[i - j]: windows over [0 ... 0, g_0 ... g_(N-1)] reversed in time.
    padded = np.concatenate([np.zeros((N - 1, p, m)), g])[::-1]
    windows = np.lib.stride_tricks.sliding_window_view(padded, N, axis=0)  # (N, p, m, N)
    return np.ascontiguousarray(windows[::-1].transpose(0, 1, 3, 2)).reshape(N * p, N * m)


def fast_length(n: int) -> int:
    """The smallest ``2^a 3^b 5^c ≥ n``: a length NumPy's FFT (pocketfft) transforms fast.

    The same lengths as ``scipy.fft.next_fast_len(n, real=True)``; NumPy's FFT
    is used so that a law on the matrix-free operator does not import SciPy
    (measured in one process: the same time per transform at N = 2000 and
    1e5, and bit-identical results).
    """
    best = 1 << max(0, (n - 1).bit_length())  # a power of two ≥ n
    five = 1
    while five < best:
        three = five
        while three < best:
            two = three
            while two < n:
                two *= 2
            best = min(best, two)
            three *= 3
        five *= 5
    return best


class _Convolution:
    """``y(i) = Σ_{j ≤ i} g_(i-j) v(j)`` and its transpose, by real FFTs."""

    def __init__(self, g: np.ndarray, N: int) -> None:
        self.N, self.L = N, fast_length(2 * N - 1)
        self._gf = np.fft.rfft(g, n=self.L, axis=0)  # (L/2+1, p, m)

    def apply(self, v: np.ndarray) -> np.ndarray:
        vf = np.fft.rfft(v.T, n=self.L, axis=0)
        y = np.fft.irfft(np.einsum("fpm,fm->fp", self._gf, vf), n=self.L, axis=0)
        return np.ascontiguousarray(y[: self.N].T)

    def apply_transposed(self, w: np.ndarray) -> np.ndarray:
        # (Gᵀ w)(j) = Σ_{i ≥ j} g_(i-j)ᵀ w(i): a convolution of the time-reversed w.
        wf = np.fft.rfft(w[:, ::-1].T, n=self.L, axis=0)
        u = np.fft.irfft(np.einsum("fpm,fp->fm", self._gf, wf), n=self.L, axis=0)
        return np.ascontiguousarray(u[: self.N][::-1].T)


class LiftedOperator:
    """Matrix-free ``G`` and ``Gᵀ`` of a discrete model over ``N`` samples.

    Two implementations, chosen by ``method``:

    - ``"sweep"``: ``G @ v`` is a forward simulation from rest and ``Gᵀ @ w``
      the adjoint simulation run backwards in time, both compiled CasADi
      sweeps of the shifted-output system (:mod:`ilc_opt.lifted.ltv`), O(N) time
      and memory; the only choice for time-varying models;
    - ``"fft"`` (constant models): ``G`` is a block Toeplitz convolution
      with the blocks ``g_0 ... g_(N-1)`` (:func:`shifted_markov`), applied
      by FFT in O(N log N) time and O(N p m) memory. Faster for long trials,
      where the sweeps' per-sample interpreter cost dominates.

    ``"auto"`` takes ``"fft"`` for constant models from ``N = _FFT_MIN`` on.
    Output channel ``i`` is on the samples ``y_i(r_i) ... y_i(N-1+r_i)``
    (its ``relative_degrees``).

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
        self.model = model = require_model(model, "LiftedOperator")
        self.N = positive_int(N, "N")
        self.relative_degrees = model.relative_degrees
        self._norm: float | None = None  # a value set here is used as given
        self._bound: sigma.NormBound | None = None
        self._estimate: float | None = None
        if method not in ("auto", "sweep", "fft"):
            raise ParameterError(f"method: expected 'auto', 'sweep' or 'fft', got {method!r}")
        if method == "fft" and model.is_time_varying:
            raise ModelError("LiftedOperator: method='fft' needs a time-invariant model")
        if method == "auto":
            method = "fft" if not model.is_time_varying and self.N >= _FFT_MIN else "sweep"
        self.method = method
        self._sweeps = ltv.SweepLifted(model, self.N)

    @functools.cached_property
    def _fft(self) -> _Convolution | None:
        """The FFT convolution of ``"fft"`` (else ``None``), built on first use: a law that
        needs only ``N`` (norm-optimal ILC's Riccati form) never computes the Markov
        parameters and their DFT (0.3 s at N = 1e5 on the Hummingbird loop)."""
        if self.method != "fft":
            return None
        return _Convolution(shifted_markov(self.model, self.N), self.N)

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
            The response from rest; row ``i`` on the samples
            ``y_i(r_i) ... y_i(N-1+r_i)``.
        """
        v = as_signal(v, self.model.n_inputs, self.N, "v")
        return self._fft.apply(v) if self._fft is not None else self._sweeps.matvec(v)

    def free_response(self, x0: np.ndarray) -> np.ndarray:
        """Outputs ``y_i(r_i) ... y_i(N-1+r_i)`` from initial state ``x0`` with zero input.

        Parameters
        ----------
        x0 : array_like, shape (n,)
            Initial state ``x(0)``.

        Returns
        -------
        ndarray, shape (p, N)
            The free response on the output samples of the time convention.
        """
        return self._sweeps.free_response(as_vector(x0, self.model.n_states, "x0"))

    def rmatvec(self, w: np.ndarray) -> np.ndarray:
        """``Gᵀ w`` for an output signal ``w`` shaped ``(p, N)``; returns ``(m, N)``.

        The adjoint recursion ``μ(j) = Aᵀ μ(j+1) + C̃ᵀ w(j+1)`` runs from
        ``j = N-1`` down to 0 and ``(Gᵀ w)(j) = D̃ᵀ w(j) + Bᵀ μ(j)``, with
        ``(C̃, D̃)`` the shifted output map (:func:`ilc_opt.lifted.ltv.shifted_output`).

        Parameters
        ----------
        w : array_like, shape (p, N)
            An output-side signal on the samples of the time convention (1-D
            when ``p = 1``), e.g. the error ``e``.

        Returns
        -------
        ndarray, shape (m, N)
            ``Gᵀ w`` as an input signal.
        """
        w = as_signal(w, self.model.n_outputs, self.N, "w")
        if self._fft is not None:
            return self._fft.apply_transposed(w)
        return self._sweeps.rmatvec(w)

    def _lifted_matvec(self, x: np.ndarray) -> np.ndarray:
        return to_lifted(self.matvec(from_lifted(x, self.model.n_inputs)))

    def _lifted_rmatvec(self, x: np.ndarray) -> np.ndarray:
        return to_lifted(self.rmatvec(from_lifted(x, self.model.n_outputs)))

    def as_linear_operator(self) -> scipy.sparse.linalg.LinearOperator:
        """A SciPy ``LinearOperator`` acting on lifted (time-major) vectors."""
        import scipy.sparse.linalg

        return scipy.sparse.linalg.LinearOperator(
            self.shape, matvec=self._lifted_matvec, rmatvec=self._lifted_rmatvec, dtype=float
        )

    def _circulant_bound(self) -> tuple[float, np.ndarray]:
        """``max_k σ̄(ĝ_k)`` over a DFT of length ``L ≥ 2N − 1`` of the blocks (constant
        models), and the sinusoid at the peak bin as a Lanczos start."""
        if self._fft is not None:  # its DFT has length fast_length(2N - 1)
            gf, L = self._fft._gf, self._fft.L
        else:
            L = 2 * self.N - 1
            gf = np.fft.rfft(shifted_markov(self.model, self.N), n=L, axis=0)
        return sigma.circulant_bound(gf), sigma.circulant_start(gf, L, self.N)

    def norm_bound(self) -> sigma.NormBound:
        """``σ̄(G)`` certified from both sides, computed once, then cached.

        ``value`` is never below the largest singular value of this ``G`` and
        at most 10 % above it (:func:`ilc_opt.lifted.sigma.certified_norm`): a dense SVD
        for small lifted sizes, otherwise Lanczos for a proven lower bound
        and, for the upper one, the block-circulant embedding of ``G`` (one
        FFT) or the finite-horizon bounded-real Riccati test.

        Returns
        -------
        NormBound
            ``value``, ``lower``, ``method`` and the work done.
        """
        if self._norm is not None and (self._bound is None or self._bound.value != self._norm):
            self._bound = sigma.NormBound(self._norm, 0.0, "given")
        if self._bound is None:
            self._bound = sigma.certified_norm(self)
            self._norm = self._bound.value
        return self._bound

    @property
    def known_bound(self) -> sigma.NormBound | None:
        """The bound :meth:`norm_bound` gives, if it costs nothing: once computed or given
        (:meth:`assume_norm`); ``None`` before (it is not computed here)."""
        return self.norm_bound() if self._norm is not None else None

    def assume_norm(self, value: float) -> None:
        """Use ``value`` as ``σ̄(G)`` from now on, instead of certifying it.

        For a bound the caller has proven, e.g. the system's H∞ norm
        ``max_ω σ̄(C (e^{jω} I − A)⁻¹ B + D)``, which bounds ``σ̄(G)`` for every
        ``N``: the certificate costs O(N) per Lanczos step, the bound nothing.
        A value below the true ``σ̄(G)`` voids the laws' convergence
        guarantees. :meth:`norm_bound` then reports the method ``"given"``.

        Parameters
        ----------
        value : float
            An upper bound on ``σ̄(G)``, positive.

        Raises
        ------
        ParameterError
            When ``value`` is not a positive number.
        """
        self._norm = positive_float(value, "value")

    def dense(self) -> np.ndarray:
        """This operator's lifted matrix ``G``, ``(N p, N m)`` (:func:`lifted_matrix`)."""
        return lifted_matrix(self.model, self.N)

    def norm_estimate(self) -> float:
        """``σ̄(G)`` estimated to Lanczos convergence, without a certificate (cached).

        For scales, not for guarantees: a step size that must keep the law
        monotone uses :meth:`norm` (:func:`ilc_opt.lifted.sigma.estimate_norm`).
        """
        if self._estimate is None:
            self._estimate = sigma.estimate_norm(self)
        return self._estimate

    def norm(self) -> float:
        """The certified ``σ̄(G)`` the laws use: never below the true one, at most 10 % above.

        See :meth:`norm_bound` for how it is obtained.
        """
        return self.norm_bound().value

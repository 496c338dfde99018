"""The causal norm-optimal ILC core: the Riccati gains and the per-trial sweeps, chunked.

For the relative-degree-0 system ``(A_i, B_i, C̃_i, D̃_i)`` on the input
samples (:func:`~ilc_opt.lifted.ltv.shifted_output`) and weights ``Q`` (error) and
``R`` (input change, ``S`` included), the trial-independent Riccati
recursion runs backwards from ``P(N) = 0`` (Amann, Owens, Rogers 1996, in
the LQ-tracking form with a cross term)::

    Ruu(i) = R + D̃ᵀ Q D̃ + Bᵀ P(i+1) B
    Sxu(i) = C̃ᵀ Q D̃ + Aᵀ P(i+1) B
    K(i)   = Ruu(i)⁻¹ Sxu(i)ᵀ
    P(i)   = C̃ᵀ Q C̃ + Aᵀ P(i+1) A − Sxu(i) K(i),

(with per-sample weights ``Q_i``, ``R_i`` in place of ``Q``, ``R``: a time-varying
recursion, the weights per-sample inputs of the step like ``A_i``, ``B_i``),
one sample per step of a CasADi function with an explicit Cholesky
factorisation of ``Ruu(i) = L Lᵀ`` (``m × m``; the pivots are returned, and a
pivot ``≤ 0`` is the loss of positive definiteness the error names), only the
upper triangle of ``P(i)`` computed, and passed from sample to sample (``P``
stays exactly symmetric, half the data per sample). The step runs in compiled fixed-size chunks
(:class:`~ilc_opt._jit.Chunked`). Each trial then runs two chunked sweeps (when the first
trial will compile them, :data:`SWEEP_TRIALS`, they are compiled in the background while the
Riccati recursion runs):
backwards from ``ξ(N) = 0``::

    g(i) = D̃ᵀ Q e_k(i) − S u_k(i) + Bᵀ ξ(i+1),     k(i) = Ruu(i)⁻¹ g(i)
    ξ(i) = Aᵀ ξ(i+1) + C̃ᵀ Q e_k(i) − K(i)ᵀ g(i),

and forwards from ``x(0) = 0``: ``Δu(i) = −K(i) x(i) + k(i)``,
``x(i+1) = A x(i) + B Δu(i)``, with the output change ``(G Δu)(i) = C̃ x(i) + D̃ Δu(i)``.

**Stationary tail.** For a constant model ``P(i)`` converges backwards to
the stationary solution, asymptotically geometrically. The recursion runs one
chunk at a time; with ``δ_j`` the largest change of ``P`` over chunk ``j`` and
``c = δ_j / δ_(j-1)``, once ``c < 1`` and the geometric extrapolation of the
change still to come, ``δ_j c / (1 − c)``, is at most ``TAIL_TOL · max |P|``
(:data:`TAIL_TOL` ``= 1e-14``), the earlier samples take the last ``K``,
``Ruu⁻¹`` (at once when ``δ_j = 0``). The extrapolation is an estimate, exact
for a constant rate of convergence; it asks for 1e-14 so that a rate still
settling errs far below the 1e-10 the tests hold the result to.
A loop whose Riccati closed loop has a spectral radius near 1 (a PID loop
with integrators: 0.9999973 on the Hummingbird) never meets it and every
sample is computed. Above 40 states the step is an MX graph of dense matrix
products instead of scalar SX operations (:func:`~ilc_opt.systems.sweep.symbols`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ilc_opt._jit import Chunked
from ilc_opt.errors import SolverError
from ilc_opt.systems.sweep import flat, sample_matrix, symbols

#: Relative change of ``P`` still to come, estimated, below which the stationary tail is taken.
TAIL_TOL = 1e-14
#: Trials the per-trial sweeps are counted for at the first one, towards
#: :data:`~ilc_opt._jit.COMPILE_AFTER`: a law runs them every trial, so a trial length
#: that compiles them by the second trial compiles them at the first, in the background
#: while the Riccati gains run, instead of stalling the second update.
SWEEP_TRIALS = 2


def cholesky_inverse(M) -> tuple:
    """``(L⁻¹, min pivot)`` of an explicit Cholesky ``M = L Lᵀ`` (lower triangle of ``M``),
    entry by entry (``M`` is ``m × m``, ``m`` the number of inputs): ``M⁻¹ = L⁻ᵀ L⁻¹``."""
    m = M.shape[0]
    L = [[0] * m for _ in range(m)]
    pivot = None
    for j in range(m):
        d = M[j, j] - sum((L[j][k] ** 2 for k in range(j)), 0)
        pivot = d if pivot is None else ca.fmin(pivot, d)
        L[j][j] = ca.sqrt(d)
        for i in range(j + 1, m):
            L[i][j] = (M[i, j] - sum((L[i][k] * L[j][k] for k in range(j)), 0)) / L[j][j]
    inv = [[0] * m for _ in range(m)]
    for c in range(m):  # L inv[:, c] = e_c, forwards
        for i in range(c, m):
            rest = sum((L[i][k] * inv[k][c] for k in range(c, i)), 0)
            inv[i][c] = ((1 if i == c else 0) - rest) / L[i][i]
    return ca.vertcat(*(ca.horzcat(*row) for row in inv)), pivot


def _symmetric(M):
    """The upper triangle of ``M`` mirrored (the lower one is never evaluated)."""
    return ca.triu(M) + ca.triu(M, False).T


def symmetric_symbol(sym: type, name: str, n: int) -> tuple:
    """``(v, P)``: a symmetric ``n × n`` symbol ``P`` read from the vector ``v``.

    For ``SX`` ``v`` holds the upper triangle (numpy's ``triu_indices`` order, half
    the data per sample); for ``MX`` all of ``P`` (column-major). :func:`packed`
    writes a matrix back in the same layout.
    """
    if sym is not ca.SX:
        v = sym.sym(name, n * n)
        return v, ca.reshape(v, n, n)
    upper = np.triu_indices(n)
    at = np.empty((n, n), dtype=int)
    at[upper] = np.arange(upper[0].size)
    at[upper[::-1]] = at[upper]  # the mirror
    v = ca.SX.sym(name, upper[0].size)
    return v, ca.reshape(v[at.T.reshape(-1).tolist()], n, n)  # column-major


def packed(M, sym: type):
    """A symmetric ``M`` (only its upper triangle read) in :func:`symmetric_symbol`'s layout."""
    if sym is not ca.SX:
        return ca.vec(_symmetric(M))
    i, j = np.triu_indices(M.shape[0])
    return ca.vec(M)[(j * M.shape[0] + i).tolist()]  # column-major positions


def unpacked(v: np.ndarray, n: int) -> np.ndarray:
    """The ``n × n`` matrix of a vector in :func:`symmetric_symbol`'s layout (numpy)."""
    if v.size == n * n:
        return v.reshape(n, n).T
    P = np.zeros((n, n))
    P[np.triu_indices(n)] = v
    return P + np.triu(P, 1).T


class RiccatiCore:
    """Riccati gains (once) and the per-trial sweeps of causal norm-optimal ILC.

    Parameters
    ----------
    A, B, Ct, Dt : ndarray
        Per-sample ``(N, n, n)``, ``(N, n, m)``, ``(N, p, n)``, ``(N, p, m)``
        (broadcast views for a constant model).
    Q, R : ndarray
        ``(p, p)`` error weight and ``(m, m)`` input-change weight (``R + S``), or
        per sample ``(N, p, p)`` and ``(N, m, m)``: then ``Q_i``, ``R_i`` replace ``Q``,
        ``R`` at sample ``i`` of the recursion and of the backward sweep (a time-varying
        Riccati recursion; they are per-sample inputs of the steps, as ``A_i``, ``B_i``
        are of a time-varying model, and there is no stationary tail).
    S : ndarray or None
        The input weight, ``(m, m)`` or ``(N, m, m)``, for the ``− S u_k`` term of the
        backward sweep.
    varying : bool
        Whether the matrices change per sample (else those of sample 0 are
        compiled into the steps).
    jit : bool, optional
        As :class:`~ilc_opt._jit.Chunked`.

    Raises
    ------
    SolverError
        When ``Ruu(i)`` is not positive definite at some sample.
    """

    def __init__(self, A, B, Ct, Dt, Q, R, S, varying: bool, jit: bool | None = None) -> None:
        self.N = A.shape[0]
        self.n, self.m, self.p = A.shape[-1], B.shape[-1], Ct.shape[1]
        self.Q, self.R, self.S, self.varying, self.jit = Q, R, S, varying, jit
        self._data = [flat(M) for M in (A, B, Ct, Dt)] if varying else []
        #: Per-sample weights ``"q"``, ``"r"``: data rows ``(N, size²)`` after the model's.
        self._weights = {k: flat(W) for k, W in (("q", Q), ("r", R)) if np.ndim(W) == 3}
        #: Samples ``0 ... tail-1`` take the stationary gains (0: every sample computed).
        self.tail = 0
        self._const = [M[0] for M in (A, B, Ct, Dt)]
        self._backward, self._forward = self._sweeps()
        self._trials = 0
        for sweep in (self._backward, self._forward):  # compiled while the gains run
            sweep.prefetch(SWEEP_TRIALS * self.N)
        self.K, self.Rinv = self._gains()

    # -- the Riccati recursion ------------------------------------------------
    def _matrices(self, sym: type) -> tuple[list, list]:
        """``(A, B, C̃, D̃)`` of one step (symbols of one data row, or constants) and the symbols."""
        n, m, p = self.n, self.m, self.p
        if not self.varying:
            return [ca.DM(M) for M in self._const], []
        dims = ((n, n), (n, m), (p, n), (p, m))
        syms = [sym.sym(k, r * c) for k, (r, c) in zip("abcd", dims, strict=True)]
        return [sample_matrix(v, r, c) for v, (r, c) in zip(syms, dims, strict=True)], syms

    def _weight(self, sym: type, key: str, size: int, syms: list, data: list) -> tuple:
        """``Q`` or ``R`` of one step: a constant, or (per sample) a symbol appended to
        ``syms`` with its data rows appended to ``data``."""
        if key not in self._weights:
            return ca.DM(self.Q if key == "q" else self.R), syms, data
        v = sym.sym(key.upper(), size * size)
        return sample_matrix(v, size, size), [*syms, v], [*data, self._weights[key]]

    def _gains(self) -> tuple[np.ndarray, np.ndarray]:
        n, m, N = self.n, self.m, self.N
        sym = symbols(n)
        (A, B, Ct, Dt), syms = self._matrices(sym)
        Pv, P = symmetric_symbol(sym, "P", n)
        Q, syms, series = self._weight(sym, "q", self.p, syms, self._data)
        R, syms, series = self._weight(sym, "r", m, syms, series)
        PB = ca.mtimes(P, B)
        Ruu = R + ca.mtimes([Dt.T, Q, Dt]) + ca.mtimes(B.T, PB)
        Sxu = ca.mtimes([Ct.T, Q, Dt]) + ca.mtimes(A.T, PB)
        Linv, pivot = cholesky_inverse(Ruu)
        K, Rinv = ca.mtimes(Linv.T, ca.mtimes(Linv, Sxu.T)), ca.mtimes(Linv.T, Linv)
        P_prev = ca.mtimes([Ct.T, Q, Ct]) + ca.mtimes([A.T, P, A]) - ca.mtimes(Sxu, K)
        step = ca.Function(
            "riccati_step", [Pv, *syms], [packed(P_prev, sym), ca.vec(K), ca.vec(Rinv), pivot]
        )
        run = Chunked(step, jit=self.jit)
        # One chunk per call, so that no P(i) of more than a chunk is ever held.
        K, Rinv = np.empty((N, m * n)), np.empty((N, m * m))
        P, end, last = np.zeros(Pv.numel()), N, None
        while end > 0:
            size = min(run.chunk, end)
            data = [M[end - size : end] for M in series]
            Ps, Kc, Rc, piv = run(data, size, P, reverse=True, planned=N if end == N else 0)
            self._check(piv, end - size)
            K[end - size : end], Rinv[end - size : end] = Kc, Rc
            end -= size
            delta = float(np.max(np.abs(Ps[0] - P)))
            P = Ps[0]
            if self.varying or self._weights:
                continue
            c = delta / last if last else np.inf
            rest = delta * c / (1 - c) if c < 1 else np.inf  # the change still to come
            if end and (delta == 0 or rest <= TAIL_TOL * np.abs(P).max()):
                K[:end], Rinv[:end] = Kc[0], Rc[0]
                self.tail = end
                break
            last = delta
        return K, Rinv

    def _check(self, pivots: np.ndarray, offset: int) -> None:
        bad = np.flatnonzero(~(pivots[:, 0] > 0))
        if len(bad):
            raise SolverError(
                f"NormOptimalILC: the Riccati sweep lost positive definiteness at sample "
                f"{offset + int(bad[-1])} of N={self.N} (Ruu pivot {pivots[bad[-1], 0]:.3g})"
            )

    # -- the per-trial sweeps -------------------------------------------------
    def _sweeps(self) -> tuple[Chunked, Chunked]:
        n, m, p = self.n, self.m, self.p
        sym = symbols(n)
        (A, B, Ct, Dt), syms = self._matrices(sym)
        Q, qsyms, _ = self._weight(sym, "q", p, syms, [])
        xi, e, kv, rv = sym.sym("xi", n), sym.sym("e", p), sym.sym("K", m * n), sym.sym("Ri", m * m)
        K, Rinv = ca.reshape(kv, m, n), ca.reshape(rv, m, m)
        g = ca.mtimes([Dt.T, Q, e]) + ca.mtimes(B.T, xi)
        back_in = [xi, e, kv, rv, *qsyms]
        if self.S is not None:
            w = sym.sym("Su", m)
            back_in.insert(2, w)
            g = g - w
        xi_prev = ca.mtimes(A.T, xi) + ca.mtimes([Ct.T, Q, e]) - ca.mtimes(K.T, g)
        back = ca.Function("feedforward_step", back_in, [xi_prev, ca.mtimes(Rinv, g)])
        x, kff = sym.sym("x", n), sym.sym("k", m)
        du = -ca.mtimes(K, x) + kff
        change = ca.mtimes(Ct, x) + ca.mtimes(Dt, du)  # (G Δu)(i), on the lifted grid
        fwd_in = [x, kv, kff, *syms]
        fwd = ca.Function("state_step", fwd_in, [ca.mtimes(A, x) + ca.mtimes(B, du), du, change])
        return Chunked(back, jit=self.jit), Chunked(fwd, jit=self.jit)

    def step(self, e: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(Δu*, G Δu*)``, ``(m, N)`` and ``(p, N)``, for the error ``e`` ``(p, N)`` and the
        last input ``u`` ``(m, N)``; ``G Δu*`` is the forward sweep's own output
        ``C̃(i) x(i) + D̃(i) Δu(i)`` (no separate product with ``G``)."""
        N, n = self.N, self.n
        planned = SWEEP_TRIALS * N if self._trials == 0 else N
        self._trials += 1
        if self.S is None:
            extra = []
        else:  # − S u_k per sample
            extra = [(self.S @ u).T if self.S.ndim == 2 else np.einsum("tab,bt->ta", self.S, u)]
        ins = [e.T, *extra, self.K, self.Rinv, *self._data]
        if "q" in self._weights:  # Q_i per sample, after the model's rows
            ins.append(self._weights["q"])
        _, k = self._backward(ins, N, np.zeros(n), reverse=True, planned=planned)
        _, du, change = self._forward([self.K, k, *self._data], N, np.zeros(n), planned=planned)
        return du.T, change.T

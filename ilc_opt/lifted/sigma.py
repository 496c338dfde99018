"""A certified ``σ̄(G)``: never below the largest singular value of ``G``, at most 10 % above.

The step-size guarantees of the gradient laws hold for ``β < 2/σ̄(G)²``, so the
``σ̄`` they use must not be an estimate from below (a resonance missed by a
frequency grid made the default step diverge) nor a loose bound (a pole radius
of ``1 − 1e-5`` made an H∞ bound 60 times ``σ̄`` at ``N = 2500``).
:func:`certified_norm` returns ``value`` with ``σ̄ ≤ value ≤ 1.1 σ̄``, both
sides proven for the trial length in use:

- **Lower bound**, by Golub–Kahan–Lanczos bidiagonalisation of the matrix-free
  operator from a seeded random start, with full reorthogonalisation: the
  largest Ritz value is ``‖G x‖ / ‖x‖`` for the Ritz vector ``x``, evaluated
  once more by a product with ``G``, so ``σ̄ ≥ lower``.
- **Upper bound**, by one of
  - a dense SVD when the lifted size is small (exact);
  - the *circulant bound* (constant models): ``G`` is the leading block of the
    block circulant of size ``L ≥ 2N − 1`` built from its blocks
    ``g_0 ... g_(N-1)``, whose norm is ``max_k σ̄(ĝ(2πk/L))`` over the DFT of
    the blocks; so ``σ̄(G) ≤ max_k σ̄(ĝ_k)`` exactly, whatever lies between the
    frequencies. Tight once the trial is long against the impulse response;
  - the *finite-horizon bounded-real test* (any model): ``σ̄(G) < γ`` iff the
    Riccati recursion, from ``X_N = 0``,
    ``M_k = [A_k B_k]ᵀ X_(k+1) [A_k B_k] + [C̃_k D̃_k]ᵀ [C̃_k D̃_k]``,
    ``V_k = γ² I − M_k^uu ≻ 0``, ``X_k = M_k^xx + M_k^xu V_k⁻¹ M_k^ux``,
    keeps every ``V_k`` positive definite (completing the square in
    ``Σ ‖z_k‖² − γ² ‖u_k‖²`` with ``x_0 = 0``; Green & Limebeer, *Linear
    Robust Control*, 1995, the finite-horizon discrete bounded-real lemma).
    A passing ``γ`` is an upper bound, a failing one a lower bound, so a
    few tests bracket ``σ̄`` to within 10 % whatever Lanczos found.

The certified values carry a relative margin of ``1e-9`` for rounding.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ilc_opt._checks import safe_norm
from ilc_opt.errors import SolverError
from ilc_opt.lifted.ltv import shifted_output

if TYPE_CHECKING:
    from ilc_opt.lifted.operator import LiftedOperator

#: Largest lifted dimension whose σ̄ is taken from a dense SVD (exact). Measured with one
#: BLAS thread: 1.7 ms at this size against 0.5-4.7 ms for the matrix-free path, 12 ms
#: against 0.6 ms at 320.
DENSE_NORM_MAX = 160
#: The certified ``value`` is at most this factor above ``σ̄`` (10 %).
TIGHTNESS = 1.1
#: Relative margin added to every certified upper bound, for rounding.
ROUNDING = 1e-9
#: Relative Ritz residual at which Lanczos counts as converged.
LANCZOS_TOL = 1e-4
#: Memory for the Lanczos basis, bytes.
LANCZOS_MEMORY = 256 * 2**20


@dataclass(frozen=True)
class NormBound:
    """A certified bracket of ``σ̄(G)`` for one trial length.

    Attributes
    ----------
    value : float
        The upper bound the laws use: ``σ̄(G) ≤ value ≤ 1.1 σ̄(G)``.
    lower : float
        A proven lower bound, ``lower ≤ σ̄(G)``.
    method : str
        How ``value`` was certified: ``"dense SVD"``, ``"circulant bound"``,
        ``"bounded-real Riccati"`` or ``"given"`` (set by the user).
    iterations : int
        Lanczos steps taken (0 for a dense SVD).
    riccati_tests : int
        Bounded-real tests run.
    seconds : float
        Wall time of the certification.
    """

    value: float
    lower: float
    method: str
    iterations: int = 0
    riccati_tests: int = 0
    seconds: float = 0.0

    def __str__(self) -> str:
        return f"σ̄(G) ≤ {self.value:.6g} ({self.method}; σ̄ ≥ {self.lower:.6g})"

    def info(self) -> dict:
        """The bound as plain numbers and strings, for ``UpdateResult.info``."""
        return {"sigma_max": self.value, "sigma_lower": self.lower, "sigma_method": self.method}


class _Lanczos:
    """Golub–Kahan–Lanczos bidiagonalisation of ``G`` with full reorthogonalisation."""

    def __init__(
        self, op: LiftedOperator, steps: int, start: np.ndarray | None = None, seed: int = 0
    ) -> None:
        self.op = op
        rows, cols = op.shape
        self.V = np.empty((steps + 1, cols))
        self.U = np.empty((steps, rows))
        self.alpha, self.beta = np.zeros(steps), np.zeros(steps + 1)
        v = np.random.default_rng(seed).standard_normal(cols)
        v /= np.linalg.norm(v)
        if start is not None and np.linalg.norm(start) > 0:  # a guess, plus every direction
            v = start / np.linalg.norm(start) + 0.1 * v
        self.V[0] = v / np.linalg.norm(v)
        self.k = 0  # steps done
        self.sigma, self.residual, self.exhausted = 0.0, np.inf, False
        self._y = np.ones(1)

    def _G(self, x: np.ndarray) -> np.ndarray:
        return self.op._lifted_matvec(x)

    def step(self) -> None:
        j, U, V = self.k, self.U, self.V
        u = self._G(V[j]) - (self.beta[j] * U[j - 1] if j else 0.0)
        for _ in range(2):  # classical Gram–Schmidt, twice
            u -= U[:j].T @ (U[:j] @ u)
        self.alpha[j] = a = np.linalg.norm(u)
        U[j] = u / a if a > 0 else 0.0
        w = self.op._lifted_rmatvec(U[j]) - a * V[j]
        for _ in range(2):
            w -= V[: j + 1].T @ (V[: j + 1] @ w)
        self.beta[j + 1] = b = np.linalg.norm(w)
        V[j + 1] = w / b if b > 0 else 0.0
        self.k = k = j + 1
        Bk = np.diag(self.alpha[:k]) + np.diag(self.beta[1:k], 1)
        P, s, Qt = np.linalg.svd(Bk)
        self.sigma, self._y = float(s[0]), Qt[0]
        # Gᵀ U z = V Bᵀ z + β_(k+1) z_k v_(k+1): the top triplet's residual is β_(k+1) |z_k|.
        self.residual = float(b * abs(P[-1, 0]))
        scale = max(self.sigma, np.finfo(float).tiny)
        self.exhausted = a <= 1e-14 * scale or b <= 1e-14 * scale or k == len(self.U)

    @property
    def converged(self) -> bool:
        return self.exhausted or self.residual <= LANCZOS_TOL * self.sigma

    def verified(self) -> float:
        """``‖G x‖ / ‖x‖`` for the top Ritz vector ``x``: a lower bound on ``σ̄`` by construction."""
        x = self.V[: self.k].T @ self._y
        return safe_norm(self._G(x)) / safe_norm(x)


def circulant_bound(gf: np.ndarray) -> float:
    """``max_k σ̄(ĝ_k)`` over DFT bins ``gf`` shaped ``(bins, p, m)``.

    Exact singular values only where the Frobenius norm (an upper bound per
    bin) exceeds the best lower bound found (the largest column norm).
    """
    fro = np.sqrt(np.sum(np.abs(gf) ** 2, axis=(1, 2)))
    if min(gf.shape[1:]) == 1:
        return float(fro.max())
    low = float(np.sqrt(np.sum(np.abs(gf) ** 2, axis=1)).max())
    cand = gf[fro > low]
    return max(low, float(np.linalg.norm(cand, 2, axis=(1, 2)).max()) if len(cand) else low)


def circulant_start(gf: np.ndarray, L: int, N: int) -> np.ndarray:
    """A guess of the top right singular vector of ``G``: the sinusoid at the peak bin.

    For a trial long against the impulse response the top singular vectors
    of ``G`` are close to ``Re(v e^(jω t))`` at the frequency ``ω = 2πk/L`` of
    the largest ``σ̄(ĝ_k)`` and its top right singular vector ``v``; Lanczos
    started there needs one or two steps where a random start needs several.
    Returned as a lifted (time-major) vector of ``N m`` values.
    """
    fro = np.sum(np.abs(gf) ** 2, axis=(1, 2))  # σ̄² ≤ fro ≤ min(p, m) σ̄² per bin
    cand = np.flatnonzero(fro >= fro.max() / min(gf.shape[1:]))
    k = int(cand[np.argmax(np.linalg.norm(gf[cand], 2, axis=(1, 2)))])
    v = np.linalg.svd(gf[k])[2][0].conj()
    return np.real(np.outer(np.exp(2j * np.pi * k * np.arange(N) / L), v)).reshape(-1)


def bounded_real(op: LiftedOperator, gamma: float) -> bool:
    """``True`` iff the bounded-real Riccati recursion proves ``σ̄(G) < gamma`` (module docstring).

    A constant model stops once ``X_k`` is stationary (every earlier step then
    repeats the last one). ``V_k`` must stay positive definite with a margin
    of ``1e-12 γ²``, so a pass is never claimed at rounding level.
    """
    model, N = op.model, op.N
    n, m = model.n_states, model.n_inputs
    varying = model.is_time_varying
    if varying:
        A, B = model.matrices(N)[:2]
        Ct, Dt = shifted_output(model, N)
        Phis = np.concatenate([A, B], axis=2)
        Zs = np.concatenate([Ct, Dt], axis=2)
        ZZs = np.einsum("kpa,kpb->kab", Zs, Zs)
    else:
        Ct, Dt = shifted_output(model)
        Phi = np.hstack([model.A, model.B])
        Z = np.hstack([Ct, Dt])
        ZZ = Z.T @ Z
    g2, eye, margin = gamma * gamma, np.eye(m), 1e-12 * gamma * gamma
    PhiT = Phi.T.copy() if not varying else None
    X = np.zeros((n, n))
    for k in range(N - 1, -1, -1):
        if varying:
            Phi, ZZ = Phis[k], ZZs[k]
            PhiT = Phi.T
        M = PhiT @ (X @ Phi)
        M += ZZ
        if m == 1:  # V is a number: no factorisation
            v = g2 - M[n, n]
            if not v > margin:
                return False
            c = M[:n, n]
            X_next = M[:n, :n] + np.outer(c, c / v)
        else:
            try:
                Lc = np.linalg.cholesky((g2 - margin) * eye - M[n:, n:])
            except np.linalg.LinAlgError:
                return False
            S = np.linalg.solve(Lc, M[n:, :n])
            X_next = M[:n, :n] + S.T @ S
        if k % 64 == 0:  # every so often: rounding drift, overflow, a stationary X
            X_next = 0.5 * (X_next + X_next.T)
            if not np.all(np.isfinite(X_next)):
                return False
            if not varying and np.max(np.abs(X_next - X)) <= 1e-15 * np.max(np.abs(X_next)):
                return True  # stationary: every earlier step repeats this one
        X = X_next
    return True


def estimate_norm(op: LiftedOperator, steps: int = 60) -> float:
    """``σ̄(G)`` estimated by Lanczos run to convergence (or ``steps``): no certificate.

    For scales that need a good value rather than a bound (e.g. the proximal
    weight of the sequential QPs); a dense SVD for small lifted sizes.

    Parameters
    ----------
    op : LiftedOperator
        The lifted operator of one trial length.
    steps : int
        The most Lanczos steps.
    """
    if max(op.shape) <= DENSE_NORM_MAX:
        return float(np.linalg.norm(op.dense(), 2))
    guess = op._circulant_bound()[1] if not op.model.is_time_varying else None
    lan = _Lanczos(op, int(min(steps, min(op.shape))), guess)
    while True:
        lan.step()
        if lan.converged:
            return lan.sigma


def certified_norm(op: LiftedOperator) -> NormBound:
    """``σ̄(G)`` of ``op`` certified from both sides (module docstring).

    Parameters
    ----------
    op : LiftedOperator
        The lifted operator of one trial length.

    Returns
    -------
    NormBound
        ``value`` with ``σ̄ ≤ value ≤ 1.1 σ̄``, a proven ``lower`` bound and the
        method that certified ``value``.
    """
    start = time.perf_counter()
    if max(op.shape) <= DENSE_NORM_MAX:
        s = float(np.linalg.norm(op.dense(), 2))
        return NormBound(s * (1 + ROUNDING), s, "dense SVD", seconds=time.perf_counter() - start)
    upper, guess = op._circulant_bound() if not op.model.is_time_varying else (np.inf, None)
    steps = int(min(60, max(2, LANCZOS_MEMORY // (8 * sum(op.shape)))))
    lan = _Lanczos(op, steps, guess)
    while True:
        lan.step()
        if upper <= TIGHTNESS * lan.sigma or lan.converged:
            break
    lower = min(lan.verified(), lan.sigma)
    if upper <= TIGHTNESS * lower:
        return NormBound(
            upper * (1 + ROUNDING), lower, "circulant bound", lan.k, 0, time.perf_counter() - start
        )
    # Bracket σ̄ by bounded-real tests: a pass is an upper bound, a failure a lower one.
    tests, factor = 0, 1.01 if lan.converged else TIGHTNESS / (1 + 1e-6)
    while True:
        gamma = factor * lower
        tests += 1
        if bounded_real(op, gamma):
            value = min(gamma, upper) * (1 + ROUNDING)
            return NormBound(
                value, lower, "bounded-real Riccati", lan.k, tests, time.perf_counter() - start
            )
        lower, factor = gamma, TIGHTNESS / (1 + 1e-6)
        if tests > 200:  # σ̄ grew by 1.1^200 over the Lanczos value: not a finite operator
            raise SolverError(f"σ̄(G): no bounded-real certificate up to {gamma:.3g}")

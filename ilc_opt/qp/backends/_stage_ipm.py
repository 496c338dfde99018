"""A primal-dual interior-point method for a :class:`~ilc_opt.qp.stages.StageQP`, one Riccati
sweep per iteration.

The inequalities ``D_t w_t ≤ d_t`` get slacks ``s ≥ 0`` and multipliers
``λ ≥ 0``. With ``Σ = λ / s``, each Newton step of Mehrotra's
predictor–corrector method (Nocedal & Wright, *Numerical Optimization*, 2nd
ed., §16.6 and §14.2) is the equality-constrained QP::

    min  Σ_t ½ Δw_tᵀ (H_t + D_tᵀ Σ_t D_t) Δw_t + g_tᵀ Δw_t
    s.t. Δx_{t+1} = A_t Δx_t + B_t Δv_t,  Δx_0 = 0,
    g = r_d + Dᵀ((λ r_p − r_c) / s),
    r_d = H w + h + Dᵀ λ,  r_p = D w + s − d,  r_c = s λ − σ μ,

solved by a Riccati recursion (backwards, ``P_N = H̃_N``)::

    Huu = H̃uu + Bᵀ P B,   Hux = H̃ux + Bᵀ P A,   K = −Huu⁻¹ Hux,
    P_t = H̃xx + Aᵀ P A + Huxᵀ K,

then ``k_t = −Huu⁻¹ (g_u + Bᵀ p_{t+1})``, ``p_t = g_x + Aᵀ p_{t+1} + K_tᵀ (g_u + Bᵀ p_{t+1})``
and a forward pass ``Δv_t = K_t Δx_t + k_t``. The two solves of an iteration
(predictor, corrector) share one factorisation. The iterate always meets the
dynamics (``x`` moves by ``Δx``), so optimality is measured by the reduced
gradient ``ρ_t = r_{d,u}(t) + B_tᵀ λ^x_{t+1}`` (``λ^x_t = r_{d,x}(t) + A_tᵀ λ^x_{t+1}``,
the costates), the inequality residual ``r_p`` and the gap ``sᵀλ``.

Every sweep is a per-stage CasADi step run in compiled chunks
(:class:`~ilc_opt._jit.Chunked`): a constant model and constant stage
matrices are compiled into the steps (their structural zeros cost nothing),
so an iteration costs O(N) with a small constant and no full-length
function is built. Stages ``0`` and ``N`` are done in numpy.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ilc_opt._jit import Chunked
from ilc_opt.lifted.riccati import cholesky_inverse, packed, symmetric_symbol, unpacked
from ilc_opt.qp.stages import StageQP

__all__ = ["IPM_DEFAULTS", "StageIPM"]

#: Tolerances and iteration limit of :class:`StageIPM` (on the scaled problem: unit
#: largest Hessian entry and row coefficients): those the constrained laws give PIQP
#: (``PIQP_DEFAULTS``, its ``eps_abs``, ``eps_rel`` and a duality gap of 1e-10). The
#: random cases of ``qp_battery`` took 6-16 iterations; a run at the limit (an
#: infeasible problem) goes to PIQP.
IPM_DEFAULTS = {
    "eps_abs": 1e-8,
    "eps_rel": 1e-9,
    "eps_gap_abs": 1e-10,
    "eps_gap_rel": 1e-10,
    "max_iter": 40,
}

#: Largest ``Σ`` above which each corrector step is refined once (below it the step's
#: stationarity is already at rounding; above it the large ``Σ`` of the active rows
#: amplifies rounding in ``Δw``, and without refinement the reduced gradient stalls near
#: 1e-7 on the rotor-limit QP of the benchmark).
REFINE_ABOVE = 1e6

#: The least slack and multiplier of the starting point (on the scaled problem). The
#: start of Nocedal & Wright (§16.6, floor 1) with this floor took 6-16 iterations on
#: the random cases of ``qp_battery`` and 11-12 on the benchmark's rotor-limit QP over
#: four trials at N = 2000 and 10 000, where unit multipliers took 13 and multipliers
#: scaled to the objective 11-19 (they crawled from an infeasible start).
START_FLOOR = 1e-2

#: Samples a step runs before it is compiled (:class:`~ilc_opt._jit.Chunked`): fewer
#: than the sweeps' 100 000, as each solve runs every step some ten times. On the
#: benchmark's rotor-limit QP (15 states) the three steps compile in about 3 s; a
#: trial at N = 2000 then takes 0.16 s against 0.65 s interpreted, so with
#: :data:`PLANNED_ITERATIONS` a run at N ≥ 1700 is compiled from its first
#: factorisation, shorter ones after a few trials (N = 400: the sixth).
COMPILE_AFTER = 20_000

#: Factorisations a run is counted as when its first is made: a run compiles its
#: factorisation step at once when it will pass :data:`COMPILE_AFTER`, rather than
#: part way through.
PLANNED_ITERATIONS = 12

#: Fraction of the step to the boundary of ``s, λ > 0`` taken.
TAU = 0.995


class _Steps:
    """The four per-stage CasADi steps of one problem structure, chunked."""

    def __init__(self, qp: StageQP) -> None:
        n, m, nw = qp.n, qp.m, qp.n + qp.m
        nc = qp.d.shape[1]
        S = ca.SX
        varying_ab = qp.A.ndim == 3
        ab_syms = []
        if varying_ab:  # A_t, B_t on the union of their patterns
            self.ab_pattern = tuple(union_pattern(M[1 : qp.N]) for M in (qp.A, qp.B))
            ab_syms = [
                S.sym(name, len(at[0])) for name, at in zip("ab", self.ab_pattern, strict=True)
            ]
            A, B = (
                _on(S, shape, at, sym)
                for shape, at, sym in zip(((n, n), (n, m)), self.ab_pattern, ab_syms, strict=True)
            )
        else:
            A, B = _sparse(qp.A), _sparse(qp.B)
        hd_syms = []
        if qp.const:
            # Rows equal up to sign (the two sides of a band) enter H̃ once, with their Σ summed.
            self.lead = _leaders(qp.D)
            nc = int(self.lead.max()) + 1
            H, D = _sparse(qp.H), _sparse(qp.D[np.unique(self.lead, return_index=True)[1]])
        else:
            # Per stage: the rows equal up to sign in every interior stage likewise, and H_t,
            # D_t on the union of their patterns (their zeros cost nothing either).
            self.lead, self.keep, self.pattern = interior_structure(qp)
            nc = int(self.lead.max()) + 1
            hd_syms = [S.sym(name, len(at[0])) for name, at in zip("HD", self.pattern, strict=True)]
            H, D = (
                _on(S, shape, at, sym)
                for shape, at, sym in zip(((nw, nw), (nc, nw)), self.pattern, hd_syms, strict=True)
            )
        P, Pm = symmetric_symbol(S, "P", n)  # the upper triangle: half the data per sample
        sig = S.sym("sigma", nc)
        Ht = H + ca.mtimes([D.T, ca.diag(sig), D])
        PA, PB = ca.mtimes(Pm, A), ca.mtimes(Pm, B)
        Huu = Ht[n:, n:] + ca.mtimes(B.T, PB)
        Hux = Ht[n:, :n] + ca.mtimes(B.T, PA)
        Linv, pivot = cholesky_inverse(Huu)
        Kneg, Rinv = ca.mtimes(Linv.T, ca.mtimes(Linv, Hux)), ca.mtimes(Linv.T, Linv)
        P_prev = Ht[:n, :n] + ca.mtimes(A.T, PA) - ca.mtimes(Hux.T, Kneg)
        P_prev = packed(P_prev, S)
        factor = ca.Function(
            "ipm_factor",
            [P, sig, *hd_syms, *ab_syms],
            [P_prev, ca.vec(-Kneg), ca.vec(Rinv), pivot],
        )
        p, g, kv, rv = S.sym("p", n), S.sym("g", nw), S.sym("K", m * n), S.sym("Ri", m * m)
        K, Ri = ca.reshape(kv, m, n), ca.reshape(rv, m, m)
        gu = g[n:] + ca.mtimes(B.T, p)
        back = ca.Function(
            "ipm_back",
            [p, g, kv, rv, *ab_syms],
            [g[:n] + ca.mtimes(A.T, p) + ca.mtimes(K.T, gu), -ca.mtimes(Ri, gu), gu],
        )
        x, k = S.sym("x", n), S.sym("k", m)
        v = ca.mtimes(K, x) + k
        fwd = ca.Function(
            "ipm_forward", [x, kv, k, *ab_syms], [ca.mtimes(A, x) + ca.mtimes(B, v), v]
        )
        run = lambda f: Chunked(f, compile_after=COMPILE_AFTER)  # noqa: E731
        self.factor, self.back, self.forward = run(factor), run(back), run(fwd)

    def data(self, qp: StageQP) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """The per-stage data of the steps: ``H_t`` and ``D_t`` (its leading rows), and
        ``A_t``, ``B_t``, of the interior stages on their patterns, ``(N-1, nnz)`` each;
        none of those that are constants of the steps."""
        hd, ab, N = [], [], qp.N
        if not qp.const:
            H, D = qp.H[1:N], qp.D[1:N][:, self.keep]
            hd = [H[:, r, c] for (r, c), H in zip(self.pattern, (H, D), strict=True)]
        if qp.A.ndim == 3:
            ab = [M[1:N][:, r, c] for (r, c), M in zip(self.ab_pattern, (qp.A, qp.B), strict=True)]
        return [np.ascontiguousarray(a) for a in hd], [np.ascontiguousarray(a) for a in ab]


def interior_structure(qp: StageQP) -> tuple[np.ndarray, np.ndarray, tuple]:
    """``(lead, keep, pattern)`` of the interior stages of a ``qp`` whose stage matrices vary:
    the leading row (up to sign, in every stage) of each row of ``D_t``, the leading rows,
    and the union of the patterns of ``H_t`` and of ``D_t``'s leading rows, each
    ``(rows, cols)`` in CasADi's (column-major) order."""
    D = qp.D[1 : qp.N]
    lead = _leaders(np.moveaxis(D, 1, 0).reshape(D.shape[1], -1))
    keep = np.unique(lead, return_index=True)[1]
    return lead, keep, (union_pattern(qp.H[1 : qp.N]), union_pattern(D[:, keep]))


def union_pattern(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(rows, cols)`` of the entries of a stack ``(T, r, c)`` non-zero in some matrix, in
    CasADi's (column-major) order; one entry at least (a step input of no data is refused)."""
    cols, rows = np.nonzero(np.any(M != 0, axis=0).T)
    if not rows.size:
        rows, cols = np.zeros(1, np.int64), np.zeros(1, np.int64)
    return rows, cols


def _on(S, shape: tuple[int, int], at: tuple[np.ndarray, np.ndarray], values) -> ca.SX:
    """A matrix of ``shape`` whose non-zeros at ``at`` (column-major) are ``values``."""
    return S(ca.Sparsity.triplet(*shape, at[0].tolist(), at[1].tolist()), values)


def _sparse(M: np.ndarray) -> ca.DM:
    """``M`` as a CasADi constant with its zeros structural (skipped in products)."""
    cols, rows = np.nonzero(M.T)  # column-major, CasADi's order of the non-zeros
    pattern = ca.Sparsity.triplet(M.shape[0], M.shape[1], rows.tolist(), cols.tolist())
    return ca.DM(pattern, M[rows, cols])


def _leaders(D: np.ndarray) -> np.ndarray:
    """For each row of ``D``, the index of the distinct row (up to sign) it equals."""
    lead, kept = np.empty(len(D), dtype=np.int64), []
    for j, row in enumerate(D):
        k = next(
            (i for i, r in enumerate(kept) if np.array_equal(r, row) or np.array_equal(r, -row)),
            None,
        )
        if k is None:
            k = len(kept)
            kept.append(row)
        lead[j] = k
    return lead


class StageIPM:
    """Mehrotra's predictor–corrector method on a :class:`StageQP` (module docstring).

    Parameters
    ----------
    qp : StageQP
        The problem (its stage matrices and dynamics fix the compiled steps).
    steps : _Steps, optional
        The compiled steps of an earlier problem of the same structure.
    **settings
        :data:`IPM_DEFAULTS` overrides.
    """

    def __init__(self, qp: StageQP, steps: _Steps | None = None, **settings) -> None:
        self.qp = qp
        self.settings = {**IPM_DEFAULTS, **settings}
        self.steps = _Steps(qp) if steps is None else steps
        N = qp.N
        self._hd, self._ab = self.steps.data(qp)
        self.iterations = 0
        #: Samples the run's factorisations are counted as, at the first (``Chunked``).
        self._planned = PLANNED_ITERATIONS * N

    def _B(self, t: int) -> np.ndarray:
        return self.qp.B if self.qp.B.ndim == 2 else self.qp.B[t]

    def _tilde(self, t: int, sigma: np.ndarray) -> np.ndarray:
        H, D = self.qp.stage_matrix("H", t), self.qp.stage_matrix("D", t)
        return H + D.T @ (sigma[t][:, None] * D)

    # -- one factorisation and its solves ------------------------------------------
    def factor(self, sigma: np.ndarray) -> tuple | None:
        """Gains ``(K, Rinv, Rinv_0)`` of ``Σ`` ``(N+1, nc)``; ``None`` if a pivot is ``≤ 0``."""
        N, n, m = self.qp.N, self.qp.n, self.qp.m
        run = self.steps.factor
        K, Rinv = np.empty((N - 1, m * n)), np.empty((N - 1, m * m))
        P, end = self._tilde(N, sigma)[:n, :n][np.triu_indices(n)], N - 1
        merged = sigma[1:N]
        lead = self.steps.lead
        if lead is not None:
            merged = np.zeros((N - 1, int(lead.max()) + 1))
            for j, k in enumerate(lead):
                merged[:, k] += sigma[1:N, j]
        data = [merged, *self._hd, *self._ab]
        while end > 0:  # one chunk per call: no P(t) of more than a chunk is held
            size = min(run.chunk, end)
            chunk = [a[end - size : end] for a in data]
            # A run's factorisations count at its first: the compile is decided then.
            planned = self._planned if end == N - 1 else 0
            Ps, Kc, Rc, piv = run(chunk, size, P, reverse=True, planned=planned)
            self._planned = 0
            if not np.all(piv[:, 0] > 0):
                return None
            K[end - size : end], Rinv[end - size : end] = Kc, Rc
            P, end = Ps[0], end - size
        B0, P1 = self._B(0), unpacked(P, n)
        Huu0 = self._tilde(0, sigma)[n:, n:] + B0.T @ P1 @ B0
        try:
            L = np.linalg.cholesky(Huu0)
        except np.linalg.LinAlgError:
            return None
        Li = np.linalg.inv(L)
        return K, Rinv, Li.T @ Li

    def solve(self, gains: tuple, g: np.ndarray) -> np.ndarray:
        """``Δw`` ``(N+1, nw)`` of the Newton QP with gradient ``g`` ``(N+1, nw)``."""
        qp, N, n = self.qp, self.qp.N, self.qp.n
        K, Rinv, R0 = gains
        p, k, _ = self.steps.back([g[1:N], K, Rinv, *self._ab], N - 1, g[N, :n], reverse=True)
        B0 = self._B(0)
        v0 = -R0 @ (g[0, n:] + B0.T @ p[0])
        x1 = B0 @ v0
        x, v = self.steps.forward([K, k, *self._ab], N - 1, x1)
        dw = np.zeros((N + 1, n + qp.m))
        dw[0, n:], dw[1, :n], dw[2:, :n], dw[1:N, n:] = v0, x1, x, v
        return dw

    def reduced_gradient(self, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(ρ, λ^x)``: the gradient ``r`` ``(N+1, nw)`` along the dynamics, ``(N, m)`` per
        input, and the costates ``(N, n)`` of ``x_1 … x_N``."""
        N, n, m = self.qp.N, self.qp.n, self.qp.m
        zero = [np.zeros(m * n), np.zeros(m * m)]
        lam, _, rho = self.steps.back([r[1:N], *zero, *self._ab], N - 1, r[N, :n], reverse=True)
        rho0 = r[0, n:] + self._B(0).T @ lam[0]
        return np.vstack([rho0, rho]), np.vstack([lam, r[N, :n]])

    # -- the method -------------------------------------------------------------------
    def run(self) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, bool] | None:
        """``(w, λ, costates, converged)`` from Mehrotra's start (module docstring);
        ``None`` when the first factorisation fails. A run that overflows (an
        infeasible problem drives ``Σ`` past any float) stops unconverged."""
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            return self._run()

    def _run(self):
        qp, cfg = self.qp, self.settings
        mask = qp.mask
        count = max(int(mask.sum()), 1)
        apply = qp.apply
        gains = self.factor(mask.astype(float))
        if gains is None:
            return None
        w = self.solve(gains, qp.h)
        Hw = apply("H", w)
        if not mask.any():  # no inequality: that Newton step (Σ = 0) is the optimum
            rho, costates = self.reduced_gradient(Hw + qp.h)
            ok = _amax(rho) <= cfg["eps_abs"] + cfg["eps_rel"] * max(_amax(Hw), _amax(qp.h))
            return w, np.zeros_like(qp.d), costates, ok
        # Nocedal & Wright's start (§16.6): slacks shifted positive, unit multipliers,
        # then their affine-scaling step taken whole and its magnitudes floored.
        Dw = apply("D", w)
        s = np.where(mask, qp.d - Dw, 1.0)
        s = s + max(-1.5 * float(s[mask].min(initial=0.0)), 0.0)
        s = np.where(mask, s + 0.5 * float(s[mask].mean()), 1.0)
        lam = mask * 1.0
        gains = self.factor(np.where(mask, lam / s, 0.0))
        if gains is None:
            return None
        r_d = Hw + qp.h + apply("D", lam, transpose=True)
        r_p = np.where(mask, Dw + s - qp.d, 0.0)
        _, ds, dl = self._newton(gains, r_d, r_p, s, lam, s * lam)
        s = np.where(mask, np.maximum(np.abs(s + ds), START_FLOOR), 1.0)
        lam = np.where(mask, np.maximum(np.abs(lam + dl), START_FLOOR), 0.0)
        converged = False
        costates = None
        for it in range(int(cfg["max_iter"])):
            self.iterations = it
            Dw = apply("D", w)
            Hw = apply("H", w)
            Dl = apply("D", lam, transpose=True)
            r_d = Hw + qp.h + Dl
            r_p = np.where(mask, Dw + s - qp.d, 0.0)
            mu = float(np.sum(s * lam)) / count
            if not (np.isfinite(mu) and np.all(np.isfinite(w))):
                break
            scale_p = max(_amax(Dw), _amax(np.where(mask, qp.d, 0.0)), _amax(s))
            size = max(abs(float(np.sum(w * Hw))), abs(float(np.sum(w * qp.h))))
            if (
                _amax(r_p) <= cfg["eps_abs"] + cfg["eps_rel"] * scale_p
                and mu * count <= cfg["eps_gap_abs"] + cfg["eps_gap_rel"] * size
            ):  # only then the sweep for the reduced gradient
                rho, costates = self.reduced_gradient(r_d)
                scale_d = max(_amax(Hw), _amax(qp.h), _amax(Dl))
                if _amax(rho) <= cfg["eps_abs"] + cfg["eps_rel"] * scale_d:
                    converged = True
                    break
            sigma = np.where(mask, lam / s, 0.0)
            gains = self.factor(sigma)
            if gains is None:
                break
            step = self._newton(gains, r_d, r_p, s, lam, s * lam)
            a = _step_length(s, lam, step[1], step[2], mask)
            mu_aff = float(np.sum((s + a * step[1]) * (lam + a * step[2]))) / count
            centre = (mu_aff / mu) ** 3 if mu > 0 else 0.0
            r_c = s * lam + step[1] * step[2] - centre * mu
            dw, ds, dl = self._newton(
                gains,
                r_d,
                r_p,
                s,
                lam,
                np.where(mask, r_c, 0.0),
                refine=int(sigma.max() > REFINE_ABOVE),
            )
            a = min(1.0, TAU * _step_length(s, lam, ds, dl, mask, bare=True))
            w, s, lam = (
                w + a * dw,
                np.where(mask, s + a * ds, 1.0),
                np.where(mask, lam + a * dl, 0.0),
            )
        self.iterations += 1
        return w, lam, costates, converged

    def _newton(
        self, gains, r_d, r_p, s, lam, r_c, refine=0
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        qp = self.qp
        g = r_d + qp.apply("D", np.where(qp.mask, (lam * r_p - r_c) / s, 0.0), transpose=True)
        dw = self.solve(gains, g)
        ds = np.where(qp.mask, -r_p - qp.apply("D", dw), 0.0)
        dl = np.where(qp.mask, (-r_c - lam * ds) / s, 0.0)
        for _ in range(refine):
            # The stationarity the step leaves, solved for again (slacks and complementarity
            # hold by construction): the large Σ of active rows amplifies rounding in dw.
            left = (
                r_d
                + qp.apply("H", dw)
                + qp.apply("D", lam + dl, transpose=True)
                - qp.apply("D", lam, transpose=True)
            )
            ddw = self.solve(gains, left)
            dds = np.where(qp.mask, -qp.apply("D", ddw), 0.0)
            ddl = np.where(qp.mask, -lam * dds / s, 0.0)
            dw, ds, dl = dw + ddw, ds + dds, dl + ddl
        return dw, ds, dl


def _amax(a: np.ndarray) -> float:
    return float(np.abs(a).max(initial=0.0))


def _step_length(s, lam, ds, dl, mask, bare: bool = False) -> float:
    """The largest ``α`` (``≤ 1`` unless ``bare``) keeping ``s + α ds``, ``λ + α dl ≥ 0``."""
    alpha = np.inf if bare else 1.0
    for v, dv in ((s, ds), (lam, dl)):
        ratio = np.divide(-v, dv, out=np.full(v.shape, np.inf), where=mask & (dv < 0))
        alpha = min(alpha, float(ratio.min(initial=np.inf)))
    return alpha

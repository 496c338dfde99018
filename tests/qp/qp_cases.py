"""Constrained-ILC update problems for the QP tests, and their optima solved apart from ilc-opt.

A case is one update of :class:`~ilc_opt.ConstrainedNormOptimalILC`: the law's data
(model, ``Q``, ``R``, bounds) and the last trial (``u``, ``e``, ``y``, a logged signal).
The next input minimises

    J(Δu) = Q ‖e − G Δu‖² + R ‖Δu‖²,   u_{k+1} = u + Δu,

under ``u_min ≤ u_{k+1} ≤ u_max``, ``|u_{k+1}(t+1) − u_{k+1}(t)| ≤ du_max``,
``y_min ≤ y + G Δu ≤ y_max``, ``lower ≤ s + G_s Δu ≤ upper`` and, in the cases of
:func:`rate_case`, ``|Δ_t (s + G_s Δu)| ≤ rate`` (a signal's rate limit).

:func:`random_case` makes a case feasible by construction: it draws a smooth input
``u*`` and puts every bound at or a little beyond what ``u*`` reaches, so ``Δu = u* − u``
is feasible while the unconstrained optimum, further away, is not. It draws the cases of
``ilc-opt benchmark-qp``'s battery (the same draws in the same order), so the tests and
the benchmark speak of the same problems.

Both references pose ``J`` for Clarabel's conic interface directly (neither goes through
ilc-opt's QP code, nor through qpsolvers): :func:`dense_reference` in ``Δu`` alone with the
dense lifted ``G``; :func:`sparse_reference` in ``[Δu; x(1..N)]`` with the dynamics
``x(t+1) = A x(t) + B Δu(t)`` as equality rows, written from ``A, B, C, D``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import clarabel
import numpy as np
import scipy.sparse as sp

import ilc_opt as ilc

#: The bounds a case may have: input, input rate, output, logged signal.
KINDS = ("u", "du", "y", "s")


@dataclass
class Case:
    """One constrained update: the law's data and the last trial's."""

    seed: int
    model: ilc.LinearModel
    Q: float
    R: float
    bounds: ilc.Bounds
    u: np.ndarray
    e: np.ndarray
    y: np.ndarray
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    u_star: np.ndarray | None = None  # a feasible next input (random cases)

    @property
    def N(self) -> int:
        return self.u.shape[1]

    @property
    def signal(self) -> ilc.SignalConstraint | None:
        return self.bounds.signal_bounds[0] if self.bounds.signal_bounds else None

    def law_kwargs(self) -> dict:
        """The keywords of :class:`~ilc_opt.ConstrainedNormOptimalILC` after ``Q`` and ``R``."""
        return {"bounds": self.bounds}

    def describe(self) -> str:
        m = self.model
        return f"seed={self.seed} n={m.n_states} m={m.n_inputs} p={m.n_outputs} N={self.N}"

    @cached_property
    def G(self) -> np.ndarray:
        return ilc.lifted_matrix(self.model, self.N)

    @cached_property
    def G_signal(self) -> np.ndarray | None:
        return None if self.signal is None else ilc.lifted_matrix(self.signal.model, self.N)


def _lifted(G: np.ndarray, du: np.ndarray, rows: int) -> np.ndarray:
    """``G Δu`` for ``Δu`` shaped ``(m, N)``, as a signal ``(rows, N)``."""
    return (G @ ilc.to_lifted(du)).reshape(-1, rows).T


def _smooth(rng: np.random.Generator, rows: int, N: int, scale: float) -> np.ndarray:
    """``scale Σ_k (a_k sin 2πkt/N + b_k cos 2πkt/N) / k`` over five harmonics, ``a_k, b_k``
    standard normal per row (drawn harmonic by harmonic)."""
    k = np.arange(1, 6)
    a, b = np.moveaxis(rng.standard_normal((5, 2, rows)) / k[:, None, None], 1, 0)
    phase = 2 * np.pi * np.outer(k, np.arange(N)) / N
    return scale * (a.T @ np.sin(phase) + b.T @ np.cos(phase))


def random_case(seed: int, N_max: int = 300) -> Case:
    """The case of ``seed``, drawn in this order: ``n ∈ [2, 6]``, ``m, p ∈ {1, 2}``; ``N``
    log-uniform in ``[20, N_max]``; a random ``A`` scaled to a spectral radius in
    ``[0.5, 0.99]`` or ``1 − 10^[-4, -2]`` (a PID loop with integrators), ``B``, ``C``;
    ``Q = 10^[-1, 3]``, ``Q/R = 10^[0, 6]``; smooth ``u``, ``u*``, ``y``, ``e``; the signal
    model (``A``, ``B`` and a random ``C_s``, ``D_s``) and ``s``; which bounds are present
    (each with probability 0.6, at least one); each bound at the extreme ``u*`` reaches
    or, with probability ½, up to 20 % of the range beyond (the rate up to 20 % above).
    """
    rng = np.random.default_rng(seed)
    n, m, p = (int(rng.integers(*span)) for span in ((2, 7), (1, 3), (1, 3)))
    N = int(np.exp(rng.uniform(np.log(20), np.log(max(N_max, 20)))))
    A = rng.standard_normal((n, n))
    radius = rng.uniform(0.5, 0.99) if rng.random() < 0.5 else 1 - 10 ** rng.uniform(-4, -2)
    A *= radius / max(abs(np.linalg.eigvals(A)))
    B, C = rng.standard_normal((n, m)), rng.standard_normal((p, n))
    model = ilc.LinearModel(A, B, C, None, 0.01)
    Q = float(10 ** rng.uniform(-1, 3))
    R = Q / float(10 ** rng.uniform(0, 6))
    u = _smooth(rng, m, N, 0.1)
    du = _smooth(rng, m, N, 1.0)  # u* = u + du is feasible
    y, e = _smooth(rng, p, N, 1.0), _smooth(rng, p, N, 3.0)
    signal = ilc.LinearModel(A, B, rng.standard_normal((m, n)), rng.standard_normal((m, m)), 0.01)
    s = _smooth(rng, m, N, 1.0)
    has = dict(zip(KINDS, rng.random(4) < 0.6, strict=True))
    if not any(has.values()):
        has[KINDS[rng.integers(4)]] = True

    def band(v: np.ndarray) -> tuple[float, float]:
        wider = [rng.choice([0.0, rng.uniform(0, 0.2)]) * (np.ptp(v) or 1.0) for _ in "lu"]
        return float(v.min() - wider[0]), float(v.max() + wider[1])

    kw: dict = {}
    if has["u"]:
        kw["u_min"], kw["u_max"] = band(u + du)
    if has["du"]:
        kw["du_max"] = float(np.abs(np.diff(u + du, axis=1)).max() * (1 + rng.uniform(0, 0.2)))
    if has["y"]:
        kw["y_min"], kw["y_max"] = band(y + _lifted(ilc.lifted_matrix(model, N), du, p))
    signals = {}
    if has["s"]:
        lower, upper = band(s + _lifted(ilc.lifted_matrix(signal, N), du, m))
        kw["signal_bounds"] = [ilc.SignalConstraint("s", signal, lower=lower, upper=upper)]
        signals["s"] = s
    return Case(seed, model, Q, R, ilc.Bounds(**kw), u, e, y, signals, u + du)


def rate_case(seed: int, N_max: int = 300) -> Case:
    """:func:`random_case` with its signal constraint replaced by one with a rate limit.

    The signal model has the case's ``A``, ``B`` and a random ``C_s``, ``D_s`` (relative
    degree 0: each rate row reads two stages); with two inputs, half the time ``D_s``'s
    first row is zero (that output has ``r = 1``) and ``T = [[1, 0], [a, b]]``, so one
    row's rate reads the next stage only and the other's two. Drawn after the case: the
    signal ``s``; a band on ``T s`` (probability ½) at the extreme ``u*`` reaches or up to
    20 % beyond; the rate at the largest ``|Δ_t T s|`` of ``u*`` or up to 20 % above.
    Its reference is :func:`dense_reference` (:func:`sparse_reference` writes every
    signal output at relative degree 0).
    """
    case = random_case(seed, N_max)
    rng = np.random.default_rng([seed, 1])
    mdl, N, m = case.model, case.N, case.model.n_inputs
    C_s, D_s = rng.standard_normal((m, mdl.n_states)), rng.standard_normal((m, m))
    T = np.eye(m)
    if m == 2 and rng.random() < 0.5:
        D_s[0] = 0.0
        T = np.array([[1.0, 0.0], rng.standard_normal(2)])
    smodel = ilc.LinearModel(mdl.A, mdl.B, C_s, D_s, mdl.dt)
    s = _smooth(rng, m, N, 1.0)
    v = T @ (s + _lifted(ilc.lifted_matrix(smodel, N), case.u_star - case.u, m))
    wider = lambda: rng.choice([0.0, rng.uniform(0, 0.2)])  # noqa: E731
    band = {}
    if rng.random() < 0.5:
        band = {
            "lower": float(v.min() - wider() * np.ptp(v)),
            "upper": float(v.max() + wider() * np.ptp(v)),
        }
    rate = float(np.abs(np.diff(v, axis=1)).max()) * (1 + wider())
    limit = ilc.SignalConstraint("s", smodel, matrix=T, rate=rate, **band)
    bounds = replace(case.bounds, signal_bounds=[limit])
    return replace(case, bounds=bounds, signals={"s": s})


def tiny_siso() -> Case:
    """``x⁺ = 0.9 x + u``, ``y = x``, ``dt = 0.1``, ``N = 150``, ``Q = 1``, ``R = 1e-3``,
    ``|u| ≤ 1``, ``|Δ_t u| ≤ 1e-3``, ``y ≥ 0.5``, from ``u = 0`` with ``e = 1``
    (``u = 0.5`` is feasible; OSQP stops at its iteration limit)."""
    model = ilc.LinearModel([[0.9]], [[1.0]], [[1.0]], None, 0.1)
    zero = np.zeros((1, 150))
    bounds = ilc.Bounds(u_min=-1.0, u_max=1.0, du_max=1e-3, y_min=0.5)
    return Case(-1, model, 1.0, 1e-3, bounds, zero, np.ones_like(zero), zero)


def double_mass_servo() -> Case:
    """The constrained-ILC example of IterativeLearningControl2.jl, first update.

    Motor and load of unit inertia, spring ``k = 100``, unit dampings, the motor angle
    measured; the PID ``C(s) = 10 (s + 1)² / (s (0.02 s + 1))``; the ILC input added to
    the plant input; zero-order hold at ``Ts = 0.02`` s; the reference ``funnysin`` over
    ``0 … 3π`` s; ``Q = 1000``, ``R = 0.001``, ``|u| ≤ 25``, ``|y| ≤ 1.1`` (F. Bagge
    Carlson, IterativeLearningControl2.jl, docs/src/ConstrainedILC.md). The first trial
    runs the PID alone.
    """
    import control

    k, Ts = 100.0, 0.02
    A = [[0, 1, 0, 0], [-k, -2, k, 1], [0, 0, 0, 1], [k, 1, -k, -2]]
    plant = control.ss(A, [[0], [1], [0], [0]], [[1, 0, 0, 0]], 0)
    pid = control.tf(10 * np.array([1.0, 2.0, 1.0]), [0.02, 1.0, 0.0])
    loop = ilc.LinearModel.from_statespace(control.c2d(control.feedback(plant, pid), Ts))
    ref = ilc.LinearModel.from_statespace(control.c2d(control.feedback(plant * pid, 1), Ts))
    t = np.arange(0, 3 * np.pi + 1e-9, Ts)
    x = np.sin(t)
    y = np.sign(x) * ((np.abs(x) + 0.01) ** 0.2 - 0.01**0.2)
    r = np.where(t > 2 * np.pi, np.sign(y), y)[None]
    y0 = ilc.LiftedOperator(ref, r.shape[1]).matvec(r)
    bounds = ilc.Bounds(u_min=-25.0, u_max=25.0, y_min=-1.1, y_max=1.1)
    return Case(-2, loop, 1000.0, 1e-3, bounds, np.zeros_like(r), r - y0, y0)


def cost(case: Case, u_next: np.ndarray) -> float:
    """``J`` at ``u_next`` (dense ``G``)."""
    du = np.asarray(u_next) - case.u
    r = case.e - _lifted(case.G, du, case.model.n_outputs)
    return float(case.Q * np.sum(r**2) + case.R * np.sum(du**2))


def violation(case: Case, u_next: np.ndarray) -> float:
    """The largest violation of a bound at ``u_next``, relative to ``1 + |bound|``."""
    u_next = np.asarray(u_next)
    du, b = u_next - case.u, case.bounds
    y = case.y + _lifted(case.G, du, case.model.n_outputs)
    pairs = [(u_next, b.u_min, b.u_max), (y, b.y_min, b.y_max)]
    if b.du_max is not None:
        pairs.append((np.diff(u_next, axis=1), -b.du_max, b.du_max))
    if case.signal is not None:
        c = case.signal
        T, off = c.transform()
        s = T @ (case.signals["s"] + _lifted(case.G_signal, du, c.model.n_outputs))
        pairs.append((s + off[:, None], c.lower, c.upper))
        if c.rate is not None:
            pairs.append((np.diff(s, axis=1), -c.rate, c.rate))
    worst = 0.0
    for v, lo, hi in pairs:
        if lo is not None:
            worst = max(worst, float(np.max(lo - v)) / (1 + abs(lo)))
        if hi is not None:
            worst = max(worst, float(np.max(v - hi)) / (1 + abs(hi)))
    return worst


def _optimum(case: Case, Eu, Y, S, dynamics=None) -> tuple[float, np.ndarray]:
    """``(J, u_{k+1})`` at the optimum over ``z``, where ``Δu = Eu z``, ``G Δu = Y z``,
    ``G_s Δu = S z`` and ``dynamics z = 0`` (no equality rows when ``None``)."""
    b, N, m = case.bounds, case.N, case.model.n_inputs
    uk = ilc.to_lifted(case.u)
    P = 2 * (case.Q * (Y.T @ Y) + case.R * (Eu.T @ Eu))
    q = -2 * case.Q * (Y.T @ ilc.to_lifted(case.e))
    bands = [(Eu, b.u_min, b.u_max, uk), (Y, b.y_min, b.y_max, ilc.to_lifted(case.y))]
    if b.du_max is not None:
        D = sp.kron(sp.eye(N - 1, N, k=1) - sp.eye(N - 1, N), sp.eye(m))
        bands.append((D @ Eu, -b.du_max, b.du_max, D @ uk))
    if case.signal is not None:
        c = case.signal
        T, off = c.transform()
        TS = sp.kron(sp.eye(N), T) @ S if c.matrix is not None else S
        now = (T @ case.signals["s"] + off[:, None]).T.reshape(-1)
        bands.append((TS, c.lower, c.upper, now))
        if c.rate is not None:
            D = sp.kron(sp.eye(N - 1, N, k=1) - sp.eye(N - 1, N), sp.eye(T.shape[0]))
            bands.append((D @ TS, -c.rate, c.rate, D @ now))
    # lo ≤ M z + offset ≤ hi as the rows M z ≤ hi − offset and −M z ≤ offset − lo.
    rows, rhs = [], []
    for M, lo, hi, offset in bands:
        if hi is not None:
            rows.append(sp.csr_matrix(M))
            rhs.append(hi - offset)
        if lo is not None:
            rows.append(-sp.csr_matrix(M))
            rhs.append(offset - lo)
    zero = 0 if dynamics is None else dynamics.shape[0]
    if zero:
        rows.insert(0, sp.csr_matrix(dynamics))
        rhs.insert(0, np.zeros(zero))
    z = _clarabel(
        sp.csc_matrix(P), np.asarray(q).ravel(), sp.vstack(rows), np.concatenate(rhs), zero
    )
    u_next = case.u + (Eu @ z).reshape(N, m).T
    return cost(case, u_next), u_next


def _clarabel(P, q, A, b, zero: int) -> np.ndarray:
    """``argmin ½ zᵀ P z + qᵀ z`` s.t. the first ``zero`` rows of ``A z = b`` hold with
    equality and the rest as ``A z ≤ b``, by Clarabel at a gap of 1e-12 (1e-10 where it
    stalls), the rows scaled to unit largest entry and ``P`` to unit largest entry first."""
    scale = np.asarray(abs(A).max(axis=1).todense()).ravel()
    scale[scale == 0] = 1.0
    A, b = sp.diags(1 / scale) @ A, b / scale
    size = abs(P).max() or 1.0
    cones = [clarabel.ZeroConeT(zero)] if zero else []
    cones.append(clarabel.NonnegativeConeT(A.shape[0] - zero))
    for tol in (1e-12, 1e-10):
        settings = clarabel.DefaultSettings()
        settings.verbose, settings.max_iter = False, 500
        settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = tol
        solution = clarabel.DefaultSolver(
            sp.triu(P / size, format="csc"), q / size, sp.csc_matrix(A), b, cones, settings
        ).solve()
        if str(solution.status) == "Solved":
            return np.asarray(solution.x)
    raise RuntimeError(f"reference: Clarabel ended with {solution.status}")


def dense_reference(case: Case) -> tuple[float, np.ndarray]:
    """``(J, u_{k+1})`` at the optimum, in ``Δu`` alone with the dense lifted ``G``."""
    eye = sp.eye(case.G.shape[1])
    S = None if case.signal is None else case.G_signal
    return _optimum(case, eye, case.G, S)


def sparse_reference(case: Case) -> tuple[float, np.ndarray]:
    """``(J, u_{k+1})`` at the optimum over ``z = [Δu(0..N-1); x(1..N)]``, ``x(0) = 0``.

    The outputs ``y(t+1) = C x(t+1)`` (every :func:`random_case` has ``CB ≠ 0``, relative
    degree 1) and the signal ``s(t) = C_s x(t) + D_s Δu(t)`` (relative degree 0); the
    dynamics ``x(t+1) − A x(t) − B Δu(t) = 0`` are the equality rows.
    """
    mdl, N = case.model, case.N
    n, m = mdl.n_states, mdl.n_inputs
    eye_N, shift = sp.eye(N), sp.eye(N, k=-1)  # shift: block (t, t − 1)
    dynamics = sp.hstack([-sp.kron(eye_N, mdl.B), sp.eye(n * N) - sp.kron(shift, mdl.A)])
    Eu = sp.hstack([sp.eye(m * N), sp.csr_matrix((m * N, n * N))])
    Y = sp.hstack([sp.csr_matrix((mdl.n_outputs * N, m * N)), sp.kron(eye_N, mdl.C)])
    S = None
    if case.signal is not None:
        sig = case.signal.model
        S = sp.hstack([sp.kron(eye_N, sig.D), sp.kron(shift, sig.C)])
    return _optimum(case, Eu, Y, S, dynamics)

"""Random feasible constrained-ILC problems and an independent dense reference solve.

Used by ``ilc-opt benchmark-qp`` (every installed backend on the whole battery)
and by the backend-conformance tests (a small seeded part of it). A case is
one update of :class:`~ilc_opt.ConstrainedNormOptimalILC`: a random stable
model (spectral radius from 0.5 up to 0.9999, as PID loops with integrators have),
weights with ``Q/R`` up to ``1e6``, and bounds on the input, its rate, the
predicted outputs and a logged signal (a second output map of the same
states with a direct feed-through, like ``u_total``).

Feasibility by construction: a random smooth input ``u*`` is drawn first and
every bound is set at or beyond what ``u*`` reaches (a random slack of 0 to
20 % of the range; zero slack puts ``u*`` on the boundary, so the feasible set
is thin). The unconstrained optimum goes further, so the bounds bind.

Two references, both solved by the interior-point solver Clarabel at tight
tolerances, neither through ilc-opt's QP code: :func:`dense_reference`
condenses the QP to the input change alone with the dense lifted ``G``
(:func:`~ilc_opt.lifted_matrix`), O(N²) memory, for small ``N``;
:func:`sparse_reference` writes the states-as-variables form again from the
model's ``A, B, C, D`` (``x(t+1) = A x(t) + B Δu(t)``), O(N), for any ``N``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ilc_opt import Bounds, LinearModel, SignalConstraint, lifted_matrix, to_lifted

__all__ = [
    "Case",
    "cost",
    "dense_reference",
    "double_mass_servo",
    "random_case",
    "sparse_reference",
    "tiny_siso",
    "violation",
]


@dataclass
class Case:
    """One constrained update: law arguments and the last trial's data."""

    seed: int
    model: LinearModel
    Q: float
    R: float
    bounds: dict[str, Any]
    constraint: SignalConstraint | None
    u: np.ndarray
    e: np.ndarray
    y: np.ndarray
    signals: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def N(self) -> int:
        """Samples per trial."""
        return self.u.shape[1]

    def law_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :class:`~ilc_opt.ConstrainedNormOptimalILC` (after Q, R)."""
        cons = () if self.constraint is None else (self.constraint,)
        return {"bounds": Bounds(**self.bounds, signal_bounds=cons)}

    def describe(self) -> str:
        """A one-line summary for reports."""
        kinds = ",".join(sorted(k for k, v in self.bounds.items() if v is not None))
        kinds += ",signal" if self.constraint is not None else ""
        m = self.model
        return (
            f"seed={self.seed} n={m.n_states} m={m.n_inputs} p={m.n_outputs} N={self.N} "
            f"Q/R={self.Q / self.R:.0e} [{kinds}]"
        )


def _smooth(rng: np.random.Generator, rows: int, N: int, scale: float) -> np.ndarray:
    """A random signal with a few harmonics over the trial (no sample-to-sample noise)."""
    t = np.arange(N) / N
    out = np.zeros((rows, N))
    for k in range(1, 6):
        a, b = rng.standard_normal((2, rows, 1)) / k
        out += a * np.sin(2 * np.pi * k * t) + b * np.cos(2 * np.pi * k * t)
    return scale * out


def _model(rng: np.random.Generator, n: int, m: int, p: int, dt: float) -> LinearModel:
    A = rng.standard_normal((n, n))
    radius = rng.uniform(0.5, 0.99) if rng.random() < 0.5 else 1 - 10 ** rng.uniform(-4, -2)
    A *= radius / max(abs(np.linalg.eigvals(A)))
    return LinearModel(A, rng.standard_normal((n, m)), rng.standard_normal((p, n)), None, dt)


def random_case(seed: int, N_max: int = 2000) -> Case:
    """The case of ``seed``: sizes, weights and which bounds are present are drawn too.

    Parameters
    ----------
    seed : int
        Seeds everything drawn.
    N_max : int
        Largest trial length; ``N`` is drawn log-uniformly from ``[20, N_max]``.
    """
    rng = np.random.default_rng(seed)
    n, m, p = int(rng.integers(2, 7)), int(rng.integers(1, 3)), int(rng.integers(1, 3))
    N = int(np.exp(rng.uniform(np.log(20), np.log(max(N_max, 20)))))
    model = _model(rng, n, m, p, 0.01)
    Q = float(10 ** rng.uniform(-1, 3))
    R = Q / float(10 ** rng.uniform(0, 6))
    u = _smooth(rng, m, N, 0.1)
    u_star = u + _smooth(rng, m, N, 1.0)
    G = lifted_matrix(model, N)
    y = _smooth(rng, p, N, 1.0)
    e = _smooth(rng, p, N, 3.0)
    du = to_lifted(u_star - u)
    y_star = y + (G @ du).reshape(N, p).T
    # The signal: the same states through another output map with a feed-through.
    sig_model = LinearModel(
        model.A, model.B, rng.standard_normal((m, n)), rng.standard_normal((m, m)), model.dt
    )
    s = _smooth(rng, m, N, 1.0)
    s_star = s + (lifted_matrix(sig_model, N) @ du).reshape(N, m).T

    def slack(values: np.ndarray) -> float:
        span = float(np.ptp(values)) or 1.0
        return float(rng.choice([0.0, rng.uniform(0, 0.2)])) * span

    present = rng.random(4) < 0.6
    if not present.any():
        present[rng.integers(4)] = True
    bounds: dict[str, Any] = {"u_min": None, "u_max": None, "du_max": None}
    bounds.update(y_min=None, y_max=None)
    if present[0]:
        bounds["u_min"] = float(u_star.min()) - slack(u_star)
        bounds["u_max"] = float(u_star.max()) + slack(u_star)
        # Δu = 0 must not be needed: u_k itself may lie outside (the QP moves it in).
    if present[1]:
        rate = np.abs(np.diff(u_star, axis=1)).max()
        bounds["du_max"] = float(rate * (1 + rng.uniform(0, 0.2)))
    if present[2]:
        bounds["y_min"] = float(y_star.min()) - slack(y_star)
        bounds["y_max"] = float(y_star.max()) + slack(y_star)
    constraint = None
    signals: dict[str, np.ndarray] = {}
    if present[3]:
        constraint = SignalConstraint(
            "s",
            sig_model,
            lower=float(s_star.min()) - slack(s_star),
            upper=float(s_star.max()) + slack(s_star),
            label="random signal",
        )
        signals["s"] = s
    return Case(seed, model, Q, R, bounds, constraint, u, e, y, signals)


def tiny_siso() -> Case:
    """``x⁺ = 0.9 x + u``, ``y = x``, ``dt = 0.1``, ``N = 150``, ``Q = 1``, ``R = 1e-3``,
    ``|u| ≤ 1``, ``|Δ_t u| ≤ 1e-3``, ``y ≥ 0.5``, first update from ``u = 0``,
    ``e = 1`` (OSQP once stopped at its iteration limit here; ``u = 0.5`` is feasible)."""
    model = LinearModel([[0.9]], [[1.0]], [[1.0]], None, 0.1)
    N = 150
    bounds = {"u_min": -1.0, "u_max": 1.0, "du_max": 1e-3, "y_min": 0.5, "y_max": None}
    zeros = np.zeros((1, N))
    return Case(-1, model, 1.0, 1e-3, bounds, None, zeros, np.ones((1, N)), zeros)


def double_mass_servo() -> Case:
    """The constrained-ILC example of IterativeLearningControl2.jl, first update.

    Motor and load of unit inertia, spring ``k = 100``, unit dampings, motor
    angle measured; PID ``C(s) = 10 (1 + 1/s)(1 + s) / (0.02 s + 1)`` (series
    form); ILC input added to the plant input; ``Ts = 0.02 s`` by zero-order
    hold of the continuous closed loop; reference ``funnysin`` over
    ``0 ... 3π`` s (472 samples); ``Q = 1000``, ``R = 0.001``, ``|u| ≤ 25``,
    ``|y| ≤ 1.1`` (F. Bagge Carlson, IterativeLearningControl2.jl,
    docs/src/ConstrainedILC.md). Trial 1 runs the PID alone.
    """
    import scipy.signal

    k, Ts = 100.0, 0.02
    Ap = np.array([[0, 1, 0, 0], [-k, -2, k, 1], [0, 0, 0, 1], [k, 1, -k, -2]], dtype=float)
    Bp, Cp = np.array([[0], [1.0], [0], [0]]), np.array([[1.0, 0, 0, 0]])
    # 10 (s + 1)² / (s (0.02 s + 1))
    Ac, Bc, Cc, Dc = scipy.signal.tf2ss(10 * np.array([1.0, 2.0, 1.0]), [0.02, 1.0, 0.0])
    A = np.block([[Ap - Bp @ Dc @ Cp, Bp @ Cc], [-Bc @ Cp, Ac]])
    C = np.hstack([Cp, np.zeros((1, Ac.shape[0]))])
    B_ilc = np.vstack([Bp, np.zeros((Ac.shape[0], 1))])
    B_ref = np.vstack([Bp @ Dc, Bc])
    model = LinearModel(A, B_ilc, C, None).discretize(Ts)
    to_ref = LinearModel(A, B_ref, C, None).discretize(Ts)
    t = np.arange(0, 3 * np.pi + 1e-9, Ts)
    x = np.sin(t)
    y = np.sign(x) * ((np.abs(x) + 0.01) ** 0.2 - 0.01**0.2)
    r = np.where(t > 2 * np.pi, np.sign(y), y)[None]
    from ilc_opt import LiftedOperator

    y0 = LiftedOperator(to_ref, r.shape[1]).matvec(r)  # the PID alone (trial 1)
    bounds = {"u_min": -25.0, "u_max": 25.0, "du_max": None, "y_min": -1.1, "y_max": 1.1}
    return Case(-2, model, 1000.0, 1e-3, bounds, None, np.zeros_like(r), r - y0, y0)


def _rows(case: Case) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Dense ``lo ≤ M Δu + c ≤ hi`` of every constraint of ``case`` (``Δu`` time-major)."""
    N, m = case.N, case.model.n_inputs
    mats, lows, highs = [], [], []
    uk = to_lifted(case.u)
    b = case.bounds
    if b["u_min"] is not None or b["u_max"] is not None:
        mats.append(np.eye(m * N))
        lows.append(np.full(m * N, -np.inf if b["u_min"] is None else b["u_min"]) - uk)
        highs.append(np.full(m * N, np.inf if b["u_max"] is None else b["u_max"]) - uk)
    if b["du_max"] is not None:
        D = np.kron(np.eye(N - 1, N, k=1) - np.eye(N - 1, N), np.eye(m))
        mats.append(D)
        lows.append(-b["du_max"] - D @ uk)
        highs.append(b["du_max"] - D @ uk)
    if b["y_min"] is not None or b["y_max"] is not None:
        G = lifted_matrix(case.model, N)
        yk = to_lifted(case.y)
        mats.append(G)
        lows.append(np.full(G.shape[0], -np.inf if b["y_min"] is None else b["y_min"]) - yk)
        highs.append(np.full(G.shape[0], np.inf if b["y_max"] is None else b["y_max"]) - yk)
    if case.constraint is not None:
        c = case.constraint
        Gs = lifted_matrix(c.model, N)
        sk = to_lifted(case.signals[c.signal])
        mats.append(Gs)
        lows.append(c.lower - sk)
        highs.append(c.upper - sk)
    return np.vstack(mats), np.concatenate(lows), np.concatenate(highs)


def _response(model: LinearModel, du: np.ndarray) -> np.ndarray:
    """``G Δu`` on the model's grid by the matrix-free operator (O(N))."""
    from ilc_opt import LiftedOperator

    return LiftedOperator(model, du.shape[1]).matvec(du)


def cost(case: Case, u_next: np.ndarray) -> float:
    """``‖e − G Δu‖²_Q + ‖Δu‖²_R``, the law's cost, at ``u_next``."""
    du = np.asarray(u_next) - case.u
    r = case.e - _response(case.model, du)
    return float(case.Q * np.sum(r * r) + case.R * np.sum(du * du))


def violation(case: Case, u_next: np.ndarray) -> float:
    """Largest constraint violation at ``u_next``, relative to ``1 + |bound|``."""
    u_next = np.asarray(u_next)
    du, b = u_next - case.u, case.bounds
    checks = [(u_next, b["u_min"], b["u_max"])]
    if b["du_max"] is not None:
        checks.append((np.diff(u_next, axis=1), -b["du_max"], b["du_max"]))
    checks.append((case.y + _response(case.model, du), b["y_min"], b["y_max"]))
    if case.constraint is not None:
        c = case.constraint
        s = case.signals[c.signal] + _response(c.model, du)
        checks.append((s, c.lower, c.upper))
    worst = 0.0
    for v, lo, hi in checks:
        if lo is not None:
            worst = max(worst, float(np.max(lo - v)) / (1 + abs(lo)))
        if hi is not None:
            worst = max(worst, float(np.max(v - hi)) / (1 + abs(hi)))
    return worst


def dense_reference(case: Case) -> tuple[float, np.ndarray]:
    """The optimal cost and ``u_{k+1}`` by Clarabel on the dense condensed QP.

    ``min ½ Δuᵀ H Δu + fᵀ Δu`` with ``H = 2 (Gᵀ Q G + R I)``,
    ``f = −2 Gᵀ Q e`` under the dense rows of :func:`_rows`, posed directly
    in Clarabel's conic form (zero cone for none, non-negative cone for the
    finite sides). Raises ``RuntimeError`` if Clarabel does not solve it.
    """

    N = case.N
    G = lifted_matrix(case.model, N)
    H = 2 * (case.Q * G.T @ G + case.R * np.eye(G.shape[1]))
    f = -2 * case.Q * G.T @ to_lifted(case.e)
    M, lo, hi = _rows(case)
    up, down = np.isfinite(hi), np.isfinite(lo)
    A = np.vstack([M[up], -M[down]])
    b = np.concatenate([hi[up], -lo[down]])
    x = _clarabel(H, f, A, b)
    m = case.model.n_inputs
    u_next = case.u + x.reshape(N, m).T
    return cost(case, u_next), u_next


def _clarabel(H, f, A, b, zero_rows: int = 0) -> np.ndarray:
    """Clarabel on ``min ½ xᵀ H x + fᵀ x`` s.t. the first ``zero_rows`` of ``A x = b``
    hold with equality and the rest as ``A x ≤ b``; tolerances 1e-12 (1e-10 when
    Clarabel stalls at 1e-12)."""
    import clarabel
    import scipy.sparse as sp

    # Unit rows and a unit largest Hessian entry: the same solution, better conditioned.
    A = sp.csr_matrix(A)
    norms = np.asarray(abs(A).max(axis=1).todense()).reshape(-1)
    norms[norms == 0] = 1.0
    A, b = sp.diags(1 / norms) @ A, b / norms
    scale = float(abs(sp.csr_matrix(H)).max()) or 1.0
    H, f = H / scale, f / scale
    cones = [clarabel.ZeroConeT(zero_rows)] if zero_rows else []
    cones.append(clarabel.NonnegativeConeT(A.shape[0] - zero_rows))
    status = None
    for tol in (1e-12, 1e-10):  # Clarabel can stall at 1e-12 on a near-integrator
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = tol
        settings.max_iter = 500
        solver = clarabel.DefaultSolver(
            sp.triu(sp.csc_matrix(H), format="csc"), f, sp.csc_matrix(A), b, cones, settings
        )
        sol = solver.solve()
        status = str(sol.status)
        if status == "Solved":
            return np.asarray(sol.x)
    raise RuntimeError(f"reference: clarabel ended with {status}")


def sparse_reference(case: Case) -> tuple[float, np.ndarray]:
    """The optimal cost and ``u_{k+1}`` by Clarabel on the states-as-variables QP.

    Variables ``[Δu(0..N-1); x(1..N)]`` with ``x(0) = 0`` and
    ``x(t+1) = A x(t) + B Δu(t)`` as equalities; the outputs are
    ``y(t+1) = C x(t+1)`` (every model of :func:`random_case` has ``CB ≠ 0``,
    relative degree 1) and the signal ``s(t) = C_s x(t) + D_s Δu(t)``
    (relative degree 0). Written here from ``A, B, C, D`` with scipy.sparse,
    not with ilc-opt's :class:`~ilc_opt.qp.solve.SparsePrediction`.
    """
    import scipy.sparse as sp

    mdl, N = case.model, case.N
    n, m, p = mdl.n_states, mdl.n_inputs, mdl.n_outputs
    nu, nx = m * N, n * N
    I_N = sp.eye(N, format="csr")
    shift = sp.eye(N, k=-1, format="csr")  # block (t, t-1)
    # Dynamics: x(t+1) - A x(t) - B Δu(t) = 0, t = 0..N-1 (x(0) = 0).
    dyn = sp.hstack([-sp.kron(I_N, mdl.B), sp.eye(nx) - sp.kron(shift, mdl.A)], format="csr")
    Cy = sp.hstack([sp.csr_matrix((p * N, nu)), sp.kron(I_N, mdl.C)], format="csr")
    Q, R = case.Q, case.R
    H = 2 * (Q * (Cy.T @ Cy) + sp.block_diag([R * sp.eye(nu), sp.csr_matrix((nx, nx))]))
    f = -2 * Q * (Cy.T @ to_lifted(case.e))
    rows, lo, hi = [], [], []
    b, uk = case.bounds, to_lifted(case.u)
    Eu = sp.hstack([sp.eye(nu), sp.csr_matrix((nu, nx))], format="csr")
    if b["u_min"] is not None or b["u_max"] is not None:
        rows.append(Eu)
        lo.append(np.full(nu, -np.inf if b["u_min"] is None else b["u_min"]) - uk)
        hi.append(np.full(nu, np.inf if b["u_max"] is None else b["u_max"]) - uk)
    if b["du_max"] is not None:
        D = sp.kron(sp.eye(N - 1, N, k=1) - sp.eye(N - 1, N), sp.eye(m), format="csr")
        rows.append(D @ Eu)
        lo.append(-b["du_max"] - D @ uk)
        hi.append(b["du_max"] - D @ uk)
    if b["y_min"] is not None or b["y_max"] is not None:
        rows.append(Cy)
        yk = to_lifted(case.y)
        lo.append(np.full(p * N, -np.inf if b["y_min"] is None else b["y_min"]) - yk)
        hi.append(np.full(p * N, np.inf if b["y_max"] is None else b["y_max"]) - yk)
    if case.constraint is not None:
        c = case.constraint
        sm = c.model
        q = sm.n_outputs
        Cs = sp.hstack([sp.kron(I_N, sm.D), sp.kron(shift, sm.C)], format="csr")
        Cs = sp.csr_matrix(Cs)  # s(t) = C_s x(t) + D_s Δu(t); x(t) is block t-1 of x(1..N)
        sk = to_lifted(case.signals[c.signal])
        rows.append(Cs)
        lo.append(np.full(q * N, c.lower) - sk)
        hi.append(np.full(q * N, c.upper) - sk)
    M, lo, hi = sp.vstack(rows, format="csr"), np.concatenate(lo), np.concatenate(hi)
    up, down = np.isfinite(hi), np.isfinite(lo)
    A = sp.vstack([dyn, M[up], -M[down]], format="csc")
    rhs = np.concatenate([np.zeros(nx), hi[up], -lo[down]])
    x = _clarabel(H, f, A, rhs, zero_rows=nx)
    u_next = case.u + x[:nu].reshape(N, m).T
    return cost(case, u_next), u_next

"""CustomCostILC against independent dense computations.

Every reference is built here from the dense lifted ``G`` (``lifted_matrix``)
with numpy least squares or ``scipy.optimize.minimize``; none goes through the
law's sparse state-space formulation, CasADi or OSQP.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import scipy.optimize

from ilc_opt import (
    ILCError,
    InfeasibleError,
    LinearPlant,
    ModelError,
    lifted_matrix,
    run_trials,
)
from ilc_opt.laws.custom.law import CustomCostILC
from ilc_opt.laws.norm_optimal import NormOptimalILC

N = 30


def vec(signal: np.ndarray) -> np.ndarray:
    """Time-major stacking ``[s(0); s(1); ...]`` (docs/conventions.md), written out here."""
    return np.asarray(signal).T.reshape(-1)


def unvec(vector: np.ndarray, channels: int) -> np.ndarray:
    return np.asarray(vector).reshape(-1, channels).T


def difference_matrix(N: int, m: int) -> np.ndarray:
    """``D`` with ``D vec(u) = vec(u[:, 1:] − u[:, :-1])``."""
    return np.kron(np.diff(np.eye(N), axis=0), np.eye(m))


def norm_optimal_cost(q: float, r: float):
    def cost(e, u, u_prev):
        return q * ca.sumsqr(e) + r * ca.sumsqr(u - u_prev)

    return cost


def relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@pytest.fixture
def problem(make_model, rng):
    """A random stable 2×2 model (4 states, r = 1), a last input and a last error."""
    model = make_model(4, 2, 2, radius=0.8)
    return model, rng.standard_normal((2, N)), rng.standard_normal((2, N))


# -- (1) norm-optimal ILC written as a custom cost ------------------------------------------
@pytest.mark.parametrize("r", [1, 2, 0])
def test_norm_optimal_as_custom_cost(make_model, rng, r):
    model = make_model(4, 2, 2, relative_degree=r, radius=0.8)
    assert model.relative_degree == r
    q, w = 2.0, 0.3
    u, e = rng.standard_normal((2, N)), rng.standard_normal((2, N))
    law = CustomCostILC(model, norm_optimal_cost(q, w))
    got = law.update(u, e)
    want = NormOptimalILC(model, q, w, method="lifted").update(u, e)
    assert got.info["kind"] == "qp" and law.kind(N) == "qp"
    assert relative(got.u - u, want.u - u) < 1e-6
    assert got.predicted_error_norm == pytest.approx(want.predicted_error_norm, rel=1e-6)
    assert got.info["objective"] == pytest.approx(want.info["cost"], rel=1e-6)
    # Independent numpy: (q GᵀG + w I) Δu = q Gᵀ e.
    G = lifted_matrix(model, N)
    du = np.linalg.solve(q * G.T @ G + w * np.eye(2 * N), q * G.T @ vec(e))
    assert relative(vec(got.u - u), du) < 1e-6


def test_matrix_weights_and_a_mimo_model_with_more_outputs(make_model, rng):
    """Per-channel weights through ``ca.mtimes`` on a 2-input, 3-output model."""
    model = make_model(5, 2, 3)
    Q, R = np.diag([1.0, 0.5, 2.0]), np.array([[0.4, 0.1], [0.1, 0.3]])
    L = np.linalg.cholesky(Q).T  # ‖L e‖² = eᵀ Q e

    def cost(e, u, u_prev):
        du = u - u_prev
        return ca.sumsqr(ca.mtimes(ca.DM(L), e)) + ca.sum2(ca.sum1(du * ca.mtimes(ca.DM(R), du)))

    u, e = rng.standard_normal((2, N)), rng.standard_normal((3, N))
    got = CustomCostILC(model, cost).update(u, e)
    want = NormOptimalILC(model, Q, R).update(u, e)
    assert relative(got.u - u, want.u - u) < 1e-6


# -- (2) a rate penalty: dense least squares -------------------------------------------------
def test_rate_penalty_matches_dense_least_squares(problem):
    model, u, e = problem
    w = 0.5
    law = CustomCostILC(model, lambda e, u, u_prev: ca.sumsqr(e) + w * ca.sumsqr(ca.diff(u, 1, 1)))
    got = law.update(u, e)
    assert got.info["kind"] == "qp"
    # min ‖e − G Δu‖² + w ‖D (u + Δu)‖² as one stacked least-squares problem.
    G, D = lifted_matrix(model, N), difference_matrix(N, 2)
    lhs = np.vstack([G, np.sqrt(w) * D])
    rhs = np.concatenate([vec(e), -np.sqrt(w) * D @ vec(u)])
    du, *_ = np.linalg.lstsq(lhs, rhs, rcond=None)
    assert relative(vec(got.u - u), du) < 1e-6
    smooth = np.linalg.norm(np.diff(got.u, axis=1))
    assert got.info["objective"] == pytest.approx(
        np.sum((e - unvec(G @ du, 2)) ** 2) + w * smooth**2, rel=1e-6
    )


# -- (3) linear constraints: scipy on the dense problem, and KKT ------------------------------
def dense_qp(model, u, e, r):
    """``H``, ``b`` of ``J(Δu) = ‖e − G Δu‖² + r ‖Δu‖² = Δuᵀ H Δu − 2 bᵀ Δu + const``."""
    G = lifted_matrix(model, u.shape[1])
    return G.T @ G + r * np.eye(G.shape[1]), G.T @ vec(e)


@pytest.mark.parametrize("with_rate", [False, True], ids=["bound", "bound+rate"])
def test_active_input_bounds_match_scipy_and_kkt(problem, with_rate):
    model, _, e = problem
    r = 0.2
    u = np.zeros((2, N))  # Δu = 0 is feasible: scipy starts there
    free = NormOptimalILC(model, 1.0, r).update(u, e).u
    umax = 0.3 * float(free.max())  # cuts the unconstrained optimum: bounds are active
    drop = 0.1

    def constraints(e, u, u_prev):
        rows = [u <= umax]
        if with_rate:
            rows.append(ca.diff(u, 1, 1) >= -drop)
        return rows

    got = CustomCostILC(model, norm_optimal_cost(1.0, r), constraints).update(u, e)
    assert got.info["kind"] == "qp"
    assert got.u.max() <= umax + 1e-7
    if not with_rate:  # (with it, the rate bound may be what binds)
        assert np.sum(got.u > umax - 1e-6) >= 1
    else:
        assert np.diff(got.u, axis=1).min() >= -drop - 1e-7

    H, b = dense_qp(model, u, e, r)
    D = difference_matrix(N, 2)
    # Inequalities c(Δu) = a − M Δu ≥ 0.
    M = np.eye(2 * N)
    a = umax - vec(u)
    if with_rate:
        M = np.vstack([M, -D])
        a = np.concatenate([a, D @ vec(u) + drop])
    if with_rate:
        ref = scipy.optimize.minimize(
            lambda x: x @ H @ x - 2 * b @ x,
            np.zeros(2 * N),
            jac=lambda x: 2 * (H @ x - b),
            method="SLSQP",
            constraints=[{"type": "ineq", "fun": lambda x: a - M @ x, "jac": lambda x: -M}],
            options={"ftol": 1e-12, "maxiter": 1000},
        )
        # Status 8 ("positive directional derivative") is SLSQP stalling on rounding at
        # the optimum; the comparison below still has to hold.
        assert ref.success or ref.status == 8, ref.message
    else:
        # Bounds only: an exact bounded least-squares solve, ‖[G; √r I] Δu − [e; 0]‖².
        G = lifted_matrix(model, N)
        ref = scipy.optimize.lsq_linear(
            np.vstack([G, np.sqrt(r) * np.eye(2 * N)]),
            np.concatenate([vec(e), np.zeros(2 * N)]),
            bounds=(-np.inf, a),
            method="bvls",
            tol=1e-12,
        )
        assert ref.success, ref.message
    du = vec(got.u - u)
    np.testing.assert_allclose(du, ref.x, atol=1e-5)
    # KKT: 2 (H Δu − b) + Mᵀ λ = 0, λ ≥ 0, λ ⊥ slack.
    slack = a - M @ du
    active = slack < 1e-6
    lam = np.zeros(M.shape[0])
    lam[active], *_ = np.linalg.lstsq(M[active].T, -2 * (H @ du - b), rcond=None)
    assert active.sum() >= 2
    assert np.all(slack >= -1e-7)
    assert np.all(lam >= -1e-6)
    stationarity = 2 * (H @ du - b) + M.T @ lam
    assert np.linalg.norm(stationarity) < 1e-6 * max(1.0, np.linalg.norm(2 * b))


# -- (4) a non-quadratic cost: IPOPT against scipy --------------------------------------------
NONQUADRATIC = {
    # name: (cost term of Δu as CasADi, value, gradient, Hessian diagonal) with weight 0.5
    "quartic": (
        lambda d: ca.sum1(ca.sum2(d**4)),
        lambda x: np.sum(x**4),
        lambda x: 4 * x**3,
        lambda x: 12 * x**2,
    ),
    "smooth_abs": (
        lambda d: ca.sum1(ca.sum2(ca.sqrt(1e-3 + d**2))),
        lambda x: np.sum(np.sqrt(1e-3 + x**2)),
        lambda x: x / np.sqrt(1e-3 + x**2),
        lambda x: 1e-3 / (1e-3 + x**2) ** 1.5,
    ),
}


@pytest.mark.parametrize("name", sorted(NONQUADRATIC))
def test_nonquadratic_cost_is_solved_by_ipopt_like_scipy(problem, name):
    model, u, e = problem
    term, value, grad, hess = NONQUADRATIC[name]
    r, w = 0.2, 0.5
    law = CustomCostILC(
        model, lambda e, u, u_prev: norm_optimal_cost(1.0, r)(e, u, u_prev) + w * term(u - u_prev)
    )
    assert law.kind(N) == "nlp"
    got = law.update(u, e)
    assert got.info["kind"] == "nlp"
    assert got.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")

    H, b = dense_qp(model, u, e, r)
    ref = scipy.optimize.minimize(
        lambda x: x @ H @ x - 2 * b @ x + w * value(x),
        np.zeros(2 * N),
        jac=lambda x: 2 * (H @ x - b) + w * grad(x),
        hess=lambda x: 2 * H + w * np.diag(hess(x)),
        method="trust-exact",
        options={"gtol": 1e-10},
    )
    # trust-exact may stop on rounding ("bad approximation") once the gradient is tiny;
    # the cost is 0.4-strongly convex, so ‖x − x*‖ ≤ ‖∇J‖ / 0.4.
    assert np.linalg.norm(ref.jac) < 1e-6, ref.message
    np.testing.assert_allclose(vec(got.u - u), ref.x, atol=1e-5)
    assert got.info["objective"] == pytest.approx(ref.fun + e.ravel() @ e.ravel(), rel=1e-6)


def test_nonquadratic_cost_with_active_bound_matches_slsqp(problem):
    model, u, e = problem
    r, w = 0.2, 0.5
    u = 0.1 * u
    umax = 0.5 * float(NormOptimalILC(model, 1.0, r).update(u, e).u.max())
    law = CustomCostILC(
        model,
        lambda e, u, u_prev: (
            norm_optimal_cost(1.0, r)(e, u, u_prev) + w * ca.sum1(ca.sum2((u - u_prev) ** 4))
        ),
        lambda e, u, u_prev: [u <= umax],
    )
    got = law.update(u, e)
    assert got.info["kind"] == "nlp"
    assert got.u.max() <= umax + 1e-7
    H, b = dense_qp(model, u, e, r)
    a = umax - vec(u)
    ref = scipy.optimize.minimize(
        lambda x: x @ H @ x - 2 * b @ x + w * np.sum(x**4),
        np.zeros(2 * N),
        jac=lambda x: 2 * (H @ x - b) + 4 * w * x**3,
        method="SLSQP",
        constraints=[{"type": "ineq", "fun": lambda x: a - x, "jac": lambda x: -np.eye(x.size)}],
        options={"ftol": 1e-12, "maxiter": 1000},
    )
    assert ref.success, ref.message
    np.testing.assert_allclose(vec(got.u - u), ref.x, atol=1e-5)


def test_nonsmooth_operations_are_not_taken_for_a_qp(problem):
    """``casadi.is_quadratic`` calls ``Σ|Δu|`` quadratic (its gradient is piecewise
    constant); the law's numerical check sends it to the NLP solver instead."""
    model, _, _ = problem
    law = CustomCostILC(model, lambda e, u, u_prev: ca.sumsqr(e) + ca.sum1(ca.sum2(ca.fabs(u))))
    assert law.kind(N) == "nlp"
    law = CustomCostILC(
        model, norm_optimal_cost(1.0, 1.0), lambda e, u, u_prev: [ca.fmax(u, 0) <= 0.1]
    )
    assert law.kind(N) == "nlp"


def test_warm_start_keeps_the_solution(problem):
    """A second update from the same data reproduces the first (QP and NLP)."""
    model, u, e = problem
    for cost in (
        norm_optimal_cost(1.0, 0.2),
        lambda e, u, u_prev: ca.sumsqr(e) + ca.sum1(ca.sum2((u - u_prev) ** 4)),
    ):
        law = CustomCostILC(model, cost, lambda e, u, u_prev: [u <= 0.3])
        first, second = law.update(u, e), law.update(u, e)
        np.testing.assert_allclose(second.u, first.u, atol=1e-6)


# -- (5) bad inputs ---------------------------------------------------------------------------
def test_cost_must_be_callable(problem):
    model, _, _ = problem
    with pytest.raises(ModelError, match="callable") as info:
        CustomCostILC(model, 3.0)
    assert isinstance(info.value, ILCError) and isinstance(info.value, ValueError)
    with pytest.raises(ModelError, match="constraints"):
        CustomCostILC(model, norm_optimal_cost(1.0, 1.0), [1, 2])
    with pytest.raises(ModelError, match="LinearModel"):
        CustomCostILC("model", norm_optimal_cost(1.0, 1.0))


@pytest.mark.parametrize(
    ("cost", "message"),
    [
        (lambda e, u, u_prev: e, r"1×1.*\(2, 30\)"),
        (lambda e, u, u_prev: 1.0, "got float"),
        (lambda e, u, u_prev: np.ones(3), "got ndarray"),
        (lambda e, u, u_prev: ca.sumsqr(u_prev), "depends on e or u"),
        (lambda e, u, u_prev: ca.sumsqr(ca.mtimes(u, e)), "raised"),
    ],
    ids=["matrix", "float", "ndarray", "constant", "raises"],
)
def test_cost_must_return_a_scalar_expression(problem, cost, message):
    model, u, e = problem
    law = CustomCostILC(model, cost)
    with pytest.raises(ModelError, match=message) as info:
        law.update(u, e)
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize(
    ("constraints", "message"),
    [
        (lambda e, u, u_prev: [u + 1], "comparison"),
        (lambda e, u, u_prev: [u <= 1, True], r"constraints\[1\].*comparison"),
        (lambda e, u, u_prev: u <= 1, "list"),
        (lambda e, u, u_prev: [u_prev <= 1], "depends only on u_prev"),
        (lambda e, u, u_prev: [u[:, :3] <= u[:, :5]], "raised RuntimeError.*mismatch"),
        (lambda e, u, u_prev: [-1 <= u <= 1], "Opti.bounded"),
    ],
    ids=["expression", "bool", "not-a-list", "no-decision", "shapes", "chained"],
)
def test_constraints_must_be_comparisons(problem, constraints, message):
    model, _, _ = problem
    law = CustomCostILC(model, norm_optimal_cost(1.0, 1.0), constraints)
    with pytest.raises(ModelError, match=message) as info:
        law.kind(N)
    assert isinstance(info.value, ILCError) and isinstance(info.value, ValueError)


@pytest.mark.parametrize("quartic", [False, True], ids=["qp", "nlp"])
def test_infeasible_constraints_raise(problem, quartic):
    model, u, e = problem

    def cost(e, u, u_prev):
        extra = ca.sum1(ca.sum2(u**4)) if quartic else 0
        return norm_optimal_cost(1.0, 1.0)(e, u, u_prev) + extra

    law = CustomCostILC(model, cost, lambda e, u, u_prev: [u >= 1, u <= 0])
    with pytest.raises(InfeasibleError, match="cannot all hold"):
        law.update(u, e)


def test_crossed_double_inequality_is_infeasible_before_solving(problem):
    model, u, e = problem
    law = CustomCostILC(
        model, norm_optimal_cost(1.0, 1.0), lambda e, u, u_prev: [ca.Opti.bounded(1, u, 0)]
    )
    with pytest.raises(InfeasibleError, match="lower ≤ upper"):
        law.update(u, e)


def test_square_signals_are_constrained_elementwise(make_model, rng):
    """With N = m the input is square; ``u <= c`` must still be elementwise (CasADi's
    Opti would read it as a matrix inequality)."""
    model = make_model(4, 2, 2)
    u, e = np.zeros((2, 2)), rng.standard_normal((2, 2))
    law = CustomCostILC(model, norm_optimal_cost(1.0, 0.01), lambda e, u, u_prev: [u <= 0.05])
    got = law.update(u, e)
    assert got.u.max() <= 0.05 + 1e-7


# -- (6) trials on a linear plant -------------------------------------------------------------
def test_run_trials_error_decreases_monotonically(problem):
    model, _, _ = problem
    t = np.arange(N)
    reference = np.vstack([np.sin(2 * np.pi * t / N), np.cos(2 * np.pi * t / N) - 1])
    plant = LinearPlant(model)
    history = run_trials(plant, CustomCostILC(model, norm_optimal_cost(1.0, 0.1)), reference, 6)
    norms = history.error_norms
    assert np.all(np.diff(norms) < 0), norms
    same = run_trials(plant, NormOptimalILC(model, 1.0, 0.1), reference, 6)
    np.testing.assert_allclose(history.inputs, same.inputs, atol=1e-6)
    assert history.law == "custom"


# -- the tutorial study -------------------------------------------------------------------------

"""Time-varying models: lifted operators, laws and relinearisation, against independent
computations (plain numpy loops, finite differences, the constant-model paths)."""

from __future__ import annotations

import numpy as np
import pytest

import ilc_opt as ilc
from ilc_opt import lifted_matrix, to_lifted
from ilc_opt.models.hummingbird import HummingbirdParams, attitude_model

N = 14


def ltv_model(rng, n=4, m=2, p=3, r=1, T=N + 3):
    A = np.stack([0.6 * np.eye(n) + 0.2 * rng.standard_normal((n, n)) for _ in range(T)])
    B = rng.standard_normal((T, n, m))
    C = rng.standard_normal((T, p, n))
    D = rng.standard_normal((T, p, m)) if r == 0 else None
    if r == 2:  # C_(t+1) B_t = 0: put B_t in the null space of C_(t+1)
        for t in range(T - 1):
            null = np.linalg.svd(C[t + 1])[2][p:].T
            B[t] = null @ null.T @ B[t]
    return ilc.LinearModel(A, B, C, D, dt=0.1)


def loop_response(model, u, r, x0=None):
    """y(r) ... y(N-1+r) by a plain numpy loop over the per-sample matrices."""
    A, B, C, D = model.A, model.B, model.C, model.D
    n, Nu = A.shape[1], u.shape[1]
    x = np.zeros(n) if x0 is None else np.array(x0, dtype=float)
    ys = []
    for t in range(Nu + r):
        ut = u[:, t] if t < Nu else np.zeros(u.shape[0])
        ys.append(C[t] @ x + D[t] @ ut)
        x = A[t] @ x + B[t] @ ut
    return np.array(ys).T[:, r : r + Nu]


@pytest.mark.parametrize(("r", "m", "p"), [(0, 2, 3), (1, 2, 3), (2, 2, 3), (1, 1, 1)])
def test_matrix_free_dense_and_loop_agree(rng, r, m, p):
    model = ltv_model(rng, m=m, p=p, r=r)
    assert model.is_time_varying and model.relative_degree == r
    op, G = ilc.LiftedOperator(model, N), lifted_matrix(model, N)
    v, w = rng.standard_normal((m, N)), rng.standard_normal((p, N))
    want = loop_response(model, v, r)
    np.testing.assert_allclose(op.matvec(v), want, rtol=1e-10, atol=1e-10 * np.abs(want).max())
    np.testing.assert_allclose(to_lifted(op.matvec(v)), G @ to_lifted(v), atol=1e-10)
    np.testing.assert_allclose(to_lifted(op.rmatvec(w)), G.T @ to_lifted(w), atol=1e-10)
    x0 = rng.standard_normal(4)
    free = loop_response(model, np.zeros((m, N)), r, x0)
    np.testing.assert_allclose(op.free_response(x0), free, atol=1e-10)


def test_constant_matrices_as_ltv_give_the_lti_operator(make_model, rng):
    lti = make_model(n=4, m=2, p=2)
    T = N + 2
    ltv = ilc.LinearModel(
        *(np.broadcast_to(M, (T, *M.shape)) for M in (lti.A, lti.B, lti.C)), None, dt=lti.dt
    )
    np.testing.assert_allclose(lifted_matrix(ltv, N), lifted_matrix(lti, N), atol=1e-12)
    e = rng.standard_normal((2, N))
    a = ilc.NormOptimalILC(lti, 2.0, 0.1).update(np.zeros((2, N)), e).u
    b = ilc.NormOptimalILC(ltv, 2.0, 0.1, method="riccati").update(np.zeros((2, N)), e).u
    np.testing.assert_allclose(a, b, atol=1e-10)


def test_too_short_a_horizon_is_refused(rng):
    model = ltv_model(rng, T=N)  # r = 1 needs N + 1 samples of matrices
    with pytest.raises(ilc.DimensionError, match="needs matrices for"):
        ilc.LiftedOperator(model, N)


@pytest.mark.parametrize("r", [0, 1, 2])
def test_norm_optimal_lifted_and_riccati_agree_for_ltv(rng, r):
    model = ltv_model(rng, r=r)
    e = rng.standard_normal((3, N))
    Q = np.diag([1.0, 2.0, 0.5])
    a = ilc.NormOptimalILC(model, Q, 0.3, method="lifted").update(np.zeros((2, N)), e).u
    b = ilc.NormOptimalILC(model, Q, 0.3, method="riccati").update(np.zeros((2, N)), e).u
    np.testing.assert_allclose(b, a, rtol=1e-8, atol=1e-8 * np.abs(a).max())


@pytest.mark.parametrize("r", [0, 1, 2])
def test_sparse_qp_matches_norm_optimal_for_ltv(rng, r):
    model = ltv_model(rng, r=r)
    e, u = rng.standard_normal((3, N)), rng.standard_normal((2, N))
    want = ilc.NormOptimalILC(model, 1.5, 0.2, method="lifted").update(u, e).u
    got = ilc.ConstrainedNormOptimalILC(model, 1.5, 0.2).update(u, e).u
    np.testing.assert_allclose(got, want, atol=1e-5 * np.abs(want).max())


def test_gradient_is_monotone_on_an_ltv_plant(rng):
    model = ltv_model(rng)
    ref = rng.standard_normal((3, N))
    hist = ilc.run_trials(ilc.LinearPlant(model), ilc.GradientILC(model), ref, 6)
    assert np.all(np.diff(hist.error_norms) < 0)


def test_linearize_along_matches_finite_differences_of_the_simulator(rng):
    model, dt = attitude_model(HummingbirdParams()), 0.02
    x = np.array([0.4, -0.3, 0.2, 0.5, -0.4, 0.3])
    u = np.array([0.02, -0.01, 0.005])
    lin = model.linearize_along(np.tile(x[:, None], 2), np.tile(u[:, None], 2), dt)

    def step(x0, u0):
        return model.simulate(x0, u0[:, None], dt).x[:, 1]

    h = 1e-6
    A = np.column_stack([(step(x + h * d, u) - step(x - h * d, u)) / (2 * h) for d in np.eye(6)])
    B = np.column_stack([(step(x, u + h * d) - step(x, u - h * d)) / (2 * h) for d in np.eye(3)])
    np.testing.assert_allclose(lin.A[0], A, atol=1e-7)
    np.testing.assert_allclose(lin.B[0], B, atol=1e-7)
    np.testing.assert_allclose(lin.C[1], np.eye(3, 6), atol=1e-12)


def test_relinearized_law_refuses_what_it_cannot_use(make_model):
    model = make_model(n=3, m=2, p=2)
    with pytest.raises(ilc.ModelError, match="linear_model_along"):
        ilc.RelinearizedLaw(ilc.LinearPlant(model), lambda m: ilc.GradientILC(m))

    class Fake:
        n_inputs = n_outputs = 2

        def run(self, u):  # pragma: no cover - never reached
            return ilc.TrialData(y=u)

        def linear_model_along(self, signals):  # pragma: no cover - never reached
            return model

    law = ilc.RelinearizedLaw(Fake(), lambda m: ilc.GradientILC(m))
    with pytest.raises(ilc.DimensionError, match="signals"):
        law.update(np.zeros((2, 5)), np.zeros((2, 5)))

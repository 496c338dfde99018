"""Per-sample weights of NormOptimalILC and point-to-point ILC, against a dense numpy solve."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

import ilc_opt as ilc
from tests.conftest import random_stable_model

N = 40


def dense_step(G, Q, R, e, S=None, u=None):
    """``(GᵀQ̄G + R̄ + S̄)⁻¹ (GᵀQ̄ e − S̄ u)`` with block-diagonal weights, time-major, by numpy."""
    Qb, Rb = scipy.linalg.block_diag(*Q), scipy.linalg.block_diag(*R)
    e_l = e.T.reshape(-1)
    H, rhs = G.T @ Qb @ G + Rb, G.T @ Qb @ e_l
    if S is not None:
        Sb = scipy.linalg.block_diag(*S)
        H, rhs = H + Sb, rhs - Sb @ u.T.reshape(-1)
    return np.linalg.solve(H, rhs).reshape(N, -1).T


def diag_stack(w):
    """``(channels, N)`` diagonal weights as ``(N, channels, channels)`` matrices."""
    return np.stack([np.diag(col) for col in w.T])


@pytest.fixture
def siso():
    return random_stable_model(np.random.default_rng(11), 4, 1, 1)


@pytest.fixture
def mimo():
    return random_stable_model(np.random.default_rng(12), 5, 2, 2, radius=0.7)


def test_point_to_point_error_at_the_points_is_the_dense_prediction(siso):
    """One update on a linear plant: the error at the weighted samples is e₀ − G Δu (1e-8)."""
    rng = np.random.default_rng(1)
    ref = rng.standard_normal((1, N))
    points = [5, 14, 27, 39]
    Q = ilc.point_to_point(N, points, weight=3.0)
    R = 0.05 + rng.random((1, N))  # per sample too
    law = ilc.NormOptimalILC(siso, Q, R)
    hist = ilc.run_trials(ilc.LinearPlant(siso), law, ref, 2)
    G = ilc.lifted_matrix(siso, N)
    du = dense_step(G, diag_stack(Q), diag_stack(R), hist.errors[0])
    predicted = hist.errors[0] - (G @ du.T.reshape(-1)).reshape(N, 1).T
    np.testing.assert_allclose(hist.inputs[1], du, rtol=0, atol=1e-10)
    np.testing.assert_allclose(hist.errors[1][:, points], predicted[:, points], rtol=0, atol=1e-8)


def test_matrix_weights_per_sample_and_input_weight_mimo(mimo):
    """(N, p, p) Q, (m, N) R and (N, m, m) S against the dense solve, from a non-zero u₀."""
    rng = np.random.default_rng(2)
    ref = rng.standard_normal((2, N))
    u0 = 0.3 * rng.standard_normal((2, N))
    M = rng.standard_normal((N, 2, 2))
    Q = M @ M.transpose(0, 2, 1)  # semi-definite per sample
    Q[10:20] = 0.0
    R = 0.01 + rng.random((2, N))
    S = 0.1 * diag_stack(rng.random((2, N)))
    law = ilc.NormOptimalILC(mimo, Q, R, S=S)
    hist = ilc.run_trials(ilc.LinearPlant(mimo), law, ref, 2, u0=u0)
    G = ilc.lifted_matrix(mimo, N)
    du = dense_step(G, Q, diag_stack(R), hist.errors[0], S, u0)
    np.testing.assert_allclose(hist.inputs[1], u0 + du, rtol=0, atol=1e-9)
    predicted = hist.errors[0] - (G @ du.T.reshape(-1)).reshape(N, 2).T
    np.testing.assert_allclose(hist.errors[1], predicted, rtol=0, atol=1e-8)


def test_constant_weights_as_arrays_equal_scalar_weights(mimo):
    rng = np.random.default_rng(3)
    ref = rng.standard_normal((2, N))
    plant = ilc.LinearPlant(mimo)
    scalar = ilc.run_trials(plant, ilc.NormOptimalILC(mimo, 2.0, 0.1, S=0.01), ref, 3)
    arrays = ilc.NormOptimalILC(
        mimo, np.full((2, N), 2.0), np.full((N, 2, 2), 0.1 * np.eye(2)), S=np.full((2, N), 0.01)
    )
    hist = ilc.run_trials(plant, arrays, ref, 3)
    np.testing.assert_allclose(hist.inputs, scalar.inputs, rtol=0, atol=1e-12)


def test_points_met_with_less_energy_than_full_tracking(siso):
    """R → 0: the points are met (1e-6 relative) by an input of less energy than tracking
    a whole reference through the same points (the min-norm input meeting them)."""
    t = np.arange(N)
    ref = np.sin(2 * np.pi * t / N)[None] + 0.5 * np.sin(6 * np.pi * t / N)[None]
    points = [8, 17, 26, 35]
    plant = ilc.LinearPlant(siso)
    p2p = ilc.run_trials(
        plant, ilc.NormOptimalILC(siso, ilc.point_to_point(N, points), 1e-10), ref, 2
    )
    full = ilc.run_trials(plant, ilc.NormOptimalILC(siso, 1.0, 1e-10), ref, 2)
    at_points = np.abs(p2p.errors[1][0, points]) / np.abs(ref[0, points])
    assert at_points.max() <= 1e-6
    assert np.abs(full.errors[1]).max() <= 1e-3 * np.abs(ref).max()  # the whole reference met
    assert np.sum(p2p.inputs[1] ** 2) < np.sum(full.inputs[1] ** 2)


def test_trial_length_must_match_per_sample_weights(siso):
    law = ilc.NormOptimalILC(siso, ilc.point_to_point(N, [3]), 0.1)
    with pytest.raises(ilc.DimensionError, match=r"Q.*\(1, 40\).*N=30"):
        ilc.run_trials(ilc.LinearPlant(siso), law, np.ones((1, 30)), 2)


def test_bad_per_sample_weights(siso, mimo):
    with pytest.raises(ilc.ParameterError, match="positive weights"):
        ilc.NormOptimalILC(siso, 1.0, np.r_[np.ones(N - 1), 0.0][None])
    with pytest.raises(ilc.ParameterError, match="non-negative"):
        ilc.NormOptimalILC(siso, -np.ones((1, N)), 0.1)
    bad = np.tile(np.eye(2), (N, 1, 1))
    bad[7] = np.diag([1.0, -1.0])
    with pytest.raises(ilc.ParameterError, match="at sample 7"):
        ilc.NormOptimalILC(mimo, bad, 0.1)
    with pytest.raises(ilc.ParameterError, match="positive definite"):
        ilc.NormOptimalILC(mimo, 1.0, np.zeros((N, 2, 2)))
    with pytest.raises(ilc.DimensionError, match="same number of samples"):
        ilc.NormOptimalILC(siso, np.ones((1, N)), np.ones((1, N + 1)))
    with pytest.raises(ilc.DimensionError, match=r"\(3, 40\)"):
        ilc.NormOptimalILC(mimo, np.ones((3, N)), 0.1)


def test_point_to_point_builds_the_weight():
    Q = ilc.point_to_point(10, [0, 4, 9], weight=2.0)
    expected = np.zeros((1, 10))
    expected[0, [0, 4, 9]] = 2.0
    np.testing.assert_array_equal(Q, expected)
    per = ilc.point_to_point(6, [[1], [2, 5]], p=2)
    np.testing.assert_array_equal(np.argwhere(per), [[0, 1], [1, 2], [1, 5]])
    as_dict = ilc.point_to_point(6, {1: [3]}, p=2)
    np.testing.assert_array_equal(np.argwhere(as_dict), [[1, 3]])
    np.testing.assert_array_equal(ilc.point_to_point(6, [2], p=2), [[0, 0, 1, 0, 0, 0]] * 2)
    assert ilc.laws.point_to_point is ilc.point_to_point


@pytest.mark.parametrize(
    ("samples", "kw", "match"),
    [
        ([10], {}, r"in \[0, 9\], got 10"),
        ([-1], {}, r"in \[0, 9\], got -1"),
        ([1.5], {}, "integer"),
        ([True], {}, "integer"),
        ([], {}, "at least one"),
        ({}, {}, "at least one output"),
        ({2: [1]}, {"p": 2}, "output indices"),
        ([[1], []], {"p": 2}, "at least one"),
        (3, {}, "list of sample indices"),
        ([1], {"weight": 0.0}, "weight"),
    ],
)
def test_point_to_point_bad_input(samples, kw, match):
    with pytest.raises(ilc.ILCError, match=match):
        ilc.point_to_point(10, samples, **kw)


def test_point_to_point_wrong_number_of_lists():
    with pytest.raises(ilc.DimensionError, match="p=3"):
        ilc.point_to_point(10, [[1], [2]], p=3)


@pytest.mark.parametrize("weights", ["point", "matrix"])
def test_riccati_equals_lifted_for_per_sample_weights(mimo, weights):
    """The time-varying Riccati recursion gives the dense lifted step (1e-8), S included,
    also where Q is zero over whole stretches (point-to-point)."""
    rng = np.random.default_rng(5)
    e, u = rng.standard_normal((2, N)), 0.2 * rng.standard_normal((2, N))
    if weights == "point":
        Q, R, S = ilc.point_to_point(N, [[4, 20], [11, 39]], p=2), 1e-3, None
    else:
        M = rng.standard_normal((N, 2, 2))
        Q, R = M @ M.transpose(0, 2, 1), 0.01 + rng.random((2, N))
        S = 0.1 * diag_stack(rng.random((2, N)))
    steps = {}
    for method in ("lifted", "riccati"):
        law = ilc.NormOptimalILC(mimo, Q, R, S=S, method=method)
        result = law.update(u, e)
        assert result.info["method"] == method
        steps[method] = result.u
    scale = np.abs(steps["lifted"]).max()
    np.testing.assert_allclose(steps["riccati"], steps["lifted"], rtol=0, atol=1e-8 * scale)


def test_auto_takes_the_riccati_form_for_long_trials_with_per_sample_weights(siso):
    """N · max(m, p) > 600: ``"auto"`` runs the time-varying Riccati form, equal to the lifted."""
    n_long = 700
    rng = np.random.default_rng(6)
    e = rng.standard_normal((1, n_long))
    Q = ilc.point_to_point(n_long, list(range(50, n_long, 50)))
    R = 1e-4 * (1.0 + rng.random((1, n_long)))
    auto = ilc.NormOptimalILC(siso, Q, R)
    assert auto.method_for(n_long) == "riccati"
    fast = auto.update(np.zeros((1, n_long)), e).u
    dense = ilc.NormOptimalILC(siso, Q, R, method="lifted").update(np.zeros((1, n_long)), e).u
    np.testing.assert_allclose(fast, dense, rtol=0, atol=1e-8 * np.abs(dense).max())


@pytest.mark.parametrize("r", [0, 1, 2])
def test_riccati_per_sample_weights_on_a_time_varying_model(r):
    """An LTV model (per-sample A_t ... D_t) and per-sample weights together: the Riccati
    step equals the dense weighted solve with ``G = lifted_matrix(model, N)`` (1e-8)."""
    rng = np.random.default_rng(7 + r)
    n, m, p, T = 4, 2, 2, N + 3
    A = np.stack([0.6 * np.eye(n) + 0.2 * rng.standard_normal((n, n)) for _ in range(T)])
    B, C = rng.standard_normal((T, n, m)), rng.standard_normal((T, p, n))
    D = rng.standard_normal((T, p, m)) if r == 0 else None
    if r == 2:  # C_(t+1) B_t = 0
        for t in range(T - 1):
            null = np.linalg.svd(C[t + 1])[2][p:].T
            B[t] = null @ null.T @ B[t]
    model = ilc.LinearModel(A, B, C, D, dt=0.1)
    e, u = rng.standard_normal((p, N)), 0.3 * rng.standard_normal((m, N))
    Q, R = rng.random((p, N)), 0.05 + rng.random((m, N))
    Q[:, : N // 2] = 0.0
    S = 0.2 * rng.random((m, N))
    got = ilc.NormOptimalILC(model, Q, R, S=S, method="riccati").update(u, e).u
    du = dense_step(ilc.lifted_matrix(model, N), diag_stack(Q), diag_stack(R), e, diag_stack(S), u)
    np.testing.assert_allclose(got, u + du, rtol=0, atol=1e-8 * np.abs(du).max())

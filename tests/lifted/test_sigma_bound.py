"""The certified σ̄(G): never below the largest singular value, at most 10 % above.

Every bound is held against an independent computation of σ̄ (a dense SVD of
the lifted matrix, or ARPACK's ``svds`` on the matrix-free operator with a
tight tolerance), on the cases that broke the old H∞ sampling and on
lightly damped, MIMO, relative-degree-2, per-channel and time-varying
systems; and the default gradient law, whose guarantee rests on it, must
decrease the error in every one of 100 trials on each.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse.linalg

import ilc_opt as ilc
import ilc_opt.lifted.sigma
from ilc_opt.lifted.sigma import bounded_real, circulant_bound


def svds_norm(op: ilc.LiftedOperator) -> float:
    """σ̄ by ARPACK to (near) machine precision: the reference for long trials."""
    v0 = np.random.default_rng(7).standard_normal(op.shape[1])
    lin = op.as_linear_operator()
    return float(scipy.sparse.linalg.svds(lin, k=1, tol=1e-12, v0=v0, return_singular_vectors=0)[0])


def dense_norm(model: ilc.LinearModel, N: int) -> float:
    return float(np.linalg.norm(ilc.lifted_matrix(model, N), 2))


def assert_certified(op: ilc.LiftedOperator, exact: float) -> ilc.lifted.NormBound:
    bound = op.norm_bound()
    assert exact <= bound.value <= 1.1 * exact, (bound, exact)
    assert bound.lower <= exact * (1 + 1e-10), (bound, exact)
    return bound


def monotone_default_gradient(model: ilc.LinearModel, N: int, trials: int = 100, seed: int = 0):
    """Run the default gradient law on the exact model; every trial must lower ‖e‖."""
    rng = np.random.default_rng(seed)
    reference = rng.standard_normal((model.n_outputs, N))
    history = ilc.run_trials(ilc.LinearPlant(model), ilc.GradientILC(model), reference, trials)
    steps = np.diff(history.error_norms)
    assert np.all(steps <= 1e-12 * history.error_norms[0]), steps.max()
    return history


def mode_50hz() -> ilc.LinearModel:
    """The reported case: a 50 Hz mode, ζ = 1e-3, at 1 kHz, next to a fast real pole."""
    dt, z, wn = 1e-3, 1e-3, 204.5 * np.pi / 2047 / 1e-3
    A = [[-10, 0, 0], [0, 0, 1], [0, -(wn**2), -2 * z * wn]]
    return ilc.LinearModel(A, [[3], [0], [1e-3 * wn**2]], [[1, 1, 0]]).discretize(dt)


def rotation(rho: float, w: float) -> np.ndarray:
    return rho * np.array([[np.cos(w), -np.sin(w)], [np.sin(w), np.cos(w)]])


def between_grid_points(grid: int) -> tuple[ilc.LinearModel, int]:
    """A narrow resonance (peak 2) half-way between two points of a ``grid``-point sweep
    of [0, π], next to a broad low-pass of DC gain 1.8 that beats the sampled
    resonance; and a trial length of a few decay times of the resonance."""
    spacing = np.pi / (grid - 1)
    w0 = spacing * (round(0.88 * (grid - 1)) + 0.5)
    half_width = spacing / 6  # 1 − ρ: a third of the distance to the nearest grid point
    A = np.zeros((3, 3))
    A[:2, :2], A[2, 2] = rotation(1 - half_width, w0), 0.5
    model = ilc.LinearModel(A, [[1], [0], [1]], [[4 * half_width, 0, 0.9]], dt=1.0)
    return model, int(4 / half_width)


def grid_maximum(model: ilc.LinearModel, grid: int) -> float:
    z = np.exp(1j * np.linspace(0, np.pi, grid))
    n = model.n_states
    H = [model.C @ np.linalg.solve(x * np.eye(n) - model.A, model.B) + model.D for x in z]
    return max(float(np.linalg.norm(h, 2)) for h in H)


# -- the two reported cases ---------------------------------------------------------
def test_lightly_damped_mode_between_grid_points_is_not_missed():
    """Regression: 0.301 from the 2048-point H∞ sweep against σ̄ = 0.466 at N = 20000."""
    model, N = mode_50hz(), 20_000
    op = ilc.LiftedOperator(model, N)
    exact = svds_norm(op)
    assert exact == pytest.approx(0.4656, abs=1e-3)
    assert grid_maximum(model, 2048) < 0.7 * exact  # what a sampled sweep sees
    assert_certified(op, exact)
    monotone_default_gradient(model, N)


def test_pole_radius_near_one_gives_a_tight_bound_for_a_short_trial():
    """Regression: the H∞ norm 50,000 against σ̄ = 788 at N = 2500 (β 4,000 times too small)."""
    model, N = ilc.LinearModel(rotation(1 - 1e-5, 0.3), [[1], [0]], [[1, 0]], dt=1.0), 2500
    op = ilc.LiftedOperator(model, N)
    exact = svds_norm(op)
    assert exact == pytest.approx(788.9, abs=0.5)
    bound = assert_certified(op, exact)
    assert bound.method == "bounded-real Riccati"  # the circulant bound is 50 % above here
    history = monotone_default_gradient(model, N)
    assert history.betas[0] >= 1 / (1.1 * exact) ** 2


@pytest.mark.parametrize("grid", [512, 2048])
def test_resonance_between_any_fixed_grid(grid):
    """A resonance between the points of a fixed sweep: the sweep is 10 % or more below σ̄,
    the certified value is not below it (and no grid is involved in it)."""
    model, N = between_grid_points(grid)
    op = ilc.LiftedOperator(model, N)
    exact = svds_norm(op)
    assert grid_maximum(model, grid) < 0.9 * exact
    assert_certified(op, exact)


def test_default_gradient_monotone_on_the_adversarial_resonance():
    monotone_default_gradient(*between_grid_points(512))


# -- the other classes of systems, against a dense SVD ------------------------------------
def lightly_damped_mimo(rng, n_modes=3, m=2, p=2, rho=0.999):
    blocks = [rotation(rho, w) for w in rng.uniform(0.2, 2.8, n_modes)]
    n = 2 * n_modes
    A = np.zeros((n, n))
    for i, b in enumerate(blocks):
        A[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = b
    return ilc.LinearModel(A, rng.standard_normal((n, m)), rng.standard_normal((p, n)), dt=0.1)


def per_channel_plant():
    A = [[0.5, 0, 0], [0, 0.6, 0], [0, 1, 0.7]]
    return ilc.LinearModel(A, [[1, 0.3], [0, 1], [0, 0]], [[1, 0, 0], [0, 0, 1]], dt=1.0)


def time_varying(model: ilc.LinearModel, T: int, rng) -> ilc.LinearModel:
    """The model with a slowly varying gain on its states, per sample (LTV)."""
    A = np.stack([model.A * (1 + 0.03 * np.sin(0.05 * t)) for t in range(T)])
    B = np.stack([model.B * (1 + 0.2 * np.cos(0.03 * t)) for t in range(T)])
    return ilc.LinearModel(A, B, model.C, model.D, model.dt)


SYSTEMS = {
    "lightly damped MIMO": lambda rng: lightly_damped_mimo(rng),
    "relative degree 2": lambda rng: ilc.LinearModel(
        rotation(0.995, 0.7) @ np.diag([1, 1]), [[0], [1]], [[1, 0]], dt=1.0
    ),
    "feedthrough (r = 0)": lambda rng: ilc.LinearModel(
        rotation(0.99, 1.1), [[1], [0]], [[1, 0]], [[0.3]], dt=1.0
    ),
    "per-channel r = (1, 2)": lambda rng: per_channel_plant(),
    "time-varying": lambda rng: time_varying(lightly_damped_mimo(rng, 2, 2, 2, 0.99), 400, rng),
    "time-varying, r = (1, 2)": lambda rng: time_varying(per_channel_plant(), 400, rng),
}


@pytest.mark.parametrize("name", list(SYSTEMS))
def test_bound_against_the_dense_svd(name, rng):
    model = SYSTEMS[name](rng)
    if name == "relative degree 2":
        assert model.relative_degree == 2
    N = 300  # a lifted size above the dense-SVD threshold: the matrix-free path
    op = ilc.LiftedOperator(model, N)
    assert max(op.shape) > ilc_opt.lifted.sigma.DENSE_NORM_MAX
    bound = assert_certified(op, dense_norm(model, N))
    assert bound.method in ("circulant bound", "bounded-real Riccati")
    if model.is_time_varying:
        assert bound.method == "bounded-real Riccati"
    monotone_default_gradient(model, N)


@pytest.mark.parametrize("name", list(SYSTEMS))
def test_bounded_real_test_is_exact(name, rng):
    """The Riccati test passes just above σ̄ and fails just below it (dense SVD)."""
    model = SYSTEMS[name](rng)
    N = 120
    op = ilc.LiftedOperator(model, N)
    exact = dense_norm(model, N)
    assert bounded_real(op, exact * (1 + 1e-6))
    assert not bounded_real(op, exact * (1 - 1e-6))


def test_circulant_bound_is_an_upper_bound(make_model):
    for seed, N in enumerate((70, 97, 256)):
        model = make_model(5, 3, 2, relative_degree=seed % 3, radius=0.97)
        op = ilc.LiftedOperator(model, N)
        assert op._circulant_bound()[0] >= dense_norm(model, N) * (1 - 1e-12)
    # a single bin's σ̄ against numpy's SVD of that bin
    gf = np.random.default_rng(1).standard_normal((5, 3, 2)) * (1 + 1j)
    assert circulant_bound(gf) == pytest.approx(np.linalg.norm(gf, 2, axis=(1, 2)).max())


def test_bound_is_reported_with_its_method(rng):
    model = lightly_damped_mimo(rng)
    law = ilc.GradientILC(model)
    assert "not computed" in repr(law)
    res = law.update(np.zeros((2, 300)), rng.standard_normal((2, 300)))
    bound = law.operator(300).norm_bound()
    assert res.info == {
        "sigma_max": bound.value,
        "sigma_lower": bound.lower,
        "sigma_method": bound.method,
    }
    assert res.beta == pytest.approx(1 / bound.value**2)
    assert "N=300" in repr(law) and bound.method in repr(law)
    projected = ilc.ProjectedGradientILC(model)
    projected.update(np.zeros((2, 300)), rng.standard_normal((2, 300)))
    assert "N=300" in repr(projected) and bound.method in repr(projected)
    assert law.beta_bound(300) == pytest.approx(2 / bound.value**2)


def test_a_given_norm_is_used_and_reported_as_given(rng):
    model = lightly_damped_mimo(rng)
    op = ilc.LiftedOperator(model, 300)
    op._norm = 5.0
    assert op.norm() == 5.0 and op.norm_bound().method == "given"


def test_an_assumed_norm_sets_the_gradient_gain_and_a_bad_one_is_refused(rng):
    """assume_norm (the H∞ bound of a benchmark, say) replaces the certificate: the default
    gain is 1/value², the bound says "given"; the dense G is the lifted matrix."""
    model = lightly_damped_mimo(rng)
    law = ilc.GradientILC(model)
    law.operator(300).assume_norm(5.0)
    res = law.update(np.zeros((2, 300)), rng.standard_normal((2, 300)))
    assert res.beta == pytest.approx(1 / 25.0) and res.info["sigma_method"] == "given"
    for bad in (0.0, -1.0, float("nan"), None):
        with pytest.raises(ilc.ParameterError):
            law.operator(300).assume_norm(bad)
    small = ilc.LiftedOperator(model, 7)
    np.testing.assert_array_equal(small.dense(), ilc.lifted_matrix(model, 7))

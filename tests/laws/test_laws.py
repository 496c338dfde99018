"""Update laws against dense lifted algebra and the convergence theorems they rest on."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from ilc_opt import (
    DimensionError,
    GradientILC,
    ILCError,
    ILCWarning,
    LinearModel,
    LinearPlant,
    ModelError,
    NormOptimalILC,
    OptimalGainGradientILC,
    ParameterError,
    PTypeILC,
    StepSizeError,
    UpdateLaw,
    UpdateResult,
    from_lifted,
    lifted_matrix,
    run_trials,
    to_lifted,
)

N = 30


@pytest.fixture
def setup(square_model):
    """``(model, G, sigma_max, U)`` for the random stable 2x2 model over N samples."""
    G = lifted_matrix(square_model, N)
    U, s, _ = np.linalg.svd(G)
    return square_model, G, s[0], U


def top_mode_error(U, rng, noise=0.1):
    """An error dominated by the top left singular vector of G, shaped (2, N)."""
    e = U[:, 0] + noise * rng.standard_normal(U.shape[0]) / np.sqrt(U.shape[0])
    return from_lifted(e, 2)


def run_law(plant, law, reference, trials):
    """The trial loop by hand: returns the error norms of every trial."""
    u = np.zeros((plant.n_inputs, reference.shape[1]))
    norms, results = [], []
    for _ in range(trials):
        e = reference - plant.run(u).y
        norms.append(np.linalg.norm(e))
        res = law.update(u, e)
        results.append(res)
        u = res.u
    return np.array(norms), results


# -- gradient ILC ----------------------------------------------------------------------
def test_gradient_monotone_just_below_the_bound(setup, rng):
    model, _, smax, U = setup
    beta = 0.99 * 2 / smax**2
    law = GradientILC(model, beta)
    # The certified σ̄ of a dense SVD: the exact one plus a 1e-9 margin for rounding.
    assert law.beta_bound(N) == pytest.approx(2 / smax**2, rel=1e-8)
    assert law.beta_bound(N) < 2 / smax**2
    norms, _ = run_law(LinearPlant(model), law, top_mode_error(U, rng), 60)
    assert np.all(np.diff(norms) < 0)
    # The top mode contracts by |1 - β σ̄²| = 0.98 per trial, the slowest rate.
    assert norms[-1] / norms[0] > 0.98**60 * 0.5


def test_gradient_diverges_just_above_the_bound(setup, rng):
    model, _, smax, U = setup
    beta = 1.01 * 2 / smax**2
    with pytest.raises(StepSizeError):
        GradientILC(model, beta).update(np.zeros((2, N)), np.ones((2, N)))
    law = GradientILC(model, beta, allow_divergent=True)
    norms, _ = run_law(LinearPlant(model), law, top_mode_error(U, rng), 150)
    assert norms[-1] > 2 * norms[0]
    assert np.all(np.diff(norms[-30:]) > 0)
    # Asymptotic growth per trial: |1 - β σ̄²| = 1.02, the largest factor.
    ratio = norms[-1] / norms[-2]
    assert 1.0 < ratio <= 1.02 + 1e-9


def test_gradient_step_outside_range_raises(setup):
    model, _, smax, _ = setup
    u, e = np.zeros((2, N)), np.ones((2, N))
    for beta in (2.5 / smax**2, 0.0, -1e-3):
        law = GradientILC(model, beta)
        with pytest.raises(StepSizeError, match="beta") as info:
            law.update(u, e)
        assert isinstance(info.value, ILCError)
        assert isinstance(info.value, ValueError)
        assert isinstance(info.value, ParameterError)
        # The check is not a one-off: a second update is refused too.
        with pytest.raises(StepSizeError):
            law.update(u, e)
    with pytest.raises(ParameterError, match="beta"):
        GradientILC(model, np.nan)


def test_gradient_default_step_and_dense_update(setup, rng):
    model, G, smax, _ = setup
    law = GradientILC(model)
    assert law.gain(N) == pytest.approx(1 / smax**2, rel=1e-8)
    u, e = rng.standard_normal((2, N)), rng.standard_normal((2, N))
    res = law.update(u, e)
    assert isinstance(res, UpdateResult) and res.status == "ok"
    assert res.beta == pytest.approx(1 / smax**2, rel=1e-8)
    assert res.info["sigma_method"] == "dense SVD"
    assert res.info["sigma_lower"] <= smax * (1 + 1e-12) <= res.info["sigma_max"]
    beta = res.beta
    expected = to_lifted(u) + beta * G.T @ to_lifted(e)
    np.testing.assert_allclose(to_lifted(res.u), expected, rtol=1e-10, atol=1e-12)
    predicted = np.linalg.norm(to_lifted(e) - beta * G @ (G.T @ to_lifted(e)))
    assert res.predicted_error_norm == pytest.approx(predicted, rel=1e-10)


def test_gradient_predicted_error_is_the_next_error(setup, rng):
    model, _, _, _ = setup
    plant = LinearPlant(model, offset=rng.standard_normal((2, N)))
    reference = rng.standard_normal((2, N))
    norms, results = run_law(plant, GradientILC(model), reference, 5)
    for k in range(4):
        assert results[k].predicted_error_norm == pytest.approx(norms[k + 1], rel=1e-10)


# -- gradient ILC with optimal gain ----------------------------------------------------------
W = 0.05


def cost_eq31(beta, G, e, w):
    """Paper eq 31: ``J(β) = ‖(I − β G Gᵀ) e‖² + w β²``."""
    return float(np.sum((e - beta * G @ (G.T @ e)) ** 2) + w * beta**2)


def test_optimal_gain_minimises_eq31(setup, rng):
    model, G, _, _ = setup
    e = rng.standard_normal((2, N))
    res = OptimalGainGradientILC(model, W).update(np.zeros((2, N)), e)
    ev = to_lifted(e)
    best = minimize_scalar(
        lambda b: cost_eq31(b, G, ev, W), bracket=(0.0, 1.0), method="brent", tol=1e-12
    )
    assert res.beta == pytest.approx(best.x, rel=1e-6)
    np.testing.assert_allclose(to_lifted(res.u), res.beta * G.T @ ev, rtol=1e-10, atol=1e-13)
    # Correction 2: the paper's eq 36 gain is a different (worse) number.
    GGe = G @ (G.T @ ev)
    beta_36 = np.sum(ev**2) / (np.sum(GGe**2) + W)
    assert abs(beta_36 - res.beta) > 0.1 * res.beta
    assert cost_eq31(beta_36, G, ev, W) > cost_eq31(res.beta, G, ev, W) * (1 + 1e-6)


def test_optimal_gain_error_identity_eq44(setup, rng):
    model, G, _, _ = setup
    plant = LinearPlant(model)
    reference = rng.standard_normal((2, N))
    norms, results = run_law(plant, OptimalGainGradientILC(model, W), reference, 6)
    u = np.zeros((2, N))
    for k in range(5):
        e = reference - plant.run(u).y
        ev = to_lifted(e)
        beta = results[k].beta
        GGe = G @ (G.T @ ev)
        lhs = norms[k + 1] ** 2 - norms[k] ** 2
        assert lhs == pytest.approx(-(beta**2) * (np.sum(GGe**2) + 2 * W), rel=1e-8)
        assert lhs < 0
        assert results[k].predicted_error_norm == pytest.approx(norms[k + 1], rel=1e-10)
        u = results[k].u


def test_optimal_gain_rejects_bad_weight(square_model):
    for w in (0.0, -1.0, np.inf, np.nan):
        with pytest.raises(ParameterError, match="w"):
            OptimalGainGradientILC(square_model, w)


# -- P-type ---------------------------------------------------------------------------------
def test_ptype_scalar_and_matrix_gains(rng):
    u, e = rng.standard_normal((2, 10)), rng.standard_normal((2, 10))
    res = PTypeILC(0.3).update(u, e)
    np.testing.assert_allclose(res.u, u + 0.3 * e, rtol=1e-15)
    assert res.beta is None and res.predicted_error_norm is None
    L = rng.standard_normal((3, 2))
    u3 = rng.standard_normal((3, 10))
    np.testing.assert_allclose(PTypeILC(L).update(u3, e).u, u3 + L @ e, rtol=1e-12)


def ptype_plant(rng):
    """A fast-decaying 2x2 plant, r = 1, and its first Markov parameter CB."""
    A = np.diag([0.3, -0.2, 0.25, 0.1])
    B, C = rng.standard_normal((4, 2)), rng.standard_normal((2, 4))
    model = LinearModel(A, B, C, dt=0.1)
    return model, C @ B


def test_ptype_converges_when_spectral_radius_below_one(rng):
    model, CB = ptype_plant(rng)
    L = 0.8 * np.linalg.inv(CB) + 0.05 * rng.standard_normal((2, 2))
    rho = max(abs(np.linalg.eigvals(np.eye(2) - L @ CB)))
    assert rho < 0.5
    reference = rng.standard_normal((2, 20))
    norms, _ = run_law(LinearPlant(model), PTypeILC(L), reference, 120)
    assert norms[-1] < 1e-8 * norms[0]


def test_ptype_first_sample_follows_the_theorem(rng):
    """Sample 0 of the error evolves exactly as ``e_{k+1}(0) = (I − CB L) e_k(0)``."""
    model, CB = ptype_plant(rng)
    reference = rng.standard_normal((2, 15))
    for scale in (0.6, 1.7):  # I − CB L = 0.4 I and −0.7 I
        L = scale * np.linalg.inv(CB)
        M = np.eye(2) - CB @ L
        plant, law = LinearPlant(model), PTypeILC(L)
        u = np.zeros((2, 15))
        e0 = reference[:, 0] - plant.run(u).y[:, 0]
        for k in range(1, 8):
            u = law.update(u, reference - plant.run(u).y).u
            ek = reference[:, 0] - plant.run(u).y[:, 0]
            np.testing.assert_allclose(ek, np.linalg.matrix_power(M, k) @ e0, rtol=1e-9, atol=1e-12)
    # ρ > 1: the first sample diverges, whatever N.
    L = 2.5 * np.linalg.inv(CB)
    norms = []
    plant, law, u = LinearPlant(model), PTypeILC(L), np.zeros((2, 15))
    for _ in range(10):
        e = reference - plant.run(u).y
        norms.append(np.linalg.norm(e[:, 0]))
        u = law.update(u, e).u
    np.testing.assert_allclose(np.array(norms[1:]) / norms[:-1], 1.5, rtol=1e-9)


# -- validation and protocol --------------------------------------------------------------------
@pytest.fixture
def laws(square_model):
    return [GradientILC(square_model), OptimalGainGradientILC(square_model, 1.0), PTypeILC(0.5)]


def test_laws_follow_the_protocol(laws):
    names = set()
    for law in laws:
        assert isinstance(law, UpdateLaw)
        names.add(law.name)
    assert len(names) == 3


def test_laws_reject_wrong_shapes(laws, rng):
    u, e = np.zeros((2, N)), np.zeros((2, N))
    for law in laws:
        with pytest.raises(DimensionError):
            law.update(u, np.zeros((3, N)))
        with pytest.raises(DimensionError):
            law.update(np.zeros((2, N + 1)), e)
        with pytest.raises(DimensionError):
            law.update(np.zeros((3, N)), e)
    for law in laws[:2]:
        with pytest.raises(DimensionError):
            law.update(u, np.zeros(N))
    with pytest.raises(DimensionError, match="gain"):
        PTypeILC([1.0, 2.0])
    with pytest.raises(DimensionError):
        PTypeILC(rng.standard_normal((3, 2))).update(np.zeros((3, N)), np.zeros((3, N)))


def test_lifted_laws_reject_non_discrete_models():
    cont = LinearModel([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0]])
    for make in (lambda m: GradientILC(m), lambda m: OptimalGainGradientILC(m, 1.0)):
        with pytest.raises(ModelError, match="discrete"):
            make(cont)
        with pytest.raises(ModelError, match="LinearModel"):
            make("not a model")


def resonance(zeta: float, dt: float = 1e-3) -> LinearModel:
    """``ω² / (s² + 2ζω s + ω²)``, ω = 2π·20 rad/s, ZOH-sampled: lightly damped for small ζ."""
    w = 2 * np.pi * 20
    return LinearModel([[0, 1], [-(w**2), -2 * zeta * w]], [[0], [w**2]], [[1, 0]]).discretize(dt)


def smooth_step(N: int, dt: float = 1e-3) -> np.ndarray:
    s = np.clip(dt * np.arange(1, N + 1) / 0.5, 0, 1)
    return (10 * s**3 - 15 * s**4 + 6 * s**5)[None]


def test_gradient_warns_once_when_its_predicted_rate_is_slow():
    """ζ = 0.01: σ̄ is set by the resonance, the smooth step's content sees a gain far below
    it, so the default β learns it at a factor near 1 per trial; the warning gives that factor
    (checked against the dense lifted G and the measured second trial) and points elsewhere."""
    from ilc_opt.laws.gradient import SLOW_FACTOR

    N = 2000
    model, ref = resonance(0.01), smooth_step(N)
    law = GradientILC(model)
    with pytest.warns(ILCWarning, match="NormOptimalILC or OptimalGainGradientILC") as caught:
        hist = run_trials(LinearPlant(model), law, ref, 4)
    assert len([w for w in caught if "error-norm factor" in str(w.message)]) == 1
    G, e = lifted_matrix(model, N), ref[0]
    rho = np.linalg.norm(e - law.gain(N) * G @ (G.T @ e)) / np.linalg.norm(e)  # dense, eq 28
    assert SLOW_FACTOR < rho < 1
    assert hist.error_norms[1] / hist.error_norms[0] == pytest.approx(rho, rel=1e-9)
    message = str(caught[0].message)
    assert f"ρ = {rho:.6f}" in message
    assert f"about {np.log(10) / -np.log(rho):,.0f} trials" in message
    # the faster laws it points to are faster indeed, on the same trials
    no = run_trials(LinearPlant(model), NormOptimalILC(model, 1.0, 1e-6), ref, 4)
    assert no.error_norms[-1] < 1e-3 * hist.error_norms[-1]


def test_gradient_is_silent_on_a_well_damped_plant():
    N = 2000
    model, ref = resonance(0.7), smooth_step(N)
    law = GradientILC(model)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ILCWarning)
        hist = run_trials(LinearPlant(model), law, ref, 4)
    assert hist.error_norms[1] / hist.error_norms[0] < 0.5  # fast: nothing to report

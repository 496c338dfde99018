"""``DecayingGain``: the scaled step against the inner law called directly, and noise averaged out.

The statistical test measures what stochastic-approximation ILC promises
(Saab 2001): on a plant with white measurement noise, norm-optimal ILC at a
constant gain stops at a noise floor, with ``γ_k = 1/k`` the noise-free
error keeps falling, its mean square like ``1/k``.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

import ilc_opt as ilc
from ilc_opt.errors import ArgumentError, ParameterError
from ilc_opt.laws.decaying import Constant

#: A small stable SISO model (poles 0.9, 0.6), relative degree 1.
MODEL = ilc.LinearModel([[0.9, 0.1], [0.0, 0.6]], [[0.0], [0.2]], [[1.0, 0.0]], dt=0.1)
N = 30
REFERENCE = np.sin(np.linspace(0.0, 2.0 * np.pi, N))[None, :]
SEEDS, TRIALS, NOISE = 20, 50, 0.05


def _norm_optimal():
    return ilc.NormOptimalILC(MODEL, Q=1.0, R=1e-4)


def _clean_errors(law_factory, seed):
    """``‖r − y_true‖²`` per trial of one noisy run."""
    plant = ilc.PerturbedPlant(ilc.LinearPlant(MODEL), noise_std=NOISE, seed=seed)
    history = ilc.run_trials(plant, law_factory(), REFERENCE, TRIALS)
    clean = REFERENCE[None] - history.signals["y_true"]
    return np.sum(clean**2, axis=(1, 2))


@pytest.fixture(scope="module")
def mean_squares():
    """Mean over the seeds of the noise-free squared error per trial, constant and ``1/k``."""
    constant = [_clean_errors(_norm_optimal, seed) for seed in range(SEEDS)]
    decaying = [
        _clean_errors(lambda: ilc.DecayingGain(_norm_optimal(), "1/k"), seed)
        for seed in range(SEEDS)
    ]
    return np.mean(constant, axis=0), np.mean(decaying, axis=0)


def test_y_true_is_the_noise_free_output():
    plant = ilc.PerturbedPlant(ilc.LinearPlant(MODEL), noise_std=0.0, seed=0)
    history = ilc.run_trials(plant, _norm_optimal(), REFERENCE, 3)
    np.testing.assert_allclose(REFERENCE[None] - history.signals["y_true"], history.errors)


def test_decaying_gain_goes_below_the_noise_floor_of_the_constant_gain(mean_squares):
    constant, decaying = mean_squares
    ratio = np.sqrt(decaying[-1] / constant[-1])  # RMS over the seeds, after trial 50
    assert ratio <= 0.5, ratio


def test_mean_square_falls_like_one_over_k(mean_squares):
    _, decaying = mean_squares
    # trial k + 1 follows k updates: u is the mean of k noisy one-step inputs, MS ∝ 1/k
    ratio = decaying[10] / decaying[50 - 1]
    expected = 49 / 10
    assert expected / 2 <= ratio <= expected * 2, ratio


GAINS = {  # schedule -> γ_k written out independently of the parser
    "1/k": lambda k: 1 / k,
    "constant": lambda k: 1.0,
    "2/(k+3)": lambda k: 2 / (k + 3),
    0.3: lambda k: 0.3,
}


@pytest.mark.parametrize("schedule", [*GAINS, "callable"])
def test_each_update_is_the_inner_step_scaled(schedule):
    """On a noise-free plant, ``u_k + γ_k (L(u_k) − u_k)`` with ``L`` a twin law called directly."""
    gain = GAINS.get(schedule, lambda k: 0.5**k)
    law = ilc.DecayingGain(_norm_optimal(), gain if schedule == "callable" else schedule)
    twin = _norm_optimal()
    plant = ilc.LinearPlant(MODEL)
    u = np.zeros((1, N))
    for k in range(1, 5):
        e = REFERENCE - plant.run(u).y
        res = law.update(u, e)
        step = twin.update(u, e).u - u
        np.testing.assert_allclose(res.u, u + gain(k) * step, rtol=0, atol=1e-12)
        assert res.info["gamma"] == pytest.approx(gain(k), abs=1e-15)
        assert res.info["k"] == k and res.predicted_error_norm is None
        u = res.u


def test_beta_is_the_gain_of_the_step_taken():
    inner = ilc.GradientILC(MODEL, beta=0.5)
    law = ilc.DecayingGain(copy.deepcopy(inner), ilc.Harmonic(1.0, 1.0))
    u, e = np.zeros((1, N)), REFERENCE
    assert law.update(u, e).beta == pytest.approx(0.5 * inner.update(u, e).beta)


def test_schedules_parse_strictly():
    assert ilc.DecayingGain(_norm_optimal(), "1/k").schedule == ilc.Harmonic(1.0, 0.0)
    assert ilc.DecayingGain(_norm_optimal(), " 2.5 / (k - 0.5) ").schedule == ilc.Harmonic(
        2.5, -0.5
    )
    assert ilc.DecayingGain(_norm_optimal(), "constant").schedule == Constant(1.0)
    for bad in ["1/k^2", "k", "1/(k+)", "-1/k", "1/(k-1)", "constant gain", "0/k"]:
        with pytest.raises(ParameterError, match="schedule: "):
            ilc.DecayingGain(_norm_optimal(), bad)
    for bad in [None, True, b"1/k", [1.0]]:
        with pytest.raises(ArgumentError, match="schedule: expected '1/k'"):
            ilc.DecayingGain(_norm_optimal(), bad)
    with pytest.raises(ParameterError, match="schedule: expected a positive finite number"):
        ilc.DecayingGain(_norm_optimal(), -0.5)


def test_a_schedule_giving_no_positive_gain_is_refused_at_the_update():
    law = ilc.DecayingGain(_norm_optimal(), lambda k: 1.0 - k)
    with pytest.raises(ParameterError, match="positive finite gain γ_1, got 0"):
        law.update(np.zeros((1, N)), REFERENCE)
    assert law.updates == 0  # the failed update is not counted


def test_repr_shows_the_schedule_and_the_inner_law():
    text = repr(ilc.DecayingGain(_norm_optimal(), "2/(k+5)"))
    assert "schedule=Harmonic(a=2, b=5)" in text and text.startswith("DecayingGain(NormOptimalILC(")
    assert ilc.DecayingGain(_norm_optimal(), "1/k").warm_started is True


def test_a_warm_started_inner_law_is_updated_with_the_inputs_applied():
    """The constrained (warm-started) law's twin, fed the applied ``u_k``: the same iterates."""
    bounds = ilc.Bounds(u_min=-3.0, u_max=3.0)
    make = lambda: ilc.ConstrainedNormOptimalILC(MODEL, Q=1.0, R=1e-3, bounds=bounds)  # noqa: E731
    law, twin = ilc.DecayingGain(make(), "1/k"), make()
    plant = ilc.LinearPlant(MODEL)
    u = np.zeros((1, N))
    for k in range(1, 5):
        e = REFERENCE * 4.0 - plant.run(u).y  # a reference the bounds cut
        res = law.update(u, e)
        np.testing.assert_allclose(res.u, u + (twin.update(u, e).u - u) / k, atol=1e-8)
        assert np.all(np.abs(res.u) <= 3.0 + 1e-8)  # a convex combination keeps the input bounds
        u = res.u

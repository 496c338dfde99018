"""The divergence guard of run_trials and the Q filter."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

import ilc_opt as ilc

N = 60


@pytest.fixture
def mismatched(make_model, rng):
    """A plant whose true gain is 3× the model's: gradient ILC with β near 2/σ̄²
    of the model overshoots on the plant and diverges."""
    model = make_model(n=3, m=1, p=1)
    plant_model = ilc.LinearModel(model.A, 3.0 * model.B, model.C, None, dt=model.dt)
    ref = np.sin(np.linspace(0, 4 * np.pi, N))[None]
    law = ilc.GradientILC(model, beta=1.5 / ilc.LiftedOperator(model, N).norm() ** 2)
    return ilc.LinearPlant(plant_model), law, ref


def test_without_the_guard_the_mismatched_law_diverges(mismatched):
    plant, law, ref = mismatched
    hist = ilc.run_trials(plant, law, ref, 8)
    assert hist.error_norms[-1] > 5 * hist.error_norms[0]
    assert np.all(np.diff(hist.error_norms[2:]) > 0)


def test_fallback_learns_from_the_best_trial_with_a_smaller_step(mismatched):
    plant, law, ref = mismatched
    guard = ilc.DivergenceGuard(factor=1.2, shrink=0.5)
    hist = ilc.run_trials(plant, law, ref, 8, guard=guard)
    events = hist.metadata["guard_events"]
    assert events, "the guard must act on this plant"
    k = events[0]  # trial k diverged: the input of trial k+1 comes from the best trial
    best = int(np.argmin(hist.error_norms[:k]))
    scale = hist.metadata["step_scales"][k - 1]
    assert scale == 0.5
    u_b, e_b = hist.inputs[best], hist.errors[best]
    expected = u_b + scale * (law.update(u_b, e_b).u - u_b)
    np.testing.assert_allclose(hist.inputs[k], expected, atol=1e-12)
    unguarded = ilc.run_trials(plant, law, ref, 8)
    assert hist.error_norms[-1] < unguarded.error_norms[-1]


def test_stop_ends_the_run_at_the_first_divergence(mismatched):
    plant, law, ref = mismatched
    hist = ilc.run_trials(plant, law, ref, 8, guard=ilc.DivergenceGuard(action="stop"))
    k = hist.metadata["guard_events"][0]
    assert hist.trials == k and "stopped" in hist.metadata


def test_guard_parameters_are_checked():
    for kw in ({"factor": 0.5}, {"shrink": 1.5}, {"action": "panic"}):
        with pytest.raises(ilc.ParameterError):
            ilc.DivergenceGuard(**kw)


def test_q_filter_is_zero_phase_with_the_squared_butterworth_gain(make_model):
    model = make_model(n=3, m=1, p=1)
    dt, cutoff = model.dt, 1.0  # Nyquist 5 Hz
    q = ilc.QFiltered(ilc.GradientILC(model), cutoff=cutoff, dt=dt, order=2)
    t = dt * np.arange(2000)
    for f in (0.2, 3.0):
        x = np.sin(2 * np.pi * f * t)[None]
        y = q.filter(x)
        mid = slice(500, 1500)  # away from the ends
        b, a = scipy.signal.butter(2, cutoff / (0.5 / dt))
        gain = abs(scipy.signal.freqz(b, a, worN=[f], fs=1 / dt)[1][0]) ** 2
        fit = np.linalg.lstsq(x[0, mid, None], y[0, mid], rcond=None)[0][0]
        assert np.isclose(fit, gain, rtol=1e-2)  # in phase (no quadrature part), |H|²
        assert np.linalg.norm(y[0, mid] - fit * x[0, mid]) < 1e-2 * np.linalg.norm(x[0, mid])


def test_q_filtered_law_ignores_high_frequency_noise(make_model, rng):
    model = make_model(n=3, m=1, p=1)

    class Noisy(ilc.LinearPlant):
        def run(self, u):
            data = super().run(u)
            return ilc.TrialData(y=data.y + 0.05 * rng.standard_normal(data.y.shape))

    ref = np.sin(np.linspace(0, 2 * np.pi, 400))[None]
    plain = ilc.run_trials(Noisy(model), ilc.GradientILC(model), ref, 10)
    filt = ilc.run_trials(
        Noisy(model), ilc.QFiltered(ilc.GradientILC(model), cutoff=0.5, dt=model.dt), ref, 10
    )
    rough = [np.linalg.norm(np.diff(h.inputs[-1])) for h in (plain, filt)]
    assert rough[1] < rough[0] / 3
    with pytest.raises(ilc.ParameterError, match="Nyquist"):
        ilc.QFiltered(ilc.GradientILC(model), cutoff=100.0, dt=model.dt)


def test_the_guard_decision_by_hand():
    """The one decision of run_trials and the experiment, against the rule worked out by hand:
    diverged iff ‖e_k‖ > factor · min_{j<k} ‖e_j‖, the first minimum being the best trial."""
    guard = ilc.DivergenceGuard(factor=1.2, shrink=0.5)
    first = guard.decide([3.0])
    assert (first.diverged, first.base_trial, first.best_trial, first.scale) == (False, 1, None, 1)
    calm = guard.decide([1.0, 0.5, 0.5, 0.6], scale=0.25)  # 0.6 = 1.2 · 0.5 is not above it
    assert (calm.diverged, calm.base_trial, calm.best_trial, calm.scale) == (False, 4, 2, 0.25)
    fall = guard.decide([1.0, 0.5, 0.5, 0.61], scale=0.25)
    assert (fall.diverged, fall.stop, fall.base_trial, fall.best_trial) == (True, False, 2, 2)
    assert fall.scale == 0.125 and fall.event(guard)["best_error_norm"] == 0.5
    stop = ilc.DivergenceGuard(factor=2.0, action="stop").decide([4.0, 1.0, 2.5])
    assert (stop.diverged, stop.stop, stop.scale, stop.best_trial) == (True, True, 1.0, 2)
    assert stop.message == "trial 3: ‖e‖ = 2.5 > 2 × best 1"

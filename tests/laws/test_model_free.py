"""ModelFreeGradientILC against GradientILC on the true model; probes in the runner and History."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from ilc_opt import (
    GradientILC,
    History,
    ILCWarning,
    LinearModel,
    LinearPlant,
    ModelFreeGradientILC,
    ParameterError,
    from_lifted,
    lifted_matrix,
    run_trials,
    to_lifted,
)

N = 35


@pytest.mark.parametrize("shape", [(1, 1), (2, 2), (3, 2)])
def test_equals_gradient_on_the_true_model_trial_by_trial(make_model, rng, shape):
    m, p = shape
    model = make_model(4, m, p)
    plant = LinearPlant(model, offset=rng.standard_normal((p, N)), x0=rng.standard_normal(4))
    reference = rng.standard_normal((p, N))
    beta = 0.9 / np.linalg.norm(lifted_matrix(model, N), 2) ** 2
    free = run_trials(plant, ModelFreeGradientILC(beta, probe_scale=0.3), reference, 6)
    based = run_trials(plant, GradientILC(model, beta), reference, 6)
    scale = np.abs(based.inputs).max()
    np.testing.assert_allclose(free.inputs, based.inputs, rtol=0, atol=1e-9 * scale)
    # one probe per (output, input) pair after every trial but the last
    np.testing.assert_array_equal(free.probe_counts, [m * p] * 5 + [0])
    assert free.experiments == 6 + 5 * m * p
    # the probes are u_k + α T e_i on input l, in that order
    inputs, outputs = free.probes(2)
    e = free.errors[1]
    expected = free.inputs[1].copy()
    expected[m - 1] += 0.3 * e[0, ::-1]
    np.testing.assert_allclose(inputs[m - 1], expected, rtol=1e-12)
    np.testing.assert_allclose(outputs[m - 1], plant.run(inputs[m - 1]).y, rtol=1e-12)


def test_power_iteration_estimates_the_step_from_probes(square_model, rng):
    plant = LinearPlant(square_model)
    reference = rng.standard_normal((2, N))
    law = ModelFreeGradientILC(None, power_iterations=25)
    hist = run_trials(plant, law, reference, 4)
    sigma = np.linalg.norm(lifted_matrix(square_model, N), 2)
    # Rayleigh quotients: never above σ̄², close after 25 steps
    assert hist.betas[0] >= 1 / sigma**2 * (1 - 1e-12)
    assert hist.betas[0] == pytest.approx(1 / sigma**2, rel=1e-3)
    assert hist.betas[1] == hist.betas[0]
    first = law.probe_count(2, 2, first=True)
    assert first == 4 + 25 + 24 * 4
    np.testing.assert_array_equal(hist.probe_counts, [first, 4, 4, 0])
    assert np.all(np.diff(hist.error_norms) < 0)


def test_probes_are_recorded_in_the_saved_history(square_model, rng, tmp_path):
    plant = LinearPlant(square_model)
    hist = run_trials(plant, ModelFreeGradientILC(0.01), rng.standard_normal((2, N)), 3)
    back = History.load(hist.save(tmp_path / "h.npz"))
    np.testing.assert_array_equal(back.probe_inputs, hist.probe_inputs)
    np.testing.assert_array_equal(back.probe_outputs, hist.probe_outputs)
    np.testing.assert_array_equal(back.probe_counts, [4, 4, 0])
    assert back.experiments == 11


def test_a_plant_that_cannot_probe_is_refused(square_model):
    class Bench(LinearPlant):
        supports_probes = False

    with pytest.raises(ParameterError, match="cannot run them"):
        run_trials(Bench(square_model), ModelFreeGradientILC(0.1), np.zeros((2, 5)), 2)


def test_missing_or_extra_probes_are_refused(square_model, rng):
    law = ModelFreeGradientILC(0.1)
    u, e, y = np.zeros((2, N)), rng.standard_normal((2, N)), rng.standard_normal((2, N))
    with pytest.raises(ParameterError, match="expected more probe experiments"):
        law.update(u, e, y, probes=[y])
    with pytest.raises(ParameterError, match="expected 4 probe experiments"):
        law.update(u, e, y, probes=[y] * 5)
    with pytest.raises(ParameterError, match="measured outputs y"):
        law.update(u, e)
    with pytest.raises(ParameterError, match="beta: expected a positive"):
        ModelFreeGradientILC(-1.0)


def measured_gradient(plant, reference):
    """``Gᵀ e_1`` as the law measures it: with ``β = 1`` and ``u_1 = 0``, ``u_2 = Gᵀ e_1``."""
    hist = run_trials(plant, ModelFreeGradientILC(1.0, probe_scale=0.5), reference, 2)
    return hist.inputs[1] - hist.inputs[0], hist.errors[0]


def test_probe_is_exact_on_a_time_invariant_plant_and_silent(make_model, rng):
    model = make_model(4, 2, 2)
    plant = LinearPlant(model, x0=rng.standard_normal(4))
    reference = rng.standard_normal((2, N))
    with warnings.catch_warnings():
        warnings.simplefilter("error", ILCWarning)
        g, e = measured_gradient(plant, reference)
    dense = from_lifted(lifted_matrix(model, N).T @ to_lifted(e), 2)  # the dense lifted Gᵀe
    np.testing.assert_allclose(g, dense, rtol=0, atol=1e-10 * np.abs(dense).max())


def test_probe_is_off_on_a_time_varying_plant_and_says_so(rng):
    """T G T ≠ Gᵀ when G is not Toeplitz: the measured direction is no gradient, and a warning."""
    n, T = 3, N + 2
    A = np.stack([0.5 * np.eye(n) + 0.15 * rng.standard_normal((n, n)) for _ in range(T)])
    model = LinearModel(A, rng.standard_normal((T, n, 1)), rng.standard_normal((T, 1, n)), dt=0.1)
    plant = LinearPlant(model)
    assert plant.time_varying
    reference = rng.standard_normal((1, N))
    with pytest.warns(ILCWarning, match="time-varying") as caught:
        g, e = measured_gradient(plant, reference)
    assert len(caught) == 1
    dense = from_lifted(lifted_matrix(model, N).T @ to_lifted(e), 1)
    off = np.linalg.norm(g - dense) / np.linalg.norm(dense)
    # what the probe measures is the gradient of the time-reversed plant, T G T e
    G = lifted_matrix(model, N)
    reversed_ = from_lifted((G[::-1, ::-1] @ to_lifted(e)), 1)
    np.testing.assert_allclose(g, reversed_, rtol=0, atol=1e-10 * np.abs(reversed_).max())
    assert off > 0.2, off

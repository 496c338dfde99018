"""ModelFreeGradientILC against GradientILC on the true model; probes in the runner and History."""

from __future__ import annotations

import numpy as np
import pytest

from ilc_opt import (
    GradientILC,
    History,
    LinearPlant,
    ModelFreeGradientILC,
    ParameterError,
    lifted_matrix,
    run_trials,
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

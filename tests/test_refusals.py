"""What would silently go wrong is refused with an ILCError that says what was expected."""

from __future__ import annotations

import numpy as np
import pytest

import ilc_opt as ilc
import ilc_opt.lifted.operator


@pytest.fixture
def model(make_model):
    return make_model(4, 2, 2)


# -- complex numbers, text, ragged arrays, None ---------------------------------------------
def test_complex_arrays_are_refused_not_cut_to_their_real_part(model):
    A = np.diag([0.5 + 0.1j, 0.4])
    with pytest.raises(ilc.ParameterError, match="complex"):
        ilc.LinearModel(A, np.ones((2, 1)), np.ones((1, 2)), dt=1.0)
    with pytest.raises(ilc.ParameterError, match="complex"):
        ilc.LinearModel(np.eye(2) * 0.5, [[1j], [0]], [[1, 0]], dt=1.0)
    law = ilc.GradientILC(model)
    u, e = np.zeros((2, 10)), np.ones((2, 10))
    with pytest.raises(ilc.ParameterError, match="e: expected real"):
        law.update(u, e + 0j)
    with pytest.raises(ilc.ParameterError, match="u: expected real"):
        law.update(u + 1j, e)
    with pytest.raises(ilc.ParameterError, match="complex"):
        ilc.NormOptimalILC(model, 1.0, 1.0).update(u, [[1 + 1j] * 10, [0] * 10])


def test_text_and_ragged_arrays_give_an_ilc_error(model):
    law = ilc.OptimalGainGradientILC(model, 1e-3)
    u = np.zeros((2, 3))
    with pytest.raises(ilc.ParameterError, match="string"):
        law.update(u, "1 2 3")
    with pytest.raises(ilc.ParameterError, match="text"):
        law.update(u, [["1", "2", "x"], ["1", "2", "3"]])
    with pytest.raises(ilc.DimensionError, match="different lengths"):
        law.update(u, [[1.0, 2.0, 3.0], [1.0, 2.0]])
    with pytest.raises(ilc.DimensionError, match="different lengths"):
        ilc.LinearModel([[0.5, 0], [0.1]], [[1], [0]], [[1, 0]], dt=1.0)
    with pytest.raises(ilc.ParameterError, match="w"):
        ilc.OptimalGainGradientILC(model, "small")
    with pytest.raises(ilc.ParameterError, match="beta"):
        ilc.GradientILC(model, "0.1")


def test_none_for_a_plant_law_or_model_is_a_parameter_error(model):
    plant, law = ilc.LinearPlant(model), ilc.GradientILC(model)
    reference = np.zeros((2, 5))
    with pytest.raises(ilc.ParameterError, match="law"):
        ilc.run_trials(plant, None, reference, 2)
    with pytest.raises(ilc.ParameterError, match="plant"):
        ilc.run_trials(None, law, reference, 2)
    for call in (
        lambda: ilc.lifted_matrix(None, 5),
        lambda: ilc.LiftedOperator(None, 5),
        lambda: ilc.GradientILC(None),
        lambda: ilc.NormOptimalILC(None, 1.0, 1.0),
        lambda: ilc.LinearPlant(None),
    ):
        with pytest.raises(ilc.ParameterError, match="got None"):
            call()
    with pytest.raises(ilc.ParameterError, match="None"):
        ilc.LinearModel(None, [[1]], [[1]], dt=1.0)


# -- huge errors and non-finite outputs -------------------------------------------------------
def test_huge_finite_errors_give_finite_updates_and_norms(model, rng):
    """Regression: e = 1e200 gave an all-NaN input from the optimal-gain law and ‖e‖ = inf."""
    u = np.zeros((2, 30))
    e = 1e200 * rng.standard_normal((2, 30))
    # At 1e200 the weight w of eq 31 is negligible: the same step as w → 0 at scale one.
    pairs = [
        (ilc.OptimalGainGradientILC(model, 1e-6), ilc.OptimalGainGradientILC(model, 1e-300)),
        (ilc.GradientILC(model), ilc.GradientILC(model)),
    ]
    for law, same in pairs:
        res = law.update(u, e)
        assert np.all(np.isfinite(res.u)) and np.isfinite(res.predicted_error_norm)
        assert res.predicted_error_norm < np.sqrt(np.sum((e / 1e200) ** 2)) * 1e200
        plain = same.update(u, e / 1e200)
        np.testing.assert_allclose(res.u, 1e200 * plain.u, rtol=1e-10)
        assert res.predicted_error_norm == pytest.approx(1e200 * plain.predicted_error_norm)
    history = ilc.History(
        inputs=u[None], outputs=-e[None], errors=e[None], reference=np.zeros((2, 30))
    )
    assert np.isfinite(history.error_norms[0]) and np.isfinite(history.channel_error_norms).all()
    assert history.error_norms[0] == pytest.approx(1e200 * np.linalg.norm(e / 1e200))


def test_a_law_whose_output_overflows_raises_naming_the_law_and_the_trial(model):
    law = ilc.GradientILC(model, beta=1e300, allow_divergent=True)
    with pytest.raises(ilc.NonFiniteError, match=r"GradientILC \(gradient\)"):
        law.update(np.zeros((2, 10)), np.full((2, 10), 1e10))

    class Plant:
        n_inputs = n_outputs = 2
        relative_degree = 1

        def run(self, u):
            return ilc.TrialData(y=np.full((2, 10), 1e10))

    with pytest.raises(
        ilc.NonFiniteError, match=r"after trial 1 \(gradient\).*GradientILC"
    ) as info:
        ilc.run_trials(Plant(), law, np.zeros((2, 10)), 3)
    assert info.value.trial == 1 and info.value.history.trials == 1


# -- lifted_matrix sizes ----------------------------------------------------------------------
def test_lifted_matrix_refuses_what_cannot_fit_in_memory(model, monkeypatch):
    """Regression: a 298 GiB MemoryError. Now a ParameterError before any allocation."""
    with pytest.raises(ilc.ParameterError, match=r"GiB.*LiftedOperator"):
        ilc.lifted_matrix(model, 2_000_000)
    monkeypatch.setattr(ilc_opt.lifted.operator, "_available_memory", lambda: 1000)
    with pytest.raises(ilc.ParameterError, match="needs"):
        ilc.lifted_matrix(model, 10)  # 3.2 kB > 1 kB available
    monkeypatch.setattr(ilc_opt.lifted.operator, "_available_memory", lambda: None)
    assert ilc.lifted_matrix(model, 10).shape == (20, 20)

"""Laws and plants on the studies' benches, and the studies that compare laws (moved here
from the law, lifted and plant tests: a core test imports no study)."""

from __future__ import annotations

import numpy as np
import pytest

import ilc_opt as ilc
from ilc_opt import ModelFreeGradientILC, run_trials


def test_converges_monotonically_on_the_nonlinear_hummingbird():
    from ilc_opt.studies.hummingbird_setup import PaperSetup, bench

    setup = PaperSetup()
    reference = setup.references()["sine"]  # the paper's trajectory I
    plant = bench(setup, reference)
    law = ModelFreeGradientILC(None, probe_scale=0.1, power_iterations=5)
    hist = run_trials(plant, law, reference, 6)
    norms = hist.error_norms
    assert np.all(np.diff(norms) < 0)
    assert norms[-1] < 0.1 * norms[0]
    assert hist.experiments == 6 + law.probe_count(3, 3, first=True) + 4 * 9


def test_custom_cost_study_gives_a_smoother_input():
    from ilc_opt.studies.custom_cost_study import run, table
    from ilc_opt.studies.report import roughness

    histories = run(trials=3)
    assert set(histories) == {"custom", "norm_optimal"}
    custom, norm_opt = histories["custom"], histories["norm_optimal"]
    assert roughness(custom.inputs[-1]) < roughness(norm_opt.inputs[-1])
    # Independent roughness: the sample-to-sample change written out.
    u = custom.inputs[-1]
    assert roughness(u) == pytest.approx(np.sqrt(np.sum((u[:, 1:] - u[:, :-1]) ** 2)))
    for hist in histories.values():
        assert np.all(np.diff(hist.error_norms) < 0), hist.error_norms
    text = table(histories)
    assert "custom" in text and "norm_optimal" in text


def test_adaptive_tightening_keeps_the_rotor_limits_with_the_hover_model_alone():
    """The Hummingbird step with the hover linearisation only: plain predictions let the
    rotors clip in every trial from the second; bounds shrunk by the last trial's
    misprediction keep them from the third (the first with a measured misprediction)."""
    from ilc_opt.models.hummingbird import rotor_speed_limits
    from ilc_opt.studies.hummingbird_setup import PaperSetup, bench
    from ilc_opt.studies.report import saturated_samples

    setup = PaperSetup()
    ref = setup.references()["step"]
    plant = bench(setup, ref)
    model, rotors = plant.linear_model(), rotor_speed_limits(plant.linear_model("u_total"))
    clipped = {}
    for tighten in (False, True):
        law = ilc.ConstrainedNormOptimalILC(
            model, setup.Q, setup.R, tighten=tighten, bounds=ilc.Bounds(signal_bounds=[rotors])
        )
        clipped[tighten] = saturated_samples(ilc.run_trials(plant, law, ref, 6))
    assert np.all(clipped[False][1:] > 0)
    assert np.all(clipped[True][2:] == 0)


def test_linearisation_along_a_trial_predicts_it_better_than_hover():
    """On a 30° sinusoid the trial-linearised closed loop predicts the response to a
    small input change to first order; the hover model does not."""
    from dataclasses import replace

    from ilc_opt.studies.hummingbird_setup import PaperSetup, bench

    setup = replace(PaperSetup(), amplitude_deg=30.0)
    ref = setup.references()["sine"]
    plant = bench(setup, ref)
    base = plant.run(np.zeros((3, setup.N)))
    dv = 2e-4 * np.sin(np.linspace(0, 6, setup.N))[None] * np.ones((3, 1))
    actual = plant.run(dv).y - base.y
    along = ilc.LiftedOperator(plant.linear_model_along(base.signals), setup.N).matvec(dv)
    hover = ilc.LiftedOperator(plant.linear_model(), setup.N).matvec(dv)
    err_along = np.linalg.norm(actual - along) / np.linalg.norm(actual)
    err_hover = np.linalg.norm(actual - hover) / np.linalg.norm(actual)
    assert err_along < 0.02
    assert err_along < err_hover / 5


def test_relinearisation_study_shortened():
    from ilc_opt.studies.relinearization import run_relinearization

    result = run_relinearization(
        amplitudes=(30.0,),
        trials=3,
        laws=("constrained_norm_optimal", "constrained_norm_optimal_relinearized"),
    )[30.0]
    hover = result["constrained_norm_optimal"]
    relin = result["constrained_norm_optimal_relinearized"]
    assert relin.error_norms[-1] < hover.error_norms[-1] / 3


def test_the_example_rigs_plant_is_a_plant():
    from ilc_opt.studies.example_experiment.rig import plant as rig_plant

    assert isinstance(rig_plant(), ilc.Plant)

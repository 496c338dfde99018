"""Rotor limits kept on the nonlinear bench: the sequential QPs of NonlinearPrediction.

The reference is the bench itself: the simulated trial (rotors clipped) that
the law's next input produces, against what the law's last QP predicted for
it. The slew limit's linear form (a rate limit on ``sqrt`` of the rows) is
checked against the commanded speeds directly.
"""

from __future__ import annotations

import numpy as np
import pytest

import ilc_opt as ilc
from ilc_opt.models.hummingbird import HummingbirdParams, rotor_speed_limits, rotor_speeds
from ilc_opt.studies.hummingbird_setup import PaperSetup, bench

P = HummingbirdParams()


@pytest.fixture(scope="module")
def step_update():
    """The first update of the constrained law on the paper's step (trial 1: PID alone)."""
    setup = PaperSetup()
    ref = setup.references()["step"]
    plant = bench(setup, ref)
    law = setup.law("constrained_norm_optimal", plant)
    first = plant.run(np.zeros((3, setup.N)))
    res = law.update(np.zeros((3, setup.N)), ref - first.y, y=first.y, signals=first.signals)
    return setup, plant, res


def test_predicted_and_simulated_rotor_speeds_agree_after_the_sqp(step_update):
    setup, plant, res = step_update
    report = res.info["prediction"]
    assert report["kind"] == "nonlinear" and report["converged"]
    assert report["iterations"] > 1  # the hover linearisation alone would not do
    predicted = rotor_speeds(report["linear_signals"]["u_total"])
    trial = plant.run(res.u)
    simulated = rotor_speeds(trial.signals["u_total"])
    assert np.abs(predicted - simulated).max() <= 1e-3  # rad/s
    # ... and so the limits hold on the bench: no rotor clips, the slew is kept.
    assert simulated.min() >= P.omega_min * (1 - 1e-6)
    assert simulated.max() <= P.omega_max * (1 + 1e-6)
    assert np.isclose(simulated.min(), P.omega_min, rtol=1e-5)  # the limit binds
    slew = np.abs(np.diff(simulated, axis=1)).max()
    assert slew <= setup.rotor_slew * (1 + 1e-5)
    assert np.isclose(slew, setup.rotor_slew, rtol=1e-5)  # so does the slew limit
    clipped = np.any(np.abs(trial.signals["u_applied"] - trial.signals["u_total"]) > 1e-9)
    assert not clipped


def test_the_slew_limit_is_a_rate_limit_on_the_rotor_speeds():
    """rate_of gives Ω = sqrt(Ω²) and dΩ/dΩ² = 1/(2Ω) (floored at Ω_min)."""
    total = ilc.LinearModel(np.zeros((1, 1)), np.zeros((1, 3)), np.zeros((3, 1)), np.eye(3), 0.02)
    c = rotor_speed_limits(total, slew=150.0)
    w2 = np.array([[400.0**2, 500.0**2, 10.0]])
    omega, slope = c.rate_of(w2)
    np.testing.assert_allclose(omega, [[400.0, 500.0, P.omega_min]])
    np.testing.assert_allclose(slope, 0.5 / omega)
    assert c.rate == 150.0
    with pytest.raises(ilc.ParameterError, match="slew"):
        rotor_speed_limits(total, slew=-1.0)

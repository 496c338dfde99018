"""LinearPlant's named signals against a python-control simulation of the same loop.

A DC motor (J = 0.01, b = 0.1, K = 0.01, R = 1, L = 0.5; speed out) under a
discrete PI at 10 ms, wired in python-control with the ILC feedforward ``v``
added to the PI's voltage: the plant's output (speed, relative degree 1) and
its logged total voltage ``V`` (relative degree 0, biproper) must be what
``control.forced_response`` gives for the same inputs, each on its own grid.
"""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

import ilc_opt as ilc

DT, N = 0.01, 120


def dc_motor_loop():
    J, b, K, R, L = 0.01, 0.1, 0.01, 1.0, 0.5
    motor = ct.ss(
        [[-b / J, K / J], [-K / L, -R / L]],
        [[0], [1 / L]],
        [[1, 0]],
        0,
        inputs=["V"],
        outputs=["omega"],
        name="motor",
    )
    z = ct.tf([1, 0], [1], DT)
    pi = ct.ss(20.0 + 60.0 * DT * z / (z - 1), inputs="e", outputs="u_pi", name="pi")
    err = ct.summing_junction(inputs=["r", "-omega"], output="e", dt=DT)
    volt = ct.summing_junction(inputs=["u_pi", "v"], output="V", dt=DT)
    return ct.interconnect(
        [ct.c2d(motor, DT, "zoh"), pi, err, volt], inputs=["v", "r"], outputs=["omega", "V"]
    )


def simulate(loop, v, r):
    """python-control's response over N + 1 samples to v(0..N-1) (then 0) and r."""
    T = DT * np.arange(N + 1)
    U = np.vstack([np.append(v, 0.0), r])
    return ct.forced_response(loop, T, U).outputs


@pytest.fixture(scope="module")
def setup():
    loop = dc_motor_loop()
    model = ilc.LinearModel.from_statespace(loop["omega", "v"])
    voltage = ilc.LinearModel.from_statespace(loop["V", "v"])
    r = np.minimum(DT * np.arange(N + 1) / 0.3, 1.0) * 10.0  # rad/s, a ramp to 10
    free = simulate(loop, np.zeros(N), r)  # the loop's response to the reference alone
    plant = ilc.LinearPlant(
        model, offset=free[0:1, 1:], signal_models={"V": (voltage, free[1:2, :N])}
    )
    return loop, model, voltage, r, plant


def test_relative_degrees_differ(setup):
    _, model, voltage, _, plant = setup
    assert model.relative_degree == 1 and voltage.relative_degree == 0
    assert plant.signal_names == ("V",)


def test_outputs_and_voltage_match_python_control(setup, rng):
    loop, _, _, r, plant = setup
    v = rng.standard_normal(N)
    trial = plant.run(v[None])
    want = simulate(loop, v, r)
    np.testing.assert_allclose(trial.y[0], want[0, 1:], rtol=1e-9, atol=1e-9)  # ω(1..N)
    np.testing.assert_allclose(trial.signals["V"][0], want[1, :N], rtol=1e-9, atol=1e-9)


def test_bad_signal_models_are_refused(setup):
    _, model, voltage, _, _ = setup
    other_dt = ilc.LinearModel(voltage.A, voltage.B, voltage.C, voltage.D, 0.02)
    with pytest.raises(ilc.DimensionError, match="dt"):
        ilc.LinearPlant(model, signal_models={"V": other_dt})
    with pytest.raises(ilc.ModelError, match="LinearModel"):
        ilc.LinearPlant(model, signal_models={"V": (np.eye(2), None)})
    with pytest.raises(ilc.DimensionError, match="offset"):
        ilc.LinearPlant(
            model, offset=np.zeros((1, N)), signal_models={"V": (voltage, np.zeros((1, 7)))}
        )

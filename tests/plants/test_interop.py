"""python-control both ways: systems in and out, laws taking them, ILC in a closed loop."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from ilc_opt import (
    ArgumentError,
    FilterILC,
    GradientILC,
    LinearModel,
    LinearPlant,
    ModelError,
    model_inverse,
    run_trials,
)
from ilc_opt.plants.interop import closed_loop_ilc

control = pytest.importorskip("control")

DT = 0.05


@pytest.fixture
def plant_tf():
    """A lightly damped second-order plant, ZOH-discretised."""
    return control.c2d(control.tf([2.0], [1.0, 0.6, 4.0]), DT)


@pytest.fixture
def pi_controller():
    """A discrete PI controller with feed-through: C(z) = kp + ki dt z / (z - 1)."""
    kp, ki = 1.5, 2.0
    return control.tf([kp + ki * DT, -kp], [1.0, -1.0], DT)


def test_statespace_round_trip_keeps_matrices_names_and_dt(rng):
    A = 0.5 * rng.standard_normal((3, 3))
    sys_ = control.ss(
        A,
        rng.standard_normal((3, 2)),
        rng.standard_normal((2, 3)),
        rng.standard_normal((2, 2)),
        DT,
        inputs=["force", "torque"],
        outputs=["pos", "angle"],
        states=["a", "b", "c"],
    )
    model = LinearModel.from_statespace(sys_)
    assert model.input_names == ("force", "torque") and model.output_names == ("pos", "angle")
    back = model.to_statespace()
    assert isinstance(back, control.StateSpace) and back.dt == sys_.dt
    for name in "ABCD":
        np.testing.assert_array_equal(getattr(back, name), getattr(sys_, name))
    assert back.input_labels == sys_.input_labels and back.output_labels == sys_.output_labels
    assert back.state_labels == sys_.state_labels
    continuous = LinearModel([[-1.0]], [[1.0]], [[1.0]]).to_statespace()
    assert continuous.dt == 0


def test_transfer_function_reads_as_its_state_space(plant_tf, rng):
    model = LinearModel.from_statespace(plant_tf)
    assert model.dt == DT and model.input_names == ("u",) and model.output_names == ("y",)
    u = rng.standard_normal(60)
    _, y = model.simulate(u[None])
    want = control.forced_response(plant_tf, U=u).outputs
    np.testing.assert_allclose(y[0], want, rtol=1e-9, atol=1e-12)


def test_laws_and_plants_take_a_python_control_system(plant_tf, rng):
    ref = rng.standard_normal((1, 40))
    ours = run_trials(
        LinearPlant(LinearModel.from_statespace(plant_tf)),
        GradientILC(LinearModel.from_statespace(plant_tf)),
        ref,
        4,
    )
    theirs = run_trials(LinearPlant(plant_tf), GradientILC(plant_tf), ref, 4)
    np.testing.assert_allclose(theirs.outputs, ours.outputs, rtol=1e-12, atol=1e-14)


def test_refusals(monkeypatch):
    with pytest.raises(ModelError, match="A, B, C, D"):
        LinearModel.from_statespace(object())
    monkeypatch.setitem(sys.modules, "control", None)  # python-control not installed
    with pytest.raises(ModelError, match="pip install control"):
        LinearModel([[0.5]], [[1.0]], [[1.0]], None, DT).to_statespace()


def test_closed_loop_helper_matches_forced_response(plant_tf, pi_controller, rng):
    N = 80
    t = DT * np.arange(N)
    r = np.sin(2 * np.pi * 0.5 * t)[None]
    loop = closed_loop_ilc(plant_tf, pi_controller, r)
    plant = loop.plant()
    assert loop.model.input_names == ("u",) and loop.model.output_names == ("y",)
    assert set(plant.signal_names) == {"u", "u_controller"}
    f = 0.3 * rng.standard_normal((1, N))  # an ILC signal
    data = plant.run(f)
    # The same loop by python-control: y = P/(1+CP) f + PC/(1+PC) r, u = 1/(1+CP) f + C/(1+CP) r.
    rd = loop.model.relative_degree
    held = np.append(r[0], [r[0, -1]] * rd)
    padded = np.append(f[0], [0.0] * rd)
    P, C = plant_tf, pi_controller
    y_r = control.forced_response(control.feedback(P * C, 1), U=held).outputs
    y = control.forced_response(control.feedback(P, C), U=padded).outputs + y_r
    u = (
        control.forced_response(control.feedback(1, C * P), U=padded).outputs
        + control.forced_response(control.feedback(C, P), U=held).outputs
    )
    np.testing.assert_allclose(data.y[0], y[rd : rd + N], rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(data.signals["u"][0], u[:N], rtol=1e-8, atol=1e-10)
    # the controller's output has no feed-through from f here: logged on its grid v(1) ... v(N)
    rs = loop.signal_models["u_controller"][0].relative_degree
    v = (u - padded)[rs : rs + N]
    np.testing.assert_allclose(data.signals["u_controller"][0], v, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(loop.offset[0], y_r[rd : rd + N], rtol=1e-8, atol=1e-10)


def test_closed_loop_helper_learns_the_reference(plant_tf, pi_controller):
    N = 80
    r = np.sin(2 * np.pi * 0.5 * DT * np.arange(N))[None]
    loop = closed_loop_ilc(plant_tf, pi_controller, r)
    hist = run_trials(loop.plant(), GradientILC(loop.model), r, 30)
    assert hist.error_norms[-1] < 0.1 * hist.error_norms[0]
    assert np.all(np.diff(hist.error_norms) <= 1e-12)  # monotone: the model is the loop


def test_closed_loop_helper_at_the_reference_matches_forced_response(plant_tf, pi_controller, rng):
    """``at="reference"``: the ILC signal shifts the setpoint, ``u = C(r + f − y)``, so
    ``y = PC/(1+PC) (r + f)`` and ``u = C/(1+PC) (r + f)`` (python-control's loops)."""
    N = 80
    r = np.sin(2 * np.pi * 0.5 * DT * np.arange(N))[None]
    loop = closed_loop_ilc(plant_tf, pi_controller, r, at="reference")
    assert loop.model.input_names == ("y_shift",)
    f = 0.3 * rng.standard_normal((1, N))
    data = loop.plant().run(f)
    rd = loop.model.relative_degree
    shifted = np.append(r[0], [r[0, -1]] * rd) + np.append(f[0], [0.0] * rd)
    P, C = plant_tf, pi_controller
    y = control.forced_response(control.feedback(P * C, 1), U=shifted).outputs
    u = control.forced_response(control.feedback(C, P), U=shifted).outputs
    np.testing.assert_allclose(data.y[0], y[rd : rd + N], rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(data.signals["u"][0], u[:N], rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(data.signals["u_controller"][0], u[:N], rtol=1e-8, atol=1e-10)
    # the model is the loop from the reference: its inverse halves the error every trial
    law = FilterILC(model_inverse(loop.model, 0.5))
    norms = run_trials(loop.plant(), law, r, 5).error_norms
    np.testing.assert_allclose(norms[1:] / norms[:-1], 0.5, rtol=1e-7)


@pytest.mark.parametrize("bad", ["plant input", "ref", None])
def test_closed_loop_helper_refuses_an_unknown_place(plant_tf, pi_controller, bad):
    with pytest.raises(ArgumentError, match="at: expected 'input' or 'reference'"):
        closed_loop_ilc(plant_tf, pi_controller, np.zeros((1, 5)), at=bad)


def test_closed_loop_repr_is_short_and_names_what_it_holds(plant_tf, pi_controller):
    """No array is printed, whatever N: the model, the names, the shapes."""
    N = 5000
    loop = closed_loop_ilc(plant_tf, pi_controller, np.ones((1, N)))
    text = repr(loop)
    assert len(text) < 300 and "\n" not in text and "array" not in text
    assert repr(loop.model) in text and str(loop.model.output_names) in text
    assert loop.offset.shape == (1, N) and f"offset (1, {N})" in text
    for name, (_, offset) in loop.signal_models.items():
        assert f"{name} {offset.shape}" in text

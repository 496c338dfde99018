"""PID, closed loop and plants against plain numpy loops and the small-signal theory."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from ilc_opt import (
    PID,
    DimensionError,
    LiftedOperator,
    LinearModel,
    LinearPlant,
    Model,
    ModelError,
    ParameterError,
    Plant,
    SimulatedPlant,
    closed_loop,
)
from ilc_opt.models.hummingbird import rotor_actuator, torques_from_rotor_speeds


def rel_err(a, b) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def pid_numpy(kp, ki, kd, dt, tf, setpoint, y, hold, y0):
    """The PID equations of the feedback.py docstring, sample by sample.

    Returns ``(u, z)``: the controller output and the integrator *before*
    each sample's update.
    """
    c, N = setpoint.shape
    z, d, y_prev = np.zeros(c), np.zeros(c), np.asarray(y0, float)
    a = tf / (tf + dt)
    us, zs = [], []
    for t in range(N):
        e = setpoint[:, t] - y[:, t]
        d = a * d - kd * (y[:, t] - y_prev) / (tf + dt)
        us.append(kp * e + ki * z + d)
        zs.append(z.copy())
        z = z + dt * e * (1 - hold[:, t])
        y_prev = y[:, t]
    return np.array(us).T, np.array(zs).T


# -- PID -----------------------------------------------------------------------------
def test_pid_step_matches_documented_equations(rng):
    kp, ki, kd = np.array([1.5, 0.7]), np.array([0.4, 2.0]), np.array([0.3, 0.05])
    dt, tf = 0.02, 0.05
    pid = PID(kp, ki, kd, dt, tf=tf)
    assert pid.channels == 2 and pid.n_states == 6
    xc = ca.SX.sym("xc", 6)
    s, y, hold = (ca.SX.sym(n, 2) for n in ("s", "y", "hold"))
    u_expr, nxt = pid.step(xc, s, y, hold)
    step = ca.Function("pid", [xc, s, y, hold], [u_expr, nxt])

    N = 50
    setpoint = rng.standard_normal((2, N))
    meas = rng.standard_normal((2, N))
    holds = (rng.random((2, N)) < 0.3).astype(float)
    y0 = rng.standard_normal(2)
    u_ref, _ = pid_numpy(kp, ki, kd, dt, tf, setpoint, meas, holds, y0)

    state = pid.initial_state(y0)
    np.testing.assert_array_equal(state, np.concatenate([np.zeros(4), y0]))
    us = []
    for t in range(N):
        u, state = step(state, setpoint[:, t], meas[:, t], holds[:, t])
        us.append(np.asarray(u).reshape(-1))
        state = np.asarray(state).reshape(-1)
    np.testing.assert_allclose(np.array(us).T, u_ref, rtol=1e-12, atol=1e-14)


def test_pid_default_filter_and_scalar_gains():
    pid = PID(1.0, 0.5, 0.2, 0.1, channels=3)
    assert pid.tf == pytest.approx(0.2)
    np.testing.assert_array_equal(pid.kp, [1.0, 1.0, 1.0])
    # One step by hand: e = 0.5, d = -kd (y - y0) / (tf + dt), u = kp e + d.
    u, _ = pid.step(np.zeros(9), np.ones(3), 0.5 * np.ones(3))
    np.testing.assert_allclose(np.asarray(u).reshape(-1), 0.5 - 0.2 * 0.5 / 0.3)


def test_pid_matrices_reproduce_the_step(rng):
    pid = PID([1.0, 2.0], [0.3, 0.1], [0.2, 0.4], 0.05)
    K = pid.matrices()
    xc, s, y = rng.standard_normal(6), rng.standard_normal(2), rng.standard_normal(2)
    u, nxt = pid.step(xc, s, y)
    np.testing.assert_allclose(
        np.asarray(u).reshape(-1), K["Cc"] @ xc + K["Ds"] @ s + K["Dy"] @ y, rtol=1e-12
    )
    np.testing.assert_allclose(
        np.asarray(nxt).reshape(-1), K["Ac"] @ xc + K["Bs"] @ s + K["By"] @ y, rtol=1e-12
    )


def test_pid_validation():
    with pytest.raises(ParameterError, match="kd"):
        PID(1.0, 1.0, -1.0, 0.1)
    with pytest.raises(ParameterError, match="dt"):
        PID(1.0, 1.0, 1.0, 0.0)
    with pytest.raises(ParameterError, match="dt"):
        PID(1.0, 1.0, 1.0, -0.02)
    with pytest.raises(ParameterError, match="tf"):
        PID(1.0, 1.0, 1.0, 0.1, tf=0.0)
    with pytest.raises(DimensionError, match="lengths"):
        PID([1.0, 2.0], [1.0, 2.0, 3.0], 0.0, 0.1)


# -- closed loop -----------------------------------------------------------------------
def loop_numpy(plant: LinearModel, pid: PID, v, setpoint, ilc_input):
    """Plant + PID by hand: returns ``y(0..N-1)`` and ``u_total(0..N-1)`` from rest."""
    A, B, C = plant.A, plant.B, plant.C
    c, N = v.shape
    x = np.zeros(plant.n_states)
    z, d, y_prev = np.zeros(c), np.zeros(c), np.zeros(c)
    a = pid.tf / (pid.tf + pid.dt)
    ys, us = [], []
    for t in range(N):
        y = C @ x
        s = setpoint[:, t] + (v[:, t] if ilc_input == "reference" else 0)
        e = s - y
        d = a * d - pid.kd * (y - y_prev) / (pid.tf + pid.dt)
        u = pid.kp * e + pid.ki * z + d + (v[:, t] if ilc_input == "feedforward" else 0)
        ys.append(y)
        us.append(u)
        x = A @ x + B @ u
        z = z + pid.dt * e
        y_prev = y
    return np.array(ys).T, np.array(us).T


@pytest.mark.parametrize("ilc_input", ["feedforward", "reference"])
@pytest.mark.parametrize("output", ["y", "u_total"])
def test_closed_loop_matches_numpy_loop(make_model, rng, ilc_input, output):
    plant = make_model(4, 2, 2, dt=0.05)
    pid = PID([0.8, 0.5], [0.4, 0.2], [0.05, 0.02], 0.05)
    N = 30
    v, setpoint = rng.standard_normal((2, N)), rng.standard_normal((2, N))
    y_ref, u_ref = loop_numpy(plant, pid, v, setpoint, ilc_input)
    expected = y_ref if output == "y" else u_ref

    cl = closed_loop(plant, pid, ilc_input=ilc_input, output=output, include_setpoint=True)
    assert cl.dt == plant.dt and cl.n_states == 4 + 6
    assert (cl.n_inputs, cl.n_outputs) == (4, 2)
    _, y_cl = cl.simulate(np.vstack([v, setpoint]))
    np.testing.assert_allclose(y_cl, expected, rtol=1e-10, atol=1e-12)

    # Without the setpoint inputs: the response to v alone.
    cl_v = closed_loop(plant, pid, ilc_input=ilc_input, output=output)
    _, y_v = cl_v.simulate(v)
    y_only, u_only = loop_numpy(plant, pid, v, np.zeros_like(v), ilc_input)
    np.testing.assert_allclose(y_v, y_only if output == "y" else u_only, rtol=1e-10, atol=1e-12)


def test_closed_loop_relative_degrees(make_model):
    plant = make_model(4, 2, 2, dt=0.05)
    pid = PID(0.5, 0.1, 0.01, 0.05, channels=2)
    assert closed_loop(plant, pid).relative_degree == 1
    assert closed_loop(plant, pid, ilc_input="reference").relative_degree == 1
    assert closed_loop(plant, pid, output="u_total").relative_degree == 0
    np.testing.assert_array_equal(closed_loop(plant, pid, output="u_total").D, np.eye(2))


def test_closed_loop_validation(make_model):
    plant = make_model(4, 2, 2, dt=0.05)
    pid = PID(0.5, 0.1, 0.01, 0.05, channels=2)
    with pytest.raises(ModelError, match="strictly proper"):
        closed_loop(make_model(4, 2, 2, dt=0.05, relative_degree=0), pid)
    with pytest.raises(ModelError, match="dt"):
        closed_loop(make_model(4, 2, 2, dt=0.1), pid)
    with pytest.raises(DimensionError, match="inputs and outputs"):
        closed_loop(make_model(4, 3, 2, dt=0.05), pid)
    with pytest.raises(ModelError, match="discrete"):
        closed_loop(LinearModel(np.zeros((2, 2)), np.eye(2), np.eye(2)), pid)
    with pytest.raises(ParameterError, match="ilc_input"):
        closed_loop(plant, pid, ilc_input="setpoint")
    with pytest.raises(ParameterError, match="output"):
        closed_loop(plant, pid, output="x")


# -- simulated plant: small-signal model ---------------------------------------------------
N_HB = 40


@pytest.fixture(scope="module")
def hb_plants(hb_model, hb_pid, hb_params):
    """Hummingbird plants at hover with rotor clipping, zero reference, both ILC inputs."""
    zero = np.zeros((3, N_HB))
    act = rotor_actuator(hb_params)
    return {
        mode: SimulatedPlant(hb_model, hb_pid, zero, actuator=act, ilc_input=mode)
        for mode in ("feedforward", "reference")
    }


@pytest.mark.parametrize(
    ("mode", "output", "amplitude"),
    [
        ("feedforward", "y", 3e-5),  # N·m
        ("feedforward", "u_total", 3e-5),
        ("reference", "y", 1e-4),  # rad
        ("reference", "u_total", 1e-4),
    ],
)
def test_linear_model_predicts_simulated_plant(hb_plants, rng, mode, output, amplitude):
    plant = hb_plants[mode]
    G = LiftedOperator(plant.linear_model(output), N_HB)
    base = plant.run(np.zeros((3, N_HB)))
    v = amplitude * rng.standard_normal((3, N_HB))

    def measured(scale):
        run = plant.run(scale * v)
        if output == "y":
            return run.y - base.y
        # Hover is far from the limits: no clipping, applied = commanded.
        np.testing.assert_allclose(run.signals["u_applied"], run.signals["u_total"], atol=1e-15)
        return run.signals["u_total"] - base.signals["u_total"]

    err = rel_err(measured(1.0), G.matvec(v))
    assert err < 1e-4
    # The mismatch is the nonlinearity (second order), not a modelling error:
    # it shrinks in proportion to the amplitude.
    err_small = rel_err(measured(0.1), G.matvec(0.1 * v))
    assert err_small < 0.2 * err + 1e-9


def test_linear_model_time_grid(hb_plants, rng):
    """An input at sample j first moves y(j+1): outputs are y(1) ... y(N)."""
    plant = hb_plants["feedforward"]
    assert plant.linear_model().relative_degree == 1
    v = np.zeros((3, N_HB))
    v[0, 10] = 1e-5
    dy = plant.run(v).y - plant.run(np.zeros((3, N_HB))).y
    assert np.all(dy[:, :10] == 0)
    assert abs(dy[0, 10]) > 0


# -- simulated plant: actuator limits and anti-windup -----------------------------------------
def test_rotor_clipping_engages_for_large_torque(hb_model, hb_pid, hb_params):
    P = hb_params
    plant = SimulatedPlant(hb_model, hb_pid, np.zeros((3, N_HB)), actuator=rotor_actuator(P))
    v = np.zeros((3, N_HB))
    v[0, 5:10] = 1.0  # N·m: far beyond what the rotors can give at the held thrust
    run = plant.run(v)
    sig = run.signals
    assert set(sig) >= {"u_pid", "u_total", "u_applied", "rotor_speeds", "x"}
    assert sig["rotor_speeds"].shape == (4, N_HB) and sig["x"].shape == (6, N_HB)
    clipped = np.any(np.abs(sig["u_applied"] - sig["u_total"]) > 1e-9, axis=0)
    assert clipped[5:10].all()
    assert not clipped[:5].any()
    speeds = sig["rotor_speeds"]
    assert speeds.min() >= P.omega_min * (1 - 1e-12)
    assert speeds.max() <= P.omega_max * (1 + 1e-12)
    np.testing.assert_allclose(
        sig["u_applied"], torques_from_rotor_speeds(speeds, P), rtol=1e-10, atol=1e-14
    )
    np.testing.assert_allclose(sig["u_total"], sig["u_pid"] + v, rtol=1e-12, atol=1e-15)
    # Without clipping the same command rolls the bench further.
    free = SimulatedPlant(
        hb_model, hb_pid, np.zeros((3, N_HB)), actuator=rotor_actuator(P, clip=False)
    ).run(v)
    assert free.y[0, 10] > 1.2 * run.y[0, 10] > 0


def saturating_double_integrator(umax: float = 1.0):
    """``pos'' = u`` with an actuator that saturates at ``±umax``."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    model = Model(x, u, ca.vertcat(x[1], u), x[0], output_names=["pos"])
    c = ca.SX.sym("c")
    applied = ca.fmin(ca.fmax(c, -umax), umax)
    act = ca.Function("sat", [c], [applied, c - applied], ["u_command"], ["u_applied", "excess"])
    return model, act


def saturated_loop_numpy(pid, reference, x0, u_op, v, umax, anti_windup=True):
    """The SimulatedPlant loop by hand, with exact ZOH of the double integrator."""
    h = pid.dt
    Ad, Bd = np.array([[1.0, h], [0.0, 1.0]]), np.array([h**2 / 2, h])
    x = np.asarray(x0, float)
    z, d, y_prev = 0.0, 0.0, x[0]
    a = pid.tf / (pid.tf + h)
    log = {k: [] for k in ("y", "u_pid", "u_total", "u_applied", "excess", "z")}
    for t in range(reference.shape[1]):
        y = x[0]
        e = reference[0, t] - y
        d = a * d - pid.kd[0] * (y - y_prev) / (pid.tf + h)
        u_pid = pid.kp[0] * e + pid.ki[0] * z + d
        u_total = u_op + u_pid + v[0, t]
        u_app = min(max(u_total, -umax), umax)
        log["z"].append(z)
        held = anti_windup and u_app != u_total
        z = z + (0.0 if held else h * e)
        y_prev = y
        x = Ad @ x + Bd * u_app
        for k, val in (
            ("y", x[0]),
            ("u_pid", u_pid),
            ("u_total", u_total),
            ("u_applied", u_app),
            ("excess", u_total - u_app),
        ):
            log[k].append(val)
    return {k: np.array(val)[None, :] for k, val in log.items()}


def test_simulated_plant_matches_numpy_loop_with_anti_windup(rng):
    model, act = saturating_double_integrator(umax=1.0)
    pid = PID(6.0, 8.0, 1.5, 0.05)
    N = 60
    reference = np.ones((1, N))  # a step the actuator cannot follow at first
    x0, u_op = np.array([0.2, 0.0]), 0.05
    v = 0.1 * rng.standard_normal((1, N))
    plant = SimulatedPlant(model, pid, reference, x0=x0, u_op=[u_op], actuator=act)
    run = plant.run(v)
    ref = saturated_loop_numpy(pid, reference, x0, u_op, v, 1.0)
    np.testing.assert_allclose(run.y, ref["y"], rtol=1e-10, atol=1e-12)
    for key in ("u_pid", "u_total", "u_applied", "excess"):
        np.testing.assert_allclose(run.signals[key], ref[key], rtol=1e-10, atol=1e-12)
    sat = np.abs(ref["excess"][0]) > 0
    assert sat.any() and not sat.all()
    # The integrator was held while saturated ...
    z = ref["z"][0]
    assert np.all(np.diff(z)[sat[:-1]] == 0)
    # ... and that matters: integrating throughout gives a different trial.
    windup = saturated_loop_numpy(pid, reference, x0, u_op, v, 1.0, anti_windup=False)
    assert np.abs(windup["y"] - run.y).max() > 1e-2


def test_a_trial_from_another_initial_state_leaves_the_plant_as_it_was(rng):
    """run(u, x0=...) is the hand-written loop from that state; the plant's own x0 (its
    operating point) is untouched, so the next trial starts from it again."""
    model, act = saturating_double_integrator(umax=1.0)
    pid = PID(6.0, 8.0, 1.5, 0.05)
    reference = np.ones((1, 40))
    v = 0.1 * rng.standard_normal((1, 40))
    plant = SimulatedPlant(model, pid, reference, x0=[0.2, 0.0], u_op=[0.05], actuator=act)
    moved = plant.run(v, x0=[-0.3, 0.4])
    expected = saturated_loop_numpy(pid, reference, [-0.3, 0.4], 0.05, v, 1.0)
    np.testing.assert_allclose(moved.y, expected["y"], rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(plant.x0, [0.2, 0.0])
    again = saturated_loop_numpy(pid, reference, [0.2, 0.0], 0.05, v, 1.0)
    np.testing.assert_allclose(plant.run(v).y, again["y"], rtol=1e-10, atol=1e-12)
    with pytest.raises(DimensionError, match="x0"):
        plant.run(v, x0=[0.0, 0.0, 0.0])


def test_simulated_plant_validation(hb_model, hb_pid):
    ref = np.zeros((3, 10))
    with pytest.raises(DimensionError, match="one per PID loop"):
        SimulatedPlant(hb_model, PID(1.0, 0.0, 0.0, 0.02, channels=2), ref)
    with pytest.raises(ParameterError, match="ilc_input"):
        SimulatedPlant(hb_model, hb_pid, ref, ilc_input="torque")
    w = ca.SX.sym("w", 2)
    bad = ca.Function("bad", [w], [w])
    with pytest.raises(ModelError, match="actuator"):
        SimulatedPlant(hb_model, hb_pid, ref, actuator=bad)
    with pytest.raises(DimensionError, match="reference"):
        SimulatedPlant(hb_model, hb_pid, np.zeros((2, 10)))
    with pytest.raises(DimensionError, match="x0"):
        SimulatedPlant(hb_model, hb_pid, ref, x0=np.zeros(5))
    plant = SimulatedPlant(hb_model, hb_pid, ref)
    assert isinstance(plant, Plant)
    with pytest.raises(DimensionError, match="u"):
        plant.run(np.zeros((3, 11)))


def test_linear_model_refuses_a_reference_loop_without_proportional_gain(rng):
    """With ``kp = 0`` a setpoint shift first moves ``y`` two samples later (r = 2),
    which the samples ``y(1) ... y(N)`` that run() reports cannot represent."""
    model, _ = saturating_double_integrator()
    plant = SimulatedPlant(
        model, PID(0.0, 2.0, 0.5, 0.05), np.zeros((1, 20)), ilc_input="reference"
    )
    with pytest.raises(ModelError, match="relative degree"):
        plant.linear_model()


def test_u_total_model_matches_logged_samples_or_is_refused():
    model, _ = saturating_double_integrator(umax=1e6)
    N = 20
    plant = SimulatedPlant(model, PID(0.0, 2.0, 0.5, 0.05), np.zeros((1, N)), ilc_input="reference")
    try:
        lin = plant.linear_model("u_total")
    except ModelError:
        return  # refusing the model is a valid fix
    v = np.zeros((1, N))
    v[0, 3] = 1.0
    logged = plant.run(v).signals["u_total"] - plant.run(np.zeros((1, N))).signals["u_total"]
    np.testing.assert_allclose(LiftedOperator(lin, N).matvec(v), logged, rtol=1e-9, atol=1e-12)


# -- linear plant ---------------------------------------------------------------------
def test_linear_plant_is_g_u_plus_free_response_plus_offset(make_model, rng, shifted):
    model = make_model(5, 3, 2, relative_degree=2)
    N = 20
    x0, offset = rng.standard_normal(5), rng.standard_normal((2, N))
    plant = LinearPlant(model, offset=offset, x0=x0)
    assert isinstance(plant, Plant)
    assert (plant.n_inputs, plant.n_outputs, plant.dt) == (3, 2, model.dt)
    u = rng.standard_normal((3, N))
    run = plant.run(u)
    np.testing.assert_allclose(run.y, shifted(model, 2, u, x0) + offset, rtol=1e-10, atol=1e-12)
    assert run.signals == {} and plant.signal_names == ()  # it logs only signals it has
    # Without offset and initial state: pure G u, any N.
    bare = LinearPlant(model)
    np.testing.assert_allclose(
        bare.run(u[:, :7]).y, shifted(model, 2, u[:, :7]), rtol=1e-10, atol=1e-12
    )


def test_linear_plant_validation(mimo_model):
    plant = LinearPlant(mimo_model, offset=np.zeros((2, 10)))
    with pytest.raises(DimensionError, match="u"):
        plant.run(np.zeros((3, 11)))
    with pytest.raises(DimensionError, match="offset"):
        LinearPlant(mimo_model, offset=np.zeros((3, 10)))
    with pytest.raises(ModelError, match="discrete"):
        LinearPlant(LinearModel([[0.0]], [[1.0]], [[1.0]]))


def test_compiled_and_interpreted_trials_agree(hb_model, hb_pid):
    """The C-compiled trial (CasADi JIT) computes what the interpreter does."""
    ref = 0.1 * np.ones((3, 50))
    u = 1e-3 * np.sin(np.linspace(0, 3, 50))[None] * np.ones((3, 1))
    plain = SimulatedPlant(hb_model, hb_pid, ref, jit=False)
    assert plain.jit is False
    compiled = SimulatedPlant(hb_model, hb_pid, ref, jit=True)
    a, b = plain.run(u), compiled.run(u)
    np.testing.assert_allclose(b.y, a.y, rtol=1e-12, atol=1e-15)
    for name in a.signals:
        np.testing.assert_allclose(b.signals[name], a.signals[name], rtol=1e-12, atol=1e-15)

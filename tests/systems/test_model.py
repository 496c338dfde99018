"""Model: exact Jacobians against finite differences, simulation against SciPy."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ilc_opt import DimensionError, ILCError, Model, ModelError, ParameterError
from ilc_opt.models.hummingbird import rotor_speeds

# A non-trivial attitude operating point: all angles, rates and torques non-zero.
HB_X = np.array([0.3, -0.2, 0.5, 0.4, -0.3, 0.6])
HB_U = np.array([0.02, -0.03, 0.01])


def central_jacobian(fun, z: np.ndarray, step: float = 1e-6) -> np.ndarray:
    """Central finite-difference Jacobian of ``fun`` at ``z`` (error O(step²))."""
    cols = []
    for i in range(z.size):
        dz = np.zeros_like(z)
        dz[i] = step
        cols.append((fun(z + dz) - fun(z - dz)) / (2 * step))
    return np.array(cols).T


def duffing(kind=ca.SX) -> Model:
    """Forced Duffing oscillator with parameters and a nonlinear output.

    ``x1' = x2``, ``x2' = -delta x2 - alpha x1 - beta x1³ + gain u``,
    ``y = (sin x1, x1 x2 + c)``.
    """
    x, u = kind.sym("x", 2), kind.sym("u", 1)
    par = kind.sym("par", 5)
    delta, alpha, beta, gain, c = (par[i] for i in range(5))
    rhs = ca.vertcat(x[1], -delta * x[1] - alpha * x[0] - beta * x[0] ** 3 + gain * u[0])
    out = ca.vertcat(ca.sin(x[0]), x[0] * x[1] + c)
    return Model(
        x,
        u,
        rhs,
        out,
        parameters=par,
        parameter_values=[0.3, -1.0, 1.0, 2.0, 0.5],
        output_names=["s", "w"],
        name="duffing",
    )


def duffing_rhs(x, u, par):
    delta, alpha, beta, gain, _ = par
    return np.array([x[1], -delta * x[1] - alpha * x[0] - beta * x[0] ** 3 + gain * u[0]])


def duffing_out(x, par):
    return np.array([np.sin(x[0]), x[0] * x[1] + par[4]])


# -- linearisation --------------------------------------------------------------------
def test_hummingbird_operating_point_has_gyroscopic_coupling(hb_params):
    omega = rotor_speeds(HB_U[:, None], hb_params)[:, 0]
    omega_r = omega[0] - omega[1] + omega[2] - omega[3]
    assert abs(omega_r) > 1.0  # rad/s: the Jp Ωr terms are active at this point


def test_hummingbird_linearize_matches_central_differences(hb_model):
    lin = hb_model.linearize(HB_X, HB_U)
    A_fd = central_jacobian(lambda x: hb_model.rhs(x, HB_U), HB_X)
    B_fd = central_jacobian(lambda u: hb_model.rhs(HB_X, u), HB_U)
    C_fd = central_jacobian(lambda x: hb_model.output(x), HB_X)
    assert lin.dt is None
    assert lin.A.shape == (6, 6) and lin.B.shape == (6, 3) and lin.C.shape == (3, 6)
    np.testing.assert_allclose(lin.A, A_fd, rtol=1e-7, atol=1e-7 * np.abs(A_fd).max())
    np.testing.assert_allclose(lin.B, B_fd, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(lin.C, C_fd, atol=1e-9)
    np.testing.assert_array_equal(lin.D, np.zeros((3, 3)))
    # The gyroscopic term q Jp Ωr / Ixx makes ṗ depend on τθ (through Ωr); the
    # comparison above resolves it (|B[3, 1]| is well above the tolerance).
    assert abs(lin.B[3, 1]) > 1e-2


@pytest.mark.parametrize("kind", [ca.SX, ca.MX])
def test_generic_model_linearize_matches_central_differences(kind):
    model = duffing(kind)
    x, u = np.array([0.7, -0.4]), np.array([0.25])
    lin = model.linearize(x, u)
    np.testing.assert_allclose(
        lin.A, central_jacobian(lambda z: model.rhs(z, u), x), rtol=1e-8, atol=1e-8
    )
    np.testing.assert_allclose(
        lin.B, central_jacobian(lambda z: model.rhs(x, z), u), rtol=1e-8, atol=1e-8
    )
    np.testing.assert_allclose(
        lin.C, central_jacobian(lambda z: model.output(z), x), rtol=1e-8, atol=1e-8
    )
    # Analytic check of the one non-trivial row.
    delta, alpha, beta, gain, _ = model.parameter_values
    np.testing.assert_allclose(lin.A[1], [-alpha - 3 * beta * x[0] ** 2, -delta])
    np.testing.assert_allclose(lin.B[:, 0], [0.0, gain])
    assert lin.output_names == ("s", "w")


def test_rhs_and_output_use_default_and_overridden_parameters():
    model = duffing()
    x, u = np.array([0.7, -0.4]), np.array([0.25])
    par = model.parameter_values
    np.testing.assert_allclose(model.rhs(x, u), duffing_rhs(x, u, par), rtol=1e-14)
    np.testing.assert_allclose(model.output(x), duffing_out(x, par), rtol=1e-14)
    other = np.array([1.0, 2.0, -0.5, 3.0, -1.0])
    np.testing.assert_allclose(model.rhs(x, u, other), duffing_rhs(x, u, other), rtol=1e-14)
    np.testing.assert_allclose(model.output(x, other), duffing_out(x, other), rtol=1e-14)
    # The default values are a copy: mutating it changes nothing.
    model.parameter_values[:] = 0
    np.testing.assert_allclose(model.parameter_values, par)


def test_linearize_at_other_parameters_matches_differences():
    model = duffing()
    x, u = np.array([-0.9, 0.2]), np.array([1.0])
    other = np.array([0.1, 4.0, 2.0, 0.5, 0.0])
    lin = model.linearize(x, u, other)
    np.testing.assert_allclose(
        lin.A, central_jacobian(lambda z: model.rhs(z, u, other), x), rtol=1e-8, atol=1e-8
    )


# -- simulation -------------------------------------------------------------------------
def test_simulate_matches_solve_ivp_with_zero_order_hold(rng):
    model = duffing()
    par = model.parameter_values
    dt, N = 0.05, 30
    u = 0.5 * rng.standard_normal((1, N))
    x0 = np.array([0.4, -0.1])
    traj = model.simulate(x0, u, dt, substeps=10)

    x_ref = [x0]
    for k in range(N):
        sol = solve_ivp(
            lambda t, x, k=k: duffing_rhs(x, u[:, k], par),
            (0.0, dt),
            x_ref[-1],
            method="DOP853",
            rtol=1e-12,
            atol=1e-13,
        )
        x_ref.append(sol.y[:, -1])
    x_ref = np.array(x_ref).T
    np.testing.assert_allclose(traj.t, dt * np.arange(N + 1), rtol=1e-15)
    assert traj.x.shape == (2, N + 1) and traj.y.shape == (2, N + 1)
    np.testing.assert_allclose(traj.x, x_ref, rtol=0, atol=1e-9)
    y_ref = np.array([duffing_out(x_ref[:, k], par) for k in range(N + 1)]).T
    np.testing.assert_allclose(traj.y, y_ref, rtol=0, atol=1e-9)
    # The result is not trivially zero: the state moved.
    assert np.abs(np.diff(traj.x, axis=1)).max() > 1e-2


def test_simulate_with_other_parameters(rng):
    model = duffing()
    other = np.array([0.0, 1.0, 0.0, 1.0, 0.0])  # undamped harmonic oscillator
    x0 = np.array([1.0, 0.0])
    dt, N = 0.1, 20
    traj = model.simulate(x0, np.zeros((1, N)), dt, substeps=8, p=other)
    t = traj.t
    np.testing.assert_allclose(traj.x[0], np.cos(t), atol=1e-8)
    np.testing.assert_allclose(traj.x[1], -np.sin(t), atol=1e-8)


def test_rk4_step_is_one_zero_order_hold_step():
    model = duffing()
    par = model.parameter_values
    x0, u = np.array([0.2, 0.3]), np.array([0.7])
    step = model.rk4_step(0.01, substeps=2)
    x1 = np.asarray(step(x0, u, par)).reshape(-1)
    sol = solve_ivp(lambda t, x: duffing_rhs(x, u, par), (0, 0.01), x0, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(x1, sol.y[:, -1], atol=1e-12)


# -- validation ----------------------------------------------------------------------------
def test_rhs_size_mismatch_raises():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    with pytest.raises(DimensionError, match="rhs"):
        Model(x, u, x[0] + u, x[0])
    assert issubclass(DimensionError, ILCError)


def test_output_depending_on_input_raises():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    with pytest.raises(ModelError, match="outputs"):
        Model(x, u, ca.vertcat(x[1], u), x[0] + u)


def test_missing_parameter_values_raises():
    x, u, k = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("k")
    with pytest.raises(ModelError, match="parameter_values"):
        Model(x, u, ca.vertcat(x[1], -k * x[0] + u), x[0], parameters=k)


def test_wrong_number_of_parameter_values_raises():
    x, u, k = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("k")
    with pytest.raises(DimensionError, match="parameter_values"):
        Model(x, u, ca.vertcat(x[1], -k * x[0] + u), x[0], parameters=k, parameter_values=[1, 2])


def test_non_symbolic_states_raise():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    with pytest.raises(ModelError, match="symbolic"):
        Model(2 * x, u, ca.vertcat(x[1], u), x[0])


def test_non_casadi_expression_raises():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    with pytest.raises(ModelError, match="rhs"):
        Model(x, u, np.zeros(2), x[0])


def test_wrong_name_counts_raise():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    with pytest.raises(DimensionError, match="state_names"):
        Model(x, u, ca.vertcat(x[1], u), x[0], state_names=["a"])
    with pytest.raises(DimensionError, match="output_names"):
        Model(x, u, ca.vertcat(x[1], u), x[0], output_names=["a", "b"])


def test_evaluation_rejects_bad_arguments():
    model = duffing()
    with pytest.raises(DimensionError, match="x"):
        model.rhs([1.0, 2.0, 3.0], [0.0])
    with pytest.raises(DimensionError, match="u"):
        model.simulate([0.0, 0.0], np.zeros((2, 5)), 0.1)
    with pytest.raises(ParameterError, match="dt"):
        model.simulate([0.0, 0.0], np.zeros((1, 5)), 0.0)
    with pytest.raises(ParameterError, match="dt"):
        model.simulate([0.0, 0.0], np.zeros((1, 5)), -0.1)
    with pytest.raises(ParameterError, match="substeps"):
        model.simulate([0.0, 0.0], np.zeros((1, 5)), 0.1, substeps=0)


def test_names_and_sizes():
    x = ca.vertcat(ca.SX.sym("pos"), ca.SX.sym("vel"))
    u = ca.SX.sym("force")
    model = Model(x, u, ca.vertcat(x[1], u), x[0])
    assert (model.n_states, model.n_inputs, model.n_outputs) == (2, 1, 1)
    assert model.state_names == ("pos", "vel")
    assert model.input_names == ("force",)
    assert model.output_names == ("y0",)
    assert model.parameter_values.shape == (0,)

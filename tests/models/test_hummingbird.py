"""The Hummingbird model against its cited facts and independent physics."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ilc_opt import ParameterError
from ilc_opt.models.hummingbird import (
    HummingbirdParams,
    mixer_matrix,
    rotor_actuator,
    rotor_speeds,
    torques_from_rotor_speeds,
)

RPM = 2 * np.pi / 60  # rad/s per rpm
X_OP = np.array([0.3, -0.2, 0.5, 0.4, -0.3, 0.6])
U_OP = np.array([0.02, -0.03, 0.01])


def thrust_and_torques(omega: np.ndarray, P: HummingbirdParams) -> np.ndarray:
    """Corrected eq 14, component by component (correction 1 of docs/corrections.md)."""
    w2 = omega**2
    b, d, l = P.thrust_coeff, P.drag_coeff, P.arm_length  # noqa: E741
    return np.array(
        [
            b * w2.sum(axis=0),
            l * b * (w2[1] - w2[3]),
            l * b * (w2[2] - w2[0]),
            d * (w2[0] - w2[1] + w2[2] - w2[3]),
        ]
    )


def speeds_for(torques: np.ndarray, P: HummingbirdParams) -> np.ndarray:
    """Rotor speeds for ``[thrust, τ]`` by solving the component formulas above."""
    b, d, l = P.thrust_coeff, P.drag_coeff, P.arm_length  # noqa: E741
    M = np.array(
        [[b, b, b, b], [0, l * b, 0, -l * b], [-l * b, 0, l * b, 0], [d, -d, d, -d]], dtype=float
    )
    w2 = np.linalg.solve(M, np.concatenate([[P.thrust], torques]))
    assert np.all(w2 > 0)
    return np.sqrt(w2)


# -- parameters ------------------------------------------------------------------------
def test_default_parameters_are_the_documented_values(hb_params):
    P = hb_params
    assert (P.Ixx, P.Iyy, P.Izz) == (10.7e-3, 10.7e-3, 18.4e-3)
    assert P.Jp == 47e-6
    assert P.mass == 0.547
    assert P.arm_length == 0.168
    assert P.thrust_coeff == 5.572e-6
    assert P.drag_coeff == 1.368e-7
    assert P.omega_min == pytest.approx(1075 * RPM, rel=1e-12)
    assert P.omega_max == pytest.approx(8600 * RPM, rel=1e-12)
    assert P.omega_min == pytest.approx(112.6, abs=0.05)
    assert P.omega_max == pytest.approx(900.6, abs=0.05)
    assert P.thrust == pytest.approx(0.547 * 9.81, rel=1e-12)


def test_coefficients_convert_from_the_cited_rpm_values(hb_params):
    # GRASP testbed: 6.11e-8 N/rpm² and 1.5e-9 N·m/rpm².
    assert hb_params.thrust_coeff == pytest.approx(6.11e-8 / RPM**2, rel=1e-3)
    assert hb_params.drag_coeff == pytest.approx(1.5e-9 / RPM**2, rel=1e-3)


def test_thrust_follows_mass_and_can_be_set():
    assert HummingbirdParams(mass=1.0).thrust == pytest.approx(9.81)
    assert HummingbirdParams(thrust=3.0).thrust == 3.0


@pytest.mark.parametrize(
    "change",
    [{"Ixx": -1.0}, {"Jp": -1e-6}, {"mass": np.nan}, {"omega_min": 1000.0, "omega_max": 900.0}],
)
def test_invalid_parameters_raise(change):
    with pytest.raises(ParameterError):
        HummingbirdParams(**change)


# -- mixing (corrected eq 14) ----------------------------------------------------------------
def test_hover_rotor_speed(hb_params):
    omega = rotor_speeds(np.zeros((3, 1)), hb_params)
    hover = np.sqrt(hb_params.mass * 9.81 / (4 * hb_params.thrust_coeff))
    np.testing.assert_allclose(omega[:, 0], hover, rtol=1e-12)
    assert hover == pytest.approx(490.7, abs=0.05)


def test_mixing_matches_component_formulas(hb_params, rng):
    omega = rng.uniform(200.0, 800.0, size=(4, 10))
    expected = thrust_and_torques(omega, hb_params)
    np.testing.assert_allclose(mixer_matrix(hb_params) @ omega**2, expected, rtol=1e-12)
    np.testing.assert_allclose(
        torques_from_rotor_speeds(omega, hb_params), expected[1:], rtol=1e-12, atol=1e-18
    )


def test_rotor_speeds_solve_the_component_formulas(hb_params, rng):
    torques = rng.uniform(-0.05, 0.05, size=(3, 6))
    omega = rotor_speeds(torques, hb_params)
    for k in range(6):
        np.testing.assert_allclose(omega[:, k], speeds_for(torques[:, k], hb_params), rtol=1e-12)
    np.testing.assert_allclose(
        thrust_and_torques(omega, hb_params)[0], hb_params.thrust, rtol=1e-12
    )


def test_rotor_speeds_and_torques_are_inverses(hb_params, rng):
    torques = rng.uniform(-0.2, 0.2, size=(3, 20))
    np.testing.assert_allclose(
        torques_from_rotor_speeds(rotor_speeds(torques, hb_params), hb_params),
        torques,
        rtol=1e-10,
        atol=1e-13,
    )
    # Also when a demand needs reverse thrust on a rotor (Ωi² < 0).
    extreme = np.array([[0.0], [3.0], [0.0]])
    omega = rotor_speeds(extreme, hb_params)
    assert omega.min() < 0
    np.testing.assert_allclose(torques_from_rotor_speeds(omega, hb_params), extreme, atol=1e-12)
    omega = rng.uniform(150.0, 850.0, size=(4, 1))
    omega *= np.sqrt(hb_params.thrust / thrust_and_torques(omega, hb_params)[0])  # held thrust
    np.testing.assert_allclose(
        rotor_speeds(torques_from_rotor_speeds(omega, hb_params), hb_params), omega, rtol=1e-10
    )


def test_pure_yaw_torque_changes_rotor_speeds(hb_params):
    omega = rotor_speeds(np.array([[0.0], [0.0], [0.01]]), hb_params)[:, 0]
    hover = rotor_speeds(np.zeros((3, 1)), hb_params)[0, 0]
    # CW rotors 1 and 3 speed up, CCW rotors 2 and 4 slow down, thrust is held.
    assert omega[0] == pytest.approx(omega[2]) and omega[1] == pytest.approx(omega[3])
    assert omega[0] > hover + 10 and omega[1] < hover - 10
    # The paper's yaw row [d d d d] is d/b times the thrust row: no yaw authority.
    b, d = hb_params.thrust_coeff, hb_params.drag_coeff
    paper = mixer_matrix(hb_params).copy()
    paper[3] = d
    assert np.linalg.matrix_rank(paper) == 3
    paper_yaw = paper[3] @ omega**2
    assert paper_yaw == pytest.approx(d / b * hb_params.thrust, rel=1e-12)
    assert np.linalg.matrix_rank(mixer_matrix(hb_params)) == 4


# -- dynamics ------------------------------------------------------------------------------
def euler_rates(x, u, P, gyro_sign_q=-1.0):
    """Body-rate derivatives from Euler's equation, in numpy.

    ``I ω̇ = τ − ω × Iω − ω × h`` with the rotors' momentum ``h = −Jp Ωr e_z``
    (z up; CW rotors spin about −z). ``gyro_sign_q = +1`` reproduces the paper's
    printed (wrong) sign in the q̇ equation.
    """
    omega = speeds_for(u, P)
    omega_r = omega[0] - omega[1] + omega[2] - omega[3]
    w = x[3:]
    inertia = np.diag([P.Ixx, P.Iyy, P.Izz])
    h = np.array([0.0, 0.0, -P.Jp * omega_r])
    rhs = u - np.cross(w, inertia @ w) - np.cross(w, h)
    if gyro_sign_q > 0:  # the paper: +p Jp Ωr in q̇
        rhs[1] += 2 * w[0] * P.Jp * omega_r
    return np.linalg.solve(inertia, rhs)


def test_body_rates_follow_eulers_equation(hb_model, hb_params):
    rates = hb_model.rhs(X_OP, U_OP)[3:]
    np.testing.assert_allclose(rates, euler_rates(X_OP, U_OP, hb_params), rtol=1e-12)
    # The test can tell the signs apart: the paper's q̇ is off by more than rounding.
    paper = euler_rates(X_OP, U_OP, hb_params, gyro_sign_q=+1.0)
    assert abs(paper[1] - rates[1]) > 1e-3 * abs(rates[1])


def test_gyroscopic_terms_signs(hb_model, hb_params):
    # Only p or only q non-zero, so q r and p r products vanish: what is left of
    # ṗ and q̇ beyond τ/I is the gyroscopic term.
    P, u = hb_params, U_OP
    omega = speeds_for(u, P)
    omega_r = omega[0] - omega[1] + omega[2] - omega[3]
    x = np.array([0.0, 0.0, 0.0, 0.0, 0.5, 0.0])
    pdot = hb_model.rhs(x, u)[3]
    assert pdot == pytest.approx((u[0] + 0.5 * P.Jp * omega_r) / P.Ixx, rel=1e-12)
    x = np.array([0.0, 0.0, 0.0, 0.5, 0.0, 0.0])
    qdot = hb_model.rhs(x, u)[4]
    assert qdot == pytest.approx((u[1] - 0.5 * P.Jp * omega_r) / P.Iyy, rel=1e-12)


def test_kinematics_are_zyx_euler_angle_rates(hb_model):
    """Eq 9: the Euler-angle rates turn ``R = Rz(ψ) Ry(θ) Rx(φ)`` at body rate ``ω``.

    Checked through rotation matrices: ``Rᵀ dR/dt = [ω]×`` with ``dR/dt`` by
    central differences along the model's angle rates.
    """
    angles, w = X_OP[:3], X_OP[3:]
    eta_dot = hb_model.rhs(X_OP, U_OP)[:3]

    def R(eta):
        return Rotation.from_euler("ZYX", eta[::-1]).as_matrix()

    s = 1e-6
    dR = (R(angles + s * eta_dot) - R(angles - s * eta_dot)) / (2 * s)
    W = R(angles).T @ dR
    np.testing.assert_allclose(W, -W.T, atol=1e-8)  # skew-symmetric
    np.testing.assert_allclose([W[2, 1], W[0, 2], W[1, 0]], w, rtol=1e-7, atol=1e-9)


def test_outputs_are_the_angles(hb_model):
    assert hb_model.output_names == ("phi", "theta", "psi")
    assert hb_model.state_names == ("phi", "theta", "psi", "p", "q", "r")
    np.testing.assert_array_equal(hb_model.output(X_OP), X_OP[:3])


def test_model_uses_its_parameters():
    heavy = dataclasses.replace(HummingbirdParams(), Ixx=2 * 10.7e-3)
    from ilc_opt.models.hummingbird import attitude_model

    x = np.zeros(6)
    u = np.array([0.01, 0.0, 0.0])
    assert attitude_model(heavy).rhs(x, u)[3] == pytest.approx(0.01 / (2 * 10.7e-3))


def test_lag_and_disturbance_states_extend_the_attitude_model(hb_model, hb_params, rng):
    """With ``lag`` the body sees the lagged torques, with ``disturbance`` their sum with the
    constant states: the attitude rows are those of the plain model at that torque."""
    from ilc_opt.models.hummingbird import attitude_model

    x, u = X_OP, U_OP
    tau_a, d = 0.01 * rng.standard_normal(3), 0.01 * rng.standard_normal(3)
    both = attitude_model(hb_params, lag=0.1, disturbance=True)
    assert both.n_states == 12 and both.output_names == hb_model.output_names
    rhs = both.rhs(np.r_[x, tau_a, d], u)
    np.testing.assert_allclose(rhs[:6], hb_model.rhs(x, tau_a + d), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(rhs[6:9], (u - tau_a) / 0.1, rtol=1e-12)
    np.testing.assert_array_equal(rhs[9:], 0.0)
    disturbed = attitude_model(hb_params, disturbance=True).rhs(np.r_[x, d], u)
    np.testing.assert_allclose(disturbed[:6], hb_model.rhs(x, u + d), rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(attitude_model(hb_params).rhs(x, u), hb_model.rhs(x, u))
    with pytest.raises(ParameterError, match="lag"):
        attitude_model(lag=0.0)


# -- actuator ---------------------------------------------------------------------------
def test_rotor_actuator_passes_unclipped_commands(hb_params, rng):
    act = rotor_actuator(hb_params)
    assert act.name_out() == ["u_applied", "rotor_speeds"]
    for _ in range(5):
        u = rng.uniform(-0.05, 0.05, size=3)
        applied, speeds = (np.asarray(o).reshape(-1) for o in act(u))
        np.testing.assert_allclose(applied, u, rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(speeds, speeds_for(u, hb_params), rtol=1e-12)


def test_rotor_actuator_clips_to_speed_limits(hb_params):
    P = hb_params
    act = rotor_actuator(P)
    for u in ([3.0, 0.0, 0.0], [0.0, -3.0, 0.0], [0.0, 0.0, 1.0], [2.0, 2.0, -1.0]):
        u = np.asarray(u)
        applied, speeds = (np.asarray(o).reshape(-1) for o in act(u))
        assert np.all(speeds >= P.omega_min * (1 - 1e-12))
        assert np.all(speeds <= P.omega_max * (1 + 1e-12))
        # At least one rotor is at a limit, and the applied torque is what the
        # clipped speeds produce (computed here from the component formulas).
        at_limit = np.isclose(speeds, P.omega_min, rtol=1e-12) | np.isclose(
            speeds, P.omega_max, rtol=1e-12
        )
        assert at_limit.any()
        np.testing.assert_allclose(
            applied, thrust_and_torques(speeds, P)[1:], rtol=1e-12, atol=1e-15
        )
        assert np.linalg.norm(applied - u) > 1e-3 * np.linalg.norm(u)
        # The unclipped speeds of the same command lie outside the limits.
        raw = rotor_speeds(u[:, None], P)[:, 0]
        assert raw.min() < P.omega_min or raw.max() > P.omega_max


def test_rotor_actuator_with_other_true_rotors(hb_params):
    """Speeds from the nominal mixer and limits, torques from the true rotors' constants."""
    true = dataclasses.replace(hb_params, thrust_coeff=1.3 * hb_params.thrust_coeff)
    u = np.array([3.0, 0.01, 0.0])  # clips
    _, nominal_speeds = (np.asarray(o).reshape(-1) for o in rotor_actuator(hb_params)(u))
    applied, speeds = (np.asarray(o).reshape(-1) for o in rotor_actuator(hb_params, true=true)(u))
    np.testing.assert_array_equal(speeds, nominal_speeds)
    np.testing.assert_allclose(
        applied, thrust_and_torques(speeds, true)[1:], rtol=1e-12, atol=1e-15
    )
    with pytest.raises(ParameterError, match="clip"):
        rotor_actuator(hb_params, clip=False, true=true)


def test_rotor_actuator_without_clipping(hb_params):
    act = rotor_actuator(hb_params, clip=False)
    u = np.array([3.0, 0.0, 0.0])
    applied, speeds = (np.asarray(o).reshape(-1) for o in act(u))
    np.testing.assert_array_equal(applied, u)
    np.testing.assert_allclose(speeds, rotor_speeds(u[:, None], hb_params)[:, 0], rtol=1e-12)


def test_pure_yaw_torque_spins_up_about_z(hb_model, hb_params):
    """With p = q = 0 the gyroscopic terms vanish: ψ(t) = τψ t² / (2 Izz) exactly."""
    tau, dt, N = 0.01, 0.02, 25
    u = np.zeros((3, N))
    u[2] = tau
    traj = hb_model.simulate(np.zeros(6), u, dt)
    t = traj.t
    np.testing.assert_allclose(traj.y[2], tau * t**2 / (2 * hb_params.Izz), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(traj.x[5], tau * t / hb_params.Izz, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(traj.x[[0, 1, 3, 4]], 0.0)

"""AscTec Hummingbird on a 3-DOF attitude bench (paper eq 9, eqs 14–17).

Frame and rotor layout: body axes x forward, y left, z up;
rotor 1 front (CW seen from above), 2 left (CCW), 3 back (CW), 4 right (CCW).
The bench holds the position, so only the attitude ``(φ, θ, ψ)`` and the body
rates ``(p, q, r)`` move; the collective thrust is held at ``params.thrust``.

Corrections to the paper implemented here
------------------------------------------
1. **Eq 14, yaw row.** The paper's ``[d d d d]`` gives no yaw torque: the
   reaction torques of counter-rotating rotors cancel only with alternating
   signs. We use ``τψ = d (Ω1² − Ω2² + Ω3² − Ω4²)`` (see :func:`mixer_matrix`).
2. **Gyroscopic signs in eqs 15–16.** With the spin directions above and z up,
   the rotors' angular momentum is ``h = −Jp Ωr e_z`` with
   ``Ωr = Ω1 − Ω2 + Ω3 − Ω4`` (CW about z-up is negative). Euler's equation
   ``I ω̇ = τ − ω × Iω − ω × h`` and ``ω × h = (−q Jp Ωr, p Jp Ωr, 0)`` give
   ``+q Jp Ωr / Ixx`` in ``ṗ`` but ``−p Jp Ωr / Iyy`` in ``q̇``; the paper
   prints ``+`` in both.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ilc_opt import LinearModel, Model, ParameterError, SignalConstraint
from ilc_opt._checks import as_signal

__all__ = [
    "HummingbirdParams",
    "RotorSpeed",
    "attitude_model",
    "mixer_matrix",
    "rotor_actuator",
    "rotor_smoothness",
    "rotor_speed_limits",
    "rotor_speeds",
    "torques_from_rotor_speeds",
]

#: Standard gravity, m/s².
GRAVITY = 9.81


@dataclass(frozen=True)
class HummingbirdParams:
    """Physical constants of the AscTec Hummingbird.

    Attributes
    ----------
    Ixx, Iyy, Izz : float
        Body inertias, kg·m² (paper Table I: 10.7e-3, 10.7e-3, 18.4e-3).
    Jp : float
        Rotor inertia about its axis, kg·m² (Table I: 47e-6).
    mass : float
        kg (Table I: 0.547).
    arm_length : float
        Centre to rotor axis, m (Table I: 0.168).
    thrust_coeff : float
        ``b`` in ``T_i = b Ω_i²``, N·s² (5.572e-6; 6.11e-8 N/rpm² from Michael,
        Mellinger, Lindsey, Kumar, "The GRASP multiple micro-UAV testbed",
        IEEE Robotics & Automation Magazine, 2010, converted to rad/s).
    drag_coeff : float
        ``d`` in ``Q_i = d Ω_i²``, N·m·s² (1.368e-7; 1.5e-9 N·m/rpm², same source).
    omega_min, omega_max : float
        Rotor speed limits, rad/s (1075 and 8600 rpm: the AscTec Hummingbird
        SDK's motor command mapping).
    thrust : float
        The collective thrust held on the bench, N; defaults to ``mass · g``
        (hover, about 490.7 rad/s per rotor).
    """

    Ixx: float = 10.7e-3
    Iyy: float = 10.7e-3
    Izz: float = 18.4e-3
    Jp: float = 47e-6
    mass: float = 0.547
    arm_length: float = 0.168
    thrust_coeff: float = 5.572e-6
    drag_coeff: float = 1.368e-7
    omega_min: float = 1075 * 2 * np.pi / 60
    omega_max: float = 8600 * 2 * np.pi / 60
    thrust: float = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.thrust is None:
            object.__setattr__(self, "thrust", self.mass * GRAVITY)
        for name in (
            "Ixx",
            "Iyy",
            "Izz",
            "mass",
            "arm_length",
            "thrust_coeff",
            "drag_coeff",
            "omega_min",
            "omega_max",
            "thrust",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ParameterError(
                    f"HummingbirdParams.{name}: expected a positive number, got {value!r}"
                )
        if not (np.isfinite(self.Jp) and self.Jp >= 0):  # 0 switches the gyroscopic terms off
            raise ParameterError(f"HummingbirdParams.Jp: expected a number ≥ 0, got {self.Jp!r}")
        if self.omega_min >= self.omega_max:
            raise ParameterError(
                f"HummingbirdParams: expected omega_min < omega_max, got "
                f"{self.omega_min} >= {self.omega_max}"
            )


def mixer_matrix(params: HummingbirdParams | None = None) -> np.ndarray:
    """The corrected eq 14: ``[T, τφ, τθ, τψ]ᵀ = M [Ω1², Ω2², Ω3², Ω4²]ᵀ``.

    ``T = b ΣΩi²``, ``τφ = l b (Ω2² − Ω4²)``, ``τθ = l b (Ω3² − Ω1²)`` and
    ``τψ = d (Ω1² − Ω2² + Ω3² − Ω4²)``. The paper's yaw row ``[d d d d]``
    (correction 1 in the module docstring) would make ``M`` singular in yaw.

    Examples
    --------
    >>> M = mixer_matrix()
    >>> int(np.linalg.matrix_rank(M))
    4
    >>> round(float(np.sqrt(HummingbirdParams().thrust / (4 * M[0, 0]))), 1)  # hover, rad/s
    490.7
    """
    params = HummingbirdParams() if params is None else params
    b, d, lb = params.thrust_coeff, params.drag_coeff, params.arm_length * params.thrust_coeff
    return np.array(
        [
            [b, b, b, b],
            [0.0, lb, 0.0, -lb],
            [-lb, 0.0, lb, 0.0],
            [d, -d, d, -d],
        ]
    )


def _squared_speeds(u, params: HummingbirdParams):
    """``Ω²`` (4 rows) for torques ``u`` (3 rows) at the held thrust; numpy or CasADi."""
    Minv = np.linalg.inv(mixer_matrix(params))
    if isinstance(u, ca.SX | ca.MX):
        return ca.mtimes(ca.DM(Minv[:, :1] * params.thrust), ca.DM.ones(1, u.shape[1])) + ca.mtimes(
            ca.DM(Minv[:, 1:]), u
        )
    return Minv[:, :1] * params.thrust + Minv[:, 1:] @ u


def rotor_speeds(u: np.ndarray, params: HummingbirdParams | None = None) -> np.ndarray:
    """Rotor speeds (rad/s) that give body torques ``u`` at the held thrust.

    Inverts the corrected eq 14 (:func:`mixer_matrix`) for
    ``[params.thrust, τφ, τθ, τψ]``.

    Parameters
    ----------
    u : array_like, shape (3, N)
        Torques ``τφ, τθ, τψ`` in N·m.

    Returns
    -------
    ndarray, shape (4, N)
        ``Ω1 ... Ω4``. A demand that would need a negative ``Ωi²`` (reverse
        thrust) is returned as ``−sqrt(|Ωi²|)``, so it shows below every limit
        instead of vanishing; :func:`torques_from_rotor_speeds` inverts this.
    """
    params = HummingbirdParams() if params is None else params
    u = as_signal(u, 3, None, "u")
    sq = _squared_speeds(u, params)
    return np.sign(sq) * np.sqrt(np.abs(sq))


def torques_from_rotor_speeds(
    omega: np.ndarray, params: HummingbirdParams | None = None
) -> np.ndarray:
    """Body torques ``(3, N)`` from rotor speeds ``(4, N)`` (eq 14, corrected).

    The inverse of :func:`rotor_speeds`: uses ``Ωi |Ωi|`` for ``Ωi²``.
    """
    params = HummingbirdParams() if params is None else params
    omega = as_signal(omega, 4, None, "omega")
    return mixer_matrix(params)[1:] @ (omega * np.abs(omega))


def rotor_actuator(
    params: HummingbirdParams | None = None,
    clip: bool = True,
    *,
    true: HummingbirdParams | None = None,
) -> ca.Function:
    """The rotors as an actuator for :class:`ilc_opt.SimulatedPlant`.

    A CasADi function ``u_command (3) -> (u_applied (3), rotor_speeds (4))``.
    With ``clip`` each ``Ωi`` is held in ``[omega_min, omega_max]`` and the
    applied torques are those the clipped speeds produce; without it the
    command passes unchanged. Clipping rotors one by one couples the axes: a
    large roll command that saturates rotors 2 and 4 also changes the yaw
    torque, and (through the anti-windup of :class:`ilc_opt.SimulatedPlant`)
    holds the yaw integrator while it does.

    Parameters
    ----------
    params : HummingbirdParams, optional
        The constants the mixer (the firmware) computes the rotor speeds
        and their limits with; default nominal.
    clip : bool
        Hold each rotor speed within its limits.
    true : HummingbirdParams, optional
        The constants of the real rotors, which produce the torques from
        those speeds (a model mismatch; with ``clip`` only); default
        ``params``.
    """
    params = HummingbirdParams() if params is None else params
    u = ca.SX.sym("u_command", 3)
    sq = _squared_speeds(u, params)
    if clip:
        sq = ca.fmin(ca.fmax(sq, params.omega_min**2), params.omega_max**2)
        speeds = ca.sqrt(sq)
        if true is None:
            applied = ca.mtimes(ca.DM(mixer_matrix(params)[1:]), sq)
        else:  # the real rotors' torques from the commanded speeds
            applied = ca.mtimes(ca.DM(mixer_matrix(true)[1:]), speeds**2)
    elif true is not None:
        raise ParameterError("rotor_actuator: true= needs clip=True (rotors that produce torques)")
    else:
        applied = u
        speeds = ca.sign(sq) * ca.sqrt(ca.fabs(sq))
    return ca.Function(
        "rotors", [u], [applied, speeds], ["u_command"], ["u_applied", "rotor_speeds"]
    )


def attitude_model(
    params: HummingbirdParams | None = None, *, lag: float | None = None, disturbance: bool = False
) -> Model:
    """The 3-DOF attitude dynamics: eq 9 (kinematics) and eqs 15–17 (rates).

    States ``phi, theta, psi, p, q, r`` (rad, rad/s); inputs the body torques
    ``tau_phi, tau_theta, tau_psi`` (``u2, u3, u4`` of eq 14, N·m); outputs
    ``phi, theta, psi``::

        φ̇ = p + sinφ tanθ q + cosφ tanθ r                          (eq 9)
        θ̇ = cosφ q − sinφ r
        ψ̇ = (sinφ q + cosφ r) / cosθ
        ṗ = (τφ + q r (Iyy − Izz) + q Jp Ωr) / Ixx                 (eq 15)
        q̇ = (τθ + p r (Izz − Ixx) − p Jp Ωr) / Iyy                 (eq 16, sign corrected)
        ṙ = (τψ + p q (Ixx − Iyy)) / Izz                           (eq 17)

    ``Ωr = Ω1 − Ω2 + Ω3 − Ω4`` uses the rotor speeds that the corrected eq 14
    gives for the held thrust and the torques (corrections 1 and 2 of the
    module docstring). When :func:`rotor_actuator` clips, the clipped speeds
    no longer give the held thrust, so this ``Ωr`` (from the applied torques
    at the held thrust) differs slightly from the logged ``rotor_speeds``;
    with ``Jp = 47e-6`` kg·m² the effect on the rates is small.

    Two extensions model what a real bench adds (the robustness study's
    variants): with ``lag``, three states ``τa`` (the applied torques) follow
    the command, ``τ̇a = (u − τa)/lag``; with ``disturbance``, three constant
    states ``d`` (``ḋ = 0``, their value the initial state's) add to the
    torque. The body then sees ``τa + d`` (or ``u + d``, or ``τa``) in place
    of ``u``; the outputs stay the three angles.

    Parameters
    ----------
    params : HummingbirdParams, optional
        The physical constants; default nominal.
    lag : float, optional
        Actuator time constant, s (positive); none by default.
    disturbance : bool
        Add the three disturbance torque states.

    Raises
    ------
    ParameterError
        When ``lag`` is not a positive number.
    """
    params = HummingbirdParams() if params is None else params
    if lag is not None and not (np.isfinite(lag) and lag > 0):
        raise ParameterError(f"lag: expected a positive number, got {lag!r}")
    names = ["phi", "theta", "psi", "p", "q", "r"]
    x = ca.vertcat(*(ca.SX.sym(n) for n in names))
    u = ca.vertcat(*(ca.SX.sym(n) for n in ("tau_phi", "tau_theta", "tau_psi")))
    states, extra, torque = [x], [], u
    if lag is not None:
        applied = ca.SX.sym("tau_applied", 3)
        states.append(applied)
        names += ["tau_applied_phi", "tau_applied_theta", "tau_applied_psi"]
        extra.append((u - applied) / lag)
        torque = applied
    if disturbance:
        d = ca.SX.sym("d", 3)
        states.append(d)
        names += ["d_phi", "d_theta", "d_psi"]
        extra.append(ca.SX.zeros(3))
        torque = torque + d
    rhs = ca.vertcat(_attitude_rhs(x, torque, params), *extra)
    name = "hummingbird-3dof" if len(states) == 1 else "hummingbird-3dof-variant"
    return Model(
        ca.vertcat(*states), u, rhs, x[:3], state_names=names, output_names=names[:3], name=name
    )


def _attitude_rhs(x: ca.SX, u: ca.SX, params: HummingbirdParams) -> ca.SX:
    """``ẋ`` of eq 9 and eqs 15–17 for the six attitude states ``x`` and torques ``u``."""
    phi, theta, _psi, p, q, r = (x[i] for i in range(6))
    # Ωi² is floored at (1 rad/s)², not 0: a demand for reverse thrust then has
    # Ωi = 1 rad/s (negligible gyroscopic effect) and a finite derivative, where
    # sqrt(max(Ωi², 0)) would give an infinite one and NaN Jacobians.
    omega = ca.sqrt(ca.fmax(_squared_speeds(u, params), 1.0))
    omega_r = omega[0] - omega[1] + omega[2] - omega[3]
    P = params
    return ca.vertcat(
        p + ca.sin(phi) * ca.tan(theta) * q + ca.cos(phi) * ca.tan(theta) * r,
        ca.cos(phi) * q - ca.sin(phi) * r,
        (ca.sin(phi) * q + ca.cos(phi) * r) / ca.cos(theta),
        (u[0] + q * r * (P.Iyy - P.Izz) + q * P.Jp * omega_r) / P.Ixx,
        (u[1] + p * r * (P.Izz - P.Ixx) - p * P.Jp * omega_r) / P.Iyy,
        (u[2] + p * q * (P.Ixx - P.Iyy)) / P.Izz,
    )


class RotorSpeed:
    """``φ(Ω²) = Ω``: the rotor speed from its square, for a slew limit on ``Ω``.

    The slew limit ``|Ωi(t+1) − Ωi(t)| ≤ slew`` is a rate limit on
    ``φ(v) = sqrt(v)`` of the constrained rows ``v = Ω²``
    (``SignalConstraint.rate_of``); the QP takes it linearised at the
    prediction about which it is posed, ``φ'(v) = 1 / (2 sqrt(v))``, exact
    once a :class:`ilc_opt.NonlinearPrediction` has converged. Speeds below
    ``floor`` (reverse-thrust demands, ``v < floor²``) are taken as ``floor``.

    Parameters
    ----------
    floor : float
        Least speed, rad/s (the lower speed limit).
    """

    def __init__(self, floor: float) -> None:
        self.floor = float(floor)

    def __call__(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        omega = np.sqrt(np.maximum(values, self.floor**2))
        return omega, 0.5 / omega

    def __repr__(self) -> str:
        return f"RotorSpeed(floor={self.floor:g} rad/s)"


def rotor_smoothness(weight: float, params: HummingbirdParams | None = None) -> np.ndarray:
    """A smoothness weight on the torques that penalises changes of the rotor commands.

    With ``Ω² = c + T τ`` (corrected eq 14), ``‖Δ_t Ω²‖² = Δ_t τᵀ (Tᵀ T) Δ_t τ``;
    the returned ``(3, 3)`` matrix ``weight · Tᵀ T`` is the ``smoothness`` of
    :class:`ilc_opt.ConstrainedNormOptimalILC` that weights the sample-to-sample
    change of the squared rotor speeds. A yaw torque moves the rotors about
    3.4 times as much as a roll or pitch torque (``1/(4d)`` against
    ``1/(2 l b)``), so it is weighted about 11 times as much.

    Parameters
    ----------
    weight : float
        Weight per ``((rad/s)²)²`` of change, non-negative.
    params : HummingbirdParams, optional
    """
    params = HummingbirdParams() if params is None else params
    if not (np.isfinite(weight) and weight >= 0):
        raise ParameterError(f"rotor_smoothness: expected a weight >= 0, got {weight!r}")
    T = np.linalg.inv(mixer_matrix(params))[:, 1:]
    return float(weight) * T.T @ T


def rotor_speed_limits(
    total_input_model: LinearModel,
    params: HummingbirdParams | None = None,
    *,
    omega_min: float | None = None,
    omega_max: float | None = None,
    margin: float = 0.0,
    slew: float | None = None,
    signal: str = "u_total",
) -> SignalConstraint:
    """Rotor-speed limits ``Ω_min ≤ Ωi(t) ≤ Ω_max`` (and a slew limit) for the QP laws.

    By the corrected eq 14 the squared rotor speeds are affine in the total
    torques at the held thrust, ``Ω² = M⁻¹[T; τ] = c + T τ``, so the limits
    ``Ω_min² ≤ c + T τ_total ≤ Ω_max²`` are linear in the total torque
    command (PID plus feedforward). The prediction of the next trial's total
    torque starts from the logged ``u_total`` of the last trial. With
    ``slew``, ``|Ωi(t+1) − Ωi(t)| ≤ slew`` too (a rate limit on
    :class:`RotorSpeed` of the rows), so that the commands are ones a rotor
    can follow.

    Parameters
    ----------
    total_input_model : LinearModel
        Discrete model from the ILC signal to the total torques, e.g.
        ``SimulatedPlant.linear_model(output="u_total")``.
    params : HummingbirdParams, optional
        Physical constants; default ``HummingbirdParams()``.
    omega_min, omega_max : float, optional
        Limits in rad/s; default ``params.omega_min`` and ``params.omega_max``.
    margin : float
        Fraction of the speed range ``[omega_min, omega_max]`` kept free at
        each end, in ``[0, 0.5)``: the learned command then leaves the PID and
        the model error some authority before the rotors clip.
    slew : float, optional
        Largest change of each rotor's commanded speed from one sample to the
        next, rad/s per sample (positive); none by default.
    signal : str
        The logged signal holding the total torques.
    """
    params = HummingbirdParams() if params is None else params
    lo = params.omega_min if omega_min is None else float(omega_min)
    hi = params.omega_max if omega_max is None else float(omega_max)
    if not 0 <= lo < hi:
        raise ParameterError(
            f"rotor_speed_limits: expected 0 <= omega_min < omega_max, got {lo}, {hi}"
        )
    if not 0 <= margin < 0.5:
        raise ParameterError(f"rotor_speed_limits: expected 0 <= margin < 0.5, got {margin}")
    if slew is not None and not (np.isfinite(slew) and slew > 0):
        raise ParameterError(f"rotor_speed_limits: expected slew > 0 rad/s, got {slew!r}")
    lo, hi = lo + margin * (hi - lo), hi - margin * (hi - lo)
    Minv = np.linalg.inv(mixer_matrix(params))
    return SignalConstraint(
        signal=signal,
        model=total_input_model,
        lower=lo**2,
        upper=hi**2,
        matrix=Minv[:, 1:],
        offset=Minv[:, 0] * params.thrust,
        label="rotor speeds squared",
        rate=slew,
        rate_of=None if slew is None else RotorSpeed(max(lo, 1.0)),
    )

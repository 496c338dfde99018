"""Discrete PID per axis, and the closed loop that ILC acts on.

The PID is written once, as CasADi expressions (:meth:`PID.step`); the
simulated plant compiles those expressions and :func:`closed_loop` takes
their exact Jacobians, so the simulator and the linear model the laws trust
can never drift apart.
"""

from __future__ import annotations

from typing import Any, Literal

import casadi as ca
import numpy as np

from ilc_opt._checks import per_channel, positive_float, positive_int
from ilc_opt.errors import ArgumentError, DimensionError, ModelError, ParameterError
from ilc_opt.systems.linear import LinearModel, require_model

__all__ = ["PID", "closed_loop", "ilc_signal_names"]

IlcInput = Literal["feedforward", "reference"]
LoopOutput = Literal["y", "u_total"]


class PID:
    """A discrete PID controller, one independent loop per channel.

    For each channel, with setpoint ``s``, measurement ``y`` and sample time
    ``dt``::

        e(t)   = s(t) − y(t)
        d(t)   = a d(t−1) − kd (y(t) − y(t−1)) / (tf + dt),   a = tf / (tf + dt)
        u(t)   = kp e(t) + ki z(t) + d(t)
        z(t+1) = z(t) + dt e(t)            (held while the actuator saturates)

    The derivative acts on the measurement (no kick on setpoint steps) through
    the first-order filter ``kd s / (tf s + 1)``, discretised by backward
    Euler. Anti-windup is conditional integration: the integrator of a
    channel whose actuator saturates does not integrate.

    Parameters
    ----------
    kp, ki, kd : float or array_like
        Gains, scalars or one per channel.
    dt : float
        Sample time, s.
    tf : float, optional
        Derivative filter time constant, s; default ``2 dt``.
    channels : int, optional
        Number of loops; inferred from the gains when they are vectors,
        otherwise 1.
    """

    def __init__(
        self,
        kp: Any,
        ki: Any,
        kd: Any,
        dt: float,
        *,
        tf: float | None = None,
        channels: int | None = None,
    ) -> None:
        if channels is None:
            sizes = {np.size(g) for g in (kp, ki, kd)} - {1}
            if len(sizes) > 1:
                raise DimensionError(f"PID: gains have different lengths {sorted(sizes)}")
            channels = sizes.pop() if sizes else 1
        self.channels = positive_int(channels, "channels")
        self.kp = per_channel(kp, self.channels, "kp")
        self.ki = per_channel(ki, self.channels, "ki")
        self.kd = per_channel(kd, self.channels, "kd")
        self.dt = positive_float(dt, "dt")
        self.tf = 2 * self.dt if tf is None else positive_float(tf, "tf")
        for name in ("kp", "ki", "kd"):
            if np.any(getattr(self, name) < 0):
                raise ParameterError(
                    f"PID.{name}: expected non-negative gains, got {getattr(self, name)}"
                )

    @property
    def n_states(self) -> int:
        """Number of controller states (integrator, filtered derivative, last measurement)."""
        return 3 * self.channels

    def initial_state(self, y0: Any) -> np.ndarray:
        """Controller state at the start of a trial: integrator and derivative at
        rest, last measurement ``y0`` (so the first derivative term is zero).

        Parameters
        ----------
        y0 : float or array_like, shape (channels,)
            The measurement at the start of the trial (a scalar for all
            channels).

        Returns
        -------
        ndarray, shape (3 channels,)
            ``[0; 0; y0]``: integrators, filtered derivatives, last measurements.
        """
        y0 = per_channel(y0, self.channels, "y0")
        return np.concatenate([np.zeros(2 * self.channels), y0])

    def _split(self, state: Any) -> tuple[Any, Any, Any]:
        c = self.channels
        return state[:c], state[c : 2 * c], state[2 * c :]

    def _derivative(self, d_prev: Any, y: Any, y_prev: Any) -> Any:
        a = self.tf / (self.tf + self.dt)
        return a * d_prev - ca.DM(self.kd / (self.tf + self.dt)) * (y - y_prev)

    def output(self, state: Any, setpoint: Any, y: Any) -> Any:
        """The control ``u(t)`` as a CasADi expression.

        Parameters
        ----------
        state : casadi expression or array_like, shape (3 channels,)
            Controller state ``[z; d(t−1); y(t−1)]``: integrators, filtered
            derivatives and last measurements, one entry per channel each
            (see :meth:`initial_state`).
        setpoint : casadi expression or array_like, shape (channels,)
            Setpoint ``s(t)``.
        y : casadi expression or array_like, shape (channels,)
            Measurement ``y(t)``.

        Returns
        -------
        casadi expression, shape (channels,)
            ``kp e(t) + ki z(t) + d(t)``; a ``casadi.DM`` for numeric arguments.
        """
        z, d_prev, y_prev = self._split(state)
        d = self._derivative(d_prev, y, y_prev)
        return ca.DM(self.kp) * (setpoint - y) + ca.DM(self.ki) * z + d

    def advance(self, state: Any, setpoint: Any, y: Any, hold: Any = 0) -> Any:
        """The next controller state as a CasADi expression; ``hold`` (per
        channel, 0 or 1) freezes the integrator (anti-windup).

        Parameters
        ----------
        state, setpoint, y : casadi expression or array_like
            As for :meth:`output`.
        hold : casadi expression or array_like, shape (channels,)
            Per channel 0 or 1 (a scalar applies to all); 1 freezes that
            channel's integrator (anti-windup). Default 0.

        Returns
        -------
        casadi expression, shape (3 channels,)
            ``[z(t+1); d(t); y(t)]``; a ``casadi.DM`` for numeric arguments.
        """
        z, d_prev, y_prev = self._split(state)
        z_next = z + self.dt * (setpoint - y) * (1 - hold)
        return ca.vertcat(z_next, self._derivative(d_prev, y, y_prev), y)

    def step(self, state: Any, setpoint: Any, y: Any, hold: Any = 0) -> tuple[Any, Any]:
        """One sample: ``(u, next_state)`` as CasADi expressions.

        Parameters
        ----------
        state, setpoint, y : casadi expression or array_like
            As for :meth:`output`.
        hold : casadi expression or array_like
            As for :meth:`advance`.

        Returns
        -------
        tuple
            ``(output(state, setpoint, y), advance(state, setpoint, y, hold))``.
        """
        return self.output(state, setpoint, y), self.advance(state, setpoint, y, hold)

    def matrices(self) -> dict[str, np.ndarray]:
        """The controller as a linear system (integrator not held)::

            xc(t+1) = Ac xc + Bs s + By y,    u = Cc xc + Ds s + Dy y

        Returned as a dict with keys ``Ac, Bs, By, Cc, Ds, Dy``, from the
        exact Jacobians of :meth:`step`.
        """
        c = self.channels
        xc, s, y = ca.SX.sym("xc", 3 * c), ca.SX.sym("s", c), ca.SX.sym("y", c)
        u, nxt = self.step(xc, s, y)
        jac = ca.Function(
            "pid_matrices",
            [xc, s, y],
            [
                ca.jacobian(nxt, xc),
                ca.jacobian(nxt, s),
                ca.jacobian(nxt, y),
                ca.jacobian(u, xc),
                ca.jacobian(u, s),
                ca.jacobian(u, y),
            ],
        )
        zeros = [np.zeros(3 * c), np.zeros(c), np.zeros(c)]
        keys = ("Ac", "Bs", "By", "Cc", "Ds", "Dy")
        return {k: np.asarray(M) for k, M in zip(keys, jac(*zeros), strict=True)}


def ilc_signal_names(
    ilc_input: str, input_names: tuple[str, ...], output_names: tuple[str, ...]
) -> tuple[str, ...]:
    """Check ``ilc_input`` and name the ILC signal's channels after the loop's.

    ``"feedforward"`` adds to the plant inputs (``tau_phi_ff``, ...);
    ``"reference"`` shifts the setpoints of the outputs (``phi_shift``, ...).

    Parameters
    ----------
    ilc_input : {"feedforward", "reference"}
        Where the ILC signal enters the loop.
    input_names, output_names : tuple of str
        The plant's channel names.
    """
    if ilc_input == "feedforward":
        return tuple(f"{name}_ff" for name in input_names)
    if ilc_input == "reference":
        return tuple(f"{name}_shift" for name in output_names)
    raise ParameterError(f"ilc_input: expected 'feedforward' or 'reference', got {ilc_input!r}")


def _blocks(rows: list[list[np.ndarray]]) -> np.ndarray:
    """``np.block`` for matrices that may be stacked per sample ``(T, r, c)``."""
    T = next((M.shape[0] for row in rows for M in row if M.ndim == 3), None)
    if T is None:
        return np.block(rows)
    lift = [[np.broadcast_to(M, (T, *M.shape)) if M.ndim == 2 else M for M in row] for row in rows]
    return np.concatenate([np.concatenate(row, axis=2) for row in lift], axis=1)


def closed_loop(
    plant: LinearModel,
    pid: PID,
    *,
    ilc_input: IlcInput = "feedforward",
    output: LoopOutput = "y",
    include_setpoint: bool = False,
) -> LinearModel:
    """The discrete closed loop of a linear plant and a PID, as seen by ILC.

    The plant ``x⁺ = Ap x + Bp u_total``, ``y = Cp x`` (``Dp = 0``) runs under
    ``u_total = u_pid + v`` (``ilc_input="feedforward"``: the ILC signal ``v``
    is a torque/force added to the PID output) or with ``v`` added to the PID
    setpoint (``ilc_input="reference"``). With ``xcl = [x; xc]``::

        A = [[Ap + Bp Dy Cp, Bp Cc],
             [By Cp,         Ac   ]]

    A time-varying plant gives a time-varying closed loop, sample by sample.

    Parameters
    ----------
    plant : LinearModel or control system
        Discrete (a python-control system is converted), strictly proper
        (``D = 0``), as many inputs as outputs; constant or time-varying.
    pid : PID
        One loop per plant output.
    ilc_input : {"feedforward", "reference"}
        Where the ILC signal enters.
    output : {"y", "u_total"}
        The plant outputs, or the total plant input (PID plus feedforward)
        for constraining actuator signals.
    include_setpoint : bool
        Append the PID setpoint as further inputs (after the ILC signal), to
        compute the trial-invariant response to the reference.
    """
    plant = require_model(plant, "closed_loop")  # a python-control system converted
    if not isinstance(pid, PID):
        raise ArgumentError(f"closed_loop: expected a PID, got {type(pid).__name__}")
    if np.any(plant.D != 0):
        raise ModelError("closed_loop: the plant must be strictly proper (D = 0)")
    if not plant.n_inputs == plant.n_outputs == pid.channels:
        raise DimensionError(
            f"closed_loop: expected a plant with {pid.channels} inputs and outputs "
            f"(one per PID loop), got m={plant.n_inputs}, p={plant.n_outputs}"
        )
    if not np.isclose(plant.dt, pid.dt, rtol=1e-9, atol=0):
        raise ModelError(f"closed_loop: plant dt={plant.dt} but PID dt={pid.dt}")
    v_names = ilc_signal_names(ilc_input, plant.input_names, plant.output_names)
    if output not in ("y", "u_total"):
        raise ParameterError(f"output: expected 'y' or 'u_total', got {output!r}")
    K = pid.matrices()
    Ap, Bp, Cp = plant.A, plant.B, plant.C
    c = pid.channels
    A = _blocks([[Ap + Bp @ K["Dy"] @ Cp, Bp @ K["Cc"]], [K["By"] @ Cp, K["Ac"]]])
    B_set = _blocks([[Bp @ K["Ds"]], [K["Bs"]]])  # response to the setpoint
    B_ilc = _blocks([[Bp], [np.zeros((3 * c, c))]]) if ilc_input == "feedforward" else B_set
    if output == "y":
        C = _blocks([[Cp, np.zeros((c, 3 * c))]])
        D_ilc, D_set = np.zeros((c, c)), np.zeros((c, c))
        out_names = plant.output_names
    else:
        C = _blocks([[K["Dy"] @ Cp, K["Cc"]]])
        D_set = K["Ds"]
        D_ilc = np.eye(c) if ilc_input == "feedforward" else K["Ds"]
        out_names = tuple(f"{name}_total" for name in plant.input_names)
    B, D, in_names = B_ilc, D_ilc, v_names
    if include_setpoint:
        B, D = _blocks([[B_ilc, B_set]]), _blocks([[D_ilc, D_set]])
        in_names = v_names + tuple(f"{name}_setpoint" for name in plant.output_names)
    pid_names = [f"{kind}_{i}" for kind in ("pid_int", "pid_der", "pid_ylast") for i in range(c)]
    return LinearModel(
        A,
        B,
        C,
        D,
        plant.dt,
        state_names=(*plant.state_names, *pid_names),
        input_names=in_names,
        output_names=out_names,
    )

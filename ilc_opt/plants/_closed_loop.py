"""One sample of a nonlinear model under a PID, as a CasADi function (the simulated trial).

:func:`closed_loop_step` builds the step :class:`~ilc_opt.SimulatedPlant`
runs over a trial in compiled chunks (:class:`~ilc_opt._jit.Chunked`): at
sample ``t`` the PID sees ``y(t)`` and the setpoint ``s(t)``, the command
``u_total = u_op + u_pid (+ v)`` goes through the actuator, the PID state
advances (its integrator held on a channel whose applied input differs from
the command: anti-windup) and the model is integrated over ``dt`` by RK4 with
the applied input held.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from ilc_opt.errors import ModelError
from ilc_opt.systems.feedback import PID
from ilc_opt.systems.model import Model


def closed_loop_step(
    model: Model,
    pid: PID,
    u_op: np.ndarray,
    ilc_input: str,
    actuator: ca.Function | None,
    substeps: int,
) -> tuple[list[str], ca.Function]:
    """``(names of the logged signals, step)`` with
    ``step(X, s, v) -> (X_next, y_next, u_pid, u_total, u_applied, *actuator extras)``,
    ``X`` the model's then the PID's states, ``s`` the setpoint and ``v`` the ILC
    signal (a feedforward, or a setpoint shift when ``ilc_input="reference"``).

    Raises
    ------
    ModelError
        When ``actuator`` is not a function of one ``m``-vector with an
        ``m``-vector first output.
    """
    m, n, c = model.n_inputs, model.n_states, pid.channels
    if actuator is not None and (
        actuator.n_in() != 1 or actuator.size1_in(0) != m or actuator.size1_out(0) != m
    ):
        raise ModelError(
            f"actuator: expected a CasADi function of one {m}-vector whose first "
            f"output is a {m}-vector"
        )
    X = ca.SX.sym("X", n + pid.n_states)
    s, v = ca.SX.sym("s", c), ca.SX.sym("v", c)
    x, xc = X[:n], X[n:]
    p = ca.DM(model.parameter_values)
    y = model._h(x, p)
    feedforward = ilc_input == "feedforward"
    setpoint = s if feedforward else s + v
    u_pid = pid.output(xc, setpoint, y)
    u_total = ca.DM(u_op) + u_pid + (v if feedforward else 0)
    extras: list[Any] = []
    names = ["u_pid", "u_total", "u_applied"]
    if actuator is None:
        u_applied = u_total
    else:
        res = actuator(u_total)
        res = res if isinstance(res, tuple | list) else [res]
        u_applied, extras = res[0], list(res[1:])
        names += actuator.name_out()[1:]
    hold = ca.fabs(u_applied - u_total) > 1e-12 * (1 + ca.fabs(u_total))
    xc_next = pid.advance(xc, setpoint, y, hold)
    x_next = model.rk4_step(pid.dt, substeps)(x, u_applied, p)
    X_next = ca.vertcat(x_next, xc_next)
    y_next = model._h(x_next, p)
    outs = [X_next, y_next, u_pid, u_total, u_applied, *extras]
    return names, ca.Function("closed_loop_step", [X, s, v], outs)

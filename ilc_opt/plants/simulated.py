"""A nonlinear model under a PID, simulated in compiled chunks: :class:`SimulatedPlant`.

The model is a :class:`~ilc_opt.Model` closed with a :class:`~ilc_opt.PID`
and an actuator model (e.g. rotor-speed limits), simulated in fixed-size
compiled CasADi chunks (no Python code per sample). It logs what
``signal_names`` lists and documents the time grid of each.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from ilc_opt._checks import as_signal, as_vector, positive_int
from ilc_opt._jit import Chunked, compiler_available
from ilc_opt.errors import DimensionError, ModelError
from ilc_opt.plants._closed_loop import closed_loop_step
from ilc_opt.plants.base import Plant, TrialData
from ilc_opt.systems.feedback import PID, IlcInput, LoopOutput, closed_loop, ilc_signal_names
from ilc_opt.systems.linear import LinearModel
from ilc_opt.systems.model import Model

__all__ = ["SimulatedPlant"]


class SimulatedPlant(Plant):
    """A nonlinear model in closed loop with a PID, one trial per :meth:`run`.

    Each sample ``t = 0 ... N-1``: the PID sees ``y(t)`` and the setpoint
    ``s(t) = reference[:, t]`` (the target of the next sample ``y(t+1)``, which
    a rig knows in advance), the command ``u_total = u_op + u_pid (+ v)`` goes
    through the actuator, and the model is integrated over ``dt`` by RK4 with
    the applied input held. The ILC signal ``v`` is added to the PID output
    (``ilc_input="feedforward"``) or to its setpoint (``"reference"``).

    Parameters
    ----------
    model : Model
        The plant, with as many inputs as outputs (one PID loop each).
    pid : PID
        The feedback controller; its ``dt`` is the trial's sample time.
    reference : array_like, shape (p, N)
        The PID setpoint on the output samples ``y(1) ... y(N)``.
    x0 : array_like, optional
        The state every trial starts from; zeros by default. It is also the
        operating point of :meth:`linear_model`.
    u_op : array_like, optional
        Input at the operating point (trim), added to every command.
    ilc_input : {"feedforward", "reference"}
        Where the ILC signal enters.
    actuator : casadi.Function, optional
        ``u_command (m) -> (u_applied (m), extra signals...)``; every output
        after the first is logged under its name. ``None`` applies the command
        unchanged. When the applied input differs from the command, the PID
        integrator of that channel is held (anti-windup).
    substeps : int
        RK4 sub-steps per sample.
    jit : bool, optional
        Compile the trial's chunk (a fixed number of samples, whatever ``N``)
        to C with the system's C compiler (CasADi's JIT), once, paid by the
        first :meth:`run` (a plant built only for :meth:`linear_model`
        compiles nothing); plants with the same model, PID and actuator share
        one compile in a process. ``None`` (default) does so when a C compiler (``cc``/``gcc``)
        is on the PATH and the environment variable ``ILC_OPT_JIT`` is not
        ``0``; a failed compile falls back to CasADi's interpreter (``jit``
        says which runs). The compiler's files live in a temporary folder,
        removed once the compiled code is loaded.
    """

    can_linearise = True  # linear_model_along(): exact Jacobians along a logged trial

    def __init__(
        self,
        model: Model,
        pid: PID,
        reference: Any,
        *,
        x0: Any = None,
        u_op: Any = None,
        ilc_input: IlcInput = "feedforward",
        actuator: ca.Function | None = None,
        substeps: int = 4,
        jit: bool | None = None,
    ) -> None:
        if not model.n_inputs == model.n_outputs == pid.channels:
            raise DimensionError(
                f"SimulatedPlant: expected a model with {pid.channels} inputs and outputs "
                f"(one per PID loop), got m={model.n_inputs}, p={model.n_outputs}"
            )
        self.input_names = ilc_signal_names(ilc_input, model.input_names, model.output_names)
        self.model, self.pid, self.ilc_input = model, pid, ilc_input
        self.dt = pid.dt
        self.reference = as_signal(reference, model.n_outputs, None, "reference")
        self.N = self.reference.shape[1]
        self.x0 = np.zeros(model.n_states) if x0 is None else as_vector(x0, model.n_states, "x0")
        self.u_op = (
            np.zeros(model.n_inputs) if u_op is None else as_vector(u_op, model.n_inputs, "u_op")
        )
        self.n_inputs = self.n_outputs = model.n_outputs
        self.relative_degree = 1  # outputs y(1) ... y(N); checked in linear_model()
        self.output_names = model.output_names
        self.substeps = positive_int(substeps, "substeps")
        if jit is None:
            jit = compiler_available()
        self._want_jit = bool(jit)  # compiled on the first run (see jit)
        self._signal_names, step = closed_loop_step(
            model, pid, self.u_op, ilc_input, actuator, self.substeps
        )
        self._trial = Chunked(step, jit=self._want_jit, compile_after=-1)
        self._actuator_jacobian = None
        if actuator is not None:
            cmd = ca.SX.sym("u_command", model.n_inputs)
            self._actuator_jacobian = ca.Function(
                "actuator_jacobian", [cmd], [ca.jacobian(actuator(cmd)[0], cmd)]
            )

    @property
    def jit(self) -> bool:
        """Whether trials run compiled to C (compiling now, once, if asked and not yet done)."""
        return self._trial_function().compiled

    def _trial_function(self) -> Chunked:
        """The trial, compiled on the first call when asked (a model needs no compiled trial)."""
        self._trial.function(0)
        return self._trial

    @property
    def signal_names(self) -> tuple[str, ...]:
        """The signals :meth:`run` logs and their grids.

        ``u_pid``, ``u_total``, ``u_applied`` and the actuator's extra outputs
        on the input samples ``0 ... N-1`` (relative degree 0 from the ILC
        signal when it is a feedforward), and ``x``, the states
        ``x(1) ... x(N)`` (the grid of the outputs).
        """
        return (*self._signal_names, "x")

    def run(self, u: Any, x0: Any = None) -> TrialData:
        """Run one trial with ILC signal ``u`` shaped ``(p, N)``.

        Parameters
        ----------
        u : array_like, shape (p, N)
            The ILC signal ``v(0) ... v(N-1)`` (``p = m``, one per loop): a
            feedforward added to the PID output or a setpoint shift, as
            ``ilc_input`` says. ``N`` must be that of ``reference``.
        x0 : array_like, optional
            The state this trial starts from (a reset error); default the
            plant's ``x0``, which stays the operating point of
            :meth:`linear_model`.

        Returns
        -------
        TrialData
            The outputs ``y(1) ... y(N)`` and the logged signals ``u_pid``,
            ``u_total`` (PID plus feedforward), ``u_applied`` (after the
            actuator), the actuator's extra outputs (e.g. ``rotor_speeds``),
            each ``(k, N)`` over samples ``0 ... N-1``, and ``x`` (the states
            ``x(1) ... x(N)``).
        """
        v = as_signal(u, self.n_inputs, self.N, "u")
        n = self.model.n_states
        x0 = self.x0 if x0 is None else as_vector(x0, n, "x0")
        y0 = self.model.output(x0)
        X0 = np.concatenate([x0, self.pid.initial_state(y0)])
        trial = self._trial_function()  # compiled on the first run
        outs = trial([self.reference.T, v.T], self.N, X0)
        X, y, *logs = (np.ascontiguousarray(o.T) for o in outs)
        signals = dict(zip(self._signal_names, logs, strict=True))
        signals["x"] = X[:n]
        return TrialData(y=y, signals=signals)

    def linear_model(self, output: LoopOutput = "y") -> LinearModel:
        """The discrete closed loop from the ILC signal, linearised at ``(x0, u_op)``.

        The model is linearised exactly (CasADi Jacobians), discretised by
        zero-order hold with the PID's ``dt`` and closed with the PID's exact
        linear form (:func:`~ilc_opt.closed_loop`). ``output="u_total"`` gives
        the total input (PID plus feedforward) instead of the outputs. The
        actuator's limits are not in it: it is the small-signal model.

        Parameters
        ----------
        output : {"y", "u_total"}
            ``"y"`` (the default): the model of the outputs ``y(1) ... y(N)``
            that :meth:`run` reports, relative degree 1. ``"u_total"``: the
            model of the logged ``u_total(0) ... u_total(N-1)``, relative
            degree 0, e.g. for a :class:`~ilc_opt.SignalConstraint`.

        Returns
        -------
        LinearModel
            The discrete closed loop from the ILC signal
            (:func:`~ilc_opt.closed_loop` with this plant's ``ilc_input``).

        Raises
        ------
        ModelError
            When the loop's relative degree is not that of the samples
            :meth:`run` reports (1 for ``y(1) ... y(N)``, 0 for the logged
            ``u_total(0) ... u_total(N-1)``), so its lifted ``G`` would be
            shifted against them.
        """
        lin = self.model.linearize(self.x0, self.u_op).discretize(self.dt)
        loop = closed_loop(lin, self.pid, ilc_input=self.ilc_input, output=output)
        # run() reports y(1) ... y(N) and logs u_total(0) ... u_total(N-1).
        expected = 1 if output == "y" else 0
        if loop.relative_degree != expected:
            raise ModelError(
                f"linear_model: expected the loop to {output} to have relative degree "
                f"{expected} (the samples run() reports), got {loop.relative_degree}; with "
                f"ilc_input='reference' give the PID a proportional gain"
            )
        return loop

    def linear_model_along(self, signals: dict[str, np.ndarray], output: LoopOutput = "y"):
        """The closed loop linearised along a measured trial (time-varying).

        The model is linearised exactly along the logged states ``x`` (from
        ``x0``) and applied inputs ``u_applied`` (:meth:`~ilc_opt.Model.linearize_along`),
        the actuator by its Jacobian at the logged command ``u_total`` (so a
        rotor at a limit does not respond to a small change of the command),
        and the PID closed around it sample by sample. The PID's anti-windup
        hold is not in the linear model. This is the model that makes
        relinearising laws (:class:`~ilc_opt.laws.RelinearizedLaw`) predict
        the next trial from the current one rather than from hover.

        Parameters
        ----------
        signals : dict of str to ndarray
            The logged signals of a trial of this plant (``TrialData.signals``),
            with ``x``, ``u_applied`` and ``u_total``.
        output : {"y", "u_total"}
            As for :meth:`linear_model`.

        Returns
        -------
        LinearModel
            Time-varying over ``N + 1`` samples.
        """
        missing = [k for k in ("x", "u_applied", "u_total") if k not in signals]
        if missing:
            raise DimensionError(f"linear_model_along: the signals lack {missing}")
        x = np.concatenate(
            [self.x0[:, None], as_signal(signals["x"], self.model.n_states, self.N, "x")], axis=1
        )
        hold_last = lambda s: np.concatenate([s, s[:, -1:]], axis=1)  # noqa: E731
        u = hold_last(as_signal(signals["u_applied"], self.model.n_inputs, self.N, "u_applied"))
        lin = self.model.linearize_along(x, u, self.dt, substeps=self.substeps)
        B = lin.B
        if self._actuator_jacobian is not None:
            cmd = hold_last(as_signal(signals["u_total"], self.model.n_inputs, self.N, "u_total"))
            m = self.model.n_inputs
            (J,) = Chunked(self._actuator_jacobian, recursive=False)([cmd.T], self.N + 1)
            J = J.reshape(self.N + 1, m, m).transpose(0, 2, 1)  # row t: column-major
            B = np.einsum("tnm,tmk->tnk", lin.B, J)
        lin = LinearModel(
            lin.A,
            B,
            lin.C,
            None,
            self.dt,
            state_names=lin.state_names,
            input_names=lin.input_names,
            output_names=lin.output_names,
        )
        return closed_loop(lin, self.pid, ilc_input=self.ilc_input, output=output)

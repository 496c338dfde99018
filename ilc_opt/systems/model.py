"""Nonlinear models from CasADi expressions: exact Jacobians and a compiled simulator.

A :class:`Model` holds ``x' = f(x, u, p)`` and ``y = h(x, p)``. Everything it
evaluates is a CasADi ``Function`` built once at construction (or once per
sample time for the simulator, run in fixed-size compiled chunks), so no
expression graph is rebuilt per call and no Python code runs per simulation step.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ilc_opt._checks import as_signal, as_vector, name_tuple, positive_float, positive_int
from ilc_opt._jit import Chunked
from ilc_opt.errors import DimensionError, ModelError
from ilc_opt.systems.linear import LinearModel

__all__ = ["Model", "Trajectory"]


@dataclass(frozen=True)
class Trajectory:
    """A simulated trajectory.

    Attributes
    ----------
    t : ndarray, shape (N + 1,)
        Sample times ``0, dt, ..., N dt``.
    x : ndarray, shape (n, N + 1)
        States ``x(0) ... x(N)``.
    y : ndarray, shape (p, N + 1)
        Outputs ``y(0) ... y(N)``.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray


def _column(expr: Any, what: str) -> ca.SX | ca.MX:
    if isinstance(expr, list | tuple):
        expr = ca.vertcat(*expr) if expr else ca.SX(0, 1)
    if not isinstance(expr, ca.SX | ca.MX):
        raise ModelError(f"{what}: expected a CasADi SX/MX column, got {type(expr).__name__}")
    if expr.shape[1] != 1 and expr.numel() > 0:
        raise DimensionError(f"{what}: expected a column vector, got shape {expr.shape}")
    return expr


def _symbol_names(sym: ca.SX | ca.MX, given: Sequence[str] | None, what: str) -> tuple[str, ...]:
    size = sym.numel()
    if given is not None:
        names = name_tuple(given, what)
        if len(names) != size:
            raise DimensionError(f"{what}: expected {size} names, got {len(names)}")
        return names
    if isinstance(sym, ca.SX):
        return tuple(sym[i].name() for i in range(size))
    return tuple(f"{what.split('_')[0]}{i}" for i in range(size))


class Model:
    """A continuous-time nonlinear model ``x' = f(x, u, p)``, ``y = h(x, p)``.

    Parameters
    ----------
    states, inputs : casadi.SX or casadi.MX
        Symbolic column vectors (or lists of scalar symbols) ``x`` and ``u``.
    rhs : casadi expression
        The right-hand side ``f(x, u, p)``, same size as ``states``.
    outputs : casadi expression
        The output map ``h(x, p)``. It may not depend on ``u``: ILC plants are
        strictly proper, and the time convention relies on it.
    parameters : casadi.SX or casadi.MX, optional
        Symbolic parameters ``p``.
    parameter_values : array_like, optional
        Default numeric values of ``p`` (required when ``parameters`` is given).
    state_names, input_names, output_names : sequence of str, optional
        Names; states and inputs default to the symbol names.
    name : str
        A label for messages and plots.
    """

    def __init__(
        self,
        states: Any,
        inputs: Any,
        rhs: Any,
        outputs: Any,
        *,
        parameters: Any = None,
        parameter_values: Any = None,
        state_names: Sequence[str] | None = None,
        input_names: Sequence[str] | None = None,
        output_names: Sequence[str] | None = None,
        name: str = "model",
    ) -> None:
        x, u = _column(states, "states"), _column(inputs, "inputs")
        f, h = _column(rhs, "rhs"), _column(outputs, "outputs")
        p = _column(parameters if parameters is not None else [], "parameters")
        if type(p) is not type(x) and p.numel() == 0:
            p = type(x)(0, 1)
        for sym, what in ((x, "states"), (u, "inputs"), (p, "parameters")):
            if sym.numel() and not sym.is_valid_input():
                raise ModelError(f"{what}: expected purely symbolic primitives")
        if f.numel() != x.numel():
            raise DimensionError(
                f"rhs: expected {x.numel()} entries (one per state), got {f.numel()}"
            )
        if u.numel() and ca.depends_on(h, u):
            raise ModelError("outputs: the output map h(x, p) must not depend on the inputs")
        self.name = name
        self.state_names = _symbol_names(x, state_names, "state_names")
        self.input_names = _symbol_names(u, input_names, "input_names")
        self.output_names = (
            tuple(output_names)
            if output_names is not None
            else tuple(f"y{i}" for i in range(h.numel()))
        )
        if len(self.output_names) != h.numel():
            raise DimensionError(
                f"output_names: expected {h.numel()} names, got {len(self.output_names)}"
            )
        if p.numel():
            if parameter_values is None:
                raise ModelError("parameter_values: required when parameters are given")
            self._p0 = as_vector(parameter_values, p.numel(), "parameter_values")
        elif parameter_values is not None and np.size(parameter_values):
            raise ModelError("parameter_values: given, but the model has no parameters")
        else:
            self._p0 = np.zeros(0)
        self._x, self._u, self._p = x, u, p
        self._f = ca.Function("f", [x, u, p], [f], ["x", "u", "p"], ["xdot"])
        self._h = ca.Function("h", [x, p], [h], ["x", "p"], ["y"])
        self._jac = ca.Function(
            "jacobians",
            [x, u, p],
            [ca.jacobian(f, x), ca.jacobian(f, u), ca.jacobian(h, x)],
            ["x", "u", "p"],
            ["A", "B", "C"],
        )
        self._simulators: dict[tuple[float, int], Chunked] = {}
        self._step_jacobians: dict[tuple[float, int], Chunked] = {}
        self._outputs = Chunked(self._h, recursive=False)

    # -- sizes ------------------------------------------------------------
    @property
    def n_states(self) -> int:
        """Number of states."""
        return self._x.numel()

    @property
    def n_inputs(self) -> int:
        """Number of inputs."""
        return self._u.numel()

    @property
    def n_outputs(self) -> int:
        """Number of outputs."""
        return len(self.output_names)

    @property
    def parameter_values(self) -> np.ndarray:
        """The default parameter values (a copy)."""
        return self._p0.copy()

    def __repr__(self) -> str:
        return (
            f"Model({self.name!r}, states={list(self.state_names)}, "
            f"inputs={list(self.input_names)}, outputs={list(self.output_names)})"
        )

    # -- numeric evaluation ------------------------------------------------
    def _args(self, x: Any, u: Any, p: Any) -> tuple[np.ndarray, ...]:
        x = as_vector(x, self.n_states, "x")
        u = as_vector(u, self.n_inputs, "u")
        p = self._p0 if p is None else as_vector(p, self._p0.size, "p")
        return x, u, p

    def rhs(self, x: Any, u: Any, p: Any = None) -> np.ndarray:
        """Evaluate ``f(x, u, p)``; returns a vector of length ``n``.

        Parameters
        ----------
        x : array_like, shape (n,)
            State.
        u : array_like, shape (m,)
            Input.
        p : array_like, optional
            Parameter values, one per symbolic parameter; ``None`` uses
            :attr:`parameter_values`.

        Returns
        -------
        ndarray, shape (n,)
            The state derivative ``x'``.
        """
        return np.asarray(self._f(*self._args(x, u, p))).reshape(-1)

    def output(self, x: Any, p: Any = None) -> np.ndarray:
        """Evaluate ``h(x, p)``; returns one value per output.

        Parameters
        ----------
        x : array_like, shape (n,)
            State.
        p : array_like, optional
            Parameter values, one per symbolic parameter; ``None`` uses
            :attr:`parameter_values`.

        Returns
        -------
        ndarray, shape (n_outputs,)
            The outputs ``y``.
        """
        x, _, p = self._args(x, np.zeros(self.n_inputs), p)
        return np.asarray(self._h(x, p)).reshape(-1)

    def linearize(self, x: Any, u: Any, p: Any = None) -> LinearModel:
        """The exact continuous linearisation at ``(x, u)``.

        ``A = ∂f/∂x``, ``B = ∂f/∂u``, ``C = ∂h/∂x`` by CasADi's algorithmic
        differentiation (compiled once in the constructor), ``D = 0``.

        Parameters
        ----------
        x : array_like, shape (n,)
            State of the operating point.
        u : array_like, shape (m,)
            Input of the operating point (need not be an equilibrium).
        p : array_like, optional
            Parameter values, one per symbolic parameter; ``None`` uses
            :attr:`parameter_values`.

        Returns
        -------
        LinearModel
            A continuous model (``dt=None``) with the model's channel names;
            :meth:`LinearModel.discretize <ilc_opt.LinearModel.discretize>`
            makes it discrete.
        """
        A, B, C = (np.asarray(M) for M in self._jac(*self._args(x, u, p)))
        return LinearModel(
            A,
            B.reshape(self.n_states, self.n_inputs),
            C.reshape(self.n_outputs, self.n_states),
            None,
            state_names=self.state_names,
            input_names=self.input_names,
            output_names=self.output_names,
        )

    # -- simulation ---------------------------------------------------------
    def rk4_step(self, dt: float, substeps: int = 4) -> ca.Function:
        """A CasADi function ``(x, u, p) -> x(t + dt)``: RK4 with ``substeps``
        equal sub-steps and ``u`` held constant (zero-order hold).

        Parameters
        ----------
        dt : float
            Step length in seconds, positive.
        substeps : int
            RK4 sub-steps of ``dt / substeps`` each, positive; default 4.

        Returns
        -------
        casadi.Function
            ``rk4(x, u, p) -> x_next``, built anew on each call (symbolic
            arguments are accepted, so it can be embedded in larger graphs).
        """
        dt = positive_float(dt, "dt")
        substeps = positive_int(substeps, "substeps")
        sym = type(self._x)
        x, u, p = (
            sym.sym("x", self.n_states),
            sym.sym("u", self.n_inputs),
            sym.sym("p", self._p0.size),
        )
        step = dt / substeps
        xk = x
        for _ in range(substeps):
            k1 = self._f(xk, u, p)
            k2 = self._f(xk + step / 2 * k1, u, p)
            k3 = self._f(xk + step / 2 * k2, u, p)
            k4 = self._f(xk + step * k3, u, p)
            xk = xk + step / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return ca.Function("rk4", [x, u, p], [xk], ["x", "u", "p"], ["x_next"])

    def simulate(
        self, x0: Any, u: Any, dt: float, *, substeps: int = 4, p: Any = None
    ) -> Trajectory:
        """Simulate from ``x0`` with inputs ``u`` (shape ``(m, N)``) held over each sample.

        The ``N`` RK4 steps run in fixed-size compiled chunks (one CasADi
        ``mapaccum`` of a few hundred steps, built once per ``dt`` and
        ``substeps`` whatever ``N``); no Python code runs per step.

        Parameters
        ----------
        x0 : array_like, shape (n,)
            Initial state ``x(0)``.
        u : array_like, shape (m, N)
            Inputs ``u(0) ... u(N-1)``, each held over one sample (1-D when
            ``m = 1``).
        dt : float
            Sample time in seconds, positive.
        substeps : int
            RK4 sub-steps per sample, positive; default 4.
        p : array_like, optional
            Parameter values, one per symbolic parameter, constant over the
            trajectory; ``None`` uses :attr:`parameter_values`.

        Returns
        -------
        Trajectory
            Times ``0 ... N dt``, states ``x(0) ... x(N)`` and outputs
            ``y(0) ... y(N)``.
        """
        u = as_signal(u, self.n_inputs, None, "u")
        N = u.shape[1]
        x0, _, p = self._args(x0, np.zeros(self.n_inputs), p)
        key = (positive_float(dt, "dt"), positive_int(substeps, "substeps"))
        if key not in self._simulators:
            self._simulators[key] = Chunked(self.rk4_step(dt, substeps))
        (X,) = self._simulators[key]([u.T, p], N, x0)
        x = np.concatenate([x0[:, None], X.T], axis=1)
        (y,) = self._outputs([x.T, p], N + 1)
        return Trajectory(t=dt * np.arange(N + 1), x=x, y=np.ascontiguousarray(y.T))

    def linearize_along(
        self, x: Any, u: Any, dt: float, *, substeps: int = 4, p: Any = None
    ) -> LinearModel:
        """The exact discrete time-varying linearisation along a trajectory.

        ``A_t = ∂F/∂x``, ``B_t = ∂F/∂u`` of the RK4 step ``F`` of
        :meth:`rk4_step` (the discrete map the simulator applies) and
        ``C_t = ∂h/∂x``, all at ``(x(t), u(t))``, by CasADi's algorithmic
        differentiation; ``δx(t+1) = A_t δx(t) + B_t δu(t)`` is then the
        first-order response of the simulated trajectory to small changes.

        Parameters
        ----------
        x : array_like, shape (n, T)
            States ``x(0) ... x(T-1)`` of the trajectory.
        u : array_like, shape (m, T)
            Inputs ``u(0) ... u(T-1)`` held over each sample.
        dt : float
            Sample time, s.
        substeps : int
            RK4 sub-steps per sample, as in :meth:`simulate`.
        p : array_like, optional
            Parameter values; the model's defaults if omitted.

        Returns
        -------
        LinearModel
            Time-varying, ``T`` samples of ``(A_t, B_t, C_t, D_t = 0)``.
        """
        x = as_signal(x, self.n_states, None, "x")
        T = x.shape[1]
        u = as_signal(u, self.n_inputs, T, "u")
        p = self._p0 if p is None else as_vector(p, self._p0.size, "p")
        key = (positive_float(dt, "dt"), positive_int(substeps, "substeps"))
        if key not in self._step_jacobians:
            step = self.rk4_step(dt, substeps)
            sym = type(self._x)
            xs, us, ps = (
                sym.sym(n, k)
                for n, k in (("x", self.n_states), ("u", self.n_inputs), ("p", self._p0.size))
            )
            nxt = step(xs, us, ps)
            jac = ca.Function(
                "step_jacobians",
                [xs, us, ps],
                [ca.jacobian(nxt, xs), ca.jacobian(nxt, us), ca.jacobian(self._h(xs, ps), xs)],
            )
            self._step_jacobians[key] = Chunked(jac, recursive=False)
        A, B, C = self._step_jacobians[key]([x.T, u.T, p], T)
        n, m, q = self.n_states, self.n_inputs, self.n_outputs
        # Row t holds the Jacobian at sample t, column-major (CasADi's order).
        return LinearModel(
            A.reshape(T, n, n).transpose(0, 2, 1),
            B.reshape(T, m, n).transpose(0, 2, 1),
            C.reshape(T, n, q).transpose(0, 2, 1),
            None,
            dt,
            state_names=self.state_names,
            input_names=self.input_names,
            output_names=self.output_names,
        )

"""A discrete linear plant with named signal models (:class:`LinearPlant`).

``y = G u + free response + offset``, on the toolkit's time grid; it follows
a :class:`~ilc_opt.plants.base.Plant`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ilc_opt._checks import as_signal, as_vector
from ilc_opt.errors import DimensionError, ModelError
from ilc_opt.lifted.operator import LiftedOperator
from ilc_opt.plants.base import Plant, TrialData
from ilc_opt.systems.linear import LinearModel, require_model

__all__ = ["LinearPlant"]


class LinearPlant(Plant):
    """A discrete linear plant: ``y = G u + free response of x0 + offset``, and named signals.

    **What it logs, on which grid.** ``run(u)`` returns the outputs
    ``y(r) ... y(N-1+r)`` (``r`` = the model's relative degree) and, for each
    entry ``name: (model_s, offset_s)`` of ``signal_models``, ``signals[name] =
    G_s u + offset_s`` on that model's own grid ``s(r_s) ... s(N-1+r_s)``
    (``r_s`` = ``model_s``'s relative degree, ``0`` for a signal with a
    feed-through such as the total input of a loop; column ``i`` is sample
    ``r_s + i``). That is the grid on which a
    :class:`~ilc_opt.SignalConstraint` with the same model predicts, so a
    signal whose relative degree differs from the output's is compared
    sample for sample. Nothing else is logged (the ILC input is the
    history's ``inputs``).

    Parameters
    ----------
    model : LinearModel or control system
        Discrete model from the ILC signal to the outputs (a python-control
        ``StateSpace`` or ``TransferFunction`` is converted, as a law's is).
        For ILC that shifts the reference of a feedback loop, the loop from the
        reference to the outputs (and its response to the reference as
        ``offset``; for a python-control loop, :func:`~ilc_opt.closed_loop_ilc`
        with ``at="reference"`` builds both).
    offset : array_like, shape (p, N), optional
        The trial-invariant part of the output (e.g. the response to the
        reference through the closed loop). It fixes ``N``.
    x0 : array_like, optional
        Initial state of ``model`` in every trial; zeros by default.
    signal_models : dict of str to (LinearModel, offset), optional
        Named signals the plant really has, each as a discrete model from the
        ILC signal to it (same inputs and ``dt`` as ``model``; a python-control
        system is converted) and its trial-invariant part: an array ``(q, N)``
        on the model's grid, or ``None`` for zero (a bare model also means zero
        offset).
        E.g. the total input of a python-control loop:
        ``signal_models={"V": (loop_v_to_V, response_of_V_to_the_reference)}``.
    """

    def __init__(
        self,
        model: LinearModel,
        offset: Any = None,
        x0: Any = None,
        *,
        signal_models: dict[str, Any] | None = None,
    ) -> None:
        self.model = model = require_model(model, "LinearPlant")
        self.dt = model.dt
        self.n_inputs, self.n_outputs = model.n_inputs, model.n_outputs
        self.input_names, self.output_names = model.input_names, model.output_names
        self.offset = None if offset is None else as_signal(offset, model.n_outputs, None, "offset")
        if self.offset is not None and not self.offset.shape[1]:
            raise DimensionError(
                f"offset: expected ({model.n_outputs}, N) with N >= 1 samples, got shape "
                f"{self.offset.shape}"
            )
        self.x0 = np.zeros(model.n_states) if x0 is None else as_vector(x0, model.n_states, "x0")
        self._operators: dict[tuple[int, int], LiftedOperator] = {}
        self.signal_models = self._signal_models(signal_models)

    def _signal_models(self, given: Any) -> dict[str, tuple[LinearModel, np.ndarray | None]]:
        if given is None:
            return {}
        if not isinstance(given, dict):
            raise ModelError(
                f"signal_models: expected a dict of name to (LinearModel, offset), got "
                f"{type(given).__name__}"
            )
        out = {}
        for name, spec in given.items():
            if not isinstance(name, str) or not name:
                raise ModelError(f"signal_models: expected non-empty string names, got {name!r}")
            sig, off = _pair(name, spec)
            same_dt = np.isclose(sig.dt, self.dt, rtol=1e-9, atol=0)
            if sig.n_inputs != self.n_inputs or not same_dt:
                raise DimensionError(
                    f"signal_models[{name!r}]: expected a model with {self.n_inputs} inputs at "
                    f"dt={self.dt}, got {sig.n_inputs} at dt={sig.dt}"
                )
            N = None if self.offset is None else self.offset.shape[1]
            if off is not None:
                off = as_signal(off, sig.n_outputs, N, f"signal_models[{name!r}] offset")
            out[name] = (sig, off)
        return out

    @property
    def relative_degree(self) -> int | tuple[int, ...]:
        """``r`` of the model: :meth:`run` reports ``y(r) ... y(N-1+r)`` (per output)."""
        return self.model.relative_degree

    @property
    def time_varying(self) -> bool:  # type: ignore[override]
        """Whether the model is time-varying (``LinearModel.is_time_varying``)."""
        return self.model.is_time_varying

    @property
    def signal_names(self) -> tuple[str, ...]:
        """The names of the signals :meth:`run` logs (those given as ``signal_models``)."""
        return tuple(self.signal_models)

    def operator(self, N: int, model: LinearModel | None = None) -> LiftedOperator:
        """The lifted operator of this plant's model (or a signal's) over ``N`` samples.

        Parameters
        ----------
        N : int
            Samples per trial.
        model : LinearModel, optional
            One of the signal models; the plant's model by default.

        Returns
        -------
        LiftedOperator
            ``G`` over ``N`` samples on the model's own grid, kept once built.
        """
        model = self.model if model is None else model
        key = (id(model), N)
        if key not in self._operators:
            self._operators[key] = LiftedOperator(model, N)
        return self._operators[key]

    def run(self, u: Any, x0: Any = None) -> TrialData:
        """Outputs ``y(r) ... y(N-1+r)`` and the named signals for ILC input ``u``.

        Parameters
        ----------
        u : array_like, shape (m, N)
            The ILC input ``u(0) ... u(N-1)`` (1-D when ``m = 1``). When an
            ``offset`` was given, ``N`` must be its number of samples.
        x0 : array_like, optional
            The state this trial starts from (a reset error, e.g. drawn by a
            :class:`~ilc_opt.PerturbedPlant`); default the plant's ``x0``. The
            named signals do not depend on the initial state.

        Returns
        -------
        TrialData
            ``y = G u + free response of x0 + offset``, shape ``(p, N)``, and
            ``signals[name] = G_s u + offset_s`` for each named signal, on
            its model's grid (see the class docstring).
        """
        N = None if self.offset is None else self.offset.shape[1]
        u = as_signal(u, self.n_inputs, N, "u")
        N = u.shape[1]
        op = self.operator(N)
        x0 = self.x0 if x0 is None else as_vector(x0, self.model.n_states, "x0")
        y = op.matvec(u) + op.free_response(x0)
        if self.offset is not None:
            y = y + self.offset
        logged = {}
        for name, (sig, off) in self.signal_models.items():
            if off is not None and off.shape[1] != N:
                raise DimensionError(
                    f"signal_models[{name!r}] offset: expected {N} samples, got {off.shape[1]}"
                )
            value = self.operator(N, sig).matvec(u)
            logged[name] = value if off is None else value + off
        return TrialData(y=y, signals=logged)


def _pair(name: str, spec: Any) -> tuple[LinearModel, Any]:
    """``(model, offset)`` from a signal spec: a model, a pair, or a 1-tuple (zero offset).

    The model is coerced as the plant's (:func:`~ilc_opt.systems.linear.require_model`):
    a python-control system is converted, a continuous one refused.
    """
    model, offset = spec, None
    if isinstance(spec, tuple | list) and len(spec) in (1, 2):
        model, offset = spec[0], (spec[1] if len(spec) == 2 else None)
    elif isinstance(spec, tuple | list):
        raise ModelError(
            f"signal_models[{name!r}]: expected a LinearModel or a (LinearModel, offset) pair, "
            f"got {spec!r}"
        )
    return require_model(model, f"signal_models[{name!r}]"), offset

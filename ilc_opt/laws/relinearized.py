"""Relinearise each trial: any law, on the model linearised along the last trial."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from ilc_opt._checks import short
from ilc_opt.constraints.bounds import Bounds
from ilc_opt.errors import ArgumentError, DimensionError, ModelError
from ilc_opt.laws.base import UpdateLaw, UpdateResult, timed
from ilc_opt.laws.registry import law_class, make_law
from ilc_opt.laws.wrapper import LawWrapper
from ilc_opt.plants.adapter import as_plant
from ilc_opt.systems.linear import LinearModel

__all__ = ["RelinearizedLaw"]


class RelinearizedLaw(LawWrapper):
    """Build the law anew each trial on the plant linearised along the last trial.

    Laws trust a linear model; far from the operating point (large angles on
    the Hummingbird bench) the hover linearisation predicts poorly. This
    wrapper asks the plant for the exact time-varying linearisation along the
    trial just measured (``plant.linear_model_along(signals)``) and builds the
    law on it before every update: the iterative relinearisation of nonlinear
    ILC. Each update then pays the law's set-up (e.g. a Riccati sweep or a QP
    build) once more.

    With a law name, the signal constraints of a ``bounds`` hyper-parameter
    are relinearised too: each :class:`~ilc_opt.SignalConstraint` is posed on
    ``plant.linear_model_along(signals, constraint.signal)`` (e.g. the total
    torques ``"u_total"`` behind rotor-speed limits).

    The model, hooks (``check_initial``, ``check_plant``) and traits passed on
    are those of the law built on ``plant.linear_model()`` (the operating
    point), when the plant has one (not ``None``); otherwise the law has no
    model and no checks before the first trial.

    Each :meth:`~ilc_opt.Law.update`: linearise along the trial of ``signals``
    (required), build the law, and update.

    The inner law's result; ``info["setup_time"]`` is the time spent linearising and
    building the law (``solve_time`` includes it).

    Parameters
    ----------
    plant : SimulatedPlant
        A :class:`~ilc_opt.Plant` whose ``can_linearise`` is true (a user's
        plant object through :func:`~ilc_opt.as_plant`: one with
        ``linear_model_along(signals[, output]) -> LinearModel``).
    law : str or callable
        A key of :data:`~ilc_opt.laws.LAWS`, built with
        :func:`~ilc_opt.make_law` and ``hyper``; or a factory
        ``law(model) -> UpdateLaw`` (then ``hyper`` must be empty), e.g.
        ``lambda model: NormOptimalILC(model, 100, 1e-4)``.
    **hyper
        The law's hyper-parameters, e.g. ``Q=100.0, R=1e-4``.

    Raises
    ------
    ModelError
        When ``plant`` does not linearise along a trial (``can_linearise``).
    ParameterError
        When ``plant`` is not a plant (:func:`~ilc_opt.as_plant`).
    ArgumentError
        When ``law`` is neither a law name nor a callable, a factory is
        given hyper-parameters, or the law runs probe experiments
        (``needs_probes``: it trusts no model to relinearise).
    ParameterError
        As :func:`~ilc_opt.make_law`, for a name or hyper-parameters it
        refuses.
    """

    def __init__(
        self, plant: Any, law: str | Callable[[LinearModel], UpdateLaw], **hyper: Any
    ) -> None:
        plant = as_plant(plant)
        if not plant.can_linearise:
            raise ModelError(
                f"RelinearizedLaw: expected a plant with linear_model_along(), got "
                f"{type(plant).__name__}"
            )
        if isinstance(law, str):
            law_class(law)  # a name that is not a law: refused here
        elif not callable(law):
            raise ArgumentError(f"law: expected a law name or a callable, got {law!r}")
        elif hyper:
            raise ArgumentError(
                f"RelinearizedLaw: hyper-parameters {sorted(hyper)} go with a law name, "
                f"not with a factory (give the factory its own)"
            )
        self.plant, self.factory, self.hyper_parameters = plant, law, dict(hyper)
        model = plant.linear_model()
        super().__init__(_Unbuilt() if model is None else self._build(model))
        if self._inner.needs_probes:
            raise ArgumentError(
                f"law: expected a law that trusts a model, got {self._inner.name!r}, which "
                f"measures its gradient with probes (nothing to relinearise)"
            )
        self.name = "relinearized"
        self.last_law: UpdateLaw | None = None  # the law built for the latest update

    needs_signals = True  # type: ignore[assignment]

    def _build(self, model: LinearModel, signals: dict | None = None) -> UpdateLaw:
        """The law on ``model``; with ``signals``, its signal constraints along them too."""
        if not isinstance(self.factory, str):
            return self.factory(model)
        hyper = dict(self.hyper_parameters)
        bounds = hyper.get("bounds")
        if signals is not None and isinstance(bounds, Bounds) and bounds.signal_bounds:
            along = [
                replace(c, model=self.plant.linear_model_along(signals, c.signal))
                for c in bounds.signal_bounds
            ]
            hyper["bounds"] = replace(bounds, signal_bounds=tuple(along))
        return make_law(self.factory, model, **hyper)

    def hyper(self) -> dict[str, Any]:
        """The law (name or factory) and its hyper-parameters."""
        return {"law": self.factory, **self.hyper_parameters}

    def __repr__(self) -> str:
        parts = ", ".join(f"{k}={short(v)}" for k, v in self.hyper().items())
        return f"RelinearizedLaw({parts})"

    def _update(self, u, e, y, signals) -> UpdateResult:
        """Linearise along the trial of ``signals`` (required), build the law, and update."""
        start = time.perf_counter()
        if not signals:
            raise DimensionError("RelinearizedLaw: needs the logged signals of the last trial")
        law = self._build(self.plant.linear_model_along(signals), signals)
        self.last_law = law
        setup = timed(start)
        result = law.update(u, e, y=y, signals=signals)
        result.info["setup_time"] = setup
        return result


class _Unbuilt:
    """Stands for the law before any trial when the plant has no operating-point model."""

    name = "relinearized"
    model = None

    def update(self, u: Any, e: Any, y: Any = None, signals: Any = None) -> UpdateResult:
        raise NotImplementedError  # pragma: no cover - RelinearizedLaw never calls it

"""Relinearise each trial: any law, on the model linearised along the last trial."""

from __future__ import annotations

import inspect
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ..errors import DimensionError, ModelError
from ..linear import LinearModel
from .base import UpdateLaw, UpdateResult, finite_result, timed

__all__ = ["RelinearizedLaw"]


class RelinearizedLaw:
    """Build the law anew each trial on the plant linearised along the last trial.

    Laws trust a linear model; far from the operating point (large angles on
    the Hummingbird bench) the hover linearisation predicts poorly. This
    wrapper asks the plant for the exact time-varying linearisation along the
    trial just measured (``plant.linear_model_along(signals)``) and hands it
    to ``make_law`` before every update: the iterative relinearisation of
    nonlinear ILC. Each update then pays the law's set-up (e.g. a Riccati
    sweep or a QP build) once more.

    Parameters
    ----------
    plant : SimulatedPlant
        Anything with ``linear_model_along(signals) -> LinearModel``.
    make_law : callable
        ``make_law(model) -> UpdateLaw``, e.g.
        ``lambda model: NormOptimalILC(model, 100, 1e-4)``; or
        ``make_law(model, along)`` where ``along(output)`` gives the
        linearisation along the same trial with other outputs (e.g.
        ``along("u_total")`` for rotor-speed constraints).
    """

    def __init__(self, plant: Any, make_law: Callable[[LinearModel], UpdateLaw]) -> None:
        if not hasattr(plant, "linear_model_along"):
            raise ModelError(
                f"RelinearizedLaw: expected a plant with linear_model_along(), got "
                f"{type(plant).__name__}"
            )
        if not callable(make_law):
            raise ModelError(f"make_law: expected a callable, got {make_law!r}")
        self.plant, self.make_law = plant, make_law
        try:
            self._arity = len(inspect.signature(make_law).parameters)
        except (TypeError, ValueError):
            self._arity = 1
        self.name = "relinearized"
        self.last_law: UpdateLaw | None = None  # the law built for the latest update

    def update(
        self,
        u: Any,
        e: Any,
        y: Any = None,
        signals: dict[str, np.ndarray] | None = None,
    ) -> UpdateResult:
        """Linearise along the trial of ``signals``, build the law, and update.

        Parameters
        ----------
        u : array_like, shape (m, N)
            The last trial's input.
        e : array_like, shape (p, N)
            Its tracking error on the output samples.
        y : array_like, shape (p, N), optional
            Its measured outputs, passed on to the law.
        signals : dict of str to ndarray
            The plant's logged signals of that trial (required: the
            linearisation is taken along them).

        Returns
        -------
        UpdateResult
            The inner law's result; ``info["setup_time"]`` adds the time spent
            linearising and building the law.
        """
        start = time.perf_counter()
        if not signals:
            raise DimensionError("RelinearizedLaw: needs the logged signals of the last trial")
        model = self.plant.linear_model_along(signals)
        if self._arity == 2:
            law = self.make_law(
                model, lambda output: self.plant.linear_model_along(signals, output)
            )
        else:
            law = self.make_law(model)
        self.last_law = law
        setup = timed(start)
        result = finite_result(law.update(u, e, y=y, signals=signals), self)
        result.info["setup_time"] = setup
        return result

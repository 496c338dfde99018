""":func:`as_plant`: a user's plant object as a :class:`~ilc_opt.Plant`.

The one place that asks an object which of the plant traits it has
(:data:`~ilc_opt.plants.base.PLANT_TRAITS`); everywhere else a plant is a
:class:`~ilc_opt.Plant` and its traits are read directly.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ilc_opt._checks import positive_int
from ilc_opt.errors import ParameterError
from ilc_opt.plants.base import PLANT_TRAITS, Plant, TrialData

__all__ = ["as_plant"]


def as_plant(obj: Any) -> Plant:
    """``obj`` as a :class:`~ilc_opt.Plant`: itself, or a user's plant object adapted.

    An object with ``run(u)``, ``n_inputs`` and ``n_outputs`` (as
    :class:`~ilc_opt.Plant` has them) is wrapped once: its traits that it has
    (``relative_degree``, ``dt``, ``input_names``, ``output_names``,
    ``signal_names``, ``supports_probes``, ``time_varying``,
    ``can_linearise``) are read here, the others take the defaults of
    :class:`~ilc_opt.Plant`; its ``linear_model`` and ``linear_model_along``
    are used when it has them (``can_linearise`` then defaults to true), and
    any other attribute is the object's own.

    Parameters
    ----------
    obj : Plant or object
        The plant.

    Returns
    -------
    Plant
        ``obj`` when it is a :class:`~ilc_opt.Plant`, else the adapted object.

    Raises
    ------
    ParameterError
        When ``obj`` has no callable ``run`` or no ``n_inputs`` / ``n_outputs``
        (naming what it lacks), or these are not positive integers.
    """
    missing = [] if callable(getattr(obj, "run", None)) else ["run(u)"]
    missing += [name for name in ("n_inputs", "n_outputs") if getattr(obj, name, None) is None]
    if obj is None or missing:
        raise ParameterError(
            f"plant: expected a Plant (an object with run(u), n_inputs and n_outputs), "
            f"got {obj!r}, which lacks {' and '.join(missing)}"
        )
    for name in ("n_inputs", "n_outputs"):
        positive_int(getattr(obj, name), f"plant.{name}")
    return obj if isinstance(obj, Plant) else _Adapted(obj)


class _Adapted(Plant):
    """A user's plant object with the traits it lacks taken from :class:`Plant`."""

    def __init__(self, obj: Any) -> None:
        self.wrapped = obj
        self.n_inputs, self.n_outputs = int(obj.n_inputs), int(obj.n_outputs)
        self._linear_model = getattr(obj, "linear_model", None)
        self._linear_model_along = getattr(obj, "linear_model_along", None)
        traits = {"can_linearise": callable(self._linear_model_along)}
        traits.update((k, getattr(obj, k)) for k in PLANT_TRAITS if hasattr(obj, k))
        for name, value in traits.items():
            setattr(self, name, value)

    def run(self, u: Any) -> TrialData:
        return self.wrapped.run(u)

    def linear_model(self, output: str = "y") -> Any:
        if callable(self._linear_model):  # called as the object's own: no output for "y"
            return self._linear_model() if output == "y" else self._linear_model(output)
        return super().linear_model(output)

    def linear_model_along(self, signals: dict[str, np.ndarray], output: str = "y") -> Any:
        if callable(self._linear_model_along):
            along = self._linear_model_along
            return along(signals) if output == "y" else along(signals, output)
        return super().linear_model_along(signals, output)

    def __getattr__(self, name: str) -> Any:
        """Any other attribute: the user's object's own (e.g. for a law's ``check_plant``)."""
        if name == "wrapped":  # not yet set (a copy being built): no recursion
            raise AttributeError(name)
        return getattr(self.wrapped, name)

    def __repr__(self) -> str:
        return f"as_plant({self.wrapped!r})"

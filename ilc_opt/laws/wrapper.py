"""The base of the laws that wrap another, and :func:`as_law` for a law of the protocol alone."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ilc_opt._checks import short
from ilc_opt.errors import ArgumentError
from ilc_opt.laws.base import Law, UpdateResult

__all__ = ["LawWrapper", "as_law"]


class LawWrapper(Law):
    """Base of the laws that wrap another law: passes on its model, hooks and traits.

    The wrapped law validates the signals itself, so :meth:`~ilc_opt.Law.update` only
    times the wrapper's ``_update`` and checks its result.

    Parameters
    ----------
    law : UpdateLaw
        The wrapped law: a :class:`Law`, or any object with ``name`` and
        ``update`` (hooks and traits it does not have are those of
        :class:`Law`).
    """

    def __init__(self, law: Any) -> None:
        self.law = law
        self._inner = as_law(law)

    model = property(lambda self: self._inner.model, doc="The wrapped law's model.")
    warm_started = property(lambda self: self._inner.warm_started)  # type: ignore[assignment]
    needs_y = property(lambda self: self._inner.needs_y)  # type: ignore[assignment]
    needs_signals = property(lambda self: self._inner.needs_signals)  # type: ignore[assignment]
    needs_probes = property(lambda self: self._inner.needs_probes)  # type: ignore[assignment]

    def _validated(self, u: Any, e: Any, y: Any, signals: Any) -> tuple:
        return u, e, y, signals

    def check_initial(self, u0: np.ndarray) -> None:
        """The wrapped law's :meth:`Law.check_initial`.

        Parameters
        ----------
        u0 : ndarray, shape (m, N)
            The input of the first trial.
        """
        self._inner.check_initial(u0)

    def probe(self, u: Any, e: Any, y: Any, outputs: Sequence[Any] = ()) -> np.ndarray | None:
        """The wrapped law's :meth:`Law.probe`.

        Parameters
        ----------
        u, e, y : array_like
            The trial's input, error and outputs.
        outputs : sequence of array_like
            The outputs of the probes run so far for this update.
        """
        return self._inner.probe(u, e, y, outputs)

    def check_plant(self, plant: Any) -> None:
        """The wrapped law's :meth:`Law.check_plant`.

        Parameters
        ----------
        plant : Plant
            The plant the law will learn on.
        """
        self._inner.check_plant(plant)

    def __repr__(self) -> str:
        hyper = [f"{k}={short(v)}" for k, v in self.hyper().items() if k != "law"]
        parts = [repr(self.law), *hyper]
        return f"{type(self).__name__}({', '.join(parts)})"


class _Protocol(LawWrapper):
    """A law that only follows :class:`UpdateLaw`, with the hooks of :class:`Law` it lacks."""

    def __init__(self, law: Any) -> None:
        self.law, self._inner = law, self
        self.name = getattr(law, "name", type(law).__name__)

    model = property(lambda self: getattr(self.law, "model", None))
    warm_started = needs_y = needs_signals = False  # type: ignore[assignment]
    needs_probes = property(lambda self: bool(getattr(self.law, "needs_probes", False)))

    def update(
        self, u: Any, e: Any, y: Any = None, signals: Any = None, *, probes: Any = None
    ) -> UpdateResult:
        extra = {} if probes is None else {"probes": probes}
        return self.law.update(u, e, y=y, signals=signals, **extra)

    def probe(self, u: Any, e: Any, y: Any, outputs: Sequence[Any] = ()) -> np.ndarray | None:
        hook = getattr(self.law, "probe", None)
        return hook(u, e, y, outputs) if callable(hook) else None

    def check_initial(self, u0: np.ndarray) -> None:
        hook = getattr(self.law, "check_initial", None)
        if callable(hook):
            hook(u0)

    def check_plant(self, plant: Any) -> None:
        hook = getattr(self.law, "check_plant", None)
        if callable(hook):
            hook(plant)


def as_law(law: Any) -> Law:
    """``law`` as a :class:`Law`: itself, or a user's :class:`UpdateLaw` given the hooks.

    The one place that asks an object which of :class:`Law`'s attributes it
    has: a law written to the :class:`UpdateLaw` protocol alone keeps working
    wherever a :class:`Law` is expected, with its own ``model``,
    ``check_initial`` and ``check_plant`` when it has them.

    Parameters
    ----------
    law : UpdateLaw
        An object with ``update(u, e, y, signals)``.

    Raises
    ------
    ArgumentError
        When ``law`` has no callable ``update``.
    """
    if isinstance(law, Law):
        return law
    if law is None or not callable(getattr(law, "update", None)):
        raise ArgumentError(
            f"law: expected an update law (an object with update(u, e, y, signals)), got {law!r}"
        )
    return _Protocol(law)

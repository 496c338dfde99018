"""The damping of a constrained law's sequence of QPs: the proximal weight :class:`Damping`.

A sequence of QPs (a ``rate_of`` linearised again, or the sequential QPs along a
nonlinear prediction) can cycle between active sets; a proximal term
``ρ ‖δ‖²`` on the step of the next QP damps it without moving the fixed point.
"""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["PROX_START", "Damping"]

#: First proximal weight of a sequential QP, relative to the curvature of the
#: objective in the input (``QPLaw._curvature``): measured on the Hummingbird
#: step with a rotor slew limit, where undamped iterates cycled between two
#: active sets and a weight of about 6e-4 of ``q σ̄(G)²`` made them converge.
PROX_START = 1e-4


class Damping:
    """The proximal weight ``ρ`` of ``ρ ‖δ‖²`` added to the next QP of a sequence.

    Zero while the iterates converge; once an iterate no longer cuts the merit
    (largest mismatch or violation) by 10 % (the iterates can cycle between
    active sets), it starts at :data:`PROX_START` times the objective's
    curvature and grows ×4 each time it fails again; it halves while they
    converge. It vanishes at a fixed point (``δ = 0``), so it does not move the
    solution, only the path to it.
    """

    def __init__(self, scale: Callable[[], float]) -> None:
        # The scale (a σ̄ estimate) is computed on first need only: a QP that is
        # solved once (no sequence) never needs it.
        self._scale, self._value = scale, None
        self.rho, self._last = 0.0, None

    @property
    def scale(self) -> float:
        """The objective's curvature scale, computed once on first use."""
        if self._value is None:
            self._value = float(self._scale())
        return self._value

    def update(self, merit: float) -> None:
        """Adapt ``rho`` to the merit of the iterate just computed."""
        if self._last is not None and merit > 0.9 * self._last:
            self.rho = PROX_START * self.scale if self.rho == 0 else 4 * self.rho
        elif self.rho > PROX_START * self.scale / 100:
            self.rho /= 2
        else:
            self.rho = 0.0
        self._last = merit

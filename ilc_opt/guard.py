"""Safe learning: a divergence guard for :func:`~ilc_opt.run_trials`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from ._checks import positive_float
from .errors import ParameterError

__all__ = ["DivergenceGuard"]


@dataclass(frozen=True)
class DivergenceGuard:
    """What to do when a trial's error grows past the best one so far.

    A trial whose error norm exceeds ``factor`` times the smallest norm seen
    so far counts as divergent (model error, saturation, a disturbance the
    law learnt from). With ``action="fallback"`` the next input is computed
    from the best trial instead of the divergent one and every later step is
    scaled by ``shrink`` once more (``u = u_best + s (L(u_best) − u_best)``,
    ``s ← s · shrink``). With ``action="stop"`` the run ends there, and the
    history says why (``metadata["stopped"]``).

    Attributes
    ----------
    factor : float
        Growth over the best error norm that counts as divergence, ``≥ 1``.
    shrink : float
        Factor in ``(0, 1)`` applied to the step at each divergence.
    action : {"fallback", "stop"}
        Fall back to the best input with a smaller step, or stop.
    """

    factor: float = 1.2
    shrink: float = 0.5
    action: Literal["fallback", "stop"] = "fallback"

    def __post_init__(self) -> None:
        if positive_float(self.factor, "factor") < 1:
            raise ParameterError(f"factor: expected at least 1, got {self.factor}")
        if not 0 < positive_float(self.shrink, "shrink") < 1:
            raise ParameterError(f"shrink: expected a number in (0, 1), got {self.shrink}")
        if self.action not in ("fallback", "stop"):
            raise ParameterError(f"action: expected 'fallback' or 'stop', got {self.action!r}")

"""Update laws, one file each, all behind the :class:`UpdateLaw` protocol."""

from .base import LiftedLaw, UpdateLaw, UpdateResult
from .gradient import GradientILC
from .optimal_gain import OptimalGainGradientILC
from .ptype import PTypeILC

__all__ = [
    "GradientILC",
    "LiftedLaw",
    "OptimalGainGradientILC",
    "PTypeILC",
    "UpdateLaw",
    "UpdateResult",
]

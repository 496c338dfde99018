"""Update laws, one file each, all behind the :class:`UpdateLaw` protocol."""

from .base import LiftedLaw, UpdateLaw, UpdateResult
from .constrained import ConstrainedNormOptimalILC
from .custom_cost import CustomCostILC
from .gradient import GradientILC
from .norm_optimal import NormOptimalILC
from .optimal_gain import OptimalGainGradientILC
from .projected_gradient import ProjectedGradientILC
from .ptype import PTypeILC
from .qfilter import QFiltered
from .registry import LAWS, make_law
from .relinearized import RelinearizedLaw

__all__ = [
    "LAWS",
    "ConstrainedNormOptimalILC",
    "CustomCostILC",
    "GradientILC",
    "LiftedLaw",
    "NormOptimalILC",
    "OptimalGainGradientILC",
    "PTypeILC",
    "ProjectedGradientILC",
    "QFiltered",
    "RelinearizedLaw",
    "UpdateLaw",
    "UpdateResult",
    "make_law",
]

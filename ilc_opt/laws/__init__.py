"""Update laws, one file each, on the :class:`Law` base (any :class:`UpdateLaw` works too)."""

from ilc_opt.constraints.bounds import Bounds
from ilc_opt.laws.base import Law, UpdateLaw, UpdateResult
from ilc_opt.laws.constrained.norm_optimal import ConstrainedNormOptimalILC
from ilc_opt.laws.constrained.projected_gradient import ProjectedGradientILC
from ilc_opt.laws.custom.law import CustomCostILC
from ilc_opt.laws.filter import FilterILC, PDTypeILC, model_inverse
from ilc_opt.laws.gradient import GradientILC
from ilc_opt.laws.lifted_law import LiftedLaw
from ilc_opt.laws.model_free import ModelFreeGradientILC
from ilc_opt.laws.norm_optimal import NormOptimalILC
from ilc_opt.laws.optimal_gain import OptimalGainGradientILC
from ilc_opt.laws.ptype import PTypeILC
from ilc_opt.laws.qfilter import ButterworthQ, QFiltered
from ilc_opt.laws.registry import LAWS, make_law
from ilc_opt.laws.relinearized import RelinearizedLaw
from ilc_opt.laws.wrapper import LawWrapper, as_law

__all__ = [
    "LAWS",
    "Bounds",
    "ButterworthQ",
    "ConstrainedNormOptimalILC",
    "CustomCostILC",
    "FilterILC",
    "GradientILC",
    "Law",
    "LawWrapper",
    "LiftedLaw",
    "ModelFreeGradientILC",
    "NormOptimalILC",
    "OptimalGainGradientILC",
    "PDTypeILC",
    "PTypeILC",
    "ProjectedGradientILC",
    "QFiltered",
    "RelinearizedLaw",
    "UpdateLaw",
    "UpdateResult",
    "as_law",
    "make_law",
    "model_inverse",
]

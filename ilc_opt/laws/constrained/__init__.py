"""Constrained laws: the QP law base and the laws that solve one QP per trial."""

from ilc_opt.laws.constrained.base import QPLaw
from ilc_opt.laws.constrained.norm_optimal import ConstrainedNormOptimalILC
from ilc_opt.laws.constrained.projected_gradient import ProjectedGradientILC

__all__ = ["ConstrainedNormOptimalILC", "ProjectedGradientILC", "QPLaw"]

"""Custom costs: the law that minimises a user's cost each trial, and the
:class:`~ilc_opt.laws.custom.context.TrialContext` a cost is written against."""

from ilc_opt.laws.custom.context import TrialContext
from ilc_opt.laws.custom.law import CustomCostILC

__all__ = ["CustomCostILC", "TrialContext"]

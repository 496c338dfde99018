"""ilc-opt: optimisation-centric iterative learning control on CasADi.

The public names are re-exported here; each lives in a small module named
for what it holds (see docs/conventions.md).
"""

from .constraints import ConstraintSet, SignalConstraint
from .errors import (
    DimensionError,
    FileFormatError,
    ILCError,
    InfeasibleError,
    ModelError,
    NonFiniteError,
    ParameterError,
    SolverError,
    StepSizeError,
)
from .feedback import PID, closed_loop
from .guard import DivergenceGuard
from .laws import (
    ConstrainedNormOptimalILC,
    CustomCostILC,
    GradientILC,
    NormOptimalILC,
    OptimalGainGradientILC,
    ProjectedGradientILC,
    PTypeILC,
    QFiltered,
    RelinearizedLaw,
    UpdateLaw,
    UpdateResult,
)
from .lifted import LiftedOperator, from_lifted, lifted_matrix, to_lifted
from .linear import LinearModel
from .model import Model, Trajectory
from .plant import LinearPlant, Plant, SimulatedPlant, TrialData
from .runner import History, run_trials

__version__ = "0.1.0"

__all__ = [
    "PID",
    "ConstrainedNormOptimalILC",
    "ConstraintSet",
    "CustomCostILC",
    "DimensionError",
    "DivergenceGuard",
    "FileFormatError",
    "GradientILC",
    "History",
    "ILCError",
    "InfeasibleError",
    "LiftedOperator",
    "LinearModel",
    "LinearPlant",
    "Model",
    "ModelError",
    "NonFiniteError",
    "NormOptimalILC",
    "OptimalGainGradientILC",
    "PTypeILC",
    "ParameterError",
    "Plant",
    "ProjectedGradientILC",
    "QFiltered",
    "RelinearizedLaw",
    "SignalConstraint",
    "SimulatedPlant",
    "SolverError",
    "StepSizeError",
    "Trajectory",
    "TrialData",
    "UpdateLaw",
    "UpdateResult",
    "closed_loop",
    "from_lifted",
    "lifted_matrix",
    "run_trials",
    "to_lifted",
]

"""ilc-opt: optimisation-centric iterative learning control on CasADi.

The public names are re-exported here; each lives in a small module named
for what it holds (see docs/conventions.md).
"""

__version__ = "0.1.0"  # first: submodules read it

from .constraints import ConstraintSet, SignalConstraint
from .csvio import read_signals, write_signals
from .errors import (
    CSVFormatError,
    DimensionError,
    ExperimentError,
    FileFormatError,
    ILCError,
    InfeasibleError,
    ModelError,
    NonFiniteError,
    ParameterError,
    SolverError,
    StepSizeError,
)
from .experiment import Experiment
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
    make_law,
)
from .lifted import LiftedOperator, from_lifted, lifted_matrix, to_lifted
from .linear import LinearModel
from .model import Model, Trajectory
from .plant import LinearPlant, Plant, SimulatedPlant, TrialData
from .prediction import NonlinearPrediction
from .runner import History, run_trials

__all__ = [
    "PID",
    "CSVFormatError",
    "ConstrainedNormOptimalILC",
    "ConstraintSet",
    "CustomCostILC",
    "DimensionError",
    "DivergenceGuard",
    "Experiment",
    "ExperimentError",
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
    "NonlinearPrediction",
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
    "make_law",
    "read_signals",
    "run_trials",
    "to_lifted",
    "write_signals",
]

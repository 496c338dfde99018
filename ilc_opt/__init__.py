"""ilc-opt: optimisation-centric iterative learning control on CasADi.

The public names are re-exported here; each lives in a small module named
for what it holds (see docs/conventions.md). They are imported on first use
(PEP 562), so ``import ilc_opt`` and a command such as ``ilc-opt step`` start
without loading CasADi, NumPy or SciPy: a step takes its store's lock first.
"""

from __future__ import annotations

from ilc_opt._imports import lazy_exports
from ilc_opt._version import __version__ as __version__

#: Public name -> the module (of this package) that defines it.
_EXPORTS = {
    "SignalConstraint": "constraints.signal",
    "ArgumentError": "errors",
    "BoundsError": "errors",
    "CSVFormatError": "errors",
    "DimensionError": "errors",
    "ExperimentError": "errors",
    "SaveError": "errors",
    "FileFormatError": "errors",
    "ILCError": "errors",
    "ILCWarning": "errors",
    "InfeasibleError": "errors",
    "LawCheckError": "errors",
    "ModelError": "errors",
    "NonFiniteError": "errors",
    "ParameterError": "errors",
    "SolverError": "errors",
    "StepSizeError": "errors",
    "UnstableFilterWarning": "errors",
    "Experiment": "experiment",
    "PID": "systems.feedback",
    "closed_loop": "systems.feedback",
    "DivergenceGuard": "loop.guard",
    "History": "loop.history",
    "TrialRecord": "loop.records",
    "ClosedLoopILC": "plants.interop",
    "closed_loop_ilc": "plants.interop",
    "read_signals": "io.csv",
    "write_signals": "io.csv",
    "ButterworthQ": "laws.qfilter",
    "ConstrainedNormOptimalILC": "laws.constrained.norm_optimal",
    "CustomCostILC": "laws.custom.law",
    "DecayingGain": "laws.decaying",
    "Harmonic": "laws.decaying",
    "FilterILC": "laws.filter",
    "GradientILC": "laws.gradient",
    "ModelFreeGradientILC": "laws.model_free",
    "NormOptimalILC": "laws.norm_optimal",
    "OptimalGainGradientILC": "laws.optimal_gain",
    "PDTypeILC": "laws.filter",
    "ProjectedGradientILC": "laws.constrained.projected_gradient",
    "PTypeILC": "laws.ptype",
    "QFiltered": "laws.qfilter",
    "RelinearizedLaw": "laws.relinearized",
    "Bounds": "constraints.bounds",
    "Law": "laws.base",
    "LawWrapper": "laws.wrapper",
    "UpdateLaw": "laws.base",
    "UpdateResult": "laws.base",
    "make_law": "laws.registry",
    "model_inverse": "laws.filter",
    "point_to_point": "laws.weights",
    "LiftedOperator": "lifted.operator",
    "from_lifted": "lifted.operator",
    "lifted_matrix": "lifted.operator",
    "to_lifted": "lifted.operator",
    "LinearModel": "systems.linear",
    "Model": "systems.model",
    "Trajectory": "systems.model",
    "PerturbedPlant": "plants.perturbed",
    "NonlinearPrediction": "qp.nonlinear_prediction",
    "LinearPlant": "plants.linear",
    "Plant": "plants.base",
    "SimulatedPlant": "plants.simulated",
    "TrialData": "plants.base",
    "as_plant": "plants.adapter",
    "run_trials": "loop.runner",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

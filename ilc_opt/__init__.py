"""ilc-opt: optimisation-centric iterative learning control on CasADi.

The public names are re-exported here; each lives in a small module named
for what it holds (see docs/conventions.md). They are imported on first use
(PEP 562), so ``import ilc_opt`` and a command such as ``ilc-opt step`` start
without loading CasADi, NumPy or SciPy: a step takes its store's lock first.
"""

from __future__ import annotations

import importlib
from typing import Any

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
    "ButterworthQ": "laws",
    "ConstrainedNormOptimalILC": "laws",
    "CustomCostILC": "laws",
    "FilterILC": "laws",
    "GradientILC": "laws",
    "ModelFreeGradientILC": "laws",
    "NormOptimalILC": "laws",
    "OptimalGainGradientILC": "laws",
    "PDTypeILC": "laws",
    "ProjectedGradientILC": "laws",
    "PTypeILC": "laws",
    "QFiltered": "laws",
    "RelinearizedLaw": "laws",
    "Bounds": "constraints.bounds",
    "Law": "laws",
    "LawWrapper": "laws",
    "UpdateLaw": "laws",
    "UpdateResult": "laws",
    "make_law": "laws",
    "model_inverse": "laws",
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


def __getattr__(name: str) -> Any:
    """Import a public name (or a submodule) on first use."""
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    try:
        return importlib.import_module(f".{name}", __name__)
    except ModuleNotFoundError as exc:
        if exc.name != f"{__name__}.{name}":
            raise
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})

"""Update laws, one file each, on the :class:`Law` base (any :class:`UpdateLaw` works too).

Each name is imported from its own module on first use, so a law loads only
what it needs (the gradient law never imports the QP stack).
"""

from __future__ import annotations

from ilc_opt._imports import lazy_exports

#: Public name -> the module (of this package, or a sibling) that defines it.
_EXPORTS = {
    "LAWS": "registry",
    "Bounds": ".constraints.bounds",
    "ButterworthQ": "qfilter",
    "ConstrainedNormOptimalILC": "constrained.norm_optimal",
    "CustomCostILC": "custom.law",
    "DecayingGain": "decaying",
    "Harmonic": "decaying",
    "FilterILC": "filter",
    "GradientILC": "gradient",
    "Law": "base",
    "LawWrapper": "wrapper",
    "LiftedLaw": "lifted_law",
    "ModelFreeGradientILC": "model_free",
    "NormOptimalILC": "norm_optimal",
    "OptimalGainGradientILC": "optimal_gain",
    "PDTypeILC": "filter",
    "PTypeILC": "ptype",
    "ProjectedGradientILC": "constrained.projected_gradient",
    "QFiltered": "qfilter",
    "RelinearizedLaw": "relinearized",
    "UpdateLaw": "base",
    "UpdateResult": "base",
    "as_law": "wrapper",
    "make_law": "registry",
    "model_inverse": "filter",
    "point_to_point": "weights",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

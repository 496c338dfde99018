"""Every update law by name, and :func:`make_law` to build one from plain hyper-parameters.

The names are the law keys of ``ilc-opt compare`` and of the ``[law]`` table
of an experiment's TOML file (``ilc-opt init``), so a law can be chosen from
text: ``make_law("norm_optimal", model, Q=100.0, R=1e-4)``.
"""

from __future__ import annotations

import inspect
from types import MappingProxyType
from typing import Any

from ilc_opt._imports import import_object
from ilc_opt.constraints.bounds import gather_bounds
from ilc_opt.errors import ParameterError
from ilc_opt.laws.base import Law, UpdateLaw, constructor_parameters
from ilc_opt.laws.constrained.norm_optimal import ConstrainedNormOptimalILC
from ilc_opt.laws.constrained.projected_gradient import ProjectedGradientILC
from ilc_opt.laws.custom.law import CustomCostILC
from ilc_opt.laws.filter import FilterILC, PDTypeILC
from ilc_opt.laws.gradient import GradientILC
from ilc_opt.laws.model_free import ModelFreeGradientILC
from ilc_opt.laws.norm_optimal import NormOptimalILC
from ilc_opt.laws.optimal_gain import OptimalGainGradientILC
from ilc_opt.laws.ptype import PTypeILC
from ilc_opt.systems.linear import LinearModel

__all__ = ["LAWS", "law_class", "law_parameters", "make_law"]

#: Law name → class, in the table order of ``ilc-opt compare``.
LAWS = MappingProxyType(
    {
        "gradient": GradientILC,
        "optimal_gain": OptimalGainGradientILC,
        "p_type": PTypeILC,
        "norm_optimal": NormOptimalILC,
        "constrained_norm_optimal": ConstrainedNormOptimalILC,
        "projected_gradient": ProjectedGradientILC,
        "custom": CustomCostILC,
        "filter": FilterILC,
        "pd_type": PDTypeILC,
        "model_free_gradient": ModelFreeGradientILC,
    }
)


def law_class(name: Any) -> type[Law]:
    """The class of the law ``name`` (a key of :data:`LAWS`); its traits are its class variables.

    Parameters
    ----------
    name : str
        A key of :data:`LAWS`.

    Raises
    ------
    ParameterError
        When ``name`` is not a law.
    """
    if not isinstance(name, str) or name not in LAWS:
        raise ParameterError(f"name: expected one of {list(LAWS)}, got {name!r}")
    return LAWS[name]


def law_parameters(name: str) -> tuple[str, ...]:
    """The hyper-parameters the law ``name`` takes (its constructor's, without ``model``).

    Parameters
    ----------
    name : str
        A key of :data:`LAWS`.

    Returns
    -------
    tuple of str
        Keyword names, in the constructor's order.
    """
    return tuple(k for k in constructor_parameters(law_class(name)) if k != "model")


def make_law(name: str, model: LinearModel | None, **hyper: Any) -> UpdateLaw:
    """Build the law ``name`` for ``model`` with the hyper-parameters ``hyper``.

    Parameters
    ----------
    name : str
        A key of :data:`LAWS`: ``"gradient"``, ``"optimal_gain"``,
        ``"p_type"``, ``"norm_optimal"``, ``"constrained_norm_optimal"``,
        ``"projected_gradient"``, ``"custom"``, ``"filter"``, ``"pd_type"`` or
        ``"model_free_gradient"``.
    model : LinearModel or None
        The model the law trusts; ignored by the laws that take none
        (``"p_type"``, ``"filter"``, ``"pd_type"``, ``"model_free_gradient"``).
    **hyper
        The constructor's keyword arguments (see each law's class), e.g.
        ``Q=100.0, R=1e-4`` for ``"norm_optimal"``, or
        ``bounds=Bounds(u_max=0.8)`` for a constrained law (which also
        takes ``bounds`` as a dict, and ``u_min`` ... ``y_max`` as keywords
        of their own: :func:`~ilc_opt.constraints.bounds.gather_bounds`). The
        hyper-parameters of the law's ``callable_keys`` (``cost`` and
        ``constraints`` for ``"custom"``) may be references
        ``"module:function"``, imported here.

    Returns
    -------
    UpdateLaw
        The law.

    Raises
    ------
    ParameterError
        Naming the key, when ``name`` is not a law, a hyper-parameter is one
        the law does not take, a required one is missing, or a reference
        cannot be imported; and whatever the law's constructor raises for
        bad values.
    """
    cls = law_class(name)
    if cls.bounded:
        hyper = gather_bounds(hyper)
    params = constructor_parameters(cls)
    takes = [k for k in params if k != "model"]
    for key in hyper:
        if key not in takes:
            raise ParameterError(
                f"{key}: the law {name!r} ({cls.__name__}) takes no hyper-parameter {key!r}; "
                f"it takes {', '.join(takes) or 'none'}"
            )
    missing = [k for k in takes if params[k].default is inspect.Parameter.empty and k not in hyper]
    if missing:
        raise ParameterError(
            f"{missing[0]}: the law {name!r} ({cls.__name__}) needs the hyper-parameter"
            f"{'s' if len(missing) > 1 else ''} {', '.join(missing)}"
        )
    hyper = dict(hyper)
    for key in cls.callable_keys:
        if isinstance(hyper.get(key), str):
            hyper[key] = import_object(hyper[key], key)
    if "model" in params:
        return cls(model, **hyper)
    return cls(**hyper)

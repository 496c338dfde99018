"""Every update law by name, and :func:`make_law` to build one from plain hyper-parameters.

The names are the law keys of ``ilc-opt compare`` and of the ``[law]`` table
of an experiment's TOML file (``ilc-opt init``), so a law can be chosen from
text: ``make_law("norm_optimal", model, Q=100.0, R=1e-4)``. Each law's entry
may come with example hyper-parameters (:func:`example_hyper`): what
:func:`ilc_opt.testing.check_law` and the conformance tests build it with, and
what a study falls back to for a law it has no settings of its own for.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import numpy as np

from ilc_opt._imports import import_object
from ilc_opt.constraints.bounds import Bounds, gather_bounds
from ilc_opt.constraints.signal import SignalConstraint
from ilc_opt.errors import ParameterError
from ilc_opt.laws.base import Law, UpdateLaw, constructor_parameters
from ilc_opt.systems.linear import LinearModel, require_model

__all__ = ["LAWS", "example_hyper", "law_class", "law_parameters", "make_law"]


class _Laws(Mapping):
    """Law name → class, each class imported from its module when first looked up.

    So a command that names one law (``ilc-opt step`` of an experiment) loads
    that law's code only, and naming none loads none.
    """

    def __init__(self, where: dict[str, str]) -> None:
        self._where = where

    def __getitem__(self, name: str) -> type[Law]:
        module, _, attribute = self._where[name].partition(":")
        return getattr(importlib.import_module(f"ilc_opt.laws.{module}"), attribute)

    def __iter__(self) -> Iterator[str]:
        return iter(self._where)

    def __len__(self) -> int:
        return len(self._where)

    def __repr__(self) -> str:
        return f"LAWS({', '.join(self._where)})"


#: Law name → class, in the table order of ``ilc-opt compare``.
LAWS: Mapping[str, type[Law]] = _Laws(
    {
        "gradient": "gradient:GradientILC",
        "optimal_gain": "optimal_gain:OptimalGainGradientILC",
        "p_type": "ptype:PTypeILC",
        "norm_optimal": "norm_optimal:NormOptimalILC",
        "constrained_norm_optimal": "constrained.norm_optimal:ConstrainedNormOptimalILC",
        "projected_gradient": "constrained.projected_gradient:ProjectedGradientILC",
        "custom": "custom.law:CustomCostILC",
        "filter": "filter:FilterILC",
        "pd_type": "filter:PDTypeILC",
        "model_free_gradient": "model_free:ModelFreeGradientILC",
    }
)


#: The logged signal the example constraints bound, the input itself (``s = u``),
#: under the name :func:`ilc_opt.testing.check_law` passes it with.
EXAMPLE_SIGNAL = "s"


def _quadratic(e: Any, u: Any, u_prev: Any) -> Any:
    """``‖e‖² + 0.1 ‖u − u_prev‖²``: the example cost of the custom law."""
    import casadi as ca

    return ca.sumsqr(e) + 0.1 * ca.sumsqr(u - u_prev)


def _model_inverse(model: LinearModel, gain: float) -> LinearModel:
    from ilc_opt.laws.filter import model_inverse

    return model_inverse(model, gain)


def _butterworth(cutoff: float, dt: float) -> Any:
    from ilc_opt.laws.qfilter import ButterworthQ

    return ButterworthQ(cutoff, dt)


def _inverse_gain(model: LinearModel, scale: float) -> np.ndarray:
    """``scale · h₁⁺``: a fraction of the pseudo-inverse of the first Markov parameter ``CB``."""
    return scale * np.linalg.pinv(model.markov_parameters(2)[1])


def _input_signal(model: LinearModel) -> LinearModel:
    """The model of ``s = u``, logged with each input sample (relative degree 0)."""
    m = model.n_inputs
    return LinearModel(np.zeros((1, 1)), np.zeros((1, m)), np.zeros((m, 1)), np.eye(m), model.dt)


def _constrained(model: LinearModel) -> dict[str, Any]:
    signal = SignalConstraint(EXAMPLE_SIGNAL, _input_signal(model), lower=-5.0, upper=5.0)
    return {
        "Q": 1.0,
        "R": 0.1,
        "bounds": Bounds(u_min=-10.0, u_max=10.0, y_max=50.0, signal_bounds=(signal,)),
    }


#: Law name → its example hyper-parameters on a model; a law missing here needs none.
_EXAMPLES: dict[str, Callable[[LinearModel], dict[str, Any]]] = {
    "optimal_gain": lambda model: {"w": 1e-3},
    "p_type": lambda model: {"gain": _inverse_gain(model, 0.5)},
    "norm_optimal": lambda model: {"Q": 1.0, "R": 0.1},
    "constrained_norm_optimal": _constrained,
    "projected_gradient": lambda model: {"bounds": Bounds(u_min=-10.0, u_max=10.0)},
    "custom": lambda model: {"cost": _quadratic},
    "filter": lambda model: {
        "L": _model_inverse(model, 0.5),
        "lead": 1,
        "Q": {"cutoff": 2.0, "dt": model.dt},
    },
    "pd_type": lambda model: {
        "kp": _inverse_gain(model, 0.5),
        "kd": _inverse_gain(model, 0.05),
        "Q": _butterworth(2.0, model.dt),
        "dt": model.dt,
    },
    # beta=None: the first update also estimates the step size by power iteration
    "model_free_gradient": lambda model: {"probe_scale": 0.5, "power_iterations": 3},
}


def example_hyper(name: str, model: Any) -> dict[str, Any]:
    """Hyper-parameters that build a working example of the law ``name`` on ``model``.

    Small, well-posed values (not tuned for any plant): ``Q = 1``,
    ``R = 0.1`` for the norm-optimal laws, ``w = 10⁻³`` for the optimal gain,
    half the inverse of the first Markov parameter ``h₁ = CB`` as a P-type
    gain (``p_type``, ``pd_type`` with ``kd = h₁⁺/20``), half the model's
    inverse as a filter, the cost ``‖e‖² + 0.1 ‖u − u_prev‖²`` of the custom
    law, and for the constrained laws ``|u| ≤ 10``, ``y ≤ 50`` and, on
    ``constrained_norm_optimal``, ``|s| ≤ 5`` on the logged signal
    :data:`EXAMPLE_SIGNAL` ``s = u``. ``{}`` for a law whose constructor
    needs no hyper-parameter.

    Parameters
    ----------
    name : str
        A key of :data:`LAWS`.
    model : LinearModel or control system
        The discrete model the law will be built on (the gains are taken
        from it; ``m`` inputs, ``p`` outputs).

    Returns
    -------
    dict
        Keyword arguments for :func:`make_law` (or the law's class).

    Raises
    ------
    ParameterError
        When ``name`` is not a law.
    """
    law_class(name)
    example = _EXAMPLES.get(name)
    return {} if example is None else example(require_model(model, "example_hyper"))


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
    model : LinearModel, control system or None
        The model the law trusts (a python-control system is converted,
        :class:`~ilc_opt.Law`); ignored by the laws that take none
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

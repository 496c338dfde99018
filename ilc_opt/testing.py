"""``check_law``: the conformance checks every update law, ours or a user's, must pass.

In the manner of scikit-learn's ``check_estimator``: :func:`check_law` runs a
law through every check of :data:`CHECKS` and raises :class:`~ilc_opt.errors.LawCheckError`
naming the first check it fails. The answers are independent of the law's
code: a zero error must leave the input where it is (an ILC law's fixed point
is perfect tracking), the arrays passed in are compared with copies taken
before, the shapes with the model's, two fresh copies of the law with each
other.

Each check gets a fresh law (a deep copy of an instance, or one built anew
from a class or a factory) and fresh arrays of one trial of ``N`` samples:
``u`` constant per channel, ``e`` and ``y`` seeded noise, and the logged
signal ``s = u`` (:data:`~ilc_opt.laws.registry.EXAMPLE_SIGNAL`). A law that
runs probe experiments gets them, run on a :class:`~ilc_opt.LinearPlant` of
the model about the trial.
"""

from __future__ import annotations

import copy
import inspect
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import numpy as np

from ilc_opt._checks import positive_int
from ilc_opt.errors import (
    ArgumentError,
    DimensionError,
    ILCError,
    LawCheckError,
    NonFiniteError,
    ParameterError,
)
from ilc_opt.laws.base import Law, UpdateResult
from ilc_opt.laws.registry import EXAMPLE_SIGNAL, LAWS, example_hyper
from ilc_opt.laws.wrapper import as_law
from ilc_opt.plants.linear import LinearPlant
from ilc_opt.systems.linear import LinearModel, require_model

__all__ = ["CHECKS", "check_law", "example_model"]

#: The checks of :func:`check_law`, in the order they run.
CHECKS = (
    "traits",
    "result",
    "no_mutation",
    "zero_error",
    "deterministic",
    "ignores_y_and_signals",
    "wrong_shape",
    "non_finite_error",
    "repr",
)


def example_model() -> LinearModel:
    """The model the checks use when none is given: 3 states, 2 inputs, 2 outputs, ``dt = 0.1``.

    Stable (poles 0.9, 0.8, 0.7), relative degree 1 on both outputs with
    ``CB = 0.1 I``, and minimum phase, so every law of the registry is
    well posed on it (its inverse, :func:`~ilc_opt.model_inverse`, is stable).
    """
    A = [[0.9, 0.1, 0.0], [0.0, 0.8, 0.1], [0.0, 0.0, 0.7]]
    B = 0.1 * np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]])
    C = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
    return LinearModel(A, B, C, dt=0.1)


class _Skip(Exception):
    """A check that does not apply to this law (its reason is the message)."""


class _Case:
    """How to get a fresh law, the model of its shapes, and one trial's arrays."""

    def __init__(self, law: Any, model: Any, hyper: Any, N: int) -> None:
        self.N = positive_int(N, "N")
        self.hyper: Mapping[str, Any] | None = None
        if isinstance(law, type):
            self.model = example_model() if model is None else require_model(model, "model")
            self.hyper = _hyper_for(law, self.model, hyper)
            given = self.model if model is None else model  # the law coerces it itself
            self._make: Callable[[], Any] = lambda: _build(law, given, self.hyper)
            self.label = f"{law.__name__} ({getattr(law, 'name', '?')})"
        else:
            if hyper is not None:
                raise ArgumentError(
                    f"hyper: only a law class is built with hyper-parameters, got hyper with "
                    f"{type(law).__name__}"
                )
            if callable(getattr(law, "update", None)):
                first = law
                self._make = lambda: copy.deepcopy(law)
            elif callable(law):
                self._make = law
                first = _checked("build", law)
            else:
                raise ArgumentError(
                    f"law: expected a law (an object with update), a law class or a "
                    f"factory returning a law, got {law!r}"
                )
            own = getattr(first, "model", None)
            given = None if model is None else require_model(model, "model")
            if own is not None:
                self.model = own
            else:
                self.model = example_model() if given is None else given
            self.label = f"{type(first).__name__} ({getattr(first, 'name', '?')})"
        self._plant = LinearPlant(self.model)

    def law(self) -> Law:
        """A fresh law, as :func:`~ilc_opt.run_trials` holds it (:func:`~ilc_opt.laws.as_law`)."""
        return as_law(_checked("build", self._make, self.label))

    def trial(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """``u, e, y, signals`` of one trial, the same on every call."""
        m, p = self.model.n_inputs, self.model.n_outputs
        u = np.tile(np.linspace(0.3, -0.2, m)[:, None], (1, self.N))
        rng = np.random.default_rng(3)
        e = 0.1 * rng.standard_normal((p, self.N))
        y = 0.05 * rng.standard_normal((p, self.N))
        return u, e, y, {EXAMPLE_SIGNAL: u.copy()}

    def update(self, law: Law, u: Any, e: Any, y: Any = None, signals: Any = None) -> UpdateResult:
        """``law.update``, given the probes it asks for: ``y + G (v − u)`` of each probe input."""
        if not law.needs_probes:
            return law.update(u, e, y=y, signals=signals)
        outputs: list[np.ndarray] = []
        base = self._plant.run(u).y
        while (v := law.probe(u, e, y, outputs)) is not None:
            outputs.append(y + self._plant.run(v).y - base)
        return law.update(u, e, y=y, signals=signals, probes=outputs)


def _hyper_for(cls: type, model: LinearModel, hyper: Any) -> dict[str, Any]:
    if hyper is None:
        names = [name for name, known in LAWS.items() if known is cls]
        return example_hyper(names[0], model) if names else {}
    if callable(hyper):
        hyper = _checked("build", lambda: hyper(model))
    if not isinstance(hyper, Mapping):
        raise ArgumentError(
            f"hyper: expected a dict of hyper-parameters or a function of the "
            f"model returning one, got {type(hyper).__name__}"
        )
    return dict(hyper)


def _build(cls: type, model: LinearModel, hyper: Mapping[str, Any]) -> Any:
    """``cls(model, **hyper)`` when its constructor takes ``model``, else ``cls(**hyper)``."""
    if "model" in inspect.signature(cls).parameters:
        return cls(model, **hyper)
    return cls(**hyper)


def _checked(check: str, action: Callable[[], Any], label: str = "the law") -> Any:
    try:
        return action()
    except (LawCheckError, _Skip, _Failed):
        raise
    except Exception as exc:
        raise LawCheckError(
            f"check_law: check {check!r} failed for {label}: it raised {type(exc).__name__}: {exc}",
            check=check,
        ) from exc


def _require(ok: Any, message: str) -> None:
    if not ok:
        raise _Failed(message)


class _Failed(Exception):
    """A check's finding (turned into a :class:`LawCheckError` naming the check)."""


def _raises(error: type[ILCError], action: Callable[[], Any], what: str, match: str = "") -> None:
    try:
        action()
    except error as exc:
        _require(match in str(exc), f"{what}: the {error.__name__} does not name {match!r}: {exc}")
    except Exception as exc:
        raise _Failed(
            f"{what}: expected {error.__name__}, got {type(exc).__name__}: {exc}"
        ) from exc
    else:
        raise _Failed(f"{what}: expected {error.__name__}, nothing was raised")


# -- the checks ---------------------------------------------------------------------
def _traits(case: _Case) -> None:
    law = case.law()
    _require(
        isinstance(law.name, str) and law.name, f"name: expected a non-empty str, got {law.name!r}"
    )
    for trait in ("warm_started", "needs_y", "needs_signals", "needs_probes", "bounded"):
        value = getattr(law, trait)
        _require(isinstance(value, bool), f"{trait}: expected True or False, got {value!r}")
    keys = law.callable_keys
    _require(
        isinstance(keys, tuple) and all(isinstance(k, str) for k in keys),
        f"callable_keys: expected a tuple of str, got {keys!r}",
    )
    model = law.model
    _require(
        model is None or isinstance(model, LinearModel),
        f"model: expected a LinearModel or None, got {type(model).__name__}",
    )


def _result(case: _Case) -> None:
    u, e, y, signals = case.trial()
    result = case.update(case.law(), u, e, y, signals)
    _require(
        isinstance(result, UpdateResult),
        f"update: expected an UpdateResult, got {type(result).__name__}",
    )
    shape = np.shape(result.u)
    _require(shape == u.shape, f"the next input: expected shape {u.shape} (as u), got {shape}")
    _require(np.all(np.isfinite(result.u)), "the next input: expected finite values")
    for key in ("beta", "predicted_error_norm"):
        value = getattr(result, key)
        _require(
            value is None or np.isfinite(value), f"{key}: expected finite or None, got {value}"
        )
    _require(
        np.isfinite(result.solve_time) and result.solve_time >= 0,
        f"solve_time: expected a finite time ≥ 0, got {result.solve_time}",
    )
    _require(isinstance(result.status, str), f"status: expected a str, got {result.status!r}")
    _require(isinstance(result.info, dict), f"info: expected a dict, got {result.info!r}")


def _no_mutation(case: _Case) -> None:
    u, e, y, signals = case.trial()
    before = copy.deepcopy((u, e, y, signals))
    case.update(case.law(), u, e, y, signals)
    for name, now, then in zip("uey", (u, e, y), before[:3], strict=True):
        _require(np.array_equal(now, then), f"{name}: the update changed the array passed in")
    _require(signals.keys() == before[3].keys(), "signals: the update changed the dict passed in")
    for key, then in before[3].items():
        _require(np.array_equal(signals[key], then), f"signals[{key!r}]: the update changed it")


def _zero_error(case: _Case) -> None:
    u, e, y, signals = case.trial()
    result = case.update(case.law(), u, np.zeros_like(e), y, signals)
    gap = float(np.max(np.abs(np.asarray(result.u) - u)))
    _require(gap <= 1e-6, f"a zero error moved the input by up to {gap:.3g} (expected ≤ 1e-6)")


def _deterministic(case: _Case) -> None:
    u, e, y, signals = case.trial()
    one = case.update(case.law(), u, e, y, signals).u
    other = case.update(copy.deepcopy(case.law()), u, e, y, signals).u
    _require(
        np.array_equal(one, other),
        "two fresh copies of the law (one deep-copied) gave different next inputs for one trial",
    )


def _ignores_y_and_signals(case: _Case) -> None:
    u, e, y, signals = case.trial()
    law = case.law()
    read = [trait for trait in ("needs_y", "needs_signals") if getattr(law, trait)]
    if read:
        raise _Skip(
            f"the law reads y or signals ({' and '.join(read)} {'are' if len(read) > 1 else 'is'} "
            f"true): what it reads them for is its own tests' to check"
        )
    with_both = case.update(law, u, e, y, signals).u
    without = case.update(case.law(), u, e).u
    _require(
        np.array_equal(with_both, without),
        "y and signals changed the next input of a law whose needs_y and needs_signals are false",
    )


def _wrong_shape(case: _Case) -> None:
    u, e, y, signals = case.trial()
    law = case.law()
    p, N = e.shape
    wrong_e = np.zeros((p + 1, N))
    _raises(DimensionError, lambda: law.update(u, wrong_e, y=y, signals=signals), f"e {(p + 1, N)}")
    _raises(DimensionError, lambda: law.update(u[:, :-1], e, y=y, signals=signals), "u, N − 1")
    _raises(DimensionError, lambda: law.update(u, e, y=y.T, signals=signals), "y transposed", "y")


def _non_finite_error(case: _Case) -> None:
    u, e, y, signals = case.trial()
    e[-1, min(7, e.shape[1] - 1)] = np.nan
    _raises(NonFiniteError, lambda: case.law().update(u, e, y=y, signals=signals), "NaN in e")


def _repr(case: _Case) -> None:
    law = case.law()
    text = repr(law)
    _require("\n" not in text and len(text) < 600, f"expected one line < 600 chars, got {text!r}")
    _require("[[" not in text, f"expected no matrix written out, got {text!r}")
    for key in case.hyper or {}:
        _require(f"{key}=" in text, f"expected the hyper-parameter {key}= in {text!r}")


_RUN: dict[str, Callable[[_Case], None]] = {
    "traits": _traits,
    "result": _result,
    "no_mutation": _no_mutation,
    "zero_error": _zero_error,
    "deterministic": _deterministic,
    "ignores_y_and_signals": _ignores_y_and_signals,
    "wrong_shape": _wrong_shape,
    "non_finite_error": _non_finite_error,
    "repr": _repr,
}


def check_law(
    law: Any,
    *,
    model: Any = None,
    hyper: Mapping[str, Any] | Callable[[LinearModel], Mapping[str, Any]] | None = None,
    N: int = 60,
    checks: Iterable[str] | None = None,
    skip: Iterable[str] = (),
) -> dict[str, str]:
    """Run ``law`` through the conformance checks; raise on the first it fails.

    The checks (:data:`CHECKS`), each on a fresh law and fresh arrays:

    - ``traits``: ``name`` a non-empty str; ``warm_started``, ``needs_y``,
      ``needs_signals``, ``needs_probes``, ``bounded`` bools;
      ``callable_keys`` a tuple of str; ``model`` a ``LinearModel`` or ``None``;
    - ``result``: ``update`` returns an :class:`~ilc_opt.UpdateResult`
      whose next input has ``u``'s shape ``(m, N)`` and is finite, with a
      finite or ``None`` ``step`` and ``predicted_error_norm``, a
      ``solve_time ≥ 0``, a str ``status`` and a dict ``info``;
    - ``no_mutation``: ``u``, ``e``, ``y`` and ``signals`` are as before;
    - ``zero_error``: ``e = 0`` gives ``|u⁺ − u| ≤ 1e-6``;
    - ``deterministic``: two fresh laws (one a deep copy) give the same ``u⁺``;
    - ``ignores_y_and_signals``: a law whose ``needs_y`` and
      ``needs_signals`` are false gives the same ``u⁺`` without them
      (skipped for a law that reads them);
    - ``wrong_shape``: an ``e`` with ``p + 1`` rows, a ``u`` of ``N − 1``
      samples and a transposed ``y`` raise
      :class:`~ilc_opt.DimensionError` (naming ``y`` for ``y``);
    - ``non_finite_error``: NaN in ``e`` raises :class:`~ilc_opt.NonFiniteError`;
    - ``repr``: one line under 600 characters, no matrix written out, and
      for a class every hyper-parameter it was built with shown as ``key=``.

    A law written to the :class:`~ilc_opt.UpdateLaw` protocol alone is
    checked as :func:`~ilc_opt.run_trials` runs it, through
    :func:`~ilc_opt.laws.as_law`.

    Parameters
    ----------
    law : Law, UpdateLaw, class or callable
        What to check, in one of three forms:

        - an instance: deep-copied for each check (so it is never changed);
        - a class: built for each check as ``law(model, **hyper)`` (``model``
          as given, a python-control system included) when its constructor
          takes ``model``, else ``law(**hyper)``;
        - a factory: a function of no argument returning a fresh law.
    model : LinearModel or control system, optional
        The discrete model a class is built on and the arrays are shaped
        by (``m`` inputs, ``p`` outputs). An instance or a factory's law
        with a model of its own is checked on that one. Default:
        :func:`example_model`.
    hyper : dict or callable, optional
        For a class: its hyper-parameters, or a function of the
        (coerced) model returning them (for gains taken from the model).
        Default: :func:`~ilc_opt.laws.registry.example_hyper` for a class of
        the registry, else ``{}``.
    N : int
        Samples per trial, positive.
    checks : iterable of str, optional
        The checks to run (default: all of :data:`CHECKS`, in order).
    skip : iterable of str
        Checks not to run (a law that is meant to move a perfectly tracking
        input skips ``"zero_error"``); reported as skipped.

    Returns
    -------
    dict of str to str
        Per check run or skipped: ``"passed"`` or ``"skipped: <reason>"``.

    Raises
    ------
    LawCheckError
        Naming the check (also as its ``check`` attribute) and the law, on
        the first check it fails (``"build"`` when the law cannot be built).
    ArgumentError
        When ``law`` is neither a law, a class nor a factory, or ``hyper``
        is not a dict (or given with something else than a class).
    ParameterError
        When ``checks`` or ``skip`` names a check that does not exist.

    Examples
    --------
    >>> from ilc_opt import GradientILC
    >>> from ilc_opt.testing import check_law
    >>> check_law(GradientILC)["no_mutation"]
    'passed'
    """
    chosen = list(CHECKS if checks is None else checks)
    skipped = set(skip)
    unknown = [name for name in chosen + sorted(skipped) if name not in _RUN]
    if unknown:
        raise ParameterError(f"checks: expected names among {list(CHECKS)}, got {unknown}")
    case = _Case(law, model, hyper, N)
    out = {}
    for name in chosen:
        if name in skipped:
            out[name] = "skipped: asked to"
            continue
        try:
            _checked(name, lambda name=name: _RUN[name](case), case.label)
        except _Skip as why:
            out[name] = f"skipped: {why}"
            continue
        except _Failed as finding:
            raise LawCheckError(
                f"check_law: check {name!r} failed for {case.label}: {finding}", check=name
            ) from None
        out[name] = "passed"
    return out

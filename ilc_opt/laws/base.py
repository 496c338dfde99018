"""The update-law protocol, its result, and :class:`Law`, the base every law derives from.

Every law is a small strategy object: the model it trusts and its
hyper-parameters go into the constructor, and ``update(u, e, y, signals)``
returns an :class:`UpdateResult`. :class:`Law` owns what every law does alike
(validation, timing, the finite check, the hooks and traits);
:class:`~ilc_opt.LawWrapper` (``ilc_opt.laws.wrapper``) is the base of the
laws that wrap another. The runner never needs to know which law it holds.
"""

from __future__ import annotations

import functools
import inspect
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from ilc_opt._checks import as_signal, real_array, short
from ilc_opt.errors import ArgumentError, DimensionError, NonFiniteError
from ilc_opt.systems.linear import LinearModel, require_model

__all__ = [
    "Law",
    "UpdateLaw",
    "UpdateResult",
    "constructor_parameters",
    "finite_result",
]


@dataclass(frozen=True)
class UpdateResult:
    """The outcome of one trial update.

    Attributes
    ----------
    u : ndarray, shape (m, N)
        The input for the next trial.
    beta : float or None
        The learning gain used (``β``), when the law has one.
    predicted_error_norm : float or None
        ``‖e_{k+1}‖`` that the law's model predicts for the next trial.
    status : str
        ``"ok"``, or a solver status for optimisation-based laws.
    solve_time : float
        Wall time of the update, s.
    info : dict
        Further law-specific diagnostics.
    """

    u: np.ndarray
    beta: float | None = None
    predicted_error_norm: float | None = None
    status: str = "ok"
    solve_time: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class UpdateLaw(Protocol):
    """What :func:`~ilc_opt.run_trials` needs of an update law.

    Any object with a ``name`` and an ``update`` method as :meth:`Law.update`
    is a law; subclassing :class:`Law` adds the shared validation, timing and
    finite check, the hooks and the traits.
    """

    name: str

    def update(
        self,
        u: np.ndarray,
        e: np.ndarray,
        y: np.ndarray | None = None,
        signals: dict[str, np.ndarray] | None = None,
    ) -> UpdateResult:
        """The next input from the last trial (what each argument means: :meth:`Law.update`).

        Parameters
        ----------
        u, e : array_like
            The last trial's input ``(m, N)`` and tracking error ``(p, N)``.
        y : array_like, optional
            Its measured outputs ``(p, N)``.
        signals : dict of str to ndarray, optional
            Its logged signals.
        """
        ...


def finite_result(result: UpdateResult, law: Any) -> UpdateResult:
    """``result``, after checking that the next input and the diagnostics are finite.

    Raises
    ------
    NonFiniteError
        Naming the law, when the next input holds NaN or inf (the caller,
        e.g. :func:`~ilc_opt.run_trials`, adds the trial), and why: the law's
        :meth:`Law.divergence_hint` when it has one (an unstable filter),
        else that the error may be too large for the model or hold NaN.
    """
    name = f"{type(law).__name__} ({getattr(law, 'name', '?')})"
    u = real_array(result.u, f"{name}: the next input")
    bad = ~np.isfinite(u)
    if bad.any():
        where = tuple(int(i) for i in np.argwhere(bad)[0])
        hint = getattr(law, "divergence_hint", None)
        cause = hint() if callable(hint) else None
        if cause is None:
            cause = (
                "the error it was given may be too large for the model (largest |e| overflows "
                "the arithmetic) or hold NaN"
            )
        raise NonFiniteError(
            f"{name}: expected a finite next input, got {u[where]} at index {where} "
            f"({int(bad.sum())} of {u.size} values); {cause}"
        )
    for key in ("beta", "predicted_error_norm"):
        value = getattr(result, key)
        if value is not None and not np.isfinite(value):
            raise NonFiniteError(f"{name}: expected a finite {key}, got {value}")
    return result


class Law:
    """Base of the update laws: validation, timing, the finite check, hooks and traits.

    A subclass implements ``_update``, which gets ``u`` and ``e`` as float
    arrays of the law's shapes (``y`` checked likewise when given, and
    ``signals`` a mapping or ``None``) and returns an :class:`UpdateResult`;
    :meth:`update` times it (``solve_time``) and refuses a next input or
    diagnostic that is not finite.

    The model is coerced here, once, for every law: a subclass whose
    constructor has a parameter ``model`` receives it as a discrete
    :class:`~ilc_opt.LinearModel`, whatever model was passed — a
    ``LinearModel`` as it is, a python-control ``StateSpace``,
    ``TransferFunction`` or any system ``control.ss`` converts through
    :meth:`~ilc_opt.LinearModel.from_statespace` (its channel names kept). A
    continuous system or a non-model is refused with a
    :class:`~ilc_opt.ModelError` naming the law, ``None`` with a
    :class:`~ilc_opt.ParameterError` unless the parameter's default is
    ``None``.

    :func:`ilc_opt.testing.check_law` runs a law, a subclass of this or any
    :class:`UpdateLaw`, through the conformance checks every law of the
    toolkit passes.

    Attributes
    ----------
    name : str
        The law's key (in :data:`~ilc_opt.laws.LAWS` for the built-in laws).
    model : LinearModel or None
        The model the law trusts; ``None`` for a law without one.
    warm_started : bool
        The law's solver starts from the previous trial's solution, or the law
        keeps what it measured (the step size the model-free law estimates
        after trial 1), so a law rebuilt between trials gives the iterates of
        one kept alive only when the earlier trials are passed through it
        again (the experiment does).
    needs_y : bool
        The law may read the measured outputs ``y`` (output bounds, a
        nonlinear prediction); the others ignore them. A class variable,
        which a law whose needs depend on its arguments sets per instance
        (:class:`~ilc_opt.CustomCostILC`).
    needs_signals : bool
        The law may read the plant's logged ``signals`` (per instance as
        ``needs_y``).
    needs_probes : bool
        The law measures on the plant what it has no model for: after a
        trial, :meth:`probe` asks for extra experiments, and their outputs
        are passed to :meth:`update` as ``probes`` (the runner and
        ``ilc-opt step`` run them).
    bounded : bool
        The law takes ``bounds=Bounds(...)``.
    callable_keys : tuple of str
        Hyper-parameters that take a Python callable, which
        :func:`~ilc_opt.make_law` also accepts as a reference
        ``"module:function"``.
    """

    name: ClassVar[str] = "law"
    warm_started: ClassVar[bool] = False
    needs_y: ClassVar[bool] = False
    needs_signals: ClassVar[bool] = False
    needs_probes: ClassVar[bool] = False
    bounded: ClassVar[bool] = False
    callable_keys: ClassVar[tuple[str, ...]] = ()
    model: LinearModel | None = None

    def __init_subclass__(cls, **kwargs: Any) -> None:
        """Wrap a constructor that takes ``model`` so it receives a :class:`LinearModel`."""
        super().__init_subclass__(**kwargs)
        init = vars(cls).get("__init__")
        if init is not None and "model" in inspect.signature(init).parameters:
            cls.__init__ = _coercing_model(init)

    def update(
        self,
        u: Any,
        e: Any,
        y: Any = None,
        signals: Mapping[str, np.ndarray] | None = None,
        *,
        probes: Sequence[Any] | None = None,
    ) -> UpdateResult:
        """Next input from the last trial's input, error, outputs and logged signals.

        Parameters
        ----------
        u : array_like, shape (m, N)
            The last trial's input ``u_k``.
        e : array_like, shape (p, N)
            Its tracking error ``reference − y`` on the output samples of the
            time convention (``y_i(r_i) ... y_i(N-1+r_i)``), so column ``t``
            is ``e(t + r)``.
        y : array_like, shape (p, N), optional
            Its measured outputs on the same samples. Read by the laws whose
            ``needs_y`` is true (the constrained laws, for output bounds
            and a nonlinear prediction; then required when ``y_min`` or
            ``y_max`` is given); checked and ignored by the others.
        signals : dict of str to ndarray, optional
            The plant's logged signals (``TrialData.signals``), each
            ``(k, N)``. Read by the laws whose ``needs_signals`` is true
            (signal constraints, relinearisation); ignored by the others.
        probes : sequence of array_like, each (p, N), optional
            For a law whose ``needs_probes`` is true: the outputs of the
            probe experiments :meth:`probe` asked for after this trial, in
            order (passed to its ``_update``).

        Returns
        -------
        UpdateResult
            The next trial's input ``(m, N)``, the wall time of the update
            (``solve_time``) and the law's diagnostics (see each law's
            ``_update``).

        Raises
        ------
        DimensionError
            When ``u``, ``e`` or ``y`` do not have the law's shapes.
        NonFiniteError
            When ``u``, ``e`` or ``y`` hold NaN or inf, or the next input or a
            diagnostic is not finite.
        ArgumentError
            When ``signals`` is not a mapping, or probe outputs are given to a
            law that runs no probes.
        """
        start = time.perf_counter()
        args = self._validated(u, e, y, signals)
        if self.needs_probes:
            result = self._update(*args, probes=list(probes or ()))
        elif probes:
            raise ArgumentError(
                f"probes: the law {self.name!r} runs no probe experiments, got "
                f"{len(probes)} probe outputs"
            )
        else:
            result = self._update(*args)
        return finite_result(replace(result, solve_time=timed(start)), self)

    def _update(
        self,
        u: np.ndarray,
        e: np.ndarray,
        y: np.ndarray | None,
        signals: Mapping[str, np.ndarray] | None,
    ) -> UpdateResult:
        """The law's step on validated arrays (``u`` ``(m, N)``, ``e`` ``(p, N)``)."""
        raise NotImplementedError(f"{type(self).__name__} implements no _update")

    def _inputs(self, u: Any, e: Any) -> tuple[np.ndarray, np.ndarray]:
        """``u`` and ``e`` as finite float arrays shaped by the model (any ``N``)."""
        e = real_array(e, "e")
        if e.ndim != 2:
            raise DimensionError(f"e: expected shape (p, N), got {e.shape}")
        m, p = (None, None) if self.model is None else (self.model.n_inputs, self.model.n_outputs)
        e = as_signal(e, p, e.shape[1], "e")
        return as_signal(u, m, e.shape[1], "u"), e

    def _validated(self, u: Any, e: Any, y: Any, signals: Any) -> tuple:
        u, e = self._inputs(u, e)
        if y is not None:
            y = as_signal(y, e.shape[0], e.shape[1], "y")
        if signals is not None and not isinstance(signals, Mapping):
            raise ArgumentError(
                f"signals: expected a dict of logged signals or None, got {type(signals).__name__}"
            )
        return u, e, y, signals

    def probe(self, u: Any, e: Any, y: Any, outputs: Sequence[Any] = ()) -> np.ndarray | None:
        """The input of the next probe experiment after a trial, or ``None`` (here: always).

        A law whose ``needs_probes`` is true asks here, one at a time, for the
        experiments its update needs; ``None`` when it has all it needs.

        Parameters
        ----------
        u, e, y : array_like
            The trial's input ``(m, N)``, error and outputs ``(p, N)``.
        outputs : sequence of array_like, each (p, N)
            The outputs of the probes run so far for this update, in order.
        """
        return None

    def divergence_hint(self) -> str | None:
        """Why this law itself may give a non-finite next input, or ``None`` (here: always).

        The message of the :class:`~ilc_opt.NonFiniteError` such an input
        raises says this instead of its generic cause (an error too large for
        the model); :class:`~ilc_opt.FilterILC` names its unstable filter.
        """
        return None

    def check_initial(self, u0: np.ndarray) -> None:
        """Refuse, before any trial, a first input the law cannot start from (here: none).

        :func:`~ilc_opt.run_trials` and the experiment call it with the first
        input; the constrained laws refuse one outside their input bounds.

        Parameters
        ----------
        u0 : ndarray, shape (m, N)
            The input of the first trial.
        """

    def check_plant(self, plant: Any) -> None:
        """Refuse, before any trial, a plant the law cannot learn on (here: none).

        :func:`~ilc_opt.run_trials` calls it with its plant; the constrained
        laws refuse signal constraints on signals the plant does not log.

        Parameters
        ----------
        plant : Plant
            The plant the law will learn on.
        """

    def hyper(self) -> dict[str, Any]:
        """The hyper-parameters that differ from the constructor's defaults, by name.

        Read from the attributes named as the constructor's parameters (the
        model excluded); a parameter not kept under its name is left out.
        """
        out = {}
        for key, param in constructor_parameters(type(self)).items():
            if key == "model" or not hasattr(self, key):
                continue
            value = getattr(self, key)
            if param.default is inspect.Parameter.empty or not _same(value, param.default):
                out[key] = value
        return out

    def _repr_note(self) -> str:
        """Text after the hyper-parameters in ``repr`` (e.g. ``"; σ̄ ..."``)."""
        return ""

    def __repr__(self) -> str:
        parts = [] if self.model is None else [repr(self.model)]
        parts += [f"{k}={short(v)}" for k, v in self.hyper().items()]
        return f"{type(self).__name__}({', '.join(parts)}{self._repr_note()})"


def _coercing_model(init: Callable[..., None]) -> Callable[..., None]:
    """``init`` called with its ``model`` argument as :func:`require_model` returns it."""
    signature = inspect.signature(init)
    optional = signature.parameters["model"].default is None

    @functools.wraps(init)
    def __init__(self: Law, *args: Any, **kwargs: Any) -> None:
        try:
            bound = signature.bind(self, *args, **kwargs)
        except TypeError:  # wrong arguments: the constructor itself says which
            bound = None
        if bound is not None and "model" in bound.arguments:
            model = bound.arguments["model"]
            if not (model is None and optional):
                bound.arguments["model"] = require_model(model, type(self).__name__)
            return init(*bound.args, **bound.kwargs)
        return init(self, *args, **kwargs)

    return __init__


def constructor_parameters(cls: type) -> dict[str, inspect.Parameter]:
    """The named parameters of ``cls``'s constructor (no ``self``, ``*args``, ``**kw``).

    A constructor that passes ``**options`` on to its base's takes the base's
    parameters too (up to the first constructor without ``**``).
    """
    kinds = (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)
    out: dict[str, inspect.Parameter] = {}
    for klass in cls.__mro__:
        if "__init__" not in vars(klass):
            continue
        params = dict(inspect.signature(vars(klass)["__init__"]).parameters)
        params.pop("self", None)
        for key, param in params.items():
            if param.kind not in kinds:
                out.setdefault(key, param)
        if all(p.kind is not inspect.Parameter.VAR_KEYWORD for p in params.values()):
            break
    return out


def _same(value: Any, default: Any) -> bool:
    if value is default:
        return True
    if isinstance(value, np.ndarray) or isinstance(default, np.ndarray):
        return False
    try:
        return bool(value == default)
    except Exception:  # an object whose == is not a truth value
        return False


def timed(start: float) -> float:
    """Seconds since ``start`` (a ``time.perf_counter()`` value)."""
    return time.perf_counter() - start

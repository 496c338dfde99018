"""The TOML file of an experiment (``ilc-opt init EXP --config experiment.toml``).

::

    dt = 0.02                       # sample time, s (must be the model's)
    reference = "reference.csv"     # outputs to track (ilc_opt.io.csv layout)
    u0 = "u0.csv"                   # optional first input; zeros otherwise
    packages = []                   # optional: installed packages the factory may come from
    [model]
    factory = "my_rig.models:closed_loop"   # returns a discrete LinearModel
    kwargs = {}                     # keyword arguments of the factory
    [law]
    name = "norm_optimal"           # a key of ilc_opt.laws.LAWS
    Q = 1000.0                      # ... and the law's hyper-parameters
    R = 0.001
    [law.bounds]                    # a constrained law's Bounds (ilc_opt.Bounds)
    u_max = 0.8                     # (also read as keys u_min ... y_max of [law])
    [guard]                         # optional divergence guard (ilc_opt.DivergenceGuard)
    factor = 1.2                    # ‖e‖ > factor × the best so far counts as divergent
    shrink = 0.5                    # the step scale is multiplied by it at each divergence
    action = "fallback"             # or "stop"
    [limits]                        # optional: the largest |value| a log may hold, per output
    phi = 1.0                       # default: 1e6 × the reference's largest magnitude

Paths are relative to the TOML file, and its folder is searched first when
the factory (or a custom law's ``cost = "module:function"`` and
``constraints = "module:function"``) is imported, so the user's own module
can sit next to it. The experiment keeps referring to that folder: every
``step`` imports the modules from there again (and refuses them when they
changed since ``init``, see :mod:`ilc_opt.experiment.setup`).

Where that code may come from (the folder, or an installed package named in
``packages``) and what the store's digests protect against are in
:mod:`ilc_opt.experiment.trust`.

Values are taken with the TOML type they are written in, never coerced:
``dt``, the guard's ``factor`` and ``shrink``, the limits and a law's numeric
hyper-parameters are numbers (``Q = "100"`` and ``Q = true`` are refused);
the kind a hyper-parameter takes is read from the law's constructor (a
boolean, string or table default or annotation; numbers or arrays of numbers
otherwise). Every problem (an unknown key, a value of the wrong type, a
factory that cannot be imported, raises, exits or returns something other
than a discrete ``LinearModel``, a hyper-parameter the law does not take)
raises an :class:`~ilc_opt.ILCError` whose one-line message names the file
and the key.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ilc_opt._imports import import_object, one_line, search_path
from ilc_opt.constraints.bounds import BOUND_KEYS, gather_bounds
from ilc_opt.errors import FileFormatError, ILCError, ModelError, ParameterError
from ilc_opt.experiment.toml_values import (
    is_number,
    is_numeric,
    plain,
    positive,
    unknown,
    wrong_type,
)
from ilc_opt.experiment.trust import Where, defined_where_allowed, read_packages
from ilc_opt.io.atomic import read_bounded
from ilc_opt.laws.base import constructor_parameters
from ilc_opt.laws.registry import LAWS, law_class, make_law
from ilc_opt.loop.guard import DivergenceGuard
from ilc_opt.systems.linear import LinearModel

__all__ = ["ExperimentConfig", "read_config"]

#: Largest TOML file read (a configuration is a few hundred bytes).
MAX_CONFIG_BYTES = 1 << 20
_TOP_KEYS = ("dt", "reference", "u0", "packages", "model", "law", "guard", "limits")
_MODEL_KEYS = ("factory", "kwargs")
_GUARD_KEYS = ("factor", "shrink", "action")
#: What a bounded law's ``bounds`` may hold in an experiment: not ``signals``
#: (signal constraints bound logged plant signals, which a log of the outputs
#: does not carry).
_BOUND_TABLE_KEYS = BOUND_KEYS


@dataclass(frozen=True)
class ExperimentConfig:
    """A validated experiment configuration; paths are absolute.

    Attributes
    ----------
    source : pathlib.Path
        The TOML file it was read from.
    folder : pathlib.Path
        The folder searched first for the factory's and callbacks' modules.
    dt : float
        Sample time, s.
    reference : pathlib.Path
        The reference CSV file.
    u0 : pathlib.Path or None
        The first input's CSV file, or ``None`` for zeros.
    factory : str
        ``"module:function"`` returning the law's ``LinearModel``.
    kwargs : dict
        Keyword arguments of the factory.
    law : str
        A key of :data:`ilc_opt.laws.LAWS`.
    hyper : dict
        The law's hyper-parameters, as written in the TOML file.
    guard : dict or None
        The ``[guard]`` table resolved (``factor``, ``shrink``, ``action``,
        defaults filled in), or ``None`` for no divergence guard.
    limits : dict
        The ``[limits]`` table: output name → largest accepted ``|y|`` in a log.
    packages : tuple of str
        The installed packages (top-level import names) the factory and the
        callbacks may be defined in, besides the modules of ``folder``.
    """

    source: Path
    folder: Path
    dt: float
    reference: Path
    u0: Path | None
    factory: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    law: str = ""
    hyper: dict[str, Any] = field(default_factory=dict)
    guard: dict[str, Any] | None = None
    limits: dict[str, float] = field(default_factory=dict)
    packages: tuple[str, ...] = ()

    def divergence_guard(self) -> DivergenceGuard | None:
        """The :class:`~ilc_opt.DivergenceGuard` of ``[guard]``, or ``None``."""
        return None if self.guard is None else DivergenceGuard(**self.guard)

    def to_json(self) -> dict[str, Any]:
        """The configuration as a JSON-serialisable dict (read back by :meth:`from_json`)."""
        return {
            "source": str(self.source),
            "folder": str(self.folder),
            "dt": self.dt,
            "reference": str(self.reference),
            "u0": None if self.u0 is None else str(self.u0),
            "factory": self.factory,
            "kwargs": self.kwargs,
            "law": self.law,
            "hyper": self.hyper,
            "guard": self.guard,
            "limits": self.limits,
            "packages": list(self.packages),
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> ExperimentConfig:
        """The configuration saved by :meth:`to_json`.

        Parameters
        ----------
        data : dict
            The output of :meth:`to_json`.
        """
        try:
            return cls(
                source=Path(data["source"]),
                folder=Path(data["folder"]),
                dt=float(data["dt"]),
                reference=Path(data["reference"]),
                u0=None if data["u0"] is None else Path(data["u0"]),
                factory=str(data["factory"]),
                kwargs=dict(data["kwargs"]),
                law=str(data["law"]),
                hyper=dict(data["hyper"]),
                guard=None if data.get("guard") is None else dict(data["guard"]),
                limits=dict(data.get("limits", {})),
                packages=tuple(map(_text, data.get("packages", []))),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise FileFormatError(f"expected a saved experiment configuration ({exc!r})") from None

    def _where(self, key: str) -> Where:
        """Where code named at ``key`` may come from (for :mod:`~ilc_opt.experiment.trust`)."""
        return Where(f"{self.source}: {key}", self.folder, self.packages)

    def _error(self, exc: ILCError, key: str) -> ILCError:
        """``exc`` with its message prefixed by the file and the TOML key."""
        exc.args = (f"{self.source}: {key}{one_line(exc)}", *exc.args[1:])
        return exc

    def build_model(self) -> LinearModel:
        """Import and call the factory; check it returns a discrete model with this ``dt``.

        Returns
        -------
        LinearModel
        """
        try:
            factory = import_object(self.factory, "factory", self.folder)
        except ILCError as exc:
            raise self._error(exc, "[model] ") from None
        if not callable(factory):
            raise ModelError(
                f"{self.source}: [model] factory: expected {self.factory!r} to be callable, "
                f"got {type(factory).__name__}"
            )
        defined_where_allowed(factory, self.factory, self._where("[model] factory"))
        try:
            with search_path(self.folder):
                model = factory(**self.kwargs)
        except (Exception, SystemExit) as exc:  # the user's code: one line, whatever it raises
            raise ModelError(
                f"{self.source}: [model] factory: {self.factory}(**kwargs) raised "
                f"{type(exc).__name__}: {one_line(exc)}"
            ) from exc
        if not isinstance(model, LinearModel):
            raise ModelError(
                f"{self.source}: [model] factory: expected {self.factory!r} to return a "
                f"LinearModel, got {type(model).__name__}"
            )
        if not model.is_discrete:
            raise ModelError(
                f"{self.source}: [model] factory: expected a discrete LinearModel, got a "
                f"continuous one from {self.factory!r} (discretize it with dt)"
            )
        if abs(model.dt - self.dt) > 1e-9 * self.dt:
            raise ParameterError(
                f"{self.source}: dt: expected the model's sample time {model.dt:g} s "
                f"(from {self.factory!r}), got {self.dt:g} s"
            )
        return model

    def build_law(self, model: LinearModel) -> Any:
        """The law named in ``[law]`` for ``model``, its references imported.

        Parameters
        ----------
        model : LinearModel
            The model the law trusts (from :meth:`build_model`).
        """
        hyper = dict(self.hyper)
        try:
            cls = law_class(self.law)
            for key in cls.callable_keys:
                if key in hyper:
                    obj = import_object(hyper[key], key, self.folder)
                    hyper[key] = defined_where_allowed(obj, hyper[key], self._where(f"[law] {key}"))
            with search_path(self.folder):
                return make_law(self.law, model, **hyper)
        except ILCError as exc:
            raise self._error(exc, "[law] ") from None
        except (Exception, SystemExit) as exc:  # the user's code: one line, whatever it raises
            raise ParameterError(
                f"{self.source}: [law] building the law {self.law!r} raised "
                f"{type(exc).__name__}: {one_line(exc)}"
            ) from exc


def _text(value: Any) -> str:
    if not isinstance(value, str):
        raise TypeError(f"expected a string, got {value!r}")
    return value


def _path(value: Any, key: str, folder: Path, source: Path) -> Path:
    if not isinstance(value, str) or not value:
        raise ParameterError(f"{source}: {key}: expected a file name, got {value!r}")
    path = (folder / value).resolve()
    if not path.is_file():
        raise ParameterError(f"{source}: {key}: expected a file, {path} does not exist")
    return path


def _hyper_kind(law: str, key: str) -> str:
    """The TOML kind the hyper-parameter ``key`` of ``law`` takes, read from its constructor.

    ``"string"`` for a reference ``"module:function"`` or a string default or
    annotation, ``"boolean"`` and ``"table"`` likewise; ``"number"`` (a
    number or an array of numbers) otherwise; ``""`` for a key the law does
    not take (:func:`~ilc_opt.laws.make_law` names it).
    """
    cls = LAWS[law]
    if key in cls.callable_keys:
        return "string"
    if cls.bounded and key in BOUND_KEYS:
        return "number"  # the flat keys of the bounds, as experiments were first written
    if cls.bounded and key == "bounds":
        return "table"
    param = constructor_parameters(cls).get(key)
    if param is None:
        return ""
    default, note = param.default, str(param.annotation)
    if isinstance(default, bool) or note == "bool":
        return "boolean"
    if isinstance(default, str) or note == "str":
        return "string"
    if note.startswith(("dict", "Mapping")):
        return "table"
    return "number"


_KINDS = {
    "string": ("a string", lambda v: isinstance(v, str)),
    "boolean": ("a boolean (true or false)", lambda v: isinstance(v, bool)),
    "table": ("a table", lambda v: isinstance(v, dict)),
    "number": ("a number or an array of numbers", is_numeric),
}


def _load_toml(source: Path) -> dict[str, Any]:
    """The parsed TOML file; a FIFO, a device or a file over 1 MiB is refused unread."""
    try:
        raw = read_bounded(source, MAX_CONFIG_BYTES, "a TOML configuration")
        return tomllib.loads(raw.decode("utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"{source}: cannot read the config ({one_line(exc)})") from None
    except tomllib.TOMLDecodeError as exc:
        raise FileFormatError(f"{source}: expected TOML ({one_line(exc)})") from None


def read_config(path: str | os.PathLike) -> ExperimentConfig:
    """Read and check an experiment's TOML file (layout in the module docstring).

    Checks the keys, types and files; the factory is imported and the law
    built by :meth:`ExperimentConfig.build_model` and
    :meth:`ExperimentConfig.build_law`.

    Parameters
    ----------
    path : str or os.PathLike
        The TOML file.

    Returns
    -------
    ExperimentConfig

    Raises
    ------
    FileFormatError
        When the file cannot be read (not a regular file, over 1 MiB) or is not TOML.
    ParameterError
        Naming the key, when a key is unknown, missing or of the wrong type.
    """
    source = Path(path).resolve()
    doc = _load_toml(source)
    folder = source.parent
    unknown(doc, _TOP_KEYS, "", source)
    for key in ("dt", "reference", "model", "law"):
        if key not in doc:
            raise ParameterError(f"{source}: {key}: missing (expected keys {', '.join(_TOP_KEYS)})")
    dt = positive(doc["dt"], "dt", source)
    model, law = doc["model"], doc["law"]
    for key, table in (("model", model), ("law", law)):
        if not isinstance(table, dict):
            raise ParameterError(f"{source}: {key}: expected a table [{key}], got {table!r}")
    unknown(model, _MODEL_KEYS, "[model] ", source)
    if "factory" not in model:
        raise ParameterError(f"{source}: [model] factory: missing ('module:function')")
    kwargs = model.get("kwargs", {})
    if not isinstance(kwargs, dict):
        raise ParameterError(f"{source}: [model] kwargs: expected a table, got {kwargs!r}")
    plain(kwargs, "[model] kwargs", source)
    hyper = dict(law)
    name = hyper.pop("name", None)
    if name is None:
        raise ParameterError(f"{source}: [law] name: missing (expected one of {list(LAWS)})")
    if not isinstance(name, str) or name not in LAWS:
        raise ParameterError(f"{source}: [law] name: expected one of {list(LAWS)}, got {name!r}")
    if LAWS[name].bounded:
        _check_bounds(hyper, source)
    for key, value in hyper.items():
        plain(value, f"[law] {key}", source)
        kind = _hyper_kind(name, key)
        if kind:
            expected, test = _KINDS[kind]
            if not test(value):
                raise wrong_type(source, f"[law] {key}", expected, value)
    guard = None if "guard" not in doc else _guard(doc["guard"], source)
    return ExperimentConfig(
        source=source,
        folder=folder,
        dt=dt,
        reference=_path(doc["reference"], "reference", folder, source),
        u0=None if "u0" not in doc else _path(doc["u0"], "u0", folder, source),
        factory=model["factory"],
        kwargs=kwargs,
        law=name,
        hyper=hyper,
        guard=guard,
        limits=_limits(doc.get("limits", {}), source),
        packages=read_packages(doc.get("packages", []), source),
    )


def _check_bounds(hyper: dict[str, Any], source: Path) -> None:
    """Refuse signal constraints and unknown keys of ``[law.bounds]``; the rest of the bounds
    is checked as every caller's is (:func:`~ilc_opt.constraints.bounds.gather_bounds`)."""
    for key in ("constraints", "signals", "signal_bounds"):
        if key in hyper or key in hyper.get("bounds", {}):
            raise ParameterError(
                f"{source}: [law] {key}: signal constraints bound logged plant signals, which "
                f"an experiment's log of the outputs does not carry; use u_min, u_max, du_max, "
                f"y_min, y_max"
            )
    table = hyper.get("bounds")
    if table is not None and not isinstance(table, dict):
        raise wrong_type(source, "[law] bounds", "a table", table)
    unknown(table or {}, _BOUND_TABLE_KEYS, "[law.bounds] ", source)
    try:
        gather_bounds(hyper, where=("[law] ", "[law.bounds] "))
    except ILCError as exc:
        exc.args = (f"{source}: {exc}", *exc.args[1:])
        raise


def _limits(table: Any, source: Path) -> dict[str, float]:
    """The ``[limits]`` table: output name → a positive number (names checked at init)."""
    if not isinstance(table, dict):
        raise ParameterError(f"{source}: limits: expected a table [limits], got {table!r}")
    return {key: positive(value, f"[limits] {key}", source) for key, value in table.items()}


def _guard(table: Any, source: Path) -> dict[str, Any]:
    """The ``[guard]`` table checked by :class:`~ilc_opt.DivergenceGuard`, defaults filled in."""
    if not isinstance(table, dict):
        raise ParameterError(f"{source}: guard: expected a table [guard], got {table!r}")
    unknown(table, _GUARD_KEYS, "[guard] ", source)
    for key in ("factor", "shrink"):
        if key in table and not is_number(table[key]):
            raise wrong_type(source, f"[guard] {key}", "a number", table[key])
    action = table.get("action", DivergenceGuard.action)
    if not isinstance(action, str):
        raise ParameterError(
            f"{source}: [guard] action: expected 'fallback' or 'stop', got {action!r}"
        )
    try:
        guard = DivergenceGuard(**table)
    except ParameterError as exc:
        raise ParameterError(f"{source}: [guard] {one_line(exc)}") from None
    return {"factor": float(guard.factor), "shrink": float(guard.shrink), "action": guard.action}

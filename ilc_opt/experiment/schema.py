"""What the JSON files of an experiment store must hold, checked on every open.

A store's ``state.json`` and ``config.json`` are read back by every ``step``,
``status`` and ``export``; a value of the wrong kind (a string where a number
was written, a missing entry) must be refused with one line naming the file
and the entry, never reach the code as a ``KeyError`` or a ``TypeError``.
:func:`check` walks a document against a small schema:

- a ``dict`` schema is a record: each key's value is checked against its
  schema; a key ending in ``?`` may be missing; other keys are allowed;
- a one-element ``list`` schema is an array whose items all match it;
- :func:`mapping` is an object with free keys whose values all match;
  :func:`nullable` is ``null`` or a match;
- a function ``f(value) -> str | None`` is a leaf: it returns what was
  expected when ``value`` does not match, ``None`` when it does.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from typing import Any

__all__ = ["CONFIG_SCHEMA", "STATE_SCHEMA", "check", "json_kind", "mapping", "nullable"]

Leaf = Callable[[Any], "str | None"]
_HEX = re.compile(r"[0-9a-f]{64}")


def json_kind(value: Any) -> str:
    """The JSON (and TOML) name of ``value``'s type, for messages: ``string``, ``number`` ..."""
    if value is None:
        return "null"
    for kind, name in ((bool, "boolean"), (int, "integer"), (float, "number"), (str, "string")):
        if isinstance(value, kind):
            return name
    return "array" if isinstance(value, list) else "object" if isinstance(value, dict) else "other"


def _leaf(expected: str, test: Callable[[Any], bool]) -> Leaf:
    def leaf(value: Any) -> str | None:
        return None if test(value) else expected

    return leaf


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


COUNT = _leaf("a non-negative integer", lambda v: type(v) is int and v >= 0)
NUMBER = _leaf("a finite number", _is_number)
NUMBER_OR_NULL = _leaf("a finite number or null", lambda v: v is None or _is_number(v))
TEXT = _leaf("a string", lambda v: isinstance(v, str))
NAME = _leaf("a non-empty string", lambda v: isinstance(v, str) and bool(v))
FLAG = _leaf("a boolean", lambda v: isinstance(v, bool))
DIGEST = _leaf(
    "a SHA-256 (64 hex digits)", lambda v: isinstance(v, str) and bool(_HEX.fullmatch(v))
)
ANY = _leaf("anything", lambda v: True)


def mapping(schema: Any) -> dict[str, Any]:
    """The schema of an object with any keys whose values all match ``schema``."""
    return {"*": schema}


def nullable(schema: Any) -> tuple[str, Any]:
    """The schema of ``null`` or a value matching ``schema``."""
    return ("nullable", schema)


def check(value: Any, schema: Any, where: str = "") -> None:
    """Refuse ``value`` unless it matches ``schema`` (see the module docstring).

    Parameters
    ----------
    value : object
        A parsed JSON document or part of one.
    schema : dict, list or callable
        Its schema.
    where : str
        The path of ``value`` in the document, for messages (``logs[2].trial``).

    Raises
    ------
    ValueError
        Naming the entry, what was expected and what was found.
    """
    if isinstance(schema, tuple):
        if value is not None:
            check(value, schema[1], where)
        return
    if callable(schema):
        expected = schema(value)
        if expected is not None:
            shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:39] + "…"
            raise ValueError(f"{where or 'the document'}: expected {expected}, got {shown}")
        return
    if isinstance(schema, list):
        if not isinstance(value, list):
            raise ValueError(f"{where}: expected an array, got {json_kind(value)}")
        for i, item in enumerate(value):
            check(item, schema[0], f"{where}[{i}]")
        return
    if not isinstance(value, dict):
        raise ValueError(f"{where or 'the document'}: expected an object, got {json_kind(value)}")
    if "*" in schema:
        for key, item in value.items():
            check(item, schema["*"], f"{where}[{key!r}]")
        return
    for key, sub in schema.items():
        name = key.rstrip("?")
        if name in value:
            check(value[name], sub, f"{where}.{name}" if where else name)
        elif not key.endswith("?"):
            raise ValueError(f"{f'{where}.{name}' if where else name}: missing")


_LOG = {
    "trial": COUNT,
    "source": TEXT,
    "sha256": DIGEST,
    "data_sha256": DIGEST,
    "error_norm": NUMBER,
    "channel_error_norms": [NUMBER],
    "recorded": TEXT,
    "forced": FLAG,
    "changed_code?": [{"module": NAME, "file": TEXT, "sha256": nullable(DIGEST)}],
}
_UPDATE = {
    "trial": COUNT,
    "step": NUMBER_OR_NULL,
    "predicted_error_norm": NUMBER_OR_NULL,
    "status": TEXT,
    "solve_time": NUMBER_OR_NULL,
    "base_trial?": COUNT,
    "scale?": NUMBER,
    "probes?": COUNT,
}
#: The log of a probe experiment a law asked for (its fields those of a trial's log).
_PROBE = {
    "trial": COUNT,
    "probe": COUNT,
    "source": TEXT,
    "sha256": DIGEST,
    "data_sha256": DIGEST,
    "recorded": TEXT,
    "forced": FLAG,
}
#: The probe experiment the store waits for, and the trial and step scale its update uses.
_PENDING = {"trial": COUNT, "probe": COUNT, "base_trial": COUNT, "scale": NUMBER}
_ERROR = {"trial": COUNT, "type": TEXT, "message": TEXT, "source": TEXT, "log": TEXT}
_EVENT = {
    "trial": COUNT,
    "error_norm": NUMBER,
    "best_trial": COUNT,
    "best_error_norm": NUMBER,
    "factor": NUMBER,
    "action": TEXT,
    "scale": NUMBER,
}

#: ``state.json`` (see :mod:`ilc_opt.experiment.store`).
STATE_SCHEMA = {
    "created": TEXT,
    "trials": COUNT,
    "files": mapping(DIGEST),
    "code": mapping({"file": TEXT, "sha256": DIGEST}),
    "logs": [_LOG],
    "updates": [_UPDATE],
    "errors": [_ERROR],
    "guard?": {"scale": NUMBER, "events": [_EVENT]},
    "stopped?": nullable({"trial": COUNT, "message": TEXT}),
    "probes?": [_PROBE],
    "pending?": nullable(_PENDING),
    # the kept warm-started law: its file, the updates it has made (experiment.law_state)
    "law_state?": {"file": TEXT, "updates": COUNT},
}

#: ``config.json`` (see :mod:`ilc_opt.experiment.setup`).
CONFIG_SCHEMA = {
    "samples": _leaf("a positive integer", lambda v: type(v) is int and v > 0),
    "relative_degree": _leaf(
        "a non-negative integer, or one per output",
        lambda v: (
            COUNT(v) is None
            or (isinstance(v, list) and bool(v) and all(COUNT(r) is None for r in v))
        ),
    ),
    "input_names": [NAME],
    "output_names": [NAME],
    "log_limits": [_leaf("a positive number", lambda v: _is_number(v) and v > 0)],
    "config": {
        "source": TEXT,
        "folder": TEXT,
        "dt": _leaf("a positive number", lambda v: _is_number(v) and v > 0),
        "reference": TEXT,
        "u0": nullable(TEXT),
        "factory": TEXT,
        "kwargs": mapping(ANY),
        "law": TEXT,
        "hyper": mapping(ANY),
        "guard": nullable({"factor": NUMBER, "shrink": NUMBER, "action": TEXT}),
        "limits": mapping(NUMBER),
    },
}

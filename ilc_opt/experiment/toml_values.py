"""Checks of TOML values: taken with the type they are written in, never coerced."""

from __future__ import annotations

import datetime
import math
from pathlib import Path
from typing import Any

from ilc_opt.errors import ParameterError
from ilc_opt.experiment.schema import json_kind

__all__ = ["is_numeric", "plain", "positive", "unknown", "wrong_type"]


def plain(value: Any, key: str, source: Path) -> None:
    """Refuse TOML dates and times (not JSON-serialisable, and no law takes one)."""
    if isinstance(value, datetime.date | datetime.time):
        raise ParameterError(
            f"{source}: {key}: expected a number, string, boolean, array or table, got {value!r}"
        )
    if isinstance(value, dict):
        for k, v in value.items():
            plain(v, f"{key}.{k}", source)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            plain(v, f"{key}[{i}]", source)


def is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def is_numeric(value: Any) -> bool:
    """A TOML number, or an array (of arrays ...) of numbers."""
    if isinstance(value, list):
        return bool(value) and all(is_numeric(v) for v in value)
    return is_number(value)


def wrong_type(source: Path, key: str, expected: str, value: Any) -> ParameterError:
    return ParameterError(
        f"{source}: {key}: expected {expected}, got the {json_kind(value)} {value!r} "
        f"(TOML values are not converted)"
    )


def positive(value: Any, key: str, source: Path) -> float:
    """A TOML number that is positive and finite (an integer or a float, not a string)."""
    if not is_number(value):
        raise wrong_type(source, key, "a positive number", value)
    if not (math.isfinite(value) and value > 0):
        raise ParameterError(f"{source}: {key}: expected a positive finite number, got {value!r}")
    return float(value)


def unknown(table: dict[str, Any], allowed: tuple[str, ...], where: str, source: Path) -> None:
    for key in table:
        if key not in allowed:
            raise ParameterError(
                f"{source}: {where}unknown key {key!r}; expected {', '.join(allowed)}"
            )

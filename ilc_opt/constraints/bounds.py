"""The bounds of a constrained law, one value object validated once.

:class:`Bounds` gathers what the constrained laws
(:class:`~ilc_opt.ConstrainedNormOptimalILC`, :class:`~ilc_opt.ProjectedGradientILC`)
keep the next trial within: input bounds and rates, output bounds and
:class:`~ilc_opt.SignalConstraint` s on logged signals. What can be checked
without the model is checked here, once (types, NaN, negative rates, a lower
bound above its upper bound); the shapes against the model and the trial
length are checked by :class:`~ilc_opt.constraints.rows.PosedBounds` when the law
uses them. :func:`gather_bounds` is the one normalisation of what a caller hands
in as bounds (a law's argument, :func:`~ilc_opt.make_law`'s keywords, an
experiment's ``[law]`` table).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from ilc_opt._checks import short
from ilc_opt.constraints._values import bound_array, check_pair, rate_bound
from ilc_opt.constraints.signal import SignalConstraint
from ilc_opt.errors import ArgumentError, ILCError

__all__ = ["BOUND_KEYS", "Bounds", "gather_bounds"]

#: The numeric fields of :class:`Bounds` (the keywords the constrained laws took before).
BOUND_KEYS = ("u_min", "u_max", "du_max", "y_min", "y_max")


@dataclass(frozen=True, eq=False)
class Bounds:
    """What the next trial of a constrained law must keep within.

    With ``u`` the next input, ``y`` its predicted outputs and ``Δ_t`` the
    difference between consecutive samples::

        u_min ≤ u ≤ u_max,   |Δ_t u| ≤ du_max,   y_min ≤ y ≤ y_max,

    and every :class:`~ilc_opt.SignalConstraint` of ``signal_bounds``. ``None``
    leaves a side unbounded; ``±inf`` entries leave single samples free.

    Parameters
    ----------
    u_min, u_max : float or array_like, optional
        Bounds on the next input: a scalar, one value per input channel or
        ``(m, N)``.
    du_max : float or array_like, optional
        Bound on ``|u(t+1) − u(t)|``, non-negative: a scalar, per channel or
        ``(m, N-1)``.
    y_min, y_max : float or array_like, optional
        Bounds on the predicted outputs, shaped like the input bounds (``p``
        rows).
    signal_bounds : sequence of SignalConstraint
        Bounds and rate limits on other logged signals (e.g. rotor speeds
        through ``u_total``).

    Raises
    ------
    ArgumentError
        When a bound is not numbers (a string, ``True``, a complex value) or
        an entry of ``signal_bounds`` is not a :class:`~ilc_opt.SignalConstraint`.
    BoundsError
        When a bound holds NaN or ``du_max`` a negative value.
    InfeasibleError
        When a lower bound exceeds its upper bound, or a lower bound is
        ``+inf`` or an upper bound ``-inf`` (no input can meet them).
    DimensionError
        When a bound is a ragged sequence or has more than two axes, or a
        pair of bounds has shapes that cannot describe one signal (other
        than equal, or ``(rows,)`` against ``(rows, N)``).

    Examples
    --------
    >>> from ilc_opt import Bounds
    >>> Bounds(u_min=-1.0, u_max=1.0, du_max=0.1)
    Bounds(u_min=-1, u_max=1, du_max=0.1)
    """

    u_min: Any = None
    u_max: Any = None
    du_max: Any = None
    y_min: Any = None
    y_max: Any = None
    signal_bounds: tuple[SignalConstraint, ...] = ()

    def __post_init__(self) -> None:
        for key in BOUND_KEYS:
            value = getattr(self, key)
            if value is not None:
                object.__setattr__(self, key, bound_array(value, key))
        object.__setattr__(self, "signal_bounds", _signal_constraints(self.signal_bounds))
        rate_bound(self.du_max, "du_max")
        for low, high in (("u_min", "u_max"), ("y_min", "y_max")):
            check_pair(getattr(self, low), getattr(self, high), low, high)

    @property
    def empty(self) -> bool:
        """``True`` when nothing is bounded."""
        return all(getattr(self, k) is None for k in BOUND_KEYS) and not self.signal_bounds

    @property
    def bounds_outputs(self) -> bool:
        """``True`` when ``y_min`` or ``y_max`` is given (the law needs ``y``)."""
        return self.y_min is not None or self.y_max is not None

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Bounds):
            return NotImplemented
        same = all(
            (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))
            for a, b in ((getattr(self, k), getattr(other, k)) for k in BOUND_KEYS)
        )
        return same and self.signal_bounds == other.signal_bounds

    __hash__ = None  # type: ignore[assignment]  # equal bounds hold arrays

    def __repr__(self) -> str:
        parts = [
            f"{f.name}={short(getattr(self, f.name))}"
            for f in fields(self)
            if f.name in BOUND_KEYS and getattr(self, f.name) is not None
        ]
        if self.signal_bounds:
            names = ", ".join(c.name for c in self.signal_bounds)
            parts.append(f"signal_bounds=[{names}]")
        return f"Bounds({', '.join(parts)})"


def _signal_constraints(given: Any) -> tuple[SignalConstraint, ...]:
    if isinstance(given, SignalConstraint):
        given = (given,)
    if isinstance(given, str | bytes | Mapping) or not isinstance(given, Iterable):
        raise ArgumentError(
            f"signal_bounds: expected a sequence of SignalConstraint, got {given!r}"
        )
    out = tuple(given)
    for i, c in enumerate(out):
        if not isinstance(c, SignalConstraint):
            raise ArgumentError(f"signal_bounds[{i}]: expected a SignalConstraint, got {c!r}")
    return out


def gather_bounds(
    hyper: dict[str, Any], *, tables: bool = True, where: tuple[str, str] = ("", "")
) -> dict[str, Any]:
    """Hyper-parameters with the bounds gathered into one :class:`Bounds`: the one check of bounds.

    What every entry point does with the bounds it is handed: a constrained
    law with its ``bounds`` argument (``tables=False``: a :class:`Bounds` or
    ``None``), :func:`~ilc_opt.make_law` with its hyper-parameters, and the
    experiment's TOML reader with ``[law]`` (``where`` naming its keys). With
    ``tables``, ``bounds`` may also be a mapping of the fields (a TOML table
    ``[law.bounds]``), and the numeric fields may stand as keys of their own
    (``u_max = 0.8`` in ``[law]``, as experiments were first written); given
    both ways they are refused.

    Parameters
    ----------
    hyper : dict
        Hyper-parameters by name.
    tables : bool
        Accept a mapping for ``bounds`` and the fields as keys of their own.
    where : tuple of str
        Prefixes of the messages naming a key of ``hyper`` and a key of the
        ``bounds`` mapping (e.g. ``("[law] ", "[law.bounds] ")``).

    Returns
    -------
    dict
        ``hyper`` without the fields, with ``bounds`` a :class:`Bounds` when
        it was given (``None`` becomes ``Bounds()``) or any field was.

    Raises
    ------
    ArgumentError
        When a field is given both in ``bounds`` and on its own, ``bounds``
        is neither a :class:`Bounds` nor (with ``tables``) a mapping, the
        mapping holds a key that is no field (the message names it), or a
        field is not numbers; and as :class:`Bounds` for bad values.
    """
    at_key, at_table = where
    hyper = dict(hyper)
    flat = {k: hyper.pop(k) for k in BOUND_KEYS if k in hyper} if tables else {}
    given = hyper.get("bounds")
    if isinstance(given, Bounds) or (given is None and not flat):
        if flat:
            raise ArgumentError(
                f"{at_key}bounds: expected the bounds in bounds=Bounds(...) or as keywords, "
                f"got both (keywords {sorted(flat)})"
            )
        return hyper if "bounds" not in hyper else {**hyper, "bounds": given or Bounds()}
    if not tables or (given is not None and not isinstance(given, Mapping)):
        kinds = "a Bounds, a mapping or None" if tables else "a Bounds or None"
        raise ArgumentError(f"{at_key}bounds: expected {kinds}, got {type(given).__name__}")
    table = dict(given or {})
    twice = sorted(set(table) & set(flat))
    if twice:
        raise ArgumentError(
            f"{at_key}{twice[0]}: expected it in {at_table.strip() or 'bounds'} or on its own, "
            f"got both"
        )
    _named(at_table, table)
    _named(at_key, flat)
    return {**hyper, "bounds": _named(at_key, {**table, **flat})}


def _named(where: str, fields: dict[str, Any]) -> Bounds:
    """``Bounds(**fields)``, an error's message prefixed by ``where``."""
    known = (*BOUND_KEYS, "signal_bounds")
    unknown = sorted(str(k) for k in fields if k not in known)
    if unknown:
        raise ArgumentError(
            f"{where}{unknown[0]}: expected one of the bounds {', '.join(known)}, "
            f"got the unknown key {unknown[0]!r}"
        )
    try:
        return Bounds(**fields)
    except ILCError as exc:
        exc.args = (f"{where}{exc}", *exc.args[1:])
        raise

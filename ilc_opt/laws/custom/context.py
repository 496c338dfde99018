"""What a custom cost is written against: :class:`TrialContext`, the whole next trial as
CasADi expressions, and :func:`convention`, how a user's callback is called.

The callbacks are called in one of two conventions, told apart by
:func:`convention` (the one place that decides): one positional parameter gets
the :class:`TrialContext`; three get ``(e, u, u_prev)`` =
``(ctx.e_next, ctx.u_next, ctx.u_k)``, the original interface.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import casadi as ca

from ilc_opt.errors import ModelError

__all__ = ["TrialContext", "convention"]


@dataclass(frozen=True)
class TrialContext:
    """The whole next trial, as CasADi expressions, each shaped ``(channels, N)``.

    What a one-parameter cost or constraint of :class:`~ilc_opt.CustomCostILC` is given.
    Column ``i`` of an output-side signal is the sample ``y(r + i)`` of the time
    convention (each output at its own delay), column ``i`` of an input the sample ``u(i)``.

    Attributes
    ----------
    u_next : casadi.MX
        The next input ``u_{k+1}`` (the decision variable), ``(m, N)``.
    du : casadi.MX
        ``u_next − u_k``.
    y_next, e_next : casadi.MX
        The law's prediction of the next outputs and error: the last trial's
        measurement plus the model's change, ``y_k + G Δu`` and ``e_k − G Δu``.
    y_model : casadi.MX
        The model's own prediction of the next outputs, from scratch:
        ``G u_next + w`` with ``w`` the law's ``offset`` (the model's response
        to the reference; zero when none was given). It ignores the
        measurement, so on a plant that differs from the model it differs
        from ``y_next`` by the model's error on the whole input, which does
        not shrink as the input converges.
    u_k, y_k, e_k : casadi.MX
        The last trial as measured (parameters of the problem; ``y_k`` is
        needed from :meth:`~ilc_opt.Law.update` only when used).
    signals : dict
        Name to ``casadi.MX``: the predicted logged signals ``s_k + G_s Δu``,
        one per signal model given to the law, on each model's own grid.
    N : int
        Samples per trial.
    dt : float or None
        The model's sample time.
    """

    u_next: ca.MX
    du: ca.MX
    y_next: ca.MX
    e_next: ca.MX
    y_model: ca.MX
    u_k: ca.MX
    y_k: ca.MX
    e_k: ca.MX
    signals: Mapping[str, ca.MX]
    N: int
    dt: float | None


def convention(callback: Callable[..., Any], what: str) -> str:
    """``"context"`` or ``"legacy"``: how ``callback`` is called.

    ``"context"`` when ``callback`` can be called with one positional argument
    and not with three, or with both and it requires exactly one
    (``cost(ctx)``, ``cost(ctx, eps=1e-8)``); ``"legacy"`` otherwise: the
    original ``cost(e, u, u_prev)`` (also ``cost(*args)`` and callables whose
    signature cannot be read, such as some builtins).

    Raises
    ------
    ModelError
        When ``callback`` is not callable, or can be called with neither one
        nor three positional arguments.
    """
    expected = f"{what}(ctx) or {what}(e, u, u_prev)"
    if not callable(callback):
        raise ModelError(f"{what}: expected a callable {expected}, got {type(callback).__name__}")
    try:
        parameters = list(inspect.signature(callback).parameters.values())
    except (TypeError, ValueError):
        return "legacy"
    positional = [p for p in parameters if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    required = sum(p.default is p.empty for p in positional)
    star = any(p.kind == p.VAR_POSITIONAL for p in parameters)
    keyword_only = [p.name for p in parameters if p.kind == p.KEYWORD_ONLY and p.default is p.empty]
    one = required <= 1 and (len(positional) >= 1 or star) and not keyword_only
    three = required <= 3 and (len(positional) >= 3 or star) and not keyword_only
    if one and (not three or required == 1):
        return "context"
    if three:
        return "legacy"
    raise ModelError(
        f"{what}: expected a callable {expected} (one or three positional arguments), got "
        f"one with signature {inspect.signature(callback)}"
    )


def _call(callback: Callable[..., Any], what: str, ctx: TrialContext) -> tuple[Any, str, str]:
    """``callback`` called in its convention: its value, and the names of what it was given
    that depend on the next trial and of what does not (for messages)."""
    legacy = convention(callback, what) == "legacy"
    signature = f"{what}(e, u, u_prev)" if legacy else f"{what}(ctx)"
    try:
        value = callback(ctx.e_next, ctx.u_next, ctx.u_k) if legacy else callback(ctx)
    except Exception as exc:
        hint = ""
        if "truth value" in str(exc):
            hint = "; write lb <= x <= ub as ca.Opti.bounded(lb, x, ub) or two comparisons"
        raise ModelError(f"{signature} raised {type(exc).__name__}: {exc}{hint}") from exc
    if legacy:
        return value, "e or u", "u_prev"
    return (
        value,
        "the next trial (ctx.u_next, ctx.du, ctx.y_next, ...)",
        "the last trial (ctx.u_k, ...)",
    )

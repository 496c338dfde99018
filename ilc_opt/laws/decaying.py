"""A decreasing learning gain on any law: stochastic-approximation ILC, which averages noise out."""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Any

import numpy as np

from ilc_opt._checks import positive_float
from ilc_opt.errors import ArgumentError, ParameterError
from ilc_opt.laws.base import UpdateLaw, UpdateResult
from ilc_opt.laws.wrapper import LawWrapper

__all__ = ["Constant", "DecayingGain", "Harmonic"]

_EXPECTED = (
    "expected '1/k', 'constant', 'a/(k+b)' (e.g. '2/(k+5)'), a Harmonic(a, b), a Constant(γ), "
    "a positive number or a callable k -> γ_k"
)
_NUMBER = r"[0-9]+(?:\.[0-9]*)?(?:[eE][+-]?[0-9]+)?"
#: ``a/k``, ``a/(k)``, ``a/(k+b)`` or ``a/(k-b)``, spaces anywhere.
_HARMONIC = re.compile(rf"({_NUMBER})/(?:k|\(k(?:([+-])({_NUMBER}))?\))")


class Harmonic:
    """The gain schedule ``γ_k = a / (k + b)``, ``k = 1, 2, ...``.

    The schedule of stochastic approximation: ``Σ γ_k = ∞`` (the steps go on
    long enough to reach the optimum) and ``Σ γ_k² < ∞`` (the noise they
    carry sums to a finite variance), the conditions under which Saab's
    stochastic learning control converges in mean square (Saab 2001, IEEE
    TAC 46(6)). ``"1/k"`` is ``Harmonic(1, 0)``.

    Parameters
    ----------
    a : float
        The scale, positive.
    b : float
        The offset, above ``-1`` so that every ``k + b`` is positive; a
        larger ``b`` keeps the gain near ``a / b`` for the first ``b`` trials.
    """

    def __init__(self, a: float = 1.0, b: float = 0.0) -> None:
        self.a = positive_float(a, "a")
        if isinstance(b, bool | str | bytes) or not np.isfinite(_as_float(b, "b")) or b <= -1:
            raise ParameterError(f"b: expected a finite number above -1, got {b!r}")
        self.b = float(b)

    def __call__(self, k: int) -> float:
        """``γ_k = a / (k + b)``."""
        return self.a / (k + self.b)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Harmonic) and (self.a, self.b) == (other.a, other.b)

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"Harmonic(a={self.a:g}, b={self.b:g})"


class Constant:
    """The gain schedule ``γ_k = γ`` for every ``k`` (``"constant"`` is ``Constant(1)``).

    Parameters
    ----------
    gamma : float
        The gain, positive.
    """

    def __init__(self, gamma: float = 1.0) -> None:
        self.gamma = positive_float(gamma, "gamma")

    def __call__(self, k: int) -> float:
        """``γ_k = γ``."""
        return self.gamma

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Constant) and self.gamma == other.gamma

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"Constant(gamma={self.gamma:g})"


def _as_float(value: Any, name: str) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}: expected a finite number above -1, got {value!r}") from None


def _schedule(value: Any) -> Callable[[int], float]:
    """``value`` as a schedule ``k -> γ_k``: a named or parsed one, a number, or a callable."""
    if isinstance(value, str):
        text = re.sub(r"\s+", "", value)
        if text == "constant":
            return Constant(1.0)
        match = _HARMONIC.fullmatch(text)
        if match is None:
            raise ParameterError(f"schedule: {_EXPECTED}; got {value!r}")
        a, sign, b = match.groups()
        offset = 0.0 if b is None else (float(b) if sign == "+" else -float(b))
        try:
            return Harmonic(float(a), offset)
        except ParameterError as err:
            raise ParameterError(f"schedule: in {value!r}, {err}") from None
    if isinstance(value, bool | np.bool_ | bytes):
        raise ArgumentError(f"schedule: {_EXPECTED}; got {value!r}")
    if isinstance(value, int | float | np.integer | np.floating):
        return Constant(positive_float(value, "schedule"))
    if callable(value):
        return value
    raise ArgumentError(f"schedule: {_EXPECTED}; got {value!r}")


class DecayingGain(LawWrapper):
    """``u_{k+1} = u_k + γ_k (L(u_k) − u_k)``: any law with a decreasing learning gain.

    With a constant gain, the measurement noise ``v_k`` in the error
    ``e_k = r − y_k − v_k`` enters every update, so the tracking error stops
    at a floor the noise sets. Scaling the wrapped law's step
    ``Δu_k = L(u_k) − u_k`` by a gain that decreases, ``γ_k → 0`` with
    ``Σ γ_k = ∞`` and ``Σ γ_k² < ∞`` (``"1/k"``, or ``a/(k+b)``), makes the
    input an average of the noisy steps, which converges in mean square to
    the noise-free fixed point of the law: stochastic-approximation ILC
    (Saab 2001, "A discrete-time stochastic learning control algorithm",
    IEEE TAC 46(6); Butcher, Karimi & Longchamp 2008, "A statistical
    analysis of certain iterative learning control algorithms", Int. J.
    Control 81(1)). With ``γ_k = 1/k`` and a law that converges in one trial
    on the noise-free plant (norm-optimal ILC with ``R → 0``), ``u_{k+1}`` is
    the mean of the ``k`` one-step inputs, and its error's mean square falls
    like ``1/k``.

    The price is speed: the deterministic part of the error then contracts by
    ``(1 − γ_k λ)`` per trial for an eigenvalue ``λ`` of the law's step, so
    with ``γ_k = a/(k+b)`` it decays like ``k^{−aλ}``, polynomially, not
    geometrically. For a slowly contracting law (small ``λ``: the gradient
    law on slow modes) pick ``a`` large enough (``aλ ≥ 1``) and an offset
    ``b`` that keeps the first gains near ``a/b ≤ 1``.

    ``k`` counts this wrapper's updates (``γ_1`` for the first); the wrapped
    law is updated with the input actually applied, ``u_k``, each trial, so a
    warm-started law stays consistent with the trials, and this wrapper is
    itself ``warm_started`` (its count is state). For ``0 < γ_k ≤ 1`` the next
    input is a convex combination of ``u_k`` and ``L(u_k)``, so the input
    bounds of a constrained law (and on a linear model its output bounds) still
    hold. The guard's step scale ``s`` of :func:`~ilc_opt.run_trials`
    multiplies on top: ``u_k + s γ_k Δu_k``.

    Each :meth:`~ilc_opt.Law.update`: the inner law's update (given the probes,
    if it runs any), then the scaled step. ``beta`` is ``γ_k β`` for an inner
    law that reports a gain ``β`` (the gain of the step taken), else ``None``;
    no predicted error (the law's model predicted it for the full step).
    ``info`` holds the inner law's info and ``"gamma"`` (``γ_k``), ``"k"``,
    ``"undamped"`` (``L(u_k)``), ``"inner_beta"`` and
    ``"inner_predicted_error_norm"``.

    Parameters
    ----------
    law : UpdateLaw
        The law whose step is scaled.
    schedule : str, float, Harmonic, Constant or callable
        ``γ_k`` as a function of ``k = 1, 2, ...``: ``"1/k"``, ``"constant"``
        (``γ_k = 1``, the wrapped law itself), ``"a/(k+b)"`` with numbers for
        ``a`` and ``b`` (e.g. ``"2/(k+5)"``), a :class:`Harmonic` or
        :class:`Constant`, a positive number (a constant gain), or any
        callable ``k -> γ_k`` (each value must be a positive finite number).

    Raises
    ------
    ParameterError
        When ``schedule`` is a string not of these forms or a number not
        positive; :class:`~ilc_opt.ArgumentError` when it is of another type;
        at an update, when the schedule gives a ``γ_k`` that is not a
        positive finite number.
    """

    def __init__(self, law: UpdateLaw, schedule: Any) -> None:
        super().__init__(law)
        self.schedule = _schedule(schedule)
        self.updates = 0
        self.name = f"{self._inner.name}_decaying"

    warm_started = property(lambda self: True)  # type: ignore[assignment]

    def gamma(self, k: int) -> float:
        """``γ_k``, the gain of update ``k`` (``k = 1`` for the first), checked.

        Parameters
        ----------
        k : int
            The update's number, from 1.
        """
        value = self.schedule(k)
        try:
            gamma = float(value)
        except (TypeError, ValueError):
            gamma = float("nan")
        if isinstance(value, bool | str | bytes) or not np.isfinite(gamma) or gamma <= 0:
            raise ParameterError(
                f"schedule: expected a positive finite gain γ_{k}, got {value!r} from "
                f"{self.schedule!r}"
            )
        return gamma

    def _update(self, u, e, y, signals, probes=None) -> UpdateResult:
        """The inner law's update with the real ``u_k``, then ``u_k + γ_k (L(u_k) − u_k)``."""
        extra = {} if probes is None else {"probes": probes}
        res = self._inner.update(u, e, y=y, signals=signals, **extra)
        k = self.updates + 1
        gamma = self.gamma(k)
        undamped = np.asarray(res.u, dtype=float)
        u_k = np.asarray(u, dtype=float).reshape(undamped.shape)
        info = {
            **res.info,
            "gamma": gamma,
            "k": k,
            "undamped": undamped,
            "inner_beta": res.beta,
            "inner_predicted_error_norm": res.predicted_error_norm,
        }
        self.updates = k
        return UpdateResult(
            u=u_k + gamma * (undamped - u_k),
            beta=None if res.beta is None else gamma * float(res.beta),
            predicted_error_norm=None,  # the model's prediction was for the full step
            status=res.status,
            info=info,
        )

"""Safe learning: the divergence guard of :func:`~ilc_opt.run_trials` and of an experiment.

One decision, :meth:`DivergenceGuard.decide`, serves both: the runner keeps
the error norms of its trials in memory, an experiment
(:class:`~ilc_opt.experiment.Experiment`) reads them from its store, and
both apply the step scale by :func:`scaled_step`, so a run of trials and an
experiment step by step take the same decisions with the same numbers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

from ilc_opt._checks import positive_float
from ilc_opt.errors import ParameterError

__all__ = ["DivergenceGuard", "GuardDecision", "scaled_step"]


@dataclass(frozen=True)
class GuardDecision:
    """What the divergence guard decided after one trial.

    Attributes
    ----------
    trial : int
        The trial just run (1-based).
    error_norm : float
        Its ``‖e‖``.
    best_trial : int or None
        The first earlier trial of the smallest ``‖e‖`` (None after trial 1).
    best_error_norm : float or None
        That trial's ``‖e‖``.
    diverged : bool
        ``‖e‖`` exceeds ``factor`` times the best earlier one.
    stop : bool
        The run ends here (``action="stop"``): no next input.
    base_trial : int
        The trial the next input is computed from: ``trial``, or the best one
        when the guard falls back.
    scale : float
        The step scale of the next update (multiplied by ``shrink`` at a
        fallback).
    message : str or None
        Why the run stopped.
    """

    trial: int
    error_norm: float
    best_trial: int | None
    best_error_norm: float | None
    diverged: bool
    stop: bool
    base_trial: int
    scale: float
    message: str | None = None

    def event(self, guard: DivergenceGuard) -> dict[str, Any]:
        """The record of a divergence (trial, norms, best trial, factor, action, scale).

        Parameters
        ----------
        guard : DivergenceGuard
            The guard that decided.
        """
        return {
            "trial": self.trial,
            "error_norm": self.error_norm,
            "best_trial": self.best_trial,
            "best_error_norm": self.best_error_norm,
            "factor": guard.factor,
            "action": guard.action,
            "scale": self.scale,
        }


@dataclass(frozen=True)
class DivergenceGuard:
    """What to do when a trial's error grows past the best one so far.

    A trial whose error norm exceeds ``factor`` times the smallest norm seen
    so far counts as divergent (model error, saturation, a disturbance the
    law learnt from). With ``action="fallback"`` the next input is computed
    from the best trial instead of the divergent one and every later step is
    scaled by ``shrink`` once more (``u = u_best + s (L(u_best) − u_best)``,
    ``s ← s · shrink``). With ``action="stop"`` the run ends there, and the
    history says why (``metadata["stopped"]``).

    Attributes
    ----------
    factor : float
        Growth over the best error norm that counts as divergence, ``≥ 1``.
    shrink : float
        Factor in ``(0, 1)`` applied to the step at each divergence.
    action : {"fallback", "stop"}
        Fall back to the best input with a smaller step, or stop.
    """

    factor: float = 1.2
    shrink: float = 0.5
    action: Literal["fallback", "stop"] = "fallback"

    def __post_init__(self) -> None:
        if positive_float(self.factor, "factor") < 1:
            raise ParameterError(f"factor: expected at least 1, got {self.factor}")
        if not 0 < positive_float(self.shrink, "shrink") < 1:
            raise ParameterError(f"shrink: expected a number in (0, 1), got {self.shrink}")
        if self.action not in ("fallback", "stop"):
            raise ParameterError(f"action: expected 'fallback' or 'stop', got {self.action!r}")

    def decide(self, error_norms: Sequence[float], scale: float = 1.0) -> GuardDecision:
        """The guard's decision after the last of ``error_norms``.

        The trial diverged when ``‖e_k‖ > factor · min_{j<k} ‖e_j‖`` (the
        first trial of the smallest norm is the best one; a divergent trial
        is never it).

        Parameters
        ----------
        error_norms : sequence of float
            ``‖e‖`` of every trial so far, the trial just run last.
        scale : float
            The step scale so far (1 until the guard first acts).

        Returns
        -------
        GuardDecision
        """
        k = len(error_norms)
        norm = float(error_norms[-1])
        if k == 1:
            return GuardDecision(1, norm, None, None, False, False, 1, scale)
        best = min(range(k - 1), key=lambda j: error_norms[j]) + 1
        best_norm = float(error_norms[best - 1])
        if not norm > self.factor * best_norm:
            return GuardDecision(k, norm, best, best_norm, False, False, k, scale)
        if self.action == "stop":
            why = f"trial {k}: ‖e‖ = {norm:.4g} > {self.factor:g} × best {best_norm:.4g}"
            return GuardDecision(k, norm, best, best_norm, True, True, k, scale, why)
        return GuardDecision(k, norm, best, best_norm, True, False, best, scale * self.shrink)


def scaled_step(u_base: Any, u_law: Any, scale: float) -> Any:
    """The next input ``u_base + s (L(u_base) − u_base)`` with the guard's step scale ``s``.

    Parameters
    ----------
    u_base : ndarray
        The input the law updated.
    u_law : ndarray
        The law's next input ``L(u_base)``.
    scale : float
        ``s``.
    """
    return u_base + scale * (u_law - u_base)

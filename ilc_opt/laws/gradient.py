"""Gradient ILC, paper eq 25: ``u_{k+1} = u_k + β Gᵀ e_k``."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..errors import ParameterError, StepSizeError
from ..lifted import LiftedOperator
from ..linear import LinearModel
from .base import LiftedLaw, UpdateResult, timed

__all__ = ["GradientILC", "checked_gain", "parse_beta"]


def parse_beta(beta: float | None) -> float | None:
    """``None`` or ``beta`` as a finite float (the range is checked per ``N``, later).

    Parameters
    ----------
    beta : float or None
        A learning gain, or ``None`` for the default ``1/σ̄(G)²``.
    """
    if beta is None:
        return None
    try:
        value = float(beta)
    except (TypeError, ValueError):
        raise ParameterError(f"beta: expected a number or None, got {beta!r}") from None
    if not np.isfinite(value):
        raise ParameterError(f"beta: expected a finite number, got {beta}")
    return value


def checked_gain(op: LiftedOperator, beta: float | None, allow_divergent: bool) -> float:
    """``beta``, or ``1/σ̄(G)²`` when it is ``None``, checked against ``(0, 2/σ̄(G)²)``.

    Raises
    ------
    StepSizeError
        When ``beta`` is outside the range and ``allow_divergent`` is false.
    """
    if beta is None:
        return 1.0 / op.norm() ** 2
    bound = 2.0 / op.norm() ** 2
    if not allow_divergent and not 0.0 < beta < bound:
        raise StepSizeError(
            f"beta: expected 0 < beta < 2/σ̄(G)² = {bound:.6g} for N={op.N} "
            f"(monotone convergence), got {beta:.6g}; pass allow_divergent=True "
            f"to run it anyway"
        )
    return beta


class GradientILC(LiftedLaw):
    """Steepest descent on ``½‖e‖²`` (paper eqs 19–25) with a fixed gain ``β``.

    The error evolves as ``e_{k+1} = (I − β G Gᵀ) e_k`` (eq 28), so the error
    norm decreases monotonically for every ``e_0`` **iff**
    ``0 < β < 2 / σ̄(G)²``. (Correction 3 to the paper, which states
    ``2 / σ̄(G)``: the eigenvalues of ``β G Gᵀ`` are ``β σᵢ²``.)

    Parameters
    ----------
    model : LinearModel
        The discrete model the law trusts (ILC signal to outputs).
    beta : float, optional
        Learning gain. Default ``1 / σ̄(G)²``, computed for each trial length.
    allow_divergent : bool
        Accept a ``beta`` outside ``(0, 2/σ̄(G)²)`` instead of raising
        :class:`~ilc_opt.StepSizeError`.

    Notes
    -----
    ``σ̄(G)`` depends on ``N``, so ``beta`` is checked at each update (σ̄ is
    computed once per ``N``); :meth:`step_bound` gives the bound for a trial
    length. Each update costs one
    adjoint and one forward simulation (for the predicted error), O(N).
    """

    name = "gradient"

    def __init__(
        self, model: LinearModel, beta: float | None = None, *, allow_divergent: bool = False
    ) -> None:
        super().__init__(model)
        self.beta = parse_beta(beta)
        self.allow_divergent = bool(allow_divergent)

    def step_bound(self, N: int) -> float:
        """``2 / σ̄(G)²`` for trials of ``N`` samples: the supremum of convergent gains.

        Parameters
        ----------
        N : int
            Samples per trial.

        Returns
        -------
        float
            The bound; ``σ̄(G)`` is computed once per ``N``.
        """
        return 2.0 / self.operator(N).norm() ** 2

    def gain(self, N: int) -> float:
        """The gain used for trials of ``N`` samples.

        Parameters
        ----------
        N : int
            Samples per trial.

        Returns
        -------
        float
            ``beta``, or ``1 / σ̄(G)²`` when ``beta`` is ``None``.

        Raises
        ------
        StepSizeError
            When ``beta`` is outside ``(0, 2/σ̄(G)²)`` for this ``N`` and
            ``allow_divergent`` is false.
        """
        return checked_gain(self.operator(N), self.beta, self.allow_divergent)

    def update(
        self,
        u: Any,
        e: Any,
        y: Any = None,
        signals: dict[str, np.ndarray] | None = None,
    ) -> UpdateResult:
        """``u + β Gᵀ e`` (eq 25), with the predicted ``‖(I − β G Gᵀ) e‖`` (eq 28).

        Parameters
        ----------
        u : array_like, shape (m, N)
            The last trial's input.
        e : array_like, shape (p, N)
            Its tracking error ``reference − y`` on the output samples of the
            time convention (``y(r) ... y(N-1+r)``).
        y : array_like, shape (p, N), optional
            Its measured outputs; ignored (the step depends on ``e`` only).
        signals : dict of str to ndarray, optional
            The plant's logged signals, each ``(k, N)``; ignored.

        Returns
        -------
        UpdateResult
            The next input, the gain ``β`` as ``step`` and the predicted
            error norm.

        Raises
        ------
        StepSizeError
            See :meth:`gain`.
        """
        start = time.perf_counter()
        u, e, op = self._signals(u, e)
        beta = self.gain(op.N)
        direction = op.rmatvec(e)
        predicted = e - beta * op.matvec(direction)
        return UpdateResult(
            u=u + beta * direction,
            step=beta,
            predicted_error_norm=float(np.linalg.norm(predicted)),
            solve_time=timed(start),
        )

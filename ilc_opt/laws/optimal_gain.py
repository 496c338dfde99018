"""Gradient ILC with the trial-wise optimal gain, paper eqs 29–36 (eq 36 corrected)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..linear import LinearModel
from .base import LiftedLaw, UpdateResult, timed

__all__ = ["OptimalGainGradientILC"]


class OptimalGainGradientILC(LiftedLaw):
    """``u_{k+1} = u_k + β_k Gᵀ e_k`` with ``β_k`` minimising eq 31.

    ``J(β) = ‖(I − β G Gᵀ) e_k‖² + w β²`` (eqs 30–31) is a quadratic in
    ``β`` whose minimiser is (eq 34)::

        β_k = ‖Gᵀ e_k‖² / (‖G Gᵀ e_k‖² + w).

    **Correction 2 to the paper**: eq 36 writes the numerator as ``‖e_k‖²``,
    but ``e_kᵀ G Gᵀ e_k = ‖Gᵀ e_k‖²``; eqs 35–36 do not follow from eq 34.
    With the correct gain, eq 44 holds as derived in the paper::

        ‖e_{k+1}‖² − ‖e_k‖² = −β_k² (‖G Gᵀ e_k‖² + 2w) ≤ 0,

    so the error norm of the trusted model decreases monotonically.

    Parameters
    ----------
    model : LinearModel
        The discrete model the law trusts.
    w : float
        Weight on ``β²`` in eq 31, ``w > 0`` (keeps the step bounded as
        ``e_k → 0``).
    """

    name = "optimal_gain"

    def __init__(self, model: LinearModel, w: float) -> None:
        super().__init__(model)
        w = float(w)
        if not (np.isfinite(w) and w > 0):
            raise ParameterError(f"w: expected a positive number, got {w}")
        self.w = w

    def update(
        self,
        u: Any,
        e: Any,
        y: Any = None,
        signals: dict[str, np.ndarray] | None = None,
    ) -> UpdateResult:
        """One step with the gain of eq 34; one adjoint and one forward simulation.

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
            The next input ``u + β_k Gᵀ e``, the gain ``β_k`` as ``step`` and
            the predicted error norm ``‖(I − β_k G Gᵀ) e‖`` (eq 30).
        """
        start = time.perf_counter()
        u, e, op = self._signals(u, e)
        g = op.rmatvec(e)  # Gᵀ e
        Gg = op.matvec(g)  # G Gᵀ e
        beta = float(np.sum(g * g) / (np.sum(Gg * Gg) + self.w))
        predicted = e - beta * Gg  # eq 30
        return UpdateResult(
            u=u + beta * g,
            step=beta,
            predicted_error_norm=float(np.linalg.norm(predicted)),
            solve_time=timed(start),
        )

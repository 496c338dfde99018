"""Gradient ILC with the trial-wise optimal gain, paper eqs 29–36 (eq 36 corrected)."""

from __future__ import annotations

import numpy as np

from ilc_opt._checks import positive_float, safe_norm
from ilc_opt.laws.base import UpdateResult
from ilc_opt.laws.lifted_law import LiftedLaw
from ilc_opt.systems.linear import LinearModel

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

    Each :meth:`~ilc_opt.Law.update`: one step with the gain of eq 34; one adjoint and
    one forward simulation.

    The next input ``u + β_k Gᵀ e``, the gain ``β_k`` as ``step`` and the predicted
    error norm ``‖(I − β_k G Gᵀ) e‖`` (eq 30).

    Parameters
    ----------
    model : LinearModel or control system
        The discrete model the law trusts; a python-control system is
        converted (:class:`~ilc_opt.Law`).
    w : float
        Weight on ``β²`` in eq 31, ``w > 0`` (keeps the step bounded as
        ``e_k → 0``).
    allow_singular : bool
        Accept a model whose outputs cannot be steered independently
        (:func:`~ilc_opt.laws.lifted_law.check_decoupling`), with a warning.

    Notes
    -----
    The gain is evaluated with ``e_k`` scaled by its largest magnitude ``s``,
    ``β_k = ‖Gᵀ ê‖² / (‖G Gᵀ ê‖² + w / s²)`` with ``ê = e_k / s``, so that
    errors up to the largest float give a finite gain instead of ``inf / inf``.
    """

    name = "optimal_gain"

    def __init__(self, model: LinearModel, w: float, *, allow_singular: bool = False) -> None:
        super().__init__(model, allow_singular=allow_singular)
        w = positive_float(w, "w")
        self.w = w

    def _update(self, u, e, y, signals) -> UpdateResult:
        """One step with the gain of eq 34; one adjoint and one forward simulation."""
        op = self.operator(e.shape[1])
        s = float(np.max(np.abs(e)))
        scale = s if s > 0 else 1.0
        g = op.rmatvec(e / scale)  # Gᵀ ê, ê = e / s
        Gg = op.matvec(g)  # G Gᵀ ê
        beta = float(np.sum(g * g) / (np.sum(Gg * Gg) + self.w / scale / scale))
        with np.errstate(over="ignore", invalid="ignore"):  # overflow: refused below
            predicted = e - (beta * scale) * Gg  # eq 30
            u_next = u + (beta * scale) * g
        return UpdateResult(u=u_next, beta=beta, predicted_error_norm=safe_norm(predicted))

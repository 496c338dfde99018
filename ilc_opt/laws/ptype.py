"""P-type (Arimoto) ILC: ``u_{k+1}(t) = u_k(t) + L e_k(t + r)``."""

from __future__ import annotations

from typing import Any

from ilc_opt.laws.filter import FilterILC

__all__ = ["PTypeILC"]


class PTypeILC(FilterILC):
    """The simple model-free law the paper contrasts gradient ILC with.

    ``u_{k+1}(t) = u_k(t) + L e_k(t + r)``: the error is shifted by the
    relative degree ``r`` so that ``u(t)`` is corrected by the first output it
    can move. Errors in ilc-opt already live on the shifted grid
    ``y(r) ... y(N-1+r)`` (see docs/conventions.md), so column ``t`` of ``e`` *is*
    ``e(t + r)`` and the update is ``u + L e`` column by column: the
    :class:`~ilc_opt.FilterILC` with ``L = gain``, ``lead = 0``
    and no ``Q`` (so :meth:`frequency_check` applies; ``update`` computes the
    same ``u + L e`` bit for bit).

    Parameters
    ----------
    gain : float or array_like
        ``L``: a scalar (inputs and outputs paired one to one) or an ``(m, p)``
        matrix. It converges for every ``N`` iff the spectral radius of
        ``I − L h_r`` is below 1 (``h_r = C A^(r-1) B``); monotonically only
        under much stronger conditions (:meth:`frequency_check` gives the
        condition for long trials).
    """

    name = "p_type"

    def __init__(self, gain: Any) -> None:
        super().__init__(gain)
        self.gain = self.L

"""The update-law protocol, its result dataclass, and the shared model-based base.

Every law is a small strategy object: the model it trusts and its
hyper-parameters go into the constructor, and ``update(u, e, y, signals)``
returns an :class:`UpdateResult`. The runner never needs to know which law it
holds.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .._checks import as_signal
from ..errors import DimensionError, ModelError
from ..lifted import LiftedOperator
from ..linear import LinearModel

__all__ = ["LiftedLaw", "UpdateLaw", "UpdateResult"]


@dataclass(frozen=True)
class UpdateResult:
    """The outcome of one trial update.

    Attributes
    ----------
    u : ndarray, shape (m, N)
        The input for the next trial.
    step : float or None
        The learning gain used (``β``), when the law has one.
    predicted_error_norm : float or None
        ``‖e_{k+1}‖`` that the law's model predicts for the next trial.
    status : str
        ``"ok"``, or a solver status for optimisation-based laws.
    solve_time : float
        Wall time of the update, s.
    info : dict
        Further law-specific diagnostics.
    """

    u: np.ndarray
    step: float | None = None
    predicted_error_norm: float | None = None
    status: str = "ok"
    solve_time: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class UpdateLaw(Protocol):
    """What :func:`~ilc_opt.run_trials` needs of an update law."""

    name: str

    def update(
        self,
        u: np.ndarray,
        e: np.ndarray,
        y: np.ndarray | None = None,
        signals: dict[str, np.ndarray] | None = None,
    ) -> UpdateResult:
        """Next input from the last trial's input, error, outputs and logged signals.

        Parameters
        ----------
        u : array_like, shape (m, N)
            The last trial's input.
        e : array_like, shape (p, N)
            Its tracking error ``reference − y`` on the output samples of the
            time convention (``y(r) ... y(N-1+r)``).
        y : array_like, shape (p, N), optional
            Its measured outputs. Used by laws that predict from the
            measurement (the constrained laws, for output bounds); ignored
            by the others.
        signals : dict of str to ndarray, optional
            The plant's logged signals (``TrialData.signals``), each shaped
            ``(k, N)``. Used by the constrained laws for signal constraints;
            ignored by the others.

        Returns
        -------
        UpdateResult
            The next trial's input ``(m, N)`` and the law's diagnostics.
        """
        ...


class LiftedLaw:
    """Base of the laws that act through the lifted operator ``G`` of a model.

    Holds the model, builds one :class:`~ilc_opt.LiftedOperator` per trial
    length (kept for later trials), and checks the shapes of ``u`` and ``e``.
    """

    name = "lifted"

    def __init__(self, model: LinearModel) -> None:
        if not isinstance(model, LinearModel):
            raise ModelError(
                f"{type(self).__name__}: expected a LinearModel, got {type(model).__name__}"
            )
        model._require_discrete(type(self).__name__)
        self.model = model
        self._operators: dict[int, LiftedOperator] = {}

    def operator(self, N: int) -> LiftedOperator:
        """The lifted operator of the law's model over ``N`` samples (built on first use).

        Parameters
        ----------
        N : int
            Samples per trial (the number of columns of ``u`` and ``e``).

        Returns
        -------
        LiftedOperator
            ``G`` over ``N`` samples, kept for later calls with the same ``N``.
        """
        if N not in self._operators:
            self._operators[N] = LiftedOperator(self.model, N)
        return self._operators[N]

    def _signals(self, u: Any, e: Any) -> tuple[np.ndarray, np.ndarray, LiftedOperator]:
        e = np.asarray(e, dtype=float)
        if e.ndim != 2:
            raise DimensionError(f"e: expected shape (p, N), got {e.shape}")
        N = e.shape[1]
        e = as_signal(e, self.model.n_outputs, N, "e")
        u = as_signal(u, self.model.n_inputs, N, "u")
        return u, e, self.operator(N)


def timed(start: float) -> float:
    """Seconds since ``start`` (a ``time.perf_counter()`` value)."""
    return time.perf_counter() - start

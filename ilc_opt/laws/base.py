"""The update-law protocol, its result dataclass, and the shared model-based base.

Every law is a small strategy object: the model it trusts and its
hyper-parameters go into the constructor, and ``update(u, e, y, signals)``
returns an :class:`UpdateResult`. The runner never needs to know which law it
holds.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .._checks import as_signal, real_array
from .._ltv import shifted_output
from ..errors import DimensionError, ILCWarning, ModelError, NonFiniteError
from ..lifted import LiftedOperator
from ..linear import RELATIVE_DEGREE_TOL, LinearModel, require_model

__all__ = ["LiftedLaw", "UpdateLaw", "UpdateResult", "check_decoupling", "finite_result"]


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


def check_decoupling(model: LinearModel, who: str, allow_singular: bool) -> None:
    """Refuse a model whose outputs cannot be steered independently at their own delays.

    The decoupling matrix ``D̃`` (row ``i``: row ``i`` of the Markov parameter
    ``h_(r_i)`` at output ``i``'s delay; per sample for a time-varying model)
    is the block diagonal of the lifted ``G``. With at most as many outputs as
    inputs, a rank below ``p`` means a combination ``zᵀ y`` of outputs
    (``zᵀ D̃ = 0``) that no input moves at its first sample: ``G`` is singular
    and that part of the error never decreases. The rank is taken on ``D̃``
    with unit rows (so output units do not matter), singular values at most
    ``1e-8`` of the largest counting as zero. With more outputs than inputs
    not every output can be tracked anyway and nothing is checked.

    Raises
    ------
    ModelError
        Naming the outputs involved, unless ``allow_singular`` is true (then
        an :class:`~ilc_opt.ILCWarning` is issued instead).
    """
    p, m = model.n_outputs, model.n_inputs
    if p > m:
        return
    if model.is_time_varying:
        samples = model.horizon - max(model.relative_degrees)
        if samples < 1:
            return  # no trial fits the model; the operator says so when one is run
        Dt = shifted_output(model, samples)[1]
    else:
        Dt = shifted_output(model)[1][None]
    rows = np.linalg.norm(Dt, axis=2, keepdims=True)
    U, s, _ = np.linalg.svd(Dt / np.where(rows > 0, rows, 1.0))
    worst = int(np.argmin(s[:, -1] / np.maximum(s[:, 0], np.finfo(float).tiny)))
    null = s[worst] <= RELATIVE_DEGREE_TOL * s[worst, 0]
    if not null.any():
        return
    z = U[worst][:, : len(s[worst])][:, null]  # left null vectors, (p, k)
    zero = [i for i in range(p) if rows[worst, i, 0] == 0]
    tied = [i for i in range(p) if np.abs(z[i]).max() > 1e-6 and i not in zero]
    label = lambda i: f"{model.output_names[i]} (output {i}, r={model.relative_degrees[i]})"  # noqa: E731
    parts = []
    if zero:
        parts.append(
            f"{', '.join(map(label, zero))}: no input moves it at its relative degree "
            f"(a zero row of the Markov parameter there)"
        )
    if tied:
        parts.append(
            f"{', '.join(map(label, tied))}: the rows of their Markov parameters at their "
            f"relative degrees are linearly dependent"
        )
    where = f" at sample {worst}" if model.is_time_varying else ""
    message = (
        f"{who}: not every output can be steered independently{where}: {'; '.join(parts)} "
        f"(decoupling matrix of rank {int((~null).sum())} < {p} outputs), so the lifted G "
        f"is singular and part of the error can never decrease. Check the relative "
        f"degrees (LinearModel(..., relative_degree=...)) or pass allow_singular=True"
    )
    if not allow_singular:
        raise ModelError(message)
    warnings.warn(message.replace(" or pass allow_singular=True", ""), ILCWarning, stacklevel=4)


def finite_result(result: UpdateResult, law: Any) -> UpdateResult:
    """``result``, after checking that the next input and the diagnostics are finite.

    Raises
    ------
    NonFiniteError
        Naming the law, when the next input holds NaN or inf (the caller,
        e.g. :func:`~ilc_opt.run_trials`, adds the trial).
    """
    name = f"{type(law).__name__} ({getattr(law, 'name', '?')})"
    u = real_array(result.u, f"{name}: the next input")
    bad = ~np.isfinite(u)
    if bad.any():
        where = tuple(int(i) for i in np.argwhere(bad)[0])
        raise NonFiniteError(
            f"{name}: expected a finite next input, got {u[where]} at index {where} "
            f"({int(bad.sum())} of {u.size} values); the error it was given may be too "
            f"large for the model (largest |e| overflows the arithmetic) or hold NaN"
        )
    for key in ("step", "predicted_error_norm"):
        value = getattr(result, key)
        if value is not None and not np.isfinite(value):
            raise NonFiniteError(f"{name}: expected a finite {key}, got {value}")
    return result


class LiftedLaw:
    """Base of the laws that act through the lifted operator ``G`` of a model.

    Holds the model, builds one :class:`~ilc_opt.LiftedOperator` per trial
    length (kept for later trials), and checks the shapes of ``u`` and ``e``.
    At construction the model's decoupling matrix is checked
    (:func:`check_decoupling`).

    Parameters
    ----------
    model : LinearModel
        The discrete model the law trusts.
    allow_singular : bool
        Accept a model whose outputs cannot be steered independently (a
        rank-deficient decoupling matrix) with a warning, instead of raising
        :class:`~ilc_opt.ModelError`.
    """

    name = "lifted"

    def __init__(self, model: LinearModel, *, allow_singular: bool = False) -> None:
        self.model = require_model(model, type(self).__name__)
        self.allow_singular = bool(allow_singular)
        check_decoupling(self.model, type(self).__name__, self.allow_singular)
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
        e = real_array(e, "e")
        if e.ndim != 2:
            raise DimensionError(f"e: expected shape (p, N), got {e.shape}")
        N = e.shape[1]
        e = as_signal(e, self.model.n_outputs, N, "e")
        u = as_signal(u, self.model.n_inputs, N, "u")
        return u, e, self.operator(N)


def timed(start: float) -> float:
    """Seconds since ``start`` (a ``time.perf_counter()`` value)."""
    return time.perf_counter() - start

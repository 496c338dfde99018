"""Discrete LTI filters for the filter-based laws: conversion, time-domain use, frequency response.

A filter is a discrete, time-invariant :class:`~ilc_opt.LinearModel`
(python-control's ``StateSpace`` and ``TransferFunction`` are converted).
It acts on a whole recorded signal *from rest*: ``y(t) = Σ_{k ≤ t} h_k v(t − k)``
with the Markov parameters ``h_0 = D, h_k = C A^(k-1) B`` (its own relative
degree plays no part: the time grid is the signal's).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ilc_opt.errors import ModelError
from ilc_opt.systems.linear import LinearModel

__all__ = [
    "FrequencyCheck",
    "as_filter",
    "filter_response",
    "grid_response",
    "run_filter",
    "unit_circle_poles",
]


def as_filter(value: Any, what: str) -> LinearModel:
    """``value`` as a discrete LTI :class:`~ilc_opt.LinearModel`.

    Parameters
    ----------
    value : LinearModel or object
        The filter: a ``LinearModel``, or python-control's ``StateSpace`` or
        ``TransferFunction`` (python-control, optional, is imported only to
        convert a ``TransferFunction``).
    what : str
        Its name, for messages.

    Raises
    ------
    ModelError
        When ``value`` is not one of these, is continuous, or is time-varying.
    """
    if isinstance(value, LinearModel):
        model = value
    elif all(hasattr(value, k) for k in ("A", "B", "C", "D")):
        model = LinearModel.from_statespace(value)
    elif hasattr(value, "num") and hasattr(value, "den"):
        import control  # only for a python-control TransferFunction

        model = LinearModel.from_statespace(control.ss(value))
    else:
        raise ModelError(
            f"{what}: expected a scalar, a gain matrix or a discrete LTI filter (LinearModel, "
            f"control.StateSpace or control.TransferFunction), got {type(value).__name__}"
        )
    if model.dt is None:
        raise ModelError(f"{what}: expected a discrete filter (a sample time dt), got continuous")
    if model.is_time_varying:
        raise ModelError(f"{what}: expected a time-invariant filter, got a time-varying model")
    return model


def transposed(model: LinearModel) -> LinearModel:
    """The system ``(Aᵀ, Cᵀ, Bᵀ, Dᵀ)``, whose Markov parameters are ``h_kᵀ``."""
    return LinearModel(model.A.T, model.C.T, model.B.T, model.D.T, model.dt)


def run_filter(model: LinearModel, v: np.ndarray) -> np.ndarray:
    """``y(t) = Σ_{k ≤ t} h_k v(t − k)``: the filter's response from rest, ``(outputs, N)``."""
    return model.simulate(v)[1]


def filter_response(model: LinearModel, omega: np.ndarray, radius: Any = 1.0) -> np.ndarray:
    """``H(z) = C (z I − A)⁻¹ B + D`` at ``z = radius e^{jω}`` (rad/sample), ``(n, p, m)``."""
    z = np.asarray(radius) * np.exp(1j * np.asarray(omega, dtype=float))
    n = model.n_states
    B = np.broadcast_to(model.B, (len(z), *model.B.shape))
    X = np.linalg.solve(z[:, None, None] * np.eye(n) - model.A[None], B)
    return np.einsum("pn,knm->kpm", model.C, X) + model.D[None]


def unit_circle_poles(model: LinearModel, omega: np.ndarray) -> np.ndarray:
    """Where ``e^{jω}`` is a pole of ``model`` (to rounding), ``(n,)`` of bool."""
    z = np.exp(1j * np.asarray(omega, dtype=float))
    M = z[:, None, None] * np.eye(model.n_states) - model.A[None]
    smallest = np.linalg.svd(M, compute_uv=False)[:, -1]
    return smallest <= 1e-10 * max(1.0, float(np.linalg.norm(model.A, 2)))


def grid_response(model: LinearModel, omega: np.ndarray, radius: Any = 1.0) -> np.ndarray:
    """The model's frequency response on the ILC time grid, ``(n, p, m)``.

    The errors of ilc-opt are recorded on ``y_i(r_i) ... y_i(N-1+r_i)``
    (docs/conventions.md), so the ``G`` an update law sees is row ``i`` of the
    transfer function times ``z^(r_i)``: ``Σ_k g_k z^(-k)`` with the blocks
    ``g_k`` of the lifted ``G`` (paper eq 20).
    """
    z = np.asarray(radius) * np.exp(1j * np.asarray(omega, dtype=float))
    shift = z[:, None] ** np.asarray(model.relative_degrees)[None, :]
    return filter_response(model, omega, radius) * shift[:, :, None]


@dataclass(frozen=True)
class FrequencyCheck:
    """The classic frequency-domain convergence check of a filter-based law.

    Attributes
    ----------
    omega : ndarray, shape (n,)
        Normalised frequencies ``ω`` in rad/sample, ``0 ... π``.
    frequencies : ndarray, shape (n,)
        The same in Hz, ``ω / (2π dt)``.
    magnitude : ndarray, shape (n,)
        ``|Q(e^{jω}) (1 − e^{jω·lead} L(e^{jω}) G(e^{jω}))|``; for several
        inputs, the largest singular value of that ``(m, m)`` matrix.
    max : float
        The largest magnitude: below 1, the law converges for long trials
        (and monotonically in the limit of long trials); above 1, some
        frequency grows from trial to trial.
    """

    omega: np.ndarray
    frequencies: np.ndarray
    magnitude: np.ndarray
    max: float

    @property
    def converges(self) -> bool:
        """``max < 1``."""
        return bool(self.max < 1.0)

    def plot(self, ax: Any = None) -> Any:
        """Draw the magnitude against frequency with the line at 1; returns the ``Axes``.

        Parameters
        ----------
        ax : matplotlib.axes.Axes, optional
        """
        import matplotlib.pyplot as plt

        if ax is None:
            _, ax = plt.subplots(figsize=(6, 3.5))
        f = self.frequencies
        ax.semilogx(f[1:], self.magnitude[1:], label="|Q(1 − z^lead L G)|")
        ax.axhline(1.0, color="k", linestyle="--", linewidth=1, label="1 (convergence limit)")
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel("magnitude")
        ax.set_title(f"frequency check: max {self.max:.3g}")
        ax.legend(loc="best")
        return ax

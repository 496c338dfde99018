"""Model-free gradient ILC: ``u_{k+1} = u_k + β Gᵀ e_k`` with ``Gᵀ e_k`` measured by probes.

For a lifted ``G`` that is lower-triangular Toeplitz (a time-invariant plant
on the ILC time grid), ``Gᵀ = T G T`` with ``T`` the time reversal, so one
extra experiment measures ``Gᵀ e``: run ``u_k + α T e``, subtract the trial's
own output, reverse time, divide by ``α`` (the model-free gradient ILC that
IterativeLearningControl2.jl also ships). A time-varying plant's ``G`` is not
Toeplitz and the identity fails: the law warns when the plant says so.
"""

from __future__ import annotations

import warnings
from collections.abc import Generator, Sequence
from typing import Any

import numpy as np

from ilc_opt._checks import as_signal, check_finite, positive_float, positive_int, safe_norm
from ilc_opt.errors import DimensionError, ILCWarning, ParameterError
from ilc_opt.laws.base import Law, UpdateResult
from ilc_opt.laws.gradient import parse_beta

__all__ = ["ModelFreeGradientILC"]

#: What the law asks for and is given back: a probe input ``(m, N)``, its outputs ``(p, N)``.
Plan = Generator[np.ndarray, np.ndarray, tuple[np.ndarray, float | None]]


class ModelFreeGradientILC(Law):
    """Gradient ILC (paper eq 25) without a model: ``Gᵀ e_k`` measured on the plant.

    **The probes.** Column ``t`` of the error is ``e(t + r)`` (the ILC time
    grid, docs/conventions.md) and a trial's outputs are reported on the
    same grid, so on that grid every block ``G_il`` (input ``l`` to output
    ``i``) of the lifted ``G`` is a lower-triangular Toeplitz ``N × N``
    matrix, whatever the relative degrees, and ``G_ilᵀ = T G_il T``. Probe
    ``(i, l)`` runs ``u_k`` plus ``α T e_i`` on input ``l``; its output ``i``
    minus the trial's, reversed and divided by ``α``, is exactly
    ``G_ilᵀ e_i`` on a linear time-invariant plant (the free response and every
    trial-invariant part cancel in the difference). ``(Gᵀ e)_l = Σ_i G_ilᵀ e_i``
    then takes **one probe per output channel and input channel**, ``m p``
    in all (1 for SISO; one per output channel for a single input): a probe's
    output ``i`` is the sum of the responses to all inputs, so two inputs
    excited at once could not be told apart without deconvolution.

    **The step size.** A given ``beta`` is used as is (no model, so no
    check of ``0 < β < 2/σ̄(G)²``). With ``beta=None`` it is ``1/σ̂²`` with
    ``σ̂²`` estimated after the first trial by ``power_iterations`` steps of
    power iteration on ``GᵀG``, started from the measured ``Gᵀ e``: each
    step measures ``G w`` (one probe, ``u_k + s w``) and, but for the last,
    ``Gᵀ (G w)`` (``m p`` probes); ``σ̂² = max ‖G w‖² / ‖w‖²`` (Rayleigh
    quotients, never above ``σ̄²``). That costs ``power_iterations +
    (power_iterations − 1) m p`` extra experiments, once. ``β = 1/σ̂²`` is
    at least ``1/σ̄²`` and converges monotonically while ``σ̂² > σ̄²/2``.

    Each :meth:`~ilc_opt.Law.update`: ``u + β Gᵀ e`` with ``Gᵀ e`` from the probes'
    outputs (``signals`` ignored).

    ``probes`` are the outputs of the experiments :meth:`probe` asked for, in order;
    ``step`` is ``β``, and ``info`` holds the number of probes (``"probes"``) and the
    estimate ``σ̂²`` (``"sigma2_estimate"``) once ``β`` was estimated. A missing ``y``
    and fewer or more probe outputs than the law asked for are a ``ParameterError``, a
    probe output that is not ``(p, N)`` a ``DimensionError``.

    Parameters
    ----------
    beta : float or None
        The learning gain, positive; ``None`` (the default) to estimate ``1/σ̂²``.
    probe_scale : float
        ``α``: the probe adds ``α T e_i`` (power-iteration probes are scaled
        to the same norm ``α ‖e‖``). On a linear plant any value gives the
        same result; on a nonlinear one, small enough to stay in the linear
        range, large enough to rise above the noise.
    power_iterations : int
        Steps of power iteration when ``beta`` is ``None``.

    Notes
    -----
    Exact on linear time-invariant plants (equal to
    :class:`~ilc_opt.GradientILC` on the plant's true model, to rounding). On
    a nonlinear plant the probe measures the linearisation along the trial,
    to first order in ``α`` — and that linearisation is time-varying, so the
    measured direction is an approximation of ``Gᵀ e`` whose quality depends
    on how much the dynamics change along the trial.

    **Time-varying plants.** The probe relies on ``G_il = T G_ilᵀ T``, which
    holds for a Toeplitz ``G`` only: on a time-varying linear plant (per-sample
    ``A_t, B_t, C_t, D_t``) it measures ``T G T e``, the gradient of the
    time-reversed plant, not ``Gᵀ e``, and the update is no steepest descent
    (a random LTV plant gives a measured ``Gᵀ e`` tens of percent off). The true
    ``Gᵀ e`` would need the adjoint system run backwards in time, an experiment
    no plant can do. :meth:`check_plant` therefore warns (:class:`~ilc_opt.ILCWarning`)
    before the first trial when the plant reports ``time_varying``; use a
    model-based law with the time-varying model there (:class:`~ilc_opt.GradientILC`,
    :class:`~ilc_opt.NormOptimalILC`).
    """

    name = "model_free_gradient"
    warm_started = True  # it keeps the σ̂² measured after the first trial
    needs_y = True  # the probes are compared with the trial's outputs
    needs_probes = True  # the runner and ``ilc-opt step`` run what :meth:`probe` asks for

    def __init__(
        self, beta: float | None = None, *, probe_scale: float = 1.0, power_iterations: int = 10
    ) -> None:
        self.beta = parse_beta(beta)
        if self.beta is not None and self.beta <= 0:
            raise ParameterError(f"beta: expected a positive learning gain, got {self.beta:g}")
        self.probe_scale = positive_float(probe_scale, "probe_scale")
        self.power_iterations = positive_int(power_iterations, "power_iterations")
        self._sigma2: dict[int, float] = {}

    def _repr_note(self) -> str:
        return "; β = 1/σ̂² (power iteration)" if self.beta is None else ""

    def check_plant(self, plant: Any) -> None:
        """Warn when the plant is time-varying: the probes measure ``Gᵀ e`` of LTI plants only.

        :func:`~ilc_opt.run_trials` calls it before the first trial; an
        :class:`~ilc_opt.ILCWarning` when ``plant.time_varying`` (see the Notes
        of the class), nothing otherwise.

        Parameters
        ----------
        plant : Plant
            The plant the law will learn on.
        """
        if plant.time_varying:
            warnings.warn(
                f"{self.name}: the plant {type(plant).__name__} is time-varying, but the probes "
                f"measure Gᵀe through Gᵀ = T G T (T the time reversal), which holds for "
                f"time-invariant plants only: the measured direction is not the gradient and "
                f"convergence is not guaranteed; use GradientILC or NormOptimalILC with the "
                f"time-varying model",
                ILCWarning,
                stacklevel=3,
            )

    def probe_count(self, m: int, p: int, *, first: bool = False) -> int:
        """Probes of one update: ``m p``, plus the power iteration's after the first trial.

        Parameters
        ----------
        m, p : int
            The plant's inputs and outputs.
        first : bool
            The first update (where ``beta=None`` adds the power iteration).
        """
        extra = self.power_iterations * (1 + m * p) - m * p
        return m * p + (extra if first and self.beta is None else 0)

    # -- the experiments ----------------------------------------------------------
    def _plan(self, u: np.ndarray, e: np.ndarray, y: np.ndarray) -> Plan:
        scale = self.probe_scale * safe_norm(e)
        if scale == 0:  # nothing to learn: no probe
            return np.zeros_like(u), None
        gradient = yield from self._adjoint(u, y, e, self.probe_scale)
        sigma2 = None
        if self.beta is None and e.shape[1] not in self._sigma2:
            w = gradient
            for j in range(self.power_iterations):
                norm = safe_norm(w)
                if norm == 0:
                    break
                y_probe = yield u + (scale / norm) * w
                Gw = (y_probe - y) * (norm / scale)
                sigma2 = max(sigma2 or 0.0, float(safe_norm(Gw) ** 2 / norm**2))
                if j < self.power_iterations - 1 and safe_norm(Gw) > 0:
                    w = yield from self._adjoint(u, y, Gw, scale / safe_norm(Gw))
        return gradient, sigma2

    @staticmethod
    def _adjoint(u: np.ndarray, y: np.ndarray, w: np.ndarray, alpha: float) -> Plan:
        """``Gᵀ w`` from ``m p`` probes ``u + α T w_i`` on input ``l``."""
        (m, N), p = u.shape, w.shape[0]
        out = np.zeros((m, N))
        for i in range(p):
            for lane in range(m):
                probe = u.copy()
                probe[lane] += alpha * w[i, ::-1]
                y_probe = yield probe
                out[lane] += (y_probe[i] - y[i])[::-1] / alpha
        return out

    def _replay(
        self, u: np.ndarray, e: np.ndarray, y: np.ndarray, outputs: Sequence[Any]
    ) -> tuple[np.ndarray | None, tuple[np.ndarray, float | None] | None]:
        plan, used = self._plan(u, e, y), 0
        try:
            request = next(plan)
            while used < len(outputs):
                out = as_signal(outputs[used], e.shape[0], e.shape[1], f"probe {used + 1} outputs")
                used += 1
                request = plan.send(out)
        except StopIteration as stop:
            if used < len(outputs):
                raise ParameterError(
                    f"{self.name}: expected {used} probe experiments for this update, got "
                    f"{len(outputs)}"
                ) from None
            return None, stop.value
        return request, None

    def _measured(self, y: np.ndarray | None) -> np.ndarray:
        if y is None:
            raise ParameterError(
                f"{self.name}: expected the trial's measured outputs y (the probes are "
                f"compared with them), got None"
            )
        return y

    def probe(self, u: Any, e: Any, y: Any, outputs: Sequence[Any] = ()) -> np.ndarray | None:
        """The next probe experiment's input, or ``None`` when the update can be computed.

        Parameters
        ----------
        u : array_like, shape (m, N)
            The trial's input.
        e : array_like, shape (p, N)
            Its error on the ILC time grid.
        y : array_like, shape (p, N)
            Its measured outputs.
        outputs : sequence of array_like, each (p, N)
            The outputs of the probes run so far for this update, in order.

        Returns
        -------
        ndarray (m, N) or None
        """
        u, e, y, _ = self._validated(u, e, y, None)
        return self._replay(u, e, self._measured(y), list(outputs))[0]

    def _update(self, u, e, y, signals, probes=()) -> UpdateResult:
        """``u + β Gᵀ e`` with ``Gᵀ e`` from the probes' outputs (``signals`` ignored)."""
        y = self._measured(y)
        probes = list(probes)
        pending, done = self._replay(u, e, y, probes)
        if pending is not None:
            raise ParameterError(
                f"{self.name}: expected more probe experiments than the {len(probes)} given "
                f"(ask law.probe(u, e, y, outputs) for the next one)"
            )
        gradient, sigma2 = done
        N = e.shape[1]
        if sigma2 is not None:
            self._sigma2[N] = sigma2
        beta = self.beta
        if beta is None:
            beta = 1.0 / self._sigma2[N] if N in self._sigma2 else 0.0
        check_finite(gradient, "the measured gradient")
        if gradient.shape != u.shape:  # pragma: no cover - built with u's shape
            raise DimensionError(f"gradient: expected shape {u.shape}, got {gradient.shape}")
        info: dict[str, Any] = {"probes": len(probes)}
        if N in self._sigma2:
            info["sigma2_estimate"] = self._sigma2[N]
        return UpdateResult(u=u + beta * gradient, beta=beta, info=info)

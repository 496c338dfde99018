"""A simulated plant that is not the same twice: random initial states and measurement noise."""

from __future__ import annotations

from typing import Any

import numpy as np

from ilc_opt.errors import ParameterError
from ilc_opt.plants.base import SimulatedPlant, TrialData

__all__ = ["PerturbedPlant"]


class PerturbedPlant:
    """A :class:`~ilc_opt.SimulatedPlant` with random initial states and measurement noise.

    Each trial starts from ``x0_mean + x0_std * w`` (``w`` standard normal) and
    reports ``y + noise_std * v`` (``v`` standard normal); the clean outputs are
    logged as ``signals["y_true"]``. The random numbers come from one generator
    seeded with ``seed``, drawn in trial order.

    Parameters
    ----------
    base : SimulatedPlant
        The plant variant.
    x0_mean, x0_std : array_like, optional
        Mean and standard deviation of the initial state (length ``n_states``);
        default the base plant's ``x0`` and zeros.
    noise_std : float
        Measurement noise standard deviation.
    seed : int or numpy.random.SeedSequence
        Seed of the generator.
    """

    def __init__(
        self,
        base: SimulatedPlant,
        *,
        x0_mean: Any = None,
        x0_std: Any = None,
        noise_std: float = 0.0,
        seed: int | np.random.SeedSequence = 0,
    ) -> None:
        n = base.model.n_states
        self.base = base
        self.x0_mean = base.x0.copy() if x0_mean is None else np.asarray(x0_mean, dtype=float)
        self.x0_std = np.zeros(n) if x0_std is None else np.asarray(x0_std, dtype=float)
        for name, v in (("x0_mean", self.x0_mean), ("x0_std", self.x0_std)):
            if v.shape != (n,) or not np.all(np.isfinite(v)):
                raise ParameterError(f"{name}: expected {n} finite numbers, got {v!r}")
        if np.any(self.x0_std < 0):
            raise ParameterError(f"x0_std: expected non-negative values, got {self.x0_std}")
        if not (np.isfinite(noise_std) and noise_std >= 0):
            raise ParameterError(f"noise_std: expected a non-negative number, got {noise_std!r}")
        self.noise_std = float(noise_std)
        self.rng = np.random.default_rng(seed)
        self.n_inputs, self.n_outputs = base.n_inputs, base.n_outputs
        self.relative_degree, self.dt = base.relative_degree, base.dt
        self.input_names, self.output_names = base.input_names, base.output_names

    def run(self, u: Any) -> TrialData:
        """Run one trial of the base plant from a drawn initial state, with noise.

        Parameters
        ----------
        u : array_like, shape (m, N)
            The ILC signal.

        Returns
        -------
        TrialData
            The noisy outputs and the base plant's signals plus ``y_true`` and
            ``x0`` (the trial's initial state, shape ``(n_states, 1)``).
        """
        x0 = self.x0_mean + self.x0_std * self.rng.standard_normal(self.x0_mean.size)
        data = self.base.run(u, x0=x0)
        noise = self.noise_std * self.rng.standard_normal(data.y.shape)
        signals = {**data.signals, "y_true": data.y, "x0": x0[:, None]}
        return TrialData(y=data.y + noise, signals=signals)

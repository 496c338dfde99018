"""A plant that is not the same twice: random initial states and measurement noise."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ilc_opt._checks import real_array
from ilc_opt.errors import ArgumentError, ParameterError
from ilc_opt.plants.base import Plant, TrialData
from ilc_opt.plants.linear import LinearPlant
from ilc_opt.plants.simulated import SimulatedPlant

if TYPE_CHECKING:  # pragma: no cover
    from ilc_opt.systems.linear import LinearModel

__all__ = ["PerturbedPlant"]


class PerturbedPlant(Plant):
    """A :class:`~ilc_opt.SimulatedPlant` or :class:`~ilc_opt.LinearPlant` with random
    initial states and measurement noise.

    Each trial starts from ``x0_mean + x0_std * w`` (``w`` standard normal) and
    reports ``y + noise_std * v`` (``v`` standard normal); the clean outputs are
    logged as ``signals["y_true"]``. The random numbers come from one generator
    seeded with ``seed``, drawn in trial order.

    Every trait of the base plant is its own (sizes, relative degree, ``dt``,
    names, ``supports_probes``, ``time_varying``, :meth:`linear_model`), and
    ``signal_names`` are the base plant's followed by ``y_true`` and ``x0``.
    It does not linearise along a trial (``can_linearise`` is false): the
    base plant's linearisation would start from its own ``x0``, not from the
    trial's drawn one.

    Parameters
    ----------
    base : SimulatedPlant or LinearPlant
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
        base: SimulatedPlant | LinearPlant,
        *,
        x0_mean: Any = None,
        x0_std: Any = None,
        noise_std: float = 0.0,
        seed: int | np.random.SeedSequence = 0,
    ) -> None:
        if not isinstance(base, SimulatedPlant | LinearPlant):
            raise ArgumentError(
                f"base: expected a SimulatedPlant or a LinearPlant, got {type(base).__name__}"
            )
        n = base.model.n_states
        self.base = base
        self.x0_mean = base.x0.copy() if x0_mean is None else real_array(x0_mean, "x0_mean")
        self.x0_std = np.zeros(n) if x0_std is None else real_array(x0_std, "x0_std")
        for name, v in (("x0_mean", self.x0_mean), ("x0_std", self.x0_std)):
            if v.shape != (n,) or not np.all(np.isfinite(v)):
                raise ParameterError(f"{name}: expected {n} finite numbers, got {v!r}")
        if np.any(self.x0_std < 0):
            raise ParameterError(f"x0_std: expected non-negative values, got {self.x0_std}")
        noise = real_array(noise_std, "noise_std")
        if noise.ndim or not (np.isfinite(noise) and noise >= 0):
            raise ParameterError(f"noise_std: expected a non-negative number, got {noise_std!r}")
        self.noise_std = float(noise)
        if isinstance(seed, bool) or not isinstance(
            seed, int | np.integer | np.random.SeedSequence
        ):
            raise ArgumentError(
                f"seed: expected a non-negative integer or a SeedSequence, got {seed!r}"
            )
        if not isinstance(seed, np.random.SeedSequence) and seed < 0:
            raise ParameterError(f"seed: expected a non-negative integer, got {seed}")
        self.rng = np.random.default_rng(seed)

    n_inputs = property(lambda self: self.base.n_inputs)  # type: ignore[assignment]
    n_outputs = property(lambda self: self.base.n_outputs)  # type: ignore[assignment]
    relative_degree = property(lambda self: self.base.relative_degree)  # type: ignore[assignment]
    dt = property(lambda self: self.base.dt)  # type: ignore[assignment]
    input_names = property(lambda self: self.base.input_names)  # type: ignore[assignment]
    output_names = property(lambda self: self.base.output_names)  # type: ignore[assignment]
    supports_probes = property(lambda self: self.base.supports_probes)  # type: ignore[assignment]
    time_varying = property(lambda self: self.base.time_varying)  # type: ignore[assignment]

    @property
    def signal_names(self) -> tuple[str, ...] | None:  # type: ignore[override]
        """The base plant's logged signals, then ``y_true`` and ``x0`` (see :meth:`run`)."""
        names = self.base.signal_names
        return None if names is None else (*names, "y_true", "x0")

    def linear_model(self, output: str = "y") -> LinearModel | None:
        """The base plant's :meth:`~ilc_opt.Plant.linear_model`.

        Parameters
        ----------
        output : str
            As the base plant's.
        """
        return self.base.linear_model(output)

    def run(self, u: Any) -> TrialData:
        """Run one trial of the base plant from a drawn initial state, with noise.

        Parameters
        ----------
        u : array_like, shape (m, N)
            The ILC signal.

        Returns
        -------
        TrialData
            The noisy outputs and the base plant's signals plus ``y_true`` (the
            clean outputs) and ``x0``: the trial's initial state, shaped
            ``(n_states, N)`` as every logged signal is, each column the same.
        """
        x0 = self.x0_mean + self.x0_std * self.rng.standard_normal(self.x0_mean.size)
        data = self.base.run(u, x0=x0)
        noise = self.noise_std * self.rng.standard_normal(data.y.shape)
        x0_log = np.repeat(x0[:, None], data.y.shape[1], axis=1)
        signals = {**data.signals, "y_true": data.y, "x0": x0_log}
        return TrialData(y=data.y + noise, signals=signals)

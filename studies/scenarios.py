"""The robustness study's scenarios: Hummingbird benches that are not the one the laws model.

Every scenario builds a variant of the paper's bench
(:func:`ilc_opt.studies.hummingbird_setup.bench`,
PID per axis, rotors clipped, sine reference of Trajectory I) while the laws keep
trusting the nominal closed loop linearised at hover. The PID keeps its nominal
gains in every scenario (it is the bench's fixed controller). Scenarios and their
documented sizes (:class:`Perturbations`):

``nominal``
    The paper's bench itself; its PID error is that of the paper study.
``noise``
    White measurement noise (``noise_std`` rad, seeded) on the outputs the ILC
    sees. The PID closes on the clean angles (an on-board estimator's loop), so
    the noise reaches only the learning.
``offset``
    A trial-invariant torque offset (``offset`` N·m, a mis-balanced rig) added
    to the body torques, not through the rotors.
``trial_torque``
    A torque disturbance, constant within a trial and drawn afresh each trial
    (``trial_torque_std`` N·m per axis, seeded); added like ``offset``.
``reset``
    Initial-condition reset errors: each trial starts from a random state
    (``reset_angle_std`` rad, ``reset_rate_std`` rad/s, seeded).
``mismatch_10``, ``mismatch_50``
    Inertias ``Ixx, Iyy, Izz`` scaled by ``1 − s`` and rotor constants (thrust
    and drag coefficients) by ``1 + s``, ``s`` = 0.1 and 0.5: the plant answers
    a torque command ``(1 + s)/(1 − s)`` times harder than the model says (1.22
    and 3 times). The rotor commands are still computed with the nominal
    constants (the firmware's mixer), the torques produced with the true ones.
``lag``
    A first-order actuator lag ``τ̇_applied = (τ_rotors − τ_applied)/T`` with
    ``T = lag`` s (rotor spin-up), after the rotor clip and not in the law's
    model. It is implemented as three extra states of a CasADi model built from
    the attitude model's right-hand side, so it delays the PID's torque as much
    as the learned feedforward, as a real rotor lag does (a lag on the ILC
    signal alone would leave the PID loop untouched and the PID-alone error
    unchanged).

The disturbances enter as constant states of the augmented model (``ḋ = 0``,
body torque ``τ + d``, :func:`~ilc_opt.models.hummingbird.attitude_model`)
whose initial value the plant wrapper (:class:`~ilc_opt.plants.perturbed.PerturbedPlant`)
sets per trial, so a trial-varying draw needs no recompilation.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ilc_opt import ParameterError, PerturbedPlant, SimulatedPlant
from ilc_opt.models.hummingbird import HummingbirdParams, attitude_model, rotor_actuator

from .hummingbird_setup import PaperSetup, bench

__all__ = ["SCENARIOS", "Perturbations", "build_scenario", "plant_variant"]


@dataclass(frozen=True)
class Perturbations:
    """The documented sizes of the scenarios (see the module docstring) and the Q-filter cutoff.

    Attributes
    ----------
    noise_std : float
        Measurement noise standard deviation, rad.
    offset : tuple of float
        Trial-invariant torque offset on roll, pitch, yaw, N·m.
    trial_torque_std : float
        Standard deviation of the per-trial torque disturbance, N·m.
    reset_angle_std, reset_rate_std : float
        Standard deviations of the initial angles (rad) and rates (rad/s).
    mismatch : tuple of float
        The mismatch sizes ``s`` of the ``mismatch_*`` scenarios.
    lag : float
        Actuator time constant, s.
    cutoff : float
        Q-filter cutoff, Hz.
    """

    noise_std: float = 0.005
    offset: tuple[float, float, float] = (0.01, -0.01, 0.005)
    trial_torque_std: float = 0.01
    reset_angle_std: float = 0.02
    reset_rate_std: float = 0.02
    mismatch: tuple[float, float] = (0.1, 0.5)
    lag: float = 0.1
    cutoff: float = 2.0


def _scaled(params: HummingbirdParams, s: float) -> HummingbirdParams:
    return replace(
        params,
        Ixx=params.Ixx * (1 - s),
        Iyy=params.Iyy * (1 - s),
        Izz=params.Izz * (1 - s),
        thrust_coeff=params.thrust_coeff * (1 + s),
        drag_coeff=params.drag_coeff * (1 + s),
    )


def plant_variant(setup: PaperSetup, reference: np.ndarray, true: HummingbirdParams, **kw):
    """A bench with the plant ``true`` (and ``lag``, ``disturbance`` of
    :func:`~ilc_opt.models.hummingbird.attitude_model`), the nominal PID and mixer."""
    nominal = HummingbirdParams()
    return SimulatedPlant(
        attitude_model(true, **kw),
        setup.pid(nominal),
        reference,
        actuator=rotor_actuator(nominal, clip=True, true=true),
    )


def _disturbed(setup, reference, mean, std, seed) -> PerturbedPlant:
    base = plant_variant(setup, reference, HummingbirdParams(), disturbance=True)
    return PerturbedPlant(
        base, x0_mean=np.r_[np.zeros(6), mean], x0_std=np.r_[np.zeros(6), std], seed=seed
    )


def build_scenario(
    name: str,
    setup: PaperSetup,
    reference: np.ndarray,
    seed: int | np.random.SeedSequence = 0,
    sizes: Perturbations | None = None,
):
    """The plant of scenario ``name`` (a key of :data:`SCENARIOS`).

    Parameters
    ----------
    name : str
        The scenario.
    setup : PaperSetup
        The bench's documented choices.
    reference : ndarray, shape (3, N)
        The PID setpoint.
    seed : int or numpy.random.SeedSequence
        Seed of the scenario's random numbers.
    sizes : Perturbations, optional
        The perturbation sizes; default :class:`Perturbations()`.

    Returns
    -------
    Plant
        A :class:`~ilc_opt.SimulatedPlant` or :class:`~ilc_opt.plants.perturbed.PerturbedPlant`.

    Raises
    ------
    ParameterError
        When ``name`` is not a scenario.
    """
    P = Perturbations() if sizes is None else sizes
    nominal = HummingbirdParams()
    zero3 = np.zeros(3)
    builders: dict[str, Callable[[], Any]] = {
        "nominal": lambda: bench(setup, reference),
        "noise": lambda: PerturbedPlant(bench(setup, reference), noise_std=P.noise_std, seed=seed),
        "offset": lambda: _disturbed(setup, reference, np.asarray(P.offset), zero3, seed),
        "trial_torque": lambda: _disturbed(
            setup, reference, zero3, np.full(3, P.trial_torque_std), seed
        ),
        "reset": lambda: PerturbedPlant(
            bench(setup, reference),
            x0_std=np.r_[np.full(3, P.reset_angle_std), np.full(3, P.reset_rate_std)],
            seed=seed,
        ),
        "mismatch_10": lambda: plant_variant(setup, reference, _scaled(nominal, P.mismatch[0])),
        "mismatch_50": lambda: plant_variant(setup, reference, _scaled(nominal, P.mismatch[1])),
        "lag": lambda: plant_variant(setup, reference, nominal, lag=P.lag),
    }
    if name not in builders:
        raise ParameterError(f"scenario: expected one of {list(SCENARIOS)}, got {name!r}")
    return builders[name]()


#: Every scenario, in table order, with a one-line description.
SCENARIOS = {
    "nominal": "the paper's bench",
    "noise": "white measurement noise on the ILC's outputs",
    "offset": "trial-invariant torque offset (mis-balanced rig)",
    "trial_torque": "random torque offset, drawn per trial",
    "reset": "random initial state per trial",
    "mismatch_10": "inertias -10 %, rotor constants +10 %",
    "mismatch_50": "inertias -50 %, rotor constants +50 %",
    "lag": "first-order actuator lag not in the model",
}

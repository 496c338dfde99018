"""The Hummingbird bench of the paper study and the laws compared on it.

Shared by every study of the bench (``ilc-opt paper``, ``compare``,
``rotor-limits``, ``robustness``, ...); what they measure on it and print is
in :mod:`ilc_opt.studies.report`.

Bench of Section IV: ``dt = 0.02 s``, 8 s trials (``N = 400``). Trajectory I
is a sinusoid and Trajectory II a step, both on roll and pitch with yaw held
at zero. The nonlinear Hummingbird model (``ilc_opt.models.hummingbird``)
runs under a PID per axis with the rotor speeds clipped to their limits; the
laws trust the closed loop linearised at hover.

The paper gives neither its PID gains nor its reference amplitudes, so the
values in :class:`PaperSetup` are our documented choices (not tuned to make
ILC look good):

- PID per axis by pole placement on the double integrator ``I φ̈ = τ``:
  ``kp = I ωn²``, ``kd = 2 ζ ωn I``, ``ki = kp ωn / 10`` with ``ωn = 5 rad/s``,
  ``ζ = 0.7``, derivative filter ``tf = 2 dt``;
- sinusoid: 10° amplitude at 0.25 Hz (two periods per trial);
- step: 0 → 10° at ``t = 1 s``;
- gradient ILC with the default ``β = 1/σ̄(G)²``; optimal-gain ILC with
  ``w = 1e-6``; norm-optimal (and its constrained and custom variants) with
  ``Q = 100``, ``R = 1e-4`` (rad and N·m); P-type with half the deadbeat gain
  on the first Markov parameter, ``L = 0.5 h₁⁻¹``; filter-based ILC with
  ``L = 0.5 G⁻¹`` (:func:`~ilc_opt.model_inverse`) and a 5 Hz
  zero-phase Butterworth ``Q``; PD-type with P-type's ``kp``, ``kd = kp dt``
  and the same ``Q``; model-free gradient ILC with ``α = 0.1`` and ``β``
  from 5 steps of power iteration on probes after trial 1;
- the constrained laws bound the commanded rotor speeds to the Hummingbird's
  limits (no margin unless ``rotor_margin`` says so) and their slew to
  ``rotor_slew = 150`` rad/s per 0.02 s sample (a motor that goes from
  hover to full speed in about 0.06 s; not a measured AscTec figure, a study
  parameter), and predict the next trial with the nonlinear bench model
  (:class:`~ilc_opt.NonlinearPrediction`, ``nonlinear_prediction``); the
  model is the simulated bench itself, as it would be a model of the rig on a
  real bench. The constrained norm-optimal law also weights the change of
  the squared rotor speeds between samples (``rotor_smoothness = 1e-13`` per
  ((rad/s)²)², :func:`~ilc_opt.models.hummingbird.rotor_smoothness`): without
  it the optimum keeps the slew limit but zig-zags at it (the yaw torque, that
  moves the rotors most and the yaw least, alternates from sample to sample);
  ``ilc-opt rotor-limits --smoothness 0`` prints the direction reversals of
  the commanded rotor speeds and the error without it. The weight is on the
  next input itself, not on its change, so it also biases where learning
  converges: on the sinusoid, where no limit binds, the constrained law ends
  above unconstrained norm-optimal ILC (both rows of ``ilc-opt paper``).

Trial 1 runs with zero ILC input, so it *is* the PID baseline.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ilc_opt import (
    Bounds,
    ButterworthQ,
    History,
    LinearModel,
    NonlinearPrediction,
    ParameterError,
    SignalConstraint,
    SimulatedPlant,
    make_law,
    model_inverse,
    run_trials,
)
from ilc_opt.laws import LAWS
from ilc_opt.laws.registry import example_hyper
from ilc_opt.models.hummingbird import (
    HummingbirdParams,
    attitude_model,
    rotor_actuator,
    rotor_smoothness,
    rotor_speed_limits,
)
from ilc_opt.systems.feedback import PID


@dataclass(frozen=True)
class PaperSetup:
    """The documented choices of the bench studies (see the module docstring)."""

    dt: float = 0.02
    duration: float = 8.0
    amplitude_deg: float = 10.0
    frequency: float = 0.25
    step_time: float = 1.0
    omega_n: float = 5.0
    zeta: float = 0.7
    ki_ratio: float = 0.1
    w: float = 1e-6
    Q: float = 100.0
    R: float = 1e-4
    p_type_fraction: float = 0.5
    filter_gain: float = 0.5
    q_cutoff: float = 5.0
    probe_scale: float = 0.1
    power_iterations: int = 5
    rotor_margin: float = 0.0
    rotor_slew: float | None = 150.0
    rotor_smoothness: float = 1e-13
    nonlinear_prediction: bool = True

    @property
    def N(self) -> int:
        """Samples per trial."""
        return round(self.duration / self.dt)

    def time(self) -> np.ndarray:
        """Times of the output samples ``y(1) ... y(N)``."""
        return self.dt * np.arange(1, self.N + 1)

    def references(self) -> dict[str, np.ndarray]:
        """Trajectory I (``"sine"``) and II (``"step"``), each ``(3, N)`` in rad."""
        t, a = self.time(), np.deg2rad(self.amplitude_deg)
        sine = a * np.sin(2 * np.pi * self.frequency * t)
        step = a * (t >= self.step_time)
        zero = np.zeros_like(t)
        return {"sine": np.vstack([sine, sine, zero]), "step": np.vstack([step, step, zero])}

    def pid(self, params: HummingbirdParams) -> PID:
        """The PID of every axis, by pole placement on ``I φ̈ = τ``."""
        inertia = np.array([params.Ixx, params.Iyy, params.Izz])
        kp = inertia * self.omega_n**2
        return PID(
            kp=kp,
            ki=kp * self.omega_n * self.ki_ratio,
            kd=2 * self.zeta * self.omega_n * inertia,
            dt=self.dt,
        )

    def hyper(self, name: str, plant: SimulatedPlant) -> dict[str, Any]:
        """The hyper-parameters of the law ``name`` on ``plant``, for :func:`~ilc_opt.make_law`.

        The rotor-speed limits are posed on the plant's total-torque model and
        the nonlinear prediction (``nonlinear_prediction``) simulates the bench
        without clipping; see :meth:`hyper_for`.
        """
        rotors = rotor_speed_limits(
            plant.linear_model(output="u_total"), margin=self.rotor_margin, slew=self.rotor_slew
        )
        prediction = None
        if self.nonlinear_prediction:
            prediction = NonlinearPrediction(bench(self, plant.reference, clip=False))
        return self.hyper_for(name, plant.linear_model(), rotors, prediction)

    def hyper_for(
        self,
        name: str,
        model: LinearModel,
        rotors: SignalConstraint,
        prediction: NonlinearPrediction | None = None,
    ) -> dict[str, Any]:
        """The hyper-parameters of the law ``name`` (a key of :data:`~ilc_opt.laws.LAWS`).

        A law of the registry without settings of this study (a new one) gets
        the registry's example (:func:`~ilc_opt.laws.registry.example_hyper`).

        Parameters
        ----------
        name : str
            The law.
        model : LinearModel
            The hover model the law trusts (P-type's gain is taken from it).
        rotors : SignalConstraint
            The rotor-speed limits of the constrained laws.
        prediction : NonlinearPrediction, optional
            The constrained laws' prediction of the next trial.
        """
        if name not in LAWS:
            raise ParameterError(f"law: expected one of {list(LAWS)}, got {name!r}")
        extra = {} if prediction is None else {"prediction": prediction}
        bounds = Bounds(signal_bounds=(rotors,))
        if name == "optimal_gain":
            return {"w": self.w}
        if name in ("p_type", "pd_type"):
            gain = self.p_type_fraction * np.linalg.inv(model.markov_parameters(2)[1])
            if name == "p_type":
                return {"gain": gain}
            # the MathWorks block's law: kp as P-type's, kd = kp·dt, filter's Q
            Q = ButterworthQ(self.q_cutoff, self.dt)
            return {"kp": gain, "kd": self.dt * gain, "Q": Q, "dt": self.dt}
        if name == "filter":  # L = filter_gain · G⁻¹ of the model, Q a zero-phase Butterworth
            L = model_inverse(model, self.filter_gain)
            return {"L": L, "Q": ButterworthQ(self.q_cutoff, self.dt)}
        if name == "model_free_gradient":
            return {"probe_scale": self.probe_scale, "power_iterations": self.power_iterations}
        if name == "norm_optimal":
            return {"Q": self.Q, "R": self.R}
        if name == "constrained_norm_optimal":
            if self.rotor_smoothness:
                extra["smoothness"] = rotor_smoothness(self.rotor_smoothness)
            return {"Q": self.Q, "R": self.R, "bounds": bounds, **extra}
        if name == "projected_gradient":
            return {"bounds": bounds, **extra}
        if name == "custom":
            from .smooth_cost import custom_cost

            return {"cost": custom_cost(self)}
        # gradient: the default gain; a law without settings here: the registry's example
        return example_hyper(name, model)

    def law(self, name: str, plant: SimulatedPlant) -> Any:
        """``make_law(name, plant.linear_model(), **self.hyper(name, plant))``."""
        return make_law(name, plant.linear_model(), **self.hyper(name, plant))


def bench(setup: PaperSetup, reference: np.ndarray, *, clip: bool = True) -> SimulatedPlant:
    """The simulated bench: nonlinear model, PID, rotor limits clipped, ILC as feedforward.

    ``clip=False`` gives the same bench with rotors that follow any command:
    the model the constrained laws predict with. Where the commands stay
    within the limits (what those laws aim at) its trials are the bench's;
    outside, its linearisation still says how the command moves the rotors,
    where a clipped rotor's would say "not at all" and mislead the next
    sequential QP.
    """
    params = HummingbirdParams()
    return SimulatedPlant(
        attitude_model(params),
        setup.pid(params),
        reference,
        actuator=rotor_actuator(params, clip=clip),
    )


@dataclass
class StudyResult:
    """Histories of the PID baseline and of every law, per trajectory."""

    setup: PaperSetup
    pid: dict[str, History]
    laws: dict[str, dict[str, History]]


class _NoLearning:
    """The PID baseline: a 'law' that is never asked to update (one trial)."""

    name = "pid"

    def update(self, u, e, y=None, signals=None):  # pragma: no cover - never called
        raise RuntimeError("the PID baseline runs a single trial")


def pid_alone(plant, reference: np.ndarray) -> History:
    """The PID baseline: one trial of ``plant`` with zero ILC input, as a History (law ``pid``).

    Parameters
    ----------
    plant : Plant
        The bench (or a variant of it).
    reference : ndarray, shape (3, N)
        The reference the error is taken against.
    """
    return run_trials(plant, _NoLearning(), reference, 1)


def run_laws(
    laws: Sequence[str],
    trials: int,
    setup: PaperSetup | None = None,
    trajectories: Sequence[str] = ("sine", "step"),
    progress: bool = False,
) -> StudyResult:
    """Run the PID alone and each law for ``trials`` trials on each trajectory
    (``progress``: a bar per run on stderr, see :func:`~ilc_opt.run_trials`)."""
    setup = PaperSetup() if setup is None else setup
    refs = setup.references()
    unknown = [t for t in trajectories if t not in refs]
    if unknown:
        raise ParameterError(f"trajectory: expected one of {sorted(refs)}, got {unknown}")
    pid, out = {}, {}
    for traj in trajectories:
        plant = bench(setup, refs[traj])
        pid[traj] = pid_alone(plant, refs[traj])
        out[traj] = {
            name: run_trials(plant, setup.law(name, plant), refs[traj], trials, progress=progress)
            for name in laws
        }
    return StudyResult(setup=setup, pid=pid, laws=out)


#: The laws that bound the rotor speeds.
CONSTRAINED_LAWS = tuple(name for name, cls in LAWS.items() if cls.bounded)

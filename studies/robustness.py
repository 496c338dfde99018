"""``ilc-opt robustness``: the laws on a Hummingbird bench that is not the one they model.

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
body torque ``τ + d``) whose initial value the plant wrapper
(:class:`PerturbedPlant`) sets per trial, so a trial-varying draw needs no
recompilation.

For each scenario and law (default ``gradient`` and ``norm_optimal``) the study
runs four variants: the law as is, Q-filtered (:class:`~ilc_opt.laws.QFiltered`,
zero-phase Butterworth low-pass of order 2, cutoff ``2 Hz``: eight times the
reference's 0.25 Hz, well below the 25 Hz Nyquist frequency), with the
:class:`~ilc_opt.DivergenceGuard` (its defaults), and both. It reports the
measured error per trial, the final error against the PID alone, whether the
error fell monotonically, the guard's interventions and the roughness of the
final input (``‖Δu‖₂`` along time).

A Monte-Carlo sweep (:func:`run_sweep`) draws the five uncertain parameters
(inertias, rotor constants) uniformly in ``[1 − spread, 1 + spread]`` times
nominal and runs the PID and each law on each draw, through any
:class:`concurrent.futures.Executor` (see :mod:`ilc_opt.studies.montecarlo`,
including a Dask cluster through ``client.get_executor()``). Each draw is seeded
from the base seed and its index, so results do not depend on the executor.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ilc_opt import DivergenceGuard, History, Model, ParameterError, SimulatedPlant, run_trials
from ilc_opt.cli import Command
from ilc_opt.laws import QFiltered
from ilc_opt.models.hummingbird import (
    HummingbirdParams,
    attitude_model,
    mixer_matrix,
    rotor_actuator,
)
from ilc_opt.plant import TrialData

from .hummingbird_setup import LAW_NAMES, PaperSetup, _NoLearning, bench, make_law, write_results
from .montecarlo import map_seeded

__all__ = [
    "COMMAND",
    "SCENARIOS",
    "VARIANTS",
    "Perturbations",
    "PerturbedPlant",
    "bench_model",
    "build_scenario",
    "roughness",
    "run_study",
    "run_sweep",
    "table",
]

#: The variants of each law: (Q filter, guard).
VARIANTS = {
    "plain": (False, False),
    "q": (True, False),
    "guard": (False, True),
    "q_guard": (True, True),
}

DEFAULT_LAWS = ("gradient", "norm_optimal")


@dataclass(frozen=True)
class Perturbations:
    """The documented sizes of the scenarios (see the module docstring).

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


def bench_model(
    params: HummingbirdParams | None = None, *, lag: float | None = None, disturbance: bool = False
) -> Model:
    """The attitude model, optionally with an actuator lag and constant disturbance states.

    States: the six of :func:`~ilc_opt.models.hummingbird.attitude_model`, then
    (with ``lag``) the applied torques ``τa`` with ``τ̇a = (u − τa)/lag``, then
    (with ``disturbance``) torques ``d`` with ``ḋ = 0``. The body sees
    ``τa + d`` (or ``u + d``). Outputs: the three angles.

    Parameters
    ----------
    params : HummingbirdParams, optional
        The physical constants of the plant; default nominal.
    lag : float, optional
        Actuator time constant, s (positive); none by default.
    disturbance : bool
        Add the three disturbance states.

    Returns
    -------
    Model
        The augmented model.

    Raises
    ------
    ParameterError
        When ``lag`` is not a positive number.
    """
    base = attitude_model(params)
    if lag is not None and not (np.isfinite(lag) and lag > 0):
        raise ParameterError(f"lag: expected a positive number, got {lag!r}")
    x = ca.SX.sym("x", 6)
    u = ca.vertcat(*(ca.SX.sym(n) for n in ("tau_phi", "tau_theta", "tau_psi")))
    states, names, extra_rhs = [x], ["phi", "theta", "psi", "p", "q", "r"], []
    torque = u
    if lag is not None:
        ta = ca.SX.sym("tau_applied", 3)
        states.append(ta)
        names += ["tau_applied_phi", "tau_applied_theta", "tau_applied_psi"]
        extra_rhs.append((u - ta) / lag)
        torque = ta
    if disturbance:
        d = ca.SX.sym("d", 3)
        states.append(d)
        names += ["d_phi", "d_theta", "d_psi"]
        extra_rhs.append(ca.SX.zeros(3))
        torque = torque + d
    X = ca.vertcat(*states)
    rhs = ca.vertcat(base._f(x, torque, ca.DM(base.parameter_values)), *extra_rhs)
    return Model(
        X, u, rhs, x[:3], state_names=names, output_names=base.output_names, name="bench-variant"
    )


def mismatched_actuator(nominal: HummingbirdParams, true: HummingbirdParams) -> ca.Function:
    """Rotors commanded with the nominal constants, producing torques with the true ones.

    Parameters
    ----------
    nominal : HummingbirdParams
        The constants the mixer (and the rotor limits) use.
    true : HummingbirdParams
        The constants of the real rotors.

    Returns
    -------
    casadi.Function
        ``u_command (3) -> (u_applied (3), rotor_speeds (4))`` as
        :func:`~ilc_opt.models.hummingbird.rotor_actuator`.
    """
    u = ca.SX.sym("u_command", 3)
    _, speeds = rotor_actuator(nominal, clip=True)(u)
    applied = ca.mtimes(ca.DM(mixer_matrix(true)[1:]), speeds**2)
    return ca.Function(
        "rotors", [u], [applied, speeds], ["u_command"], ["u_applied", "rotor_speeds"]
    )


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
        u : array_like, shape (3, N)
            The ILC signal.

        Returns
        -------
        TrialData
            The noisy outputs and the base plant's signals plus ``y_true`` and
            ``x0`` (the trial's initial state, shape ``(n_states, 1)``).
        """
        x0 = self.x0_mean + self.x0_std * self.rng.standard_normal(self.x0_mean.size)
        saved = self.base.x0
        self.base.x0 = x0
        try:
            data = self.base.run(u)
        finally:
            self.base.x0 = saved
        noise = self.noise_std * self.rng.standard_normal(data.y.shape)
        signals = {**data.signals, "y_true": data.y, "x0": x0[:, None]}
        return TrialData(y=data.y + noise, signals=signals)


def _scaled(params: HummingbirdParams, s: float) -> HummingbirdParams:
    return replace(
        params,
        Ixx=params.Ixx * (1 - s),
        Iyy=params.Iyy * (1 - s),
        Izz=params.Izz * (1 - s),
        thrust_coeff=params.thrust_coeff * (1 + s),
        drag_coeff=params.drag_coeff * (1 + s),
    )


def _variant(setup: PaperSetup, reference: np.ndarray, true: HummingbirdParams, **kw):
    """A bench with the plant ``true``, the nominal PID and mixer (model: :func:`bench_model`)."""
    nominal = HummingbirdParams()
    return SimulatedPlant(
        bench_model(true, **kw),
        setup.pid(nominal),
        reference,
        actuator=mismatched_actuator(nominal, true),
    )


def _disturbed(setup, reference, mean, std, seed) -> PerturbedPlant:
    base = _variant(setup, reference, HummingbirdParams(), disturbance=True)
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
        A :class:`~ilc_opt.SimulatedPlant` or :class:`PerturbedPlant`.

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
        "mismatch_10": lambda: _variant(setup, reference, _scaled(nominal, P.mismatch[0])),
        "mismatch_50": lambda: _variant(setup, reference, _scaled(nominal, P.mismatch[1])),
        "lag": lambda: _variant(setup, reference, nominal, lag=P.lag),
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


def roughness(u: np.ndarray) -> float:
    """``‖Δu‖₂``: the 2-norm of the sample-to-sample change of a signal ``(m, N)``.

    Parameters
    ----------
    u : ndarray, shape (m, N)
        The signal.
    """
    return float(np.linalg.norm(np.diff(np.asarray(u, dtype=float), axis=1)))


def _true_error_norms(hist: History) -> list[float]:
    y = hist.signals.get("y_true", hist.outputs)
    return np.linalg.norm((hist.reference[None] - y).reshape(len(y), -1), axis=1).tolist()


def _summary(hist: History, pid: float) -> dict:
    norms = hist.error_norms
    return {
        "error_norms": norms.tolist(),
        "true_error_norms": _true_error_norms(hist),
        "final_error": float(norms[-1]),
        "ratio_to_pid": float(norms[-1] / pid),
        "monotone": bool(np.all(np.diff(norms) <= 0)),
        "guard_events": list(hist.metadata.get("guard_events", [])),
        "input_roughness": roughness(hist.inputs[-1]),
    }


def _check_laws(laws: Sequence[str]) -> tuple[str, ...]:
    bad = [n for n in laws if n not in LAW_NAMES]
    if bad or not laws:
        raise ParameterError(f"laws: expected names among {list(LAW_NAMES)}, got {list(laws)}")
    return tuple(laws)


def run_study(
    trials: int = 8,
    laws: Sequence[str] = DEFAULT_LAWS,
    *,
    scenarios: Sequence[str] | None = None,
    setup: PaperSetup | None = None,
    sizes: Perturbations | None = None,
    seed: int = 0,
) -> dict:
    """Run the PID alone and every law variant on every scenario (sine reference).

    Parameters
    ----------
    trials : int
        Trials per run.
    laws : sequence of str
        Keys of :data:`~ilc_opt.studies.hummingbird_setup.LAW_NAMES`.
    scenarios : sequence of str, optional
        Keys of :data:`SCENARIOS`; default all.
    setup : PaperSetup, optional
        The bench's choices; default :class:`PaperSetup()`.
    sizes : Perturbations, optional
        The perturbation sizes.
    seed : int
        Base seed; every run of a scenario replays the same random numbers.

    Returns
    -------
    dict
        The ``results.json`` document: ``setup``, ``sizes``, ``seed``,
        ``trials`` and ``scenarios[name] = {"description", "pid", "laws":
        {law: {variant: summary}}}``.
    """
    setup = PaperSetup() if setup is None else setup
    sizes = Perturbations() if sizes is None else sizes
    laws = _check_laws(laws)
    names = list(SCENARIOS) if scenarios is None else list(scenarios)
    ref = setup.references()["sine"]
    nominal = bench(setup, ref)
    base_laws = {name: make_law(name, setup, nominal) for name in laws}
    doc: dict = {
        "setup": asdict(setup),
        "sizes": asdict(sizes),
        "seed": seed,
        "trials": trials,
        "cutoff_hz": sizes.cutoff,
        "scenarios": {},
    }
    for scen in names:
        seq = np.random.SeedSequence(seed, spawn_key=(names.index(scen),))
        plant = build_scenario(scen, setup, ref, seq, sizes)
        pid_hist = run_trials(plant, _NoLearning(), ref, 1)
        pid = float(pid_hist.error_norms[0])
        entry: dict = {
            "description": SCENARIOS[scen],
            "pid": pid,
            "pid_true": _true_error_norms(pid_hist)[0],
            "laws": {},
        }
        for law_name, law in base_laws.items():
            entry["laws"][law_name] = {}
            for variant, (q, g) in VARIANTS.items():
                if isinstance(plant, PerturbedPlant):  # replay the same random numbers
                    plant.rng = np.random.default_rng(seq)
                run_law = QFiltered(law, sizes.cutoff, setup.dt) if q else law
                hist = run_trials(
                    plant, run_law, ref, trials, guard=DivergenceGuard() if g else None
                )
                entry["laws"][law_name][variant] = _summary(hist, pid)
        doc["scenarios"][scen] = entry
    return doc


def table(doc: dict) -> str:
    """A text table of ``run_study``'s document: final error per law and variant.

    Parameters
    ----------
    doc : dict
        The document returned by :func:`run_study`.
    """
    first = next(iter(doc["scenarios"].values()))
    laws = list(first["laws"])
    lines = [
        f"Final measured ‖e‖₂ (rad) after {doc['trials']} trials; sine reference; "
        f"Q = {doc['cutoff_hz']:g} Hz low-pass; '*' not monotone, 'g' guard acted",
    ]
    head = f"  {'scenario':<14}{'PID':>9}"
    for law in laws:
        head += "".join(f"{law[:9] + '/' + v:>20}" for v in VARIANTS)
    lines.append(head)
    for scen, entry in doc["scenarios"].items():
        row = f"  {scen:<14}{entry['pid']:>9.4f}"
        for law in laws:
            for v in VARIANTS:
                s = entry["laws"][law][v]
                mark = ("*" if not s["monotone"] else " ") + ("g" if s["guard_events"] else " ")
                row += f"{s['final_error']:>18.4g}{mark}"
        lines.append(row)
    return "\n".join(lines)


FACTOR_NAMES = ("Ixx", "Iyy", "Izz", "thrust_coeff", "drag_coeff")


def _sweep_task(
    index: int,
    seq: np.random.SeedSequence,
    laws: tuple[str, ...],
    trials: int,
    spread: float,
    setup: PaperSetup,
) -> dict:
    """One Monte-Carlo draw: the plant with scaled parameters, the PID and each law on it."""
    rng = np.random.default_rng(seq)
    factors = rng.uniform(1 - spread, 1 + spread, len(FACTOR_NAMES))
    nominal = HummingbirdParams()
    true = replace(
        nominal, **{n: getattr(nominal, n) * f for n, f in zip(FACTOR_NAMES, factors, strict=True)}
    )
    ref = setup.references()["sine"]
    plant = _variant(setup, ref, true)
    model_plant = bench(setup, ref)
    pid = float(run_trials(plant, _NoLearning(), ref, 1).error_norms[0])
    out: dict = {
        "index": index,
        "factors": dict(zip(FACTOR_NAMES, map(float, factors), strict=True)),
        "pid": pid,
        "laws": {},
    }
    for name in laws:
        hist = run_trials(plant, make_law(name, setup, model_plant), ref, trials)
        out["laws"][name] = {
            "error_norms": hist.error_norms.tolist(),
            "final_error": float(hist.error_norms[-1]),
        }
    return out


def run_sweep(
    samples: int = 16,
    laws: Sequence[str] = DEFAULT_LAWS,
    *,
    trials: int = 8,
    spread: float = 0.3,
    base_seed: int = 0,
    setup: PaperSetup | None = None,
    executor: Executor | None = None,
    progress: bool = True,
) -> dict:
    """Monte-Carlo sweep over the inertias and rotor constants, through an executor.

    Each sample scales ``Ixx, Iyy, Izz``, the thrust and drag coefficients by
    factors drawn uniformly in ``[1 − spread, 1 + spread]`` from its own seed
    (:func:`~ilc_opt.studies.montecarlo.task_seed` of ``base_seed`` and its
    index) and runs the PID alone and each law (trusting the nominal model).

    Parameters
    ----------
    samples : int
        Number of draws.
    laws : sequence of str
        Keys of :data:`~ilc_opt.studies.hummingbird_setup.LAW_NAMES`.
    trials : int
        Trials per law and draw.
    spread : float
        Half-width of the factors' range, in ``[0, 0.9]``.
    base_seed : int
        Seed of the sweep.
    setup : PaperSetup, optional
        The bench's choices.
    executor : concurrent.futures.Executor, optional
        Runs the draws; default a 2-worker process pool. A Dask client's
        ``get_executor()`` runs them on a cluster.
    progress : bool
        Show progress on stderr.

    Returns
    -------
    dict
        ``{"samples": [...], "spread", "base_seed", "trials", "summary"}``, the
        samples in index order; ``summary[law]`` has the median and worst
        final error and the fraction of draws ending below the PID alone.

    Raises
    ------
    ParameterError
        For a spread outside ``[0, 0.9]``, a bad law, or bad counts.
    """
    if not (isinstance(spread, float | int) and 0 <= spread <= 0.9):
        raise ParameterError(f"spread: expected a number in [0, 0.9], got {spread!r}")
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise ParameterError(f"trials: expected a positive integer, got {trials!r}")
    laws = _check_laws(laws)
    setup = PaperSetup() if setup is None else setup
    results = map_seeded(
        _sweep_task,
        samples,
        (laws, trials, float(spread), setup),
        base_seed=base_seed,
        executor=executor,
        progress=progress,
        desc="robustness sweep",
    )
    summary = {}
    for name in laws:
        final = np.array([r["laws"][name]["final_error"] for r in results])
        pid = np.array([r["pid"] for r in results])
        summary[name] = {
            "median_final_error": float(np.median(final)),
            "worst_final_error": float(np.max(final)),
            "fraction_below_pid": float(np.mean(final < pid)),
        }
    return {
        "spread": float(spread),
        "base_seed": base_seed,
        "trials": trials,
        "samples": results,
        "summary": summary,
    }


def sweep_table(sweep: dict) -> str:
    """The sweep's summary as text.

    Parameters
    ----------
    sweep : dict
        The document returned by :func:`run_sweep`.
    """
    lines = [
        f"Monte-Carlo: {len(sweep['samples'])} draws, parameters × U[{1 - sweep['spread']:g}, "
        f"{1 + sweep['spread']:g}], {sweep['trials']} trials",
        f"  {'law':<16}{'median ‖e‖':>12}{'worst ‖e‖':>12}{'< PID':>8}",
    ]
    for law, s in sweep["summary"].items():
        lines.append(
            f"  {law:<16}{s['median_final_error']:>12.4g}{s['worst_final_error']:>12.4g}"
            f"{s['fraction_below_pid']:>8.0%}"
        )
    return "\n".join(lines)


def _add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--trials", type=int, default=8, help="trials per run (default 8)")
    parser.add_argument(
        "--laws",
        nargs="+",
        choices=LAW_NAMES,
        default=list(DEFAULT_LAWS),
        help="laws to run (default gradient norm_optimal)",
    )
    parser.add_argument(
        "--samples", type=int, default=8, help="Monte-Carlo draws, 0 to skip (default 8)"
    )
    parser.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    parser.add_argument(
        "--duration", type=float, default=None, help="trial length in s (default: the paper's 8)"
    )
    parser.add_argument("--out", type=Path, default=Path("out/robustness"), help="output folder")


def _run(args: argparse.Namespace) -> int:
    if args.trials < 1 or args.samples < 0:
        raise ParameterError("--trials must be at least 1 and --samples at least 0")
    setup = PaperSetup() if args.duration is None else replace(PaperSetup(), duration=args.duration)
    doc = run_study(args.trials, args.laws, setup=setup, seed=args.seed)
    print(table(doc))
    if args.samples:
        doc["sweep"] = run_sweep(
            args.samples, args.laws, trials=args.trials, base_seed=args.seed, setup=setup
        )
        print(sweep_table(doc["sweep"]))
    print(f"wrote {write_results(args.out, doc)}")
    return 0


COMMAND = Command(
    help="the laws under noise, disturbances, reset errors, model mismatch and actuator lag",
    add_arguments=_add_arguments,
    run=_run,
)

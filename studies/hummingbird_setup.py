"""The Hummingbird bench of the paper study, the laws compared on it, and their reports.

Shared by ``ilc-opt paper``, ``ilc-opt compare`` and ``ilc-opt rotor-limits``.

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
  on the first Markov parameter, ``L = 0.5 h₁⁻¹``;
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

import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ilc_opt import (
    ConstrainedNormOptimalILC,
    GradientILC,
    History,
    NonlinearPrediction,
    NormOptimalILC,
    OptimalGainGradientILC,
    ParameterError,
    ProjectedGradientILC,
    PTypeILC,
    SimulatedPlant,
    run_trials,
)
from ilc_opt.feedback import PID
from ilc_opt.models.hummingbird import (
    HummingbirdParams,
    attitude_model,
    rotor_actuator,
    rotor_smoothness,
    rotor_speed_limits,
    rotor_speeds,
)

#: Every law key of ``ilc-opt compare``, in table order.
LAW_NAMES = (
    "gradient",
    "optimal_gain",
    "p_type",
    "norm_optimal",
    "constrained_norm_optimal",
    "projected_gradient",
    "custom",
)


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


def make_law(name: str, setup: PaperSetup, plant: SimulatedPlant):
    """The law ``name`` (a key of :data:`LAW_NAMES`) for ``plant``, with the setup's values."""
    model = plant.linear_model()
    rotors = rotor_speed_limits(
        plant.linear_model(output="u_total"), margin=setup.rotor_margin, slew=setup.rotor_slew
    )
    nonlinear = {}
    if setup.nonlinear_prediction:
        predictor = bench(setup, plant.reference, clip=False)
        nonlinear["prediction"] = NonlinearPrediction(predictor)
    factories: dict[str, Callable[[], object]] = {
        "gradient": lambda: GradientILC(model),
        "optimal_gain": lambda: OptimalGainGradientILC(model, setup.w),
        "p_type": lambda: PTypeILC(
            setup.p_type_fraction * np.linalg.inv(model.markov_parameters(2)[1])
        ),
        "norm_optimal": lambda: NormOptimalILC(model, setup.Q, setup.R),
        "constrained_norm_optimal": lambda: ConstrainedNormOptimalILC(
            model,
            setup.Q,
            setup.R,
            constraints=[rotors],
            smoothness=rotor_smoothness(setup.rotor_smoothness) if setup.rotor_smoothness else None,
            **nonlinear,
        ),
        "projected_gradient": lambda: ProjectedGradientILC(model, None, [rotors], **nonlinear),
        "custom": lambda: _custom_law(setup, model),
    }
    if name not in factories:
        raise ParameterError(f"law: expected one of {list(LAW_NAMES)}, got {name!r}")
    return factories[name]()


def _custom_law(setup: PaperSetup, model):
    from .smooth_cost import custom_law

    return custom_law(model, setup)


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


def run_laws(
    laws: Sequence[str],
    trials: int,
    setup: PaperSetup | None = None,
    trajectories: Sequence[str] = ("sine", "step"),
) -> StudyResult:
    """Run the PID alone and each law for ``trials`` trials on each trajectory."""
    setup = PaperSetup() if setup is None else setup
    refs = setup.references()
    unknown = [t for t in trajectories if t not in refs]
    if unknown:
        raise ParameterError(f"trajectory: expected one of {sorted(refs)}, got {unknown}")
    pid, out = {}, {}
    for traj in trajectories:
        plant = bench(setup, refs[traj])
        pid[traj] = run_trials(plant, _NoLearning(), refs[traj], 1)
        out[traj] = {
            name: run_trials(plant, make_law(name, setup, plant), refs[traj], trials)
            for name in laws
        }
    return StudyResult(setup=setup, pid=pid, laws=out)


def saturation_fraction(history: History) -> np.ndarray:
    """Per trial, the fraction of samples where the actuator changed the command."""
    return saturated_samples(history) / history.outputs.shape[2]


def saturated_samples(history: History) -> np.ndarray:
    """Per trial, the number of samples where the rotors clipped the command."""
    diff = np.abs(history.signals["u_applied"] - history.signals["u_total"])
    return np.sum(np.any(diff > 1e-9, axis=1), axis=1)


def commanded_rotor_speeds(history: History) -> np.ndarray:
    """Rotor speeds the total torque command asks for, ``(trials, 4, N)`` (before clipping;
    a demand for reverse thrust is negative, see ``rotor_speeds``)."""
    return np.stack([rotor_speeds(u) for u in history.signals["u_total"]])


def rotor_slew(history: History) -> np.ndarray:
    """Per trial, the largest ``|Ωi(t+1) − Ωi(t)|`` of the commanded rotor speeds, rad/s."""
    w = commanded_rotor_speeds(history)
    return np.abs(np.diff(w, axis=2)).max(axis=(1, 2))


#: Relative tolerance of the limit claims: commanded speeds within
#: ``[Ω_min, Ω_max]`` and slews within the slew limit, to 0.5 %.
LIMIT_TOL = 0.005
#: Relative tolerance of the ``monotone`` claim of :func:`limit_claims`: once
#: converged, the constrained law's error moves by about 1e-8 relative from trial
#: to trial (the sequential QPs stop at a tolerance of 1e-7 of each bound's band).
MONOTONE_RTOL = 1e-6
#: The laws that bound the rotor speeds.
CONSTRAINED_LAWS = ("constrained_norm_optimal", "projected_gradient")


def rotor_reversals(history: History, threshold: float = 7.5) -> np.ndarray:
    """Per trial, how often a commanded rotor speed turns round: ``ΔΩ(t) ΔΩ(t+1) < 0`` with
    both changes above ``threshold`` rad/s (5 % of the 150 rad/s slew limit), summed
    over the rotors. A command that zig-zags from sample to sample turns at every one."""
    d = np.diff(commanded_rotor_speeds(history), axis=2)
    a, b = d[:, :, :-1], d[:, :, 1:]
    return np.sum((a * b < 0) & (np.abs(a) > threshold) & (np.abs(b) > threshold), axis=(1, 2))


def roll_pitch_norms(history: History) -> np.ndarray:
    """Per trial, the 2-norm of the roll and pitch errors together (rad)."""
    return np.hypot(history.channel_error_norms[:, 0], history.channel_error_norms[:, 1])


def limit_claims(
    result: StudyResult, trajectory: str, laws: Sequence[str] | None = None
) -> dict[str, bool]:
    """The rotor-limit claims for each law, as measured on the nonlinear bench.

    From the second trial on (the first runs the PID alone): ``within_limits``,
    every commanded rotor speed in ``[Ω_min, Ω_max]`` to :data:`LIMIT_TOL`;
    ``no_clipping``, no sample where the rotors changed the command;
    ``slew_kept``, every ``|Ωi(t+1) − Ωi(t)|`` within the setup's slew limit to
    :data:`LIMIT_TOL` (trivially true without one). Over all trials:
    ``monotone``, the error norm of all channels never grew by more than
    :data:`MONOTONE_RTOL` (relative); ``below_pid``, the last trial's
    roll+pitch error norm is below the PID alone's.
    :func:`limit_summary` prints how much the roll+pitch norm alone grew.
    """
    params = HummingbirdParams()
    setup = result.setup
    pid = float(roll_pitch_norms(result.pid[trajectory])[0])
    out = {}
    for law, hist in result.laws[trajectory].items():
        if laws is not None and law not in laws:
            continue
        w = commanded_rotor_speeds(hist)[1:]
        rp = roll_pitch_norms(hist)
        slew = rotor_slew(hist)[1:]
        out[f"{law}.within_limits"] = bool(
            w.size == 0
            or (
                w.min() >= params.omega_min * (1 - LIMIT_TOL)
                and w.max() <= params.omega_max * (1 + LIMIT_TOL)
            )
        )
        out[f"{law}.no_clipping"] = bool(np.all(saturated_samples(hist)[1:] == 0))
        out[f"{law}.slew_kept"] = bool(
            setup.rotor_slew is None
            or slew.size == 0
            or slew.max() <= setup.rotor_slew * (1 + LIMIT_TOL)
        )
        e = hist.error_norms
        out[f"{law}.monotone"] = bool(np.all(np.diff(e) <= MONOTONE_RTOL * e[:-1]))
        out[f"{law}.below_pid"] = bool(rp[-1] < pid)
    return out


def limit_summary(result: StudyResult, trajectory: str, laws: Sequence[str]) -> list[str]:
    """Lines with each law's commanded rotor speeds, slew and clipping from trial 2."""
    slew = result.setup.rotor_slew
    lines = [
        f"{trajectory}: rotor commands from trial 2 (limits {HummingbirdParams().omega_min:.1f}"
        f" ... {HummingbirdParams().omega_max:.1f} rad/s, slew limit "
        f"{'none' if slew is None else f'{slew:g} rad/s per sample'}; claims: limits and "
        f"slew to {100 * LIMIT_TOL:g} %, monotone to {MONOTONE_RTOL:g} relative):"
    ]
    for law in laws:
        hist = result.laws[trajectory].get(law)
        if hist is None or hist.trials < 2:
            continue
        w = commanded_rotor_speeds(hist)[1:]
        rp = roll_pitch_norms(hist)
        lines.append(
            f"  {law:<26} Ω {w.min():7.2f} ... {w.max():7.2f} rad/s, largest slew "
            f"{rotor_slew(hist)[1:].max():7.2f}, direction reversals (last trial) "
            f"{int(rotor_reversals(hist)[-1])}, clipped samples "
            f"{int(saturated_samples(hist)[1:].sum())}; roll+pitch ‖e‖ {rp[0]:.4f} → "
            f"{rp[-1]:.4f} rad, largest growth between trials {max(np.diff(rp).max(), 0):.1e}"
        )
    return lines


def format_claims(claims: dict[str, bool]) -> str:
    """``claims: a=yes, b=no, ...`` as the studies print them."""
    return "claims: " + ", ".join(f"{k}={'yes' if v else 'no'}" for k, v in claims.items())


def check_claims(
    result: StudyResult, trajectory: str = "sine", laws: Sequence[str] | None = None
) -> dict[str, bool]:
    """The paper's claims on one trajectory, for φ and θ and each law.

    ``monotone``: the channel's error norm never grows from trial to trial;
    ``below_pid_from_trial_2``: every trial from the second is below PID;
    ``tenfold_by_last``: the last trial is at least 10 times below PID.
    """
    out = {}
    pid = result.pid[trajectory].channel_error_norms[0]
    for law, hist in result.laws[trajectory].items():
        if laws is not None and law not in laws:
            continue
        norms = hist.channel_error_norms
        for i, ch in enumerate(hist.output_names[:2]):
            out[f"{law}.{ch}.monotone"] = bool(np.all(np.diff(norms[:, i]) <= 0))
            out[f"{law}.{ch}.below_pid_from_trial_2"] = bool(np.all(norms[1:, i] < pid[i]))
            out[f"{law}.{ch}.tenfold_by_last"] = bool(norms[-1, i] <= pid[i] / 10)
    return out


def _cells(values) -> str:
    """Fixed-point cells for norms, scientific once they no longer fit."""
    return "".join(f"{v:>10.4f}" if abs(v) < 1e4 else f"{v:>10.3e}" for v in values)


def table(result: StudyResult, trials: Sequence[int] = (1, 3, 6, 16)) -> str:
    """A text table shaped like the paper's Table III (error 2-norms, rad)."""
    names = next(iter(result.pid.values())).output_names
    lines = []
    for traj, pid in result.pid.items():
        lines.append(
            f"Trajectory {traj}: ‖e‖₂ per channel (rad); sat = samples with rotors clipped"
        )
        head = f"  {'approach':<26}{'trial':>6}" + "".join(f"{n:>10}" for n in names)
        lines.append(head + f"{'sat':>6}")
        row = pid.channel_error_norms[0]
        lines.append(f"  {'PID':<26}{'-':>6}" + _cells(row))
        for law, hist in result.laws[traj].items():
            shown = [k for k in trials if k <= hist.trials] or [hist.trials]
            sat = saturated_samples(hist)
            for j, k in enumerate(shown):
                label = law if j == 0 else ""
                row = hist.channel_error_norms[k - 1]
                lines.append(f"  {label:<26}{k:>6}{_cells(row)}{sat[k - 1]:>6d}")
        lines.append("")
    return "\n".join(lines)


def write_results(out: Path, doc: dict) -> Path:
    """Write a study's JSON document to ``out/results.json`` (creating ``out``).

    Parameters
    ----------
    out : Path
        The study's output folder.
    doc : dict
        The JSON-serialisable results.
    """
    out.mkdir(parents=True, exist_ok=True)
    path = out / "results.json"
    path.write_text(json.dumps(doc, indent=2) + "\n")
    return path


def _floats(values: np.ndarray) -> list[float | None]:
    return [None if np.isnan(v) else float(v) for v in values]


def results_dict(result: StudyResult, laws_for_claims: Sequence[str] | None = None) -> dict:
    """The JSON document written to ``results.json`` by every bench study."""
    setup = result.setup
    doc: dict = {
        "dt": setup.dt,
        "N": setup.N,
        "setup": asdict(setup),
        "rotor_slew_limit": setup.rotor_slew,
        "trajectories": {},
    }
    for traj, pid in result.pid.items():
        names = pid.output_names
        entry = {
            "pid": dict(zip(names, map(float, pid.channel_error_norms[0]), strict=True)),
            "laws": {},
        }
        for law, hist in result.laws[traj].items():
            rotors = commanded_rotor_speeds(hist)
            entry["laws"][law] = {
                "error_norms": {
                    n: hist.channel_error_norms[:, i].tolist() for i, n in enumerate(names)
                },
                "total_error_norms": hist.error_norms.tolist(),
                "steps": _floats(hist.steps),
                "predicted_error_norms": _floats(hist.predicted_error_norms),
                "rotor_speed_max": rotors.max(axis=(1, 2)).tolist(),
                "rotor_speed_min": rotors.min(axis=(1, 2)).tolist(),
                "rotor_slew_max": rotor_slew(hist).tolist(),
                "rotor_reversals": rotor_reversals(hist).tolist(),
                "saturated_samples": saturated_samples(hist).tolist(),
            }
        entry["claims"] = check_claims(result, traj, laws_for_claims)
        constrained = [law for law in CONSTRAINED_LAWS if law in result.laws[traj]]
        entry["limit_claims"] = limit_claims(result, traj, constrained)
        doc["trajectories"][traj] = entry
    return doc

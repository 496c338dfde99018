"""The paper's study (Section IV): PID alone against gradient ILC on top of it.

Bench of Section IV: ``dt = 0.02 s``, 8 s trials (``N = 400``). Trajectory I
is a sinusoid and Trajectory II a step, both on roll and pitch with yaw held
at zero. The nonlinear Hummingbird model (``ilc_opt.models.hummingbird``)
runs under a PID per axis with the rotor speeds clipped to their limits; the
laws trust the closed loop linearised at hover.

The paper gives neither its PID gains nor its reference amplitudes, so the
values below are our documented choices (not tuned to make ILC look good):

- PID per axis by pole placement on the double integrator ``I φ̈ = τ``:
  ``kp = I ωn²``, ``kd = 2 ζ ωn I``, ``ki = kp ωn / 10`` with ``ωn = 5 rad/s``,
  ``ζ = 0.7``, derivative filter ``tf = 2 dt``;
- sinusoid: 10° amplitude at 0.25 Hz (two periods per trial);
- step: 0 → 10° at ``t = 1 s``;
- gradient ILC with the default ``β = 1/σ̄(G)²``; optimal-gain ILC with
  ``w = 1e-6``.

Trial 1 runs with zero ILC input, so it *is* the PID baseline.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ilc_opt import GradientILC, History, OptimalGainGradientILC, SimulatedPlant, run_trials
from ilc_opt.cli import Command
from ilc_opt.feedback import PID
from ilc_opt.models.hummingbird import HummingbirdParams, attitude_model, rotor_actuator

__all__ = ["COMMAND", "PaperSetup", "StudyResult", "check_claims", "run_study", "table"]

#: Trials reported in the table, as in the paper's Table III.
TABLE_TRIALS = (1, 3, 6, 16)


@dataclass(frozen=True)
class PaperSetup:
    """The documented choices of the study (see the module docstring)."""

    dt: float = 0.02
    duration: float = 8.0
    amplitude_deg: float = 10.0
    frequency: float = 0.25
    step_time: float = 1.0
    omega_n: float = 5.0
    zeta: float = 0.7
    ki_ratio: float = 0.1
    w: float = 1e-6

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


@dataclass
class StudyResult:
    """Histories of every law and the PID baseline, per trajectory."""

    setup: PaperSetup
    pid: dict[str, History]
    laws: dict[str, dict[str, History]]


def _bench(setup: PaperSetup, reference: np.ndarray) -> SimulatedPlant:
    params = HummingbirdParams()
    return SimulatedPlant(
        attitude_model(params),
        setup.pid(params),
        reference,
        actuator=rotor_actuator(params, clip=True),
    )


def run_study(trials: int = 16, setup: PaperSetup | None = None) -> StudyResult:
    """Run PID alone and both laws for ``trials`` trials on each trajectory."""
    setup = PaperSetup() if setup is None else setup
    pid, laws = {}, {}
    for name, reference in setup.references().items():
        plant = _bench(setup, reference)
        model = plant.linear_model()
        pid[name] = run_trials(plant, _NoLearning(), reference, 1)
        laws[name] = {
            law.name: run_trials(plant, law, reference, trials)
            for law in (GradientILC(model), OptimalGainGradientILC(model, setup.w))
        }
    return StudyResult(setup=setup, pid=pid, laws=laws)


class _NoLearning:
    """The PID baseline: a 'law' that is never asked to update (one trial)."""

    name = "pid"

    def update(self, u, e, y=None, signals=None):  # pragma: no cover - never called
        raise RuntimeError("the PID baseline runs a single trial")


def saturation_fraction(history: History) -> np.ndarray:
    """Per trial, the fraction of samples where the actuator changed the command."""
    diff = np.abs(history.signals["u_applied"] - history.signals["u_total"])
    return np.mean(np.any(diff > 1e-9, axis=1), axis=1)


def check_claims(result: StudyResult, trajectory: str = "sine") -> dict[str, bool]:
    """The paper's claims on one trajectory, for φ and θ and each law.

    ``monotone``: the channel's error norm never grows from trial to trial;
    ``below_pid_from_trial_2``: every trial from the second is below PID;
    ``tenfold_by_last``: the last trial is at least 10 times below PID.
    """
    out = {}
    pid = result.pid[trajectory].channel_error_norms[0]
    for law, hist in result.laws[trajectory].items():
        norms = hist.channel_error_norms
        for i, ch in enumerate(hist.output_names[:2]):
            out[f"{law}.{ch}.monotone"] = bool(np.all(np.diff(norms[:, i]) <= 0))
            out[f"{law}.{ch}.below_pid_from_trial_2"] = bool(np.all(norms[1:, i] < pid[i]))
            out[f"{law}.{ch}.tenfold_by_last"] = bool(norms[-1, i] <= pid[i] / 10)
    return out


def table(result: StudyResult) -> str:
    """A text table shaped like the paper's Table III (error 2-norms, rad)."""
    names = next(iter(result.pid.values())).output_names
    lines = []
    for traj, pid in result.pid.items():
        lines.append(f"Trajectory {traj}: ‖e‖₂ per channel (rad)")
        lines.append(f"  {'approach':<14}{'trial':>6}" + "".join(f"{n:>10}" for n in names))
        lines.append(
            f"  {'PID':<14}{'-':>6}" + "".join(f"{v:>10.4f}" for v in pid.channel_error_norms[0])
        )
        for law, hist in result.laws[traj].items():
            for k in (k for k in TABLE_TRIALS if k <= hist.trials):
                label = law if k == TABLE_TRIALS[0] else ""
                row = hist.channel_error_norms[k - 1]
                lines.append(f"  {label:<14}{k:>6}" + "".join(f"{v:>10.4f}" for v in row))
        lines.append("")
    return "\n".join(lines)


def results_dict(result: StudyResult) -> dict:
    """The JSON document written to ``results.json``."""
    setup = result.setup
    doc: dict = {"dt": setup.dt, "N": setup.N, "setup": asdict(setup), "trajectories": {}}
    for traj, pid in result.pid.items():
        names = pid.output_names
        entry = {
            "pid": dict(zip(names, map(float, pid.channel_error_norms[0]), strict=True)),
            "laws": {},
        }
        for law, hist in result.laws[traj].items():
            entry["laws"][law] = {
                "error_norms": {
                    n: hist.channel_error_norms[:, i].tolist() for i, n in enumerate(names)
                },
                "total_error_norms": hist.error_norms.tolist(),
                "steps": [None if np.isnan(s) else float(s) for s in hist.steps],
                "predicted_error_norms": [
                    None if np.isnan(s) else float(s) for s in hist.predicted_error_norms
                ],
                "saturation_fraction": saturation_fraction(hist).tolist(),
            }
        entry["claims"] = check_claims(result, traj)
        doc["trajectories"][traj] = entry
    return doc


def write_outputs(result: StudyResult, out: Path) -> list[Path]:
    """Write ``results.json``, the histories and the figures under ``out``."""
    from .paper_figures import write_figures

    out.mkdir(parents=True, exist_ok=True)
    written = [out / "results.json"]
    written[0].write_text(json.dumps(results_dict(result), indent=2) + "\n")
    for traj, laws in result.laws.items():
        for law, hist in laws.items():
            written.append(hist.save(out / f"history_{traj}_{law}.npz"))
    written += write_figures(result, out)
    return written


def _add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("out/paper"), help="output folder")
    parser.add_argument("--trials", type=int, default=16, help="trials per law (default 16)")


def _run(args: argparse.Namespace) -> int:
    result = run_study(trials=args.trials)
    print(table(result))
    for traj in result.laws:
        claims = check_claims(result, traj)
        failed = [k for k, ok in claims.items() if not ok]
        verdict = (
            "all hold"
            if not failed
            else f"{len(failed)} of {len(claims)} fail: {', '.join(failed)}"
        )
        print(f"paper's claims on {traj}: {verdict}")
        sat = {law: float(saturation_fraction(h).max()) for law, h in result.laws[traj].items()}
        print(f"  largest fraction of samples with rotors at a limit: {sat}")
    for path in write_outputs(result, args.out):
        print(f"wrote {path}")
    return 0


COMMAND = Command(
    help="reproduce the paper's study (PID vs gradient ILC on the Hummingbird bench)",
    add_arguments=_add_arguments,
    run=_run,
)

"""``ilc-opt relinearize``: what relinearising along the last trial buys at large angles.

The laws of the other studies trust the closed loop linearised at hover.
On a large-angle sinusoid (roll and pitch together, so the Euler-angle
kinematics of eq 9 couple the axes) that model predicts the next trial
poorly. Here each law runs twice on the same bench: on the hover model, and
wrapped in :class:`~ilc_opt.laws.RelinearizedLaw`, which linearises the
closed loop exactly along the trial just measured (a time-varying model,
rotor saturation included through the actuator's Jacobian) before every
update. The bench and the weights are those of :mod:`ilc_opt.studies.hummingbird_setup`;
only the sinusoid's amplitude changes.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from ilc_opt import Bounds, History, ILCError, make_law, run_trials
from ilc_opt.cli import Command, add_quiet
from ilc_opt.laws.relinearized import RelinearizedLaw
from ilc_opt.models.hummingbird import rotor_speed_limits

from .hummingbird_setup import PaperSetup, bench
from .report import saturated_samples, write_results

__all__ = ["COMMAND", "run_relinearization"]


def _laws(plant, setup: PaperSetup) -> dict:
    model, total = plant.linear_model(), plant.linear_model(output="u_total")
    # Along a trial where rotors sit at their limits the actuator's Jacobian loses rank,
    # so the relinearised G is singular at those samples (the torques a saturated rotor
    # cannot give): known and intended here, the norm-optimal weight R keeps the step
    # well posed. Allowed with a warning. The rotor-speed limits of the relinearised law
    # are posed along each trial too (RelinearizedLaw relinearises a law's bounds).
    weights = setup.hyper("norm_optimal", plant)
    rotors = {**weights, "bounds": Bounds(signal_bounds=(rotor_speed_limits(total),))}
    return {
        "norm_optimal": make_law("norm_optimal", model, **weights),
        "norm_optimal_relinearized": RelinearizedLaw(
            plant, "norm_optimal", **weights, allow_singular=True
        ),
        "constrained_norm_optimal": make_law("constrained_norm_optimal", model, **rotors),
        "constrained_norm_optimal_relinearized": RelinearizedLaw(
            plant, "constrained_norm_optimal", **rotors, allow_singular=True
        ),
    }


def run_relinearization(
    amplitudes: Sequence[float] = (10.0, 30.0),
    trials: int = 8,
    laws: Sequence[str] | None = None,
    *,
    progress: bool = False,
) -> dict[float, dict[str, History | str]]:
    """Each law, hover and relinearised, on sinusoids of the given amplitudes (degrees).

    A law that fails part-way (e.g. the QP solver gives up) is reported by
    its error message in place of a history, and the trials it ran are kept
    in the error's ``history``.
    """
    out: dict[float, dict[str, History | str]] = {}
    for amplitude in amplitudes:
        setup = replace(PaperSetup(), amplitude_deg=float(amplitude))
        reference = setup.references()["sine"]
        plant = bench(setup, reference)
        runs: dict[str, History | str] = {}
        for name, law in _laws(plant, setup).items():
            if laws is not None and name not in laws:
                continue
            try:
                runs[name] = run_trials(plant, law, reference, trials, progress=progress)
            except ILCError as exc:
                runs[name] = str(exc)
        out[float(amplitude)] = runs
    return out


def report(result: dict) -> str:
    """Error norm per trial (and clipped samples) for each amplitude and law."""
    lines = []
    for amplitude, runs in result.items():
        lines.append(f"sinusoid of {amplitude:g}° on roll and pitch: ‖e‖₂ per trial (rad)")
        for name, hist in runs.items():
            if isinstance(hist, str):
                lines.append(f"  {name:<40} failed: {hist}")
                continue
            norms = " ".join(f"{v:.4f}" for v in hist.error_norms)
            lines.append(f"  {name:<40} {norms}")
            lines.append(f"  {'':<40} clipped samples: {saturated_samples(hist).tolist()}")
    return "\n".join(lines)


def _add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--amplitudes", type=float, nargs="+", default=[10.0, 30.0])
    parser.add_argument("--trials", type=int, default=8)
    parser.add_argument("--out", type=Path, default=Path("out/relinearization"))
    add_quiet(parser)


def write_outputs(result: dict, out: Path, args=None) -> list[Path]:
    """``results.json`` (with the provenance of ``args``) and ``convergence.png`` under ``out``.

    The figure has one panel per amplitude, each law hover (solid) and
    relinearised (dotted) in the law's colour; a law that failed is left out.
    """
    from .figures import write_norms_figure

    panels = {
        f"{a:g}° sinusoid": {n: h.error_norms for n, h in runs.items() if not isinstance(h, str)}
        for a, runs in result.items()
    }
    figure = write_norms_figure(
        panels,
        Path(out) / "convergence.png",
        title="hover model (solid) against relinearised along the last trial (dotted)",
    )
    return [write_results(out, results_doc(result), args=args), figure]


def results_doc(result: dict) -> dict:
    """The ``results.json`` document: per amplitude and law, the norms and clipped samples
    (or the error message of a law that failed)."""
    return {
        f"{a:g}": {
            name: (
                h
                if isinstance(h, str)
                else {
                    "error_norms": h.error_norms.tolist(),
                    "saturated_samples": saturated_samples(h).tolist(),
                }
            )
            for name, h in runs.items()
        }
        for a, runs in result.items()
    }


def _run(args: argparse.Namespace) -> int:
    result = run_relinearization(args.amplitudes, args.trials, progress=not args.quiet)
    print(report(result))
    for path in write_outputs(result, args.out, args):
        print(f"wrote {path}")
    return 0


COMMAND = Command(
    help="hover model against relinearisation along the last trial, at large angles",
    add_arguments=_add_arguments,
    run=_run,
)

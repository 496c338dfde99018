"""``ilc-opt robustness``: the laws on a Hummingbird bench that is not the one they model.

The scenarios are those of :mod:`ilc_opt.studies.scenarios`: variants of the
paper's bench that the laws do not model.

For each scenario and law (default ``gradient`` and ``norm_optimal``) the study
runs four variants: the law as is, Q-filtered (:class:`~ilc_opt.laws.QFiltered`,
zero-phase Butterworth low-pass of order 2, cutoff ``2 Hz``: eight times the
reference's 0.25 Hz, well below the 25 Hz Nyquist frequency), with the
:class:`~ilc_opt.DivergenceGuard` (its defaults), and both. It reports the
measured error per trial, the final error against the PID alone, whether the
error fell monotonically, the guard's interventions and the roughness of the
final input (``‖Δu‖₂`` along time). On the ``noise`` scenario each law also
runs with a decreasing gain (:class:`~ilc_opt.DecayingGain`, ``γ_k = 1/k``),
on the same random numbers: the noise-free error ``‖r − y_true‖`` after the
last trial of each is the error floor of constant against decaying gain.

A Monte-Carlo sweep (:func:`run_sweep`) draws the five uncertain parameters
(inertias, rotor constants) uniformly in ``[1 − spread, 1 + spread]`` times
nominal and runs the PID and each law on each draw, through any
:class:`concurrent.futures.Executor` (see :mod:`ilc_opt.montecarlo`,
including a Dask cluster through ``client.get_executor()``). Each draw is seeded
from the base seed and its index, so results do not depend on the executor.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from concurrent.futures import Executor
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from ilc_opt import DivergenceGuard, History, ParameterError, PerturbedPlant, run_trials
from ilc_opt.cli import Command, add_quiet
from ilc_opt.laws import LAWS, DecayingGain, QFiltered
from ilc_opt.models.hummingbird import HummingbirdParams
from ilc_opt.montecarlo import map_seeded
from ilc_opt.progress import progress_bar

from .hummingbird_setup import PaperSetup, bench, pid_alone
from .report import roughness, write_results
from .scenarios import SCENARIOS, Perturbations, build_scenario, plant_variant

__all__ = ["COMMAND", "VARIANTS", "run_study", "run_sweep", "sweep_table", "table"]

#: The variants of each law: (Q filter, guard).
VARIANTS = {
    "plain": (False, False),
    "q": (True, False),
    "guard": (False, True),
    "q_guard": (True, True),
}

DEFAULT_LAWS = ("gradient", "norm_optimal")
#: The scenario with measurement noise, and the decreasing gain run on it.
NOISE_SCENARIO, DECAYING_SCHEDULE = "noise", "1/k"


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
    bad = [n for n in laws if n not in LAWS]
    if bad or not laws:
        raise ParameterError(f"laws: expected names among {list(LAWS)}, got {list(laws)}")
    return tuple(laws)


def run_study(
    trials: int = 8,
    laws: Sequence[str] = DEFAULT_LAWS,
    *,
    scenarios: Sequence[str] | None = None,
    setup: PaperSetup | None = None,
    sizes: Perturbations | None = None,
    seed: int = 0,
    progress: bool = False,
) -> dict:
    """Run the PID alone and every law variant on every scenario (sine reference).

    Parameters
    ----------
    trials : int
        Trials per run.
    laws : sequence of str
        Keys of :data:`~ilc_opt.laws.LAWS`.
    scenarios : sequence of str, optional
        Keys of :data:`SCENARIOS`; default all.
    setup : PaperSetup, optional
        The bench's choices; default :class:`PaperSetup()`.
    sizes : Perturbations, optional
        The perturbation sizes.
    seed : int
        Base seed; every run of a scenario replays the same random numbers.
    progress : bool
        A bar of the runs on stderr (on a terminal only).

    Returns
    -------
    dict
        The ``results.json`` document: ``setup``, ``sizes``, ``seed``,
        ``trials``, ``scenarios[name] = {"description", "pid", "laws":
        {law: {variant: summary}}}`` and, when the ``noise`` scenario ran,
        ``decaying_gain = {"scenario", "schedule", "laws": {law: {"constant",
        "decaying", "true_error_norms"}}}`` (the final noise-free errors of
        the plain law and of :class:`~ilc_opt.DecayingGain`, and the latter's
        per trial).
    """
    setup = PaperSetup() if setup is None else setup
    sizes = Perturbations() if sizes is None else sizes
    laws = _check_laws(laws)
    names = list(SCENARIOS) if scenarios is None else list(scenarios)
    ref = setup.references()["sine"]
    nominal = bench(setup, ref)
    base_laws = {name: setup.law(name, nominal) for name in laws}
    doc: dict = {
        "setup": asdict(setup),
        "sizes": asdict(sizes),
        "seed": seed,
        "trials": trials,
        "cutoff_hz": sizes.cutoff,
        "scenarios": {},
    }
    bar = progress_bar(len(names) * len(base_laws) * len(VARIANTS), "robustness", progress)
    for scen in names:
        seq = np.random.SeedSequence(seed, spawn_key=(names.index(scen),))
        plant = build_scenario(scen, setup, ref, seq, sizes)
        pid_hist = pid_alone(plant, ref)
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
                bar.update(1)
        doc["scenarios"][scen] = entry
        if scen == NOISE_SCENARIO:
            doc["decaying_gain"] = _decaying_gain(plant, seq, base_laws, ref, trials, entry)
    bar.close()
    return doc


def _decaying_gain(plant, seq, base_laws: dict, ref, trials: int, entry: dict) -> dict:
    """Each law with the gain ``γ_k = 1/k`` on the noise scenario's random numbers."""
    out: dict = {"scenario": NOISE_SCENARIO, "schedule": DECAYING_SCHEDULE, "laws": {}}
    for law_name, law in base_laws.items():
        plant.rng = np.random.default_rng(seq)  # the random numbers of the plain run
        norms = _true_error_norms(
            run_trials(plant, DecayingGain(law, DECAYING_SCHEDULE), ref, trials)
        )
        out["laws"][law_name] = {
            "constant": entry["laws"][law_name]["plain"]["true_error_norms"][-1],
            "decaying": norms[-1],
            "true_error_norms": norms,
        }
    return out


def write_outputs(doc: dict, out: Path, args=None) -> list[Path]:
    """``results.json`` (with the provenance of ``args``) and ``convergence.png``: per
    scenario, every law and variant (the law's colour, the variant's line style)."""
    from .figures import write_norms_figure

    panels = {
        scen: {
            f"{law}_{variant}": summary["error_norms"]
            for law, variants in entry["laws"].items()
            for variant, summary in variants.items()
        }
        for scen, entry in doc["scenarios"].items()
    }
    figure = write_norms_figure(
        panels,
        Path(out) / "convergence.png",
        pid={scen: entry["pid"] for scen, entry in doc["scenarios"].items()},
        title="measured error per trial: plain (solid), Q filter (--), guard (-.), both (-..); "
        "larger markers for each variant",
    )
    return [write_results(out, doc, args=args), figure]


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
    decaying = doc.get("decaying_gain")
    for law, floors in ({} if decaying is None else decaying["laws"]).items():
        lines.append(
            f"  {decaying['scenario']}: {law} noise-free ‖r − y_true‖ after {doc['trials']} "
            f"trials: constant gain {floors['constant']:.4g}, gain {decaying['schedule']} "
            f"{floors['decaying']:.4g}"
        )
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
    plant = plant_variant(setup, ref, true)
    model_plant = bench(setup, ref)
    pid = float(pid_alone(plant, ref).error_norms[0])
    out: dict = {
        "index": index,
        "factors": dict(zip(FACTOR_NAMES, map(float, factors), strict=True)),
        "pid": pid,
        "laws": {},
    }
    for name in laws:
        hist = run_trials(plant, setup.law(name, model_plant), ref, trials)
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
    (:func:`~ilc_opt.montecarlo.task_seed` of ``base_seed`` and its
    index) and runs the PID alone and each law (trusting the nominal model).

    Parameters
    ----------
    samples : int
        Number of draws.
    laws : sequence of str
        Keys of :data:`~ilc_opt.laws.LAWS`.
    trials : int
        Trials per law and draw.
    spread : float
        Half-width of the factors' range, in ``[0, 0.9]``.
    base_seed : int
        Seed of the sweep.
    setup : PaperSetup, optional
        The bench's choices.
    executor : concurrent.futures.Executor, optional
        Runs the draws; default a process pool of one worker per core
        (:func:`~ilc_opt.montecarlo.map_seeded`). A Dask client's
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
    draws = map_seeded(
        _sweep_task,
        samples,
        (laws, trials, float(spread), setup),
        base_seed=base_seed,
        executor=executor,
        progress=progress,
        desc="robustness sweep",
    )
    results = list(draws)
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
        choices=list(LAWS),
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
    add_quiet(parser)


def _run(args: argparse.Namespace) -> int:
    if args.trials < 1 or args.samples < 0:
        raise ParameterError("--trials must be at least 1 and --samples at least 0")
    setup = PaperSetup() if args.duration is None else replace(PaperSetup(), duration=args.duration)
    doc = run_study(args.trials, args.laws, setup=setup, seed=args.seed, progress=not args.quiet)
    print(table(doc))
    if args.samples:
        doc["sweep"] = run_sweep(
            args.samples,
            args.laws,
            trials=args.trials,
            base_seed=args.seed,
            setup=setup,
            progress=not args.quiet,
        )
        print(sweep_table(doc["sweep"]))
    for path in write_outputs(doc, args.out, args):
        print(f"wrote {path}")
    return 0


COMMAND = Command(
    help="the laws under noise, disturbances, reset errors, model mismatch and actuator lag",
    add_arguments=_add_arguments,
    run=_run,
)

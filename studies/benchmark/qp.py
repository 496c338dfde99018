"""``ilc-opt benchmark-qp``: the QP backends of the constrained laws, measured side by side.

Three measurements, each for the laws' default ``"stagewise"`` (ilc-opt's
Riccati interior point, PIQP behind it, :mod:`ilc_opt.qp.backends.stagewise`) and every
installed backend among PIQP, Clarabel and OSQP, at the settings the laws use
by default
(:func:`ilc_opt.qp.solve.solver_settings`):

1. **Does it solve?** The two cases where OSQP once stopped without a
   solution (:func:`~ilc_opt.studies.benchmark.qp_battery.tiny_siso`,
   :func:`~ilc_opt.studies.benchmark.qp_battery.double_mass_servo`) and a battery of
   random feasible problems (:func:`~ilc_opt.studies.benchmark.qp_battery.random_case`):
   one update of :class:`~ilc_opt.ConstrainedNormOptimalILC`, its cost
   against an interior-point reference written independently of ilc-opt's QP
   code (:func:`~ilc_opt.studies.benchmark.qp_battery.sparse_reference`), and its
   constraint violation. A case passes when the cost is within 1e-6
   (relative) of the reference and no constraint is violated by more than
   1e-6 (relative to ``1 + |bound|``).
2. **Is infeasibility typed?** Constraint sets that cannot hold must raise
   :class:`~ilc_opt.InfeasibleError`, whichever backend ran.
3. **How fast?** The rotor-limit QP of the Hummingbird bench (closed loop at
   hover, ``Q = 100``, ``R = 1e-4``): a run of trials on the linear closed
   loop (a :class:`~ilc_opt.LinearPlant` whose offsets are the nonlinear
   bench's PID-alone trial), the first update (set-up included) and the
   median of the later ones, at each trial length.

Times are wall-clock on the machine that runs it, printed with their ratio
to the default backend's; nothing is asserted.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from ilc_opt.cli import Command

from ..report import write_results

__all__ = ["COMMAND", "run_bench_qp"]

#: The laws' own ``"stagewise"`` (the default) and the qpsolvers backends.
BACKENDS = ("stagewise", "piqp", "clarabel", "osqp")
TOL = 1e-6


def _installed() -> list[str]:
    import qpsolvers

    return [s for s in BACKENDS if s == "stagewise" or s in qpsolvers.available_solvers]


def _one(case, solver: str, J_ref: float) -> dict:
    import ilc_opt as ilc

    from .qp_battery import cost, violation

    kwargs = case.law_kwargs()
    law = ilc.ConstrainedNormOptimalILC(case.model, case.Q, case.R, solver=solver, **kwargs)
    start = time.perf_counter()
    try:
        res = law.update(case.u, case.e, y=case.y, signals=case.signals)
    except ilc.ILCError as exc:
        return {"ok": False, "error": type(exc).__name__, "time_s": time.perf_counter() - start}
    elapsed = time.perf_counter() - start
    rel = (cost(case, res.u) - J_ref) / abs(J_ref)
    viol = violation(case, res.u)
    ok = bool(abs(rel) <= TOL and viol <= TOL)
    return {"ok": ok, "rel": rel, "viol": viol, "time_s": elapsed}


def run_battery(count: int, N_max: int, solvers, log=print) -> dict:
    """The two cases OSQP once failed on and ``count`` random cases, for each backend."""
    from .qp_battery import double_mass_servo, random_case, sparse_reference, tiny_siso

    cases = [("tiny SISO", tiny_siso()), ("double-mass servo", double_mass_servo())]
    cases += [(f"random {seed}", random_case(seed, N_max)) for seed in range(count)]
    out = []
    for name, case in cases:
        J_ref, _ = sparse_reference(case)
        row = {"case": name, "describe": case.describe(), "N": case.N, "reference": J_ref}
        row.update({s: _one(case, s, J_ref) for s in solvers})
        out.append(row)
        failed = [s for s in solvers if not row[s]["ok"]]
        if failed or name[0] != "r":
            log(f"  {case.describe():<72} failed: {failed or 'none'}")
    return {"cases": out}


def _infeasible_sets():
    import ilc_opt as ilc

    model = ilc.LinearModel(np.diag([0.9, 0.5]), [[1.0], [1.0]], [[1.0, 1.0]], None, 0.1)
    ident = ilc.LinearModel(np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), np.eye(1), 0.1)
    return model, {
        "output out of reach": {"u_min": -1e-3, "u_max": 1e-3, "y_min": 50.0},
        "rate against output": {"du_max": 1e-4, "u_min": -1.0, "u_max": 0.2, "y_min": 1.0},
        "signal against input": {
            "u_max": 0.1,
            "signal_bounds": [ilc.SignalConstraint("s", ident, lower=0.5)],
        },
    }


def run_infeasible(solvers) -> dict:
    """The error each backend raises on constraint sets that cannot hold."""
    import ilc_opt as ilc

    model, sets = _infeasible_sets()
    N = 50
    z = np.zeros((1, N))
    out = {}
    for name, kw in sets.items():
        out[name] = {}
        for s in solvers:
            law = ilc.ConstrainedNormOptimalILC(model, 1.0, 1e-3, solver=s, bounds=ilc.Bounds(**kw))
            try:
                law.update(z, np.ones((1, N)), y=z, signals={"s": z})
                out[name][s] = "solved"
            except ilc.ILCError as exc:
                out[name][s] = type(exc).__name__
    return out


def _hummingbird(N: int):
    import ilc_opt as ilc
    from ilc_opt.models.hummingbird import rotor_speed_limits

    from ..hummingbird_setup import PaperSetup, bench

    setup = PaperSetup(duration=N * 0.02, step_time=N * 0.02 / 8)
    ref = setup.references()["step"]
    plant = bench(setup, ref)
    first = plant.run(np.zeros((3, N)))
    model, total = plant.linear_model(), plant.linear_model("u_total")
    linear = ilc.LinearPlant(
        model, offset=first.y, signal_models={"u_total": (total, first.signals["u_total"])}
    )
    return setup, ref, model, rotor_speed_limits(total), linear


def run_timing(sizes, solvers, repeats: int, log=print) -> dict:
    """Per-update times of the Hummingbird rotor-limit QP for each backend and size."""
    import ilc_opt as ilc

    out: dict = {}
    for N in sizes:
        setup, ref, model, rotors, plant = _hummingbird(N)
        out[str(N)] = {}
        for s in solvers:
            law = ilc.ConstrainedNormOptimalILC(
                model, setup.Q, setup.R, bounds=ilc.Bounds(signal_bounds=[rotors]), solver=s
            )
            try:
                hist = ilc.run_trials(plant, law, ref, repeats + 2)
            except ilc.ILCError as exc:
                out[str(N)][s] = {"error": f"{type(exc).__name__}: {exc}"[:200]}
                log(f"  N={N:>6} {s:<9} failed: {type(exc).__name__}")
                continue
            times = hist.update_times[:-1]
            entry = {
                "first_s": float(times[0]),
                "trial_s": float(np.median(times[1:])),
                "error_norms": hist.error_norms.tolist(),
            }
            out[str(N)][s] = entry
            log(
                f"  N={N:>6} {s:<9} first {entry['first_s']:8.3f} s   "
                f"per trial {entry['trial_s']:8.3f} s"
            )
    return out


def run_bench_qp(count=100, N_max=2000, sizes=(400, 2000), repeats=3, log=print) -> dict:
    """All three measurements as one JSON-serialisable document."""
    import osqp
    import piqp
    import qpsolvers

    solvers = _installed()
    start = time.perf_counter()
    log(f"backends: {solvers}; battery: 2 cases OSQP once failed on, {count} random (N ≤ {N_max})")
    doc = {
        "solvers": solvers,
        "versions": {
            "qpsolvers": qpsolvers.__version__,
            "osqp": osqp.__version__,
            "piqp": piqp.__version__,
        },
        "tolerance": TOL,
        "battery": run_battery(count, N_max, solvers, log),
        "infeasible": run_infeasible(solvers),
    }
    log("timing (Hummingbird rotor-limit QP):")
    doc["timing"] = run_timing(sizes, solvers, repeats, log)
    doc["total_time_s"] = time.perf_counter() - start
    return doc


def report(doc: dict) -> str:
    """Pass counts, worst errors, infeasibility types and times with ratios."""
    solvers = doc["solvers"]
    cases = doc["battery"]["cases"]
    lines = [f"solves (cost within {doc['tolerance']:g} of the reference, no violation):"]
    for s in solvers:
        ok = sum(c[s]["ok"] for c in cases)
        rel = max((abs(c[s].get("rel", np.inf)) for c in cases if "rel" in c[s]), default=np.nan)
        t = sum(c[s]["time_s"] for c in cases)
        named = ", ".join(
            f"{c['case']}: {'ok' if c[s]['ok'] else c[s].get('error', 'inaccurate')}"
            for c in cases[:2]
        )
        lines.append(
            f"  {s:<9} {ok:>4} / {len(cases)}   worst |ΔJ|/J {rel:.1e}   total {t:7.1f} s   "
            f"({named})"
        )
    lines.append("infeasible sets raise:")
    for name, row in doc["infeasible"].items():
        lines.append(f"  {name:<22} " + "  ".join(f"{s}: {row[s]}" for s in solvers))
    lines.append("Hummingbird rotor-limit QP, per update (ratio to the first backend):")
    for N, row in doc["timing"].items():
        base = row.get(solvers[0], {})
        for s in solvers:
            e = row.get(s, {})
            if "trial_s" not in e:
                lines.append(f"  N={N:>6} {s:<9} {e.get('error', 'not run')}")
                continue
            ratio = e["trial_s"] / base["trial_s"] if "trial_s" in base else float("nan")
            lines.append(
                f"  N={N:>6} {s:<9} first {e['first_s']:8.3f} s   per trial {e['trial_s']:8.3f} s"
                f"   ×{ratio:.2f}"
            )
    lines.append(f"total run time: {doc['total_time_s']:.0f} s")
    return "\n".join(lines)


def _sizes(text: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}"
        ) from None


def _add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cases", type=int, default=100, help="random cases (default 100)")
    parser.add_argument("--max-n", type=int, default=2000, help="largest N of a case (2000)")
    parser.add_argument(
        "--sizes", type=_sizes, default=[400, 2000], help="timed trial lengths (400,2000)"
    )
    parser.add_argument("--repeats", type=int, default=3, help="timed updates after the first")
    parser.add_argument("--out", type=Path, default=Path("out/bench_qp"), help="output folder")


def _run(args: argparse.Namespace) -> int:
    doc = run_bench_qp(args.cases, args.max_n, args.sizes, max(args.repeats, 1))
    print(report(doc))
    print(f"wrote {write_results(args.out, doc, 'bench_qp.json')}")
    return 0


COMMAND = Command(
    help="the QP backends of the constrained laws: do they solve, are failures typed, how fast",
    add_arguments=_add_arguments,
    run=_run,
)

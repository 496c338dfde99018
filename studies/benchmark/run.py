"""``ilc-opt benchmark``: the parent process, which schedules the cases, compares and reports."""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ilc_opt.cli import Command, deprecated

from ..report import write_results
from .report import HEAD, report, row, sim_row, targets
from .system import hinf_bound, load_system, write_system

__all__ = ["BENCH", "COMMAND", "LAWS", "SIZES", "run_benchmark"]

LAWS = ("gradient", "optimal_gain", "norm_optimal", "constrained_norm_optimal")
SIZES = (400, 2000, 10_000, 100_000)
# Exponents used to predict a case's time from the previous size (skip when over budget).
_GROWTH = {
    ("ours", "first"): 1,
    ("ours", "trial"): 1,
    ("dense", "first"): 3,
    ("dense", "trial"): 2,
}


def _spawn(spec: dict, folder: Path, timeout: float) -> dict:
    name = f"{spec['kind']}_{spec.get('law', 'sim')}_{spec['impl']}_{spec['N']}"
    spec = {**spec, "arrays": str(folder / f"{name}.npz"), "result": str(folder / f"{name}.json")}
    path = folder / f"{name}.spec.json"
    path.write_text(json.dumps(spec))
    cmd = [sys.executable, "-m", "ilc_opt.studies.benchmark", str(path)]
    env = dict(os.environ)
    if spec.get("blas_threads"):
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            env[var] = str(spec["blas_threads"])
    start = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return {"skipped": f"stopped after the {timeout:.0f} s time-out"}
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:]
        return {"skipped": f"failed: {' '.join(tail)}"}
    result = json.loads(Path(spec["result"]).read_text())
    result["wall_s"] = time.perf_counter() - start
    result["arrays"] = spec["arrays"]
    return result


def _predict(last: dict | None, impl: str, N: int, repeats: int, first_exp=None) -> float:
    """Seconds a case would take at ``N``, scaled from the last size measured (0 if none)."""
    if not last or "first_s" not in last:
        return 0.0
    f = (N / last["N"]) ** (first_exp or _GROWTH[impl, "first"])
    t = (N / last["N"]) ** _GROWTH[impl, "trial"]
    return last["first_s"] * f + repeats * (last.get("trial_s") or last["first_s"]) * t


def _rel(a: np.ndarray, b: np.ndarray, ref: np.ndarray) -> float:
    return float(np.abs(a - b).max() / max(np.abs(ref).max(), 1e-300))


def _compare(law: str, ours: dict, dense: dict) -> dict:
    o, dd = np.load(ours["arrays"]), np.load(dense["arrays"])
    U, mine, theirs = o["U"], o["O"], dd["O"]
    out = {"ratio_trial": None, "ratio_first": dense["first_s"] / ours["first_s"]}
    if law == "gradient":
        # Same direction Gᵀe, different gains by design: ours 1/σ̄² with a certified
        # σ̄ (never below the true one), the baseline's from ARPACK's estimate.
        ratio = o["steps"][: len(theirs)] / float(dd["beta"])
        theirs = U[: len(theirs)] + ratio[:, None, None] * (theirs - U[: len(theirs)])
        out["gain_ratio"] = float(ratio[0])
    diff = max(_rel(mine[k], theirs[k], theirs[k] - U[k]) for k in range(len(theirs)))
    if ours.get("trial_s") and dense.get("trial_s"):
        out["ratio_trial"] = dense["trial_s"] / ours["trial_s"]
    if law != "constrained_norm_optimal":
        return {**out, "max_rel_diff": diff}
    exact = dd["exact"]
    chk = dense["check"]
    kkt = chk["min_multiplier"] >= -1e-9 and chk["max_violation"] <= 1e-9
    return {
        **out,
        "max_rel_diff": _rel(o["tight"], exact, exact) if kkt else float("inf"),
        "check": {**chk, "kkt_holds": kkt},
        "default_settings_rel_diff": diff,
        "default_settings_vs_optimum": _rel(mine[0] - U[0], exact, exact),
    }


def run_benchmark(
    sizes=SIZES,
    repeats: int = 5,
    budget: float = 120.0,
    max_dense_gb: float = 4.0,
    blas_threads: int | None = None,
    log=print,
) -> dict:
    """Run every case and return the JSON document (see the module docstring)."""
    import casadi
    import osqp

    from . import dense as bl

    start = time.perf_counter()
    doc: dict = {
        "system": "Hummingbird closed loop at hover (n=15, 3x3), step reference, dt=0.02 s",
        "sizes": list(sizes),
        "repeats": repeats,
        "budget_s": budget,
        "machine": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "casadi": casadi.__version__,
            "osqp": osqp.__version__,
            "cpus": os.cpu_count(),
            "load_average_at_start": os.getloadavg(),
            "blas_threads": blas_threads or "inherited",
        },
        "memory": "peak RSS (VmHWM) of a fresh child process per case; delta above "
        "its level after imports and data loading",
        "laws": {law: {} for law in LAWS},
        "simulation": {},
    }
    last: dict = {}
    with tempfile.TemporaryDirectory(prefix="ilc-bench-") as tmp:
        folder = Path(tmp)
        for N in sorted(sizes):
            system = str(write_system(N, folder))
            _, model, _, rotors = load_system(Path(system))
            t0 = time.perf_counter()
            bound = hinf_bound(model)
            doc.setdefault("hinf", {"bound": bound, "time_s": time.perf_counter() - t0})
            rows = rotors.transform()[0].shape[0]
            base = {"kind": "law", "system": system, "repeats": repeats, "N": N}
            base["blas_threads"] = blas_threads
            base["tracemalloc_below_s"] = 10.0
            for law in LAWS:
                entry: dict = {}
                key = (law, "ours")
                exp = 2 if law == "gradient" else None  # σ̄ by ARPACK grows faster than N
                spec = {**base, "law": law, "impl": "ours", "check": True}
                need = _predict(last.get(key), "ours", N, repeats, exp)
                if need > budget and law == "gradient":
                    note = f"first update skipped: σ̄(G) by svds predicted {need:.0f} s"
                    ours = _spawn({**spec, "seed_norm": bound}, folder, 4 * budget)
                    ours.update(first_skipped=note, first_s=None)
                elif need > budget:
                    ours = {"skipped": f"predicted {need:.0f} s > budget {budget:.0f} s"}
                else:
                    ours = _spawn(spec, folder, 4 * budget)
                    if "first_s" in ours:
                        last[key] = {**ours, "N": N}
                entry["ours"] = ours
                gb = bl.dense_bytes(law, N, 3, 3, rows) / 1e9
                need = _predict(last.get((law, "dense")), "dense", N, repeats)
                if gb > max_dense_gb:
                    dense = {"skipped": f"needs about {gb:.1f} GB > {max_dense_gb:g} GB"}
                elif "skipped" in ours or ours.get("first_s") is None:
                    dense = {"skipped": "ours not measured at this size"}
                elif need > budget:
                    dense = {"skipped": f"predicted {need:.0f} s > budget {budget:.0f} s"}
                else:
                    dense = _spawn(
                        {**base, "law": law, "impl": "dense", "sequence": ours["arrays"]},
                        folder,
                        4 * budget,
                    )
                    if "first_s" in dense:
                        last[law, "dense"] = {**dense, "N": N}
                dense["estimated_gb"] = gb
                entry["dense"] = dense
                if "first_s" in dense:
                    entry.update(_compare(law, ours, dense))
                elif (law, "dense") in last:  # for the targets: scaled, marked as estimated
                    prev = last[law, "dense"]
                    scale = N / prev["N"]
                    entry["dense_estimated_first_s"] = prev["first_s"] * scale**3
                    entry["dense_estimated_trial_s"] = prev["trial_s"] * scale**2
                doc["laws"][law][str(N)] = entry
                log(row(law, N, entry))
            doc["simulation"][str(N)] = _simulation(
                N, {**base, "kind": "sim"}, budget, folder, last
            )
            log(sim_row(N, doc["simulation"][str(N)]))
    doc["targets"] = targets(doc)
    doc["machine"]["load_average_at_end"] = os.getloadavg()
    doc["total_time_s"] = time.perf_counter() - start
    return doc


def _simulation(N, spec, budget, folder, last) -> dict:
    repeats = spec["repeats"]
    entry = {"ours": _spawn({**spec, "impl": "ours"}, folder, 4 * budget)}
    need = _predict(last.get(("sim", "loop")), "ours", N, repeats)
    if need > budget:
        entry["python_loop"] = {"skipped": f"predicted {need:.0f} s > budget {budget:.0f} s"}
        return entry
    loop = entry["python_loop"] = _spawn({**spec, "impl": "loop"}, folder, 4 * budget)
    if "first_s" in loop and "first_s" in entry["ours"]:
        last["sim", "loop"] = {**loop, "N": N}
        a, b = np.load(entry["ours"]["arrays"]), np.load(loop["arrays"])
        entry["max_rel_diff"] = max(_rel(a[k], b[k], b[k]) for k in a.files)
        entry["ratio_trial"] = loop["trial_s"] / entry["ours"]["trial_s"]
        entry["ratio_first"] = loop["first_s"] / entry["ours"]["first_s"]
    return entry


def _sizes(text: str) -> list[int]:
    try:
        sizes = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}"
        ) from None
    if not sizes or min(sizes) < 10:
        raise argparse.ArgumentTypeError(f"expected sizes of at least 10 samples, got {text!r}")
    return sizes


def _add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--sizes",
        type=_sizes,
        default=list(SIZES),
        help="trial lengths N, comma-separated (default 400,2000,10000,100000)",
    )
    parser.add_argument(
        "--repeats", type=int, default=5, help="trials timed after the first update (default 5)"
    )
    parser.add_argument(
        "--budget",
        type=float,
        default=120.0,
        help="skip a case predicted to take longer, s (default 120)",
    )
    parser.add_argument(
        "--max-dense-gb",
        type=float,
        default=4.0,
        help="skip a dense baseline estimated to need more, GB (default 4)",
    )
    parser.add_argument(
        "--blas-threads",
        type=int,
        default=None,
        help="OpenBLAS/OpenMP threads of every case (default: as the environment says)",
    )
    parser.add_argument("--out", type=Path, default=Path("out/bench"), help="output folder")


def _run(args: argparse.Namespace) -> int:
    print(HEAD)
    doc = run_benchmark(
        args.sizes, max(args.repeats, 1), args.budget, args.max_dense_gb, args.blas_threads
    )
    print()
    print(report(doc))
    print(f"wrote {write_results(args.out, doc, 'bench.json')}")
    return 0


COMMAND = Command(
    help="time the update laws and the nonlinear trial against the dense lifted baseline",
    add_arguments=_add_arguments,
    run=_run,
)
#: ``ilc-opt bench``: the deprecated name of ``ilc-opt benchmark``.
BENCH = deprecated(COMMAND, "benchmark")

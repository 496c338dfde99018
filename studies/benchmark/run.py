"""``ilc-opt benchmark``: the parent process, which schedules the cases, compares and reports.

Each case runs ``processes`` times, each time in a fresh Python process with
the BLAS thread counts pinned in its environment before NumPy loads; the
benchmark reports the medians over processes. The budget is the run's: a
case is started only when the time it is predicted to take (scaled from the
same case at the last size measured) fits in what is left, and a running
case is stopped when the budget runs out; both are printed, and what was not
measured is not reported as if it were.
"""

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

from ilc_opt.cli import Command

from ..report import write_results
from .report import flop_estimates, report, targets
from .system import load_system, write_system

__all__ = ["COMMAND", "LAWS", "QUICK", "SIZES", "run_benchmark"]

LAWS = ("gradient", "optimal_gain", "norm_optimal", "constrained_norm_optimal")
SIZES = (400, 2000, 10_000, 50_000, 100_000)
#: ``--quick``: small sizes, one process per case, a one-minute budget.
QUICK = {"sizes": (240,), "repeats": 2, "processes": 1, "budget": 60.0}
#: The dense baselines of each law; each runs only up to :data:`DENSE_UP_TO`.
BASELINES = {
    "gradient": ("dense", "dense_svd"),
    "optimal_gain": ("dense",),
    "norm_optimal": ("dense",),
    "constrained_norm_optimal": ("dense",),
}
DENSE_UP_TO = 2000
#: Growth exponents that predict a case's time from the last size measured.
_GROWTH = {"ours": 1.2, "dense": 3.0, "dense_svd": 3.0, "sim": 1.2, "loop": 1.2, "linear": 1.2}
#: Seconds a fresh process takes to start and import, before any measurement.
_START = 3.0
#: The environment variables that pin each case's BLAS threads.
THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


class _Clock:
    """The run's budget: what is left, and whether a case predicted to take ``s`` fits."""

    def __init__(self, budget: float, log, start: float | None = None) -> None:
        self.start = time.perf_counter() if start is None else start
        self.budget, self.log = budget, log
        self.stopped: list[str] = []

    def left(self) -> float:
        return self.budget - (time.perf_counter() - self.start)

    def fits(self, name: str, predicted: float) -> str | None:
        """``None`` when the case may start, else why not (also logged)."""
        left = self.left()
        if predicted + _START <= left:
            return None
        why = f"not started: predicted {predicted + _START:.0f} s, {max(left, 0):.0f} s left"
        self.stopped.append(f"{name}: {why}")
        self.log(f"  budget: {name} {why}")
        return why


def _spawn(spec: dict, folder: Path, clock: _Clock, threads: int) -> dict:
    """One run of a case in a fresh process, stopped when the budget runs out."""
    name = "_".join(str(spec.get(k, "")) for k in ("kind", "law", "impl", "N", "process"))
    spec = {**spec, "arrays": str(folder / f"{name}.npz"), "result": str(folder / f"{name}.json")}
    path = folder / f"{name}.spec.json"
    path.write_text(json.dumps(spec))
    cmd = [sys.executable, "-m", "ilc_opt.studies.benchmark", str(path)]
    env = {**os.environ, **dict.fromkeys(THREAD_VARS, str(threads))}
    start = time.perf_counter()
    try:
        proc = subprocess.run(
            cmd, capture_output=True, text=True, timeout=max(clock.left(), 1.0), env=env
        )
    except subprocess.TimeoutExpired:
        clock.stopped.append(f"{name}: stopped when the budget ran out")
        return {"skipped": "stopped when the budget ran out"}
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:]
        return {"skipped": f"failed: {' '.join(tail)}"}
    result = json.loads(Path(spec["result"]).read_text())
    result["wall_s"] = time.perf_counter() - start
    result["arrays"] = spec["arrays"]
    return result


def _median_of(runs: list[dict]) -> dict:
    """Medians of the times over processes, largest memory; the first run's arrays."""
    done = [r for r in runs if "skipped" not in r]
    if not done:
        return runs[0]
    out = dict(done[0])
    for key in ("build_s", "first_s", "trial_s", "wall_s"):
        values = [r[key] for r in done if r.get(key) is not None]
        if values:
            out[key] = float(np.median(values))
    for key in ("law_peak_mb", "harness_peak_mb", "peak_rss_mb", "peak_rss_delta_mb"):
        values = [r[key] for r in done if r.get(key) is not None]
        if values:
            out[key] = float(max(values))
    out["processes"] = len(done)
    out["first_s_each"] = [r["first_s"] for r in done]
    return out


def _predict(last: dict | None, impl: str, N: int, repeats: int) -> float:
    """Seconds the case would take at ``N``, scaled from the last size measured (0 if none)."""
    if not last or "first_s" not in last:
        return 0.0
    f = (N / last["N"]) ** _GROWTH[impl]
    per = last.get("trial_s") or last["first_s"]
    one = last.get("build_s", 0.0) + last["first_s"] + repeats * per
    return one * f * (1.5 if "law_peak_mb" in last else 1.0)  # + the memory pass


def _case(spec, folder, clock, settings, last, key) -> dict:
    """The case ``spec`` over ``settings["processes"]`` processes, if the budget lets it start."""
    name = f"{spec.get('law', 'simulation')} {spec['impl']} N={spec['N']}"
    predicted = _predict(last.get(key), spec["impl"], spec["N"], spec["repeats"])
    runs = []
    for process in range(settings["processes"]):
        why = clock.fits(name, predicted)
        if why:
            if not runs:
                return {"skipped": why}
            break
        runs.append(_spawn({**spec, "process": process}, folder, clock, settings["threads"]))
        if "skipped" in runs[-1]:
            break
    result = _median_of(runs)
    if "first_s" in result:
        last[key] = {**result, "N": spec["N"]}
    return result


def _rel(a: np.ndarray, b: np.ndarray, ref: np.ndarray) -> float:
    return float(np.abs(a - b).max() / max(np.abs(ref).max(), 1e-300))


def _compare(law: str, ours: dict, dense: dict) -> dict:
    """Ratios dense / ours and the largest difference of their updates."""
    o, dd = np.load(ours["arrays"]), np.load(dense["arrays"])
    U, mine, theirs = o["U"], o["O"], dd["O"]
    out = {
        "ratio_first": (dense["build_s"] + dense["first_s"]) / (ours["build_s"] + ours["first_s"])
    }
    if ours.get("trial_s") and dense.get("trial_s"):
        out["ratio_trial"] = dense["trial_s"] / ours["trial_s"]
    if law == "gradient":
        # Same direction Gᵀe, gains by each one's σ̄: compare at ours.
        ratio = o["betas"][: len(theirs)] / float(dd["beta"])
        theirs = U[: len(theirs)] + ratio[:, None, None] * (theirs - U[: len(theirs)])
        out["gain_ratio"] = float(ratio[0])
    diff = max(_rel(mine[k], theirs[k], theirs[k] - U[k]) for k in range(len(theirs)))
    if law != "constrained_norm_optimal":
        return {**out, "max_rel_diff": diff}
    exact, chk = dd["exact"], dense["check"]
    kkt = chk["min_multiplier"] >= -1e-9 and chk["max_violation"] <= 1e-9
    return {
        **out,
        "max_rel_diff": _rel(o["tight"], exact, exact) if kkt else float("inf"),
        "check": {**chk, "kkt_holds": kkt},
        "default_settings_rel_diff": diff,
    }


def run_benchmark(
    sizes=SIZES,
    repeats: int = 3,
    budget: float = 900.0,
    processes: int = 3,
    blas_threads: int = 1,
    log=print,
    laws=LAWS,
    started: float | None = None,
) -> dict:
    """Run every case the budget allows and return the JSON document (module docstring).

    The budget counts from ``started`` (a ``time.perf_counter()`` value; now by
    default): the command passes its own start.
    """
    clock = _Clock(budget, log, started)
    import casadi
    import piqp

    settings = {"processes": max(processes, 1), "threads": blas_threads}
    doc: dict = {
        "system": "Hummingbird closed loop at hover (n=15, 3x3), step reference, dt=0.02 s",
        "sizes": list(sizes),
        "repeats": repeats,
        "processes": settings["processes"],
        "budget_s": budget,
        "machine": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "casadi": casadi.__version__,
            "piqp": piqp.__version__,
            "cpus": os.cpu_count(),
            "load_average_at_start": os.getloadavg(),
            "blas_threads": f"{blas_threads}, by {', '.join(THREAD_VARS)} set before NumPy loads",
        },
        "laws": {law: {} for law in laws},
        "simulation": {},
    }
    last: dict = {}
    with tempfile.TemporaryDirectory(prefix="ilc-bench-") as tmp:
        folder = Path(tmp)
        gemm = _spawn({"kind": "gemm", "N": 0, "impl": "gemm"}, folder, clock, blas_threads)
        doc["machine"]["gemm_flops_per_s"] = gemm.get("flops_per_s")
        for N in sorted(sizes):
            if clock.left() <= _START:
                clock.stopped.append(f"N={N} and larger: the budget ran out")
                log(f"  budget: stopped before N={N}")
                break
            system = str(write_system(N, folder))
            _, model, mu, _ = load_system(Path(system))
            base = {"kind": "law", "system": system, "repeats": repeats, "N": N}
            for law in laws:
                spec = {**base, "law": law, "impl": "ours", "check": True}
                entry = {"ours": _case(spec, folder, clock, settings, last, (law, "ours"))}
                ours = entry["ours"]
                for impl in BASELINES[law] if N <= DENSE_UP_TO else ():
                    if "first_s" not in ours:
                        continue
                    spec = {**base, "law": law, "impl": impl, "sequence": ours["arrays"]}
                    dense = _case(spec, folder, clock, settings, last, (law, impl))
                    if "first_s" in dense:
                        dense.update(_compare(law, ours, dense))
                    entry[impl] = dense
                entry["estimate"] = flop_estimates(law, model, mu, N, ours, doc["machine"])
                doc["laws"][law][str(N)] = entry
                done = [k for k, v in entry.items() if isinstance(v, dict) and "first_s" in v]
                log(f"  {law} at N={N}: measured {', '.join(done) or 'nothing'}")
            doc["simulation"][str(N)] = _simulation(
                {**base, "kind": "sim"}, folder, clock, settings, last
            )
    doc["stopped"] = clock.stopped
    doc["targets"] = targets(doc)
    doc["machine"]["load_average_at_end"] = os.getloadavg()
    doc["total_time_s"] = time.perf_counter() - clock.start
    return doc


def _simulation(spec, folder, clock, settings, last) -> dict:
    """The nonlinear trial against the per-step Python loop, and ``LinearModel.simulate``."""
    entry = {}
    for impl in ("ours", "loop", "linear"):
        entry[impl] = _case({**spec, "impl": impl}, folder, clock, settings, last, ("sim", impl))
    ours, loop = entry["ours"], entry["loop"]
    if "first_s" in ours and "first_s" in loop:
        a, b = np.load(ours["arrays"]), np.load(loop["arrays"])
        loop["max_rel_diff"] = max(_rel(a[k], b[k], b[k]) for k in a.files)
        loop["ratio_trial"] = loop["trial_s"] / ours["trial_s"]
    return entry


def figure(doc: dict, path: Path) -> Path | None:
    """Time per trial against ``N``, log–log: every law, ours solid, dense baselines dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    drawn = False
    for i, (law, sizes) in enumerate(doc["laws"].items()):
        colour = f"C{i}"
        for impl, style in (("ours", "-o"), ("dense", "--s"), ("dense_svd", ":^")):
            pts = [
                (int(N), e[impl]["trial_s"])
                for N, e in sizes.items()
                if e.get(impl, {}).get("trial_s")
            ]
            if pts:
                label = law if impl == "ours" else f"{law}, {impl.replace('_', ' ')} baseline"
                ax.loglog(*zip(*sorted(pts), strict=True), style, color=colour, label=label)
                drawn = True
    if not drawn:
        plt.close(fig)
        return None
    ax.set_xlabel("samples per trial N")
    ax.set_ylabel("time per trial update (s, median)")
    ax.set_title("Per-trial update time, ilc-opt and dense lifted baselines")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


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


def _laws(text: str) -> list[str]:
    laws = [s.strip() for s in text.split(",") if s.strip()]
    unknown = [law for law in laws if law not in LAWS]
    if not laws or unknown:
        raise argparse.ArgumentTypeError(f"expected laws among {', '.join(LAWS)}, got {text!r}")
    return laws


def _add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--quick",
        action="store_true",
        help="small sizes, one process per case, a one-minute budget (for CI)",
    )
    parser.add_argument(
        "--sizes",
        type=_sizes,
        default=None,
        help="trial lengths N, comma-separated (default 400,2000,10000,50000,100000)",
    )
    parser.add_argument(
        "--repeats", type=int, default=None, help="trials timed after the first update (default 3)"
    )
    parser.add_argument(
        "--processes",
        type=int,
        default=None,
        help="fresh processes per case, medians reported (default 3)",
    )
    parser.add_argument(
        "--budget",
        type=float,
        default=None,
        help="the whole run's time, s: no case starts that would pass it (default 900)",
    )
    parser.add_argument(
        "--laws",
        type=_laws,
        default=list(LAWS),
        help=f"the laws to time, comma-separated (default {','.join(LAWS)})",
    )
    parser.add_argument(
        "--blas-threads", type=int, default=1, help="BLAS threads of every case (default 1)"
    )
    parser.add_argument("--out", type=Path, default=Path("out/bench"), help="output folder")


def _run(args: argparse.Namespace) -> int:
    started = time.perf_counter()
    defaults = (
        QUICK if args.quick else {"sizes": SIZES, "repeats": 3, "processes": 3, "budget": 900.0}
    )
    pick = lambda key: defaults[key] if getattr(args, key) is None else getattr(args, key)  # noqa: E731
    doc = run_benchmark(
        pick("sizes"),
        max(pick("repeats"), 1),
        pick("budget"),
        pick("processes"),
        args.blas_threads,
        log=lambda line: print(line, file=sys.stderr),
        laws=args.laws,
        started=started,
    )
    doc["quick"] = bool(args.quick)
    print(report(doc))
    args.out.mkdir(parents=True, exist_ok=True)
    made = figure(doc, args.out / "benchmark.png")
    if made:
        doc["figure"] = str(made)
        print(f"wrote {made}")
    print(f"wrote {write_results(args.out, doc, 'benchmark.json')}")
    return 0


COMMAND = Command(
    help="time the update laws and the nonlinear trial against dense lifted baselines",
    add_arguments=_add_arguments,
    run=_run,
)

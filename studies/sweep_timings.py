"""Timings of the chunked compiled sweeps against a baseline source tree, in one run.

``python -m ilc_opt.studies.sweep_timings --baseline DIR`` times each case in
fresh processes, alternating between this checkout and ``DIR`` (another
checkout of ilc-opt, e.g. ``git archive main | tar -x -C DIR``), and prints
the median of ``--repeats`` processes of each and the ratio baseline/ours.
Each process pins BLAS to one thread, imports and builds the system outside
the timed region, and reports the wall time of the timed call and the growth
of its peak resident memory over the region (``VmHWM`` after minus ``VmRSS``
before: CasADi's C++ allocations are not seen by ``tracemalloc``).

The system is the Hummingbird closed loop at hover (the paper study's PID,
``dt = 0.02 s``), with the PID-alone error of a 10° step as the first error.

Cases: ``norm_optimal`` (``NormOptimalILC(Q=100, R=1e-4, method="riccati")``:
the first update, which builds the Riccati gains, then the median of three
further updates as "per trial"), ``gradient`` and ``optimal_gain`` (the first
update, which certifies ``σ̄``), ``simulate`` (``LinearModel.simulate``, the
first call) and ``plant`` (one ``SimulatedPlant`` trial, the first run).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CASES = ("norm_optimal", "gradient", "optimal_gain", "simulate", "plant")
DT = 0.02


def _memory(key: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key):
            return int(line.split()[1]) / 1024
    return float("nan")


def _import_tree(tree: str):
    """``ilc_opt`` (and ``ilc_opt.models``) from the source tree ``tree``, not the installed one."""
    sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in type(f).__name__.lower()]
    sys.path.insert(0, tree)
    import ilc_opt

    spec = importlib.util.spec_from_file_location(
        "ilc_opt.models",
        os.path.join(tree, "models", "__init__.py"),
        submodule_search_locations=[os.path.join(tree, "models")],
    )
    models = importlib.util.module_from_spec(spec)
    sys.modules["ilc_opt.models"] = models
    spec.loader.exec_module(models)
    return ilc_opt


def _child(tree: str, case: str, N: int, system: str) -> dict:
    import numpy as np

    ilc = _import_tree(tree)
    d = np.load(system)
    # Warm up imports, CasADi and the FFT on another model (no cache of it serves the case).
    _case(ilc, case, d, 300, 0.999)
    out: dict = {"source": ilc.__file__}
    out.update(_case(ilc, case, d, N, 1.0))
    return out


def _case(ilc, case: str, d, N: int, scale: float) -> dict:
    import numpy as np

    model = ilc.LinearModel(scale * d["A"], d["B"], d["C"], d["D"], DT)
    e = np.tile(d["e"], (1, N // d["e"].shape[1] + 1))[:, :N]
    u = np.zeros((model.n_inputs, N))
    out: dict = {}
    rss = _memory("VmRSS:")
    start = time.perf_counter()
    if case == "simulate":
        model.simulate(u + 1e-3)
    elif case == "plant":
        from ilc_opt.models.hummingbird import HummingbirdParams, attitude_model, rotor_actuator

        params = HummingbirdParams()
        pid = ilc.PID(scale * d["kp"], d["ki"], d["kd"], DT, tf=float(d["tf"]))
        plant = ilc.SimulatedPlant(
            attitude_model(params),
            pid,
            np.tile(d["ref"], (1, N // d["ref"].shape[1] + 1))[:, :N],
            actuator=rotor_actuator(params),
        )
        rss = _memory("VmRSS:")
        start = time.perf_counter()
        plant.run(u)
    else:
        law = {
            "norm_optimal": lambda: ilc.NormOptimalILC(model, 100.0, 1e-4, method="riccati"),
            "gradient": lambda: ilc.GradientILC(model),
            "optimal_gain": lambda: ilc.OptimalGainGradientILC(model, 1e-6),
        }[case]()
        r = law.update(u, e)
        if case == "norm_optimal":
            out["first"] = time.perf_counter() - start
            times = []
            for _ in range(3):
                t0 = time.perf_counter()
                r = law.update(r.u, e)
                times.append(time.perf_counter() - t0)
            out["per_trial"] = statistics.median(times)
            out["u_norm"] = float(np.linalg.norm(r.u))
    out["first"] = out.get("first", time.perf_counter() - start)
    out["memory_mb"] = _memory("VmHWM:") - rss
    return out


def _system(path: Path) -> None:
    """The closed loop at hover and a first error, written to ``path``."""
    import numpy as np

    from ilc_opt.studies.hummingbird_setup import PaperSetup, bench

    setup = PaperSetup(dt=DT, duration=8.0, step_time=1.0)
    ref = setup.references()["step"]
    plant = bench(setup, ref)
    model = plant.linear_model()
    e = ref - plant.run(np.zeros((3, setup.N))).y
    pid = plant.pid
    np.savez(
        path,
        A=model.A,
        B=model.B,
        C=model.C,
        D=model.D,
        e=e,
        ref=ref,
        kp=pid.kp,
        ki=pid.ki,
        kd=pid.kd,
        tf=pid.tf,
    )


def _run(tree: str, case: str, N: int, system: Path) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    cmd = [sys.executable, __file__, "--child", tree, case, str(N), str(system)]
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    if done.returncode:
        return {"error": done.stderr.strip().splitlines()[-1] if done.stderr else "failed"}
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    """Parse the arguments, run the cases, print the table (module docstring)."""
    if argv is None and len(sys.argv) > 1 and sys.argv[1] == "--child":
        print(json.dumps(_child(sys.argv[2], sys.argv[3], int(sys.argv[4]), sys.argv[5])))
        return 0
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, help="another ilc-opt source tree")
    parser.add_argument("--cases", default=",".join(CASES))
    parser.add_argument("--sizes", default="2000,100000")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--baseline-repeats", type=int, default=None, help="fewer baseline processes at N > 10000"
    )
    args = parser.parse_args(argv)
    ours = str(Path(__file__).resolve().parents[1])
    with tempfile.TemporaryDirectory() as folder:
        system = Path(folder) / "system.npz"
        _system(system)
        print(f"{'case':<13}{'N':>7}  {'quantity':<10}{'baseline':>11}{'ours':>11}{'ratio':>8}")
        for case in args.cases.split(","):
            for N in map(int, args.sizes.split(",")):
                runs = {"baseline": [], "ours": []}
                few = args.baseline_repeats if N > 10_000 else None
                for i in range(args.repeats):
                    for name, tree in (("baseline", args.baseline), ("ours", ours)):
                        if name == "baseline" and few is not None and i >= few:
                            continue
                        runs[name].append(_run(tree, case, N, system))
                keys = (
                    ("first", "per_trial", "memory_mb")
                    if case == "norm_optimal"
                    else ("first", "memory_mb")
                )
                for key in keys:
                    med = {}
                    for name, rs in runs.items():
                        vals = [r[key] for r in rs if key in r]
                        med[name] = statistics.median(vals) if vals else float("nan")
                    errs = [r["error"] for rs in runs.values() for r in rs if "error" in r]
                    ratio = med["baseline"] / med["ours"] if med["ours"] else float("nan")
                    unit = "MB" if key == "memory_mb" else "s"
                    print(
                        f"{case:<13}{N:>7}  {key:<10}{med['baseline']:>10.4g}{unit[0]}"
                        f"{med['ours']:>10.4g}{unit[0]}{ratio:>8.3g}"
                        + (f"  errors: {errs[:1]}" if errs else ""),
                        flush=True,
                    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``ilc-opt benchmark``: ilc-opt's update laws against the dense lifted baseline, side by side.

System: the Hummingbird closed loop of :mod:`ilc_opt.studies.hummingbird_setup` (n = 15
states: 6 of the attitude model, 9 of the PIDs; 3 inputs, 3 outputs),
linearised at hover, at every size ``N`` (the trial is ``N · dt`` long, so
N = 100,000 is a 2000 s trial of the same loop). Reference: the paper's
10° step on roll and pitch, placed at 1/8 of the trial as in the paper's
8 s trial. The data of every update come from the nonlinear bench: trial 1
runs the PID alone (u = 0), later trials follow the law's own updates on the
linear model.

Each case (law × size × implementation) runs in a fresh Python process, so
that (a) the first update really starts from scratch, (b) the peak memory is
that case's alone: the child's peak RSS (``VmHWM``; ``ru_maxrss`` elsewhere)
and its rise above the level after imports and data loading. The peak RSS
sees every allocation (numpy, CasADi's C++, OSQP's C); tracemalloc sees only
Python's and numpy's, so it would under-count ours. It is reported too, from
a separate pass, where that pass is cheap.

Times: the first update of a fresh law object (set-up included) and the
median over ``--repeats`` further trials. The benchmark never asserts a
time: it reports the ratios and, per target of issue 4, whether it is met.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from ilc_opt.cli import Command, deprecated

__all__ = ["COMMAND", "LAWS", "hinf_bound", "run_benchmark"]

LAWS = ("gradient", "optimal_gain", "norm_optimal", "constrained_norm_optimal")
SIZES = (400, 2000, 10_000, 100_000)
DT = 0.02
#: Settings of the untimed check solve of the constrained law (PIQP, the default
#: backend): tight enough to find the active set to full accuracy.
TIGHT = {
    "eps_abs": 1e-10,
    "eps_rel": 1e-10,
    "eps_duality_gap_abs": 1e-12,
    "eps_duality_gap_rel": 1e-12,
}
# Exponents used to predict a case's time from the previous size (skip when over budget).
_GROWTH = {
    ("ours", "first"): 1,
    ("ours", "trial"): 1,
    ("dense", "first"): 3,
    ("dense", "trial"): 2,
}


def _rss_mb() -> float:
    """Peak RSS of this process image, MB. Linux's ``ru_maxrss`` keeps the high-water
    mark of the parent at ``exec`` (the benchmark's own, large at N = 100,000), so
    ``VmHWM`` (reset at ``exec``) is read instead where ``/proc`` has it."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # kB on Linux


def hinf_bound(model, grid: int = 4096) -> float:
    """``max_ω σ̄(C (e^{jω} I − A)⁻¹ B + D)``: an upper bound on ``σ̄(G)`` for every ``N``."""
    z = np.exp(1j * np.linspace(0, np.pi, grid))
    n = model.n_states
    M = z[:, None, None] * np.eye(n) - model.A
    H = model.C @ np.linalg.solve(M, np.broadcast_to(model.B, (grid, *model.B.shape))) + model.D
    s = np.linalg.svd(H, compute_uv=False)[:, 0]
    k = int(np.argmax(s))  # refine around the grid maximum
    lo, hi = np.angle(z[max(k - 1, 0)]), np.angle(z[min(k + 1, grid - 1)])
    w = np.linspace(lo, hi, 257)
    M = np.exp(1j * w)[:, None, None] * np.eye(n) - model.A
    H = model.C @ np.linalg.solve(M, np.broadcast_to(model.B, (w.size, *model.B.shape))) + model.D
    return float(max(s.max(), np.linalg.svd(H, compute_uv=False)[:, 0].max()) * (1 + 1e-9))


# -- the system ---------------------------------------------------------------------
def _setup(N: int):
    from ..hummingbird_setup import PaperSetup

    return PaperSetup(dt=DT, duration=N * DT, step_time=N * DT / 8)


def _write_system(N: int, folder: Path) -> Path:
    """Models and the first trial (PID alone) of the nonlinear bench, for the children."""
    from ..hummingbird_setup import bench

    setup = _setup(N)
    ref = setup.references()["step"]
    plant = bench(setup, ref)
    trial = plant.run(np.zeros((3, N)))
    data = {"N": N, "reference": ref, "e0": ref - trial.y, "y0": trial.y}
    data["s0"] = trial.signals["u_total"]
    for key, model in (("y", plant.linear_model()), ("u", plant.linear_model("u_total"))):
        for name in "ABCD":
            data[f"{key}_{name}"] = getattr(model, name)
    path = folder / f"system_{N}.npz"
    np.savez(path, **data)
    return path


def _load(path: Path):
    from ilc_opt import LinearModel
    from ilc_opt.models.hummingbird import rotor_speed_limits

    d = dict(np.load(path))
    model = LinearModel(*(d[f"y_{k}"] for k in "ABCD"), DT)
    mu = LinearModel(*(d[f"u_{k}"] for k in "ABCD"), DT)
    return d, model, mu, rotor_speed_limits(mu)


# -- one case, in a child process ------------------------------------------------------
def _ours(law: str, model, rotors, settings=None):
    import ilc_opt as io

    setup = _setup(1)
    if law == "gradient":
        return io.GradientILC(model)
    if law == "optimal_gain":
        return io.OptimalGainGradientILC(model, setup.w)
    if law == "norm_optimal":
        return io.NormOptimalILC(model, setup.Q, setup.R)
    return io.ConstrainedNormOptimalILC(
        model, setup.Q, setup.R, constraints=[rotors], solver_settings=settings
    )


def _dense(law: str, model, mu, rotors):
    from ilc_opt.laws._qp import OSQP_DEFAULTS

    from . import dense as bl

    setup = _setup(1)
    T, c = rotors.transform()
    system = {
        "y": (model.A, model.B, model.C, model.D),
        "u_total": (mu.A, mu.B, mu.C, mu.D),
        "Q": setup.Q,
        "R": setup.R,
        "w": setup.w,
        "T": T,
        "c": c,
        "lower": rotors.lower,
        "upper": rotors.upper,
        "settings": dict(OSQP_DEFAULTS),
    }
    cls = {
        "gradient": bl.DenseGradient,
        "optimal_gain": bl.DenseOptimalGain,
        "norm_optimal": bl.DenseNormOptimal,
        "constrained_norm_optimal": bl.DenseConstrainedNormOptimal,
    }[law]
    return lambda N: cls(system, N)


def _law_case(spec: dict) -> dict:
    d, model, mu, rotors = _load(Path(spec["system"]))
    N, law, R = int(d["N"]), spec["law"], spec["repeats"]
    out: dict = {}
    if spec["impl"] == "ours":
        u, e, y, s = np.zeros((3, N)), d["e0"], d["y0"], d["s0"]
        seq = {k: [] for k in "UEYSO"}
        steps = []
        times = []
        rss0 = _rss_mb()
        for k in range(R + 1):
            start = time.perf_counter()
            if k == 0:
                obj = _ours(law, model, rotors)
                if spec.get("seed_norm"):  # σ̄ given (benchmark shortcut, per-trial time only)
                    obj.operator(N)._norm = spec["seed_norm"]
            res = obj.update(u, e, y, {"u_total": s})
            times.append(time.perf_counter() - start)
            for key, val in zip("UEYSO", (u, e, y, s, res.u), strict=True):
                seq[key].append(val)
            steps.append(np.nan if res.step is None else res.step)
            # The next trial on the linear models: G Δu by the law's own operator (no
            # memory of the harness's own), G_s Δu (relative degree 0) by a simulation.
            du = res.u - u
            Gdu = obj.operator(N).matvec(du)
            u, e, y, s = res.u, e - Gdu, y + Gdu, s + mu.simulate(du)[1]
        out["peak_rss_mb"], out["peak_rss_delta_mb"] = _rss_mb(), _rss_mb() - rss0
        out["info"] = {"step": res.step, "method": res.info.get("method"), "status": res.status}
        arrays = {k: np.array(v) for k, v in seq.items()}
        arrays["steps"] = np.array(steps)
        if law == "constrained_norm_optimal" and spec.get("check"):
            tight = _ours(law, model, rotors, TIGHT).update(
                arrays["U"][0], d["e0"], d["y0"], {"u_total": d["s0"]}
            )
            arrays["tight"] = tight.u - arrays["U"][0]
        np.savez(spec["arrays"], **arrays)
        make = lambda: _ours(law, model, rotors)  # noqa: E731
        first = (np.zeros((3, N)), d["e0"], d["y0"], {"u_total": d["s0"]})
    else:
        seq = dict(np.load(spec["sequence"]))
        make = _dense(law, model, mu, rotors)
        outs, times = [], []
        rss0 = _rss_mb()
        for k in range(R + 1):
            start = time.perf_counter()
            if k == 0:
                obj = make(N)
            args = (seq["U"][k], seq["E"][k], seq["Y"][k], seq["S"][k])
            outs.append(obj.update(*args)[0])
            times.append(time.perf_counter() - start)
        out["peak_rss_mb"], out["peak_rss_delta_mb"] = _rss_mb(), _rss_mb() - rss0
        arrays = {"O": np.array(outs), "beta": np.array(getattr(obj, "beta", np.nan))}
        if "tight" in seq:
            check = obj.exact_on_active_set(seq["tight"], seq["E"][0], seq["S"][0])
            arrays["exact"] = check.pop("x").reshape(N, 3).T
            out["check"] = check
        np.savez(spec["arrays"], **arrays)
        make = lambda: _dense(law, model, mu, rotors)(N)  # noqa: E731
        first = (seq["U"][0], seq["E"][0], seq["Y"][0], seq["S"][0])
    out["first_s"], out["trial_s"] = times[0], float(np.median(times[1:])) if R else None
    out["trial_times_s"] = times[1:]
    if times[0] < spec["tracemalloc_below_s"] and not spec.get("seed_norm"):
        tracemalloc.start()
        obj = make()
        obj.update(*first)
        out["tracemalloc_peak_mb"] = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
    return out


def _sim_case(spec: dict) -> dict:
    from ilc_opt.models.hummingbird import HummingbirdParams, mixer_matrix

    from ..hummingbird_setup import bench
    from . import dense as bl

    d = dict(np.load(spec["system"]))
    N, R, ref = int(d["N"]), spec["repeats"], d["reference"]
    v = 1e-3 * np.sin(np.linspace(0, 20, N))[None, :] * np.array([[1.0], [-1.0], [0.5]])
    times, rss0 = [], _rss_mb()
    if spec["impl"] == "ours":
        for k in range(R + 1):
            start = time.perf_counter()
            if k == 0:
                plant = bench(_setup(N), ref)
            trial = plant.run(v)
            times.append(time.perf_counter() - start)
        res = {"y": trial.y, **{k: trial.signals[k] for k in ("u_total", "rotor_speeds")}}
    else:
        setup, params = _setup(N), HummingbirdParams()
        pid = setup.pid(params)
        M = mixer_matrix(params)
        conf = {
            "params": {k: getattr(params, k) for k in ("Ixx", "Iyy", "Izz", "Jp", "thrust")},
            "mixer": M,
            "mixer_inv": np.linalg.inv(M),
            "kp": pid.kp,
            "ki": pid.ki,
            "kd": pid.kd,
            "dt": pid.dt,
            "tf": pid.tf,
            "substeps": 4,
        }
        conf["params"].update(omega_min=params.omega_min, omega_max=params.omega_max)
        for _ in range(R + 1):
            start = time.perf_counter()
            res = bl.python_loop_trial(conf, ref, v)
            times.append(time.perf_counter() - start)
    np.savez(spec["arrays"], **res)
    return {
        "first_s": times[0],
        "trial_s": float(np.median(times[1:])) if R else None,
        "trial_times_s": times[1:],
        "peak_rss_mb": _rss_mb(),
        "peak_rss_delta_mb": _rss_mb() - rss0,
    }


def _child(spec_path: str) -> None:
    spec = json.loads(Path(spec_path).read_text())
    result = _sim_case(spec) if spec["kind"] == "sim" else _law_case(spec)
    Path(spec["result"]).write_text(json.dumps(result))


# -- the parent: scheduling, comparison, report ------------------------------------------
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
            system = str(_write_system(N, folder))
            _, model, _, rotors = _load(Path(system))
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
                log(_row(law, N, entry))
            doc["simulation"][str(N)] = _simulation(
                N, {**base, "kind": "sim"}, budget, folder, last
            )
            log(_sim_row(N, doc["simulation"][str(N)]))
    doc["targets"] = _targets(doc)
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


# -- targets and the table ---------------------------------------------------------------
def _get(doc, law, N, *path):
    node = doc["laws"].get(law, {}).get(str(N), {})
    for p in path:
        node = node.get(p) if isinstance(node, dict) else None
    return node


def _targets(doc: dict) -> list[dict]:
    out = []

    def add(what, target, value, ok, note=""):
        met = None if value is None else bool(ok(value))
        out.append({"what": what, "target": target, "measured": value, "met": met, "note": note})

    for law in ("gradient", "optimal_gain", "norm_optimal"):
        add(
            f"{law} per trial, N=2000",
            "≥ 5× dense",
            _get(doc, law, 2000, "ratio_trial"),
            lambda r: r >= 5,
        )
        add(
            f"{law} first update, N=2000",
            "≥ 100× dense",
            _get(doc, law, 2000, "ratio_first"),
            lambda r: r >= 100,
        )
    law = "constrained_norm_optimal"
    for kind in ("first", "trial"):
        ratio = _get(doc, law, 2000, f"ratio_{kind}")
        note = ""
        est = _get(doc, law, 2000, f"dense_estimated_{kind}_s")
        if ratio is None and est:
            ours = _get(doc, law, 2000, "ours", f"{kind}_s")
            ratio = est / ours if ours else None
            power = 3 if kind == "first" else 2
            note = (
                f"ESTIMATED: dense not run, {est:.0f} s scaled by N^{power} from the "
                "largest size run"
            )
        add(f"{law} {kind}, N=2000", "≥ 50× dense", ratio, lambda r: r >= 50, note)
    for law in ("gradient", "optimal_gain", "norm_optimal"):
        add(
            f"{law} per trial, N=100000",
            "≤ 0.2 s",
            _get(doc, law, 100_000, "ours", "trial_s"),
            lambda t: t <= 0.2,
        )
        add(
            f"{law} peak memory, N=100000",
            "≤ 1 GB (process peak RSS)",
            _get(doc, law, 100_000, "ours", "peak_rss_mb"),
            lambda mb: mb <= 1024,
        )
    sim = doc["simulation"].get("400", {})
    add(
        "nonlinear trial, N=400",
        "≥ 10× per-step Python loop",
        sim.get("ratio_trial"),
        lambda r: r >= 10,
    )
    return out


def _t(v) -> str:
    if v is None:
        return "—"
    return f"{v * 1e3:.3g} ms" if v < 1 else f"{v:.3g} s"


def _x(v) -> str:
    return "—" if v is None else f"{v:.3g}×"


def _mb(case: dict) -> str:
    v = case.get("peak_rss_delta_mb")
    return "—" if v is None else f"{v:.0f}"


HEAD = (
    f"{'law':<25}{'N':>7} │{'ours/trial':>11}{'dense/trial':>12}{'ratio':>8} │{'ours/1st':>10}"
    f"{'dense/1st':>11}{'ratio':>8} │{'MB ours':>8}{'dense':>7} │{'rel diff':>9}"
)


def _row(law: str, N: int, e: dict) -> str:
    o, d = e["ours"], e["dense"]
    diff = e.get("max_rel_diff")
    return (
        f"{law:<25}{N:>7} │{_t(o.get('trial_s')):>11}{_t(d.get('trial_s')):>12}"
        f"{_x(e.get('ratio_trial')):>8} │{_t(o.get('first_s')):>10}{_t(d.get('first_s')):>11}"
        f"{_x(e.get('ratio_first')):>8} │{_mb(o):>8}{_mb(d):>7} │"
        f"{'—' if diff is None else f'{diff:.1e}':>9}"
    )


def _sim_row(N: int, e: dict) -> str:
    o, p = e["ours"], e["python_loop"]
    diff = e.get("max_rel_diff")
    return (
        f"{'nonlinear trial (sim)':<25}{N:>7} │{_t(o.get('trial_s')):>11}"
        f"{_t(p.get('trial_s')):>12}{_x(e.get('ratio_trial')):>8} │{_t(o.get('first_s')):>10}"
        f"{_t(p.get('first_s')):>11}{_x(e.get('ratio_first')):>8} │{_mb(o):>8}{_mb(p):>7} │"
        f"{'—' if diff is None else f'{diff:.1e}':>9}"
    )


def report(doc: dict) -> str:
    """The table (ratios are dense / ours: > 1 means ours is faster), notes and targets."""
    lines = [HEAD, "─" * len(HEAD)]
    notes = []
    for law, sizes in doc["laws"].items():
        for N, e in sizes.items():
            lines.append(_row(law, int(N), e))
            for who in ("ours", "dense"):
                why = e[who].get("skipped") or e[who].get("first_skipped")
                if why:
                    notes.append(f"  {law}, N={N}, {who}: {why}")
    for N, e in doc["simulation"].items():
        lines.append(_sim_row(int(N), e))
        for who in ("ours", "python_loop"):
            if e[who].get("skipped"):
                notes.append(f"  simulation, N={N}, {who}: {e[who]['skipped']}")
    lines += [
        "",
        "sim row: 'dense' = the per-step Python RK4 loop; MB = peak RSS above start",
        *(["notes:", *notes] if notes else []),
        "",
        "targets (issue 4):",
    ]
    for t in doc["targets"]:
        verdict = {True: "met", False: "MISSED", None: "not measured"}[t["met"]]
        if t["note"].startswith("ESTIMATED") and t["met"] is not None:
            verdict += " (estimated)"
        val = t["measured"]
        shown = "—" if val is None else f"{val:.3g}"
        note = f"  ({t['note']})" if t["note"] else ""
        lines.append(f"  {t['what']:<44} {t['target']:<28} {shown:>9}  {verdict}{note}")
    lines.append(f"total run time: {doc['total_time_s']:.0f} s")
    return "\n".join(lines)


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
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "bench.json"
    path.write_text(json.dumps(doc, indent=2, default=float) + "\n")
    print(f"wrote {path}")
    return 0


COMMAND = Command(
    help="time the update laws and the nonlinear trial against the dense lifted baseline",
    add_arguments=_add_arguments,
    run=_run,
)
#: ``ilc-opt bench``: the deprecated name of ``ilc-opt benchmark``.
BENCH = deprecated(COMMAND, "benchmark")

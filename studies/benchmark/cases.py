"""One case of the benchmark (a law, a simulation or the GEMM rate × size × implementation).

``python -m ilc_opt.studies.benchmark SPEC`` runs :func:`child` in a process of
its own, started by :mod:`ilc_opt.studies.benchmark.run` with the BLAS thread
counts already in its environment (so they hold before NumPy loads). What is
timed and what is not:

- every import (ilc-opt, CasADi, the QP backends, SciPy's solvers) and the
  loading of the system happen before the first clock starts;
- ``build_s``: the law's constructor; ``first_s``: its first update (the
  one-off work a law defers to it, e.g. ``σ̄(G)`` or the Riccati gains);
  ``trial_s``: the median of the ``repeats`` updates after it;
- between updates the harness computes the next trial on the linear models
  (outside every clock, and outside the law's memory);
- memory, in a second pass: ``law_peak_mb`` is tracemalloc's peak during the
  law's own calls (constructor and two updates) above what was allocated
  before it, ``harness_peak_mb`` the same for the harness's steps; tracemalloc
  sees Python's and NumPy's allocations only, so the process's peak RSS rise
  (``VmHWM``, which sees CasADi's and the solvers' C++ too) is kept beside it.
"""

from __future__ import annotations

import json
import resource
import time
import tracemalloc
from dataclasses import replace
from pathlib import Path

import numpy as np

from .system import load_system, paper_setup

__all__ = ["child", "gemm_case", "law_case", "sim_case"]

#: Settings of the untimed check solve of the constrained law (by PIQP, a second
#: backend): tight enough to find the active set to full accuracy.
TIGHT = {
    "eps_abs": 1e-10,
    "eps_rel": 1e-10,
    "eps_duality_gap_abs": 1e-12,
    "eps_duality_gap_rel": 1e-12,
}


def _rss_mb() -> float:
    """Peak RSS of this process image, MB. Linux's ``ru_maxrss`` keeps the high-water
    mark of the parent at ``exec``, so ``VmHWM`` (reset at ``exec``) is read instead
    where ``/proc`` has it."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # kB on Linux


def _imports() -> None:
    """Everything a case may load lazily, loaded before any clock starts."""
    import casadi  # noqa: F401
    import piqp  # noqa: F401
    import qpsolvers  # noqa: F401
    import scipy.linalg
    import scipy.optimize
    import scipy.sparse.linalg  # noqa: F401

    import ilc_opt  # noqa: F401


def _ours(law: str, model, rotors, settings=None):
    """Our law ``law`` by :func:`~ilc_opt.make_law`, with the paper study's hyper-parameters
    (the constrained law with the rotor-speed limits alone: no smoothness weight, no
    nonlinear prediction, as the dense baseline poses it). ``settings``: PIQP's, for the
    untimed check solve by a second backend (:data:`TIGHT`); else the law's default backend."""
    import ilc_opt as ilc

    setup = replace(paper_setup(1), rotor_smoothness=0.0)
    hyper = setup.hyper_for(law, model, rotors)
    if law == "constrained_norm_optimal" and settings is not None:
        hyper["solver"], hyper["solver_settings"] = "piqp", settings
    return ilc.make_law(law, model, **hyper)


def _dense(law: str, impl: str, model, mu, rotors):
    from ilc_opt.qp.solve import solver_settings

    from . import dense as bl

    setup = paper_setup(1)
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
        "settings": solver_settings("piqp", None),
        "sigma": "svd" if impl == "dense_svd" else "circulant",
    }
    cls = {
        "gradient": bl.DenseGradient,
        "optimal_gain": bl.DenseOptimalGain,
        "norm_optimal": bl.DenseNormOptimal,
        "constrained_norm_optimal": bl.DenseConstrainedNormOptimal,
    }[law]
    return lambda N: cls(system, N)


class _Ours:
    """ilc-opt's law in the harness: ``update`` returns the next input, ``step`` the next trial."""

    def __init__(self, law, model, mu, rotors, d, N, settings=None):
        self.make = lambda: _ours(law, model, rotors, settings)
        self.mu, self.N = mu, N
        self.trial = (np.zeros((3, N)), d["e0"], d["y0"], d["s0"])

    def update(self, obj, k):
        u, e, y, s = self.trial
        return obj.update(u, e, y, {"u_total": s})

    def step(self, obj, res):
        """The next trial on the linear models: ``G Δu`` by the law's own operator,
        ``G_s Δu`` by a simulation."""
        u, e, y, s = self.trial
        du = res.u - u
        Gdu = obj.operator(self.N).matvec(du)
        self.trial = (res.u, e - Gdu, y + Gdu, s + self.mu.simulate(du)[1])


class _Dense:
    """A dense baseline replaying the trials ilc-opt's law saw (``sequence``)."""

    def __init__(self, law, impl, model, mu, rotors, seq, N):
        build = _dense(law, impl, model, mu, rotors)
        self.make = lambda: build(N)
        self.seq = seq

    def update(self, obj, k):
        k = min(k, len(self.seq["U"]) - 1)
        return obj.update(self.seq["U"][k], self.seq["E"][k], self.seq["Y"][k], self.seq["S"][k])

    def step(self, obj, res):
        pass


def _timed(runner, repeats: int):
    """Build, first update and ``repeats`` more, each timed alone; the results too."""
    start = time.perf_counter()
    obj = runner.make()
    build = time.perf_counter() - start
    times, results = [], []
    for k in range(repeats + 1):
        start = time.perf_counter()
        res = runner.update(obj, k)
        times.append(time.perf_counter() - start)
        results.append(res)
        runner.step(obj, res)
    return obj, build, times, results


def _memory(runner) -> dict:
    """tracemalloc's peaks: the law's calls (build, two updates) and the harness's steps."""
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    law = harness = 0
    obj = runner.make()
    law = tracemalloc.get_traced_memory()[1] - base
    for k in range(2):
        now = tracemalloc.get_traced_memory()[0]
        tracemalloc.reset_peak()
        res = runner.update(obj, k)
        law = max(law, tracemalloc.get_traced_memory()[1] - base)
        tracemalloc.reset_peak()
        runner.step(obj, res)
        harness = max(harness, tracemalloc.get_traced_memory()[1] - now)
    tracemalloc.stop()
    return {"law_peak_mb": law / 2**20, "harness_peak_mb": harness / 2**20}


def law_case(spec: dict) -> dict:
    """Time one law (ours or a dense baseline) at one size; write its updates' arrays."""
    _imports()
    d, model, mu, rotors = load_system(Path(spec["system"]))
    N, law, R, impl = int(d["N"]), spec["law"], spec["repeats"], spec["impl"]
    out: dict = {}
    if impl == "ours":
        runner = _Ours(law, model, mu, rotors, d, N)
        seq = {k: [] for k in "UEYS"}
        trials = []
        inner = runner.update

        def update(obj, k):  # records the trial each update saw
            trials.append(runner.trial)
            return inner(obj, k)

        runner.update = update
    else:
        runner = _Dense(law, impl, model, mu, rotors, dict(np.load(spec["sequence"])), N)
    rss0 = _rss_mb()
    obj, build, times, results = _timed(runner, R)
    out["peak_rss_mb"], out["peak_rss_delta_mb"] = _rss_mb(), _rss_mb() - rss0
    arrays = {"O": np.array([r.u if hasattr(r, "u") else r[0] for r in results])}
    if impl == "ours":
        for trial in trials:
            for key, val in zip("UEYS", trial, strict=True):
                seq[key].append(val)
        arrays.update({k: np.array(v) for k, v in seq.items()})
        arrays["betas"] = np.array([np.nan if r.beta is None else r.beta for r in results])
        qps = [r.info.get("qp") for r in results]
        out["qp_iterations"] = [q.iterations for q in qps if q is not None]
        if law == "constrained_norm_optimal" and spec.get("check"):
            tight = _ours(law, model, rotors, TIGHT).update(
                arrays["U"][0], d["e0"], d["y0"], {"u_total": d["s0"]}
            )
            arrays["tight"] = tight.u - arrays["U"][0]
    else:
        arrays["beta"] = np.array(getattr(obj, "beta", np.nan))
        if getattr(obj, "iterations", None):
            out["qp_iterations"] = obj.iterations
        if "tight" in runner.seq:
            check = obj.exact_on_active_set(
                runner.seq["tight"], runner.seq["E"][0], runner.seq["S"][0]
            )
            arrays["exact"] = check.pop("x").reshape(N, 3).T
            out["check"] = check
    np.savez(spec["arrays"], **arrays)
    out["build_s"], out["first_s"] = build, times[0]
    out["trial_s"] = float(np.median(times[1:])) if R else None
    out["trial_times_s"] = times[1:]
    if build + sum(times[:2]) < spec.get("memory_below_s", 30.0):
        if impl == "ours":
            runner = _Ours(law, model, mu, rotors, d, N)
        out.update(_memory(runner))
    else:
        out["memory_note"] = "tracemalloc pass skipped (the law's run is too long)"
    return out


def sim_case(spec: dict) -> dict:
    """The nonlinear trial (ours, or the per-step Python loop) or ``LinearModel.simulate``."""
    from ilc_opt.models.hummingbird import HummingbirdParams, mixer_matrix

    from ..hummingbird_setup import bench
    from . import dense as bl

    _imports()
    d = dict(np.load(spec["system"]))
    N, R, ref = int(d["N"]), spec["repeats"], d["reference"]
    v = 1e-3 * np.sin(np.linspace(0, 20, N))[None, :] * np.array([[1.0], [-1.0], [0.5]])
    times, rss0, out = [], _rss_mb(), {}
    if spec["impl"] == "linear":
        _, _, mu, _ = load_system(Path(spec["system"]))
        tracemalloc.start()
        start = time.perf_counter()
        mu.simulate(v)
        times.append(time.perf_counter() - start)
        out["law_peak_mb"] = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
        for _ in range(R):
            start = time.perf_counter()
            res = dict(zip(("x", "y"), mu.simulate(v), strict=True))
            times.append(time.perf_counter() - start)
    elif spec["impl"] == "ours":
        plant = bench(paper_setup(N), ref)
        for _ in range(R + 1):
            start = time.perf_counter()
            trial = plant.run(v)
            times.append(time.perf_counter() - start)
        res = {"y": trial.y, **{k: trial.signals[k] for k in ("u_total", "rotor_speeds")}}
    else:
        setup, params = paper_setup(N), HummingbirdParams()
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
        **out,
        "first_s": times[0],
        "trial_s": float(np.median(times[1:])) if R else None,
        "trial_times_s": times[1:],
        "peak_rss_mb": _rss_mb(),
        "peak_rss_delta_mb": _rss_mb() - rss0,
    }


def gemm_case(spec: dict) -> dict:
    """The machine's dense matrix-product rate (flop/s) at the case's BLAS threads.

    The median of five products of two ``n × n`` matrices (``2 n³`` flops each):
    the rate the benchmark's flop estimates ("limit") are divided by.
    """
    n = int(spec.get("n", 1000))
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((n, n)), rng.standard_normal((n, n))
    a @ b  # warm up
    times = []
    for _ in range(5):
        start = time.perf_counter()
        a @ b
        times.append(time.perf_counter() - start)
    return {"flops_per_s": 2 * n**3 / float(np.median(times)), "n": n}


def child(spec_path: str) -> None:
    spec = json.loads(Path(spec_path).read_text())
    kind = spec["kind"]
    result = {"sim": sim_case, "law": law_case, "gemm": gemm_case}[kind](spec)
    Path(spec["result"]).write_text(json.dumps(result))

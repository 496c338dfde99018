"""The compiled-step cache on disk, seen from processes: reuse, refusal, concurrency, eviction.

Each process runs one small recursion through :class:`~ilc_opt._jit.Chunked` and reports
what it did from the counters the code keeps (:data:`ilc_opt._jit.STATS`: compiles and
loads; :data:`ilc_opt.io.cache.STATS`: hits, refusals, ...), never from timing. Its outputs
are compared with a plain numpy loop of the same recursion.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time

import casadi as ca
import numpy as np
import pytest

from ilc_opt import _jit
from ilc_opt._jit import build
from ilc_opt.io import cache

pytestmark = pytest.mark.skipif(not _jit.compiler_available(), reason="no C compiler")

A = np.array([[0.9, 0.2], [-0.1, 0.7]])
B = np.array([1.0, 0.5])
N = 40

SCRIPT = textwrap.dedent(
    """
    import json, sys, time
    from pathlib import Path
    import casadi as ca
    import numpy as np
    from ilc_opt import _jit
    from ilc_opt.io import cache
    mode, gain = sys.argv[1], float(sys.argv[2])
    if len(sys.argv) > 3:  # a barrier: start compiling together with the other process
        me, other = Path(sys.argv[3]), Path(sys.argv[4])
        me.touch()
        while not other.exists():
            time.sleep(0.001)
    x, a = ca.SX.sym("x", 2), ca.SX.sym("a")
    A = ca.DM([[0.9, 0.2], [-0.1, 0.7]])
    step = ca.Function("lin", [x, a], [ca.mtimes(A, x) + gain * ca.DM([1.0, 0.5]) * a,
                                       ca.sin(x[0]) * a])
    run = _jit.Chunked(step, chunk=16, compile_after=-1 if mode == "compile" else None)
    xs, y = run([np.linspace(-1, 1, 40).reshape(40, 1)], 40, np.zeros(2))
    print(json.dumps({"compiled": run.compiled, "jit": dict(_jit.STATS),
                      "disk": dict(cache.STATS), "x": xs.tolist(), "y": y.tolist()}))
    """
)


def reference(gain: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """States after each sample and outputs, by a numpy loop."""
    u = np.linspace(-1, 1, N)
    x, xs, ys = np.zeros(2), [], []
    for t in range(N):
        ys.append(np.sin(x[0]) * u[t])
        x = A @ x + gain * B * u[t]
        xs.append(x)
    return np.array(xs), np.array(ys).reshape(N, 1)


def start(folder, mode: str, gain: float = 1.0, *barrier) -> subprocess.Popen:
    env = {**os.environ, "ILC_OPT_CACHE": str(folder)}
    env.pop("ILC_OPT_JIT", None)
    args = [sys.executable, "-c", SCRIPT, mode, str(gain), *map(str, barrier)]
    return subprocess.Popen(args, env=env, stdout=subprocess.PIPE, text=True)


def finish(proc: subprocess.Popen) -> dict:
    out, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0
    report = json.loads(out)
    xs, ys = reference()
    np.testing.assert_allclose(report["x"], xs, rtol=0, atol=1e-12)
    np.testing.assert_allclose(report["y"], ys, rtol=0, atol=1e-12)
    return report


def run(folder, mode: str) -> dict:
    return finish(start(folder, mode))


def libraries(folder) -> list:
    return sorted((folder / "jit").glob("*.so"))


def test_a_second_process_loads_what_the_first_compiled(tmp_path):
    first = run(tmp_path, "compile")
    assert first["compiled"] and first["jit"] == {"compiled": 1}
    assert first["disk"]["stored"] == 1 and len(libraries(tmp_path)) == 1
    # default threshold, 40 samples: compiled only because this machine has it
    second = run(tmp_path, "default")
    assert second["compiled"] and second["jit"] == {"loaded": 1}
    assert second["disk"] == {"hit": 1}
    assert second["x"] == first["x"] and second["y"] == first["y"]


def test_a_cold_cache_and_a_short_trial_interpret(tmp_path):
    report = run(tmp_path, "default")
    assert not report["compiled"] and report["jit"] == {} and not (tmp_path / "jit").exists()


def test_a_corrupted_library_is_refused_and_compiled_again(tmp_path):
    run(tmp_path, "compile")
    (lib,) = libraries(tmp_path)
    data = bytearray(lib.read_bytes())
    data[len(data) // 2] ^= 0xFF
    lib.write_bytes(bytes(data))
    # refused, never loaded: this process runs on interpreted (its results checked in
    # finish()) while it compiles the step again, and stores it before it exits
    again = run(tmp_path, "default")
    assert again["disk"]["refused"] == 1 and again["jit"].get("loaded", 0) == 0
    (new,) = libraries(tmp_path)  # the refused file deleted, the new one kept
    assert new.read_bytes() != bytes(data)
    later = run(tmp_path, "default")
    assert later["compiled"] and later["jit"] == {"loaded": 1} and later["disk"] == {"hit": 1}


def test_two_processes_compiling_one_step_at_once(tmp_path):
    flags = tmp_path / "one", tmp_path / "two"
    procs = [start(tmp_path, "compile", 1.0, *flags), start(tmp_path, "compile", 1.0, *flags[::-1])]
    reports = [finish(p) for p in procs]
    assert [r["jit"] for r in reports] == [{"compiled": 1}, {"compiled": 1}]
    assert [r["disk"]["stored"] for r in reports] == [1, 1]
    later = run(tmp_path, "default")
    assert later["jit"] == {"loaded": 1} and later["disk"] == {"hit": 1}
    assert not [p for p in (tmp_path / "jit").iterdir() if p.name.startswith(".")]


def _step(gain: float) -> ca.Function:
    x, a = ca.SX.sym("x", 2), ca.SX.sym("a")
    f = ca.mtimes(ca.DM(A), x) + gain * ca.DM(B) * a
    return ca.Function("lin", [x, a], [f, ca.sin(x[0]) * a])


def _run_in_process(gain: float, **kw) -> _jit.Chunked:
    run = _jit.Chunked(_step(gain), chunk=16, **kw)
    xs, ys = run([np.linspace(-1, 1, N).reshape(N, 1)], N, np.zeros(2))
    ref = reference(gain)
    np.testing.assert_allclose(xs, ref[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ys, ref[1], rtol=0, atol=1e-12)
    return run


@pytest.fixture
def fresh(tmp_path, monkeypatch):
    """An empty disk cache and no chunk in memory."""
    monkeypatch.setenv("ILC_OPT_CACHE", str(tmp_path))
    monkeypatch.delenv("ILC_OPT_JIT", raising=False)
    _jit.clear_cache()
    yield tmp_path
    _jit.clear_cache()


def test_a_tiny_budget_keeps_only_the_most_recently_used(fresh, monkeypatch):
    monkeypatch.setattr(_jit, "DISK_BYTES", 1)
    compiled = _jit.STATS["compiled"]
    first = _run_in_process(1.0, compile_after=-1)
    (lib1,) = libraries(fresh)
    _run_in_process(2.0, compile_after=-1)
    (lib2,) = libraries(fresh)
    assert lib2 != lib1 and not lib1.exists() and _jit.STATS["compiled"] == compiled + 2
    _jit.clear_cache()
    again = _run_in_process(1.0)  # evicted: not on disk any more, so not compiled at once
    assert first.compiled and not again.compiled


def test_a_used_library_outlives_an_older_unused_one(fresh, monkeypatch):
    _run_in_process(1.0, compile_after=-1)
    (lib1,) = libraries(fresh)
    _run_in_process(2.0, compile_after=-1)
    (lib2,) = set(libraries(fresh)) - {lib1}
    os.utime(lib1, (1.0e9, 1.0e9))  # gain 1 the older
    os.utime(lib2, (1.1e9, 1.1e9))
    _jit.clear_cache()
    loaded = _jit.STATS["loaded"]
    _run_in_process(1.0)  # loads gain 1 from disk: touched, now the most recent
    assert _jit.STATS["loaded"] == loaded + 1 and lib1.stat().st_mtime > 1.1e9
    size = max(lib1.stat().st_size, lib2.stat().st_size)
    monkeypatch.setattr(_jit, "DISK_BYTES", 2 * size + 100)
    _run_in_process(3.0, compile_after=-1)
    assert lib1.exists() and not lib2.exists() and len(libraries(fresh)) == 2


def test_prefetch_compiles_in_the_background_what_the_call_then_uses(fresh):
    run = _jit.Chunked(_step(1.0), chunk=16, compile_after=100)
    compiled = _jit.STATS["compiled"]
    run.prefetch(100)  # a call of 100 samples would not compile: nothing is started
    assert not (fresh / "jit").exists()
    run.prefetch(101)
    for _ in range(1200):  # the compile runs with no call waiting for it
        if libraries(fresh):
            break
        time.sleep(0.05)
    assert len(libraries(fresh)) == 1 and _jit.STATS["compiled"] == compiled + 1
    xs, ys = run([np.linspace(-1, 1, N).reshape(N, 1)], N, np.zeros(2), planned=101)
    assert run.compiled and _jit.STATS["compiled"] == compiled + 1  # the prefetched one
    ref = reference()
    np.testing.assert_allclose(xs, ref[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ys, ref[1], rtol=0, atol=1e-12)


@pytest.mark.parametrize("reverse", [False, True])
def test_a_call_switches_to_the_compiled_chunk_when_it_is_ready(fresh, monkeypatch, reverse):
    """Interpreted chunks (99 samples) run while the compile runs, the compiled ones (150)
    from the first chunk after it is ready: the same numbers as the interpreter's alone."""
    checks = []

    def ready(self):  # not ready when started and before the first chunk, then compiled
        checks.append(self)
        return len(checks) > 2 and self._compiled.wait(600)

    monkeypatch.setattr(build.Build, "ready", ready)
    x = np.linspace(-1, 1, 400).reshape(400, 1)
    step = _step(1.0)
    run = _jit.Chunked(step, chunk=150, compile_after=10)
    mixed = run([x], 400, np.zeros(2), reverse=reverse)
    assert run.compiled and run.size == 150 and len(checks) == 3
    plain = _jit.Chunked(step, chunk=150, jit=False)([x], 400, np.zeros(2), reverse=reverse)
    for a, b in zip(mixed, plain, strict=True):
        np.testing.assert_array_equal(a, b)


def test_ilc_opt_jit_0_reads_and_writes_nothing(fresh, monkeypatch):
    _run_in_process(1.0, compile_after=-1)
    before = {p.name: p.stat().st_mtime_ns for p in (fresh / "jit").iterdir()}
    counts = dict(cache.STATS)
    monkeypatch.setenv("ILC_OPT_JIT", "0")
    _jit.clear_cache()
    assert not _run_in_process(1.0).compiled  # on disk, but the interpreter is forced
    assert not _run_in_process(2.0, compile_after=-1).compiled
    forced = _run_in_process(3.0, jit=True, compile_after=-1)  # asked for: compiled, not kept
    assert forced.compiled
    assert {p.name: p.stat().st_mtime_ns for p in (fresh / "jit").iterdir()} == before
    assert dict(cache.STATS) == counts


def test_an_unwritable_cache_still_compiles(fresh, monkeypatch):
    (fresh / "jit").write_text("a file where the folder should be")
    assert _run_in_process(1.0, compile_after=-1).compiled

"""The bench workflow end to end: ilc-opt init / step / status / export on a simulated bench.

The bench is a :class:`~ilc_opt.LinearPlant` of the model the law trusts, so the
CLI must reproduce :func:`~ilc_opt.run_trials` number for number. Steps are
killed at every write, in-process and with ``os._exit`` in a subprocess, and
the store must be left in its last complete state, the step repeatable.
"""

from __future__ import annotations

import fcntl
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import tomllib
import uuid
from pathlib import Path

import numpy as np
import pytest

from ilc_opt import DivergenceGuard, History, LinearPlant, SolverError, run_trials
from ilc_opt._imports import import_object
from ilc_opt.cli import main
from ilc_opt.experiment import Experiment
from ilc_opt.io.csv import read_signals, write_signals
from ilc_opt.laws import make_law

ROOT = Path(__file__).resolve().parents[2]
N, DT = 25, 0.05

RIG = """
import numpy as np
from ilc_opt import LinearModel


def model(scale=1.0, dt=0.05):
    A = [[0.9, 0.1, 0, 0], [-0.1, 0.8, 0, 0.05], [0, 0, 0.7, 0.2], [0, 0, -0.2, 0.85]]
    B = scale * np.array([[1.0, 0], [0.5, 0.2], [0, 1.0], [0.1, 0.3]])
    C = [[1.0, 0, 0.2, 0], [0, 0.3, 1.0, 0]]
    return LinearModel(A, B, C, None, dt, input_names=["u_a", "u_b"], output_names=["y_a", "y_b"])


def not_a_model():
    return "a string"


def continuous():
    return LinearModel([[-1.0]], [[1.0]], [[1.0]])


def broken():
    raise RuntimeError("the rig is not connected\\nsecond line")


def cost(e, u, u_prev):
    import casadi as ca

    return 100 * ca.sumsqr(e) + 0.01 * ca.sumsqr(u - u_prev)
"""

NORM_OPTIMAL = 'name = "norm_optimal"\nQ = 100.0\nR = 0.01\n'
WARM_STARTED = 'name = "constrained_norm_optimal"\nQ = 100.0\nR = 0.01\nu_max = 2.0\n'


class Bench:
    """A folder with a rig module, a reference and a TOML file, and the simulated bench."""

    def __init__(self, folder: Path, law: str = NORM_OPTIMAL, top: str = "", model: str = ""):
        self.folder = folder
        self.module = f"rig_{uuid.uuid4().hex[:10]}"  # one module name per folder
        (folder / f"{self.module}.py").write_text(RIG)
        self.model = import_object(f"{self.module}:model", "factory", folder)()
        t = DT * np.arange(1, N + 1)
        self.reference = np.vstack([np.sin(2 * np.pi * t / (N * DT)), 0.5 * (t > 0.4)])
        write_signals(
            folder / "reference.csv", self.reference, ["y_a", "y_b"], dt=DT, first_index=1
        )
        disturbance = 0.05 * np.vstack([np.cos(3 * t), np.ones(N)])
        self.plant = LinearPlant(self.model, offset=disturbance)
        self.toml = folder / "experiment.toml"
        self.write(law, top, model)
        self.exp = folder / "EXP"

    def write(self, law: str = NORM_OPTIMAL, top: str = "", model: str = "") -> Path:
        model = model or f'factory = "{self.module}:model"\nkwargs = {{ dt = {DT} }}\n'
        text = f'dt = {DT}\nreference = "reference.csv"\n{top}\n[model]\n{model}\n[law]\n{law}'
        self.toml.write_text(text)
        return self.toml

    def trial(self, name: str = "measured.csv") -> Path:
        """Run the store's next input on the bench; write the log like a logger would."""
        exp = Experiment(self.exp)
        u = read_signals(exp.next_input, exp.input_names, N, dt=DT)
        out = self.folder / name
        write_signals(out, self.plant.run(u).y, ["y_a", "y_b"], dt=DT, first_index=1)
        return out


def edited(module, function):
    """``function`` as if written into ``module`` (an edit of the user's file), so that it is
    defined in the experiment's folder, where a factory must be."""
    function.__module__ = module.__name__
    return function


def cli(*args) -> int:
    return main([str(a) for a in args])


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def listed(folder: Path) -> dict[str, bytes]:
    """The files state.json lists, with their bytes (what counts in the store)."""
    files = json.loads((folder / "state.json").read_text())["files"]
    return {rel: (folder / rel).read_bytes() for rel in files}


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.fixture
def bench(tmp_path) -> Bench:
    return Bench(tmp_path)


# -- the workflow against run_trials ----------------------------------------------------
@pytest.mark.parametrize(
    "law",
    [
        NORM_OPTIMAL,
        'name = "gradient"\n',
        'name = "constrained_norm_optimal"\nQ = 100.0\nR = 0.01\nu_max = 0.8\ndu_max = 0.3\n',
    ],
    ids=["norm_optimal", "gradient", "constrained_norm_optimal"],
)
def test_cli_reproduces_run_trials(bench, law, capsys):
    bench.write(law)
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    trials = 5
    for k in range(1, trials + 1):
        assert cli("step", bench.exp, bench.trial()) == 0
        assert f"trial {k} recorded" in capsys.readouterr().out
    hyper = tomllib.loads(law)
    name = hyper.pop("name")
    expected = run_trials(
        bench.plant, make_law(name, bench.model, **hyper), bench.reference, trials + 1
    )
    exp = Experiment(bench.exp)
    history = exp.history()
    inputs = np.stack([exp.input(k) for k in range(1, trials + 2)])
    np.testing.assert_allclose(inputs, expected.inputs, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(history.error_norms, expected.error_norms[:trials], rtol=1e-9)
    np.testing.assert_allclose(
        history.predicted_error_norms, expected.predicted_error_norms[:trials], rtol=1e-7
    )
    norms = history.error_norms  # it learns, monotonically (down to a bound's optimum)
    assert np.all(np.diff(norms) <= 1e-12 * norms[0]) and norms[-1] < 0.5 * norms[0]
    assert cli("status", bench.exp) == 0
    out = capsys.readouterr().out
    assert "y_a" in out and f"next input (trial {trials + 1}" in out
    assert not (bench.exp / "convergence.png").exists()  # only with --figure
    assert cli("status", bench.exp, "--figure") == 0
    assert (bench.exp / "convergence.png").stat().st_size > 0
    assert cli("export", bench.exp, "--out", bench.folder / "h.npz") == 0
    loaded = History.load(bench.folder / "h.npz")
    np.testing.assert_array_equal(loaded.outputs, history.outputs)
    assert loaded.law == name and loaded.metadata["logs"][0]["trial"] == 1


def test_subprocess_workflow_and_one_line_errors(bench):
    def run(*args):
        return subprocess.run(
            [sys.executable, "-m", "ilc_opt.cli", *map(str, args)],
            capture_output=True,
            text=True,
            cwd=bench.folder,
        )

    done = run("init", "EXP", "--config", "experiment.toml")
    assert done.returncode == 0, done.stderr
    assert (bench.exp / "inputs" / "trial_0001.csv").is_file()
    done = run("step", "EXP", bench.trial())
    assert done.returncode == 0 and "trial 1 recorded" in done.stdout, done.stderr
    bad = bench.folder / "bad.csv"
    bad.write_text(corrupt(bench.trial("good.csv").read_text(), "nan"))
    before = snapshot(bench.exp)
    done = run("step", "EXP", bad)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert "bad.csv: row 4, column 3 ('y_b')" in done.stderr and snapshot(bench.exp) == before
    done = run("status", "EXP", "--figure")
    assert done.returncode == 0 and "convergence.png" in done.stdout, done.stderr
    code = (  # status alone reads the store: no law, no plotting, no CasADi or SciPy
        "import sys; from ilc_opt.cli import main; main(['status', 'EXP']); "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in "
        "('matplotlib', 'casadi', 'scipy') or m.startswith('ilc_opt.laws.')))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=bench.folder
    )
    loaded = done.stdout.strip().splitlines()[-1]
    assert loaded == "['ilc_opt.laws.base', 'ilc_opt.laws.registry', 'ilc_opt.laws.wrapper']", (
        loaded,
        done.stderr,
    )


# -- bad logs: exit 2, one line, the store byte for byte unchanged ----------------------------
def corrupt(text: str, kind: str) -> str:
    lines = text.splitlines()
    if kind == "short":
        lines = lines[:-1]
    elif kind == "long":
        lines = [*lines, lines[-1]]
    elif kind == "channel":
        lines = [",".join(c.split(",")[0] for c in lines)]  # only the time column
        lines = [line + ",0" for line in lines]
        lines[0] = "time,y_a"
    elif kind == "unknown":
        lines[0] = lines[0].replace("y_b", "y_c")
    elif kind in ("nan", "inf", "text"):
        cells = lines[3].split(",")
        cells[2] = {"nan": "nan", "inf": "-inf", "text": "n/a"}[kind]
        lines[3] = ",".join(cells)
    elif kind == "time":
        lines[1], lines[2] = lines[2], lines[1]
    elif kind == "empty":
        lines = []
    return "\n".join(lines) + ("\n" if lines else "")


@pytest.mark.parametrize(
    ("kind", "needle"),
    [
        ("short", "expected 25 samples"),
        ("long", "expected 25 samples"),
        ("channel", "missing ['y_b']"),
        ("unknown", "unknown channel 'y_c'"),
        ("nan", "row 4, column 3 ('y_b'): expected a finite number"),
        ("inf", "expected a finite number, got '-inf'"),
        ("text", "expected a number, got 'n/a'"),
        ("time", "row 2, column 1 ('time')"),
        ("empty", "empty file"),
    ],
)
def test_bad_logs_are_refused_and_change_nothing(bench, capsys, kind, needle):
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    assert cli("step", bench.exp, bench.trial()) == 0
    good = bench.trial("good.csv")
    bad = bench.folder / "bad.csv"
    bad.write_text(corrupt(good.read_text(), kind))
    capsys.readouterr()
    before = snapshot(bench.exp)
    assert cli("step", bench.exp, bad) == 2
    err = one_error_line(capsys)
    assert "bad.csv" in err and needle in err, err
    assert snapshot(bench.exp) == before
    assert cli("step", bench.exp, good) == 0  # the good log still goes in


def test_missing_log_is_one_line(bench, capsys):
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    before = snapshot(bench.exp)
    assert cli("step", bench.exp, bench.folder / "nope.csv") == 2
    assert "cannot read the log" in one_error_line(capsys)
    assert snapshot(bench.exp) == before


def test_duplicate_log_refused_unless_forced(bench, capsys):
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    log = bench.trial()
    assert cli("step", bench.exp, log) == 0
    capsys.readouterr()
    before = snapshot(bench.exp)
    assert cli("step", bench.exp, log) == 2
    assert "the same log as trial 1" in one_error_line(capsys)
    # the same numbers written differently (no time column) are the same log too
    copy = bench.folder / "copy.csv"
    y = read_signals(log, ["y_b", "y_a"], N, dt=DT, first_index=1)
    write_signals(copy, y, ["y_b", "y_a"])
    assert cli("step", bench.exp, copy) == 2
    assert snapshot(bench.exp) == before
    assert cli("step", bench.exp, log, "--force") == 0
    exp = Experiment(bench.exp)
    assert exp.trials == 2 and exp.logs[1]["forced"]


def test_a_held_lock_refuses_a_second_step(bench, capsys):
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    log = bench.trial()
    fd = os.open(bench.exp, os.O_RDONLY)  # the lock is the store folder's own flock
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        assert cli("step", bench.exp, log) == 2
    finally:
        os.close(fd)
    assert f"another step is running on {bench.exp}" in one_error_line(capsys)
    assert Experiment(bench.exp).trials == 0
    assert cli("step", bench.exp, log) == 0  # released with its holder, nothing to clean up


# -- a failing law: the store stays at the last good trial, the error recorded -----------------
def test_infeasible_law_leaves_the_last_good_trial(bench, capsys):
    bench.write(
        'name = "constrained_norm_optimal"\nQ = 100.0\nR = 0.01\n'
        "y_max = 2.0\nu_min = -0.5\nu_max = 0.5\n"
    )
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    assert cli("step", bench.exp, bench.trial()) == 0
    capsys.readouterr()
    before = listed(bench.exp)
    far = bench.folder / "far.csv"  # outputs far above y_max, the inputs cannot move enough
    write_signals(far, np.full((2, N), 50.0), ["y_a", "y_b"], dt=DT, first_index=1)
    assert cli("step", bench.exp, far) == 2
    err = one_error_line(capsys)
    assert "trial 2" in err and "InfeasibleError" in err and "stays at trial 1" in err
    exp = Experiment(bench.exp)
    assert exp.trials == 1 and {k: v for k, v in listed(bench.exp).items() if k in before} == before
    (error,) = exp.errors
    assert error["trial"] == 2 and error["type"] == "InfeasibleError"
    assert (bench.exp / error["log"]).read_bytes() == far.read_bytes()  # the log is kept
    assert cli("step", bench.exp, bench.trial()) == 0  # and the experiment goes on
    assert Experiment(bench.exp).trials == 2


def test_solver_failure_is_recorded_and_the_step_repeatable(bench, capsys, monkeypatch):
    from ilc_opt.laws.norm_optimal import NormOptimalILC

    assert cli("init", bench.exp, "--config", bench.toml) == 0
    log = bench.trial()

    def fail(self, *args, **kwargs):
        raise SolverError("the factorisation failed\nat sample 3")

    with monkeypatch.context() as patch:
        patch.setattr(NormOptimalILC, "update", fail)
        assert cli("step", bench.exp, log) == 2
    assert "SolverError: the factorisation failed at sample 3" in one_error_line(capsys)
    assert Experiment(bench.exp).trials == 0 and len(Experiment(bench.exp).errors) == 1
    assert cli("step", bench.exp, log) == 0  # a failed log is not a recorded one
    assert Experiment(bench.exp).trials == 1


# -- killed mid-write ---------------------------------------------------------------------
class Killed(BaseException):
    """Stands for the process being killed (nothing catches a BaseException)."""


def _reference_step(bench: Bench, log: Path, tmp: Path) -> dict[str, bytes]:
    """The listed files after an uninterrupted step, in a copy of the store."""
    copy = tmp / "reference_store"
    shutil.copytree(bench.exp, copy)
    assert cli("step", copy, log) == 0
    return recorded_files(copy)


def recorded_files(folder: Path) -> dict[str, bytes | None]:
    """The listed files but state.json with their bytes; a kept law's state only by name.

    (Its pickle holds which of its CasADi chunks this process compiled, not what it
    computes: the next input's file holds that.)"""
    files = listed(folder)
    return {k: None if k.startswith("law/") else v for k, v in files.items() if k != "state.json"}


@pytest.mark.parametrize(
    ("stop", "law"),
    [(Killed, NORM_OPTIMAL), (KeyboardInterrupt, NORM_OPTIMAL), (Killed, WARM_STARTED)],
    ids=["killed", "ctrl_c", "killed_keeping_a_warm_started_law"],
)
def test_step_killed_at_every_write_in_process(bench, tmp_path, monkeypatch, capsys, stop, law):
    """Stopped at every open (writes, and the reads that check integrity), fsync, rename and
    lock call: the store opens, at its last complete state or the new one, and Ctrl-C says
    which in one line. A warm-started law's kept state is one more file of the commit."""
    bench.write(law)
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    assert cli("step", bench.exp, bench.trial()) == 0
    log = bench.trial("trial2.csv")
    expected = _reference_step(bench, log, tmp_path)
    before, pristine = listed(bench.exp), snapshot(bench.exp)
    calls: dict[str, int | None] = {"n": 0, "kill": None, "commit": None}
    real = {name: getattr(os, name) for name in ("open", "replace", "fsync")}
    real_flock = fcntl.flock

    def killable(call, name):
        def wrapper(*args, **kwargs):
            calls["n"] += 1
            if name == "replace" and str(args[1]).endswith("state.json"):
                calls["commit"] = calls["n"]
            if calls["n"] == calls["kill"]:
                raise stop(name)
            return call(*args, **kwargs)

        return wrapper

    def step(store: Path, kill_at: int | None) -> int | None:
        calls.update(n=0, kill=kill_at)
        with monkeypatch.context() as patch:
            for name, call in real.items():
                patch.setattr(os, name, killable(call, name))
            patch.setattr(fcntl, "flock", killable(real_flock, "flock"))
            try:
                return cli("step", store, log)
            except Killed:
                return None

    counted = tmp_path / "counted_store"
    shutil.copytree(bench.exp, counted)
    assert step(counted, None) == 0
    total, commit = calls["n"], calls["commit"]
    assert total >= 13  # the lock; per file: open, fsync, replace, open folder, fsync folder
    capsys.readouterr()
    outcomes = []
    for at in range(1, total + 1):
        code = step(bench.exp, at)
        exp = Experiment(bench.exp)  # it opens: state.json's digest, every listed checksum
        outcomes.append(exp.trials)
        if stop is KeyboardInterrupt:
            assert code == 130
            err = one_error_line(capsys)
            state = "unchanged at trial 1" if exp.trials == 1 else "trial 2 was recorded"
            assert err.startswith("ilc-opt step: interrupted (Ctrl-C); ") and state in err, err
        else:
            assert code is None
        if exp.trials == 1:  # stopped before the commit: the last complete state
            assert listed(bench.exp) == before, f"stopped at call {at}"
            assert cli("step", bench.exp, log) == 0  # repeatable, to the same result
        else:  # stopped after state.json's rename: the step is complete
            assert cli("step", bench.exp, log) == 2  # and a repeat is a duplicate
        assert recorded_files(bench.exp) == expected, f"stopped at call {at}"
        assert not list(bench.exp.rglob("*.tmp"))
        for rel in set(snapshot(bench.exp)) - set(pristine):  # back to trial 1
            (bench.exp / rel).unlink()
        for rel, data in pristine.items():
            (bench.exp / rel).write_bytes(data)
        capsys.readouterr()
    # old state up to state.json's rename, then complete (its folder's open and fsync remain)
    assert outcomes == [1] * commit + [2] * (total - commit) and total - commit == 2, outcomes


KILLER = """
import fcntl, os, sys
where, kill_at = sys.argv[1].split(":")
count, module = [0], fcntl if where == "flock" else os
real = getattr(module, where)
def killer(*args):
    real(*args)
    count[0] += 1
    if count[0] == int(kill_at):
        os._exit(9)
setattr(module, where, killer)
from ilc_opt.cli import main
sys.exit(main(sys.argv[2:]))
"""


def test_step_killed_by_os_exit_at_every_fsync_and_holding_the_lock(bench, tmp_path):
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    assert cli("step", bench.exp, bench.trial()) == 0
    log = bench.trial("trial2.csv")
    expected = _reference_step(bench, log, tmp_path)
    before = listed(bench.exp)
    stores, runs = {}, {}
    # each write: its file's fsync, then its folder's; state.json last; and the lock just taken
    points = [f"fsync:{at}" for at in range(1, 7)] + ["flock:1"]
    for point in points:
        stores[point] = tmp_path / f"killed_{point.replace(':', '_')}"
        shutil.copytree(bench.exp, stores[point])
        runs[point] = subprocess.Popen(  # in parallel: each start-up costs a second or two
            [sys.executable, "-c", KILLER, point, "step", str(stores[point]), str(log)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
    outcomes = []
    for point, run in runs.items():
        _, err = run.communicate(timeout=120)
        assert run.returncode == 9, err
        store = stores[point]
        exp = Experiment(store)  # it opens: state.json's digest and every listed checksum hold
        outcomes.append(exp.trials)
        if exp.trials == 1:  # the last complete state, garbage aside; the step repeats (the
            assert listed(store) == before  # dead process's lock went with it)
            assert cli("step", store, log) == 0
        assert recorded_files(store) == expected and not list(store.rglob("*.tmp"))
    assert outcomes == [1, 1, 1, 1, 1, 2, 1]  # committed by state.json's rename


# -- init refuses bad configurations, naming the key ----------------------------------------
BOUNDED = 'name = "projected_gradient"\n'


def test_bounds_as_a_table_or_as_keys_of_law_build_the_same_law(bench):
    from ilc_opt import Bounds
    from ilc_opt.experiment.config import read_config

    head = 'name = "constrained_norm_optimal"\nQ = 100.0\nR = 0.01\n'
    bench.write(head + "u_max = 0.8\ndu_max = 0.3\n")  # as experiments were first written
    flat = read_config(bench.toml)
    bench.write(head + "[law.bounds]\nu_max = 0.8\ndu_max = 0.3\n")
    table = read_config(bench.toml)
    assert flat.hyper["u_max"] == 0.8 and table.hyper["bounds"] == {"u_max": 0.8, "du_max": 0.3}
    laws = flat.build_law(bench.model), table.build_law(bench.model)
    assert laws[0].bounds == laws[1].bounds == Bounds(u_max=0.8, du_max=0.3)


def test_an_experiment_written_with_the_solver_riccati_builds_the_stagewise_law(bench):
    from ilc_opt.experiment.config import read_config

    head = 'name = "constrained_norm_optimal"\nQ = 100.0\nR = 0.01\nu_max = 0.8\n'
    bench.write(head + 'solver = "riccati"\n')  # the backend's name before 0.1.0
    assert read_config(bench.toml).build_law(bench.model).solver == "stagewise"


@pytest.mark.parametrize(
    ("law", "top", "model", "needle"),
    [
        (NORM_OPTIMAL, "colour = 3", "", "unknown key 'colour'"),
        (NORM_OPTIMAL, "", 'factory = "{m}:model"\nkwarg = {{}}', "[model] unknown key 'kwarg'"),
        (NORM_OPTIMAL + "beta = 1.0\n", "", "", "[law] beta: the law 'norm_optimal'"),
        ('name = "norm_optimal"\nQ = 1.0\n', "", "", "[law] R: the law 'norm_optimal'"),
        ('name = "fancy"\n', "", "", "[law] name: expected one of"),
        ('name = "norm_optimal"\nQ = -1.0\nR = 1.0\n', "", "", "[law] Q: expected a positive"),
        ('name = "gradient"\nbeta = 1e6\n', "", "", "[law] a test update on the model failed"),
        (NORM_OPTIMAL, "", 'factory = "no_such_module_x:model"', "[model] factory: cannot import"),
        (NORM_OPTIMAL, "", 'factory = "{m}:nothing"', "has no attribute 'nothing'"),
        (NORM_OPTIMAL, "", 'factory = "{m}"', "[model] factory: expected a reference"),
        (NORM_OPTIMAL, "", 'factory = "{m}:not_a_model"', "return a LinearModel, got str"),
        (NORM_OPTIMAL, "", 'factory = "{m}:continuous"', "expected a discrete LinearModel"),
        (NORM_OPTIMAL, "", 'factory = "{m}:broken"', "RuntimeError: the rig is not connected"),
        (NORM_OPTIMAL, "", 'factory = "{m}:model"\nkwargs = {{ dt = 0.1 }}', "dt: expected"),
        (NORM_OPTIMAL, "", 'factory = "{m}:model"\nkwargs = {{ gain = 2 }}', "TypeError"),
        (NORM_OPTIMAL, 'u0 = "missing.csv"', "", "u0: expected a file"),
        ('name = "custom"\ncost = "{m}:nope"\n', "", "", "[law] cost: module"),
        ('name = "projected_gradient"\nconstraints = []\n', "", "", "[law] constraints: signal"),
        (BOUNDED + "u_max = 1.0\n[law.bounds]\nu_max = 2.0\n", "", "", "[law] u_max: expected"),
        (BOUNDED + "[law.bounds]\nu_maxx = 2.0\n", "", "", "[law.bounds] unknown key 'u_maxx'"),
        (BOUNDED + '[law.bounds]\nu_max = "2"\n', "", "", "[law.bounds] u_max: expected a"),
        (BOUNDED + "[law.bounds]\nsignals = []\n", "", "", "[law] signals: signal constraints"),
        (BOUNDED + "u_min = 1.0\nu_max = 0.0\n", "", "", "exceeds upper bound"),
        (NORM_OPTIMAL + "when = 1979-05-27\n", "", "", "[law] when: expected a number"),
        (NORM_OPTIMAL, "dt = 0.05", "", "expected TOML"),
        (NORM_OPTIMAL, "[guard]\nfactr = 1.5", "", "[guard] unknown key 'factr'; expected factor"),
        (NORM_OPTIMAL, "[guard]\nshrink = 2.0", "", "[guard] shrink: expected a number in (0, 1)"),
        (NORM_OPTIMAL, "[guard]\nfactor = 0.5", "", "[guard] factor: expected at least 1"),
        (NORM_OPTIMAL, '[guard]\naction = "pause"', "", "[guard] action: expected 'fallback'"),
        (NORM_OPTIMAL, "guard = 1.2", "", "guard: expected a table [guard]"),
    ],
)
def test_init_refuses_bad_configs_naming_the_key(bench, capsys, law, top, model, needle):
    m = bench.module
    bench.write(law.format(m=m), top, model.format(m=m))
    assert cli("init", bench.exp, "--config", bench.toml) == 2
    err = one_error_line(capsys)
    assert needle in err and str(bench.toml) in err, err
    assert not bench.exp.exists() and not list(bench.folder.glob(".EXP*"))


def test_init_refuses_a_used_folder_and_bad_references(bench, capsys):
    bench.exp.mkdir()
    (bench.exp / "notes.txt").write_text("mine")
    assert cli("init", bench.exp, "--config", bench.toml) == 2
    assert "not empty" in one_error_line(capsys)
    assert (bench.exp / "notes.txt").read_text() == "mine"
    (bench.folder / "reference.csv").write_text("time,y_a\n0.05,1\n")
    assert cli("init", bench.folder / "EXP2", "--config", bench.toml) == 2
    assert "reference.csv: row 1: expected the channels" in one_error_line(capsys)


def test_custom_law_from_references_and_u0(bench, capsys):
    u0 = 0.1 * np.ones((2, N))
    write_signals(bench.folder / "u0.csv", u0, ["u_b", "u_a"], dt=DT)
    bench.write(f'name = "custom"\ncost = "{bench.module}:cost"\n', 'u0 = "u0.csv"')
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    exp = Experiment(bench.exp)
    np.testing.assert_array_equal(exp.input(1), u0)
    for _ in range(3):
        assert cli("step", bench.exp, bench.trial()) == 0
    assert np.all(np.diff(Experiment(bench.exp).history().error_norms) < 0)


# -- the store refuses changes made outside ilc-opt -------------------------------------------
def test_edited_store_file_and_changed_model_are_refused(bench, capsys, monkeypatch):
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    assert cli("step", bench.exp, bench.trial()) == 0
    log = bench.trial()
    module = sys.modules[bench.module]
    with monkeypatch.context() as patch:
        patch.setattr(module, "model", edited(module, lambda dt: module.continuous()))
        assert cli("step", bench.exp, log) == 2
    assert "discrete" in one_error_line(capsys)
    original = module.model
    with monkeypatch.context() as patch:
        patch.setattr(module, "model", edited(module, lambda dt: original(scale=1.1, dt=dt)))
        assert cli("step", bench.exp, log) == 2
    assert "returns another model than at init" in one_error_line(capsys)
    path = bench.exp / "inputs" / "trial_0002.csv"
    path.write_text(path.read_text().replace("0.0", "0.1", 1))
    assert cli("step", bench.exp, log) == 2
    assert "trial_0002.csv: its checksum differs" in one_error_line(capsys)
    assert cli("status", bench.exp) == 2


def test_status_and_export_before_any_trial(bench, capsys):
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    capsys.readouterr()
    assert cli("status", bench.exp) == 0
    assert "0 trials" in capsys.readouterr().out
    assert not (bench.exp / "convergence.png").exists()
    assert cli("export", bench.exp) == 2
    assert "no trial recorded yet" in one_error_line(capsys)
    assert cli("status", bench.folder) == 2
    assert "expected an experiment store" in one_error_line(capsys)


def test_a_module_of_the_same_name_elsewhere_is_refused(tmp_path):
    first, second = tmp_path / "a", tmp_path / "b"
    for folder in (first, second):
        folder.mkdir()
        (folder / "same_name_rig_x.py").write_text("def model():\n    return 1\n")
    import_object("same_name_rig_x:model", "factory", first)
    try:
        with pytest.raises(ValueError, match="a different module 'same_name_rig_x'"):
            import_object("same_name_rig_x:model", "factory", second)
    finally:
        sys.modules.pop("same_name_rig_x", None)


# -- the law registry ----------------------------------------------------------------------
def test_law_registry_checks_hyper_parameters(bench):
    from ilc_opt.laws import CustomCostILC, PTypeILC
    from ilc_opt.laws.registry import law_parameters

    assert law_parameters("norm_optimal") == ("Q", "R", "S", "alpha", "method", "allow_singular")
    with pytest.raises(ValueError, match="name: expected one of"):
        make_law("fancy", bench.model)
    with pytest.raises(ValueError, match=r"^beta: the law 'norm_optimal'.*takes no"):
        make_law("norm_optimal", bench.model, Q=1.0, R=1.0, beta=1.0)
    with pytest.raises(ValueError, match=r"^R: the law 'norm_optimal'.*needs"):
        make_law("norm_optimal", bench.model, Q=1.0)
    assert isinstance(make_law("p_type", None, gain=0.5), PTypeILC)
    law = make_law("custom", bench.model, cost=f"{bench.module}:cost")
    assert isinstance(law, CustomCostILC) and law.cost is sys.modules[bench.module].cost


# -- the shipped example ------------------------------------------------------------------
def test_example_experiment_runs(tmp_path, capsys):
    folder = ROOT / "studies" / "example_experiment"
    spec = importlib.util.spec_from_file_location("example_fake_rig", folder / "fake_rig.py")
    fake_rig = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fake_rig)
    exp = tmp_path / "hb"
    assert cli("init", exp, "--config", folder / "experiment.toml") == 0
    assert fake_rig.main([str(exp), str(tmp_path / "m.csv"), "--steps", "3"]) == 0
    norms = Experiment(exp).history().error_norms
    assert norms[-1] < 0.01 * norms[0]
    assert "trial 3 recorded" in capsys.readouterr().out
    assert "ilc-opt step" in (folder / "README.md").read_text()


# -- the divergence guard -----------------------------------------------------------------
def diverging(bench: Bench, guard: str | None) -> tuple[LinearPlant, object, float]:
    """The bench's true input gain 3× the model's, a gradient law with β = 1.5/σ̄²: it diverges."""
    from ilc_opt.laws import GradientILC

    true = import_object(f"{bench.module}:model", "factory", bench.folder)(scale=3.0, dt=DT)
    bench.plant = LinearPlant(true)
    beta = 1.5 * GradientILC(bench.model).gain(N)
    top = "" if guard is None else f"[guard]\n{guard}"
    bench.write(f'name = "gradient"\nbeta = {beta!r}\n', top)
    return bench.plant, make_law("gradient", bench.model, beta=beta), beta


def test_guard_fallback_reproduces_run_trials(bench, capsys):
    plant, law, _ = diverging(bench, "factor = 1.2\nshrink = 0.5\n")
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    exp = Experiment(bench.exp)
    assert exp.config.guard == {"factor": 1.2, "shrink": 0.5, "action": "fallback"}
    trials = 8
    for _ in range(trials):
        assert cli("step", bench.exp, bench.trial()) == 0
    out = capsys.readouterr().out
    guard = DivergenceGuard(factor=1.2, shrink=0.5)
    expected = run_trials(plant, law, bench.reference, trials + 1, guard=guard)
    events = expected.metadata["guard_events"]
    assert len(events) >= 2  # it diverged, and the guard acted, more than once
    exp = Experiment(bench.exp)
    history = exp.history()
    inputs = np.stack([exp.input(k) for k in range(1, trials + 2)])
    np.testing.assert_allclose(inputs, expected.inputs, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(history.error_norms, expected.error_norms[:trials], rtol=1e-9)
    assert history.metadata["guard_events"] == events
    np.testing.assert_allclose(history.metadata["step_scales"], expected.metadata["step_scales"])
    assert [e["trial"] for e in exp.guard_events] == events
    assert exp.step_scale == 0.5 ** len(events)
    first, k = exp.guard_events[0], events[0]
    best = int(np.argmin(expected.error_norms[: k - 1])) + 1
    assert first["best_trial"] == best and first["scale"] == 0.5
    line = (
        f"trial {k} diverged: ‖e‖ = {first['error_norm']:.4e} > 1.2 × best "
        f"{first['best_error_norm']:.4e} (trial {best}); next input from trial {best} with "
        f"step scale 0.5"
    )
    assert line in out.splitlines()
    state = json.loads((bench.exp / "state.json").read_text())
    assert state["guard"]["scale"] == exp.step_scale and "stopped" not in state
    assert history.error_norms[-1] < history.error_norms[0]  # the smaller step learns
    assert cli("status", bench.exp) == 0
    out = capsys.readouterr().out
    assert "divergence guard: factor 1.2, shrink 0.5, action fallback" in out
    assert f"{len(events)} events" in out and f"  {line}" in out.splitlines()


def test_guard_stop_reproduces_run_trials_and_ends_the_experiment(bench, capsys):
    plant, law, _ = diverging(bench, 'action = "stop"\n')
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    guard = DivergenceGuard(action="stop")
    expected = run_trials(plant, law, bench.reference, 6, guard=guard)
    stopped_at = expected.trials
    assert expected.metadata["guard_events"] == [stopped_at] and stopped_at < 6
    for _ in range(stopped_at - 1):
        assert cli("step", bench.exp, bench.trial()) == 0
    capsys.readouterr()
    assert cli("step", bench.exp, bench.trial()) == 3
    out = capsys.readouterr().out
    assert f"trial {stopped_at} diverged" in out and "the guard stops the experiment" in out
    assert "no next input written" in out
    exp = Experiment(bench.exp)  # it opens without an input after the last trial
    assert exp.trials == stopped_at and exp.next_input is None
    assert not (bench.exp / "inputs" / f"trial_{stopped_at + 1:04d}.csv").exists()
    history = exp.history()
    np.testing.assert_allclose(history.inputs, expected.inputs, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(history.error_norms, expected.error_norms, rtol=1e-9)
    assert history.metadata["stopped"] == expected.metadata["stopped"]
    assert history.metadata["guard_events"] == [stopped_at]
    before = snapshot(bench.exp)
    log = bench.folder / "again.csv"
    write_signals(log, np.zeros((2, N)), ["y_a", "y_b"], dt=DT, first_index=1)
    for args in ((), ("--force",)):
        assert cli("step", bench.exp, log, *args) == 2
        assert f"stopped by the divergence guard at trial {stopped_at}" in one_error_line(capsys)
    assert snapshot(bench.exp) == before
    assert cli("status", bench.exp) == 0
    out = capsys.readouterr().out
    assert "action stop" in out and f"trial {stopped_at} diverged" in out
    assert f"stopped by the divergence guard at trial {stopped_at}" in out
    assert cli("export", bench.exp, "--out", bench.folder / "h.npz") == 0


def test_no_guard_table_means_no_guard(bench, capsys):
    diverging(bench, None)
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    for _ in range(3):
        assert cli("step", bench.exp, bench.trial()) == 0
    assert "diverged" not in capsys.readouterr().out
    exp = Experiment(bench.exp)
    history = exp.history()
    assert exp.config.guard is None and exp.guard_events == []
    assert "guard_events" not in history.metadata
    assert np.all(np.diff(history.error_norms) > 0)  # it learns on, and diverges
    assert cli("status", bench.exp) == 0
    assert "divergence guard" not in capsys.readouterr().out


def test_guard_step_killed_at_every_write_keeps_the_guard_state(bench, tmp_path, monkeypatch):
    diverging(bench, "factor = 1.2\nshrink = 0.5\n")
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    while True:  # up to the trial before the first divergence
        log = bench.trial(f"t{Experiment(bench.exp).trials + 1}.csv")
        copy = tmp_path / "probe"
        shutil.rmtree(copy, ignore_errors=True)
        shutil.copytree(bench.exp, copy)
        assert cli("step", copy, log) == 0
        if Experiment(copy).guard_events:
            break
        assert cli("step", bench.exp, log) == 0
    expected = {k: v for k, v in listed(copy).items() if k != "state.json"}
    done = Experiment(copy)
    before, pristine = listed(bench.exp), snapshot(bench.exp)
    trials = Experiment(bench.exp).trials
    real_replace, calls = os.replace, {"n": 0, "kill": 0}

    def replace(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == calls["kill"]:
            raise Killed("replace")
        return real_replace(*args, **kwargs)

    for at in (1, 2, 3):  # the log, the next input, state.json: killed before each rename
        calls.update(n=0, kill=at)
        with monkeypatch.context() as patch:
            patch.setattr(os, "replace", replace)
            with pytest.raises(Killed):
                cli("step", bench.exp, log)
        exp = Experiment(bench.exp)
        assert exp.trials == trials and listed(bench.exp) == before
        assert exp.guard_events == [] and exp.step_scale == 1.0
    assert cli("step", bench.exp, log) == 0  # repeated, to the same result
    exp = Experiment(bench.exp)
    assert {k: v for k, v in listed(bench.exp).items() if k != "state.json"} == expected
    assert exp.step_scale == done.step_scale == 0.5
    assert [e["trial"] for e in exp.guard_events] == [trials + 1]
    assert set(pristine) <= set(snapshot(bench.exp))


def test_guard_fallback_with_a_warm_started_law_reproduces_run_trials(bench):
    """A warm-started law rebuilt each step, replayed the updates as made (from the best trial)."""
    true = import_object(f"{bench.module}:model", "factory", bench.folder)(scale=3.0, dt=DT)
    bench.plant = LinearPlant(true)
    law = 'name = "constrained_norm_optimal"\nQ = 100.0\nR = 0.01\nu_max = 2.0\n'
    bench.write(law, "[guard]\nfactor = 1.2")
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    trials = 5
    for _ in range(trials):
        assert cli("step", bench.exp, bench.trial()) == 0
    hyper = tomllib.loads(law)
    expected = run_trials(
        bench.plant,
        make_law(hyper.pop("name"), bench.model, **hyper),
        bench.reference,
        trials + 1,
        guard=DivergenceGuard(factor=1.2),
    )
    assert expected.metadata["guard_events"] == [2]
    exp = Experiment(bench.exp)
    inputs = np.stack([exp.input(k) for k in range(1, trials + 2)])
    np.testing.assert_allclose(inputs, expected.inputs, rtol=1e-7, atol=1e-9)
    assert [u.get("base_trial") for u in exp.updates] == [1, 1, 3, 4, 5]

"""The experiment workflow under attack: no race, no silent roll-back, bounded input.

Each test reproduces one way an experiment could lose or misfile data
through ``ilc-opt init / step / status`` and checks it is refused with one
line, the store unchanged. Concurrency is tested with two real processes: a
step is held inside its (user-supplied) model factory, which waits for a
file, while a second one runs. Nothing here asserts a wall-clock time except
the generous one second within which an unbounded input must be refused.
"""

from __future__ import annotations

import fcntl
import hashlib
import importlib.util
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
import tracemalloc
import uuid
from pathlib import Path

import numpy as np
import pytest
from test_experiment import (
    DT,
    KILLER,
    NORM_OPTIMAL,
    ROOT,
    Bench,
    cli,
    edited,
    listed,
    one_error_line,
    snapshot,
)

from ilc_opt import SimulatedPlant, _jit
from ilc_opt.experiment import Experiment
from ilc_opt.io.csv import read_signals, write_signals

GATE = """
import os, time
from {rig} import model


def gated(scale=1.0, dt=0.05):
    \"\"\"The rig's model, once the file $ILC_TEST_GATE.go exists (when that is set).\"\"\"
    gate = os.environ.get("ILC_TEST_GATE")
    if gate:
        open(gate + ".waiting", "w").close()
        while not os.path.exists(gate + ".go"):
            time.sleep(0.01)
    return model(scale, dt)
"""


@pytest.fixture
def bench(tmp_path) -> Bench:
    return Bench(tmp_path)


@pytest.fixture
def gated(tmp_path) -> Bench:
    """A bench whose factory can be held (``ILC_TEST_GATE``), initialised, trial 1 recorded."""
    bench = Bench(tmp_path)
    gate = f"gate_{uuid.uuid4().hex[:10]}"
    (tmp_path / f"{gate}.py").write_text(GATE.format(rig=bench.module))
    bench.write(model=f'factory = "{gate}:gated"\nkwargs = {{ dt = {DT} }}\n')
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    assert cli("step", bench.exp, bench.trial("m1.csv")) == 0
    return bench


def default_sigint() -> None:
    """In a child, before it runs: Ctrl-C as in a terminal, however this suite was started
    (``nohup ... &`` starts it with SIGINT ignored, and children inherit that)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(bench: Bench, *args, gate: Path | None = None, **kwargs) -> subprocess.Popen:
    """``ilc-opt ARGS`` in a new process (``python -m`` of the light entry point)."""
    env = dict(os.environ)
    env.pop("ILC_TEST_GATE", None)
    if gate is not None:
        env["ILC_TEST_GATE"] = str(gate)
    kwargs.setdefault("stdout", subprocess.PIPE)
    kwargs.setdefault("stderr", subprocess.PIPE)
    return subprocess.Popen(
        [sys.executable, "-m", "ilc_opt.cli", *map(str, args)],
        cwd=bench.folder,
        env=env,
        text=True,
        preexec_fn=default_sigint,
        **kwargs,
    )


def finish(process: subprocess.Popen, timeout: float = 120) -> tuple[str, str]:
    """``process``'s output once it ended; killed (and the test failed) after ``timeout`` s."""
    try:
        return process.communicate(timeout=timeout)  # a safety net, not a measurement
    except subprocess.TimeoutExpired:
        process.kill()
        out, err = process.communicate()
        raise AssertionError(f"killed after {timeout} s: {out!r} {err!r}") from None


def held(process: subprocess.Popen, gate: Path) -> None:
    """Wait until ``process`` waits at ``gate`` (inside its step, holding the lock)."""
    deadline = time.monotonic() + 120  # a safety net for a broken test, not a measurement
    while not Path(f"{gate}.waiting").exists():
        if process.poll() is not None or time.monotonic() > deadline:
            raise AssertionError(f"the step never reached its gate: {process.communicate()}")
        time.sleep(0.01)


def other_log(bench: Bench, name: str) -> Path:
    """A second, different log of the same trial (the bench run again)."""
    exp = Experiment(bench.exp)
    u = read_signals(exp.next_input, exp.input_names, exp.samples, dt=DT)
    out = bench.folder / name
    write_signals(out, bench.plant.run(u).y + 1e-3, ["y_a", "y_b"], dt=DT, first_index=1)
    return out


def edit_cell(log: Path, out: Path, row: int, column: int, text: str) -> Path:
    """``log`` with the cell at ``row`` (line in the file, header = 1) and ``column`` replaced."""
    lines = log.read_text(encoding="utf-8").splitlines()
    cells = lines[row - 1].split(",")
    cells[column - 1] = text
    lines[row - 1] = ",".join(cells)
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return out


# -- 1, 2: one step at a time; the lock is taken first; --trial ----------------------------
def test_a_running_step_cannot_lose_a_trial_even_with_the_lock_file_deleted(gated, tmp_path):
    """Defect 1: a deleted lock file let a second step commit a trial the first overwrote."""
    bench, gate = gated, tmp_path / "gate"
    m2, m2b = bench.trial("m2.csv"), other_log(gated, "m2b.csv")
    first = start(bench, "step", "EXP", m2, gate=gate)
    try:
        held(first, gate)
        (bench.exp / "lock").unlink(missing_ok=True)  # "stale" lock files get deleted
        second = start(bench, "step", "EXP", m2b)
        out, err = finish(second)
        assert second.returncode == 2 and out == "", err
        assert (
            err == "ilc-opt step: error: another step is running on EXP; this one changed nothing\n"
        )
    finally:
        Path(f"{gate}.go").touch()
        out, err = finish(first)
    assert first.returncode == 0 and "trial 2 recorded" in out, err
    exp = Experiment(bench.exp)
    assert exp.trials == 2 and exp.logs[1]["source"] == str(m2)
    assert (bench.exp / "measured" / "trial_0002.csv").read_bytes() == m2.read_bytes()
    assert not (bench.exp / "measured" / "trial_0003.csv").exists()


SPY = """
import fcntl, json, os, sys
real = fcntl.flock
def spy(fd, op):
    real(fd, op)
    if op & fcntl.LOCK_EX:
        heavy = [m for m in ("numpy", "scipy", "casadi", "matplotlib") if m in sys.modules]
        locked, store = os.fstat(fd), os.stat(sys.argv[2])
        same = (locked.st_dev, locked.st_ino) == (store.st_dev, store.st_ino)
        print(json.dumps({"heavy": heavy, "store folder": same}), flush=True)
        os._exit(0)
fcntl.flock = spy
from ilc_opt.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_the_lock_is_the_store_folder_and_is_taken_before_any_heavy_import(gated):
    """Defect 2: the lock came after ~1.2 s of imports, so two close steps both ran."""
    log = gated.trial("m2.csv")
    done = subprocess.run(
        [sys.executable, "-c", SPY, "step", str(gated.exp), str(log)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout) == {"heavy": [], "store folder": True}


def test_trial_number_is_checked_and_the_next_command_printed(bench, capsys):
    """Defect 2: a log measured with trial 2's input was filed as trial 3."""
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    command = f"`ilc-opt step {bench.exp} MEASURED.csv --trial {{}}`"
    assert command.format(1) in capsys.readouterr().out
    m1 = bench.trial("m1.csv")
    before = snapshot(bench.exp)
    assert cli("step", bench.exp, m1, "--trial", 2) == 2
    err = one_error_line(capsys)
    assert "--trial 2 refused: the store waits for trial 1" in err and "not recorded yet" in err
    assert snapshot(bench.exp) == before
    assert cli("step", bench.exp, m1, "--trial", 1) == 0
    assert command.format(2) in capsys.readouterr().out
    m2, m2b = bench.trial("m2.csv"), other_log(bench, "m2b.csv")
    assert cli("step", bench.exp, m2, "--trial", 2) == 0
    capsys.readouterr()
    before = snapshot(bench.exp)
    assert cli("step", bench.exp, m2b, "--trial", 2) == 2  # the late second log of trial 2
    err = one_error_line(capsys)
    assert f"trial 2 is recorded already (from {m2})" in err
    assert "the store waits for trial 3" in err and snapshot(bench.exp) == before
    assert cli("status", bench.exp) == 0
    assert command.format(3) in capsys.readouterr().out
    with pytest.raises(SystemExit) as refused:  # argparse: exit 2
        cli("step", bench.exp, m2b, "--trial", "٣")
    assert refused.value.code == 2 and "ASCII digits" in capsys.readouterr().err


# -- 3: huge values; standard JSON only ------------------------------------------------------
def strict_json(path: Path):
    def refuse(name):
        raise ValueError(f"{path}: non-standard JSON {name}")

    return json.loads(path.read_text(encoding="utf-8"), parse_constant=refuse)


def test_huge_finite_values_are_refused_and_json_stays_standard(bench, capsys):
    bench.write(NORM_OPTIMAL, "[limits]\ny_a = 1.7e308")
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    assert cli("step", bench.exp, bench.trial("m1.csv")) == 0
    capsys.readouterr()
    good = bench.trial("good.csv")
    before = snapshot(bench.exp)
    # y_b has the default limit: 1e6 × the reference's largest magnitude
    bound = 1e6 * float(np.max(np.abs(bench.reference)))
    assert cli("step", bench.exp, edit_cell(good, bench.folder / "b.csv", 5, 3, "1e200")) == 2
    err = one_error_line(capsys)
    assert f"row 5, column 3 ('y_b'): expected |y_b| ≤ {bound:g}" in err and "got 1e+200" in err
    # each value within y_a's own limit, but ‖e‖ (computed without overflow) exceeds the
    # largest float: refused too, never written as Infinity
    huge = edit_cell(good, bench.folder / "a.csv", 5, 2, "1.6e308")
    assert cli("step", bench.exp, edit_cell(huge, huge, 6, 2, "1.6e308")) == 2
    assert "expected a finite error norm, got ‖e‖ = inf" in one_error_line(capsys)
    assert snapshot(bench.exp) == before
    assert cli("step", bench.exp, good) == 0
    for path in bench.exp.glob("*.json"):
        strict_json(path)
    meta = strict_json(bench.exp / "config.json")
    assert meta["log_limits"] == [1.7e308, bound]


# -- 4: every store file, state.json included, is checked ------------------------------------
def seal(state: dict) -> dict:
    """``state`` with its digest recomputed (the canonical JSON of the rest), as a tool would."""
    body = {k: v for k, v in state.items() if k != "digest"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"))
    return {**state, "digest": hashlib.sha256(text.encode()).hexdigest()}


def drop_last_trial(state: dict) -> None:
    state["trials"] -= 1
    state["logs"].pop()
    state["updates"].pop()


@pytest.mark.parametrize(
    ("edit", "sealed", "needle"),
    [
        (lambda s: s["logs"][0].update(error_norm=1e-9), False, "its digest differs"),
        (drop_last_trial, False, "its digest differs"),
        (lambda s: s["logs"].__setitem__(0, 1), True, "logs[0]: expected an object, got integer"),
        (lambda s: s.update(trials="2"), True, "trials: expected a non-negative integer"),
        (lambda s: s.update(files=[]), True, "files: expected an object, got array"),
        (lambda s: s["updates"][1].update(step="big"), True, "updates[1].step: expected a finite"),
        (lambda s: s["logs"][1].pop("sha256"), True, "logs[1].sha256: missing"),
        (lambda s: s.update(guard=5), True, "guard: expected an object, got integer"),
        (lambda s: s.update(code={"rig": 1}), True, "code['rig']: expected an object"),
        (lambda s: s["logs"][1].update(trial=7), True, "logs[1].trial: expected 2, got 7"),
        (lambda s: s["files"].update({"../x": "0" * 64}), True, "'../x' is not a path inside"),
        (drop_last_trial, True, None),  # sealed by hand: a deliberate roll-back, accepted
    ],
    ids=[
        "error_norm",
        "last_trial_removed",
        "log_not_object",
        "trials_string",
        "files_array",
        "step_string",
        "log_digest_missing",
        "guard_number",
        "code_entry",
        "trial_number",
        "path_outside",
        "sealed_rollback",
    ],
)
def test_state_json_edits_are_refused_with_one_line(bench, capsys, edit, sealed, needle):
    """Defect 4: a hand edit of state.json went unnoticed; odd JSON gave tracebacks."""
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    for name in ("m1.csv", "m2.csv"):
        assert cli("step", bench.exp, bench.trial(name)) == 0
    path = bench.exp / "state.json"
    state = json.loads(path.read_text())
    edit(state)
    path.write_text(json.dumps(seal(state) if sealed else state, indent=1))
    capsys.readouterr()
    before = snapshot(bench.exp)
    if needle is None:
        assert cli("status", bench.exp) == 0 and Experiment(bench.exp).trials == 1
        return
    for command in (("status", bench.exp), ("step", bench.exp, bench.folder / "m2.csv")):
        assert cli(*command) == 2
        err = one_error_line(capsys)
        assert f"{path}: " in err and needle in err, err
    assert snapshot(bench.exp) == before


def test_odd_config_json_is_one_line(bench, capsys):
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    config, state_path = bench.exp / "config.json", bench.exp / "state.json"
    meta = json.loads(config.read_text())
    meta["samples"] = "25"
    config.write_text(json.dumps(meta))
    state = json.loads(state_path.read_text())
    state["files"]["config.json"] = hashlib.sha256(config.read_bytes()).hexdigest()
    state_path.write_text(json.dumps(seal(state)))
    capsys.readouterr()
    assert cli("status", bench.exp) == 2
    assert f"{config}: malformed (samples: expected a positive integer" in one_error_line(capsys)


# -- 5: unbounded reads ------------------------------------------------------------------------
def unbounded(kind: str, folder: Path) -> Path:
    if kind == "dev_zero":
        return Path("/dev/zero")
    path = folder / f"{kind}.csv"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "huge":  # 200 MB (sparse: costs no disk)
        with open(path, "wb") as fh:
            fh.write(b"time,y_a,y_b\n")
            fh.truncate(200_000_000)
    else:
        path.mkdir()
    return path


def refused_fast(capsys, *args) -> str:
    """Run the CLI; it must refuse with one line in under a second and in constant memory."""
    tracemalloc.start()
    start_time = time.perf_counter()
    try:
        code = cli(*args)
        elapsed = time.perf_counter() - start_time
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert code == 2
    assert elapsed < 1.0, elapsed  # the reported bound, generous for a stat() and a refusal
    assert peak < 20e6, peak  # never the file's size (200 MB, or /dev/zero's infinity)
    return one_error_line(capsys)


@pytest.mark.parametrize("kind", ["dev_zero", "fifo", "huge", "folder"])
def test_unbounded_logs_are_refused_at_once(bench, capsys, kind):
    """Defect 5: /dev/zero read 3.4 GB, a FIFO blocked forever, a 200 MB log took 20 s."""
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    log = unbounded(kind, bench.folder)
    capsys.readouterr()
    before = snapshot(bench.exp)
    err = refused_fast(capsys, "step", bench.exp, log)
    expected = "at most" if kind == "huge" else "expected the log as a regular file"
    assert str(log) in err and expected in err, err
    assert snapshot(bench.exp) == before
    assert cli("step", bench.exp, bench.trial()) == 0  # the lock was released


@pytest.mark.parametrize("kind", ["dev_zero", "fifo", "huge"])
def test_unbounded_configs_are_refused_at_once(bench, capsys, kind):
    path = unbounded(kind, bench.folder)
    err = refused_fast(capsys, "init", bench.exp, "--config", path)
    expected = "at most 1048576 bytes" if kind == "huge" else "as a regular file"
    assert str(path) in err and expected in err, err
    assert not bench.exp.exists()


# -- 6: one line, never a traceback ----------------------------------------------------------
def test_a_read_only_store_is_one_line(bench, capsys, monkeypatch):
    """Defect 6: a read-only store gave a PermissionError traceback (from the lock file)."""
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    log = bench.trial()
    capsys.readouterr()
    before = snapshot(bench.exp)
    inside = str(bench.exp)
    real_open, real_os_open, real_mkdir = open, os.open, os.mkdir
    writing = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_APPEND | os.O_TRUNC

    def refuse(path):
        raise PermissionError(13, "Permission denied (read-only)", str(path))

    def py_open(file, mode="r", *args, **kwargs):  # the file system refuses every write
        if str(file).startswith(inside) and any(c in mode for c in "wax+"):
            refuse(file)
        return real_open(file, mode, *args, **kwargs)

    def within(path, kwargs) -> bool:  # a path in the store, or relative to its locked folder
        return str(path).startswith(inside) or kwargs.get("dir_fd") is not None

    def sys_open(path, flags, *args, **kwargs):
        if within(path, kwargs) and flags & writing:
            refuse(path)
        return real_os_open(path, flags, *args, **kwargs)

    def mkdir(path, *args, **kwargs):
        if within(path, kwargs):
            refuse(path)
        return real_mkdir(path, *args, **kwargs)

    with monkeypatch.context() as patch:
        patch.setattr("builtins.open", py_open)
        patch.setattr(os, "open", sys_open)
        patch.setattr(os, "mkdir", mkdir)
        assert cli("step", bench.exp, log) == 2
        err = one_error_line(capsys)
        assert "Permission denied (read-only)" in err and "stays at trial 0" in err
        assert cli("status", bench.exp) == 0  # reading works
    assert snapshot(bench.exp) == before
    assert cli("step", bench.exp, log) == 0


def test_a_closed_pipe_after_a_committed_step_is_its_success(gated):
    """Defect 6: ``ilc-opt step ... | head -1`` died with BrokenPipeError and exit code 1."""
    read, write = os.pipe()
    os.close(read)  # the reader (head -1) is gone before anything is printed
    try:
        step = start(gated, "step", "EXP", gated.trial("m2.csv"), stdout=write)
    finally:
        os.close(write)
    _, err = finish(step)
    assert step.returncode == 0 and err == ""
    assert Experiment(gated.exp).trials == 2


def test_ctrl_c_is_one_line_saying_the_store_is_unchanged(gated, tmp_path):
    """Defect 6: Ctrl-C printed a 23–58 line KeyboardInterrupt traceback."""
    gate, log = tmp_path / "gate", gated.trial("m2.csv")
    before = listed(gated.exp)
    step = start(gated, "step", "EXP", log, gate=gate)
    try:
        held(step, gate)
    finally:
        step.send_signal(signal.SIGINT)
        _, err = finish(step)
    assert step.returncode == 130
    assert err == (
        f"ilc-opt step: interrupted (Ctrl-C); EXP is unchanged at trial 1, the log was not "
        f"recorded; run `ilc-opt step EXP {log} --trial 2` again\n"
    )
    assert listed(gated.exp) == before


def test_ctrl_c_reaches_a_step_of_a_suite_started_with_sigint_ignored(gated, tmp_path):
    """Issue 21.11: under ``nohup ... &`` the child ignored SIGINT; the test hung, the child
    stayed. Children get SIGINT's default back, and are killed on timeout."""
    gate, log = tmp_path / "gate", gated.trial("m2.csv")
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # as nohup ... & leaves it
    try:
        step = start(gated, "step", "EXP", log, gate=gate)
    finally:
        signal.signal(signal.SIGINT, previous)
    try:
        held(step, gate)
    finally:
        step.send_signal(signal.SIGINT)
        _, err = finish(step, timeout=60)
    assert step.returncode == 130 and err.count("\n") == 1 and "unchanged at trial 1" in err, err


SYS_EXIT = """
import sys


def factory(dt=0.05):
    sys.exit(3)
"""


def test_a_factory_that_exits_is_refused_with_one_line(bench, capsys, monkeypatch):
    """Defect 6: a factory raising SystemExit(3) ended ilc-opt silently with exit code 3."""
    module = f"exits_{uuid.uuid4().hex[:10]}"
    (bench.folder / f"{module}.py").write_text(SYS_EXIT)
    (bench.folder / f"{module}_import.py").write_text("import sys\nsys.exit(4)\n")
    for factory, needle in (
        (f"{module}:factory", "raised SystemExit: 3"),
        (
            f"{module}_import:factory",
            "(SystemExit: 4)",
        ),
    ):
        bench.write(model=f'factory = "{factory}"\nkwargs = {{ dt = {DT} }}\n')
        assert cli("init", bench.exp, "--config", bench.toml) == 2
        assert needle in one_error_line(capsys)
    bench.write()
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    rig = sys.modules[bench.module]
    with monkeypatch.context() as patch:  # the factory exits at a later step
        patch.setattr(rig, "model", edited(rig, lambda dt: sys.exit(3)))
        assert cli("step", bench.exp, bench.trial()) == 2
    assert "raised SystemExit: 3" in one_error_line(capsys)


# -- 7: TOML types are not coerced -----------------------------------------------------------
@pytest.mark.parametrize(
    ("law", "top", "needle"),
    [
        ('name = "norm_optimal"\nQ = "100"\nR = 0.01\n', "", "[law] Q: expected a number or an"),
        ('name = "norm_optimal"\nQ = true\nR = 0.01\n', "", "[law] Q: expected a number"),
        ('name = "p_type"\ngain = "0.5"\n', "", "[law] gain: expected a number"),
        ('name = "norm_optimal"\nQ = [[1, 0], [0, "1"]]\nR = 1.0\n', "", "[law] Q: expected"),
        ('name = "norm_optimal"\nQ = 1.0\nR = 1.0\nmethod = 3\n', "", "[law] method: expected a s"),
        ('name = "gradient"\nallow_divergent = 1\n', "", "[law] allow_divergent: expected a b"),
        (NORM_OPTIMAL, '[guard]\nfactor = "1.5"', "[guard] factor: expected a number"),
        (NORM_OPTIMAL, '[limits]\ny_a = "1"', "[limits] y_a: expected a positive number"),
        (NORM_OPTIMAL, "[limits]\ny_a = -1.0", "[limits] y_a: expected a positive finite"),
        (NORM_OPTIMAL, "[limits]\ny_c = 1.0", "[limits] y_c: unknown output"),
    ],
)
def test_wrong_toml_types_are_refused_naming_the_key(bench, capsys, law, top, needle):
    """Defect 7: ``Q = "100"``, ``Q = true`` and ``gain = "0.5"`` were coerced."""
    bench.write(law, top)
    assert cli("init", bench.exp, "--config", bench.toml) == 2
    err = one_error_line(capsys)
    assert needle in err and str(bench.toml) in err, err
    assert not bench.exp.exists()


@pytest.mark.parametrize("value", ['"0.02"', "true", "0"])
def test_a_wrong_sample_time_type_is_refused(bench, capsys, value):
    text = bench.toml.read_text().replace(f"dt = {DT}\n", f"dt = {value}\n", 1)
    bench.toml.write_text(text)
    assert cli("init", bench.exp, "--config", bench.toml) == 2
    assert "dt: expected a positive" in one_error_line(capsys)


# -- 8: the user's code is the code of init ----------------------------------------------------
def test_a_changed_user_module_is_refused_unless_accepted(bench, capsys):
    """Defect 8: an edited module of the user's folder silently changed the experiment."""
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    assert cli("step", bench.exp, bench.trial("m1.csv")) == 0
    source = bench.folder / f"{bench.module}.py"
    with open(source, "a") as fh:
        fh.write("\n# tuned on the bench\n")
    m2 = bench.trial("m2.csv")
    capsys.readouterr()
    before = snapshot(bench.exp)
    assert cli("step", bench.exp, m2) == 2
    err = one_error_line(capsys)
    assert f"{source}: module {bench.module!r} changed since init" in err
    assert "--accept-changed-code" in err and snapshot(bench.exp) == before
    assert cli("step", bench.exp, m2, "--accept-changed-code") == 0
    exp = Experiment(bench.exp)
    digest = hashlib.sha256(source.read_bytes()).hexdigest()
    assert exp.logs[1]["changed_code"] == [
        {"module": bench.module, "file": str(source), "sha256": digest}
    ]
    assert "changed_code" not in exp.logs[0]
    assert cli("step", bench.exp, bench.trial("m3.csv")) == 0  # accepted: the reference now
    source.unlink()
    assert cli("step", bench.exp, bench.trial("m4.csv")) == 2
    assert f"module {bench.module!r} is gone since init" in one_error_line(capsys)


# -- 9: litter -------------------------------------------------------------------------------
def test_stale_staging_folders_are_removed_and_busy_ones_kept(bench, capsys):
    """Defect 9: a killed init left ``.EXP.init-XXXXXXXX`` folders beside the store."""
    stale = bench.folder / ".EXP.init-0123abcd"
    busy = bench.folder / ".EXP.init-89abcdef"
    other = bench.folder / ".OTHER.init-0123abcd"
    for folder in (stale, busy, other):
        (folder / "inputs").mkdir(parents=True)
    fd = os.open(busy, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)  # an init building it right now
        assert cli("init", bench.exp, "--config", bench.toml) == 0
        assert not stale.exists() and busy.exists() and other.exists()
        stale.mkdir()
        assert cli("step", bench.exp, bench.trial()) == 0
        assert not stale.exists() and busy.exists() and other.exists()
    finally:
        os.close(fd)
    assert cli("step", bench.exp, bench.trial()) == 0
    assert not busy.exists() and other.exists()
    again = bench.folder / "AGAIN"  # an init killed for real, between two of its writes
    killed = subprocess.run(
        [sys.executable, "-c", KILLER, "fsync:3", "init", str(again), "--config", str(bench.toml)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert killed.returncode == 9, killed.stderr
    (left,) = bench.folder.glob(".AGAIN.init-*")
    assert not again.exists() and (left / "experiment.toml").is_file()
    assert cli("init", again, "--config", bench.toml) == 0
    assert not left.exists() and Experiment(again).trials == 0


def test_a_commit_keeps_other_processes_temporaries(bench):
    """Defect 9: a commit deleted the ``.convergence.png.*.tmp`` of a running status."""
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    figure = bench.exp / ".convergence.png.0123abcd.tmp"
    figure.write_bytes(b"half a figure")
    mine = [
        bench.exp / ".state.json.0123abcd.tmp",
        bench.exp / "inputs/.trial_0002.csv.0a1b2c3d.tmp",
    ]
    for path in mine:
        path.write_bytes(b"left by a killed step")
    assert cli("step", bench.exp, bench.trial()) == 0
    assert figure.read_bytes() == b"half a figure"
    assert not any(path.exists() for path in mine)


FAKE_CC = """#!/bin/sh
echo "$PWD $*" >> "{log}"
exec {real} "$@"
"""


@pytest.fixture
def compiler_log(tmp_path, monkeypatch) -> Path:
    """Every C compiler call (working directory and arguments) is logged to this file."""
    real = shutil.which("gcc") or shutil.which("cc")
    bin_dir, log = tmp_path / "bin", tmp_path / "compiler.log"
    bin_dir.mkdir()
    for name in ("gcc", "cc"):
        fake = bin_dir / name
        fake.write_text(FAKE_CC.format(log=log, real=real or "false"))
        fake.chmod(fake.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    log.touch()
    return log


def test_the_jit_writes_only_in_a_temporary_folder_it_removes(
    hb_model, hb_pid, tmp_path, monkeypatch, compiler_log
):
    """Defect 9: the CasADi JIT wrote ``jit_tmp*.c`` and ``.o`` files to the working directory."""
    _jit.clear_cache()  # a chunk compiled by an earlier test would not call the compiler
    work, temp, cache = tmp_path / "work", tmp_path / "temp", tmp_path / "cache"
    work.mkdir()
    temp.mkdir()
    monkeypatch.setenv("ILC_OPT_CACHE", str(cache))  # empty: the step is compiled here
    monkeypatch.chdir(work)
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    ref = 0.1 * np.ones((3, 30))
    plant = SimulatedPlant(hb_model, hb_pid, ref, jit=True)
    model = plant.linear_model()
    assert model.n_inputs == 3 and compiler_log.read_text() == ""  # a model compiles nothing
    u = 1e-3 * np.ones((3, 30))
    y = plant.run(u).y
    np.testing.assert_allclose(y, SimulatedPlant(hb_model, hb_pid, ref, jit=False).run(u).y)
    calls = compiler_log.read_text().splitlines()
    files = [arg for call in calls for arg in call.split()[1:] if arg.startswith("/")]
    if shutil.which("gcc") or shutil.which("cc"):
        assert plant.jit and calls and files
        assert len(list((cache / "jit").glob("*.so"))) == 1  # kept, atomically, for later
    assert all(Path(f).resolve().is_relative_to(temp.resolve()) for f in files), calls
    assert list(work.iterdir()) == [] and list(temp.iterdir()) == []


def test_the_example_factory_compiles_nothing(compiler_log):
    """Defect 9: ``rig:closed_loop`` compiled the nonlinear trial just to return a model."""
    folder = ROOT / "studies" / "example_experiment"
    spec = importlib.util.spec_from_file_location("example_rig_probe", folder / "rig.py")
    rig = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rig)
    model = rig.closed_loop()
    assert model.n_outputs == 3 and compiler_log.read_text() == ""


# -- 10: ASCII digits ------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("column", "cell"), [(2, "١٢"), (3, "１"), (2, "0.٥"), (2, "1e٣"), (1, "0.0٥"), (2, "\u00a01")]
)
def test_non_ascii_digits_are_refused(bench, capsys, column, cell):
    """Defect 10: ``١٢`` and ``１`` were read as 12 and 1."""
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    log = edit_cell(bench.trial(), bench.folder / "digits.csv", 3, column, cell)
    capsys.readouterr()
    before = snapshot(bench.exp)
    assert cli("step", bench.exp, log) == 2
    name = ("time", "y_a", "y_b")[column - 1]
    assert f"row 3, column {column} ('{name}'): expected a number" in one_error_line(capsys)
    assert snapshot(bench.exp) == before

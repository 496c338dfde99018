"""The faults a lab meets, injected into a store: nothing recorded is lost, every message one line.

A restored older ``state.json``, a store folder replaced by a copy in the middle
of a commit, and (below) special or huge files in place of every file a step
reads. Each fault is injected in-process where it can be, so the suite stays
fast; the refusal must be one line, and every trial recorded before the fault
must still be in the store (or, moved aside by ``--repair``, byte for byte in
``orphaned/``).
"""

from __future__ import annotations

import errno
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_experiment import Bench, cli, listed, one_error_line, snapshot
from test_experiment_safety import default_sigint, finish, other_log, refused_fast

from ilc_opt.experiment import Experiment, lock, store
from ilc_opt.experiment.journal import journal_bytes


@pytest.fixture
def bench(tmp_path) -> Bench:
    return Bench(tmp_path)


def stepped(bench: Bench, trials: int) -> list[bytes]:
    """``init`` and ``trials`` steps; ``state.json`` after each (index 0: after init)."""
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    states = [(bench.exp / "state.json").read_bytes()]
    for k in range(1, trials + 1):
        assert cli("step", bench.exp, bench.trial(f"m{k}.csv"), "--trial", k) == 0
        states.append((bench.exp / "state.json").read_bytes())
    return states


# -- 1: a restored older state.json ------------------------------------------------------------
def test_a_restored_older_state_never_overwrites_the_later_trials(bench, capsys):
    """Issue 21.1: state.json of trial 1 restored over trial 3; the step overwrote trial 2's log."""
    states = stepped(bench, 3)
    later = {rel: data for rel, data in listed(bench.exp).items() if rel != "state.json"}
    (bench.exp / "state.json").write_bytes(states[1])
    capsys.readouterr()
    assert cli("status", bench.exp) == 0  # status reads, and warns in one line
    warning = [line for line in capsys.readouterr().out.splitlines() if "warning" in line]
    assert len(warning) == 1 and "trial_0003.csv and 3 more recorded" in warning[0], warning
    before = snapshot(bench.exp)
    log = bench.trial("again.csv")
    assert cli("step", bench.exp, log, "--trial", 2) == 2
    err = one_error_line(capsys)
    assert "inputs/trial_0003.csv and 3 more recorded but not listed in state.json" in err, err
    assert "ilc-opt status" in err and "--repair" in err, err
    assert snapshot(bench.exp) == before  # nothing overwritten, nothing written
    assert cli("status", bench.exp, "--repair") == 0
    out = capsys.readouterr().out
    assert out.startswith("moved 4 files not listed in state.json to ") and "warning" not in out
    (moved,) = (bench.exp / "orphaned").iterdir()
    orphans = {str(p.relative_to(moved)): p.read_bytes() for p in moved.rglob("*") if p.is_file()}
    expected = {rel: data for rel, data in later.items() if rel not in listed(bench.exp)}
    assert orphans == expected and len(orphans) == 4  # trials 2 and 3: logs, inputs 3 and 4
    assert cli("step", bench.exp, log, "--trial", 2) == 0  # the experiment goes on from trial 1
    assert Experiment(bench.exp).trials == 2
    capsys.readouterr()
    assert cli("status", bench.exp, "--repair") == 0
    assert capsys.readouterr().out.startswith("moved 0 files")


def test_an_interrupted_commits_files_are_garbage_not_orphans(bench, capsys, monkeypatch):
    """A commit stopped after its files (before state.json): the next step just repeats."""
    stepped(bench, 1)
    log = bench.trial("m2.csv")
    real = store.write_atomic

    def stop_at_state(path, data, **kwargs):
        if str(path).endswith("state.json"):
            raise KeyboardInterrupt
        return real(path, data, **kwargs)

    monkeypatch.setattr(store, "write_atomic", stop_at_state)
    assert cli("step", bench.exp, log) == 130
    monkeypatch.undo()
    assert (bench.exp / "measured/trial_0002.csv").exists() and Experiment(bench.exp).trials == 1
    assert store.Store(bench.exp).unlisted()[1] == []
    capsys.readouterr()
    assert cli("step", bench.exp, other_log(bench, "m2b.csv")) == 0  # another log: overwritten
    assert not (bench.exp / "commit.json").exists()


def test_only_the_journal_of_the_current_state_makes_garbage(bench):
    """commit.json names the state it started from and each file's checksum: nothing else."""
    states = stepped(bench, 3)
    digest = [json.loads(state)["digest"] for state in states]
    files = {rel: (bench.exp / rel).read_bytes() for rel in ("measured/trial_0003.csv",)}
    files["inputs/trial_0004.csv"] = b"other bytes than the file's"
    (bench.exp / "state.json").write_bytes(states[2])  # trial 3's commit, as if interrupted
    for base, garbage in [(digest[2], ["measured/trial_0003.csv"]), (digest[1], [])]:
        (bench.exp / "commit.json").write_bytes(journal_bytes(base, files))
        found = store.Store(bench.exp).unlisted()
        assert found == (garbage, sorted({"inputs/trial_0004.csv", *files} - set(garbage)))


# -- 2: the store folder replaced by a copy in the middle of a commit ---------------------------
def as_another_process(path: Path, *args) -> int:
    """``ilc-opt ARGS`` in this process as if in another one: without this one's held lock."""
    key = os.path.realpath(path)
    held = lock._HELD.pop(key)
    try:
        return cli(*args)
    finally:
        lock._HELD[key] = held


@pytest.mark.parametrize("when", ["before_the_writes", "before_state_json"])
def test_a_folder_replaced_mid_commit_loses_no_trial(bench, capsys, monkeypatch, when):
    """Issue 21.2: EXP replaced by a copy during A's commit, B stepped the copy: B's trial lost."""
    stepped(bench, 1)
    a_log, b_log = bench.trial("a.csv"), other_log(bench, "b.csv")
    old, copy = bench.folder / "EXP.moved", bench.folder / "EXP.copy"
    replaced, copied = [], []

    def replace_and_step_b() -> None:  # cp -r EXP EXP.copy (done); mv EXP EXP.moved; mv back
        replaced.append("B runs")
        os.rename(bench.exp, old)
        os.rename(copy, bench.exp)
        assert as_another_process(bench.exp, "step", bench.exp, b_log) == 0  # B steps EXP
        replaced.append(snapshot(bench.exp))

    real_remove, real_write = store.remove_temporaries, store.write_atomic

    def remove(folder, *args, **kwargs):  # A's commit has checked state.json, writes nothing yet
        if not copied:
            copied.append(shutil.copytree(bench.exp, copy))
            if when == "before_the_writes":
                replace_and_step_b()
        return real_remove(folder, *args, **kwargs)

    def write(path, data, **kwargs):
        if when == "before_state_json" and str(path).endswith("state.json") and not replaced:
            replace_and_step_b()
        return real_write(path, data, **kwargs)

    monkeypatch.setattr(store, "remove_temporaries", remove)
    monkeypatch.setattr(store, "write_atomic", write)
    capsys.readouterr()
    assert cli("step", bench.exp, a_log) == 2  # A: refused, EXP unchanged by it
    err = one_error_line(capsys)
    assert "replaced by another folder" in err and "run the step again" in err, err
    monkeypatch.undo()
    assert snapshot(bench.exp) == replaced[1]  # B's commit, untouched
    exp = Experiment(bench.exp)
    assert exp.trials == 2 and listed(bench.exp)["measured/trial_0002.csv"] == b_log.read_bytes()
    moved = Experiment(old)  # the folder A locked and wrote through: A's trial, complete
    assert moved.trials == 2 and str(old) in err
    assert listed(old)["measured/trial_0002.csv"] == a_log.read_bytes()


# -- 4: every file a step reads, a device, a FIFO or a huge sparse file -----------------------
def put_in_place(kind: str, path: Path) -> None:
    """``path`` replaced by /dev/zero (a link to it), a FIFO, or a 20 GB sparse file."""
    path.unlink()
    if kind == "dev_zero":
        path.symlink_to("/dev/zero")
    elif kind == "fifo":
        os.mkfifo(path)
    else:  # sparse: costs no disk
        with open(path, "wb") as fh:
            fh.truncate(20 * 10**9)


@pytest.mark.parametrize("kind", ["dev_zero", "fifo", "sparse_20GB"])
def test_every_file_a_step_reads_is_read_bounded(bench, capsys, kind):
    """Issue 21.4: a state.json that is /dev/zero was read to 19 GB before its bounded read."""
    stepped(bench, 1)
    log, module = bench.trial("m2.csv"), bench.folder / f"{bench.module}.py"
    pristine = snapshot(bench.exp)
    targets = [bench.exp / rel for rel in sorted(pristine)] + [module]
    assert len(targets) >= 9  # state, config, toml, reference, model check, inputs, log, module
    capsys.readouterr()
    for path in targets:
        original = path.read_bytes()
        put_in_place(kind, path)
        try:
            err = refused_fast(capsys, "step", bench.exp, log)
        finally:
            path.unlink()
            path.write_bytes(original)
        name = path.name if path == module else str(path.relative_to(bench.exp))
        assert name in err, (name, err)
        assert snapshot(bench.exp) == pristine, name
    assert cli("step", bench.exp, log) == 0  # nothing changed, the lock released


# -- 7: exit codes; stdout and stderr that fail; Ctrl-C anywhere --------------------------------
class Full(io.TextIOBase):
    """A stream on a full disk (``>/dev/full``)."""

    def writable(self) -> bool:
        return True

    def write(self, text: str) -> int:
        raise OSError(errno.ENOSPC, "No space left on device")


@pytest.mark.parametrize(
    ("stdout", "reason"), [(Full(), "No space left on device"), (None, "closed")]
)
def test_a_recorded_trial_exits_0_whatever_stdout_does(bench, capsys, monkeypatch, stdout, reason):
    """Issue 21.7: >/dev/full: recorded, yet exit 2; >&-: recorded, then an AttributeError."""
    stepped(bench, 1)
    log = bench.trial("m2.csv")
    capsys.readouterr()
    monkeypatch.setattr(sys, "stdout", stdout)
    assert cli("step", bench.exp, log) == 0
    monkeypatch.undo()
    err = one_error_line(capsys)
    assert err.startswith("ilc-opt step: done (exit code 0), but stdout could not be written")
    assert f"({reason})" in err and "its report was lost: trial 2 recorded: ‖e‖ = " in err, err
    assert Experiment(bench.exp).trials == 2


def test_a_refusal_exits_2_with_stderr_full(bench, capsys, monkeypatch):
    """Issue 21.7: a refused step with stderr on /dev/full exited 1 (its message failed)."""
    stepped(bench, 1)
    before = snapshot(bench.exp)
    monkeypatch.setattr(sys, "stderr", Full())
    assert cli("step", bench.exp, bench.trial("m2.csv"), "--trial", 3) == 2
    monkeypatch.undo()
    assert snapshot(bench.exp) == before


def test_a_bad_argument_is_one_line(bench, capsys):
    """Issue 21.7: ``--trial ١`` printed argparse's usage, four lines."""
    stepped(bench, 1)
    capsys.readouterr()
    with pytest.raises(SystemExit) as refused:
        cli("step", bench.exp, bench.trial("m2.csv"), "--trial", "١")
    err = one_error_line(capsys)
    assert refused.value.code == 2 and "ASCII digits" in err and "`ilc-opt step --help`" in err


@pytest.mark.parametrize(
    ("where", "state"),
    [
        ("importlib.metadata.entry_points", "it had not started, nothing changed"),
        ("ilc_opt.experiment.experiment.record_step", "EXP is unchanged at trial 1"),
        ("ilc_opt.experiment.step.prune", "trial 2 was recorded; next: `ilc-opt step"),
        ("ilc_opt.experiment.cli.say", "trial 2 was recorded; next: `ilc-opt step"),
    ],
    ids=["starting", "stepping", "after_the_commit", "reporting"],
)
def test_ctrl_c_anywhere_is_one_line_saying_where_the_store_is(
    bench, capsys, monkeypatch, where, state
):
    """Issue 21.7: Ctrl-C after the commit exited 130 without a word that the trial was."""
    stepped(bench, 1)
    log, before = bench.trial("m2.csv"), listed(bench.exp)

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(where, interrupted)
    capsys.readouterr()
    assert cli("step", bench.exp, log) == 130
    monkeypatch.undo()
    err = one_error_line(capsys)
    assert (
        err.startswith("ilc-opt step: interrupted (Ctrl-C); ")
        and state.replace("EXP", str(bench.exp)) in err
    ), err
    recorded = "recorded" in state
    assert Experiment(bench.exp).trials == (2 if recorded else 1)
    assert recorded or listed(bench.exp) == before


READY = """
import os, sys
import ilc_opt.cli as cli
fd, sys.argv = int(sys.argv[1]), ["ilc-opt", *sys.argv[2:]]
first = cli._open_standard_fds  # the first call in main's try: ilc-opt's handling from here on


def ready():
    os.write(fd, b"r")
    os.close(fd)
    first()


cli._open_standard_fds = ready
sys.exit(cli.main())  # as the console script calls it
"""


def test_sigint_at_increasing_delays_loses_nothing_and_is_one_line(bench, tmp_path):
    """Issue 21.7: Ctrl-C 20–100 ms after the start printed a 12–29 line traceback.

    Delays count from the moment ``main`` runs: before it, while the interpreter
    starts and imports ``ilc_opt.cli`` (a few tens of ms), Python's own Ctrl-C
    handling applies. The children run at once, each on its own copy of the
    store, with SIGINT's default restored."""
    stepped(bench, 1)
    log, before = bench.trial("m2.csv"), listed(bench.exp)
    delays = [0.0, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0]
    runs = []
    for i, delay in enumerate(delays):
        store_copy = tmp_path / f"copy_{i}"
        shutil.copytree(bench.exp, store_copy)
        read, write = os.pipe()
        child = subprocess.Popen(
            [sys.executable, "-c", READY, str(write), "step", str(store_copy), str(log)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            pass_fds=[write],
            preexec_fn=default_sigint,
        )
        os.close(write)
        runs.append((delay, store_copy, child, read))
    try:
        for delay, _, child, read in runs:
            assert os.read(read, 1) == b"r"  # in order: the later ones wait longer
            os.close(read)
            time.sleep(delay)
            if child.poll() is None:
                child.send_signal(signal.SIGINT)
        outcomes = []
        for _, store_copy, child, _ in runs:
            _, err = finish(child)
            trials = Experiment(store_copy).trials  # it opens: every checksum holds
            outcomes.append((child.returncode, trials))
            if child.returncode == 0:
                assert err == "" and trials == 2
                continue
            assert child.returncode == 130 and err.count("\n") == 1, err
            assert err.startswith("ilc-opt step: interrupted (Ctrl-C); "), err
            if "trial 2 was recorded" in err:
                assert trials == 2, err
            else:
                assert "unchanged at trial 1" in err or "nothing changed" in err, err
                assert trials == 1 and listed(store_copy) == before, err
    finally:
        for _, _, child, _ in runs:
            if child.poll() is None:
                child.kill()
    print("SIGINT delays (s) -> (exit code, trials):", dict(zip(delays, outcomes, strict=True)))


def closing(*fds: int):
    """A child's start: SIGINT's default, and ``fds`` closed (``>&-``, ``2>&-``)."""

    def start() -> None:
        default_sigint()
        for fd in fds:
            os.close(fd)

    return start


def test_real_full_and_closed_streams_keep_the_exit_codes(bench, tmp_path):
    """The same in real processes, where Python flushes its streams once more at exit."""
    stepped(bench, 1)
    log = bench.trial("m2.csv")
    pipes = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE}
    with open("/dev/full", "w") as full:
        cases = [  # the streams, the child's start, the trial given (3: refused)
            ({**pipes, "stdout": full}, closing(), 2),
            (pipes, closing(1), 2),
            ({**pipes, "stderr": full}, closing(), 3),
            (pipes, closing(2), 3),
            (pipes, closing(1, 2), 2),
        ]
        stores, runs = [tmp_path / f"copy_{i}" for i in range(len(cases))], []
        for store_copy, (streams, preexec, trial) in zip(stores, cases, strict=True):
            shutil.copytree(bench.exp, store_copy)
            command = ["-m", "ilc_opt.cli", "step", store_copy, log, "--trial", trial]
            runs.append(
                subprocess.Popen(
                    [sys.executable, *map(str, command)], text=True, preexec_fn=preexec, **streams
                )
            )
        done = [finish(run) for run in runs]
    assert [run.returncode for run in runs] == [0, 0, 2, 2, 0], done
    (_, full_out), (_, closed_out) = done[:2]
    assert full_out.count("\n") == 1 and "(No space left on device)" in full_out, full_out
    assert closed_out.count("\n") == 1 and "(closed)" in closed_out, closed_out
    assert [out for out, _ in done[2:4]] == ["", ""] and done[4] == ("", "")
    assert [Experiment(s).trials for s in stores] == [2, 2, 1, 1, 2]

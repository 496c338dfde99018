"""The faults a lab meets, injected into a store: nothing recorded is lost, every message one line.

A restored older ``state.json``, a store folder replaced by a copy in the middle
of a commit, and (below) special or huge files in place of every file a step
reads. Each fault is injected in-process where it can be, so the suite stays
fast; the refusal must be one line, and every trial recorded before the fault
must still be in the store (or, moved aside by ``--repair``, byte for byte in
``orphaned/``).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from test_experiment import Bench, cli, listed, one_error_line, snapshot
from test_experiment_safety import other_log, refused_fast

from ilc_opt.experiment import Experiment, lock, store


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
    assert len(warning) == 1 and "4 recorded files" in warning[0], warning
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


def test_a_journal_of_another_state_covers_nothing(bench, capsys):
    """The journal names the state it started from: restoring that state finds orphans."""
    states = stepped(bench, 2)
    # a commit of trial 2 killed after its files but before its state: the journal of state 1
    journal = {"measured/trial_0002.csv": store.sha256(b"not these bytes")}
    doc = {"format": store.JOURNAL_FORMAT, "base": "0" * 64, "files": journal}
    (bench.exp / "commit.json").write_bytes(store.dump_json(doc))
    (bench.exp / "state.json").write_bytes(states[1])
    assert store.Store(bench.exp).unlisted()[1] == [
        "inputs/trial_0003.csv",
        "measured/trial_0002.csv",
    ]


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

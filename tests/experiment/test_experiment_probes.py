"""Probe experiments in the bench workflow: asked for, stored, checked and refused as trials."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_experiment import Bench, cli, one_error_line

from ilc_opt import ModelFreeGradientILC, run_trials
from ilc_opt.experiment import Experiment

FIXED = 'name = "model_free_gradient"\nbeta = 0.05\nprobe_scale = 0.5\n'
ESTIMATED = 'name = "model_free_gradient"\nprobe_scale = 0.5\npower_iterations = 2\n'


def run_bench(bench: Bench, trials: int, capsys) -> Experiment:
    """Steps until ``trials`` trials are recorded, running every probe the store asks for."""
    while True:
        exp = Experiment(bench.exp)
        pending = exp.pending_probe
        if pending is None and exp.trials == trials:
            return exp
        log = bench.trial()
        if pending is None:
            assert cli("step", bench.exp, log, "--trial", exp.trials + 1) == 0
        else:
            assert (
                cli(
                    "step", bench.exp, log, "--trial", pending["trial"], "--probe", pending["probe"]
                )
                == 0
            )
        out = capsys.readouterr().out
        if Experiment(bench.exp).pending_probe is not None:
            assert "--probe" in out and "_probe_" in out


@pytest.mark.parametrize("law", [FIXED, ESTIMATED], ids=["beta", "power_iteration"])
def test_workflow_reproduces_run_trials_with_its_probes(tmp_path, capsys, law):
    bench = Bench(tmp_path, law=law)
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    exp = run_bench(bench, 4, capsys)
    kwargs = {"beta": 0.05} if law == FIXED else {"power_iterations": 2}
    expected = run_trials(
        bench.plant, ModelFreeGradientILC(probe_scale=0.5, **kwargs), bench.reference, 5
    )
    inputs = np.stack([exp.input(k) for k in range(1, 6)])
    np.testing.assert_allclose(inputs, expected.inputs, rtol=1e-9, atol=1e-12)
    history = exp.history()
    np.testing.assert_array_equal(history.probe_counts, expected.probe_counts[:4])
    np.testing.assert_allclose(
        history.probe_inputs,
        expected.probe_inputs[: len(history.probe_inputs)],
        rtol=1e-9,
        atol=1e-12,
    )
    assert (bench.exp / "inputs" / "trial_0001_probe_1.csv").is_file()
    assert (bench.exp / "measured" / "trial_0001_probe_4.csv").is_file()
    assert [u.get("probes") for u in exp.updates] == list(expected.probe_counts[:4])


def test_probe_logs_are_checked_like_trial_logs(tmp_path, capsys):
    bench = Bench(tmp_path, law=FIXED)
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    first = bench.trial("t1.csv")
    assert cli("step", bench.exp, first) == 0
    capsys.readouterr()
    exp = Experiment(bench.exp)
    assert exp.pending_probe == {"trial": 1, "probe": 1, "base_trial": 1, "scale": 1.0}
    assert exp.next_input == bench.exp / "inputs" / "trial_0001_probe_1.csv"
    before = json.loads((bench.exp / "state.json").read_text())
    probe = bench.trial("p1.csv")
    # --trial and --probe must name the awaited probe
    assert cli("step", bench.exp, probe, "--trial", 2) == 2
    assert "waits for probe 1 after trial 1" in one_error_line(capsys)
    assert cli("step", bench.exp, probe, "--trial", 1, "--probe", 2) == 2
    assert "waits for probe 1 after trial 1" in one_error_line(capsys)
    # the trial's own log again: refused as a repeated log
    assert cli("step", bench.exp, first) == 2
    assert "the same log as trial 1" in one_error_line(capsys)
    assert json.loads((bench.exp / "state.json").read_text()) == before
    assert cli("step", bench.exp, probe, "--trial", 1, "--probe", 1) == 0
    capsys.readouterr()
    assert cli("step", bench.exp, probe) == 2  # the same probe log for probe 2
    assert "the same log as probe 1 after trial 1" in one_error_line(capsys)
    # a status while a probe is awaited names it and its command
    assert cli("status", bench.exp) == 0
    out = capsys.readouterr().out
    assert "probe 2 after trial 1" in out and "--trial 1 --probe 2" in out
    history = Experiment(bench.exp).history()  # trial 1 and its probe so far
    assert history.trials == 1 and np.isnan(history.betas[0])
    np.testing.assert_array_equal(history.probe_counts, [1])
    # a probe number for a store that waits for a trial is refused
    for _ in range(3):
        assert cli("step", bench.exp, bench.trial()) == 0
    assert Experiment(bench.exp).pending_probe is None
    assert cli("step", bench.exp, bench.trial(), "--trial", 2, "--probe", 1) == 2
    assert "no probe experiment" in one_error_line(capsys)

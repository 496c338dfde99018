"""The bench workflow on a two-output plant whose outputs have relative degrees (1, 2).

The logger writes both outputs on one clock, y(1) ... y(N+1); the store must
track output 0 on y_0(1 ... N) and output 1 on y_1(2 ... N+1), and reproduce
:func:`~ilc_opt.run_trials` on a :class:`~ilc_opt.LinearPlant` of the same
model number for number.
"""

from __future__ import annotations

import json

import numpy as np

from ilc_opt import LinearModel, LinearPlant, run_trials
from ilc_opt._imports import import_object
from ilc_opt.cli import main
from ilc_opt.experiment import Experiment
from ilc_opt.io.csv import read_signals, write_signals
from ilc_opt.laws import make_law
from ilc_opt.lifted.ltv import clock_response

N, DT = 30, 0.1
RIG = """
from ilc_opt import LinearModel


def model():
    A = [[0.5, 0, 0], [0, 0.6, 0], [0, 1, 0.7]]
    B = [[1, 0.3], [0, 1], [0, 0]]
    C = [[1, 0, 0], [0, 0, 1]]
    return LinearModel(A, B, C, None, 0.1, output_names=["fast", "slow"])
"""


def test_bench_workflow_with_per_channel_relative_degrees(tmp_path, capsys):
    (tmp_path / "rig_channels.py").write_text(RIG)
    model: LinearModel = import_object("rig_channels:model", "factory", tmp_path)()
    assert model.relative_degrees == (1, 2)
    t = DT * np.arange(1, N + 2)  # the clock y(1) ... y(N+1)
    on_clock = np.vstack([np.sin(t), 0.5 * (t > 1.0)])
    write_signals(tmp_path / "ref.csv", on_clock, ["fast", "slow"], dt=DT, first_index=1)
    (tmp_path / "exp.toml").write_text(
        f'dt = {DT}\nreference = "ref.csv"\n[model]\nfactory = "rig_channels:model"\n'
        '[law]\nname = "norm_optimal"\nQ = 100.0\nR = 0.001\n'
    )
    folder = tmp_path / "EXP"
    assert main(["init", str(folder), "--config", str(tmp_path / "exp.toml")]) == 0
    meta = json.loads((folder / "config.json").read_text())
    assert meta["relative_degree"] == [1, 2] and meta["samples"] == N
    # each output's own window of the reference
    reference = np.vstack([on_clock[0, :N], on_clock[1, 1:]])
    np.testing.assert_array_equal(Experiment(folder).reference(), reference)

    # a log with N rows (each output's N samples, not the N + 1 of the clock) is refused
    short = tmp_path / "short.csv"
    write_signals(short, np.zeros((2, N)), ["fast", "slow"], dt=DT, first_index=1)
    assert main(["step", str(folder), str(short)]) != 0
    assert f"expected {N + 1} samples" in capsys.readouterr().err
    assert Experiment(folder).trials == 0

    trials = 6
    for k in range(1, trials + 1):
        exp = Experiment(folder)
        u = read_signals(exp.next_input, exp.input_names, N, dt=DT)
        log = tmp_path / f"log_{k}.csv"  # the logger: both outputs at t = dt ... (N+1) dt
        write_signals(log, clock_response(model, u), ["fast", "slow"], dt=DT, first_index=1)
        assert main(["step", str(folder), str(log)]) == 0
    capsys.readouterr()

    expected = run_trials(
        LinearPlant(model), make_law("norm_optimal", model, Q=100.0, R=0.001), reference, trials
    )
    history = Experiment(folder).history()
    assert history.relative_degree == (1, 2)
    np.testing.assert_allclose(history.outputs, expected.outputs, rtol=1e-9, atol=1e-12)
    scale = expected.error_norms[0]
    np.testing.assert_allclose(
        history.error_norms, expected.error_norms, rtol=1e-9, atol=1e-12 * scale
    )
    # both channels learn to the end (one scalar r would leave the slow one stalled)
    final = history.channel_error_norms[-1] / history.channel_error_norms[0]
    assert np.all(final < 1e-3), final
    assert main(["status", str(folder)]) == 0
    assert "relative degree (1, 2)" in capsys.readouterr().out

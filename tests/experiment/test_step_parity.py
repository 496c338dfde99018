"""``ilc-opt step`` and :func:`~ilc_opt.run_trials` take the one trial step: the same bits.

Both drive :func:`~ilc_opt.loop.step.trial_step`; on the same law, plant and
guard their next inputs must be equal bit for bit (the store's CSV files
round-trip floats exactly). A warm-started law is kept between steps as a
pickled state in the store; its next inputs must be those of a law rebuilt
and passed every recorded trial again (the replay, the fallback of old stores).
"""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest
from test_experiment import DT, NORM_OPTIMAL, Bench, cli
from test_experiment_probes import run_bench

from ilc_opt import DivergenceGuard, LinearPlant, ModelFreeGradientILC, run_trials
from ilc_opt._imports import import_object
from ilc_opt.experiment import Experiment
from ilc_opt.experiment.law_state import kept_law, replayed
from ilc_opt.laws import make_law

CONSTRAINED = 'name = "constrained_norm_optimal"\nQ = 100.0\nR = 0.01\nu_max = 2.0\n'
LAWS = {
    "norm_optimal": NORM_OPTIMAL,
    "gradient": 'name = "gradient"\nbeta = 0.02\n',
    "constrained_norm_optimal": CONSTRAINED,  # warm-started
    "projected_gradient": 'name = "projected_gradient"\nu_max = 2.0\n',  # warm-started, PIQP
    "custom": 'name = "custom"\ncost = "MODULE:cost"\n',  # warm-started, CasADi
}
TRIALS = 6


def stepped(bench: Bench, trials: int) -> Experiment:
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    for _ in range(trials):
        assert cli("step", bench.exp, bench.trial()) == 0
    return Experiment(bench.exp)


def law_of(bench: Bench, text: str):
    hyper = tomllib.loads(text.replace("MODULE", bench.module))
    return make_law(hyper.pop("name"), bench.model, **hyper)


@pytest.mark.parametrize("guarded", [False, True], ids=["no_guard", "guard"])
@pytest.mark.parametrize("law", list(LAWS))
def test_step_gives_the_next_inputs_of_run_trials_bit_for_bit(tmp_path, capsys, law, guarded):
    bench = Bench(tmp_path)
    if guarded:  # the bench's input gain 3× the model's: the error grows, the guard acts
        true = import_object(f"{bench.module}:model", "factory", bench.folder)(scale=3.0, dt=DT)
        bench.plant = LinearPlant(true)
    top = "[guard]\nfactor = 1.2\n" if guarded else ""
    bench.write(LAWS[law].replace("MODULE", bench.module), top)
    exp = stepped(bench, TRIALS)
    guard = DivergenceGuard(factor=1.2) if guarded else None
    expected = run_trials(
        bench.plant, law_of(bench, LAWS[law]), bench.reference, TRIALS + 1, guard=guard
    )
    inputs = np.stack([exp.input(k) for k in range(1, TRIALS + 2)])
    np.testing.assert_array_equal(inputs, expected.inputs)
    kept = exp.store.state.get("law_state")
    if law in ("constrained_norm_optimal", "projected_gradient"):
        assert kept == {"file": f"law/state_{TRIALS:04d}.pkl", "updates": TRIALS}
    else:  # not warm-started (nothing to keep), or not picklable (custom: replayed)
        assert kept is None
    if guarded:
        assert expected.metadata["guard_events"], "the guard must act in this case"
        assert [e["trial"] for e in exp.guard_events] == expected.metadata["guard_events"]
        assert [u["scale"] for u in exp.updates] == expected.metadata["step_scales"]
    capsys.readouterr()


@pytest.mark.parametrize("law", ["constrained_norm_optimal", "projected_gradient"])
def test_a_warm_started_law_is_kept_between_steps_and_equals_the_replay(tmp_path, law):
    bench = Bench(tmp_path)
    bench.write(LAWS[law].replace("MODULE", bench.module))
    exp = stepped(bench, 3)
    state = json.loads((bench.exp / "state.json").read_text())
    record = state["law_state"]
    assert record == {"file": "law/state_0003.pkl", "updates": 3}
    assert record["file"] in state["files"]
    assert sorted(p.name for p in (bench.exp / "law").iterdir()) == ["state_0003.pkl"]
    reference = exp.reference()
    kept = kept_law(exp)
    replay = replayed(exp, bench.model, reference)
    assert kept is not None and kept is not replay
    u, y = exp.input(4), bench.plant.run(exp.input(4)).y
    a = kept.update(u, reference - y, y=y, signals={})
    b = replay.update(u, reference - y, y=y, signals={})
    np.testing.assert_array_equal(a.u, b.u)


def test_the_kept_model_free_law_keeps_its_measured_step_and_equals_run_trials(tmp_path, capsys):
    """Its σ̂² (measured by the power iteration after trial 1) is kept: no second iteration."""
    law = 'name = "model_free_gradient"\nprobe_scale = 0.5\npower_iterations = 2\n'
    bench = Bench(tmp_path, law=law)
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    exp = run_bench(bench, 4, capsys)
    expected = run_trials(
        bench.plant, ModelFreeGradientILC(probe_scale=0.5, power_iterations=2), bench.reference, 5
    )
    np.testing.assert_array_equal(np.stack([exp.input(k) for k in range(1, 6)]), expected.inputs)
    m, p = bench.model.n_inputs, bench.model.n_outputs
    first = ModelFreeGradientILC(power_iterations=2).probe_count(m, p, first=True)
    assert [u["probes"] for u in exp.updates] == [first, m * p, m * p, m * p]
    assert exp.store.state["law_state"]["updates"] == 4
    kept = kept_law(exp)
    assert kept is not None and kept.probe_count(m, p) == m * p
    reference, y = exp.reference(), exp.output(4)
    outputs = [exp.probe_output(4, K) for K in range(1, m * p + 1)]
    a = kept.update(exp.input(4), reference - y, y=y, probes=outputs)
    b = replayed(exp, bench.model, reference).update(
        exp.input(4), reference - y, y=y, probes=outputs
    )
    np.testing.assert_array_equal(a.u, b.u)
    cold = ModelFreeGradientILC(probe_scale=0.5, power_iterations=2)
    assert cold.probe(exp.input(4), reference - y, y, outputs) is not None  # it would iterate


def test_a_store_without_the_kept_law_replays_to_the_same_input(tmp_path):
    """An old store (no ``law_state``) and a stale one step on as before, bit for bit."""
    (tmp_path / "kept").mkdir(), (tmp_path / "old").mkdir()
    kept, old = Bench(tmp_path / "kept"), Bench(tmp_path / "old")
    for bench in (kept, old):
        bench.write(CONSTRAINED)
        assert cli("init", bench.exp, "--config", bench.toml) == 0
    for _ in range(4):
        for bench in (kept, old):
            assert cli("step", bench.exp, bench.trial()) == 0
        _forget_the_kept_law(old.exp)
        assert not (old.exp / "law").exists() or not any((old.exp / "law").iterdir())
    np.testing.assert_array_equal(
        np.stack([Experiment(kept.exp).input(k) for k in range(1, 6)]),
        np.stack([Experiment(old.exp).input(k) for k in range(1, 6)]),
    )
    assert Experiment(old.exp).store.state.get("law_state") is None


def test_a_kept_law_of_another_update_count_is_not_used(tmp_path):
    bench = Bench(tmp_path)
    bench.write(CONSTRAINED)
    exp = stepped(bench, 2)
    assert kept_law(exp) is not None
    exp.store.state["law_state"]["updates"] = 1  # in memory: as if a step were lost
    assert kept_law(exp) is None


def _forget_the_kept_law(folder) -> None:
    """Rewrite the store as a store written before the law was kept (state resealed)."""
    from ilc_opt.experiment.store import dump_json, state_digest

    state = json.loads((folder / "state.json").read_text())
    record = state.pop("law_state", None)
    if record is not None:
        del state["files"][record["file"]]
        (folder / record["file"]).unlink()
    state["digest"] = state_digest(state)
    (folder / "state.json").write_bytes(dump_json(state))

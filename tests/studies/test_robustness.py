"""The robustness study: scenarios, Q filter under noise, seeded sweeps on any executor, CLI."""

from __future__ import annotations

import json
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import replace

import numpy as np
import pytest
from executors import ReversedExecutor, SerialExecutor

from ilc_opt import ParameterError
from ilc_opt.cli import main
from ilc_opt.montecarlo import map_seeded
from ilc_opt.studies.hummingbird_setup import PaperSetup, run_laws
from ilc_opt.studies.robustness import VARIANTS, run_study, run_sweep
from ilc_opt.studies.scenarios import SCENARIOS, build_scenario

SHORT = replace(PaperSetup(), duration=4.0)  # one period of the sine: N = 200


@pytest.fixture(scope="module")
def study():
    return run_study(3, setup=SHORT)


@pytest.fixture(scope="module")
def serial_sweep():
    return run_sweep(3, trials=2, setup=SHORT, base_seed=7, executor=SerialExecutor())


def test_nominal_reproduces_the_paper_pid_error():
    ref = SHORT.references()["sine"]
    paper = run_laws([], 1, SHORT, ("sine",)).pid["sine"].error_norms[0]
    doc = run_study(1, ["gradient"], scenarios=["nominal"], setup=SHORT)
    assert doc["scenarios"]["nominal"]["pid"] == pytest.approx(paper, rel=1e-12)
    plant = build_scenario("nominal", SHORT, ref)
    assert np.allclose(plant.run(np.zeros((3, SHORT.N))).y[0, :3], 0.0, atol=1e-2)


def test_every_scenario_perturbs_the_plant(study):
    nominal = study["scenarios"]["nominal"]["pid"]
    for name in SCENARIOS:
        if name != "nominal":
            pid = study["scenarios"][name]["pid"]
            assert abs(pid - nominal) > 1e-3 * nominal, name


def test_q_filter_reduces_input_roughness_under_noise(study):
    for law, variants in study["scenarios"]["noise"]["laws"].items():
        assert variants["q"]["input_roughness"] < variants["plain"]["input_roughness"], law


def test_results_layout(study):
    assert set(study) >= {"setup", "sizes", "seed", "trials", "cutoff_hz", "scenarios"}
    assert list(study["scenarios"]) == list(SCENARIOS)
    for entry in study["scenarios"].values():
        assert set(entry) == {"description", "pid", "pid_true", "laws"}
        assert list(entry["laws"]) == ["gradient", "norm_optimal"]
        for variants in entry["laws"].values():
            assert list(variants) == list(VARIANTS)
            for s in variants.values():
                assert len(s["error_norms"]) == 3
                assert s["final_error"] == s["error_norms"][-1]
    json.dumps(study)


def test_scenarios_are_seeded():
    ref = SHORT.references()["sine"]
    u = np.zeros((3, SHORT.N))
    a = build_scenario("noise", SHORT, ref, seed=3).run(u).y
    b = build_scenario("noise", SHORT, ref, seed=3).run(u).y
    c = build_scenario("noise", SHORT, ref, seed=4).run(u).y
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_bad_input_is_refused():
    ref = SHORT.references()["sine"]
    with pytest.raises(ParameterError):
        build_scenario("earthquake", SHORT, ref)
    with pytest.raises(ParameterError):
        run_study(2, ["no_such_law"], setup=SHORT)
    with pytest.raises(ParameterError):
        run_sweep(2, spread=2.0, setup=SHORT, executor=SerialExecutor())
    with pytest.raises(ParameterError):
        map_seeded(print, 0, executor=SerialExecutor())


def test_sweep_same_with_threads_processes_and_out_of_order(serial_sweep):
    with ThreadPoolExecutor(3) as pool:
        threads = run_sweep(3, trials=2, setup=SHORT, base_seed=7, executor=pool)
    with ProcessPoolExecutor(2) as pool:
        procs = run_sweep(3, trials=2, setup=SHORT, base_seed=7, executor=pool, progress=False)
    rev = ReversedExecutor(3)
    reversed_ = run_sweep(3, trials=2, setup=SHORT, base_seed=7, executor=rev)
    assert rev.finished == [2, 1, 0]
    assert threads == serial_sweep == procs == reversed_
    assert [s["index"] for s in serial_sweep["samples"]] == [0, 1, 2]
    factors = [tuple(s["factors"].values()) for s in serial_sweep["samples"]]
    assert len(set(factors)) == 3
    other = run_sweep(1, trials=2, setup=SHORT, base_seed=8, executor=SerialExecutor())
    assert other["samples"][0]["factors"] != serial_sweep["samples"][0]["factors"]


def test_sweep_on_a_local_dask_cluster(serial_sweep):
    distributed = pytest.importorskip("distributed")
    with (
        distributed.LocalCluster(n_workers=2, processes=True, dashboard_address=None) as cluster,
        distributed.Client(cluster) as client,
    ):
        dask = run_sweep(3, trials=2, setup=SHORT, base_seed=7, executor=client.get_executor())
    # Dask workers run BLAS single-threaded, which changes summation order: the same
    # seeds give the same results to rounding (not bit for bit, as the pools here do).
    assert _floats(dask).keys() == _floats(serial_sweep).keys()
    for key, value in _floats(serial_sweep).items():
        assert np.isclose(_floats(dask)[key], value, rtol=1e-12, atol=0), key


def _floats(doc, key: str = "", out: dict | None = None) -> dict:
    """Every number of a nested results document, by its path."""
    out = {} if out is None else out
    if isinstance(doc, dict):
        for k, v in doc.items():
            _floats(v, f"{key}/{k}", out)
    elif isinstance(doc, list | tuple):
        for i, v in enumerate(doc):
            _floats(v, f"{key}[{i}]", out)
    elif isinstance(doc, int | float):
        out[key] = float(doc)
    return out


def test_cli_tiny_run(tmp_path, capsys):
    out = tmp_path / "rob"
    code = main(
        [
            "robustness",
            "--trials",
            "2",
            "--laws",
            "gradient",
            "--samples",
            "2",
            "--duration",
            "2",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    doc = json.loads((out / "results.json").read_text())
    assert doc["provenance"]["settings"]["samples"] == 2
    assert (out / "convergence.png").stat().st_size > 5000
    assert list(doc["scenarios"]["lag"]["laws"]) == ["gradient"]
    assert len(doc["sweep"]["samples"]) == 2
    assert "mismatch_50" in capsys.readouterr().out


def test_decaying_gain_row_replays_the_plain_run_until_its_gain_drops(study):
    """γ_1 = 1: on the same random numbers trial 2 is the plain law's; trial 3 is not."""
    row = study["decaying_gain"]
    assert row["scenario"] == "noise" and row["schedule"] == "1/k"
    for law, floors in row["laws"].items():
        plain = study["scenarios"]["noise"]["laws"][law]["plain"]["true_error_norms"]
        np.testing.assert_allclose(floors["true_error_norms"][:2], plain[:2], rtol=1e-9)
        assert floors["true_error_norms"][2] != pytest.approx(plain[2], rel=1e-6), law
        assert (
            floors["constant"] == plain[-1] and floors["decaying"] == floors["true_error_norms"][-1]
        )

"""`ilc-opt benchmark`: the quick run CI runs, what it compares, what it reports.

Times are never asserted. N = 240 (the quick size) is the smallest round size
at which norm-optimal ILC takes its O(N) Riccati path (``method="auto"``), so
the agreement check covers the path the benchmark times at scale.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ilc_opt.cli import main
from ilc_opt.studies.benchmark import LAWS, QUICK, hinf_bound, run_benchmark
from ilc_opt.studies.benchmark import dense as baselines
from ilc_opt.studies.benchmark.report import TARGETS, report, targets
from ilc_opt.studies.benchmark.run import BASELINES, _Clock, _predict


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    # A generous budget: on a loaded machine the quick run must still measure every case.
    assert main(["benchmark", "--quick", "--budget", "600", "--out", str(out)]) == 0
    return out, json.loads((out / "benchmark.json").read_text())


def test_the_quick_run_measures_every_law_and_its_baselines(quick):
    out, doc = quick
    assert doc["quick"] and doc["sizes"] == list(QUICK["sizes"])
    assert set(doc["laws"]) == set(LAWS)
    for law in LAWS:
        for N in QUICK["sizes"]:
            entry = doc["laws"][law][str(N)]
            for impl in ("ours", *BASELINES[law]):
                case = entry[impl]
                assert case["first_s"] > 0 and case["trial_s"] > 0, (law, N, impl)
                assert case["build_s"] >= 0 and case["peak_rss_mb"] > 0
                assert case["law_peak_mb"] >= 0 and case["harness_peak_mb"] >= 0
            for impl in BASELINES[law]:
                assert math.isfinite(entry[impl]["ratio_trial"]) and entry[impl]["ratio_trial"] > 0
            assert entry["estimate"]["estimated"] and entry["estimate"]["trial_s"] > 0
    assert (out / "benchmark.png").stat().st_size > 0


def test_ours_and_the_dense_baselines_compute_the_same_updates(quick):
    """Every timed update of ours equals the baseline's (relative to the update's size);
    for the constrained law, a tight solve of ours equals the dense QP's optimum,
    which its KKT conditions verify."""
    _, doc = quick
    for law in LAWS:
        for N in QUICK["sizes"]:
            entry = doc["laws"][law][str(N)]
            for impl in BASELINES[law]:
                assert entry[impl]["max_rel_diff"] <= 1e-6, (law, N, impl)
    for N in QUICK["sizes"]:
        assert doc["laws"]["constrained_norm_optimal"][str(N)]["dense"]["check"]["kkt_holds"]
        assert doc["simulation"][str(N)]["loop"]["max_rel_diff"] <= 1e-9


def test_no_target_is_claimed_at_sizes_that_did_not_run(quick):
    """Every target is at N = 2000 or larger; the quick run has N = 240 only."""
    _, doc = quick
    assert doc["targets"] == []
    assert "target" not in report(doc).replace("targets", "")


def _entry(first=None, trial=None, mb=None, ratio=None):
    ours = {"build_s": 0.0, "first_s": first, "trial_s": trial, "law_peak_mb": mb}
    entry = {"ours": {k: v for k, v in ours.items() if v is not None}}
    if ratio is not None:
        entry["dense"] = {"ratio_first": ratio, "first_s": 1.0}
    return entry


def _doc(scale: float) -> dict:
    """Every target's quantity at ``scale`` times its threshold (the growth apart)."""
    laws = {law: {} for law in LAWS}
    sim = {}
    for law, N, quantity, _, threshold, _ in TARGETS:
        value = threshold * scale
        if quantity == "growth":
            continue
        if law == "LinearModel.simulate":
            case = sim.setdefault(str(N), {}).setdefault("linear", {"build_s": 0.0})
        else:
            case = laws[law].setdefault(str(N), _entry())
            if quantity == "ratio_first":
                case["dense"] = {"ratio_first": value, "first_s": 1.0}
                continue
            case = case["ours"]
        key = {"first": "first_s", "trial": "trial_s", "memory": "law_peak_mb"}[quantity]
        case[key] = value
        case.setdefault("first_s", 1.0)
    return {"laws": laws, "simulation": sim}


@pytest.mark.parametrize("scale", [0.5, 1.0, 2.0])
def test_each_target_is_judged_by_its_printed_threshold(scale):
    """Measurements below, at and above each threshold: the verdict follows the sign
    printed in the target (≤ met below and at, ≥ met at and above)."""
    got = [t for t in targets(_doc(scale)) if t["quantity"] != "growth"]
    assert len(got) == len(TARGETS) - 1
    for t in got:
        sense = t["target"][0]
        assert math.isclose(t["measured"] / float(t["target"].split()[1]), scale, rel_tol=1e-9)
        expected = scale <= 1.0 if sense == "≤" else scale >= 1.0
        assert t["met"] is expected, t


@pytest.mark.parametrize("exponent", [0.9, 1.1, 1.3])
def test_the_growth_target_is_the_exponent_between_its_two_sizes(exponent):
    law, sizes = "constrained_norm_optimal", (10_000, 50_000)
    laws = {law: {str(N): _entry(first=1.0, trial=0.2 * (N / 1e4) ** exponent) for N in sizes}}
    (growth,) = [t for t in targets({"laws": laws, "simulation": {}}) if t["quantity"] == "growth"]
    assert math.isclose(growth["measured"], exponent, rel_tol=1e-9)
    assert growth["met"] is (exponent <= 1.1 + 1e-12) and growth["N"] == "10000/50000"


def test_the_report_prints_measured_rows_only_with_their_targets():
    doc = _doc(2.0)
    doc["laws"]["gradient"]["400"] = {"ours": {"skipped": "not started: predicted 9 s, 1 s left"}}
    doc.update(targets=targets(doc), repeats=3, processes=3, machine={}, budget_s=10.0)
    doc.update(total_time_s=9.0, stopped=["gradient ours N=400: not started"])
    text = report(doc)
    assert "gradient                  ours        400" not in text
    assert text.count("MISSED") == sum(not t["met"] for t in doc["targets"]) > 0
    assert "not measured (budget):" in text and "gradient ours N=400" in text
    assert "target trial ≤ 0.1 s: 0.2, MISSED" in text


def test_the_budget_decides_which_cases_start():
    logged = []
    clock = _Clock(budget=100.0, log=logged.append)
    assert clock.fits("small", 10.0) is None
    why = clock.fits("large", 500.0)
    assert why.startswith("not started") and clock.stopped == [f"large: {why}"] and logged
    last = {"N": 100, "build_s": 1.0, "first_s": 1.0, "trial_s": 1.0}
    assert _predict(last, "dense", 200, 2) == pytest.approx(4.0 * 8)  # (1 + 1 + 2) × 2³
    assert _predict(None, "ours", 200, 2) == 0.0


def test_a_spent_budget_starts_nothing_and_says_so():
    doc = run_benchmark(sizes=(40,), repeats=1, budget=0.0, processes=1, log=lambda s: None)
    assert all(not sizes for sizes in doc["laws"].values()) and doc["targets"] == []
    assert any("budget ran out" in s for s in doc["stopped"])
    text = report(doc)
    assert "not measured (budget):" in text and "(nothing measured" in text


def test_dense_lifted_matrix_is_the_toeplitz_of_markov_parameters(make_model):
    """The baseline's own G against a plain simulation of unit impulses."""
    model = make_model(n=4, m=2, p=3, relative_degree=1)
    N = 7
    G = baselines.lifted(model.A, model.B, model.C, model.D, N)
    for j in range(N * 2):
        u = np.zeros(N * 2)
        u[j] = 1.0
        x, y = np.zeros(4), []
        U = u.reshape(N, 2)
        for t in range(N):
            x = model.A @ x + model.B @ U[t]
            y.append(model.C @ x)
        np.testing.assert_allclose(G[:, j], np.concatenate(y), atol=1e-12)


def test_the_baselines_norms_bound_the_lifted_norm(make_model):
    """The circulant bound is never below the exact σ̄(G) and never above the H∞ norm."""
    model = make_model(n=4, m=2, p=2, relative_degree=1)
    bound = hinf_bound(model)
    for N in (5, 50, 200):
        G = baselines.lifted(model.A, model.B, model.C, model.D, N)
        sigma = baselines.exact_norm(G)
        assert np.isclose(sigma, np.linalg.norm(G, 2), rtol=1e-12)
        circulant = baselines.circulant_bound(model.A, model.B, model.C, model.D, N)
        assert sigma <= circulant * (1 + 1e-12) and circulant <= bound
    assert sigma >= 0.95 * bound


def test_the_laws_option_names_what_it_accepts():
    import argparse

    from ilc_opt.studies.benchmark.run import _laws

    assert _laws("gradient, norm_optimal") == ["gradient", "norm_optimal"]
    with pytest.raises(argparse.ArgumentTypeError, match="expected laws among gradient"):
        _laws("gradient,p_type")

"""`ilc-opt benchmark` end to end on tiny sizes: it runs, and it compares like with like.

Times are never asserted. N = 240 is the smallest round size at which
norm-optimal ILC takes its O(N) Riccati path (``method="auto"``), so the
agreement check covers the path the benchmark times at scale.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from ilc_opt.cli import main
from ilc_opt.studies.benchmark import LAWS, hinf_bound
from ilc_opt.studies.benchmark import dense as baselines
from ilc_opt.studies.benchmark.report import report, targets

SIZES = (40, 240)


@pytest.fixture(scope="module")
def doc(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    sizes = ",".join(map(str, SIZES))
    assert main(["benchmark", "--sizes", sizes, "--repeats", "1", "--out", str(out)]) == 0
    return json.loads((out / "bench.json").read_text())


def test_every_law_and_size_is_measured_with_positive_finite_ratios(doc):
    assert set(doc["laws"]) == set(LAWS)
    for law in LAWS:
        assert set(doc["laws"][law]) == {str(N) for N in SIZES}
        for N in SIZES:
            entry = doc["laws"][law][str(N)]
            for who in ("ours", "dense"):
                assert entry[who]["first_s"] > 0 and entry[who]["trial_s"] > 0, (law, N, who)
                assert entry[who]["peak_rss_mb"] > 0
            for key in ("ratio_trial", "ratio_first"):
                assert math.isfinite(entry[key]) and entry[key] > 0, (law, N, key)
    for N in SIZES:
        sim = doc["simulation"][str(N)]
        assert math.isfinite(sim["ratio_trial"]) and sim["ratio_trial"] > 0


def test_ours_and_the_dense_baseline_compute_the_same_updates(doc):
    """The correctness proof of the comparison: every timed update of ours equals the
    dense baseline's (relative to the size of the update). For the constrained law,
    the check solve's Δu equals the dense QP's optimum, verified by its KKT conditions."""
    for law in LAWS:
        for N in SIZES:
            entry = doc["laws"][law][str(N)]
            assert entry["max_rel_diff"] <= 1e-6, (law, N, entry["max_rel_diff"])
    for N in SIZES:
        check = doc["laws"]["constrained_norm_optimal"][str(N)]["check"]
        assert check["kkt_holds"]
        assert doc["simulation"][str(N)]["max_rel_diff"] <= 1e-9


def _threshold_met(target: str, measured: float) -> bool:
    """The verdict read off the printed target itself: "≥ 5× dense", "≤ 0.2 s", "≤ 1 GB"."""
    number = float(re.search(r"[0-9.]+", target)[0]) * (1024 if "GB" in target else 1)
    return measured >= number if target.startswith("≥") else measured <= number


def test_no_target_is_claimed_at_sizes_that_did_not_run(doc):
    """Every target is at N = 400, 2000 or 100000; this run has N = 40 and 240 only."""
    assert len(doc["targets"]) == 15 and doc["total_time_s"] > 0
    assert all(t["measured"] is None and t["met"] is None for t in doc["targets"])
    assert report(doc).count("not measured") == len(doc["targets"])


def test_each_target_is_judged_by_its_printed_threshold():
    """Measurements on both sides of each threshold (and at it), the verdict against the
    target's own text; the constrained law's ratio estimated from a scaled dense time."""
    fast = {"ratio_trial": 5.0, "ratio_first": 99.0}  # at the 5× target, below the 100× one
    big = {"ours": {"trial_s": 0.2, "peak_rss_mb": 1025.0}}  # at 0.2 s, above 1 GB
    laws = {law: {"2000": fast, "100000": big} for law in ("gradient", "optimal_gain")}
    laws["norm_optimal"] = {"2000": {"ratio_trial": 4.99, "ratio_first": 100.0}, "100000": {}}
    laws["constrained_norm_optimal"] = {
        "2000": {"ratio_first": 50.0, "dense_estimated_trial_s": 49.0, "ours": {"trial_s": 1.0}}
    }
    doc = {"laws": laws, "simulation": {"400": {"ratio_trial": 9.99}}, "total_time_s": 1.0}
    got = targets(doc)
    for t in got:
        expected = None if t["measured"] is None else _threshold_met(t["target"], t["measured"])
        assert t["met"] is expected, t
    assert {t["what"]: t["met"] for t in got} == {
        **{f"{law} per trial, N=2000": True for law in ("gradient", "optimal_gain")},
        "norm_optimal per trial, N=2000": False,
        **{f"{law} first update, N=2000": False for law in ("gradient", "optimal_gain")},
        "norm_optimal first update, N=2000": True,
        "constrained_norm_optimal first, N=2000": True,
        "constrained_norm_optimal trial, N=2000": False,
        **{f"{law} per trial, N=100000": True for law in ("gradient", "optimal_gain")},
        **{f"{law} peak memory, N=100000": False for law in ("gradient", "optimal_gain")},
        "norm_optimal per trial, N=100000": None,
        "norm_optimal peak memory, N=100000": None,
        "nonlinear trial, N=400": False,
    }
    estimated = next(t for t in got if t["what"] == "constrained_norm_optimal trial, N=2000")
    assert estimated["measured"] == 49.0 and estimated["note"].startswith("ESTIMATED")
    printed = report({"laws": {}, "simulation": {}, "targets": got, "total_time_s": 1.0})
    assert printed.count("MISSED") == 7 and "MISSED (estimated)" in printed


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


def test_hinf_bound_bounds_the_lifted_norm(make_model):
    model = make_model(n=4, m=2, p=2, relative_degree=1)
    bound = hinf_bound(model)
    for N in (5, 50, 200):
        sigma = np.linalg.norm(baselines.lifted(model.A, model.B, model.C, model.D, N), 2)
        assert sigma <= bound
    assert sigma >= 0.95 * bound

"""`ilc-opt benchmark` end to end on tiny sizes: it runs, and it compares like with like.

Times are never asserted. N = 240 is the smallest round size at which
norm-optimal ILC takes its O(N) Riccati path (``method="auto"``), so the
agreement check covers the path the benchmark times at scale.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ilc_opt.cli import main
from ilc_opt.studies.benchmark import LAWS, hinf_bound
from ilc_opt.studies.benchmark import dense as baselines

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


def test_targets_are_reported_not_asserted(doc, capsys):
    assert {t["met"] for t in doc["targets"]} <= {True, False, None}
    assert all("what" in t and "target" in t for t in doc["targets"])
    assert doc["total_time_s"] > 0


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

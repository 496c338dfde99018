"""The paper study (`ilc-opt paper`): its claims on the sinusoid, its files, its CLI."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from ilc_opt.cli import main
from ilc_opt.studies.paper import (
    PAPER_LAWS,
    PaperSetup,
    check_claims,
    results_dict,
    run_study,
    table,
)


@pytest.fixture(scope="module")
def study():
    """16 trials of the paper's laws. The constrained row predicts with the hover model
    and no slew limit here (one QP per trial); its sequential QPs on the nonlinear bench
    are tested in test_nonlinear_limits and by the CLI test below."""
    return run_study(
        trials=16, setup=replace(PaperSetup(), nonlinear_prediction=False, rotor_slew=None)
    )


def test_bench_matches_section_iv():
    setup = PaperSetup()
    assert setup.N == 400
    refs = setup.references()
    assert set(refs) == {"sine", "step"}
    for ref in refs.values():
        assert ref.shape == (3, 400)
        np.testing.assert_array_equal(ref[2], 0.0)  # yaw held at zero
        np.testing.assert_array_equal(ref[0], ref[1])  # roll and pitch alike


def test_sine_claims_hold(study):
    """Both laws converge monotonically in φ and θ, are below PID from trial 2, and end
    at least ten times below PID by trial 16 (the paper's claims, Section IV)."""
    claims = check_claims(study, "sine", PAPER_LAWS)
    assert len(claims) == 12
    assert all(claims.values()), [k for k, ok in claims.items() if not ok]


def test_claims_are_checked_against_independent_norms(study):
    """The claim checker agrees with norms recomputed from the raw outputs."""
    pid = study.pid["sine"]
    ref = pid.reference
    pid_phi = np.linalg.norm(ref[0] - pid.outputs[0, 0])
    hist = study.laws["sine"]["gradient"]
    phi = np.linalg.norm(ref[0][None] - hist.outputs[:, 0], axis=1)
    assert np.all(np.diff(phi) <= 0)
    assert phi[-1] <= pid_phi / 10
    # trial 1 has zero ILC input: it is the PID baseline itself
    np.testing.assert_allclose(phi[0], pid_phi, rtol=1e-12)


def test_rotor_speeds_stay_within_limits(study):
    from ilc_opt.models.hummingbird import HummingbirdParams

    p = HummingbirdParams()
    for laws in study.laws.values():
        for hist in laws.values():
            speeds = hist.signals["rotor_speeds"]
            assert speeds.min() >= p.omega_min * (1 - 1e-12)
            assert speeds.max() <= p.omega_max * (1 + 1e-12)


def test_results_json_layout(study):
    doc = json.loads(json.dumps(results_dict(study)))
    assert doc["dt"] == 0.02 and doc["N"] == 400
    for traj in ("sine", "step"):
        entry = doc["trajectories"][traj]
        assert set(entry["pid"]) == {"phi", "theta", "psi"}
        for law in ("gradient", "optimal_gain", "norm_optimal", "constrained_norm_optimal"):
            norms = entry["laws"][law]["error_norms"]
            assert set(norms) == {"phi", "theta", "psi"}
            assert all(len(v) == 16 for v in norms.values())
    text = table(study)
    assert "PID" in text and "gradient" in text and "optimal_gain" in text


def test_cli_writes_results_and_figures(tmp_path, capsys):
    out = tmp_path / "paper"
    assert main(["paper", "--out", str(out), "--trials", "2"]) == 0
    printed = capsys.readouterr().out
    assert "Trajectory sine" in printed and "Trajectory step" in printed
    assert "constrained_norm_optimal.within_limits=yes" in printed
    doc = json.loads((out / "results.json").read_text())
    assert doc["rotor_slew_limit"] == 150.0
    entry = doc["trajectories"]["step"]["laws"]["constrained_norm_optimal"]
    assert len(entry["rotor_slew_max"]) == 2 and entry["rotor_slew_max"][1] <= 150.0 * 1.005
    assert len(doc["trajectories"]["sine"]["laws"]["gradient"]["error_norms"]["phi"]) == 2
    for name in ("convergence_sine.png", "tracking_step_gradient.png", "inputs_sine_gradient.png"):
        assert (out / name).stat().st_size > 1000


def test_cli_reports_ilc_errors_in_one_line(capsys):
    assert main(["paper", "--trials", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ilc-opt paper: error: trials") and "\n" not in err

"""`ilc-opt compare` and `ilc-opt rotor-limits` on shortened runs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ilc_opt.cli import main
from ilc_opt.laws import LAWS
from ilc_opt.models.hummingbird import HummingbirdParams, rotor_speeds
from ilc_opt.studies.report import saturated_samples
from ilc_opt.studies.rotor_limits import claims, limit_excess, run_rotor_limits


def test_compare_writes_every_law_in_the_paper_schema(tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["compare", "--trials", "2", "--out", str(out)]) == 0
    assert "Trajectory sine" in capsys.readouterr().out
    doc = json.loads((out / "results.json").read_text())
    laws = doc["trajectories"]["sine"]["laws"]
    assert set(laws) == set(LAWS)
    for entry in laws.values():
        assert set(entry["error_norms"]) == {"phi", "theta", "psi"}
        for key in (
            "commanded_rotor_speed_max",
            "commanded_rotor_speed_min",
            "applied_rotor_speed_max",
            "commanded_rotor_slew_max",
            "saturated_samples",
        ):
            assert len(entry[key]) == 2
    assert doc["rotor_slew_limit"] == 150.0
    assert set(doc["trajectories"]["sine"]["limit_claims"]) >= {
        "constrained_norm_optimal.within_limits",
        "projected_gradient.slew_kept",
    }
    assert (out / "convergence_sine.png").stat().st_size > 1000
    assert doc["provenance"]["settings"]["laws"] == list(LAWS)


def test_compare_refuses_unknown_laws(capsys):
    with pytest.raises(SystemExit):
        main(["compare", "--laws", "nonsense"])
    assert "invalid choice" in capsys.readouterr().err


@pytest.fixture(scope="module")
def rotor_study():
    return run_rotor_limits(trials=3)


def test_limit_excess_matches_the_mixer(rotor_study):
    """Recomputed independently from the logged total torques."""
    p = HummingbirdParams()
    hist = rotor_study.laws["step"]["norm_optimal"]
    for k in range(hist.trials):
        w = rotor_speeds(hist.signals["u_total"][k], p)
        want = max(w.max() - p.omega_max, p.omega_min - w.min())
        assert np.isclose(limit_excess(hist)[k], want)


def test_rotor_limits_study_as_measured(rotor_study):
    """What the study reports on the paper's step: aggressive unconstrained
    norm-optimal learning saturates the rotors and ends above the PID alone; the
    constrained laws (nonlinear prediction, 150 rad/s slew limit) keep every commanded
    rotor speed within the limits from trial 2, never clip, keep the slew limit and
    learn monotonically below the PID."""
    c = claims(rotor_study)
    laws = rotor_study.laws["step"]
    pid = rotor_study.pid["step"].error_norms[0]
    assert c["norm_optimal.saturates"] and not c["norm_optimal.below_pid"]
    for law in ("constrained_norm_optimal", "projected_gradient"):
        for claim in ("within_limits", "no_clipping", "slew_kept", "monotone", "below_pid"):
            assert c[f"{law}.{claim}"], (law, claim)
    assert laws["constrained_norm_optimal"].error_norms[-1] < pid / 3
    # independently of the claims' code: the commanded speeds from the logged torques
    p = HummingbirdParams()
    w = np.stack([rotor_speeds(u, p) for u in laws["constrained_norm_optimal"].signals["u_total"]])
    assert w[1:].min() >= p.omega_min * (1 - 1e-6) and w[1:].max() <= p.omega_max
    assert np.abs(np.diff(w[1:], axis=2)).max() <= 150.0 * (1 + 1e-5)
    assert saturated_samples(laws["constrained_norm_optimal"]).sum() == 0
    # gradient steps are small on this step: no rotor reaches a limit, so the
    # projection never acts and projected gradient equals gradient
    assert c["gradient.within_limits"] and c["gradient.monotone"]
    np.testing.assert_allclose(
        laws["projected_gradient"].error_norms, laws["gradient"].error_norms, rtol=1e-6
    )

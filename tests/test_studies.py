"""`ilc-opt compare` and `ilc-opt rotor-limits` on shortened runs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ilc_opt.cli import main
from ilc_opt.models.hummingbird import HummingbirdParams, rotor_speeds
from ilc_opt.studies.bench import LAW_NAMES, saturated_samples
from ilc_opt.studies.rotor_limits import claims, limit_excess, run_rotor_limits


def test_compare_writes_every_law_in_the_paper_schema(tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["compare", "--trials", "2", "--out", str(out)]) == 0
    assert "Trajectory sine" in capsys.readouterr().out
    doc = json.loads((out / "results.json").read_text())
    laws = doc["trajectories"]["sine"]["laws"]
    assert set(laws) == set(LAW_NAMES)
    for entry in laws.values():
        assert set(entry["error_norms"]) == {"phi", "theta", "psi"}
        for key in ("rotor_speed_max", "rotor_speed_min", "saturated_samples"):
            assert len(entry[key]) == 2
    assert (out / "convergence_sine.png").stat().st_size > 1000


def test_compare_refuses_unknown_laws(capsys):
    with pytest.raises(SystemExit):
        main(["compare", "--laws", "nonsense"])
    assert "invalid choice" in capsys.readouterr().err


@pytest.fixture(scope="module")
def rotor_study():
    return run_rotor_limits(trials=5)


def test_limit_excess_matches_the_mixer(rotor_study):
    """Recomputed independently from the logged total torques."""
    p = HummingbirdParams()
    hist = rotor_study.laws["step"]["norm_optimal"]
    for k in range(hist.trials):
        w = rotor_speeds(hist.signals["u_total"][k], p)
        want = max(w.max() - p.omega_max, p.omega_min - w.min())
        assert np.isclose(limit_excess(hist)[k], want)


def test_rotor_limits_study_as_measured(rotor_study):
    """What the study reports on the paper's step (see the issue note): aggressive
    unconstrained norm-optimal learning saturates the rotors and ends above the PID
    alone, the rotor-limited QP law ends well below it, and the limit excess of its
    commands stays far below the unconstrained law's."""
    c = claims(rotor_study)
    laws = rotor_study.laws["step"]
    pid = rotor_study.pid["step"].error_norms[0]
    assert c["norm_optimal.saturates"] and not c["norm_optimal.below_pid"]
    assert c["constrained_norm_optimal.below_pid"]
    assert laws["constrained_norm_optimal"].error_norms[-1] < pid / 3
    free, bounded = (limit_excess(laws[k]) for k in ("norm_optimal", "constrained_norm_optimal"))
    assert np.all(bounded[1:] < free[1:] / 5)
    assert (
        saturated_samples(laws["constrained_norm_optimal"]).sum()
        < saturated_samples(laws["norm_optimal"]).sum()
    )
    # gradient steps are small on this step: no rotor reaches a limit, so the
    # projection never acts and projected gradient equals gradient
    assert c["gradient.within_limits"] and c["gradient.monotone"]
    np.testing.assert_allclose(
        laws["projected_gradient"].error_norms, laws["gradient"].error_norms, rtol=1e-6
    )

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
    report,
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


def test_each_trajectory_checks_only_the_claims_the_paper_makes_for_it(study):
    """Sinusoid (Table III): gradient monotone, below PID, Table III's ratio to PID;
    optimal gain monotone (eq 44). Step (Fig. 8, Table IV): gradient monotone to trial 6
    and Fig. 8's reduction by trial 6; optimal gain below PID and monotone."""
    sine = check_claims(study, "sine", PAPER_LAWS)
    assert set(sine) == {
        f"{law}.{ch}.{key}"
        for ch in ("phi", "theta")
        for law, key in (
            ("gradient", "monotone"),
            ("gradient", "below_pid_from_trial_2"),
            ("gradient", "ratio_by_last"),
            ("optimal_gain", "monotone"),
        )
    }
    assert all(sine.values()), [k for k, ok in sine.items() if not ok]
    step = check_claims(study, "step", PAPER_LAWS)
    assert not any(key.endswith("ratio_by_last") for key in step)  # a sinusoid claim only
    assert {k.split(".")[-1] for k in step} == {
        "monotone_to_trial_6",
        "ratio_by_trial_6",
        "below_pid_from_trial_2",
        "monotone",
    }


def test_claims_are_checked_against_independent_norms(study):
    """The claim checker agrees with norms recomputed from the raw outputs."""
    pid = study.pid["sine"]
    ref = pid.reference
    pid_phi = np.linalg.norm(ref[0] - pid.outputs[0, 0])
    hist = study.laws["sine"]["gradient"]
    phi = np.linalg.norm(ref[0][None] - hist.outputs[:, 0], axis=1)
    assert np.all(np.diff(phi) <= 0)
    assert phi[-1] <= pid_phi / (2.82 / 0.303)  # Table III: PID 2.82, 0.303 at trial 16
    # trial 1 has zero ILC input: it is the PID baseline itself
    np.testing.assert_allclose(phi[0], pid_phi, rtol=1e-12)
    step = study.laws["step"]["gradient"]
    for i, ch in enumerate(("phi", "theta")):
        e = np.linalg.norm(step.reference[i][None] - step.outputs[:, i], axis=1)
        want = e[0] / e[5] >= 1.315 / 0.548  # Fig. 8: 1.315 -> 0.548 by the 6th iteration
        assert check_claims(study, "step")[f"gradient.{ch}.ratio_by_trial_6"] is bool(want)


def test_report_prints_the_papers_figure_beside_ours_and_a_verdict(study):
    text = report(study)
    lines = text.splitlines()
    verdicts = [line for line in lines if line.startswith("verdict on ")]
    assert [v.split(":")[0] for v in verdicts] == ["verdict on sine", "verdict on step"]
    assert verdicts[0] == "verdict on sine: all 8 of the paper's claims hold"
    step = check_claims(study, "step", PAPER_LAWS)
    held = sum(step.values())
    if held == len(step):
        assert verdicts[1] == f"verdict on step: all {len(step)} of the paper's claims hold"
    else:
        assert verdicts[1].startswith(
            f"verdict on step: {held} of the paper's {len(step)} claims hold on our bench; not: "
        )
    claims = [line for line in lines if line.lstrip().startswith(("[holds]", "[fails]"))]
    assert len(claims) == 16 and all("; ours " in c and "; paper " in c for c in claims)
    assert any("Table III" in c for c in claims) and any("Fig. 8" in c for c in claims)
    assert "tenfold" not in text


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
    assert main(["paper", "--out", str(out), "--trials", "2", "--quiet"]) == 0
    captured = capsys.readouterr()
    printed = captured.out
    assert captured.err == ""  # --quiet, and stderr is no terminal here anyway
    assert "Trajectory sine" in printed and "Trajectory step" in printed
    assert "constrained_norm_optimal.within_limits=yes" in printed
    doc = json.loads((out / "results.json").read_text())
    assert doc["provenance"]["settings"]["trials"] == 2
    assert doc["provenance"]["command_line"][:2] == ["ilc-opt", "paper"]
    assert doc["rotor_slew_limit"] == 150.0
    entry = doc["trajectories"]["step"]["laws"]["constrained_norm_optimal"]
    slew = entry["commanded_rotor_slew_max"]
    assert len(slew) == 2 and slew[1] <= 150.0 * 1.005
    # the rotor-limited law's slew-limited QP is solved stage-wise, no fallback to PIQP
    for trajectory in doc["trajectories"].values():
        assert trajectory["laws"]["constrained_norm_optimal"]["qp_backend"] == ["stagewise", None]
        assert trajectory["laws"]["gradient"]["qp_backend"] is None
    assert len(doc["trajectories"]["sine"]["laws"]["gradient"]["error_norms"]["phi"]) == 2
    for name in ("convergence_sine.png", "tracking_step_gradient.png", "inputs_sine_gradient.png"):
        assert (out / name).stat().st_size > 1000


def test_cli_reports_ilc_errors_in_one_line(capsys):
    assert main(["paper", "--trials", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ilc-opt paper: error: trials") and "\n" not in err


def _rows(text: str, trajectory: str, law: str) -> dict[int, list[str]]:
    """The table's rows of ``law`` on ``trajectory``: trial -> its cells (phi ... all, sat)."""
    section = text.split(f"Trajectory {trajectory}:")[1].split("\n\n")[0].splitlines()
    rows, current = {}, None
    for line in section[2:]:
        cells = line.split()
        if cells[0] == "↳":
            continue
        if not cells[0].isdigit():
            current = cells.pop(0)
        if current == law and cells[0].isdigit():
            rows[int(cells[0])] = cells[1:]
    return rows


def test_the_divergence_note_speaks_of_norms_the_table_shows(study):
    """The note under a diverged law names ‖e‖ over all channels at three trials: each of them
    is a row of the table, with that number in its column ``all`` (recomputed from the
    outputs)."""
    import re

    from ilc_opt.studies.claims import rad

    text = table(study)
    hist = study.laws["step"]["norm_optimal"]
    (note,) = [line for line in text.splitlines() if "diverged at trial" in line]
    k, best_norm, best, last_norm, last = re.search(
        r"diverged at trial (\d+): ‖e‖ over all channels \(column all\) ([\d.]+) rad at trial "
        r"(\d+) .* → ([\d.]+) rad at trial (\d+)",
        note,
    ).groups()
    rows = _rows(text, "step", "norm_optimal")
    e = np.linalg.norm(hist.reference[None] - hist.outputs, axis=(1, 2))  # independently
    for trial, shown in ((int(best), best_norm), (int(last), last_norm)):
        assert rows[trial][3] == shown == rad(e[trial - 1])
    assert int(k) in rows  # the trial where it diverged is a row too
    assert set(rows) >= {1, 3, 6, 16}  # and the paper's rows stay


def test_json_and_notes_say_the_rotor_speeds_are_commanded(study):
    from ilc_opt.models.hummingbird import HummingbirdParams

    doc = json.loads(json.dumps(results_dict(study)))
    entry = doc["trajectories"]["step"]["laws"]["norm_optimal"]
    assert not {"rotor_speed_max", "rotor_speed_min", "rotor_slew_max"} & set(entry)
    p = HummingbirdParams()
    # the commanded speeds leave the limits, the applied ones (the rotors' own) do not
    assert max(entry["commanded_rotor_speed_max"]) > p.omega_max
    assert max(entry["applied_rotor_speed_max"]) <= p.omega_max * (1 + 1e-12)
    assert min(entry["applied_rotor_speed_min"]) >= p.omega_min * (1 - 1e-12)
    hist = study.laws["step"]["norm_optimal"]
    np.testing.assert_allclose(
        entry["applied_rotor_speed_max"], hist.signals["rotor_speeds"].max(axis=(1, 2))
    )
    (note,) = [n for n in entry["notes"] if n.startswith("saturates")]
    assert "the rotor speeds it commands ±" in note and "which the rotors clip to" in note


def test_the_report_prints_no_raw_dict_and_its_clipping_counts_are_the_tables(study):
    text = report(study)
    assert "{'" not in text and "': " not in text
    for traj in ("sine", "step"):
        (line,) = [x for x in text.splitlines() if x.strip().startswith(f"{traj}: most samples")]
        for law in study.laws[traj]:
            rows = _rows(table(study), traj, law)
            sat = [int(cells[-1]) for cells in rows.values()]
            if max(sat):
                k = max(rows, key=lambda t: int(rows[t][-1]))
                assert f"{law} {max(sat)} of 400" in line and f"trial {k})" in line
            else:
                assert f"{law} none" in line


def test_each_claim_cites_the_papers_figure_of_its_channel_and_ours_as_the_table_prints(study):
    """Roll φ claims cite φ, pitch θ claims θ; our numbers are a channel's norms at a trial
    (as the table and the convergence figure show them), each printed as the table does."""
    import re

    from ilc_opt.studies.claims import rad

    text = report(study)
    lines = [x for x in text.splitlines() if x.lstrip().startswith(("[holds]", "[fails]"))]
    for line in lines:
        paper = line.split("; paper ")[1]
        if "roll φ" in line:
            assert "θ " not in paper or "φ" in paper
        if "pitch θ" in line:
            assert "φ " not in paper or "θ" in paper
    assert any("roll φ" in x and "φ 1.93, 1.38, 0.331, 0.303" in x for x in lines)
    assert any("pitch θ" in x and "θ 1.92, 1.38, 0.332, 0.309" in x for x in lines)
    for line in lines:
        law = line.split("] ")[1].split(",")[0]
        i = 0 if "roll φ" in line else 1
        traj = "sine" if line in text.split("the paper's claims on step")[0] else "step"
        hist, pid = study.laws[traj][law], study.pid[traj]
        shown = {rad(v) for v in hist.channel_error_norms[:, i]} | {
            rad(pid.channel_error_norms[0, i])
        }
        ours = line.split("; ours ")[1].split("; paper ")[0]
        for number in re.findall(r"\d+\.\d{4}", ours):
            assert number in shown, (number, line)

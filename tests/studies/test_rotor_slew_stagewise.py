"""The study's rotor-limited law on the Hummingbird bench: its slew limit (a rate limit on
``u_total``, a signal of relative degree 0) solved by the stage-wise interior point.

Independent references: PIQP and Clarabel on the same QPs (the flat QP of the same trial
value, a general sparse interior point and a conic one), the QP's rows evaluated on the
solution, and the exact (nonlinear) slew limit measured on the law's prediction.
"""

from __future__ import annotations

import numpy as np

import ilc_opt as ilc
from ilc_opt.constraints import measures
from ilc_opt.qp.backends.stagewise import StagewiseWorkspace
from ilc_opt.qp.result import _precondition
from ilc_opt.qp.solve import solve_trial, solver_settings


def test_the_rotor_slew_limit_is_solved_stagewise_at_piqps_and_clarabels_optimum(monkeypatch):
    from ilc_opt.models.hummingbird import rotor_speed_limits
    from ilc_opt.studies.hummingbird_setup import PaperSetup, bench

    N = 100
    setup = PaperSetup(duration=N * 0.02, step_time=N * 0.02 / 8)
    ref = setup.references()["step"]
    plant = bench(setup, ref)
    first = plant.run(np.zeros((3, N)))  # the PID alone
    model, total = plant.linear_model(), plant.linear_model("u_total")
    rotors = rotor_speed_limits(total, slew=setup.rotor_slew)  # 150 rad/s per sample
    law = ilc.make_law(
        "constrained_norm_optimal",
        model,
        **setup.hyper_for("constrained_norm_optimal", model, rotors),
    )
    assert law.solver == "stagewise" and rotors.model.relative_degree == 0
    seen = []
    original = StagewiseWorkspace.solve

    def spy(self, trial, **kw):
        seen.append((trial, original(self, trial, **kw)))
        return seen[-1][1]

    monkeypatch.setattr(StagewiseWorkspace, "solve", spy)
    monkeypatch.setenv("ILC_OPT_JIT", "0")  # interpreted: the same operations, no compile
    res = law.update(np.zeros((3, N)), ref - first.y, y=first.y, signals=first.signals)
    # Every QP of the linearised slew limit (φ = √v, linearised again until it holds) was
    # solved by the interior point itself, the rate rows reading the last sample carried.
    assert len(seen) > 1 and {r.solver for _, r in seen} == {"stagewise"}
    assert law._workspaces[N].fallbacks == 0
    assert all(trial.carried is not None for trial, _ in seen)
    scale = abs(seen[0][1].objective)  # the first QP's: the later ones step from near its optimum
    for trial, ours in seen[:1] + seen[-2:]:
        for solver in ("piqp", "clarabel"):
            ref_qp = solve_trial(trial, solver, solver_settings(solver, None))
            assert abs(ours.objective - ref_qp.objective) <= 1e-7 * scale, solver
        flat = trial.flat()
        z, Gz = ours.x, flat["G"] @ ours.x
        band = flat["h"] - flat["h_lower"]
        assert np.max(np.maximum(flat["h_lower"] - Gz, Gz - flat["h"]) / band) <= 1e-8
        assert np.abs(flat["A"] @ z).max() <= 1e-10 * np.abs(z).max()
        # The multipliers: stationarity of the preconditioned flat QP.
        P, q, G, _, A, _, _, _ = _precondition(*(flat[k] for k in ("P", "q", "G", "h", "A", "b")))
        y = ours.duals
        grad = P @ z + q + G.T @ y["ineq"] + A.T @ y["eq"] + y["box"]
        assert np.abs(grad).max() <= 1e-7 * (1 + np.abs(q).max())
    # The exact slew limit holds on the law's prediction, to the law's tolerance, and binds.
    report = res.info["prediction"]
    assert report["converged"]
    worst = measures.violation(law.posed_bounds, None, res.info["predicted_signals"])
    assert max(worst.values()) <= 1e-7
    speeds = np.sqrt(law.posed_bounds.values(rotors, res.info["predicted_signals"]["u_total"]))
    assert np.sum(np.abs(np.diff(speeds, axis=1)) > setup.rotor_slew * (1 - 1e-6)) > 0

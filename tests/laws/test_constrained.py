"""Constrained laws: the QP against independent solutions, KKT conditions, failures."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
import scipy.optimize

import ilc_opt as ilc
from ilc_opt import lifted_matrix, to_lifted
from ilc_opt.laws.constrained.posed import stage_form
from ilc_opt.laws.gradient import GradientILC

SOLVERS = ["piqp", "osqp"] + (["clarabel"] if importlib.util.find_spec("clarabel") else [])
N = 25


def dense_problem(model, e, q, r):
    """``H``, ``g`` of ``½ Δuᵀ H Δu − gᵀ Δu`` (norm-optimal cost / 2) from the dense G."""
    G = lifted_matrix(model, e.shape[1])
    H = q * G.T @ G + r * np.eye(G.shape[1])
    return G, H, q * G.T @ to_lifted(e)


@pytest.fixture
def system(make_model, rng):
    model = make_model(n=4, m=2, p=2)
    e = rng.standard_normal((2, N))
    return model, e


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("r", [0, 1, 2])
def test_without_active_constraints_equals_norm_optimal(make_model, rng, solver, r):
    model = make_model(n=4, m=2, p=2, relative_degree=r)
    e, u = rng.standard_normal((2, N)), rng.standard_normal((2, N))
    want = ilc.NormOptimalILC(model, 3.0, 0.5).update(u, e).u
    got = ilc.ConstrainedNormOptimalILC(model, 3.0, 0.5, solver=solver).update(u, e).u
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6 * np.abs(want).max())


@pytest.mark.parametrize("solver", SOLVERS)
def test_input_bounds_match_bounded_least_squares(system, solver):
    """Box-bounded norm-optimal step = scipy's bounded least squares (lsq_linear)."""
    model, e = system
    q, r, umax = 2.0, 0.1, 0.4
    u = np.zeros((2, N))
    G = lifted_matrix(model, N)
    A = np.vstack([np.sqrt(q) * G, np.sqrt(r) * np.eye(2 * N)])
    b = np.concatenate([np.sqrt(q) * to_lifted(e), np.zeros(2 * N)])
    ref = scipy.optimize.lsq_linear(A, b, bounds=(-umax, umax), tol=1e-12, method="bvls")
    law = ilc.ConstrainedNormOptimalILC(
        model, q, r, solver=solver, bounds=ilc.Bounds(u_min=-umax, u_max=umax)
    )
    res = law.update(u, e)
    assert np.sum(np.isclose(np.abs(ref.x), umax)) > 0, "the test needs active bounds"
    np.testing.assert_allclose(to_lifted(res.u), ref.x, atol=1e-5)
    assert np.abs(res.u).max() <= umax + 1e-7


def kkt_residual(H, g, x, rows, rhs):
    """Stationarity residual with the best non-negative multipliers on active rows."""
    slack = rhs - rows @ x
    active = slack < 1e-6 * (1 + np.abs(rhs))
    grad = H @ x - g
    if not active.any():
        return np.linalg.norm(grad), slack
    _, res = scipy.optimize.nnls(rows[active].T, -grad)
    return res, slack


@pytest.mark.parametrize("solver", SOLVERS)
def test_kkt_conditions_with_rate_and_output_bounds(system, solver):
    model, e = system
    q, r = 1.0, 0.05
    u = np.zeros((2, N))
    y = np.zeros((2, N))
    law = ilc.ConstrainedNormOptimalILC(
        model, q, r, solver=solver, bounds=ilc.Bounds(du_max=0.15, y_min=-0.8, y_max=0.8)
    )
    x = to_lifted(law.update(u, e, y=y).u)
    G, H, g = dense_problem(model, e, q, r)
    D = np.kron(np.eye(N - 1, N, k=1) - np.eye(N - 1, N), np.eye(2))
    rows = np.vstack([D, -D, G, -G])
    rhs = np.concatenate([0.15 * np.ones(2 * (N - 1))] * 2 + [0.8 * np.ones(2 * N)] * 2)
    res, slack = kkt_residual(H, g, x, rows, rhs)
    assert slack.min() > -1e-6  # primal feasible
    assert (slack < 1e-6).sum() > 0, "the test needs active constraints"
    assert res < 1e-5 * np.linalg.norm(g)  # stationary with λ ≥ 0 on the active rows
    # For a convex QP these KKT conditions are sufficient: x is the optimum.


def test_predictions_start_from_the_measured_trial(system):
    """y bounds use y_k + G Δu: with the law's model = the plant's, the next
    trial's measured outputs respect them although the plant has an offset the
    model does not know."""
    model, _ = system
    rng = np.random.default_rng(3)
    offset = 0.3 * rng.standard_normal((2, N))
    plant = ilc.LinearPlant(model, offset=offset)
    ref = 2.0 * np.ones((2, N))
    law = ilc.ConstrainedNormOptimalILC(model, 10.0, 0.01, bounds=ilc.Bounds(y_max=1.0))
    hist = ilc.run_trials(plant, law, ref, 4)
    assert hist.outputs[1:].max() <= 1.0 + 1e-5
    assert np.isclose(hist.outputs[-1].max(), 1.0, atol=1e-4)  # the bound is active


def test_cost_decreases_monotonically_on_the_model(system):
    """Δu = 0 is feasible when u_k is, so ‖e_{k+1}‖²_Q + ‖Δu‖²_R ≤ ‖e_k‖²_Q."""
    model, _ = system
    rng = np.random.default_rng(4)
    ref = rng.standard_normal((2, N))
    law = ilc.ConstrainedNormOptimalILC(
        model, 1.0, 0.1, bounds=ilc.Bounds(u_min=-0.3, u_max=0.3, du_max=0.2)
    )
    hist = ilc.run_trials(ilc.LinearPlant(model), law, ref, 6)
    assert np.all(np.diff(hist.error_norms) <= 1e-9)
    assert np.abs(hist.inputs).max() <= 0.3 + 1e-7


def test_signal_constraint_on_a_logged_signal(system):
    """A SignalConstraint bounds T s + c with s predicted from the plant's log."""
    model, e = system
    ident = ilc.LinearModel(
        np.zeros((1, 1)), np.zeros((1, 2)), np.zeros((2, 1)), np.eye(2), dt=model.dt
    )  # s = u (r = 0)
    T = np.array([[1.0, 1.0]])
    cons = ilc.SignalConstraint("u_total", ident, lower=-0.2, upper=0.25, matrix=T, offset=[0.05])
    law = ilc.ConstrainedNormOptimalILC(model, 1.0, 0.01, bounds=ilc.Bounds(signal_bounds=[cons]))
    u = 0.01 * np.ones((2, N))
    res = law.update(u, e, y=np.zeros((2, N)), signals={"u_total": u})
    s = T @ res.u + 0.05
    assert s.min() >= -0.2 - 1e-6 and s.max() <= 0.25 + 1e-6
    assert np.isclose(s.max(), 0.25, atol=1e-5) or np.isclose(s.min(), -0.2, atol=1e-5)
    with pytest.raises(ilc.DimensionError, match="u_total"):
        law.update(u, e, y=np.zeros((2, N)), signals={})


def test_projected_gradient_without_constraints_is_gradient(system):
    model, e = system
    u = np.zeros((2, N))
    want = GradientILC(model).update(u, e).u
    got = ilc.ProjectedGradientILC(model).update(u, e).u
    np.testing.assert_allclose(got, want, atol=1e-6 * np.abs(want).max())


def test_projection_onto_a_box_is_clipping(system):
    """Π onto {u_min ≤ u ≤ u_max} is the elementwise clip of the gradient step."""
    model, e = system
    u = np.zeros((2, N))
    step = GradientILC(model).update(u, e).u
    bound = 0.5 * np.abs(step).max()
    res = ilc.ProjectedGradientILC(model, bounds=ilc.Bounds(u_min=-bound, u_max=bound)).update(u, e)
    np.testing.assert_allclose(res.u, np.clip(step, -bound, bound), atol=1e-7)
    np.testing.assert_allclose(res.info["unprojected"], step, atol=1e-12)


def test_bounds_that_cannot_hold_are_refused_before_any_trial(system):
    model, _ = system

    class CountingPlant(ilc.LinearPlant):
        runs = 0

        def run(self, u):
            CountingPlant.runs += 1
            return super().run(u)

    plant = CountingPlant(model)
    ref = np.ones((2, N))
    with pytest.raises(ilc.InfeasibleError, match="exceeds upper bound"):
        ilc.run_trials(
            plant,
            ilc.ConstrainedNormOptimalILC(model, 1, 1, bounds=ilc.Bounds(u_min=1, u_max=0)),
            ref,
            3,
        )
    with pytest.raises(ilc.InfeasibleError, match="u0"):
        law = ilc.ConstrainedNormOptimalILC(model, 1, 1, bounds=ilc.Bounds(u_min=-0.1, u_max=0.1))
        ilc.run_trials(plant, law, ref, 3, u0=np.ones((2, N)))
    assert CountingPlant.runs == 0


def test_infeasible_qp_ends_the_run_with_the_history_saved(system, tmp_path):
    model, _ = system
    ref = np.ones((2, N))
    law = ilc.ConstrainedNormOptimalILC(
        model, 1, 1, bounds=ilc.Bounds(u_min=-1e-3, u_max=1e-3, y_min=50.0)
    )
    path = tmp_path / "h.npz"
    with pytest.raises(ilc.InfeasibleError, match="after trial 1") as info:
        ilc.run_trials(ilc.LinearPlant(model), law, ref, 5, save_to=path)
    assert isinstance(info.value, ilc.ILCError) and isinstance(info.value, RuntimeError)
    assert info.value.history.trials == 1
    saved = ilc.History.load(path)
    np.testing.assert_array_equal(saved.outputs, info.value.history.outputs)


def test_solver_failures_are_errors_not_none(system):
    """A solve stopped early is a SolverError that says the constraints can hold."""
    model, e = system
    u = np.zeros((2, N))
    for solver in SOLVERS:
        law = ilc.ConstrainedNormOptimalILC(
            model,
            1,
            1e-3,
            solver=solver,
            solver_settings={"max_iter": 2},
            bounds=ilc.Bounds(u_min=-0.01, u_max=0.01),
        )
        with pytest.raises(ilc.SolverError, match=r"status.*can hold") as info:
            law.update(u, e)
        assert not isinstance(info.value, ilc.InfeasibleError)


def test_unknown_solvers_and_settings_are_refused_at_construction(system):
    model, _ = system
    with pytest.raises(ilc.ParameterError, match="qpsolvers backend"):
        ilc.ConstrainedNormOptimalILC(model, 1, 1, solver="no_such_solver")
    with pytest.raises(ilc.SolverError, match="not installed"):
        ilc.ProjectedGradientILC(model, solver="qpswift")  # a qpsolvers backend, not installed
    with pytest.raises(ilc.ParameterError, match="polishing"):  # the osqp 0.6 name
        ilc.ConstrainedNormOptimalILC(model, 1, 1, solver="osqp", solver_settings={"polish": True})
    with pytest.raises(ilc.ParameterError, match="no settings"):  # qpsolvers would drop it
        ilc.ConstrainedNormOptimalILC(model, 1, 1, solver_settings={"eps_absolute": 1e-9})
    law = ilc.ConstrainedNormOptimalILC(model, 1, 1, solver="osqp")
    assert law.solver_settings["polishing"] is True and "polish" not in law.solver_settings


def test_warm_start_reuses_the_previous_solution(system):
    model, e = system
    law = ilc.ConstrainedNormOptimalILC(
        model, 1.0, 0.1, solver="osqp", bounds=ilc.Bounds(u_min=-0.3, u_max=0.3)
    )
    u = np.zeros((2, N))
    first = law.update(u, e)
    np.testing.assert_array_equal(law._warm[N], first.info["qp"].x)
    again = law.update(u, e)  # same data, warm-started at the solution
    np.testing.assert_allclose(again.u, first.u, atol=1e-7)


def test_sparse_qp_has_linear_size(make_model):
    """O(N) non-zeros: doubling N doubles (about) the non-zeros of every matrix."""
    model = make_model(n=4, m=2, p=2)
    law = ilc.ConstrainedNormOptimalILC(
        model, 1.0, 0.1, bounds=ilc.Bounds(u_min=-1, u_max=1, du_max=1)
    )
    sizes = []
    for n_samples in (100, 200):
        posed = law.prepared(n_samples)
        P = stage_form(posed, law._cost, {}, 0.0).hessian
        sizes.append(P.nnz + posed.dynamics.nnz + posed.M.nnz)
    assert sizes[1] < 2.2 * sizes[0]


def test_bad_constraint_data_is_refused(system):
    model, e = system
    u = np.zeros((2, N))
    with pytest.raises(ilc.ParameterError, match="du_max"):
        ilc.ConstrainedNormOptimalILC(model, 1, 1, bounds=ilc.Bounds(du_max=-0.1)).update(u, e)
    law = ilc.ConstrainedNormOptimalILC(model, 1, 1, bounds=ilc.Bounds(y_max=1.0))
    with pytest.raises(ilc.DimensionError, match="y"):
        law.update(u, e, y=np.zeros((N, 2)))  # transposed
    with pytest.raises(ilc.DimensionError, match="u0"):
        law.check_initial(np.zeros(N))


# -- weights, relaxation, rate limits, tightening, logged signals ------------------------
def test_input_weight_smoothness_and_relaxation_without_active_constraints(system, rng):
    """u + α Δu*, Δu* = (GᵀQG + R + S + DᵀWD)⁻¹ (GᵀQ e − (S + DᵀWD) u), by numpy."""
    model, e = system
    u = rng.standard_normal((2, N))
    q, r, s, w, alpha = 2.0, 0.1, 0.3, 0.7, 0.5
    G = lifted_matrix(model, N)
    D = np.kron(np.eye(N - 1, N, k=1) - np.eye(N - 1, N), np.eye(2))
    W = s * np.eye(2 * N) + w * D.T @ D
    du = np.linalg.solve(
        q * G.T @ G + r * np.eye(2 * N) + W, q * G.T @ to_lifted(e) - W @ to_lifted(u)
    )
    want = u + alpha * du.reshape(N, 2).T
    law = ilc.ConstrainedNormOptimalILC(
        model, q, r, S=s, smoothness=w, alpha=alpha, bounds=ilc.Bounds(u_max=1e3)
    )
    np.testing.assert_allclose(law.update(u, e).u, want, rtol=1e-6, atol=1e-7)


def identity_signal(model):
    """``s = u`` (relative degree 0), for constraints on the input through a signal."""
    m = model.n_inputs
    return ilc.LinearModel(
        np.zeros((1, 1)), np.zeros((1, m)), np.zeros((m, 1)), np.eye(m), model.dt
    )


def test_signal_rate_limit_is_optimal_by_kkt(system):
    """|Δ_t (T s)| ≤ rate with s = u: feasible, active and stationary with λ ≥ 0."""
    model, e = system
    q, r, rate = 1.0, 0.05, 0.08
    T = np.array([[1.0, -0.5]])
    cons = ilc.SignalConstraint("s", identity_signal(model), matrix=T, rate=rate)
    u = np.zeros((2, N))
    law = ilc.ConstrainedNormOptimalILC(model, q, r, bounds=ilc.Bounds(signal_bounds=[cons]))
    x = to_lifted(law.update(u, e, signals={"s": u}).u)
    _, H, g = dense_problem(model, e, q, r)
    D = np.kron(np.eye(N - 1, N, k=1) - np.eye(N - 1, N), T)
    rows = np.vstack([D, -D])
    res, slack = kkt_residual(H, g, x, rows, rate * np.ones(2 * (N - 1)))
    assert slack.min() > -1e-7 and (slack < 1e-6).sum() > 0
    assert res < 1e-5 * np.linalg.norm(g)


def test_a_nonlinear_rate_limit_is_met_exactly_on_the_linear_prediction(system):
    """Rate limit on φ(v) = v³ (rate_of): linearised and re-solved until the limit on
    the exact φ holds and binds (Newton: a few QPs)."""
    model, e = system
    cube = lambda v: (v**3, 3 * v**2)  # noqa: E731
    cons = ilc.SignalConstraint(
        "s", identity_signal(model), matrix=[[1.0, 0.0]], offset=[3.0], rate=0.05, rate_of=cube
    )
    u = np.zeros((2, N))
    law = ilc.ConstrainedNormOptimalILC(model, 1.0, 0.01, bounds=ilc.Bounds(signal_bounds=[cons]))
    res = law.update(u, e, signals={"s": u})
    v = res.u[0] + 3.0  # the constrained row at the next input (s = u exactly)
    change = np.abs(np.diff(v**3))
    assert change.max() <= 0.05 * (1 + 1e-6) and change.max() >= 0.05 * (1 - 1e-6)
    assert res.info["prediction"]["converged"] and res.info["prediction"]["iterations"] > 1


def test_a_constraint_on_a_signal_the_plant_does_not_log_is_refused_before_any_trial(system):
    model, _ = system
    plant = ilc.LinearPlant(model, signal_models={"V": identity_signal(model)})
    cons = ilc.SignalConstraint("u_total", identity_signal(model), upper=1.0)
    law = ilc.ConstrainedNormOptimalILC(model, 1.0, 0.1, bounds=ilc.Bounds(signal_bounds=[cons]))
    with pytest.raises(ilc.DimensionError, match=r"'u_total'.*logs only \['V'\]"):
        ilc.run_trials(plant, law, np.ones((2, N)), 3)


def test_a_biproper_signal_is_predicted_on_its_own_grid(make_model, rng):
    """Output r = 1, signal r = 0 (a loop's total input): the law's prediction of the
    next trial's signal is what the plant then logs, sample for sample."""
    model = make_model(4, 1, 1)
    total = ilc.LinearModel(model.A, model.B, rng.standard_normal((1, 4)), [[1.0]], model.dt)
    offset = 0.1 * rng.standard_normal((1, N))
    plant = ilc.LinearPlant(model, signal_models={"V": (total, offset)})
    cons = ilc.SignalConstraint("V", total, lower=-0.3, upper=0.3)
    law = ilc.ConstrainedNormOptimalILC(model, 10.0, 1e-3, bounds=ilc.Bounds(signal_bounds=[cons]))
    hist = ilc.run_trials(plant, law, np.ones((1, N)), 3)
    first = law.update(hist.inputs[1], hist.errors[1], hist.outputs[1], {"V": hist.signals["V"][1]})
    measured = plant.run(first.u).signals["V"]
    np.testing.assert_allclose(first.info["predicted_signals"]["V"], measured, atol=1e-12)
    assert np.abs(hist.signals["V"][1:]).max() <= 0.3 + 1e-7
    assert np.isclose(np.abs(hist.signals["V"][1:]).max(), 0.3, atol=1e-6)  # it binds

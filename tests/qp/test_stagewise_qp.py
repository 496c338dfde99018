"""The constrained laws' ``"stagewise"`` backend: the stage form, the Riccati solve, the method.

Independent references: the sparse QP itself evaluated on dynamics-feasible
points (the stage form must be the same function), a dense condensed solve of
each Newton system, Clarabel on the dense condensed constrained problem
(``qp_cases.dense_reference``) and PIQP on the same sparse QP.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse as sp
from qp_cases import cost, dense_reference, random_case, rate_case, violation

import ilc_opt as ilc
from ilc_opt.qp.backends._stage_ipm import StageIPM, _Steps
from ilc_opt.qp.backends.stagewise import StagewiseWorkspace
from ilc_opt.qp.result import _precondition, one_sided
from ilc_opt.qp.solve import solve_qp, solve_trial, solver_settings
from ilc_opt.qp.stages import stage_qp


def _captured(law, u, e, y=None, signals=None) -> dict:
    """The QP the law hands its workspace (and the workspace's result), by a spy."""
    seen = {}
    original = StagewiseWorkspace.solve

    def spy(self, trial, **kw):
        seen.update(trial.flat(), trial=trial)
        seen["result"] = original(self, trial, **kw)
        return seen["result"]

    StagewiseWorkspace.solve = spy
    try:
        law.update(u, e, y=y, signals=signals)
    finally:
        StagewiseWorkspace.solve = original
    return seen


def _stage_form(seen):
    """The stages of the captured QP, its objective preconditioned as the backend scales it,
    and its rows one-sided."""
    P, q, *_, scale, _ = _precondition(seen["P"], seen["q"], None, None, None, None)
    G, h, _, _ = one_sided(seen["G"], seen["h"], seen["h_lower"])
    return stage_qp(seen["trial"], scale), P, q, G, h


def _simulated(qp, v):
    """Stage variables ``w`` meeting the dynamics for the inputs ``v`` ``(N, m)``."""
    N, n = qp.N, qp.n
    x = np.zeros((N + 1, n))
    for t in range(N):
        A = qp.A if qp.A.ndim == 2 else qp.A[t]
        B = qp.B if qp.B.ndim == 2 else qp.B[t]
        x[t + 1] = A @ x[t] + B @ v[t]
    w = np.zeros((N + 1, n + qp.m))
    w[:, :n], w[:N, n:] = x, v
    return w


def _two_block_law(N=40, rate=None, **kw):
    """A 2-state SISO loop and a signal of a one-state filter of the input: two state blocks."""
    model = ilc.LinearModel([[0.9, 0.1], [0.0, 0.7]], [[0.0], [1.0]], [[1.0, 0.0]], None, 0.1)
    lag = ilc.LinearModel([[0.5]], [[1.0]], [[1.0]], [[0.2]], 0.1)
    signal = ilc.SignalConstraint("f", lag, lower=-0.5, upper=0.5, rate=rate)
    bounds = ilc.Bounds(u_max=0.8, signal_bounds=[signal])
    law = ilc.ConstrainedNormOptimalILC(model, 1.0, 1e-3, bounds=bounds, **kw)
    t = np.arange(N)
    e = np.sin(t / 5.0)[None, :]
    return law, np.zeros((1, N)), e, np.zeros((1, N)), {"f": np.zeros((1, N))}


def test_the_stage_form_is_the_same_qp_on_every_dynamics_feasible_point():
    law, u, e, y, s = _two_block_law()
    seen = _captured(law, u, e, y, s)
    qp, P, q, G, h = _stage_form(seen)
    assert qp is not None and qp.n == 3 and qp.const
    rng = np.random.default_rng(0)
    for _ in range(3):
        w = _simulated(qp, rng.standard_normal((qp.N, qp.m)))
        z = qp.to_z(w)
        A = sp.csr_matrix(seen["A"])
        assert np.abs(A @ z).max() < 1e-12  # z meets the sparse QP's own dynamics rows
        ours = 0.5 * np.sum(w * qp.apply("H", w)) + np.sum(w * qp.h)
        np.testing.assert_allclose(ours, 0.5 * z @ (P @ z) + q @ z, rtol=1e-12)
        rows = qp.apply("D", w)[qp.mask] * qp.row_scale[qp.mask]
        box = [
            sign * z[np.isfinite(b)]
            for sign, b in ((1, seen["ub"]), (-1, seen["lb"]))
            if b is not None
        ]
        full = np.concatenate([G @ z, *box])
        np.testing.assert_allclose(rows, full[qp.row_of[qp.mask]], atol=1e-12)
    box = [
        sign * b[np.isfinite(b)] for sign, b in ((1, seen["ub"]), (-1, seen["lb"])) if b is not None
    ]
    bounds = np.concatenate([h, *box])
    np.testing.assert_allclose(qp.d[qp.mask] * qp.row_scale[qp.mask], bounds[qp.row_of[qp.mask]])


@pytest.mark.parametrize("options", [{}, {"smoothness": 1e-2}, {"rate": 0.05}])
def test_the_laws_stage_tags_are_where_each_row_reads(options):
    # Independent of the tags: read off each row's variables from the flat matrices. A row
    # of stage s may read x_s, v_s, x_{s+1} (and v_{s-1} when the form carries it); a row
    # tagged -1 fits in no stage. And the cost rows make the flat Hessian, P = 2 Lᵀ W L.
    law, u, e, y, s = _two_block_law(N=12, **options)
    seen = _captured(law, u, e, y, s)
    trial = seen["trial"]
    form = trial.form
    assert seen["P"] is form.hessian  # the flat QP comes from the form
    L = sp.vstack([t.on_z(form.pred) for t in form.terms])
    W = sp.block_diag([t.weight for t in form.terms])
    np.testing.assert_allclose((2 * L.T @ W @ L).toarray(), seen["P"].toarray(), atol=1e-14)
    cost_stage = np.concatenate([t.stage for t in form.terms])
    pred, N, m = form.pred, form.pred.N, form.pred.m
    stage = np.empty(pred.size, dtype=np.int64)
    stage[: m * N] = np.repeat(np.arange(N), m)
    for mdl, off in zip(pred._models, pred._offsets, strict=True):
        stage[off : off + mdl.n_states * N] = np.repeat(np.arange(1, N + 1), mdl.n_states)
    is_input = np.arange(pred.size) < m * N

    def fits(cols, t):
        ahead = stage[cols] - t
        ok = (ahead == 0) | ((ahead == 1) & ~is_input[cols])
        return np.all(ok | ((ahead == -1) & is_input[cols] & form.carry))

    carried = trial.carried
    tagged = [(L, cost_stage), (trial.G, trial.row_stage)]
    if carried is not None:  # a value of stage s, read by rows of stage s + 1
        tagged.append((carried.rows, carried.stage))
        use = sp.coo_matrix(carried.use)
        assert np.all(trial.row_stage[use.row] == carried.stage[use.col] + 1)
    for M, tags in tagged:
        M = sp.csr_matrix(M)
        for r, t in enumerate(tags):
            cols = M.indices[M.indptr[r] : M.indptr[r + 1]]
            if t >= 0:
                assert fits(cols, t), (r, t, cols)
            else:
                assert not any(fits(cols, k) for k in range(N + 1)), (r, cols)
    # The rows of the flat QP that fit no stage (a signal's rate at relative degree 0 reads
    # x_t, v_t and x_{t+1}, v_{t+1}) are the rows that read a carried value, and no others.
    flat = sp.csr_matrix(seen["G"])
    spans = [
        not any(fits(flat.indices[flat.indptr[r] : flat.indptr[r + 1]], k) for k in range(N + 1))
        for r in range(flat.shape[0])
    ]
    reads = np.zeros(flat.shape[0], bool) if carried is None else np.diff(carried.use.indptr) > 0
    np.testing.assert_array_equal(spans, reads)
    assert form.carry == ("smoothness" in options)
    assert not np.any(trial.row_stage < 0)
    assert (carried is not None) == ("rate" in options) == any(spans)


def test_a_cost_weight_across_two_stages_is_refused():
    law, u, e, y, s = _two_block_law(N=12)
    trial = _captured(law, u, e, y, s)["trial"]
    form = trial.form
    first = form.terms[0]
    k = first.stage.size
    across = first.weight + sp.coo_matrix(([0.1, 0.1], ([0, k - 1], [k - 1, 0])), shape=(k, k))
    bad = replace(form, terms=(replace(first, weight=across), *form.terms[1:]))
    with pytest.raises(ilc.ParameterError, match="couple rows of one stage"):
        box_only = dict(G=None, lower=None, upper=None, lb=None, ub=None)
        stage_qp(replace(trial, form=bad, q=np.zeros(form.pred.size), **box_only))


def test_the_stagewise_newton_solve_is_the_dense_condensed_solve():
    law, u, e, y, s = _two_block_law(N=25)
    qp = _stage_form(_captured(law, u, e, y, s))[0]
    ipm = StageIPM(qp)
    rng = np.random.default_rng(1)
    sigma = qp.mask * rng.uniform(0.0, 10.0, qp.mask.shape)
    g = rng.standard_normal(qp.h.shape)
    dw = ipm.solve(ipm.factor(sigma), g)
    # The condensed problem in v: w = T v, min ½ vᵀ Tᵀ H̃ T v + gᵀ T v.
    T = np.column_stack(
        [_simulated(qp, col.reshape(qp.N, qp.m)).reshape(-1) for col in np.eye(qp.N * qp.m)]
    )
    mats = []
    for t in range(qp.N + 1):
        H, D = qp.stage_matrix("H", t), qp.stage_matrix("D", t)
        mats.append(H + D.T @ (sigma[t][:, None] * D))
    Ht = sp.block_diag(mats).toarray()
    v = np.linalg.solve(T.T @ Ht @ T, -T.T @ g.reshape(-1))  # x_0, v_N: zero rows of T
    np.testing.assert_allclose(dw.reshape(-1), T @ v, atol=1e-10 * np.abs(T @ v).max())
    rho, _ = ipm.reduced_gradient(g)
    np.testing.assert_allclose(rho.reshape(-1), T.T @ g.reshape(-1), atol=1e-12)


@pytest.mark.parametrize("seed", range(12))
def test_random_cases_reach_the_dense_optimum(seed):
    case = random_case(seed, 300)
    law = ilc.ConstrainedNormOptimalILC(case.model, case.Q, case.R, **case.law_kwargs())
    seen = _captured(law, case.u, case.e, case.y, case.signals)
    res = law.update(case.u, case.e, y=case.y, signals=case.signals)
    J_ref, _ = dense_reference(case)
    assert abs(cost(case, res.u) - J_ref) <= 1e-7 * abs(J_ref), case.describe()
    assert violation(case, res.u) <= 1e-7
    # Every case is stage-wise (input rates carry the last input) and solved by the
    # interior point itself, never handed on.
    assert _stage_form(seen)[0] is not None and seen["result"].solver == "stagewise"


@pytest.mark.parametrize("case", [random_case(7, 300), rate_case(4, 300)], ids=["bands", "rate"])
def test_the_multipliers_meet_the_stationarity_of_the_preconditioned_qp(case):
    # random case 7: input, rate, output and signal bounds; rate case 4: a signal's rate
    # carried one stage, active on 50 rows.
    law = ilc.ConstrainedNormOptimalILC(case.model, case.Q, case.R, **case.law_kwargs())
    seen = _captured(law, case.u, case.e, case.y, case.signals)
    res = seen["result"]
    assert res.solver == "stagewise"
    data = (seen[k] for k in ("P", "q", "G", "h", "A", "b", "h_lower"))
    P, q, G, h, A, _, _, lower = _precondition(*data)
    z, y = res.x, res.duals
    grad = P @ z + q + G.T @ y["ineq"] + A.T @ y["eq"] + (y["box"] if y["box"].size else 0)
    assert np.abs(grad).max() <= 1e-7 * (1 + np.abs(q).max())
    size = abs(z @ (P @ z)) + abs(q @ z)  # the gap is held to 1e-10 of the objective's size
    # Two-sided rows: a multiplier is positive at the upper side, negative at the lower one.
    lam, Gz = y["ineq"], G @ z
    assert np.all(lam[~np.isfinite(h)] <= 1e-12) and np.all(lam[~np.isfinite(lower)] >= -1e-12)
    gap = np.where(lam > 0, lam * (Gz - h), 0.0) + np.where(lam < 0, -lam * (lower - Gz), 0.0)
    assert abs(gap.sum()) <= 1e-9 * (1 + size)


@pytest.mark.parametrize("slew", [False, True])
def test_a_time_varying_model_against_piqp(slew):
    N = 60
    t = np.arange(N + 2)  # relative degree 2: the matrices of N + 2 samples
    A = np.stack([[[0.8 + 0.1 * np.sin(k / 7.0), 0.1], [0.0, 0.6]] for k in t])
    B = np.stack([[[0.0], [1.0 + 0.2 * np.cos(k / 5.0)]] for k in t])
    C = np.broadcast_to(np.array([[1.0, 0.0]]), (N + 2, 1, 2)).copy()
    model = ilc.LinearModel(A, B, C, None, 0.1)
    e = np.sin(np.arange(N) / 4.0)[None, :]
    u, y = np.zeros((1, N)), np.zeros((1, N))
    bounds = ilc.Bounds(u_min=-0.3, u_max=0.3, y_max=0.4)
    signals = None
    if slew:  # and a rate limit on a time-varying signal of relative degree 0 (carried)
        Cs = np.stack([[[0.5 + 0.3 * np.sin(k / 3.0), 1.0]] for k in t])
        Ds = np.stack([[[0.4 + 0.1 * np.cos(k / 4.0)]] for k in t])
        lag = ilc.LinearModel(A, B, Cs, Ds, 0.1)
        bounds = ilc.Bounds(
            u_min=-0.3,
            u_max=0.3,
            y_max=0.4,
            signal_bounds=[ilc.SignalConstraint("s", lag, rate=0.02)],
        )
        signals = {"s": np.zeros((1, N))}
    ours = ilc.ConstrainedNormOptimalILC(model, 1.0, 1e-3, bounds=bounds)
    seen = _captured(ours, u, e, y, signals)
    assert seen["result"].solver == "stagewise" and not _stage_form(seen)[0].const
    assert (seen["trial"].carried is not None) == slew
    ref = ilc.ConstrainedNormOptimalILC(model, 1.0, 1e-3, bounds=bounds, solver="piqp")
    a, b = ours.update(u, e, y=y, signals=signals), ref.update(u, e, y=y, signals=signals)
    np.testing.assert_allclose(a.u, b.u, atol=1e-6 * np.abs(b.u).max())
    Ja, Jb = a.info["qp"].objective, b.info["qp"].objective
    assert abs(Ja - Jb) <= 1e-9 * abs(Jb)
    if slew:  # the limit binds
        s = a.info["predicted_signals"]["s"]
        assert np.sum(np.abs(np.diff(s, axis=1)) > 0.02 * (1 - 1e-6)) > 0
        assert np.abs(np.diff(s, axis=1)).max() <= 0.02 * (1 + 1e-8)


@pytest.mark.parametrize(
    ("options", "extra", "tol"),
    [
        ({"smoothness": 1e-2}, "input", 1e-11),  # couples v_t, v_{t+1}: the last input carried
        ({"rate": 0.05}, "signal", 1e-9),  # couples x_t, v_t, x_{t+1}, v_{t+1}: the last signal
    ],
)
def test_neighbouring_stages_carry_the_last_input_or_the_last_signal(options, extra, tol):
    law, u, e, y, s = _two_block_law(**options)
    seen = _captured(law, u, e, y, s)
    qp = _stage_form(seen)[0]
    assert seen["result"].solver == "stagewise"
    assert qp.n == qp.n_x + (qp.m if extra == "input" else 1)  # one signal row carried
    ref, *_ = _two_block_law(**options, solver="piqp")
    a, b = law.update(u, e, y=y, signals=s), ref.update(u, e, y=y, signals=s)
    # The same optimum: the objectives to 1e-11 relative (PIQP stops at 1e-10 in the
    # gap, so its inputs differ from ours by up to 1e-6 along the flat directions).
    Ja, Jb = a.info["qp"].objective, b.info["qp"].objective
    assert abs(Ja - Jb) <= tol * abs(Jb)
    np.testing.assert_allclose(a.u, b.u, atol=1e-5 * np.abs(b.u).max())


@pytest.mark.parametrize("seed", range(12))
def test_signal_rate_limits_reach_the_dense_optimum_without_piqp(seed):
    # A rate limit on a signal of relative degree 0 (in half the two-input cases one row of
    # T reads an output with r = 1 too): solved by the interior point with the signal
    # carried one stage, against Clarabel on the dense condensed problem.
    case = rate_case(seed, 300)
    law = ilc.ConstrainedNormOptimalILC(case.model, case.Q, case.R, **case.law_kwargs())
    seen = _captured(law, case.u, case.e, case.y, case.signals)
    res = seen["result"]
    assert res.solver == "stagewise" and seen["trial"].carried is not None, case.describe()
    u_next = case.u + seen["trial"].form.pred.input_part(res.x)
    J_ref, _ = dense_reference(case)
    assert abs(cost(case, u_next) - J_ref) <= 1e-7 * abs(J_ref), case.describe()
    assert violation(case, u_next) <= 1e-8, case.describe()
    # And it is PIQP's optimum of the same QP (the flat QP of the same value).
    piqp = solve_trial(seen["trial"], "piqp", solver_settings("piqp", None))
    assert abs(res.objective - piqp.objective) <= 1e-7 * abs(piqp.objective)


def test_a_run_that_stops_short_goes_to_piqp():
    law, u, e, y, s = _two_block_law(solver_settings={"max_iter": 2})
    seen = _captured(law, u, e, y, s)
    assert seen["result"].solver == "piqp"
    (ws,) = law._workspaces.values()
    assert ws.fallbacks == 1


def test_compiled_and_interpreted_steps_give_the_same_numbers():
    law, u, e, y, s = _two_block_law(N=30)
    qp = _stage_form(_captured(law, u, e, y, s))[0]
    plain, compiled = _Steps(qp), _Steps(qp)
    for name in ("factor", "back", "forward"):
        getattr(plain, name).jit = False
        getattr(compiled, name).compile_after = -1
    a, b = StageIPM(qp, plain).run(), StageIPM(qp, compiled).run()
    if compiled.factor.compiled:  # a C compiler is there
        np.testing.assert_array_equal(a[0], b[0])
    assert a[3] and b[3]


def test_the_structure_is_kept_across_trials_and_each_update_equals_a_fresh_law():
    law, u, e, y, s = _two_block_law()
    for k in range(3):
        res = law.update(u, e, y=y, signals=s)
        fresh, *_ = _two_block_law()
        np.testing.assert_allclose(res.u, fresh.update(u, e, y=y, signals=s).u, atol=1e-10)
        u, e = 0.5 * (u + res.u), e * (0.7 + 0.1 * k)
    (ws,) = law._workspaces.values()
    assert ws.fallbacks == 0 and ws._steps is not None


def test_stagewise_is_refused_where_there_is_no_stage_structure_and_its_settings_are_checked():
    with pytest.raises(ilc.ParameterError, match="stage-wise QP of a constrained law"):
        solve_qp(sp.eye(2), np.ones(2), solver="stagewise")
    with pytest.raises(ilc.ParameterError, match="stagewise has no settings"):
        solver_settings("stagewise", {"eps_duality_gap_abs": 1e-9})
    assert solver_settings("stagewise", {"max_iter": 80}) == {"max_iter": 80}


def test_the_old_name_riccati_is_read_as_stagewise():
    # Scripts and experiment stores written before the rename name it "riccati".
    law, u, e, y, s = _two_block_law(N=30, solver="riccati")
    ref, *_ = _two_block_law(N=30)
    assert law.solver == "stagewise" and solver_settings("riccati", None) == {}
    a, b = law.update(u, e, y=y, signals=s), ref.update(u, e, y=y, signals=s)
    assert a.info["qp"].solver == "stagewise"
    np.testing.assert_array_equal(a.u, b.u)

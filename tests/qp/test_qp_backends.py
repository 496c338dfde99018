"""Backend conformance of the constrained QP: every installed backend, against independent solves.

The references (``qp_cases``, beside this file) are Clarabel at tight
tolerances on formulations written apart from ilc-opt's QP code: the dense
condensed problem (lifted ``G``) and the states-as-variables problem built from
``A, B, C, D`` directly. A backend either returns the optimum (cost within
1e-6, no constraint violated by more than 1e-6) or raises a typed error; the
default backend must return the optimum on every case.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import qpsolvers
import scipy.sparse as sp
from qp_cases import (
    cost,
    dense_reference,
    double_mass_servo,
    random_case,
    sparse_reference,
    tiny_siso,
    violation,
)

import ilc_opt as ilc
from ilc_opt.qp.result import one_sided, two_sided_duals
from ilc_opt.qp.solve import DEFAULT_SOLVER, PIQPWorkspace, infeasibility, solve_qp, solver_settings

BACKENDS = [s for s in ("piqp", "clarabel", "osqp") if s in qpsolvers.available_solvers]
SEEDS = range(12)
TOL = 1e-6


def _law(case, solver):
    return ilc.ConstrainedNormOptimalILC(
        case.model, case.Q, case.R, solver=solver, **case.law_kwargs()
    )


def _outcome(case, solver, J_ref):
    """``"optimal"``, or the name of the typed error; never a wrong answer in silence."""
    try:
        res = _law(case, solver).update(case.u, case.e, y=case.y, signals=case.signals)
    except ilc.InfeasibleError:
        return "infeasible"
    except ilc.SolverError:
        return "failed"
    rel = abs(cost(case, res.u) - J_ref) / abs(J_ref)
    assert rel <= TOL and violation(case, res.u) <= TOL, (solver, case.describe(), rel)
    return "optimal"


@pytest.fixture(scope="module")
def battery():
    """Twelve random feasible cases (N ≤ 300) with their dense reference."""
    cases = [random_case(seed, 300) for seed in SEEDS]
    return [(case, dense_reference(case)[0]) for case in cases]


def test_the_two_references_agree(battery):
    for case, J_dense in battery[:6]:
        J_sparse, _ = sparse_reference(case)
        assert abs(J_sparse - J_dense) <= 1e-8 * abs(J_dense), case.describe()


@pytest.mark.parametrize("solver", BACKENDS)
def test_random_feasible_problems(battery, solver):
    """Feasible by construction: a backend is optimal or says it failed, never infeasible."""
    outcomes = [_outcome(case, solver, J) for case, J in battery]
    assert "infeasible" not in outcomes
    if solver == DEFAULT_SOLVER:
        assert outcomes == ["optimal"] * len(battery)


def test_the_failing_cases_of_the_issue_are_solved_by_default():
    """Regression: OSQP stopped at its iteration limit on both; the default solves them."""
    for case in (tiny_siso(), double_mass_servo()):
        J_ref, _ = dense_reference(case)
        assert _outcome(case, DEFAULT_SOLVER, J_ref) == "optimal"


@pytest.mark.skipif("osqp" not in BACKENDS, reason="osqp is a dependency")
def test_osqp_fails_the_tiny_case_with_a_typed_error_that_says_it_is_feasible():
    case = tiny_siso()
    with pytest.raises(ilc.SolverError, match="can hold") as info:
        _law(case, "osqp").update(case.u, case.e, y=case.y)
    assert not isinstance(info.value, ilc.InfeasibleError)


def _infeasible(solver):
    model = ilc.LinearModel(np.diag([0.9, 0.5]), [[1.0], [1.0]], [[1.0, 1.0]], None, 0.1)
    ident = ilc.LinearModel(np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), np.eye(1), 0.1)
    sets = [
        ilc.Bounds(u_min=-1e-3, u_max=1e-3, y_min=50.0),
        ilc.Bounds(du_max=1e-4, u_min=-1.0, u_max=0.2, y_min=1.0),
        ilc.Bounds(u_max=0.1, signal_bounds=[ilc.SignalConstraint("s", ident, lower=0.5)]),
    ]
    return [ilc.ConstrainedNormOptimalILC(model, 1.0, 1e-3, solver=solver, bounds=b) for b in sets]


@pytest.mark.parametrize("solver", [*BACKENDS, "stagewise"])
def test_infeasible_sets_raise_infeasible_error_whatever_the_backend(solver):
    z = np.zeros((1, 50))
    for law in _infeasible(solver):
        with pytest.raises(ilc.InfeasibleError, match="least relative violation"):
            law.update(z, np.ones_like(z), y=z, signals={"s": z})


def test_the_feasibility_lp_against_a_hand_computed_gap():
    """x ≤ 1 and −x ≤ −3 (x ≥ 3): the least s with x − 2s ≤ 1, −x − 4s ≤ −3 is 1/3."""
    G = sp.csr_matrix([[1.0], [-1.0]])
    h = np.array([1.0, -3.0])
    assert np.isclose(infeasibility(G, h, None, None, None, None, 1), 1 / 3, rtol=1e-9)
    assert infeasibility(G, np.array([3.0, -1.0]), None, None, None, None, 1) == 0.0


def _random_qp(seed: int, n: int = 30):
    """A strictly convex QP with bands (pairs of opposite rows), one-sided rows, a
    duplicate row, equalities and a box, feasible at a known point."""
    rng = np.random.default_rng(seed)
    L = rng.standard_normal((n, n))
    P = sp.csc_matrix(L @ L.T + 0.1 * np.eye(n))
    q = rng.standard_normal(n)
    x0 = rng.standard_normal(n)
    band = rng.standard_normal((8, n)) * (rng.random((8, n)) < 0.4)
    one = rng.standard_normal((4, n))
    rows = np.vstack([band, one, -band, one[:1]])
    slack = rng.random(rows.shape[0]) * 0.1
    order = rng.permutation(rows.shape[0])
    G, h = sp.csr_matrix(rows[order]), (rows @ x0 + slack)[order]
    A = sp.csr_matrix(rng.standard_normal((3, n)))
    return P, q, G, h, A, A @ x0, x0 - 1.0, x0 + 1.0


@pytest.mark.parametrize("solver", BACKENDS)
def test_two_sided_rows_are_their_one_sided_pairs(solver):
    """``h_lower ≤ G x ≤ h`` holds where ``[G; −G] x ≤ [h; −h_lower]`` does, and every
    backend finds the same solution and multipliers (``y = y_up − y_down``) for both."""
    P, q, G, h, A, b, lb, ub = _random_qp(0)
    rng = np.random.default_rng(2)
    lower = np.where(rng.random(h.size) < 0.6, h - 0.05 - rng.random(h.size), -np.inf)
    upper = np.where(rng.random(h.size) < 0.2, np.inf, h)
    G1, h1, up, down = one_sided(G, upper, lower)
    assert G1.shape[0] == np.isfinite(lower).sum() + np.isfinite(upper).sum()
    for _ in range(200):
        x = rng.standard_normal(G.shape[1]) * 0.05
        assert bool(np.all(G1 @ x <= h1)) == bool(np.all((lower <= G @ x) & (G @ x <= upper)))
    data = {"A": A, "b": b, "lb": lb, "ub": ub, "solver": solver, **solver_settings(solver, None)}
    two = solve_qp(P, q, G=G, h=upper, h_lower=lower, **data)
    one = solve_qp(P, q, G=G1, h=h1, **data)
    assert abs(two.objective - one.objective) <= 1e-7 * (1 + abs(one.objective))
    np.testing.assert_allclose(two.x, one.x, atol=1e-5)
    y = two_sided_duals(one.duals["ineq"], up, down, h.size)
    np.testing.assert_allclose(two.duals["ineq"], y, atol=1e-5 * (1 + np.abs(y).max()))


@pytest.mark.parametrize("seed", range(4))
def test_piqp_called_directly_equals_an_independent_backend(seed):
    """PIQP with two-sided rows against Clarabel through qpsolvers (tight tolerances)."""
    P, q, G, h, A, b, lb, ub = _random_qp(seed)
    data = {"G": G, "h": h, "A": A, "b": b, "lb": lb, "ub": ub}
    ours = solve_qp(P, q, **data, **solver_settings("piqp", None))
    if "clarabel" not in BACKENDS:
        pytest.skip("clarabel is not installed")
    ref = solve_qp(P, q, solver="clarabel", **data, **solver_settings("clarabel", None))
    assert abs(ours.objective - ref.objective) <= 1e-8 * (1 + abs(ref.objective))
    np.testing.assert_allclose(ours.x, ref.x, atol=1e-6)
    assert ours.iterations and ours.iterations > 0
    assert ours.duals["ineq"].shape == h.shape and np.all(ours.duals["ineq"] >= -1e-9)


def test_the_piqp_workspace_keeps_its_setup_while_the_matrices_stay():
    """Only the vectors change: one set-up, and the answer of a fresh solve; a changed
    matrix sets up again."""
    P, q, G, h, A, b, lb, ub = _random_qp(5)
    data = {"G": G, "h": h, "A": A, "b": b, "lb": lb, "ub": ub}
    ws = PIQPWorkspace(**solver_settings("piqp", None))
    ws.solve(P, q, **data)
    second = ws.solve(P, -q, **{**data, "h": h + 0.05})
    fresh = solve_qp(P, -q, **{**data, "h": h + 0.05}, **solver_settings("piqp", None))
    assert ws.setups == 1
    np.testing.assert_allclose(second.x, fresh.x, atol=1e-9)
    other = P + sp.diags(np.linspace(0.1, 0.2, q.size))  # not a multiple of P
    moved = ws.solve(other, q, **data)
    assert ws.setups == 2
    expected = solve_qp(other, q, **data, **solver_settings("piqp", None))
    np.testing.assert_allclose(moved.x, expected.x, atol=1e-9)


def test_a_pickled_piqp_workspace_sets_up_again_to_the_same_bits():
    """Pickled without PIQP's C solver (an experiment keeps a law so): the next solve sets
    PIQP up afresh and gives the kept workspace's answer, bit for bit."""
    P, q, G, h, A, b, lb, ub = _random_qp(5)
    data = {"G": G, "h": h, "A": A, "b": b, "lb": lb, "ub": ub}
    ws = PIQPWorkspace(**solver_settings("piqp", None))
    ws.solve(P, q, **data)
    copy = pickle.loads(pickle.dumps(ws))
    kept = ws.solve(P, -q, **{**data, "h": h + 0.05})
    again = copy.solve(P, -q, **{**data, "h": h + 0.05})
    assert (ws.setups, copy.setups) == (1, 2)  # updated, and set up afresh
    np.testing.assert_array_equal(again.x, kept.x)


def test_the_constrained_law_sets_piqp_up_once_and_matches_fresh_laws():
    """Trials of one size reuse one PIQP set-up; each update equals a fresh law's."""
    case = random_case(3, 120)
    law = _law(case, DEFAULT_SOLVER)
    u = case.u
    for _ in range(3):
        res = law.update(u, case.e, y=case.y, signals=case.signals)
        fresh = _law(case, DEFAULT_SOLVER).update(u, case.e, y=case.y, signals=case.signals)
        np.testing.assert_allclose(res.u, fresh.u, atol=1e-9 * (1 + np.abs(fresh.u).max()))
        u = 0.5 * (u + res.u)  # a feasible input (convex set) that changes the vectors
    (ws,) = law._workspaces.values()
    assert isinstance(ws, PIQPWorkspace) and ws.setups == 1


def _tiny(N: int):
    """:func:`qp_cases.tiny_siso` over ``N`` samples: feasible, and OSQP stalls on it."""
    model = ilc.LinearModel([[0.9]], [[1.0]], [[1.0]], None, 0.1)
    bounds = ilc.Bounds(u_min=-1.0, u_max=1.0, du_max=1e-3, y_min=0.5)
    law = ilc.ConstrainedNormOptimalILC(model, 1.0, 1e-3, bounds=bounds, solver="osqp")
    zero = np.zeros((1, N))
    return law, (zero, np.ones_like(zero)), {"y": zero}


def _osqp_spy(monkeypatch):
    """The OSQP workspaces the laws make, each kept to read its iterations."""
    import ilc_opt.qp.backends.osqp as backend

    made = []
    original = backend.OSQPWorkspace.__init__

    def init(self, **settings):
        original(self, **settings)
        made.append(self)

    monkeypatch.setattr(backend.OSQPWorkspace, "__init__", init)
    return made


def test_osqp_stops_a_hard_case_within_an_iteration_budget_in_proportion_to_its_size(monkeypatch):
    """Without ``max_iter`` the limit is 4 iterations per variable (the floor lowered here so
    that small cases show it): the stalling case stops at exactly that many for each trial
    length, and the message says so (a ``max_iter`` given: the next test)."""
    import ilc_opt.qp.backends.osqp as backend

    monkeypatch.setattr(backend, "OSQP_MIN_ITER", 100)
    made = _osqp_spy(monkeypatch)
    sizes = {}
    for N in (150, 300):
        law, (u, e), kw = _tiny(N)
        with pytest.raises(ilc.SolverError, match="maximum iterations reached") as caught:
            law.update(u, e, **kw)
        ws = made[-1]
        message = str(caught.value)
        n = int(message.split("the limit for ")[1].split(" variables")[0].replace(",", ""))
        limit = backend.OSQP_ITER_PER_VARIABLE * n
        assert ws.iteration_limit == backend.osqp_max_iter(n) == limit == 4 * n
        assert ws.iterations == limit  # every one of them run, in chunks, and no more
        assert f"after {limit:,} iterations (the limit for {n:,} variables" in message
        sizes[N] = n
    assert sizes[300] == 2 * sizes[150]  # the variables grow with N, and so does the limit
    assert backend.osqp_max_iter(10**7) == backend.OSQP_MAX_ITER  # bounded above
    monkeypatch.undo()
    assert backend.osqp_max_iter(10) == backend.OSQP_MIN_ITER  # and below


def test_osqp_in_chunks_takes_the_iterates_of_one_run(monkeypatch):
    """The chunks continue from the last iterate: iterations and solution as one call."""
    import ilc_opt.qp.backends.osqp as backend

    n = 300
    L = sp.diags([2.0 * np.ones(n), -np.ones(n - 1), -np.ones(n - 1)], [0, 1, -1], format="csc")
    q = 1e-3 * np.random.default_rng(n).standard_normal(n)
    box = {"lb": -np.ones(n), "ub": np.ones(n)}
    whole = backend.OSQPWorkspace(**backend.OSQP_DEFAULTS).solve((L @ L).tocsc(), q, **box)
    monkeypatch.setattr(backend, "OSQP_CHUNK", 37)
    chunked = backend.OSQPWorkspace(**backend.OSQP_DEFAULTS).solve((L @ L).tocsc(), q, **box)
    assert whole.iterations > 37 and chunked.iterations == whole.iterations
    np.testing.assert_array_equal(chunked.x, whole.x)


def test_a_long_osqp_solve_shows_its_progress_on_a_terminal(monkeypatch):
    """A bar of the iterations to the limit (a ``max_iter`` given, kept), with the residuals."""
    import io as text_io

    import ilc_opt.qp.backends.osqp as backend

    class Terminal(text_io.StringIO):
        def isatty(self):
            return True

    monkeypatch.setattr(backend, "OSQP_BAR_DELAY", 0.0)  # "long" from the start
    monkeypatch.setattr(backend, "OSQP_CHUNK", 100)
    made = _osqp_spy(monkeypatch)
    for stream, shown in ((Terminal(), True), (text_io.StringIO(), False)):
        monkeypatch.setattr("sys.stderr", stream)
        law, (u, e), kw = _tiny(150)
        law = ilc.ConstrainedNormOptimalILC(
            law.model,
            1.0,
            1e-3,
            bounds=law.bounds,
            solver="osqp",
            solver_settings={"max_iter": 600},
        )
        with pytest.raises(ilc.SolverError, match=r"600 iterations \(the limit of solver_settings"):
            law.update(u, e, **kw)
        assert made[-1].iterations == 600
        text = stream.getvalue()
        assert ("variables" in text and "/600" in text and "residuals" in text) is shown
        assert (text == "") is not shown  # a pipe or a log file: nothing

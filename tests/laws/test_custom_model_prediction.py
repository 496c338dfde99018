"""CustomCostILC: the model's own prediction ``ctx.y_model``, and dense lifted matrices in
the callbacks (IterativeLearningControl2.jl's constrained law as published).

References: dense lifted matrices (``lifted_matrix``) solved by numpy or by Clarabel on
the dense problem, Clarabel on the law's own QP, and the RMS errors of the published
figures of IterativeLearningControl2.jl's constrained-ILC example.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import scipy.sparse as sp

from ilc_opt import DimensionError, LinearModel, LinearPlant, lifted_matrix, run_trials
from ilc_opt.laws.custom.law import CustomCostILC
from ilc_opt.models import double_mass_servo as servo
from ilc_opt.qp.backends.piqp import DENSE_ROW, PIQPWorkspace

N = 24


def vec(signal: np.ndarray) -> np.ndarray:
    """Time-major stacking ``[s(0); s(1); ...]``, written out here."""
    return np.asarray(signal).T.reshape(-1)


def unvec(vector: np.ndarray, channels: int) -> np.ndarray:
    return np.asarray(vector).reshape(-1, channels).T


@pytest.fixture
def two_delays() -> LinearModel:
    """Outputs with relative degrees 1 and 2 (the figure of docs/conventions.md)."""
    A = [[0.5, 0, 0], [0, 0.6, 0], [0, 1, 0.7]]
    return LinearModel(A, [[1, 0.3], [0, 1], [0, 0]], [[1, 0, 0], [0, 0, 1]], None, 1.0)


def test_y_model_is_the_dense_response_from_scratch(two_delays, rng):
    """``ctx.y_model = G u_next + w``: a cost pulling it to a target is minimised where the
    normal equations of the dense ``G`` say; it needs no measured ``y``."""
    u, e = rng.standard_normal((2, N)), rng.standard_normal((2, N))
    w, target = rng.standard_normal((2, N)), rng.standard_normal((2, N))
    law = CustomCostILC(
        two_delays,
        lambda ctx: ca.sumsqr(ctx.y_model - target) + 0.1 * ca.sumsqr(ctx.du),
        offset=w,
    )
    got = law.update(u, e)  # no y: y_model does not read the measurement
    G = lifted_matrix(two_delays, N)
    H = G.T @ G + 0.1 * np.eye(G.shape[1])
    rhs = G.T @ vec(target - w) + 0.1 * vec(u)
    np.testing.assert_allclose(got.u, unvec(np.linalg.solve(H, rhs), 2), atol=1e-8)
    # without an offset, w = 0
    plain = CustomCostILC(
        two_delays, lambda ctx: ca.sumsqr(ctx.y_model - target) + 0.1 * ca.sumsqr(ctx.du)
    )
    rhs = G.T @ vec(target) + 0.1 * vec(u)
    np.testing.assert_allclose(plain.update(u, e).u, unvec(np.linalg.solve(H, rhs), 2), atol=1e-8)


def test_a_bound_on_y_model_is_the_dense_qp(two_delays, rng):
    """The cost on the trial's prediction, the bound on the model's: Clarabel on the dense
    problem in ``Δu`` gives the same next input."""
    qpsolvers = pytest.importorskip("qpsolvers")
    pytest.importorskip("clarabel")
    u, e, y = (rng.standard_normal((2, N)) for _ in range(3))
    w = rng.standard_normal((2, N))
    bound = 0.5
    law = CustomCostILC(
        two_delays,
        lambda ctx: ca.sumsqr(ctx.e_next) + 0.1 * ca.sumsqr(ctx.du),
        lambda ctx: [ctx.y_model <= bound],
        offset=w,
    )
    got = law.update(u, e, y)
    G = lifted_matrix(two_delays, N)
    # min ‖e − G d‖² + 0.1 ‖d‖²  s.t.  G (u + d) + w ≤ bound
    P = 2 * (G.T @ G + 0.1 * np.eye(G.shape[1]))
    tight = {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12}
    d = qpsolvers.solve_qp(
        sp.csc_matrix(P),
        -2 * G.T @ vec(e),
        sp.csc_matrix(G),
        bound - vec(w) - G @ vec(u),
        solver="clarabel",
        **tight,
    )
    np.testing.assert_allclose(got.u, u + unvec(d, 2), atol=1e-7)
    assert (G @ vec(got.u) + vec(w)).max() == pytest.approx(bound, abs=1e-7)  # active


def test_the_offset_is_checked(two_delays, rng):
    cost = lambda ctx: ca.sumsqr(ctx.y_model) + ca.sumsqr(ctx.du)  # noqa: E731
    with pytest.raises(DimensionError, match="offset"):
        CustomCostILC(two_delays, cost, offset=np.zeros((3, N)))
    law = CustomCostILC(two_delays, cost, offset=np.zeros((2, N)))
    with pytest.raises(DimensionError, match=f"the {N} samples of the law's offset, got {N + 1}"):
        law.update(np.zeros((2, N + 1)), np.zeros((2, N + 1)))


Q_W, R_W = 1000.0, 0.001  # the published weights; α = 1


def liao_mcpherson(ctx):
    """The published cost ``(v − a)ᵀ W (v − a) + vᵀ F`` (see the custom-cost tutorial)."""
    G_du = ctx.y_next - ctx.y_k
    relaxation = Q_W * ca.sumsqr(G_du) + R_W * ca.sumsqr(ctx.du)
    return relaxation - Q_W * ca.dot(G_du, ctx.e_k) + R_W * ca.dot(ctx.u_next, ctx.u_k)


def test_liao_mcpherson_on_the_actual_plant_reproduces_the_published_errors():
    """The law learns on the servo with 50 % more load (Jl = 1.5) with the nominal model; the
    published implementation bounds the model's prediction ``ŷ = G v + w`` (w the nominal
    loop's response to the reference): ``ctx.y_model``. RMS errors of iterations 1-5 read
    from the published figure (its polyline against its tick marks, 5 digits)."""
    nominal, model, target = servo.ilc_plant()
    actual, _, _ = servo.ilc_plant(servo.ServoSetup(Jl=1.5))

    def limits(ctx):
        return [ca.Opti.bounded(-25, ctx.u_next, 25), ca.Opti.bounded(-1.1, ctx.y_model, 1.1)]

    law = CustomCostILC(model, liao_mcpherson, limits, offset=nominal.offset)
    hist = run_trials(actual, law, target, 5)
    published = [0.18184, 0.11083, 0.08463, 0.07462, 0.07043]
    np.testing.assert_allclose([servo.rms(e) for e in hist.errors], published, atol=6e-6)
    G = lifted_matrix(model, target.shape[1])
    predicted = G @ hist.inputs[1:, 0].T + nominal.offset[0][:, None]  # ŷ of trials 2-5
    assert np.abs(predicted).max() <= 1.1 + 1e-6


def dense_servo_law(model: dict, plant: dict, N: int, y_max: float, u_max: float, solver: str):
    """The published "total control input" case with dense lifted matrices in the callback:
    ``|v| ≤ 25``, ``|G v + w| ≤ y_max`` and ``|G_u v + w_u| ≤ u_max`` on the model's
    prediction (``G_u``: ``v`` to the motor torque, a feed-through), over the first ``N``
    samples. ``model`` and ``plant`` are ``ServoSetup`` parameters. Returns the law, the
    plant and the reference."""
    loop = servo.closed_loop(servo.ServoSetup(**model), total_input=True)
    A, B, C, D, dt = loop.A, loop.B, loop.C, loop.D, loop.dt
    G = lifted_matrix(LinearModel(A, B[:, :1], C[:1], None, dt), N)
    Gu = lifted_matrix(LinearModel(A, B[:, :1], C[1:], D[1:, :1], dt), N)
    r = servo.reference(dt)[None, : N + 1]
    _, free = LinearModel(A, B[:, 1:], C, D[:, 1:], dt).simulate(r)
    w, w_u = ca.DM(free[0, 1 : N + 1]), ca.DM(free[1, :N])

    def limits(ctx):
        v = ca.reshape(ctx.u_next, N, 1)
        return [
            ca.Opti.bounded(-25, ctx.u_next, 25),
            ca.Opti.bounded(-y_max, ca.mtimes(ca.DM(G), v) + w, y_max),
            ca.Opti.bounded(-u_max, ca.mtimes(ca.DM(Gu), v) + w_u, u_max),
        ]

    model = LinearModel(A, B[:, :1], C[:1], None, dt)
    law = CustomCostILC(model, liao_mcpherson, limits, solver=solver)
    true = servo.closed_loop(servo.ServoSetup(**plant))
    _, y_r = LinearModel(true.A, true.B[:, 1:], true.C, None, dt).simulate(r)
    plant = LinearPlant(LinearModel(true.A, true.B[:, :1], true.C, None, dt), y_r[:, 1:])
    return law, plant, r[:, 1:]


def first_update(model, plant, N, y_max, u_max, solver):
    law, plant, target = dense_servo_law(model, plant, N, y_max, u_max, solver)
    data = plant.run(np.zeros((1, N)))
    return law.update(np.zeros((1, N)), target - data.y, data.y)


#: The published case (the nominal model on the actual plant, ±1.1 on θm, ±500 on the
#: torque, N = 471) and servos with other masses, stiffness, dampings and PID gain,
#: bounds and N = 200 (model and plant alike), on which PIQP, without refining its KKT
#: solves, stopped at its iteration limit.
RANDOM = [
    {"Jl": 0.628, "k": 85.52, "bl": 1.702, "c": 1.373, "gain": 6.412},
    {"Jl": 1.607, "k": 193.4, "bl": 0.926, "c": 1.473, "gain": 15.44},
    {"Jl": 1.091, "k": 121.95, "bl": 0.72, "c": 1.548, "gain": 9.38},
]
HARD = [
    ({}, {"Jl": 1.5}, 471, 1.1, 500.0),
    (RANDOM[0], RANDOM[0], 200, 1.106, 429.9),
    (RANDOM[1], RANDOM[1], 200, 1.02, 387.8),
    (RANDOM[2], RANDOM[2], 200, 1.07, 561.3),
]


@pytest.mark.parametrize(("model", "plant", "N", "y_max", "u_max"), HARD)
def test_dense_lifted_matrices_in_the_callback_are_solved_by_the_default_backend(
    model, plant, N, y_max, u_max
):
    """The default backend (PIQP) reaches Clarabel's optimum of the law's own QP."""
    pytest.importorskip("clarabel")
    ours = first_update(model, plant, N, y_max, u_max, "piqp")
    theirs = first_update(model, plant, N, y_max, u_max, "clarabel")
    assert ours.info["qp"].solver == "piqp"
    scale = np.abs(theirs.u).max()
    np.testing.assert_allclose(ours.u, theirs.u, atol=1e-4 * scale)
    assert ours.info["objective"] == pytest.approx(theirs.info["objective"], rel=1e-7)


def test_piqp_refines_its_kkt_solves_only_for_dense_rows(rng):
    """The workspace turns refinement on for a row above ``DENSE_ROW`` non-zeros, not for a
    banded problem, and never against a setting the user gave."""
    n = 2 * DENSE_ROW
    P = sp.identity(n, format="csc")
    q = rng.standard_normal(n)
    banded = sp.diags([np.ones(n), -np.ones(n - 1)], [0, 1], format="csc")
    dense = sp.csc_matrix(np.ones((1, n)))
    refine = "iterative_refinement_always_enabled"
    for G, expected, settings in [
        (banded, False, {}),
        (dense, True, {}),
        (dense, False, {refine: False}),
    ]:
        ws = PIQPWorkspace(**settings)
        ws.solve(P, q, G=G, h=np.ones(G.shape[0]))
        assert getattr(ws._solver.settings, refine) is expected

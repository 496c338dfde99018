"""CustomCostILC: the model's own prediction ``ctx.y_model``
(IterativeLearningControl2.jl's constrained law as published).

References: dense lifted matrices (``lifted_matrix``) solved by numpy or by Clarabel on
the dense problem, and the RMS errors of the published figures of
IterativeLearningControl2.jl's constrained-ILC example.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import scipy.sparse as sp

from ilc_opt import DimensionError, LinearModel, lifted_matrix, run_trials
from ilc_opt.laws.custom.law import CustomCostILC
from ilc_opt.models import double_mass_servo as servo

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

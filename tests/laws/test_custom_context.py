"""CustomCostILC callbacks that see the whole next trial (``cost(ctx)``).

The references are independent of the law's sparse formulation: dense lifted
matrices (``lifted_matrix`` for constant models, impulse responses by a numpy
loop for time-varying ones) solved with numpy or ``scipy.optimize``, the
built-in :class:`NormOptimalILC` (Riccati / lifted), measured trials of a
simulated plant, and the published numbers of Liao-McPherson et al.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import scipy.optimize

import ilc_opt as ilc
from ilc_opt import DimensionError, LinearPlant, ModelError, lifted_matrix, run_trials
from ilc_opt.laws.custom.law import CustomCostILC
from ilc_opt.models import double_mass_servo as servo

N = 24


def vec(signal: np.ndarray) -> np.ndarray:
    """Time-major stacking ``[s(0); s(1); ...]``, written out here."""
    return np.asarray(signal).T.reshape(-1)


def unvec(vector: np.ndarray, channels: int) -> np.ndarray:
    return np.asarray(vector).reshape(-1, channels).T


def dense_norm_optimal(G: np.ndarray, u: np.ndarray, e: np.ndarray, q: float, r: float):
    """``u + (q GᵀG + r I)⁻¹ q Gᵀ e`` by numpy."""
    H = q * G.T @ G + r * np.eye(G.shape[1])
    return u + unvec(np.linalg.solve(H, q * G.T @ vec(e)), u.shape[0])


@pytest.fixture
def system(make_model, rng):
    model = make_model(4, 2, 2, radius=0.8)
    return model, rng.standard_normal((2, N)), rng.standard_normal((2, N))


def test_context_cost_equal_to_norm_optimal_gives_its_update(system):
    model, u, e = system
    q, r = 3.0, 0.2
    law = CustomCostILC(model, lambda ctx: q * ca.sumsqr(ctx.e_next) + r * ca.sumsqr(ctx.du))
    got = law.update(u, e)
    assert got.info["kind"] == "qp"
    want = ilc.NormOptimalILC(model, q, r).update(u, e)
    np.testing.assert_allclose(got.u, want.u, rtol=1e-7, atol=1e-8)
    dense = dense_norm_optimal(lifted_matrix(model, N), u, e, q, r)
    np.testing.assert_allclose(got.u, dense, rtol=1e-7, atol=1e-8)


def test_context_and_three_argument_callbacks_agree(system):
    """The original ``cost(e, u, u_prev)`` is ``cost(ctx)`` with ``(e_next, u_next, u_k)``."""
    model, u, e = system
    old = CustomCostILC(
        model,
        lambda e, u, u_prev: ca.sumsqr(e) + 0.1 * ca.sumsqr(u - u_prev) + ca.sumsqr(u),
        lambda e, u, u_prev: [u <= 0.3],
    )
    new = CustomCostILC(
        model,
        lambda ctx: ca.sumsqr(ctx.e_next) + 0.1 * ca.sumsqr(ctx.du) + ca.sumsqr(ctx.u_next),
        lambda ctx: [ctx.u_next <= 0.3],
    )
    a, b = old.update(u, e), new.update(u, e)
    np.testing.assert_allclose(a.u, b.u, atol=1e-9)
    assert a.u.max() <= 0.3 + 1e-7


def test_every_context_field_is_the_prediction(system):
    """``y_next = y_k + G Δu``, ``e_next = e_k − G Δu``, ``du = u_next − u_k``: a cost
    pulling each towards a target is minimised where the dense prediction says."""
    model, u, e = system
    y = np.random.default_rng(5).standard_normal(e.shape)
    target = np.full(e.shape, 0.4)
    law = CustomCostILC(
        model,
        lambda ctx: (
            ca.sumsqr(ctx.y_next - target)
            + ca.sumsqr(ctx.e_next)
            + ca.sumsqr(ctx.du)
            + 0.5 * ca.sumsqr(ctx.u_next - ctx.u_k - 0.1)
        ),
    )
    got = law.update(u, e, y)
    G = lifted_matrix(model, N)
    # ‖y + G d − t‖² + ‖e − G d‖² + ‖d‖² + ½‖d − 0.1‖², solved by normal equations
    H = 2 * G.T @ G + 1.5 * np.eye(G.shape[1])
    rhs = G.T @ vec(target - y) + G.T @ vec(e) + 0.5 * 0.1 * np.ones(G.shape[1])
    np.testing.assert_allclose(got.u, u + unvec(np.linalg.solve(H, rhs), 2), atol=1e-7)


def test_output_constraints_on_y_next_hold_on_the_simulated_plant(make_model, rng):
    """With the plant's own model the prediction is the plant: the measured outputs of
    every trial after the first keep the bounds on ``ctx.y_next``."""
    model = make_model(3, 1, 1, radius=0.7)
    offset = 0.3 * rng.standard_normal((1, N))
    plant = LinearPlant(model, offset=offset)
    reference = 1.5 * np.sin(np.linspace(0, 3, N))[None, :]
    bound = 1.0
    law = CustomCostILC(
        model,
        lambda ctx: ca.sumsqr(ctx.e_next) + 1e-3 * ca.sumsqr(ctx.du),
        lambda ctx: [ca.Opti.bounded(-bound, ctx.y_next, bound)],
    )
    hist = run_trials(plant, law, reference, 4, u0=np.zeros((1, N)))
    measured = reference - hist.errors  # y = r − e, as the plant measured it
    assert np.abs(measured[1:]).max() <= bound + 1e-6
    assert np.abs(measured[-1]).max() == pytest.approx(bound, abs=1e-6)  # active


def test_signal_prediction_uses_its_own_model(make_model, rng):
    """``ctx.signals[name] = s_k + G_s Δu`` with the signal model's lifted ``G_s``."""
    model = make_model(3, 2, 2, radius=0.7)
    other = make_model(2, 2, 1, radius=0.5, relative_degree=0)
    u, e = rng.standard_normal((2, N)), rng.standard_normal((2, N))
    s = rng.standard_normal((1, N))
    law = CustomCostILC(
        model,
        lambda ctx: ca.sumsqr(ctx.e_next) + 0.1 * ca.sumsqr(ctx.du) + ca.sumsqr(ctx.signals["s"]),
        signal_models={"s": other},
    )
    got = law.update(u, e, signals={"s": s})
    G, Gs = lifted_matrix(model, N), lifted_matrix(other, N)
    H = G.T @ G + 0.1 * np.eye(G.shape[1]) + Gs.T @ Gs
    rhs = G.T @ vec(e) - Gs.T @ vec(s)
    np.testing.assert_allclose(got.u, u + unvec(np.linalg.solve(H, rhs), 2), atol=1e-7)
    with pytest.raises(DimensionError, match="'s'"):
        law.update(u, e)


def ltv_dense(model: ilc.LinearModel, N: int, r: int) -> np.ndarray:
    """Dense ``G`` of a time-varying model: responses to unit impulses by a numpy loop."""
    A, B, C = model.A, model.B, model.C
    m, p = B.shape[2], C.shape[1]
    G = np.zeros((N * p, N * m))
    for j in range(N * m):
        v = np.zeros(N * m)
        v[j] = 1.0
        v = unvec(v, m)
        x, ys = np.zeros(A.shape[1]), []
        for t in range(N + r):
            ys.append(C[t] @ x)
            x = A[t] @ x + B[t] @ (v[:, t] if t < N else np.zeros(m))
        G[:, j] = vec(np.array(ys).T[:, r : r + N])
    return G


def test_time_varying_model_matches_a_dense_solve(rng):
    n, m, p, T = 4, 2, 2, N + 2
    A = np.stack([0.6 * np.eye(n) + 0.2 * rng.standard_normal((n, n)) for _ in range(T)])
    model = ilc.LinearModel(
        A, rng.standard_normal((T, n, m)), rng.standard_normal((T, p, n)), dt=0.1
    )
    assert model.is_time_varying and model.relative_degree == 1
    u, e = rng.standard_normal((m, N)), rng.standard_normal((p, N))
    law = CustomCostILC(
        model,
        lambda ctx: 2.0 * ca.sumsqr(ctx.e_next) + 0.3 * ca.sumsqr(ctx.du),
        lambda ctx: [ctx.u_next <= 0.5],
    )
    got = law.update(u, e)
    G = ltv_dense(model, N, 1)

    # The KKT conditions of the convex dense problem certify the optimum: with
    # d = Δu and the bound d ≤ b, the gradient vanishes off the bound and is ≤ 0 on it.
    d, b = vec(got.u - u), vec(0.5 - u)
    gradient = -4.0 * G.T @ (vec(e) - G @ d) + 0.6 * d
    active = d >= b - 1e-7
    assert active.any() and not active.all()
    scale = np.abs(gradient).max()
    assert np.abs(gradient[~active]).max() <= 1e-6 * scale
    assert gradient[active].max() <= 1e-6 * scale
    assert got.u.max() <= 0.5 + 1e-7
    # Unconstrained, the dense normal equations (exact) agree to rounding.
    free = CustomCostILC(model, lambda ctx: 2.0 * ca.sumsqr(ctx.e_next) + 0.3 * ca.sumsqr(ctx.du))
    np.testing.assert_allclose(
        free.update(u, e).u, dense_norm_optimal(G, u, e, 2.0, 0.3), atol=1e-8
    )


def test_a_cost_that_is_not_quadratic_goes_to_ipopt(system):
    model, u, e = system
    law = CustomCostILC(model, lambda ctx: ca.sumsqr(ctx.e_next) + ca.sum1(ca.sum2(ctx.du**4)))
    assert law.kind(N) == "nlp"
    got = law.update(u, e)
    assert got.info["kind"] == "nlp"
    G = lifted_matrix(model, N)
    ref = scipy.optimize.minimize(
        lambda d: np.sum((vec(e) - G @ d) ** 2) + np.sum(d**4),
        np.zeros(G.shape[1]),
        jac=lambda d: -2 * G.T @ (vec(e) - G @ d) + 4 * d**3,
        method="BFGS",
        options={"gtol": 1e-12, "maxiter": 10_000},
    )
    np.testing.assert_allclose(got.u, u + unvec(ref.x, 2), atol=1e-5)


@pytest.mark.parametrize(
    ("cost", "message"),
    [
        (lambda a, b: ca.sumsqr(a), r"cost\(ctx\) or cost\(e, u, u_prev\).*\(a, b\)"),
        (lambda: 1.0, r"one or three positional"),
        (3.0, "callable"),
    ],
    ids=["two-arguments", "no-arguments", "not-callable"],
)
def test_bad_callbacks_are_refused_at_construction(system, cost, message):
    model, _, _ = system
    with pytest.raises(ModelError, match=message) as info:
        CustomCostILC(model, cost)
    assert isinstance(info.value, ilc.ILCError)


@pytest.mark.parametrize(
    ("cost", "constraints", "message"),
    [
        (lambda ctx: ctx.e_next, None, r"1×1"),
        (lambda ctx: ca.sumsqr(ctx.e_k), None, "depends on the next trial"),
        (lambda ctx: ctx.missing, None, r"cost\(ctx\) raised AttributeError"),
        (lambda ctx: ca.sumsqr(ctx.e_next), lambda ctx: [ctx.u_k <= 1], "only on the last trial"),
        (lambda ctx: ca.sumsqr(ctx.e_next), lambda ctx: ctx.u_next <= 1, "list"),
    ],
    ids=["matrix", "constant", "attribute", "no-decision", "not-a-list"],
)
def test_bad_context_callbacks_name_what_was_expected(system, cost, constraints, message):
    model, _, _ = system
    law = CustomCostILC(model, cost, constraints)
    with pytest.raises(ModelError, match=message):
        law.kind(N)


def test_the_traits_say_what_the_callbacks_and_signal_models_may_read(system, make_model):
    """``needs_y`` with a context callback (it may read ``ctx.y_k``), never with the
    three-argument form; ``needs_signals`` with signal models; the class says neither."""
    model = system[0]
    legacy = CustomCostILC(model, lambda e, u, u_prev: ca.sumsqr(e) + ca.sumsqr(u - u_prev))
    assert not legacy.needs_y and not legacy.needs_signals
    context = CustomCostILC(
        model, lambda e, u, u_prev: ca.sumsqr(e), lambda ctx: [ctx.y_next <= 2.0]
    )
    assert context.needs_y and not context.needs_signals
    other = make_model(2, 2, 1, radius=0.5, relative_degree=0)
    signal = CustomCostILC(
        model, lambda ctx: ca.sumsqr(ctx.e_next) + ca.sumsqr(ctx.du), signal_models={"s": other}
    )
    assert signal.needs_signals and not CustomCostILC.needs_y and not CustomCostILC.needs_signals
    with pytest.raises(ilc.ArgumentError, match="signal_models") as info:
        CustomCostILC(model, lambda ctx: ca.sumsqr(ctx.e_next), signal_models=[other])
    assert isinstance(info.value, TypeError)


def test_outputs_are_required_only_when_used(system):
    model, u, e = system
    law = CustomCostILC(
        model, lambda ctx: ca.sumsqr(ctx.e_next) + ca.sumsqr(ctx.du), lambda ctx: [ctx.y_next <= 2]
    )
    with pytest.raises(DimensionError, match="measured outputs y"):
        law.update(u, e)
    law.update(u, e, np.zeros_like(e))


def test_liao_mcpherson_constrained_law_reproduces_the_published_errors():
    """The double-mass servo under its PID, with the law of the docs' tutorial: the RMS
    errors of iterations 1-5, read from the published figure (5 digits)."""
    plant, model, target = servo.ilc_plant()
    Q, R, alpha = 1000.0, 0.001, 1.0

    def cost(ctx):
        Gdu = ctx.y_next - ctx.y_k
        relaxation = Q * ca.sumsqr(Gdu) + R * ca.sumsqr(ctx.du)
        return relaxation + alpha * (-Q * ca.dot(Gdu, ctx.e_k) + R * ca.dot(ctx.u_next, ctx.u_k))

    law = CustomCostILC(
        model,
        cost,
        lambda ctx: [
            ca.Opti.bounded(-25, ctx.u_next, 25),
            ca.Opti.bounded(-1.1, ctx.y_next, 1.1),
        ],
    )
    hist = run_trials(plant, law, target, 5)
    published = [0.16050, 0.09315, 0.06942, 0.06251, 0.06066]
    ours = [servo.rms(e) for e in hist.errors]
    np.testing.assert_allclose(ours, published, atol=6e-6)
    outputs = target - hist.errors
    assert np.abs(outputs[1:]).max() <= 1.1 + 1e-6
    assert np.abs(hist.inputs).max() <= 25 + 1e-6


def test_equality_only_qp_is_solved_by_the_certified_kkt_system(system):
    """Without inequalities and with fixed matrices the KKT system solves (same update as
    the QP backend); a cost that is not convex is refused by the inertia check and left
    to the backend."""
    model, u, e = system
    cost = lambda ctx: ca.sumsqr(ctx.e_next) + 0.2 * ca.sumsqr(ctx.du)  # noqa: E731
    law = CustomCostILC(model, cost)
    got = law.update(u, e)
    assert got.info["qp"].solver == "kkt"
    backend = CustomCostILC(model, cost, lambda ctx: [ctx.u_next <= 1e6])
    want = backend.update(u, e)
    assert want.info["qp"].solver == "piqp"
    np.testing.assert_allclose(got.u, want.u, atol=1e-8)
    concave = CustomCostILC(model, lambda ctx: ca.sumsqr(ctx.e_next) - ca.sumsqr(ctx.du))
    assert concave.update(u, e).info["qp"].solver == "piqp"
    assert not concave._problems[N]._kkt.ok

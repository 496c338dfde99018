"""Norm-optimal ILC: lifted and Riccati forms against each other and against numpy.

The references are independent of ilc-opt's lifted machinery: ``G`` is built
column by column from impulse responses simulated by a plain numpy loop
(``shifted_response`` in conftest), the optimum is a ``numpy.linalg.lstsq``
solve, and the convergence prediction comes from ``numpy.linalg.svd``.
"""

from __future__ import annotations

import numpy as np
import pytest

from ilc_opt import (
    DimensionError,
    ILCError,
    LinearModel,
    LinearPlant,
    ModelError,
    NonFiniteError,
    ParameterError,
    run_trials,
)
from ilc_opt.laws.norm_optimal import NormOptimalILC

# (n, m, p) per relative degree: r = 2 needs B in null(C), so n ≥ p + m keeps B full rank.
SHAPES = {
    "m2p3": {0: (4, 2, 3), 1: (4, 2, 3), 2: (5, 2, 3)},
    "m2p2": {0: (4, 2, 2), 1: (4, 2, 2), 2: (4, 2, 2)},
}


# -- independent references -----------------------------------------------------------
def numpy_lifted(model: LinearModel, r: int, N: int, shifted) -> np.ndarray:
    """Dense ``G`` from unit impulses, one plain-loop simulation per column."""
    m, p = model.n_inputs, model.n_outputs
    G = np.empty((N * p, N * m))
    for j in range(N):
        for c in range(m):
            u = np.zeros((m, N))
            u[c, j] = 1.0
            G[:, j * m + c] = shifted(model, r, u).T.reshape(-1)
    return G


def sqrt_psd(M: np.ndarray) -> np.ndarray:
    """Symmetric square root of a positive semi-definite matrix."""
    w, V = np.linalg.eigh(M)
    return (V * np.sqrt(np.clip(w, 0.0, None))) @ V.T


def spd(rng: np.random.Generator, size: int, floor: float = 0.2) -> np.ndarray:
    M = rng.standard_normal((size, size))
    return M @ M.T / size + floor * np.eye(size)


def weights(kind: str, rng: np.random.Generator, m: int, p: int):
    if kind == "scalar":
        return 2.0, 0.3
    if kind == "matrix":
        return spd(rng, p), spd(rng, m)
    if kind == "semidefinite":  # rank-one Q: only one output direction is weighted
        v = rng.standard_normal((p, 1))
        return v @ v.T, spd(rng, m)
    raise ValueError(kind)


def lifted_weight(W, size: int, N: int) -> np.ndarray:
    W = W * np.eye(size) if np.ndim(W) == 0 else np.asarray(W)
    return np.kron(np.eye(N), W)


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


# -- (1) the two implementations agree -----------------------------------------------
@pytest.mark.parametrize("r", [0, 1, 2])
@pytest.mark.parametrize("shape", sorted(SHAPES))
@pytest.mark.parametrize("kind", ["scalar", "matrix", "semidefinite"])
def test_lifted_and_riccati_agree(make_model, rng, r, shape, kind):
    n, m, p = SHAPES[shape][r]
    model = make_model(n, m, p, relative_degree=r)
    assert model.relative_degree == r
    Q, R = weights(kind, rng, m, p)
    lifted = NormOptimalILC(model, Q, R, method="lifted")
    riccati = NormOptimalILC(model, Q, R, method="riccati")
    for N in (25, 40, 25):  # two trial lengths, then the cached one again
        u, e = rng.standard_normal((m, N)), rng.standard_normal((p, N))
        a, b = lifted.update(u, e), riccati.update(u, e)
        assert a.info["method"] == "lifted" and b.info["method"] == "riccati"
        assert rel(b.u - u, a.u - u) < 1e-8
        assert b.info["cost"] == pytest.approx(a.info["cost"], rel=1e-8)
        assert b.predicted_error_norm == pytest.approx(a.predicted_error_norm, rel=1e-8)
        assert a.beta is None and b.beta is None


# -- (2) the lifted answer is the least-squares optimum ------------------------------
@pytest.mark.parametrize("method", ["lifted", "riccati"])
@pytest.mark.parametrize("r", [0, 1, 2])
@pytest.mark.parametrize("kind", ["scalar", "matrix", "semidefinite"])
def test_update_solves_the_stacked_least_squares_problem(make_model, rng, shifted, method, r, kind):
    n, m, p = SHAPES["m2p3"][r]
    model = make_model(n, m, p, relative_degree=r)
    Q, R = weights(kind, rng, m, p)
    N = 20
    G = numpy_lifted(model, r, N, shifted)
    Qh, Rh = sqrt_psd(lifted_weight(Q, p, N)), sqrt_psd(lifted_weight(R, m, N))
    u, e = rng.standard_normal((m, N)), rng.standard_normal((p, N))
    ev = e.T.reshape(-1)
    lhs = np.vstack([Qh @ G, Rh])
    rhs = np.concatenate([Qh @ ev, np.zeros(N * m)])
    du, *_ = np.linalg.lstsq(lhs, rhs, rcond=None)

    res = NormOptimalILC(model, Q, R, method=method).update(u, e)

    assert rel((res.u - u).T.reshape(-1), du) < 1e-8
    assert res.info["cost"] == pytest.approx(np.sum((lhs @ du - rhs) ** 2), rel=1e-8)
    assert res.predicted_error_norm == pytest.approx(np.linalg.norm(ev - G @ du), rel=1e-8)


def test_riccati_is_optimal_on_a_long_trial(make_model, rng):
    # N·max(m, p) = 9000 > 600, so "auto" takes the O(N) path; check the normal
    # equations Gᵀ Q̄ (e − G Δu) = R̄ Δu matrix-free.
    model = make_model(4, 2, 3)
    Q, R = spd(rng, 3), spd(rng, 2)
    N = 3000
    law = NormOptimalILC(model, Q, R)
    u, e = np.zeros((2, N)), rng.standard_normal((3, N))
    res = law.update(u, e)
    assert res.info["method"] == "riccati"
    op = law.operator(N)
    du = res.u - u
    residual = op.rmatvec(Q @ (e - op.matvec(du))) - R @ du
    assert np.linalg.norm(residual) < 1e-9 * np.linalg.norm(op.rmatvec(Q @ e))


def test_auto_switches_at_600_lifted_unknowns(make_model):
    model = make_model(4, 2, 3)  # max(m, p) = 3
    law = NormOptimalILC(model, 1.0, 1.0)
    assert law.method == "auto"
    assert law.method_for(200) == "lifted" and law.method_for(201) == "riccati"
    for N, expected in ((200, "lifted"), (201, "riccati")):
        res = law.update(np.zeros((2, N)), np.ones((3, N)))
        assert res.info["method"] == expected
    assert NormOptimalILC(model, 1.0, 1.0, method="riccati").method_for(5) == "riccati"
    assert NormOptimalILC(model, 1.0, 1.0, method="lifted").method_for(5000) == "lifted"


# -- (3, 4) measured convergence on a plant equal to the model ------------------------
@pytest.mark.parametrize("method", ["lifted", "riccati"])
@pytest.mark.parametrize("shape", [(4, 2, 2), (4, 2, 3)])
def test_error_contracts_per_singular_vector_as_predicted(make_model, rng, shifted, method, shape):
    n, m, p = shape
    model = make_model(n, m, p)
    N, q, r, trials = 30, 1.0, 0.5, 6
    plant = LinearPlant(model, offset=rng.standard_normal((p, N)), x0=rng.standard_normal(n))
    reference = rng.standard_normal((p, N))
    law = NormOptimalILC(model, q, r, method=method)

    history = run_trials(plant, law, reference, trials, u0=rng.standard_normal((m, N)))

    U, sigma, _ = np.linalg.svd(numpy_lifted(model, 1, N, shifted))
    factors = 1.0 / (1.0 + sigma**2 * q / r)
    np.testing.assert_allclose(law.contraction(N), factors, rtol=1e-10)
    # Components outside range(G) (p > m) are left alone: factor 1.
    factors = np.concatenate([factors, np.ones(U.shape[0] - sigma.size)])
    coeffs = np.array([U.T @ err.T.reshape(-1) for err in history.errors])
    scale = np.linalg.norm(coeffs[0])
    for k in range(trials - 1):
        np.testing.assert_allclose(
            coeffs[k + 1], factors * coeffs[k], rtol=1e-6, atol=1e-12 * scale
        )
    assert np.all(np.diff(history.error_norms) < 0)
    # (4) the predicted next error is the measured one
    np.testing.assert_allclose(
        history.predicted_error_norms[:-1], history.error_norms[1:], rtol=1e-9
    )
    assert np.isnan(history.predicted_error_norms[-1])
    assert history.law == "norm_optimal"


@pytest.mark.parametrize("method", ["lifted", "riccati"])
def test_weighted_error_norm_is_monotone_for_matrix_weights(make_model, rng, method):
    model = make_model(4, 2, 3, relative_degree=2)
    Q, R = spd(rng, 3), spd(rng, 2)
    N = 40
    plant = LinearPlant(model, offset=rng.standard_normal((3, N)))
    history = run_trials(plant, NormOptimalILC(model, Q, R, method=method), np.zeros((3, N)), 6)
    e, u = history.errors, history.inputs
    e_Q = np.einsum("kit,ij,kjt->k", e, Q, e)
    du = np.diff(u, axis=0)
    du_R = np.einsum("kit,ij,kjt->k", du, R, du)
    # ‖e_{k+1}‖²_Q + ‖Δu_k‖²_R ≤ ‖e_k‖²_Q (Δu = 0 is admissible), hence monotone.
    assert np.all(e_Q[1:] + du_R < e_Q[:-1])
    assert np.all(np.diff(e_Q) < 0)


# -- (5) bad inputs -------------------------------------------------------------------
def _raises(kind: type[ILCError], *args, **kwargs) -> str:
    with pytest.raises(kind) as info:
        NormOptimalILC(*args, **kwargs)
    assert isinstance(info.value, ILCError) and isinstance(info.value, ValueError)
    message = str(info.value)
    assert "expected" in message
    return message


@pytest.mark.parametrize("R", [0.0, -1.0, np.inf, "fast"])
def test_non_positive_scalar_weight_raises(make_model, R):
    model = make_model(4, 2, 3)
    _raises(ParameterError, model, 1.0, R)
    _raises(ParameterError, model, R, 1.0)


def test_wrong_weight_shapes_raise(make_model):
    model = make_model(4, 2, 3)
    message = _raises(DimensionError, model, np.eye(2), 1.0)
    assert "(3, 3)" in message and "got shape (2, 2)" in message
    assert "got shape (3, 3)" in _raises(DimensionError, model, 1.0, np.eye(3))
    _raises(DimensionError, model, np.ones(3), 1.0)  # a diagonal must be np.diag(...)
    _raises(DimensionError, model, np.ones((3, 3, 1)), 1.0)


def test_non_symmetric_or_indefinite_weights_raise(make_model):
    model = make_model(4, 2, 3)
    skew = np.eye(3) + np.triu(np.ones((3, 3)), 1)
    assert "symmetric" in _raises(ParameterError, model, skew, 1.0)
    assert "symmetric" in _raises(ParameterError, model, 1.0, skew[:2, :2])
    assert "semi-definite" in _raises(ParameterError, model, np.diag([1.0, -0.1, 1.0]), 1.0)
    # R must be definite: a singular R leaves Δu unpenalised along its null space.
    assert "definite" in _raises(ParameterError, model, 1.0, np.diag([1.0, 0.0]))
    _raises(NonFiniteError, model, np.diag([1.0, np.nan, 1.0]), 1.0)


def test_semidefinite_zero_q_is_accepted_and_does_nothing(make_model):
    model = make_model(4, 2, 3)
    law = NormOptimalILC(model, np.zeros((3, 3)), 1.0)
    res = law.update(np.ones((2, 10)), np.ones((3, 10)))
    np.testing.assert_array_equal(res.u, np.ones((2, 10)))


@pytest.mark.parametrize("method", ["dense", "Lifted", None, 1])
def test_unknown_method_raises(make_model, method):
    message = _raises(ParameterError, make_model(4, 2, 3), 1.0, 1.0, method=method)
    assert "'riccati'" in message and f"got {method!r}" in message


def test_unusable_models_raise():
    continuous = LinearModel([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0]])
    _raises(ModelError, continuous, 1.0, 1.0)
    _raises(ModelError, np.eye(2), 1.0, 1.0)


@pytest.mark.parametrize("method", ["lifted", "riccati"])
def test_wrong_signal_shapes_raise(make_model, method):
    law = NormOptimalILC(make_model(4, 2, 3), 1.0, 1.0, method=method)
    u, e = np.zeros((2, 10)), np.zeros((3, 10))
    for bad_u, bad_e in (
        (u, e[:2]),  # p − 1 error channels
        (u[:1], e),  # m − 1 input channels
        (u[:, :9], e),  # inputs and errors of different lengths
        (u, e[0]),  # 1-D error for p = 3
        (u, e[None]),  # 3-D error
    ):
        with pytest.raises(DimensionError):
            law.update(bad_u, bad_e)


def test_contraction_needs_scalar_weights(make_model, rng):
    model = make_model(4, 2, 3)
    with pytest.raises(ParameterError, match="scalar"):
        NormOptimalILC(model, spd(rng, 3), 1.0).contraction(10)
    with pytest.raises(ParameterError):
        NormOptimalILC(model, 1.0, 1.0).contraction(0)


# -- input weight S and relaxation α ----------------------------------------------------
@pytest.mark.parametrize("method", ["lifted", "riccati"])
@pytest.mark.parametrize("r", [0, 1, 2])
def test_input_weight_and_relaxation_against_the_normal_equations(
    make_model, rng, shifted, method, r
):
    """u + α Δu*, Δu* = (GᵀQG + R + S)⁻¹ (GᵀQ e − S u), from numpy's impulse-response G."""
    n, m, p = SHAPES["m2p2"][r]
    model = make_model(n, m, p, relative_degree=r)
    N, alpha = 30, 0.6
    Q, R, S = spd(rng, p), spd(rng, m), spd(rng, m, floor=0.0)
    G = numpy_lifted(model, r, N, shifted)
    u, e = rng.standard_normal((m, N)), rng.standard_normal((p, N))
    Qb, Rb, Sb = (np.kron(np.eye(N), W) for W in (Q, R, S))
    du = np.linalg.solve(G.T @ Qb @ G + Rb + Sb, G.T @ Qb @ e.T.reshape(-1) - Sb @ u.T.reshape(-1))
    want = u + alpha * du.reshape(N, m).T
    law = NormOptimalILC(model, Q, R, S=S, alpha=alpha, method=method)
    res = law.update(u, e)
    np.testing.assert_allclose(res.u, want, rtol=1e-8, atol=1e-10 * np.abs(want).max())
    predicted = e.T.reshape(-1) - alpha * G @ du
    assert np.isclose(res.predicted_error_norm, np.linalg.norm(predicted), rtol=1e-8)


def test_with_an_input_weight_the_error_settles_where_the_weights_balance(make_model, rng):
    """Norrlöf's law converges to u∞ = (GᵀQG + S)⁻¹ GᵀQ (r − y₀), not to zero error."""
    model = make_model(4, 2, 2)
    N = 25
    ref, offset = rng.standard_normal((2, N)), rng.standard_normal((2, N))
    law = NormOptimalILC(model, 1.0, 0.05, S=0.2, alpha=0.8, method="lifted")
    hist = run_trials(LinearPlant(model, offset=offset), law, ref, 150)
    G = law._lifted_factor(N).G
    rhs = G.T @ (ref - offset).T.reshape(-1)
    u_inf = np.linalg.solve(G.T @ G + 0.2 * np.eye(2 * N), rhs).reshape(N, 2).T
    np.testing.assert_allclose(hist.inputs[-1], u_inf, atol=1e-8)
    assert hist.error_norms[-1] > 1e-3  # the input weight keeps a residual error


def test_relaxation_scales_the_predicted_contraction(make_model):
    model = make_model(3, 1, 1)
    full = NormOptimalILC(model, 2.0, 0.5).contraction(20)
    half = NormOptimalILC(model, 2.0, 0.5, alpha=0.5).contraction(20)
    np.testing.assert_allclose(1 - half, 0.5 * (1 - full), rtol=1e-12, atol=1e-15)
    with pytest.raises(ParameterError, match="input weight"):
        NormOptimalILC(model, 2.0, 0.5, S=1.0).contraction(20)
    for bad in (0.0, 1.5, -0.1, "x", True):
        with pytest.raises(ParameterError, match="alpha"):
            NormOptimalILC(model, 2.0, 0.5, alpha=bad)


@pytest.mark.parametrize("method", ["lifted", "riccati"])
def test_weights_that_overflow_are_a_parameter_error_and_huge_ratios_still_solve(method):
    """Measured on main: Q=1e308 raised ValueError: array must not contain infs or NaNs."""
    model = LinearModel([[0.5]], [[1.0]], [[1.0]], dt=0.1)
    u, e = np.zeros((1, 50)), np.ones((1, 50))
    if method == "lifted":
        with pytest.raises(ParameterError, match=r"Q, R: .*max \|Q\| = 1e\+308"):
            NormOptimalILC(model, 1e308, 1.0, method=method).update(u, e)
    # Only the ratio Q/R sets the update: 1e300/1e300 is the step of 1/1.
    big = NormOptimalILC(model, 1e300, 1e300, method=method).update(u, e).u
    one = NormOptimalILC(model, 1.0, 1.0, method=method).update(u, e).u
    np.testing.assert_allclose(big, one, rtol=1e-10)

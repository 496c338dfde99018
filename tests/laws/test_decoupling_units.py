"""The decoupling check does not depend on the units of the inputs, as of the outputs.

Whether ``D̃`` (the decoupling matrix, the block diagonal of the lifted ``G``) has full
row rank is unchanged by positive row and column scalings ``D̃ → R D̃ C``; so must be the
check's decision. The independent computations: the rank of the unscaled matrix as it
was drawn (a Gaussian matrix, full rank; a product through fewer columns, rank-deficient),
and the norm-optimal step against a dense solve in numpy.
"""

from __future__ import annotations

import numpy as np
import pytest

import ilc_opt as ilc
from ilc_opt.laws import LAWS
from ilc_opt.laws.base import constructor_parameters
from ilc_opt.laws.lifted_law import check_decoupling, equilibrated
from ilc_opt.laws.registry import example_hyper

#: The issue's model: invertible, with input 1 in units a billion times larger.
ISSUE = ilc.LinearModel(np.diag([0.5, 0.6]), np.diag([1.0, 1e-9]), [[1, 1], [1, -1]], dt=1)
CHECKED = [name for name, cls in LAWS.items() if "allow_singular" in constructor_parameters(cls)]


def with_decoupling(Dt: np.ndarray) -> ilc.LinearModel:
    """A model whose decoupling matrix is ``Dt`` ``(p, m)``: ``x⁺ = ½ x + u``, ``y = Dt x``."""
    m = Dt.shape[1]
    return ilc.LinearModel(0.5 * np.eye(m), np.eye(m), Dt, dt=1.0)


def refused(model: ilc.LinearModel) -> bool:
    try:
        check_decoupling(model, "check", allow_singular=False)
    except ilc.ModelError:
        return True
    return False


@pytest.mark.parametrize("name", CHECKED)
def test_the_issues_model_is_taken_by_every_law(name):
    LAWS[name](ISSUE, **example_hyper(name, ISSUE))  # refused with ModelError before


def test_norm_optimal_on_the_issues_model_is_the_dense_solve():
    N = 30
    h = [ISSUE.C @ np.linalg.matrix_power(ISSUE.A, k) @ ISSUE.B for k in range(N)]
    G = np.zeros((2 * N, 2 * N))
    for i in range(N):
        for j in range(i + 1):
            G[2 * i : 2 * i + 2, 2 * j : 2 * j + 2] = h[i - j]
    e = np.random.default_rng(1).standard_normal((2, N))
    R = 1e-20  # the input of unit 1e-9 needs little weight to be used
    want = np.linalg.solve(G.T @ G + R * np.eye(2 * N), G.T @ e.T.reshape(-1))
    got = ilc.NormOptimalILC(ISSUE, 1.0, R, method="lifted").update(np.zeros((2, N)), e)
    np.testing.assert_allclose(
        ilc.to_lifted(got.u), want, rtol=1e-8, atol=1e-8 * np.abs(want).max()
    )
    predicted = np.linalg.norm(e.T.reshape(-1) - G @ want)
    assert got.predicted_error_norm == pytest.approx(predicted, rel=1e-6)
    assert predicted < 0.01 * np.linalg.norm(e)  # both inputs are used


def draw(rng: np.random.Generator, singular: bool) -> np.ndarray:
    p = int(rng.integers(1, 6)) + int(singular)
    m = p + int(rng.integers(0, 3))
    if not singular:
        return rng.standard_normal((p, m))
    k = int(rng.integers(0, p))  # rank k < p
    return rng.standard_normal((p, k)) @ rng.standard_normal((k, m))


@pytest.mark.parametrize("singular", [False, True], ids=["invertible", "singular"])
def test_the_decision_is_invariant_to_row_and_column_scalings(singular):
    rng = np.random.default_rng(22 + singular)
    for _ in range(40):
        Dt = draw(rng, singular)
        p, m = Dt.shape
        assert refused(with_decoupling(Dt)) is singular
        for _ in range(5):
            rows, cols = 10 ** rng.uniform(-12, 12, p), 10 ** rng.uniform(-12, 12, m)
            scaled = rows[:, None] * Dt * cols[None]
            assert refused(with_decoupling(scaled)) is singular, (Dt, rows, cols)


def test_the_equilibrated_matrix_has_unit_row_and_column_maxima():
    rng = np.random.default_rng(3)
    M = (
        10 ** rng.uniform(-12, 12, (4, 1))
        * rng.standard_normal((4, 6))
        * 10 ** rng.uniform(-12, 12, (1, 6))
    )
    E = equilibrated(M)
    np.testing.assert_allclose(np.abs(E).max(axis=1), 1.0, rtol=1e-8)
    np.testing.assert_allclose(np.abs(E).max(axis=0), 1.0, rtol=1e-8)
    # E = diag(r) M diag(c): the ratios E_ij / M_ij are a rank-one pattern
    ratio = E / M
    np.testing.assert_allclose(ratio, np.outer(ratio[:, 0], ratio[0] / ratio[0, 0]), rtol=1e-10)


def test_a_column_that_is_rounding_is_not_blown_up_into_rank():
    """Input 1 moves no output at the delay r = 1 (it acts at r = 2), but a realisation left
    1e-17 there. Scaling columns to unit size must not turn that into an invertible D̃."""
    A = np.array([[0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 1.0, 0.5]])
    B = np.array([[1.0, 0.0], [0.0, 1.0], [0.3, 1e-17]])
    C = np.array([[1.0, 0.0, 1.0], [2.0, 0.0, -1.0]])
    model = ilc.LinearModel(A, B, C, dt=1.0)
    assert model.relative_degrees == (1, 1)
    Dt = C @ B
    assert 0 < np.abs(Dt[:, 1]).max() < 1e-16  # rounding-level column
    assert refused(model)
    with pytest.raises(ilc.ModelError, match="steered independently"):
        ilc.NormOptimalILC(model, 1.0, 1e-3)


def test_a_time_varying_model_is_checked_per_sample_without_units():
    T = 12
    A, B, C = (np.repeat(M[None], T, axis=0) for M in (ISSUE.A, ISSUE.B, ISSUE.C))
    ilc.GradientILC(ilc.LinearModel(A, B, C, dt=1.0))  # refused before
    B = B.copy()
    B[7] = np.diag([1.0, 0.0])  # at sample 7 input 1 does nothing: D̃ singular there
    with pytest.raises(ilc.ModelError, match="at sample 7"):
        ilc.GradientILC(ilc.LinearModel(A, B, C, dt=1.0))


def test_markov_peaks_against_the_products_in_numpy(rng):
    n, m, p, T = 3, 2, 2, 6
    A, B, C, D = (rng.standard_normal(s) for s in ((n, n), (n, m), (p, n), (p, m)))
    lti = ilc.LinearModel(0.5 * A, B, C, D, dt=1.0)
    h = [D] + [C @ np.linalg.matrix_power(0.5 * A, k - 1) @ B for k in range(1, n + 1)]
    np.testing.assert_allclose(lti.markov_peaks(), np.abs(h).max(axis=0), rtol=1e-13)
    As, Bs, Cs, Ds = (rng.standard_normal((T, *s)) for s in ((n, n), (n, m), (p, n), (p, m)))
    want = np.abs(Ds).max(axis=0)
    for t in range(T):
        P = Bs[t]
        for k in range(1, min(n + 1, T - t)):
            want = np.maximum(want, np.abs(Cs[t + k] @ P))
            P = As[t + k] @ P
    ltv = ilc.LinearModel(As, Bs, Cs, Ds, dt=1.0)
    np.testing.assert_allclose(ltv.markov_peaks(), want, rtol=1e-13)


def test_model_inverse_does_not_depend_on_input_units():
    """The inverse of the model with input 2 in units 1e-13 is the unit model's inverse
    with its output 2 scaled by 1e13 (Markov parameters compared; cond(D̃) is 1e13)."""
    A, C = np.diag([0.5, 0.6]), np.array([[1.0, 1.0], [1.0, -1.0]])
    S = np.diag([1.0, 1e-13])
    unit = ilc.model_inverse(ilc.LinearModel(A, np.eye(2), C, dt=1.0), 0.5)
    scaled = ilc.model_inverse(ilc.LinearModel(A, S, C, dt=1.0), 0.5)
    want = np.linalg.inv(S) @ unit.markov_parameters(20)
    got = scaled.markov_parameters(20)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * np.abs(want).max())

"""Lifted G: dense matrix, matrix-free operator and simulation agree (paper eqs 18–20)."""

from __future__ import annotations

import numpy as np
import pytest

import ilc_opt.lifted.operator
from ilc_opt import (
    DimensionError,
    LiftedOperator,
    LinearModel,
    ModelError,
    from_lifted,
    lifted_matrix,
    to_lifted,
)

N = 25
DEGREES = [0, 1, 2]


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@pytest.fixture(params=DEGREES, ids=[f"r{r}" for r in DEGREES])
def system(request, make_model):
    """``(model, r)``: random stable MIMO, 3 inputs and 2 outputs, relative degree r."""
    r = request.param
    model = make_model(5, 3, 2, relative_degree=r)
    assert model.relative_degree == r
    return model, r


def triple_integrator_euler(h: float = 0.1) -> LinearModel:
    A = np.eye(3) + h * np.diag([1.0, 1.0], k=1)
    return LinearModel(A, [[0.0], [0.0], [h]], [[1.0, 0.0, 0.0]], dt=h)


def test_dense_and_matrix_free_agree(system, rng):
    model, _ = system
    G = lifted_matrix(model, N)
    op = LiftedOperator(model, N)
    assert G.shape == op.shape == (2 * N, 3 * N)
    for _ in range(3):
        v = rng.standard_normal((3, N))
        w = rng.standard_normal((2, N))
        assert rel_err(to_lifted(op.matvec(v)), G @ to_lifted(v)) < 1e-10
        assert rel_err(to_lifted(op.rmatvec(w)), G.T @ to_lifted(w)) < 1e-10


def test_g_times_u_is_the_shifted_simulation(system, rng, shifted):
    model, r = system
    u = rng.standard_normal((3, N))
    y = shifted(model, r, u)  # y(r) ... y(N-1+r) from rest
    G = lifted_matrix(model, N)
    assert rel_err(G @ to_lifted(u), to_lifted(y)) < 1e-10
    assert rel_err(LiftedOperator(model, N).matvec(u), y) < 1e-10


def test_g_of_relative_degree_three(shifted, rng):
    model = triple_integrator_euler()
    assert model.relative_degree == 3
    u = rng.standard_normal((1, N))
    y = shifted(model, 3, u)
    G = lifted_matrix(model, N)
    np.testing.assert_allclose(np.diag(G), 0.1**3, rtol=1e-12)
    assert rel_err(G @ u[0], y[0]) < 1e-10
    op = LiftedOperator(model, N)
    assert rel_err(op.matvec(u), y) < 1e-10
    w = rng.standard_normal((1, N))
    assert rel_err(op.rmatvec(w)[0], G.T @ w[0]) < 1e-10


def test_block_structure(system):
    model, r = system
    G = lifted_matrix(model, N)
    p, m = 2, 3
    A, B, C = model.A, model.B, model.C
    diag = model.D if r == 0 else C @ np.linalg.matrix_power(A, r - 1) @ B
    assert np.linalg.norm(diag) > 1e-3
    for i in range(N):
        np.testing.assert_allclose(G[i * p : (i + 1) * p, i * m : (i + 1) * m], diag, rtol=1e-12)
        # Strictly causal in the shifted grid: nothing above the block diagonal.
        assert not G[i * p : (i + 1) * p, (i + 1) * m :].any()
    # First sub-diagonal block: h_(r+1) = C A^r B.
    np.testing.assert_allclose(
        G[p : 2 * p, 0:m], C @ np.linalg.matrix_power(A, r) @ B, rtol=1e-10, atol=1e-14
    )


def test_adjoint_identity(system, rng):
    model, _ = system
    op = LiftedOperator(model, N)
    v = rng.standard_normal((3, N))
    w = rng.standard_normal((2, N))
    lhs = np.sum(op.matvec(v) * w)
    rhs = np.sum(v * op.rmatvec(w))
    assert abs(lhs - rhs) <= 1e-10 * abs(lhs) + 1e-12


def test_scipy_linear_operator(system, rng):
    model, _ = system
    G = lifted_matrix(model, N)
    lin = LiftedOperator(model, N).as_linear_operator()
    x, z = rng.standard_normal(3 * N), rng.standard_normal(2 * N)
    assert rel_err(lin.matvec(x), G @ x) < 1e-10
    assert rel_err(lin.rmatvec(z), G.T @ z) < 1e-10


def test_norm_dense_path(system):
    model, _ = system
    exact = np.linalg.norm(lifted_matrix(model, N), 2)
    bound = LiftedOperator(model, N).norm_bound()
    assert bound.method == "dense SVD"
    assert exact <= bound.value <= exact * (1 + 2e-9)


def test_the_known_bound_is_never_computed_for_it(system):
    """``known_bound``: nothing before ``norm_bound``, its value after, the given value
    after ``assume_norm``; never a computation of its own."""
    model, _ = system
    op = LiftedOperator(model, N)
    assert op.known_bound is None  # asking computes nothing (else it would be known now)
    exact = np.linalg.norm(lifted_matrix(model, N), 2)
    bound = op.norm_bound()
    assert op.known_bound is bound and exact <= bound.value
    given = LiftedOperator(model, N)
    given.assume_norm(2 * exact)
    assert given.known_bound.value == 2 * exact and given.known_bound.method == "given"


def test_norm_matrix_free_path(system, monkeypatch):
    model, _ = system
    exact = np.linalg.norm(lifted_matrix(model, N), 2)
    monkeypatch.setattr(ilc_opt.lifted.sigma, "DENSE_NORM_MAX", 10)
    # Forming the dense matrix on this path would defeat its purpose.
    monkeypatch.setattr(
        ilc_opt.lifted.operator, "lifted_matrix", lambda *a: pytest.fail("dense G was formed")
    )
    bound = LiftedOperator(model, N).norm_bound()
    assert bound.lower <= exact * (1 + 1e-12) and exact <= bound.value <= 1.1 * exact


def test_free_response_is_the_shifted_simulation(system, rng, shifted):
    model, r = system
    x0 = rng.standard_normal(5)
    y = shifted(model, r, np.zeros((3, N)), x0)
    assert rel_err(LiftedOperator(model, N).free_response(x0), y) < 1e-10


def test_superposition_of_input_and_initial_state(system, rng, shifted):
    model, r = system
    x0, u = rng.standard_normal(5), rng.standard_normal((3, N))
    op = LiftedOperator(model, N)
    assert rel_err(op.matvec(u) + op.free_response(x0), shifted(model, r, u, x0)) < 1e-10


def test_mx_sweep_for_large_state_dimension(make_model, rng, shifted):
    model = make_model(45, 2, 2)  # above the SX/MX switch of the compiled sweep
    op = LiftedOperator(model, 12)
    u, w = rng.standard_normal((2, 12)), rng.standard_normal((2, 12))
    assert rel_err(op.matvec(u), shifted(model, 1, u)) < 1e-10
    G = lifted_matrix(model, 12)
    assert rel_err(to_lifted(op.rmatvec(w)), G.T @ to_lifted(w)) < 1e-10


def test_to_lifted_is_time_major(rng):
    Y = rng.standard_normal((3, 7))
    stacked = np.concatenate([Y[:, t] for t in range(7)])  # [y(0); y(1); ...]
    np.testing.assert_array_equal(to_lifted(Y), stacked)
    np.testing.assert_array_equal(to_lifted(Y), Y.T.reshape(-1))
    np.testing.assert_array_equal(from_lifted(stacked, 3), Y)


def test_lifted_rejects_continuous_models_and_bad_shapes(mimo_model):
    cont = LinearModel([[0.0]], [[1.0]], [[1.0]])
    with pytest.raises(ModelError, match="discrete"):
        lifted_matrix(cont, N)
    with pytest.raises(ModelError, match="discrete"):
        LiftedOperator(cont, N)
    op = LiftedOperator(mimo_model, N)
    with pytest.raises(DimensionError, match="v"):
        op.matvec(np.zeros((2, N)))
    with pytest.raises(DimensionError, match="v"):
        op.matvec(np.zeros((3, N + 1)))
    with pytest.raises(DimensionError, match="w"):
        op.rmatvec(np.zeros((3, N)))
    with pytest.raises(DimensionError, match="x0"):
        op.free_response(np.zeros(4))


def test_norm_at_bench_size_uses_the_matrix_free_path(hb_model, hb_pid):
    """The real bench (N = 400, 3 axes): 1200 lifted unknowns, above the dense limit.

    At hover the three axes decouple (Ωr = 0), so σ̄(G) is the largest of the
    three per-axis 400 × 400 norms: a cheap independent dense answer.
    """
    from ilc_opt import SimulatedPlant

    bench_N = 400
    plant = SimulatedPlant(hb_model, hb_pid, np.zeros((3, bench_N)))
    model = plant.linear_model()
    op = LiftedOperator(model, bench_N)
    assert max(op.shape) > ilc_opt.lifted.sigma.DENSE_NORM_MAX
    G = lifted_matrix(model, bench_N)
    axes = [G[i::3, i::3] for i in range(3)]
    off = G.copy()
    for i in range(3):
        off[i::3, i::3] = 0
    assert np.abs(off).max() < 1e-12 * np.abs(G).max()
    exact = max(np.linalg.norm(a, 2) for a in axes)
    assert exact <= op.norm() <= 1.1 * exact


def test_fast_length_is_scipys_next_fast_len():
    """The FFT length of the matrix-free G: SciPy's choice for real transforms, computed
    without SciPy (every n up to 5000, then random ones up to 1e8)."""
    import scipy.fft

    from ilc_opt.lifted.operator import fast_length

    rng = np.random.default_rng(0)
    for n in [*range(1, 5001), *rng.integers(5001, 10**8, 500).tolist()]:
        assert fast_length(n) == scipy.fft.next_fast_len(n, real=True), n


def test_the_gradient_law_imports_no_scipy():
    """A law on the matrix-free operator loads NumPy's FFT, not SciPy (a fresh process)."""
    import subprocess
    import sys

    code = "import sys, ilc_opt; ilc_opt.GradientILC; print(sorted(sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "'scipy" not in out.stdout, [m for m in eval(out.stdout) if m.startswith("scipy")]

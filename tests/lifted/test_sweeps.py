"""Chunked and compiled sweeps against references computed by plain numpy loops.

Every reference here is built from the definitions (a Python loop over the
samples, or the lifted matrix written entry by entry from ``C_t A ... B_j``),
never from the sweeps, the Markov parameters or the FFT under test. Chunks
are made small (7 samples) so that trials of a few dozen samples cross many
chunk boundaries and end in a partial chunk; one case runs the default chunk.
"""

from __future__ import annotations

import pickle
import threading
import time

import numpy as np
import pytest

from ilc_opt import LiftedOperator, LinearModel, NormOptimalILC, _jit
from ilc_opt.lifted.riccati import RiccatiCore

RTOL = 1e-10


@pytest.fixture(autouse=True)
def small_chunks(monkeypatch):
    monkeypatch.setattr(_jit, "CHUNK", 7)
    _jit.clear_cache()
    yield
    _jit.clear_cache()


@pytest.fixture(params=["interpreted", "compiled"])
def path(request, monkeypatch):
    """Force the interpreter (``ILC_OPT_JIT=0``) or a compile on the first call."""
    if request.param == "interpreted":
        monkeypatch.setenv("ILC_OPT_JIT", "0")
    else:
        if not _jit.compiler_available():
            pytest.skip("no C compiler")
        monkeypatch.setattr(_jit, "COMPILE_AFTER", -1)
    return request.param


def _stable(rng, n):
    A = rng.standard_normal((n, n))
    return 0.9 * A / max(abs(np.linalg.eigvals(A)))


def make(kind: str, rng, T: int = 60) -> LinearModel:
    """Models with the relative degrees the kind names; ``ltv`` ones vary per sample.

    ``siso0``: D ≠ 0. ``siso1``: CB ≠ 0. ``siso2``: a chain with CB = 0, CAB ≠ 0.
    ``mimo``: 2 inputs, 3 outputs with delays (0, 1, 2).
    """
    base, ltv = kind.removeprefix("ltv_"), kind.startswith("ltv_")
    n = 4
    A = _stable(rng, n)
    if base == "siso2":
        A = np.diag(np.full(n - 1, 1.0), -1) * 0.8 + np.diag(rng.uniform(0.2, 0.5, n))
        B = np.zeros((n, 1))
        B[0, 0] = 1.0
        C = np.zeros((1, n))
        C[0, 1], C[0, 2] = 1.0, 0.5  # CB = 0, CAB = 0.8: r = 2
        D = np.zeros((1, 1))
    elif base == "mimo":
        A = np.diag(np.full(n - 1, 0.7), -1) + np.diag(rng.uniform(0.1, 0.5, n))
        B = np.zeros((n, 2))
        B[0, 0], B[0, 1], B[1, 1] = 1.0, 0.5, 0.3
        C = np.zeros((3, n))
        C[0] = rng.standard_normal(n)  # delay 0 through D
        C[1, 0] = 1.0  # CB ≠ 0
        C[2, 2] = 1.0  # C B = 0, C A B ≠ 0
        D = np.zeros((3, 2))
        D[0] = [1.0, -0.5]
    else:
        B = rng.standard_normal((n, 1))
        C = rng.standard_normal((1, n))
        D = np.array([[0.8]]) if base == "siso0" else np.zeros((1, 1))
    if not ltv:
        return LinearModel(A, B, C, D, 0.1)
    scale = 1 + 0.2 * np.sin(0.3 * np.arange(T))[:, None, None]
    # Time-varying values on the same sparsity (the delays stay those of the constant model).
    return LinearModel(A * scale, B * scale[::-1], C * (2 - scale), D * scale, 0.1)


KINDS = ["siso0", "siso1", "siso2", "mimo", "ltv_siso0", "ltv_siso1", "ltv_siso2", "ltv_mimo"]


def reference_G(model: LinearModel, N: int) -> np.ndarray:
    """``G`` entry by entry: ``y_c(r_c + i)`` against ``u(j)`` from the model's definition."""
    A, B, C, D = model.matrices(N + max(model.relative_degrees) + 1)
    p, m = model.n_outputs, model.n_inputs
    G = np.zeros((N, p, N, m))
    for c, r in enumerate(model.relative_degrees):
        for i in range(N):
            t = r + i
            for j in range(min(t, N - 1) + 1):
                if j == t:
                    G[i, c, j] = D[t][c]
                    continue
                M = B[j]
                for s in range(j + 1, t):
                    M = A[s] @ M
                G[i, c, j] = C[t][c] @ M
    return G.reshape(N * p, N * m)


def loop_simulate(model: LinearModel, u: np.ndarray, x0: np.ndarray):
    A, B, C, D = model.matrices(u.shape[1])
    x = [x0]
    for t in range(u.shape[1]):
        x.append(A[t] @ x[-1] + B[t] @ u[:, t])
    X = np.array(x).T
    y = np.stack([C[t] @ X[:, t] + D[t] @ u[:, t] for t in range(u.shape[1])], axis=1)
    return X, y


def close(a, b, rtol=RTOL):
    scale = max(np.max(np.abs(b)), 1e-300)
    np.testing.assert_allclose(a, b, rtol=0, atol=rtol * scale)


@pytest.mark.parametrize("kind", KINDS)
def test_sweeps_apply_the_lifted_matrix(kind, path, rng):
    model = make(kind, rng)
    N = 40  # 5 chunks of 7 and a partial one
    G = reference_G(model, N)
    op = LiftedOperator(model, N, method="sweep")
    v = rng.standard_normal((model.n_inputs, N))
    w = rng.standard_normal((model.n_outputs, N))
    close(op.matvec(v), (G @ v.T.reshape(-1)).reshape(N, -1).T)
    close(op.rmatvec(w), (G.T @ w.T.reshape(-1)).reshape(N, -1).T)


@pytest.mark.parametrize("kind", ["siso1", "mimo", "ltv_mimo"])
def test_simulate_is_the_loop(kind, path, rng):
    model = make(kind, rng)
    u = rng.standard_normal((model.n_inputs, 45))
    x0 = rng.standard_normal(model.n_states)
    x, y = model.simulate(u, x0)
    xr, yr = loop_simulate(model, u, x0)
    close(x, xr)
    close(y, yr)


def test_default_chunk_on_a_long_trial(monkeypatch, rng):
    monkeypatch.setattr(_jit, "CHUNK", 500)
    model = make("mimo", rng)
    u = rng.standard_normal((2, 1234))  # two chunks of 500 and a partial one
    x, y = model.simulate(u)
    xr, yr = loop_simulate(model, u, np.zeros(4))
    close(x, xr)
    close(y, yr)


def _dense_norm_optimal(model, N, e, u, Q, R, S=None):
    G = reference_G(model, N)
    m = model.n_inputs
    Qb, Rb = np.kron(np.eye(N), Q), np.kron(np.eye(N), R if S is None else R + S)
    rhs = G.T @ Qb @ e.T.reshape(-1)
    if S is not None:
        rhs -= np.kron(np.eye(N), S) @ u.T.reshape(-1)
    return np.linalg.solve(G.T @ Qb @ G + Rb, rhs).reshape(N, m).T


@pytest.mark.parametrize("kind", KINDS)
def test_riccati_is_the_dense_solve(kind, path, rng):
    model = make(kind, rng)
    N = 38
    p, m = model.n_outputs, model.n_inputs
    Q, R, S = np.diag(rng.uniform(1, 3, p)), 0.1 * np.eye(m), 0.05 * np.eye(m)
    e, u = rng.standard_normal((p, N)), rng.standard_normal((m, N))
    law = NormOptimalILC(model, Q, R, S=S, method="riccati", allow_singular=True)
    res = law.update(u, e)
    du = res.u - u
    close(du, _dense_norm_optimal(model, N, e, u, Q, R, S))
    # The predicted error comes from the forward sweep's own G Δu: the dense product's.
    Gdu = (reference_G(model, N) @ du.T.reshape(-1)).reshape(N, p).T
    np.testing.assert_allclose(res.predicted_error_norm, np.linalg.norm(e - Gdu), rtol=1e-10)


def test_stationary_tail_is_taken_and_exact(rng):
    """A fast loop converges within a few chunks: the tail is used and still exact."""
    model = LinearModel([[0.3, 0.1], [0.0, 0.2]], [[1.0], [0.5]], [[1.0, 0.0]], None, 0.1)
    N = 150
    law = NormOptimalILC(model, 1.0, 0.1, method="riccati")
    e = rng.standard_normal((1, N))
    du = law.update(np.zeros((1, N)), e).u
    assert law._riccati[N].tail > 0
    close(du, _dense_norm_optimal(model, N, e, None, np.eye(1), 0.1 * np.eye(1)))


def test_a_slow_loop_computes_every_gain():
    """A mode at 1 - 1e-6 the input barely moves (as a PID integrator): P keeps growing."""
    A, B, C = np.diag([1 - 1e-6, 0.5]), np.array([[1e-6], [1.0]]), np.array([[1.0, 1.0]])
    model = LinearModel(A, B, C, None, 0.1)
    A, B = model.matrices(200)[:2]
    Ct, Dt = np.broadcast_to(C @ model.A, (200, 1, 2)), np.broadcast_to(C @ model.B, (200, 1, 1))
    core = RiccatiCore(A, B, Ct, Dt, np.eye(1), 1e-4 * np.eye(1), None, False)
    assert core.tail == 0


@pytest.mark.skipif(not _jit.compiler_available(), reason="no C compiler")
def test_compiled_and_interpreted_give_the_same_numbers(monkeypatch, rng):
    model = make("ltv_mimo", rng)
    N, results = 40, []
    e, u = rng.standard_normal((3, N)), rng.standard_normal((2, N))
    for jit in ("0", "1"):
        _jit.clear_cache()
        monkeypatch.setenv("ILC_OPT_JIT", jit)
        monkeypatch.setattr(_jit, "COMPILE_AFTER", -1)
        law = NormOptimalILC(model, 2.0, 0.1, method="riccati", allow_singular=True)
        op = LiftedOperator(model, N, method="sweep")
        results.append((law.update(u, e).u, op.rmatvec(e), model.simulate(u)[1]))
        compiled = law._riccati[N]._backward.compiled
        assert compiled == (jit == "1")
    for a, b in zip(*results, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.skipif(not _jit.compiler_available(), reason="no C compiler")
def test_the_sweeps_compile_at_the_first_update_not_the_second(monkeypatch, tmp_path, rng):
    """A trial length whose sweeps pass the compile threshold at the second trial compiled
    them in the second update (a stall of two compiles). The first update starts both
    compiles (in the background: it runs on interpreted meanwhile), the second starts none,
    and compiled or not the numbers are the interpreter's."""
    monkeypatch.setenv("ILC_OPT_CACHE", str(tmp_path))  # nothing compiled before
    monkeypatch.delenv("ILC_OPT_JIT", raising=False)
    monkeypatch.setattr(_jit, "COMPILE_AFTER", 60)  # N < 60 < 2 N
    model, N = make("mimo", rng), 40
    e, u = rng.standard_normal((3, N)), rng.standard_normal((2, N))
    law = NormOptimalILC(model, 2.0, 0.1, method="riccati", allow_singular=True)
    start = _jit.STATS["compiled"]
    first = law.update(u, e).u
    for _ in range(2400):  # the two compiles the first update started finish on their own
        if _jit.STATS["compiled"] == start + 2:
            break
        time.sleep(0.05)
    assert _jit.STATS["compiled"] == start + 2  # the gains' 40 samples stay interpreted
    second = law.update(first, e).u
    core = law._riccati[N]
    assert core._backward.compiled and core._forward.compiled
    assert _jit.STATS["compiled"] == start + 2
    monkeypatch.setenv("ILC_OPT_JIT", "0")
    _jit.clear_cache()
    law = NormOptimalILC(model, 2.0, 0.1, method="riccati", allow_singular=True)
    np.testing.assert_array_equal(law.update(u, e).u, first)
    np.testing.assert_array_equal(law.update(first, e).u, second)


def test_markov_parameters_are_the_powers(rng):
    model = make("mimo", rng)
    A, B, C, D = model.A, model.B, model.C, model.D
    h = model.markov_parameters(70)
    ref, M = [D], B
    for _ in range(69):
        ref.append(C @ M)
        M = A @ M
    close(h, np.array(ref), 1e-13)


def test_markov_parameters_stop_below_the_floor():
    """A fast pole: the parameters past ‖A^k‖ < 1e-40 are zero, none is a denormal."""
    model = LinearModel([[1e-3]], [[1.0]], [[1.0]], None, 0.1)
    h = model.markov_parameters(200)[:, 0, 0]
    k = np.arange(1, 200)
    nonzero = h[1:] != 0
    np.testing.assert_allclose(h[1:][nonzero], 1e-3 ** (k[nonzero] - 1), rtol=1e-12)
    assert nonzero[:10].all() and not nonzero[50:].any()
    assert np.all((h == 0) | (np.abs(h) >= np.finfo(float).tiny))


def test_model_simulate_and_jacobians_are_the_step_in_a_loop(path, rng):
    casadi = pytest.importorskip("casadi")
    from ilc_opt import Model

    x, u = casadi.SX.sym("x", 2), casadi.SX.sym("u")
    model = Model(x, u, casadi.vertcat(x[1], -casadi.sin(x[0]) - 0.1 * x[1] + u), x[0])
    U = 0.3 * rng.standard_normal((1, 30))
    traj = model.simulate([0.2, 0.0], U, 0.05)
    step = model.rk4_step(0.05)
    xs = [np.array([0.2, 0.0])]
    for t in range(30):
        xs.append(np.asarray(step(xs[-1], U[:, t], [])).reshape(-1))
    close(traj.x, np.array(xs).T)
    close(traj.y, traj.x[:1])
    lin = model.linearize_along(traj.x[:, :30], U, 0.05)
    jac = casadi.Function("j", [x, u], [casadi.jacobian(step(x, u, []), x)])
    for t in (0, 13, 29):
        close(lin.A[t], np.asarray(jac(traj.x[:, t], U[:, t])))


def test_objects_pickle_and_threads_agree(rng):
    model = make("ltv_mimo", rng)
    N = 40
    e, u = rng.standard_normal((3, N)), rng.standard_normal((2, N))
    law = NormOptimalILC(model, 2.0, 0.1, method="riccati", allow_singular=True)
    first = law.update(u, e).u
    again = pickle.loads(pickle.dumps(law))
    np.testing.assert_array_equal(again.update(u, e).u, first)
    out = [None] * 6

    def run(i):
        out[i] = law.update(u, e).u

    threads = [threading.Thread(target=run, args=(i,)) for i in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for o in out:
        np.testing.assert_array_equal(o, first)


def test_riccati_with_many_states(rng):
    """Above 40 states the steps are MX graphs of dense products: the same optimum."""
    n, N = 42, 30
    A, B, C = _stable(rng, n), rng.standard_normal((n, 2)), rng.standard_normal((2, n))
    model = LinearModel(A, B, C, None, 0.1)
    e = rng.standard_normal((2, N))
    du = NormOptimalILC(model, 1.0, 0.1, method="riccati").update(np.zeros((2, N)), e).u
    close(du, _dense_norm_optimal(model, N, e, None, np.eye(2), 0.1 * np.eye(2)))

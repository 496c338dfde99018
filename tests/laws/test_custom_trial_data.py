"""What a trial of :class:`~ilc_opt.CustomCostILC` recomputes and what it keeps.

With fixed QP matrices the problem of one trial length is built once and every
trial only evaluates its vectors (linear term, constraint values and bounds at
``z = 0``) through :class:`~ilc_opt.laws.custom._casadi.Evaluator`. These tests check
the kept parts against independent computations: each trial's update against
a dense equality-constrained least-squares solve by NumPy, with data that
changes every trial, and the evaluator against a plain CasADi call.
"""

from __future__ import annotations

import threading

import casadi as ca
import numpy as np

from ilc_opt import lifted_matrix
from ilc_opt.laws.custom._casadi import Evaluator, at_zero_of
from ilc_opt.laws.custom.law import CustomCostILC


def vec(signal: np.ndarray) -> np.ndarray:
    """Time-major stacking ``[s(0); s(1); ...]``, written out here."""
    return np.asarray(signal).T.reshape(-1)


def unvec(vector: np.ndarray, channels: int) -> np.ndarray:
    return np.asarray(vector).reshape(-1, channels).T


Q, R = 3.0, 0.2


def cost(ctx):
    """Norm-optimal plus a term linear in ``Δu`` weighted by the measured ``y_k``."""
    return Q * ca.sumsqr(ctx.e_next) + R * ca.sumsqr(ctx.du) + ca.dot(ctx.y_k, ctx.du)


def constraints(ctx):
    """The last sample's predicted error is half the measured one (right side: last trial)."""
    return [ctx.e_next[:, -1] == 0.5 * ctx.e_k[:, -1]]


def dense_update(model, u, e, y):
    """``min q‖e − GΔ‖² + r‖Δ‖² + yᵀΔ  s.t.  (GΔ)_last = e_last / 2`` by a dense KKT solve."""
    N, p = e.shape[1], e.shape[0]
    G = lifted_matrix(model, N)
    n = G.shape[1]
    H = 2 * (Q * G.T @ G + R * np.eye(n))
    c = -2 * Q * G.T @ vec(e) + vec(y)
    A = G[-p:]  # time-major: the last p rows are the last sample
    b = 0.5 * e[:, -1]
    K = np.block([[H, A.T], [A, np.zeros((p, p))]])
    du = np.linalg.solve(K, np.concatenate([-c, b]))[:n]
    return u + unvec(du, u.shape[0])


def test_every_trial_solves_with_its_own_data_and_each_length_builds_its_own(make_model, rng):
    model = make_model(4, 2, 2, radius=0.8)
    law = CustomCostILC(model, cost, constraints)
    built = set()
    for N in (24, 24, 24, 17, 17, 24):
        u, e, y = (rng.standard_normal((2, N)) for _ in range(3))
        got = law.update(u, e, y=y)
        assert got.info["qp"].solver == "kkt"
        assert (got.info["build_time"] > 0) == (N not in built)  # built once per length
        built.add(N)
        np.testing.assert_allclose(got.u, dense_update(model, u, e, y), rtol=1e-9, atol=1e-10)


def test_evaluator_gives_a_plain_call_on_matrices_in_column_major_order(rng):
    a, b = ca.SX.sym("a", 3, 5), ca.SX.sym("b", 4)
    outputs = [ca.vec(ca.mtimes(a.T, a[:, :3]) @ ca.DM.ones(3)), ca.sumsqr(a) * b[0], ca.vec(a.T)]
    function = ca.Function("f", [a, b], outputs)
    evaluate = Evaluator(function)
    A, B = rng.standard_normal((3, 5)), rng.standard_normal(4)
    first = evaluate(A, B)
    for got, want in zip(first, function(A, B), strict=True):
        np.testing.assert_array_equal(got, np.asarray(want).reshape(-1, order="F"))
    kept = [f.copy() for f in first]
    evaluate(2 * A, B)  # outputs are fresh arrays: the first call's stay as they were
    for got, want in zip(first, kept, strict=True):
        np.testing.assert_array_equal(got, want)


def test_evaluator_from_several_threads_gives_each_its_own_values(rng):
    a = ca.SX.sym("a", 200)
    function = ca.Function("f", [a], [ca.cumsum(ca.sin(a))])
    evaluate = Evaluator(function)
    inputs = [rng.standard_normal(200) for _ in range(8)]
    out = [None] * len(inputs)

    def run(i):
        for _ in range(50):
            out[i] = evaluate(inputs[i])[0]

    threads = [threading.Thread(target=run, args=(i,)) for i in range(len(inputs))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for got, x in zip(out, inputs, strict=True):
        np.testing.assert_array_equal(got, np.asarray(function(x)).reshape(-1))


def test_at_zero_is_the_function_evaluated_at_zero(rng):
    x, p = ca.MX.sym("x", 6), ca.MX.sym("p", 4)
    W = ca.DM(rng.standard_normal((6, 4)))
    f = ca.sumsqr(x - ca.mtimes(W, p)) + ca.dot(p, p) * ca.sum1(x)
    outputs = [f, ca.gradient(f, x), ca.vertcat(x[:2] + p[:2], p[3] * 2)]
    plain = ca.Function("plain", [x, p], outputs)
    P = rng.standard_normal(4)
    got = at_zero_of(x, p, outputs)(P)
    for g, want in zip(got, plain(np.zeros(6), P), strict=True):
        np.testing.assert_allclose(g, np.asarray(want).reshape(-1), rtol=1e-14, atol=1e-14)

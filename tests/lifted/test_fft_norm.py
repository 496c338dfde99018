"""The FFT path of the lifted operator."""

from __future__ import annotations

import numpy as np
import pytest

import ilc_opt as ilc
from ilc_opt import lifted_matrix, to_lifted


@pytest.mark.parametrize("r", [0, 1, 2])
@pytest.mark.parametrize("method", ["sweep", "fft"])
def test_both_methods_match_the_dense_matrix(make_model, rng, r, method):
    model = make_model(n=5, m=3, p=2, relative_degree=r)
    N = 70
    op = ilc.LiftedOperator(model, N, method=method)
    G = lifted_matrix(model, N)
    v, w = rng.standard_normal((3, N)), rng.standard_normal((2, N))
    scale = np.abs(G).max() * N
    np.testing.assert_allclose(to_lifted(op.matvec(v)), G @ to_lifted(v), atol=1e-12 * scale)
    np.testing.assert_allclose(to_lifted(op.rmatvec(w)), G.T @ to_lifted(w), atol=1e-12 * scale)


def test_auto_picks_fft_for_constant_models_only(make_model, rng):
    model = make_model(n=3, m=1, p=1)
    assert ilc.LiftedOperator(model, 200).method == "fft"
    assert ilc.LiftedOperator(model, 10).method == "sweep"
    with pytest.raises(ilc.ParameterError):
        ilc.LiftedOperator(model, 10, method="dense")


def test_markov_parameters_by_doubling_equal_a_plain_loop(make_model):
    model = make_model(n=4, m=2, p=3, relative_degree=0)
    A, B, C, D = model.A, model.B, model.C, model.D
    loop, AkB = [D], B
    for _ in range(36):  # h_k = C A^(k-1) B by a plain loop
        loop.append(C @ AkB)
        AkB = A @ AkB
    np.testing.assert_allclose(model.markov_parameters(37), np.array(loop), atol=1e-12)
    np.testing.assert_allclose(model.markov_parameters(1), D[None], atol=0)

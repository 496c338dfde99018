"""Property-based tests (hypothesis) on random stable systems: the convergence
theorems of the laws hold for every system, weight and admissible gain drawn."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ilc_opt as ilc

N = 25
pytestmark = pytest.mark.filterwarnings("ignore::ilc_opt.errors.ILCWarning")


def stable_system(seed: int, n: int, m: int, p: int) -> ilc.LinearModel:
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= rng.uniform(0.1, 0.95) / max(abs(np.linalg.eigvals(A)))
    return ilc.LinearModel(
        A, rng.standard_normal((n, m)), rng.standard_normal((p, n)), None, dt=0.1
    )


systems = st.builds(
    stable_system,
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 5),
    m=st.integers(1, 3),
    p=st.integers(1, 3),
)


@settings(max_examples=40, deadline=None)
@given(
    model=systems,
    q=st.floats(1e-3, 1e3),
    r=st.floats(1e-3, 1e3),
    seed=st.integers(0, 2**32 - 1),
)
def test_norm_optimal_is_monotone_for_any_positive_weights(model, q, r, seed):
    """‖e_{k+1}‖ ≤ ‖e_k‖ on the model, for every q, r > 0 (Amann, Owens, Rogers 1996)."""
    ref = np.random.default_rng(seed).standard_normal((model.n_outputs, N))
    # Random systems may have fewer states than outputs, so a singular G: the
    # theorem holds for those too.
    law = ilc.NormOptimalILC(model, q, r, allow_singular=True)
    hist = ilc.run_trials(ilc.LinearPlant(model), law, ref, 4)
    assert np.all(np.diff(hist.error_norms) <= 1e-12 * hist.error_norms[0])


@settings(max_examples=40, deadline=None)
@given(model=systems, fraction=st.floats(0.01, 0.99), seed=st.integers(0, 2**32 - 1))
def test_gradient_is_monotone_below_the_step_bound(model, fraction, seed):
    """‖e_{k+1}‖ ≤ ‖e_k‖ for every 0 < β < 2/σ̄(G)² (correction 3 to the paper)."""
    ref = np.random.default_rng(seed).standard_normal((model.n_outputs, N))
    beta = fraction * 2.0 / ilc.LiftedOperator(model, N).norm() ** 2
    law = ilc.GradientILC(model, beta, allow_singular=True)
    hist = ilc.run_trials(ilc.LinearPlant(model), law, ref, 4)
    assert np.all(np.diff(hist.error_norms) <= 1e-12 * hist.error_norms[0])

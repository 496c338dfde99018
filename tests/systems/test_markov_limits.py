"""Markov parameters: bounded allocation and no overflow handed on (issue 21, point 10)."""

from __future__ import annotations

import numpy as np
import pytest

import ilc_opt as ilc
from ilc_opt.systems._markov import MARKOV_LIMIT

UNSTABLE = ilc.LinearModel([[3.0]], [[1.0]], [[1.0]], dt=0.1)  # h_k = 3^(k-1)


def test_a_count_beyond_the_memory_limit_is_refused_before_allocating():
    """Measured on main: MemoryError (or the machine swapping) for 10**12."""
    with pytest.raises(ilc.ParameterError, match="count: expected at most 268435456"):
        UNSTABLE.markov_parameters(10**12)
    assert MARKOV_LIMIT // (8 * 2) == 268435456  # n + p = 2 floats per parameter, 4 GiB


def test_overflowing_markov_parameters_are_a_model_error_naming_the_sample():
    h = UNSTABLE.markov_parameters(600)  # 3^598 < 1.8e308: still finite and exact
    np.testing.assert_allclose(h[1:, 0, 0], 3.0 ** np.arange(599), rtol=1e-12)
    first = int(np.floor(np.log(np.finfo(float).max) / np.log(3.0))) + 2  # 3^(k-1) > max
    with pytest.raises(ilc.ModelError, match=f"from h_{first} on"):
        UNSTABLE.markov_parameters(700)


def test_a_gradient_law_on_a_model_that_overflows_says_so():
    """Measured on main: ValueError: attempt to get argmax of an empty sequence."""
    with pytest.raises(ilc.ModelError, match="spectral radius of A 3"):
        ilc.GradientILC(UNSTABLE).update(np.zeros((1, 700)), np.ones((1, 700)))

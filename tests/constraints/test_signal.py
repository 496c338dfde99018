"""SignalConstraint refuses at construction what would fail (or hold for nothing) at use."""

from __future__ import annotations

import numpy as np
import pytest

import ilc_opt as io

IDENT = io.LinearModel(np.zeros((1, 1)), np.zeros((1, 2)), np.zeros((2, 1)), np.eye(2), 0.1)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"signal": 5}, io.ArgumentError, "signal: expected the name"),
        ({"signal": ""}, io.ArgumentError, "signal: expected the name"),
        ({"model": None}, io.ParameterError, "model: expected a discrete LinearModel"),
        ({"model": "plant"}, io.ModelError, "model: expected a LinearModel"),
        ({"model": io.LinearModel([[0.5]], [[1.0]], [[1.0]])}, io.ModelError, "discrete model"),
        ({"lower": "low"}, io.ArgumentError, "s.lower"),
        ({"upper": [1.0, np.nan]}, io.BoundsError, "NaN"),
        ({"upper": -np.inf}, io.InfeasibleError, "upper bound -inf"),
        ({"lower": np.inf}, io.InfeasibleError, "lower bound inf"),
        ({"lower": 2.0, "upper": 1.0}, io.InfeasibleError, "exceeds upper bound"),
        ({"lower": [0.0, 0.0, 0.0]}, io.DimensionError, "2 rows"),
        ({"matrix": np.ones((1, 3))}, io.DimensionError, "2 columns"),
        ({"matrix": [[1.0, np.inf]]}, io.NonFiniteError, "matrix"),
        ({"matrix": "T"}, io.ArgumentError, "matrix"),
        ({"offset": [1.0, 2.0, 3.0]}, io.DimensionError, "offset"),
        ({"rate": -1.0}, io.BoundsError, "rate"),
        ({"rate": np.nan}, io.BoundsError, "NaN"),
        ({"rate_of": 5}, io.ArgumentError, "rate_of: expected a callable"),
        ({"label": 5}, io.ArgumentError, "label: expected a string"),
    ],
)
def test_bad_constructions_are_refused(kwargs, error, match):
    """Measured on main: every one was accepted (issue 21, point 10)."""
    with pytest.raises(error, match=match):
        io.SignalConstraint(**{"signal": "s", "model": IDENT, **kwargs})


def test_good_constructions_keep_their_values():
    c = io.SignalConstraint(
        "s", IDENT, lower=[-1.0, -np.inf], upper=np.ones((2, 4)), rate=0.5, rate_of=np.sqrt
    )
    assert c.lower == [-1.0, -np.inf] and c.rate == 0.5 and c.name == "s"
    T, offset = io.SignalConstraint("s", IDENT, matrix=[[1.0, 1.0]], offset=[0.5]).transform()
    np.testing.assert_array_equal(T, [[1.0, 1.0]])
    np.testing.assert_array_equal(offset, [0.5])


def test_a_rate_of_returning_no_pair_is_named():
    c = io.SignalConstraint("s", IDENT, rate=0.1, rate_of=lambda v: v)
    with pytest.raises(io.ArgumentError, match=r"s.rate_of: expected it to return \(phi"):
        c.rated(np.ones((2, 4)))
    phi, slope = io.SignalConstraint("s", IDENT, rate_of=lambda v: (v**2, 2 * v)).rated(
        np.full((2, 3), 3.0)
    )
    np.testing.assert_array_equal(phi, np.full((2, 3), 9.0))
    np.testing.assert_array_equal(slope, np.full((2, 3), 6.0))

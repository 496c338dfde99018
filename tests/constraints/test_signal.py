"""SignalConstraint refuses at construction what would fail (or hold for nothing) at use."""

from __future__ import annotations

import numpy as np
import pytest

import ilc_opt as ilc

IDENT = ilc.LinearModel(np.zeros((1, 1)), np.zeros((1, 2)), np.zeros((2, 1)), np.eye(2), 0.1)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"signal": 5}, ilc.ArgumentError, "signal: expected the name"),
        ({"signal": ""}, ilc.ArgumentError, "signal: expected the name"),
        ({"model": None}, ilc.ParameterError, "model: expected a discrete LinearModel"),
        ({"model": "plant"}, ilc.ModelError, "model: expected a LinearModel"),
        ({"model": ilc.LinearModel([[0.5]], [[1.0]], [[1.0]])}, ilc.ModelError, "discrete model"),
        ({"lower": "low"}, ilc.ArgumentError, "s.lower"),
        ({"upper": [1.0, np.nan]}, ilc.BoundsError, "NaN"),
        ({"upper": -np.inf}, ilc.InfeasibleError, "upper bound -inf"),
        ({"lower": np.inf}, ilc.InfeasibleError, "lower bound inf"),
        ({"lower": 2.0, "upper": 1.0}, ilc.InfeasibleError, "exceeds upper bound"),
        ({"lower": [0.0, 0.0, 0.0]}, ilc.DimensionError, "2 rows"),
        ({"matrix": np.ones((1, 3))}, ilc.DimensionError, "2 columns"),
        ({"matrix": [[1.0, np.inf]]}, ilc.NonFiniteError, "matrix"),
        ({"matrix": "T"}, ilc.ArgumentError, "matrix"),
        ({"offset": [1.0, 2.0, 3.0]}, ilc.DimensionError, "offset"),
        ({"rate": -1.0}, ilc.BoundsError, "rate"),
        ({"rate": np.nan}, ilc.BoundsError, "NaN"),
        ({"rate_of": 5}, ilc.ArgumentError, "rate_of: expected a callable"),
        ({"label": 5}, ilc.ArgumentError, "label: expected a string"),
    ],
)
def test_bad_constructions_are_refused(kwargs, error, match):
    """Measured on main: every one was accepted (issue 21, point 10)."""
    with pytest.raises(error, match=match):
        ilc.SignalConstraint(**{"signal": "s", "model": IDENT, **kwargs})


def test_good_constructions_keep_their_values():
    c = ilc.SignalConstraint(
        "s", IDENT, lower=[-1.0, -np.inf], upper=np.ones((2, 4)), rate=0.5, rate_of=np.sqrt
    )
    assert c.lower == [-1.0, -np.inf] and c.rate == 0.5 and c.name == "s"
    T, offset = ilc.SignalConstraint("s", IDENT, matrix=[[1.0, 1.0]], offset=[0.5]).transform()
    np.testing.assert_array_equal(T, [[1.0, 1.0]])
    np.testing.assert_array_equal(offset, [0.5])


def test_a_rate_of_returning_no_pair_is_named():
    c = ilc.SignalConstraint("s", IDENT, rate=0.1, rate_of=lambda v: v)
    with pytest.raises(ilc.ArgumentError, match=r"s.rate_of: expected it to return \(phi"):
        c.rated(np.ones((2, 4)))
    phi, slope = ilc.SignalConstraint("s", IDENT, rate_of=lambda v: (v**2, 2 * v)).rated(
        np.full((2, 3), 3.0)
    )
    np.testing.assert_array_equal(phi, np.full((2, 3), 9.0))
    np.testing.assert_array_equal(slope, np.full((2, 3), 6.0))

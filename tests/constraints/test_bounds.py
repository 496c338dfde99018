"""Bounds: one value object for the constrained laws, validated once."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import random_stable_model

import ilc_opt as ilc
from ilc_opt.constraints.bounds import gather_bounds

N = 30
MODEL = random_stable_model(np.random.default_rng(5), n=3, m=2, p=2)


def test_fields_are_read_only_float_arrays_and_equal_bounds_compare_equal():
    b = ilc.Bounds(u_min=-1, u_max=[1, 2], du_max=0.5)
    assert b.u_min.dtype == float and b.u_max.shape == (2,)
    with pytest.raises(ValueError):
        b.u_max[0] = 5.0
    with pytest.raises(AttributeError):
        b.u_min = 0.0
    assert b == ilc.Bounds(u_min=-1.0, u_max=np.array([1.0, 2.0]), du_max=0.5)
    assert b != ilc.Bounds(u_min=-1.0, u_max=[1.0, 3.0], du_max=0.5)
    assert ilc.Bounds().empty and not b.empty and not b.bounds_outputs
    assert ilc.Bounds(y_max=1.0).bounds_outputs


def test_the_values_passed_in_are_copied():
    upper = np.ones(2)
    b = ilc.Bounds(u_max=upper)
    upper[0] = -7.0
    np.testing.assert_array_equal(b.u_max, [1.0, 1.0])


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"u_max": "1.0"}, ilc.ArgumentError, "u_max"),
        ({"u_min": True}, ilc.ArgumentError, "u_min"),
        ({"y_max": 1 + 2j}, ilc.ArgumentError, "y_max"),
        ({"du_max": [0.1, -0.1]}, ilc.BoundsError, "du_max"),
        ({"y_min": [0.0, np.nan]}, ilc.BoundsError, "NaN"),
        ({"u_max": [[1.0, 2.0], [3.0]]}, ilc.DimensionError, "u_max"),
        ({"signal_bounds": ["rotors"]}, ilc.ArgumentError, r"signal_bounds\[0\]"),
        ({"signal_bounds": "rotors"}, ilc.ArgumentError, "signal_bounds"),
        ({"u_min": 1.0, "u_max": 0.0}, ilc.InfeasibleError, "exceeds upper bound"),
        ({"y_min": [0.0, 2.0], "y_max": [1.0, 1.0]}, ilc.InfeasibleError, r"index \(1,\)"),
    ],
)
def test_bad_bounds_are_refused_at_construction(kwargs, error, match):
    with pytest.raises(error, match=match):
        ilc.Bounds(**kwargs)


def test_argument_errors_are_type_errors_and_parameter_errors():
    with pytest.raises(TypeError):
        ilc.Bounds(u_max="1")
    with pytest.raises(ilc.ParameterError):
        ilc.Bounds(u_max="1")


def test_a_per_channel_against_a_per_sample_bound_is_left_to_the_posed_bounds():
    """(2,) against (2, N) cannot be compared without knowing which axis is time."""
    b = ilc.Bounds(u_min=[0.0, 0.0], u_max=np.full((2, N), -1.0))  # crossed, found at use
    law = ilc.ConstrainedNormOptimalILC(MODEL, 1.0, 0.1, bounds=b)
    with pytest.raises(ilc.InfeasibleError, match="exceeds upper bound"):
        law.check_initial(np.zeros((2, N)))


def test_the_bounds_are_one_bounds_value_and_the_old_keywords_are_refused(rng):
    e = rng.standard_normal((2, N))
    u = np.zeros((2, N))
    new = ilc.ConstrainedNormOptimalILC(MODEL, 1.0, 0.1, bounds=ilc.Bounds(u_min=-0.1, u_max=0.1))
    assert np.abs(new.update(u, e).u).max() == pytest.approx(0.1, abs=1e-6)  # active
    # Never released: the keywords of the bounds and the third argument `constraints`.
    with pytest.raises(TypeError, match="unexpected keyword argument 'u_min'"):
        ilc.ConstrainedNormOptimalILC(MODEL, 1.0, 0.1, u_min=-0.1, u_max=0.1)
    ident = ilc.LinearModel(np.zeros((1, 1)), np.zeros((1, 2)), np.zeros((2, 1)), np.eye(2), 0.1)
    cons = ilc.SignalConstraint("s", ident, upper=0.05)
    with pytest.raises(ilc.ArgumentError, match="bounds: expected a Bounds or None, got list"):
        ilc.ProjectedGradientILC(MODEL, None, [cons])
    with pytest.raises(TypeError, match="unexpected keyword"):
        ilc.ConstrainedNormOptimalILC(MODEL, 1.0, 0.1, u_maximum=1.0)
    with pytest.raises(ilc.ArgumentError, match="bounds"):
        ilc.ConstrainedNormOptimalILC(MODEL, 1.0, 0.1, bounds={"u_max": 1.0})
    assert ilc.ProjectedGradientILC(
        MODEL, None, ilc.Bounds(signal_bounds=[cons])
    ).bounds.signal_bounds == (cons,)


def test_the_new_call_gives_no_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ilc.ConstrainedNormOptimalILC(MODEL, 1.0, 0.1, bounds=ilc.Bounds(u_max=1.0))
        ilc.ProjectedGradientILC(MODEL, bounds=ilc.Bounds(u_max=1.0))


def test_make_law_gathers_plain_bounds_and_refuses_them_twice():
    by_keys = ilc.make_law("projected_gradient", MODEL, u_max=0.2, du_max=0.1)
    by_table = ilc.make_law("projected_gradient", MODEL, bounds={"u_max": 0.2, "du_max": 0.1})
    assert by_keys.bounds == by_table.bounds == ilc.Bounds(u_max=0.2, du_max=0.1)
    with pytest.raises(ilc.ArgumentError, match="u_max"):
        gather_bounds({"bounds": {"u_max": 1.0}, "u_max": 2.0})
    with pytest.raises(ilc.ArgumentError, match="both"):
        gather_bounds({"bounds": ilc.Bounds(), "u_max": 2.0})
    assert gather_bounds({"Q": 1.0}) == {"Q": 1.0}


def test_repr_names_the_bounds_without_their_entries():
    cons = ilc.SignalConstraint("u_total", MODEL, upper=1.0, label="rotors")
    text = repr(ilc.Bounds(u_min=-1.0, u_max=np.ones((2, N)), signal_bounds=[cons]))
    assert text == f"Bounds(u_min=-1, u_max=array(2, {N}), signal_bounds=[{cons.name}])"


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"u_max": -np.inf}, ilc.InfeasibleError, r"u_max: upper bound -inf"),
        ({"u_min": np.inf}, ilc.InfeasibleError, r"u_min: lower bound inf"),
        (
            {"y_max": [1.0, -np.inf]},
            ilc.InfeasibleError,
            r"y_max: upper bound -inf at index \(1,\)",
        ),
        ({"y_min": [1, 2], "y_max": [1, 2, 3]}, ilc.DimensionError, r"\(2,\) and \(3,\)"),
        ({"u_min": np.zeros((2, 5)), "u_max": np.ones((2, 6))}, ilc.DimensionError, "u_min/u_max"),
        ({"u_min": [0.0, 0.0, 0.0], "u_max": np.ones((2, 6))}, ilc.DimensionError, "rows"),
        ({"u_max": np.ones((1, 2, 3))}, ilc.DimensionError, "u_max: expected a scalar"),
        ({"du_max": np.ones((1, 2, 3))}, ilc.DimensionError, "du_max: expected a scalar"),
    ],
)
def test_bounds_that_cannot_hold_or_be_compared_are_refused(kwargs, error, match):
    """Measured on main: each was accepted (issue 21, point 6)."""
    with pytest.raises(error, match=match):
        ilc.Bounds(**kwargs)


def test_an_upper_bound_of_minus_inf_never_reaches_a_law():
    """Measured on main: the law returned an input with no error."""
    with pytest.raises(ilc.InfeasibleError):
        ilc.ConstrainedNormOptimalILC(MODEL, 1, 1, bounds=ilc.Bounds(u_max=-np.inf))
    free = ilc.Bounds(u_min=-np.inf, u_max=np.inf, du_max=np.inf)  # ±inf on the free side: fine
    assert free.u_max == np.inf


def test_an_unknown_key_of_a_bounds_table_is_named():
    with pytest.raises(ilc.ArgumentError, match="u_maxx") as caught:
        gather_bounds({"bounds": {"u_maxx": 1.0}})
    assert "u_max" in str(caught.value)  # the keys it knows
    with pytest.raises(ilc.ArgumentError, match=r"\[law.bounds\] y_mni"):
        gather_bounds({"bounds": {"y_mni": 1.0}}, where=("[law] ", "[law.bounds] "))

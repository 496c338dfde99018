"""Inspecting a History: one-line repr, len, h[k], h.time, to_dataframe; shape hints."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from ilc_opt import DimensionError, GradientILC, ILCError, LinearPlant, run_trials

N, TRIALS = 400, 5


@pytest.fixture
def hist(square_model, rng):
    return run_trials(
        LinearPlant(square_model), GradientILC(square_model), rng.standard_normal((2, N)), TRIALS
    )


def test_repr_is_one_short_line(hist):
    text = repr(hist)
    assert "\n" not in text and len(text) < 120, text
    assert "law='gradient'" in text and f"trials={TRIALS}" in text and f"N={N}" in text
    assert f"{hist.error_norms[-1]:.4g}" in text  # the final error
    assert len(repr(hist[0])) < 160 and "\n" not in repr(hist[0])


def test_len_and_items_are_the_trials(hist):
    assert len(hist) == TRIALS
    last = hist[-1]
    assert last.trial == TRIALS and hist[TRIALS - 1].trial == TRIALS
    np.testing.assert_array_equal(last.u, hist.inputs[-1])
    np.testing.assert_array_equal(last.y, hist.outputs[-1])
    np.testing.assert_allclose(last.e, hist.reference - hist.outputs[-1], rtol=1e-15)
    assert last.error_norm == pytest.approx(np.linalg.norm(last.e), rel=1e-12)
    assert hist[1].beta == hist.betas[1]
    with pytest.raises(IndexError):
        hist[TRIALS]
    with pytest.raises(DimensionError, match="integer"):
        hist["last"]


def test_time_is_an_attribute(hist):
    np.testing.assert_allclose(hist.time, hist.dt * np.arange(1, N + 1))
    np.testing.assert_array_equal(hist.time, hist.sample_times(channel=1))


def test_to_dataframe_holds_every_sample(hist):
    pytest.importorskip("pandas")
    frame = hist.to_dataframe()
    assert len(frame) == TRIALS * N
    y0 = hist.output_names[0]
    np.testing.assert_array_equal(frame.loc[3][y0].to_numpy(), hist.outputs[2, 0])
    np.testing.assert_array_equal(frame.loc[3][f"e_{y0}"].to_numpy(), hist.errors[2, 0])
    np.testing.assert_array_equal(frame.loc[5]["t"].to_numpy(), hist.time)
    u1 = hist.input_names[1]
    np.testing.assert_array_equal(frame.loc[2][f"u_{u1}"].to_numpy(), hist.inputs[1, 1])


def test_to_dataframe_without_pandas_says_so(hist, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas now fails
    with pytest.raises(ILCError, match="pandas is not installed"):
        hist.to_dataframe()


def test_shape_error_names_N_and_suggests_the_transpose(square_model, rng):
    plant, law = LinearPlant(square_model), GradientILC(square_model)
    with pytest.raises(DimensionError) as info:
        run_trials(plant, law, rng.standard_normal((200, 2)), 2)
    text = str(info.value)
    assert "expected shape (2, N)" in text and "got (200, 2)" in text
    assert "transpose (.T)" in text and "(2, 200)" in text
    with pytest.raises(DimensionError) as info:  # u0 of the wrong length: the actual N, no .T
        run_trials(plant, law, rng.standard_normal((2, 50)), 2, u0=np.zeros((2, 49)))
    assert "expected shape (2, 50)" in str(info.value) and ".T" not in str(info.value)

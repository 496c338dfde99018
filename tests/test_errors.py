"""The exception hierarchy: every ILCError also is the matching built-in."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

import ilc_opt
import ilc_opt.errors
from ilc_opt import (
    DimensionError,
    FileFormatError,
    ILCError,
    LinearModel,
    ModelError,
    NonFiniteError,
    ParameterError,
    SolverError,
    StepSizeError,
)

BUILTIN = {
    ilc_opt.ArgumentError: TypeError,
    ilc_opt.BoundsError: ValueError,
    ilc_opt.CSVFormatError: ValueError,
    ilc_opt.InfeasibleError: RuntimeError,
    ilc_opt.LawCheckError: RuntimeError,
    DimensionError: ValueError,
    NonFiniteError: ValueError,
    ParameterError: ValueError,
    ModelError: ValueError,
    FileFormatError: ValueError,
    StepSizeError: ValueError,
    SolverError: RuntimeError,
    ilc_opt.SaveError: OSError,
}


def _raise_dimension():
    LinearModel(np.eye(2), np.ones((2, 1)), np.ones((1, 3)))


def _raise_step_size():
    model = LinearModel([[0.5]], [[1.0]], [[1.0]], dt=0.1)
    ilc_opt.GradientILC(model, beta=1e6).update(np.zeros((1, 5)), np.ones((1, 5)))


def _raise_non_finite():
    model = LinearModel([[0.5]], [[1.0]], [[1.0]], dt=0.1)
    ilc_opt.GradientILC(model).update(np.zeros((1, 5)), np.full((1, 5), np.nan))


def _raise_csv(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("time,a\n0.0,not-a-number\n")
    ilc_opt.read_signals(path, ["a"])


#: Each error class, raised by the API (not by the test), with the built-in it must also be.
RAISED = {
    DimensionError: (lambda tmp: _raise_dimension(), ValueError),
    ParameterError: (lambda tmp: LinearModel([[1.0]], [[1.0]], [[1.0]], dt=-1.0), ValueError),
    StepSizeError: (lambda tmp: _raise_step_size(), ValueError),
    NonFiniteError: (lambda tmp: _raise_non_finite(), ValueError),
    ilc_opt.ArgumentError: (lambda tmp: ilc_opt.Bounds(u_max="1"), TypeError),
    ilc_opt.BoundsError: (lambda tmp: ilc_opt.Bounds(du_max=-1.0), ValueError),
    ilc_opt.InfeasibleError: (lambda tmp: ilc_opt.Bounds(u_min=1.0, u_max=0.0), RuntimeError),
    ilc_opt.CSVFormatError: (_raise_csv, ValueError),
}


@pytest.mark.parametrize("cls", list(RAISED), ids=lambda c: c.__name__)
def test_the_api_raises_each_error_catchable_as_its_builtin(cls, tmp_path):
    trigger, builtin = RAISED[cls]
    with pytest.raises(builtin) as info:
        trigger(tmp_path)
    assert type(info.value) is cls, f"expected {cls.__name__}, got {type(info.value).__name__}"
    assert isinstance(info.value, ILCError) and cls.__doc__


def test_the_hierarchy_groups_what_callers_catch_together():
    assert issubclass(ilc_opt.CSVFormatError, FileFormatError)
    assert issubclass(ilc_opt.ArgumentError, ParameterError)
    assert issubclass(ilc_opt.ArgumentError, TypeError)
    assert issubclass(ilc_opt.BoundsError, ParameterError)
    for cls, builtin in BUILTIN.items():
        assert issubclass(cls, builtin), cls


def test_history_and_trial_are_declared_on_every_error():
    error = SolverError("x")
    assert error.history is None and error.trial is None
    assert "history" in ILCError.__annotations__ and "trial" in ILCError.__annotations__


def test_step_size_error_is_a_parameter_error():
    assert issubclass(StepSizeError, ParameterError)


def test_every_error_class_is_covered_and_exported():
    """A new error class must say which built-in it inherits (extend BUILTIN)."""
    classes = {
        obj
        for _, obj in inspect.getmembers(ilc_opt.errors, inspect.isclass)
        if issubclass(obj, ILCError) and obj is not ILCError
    }
    for cls in classes:
        assert cls.__name__ in ilc_opt.errors.__all__
        builtins = [b for b in (ValueError, RuntimeError, TypeError, OSError) if issubclass(cls, b)]
        assert builtins, f"{cls.__name__} inherits no built-in exception"
    assert set(BUILTIN) <= classes
    assert issubclass(ILCError, Exception) and not issubclass(ILCError, ValueError)


def test_errors_from_the_api_are_catchable_as_builtins():
    with pytest.raises(ValueError):
        LinearModel(np.ones((2, 3)), np.ones((2, 1)), np.ones((1, 2)))
    with pytest.raises(ILCError):
        LinearModel([[1.0]], [[1.0]], [[1.0]], dt=-1.0)


def test_messages_say_what_was_expected_and_what_was_got():
    with pytest.raises(DimensionError) as info:
        LinearModel(np.eye(2), np.ones((2, 1)), np.ones((1, 3)))
    message = str(info.value)
    assert "expected" in message and "got" in message and "(1, 3)" in message
    with pytest.raises(ParameterError) as info:
        LinearModel([[1.0]], [[1.0]], [[1.0]], dt=-1.0)
    assert "expected" in str(info.value) and "-1.0" in str(info.value)


def test_errors_are_exported_at_top_level():
    for cls in (ILCError, *BUILTIN):
        assert getattr(ilc_opt, cls.__name__) is cls

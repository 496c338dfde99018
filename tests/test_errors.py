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
    DimensionError: ValueError,
    NonFiniteError: ValueError,
    ParameterError: ValueError,
    ModelError: ValueError,
    FileFormatError: ValueError,
    StepSizeError: ValueError,
    SolverError: RuntimeError,
}


@pytest.mark.parametrize("cls", list(BUILTIN), ids=lambda c: c.__name__)
def test_subclass_inherits_ilc_error_and_builtin(cls):
    assert issubclass(cls, ILCError)
    assert issubclass(cls, BUILTIN[cls])
    with pytest.raises(BUILTIN[cls]):
        raise cls("expected x, got y")
    assert cls.__doc__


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
        builtins = [b for b in (ValueError, RuntimeError, TypeError) if issubclass(cls, b)]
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

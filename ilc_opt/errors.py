"""The exception hierarchy of ilc-opt.

Every error the toolkit raises on purpose is an :class:`ILCError`. Each
subclass also inherits the matching built-in exception, so code that already
catches ``ValueError`` or ``RuntimeError`` keeps working.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "ArgumentError",
    "BoundsError",
    "CSVFormatError",
    "DimensionError",
    "ExperimentError",
    "FileFormatError",
    "ILCError",
    "ILCWarning",
    "InfeasibleError",
    "LawCheckError",
    "ModelError",
    "NonFiniteError",
    "ParameterError",
    "SaveError",
    "SolverError",
    "StepSizeError",
    "UnstableFilterWarning",
]


class ILCError(Exception):
    """Base class of every error raised by ilc-opt.

    Attributes
    ----------
    history : History or None
        Set by :func:`~ilc_opt.run_trials` when a trial, an update or the
        save fails: the trials run so far (save them with ``History.save``).
        Any other exception out of ``run_trials`` (a plant's, a law's,
        ``KeyboardInterrupt``) gets the same two attributes and a note saying so.
    trial : int or None
        Set with ``history``: the trial after which the failure happened
        (the number of trials in ``history``).
    """

    history: Any = None
    trial: int | None = None


class DimensionError(ILCError, ValueError):
    """An array has the wrong shape, or two objects disagree on a size."""


class NonFiniteError(ILCError, ValueError):
    """An array holds NaN or inf where finite numbers are required."""


class ModelError(ILCError, ValueError):
    """A model cannot be used as asked (wrong kind, zero lifted matrix, ...)."""


class ParameterError(ILCError, ValueError):
    """A hyper-parameter, sample time or length is out of its valid range."""


class ArgumentError(ParameterError, TypeError):
    """An argument is of the wrong type (a string for a number, a non-callable for a callback)."""


class BoundsError(ParameterError):
    """Bounds contradict each other (a lower bound above its upper bound, a negative rate)."""


class StepSizeError(ParameterError):
    """A learning gain lies outside the range that guarantees convergence."""


class FileFormatError(ILCError, ValueError):
    """A file is not what ilc-opt wrote (missing fields, wrong version, ...)."""


class CSVFormatError(FileFormatError):
    """A signal CSV file is malformed; the message names the file, row and column."""


class SaveError(ILCError, OSError):
    """A result could not be written (a directory in its place, a full disk, no permission).

    Raised by :func:`~ilc_opt.run_trials` when saving to ``save_to`` fails;
    its ``history`` holds every trial run, so nothing measured is lost.
    """


class ExperimentError(ILCError, RuntimeError):
    """An experiment store refuses an operation (folder in use, log already recorded, ...)."""


class SolverError(ILCError, RuntimeError):
    """A numerical solver failed."""


class InfeasibleError(SolverError):
    """The constraints of an optimisation problem cannot all hold."""


class LawCheckError(ILCError, RuntimeError):
    """A law fails a conformance check of :func:`ilc_opt.testing.check_law`.

    Attributes
    ----------
    check : str
        The check it fails: one of :data:`ilc_opt.testing.CHECKS`, or
        ``"build"`` when the law could not be built.
    """

    def __init__(self, message: str, check: str) -> None:
        super().__init__(message)
        self.check = check


class ILCWarning(UserWarning):
    """A warning from ilc-opt: something runs as asked, but a guarantee is weaker than usual."""


class UnstableFilterWarning(ILCWarning):
    """A filter the toolkit built or was given is unstable: run over a trial, it grows.

    E.g. :func:`~ilc_opt.model_inverse` of a model with zeros outside the
    unit circle; the message names the poles and a stable alternative.
    """

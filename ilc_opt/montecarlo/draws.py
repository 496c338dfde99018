"""The results of a Monte-Carlo sweep, one per draw: :class:`Draws`."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ilc_opt.errors import ArgumentError, DimensionError, ParameterError
from ilc_opt.montecarlo.seeds import _count, task_seed

__all__ = ["Draws"]


@dataclass(frozen=True, eq=False, repr=False)
class Draws(Sequence):
    """The results of :func:`~ilc_opt.montecarlo.map_seeded`, in draw order.

    A sequence: ``draws[i]`` is what draw ``i`` returned (its seed is
    ``draws.seed(i)``), ``len(draws)`` their number, ``list(draws)`` all of
    them. When every draw returned a :class:`~ilc_opt.History` (or any object
    with its ``error_norms``, one per trial), the error norms of the whole
    sweep are at hand: :attr:`error_norms` shaped ``(draws, trials)``, their
    mean and quantiles over the draws per trial.

    Attributes
    ----------
    results : tuple
        What each draw returned, draw ``0`` first.
    base_seed : int
        The sweep's seed: draw ``i`` ran with ``task_seed(base_seed, i)``.

    Raises
    ------
    ArgumentError
        When ``results`` is no tuple or list, or ``base_seed`` no integer.
    ParameterError
        When ``base_seed`` is negative.
    """

    results: tuple
    base_seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.results, tuple | list):
            raise ArgumentError(f"results: expected a tuple of results, got {self.results!r}")
        object.__setattr__(self, "results", tuple(self.results))
        object.__setattr__(self, "base_seed", _count(self.base_seed, "base_seed", 0))

    # -- the sequence ---------------------------------------------------------------
    def __len__(self) -> int:
        """The number of draws."""
        return len(self.results)

    def __getitem__(self, index: Any) -> Any:
        """Draw ``index``'s result (negative counts from the end); a slice gives a tuple."""
        n = len(self.results)
        if isinstance(index, slice):
            return self.results[index]
        if isinstance(index, bool) or not isinstance(index, int | np.integer):
            raise DimensionError(
                f"Draws index: expected an integer draw index (0 ... {n - 1}, or negative from "
                f"the end) or a slice, got {index!r}"
            )
        if not -n <= index < n:
            raise IndexError(f"Draws index: expected -{n} ... {n - 1} ({n} draws), got {index}")
        return self.results[index]

    def __iter__(self) -> Iterator[Any]:
        return iter(self.results)

    def seed(self, index: int) -> np.random.SeedSequence:
        """The seed sequence draw ``index`` ran with, ``task_seed(base_seed, index)``.

        Parameters
        ----------
        index : int
            The draw, ``0 ... len(self) - 1``.
        """
        if isinstance(index, bool) or not isinstance(index, int | np.integer):
            raise DimensionError(f"index: expected a draw index, got {index!r}")
        if not 0 <= index < len(self):
            raise DimensionError(f"index: expected 0 ... {len(self) - 1}, got {index}")
        return task_seed(self.base_seed, index)

    # -- error norms of History-like draws --------------------------------------------
    @property
    def error_norms(self) -> np.ndarray:
        """The error norm of every draw and trial, ``(draws, trials)``.

        Row ``i`` is ``draws[i].error_norms`` (for a History, ``‖e_k‖₂`` of
        trial ``k`` over all channels and samples).

        Raises
        ------
        ArgumentError
            When a draw's result has no ``error_norms`` (it is no History).
        DimensionError
            When the draws ran different numbers of trials (a ``callback``
            or a guard stopped some early): the message names them.
        """
        rows = []
        for i, result in enumerate(self.results):
            norms = getattr(result, "error_norms", None)
            if norms is None:
                raise ArgumentError(
                    f"Draws.error_norms: expected every draw to return a History (or an object "
                    f"with error_norms), got {type(result).__name__} from draw {i}"
                )
            norms = np.asarray(norms, dtype=float)
            if norms.ndim != 1:
                raise DimensionError(
                    f"Draws.error_norms: expected one norm per trial from each draw, got an "
                    f"array shaped {norms.shape} from draw {i}"
                )
            rows.append(norms)
        lengths = sorted({len(r) for r in rows})
        if len(lengths) > 1:
            first = {k: next(i for i, r in enumerate(rows) if len(r) == k) for k in lengths}
            seen = ", ".join(f"{k} (draw {i})" for k, i in first.items())
            raise DimensionError(
                f"Draws.error_norms: expected the same number of trials in every draw, got "
                f"{seen}; compare them one by one (draws[i].error_norms)"
            )
        return np.stack(rows)

    @property
    def final_error_norms(self) -> np.ndarray:
        """The error norm of each draw's last trial, ``(draws,)``."""
        return self.error_norms[:, -1]

    @property
    def mean_error_norms(self) -> np.ndarray:
        """The mean over the draws of the error norm of each trial, ``(trials,)``."""
        return self.error_norms.mean(axis=0)

    def quantile(self, q: Any) -> np.ndarray:
        """Quantiles over the draws of the error norm of each trial.

        ``np.quantile(error_norms, q, axis=0)`` (linear interpolation between
        order statistics): ``quantile(0.5)`` is the median draw per trial,
        ``quantile([0.1, 0.9])`` an 80 % band.

        Parameters
        ----------
        q : float or array_like of float
            Quantiles in ``[0, 1]``.

        Returns
        -------
        ndarray, shape (trials,) or (len(q), trials)

        Raises
        ------
        ParameterError
            When a ``q`` is outside ``[0, 1]`` or no number.
        """
        try:
            qs = np.asarray(q, dtype=float)
        except (TypeError, ValueError):
            raise ParameterError(f"q: expected numbers in [0, 1], got {q!r}") from None
        if qs.ndim > 1 or not np.all((qs >= 0) & (qs <= 1)):
            raise ParameterError(f"q: expected a number or a list of numbers in [0, 1], got {q!r}")
        return np.quantile(self.error_norms, qs, axis=0)

    def __repr__(self) -> str:
        """One line: the draws, the seed and, for Histories, the median first and last norm."""
        kinds = sorted({type(r).__name__ for r in self.results})
        head = f"Draws({len(self)} draws of {'/'.join(kinds)}, base_seed={self.base_seed}"
        try:
            norms = self.error_norms
        except (ArgumentError, DimensionError):
            return head + ")"
        median = np.median(norms, axis=0)
        return (
            f"{head}; median ‖e‖ {median[0]:.4g} at trial 1, {median[-1]:.4g} at trial "
            f"{norms.shape[1]})"
        )

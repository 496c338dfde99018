"""The seed of each draw of a Monte-Carlo sweep: :func:`task_seed`."""

from __future__ import annotations

import numpy as np

from ilc_opt.errors import ArgumentError, ParameterError

__all__ = ["task_seed"]


def _count(value: object, name: str, least: int) -> int:
    """``value`` as an ``int`` of at least ``least``: another type is an :class:`ArgumentError`,
    a smaller integer a :class:`ParameterError`."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ArgumentError(f"{name}: expected an integer, got {value!r}")
    if value < least:
        kind = "a positive integer" if least == 1 else "a non-negative integer"
        raise ParameterError(f"{name}: expected {kind}, got {value!r}")
    return int(value)


def task_seed(base_seed: int, index: int) -> np.random.SeedSequence:
    """The seed sequence of task ``index`` of a run seeded with ``base_seed``.

    ``SeedSequence(base_seed, spawn_key=(index,))``, which is what
    ``SeedSequence(base_seed).spawn(n)[index]`` gives for every ``n > index``:
    the task's random numbers depend on the base seed and its index only.

    Parameters
    ----------
    base_seed : int
        The run's seed, a non-negative integer.
    index : int
        The task's index, a non-negative integer.

    Returns
    -------
    numpy.random.SeedSequence

    Raises
    ------
    ArgumentError
        When either is not an integer.
    ParameterError
        When either is negative.

    Examples
    --------
    >>> import numpy as np
    >>> from ilc_opt.montecarlo import task_seed
    >>> a = np.random.default_rng(task_seed(7, 2)).random()
    >>> b = np.random.default_rng(np.random.SeedSequence(7).spawn(3)[2]).random()
    >>> a == b
    True
    """
    base_seed = _count(base_seed, "base_seed", 0)
    index = _count(index, "index", 0)
    return np.random.SeedSequence(base_seed, spawn_key=(index,))

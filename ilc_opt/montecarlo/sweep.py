"""Seeded draws through any executor: :func:`map_seeded`."""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from typing import Any

from ilc_opt.errors import ArgumentError
from ilc_opt.montecarlo.draws import Draws
from ilc_opt.montecarlo.seeds import _count, task_seed
from ilc_opt.progress import progress_bar

__all__ = ["available_cores", "map_seeded"]


def available_cores() -> int:
    """The CPU cores this process may run on: the workers of the default pool.

    ``len(os.sched_getaffinity(0))`` where the platform has it (Linux: the
    cores a container, ``taskset`` or a batch scheduler leaves to the process),
    else ``os.cpu_count()``; at least 1.
    """
    affinity = getattr(os, "sched_getaffinity", None)
    if affinity is not None:
        return max(1, len(affinity(0)))
    return max(1, os.cpu_count() or 1)


def map_seeded(
    fn: Callable[..., Any],
    n: int,
    args: tuple = (),
    *,
    base_seed: int = 0,
    executor: Executor | None = None,
    progress: bool = True,
    desc: str = "draws",
) -> Draws:
    """``[fn(i, task_seed(base_seed, i), *args) for i in range(n)]``, through an executor.

    Every draw ``i`` gets its own seed sequence (:func:`task_seed`), so the
    results are the same whichever executor runs the draws, on how many
    workers, and in whatever order they finish; they are returned in index
    order.

    Parameters
    ----------
    fn : callable
        ``fn(index, seed_sequence, *args)``, one draw. For a process pool or a
        Dask cluster it must be picklable: a function importable on the
        workers (defined in a module, not in ``__main__`` of a spawned
        interpreter; Dask also ships functions of a notebook).
    n : int
        Number of draws, at least 1.
    args : tuple
        Further arguments of every draw (picklable likewise).
    base_seed : int
        Seed of the run, a non-negative integer.
    executor : concurrent.futures.Executor, optional
        Runs the draws: anything with ``submit(fn, *args)`` returning a
        :class:`concurrent.futures.Future` (a thread or process pool, a Dask
        ``Client.get_executor()``). It is used as is and left running. By
        default a :class:`~concurrent.futures.ProcessPoolExecutor` with
        ``min(n, available_cores())`` workers (:func:`available_cores`),
        created and shut down by the call.
    progress : bool
        A bar of the draws finished (:func:`~ilc_opt.progress.progress_bar`).
    desc : str
        Its label.

    Returns
    -------
    Draws
        The draws' results in index order, with ``base_seed``; for results
        that are :class:`~ilc_opt.History` objects (or have their
        ``error_norms``), the error norms stacked per draw and trial.

    Raises
    ------
    ArgumentError
        When ``fn`` is not callable, ``executor`` has no ``submit``, ``args``
        is no tuple, ``desc`` no string, or ``n`` or ``base_seed`` no integer.
    ParameterError
        When ``n`` is below 1 or ``base_seed`` negative.

    Notes
    -----
    Same seeds, same results: bit for bit wherever the draws compute alike.
    A multithreaded BLAS (OpenBLAS, MKL) sums a large matrix product in an
    order that depends on its number of threads, and Dask's worker
    processes run it single-threaded (``distributed.nanny.pre-spawn-environ``);
    there the draws agree with a run in the caller's process to rounding
    only. Run both with the same BLAS threads (``OPENBLAS_NUM_THREADS=1``)
    when the bits matter.

    When a draw raises, the draws not yet started are cancelled and its
    exception propagates with a note naming the draw's index and seed.
    """
    if not callable(fn):
        raise ArgumentError(f"fn: expected a callable fn(index, seed_sequence, *args), got {fn!r}")
    n = _count(n, "n", 1)
    base_seed = _count(base_seed, "base_seed", 0)
    if not isinstance(args, tuple):
        raise ArgumentError(f"args: expected a tuple of further arguments, got {args!r}")
    if not isinstance(desc, str):
        raise ArgumentError(f"desc: expected a string, got {desc!r}")
    if executor is not None and not callable(getattr(executor, "submit", None)):
        raise ArgumentError(
            f"executor: expected a concurrent.futures.Executor (an object with "
            f"submit(fn, *args)), got {executor!r}"
        )
    own = executor is None
    pool = ProcessPoolExecutor(max_workers=min(n, available_cores())) if own else executor
    futures: dict[Future, int] = {}
    bar = progress_bar(n, desc, progress, unit="draw")
    try:
        for i in range(n):
            futures[pool.submit(fn, i, task_seed(base_seed, i), *args)] = i
        results: list[Any] = [None] * n
        for fut in as_completed(futures):
            i = futures[fut]
            try:
                results[i] = fut.result()
            except BaseException as exc:
                exc.add_note(f"in draw {i} of map_seeded (seed task_seed({base_seed}, {i}))")
                raise
            bar.update(1)
        return Draws(tuple(results), base_seed)
    finally:
        bar.close()
        for fut in futures:  # after a failure: what has not started does not start
            fut.cancel()
        if own:
            pool.shutdown(wait=True, cancel_futures=True)

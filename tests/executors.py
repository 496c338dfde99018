"""Executors for testing seeded sweeps: one in the caller's thread, one that runs out of order."""

from __future__ import annotations

from concurrent.futures import Executor, Future

__all__ = ["ReversedExecutor", "SerialExecutor"]


class SerialExecutor(Executor):
    """Runs each task in the caller's thread when it is submitted."""

    def submit(self, fn, /, *args, **kwargs):
        fut: Future = Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # handed to the caller
            fut.set_exception(exc)
        return fut


class ReversedExecutor(Executor):
    """Holds the tasks until ``expected`` are submitted, then runs them last to first."""

    def __init__(self, expected: int) -> None:
        self.expected, self.pending, self.finished = expected, [], []

    def submit(self, fn, /, *args, **kwargs):
        fut: Future = Future()
        self.pending.append((fut, fn, args, kwargs))
        if len(self.pending) == self.expected:
            for f, g, a, k in reversed(self.pending):
                f.set_result(g(*a, **k))
                self.finished.append(a[0])
        return fut

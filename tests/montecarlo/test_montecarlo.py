"""Monte-Carlo sweeps (ilc_opt.montecarlo): the same draws whatever runs them, the default
pool, the progress bar, the Draws container and the refusals."""

from __future__ import annotations

import io
import os
import sys
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor
from typing import ClassVar

import numpy as np
import pytest
from executors import ReversedExecutor, SerialExecutor

import ilc_opt
from ilc_opt import ArgumentError, DimensionError, History, ParameterError
from ilc_opt.montecarlo import Draws, available_cores, map_seeded, task_seed
from ilc_opt.montecarlo import sweep as sweep_module

A, B, C = [[0.6, 0.2], [0.0, 0.5]], [[0.0], [1.0]], [[1.0, 0.0]]
N, TRIALS, BASE = 40, 4, 11
REF = np.sin(np.linspace(0, np.pi, N))[None]


def one_draw(index: int, seq: np.random.SeedSequence, trials: int) -> History:
    """A plant whose input gain is drawn in [0.7, 1.3] times the model's, with measurement
    noise and a random initial state, learning with norm-optimal ILC on the nominal model."""
    rng = np.random.default_rng(seq)
    gain = rng.uniform(0.7, 1.3)
    true = ilc_opt.LinearModel(A, np.multiply(B, gain), C, dt=0.1)
    plant = ilc_opt.PerturbedPlant(
        ilc_opt.LinearPlant(true), x0_std=[0.05, 0.05], noise_std=0.01, seed=rng.integers(2**62)
    )
    law = ilc_opt.NormOptimalILC(ilc_opt.LinearModel(A, B, C, dt=0.1), 1.0, 0.1)
    return ilc_opt.run_trials(plant, law, REF, trials)


def serial(n: int, base_seed: int = BASE) -> list[History]:
    """The same draws in a plain loop, seeded by spawning (not by task_seed)."""
    seqs = np.random.SeedSequence(base_seed).spawn(n)
    return [one_draw(i, seqs[i], TRIALS) for i in range(n)]


def assert_same(draws: Draws, expected: list[History]) -> None:
    """Bit for bit: every input, output, error, gain and prediction (not the wall times)."""
    assert isinstance(draws, Draws) and len(draws) == len(expected)
    for i, (got, want) in enumerate(zip(draws, expected, strict=True)):
        for name in ("inputs", "outputs", "errors", "betas", "predicted_error_norms"):
            a, b = getattr(got, name), getattr(want, name)
            assert np.array_equal(a, b, equal_nan=True), f"draw {i}: {name} differ"
        assert np.array_equal(got.signals["y_true"], want.signals["y_true"]), i


@pytest.fixture(scope="module")
def expected() -> list[History]:
    return serial(5)


def test_task_seed_is_the_spawned_child_of_the_base_seed():
    for base, index in ((0, 0), (7, 3), (2**40, 12)):
        child = np.random.SeedSequence(base).spawn(index + 1)[index]
        got = task_seed(base, index)
        assert np.array_equal(got.generate_state(8), child.generate_state(8))
    assert not np.array_equal(task_seed(7, 0).generate_state(4), task_seed(7, 1).generate_state(4))


@pytest.mark.parametrize(
    "make",
    [
        pytest.param(lambda: ThreadPoolExecutor(3), id="threads-3"),
        pytest.param(lambda: ProcessPoolExecutor(1), id="processes-1"),
        pytest.param(lambda: ProcessPoolExecutor(2), id="processes-2"),
        pytest.param(SerialExecutor, id="serial"),
    ],
)
def test_the_same_draws_bit_for_bit_on_every_executor(make, expected):
    with make() as pool:
        draws = map_seeded(one_draw, 5, (TRIALS,), base_seed=BASE, executor=pool, progress=False)
    assert_same(draws, expected)
    assert draws.base_seed == BASE


def test_the_same_draws_when_they_finish_last_to_first(expected):
    pool = ReversedExecutor(5)
    draws = map_seeded(one_draw, 5, (TRIALS,), base_seed=BASE, executor=pool)
    assert pool.finished == [4, 3, 2, 1, 0]
    assert_same(draws, expected)


def test_the_default_pool_gives_the_same_draws(expected):
    assert_same(map_seeded(one_draw, 5, (TRIALS,), base_seed=BASE, progress=False), expected)


@pytest.mark.parametrize("processes", [False, True], ids=["dask-threads", "dask-processes"])
def test_the_same_draws_bit_for_bit_on_a_local_dask_cluster(processes, expected):
    distributed = pytest.importorskip("distributed")
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=processes, dashboard_address=":0"
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        draws = map_seeded(
            one_draw, 5, (TRIALS,), base_seed=BASE, executor=client.get_executor(), progress=False
        )
    assert_same(draws, expected)


def test_another_base_seed_gives_other_draws(expected):
    other = map_seeded(one_draw, 2, (TRIALS,), base_seed=BASE + 1, executor=SerialExecutor())
    assert not np.array_equal(other[0].outputs, expected[0].outputs)
    # the first draws of a longer sweep are those of a shorter one
    shorter = map_seeded(one_draw, 2, (TRIALS,), base_seed=BASE, executor=SerialExecutor())
    assert_same(shorter, expected[:2])


class RecordingPool(ThreadPoolExecutor):
    """A thread pool standing in for the default process pool: records how it was built."""

    built: ClassVar[list[int]] = []
    shut: ClassVar[list[bool]] = []

    def __init__(self, max_workers: int) -> None:
        RecordingPool.built.append(max_workers)
        super().__init__(max_workers)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        RecordingPool.shut.append(wait)
        super().shutdown(wait, cancel_futures=cancel_futures)


def test_the_default_pool_has_one_worker_per_core_and_is_shut_down(monkeypatch):
    assert available_cores() == len(os.sched_getaffinity(0))
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 2, 3, 5, 6})
    monkeypatch.setattr(sweep_module, "ProcessPoolExecutor", RecordingPool)
    RecordingPool.built, RecordingPool.shut = [], []
    map_seeded(one_draw, 8, (1,), progress=False)
    map_seeded(one_draw, 3, (1,), progress=False)  # never more workers than draws
    assert RecordingPool.built == [5, 3]
    assert RecordingPool.shut == [True, True]
    monkeypatch.delattr(os, "sched_getaffinity")
    monkeypatch.setattr(os, "cpu_count", lambda: 7)
    assert available_cores() == 7


def test_a_given_executor_is_left_running():
    with ThreadPoolExecutor(2) as pool:
        map_seeded(one_draw, 2, (1,), executor=pool, progress=False)
        assert pool.submit(lambda: 3).result() == 3


class RecordingBar:
    def __init__(self, total, desc, enabled, **kw):
        self.args, self.kw, self.updates, self.closed = (total, desc, enabled), kw, 0, False

    def update(self, k):
        self.updates += k

    def close(self):
        self.closed = True


def test_the_progress_bar_is_the_toolkits_one_bar_per_draw(monkeypatch):
    bars: list[RecordingBar] = []
    monkeypatch.setattr(
        sweep_module, "progress_bar", lambda *a, **k: bars.append(RecordingBar(*a, **k)) or bars[-1]
    )
    map_seeded(one_draw, 3, (1,), executor=SerialExecutor(), desc="servo")
    map_seeded(one_draw, 2, (1,), executor=SerialExecutor(), progress=False)
    assert [b.args for b in bars] == [(3, "servo", True), (2, "draws", False)]
    assert [(b.updates, b.closed) for b in bars] == [(3, True), (2, True)]


class FakeTerminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_the_bar_is_drawn_on_a_terminal_only(monkeypatch):
    for tty, progress in ((True, True), (True, False), (False, True)):
        stream = FakeTerminal() if tty else io.StringIO()
        monkeypatch.setattr(sys, "stderr", stream)
        map_seeded(one_draw, 3, (1,), executor=SerialExecutor(), progress=progress, desc="servo")
        text = stream.getvalue()
        assert ("servo" in text and "3/3" in text) == (tty and progress), (tty, progress, text)


def test_draws_stack_the_error_norms_of_their_histories(expected):
    draws = Draws(tuple(expected), BASE)
    by_hand = np.array(
        [[np.sqrt(np.sum(h.errors[k] ** 2)) for k in range(TRIALS)] for h in expected]
    )
    assert draws.error_norms.shape == (5, TRIALS)
    assert np.allclose(draws.error_norms, by_hand, rtol=1e-14, atol=0)
    assert np.allclose(draws.final_error_norms, by_hand[:, -1], rtol=1e-14, atol=0)
    assert np.allclose(draws.mean_error_norms, by_hand.sum(axis=0) / 5, rtol=1e-14, atol=0)
    ordered = np.sort(by_hand, axis=0)  # 5 draws: the 0, 1/4, 1/2, 1 quantiles are order stats
    assert np.allclose(draws.quantile([0, 0.25, 0.5, 1]), ordered[[0, 1, 2, 4]], rtol=1e-14)
    assert np.allclose(draws.quantile(0.5), ordered[2], rtol=1e-14)
    assert (
        draws[1] is expected[1] and draws[-1] is expected[-1] and draws[1:3] == tuple(expected[1:3])
    )
    assert list(draws) == expected
    for i in range(5):
        assert np.array_equal(draws.seed(i).generate_state(4), task_seed(BASE, i).generate_state(4))
    text = repr(draws)
    assert "5 draws of History" in text and f"base_seed={BASE}" in text
    assert f"{np.median(by_hand[:, -1]):.4g}" in text and "array" not in text


def test_draws_of_other_results_are_a_sequence_without_error_norms():
    draws = map_seeded(lambda i, seq: {"i": i}, 3, executor=SerialExecutor())
    assert [d["i"] for d in draws] == [0, 1, 2]
    assert repr(draws) == "Draws(3 draws of dict, base_seed=0)"
    with pytest.raises(ArgumentError, match=r"expected every draw to return a History.*dict"):
        draws.error_norms


def test_draws_of_different_lengths_say_which(expected):
    short = one_draw(0, task_seed(0, 0), 2)
    with pytest.raises(DimensionError, match=r"2 \(draw 1\), 4 \(draw 0\)"):
        Draws((expected[0], short)).error_norms


def test_a_failing_draw_is_named_and_the_draws_not_started_are_cancelled():
    class Held(Executor):
        def __init__(self):
            self.futures = []

        def submit(self, fn, /, *args, **kwargs):
            self.futures.append(Future())
            if len(self.futures) == 4:  # draw 2 fails; the others never start
                self.futures[2].set_exception(ZeroDivisionError("boom"))
            return self.futures[-1]

    pool = Held()
    with pytest.raises(ZeroDivisionError) as info:
        map_seeded(one_draw, 4, executor=pool, base_seed=3)
    assert "in draw 2 of map_seeded (seed task_seed(3, 2))" in info.value.__notes__
    assert [f.cancelled() for f in pool.futures] == [True, True, False, True]


class MapOnly:
    def map(self, fn, *iterables):
        return map(fn, *iterables)


@pytest.mark.parametrize(
    ("call", "error", "says"),
    [
        (lambda: map_seeded("one_draw", 2), ArgumentError, "fn: expected a callable"),
        (lambda: map_seeded(one_draw, -1), ParameterError, "n: expected a positive integer"),
        (lambda: map_seeded(one_draw, 0), ParameterError, "n: expected a positive integer"),
        (lambda: map_seeded(one_draw, 2.0), ArgumentError, "n: expected an integer"),
        (lambda: map_seeded(one_draw, True), ArgumentError, "n: expected an integer"),
        (lambda: map_seeded(one_draw, 2, base_seed=-1), ParameterError, "base_seed: expected"),
        (lambda: map_seeded(one_draw, 2, base_seed="x"), ArgumentError, "base_seed: expected"),
        (lambda: map_seeded(one_draw, 2, 1), ArgumentError, "args: expected a tuple"),
        (lambda: map_seeded(one_draw, 2, desc=3), ArgumentError, "desc: expected a string"),
        (lambda: map_seeded(one_draw, 2, executor=object()), ArgumentError, "executor: exp"),
        (lambda: map_seeded(one_draw, 2, executor=MapOnly()), ArgumentError, "with submit"),
        (lambda: task_seed(-1, 0), ParameterError, "base_seed: expected a non-negative"),
        (lambda: task_seed(0, 1.5), ArgumentError, "index: expected an integer"),
        (lambda: Draws([1], base_seed=-2), ParameterError, "base_seed"),
        (lambda: Draws("abc"), ArgumentError, "results: expected a tuple"),
        (lambda: Draws((1, 2))["0"], DimensionError, "expected an integer draw index"),
        (lambda: Draws((1, 2))[2], IndexError, r"expected -2 \.\.\. 1"),
        (lambda: Draws((1, 2)).seed(2), DimensionError, r"expected 0 \.\.\. 1"),
    ],
)
def test_bad_arguments_are_refused_with_a_typed_error(call, error, says):
    with pytest.raises(error, match=says):
        call()


@pytest.mark.parametrize("q", [1.5, -0.1, "median", [[0.5]]])
def test_quantiles_outside_zero_one_are_refused(q, expected):
    with pytest.raises(ParameterError, match="q: expected"):
        Draws(tuple(expected)).quantile(q)

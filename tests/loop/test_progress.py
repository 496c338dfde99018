"""Progress bars (stderr, terminal only, --quiet) and run_trials' callback."""

from __future__ import annotations

import io

import numpy as np
import pytest

from ilc_opt import GradientILC, LinearPlant, ParameterError, run_trials
from ilc_opt.progress import progress_bar, shows_progress

N = 30


class FakeTerminal(io.StringIO):
    """A text stream that says it is a terminal."""

    def isatty(self) -> bool:
        return True


@pytest.fixture
def setup(square_model, rng):
    plant = LinearPlant(square_model)
    return plant, GradientILC(square_model), rng.standard_normal((2, N))


def test_bar_drawn_only_on_a_terminal_and_only_when_asked():
    for stream, enabled, drawn in (
        (FakeTerminal(), True, True),
        (FakeTerminal(), False, False),
        (io.StringIO(), True, False),  # a log file or a pipe: nothing, no \r
    ):
        assert shows_progress(enabled, stream) is drawn
        with progress_bar(3, "work", enabled, file=stream) as bar:
            bar.update(3)
        assert ("work" in stream.getvalue()) is drawn
        assert ("\r" in stream.getvalue()) is drawn


def test_run_trials_writes_nothing_when_stderr_is_not_a_terminal(setup, capfd):
    """pytest captures stderr into a file: no terminal, so no bar, even when asked."""
    plant, law, ref = setup
    run_trials(plant, law, ref, 4, progress=True)
    captured = capfd.readouterr()
    assert captured.err == "" and captured.out == ""


def test_run_trials_draws_on_a_terminal(setup, monkeypatch):
    plant, law, ref = setup
    term = FakeTerminal()
    monkeypatch.setattr("sys.stderr", term)
    run_trials(plant, law, ref, 4, progress=True)
    assert "gradient" in term.getvalue() and "/4" in term.getvalue()
    quiet = FakeTerminal()
    monkeypatch.setattr("sys.stderr", quiet)
    run_trials(plant, law, ref, 4)  # progress=False is the default
    assert quiet.getvalue() == ""


def test_callback_sees_each_trial_and_stops_the_run(setup):
    plant, law, ref = setup
    seen = []

    def stop_at_3(trial, history):
        seen.append((trial, history.trials, history.error_norms[-1]))
        return trial == 3

    hist = run_trials(plant, law, ref, 10, callback=stop_at_3)
    assert [s[:2] for s in seen] == [(1, 1), (2, 2), (3, 3)]
    assert hist.trials == 3 and "callback" in hist.metadata["stopped"]
    full = run_trials(plant, law, ref, 3)  # the same three trials without a callback
    np.testing.assert_array_equal(hist.outputs, full.outputs)
    np.testing.assert_allclose([s[2] for s in seen], full.error_norms, rtol=1e-15)


def test_callback_answers_other_than_true_do_not_stop(setup):
    plant, law, ref = setup
    for answer in (None, False, 1, "yes", np.False_):
        hist = run_trials(plant, law, ref, 3, callback=lambda k, h, a=answer: a)
        assert hist.trials == 3 and "stopped" not in hist.metadata
    assert run_trials(plant, law, ref, 5, callback=lambda k, h: np.True_).trials == 1


def test_callback_must_be_callable(setup):
    plant, law, ref = setup
    with pytest.raises(ParameterError, match="callback"):
        run_trials(plant, law, ref, 3, callback=42)


@pytest.mark.parametrize("command", ["paper", "compare", "robustness", "relinearize"])
def test_long_commands_take_quiet(command):
    import argparse
    from importlib.metadata import entry_points

    from ilc_opt.cli import GROUP

    (ep,) = [e for e in entry_points(group=GROUP) if e.name == command]
    parser = argparse.ArgumentParser()
    ep.load().add_arguments(parser)
    assert parser.parse_args(["--quiet"]).quiet is True
    assert parser.parse_args([]).quiet is False

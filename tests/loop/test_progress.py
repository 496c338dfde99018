"""Progress bars (stderr, terminal only, --quiet) and run_trials' callback."""

from __future__ import annotations

import io
import os
import sys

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


def test_the_bar_shows_the_last_trials_error_norm(setup, monkeypatch):
    plant, law, ref = setup
    term = FakeTerminal()
    monkeypatch.setattr("sys.stderr", term)
    hist = run_trials(plant, law, ref, 4, progress=True)
    frames = term.getvalue().split("\r")
    last = [f for f in frames if "4/4" in f][-1]  # the frame drawn after the last trial
    assert f"‖e‖ {hist.error_norms[-1]:.4g}" in last
    for k in (1, 2, 3):  # each trial's frame shows that trial's norm
        frame = next(f for f in frames if f"{k}/4" in f)
        assert f"‖e‖ {hist.error_norms[k - 1]:.4g}" in frame


def test_kind_of_bar_in_each_place(monkeypatch):
    """A notebook kernel gets a widget (text without ipywidgets), a terminal text, a pipe none."""
    import importlib.util

    import ilc_opt.progress as progress

    real_find_spec = importlib.util.find_spec

    installed = {"ipywidgets": False}

    def find_spec(name, *args):  # ipywidgets installed or not, as the case says
        if name == "ipywidgets":
            return object() if installed[name] else None
        return real_find_spec(name, *args)

    monkeypatch.setattr(importlib.util, "find_spec", find_spec)
    assert not progress.in_notebook()  # pytest is no kernel
    assert progress.bar_kind(True, FakeTerminal()) == "text"
    assert progress.bar_kind(True, io.StringIO()) is None
    monkeypatch.setattr(progress, "in_notebook", lambda: True)
    for have_widgets, kind in ((True, "widget"), (False, "text")):
        installed["ipywidgets"] = have_widgets
        assert progress.bar_kind(True, io.StringIO()) == kind  # the kernel's stderr: no tty
        assert progress.bar_kind(False, io.StringIO()) is None


def test_a_notebook_without_widgets_gets_a_text_bar_in_the_cell(setup, monkeypatch):
    import importlib.util

    import ilc_opt.progress as progress

    if importlib.util.find_spec("ipywidgets") is not None:
        pytest.skip("ipywidgets installed: the notebook gets a widget (next test)")
    monkeypatch.setattr(progress, "in_notebook", lambda: True)
    cell = io.StringIO()  # a kernel's stderr is no terminal
    monkeypatch.setattr("sys.stderr", cell)
    plant, law, ref = setup
    hist = run_trials(plant, law, ref, 3, progress=True)
    assert "gradient" in cell.getvalue() and f"‖e‖ {hist.error_norms[-1]:.4g}" in cell.getvalue()


def test_a_notebook_with_widgets_gets_a_widget(monkeypatch):
    pytest.importorskip("ipywidgets")
    from tqdm.notebook import tqdm as widget

    import ilc_opt.progress as progress

    monkeypatch.setattr(progress, "in_notebook", lambda: True)
    bar = progress_bar(3, "work", True, file=io.StringIO())
    try:
        assert isinstance(bar, widget) and not bar.disable
    finally:
        bar.close()


def test_in_notebook_reads_the_kernels_shell(monkeypatch):
    """The detection itself: ipykernel's shell loaded and IPython's shell a ZMQ one."""
    import types

    import ilc_opt.progress as progress

    class ZMQInteractiveShell:
        pass

    fake_ipython = types.SimpleNamespace(get_ipython=lambda: ZMQInteractiveShell())
    monkeypatch.setitem(sys.modules, "ipykernel.zmqshell", types.ModuleType("ipykernel.zmqshell"))
    monkeypatch.setitem(sys.modules, "IPython", fake_ipython)
    for key in [k for k in os.environ if k == "QT_API" or k.startswith("SPYDER")]:
        monkeypatch.delenv(key)
    assert progress.in_notebook()
    monkeypatch.setenv("QT_API", "pyqt5")  # a Qt console draws no widgets
    assert not progress.in_notebook()
    monkeypatch.delenv("QT_API")
    fake_ipython.get_ipython = lambda: None  # ipykernel imported, but no shell running
    assert not progress.in_notebook()

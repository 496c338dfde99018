"""run_trials keeps the trials it ran through every fault: plant, law, Ctrl-C, save."""

from __future__ import annotations

import numpy as np
import pytest

import ilc_opt as ilc

N, TRIALS = 12, 5


class Fault(Exception):
    """A foreign error, no ILCError: what a rig driver or a user's law may raise."""


class FailingPlant(ilc.LinearPlant):
    """A LinearPlant that raises ``error`` on its trial number ``bad`` (1-based)."""

    def __init__(self, model, bad: int, error: BaseException) -> None:
        super().__init__(model)
        self.bad, self.error, self.count = bad, error, 0

    def run(self, u):
        self.count += 1
        if self.count == self.bad:
            raise self.error
        return super().run(u)


@pytest.fixture
def model(make_model):
    return make_model(3, 1, 1)


@pytest.fixture
def reference(rng):
    return rng.standard_normal((1, N))


def clean_run(model, reference, trials):
    return ilc.run_trials(ilc.LinearPlant(model), ilc.GradientILC(model), reference, trials)


@pytest.mark.parametrize("bad", range(1, TRIALS + 1))
@pytest.mark.parametrize("error", [Fault("e-stop"), KeyboardInterrupt(), ilc.SolverError("rig")])
def test_a_plant_raising_in_any_trial_leaves_the_trials_before_it(
    model, reference, tmp_path, bad, error
):
    path = tmp_path / "run.npz"
    plant = FailingPlant(model, bad, error)
    with pytest.raises(type(error)) as caught:
        ilc.run_trials(plant, ilc.GradientILC(model), reference, TRIALS, save_to=path)
    history = caught.value.history
    assert history.trials == bad - 1
    assert caught.value.trial == bad - 1
    if bad > 1:  # the same trials as an uninterrupted run, and the file holds them
        clean = clean_run(model, reference, bad - 1)
        np.testing.assert_array_equal(history.inputs, clean.inputs)
        np.testing.assert_array_equal(history.outputs, clean.outputs)
        np.testing.assert_array_equal(ilc.History.load(path).inputs, clean.inputs)
    else:
        assert not path.exists()  # nothing ran: no file replaced by an empty one
    if not isinstance(error, ilc.ILCError):
        assert any("error.history" in note for note in caught.value.__notes__)


def test_a_foreign_error_of_the_law_carries_the_history(model, reference, tmp_path):
    law = ilc.GradientILC(model)
    calls = []

    def update(u, e, **kw):
        calls.append(1)
        if len(calls) == 2:
            raise ZeroDivisionError("the law divided by zero")
        return ilc.GradientILC.update(law, u, e, **kw)

    law.update = update
    path = tmp_path / "run.npz"
    with pytest.raises(ZeroDivisionError) as caught:
        ilc.run_trials(ilc.LinearPlant(model), law, reference, TRIALS, save_to=path)
    assert caught.value.history.trials == 2 and caught.value.trial == 2
    assert ilc.History.load(path).trials == 2


def test_a_failing_save_is_a_typed_error_holding_the_history(model, reference, tmp_path):
    with pytest.raises(ilc.SaveError, match="could not save") as caught:
        ilc.run_trials(
            ilc.LinearPlant(model), ilc.GradientILC(model), reference, TRIALS, save_to=tmp_path
        )
    assert isinstance(caught.value, OSError)
    clean = clean_run(model, reference, TRIALS)
    np.testing.assert_array_equal(caught.value.history.outputs, clean.outputs)
    assert caught.value.trial == TRIALS


def test_a_failing_save_after_a_fault_keeps_the_fault_and_says_so(model, reference, tmp_path):
    plant = FailingPlant(model, 3, Fault("e-stop"))
    with pytest.raises(Fault) as caught:
        ilc.run_trials(plant, ilc.GradientILC(model), reference, TRIALS, save_to=tmp_path)
    assert caught.value.history.trials == 2
    assert any("could not save" in note for note in caught.value.__notes__)


def test_a_callback_raising_keeps_the_trials(model, reference):
    def callback(trial, history):
        if trial == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt) as caught:
        ilc.run_trials(
            ilc.LinearPlant(model), ilc.GradientILC(model), reference, TRIALS, callback=callback
        )
    assert caught.value.history.trials == 3


def test_a_guard_that_is_no_guard_is_a_parameter_error(model, reference):
    """Measured on main: AttributeError from inside the loop."""
    with pytest.raises(ilc.ParameterError, match="guard: expected a DivergenceGuard"):
        ilc.run_trials(ilc.LinearPlant(model), ilc.GradientILC(model), reference, 2, guard="x")

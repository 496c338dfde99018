"""``ilc_opt.testing.check_law``: passes a correct user law, names the check a broken one fails."""

from __future__ import annotations

import numpy as np
import pytest

import ilc_opt as ilc
from ilc_opt.laws import Law, UpdateResult
from ilc_opt.testing import CHECKS, check_law, example_model


class Proportional(Law):
    """``u⁺ = u + gain e``: a correct user law (square model, so ``e`` has ``u``'s shape)."""

    name = "proportional"

    def __init__(self, model, gain=0.5):
        self.model, self.gain = model, gain

    def _update(self, u, e, y, signals):
        return UpdateResult(u=u + self.gain * e)


class Mutating(Proportional):
    """Learns in place: ``u += gain e`` changes the caller's array."""

    name = "mutating"

    def update(self, u, e, y=None, signals=None, *, probes=None):
        u = np.asarray(u)
        result = super().update(u, e, y, signals)
        u += self.gain * np.asarray(e)
        return result


class WrongShape(Proportional):
    """Returns the transpose of the next input."""

    name = "wrong_shape"

    def _update(self, u, e, y, signals):
        return UpdateResult(u=(u + self.gain * e).T)


class OnlyTheProtocol:
    """A law of the protocol alone: a name and an update."""

    name = "plain"

    def update(self, u, e, y=None, signals=None):
        return UpdateResult(u=np.asarray(u) + 0.5 * np.asarray(e))


def test_a_correct_user_law_passes_every_check_as_class_instance_or_factory():
    everything = {name: "passed" for name in CHECKS}
    assert check_law(Proportional) == everything
    assert check_law(Proportional, hyper={"gain": 0.2}) == everything
    assert check_law(Proportional, hyper=lambda model: {"gain": 0.1 * model.dt}) == everything
    law = Proportional(example_model(), gain=0.3)
    assert check_law(law) == everything
    assert law.gain == 0.3  # the instance is copied, never changed
    assert check_law(lambda: Proportional(example_model())) == everything


def test_a_law_that_changes_its_input_fails_the_check_no_mutation():
    with pytest.raises(
        ilc.LawCheckError, match=r"'no_mutation'.*mutating.*u: the update changed"
    ) as info:
        check_law(Mutating)
    assert info.value.check == "no_mutation"
    assert isinstance(info.value, ilc.ILCError) and not isinstance(info.value, AssertionError)


def test_a_law_that_returns_a_wrong_shape_fails_the_check_result():
    with pytest.raises(
        ilc.LawCheckError, match=r"'result'.*expected shape \(2, 60\).*\(60, 2\)"
    ) as info:
        check_law(WrongShape)
    assert info.value.check == "result"


def test_a_law_that_raises_or_cannot_be_built_fails_naming_the_check():
    class Crashing(Proportional):
        def _update(self, u, e, y, signals):
            raise KeyError("gain")

    with pytest.raises(ilc.LawCheckError, match=r"'result'.*KeyError") as info:
        check_law(Crashing)
    assert info.value.check == "result" and isinstance(info.value.__cause__, KeyError)
    with pytest.raises(ilc.LawCheckError, match="'build'") as info:
        check_law(Proportional, hyper={"gain": 1.0, "speed": 2.0})
    assert info.value.check == "build"


def test_a_law_that_ignores_the_shapes_fails_the_check_wrong_shape():
    with pytest.raises(ilc.LawCheckError, match=r"'wrong_shape'.*expected DimensionError"):
        check_law(OnlyTheProtocol())


def test_a_law_moving_a_perfect_input_fails_zero_error_unless_skipped():
    class Drifting(Proportional):
        def _update(self, u, e, y, signals):
            return UpdateResult(u=0.9 * u + self.gain * e)

    with pytest.raises(ilc.LawCheckError, match=r"'zero_error'.*moved the input by up to 0.03"):
        check_law(Drifting)
    assert check_law(Drifting, skip=["zero_error"])["zero_error"] == "skipped: asked to"


def test_checks_run_on_the_model_given_and_a_law_reading_y_skips_ignoring_it():
    class ReadsY(Proportional):
        needs_y = True

    model = ilc.LinearModel([[0.5]], [[1.0]], [[1.0]], dt=0.05)
    outcome = check_law(ReadsY, model=model, checks=["result", "ignores_y_and_signals"])
    assert outcome["result"] == "passed"
    assert outcome["ignores_y_and_signals"].startswith("skipped: the law reads y")


def test_a_wrong_call_of_check_law_is_refused():
    with pytest.raises(ilc.ParameterError, match=r"checks.*'speed'"):
        check_law(Proportional, checks=["speed"])
    with pytest.raises(ilc.ArgumentError, match="hyper"):
        check_law(Proportional(example_model()), hyper={"gain": 1.0})
    with pytest.raises(ilc.ArgumentError, match="law"):
        check_law(42)

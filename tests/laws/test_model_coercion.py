"""Every model-based law takes a python-control system as its model, coerced once by ``Law``.

The independent computation: the same law built on
``LinearModel.from_statespace`` of the system gives the same next input.
"""

from __future__ import annotations

import numpy as np
import pytest

import ilc_opt as io
from ilc_opt.laws import LAWS, Law
from ilc_opt.laws.base import constructor_parameters
from ilc_opt.laws.registry import example_hyper

control = pytest.importorskip("control")

DT = 0.1
N = 40
#: A discrete SISO transfer function: a second-order plant under ZOH.
TF = control.c2d(control.tf([2.0], [1.0, 0.6, 4.0]), DT)
SS = control.ss(TF)
MODEL_BASED = [name for name, cls in LAWS.items() if "model" in constructor_parameters(cls)]


def _trial():
    t = np.linspace(0.0, 1.0, N)
    return np.full((1, N), 0.2), np.sin(2 * np.pi * t)[None], 0.1 * np.cos(t)[None]


def test_the_failing_cases_of_the_issue():
    assert isinstance(io.NormOptimalILC(TF, 1.0, 1e-6).model, io.LinearModel)
    law = io.ConstrainedNormOptimalILC(TF, 1.0, 1e-6, bounds=io.Bounds(u_max=1.0))
    assert isinstance(law.model, io.LinearModel)


@pytest.mark.parametrize("system", ["tf", "ss"])
@pytest.mark.parametrize("name", MODEL_BASED)
def test_a_law_on_a_python_control_system_is_the_law_on_its_linear_model(name, system):
    sys_ = TF if system == "tf" else SS
    model = io.LinearModel.from_statespace(sys_)
    hyper = example_hyper(name, model)
    on_system = LAWS[name](sys_, **hyper)
    assert type(on_system.model) is io.LinearModel
    np.testing.assert_array_equal(on_system.model.A, model.A)
    u, e, y = _trial()
    signals = {"s": u.copy()}
    got = on_system.update(u, e, y=y, signals=signals).u
    want = LAWS[name](model, **hyper).update(u, e, y=y, signals=signals).u
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_a_continuous_system_or_a_non_model_is_refused_naming_the_law():
    with pytest.raises(io.ModelError, match="NormOptimalILC"):
        io.NormOptimalILC(control.tf([1.0], [1.0, 1.0]), 1.0, 1e-6)
    with pytest.raises(io.ModelError, match=r"GradientILC.*LinearModel.*str"):
        io.GradientILC("plant")
    with pytest.raises(io.ParameterError, match=r"NormOptimalILC.*None"):
        io.NormOptimalILC(None, 1.0, 1e-6)


def test_a_users_law_taking_a_model_gets_it_coerced_too():
    class Mine(Law):
        name = "mine"

        def __init__(self, model, gain=0.5):
            self.model, self.gain = model, gain

        def _update(self, u, e, y, signals):
            return io.UpdateResult(u=u + self.gain * e)

    law = Mine(TF)
    assert type(law.model) is io.LinearModel and law.model.n_inputs == 1
    assert Mine(law.model).model is law.model  # a LinearModel is kept as it is
    assert list(constructor_parameters(Mine)) == ["model", "gain"]

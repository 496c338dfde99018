"""The Plant base: its defaults, the one trial check, ``as_plant``, wrappers passing traits on."""

from __future__ import annotations

import numpy as np
import pytest

import ilc_opt as ilc
from ilc_opt.plants.base import PLANT_TRAITS

N = 30


@pytest.fixture
def signal_plant(make_model):
    """A 2x2 linear plant logging ``s``, a relative-degree-0 signal of its input."""
    model = make_model(n=4, m=2, p=2)
    s_model = make_model(n=3, m=2, p=1, relative_degree=0)
    return ilc.LinearPlant(model, x0=np.arange(4.0), signal_models={"s": s_model})


@pytest.fixture
def simulated(hb_model, hb_pid):
    """The Hummingbird bench at hover, as a simulated plant."""
    return ilc.SimulatedPlant(hb_model, hb_pid, np.zeros((hb_model.n_outputs, N)), jit=False)


def constrained_on(signal, plant):
    """A constrained law on ``plant``'s model bounding ``signal`` (modelled as ``s``)."""
    s_model = plant.signal_models["s"][0]
    bounds = ilc.Bounds(
        signal_bounds=(ilc.SignalConstraint(signal, s_model, lower=-1.0, upper=1.0),)
    )
    return ilc.ConstrainedNormOptimalILC(plant.model, 1.0, 0.1, bounds=bounds)


# -- wrappers pass every trait on ----------------------------------------------------------
def test_a_perturbed_linear_plant_reports_the_wrapped_plants_signals(signal_plant):
    perturbed = ilc.PerturbedPlant(signal_plant, noise_std=0.1, seed=3)
    assert perturbed.signal_names[:1] == signal_plant.signal_names == ("s",)
    logged = perturbed.run(np.zeros((2, N))).signals
    assert set(perturbed.signal_names) == set(logged) == {"s", "y_true", "x0"}
    # the consequence: a constraint on a signal neither logs is refused before any trial
    with pytest.raises(ilc.DimensionError, match=r"'missing'.*logs only"):
        ilc.run_trials(perturbed, constrained_on("missing", signal_plant), np.zeros((2, N)), 2)
    ilc.run_trials(perturbed, constrained_on("s", signal_plant), np.zeros((2, N)), 2)


def test_a_perturbed_plant_passes_on_every_trait_of_the_one_it_wraps(signal_plant, simulated):
    for base in (signal_plant, simulated):
        perturbed = ilc.PerturbedPlant(base)
        for trait in ("n_inputs", "n_outputs", *PLANT_TRAITS):
            if trait in ("signal_names", "can_linearise"):
                continue  # the two it adds signals to, and the linearisation it refuses
            assert getattr(perturbed, trait) == getattr(base, trait), trait
        assert perturbed.signal_names == (*base.signal_names, "y_true", "x0")
        assert not perturbed.can_linearise
    assert simulated.can_linearise
    at_hover = ilc.PerturbedPlant(simulated).linear_model("u_total")
    np.testing.assert_array_equal(at_hover.D, simulated.linear_model("u_total").D)


def test_the_perturbed_initial_state_is_logged_as_a_signal_of_n_samples(signal_plant):
    mean, std = np.arange(4.0), np.array([0.1, 0.2, 0.3, 0.4])
    perturbed = ilc.PerturbedPlant(signal_plant, x0_mean=mean, x0_std=std, seed=7)
    u = np.ones((2, N))
    first, second = perturbed.run(u).signals, perturbed.run(u).signals
    draws = np.random.default_rng(7)  # per trial: the initial state, then the noise
    drawn = [mean + std * draws.standard_normal(4), draws.standard_normal((2, N))][0]
    drawn2 = mean + std * draws.standard_normal(4)
    assert first["x0"].shape == (4, N)
    np.testing.assert_array_equal(first["x0"], np.repeat(drawn[:, None], N, axis=1))
    np.testing.assert_array_equal(second["x0"][:, -1], drawn2)
    # and the trial starts from it: y = G u + free response of the drawn x0
    op = ilc.LiftedOperator(signal_plant.model, N)
    free = op.matvec(u) + op.free_response(drawn2)
    np.testing.assert_allclose(second["y_true"], free, rtol=1e-12, atol=1e-12)


def test_every_plant_logs_what_its_signal_names_say_each_of_n_samples(signal_plant, simulated):
    for plant in (signal_plant, simulated, ilc.PerturbedPlant(simulated)):
        logged = plant.run(np.zeros((plant.n_inputs, N))).signals
        assert tuple(logged) == plant.signal_names
        for name, value in logged.items():
            assert value.ndim == 2 and value.shape[1] == N, name


# -- the base's defaults and its trial check -----------------------------------------------
class Echo(ilc.Plant):
    """``y = scale * u``: the smallest plant."""

    n_inputs = n_outputs = 2

    def __init__(self, scale=1.0, samples=None):
        self.scale, self.samples = scale, samples

    def run(self, u):
        u = np.asarray(u, dtype=float)
        return ilc.TrialData(y=self.scale * u[:, : self.samples])


def test_the_defaults_live_on_the_base():
    plant = Echo()
    defaults = {
        "relative_degree": 1,
        "dt": None,
        "input_names": (),
        "output_names": (),
        "signal_names": None,
        "supports_probes": True,
        "time_varying": False,
        "can_linearise": False,
    }
    assert {k: getattr(plant, k) for k in PLANT_TRAITS} == defaults
    assert plant.linear_model() is None
    with pytest.raises(ilc.ModelError, match=r"Echo.*linear_model_along"):
        plant.linear_model_along({})
    with pytest.raises(TypeError, match="abstract"):
        ilc.Plant()


def test_trial_checks_the_input_and_the_outputs():
    u = np.arange(2.0 * N).reshape(2, N)
    data = Echo(scale=2).trial(u, N)
    np.testing.assert_array_equal(data.y, 2 * u)
    assert data.y.dtype == float
    with pytest.raises(ilc.DimensionError, match=r"trial 4 input.*\(2, 30\)"):
        Echo().trial(np.zeros((3, N)), N, what="trial 4")
    with pytest.raises(ilc.DimensionError, match=r"probe.*\(2, 30\)"):
        Echo().trial(np.zeros((2, N + 1)), N, what="probe")
    with pytest.raises(
        ilc.DimensionError, match=r"trial: expected plant outputs of shape \(2, 30\)"
    ):
        Echo(samples=N - 1).trial(u)
    with pytest.raises(ilc.NonFiniteError, match=r"trial 2 outputs.*stopping"):
        Echo(scale=np.nan).trial(u, what="trial 2")


# -- as_plant ------------------------------------------------------------------------------
class Duck:
    """A user's plant that is no Plant: run, sizes, a name of its own and one trait."""

    n_inputs = n_outputs = 2
    dt = 0.05
    rig = "bench 3"

    def run(self, u):
        return ilc.TrialData(y=np.asarray(u, dtype=float) + 1.0)


def test_as_plant_adapts_a_users_object_with_the_base_defaults():
    duck = Duck()
    plant = ilc.as_plant(duck)
    assert isinstance(plant, ilc.Plant)
    assert (plant.n_inputs, plant.n_outputs, plant.dt, plant.rig) == (2, 2, 0.05, "bench 3")
    assert (plant.relative_degree, plant.signal_names, plant.can_linearise) == (1, None, False)
    np.testing.assert_array_equal(plant.trial(np.zeros((2, N))).y, np.ones((2, N)))
    assert ilc.as_plant(plant) is plant
    model = ilc.LinearModel(np.zeros((2, 2)), np.eye(2), np.eye(2), dt=0.05)
    real = ilc.LinearPlant(model)
    assert ilc.as_plant(real) is real
    hist = ilc.run_trials(duck, ilc.GradientILC(model), np.ones((2, N)), 2)
    assert (hist.dt, hist.relative_degree) == (0.05, 1)


def test_as_plant_reads_the_linearisation_of_a_users_object(make_model):
    model = make_model(n=3, m=2, p=2)

    class Linearising(Duck):
        def linear_model_along(self, signals):
            return model

    plant = ilc.as_plant(Linearising())
    assert plant.can_linearise and plant.linear_model() is None
    assert plant.linear_model_along({}) is model


@pytest.mark.parametrize(
    ("obj", "lacks"),
    [
        (None, "run"),
        (object(), "run.*n_inputs.*n_outputs"),
        (type("NoRun", (), {"n_inputs": 1, "n_outputs": 1})(), r"lacks run\(u\)$"),
        (type("NoSizes", (), {"run": lambda self, u: u})(), "lacks n_inputs and n_outputs"),
    ],
)
def test_as_plant_refuses_what_is_no_plant_naming_what_it_lacks(obj, lacks):
    with pytest.raises(ilc.ParameterError, match=lacks):
        ilc.as_plant(obj)


def test_as_plant_refuses_sizes_that_are_no_positive_integers():
    bad = type("Bad", (Duck,), {"n_outputs": 0})()
    with pytest.raises(ilc.ParameterError, match=r"plant\.n_outputs"):
        ilc.as_plant(bad)

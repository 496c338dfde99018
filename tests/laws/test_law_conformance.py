"""Every law of the registry and every wrapper against the same contract.

In the manner of scikit-learn's ``parametrize_with_checks``: each check of
:func:`ilc_opt.testing.check_law` runs on each law, so a law added to
:data:`ilc_opt.laws.LAWS` is checked without a new test (built with the
example hyper-parameters its registry entry holds,
:func:`~ilc_opt.laws.registry.example_hyper`). What the checks hold the laws
to is independent of the laws' code (see :mod:`ilc_opt.testing`); this file
adds what only the registry and the wrappers can be asked: names, traits,
hooks passed on, and every model-based law run on python-control systems.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from conftest import random_stable_model

import ilc_opt as ilc
from ilc_opt.laws import LAWS, Law, LawWrapper, as_law, make_law
from ilc_opt.laws.base import constructor_parameters
from ilc_opt.laws.registry import example_hyper
from ilc_opt.testing import CHECKS, check_law

N = 60
MODEL = random_stable_model(np.random.default_rng(11), n=3, m=2, p=2)
M, P = MODEL.n_inputs, MODEL.n_outputs
#: The constrained law's example: input, output and signal bounds, ``s = u`` within ±5.
CONSTRAINED = example_hyper("constrained_norm_optimal", MODEL)
#: s = u, logged with each input sample (relative degree 0).
IDENT = CONSTRAINED["bounds"].signal_bounds[0].model

#: A linear plant of the model (the probe experiments of the model-free law run on it).
LINEAR = ilc.LinearPlant(MODEL)


class Plant(ilc.Plant):
    """Linearises along any trial to the model itself (and ``s`` to ``IDENT``)."""

    n_inputs, n_outputs, can_linearise = M, P, True

    def run(self, u):  # pragma: no cover - the relinearising laws only linearise it
        return LINEAR.run(u)

    def linear_model(self, output="y"):
        return MODEL if output == "y" else IDENT

    def linear_model_along(self, signals, output="y"):
        return self.linear_model(output)


def _law(name):
    return make_law(name, MODEL, **example_hyper(name, MODEL))


WRAPPERS = {
    "q_filtered(norm_optimal)": lambda: ilc.QFiltered(_law("norm_optimal"), cutoff=2.0, dt=0.1),
    "q_filtered(constrained)": lambda: ilc.QFiltered(
        _law("constrained_norm_optimal"), cutoff=2.0, dt=0.1
    ),
    "relinearized(constrained)": lambda: ilc.RelinearizedLaw(
        Plant(), "constrained_norm_optimal", **CONSTRAINED
    ),
    "relinearized(factory)": lambda: ilc.RelinearizedLaw(
        Plant(), lambda model: ilc.NormOptimalILC(model, 1.0, 0.1)
    ),
    "decaying(norm_optimal)": lambda: ilc.DecayingGain(_law("norm_optimal"), "2/(k+1)"),
    "decaying(constrained)": lambda: ilc.DecayingGain(_law("constrained_norm_optimal"), "1/k"),
}
#: Laws of the registry built a second way: what a trait per instance changes.
VARIANTS = {
    "custom(ctx, y and signals)": lambda: ilc.CustomCostILC(
        MODEL,
        lambda ctx: ca.sumsqr(ctx.e_next) + 0.1 * ca.sumsqr(ctx.du),
        lambda ctx: [ctx.y_next <= 50.0, ca.Opti.bounded(-5.0, ctx.signals["s"], 5.0)],
        signal_models={"s": IDENT},
    ),
}
#: A registry law is checked as its class (built per check with its example
#: hyper-parameters); a variant or a wrapper by a factory.
CASES = {**LAWS, **VARIANTS, **WRAPPERS}
#: What the repr of a variant or a wrapper must show (a registry law's: its hyper-parameters).
SHOWN = {
    "custom(ctx, y and signals)": {"cost": None, "constraints": None, "signal_models": None},
    "q_filtered(norm_optimal)": {"cutoff": 2.0, "Q": 1.0},
    "q_filtered(constrained)": {"cutoff": 2.0, "bounds": None},
    "decaying(norm_optimal)": {"schedule": None, "Q": 1.0},
    "decaying(constrained)": {"schedule": None, "bounds": None},
    "relinearized(constrained)": {"law": None, "Q": 1.0, "bounds": None},
    "relinearized(factory)": {"law": None},
}
MODEL_BASED = [name for name, cls in LAWS.items() if "model" in constructor_parameters(cls)]


def checked(case, check, model=MODEL):
    """``check_law`` of one case and one check; a check that does not apply is skipped, with why."""
    outcome = check_law(CASES[case], model=model, checks=[check])[check]
    if outcome != "passed":
        pytest.skip(outcome)


@pytest.mark.parametrize("check", CHECKS)
@pytest.mark.parametrize("case", list(CASES))
def test_every_law_passes_every_check(case, check):
    checked(case, check)


@pytest.mark.parametrize("case", list(SHOWN))
def test_repr_of_a_variant_or_wrapper_shows_what_it_was_built_with(case):
    text = repr(CASES[case]())
    for key in SHOWN[case]:
        assert f"{key}=" in text, (key, text)


@pytest.mark.parametrize("system", ["transfer_function", "state_space"])
@pytest.mark.parametrize("name", MODEL_BASED)
def test_every_model_based_law_passes_the_checks_on_a_python_control_system(name, system):
    control = pytest.importorskip("control")
    if system == "transfer_function":  # SISO: python-control turns a MIMO TF into a SS with slycot
        sys_ = control.c2d(control.tf([2.0], [1.0, 0.6, 4.0]), 0.1)
    else:
        sys_ = control.ss(MODEL.A, MODEL.B, MODEL.C, MODEL.D, MODEL.dt)
    # it builds on the system (its model a LinearModel: "traits") and updates in its shapes
    outcomes = check_law(LAWS[name], model=sys_, checks=("traits", "result", "wrong_shape"))
    assert set(outcomes.values()) == {"passed"}


def signals_of(name):
    u = np.tile([[0.3], [-0.2]], (1, N))
    rng = np.random.default_rng(3)
    e = 0.1 * rng.standard_normal((P, N))
    y = 0.05 * rng.standard_normal((P, N))
    return u, e, y, {"s": u.copy()}


def test_every_law_has_its_key_as_name_and_the_names_are_unique():
    laws = [_law(name) for name in LAWS]
    assert [law.name for law in laws] == list(LAWS)
    wrapped = [CASES[w]() for w in WRAPPERS]
    names = [law.name for law in laws] + [w.name for w in wrapped[:1]] + [wrapped[2].name]
    assert len(set(names)) == len(names)
    assert all(isinstance(law, Law) for law in laws + wrapped)


@pytest.mark.parametrize("case", list(WRAPPERS))
def test_wrappers_pass_on_model_hooks_and_traits(case):
    law = CASES[case]()
    assert isinstance(law, LawWrapper)
    inner = law._inner
    assert law.model is inner.model is not None
    # a decaying gain counts its updates: warm-started whatever it wraps
    assert law.warm_started == (inner.warm_started or isinstance(law, ilc.DecayingGain))
    bounded = isinstance(inner, ilc.ConstrainedNormOptimalILC)
    u0 = np.full((M, N), 20.0)  # outside u_max = 10
    if bounded:
        with pytest.raises(ilc.InfeasibleError, match="u0"):
            law.check_initial(u0)
        with pytest.raises(ilc.DimensionError, match="s"):
            law.check_plant(type("NoS", (), {"signal_names": ("u_total",)})())
    else:
        law.check_initial(u0)  # an unbounded law accepts any first input


def test_run_trials_calls_check_initial_through_a_wrapper_before_any_trial():
    runs = []

    class Counting(ilc.LinearPlant):
        signal_names = ("s",)

        def run(self, u):
            runs.append(1)
            return super().run(u)

    law = WRAPPERS["q_filtered(constrained)"]()
    with pytest.raises(ilc.InfeasibleError, match="u0"):
        ilc.run_trials(Counting(MODEL), law, np.ones((P, N)), 2, u0=np.full((M, N), 20.0))
    assert runs == []


def test_a_law_of_the_protocol_alone_keeps_working_with_its_own_hooks():
    seen = []

    class Mine:
        name = "mine"

        def update(self, u, e, y=None, signals=None):
            return ilc.UpdateResult(u=np.asarray(u) + 0.5 * np.asarray(e))

        def check_initial(self, u0):
            seen.append(np.array(u0))

    plant = ilc.LinearPlant(MODEL)
    ref = np.ones((P, N))
    hist = ilc.run_trials(plant, Mine(), ref, 3)
    assert hist.law == "mine" and hist.trials == 3 and len(seen) == 1
    np.testing.assert_array_equal(hist.inputs[1], 0.5 * (ref - hist.outputs[0]))
    adapted = as_law(Mine())
    assert isinstance(adapted, Law) and adapted.model is None and not adapted.warm_started
    with pytest.raises(ilc.ArgumentError, match="update"):
        as_law(object())


def test_law_update_refuses_a_next_input_that_is_not_finite():
    class Broken(Law):
        name = "broken"
        model = MODEL

        def _update(self, u, e, y, signals):
            return ilc.UpdateResult(u=u * np.inf)

    u, e, _, _ = signals_of("broken")
    with pytest.raises(ilc.NonFiniteError, match="broken"):
        Broken().update(u, e)
    with pytest.raises(ilc.ArgumentError, match="signals"):
        Broken().update(u, e, signals=[("s", u)])


def test_traits_replace_the_name_tables():
    warm = {name for name, cls in LAWS.items() if cls.warm_started}
    assert warm == {
        "constrained_norm_optimal",
        "projected_gradient",
        "custom",
        "model_free_gradient",
    }
    assert {name for name, cls in LAWS.items() if cls.needs_probes} == {"model_free_gradient"}
    assert {name for name, cls in LAWS.items() if cls.callable_keys} == {"custom"}
    assert {name for name, cls in LAWS.items() if cls.bounded} == {
        "constrained_norm_optimal",
        "projected_gradient",
    }


def test_relinearized_law_poses_its_signal_constraints_along_the_trial():
    along = ilc.LinearModel(
        np.zeros((1, 1)), np.zeros((1, M)), np.zeros((M, 1)), 2 * np.eye(M), 0.1
    )
    asked = []

    class Along(Plant):
        def linear_model_along(self, signals, output="y"):
            asked.append(output)
            return along if output == "s" else MODEL

    law = ilc.RelinearizedLaw(Along(), "constrained_norm_optimal", **CONSTRAINED)
    assert (
        law._inner.bounds.signal_bounds[0].model is IDENT
    )  # before any trial: the operating point
    u, e, y, signals = signals_of("relinearized")
    law.update(u, e, y=y, signals=signals)
    assert asked == ["y", "s"]
    assert law.last_law.bounds.signal_bounds[0].model is along
    assert law.last_law.bounds.u_max == 10.0  # the rest of the bounds as given
    with pytest.raises(ilc.ArgumentError, match="factory"):
        ilc.RelinearizedLaw(Plant(), lambda model: ilc.GradientILC(model), beta=1.0)
    with pytest.raises(ilc.ParameterError, match="expected one of"):
        ilc.RelinearizedLaw(Plant(), "fancy")


def test_a_wrapper_passes_on_the_probes_and_a_law_that_runs_none_refuses_them():
    """QFiltered(model-free) on a linear plant: QFiltered(gradient ILC on the true model)."""
    ref = np.vstack([np.sin(np.linspace(0, 3, N)), np.cos(np.linspace(0, 2, N))])
    free = ilc.QFiltered(make_law("model_free_gradient", None, beta=0.02), cutoff=2.0, dt=0.1)
    assert free.needs_probes and free.model is None
    hist = ilc.run_trials(LINEAR, free, ref, 3)
    np.testing.assert_array_equal(hist.probe_counts, [M * P, M * P, 0])
    exact = ilc.QFiltered(ilc.GradientILC(MODEL, beta=0.02), cutoff=2.0, dt=0.1)
    np.testing.assert_allclose(hist.inputs, ilc.run_trials(LINEAR, exact, ref, 3).inputs, atol=1e-9)
    u, e, y, _ = signals_of("p_type")
    with pytest.raises(ilc.ArgumentError, match="probes"):
        _law("p_type").update(u, e, y=y, probes=[y])
    with pytest.raises(ilc.ArgumentError, match="probes"):
        ilc.RelinearizedLaw(Plant(), "model_free_gradient")

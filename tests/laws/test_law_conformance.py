"""Every law of the registry and every wrapper against the same contract.

In the manner of scikit-learn's ``parametrize_with_checks``: each check runs on
each law, so a law added to :data:`ilc_opt.laws.LAWS` is checked without a new
test (it only needs an entry in ``HYPER`` when it has required
hyper-parameters; a law that runs probe experiments gets them, run on a
linear plant of the model about the trial, by :func:`updated`). The answers
are independent of the laws' code: a zero
error must leave the input where it is (every law here minimises a cost whose
minimum at ``e = 0`` is ``Δu = 0``, or adds a multiple of ``e``), the arrays
passed in are compared with copies taken before, the shapes with the model's.
"""

from __future__ import annotations

import copy

import casadi as ca
import numpy as np
import pytest
from conftest import random_stable_model

import ilc_opt as io
from ilc_opt.laws import LAWS, Law, LawWrapper, as_law, make_law

N = 60
MODEL = random_stable_model(np.random.default_rng(11), n=3, m=2, p=2)
M, P = MODEL.n_inputs, MODEL.n_outputs
#: s = u, logged with each input sample (relative degree 0).
IDENT = io.LinearModel(np.zeros((1, 1)), np.zeros((1, M)), np.zeros((M, 1)), np.eye(M), MODEL.dt)
SIGNAL = io.SignalConstraint("s", IDENT, lower=-5.0, upper=5.0)


def quadratic(e, u, u_prev):
    return ca.sumsqr(e) + 0.1 * ca.sumsqr(u - u_prev)


#: Hyper-parameters of each law for the checks (a law without required ones needs none).
HYPER = {
    "optimal_gain": {"w": 1e-3},
    "p_type": {"gain": 0.5 * np.linalg.pinv(MODEL.markov_parameters(2)[1])},
    "norm_optimal": {"Q": 1.0, "R": 0.1},
    "constrained_norm_optimal": {
        "Q": 1.0,
        "R": 0.1,
        "bounds": io.Bounds(u_min=-10.0, u_max=10.0, y_max=50.0, signals=(SIGNAL,)),
    },
    "projected_gradient": {"bounds": io.Bounds(u_min=-10.0, u_max=10.0)},
    "custom": {"cost": quadratic},
    "filter": {
        "L": io.model_inverse(MODEL, 0.5),
        "lead": 1,
        "Q": {"cutoff": 2.0, "dt": MODEL.dt},
    },
    "pd_type": {
        "kp": 0.5 * np.linalg.pinv(MODEL.markov_parameters(2)[1]),
        "kd": 0.05 * np.linalg.pinv(MODEL.markov_parameters(2)[1]),
        "Q": io.ButterworthQ(2.0, MODEL.dt),
        "dt": MODEL.dt,
    },
    # beta=None: the first update also estimates the step size by power iteration
    "model_free_gradient": {"probe_scale": 0.5, "power_iterations": 3},
}
#: The plant the probe experiments run on.
LINEAR = io.LinearPlant(MODEL)


class Plant(io.Plant):
    """Linearises along any trial to the model itself (and ``s`` to ``IDENT``)."""

    n_inputs, n_outputs, can_linearise = M, P, True

    def run(self, u):  # pragma: no cover - the relinearising laws only linearise it
        return LINEAR.run(u)

    def linear_model(self, output="y"):
        return MODEL if output == "y" else IDENT

    def linear_model_along(self, signals, output="y"):
        return self.linear_model(output)


def _law(name):
    return make_law(name, MODEL, **HYPER.get(name, {}))


def updated(law, u, e, y=None, signals=None):
    """``law.update``, given the probes it asks for: ``y + G (v − u)`` of each probe input ``v``."""
    outputs = []
    if law.needs_probes:
        base = LINEAR.run(u).y
        while (v := law.probe(u, e, y, outputs)) is not None:
            outputs.append(y + LINEAR.run(v).y - base)
    return law.update(u, e, y=y, signals=signals, probes=outputs)


WRAPPERS = {
    "q_filtered(norm_optimal)": lambda: io.QFiltered(_law("norm_optimal"), cutoff=2.0, dt=0.1),
    "q_filtered(constrained)": lambda: io.QFiltered(
        _law("constrained_norm_optimal"), cutoff=2.0, dt=0.1
    ),
    "relinearized(constrained)": lambda: io.RelinearizedLaw(
        Plant(), "constrained_norm_optimal", **HYPER["constrained_norm_optimal"]
    ),
    "relinearized(factory)": lambda: io.RelinearizedLaw(
        Plant(), lambda model: io.NormOptimalILC(model, 1.0, 0.1)
    ),
}
#: Laws of the registry built a second way: what a trait per instance changes.
VARIANTS = {
    "custom(ctx, y and signals)": lambda: io.CustomCostILC(
        MODEL,
        lambda ctx: ca.sumsqr(ctx.e_next) + 0.1 * ca.sumsqr(ctx.du),
        lambda ctx: [ctx.y_next <= 50.0, ca.Opti.bounded(-5.0, ctx.signals["s"], 5.0)],
        signal_models={"s": IDENT},
    ),
}
CASES = {**{name: (lambda name=name: _law(name)) for name in LAWS}, **VARIANTS, **WRAPPERS}
#: Each case's hyper-parameters, which its repr must show.
SHOWN = {
    **{name: HYPER.get(name, {}) for name in LAWS},
    "custom(ctx, y and signals)": {"cost": None, "constraints": None, "signal_models": None},
    "q_filtered(norm_optimal)": {"cutoff": 2.0, "Q": 1.0},
    "q_filtered(constrained)": {"cutoff": 2.0, "bounds": None},
    "relinearized(constrained)": {"law": None, "Q": 1.0, "bounds": None},
    "relinearized(factory)": {"law": None},
}


def signals_of(name):
    u = np.tile([[0.3], [-0.2]], (1, N))
    rng = np.random.default_rng(3)
    e = 0.1 * rng.standard_normal((P, N))
    y = 0.05 * rng.standard_normal((P, N))
    return u, e, y, {"s": u.copy()}


parametrize = pytest.mark.parametrize("case", list(CASES))


@parametrize
def test_the_next_input_has_the_inputs_shape_and_a_finite_result(case):
    u, e, y, signals = signals_of(case)
    result = updated(CASES[case](), u, e, y, signals)
    assert isinstance(result, io.UpdateResult)
    assert result.u.shape == (M, N) and np.all(np.isfinite(result.u))
    for value in (result.step, result.predicted_error_norm):
        assert value is None or np.isfinite(value)
    assert np.isfinite(result.solve_time) and result.solve_time >= 0
    assert isinstance(result.status, str) and isinstance(result.info, dict)


@parametrize
def test_the_arrays_passed_in_are_not_changed(case):
    u, e, y, signals = signals_of(case)
    before = copy.deepcopy((u, e, y, signals))
    updated(CASES[case](), u, e, y, signals)
    for now, then in zip((u, e, y), before[:3], strict=True):
        np.testing.assert_array_equal(now, then)
    assert signals.keys() == before[3].keys()
    np.testing.assert_array_equal(signals["s"], before[3]["s"])


@parametrize
def test_a_zero_error_leaves_the_input_where_it_is(case):
    u, e, y, signals = signals_of(case)
    result = updated(CASES[case](), u, np.zeros_like(e), y, signals)
    np.testing.assert_allclose(result.u, u, atol=1e-6)


@parametrize
def test_y_and_signals_are_accepted_and_ignored_by_laws_that_do_not_read_them(case):
    u, e, y, signals = signals_of(case)
    law = CASES[case]()
    with_both = updated(law, u, e, y, signals)
    if law.needs_y or law.needs_signals:
        return  # they read them: their own tests check what for
    without = CASES[case]().update(u, e)
    np.testing.assert_array_equal(with_both.u, without.u)


@parametrize
def test_a_wrong_shape_is_a_dimension_error(case):
    u, e, y, signals = signals_of(case)
    law = CASES[case]()
    with pytest.raises(io.DimensionError):
        law.update(u, np.zeros((P + 1, N)), y=y, signals=signals)
    with pytest.raises(io.DimensionError):
        law.update(u[:, :-1], e, y=y, signals=signals)
    with pytest.raises(io.DimensionError, match="y"):
        law.update(u, e, y=y.T, signals=signals)


@parametrize
def test_nan_in_the_error_is_refused(case):
    u, e, y, signals = signals_of(case)
    e[1, 7] = np.nan
    with pytest.raises(io.NonFiniteError):
        CASES[case]().update(u, e, y=y, signals=signals)


@parametrize
def test_repr_shows_the_hyper_parameters_and_no_array(case):
    law = CASES[case]()
    text = repr(law)
    for key in SHOWN[case]:
        assert f"{key}=" in text, (key, text)
    assert "\n" not in text and len(text) < 600, text
    assert "[[" not in text  # no matrix written out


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
    assert law.warm_started == inner.warm_started
    bounded = isinstance(inner, io.ConstrainedNormOptimalILC)
    u0 = np.full((M, N), 20.0)  # outside u_max = 10
    if bounded:
        with pytest.raises(io.InfeasibleError, match="u0"):
            law.check_initial(u0)
        with pytest.raises(io.DimensionError, match="s"):
            law.check_plant(type("NoS", (), {"signal_names": ("u_total",)})())
    else:
        law.check_initial(u0)  # an unbounded law accepts any first input


def test_run_trials_calls_check_initial_through_a_wrapper_before_any_trial():
    runs = []

    class Counting(io.LinearPlant):
        signal_names = ("s",)

        def run(self, u):
            runs.append(1)
            return super().run(u)

    law = WRAPPERS["q_filtered(constrained)"]()
    with pytest.raises(io.InfeasibleError, match="u0"):
        io.run_trials(Counting(MODEL), law, np.ones((P, N)), 2, u0=np.full((M, N), 20.0))
    assert runs == []


def test_a_law_of_the_protocol_alone_keeps_working_with_its_own_hooks():
    seen = []

    class Mine:
        name = "mine"

        def update(self, u, e, y=None, signals=None):
            return io.UpdateResult(u=np.asarray(u) + 0.5 * np.asarray(e))

        def check_initial(self, u0):
            seen.append(np.array(u0))

    plant = io.LinearPlant(MODEL)
    ref = np.ones((P, N))
    hist = io.run_trials(plant, Mine(), ref, 3)
    assert hist.law == "mine" and hist.trials == 3 and len(seen) == 1
    np.testing.assert_array_equal(hist.inputs[1], 0.5 * (ref - hist.outputs[0]))
    adapted = as_law(Mine())
    assert isinstance(adapted, Law) and adapted.model is None and not adapted.warm_started
    with pytest.raises(io.ArgumentError, match="update"):
        as_law(object())


def test_law_update_refuses_a_next_input_that_is_not_finite():
    class Broken(Law):
        name = "broken"
        model = MODEL

        def _update(self, u, e, y, signals):
            return io.UpdateResult(u=u * np.inf)

    u, e, _, _ = signals_of("broken")
    with pytest.raises(io.NonFiniteError, match="broken"):
        Broken().update(u, e)
    with pytest.raises(io.ArgumentError, match="signals"):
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
    along = io.LinearModel(np.zeros((1, 1)), np.zeros((1, M)), np.zeros((M, 1)), 2 * np.eye(M), 0.1)
    asked = []

    class Along(Plant):
        def linear_model_along(self, signals, output="y"):
            asked.append(output)
            return along if output == "s" else MODEL

    law = io.RelinearizedLaw(
        Along(), "constrained_norm_optimal", **HYPER["constrained_norm_optimal"]
    )
    assert law._inner.bounds.signals[0].model is IDENT  # before any trial: the operating point
    u, e, y, signals = signals_of("relinearized")
    law.update(u, e, y=y, signals=signals)
    assert asked == ["y", "s"]
    assert law.last_law.bounds.signals[0].model is along
    assert law.last_law.bounds.u_max == 10.0  # the rest of the bounds as given
    with pytest.raises(io.ArgumentError, match="factory"):
        io.RelinearizedLaw(Plant(), lambda model: io.GradientILC(model), beta=1.0)
    with pytest.raises(io.ParameterError, match="expected one of"):
        io.RelinearizedLaw(Plant(), "fancy")


def test_a_wrapper_passes_on_the_probes_and_a_law_that_runs_none_refuses_them():
    """QFiltered(model-free) on a linear plant: QFiltered(gradient ILC on the true model)."""
    ref = np.vstack([np.sin(np.linspace(0, 3, N)), np.cos(np.linspace(0, 2, N))])
    free = io.QFiltered(make_law("model_free_gradient", None, beta=0.02), cutoff=2.0, dt=0.1)
    assert free.needs_probes and free.model is None
    hist = io.run_trials(LINEAR, free, ref, 3)
    np.testing.assert_array_equal(hist.probe_counts, [M * P, M * P, 0])
    exact = io.QFiltered(io.GradientILC(MODEL, beta=0.02), cutoff=2.0, dt=0.1)
    np.testing.assert_allclose(hist.inputs, io.run_trials(LINEAR, exact, ref, 3).inputs, atol=1e-9)
    u, e, y, _ = signals_of("p_type")
    with pytest.raises(io.ArgumentError, match="probes"):
        _law("p_type").update(u, e, y=y, probes=[y])
    with pytest.raises(io.ArgumentError, match="probes"):
        io.RelinearizedLaw(Plant(), "model_free_gradient")

"""The one trial step: guard, probes, update, checks and the scaled step, against hand-made ones."""

from __future__ import annotations

import numpy as np
import pytest

import ilc_opt as ilc
from ilc_opt.errors import DimensionError, NonFiniteError
from ilc_opt.laws.base import UpdateResult
from ilc_opt.laws.wrapper import as_law
from ilc_opt.loop.step import Trial, trial_step

N = 40


@pytest.fixture
def setup(make_model, rng):
    """A model, a plant of it, a reference and three trials of random inputs."""
    model = make_model(n=3, m=1, p=1)
    plant = ilc.LinearPlant(model)
    ref = np.sin(np.linspace(0, 2 * np.pi, N))[None]
    inputs = [rng.standard_normal((1, N)) for _ in range(3)]
    trials = [Trial(u, plant.run(u).y) for u in inputs]
    norms = [float(np.linalg.norm(ref - t.y)) for t in trials]
    return model, plant, ref, trials, norms


def gradient(model) -> ilc.GradientILC:
    return ilc.GradientILC(model, beta=0.3)


def test_without_a_guard_the_law_updates_the_last_trial(setup):
    model, _, ref, trials, norms = setup
    step = trial_step(gradient(model), ref, norms, lambda j: trials[j - 1])
    last = trials[-1]
    u_law = gradient(model).update(last.u, ref - last.y).u  # an independent law instance
    np.testing.assert_array_equal(step.update.u, u_law)
    np.testing.assert_array_equal(step.next_input, last.u + 1.0 * (u_law - last.u))
    assert (step.base_trial, step.scale, step.decision, step.stopped) == (3, 1.0, None, False)


def test_the_guard_falls_back_to_the_best_trial_with_a_smaller_step(setup):
    model, _, ref, trials, _ = setup
    norms = [2.0, 1.0, 5.0]  # trial 3 diverged (5 > 1.2 × 1): from trial 2, scale · 0.5
    guard = ilc.DivergenceGuard(factor=1.2, shrink=0.5)
    step = trial_step(gradient(model), ref, norms, lambda j: trials[j - 1], guard=guard, scale=0.5)
    best = trials[1]
    u_law = gradient(model).update(best.u, ref - best.y).u
    np.testing.assert_array_equal(step.next_input, best.u + 0.25 * (u_law - best.u))
    assert (step.base_trial, step.scale) == (2, 0.25)
    assert step.decision.diverged and not step.stopped


def test_a_stopping_guard_builds_no_law_and_gives_no_input(setup):
    _, _, ref, trials, _ = setup

    def never():
        raise AssertionError("the law is built only when an update is due")

    guard = ilc.DivergenceGuard(action="stop")
    step = trial_step(never, ref, [1.0, 1.0, 9.0], lambda j: trials[j - 1], guard=guard)
    assert step.stopped and step.next_input is None and step.update is None
    assert step.message.startswith("trial 3: ‖e‖ = 9")


def test_probes_run_at_once_or_resumed_give_the_same_bits(setup):
    _, plant, ref, trials, norms = setup
    trial = lambda j: trials[j - 1]  # noqa: E731
    ran = []

    def run_probe(v, K):
        ran.append(v)
        return plant.run(v).y

    law = ilc.ModelFreeGradientILC(probe_scale=0.5, power_iterations=2)
    at_once = trial_step(law, ref, norms, trial, run_probe=run_probe)
    assert len(at_once.probes) == len(ran) > 0
    law, outputs = ilc.ModelFreeGradientILC(probe_scale=0.5, power_iterations=2), []
    while True:  # as an experiment does: one probe per step, the law rebuilt each time
        step = trial_step(law, ref, norms, trial, base_trial=3, probes=outputs)
        if step.probe_input is None:
            break
        np.testing.assert_array_equal(step.probe_input, ran[len(outputs)])
        outputs.append(plant.run(step.probe_input).y)
        law = ilc.ModelFreeGradientILC(probe_scale=0.5, power_iterations=2)
    np.testing.assert_array_equal(step.next_input, at_once.next_input)
    assert len(step.probes) == len(ran)


class Returns:
    """A law of the protocol alone that returns a fixed next input."""

    name, model = "returns", None

    def __init__(self, u):
        self.u = u

    def update(self, u, e, y=None, signals=None):
        return UpdateResult(u=self.u)


@pytest.mark.parametrize(
    ("u", "error", "needle"),
    [
        (np.zeros((2, N)), DimensionError, r"next input after trial 3 \(returns\): expected shape"),
        (np.full((1, N), np.nan), NonFiniteError, r"next input after trial 3 \(returns\)"),
    ],
    ids=["shape", "nan"],
)
def test_a_wrong_next_input_is_refused(setup, u, error, needle):
    _, _, ref, trials, norms = setup
    with pytest.raises(error, match=needle):
        trial_step(as_law(Returns(u)), ref, norms, lambda j: trials[j - 1])


def test_run_trials_is_the_trial_step_in_a_loop(setup):
    """run_trials with a guard that acts: the inputs of trial_step driven by hand."""
    model, _, ref, _, _ = setup
    plant = ilc.LinearPlant(ilc.LinearModel(model.A, 3.0 * model.B, model.C, None, dt=model.dt))
    beta = 1.5 / ilc.LiftedOperator(model, N).norm() ** 2
    guard = ilc.DivergenceGuard(factor=1.2, shrink=0.5)
    history = ilc.run_trials(plant, ilc.GradientILC(model, beta=beta), ref, 8, guard=guard)
    assert history.metadata["guard_events"], "the guard must act on this plant"
    law, trials, norms, u, scale = ilc.GradientILC(model, beta=beta), [], [], np.zeros((1, N)), 1.0
    for _ in range(7):
        trials.append(Trial(u, plant.run(u).y))
        norms.append(float(np.linalg.norm(ref - trials[-1].y)))
        step = trial_step(law, ref, norms, lambda j: trials[j - 1], guard=guard, scale=scale)
        u, scale = step.next_input, step.scale
    np.testing.assert_array_equal(history.inputs[-1], u)

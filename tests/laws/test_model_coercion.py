"""Every model-based law takes a python-control system as its model, coerced once by ``Law``.

The independent computation: the same law built on
``LinearModel.from_statespace`` of the system gives the same next input.
"""

from __future__ import annotations

import numpy as np
import pytest

import ilc_opt as ilc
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
    assert isinstance(ilc.NormOptimalILC(TF, 1.0, 1e-6).model, ilc.LinearModel)
    law = ilc.ConstrainedNormOptimalILC(TF, 1.0, 1e-6, bounds=ilc.Bounds(u_max=1.0))
    assert isinstance(law.model, ilc.LinearModel)


@pytest.mark.parametrize("system", ["tf", "ss"])
@pytest.mark.parametrize("name", MODEL_BASED)
def test_a_law_on_a_python_control_system_is_the_law_on_its_linear_model(name, system):
    sys_ = TF if system == "tf" else SS
    model = ilc.LinearModel.from_statespace(sys_)
    hyper = example_hyper(name, model)
    on_system = LAWS[name](sys_, **hyper)
    assert type(on_system.model) is ilc.LinearModel
    np.testing.assert_array_equal(on_system.model.A, model.A)
    u, e, y = _trial()
    signals = {"s": u.copy()}
    got = on_system.update(u, e, y=y, signals=signals).u
    want = LAWS[name](model, **hyper).update(u, e, y=y, signals=signals).u
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_a_continuous_system_or_a_non_model_is_refused_naming_the_law():
    with pytest.raises(ilc.ModelError, match="NormOptimalILC"):
        ilc.NormOptimalILC(control.tf([1.0], [1.0, 1.0]), 1.0, 1e-6)
    with pytest.raises(ilc.ModelError, match=r"GradientILC.*LinearModel.*str"):
        ilc.GradientILC("plant")
    with pytest.raises(ilc.ParameterError, match=r"NormOptimalILC.*None"):
        ilc.NormOptimalILC(None, 1.0, 1e-6)


def test_a_users_law_taking_a_model_gets_it_coerced_too():
    class Mine(Law):
        name = "mine"

        def __init__(self, model, gain=0.5):
            self.model, self.gain = model, gain

        def _update(self, u, e, y, signals):
            return ilc.UpdateResult(u=u + self.gain * e)

    law = Mine(TF)
    assert type(law.model) is ilc.LinearModel and law.model.n_inputs == 1
    assert Mine(law.model).model is law.model  # a LinearModel is kept as it is
    assert list(constructor_parameters(Mine)) == ["model", "gain"]


# -- MIMO, and the two-mass plant of a user ----------------------------------------------
#: A 2 × 2 discrete state space (3 states, stable, seeded) and its transfer function matrix.
#: python-control realises a MIMO transfer function only with Slycot; without it ilc-opt
#: realises it entry by entry (12 states here): another realisation of the same map.
_RNG = np.random.default_rng(7)
MIMO_SS = control.ss(
    [[0.6, 0.2, 0.0], [-0.1, 0.5, 0.1], [0.0, 0.2, 0.3]],
    _RNG.standard_normal((3, 2)),
    _RNG.standard_normal((2, 3)),
    np.zeros((2, 2)),
    DT,
)
MIMO_TF = control.tf(MIMO_SS)


def _independent(sys_) -> ilc.LinearModel:
    """The LinearModel of ``control.ss(sys_)``'s matrices, built by hand (names aside)."""
    ss = control.ss(sys_) if sys_ is not MIMO_TF else MIMO_SS
    return ilc.LinearModel(*(np.asarray(getattr(ss, k), dtype=float) for k in "ABCD"), ss.dt)


def _mimo_trial():
    rng = np.random.default_rng(11)
    return (
        0.1 * rng.standard_normal((2, N)),
        rng.standard_normal((2, N)),
        rng.standard_normal((2, N)),
    )


@pytest.mark.parametrize("system", ["tf", "ss"])
@pytest.mark.parametrize("name", MODEL_BASED)
def test_a_law_on_a_mimo_system_is_the_law_on_an_independent_model(name, system):
    """Same next input (to 1e-10) as the law on ``LinearModel(A, B, C, D)`` of the state space:
    for the transfer function through another realisation (the entrywise one)."""
    sys_ = MIMO_TF if system == "tf" else MIMO_SS
    model = _independent(sys_)
    coerced = LAWS[name](sys_, **example_hyper(name, sys_)).model
    assert (coerced.n_inputs, coerced.n_outputs) == (2, 2)
    np.testing.assert_allclose(coerced.markov_parameters(8), model.markov_parameters(8), atol=1e-12)
    u, e, y = _mimo_trial()
    signals = {"s": u.copy()}
    got = LAWS[name](sys_, **example_hyper(name, sys_)).update(u, e, y=y, signals=signals).u
    want = LAWS[name](model, **example_hyper(name, model)).update(u, e, y=y, signals=signals).u
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-10 * np.abs(want).max())


def two_mass(dt: float = 1e-3):
    """Motor inertia J1, load J2, shaft stiffness k and damping d; torque in, load angle out:
    ``G(s) = (d s + k) / (s² (J1 J2 s² + d (J1 + J2) s + k (J1 + J2)))``, ZOH at ``dt``."""
    J1, J2, k, d = 0.02, 0.05, 40.0, 0.02
    den = np.polymul([J1 * J2, d * (J1 + J2), k * (J1 + J2)], [1.0, 0.0, 0.0])
    return control.c2d(control.tf([d, k], den), dt)


@pytest.mark.parametrize(
    "make",
    [
        lambda m: ilc.NormOptimalILC(m, 1.0, 1e-6),
        lambda m: ilc.ConstrainedNormOptimalILC(m, 1.0, 1e-6, bounds=ilc.Bounds(u_max=0.5)),
        lambda m: ilc.GradientILC(m),
    ],
    ids=["norm_optimal", "constrained", "gradient"],
)
def test_the_two_mass_transfer_function_at_1_khz_with_2000_samples(make):
    """The issue's case: ``control.c2d(control.tf(...), 1e-3)``, N = 2000, as TF and SS."""
    Gd = two_mass()
    model = _independent(Gd)
    M = 2000
    t = np.arange(M) * 1e-3
    e = 0.1 * np.sin(np.pi * t / 2.0)[None] ** 2
    u = np.zeros((1, M))
    want = make(model).update(u, e)
    assert np.abs(want.u).max() > 0
    for sys_ in (Gd, control.ss(Gd)):
        got = make(sys_).update(u, e)
        np.testing.assert_allclose(got.u, want.u, rtol=0, atol=1e-10 * np.abs(want.u).max())
        assert got.predicted_error_norm == pytest.approx(want.predicted_error_norm, rel=1e-10)


CONTINUOUS = [control.tf([1.0], [1.0, 1.0]), control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]])]


@pytest.mark.parametrize("sys_", CONTINUOUS, ids=["tf", "ss"])
@pytest.mark.parametrize("name", MODEL_BASED)
def test_a_continuous_system_is_refused_by_every_law_with_the_way_out(name, sys_):
    hyper = example_hyper(name, control.c2d(sys_, DT))
    with pytest.raises(ilc.ModelError, match=r"expected a discrete-time system \(dt > 0\), got a"):
        LAWS[name](sys_, **hyper)
    with pytest.raises(ilc.ModelError, match=r"continuous one; use control\.c2d"):
        LAWS[name](sys_, **hyper)


def test_the_markov_parameters_of_the_two_mass_transfer_function_at_2000_samples():
    model = _independent(two_mass())
    M = 2000
    want, x = np.zeros(M), model.B[:, 0]
    for k in range(M):  # h_(k+1) = C A^k B, one product per step
        want[k] = (model.C @ x)[0]
        x = model.A @ x
    got = model.markov_parameters(M + 1)[1:, 0, 0]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6 * np.abs(want).max())


def test_the_markov_parameters_agree_with_exact_rational_arithmetic():
    """h_k of the two-mass realisation against C A^(k-1) B in exact fractions (k ≤ 300)."""
    from fractions import Fraction

    model = _independent(two_mass())
    A = [[Fraction(v) for v in row] for row in model.A]
    x = [Fraction(v) for v in model.B[:, 0]]
    c = [Fraction(v) for v in model.C[0]]
    want = []
    for _ in range(300):
        want.append(float(sum(ci * xi for ci, xi in zip(c, x, strict=True))))
        x = [sum(a * xj for a, xj in zip(row, x, strict=True)) for row in A]
    got = model.markov_parameters(301)[1:, 0, 0]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-8 * np.abs(want).max())


def test_the_lifted_and_riccati_norm_optimal_steps_agree_on_the_two_mass_plant():
    """The dense lifted solve (Markov parameters) and the Riccati sweep (a simulation) are
    one optimum; with wrong Markov parameters they were 0.1 apart at N = 2000."""
    Gd = two_mass()
    M = 2000
    rng = np.random.default_rng(3)
    u, e = np.zeros((1, M)), np.sin(np.linspace(0, 6, M))[None] + 0.01 * rng.standard_normal(M)
    dense = ilc.NormOptimalILC(Gd, 1.0, 1e-6, method="lifted").update(u, e).u
    sweep = ilc.NormOptimalILC(Gd, 1.0, 1e-6, method="riccati").update(u, e).u
    np.testing.assert_allclose(dense, sweep, rtol=0, atol=1e-5 * np.abs(sweep).max())

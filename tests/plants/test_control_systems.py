"""Every plant and helper that takes a model takes a python-control system, SISO and MIMO.

The independent computations: SciPy's ``dlsim`` of each transfer-function entry (the
responses summed per output), and the same helper built on the ``LinearModel`` of the
system's state-space matrices read by hand.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

import ilc_opt as ilc
from ilc_opt.lifted.operator import lifted_matrix
from ilc_opt.plants.interop import ClosedLoopILC, closed_loop_ilc

control = pytest.importorskip("control")

DT = 0.05
N = 60
SISO_TF = control.c2d(control.tf([2.0], [1.0, 0.6, 4.0]), DT)
_RNG = np.random.default_rng(5)
MIMO_SS = control.ss(
    [[0.6, 0.2, 0.0], [-0.1, 0.5, 0.1], [0.0, 0.2, 0.3]],
    _RNG.standard_normal((3, 2)),
    _RNG.standard_normal((2, 3)),
    np.zeros((2, 2)),
    DT,
)
MIMO_TF = control.tf(MIMO_SS)  # realised entry by entry without Slycot
SYSTEMS = {
    "siso-tf": SISO_TF,
    "siso-ss": control.ss(SISO_TF),
    "mimo-tf": MIMO_TF,
    "mimo-ss": MIMO_SS,
}


def by_hand(sys_) -> ilc.LinearModel:
    """``LinearModel(A, B, C, D, dt)`` of the state space the system came from."""
    ss = MIMO_SS if sys_ is MIMO_TF else control.ss(sys_)
    return ilc.LinearModel(*(np.asarray(getattr(ss, k), dtype=float) for k in "ABCD"), ss.dt)


def dlsim(sys_, u: np.ndarray) -> np.ndarray:
    """``y(0 .. N-1)`` for ``u`` ``(m, N)``: SciPy's simulation of each entry, summed."""
    tf = control.tf(sys_)
    y = np.zeros((tf.noutputs, u.shape[1]))
    for i in range(tf.noutputs):
        for j in range(tf.ninputs):
            num, den = np.asarray(tf.num[i][j], float), np.asarray(tf.den[i][j], float)
            if np.any(num):
                y[i] += scipy.signal.dlsim((num, den, DT), u[j])[1][:, 0]
    return y


def on_grid(y_full: np.ndarray, degrees, n: int) -> np.ndarray:
    return np.vstack([y_full[i, r : r + n] for i, r in enumerate(degrees)])


@pytest.mark.parametrize("key", SYSTEMS)
def test_linear_plant_takes_the_system_and_its_signal_models(key, rng):
    sys_ = SYSTEMS[key]
    m = by_hand(sys_).n_inputs
    offset = rng.standard_normal((by_hand(sys_).n_outputs, N))
    plant = ilc.LinearPlant(sys_, offset, signal_models={"bare": sys_, "pair": (sys_, offset)})
    u = rng.standard_normal((m, N))
    data = plant.run(u)
    degrees = by_hand(sys_).relative_degrees
    padded = np.hstack([u, np.zeros((m, max(degrees)))])
    want = on_grid(dlsim(sys_, padded), degrees, N)
    np.testing.assert_allclose(data.y, want + offset, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(data.signals["bare"], want, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(data.signals["pair"], want + offset, rtol=1e-9, atol=1e-11)
    theirs = ilc.LinearPlant(by_hand(sys_), offset).run(u)
    np.testing.assert_allclose(data.y, theirs.y, rtol=0, atol=1e-10 * np.abs(theirs.y).max())


@pytest.mark.parametrize("key", SYSTEMS)
def test_the_lifted_operator_of_the_system_is_that_of_its_model(key):
    sys_ = SYSTEMS[key]
    want = lifted_matrix(by_hand(sys_), 20)
    np.testing.assert_allclose(lifted_matrix(sys_, 20), want, rtol=0, atol=1e-12)
    v = np.random.default_rng(2).standard_normal(want.shape[1])
    got = ilc.LiftedOperator(sys_, 20).matvec(v.reshape(20, -1).T)
    np.testing.assert_allclose(ilc.to_lifted(got), want @ v, rtol=0, atol=1e-11)


def pi(dt: float, channels: int):
    """A discrete PI controller ``kp + ki dt z / (z - 1)`` per channel (feed-through)."""
    kp, ki = 0.5, 1.0
    siso = control.tf([kp + ki * dt, -kp], [1.0, -1.0], dt)
    if channels == 1:
        return siso
    return control.ss(control.append(*([control.ss(siso)] * channels)))


@pytest.mark.parametrize("key", SYSTEMS)
def test_closed_loop_ilc_takes_systems(key, rng):
    sys_ = SYSTEMS[key]
    model = by_hand(sys_)
    controller = pi(DT, model.n_outputs)
    r = rng.standard_normal((model.n_outputs, N))
    got = closed_loop_ilc(sys_, controller, r)
    want = closed_loop_ilc(model, by_hand_controller(controller), r)
    f = rng.standard_normal((model.n_inputs, N))
    a, b = got.plant().run(f), want.plant().run(f)
    scale = np.abs(b.y).max()
    np.testing.assert_allclose(a.y, b.y, rtol=0, atol=1e-10 * scale)
    for name in ("u", "u_controller"):
        s = np.abs(b.signals[name]).max()
        np.testing.assert_allclose(a.signals[name], b.signals[name], rtol=0, atol=1e-10 * s)
    # Built by hand from python-control systems, it holds LinearModels.
    loop = ClosedLoopILC(model=sys_, offset=got.offset, signal_models={"u": (sys_, None)})
    assert isinstance(loop.model, ilc.LinearModel)
    data = loop.plant().run(f)  # signal "u" is the loop's model with no offset: y - offset
    np.testing.assert_allclose(data.signals["u"], data.y - got.offset, rtol=0, atol=1e-10 * scale)


def by_hand_controller(controller) -> ilc.LinearModel:
    ss = control.ss(controller)
    return ilc.LinearModel(*(np.asarray(getattr(ss, k), dtype=float) for k in "ABCD"), ss.dt)


@pytest.mark.parametrize("key", ["siso-tf", "siso-ss", "mimo-ss"])
def test_closed_loop_with_a_pid_takes_a_system(key):
    sys_ = SYSTEMS[key]
    model = by_hand(sys_)
    pid = ilc.PID([1.0] * model.n_outputs, [0.5] * model.n_outputs, [0.0] * model.n_outputs, DT)
    got, want = ilc.closed_loop(sys_, pid), ilc.closed_loop(model, pid)
    np.testing.assert_allclose(got.markov_parameters(30), want.markov_parameters(30), atol=1e-12)


def test_a_signal_constraint_takes_a_system():
    signal = ilc.SignalConstraint("s", MIMO_TF, upper=1.0)
    assert isinstance(signal.model, ilc.LinearModel)
    want = by_hand(MIMO_TF).markov_parameters(10)
    np.testing.assert_allclose(signal.model.markov_parameters(10), want, atol=1e-12)


CONTINUOUS = {
    "tf": control.tf([1.0], [1.0, 1.0]),
    "ss": control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]]),
}
DISCRETE = control.c2d(CONTINUOUS["tf"], DT)
HELPERS = {
    "LinearPlant": lambda s: ilc.LinearPlant(s),
    "LinearPlant signals": lambda s: ilc.LinearPlant(DISCRETE, signal_models={"s": s}),
    "LinearPlant signal pair": lambda s: ilc.LinearPlant(DISCRETE, signal_models={"s": (s, None)}),
    "closed_loop_ilc plant": lambda s: closed_loop_ilc(s, DISCRETE, np.ones((1, 5))),
    "closed_loop_ilc controller": lambda s: closed_loop_ilc(DISCRETE, s, np.ones((1, 5))),
    "ClosedLoopILC": lambda s: ClosedLoopILC(s, np.ones((1, 5)), {}),
    "closed_loop": lambda s: ilc.closed_loop(s, ilc.PID(1.0, 0.0, 0.0, DT)),
    "SignalConstraint": lambda s: ilc.SignalConstraint("s", s, upper=1.0),
    "LiftedOperator": lambda s: ilc.LiftedOperator(s, 5),
    "lifted_matrix": lambda s: ilc.lifted_matrix(s, 5),
    "model_inverse": lambda s: ilc.model_inverse(s),
    "frequency_check": lambda s: ilc.FilterILC(0.5).frequency_check(s),
}


@pytest.mark.parametrize("kind", CONTINUOUS)
@pytest.mark.parametrize("helper", HELPERS)
def test_a_continuous_system_is_refused_with_the_way_out(helper, kind):
    with pytest.raises(ilc.ModelError, match=r"discrete-time system \(dt > 0\).*control\.c2d"):
        HELPERS[helper](CONTINUOUS[kind])
    HELPERS[helper](control.c2d(CONTINUOUS[kind], DT))  # discretised, it is taken


@pytest.mark.parametrize("key", SYSTEMS)
def test_model_inverse_and_frequency_check_take_systems(key):
    """Owned by the filter module; here only that a system gives what its model gives."""
    sys_ = SYSTEMS[key]
    model = by_hand(sys_)
    inv, want = ilc.model_inverse(sys_, 0.5), ilc.model_inverse(model, 0.5)
    np.testing.assert_allclose(inv.markov_parameters(20), want.markov_parameters(20), atol=1e-9)
    law = ilc.FilterILC(0.5)
    assert law.frequency_check(sys_).max == pytest.approx(law.frequency_check(model).max, rel=1e-9)

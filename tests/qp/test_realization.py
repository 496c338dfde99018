"""The constrained laws on a badly scaled realisation: a transfer function's companion form.

A two-mass servo under PD control on the motor angle, the load angle out, as
python-control gives it (``control.ss`` of the closed loop's transfer function, ZOH
at 1 kHz): states up to 4e6 per unit input, ``C`` entries of 1e-6 that cancel. Every
backend failed its sparse QP before its states were put in input-normal coordinates.
"""

from __future__ import annotations

import numpy as np
import pytest

import ilc_opt as ilc
from ilc_opt.systems.realization import input_normal, transformed

control = pytest.importorskip("control")
clarabel = pytest.importorskip("clarabel")

N = 2000


def servo_loop():
    s = control.tf("s")
    J1, J2, k, c = 0.01, 0.02, 20.0, 0.02
    den = s * (J1 * J2 * s**3 + c * (J1 + J2) * s**2 + k * (J1 + J2) * s)
    motor, load = (J2 * s**2 + c * s + k) / den, (c * s + k) / den
    pd = 0.5 * (1 + 0.05 * s)
    loop = control.minreal(load * pd / (1 + motor * pd), verbose=False)
    return control.c2d(loop, 1e-3)


def test_input_normal_coordinates_keep_the_map_and_whiten_the_gramian():
    model = ilc.LinearModel.from_statespace(control.ss(servo_loop()))
    T = input_normal(model, N)
    assert T is not None  # the companion form is badly scaled
    new = transformed(model, T)
    blocks, x = [], new.B
    for _ in range(N):  # the Gramian of the new coordinates, summed independently
        blocks.append(x)
        x = new.A @ x
    w = np.linalg.eigvalsh(sum(b @ b.T for b in blocks))
    # Each state moves by at most the input's energy; a direction 1e-12 weaker than the
    # strongest is kept at that strength (T stays invertible), so it is not quite 1.
    assert w.max() <= 1 + 1e-6 and w.min() >= 1e-3, w
    h, h_new = model.markov_parameters(N), new.markov_parameters(N)
    np.testing.assert_allclose(h_new, h, rtol=0, atol=1e-7 * np.abs(h).max())
    assert new.relative_degrees == model.relative_degrees


def test_a_well_scaled_realisation_is_kept():
    model = ilc.LinearModel(np.diag([0.5, 0.8]), np.eye(2), np.eye(2), dt=0.1)
    assert input_normal(model, 100) is None


@pytest.mark.parametrize("solver", ["stagewise", "piqp"])
def test_the_transfer_function_servo_is_solved_at_clarabels_optimum(solver):
    Gd = servo_loop()
    t = 1e-3 * np.arange(N)
    e, u = (np.sin(np.pi * t / t[-1]) ** 2)[None], np.zeros((1, N))
    bounds = ilc.Bounds(u_min=-0.5, u_max=0.5)
    res = ilc.ConstrainedNormOptimalILC(Gd, 1.0, 1e-6, bounds=bounds, solver=solver).update(u, e)
    ref = ilc.ConstrainedNormOptimalILC(Gd, 1.0, 1e-6, bounds=bounds, solver="clarabel")
    want = ref.update(u, e).u
    assert np.abs(res.u).max() <= 0.5 + 1e-9

    G = ilc.lifted_matrix(Gd, N)  # the cost of each input, on the dense lifted G

    def cost(v):
        r = e.ravel() - G @ v.ravel()
        return r @ r + 1e-6 * v.ravel() @ v.ravel()

    assert abs(cost(res.u) - cost(want)) <= 1e-6 * cost(want)

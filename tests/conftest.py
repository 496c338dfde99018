"""Shared systems and independent reference computations for the test suite.

Everything a test compares against is written here in plain numpy (or taken
from SciPy), never through ilc-opt's own simulators, so that a test proves
behaviour instead of restating the implementation.
"""

from __future__ import annotations

import os

# Plots must never need a display; set before anything imports matplotlib.
os.environ.setdefault("MPLBACKEND", "Agg")

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from ilc_opt import PID, LinearModel
from ilc_opt.models.hummingbird import HummingbirdParams, attitude_model

#: Bench sample time of the paper (Section IV): 0.02 s.
BENCH_DT = 0.02


# -- independent numerics ----------------------------------------------------------
def numpy_simulate(
    A: np.ndarray,
    B: np.ndarray,
    C: np.ndarray,
    D: np.ndarray | None,
    u: np.ndarray,
    x0: np.ndarray | None = None,
) -> np.ndarray:
    """``y(0) ... y(N-1)`` of ``x+ = A x + B u, y = C x + D u`` by a plain loop."""
    A, B, C = (np.asarray(M, dtype=float) for M in (A, B, C))
    D = np.zeros((C.shape[0], B.shape[1])) if D is None else np.asarray(D, dtype=float)
    x = np.zeros(A.shape[0]) if x0 is None else np.asarray(x0, dtype=float).copy()
    ys = []
    for t in range(u.shape[1]):
        ys.append(C @ x + D @ u[:, t])
        x = A @ x + B @ u[:, t]
    return np.array(ys).T.reshape(C.shape[0], u.shape[1])


def shifted_response(
    model: LinearModel, r: int, u: np.ndarray, x0: np.ndarray | None = None
) -> np.ndarray:
    """Outputs ``y(r) ... y(N-1+r)`` (the time convention of docs/conventions.md) by a numpy loop.

    ``r`` is the relative degree the test knows by construction. Simulates
    ``N + r`` steps with ``u`` padded by ``r`` zero columns and drops the
    first ``r`` samples.
    """
    N = u.shape[1]
    padded = np.concatenate([u, np.zeros((u.shape[0], r))], axis=1)
    y = numpy_simulate(model.A, model.B, model.C, model.D, padded, x0)
    return y[:, r : N + r]


def random_stable_model(
    rng: np.random.Generator,
    n: int,
    m: int,
    p: int,
    *,
    dt: float = 0.1,
    relative_degree: int = 1,
    radius: float = 0.8,
) -> LinearModel:
    """A random discrete model with spectral radius ``radius`` and a chosen relative degree.

    ``relative_degree = 0`` gets a random ``D``; ``2`` puts the columns of ``B``
    in the null space of ``C`` (so ``CB = 0`` exactly up to rounding, which is
    then removed by projecting again).
    """
    A = rng.standard_normal((n, n))
    A *= radius / max(abs(np.linalg.eigvals(A)))
    C = rng.standard_normal((p, n))
    B = rng.standard_normal((n, m))
    D = None
    if relative_degree == 0:
        D = rng.standard_normal((p, m))
    elif relative_degree == 2:
        # Orthonormal basis of null(C): B = N R has C B = 0.
        _, _, vt = np.linalg.svd(C)
        null = vt[p:].T
        B = null @ rng.standard_normal((n - p, m))
        B -= np.linalg.pinv(C) @ (C @ B)
    elif relative_degree != 1:
        raise ValueError(relative_degree)
    return LinearModel(A, B, C, D, dt)


# -- fixtures ------------------------------------------------------------------------
@pytest.fixture(scope="session", autouse=True)
def compiled_step_cache(tmp_path_factory) -> Path:
    """The disk cache of compiled steps (``ILC_OPT_CACHE``) in a folder of this session, for
    every test and every process a test starts: nothing is written to the user's cache."""
    folder = tmp_path_factory.mktemp("ilc_opt_cache")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("ILC_OPT_CACHE", str(folder))
        yield folder


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator, fresh for every test (tests stay order-independent)."""
    return np.random.default_rng(20240611)


@pytest.fixture
def numpy_sim() -> Callable[..., np.ndarray]:
    """:func:`numpy_simulate`, the plain-loop reference simulator."""
    return numpy_simulate


@pytest.fixture
def shifted() -> Callable[..., np.ndarray]:
    """:func:`shifted_response`, outputs on the ILC time grid by a plain loop."""
    return shifted_response


@pytest.fixture
def make_model(rng) -> Callable[..., LinearModel]:
    """Factory ``make_model(n, m, p, relative_degree=1, ...)`` of random stable models."""

    def make(n: int = 5, m: int = 3, p: int = 2, **kw) -> LinearModel:
        return random_stable_model(rng, n, m, p, **kw)

    return make


@pytest.fixture
def mimo_model(make_model) -> LinearModel:
    """Random stable discrete MIMO model: 5 states, 3 inputs, 2 outputs, r = 1."""
    return make_model(5, 3, 2)


@pytest.fixture
def square_model(make_model) -> LinearModel:
    """Random stable discrete 2x2 model (4 states, r = 1) for the update laws."""
    return make_model(4, 2, 2, radius=0.7)


@pytest.fixture(scope="session")
def hb_params() -> HummingbirdParams:
    """The default Hummingbird parameters."""
    return HummingbirdParams()


@pytest.fixture(scope="session")
def hb_model(hb_params):
    """The 3-DOF attitude model of the Hummingbird."""
    return attitude_model(hb_params)


def bench_pid(params: HummingbirdParams, dt: float = BENCH_DT) -> PID:
    """A stabilising attitude PID: per axis ``kp = I wn²``, ``kd = 2 ζ wn I``, ``ki = kp wn/10``.

    With ``wn = 5 rad/s`` and ``ζ = 0.7`` each axis (a double integrator
    ``1 / (I s²)`` at hover) gets continuous closed-loop poles at about
    ``-3.2 ± 3.3j`` and ``-0.59`` rad/s (roots of ``s³ + 7 s² + 25 s + 12.5``).
    """
    inertia = np.array([params.Ixx, params.Iyy, params.Izz])
    wn, zeta = 5.0, 0.7
    kp = inertia * wn**2
    return PID(kp=kp, ki=kp * wn / 10, kd=2 * zeta * wn * inertia, dt=dt)


@pytest.fixture(scope="session")
def hb_pid(hb_params) -> PID:
    """The attitude PID at the bench sample time."""
    return bench_pid(hb_params)

"""One relative degree per output channel: output i tracked on y_i(r_i) ... y_i(N-1+r_i).

References are independent of the lifted code: a plain simulation loop of the
state-space model (impulse responses read at each channel's own samples) and
the dense solve of each law's defining equation.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import ilc_opt as ilc
from ilc_opt import lifted_matrix, to_lifted

# The reported 2 × 2 plant: output 0 has r = 1, output 1 has r = 2.
A = [[0.5, 0, 0], [0, 0.6, 0], [0, 1, 0.7]]
B = [[1, 0.3], [0, 1], [0, 0]]
C = [[1, 0, 0], [0, 0, 1]]
N = 40


@pytest.fixture
def plant_model() -> ilc.LinearModel:
    return ilc.LinearModel(A, B, C, dt=0.1)


def simulate(model: ilc.LinearModel, u: np.ndarray, x0=None) -> np.ndarray:
    """Outputs on each channel's own samples, by a plain loop over N + max r samples."""
    r = model.relative_degrees
    m, T = u.shape[0], u.shape[1] + max(r)
    x = np.zeros(model.n_states) if x0 is None else np.array(x0, dtype=float)
    uu = np.concatenate([u, np.zeros((m, max(r)))], axis=1)
    ys = []
    for t in range(T):
        A_t = model.A[t] if model.is_time_varying else model.A
        B_t = model.B[t] if model.is_time_varying else model.B
        C_t = model.C[t] if model.is_time_varying else model.C
        D_t = model.D[t] if model.is_time_varying else model.D
        ys.append(C_t @ x + D_t @ uu[:, t])
        x = A_t @ x + B_t @ uu[:, t]
    Y = np.array(ys).T
    return np.stack([Y[i, r[i] : r[i] + u.shape[1]] for i in range(model.n_outputs)])


def dense_reference(model: ilc.LinearModel, N: int) -> np.ndarray:
    """G column by column: the simulated response to a unit impulse on each input sample."""
    m = model.n_inputs
    cols = []
    for j in range(N):
        for k in range(m):
            u = np.zeros((m, N))
            u[k, j] = 1.0
            cols.append(to_lifted(simulate(model, u)))
    return np.array(cols).T


def time_varying(model: ilc.LinearModel, T: int) -> ilc.LinearModel:
    t = np.arange(T)[:, None, None]
    return ilc.LinearModel(
        model.A * (1 + 0.05 * np.sin(0.3 * t)), model.B * (1 + 0.1 * np.cos(0.2 * t)),
        model.C, None, model.dt,
    )  # fmt: skip


def test_the_issue_plant_has_delays_one_and_two(plant_model):
    assert plant_model.relative_degrees == (1, 2)
    assert plant_model.relative_degree == (1, 2)
    G = lifted_matrix(plant_model, N)
    assert np.linalg.matrix_rank(G) == 2 * N and np.linalg.cond(G) < 1e3
    # one scalar delay (the old behaviour): G singular, as reported
    scalar = ilc.LinearModel(A, B, C, dt=0.1, relative_degree=1)
    G1 = lifted_matrix(scalar, N)
    assert np.linalg.matrix_rank(G1) == 2 * N - 1 and np.linalg.cond(G1) > 1e15


@pytest.mark.parametrize("varying", [False, True])
def test_lifted_matrix_and_operators_match_the_simulation(plant_model, rng, varying):
    model = time_varying(plant_model, N + 2) if varying else plant_model
    G = dense_reference(model, N)
    np.testing.assert_allclose(lifted_matrix(model, N), G, atol=1e-13)
    v, w, x0 = rng.standard_normal((2, N)), rng.standard_normal((2, N)), rng.standard_normal(3)
    for method in ("sweep",) if varying else ("sweep", "fft"):
        op = ilc.LiftedOperator(model, N, method=method)
        np.testing.assert_allclose(to_lifted(op.matvec(v)), G @ to_lifted(v), atol=1e-12)
        np.testing.assert_allclose(to_lifted(op.rmatvec(w)), G.T @ to_lifted(w), atol=1e-12)
        zero = np.zeros((2, N))
        np.testing.assert_allclose(op.free_response(x0), simulate(model, zero, x0), atol=1e-12)


def test_mixed_delays_with_feedthrough_and_three_outputs(rng):
    """r = (0, 1, 2) in one model, against the simulation."""
    A3 = np.array([[0.5, 0, 0], [0.2, 0.6, 0], [0, 1, 0.7]])
    B3 = np.array([[1.0, 0.2, 0.1], [0, 0, 0], [0, 0, 0]])
    C3 = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 1]])
    D3 = np.array([[0.4, 0.1, 0.0], [0, 0, 0], [0, 0, 0]])
    model = ilc.LinearModel(A3, B3, C3, D3, dt=1.0)
    assert model.relative_degrees == (0, 1, 3)
    np.testing.assert_allclose(lifted_matrix(model, 12), dense_reference(model, 12), atol=1e-13)


@pytest.mark.parametrize("method", ["lifted", "riccati"])
def test_norm_optimal_reaches_1e_10_on_both_channels(plant_model, rng, method):
    reference = rng.standard_normal((2, N))
    law = ilc.NormOptimalILC(plant_model, 1.0, 1e-3, method=method)
    history = ilc.run_trials(ilc.LinearPlant(plant_model), law, reference, 25)
    assert np.all(history.channel_error_norms[-1] < 1e-10)
    assert history.relative_degree == (1, 2)


def test_one_scalar_delay_is_refused_and_stalls_when_allowed(plant_model, rng):
    """The reported silent failure: with r = 1 on both outputs ‖e₂‖ settles and stays."""
    scalar = ilc.LinearModel(A, B, C, dt=0.1, relative_degree=1)
    with pytest.raises(ilc.ModelError, match=r"y1 \(output 1, r=1\)") as info:
        ilc.NormOptimalILC(scalar, 1.0, 1e-3)
    assert "allow_singular" in str(info.value)
    with pytest.warns(ilc.ILCWarning, match="y1"):
        law = ilc.NormOptimalILC(scalar, 1.0, 1e-3, allow_singular=True)
    reference = rng.standard_normal((2, N))
    history = ilc.run_trials(ilc.LinearPlant(scalar), law, reference, 60)
    e2 = history.channel_error_norms[:, 1]
    assert e2[-1] > 0.1 and abs(e2[-1] - e2[-10]) < 1e-6 * e2[-1]


def test_dependent_outputs_are_named():
    """Two outputs reading the same state: the decoupling matrix has rank 1."""
    model = ilc.LinearModel(np.diag([0.5, 0.6]), np.eye(2), [[1, 0], [2, 0]], dt=1.0)
    with pytest.raises(ilc.ModelError, match=r"y0 \(output 0, r=1\), y1 \(output 1, r=1\)"):
        ilc.GradientILC(model)
    for make in (
        lambda: ilc.OptimalGainGradientILC(model, 1e-3),
        lambda: ilc.ConstrainedNormOptimalILC(model, 1.0, 1.0, bounds=ilc.Bounds(u_max=1.0)),
        lambda: ilc.ProjectedGradientILC(model, bounds=ilc.Bounds(u_max=1.0)),
    ):
        with pytest.raises(ilc.ModelError, match="steered independently"):
            make()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ilc.GradientILC(model, allow_singular=True)
    assert len(caught) == 1 and issubclass(caught[0].category, ilc.ILCWarning)


@pytest.mark.parametrize(
    "make",
    [
        lambda m: ilc.GradientILC(m),
        lambda m: ilc.OptimalGainGradientILC(m, 1e-6),
        lambda m: ilc.NormOptimalILC(m, 1.0, 1e-2, method="lifted"),
        lambda m: ilc.NormOptimalILC(m, 1.0, 1e-2, method="riccati"),
        lambda m: ilc.ConstrainedNormOptimalILC(m, 1.0, 1e-2, bounds=ilc.Bounds(u_max=50.0)),
        lambda m: ilc.ProjectedGradientILC(m, bounds=ilc.Bounds(u_max=50.0)),
        lambda m: ilc.CustomCostILC(m, custom_cost),
    ],
    ids=["gradient", "optimal_gain", "norm_lifted", "norm_riccati", "constrained", "projected",
         "custom"],
)  # fmt: skip
def test_every_law_predicts_with_the_per_channel_g(plant_model, rng, make):
    """Each law's predicted error is ‖e − G Δu‖ with the per-channel dense G."""
    law = make(plant_model)
    G = dense_reference(plant_model, N)
    u, e = rng.standard_normal((2, N)), rng.standard_normal((2, N))
    res = law.update(u, e, y=np.zeros((2, N)), signals={})
    predicted = to_lifted(e) - G @ to_lifted(res.u - u)
    assert res.predicted_error_norm == pytest.approx(np.linalg.norm(predicted), rel=1e-9)
    assert res.predicted_error_norm < np.linalg.norm(e)


def custom_cost(e, u, u_prev):
    import casadi as ca

    return ca.sumsqr(e) + 1e-2 * ca.sumsqr(u - u_prev)


def test_norm_optimal_riccati_equals_lifted_for_time_varying_per_channel(plant_model, rng):
    model = time_varying(plant_model, N + 2)
    e = rng.standard_normal((2, N))
    u = np.zeros((2, N))
    lifted = ilc.NormOptimalILC(model, 2.0, 0.1, method="lifted").update(u, e)
    riccati = ilc.NormOptimalILC(model, 2.0, 0.1, method="riccati").update(u, e)
    np.testing.assert_allclose(riccati.u, lifted.u, atol=1e-10)


def test_history_keeps_each_channels_times(plant_model, rng, tmp_path):
    reference = rng.standard_normal((2, N))
    history = ilc.run_trials(
        ilc.LinearPlant(plant_model), ilc.GradientILC(plant_model), reference, 3
    )
    assert history.relative_degree == (1, 2) and history.relative_degrees == (1, 2)
    np.testing.assert_allclose(history.sample_times(channel=0), 0.1 * np.arange(1, N + 1))
    np.testing.assert_allclose(history.sample_times(channel=1), 0.1 * np.arange(2, N + 2))
    with pytest.raises(ilc.DimensionError, match="channel"):
        history.time
    loaded = ilc.History.load(history.save(tmp_path / "h.npz"))
    assert loaded.relative_degree == (1, 2)
    np.testing.assert_array_equal(loaded.outputs, history.outputs)
    history.plot_tracking()  # one time axis per panel


def test_run_trials_refuses_a_model_whose_delays_differ_from_the_plant(plant_model, rng):
    law = ilc.GradientILC(ilc.LinearModel(A, B, C, dt=0.1, relative_degree=(1, 3)))
    with pytest.raises(ilc.DimensionError, match=r"\(1, 2\).*\(1, 3\)"):
        ilc.run_trials(ilc.LinearPlant(plant_model), law, np.zeros((2, N)), 2)

"""LinearModel: discretisation, relative degree, Markov parameters, simulation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import cont2discrete

from ilc_opt import (
    DimensionError,
    LinearModel,
    ModelError,
    NonFiniteError,
    ParameterError,
    lifted_matrix,
)

H = 0.02  # s
INERTIA = 10.7e-3  # kg m², Hummingbird Ixx


def double_integrator(inertia: float = INERTIA) -> LinearModel:
    """``θ'' = τ / I``, output ``θ``."""
    return LinearModel([[0, 1], [0, 0]], [[0], [1 / inertia]], [[1, 0]])


def euler(model: LinearModel, h: float) -> LinearModel:
    """Forward-Euler discretisation ``A = I + h Ac``, ``B = h Bc``."""
    n = model.n_states
    return LinearModel(np.eye(n) + h * model.A, h * model.B, model.C, model.D, h)


# -- discretisation -----------------------------------------------------------------------
def test_discretize_matches_scipy_cont2discrete(rng):
    n, m, p = 4, 2, 3
    A = rng.standard_normal((n, n))
    B = rng.standard_normal((n, m))
    C = rng.standard_normal((p, n))
    D = rng.standard_normal((p, m))
    dt = 0.07
    Ad, Bd, Cd, Dd, _ = cont2discrete((A, B, C, D), dt, method="zoh")
    disc = LinearModel(A, B, C, D).discretize(dt)
    assert disc.dt == dt and disc.is_discrete
    np.testing.assert_allclose(disc.A, Ad, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(disc.B, Bd, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(disc.C, Cd)
    np.testing.assert_allclose(disc.D, Dd)


def test_discretize_double_integrator_analytic():
    disc = double_integrator(1.0).discretize(H)
    np.testing.assert_allclose(disc.A, [[1, H], [0, 1]], rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(disc.B, [[H**2 / 2], [H]], rtol=1e-12)


def test_discretize_keeps_names():
    cont = LinearModel(
        [[-1.0]], [[1.0]], [[2.0]], state_names=["v"], input_names=["f"], output_names=["w"]
    )
    disc = cont.discretize(0.5)
    assert (disc.state_names, disc.input_names, disc.output_names) == (("v",), ("f",), ("w",))
    np.testing.assert_allclose(disc.A, [[np.exp(-0.5)]])
    np.testing.assert_allclose(disc.B, [[1 - np.exp(-0.5)]])


def test_discretize_rejects_discrete_and_bad_dt():
    disc = double_integrator().discretize(H)
    with pytest.raises(ModelError, match="already discrete"):
        disc.discretize(H)
    for bad in (0.0, -0.1, np.inf, np.nan, "x"):
        with pytest.raises(ParameterError, match="dt"):
            double_integrator().discretize(bad)


# -- relative degree ---------------------------------------------------------------------
def test_relative_degree_one_for_zoh_double_integrator():
    disc = double_integrator().discretize(H)
    assert disc.relative_degree == 1
    h = disc.markov_parameters(3)
    np.testing.assert_allclose(h[1], [[H**2 / (2 * INERTIA)]], rtol=1e-12)


def test_relative_degree_two_for_euler_double_integrator():
    disc = euler(double_integrator(), H)
    assert disc.relative_degree == 2
    h = disc.markov_parameters(4)
    assert h[1][0, 0] == 0.0  # CB = 0 exactly (correction 4)
    np.testing.assert_allclose(h[2], [[H**2 / INERTIA]], rtol=1e-12)


def test_relative_degree_three_for_euler_triple_integrator():
    triple = LinearModel(np.diag([1.0, 1.0], k=1), [[0], [0], [1]], [[1, 0, 0]])
    disc = euler(triple, H)
    assert disc.relative_degree == 3
    np.testing.assert_allclose(disc.markov_parameters(4)[3], [[H**3]], rtol=1e-12)
    # ZOH of the same plant: CB = h³/6 ≠ 0, so r = 1.
    assert triple.discretize(H).relative_degree == 1


def test_relative_degree_zero_with_feedthrough():
    disc = LinearModel([[0.5]], [[1.0]], [[1.0]], [[0.1]], dt=H)
    assert disc.relative_degree == 0


def test_relative_degree_mimo_per_channel(make_model):
    assert make_model(5, 3, 2, relative_degree=0).relative_degree == 0
    assert make_model(5, 3, 2, relative_degree=1).relative_degree == 1
    assert make_model(5, 3, 2, relative_degree=2).relative_degree == 2
    assert make_model(5, 3, 2, relative_degree=2).relative_degrees == (2, 2)
    # Output 0 reads x0 (driven directly: r = 1), output 1 reads x1, which only
    # x0 drives (r = 2): one delay per channel, and the tuple where they differ.
    A = np.array([[0.5, 0.0, 0.0], [1.0, 0.4, 0.0], [0.0, 0.0, 0.3]])
    B = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    model = LinearModel(A, B, C, dt=1.0)
    assert model.relative_degrees == (1, 2) and model.relative_degree == (1, 2)
    # An output that no input reaches is named.
    C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    with pytest.raises(ModelError, match=r"y1 \(output 1\)"):
        LinearModel(A, B, C, dt=1.0).relative_degrees


def test_relative_degree_of_an_unreachable_output_raises():
    # The input drives x2 only, the output reads x1, and x2 never reaches x1.
    disc = LinearModel(np.diag([0.5, 0.5]), [[0], [1]], [[1, 0]], dt=1.0)
    with pytest.raises(ModelError, match="Markov"):
        disc.relative_degree


# -- Markov parameters ------------------------------------------------------------------
def test_markov_parameters_are_the_impulse_response(make_model, numpy_sim):
    model = make_model(4, 2, 3, relative_degree=0)
    count = 8
    h = model.markov_parameters(count)
    assert h.shape == (count, 3, 2)
    for j in range(model.n_inputs):
        impulse = np.zeros((model.n_inputs, count))
        impulse[j, 0] = 1.0
        y = numpy_sim(model.A, model.B, model.C, model.D, impulse)
        np.testing.assert_allclose(h[:, :, j], y.T, rtol=1e-12, atol=1e-14)
        _, y_model = model.simulate(impulse)
        np.testing.assert_allclose(y_model, y, rtol=1e-12, atol=1e-14)


def test_markov_parameters_count_validated():
    with pytest.raises(ParameterError, match="count"):
        double_integrator().discretize(H).markov_parameters(0)


# -- construction -------------------------------------------------------------------------
class _StateSpace:
    """A duck-typed python-control ``StateSpace`` look-alike."""

    def __init__(self, dt, labels: bool = False):
        self.A = np.array([[0.0, 1.0], [-2.0, -0.5]])
        self.B = np.array([[0.0], [1.0]])
        self.C = np.array([[1.0, 0.0]])
        self.D = np.array([[0.0]])
        self.dt = dt
        if labels:
            self.state_labels = ["pos", "vel"]
            self.input_labels = ["force"]
            self.output_labels = ["position"]


def test_from_statespace_continuous_and_discrete():
    cont = LinearModel.from_statespace(_StateSpace(0))
    assert not cont.is_discrete and cont.dt is None
    np.testing.assert_array_equal(cont.A, _StateSpace(0).A)
    disc = LinearModel.from_statespace(_StateSpace(0.05, labels=True))
    assert disc.is_discrete and disc.dt == 0.05
    assert disc.state_names == ("pos", "vel")
    assert disc.input_names == ("force",)
    assert disc.output_names == ("position",)
    obj = _StateSpace(0)
    del obj.dt
    assert not LinearModel.from_statespace(obj).is_discrete


def test_from_statespace_rejects_unspecified_sample_time_and_non_systems():
    with pytest.raises(ModelError, match="dt=True"):
        LinearModel.from_statespace(_StateSpace(True))
    with pytest.raises(ModelError, match="A, B, C, D"):
        LinearModel.from_statespace(object())


# -- simulation ------------------------------------------------------------------------
def test_simulate_matches_numpy_loop(make_model, rng, numpy_sim):
    model = make_model(5, 3, 2, relative_degree=0)
    u = rng.standard_normal((3, 40))
    x0 = rng.standard_normal(5)
    x, y = model.simulate(u, x0)
    assert x.shape == (5, 41) and y.shape == (2, 40)
    np.testing.assert_allclose(y, numpy_sim(model.A, model.B, model.C, model.D, u, x0), rtol=1e-11)
    x_ref = [x0]
    for t in range(40):
        x_ref.append(model.A @ x_ref[-1] + model.B @ u[:, t])
    np.testing.assert_allclose(x, np.array(x_ref).T, rtol=1e-11, atol=1e-13)


def test_simulate_mx_path_for_large_state_dimension(make_model, rng, numpy_sim):
    model = make_model(45, 2, 2)  # above the SX/MX switch of the compiled sweep
    u = rng.standard_normal((2, 15))
    _, y = model.simulate(u)
    np.testing.assert_allclose(y, numpy_sim(model.A, model.B, model.C, model.D, u), rtol=1e-10)


def test_simulate_rejects_continuous_models_and_bad_shapes(mimo_model):
    with pytest.raises(ModelError, match="discrete"):
        double_integrator().simulate(np.zeros((1, 5)))
    with pytest.raises(DimensionError, match="u"):
        mimo_model.simulate(np.zeros((2, 5)))
    with pytest.raises(DimensionError, match="x0"):
        mimo_model.simulate(np.zeros((3, 5)), x0=np.zeros(4))
    with pytest.raises(NonFiniteError):
        mimo_model.simulate(np.full((3, 5), np.nan))


# -- validation --------------------------------------------------------------------------
def test_constructor_validation():
    with pytest.raises(DimensionError, match="A"):
        LinearModel(np.ones((2, 3)), np.ones((2, 1)), np.ones((1, 2)))
    with pytest.raises(DimensionError, match="C"):
        LinearModel(np.eye(2), np.ones((2, 1)), np.ones((1, 3)))
    with pytest.raises(NonFiniteError, match="A"):
        LinearModel([[np.inf]], [[1.0]], [[1.0]])
    with pytest.raises(ParameterError, match="dt"):
        LinearModel([[1.0]], [[1.0]], [[1.0]], dt=0)
    with pytest.raises(ParameterError, match="dt"):
        LinearModel([[1.0]], [[1.0]], [[1.0]], dt=-0.1)
    with pytest.raises(DimensionError, match="input_names"):
        LinearModel([[1.0]], [[1.0]], [[1.0]], input_names=["a", "b"])


def test_matrices_are_read_only(mimo_model):
    with pytest.raises(ValueError, match="read-only"):
        mimo_model.A[0, 0] = 1.0


def test_b_with_wrong_number_of_rows_raises():
    with pytest.raises(DimensionError, match="B"):
        LinearModel(np.eye(2), np.ones((4, 1)), [[1.0, 0.0]])


def test_d_with_wrong_shape_raises():
    with pytest.raises(DimensionError, match="D"):
        LinearModel(np.eye(2), np.ones((2, 2)), [[1.0, 0.0]], D=np.ones((2, 1)))


def test_b_of_incompatible_size_raises_dimension_error():
    with pytest.raises(DimensionError, match="B"):
        LinearModel(np.eye(2), np.ones((3, 1)), [[1.0, 0.0]])


def test_one_dimensional_b_is_a_column():
    model = LinearModel(np.eye(2), [0.0, 1.0], [[1.0, 0.0]], dt=1.0)
    assert model.B.shape == (2, 1)
    np.testing.assert_array_equal(model.B[:, 0], [0.0, 1.0])


# -- relative degree: invariant, relative threshold, override ------------------------------
def test_rounding_level_feedthrough_is_not_relative_degree_zero():
    """Regression: D = 1e-18 on a plant of relative degree 2 was taken as r = 0 (cond 8.5e19)."""
    A, B, C = [[1.0, 1.0], [0.0, 1.0]], [[0.0], [1.0]], [[1.0, 0.0]]
    model = LinearModel(A, B, C, [[1e-18]], dt=1.0)
    assert model.relative_degree == 2
    assert np.linalg.cond(lifted_matrix(model, 20)) < 1e6


def test_badly_scaled_model_keeps_its_relative_degree():
    """Regression: valid but badly scaled coordinates raised "every Markov parameter is zero"."""
    model = LinearModel([[0.5, 2e4], [5e-7, 0.5]], [[1], [0]], [[0, 1]], dt=1.0)
    assert model.relative_degree == 2
    # the same system in the coordinates T = diag(1, 2e4)
    rescaled = LinearModel([[0.5, 1.0], [1e-2, 0.5]], [[1], [0]], [[0, 5e-5]], dt=1.0)
    assert rescaled.relative_degree == 2
    np.testing.assert_allclose(model.markov_parameters(6), rescaled.markov_parameters(6))


def structured_model(rng, degrees, n=6, m=2):
    """A random stable model whose output i has relative degree degrees[i]: a chain of
    states x0 → x1 → ... with the inputs entering x0 (and D for r = 0)."""
    A = np.diag(rng.uniform(0.2, 0.8, n)) + np.diag(rng.uniform(0.5, 1.5, n - 1), -1)
    B = np.zeros((n, m))
    B[0] = rng.uniform(0.5, 1.5, m)
    C = np.zeros((len(degrees), n))
    D = np.zeros((len(degrees), m))
    for i, r in enumerate(degrees):
        if r == 0:
            D[i] = rng.uniform(0.5, 1.5, m)
        else:
            C[i, r - 1] = rng.uniform(0.5, 1.5)
    return LinearModel(A, B, C, D, dt=0.1)


@pytest.mark.parametrize("degrees", [(1,), (2,), (3,), (0, 2), (1, 3), (2, 1, 0)])
def test_relative_degree_is_invariant_under_state_transformations(rng, degrees):
    """T A T⁻¹, T B, C T⁻¹ with condition numbers up to 1e10.

    T = S Q with Q random orthogonal and S a diagonal of powers of two spread over
    ten decades (T⁻¹ = Qᵀ S⁻¹): scaling by powers of two commutes with rounding, so
    the transformed model's Markov parameters, computed in its own badly scaled
    coordinates, are those of a rounding-level perturbation of the model, and every
    κ(T) is a fair test. A dense T = Q₁ S Q₂ rounds T A T⁻¹ at eps κ(T)² in the
    original coordinates (a different model once that reaches the 1e-8 threshold),
    so it is a fair test only up to κ ≈ 1e4; both are checked.
    """
    model = structured_model(rng, degrees)
    assert model.relative_degrees == degrees
    n = model.n_states
    for kappa in (1e2, 1e4, 1e7, 1e10):
        Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
        exps = rng.permutation(np.round(np.linspace(0, np.log2(kappa), n)))
        transforms = [(np.diag(2.0**exps) @ Q, Q.T @ np.diag(2.0**-exps))]
        if kappa <= 1e4:
            Q2, _ = np.linalg.qr(rng.standard_normal((n, n)))
            T = Q @ np.diag(np.logspace(0, np.log10(kappa), n)) @ Q2
            transforms.append((T, np.linalg.inv(T)))
        for T, Ti in transforms:
            assert np.linalg.cond(T) == pytest.approx(kappa, rel=0.5)
            moved = LinearModel(T @ model.A @ Ti, T @ model.B, model.C @ Ti, model.D, dt=0.1)
            assert moved.relative_degrees == degrees, (kappa, np.linalg.cond(T))
            # the old test, ‖h_k‖ against 1e-10 ‖C‖ ‖A‖^(k-1) ‖B‖, is not invariant:
            # the norms of the transformed matrices grow with κ.


def test_relative_degree_override():
    A = np.diag([0.5, 0.4, 0.3]) + np.diag([1.0, 1.0], -1)
    model = LinearModel(A, [[1.0], [0], [0]], [[1e-6, 0, 1.0]], dt=1.0)
    assert model.relative_degree == 1  # a small CB, but above the relative threshold
    trusted = LinearModel(A, [[1.0], [0], [0]], [[1e-6, 0, 1.0]], dt=1.0, relative_degree=3)
    assert trusted.relative_degree == 3 and trusted.relative_degrees == (3,)
    with pytest.raises(ParameterError, match="at most 3"):
        LinearModel(A, [[1.0], [0], [0]], [[0, 0, 1.0]], dt=1.0, relative_degree=4)
    with pytest.raises(DimensionError, match="one relative degree per output"):
        LinearModel(A, [[1.0], [0], [0]], [[0, 0, 1.0]], dt=1.0, relative_degree=(1, 2))
    for bad in (-1, 1.5, True, "2"):
        with pytest.raises(ParameterError, match="relative_degree"):
            LinearModel(A, [[1.0], [0], [0]], [[0, 0, 1.0]], dt=1.0, relative_degree=bad)
    with pytest.raises(ModelError, match="discrete"):
        LinearModel(A, [[1.0], [0], [0]], [[0, 0, 1.0]], relative_degree=1)

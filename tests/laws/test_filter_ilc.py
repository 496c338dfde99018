"""FilterILC / PDTypeILC against P-type, dense lifted algebra and direct transfer functions."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from ilc_opt import (
    ArgumentError,
    ButterworthQ,
    DimensionError,
    FilterILC,
    GradientILC,
    LinearModel,
    LinearPlant,
    ModelError,
    ParameterError,
    PDTypeILC,
    PTypeILC,
    QFiltered,
    lifted_matrix,
    make_law,
    run_trials,
)
from ilc_opt.laws.filter import model_inverse
from ilc_opt.models import double_mass_servo as servo

N = 40


def toeplitz_of(model: LinearModel, N: int) -> np.ndarray:
    """Dense lifted matrix of a filter run from rest: block (i, j) = h_(i-j), h_0 = D."""
    h = model.markov_parameters(N)
    p, m = h.shape[1:]
    T = np.zeros((N * p, N * m))
    for i in range(N):
        for j in range(i + 1):
            T[i * p : (i + 1) * p, j * m : (j + 1) * m] = h[i - j]
    return T


def lifted(v: np.ndarray) -> np.ndarray:
    return v.T.reshape(-1)


def unlifted(v: np.ndarray, channels: int) -> np.ndarray:
    return v.reshape(-1, channels).T


@pytest.mark.parametrize("gain", [0.4, "matrix"])
def test_gain_lead_zero_is_ptype_bit_for_bit(square_model, rng, gain):
    L = rng.standard_normal((2, 2)) * 0.3 if gain == "matrix" else gain
    plant = LinearPlant(square_model, offset=rng.standard_normal((2, N)))
    reference = rng.standard_normal((2, N))
    a = run_trials(plant, FilterILC(L), reference, 6)
    b = run_trials(plant, PTypeILC(L), reference, 6)
    assert np.array_equal(a.inputs, b.inputs) and np.array_equal(a.errors, b.errors)


def test_causal_filter_update_is_the_dense_lifted_product(mimo_model, make_model, rng):
    # L from the p = 2 errors to the m = 3 inputs, with a feed-through (h_0 = D ≠ 0)
    Lf = make_model(3, 2, 3, relative_degree=0)
    u, e = rng.standard_normal((3, N)), rng.standard_normal((2, N))
    got = FilterILC(Lf).update(u, e).u
    expected = u + unlifted(toeplitz_of(Lf, N) @ lifted(e), 3)
    np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-12)
    # lead 2: L's response moved two samples earlier, the error beyond the trial taken as zero
    padded = np.concatenate([e, np.zeros((2, 2))], axis=1)
    full = unlifted(toeplitz_of(Lf, N + 2) @ lifted(padded), 3)
    led = FilterILC(Lf, lead=2).update(u, e).u
    np.testing.assert_allclose(led, u + full[:, 2:], rtol=1e-10, atol=1e-12)


def test_gain_lead_shifts_and_zero_pads(rng):
    u, e = rng.standard_normal((1, N)), rng.standard_normal((1, N))
    got = FilterILC(0.5, lead=3).update(u, e).u
    expected = u.copy()
    expected[:, : N - 3] += 0.5 * e[:, 3:]
    np.testing.assert_array_equal(got, expected)


def test_lti_q_is_forward_backward_from_rest(make_model, rng):
    Qf = make_model(2, 1, 1, relative_degree=0)
    T = toeplitz_of(Qf, N)
    u, e = rng.standard_normal((2, N)), np.zeros((2, N))
    got = FilterILC(0.0, Q=Qf).update(u, e).u  # SISO Q on every channel
    expected = np.vstack([T.T @ (T @ row) for row in u])  # lifted: T_Qᵀ T_Q, symmetric
    np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-12)
    # and it is scipy's forward-backward from rest: lfilter, reverse, lfilter, reverse
    b, a = scipy.signal.ss2tf(Qf.A, Qf.B, Qf.C, Qf.D)
    once = scipy.signal.lfilter(b[0], a, u, axis=1)
    twice = scipy.signal.lfilter(b[0], a, once[:, ::-1], axis=1)[:, ::-1]
    np.testing.assert_allclose(got, twice, rtol=1e-9, atol=1e-12)


def test_butterworth_spec_is_that_of_qfiltered(square_model, rng):
    u, e = rng.standard_normal((2, N)), rng.standard_normal((2, N))
    spec = {"cutoff": 1.0, "dt": square_model.dt, "order": 2}
    ours = FilterILC(0.3, Q=spec).update(u, e).u
    theirs = QFiltered(PTypeILC(0.3), 1.0, square_model.dt, 2).update(u, e).u
    np.testing.assert_array_equal(ours, theirs)
    np.testing.assert_array_equal(FilterILC(0.3, Q=ButterworthQ(**spec)).update(u, e).u, ours)


def test_inverse_with_lead_one_halves_the_error_every_trial():
    a, b, dt = 0.9, 0.5, 0.1
    G = LinearModel([[a]], [[b]], [[1.0]], None, dt)  # y(t+1) = a y(t) + b u(t): r = 1
    # On the ILC grid G is b / (1 − a q⁻¹); L = 0.5 q⁻¹ G⁻¹ = 0.5 (q⁻¹ − a q⁻²) / b, lead 1.
    L = LinearModel([[0, 0], [1, 0]], [[1], [0]], [[0.5 / b, -0.5 * a / b]], [[0]], dt)
    reference = np.sin(np.arange(60) / 7.0)[None]
    norms = run_trials(LinearPlant(G), FilterILC(L, lead=1), reference, 8).error_norms
    np.testing.assert_allclose(norms[1:] / norms[:-1], 0.5, rtol=1e-9)


def test_frequency_check_matches_direct_transfer_functions():
    a, b, dt = 0.8, 0.3, 0.05
    G = LinearModel([[a]], [[b]], [[1.0]], None, dt)
    Lf = LinearModel([[0.5]], [[1.0]], [[0.2]], [[1.0]], dt)  # (1 + 0.2/(z − 0.5))
    Qf = LinearModel([[0.3]], [[0.7]], [[1.0]], None, dt)  # 0.7 / (z − 0.3)
    check = FilterILC(Lf, lead=2, Q=Qf).frequency_check(G, n=257)
    z = np.exp(1j * check.omega)
    g_grid = z * b / (z - a)  # the ILC grid: z^r G(z), r = 1
    l_tf = 1 + 0.2 / (z - 0.5)
    q = np.abs(0.7 / (z - 0.3)) ** 2  # forwards and backwards
    expected = np.abs(q * (1 - z**2 * l_tf * g_grid))
    np.testing.assert_allclose(check.magnitude, expected, rtol=1e-12)
    assert check.max == pytest.approx(expected.max(), rel=1e-12)
    np.testing.assert_allclose(check.frequencies, check.omega / (2 * np.pi * dt))
    # Butterworth Q: |H|² from scipy's freqz
    bw = FilterILC(0.5, Q={"cutoff": 2.0, "dt": dt}).frequency_check(G, n=129)
    bb, aa = scipy.signal.butter(2, 2.0 / (0.5 / dt))
    h = scipy.signal.freqz(bb, aa, worN=bw.omega)[1]
    z = np.exp(1j * bw.omega)
    np.testing.assert_allclose(bw.magnitude, np.abs(h) ** 2 * np.abs(1 - 0.5 * z * b / (z - a)))


def test_frequency_check_mimo_is_the_largest_singular_value(square_model, rng):
    L = rng.standard_normal((2, 2))
    check = FilterILC(L, lead=1).frequency_check(square_model, n=33)
    A, B, C, D = square_model.A, square_model.B, square_model.C, square_model.D
    for w, got in zip(check.omega, check.magnitude, strict=True):
        z = np.exp(1j * w)
        Gz = z * (C @ np.linalg.solve(z * np.eye(4) - A, B) + D)
        assert got == pytest.approx(np.linalg.norm(np.eye(2) - z * L @ Gz, 2), rel=1e-10)


def test_frequency_check_is_the_long_trial_norm_of_the_lifted_iteration(make_model):
    # Lifted, u_{k+1} − u_∞ = (I − T_L G)(u_k − u_∞): a Toeplitz matrix whose 2-norm never
    # exceeds the sup of its symbol and tends to it as N grows (finite Toeplitz sections).
    G, Lf = make_model(3, 1, 1), make_model(2, 1, 1, relative_degree=0)
    check = FilterILC(Lf).frequency_check(G, n=4096)
    for n_samples in (50, 400):
        M = np.eye(n_samples) - toeplitz_of(Lf, n_samples) @ lifted_matrix(G, n_samples)
        norm = np.linalg.norm(M, 2)
        assert norm <= check.max * (1 + 1e-9)
    assert norm >= 0.98 * check.max


def test_pd_type_is_kp_plus_a_difference_quotient(rng):
    dt = 0.02
    u, e = rng.standard_normal((2, N)), rng.standard_normal((2, N))
    got = PDTypeILC(0.7, 0.01, dt=dt).update(u, e).u
    diff = np.diff(e, axis=1, prepend=0.0) / dt  # e(−1) = 0
    np.testing.assert_allclose(got, u + 0.7 * e + 0.01 * diff, rtol=1e-10, atol=1e-12)
    kp, kd = rng.standard_normal((2, 2)), rng.standard_normal((2, 2))
    got = PDTypeILC(kp, kd, dt=dt).update(u, e).u
    np.testing.assert_allclose(got, u + kp @ e + kd @ diff, rtol=1e-10, atol=1e-11)


def test_registry_builds_the_new_laws(square_model):
    law = make_law("filter", None, L=0.5, lead=1, Q={"cutoff": 1.0, "dt": 0.1})
    assert isinstance(law, FilterILC) and law.lead == 1 and isinstance(law.Q, ButterworthQ)
    assert isinstance(make_law("pd_type", None, kp=0.5, kd=0.1, dt=0.1), PDTypeILC)


def test_bad_filters_are_refused(square_model):
    with pytest.raises(ParameterError, match="lead: expected a non-negative integer"):
        FilterILC(0.5, lead=-1)
    with pytest.raises(ModelError, match="expected a discrete filter"):
        FilterILC(LinearModel([[-1.0]], [[1.0]], [[1.0]]))
    with pytest.raises(ModelError, match="Q: expected the sample time of L"):
        FilterILC(LinearModel([[0.5]], [[1.0]], [[1.0]], None, 0.1), Q={"cutoff": 1, "dt": 0.2})
    with pytest.raises(ParameterError, match="Q: expected a Butterworth specification"):
        FilterILC(0.5, Q={"cutoff": 1.0})
    with pytest.raises(ModelError, match="expected a scalar, a gain matrix or a discrete LTI"):
        FilterILC(0.5, Q="lowpass")
    with pytest.raises(ModelError, match=r"its filters have dt=0\.5"):
        FilterILC(LinearModel([[0.5]], [[1.0]], [[1.0]], None, 0.5)).frequency_check(square_model)
    with pytest.raises(DimensionError, match="from the model's 2 outputs to its 2 inputs"):
        FilterILC(np.ones((3, 2))).frequency_check(square_model)
    with pytest.raises(ModelError, match="its filters have dt"):
        Lf = LinearModel([[0.5]], [[1.0]], [[1.0]], None, 0.5)
        run_trials(LinearPlant(square_model), FilterILC(Lf), np.zeros((2, 5)), 2)


def test_python_control_filters_are_taken(square_model):
    control = pytest.importorskip("control")
    tf = control.tf([1.0, -0.5], [1.0, 0.0], 0.1)  # (z − 0.5)/z = 1 − 0.5 q⁻¹
    e = np.arange(1.0, 6.0)[None]
    got = FilterILC(tf).update(np.zeros((1, 5)), e).u
    np.testing.assert_allclose(got, e - 0.5 * np.concatenate([[[0.0]], e[:, :-1]], axis=1))
    ss = control.ss(tf)
    np.testing.assert_allclose(FilterILC(ss).update(np.zeros((1, 5)), e).u, got)


def test_plot_frequency_check_draws_the_limit(square_model):
    import matplotlib

    matplotlib.use("Agg")
    ax = PTypeILC(0.1).plot_frequency_check(square_model, n=64)
    assert any(np.allclose(line.get_ydata(), 1.0) for line in ax.get_lines())


def test_gradient_is_unaffected(square_model):  # the shared ButterworthQ keeps QFiltered's names
    q = QFiltered(GradientILC(square_model), 1.0, square_model.dt)
    assert (q.cutoff, q.order, q.name) == (1.0, 2, "gradient_q")


# the degree-2 model has a zero outside the unit circle (−1.27): its inverse is unstable and
# model_inverse warns, but N = 40 samples are too few for it to grow past the arithmetic
@pytest.mark.filterwarnings("ignore::ilc_opt.UnstableFilterWarning")
@pytest.mark.parametrize("degree", [1, 2])
def test_model_inverse_contracts_a_mimo_error_by_one_minus_the_gain(make_model, rng, degree):
    model = make_model(5, 2, 2, relative_degree=degree)
    plant = LinearPlant(model, offset=rng.standard_normal((2, N)))
    reference = rng.standard_normal((2, N))
    law = FilterILC(model_inverse(model, 0.3))
    norms = run_trials(plant, law, reference, 6).error_norms
    np.testing.assert_allclose(norms[1:] / norms[:-1], 0.7, rtol=1e-8)
    np.testing.assert_allclose(law.frequency_check(model, n=64).magnitude, 0.7, rtol=1e-8)


# -- the order of Q's two passes -------------------------------------------------------
def test_backward_forward_q_is_scipy_over_the_reversed_signal_first(make_model, rng):
    """``q_order="backward-forward"``: lfilter over the reversed signal, reversed back, then
    lfilter forwards (IterativeLearningControl2.jl's ``lsim_zerophase``); lifted ``T_Q T_Qᵀ``.
    With a strictly proper Q it differs from the default order near the ends only."""
    Qf = make_model(2, 1, 1, radius=0.5)  # strictly proper (h_0 = 0), fast decay
    T = toeplitz_of(Qf, N)
    u, e = rng.standard_normal((2, N)), np.zeros((2, N))
    got = FilterILC(0.0, Q=Qf, q_order="backward-forward").update(u, e).u
    b, a = scipy.signal.ss2tf(Qf.A, Qf.B, Qf.C, Qf.D)
    backward = scipy.signal.lfilter(b[0], a, u[:, ::-1], axis=1)[:, ::-1]
    np.testing.assert_allclose(got, scipy.signal.lfilter(b[0], a, backward, axis=1), atol=1e-12)
    np.testing.assert_allclose(got, np.vstack([T @ (T.T @ row) for row in u]), atol=1e-12)
    default = FilterILC(0.0, Q=Qf).update(u, e).u
    assert np.abs(got - default).max() > 1e-3  # the two orders differ ...
    middle = slice(N // 2 - 2, N // 2 + 2)  # ... at the ends (the Markov parameters decay)
    assert np.abs(got - default)[:, middle].max() < 1e-3 * np.abs(got - default).max()


def test_backward_forward_mimo_q_is_t_q_t_q_transposed(make_model, rng):
    Qf = make_model(3, 2, 2, relative_degree=0)
    T = toeplitz_of(Qf, N)
    u = rng.standard_normal((2, N))
    got = FilterILC(np.eye(2), Q=Qf, q_order="backward-forward").update(u, np.zeros((2, N))).u
    np.testing.assert_allclose(lifted(got), T @ (T.T @ lifted(u)), rtol=1e-10, atol=1e-12)
    fb = FilterILC(np.eye(2), Q=Qf).update(u, np.zeros((2, N))).u
    np.testing.assert_allclose(lifted(fb), T.T @ (T @ lifted(u)), rtol=1e-10, atol=1e-12)


def test_frequency_check_of_a_backward_forward_mimo_q_is_h_h_conjugate(square_model, rng):
    """Its symbol is ``H Hᴴ`` (``T_Q T_Qᵀ``), the default's ``Hᴴ H``; they differ for a
    MIMO Q that is not normal."""
    Qf = LinearModel([[0.5, 0.2], [0.0, 0.3]], [[1.0, 0.4], [0.0, 1.0]], np.eye(2), None, 0.1)
    L = 0.3 * rng.standard_normal((2, 2))
    checks = {
        order: FilterILC(L, lead=1, Q=Qf, q_order=order).frequency_check(square_model, n=17)
        for order in ("forward-backward", "backward-forward")
    }
    A, B, C, D = square_model.A, square_model.B, square_model.C, square_model.D
    for i, w in enumerate(checks["forward-backward"].omega):
        z = np.exp(1j * w)
        H = np.linalg.solve(z * np.eye(2) - Qf.A, Qf.B)
        M = np.eye(2) - z * L @ (z * (C @ np.linalg.solve(z * np.eye(4) - A, B) + D))
        fb, bf = np.linalg.norm(H.conj().T @ H @ M, 2), np.linalg.norm(H @ H.conj().T @ M, 2)
        assert checks["forward-backward"].magnitude[i] == pytest.approx(fb, rel=1e-10)
        assert checks["backward-forward"].magnitude[i] == pytest.approx(bf, rel=1e-10)
    assert not np.allclose(
        checks["forward-backward"].magnitude, checks["backward-forward"].magnitude
    )


def test_backward_forward_butterworth_is_filtfilt_over_the_reversed_signal(rng):
    u, e = rng.standard_normal((2, N)), np.zeros((2, N))
    spec = {"cutoff": 1.0, "dt": 0.1, "order": 2}
    got = FilterILC(0.0, Q=spec, q_order="backward-forward").update(u, e).u
    bb, aa = scipy.signal.butter(2, 1.0 / (0.5 / 0.1))
    np.testing.assert_allclose(got, scipy.signal.filtfilt(bb, aa, u[:, ::-1], axis=1)[:, ::-1])


@pytest.mark.parametrize("bad", ["backward", "Forward-Backward", None, 1])
def test_a_bad_q_order_is_refused_naming_both(bad):
    with pytest.raises(ArgumentError, match="'forward-backward' or 'backward-forward'"):
        FilterILC(0.5, q_order=bad)


def test_heuristic_ilc_reproduces_the_published_errors():
    """IterativeLearningControl2.jl's HeuristicILC example on the nominal double-mass servo:
    ``a ← Q(a + L e)`` at the reference, ``L = 0.5 Gr⁻¹``, ``Q`` the ZOH of ``1/(0.05 s + 1)``
    applied by ``lsim_zerophase``. Against a scipy emulation of the published procedure on
    its own 472-sample grid (``lsim_noncausal``: ``L z⁻¹`` from rest, the result moved one
    sample earlier; the reversed pass first), and the RMS errors of iterations 1-5 read
    from the published figure (its polyline against its tick marks, 5 digits)."""
    plant, model, target = servo.ilc_plant(at="reference")
    dt = servo.ServoSetup().dt
    Q = LinearModel([[-20.0]], [[20.0]], [[1.0]], None).discretize(dt)  # 1/(0.05 s + 1)
    law = FilterILC(model_inverse(model, 0.5), Q=Q, q_order="backward-forward")
    ours = [servo.rms(e) for e in run_trials(plant, law, target, 5).errors]
    # the emulation: Gr = c2d(feedback(P C)) from r to θm as a transfer function
    loop = servo.closed_loop()
    num, den = scipy.signal.ss2tf(loop.A, loop.B[:, 1:], loop.C, np.zeros((1, 1)))
    num = np.trim_zeros(num[0], "f")  # degree n - 1: one sample of delay
    pole = np.exp(-dt / 0.05)
    q_filter = ([0.0, 1.0 - pole], [1.0, -pole])
    r = servo.reference(dt)
    a, emulated = np.zeros_like(r), []
    for _ in range(5):
        e = r - scipy.signal.lfilter(np.r_[0.0, num], den, r + a)
        emulated.append(np.sqrt(np.mean(e**2)))
        w = scipy.signal.lfilter(0.5 * den, np.r_[num, 0.0], e)  # 0.5 Gr⁻¹ z⁻¹
        Le = np.r_[w[1:], w[-1]]  # moved one sample earlier, the last one kept
        x = scipy.signal.lfilter(*q_filter, (a + Le)[::-1])[::-1]
        a = scipy.signal.lfilter(*q_filter, x)
    np.testing.assert_allclose(ours, emulated, rtol=1e-6)  # the 6th-order TF route: ~1e-7
    published = [0.16050, 0.09310, 0.06600, 0.05632, 0.05303]
    np.testing.assert_allclose(ours, published, atol=6e-6)

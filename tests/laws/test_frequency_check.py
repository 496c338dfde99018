"""FilterILC.frequency_check: zero-state filters, the true peak of sharp resonances, stability.

The peaks are compared with independent computations: the closed form of a
second-order mode's peak, and a dense brute-force evaluation of the transfer
functions written out here (no state space, no optimiser) near the
resonances, refined twice around its best point.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from ilc_opt import (
    FilterILC,
    GradientILC,
    ILCWarning,
    LinearModel,
    LinearPlant,
    NonFiniteError,
    PTypeILC,
    UnstableFilterWarning,
    model_inverse,
    run_trials,
)
from ilc_opt.laws.lti import minimal

DT = 1e-3
GRID = np.linspace(0.0, np.pi, 2048)  # frequency_check's default grid
THETA = 0.5 * (GRID[700] + GRID[701])  # a resonance between two of its points


# -- independent references --------------------------------------------------------------
def mode(theta: float, zeta: float, peak: float):
    """A discrete second-order mode ``K / ((z − p)(z − p̄))``, ``p = ρ e^{jθ}``.

    ``ρ = e^{−ζθ/√(1−ζ²)}``.

    The poles are those of ``ω_n² / (s² + 2ζω_n s + ω_n²)`` sampled at ``ω_n dt = θ/√(1−ζ²)``.
    ``|e^{jω} − p|² |e^{jω} − p̄|²`` is the quadratic ``4ρ²c² − 4(1+ρ²)ρ cosθ c + (1+ρ²)² −
    4ρ² sin²θ`` in ``c = cos ω``, least ``sin²θ (1 − ρ²)²`` at ``c* = (1+ρ²) cosθ / (2ρ)``: the
    peak of ``|mode|`` is ``K / (sinθ (1 − ρ²))``, and ``K`` is chosen to make it ``peak``.
    Returns the realisation ``(A, B, C)``, the function ``z ↦ mode(z)`` and ``(ρ, K, c*)``.
    """
    rho = np.exp(-zeta * theta / np.sqrt(1 - zeta**2))
    K = peak * np.sin(theta) * (1 - rho**2)
    c, s = np.cos(theta), np.sin(theta)
    A = rho * np.array([[c, -s], [s, c]])
    B = np.array([[0.0], [1.0]])
    C = np.array([[-K / (rho * s), 0.0]])  # C adj(zI − A) B = K
    pole = rho * np.exp(1j * theta)

    def value(z):
        return K / ((z - pole) * (z - np.conj(pole)))

    return (A, B, C), value, (rho, K, (1 + rho**2) * c / (2 * rho))


def plant(zeta: float, theta: float = THETA, a: float = 0.9, peak: float = 0.9):
    """``G(z) = (1 − a)/(z − a) + mode(z)``: relative degree 1, and ``z G`` on the ILC grid."""
    (Am, Bm, Cm), value, _ = mode(theta, zeta, peak)
    A = np.block([[np.array([[a]]), np.zeros((1, 2))], [np.zeros((2, 1)), Am]])
    B = np.vstack([[[1.0]], Bm])
    C = np.hstack([[[1 - a]], Cm])

    def grid_tf(z):
        return z * ((1 - a) / (z - a) + value(z))

    return (A, B, C), grid_tf


def brute_sup(f, centres, widths, points=10**6):
    """``max f`` over ``[0, π]`` and ``±60 δ`` about each centre, refined twice about the best.

    ``f`` maps an array of frequencies to magnitudes.
    """
    best_w, best = 0.0, -np.inf
    windows = [(0.0, np.pi, 2 * 10**5)]
    windows += [(c - 60 * d, c + 60 * d, points) for c, d in zip(centres, widths, strict=True)]
    for lo, hi, k in windows:
        w = np.linspace(max(lo, 0.0), min(hi, np.pi), k)
        v = f(w)
        i = int(np.argmax(v))
        for _ in range(2):  # ± two spacings about the best point, 10⁴ points
            step = w[1] - w[0]
            w = np.linspace(w[i] - 2 * step, w[i] + 2 * step, 10**4)
            v = f(w)
            i = int(np.argmax(v))
        if v[i] > best:
            best_w, best = w[i], v[i]
    return best_w, best


def assert_is_the_sup(check, true):
    assert check.max >= true * (1 - 1e-6), (check.max, true)
    assert check.max <= true * (1 + 1e-9), (check.max, true)


# -- zero-state filters --------------------------------------------------------------
def test_every_zero_state_learning_filter_is_the_scalar_gain(rng):
    control = pytest.importorskip("control")
    G = LinearModel([[0.8]], [[0.3]], [[1.0]], None, DT)
    scalar = FilterILC(100.0).frequency_check(G, n=257)
    forms = [
        control.tf([100.0], [1], DT),
        control.ss([], [], [], [[100.0]], DT),
        LinearModel(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[100.0]], dt=DT),
    ]
    u, e = rng.standard_normal((1, 30)), rng.standard_normal((1, 30))
    for form in forms:
        law = FilterILC(form)
        check = law.frequency_check(G, n=257)
        np.testing.assert_array_equal(check.omega, scalar.omega)
        np.testing.assert_allclose(check.magnitude, scalar.magnitude, rtol=1e-14)
        assert check.max == pytest.approx(scalar.max, rel=1e-14)
        np.testing.assert_allclose(law.update(u, e).u, FilterILC(100.0).update(u, e).u)
    # |1 − 100 z·0.3/(z − 0.8)| written out
    z = np.exp(1j * scalar.omega)
    np.testing.assert_allclose(scalar.magnitude, np.abs(1 - 100 * z * 0.3 / (z - 0.8)))


def test_zero_state_mimo_gain_q_and_model(square_model, rng):
    control = pytest.importorskip("control")
    K = rng.standard_normal((2, 2)) * 0.3
    reference = FilterILC(K).frequency_check(square_model, n=129)
    for form in (control.ss(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)), K, 0.1),):
        got = FilterILC(form).frequency_check(square_model, n=129)
        np.testing.assert_allclose(got.magnitude, reference.magnitude, rtol=1e-13)
    # a static Q = 0.8 (a TF) scales |1 − L G| by |Q|² = 0.64, forwards and backwards
    G = LinearModel([[0.8]], [[0.3]], [[1.0]], None, 0.1)
    plain = FilterILC(0.5).frequency_check(G, n=129)
    q = FilterILC(0.5, Q=control.tf([0.8], [1], 0.1)).frequency_check(G, n=129)
    np.testing.assert_allclose(q.magnitude, 0.64 * plain.magnitude, rtol=1e-14)
    # a static plant, no states: |1 − 0.3 · 2| everywhere
    static = LinearModel(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[2.0]], dt=0.1)
    np.testing.assert_allclose(FilterILC(0.3).frequency_check(static, n=33).magnitude, 0.4)


def test_siso_filter_on_every_channel_of_a_mimo_model(square_model):
    Lf = LinearModel([[0.5]], [[1.0]], [[0.2]], [[1.0]], square_model.dt)  # 1 + 0.2/(z − 0.5)
    check = FilterILC(Lf, lead=1).frequency_check(square_model, n=65)
    A, B, C, D = square_model.A, square_model.B, square_model.C, square_model.D
    for w, got in zip(check.omega, check.magnitude, strict=True):
        z = np.exp(1j * w)
        Gz = z * (C @ np.linalg.solve(z * np.eye(4) - A, B) + D)
        expected = np.linalg.norm(np.eye(2) - z * (1 + 0.2 / (z - 0.5)) * Gz, 2)
        assert got == pytest.approx(expected, rel=1e-10)


# -- python-control models -------------------------------------------------------------
def test_frequency_check_and_model_inverse_take_python_control_models(rng):
    control = pytest.importorskip("control")
    Gd = control.c2d(control.tf([1.0], [1.0, 3.0, 2.0]), 0.01)
    as_model = LinearModel.from_statespace(Gd)
    for given in (Gd, control.ss(Gd)):
        ours = PTypeILC(30.0).frequency_check(given, n=257)
        ref = PTypeILC(30.0).frequency_check(as_model, n=257)
        np.testing.assert_allclose(ours.magnitude, ref.magnitude, rtol=1e-12)
        inverse = model_inverse(given, 0.5)
        reference = rng.standard_normal((1, 50))
        norms = run_trials(LinearPlant(as_model), FilterILC(inverse), reference, 5).error_norms
        np.testing.assert_allclose(norms[1:] / norms[:-1], 0.5, rtol=1e-8)


# -- the supremum ------------------------------------------------------------------------
def test_a_sharp_resonance_between_grid_points_is_found():
    # P-type with gain 1 converges on the smooth part (|1 − zG| ≤ 2a/(1+a) < 1) but a
    # ζ = 1e-5 mode of peak 0.9 between two grid points takes the supremum above 1.
    (A, B, C), grid_tf = plant(1e-5)
    check = PTypeILC(1.0).frequency_check(LinearModel(A, B, C, None, DT))
    w, true = brute_sup(lambda w: np.abs(1 - grid_tf(np.exp(1j * w))), [THETA], [1e-5 * THETA])
    assert true > 1.5
    assert_is_the_sup(check, true)
    assert not check.converges
    assert check.omega_peak == pytest.approx(w, abs=1e-3 * 1e-5 * THETA)
    assert check.frequency_peak == pytest.approx(check.omega_peak / (2 * np.pi * DT), rel=1e-12)
    assert "refined around" in check.method and "Brent" in check.method
    i = np.searchsorted(check.searched_omega, check.omega_peak)
    assert check.searched_magnitude[i] == check.max  # the peak is among the points searched
    assert check.magnitude.max() < 1 < check.max  # the grid alone misses it
    np.testing.assert_array_equal(check.omega, GRID)


@pytest.mark.parametrize("zeta", [1e-3, 1e-4, 1e-5, 1e-6])
def test_the_peak_of_a_mode_is_its_closed_form(zeta):
    # L = 0, Q the mode: the check is |Q|², whose peak is (K / (sinθ (1 − ρ²)))², at c*
    (A, B, C), _, (rho, K, c_star) = mode(THETA, zeta, peak=3.0)
    G = LinearModel([[0.5]], [[1.0]], [[1.0]], None, DT)
    check = FilterILC(0.0, Q=LinearModel(A, B, C, None, DT)).frequency_check(G)
    assert_is_the_sup(check, (K / (np.sin(THETA) * (1 - rho**2))) ** 2)
    assert check.omega_peak == pytest.approx(np.arccos(c_star), abs=1e-2 * (1 - rho))


@pytest.mark.parametrize("zeta", [1e-3, 1e-4, 1e-5, 1e-6])
def test_siso_ptype_sup_against_a_dense_evaluation(zeta):
    (A, B, C), grid_tf = plant(zeta, peak=2.0)
    check = PTypeILC(0.7).frequency_check(LinearModel(A, B, C, None, DT))
    _, true = brute_sup(lambda w: np.abs(1 - 0.7 * grid_tf(np.exp(1j * w))), [THETA], [zeta])
    assert_is_the_sup(check, true)


@pytest.mark.parametrize("zetas", [(1e-3, 1e-5), (1e-4, 1e-6)])
def test_mimo_sup_is_the_largest_singular_value_at_the_true_peak(zetas, rng):
    thetas = (THETA, 0.5 * (GRID[1500] + GRID[1501]))
    parts = [
        plant(z, theta=t, a=a, peak=k)
        for z, t, a, k in zip(zetas, thetas, (0.9, 0.7), (1.5, 0.8), strict=True)
    ]
    U = np.linalg.qr(rng.standard_normal((2, 2)))[0]
    V = np.linalg.qr(rng.standard_normal((2, 2)))[0]
    A = np.zeros((6, 6))
    Bd, Cd = np.zeros((6, 2)), np.zeros((2, 6))
    for i, ((Ai, Bi, Ci), _) in enumerate(parts):
        A[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = Ai
        Bd[3 * i : 3 * i + 3, i : i + 1], Cd[i : i + 1, 3 * i : 3 * i + 3] = Bi, Ci
    model = LinearModel(A, Bd @ V.T, U @ Cd, None, DT)  # G = U diag(g1, g2) Vᵀ
    L = np.array([[0.8, 0.1], [-0.05, 0.6]])
    check = FilterILC(L).frequency_check(model)

    def sigma(w):
        z = np.exp(1j * w)
        g = np.zeros((len(w), 2, 2), dtype=complex)
        g[:, 0, 0], g[:, 1, 1] = parts[0][1](z), parts[1][1](z)
        M = np.eye(2)[None] - L[None] @ (U[None] @ g @ V.T[None])
        return np.linalg.svd(M, compute_uv=False)[:, 0]

    _, true = brute_sup(
        sigma, thetas, [z * t for z, t in zip(zetas, thetas, strict=True)], 2 * 10**5
    )
    assert_is_the_sup(check, true)


def test_an_inverse_cancels_a_rigid_body_plant_exactly():
    control = pytest.importorskip("control")
    # collocated two-mass plant: a double integrator and zeros inside the unit circle
    den = np.polymul([1, 0, 0], [1e-4, 2e-4, 200.0])
    Gd = control.c2d(control.tf([0.01, 0.01, 1e4], den), DT)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ILCWarning)
        law = FilterILC(model_inverse(Gd, 0.5))
    check = law.frequency_check(Gd)
    np.testing.assert_allclose(check.magnitude, 0.5, rtol=1e-9)  # 1 − 0.5, analytically
    assert check.stable and check.converges


def test_minimal_drops_the_hidden_modes_and_keeps_the_transfer_function(rng):
    A = np.diag([0.5, 0.9, -0.3, 0.7])
    B = np.array([[1.0], [0.5], [0.0], [2.0]])  # mode −0.3 not driven
    C = np.array([[1.0, -1.0, 3.0, 0.0]])  # mode 0.7 not seen
    model = LinearModel(A, B, C, [[0.2]], 0.1)
    small = minimal(model)
    assert small.n_states == 2
    for w in rng.uniform(0, np.pi, 8):
        z = np.exp(1j * w)
        full = 0.2 + 1 / (z - 0.5) - 0.5 / (z - 0.9)  # C (zI − A)⁻¹ B + D written out
        reduced = small.C @ np.linalg.solve(z * np.eye(2) - small.A, small.B) + small.D
        assert reduced[0, 0] == pytest.approx(full, rel=1e-12)


# -- unstable filters ------------------------------------------------------------------
def two_mass(collocated: bool):
    control = pytest.importorskip("control")
    J1, J2, k, c = 0.01, 0.01, 1e4, 0.01  # kg·m², N·m/rad, N·m·s/rad
    den = np.polymul([1, 0, 0], [J1 * J2, c * (J1 + J2), k * (J1 + J2)])
    num = [J2, c, k] if collocated else [c, k]  # torque on 1 → angle of 1 (of 2)
    return control.c2d(control.tf(num, den), DT)


def test_the_inverse_of_a_non_minimum_phase_plant_warns_is_unstable_and_names_l():
    Gd = two_mass(collocated=False)
    outside = [z for z in Gd.zeros() if abs(z) > 1]  # python-control's zeros
    assert len(outside) == 1 and outside[0].real < -8
    with pytest.warns(UnstableFilterWarning, match=r"zeros outside the unit circle \(-8\.68") as w:
        L = model_inverse(Gd, 0.5)
    assert "ZPETC" in str(w[0].message) and issubclass(w[0].category, ILCWarning)
    law = FilterILC(L)
    check = law.frequency_check(Gd)
    assert check.max == pytest.approx(0.5, rel=1e-9)  # the magnitude alone says "converges"
    assert not check.stable and not check.converges
    np.testing.assert_allclose(check.unstable_poles["L"], [outside[0]], rtol=1e-8)
    assert "does NOT converge" in repr(check) and "L has poles outside" in repr(check)
    reference = np.sin(np.linspace(0, 2 * np.pi, 2000))[None] ** 2
    with (
        np.errstate(over="ignore", invalid="ignore"),
        pytest.raises(NonFiniteError, match="the learning filter L is unstable") as err,
    ):
        run_trials(LinearPlant(Gd), law, reference, 3)
    assert "-8.68" in str(err.value) and "too large for the model" not in str(err.value)


def test_a_minimum_phase_plant_gives_no_warning():
    Gd = two_mass(collocated=True)
    assert all(abs(z) < 1 for z in Gd.zeros())
    with warnings.catch_warnings():
        warnings.simplefilter("error", ILCWarning)
        law = FilterILC(model_inverse(Gd, 0.5))
    assert law.divergence_hint() is None
    reference = np.sin(np.linspace(0, 2 * np.pi, 2000))[None] ** 2
    norms = run_trials(LinearPlant(Gd), law, reference, 4).error_norms
    np.testing.assert_allclose(norms[1:] / norms[:-1], 0.5, rtol=1e-6)


def test_an_unstable_q_or_model_fails_the_check(rng):
    G = LinearModel([[0.8]], [[0.3]], [[1.0]], None, 0.1)
    Q = LinearModel([[1.5]], [[1.0]], [[0.1]], [[0.5]], 0.1)  # pole 1.5
    law = FilterILC(0.5, Q=Q)
    check = law.frequency_check(G, n=65)
    assert check.unstable_poles.keys() == {"Q"} and not check.converges
    np.testing.assert_allclose(check.unstable_poles["Q"], [1.5])
    assert "the robustness filter Q is unstable (poles 1.5" in law.divergence_hint()
    unstable_plant = LinearModel([[1.2]], [[0.3]], [[1.0]], None, 0.1)
    check = FilterILC(0.5).frequency_check(unstable_plant, n=65)
    assert check.unstable_poles.keys() == {"model"} and "the model has poles" in repr(check)


def test_the_generic_hint_stays_for_a_stable_law():
    assert GradientILC(LinearModel([[0.5]], [[1.0]], [[1.0]], None, 0.1)).divergence_hint() is None
    with np.errstate(over="ignore"), pytest.raises(NonFiniteError, match="too large for the model"):
        PTypeILC(1e308).update(np.zeros((1, 4)), np.full((1, 4), 1e308))

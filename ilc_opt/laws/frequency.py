"""The frequency check of the filter-based laws: its result, the peak search, filter stability.

:func:`filter_check` evaluates the check of ``u ← Q(u + q^lead L e)`` on a
model; :func:`peak_search` finds the supremum over the unit circle of a magnitude
``|M(e^{jω})|`` (for several channels its largest singular value) of a
rational ``M`` whose poles are known: a grid, refined around every pole near
the unit circle, and each of its highest local maxima polished by a bounded
Brent search. :func:`outside_unit_circle` gives the poles that make a filter
run from rest grow along the trial, which no frequency response shows.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ilc_opt.errors import DimensionError
from ilc_opt.laws.lti import (
    filter_response,
    grid_realization,
    minimal,
    series,
    unit_circle_poles,
)
from ilc_opt.laws.qfilter import ButterworthQ
from ilc_opt.systems.linear import LinearModel

__all__ = [
    "FrequencyCheck",
    "describe_poles",
    "filter_check",
    "learning_filter",
    "outside_unit_circle",
    "peak_search",
]

#: A pole farther than this from the unit circle (in modulus) is stable or unstable.
STABILITY_TOLERANCE = 1e-6
#: Half-width of the resonances that the grid itself resolves, in grid spacings.
_RESOLVED = 10.0
#: Points of the refined grid around one pole.
_REFINED_POINTS = 129
#: Local maxima at least this fraction of the grid's maximum are polished, the highest first.
_CANDIDATE_FRACTION = 0.5
_MAX_CANDIDATES = 32


def outside_unit_circle(A: np.ndarray, tol: float = STABILITY_TOLERANCE) -> np.ndarray:
    """The eigenvalues ``p`` of ``A`` with ``|p| > 1 + tol``: the unstable poles of a filter.

    Run from rest over a trial, a filter with such a pole answers with a mode
    growing as ``|p|^t``; a pole within ``tol`` of the unit circle (an
    integrator) grows at most as ``e^{N·tol}`` over ``N`` samples or
    polynomially, and is not counted.

    Parameters
    ----------
    A : ndarray, shape (n, n)
        The filter's state matrix (``n = 0``: no poles).
    tol : float
        Margin on the modulus.

    Returns
    -------
    ndarray of complex
        The unstable poles, largest modulus first.
    """
    A = np.asarray(A, dtype=float)
    if A.size == 0:
        return np.zeros(0, dtype=complex)
    poles = np.linalg.eigvals(A).astype(complex)
    poles = poles[np.abs(poles) > 1.0 + tol]
    return poles[np.argsort(-np.abs(poles), kind="stable")]


def describe_poles(poles: np.ndarray) -> str:
    """``poles`` as short text, a conjugate pair once as ``a±bj`` (e.g. ``"-8.601, 1.2±0.3j"``)."""
    parts = []
    for p in np.asarray(poles, dtype=complex):
        if abs(p.imag) <= 1e-12 * max(1.0, abs(p)):
            parts.append(f"{p.real:.4g}")
        elif p.imag > 0:
            parts.append(f"{p.real:.4g}±{p.imag:.4g}j")
    return ", ".join(parts)


def peak_search(
    magnitude: Callable[[np.ndarray], np.ndarray],
    n: int,
    poles: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, int, str]:
    """``sup_{ω ∈ [0, π]} f(ω)`` of a magnitude ``f`` with known poles, and where it is.

    1. ``f`` on ``n`` equally spaced frequencies, spacing ``Δ = π / (n − 1)``.
    2. Around every pole ``p = ρ e^{jθ}`` whose distance ``δ = |1 − ρ|`` to
       the unit circle is below ``10 Δ`` (a peak the grid may miss: near
       such a pole ``f ≈ |R| / |e^{jω} − p|``, a peak of half-width ``δ``
       about ``θ``), ``f`` on ``θ + δ sinh(s)``, ``s`` equally spaced so that
       the points reach ``4 Δ + 10 δ`` on either side: spacing about ``δ/4``
       or finer at the peak, and the grid's beyond. Poles on the circle to rounding
       (``δ < 1e-9``), whose peaks are unbounded, and the origin are left
       to the grid.
    3. Each strict local maximum of these points that reaches half of their
       maximum (at most 32, the highest first) is polished by a bounded
       Brent search (``scipy.optimize.minimize_scalar``, ``"bounded"``)
       between its two neighbours.

    Every value returned is ``f`` at some frequency, so the maximum never
    exceeds the supremum; it misses it only by a peak narrower than its
    refined grid that no pole explains.

    Parameters
    ----------
    magnitude : callable
        ``f``: an ``(k,)`` array of frequencies, rad/sample, to the ``(k,)``
        magnitudes.
    n : int
        Points of the equally spaced grid (at least 2).
    poles : ndarray of complex
        The poles of the map (a superset will do).

    Returns
    -------
    omega, values : ndarray, shape (k,)
        Every frequency evaluated, increasing, and ``f`` there.
    peak : int
        The index of the largest value.
    method : str
        How it was found, in words.
    """
    from scipy.optimize import minimize_scalar

    grid = np.linspace(0.0, np.pi, n)
    spacing = np.pi / max(n - 1, 1)
    pieces, refined = [grid], 0
    for p in np.asarray(poles, dtype=complex).ravel():
        delta = abs(1.0 - abs(p))
        if abs(p) == 0 or delta < 1e-9 or delta >= _RESOLVED * spacing:
            continue
        reach = 4 * spacing + 10 * delta
        s = np.linspace(-1.0, 1.0, _REFINED_POINTS) * np.arcsinh(reach / delta)
        pieces.append(abs(np.angle(p)) + delta * np.sinh(s))
        refined += 1
    omega = np.unique(np.clip(np.concatenate(pieces), 0.0, np.pi))
    values = np.asarray(magnitude(omega), dtype=float)

    top = float(np.nanmax(values)) if np.isfinite(values).any() else np.inf
    padded = np.concatenate([[-np.inf], values, [-np.inf]])
    left, mid, right = padded[:-2], padded[1:-1], padded[2:]
    rise = mid - np.minimum(left, right)
    local = (mid >= left) & (mid >= right) & (rise > 1e-12 * np.abs(mid))
    candidates = np.flatnonzero(local & (mid >= _CANDIDATE_FRACTION * top))
    candidates = candidates[np.argsort(-values[candidates], kind="stable")][:_MAX_CANDIDATES]
    extra_w, extra_v = [], []
    for i in candidates:
        lo, hi = omega[max(i - 1, 0)], omega[min(i + 1, len(omega) - 1)]
        centre = omega[i]
        scale = max(centre - lo, hi - centre)
        if not np.isfinite(values[i]) or scale <= 0:
            continue

        # in units of the bracket about the grid point: Brent's sqrt(eps)·|x| is then
        # relative to the bracket, not to ω (which would blur a peak narrower than 1e-8 ω)
        def negative(t: float, centre: float = centre, scale: float = scale) -> float:
            return -float(magnitude(np.array([centre + t * scale]))[0])

        found = minimize_scalar(
            negative,
            bounds=((lo - centre) / scale, (hi - centre) / scale),
            method="bounded",
            options={"xatol": 1e-10},
        )
        extra_w.append(centre + found.x * scale)
        extra_v.append(-found.fun)
    if extra_w:
        omega = np.concatenate([omega, extra_w])
        values = np.concatenate([values, extra_v])
        order = np.argsort(omega, kind="stable")
        omega, values = omega[order], values[order]
    peak = int(np.nanargmax(values)) if not np.isnan(values).all() else 0
    method = (
        f"{n}-point grid, refined around {refined} pole{'s' * (refined != 1)} near the unit "
        f"circle, {len(extra_w)} local maxim{'a' if len(extra_w) != 1 else 'um'} polished by "
        f"bounded Brent search"
    )
    return omega, values, peak, method


def learning_filter(L: Any, m: int, p: int, dt: float) -> LinearModel:
    """``L`` of a filter law as one LTI system from the model's ``p`` outputs to its ``m`` inputs.

    A scalar gain is ``L I`` (``m = p``), a gain matrix a system without
    states, and a filter with one input and one output acts on each of
    ``m = p`` channels (``I ⊗ L``).

    Raises
    ------
    DimensionError
        When ``L`` does not map ``p`` outputs to ``m`` inputs.
    """
    if isinstance(L, LinearModel):
        if L.n_inputs == L.n_outputs == 1 and m == p > 1:
            eye = np.eye(m)
            A, B, C, D = (np.kron(eye, M) for M in (L.A, L.B, L.C, L.D))
            L = LinearModel(A, B, C, D, L.dt)
        shape = (L.n_outputs, L.n_inputs)
    else:
        if L.ndim == 0 and m != p:
            raise DimensionError(
                f"L: a scalar gain pairs inputs and outputs, but the model has {m} inputs "
                f"and {p} outputs"
            )
        gain = L * np.eye(m) if L.ndim == 0 else L
        shape = gain.shape
        if shape == (m, p):
            L = LinearModel(np.zeros((0, 0)), np.zeros((0, p)), np.zeros((m, 0)), gain, dt)
    if shape != (m, p):
        raise DimensionError(
            f"L: expected a map from the model's {p} outputs to its {m} inputs, got "
            f"{shape[0]} × {shape[1]}"
        )
    return L


def _q_response(
    Q: Any, omega: np.ndarray, m: int, radius: np.ndarray, q_order: str = "forward-backward"
) -> np.ndarray:
    """The zero-phase ``Q`` at ``omega``, ``(k, m, m)``: ``Hᴴ H`` of a filter run forwards
    then backwards (lifted ``T_Qᵀ T_Q``), ``H Hᴴ`` backwards first (``T_Q T_Qᵀ``)."""
    if Q is None:
        return np.eye(m)[None]
    if isinstance(Q, ButterworthQ):
        return Q.response(omega)[:, None, None] * np.eye(m)[None]
    H = filter_response(Q, omega, radius)
    if H.shape[1] == 1:
        H = H * np.eye(m)[None]
    Hh = np.conj(np.swapaxes(H, 1, 2))
    return H @ Hh if q_order == "backward-forward" else Hh @ H


def filter_check(
    L: Any, lead: int, Q: Any, model: LinearModel, n: int, q_order: str = "forward-backward"
) -> FrequencyCheck:
    """The frequency check of ``u ← Q(u + q^lead L e)`` on a discrete LTI ``model``.

    ``f(ω) = σ̄(Q(e^{jω}) (I − e^{jω·lead} P(e^{jω})))`` with ``P = L G``,
    ``G`` the model on the ILC grid (:func:`~ilc_opt.laws.lti.grid_realization`)
    and ``P`` in one minimal realization (:func:`~ilc_opt.laws.lti.minimal`:
    an inverse's poles cancel the model's zeros there, not in rounding), its
    supremum by :func:`peak_search` over the poles of ``P`` and ``Q``; and
    the poles outside the unit circle of the model, ``L`` and ``Q``.

    Parameters
    ----------
    L : ndarray or LinearModel
        The learning filter (a scalar or ``(m, p)`` gain, or a discrete LTI system).
    lead : int
        Its lead, samples.
    Q : None, ButterworthQ or LinearModel
        The robustness filter.
    model : LinearModel
        The discrete, time-invariant model.
    n : int
        Points of the grid the search starts from.
    q_order : {"forward-backward", "backward-forward"}
        The order of ``Q``'s two passes (they differ for a MIMO ``Q``).
    """
    m, p = model.n_inputs, model.n_outputs
    P = minimal(series(grid_realization(model), learning_filter(L, m, p, model.dt)))
    filters = [f for f in (P, Q) if isinstance(f, LinearModel)]

    def magnitude(omega: np.ndarray) -> np.ndarray:
        # At a pole on the unit circle (an integrator) everything is evaluated at (1 + 1e-9) e^{jω}.
        on_circle = np.zeros(len(omega), dtype=bool)
        for f in filters:
            on_circle |= unit_circle_poles(f, omega)
        radius = np.where(on_circle, 1 + 1e-9, 1.0)
        shift = (radius * np.exp(1j * omega)) ** lead
        M = np.eye(m)[None] - shift[:, None, None] * filter_response(P, omega, radius)
        M = _q_response(Q, omega, m, radius, q_order) @ M
        return np.linalg.svd(M, compute_uv=False)[:, 0]

    poles = [np.linalg.eigvals(f.A) for f in filters if f.n_states]
    if isinstance(Q, ButterworthQ):
        poles.append(np.roots(Q._a))
    omega, values, peak, method = peak_search(magnitude, n, np.concatenate([[], *poles]))
    unstable = {
        what: outside_unit_circle(f.A)
        for what, f in (("model", model), ("L", L), ("Q", Q))
        if isinstance(f, LinearModel)
    }
    hz = 1.0 / (2 * np.pi * model.dt)
    grid = np.linspace(0.0, np.pi, n)
    return FrequencyCheck(
        grid,
        grid * hz,
        values[np.searchsorted(omega, grid)],  # the grid's points are among those searched
        float(values[peak]),
        omega_peak=float(omega[peak]),
        frequency_peak=float(omega[peak] * hz),
        method=method,
        searched_omega=omega,
        searched_magnitude=values,
        unstable_poles={what: z for what, z in unstable.items() if len(z)},
    )


@dataclass(frozen=True)
class FrequencyCheck:
    """The classic frequency-domain convergence check of a filter-based law.

    Attributes
    ----------
    omega : ndarray, shape (n,)
        Normalised frequencies ``ω`` in rad/sample, ``0 ... π``, equally
        spaced: the grid the search starts from.
    frequencies : ndarray, shape (n,)
        The same in Hz, ``ω / (2π dt)``.
    magnitude : ndarray, shape (n,)
        ``|Q(e^{jω}) (1 − e^{jω·lead} L(e^{jω}) G(e^{jω}))|`` there; for several
        inputs, the largest singular value of that ``(m, m)`` matrix.
    max : float
        Its supremum over ``0 ... π`` (the peak search finds it, resonances
        included): below 1, a law whose filters and model are stable
        converges for long trials (monotonically in the limit of long
        trials); above 1, some frequency grows from trial to trial.
    omega_peak : float
        Where ``max`` is, rad/sample.
    frequency_peak : float
        The same in Hz.
    method : str
        How ``max`` was found.
    searched_omega : ndarray, shape (k,)
        Every frequency the search evaluated, rad/sample, increasing: the
        grid, the points refined about the poles near the unit circle and
        the polished peaks.
    searched_magnitude : ndarray, shape (k,)
        The magnitude there: what :meth:`plot` draws.
    unstable_poles : dict of str to ndarray
        The poles outside the unit circle (:func:`outside_unit_circle`) of
        ``"L"``, ``"Q"`` and the ``"model"``, for those that have any. An
        unstable ``L`` or ``Q`` grows along the trial when run from rest
        (an unstable ``L`` is what :func:`~ilc_opt.model_inverse` gives for
        a model with zeros outside the unit circle), and an unstable model's
        frequency response is not its gain over long trials: the check's
        ``max`` says nothing then, and :attr:`converges` is false.
    """

    omega: np.ndarray
    frequencies: np.ndarray
    magnitude: np.ndarray
    max: float
    omega_peak: float = np.nan
    frequency_peak: float = np.nan
    method: str = "grid"
    searched_omega: np.ndarray | None = None
    searched_magnitude: np.ndarray | None = None
    unstable_poles: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def stable(self) -> bool:
        """No pole of ``L``, ``Q`` or the model is outside the unit circle."""
        return not any(len(p) for p in self.unstable_poles.values())

    @property
    def converges(self) -> bool:
        """``stable`` and ``max < 1``."""
        return self.stable and bool(self.max < 1.0)

    def summary(self) -> str:
        """One paragraph: the peak, where it is, how it was found and the verdict."""
        text = (
            f"max {self.max:.6g} at ω = {self.omega_peak:.6g} rad/sample "
            f"({self.frequency_peak:.6g} Hz), found by: {self.method}; "
        )
        if not self.stable:
            unstable = "; ".join(
                f"{'the model' if what == 'model' else what} has poles outside the unit circle "
                f"({describe_poles(p)})"
                for what, p in self.unstable_poles.items()
                if len(p)
            )
            return text + f"does NOT converge: unstable: {unstable}, so it grows along the trial"
        return text + ("converges" if self.converges else "does NOT converge (max ≥ 1)")

    def __repr__(self) -> str:
        return f"FrequencyCheck({self.summary()})"

    def plot(self, ax: Any = None) -> Any:
        """Draw the magnitude against frequency with the line at 1; returns the ``Axes``.

        Parameters
        ----------
        ax : matplotlib.axes.Axes, optional
        """
        import matplotlib.pyplot as plt

        if ax is None:
            _, ax = plt.subplots(figsize=(6, 3.5))
        if self.searched_omega is None:
            w, magnitude = self.omega, self.magnitude
        else:
            w, magnitude = self.searched_omega, self.searched_magnitude
        f = w * (self.frequencies[-1] / self.omega[-1] if self.omega[-1] > 0 else 1.0)  # Hz
        keep = w > 0
        ax.semilogx(f[keep], magnitude[keep], label="|Q(1 − z^lead L G)|")
        ax.axhline(1.0, color="k", linestyle="--", linewidth=1, label="1 (convergence limit)")
        if np.isfinite(self.frequency_peak) and self.frequency_peak > 0:
            ax.plot([self.frequency_peak], [self.max], "o", label="peak")
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel("magnitude")
        title = f"frequency check: max {self.max:.3g}"
        ax.set_title(title if self.stable else title + " (unstable filter: diverges)")
        ax.legend(loc="best")
        return ax

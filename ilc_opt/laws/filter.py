"""Filter-based (heuristic) ILC: ``u_{k+1} = Q(u_k + L e_k)``, with its frequency check.

The classic law of the ILC surveys (Bristow, Tharayil & Alleyne, "A survey
of iterative learning control", IEEE Control Systems Magazine 26(3), 2006):
a learning filter ``L`` on the whole recorded error, which may
be non-causal in time because the error of the last trial is known in full,
and a robustness filter ``Q``. :class:`~ilc_opt.PTypeILC` is the case
``L = gain``; :class:`PDTypeILC` the P/PD-type law of the MathWorks ILC block.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from ilc_opt._checks import as_signal, check_finite, positive_float, positive_int, real_array
from ilc_opt.errors import (
    ArgumentError,
    DimensionError,
    ModelError,
    ParameterError,
    UnstableFilterWarning,
)
from ilc_opt.laws.base import Law, UpdateResult
from ilc_opt.laws.frequency import (
    FrequencyCheck,
    describe_poles,
    filter_check,
    outside_unit_circle,
)
from ilc_opt.laws.lifted_law import check_decoupling
from ilc_opt.laws.lti import as_filter, grid_realization, run_filter, transposed
from ilc_opt.laws.qfilter import ButterworthQ
from ilc_opt.systems.linear import LinearModel, require_model

__all__ = ["FilterILC", "PDTypeILC", "model_inverse"]

#: The orders in which :class:`FilterILC` runs its zero-phase ``Q`` over a trial.
Q_ORDERS = ("forward-backward", "backward-forward")


def _lead(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
        raise ParameterError(f"lead: expected a non-negative integer (samples), got {value!r}")
    return int(value)


class FilterILC(Law):
    """``u_{k+1} = Q(u_k + q^lead L e_k)``: a learning filter ``L`` and a robustness filter ``Q``.

    The error ``e_k`` is on the toolkit's time grid (column ``t`` is
    ``e(t + r)``, docs/conventions.md), so the relative degree is already
    taken care of: ``L = gain, lead = 0`` is P-type ILC. ``lead`` shifts
    ``L``'s output that many samples earlier (``q`` is the forward shift):
    the extra, non-causal part of a learning filter, e.g. the delay of a
    causal approximation of a model inverse, or a phase lead.

    **The ends of the trial.** ``L`` runs from rest over the error padded
    with ``lead`` zeros after its last sample (the error beyond the trial is
    taken as zero), and its response is then moved ``lead`` samples earlier,
    so the last ``lead`` samples of the correction see that padding. An LTI
    ``Q`` runs forwards from rest, then backwards from rest at the trial's
    end (``q_order="forward-backward"``: its lifted form is ``T_Qᵀ T_Q`` with
    ``T_Q`` the lower-triangular Toeplitz matrix of its Markov parameters:
    zero phase, magnitude ``|Q(e^{jω})|²``), or backwards from rest at the
    trial's end first and then forwards from rest (``"backward-forward"``,
    ``T_Q T_Qᵀ``, the order of ``lsim_zerophase`` in IterativeLearningControl2.jl,
    whose ``HeuristicILC`` runs ``lsim`` over the reversed signal first). The
    two have the same magnitude but differ near the ends of the trial when
    ``Q`` is strictly proper (its first pass starts with a zero there); to
    reproduce a law published with one of them, use that one. A
    :class:`~ilc_opt.ButterworthQ` uses ``filtfilt``'s odd-extension padding
    instead, run over the reversed signal for ``"backward-forward"``.

    Each :meth:`~ilc_opt.Law.update`: ``Q(u + q^lead L e)``; no model: ``step`` and
    ``predicted_error_norm`` are ``None``.

    Parameters
    ----------
    L : float, array_like or LinearModel
        The learning filter: a scalar (inputs and outputs paired one to one),
        an ``(m, p)`` gain, or a discrete LTI system from the ``p`` errors to
        the ``m`` inputs (one with a single input and output acts on every
        channel): a ``LinearModel``, or python-control's ``StateSpace`` or
        ``TransferFunction`` with the trial's ``dt`` (python-control,
        optional, is imported only to convert a ``TransferFunction``).
    lead : int
        Samples by which ``L``'s response is moved earlier (non-causal).
    Q : None, LinearModel, ButterworthQ or dict
        ``None`` (no filter), a discrete LTI filter (as for ``L``) with one
        input and one output (applied to every channel) or ``m`` of each,
        applied forwards and backwards, or the Butterworth specification of
        :class:`~ilc_opt.QFiltered`: a ``ButterworthQ`` or a dict with its
        keys ``cutoff``, ``dt`` and ``order`` (as in an experiment's TOML).
    q_order : {"forward-backward", "backward-forward"}
        Which pass of ``Q`` comes first (the ends of the trial: see above);
        without a ``Q`` nothing is filtered and it has no effect.

    Notes
    -----
    :meth:`frequency_check` gives the classic condition
    ``sup_ω |Q(e^{jω})(1 − e^{jω·lead} L(e^{jω}) G(e^{jω}))| < 1`` (the
    survey's condition for the Q-filtered law), where ``G`` is the model on
    the ILC time grid; it is the condition for convergence in the limit of
    long trials, not a bound for every finite ``N``, and it holds only for
    stable filters: an ``L`` or ``Q`` with a pole outside the unit circle
    (the inverse of a model with such zeros) grows along the trial, which
    the check reports and the error of a non-finite update names.
    """

    name = "filter"

    def __init__(
        self, L: Any, *, lead: int = 0, Q: Any = None, q_order: str = "forward-backward"
    ) -> None:
        self.lead = _lead(lead)
        if not isinstance(q_order, str) or q_order not in Q_ORDERS:
            raise ArgumentError(
                f"q_order: expected {Q_ORDERS[0]!r} or {Q_ORDERS[1]!r}, got {q_order!r}"
            )
        self.q_order = q_order
        if isinstance(L, LinearModel) or hasattr(L, "A") or hasattr(L, "num"):
            self.L: np.ndarray | LinearModel = as_filter(L, "L")
        else:
            gain = real_array(L, "L")
            if gain.ndim not in (0, 2):
                raise DimensionError(
                    f"gain: expected a scalar or an (m, p) matrix, got shape {gain.shape}"
                )
            check_finite(gain, "gain")
            self.L = gain
        self.Q = self._q_filter(Q)
        if isinstance(self.Q, LinearModel):
            self._Qt = transposed(self.Q)  # the backward pass: T_Qᵀ
        dts = {what: f.dt for what, f in (("L", self.L), ("Q", self.Q)) if hasattr(f, "dt")}
        if len(dts) == 2 and not np.isclose(dts["L"], dts["Q"], rtol=1e-9, atol=0):
            raise ModelError(f"Q: expected the sample time of L, dt={dts['L']}, got dt={dts['Q']}")
        self.dt = next(iter(dts.values()), None)

    @staticmethod
    def _q_filter(Q: Any) -> Any:
        if Q is None or isinstance(Q, ButterworthQ):
            return Q
        if isinstance(Q, dict):
            unknown = set(Q) - {"cutoff", "dt", "order"}
            if unknown or not {"cutoff", "dt"} <= set(Q):
                raise ParameterError(
                    f"Q: expected a Butterworth specification with keys cutoff, dt (and order), "
                    f"got the keys {sorted(Q)}"
                )
            return ButterworthQ(**Q)
        model = as_filter(Q, "Q")
        if model.n_inputs != model.n_outputs:
            raise DimensionError(
                f"Q: expected a square filter (as many outputs as inputs), got "
                f"{model.n_outputs} × {model.n_inputs}"
            )
        return model

    # -- time domain ------------------------------------------------------------
    def learning(self, e: np.ndarray) -> np.ndarray:
        """``q^lead L e``: the correction of an error (the ends: see the class).

        Parameters
        ----------
        e : ndarray, shape (p, N)
            The error on the ILC time grid.
        """
        N = e.shape[1]
        if isinstance(self.L, np.ndarray):
            if self.L.ndim == 2 and e.shape[0] != self.L.shape[1]:
                m, p = self.L.shape
                raise DimensionError(
                    f"gain: an ({m}, {p}) gain needs errors with {p} channels, got {e.shape[0]}"
                )
            if self.lead == 0:
                return self.L * e if self.L.ndim == 0 else self.L @ e
            shifted = np.zeros_like(e)
            shifted[:, : max(N - self.lead, 0)] = e[:, self.lead :]
            return self.L * shifted if self.L.ndim == 0 else self.L @ shifted
        if self.L.n_inputs == self.L.n_outputs == 1 and e.shape[0] > 1:
            return np.vstack([self.learning(row[None]) for row in e])
        if e.shape[0] != self.L.n_inputs:
            raise DimensionError(
                f"L: a filter with {self.L.n_inputs} inputs needs errors with that many "
                f"channels, got {e.shape[0]}"
            )
        padded = np.concatenate([e, np.zeros((e.shape[0], self.lead))], axis=1)
        return run_filter(self.L, padded)[:, self.lead :]

    def filter(self, u: np.ndarray) -> np.ndarray:
        """``Q u``, zero phase, in the order ``q_order`` (the ends: see the class).

        ``"forward-backward"``: ``T_Qᵀ T_Q u``; ``"backward-forward"``:
        ``T_Q T_Qᵀ u`` (``T_Qᵀ`` is the filter ``Qᵀ`` run over the reversed
        signal from rest, the result reversed back).

        Parameters
        ----------
        u : ndarray, shape (m, N)
            The signal.
        """
        if self.Q is None:
            return u
        backward_first = self.q_order == "backward-forward"
        if isinstance(self.Q, ButterworthQ):
            return self.Q.filter(u[:, ::-1])[:, ::-1] if backward_first else self.Q.filter(u)
        if self.Q.n_inputs == 1:
            return np.vstack([self._zero_phase(row[None], backward_first) for row in u])
        if u.shape[0] != self.Q.n_inputs:
            raise DimensionError(
                f"Q: a filter of {self.Q.n_inputs} channels needs inputs with that many, got "
                f"{u.shape[0]}"
            )
        return self._zero_phase(u, backward_first)

    def _zero_phase(self, u: np.ndarray, backward_first: bool) -> np.ndarray:
        def backward(v: np.ndarray) -> np.ndarray:  # T_Qᵀ v
            return run_filter(self._Qt, v[:, ::-1])[:, ::-1]

        if backward_first:
            return run_filter(self.Q, backward(u))
        return backward(run_filter(self.Q, u))

    def _update(self, u, e, y, signals) -> UpdateResult:
        """``Q(u + q^lead L e)``; no model: ``step`` and ``predicted_error_norm`` are ``None``."""
        correction = self.learning(e)
        u = as_signal(u, correction.shape[0], e.shape[1], "u")  # as many inputs as L gives
        return UpdateResult(u=self.filter(u + correction))

    def check_plant(self, plant: Any) -> None:
        """Refuse a plant whose sample time differs from that of the law's filters.

        Parameters
        ----------
        plant : Plant or LinearModel
            Its ``dt`` (``None``, the :class:`~ilc_opt.Plant` default: nothing
            to check).

        Raises
        ------
        ModelError
            When both have a sample time and they differ.
        """
        dt = plant.dt
        if self.dt is not None and dt is not None and not np.isclose(dt, self.dt, rtol=1e-9):
            raise ModelError(
                f"{type(self).__name__}: its filters have dt={self.dt}, but the plant has dt={dt}"
            )

    # -- frequency domain ---------------------------------------------------------
    def frequency_check(self, model: Any, n: int = 2048) -> FrequencyCheck:
        """``sup_ω |Q(e^{jω})(1 − e^{jω·lead} L(e^{jω}) G(e^{jω}))|``, and the law's stability.

        ``G`` is ``model`` on the ILC time grid (row ``i`` of its transfer
        function times ``z^(r_i)``, see ``ilc_opt.laws.lti.grid_realization``);
        ``Q`` is the zero-phase filter's magnitude (``|Q_f|²`` of the filter
        run both ways; ``Q_fᴴ Q_f`` or, backwards first, ``Q_f Q_fᴴ`` for ``m``
        channels). For ``m`` inputs the value at each
        frequency is the largest singular value of the ``(m, m)`` matrix.
        The supremum is searched for, not sampled
        (:func:`~ilc_opt.laws.frequency.peak_search`: ``n`` frequencies, more
        around every pole near the unit circle, each peak polished), so a
        lightly damped resonance between grid points is found; the poles
        outside the unit circle of ``L``, ``Q`` and the model are reported
        (such a filter grows along the trial whatever its frequency response).

        Parameters
        ----------
        model : LinearModel or control system
            The discrete, time-invariant model of the plant (ILC input to
            outputs), taken as every law takes its model.
        n : int
            Frequencies ``0 ... π`` of the grid the search starts from.

        Returns
        -------
        FrequencyCheck
            The frequencies (rad/sample and Hz) and magnitudes evaluated, their
            supremum, where it is and how it was found, and the unstable
            poles; ``converges`` is ``max < 1`` with every pole stable.

        Raises
        ------
        ModelError
            When ``model`` is continuous or time-varying, or its sample time
            differs from that of the filters.
        DimensionError
            When ``L`` does not fit the model's inputs and outputs.
        """
        model = as_filter(require_model(model, "frequency_check"), "model")
        self.check_plant(model)
        n = positive_int(n, "n")
        return filter_check(self.L, self.lead, self.Q, model, n, self.q_order)

    def plot_frequency_check(self, model: Any, n: int = 2048, ax: Any = None) -> Any:
        """Draw :meth:`frequency_check` with the line at 1; returns the matplotlib ``Axes``.

        Parameters
        ----------
        model : LinearModel or control system
            The discrete model of the plant.
        n : int
            Frequencies of the grid the search starts from.
        ax : matplotlib.axes.Axes, optional
        """
        return self.frequency_check(model, n).plot(ax=ax)

    def divergence_hint(self) -> str | None:
        """Why the next input may not be finite: an unstable ``L`` or ``Q``, else ``None``.

        Such a filter, run from rest over the trial, answers with a mode that
        grows as ``|p|^t`` (``p`` its pole outside the unit circle) and
        overflows on long trials whatever the error.
        """
        names = {"L": "the learning filter L", "Q": "the robustness filter Q"}
        bad = [
            f"{names[what]} is unstable (poles {describe_poles(poles)} outside the unit circle)"
            for what, f in (("L", self.L), ("Q", self.Q))
            if isinstance(f, LinearModel) and len(poles := outside_unit_circle(f.A))
        ]
        if not bad:
            return None
        return (
            f"{'; '.join(bad)}: run from rest over the trial it grows as |p|^t and overflows "
            f"(for the inverse of a model with zeros outside the unit circle use a stable "
            f"approximate inverse, see model_inverse)"
        )


class PDTypeILC(FilterILC):
    """P/PD-type ILC (the MathWorks ILC block's law): ``L = kp + kd (1 − q⁻¹) / dt``.

    ``u_{k+1}(t) = Q(u_k(t) + kp e_k(t) + kd (e_k(t) − e_k(t−1)) / dt)`` on the
    toolkit's time grid (column ``t`` of ``e`` is ``e(t + r)``), with
    ``e_k(−1) = 0``: a :class:`FilterILC` whose ``L`` is that first-order
    filter.

    Parameters
    ----------
    kp, kd : float or array_like (m, p)
        Proportional and derivative learning gains.
    Q : None, LinearModel, ButterworthQ or dict
        The robustness filter (see :class:`FilterILC`).
    dt : float
        Sample time of the trial, s (of the difference quotient).
    """

    name = "pd_type"

    def __init__(self, kp: Any, kd: Any, Q: Any = None, *, dt: float) -> None:
        kp, kd = real_array(kp, "kp"), real_array(kd, "kd")
        for what, k in (("kp", kp), ("kd", kd)):
            if k.ndim not in (0, 2):
                raise DimensionError(
                    f"{what}: expected a scalar or an (m, p) matrix, got shape {k.shape}"
                )
            check_finite(k, what)
        try:
            kp, kd = np.broadcast_arrays(np.atleast_2d(kp), np.atleast_2d(kd))
        except ValueError:
            raise DimensionError(
                f"kd: expected the shape of kp, {kp.shape}, or a scalar, got {kd.shape}"
            ) from None
        p = kp.shape[1]
        step = positive_float(dt, "dt")
        # x(t+1) = e(t); L e = (kp + kd/dt) e(t) − (kd/dt) x(t); one input: every channel
        filt = LinearModel(np.zeros((p, p)), np.eye(p), -kd / step, kp + kd / step, step)
        self.kp, self.kd = kp, kd
        super().__init__(filt, lead=0, Q=Q)


def model_inverse(model: Any, gain: Any = 1.0) -> LinearModel:
    """``gain · G⁻¹``: the inverse of a square model on the ILC time grid, as a causal filter.

    On the grid ``y_i(r_i) ... y_i(N-1+r_i)`` the model is
    ``y_s(t) = C_s x(t) + D̃ u(t)`` with row ``i`` of ``C_s`` that of
    ``C A^(r_i)`` and row ``i`` of the decoupling matrix ``D̃`` that of
    ``C A^(r_i - 1) B``, so ``u = D̃⁻¹ (y_s − C_s x)``, ``x⁺ = A x + B u`` is
    its exact inverse from rest (the lifted ``G`` is block lower-triangular
    with ``D̃`` on its diagonal). As ``L`` of a :class:`FilterILC` with
    ``lead = 0`` and ``Q = None`` it gives ``e_{k+1} = (1 − gain) e_k`` on
    the model. Its poles are the model's zeros on the grid: a zero outside
    the unit circle (e.g. the sampling zero near ``−9.9`` that zero-order
    hold gives a plant of relative degree 4) makes it grow along the trial
    as ``|z|^t``, and a warning says so.

    Parameters
    ----------
    model : LinearModel or control system
        A discrete, time-invariant model with as many inputs as outputs and
        an invertible decoupling matrix, taken as every law takes its model.
    gain : float or array_like (m, m)
        Multiplies the inverse (from the left).

    Returns
    -------
    LinearModel
        The filter from the ``p`` errors to the ``m`` inputs.

    Warns
    -----
    UnstableFilterWarning
        When the model has zeros outside the unit circle, so the inverse is
        unstable. A stable approximate inverse is the way then: the zero
        phase error tracking controller (ZPETC; M. Tomizuka, "Zero phase error
        tracking algorithm for digital control", ASME J. Dyn. Syst. Meas.
        Control 109(1), 1987), or the inverse of the minimum-phase part with
        a ``lead``; or a law that needs no inverse
        (:class:`~ilc_opt.NormOptimalILC`, :class:`~ilc_opt.GradientILC`).
    """
    model = as_filter(require_model(model, "model_inverse"), "model")
    m, p = model.n_inputs, model.n_outputs
    if m != p:
        raise DimensionError(f"model_inverse: expected a square model, got {p} × {m}")
    grid = grid_realization(model)
    A, B, Cs, Ds = grid.A, grid.B, grid.C, grid.D
    check_decoupling(model, "model_inverse", allow_singular=False)  # whatever the units
    Di = np.linalg.inv(Ds)
    K = real_array(gain, "gain")
    K = K * np.eye(m) if K.ndim == 0 else K
    if K.shape != (m, m):
        raise DimensionError(f"gain: expected a scalar or an ({m}, {m}) matrix, got {K.shape}")
    check_finite(K, "gain")
    inverse = LinearModel(A - B @ Di @ Cs, B @ Di, -K @ Di @ Cs, K @ Di, model.dt)
    zeros = outside_unit_circle(inverse.A)  # its poles: the model's zeros on the grid
    if len(zeros):
        warnings.warn(
            f"model_inverse: the model has zeros outside the unit circle ({describe_poles(zeros)}"
            f"), so its inverse is unstable: run from rest it grows along the trial as |z|^t "
            f"and overflows; use a stable approximate inverse instead (ZPETC, or the inverse "
            f"of the minimum-phase part with a lead in FilterILC), or a law that needs no "
            f"inverse (NormOptimalILC, GradientILC)",
            UnstableFilterWarning,
            stacklevel=2,
        )
    return inverse

"""Linear state-space models: ZOH discretisation, Markov parameters, relative degree.

A :class:`LinearModel` is the model an update law trusts. Discrete models
follow paper eq 18::

    x(t+1) = A x(t) + B u(t),    y(t) = C x(t) + D u(t).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ilc_opt._checks import (
    as_signal,
    as_vector,
    check_finite,
    compact_degrees,
    name_tuple,
    per_sample_matrices,
    positive_float,
    positive_int,
    real_array,
    relative_degrees,
)
from ilc_opt.errors import DimensionError, ModelError, ParameterError
from ilc_opt.systems import _markov

if TYPE_CHECKING:
    from ilc_opt.systems.sweep import StateSweep

__all__ = ["LinearModel", "require_model"]

#: A row of a Markov parameter counts as zero below this fraction of the largest
#: row of the same output among ``h_0 ... h_n`` (see ``LinearModel.relative_degrees``).
RELATIVE_DEGREE_TOL = 1e-8


def _names(names: Sequence[str] | None, size: int, prefix: str, what: str) -> tuple[str, ...]:
    if names is None:
        return tuple(f"{prefix}{i}" for i in range(size))
    names = name_tuple(names, what)
    if len(names) != size:
        raise DimensionError(f"{what}: expected {size} names, got {len(names)}: {names}")
    return names


class LinearModel:
    """A linear time-invariant state-space model, continuous or discrete.

    Parameters
    ----------
    A, B, C, D : array_like
        System matrices, shapes ``(n, n)``, ``(n, m)``, ``(p, n)``, ``(p, m)``.
        ``D`` may be ``None`` (zero).
    dt : float, optional
        Sample time in seconds; ``None`` (the default) for a continuous model.
    state_names, input_names, output_names : sequence of str, optional
        Channel names; default ``x0, x1, ...``, ``u0, ...``, ``y0, ...``.
    relative_degree : int or sequence of int, optional
        The delay of each output channel (one integer for all), for users who
        know better than the detection of :attr:`relative_degrees` (e.g. a
        tiny first Markov parameter that is rounding). Trusted as given: the
        Markov parameters of channel ``i`` before its delay are taken as zero.
        Only for discrete models, at most ``n`` per channel.

    Examples
    --------
    >>> m = LinearModel([[0, 1], [0, 0]], [[0], [1]], [[1, 0]], None)
    >>> m.discretize(0.1).relative_degree
    1
    """

    def __init__(
        self,
        A: Any,
        B: Any,
        C: Any,
        D: Any = None,
        dt: float | None = None,
        *,
        state_names: Sequence[str] | None = None,
        input_names: Sequence[str] | None = None,
        output_names: Sequence[str] | None = None,
        relative_degree: int | Sequence[int] | None = None,
    ) -> None:
        A = real_array(A, "A")
        if A.ndim == 3:
            A, B, C, D = per_sample_matrices(A, B, C, D)
            n, m, p = A.shape[1], B.shape[2], C.shape[1]
        else:
            A = np.atleast_2d(A)
            n = A.shape[0]
            if A.shape != (n, n):
                raise DimensionError(f"A: expected a square matrix, got shape {A.shape}")
            B = real_array(B, "B")
            if B.ndim == 1 and B.size == n:
                B = B.reshape(n, 1)
            if B.ndim != 2 or B.shape[0] != n:
                raise DimensionError(f"B: expected {n} rows (the states), got shape {B.shape}")
            C = np.atleast_2d(real_array(C, "C"))
            if C.ndim != 2 or C.shape[1] != n:
                raise DimensionError(f"C: expected {n} columns (the states), got shape {C.shape}")
            m, p = B.shape[1], C.shape[0]
            D = np.zeros((p, m)) if D is None else real_array(D, "D")
            if D.ndim == 0 and p == m == 1:
                D = D.reshape(1, 1)
            if D.shape != (p, m):
                raise DimensionError(f"D: expected shape ({p}, {m}), got {D.shape}")
        for name, mat in (("A", A), ("B", B), ("C", C), ("D", D)):
            check_finite(mat, name)
        # Own copies, read-only: the model is immutable and the caller's arrays stay writable.
        self._A, self._B, self._C, self._D = (np.array(M, dtype=float) for M in (A, B, C, D))
        for mat in self._mats():
            mat.setflags(write=False)
        self._dt = None if dt is None else positive_float(dt, "dt")
        self.state_names = _names(state_names, n, "x", "state_names")
        self.input_names = _names(input_names, m, "u", "input_names")
        self.output_names = _names(output_names, p, "y", "output_names")
        self._relative_degrees: tuple[int, ...] | None = None
        if relative_degree is not None:
            self._relative_degrees = self._given_degrees(relative_degree)

    # -- matrices and sizes -------------------------------------------------
    A = property(lambda self: self._A, doc="State matrix, ``(n, n)`` (``(T, n, n)`` if LTV).")
    B = property(lambda self: self._B, doc="Input matrix, ``(n, m)`` (``(T, n, m)`` if LTV).")
    C = property(lambda self: self._C, doc="Output matrix, ``(p, n)`` (``(T, p, n)`` if LTV).")
    D = property(lambda self: self._D, doc="Feedthrough, ``(p, m)`` (``(T, p, m)`` if LTV).")
    dt = property(lambda self: self._dt, doc="Sample time in s, ``None`` if continuous.")

    @property
    def n_states(self) -> int:
        """Number of states ``n``."""
        return self._A.shape[-1]

    @property
    def n_inputs(self) -> int:
        """Number of inputs ``m``."""
        return self._B.shape[-1]

    @property
    def n_outputs(self) -> int:
        """Number of outputs ``p``."""
        return self._C.shape[-2]

    @property
    def is_time_varying(self) -> bool:
        """``True`` when the model holds per-sample matrices ``A_t, B_t, C_t, D_t``."""
        return self._A.ndim == 3

    @property
    def horizon(self) -> int | None:
        """``T``, the number of samples with matrices (``None`` for a constant model)."""
        return self._A.shape[0] if self.is_time_varying else None

    def matrices(self, T: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(A_t, B_t, C_t, D_t)`` for ``t = 0 .. T-1``, each stacked ``(T, rows, cols)``.

        A constant model repeats its matrices (as read-only broadcast views).

        Parameters
        ----------
        T : int
            Samples wanted; at most :attr:`horizon` for a time-varying model.
        """
        T = positive_int(T, "T")
        if not self.is_time_varying:
            return tuple(np.broadcast_to(M, (T, *M.shape)) for M in self._mats())
        if T > self.horizon:
            raise DimensionError(
                f"matrices: the model has matrices for {self.horizon} samples, {T} were asked"
            )
        return tuple(M[:T] for M in self._mats())

    def _mats(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return self._A, self._B, self._C, self._D

    def _require_lti(self, what: str) -> None:
        if self.is_time_varying:
            raise ModelError(
                f"{what}: expected a time-invariant model, got one with {self.horizon} "
                f"per-sample matrices"
            )

    @property
    def is_discrete(self) -> bool:
        """``True`` when the model has a sample time."""
        return self._dt is not None

    def __repr__(self) -> str:
        kind = "continuous" if self._dt is None else f"discrete, dt={self._dt:g}"
        if self.is_time_varying:
            kind += f", time-varying over {self.horizon} samples"
        return f"LinearModel(n={self.n_states}, m={self.n_inputs}, p={self.n_outputs}, {kind})"

    def _with(self, **changes: Any) -> LinearModel:
        kw = dict(
            A=self._A,
            B=self._B,
            C=self._C,
            D=self._D,
            dt=self._dt,
            state_names=self.state_names,
            input_names=self.input_names,
            output_names=self.output_names,
        )
        kw.update(changes)
        return LinearModel(**kw)

    # -- construction -------------------------------------------------------
    @classmethod
    def from_statespace(cls, obj: Any) -> LinearModel:
        """Build a model from a python-control system or anything with ``A, B, C, D``.

        python-control's ``StateSpace`` (``dt = 0`` is continuous, ``dt > 0``
        discrete) is read without python-control; a ``TransferFunction`` or
        any other ``InputOutputSystem`` it can turn into a state space goes
        through ``control.ss``. Channel names come from its labels (its
        default ``u[0]`` of a single channel reads ``u``).

        Parameters
        ----------
        obj : object
            The system; optionally ``dt`` (``None`` or ``0``: continuous; a
            positive number: the sample time in s) and ``input_labels``,
            ``output_labels``, ``state_labels``.

        Returns
        -------
        LinearModel

        Raises
        ------
        ModelError
            When ``obj`` is neither, cannot be turned into a state space, or
            has ``dt=True`` (discrete with an unspecified sample time).
        """
        from ilc_opt.systems._control import statespace_parts

        matrices, dt, names = statespace_parts(obj)
        return cls(*matrices, dt, **names)

    def to_statespace(self) -> Any:
        """This model as a python-control ``StateSpace``, with its names and ``dt``.

        Raises
        ------
        ModelError
            When python-control (optional) is not installed, or the model is
            time-varying.
        """
        from ilc_opt.systems._control import to_statespace

        return to_statespace(self)

    def discretize(self, dt: float) -> LinearModel:
        """Exact zero-order-hold discretisation with sample time ``dt``.

        Uses ``expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]`` (Van Loan), so
        ``Ad = e^{A dt}`` and ``Bd = ∫₀^dt e^{A s} ds B`` exactly.

        Parameters
        ----------
        dt : float
            Sample time in seconds, positive.

        Returns
        -------
        LinearModel
            The discrete model (``Ad``, ``Bd``, the same ``C``, ``D`` and
            channel names, sample time ``dt``).

        Raises
        ------
        ModelError
            When the model is already discrete.
        """
        dt = positive_float(dt, "dt")
        self._require_lti("discretize")
        if self.is_discrete:
            raise ModelError(f"discretize: the model is already discrete (dt={self._dt})")
        import scipy.linalg  # only discretisation needs it (keeps a law's import light)

        n, m = self.n_states, self.n_inputs
        block = np.block([[self._A, self._B], [np.zeros((m, n + m))]])
        phi = scipy.linalg.expm(block * dt)
        return self._with(A=phi[:n, :n], B=phi[:n, n:], dt=dt)

    # -- Markov parameters ---------------------------------------------------
    def markov_parameters(self, count: int) -> np.ndarray:
        """The first ``count`` Markov parameters ``D, CB, CAB, CA²B, ...``.

        Parameters
        ----------
        count : int
            How many parameters, positive (``h_0 ... h_(count-1)``).

        Returns
        -------
        ndarray, shape (count, p, m)
            Entry ``k`` is the response ``y(k)`` to a unit impulse ``u(0)``
            (``h_0 = D``, ``h_k = C A^(k-1) B``); paper eq 20 writes
            ``g_k = h_(k+r)``.
        """
        count = positive_int(count, "count")
        self._require_lti("markov_parameters")
        return _markov.markov_parameters(*self._mats(), count)

    @property
    def relative_degrees(self) -> tuple[int, ...]:
        """The delay ``r_i`` of each output channel: output ``i`` is tracked on ``y_i(r_i) ...``.

        ``r_i`` is the index of the first Markov parameter whose row ``i`` is
        non-zero (``h_0 = D``, ``h_k = C A^(k-1) B``); docs/conventions.md, time
        index. Row ``i`` of ``h_k`` counts as zero when its norm is at most
        ``RELATIVE_DEGREE_TOL = 1e-8`` times the largest norm of row ``i`` among
        ``h_0 ... h_n``. The test reads the Markov parameters only, so it does
        not change under a change of state coordinates ``(T A T⁻¹, T B, C T⁻¹)``
        or a rescaling of the output, and a feedthrough ``D`` at rounding level
        (``1e-18`` against Markov parameters of order one) is not taken for
        ``r = 0``. By Cayley–Hamilton, a channel whose first ``n + 1`` rows all
        vanish never moves: :class:`ModelError`, naming the channel.

        A time-varying model has Markov parameters
        ``h_k(t) = C_(t+k) A_(t+k-1) ... A_(t+1) B_t``; their row norms are taken
        as the largest over ``t``.

        The ``relative_degree=`` argument of the constructor overrides the
        detection.
        """
        if self._relative_degrees is None:
            self._relative_degrees = self._detect_degrees()
        return self._relative_degrees

    @property
    def relative_degree(self) -> int | tuple[int, ...]:
        """The relative degree, one ``int`` when every output shares it, else one per output.

        For a single output, or outputs with equal delays, this is the classical
        relative degree ``r`` (the index of the first non-zero Markov
        parameter); otherwise the tuple :attr:`relative_degrees`.
        """
        return compact_degrees(self.relative_degrees)

    def _given_degrees(self, value: Any) -> tuple[int, ...]:
        degrees = relative_degrees(value, self.n_outputs, "relative_degree")
        if not self.is_discrete:
            raise ModelError("relative_degree: only a discrete model has one (give dt)")
        top = self.n_states if not self.is_time_varying else self.horizon - 1
        if max(degrees) > top:
            raise ParameterError(
                f"relative_degree: expected at most {top} per output (a channel whose first "
                f"Markov parameters up to h_{top} vanish never moves), got {value!r}"
            )
        return degrees

    def markov_peaks(self) -> np.ndarray:
        """``max_k max_t |h_k(t)[i, j]|`` over ``h_0 ... h_n``, ``(p, m)``: each entry's scale.

        An entry of a Markov parameter at most ``RELATIVE_DEGREE_TOL`` times
        this is rounding, as a row is in :attr:`relative_degrees`; the ratio
        does not change when an input or an output is rescaled.
        """
        return _markov.markov_peaks(*self._mats(), self.n_states + 1, self.is_time_varying)

    def _detect_degrees(self) -> tuple[int, ...]:
        count, mats = self.n_states + 1, self._mats()
        rows = (
            np.linalg.norm(_markov.markov_parameters(*mats, count), axis=2)
            if not self.is_time_varying
            else _markov.ltv_markov_rows(*mats, count)
        )  # (count, p): ‖row i of h_k‖
        return _markov.first_nonzero_rows(rows, RELATIVE_DEGREE_TOL, self.output_names)

    # -- simulation -----------------------------------------------------------
    def simulate(self, u: Any, x0: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """Simulate the discrete model from ``x0`` (zeros by default).

        Parameters
        ----------
        u : array_like, shape (m, N)
            Inputs ``u(0) ... u(N-1)``.
        x0 : array_like, shape (n,), optional
            Initial state.

        Returns
        -------
        x : ndarray, shape (n, N + 1)
            States ``x(0) ... x(N)``.
        y : ndarray, shape (p, N)
            Outputs ``y(0) ... y(N-1)``.
        """
        self._require_discrete("simulate")
        u = as_signal(u, self.n_inputs, None, "u")
        x0 = np.zeros(self.n_states) if x0 is None else as_vector(x0, self.n_states, "x0")
        N = u.shape[1]
        if self.is_time_varying and N > self.horizon:
            raise DimensionError(f"simulate: the model has {self.horizon} samples, {N} were asked")
        x = np.concatenate([x0[:, None], self._sweep(x0, u)], axis=1)
        if not self.is_time_varying:
            return x, self._C @ x[:, :-1] + self._D @ u
        _, _, C, D = self.matrices(N)
        return x, np.einsum("tpn,nt->pt", C, x[:, :-1]) + np.einsum("tpm,mt->pt", D, u)

    @functools.cached_property
    def _sweep(self) -> StateSweep:
        """One chunked sweep whatever ``N``, built on first use, kept on the (immutable) model."""
        from ilc_opt.systems.sweep import StateSweep  # CasADi, loaded when a trial runs

        return StateSweep(self._A, self._B)

    def _require_discrete(self, what: str) -> None:
        if not self.is_discrete:
            raise ModelError(
                f"{what}: expected a discrete model, got a continuous one (dt=None); "
                f"call discretize(dt) first"
            )


def require_model(value: Any, what: str) -> LinearModel:
    """``value`` if it is a discrete :class:`LinearModel` (a python-control system is
    converted by :meth:`LinearModel.from_statespace`), else a clear error naming ``what``.

    Raises
    ------
    ParameterError
        When ``value`` is ``None``.
    ModelError
        When it is something else than a :class:`LinearModel` or a system
        python-control can turn into a state space, or a continuous one.
    """
    if value is None:
        raise ParameterError(f"{what}: expected a discrete LinearModel, got None")
    from ilc_opt.systems._control import is_control_system

    if is_control_system(value):  # a python-control system: converted, its names kept
        if getattr(value, "dt", None) in (None, 0):
            raise ModelError(
                f"{what}: expected a discrete-time system (dt > 0), got a continuous one; use "
                f"control.c2d(sys, dt)"
            )
        value = LinearModel.from_statespace(value)
    if not isinstance(value, LinearModel):
        raise ModelError(f"{what}: expected a LinearModel, got {type(value).__name__}")
    value._require_discrete(what)
    return value

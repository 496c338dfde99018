"""Linear constraints on the next trial: input bounds, rates, outputs, logged signals.

Every constraint is linear in the input change ``Δu = u_{k+1} − u_k``, and the
prediction of each constrained signal starts from what the last trial
measured: ``s_{k+1} = s_k + G_s Δu``. So model error in the free response
(the response to the reference, disturbances) does not accumulate.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from ._checks import as_signal, check_finite
from .errors import DimensionError, InfeasibleError, ModelError, ParameterError
from .linear import LinearModel
from .qp import SparsePrediction

__all__ = ["ConstraintSet", "SignalConstraint"]


def _bound(value: Any, rows: int, N: int, name: str, fill: float) -> np.ndarray:
    """A bound given as ``None``, a scalar, one value per row or a ``(rows, N)`` array."""
    if value is None:
        return np.full((rows, N), fill)
    arr = np.asarray(value, dtype=float)
    if np.any(np.isnan(arr)):
        raise DimensionError(f"{name}: expected numbers or ±inf, got NaN")
    if arr.ndim == 0:
        return np.full((rows, N), float(arr))
    if arr.shape == (rows,):
        return np.repeat(arr[:, None], N, axis=1)
    if arr.shape == (rows, N):
        return arr
    raise DimensionError(
        f"{name}: expected a scalar, {rows} values or shape ({rows}, {N}), got shape {arr.shape}"
    )


@dataclass(frozen=True)
class SignalConstraint:
    """Bounds ``lower ≤ T s + c ≤ upper`` on a logged signal ``s`` of the plant.

    Parameters
    ----------
    signal : str
        Name of the logged signal (a key of the plant's ``TrialData.signals``),
        shaped ``(q, N)``, e.g. ``"u_total"``.
    model : LinearModel
        Discrete model from the ILC signal to ``s``, on the lifted grid of
        its relative degree (``r = 0`` for a signal logged with each input
        sample, like ``u_total``).
    lower, upper : float, array_like or None
        Bounds on ``T s + c``: a scalar, one value per row or ``(rows, N)``.
    matrix : array_like, optional
        ``T``, shape ``(rows, q)``; identity by default.
    offset : array_like, optional
        ``c``, shape ``(rows,)``; zero by default.
    label : str
        A name for messages.
    """

    signal: str
    model: LinearModel
    lower: Any = None
    upper: Any = None
    matrix: Any = None
    offset: Any = None
    label: str = ""

    def transform(self) -> tuple[np.ndarray, np.ndarray]:
        """``(T, c)`` with defaults filled in and shapes checked."""
        q = self.model.n_outputs
        T = np.eye(q) if self.matrix is None else np.atleast_2d(np.asarray(self.matrix, float))
        if T.shape[1] != q:
            raise DimensionError(
                f"{self.label or self.signal}: matrix must have {q} columns (the signal's "
                f"channels), got shape {T.shape}"
            )
        c = np.zeros(T.shape[0]) if self.offset is None else np.asarray(self.offset, float)
        if c.shape != (T.shape[0],):
            raise DimensionError(
                f"{self.label or self.signal}: offset must have {T.shape[0]} values, got {c.shape}"
            )
        check_finite(T, "matrix")
        check_finite(c, "offset")
        return T, c


class ConstraintSet:
    """The constraints of a constrained law, as sparse rows on the QP variables.

    Parameters
    ----------
    model : LinearModel
        The law's model (ILC signal to outputs), for ``y_min``/``y_max``.
    u_min, u_max : float or array_like, optional
        Bounds on the next ILC input: scalar, per channel or ``(m, N)``.
    du_max : float or array_like, optional
        Bound on ``|u(t+1) − u(t)|`` within the next trial, non-negative: scalar,
        per channel or ``(m, N-1)`` (one per pair of consecutive samples).
    y_min, y_max : float or array_like, optional
        Bounds on the predicted outputs ``y_k + G Δu``.
    constraints : sequence of SignalConstraint
        Bounds on other logged signals of the closed loop.
    """

    def __init__(
        self,
        model: LinearModel,
        *,
        u_min: Any = None,
        u_max: Any = None,
        du_max: Any = None,
        y_min: Any = None,
        y_max: Any = None,
        constraints: Sequence[SignalConstraint] = (),
    ) -> None:
        self.model = model
        self.u_min, self.u_max, self.du_max = u_min, u_max, du_max
        self.y_min, self.y_max = y_min, y_max
        self.constraints = tuple(constraints)
        for c in self.constraints:
            if not isinstance(c, SignalConstraint):
                raise ModelError(f"constraints: expected SignalConstraint objects, got {c!r}")
            same_dt = c.model.dt is not None and np.isclose(c.model.dt, model.dt, rtol=1e-9, atol=0)
            if c.model.n_inputs != model.n_inputs or not same_dt:
                raise DimensionError(
                    f"{c.label or c.signal}: its model takes {c.model.n_inputs} inputs at "
                    f"dt={c.model.dt}, the law's takes {model.n_inputs} at dt={model.dt}"
                )
            c.transform()

    @property
    def empty(self) -> bool:
        """``True`` when nothing is bounded."""
        return (
            all(v is None for v in (self.u_min, self.u_max, self.du_max, self.y_min, self.y_max))
            and not self.constraints
        )

    def _pairs(self, N: int) -> list[tuple[str, np.ndarray, np.ndarray]]:
        m, p = self.model.n_inputs, self.model.n_outputs
        out = [
            (
                "u",
                _bound(self.u_min, m, N, "u_min", -np.inf),
                _bound(self.u_max, m, N, "u_max", np.inf),
            ),
            (
                "y",
                _bound(self.y_min, p, N, "y_min", -np.inf),
                _bound(self.y_max, p, N, "y_max", np.inf),
            ),
        ]
        for c in self.constraints:
            rows = c.transform()[0].shape[0]
            name = c.label or c.signal
            out.append(
                (
                    name,
                    _bound(c.lower, rows, N, f"{name}.lower", -np.inf),
                    _bound(c.upper, rows, N, f"{name}.upper", np.inf),
                )
            )
        if self.du_max is not None and np.any(_bound(self.du_max, m, N - 1, "du_max", 0) < 0):
            raise ParameterError(f"du_max: expected non-negative rate bounds, got {self.du_max}")
        for name, lo, hi in out:
            bad = np.argwhere(lo > hi)
            if bad.size:
                i, t = bad[0]
                raise InfeasibleError(
                    f"{name}: lower bound {lo[i, t]:g} exceeds upper bound {hi[i, t]:g} at "
                    f"channel {i}, sample {t}; no input can meet it"
                )
        return out

    def check_initial(self, u0: np.ndarray) -> None:
        """Refuse a first input outside the input bounds, before any trial or solve.

        Parameters
        ----------
        u0 : ndarray, shape (m, N)
            The input of the first trial (a 2-D float array; ``N`` also sets
            the length of ``(m, N)`` bounds).

        Raises
        ------
        InfeasibleError
            When ``u0`` is outside ``[u_min, u_max]`` (beyond ``1e-12``), its
            rate ``|u0(t+1) − u0(t)|`` exceeds ``du_max``, or a lower bound
            exceeds its upper bound.
        """
        u0 = np.asarray(u0, dtype=float)
        if u0.ndim != 2 or u0.shape[0] != self.model.n_inputs:
            raise DimensionError(f"u0: expected shape ({self.model.n_inputs}, N), got {u0.shape}")
        m, N = u0.shape
        _, lo, hi = self._pairs(N)[0]
        bad = np.argwhere((u0 < lo - 1e-12) | (u0 > hi + 1e-12))
        if bad.size:
            i, t = bad[0]
            raise InfeasibleError(
                f"u0: expected the first input within [u_min, u_max], got {u0[i, t]:g} outside "
                f"[{lo[i, t]:g}, {hi[i, t]:g}] at channel {i}, sample {t}"
            )
        if self.du_max is not None and N > 1:
            rate = _bound(self.du_max, m, N - 1, "du_max", np.inf)
            bad = np.argwhere(np.abs(np.diff(u0, axis=1)) > rate + 1e-12)
            if bad.size:
                i, t = bad[0]
                raise InfeasibleError(f"u0: its rate exceeds du_max at channel {i}, sample {t}")

    def models(self) -> list[LinearModel]:
        """The models whose predictions the constraints need (for :class:`SparsePrediction`)."""
        out = [self.model] if self.y_min is not None or self.y_max is not None else []
        return out + [c.model for c in self.constraints]

    def structure(self, pred: SparsePrediction) -> tuple:
        """Trial-independent rows: the rate differences and one map per bounded signal.

        Build it once per trial length and pass it to :meth:`rows`.

        Parameters
        ----------
        pred : SparsePrediction
            The QP variables of one trial of ``N = pred.N`` samples; it must
            have registered every model of :meth:`models`.

        Returns
        -------
        tuple
            ``(diff, maps)``: ``diff``, sparse ``((N-1) m, N m)``, takes the
            time-major ``Δu`` to its sample-to-sample differences; ``maps``
            holds one sparse matrix on ``z`` per signal, the outputs first
            (``M z = G Δu``, or ``None`` when they are not bounded), then one
            per :class:`SignalConstraint` (``(I_N ⊗ T) G_s Δu``).
        """
        N, m = pred.N, self.model.n_inputs
        diff = sp.kron(sp.eye(N - 1, N, k=1) - sp.eye(N - 1, N), sp.eye(m), format="csr")
        bounded_y = self.y_min is not None or self.y_max is not None
        maps = [pred.output_map(self.model) if bounded_y else None]
        for c in self.constraints:
            T, _ = c.transform()
            maps.append(sp.kron(sp.eye(N), T, format="csr") @ pred.output_map(c.model))
        return diff, maps

    def rows(
        self,
        pred: SparsePrediction,
        structure: tuple,
        u: np.ndarray,
        y: np.ndarray | None,
        signals: dict[str, np.ndarray] | None,
    ) -> tuple[sp.csr_matrix | None, np.ndarray | None, np.ndarray, np.ndarray]:
        """``(G, h, lb, ub)`` for ``G z ≤ h`` and ``lb ≤ Δu ≤ ub`` at the current trial.

        Rows whose bound is infinite are left out.

        Parameters
        ----------
        pred : SparsePrediction
            The QP variables ``z = [Δu; X_1; ...]`` of one trial, the one
            :meth:`structure` was built from.
        structure : tuple
            What :meth:`structure` returned for ``pred``.
        u : ndarray, shape (m, N)
            The last trial's input ``u_k``; the bounds act on ``u_k + Δu``.
        y : ndarray, shape (p, N) or None
            The last trial's measured outputs ``y_k``, from which the output
            bounds predict ``y_k + G Δu``. Required when ``y_min`` or ``y_max``
            bounds anything, ignored otherwise.
        signals : dict of str to ndarray or None
            The last trial's logged signals, each ``(k, N)``; every
            :class:`SignalConstraint` predicts from ``signals[c.signal]``.
            Required when there are signal constraints, ignored otherwise.

        Returns
        -------
        G : scipy.sparse.csr_matrix or None
            Inequality rows on ``z``; ``None`` when only the input bounds
            constrain the trial.
        h : ndarray or None
            Their right-hand sides; ``None`` with ``G``.
        lb, ub : ndarray, shape (pred.size,)
            Box bounds on ``z``: ``u_min − u_k`` and ``u_max − u_k`` on the
            ``Δu`` part (time-major), ``∓inf`` on the states.

        Raises
        ------
        DimensionError
            When ``y`` or a constrained signal is needed but missing, or a
            signal has the wrong shape.
        InfeasibleError
            When a lower bound exceeds its upper bound.
        """
        N, m = pred.N, self.model.n_inputs
        pairs = self._pairs(N)
        diff, maps = structure
        lb = np.full(pred.size, -np.inf)
        ub = np.full(pred.size, np.inf)
        _, ulo, uhi = pairs[0]
        lb[: m * N] = (ulo - u).T.reshape(-1)
        ub[: m * N] = (uhi - u).T.reshape(-1)
        blocks: list[tuple[sp.csr_matrix, np.ndarray, np.ndarray]] = []
        if self.du_max is not None:
            rate = _bound(self.du_max, m, N - 1, "du_max", np.inf).T.reshape(-1)
            du_k = diff @ u.T.reshape(-1)
            blocks.append(
                (
                    sp.hstack(
                        [diff, sp.csr_matrix((diff.shape[0], pred.size - m * N))], format="csr"
                    ),
                    -rate - du_k,
                    rate - du_k,
                )
            )
        for (name, lo, hi), M, c in zip(pairs[1:], maps, (None, *self.constraints), strict=True):
            if M is None or (np.all(np.isinf(lo)) and np.all(np.isinf(hi))):
                continue
            if c is None:
                if y is None:
                    raise DimensionError(f"{name}: needs the measured outputs y of the last trial")
                now = as_signal(y, self.model.n_outputs, N, "y")
                base = now.T.reshape(-1)
            else:
                now = self._signal(c, signals, N)
                T, off = c.transform()
                base = (T @ now + off[:, None]).T.reshape(-1)
            blocks.append((M, lo.T.reshape(-1) - base, hi.T.reshape(-1) - base))
        if not blocks:
            return None, None, lb, ub
        G_rows, h_rows = [], []
        for M, lo, hi in blocks:
            up, down = np.isfinite(hi), np.isfinite(lo)
            G_rows += [M[up], -M[down]]
            h_rows += [hi[up], -lo[down]]
        return sp.vstack(G_rows, format="csr"), np.concatenate(h_rows), lb, ub

    @staticmethod
    def _signal(c: SignalConstraint, signals: dict[str, np.ndarray] | None, N: int) -> np.ndarray:
        if not signals or c.signal not in signals:
            have = sorted(signals) if signals else []
            raise DimensionError(
                f"{c.label or c.signal}: expected the plant to log signal {c.signal!r}, "
                f"it logs {have}"
            )
        s = np.asarray(signals[c.signal], dtype=float)
        if s.shape != (c.model.n_outputs, N):
            raise DimensionError(
                f"{c.signal}: expected shape {(c.model.n_outputs, N)}, got {s.shape}"
            )
        return s

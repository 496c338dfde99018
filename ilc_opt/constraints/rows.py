"""Linear constraints on the next trial: input bounds, rates, outputs, logged signals.

Every constraint is linear in the input change ``Δu = u_{k+1} − u_k``, and the
prediction of each constrained signal starts from what the last trial
measured: ``s_{k+1} = s_k + G_s Δu``. So model error in the free response
(the response to the reference, disturbances) does not accumulate.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import scipy.sparse as sp

from ilc_opt._checks import as_signal
from ilc_opt.constraints.bounds import Bounds
from ilc_opt.constraints.rate_rows import rate_rows, stack_carried
from ilc_opt.constraints.signal import SignalConstraint, per_sample_bound
from ilc_opt.errors import DimensionError, InfeasibleError, ParameterError
from ilc_opt.qp.solve import SparsePrediction
from ilc_opt.systems.linear import LinearModel

__all__ = ["PosedBounds"]


class PosedBounds:
    """A constrained law's :class:`~ilc_opt.Bounds` posed on its model: sparse rows on the QP.

    What they measure on a trial (how far a prediction passes them, ...) is in
    :mod:`ilc_opt.constraints.measures`, which reads them through :meth:`bands`,
    :meth:`logged` and :meth:`values`.

    Parameters
    ----------
    model : LinearModel
        The law's model (ILC signal to outputs), for ``y_min``/``y_max``.
    bounds : Bounds
        What the next trial keeps within; the models of its
        :class:`SignalConstraint` s must take the law's inputs at its ``dt``.
    """

    def __init__(self, model: LinearModel, bounds: Bounds) -> None:
        self.model, self.bounds = model, bounds
        for c in self.signal_bounds:
            same_dt = c.model.dt is not None and np.isclose(c.model.dt, model.dt, rtol=1e-9, atol=0)
            if c.model.n_inputs != model.n_inputs or not same_dt:
                raise DimensionError(
                    f"{c.name}: its model takes {c.model.n_inputs} inputs at "
                    f"dt={c.model.dt}, the law's takes {model.n_inputs} at dt={model.dt}"
                )
            c.transform()

    @property
    def signal_bounds(self) -> tuple[SignalConstraint, ...]:
        """The bounds' :class:`SignalConstraint` s (``bounds.signal_bounds``)."""
        return self.bounds.signal_bounds

    def with_models(self, model: LinearModel, signal_models: Sequence[LinearModel]) -> PosedBounds:
        """The same bounds on other models: ``model`` for the outputs, one per signal constraint.

        Used to pose the constraints on a linearisation along a predicted trial
        (:class:`~ilc_opt.NonlinearPrediction`).

        Parameters
        ----------
        model : LinearModel
            Replaces the law's model (for the output bounds).
        signal_models : sequence of LinearModel
            One per :class:`SignalConstraint`, in order, replacing its model.

        Returns
        -------
        PosedBounds
        """
        if len(signal_models) != len(self.signal_bounds):
            raise DimensionError(
                f"with_models: expected {len(self.signal_bounds)} signal models, got "
                f"{len(signal_models)}"
            )
        moved = [
            replace(c, model=m) for c, m in zip(self.signal_bounds, signal_models, strict=True)
        ]
        return PosedBounds(model, replace(self.bounds, signal_bounds=moved))

    def check_signals(self, logged: Sequence[str] | None) -> None:
        """Refuse a constraint on a signal the plant does not log.

        Parameters
        ----------
        logged : sequence of str or None
            The names the plant logs (``plant.signal_names``); ``None`` when
            the plant does not say, and nothing is checked.

        Raises
        ------
        DimensionError
            Naming the constraint, its signal and the logged names.
        """
        if logged is None:
            return
        for c in self.signal_bounds:
            if c.signal not in logged:
                raise DimensionError(
                    f"{c.name}: constrains signal {c.signal!r}, but the plant logs only "
                    f"{sorted(logged)}"
                )

    def bands(self, N: int) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """``(name, lower, upper)`` per sample of the inputs, the outputs and each constraint.

        In this order: ``"u"`` ``(m, N)``, ``"y"`` ``(p, N)``, then one per
        :class:`SignalConstraint` (its rows of ``T s + c``, ``(rows, N)``); ``∓inf``
        where a side is free.

        Raises
        ------
        ParameterError
            When a ``du_max`` is negative.
        InfeasibleError
            When a lower bound exceeds its upper bound (naming channel and sample).
        """
        m, p = self.model.n_inputs, self.model.n_outputs
        out = [
            (
                "u",
                per_sample_bound(self.bounds.u_min, m, N, "u_min", -np.inf),
                per_sample_bound(self.bounds.u_max, m, N, "u_max", np.inf),
            ),
            (
                "y",
                per_sample_bound(self.bounds.y_min, p, N, "y_min", -np.inf),
                per_sample_bound(self.bounds.y_max, p, N, "y_max", np.inf),
            ),
        ]
        for c in self.signal_bounds:
            rows = c.transform()[0].shape[0]
            out.append(
                (
                    c.name,
                    per_sample_bound(c.lower, rows, N, f"{c.name}.lower", -np.inf),
                    per_sample_bound(c.upper, rows, N, f"{c.name}.upper", np.inf),
                )
            )
        if self.bounds.du_max is not None and np.any(
            per_sample_bound(self.bounds.du_max, m, N - 1, "du_max", 0) < 0
        ):
            raise ParameterError(
                f"du_max: expected non-negative rate bounds, got {self.bounds.du_max}"
            )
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
        _, lo, hi = self.bands(N)[0]
        bad = np.argwhere((u0 < lo - 1e-12) | (u0 > hi + 1e-12))
        if bad.size:
            i, t = bad[0]
            raise InfeasibleError(
                f"u0: expected the first input within [u_min, u_max], got {u0[i, t]:g} outside "
                f"[{lo[i, t]:g}, {hi[i, t]:g}] at channel {i}, sample {t}"
            )
        if self.bounds.du_max is not None and N > 1:
            rate = per_sample_bound(self.bounds.du_max, m, N - 1, "du_max", np.inf)
            bad = np.argwhere(np.abs(np.diff(u0, axis=1)) > rate + 1e-12)
            if bad.size:
                i, t = bad[0]
                raise InfeasibleError(f"u0: its rate exceeds du_max at channel {i}, sample {t}")

    def models(self) -> list[LinearModel]:
        """The models whose predictions the constraints need (for :class:`SparsePrediction`)."""
        out = [self.model] if self.bounds.bounds_outputs else []
        return out + [c.model for c in self.signal_bounds]

    def structure(self, pred: SparsePrediction) -> tuple:
        """Trial-independent rows: the rate differences and one map per bounded signal.

        Build it once per trial length (and model) and pass it to :meth:`PosedBounds.rows`.

        Parameters
        ----------
        pred : SparsePrediction
            The QP variables of one trial of ``N = pred.N`` samples; it must
            have registered every model of :meth:`models`.

        Returns
        -------
        tuple
            ``(diff, maps, steps, stages)``: ``diff``, sparse ``((N-1) m, N m)``,
            takes the time-major ``Δu`` to its sample-to-sample differences;
            ``maps`` holds one sparse matrix on ``z`` per signal, the outputs
            first (``M z = G Δu``, or ``None`` when they are not bounded),
            then one per :class:`SignalConstraint` (``(I_N ⊗ T) G_s Δu``);
            ``steps`` one per constraint, the time difference of its rows
            (``None`` without a rate limit); ``stages`` the stage of each of
            their rows (:meth:`row_stages`).
        """
        N, m = pred.N, self.model.n_inputs
        step = sp.eye(N - 1, N, k=1) - sp.eye(N - 1, N)
        diff = sp.kron(step, sp.eye(m), format="csr")
        maps = [pred.output_map(self.model) if self.bounds.bounds_outputs else None]
        steps = []
        for c in self.signal_bounds:
            T, _ = c.transform()
            maps.append(sp.kron(sp.eye(N), T, format="csr") @ pred.output_map(c.model))
            rows = T.shape[0]
            steps.append(None if c.rate is None else sp.kron(step, sp.eye(rows), format="csr"))
        return diff, maps, steps, self.row_stages(pred)

    def row_stages(self, pred: SparsePrediction) -> tuple:
        """The stage of each row of :meth:`structure` (of the stage-wise QP, ``w_t = (x_t, v_t)``).

        A rate row ``Δu(t+1) − Δu(t)`` is in stage ``t + 1`` (whose state carries
        ``Δu(t)``); a signal row at sample ``k`` where its output map puts it
        (:meth:`~ilc_opt.qp.prediction.SparsePrediction.output_stages`; the earliest
        of the outputs ``T``'s row reads); a signal's rate row at ``t`` in stage
        ``t + 1`` (reading sample ``t`` carried from stage ``t`` where that sample is
        there, :mod:`~ilc_opt.constraints.rate_rows`).

        Returns
        -------
        tuple
            ``(diff, maps, rates)``: ``(N-1) m`` stages, then one array per map
            (``None`` where the map is) and one per rate (``None`` likewise).
        """
        N, m = pred.N, self.model.n_inputs
        diff = np.repeat(np.arange(1, N), m)
        maps = [pred.output_stages(self.model).reshape(-1) if self.bounds.bounds_outputs else None]
        rates = []
        for c in self.signal_bounds:
            T, _ = c.transform()
            own = pred.output_stages(c.model)  # (N, q)
            rows = np.stack(
                [own[:, T[j] != 0].min(axis=1, initial=N) for j in range(T.shape[0])], axis=1
            )
            rows = np.minimum(rows, np.arange(N)[:, None] + 1)  # a zero row: its sample's
            maps.append(rows.reshape(-1))
            rates.append(None if c.rate is None else np.repeat(np.arange(1, N), T.shape[0]))
        return diff, maps, rates

    def values(self, c: SignalConstraint, signal: np.ndarray) -> np.ndarray:
        """``T s + c`` of a constraint for a signal ``(q, N)``: the constrained rows.

        Parameters
        ----------
        c : SignalConstraint
            The constraint.
        signal : ndarray, shape (q, N)
            Its signal.

        Returns
        -------
        ndarray, shape (rows, N)
        """
        T, off = c.transform()
        return T @ signal + off[:, None]

    def logged(
        self, c: SignalConstraint, signals: dict[str, np.ndarray] | None, N: int
    ) -> np.ndarray:
        """The signal ``signals[c.signal]`` that ``c`` constrains, checked: ``(q, N)``.

        Raises
        ------
        DimensionError
            When the signal is missing (naming the logged ones) or not ``(q, N)``.
        """
        if not signals or c.signal not in signals:
            have = sorted(signals) if signals else []
            raise DimensionError(
                f"{c.name}: expected the plant to log signal {c.signal!r}, it logs {have}"
            )
        s = np.asarray(signals[c.signal], dtype=float)
        if s.shape != (c.model.n_outputs, N):
            raise DimensionError(
                f"{c.signal}: expected shape {(c.model.n_outputs, N)}, got {s.shape}"
            )
        return s

    def rows(
        self,
        pred: SparsePrediction,
        structure: tuple,
        u: np.ndarray,
        y: np.ndarray | None,
        signals: dict[str, np.ndarray] | None,
        margins: dict[int, np.ndarray] | None = None,
        backoff: float = 0.0,
    ) -> tuple[sp.csr_matrix | None, Any, Any, np.ndarray, np.ndarray, np.ndarray, Any]:
        """``(G, lower, upper, lb, ub, stage, carried)``: ``lower ≤ (G + U F) z ≤ upper``,
        ``lb ≤ Δu ≤ ub``.

        Each bounded row comes once with both its sides (``∓inf`` where one
        side is free); rows with neither side finite are left out.

        Parameters
        ----------
        pred : SparsePrediction
            The QP variables ``z = [Δu; X_1; ...]`` of one trial, the one
            :meth:`structure` was built from.
        structure : tuple
            What :meth:`structure` returned for ``pred``.
        u : ndarray, shape (m, N)
            The input about which the QP is posed (the last trial's ``u_k``);
            the bounds act on ``u + Δu``.
        y : ndarray, shape (p, N) or None
            The outputs at ``u`` (measured, or predicted), from which the
            output bounds predict ``y + G Δu``. Required when ``y_min`` or
            ``y_max`` bounds anything, ignored otherwise.
        signals : dict of str to ndarray or None
            The signals at ``u``, each ``(k, N)``; every
            :class:`SignalConstraint` predicts from ``signals[c.signal]``
            and linearises a ``rate_of`` there. Required when there are
            signal constraints, ignored otherwise.
        margins : dict of int to ndarray, optional
            Tightening: key 0 shrinks the output bounds, key ``i ≥ 1`` those
            of constraint ``i − 1``, each by its values (per row, or
            ``(rows, N)``) from both sides; a margin is capped at 45 % of the
            band it shrinks, so the band never closes.
        backoff : float
            A further shrink of every finite output and signal band by this
            fraction of its width from both sides, and of every signal rate
            limit by this fraction of itself: the QP's solution then keeps the
            true bounds even when its prediction is off by up to that much
            (the sequential QPs pass their tolerance).

        Returns
        -------
        G : scipy.sparse.csr_matrix or None
            Inequality rows on ``z``; ``None`` when only the input bounds
            constrain the trial.
        lower, upper : ndarray or None
            Their two sides; ``None`` with ``G``.
        lb, ub : ndarray, shape (pred.size,)
            Box bounds on ``z``: ``u_min − u`` and ``u_max − u`` on the
            ``Δu`` part (time-major), ``∓inf`` on the states.
        stage : ndarray of int
            The stage of each row of ``G`` (:meth:`row_stages`).
        carried : CarriedRows or None
            The signal rows that rate rows read from the stage before (``U F`` of the
            rows, :func:`~ilc_opt.constraints.rate_rows.rate_rows`); ``None`` when none does.

        Raises
        ------
        DimensionError
            When ``y`` or a constrained signal is needed but missing, or a
            signal has the wrong shape.
        InfeasibleError
            When a lower bound exceeds its upper bound.
        """
        N, m = pred.N, self.model.n_inputs
        pairs = self.bands(N)
        diff, maps, steps, (diff_stage, map_stages, rate_stages) = structure
        lb = np.full(pred.size, -np.inf)
        ub = np.full(pred.size, np.inf)
        _, ulo, uhi = pairs[0]
        lb[: m * N] = (ulo - u).T.reshape(-1)
        ub[: m * N] = (uhi - u).T.reshape(-1)
        pad = lambda M: sp.hstack(  # noqa: E731 - a map on Δu, widened to z
            [M, sp.csr_matrix((M.shape[0], pred.size - m * N))], format="csr"
        )
        blocks: list[tuple[sp.csr_matrix, np.ndarray, np.ndarray]] = []
        stages: list[np.ndarray] = []
        carried: dict[int, Any] = {}  # CarriedRows, by block
        if self.bounds.du_max is not None:
            rate = per_sample_bound(self.bounds.du_max, m, N - 1, "du_max", np.inf).T.reshape(-1)
            du_k = diff @ u.T.reshape(-1)
            blocks.append((pad(diff), -rate - du_k, rate - du_k))
            stages.append(diff_stage)
        margins = margins or {}
        for i, ((name, lo, hi), M) in enumerate(zip(pairs[1:], maps, strict=True)):
            c = None if i == 0 else self.signal_bounds[i - 1]
            if M is None:
                continue
            if c is None:
                if y is None:
                    raise DimensionError(f"{name}: needs the measured outputs y of the last trial")
                now = as_signal(y, self.model.n_outputs, N, "y")
            else:
                now = self.values(c, self.logged(c, signals, N))
            if i in margins:
                lo, hi = _tightened(lo, hi, margins[i])
            if backoff > 0:
                lo, hi = _tightened(lo, hi, backoff * np.where(np.isfinite(hi - lo), hi - lo, 0.0))
            if not (np.all(np.isinf(lo)) and np.all(np.isinf(hi))):
                base = now.T.reshape(-1)
                blocks.append((M, lo.T.reshape(-1) - base, hi.T.reshape(-1) - base))
                stages.append(map_stages[i])
            if c is not None and c.rate is not None:
                *block, carry = rate_rows(c, now, steps[i - 1], M, map_stages[i], backoff)
                if carry is not None:
                    carried[len(blocks)] = carry
                blocks.append(tuple(block))
                stages.append(rate_stages[i - 1])
        if not blocks:
            return None, None, None, lb, ub, np.zeros(0, np.int64), None
        # Each row once, with both its sides; a row with neither finite is left out.
        finite = [np.isfinite(lo) | np.isfinite(hi) for _, lo, hi in blocks]
        G = sp.vstack([M[f] for (M, _, _), f in zip(blocks, finite, strict=True)], format="csr")
        lower, upper = (
            np.concatenate([block[side][f] for block, f in zip(blocks, finite, strict=True)])
            for side in (1, 2)
        )
        stage = np.concatenate([s[f] for s, f in zip(stages, finite, strict=True)])
        return G, lower, upper, lb, ub, stage, stack_carried(carried, finite)


def _tightened(lo: np.ndarray, hi: np.ndarray, margin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``[lo + d, hi − d]`` with ``d = min(margin, 0.45 (hi − lo))`` (finite bands only)."""
    d = np.broadcast_to(np.asarray(margin, dtype=float).reshape(lo.shape[0], -1), lo.shape)
    d = np.maximum(d, 0.0)
    band = hi - lo
    d = np.where(np.isfinite(band), np.minimum(d, 0.45 * band), d)
    return lo + d, hi - d

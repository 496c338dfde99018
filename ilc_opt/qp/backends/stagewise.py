"""The ``"stagewise"`` backend of the constrained laws: a structured interior point, PIQP behind it.

A trial's sparse QP (:class:`~ilc_opt.qp.solve.SparsePrediction`) is, stage by
stage, an optimal-control QP, and the law emits it as one value that says which
stage each of its cost and inequality rows belongs to
(:class:`~ilc_opt.qp.stage_form.TrialQP`). :class:`StagewiseWorkspace` takes that
value alone, writes it by those stages (:func:`~ilc_opt.qp.stages.stage_qp`) and
solves it by Mehrotra's
interior-point method with one Riccati factorisation per iteration
(:class:`~ilc_opt.qp.backends._stage_ipm.StageIPM`): O(N) work with a small constant,
against a general sparse LDLᵀ of the whole KKT matrix in PIQP.

It solves what PIQP solves: a QP that is not stage-wise (a row the law tags with
no stage), or an interior-point run that stops short of the tolerances (iteration limit, a
Riccati pivot lost), goes to PIQP (:class:`~ilc_opt.qp.backends.piqp.PIQPWorkspace`,
:data:`~ilc_opt.qp.settings.PIQP_DEFAULTS`), whose failures are typed
(:class:`~ilc_opt.InfeasibleError`, :class:`~ilc_opt.SolverError`), given the
flat QP of the value's one adapter (:meth:`~ilc_opt.qp.stage_form.TrialQP.flat`).
The result says which one solved (``QPResult.solver``).

Across trials of one size the structure (stage matrices, compiled steps) is
kept while the QP's structure stays the same
(:meth:`~ilc_opt.qp.stage_form.TrialQP.same_structure`); only the linear term
and the bounds are read again.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np
import scipy.sparse as sp

from ilc_opt.qp.backends._stage_ipm import (
    IPM_DEFAULTS,
    StageIPM,
    _Steps,
    interior_structure,
    union_pattern,
)
from ilc_opt.qp.backends.piqp import PIQP_DEFAULTS, PIQPWorkspace
from ilc_opt.qp.result import Backend, _result, two_sided_duals
from ilc_opt.qp.stage_form import TrialQP
from ilc_opt.qp.stages import StageQP, box_sides, stage_qp

__all__ = ["STAGEWISE", "StagewiseWorkspace"]


class StagewiseWorkspace:
    """One constrained-law QP kept across trials (module docstring).

    Parameters
    ----------
    fallback : dict, optional
        PIQP settings of the fallback (:data:`~ilc_opt.qp.settings.PIQP_DEFAULTS`
        by default).
    **settings
        :data:`~ilc_opt.qp.backends._stage_ipm.IPM_DEFAULTS` overrides.

    Attributes
    ----------
    fallbacks : int
        Solves that went to PIQP.
    """

    def __init__(self, fallback: dict[str, Any] | None = None, **settings: Any) -> None:
        self.settings = {**IPM_DEFAULTS, **settings}
        self.fallback = PIQPWorkspace(**(PIQP_DEFAULTS if fallback is None else fallback))
        self.fallbacks = 0
        self._key: tuple[TrialQP, float] | None = None
        self._qp: StageQP | None = None
        self._steps: tuple[tuple, _Steps] | None = None
        self._norms: tuple[np.ndarray, np.ndarray] = (np.zeros(0), np.zeros(0))

    def _stages(self, trial: TrialQP, scale: float) -> StageQP | None:
        """The stages of ``trial``, their structure kept while the QP's stays the same (and
        the largest entry of each row of ``G`` and of the dynamics, for the multipliers)."""
        # Its own copy of the rows, canonical: the caller's may be sorted later.
        keyed, old = replace(trial, G=_canonical(trial.G)), self._key
        same = old is not None and old[1] == scale and keyed.same_structure(old[0])
        if same and self._qp is not None:
            return self._qp.with_vectors(trial, scale)
        self._key = (keyed, scale)
        self._qp = stage_qp(keyed, scale)
        self._norms = tuple(_row_norms(M) for M in (keyed.rows(), trial.form.dynamics))
        return self._qp

    def _compiled(self, qp: StageQP) -> _Steps:
        """The per-stage steps of ``qp``, built again only when its constants change."""
        consts = (qp.A, qp.B)
        if qp.A.ndim == 3:  # the pattern of the interior stages' A_t, B_t (their values are data)
            consts = union_pattern(qp.A[1 : qp.N]) + union_pattern(qp.B[1 : qp.N])
        if qp.const:
            consts += (qp.H, qp.D)
        else:  # the structure of the stage matrices (their values are data)
            lead, _, ((hr, hc), (dr, dc)) = interior_structure(qp)
            consts += (lead, hr, hc, dr, dc)
        key = (qp.n, qp.m, qp.d.shape[1], qp.A.ndim, qp.const, *(c.tobytes() for c in consts))
        if self._steps is None or self._steps[0] != key:
            self._steps = (key, _Steps(qp))
        return self._steps[1]

    def solve(self, trial: TrialQP, initvals: np.ndarray | None = None) -> Any:
        """Minimise ``½ zᵀ P z + qᵀ z`` s.t. ``lower ≤ G z ≤ upper``, the dynamics, ``lb ≤ z ≤ ub``.

        Parameters
        ----------
        trial : TrialQP
            The QP, as the law posed it: the stages of its cost and inequality rows
            are read from it.
        initvals : ndarray, optional
            Ignored by the interior-point method (it starts from its own point); PIQP's
            warm start when it goes there.

        Returns
        -------
        QPResult
            ``solver`` is ``"stagewise"``, or ``"piqp"`` when PIQP solved it.

        Raises
        ------
        InfeasibleError, SolverError
            From PIQP, when neither solves it.
        """
        start = time.perf_counter()
        # The objective scaled to a unit largest Hessian entry as every backend does; the
        # rows are scaled by the stage form itself (after moving them to their stage).
        P = sp.csc_matrix(trial.form.hessian)
        scale = float(np.abs(P.data).max()) if P.nnz else 1.0
        scale = scale if scale > 0 else 1.0
        P, q = P / scale, np.asarray(trial.q, dtype=float) / scale
        qp = self._stages(trial, scale)
        if qp is not None and qp.N > 2:
            ipm = StageIPM(qp, self._compiled(qp), **self.settings)
            built = time.perf_counter()
            out = ipm.run()
            w, lam, costates, converged = out if out is not None else (None,) * 3 + (False,)
            if converged and np.all(np.isfinite(w)):
                z = qp.to_z(w)
                duals = _duals(qp, lam, costates, self._norms, trial.lb, trial.ub)
                k = 0 if trial.G is None or trial.upper is None else trial.upper.size
                duals["ineq"] = two_sided_duals(duals["ineq"], qp.up, qp.down, k)
                solved = time.perf_counter() - built
                return _result(
                    z,
                    P,
                    q,
                    scale,
                    "solved",
                    "stagewise",
                    built - start,
                    solved,
                    duals,
                    ipm.iterations,
                )
        self.fallbacks += 1
        return self.fallback.solve(**trial.flat(), initvals=initvals)


def _canonical(M) -> sp.csr_matrix | None:
    """A CSR copy of ``M`` with sorted indices and no duplicates (``None`` stays)."""
    if M is None:
        return None
    M = sp.csr_matrix(M, copy=True)
    M.sum_duplicates()
    return M


def _row_norms(M) -> np.ndarray:
    """The largest magnitude in each row of ``M`` (1 for an empty row); none for ``None``."""
    if M is None or M.shape[0] == 0:
        return np.zeros(0)
    norms = np.asarray(abs(sp.csr_matrix(M)).max(axis=1).todense()).reshape(-1)
    return np.where(norms > 0, norms, 1.0)


def _duals(qp: StageQP, lam, costates, norms, lb, ub) -> dict[str, np.ndarray]:
    """Multipliers of the preconditioned problem (unit rows, scaled objective) of the
    one-sided rows and the box, as :func:`~ilc_opt.qp.solve.solve_qp` reports them
    (``norms``: the largest entry of each two-sided row and of each dynamics row)."""
    norm_G, norm_A = norms
    if norm_G.size:  # each one-sided row's: its two-sided row's
        norm_G = norm_G[np.concatenate([qp.up, qp.down])]
    k, sides = norm_G.size, list(box_sides(lb, ub))
    rows = np.zeros(k + sum(at.size for _, at, _ in sides))
    rows[qp.row_of[qp.mask]] = lam[qp.mask] / qp.row_scale[qp.mask]
    box, start = np.zeros(qp.var_stage.size), k
    for sign, at, _ in sides:
        box[at] += sign * rows[start : start + at.size]
        start += at.size
    eq = np.zeros(qp.x_index.size)
    if norm_A.size:
        # Row r of the dynamics defines state variable m N + r; its multiplier is minus
        # that state's costate (times the row's scale, as the rows are preconditioned).
        eq[qp.x_index - qp.v_index.size] = -costates[:, : qp.n_x]
        eq = eq * norm_A
    no_box = lb is None and ub is None
    return {"ineq": rows[:k] * norm_G, "eq": eq, "box": np.zeros(0) if no_box else box}


#: ilc-opt's own interior point on the stage-wise QP of a constrained law: it needs the
#: law's stages, so it has no one-off ``solve`` (:func:`~ilc_opt.qp.solve.solve_qp`
#: refuses it), only a workspace.
STAGEWISE = Backend(
    "stagewise",
    "ilc-opt (it is ilc-opt's own)",
    None,
    workspace=lambda settings: StagewiseWorkspace(**settings),
    setting_names=lambda: set(IPM_DEFAULTS) | {"fallback"},
)

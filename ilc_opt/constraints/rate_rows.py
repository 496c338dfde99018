"""A signal's rate limit as rows of a trial QP: linearised, each row in its stage.

A :class:`~ilc_opt.constraints.signal.SignalConstraint` with a ``rate`` bounds
``|φ(v(t+1)) − φ(v(t))| ≤ rate`` for its rows ``v = T s + c`` (``φ`` the identity
without ``rate_of``). Linearised at the rows ``v̄`` the QP is posed at, with
``δv = M z`` their change, each limit is one two-sided row::

    −rate − Δ_t φ(v̄) ≤ φ'(v̄(t+1)) δv(t+1) − φ'(v̄(t)) δv(t) ≤ rate − Δ_t φ(v̄),

in stage ``t + 1``. Where the signal's row at sample ``t + 1`` is in stage ``t + 2``
(it reads only outputs with relative degree ``r ≥ 1``, so ``x_{t+2}``), the whole row
reads stage ``t + 1``'s variables (``x_{t+2} = A x_{t+1} + B v_{t+1}``). Where the
signal's row at sample ``t`` is in stage ``t`` (it reads an output with ``r = 0``:
``x_t`` and ``v_t``), the rate row cannot: the signal's rows are carried one stage
(:class:`~ilc_opt.qp.stage_form.CarriedRows`, ``c_{t+1} = M_t z``, a state of stage
``t + 1``) and the row reads ``φ'(v̄(t+1)) M_{t+1} z − φ'(v̄(t)) c_{t+1}``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ilc_opt.constraints.signal import SignalConstraint
from ilc_opt.qp.stage_form import CarriedRows

__all__ = ["rate_rows", "stack_carried"]


def rate_rows(
    c: SignalConstraint,
    now: np.ndarray,
    step: sp.csr_matrix,
    M: sp.csr_matrix,
    map_stage: np.ndarray,
    backoff: float = 0.0,
) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray, CarriedRows | None]:
    """The rows of ``c``'s rate limit linearised at ``now``, in their stages (module docstring).

    Parameters
    ----------
    c : SignalConstraint
        A constraint with a ``rate``.
    now : ndarray, shape (q, N)
        ``v̄``: its rows at the point the QP is posed at.
    step : scipy.sparse.csr_matrix
        ``((N-1) q, N q)``: the time differences of the rows
        (:meth:`~ilc_opt.constraints.rows.PosedBounds.structure`).
    M : scipy.sparse.csr_matrix
        ``δv = M z``: the constraint's rows over the trial, time-major ``(N q, z)``.
    map_stage : ndarray of int
        The stage of each row of ``M``
        (:meth:`~ilc_opt.constraints.rows.PosedBounds.row_stages`).
    backoff : float
        The limit is shrunk to ``(1 − backoff) rate``.

    Returns
    -------
    R : scipy.sparse.csr_matrix
        ``((N-1) q, z)``: the rows' parts on ``z`` in stage ``t + 1``.
    lower, upper : ndarray
        Their sides.
    carried : CarriedRows or None
        The rows of ``M`` carried one stage and their weights in ``R``'s rows (the whole
        rows are ``R + U F``); ``None`` when no row needs one.
    """
    q, N = now.shape
    phi, slope = c.rated(now)
    change = np.diff(phi, axis=1).T.reshape(-1)
    bound = (1.0 - backoff) * c.rate_bound(N).T.reshape(-1)
    sides = (-bound - change, bound - change)
    map_stage = np.asarray(map_stage).reshape(N, q)
    D = sp.diags(slope.T.reshape(-1))
    early = map_stage == np.arange(N)[:, None]  # sample t's rows read stage t (r = 0)
    if not early[:-1].any():
        return sp.csr_matrix(step @ D @ M), *sides, None
    ahead = sp.kron(sp.eye(N - 1, N, k=1), sp.eye(q), format="csr") @ D @ M
    e = early[:-1].reshape(-1)
    if e.all():
        R = sp.csr_matrix(ahead)
    else:  # the rows whose samples both read a next stage, whole
        whole = step @ D @ M
        R = sp.csr_matrix(sp.diags((~e).astype(float)) @ whole + sp.diags(e.astype(float)) @ ahead)
        R.eliminate_zeros()
    carried = np.flatnonzero(early.reshape(-1))  # rows of M (sample t, row j: t q + j)
    column = np.full(N * q, -1)
    column[carried] = np.arange(carried.size)
    reads = np.flatnonzero(e)  # rate row t q + j reads M's row t q + j, weight −φ'(v̄_j(t))
    use = sp.csr_matrix(
        (-slope.T.reshape(-1)[reads], (reads, column[reads])), shape=(R.shape[0], carried.size)
    )
    return R, *sides, CarriedRows(M[carried], map_stage.reshape(-1)[carried], use)


def stack_carried(carried: dict[int, CarriedRows], kept: list[np.ndarray]) -> CarriedRows | None:
    """The carried rows of blocks of rows as one :class:`CarriedRows` on the kept rows.

    Parameters
    ----------
    carried : dict
        By block (in order), those of the blocks that carry rows.
    kept : list of ndarray of bool
        Per block, which of its rows are kept (in ``G``).

    Returns
    -------
    CarriedRows or None
        ``None`` when no block carries rows.
    """
    if not carried:
        return None
    K, at, parts = sum(c.rows.shape[0] for c in carried.values()), 0, []
    for b, f in enumerate(kept):
        U = sp.coo_matrix(carried[b].use[f] if b in carried else (int(f.sum()), 0))
        parts.append(sp.csr_matrix((U.data, (U.row, U.col + at)), shape=(U.shape[0], K)))
        at += U.shape[1]
    rows = sp.vstack([c.rows for c in carried.values()], format="csr")
    stage = np.concatenate([c.stage for c in carried.values()])
    return CarriedRows(rows, stage, sp.vstack(parts, format="csr"))

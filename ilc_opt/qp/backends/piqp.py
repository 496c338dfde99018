"""PIQP: its defaults and settings; its sparse solver called directly and kept across trials.

Two things the generic qpsolvers path cannot do, and what each is worth on the
rotor-limit QP of the benchmark (Hummingbird loop, n = 15, N = 2000, measured
with PIQP's own timers):

- **Two-sided rows.** qpsolvers passes ``G x ≤ h`` only, so a band
  ``lower ≤ g x ≤ upper`` reaches PIQP as two rows ``g x ≤ upper`` and
  ``−g x ≤ −lower``. :func:`paired_rows` finds such pairs and hands PIQP one row
  ``h_l ≤ g x ≤ h_u`` (its native form): half the inequality rows in every
  KKT factorisation (0.69 → 0.47 s per solve).
- **Kept set-up.** :class:`PIQPWorkspace` sets PIQP up once (ordering and
  symbolic factorisation of the KKT matrix) and, while the matrices stay the
  same, only updates the vectors (``SparseSolver.update``) on later trials.

The solution is the same problem's: rows are only regrouped, never dropped."""

from __future__ import annotations

from time import perf_counter
from typing import Any

import numpy as np
import scipy.sparse as sp

from ilc_opt.qp.backends.via_qpsolvers import quiet, solve_via_qpsolvers
from ilc_opt.qp.result import (
    Backend,
    QPResult,
    _failed,
    _result,
    _workspace_data,
    same_matrix,
    split_data,
)

__all__ = ["PIQP", "PIQP_DEFAULTS", "PIQPWorkspace", "paired_rows"]

#: PIQP settings used unless the user passes ``solver_settings``: a duality gap of
#: 1e-10, for one or two more interior-point iterations than PIQP's own 1e-8, which
#: can leave a box-constrained projection short of the exact clip.
PIQP_DEFAULTS = {"eps_duality_gap_abs": 1e-10, "eps_duality_gap_rel": 1e-10}


def paired_rows(
    G: sp.spmatrix, h: np.ndarray
) -> tuple[sp.csc_matrix, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``G x ≤ h`` regrouped as ``h_l ≤ G₂ x ≤ h_u``, pairing rows that are negatives.

    A row ``g`` with ``−g`` also in ``G`` (``g x ≤ h_i`` and ``−g x ≤ h_j``) becomes
    one row ``−h_j ≤ g x ≤ h_i``; every other row keeps ``h_l = −inf``. Pairs are
    found by the exact match ``(G w)_i = −(G w)_j`` for a fixed positive ``w``
    and then confirmed entry by entry (``G_i + G_j = 0``), so a row is only
    paired with its exact negative.

    Parameters
    ----------
    G : sparse matrix, shape (k, n)
        Inequality rows.
    h : ndarray, shape (k,)
        Their right-hand sides.

    Returns
    -------
    G2 : scipy.sparse.csc_matrix, shape (k2, n)
        The rows, each pair once.
    h_l, h_u : ndarray, shape (k2,)
        Their bounds.
    upper, lower : ndarray of int, shape (k2,)
        For each row of ``G2``, the row of ``G`` its ``h_u`` came from and the
        row its ``h_l`` came from (``−1`` when ``h_l = −inf``), to map the
        multipliers back.
    """
    G = sp.csr_matrix(G)
    k = G.shape[0]
    w = 1.0 + np.random.default_rng(0).random(G.shape[1])
    s = G @ w
    pos, neg = np.flatnonzero(s > 0), np.flatnonzero(s < 0)
    order = np.argsort(-s[neg], kind="stable")
    keys = -s[neg][order]
    at = np.minimum(np.searchsorted(keys, s[pos]), max(keys.size - 1, 0))
    hit = keys.size > 0
    found = (keys[at] == s[pos]) if hit else np.zeros(pos.size, bool)
    up, down = pos[found], neg[order[at[found]]] if hit else np.zeros(0, int)
    down, first = np.unique(down, return_index=True)  # each row paired at most once
    up = up[first]
    if up.size:
        same = abs(G[up] + G[down]).max(axis=1).toarray().reshape(-1) == 0
        up, down = up[same], down[same]
    single = np.setdiff1d(np.arange(k), np.concatenate([up, down]), assume_unique=True)
    rows = np.concatenate([up, single])
    h_l = np.concatenate([-h[down], np.full(single.size, -np.inf)])
    lower = np.concatenate([down, np.full(single.size, -1)])
    return sp.csc_matrix(G[rows]), h_l, h[rows], rows, lower


class PIQPWorkspace:
    """One PIQP sparse problem kept across solves: set up once, then only the vectors change.

    :meth:`solve` takes the arguments of :func:`~ilc_opt.qp.solve.solve_qp`, preconditions
    them the same way, pairs ``G``'s rows into two-sided ones
    (:func:`paired_rows`) and calls PIQP's ``SparseSolver`` directly. A later
    call whose ``P``, ``A`` and ``G`` are unchanged only updates ``q``, ``b``, the
    row bounds and the box (``SparseSolver.update``): the KKT ordering and
    symbolic factorisation are kept. A failed solve sets PIQP up afresh next
    time.

    Parameters
    ----------
    **settings
        PIQP settings (e.g. ``eps_abs``, ``eps_duality_gap_abs``); ``kkt_solver``
        may be given by name (``"sparse_ldlt"``, ``"sparse_multistage"``, ...).
    """

    def __init__(self, **settings: Any) -> None:
        self.settings = settings
        self.setups = 0
        self._solver: Any = None
        self._matrices: tuple | None = None

    def _setup(self, piqp: Any) -> Any:
        solver = piqp.SparseSolver()
        for key, value in self.settings.items():
            if key == "kkt_solver" and isinstance(value, str):
                value = getattr(piqp.KKTSolver, value)
            setattr(solver.settings, key, value)
        return solver

    def solve(
        self, P: sp.spmatrix, q: np.ndarray, *, initvals: np.ndarray | None = None, **data: Any
    ) -> Any:
        """Minimise ``½ xᵀ P x + qᵀ x`` s.t. ``G x ≤ h``, ``A x = b``, ``lb ≤ x ≤ ub``.

        Returns and raises as :func:`~ilc_opt.qp.solve.solve_qp`; ``initvals`` is
        accepted and ignored (PIQP's interior-point iterations start from their
        own point).
        """
        import piqp

        start = perf_counter()
        P, q, G, h, A, b, lb, ub, scale = _workspace_data("PIQPWorkspace", P, q, data)
        n = q.size
        if G is not None and h is not None and h.size:
            G2, h_l, h_u, upper, lower = paired_rows(G, h)
        else:
            G2, h_l, h_u, upper, lower = None, None, None, np.zeros(0, int), np.zeros(0, int)
        A = None if A is None or b is None or not b.size else sp.csc_matrix(A)
        b = None if A is None else b
        Pu = sp.triu(P, format="csc")
        given = (h_l is None, lb is None, ub is None)  # PIQP updates only what it was set up with
        matrices = (Pu, A, G2, given)
        fresh = not (
            self._solver is not None
            and self._matrices is not None
            and self._matrices[3] == given
            and all(
                same_matrix(x, y) for x, y in zip(matrices[:3], self._matrices[:3], strict=True)
            )
        )
        with quiet(False):
            if fresh:
                self._solver = self._setup(piqp)
                self._solver.setup(Pu, q, A, b, G2, h_l, h_u, lb, ub)
                self._matrices = matrices
                self.setups += 1
            else:
                self._solver.update(c=q, b=b, h_l=h_l, h_u=h_u, x_l=lb, x_u=ub)
            built = perf_counter()
            status = self._solver.solve()
        res = self._solver.result
        x = np.array(res.x, dtype=float)
        if status != piqp.PIQP_SOLVED or not np.all(np.isfinite(x)):
            self._solver = self._matrices = None  # start afresh next time
            data = {"G": G, "h": h, "A": A, "b": b, "lb": lb, "ub": ub}
            raise _failed("piqp", str(status), data, n)
        z = np.zeros(0 if h is None else h.size)
        if upper.size:
            z[upper] = res.z_u
            paired = lower >= 0
            z[lower[paired]] = np.asarray(res.z_l)[paired]
        box = (
            np.asarray(res.z_bu) - np.asarray(res.z_bl)
            if lb is not None or ub is not None
            else np.zeros(0)
        )
        duals = {"ineq": z, "eq": np.asarray(res.y) if A is not None else np.zeros(0), "box": box}
        solved = perf_counter() - built
        iterations = int(res.info.iter)
        return _result(
            x, P, q, scale, str(status), "piqp", built - start, solved, duals, iterations
        )


def _solve(
    P: sp.spmatrix, q: np.ndarray, *, initvals: Any = None, **data_and_settings: Any
) -> QPResult:
    """One solve: PIQP's sparse backend directly (a fresh :class:`PIQPWorkspace`), its dense
    one (``backend="dense"``) through qpsolvers."""
    data, settings = split_data(data_and_settings)
    if settings.get("backend", "sparse") != "sparse":
        return solve_via_qpsolvers("piqp", P, q, initvals=initvals, **data, **settings)
    return _workspace(settings).solve(P, q, initvals=initvals, **data)


def _workspace(settings: dict[str, Any]) -> PIQPWorkspace | None:
    """A kept sparse solver; none for the dense backend (set up by every solve)."""
    if settings.get("backend", "sparse") != "sparse":
        return None
    return PIQPWorkspace(**{k: v for k, v in settings.items() if k != "backend"})


def _setting_names() -> set[str]:
    import piqp

    settings = piqp.SparseSolver().settings
    return {k for k in dir(settings) if not k.startswith("_")} | {"verbose", "backend"}


#: PIQP (Schwan, Jiang, Kuhn, Jones, "PIQP: a proximal interior-point quadratic
#: programming solver", IEEE CDC 2023), the default of :func:`~ilc_opt.qp.solve.solve_qp`.
PIQP = Backend(
    "piqp",
    "ilc-opt (piqp is a dependency)",
    _solve,
    workspace=_workspace,
    defaults=PIQP_DEFAULTS,
    setting_names=_setting_names,
)

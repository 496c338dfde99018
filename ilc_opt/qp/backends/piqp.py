"""PIQP: its defaults and settings; its sparse solver called directly and kept across trials.

Two things the generic qpsolvers path cannot do, and what each is worth on the
rotor-limit QP of the benchmark (Hummingbird loop, n = 15, N = 2000, measured
with PIQP's own timers):

- **Two-sided rows.** qpsolvers passes ``G x ≤ h`` only, so a band
  ``lower ≤ g x ≤ upper`` would reach PIQP as two rows ``g x ≤ upper`` and
  ``−g x ≤ −lower``; the constrained laws pose their bands as one row
  ``h_lower ≤ g x ≤ h`` (``solve_qp``'s ``h_lower``), handed to PIQP as they are
  (its native form): half the inequality rows in every KKT factorisation
  (0.69 → 0.47 s per solve).
- **Kept set-up.** :class:`PIQPWorkspace` sets PIQP up once (ordering and
  symbolic factorisation of the KKT matrix) and, while the matrices stay the
  same, only updates the vectors (``SparseSolver.update``) on later trials.

The solution is the same problem's: the rows are passed as they come.

**Dense rows.** A row with more than :data:`DENSE_ROW` non-zeros in ``P``, ``A``
or ``G`` (a dense lifted matrix written into a custom cost or constraint, one
row coupling every sample of the trial) makes PIQP refine every KKT solve
(``iterative_refinement_always_enabled``) unless the settings say otherwise.
Without it, once PIQP's regularisation reaches its floor (1e-10) the factorised
KKT systems of such problems lose their accuracy and the iterates diverge to
``PIQP_MAX_ITER_REACHED``: on Liao-McPherson's constrained servo with a bound on
the total plant input written with dense lifted matrices (N = 471, rows of up to
471 non-zeros) PIQP stopped so after 250 iterations where Clarabel solved it;
refined, PIQP solves it in 18 iterations to Clarabel's objective (9 digits). On
sparse QPs refinement costs a quarter to a half more time per solve (measured on
the custom-cost tutorial's rate-limited QP, N = 400, and the servo's QP written
with sparse predictions, N = 471), so it is left off there."""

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

__all__ = ["DENSE_ROW", "PIQP", "PIQP_DEFAULTS", "PIQPWorkspace"]

#: PIQP settings used unless the user passes ``solver_settings``: a duality gap of
#: 1e-10, for one or two more interior-point iterations than PIQP's own 1e-8, which
#: can leave a box-constrained projection short of the exact clip.
PIQP_DEFAULTS = {"eps_duality_gap_abs": 1e-10, "eps_duality_gap_rel": 1e-10}

#: Non-zeros in one row of ``P``, ``A`` or ``G`` above which PIQP refines every KKT
#: solve (see the module). The rows of a stage-wise trial QP have at most about
#: ``1 + n + m`` (states and inputs of one sample); a row coupling the samples of
#: a trial has up to ``N``.
DENSE_ROW = 64

_REFINE = "iterative_refinement_always_enabled"


def _has_dense_rows(*matrices: sp.spmatrix | None) -> bool:
    """Whether any row of the given sparse matrices has more than :data:`DENSE_ROW` non-zeros."""
    for M in matrices:
        if M is not None and M.shape[0] and np.diff(sp.csr_matrix(M).indptr).max() > DENSE_ROW:
            return True
    return False


class PIQPWorkspace:
    """One PIQP sparse problem kept across solves: set up once, then only the vectors change.

    :meth:`solve` takes the arguments of :func:`~ilc_opt.qp.solve.solve_qp`, preconditions
    them the same way and calls PIQP's ``SparseSolver`` directly, with the rows
    two-sided (``h_lower ≤ G x ≤ h``; ``h_lower = −inf`` when not given). A later
    call whose ``P``, ``A`` and ``G`` are unchanged only updates ``q``, ``b``, the
    row bounds and the box (``SparseSolver.update``): the KKT ordering and
    symbolic factorisation are kept. A failed solve sets PIQP up afresh next
    time. A problem with dense rows (:data:`~ilc_opt.qp.backends.piqp.DENSE_ROW`) is set
    up with every KKT solve refined, unless ``iterative_refinement_always_enabled`` is
    given.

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

    def __getstate__(self) -> dict[str, Any]:
        """Pickled without PIQP's C solver: the next solve sets it up afresh.

        PIQP starts every solve from its own point, so a workspace set up
        again gives the solution of one kept, bit for bit (an experiment keeps
        a warm-started law between steps this way, :mod:`ilc_opt.experiment.law_state`).
        """
        return {**self.__dict__, "_solver": None, "_matrices": None}

    def _setup(self, piqp: Any, dense: bool = False) -> Any:
        solver = piqp.SparseSolver()
        settings = {_REFINE: True, **self.settings} if dense else self.settings
        for key, value in settings.items():
            if key == "kkt_solver" and isinstance(value, str):
                value = getattr(piqp.KKTSolver, value)
            setattr(solver.settings, key, value)
        return solver

    def solve(
        self, P: sp.spmatrix, q: np.ndarray, *, initvals: np.ndarray | None = None, **data: Any
    ) -> Any:
        """Minimise ``½ xᵀ P x + qᵀ x`` s.t. ``h_lower ≤ G x ≤ h``, ``A x = b``, ``lb ≤ x ≤ ub``.

        Returns and raises as :func:`~ilc_opt.qp.solve.solve_qp`; ``initvals`` is
        accepted and ignored (PIQP's interior-point iterations start from their
        own point).
        """
        import piqp

        start = perf_counter()
        P, q, G, h, A, b, lb, ub, scale, h_lower = _workspace_data("PIQPWorkspace", P, q, data)
        n = q.size
        G2 = h_l = h_u = None
        if G is not None and h is not None and h.size:
            G2, h_u = sp.csc_matrix(G), h
            h_l = np.full(h.size, -np.inf) if h_lower is None else h_lower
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
            if fresh:  # P is symmetric: its dense columns are its dense rows
                self._solver = self._setup(piqp, _has_dense_rows(P, A, G2))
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
            data = {"G": G, "h": h, "A": A, "b": b, "lb": lb, "ub": ub, "h_lower": h_lower}
            raise _failed("piqp", str(status), data, n)
        z = np.zeros(0 if h is None else h.size)
        if G2 is not None:
            z = np.asarray(res.z_u) - np.asarray(res.z_l)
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

"""The base of the laws that act through the lifted operator of a model, and its model check."""

from __future__ import annotations

import warnings

import numpy as np

from ilc_opt._checks import flag
from ilc_opt.errors import ILCWarning, ModelError
from ilc_opt.laws.base import Law
from ilc_opt.lifted.ltv import shifted_output
from ilc_opt.lifted.operator import LiftedOperator
from ilc_opt.systems.linear import RELATIVE_DEGREE_TOL, LinearModel

__all__ = ["LiftedLaw", "check_decoupling", "decoupling_matrix", "equilibrated"]


#: Sweeps of the row-and-column equilibration at most (it halves the spread of the
#: row and column maxima per sweep: 1e24 takes about 40).
EQUILIBRATION_SWEEPS = 100


def equilibrated(M: np.ndarray, sweeps: int = EQUILIBRATION_SWEEPS) -> np.ndarray:
    """``M`` scaled by rows and columns until every non-zero row and column has max ``|·|`` 1.

    Ruiz's iteration: each sweep divides row ``i`` by ``sqrt(max_j |M_ij|)``
    and column ``j`` by ``sqrt(max_i |M_ij|)``; it converges linearly for any
    matrix (zero rows and columns are left as they are). The rank of ``M``,
    and a singular value ratio of the result, does not depend on how the rows
    and columns of ``M`` were scaled before. Stops once the maxima are within
    ``1e-9`` of 1.

    Parameters
    ----------
    M : ndarray, shape (..., p, m)
        One matrix or a stack.

    References
    ----------
    D. Ruiz, "A scaling algorithm to equilibrate both rows and columns norms in
    matrices", Rutherford Appleton Laboratory report RAL-TR-2001-034, 2001.
    """
    M = np.array(M, dtype=float)
    for _ in range(sweeps):
        a = np.abs(M)
        rows, cols = a.max(axis=-1, keepdims=True), a.max(axis=-2, keepdims=True)
        rows, cols = np.where(rows > 0, rows, 1.0), np.where(cols > 0, cols, 1.0)
        if max(np.abs(rows - 1).max(), np.abs(cols - 1).max()) <= 1e-9:
            break
        M = M / np.sqrt(rows) / np.sqrt(cols)
    return M


def decoupling_matrix(model: LinearModel) -> np.ndarray:
    """``D̃`` of ``model`` per sample, ``(T, p, m)`` (``T = 1`` for a constant model), with its
    rounding-level entries set to zero.

    Row ``i`` of ``D̃`` is row ``i`` of the Markov parameter ``h_(r_i)`` at
    output ``i``'s delay (:func:`~ilc_opt.lifted.ltv.shifted_output`). An
    entry at most ``RELATIVE_DEGREE_TOL = 1e-8`` times the largest of its
    output and input among ``h_0 ... h_n``
    (:meth:`~ilc_opt.LinearModel.markov_peaks`) is rounding (e.g. a coupling a
    python-control realisation left at 1e-17) and counts as zero, as a row
    does for the relative degree: a ratio that no rescaling of an input or an
    output changes.
    """
    if model.is_time_varying:
        samples = model.horizon - max(model.relative_degrees)
        Dt = np.array(shifted_output(model, samples)[1]) if samples >= 1 else None
    else:
        Dt = np.array(shifted_output(model)[1])[None]
    if Dt is None:
        return np.zeros((0, model.n_outputs, model.n_inputs))
    Dt[np.abs(Dt) <= RELATIVE_DEGREE_TOL * model.markov_peaks()] = 0.0
    return Dt


def check_decoupling(model: LinearModel, who: str, allow_singular: bool) -> None:
    """Refuse a model whose outputs cannot be steered independently at their own delays.

    The decoupling matrix ``D̃`` (row ``i``: row ``i`` of the Markov parameter
    ``h_(r_i)`` at output ``i``'s delay; per sample for a time-varying model;
    :func:`decoupling_matrix`) is the block diagonal of the lifted ``G``.
    With at most as many outputs as inputs, a rank below ``p`` means a
    combination ``zᵀ y`` of outputs (``zᵀ D̃ = 0``) that no input moves at its
    first sample: ``G`` is singular and that part of the error never
    decreases. The rank does not depend on the units of the outputs or the
    inputs, and neither does the test: it is taken on ``D̃`` equilibrated by
    rows and columns (:func:`equilibrated`), singular values at most ``1e-8``
    of the largest counting as zero. With more outputs than inputs not every
    output can be tracked anyway and nothing is checked.

    Raises
    ------
    ModelError
        Naming the outputs involved, unless ``allow_singular`` is true (then
        an :class:`~ilc_opt.ILCWarning` is issued instead).
    """
    p, m = model.n_outputs, model.n_inputs
    if p > m:
        return
    Dt = decoupling_matrix(model)
    if not len(Dt):
        return  # no trial fits the model; the operator says so when one is run
    U, s, _ = np.linalg.svd(equilibrated(Dt))
    worst = int(np.argmin(s[:, -1] / np.maximum(s[:, 0], np.finfo(float).tiny)))
    null = s[worst] <= RELATIVE_DEGREE_TOL * s[worst, 0]
    if not null.any():
        return
    z = U[worst][:, : len(s[worst])][:, null]  # left null vectors, (p, k)
    zero = [i for i in range(p) if not Dt[worst, i].any()]
    tied = [i for i in range(p) if np.abs(z[i]).max() > 1e-6 and i not in zero]
    label = lambda i: f"{model.output_names[i]} (output {i}, r={model.relative_degrees[i]})"  # noqa: E731
    parts = []
    if zero:
        parts.append(
            f"{', '.join(map(label, zero))}: no input moves it at its relative degree "
            f"(a zero row of the Markov parameter there)"
        )
    if tied:
        parts.append(
            f"{', '.join(map(label, tied))}: the rows of their Markov parameters at their "
            f"relative degrees are linearly dependent"
        )
    where = f" at sample {worst}" if model.is_time_varying else ""
    message = (
        f"{who}: not every output can be steered independently{where}: {'; '.join(parts)} "
        f"(decoupling matrix of rank {int((~null).sum())} < {p} outputs), so the lifted G "
        f"is singular and part of the error can never decrease. Check the relative "
        f"degrees (LinearModel(..., relative_degree=...)) or pass allow_singular=True"
    )
    if not allow_singular:
        raise ModelError(message)
    warnings.warn(message.replace(" or pass allow_singular=True", ""), ILCWarning, stacklevel=4)


class LiftedLaw(Law):
    """Base of the laws that act through the lifted operator ``G`` of a model.

    Holds the model, builds one :class:`~ilc_opt.LiftedOperator` per trial
    length (kept for later trials), and checks the shapes of ``u`` and ``e``.
    At construction the model's decoupling matrix is checked
    (:func:`check_decoupling`).

    Parameters
    ----------
    model : LinearModel or control system
        The discrete model the law trusts (a python-control system is
        converted by the :class:`~ilc_opt.Law` base).
    allow_singular : bool
        Accept a model whose outputs cannot be steered independently (a
        rank-deficient decoupling matrix) with a warning, instead of raising
        :class:`~ilc_opt.ModelError`.
    """

    def __init__(self, model: LinearModel, *, allow_singular: bool = False) -> None:
        self.model = model
        self.allow_singular = flag(allow_singular, "allow_singular")
        check_decoupling(self.model, type(self).__name__, self.allow_singular)
        self._operators: dict[int, LiftedOperator] = {}

    def operator(self, N: int) -> LiftedOperator:
        """The lifted operator of the law's model over ``N`` samples (built on first use).

        Parameters
        ----------
        N : int
            Samples per trial (the number of columns of ``u`` and ``e``).

        Returns
        -------
        LiftedOperator
            ``G`` over ``N`` samples, kept for later calls with the same ``N``.
        """
        if N not in self._operators:
            self._operators[N] = LiftedOperator(self.model, N)
        return self._operators[N]

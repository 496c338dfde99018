"""CasADi helpers of :class:`~ilc_opt.CustomCostILC`: comparisons as elementwise rows,
sparse matrices from CasADi non-zeros, functions evaluated on NumPy arrays without
building CasADi matrices, and the check that a "quadratic" problem is one."""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
import scipy.sparse as sp

from ilc_opt.errors import InfeasibleError, ModelError

__all__ = [
    "Evaluator",
    "Pattern",
    "at_zero_of",
    "bounds_of",
    "describe",
    "elementwise",
    "expanded",
    "quadratic_model_holds",
    "vector",
]

_COMPARISONS = (ca.OP_LE, ca.OP_LT, ca.OP_EQ)


@dataclass(frozen=True)
class Pattern:
    """The sparsity pattern of a CasADi matrix, to rebuild it in SciPy from its non-zeros."""

    shape: tuple[int, int]
    indptr: np.ndarray
    indices: np.ndarray

    @classmethod
    def of(cls, matrix: ca.MX) -> Pattern:
        """The pattern of ``matrix`` (CasADi stores matrices column-compressed)."""
        pattern = matrix.sparsity()
        indptr = np.asarray(pattern.colind(), dtype=np.int64)
        return cls(matrix.shape, indptr, np.asarray(pattern.row(), dtype=np.int64))

    def csc(self, nonzeros: ca.DM) -> sp.csc_matrix:
        """The matrix with these non-zeros, as a SciPy CSC matrix."""
        return sp.csc_matrix((vector(nonzeros), self.indices, self.indptr), shape=self.shape)


class Evaluator:
    """A CasADi function of dense inputs evaluated on NumPy arrays through its buffer.

    Calling a :class:`casadi.Function` on arrays builds a ``DM`` per input and
    output, and reading a ``DM`` back into NumPy copies it element by element
    (milliseconds for the ~10⁵ numbers of a trial at N = 2000). Here the
    function reads the arrays' memory and writes into arrays allocated once
    (:meth:`casadi.Function.buffer`), one call at a time (a lock: laws may be
    updated from several threads); the values are those of a plain call.

    Parameters
    ----------
    function : casadi.Function
        Every input dense; every output dense (build it on ``ca.densify``-ed
        expressions).
    """

    def __init__(self, function: ca.Function) -> None:
        for i in range(function.n_out()):
            if not function.sparsity_out(i).is_dense():  # pragma: no cover - built dense here
                raise ValueError(f"{function.name()}: output {i} is not dense")
        for i in range(function.n_in()):
            if not function.sparsity_in(i).is_dense():  # pragma: no cover - built dense here
                raise ValueError(f"{function.name()}: input {i} is not dense")
        self.function = function
        self._shapes = [function.size_in(i) for i in range(function.n_in())]
        self._lock = threading.Lock()
        self._buffer, self._run = function.buffer()
        self._outputs = [np.zeros(function.nnz_out(i)) for i in range(function.n_out())]
        for i, out in enumerate(self._outputs):
            self._buffer.set_res(i, memoryview(out))

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        """The outputs as flat arrays of their column-major entries, fresh on every call.

        Each argument has the input's shape, or its number of elements as a 1-D array.
        """
        held = []  # contiguous, column-major, alive while the buffer reads them
        for i, (a, shape) in enumerate(zip(args, self._shapes, strict=True)):
            a = np.asarray(a, dtype=float)
            if a.size != shape[0] * shape[1]:  # pragma: no cover - shapes checked by callers
                raise ValueError(
                    f"{self.function.name()}: input {i} has {a.size} elements, "
                    f"expected {shape[0] * shape[1]}"
                )
            held.append(np.ravel(a, order="F") if a.ndim == 2 else a.reshape(-1).copy())
        with self._lock:
            for i, a in enumerate(held):
                self._buffer.set_arg(i, memoryview(a))
            self._run()
            return [out.copy() for out in self._outputs]


def describe(value: Any) -> str:
    if isinstance(value, ca.MX | ca.SX | ca.DM | np.ndarray):
        return f"{type(value).__name__} of shape {value.shape}"
    return f"{type(value).__name__} {value!r}"[:120]


def _operands(expr: ca.MX) -> tuple[list[ca.MX], list[int]]:
    """Flatten a (possibly chained) comparison: ``a <= b <= c`` → ``[a, b, c]``, ops."""
    if expr.is_op(ca.OP_LE) or expr.is_op(ca.OP_LT) or expr.is_op(ca.OP_EQ):
        left, lops = _operands(expr.dep(0))
        right, rops = _operands(expr.dep(1))
        return left + right, [*lops, expr.op(), *rops]
    return [expr], []


def elementwise(item: Any, where: str) -> ca.MX:
    """A comparison as elementwise constraints on column vectors (Opti reads a
    comparison of two square matrices as a matrix inequality; we never mean that)."""
    if not isinstance(item, ca.MX) or not any(item.is_op(op) for op in _COMPARISONS):
        raise ModelError(
            f"{where}: expected a CasADi comparison built with <=, >= or == (e.g. u <= 0.2), "
            f"got {describe(item)}"
        )
    terms, ops = _operands(item)
    sizes = {t.numel() for t in terms if t.numel() != 1}
    if len(sizes) > 1:
        raise ModelError(
            f"{where}: expected the sides of the comparison to have the same number of "
            f"elements (or be scalars), got shapes {[t.shape for t in terms]}"
        )
    size = sizes.pop() if sizes else 1
    vecs = [ca.repmat(t, size, 1) if t.numel() == 1 else ca.vec(t) for t in terms]
    if len(vecs) == 2:
        if ops[0] == ca.OP_EQ:
            return vecs[0] == vecs[1]
        return vecs[0] <= vecs[1]
    if len(vecs) == 3 and ca.OP_EQ not in ops:
        return ca.Opti.bounded(vecs[0], vecs[1], vecs[2])
    raise ModelError(
        f"{where}: expected a comparison a <= b, a == b or a double inequality lb <= x <= ub, "
        f"got a chain of {len(vecs)} terms"
    )


def expanded(function: ca.Function) -> ca.Function:
    """``function`` on CasADi's scalar graph (SX), faster to evaluate, when every
    operation has a scalar form; otherwise ``function`` itself."""
    try:
        return function.expand()
    except RuntimeError:
        return function


def at_zero_of(x: ca.MX, par: ca.MX, outputs: list[ca.MX]) -> Evaluator:
    """``par -> outputs`` at ``x = 0``, one evaluator: on the scalar graph (SX) when it
    exists, with ``x`` replaced by the constant 0 before any evaluation, so the terms
    that vanish there are never computed (exactly: ``0·a`` is ``0`` for finite ``a``)."""
    full = expanded(ca.Function("custom_cost_at_zero", [x, par], outputs))
    p = (ca.SX if full.is_a("SXFunction") else ca.MX).sym("p", par.numel())
    values = full(ca.DM.zeros(x.numel()), p)
    return Evaluator(ca.Function("custom_cost_trial", [p], [ca.densify(v) for v in values]))


def bounds_of(lbg: ca.DM, ubg: ca.DM) -> tuple[np.ndarray, np.ndarray]:
    lbg, ubg = vector(lbg), vector(ubg)
    crossed = np.flatnonzero(lbg > ubg)
    if crossed.size:
        i = crossed[0]
        raise InfeasibleError(
            f"constraints: expected lower ≤ upper on every row, got {lbg[i]:g} > {ubg[i]:g} "
            f"(row {i} of {lbg.size}); the constraints cannot all hold"
        )
    return lbg, ubg


def quadratic_model_holds(
    data: ca.Function, patterns: tuple[Pattern, Pattern], size: int, p: np.ndarray
) -> bool:
    """Whether the quadratic/affine model at ``x = 0`` reproduces ``f`` and ``g`` at random
    points (``is_quadratic`` takes ``fabs``, ``sign`` or ``if_else`` on ``x`` for quadratic)."""
    f0, grad, hess, g0, jac = data(np.zeros(size), p)
    H, J = patterns[0].csc(hess), patterns[1].csc(jac)
    f0, grad, g0 = float(f0), vector(grad), vector(g0)
    rng = np.random.default_rng(0)
    for scale in (1e-2, 1.0):
        x = scale * rng.standard_normal(size)
        f, _, _, g, _ = data(x, p)
        f, g = float(f), vector(g)
        f_model = f0 + grad @ x + 0.5 * x @ (H @ x)
        g_model = g0 + J @ x
        if not (np.isfinite(f) and np.all(np.isfinite(g))):
            return False
        if abs(f - f_model) > 1e-8 * (1.0 + abs(f) + abs(f_model)):
            return False
        if np.any(np.abs(g - g_model) > 1e-8 * (1.0 + np.abs(g) + np.abs(g_model))):
            return False
    return True


def vector(value: ca.DM | np.ndarray) -> np.ndarray:
    """The values as a flat float array (NumPy arrays without a round trip through ``DM``)."""
    if isinstance(value, np.ndarray):
        return value.astype(float, copy=False).reshape(-1)
    return np.asarray(ca.DM(value), dtype=float).reshape(-1)

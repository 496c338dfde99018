"""Markov parameters ``h_0 = D``, ``h_k = C A^(k-1) B`` of a linear model, step by step.

:func:`markov_parameters` (constant models) steps ``W_k = A^(k-1) B`` one
product at a time, ``W_(k+1) = A W_k``, and one more product, ``C W``, gives
every ``h_k``. Each step's rounding error then travels through the true powers
of ``A`` (like a simulation's), so the parameters are right to about ``ε``
times the largest of them. Doubling the row (``[W, A^k W]`` with ``A^k`` by
repeated squaring) is faster but wrong on lightly damped, non-normal
realisations: each squaring multiplies the relative error by about the
transient growth of ``A``'s powers, and on the companion form python-control
gives a two-mass transfer function at 1 kHz the parameters came out 0.097 off
at N = 2000 where the largest is 0.029. Once a block is below
:data:`MARKOV_FLOOR` (``1e-40``) times the largest so far, the powers
``A^k`` are stepped alongside; once ``‖A^k‖_F < MARKOV_FLOOR`` every later
block ``A^(qk+j) B = (A^k)^q A^j B`` is below ``1e-40`` times the largest
block already in ``W`` (``‖A^k‖_2 ≤ ‖A^k‖_F``), so those parameters are set
to zero instead of grinding through denormal numbers (about 30 times slower
arithmetic).

What it allocates is bounded before anything is: ``W`` and the parameters
take ``(n + p) · count · m`` floats, at most :data:`MARKOV_LIMIT` bytes. A
parameter that overflows the float range (an unstable ``A`` over a long
trial: ``‖h_k‖`` grows like ``ρ(A)^k``) is a :class:`~ilc_opt.ModelError`
naming the first such ``k``, never an ``inf`` handed on.
"""

from __future__ import annotations

import numpy as np

from ilc_opt.errors import ModelError, ParameterError

#: ``h_k`` is set to zero once ``‖A^k‖_F`` is below this (module docstring).
MARKOV_FLOOR = 1e-40
#: The most bytes :func:`markov_parameters` allocates (its row ``W`` and the result): 4 GiB.
MARKOV_LIMIT = 4 << 30
#: Steps between two checks of the floor (a check costs about as much as a step).
_CHECK_EVERY = 64


def markov_parameters(A, B, C, D, count: int) -> np.ndarray:
    """``h_0 ... h_(count-1)`` of a constant model, shape ``(count, p, m)`` (module docstring)."""
    p, m = D.shape
    n = A.shape[0]
    size = 8 * (n + p) * m * count
    if size > MARKOV_LIMIT:
        raise ParameterError(
            f"count: expected at most {MARKOV_LIMIT // (8 * (n + p) * m)} Markov parameters of "
            f"this model (n={n}, p={p}, m={m}: {MARKOV_LIMIT >> 30} GiB), got {count} "
            f"({size / 2**30:.3g} GiB)"
        )
    W = controllability_blocks(A, B, count - 1)
    out = np.zeros((count, p, m))
    out[0] = D
    if count > 1:
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused below
            out[1:] = np.einsum("pn,knm->kpm", C, W)
    finite = np.isfinite(out).all(axis=(1, 2))
    if not finite.all():
        first = int(np.argmin(finite))
        rho = float(np.max(np.abs(np.linalg.eigvals(A)))) if np.isfinite(A).all() else np.inf
        raise ModelError(
            f"model: expected Markov parameters within the float range, got an overflow from "
            f"h_{first} on (spectral radius of A {rho:.3g}: ‖h_k‖ grows like it to the power "
            f"k); lift this model over fewer than {first} samples, or stabilise it first "
            f"(e.g. in closed loop with a PID)"
        )
    return out


def _ltv_markov(A, B, C, D, count: int):
    """``h_k(t)`` for ``t = 0 .. T-1-k``, stacked ``(T-k, p, m)``, for ``k = 0 .. count-1``
    (``k < T``), of per-sample matrices ``(T, ·, ·)``: ``h_k(t) = C_(t+k) A_(t+k-1) ... B_t``."""
    T = A.shape[0]
    yield D
    P = B  # P_k(t) = A_(t+k-1) ... A_(t+1) B_t, for t = 0 .. T-k
    for k in range(1, min(count, T)):
        yield np.einsum("tpn,tnm->tpm", C[k:], P[: T - k])
        P = np.einsum("tab,tbm->tam", A[k:T], P[: T - k])


def controllability_blocks(A: np.ndarray, B: np.ndarray, need: int) -> np.ndarray:
    """``A^k B`` for ``k = 0 … need-1``, shape ``(need, n, m)``, stepped (module docstring).

    Blocks past the floor are zero; a block that overflowed holds ``inf`` or NaN
    (and stops the stepping), which the caller refuses.
    """
    n, m = B.shape
    W = np.zeros((need, n, m))
    x, peak, P, k = np.array(B, dtype=float), 0.0, None, 0
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused below
        while k < need:  # blocks of _CHECK_EVERY steps, then the floor is checked
            stop = min(k + _CHECK_EVERY, need)
            for j in range(k, stop):  # x = A^j B
                W[j] = x
                x = A @ x
            sizes = np.abs(W[k:stop]).max(axis=(1, 2)) if n and m else np.zeros(stop - k)
            if not np.isfinite(sizes).all():
                break  # the caller refuses it
            peak = max(peak, float(sizes.max()))
            if P is None and sizes[-1] <= MARKOV_FLOOR * peak:
                P = _stepped_power(A, k)  # from here the powers are stepped alongside
            cut = None
            for j in range(k, stop if P is not None else k):  # P = A^j
                if np.linalg.norm(P) < MARKOV_FLOOR:
                    cut = j
                    break
                P = A @ P
            if cut is not None:
                W[cut:stop] = 0.0  # every block from A^cut B on is below the floor
                break
            k = stop
    return W


def _stepped_power(A: np.ndarray, k: int) -> np.ndarray:
    """``A^k`` one product at a time (repeated squaring loses it on non-normal ``A``)."""
    P = np.eye(A.shape[0])
    for _ in range(k):
        P = A @ P
    return P


def ltv_markov_rows(A, B, C, D, count: int) -> np.ndarray:
    """``max_t ‖row i of h_k(t)‖`` as a ``(count, p)`` array, for per-sample matrices
    ``(T, ·, ·)``, with ``h_k(t) = C_(t+k) A_(t+k-1) ... A_(t+1) B_t``."""
    out = np.zeros((count, C.shape[1]))
    for k, h in enumerate(_ltv_markov(A, B, C, D, count)):
        out[k] = np.linalg.norm(h, axis=2).max(axis=0) if len(h) else 0.0
    return out


def markov_peaks(A, B, C, D, count: int, varying: bool) -> np.ndarray:
    """``max_k max_t |h_k(t)[i, j]|`` over ``k = 0 .. count-1``, shape ``(p, m)``: the
    scale of each entry of the Markov parameters (of a constant model when not ``varying``)."""
    if not varying:
        return np.abs(markov_parameters(A, B, C, D, count)).max(axis=0)
    out = np.zeros(D.shape[1:])
    for h in _ltv_markov(A, B, C, D, count):
        if len(h):
            out = np.maximum(out, np.abs(h).max(axis=0))
    return out


def first_nonzero_rows(rows: np.ndarray, tol: float, names) -> tuple[int, ...]:
    """Per output ``i``, the first ``k`` whose ``rows[k, i]`` exceeds ``tol`` times the
    largest ``rows[:, i]`` (``LinearModel.relative_degrees``).

    Raises
    ------
    ModelError
        Naming every output whose rows are all zero (no input moves it).
    """
    scale = rows.max(axis=0)
    nonzero = rows > tol * scale
    dead = [i for i in range(rows.shape[1]) if not scale[i] > 0 or not nonzero[:, i].any()]
    if dead:
        listed = ", ".join(f"{names[i]} (output {i})" for i in dead)
        raise ModelError(
            f"relative_degree: every Markov parameter row of {listed} is zero, so no "
            f"input moves it (pass relative_degree= to the model to give it a delay anyway)"
        )
    return tuple(int(np.argmax(nonzero[:, i])) for i in range(rows.shape[1]))

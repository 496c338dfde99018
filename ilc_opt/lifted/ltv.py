"""The shifted output map of a model, and the lifted operators built on it by sweeps.

Output channel ``i`` has its own delay ``r_i`` (``LinearModel.relative_degrees``)
and is tracked on ``y_i(r_i) ... y_i(N-1+r_i)``. Because the Markov
parameters of channel ``i`` before ``r_i`` vanish, sample ``k`` of that
window is a function of ``x(k)`` and ``u(k)`` alone::

    y_i(r_i + k) = C̃_k[i] x(k) + D̃_k[i] u(k),

    C̃_k[i] = C_(k+r_i)[i] A_(k+r_i-1) ... A_(k+1) A_k,
    D̃_k[i] = C_(k+r_i)[i] A_(k+r_i-1) ... A_(k+1) B_k      (r_i ≥ 1),
    C̃_k[i] = C_k[i],  D̃_k[i] = D_k[i]                      (r_i = 0).

(for a constant model ``C̃[i] = c_i A^(r_i)``, ``D̃[i] = c_i A^(r_i-1) B``). So
every relative degree, scalar or per channel, is the relative-degree-0
system ``(A_k, B_k, C̃_k, D̃_k)`` on the input samples: the lifted ``G`` is
lower block triangular with ``D̃_k`` (the *decoupling matrix*) on its block
diagonal and block ``(i, j)`` equal to ``C̃_i A_(i-1) ... A_(j+1) B_j``
below it. :func:`shifted_output` gives ``(C̃, D̃)``; the QP, the Riccati
sweeps and the lifted operators all read it, so there is one definition of
the time convention.

A time-varying model must hold the matrices of samples ``0 ... N-1+max r_i``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ilc_opt.errors import DimensionError
from ilc_opt.systems.linear import LinearModel

if TYPE_CHECKING:
    from ilc_opt.systems.sweep import StateSweep


def _horizon(model: LinearModel, N: int) -> int:
    r = max(model.relative_degrees)
    need = N + r
    if model.horizon < need:
        raise DimensionError(
            f"time-varying model: a trial of N={N} samples with relative degree {r} needs "
            f"matrices for {need} samples, the model has {model.horizon}"
        )
    return need


def shifted_output(model: LinearModel, N: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(C̃, D̃)`` with ``y_i(r_i + k) = C̃_k[i] x(k) + D̃_k[i] u(k)`` (module docstring).

    Parameters
    ----------
    model : LinearModel
        A discrete model.
    N : int, optional
        Samples per trial. ``None`` for a constant model: the constant
        ``(p, n)`` and ``(p, m)`` matrices.

    Returns
    -------
    Ct, Dt : ndarray
        Shapes ``(N, p, n)`` and ``(N, p, m)`` (read-only broadcast views for a
        constant model), or ``(p, n)``, ``(p, m)`` when ``N`` is ``None``.
    """
    if not model.is_time_varying:
        Cn, C0, D0 = next_state_output(model)
        Ct, Dt = Cn @ model.A + C0, Cn @ model.B + D0
        if N is None:
            return Ct, Dt
        return tuple(np.broadcast_to(M, (N, *M.shape)) for M in (Ct, Dt))
    Cn, C0, D0 = next_state_output(model, N)
    A, B = model.matrices(N)[:2]
    Ct = np.einsum("kqn,knj->kqj", Cn, A) + C0
    Dt = np.einsum("kqn,knm->kqm", Cn, B) + D0
    return Ct, Dt


def next_state_output(
    model: LinearModel, N: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The shifted output split by the state it reads: ``(Cn, C0, D0)`` with

    ``y_i(r_i + k) = Cn_k[i] x(k+1)`` for the outputs with ``r_i ≥ 1`` (their rows of
    ``C0``, ``D0`` are zero) and ``y_i(k) = C0_k[i] x(k) + D0_k[i] u(k)`` for those with
    ``r_i = 0`` (their rows of ``Cn`` are zero); ``Cn_k[i] = C_(k+r_i)[i] A_(k+r_i-1)
    ... A_(k+1)``. :func:`shifted_output` is ``(Cn_k A_k + C0_k, Cn_k B_k + D0_k)``; the
    sparse QP reads this form, whose rows for ``r_i ≥ 1`` touch one state sample only.

    Parameters
    ----------
    model : LinearModel
        A discrete model.
    N : int, optional
        Samples per trial; ``None`` for a constant model (then ``(p, n)``, ``(p, n)``,
        ``(p, m)`` matrices), else arrays ``(N, p, ·)``.
    """
    degrees = model.relative_degrees
    n, m, p = model.n_states, model.n_inputs, model.n_outputs
    if not model.is_time_varying:
        A, C, D = model.A, model.C, model.D
        Cn, C0, D0 = np.zeros((p, n)), np.zeros((p, n)), np.zeros((p, m))
        for i, r in enumerate(degrees):
            if r:
                Cn[i] = C[i] @ np.linalg.matrix_power(A, r - 1)
            else:
                C0[i], D0[i] = C[i], D[i]
        if N is None:
            return Cn, C0, D0
        return tuple(np.broadcast_to(M, (N, *M.shape)) for M in (Cn, C0, D0))
    if N is None:
        raise DimensionError("shifted_output: a time-varying model needs the trial length N")
    A, _, C, D = model.matrices(_horizon(model, N))
    Cn, C0, D0 = np.zeros((N, p, n)), np.zeros((N, p, n)), np.zeros((N, p, m))
    for r in set(degrees):
        rows = [i for i, ri in enumerate(degrees) if ri == r]
        if r == 0:
            C0[:, rows], D0[:, rows] = C[:N, rows], D[:N, rows]
            continue
        P = C[r : r + N][:, rows]  # C_(k+r), then times A_(k+r-1) ... A_(k+1)
        for s in range(r - 1, 0, -1):
            P = np.einsum("kqn,knj->kqj", P, A[s : s + N])
        Cn[:, rows] = P
    return Cn, C0, D0


def _per_sample(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``M_k x(k)`` for every column ``k`` (``M`` constant ``(a, b)`` or stacked ``(N, a, b)``)."""
    return M @ x if M.ndim == 2 else np.einsum("kab,bk->ak", M, x)


def dense(model: LinearModel, N: int) -> np.ndarray:
    """The dense lifted ``G`` (``(N p, N m)``) of a time-varying model, one row block at a time."""
    A, B = model.matrices(N)[:2]
    Ct, Dt = shifted_output(model, N)
    n, m, p = model.n_states, model.n_inputs, model.n_outputs
    G = np.zeros((N, p, N, m))
    psi = np.zeros((0, n, m))  # psi[j] = A_(i-1) ... A_(j+1) B_j for j < i
    for i in range(N):
        if i:
            G[i, :, :i, :] = np.einsum("pn,jnm->pjm", Ct[i], psi)
        G[i, :, i, :] = Dt[i]
        psi = np.concatenate([np.einsum("ab,jbm->jam", A[i], psi), B[i][None]], axis=0)
    return G.reshape(N * p, N * m)


class SweepLifted:
    """``G v``, ``Gᵀ w`` and the free response of a model by a forward and an adjoint sweep.

    The relative-degree-0 system ``(A_k, B_k, C̃_k, D̃_k)`` of the module
    docstring, over ``N`` samples: ``y(k) = C̃_k x(k) + D̃_k v(k)`` from
    ``x(0)``; the adjoint runs ``μ(j) = A_(j+1)ᵀ μ(j+1) + C̃_(j+1)ᵀ w(j+1)``
    from ``μ(N-1) = 0`` down to ``j = 0`` and ``(Gᵀ w)(j) = D̃_jᵀ w(j) + B_jᵀ μ(j)``.
    Both are chunked CasADi sweeps (:class:`~ilc_opt.systems.sweep.StateSweep`),
    with the matrices compiled in (constant model) or fed per sample.
    """

    def __init__(self, model: LinearModel, N: int) -> None:
        self.model, self.N = model, N
        if model.is_time_varying:
            self._A, self._B = model.matrices(N)[:2]
            self._Ct, self._Dt = shifted_output(model, N)
        else:
            self._A, self._B = model.A, model.B
            self._Ct, self._Dt = shifted_output(model)
        self._sweeps: tuple[StateSweep, StateSweep] | None = None

    def _compiled(self) -> tuple[StateSweep, StateSweep]:
        # Built on first use (the FFT path of a constant model needs them only for
        # free responses). The adjoint reads the same per-sample A_t, C̃_t, reversed.
        if self._sweeps is None:
            A, Ct = self._A, self._Ct
            from ilc_opt.systems.sweep import StateSweep  # CasADi, loaded on first use

            self._sweeps = (StateSweep(A, self._B), StateSweep(A, Ct, adjoint=True))
        return self._sweeps

    def _before(self, x0: np.ndarray, v: np.ndarray) -> np.ndarray:
        """States ``x(0) ... x(N-1)`` from ``x0`` under input ``v``."""
        X = self._compiled()[0](x0, v)  # x(1) ... x(N)
        return np.concatenate([x0[:, None], X[:, :-1]], axis=1)

    def matvec(self, v: np.ndarray) -> np.ndarray:
        """``G v`` for ``v`` shaped ``(m, N)``."""
        x = self._before(np.zeros(self.model.n_states), v)
        return _per_sample(self._Ct, x) + _per_sample(self._Dt, v)

    def free_response(self, x0: np.ndarray) -> np.ndarray:
        """The shifted outputs from ``x0`` with zero input."""
        if not np.any(x0):
            return np.zeros((self.model.n_outputs, self.N))
        x = self._before(x0, np.zeros((self.model.n_inputs, self.N)))
        return _per_sample(self._Ct, x)

    def rmatvec(self, w: np.ndarray) -> np.ndarray:
        """``Gᵀ w`` for ``w`` shaped ``(p, N)`` on the shifted output samples."""
        n = self.model.n_states
        V = self._compiled()[1](np.zeros(n), w)  # V[:, t] = μ(t-1), the state after t
        mu = np.concatenate([V[:, 1:], np.zeros((n, 1))], axis=1)
        Bt = self._B.T if self._B.ndim == 2 else self._B.transpose(0, 2, 1)
        Dt = self._Dt.T if self._Dt.ndim == 2 else self._Dt.transpose(0, 2, 1)
        return _per_sample(Bt, mu) + _per_sample(Dt, w)


def output_clock(degrees: tuple[int, ...], N: int) -> tuple[int, int]:
    """``(first, rows)``: the samples ``y(first) ... y(first + rows - 1)`` that hold every
    output's window ``y_i(r_i) ... y_i(N-1+r_i)`` on one clock (``first = min r_i``).

    A rig's logger samples all outputs at the same instants, so an output file holds this
    span, ``N`` rows when every channel has the same delay and ``N + max r − min r``
    otherwise; :func:`channel_windows` picks each channel's samples from it.
    """
    return min(degrees), N + max(degrees) - min(degrees)


def channel_windows(Y: np.ndarray, degrees: tuple[int, ...]) -> np.ndarray:
    """Each output's window ``y_i(r_i) ... y_i(N-1+r_i)`` from ``Y`` on the clock of
    :func:`output_clock` (``(p, N + max r − min r)``), as a ``(p, N)`` signal."""
    first, spread = min(degrees), max(degrees) - min(degrees)
    N = Y.shape[1] - spread
    if N < 1:
        raise DimensionError(
            f"outputs: expected more than {spread} samples (relative degrees {degrees}), "
            f"got {Y.shape[1]}"
        )
    return np.stack([Y[i, r - first : r - first + N] for i, r in enumerate(degrees)])


def clock_response(model: LinearModel, u: np.ndarray) -> np.ndarray:
    """The response from rest to ``u(0) ... u(N-1)`` (zero after) on the clock of
    :func:`output_clock`; its :func:`channel_windows` are ``G u``."""
    first, rows = output_clock(model.relative_degrees, u.shape[1])
    padded = np.concatenate([u, np.zeros((u.shape[0], first + rows - u.shape[1]))], axis=1)
    return model.simulate(padded)[1][:, first:]

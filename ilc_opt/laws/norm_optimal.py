"""Norm-optimal ILC (Amann, Owens, Rogers 1996): lifted and causal Riccati forms."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg

from ilc_opt._checks import positive_int, real_array, safe_norm
from ilc_opt.errors import DimensionError, ParameterError, SolverError
from ilc_opt.laws.base import UpdateResult
from ilc_opt.laws.lifted_law import LiftedLaw
from ilc_opt.laws.weights import sample_weight, weigh, weight_samples
from ilc_opt.lifted.ltv import shifted_output
from ilc_opt.lifted.operator import LiftedOperator, from_lifted, lifted_matrix, to_lifted
from ilc_opt.lifted.riccati import RiccatiCore
from ilc_opt.systems.linear import LinearModel

__all__ = ["NormOptimalILC", "relaxation"]

_METHODS = ("auto", "lifted", "riccati")

#: ``method="auto"`` uses the dense lifted solve while ``N · max(m, p)`` is at most this.
_AUTO_LIFTED_MAX = 600


def relaxation(alpha: Any) -> float:
    """The relaxation ``α`` of ``u_{k+1} = u_k + α Δu*``, checked to lie in ``(0, 1]``.

    ``α = 1`` is the full norm-optimal step. A smaller ``α`` trades speed for
    robustness to model error; on the model, every ``α`` in ``(0, 1]`` keeps
    the error decreasing (``J`` is convex and ``Δu = 0`` is admissible), and
    for the constrained law keeps ``u_{k+1}`` feasible (a convex set holds the
    segment from ``u_k`` to the optimum).
    """
    if isinstance(alpha, bool | str | bytes):
        raise ParameterError(f"alpha: expected a number in (0, 1], got {alpha!r}")
    try:
        value = float(alpha)
    except (TypeError, ValueError):
        raise ParameterError(f"alpha: expected a number in (0, 1], got {alpha!r}") from None
    if not (0 < value <= 1):
        raise ParameterError(f"alpha: expected a number in (0, 1], got {alpha!r}")
    return value


@dataclass(frozen=True)
class _LiftedFactor:
    """Cholesky factor of ``GᵀQ̄G + R̄`` and the dense ``G`` for one ``N``."""

    G: np.ndarray
    factor: tuple[np.ndarray, bool]


class NormOptimalILC(LiftedLaw):
    """Norm-optimal ILC: each input minimises the next error plus the input change.

    The next input ``u_{k+1} = u_k + α Δu*`` steps towards the minimiser
    ``Δu*`` of, on the model ``e_{k+1} = e_k − G Δu`` (Amann, Owens and Rogers
    1996)::

        J(Δu) = ‖e_{k+1}‖²_Q + ‖Δu‖²_R + ‖u_k + Δu‖²_S
              = Σ_t e_{k+1}(t)ᵀ Q e_{k+1}(t) + Δu(t)ᵀ R Δu(t) + u_{k+1}(t)ᵀ S u_{k+1}(t),

    whose minimiser is, with ``Q̄ = I_N ⊗ Q``, ``R̄ = I_N ⊗ R``, ``S̄ = I_N ⊗ S``::

        Δu* = (Gᵀ Q̄ G + R̄ + S̄)⁻¹ (Gᵀ Q̄ e_k − S̄ u_k).

    ``S`` (default none) weights the input itself, as in Norrlöf's
    optimisation-based ILC (Norrlöf, "An adaptive iterative learning control
    algorithm with experiments on an industrial robot", IEEE Trans. Robotics
    and Automation 18(2), 2002): the error then converges to a non-zero
    balance of tracking and effort instead of to zero. ``α`` (default 1) is a
    relaxation of the step.

    **Per-sample weights.** ``Q``, ``R`` and ``S`` may change from sample to
    sample (Freeman, Cai, Rogers and Lewin 2011; Owens 2016, ch. 9): then
    ``Q̄ = diag(Q_0, ..., Q_(N−1))`` and likewise ``R̄``, ``S̄``, so that
    ``J = Σ_t e_{k+1}(t)ᵀ Q_t e_{k+1}(t) + Δu(t)ᵀ R_t Δu(t) + u_{k+1}(t)ᵀ S_t u_{k+1}(t)``.
    A ``Q`` that is zero except at a few samples (:func:`~ilc_opt.point_to_point`)
    asks only for those points to be met, and leaves the input free elsewhere
    (point-to-point ILC). The error then decreases in the ``Q̄``-seminorm.
    Both forms take per-sample weights (the Riccati one as a time-varying recursion).

    **Convergence.** Without ``S``, ``Δu = 0`` is admissible, so on the model
    ``‖e_{k+1}‖²_Q + ‖Δu*‖²_R ≤ ‖e_k‖²_Q``: the error decreases monotonically
    in the ``Q``-norm for any positive weights and any ``N``, with no step
    size to tune, and so it does for ``u_k + α Δu*`` (``J`` is convex). For
    ``Q = q I``, ``R = r I`` and the SVD ``G = U Σ Vᵀ``,
    ``e_{k+1} = U diag(1 − α σᵢ² q / (σᵢ² q + r)) Uᵀ e_k`` (see :meth:`contraction`).

    Each :meth:`~ilc_opt.Law.update`: ``u + α Δu*`` with ``Δu*`` minimising
    ``‖e − G Δu‖²_Q + ‖Δu‖²_R + ‖u + Δu‖²_S``.

    The predicted ``‖e − α G Δu*‖`` (2-norm) and, in ``info``, the implementation used
    (``"method"``) and the minimal cost ``J(Δu*)`` (``"cost"``). Raises
    :class:`~ilc_opt.SolverError` when ``GᵀQ̄G + R̄`` (lifted) or ``Ruu(i)`` (Riccati)
    is not numerically positive definite.

    Parameters
    ----------
    model : LinearModel or control system
        The discrete model the law trusts (ILC signal to outputs); a
        python-control system is converted (:class:`~ilc_opt.Law`).
    Q : float or array_like, shape (p, p), (p, N) or (N, p, p)
        Error weight per sample: a positive scalar (``Q = q I``), a
        symmetric positive semi-definite matrix, or per sample a non-negative
        weight per output and sample ``(p, N)`` (zeros allowed) or a matrix
        per sample ``(N, p, p)``. A ``(p, p)`` array is always a constant
        matrix (for ``N = p`` give per-sample weights as ``(N, p, p)``).
    R : float or array_like, shape (m, m), (m, N) or (N, m, m)
        Weight on the input change per sample: a positive scalar or a
        symmetric positive definite matrix, or per sample (positive
        definite at every sample).
    S : float or array_like, shape (m, m), (m, N) or (N, m, m), optional
        Weight on the next input itself: a positive scalar or a symmetric
        positive semi-definite matrix, or per sample.
    alpha : float
        Relaxation in ``(0, 1]`` (:func:`relaxation`); default 1.
    method : {"auto", "lifted", "riccati"}
        ``"lifted"``: the dense solve above. ``"riccati"``: the causal
        time-domain form (see Notes). ``"auto"``: ``"lifted"`` when
        ``N · max(m, p) ≤ 600``, otherwise ``"riccati"``. Both give the same
        ``Δu`` up to rounding, per-sample weights included (the Riccati
        recursion is then time-varying: ``Q_i``, ``R_i``, ``S_i`` in place of
        ``Q``, ``R``, ``S`` at sample ``i``).
    allow_singular : bool
        Accept a model whose outputs cannot be steered independently
        (:func:`~ilc_opt.laws.lifted_law.check_decoupling`), with a warning.

    Notes
    -----
    Costs, for ``n`` states and trials of ``N`` samples:

    - ``"lifted"``: builds the dense ``G`` and Cholesky-factors
      ``Gᵀ Q̄ G + R̄ + S̄`` once per ``N`` (O(N² m p) memory, O(N³ m³) time);
      each trial is then one triangular solve pair, O(N² m²).
    - ``"riccati"``: O(N) time and memory, no ``N × N`` matrix. With
      ``C̃ = C A^r``, ``D̃ = C A^(r−1) B`` for relative degree ``r ≥ 1``
      (``C̃ = C``, ``D̃ = D`` for ``r = 0``; row by row with each output's
      own delay ``r_c``), the outputs are
      ``y(r+i) = C̃ x(i) + D̃ Δu(i)`` with ``x(0) = 0``,
      ``x(i+1) = A x(i) + B Δu(i)``, so ``J`` is a finite-horizon LQ
      tracking cost with a cross term. A trial-independent Riccati sweep,
      run once per ``N`` (compiled chunks; O(N n³)), gives,
      from ``P(N) = 0``::

          Ruu(i) = R + S + D̃ᵀ Q D̃ + Bᵀ P(i+1) B
          Sxu(i) = C̃ᵀ Q D̃ + Aᵀ P(i+1) B
          K(i)   = Ruu(i)⁻¹ Sxu(i)ᵀ
          P(i)   = C̃ᵀ Q C̃ + Aᵀ P(i+1) A − Sxu(i) Ruu(i)⁻¹ Sxu(i)ᵀ.

      Each trial then runs two chunked CasADi sweeps, O(N n (n + m + p)):
      backwards from ``ξ(N) = 0``::

          g(i) = D̃ᵀ Q e_k(i) − S u_k(i) + Bᵀ ξ(i+1),     k(i) = Ruu(i)⁻¹ g(i)
          ξ(i) = Aᵀ ξ(i+1) + C̃ᵀ Q e_k(i) − K(i)ᵀ g(i)
               = (A − B K(i))ᵀ ξ(i+1) + (C̃ − D̃ K(i))ᵀ Q e_k(i),

      and forwards from ``x(0) = 0``: ``Δu(i) = −K(i) x(i) + k(i)``,
      ``x(i+1) = A x(i) + B Δu(i)``. Per-sample weights read ``Q_i``,
      ``R_i``, ``S_i`` at sample ``i`` of both (and have no stationary tail).

    Both forms, and the dense ``G`` used by the lifted one, are cached per
    trial length. The predicted error ``e_k − G Δu`` is computed matrix-free
    by :meth:`~ilc_opt.LiftedOperator.matvec`.

    References
    ----------
    N. Amann, D. H. Owens, E. Rogers, "Iterative learning control for
    discrete-time systems with exponential rate of convergence", IEE Proc.
    Control Theory Appl. 143(2), 217–224, 1996.

    C. T. Freeman, Z. Cai, E. Rogers, P. L. Lewin, "Iterative learning control
    for multiple point-to-point tracking application", IEEE Trans. Control
    Systems Technology 19(3), 590–600, 2011.

    D. H. Owens, *Iterative Learning Control: An Optimization Paradigm*,
    Springer, 2016.
    """

    name = "norm_optimal"

    def __init__(
        self,
        model: LinearModel,
        Q: Any,
        R: Any,
        *,
        S: Any = None,
        alpha: float = 1.0,
        method: str = "auto",
        allow_singular: bool = False,
    ) -> None:
        super().__init__(model, allow_singular=allow_singular)
        if not isinstance(method, str) or method not in _METHODS:
            raise ParameterError(
                f"method: expected one of {', '.join(map(repr, _METHODS))}, got {method!r}"
            )
        self.method = method
        p, m = model.n_outputs, model.n_inputs
        self._Q, self._q = sample_weight(Q, p, "Q", definite=False)
        self._R, self._r = sample_weight(R, m, "R", definite=True)
        self._S = None if S is None else sample_weight(S, m, "S", definite=False)[0]
        given = {"Q": Q, "R": R} if S is None else {"Q": Q, "R": R, "S": S}
        #: The per-sample weights: name -> the shape given (none for constant weights).
        self._varying = {
            k: real_array(v, k).shape for k, v in given.items() if getattr(self, f"_{k}").ndim == 3
        }
        lengths = {k: getattr(self, f"_{k}").shape[0] for k in self._varying}
        if len(set(lengths.values())) > 1:
            raise DimensionError(
                "Q, R, S: expected per-sample weights for the same number of samples, got "
                + ", ".join(
                    f"{k} of shape {self._varying[k]} ({n} samples)" for k, n in lengths.items()
                )
            )
        self.alpha = relaxation(alpha)
        self._lifted: dict[int, _LiftedFactor] = {}
        self._riccati: dict[int, RiccatiCore] = {}

    Q = property(lambda self: self._Q, doc="Error weight, ``(p, p)`` or per sample ``(N, p, p)``.")
    R = property(
        lambda self: self._R, doc="Input-change weight, ``(m, m)`` or per sample ``(N, m, m)``."
    )
    S = property(
        lambda self: self._S,
        doc="Input weight, ``(m, m)`` or per sample ``(N, m, m)``, or ``None``.",
    )

    def _overflow(self, N: int, what: str) -> ParameterError:
        """The error for weights so large that ``what`` leaves the float range."""
        return ParameterError(
            f"Q, R: expected weights with which {what} stays within the float range for "
            f"N={N}, got max |Q| = {np.max(np.abs(self._Q)):.3g} and max |R| = "
            f"{np.max(np.abs(self._R)):.3g}; scale them down together (their ratio sets the "
            f"update)"
        )

    def _input_weight(self) -> np.ndarray:
        """``R + S``: the weight on ``Δu`` per sample once ``‖u_k + Δu‖²_S`` is expanded."""
        return self._R if self._S is None else self._R + self._S

    def method_for(self, N: int) -> str:
        """The implementation used for trials of ``N`` samples: ``"lifted"`` or ``"riccati"``.

        Parameters
        ----------
        N : int
            Samples per trial, positive.

        Returns
        -------
        str
            ``method`` unless it is ``"auto"``; then ``"lifted"`` when
            ``N · max(m, p) ≤ 600``, otherwise ``"riccati"``.
        """
        N = positive_int(N, "N")
        if self.method != "auto":
            return self.method
        size = N * max(self.model.n_inputs, self.model.n_outputs)
        return "lifted" if size <= _AUTO_LIFTED_MAX else "riccati"

    def contraction(self, N: int) -> np.ndarray:
        """Predicted error contraction per singular value of ``G``: ``1 − α σᵢ² q / (σᵢ² q + r)``.

        For scalar weights ``Q = q I``, ``R = r I`` the error component along
        the ``i``-th left singular vector of ``G`` is multiplied by this factor
        every trial (on the model); components outside the range of ``G``
        (when ``p > m``) do not change. Uses a dense SVD of ``G``, so it is
        meant for small ``N`` (O(N³) time).

        Parameters
        ----------
        N : int
            Samples per trial, positive (small: the SVD is dense).

        Returns
        -------
        ndarray, shape (N min(m, p),)
            One factor per singular value, in the order of ``numpy.linalg.svd``
            (largest ``σᵢ`` first, so smallest factor first).

        Raises
        ------
        ParameterError
            When ``Q`` or ``R`` was given as a matrix, or ``S`` is given (the
            error then depends on the input, not on the error alone).
        """
        N = positive_int(N, "N")
        if self._q is None or self._r is None:
            raise ParameterError(
                "contraction: expected scalar weights Q = q and R = r, got a matrix weight; "
                "the per-singular-value factors hold only for Q = q I, R = r I"
            )
        if self._S is not None:
            raise ParameterError(
                "contraction: with an input weight S the next error depends on u_k too; "
                "there is no per-singular-value factor"
            )
        G = self._lifted[N].G if N in self._lifted else lifted_matrix(self.model, N)
        sigma = np.linalg.svd(G, compute_uv=False)
        return 1.0 - self.alpha * sigma**2 * self._q / (sigma**2 * self._q + self._r)

    def _update(self, u, e, y, signals) -> UpdateResult:
        """``u + α Δu*`` with ``Δu*`` minimising ``‖e − G Δu‖²_Q + ‖Δu‖²_R + ‖u + Δu‖²_S``."""
        for k, shape in self._varying.items():
            weight_samples(getattr(self, f"_{k}"), e.shape[1], k, shape)
        op = self.operator(e.shape[1])
        method = self.method_for(op.N)
        step = self._lifted_step if method == "lifted" else self._riccati_step
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused here
            du, change = step(e, u, op)  # change: G Δu*, from the Riccati sweep (else None)
        if not np.isfinite(du).all():
            raise self._overflow(op.N, f"the {method} solve")
        at_optimum = e - (op.matvec(du) if change is None else change)
        with np.errstate(over="ignore"):  # a huge error gives an infinite cost, not a warning
            cost = float(
                np.sum(at_optimum * weigh(self._Q, at_optimum)) + np.sum(du * weigh(self._R, du))
            )
            if self._S is not None:
                cost += float(np.sum((u + du) * weigh(self._S, u + du)))
        du = self.alpha * du
        predicted = e - self.alpha * (e - at_optimum) if self.alpha != 1.0 else at_optimum
        return UpdateResult(
            u=u + du,
            predicted_error_norm=safe_norm(predicted),
            info={"method": method, "cost": cost},
        )

    # -- lifted form ----------------------------------------------------------
    def _lifted_factor(self, N: int) -> _LiftedFactor:
        if N not in self._lifted:
            p, m = self.model.n_outputs, self.model.n_inputs
            G = lifted_matrix(self.model, N)
            Gs, W = G.reshape(N, p, N * m), self._input_weight()
            if self._Q.ndim == 3:  # Q̄ = diag(Q_0, ..., Q_(N−1))
                QG = np.einsum("iab,ibj->iaj", self._Q, Gs).reshape(N * p, N * m)
            else:  # Q̄ = I_N ⊗ Q
                QG = np.einsum("ab,ibj->iaj", self._Q, Gs).reshape(N * p, N * m)
            with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused here
                Wbar = (
                    scipy.linalg.block_diag(*np.broadcast_to(W, (N, m, m)))
                    if W.ndim == 3
                    else np.kron(np.eye(N), W)
                )
                H = G.T @ QG + Wbar
                H = 0.5 * H + 0.5 * H.T
            if not np.isfinite(H).all():
                raise self._overflow(N, "GᵀQ̄G + R̄")
            try:
                factor = scipy.linalg.cho_factor(H)
            except np.linalg.LinAlgError as exc:
                raise SolverError(
                    f"NormOptimalILC: expected GᵀQ̄G + R̄ + S̄ to be positive definite for N={N}, "
                    f"but its Cholesky factorisation failed ({exc})"
                ) from None
            self._lifted[N] = _LiftedFactor(G=G, factor=factor)
        return self._lifted[N]

    def _lifted_step(self, e: np.ndarray, u: np.ndarray, op: LiftedOperator) -> tuple:
        lifted = self._lifted_factor(op.N)
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused here
            rhs = lifted.G.T @ to_lifted(weigh(self._Q, e))  # Gᵀ Q̄ e
            if self._S is not None:
                rhs = rhs - to_lifted(weigh(self._S, u))  # − S̄ u_k
        if not np.isfinite(rhs).all():
            raise self._overflow(op.N, "GᵀQ̄e")
        return from_lifted(scipy.linalg.cho_solve(lifted.factor, rhs), self.model.n_inputs), None

    # -- causal (Riccati) form ------------------------------------------------
    def _shifted_output(self, N: int) -> tuple[np.ndarray, ...]:
        """Per-sample ``(A, B, C̃, D̃)`` with ``y_c(r_c+i) = C̃_i[c] x(i) + D̃_i[c] Δu(i)``.

        Each output ``c`` on its own samples (:func:`~ilc_opt.lifted.ltv.shifted_output`),
        stacked ``(N, rows, cols)`` (broadcast views for a constant model).
        """
        return (*self.model.matrices(N)[:2], *shifted_output(self.model, N))

    def _riccati_core(self, N: int) -> RiccatiCore:
        """The Riccati gains and the per-trial sweeps for trials of ``N`` samples."""
        if N not in self._riccati:
            self._riccati[N] = RiccatiCore(
                *self._shifted_output(N),
                self._Q,
                self._input_weight(),
                self._S,
                self.model.is_time_varying,
            )
        return self._riccati[N]

    def _riccati_step(self, e: np.ndarray, u: np.ndarray, op: LiftedOperator) -> tuple:
        return self._riccati_core(op.N).step(e, u)

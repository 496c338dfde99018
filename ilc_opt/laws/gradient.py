"""Gradient ILC, paper eq 25: ``u_{k+1} = u_k + β Gᵀ e_k``."""

from __future__ import annotations

import warnings

import numpy as np

from ilc_opt._checks import flag, safe_norm
from ilc_opt.errors import ILCWarning, ParameterError, StepSizeError
from ilc_opt.laws.base import UpdateResult
from ilc_opt.laws.lifted_law import LiftedLaw
from ilc_opt.lifted.operator import LiftedOperator
from ilc_opt.systems.linear import LinearModel

__all__ = ["GradientILC", "checked_gain", "describe_bounds", "parse_beta"]

#: A first update whose predicted error-norm factor ``‖(I − β G Gᵀ) e‖ / ‖e‖`` is
#: above this is reported as too slow to be of use: at 0.98 a tenfold reduction of
#: the error takes ``ln 10 / −ln 0.98 ≈ 114`` trials.
SLOW_FACTOR = 0.98


def parse_beta(beta: float | None) -> float | None:
    """``None`` or ``beta`` as a finite float (the range is checked per ``N``, later).

    Parameters
    ----------
    beta : float or None
        A learning gain, or ``None`` for the default ``1/σ̄(G)²``.
    """
    if beta is None:
        return None
    if isinstance(beta, bool | str | bytes):
        raise ParameterError(f"beta: expected a number or None, got {beta!r}")
    try:
        value = float(beta)
    except (TypeError, ValueError):
        raise ParameterError(f"beta: expected a number or None, got {beta!r}") from None
    if not np.isfinite(value):
        raise ParameterError(f"beta: expected a finite number, got {beta}")
    return value


def checked_gain(op: LiftedOperator, beta: float | None, allow_divergent: bool) -> float:
    """``beta``, or ``1/σ̄²`` when it is ``None``, checked against ``(0, 2/σ̄²)``.

    ``σ̄`` is the certified bound of :meth:`~ilc_opt.LiftedOperator.norm`
    (never below ``σ̄(G)``, at most 10 % above), so the default and every
    accepted gain are below ``2/σ̄(G)²``: monotone convergence on the model
    is guaranteed, not estimated. A gain between ``2/σ̄_bound²`` and the
    (unknown) exact ``2/σ̄(G)²`` is refused although it may converge.

    Raises
    ------
    StepSizeError
        When ``beta`` is outside the range and ``allow_divergent`` is false.
    """
    bound = op.norm_bound()
    if beta is None:
        return 1.0 / bound.value**2
    limit = 2.0 / bound.value**2
    if not allow_divergent and not 0.0 < beta < limit:
        raise StepSizeError(
            f"beta: expected 0 < beta < 2/σ̄(G)² = {limit:.6g} for N={op.N} "
            f"(monotone convergence; {bound}), got {beta:.6g}; pass allow_divergent=True "
            f"to run it anyway"
        )
    return beta


def describe_bounds(law: LiftedLaw) -> str:
    """The certified ``σ̄`` of every trial length the law has met, for its ``repr``."""
    ops = sorted(law._operators.items())
    done = [f"N={N}: {op.known_bound}" for N, op in ops if op.known_bound is not None]
    return "; ".join(done) if done else "σ̄(G) not computed yet"


class GradientILC(LiftedLaw):
    """Steepest descent on ``½‖e‖²`` (paper eqs 19–25) with a fixed gain ``β``.

    The error evolves as ``e_{k+1} = (I − β G Gᵀ) e_k`` (eq 28), so the error
    norm decreases monotonically for every ``e_0`` **iff**
    ``0 < β < 2 / σ̄(G)²``. (Correction 3 to the paper, which states
    ``2 / σ̄(G)``: the eigenvalues of ``β G Gᵀ`` are ``β σᵢ²``.)

    Each :meth:`~ilc_opt.Law.update`: ``u + β Gᵀ e`` (eq 25), with the predicted
    ``‖(I − β G Gᵀ) e‖`` (eq 28).

    ``step`` is the gain ``β``; ``info`` holds the certified ``σ̄`` (``"sigma_max"``),
    its proven lower bound (``"sigma_lower"``) and how it was obtained
    (``"sigma_method"``). Raises :class:`~ilc_opt.StepSizeError` as :meth:`gain` does.

    Parameters
    ----------
    model : LinearModel or control system
        The discrete model the law trusts (ILC signal to outputs); a
        python-control system is converted (:class:`~ilc_opt.Law`).
    beta : float, optional
        Learning gain. Default ``1 / σ̄²``, computed for each trial length.
    allow_divergent : bool
        Accept a ``beta`` outside ``(0, 2/σ̄²)`` instead of raising
        :class:`~ilc_opt.StepSizeError`.
    allow_singular : bool
        Accept a model whose outputs cannot be steered independently
        (:func:`~ilc_opt.laws.lifted_law.check_decoupling`), with a warning.

    Notes
    -----
    ``σ̄`` is the certified bound of :meth:`~ilc_opt.LiftedOperator.norm_bound`:
    never below the largest singular value of ``G`` for the trial length in
    use and at most 10 % above it, so the default gain is within a factor
    ``1/1.21`` of ``1/σ̄(G)²`` and every accepted gain converges
    monotonically on the model. It depends on ``N`` and is computed once per
    ``N`` (its value and method are in every :class:`UpdateResult`'s
    ``info`` and in ``repr``); :meth:`beta_bound` gives ``2/σ̄²`` for a trial
    length. Each update costs one adjoint and one forward simulation (for the
    predicted error), O(N) (O(N log N) by FFT for a constant model).

    Long trials are allowed, with no limit of their own: on a SISO model of
    three states, the first update at ``N = 2·10⁷`` took about a minute and
    3 GB (most of it the σ̄ certification, once per ``N``), one at ``N = 10⁶``
    2 s. What the Markov parameters would allocate is bounded (a
    :class:`~ilc_opt.ParameterError` above 4 GiB, before allocating), and an
    unstable model whose parameters leave the float range over ``N`` samples
    is a :class:`~ilc_opt.ModelError`.

    **Slow convergence is reported.** Per singular value ``σᵢ`` of ``G`` the
    error contracts by ``|1 − β σᵢ²|`` per trial, so an error whose content lies
    where ``σᵢ ≪ σ̄`` (the reference's frequencies on a lightly damped plant,
    whose resonance sets ``σ̄``) is learned at a rate near 1 whatever
    ``β < 2/σ̄²``. The first update for each trial length computes the
    predicted factor ``ρ = ‖(I − β G Gᵀ) e‖ / ‖e‖`` (eq 28) anyway; when
    ``ρ >`` :data:`SLOW_FACTOR` the law warns once (:class:`~ilc_opt.ILCWarning`
    with ``ρ`` and the trials a tenfold reduction would take,
    ``ln 10 / −ln ρ``), pointing to :class:`~ilc_opt.NormOptimalILC` and
    :class:`~ilc_opt.OptimalGainGradientILC`, whose steps do not shrink
    with ``σ̄``.
    """

    name = "gradient"

    def __init__(
        self,
        model: LinearModel,
        beta: float | None = None,
        *,
        allow_divergent: bool = False,
        allow_singular: bool = False,
    ) -> None:
        super().__init__(model, allow_singular=allow_singular)
        self.beta = parse_beta(beta)
        self.allow_divergent = flag(allow_divergent, "allow_divergent")
        self._rate_checked: set[int] = set()  # trial lengths whose first update was checked
        self._slow_warned = False

    def _repr_note(self) -> str:
        return f"; {describe_bounds(self)}"

    def beta_bound(self, N: int) -> float:
        """``2 / σ̄²`` for trials of ``N`` samples: gains below it converge monotonically.

        Parameters
        ----------
        N : int
            Samples per trial (the bound depends on it through ``σ̄(G)``).

        Returns
        -------
        float
            The bound with the certified ``σ̄`` (never below ``σ̄(G)``), so at
            most the supremum ``2/σ̄(G)²`` of convergent gains and at least
            ``1/1.21`` of it; computed once per ``N``.
        """
        return 2.0 / self.operator(N).norm() ** 2

    def gain(self, N: int) -> float:
        """The gain used for trials of ``N`` samples.

        Parameters
        ----------
        N : int
            Samples per trial, for which the gain is checked.

        Returns
        -------
        float
            ``beta``, or ``1 / σ̄²`` when ``beta`` is ``None``.

        Raises
        ------
        StepSizeError
            When ``beta`` is outside ``(0, 2/σ̄²)`` for this ``N`` and
            ``allow_divergent`` is false.
        """
        return checked_gain(self.operator(N), self.beta, self.allow_divergent)

    def _update(self, u, e, y, signals) -> UpdateResult:
        """``u + β Gᵀ e`` (eq 25), with the predicted ``‖(I − β G Gᵀ) e‖`` (eq 28)."""
        op = self.operator(e.shape[1])
        beta = self.gain(op.N)
        with np.errstate(over="ignore", invalid="ignore"):  # overflow: refused below
            direction = op.rmatvec(e)
            predicted = e - beta * op.matvec(direction)
            u_next = u + beta * direction
        predicted_norm = safe_norm(predicted)
        if op.N not in self._rate_checked:
            self._rate_checked.add(op.N)
            self._check_rate(predicted_norm, safe_norm(e), beta)
        return UpdateResult(
            u=u_next,
            beta=beta,
            predicted_error_norm=predicted_norm,
            info=op.norm_bound().info(),
        )

    def _check_rate(self, predicted: float, now: float, beta: float) -> None:
        """Warn once if the predicted factor ``ρ = predicted / now`` tops :data:`SLOW_FACTOR`."""
        if not (now > 0 and np.isfinite(predicted)) or self._slow_warned:
            return
        rho = predicted / now
        if not SLOW_FACTOR < rho < 1:  # ρ ≥ 1: not convergent at all, a matter for the guard
            return
        self._slow_warned = True
        trials = np.log(10.0) / -np.log(rho)
        warnings.warn(
            f"{self.name}: the predicted error-norm factor of this update is ρ = {rho:.6f} per "
            f"trial (‖(I − βGGᵀ)e‖/‖e‖ with β = {beta:.4g}): a tenfold reduction would take "
            f"about {trials:,.0f} trials. The error lies where G's gain is far below σ̄(G) "
            f"(e.g. a lightly damped mode sets σ̄), and no β < 2/σ̄² learns it faster; "
            f"NormOptimalILC or OptimalGainGradientILC take steps that do not shrink with σ̄",
            ILCWarning,
            stacklevel=4,
        )

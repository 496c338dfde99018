"""A well-scaled realisation of a linear model for the constrained laws' sparse QP.

The sparse QP of a constrained law carries the model's states ``x(1) … x(N)``
as variables beside the input changes. Its conditioning is that of the
realisation: the companion form python-control gives a transfer function
(``control.ss(tf)``) has states that are delayed copies of one signal, each
the input integrated through the slow poles, millions of times larger than
the input, and an output ``C x`` that cancels them down to the size of ``y``
(on a two-mass servo under PD at 1 kHz: states up to 4e6 per unit input,
``C`` entries 1e-6 that sum to 4e-8). PIQP, OSQP and Clarabel all failed on
that QP (dual infeasible, almost solved), the stage-wise interior point too.

:func:`input_normal` changes the state coordinates, ``x = T x̃``, so that the
trial's controllability Gramian ``W = Σ_{t<N} A^t B Bᵀ A^tᵀ`` becomes the
identity: each state moves by at most the input's energy, and no output
cancels large states. The input-output map (every Markov parameter) is the
same up to rounding of ``cond(T)·ε`` (a similarity transform).
"""

from __future__ import annotations

import numpy as np

from ilc_opt.systems._markov import controllability_blocks
from ilc_opt.systems.linear import LinearModel

__all__ = ["input_normal", "transformed"]

#: A realisation is kept as it is while its Gramian's eigenvalues lie within
#: ``[1/WELL_SCALED, WELL_SCALED]`` (states per unit input energy within 1e-4 … 1e4):
#: the Hummingbird loop's lie in ``[3.4e-5, 21]``, the companion form above reaches
#: 1.6e13. Kept, a QP the backends already solve is not perturbed by the change of
#: coordinates (whose rounding moved one interior-point optimum by 2e-7 relative).
WELL_SCALED = 1e8
#: Directions of ``W`` weaker than this, relative to its largest, are kept at that size
#: (uncontrollable states: ``T`` stays invertible, with a condition of at most 1e6).
WEAK_DIRECTION = 1e-12


def input_normal(model: LinearModel, N: int) -> np.ndarray | None:
    """``T`` such that ``x = T x̃`` makes the trial's controllability Gramian the identity.

    For a constant model with states, ``W = V diag(w) Vᵀ`` (the Gramian over
    ``N`` samples, from the stepped blocks ``A^t B``), and ``T = V diag(√w)``,
    so ``T⁻¹ W T⁻ᵀ = I``; ``x = T x̃`` gives ``Ã = T⁻¹ A T``, ``B̃ = T⁻¹ B``,
    ``C̃ = C T`` (:func:`transformed`). ``None`` for a time-varying model, a
    model without states, a Gramian that is not finite, or a realisation that is
    already well scaled (:data:`WELL_SCALED`): nothing to gain.
    """
    if model.is_time_varying or not model.n_states or N < 1:
        return None
    blocks = controllability_blocks(model.A, model.B, N)  # (N, n, m)
    W = np.einsum("tim,tjm->ij", blocks, blocks)
    if not np.isfinite(W).all():
        return None
    w, V = np.linalg.eigh(0.5 * (W + W.T))
    if not w[-1] > 0 or (w[0] >= 1 / WELL_SCALED and w[-1] <= WELL_SCALED):
        return None
    return V * np.sqrt(np.maximum(w, WEAK_DIRECTION * w[-1]))


def transformed(model: LinearModel, T: np.ndarray) -> LinearModel:
    """``model`` in the coordinates ``x = T x̃``: ``(T⁻¹ A T, T⁻¹ B, C T, D)``."""
    Ti = np.linalg.inv(T)
    return LinearModel(
        Ti @ model.A @ T,
        Ti @ model.B,
        model.C @ T,
        model.D,
        model.dt,
        input_names=model.input_names,
        output_names=model.output_names,
        relative_degree=model.relative_degrees,  # the model's own, not one found again
    )

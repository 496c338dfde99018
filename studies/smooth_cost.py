"""A smooth-feedforward ILC cost of your own, for the Hummingbird bench.

Norm-optimal ILC (:class:`~ilc_opt.NormOptimalILC`) picks the next
feedforward torque ``u`` by minimising ``‖e‖²_Q + ‖u − u_prev‖²_R`` on the
model. On the bench of the paper study (``ilc_opt.studies.paper``: the
Hummingbird under an attitude PID, 8 s trials at ``dt = 0.02 s``, the
sinusoid on roll and pitch) it drives the error down within a few trials,
but the torque it learns moves sharply from sample to sample, which a real
rotor set does not like. None of the built-in laws can penalise that, so we
write the cost ourselves::

    J(u) = Σ_c w_c ‖e_c‖² + ρ ‖u − u_prev‖² + γ ‖Δ_t u‖²

- ``w_c`` weights the channels: yaw ``ψ`` is held at zero and only moves
  through coupling, so it is weighted less than roll ``φ`` and pitch ``θ``;
- ``ρ ‖u − u_prev‖²`` is norm-optimal's trial-to-trial damping;
- ``γ ‖Δ_t u‖²``, with ``(Δ_t u)(t) = u(t+1) − u(t)``, penalises the rate of
  change in time of the whole feedforward torque (not of the update).

In code this is a few lines of CasADi, handed to
:class:`~ilc_opt.laws.custom.law.CustomCostILC` (see :func:`smooth_cost`)::

    def cost(e, u, u_prev):
        tracking = sum(w[c] * ca.sumsqr(e[c, :]) for c in range(3))
        return tracking + rho * ca.sumsqr(u - u_prev) + gamma * ca.sumsqr(ca.diff(u, 1, 1))

``e`` is the *predicted* next error: the law adds the model's states over the
trial as variables, so the cost can be any expression of ``e``, ``u`` and
``u_prev``. This one is quadratic, so every trial is one sparse QP (PIQP).

``ilc-opt custom-cost`` (:mod:`ilc_opt.studies.custom_cost_study`) runs this
law against norm-optimal ILC on the bench.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca

__all__ = ["SmoothWeights", "custom_cost", "smooth_cost"]


@dataclass(frozen=True)
class SmoothWeights:
    """The weights of the smooth-feedforward cost (see the module docstring).

    Attributes
    ----------
    channels : tuple of float
        ``w_c`` for ``φ``, ``θ``, ``ψ``.
    rho : float
        ``ρ``, the weight of ``‖u − u_prev‖²`` (norm-optimal's ``R = ρ I``).
    gamma : float
        ``γ``, the weight of ``‖Δ_t u‖²``.
    """

    channels: tuple[float, float, float] = (1.0, 1.0, 0.1)
    rho: float = 1e-4
    gamma: float = 1e-3


def smooth_cost(weights: SmoothWeights) -> Callable[[ca.MX, ca.MX, ca.MX], ca.MX]:
    """The cost ``Σ_c w_c ‖e_c‖² + ρ ‖u − u_prev‖² + γ ‖Δ_t u‖²`` as a CasADi callable.

    Parameters
    ----------
    weights : SmoothWeights
        ``w_c``, ``ρ`` and ``γ``.

    Returns
    -------
    callable
        ``cost(e, u, u_prev)`` for :class:`~ilc_opt.laws.custom.law.CustomCostILC`.
    """
    w = [float(c) for c in weights.channels]
    rho, gamma = float(weights.rho), float(weights.gamma)

    def cost(e: ca.MX, u: ca.MX, u_prev: ca.MX) -> ca.MX:
        tracking = sum(w[c] * ca.sumsqr(e[c, :]) for c in range(len(w)))
        rate = ca.diff(u, 1, 1)  # u(t+1) − u(t), one column per sample pair
        return tracking + rho * ca.sumsqr(u - u_prev) + gamma * ca.sumsqr(rate)

    return cost


def custom_cost(setup: Any) -> Callable[[ca.MX, ca.MX, ca.MX], ca.MX]:
    """The cost of the ``custom`` law of ``ilc-opt compare``: the smooth-feedforward cost
    scaled to the setup's norm-optimal weights, ``w = (Q, Q, Q/10)``, ``ρ = R``, ``γ = 10 R``.

    Parameters
    ----------
    setup : PaperSetup
        Gives ``Q`` and ``R`` (any object with these two; this module imports no setup,
        which imports it).
    """
    weights = SmoothWeights(
        channels=(setup.Q, setup.Q, setup.Q / 10), rho=setup.R, gamma=10 * setup.R
    )
    return smooth_cost(weights)

"""A double-mass servo under a series PID: the benchmark of Liao-McPherson's constrained ILC.

The plant is a motor inertia ``Jm`` driving a load inertia ``Jl`` through a
shaft of stiffness ``k``; ``bm``, ``bl`` damp the motor and the load to the
frame, ``c`` the shaft. With the motor torque ``τ`` as input and the motor
angle ``θm`` as output (the measured one; closed on the load angle, this PID
gives an unstable loop)::

    Jm θm'' = τ − bm θm' − k (θm − θl) − c (θm' − θl')
    Jl θl'' =   − bl θl' + k (θm − θl) + c (θm' − θl')

with ``Jm = Jl = 1``, ``k = 100`` and every damping 1. The controller is the
series PID ``K(s) = 10 (1 + 1/s)(s + 1)/(0.02 s + 1)`` on ``r − θm``; the ILC
signal ``v`` is added to the controller's torque (ILC at the plant input), or
to the reference (``at="reference"``: the heuristic-ILC example of the same
library, ``HeuristicILC(Q, L, :ref)``).
The loop is closed in continuous time and the closed loop, from ``(v, r)`` to
``θm``, discretised by zero-order hold at ``dt = 0.02 s``: the set-up of the
constrained-ILC example of IterativeLearningControl2.jl (``c2d(feedback(P, C),
Ts)``), which reproduces Liao-McPherson, Balta, Rupenyan and Lygeros, "On
robustness in optimization-based constrained iterative learning control",
IEEE Control Systems Letters 6, 2022 (arXiv:2203.05291).

The reference, on ``t = 0, 0.02, ..., 3π`` (472 samples), is
``sign(x) ((|x| + 0.01)^0.2 − 0.01^0.2)`` with ``x = sin t``, replaced by
``sign(x)`` for ``t > 2π``. Sample 0 is ``r(0) = y(0) = 0`` for every input;
the input ``v(0) ... v(470)`` moves ``y(1) ... y(471)``, so a trial has
``N = 471`` samples on the toolkit's grid and :func:`rms` averages over all
472 (sample 0 counts with error 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ilc_opt import ArgumentError, LinearModel, LinearPlant

__all__ = ["ServoSetup", "closed_loop", "controller", "ilc_plant", "plant", "reference", "rms"]


@dataclass(frozen=True)
class ServoSetup:
    """The physical constants, the PID and the sampling of the benchmark."""

    Jm: float = 1.0
    Jl: float = 1.0
    k: float = 100.0
    bm: float = 1.0
    bl: float = 1.0
    c: float = 1.0
    gain: float = 10.0
    filter_tau: float = 0.02
    dt: float = 0.02

    @property
    def N(self) -> int:
        """Samples per trial on the toolkit's grid (``y(1) ... y(471)``)."""
        return reference(self.dt).size - 1


def plant(setup: ServoSetup = ServoSetup()) -> LinearModel:
    """The continuous servo, states ``(θm, θm', θl, θl')``, torque in, motor angle out."""
    s = setup
    A = [
        [0, 1, 0, 0],
        [-s.k / s.Jm, -(s.bm + s.c) / s.Jm, s.k / s.Jm, s.c / s.Jm],
        [0, 0, 0, 1],
        [s.k / s.Jl, s.c / s.Jl, -s.k / s.Jl, -(s.bl + s.c) / s.Jl],
    ]
    B = [[0], [1 / s.Jm], [0], [0]]
    return LinearModel(A, B, [[1, 0, 0, 0]], None, output_names=["theta_m"])


def controller(setup: ServoSetup = ServoSetup()) -> LinearModel:
    """``K(s) = g (1 + 1/s)(s + 1)/(τ s + 1) = g (s + 1)² / (s (τ s + 1))`` in state space.

    Written as ``K = g/τ + (a1 s + a0) / (s² + s/τ)`` (a proper part and a
    strictly proper remainder), in controllable canonical form.
    """
    g, tau = setup.gain, setup.filter_tau
    # g (s² + 2 s + 1) / (τ s² + s) = g/τ + ((2g − g/τ) s + g) / (τ s² + s)
    a1, a0 = (2 * g - g / tau) / tau, g / tau
    A = [[0, 1], [0, -1 / tau]]
    return LinearModel(A, [[0], [1]], [[a0, a1]], [[g / tau]])


def closed_loop(setup: ServoSetup = ServoSetup(), total_input: bool = False) -> LinearModel:
    """The discrete loop with inputs ``(v, r)`` and output ``θm`` (and the total torque ``u``).

    ``u = K(r − y) + v`` with the continuous plant ``(Ap, Bp, Cp)`` and
    controller ``(Ac, Bc, Cc, Dc)``, states ``(xp, xc)``::

        A = [[Ap − Bp Dc Cp, Bp Cc], [−Bc Cp, Ac]],   B = [[Bp, Bp Dc], [0, Bc]],

    then zero-order hold at ``dt`` (inputs held between samples). With
    ``total_input`` a second output is the torque the motor gets,
    ``u = [−Dc Cp, Cc] x + [1, Dc] (v, r)`` (the signal the published example
    bounds by ±500 in "Constraining the total control input").
    """
    P, K = plant(setup), controller(setup)
    Ap, Bp, Cp = P.A, P.B, P.C
    Ac, Bc, Cc, Dc = K.A, K.B, K.C, K.D
    A = np.block([[Ap - Bp @ Dc @ Cp, Bp @ Cc], [-Bc @ Cp, Ac]])
    B = np.block([[Bp, Bp @ Dc], [np.zeros((2, 1)), Bc]])
    C = np.hstack([Cp, np.zeros((1, 2))])
    D, names = np.zeros((1, 2)), ["theta_m"]
    if total_input:
        C = np.vstack([C, np.hstack([-Dc @ Cp, Cc])])
        D, names = np.vstack([D, np.hstack([np.ones((1, 1)), Dc])]), ["theta_m", "u"]
    loop = LinearModel(A, B, C, D, input_names=["v", "r"], output_names=names)
    return loop.discretize(setup.dt)


def reference(dt: float = 0.02) -> np.ndarray:
    """The reference on ``t = 0, dt, ..., ≤ 3π`` (472 samples at ``dt = 0.02``)."""
    t = np.arange(0.0, 3 * np.pi, dt)
    x = np.sin(t)
    r = np.sign(x) * ((np.abs(x) + 0.01) ** 0.2 - 0.01**0.2)
    return np.where(t > 2 * np.pi, np.sign(x), r)


def ilc_plant(
    setup: ServoSetup = ServoSetup(), at: str = "input"
) -> tuple[LinearPlant, LinearModel, np.ndarray]:
    """The loop as ILC sees it: the plant, the model from the ILC signal to ``θm``, the reference.

    Parameters
    ----------
    setup : ServoSetup
        The constants (``ServoSetup(Jl=1.5)``: the published "actual" plant,
        50 % more load than modelled).
    at : {"input", "reference"}
        Where the ILC signal enters: added to the controller's torque, or to
        the reference ``r``.

    Returns
    -------
    plant : LinearPlant
        ``y = G v + (response to r)`` on ``y(1) ... y(N)``.
    model : LinearModel
        ``v`` to ``θm`` (the first input of :func:`closed_loop`), or for
        ``at="reference"`` ``r`` to ``θm`` (the second).
    target : ndarray, shape (1, N)
        ``r(1) ... r(N)``, what ``y`` must follow.
    """
    if at not in ("input", "reference"):
        raise ArgumentError(f"at: expected 'input' or 'reference', got {at!r}")
    loop = closed_loop(setup)
    r = reference(setup.dt)
    B = loop.B[:, :1] if at == "input" else loop.B[:, 1:]
    model = LinearModel(loop.A, B, loop.C, None, setup.dt, output_names=["theta_m"])
    to_r = LinearModel(loop.A, loop.B[:, 1:], loop.C, None, setup.dt)
    _, y = to_r.simulate(r[None, :])  # y(0) ... y(471) from r(0) ... r(471)
    return LinearPlant(model, offset=y[:, 1:]), model, r[None, 1:]


def rms(e: np.ndarray) -> float:
    """RMS of a trial's error over all 472 samples (sample 0, always 0, included)."""
    e = np.asarray(e, dtype=float).reshape(-1)
    return float(np.sqrt(np.sum(e**2) / (e.size + 1)))

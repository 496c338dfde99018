"""How fast a custom quadratic cost solves, against the built-in laws with the same cost.

``python -m ilc_opt.studies.custom_cost_timing [N]`` (``N = 2000`` by default)
builds the Hummingbird bench's closed-loop model (15 states, 3 inputs, 3
outputs; :mod:`ilc_opt.studies.hummingbird_setup`) and times, in the same
run and on the same random ``(u_k, e_k)``:

- :class:`~ilc_opt.CustomCostILC` with ``cost(ctx) = q ‖e_next‖² + r ‖Δu‖²``
  (no inequality: its KKT system, factorised once, ``ilc_opt.laws.custom._kkt``);
- :class:`~ilc_opt.ConstrainedNormOptimalILC` ``(model, q, r)`` without
  constraints: the built-in law that solves the same sparse QP with the same
  backend (PIQP);
- :class:`~ilc_opt.NormOptimalILC` ``(model, q, r)``: the built-in
  unconstrained law, a Riccati sweep (``method="auto"`` at this size).

Each update is timed after a first one that builds the problem (the best of
``repeats``, 15 by default: on a shared machine single updates vary by up to
2× from run to run, and the best of many is the least disturbed); the script
prints the times, their ratios to the custom law, the largest difference
between the updates and the time of that first update (building the problem
for this ``N`` included).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ilc_opt import make_law

from .hummingbird_setup import PaperSetup, bench

__all__ = ["Timing", "main", "measure"]


@dataclass(frozen=True)
class Timing:
    """Seconds per update (best of the repeats), the largest difference from ours and
    the seconds of the first update (which builds the problem)."""

    name: str
    seconds: float
    difference: float
    first: float


def _best(law, u: np.ndarray, e: np.ndarray, repeats: int) -> tuple[float, np.ndarray, float]:
    start = time.perf_counter()
    law.update(u, e)  # builds the problem / sweeps for this N
    first = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = law.update(u, e)
        times.append(time.perf_counter() - start)
    return min(times), result.u, first


def measure(N: int = 2000, repeats: int = 15, q: float = 100.0, r: float = 1e-4) -> list[Timing]:
    """Time the three laws on one update of ``N`` samples (the custom law first).

    Parameters
    ----------
    N : int
        Samples per trial (``dt = 0.02 s``).
    repeats : int
        Timed updates per law; the best counts.
    q, r : float
        The weights of ``q ‖e‖² + r ‖Δu‖²``.
    """
    setup = PaperSetup(duration=N * PaperSetup.dt)
    model = bench(setup, setup.references()["sine"]).linear_model()
    rng = np.random.default_rng(0)
    u, e = 0.01 * rng.standard_normal((3, N)), 0.01 * rng.standard_normal((3, N))
    laws = {
        "custom cost (cost(ctx))": make_law(
            "custom", model, cost=lambda ctx: q * ca.sumsqr(ctx.e_next) + r * ca.sumsqr(ctx.du)
        ),
        "ConstrainedNormOptimalILC": make_law("constrained_norm_optimal", model, Q=q, R=r),
        "NormOptimalILC (Riccati)": make_law("norm_optimal", model, Q=q, R=r),
    }
    out, ours = [], None
    for name, law in laws.items():
        seconds, u_next, first = _best(law, u, e, repeats)
        ours = u_next if ours is None else ours
        out.append(Timing(name, seconds, float(np.abs(u_next - ours).max()), first))
    return out


def main(argv: list[str] | None = None) -> None:
    """Print the timings of :func:`measure` and their ratios to the custom law."""
    args = sys.argv[1:] if argv is None else argv
    N = int(args[0]) if args else 2000
    timings = measure(N)
    ours = timings[0].seconds
    print(f"one update at N = {N} (Hummingbird closed loop, 15 states, 3 inputs)")
    print(f"{'law':<28}{'s/update':>10}{'custom / law':>14}{'max |Δu_next|':>15}{'first (s)':>11}")
    for t in timings:
        print(
            f"{t.name:<28}{t.seconds:>10.4f}{ours / t.seconds:>14.2f}{t.difference:>15.2e}"
            f"{t.first:>11.2f}"
        )


if __name__ == "__main__":
    main()

"""Benchmarks: ilc-opt against the dense lifted baseline, and the QP backends, side by side.

``ilc-opt benchmark`` (:mod:`.run`) times the update laws and the nonlinear trial.

System (:mod:`.system`): the Hummingbird closed loop of
:mod:`ilc_opt.studies.hummingbird_setup` (n = 15
states: 6 of the attitude model, 9 of the PIDs; 3 inputs, 3 outputs),
linearised at hover, at every size ``N`` (the trial is ``N · dt`` long, so
N = 100,000 is a 2000 s trial of the same loop). Reference: the paper's
10° step on roll and pitch, placed at 1/8 of the trial as in the paper's
8 s trial. The data of every update come from the nonlinear bench: trial 1
runs the PID alone (u = 0), later trials follow the law's own updates on the
linear model.

Each case (law × size × implementation, :mod:`.cases`) runs in a fresh Python process, so
that (a) the first update really starts from scratch, (b) the peak memory is
that case's alone: the child's peak RSS (``VmHWM``; ``ru_maxrss`` elsewhere)
and its rise above the level after imports and data loading. The peak RSS
sees every allocation (numpy, CasADi's C++, OSQP's C); tracemalloc sees only
Python's and numpy's, so it would under-count ours. It is reported too, from
a separate pass, where that pass is cheap.

Times: the first update of a fresh law object (set-up included) and the
median over ``--repeats`` further trials. The benchmark never asserts a
time: it reports the ratios and whether each of its targets is met (:mod:`.report`).
The dense baselines, written plainly with NumPy and SciPy, are in :mod:`.dense`.

``ilc-opt benchmark-qp`` (:mod:`.qp`) measures the QP backends of the
constrained laws on the problems of :mod:`.qp_battery`.
"""

from .run import BENCH, COMMAND, LAWS, run_benchmark
from .system import hinf_bound

__all__ = ["BENCH", "COMMAND", "LAWS", "hinf_bound", "run_benchmark"]

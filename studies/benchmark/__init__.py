"""Benchmarks: ilc-opt against dense lifted baselines, and the QP backends, side by side.

``ilc-opt benchmark`` (:mod:`.run`) times the update laws, the nonlinear trial
and ``LinearModel.simulate``; ``--quick`` is the one-minute version CI runs.

System (:mod:`.system`): the Hummingbird closed loop of
:mod:`ilc_opt.studies.hummingbird_setup` (n = 15 states: 6 of the attitude
model, 9 of the PIDs; 3 inputs, 3 outputs), linearised at hover, at every size
``N`` (the trial is ``N · dt`` long, so N = 100,000 is a 2000 s trial of the
same loop). Reference: the paper's 10° step on roll and pitch, placed at 1/8
of the trial as in the paper's 8 s trial. The data of every update come from
the nonlinear bench: trial 1 runs the PID alone (u = 0), later trials follow
the law's own updates on the linear model.

How it measures (:mod:`.cases`): each case (law × size × implementation) runs
in fresh Python processes (``--processes``, medians reported) with the BLAS
threads pinned; imports and loading happen before any clock; the law's
constructor, its first update and the median of later updates are timed
apart; the law's memory is tracemalloc's peak in its own calls, the harness's
simulation counted apart, with the process's RSS rise beside it. The
baselines (:mod:`.dense`), written plainly with NumPy, SciPy and PIQP's dense
backend, run up to N = 2000, measured, never extrapolated. The "limit" column
is a flop estimate at the GEMM rate measured in the same run, and says so
(:mod:`.report`). The budget (``--budget``) is the whole run's: no case starts
that is predicted to pass it, and the report says which did not run.

``ilc-opt benchmark-qp`` (:mod:`.qp`) measures the QP backends of the
constrained laws on the problems of :mod:`.qp_battery`.
"""

from .run import COMMAND, LAWS, QUICK, run_benchmark
from .system import hinf_bound

__all__ = ["COMMAND", "LAWS", "QUICK", "hinf_bound", "run_benchmark"]

"""Benchmarks: ``ilc-opt benchmark`` (the update laws against the dense lifted baseline)
and ``ilc-opt benchmark-qp`` (the QP backends of the constrained laws)."""

from .cases import BENCH, COMMAND, LAWS, hinf_bound, run_benchmark

__all__ = ["BENCH", "COMMAND", "LAWS", "hinf_bound", "run_benchmark"]

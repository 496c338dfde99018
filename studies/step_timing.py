"""How the cost of one ``ilc-opt step`` grows with the trials recorded: a ratio, one run.

``python -m ilc_opt.studies.step_timing [--trials 30] [--samples 100] [--repeats 3]``
makes an experiment store of a warm-started law
(:class:`~ilc_opt.ConstrainedNormOptimalILC` with input bounds, its own stage-wise
QP solver) on a small two-input, two-output linear bench, and runs ``trials``
steps in this process (each the work of ``ilc-opt step``: open the store,
check the log, update the law, commit), the log of each trial simulated on a
:class:`~ilc_opt.LinearPlant` of the model. It prints the wall time of step 3
and step ``trials`` and their ratio: with the law's state kept in the store
(:mod:`ilc_opt.experiment.law_state`) a step does not pass the earlier trials
through the law again, so the ratio stays near 1 (noise: a shared machine
varies single steps by tens of percent). Beside it, the same two steps'
replay of the recorded trials (:func:`~ilc_opt.experiment.law_state.replayed`,
what a store without a kept state still does): it grows with the trials.

Each time is the best of ``repeats`` stores, the least disturbed.
"""

from __future__ import annotations

import argparse
import secrets
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ilc_opt import LinearPlant
from ilc_opt.experiment import Experiment
from ilc_opt.experiment.law_state import replayed
from ilc_opt.io.csv import read_signals, write_signals

__all__ = ["main", "measure"]

DT = 0.05
RIG = """
from ilc_opt import LinearModel


def model():
    A = [[0.9, 0.1, 0, 0], [-0.1, 0.8, 0, 0.05], [0, 0, 0.7, 0.2], [0, 0, -0.2, 0.85]]
    B = [[1.0, 0], [0.5, 0.2], [0, 1.0], [0.1, 0.3]]
    C = [[1.0, 0, 0.2, 0], [0, 0.3, 1.0, 0]]
    return LinearModel(A, B, C, None, 0.05, input_names=["u_a", "u_b"], output_names=["y_a", "y_b"])
"""
TOML = """dt = 0.05
reference = "reference.csv"

[model]
factory = "MODULE:model"

[law]
name = "constrained_norm_optimal"
Q = 100.0
R = 0.01
u_max = 0.8
"""


def _one_store(folder: Path, trials: int, samples: int, at: tuple[int, ...]) -> dict[str, list]:
    """Seconds of each step, and of the replay at the steps ``at``, in a new store."""
    module = f"step_timing_rig_{secrets.token_hex(4)}"  # one module name per store
    (folder / f"{module}.py").write_text(RIG)
    (folder / "experiment.toml").write_text(TOML.replace("MODULE", module))
    t = DT * np.arange(1, samples + 1)
    reference = np.vstack([np.sin(2 * np.pi * t / t[-1]), 0.5 * (t > 0.2 * t[-1])])
    write_signals(folder / "reference.csv", reference, ["y_a", "y_b"], dt=DT, first_index=1)
    exp = Experiment.create(folder / "EXP", folder / "experiment.toml")
    model = exp.config.build_model()
    plant, log = LinearPlant(model), folder / "measured.csv"
    steps, replays = [], []
    for k in range(1, trials + 1):
        u = read_signals(exp.next_input, exp.input_names, samples, dt=DT)
        write_signals(log, plant.run(u).y, ["y_a", "y_b"], dt=DT, first_index=1)
        if k in at:  # what a store without the kept state adds to this step
            start = time.perf_counter()
            replayed(exp, model, exp.reference())
            replays.append(time.perf_counter() - start)
        start = time.perf_counter()
        exp = Experiment(folder / "EXP")
        exp.step(log, trial=k)
        steps.append(time.perf_counter() - start)
    return {"steps": steps, "replays": replays}


def measure(trials: int = 30, samples: int = 100, repeats: int = 3) -> dict[str, float]:
    """The best-of-``repeats`` seconds of step 3 and step ``trials``, and of their replays.

    Parameters
    ----------
    trials : int
        Steps per store, at least 4.
    samples : int
        Samples per trial ``N``.
    repeats : int
        Stores made; each time is the smallest over them.
    """
    if trials < 4:
        raise SystemExit(f"--trials: expected at least 4, got {trials}")
    runs = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            runs.append(_one_store(Path(tmp), trials, samples, (3, trials)))
    best = lambda key, i: min(run[key][i] for run in runs)  # noqa: E731
    return {
        "step_3": best("steps", 2),
        "step_last": best("steps", trials - 1),
        "replay_3": best("replays", 0),
        "replay_last": best("replays", 1),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--samples", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    t = measure(args.trials, args.samples, args.repeats)
    K = args.trials
    print(
        f"ilc-opt step, constrained_norm_optimal, N = {args.samples}: step 3 {t['step_3']:.4f} s, "
        f"step {K} {t['step_last']:.4f} s, ratio {t['step_last'] / t['step_3']:.2f} "
        f"(the law's state kept in the store)"
    )
    print(
        f"replay of the recorded trials (a store without the kept state): step 3 "
        f"{t['replay_3']:.4f} s, step {K} {t['replay_last']:.4f} s, ratio "
        f"{t['replay_last'] / t['replay_3']:.2f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

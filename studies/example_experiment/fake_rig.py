"""A fake rig for the example experiment: run the next input on the simulated bench.

A real bench reads ``EXP/inputs/trial_NNNN.csv``, runs the trial and logs the
outputs; this script does the same with the nonlinear Hummingbird model of
``rig.py`` (PID, rotor limits), optionally with measurement noise::

    python fake_rig.py EXP /tmp/measured.csv            # one trial: writes the log
    python fake_rig.py EXP /tmp/measured.csv --steps 5  # five rounds of trial + `ilc-opt step`

It writes the log and nothing else: ``rig.py`` is imported without writing its
bytecode into this folder (which stays as checked out).

The log has a ``time`` column and the outputs ``phi, theta, psi`` at
``t = dt ... N·dt`` (relative degree 1), as a data logger would write it.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

import numpy as np

from ilc_opt.cli import main as ilc_opt
from ilc_opt.experiment import Experiment
from ilc_opt.io.csv import read_signals, write_signals

HERE = Path(__file__).resolve().parent


def _rig():
    """``rig.py`` next to this file (the module the experiment's TOML names), imported
    without writing ``__pycache__`` here."""
    if str(HERE) not in sys.path:
        sys.path.insert(0, str(HERE))
    sys.dont_write_bytecode = True  # this script's process only
    return importlib.import_module("rig")


def run_trial(experiment: Path, out: Path, noise: float = 0.0, seed: int | None = None) -> Path:
    """Run the experiment's next input on the simulated bench and log the outputs to ``out``."""
    exp = Experiment(experiment)
    kwargs = exp.config.kwargs
    bench = _rig().plant(**kwargs)
    u = read_signals(exp.next_input, exp.input_names, exp.samples, dt=exp.dt)
    y = bench.run(u).y
    if noise > 0:
        y = y + noise * np.random.default_rng(seed).standard_normal(y.shape)
    return write_signals(out, y, bench.output_names, dt=exp.dt, first_index=1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("experiment", type=Path, metavar="EXP")
    parser.add_argument("out", type=Path, metavar="MEASURED.csv")
    parser.add_argument("--steps", type=int, default=0, help="also run `ilc-opt step` this often")
    parser.add_argument("--noise", type=float, default=0.0, help="measurement noise std, rad")
    parser.add_argument("--seed", type=int, default=None, help="seed of the noise")
    args = parser.parse_args(argv)
    if args.steps <= 0:
        print(f"wrote {run_trial(args.experiment, args.out, args.noise, args.seed)}")
        return 0
    for i in range(args.steps):
        seed = None if args.seed is None else args.seed + i
        trial = Experiment(args.experiment).trials + 1  # the trial this log is of
        run_trial(args.experiment, args.out, args.noise, seed)
        code = ilc_opt(["step", str(args.experiment), str(args.out), "--trial", str(trial)])
        if code:
            return code
    return 0


if __name__ == "__main__":
    sys.exit(main())

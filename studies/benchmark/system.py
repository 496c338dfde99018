"""The benchmark's system: the Hummingbird closed loop at hover, at any trial length ``N``.

The paper's 10° step on roll and pitch at 1/8 of the trial (as in its 8 s
trial); the first trial (PID alone) on the nonlinear bench gives the data of
every timed update. The models are written to a file that each case's
process loads (:mod:`ilc_opt.studies.benchmark.cases`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["DT", "hinf_bound", "load_system", "paper_setup", "write_system"]

DT = 0.02


def paper_setup(N: int):
    """The paper study's choices at trial length ``N`` (the step at ``N dt / 8``)."""
    from ..hummingbird_setup import PaperSetup

    return PaperSetup(dt=DT, duration=N * DT, step_time=N * DT / 8)


def write_system(N: int, folder: Path) -> Path:
    """Models and the first trial (PID alone) of the nonlinear bench, for the children."""
    from ..hummingbird_setup import bench

    case = paper_setup(N)
    ref = case.references()["step"]
    plant = bench(case, ref)
    trial = plant.run(np.zeros((3, N)))
    data = {"N": N, "reference": ref, "e0": ref - trial.y, "y0": trial.y}
    data["s0"] = trial.signals["u_total"]
    for key, model in (("y", plant.linear_model()), ("u", plant.linear_model("u_total"))):
        for name in "ABCD":
            data[f"{key}_{name}"] = getattr(model, name)
    path = folder / f"system_{N}.npz"
    np.savez(path, **data)
    return path


def load_system(path: Path):
    """The data, the models of the outputs and of ``u_total``, and the rotor limits."""
    from ilc_opt import LinearModel
    from ilc_opt.models.hummingbird import rotor_speed_limits

    d = dict(np.load(path))
    model = LinearModel(*(d[f"y_{k}"] for k in "ABCD"), DT)
    mu = LinearModel(*(d[f"u_{k}"] for k in "ABCD"), DT)
    return d, model, mu, rotor_speed_limits(mu)


def hinf_bound(model, grid: int = 4096) -> float:
    """``max_ω σ̄(C (e^{jω} I − A)⁻¹ B + D)``: an upper bound on ``σ̄(G)`` for every ``N``."""
    z = np.exp(1j * np.linspace(0, np.pi, grid))
    n = model.n_states
    M = z[:, None, None] * np.eye(n) - model.A
    H = model.C @ np.linalg.solve(M, np.broadcast_to(model.B, (grid, *model.B.shape))) + model.D
    s = np.linalg.svd(H, compute_uv=False)[:, 0]
    k = int(np.argmax(s))  # refine around the grid maximum
    lo, hi = np.angle(z[max(k - 1, 0)]), np.angle(z[min(k + 1, grid - 1)])
    w = np.linspace(lo, hi, 257)
    M = np.exp(1j * w)[:, None, None] * np.eye(n) - model.A
    H = model.C @ np.linalg.solve(M, np.broadcast_to(model.B, (w.size, *model.B.shape))) + model.D
    return float(max(s.max(), np.linalg.svd(H, compute_uv=False)[:, 0].max()) * (1 + 1e-9))

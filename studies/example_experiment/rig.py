"""The model factory of the example experiment: the Hummingbird bench of the paper study.

``experiment.toml`` names :func:`closed_loop` as ``[model] factory = "rig:closed_loop"``;
``ilc-opt`` imports this file from the TOML's folder. The law trusts the attitude
loop (PID per axis, see :mod:`ilc_opt.studies.hummingbird_setup`) linearised at hover. The
fake rig (``fake_rig.py``) runs the *nonlinear* model under the same PID with
the rotor speeds clipped, so the law meets model error as on a real bench.
"""

from __future__ import annotations

import numpy as np

from ilc_opt import LinearModel, SimulatedPlant
from ilc_opt.studies.hummingbird_setup import PaperSetup, bench


def setup(dt: float = 0.02, duration: float = 8.0) -> PaperSetup:
    """The documented choices of the paper study with this sample time and trial length."""
    return PaperSetup(dt=dt, duration=duration)


def plant(dt: float = 0.02, duration: float = 8.0) -> SimulatedPlant:
    """The simulated bench: nonlinear Hummingbird, PID, rotor limits (Trajectory I)."""
    s = setup(dt, duration)
    return bench(s, s.references()["sine"])


def closed_loop(dt: float = 0.02, duration: float = 8.0) -> LinearModel:
    """The closed loop from the ILC feedforward torques to roll, pitch and yaw, at hover.

    Inputs ``tau_phi_ff, tau_theta_ff, tau_psi_ff`` (N·m), outputs ``phi, theta,
    psi`` (rad), relative degree 1.
    """
    return plant(dt, duration).linear_model()


def reference(dt: float = 0.02, duration: float = 8.0) -> np.ndarray:
    """Trajectory I of the paper study (10° at 0.25 Hz on roll and pitch), ``(3, N)``."""
    return setup(dt, duration).references()["sine"]

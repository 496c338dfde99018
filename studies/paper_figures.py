"""Figures of the paper study: tracking per trial (Fig. 7), convergence with the
PID line (Fig. 8), and inputs and rotor speeds against their limits."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ilc_opt.models.hummingbird import HummingbirdParams

if TYPE_CHECKING:  # pragma: no cover
    from .paper import StudyResult


def write_figures(result: StudyResult, out: Path) -> list[Path]:
    """Write the PNG figures of every trajectory; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for traj, laws in result.laws.items():
        pid_norms = result.pid[traj].channel_error_norms[0]
        for law, hist in laws.items():
            trials = [k for k in (1, 3, 6, 16) if k <= hist.trials]
            axes = hist.plot_tracking(trials=trials)
            axes[0].figure.suptitle(f"{traj}: {law} ILC, tracking per trial")
            written.append(_save(plt, axes[0].figure, out / f"tracking_{traj}_{law}.png"))

        fig, axes = plt.subplots(1, 3, figsize=(11, 3.4), layout="constrained", sharey=True)
        for i, ax in enumerate(axes):
            for law, hist in laws.items():
                k = np.arange(1, hist.trials + 1)
                ax.semilogy(k, hist.channel_error_norms[:, i], "o-", ms=3, label=law)
            ax.axhline(pid_norms[i], ls="--", color="k", lw=1, label="PID")
            ax.set_title(hist.output_names[i])
            ax.set_xlabel("trial")
            ax.grid(True, which="both", alpha=0.3)
        axes[0].set_ylabel("‖e‖₂ (rad)")
        axes[0].legend()
        fig.suptitle(f"{traj}: convergence of the error norm")
        written.append(_save(plt, fig, out / f"convergence_{traj}.png"))
        written.append(_save(plt, _inputs_figure(plt, traj, laws), out / f"inputs_{traj}.png"))
    return written


def _inputs_figure(plt, traj: str, laws: dict):
    params = HummingbirdParams()
    fig, axes = plt.subplots(2, len(laws), figsize=(11, 5.5), layout="constrained", sharex=True)
    for col, (law, hist) in enumerate(laws.items()):
        t = hist.time() - hist.dt
        ax = axes[0, col]
        for i, name in enumerate(hist.input_names):
            ax.plot(t, hist.signals["u_total"][-1, i], lw=1, color=f"C{i}", label=f"{name} total")
            ax.plot(t, hist.inputs[-1, i], lw=1, ls=":", color=f"C{i}", label=f"{name} ILC")
        ax.set_title(f"{law}, trial {hist.trials}: torques (N·m)")
        ax.legend(fontsize="x-small", ncol=2)
        ax = axes[1, col]
        for i in range(4):
            ax.plot(t, hist.signals["rotor_speeds"][-1, i], lw=1, label=f"Ω{i + 1}")
        for limit in (params.omega_min, params.omega_max):
            ax.axhline(limit, color="r", ls="--", lw=1)
        ax.set_title("rotor speeds (rad/s) and limits")
        ax.set_xlabel("time (s)")
        ax.legend(fontsize="x-small", ncol=4)
    fig.suptitle(f"{traj}: inputs of the last trial")
    return fig


def _save(plt, fig, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

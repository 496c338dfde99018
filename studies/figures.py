"""Figures of the bench studies: tracking per trial (like the paper's Fig. 7),
convergence with the PID line (Fig. 8), inputs and rotor speeds against their
limits, and the figures of ``relinearize`` and ``robustness``.

Every figure draws a law in its one style (:func:`ilc_opt.loop.plots.law_style`:
one colour, marker and label per law), labels every axis with its unit, puts
its legend beside the axes, and draws open markers so that curves that
coincide both show.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ilc_opt.loop.plots import law_style, line_keywords, outside_legend, pyplot, save_figure
from ilc_opt.models.hummingbird import HummingbirdParams

if TYPE_CHECKING:  # pragma: no cover
    from .hummingbird_setup import StudyResult

#: Readable names of the bench's outputs and inputs.
CHANNEL_NAMES = {"phi": "roll φ", "theta": "pitch θ", "psi": "yaw ψ"}
#: Axis labels of the outputs, with their unit.
CHANNEL_LABELS = {k: f"{v} (rad)" for k, v in CHANNEL_NAMES.items()}
#: Labels of the torque channels (ILC feedforward ``tau_*_ff``; totals ``tau_*``).
TORQUE_NAMES = {"phi": "τφ", "theta": "τθ", "psi": "τψ"}


def write_figures(result: StudyResult, out: Path) -> list[Path]:
    """Tracking per law, convergence and inputs per trajectory; returns the paths."""
    plt = pyplot(files_only=True)
    written = []
    for traj, laws in result.laws.items():
        for law, hist in laws.items():
            trials = [k for k in (1, 3, 6, 16) if k <= hist.trials]
            axes = hist.plot_tracking(trials=trials, labels=CHANNEL_LABELS)
            axes[0].figure.suptitle(
                f"{traj}: {law_style(law)['label']}, outputs per trial against the reference"
            )
            written.append(save_figure(axes[0].figure, out / f"tracking_{traj}_{law}.png"))
            fig = _inputs_figure(plt, traj, law, hist)
            written.append(save_figure(fig, out / f"inputs_{traj}_{law}.png"))
        written.append(write_convergence(result, traj, out / f"convergence_{traj}.png"))
    return written


def write_convergence(result: StudyResult, traj: str, path: Path) -> Path:
    """Error norm per channel against trial for every law, PID as a dashed line.

    A law that diverged (:func:`~ilc_opt.studies.report.diverged_at`) says so
    in its legend entry and is marked by a cross at the trial it diverged.
    """
    from matplotlib.ticker import MaxNLocator

    from .report import diverged_at

    plt = pyplot(files_only=True)
    laws = result.laws[traj]
    pid_norms = result.pid[traj].channel_error_norms[0]
    names = result.pid[traj].output_names
    fig, axes = plt.subplots(1, len(names), figsize=(11, 4.4), layout="constrained", sharey=True)
    for i, ax in enumerate(axes):
        for law, hist in laws.items():
            k = np.arange(1, hist.trials + 1)
            at = diverged_at(hist)
            label = law_style(law)["label"] + ("" if at is None else f" (diverged at trial {at})")
            norms = hist.channel_error_norms[:, i]
            ax.semilogy(k, norms, **line_keywords(law, label=label if i == 0 else "_"))
            if at is not None:
                ax.plot(at, norms[at - 1], "x", color="k", ms=9, mew=2, label="_")
        ax.axhline(pid_norms[i], **line_keywords("pid", label="PID alone" if i == 0 else "_"))
        ax.set_title(CHANNEL_NAMES.get(names[i], names[i]))
        ax.set_xlabel("trial")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("‖e‖₂ (rad)")
    outside_legend(fig)
    fig.suptitle(f"{traj}: error norm per trial (×: where a law diverged)")
    return save_figure(fig, path)


def _inputs_figure(plt, traj: str, law: str, hist):
    from matplotlib.lines import Line2D

    from .report import commanded_rotor_speeds

    params = HummingbirdParams()
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.8), layout="constrained", sharex=True)
    t = hist.time - hist.dt
    ax = axes[0]
    for i, channel in enumerate(hist.output_names):
        name = TORQUE_NAMES.get(channel, hist.input_names[i])
        ax.plot(t, hist.signals["u_total"][-1, i], lw=1, color=f"C{i}", label=f"{name} total")
        ax.plot(t, hist.inputs[-1, i], lw=1, ls=":", color=f"C{i}", label=f"{name} ILC")
    ax.set_ylabel("torque (N·m)")
    ax.set_title("torques: total (solid), ILC feedforward (dotted)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="x-small", ncol=3, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax = axes[1]
    commanded = commanded_rotor_speeds(hist)[-1]
    for i in range(4):
        ax.plot(t, commanded[i], lw=1, color=f"C{i}", label=f"Ω{i + 1}")
        ax.plot(t, hist.signals["rotor_speeds"][-1, i], lw=1, ls=":", color=f"C{i}")
    for limit in (params.omega_min, params.omega_max):
        ax.axhline(limit, color="r", ls="--", lw=1)
    handles, _ = ax.get_legend_handles_labels()
    handles += [
        Line2D([], [], color="grey", lw=1, label="commanded (solid)"),
        Line2D([], [], color="grey", lw=1, ls=":", label="applied (dotted)"),
        Line2D([], [], color="r", lw=1, ls="--", label="limits (red dashed)"),
    ]
    ax.set_ylabel("rotor speed (rad/s)")
    ax.set_title("rotor speeds: commanded (solid), applied (dotted), limits (red dashed)")
    ax.set_xlabel("time (s)")
    ax.grid(True, alpha=0.3)
    ax.legend(handles=handles, fontsize="x-small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.suptitle(f"{traj}: {law_style(law)['label']}, inputs of trial {hist.trials}")
    return fig


def write_norms_figure(
    panels: dict[str, dict[str, list[float]]],
    path: Path,
    *,
    title: str,
    pid: dict[str, float] | None = None,
    ylabel: str = "‖e‖₂ over all channels (rad)",
) -> Path:
    """Error norm per trial, one panel per case (an amplitude, a scenario), one curve per law.

    Parameters
    ----------
    panels : dict of str to dict of str to list of float
        ``panels[case][law]`` the error norms per trial; a law's name may carry
        a variant suffix (``_relinearized``, ``_q``, ``_guard``, ``_q_guard``),
        drawn in the law's colour with the variant's line style.
    path : Path
        The PNG file.
    title : str
        The figure's title.
    pid : dict of str to float, optional
        Per case, the PID alone's error, drawn dashed.
    ylabel : str
        The y-axis label, with its unit.
    """
    from matplotlib.ticker import MaxNLocator

    plt = pyplot(files_only=True)
    cols = min(len(panels), 4)
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(
        rows,
        cols,
        figsize=(max(3.6 * cols, 6.5), 3.0 * rows + 1.0),
        layout="constrained",
        squeeze=False,
    )
    seen: set[str] = set()
    for ax, (case, runs) in zip(axes.flat, panels.items(), strict=False):
        for law, norms in runs.items():
            k = np.arange(1, len(norms) + 1)
            label = "_" if law in seen else law_style(law)["label"]
            seen.add(law)
            ax.semilogy(k, norms, **line_keywords(law, label=label))
        if pid is not None and case in pid:
            label = "_" if "pid" in seen else "PID alone"
            seen.add("pid")
            ax.axhline(pid[case], **line_keywords("pid", label=label))
        ax.set_title(case, fontsize="small")
        ax.set_xlabel("trial")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(True, which="both", alpha=0.3)
    for ax in axes.flat[len(panels) :]:
        ax.set_visible(False)
    for ax in axes[:, 0]:
        ax.set_ylabel(ylabel)
    outside_legend(fig)
    fig.suptitle(title)
    return save_figure(fig, path)

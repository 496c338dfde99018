"""``ilc-opt custom-cost``: the smooth-feedforward cost against norm-optimal ILC.

The cost and its law are in :mod:`ilc_opt.studies.smooth_cost`.

:func:`run` runs both laws, same ``Q = diag(w)`` and ``R = ρ I``, for a few
trials on the sinusoid; ``ilc-opt custom-cost`` prints the per-channel error
norms per trial and the roughness ``‖Δ_t u‖`` of the last trial's torque, and
writes ``results.json`` and figures. Expect the trade-off the cost asks for.
Most of norm-optimal's roughness sits in the first samples of the trial: the
sinusoid starts with a slope the loop, at rest, cannot follow, and
norm-optimal ILC buys those samples with a sharp torque kick. The custom cost
spreads the kick out: its torque is several times smoother, its error the
same after the first half second, and a little larger (a few millirad) over
the first samples.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ilc_opt import History, make_law, run_trials
from ilc_opt.cli import Command
from ilc_opt.loop.plots import pyplot, save_figure

from .hummingbird_setup import PaperSetup, bench
from .report import roughness, write_results
from .smooth_cost import SmoothWeights, smooth_cost

__all__ = ["COMMAND", "results_dict", "run", "table", "write_outputs"]


def run(
    trials: int = 8,
    weights: SmoothWeights | None = None,
    setup: PaperSetup | None = None,
) -> dict[str, History]:
    """Run the custom-cost law and norm-optimal ILC (same ``Q``, ``R``) on the sinusoid.

    Parameters
    ----------
    trials : int
        Trials per law.
    weights : SmoothWeights, optional
        The cost's weights; the defaults of :class:`SmoothWeights`.
    setup : PaperSetup, optional
        The bench; the paper study's defaults.

    Returns
    -------
    dict of str to History
        ``{"custom": ..., "norm_optimal": ...}``, keyed by the laws' ``name``.
    """
    weights = SmoothWeights() if weights is None else weights
    setup = PaperSetup() if setup is None else setup
    reference = setup.references()["sine"]
    plant = bench(setup, reference)
    model = plant.linear_model()
    laws = (
        make_law("custom", model, cost=smooth_cost(weights)),
        make_law("norm_optimal", model, Q=np.diag(weights.channels), R=weights.rho),
    )
    return {law.name: run_trials(plant, law, reference, trials) for law in laws}


def table(histories: dict[str, History]) -> str:
    """Per-channel error 2-norms per trial and the last trial's ``‖Δ_t u‖``, as text.

    Parameters
    ----------
    histories : dict of str to History
        What :func:`run` returns.
    """
    names = next(iter(histories.values())).output_names
    lines = [
        "‖e‖₂ per channel (rad)",
        f"  {'law':<14}{'trial':>6}" + "".join(f"{n:>10}" for n in names),
    ]
    for law, hist in histories.items():
        for k, row in enumerate(hist.channel_error_norms, start=1):
            label = law if k == 1 else ""
            lines.append(f"  {label:<14}{k:>6}" + "".join(f"{v:>10.4f}" for v in row))
    lines.append("")
    lines.append("roughness ‖Δ_t u‖ of the last trial's ILC torque (N·m)")
    for law, hist in histories.items():
        lines.append(f"  {law:<14}{roughness(hist.inputs[-1]):>10.4g}")
    return "\n".join(lines)


def results_dict(histories: dict[str, History], weights: SmoothWeights | None = None) -> dict:
    """The JSON document written to ``results.json``.

    Parameters
    ----------
    histories : dict of str to History
        What :func:`run` returns.
    weights : SmoothWeights, optional
        The weights used, recorded with the results.
    """
    weights = SmoothWeights() if weights is None else weights
    first = next(iter(histories.values()))
    doc: dict = {"dt": first.dt, "N": first.inputs.shape[2], "weights": asdict(weights)}
    doc["laws"] = {
        law: {
            "error_norms": {
                n: hist.channel_error_norms[:, i].tolist() for i, n in enumerate(hist.output_names)
            },
            "total_error_norms": hist.error_norms.tolist(),
            "roughness": [roughness(u) for u in hist.inputs],
            "update_times": [None if np.isnan(t) else float(t) for t in hist.update_times],
        }
        for law, hist in histories.items()
    }
    return doc


def write_outputs(
    histories: dict[str, History], out: Path, weights: SmoothWeights | None = None, args=None
) -> list[Path]:
    """Write ``results.json``, ``convergence.png`` and ``inputs.png`` under ``out``.

    Parameters
    ----------
    histories : dict of str to History
        What :func:`run` returns.
    out : Path
        The output folder (created if missing).
    weights : SmoothWeights, optional
        The weights used, recorded in ``results.json``.
    args : argparse.Namespace, optional
        The command's options, for the provenance in ``results.json``.

    Returns
    -------
    list of Path
        The files written.
    """
    from matplotlib.ticker import MaxNLocator

    plt = pyplot(files_only=True)

    out = Path(out)
    written = [write_results(out, results_dict(histories, weights), args=args)]

    first = next(iter(histories.values()))
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.4), layout="constrained", sharey=True)
    for i, ax in enumerate(axes):
        for law, hist in histories.items():
            k = np.arange(1, hist.trials + 1)
            ax.semilogy(k, hist.channel_error_norms[:, i], "o-", ms=3, label=law)
        ax.set_title(first.output_names[i])
        ax.set_xlabel("trial")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("‖e‖₂ (rad)")
    axes[0].legend()
    fig.suptitle("sine: error norm per trial, custom cost against norm-optimal ILC")
    written.append(save_figure(fig, out / "convergence.png"))

    fig, axes = plt.subplots(2, 3, figsize=(11, 5.8), layout="constrained")
    t = first.time - first.dt  # input u(i) acts from t = i dt
    start = t <= 0.5
    for i in range(3):
        for law, hist in histories.items():
            axes[0, i].plot(t, hist.inputs[-1, i], lw=1, label=law)
            axes[1, i].plot(t[start], hist.inputs[-1, i, start], ".-", ms=3, lw=1, label=law)
        axes[0, i].set_title(first.input_names[i])
        axes[1, i].set_title(f"{first.input_names[i]}, first 0.5 s")
        axes[1, i].set_xlabel("time (s)")
    for row in axes:
        row[0].set_ylabel("ILC torque (N·m)")
    axes[0, 0].legend()
    fig.suptitle(f"ILC torque of trial {first.trials}")
    written.append(save_figure(fig, out / "inputs.png"))
    return written


def _add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("out/custom_cost"), help="output folder")
    parser.add_argument("--trials", type=int, default=8, help="trials per law (default 8)")


def _run(args: argparse.Namespace) -> int:
    weights = SmoothWeights()
    histories = run(trials=args.trials, weights=weights)
    print(table(histories))
    for path in write_outputs(histories, args.out, weights, args):
        print(f"wrote {path}")
    return 0


COMMAND = Command(
    help="a custom ILC cost (smooth feedforward) against norm-optimal ILC on the Hummingbird",
    add_arguments=_add_arguments,
    run=_run,
)

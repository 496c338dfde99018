"""Matplotlib figures of a :class:`~ilc_opt.History` (matplotlib is imported here only)."""

from __future__ import annotations

import os
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ilc_opt.errors import DimensionError

if TYPE_CHECKING:  # pragma: no cover
    from ilc_opt.loop.history import History

__all__ = [
    "LAW_STYLES",
    "VARIANT_STYLES",
    "law_style",
    "line_keywords",
    "outside_legend",
    "plot_convergence",
    "plot_tracking",
    "pyplot",
    "save_figure",
]


def pyplot(files_only: bool = False) -> Any:
    """``matplotlib.pyplot``, imported on first use.

    Without a display (and outside a notebook) the Agg backend is selected,
    so figures can always be drawn and saved.

    Parameters
    ----------
    files_only : bool
        Select Agg in any case: the figures are only written to files.
    """
    import matplotlib

    if files_only:
        matplotlib.use("Agg")
    elif matplotlib.get_backend().lower() not in (
        "agg",
        "module://matplotlib_inline.backend_inline",
    ):
        if not os.environ.get("DISPLAY"):
            matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, path: str | os.PathLike, dpi: int = 110) -> Path:
    """Write ``fig`` to ``path`` atomically and close it (the format from the suffix).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    path : str or os.PathLike
        The file, replaced if it exists; its folder is created if missing.
    dpi : int
        Resolution.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    import io

    from ilc_opt.io.atomic import write_atomic

    path = Path(path)
    buffer = io.BytesIO()
    try:
        fig.savefig(buffer, format=path.suffix.lstrip(".") or "png", dpi=dpi)
    finally:
        pyplot().close(fig)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_atomic(path, buffer.getvalue())


#: One colour, marker and label per law, in every figure of the studies and of
#: ``History.plot_*`` (keys: the laws' ``name``). Markers are drawn open, so
#: curves that coincide still show each law's marker.
LAW_STYLES: dict[str, dict[str, Any]] = {
    "pid": {"color": "black", "marker": "", "ls": "--", "label": "PID alone"},
    "gradient": {"color": "#1f77b4", "marker": "o", "label": "gradient"},
    "optimal_gain": {"color": "#ff7f0e", "marker": "s", "label": "optimal gain"},
    "p_type": {"color": "#7f7f7f", "marker": "<", "label": "P-type"},
    "norm_optimal": {"color": "#2ca02c", "marker": "^", "label": "norm-optimal"},
    "constrained_norm_optimal": {
        "color": "#d62728",
        "marker": "v",
        "label": "norm-optimal, rotor limits",
    },
    "projected_gradient": {"color": "#9467bd", "marker": "D", "label": "projected gradient"},
    "custom": {"color": "#8c564b", "marker": "P", "label": "custom cost"},
    "relinearized": {"color": "#e377c2", "marker": "*", "label": "relinearised"},
}
#: The variants of a law, by the suffix of its name; each keeps the law's colour and marker
#: and has its own line style and label.
VARIANT_STYLES: dict[str, tuple[Any, str, float]] = {  # line style, label, marker size
    "_relinearized": (":", "relinearised", 7.0),
    "_q_guard": ((0, (4, 1.5, 1, 1.5, 1, 1.5)), "Q filter + guard", 10.0),
    "_q": ("--", "Q filter", 6.5),
    "_guard": ("-.", "guard", 8.0),
    "_plain": ("-", "", 5.0),
}
_FALLBACK = ("#17becf", "#bcbd22", "#aec7e8", "#ffbb78", "#98df8a", "#c5b0d5")


def law_style(name: str) -> dict[str, Any]:
    """Matplotlib keywords (``color``, ``marker``, ``ls``, ``label``) of the law ``name``.

    A name in :data:`LAW_STYLES` gets its entry; ``<law><suffix>`` with a
    suffix of :data:`VARIANT_STYLES` the law's colour and marker with the
    variant's line style and marker size (so variants that coincide show as
    nested markers); any other name a fixed colour of its own.
    """
    name = str(name)
    if name in LAW_STYLES:
        return {"ls": "-", **LAW_STYLES[name]}
    for suffix, (ls, what, size) in VARIANT_STYLES.items():
        base = name[: -len(suffix)]
        if name.endswith(suffix) and base in LAW_STYLES:
            style = law_style(base)
            label = style["label"] + (f", {what}" if what else "")
            return {**style, "ls": ls, "label": label, "ms": size}
    color = _FALLBACK[zlib.crc32(name.encode()) % len(_FALLBACK)]
    return {"color": color, "marker": ".", "ls": "-", "label": name}


def line_keywords(name: str, *, label: str | None = None, **extra: Any) -> dict[str, Any]:
    """Keywords for ``ax.plot`` of the law ``name``: its style, open markers, ``extra`` on top."""
    kw = {"lw": 1.2, "ms": 5, "mfc": "none", **law_style(name), **extra}
    if label is not None:
        kw["label"] = label
    return kw


def outside_legend(fig: Any, **kw: Any) -> Any:
    """The figure's legend below its axes, in up to four columns (never over a curve or the
    title), replacing an earlier one (a plot added to the same figure updates it)."""
    for old in list(fig.legends):
        old.remove()
    entries: dict[str, Any] = {}  # one entry per label, whichever panel drew it first
    for ax in fig.axes:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            if not label.startswith("_"):
                entries.setdefault(label, handle)
    # A column takes about 0.075 in per character of its longest label plus the line sample.
    width = fig.get_size_inches()[0]
    fits = int(width // (0.075 * max(map(len, entries), default=1) + 0.8))
    options = {
        "loc": "outside lower center",
        "fontsize": "small",
        "ncol": max(min(len(entries), 4, fits), 1),
    }
    return fig.legend(list(entries.values()), list(entries), **{**options, **kw})


def _channel_indices(history: History, channels: Any) -> list[int]:
    names = list(history.output_names)
    if channels is None:
        return list(range(len(names)))
    out = []
    for c in channels:
        if isinstance(c, str):
            if c not in names:
                raise DimensionError(f"channels: expected one of {names}, got {c!r}")
            out.append(names.index(c))
        elif 0 <= int(c) < len(names):
            out.append(int(c))
        else:
            raise DimensionError(f"channels: expected indices below {len(names)}, got {c!r}")
    return out


def _label(name: str, labels: Mapping[str, str] | None) -> str:
    return name if labels is None else labels.get(name, name)


def plot_convergence(
    history: History,
    *,
    baseline: Any = None,
    channels: bool = False,
    ax: Any = None,
    labels: Mapping[str, str] | None = None,
    unit: str | None = None,
):
    """Error norm per trial on a log axis, in the law's style, with an optional dashed baseline
    (``unit``: the outputs' unit, on the y axis)."""
    plt = pyplot()
    if ax is None:
        _, ax = plt.subplots(figsize=(6.5, 3.5), layout="constrained")
    k = np.arange(1, history.trials + 1)
    law = history.law or "ILC"
    if channels:
        norms = history.channel_error_norms
        base = None if baseline is None else np.broadcast_to(baseline, (norms.shape[1],))
        for i, name in enumerate(history.output_names):
            (line,) = ax.semilogy(  # shrinking markers and dashes: coinciding channels show
                k,
                norms[:, i],
                marker="os^vDP"[i % 6],
                mfc="none",
                ms=8 - 2 * (i % 3),
                ls=("-", "--", ":")[i % 3],
                label=_label(name, labels),
            )
            if base is not None:
                ax.axhline(base[i], ls="--", color=line.get_color(), lw=1)
        if base is not None:
            ax.plot([], [], ls="--", color="k", lw=1, label="baseline (dashed, per channel)")
    else:
        ax.semilogy(k, history.error_norms, **line_keywords(law))
        if baseline is not None:
            ax.axhline(
                float(np.sum(np.square(baseline)) ** 0.5), **line_keywords("pid", label="baseline")
            )
    ax.set_xlabel("trial")
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel(f"‖e‖₂ ({unit or 'output units'})")
    ax.grid(True, which="both", alpha=0.3)
    outside_legend(ax.figure)
    return ax


def plot_tracking(
    history: History,
    *,
    trials: Sequence[int] | None = None,
    channels: Any = None,
    axes: Any = None,
    labels: Mapping[str, str] | None = None,
):
    """Outputs of some trials against the reference, one panel per channel.

    ``labels`` maps an output name to its axis label (with its unit, e.g.
    ``{"phi": "roll φ (rad)"}``). Each trial has its own marker, set at
    staggered samples, so trials whose outputs coincide both show.
    """
    plt = pyplot()
    idx = _channel_indices(history, channels)
    if trials is None:
        trials = sorted({1, (history.trials + 1) // 2, history.trials})
    for t in trials:
        if not 1 <= int(t) <= history.trials:
            raise DimensionError(f"trials: expected numbers in 1..{history.trials}, got {t}")
    if axes is None:
        _, axes = plt.subplots(
            len(idx),
            1,
            sharex=True,
            squeeze=False,
            figsize=(7, 1.8 + 1.6 * len(idx)),
            layout="constrained",
        )
        axes = axes[:, 0]
    N = history.outputs.shape[2]
    every = max(N // 12, 1)
    color = law_style(history.law or "ILC")["color"]
    shades = np.linspace(0.35, 1.0, len(trials))
    for ax, i in zip(axes, idx, strict=True):
        t_axis = history.sample_times(channel=i)
        ax.plot(t_axis, history.reference[i], "k--", lw=1, label="reference (dashed)")
        for j, trial in enumerate(trials):
            ax.plot(
                t_axis,
                history.outputs[int(trial) - 1, i],
                lw=1,
                color=color,
                alpha=float(shades[j]),
                marker="os^vDPX*"[j % 8],
                mfc="none",
                ms=4,
                markevery=(j * every // max(len(trials), 1), every),
                label=f"trial {trial}",
            )
        ax.set_ylabel(_label(history.output_names[i], labels))
        ax.grid(True, alpha=0.3)
    outside_legend(axes[0].figure)
    axes[-1].set_xlabel("time (s)" if history.dt is not None else "sample")
    return axes

"""Progress bars for long work (trials, studies, sweeps): a notebook widget, or text on a tty.

One policy for every long command and for ``run_trials(progress=True)``
(:func:`bar_kind`), the choice ``tqdm.auto`` makes, made for each bar:

- in a Jupyter kernel (notebook, JupyterLab, VS Code), a ``tqdm.notebook``
  widget, or a text bar in the cell's output when ``ipywidgets`` is not
  installed (the kernel's ``stderr`` is no terminal, yet someone watches it);
- elsewhere, a text bar on ``stderr`` when it is a terminal;
- nothing otherwise, so a log file or a pipe never receives ``\\r``-redrawn lines.

``ilc-opt`` commands turn bars off with ``--quiet`` (``ilc_opt.cli.add_quiet``).
"""

from __future__ import annotations

import importlib.util
import os
import sys
from typing import Any, Literal, TextIO

__all__ = ["bar_kind", "in_notebook", "progress_bar", "shows_progress"]


def in_notebook() -> bool:
    """Whether this process is a Jupyter kernel with a front end that draws widgets.

    ``tqdm.autonotebook``'s test: ``ipykernel``'s shell is loaded and the
    front end is not a Qt console or Spyder. Nothing is imported to find out.

    Returns
    -------
    bool
    """
    if "ipykernel.zmqshell" not in sys.modules:
        return False
    if any(key == "QT_API" or key.startswith("SPYDER") for key in os.environ):
        return False
    ipython = sys.modules.get("IPython")
    shell = ipython.get_ipython() if ipython is not None else None
    name = type(shell).__name__.lower()
    return shell is not None and "qt" not in name and "spyder" not in name


def _isatty(stream: Any) -> bool:
    isatty = getattr(stream, "isatty", None)
    try:
        return callable(isatty) and bool(isatty())
    except (OSError, ValueError):  # a closed stream
        return False


def bar_kind(enabled: bool, file: TextIO | None = None) -> Literal["widget", "text"] | None:
    """What a bar asked for with ``enabled`` is drawn as, on ``file`` (default ``sys.stderr``).

    Parameters
    ----------
    enabled : bool
        The caller's wish (``progress=True``, or a command without ``--quiet``).
    file : text stream, optional
        Where a text bar would go.

    Returns
    -------
    {"widget", "text"} or None
        ``"widget"`` in a Jupyter kernel (:func:`in_notebook`) with ``ipywidgets``
        installed; ``"text"`` in one without, or when ``file`` is a terminal;
        ``None`` (nothing drawn) when not ``enabled`` or neither holds.
    """
    if not enabled:
        return None
    if in_notebook():
        return "widget" if importlib.util.find_spec("ipywidgets") is not None else "text"
    return "text" if _isatty(sys.stderr if file is None else file) else None


def shows_progress(enabled: bool, file: TextIO | None = None) -> bool:
    """Whether a bar asked for with ``enabled`` is drawn at all (:func:`bar_kind` is not None).

    Parameters
    ----------
    enabled : bool
        The caller's wish.
    file : text stream, optional
        Where a text bar would go (default ``sys.stderr``).

    Returns
    -------
    bool
    """
    return bar_kind(enabled, file) is not None


def progress_bar(
    total: int | None, desc: str, enabled: bool = True, *, file: TextIO | None = None, **kw: Any
) -> Any:
    """A ``tqdm`` bar of ``total`` steps, drawn as :func:`bar_kind` says (or not at all).

    A bar that is not drawn accepts ``update``, ``set_postfix_str`` and
    ``close`` and writes nothing.

    Parameters
    ----------
    total : int or None
        Number of steps (``None``: unknown).
    desc : str
        The label before the bar.
    enabled : bool
        Draw it at all (see :func:`bar_kind`).
    file : text stream, optional
        Where a text bar goes; default ``sys.stderr``.
    **kw
        Further ``tqdm`` options (e.g. ``unit="trial"``, ``leave=False``).

    Returns
    -------
    tqdm.tqdm
        A ``tqdm.notebook.tqdm`` widget or a ``tqdm.std.tqdm``; use as a
        context manager or call ``close()``.
    """
    stream = sys.stderr if file is None else file
    kind = bar_kind(enabled, stream)
    if kind == "widget":
        from tqdm.notebook import tqdm as widget

        return widget(total=total, desc=desc, **kw)
    from tqdm.std import tqdm

    return tqdm(total=total, desc=desc, file=stream, disable=kind is None, dynamic_ncols=True, **kw)

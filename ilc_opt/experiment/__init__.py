"""ILC on a real rig, one trial per process: ``ilc-opt init``, ``step``, ``status``, ``export``.

- :mod:`~ilc_opt.experiment.experiment`: :class:`Experiment`, a store opened,
  read and stepped;
- :mod:`~ilc_opt.experiment.config`: the experiment's TOML file;
- :mod:`~ilc_opt.experiment.setup`: what ``init`` checks and records;
- :mod:`~ilc_opt.experiment.store`: the store's layout, lock and commits;
- :mod:`~ilc_opt.experiment.cli`: the commands.

:class:`Experiment` and :class:`StepResult` are imported on first use (PEP
562), so that ``ilc-opt step`` takes the store's lock (:mod:`.cli`) before
NumPy, SciPy or CasADi is loaded.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["Experiment", "StepResult"]


def __getattr__(name: str) -> Any:
    """Import :class:`Experiment` or :class:`StepResult` on first use."""
    if name in __all__:
        value = getattr(importlib.import_module(".experiment", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})

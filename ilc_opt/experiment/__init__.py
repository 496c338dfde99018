"""ILC on a real rig, trial by trial: ``ilc-opt init``, ``step``, ``status`` and ``export``.

:meth:`Experiment.create` checks an experiment's TOML file
(:mod:`ilc_opt.experiment.config`) and makes its store (:mod:`ilc_opt.experiment.store`: layout
and crash safety) with the first input. :meth:`Experiment.step` validates
the log of the latest trial, computes the next input with the law, and
commits both; a bad log changes nothing, a failing law leaves the store at
the last good trial with the error recorded.

**What a step accepts.** The log must be a regular file no larger than its
``N`` rows of the outputs can take (:func:`~ilc_opt.io.csv.max_csv_bytes`),
in the CSV layout, with every value within its channel's limit (the
``[limits]`` table, by default ``1e6`` times the reference's largest
magnitude) and a finite error norm; anything else is refused with the store
unchanged. With ``trial=N`` (``ilc-opt step ... --trial N``) the step is
refused unless the store waits for trial ``N``, so a log can never be filed
under another trial than the one it was measured in.

**The law across steps.** Each ``step`` is normally a fresh process, so the
model and the law are rebuilt from the configuration every time, importing
the user's modules from their folder again. The model is checked against
``model_check.csv`` (its response to a seeded test input at init), and the
modules against their digests at init (:mod:`ilc_opt.experiment.setup`), so
an edited factory or cost cannot silently change a running experiment.
The laws hold no state between trials except caches and solver warm starts;
a warm-started law (``warm_started`` of :class:`~ilc_opt.Law`) is kept in the
store after each update and loaded by the next step, or, where it cannot be
kept (an older store, a law that does not pickle), rebuilt and passed the
recorded trials again (:mod:`ilc_opt.experiment.law_state`), so the law
computes what one kept alive by :func:`~ilc_opt.run_trials` would. Between
two trials a step follows :func:`~ilc_opt.loop.step.trial_step`, as
:func:`~ilc_opt.run_trials` does. What ``init`` checks is in
:mod:`ilc_opt.experiment.setup`.

**The divergence guard.** With a ``[guard]`` table in the TOML file, each
step applies :class:`~ilc_opt.DivergenceGuard` as ``run_trials(...,
guard=...)`` does: a trial whose ``‖e‖`` exceeds ``factor`` times the best
recorded one counts as divergent. With ``action = "fallback"`` the next input
is computed from the best trial, ``u = u_best + s (L(u_best) − u_best)``, the
step scale ``s`` (kept in ``state.json``) multiplied by ``shrink`` first.
With ``action = "stop"`` the trial is recorded but no next input is written:
the experiment has ended (as the run of ``run_trials`` does), and later steps
are refused; to go on, init a new experiment with ``u0`` set to the best
trial's input. Both are recorded in ``state.json`` (``guard.events``,
``stopped``).

**Modules.** :mod:`~ilc_opt.experiment.experiment` (:class:`Experiment`),
:mod:`~ilc_opt.experiment.step` (one step), :mod:`~ilc_opt.experiment.law_state`
(the warm-started law kept between steps), :mod:`~ilc_opt.experiment.config`
(the TOML file), :mod:`~ilc_opt.experiment.setup` (what ``init`` checks and
records), :mod:`~ilc_opt.experiment.store` (the store's layout and commits),
:mod:`~ilc_opt.experiment.layout` (its file names and the state's rules),
:mod:`~ilc_opt.experiment.journal` (recorded files never overwritten),
:mod:`~ilc_opt.experiment.lock` (one step at a time),
:mod:`~ilc_opt.experiment.schema` (the JSON records' checks) and
:mod:`~ilc_opt.experiment.cli` (the commands). :class:`Experiment` and
:class:`StepResult` are imported on first use (PEP 562), so that ``ilc-opt
step`` takes the store's lock before NumPy, SciPy or CasADi is loaded.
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

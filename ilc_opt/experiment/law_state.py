"""A warm-started law kept between the steps of an experiment.

A warm-started law (``warm_started`` of :class:`~ilc_opt.Law`: its solver
starts from the last solution, or it keeps what it measured) computes the
iterates of a law kept alive by :func:`~ilc_opt.run_trials` only when it has
seen the earlier updates. Each ``ilc-opt step`` is a fresh process, so a step
that rebuilds the law from the configuration would have to pass it every
recorded trial again: trial ``K`` would cost ``K`` updates.

Instead, the step that updates a warm-started law keeps the law itself, after
its update, as ``law/state_NNNN.pkl`` (a ``pickle``, ``NNNN`` the number of
updates it has made), listed with its SHA-256 in ``state.json``
(``law_state``: the file and that number) and committed with the trial's
other files, the earlier one then unlisted and deleted. The next step
(:func:`kept_law`) loads it when it is the state after the store's last
update, so a step's cost does not grow with the number of trials.

The replay is kept as the fallback (:func:`replayed`): a store written before
this file existed, a law that cannot be pickled (one solving with OSQP, whose
workspace is a C extension's and warm-starts its duals; the custom-cost law,
whose built CasADi problem holds locks), a state of another number of updates or one that does not
load, and a step that runs changed code (``--accept-changed-code``) pass the
recorded trials through a rebuilt law again, as before. Both give the same
next input, bit for bit. The pickle is code of the store: it is read only when
its checksum is the one ``state.json`` lists, as the user's own modules are
imported only when their digests are those of init.
"""

from __future__ import annotations

import contextlib
import pickle
from typing import TYPE_CHECKING, Any

import numpy as np

from ilc_opt._imports import search_path
from ilc_opt.errors import ILCError
from ilc_opt.experiment.store import sha256
from ilc_opt.laws.base import Law
from ilc_opt.laws.registry import law_class
from ilc_opt.systems.linear import LinearModel

if TYPE_CHECKING:  # pragma: no cover
    from ilc_opt.experiment.experiment import Experiment

__all__ = [
    "LAW_FOLDER",
    "keep_law",
    "kept_law",
    "law_state_file",
    "prune",
    "replayed",
    "step_law",
]

#: The store's folder of the kept law.
LAW_FOLDER = "law"


def law_state_file(updates: int) -> str:
    """The store-relative name of the law's state after ``updates`` updates.

    Parameters
    ----------
    updates : int
        The number of updates the law has made.
    """
    return f"{LAW_FOLDER}/state_{updates:04d}.pkl"


def keep_law(state: dict[str, Any], files: dict[str, bytes], law: Law, updates: int) -> None:
    """Add ``law``, after its update number ``updates``, to a commit's state and files.

    The state it replaces is unlisted (:func:`prune` deletes it after the
    commit). A law that cannot be pickled is not kept: the next step replays.

    Parameters
    ----------
    state : dict
        The ``state.json`` being committed.
    files : dict of str to bytes
        The commit's new files.
    law : Law
        The law after the update.
    updates : int
        The number of updates it has made, this one included.
    """
    old = state.pop("law_state", None)
    if old is not None:
        state["files"].pop(old["file"], None)
    try:
        blob = pickle.dumps(law, protocol=pickle.HIGHEST_PROTOCOL)
    except (pickle.PicklingError, TypeError, AttributeError):  # e.g. a C solver's workspace
        return
    rel = law_state_file(updates)
    files[rel] = blob
    state["files"][rel] = sha256(blob)
    state["law_state"] = {"file": rel, "updates": updates}


def kept_law(exp: Experiment) -> Law | None:
    """The law kept by the last step, or ``None`` (no state, or not after the last update).

    Parameters
    ----------
    exp : Experiment
        The experiment (its store verified: the file's checksum is checked).
    """
    record = exp.store.state.get("law_state")
    if record is None or record["updates"] != len(exp.updates):
        return None
    try:
        with search_path(exp.config.folder):  # the user's modules a law refers to
            law = pickle.loads(exp.store.read(record["file"]))
    except Exception:  # unreadable, or a class renamed or moved since: rebuild and replay
        return None
    return law if isinstance(law, law_class(exp.law)) else None


def step_law(
    exp: Experiment, model: LinearModel, reference: np.ndarray, changed: list[dict[str, str]]
) -> Law:
    """The law for a step's update, having seen every recorded update.

    A warm-started law is the one the last step kept (:func:`kept_law`) or,
    without it or when the step runs changed code, the law rebuilt and passed
    the recorded trials again (:func:`replayed`); any other law is rebuilt.

    Parameters
    ----------
    exp : Experiment
        The experiment.
    model : LinearModel
        Its checked model.
    reference : ndarray
        Its reference.
    changed : list of dict
        The user's modules changed since init (accepted for this step).
    """
    if not law_class(exp.law).warm_started:
        return exp.config.build_law(model)
    kept = None if changed else kept_law(exp)
    return kept if kept is not None else replayed(exp, model, reference)


def replayed(exp: Experiment, model: LinearModel, reference: np.ndarray) -> Law:
    """The law rebuilt and passed every recorded update again (results discarded).

    Each update from the trial it was computed from, with its probes' outputs;
    if one fails now (it succeeded when recorded) the law starts cold.

    Parameters
    ----------
    exp : Experiment
        The experiment whose recorded trials are passed.
    model : LinearModel
        The model the law is built for (checked against init).
    reference : ndarray
        The reference ``r`` of the errors ``r − y_j``.
    """
    law = exp.config.build_law(model)
    try:
        for update in exp.updates:
            j = update.get("base_trial", update["trial"])
            y = exp.output(j)
            count = update.get("probes", 0)
            probes = [exp.probe_output(update["trial"], K) for K in range(1, count + 1)]
            law.update(exp.input(j), reference - y, y=y, signals={}, probes=probes)
    except ILCError:
        law = exp.config.build_law(model)
    return law


def prune(exp: Experiment) -> None:
    """Delete the kept states ``state.json`` no longer lists (best effort).

    Parameters
    ----------
    exp : Experiment
        The experiment, after a commit.
    """
    folder = exp.path / LAW_FOLDER
    listed = exp.store.state["files"]
    for path in folder.glob("state_*.pkl") if folder.is_dir() else ():
        if f"{LAW_FOLDER}/{path.name}" not in listed:
            with contextlib.suppress(OSError):
                path.unlink(missing_ok=True)

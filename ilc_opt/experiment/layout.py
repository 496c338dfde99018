"""The names of an experiment store's files, and the rules its ``state.json`` keeps.

The layout itself (what each file holds) is described in
:mod:`ilc_opt.experiment.store`, which reads and commits it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ilc_opt.experiment.schema import STATE_SCHEMA, check

__all__ = [
    "FOLDERS",
    "FORMAT",
    "STATE",
    "VERSION",
    "check_state",
    "input_file",
    "log_file",
    "probe_input_file",
    "probe_log_file",
]

FORMAT, VERSION = "ilc-opt-experiment", 2
STATE = "state.json"
FOLDERS = ("inputs", "measured", "failed", "law")


def input_file(trial: int) -> str:
    """Store-relative name of the input of ``trial``."""
    return f"inputs/trial_{trial:04d}.csv"


def log_file(trial: int) -> str:
    """Store-relative name of the recorded log of ``trial``."""
    return f"measured/trial_{trial:04d}.csv"


def probe_input_file(trial: int, probe: int) -> str:
    """Store-relative name of the input of probe experiment ``probe`` after ``trial``."""
    return f"inputs/trial_{trial:04d}_probe_{probe}.csv"


def probe_log_file(trial: int, probe: int) -> str:
    """Store-relative name of the recorded log of probe experiment ``probe`` after ``trial``."""
    return f"measured/trial_{trial:04d}_probe_{probe}.csv"


def check_state(state: Any) -> None:
    """Refuse a state whose entries have the wrong kinds or disagree with each other."""
    check(state, STATE_SCHEMA)
    k, files = state["trials"], state["files"]
    pending = state.get("pending")
    for key in ("logs", "updates"):
        expected = k - 1 if key == "updates" and pending is not None else k  # update: awaited
        if len(state[key]) != expected:
            raise ValueError(f"trials = {k} but {len(state[key])} {key}")
        for i, entry in enumerate(state[key]):
            if entry["trial"] != i + 1:
                raise ValueError(f"{key}[{i}].trial: expected {i + 1}, got {entry['trial']}")
    for i, update in enumerate(state["updates"]):
        if not 1 <= update.get("base_trial", i + 1) <= i + 1:
            raise ValueError(f"updates[{i}].base_trial: expected 1 ... {i + 1}")
    stopped = state.get("stopped")
    if stopped is not None and stopped["trial"] != k:
        raise ValueError(f"stopped.trial: expected the last trial {k}, got {stopped['trial']}")
    # a store the divergence guard stopped, or waiting for a probe, has no input after its
    # last trial
    last = k + (1 if stopped is not None or pending is not None else 2)
    needed = [input_file(j) for j in range(1, last)]
    needed += [log_file(j) for j in range(1, k + 1)] + [e["log"] for e in state["errors"]]
    for rec in state.get("probes", []):
        needed += [probe_input_file(rec["trial"], rec["probe"])]
        needed += [probe_log_file(rec["trial"], rec["probe"])]
    law = state.get("law_state")
    if law is not None:
        if law["updates"] > len(state["updates"]):
            raise ValueError(f"law_state.updates: expected at most {len(state['updates'])}")
        needed.append(law["file"])
    if pending is not None:
        if pending["trial"] != k or not 1 <= pending["base_trial"] <= k:
            raise ValueError(f"pending.trial: expected the last trial {k}, got {pending['trial']}")
        needed.append(probe_input_file(k, pending["probe"]))
    lost = [rel for rel in needed if rel not in files]
    if lost:
        raise ValueError(f"{lost[0]} is not listed in files")
    for event in state.get("guard", {}).get("events", []):
        if not 1 <= event["best_trial"] < event["trial"] <= k:
            raise ValueError(f"guard event of trial {event['trial']}: trials out of range")
    for rel in files:
        parts = Path(rel).parts
        if Path(rel).is_absolute() or ".." in parts or not parts:
            raise ValueError(f"files: {rel!r} is not a path inside the store")

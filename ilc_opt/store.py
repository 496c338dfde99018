"""The on-disk layout of an experiment store and its crash-safe commits.

Layout of the folder ``EXP`` (signal files in the :mod:`ilc_opt.csvio` layout)::

    EXP/
      experiment.toml          the TOML file given to init, copied byte for byte
      config.json              the resolved configuration (absolute paths, sizes, names)
      reference.csv            the reference, y(r) ... y(N-1+r)
      model_check.csv          the model's response to a seeded test input
      inputs/trial_NNNN.csv    the input of trial NNNN, u(0) ... u(N-1)
      measured/trial_NNNN.csv  the log of trial NNNN as given to step, byte for byte
      failed/error_NNNN.csv    the log of a step whose law failed, byte for byte
      state.json               the commit record: trials, checksums, updates, errors,
                               and the divergence guard's step scale, events and stop
      lock                     locked by a running step (POSIX ``flock``)

**state.json is the truth.** It lists every file of the store that counts,
with its SHA-256; a file it does not list (what an interrupted step had
written before its commit, a temporary ``.NAME.XXXXXXXX.tmp``) is garbage,
overwritten or deleted by the next commit. Every file is written atomically
(:func:`~ilc_opt._atomic.write_atomic`: temporary file, fsync, rename,
fsync of the folder) and a commit writes its new files first and
``state.json`` last. A process killed at any point therefore leaves
``state.json`` old (the store is in its last complete state) or new (the
commit is complete). :meth:`Store.create` builds a store in a hidden sibling
folder and renames it into place, so it is all or nothing. Opening a store
checks every listed checksum, so a store changed outside ilc-opt is refused.
"""

from __future__ import annotations

import contextlib
import datetime
import hashlib
import json
import os
import secrets
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ._atomic import fsync_dir, remove_temporaries, write_atomic
from ._imports import one_line
from .errors import ExperimentError, FileFormatError

__all__ = ["Store", "sha256"]

FORMAT, VERSION = "ilc-opt-experiment", 1
STATE, LOCK = "state.json", "lock"
FOLDERS = ("inputs", "measured", "failed")


def sha256(data: bytes) -> str:
    """Hex SHA-256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def now() -> str:
    """The current UTC time, ISO 8601 to the second."""
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


def dump_json(doc: dict[str, Any]) -> bytes:
    """``doc`` as indented JSON bytes."""
    return (json.dumps(doc, indent=1) + "\n").encode("utf-8")


def input_file(trial: int) -> str:
    """Store-relative name of the input of ``trial``."""
    return f"inputs/trial_{trial:04d}.csv"


def log_file(trial: int) -> str:
    """Store-relative name of the recorded log of ``trial``."""
    return f"measured/trial_{trial:04d}.csv"


class Store:
    """An opened store: its state, verified files and commits.

    Parameters
    ----------
    path : str or os.PathLike
        The store's folder; every file listed in ``state.json`` is checked.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        if not (self.path / STATE).is_file():
            raise ExperimentError(
                f"{self.path}: expected an experiment store (no {STATE}); make one with "
                f"`ilc-opt init {self.path} --config experiment.toml`"
            )
        self.state = self.load_json(STATE, FORMAT)
        try:
            files, trials = dict(self.state["files"]), self.state["trials"]
            lengths = {len(self.state["logs"]), len(self.state["updates"]), trials}
            if not isinstance(trials, int) or trials < 0 or len(lengths) != 1:
                raise ValueError(f"trials = {trials!r} but the logs or updates disagree")
            if not isinstance(self.state["errors"], list):
                raise ValueError("errors is not a list")
            # a store the divergence guard stopped has no input after its last trial
            stopped = self.state.get("stopped") is not None
            needed = [input_file(k) for k in range(1, trials + (1 if stopped else 2))]
            needed += [log_file(k) for k in range(1, trials + 1)]
            lost = [rel for rel in needed if rel not in files]
            if lost:
                raise ValueError(f"{lost[0]} is not listed")
        except (KeyError, TypeError, ValueError) as exc:
            raise FileFormatError(
                f"{self.path / STATE}: expected an experiment state ({one_line(exc)})"
            ) from None
        for rel in files:
            self.read(rel)

    @property
    def trials(self) -> int:
        """Number of trials committed."""
        return int(self.state["trials"])

    def load_json(self, rel: str, fmt: str, *, listed: bool = False) -> dict[str, Any]:
        """A JSON file of the store, checked to be of format ``fmt``.

        Parameters
        ----------
        rel : str
            Store-relative file name.
        fmt : str
            The expected ``"format"`` entry.
        listed : bool
            Read it with :meth:`read` (checked against its checksum).
        """
        path = self.path / rel
        try:
            data = self.read(rel) if listed else path.read_bytes()
        except OSError as exc:
            raise FileFormatError(f"{path}: cannot be read ({one_line(exc)})") from None
        try:
            doc = json.loads(data.decode("utf-8"))
        except ValueError as exc:
            raise FileFormatError(f"{path}: expected JSON ({one_line(exc)})") from None
        if not isinstance(doc, dict) or doc.get("format") != fmt or doc.get("version") != VERSION:
            raise FileFormatError(f"{path}: expected format {fmt!r} version {VERSION}")
        return doc

    def read(self, rel: str) -> bytes:
        """The bytes of a listed file, checked against its checksum in ``state.json``.

        Parameters
        ----------
        rel : str
            Store-relative file name.
        """
        path = self.path / rel
        digest = self.state["files"].get(rel)
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise FileFormatError(
                f"{path}: listed in {STATE} but cannot be read ({one_line(exc)})"
            ) from None
        if digest is None or sha256(data) != digest:
            raise FileFormatError(
                f"{path}: its checksum differs from {STATE}; the store was changed outside "
                f"ilc-opt (restore the file, or start a new experiment)"
            )
        return data

    @contextlib.contextmanager
    def locked(self) -> Iterator[None]:
        """Hold the store's lock (one step at a time) and reload its committed state."""
        try:
            import fcntl
        except ImportError:  # pragma: no cover - Windows: no lock
            yield
            return
        with open(self.path / LOCK, "a+b") as fh:
            try:
                fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                raise ExperimentError(f"{self.path}: another ilc-opt step holds it") from None
            try:
                self.state = type(self)(self.path).state
                yield
            finally:
                fcntl.flock(fh.fileno(), fcntl.LOCK_UN)

    def commit(self, state: dict[str, Any], files: dict[str, bytes]) -> None:
        """Write ``files`` (store-relative name → bytes), then ``state`` (the commit point).

        Parameters
        ----------
        state : dict
            The new state; it must list ``files`` with their checksums.
        files : dict of str to bytes
            The new files.
        """
        try:
            for folder in (*FOLDERS, "."):
                (self.path / folder).mkdir(exist_ok=True)
                remove_temporaries(self.path / folder)
            for rel, data in files.items():
                write_atomic(self.path / rel, data)
            write_atomic(self.path / STATE, dump_json(state))
        except OSError as exc:
            raise ExperimentError(
                f"{self.path}: could not write the store ({one_line(exc)}); it stays at trial "
                f"{self.trials}"
            ) from exc
        self.state = state

    @classmethod
    def create(cls, path: str | os.PathLike, files: dict[str, bytes]) -> Store:
        """Make a store holding ``files`` at trial 0, all or nothing.

        Parameters
        ----------
        path : str or os.PathLike
            The new folder; it must not exist, or be empty.
        files : dict of str to bytes
            Store-relative name → content; ``inputs/trial_0001.csv`` among them.
        """
        path = Path(path)
        if path.exists() and (not path.is_dir() or any(path.iterdir())):
            raise ExperimentError(f"{path}: exists and is not empty; init never overwrites it")
        parent = path.resolve().parent
        staging = parent / f".{path.name}.init-{secrets.token_hex(4)}"
        try:
            parent.mkdir(parents=True, exist_ok=True)
            os.mkdir(staging)
        except OSError as exc:
            raise ExperimentError(f"{path}: cannot create the store ({one_line(exc)})") from exc
        try:
            for folder in FOLDERS:
                os.mkdir(staging / folder)
            (staging / LOCK).touch()
            for rel, data in files.items():
                write_atomic(staging / rel, data)
            state = {
                "format": FORMAT,
                "version": VERSION,
                "created": now(),
                "trials": 0,
                "files": {rel: sha256(data) for rel, data in files.items()},
                "logs": [],
                "updates": [],
                "errors": [],
            }
            write_atomic(staging / STATE, dump_json(state))
            for folder in FOLDERS:
                fsync_dir(staging / folder)
            if path.exists():
                path.rmdir()  # empty, checked above
            os.rename(staging, path)
        except BaseException as exc:
            shutil.rmtree(staging, ignore_errors=True)
            if isinstance(exc, OSError):
                raise ExperimentError(f"{path}: cannot create the store ({one_line(exc)})") from exc
            raise
        fsync_dir(parent)
        return cls(path)

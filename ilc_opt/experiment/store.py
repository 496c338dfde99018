"""The on-disk layout of an experiment store, its lock, its integrity checks and its commits.

Layout of the folder ``EXP`` (signal files in the :mod:`ilc_opt.io.csv` layout)::

    EXP/
      experiment.toml          the TOML file given to init, copied byte for byte
      config.json              the resolved configuration (absolute paths, sizes, names)
      reference.csv            the reference, y(r) ... y(N-1+r)
      model_check.csv          the model's response to a seeded test input
      inputs/trial_NNNN.csv    the input of trial NNNN, u(0) ... u(N-1)
      measured/trial_NNNN.csv  the log of trial NNNN as given to step, byte for byte
      inputs/trial_NNNN_probe_K.csv    the input of probe experiment K after trial NNNN
      measured/trial_NNNN_probe_K.csv  its log, byte for byte
      failed/error_NNNN.csv    the log of a step whose law failed, byte for byte
      law/state_NNNN.pkl       a warm-started law after its NNNN-th update, kept for the
                               next step (:mod:`ilc_opt.experiment.law_state`)
      state.json               the commit record: trials, checksums, updates, errors,
                               the divergence guard's step scale, events and stop,
                               the probes recorded and the one awaited,
                               the digests of the user's modules; sealed by its own digest

**state.json is the truth.** It lists every file of the store that counts,
with its SHA-256, and carries the SHA-256 of its own content (``digest``, over
the canonical JSON of everything else), so an edit by hand anywhere in the
store, ``state.json`` included, is refused with one line naming the file.
Every file is written atomically (:func:`~ilc_opt.io.atomic.write_atomic`:
temporary file, fsync, rename, fsync of the folder) and a commit writes its
new files first and ``state.json`` last. A process killed at any point
therefore leaves ``state.json`` old (the store is in its last complete state)
or new (the commit is complete).

**Nothing recorded is overwritten.** A recorded file that ``state.json``
does not list (an older ``state.json`` restored) is refused, never
overwritten: see :mod:`ilc_opt.experiment.journal`.

**One step at a time.** A step holds the store's lock
(:func:`~ilc_opt.experiment.lock.exclusive`), an open descriptor of the
folder. A commit checks that ``state.json`` is still the one it read and that
the store's path still names the locked folder, writes every file through
that descriptor (``dir_fd``), and checks the path again after its last write:
a store replaced by a copy meanwhile (moved away, copied back, stepped by
another process) never gets this commit, and the step is refused.

**Creation.** :meth:`Store.create` builds a store in a hidden sibling folder
``.EXP.init-XXXXXXXX``, locked while it is built, and renames it into place,
so it is all or nothing; the staging folder of a killed init is removed by the
next init or step of ``EXP`` (it is no longer locked).
"""

from __future__ import annotations

import contextlib
import copy
import datetime
import hashlib
import json
import os
import secrets
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ilc_opt._imports import one_line
from ilc_opt.errors import ExperimentError, FileFormatError
from ilc_opt.experiment.journal import (
    JOURNAL,
    journal_bytes,
    move_aside,
    orphans_error,
    unlisted,
)
from ilc_opt.experiment.layout import (  # noqa: F401 - the file names: also imported from here
    FOLDERS,
    FORMAT,
    STATE,
    VERSION,
    check_state,
    input_file,
    log_file,
    probe_input_file,
    probe_log_file,
)
from ilc_opt.experiment.lock import (
    check_held,
    exclusive,
    flock,
    held_folder,
    holds_lock,
    open_folder,
    remove_stale_staging,
)
from ilc_opt.io.atomic import fsync_dir, read_bounded, remove_temporaries, write_atomic

__all__ = ["Store", "reading_log", "sha256"]  # the file names: ilc_opt.experiment.layout

#: Largest file of a store that is read (signal files are far smaller).
MAX_FILE_BYTES = 1 << 30
#: Largest JSON file of a store that is read.
MAX_JSON_BYTES = 1 << 26


def sha256(data: bytes) -> str:
    """Hex SHA-256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def now() -> str:
    """The current UTC time, ISO 8601 to the second."""
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


def dump_json(doc: dict[str, Any]) -> bytes:
    """``doc`` as indented, standard JSON bytes (NaN and infinities refused)."""
    return (json.dumps(doc, indent=1, allow_nan=False) + "\n").encode("utf-8")


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"non-standard JSON constant {name}")


def parse_json(data: bytes, path: Path) -> Any:
    """Standard JSON from ``data``; anything else is a one-line :class:`FileFormatError`."""
    try:
        return json.loads(data.decode("utf-8"), parse_constant=_refuse_constant)
    except (ValueError, RecursionError) as exc:  # UnicodeDecodeError is a ValueError
        raise FileFormatError(f"{path}: expected JSON ({one_line(exc)})") from None


def state_digest(state: dict[str, Any]) -> str:
    """SHA-256 of the canonical JSON of ``state`` without its ``digest`` entry."""
    body = {k: v for k, v in state.items() if k != "digest"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return sha256(text.encode("utf-8"))


@contextlib.contextmanager
def reading_log(log: str | os.PathLike) -> Iterator[None]:
    """Reading a step's log: a file that cannot be read or is refused is one line, nothing recorded.

    Parameters
    ----------
    log : str or os.PathLike
        The log, for messages.
    """
    try:
        yield
    except FileFormatError as exc:  # not a regular file, too large
        raise ExperimentError(f"{one_line(exc)}; this log is not recorded") from None
    except OSError as exc:
        raise ExperimentError(f"{log}: cannot read the log ({one_line(exc)})") from None


class Store:
    """An opened store: its state, verified files and commits.

    Parameters
    ----------
    path : str or os.PathLike
        The store's folder; ``state.json``'s digest and every file it lists
        are checked.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._raw, self.state = self._load_state()
        for rel in self.state["files"]:
            self.read(rel)

    def _load_state(self) -> tuple[bytes, dict[str, Any]]:
        path = self.path / STATE
        try:
            raw = read_bounded(path, MAX_JSON_BYTES, "an experiment state")
        except FileNotFoundError:
            raise ExperimentError(
                f"{self.path}: expected an experiment store (no {STATE}); make one with "
                f"`ilc-opt init {self.path} --config experiment.toml`"
            ) from None
        except OSError as exc:
            raise FileFormatError(f"{path}: cannot be read ({one_line(exc)})") from None
        state = parse_json(raw, path)
        if not isinstance(state, dict) or state.get("format") != FORMAT:
            raise FileFormatError(f"{path}: expected an ilc-opt experiment state ({FORMAT!r})")
        if state.get("version") != VERSION:
            raise FileFormatError(
                f"{path}: expected format version {VERSION}, got {state.get('version')!r} (a "
                f"store of another ilc-opt version: use that version, or start a new experiment)"
            )
        if state.get("digest") != state_digest(state):
            raise FileFormatError(
                f"{path}: its digest differs from its content; the store was changed outside "
                f"ilc-opt (restore {STATE} from a backup, or start a new experiment)"
            )
        try:
            check_state(state)
        except ValueError as exc:
            raise FileFormatError(
                f"{path}: expected an experiment state ({one_line(exc)})"
            ) from None
        return raw, state

    @property
    def trials(self) -> int:
        """Number of trials committed."""
        return int(self.state["trials"])

    def load_json(self, rel: str, fmt: str, version: int = 1) -> dict[str, Any]:
        """A listed JSON file of the store, checked to be of format ``fmt``.

        Parameters
        ----------
        rel : str
            Store-relative file name (listed, so checked against its checksum).
        fmt : str
            The expected ``"format"`` entry.
        version : int
            The expected ``"version"`` entry.
        """
        path = self.path / rel
        doc = parse_json(self.read(rel), path)
        if not isinstance(doc, dict) or doc.get("format") != fmt or doc.get("version") != version:
            raise FileFormatError(f"{path}: expected format {fmt!r} version {version}")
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
            data = read_bounded(path, MAX_FILE_BYTES, "a store file")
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
        """Hold the store's lock (see :func:`exclusive`) and reload its committed state.

        The store is opened again unless ``state.json`` is still the one read
        (no commit in between). Stale staging folders of this store's killed
        inits are removed too. A store with orphans (see the module
        docstring) is refused: nothing is recorded until they are moved aside.
        """
        with exclusive(self.path):
            remove_stale_staging(self.path.resolve().parent, self.path.resolve().name)
            if not self._same_state(held_folder(self.path)):
                self._raw, self.state = type(self)(self.path).snapshot()
            self._refuse_orphans(held_folder(self.path))
            yield

    def _at(self, rel: str, fd: int | None) -> Path:
        """``rel`` as an OS call takes it: relative to the locked folder ``fd``, or a path."""
        return Path(rel) if fd is not None else self.path / rel

    def _same_state(self, fd: int | None) -> bool:
        """Whether ``state.json`` (in the folder ``fd``) is still the one this store read."""
        try:
            return read_bounded(self._at(STATE, fd), MAX_JSON_BYTES, dir_fd=fd) == self._raw
        except (OSError, FileFormatError):
            return False

    def unlisted(self, fd: int | None = None) -> tuple[list[str], list[str]]:
        """The garbage and the orphans of the store (see :func:`~.journal.unlisted`).

        Parameters
        ----------
        fd : int, optional
            The locked folder (:func:`held_folder`); the store's path when None.
        """
        digest = self.state["digest"]
        return unlisted(self.path, self.state["files"], digest, fd, MAX_FILE_BYTES)

    def _refuse_orphans(self, fd: int | None) -> list[str]:
        """Refuse a store with orphans; the garbage of an interrupted commit otherwise."""
        garbage, orphans = self.unlisted(fd)
        if orphans:
            raise orphans_error(self.path, orphans)
        return garbage

    def repair(self) -> list[Path]:
        """Move the orphans to ``orphaned/TIME/``, under the lock (:func:`~.journal.move_aside`).

        Returns
        -------
        list of pathlib.Path
            Where each orphan is now (nothing is deleted).
        """
        with exclusive(self.path):
            if not self._same_state(held_folder(self.path)):
                self._raw, self.state = type(self)(self.path).snapshot()
            orphans = self.unlisted(held_folder(self.path))[1]
            return move_aside(self.path, orphans) if orphans else []

    def snapshot(self) -> tuple[bytes, dict[str, Any]]:
        """``state.json`` as read (its bytes) and a deep copy of the state, for a commit."""
        return self._raw, copy.deepcopy(self.state)

    def commit(self, state: dict[str, Any], files: dict[str, bytes]) -> None:
        """Write ``files`` (store-relative name → bytes), then ``state`` (the commit point).

        Every write goes through the locked folder (see the module docstring).

        Parameters
        ----------
        state : dict
            The new state; it must list ``files`` with their checksums.
        files : dict of str to bytes
            The new files.

        Raises
        ------
        ExperimentError
            When this process does not hold the lock, ``state.json`` changed
            since it was read, an unlisted recorded file (an orphan) is in the
            store, the store's path no longer names the locked folder (before
            or after the writes), or a file cannot be written: the store stays
            at its last complete state.
        """
        if not holds_lock(self.path):
            raise ExperimentError(f"{self.path}: a commit needs the store's lock; none held")
        state = {**state, "format": FORMAT, "version": VERSION}
        state["digest"] = state_digest(state)
        check_state(state)
        data = dump_json(state)  # before any write: standard JSON or nothing
        fd = held_folder(self.path)
        at, kw = (lambda rel: self._at(rel, fd)), ({} if fd is None else {"dir_fd": fd})
        try:
            check_held(self.path, fd, written=False)
            if not self._same_state(fd):
                raise ExperimentError(
                    f"{self.path / STATE}: changed while this step ran (another process wrote "
                    f"the store, ignoring its lock); nothing recorded, run the step again"
                )
            garbage = self._refuse_orphans(fd)
            for folder in FOLDERS:  # only a lock holder writes there: leftovers are stale
                with contextlib.suppress(FileExistsError):
                    os.mkdir(at(folder), **kw)
                remove_temporaries(at(folder), dir_fd=fd)
            for rel in garbage:  # an interrupted commit's, not overwritten by this one
                if rel not in files:
                    os.unlink(at(rel), **kw)
            remove_temporaries(at("."), targets=[STATE, JOURNAL], dir_fd=fd)
            journal = journal_bytes(self.state["digest"], files)
            write_atomic(at(JOURNAL), journal, dir_fd=fd, durable=False)
            for rel, blob in files.items():
                write_atomic(at(rel), blob, dir_fd=fd)
            write_atomic(at(STATE), data, dir_fd=fd)
        except OSError as exc:
            raise ExperimentError(
                f"{self.path}: could not write the store ({one_line(exc)}); it stays at trial "
                f"{self.trials}"
            ) from exc
        self._raw, self.state = data, state
        with contextlib.suppress(OSError):  # its files are listed now: it names nothing unlisted
            os.unlink(at(JOURNAL), **kw)
        check_held(self.path, fd, written=True)

    @classmethod
    def create(
        cls, path: str | os.PathLike, files: dict[str, bytes], code: dict[str, Any]
    ) -> Store:
        """Make a store holding ``files`` at trial 0, all or nothing.

        Parameters
        ----------
        path : str or os.PathLike
            The new folder; it must not exist, or be empty.
        files : dict of str to bytes
            Store-relative name → content; ``inputs/trial_0001.csv`` among them.
        code : dict
            The user's modules and their digests (``state.json``'s ``code``).
        """
        path = Path(path)
        if path.exists() and (not path.is_dir() or any(path.iterdir())):
            raise ExperimentError(f"{path}: exists and is not empty; init never overwrites it")
        parent = path.resolve().parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            remove_stale_staging(parent, path.name)
            staging = parent / f".{path.name}.init-{secrets.token_hex(4)}"
            os.mkdir(staging)
        except OSError as exc:
            raise ExperimentError(f"{path}: cannot create the store ({one_line(exc)})") from exc
        fd = None
        try:
            if os.name == "posix":  # locked while built: not stale, and the store's lock after
                fd = open_folder(staging)
                flock(fd, blocking=True)
            for folder in FOLDERS:
                os.mkdir(staging / folder)
            for rel, data in files.items():
                write_atomic(staging / rel, data)
            state = {
                "format": FORMAT,
                "version": VERSION,
                "created": now(),
                "trials": 0,
                "files": {rel: sha256(data) for rel, data in files.items()},
                "code": code,
                "logs": [],
                "updates": [],
                "errors": [],
            }
            state["digest"] = state_digest(state)
            check_state(state)
            write_atomic(staging / STATE, dump_json(state))
            for folder in FOLDERS:
                fsync_dir(staging / folder)
            if path.exists():
                path.rmdir()  # empty, checked above
            os.rename(staging, path)
            fsync_dir(parent)
        except BaseException as exc:
            shutil.rmtree(staging, ignore_errors=True)  # gone once renamed into place
            if isinstance(exc, OSError):
                raise ExperimentError(f"{path}: cannot create the store ({one_line(exc)})") from exc
            raise
        finally:
            if fd is not None:
                os.close(fd)
        return cls(path)

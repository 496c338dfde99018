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

**Nothing recorded is overwritten.** Before its files, a commit writes
``commit.json``: the files it is about to write and the digest of the state
it starts from (removed once ``state.json`` is written). A file of
``inputs/``, ``measured/`` or ``failed/`` that ``state.json`` does not list is
the garbage of an interrupted commit when ``commit.json`` lists it, with its
checksum, for the current state: the next commit deletes or overwrites it.
Any other unlisted file is an *orphan*: recorded by a state that is gone (an
older ``state.json`` restored from a backup). Steps are refused, naming the
orphans, until :meth:`Store.repair` (``ilc-opt status EXP --repair``) moves
them aside to ``orphaned/TIME/``. Temporary files ``.NAME.XXXXXXXX.tmp`` and
kept law states (``law/``, re-derived when missing) are never orphans.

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
from ilc_opt.experiment.lock import (
    exclusive,
    flock,
    held_folder,
    holds_lock,
    open_folder,
    remove_stale_staging,
)
from ilc_opt.experiment.schema import STATE_SCHEMA, check
from ilc_opt.io.atomic import TEMP_SUFFIX, fsync_dir, read_bounded, remove_temporaries, write_atomic

__all__ = [
    "Store",
    "input_file",
    "log_file",
    "probe_input_file",
    "probe_log_file",
    "reading_log",
    "sha256",
]

FORMAT, VERSION = "ilc-opt-experiment", 2
STATE = "state.json"
FOLDERS = ("inputs", "measured", "failed", "law")
#: The folders of recorded files: one that ``state.json`` does not list is never overwritten.
RECORDED = ("inputs", "measured", "failed")
#: The commit in progress: the files it writes and the state it starts from.
JOURNAL, JOURNAL_FORMAT = "commit.json", "ilc-opt-commit"
#: Where :meth:`Store.repair` moves the orphans.
ORPHANED = "orphaned"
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


def _check_state(state: Any) -> None:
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
            _check_state(state)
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

    def _journal(self, fd: int | None) -> dict[str, str]:
        """The files ``commit.json`` lists when it is the commit of the current state, or {}."""
        try:
            doc = json.loads(read_bounded(self._at(JOURNAL, fd), MAX_JSON_BYTES, dir_fd=fd))
            if doc["format"] == JOURNAL_FORMAT and doc["base"] == self.state["digest"]:
                return {str(rel): str(digest) for rel, digest in doc["files"].items()}
        except (OSError, ValueError, KeyError, TypeError, AttributeError, FileFormatError):
            pass  # none, or unreadable: every unlisted file is an orphan (the safe side)
        return {}

    def unlisted(self, fd: int | None = None) -> tuple[list[str], list[str]]:
        """The files of the recorded folders ``state.json`` does not list: garbage and orphans.

        Parameters
        ----------
        fd : int, optional
            The locked folder (:func:`held_folder`); the store's path when None.

        Returns
        -------
        garbage, orphans : list of str
            Store-relative names: written by an interrupted commit of the
            current state (``commit.json`` lists them with these checksums),
            and every other one (never overwritten).
        """
        journal, listed = self._journal(fd), self.state["files"]
        garbage, orphans = [], []
        for folder in RECORDED:
            try:
                if fd is None:
                    names = os.listdir(self.path / folder)
                else:
                    sub = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0), dir_fd=fd)
                    try:
                        names = os.listdir(sub)
                    finally:
                        os.close(sub)
            except FileNotFoundError:
                continue
            for name in sorted(names):
                rel = f"{folder}/{name}"
                if rel in listed or (name.startswith(".") and name.endswith(TEMP_SUFFIX)):
                    continue
                try:  # only a file the journal names is read
                    ours = rel in journal and journal[rel] == sha256(
                        read_bounded(self._at(rel, fd), MAX_FILE_BYTES, dir_fd=fd)
                    )
                except (OSError, FileFormatError):
                    ours = False
                (garbage if ours else orphans).append(rel)
        return garbage, orphans

    def _refuse_orphans(self, fd: int | None) -> list[str]:
        """Refuse a store with orphans; the garbage of an interrupted commit otherwise."""
        garbage, orphans = self.unlisted(fd)
        if orphans:
            more = f" and {len(orphans) - 1} more" if len(orphans) > 1 else ""
            raise ExperimentError(
                f"{self.path}: {orphans[0]}{more} recorded but not listed in {STATE} (an older "
                f"{STATE} restored?); nothing recorded, they are never overwritten: restore the "
                f"newest {STATE}, or move them aside with `ilc-opt status {self.path} --repair`"
            )
        return garbage

    def repair(self) -> list[Path]:
        """Move the orphans (see the module docstring) to ``orphaned/TIME/``, under the lock.

        Returns
        -------
        list of pathlib.Path
            Where each orphan is now (nothing is deleted).
        """
        moved = []
        with exclusive(self.path):
            if not self._same_state(held_folder(self.path)):
                self._raw, self.state = type(self)(self.path).snapshot()
            orphans = self.unlisted(held_folder(self.path))[1]
            if not orphans:
                return []
            stamp = datetime.datetime.now(datetime.UTC).strftime("%Y%m%dT%H%M%SZ")
            target = self.path / ORPHANED / stamp
            while target.exists():
                target = target.with_name(f"{stamp}-{secrets.token_hex(2)}")
            try:
                for rel in orphans:
                    (target / rel).parent.mkdir(parents=True, exist_ok=True)
                    os.rename(self.path / rel, target / rel)
                    moved.append(target / rel)
                for folder in {p.parent for p in moved} | {self.path / f for f in RECORDED}:
                    fsync_dir(folder)
            except OSError as exc:
                raise ExperimentError(
                    f"{self.path}: cannot move {rel} to {target} ({one_line(exc)}); "
                    f"{len(moved)} of {len(orphans)} moved"
                ) from exc
        return moved

    def snapshot(self) -> tuple[bytes, dict[str, Any]]:
        """``state.json`` as read (its bytes) and a deep copy of the state, for a commit."""
        return self._raw, copy.deepcopy(self.state)

    def _check_folder(self, fd: int | None, written: bool) -> None:
        """Refuse unless the store's path still names the locked folder ``fd``."""
        if fd is None:
            return
        try:
            now, held = os.stat(self.path), os.fstat(fd)
            same = (now.st_dev, now.st_ino) == (held.st_dev, held.st_ino)
        except OSError:
            same = False
        if same:
            return
        if not written:
            raise ExperimentError(
                f"{self.path}: replaced by another folder since this step locked it (moved, "
                f"copied back?); nothing recorded, run the step again"
            )
        try:
            where = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            where = "a folder that is no longer there"
        raise ExperimentError(
            f"{self.path}: replaced by another folder while this step committed; its trial "
            f"went to the folder it had locked ({where}), {self.path} is unchanged: run the "
            f"step again"
        )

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
        _check_state(state)
        data = dump_json(state)  # before any write: standard JSON or nothing
        fd = held_folder(self.path)
        at, kw = (lambda rel: self._at(rel, fd)), ({} if fd is None else {"dir_fd": fd})
        try:
            self._check_folder(fd, written=False)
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
            journal = {rel: sha256(blob) for rel, blob in files.items()}
            doc = {"format": JOURNAL_FORMAT, "base": self.state["digest"], "files": journal}
            write_atomic(at(JOURNAL), dump_json(doc), dir_fd=fd, durable=False)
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
        self._check_folder(fd, written=True)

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
            _check_state(state)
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

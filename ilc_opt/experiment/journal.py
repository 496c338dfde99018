"""Nothing recorded is overwritten: the commit journal, and the orphans of a restored state.

Before its files, a commit writes ``commit.json`` (:data:`JOURNAL`): the files
it is about to write, with their SHA-256, and the digest of the state it
starts from; it is removed once ``state.json`` is written. A file of
``inputs/``, ``measured/`` or ``failed/`` (:data:`RECORDED`) that ``state.json``
does not list is then one of two things:

- *garbage*: written by an interrupted commit of the current state
  (``commit.json`` names the current state's digest and lists the file with
  its checksum); the next commit deletes or overwrites it;
- an *orphan*: anything else, e.g. recorded by a newer state that is gone
  (an older ``state.json`` restored from a backup). Steps are refused,
  naming the orphans, until :func:`move_aside` (``ilc-opt status EXP
  --repair``) moves them to ``orphaned/TIME/``; nothing is deleted.

An unreadable or missing journal makes every unlisted file an orphan (the
safe side); the journal is written without ``fsync``, so a power cut may
cost it and the step then asks for the repair. Temporary files
``.NAME.XXXXXXXX.tmp`` and kept law states (``law/``, re-derived when missing)
are never orphans. This module imports nothing heavy.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import os
import secrets
from pathlib import Path

from ilc_opt._imports import one_line
from ilc_opt.errors import ExperimentError, FileFormatError
from ilc_opt.io.atomic import TEMP_SUFFIX, fsync_dir, read_bounded

__all__ = [
    "JOURNAL",
    "ORPHANED",
    "RECORDED",
    "journal_bytes",
    "move_aside",
    "orphans_error",
    "unlisted",
]

#: The commit in progress (the files it writes, the state it starts from), and its format.
JOURNAL, JOURNAL_FORMAT = "commit.json", "ilc-opt-commit"
#: The folders of recorded files (one that ``state.json`` does not list is never overwritten).
RECORDED = ("inputs", "measured", "failed")
#: Where :func:`move_aside` moves the orphans.
ORPHANED = "orphaned"


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _at(path: Path, rel: str, fd: int | None) -> Path:
    """``rel`` as an OS call takes it: relative to the open folder ``fd``, or below ``path``."""
    return Path(rel) if fd is not None else path / rel


def journal_bytes(base: str, files: dict[str, bytes]) -> bytes:
    """The content of ``commit.json`` for a commit of ``files`` from the state digested ``base``."""
    listed = {rel: _sha256(blob) for rel, blob in files.items()}
    doc = {"format": JOURNAL_FORMAT, "base": base, "files": listed}
    return (json.dumps(doc, indent=1) + "\n").encode("utf-8")


def _journal(path: Path, base: str, fd: int | None, max_bytes: int) -> dict[str, str]:
    """The files ``commit.json`` lists when it is the commit of the state ``base``, or {}."""
    try:
        doc = json.loads(read_bounded(_at(path, JOURNAL, fd), max_bytes, dir_fd=fd))
        if doc["format"] == JOURNAL_FORMAT and doc["base"] == base:
            return {str(rel): str(digest) for rel, digest in doc["files"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError, FileFormatError):
        pass  # none, or unreadable: every unlisted file is an orphan (the safe side)
    return {}


def _names(path: Path, folder: str, fd: int | None) -> list[str]:
    if fd is None:
        return sorted(os.listdir(path / folder))
    sub = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0), dir_fd=fd)
    try:
        return sorted(os.listdir(sub))
    finally:
        os.close(sub)


def unlisted(
    path: Path, listed: dict[str, str], base: str, fd: int | None, max_bytes: int
) -> tuple[list[str], list[str]]:
    """The files of the recorded folders of the store ``path`` that its state does not list.

    Parameters
    ----------
    path : pathlib.Path
        The store.
    listed : dict
        ``state.json``'s ``files``.
    base : str
        ``state.json``'s digest.
    fd : int or None
        The locked store folder the names are relative to (None: ``path``).
    max_bytes : int
        The largest file read (only files the journal names are read).

    Returns
    -------
    garbage, orphans : list of str
        Store-relative names (see the module docstring).
    """
    journal = _journal(path, base, fd, max_bytes)
    garbage, orphans = [], []
    for folder in RECORDED:
        try:
            names = _names(path, folder, fd)
        except FileNotFoundError:
            continue
        for name in names:
            rel = f"{folder}/{name}"
            if rel in listed or (name.startswith(".") and name.endswith(TEMP_SUFFIX)):
                continue
            try:
                ours = rel in journal and journal[rel] == _sha256(
                    read_bounded(_at(path, rel, fd), max_bytes, dir_fd=fd)
                )
            except (OSError, FileFormatError):
                ours = False
            (garbage if ours else orphans).append(rel)
    return garbage, orphans


def orphans_error(path: Path, orphans: list[str]) -> ExperimentError:
    """The one line on the store ``path`` that holds ``orphans`` (a step's refusal)."""
    more = f" and {len(orphans) - 1} more" if len(orphans) > 1 else ""
    return ExperimentError(
        f"{path}: {orphans[0]}{more} recorded but not listed in state.json (an older "
        f"state.json restored?); never overwritten, no step is recorded until you restore the "
        f"newest state.json or move them aside with `ilc-opt status {path} --repair`"
    )


def move_aside(path: Path, orphans: list[str]) -> list[Path]:
    """Move ``orphans`` (store-relative) of the store ``path`` to ``orphaned/TIME/``.

    The caller holds the store's lock.

    Returns
    -------
    list of pathlib.Path
        Where each orphan is now.
    """
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y%m%dT%H%M%SZ")
    target = path / ORPHANED / stamp
    while target.exists():
        target = target.with_name(f"{stamp}-{secrets.token_hex(2)}")
    moved: list[Path] = []
    try:
        for rel in orphans:
            (target / rel).parent.mkdir(parents=True, exist_ok=True)
            os.rename(path / rel, target / rel)
            moved.append(target / rel)
        for folder in {p.parent for p in moved} | {path / f for f in RECORDED}:
            fsync_dir(folder)
    except OSError as exc:
        raise ExperimentError(
            f"{path}: cannot move {orphans[len(moved)] if len(moved) < len(orphans) else ''} "
            f"to {target} ({one_line(exc)}); {len(moved)} of {len(orphans)} moved"
        ) from exc
    return moved

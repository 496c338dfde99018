"""One step at a time: the lock of an experiment store, and the leftovers of killed inits.

A step holds an exclusive, non-blocking ``flock`` on the store folder itself
(:func:`exclusive`), so there is no lock file a user could delete; the kernel
releases it when the process ends, however it ends. This module imports
nothing heavy: ``ilc-opt step`` takes the lock before NumPy is loaded.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
from collections.abc import Iterator
from pathlib import Path

from ilc_opt._imports import one_line
from ilc_opt.errors import ExperimentError

__all__ = [
    "check_held",
    "exclusive",
    "flock",
    "held_folder",
    "holds_lock",
    "open_folder",
    "remove_stale_staging",
]

_HELD: dict[str, int] = {}  # store folder (real path) -> the fd whose flock this process holds


def flock(fd: int, blocking: bool) -> bool:
    """Lock ``fd`` exclusively; False when another process holds it (non-blocking)."""
    import fcntl

    try:
        fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
    except BlockingIOError:
        return False
    return True


def open_folder(path: Path) -> int:
    """A folder opened for reading (a file descriptor to ``flock``)."""
    return os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))


@contextlib.contextmanager
def exclusive(path: str | os.PathLike) -> Iterator[None]:
    """Hold the lock of the store ``path``: a non-blocking ``flock`` on the folder itself.

    Re-entrant within a process. Nothing is written, so a read-only store can
    be locked; the lock disappears with the process that holds it.

    Parameters
    ----------
    path : str or os.PathLike
        The store folder.

    Raises
    ------
    ExperimentError
        ``another step is running on EXP`` when another process holds it, or
        when the folder cannot be opened.
    """
    path = Path(path)
    key = os.path.realpath(path)
    if key in _HELD or os.name != "posix":  # re-entered; Windows: no flock
        yield
        return
    try:
        fd = open_folder(path)
    except (FileNotFoundError, NotADirectoryError):
        raise ExperimentError(
            f"{path}: expected an experiment store folder, found none; make one with "
            f"`ilc-opt init {path} --config experiment.toml`"
        ) from None
    except OSError as exc:
        raise ExperimentError(
            f"{path}: cannot open the store to lock it ({one_line(exc)})"
        ) from None
    try:
        try:
            free = flock(fd, blocking=False)
        except OSError as exc:
            raise ExperimentError(f"{path}: cannot lock the store ({one_line(exc)})") from None
        if not free:
            raise ExperimentError(f"another step is running on {path}; this one changed nothing")
        _HELD[key] = fd
        try:
            yield
        finally:
            del _HELD[key]
    finally:
        os.close(fd)  # releases the flock


def holds_lock(path: str | os.PathLike) -> bool:
    """Whether this process holds the lock of the store ``path`` (always True off POSIX)."""
    return os.name != "posix" or os.path.realpath(path) in _HELD


def held_folder(path: str | os.PathLike) -> int | None:
    """The open folder whose lock this process holds for the store ``path`` (None off POSIX).

    A commit writes through it (``dir_fd``), so its files land in the folder
    that was locked and checked, even if ``path`` was replaced meanwhile.
    """
    return _HELD.get(os.path.realpath(path))


def check_held(path: Path, fd: int | None, written: bool) -> None:
    """Refuse unless the store's ``path`` still names the locked folder ``fd`` (a commit's check).

    Parameters
    ----------
    path : pathlib.Path
        The store.
    fd : int or None
        The locked folder (:func:`held_folder`); None: nothing to check.
    written : bool
        Whether the commit has written through ``fd`` already (for the message).
    """
    if fd is None:
        return
    try:
        now, held = os.stat(path), os.fstat(fd)
        same = (now.st_dev, now.st_ino) == (held.st_dev, held.st_ino)
    except OSError:
        same = False
    if same:
        return
    if not written:
        raise ExperimentError(
            f"{path}: replaced by another folder since this step locked it (moved, "
            f"copied back?); nothing recorded, run the step again"
        )
    try:
        where = os.readlink(f"/proc/self/fd/{fd}")
    except OSError:
        where = "a folder that is no longer there"
    raise ExperimentError(
        f"{path}: replaced by another folder while this step committed; its trial "
        f"went to the folder it had locked ({where}), {path} is unchanged: run the "
        f"step again"
    )


def remove_stale_staging(parent: Path, name: str) -> list[Path]:
    """Delete the staging folders ``.NAME.init-XXXXXXXX`` of killed inits of the store ``name``.

    A staging folder is stale when nobody holds its lock (its init died); one
    being built is locked and kept. Only folders of this user are touched.

    Parameters
    ----------
    parent : pathlib.Path
        The folder that holds (or will hold) the store.
    name : str
        The store folder's name.

    Returns
    -------
    list of pathlib.Path
        The folders removed.
    """
    if os.name != "posix":  # pragma: no cover - no flock to tell stale from busy
        return []
    pattern = re.compile(rf"\.{re.escape(name)}\.init-[0-9a-f]{{8}}")
    removed = []
    with contextlib.suppress(OSError):
        entries = [e for e in os.scandir(parent) if pattern.fullmatch(e.name)]
        for entry in entries:
            if not entry.is_dir(follow_symlinks=False) or entry.stat().st_uid != os.getuid():
                continue
            try:
                fd = open_folder(Path(entry.path))
            except OSError:
                continue
            try:
                if flock(fd, blocking=False):
                    shutil.rmtree(entry.path, ignore_errors=True)
                    removed.append(Path(entry.path))
            except OSError:
                pass
            finally:
                os.close(fd)
    return removed

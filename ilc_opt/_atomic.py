"""Atomic file writes: a file is either its old content or its new content, never half of each.

The data go to a temporary file in the target's folder (so the rename stays on
one file system), are flushed and ``fsync``-ed, and the temporary file is
renamed over the target with :func:`os.replace` (atomic on POSIX and Windows).
On POSIX the folder is ``fsync``-ed too, so that the rename itself survives a
power cut. A process killed at any point leaves the target untouched or
complete; at worst a temporary file ``.NAME.XXXXXXXX.tmp`` remains, which
:func:`remove_temporaries` deletes.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
from pathlib import Path

__all__ = ["TEMP_SUFFIX", "fsync_dir", "remove_temporaries", "write_atomic"]

#: Suffix of the temporary files of :func:`write_atomic`.
TEMP_SUFFIX = ".tmp"
_TEMP_NAME = re.compile(r"\..+\.[0-9a-f]{8}" + re.escape(TEMP_SUFFIX))


def _temporary(path: Path) -> tuple[int, Path]:
    """Create ``.NAME.XXXXXXXX.tmp`` beside ``path``, exclusively, with the umask's mode."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    while True:
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}{TEMP_SUFFIX}")
        try:
            return os.open(tmp, flags, 0o666), tmp
        except FileExistsError:  # pragma: no cover - 32 random bits collided
            continue


def write_atomic(path: str | os.PathLike, data: bytes) -> Path:
    """Replace ``path`` by ``data`` atomically (see the module docstring).

    Parameters
    ----------
    path : str or os.PathLike
        The file to write; its folder must exist.
    data : bytes
        The new content.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    path = Path(path)
    fd, tmp = _temporary(path)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    fsync_dir(path.parent)
    return path


def fsync_dir(folder: str | os.PathLike) -> None:
    """Flush a folder's entries (renames, new files) to disk; a no-op where unsupported.

    Parameters
    ----------
    folder : str or os.PathLike
        The folder.
    """
    if os.name != "posix":  # pragma: no cover - Windows cannot open folders
        return
    fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def remove_temporaries(folder: str | os.PathLike) -> list[Path]:
    """Delete the temporary files that :func:`write_atomic` left in ``folder`` when killed.

    Parameters
    ----------
    folder : str or os.PathLike
        The folder to clean (not recursive).

    Returns
    -------
    list of pathlib.Path
        The files removed.
    """
    removed = []
    for entry in Path(folder).glob(f".*{TEMP_SUFFIX}"):
        if _TEMP_NAME.fullmatch(entry.name) and entry.is_file():
            with contextlib.suppress(OSError):
                entry.unlink()
                removed.append(entry)
    return removed

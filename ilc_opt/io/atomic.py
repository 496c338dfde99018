"""Safe file I/O: atomic writes (old content or new, never half of each) and bounded reads.

The data go to a temporary file in the target's folder (so the rename stays on
one file system), are flushed and ``fsync``-ed, and the temporary file is
renamed over the target with :func:`os.replace` (atomic on POSIX and Windows).
On POSIX the folder is ``fsync``-ed too, so that the rename itself survives a
power cut. A process killed at any point leaves the target untouched or
complete; at worst a temporary file ``.NAME.XXXXXXXX.tmp`` remains, which
:func:`remove_temporaries` deletes for the writer that owns the target.

:func:`read_bounded` reads a file only when it is a regular file no larger
than a limit: a FIFO, a device (``/dev/zero``) or a huge file is refused from
its ``fstat``, before any byte is read, in constant memory.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
import stat
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import BinaryIO

from ilc_opt.errors import FileFormatError

__all__ = [
    "TEMP_SUFFIX",
    "check_regular",
    "fsync_dir",
    "read_bounded",
    "remove_temporaries",
    "write_atomic",
]

#: Suffix of the temporary files of :func:`write_atomic`.
TEMP_SUFFIX = ".tmp"
_DIRECTORY = getattr(os, "O_DIRECTORY", 0)
_TEMP_NAME = re.compile(r"\..+\.[0-9a-f]{8}" + re.escape(TEMP_SUFFIX))


def _at(dir_fd: int | None) -> dict[str, int]:
    """The ``dir_fd`` keyword of an OS call: relative to an open folder, or to the cwd."""
    return {} if dir_fd is None else {"dir_fd": dir_fd}


def _temporary(path: Path, dir_fd: int | None = None) -> tuple[int, Path]:
    """Create ``.NAME.XXXXXXXX.tmp`` beside ``path``, exclusively, with the umask's mode."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    while True:
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}{TEMP_SUFFIX}")
        try:
            return os.open(tmp, flags, 0o666, **_at(dir_fd)), tmp
        except FileExistsError:  # pragma: no cover - 32 random bits collided
            continue


def write_atomic(
    path: str | os.PathLike,
    data: bytes | Callable[[BinaryIO], object],
    *,
    dir_fd: int | None = None,
    durable: bool = True,
) -> Path:
    """Replace ``path`` by ``data`` atomically (see the module docstring).

    Parameters
    ----------
    path : str or os.PathLike
        The file to write; its folder must exist.
    data : bytes or callable
        The new content, or ``write(fh)`` that writes it to the binary file
        ``fh`` (a large content then never sits in memory twice).
    dir_fd : int, optional
        An open folder ``path`` is relative to: the file is written there
        even if that folder is renamed or replaced meanwhile.
    durable : bool
        ``fsync`` the file and its folder (default). Without, the file is
        still old or new after a killed process, but a power cut may lose it.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    OSError
        When the file cannot be written, renamed or flushed to disk (its
        folder included); ``path`` is then untouched, or complete if only the
        folder's flush failed.
    """
    path = Path(path)
    fd, tmp = _temporary(path, dir_fd)
    try:
        with os.fdopen(fd, "wb") as fh:
            if callable(data):
                data(fh)
            else:
                fh.write(data)
            fh.flush()
            if durable:
                os.fsync(fh.fileno())
        os.replace(tmp, path, src_dir_fd=dir_fd, dst_dir_fd=dir_fd)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp, **_at(dir_fd))
        raise
    if durable:
        fsync_dir(path.parent, dir_fd=dir_fd)
    return path


def fsync_dir(folder: str | os.PathLike, *, dir_fd: int | None = None) -> None:
    """Flush a folder's entries (renames, new files) to disk; a no-op where unsupported.

    Parameters
    ----------
    folder : str or os.PathLike
        The folder.
    dir_fd : int, optional
        An open folder ``folder`` is relative to.
    """
    if os.name != "posix":  # pragma: no cover - Windows cannot open folders
        return
    fd = os.open(folder, os.O_RDONLY | _DIRECTORY, **_at(dir_fd))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def remove_temporaries(
    folder: str | os.PathLike, targets: Iterable[str] | None = None, *, dir_fd: int | None = None
) -> list[Path]:
    """Delete the temporary files that :func:`write_atomic` left in ``folder`` when killed.

    Only the caller knows whose temporaries are stale: pass ``targets`` so that
    a writer removes the leftovers of its own files and never the temporary
    file another process is writing right now (a figure beside a store).

    Parameters
    ----------
    folder : str or os.PathLike
        The folder to clean (not recursive).
    targets : iterable of str, optional
        Remove only the temporaries of these file names; all when ``None``
        (a folder only one writer at a time writes to).
    dir_fd : int, optional
        An open folder ``folder`` is relative to.

    Returns
    -------
    list of pathlib.Path
        The files removed.
    """
    names = None if targets is None else {f".{name}." for name in targets}
    fd = None if dir_fd is None else os.open(folder, os.O_RDONLY | _DIRECTORY, dir_fd=dir_fd)
    removed = []
    try:
        with os.scandir(Path(folder) if fd is None else fd) as entries:
            for entry in entries:
                name = entry.name
                mine = names is None or name[: -len(TEMP_SUFFIX) - 8] in names
                if mine and _TEMP_NAME.fullmatch(name) and entry.is_file():
                    with contextlib.suppress(OSError):
                        os.unlink(entry.path if fd is None else name, **_at(fd))
                        removed.append(Path(folder) / name)
    finally:
        if fd is not None:
            os.close(fd)
    return removed


def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISDIR, "folder"),
        (stat.S_ISFIFO, "FIFO (named pipe)"),
        (stat.S_ISCHR, "character device"),
        (stat.S_ISBLK, "block device"),
        (stat.S_ISSOCK, "socket"),
    ):
        if test(mode):
            return name
    return "special file"  # pragma: no cover - every POSIX kind is named above


def _open_regular(
    path: str | os.PathLike, what: str, dir_fd: int | None = None
) -> tuple[int, os.stat_result]:
    """``path`` opened without blocking, refused (and closed) unless it is a regular file."""
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0)
    fd = os.open(path, flags, **_at(dir_fd))
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode):
        os.close(fd)
        raise FileFormatError(
            f"{path}: expected {what} as a regular file, got a {_kind(info.st_mode)}"
        )
    return fd, info


def check_regular(path: str | os.PathLike, what: str = "file") -> None:
    """Refuse ``path`` unless it is a regular file, without reading it (see :func:`read_bounded`).

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    what : str
        What the file is, for messages.
    """
    os.close(_open_regular(path, what)[0])


def read_bounded(
    path: str | os.PathLike, max_bytes: int, what: str = "file", *, dir_fd: int | None = None
) -> bytes:
    """The bytes of ``path``, refused unless it is a regular file of at most ``max_bytes``.

    The file is opened without blocking (a FIFO with no writer does not hang)
    and checked with ``fstat`` before anything is read; a file that grows
    past the limit while it is read is refused as well. Memory stays below
    ``max_bytes`` plus one read buffer whatever the file is.

    Parameters
    ----------
    path : str or os.PathLike
        The file (symbolic links are followed).
    max_bytes : int
        The largest accepted size.
    what : str
        What the file is, for messages (``"the log"``).
    dir_fd : int, optional
        An open folder ``path`` is relative to.

    Returns
    -------
    bytes

    Raises
    ------
    FileFormatError
        When ``path`` is not a regular file or is larger than ``max_bytes``.
    OSError
        When it cannot be opened or read (missing, no permission).
    """
    fd, info = _open_regular(path, what, dir_fd)
    try:
        size = info.st_size
        chunks, total = [], 0
        while size <= max_bytes and (chunk := os.read(fd, min(1 << 20, max_bytes + 1 - total))):
            chunks.append(chunk)
            total += len(chunk)
            size = max(size, total)  # a file that grows while it is read
        if size > max_bytes:
            raise FileFormatError(
                f"{path}: expected {what} of at most {max_bytes} bytes, got {size} bytes"
                f"{' or more' if size == total else ''}; refused"
            )
        return b"".join(chunks)
    finally:
        os.close(fd)

"""A bounded cache of files on disk, shared by the processes of one user, that never serves a
damaged file.

An entry is two files in the cache folder: the data, ``KEY-DIGEST.SUFFIX``, named for the
SHA-256 ``DIGEST`` of its bytes, and the sidecar ``KEY.sha256``, which holds ``DIGEST``.
:meth:`DiskCache.get` reads the sidecar, hashes the data and hands the data's path out only
when the two agree; a data file that does not match is refused: deleted, never handed out,
so that the caller rebuilds it. Both files are written by
:func:`~ilc_opt.io.atomic.write_atomic` (a temporary file in the same folder, renamed over the
target), data first, so a process killed mid-write leaves the old entry or the new one, never
half a file. They are not ``fsync``-ed: a power cut may lose an entry or leave garbage under a
name, and the digest refuses the garbage.

Two processes that store the same key at once each write a data file named for its own bytes
and then the sidecar, so whichever sidecar lands last names a complete file of its own
digest: the entry is valid in every interleaving. The loser's data file is never read again
and is the first to go when the cache is over its budget.

The cache is bounded: after each store the data files are summed and, while they exceed
``max_bytes``, the least recently used (oldest modification time; :meth:`DiskCache.get`
touches the files it hands out) are deleted with their sidecars. Temporary files left for
more than :data:`STALE_SECONDS` by killed writers are removed on the way.

:func:`user_cache_dir` is where the toolkit keeps such caches: ``$ILC_OPT_CACHE`` when set,
else ``$XDG_CACHE_HOME/ilc-opt``, else the platform's cache folder (``~/.cache/ilc-opt`` on
Linux, ``~/Library/Caches/ilc-opt`` on macOS, ``%LOCALAPPDATA%\\ilc-opt\\Cache`` on Windows).
Deleting that folder clears every cache.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import sys
import time
from collections import Counter
from pathlib import Path

from ilc_opt.io.atomic import TEMP_SUFFIX, read_bounded, write_atomic

__all__ = ["ENV", "STALE_SECONDS", "STATS", "DiskCache", "user_cache_dir"]

#: The environment variable naming the cache folder (overrides every default).
ENV = "ILC_OPT_CACHE"
#: Seconds after which a temporary file in a cache folder is taken as left by a killed writer.
STALE_SECONDS = 3600.0
#: Counts of every :class:`DiskCache` of the process: ``hit``, ``miss``, ``refused``
#: (a data file whose digest did not match, deleted), ``stored`` and ``evicted``.
STATS: Counter[str] = Counter()

_KEY = re.compile(r"[0-9a-z_]{1,64}")
_DIGEST = re.compile(r"[0-9a-f]{64}")
_SIDECAR = ".sha256"


def user_cache_dir() -> Path:
    """The folder of ilc-opt's caches (module docstring); not created here."""
    if os.environ.get(ENV):
        return Path(os.environ[ENV]).expanduser()
    if os.environ.get("XDG_CACHE_HOME"):
        return Path(os.environ["XDG_CACHE_HOME"]).expanduser() / "ilc-opt"
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Caches" / "ilc-opt"
    if os.name == "nt" and os.environ.get("LOCALAPPDATA"):
        return Path(os.environ["LOCALAPPDATA"]) / "ilc-opt" / "Cache"
    return Path.home() / ".cache" / "ilc-opt"


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _unlink(path: Path) -> bool:
    try:
        path.unlink()
    except OSError:  # gone already (another process), or not ours to remove
        return False
    return True


class DiskCache:
    """Digest-checked files under keys in one folder, least recently used evicted.

    Parameters
    ----------
    folder : path-like
        The cache folder; created (mode ``0o700``) by the first :meth:`put`.
    suffix : str
        The data files' suffix (``".so"``).
    max_bytes : int
        The data files kept, in bytes, at most (the newest entry is kept whatever its size).

    Notes
    -----
    Keys are 1 to 64 characters of ``[0-9a-z_]`` (a hex digest, typically).
    """

    def __init__(self, folder: str | os.PathLike, suffix: str, max_bytes: int) -> None:
        self.folder, self.suffix, self.max_bytes = Path(folder), suffix, int(max_bytes)

    def _sidecar(self, key: str) -> Path:
        if not _KEY.fullmatch(key):
            raise ValueError(f"DiskCache: expected a key of [0-9a-z_]{{1,64}}, got {key!r}")
        return self.folder / f"{key}{_SIDECAR}"

    def _data(self, key: str, digest: str) -> Path:
        return self.folder / f"{key}-{digest}{self.suffix}"

    def has(self, key: str) -> bool:
        """Whether ``key`` has an entry (its sidecar exists; nothing is read or checked)."""
        return self._sidecar(key).is_file()

    def get(self, key: str) -> Path | None:
        """The data file of ``key`` after its digest was checked, touched as just used; ``None``
        when there is none or it was refused (deleted: its digest did not match)."""
        sidecar = self._sidecar(key)
        try:
            digest = read_bounded(sidecar, 64, "a digest").decode("ascii", "replace")
        except (FileNotFoundError, NotADirectoryError):
            STATS["miss"] += 1
            return None
        except (OSError, ValueError):  # not a regular file of at most 64 bytes
            digest = ""
        data = self._data(key, digest) if _DIGEST.fullmatch(digest) else None
        try:
            ok = data is not None and _sha256(read_bounded(data, self._largest())) == digest
        except FileNotFoundError:  # evicted meanwhile: the sidecar names nothing
            STATS["miss"] += 1
            self._drop_sidecar(sidecar, digest)
            return None
        except (OSError, ValueError):
            ok = False
        if not ok:
            STATS["refused"] += 1
            if data is not None:
                _unlink(data)
            self._drop_sidecar(sidecar, digest)
            return None
        with contextlib.suppress(OSError):
            os.utime(data)
        STATS["hit"] += 1
        return data

    def _largest(self) -> int:
        return max(self.max_bytes, 1 << 30)

    def _drop_sidecar(self, sidecar: Path, digest: str) -> None:
        """Remove ``sidecar`` if it still names ``digest`` (not a newer entry written meanwhile;
        an unreadable one always)."""
        try:
            current = read_bounded(sidecar, 64).decode("ascii", "replace")
        except FileNotFoundError:
            return
        except (OSError, ValueError):
            current = digest
        if current == digest:
            _unlink(sidecar)

    def put(self, key: str, data: bytes) -> Path:
        """Store ``data`` under ``key`` (module docstring), evict to the budget, return the path.

        Raises
        ------
        OSError
            When the folder or a file cannot be written (the cache is then unchanged).
        """
        sidecar = self._sidecar(key)
        self.folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        digest = _sha256(data)
        path = self._data(key, digest)
        write_atomic(path, data, durable=False)
        write_atomic(sidecar, digest.encode("ascii"), durable=False)
        STATS["stored"] += 1
        self.evict(keep=path)
        return path

    def entries(self) -> list[Path]:
        """The data files, least recently used first."""
        found = []
        with contextlib.suppress(FileNotFoundError), os.scandir(self.folder) as it:
            for entry in it:
                if entry.name.endswith(self.suffix) and not entry.name.startswith("."):
                    with contextlib.suppress(OSError):
                        found.append((entry.stat().st_mtime_ns, entry.name, Path(entry.path)))
        return [path for *_, path in sorted(found)]

    def evict(self, keep: Path | None = None) -> list[Path]:
        """Delete the least recently used data files (and their sidecars) beyond the budget,
        never ``keep``, and stale temporary files; return the data files deleted."""
        self._remove_stale()
        sizes = {}
        for path in self.entries():
            with contextlib.suppress(OSError):
                sizes[path] = path.stat().st_size
        total, removed = sum(sizes.values()), []
        for path, size in sizes.items():
            if total <= self.max_bytes:
                break
            if path == keep or not _unlink(path):
                continue
            total -= size
            removed.append(path)
            key, _, digest = path.name[: -len(self.suffix)].rpartition("-")
            self._drop_sidecar(self.folder / f"{key}{_SIDECAR}", digest)
        STATS["evicted"] += len(removed)
        return removed

    def _remove_stale(self) -> None:
        now = time.time()
        with contextlib.suppress(FileNotFoundError), os.scandir(self.folder) as it:
            for entry in it:
                if entry.name.startswith(".") and entry.name.endswith(TEMP_SUFFIX):
                    with contextlib.suppress(OSError):
                        if now - entry.stat().st_mtime > STALE_SECONDS:
                            os.unlink(entry.path)

    def clear(self) -> None:
        """Delete every entry and temporary file of this cache (the folder stays)."""
        with contextlib.suppress(FileNotFoundError), os.scandir(self.folder) as it:
            for entry in it:
                name = entry.name
                if name.endswith((self.suffix, _SIDECAR, TEMP_SUFFIX)):
                    _unlink(Path(entry.path))

"""The digest-checked disk cache: round trip, refusals, eviction, crashes and concurrent writers.

Every expectation is on the files themselves: the bytes handed out are compared with the
bytes stored, a refused file is looked for on disk, eviction order is set by explicit
modification times (no sleeps, no clock resolution assumed).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from ilc_opt.io import atomic, cache
from ilc_opt.io.cache import STATS, DiskCache, user_cache_dir

KEY = "0123abcd"


@pytest.fixture
def store(tmp_path) -> DiskCache:
    return DiskCache(tmp_path / "c", ".so", max_bytes=10_000)


def test_an_entry_comes_back_byte_for_byte(store):
    assert store.get(KEY) is None and not store.has(KEY)
    data = os.urandom(3000)
    path = store.put(KEY, data)
    assert store.has(KEY) and path.name == f"{KEY}-{hashlib.sha256(data).hexdigest()}.so"
    got = store.get(KEY)
    assert got == path and got.read_bytes() == data
    sidecar = store.folder / f"{KEY}.sha256"
    assert sidecar.read_text() == hashlib.sha256(data).hexdigest()
    assert sorted(p.name for p in store.folder.iterdir()) == sorted([path.name, sidecar.name])


def test_a_changed_byte_is_refused_and_deleted(store):
    data = os.urandom(3000)
    path = store.put(KEY, data)
    flipped = bytearray(data)
    flipped[1234] ^= 0x01
    path.write_bytes(bytes(flipped))
    refused = STATS["refused"]
    assert store.get(KEY) is None
    assert STATS["refused"] == refused + 1
    assert not path.exists() and not store.has(KEY)  # never handed out again
    assert store.put(KEY, data) == path and store.get(KEY).read_bytes() == data


@pytest.mark.parametrize("sidecar", [b"", b"zz" * 32, b"0" * 64, b"a" * 65])
def test_a_bad_or_dangling_sidecar_is_no_entry(store, sidecar):
    store.folder.mkdir()
    (store.folder / f"{KEY}.sha256").write_bytes(sidecar)
    assert store.get(KEY) is None
    assert not (store.folder / f"{KEY}.sha256").exists()


def test_a_truncated_file_under_its_name_is_refused(store):
    """What a power cut may leave (the writes are not fsync-ed): the digest refuses it."""
    data = os.urandom(5000)
    path = store.put(KEY, data)
    path.write_bytes(data[:2000])
    assert store.get(KEY) is None and not path.exists()


def test_keys_are_checked(store):
    with pytest.raises(ValueError, match="key"):
        store.get("../etc")


def _aged(path: Path, t: float) -> None:
    os.utime(path, (t, t))


def test_the_least_recently_used_entries_are_evicted(tmp_path):
    store = DiskCache(tmp_path / "c", ".so", max_bytes=2500)
    t0 = 1_600_000_000.0
    a = store.put("a", b"a" * 1000)
    _aged(a, t0)
    b = store.put("b", b"b" * 1000)
    _aged(b, t0 + 10)
    assert store.get("a") == a  # used now: newer than b
    assert a.stat().st_mtime > t0 + 10
    c = store.put("c", b"c" * 1000)  # 3000 bytes > 2500: the least recently used goes
    assert sorted(p.name for p in store.entries()) == sorted([a.name, c.name])
    assert not b.exists() and not store.has("b") and store.get("b") is None
    assert store.get("a").read_bytes() == b"a" * 1000
    assert store.get("c").read_bytes() == b"c" * 1000


def test_the_newest_entry_stays_whatever_its_size(tmp_path):
    store = DiskCache(tmp_path / "c", ".so", max_bytes=10)
    store.put("a", b"a" * 100)
    big = store.put("b", b"b" * 100)
    assert store.entries() == [big] and not store.has("a")


def test_a_writer_killed_mid_write_leaves_the_old_entry(store, monkeypatch):
    old = store.put(KEY, b"old" * 100)
    real = os.replace

    def killed(src, dst, **kw):  # the process dies after writing, before renaming
        raise KeyboardInterrupt

    monkeypatch.setattr(atomic.os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        store.put(KEY, b"new" * 100)
    monkeypatch.setattr(atomic.os, "replace", real)
    assert store.get(KEY) == old and old.read_bytes() == b"old" * 100
    assert sorted(p.name for p in store.folder.iterdir()) == sorted([old.name, f"{KEY}.sha256"])


def test_stale_temporaries_are_removed_and_fresh_ones_kept(store, monkeypatch):
    store.put(KEY, b"x")
    stale = store.folder / f".{KEY}-ab.so.0a1b2c3d.tmp"
    fresh = store.folder / f".{KEY}-cd.so.0a1b2c3e.tmp"  # another process writing it now
    for path in (stale, fresh):
        path.write_bytes(b"half a lib")
    _aged(stale, stale.stat().st_mtime - cache.STALE_SECONDS - 10)
    store.put("other", b"y")
    assert not stale.exists() and fresh.exists()


def test_clear_removes_every_entry(store):
    store.put("a", b"a")
    store.put("b", b"b")
    store.clear()
    assert list(store.folder.iterdir()) == []


WRITER = textwrap.dedent(
    """
    import os, sys, time
    from pathlib import Path
    from ilc_opt.io.cache import DiskCache
    folder, me, other = Path(sys.argv[1]), sys.argv[2], sys.argv[3]
    store = DiskCache(folder, ".so", max_bytes=1 << 20)
    (folder.parent / me).touch()
    while not (folder.parent / other).exists():  # both start writing together
        time.sleep(0.001)
    data = me.encode() * 5000
    for _ in range(200):
        store.put("shared", data)
        got = store.get("shared")
        assert got is None or got.read_bytes() in (data, other.encode() * 5000), got
    """
)


def test_two_processes_writing_one_key_at_once_leave_a_valid_entry(tmp_path):
    folder = tmp_path / "c"
    procs = [
        subprocess.Popen([sys.executable, "-c", WRITER, str(folder), me, other])
        for me, other in (("p1", "p2"), ("p2", "p1"))
    ]
    assert [p.wait(timeout=120) for p in procs] == [0, 0]
    store = DiskCache(folder, ".so", max_bytes=1 << 20)
    got = store.get("shared")
    assert got is not None and got.read_bytes() in (b"p1" * 5000, b"p2" * 5000)
    assert not [p for p in folder.iterdir() if p.name.startswith(".")]  # no temporary left


def test_the_cache_folder_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("ILC_OPT_CACHE", str(tmp_path / "mine"))
    assert user_cache_dir() == tmp_path / "mine"
    monkeypatch.delenv("ILC_OPT_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert user_cache_dir() == tmp_path / "xdg" / "ilc-opt"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    if sys.platform.startswith("linux"):
        assert user_cache_dir() == tmp_path / "home" / ".cache" / "ilc-opt"

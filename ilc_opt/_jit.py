"""Per-sample CasADi steps run over trials of any length in fixed-size compiled chunks.

A *step* is a CasADi function of one sample, ``(s, a_1, ..., a_k) -> (s_next,
b_1, ..., b_l)`` (a recursion, carried state ``s``) or ``(a_1, ...) -> (b_1,
...)`` (a map). :class:`Chunked` runs it over ``N`` samples with one CasADi
``mapaccum`` (or ``map``) of a fixed :data:`CHUNK` samples (compiled; at most
:data:`INTERPRETED_CHUNK` interpreted), built once per step whatever ``N``, and
called ``ceil(N / CHUNK)`` times; the last call is
padded with zeros and its padding dropped. Memory is O(N) for the signals and
O(CHUNK) for CasADi; no function of the full trial length is ever built.

Signals are passed time-major, ``(N, k)`` C-contiguous numpy arrays: row
``t`` is sample ``t``, which is CasADi's column-major ``(k, N)`` layout, so
each chunk reads and writes numpy memory in place through
``Function.buffer`` (no ``DM`` copies).

The chunk is compiled to C (CasADi's code generator, then the system C compiler with
:data:`FLAGS`: no fused multiply-adds, so the compiled chunk does the interpreter's
operations in the interpreter's order) once the step has run more than
:data:`COMPILE_AFTER` samples in the process, or from its first call when this machine
compiled it before (below), when a compiler exists and the environment variable
``ILC_OPT_JIT`` is not ``0``; otherwise, or when the compile fails, CasADi's
interpreter runs it. Compiled chunks are cached per (step, chunk size, compiled or not)
in the process, under a lock, so equal steps built by different objects share one
compile; objects holding a :class:`Chunked` pickle (only the step travels, the cache is
rebuilt where it is unpickled).

**On disk.** Every compiled library is also kept in ``jit/`` of the user's cache folder
(:func:`~ilc_opt.io.cache.user_cache_dir`: ``$ILC_OPT_CACHE``, else
``$XDG_CACHE_HOME/ilc-opt``, else ``~/.cache/ilc-opt`` on Linux), a
:class:`~ilc_opt.io.cache.DiskCache` of at most :data:`DISK_BYTES`: written atomically,
its SHA-256 checked before it is loaded (a file that does not match is deleted and the
step compiled again), least recently used evicted. The key is the SHA-256 of the
serialised step (the exact CasADi expression graph, constants included), the chunk's
kind and size, the flags, CasADi's version, the compiler (path, size and date of its
driver), the platform and, for ``-march=native``, the processor. A second process (a new
``ilc-opt step``, a notebook kernel, a test worker) then loads the library (about a
millisecond) instead of compiling it. ``ILC_OPT_JIT=0`` reads and writes nothing there;
deleting the folder (``rm -r ~/.cache/ilc-opt/jit``) clears it. :data:`STATS` counts
compiles and loads (the cache's own counts are :data:`ilc_opt.io.cache.STATS`).
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import platform
import shutil
import subprocess
import tempfile
import threading
import time
from collections import Counter, OrderedDict
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ilc_opt.errors import DimensionError
from ilc_opt.io.cache import DiskCache, user_cache_dir

#: Samples per compiled chunk.
CHUNK = 500
#: Samples per interpreted chunk, at most. CasADi (3.7) builds a ``mapaccum`` of fewer
#: than 100 calls in about 2 ms and one of 100 to 500 in about 14 ms; interpreted, both
#: run a sample in the same time. Norm-optimal ILC's first update at N = 2000 (three
#: steps, none compiled) went from 109 to 83 ms.
INTERPRETED_CHUNK = 99
#: A step is compiled once it has run (counting the call about to run) more than this
#: many samples in the process. Measured break-even on the Hummingbird closed loop
#: (15 states): a linear sweep step compiles in 0.25-0.6 s and then saves 2.3 µs a
#: sample (2.4 against 0.1), the Riccati step in 1.2-1.8 s and saves 15 µs a sample;
#: both pay off after about 100 000 samples. Short trials of many different models are
#: never compiled. A step this machine compiled before (the disk cache) is loaded
#: from its first call whatever its samples.
COMPILE_AFTER = 100_000
#: Compiled chunks kept per process (least recently used dropped first).
CACHE_SIZE = 128
#: Bytes of compiled libraries kept in the disk cache (least recently used deleted first).
#: A chunk of the Hummingbird closed loop's steps (15 states) is 50 to 110 kB.
DISK_BYTES = 256 * 2**20

#: C compiler flags: no fused multiply-adds, so compiled and interpreted chunks agree.
#: ``-O2``: the closed-loop RK4 step of the Hummingbird bench ran at 8.5 µs a sample
#: against 13.5 µs for ``-Os`` (same compile time); the Riccati step compiles in 1.5 s
#: (1.2 s for ``-Os``, 0.7 s for ``-O0``, which runs it 3 times slower).
FLAGS = ("-O2", "-ffp-contract=off")
#: Tried first, with :data:`FLAGS`: code for this machine's instruction set (the chunk is
#: compiled where it runs). Without contraction or fast-math the operations and their
#: order are the interpreter's still. The interior-point factorisation step of the
#: constrained laws ran 13 % faster (45.6 against 52.4 ms a sweep of 10 000 stages). A
#: compiler that refuses the flag compiles with :data:`FLAGS` alone.
NATIVE = ("-march=native",)
#: Compiles (``"compiled"``) and loads from the disk cache (``"loaded"``) in this process.
STATS: Counter[str] = Counter()

_LOCK = threading.Lock()
_CHUNKS: OrderedDict[tuple, ca.Function] = OrderedDict()
_SAMPLES: dict[str, int] = {}
_LOG = logging.getLogger("ilc_opt.jit")
_SUFFIX = ".dll" if os.name == "nt" else ".so"


def clear_cache() -> None:
    """Forget every chunk built in this process and every sample count (the disk cache stays)."""
    with _LOCK:
        _CHUNKS.clear()
        _SAMPLES.clear()


def _enabled() -> bool:
    return os.environ.get("ILC_OPT_JIT", "1") != "0"


def compiler_available() -> bool:
    """``True`` when a C compiler is on the PATH and ``ILC_OPT_JIT`` is not ``0``."""
    return _enabled() and _compiler() is not None


def _compiler() -> str | None:
    """The C compiler run: ``gcc`` (CasADi's shell compiler's default), else ``cc``."""
    return shutil.which("gcc") or shutil.which("cc")


def disk_cache() -> DiskCache | None:
    """The disk cache of compiled chunks (module docstring); ``None`` with ``ILC_OPT_JIT=0``."""
    if not _enabled():
        return None
    return DiskCache(user_cache_dir() / "jit", _SUFFIX, DISK_BYTES)


@functools.lru_cache(maxsize=8)
def _toolchain(compiler: str | None) -> str:
    """What besides the step decides the compiled code: CasADi, the compiler, the machine."""
    parts = [ca.CasadiMeta.version(), ca.CasadiMeta.git_revision(), platform.system()]
    parts += [platform.machine(), _processor()]
    if compiler is not None:
        real = os.path.realpath(compiler)
        info = os.stat(real)
        parts += [real, str(info.st_size), str(info.st_mtime_ns)]
    return "\n".join(parts)


def _processor() -> str:
    """The processor's model and features (``-march=native`` compiles for them)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            text = fh.read(1 << 16)
    except OSError:
        return platform.processor()
    keys = ("vendor_id", "model name", "flags", "Features", "CPU part")
    block = text.split("\n\n", 1)[0]  # the first processor
    return "\n".join(line for line in block.splitlines() if line.startswith(keys))


def compile_c(fn: ca.Function, key: str | None = None) -> ca.Function:
    """``fn`` compiled to C and loaded (``casadi.external``), from the disk cache if it has ``key``.

    CasADi's code generator writes the C source to a temporary folder, the
    compiler (:func:`_compiler`) builds a shared library there with
    :data:`FLAGS` and :data:`NATIVE` (or :data:`FLAGS` alone when that fails),
    which is loaded and, under ``key``, stored in :func:`disk_cache`; the
    folder is removed after, the loaded library staying in memory. A cached
    library is loaded only after its digest was checked.

    Raises
    ------
    RuntimeError
        When no compiler works (the compiler's message).
    """
    cache = disk_cache() if key is not None else None
    if cache is not None:
        path = cache.get(key)
        if path is not None:
            try:
                loaded = ca.external(fn.name(), str(path))
            except RuntimeError:  # evicted by another process meanwhile
                pass
            else:
                STATS["loaded"] += 1
                _LOG.debug("loaded %s from %s", fn.name(), path)
                return loaded
    with tempfile.TemporaryDirectory(prefix="ilc_opt_jit_", ignore_cleanup_errors=True) as folder:
        start = time.perf_counter()
        try:
            lib = _build(fn, folder, FLAGS + NATIVE)
        except RuntimeError:
            lib = _build(fn, folder, FLAGS)
        STATS["compiled"] += 1
        loaded = ca.external(fn.name(), str(lib))
        _LOG.debug("compiled %s in %.2f s", fn.name(), time.perf_counter() - start)
        if cache is not None:
            try:
                _LOG.debug("stored %s at %s", fn.name(), cache.put(key, lib.read_bytes()))
            except OSError as err:  # a read-only or full cache folder: compiled, not kept
                _LOG.debug("not stored in the disk cache: %s", err)
    return loaded


def _build(fn: ca.Function, folder: str, flags: tuple[str, ...]) -> Path:
    """The shared library of ``fn`` built in ``folder``."""
    compiler = _compiler()
    if compiler is None:
        raise RuntimeError("no C compiler (gcc or cc) on the PATH")
    gen = ca.CodeGenerator(f"{fn.name()}.c", {})
    gen.add(fn)
    source = gen.generate(os.path.join(folder, ""))
    lib = Path(folder) / f"{fn.name()}{_SUFFIX}"
    cmd = [compiler, "-fPIC", "-shared", *flags, source, "-o", str(lib)]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    except OSError as err:
        raise RuntimeError(f"{' '.join(cmd)}: {err}") from err
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {done.stderr.strip()[-2000:]}")
    return lib


class Chunked:
    """Run a per-sample step over ``N`` samples in chunks of ``chunk`` (module docstring).

    Parameters
    ----------
    step : casadi.Function
        The step. With ``recursive=True`` its first input and first output
        are the carried state ``s`` (same size); every other input and output
        is one sample's value.
    recursive : bool
        ``True``: a recursion (``mapaccum``); ``False``: a map (``map``).
    jit : bool, optional
        ``True``: compile once more than :data:`COMPILE_AFTER` samples have
        run (at once with ``compile_after=-1``); ``False``: always interpret.
        ``None`` (default): compile when :func:`compiler_available`.
    compile_after : int, optional
        Overrides :data:`COMPILE_AFTER` for this object.
    chunk : int, optional
        Samples per compiled chunk; default :data:`CHUNK` (read when the object is
        made). An interpreted chunk has at most :data:`INTERPRETED_CHUNK`.

    Attributes
    ----------
    size : int
        Samples of the chunk last prepared by :meth:`function`.
    """

    def __init__(
        self,
        step: ca.Function,
        *,
        recursive: bool = True,
        jit: bool | None = None,
        compile_after: int | None = None,
        chunk: int | None = None,
    ) -> None:
        # Dense outputs: a buffer is written with every entry, structural zeros included.
        ins = step.sx_in() if step.is_a("SXFunction") else step.mx_in()
        step = ca.Function(step.name(), ins, [ca.densify(o) for o in step.call(ins)])
        self.step, self.recursive = step, recursive
        self.chunk = CHUNK if chunk is None else int(chunk)
        self.size = min(self.chunk, INTERPRETED_CHUNK)
        self.jit = compiler_available() if jit is None else bool(jit)
        self.compile_after = COMPILE_AFTER if compile_after is None else int(compile_after)
        self._key = hashlib.sha256(step.serialize().encode()).hexdigest()
        self.n_in, self.n_out = step.n_in(), step.n_out()
        self._in_sizes = [step.numel_in(i) for i in range(self.n_in)]
        self._out_sizes = [step.numel_out(i) for i in range(self.n_out)]

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["step"] = self.step.serialize()
        state.pop("_on_disk", None)  # a fact of this machine, looked up again where unpickled
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state["step"] = ca.Function.deserialize(state["step"])
        self.__dict__.update(state)

    @property
    def compiled(self) -> bool:
        """Whether the last chunk this object ran (or prepared) was compiled C."""
        return self.__dict__.get("_compiled", False)

    def function(self, samples: int) -> ca.Function:
        """The chunk to run ``samples`` more samples with (compiled once the count calls for it);
        :attr:`size` is then its samples."""
        return self._prepared(samples)[0]

    def _prepared(self, samples: int) -> tuple[ca.Function, int]:
        """:meth:`function` and the chunk's samples, decided together under the lock."""
        with _LOCK:
            done = _SAMPLES.get(self._key, 0) + samples
            _SAMPLES[self._key] = done
            compiled = self.jit and (done > self.compile_after or self._on_disk_cache())
            fn = self._chunk(compiled)
            if compiled and fn is None:  # no working compiler or headers: interpret
                self.jit, compiled = False, False
                fn = self._chunk(False)
            self._compiled = compiled
            return fn, self.size

    def _disk_key(self, size: int) -> str:
        """The disk cache key of the compiled chunk of ``size`` samples (module docstring)."""
        kind = "mapaccum" if self.recursive else "map"
        parts = [self._key, kind, str(size), *FLAGS, *NATIVE, _toolchain(_compiler())]
        return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:40]

    def _on_disk_cache(self) -> bool:
        """Whether the disk cache holds this step's compiled chunk (looked up once per object)."""
        if "_on_disk" not in self.__dict__:
            cache = disk_cache()
            self._on_disk = cache is not None and cache.has(self._disk_key(self.chunk))
        return self._on_disk

    def _chunk(self, compiled: bool) -> ca.Function | None:
        """The cached or new chunk (``None`` when compiling fails); under the lock."""
        size = self.chunk if compiled else min(self.chunk, INTERPRETED_CHUNK)
        key = (self._key, size, compiled)
        self.size = size
        if key in _CHUNKS:
            _CHUNKS.move_to_end(key)
            return _CHUNKS[key]
        disk_key = self._disk_key(size) if compiled else None
        name = f"chunk_{disk_key[:16]}" if compiled else "chunk"  # one name per library
        if self.recursive:
            fn = self.step.mapaccum(name, size)
        else:
            fn = self.step.map(name, "serial", size, [], [])
        if compiled:
            try:
                fn = compile_c(fn, disk_key)
            except RuntimeError as err:
                _LOG.debug("interpreted: %s", err)
                return None
        _CHUNKS[key] = fn
        while len(_CHUNKS) > CACHE_SIZE:
            _CHUNKS.popitem(last=False)
        return fn

    def __call__(
        self,
        inputs: list[np.ndarray],
        N: int,
        s0: np.ndarray | None = None,
        *,
        reverse: bool = False,
        planned: int | None = None,
    ) -> list[np.ndarray]:
        """Run ``N`` samples.

        Parameters
        ----------
        inputs : list of ndarray
            One per per-sample input of the step (after ``s`` for a recursion):
            ``(N, k)`` time-major (row ``t`` is sample ``t``), or a 1-D array
            of ``k`` values held over every sample.
        N : int
            Samples.
        s0 : ndarray, optional
            The carried state before the first sample run (a recursion only).
        reverse : bool
            Run the samples ``N-1, N-2, ..., 0`` (a time-reversed recursion).
        planned : int, optional
            Samples counted towards :data:`COMPILE_AFTER` (default ``N``): a
            caller running one long recursion as several calls counts it all
            on the first.

        Returns
        -------
        list of ndarray
            One ``(N, k)`` time-major array per output; row ``t`` is the
            output of the step run on sample ``t`` (for the carried state: the
            state after that sample).
        """
        fn, C = self._prepared(N if planned is None else planned)
        first = int(self.recursive)
        outs = [np.empty((N, k)) for k in self._out_sizes]
        held, data = [], []  # data: contiguous, alive while the buffer points into it
        for a, k in zip(inputs, self._in_sizes[first:], strict=True):
            a = np.asarray(a, dtype=float)
            if a.ndim == 1:
                held.append(np.ascontiguousarray(np.broadcast_to(a, (C, k))))
            else:
                held.append(None)
                a = np.ascontiguousarray(a.reshape(len(a), k)[:N])
                if len(a) < N:  # the buffer would read past the end of the array
                    raise DimensionError(f"{self.step.name()}: {len(a)} samples of data, {N} run")
            data.append(a)
        scratch_in = [np.zeros((C, k)) for k in self._in_sizes[first:]]
        scratch_out = [np.empty((C, k)) for k in self._out_sizes]
        state = None
        if self.recursive:
            state = np.array(s0, dtype=float).reshape(-1)
        buf, run = fn.buffer()
        for start in range(0, N, C):
            size = min(C, N - start)
            rows = slice(N - start - size, N - start) if reverse else slice(start, start + size)
            direct = size == C and not reverse
            if self.recursive:
                buf.set_arg(0, memoryview(state))
            for i, a in enumerate(data):
                if held[i] is not None:
                    arg = held[i]
                elif direct:
                    arg = a[rows]
                else:
                    arg = scratch_in[i]
                    arg[:size] = a[rows][::-1] if reverse else a[rows]
                    arg[size:] = 0.0
                buf.set_arg(first + i, memoryview(arg))
            targets = [o[rows] if direct else s for o, s in zip(outs, scratch_out, strict=True)]
            for j, t in enumerate(targets):
                buf.set_res(j, memoryview(t))
            run()
            if not direct:
                for o, s in zip(outs, scratch_out, strict=True):
                    o[rows] = s[:size][::-1] if reverse else s[:size]
            if self.recursive:
                state = np.array(targets[0][size - 1])
        return outs

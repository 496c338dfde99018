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
operations in the interpreter's order and gives its numbers bit for bit) once the step
has run more than :data:`COMPILE_AFTER` samples in the process, or from its first call
when this machine compiled it before (below), when a compiler exists and the environment
variable ``ILC_OPT_JIT`` is not ``0``; otherwise, or when the compile fails, CasADi's
interpreter runs it (:mod:`ilc_opt._jit.build` compiles and loads).

**No call waits for a compile.** The compiler runs in a background thread (a process of
its own); the call that started it, and every call until it is done, runs interpreted
chunks, and switches to compiled ones at the first chunk after the library is ready.
Only ``compile_after=-1`` (compiled from the first call, as a simulated plant asks)
waits for it. A caller that knows a step will soon be run long enough starts its compile
early (:meth:`Chunked.prefetch`). A process that ends while a compile runs waits for it
at exit, so that the library reaches the disk cache. Compiled chunks are kept per (step,
chunk size, compiled or not) in the process, under a lock, so equal steps built by
different objects share one compile; objects holding a :class:`Chunked` pickle (only the
step travels, the cache is rebuilt where it is unpickled).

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

import hashlib
import logging
import os
import threading
from collections import OrderedDict
from typing import Any

import casadi as ca
import numpy as np

from ilc_opt._jit.build import FLAGS, NATIVE, STATS, SUFFIX, Build, compiler, toolchain
from ilc_opt.errors import DimensionError
from ilc_opt.io.cache import DiskCache, user_cache_dir

__all__ = [
    "CACHE_SIZE",
    "CHUNK",
    "COMPILE_AFTER",
    "DISK_BYTES",
    "FLAGS",
    "INTERPRETED_CHUNK",
    "NATIVE",
    "STATS",
    "Chunked",
    "clear_cache",
    "compiler_available",
    "disk_cache",
]

#: Samples per compiled chunk.
CHUNK = 500
#: Samples per interpreted chunk, at most. CasADi (3.7) builds a ``mapaccum`` of fewer
#: than 100 calls in about 2 ms and one of 100 to 500 in about 14 ms; interpreted, both
#: run a sample in the same time. Norm-optimal ILC's first update at N = 2000 (three
#: steps, none compiled) went from 109 to 83 ms.
INTERPRETED_CHUNK = 99
#: A step is compiled once it has run (counting the call about to run) more than this
#: many samples in the process. Measured break-even in one process on the Hummingbird
#: closed loop (15 states): a linear sweep step compiles in 0.25-0.6 s and then saves
#: 2.3 µs a sample (2.4 against 0.1), the Riccati step in 1.2-1.8 s and saves 15 µs a
#: sample; both pay off after about 100 000 samples. The compile is kept on disk and a
#: later process loads it from its first call whatever its samples, so half of that:
#: the compiling process is at most one compile behind, every later one ahead. Short
#: trials of many different models are never compiled.
COMPILE_AFTER = 50_000
#: Compiled chunks kept per process (least recently used dropped first).
CACHE_SIZE = 128
#: Bytes of compiled libraries kept in the disk cache (least recently used deleted first).
#: A chunk of the Hummingbird closed loop's steps (15 states) is 50 to 110 kB.
DISK_BYTES = 256 * 2**20

_LOCK = threading.Lock()
#: Per (step, samples, compiled): the chunk, a :class:`~ilc_opt._jit.build.Build` not yet
#: loaded (compiling, maybe in another thread), or ``None`` (the compile failed).
_CHUNKS: OrderedDict[tuple, ca.Function | Build | None] = OrderedDict()
_SAMPLES: dict[str, int] = {}
_LOG = logging.getLogger("ilc_opt.jit")


def clear_cache() -> None:
    """Forget every chunk built in this process and every sample count (the disk cache stays)."""
    with _LOCK:
        _CHUNKS.clear()
        _SAMPLES.clear()


def _enabled() -> bool:
    return os.environ.get("ILC_OPT_JIT", "1") != "0"


def compiler_available() -> bool:
    """``True`` when a C compiler is on the PATH and ``ILC_OPT_JIT`` is not ``0``."""
    return _enabled() and compiler() is not None


def disk_cache() -> DiskCache | None:
    """The disk cache of compiled chunks (module docstring); ``None`` with ``ILC_OPT_JIT=0``."""
    if not _enabled():
        return None
    return DiskCache(user_cache_dir() / "jit", SUFFIX, DISK_BYTES)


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
        ``True``: compile (in the background) once more than :data:`COMPILE_AFTER`
        samples have run, or at once and waited for with ``compile_after=-1``;
        ``False``: always interpret. ``None`` (default): compile when
        :func:`compiler_available`.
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
        """The chunk to run ``samples`` more samples with (compiled once the count calls for it,
        waiting for the compile); :attr:`size` is then its samples."""
        fn, _, pending = self._prepared(samples)
        return fn if pending is None else self._loaded(pending)[0]

    def _prepared(self, samples: int) -> tuple[ca.Function, int, Build | None]:
        """The chunk to start with, its samples, and the compiled chunk still being compiled
        in the background (``None`` when the first is the one to use)."""
        with _LOCK:
            done = _SAMPLES.get(self._key, 0) + samples
            _SAMPLES[self._key] = done
            compiled = self._wants_compiled(done)
            fn = self._entry(compiled)[1]
        pending = None
        if isinstance(fn, Build):
            if fn.cached is not None or self.compile_after < 0 or fn.start():
                fn, C = self._loaded(fn)  # cached, asked for at once, or compiled meanwhile
                return fn, C, None
            pending, compiled = fn, False
            with _LOCK:
                fn = self._entry(False)[1]
        elif fn is None:  # the compile failed
            self.jit = compiled = False
            with _LOCK:
                fn = self._entry(False)[1]
        self._compiled = compiled
        self.size = self.chunk if compiled else min(self.chunk, INTERPRETED_CHUNK)
        return fn, self.size, pending

    def _loaded(self, build: Build) -> tuple[ca.Function, int]:
        """The compiled chunk of ``build`` (waiting for its compile), or the interpreted one
        when it failed; sets :attr:`compiled` and :attr:`size`."""
        try:
            fn = build.load()
        except RuntimeError as err:  # no working compiler or headers: interpret
            _LOG.debug("%s interpreted: %s", self.step.name(), err)
            fn = None
        with _LOCK:
            key = (self._key, self.chunk, True)
            if _CHUNKS.get(key) is build:
                _CHUNKS[key] = fn
            self._compiled = fn is not None
            if fn is None:
                self.jit = False
                fn = self._entry(False)[1]
        self.size = self.chunk if self._compiled else min(self.chunk, INTERPRETED_CHUNK)
        return fn, self.size

    def prefetch(self, samples: int) -> None:
        """Start compiling, in a background thread, the chunk that a call counting ``samples``
        more samples would compile (nothing else; no sample is counted): the call then finds
        it compiled, or runs interpreted chunks until it is."""
        with _LOCK:
            if not self._wants_compiled(_SAMPLES.get(self._key, 0) + samples):
                return
            fn = self._entry(True)[1]
        if isinstance(fn, Build):
            fn.start()

    def _wants_compiled(self, done: int) -> bool:
        return self.jit and (done > self.compile_after or self._on_disk_cache())

    def _runner(self, fn: ca.Function, C: int, data: list[np.ndarray]) -> tuple:
        """``fn``'s buffer and call, the held (1-D) inputs spread over ``C`` samples, and the
        scratch rows of a partial chunk."""
        first = int(self.recursive)
        held = [
            np.ascontiguousarray(np.broadcast_to(a, (C, k))) if a.ndim == 1 else None
            for a, k in zip(data, self._in_sizes[first:], strict=True)
        ]
        scratch_in = [np.zeros((C, k)) for k in self._in_sizes[first:]]
        scratch_out = [np.empty((C, k)) for k in self._out_sizes]
        return (*fn.buffer(), held, scratch_in, scratch_out)

    def _disk_key(self, size: int) -> str:
        """The disk cache key of the compiled chunk of ``size`` samples (module docstring)."""
        kind = "mapaccum" if self.recursive else "map"
        parts = [self._key, kind, str(size), toolchain(compiler())]
        return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:40]

    def _on_disk_cache(self) -> bool:
        """Whether the disk cache holds this step's compiled chunk (looked up once per object)."""
        if "_on_disk" not in self.__dict__:
            cache = disk_cache()
            self._on_disk = cache is not None and cache.has(self._disk_key(self.chunk))
        return self._on_disk

    def _entry(self, compiled: bool) -> tuple[tuple, ca.Function | Build | None]:
        """The key and the entry of :data:`_CHUNKS` (made when missing); under the lock."""
        size = self.chunk if compiled else min(self.chunk, INTERPRETED_CHUNK)
        key = (self._key, size, compiled)
        if key in _CHUNKS:
            _CHUNKS.move_to_end(key)
            return key, _CHUNKS[key]
        disk_key = self._disk_key(size) if compiled else ""
        name = f"chunk_{disk_key[:16]}" if compiled else "chunk"  # one name per library
        if self.recursive:
            fn = self.step.mapaccum(name, size)
        else:
            fn = self.step.map(name, "serial", size, [], [])
        entry = Build(fn, disk_cache(), disk_key) if compiled else fn
        _CHUNKS[key] = entry
        while len(_CHUNKS) > CACHE_SIZE:
            _CHUNKS.popitem(last=False)
        return key, entry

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
        fn, C, pending = self._prepared(N if planned is None else planned)
        first = int(self.recursive)
        outs = [np.empty((N, k)) for k in self._out_sizes]
        data = []  # contiguous, alive while the buffer points into them
        for a, k in zip(inputs, self._in_sizes[first:], strict=True):
            a = np.asarray(a, dtype=float)
            if a.ndim > 1:
                a = np.ascontiguousarray(a.reshape(len(a), k)[:N])
                if len(a) < N:  # the buffer would read past the end of the array
                    raise DimensionError(f"{self.step.name()}: {len(a)} samples of data, {N} run")
            data.append(a)
        state = None
        if self.recursive:
            state = np.array(s0, dtype=float).reshape(-1)
        start, runner = 0, None
        while start < N:
            if pending is not None and pending.ready():  # compiled meanwhile: switch to it
                (fn, C), pending, runner = self._loaded(pending), None, None
            if runner is None:
                runner = self._runner(fn, C, data)
            buf, run, held, scratch_in, scratch_out = runner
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
            start += size
        return outs

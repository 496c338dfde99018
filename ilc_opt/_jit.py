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

The chunk is compiled to C by CasADi's shell JIT (the system C compiler,
:data:`FLAGS`: no fused multiply-adds, so the compiled chunk does the
interpreter's operations in the interpreter's order) once the step has run more than
:data:`COMPILE_AFTER` samples in the process, when a compiler exists and the
environment variable ``ILC_OPT_JIT`` is not ``0``; otherwise, or when the
compile fails, CasADi's interpreter runs it. Compiled chunks are cached per
(step, chunk size, compiled or not) in the process, under a lock, so equal
steps built by different objects share one compile; objects holding a
:class:`Chunked` pickle (only the step travels, the cache is rebuilt where it
is unpickled).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import threading
from collections import OrderedDict
from typing import Any

import casadi as ca
import numpy as np

from ilc_opt.errors import DimensionError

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
#: never compiled.
COMPILE_AFTER = 100_000
#: Compiled chunks kept per process (least recently used dropped first).
CACHE_SIZE = 128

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

_LOCK = threading.Lock()
_CHUNKS: OrderedDict[tuple, ca.Function] = OrderedDict()
_SAMPLES: dict[str, int] = {}


def clear_cache() -> None:
    """Forget every chunk built in this process and every sample count."""
    with _LOCK:
        _CHUNKS.clear()
        _SAMPLES.clear()


def compiler_available() -> bool:
    """``True`` when a C compiler is on the PATH and ``ILC_OPT_JIT`` is not ``0``."""
    if os.environ.get("ILC_OPT_JIT", "1") == "0":
        return False
    return any(shutil.which(c) for c in ("cc", "gcc"))


def compile_c(fn: ca.Function, name: str) -> ca.Function:
    """``fn`` compiled by CasADi's shell JIT, its files in a temporary folder removed after.

    CasADi writes the C source and objects to its ``directory`` option (the
    working directory by default); its own clean-up is off because the
    folder is removed whole, the loaded library staying in memory.

    Compiled with :data:`FLAGS` and :data:`NATIVE`, or with :data:`FLAGS` alone
    when that fails.

    Raises
    ------
    RuntimeError
        When no compiler works (CasADi's error).
    """
    try:
        return _compiled(fn, name, FLAGS + NATIVE)
    except RuntimeError:
        return _compiled(fn, name, FLAGS)


def _compiled(fn: ca.Function, name: str, flags: tuple[str, ...]) -> ca.Function:
    with tempfile.TemporaryDirectory(prefix="ilc_opt_jit_") as folder:
        options = {"flags": list(flags), "directory": os.path.join(folder, ""), "cleanup": False}
        inputs = fn.mx_in()
        return ca.Function(
            name,
            inputs,
            fn.call(inputs),
            {"jit": True, "compiler": "shell", "jit_cleanup": False, "jit_options": options},
        )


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
        self._key = hashlib.sha1(step.serialize().encode()).hexdigest()
        self.n_in, self.n_out = step.n_in(), step.n_out()
        self._in_sizes = [step.numel_in(i) for i in range(self.n_in)]
        self._out_sizes = [step.numel_out(i) for i in range(self.n_out)]

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["step"] = self.step.serialize()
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
            compiled = self.jit and done > self.compile_after
            fn = self._chunk(compiled)
            if compiled and fn is None:  # no working compiler or headers: interpret
                self.jit, compiled = False, False
                fn = self._chunk(False)
            self._compiled = compiled
            return fn, self.size

    def _chunk(self, compiled: bool) -> ca.Function | None:
        """The cached or new chunk (``None`` when compiling fails); under the lock."""
        size = self.chunk if compiled else min(self.chunk, INTERPRETED_CHUNK)
        key = (self._key, size, compiled)
        self.size = size
        if key in _CHUNKS:
            _CHUNKS.move_to_end(key)
            return _CHUNKS[key]
        if self.recursive:
            fn = self.step.mapaccum("chunk", size)
        else:
            fn = self.step.map("chunk", "serial", size, [], [])
        if compiled:
            try:
                fn = compile_c(fn, "chunk_jit")
            except RuntimeError:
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

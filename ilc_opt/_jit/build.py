"""A CasADi function compiled to a shared library and loaded, or loaded from the disk cache.

:class:`Build` does it in three parts, so that the slow one can run in another thread:
:meth:`Build.__init__` looks the key up in the disk cache or writes the C source with
CasADi's code generator (in the calling thread: CasADi's symbolic objects are not
thread-safe); :meth:`Build.compile` runs the system C compiler (any thread; no CasADi call)
and stores the library in the cache; :meth:`Build.load` loads it with ``casadi.external``
(the thread that runs the chunk). :meth:`Build.start` queues the compile for a background
worker thread, which runs compiles one at a time in the order started (the process keeps a
core for its own work meanwhile). The source and the compiled library live in a temporary
folder, removed once the library is loaded (or the build is dropped), the loaded library
staying in memory.

Compiled with :data:`FLAGS` and :data:`NATIVE`, or with :data:`FLAGS` alone when the
compiler refuses them. The disk cache's key (:func:`toolchain`) covers what besides the
function decides the library: the flags, CasADi's version, the compiler (the path, size and
date of its driver), the platform and, for ``-march=native``, the processor.
"""

from __future__ import annotations

import atexit
import functools
import logging
import os
import platform
import queue
import shutil
import subprocess
import tempfile
import threading
import time
import weakref
from collections import Counter
from pathlib import Path

import casadi as ca

from ilc_opt.io.cache import DiskCache

__all__ = [
    "COMPILE_TIMEOUT",
    "EXIT_WAIT",
    "FLAGS",
    "NATIVE",
    "STATS",
    "SUFFIX",
    "Build",
    "compiler",
    "toolchain",
]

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
#: Seconds a compiler run may take before it is stopped (and the chunk interpreted).
COMPILE_TIMEOUT = 600.0
#: Suffix of the shared libraries.
SUFFIX = ".dll" if os.name == "nt" else ".so"
#: Seconds a process that ends waits, at most, for the compiles it runs in the background.
EXIT_WAIT = 30.0

_LOG = logging.getLogger("ilc_opt.jit")
#: Background compiles, run one at a time in the order started, by one worker thread: on a
#: machine with a core to spare the process's own work keeps its core. Measured on the
#: shared 2-core test machine (load about 4), norm-optimal ILC's first update at N = 1e5
#: from a cold cache, medians of 5-7 fresh processes: 2.3 s interpreted with no compile,
#: 3.5 s with the three compiles at once or one at a time (the processor is shared
#: either way), 2.3 s with them under ``nice -n 19``, which then had not finished after
#: four updates (a process would wait for them at exit every time); so no ``nice``.
_QUEUE: queue.SimpleQueue[Build] = queue.SimpleQueue()
_PENDING: set[Build] = set()  # queued or compiling
_PENDING_LOCK = threading.Lock()
_WORKER: list[threading.Thread] = []
_STOPPING = threading.Event()


def _work() -> None:
    while True:
        build = _QUEUE.get()
        if not _STOPPING.is_set():
            build.compile()


def _enqueue(build: Build) -> None:
    with _PENDING_LOCK:
        if build in _PENDING:
            return
        _PENDING.add(build)
        if not _WORKER:  # registered after weakref.finalize's hook, so it runs before it
            atexit.register(_wait_at_exit)
            _WORKER.append(threading.Thread(target=_work, name="ilc_opt-jit", daemon=True))
            _WORKER[0].start()
    _QUEUE.put(build)


def _wait_at_exit() -> None:
    """Let the background compiles finish (:data:`EXIT_WAIT` at most), then stop the rest."""
    deadline = time.monotonic() + EXIT_WAIT
    with _PENDING_LOCK:
        pending = list(_PENDING)
    for build in pending:
        build._compiled.wait(max(deadline - time.monotonic(), 0.0))
    _STOPPING.set()
    for build in pending:
        process = build.__dict__.get("_process")
        if process is not None and process.poll() is None:
            process.kill()


def compiler() -> str | None:
    """The C compiler run: ``gcc`` (CasADi's shell compiler's default), else ``cc``."""
    return shutil.which("gcc") or shutil.which("cc")


@functools.lru_cache(maxsize=8)
def toolchain(compiler: str | None) -> str:
    """What besides the function decides its compiled library (module docstring)."""
    parts = [ca.CasadiMeta.version(), ca.CasadiMeta.git_revision(), platform.system()]
    parts += [platform.machine(), _processor(), *FLAGS, *NATIVE]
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


class Build:
    """``fn`` compiled and loaded (module docstring).

    Parameters
    ----------
    fn : casadi.Function
        The function; its name names the library's symbols.
    cache : DiskCache or None
        Where compiled libraries are looked up and stored (``None``: neither).
    key : str
        Its key in ``cache``.

    Attributes
    ----------
    cached : pathlib.Path or None
        The cached library (its digest checked) when the cache had it.
    """

    def __init__(self, fn: ca.Function, cache: DiskCache | None, key: str) -> None:
        self.fn, self.cache, self.key = fn, cache, key
        self.cached = cache.get(key) if cache is not None else None
        self.error: BaseException | None = None
        self._lib: Path | None = None
        self._claimed = threading.Lock()  # held by the one thread that compiles
        self._compiled = threading.Event()
        self._loading = threading.Lock()
        self._loaded: ca.Function | None = None
        if self.cached is None:
            self._write_source()

    def _write_source(self) -> None:
        self._folder = tempfile.mkdtemp(prefix="ilc_opt_jit_")
        self._cleanup = weakref.finalize(self, shutil.rmtree, self._folder, True)
        gen = ca.CodeGenerator(f"{self.fn.name()}.c", {})
        gen.add(self.fn)
        self._source = gen.generate(os.path.join(self._folder, ""))

    def ready(self) -> bool:
        """Whether :meth:`load` would return at once (cached, or compiled)."""
        return self.cached is not None or self._compiled.is_set()

    def start(self) -> bool:
        """Queue the compile for the background worker unless compiled or under way (module
        docstring); :meth:`ready`.

        A process that ends while it compiles waits for it at exit, :data:`EXIT_WAIT` at
        most (then the compiler is stopped), so that the library reaches the disk cache for
        the next process: a short ``ilc-opt step`` would otherwise start the same compile
        every time, and finish none.
        """
        if self.ready():
            return True
        if not self._claimed.locked():
            _enqueue(self)
        return False

    def compile(self) -> None:
        """Run the compiler and store the library in the cache, once (a second call returns at
        once); never raises (:attr:`error` holds what it raised). Calls no CasADi function."""
        if self.cached is not None or not self._claimed.acquire(blocking=False):
            return
        try:
            start = time.perf_counter()
            try:
                self._lib = self._run(FLAGS + NATIVE)
            except RuntimeError:
                self._lib = self._run(FLAGS)
            STATS["compiled"] += 1
            _LOG.debug("compiled %s in %.2f s", self.fn.name(), time.perf_counter() - start)
            if self.cache is not None:
                try:
                    path = self.cache.put(self.key, self._lib.read_bytes())
                    _LOG.debug("stored %s at %s", self.fn.name(), path)
                except OSError as err:  # a read-only or full cache folder: compiled, not kept
                    _LOG.debug("%s not stored in the disk cache: %s", self.fn.name(), err)
        except BaseException as err:  # handed to the thread that loads
            self.error = err
        finally:
            self._compiled.set()
            with _PENDING_LOCK:
                _PENDING.discard(self)

    def _run(self, flags: tuple[str, ...]) -> Path:
        cc = compiler()
        if cc is None:
            raise RuntimeError("no C compiler (gcc or cc) on the PATH")
        lib = Path(self._folder) / f"{self.fn.name()}{SUFFIX}"
        cmd = [cc, "-fPIC", "-shared", *flags, self._source, "-o", str(lib)]
        try:
            self._process = subprocess.Popen(
                cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
            )
            _, err = self._process.communicate(timeout=COMPILE_TIMEOUT)
        except subprocess.TimeoutExpired as exc:
            self._process.kill()
            self._process.communicate()
            raise RuntimeError(f"{' '.join(cmd)}: {exc}") from exc
        except OSError as exc:
            raise RuntimeError(f"{' '.join(cmd)}: {exc}") from exc
        if self._process.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed: {err.strip()[-2000:]}")
        return lib

    def load(self) -> ca.Function:
        """The loaded library, compiled first unless cached (or waited for while another thread
        compiles it); loaded once, whichever threads ask.

        Raises
        ------
        RuntimeError
            When no compiler works (the compiler's message), or what else the compile raised.
        """
        with self._loading:
            if self._loaded is None:
                self._loaded = self._load()
            return self._loaded

    def _load(self) -> ca.Function:
        if self.cached is not None:
            try:
                loaded = ca.external(self.fn.name(), str(self.cached))
            except RuntimeError:  # evicted by another process since it was checked
                self.cached = None
                self._write_source()
            else:
                STATS["loaded"] += 1
                _LOG.debug("loaded %s from %s", self.fn.name(), self.cached)
                return loaded
        self.compile()
        self._compiled.wait()
        try:
            if self.error is not None:
                raise self.error
            return ca.external(self.fn.name(), str(self._lib))
        finally:
            self._cleanup()

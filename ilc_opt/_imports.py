"""Import user code named by ``"module:attribute"`` (model factories, cost functions).

A user's folder (an experiment's, given as ``folder``) is imported from its
source files only: a module found there is compiled from its ``.py`` file
at every import, never from a ``__pycache__`` file, which a copied folder, a
restored backup or a clock set back can leave stale with a header that still
matches the source (CPython checks only the source's size and modification
time). So the code that runs is the code whose bytes a digest checked.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.machinery as machinery
import re
import sys
import sysconfig
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from ilc_opt.errors import ParameterError

__all__ = [
    "import_object",
    "installed_roots",
    "lazy_exports",
    "one_line",
    "search_path",
    "user_file",
]

_REFERENCE = re.compile(r"[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*")


def lazy_exports(package: str, table: dict[str, str]) -> tuple[Callable, Callable]:
    """A package's ``__getattr__`` and ``__dir__`` importing its public names on first use.

    PEP 562: ``table`` maps each public name to the submodule (relative to
    ``package``) that defines it; any other name is tried as a submodule. A
    value is kept in the package's namespace, so its import runs once::

        __getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
    """

    def __getattr__(name: str) -> Any:
        namespace = vars(sys.modules[package])
        if name in table:
            value = getattr(importlib.import_module(f".{table[name]}", package), name)
            namespace[name] = value
            return value
        try:
            return importlib.import_module(f".{name}", package)
        except ModuleNotFoundError as exc:
            if exc.name != f"{package}.{name}":
                raise
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__() -> list[str]:
        return sorted({*vars(sys.modules[package]), *table})

    return __getattr__, __dir__


def one_line(text: object, limit: int = 300) -> str:
    """``text`` with its whitespace runs (line breaks included) collapsed, cut at ``limit``."""
    out = " ".join(str(text).split())
    return out if len(out) <= limit else out[: limit - 1] + "…"


def installed_roots(folder: Path) -> set[Path]:
    """The folders of the Python installation that are not ``folder`` or above it.

    A virtual environment inside ``folder`` is among them: what is installed
    there is not the user's code.
    """
    root = folder.resolve()
    found = {Path(p).resolve() for p in (sys.prefix, sys.base_prefix, sys.exec_prefix)}
    found |= {Path(p).resolve() for p in sysconfig.get_paths().values()}
    return {p for p in found if p != root and not root.is_relative_to(p)}


def user_file(path: str | Path, folder: Path, installed: set[Path] | None = None) -> bool:
    """Whether ``path`` lies in ``folder`` (or below) and outside the installation.

    Parameters
    ----------
    path : str or pathlib.Path
        A file or folder.
    folder : pathlib.Path
        The user's folder.
    installed : set of pathlib.Path, optional
        :func:`installed_roots` of ``folder``, when the caller has it.
    """
    where = Path(path).resolve()
    installed = installed_roots(folder) if installed is None else installed
    return where.is_relative_to(folder.resolve()) and not any(
        where.is_relative_to(p) for p in installed
    )


class _SourceLoader(machinery.SourceFileLoader):
    """A source file compiled at every import: no cached bytecode is read or written."""

    def get_code(self, fullname: str) -> Any:
        return self.source_to_code(self.get_data(self.path), self.path)


class _SourceFinder(machinery.FileFinder):
    """The finder of a user's folder: its ``.py`` files through :class:`_SourceLoader`."""


def _source_hook(root: Path, installed: set[Path]) -> Any:
    """A ``sys.path_hooks`` entry: finders reading source only, for the folders of ``root``."""
    loaders = (
        (machinery.ExtensionFileLoader, machinery.EXTENSION_SUFFIXES),
        (_SourceLoader, machinery.SOURCE_SUFFIXES),
        (machinery.SourcelessFileLoader, machinery.BYTECODE_SUFFIXES),  # a bare .pyc is its own
    )

    def hook(entry: str) -> _SourceFinder:
        if not entry or not Path(entry).is_dir() or not user_file(entry, root, installed):
            raise ImportError(f"not a folder of {root}")
        return _SourceFinder(entry, *loaders)

    return hook


@contextlib.contextmanager
def search_path(folder: str | Path | None) -> Iterator[None]:
    """Put ``folder`` first on ``sys.path`` for the duration of the block (nothing if ``None``).

    Modules found in ``folder`` (or below) are compiled from their source
    files during the block, never read from ``__pycache__`` (see the module
    docstring); the finders made for its folders stay cached for later
    imports of sub-modules.
    """
    if folder is None:
        yield
        return
    entry, root = str(folder), Path(folder).resolve()
    installed = installed_roots(root)
    hook = _source_hook(root, installed)
    sys.path_hooks.insert(0, hook)
    for cached, finder in list(sys.path_importer_cache.items()):
        if isinstance(finder, _SourceFinder) or not isinstance(cached, str) or not cached:
            continue
        if user_file(cached, root, installed):
            del sys.path_importer_cache[cached]  # a finder that would read __pycache__
    sys.path.insert(0, entry)
    importlib.invalidate_caches()
    try:
        yield
    finally:
        with contextlib.suppress(ValueError):
            sys.path.remove(entry)
        with contextlib.suppress(ValueError):
            sys.path_hooks.remove(hook)


def _local_file(folder: Path, top: str) -> Path | None:
    for candidate in (folder / f"{top}.py", folder / top / "__init__.py"):
        if candidate.is_file():
            return candidate.resolve()
    return None


def import_object(reference: Any, key: str, folder: str | Path | None = None) -> Any:
    """The object named by ``reference = "package.module:name"`` (``name`` may be dotted).

    With ``folder``, that folder is searched first (a user's own module next
    to their config file). A module of the same name already imported from
    another file is refused rather than silently used.

    Parameters
    ----------
    reference : str
        ``"module:attribute"``.
    key : str
        The configuration key it came from, for messages.
    folder : str or pathlib.Path, optional
        A folder to search before ``sys.path``.

    Raises
    ------
    ParameterError
        Naming ``key``, when the reference is malformed, the module cannot be
        imported (whatever it raised) or lacks the attribute.
    """
    if not isinstance(reference, str) or not _REFERENCE.fullmatch(reference.strip()):
        raise ParameterError(
            f"{key}: expected a reference 'module:function' (e.g. 'my_rig.models:closed_loop'), "
            f"got {reference!r}"
        )
    module_name, attribute = reference.strip().split(":")
    top = module_name.split(".")[0]
    if folder is not None:
        local = _local_file(Path(folder), top)
        cached = sys.modules.get(top)
        cached_file = getattr(cached, "__file__", None)
        if (
            local is not None
            and cached is not None
            and (cached_file is None or Path(cached_file).resolve() != local)
        ):
            raise ParameterError(
                f"{key}: a different module {top!r} ({cached_file}) is already imported in this "
                f"process, so {local} cannot be; give the module a unique name"
            )
    with search_path(folder):
        try:
            module = importlib.import_module(module_name)
        except (Exception, SystemExit) as exc:  # user code: whatever it raises, even an exit
            where = "" if folder is None else f", searching {folder} first"
            raise ParameterError(
                f"{key}: cannot import {module_name!r} for {reference!r}{where} "
                f"({type(exc).__name__}: {one_line(exc)})"
            ) from exc
    obj: Any = module
    for part in attribute.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ParameterError(
                f"{key}: module {module_name!r} ({getattr(module, '__file__', '?')}) has no "
                f"attribute {attribute!r}"
            ) from None
    return obj

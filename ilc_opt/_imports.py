"""Import user code named by ``"module:attribute"`` (model factories, cost functions)."""

from __future__ import annotations

import contextlib
import importlib
import re
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ilc_opt.errors import ParameterError

__all__ = ["import_object", "one_line", "search_path"]

_REFERENCE = re.compile(r"[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*")


def one_line(text: object, limit: int = 300) -> str:
    """``text`` with its whitespace runs (line breaks included) collapsed, cut at ``limit``."""
    out = " ".join(str(text).split())
    return out if len(out) <= limit else out[: limit - 1] + "…"


@contextlib.contextmanager
def search_path(folder: str | Path | None) -> Iterator[None]:
    """Put ``folder`` first on ``sys.path`` for the duration of the block (nothing if ``None``)."""
    if folder is None:
        yield
        return
    entry = str(folder)
    sys.path.insert(0, entry)
    importlib.invalidate_caches()
    try:
        yield
    finally:
        with contextlib.suppress(ValueError):
            sys.path.remove(entry)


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

"""Where an experiment's code may come from, and what the store's digests protect against.

An experiment runs the user's code at ``init`` and at every ``step``: the
model factory (``[model] factory = "module:function"``) and a custom law's
callbacks (``cost``, ``constraints``). Each must be a callable *defined* in
a module of the experiment's folder (the TOML file's, or below it, outside
the Python installation), or in an installed package the user named at
``init``::

    packages = ["my_lab_models"]    # top-level import names, not the standard library

Anything else is refused with one line naming the reference, the module the
callable is defined in and what is allowed: ``factory = "os:system"``, or
``"rig:np.zeros"`` reached through the user's module. The check is made at
``init`` and again at every ``step``, which rebuilds the model from the
configuration saved in ``config.json``.

**The threat model is accident, not attack.** The store's digests (plain
SHA-256 of each file, and of ``state.json``, with no key) and these checks
catch a file edited by hand, truncated, restored from a backup or another
experiment, a module edited under a running experiment, stale bytecode (the
user's modules are compiled from their source, see
:mod:`ilc_opt.experiment.setup`), a mistyped or copy-pasted reference. They
do not stop someone who means to run other code: whoever can write the store
can recompute its digests, and the folder holds the user's own code, which
runs with the user's rights anyway.
"""

from __future__ import annotations

import importlib.util
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ilc_opt._imports import user_file
from ilc_opt.errors import ParameterError
from ilc_opt.experiment.toml_values import wrong_type

__all__ = ["Where", "defined_where_allowed", "not_a_package", "read_packages"]


@dataclass(frozen=True)
class Where:
    """Where the code named at one key may come from.

    Attributes
    ----------
    key : str
        The file and key, for messages (e.g. ``"…/experiment.toml: [model] factory"``).
    folder : pathlib.Path
        The experiment's folder.
    packages : tuple of str
        The installed packages named at ``init``.
    """

    key: str
    folder: Path
    packages: tuple[str, ...]


def not_a_package(name: Any) -> str | None:
    """Why ``name`` cannot be named in ``packages``; ``None`` when it can.

    Parameters
    ----------
    name : object
        A value of the ``packages`` array.
    """
    if not isinstance(name, str) or not name.isidentifier():
        return f"expected the name of an installed package (a top-level import name), got {name!r}"
    if name in sys.stdlib_module_names or name in sys.builtin_module_names:
        return f"{name!r} is a module of the standard library, not a package of the user's"
    try:
        found = importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):
        found = False
    return None if found else f"{name!r} is not installed (no module of that name is found)"


def read_packages(value: Any, source: Path) -> tuple[str, ...]:
    """The TOML ``packages`` array: installed top-level packages, none of the standard library.

    Parameters
    ----------
    value : object
        The TOML value.
    source : pathlib.Path
        The TOML file, for messages.

    Raises
    ------
    ParameterError
        Naming the first name that cannot be used, and why.
    """
    if not isinstance(value, list):
        raise wrong_type(source, "packages", "an array of package names", value)
    for name in value:
        problem = not_a_package(name)
        if problem:
            raise ParameterError(f"{source}: packages: {problem}")
    return tuple(value)


def defined_where_allowed(obj: Any, reference: str, where: Where) -> Any:
    """``obj``, refused unless it is defined in a module of the folder or a named package.

    The module is the one ``obj.__module__`` names: the module that defined
    the function or class (for an instance, its class's), whatever module
    the reference reached it through.

    Parameters
    ----------
    obj : object
        What ``reference`` named.
    reference : str
        ``"module:attribute"``, for the message.
    where : Where
        Where code may come from.

    Returns
    -------
    object
        ``obj``.

    Raises
    ------
    ParameterError
        Naming the reference, the module ``obj`` is defined in and what is allowed.
    """
    name = getattr(obj, "__module__", None)
    module = sys.modules.get(name) if isinstance(name, str) else None
    file = getattr(module, "__file__", None)
    if module is not None:
        top = name.split(".")[0]
        if top in where.packages and not_a_package(top) is None:
            return obj
        if file and user_file(file, where.folder):
            return obj
    named = ", ".join(where.packages) or "no installed package is named in packages"
    raise ParameterError(
        f"{where.key}: {reference!r} is defined in module {name!r} ({file or 'built in'}); "
        f"expected a callable defined in a module of {where.folder} or of an installed "
        f"package named in packages ({named}; not the standard library)"
    )

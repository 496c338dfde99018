"""Docstring examples (``>>>``) of every ilc_opt module run as doctests.

Every module of the installed package is collected, including
``ilc_opt.models`` and ``ilc_opt.studies`` (which live in ``models/`` and
``studies/`` and are mapped into the package by pyproject.toml), so an
example added anywhere runs here without further registration.
"""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

OPTIONS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
# Sub-packages that are mapped in from other folders, so walking ilc_opt's own
# folder does not find them.
ROOTS = ("ilc_opt", "ilc_opt.models", "ilc_opt.studies")


def _module_names() -> list[str]:
    names = set(ROOTS)
    for root in ROOTS:
        package = importlib.import_module(root)
        for info in pkgutil.walk_packages(package.__path__, prefix=f"{root}."):
            names.add(info.name)
    return sorted(names)


MODULES = _module_names()


def _run(name: str) -> doctest.TestResults:
    module = importlib.import_module(name)
    return doctest.testmod(module, optionflags=OPTIONS, report=True)


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_pass(name):
    result = _run(name)
    assert result.failed == 0, f"{result.failed} docstring example(s) of {name} failed (see stdout)"


def test_doctests_are_collected():
    assert "ilc_opt.systems.linear" in MODULES and "ilc_opt.models.hummingbird" in MODULES
    assert "ilc_opt.laws.gradient" in MODULES
    assert _run("ilc_opt.systems.linear").attempted > 0

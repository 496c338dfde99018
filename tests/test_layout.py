"""Package layout and documentation meta-tests: dependency direction, module sizes, docs."""

from __future__ import annotations

import ast
import inspect
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

import ilc_opt

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "ilc_opt"
MODELS = ROOT / "models"


# -- dependency direction: studies -> models -> ilc_opt -----------------------------------
def imported_modules(path: Path, root: Path) -> list[tuple[int, str]]:
    """Absolute names of every module imported by ``path`` (relative imports resolved
    against its package below ``root``).

    Also catches ``importlib.import_module("...")`` with a literal name.
    """
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = list(path.relative_to(root).parts[:-1])
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                mod = ".".join([*base, node.module] if node.module else base)
            else:
                mod = node.module or ""
            found.append((node.lineno, mod))
            found += [(node.lineno, f"{mod}.{alias.name}") for alias in node.names]
        elif (
            isinstance(node, ast.Call)
            and getattr(node.func, "attr", getattr(node.func, "id", None)) == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            found.append((node.lineno, node.args[0].value))
    return found


def forbidden(module: str, names: tuple[str, ...]) -> bool:
    for name in names:
        if module == name or module.startswith(name + "."):
            return True
        if module == f"ilc_opt.{name}" or module.startswith(f"ilc_opt.{name}."):
            return True
    return False


def test_import_scanner_resolves_relative_imports(tmp_path):
    pkg = tmp_path / "ilc_opt" / "laws"
    pkg.mkdir(parents=True)
    src = pkg / "bad.py"
    src.write_text("from ..models import hummingbird\nfrom . import base\nimport studies.paper\n")
    mods = [m for _, m in imported_modules(src, tmp_path)]
    assert "ilc_opt.models" in mods and "ilc_opt.laws" in mods and "studies.paper" in mods
    assert forbidden("ilc_opt.models", ("models",)) and forbidden("studies.paper", ("studies",))
    assert not forbidden("ilc_opt.modelsx", ("models",))


def test_toolkit_never_imports_models_or_studies():
    files = sorted(PACKAGE.rglob("*.py"))
    assert len(files) >= 10
    bad = [
        f"{f.relative_to(ROOT)}:{line}: {mod}"
        for f in files
        for line, mod in imported_modules(f, ROOT)
        if forbidden(mod, ("models", "studies"))
    ]
    assert not bad, "ilc_opt/ must not import models/ or studies/:\n" + "\n".join(bad)


def test_models_never_import_studies():
    bad = [
        f"{f.relative_to(ROOT)}:{line}: {mod}"
        for f in sorted(MODELS.rglob("*.py"))
        for line, mod in imported_modules(f, ROOT)
        if forbidden(mod, ("studies",))
    ]
    assert not bad, "models/ must not import studies/:\n" + "\n".join(bad)


def test_import_has_no_heavy_or_upward_imports():
    code = (
        "import json, sys, ilc_opt\n"
        "print(json.dumps(sorted(m for m in sys.modules "
        "if m.split('.')[0] in ('matplotlib', 'ilc_opt'))))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    loaded = json.loads(out.stdout)
    assert "ilc_opt" in loaded
    assert not [m for m in loaded if m.startswith("matplotlib")], loaded
    assert not [
        m for m in loaded if m.startswith(("ilc_opt.models", "ilc_opt.studies", "ilc_opt.plotting"))
    ], loaded


# -- public names ------------------------------------------------------------------------
def test_public_names_importable_and_documented():
    namespace: dict = {}
    exec("from ilc_opt import *", namespace)
    missing = [n for n in ilc_opt.__all__ if n not in namespace]
    assert not missing
    assert len(set(ilc_opt.__all__)) == len(ilc_opt.__all__)
    undocumented = [n for n in ilc_opt.__all__ if not inspect.getdoc(getattr(ilc_opt, n))]
    assert not undocumented


def _section(doc: str, titles: tuple[str, ...]) -> set[str]:
    """Names listed in the numpydoc sections ``titles`` of ``doc``."""
    lines = doc.splitlines()
    names: set[str] = set()
    i = 0
    while i < len(lines) - 1:
        header = lines[i].strip() in titles and re.fullmatch(r"-{3,}", lines[i + 1].strip())
        if not header:
            i += 1
            continue
        i += 2
        while i < len(lines):
            line = lines[i]
            if i + 1 < len(lines) and re.fullmatch(r"-{3,}", lines[i + 1].strip()):
                break  # next section
            if line and not line[0].isspace():
                head = line.split(" : ")[0].split(":")[0]
                names.update(part.strip().lstrip("*") for part in head.split(","))
            i += 1
    return names


def _is_dataclass(cls) -> bool:
    return hasattr(cls, "__dataclass_fields__")


def _is_protocol(cls) -> bool:
    return bool(getattr(cls, "_is_protocol", False))


def public_callables():
    """``(qualified name, function, docstring holding its Parameters)`` for the API."""
    for name in ilc_opt.__all__:
        obj = getattr(ilc_opt, name)
        if inspect.isclass(obj):
            if issubclass(obj, BaseException):
                continue
            if (not _is_protocol(obj) and "__init__" in vars(obj)) or _is_dataclass(obj):
                yield f"{name}.__init__", obj.__init__, inspect.getdoc(obj) or ""
            for attr, member in inspect.getmembers(obj):
                if attr.startswith("_"):
                    continue
                raw = inspect.getattr_static(obj, attr)
                if isinstance(raw, property):
                    continue
                if inspect.isfunction(member) or inspect.ismethod(member):
                    yield f"{name}.{attr}", member, inspect.getdoc(member) or ""
        elif inspect.isfunction(obj):
            yield name, obj, inspect.getdoc(obj) or ""


def undocumented_parameters(func, doc: str, is_init: bool, owner=None) -> list[str]:
    titles = ("Parameters", "Other Parameters")
    if is_init and owner is not None and _is_dataclass(owner):
        titles += ("Attributes",)
    documented = _section(doc, titles)
    params = [
        p.name
        for p in inspect.signature(func).parameters.values()
        if p.name not in ("self", "cls")
        and p.kind not in (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)
    ]
    return [p for p in params if p not in documented]


_CASES = [
    pytest.param(qualname, func, doc, id=qualname) for qualname, func, doc in public_callables()
]


def test_meta_test_sees_the_api():
    names = {case.values[0] for case in _CASES}
    assert {"Model.__init__", "LinearModel.discretize", "run_trials", "GradientILC.update"} <= names
    assert "LinearModel.A" not in names  # properties are not callables


def test_section_parser():
    doc = (
        "Title.\n\nParameters\n----------\na, b : int\n    Text.\nc\n    More.\n\n"
        "Returns\n-------\nd : int\n"
    )
    assert _section(doc, ("Parameters",)) == {"a", "b", "c"}


@pytest.mark.parametrize(("qualname", "func", "doc"), _CASES)
def test_every_public_parameter_is_documented(qualname, func, doc):
    owner = getattr(ilc_opt, qualname.split(".")[0])
    missing = undocumented_parameters(
        func, doc, qualname.endswith(".__init__"), owner if inspect.isclass(owner) else None
    )
    assert not missing, f"{qualname}: parameters {missing} missing from its numpydoc docstring"

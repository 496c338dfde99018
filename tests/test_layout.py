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


TESTS = ROOT / "tests"


def test_core_tests_import_no_study():
    """A test of the toolkit stands on the toolkit: only ``tests/studies/`` (and this
    file, which reads the studies' source) may import a study."""
    here = Path(__file__).resolve()
    files = [
        f
        for f in sorted(TESTS.rglob("*.py"))
        if "studies" not in f.relative_to(TESTS).parts[:1] and f != here
    ]
    assert len(files) >= 10
    bad = [
        f"{f.relative_to(ROOT)}:{line}: {mod}"
        for f in files
        for line, mod in imported_modules(f, ROOT)
        if forbidden(mod, ("studies",))
    ]
    assert not bad, "move to tests/studies/ or use a helper of the tests:\n" + "\n".join(bad)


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
        m
        for m in loaded
        if m.startswith(("ilc_opt.models", "ilc_opt.studies", "ilc_opt.loop.plots"))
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


# -- shape: no import cycle, modules of a readable size, nothing written twice -------------
STUDIES = ROOT / "studies"
#: The installed packages (``pyproject.toml``'s package-dir) and their folders.
PACKAGES = {"ilc_opt": PACKAGE, "ilc_opt.models": MODELS, "ilc_opt.studies": STUDIES}


def package_modules(name: str, folder: Path) -> dict[str, Path]:
    """Every module of the package ``name`` in ``folder`` (sub-packages included, not the
    folders without an ``__init__.py``, such as the example experiment)."""
    out = {}
    for path in sorted(folder.rglob("*.py")):
        parts = path.relative_to(folder).with_suffix("").parts
        if not all(
            (folder.joinpath(*parts[:i]) / "__init__.py").is_file() for i in range(len(parts))
        ):
            continue
        parts = parts[:-1] if parts[-1] == "__init__" else parts
        if name == "ilc_opt" and parts[:1] in (("models",), ("studies",)):
            continue
        out[".".join((name, *parts))] = path
    return out


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    """The nodes under ``if TYPE_CHECKING:`` (annotations only: never imported at run time)."""
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip.update(id(n) for n in ast.walk(node))
    return skip


def import_graph(modules: dict[str, Path], type_only: bool = False) -> dict[str, set[str]]:
    """Module -> the modules of ``modules`` it imports when run (functions' imports included,
    ``TYPE_CHECKING`` blocks only with ``type_only``)."""
    graph = {}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        skip, found = set() if type_only else _type_checking_nodes(tree), set()
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            if isinstance(node, ast.Import):
                found.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                parts = package.split(".")
                base = parts[: len(parts) - node.level + 1] if node.level else []
                mod = ".".join([*base, *([node.module] if node.module else [])])
                found.update(
                    f"{mod}.{a.name}" if f"{mod}.{a.name}" in modules else mod for a in node.names
                )
        graph[name] = {m for m in found if m in modules and m != name}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while not component or component[-1] != v:
                component.append(stack.pop())
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_sees_function_imports_and_not_type_checking_ones(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("def f():\n    from . import b\n")
    (pkg / "b.py").write_text("from .a import f\n")
    (pkg / "c.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from . import d\n"
    )
    (pkg / "d.py").write_text("from . import c\n")
    graph = import_graph(package_modules("pkg", pkg))
    assert graph["pkg.a"] == {"pkg.b"} and graph["pkg.c"] == set()
    assert cycles(graph) == [["pkg.a", "pkg.b"]]


@pytest.mark.parametrize("name", ["ilc_opt", "ilc_opt.studies"])
def test_no_import_cycle(name):
    modules = package_modules(name, PACKAGES[name])
    assert len(modules) >= 10
    found = cycles(import_graph(modules))
    assert not found, f"{name}: modules that import each other: {found}"


def unit(module: str) -> str:
    """The package of ``ilc_opt`` (or the root module) that ``module`` belongs to:
    ``ilc_opt.qp.backends.piqp`` -> ``ilc_opt.qp``, ``ilc_opt.errors`` -> itself."""
    return ".".join(module.split(".")[:2])


def package_graph(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """``graph`` with the modules of one top-level package (sub-packages included) merged
    into one node; a package's imports of itself are left out."""
    out: dict[str, set[str]] = {}
    for module, imported in graph.items():
        out.setdefault(unit(module), set()).update(unit(m) for m in imported)
    return {node: targets - {node} for node, targets in out.items()}


def test_the_package_graph_merges_subpackages_and_sees_type_only_imports(tmp_path):
    pkg = tmp_path / "ilc_opt"
    (pkg / "qp" / "backends").mkdir(parents=True)
    (pkg / "lifted").mkdir()
    for init in ("", "qp", "qp/backends", "lifted"):
        (pkg / init / "__init__.py").write_text("")
    (pkg / "errors.py").write_text("")
    (pkg / "qp" / "backends" / "ipm.py").write_text("from ilc_opt.lifted.core import f\n")
    (pkg / "qp" / "result.py").write_text("from .backends import ipm\nfrom .. import errors\n")
    (pkg / "lifted" / "core.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from ilc_opt.qp.result import R\n"
    )
    modules = package_modules("ilc_opt", pkg)
    assert cycles(package_graph(import_graph(modules))) == []
    graph = package_graph(import_graph(modules, type_only=True))
    assert graph["ilc_opt.qp"] == {"ilc_opt.lifted", "ilc_opt.errors"}
    assert cycles(graph) == [["ilc_opt.lifted", "ilc_opt.qp"]]


def test_no_import_cycle_between_packages_type_only_imports_included():
    """A circle that only type hints close is one concept cut in two; inside one package a
    ``TYPE_CHECKING`` import may close a loop (:func:`test_no_import_cycle`)."""
    graph = package_graph(import_graph(package_modules("ilc_opt", PACKAGE), type_only=True))
    assert {"ilc_opt.qp", "ilc_opt.laws", "ilc_opt.errors"} <= set(graph)
    found = cycles(graph)
    assert not found, f"packages of ilc_opt that import each other: {found}"


def root_modules(folder: Path) -> list[str]:
    """The modules directly in ``folder`` (not in its sub-packages)."""
    return sorted(p.name for p in folder.glob("*.py"))


def test_root_module_count_ignores_subpackages(tmp_path):
    (tmp_path / "laws").mkdir()
    for name in ("__init__.py", "errors.py", "laws/__init__.py", "laws/gradient.py"):
        (tmp_path / name).write_text("")
    assert root_modules(tmp_path) == ["__init__.py", "errors.py"]


#: The most modules at the root of ``ilc_opt/``: the face and small shared helpers.
MAX_ROOT_MODULES = 10


def test_the_root_of_the_toolkit_holds_few_modules():
    found = root_modules(PACKAGE)
    assert "__init__.py" in found and "errors.py" in found
    assert len(found) <= MAX_ROOT_MODULES, f"{len(found)} modules at ilc_opt/'s root: {found}"


def private_imports(modules: dict[str, Path]) -> list[tuple[str, int, str]]:
    """``(module, line, what)`` for every import of a private module or ``_name`` from
    outside the package that owns it.

    A private module ``pkg._x`` is owned by ``pkg``; a ``_name`` of the module ``pkg.m``
    by ``pkg`` (of a package ``__init__``, by that package). The owner and the packages
    below it may import it: the root's private helpers (``ilc_opt._checks``) serve every
    package of ``ilc_opt``. Dunder names (``__version__``) are not private.
    """
    found = []
    for name, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets = [alias.name.split(".") for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                parts = package.split(".")
                base = parts[: len(parts) - node.level + 1] if node.level else []
                mod = [*base, *(node.module.split(".") if node.module else [])]
                targets = [[*mod, alias.name] for alias in node.names]
            else:
                continue
            for target in targets:
                k = next((i for i, p in enumerate(target) if _is_private(p)), None)
                if k is None:
                    continue
                owner = ".".join(target[:k])  # the package holding the private module
                if ".".join(target[: k + 1]) not in modules:  # a _name of module `owner`
                    is_package = owner in modules and modules[owner].name == "__init__.py"
                    owner = owner if is_package else owner.rpartition(".")[0]
                if name != owner and not name.startswith(owner + "."):
                    found.append((name, node.lineno, ".".join(target[: k + 1])))
    return found


def _is_private(part: str) -> bool:
    return part.startswith("_") and not part.startswith("__")


def test_the_private_import_finder(tmp_path):
    pkg = tmp_path / "ilc_opt"
    for sub in ("qp/backends", "lifted"):
        (pkg / sub).mkdir(parents=True)
    for init in ("", "qp", "qp/backends", "lifted"):
        (pkg / init / "__init__.py").write_text("")
    (pkg / "_checks.py").write_text("")
    (pkg / "lifted" / "core.py").write_text(
        "from ilc_opt._checks import f\n_h = 1\ndef g():\n    import ilc_opt.qp.backends._ipm\n"
    )
    (pkg / "qp" / "backends" / "_ipm.py").write_text(
        "from ilc_opt.lifted.core import _h\nfrom .. import _settings\nfrom . import __doc__\n"
    )
    (pkg / "qp" / "_settings.py").write_text("from .backends._ipm import g\n")
    (pkg / "qp" / "backends" / "piqp.py").write_text("from ._ipm import _same\n")
    (pkg / "qp" / "solve.py").write_text("import ilc_opt.lifted.core\nfrom .backends import _ipm\n")
    found = private_imports(package_modules("ilc_opt", pkg))
    assert found == [
        ("ilc_opt.lifted.core", 4, "ilc_opt.qp.backends._ipm"),
        ("ilc_opt.qp._settings", 1, "ilc_opt.qp.backends._ipm"),
        ("ilc_opt.qp.backends._ipm", 1, "ilc_opt.lifted.core._h"),
        ("ilc_opt.qp.solve", 2, "ilc_opt.qp.backends._ipm"),
    ]


#: Private imports across packages still to be removed, each with its way out (none left).
#: An entry that no longer occurs fails the test too: remove it.
KNOWN_PRIVATE_IMPORTS: dict[tuple[str, str], str] = {}


def test_no_private_import_from_another_package():
    modules = {
        n: p for name, folder in PACKAGES.items() for n, p in package_modules(name, folder).items()
    }
    found = private_imports(modules)
    new = [
        f"{m}:{line}: {what}" for m, line, what in found if (m, what) not in KNOWN_PRIVATE_IMPORTS
    ]
    assert not new, "private to another package:\n" + "\n".join(new)
    stale = set(KNOWN_PRIVATE_IMPORTS) - {(m, what) for m, _, what in found}
    assert not stale, f"no longer imported, remove from KNOWN_PRIVATE_IMPORTS: {sorted(stale)}"


def test_importing_every_toolkit_module_loads_no_study_and_no_model():
    names = sorted(package_modules("ilc_opt", PACKAGE))
    code = (
        "import importlib, json, sys\n"
        f"for name in {names!r}:\n"
        "    importlib.import_module(name)\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.startswith(('ilc_opt.studies', "
        "'ilc_opt.models', 'studies', 'models')))))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert json.loads(out.stdout) == []


#: The most lines a module of ilc_opt/, models/ or studies/ may have.
MAX_LINES = 450
#: Modules still longer, each with the work that splits it. An entry that is no longer
#: over the limit fails the test too: remove it.
OVER_LIMIT: dict[str, str] = {}


def test_modules_are_small_enough_to_read_in_one_sitting():
    lengths = {
        str(path.relative_to(ROOT)): len(path.read_text(encoding="utf-8").splitlines())
        for folder in PACKAGES.values()
        for path in folder.rglob("*.py")
    }
    long = {f: n for f, n in lengths.items() if n > MAX_LINES and f not in OVER_LIMIT}
    assert not long, f"modules over {MAX_LINES} lines: {long}"
    stale = [f for f in OVER_LIMIT if lengths.get(f, 0) <= MAX_LINES]
    assert not stale, f"no longer over {MAX_LINES} lines, remove from OVER_LIMIT: {stale}"


#: The shortest run of identical lines that counts as written twice.
RUN = 6


def repeated_runs(files: list[Path], run: int = RUN) -> list[tuple[str, int, str, int]]:
    """Pairs of places (file, first line) sharing ``run`` consecutive identical non-blank
    lines, compared without their indentation; two places in one file must not overlap."""
    first: dict[tuple[str, ...], tuple[str, int, int]] = {}  # -> file, line, position
    pairs = []
    for path in files:
        text = path.read_text(encoding="utf-8").splitlines()
        lines = [(i, s.strip()) for i, s in enumerate(text, 1) if s.strip()]
        name = str(path.relative_to(ROOT))
        for k in range(len(lines) - run + 1):
            window = tuple(s for _, s in lines[k : k + run])
            if window not in first:
                first[window] = (name, lines[k][0], k)
                continue
            seen, line, position = first[window]
            if seen != name or k >= position + run:
                pairs.append((seen, line, name, lines[k][0]))
    return pairs


def test_the_repeat_finder_finds_a_copied_block(tmp_path, monkeypatch):
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    block = "".join(f"    x{i} = f({i})\n" for i in range(RUN))
    (tmp_path / "a.py").write_text("def g():\n" + block)
    (tmp_path / "b.py").write_text("def h():\n\n" + block.replace("    ", "        "))
    (tmp_path / "c.py").write_text("def k():\n" + block[: -len("    x5 = f(5)\n")])
    assert repeated_runs(sorted(tmp_path.glob("*.py"))) == [("a.py", 2, "b.py", 3)]


def test_no_six_identical_lines_in_two_places():
    files = [path for folder in PACKAGES.values() for path in sorted(folder.rglob("*.py"))]
    pairs = repeated_runs(files)
    assert not pairs, "the same lines in two places (file, line):\n" + "\n".join(map(str, pairs))


def test_no_mention_of_what_is_not_in_the_repository():
    """Docs, README, docstrings and command output speak of what a reader can open: no
    design notes or issue numbers of the tracker the project was built with."""
    forbidden = re.compile(r"DESIGN\.md|\bissues? #?\d+|quadrotor-gradient-ilc\.txt", re.I)
    files = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    files += [p for folder in PACKAGES.values() for p in sorted(folder.rglob("*.py"))]
    files += [ROOT / "pyproject.toml", ROOT / "Makefile", *sorted(STUDIES.rglob("*.md"))]
    found = [
        f"{path.relative_to(ROOT)}:{i}: {line.strip()}"
        for path in files
        if "_build" not in path.parts
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if forbidden.search(line)
    ]
    assert not found, "\n".join(found)

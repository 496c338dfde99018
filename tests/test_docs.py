"""The documentation lists every public name and cites the corrections."""

from __future__ import annotations

import re
from pathlib import Path

import ilc_opt

DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_api_reference_names_every_public_name():
    api = (DOCS / "api.md").read_text()
    documented = set(re.findall(r"\.\. auto\w+:: ilc_opt\.(\w+)", api))
    modules = set(re.findall(r"\.\. automodule:: (ilc_opt\.\w+)", api))
    errors = {n for n in ilc_opt.__all__ if n.endswith("Error")}
    assert "ilc_opt.errors" in modules
    missing = [n for n in ilc_opt.__all__ if n not in documented and n not in errors]
    assert not missing, f"add to docs/api.md: {missing}"


def test_corrections_page_lists_each_correction():
    text = (DOCS / "corrections.md").read_text()
    for needle in ("Eq 14", "Gyroscopic", "Eq 36", "2/\\bar\\sigma(G)^2", "Relative degree"):
        assert needle in text


def test_one_alias_for_ilc_opt_that_shadows_nothing():
    """``import ilc_opt as ilc`` everywhere: no alias that is a standard-library module."""
    import sys

    root = DOCS.parent
    files = [*DOCS.rglob("*.md"), *root.glob("studies/**/*.py"), *root.glob("tests/**/*.py")]
    files += [*root.glob("models/**/*.py"), root / "README.md"]
    aliases = {}
    for path in files:
        for alias in re.findall(r"^\s*import ilc_opt as (\w+)", path.read_text(), re.M):
            aliases.setdefault(alias, []).append(path.relative_to(root).as_posix())
    assert set(aliases) <= {"ilc"}, {a: f[:3] for a, f in aliases.items() if a != "ilc"}
    assert not set(aliases) & set(sys.stdlib_module_names)

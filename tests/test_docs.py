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

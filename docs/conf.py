"""Sphinx configuration of the ilc-opt documentation (a stub until the docs issue lands)."""

project = "ilc-opt"
author = "the ilc-opt developers"
extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
]
source_suffix = {".md": "markdown"}
exclude_patterns = ["_build"]
html_theme = "furo"
html_title = "ilc-opt"
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "show-inheritance": True}
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False
nitpicky = False
myst_enable_extensions = ["dollarmath"]
suppress_warnings = ["myst.header"]

"""Sphinx configuration of the ilc-opt documentation.

Tutorials are MyST Markdown notebooks (text files with a ``file_format:
mystnb`` front matter) that myst-nb executes on every build; a failing cell,
a warning or a broken cross-reference fails ``make docs`` (``sphinx-build -W``).
"""

project = "ilc-opt"
author = "the ilc-opt developers"
extensions = [
    "myst_nb",  # brings myst_parser; plain .md pages are parsed as MyST Markdown
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    # MathJax shipped with the site (copied to _static/mathjax), so formulas
    # render on a lab PC without internet instead of showing raw TeX.
    "sphinx-mathjax-offline",
]
exclude_patterns = ["_build", "**.ipynb_checkpoints", "jupyter_execute"]
html_theme = "furo"
html_title = "ilc-opt"
html_static_path = ["_static"]
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "show-inheritance": True}
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False
nitpicky = False
myst_enable_extensions = ["dollarmath", "amsmath"]
myst_heading_anchors = 3
suppress_warnings = ["myst.header"]

# -- tutorials: executed on every build -------------------------------------
nb_execution_mode = "force"
nb_execution_raise_on_error = True  # a failing cell fails the build, -W or not
nb_execution_show_tb = True  # print the traceback in the build log (CI)
nb_execution_timeout = 300  # seconds per cell; every tutorial cell takes a few
nb_merge_streams = True

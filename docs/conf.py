"""Sphinx configuration of the ilc-opt documentation.

Tutorials are MyST Markdown notebooks (text files with a ``file_format:
mystnb`` front matter) that myst-nb executes on every build; a failing cell,
a warning or a broken cross-reference fails ``make docs`` (``sphinx-build -W``,
``nitpicky``).
"""

import logging
import re

import ilc_opt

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
# Every cross-reference must resolve. Not references, and so not checked: the words of
# numpydoc type descriptions ("ndarray, shape (p, N)", "array_like, optional", "dict of
# str to ndarray", {"a", "b"}), and the objects of other projects (no inventory is
# fetched: the build runs offline).
nitpicky = True
nitpick_ignore_regex = [
    ("py:class", r"[a-z_][a-z_ ]*|[a-z_ ]+ [A-Za-z]|[A-Za-z]|.*[\d\"'{}+()].*"),
    ("py:.*", r"(numpy|np|scipy|casadi|ca|matplotlib|os|pathlib|collections|concurrent)\..*"),
]
myst_enable_extensions = ["dollarmath", "amsmath"]
myst_heading_anchors = 3
suppress_warnings = ["myst.header"]

# -- tutorials: executed on every build -------------------------------------
nb_execution_mode = "force"
nb_execution_raise_on_error = True  # a failing cell fails the build, -W or not
nb_execution_show_tb = True  # print the traceback in the build log (CI)
nb_execution_timeout = 300  # seconds per cell; every tutorial cell takes a few
nb_merge_streams = True


def _encrypted_kernel() -> None:
    """The tutorials' kernel talks to the build over CurveZMQ-encrypted sockets.

    myst-nb starts an ipykernel through nbclient, whose kernel manager provisions no
    transport keys by default, and ipykernel warns "Kernel is running over TCP without
    encryption" for every notebook executed. jupyter_client (8.10 and later) provisions
    CurveZMQ keys for a kernel that supports them with ``KernelManager.transport_encryption
    = "auto"``, which is what the warning asks for. myst-nb passes no configuration to the
    kernel manager, so the trait's default is set here; an older jupyter_client or a libzmq
    without CurveZMQ leaves it unencrypted (and the warning printed).
    """
    import zmq
    from jupyter_client.manager import KernelManager

    trait = KernelManager.class_traits().get("transport_encryption")
    if trait is not None and zmq.has("curve"):
        trait.default_value = "auto"


_encrypted_kernel()
# nbclient logs "Executing notebook with kernel" at INFO on the "traitlets" logger, and the
# a11y-pygments styles (with furo) configure the root logger to print INFO on import: one
# line per tutorial. Its warnings and errors (a kernel that died) still print.
logging.getLogger("traitlets").setLevel(logging.WARNING)


# -- public names: ``ilc_opt.X`` is where ``X`` is defined, and the other way round --------
def _documented(domain, target: str) -> str | None:
    """The documented name ``target`` refers to: itself, its public alias ``ilc_opt.X``,
    the full name of the public ``X`` (``ilc_opt.<module>.X``) or the one ilc_opt object
    of that name (``ilc_opt.qp.solve.OSQP_DEFAULTS``, re-exported from ``ilc_opt.qp.settings``)."""
    name = target.rsplit(".", 1)[-1]
    module = ilc_opt._EXPORTS.get(name)
    for candidate in (target, f"ilc_opt.{name}", module and f"ilc_opt.{module}.{name}"):
        if candidate and candidate in domain.objects:
            return candidate
    parts = target.split(".")[1:]  # a name a module imports from another one
    for k in range(len(parts), 0, -1):
        found = _unique_suffix(domain, ".".join(parts[-k:]))
        if found:
            return found
    return None


def _unique_suffix(domain, name: str) -> str | None:
    """The one documented ilc_opt object called ``name`` (a name written without its
    module in a docstring: ``check_decoupling``, ``PosedBounds.rows``)."""
    found = [
        k
        for k, entry in domain.objects.items()
        if k.startswith("ilc_opt.") and k.endswith(f".{name}") and not entry.aliased
    ]
    return found[0] if len(found) == 1 else None


def _resolve_public(app, env, node, contnode):
    """Resolve a reference to an ilc_opt object through its public name (see above), and a
    bare name to the one ilc_opt object of that name."""
    target = node.get("reftarget", "").lstrip("~")
    if node.get("refdomain") != "py":
        return None
    domain = env.get_domain("py")
    if re.fullmatch(r"ilc_opt(\.\w+)+", target):
        found = _documented(domain, target)
    elif re.fullmatch(r"[A-Za-z_]\w*(\.\w+)?", target):
        found = _unique_suffix(domain, target)
    else:
        return None
    if found is None:
        return None
    return domain.resolve_xref(
        env, node["refdoc"], app.builder, node["reftype"], found, node, contnode
    )


def setup(app):
    app.connect("missing-reference", _resolve_public)

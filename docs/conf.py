"""Sphinx configuration for the pymc_birl documentation.

Build from the repository root (``-W``: warnings are errors, as in CI)::

    python -m pip install -e ".[docs]"
    python -m sphinx -W --keep-going -b html docs docs/_build/html

The tutorials in ``docs/tutorials/`` are MyST markdown notebooks that myst-nb executes during
the build; a cell that raises fails the build.
"""

import os
from importlib.metadata import version as _version

# The tutorial kernels inherit this environment. One BLAS thread per process: the tutorials
# run two chains on two cores, and BLAS threads on top of them only oversubscribe.
for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

project = "pymc_birl"
author = "pymc_birl developers"
copyright = "pymc_birl developers"
release = _version("pymc-birl")
version = release

extensions = [
    "myst_nb",
    "numpydoc",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.intersphinx",
    "sphinx.ext.mathjax",
]

templates_path = ["_templates"]
exclude_patterns = ["_build", "_inventories", "_templates", "**.ipynb_checkpoints"]

# --------------------------------------------------------------------------- API reference
autosummary_generate = True
# Modules are documented by their ``__all__``: what a module re-exports is its public API.
autosummary_ignore_module_all = False
autodoc_typehints = "none"  # numpydoc's Parameters sections say it better than the hints
autodoc_member_order = "bysource"
autodoc_inherit_docstrings = False  # pytensor's Op.perform & co. document pytensor, not us
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False


def _api_context() -> dict:
    """What the autosummary templates need beyond the defaults.

    ``api.md`` (the public API) and ``internals.md`` (for contributors) are the one list of
    what is documented: their autosummary entries are top-level names (``TabularMDP``) and
    modules (``mdp.planning``), relative to ``pymc_birl``. An object is documented once, at the
    first public name found for it (top-level names, then modules, parents before children);
    a module page lists a re-exported object with a link to that page (``api_aliases``)
    instead of a second copy. ``api_constants`` are the ``__all__`` entries that are neither
    classes nor functions nor modules, documented on their module's page.
    """
    import importlib
    import inspect
    import re
    from pathlib import Path

    here = Path(__file__).parent
    pages = [(here / page).read_text() for page in ("api.md", "internals.md")]
    entries = [e for text in pages for e in re.findall(r"^ {3}([\w.]+)$", text, re.M)]
    modules, owner = [], {}
    for entry in entries:
        try:
            modules.append(importlib.import_module(f"pymc_birl.{entry}").__name__)
        except ImportError:
            obj = getattr(importlib.import_module("pymc_birl"), entry)
            owner[id(obj)] = f"pymc_birl.{entry}"
    constants: dict[str, list[str]] = {}
    aliases: dict[str, dict[str, str]] = {}
    for modname in sorted(modules, key=lambda m: (m.count("."), m)):
        mod = importlib.import_module(modname)
        for name in getattr(mod, "__all__", []):
            obj = getattr(mod, name)
            if inspect.ismodule(obj):
                continue
            if inspect.isclass(obj) or inspect.isfunction(obj):
                full = owner.setdefault(id(obj), f"{modname}.{name}")
                if full != f"{modname}.{name}":
                    aliases.setdefault(modname, {})[name] = full
            else:
                constants.setdefault(modname, []).append(name)
    # A short name that exactly one documented object has: what a docstring's module-relative
    # reference (``:func:`fit``` in pymc_birl.inference.sampling) means when the page it is
    # rendered on (pymc_birl.sample) has another current module.
    short: dict[str, set[str]] = {}
    documented = list(owner.values())
    documented += [f"{m}.{n}" for m, names in constants.items() for n in names]
    for full in documented:
        short.setdefault(full.rsplit(".", 1)[-1], set()).add(full)
    unique = {name: fulls.pop() for name, fulls in short.items() if len(fulls) == 1}
    return {"api_constants": constants, "api_aliases": aliases, "api_unique_names": unique}


autosummary_context = _api_context()

# Every cross-reference must resolve (with -W an unresolved one fails the build), including
# the ones into other projects' documentation below.
nitpicky = True

# --------------------------------------------------------------------------- intersphinx
# CI and the developers' machines reach package registries only, not the web, and the build
# runs with -W, where a failed inventory download is a warning and so an error. Each project
# therefore has two inventory locations: the project's own objects.inv first, then a local
# copy in docs/_inventories/. sphinx.ext.intersphinx (sphinx/ext/intersphinx/_load.py,
# _fetch_inventory_group) tries the locations in order, stops at the first that loads, and
# warns only when *all* of them fail; a failed remote with a working local file is logged
# at INFO level. The local files are written by docs/_inventories/make_inventories.py, which
# finds the references these docs make into each project, checks each object against the
# installed package and records it under the project's real URL pattern; links are the same
# online and offline. Rerun it after adding a reference to a new object of these projects.
_INV = "_inventories/{}.inv"
intersphinx_mapping = {
    "python": ("https://docs.python.org/3/", (None, _INV.format("python"))),
    "numpy": ("https://numpy.org/doc/stable/", (None, _INV.format("numpy"))),
    "scipy": ("https://docs.scipy.org/doc/scipy/", (None, _INV.format("scipy"))),
    "xarray": ("https://docs.xarray.dev/en/stable/", (None, _INV.format("xarray"))),
    "arviz": ("https://python.arviz.org/en/stable/", (None, _INV.format("arviz"))),
    "pymc": ("https://www.pymc.io/projects/docs/en/stable/", (None, _INV.format("pymc"))),
    "pytensor": ("https://pytensor.readthedocs.io/en/latest/", (None, _INV.format("pytensor"))),
}
# Offline the download fails at once (no route, no DNS); online a slow server must not stall
# the build either.
intersphinx_timeout = 10

# --------------------------------------------------------------------------- notebooks
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence"]
myst_heading_anchors = 3
# "cache": a notebook runs when it changed since the last build (jupyter-cache, stored under
# docs/_build/.jupyter_cache); a clean build runs them all.
nb_execution_mode = "cache"
nb_execution_timeout = 600
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_merge_streams = True

# --------------------------------------------------------------------------- HTML
html_theme = "pydata_sphinx_theme"
html_title = "pymc_birl"
html_static_path = ["_static"]
html_css_files = ["custom.css"]
html_theme_options = {
    "navigation_depth": 2,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc"],
}


# --------------------------------------------------------------------------- docstring shims
def _join_multiline_types(lines: list[str]) -> None:
    """Join a numpydoc parameter type that spans lines (``name : {"a", "b",`` / ``"c"}``).

    numpydoc reads only the first line as the type, and docutils then warns about the
    indented rest.
    """
    import re

    i = 0
    while i < len(lines) - 1:
        if re.match(r"^\s*\*{0,2}\w+ : .*\{[^}]*$", lines[i]):
            while i + 1 < len(lines) and "}" not in lines[i]:
                lines[i] = lines[i].rstrip() + " " + lines.pop(i + 1).strip()
        i += 1


def _dot_products_in_summary(lines: list[str]) -> None:
    """``b . alpha`` in a first sentence becomes ``b · alpha``.

    autosummary ends the first sentence at a period followed by a space, even inside an
    inline literal, and then warns about the unterminated literal.
    """
    import re

    for j, line in enumerate(lines):
        if not line.strip():
            break
        lines[j] = re.sub(r"``[^`]*``", lambda m: m.group(0).replace(" . ", " \u00b7 "), line)


def _process_docstring(app, what, name, obj, options, lines) -> None:
    _join_multiline_types(lines)
    _dot_products_in_summary(lines)


def _resolve_alias(app, env, node, contnode):
    """A reference to a re-exported name (``pymc_birl.ops.q_star_op.q_star``, or ``q_star`` inside
    :mod:`pymc_birl.ops.q_star_op`) resolves to the page of the name it is documented under;
    so does a bare name that only one documented object has (``fit``, ``ConvergenceError``)."""
    if node.get("refdomain") != "py":
        return None
    aliases = {
        f"{mod}.{name}": full
        for mod, names in autosummary_context["api_aliases"].items()
        for name, full in names.items()
    }
    target = node["reftarget"].lstrip("~.")
    module = node.get("py:module") or ""
    unique = autosummary_context["api_unique_names"]
    if "." not in target and target in unique:
        aliases[target] = unique[target]
    for candidate in (target, f"{module}.{target}"):
        if candidate in aliases:
            py = env.domains["py"]
            return py.resolve_xref(
                env,
                node["refdoc"],
                app.builder,
                node["reftype"],
                aliases[candidate],
                node,
                contnode,
            )
    return None


def _quiet_unexecuted_notebooks(app, config) -> None:
    """With ``-D nb_execution_mode=off`` (the quick build) no notebook has run, so none carries
    the kernel's ``language_info`` and myst-nb warns once per code cell that it has no lexer.
    Only then are those warnings silenced; an executed build keeps them."""
    if config.nb_execution_mode == "off":
        config.suppress_warnings = [*config.suppress_warnings, "myst-nb.lexer"]


def setup(app):
    app.connect("config-inited", _quiet_unexecuted_notebooks)
    # before numpydoc (priority 500), which parses the sections
    app.connect("autodoc-process-docstring", _process_docstring, priority=100)
    app.connect("missing-reference", _resolve_alias)

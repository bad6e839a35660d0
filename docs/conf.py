"""Sphinx configuration for the pymc_birl documentation."""

from importlib.metadata import version as _version

project = "pymc_birl"
author = "pymc_birl developers"
release = _version("pymc-birl")
version = release

extensions = [
    "myst_nb",
    "numpydoc",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
]
# Intersphinx is left out on purpose: CI reaches only package registries, so remote
# inventories cannot be fetched there (a later docs issue decides how to ship them).

autosummary_generate = True
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
nb_execution_mode = "cache"
nb_execution_timeout = 600
myst_enable_extensions = ["dollarmath", "colon_fence"]
exclude_patterns = ["_build", "api/generated/*.md"]

html_theme = "pydata_sphinx_theme"
html_title = "pymc_birl"

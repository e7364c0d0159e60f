"""Sphinx configuration of the castopt documentation site (``make docs``).

The site is the Markdown pages of ``docs/`` (MyST), the notebooks of ``notebooks/`` (through the
``docs/notebooks`` link, executed by myst-nb with a jupyter-cache) and an API reference generated
from the docstrings of every public module of ``castopt`` (autosummary, numpydoc).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import castopt  # noqa: E402

# The notebooks are executed by a Jupyter kernel that inherits this environment: a non-interactive
# backend there (``MPLBACKEND=Agg`` from the Makefile) would render no figure.
os.environ["MPLBACKEND"] = "module://matplotlib_inline.backend_inline"
# The kernel imports the castopt of this checkout, not an installed one.
os.environ["PYTHONPATH"] = os.pathsep.join(
    [str(ROOT), *filter(None, os.environ.get("PYTHONPATH", "").split(os.pathsep))])

project = "castopt"
author = "castopt developers"
copyright = "castopt developers"  # noqa: A001
release = castopt.__version__
version = release

extensions = [
    "myst_nb",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.viewcode",
    "sphinx.ext.mathjax",
    "numpydoc",
]

templates_path = ["_templates"]
exclude_patterns = [
    "_build",
    "**/.ipynb_checkpoints",
    # the raw output of `castopt montecarlo`, shown on montecarlo.md
    "montecarlo_results/*.md",
    "montecarlo_results/*/*.md",
]

# MyST: the Markdown pages and the notebooks' Markdown cells.
myst_enable_extensions = ["colon_fence", "deflist", "dollarmath"]
myst_heading_anchors = 3

# myst-nb: execute every notebook, cached by the hash of its code cells
# (docs/_build/.jupyter_cache: a notebook is executed again only when its code changed).
nb_execution_mode = "cache"
nb_execution_timeout = 900
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_merge_streams = True

# API reference: one page per public module (autosummary, recursive; see api/index.md).
autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {
    "members": True,
    "show-inheritance": True,
    # a package's page documents what the package defines; what it re-exports from its modules
    # is documented once, on the module's page
    "ignore-module-all": True,
}
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_class_signature = "mixed"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_attributes_as_param_list = False

html_theme = "furo"
html_title = f"castopt {release}"
html_static_path: list[str] = []

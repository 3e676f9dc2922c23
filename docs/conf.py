"""Sphinx configuration of the ipmd documentation site (``make docs``).

Built offline and strictly: ``sphinx-build -W --keep-going -n docs build/docs`` (warnings are
errors, every cross-reference must resolve). Nothing is fetched: no intersphinx, and the notebooks
are not executed; ``_ext/ipmd_docs.py`` converts them with jupytext at build time and attaches the
committed figures and tables of ``paper_figures/`` as their outputs, and writes the command line's
``--help`` text, both into the git-ignored ``_generated/``.
"""

import sys
from importlib.metadata import version as _version
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS / "_ext"))

project = "ipmd"
author = "The ipmd developers"
copyright = "2026, The ipmd developers"
release = _version("ipmd")
version = release

extensions = [
    "myst_nb",  # Markdown pages (myst-parser) and the rendered notebooks
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "numpydoc",
    "sphinx_design",
    "ipmd_docs",  # _ext/ipmd_docs.py: the notebooks and the CLI help, generated; docstring aliases
]

root_doc = "index"
exclude_patterns = ["_ext", "**/.ipynb_checkpoints", "_generated/cli"]
templates_path = []

# --- strictness --------------------------------------------------------------------------------
nitpicky = True
# Types are prose in the numpydoc sections (numpydoc_xref_param_type is off) and signatures are
# shown without annotations, so the only references to other projects are these, written in
# docstrings; without intersphinx (the build is offline) they cannot resolve. Every reference to
# ipmd must.
nitpick_ignore = [
    ("py:func", "sympy.lambdify"),
    ("py:func", "scipy.optimize.differential_evolution"),
]

# --- Markdown and notebooks (myst-parser, myst-nb) ---------------------------------------------
myst_enable_extensions = ["colon_fence", "deflist"]
myst_heading_anchors = 3  # links to #a-section in the pages, as GitHub renders them
nb_execution_mode = "off"  # the notebooks take 8 minutes; their committed outputs are attached
nb_merge_streams = True

# --- the API reference (autodoc + numpydoc) ----------------------------------------------------
autodoc_default_options = {"members": True, "member-order": "bysource"}
autodoc_typehints = "none"  # numpydoc's Parameters sections carry the types, with their shapes
autosummary_generate = False
numpydoc_show_class_members = False  # autodoc documents the members; no second table per class
numpydoc_xref_param_type = False  # types like "(n_tasks, n_states) array" are prose, not references
numpydoc_validation_checks = set()

# --- HTML ---------------------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"ipmd {release}"
html_theme_options = {
    "navbar_align": "left",
    "header_links_before_dropdown": 6,
    "show_toc_level": 2,
    "navigation_with_keys": False,
    "secondary_sidebar_items": ["page-toc"],
    "footer_start": ["copyright"],
    "footer_end": [],
}
html_sidebars = {"index": []}
html_show_sourcelink = False
html_copy_source = False
html_last_updated_fmt = None

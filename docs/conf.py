"""Sphinx configuration: the hybrid_drake site, built from docs/ (Markdown
through MyST; the tutorial notebook through MyST-NB, executed afresh in every
build, so its outputs on the site are the code's and an error in a cell
fails the build) and the package's docstrings (autodoc).

    sphinx-build -W -b html docs docs/_build/html
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS / "_ext"))            # the pydrake_system directive
sys.path.insert(0, str(DOCS.parent))              # the package from this checkout
# ... for the notebook's kernel too, so the tutorial runs the code autodoc documents.
os.environ["PYTHONPATH"] = os.pathsep.join([str(DOCS.parent), *filter(None, [os.environ.get("PYTHONPATH")])])
os.environ.setdefault("MPLBACKEND", "agg")

import hybrid_drake  # noqa: E402  (after the path, so the checkout's package is documented)

project = "hybrid_drake"
author = "hybrid_drake contributors"
copyright = "hybrid_drake contributors, BSD-3-Clause"
release = hybrid_drake.__version__

extensions = [
    "myst_nb",                    # Markdown (myst-parser) and notebooks
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "pydrake_system",
    "plain_docstrings",
]

source_suffix = {".md": "myst-nb", ".ipynb": "myst-nb"}
root_doc = "index"
exclude_patterns = ["_build", "_ext", "**.ipynb_checkpoints", "Thumbs.db", ".DS_Store"]

myst_enable_extensions = ["dollarmath", "deflist"]
myst_heading_anchors = 3
nb_execution_mode = "force"         # every build runs the tutorial (about 20 s)
nb_execution_raise_on_error = True  # a cell that raises fails the build
nb_execution_timeout = 300
nb_merge_streams = True

autodoc_member_order = "bysource"
autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": False}
autodoc_typehints = "description"
# The pydrake signatures and the blocks' template machinery carry types that
# Sphinx cannot resolve to a target; a reference to them is not a broken link.
nitpicky = False
suppress_warnings = ["myst.header"]

html_theme = "alabaster"
html_static_path = []
html_title = "hybrid_drake"


def _skip_pydrake_members(app, what, name, obj, skip, options):
    """Leave out what a block inherits from Drake's ``LeafSystem``: the
    scalar conversions every instantiation of a ``TemplateSystem`` carries
    (``ToAutoDiffXd``, ``ToScalarTypeMaybe``, ...), documented by Drake."""
    module = getattr(obj, "__module__", None) or ""
    if what == "class" and (name.startswith("To") or module.startswith("pydrake")):
        return True
    return None


def setup(app):
    app.connect("autodoc-skip-member", _skip_pydrake_members)

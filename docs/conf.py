"""Sphinx configuration of the pemvbi documentation (built offline, warnings as errors:
tests/test_docs.py)."""

import os
import re
import sys
from pathlib import Path

#: The repository whose packages are documented (PEMVBI_ROOT: a build of a copy of docs/).
ROOT = Path(os.environ.get("PEMVBI_ROOT", Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(ROOT))

import pem  # noqa: E402

project = "pemvbi"
author = "the pemvbi developers"
copyright = "2026, the pemvbi developers"
release = version = pem.__version__

extensions = ["sphinx.ext.autodoc", "sphinx.ext.autosummary", "numpydoc", "myst_parser"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build"]
templates_path = ["_templates"]

autosummary_generate = True
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "none"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
myst_heading_anchors = 3
suppress_warnings = ["myst.header"]

html_theme = "pydata_sphinx_theme"
html_title = "pemvbi"
html_theme_options = {"navigation_with_keys": False, "show_prev_next": False}
html_static_path = []

# Docstrings write their mathematics as plain text, readable in help(): |x| is an absolute
# value and a trailing underscore an index (M_:p), never reStructuredText's substitutions and
# references. Both are escaped here before numpydoc and docutils read the docstring.
_BAR = re.compile(r"(?<!\\)\|(?=\S)|(?<=\S)(?<!\\)\|")
_TRAILING_UNDERSCORE = re.compile(r"(?<=\w)_(?=[^\w`]|$)")


def _plain_text_mathematics(app, what, name, obj, options, lines):
    for i, line in enumerate(lines):
        lines[i] = _TRAILING_UNDERSCORE.sub(r"\\_", _BAR.sub(r"\\|", line))


def setup(app):
    app.connect("autodoc-process-docstring", _plain_text_mathematics, priority=100)

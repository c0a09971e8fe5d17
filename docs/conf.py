"""Sphinx configuration: the Markdown pages of docs/ and an API reference generated
from the package's numpydoc docstrings.  ``python -m sphinx -W -b html docs OUT``
builds it; tests/test_docs.py does so with warnings as errors."""

project = "flatinput"
author = "the flatinput developers"
extensions = ["myst_parser", "sphinx.ext.autodoc", "numpydoc"]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
exclude_patterns = ["_build"]
html_theme = "alabaster"
myst_heading_anchors = 3              # GitHub's heading links (#the-public-grid) work here too
numpydoc_show_class_members = False       # members are listed by autodoc
numpydoc_validation_checks: set = set()
autodoc_member_order = "bysource"

"""Sphinx configuration: the guide (these Markdown pages) and the API reference from the
numpydoc docstrings.  Built by tests/test_docs.py with warnings as errors."""

project = "granmech"
author = "the granmech developers"
extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.mathjax",
              "matplotlib.sphinxext.plot_directive"]
# the figures of the guide are drawn from the repository's data at build time (never committed)
plot_include_source = False
plot_html_show_source_link = False
plot_html_show_formats = False
plot_formats = [("png", 110)]
source_suffix = {".md": "markdown"}
master_doc = "index"
exclude_patterns = ["_build"]
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False
autodoc_member_order = "bysource"
autodoc_typehints = "none"
myst_heading_anchors = 3
suppress_warnings = ["myst.header"]
html_theme = "alabaster"

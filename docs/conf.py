"""Sphinx configuration of sb3_vds's documentation (``make docs``: warnings are errors)."""

import os
import sys

sys.path.insert(0, os.path.abspath(".."))

with open(os.path.join(os.path.dirname(__file__), "..", "sb3_vds", "version.txt")) as file_handler:
    release = file_handler.read().strip()

project = "sb3_vds"
author = "sb3_vds developers"
copyright = "2026, sb3_vds developers"
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
myst_heading_anchors = 3
exclude_patterns = ["_build"]
html_theme = "sphinx_rtd_theme"
html_title = f"sb3_vds {release}"
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "show-inheritance": True}
# The library's docstrings refer to SB3's classes, which this build does not document.
nitpicky = False

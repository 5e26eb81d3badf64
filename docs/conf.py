"""Sphinx configuration: ``sphinx-build -W -b html docs docs/_build/html``."""

import os
import sys

sys.path.insert(0, os.path.abspath(".."))

project = "helfrich"
author = "helfrich developers"
extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.mathjax", "myst_parser"]
myst_enable_extensions = ["dollarmath", "amsmath"]  # $...$ and $$...$$ render as math (MathJax)
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "_generated", "examples"]
napoleon_numpy_docstring = True
napoleon_google_docstring = False
napoleon_use_rtype = False
autodoc_member_order = "bysource"
autodoc_typehints = "none"
myst_heading_anchors = 3
html_theme = "alabaster"
# the command-line reference is the parsers' own help, regenerated at every build so it cannot drift
_generated = os.path.join(os.path.dirname(__file__), "_generated")
os.makedirs(_generated, exist_ok=True)
from helfrich.cli import chart as _chart, relax as _relax, sweep as _sweep  # noqa: E402

os.environ["COLUMNS"] = "100"
for _name, _module in (("helfrich-relax", _relax), ("helfrich-sweep", _sweep), ("helfrich-chart", _chart)):
    with open(os.path.join(_generated, f"{_name}.txt"), "w") as _fh:
        _fh.write(_module.build_parser().format_help())

suppress_warnings = ["myst.xref_missing"]  # links into ../benchmarks and ../README stay plain text

"""Sphinx configuration of the corridor-nmpc documentation site.

Build: ``python -m sphinx -W --keep-going -b html docs _build/html`` (warnings are errors). The
generated pages (API, CLI, tables, examples) are written by ``docs/generate.py`` first, from the
installed code; nothing here executes notebooks or examples.
"""

from __future__ import annotations

import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS.parent))
sys.path.insert(0, str(DOCS))

import generate  # noqa: E402  (docs/generate.py)

from corridor_env._version import __version__  # noqa: E402

generate.generate()

project = "corridor-nmpc"
author = "corridor-nmpc contributors"
copyright = "corridor-nmpc contributors, MIT licence"  # noqa: A001
release = __version__
version = ".".join(__version__.split(".")[:2])

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "docstrings"]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
myst_enable_extensions = ["colon_fence", "dollarmath", "deflist"]
myst_heading_anchors = 4
suppress_warnings = []

# Run outputs kept beside the published documents, not pages of the site.
# solvers/threads.md and solvers/rti_closed_loop.md have no title of their own: results/ includes them.
exclude_patterns = ["_build", "solvers/threads.md", "solvers/rti_closed_loop.md", "rl/runs", "rl/trials/*/",
                    "**/.ipynb_checkpoints", "generate.py", "docstrings.py"]

# API reference: the docstrings are plain prose with ``code`` (no Args/Returns sections).
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_typehints = "description"
autodoc_typehints_format = "short"
autodoc_member_order = "bysource"
autoclass_content = "class"
add_module_names = False
# Google-style sections (``Attributes:`` of the records, ``Args:`` inherited from Gymnasium).
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_ivar = True

html_theme = "furo"
html_title = f"corridor-nmpc {release}"
html_static_path = ["_static"]
html_show_sourcelink = False

"""Sphinx configuration of pmctl's documentation site.

Build (as CI does, from the repository root)::

    python -m pip install ".[docs]"
    npm install --prefix docs/_build/mathjax --no-save --no-audit --no-fund mathjax@3.2.2
    sphinx-build -W --keep-going -n docs docs/_build/html

The build executes every notebook and every how-to page; an error in a cell
fails it. It reaches no network: see ``_ext/offline_inventories.py`` for the
cross-references into other projects' documentation and the MathJax section
below for the equations.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from sphinx.errors import ConfigError

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))

import offline_inventories  # noqa: E402 - found through the sys.path entry above

import pmctl  # noqa: E402

project = "pmctl"
author = "pmctl developers"
copyright = "pmctl developers"
release = pmctl.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.intersphinx",
    "sphinx.ext.mathjax",
    "numpydoc",
    "myst_nb",
    "api_pages",    # _ext/api_pages.py
    "gallery_cards",  # _ext/gallery_cards.py: the gallery's cards with thumbnails
]

exclude_patterns = ["_build", "_ext", "_templates", "**.ipynb_checkpoints"]
templates_path = ["_templates"]
nitpicky = True

# --- API reference -------------------------------------------------------------------
# docs/api/ is written when this configuration is read, before Sphinx looks for source
# files, from the __all__ lists of pmctl and of every public module of its layers
# (_ext/api_pages.py); it is not committed.
api_pages_package = "pmctl"
api_pages_folder = "api"
# the API index lists the layers in this order, lowest first (as tests/test_layers.py ranks them)
api_pages_layers = ["model", "blocks", "codegen", "sim", "identify", "studies", "app", "paper"]
autosummary_generate = True
autosummary_ignore_module_all = False
autodoc_default_options = {"member-order": "bysource"}
autodoc_typehints = "none"          # the numpydoc sections say the types, with units
numpydoc_show_class_members = False  # class pages list their own members (templates)
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = True
numpydoc_xref_aliases = {
    "NonlinearIOSystem": "control.NonlinearIOSystem",
    "InterconnectedSystem": "control.InterconnectedSystem",
    "TimeResponseData": "control.TimeResponseData",
    "mapping": "collections.abc.Mapping",
    "Path": "pathlib.Path",
}
# Words of numpydoc type descriptions that are prose, not names to link:
# "float, default 10.0", "list of dict", "default 0 and 600e3", '{"sine", "step"} or
# callable' (after a closing brace numpydoc keeps "or" as a word of its own).
numpydoc_xref_ignore = {"default", "optional", "of", "and", "or"}
nitpick_ignore = [
    # what ArgumentParser.add_subparsers returns: private to argparse, not in Python's docs
    ("py:obj", "argparse._SubParsersAction"),
    # a block's valid range of a parameter (pmctl.blocks._block.Bound): private to the
    # blocks, met in the tuner's fields through the blocks' declared bounds
    ("py:obj", "Bound"),
    ("py:obj", "pmctl.blocks._block.Bound"),
    ("py:class", "pmctl.blocks._block.Bound"),
]

# --- Cross-references into other projects, offline ----------------------------------
# CI and the developers' machines have no network besides package registries, so
# intersphinx cannot download objects.inv; small inventories of the objects these
# pages refer to are written locally instead, with the projects' real URLs.
intersphinx_mapping = offline_inventories.intersphinx_mapping(HERE / "_build" / "inventories")

# --- Notebooks and executable pages (myst-nb) ----------------------------------------
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence"]
myst_heading_anchors = 3
nb_execution_mode = "force"          # always run against the current code, never a cache
nb_execution_timeout = 600
nb_execution_raise_on_error = True   # an exception in any cell fails the build
nb_execution_show_tb = True
nb_render_markdown_format = "myst"   # the notebooks print Markdown tables
nb_merge_streams = True

# --- Equations, offline ----------------------------------------------------------------
# Sphinx loads MathJax from a CDN by default, which an offline browser (or a machine
# without network) cannot reach. The site ships MathJax 3 itself: CI installs it
# from the npm registry into docs/_build/mathjax (not committed), and the one
# self-contained file tex-svg-full.js (every TeX extension, SVG output, no font
# files) is copied into _static. PMCTL_MATHJAX_DIR may point to another copy of
# MathJax 3's es5 folder.
MATHJAX_DIR = Path(os.environ.get(
    "PMCTL_MATHJAX_DIR", HERE / "_build" / "mathjax" / "node_modules" / "mathjax" / "es5"))
MATHJAX_FILE = MATHJAX_DIR / "tex-svg-full.js"
if not MATHJAX_FILE.is_file():
    raise ConfigError(
        f"MathJax 3 not found at {MATHJAX_FILE}; install it with\n"
        "    npm install --prefix docs/_build/mathjax --no-save --no-audit --no-fund "
        "mathjax@3.2.2\nor set PMCTL_MATHJAX_DIR to the es5 folder of a MathJax 3 copy")
mathjax_path = MATHJAX_FILE.name
html_static_path = [str(MATHJAX_FILE)]

# --- HTML ----------------------------------------------------------------------------
html_theme = "furo"
html_title = f"pmctl {release}"
html_show_sourcelink = False
html_theme_options = {"navigation_with_keys": True}

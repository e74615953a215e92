"""Sphinx configuration of the usm-dyn site (``make docs`` builds it into ``build/docs/html``).

Three things are made at build time, never committed:

- the API reference (``docs/api/``), one page per public namespace, from its
  ``__all__`` (``usm_api``): a name added to a flat API gets its entry;
- the gallery (``docs/auto_examples/``), the scripts of ``docs/examples``
  executed by sphinx-gallery, their figures drawn by the build;
- the command line's reference (``cli.md``), every command's ``--help`` from the parser;
- the map from thesis equations to the code (``docs/api/equations.md``),
  collected from the docstrings' "thesis (x.y)" citations.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # the site's own extension (_ext.py)

from _ext import API  # noqa: E402

from usm_dyn.version import __version__  # noqa: E402

matplotlib.use("Agg")  # the build draws figures without a display

project = "usm-dyn"
author = "usm-dyn developers"
copyright = "2026, usm-dyn developers"
release = version = __version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
    "sphinx_gallery.gen_gallery",
    "matplotlib.sphinxext.plot_directive",
    "_ext",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
# The reports' sidecars (JSON, CSV, parquet) and the runs a study leaves are not pages.
# The gallery reads its scripts itself (examples/); sphinx-gallery writes the pages (auto_examples/).
# The reports' summary tables (no title; their pages quote them) are data, not pages.
exclude_patterns = ["_build", "**/batch", "examples", "thesis-motion/comparison.md", "thesis-valve/summary.md"]

html_theme = "furo"
html_title = f"usm-dyn {release}"
html_static_path: list[str] = []

# No math extension: MathJax comes from a CDN, and the site is read offline too; equations are code.
myst_enable_extensions = ["colon_fence"]
# Every heading down to level 4 is a link target (the reports link to their own sections).
myst_heading_anchors = 4

autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
# In the signature: "description" would repeat a dataclass's attributes as parameters.
autodoc_typehints = "signature"
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_ivar = True

# No network on the build machines: intersphinx would fetch numpy's, scipy's
# and casadi's inventories (none is bundled offline), so it is off and their
# names appear as code, not links.
intersphinx_mapping: dict = {}

# The site's own links and anchors are checked on the built pages (docs/test_site.py, run by
# make docs), with no network: Sphinx's linkcheck builder would fetch the external ones.

sphinx_gallery_conf = {
    "examples_dirs": "examples",
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    # Each script must end under a minute on two cores (its time is on its page).
    "min_reported_time": 0,
    "abort_on_example_error": True,
}

# Figures of the concepts page (``.. plot::``): drawn by the build, not committed.
plot_include_source = True
plot_html_show_source_link = False
plot_html_show_formats = False
plot_formats = [("png", 110)]

# The public namespaces whose ``__all__`` is the API reference (declared in _ext.py, which a test reads too).
usm_api = API

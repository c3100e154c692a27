"""Sphinx configuration of vtex's documentation site (``tools/docs.sh`` builds it)."""

import os
import sys
from pathlib import Path

import vtex

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))
os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")  # off-screen VTK for the gallery

project = "vtex"
author = "the vtex developers"
copyright = "2026, the vtex developers"
release = version = vtex.__version__

extensions = ["sphinx.ext.autodoc", "sphinx.ext.mathjax", "sphinx.ext.viewcode", "numpydoc", "myst_parser",
              "sphinx_gallery.gen_gallery"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "_ext", "auto_examples/*.ipynb", "auto_examples/*.py", "auto_examples/*.zip"]
myst_enable_extensions = ["dollarmath", "amsmath"]
myst_heading_anchors = 3

autodoc_member_order = "bysource"
autodoc_typehints = "none"  # the numpydoc sections carry the types
numpydoc_show_class_members = False
numpydoc_xref_param_type = False

html_theme = "furo"
html_title = f"vtex {release}"

# The gallery: gallery/*.py run once per build, their pictures shown after the block that writes
# them (docs/_ext/vtex_gallery.py). VTEX_DOCS_GALLERY=0 builds the pages without running them.
run_gallery = os.environ.get("VTEX_DOCS_GALLERY", "1") != "0"
sphinx_gallery_conf = {
    "examples_dirs": str(HERE.parent / "gallery"),
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/\d\d_",
    "ignore_pattern": r"/scenes/",
    "plot_gallery": run_gallery,
    "image_scrapers": ("vtex_gallery.scraper",),
    "reset_argv": "vtex_gallery.reset_argv",
    "download_all_examples": False,
    "abort_on_example_error": True,
    "only_warn_on_example_error": False,
    "within_subsection_order": "FileNameSortKey",
    "remove_config_comments": True,
    "show_memory": False,
}

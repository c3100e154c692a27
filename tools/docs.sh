#!/usr/bin/env bash
# Build the documentation site into docs/_build/html, warnings as errors:
#   pip install '.[docs]' && tools/docs.sh          # the guides, the API reference, the gallery run
#   VTEX_DOCS_GALLERY=0 tools/docs.sh               # the same pages without running the gallery (~1 min)
# Extra arguments go to sphinx-build (e.g. -E to rebuild everything).
set -euo pipefail
cd "$(dirname "$0")/.."
export VTK_DEFAULT_OPENGL_WINDOW="${VTK_DEFAULT_OPENGL_WINDOW:-vtkEGLRenderWindow}"
sphinx-build -W --keep-going -b html "$@" docs docs/_build/html
echo "open docs/_build/html/index.html"

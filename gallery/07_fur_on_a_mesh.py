"""
Fur on a real mesh
==================

``kind="prism"`` shells lay texels over any triangle mesh: here pyvista's ant, a mesh without
UVs, so each triangle reads the strand texel through a box projection (the coordinate plane
most facing it; see :class:`vtex.surfaces.TriMesh`). Heights that would fold a prism at the
thin legs are lowered there (``folds = "clamp"``). The scene file is
``gallery/scenes/fur_ant.toml``: ``vtex render fur_ant -o fur_ant.png``.

Run: ``python gallery/07_fur_on_a_mesh.py [OUT_DIR]``.
"""

# %%
import os
import sys
from pathlib import Path

import numpy as np

import vtex
from vtex.scenefile import load_scene

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
out.mkdir(parents=True, exist_ok=True)
scenes = vtex.examples.folder()  # the gallery's scene files, shipped with vtex

# %%
scene, options = load_scene(scenes / "fur_ant.toml")
(shell,) = scene.shells
lowered = np.count_nonzero(shell.heights < shell.heights.max() - 1e-12)
scale = float(os.environ.get("VTEX_GALLERY_SCALE", 1))  # 1; CI's docs build sets 0.5: a quarter of the pixels
w, h = (round(scale * n) for n in options["size"])
image = vtex.render(scene, w, h, progress=True, **options.get("render", {}))
image.save(out / "fur_ant.png")
print(f"wrote {out / 'fur_ant.png'}: {len(shell.deformations)} prism cells over {shell.surface}, "
      f"{lowered} vertex heights lowered by the fold clamp, {image.metadata['seconds']} s")

"""
Fur on a torus and grass on a terrain, from scene files
=======================================================

Two scene files in ``gallery/scenes`` (TOML: camera, lights, texels, shells, meshes), each a
shell of texels laid over a base surface by ``Shell.from_surface``: tricubic cells over a
torus, combed upwards, and trilinear cells over a heightfield. The same files render from the
command line: ``vtex render fur_torus -o fur_torus.png``.

Run: ``python gallery/05_fur_and_grass.py [OUT_DIR]``.
"""

# %%
import os
import sys
from pathlib import Path

import vtex
from vtex.scenefile import load_scene

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
out.mkdir(parents=True, exist_ok=True)
scenes = vtex.examples.folder()  # the gallery's scene files, shipped with vtex
scale = float(os.environ.get("VTEX_GALLERY_SCALE", 1))  # 1; CI's docs build sets 0.5: a quarter of the pixels

# %%
for name in ("fur_torus", "grass_terrain"):
    scene, options = load_scene(scenes / f"{name}.toml")
    cells = sum(len(s.deformations) for s in scene.shells)
    w, h = (round(scale * n) for n in options["size"])
    image = vtex.render(scene, w, h, progress=True, **options.get("render", {}))
    image.save(out / f"{name}.png")
    print(f"wrote {out / (name + '.png')}: {cells} cells, one copy of each texel, {image.metadata['seconds']} s")

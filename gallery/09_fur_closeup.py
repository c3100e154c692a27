"""
A close-up of fur: the ellipsoidal reflectance model
====================================================

The same scene (``gallery/scenes/fur_closeup.toml``) rendered twice: with each voxel's normal
carried by ``J^-T`` (the paper's section 3), and with the paper's section 4, where each voxel's
reflectance ellipsoid (a long thin one along a strand) is carried into the scene by the cells'
Jacobian, its apparent ellipse is sampled and Phong is averaged over the visible normals, the
strands are more transparent along their length than across it, and curved shadow rays from
the voxels let the strands shadow each other. The highlight then runs across the strands
where the combing bends them. ``vtex render fur_closeup -o fur.png``
renders the second.

Run: ``python gallery/09_fur_closeup.py [OUT_DIR]``.
"""

# %%
import os
import sys
from pathlib import Path

import numpy as np

import vtex
from vtex.image import Image
from vtex.scenefile import load_scene

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
out.mkdir(parents=True, exist_ok=True)
scene, options = load_scene(vtex.examples.path("fur_closeup"))
scale = float(os.environ.get("VTEX_GALLERY_SCALE", 1))  # 1; CI's docs build sets 0.5: a quarter of the pixels
w, h = (round(scale * n) for n in options["size"])

# %%
# Both antialiased alike (options["render"] holds vtex.antialias.DEFAULT's spp and lod, the file setting none).
normal = vtex.render(scene, w, h, progress=True, **vtex.antialias.DEFAULT)     # section 3: one normal per voxel
ellipsoid = vtex.render(scene, w, h, progress=True, **options["render"])       # section 4, with shadows
both = np.concatenate([normal.rgba, ellipsoid.rgba], axis=1)
Image(both, {}, {}).save(out / "fur_closeup.png")
print(f"wrote {out / 'fur_closeup.png'}: normals {normal.metadata['seconds']} s, ellipsoids and volume shadows "
      f"{ellipsoid.metadata['seconds']} s")

"""
Fur before any mesh: a seeded tuft of strands, plain and bent
=============================================================

``vtex.author.tuft`` grows polylines (seeded: the same seed gives the same tuft);
``vtex.author.strands`` voxelizes them as thin cylinders: density from the fibre volume in
each voxel, and a reflectance ellipsoid per voxel fitted to the fibre directions (a long thin
ellipsoid along the strands). The renderer casts curved shadow rays through the tuft.

Run: ``python gallery/03_fur_tuft.py [OUT_DIR]``
"""

# %%
import sys
from pathlib import Path

import numpy as np

import vtex
from vtex.author import strands, tuft

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
out.mkdir(parents=True, exist_ok=True)

# %%
# 400 curly strands, voxelized at 128^3.
curves = tuft(count=400, seed=2, curl=1.0, spread=0.25)
texel = strands(curves, radius=0.004, resolution=128)
print(texel, f"{sum(len(c) for c in curves)} polyline points")

# %%
# The ellipsoids follow the strands: in voxels near the roots (w < 0.1) the longest axis is
# close to vertical, as the strands are.
e = texel.ellipsoids()
level = texel.level(texel.levels)
roots = (level["density"] > 0) & (np.arange(128)[None, None, :] < 13)
print(f"median |longest axis . w| near the roots: {np.median(np.abs(e['axes'][roots][:, 2, 2])):.3f}")

# %%
cells = [vtex.deform.Affine.box([-1.2, 0, 0], [1, 1, 1]), vtex.deform.Bend(curvature=1.2, offset=[0.2, 0, 0])]
scene = vtex.Scene(
    camera=vtex.Camera(eye=(-0.2, -2.6, 1.6), target=(-0.1, 0.5, 0.45), fov=40),
    shells=[vtex.Shell.from_cells(cells, texel, kappa=300)],
    meshes=[vtex.Mesh.plane(center=(0, 0.5, 0), size=6, tiles=12)],
    lights=[vtex.DirectionalLight((0.5, -0.3, -1.0))],
)
image = vtex.render(scene, 768, 384, progress=True, **vtex.antialias.DEFAULT)  # antialiased: docs/core.md
image.save(out / "tuft.png")
print(f"wrote {out / 'tuft.png'} ({image.metadata['seconds']} s)")

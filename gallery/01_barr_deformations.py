"""
Barr's twist, bend and taper, and where the evaluations go
==========================================================

The same texel in four cells: the identity, a twist of 1.5 rad, a bend and a taper. Barr's
deformations have closed-form inverses, which is what the Newton inverse is tested against.
The second picture is the ``evals`` AOV: T/J evaluations per pixel, where the curved walk
spends its work.

Run: ``python gallery/01_barr_deformations.py [OUT_DIR]``
"""

# %%
import sys
from pathlib import Path

import numpy as np

import vtex
from vtex.demo import demo_texel

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
out.mkdir(parents=True, exist_ok=True)
texel = demo_texel(128)

# %%
# Four cells side by side: each Barr map is followed by a placement (here a translation).
cells = [
    vtex.deform.Affine.box([-2.4, 0, 0], [1, 1, 1]),
    vtex.deform.Twist(rate=1.5, offset=[-1.2, 0, 0]),
    vtex.deform.Bend(curvature=0.9, offset=[0.0, 0, 0]),
    vtex.deform.Taper(rate=-0.5, offset=[1.4, 0, 0]),
]
for c in cells:
    print(f"{type(c).__name__:8s} min det J = {c.min_det()[0]:.3f}")

# %%
# The Newton inverse against the closed form, on random points of each cell.
rng = np.random.default_rng(0)
U = rng.uniform(0, 1, (1000, 3))
for c in cells:
    X = c.forward(U)
    newton = c.inverse(X)
    print(f"{type(c).__name__:8s} |Newton - closed form| = {np.abs(newton.U - c.exact_inverse(X)).max():.1e}, "
          f"{newton.iterations.mean():.1f} evaluations per point from the cell's centre")

# %%
# Render: curved rays through every cell, shadows on the floor.
scene = vtex.Scene(
    camera=vtex.Camera(eye=(-0.2, -3.6, 2.2), target=(-0.2, 0.5, 0.5), fov=45),
    shells=[vtex.Shell.from_cells(cells, texel, kappa=600, specular=0.35, shininess=40)],
    meshes=[vtex.Mesh.plane(center=(0, 0.6, 0), size=9, tiles=18, specular=0.05)],
    lights=[vtex.DirectionalLight((0.6, -0.4, -0.9), intensity=0.9),
            vtex.PointLight((-3.0, -3.0, 3.0), intensity=0.25)],
)
image = vtex.render(scene, 1024, 448, progress=True, **vtex.antialias.DEFAULT)  # antialiased: docs/core.md
image.save(out / "barr.png")
image.save(out / "barr.exr")

# %%
# The evaluations AOV as a heat map (black: none; white: the most), written as a PNG. It comes
# from one ray a pixel: the antialiased picture's adaptive samples would add their own map (the
# edges of the floor's tiles) to the walk's.
work = vtex.render(scene, 1024, 448, progress=True, spp=1, lod=vtex.antialias.DEFAULT["lod"])
evals = work.aovs["evals"]
heat = np.sqrt(evals / max(evals.max(), 1))
rgba = np.stack([heat, heat ** 2, 0.3 * heat, np.ones_like(heat)], axis=-1).astype(np.float32)
vtex.Image(rgba ** 2.2).save(out / "barr_evals.png")  # undo the sRGB curve: show the map as computed
crossings = work.aovs["crossings"].sum()
print(f"{evals.sum() / crossings:.2f} T/J evaluations per slice crossing over the image, "
      f"{image.metadata['seconds']} s")

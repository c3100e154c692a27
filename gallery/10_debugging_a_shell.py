"""
Debugging a shell: finding a fold and fixing it
===============================================

Grass over a terrain with a dimple, a bowl much tighter than the grass is tall. Offsetting the
bottom of a concave bowl along its normals by more than its radius of curvature turns the
cells inside out: ``det J <= 0``, the map is no longer bijective, and the renderer cannot
make sense of them. ``Shell.from_surface`` refuses such a shell; here we build it anyway,
knowingly (``folds="ignore"``), see how it renders, find the folded cells with :mod:`vtex.viz`, look at a ray and
at the octree leaves through one of them, and fix it with ``folds="clamp"``.

Writes ``debug_render.png`` (the folded shell, its evaluations and cell ids), ``debug_cells.png``
(cells coloured by min det J, folds outlined), ``debug_ray.png``, ``debug_leaves.png`` and
``debug_fixed.png`` (the clamped shell's cells and render).

Run: ``python gallery/10_debugging_a_shell.py [OUT_DIR]``
"""

# %%
import os
import sys
from pathlib import Path

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")  # off-screen VTK without a display

import numpy as np

import vtex
from vtex import viz

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
out.mkdir(parents=True, exist_ok=True)

# %%
# A 2 x 2 terrain with a dimple (depth 0.35, radius of curvature 0.14 at its bottom), 24 x 24
# tricubic cells, and blades 0.45 tall: three times what the bottom of the bowl allows.
x = np.linspace(-1, 1, 25)
X, Y = np.meshgrid(x, x, indexing="ij")
terrain = vtex.surfaces.heightfield(-0.35 * np.exp(-(X ** 2 + Y ** 2) / 0.1), size=2)
blades = vtex.author.strands(vtex.author.tuft(count=60, seed=4, spread=0.4, height=0.95), radius=0.02,
                             resolution=32, albedo_root=(0.10, 0.22, 0.05), albedo_tip=(0.45, 0.65, 0.20))
height = 0.45

# %%
# The shell's fold check refuses it, naming the cells and how far their height may go.
try:
    vtex.Shell.from_surface(terrain, height, blades, kind="tricubic")
except vtex.mapping.FoldError as exc:
    print("from_surface refused the shell:", str(exc)[:300], "...")

# %%
# Built knowingly with folds="ignore": the same cells, folds and all.
folded_shell = vtex.Shell.from_surface(terrain, height, blades, kind="tricubic", folds="ignore", kappa=120)
camera = vtex.Camera(eye=(2.4, -2.6, 2.3), target=(0, 0, -0.1), fov=36)
lights = [vtex.DirectionalLight((-0.4, 0.6, -1.0)), vtex.PointLight((2, -2, 3), intensity=0.3)]
scene = vtex.Scene(camera=camera, shells=[folded_shell], meshes=[folded_shell.base_mesh()], lights=lights)
size = (320, 240)
image = vtex.render(scene, *size)
# The render and two AOVs: T/J evaluations pile up where the cells fold; the first cell id.
picture = viz.plot(viz.aov(image, "evals"), viz.aov(image, "cell_id"), window_size=(640, 240))
render8 = (np.clip(image.rgba[..., :3], 0, 1) ** (1 / 2.2) * 255).astype(np.uint8)
vtex.Image(np.concatenate([np.concatenate([render8, picture], 1) / 255.0,
                           np.ones((240, 960, 1))], -1).astype(np.float32) ** 2.2).save(out / "debug_render.png")
print(f"folded render: {image.metadata['seconds']} s, {image.aovs['evals'].sum() / image.aovs['crossings'].sum():.2f} "
      f"evaluations per crossing, at most {image.aovs['evals'].max():.0f} in one pixel; "
      f"{image.metadata['stuck_pixels']} pixels hold a walk the core's guards ended (the 'stuck' AOV: a folded "
      "cell's walk may have no way on, and a vtex.StuckRayWarning says where)")

# %%
# The cells, coloured by the smallest det J over the fold check's lattice: the folded ones are
# red (det J < 0) and outlined, at the bottom of the bowl.
grid = viz.cells(folded_shell)
flags = np.asarray(grid["folded"], bool)
bad = np.unique(grid["cell_id"][flags])
worst = bad[np.argmin([folded_shell.deformations[c].min_det()[0] for c in bad])]
print(f"{len(bad)} folded cells of {len(folded_shell.deformations)}: {bad.tolist()}; the worst, cell {worst}, "
      f"has min det J {folded_shell.deformations[worst].min_det()[0]:.3g}")
viz.plot(grid, camera=camera, window_size=(800, 600), title="min det J: folded cells outlined",
         screenshot=out / "debug_cells.png")

# %%
# One ray through the worst cell: the pixel whose first cell it is, nearest the image centre.
ys, xs = np.nonzero(image.aovs["cell_id"] == worst)
if len(xs) == 0:  # hidden behind other cells: any folded cell the picture shows
    ys, xs = np.nonzero(np.isin(image.aovs["cell_id"], bad))
k = np.argmin((xs - size[0] / 2) ** 2 + (ys - size[1] / 2) ** 2)
view = viz.ray(scene, (int(xs[k]), int(ys[k])), size)
rec = view.record
print(f"ray of pixel ({xs[k]}, {ys[k]}): {len(rec['t'])} crossings through cells {sorted(set(rec['cell'].tolist()))}, "
      f"Newton evaluations per crossing up to {rec['evals'].max(initial=0)}, "
      f"largest |T(U) - ray| {view.path['residual'].max(initial=0):.1e}")
viz.plot(view, window_size=(800, 600), title=f"the ray of pixel ({xs[k]}, {ys[k]})", screenshot=out / "debug_ray.png")

# %%
# The texel's octree leaves in the worst cell, at level 4, carried by its T: where the cell
# turns inside out, the blades' boxes are squeezed through each other near its top.
viz.plot(viz.leaves(folded_shell, int(worst), 4), window_size=(800, 600),
         title=f"cell {worst}: octree leaves at level 4", screenshot=out / "debug_leaves.png")

# %%
# The fix: folds="clamp" lowers the heights around the folded cells until none folds (lower the
# height everywhere, or smooth the terrain, are the other fixes the error message names).
fixed = vtex.Shell.from_surface(terrain, height, blades, kind="tricubic", folds="clamp", kappa=120)
fixed_grid = viz.cells(fixed)
assert not np.asarray(fixed_grid["folded"]).any()
print(f"clamped: heights from {fixed.heights.min():.3f} to {fixed.heights.max():.3f}; min det J over the shell "
      f"{fixed_grid['det_min'].min():.3g}, no folded cell")
fixed_scene = vtex.Scene(camera=camera, shells=[fixed], meshes=[fixed.base_mesh()], lights=lights)
fixed_image = vtex.render(fixed_scene, *size)
cells_picture = viz.plot(fixed_grid, camera=camera, window_size=size, legend=False)
render8 = (np.clip(fixed_image.rgba[..., :3], 0, 1) ** (1 / 2.2) * 255).astype(np.uint8)
vtex.Image(np.concatenate([np.concatenate([cells_picture, render8], 1) / 255.0, np.ones((240, 640, 1))],
                          -1).astype(np.float32) ** 2.2).save(out / "debug_fixed.png")
print(f"fixed render: {fixed_image.metadata['seconds']} s, "
      f"{fixed_image.aovs['evals'].sum() / fixed_image.aovs['crossings'].sum():.2f} evaluations per crossing, "
      f"{fixed_image.metadata['stuck_pixels']} stuck pixels")

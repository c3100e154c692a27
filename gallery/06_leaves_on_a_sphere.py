"""
Leaves on a sphere
==================

A texel of leaves built from implicit shapes (each leaf the intersection of four spheres: a
thin lens cut to an almond), three seeded variants in a :class:`vtex.TexelLibrary`, laid over
a sphere as tricubic cells, each showing one of four seeded looks (a quarter turn and a shift
in ``u, v``) of one of the texels. The leaves are laid out periodically (a leaf leaving the tile
through a wall comes back through the opposite one), so no gap follows the cell walls. The script writes the
library and a copy of ``gallery/scenes/leaves_sphere.toml`` beside it, then renders the
scene file, so the same picture renders from the command line:
``vtex render OUT_DIR/leaves_sphere.toml -o leaves.png``.

Run: ``python gallery/06_leaves_on_a_sphere.py [OUT_DIR]``.
"""

# %%
import os
import shutil
import sys
from pathlib import Path

import numpy as np

import vtex
from vtex import implicit
from vtex.scenefile import load_scene

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
out.mkdir(parents=True, exist_ok=True)
scenes = vtex.examples.folder()  # the gallery's scene files, shipped with vtex


# %%
# One leaf: a lens of thickness `t` (two spheres of radius R1 along z) cut to an almond of
# width `wd` (two spheres of radius R2 along x), tilted about x and turned about z.
def leaf(center, length, width, tilt, turn, colour):
    t, R1 = 0.035, 1.0
    R2 = (length ** 2 + width ** 2) / (4 * width)  # circles through the tips (+-length/2) and +-width/2
    c = np.zeros(3)
    lens = implicit.sphere(c + [0, 0, R1 - t / 2], R1, colour) & implicit.sphere(c - [0, 0, R1 - t / 2], R1, colour)
    almond = implicit.sphere(c + [R2 - width / 2, 0, 0], R2, colour) & implicit.sphere(c - [R2 - width / 2, 0, 0],
                                                                                           R2, colour)
    ca, sa, cb, sb = np.cos(tilt), np.sin(tilt), np.cos(turn), np.sin(turn)
    R = np.array([[cb, -sb, 0], [sb, cb, 0], [0, 0, 1]]) @ np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    return implicit.translate(implicit.rotate(lens & almond, R, center=(0, 0, 0)), center)


# The leaves of a texel lie anywhere on the tile (blue-noise centres on the periodic square), and
# a leaf reaching past a side wall comes back through the opposite one (its copy moved by a whole
# tile): the texel is periodic, like a pelt, so the shell may turn and shift it per cell
# (offsets = true in the scene file) without a gap along the cell walls.
def leaves(seed):
    rng = np.random.default_rng(seed)
    parts = []
    for k, (x, y) in enumerate(vtex.author.blue_noise(8, seed=seed)):
        length, width = rng.uniform(0.35, 0.5), rng.uniform(0.14, 0.2)
        tilt, turn = rng.uniform(0.3, 0.9), rng.uniform(0, 2 * np.pi)
        green = np.array([0.18, 0.42, 0.12]) * rng.uniform(0.7, 1.3) + [0.05 * k, 0.02 * k, 0]
        reach = length / 2 + 0.02
        for du in (-1, 0, 1):  # the copies that reach into the tile
            for dv in (-1, 0, 1):
                if -reach < x + du < 1 + reach and -reach < y + dv < 1 + reach:
                    parts.append(leaf([x + du, y + dv, 0.2 + 0.6 * k / 7], length, width, tilt, turn, green))
    return implicit.union(*parts)


library = vtex.TexelLibrary()
for seed in range(3):
    library.add(f"leaves_{seed}", vtex.Texel.from_implicit(leaves(seed), 64), seed=seed)
library.save(out / "leaves.vtexlib")
shutil.copy(scenes / "leaves_sphere.toml", out / "leaves_sphere.toml")

# %%
scene, options = load_scene(out / "leaves_sphere.toml")
cells = sum(len(s.deformations) for s in scene.shells)
scale = float(os.environ.get("VTEX_GALLERY_SCALE", 1))  # 1; CI's docs build sets 0.5: a quarter of the pixels
w, h = (round(scale * n) for n in options["size"])
image = vtex.render(scene, w, h, progress=True, **options.get("render", {}))
image.save(out / "leaves_sphere.png")
print(f"wrote {out / 'leaves_sphere.png'}: {cells} tricubic cells, {len(library)} texels, "
      f"{image.metadata['seconds']} s")

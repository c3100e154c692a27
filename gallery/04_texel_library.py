"""
A texel library from meshes, implicits and strands, rendered together
=====================================================================

One library, three sources: a nut shipped with pyvista (voxelized from its mesh), the CSG
cube of the demo (implicit), and a grass clump (strands), plus seeded variants of the clump.
Saved as one ``.vtexlib`` file, read back, and tiled over a row of cells, some of them bent
or twisted.

Run: ``python gallery/04_texel_library.py [OUT_DIR]`` (needs pyvista for the mesh file).
"""

# %%
import sys
from pathlib import Path

import pyvista

import vtex
from vtex import implicit
from vtex.author import clump, strands

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
out.mkdir(parents=True, exist_ok=True)

# %%
# Build the library.
lib = vtex.TexelLibrary()
lib.add("nut", vtex.Texel.from_mesh(Path(pyvista.__file__).parent / "examples" / "nut.ply", resolution=64,
                                    albedo=(0.75, 0.75, 0.8)), kind="mesh")
cube = implicit.box([0.5, 0.5, 0.3], [0.28, 0.28, 0.28], albedo=(0.3, 0.55, 0.95)) - \
    implicit.sphere([0.5, 0.5, 0.3], 0.36, albedo=(0.95, 0.85, 0.3))
lib.add("cage", vtex.Texel.from_implicit(cube, 64), kind="implicit")
lib.add("grass", strands(clump(tufts=6, count=50, seed=3), radius=0.004, resolution=64,
                         albedo_root=(0.15, 0.3, 0.08), albedo_tip=(0.55, 0.8, 0.3)), kind="strands")
variants = lib.add_variants("grass", count=2, seed=1, jitter=6)
path = lib.save(out / "garden.vtexlib")
lib = vtex.TexelLibrary.load(path)
print(lib, f"saved to {path} ({path.stat().st_size / 2**20:.1f} MiB)")

# %%
# A row of cells: the library's texels, in plain, bent and twisted cells.
names = ["nut", "grass", "cage", variants[0], "grass", variants[1]]
cells = [vtex.deform.Affine.box([-3.3, 0, 0], [1, 1, 1]), vtex.deform.Bend(0.9, offset=[-2.2, 0, 0]),
         vtex.deform.Twist(1.2, offset=[-1.1, 0, 0]), vtex.deform.Affine.box([0.0, 0, 0], [1, 1, 1]),
         vtex.deform.Taper(-0.4, offset=[1.1, 0, 0]), vtex.deform.Bend(-0.8, offset=[2.2, 0, 0])]
shell = vtex.Shell.from_cells(cells, lib.texels(), texel_ids=[lib.names().index(n) for n in names], kappa=500)
scene = vtex.Scene(
    camera=vtex.Camera(eye=(-0.55, -4.2, 2.4), target=(-0.55, 0.5, 0.4), fov=45),
    shells=[shell],
    meshes=[vtex.Mesh.plane(center=(-0.5, 0.5, 0), size=10, tiles=20, specular=0.05)],
    lights=[vtex.DirectionalLight((0.5, -0.4, -1.0), intensity=0.9), vtex.PointLight((-3, -3, 3), intensity=0.3)],
)
image = vtex.render(scene, 1024, 384, progress=True, **vtex.antialias.DEFAULT)  # antialiased: docs/core.md
image.save(out / "library.png")
print(f"wrote {out / 'library.png'} ({image.metadata['seconds']} s)")

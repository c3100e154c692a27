"""
A texel from a mesh: the ant shipped with pyvista, voxelized and bent
=====================================================================

``Texel.from_mesh`` loads a mesh through trimesh, fits it into the texel box (aspect kept,
centred, resting on ``w = 0``) and voxelizes it: for a closed mesh, the fraction of each voxel
inside it, from libigl's fast winding number; normals and colours from area-weighted samples
of the surface. The texel is then shown in a plain cell and under Barr's bend.

Run: ``python gallery/02_texel_from_mesh.py [OUT_DIR]`` (needs pyvista for the mesh file).
"""

# %%
import sys
from pathlib import Path

import pyvista
import trimesh

import vtex

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
out.mkdir(parents=True, exist_ok=True)
path = Path(pyvista.__file__).parent / "examples" / "ant.ply"

# %%
# Voxelize at 128^3. The ant is watertight, so "auto" chooses the volume mode; the texel's
# total density times the voxel volume gives back the mesh volume.
texel = vtex.Texel.from_mesh(path, resolution=128, albedo=(0.55, 0.3, 0.15), progress=True)
mesh = trimesh.load(str(path), force="mesh")
volume = float(texel.density[0]) / texel.metadata["scale"][0] ** 3
print(texel, "mode:", texel.metadata["mode"])
print(f"volume: texel {volume:.2f}, mesh {mesh.volume:.2f} ({volume / mesh.volume - 1:+.2%})")

# %%
# Two cells: the unit cube, and a bend of the same texel.
cells = [vtex.deform.Affine.box([-1.2, 0, 0], [1, 1, 1]), vtex.deform.Bend(curvature=1.2, offset=[0.2, 0, 0])]
scene = vtex.Scene(
    camera=vtex.Camera(eye=(-0.2, -2.6, 1.9), target=(-0.1, 0.5, 0.35), fov=40),
    shells=[vtex.Shell.from_cells(cells, texel, kappa=800, specular=0.25, shininess=24)],
    meshes=[vtex.Mesh.plane(center=(0, 0.5, 0), size=6, tiles=12, specular=0.05)],
    lights=[vtex.DirectionalLight((0.5, -0.3, -1.0), intensity=0.9), vtex.PointLight((-2, -2, 3), intensity=0.3)],
)
image = vtex.render(scene, 768, 384, progress=True, **vtex.antialias.DEFAULT)  # antialiased: docs/core.md
image.save(out / "ant.png")
print(f"wrote {out / 'ant.png'} ({image.metadata['seconds']} s)")

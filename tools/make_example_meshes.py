"""Writes the small example meshes that ship with vtex (``vtex.examples.mesh``) into
gallery/data/ (installed into the package as ``vtex/data`` by CMakeLists.txt), from
formulas alone, so that they are vtex's own and can be made again:

- pebble.ply: a closed, watertight pebble (an icosphere of 1,280 triangles, flattened and
  bumped by a few smooth waves), grey-brown vertex colours: ``mode="volume"``, and a
  surface for prism shells (no UVs: box projection)
- leaf.obj: an open sheet (an almond outline 1 long, cupped across and drooping along its
  length, 24 x 8 quads cut into triangles), green vertex colours: ``mode="surface"``
- stem.obj: a thin closed cylinder ending at the leaf's base, to voxelize with it as a plant

Run from the repository's root: ``python tools/make_example_meshes.py`` (or give the folder).
The output is deterministic (no random numbers), so a rerun leaves the files unchanged.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import trimesh

out = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).resolve().parent.parent / "gallery" / "data")
out.mkdir(parents=True, exist_ok=True)


def srgb8(rgb):
    return np.clip(np.round(np.asarray(rgb) * 255), 0, 255).astype(np.uint8)


# The pebble: radial waves on an icosphere keep it star-shaped, hence watertight and unfolded.
ico = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
p = ico.vertices
bumps = 1 + 0.08 * np.sin(3 * p[:, 0] + 1) * np.sin(2 * p[:, 1] + 0.5) + 0.05 * np.sin(5 * p[:, 2] + 2 * p[:, 0])
v = p * bumps[:, None] * np.array([0.5, 0.38, 0.27])
shade = 0.5 + 0.5 * np.sin(4 * p[:, 0] + 3 * p[:, 2])
rgb = np.array([0.42, 0.39, 0.35]) + np.outer(shade - 0.5, [0.12, 0.10, 0.08])
colours = np.c_[srgb8(rgb), np.full(len(v), 255, np.uint8)]
pebble = trimesh.Trimesh(np.round(v, 6), ico.faces, vertex_colors=colours, process=False)
assert pebble.is_watertight and pebble.is_winding_consistent and pebble.volume > 0
pebble.export(out / "pebble.ply", encoding="binary")

# The leaf: x along its length in [0, 1], s across in [-1, 1].
nx, ns = 24, 8
x = np.linspace(0.0, 1.0, nx + 1)
s = np.linspace(-1.0, 1.0, ns + 1)
X, S = np.meshgrid(x, s, indexing="ij")
half_width = 0.22 * np.sin(np.pi * np.clip(X, 0.015, 0.985)) ** 0.8
Y = S * half_width
Z = 0.06 * S ** 2 * half_width / 0.22 - 0.12 * X ** 2  # cupped across, drooping towards the tip
verts = np.c_[X.ravel(), Y.ravel(), Z.ravel()]
idx = np.arange((nx + 1) * (ns + 1)).reshape(nx + 1, ns + 1)
a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
faces = np.r_[np.c_[a, b, c], np.c_[a, c, d]]
green = np.array([0.18, 0.42, 0.12]) + np.outer(0.1 * (1 - np.abs(S.ravel())), [0.05, 0.1, 0.02])
leaf = trimesh.Trimesh(np.round(verts, 6), faces, vertex_colors=np.c_[srgb8(green), np.full(len(verts), 255)],
                       process=False)
assert not leaf.is_watertight and len(leaf.faces) == 2 * nx * ns
leaf.export(out / "leaf.obj", include_normals=False, include_texture=False)

# The stem: along -x from the leaf's base, slightly drooping, closed.
stem = trimesh.creation.cylinder(radius=0.015, height=0.3, sections=12)
stem.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
stem.apply_translation([-0.15, 0.0, 0.0])
stem.visual.vertex_colors = np.r_[srgb8([0.30, 0.35, 0.12]), 255]
assert stem.is_watertight
stem.vertices = np.round(stem.vertices, 6)
stem.export(out / "stem.obj", include_normals=False, include_texture=False)

for name in ("pebble.ply", "leaf.obj", "stem.obj"):
    print(out / name, (out / name).stat().st_size, "bytes")

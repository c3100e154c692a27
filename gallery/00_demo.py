"""
The paper's figure: a texel before and after a trilinear distortion
===================================================================

One 128³ texel holds a sphere and a CSG cube (a box with a spherical hole) on a slightly
anisotropic floor of its own. It is shown in an undistorted cell and in a trilinearly
distorted one, over a floor, with shadows. The texel is never deformed: the renderer curves
the rays through the cell's texel space, and carries each voxel's reflectance ellipsoid into
the scene with the local Jacobian, so the highlights and shadows do not just follow the
deformation as a painted texture would.

Run: ``python gallery/00_demo.py [OUT_DIR]``
"""

# %%
# Build the texel from implicit shapes: the sphere, and the box minus a sphere.
import sys
from pathlib import Path

import numpy as np

import vtex
from vtex.demo import RENDER, demo_distortion, demo_texel

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
out.mkdir(parents=True, exist_ok=True)
texel = demo_texel(128)
print(texel)

# %%
# Two cells: the unit cube moved to the left, and a trilinear distortion on the right.
# Shell.from_cells refuses cells that fold (det J <= 0), naming them.
cells = [vtex.deform.Affine.box([-1.35, 0, 0], [1, 1, 1]), demo_distortion([0.25, 0, 0])]
print("smallest det J per cell:", [round(c.min_det()[0], 3) for c in cells])
shell = vtex.Shell.from_cells(cells, texel, kappa=600, specular=0.35, shininess=40)

# %%
# The scene: a checkered floor, a directional light casting shadows and a soft point light.
scene = vtex.Scene(
    camera=vtex.Camera(eye=(0.0, -2.6, 1.7), target=(0.05, 0.45, 0.4), fov=38),
    shells=[shell],
    meshes=[vtex.Mesh.plane(center=(0, 0.6, 0), size=7, tiles=14, specular=0.05,
                            colors=((0.78, 0.76, 0.72), (0.52, 0.52, 0.58)))],
    lights=[vtex.DirectionalLight((0.75, -0.35, -0.8), intensity=0.9),
            vtex.PointLight((-2.0, -2.5, 3.0), intensity=0.25)],
)

# %%
# Render with curved rays, the ellipsoidal reflectance model (each voxel's ellipsoid carried
# into the scene by J, its visible normals averaged through Phong) and curved shadow rays
# from the voxels (the texel's floor receives the sphere's shadow inside each cell); save.
# The EXR holds the AOVs as extra channels.
image = vtex.render(scene, 1024, 512, RENDER, progress=True)  # shading="ellipsoid", volume_shadows=True
image.save(out / "demo.png")
image.save(out / "demo.exr")
evals, crossings = image.aovs["evals"].sum(), image.aovs["crossings"].sum()
print(f"{image.metadata['seconds']} s, {evals / crossings:.2f} T/J evaluations per slice crossing")

# %%
# Where does the work go? The per-pixel AOVs say: evaluations are spent where rays cross
# the distorted cell, and cell_id tells which cell a pixel saw first.
distorted = image.aovs["cell_id"] == 1
print(f"pixels that saw the distorted cell first: {np.count_nonzero(distorted)}, "
      f"mean evaluations there: {image.aovs['evals'][distorted].mean():.1f}")

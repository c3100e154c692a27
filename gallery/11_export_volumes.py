"""
Fur out to other tools: OpenVDB and Mitsuba 3
==============================================

The fur torus's shell (``gallery/scenes/fur_torus.toml``) baked into a scene-space grid and
written for other renderers: ``fur.vol`` (Mitsuba 3's grids: extinction, albedo, the SGGX
phase's matrix) with ``fur.xml``, the scene snippet of a heterogeneous medium inside a cube,
and ``fur.vdb`` (OpenVDB grids ``sigma_t``, ``albedo``, ``sggx_diag``, ``sggx_offdiag``, for
Blender and Houdini) where OpenVDB's Python module is installed. Mitsuba then renders the
exported files beside vtex's own picture of the same shell.

The grid holds the extinction the camera's rays see (``holds="extinction"``): vtex's
extinction per scene length depends on the ray's direction through a stretched cell, which a
grid cannot hold for every direction (docs/interop.md: what each choice costs).

Run: ``python gallery/11_export_volumes.py [OUT_DIR]``
"""

# %%
import sys
from pathlib import Path

import numpy as np

import vtex
from vtex.scenefile import load_scene

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
out.mkdir(parents=True, exist_ok=True)
scene, _ = load_scene(vtex.examples.path("fur_torus"))
shell, camera = scene.shells[0], scene.camera

# %%
# Bake once at 128 points along the torus's width, and write both formats from the grid. The
# transmittance filter reads the octree's coarser levels at this spacing (strands are thinner
# than it); it also lowers the grid's peaks, which Mitsuba's delta tracking steps by.
grid = shell.bake(resolution=128, holds="extinction", eye=camera.eye, filter="transmittance", path=out / "fur.vol")
print(f"baked {grid.dimensions} points, spacing {grid.spacing[0]:.4f}; wrote fur.vol, fur.albedo.vol, "
      f"fur.sggx.vol, fur.xml")
if vtex.volumes.vdb_backends()["openvdb"]:
    vtex.volumes.write_vdb(out / "fur.vdb", vtex.volumes.bake_volume(grid))
    print("wrote fur.vdb")
else:
    print("fur.vdb not written: OpenVDB's Python module is not installed (docs/interop.md)")

# %%
# Mitsuba renders the exported files: the snippet included in a scene with vtex's camera, a sun
# along vtex's key light and a dim sky.
import mitsuba as mi  # noqa: E402 (a test and bench extra)

mi.set_variant("scalar_rgb")
w, h = 240, 156
d = -np.asarray(scene.lights[0].direction, float)
(out / "fur_scene.xml").write_text(f"""<scene version="3.0.0">
  <integrator type="volpath"><integer name="max_depth" value="4"/></integrator>
  <sensor type="perspective">
    <float name="fov" value="{camera.fov}"/><string name="fov_axis" value="y"/>
    <transform name="to_world"><lookat origin="{','.join(map(str, camera.eye))}"
        target="{','.join(map(str, camera.target))}" up="{','.join(map(str, camera.up))}"/></transform>
    <sampler type="independent"><integer name="sample_count" value="16"/></sampler>
    <film type="hdrfilm"><integer name="width" value="{w}"/><integer name="height" value="{h}"/></film>
  </sensor>
  <emitter type="directional"><vector name="direction" value="{','.join(map(str, -d))}"/>
    <rgb name="irradiance" value="4.0"/></emitter>
  <emitter type="constant"><rgb name="radiance" value="0.15"/></emitter>
  <include filename="fur.xml"/>
</scene>
""")
theirs = np.array(mi.render(mi.load_file(str(out / "fur_scene.xml"))), np.float32)
alpha = np.ones(theirs.shape[:2] + (1,), np.float32)
vtex.Image(np.concatenate([theirs, alpha], axis=2)).save(out / "fur_mitsuba.png")

# %%
# vtex's picture of the shell alone (no floor), for comparison.
ours = vtex.render(vtex.Scene(camera=camera, shells=[shell], lights=scene.lights, background=(0.15, 0.15, 0.15)),
                   w, h, shading="ellipsoid", spp=4, volume_shadows=True)
ours.save(out / "fur_vtex.png")
print(f"wrote {out / 'fur_mitsuba.png'} and {out / 'fur_vtex.png'}")

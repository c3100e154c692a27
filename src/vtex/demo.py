"""The figure of the paper's section 5, from built-in data: one texel holding a sphere and a
CSG cube (a box with a spherical hole) on a slightly anisotropic floor of its own, shown
before and after a trilinear distortion, side by side over a checkered floor, lit by a
directional light that casts shadows. ``RENDER`` holds the options it is rendered with: the
ellipsoidal model of the paper's section 4, shadows on the voxels, and antialiasing's default
(:data:`vtex.antialias.DEFAULT`)."""

from __future__ import annotations

import numpy as np

from . import antialias, deform, implicit
from .scene import Camera, DirectionalLight, Mesh, PointLight, Scene, Shell
from .settings import RenderSettings
from .texel import Texel

__all__ = ["demo_texel", "demo_distortion", "demo_scene", "RENDER", "FLOOR_HEIGHT", "FLOOR_SGGX", "FLOOR_ALBEDO"]

#: how `vtex demo` renders the scene
RENDER = RenderSettings(**antialias.with_default({"shading": "ellipsoid", "volume_shadows": True}))

# The texel's floor: a slab whose micro-surface is brushed along u (normals spread along u
# more than along v), the "slightly anisotropic" floor of the paper's figure.
FLOOR_HEIGHT = 0.045
FLOOR_SGGX = np.array([0.14, 0.03, 0.83, 0.0, 0.0, 0.0], np.float32)  # xx, yy, zz, xy, xz, yz; trace 1
FLOOR_ALBEDO = (0.82, 0.78, 0.66)


def demo_texel(resolution: int = 128, progress: bool = False, floor: bool = True) -> Texel:
    """A sphere beside a cube with a spherical hole (CSG), resting on the texel's floor.

    The floor is a slab ``FLOOR_HEIGHT`` thick with the anisotropic ellipsoid ``FLOOR_SGGX``;
    ``floor=False`` leaves it out.

    Parameters
    ----------
    resolution : int, default 128
        Voxels per axis, a power of two.
    progress : bool, default False
        Show the voxelization's progress.
    floor : bool, default True
        Add the floor slab.

    Returns
    -------
    Texel
        The demo texel.

    Examples
    --------
    >>> import vtex.demo
    >>> vtex.demo.demo_texel(16).resolution
    16
    """
    ball = implicit.sphere([0.28, 0.55, 0.25], 0.23, albedo=(0.95, 0.35, 0.2))
    cube = implicit.box([0.72, 0.42, 0.2], [0.18, 0.18, 0.18], albedo=(0.3, 0.55, 0.95))
    hole = implicit.sphere([0.72, 0.42, 0.2], 0.23, albedo=(0.95, 0.85, 0.3))
    objects = Texel.from_implicit(ball | (cube - hole), resolution, progress=progress)
    if not floor:
        return objects
    f = objects.level(objects.levels)
    w = (np.arange(resolution) + 0.5) / resolution
    slab = np.clip((FLOOR_HEIGHT - (w - 0.5 / resolution)) * resolution, 0, 1)[None, None, :]  # coverage per voxel
    slab = np.broadcast_to(slab, f["density"].shape)
    on_floor = slab > f["density"]  # where the floor is denser than the objects, it shows
    density = np.maximum(f["density"], slab)
    normal = np.where(on_floor[..., None], np.array([0, 0, 1], np.float32), f["normal"])
    albedo = np.where(on_floor[..., None], np.array(FLOOR_ALBEDO, np.float32), f["albedo"])
    sggx = np.where(on_floor[..., None], FLOOR_SGGX, f["sggx"])
    return Texel.from_grid(density, normal, albedo, sggx=sggx)


def demo_distortion(origin=(0.0, 0.0, 0.0)) -> deform.Trilinear:
    """A trilinear cell: the unit cube sheared, its top widened and turned, like the paper's.

    Parameters
    ----------
    origin : (3,) point, default (0, 0, 0)
        Where the cell's corner ``U = 0`` goes, before the shear.

    Returns
    -------
    vtex.deform.Trilinear
        The distorted cell.
    """
    c = deform.Trilinear.box([0, 0, 0], [1, 1, 1]).corners
    c[4:] += [[-0.15, 0.1, 0.25], [0.35, -0.15, 0.35], [-0.3, 0.25, 0.1], [0.25, 0.2, 0.45]]
    c[1] += [0.15, 0.0, 0.0]
    return deform.Trilinear(c + np.asarray(origin, dtype=np.float64))


def demo_scene(resolution: int = 128, texel: Texel | None = None, progress: bool = False) -> Scene:
    """The demo scene: the undistorted texel on the left, the distorted one on the right.

    Parameters
    ----------
    resolution : int, default 128
        Voxels per axis of the demo texel (when `texel` is not given).
    texel : Texel, optional
        The texel to show instead of :func:`demo_texel`'s.
    progress : bool, default False
        Show the voxelization's progress.

    Returns
    -------
    Scene
        Two cells of one shell over a checkered floor, a directional and a point light.
    """
    tex = demo_texel(resolution, progress) if texel is None else texel
    cells = [deform.Affine.box([-1.35, 0.0, 0.0], [1, 1, 1]), demo_distortion([0.25, 0.0, 0.0])]
    shell = Shell.from_cells(cells, tex, kappa=600.0, specular=0.35, shininess=40.0)
    floor = Mesh.plane(center=(0.0, 0.6, 0.0), size=7.0, tiles=14,
                       colors=((0.78, 0.76, 0.72), (0.52, 0.52, 0.58)), specular=0.05)
    lights = [DirectionalLight((0.75, -0.35, -0.8), intensity=0.9),
              PointLight((-2.0, -2.5, 3.0), intensity=0.25)]
    camera = Camera(eye=(0.0, -2.6, 1.7), target=(0.05, 0.45, 0.4), fov=38.0)
    return Scene(camera=camera, shells=[shell], meshes=[floor], lights=lights)

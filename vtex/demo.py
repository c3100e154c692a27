"""The figure of the paper's section 5, from built-in data: one texel holding a sphere and a
CSG cube (a box with a spherical hole), shown before and after a trilinear distortion, side
by side over a checkered floor, lit by a directional light that casts shadows."""

from __future__ import annotations

import numpy as np

from . import deform, implicit
from .scene import Camera, DirectionalLight, Mesh, PointLight, Scene, Shell
from .texel import Texel

__all__ = ["demo_texel", "demo_distortion", "demo_scene"]


def demo_texel(resolution: int = 128, progress: bool = False) -> Texel:
    """A sphere beside a cube with a spherical hole (CSG), resting on the texel's floor.

    Examples
    --------
    >>> import vtex.demo
    >>> vtex.demo.demo_texel(16).resolution
    16
    """
    ball = implicit.sphere([0.28, 0.55, 0.25], 0.23, albedo=(0.95, 0.35, 0.2))
    cube = implicit.box([0.72, 0.42, 0.2], [0.18, 0.18, 0.18], albedo=(0.3, 0.55, 0.95))
    hole = implicit.sphere([0.72, 0.42, 0.2], 0.23, albedo=(0.95, 0.85, 0.3))
    return Texel.from_implicit(ball | (cube - hole), resolution, progress=progress)


def demo_distortion(origin=(0.0, 0.0, 0.0)) -> deform.Trilinear:
    """A trilinear cell: the unit cube sheared, its top widened and turned, like the paper's."""
    c = deform.Trilinear.box([0, 0, 0], [1, 1, 1]).corners
    c[4:] += [[-0.15, 0.1, 0.25], [0.35, -0.15, 0.35], [-0.3, 0.25, 0.1], [0.25, 0.2, 0.45]]
    c[1] += [0.15, 0.0, 0.0]
    return deform.Trilinear(c + np.asarray(origin, dtype=np.float64))


def demo_scene(resolution: int = 128, texel: Texel | None = None, progress: bool = False) -> Scene:
    """The demo scene: the undistorted texel on the left, the distorted one on the right."""
    tex = demo_texel(resolution, progress) if texel is None else texel
    cells = [deform.Affine.box([-1.35, 0.0, 0.0], [1, 1, 1]), demo_distortion([0.25, 0.0, 0.0])]
    shell = Shell.from_cells(cells, tex, kappa=600.0, specular=0.35, shininess=40.0)
    floor = Mesh.plane(center=(0.0, 0.6, 0.0), size=7.0, tiles=14,
                       colors=((0.78, 0.76, 0.72), (0.52, 0.52, 0.58)), specular=0.05)
    lights = [DirectionalLight((0.75, -0.35, -0.8), intensity=0.9),
              PointLight((-2.0, -2.5, 3.0), intensity=0.25)]
    camera = Camera(eye=(0.0, -2.6, 1.7), target=(0.05, 0.45, 0.4), fov=38.0)
    return Scene(camera=camera, shells=[shell], meshes=[floor], lights=lights)

"""A cross-check of vtex against an independent renderer, Mitsuba 3: a shell baked into an
extinction grid (:func:`extinction_grid`) and its transmittance rendered by Mitsuba
(:func:`mitsuba_alpha`), to compare with ``vtex.render(...).aovs["alpha"]`` of the same scene.

vtex measures optical depth in texel space, ``kappa * density_scale * rho * |dU|``
(``docs/core.md``, section 4b): along a straight scene-space ray of direction ``D`` through a
cell of Jacobian ``J``, ``|dU| = |J^-1 D| |dx|``, so the scene-space extinction is
``sigma_t = kappa * density_scale * rho * |J^-1 D|``. For a cell that is a similarity of scale
``s`` this is ``kappa * density_scale * rho / s`` whatever the direction; elsewhere it depends
on ``D``, which a grid volume cannot hold: :func:`extinction_grid` either takes the camera's
``D`` at every grid point (exact for that camera) or the isotropic ``det(J)^(-1/3)``.

Needs ``mitsuba`` (``pip install 'vtex[test]'`` or ``'vtex[bench]'``) for :func:`mitsuba_alpha`,
and pyvista for :meth:`vtex.Shell.bake`.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np

from ._checks import as_int, as_vector
from .scene import Camera, Shell

__all__ = ["ExtinctionGrid", "extinction_grid", "mitsuba_alpha", "MITSUBA_VARIANT"]

# The variant used: scalar_rgb runs everywhere (llvm_ad_rgb needs a libLLVM that the drjit build
# accepts; on this project's machines the one installed, LLVM 14/15, aborts in code generation).
MITSUBA_VARIANT = "scalar_rgb"


class ExtinctionGrid(NamedTuple):
    """Scene-space extinction sampled on a regular grid of points.

    ``sigma[k, j, i]`` is the extinction (per unit of scene length) at the point
    ``origin + spacing * (i, j, k)``: z slowest, x fastest, as Mitsuba's ``VolumeGrid`` takes it.

    Parameters
    ----------
    sigma : numpy.ndarray of float32, shape (nz, ny, nx)
        Extinction per unit of scene length.
    origin : numpy.ndarray, shape (3,)
        The point of index (0, 0, 0), in scene units.
    spacing : float
        Distance between neighbouring points.
    density : numpy.ndarray of float32, shape (nz, ny, nx)
        What :meth:`vtex.Shell.bake` wrote (texel density, no `kappa`).
    factor : numpy.ndarray of float32, shape (nz, ny, nx)
        ``sigma / density`` where density > 0, else 0.
    """

    sigma: np.ndarray     #: (nz, ny, nx) float32, per unit of scene length
    origin: np.ndarray    #: (3,) the point of index (0, 0, 0)
    spacing: float        #: distance between neighbouring points
    density: np.ndarray   #: (nz, ny, nx) float32, what Shell.bake wrote (texel density, no kappa)
    factor: np.ndarray    #: (nz, ny, nx) float32, sigma / density where density > 0, else 0


def extinction_grid(shell: Shell, resolution: int = 128, eye=None, threads: int | None = None,
                    filter: str = "point") -> ExtinctionGrid:
    """Bake `shell` (:meth:`vtex.Shell.bake`) and turn its density into scene-space extinction.

    At a grid point ``x`` in cell ``c`` (texel coordinates ``U``, Jacobian ``J = dT/dU``)
    ``sigma_t = kappa * density_scale[c] * rho(x) * g(x)``, with ``g = |J^-1 D|`` and
    ``D = (x - eye) / |x - eye|`` when `eye` is given (the extinction that a straight ray from
    `eye` sees there, exactly: vtex's rays are straight in the scene), else the isotropic
    ``g = det(J)^(-1/3)`` (``1 / s`` for a similarity of scale ``s``; for other cells the
    extinction of a ray depends on its direction, which a grid volume cannot hold).

    Parameters
    ----------
    shell : vtex.Shell
        The shell to bake.
    resolution : int
        Grid points along the longest side of the shell's bounding box (as for ``bake``).
    eye : (3,) point, optional
        The camera's position, for the view-dependent extinction; isotropic if None.
    threads : int, optional
        Worker threads of the bake (default: all cores).
    filter : {"point", "box", "transmittance"}
        How the bake reads the texels at its spacing (:func:`vtex.explicit.bake`).

    Returns
    -------
    ExtinctionGrid
        The extinction, the baked density and their ratio on the bake's grid, z slowest.

    Examples
    --------
    A box cell that is a similarity of scale 2 (scene length per texel unit) holding density 1:
    the extinction is ``kappa / 2`` everywhere inside.

    >>> import vtex
    >>> from vtex.crosscheck import extinction_grid
    >>> box = vtex.Shell([vtex.deform.Trilinear.box([0, 0, 0], [2, 2, 2])], vtex.Texel.from_grid([[[1.0]]]), kappa=3)
    >>> g = extinction_grid(box, resolution=5)
    >>> g.sigma.shape, float(g.sigma.min()), float(g.sigma.max()), g.spacing
    ((5, 5, 5), 1.5, 1.5, 0.5)
    """
    if not isinstance(shell, Shell):
        raise TypeError(f"shell must be a vtex.Shell, got {type(shell).__name__}")
    resolution = as_int(resolution, "resolution", 2, 2048)
    eye = None if eye is None else as_vector(eye, "eye")
    grid = shell.bake(resolution=resolution, threads=threads, holds="isotropic" if eye is None else "extinction",
                      eye=eye, filter=filter)
    shape = tuple(int(d) for d in grid.dimensions)[::-1]  # (nz, ny, nx): x fastest in the point arrays
    density = np.asarray(grid["density"], np.float32)
    sigma = np.asarray(grid["sigma_t"], np.float32)
    factor = np.where(density > 0, sigma / np.where(density > 0, density, 1), 0).astype(np.float32)
    return ExtinctionGrid(sigma.reshape(shape), np.asarray(grid.origin, np.float64), float(grid.spacing[0]),
                          density.reshape(shape), factor.reshape(shape))


def mitsuba_alpha(grid: ExtinctionGrid, camera: Camera, width: int, height: int, spp: int = 1024,
                  seed: int = 0) -> np.ndarray:
    """``1 -`` the transmittance of `grid` rendered by Mitsuba 3: vtex's alpha, independently.

    The scene: a purely absorbing heterogeneous medium (``albedo`` 0, ``sigma_t`` a
    ``gridvolume`` of ``grid.sigma``, ``scale`` 1, trilinear) inside a cube with a ``null``
    BSDF, a constant white emitter, Mitsuba's ``volpath`` integrator, and vtex's pinhole camera:
    ``look_at(eye, target, up)``, vertical field of view (``fov_axis="y"``), a box filter of
    one pixel (vtex's supersampling averages over the pixel's square too). Mitsuba places a
    grid value at the centre of a voxel of its unit cube (``(i + 1/2) / n``), so the volume's
    box is the grid's points widened by half a spacing, with one more layer of zeros around it
    (clamping at the box's border then adds nothing).

    The estimate is stochastic: free-flight (delta) tracking with albedo 0 makes each sample
    0 or 1 (the path is absorbed at the first real collision, or reaches the emitter), so a
    pixel's value is binomial: standard deviation ``sqrt(T (1 - T) / spp) <= 0.5 / sqrt(spp)``.

    Parameters
    ----------
    grid : ExtinctionGrid or path
        From :func:`extinction_grid`, or a one-channel ``.vol`` file of extinction that
        :meth:`vtex.Shell.bake` wrote (``holds="extinction"`` or ``"isotropic"``), read by
        Mitsuba's own ``VolumeGrid`` over the box in its header.
    camera : vtex.Camera
        The view: its eye, target, up and vertical field of view become Mitsuba's sensor.
    width, height : int
        Image size in pixels.
    spp : int
        Samples per pixel (Mitsuba's ``independent`` sampler).
    seed : int
        Mitsuba's seed.

    Returns
    -------
    (height, width) float64 array
        Row 0 at the top, as in vtex's images.

    Examples
    --------
    A cube of side 1 and extinction 1 seen face-on through its middle, baked every
    ``h = 0.05``: the grid's trilinear reconstruction ramps the density down to 0 over one
    spacing beyond each face (half a spacing more of full density on either side), so the
    transmittance is ``exp(-(1 + h))``.

    >>> import vtex
    >>> from vtex.crosscheck import extinction_grid, mitsuba_alpha
    >>> box = vtex.Shell([vtex.deform.Trilinear.box([0, 0, 0], [1, 1, 1])], vtex.Texel.from_grid([[[1.0]]]), kappa=1)
    >>> grid = extinction_grid(box, resolution=21)
    >>> cam = vtex.Camera(eye=(0.5, -3, 0.5), target=(0.5, 0.5, 0.5), fov=2)
    >>> a = mitsuba_alpha(grid, cam, 4, 4, spp=4096, seed=1)
    >>> bool(abs(a.mean() - (1 - np.exp(-1.05))) < 0.006)  # 16 x 4096 samples: sd 0.0019
    True
    """
    import mitsuba as mi

    from_file = isinstance(grid, (str, os.PathLike))
    if not from_file and not isinstance(grid, ExtinctionGrid):
        raise TypeError(f"grid must be a vtex.crosscheck.ExtinctionGrid or a .vol path, got {type(grid).__name__}")
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a vtex.Camera, got {type(camera).__name__}")
    width, height = as_int(width, "width", 1, 16384), as_int(height, "height", 1, 16384)
    spp = as_int(spp, "spp", 1, 1 << 20)
    seed = as_int(seed, "seed", 0, 2 ** 31 - 1)
    if from_file:
        from .volumes import read_vol
        values, lo, hi = read_vol(grid)  # the box from the file's header; the values Mitsuba reads itself
        if values.shape[-1] != 1 or not np.all(np.isfinite(values)) or values.min() < 0:
            raise ValueError(f"{grid} must hold one channel of finite, non-negative extinction")
        size = hi - lo
    else:
        if not np.all(np.isfinite(grid.sigma)) or grid.sigma.min() < 0:
            raise ValueError("grid.sigma must be finite and non-negative")
        data = np.pad(np.asarray(grid.sigma, np.float32), 1)[..., None]  # (z, y, x, 1), a layer of zeros around
        n = np.array(data.shape[2::-1], np.float64)  # (nx, ny, nz) with the padding
        lo = grid.origin - 1.5 * grid.spacing  # point i of the padded grid sits at lo + (i + 1/2) spacing
        size = n * grid.spacing
    if mi.variant() != MITSUBA_VARIANT:
        mi.set_variant(MITSUBA_VARIANT)
    T = mi.ScalarTransform4f
    box = T().translate(lo.tolist()).scale(size.tolist())
    cube = T().translate((lo + size / 2).tolist()).scale((size / 2).tolist())  # Mitsuba's cube is [-1, 1]^3
    volume = mi.VolumeGrid(str(grid)) if from_file else mi.VolumeGrid(data)
    scene = mi.load_dict({
        "type": "scene",
        "integrator": {"type": "volpath", "max_depth": -1},
        "sensor": {"type": "perspective", "fov": float(camera.fov), "fov_axis": "y",
                   "to_world": T().look_at(origin=list(camera.eye), target=list(camera.target), up=list(camera.up)),
                   "sampler": {"type": "independent", "sample_count": spp},
                   "film": {"type": "hdrfilm", "width": width, "height": height, "pixel_format": "rgb",
                            "rfilter": {"type": "box"}}},
        "emitter": {"type": "constant", "radiance": {"type": "rgb", "value": 1.0}},
        "medium_box": {"type": "cube", "to_world": cube, "bsdf": {"type": "null"},
                       "interior": {"type": "heterogeneous", "albedo": 0.0, "scale": 1.0,
                                    "sigma_t": {"type": "gridvolume", "grid": volume,
                                                "filter_type": "trilinear", "to_world": box}}},
    })
    img = np.array(mi.render(scene, seed=seed, spp=spp), np.float64)
    return 1.0 - img.mean(axis=2)

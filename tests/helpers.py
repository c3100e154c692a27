"""Plain helpers shared by the tests (scene builders, random cells, the pinhole ray model).

Everything here is *input* to the tests or an independent model (the pinhole camera written
out from its documented definition); no expected value is produced by vtex itself.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

import vtex
from vtex import deform

SPHERE_CENTER = np.array([0.5, 0.5, 0.5])
SPHERE_RADIUS = 0.35

#: every deformation kind the package has
KINDS = ["affine", "trilinear", "tricubic", "tricubic_from_trilinear", "twist", "bend", "taper"]


# -- random cells -------------------------------------------------------------------------
def unit_corners() -> np.ndarray:
    """(8, 3) corners of the unit cube in the order a + 2b + 4c (written out, not taken from vtex)."""
    return np.array([[a, b, c] for c in (0, 1) for b in (0, 1) for a in (0, 1)], dtype=np.float64)


def random_trilinear(rng, amplitude=0.15, origin=(0.0, 0.0, 0.0)) -> deform.Trilinear:
    """Unit-cube corners moved by uniform perturbations of at most `amplitude`."""
    return deform.Trilinear(unit_corners() + rng.uniform(-amplitude, amplitude, (8, 3)) + np.asarray(origin))


def random_tricubic(rng, amplitude=0.05) -> deform.Tricubic:
    """The identity Bezier lattice (i/3, j/3, k/3) with its control points perturbed."""
    g = np.arange(4) / 3
    lattice = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1)  # [i, j, k, :]
    return deform.Tricubic(lattice + rng.uniform(-amplitude, amplitude, lattice.shape))


def random_similarity(rng, scale_range=(0.5, 2.0)) -> tuple[np.ndarray, np.ndarray]:
    """A random rotation times a uniform scale, and an offset."""
    R = Rotation.random(random_state=np.random.RandomState(int(rng.integers(2**31)))).as_matrix()
    return rng.uniform(*scale_range) * R, rng.uniform(-2, 2, 3)


def make_deformation(kind: str, rng, placed: bool = False) -> deform.Deformation:
    """A random non-folded cell of the given kind (optionally followed by a random similarity)."""
    sign = rng.choice([-1.0, 1.0])
    if kind == "affine":
        A = np.eye(3) + rng.uniform(-0.3, 0.3, (3, 3))
        T = deform.Affine(A, rng.uniform(-1, 1, 3))
    elif kind == "trilinear":
        T = random_trilinear(rng)
    elif kind == "tricubic":
        T = random_tricubic(rng)
    elif kind == "tricubic_from_trilinear":
        T = deform.Tricubic.from_deformation(random_trilinear(rng))
    elif kind == "twist":
        T = deform.Twist(sign * rng.uniform(1.0, 2.5), center=rng.uniform(0.3, 0.7, 2))
    elif kind == "bend":
        # |curvature| * |u - u0| <= 1.5 * 0.5 < 1: no fold
        T = deform.Bend(sign * rng.uniform(0.5, 1.5), u0=0.5, w0=rng.uniform(0, 0.3), wmin=0.2, wmax=0.8)
    elif kind == "taper":
        T = deform.Taper(rng.uniform(-0.6, 1.0), center=rng.uniform(0.3, 0.7, 2))
    else:
        raise KeyError(kind)
    if placed:
        M, t = random_similarity(rng)
        T = T.transformed(M, t)
    return T


# -- scenes -------------------------------------------------------------------------------
DEFAULT_LIGHTS = (vtex.DirectionalLight((0.3, 0.5, -1.0), intensity=0.9),
                  vtex.PointLight((2.0, -2.0, 3.0), intensity=0.3))


def make_scene(cells, texel, *, camera=None, floor_z: float | None = -0.05, lights=DEFAULT_LIGHTS,
               kappa: float = 400.0, check: bool = True) -> vtex.Scene:
    """One shell of `cells` all showing `texel`, an optional checkered floor at height `floor_z`
    (below the cells by default: see test_render for why), and a directional and a point light."""
    camera = camera or vtex.Camera(eye=(0.5, -2.0, 1.4), target=(0.5, 0.5, 0.4), fov=38.0)
    shell = vtex.Shell.from_cells(cells, texel, kappa=kappa, check=check)
    meshes = [] if floor_z is None else [vtex.Mesh.plane(center=(0.5, 0.5, floor_z), size=6.0, tiles=6)]
    return vtex.Scene(camera=camera, shells=[shell], meshes=meshes, lights=list(lights))


def pixel_rays(camera: vtex.Camera, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Origin (3,) and unit directions (H, W, 3) of the pinhole model: rays through pixel
    centres, row 0 at the top, `fov` the vertical field of view, square pixels."""
    eye, target, up = np.array(camera.eye), np.array(camera.target), np.array(camera.up)
    fwd = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(fwd, up)
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    th = np.tan(np.radians(camera.fov) / 2)
    x, y = np.meshgrid(np.arange(width), np.arange(height))
    sx = (2 * (x + 0.5) / width - 1) * th * width / height
    sy = (1 - 2 * (y + 0.5) / height) * th
    D = fwd + sx[..., None] * right + sy[..., None] * up
    return eye, D / np.linalg.norm(D, axis=-1, keepdims=True)


def closest_approach(O, D, c) -> np.ndarray:
    """Distance from point `c` to the rays O + t D (t >= 0), D unit, any leading shape."""
    oc = np.asarray(c) - O
    t = np.maximum(np.einsum("...k,k->...", D, oc), 0)
    return np.linalg.norm(O + t[..., None] * D - c, axis=-1)


def silhouette_gap(shell: vtex.Shell, camera: vtex.Camera, width: int, height: int, iso: float = 0.5,
                   interpolation: str = "trilinear"):
    """DESIGN.md invariant 8: the curved-ray silhouette of `shell` against VTK's off-screen
    rendering of its extracted, deformed iso-surface ``density = iso``. Returns ``(ours,
    theirs, gap)``: the two coverage masks and, for every pixel where they differ, its
    distance in pixels to the explicit silhouette.

    An opaque shell's curved-ray silhouette is where any density is: piecewise constant, out to
    the far side of the last voxel with coverage (a voxel beyond the ``iso = 0.5`` surface);
    trilinear, out to the next voxel's centre, half a voxel further."""
    import os

    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import pyvista as pv
    from scipy import ndimage

    ours = vtex.render(vtex.Scene(camera=camera, shells=[shell]), width, height, threads=2,
                       interpolation=interpolation).rgba[..., 3] > 0.5
    plotter = pv.Plotter(off_screen=True, window_size=(width, height))
    plotter.add_mesh(pv.wrap(shell.extract_mesh(iso)), color="white", lighting=False)
    plotter.set_background("black")
    plotter.camera.position, plotter.camera.focal_point = camera.eye, camera.target
    plotter.camera.up, plotter.camera.view_angle = camera.up, camera.fov
    theirs = plotter.screenshot(return_img=True)[..., 0] > 127
    plotter.close()
    edge = theirs ^ ndimage.binary_erosion(theirs)
    return ours, theirs, ndimage.distance_transform_edt(~edge)[ours != theirs]


def voxel_footprint(corners: np.ndarray, resolution: int, camera: vtex.Camera, height: int) -> float:
    """The largest voxel on screen, in pixels: the longest cell edge (`corners` (C, k, 3) of
    every cell, consecutive corners joined by edges, closed) over `resolution`, seen at the
    nearest cell's distance."""
    edge = np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=-1).max()
    near = np.linalg.norm(corners.reshape(-1, 3) - np.array(camera.eye), axis=1).min()
    return edge / resolution / (2 * np.tan(np.radians(camera.fov) / 2) * near) * height


def trilinear_density(dens: np.ndarray, U: np.ndarray) -> np.ndarray:
    """The renderer's trilinear reconstruction, independently: a dense (n, n, n) grid read at
    texel points U (..., 3) by scipy's linear map_coordinates between the voxel centres
    ((i + 1/2) / n), wrapped in u and v (texel space is periodic) and clamped in w."""
    from scipy.ndimage import map_coordinates

    n = dens.shape[0]
    padded = np.pad(np.pad(dens.astype(np.float64), ((1, 1), (1, 1), (0, 0)), mode="wrap"), ((0, 0), (0, 0), (1, 1)),
                    mode="edge")
    g = np.asarray(U, np.float64) * n - 0.5
    g[..., :2] = np.mod(g[..., :2] + 1, n) - 1  # a wrapped index in [-1, n - 1): the pad holds -1
    g[..., 2] = np.clip(g[..., 2], -1, n)
    return map_coordinates(padded, np.moveaxis(g + 1, -1, 0), order=1, mode="nearest")


def path_optical_depth(T, dens, O, D, kappa, ts, interpolation="nearest") -> float:
    """kappa times the integral of rho |dU| along the texel-space path U(t) = T^-1(O + t D) at the
    parameters `ts` (fine: each step is a chord), from T's closed-form inverse (Newton's for the
    kinds without one); rho read from the dense grid `dens` per voxel (``"nearest"``) or by
    :func:`trilinear_density`."""
    X = O + ts[:, None] * D
    try:
        Us = T.exact_inverse(X)
    except NotImplementedError:
        Us = T.inverse(X).U
    mid = 0.5 * (Us[1:] + Us[:-1])
    inside = np.all((mid > 0) & (mid < 1), axis=1)
    length = np.linalg.norm(np.diff(Us, axis=0)[inside], axis=1)
    if interpolation == "nearest":
        i, j, k = np.floor(mid[inside] * len(dens)).astype(int).T
        rho = dens[i, j, k]
    else:
        rho = trilinear_density(dens, mid[inside])
    return kappa * float(np.sum(rho * length))

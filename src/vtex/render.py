"""``render``: pack a :class:`~vtex.Scene` for the C++ core and render it on worker threads."""

from __future__ import annotations

import os
import time
import warnings

import numpy as np

from . import _core
from ._checks import as_int, as_number
from .deform import Affine
from .image import Image

__all__ = ["render", "pack"]

MAX_PIXELS = 64 * 1024 * 1024  # 2 GiB of buffers at 36 bytes a pixel
MODES = {"curved": 0, "straight": 1}


class StuckRayWarning(RuntimeWarning):
    """Some ray walks of a render got stuck and were ended by the core's guards (see ``render``)."""


SHADINGS = {"normal": 0, "ellipsoid": 1, "sggx": 2, "auto": 3}
INTERPOLATIONS = {"nearest": 0, "trilinear": 1}
_SCENE = ("camera", "shells", "meshes", "lights", "ambient", "background")  # what pack reads of a scene


def check_size(width, height) -> tuple[int, int]:
    """``(width, height)`` as ints if :func:`render` can make an image of that size (at most
    65536 a side and :data:`MAX_PIXELS` in all), else ValueError; the one place of the rule,
    for scene files and the command line too."""
    width = as_int(width, "width", 1, 65536)
    height = as_int(height, "height", 1, 65536)
    if width * height > MAX_PIXELS:
        raise ValueError(f"image size {width}x{height} is {width * height / 2**20:.0f} Mpixel; at most "
                         f"{MAX_PIXELS // 2**20} Mpixel can be rendered in one call (render tiles of it instead)")
    return width, height


def _transmittance_density(tex, kappa: float) -> np.ndarray:
    """:func:`vtex._octree.transmittance_density` of a texel for one ``kappa``, kept on the texel."""
    from ._octree import transmittance_density

    cache = tex.__dict__.setdefault("_transmittance_density", {})
    if kappa not in cache:
        cache[kappa] = transmittance_density(tex.child, tex.level_of, tex.density, kappa)
    return cache[kappa]


def pack(scene: Scene, mode: str = "curved", shading: str = "auto", samples: int = 16,
         mean: str = "exact", volume_shadows: bool = False, shadow_lod: int = 1, lod: float = 0.0, spp: int = 1,
         seed: int = 0, interpolation: str = "trilinear", refine: float = 0.0) -> "_core.Scene":
    """Flatten a scene into the arrays the core takes, and build its BVHs (arguments as for
    :func:`render`)."""
    from . import shading as _shading

    if not all(hasattr(scene, a) for a in _SCENE):  # duck-typed: the explicit route, below Scene, packs too
        raise TypeError(f"scene must be a vtex.Scene, got {type(scene).__name__}")
    if mode not in MODES:
        raise ValueError(f"mode must be one of {sorted(MODES)}, got {mode!r}")
    if shading not in SHADINGS:
        raise ValueError(f"shading must be one of {sorted(SHADINGS)}, got {shading!r}")
    if interpolation not in INTERPOLATIONS:
        raise ValueError(f"interpolation must be one of {sorted(INTERPOLATIONS)}, got {interpolation!r}")
    samples = as_int(samples, "samples", 2, 256)
    if samples % 2:
        raise ValueError(f"samples must be even (each sample of half the ellipse has a mirror), got {samples}")
    if mean not in _shading.MEANS:
        raise ValueError(f"mean must be one of {_shading.MEANS}, got {mean!r}")
    if not isinstance(volume_shadows, (bool, np.bool_)):
        raise TypeError(f"volume_shadows must be True or False, got {volume_shadows!r}")
    shadow_lod = as_int(shadow_lod, "shadow_lod", 0, 16)
    lod = as_number(lod, "lod", low=0)
    spp = as_int(spp, "spp", 1, 1024)
    if round(spp ** 0.5) ** 2 != spp:
        raise ValueError(f"spp must be a square (k x k strata per pixel): 1, 4, 9, 16, ..., got {spp}")
    seed = as_int(seed, "seed", 0, 2 ** 32 - 1)
    refine = as_number(refine, "refine", low=0)
    if len(scene.lights) > 64:
        raise ValueError(f"at most 64 lights, got {len(scene.lights)}")
    kinds, params, cell_texel, material, neighbor = [], [], [], [], []
    child, dens, norm, alb, ell, roots = [], [], [], [], [], []
    offset = 0
    texel_index = {}
    coarse = lod > 0 or volume_shadows  # walks that stop above the leaves read transmittance densities
    for shell in scene.shells:
        local = []
        # One tree per texel and shell serves cells of different density_scale: correct it for their mean kappa.
        kappa = shell.kappa * (1.0 if shell.density_scale is None else float(np.mean(shell.density_scale)))
        for tex in shell.texels:
            key = (id(tex), kappa) if coarse else id(tex)
            if key not in texel_index:
                texel_index[key] = len(roots)
                roots.append(offset)
                child.append(np.where(tex.child >= 0, tex.child + offset, -1))
                dens.append(_transmittance_density(tex, kappa) if coarse else tex.density)
                norm.append(tex.normal)
                alb.append(tex.albedo)
                ell.append(_shading.texel_ellipsoids(tex, mean) if shading != "normal" else
                           np.zeros((len(tex.child), 6), np.float32))
                offset += len(tex.child)
            local.append(texel_index[key])
        scale = np.ones(len(shell.deformations)) if shell.density_scale is None else shell.density_scale
        for T, tid, k in zip(shell.deformations, shell.texel_ids, scale):
            if mode == "straight" and not isinstance(T, Affine):
                raise ValueError(f"mode='straight' follows straight rays through affine cells only; a "
                                 f"{type(T).__name__} cell needs mode='curved'")
            kinds.append(T.kind)
            block = np.zeros(_core.MAX_PARAMS)
            block[:len(T.params)] = T.params
            params.append(block)
            cell_texel.append(local[tid])
            material.append([shell.kappa * k, shell.specular, shell.shininess])
        first = len(kinds) - len(shell.deformations)  # neighbours index the shell's cells: shift them
        nb = np.full((len(shell.deformations), 6), -1, np.int64) if shell.neighbors is None else shell.neighbors
        neighbor.append(np.where(nb >= 0, nb + first, -1))
    tris = [m.triangles() for m in scene.meshes]
    mats = [np.column_stack([m.face_colors(), np.full(len(m.faces), m.specular), np.full(len(m.faces), m.shininess)])
            for m in scene.meshes]
    fwd, right, up, tan_half = scene.camera.frame()
    cat = lambda xs, shape, dt: np.ascontiguousarray(np.concatenate(xs) if xs else np.zeros(shape), dtype=dt)
    return _core.Scene(
        cell_kind=np.array(kinds, np.int32),
        cell_params=np.array(params, np.float64).reshape(-1, _core.MAX_PARAMS),
        cell_texel=np.array(cell_texel, np.int32),
        cell_material=np.array(material, np.float64).reshape(-1, 3),
        cell_neighbor=cat(neighbor, (0, 6), np.int32),
        node_child=cat(child, (0,), np.int32), node_density=cat(dens, (0,), np.float32),
        node_normal=cat(norm, (0, 3), np.float32), node_albedo=cat(alb, (0, 3), np.float32),
        node_ellipsoid=cat(ell, (0, 6), np.float32),
        texel_root=np.array(roots, np.int32),
        mesh_tris=cat(tris, (0, 3, 3), np.float64), mesh_material=cat(mats, (0, 5), np.float32),
        lights=np.array([l.packed() for l in scene.lights], np.float64).reshape(-1, 7),
        camera=np.array([*scene.camera.eye, *fwd, *right, *up, tan_half], np.float64),
        shading=np.array([*scene.ambient, *scene.background], np.float64),
        mode=MODES[mode], shade_mode=SHADINGS[shading], shade_samples=samples,
        shadow_lod=shadow_lod if volume_shadows else -1, lod=lod, spp=spp, seed=seed,
        interpolation=INTERPOLATIONS[interpolation], refine=refine)


def render(scene: Scene, width: int, height: int, *, mode: str = "curved", shading: str = "auto",
           samples: int = 16, mean: str = "exact", volume_shadows: bool = False, shadow_lod: int = 1,
           lod: float = 0.0, spp: int = 1, seed: int = 0, interpolation: str = "trilinear",
           refine: float = 0.0, threads: int | None = None, progress: bool = False) -> Image:
    """Render a scene.

    Parameters
    ----------
    scene : Scene
    width, height : int
        Image size in pixels (at most 65536 a side and 64 Mpixel in all).
    mode : {"curved", "straight"}
        ``"curved"`` walks rays through each cell's texel space with Newton crossings (the
        paper's method); ``"straight"`` is the reference path for affine cells only: the same
        octree walk with exact linear crossings and no Newton.
    shading : {"auto", "normal", "ellipsoid", "sggx"}
        ``"auto"`` (the default): ``"normal"`` for the voxels that have a normal (surfaces) and
        ``"ellipsoid"`` for those that have none (fibres, such as :func:`vtex.author.strands`
        makes), their extinction included. ``"normal"``: Phong with each voxel's normal carried by ``J^-T`` (the paper's section 3),
        isotropic occlusion. ``"ellipsoid"``: the paper's section 4 (see :mod:`vtex.shading`):
        Phong averaged over the visible normals of each voxel's reflectance ellipsoid carried
        into the scene by ``J``, and extinction proportional to the ellipsoid's apparent area
        along the ray (fur is more transparent along its strands than across them).
        ``"sggx"``: the same ellipsoids, occlusion and shadows, with the sampled mean replaced
        by closed forms (the SGGX microflake form, :func:`vtex.shading.illumination_sggx`):
        no samples; against the paper's integral its diffuse term errs about a third as much as
        16 samples do, its highlight by about a quarter of the highlight's mean (``docs/core.md``).
    samples : int
        Visible normals per voxel and ray for ``shading="ellipsoid"`` (even: half the apparent
        ellipse is sampled, each sample with its mirror).
    mean : {"exact", "paper"}
        The mean apparent area that normalises the extinction: a quarter of the ellipsoid's
        surface area (Cauchy), or the paper's ``pi/3 (r1 r2 + r2 r3 + r1 r3)``.
    volume_shadows : bool
        Shadows on the voxels themselves (fur shadowing itself, one shell on another): a
        curved shadow ray towards each light from every voxel that adds to its pixel, through
        every shell and mesh. Off, only meshes receive shadows (from shells and meshes).
    shadow_lod : int
        Those shadow rays walk the octree this many levels coarser than the voxel they start
        from (filtered densities and ellipsoids): fewer crossings, softer shadows. With `lod`,
        they also keep the primary ray's cone radius where they start, and read the level it
        matches when that is coarser.
    lod : float
        Level of detail by ray cones: each ray is a cone of radius ``lod`` times half a pixel
        (per sample, with supersampling), and the walk stops at the octree level whose voxel
        matches the cone's diameter in texel space (its radius times the largest singular
        value of ``J^-1``), reading filtered values. ``0`` (the default) walks the finest level.
    spp : int
        Samples per pixel, a square ``k^2``: stratified on a ``k x k`` grid, jittered by a hash
        of the pixel, the sample and `seed` (the same image whatever the thread count).
    seed : int
        Seed of that jitter.
    refine : float
        Adaptive supersampling: with ``refine > 0`` every pixel is first traced once through its
        centre, and only the pixels whose sample differs from one of their four neighbours' by
        more than `refine` in a channel (red, green, blue or alpha) get the `spp` stratified
        samples: silhouettes and edges are antialiased at a fraction of the cost. ``0`` (the
        default): every pixel gets `spp` samples. The same image whatever the bands or threads.
    interpolation : {"trilinear", "nearest"}
        How the texel is read between voxel centres. ``"trilinear"`` (the default): density,
        normal, albedo and ellipsoid trilinearly from the eight centres around each point (the
        colours weighted by density), as VTK and Mitsuba read grids, with the optical depth of
        each step integrated exactly along its chord; no voxel facets however close the camera
        comes. ``"nearest"``: each voxel's values throughout it (piecewise constant; facets
        show once a voxel covers more than a pixel).
    threads : int, optional
        Worker threads over 16x16 tiles (default: all cores). The image does not depend on it.
    progress : bool
        Show a progress bar over bands of rows.

    Returns
    -------
    Image
        RGBA and the AOVs ``depth``, ``alpha``, ``evals``, ``crossings``, ``cell_id`` and ``stuck``
        (walks, primary or shadow, that a guard ended: a walk that stopped moving along its ray
        or spent more Newton evaluations than its crossings allow; 0 on a healthy render).
        ``metadata["stuck_pixels"]`` counts the pixels with one, and a :class:`StuckRayWarning`
        names the first of them.

    Examples
    --------
    >>> import vtex
    >>> tex = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.4), 16)
    >>> scene = vtex.Scene(camera=vtex.Camera(eye=(0.5, -2, 0.5), target=(0.5, 0.5, 0.5)),
    ...                    shells=[vtex.Shell.from_cells(vtex.deform.Affine(), tex)],
    ...                    lights=[vtex.DirectionalLight()])
    >>> img = vtex.render(scene, 32, 24)
    >>> img.rgba.shape, float(img.aovs["alpha"][12, 16])
    ((24, 32, 4), 1.0)
    """
    width, height = check_size(width, height)
    threads = (os.cpu_count() or 1) if threads is None else as_int(threads, "threads", 1, 1024)
    core = pack(scene, mode, shading, samples, mean, volume_shadows, shadow_lod, lod, spp, seed, interpolation, refine)
    rgba = np.zeros((height, width, 4), np.float32)
    aov = np.zeros((height, width, _core.AOVS), np.float32)
    start = time.perf_counter()
    bands = [(y, min(height, y + 32)) for y in range(0, height, 32)] if progress else [(0, height)]
    if progress:
        from tqdm import tqdm
        bands = tqdm(bands, desc="render", unit="band", leave=False)
    for y0, y1 in bands:
        _core.render_rows(core, y0, y1, threads, rgba, aov)
    seconds = time.perf_counter() - start
    aovs = {"depth": aov[..., 0], "alpha": rgba[..., 3].copy(), "evals": aov[..., 1], "crossings": aov[..., 2],
            "cell_id": aov[..., 3], "stuck": aov[..., 4]}
    stuck = int(np.count_nonzero(aovs["stuck"]))
    if stuck:
        ys, xs = np.nonzero(aovs["stuck"])
        first = ", ".join(f"({x}, {y})" for x, y in zip(xs[:5].tolist(), ys[:5].tolist()))
        warnings.warn(f"{stuck} pixel(s) hold a ray walk that got stuck and was ended by its guard (first at x, y: "
                      f"{first}); they may be wrong. The AOV 'stuck' counts the walks per pixel; vtex.viz.ray on "
                      "one of them shows where its walk stopped. Folded cells (folds='ignore') are a known cause; "
                      "otherwise, please report the scene.", StuckRayWarning,
                      stacklevel=2)
    return Image(rgba, aovs, {"mode": mode, "shading": shading, "interpolation": interpolation, "seconds": f"{seconds:.3f}", "threads": threads,
                              "stuck_pixels": stuck})

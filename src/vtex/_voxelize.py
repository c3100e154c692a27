"""Meshes into the sparse fields of a texel: load, fit into the texel box, voxelize.

The machinery under :meth:`vtex.Texel.from_mesh` (and :func:`vtex.author.voxelize_mesh`, which
re-exports it). Two ways to turn a mesh into density, chosen by ``mode``:

- ``"volume"`` (closed meshes): density is the fraction of each voxel inside the mesh, from
  libigl's fast winding number on sub-voxel samples. The winding number is robust to small
  holes and self-intersections, so slightly broken meshes still voxelize sensibly.
- ``"surface"`` (open sheets and thin parts: leaves, blades, cloth): density is the surface
  area inside each voxel times a thickness, over the voxel volume.
- ``"auto"`` picks ``"volume"`` for watertight meshes and ``"surface"`` otherwise.

In both modes the normal of a voxel is the area-weighted mean of the face normals of the
surface inside it, and its albedo the area-weighted mean of the mesh's colours there (face or
vertex colours, or its texture through trimesh), else a given colour.

The volume is exact along ``w``: the core sorts the surface crossings of ``s x s`` columns per
voxel, and only columns that pass through a hole fall back to winding numbers. The result is
sparse (:class:`SparseFields`): the octree is then built from it (:meth:`vtex.Texel.from_sparse`,
through :mod:`vtex._octree`), so memory follows the surface, not the volume.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from . import _core
from ._checks import as_array, as_colour, as_int, as_number
from ._io import check_regular_file
from ._octree import normalize
from .sggx import ISOTROPIC, sggx_from_normals

__all__ = ["SparseFields", "load_mesh", "fit_to_texel", "voxelize_mesh", "MODES"]


class SparseFields(NamedTuple):
    """The finest level of a texel, sparsely: a class grid, and the fields of the other voxels.

    Voxels of class 0 (empty) and 1 (full matter) hold density 0 or 1, the albedo
    `background`, no normal and the isotropic SGGX matrix (:data:`vtex.sggx.ISOTROPIC`); those
    of class 2 are listed in `index` and hold the rows of `density`, `normal`, `albedo` and
    `sggx`. `mode`, `scale` and `offset` say how :func:`vtex.author.voxelize_mesh` made them (``None`` for
    other sources); :meth:`vtex.Texel.from_sparse` does not read them.

    It lists the voxels the class grid does not describe by their class. The input of
    :meth:`vtex.Texel.from_sparse`, the output of :func:`vtex.author.voxelize_mesh`.

    Parameters
    ----------
    classes : numpy.ndarray of uint8, shape (n, n, n)
        0 empty, 1 full matter, 2 listed in `index`.
    index : numpy.ndarray of int64, shape (m,)
        The flat (C order) indices of the class-2 voxels, increasing.
    density : numpy.ndarray, shape (m,)
        Their density, in [0, 1].
    normal : numpy.ndarray, shape (m, 3)
        Their normal, unit or zero.
    albedo : numpy.ndarray, shape (m, 3)
        Their linear albedo, non-negative.
    sggx : numpy.ndarray, shape (m, 6)
        Their SGGX matrices (xx, yy, zz, xy, xz, yz; trace 1).
    background : numpy.ndarray, shape (3,)
        The albedo of the class-0 and class-1 voxels.
    mode : {"volume", "surface"}, optional
        How a mesh's density was measured; None for other sources.
    scale : numpy.ndarray, shape (3,), optional
        The mesh's fit, ``U = scale * X + offset`` (:func:`vtex.author.fit_to_texel`).
    offset : numpy.ndarray, shape (3,), optional
        The fit's offset, in texel units.

    Examples
    --------
    >>> import trimesh
    >>> from vtex._voxelize import voxelize_mesh
    >>> f = voxelize_mesh(trimesh.creation.box(), 8)
    >>> f.classes.shape, f.classes.dtype.name, f.density.shape == f.index.shape, f.sggx.shape[1], f.mode
    ((8, 8, 8), 'uint8', True, 6, 'volume')
    """

    classes: np.ndarray  #: (n, n, n) uint8: 0 empty, 1 full matter, 2 listed in `index`
    index: np.ndarray  #: (m,) int64, the flat (C order) indices of the class-2 voxels, increasing
    density: np.ndarray  #: (m,) float64 in [0, 1]
    normal: np.ndarray  #: (m, 3) float64, unit or zero
    albedo: np.ndarray  #: (m, 3) float64, non-negative
    sggx: np.ndarray  #: (m, 6) float64 SGGX matrices (xx, yy, zz, xy, xz, yz; trace 1)
    background: np.ndarray  #: (3,) float64, the albedo of the class-0 and class-1 voxels
    mode: str | None = None  #: "volume" or "surface": how a mesh's density was measured
    scale: np.ndarray | None = None  #: (3,) the mesh's fit, ``U = scale * X + offset`` (:func:`fit_to_texel`)
    offset: np.ndarray | None = None  #: (3,)


MODES = ("auto", "volume", "surface")


def load_mesh(mesh_or_path):
    """A checked `trimesh.Trimesh` from a mesh or a mesh file.

    Files are OBJ, PLY, STL, OFF, GLB/glTF (scenes are flattened into one mesh). The mesh is
    checked: faces present, vertices finite, coordinates small enough that face areas do not
    overflow, degenerate faces dropped. A file's duplicate vertices are merged within 1e-8 of the
    mesh's size (trimesh's fixed 1e-8 would merge a tiny mesh into a point).

    Parameters
    ----------
    mesh_or_path : trimesh.Trimesh or str or os.PathLike
        A mesh (copied, not changed) or a mesh file.

    Returns
    -------
    trimesh.Trimesh
        The mesh, without degenerate faces.
    """
    import trimesh

    if isinstance(mesh_or_path, (str, Path)):
        path = check_regular_file(mesh_or_path, "mesh file")
        try:
            mesh = trimesh.load(str(path), force="mesh", process=False)
        except Exception as exc:  # trimesh raises many kinds on bad files
            raise ValueError(f"cannot read mesh file {path}: {exc}") from exc
        name = str(path)
        if isinstance(mesh, trimesh.Trimesh) and len(mesh.faces):
            _check_vertices(mesh, name)
            _merge_vertices(mesh, name)
    elif isinstance(mesh_or_path, trimesh.Trimesh):
        mesh, name = mesh_or_path.copy(), "mesh"
    else:
        raise TypeError(f"mesh must be a trimesh.Trimesh or a file path, got {type(mesh_or_path).__name__}")
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"{name} has no faces: nothing to voxelize")
    _check_vertices(mesh, name)
    with np.errstate(over="ignore", invalid="ignore"):
        areas = mesh.area_faces
    if not np.all(np.isfinite(areas)):
        big = float(np.abs(mesh.vertices).max())
        raise ValueError(f"{name} has coordinates too large (up to {big:.3g}): its face areas overflow; "
                         "scale the mesh down")
    keep = areas > 1e-14 * max(float(areas.sum()), 1e-300)
    if not keep.all():
        mesh.update_faces(keep)
    if len(mesh.faces) == 0:
        raise ValueError(f"{name} has only degenerate (zero-area) faces")
    return mesh


def _check_vertices(mesh, name: str) -> None:
    bad = ~np.all(np.isfinite(mesh.vertices), axis=1)
    if bad.any():
        raise ValueError(f"{name} has {int(bad.sum())} non-finite vertices (the first is vertex "
                         f"{int(np.flatnonzero(bad)[0])}); vertex coordinates must be finite")


def _merge_vertices(mesh, name: str) -> None:
    """Merge a loaded mesh's duplicate vertices (what trimesh's process does), within 1e-8 of
    the mesh's size; trimesh rounds ``coordinates * 10**digits`` to 64-bit integers."""
    used = mesh.vertices[np.unique(mesh.faces)]
    extent = float(np.ptp(used, axis=0).max())
    reach = float(np.abs(used).max())
    if extent == 0:
        return  # a single point: left to the degenerate-face check
    digits = 8 - int(np.floor(np.log10(extent)))
    if reach * 10.0 ** digits > 1e17:  # the integers would overflow: vertices cannot be told apart
        raise ValueError(f"{name} is too small ({extent:.3g} across) for its distance from the origin "
                         f"({reach:.3g}): its vertices cannot be told apart; move it near the origin or scale it up")
    mesh.merge_vertices(digits_vertex=digits)


def fit_to_texel(bounds_min, bounds_max, bounds=None, keep_aspect: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """``(scale, offset)`` with ``U = scale * X + offset`` mapping the mesh into the texel box.

    By default the mesh keeps its aspect: its largest extent spans the cube, it is centred in
    ``u, v`` and rests on ``w = 0`` (texels stand on their base surface). With ``bounds=(lo, hi)``
    that box of mesh space is fitted instead of the mesh's own bounds: scaled by its largest
    extent, centred in ``u, v``, resting on ``w = 0``; with ``keep_aspect=False`` each axis is
    scaled on its own and the box maps exactly onto the cube.

    Parameters
    ----------
    bounds_min : array_like, shape (3,)
        The mesh's lower bounds, in mesh units.
    bounds_max : array_like, shape (3,)
        Its upper bounds.
    bounds : array_like, shape (2, 3), optional
        ``(lo, hi)``: a box of mesh space to fit instead of the mesh's bounds.
    keep_aspect : bool, default True
        With `bounds`, scale the three axes alike.

    Returns
    -------
    scale : numpy.ndarray, shape (3,)
        Texel units per mesh unit, per axis.
    offset : numpy.ndarray, shape (3,)
        In texel units.
    """
    if bounds is not None:
        b = as_array(bounds, "bounds", (2, 3))
        lo, hi = b[0], b[1]
        if np.any(hi <= lo):
            raise ValueError(f"bounds must have max > min on every axis, got {b.tolist()}")
    else:
        lo, hi = np.asarray(bounds_min, float), np.asarray(bounds_max, float)
    ext = hi - lo
    if keep_aspect or bounds is None:
        s = 1.0 / max(float(ext.max()), 1e-300)
        scale = np.full(3, s)
        offset = np.array([0.5 - s * (lo[0] + hi[0]) / 2, 0.5 - s * (lo[1] + hi[1]) / 2, -s * lo[2]])
    else:
        scale = 1.0 / ext
        offset = -lo * scale
    return scale, offset


def _colour_samples(mesh, faces, bary, default) -> np.ndarray:
    """Albedo at surface samples from the mesh's visuals (linear floats in [0, 1])."""
    visual = mesh.visual
    try:
        if visual.kind == "texture":
            visual = visual.to_color()
        if visual.kind == "face":
            return visual.face_colors[faces, :3] / 255.0
        if visual.kind == "vertex":
            vc = visual.vertex_colors[:, :3] / 255.0
            return np.einsum("nk,nkc->nc", bary, vc[mesh.faces[faces]])
    except Exception:  # visuals that cannot be read fall back to the given colour
        pass
    return np.broadcast_to(default, (len(faces), 3))


def voxelize_mesh(mesh, resolution: int, mode: str = "auto", bounds=None, keep_aspect: bool = True,
                  thickness: float | None = None, albedo=(0.8, 0.8, 0.8), subsamples: int = 4, seed: int = 0,
                  progress: bool = False) -> SparseFields:
    """A mesh voxelized over the unit cube, sparsely, as :class:`SparseFields`.

    See :meth:`vtex.Texel.from_mesh` for the parameters.

    Class 1 is inside the mesh, class 2 the voxels the surface crosses or partly covered; the
    fields carry the `mode` used and the fit `scale`, `offset`; `background` is `albedo`.
    :meth:`vtex.Texel.from_sparse` builds its octree.

    Parameters
    ----------
    mesh : trimesh.Trimesh or str or os.PathLike
        The mesh, or a file :func:`load_mesh` reads.
    resolution : int
        Voxels per axis, a power of two up to 512.
    mode : {"auto", "volume", "surface"}, default "auto"
        How density is measured (see :meth:`vtex.Texel.from_mesh`).
    bounds : array_like, shape (2, 3), optional
        The box of mesh space mapped onto the texel (see :func:`fit_to_texel`).
    keep_aspect : bool, default True
        With `bounds`, scale the three axes alike.
    thickness : float, optional
        Sheet thickness in texel units for ``"surface"`` (default: one voxel).
    albedo : (3,) colour, default (0.8, 0.8, 0.8)
        Used where the mesh has no colours of its own.
    subsamples : int, default 4
        Columns per voxel along ``u`` and ``v`` in volume mode, 1 to 16.
    seed : int, default 0
        Seed of the surface sampling.
    progress : bool, default False
        Show the stages' progress.

    Returns
    -------
    SparseFields
        The finest level, with ``mode``, ``scale`` and ``offset`` set.

    Examples
    --------
    >>> import numpy as np, trimesh
    >>> from vtex.author import voxelize_mesh
    >>> f = voxelize_mesh(trimesh.creation.icosphere(subdivisions=3), 16)
    >>> volume = (np.count_nonzero(f.classes == 1) + f.density.sum()) / 16 ** 3
    >>> f.mode, bool(abs(volume - np.pi / 6) < 0.01)  # a ball of diameter 1
    ('volume', True)
    """
    n = as_int(resolution, "resolution", 1, 512)
    if n & (n - 1):
        raise ValueError(f"resolution must be a power of two, got {n}")
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    subsamples = as_int(subsamples, "subsamples", 1, 16)
    default = as_colour(albedo, "albedo")
    mesh = load_mesh(mesh)
    if mode == "auto":
        mode = "volume" if mesh.is_watertight else "surface"
    h = 1.0 / n
    thick = h if thickness is None else as_number(thickness, "thickness", low=0, low_open=True)
    scale, offset = fit_to_texel(*mesh.bounds, bounds=bounds, keep_aspect=keep_aspect)
    V = np.ascontiguousarray(mesh.vertices * scale + offset)
    F = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    if np.any(V.min(axis=0) >= 1) or np.any(V.max(axis=0) < 0):  # both modes, before any work
        raise ValueError(f"the mesh lies entirely outside the texel box (its bounds {mesh.bounds.tolist()} do not "
                         f"meet bounds={np.asarray(bounds).tolist()}); check bounds")

    # Surface samples, area-weighted, dense enough that every voxel the surface crosses gets
    # several: they give the surface voxels, the normals, the colours and (surface mode) areas.
    import trimesh

    from ._progress import Stages

    bar = Stages("voxelize", ["samples", "voxels"] + (["coverage"] if mode == "volume" else []), progress)
    bar.next(f"surface samples, {len(F)} triangles")
    texel_mesh = trimesh.Trimesh(V, F, process=False)
    # Surface mode measures areas with the samples: 64 per voxel face area; 16 suffice for normals.
    points, faces, bary, sample_area = _stratified_samples(texel_mesh, (64 if mode == "surface" else 16) / (h * h),
                                                           seed)
    fn = texel_mesh.face_normals[faces]
    tri = texel_mesh.triangles
    if np.einsum("ij,ij->", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) < 0:
        fn = -fn  # wound inside out (negative signed volume): normals point inwards, turn them
    # Samples outside the texel box count nowhere; those on its walls count in the voxel beside
    # the wall (the default fit puts a mesh's extreme faces exactly on w = 0 and on the upper
    # walls u = 1 or v = 1 or w = 1, within rounding).
    tol = 1e-9
    inside = np.all((points >= -tol) & (points <= 1 + tol), axis=1)
    points, faces, bary, sample_area, fn = points[inside], faces[inside], bary[inside], sample_area[inside], fn[inside]
    if len(points) == 0 and mode == "surface":
        raise ValueError("the mesh's surface lies entirely outside the texel box (check bounds)")
    colours = _colour_samples(mesh, faces, bary, default)
    bar.next(f"surface voxels, {len(points)} samples")
    idx = np.clip(np.floor(points * n).astype(np.int64), 0, n - 1)
    # Means per surface voxel: the normal, the SGGX matrix E[n n^T] of the samples' normals (the
    # voxel's reflectance ellipsoid) and the colour.
    occupied, inverse, hits = np.unique(np.ravel_multi_index(idx.T, (n, n, n)), return_inverse=True,
                                        return_counts=True)

    def per_voxel(values):
        return np.stack([np.bincount(inverse, weights=values[:, a], minlength=len(occupied))
                         for a in range(values.shape[1])], 1).astype(np.float64)  # float even when empty

    normal = normalize(per_voxel(fn))
    sggx = per_voxel(sggx_from_normals(fn)) / hits[:, None]
    colour = per_voxel(colours) / hits[:, None]

    if mode == "surface":
        classes = np.zeros((n, n, n), np.uint8)
        classes.flat[occupied] = 2
        index = occupied
        density = np.clip(np.bincount(inverse, weights=sample_area, minlength=len(occupied)) * thick / h ** 3, 0, 1)
    else:
        bar.next(f"coverage, {n}x{n} columns of {subsamples}x{subsamples}")
        coverage = _volume_fraction(V, F, n, subsamples, progress)
        classes = np.full((n, n, n), 2, np.uint8)
        classes[coverage == 0] = 0
        classes[coverage == 1] = 1
        classes.flat[occupied] = 2  # surface voxels carry normals and colours
        index = np.flatnonzero(classes == 2)
        density = coverage.ravel()[index]
        del coverage
    m = len(index)
    nrm, alb, S = np.zeros((m, 3)), np.empty((m, 3)), np.empty((m, 6))
    alb[:], S[:] = default.astype(np.float32), ISOTROPIC  # float32 values, as the class-0/1 voxels hold them
    at = np.searchsorted(index, occupied)
    nrm[at], alb[at], S[at] = normal, colour, sggx
    bar.close()
    return SparseFields(classes, index, np.asarray(density, np.float64), nrm, alb, S, default, mode, scale, offset)


def _stratified_samples(mesh, per_area: float, seed: int = 0):
    """Jittered stratified samples: every triangle is cut into m^2 equal sub-triangles
    (m^2 >= area x per_area) and gets one uniform random point in each. Unbiased like random
    samples, with far less noise in the area falling in a voxel, and without the aliasing of a
    regular lattice. Returns points, face indices, barycentric weights (of vertices a, b, c)
    and the area each sample stands for."""
    rng = np.random.default_rng(seed)
    areas = mesh.area_faces
    m = np.maximum(1, np.ceil(np.sqrt(areas * per_area))).astype(np.int64)
    pts, fcs, bcs, ars = [], [], [], []
    tri = mesh.triangles
    for mm in np.unique(m):
        f = np.flatnonzero(m == mm)
        i, j = np.meshgrid(np.arange(mm), np.arange(mm), indexing="ij")
        up, down = i + j <= mm - 1, i + j <= mm - 2
        # sub-triangle corners (in units of 1/m) and the sign of the legs from them
        ci = np.concatenate([i[up], i[down] + 1]).astype(float)
        cj = np.concatenate([j[up], j[down] + 1]).astype(float)
        sign = np.concatenate([np.ones(up.sum()), -np.ones(down.sum())])
        r1, r2 = rng.uniform(size=(2, len(f), len(ci)))
        fold = r1 + r2 > 1  # uniform in the unit right triangle
        r1, r2 = np.where(fold, 1 - r1, r1), np.where(fold, 1 - r2, r2)
        s = (ci[None] + sign[None] * r1) / mm
        t = (cj[None] + sign[None] * r2) / mm
        bary = np.stack([1 - s - t, s, t], -1)  # (faces, samples, 3)
        pts.append(np.einsum("fsk,fkd->fsd", bary, tri[f]).reshape(-1, 3))
        fcs.append(np.repeat(f, len(ci)))
        bcs.append(bary.reshape(-1, 3))
        ars.append(np.repeat(areas[f] / (mm * mm), len(ci)))
    return np.concatenate(pts), np.concatenate(fcs), np.concatenate(bcs), np.concatenate(ars)


def _volume_fraction(V, F, n, s: int, progress: bool) -> np.ndarray:
    """(n, n, n) float32 fraction of each voxel inside the mesh (|winding number| > 1/2, so that
    a mesh wound inside out still has an inside).

    Along s x s columns per voxel the core sorts the surface crossings: exact along ``w``. A
    column whose crossings do not balance passes through a hole of the mesh; there the voxel
    centres are decided by libigl's fast winding number, robust to holes and self-intersections.
    """
    import os

    cov = np.empty((n, n, n), np.float32)
    unbalanced = np.empty((n, n), np.int32)
    _core.column_coverage(V, F, n, s, os.cpu_count() or 1, cov, unbalanced)
    columns = np.argwhere(unbalanced > 0)
    if len(columns):
        import igl

        chunk = max(1, 2 ** 20 // n)
        starts = range(0, len(columns), chunk)
        if progress:
            from tqdm import tqdm
            starts = tqdm(starts, desc="winding numbers", unit="chunk", leave=False)
        z = np.arange(n)
        for c0 in starts:
            ij = columns[c0:c0 + chunk]
            Q = np.empty((len(ij), n, 3))
            Q[..., 0], Q[..., 1], Q[..., 2] = ij[:, :1], ij[:, 1:], z[None]
            w = igl.fast_winding_number(V, F, ((Q + 0.5) / n).reshape(-1, 3)).reshape(len(ij), n)
            share = unbalanced[ij[:, 0], ij[:, 1]] / (s * s)
            col = cov[ij[:, 0], ij[:, 1]] + share[:, None] * (np.abs(w) > 0.5)
            cov[ij[:, 0], ij[:, 1]] = np.clip(col, 0, 1)
    return cov

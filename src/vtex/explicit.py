"""The explicit route: a shell's texels carried into the scene as geometry or as a grid.

The curved-ray renderer never deforms the texels; these functions do, for other tools and as
the renderer's oracle: :func:`extract_mesh` (the iso-surface of every cell, one triangle mesh
with the texels' albedo as vertex colours, decimated and written to a mesh file on request),
:func:`bake` (the deformed shell resampled on a scene-space grid) and :func:`base_mesh` (the
surface the shell grows from). :class:`vtex.Shell`'s methods of the same names call them;
:meth:`vtex.Texel.extract_mesh` is one texel's surface in texel space (the same colours), and
:func:`albedo_at` the albedo the colours are read from.

They take the shell duck-typed (its ``deformations``, ``texels``, ``texel_ids`` and
``bounds()``): this module sits below :mod:`vtex.shell` and never imports it, as trimesh's
functional modules never import its ``base``.
"""

from __future__ import annotations

import os

import numpy as np

from . import _core, _meshio
from ._checks import as_choice, as_int, as_number, as_points, as_vector
from ._io import check_writable
from ._limits import check_memory
from ._meshio import MESH_FORMATS, check_level, check_mesh_path, check_target_faces, finish, srgb8
from ._pack import pack_shells
from ._parts import Mesh
from ._progress import Stages, counter
from .deform import Prism
from .settings import RenderSettings
from .surfaces import grid_faces

__all__ = ["extract_mesh", "albedo_at", "bake", "base_mesh", "iso_surface", "MESH_FORMATS",
           "BAKE_POINT_BYTES", "BAKE_HOLDS", "BAKE_FILTERS"]

BAKE_POINT_BYTES = 228  # bake's peak per grid point (points, samples, pyvista's copy), measured


def extract_mesh(shell, iso: float = 0.5, level: int | None = None, target_faces: int | None = None, path=None,
                 progress: bool = False):
    """The explicit route: the iso-surface ``density = iso`` of each texel carried into the scene.

    Marching cubes through pyvista, once per texel, then every cell's ``T``, as one
    `trimesh.Trimesh` with the texel's albedo as vertex colours. Memory grows with cells x the
    triangles of a texel, which is what the curved-ray route avoids.

    Parameters
    ----------
    shell : vtex.Shell
        The shell whose texels are extracted.
    iso : float
        The density of the surface, above 0 (densities run from 0 to 1).
    level : int, optional
        The texel level the surface is extracted at (default: the finest; coarser levels give
        fewer triangles), from 0 to the levels of the shell's coarsest texel.
    target_faces : int, optional
        Decimate the mesh to about this many faces (quadric edge collapse by fast-simplification,
        ``pip install 'vtex[mesh]'``); each vertex left takes the colour of the nearest vertex
        before. At most the faces the extraction gives (ValueError otherwise).
    path : str or Path, optional
        Also write the mesh there, atomically, in the format of its extension (checked before
        anything is extracted): ``.ply``, ``.obj`` (the colours as extra ``v`` columns) and ``.glb``
        keep the vertex colours; ``.off`` and ``.stl`` keep none.
    progress : bool
        Show a bar over the steps (iso-surfaces, cells, decimation, file).

    Returns
    -------
    trimesh.Trimesh
        Unmerged (``process=False``: cells that share a face share no vertex), with
        ``visual.vertex_colors`` (V, 4) uint8: the albedo read as the renderer reads it (see
        :func:`albedo_at`) at each vertex, clipped to [0, 1] and sRGB-encoded (the 8-bit colours
        mesh files and viewers take), alpha 255. (glTF defines its vertex colours as linear: a
        ``.glb`` file gets the linear values' bytes instead.)

    Examples
    --------
    >>> import vtex
    >>> tex = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.4), 16, albedo=(0.2159, 0.0, 1.0))
    >>> ball = vtex.explicit.extract_mesh(vtex.Shell([vtex.deform.Affine.box([0, 0, 0], [2, 2, 2])], tex))
    >>> bool(ball.is_watertight), [round(float(x), 1) for x in ball.bounds[1]]  # a ball of radius 0.8 about (1, 1, 1)
    (True, [1.8, 1.8, 1.8])
    >>> ball.visual.vertex_colors[0].tolist()  # linear 0.2159 is sRGB 128
    [128, 0, 255, 255]
    >>> len(vtex.explicit.extract_mesh(vtex.Shell([vtex.deform.Affine.box([0, 0, 0], [2, 2, 2])], tex),
    ...                                target_faces=500).faces)
    500
    """
    import trimesh

    iso = as_number(iso, "iso", low=0, low_open=True)
    level = check_level(level, shell.texels)
    target = check_target_faces(target_faces)
    path = None if path is None else check_mesh_path(path)
    stages = Stages("mesh", ["iso-surfaces", "cells", "decimation", "file"][:2 + (target is not None)
                                                                           + (path is not None)], progress)
    try:
        stages.next(f"iso-surfaces of {len(shell.texels)} texel(s)")
        fields = [t.level(t.levels if level is None else level) for t in shell.texels]
        surfaces = [_meshio.iso_points(f["density"], iso) for f in fields]
        colours = [srgb8(_meshio.albedo_of(f, P)) for f, (P, _) in zip(fields, surfaces)]  # once a texel, for hexahedra
        stages.next(f"{len(shell.deformations)} cells")
        verts, faces, cols, start = [], [], [], 0
        for T, tid in zip(shell.deformations, shell.texel_ids):
            P, F = surfaces[tid]
            C = colours[tid]
            if isinstance(T, Prism) and len(F):
                P, F = _prism_piece(P, F, T.uvs)
                C = srgb8(_meshio.albedo_of(fields[tid], P))  # the texel is periodic in u, v: read where the piece lies
            if len(F) == 0:
                continue
            verts.append(T.forward(P))
            faces.append(F + start)
            cols.append(C)
            start += len(P)
        if not faces:
            raise ValueError(f"no texel of the shell reaches density {iso}: nothing to extract")
        mesh = trimesh.Trimesh(np.concatenate(verts), np.concatenate(faces), vertex_colors=np.concatenate(cols),
                               process=False)
        return finish(mesh, target, path, stages)
    finally:
        stages.close()


def albedo_at(texel, points, level: int | None = None) -> np.ndarray:
    """The albedo at texel-space `points` as the renderer (and :func:`bake`) reads it.

    Trilinear between the voxel centres of level `level` (default: the finest), each voxel
    weighted by its density, texel space wrapping in ``u, v`` (periodic, as tiles and prisms read
    it) and clamped in ``w``; where all eight voxels are empty, the nearest voxel's albedo.

    Parameters
    ----------
    texel : Texel
        The texel read.
    points : array_like, shape (N, 3)
        Texel coordinates, finite.
    level : int, optional
        The level read; the finest by default.

    Returns
    -------
    numpy.ndarray, shape (N, 3)
        Linear albedo, float64.

    Examples
    --------
    >>> import numpy as np, vtex
    >>> a = np.zeros((4, 4, 4, 3)); a[..., 0] = 1; a[:, :, 2:] = [0, 0, 1]  # red below w = 1/2, blue above
    >>> tex = vtex.Texel.from_grid(np.ones((4, 4, 4)), albedo=a)
    >>> vtex.explicit.albedo_at(tex, [[0.5, 0.5, 0.1], [0.5, 0.5, 0.5], [0.5, 0.5, 0.9]]).tolist()
    [[1.0, 0.0, 0.0], [0.5, 0.0, 0.5], [0.0, 0.0, 1.0]]
    """
    if not callable(getattr(texel, "level", None)) or not hasattr(texel, "levels"):  # duck-typed, as shells are
        raise TypeError(f"texel must be a vtex.Texel, got {type(texel).__name__}")
    U = as_points(points, "points")
    if not np.all(np.isfinite(U)):
        raise ValueError("points must be finite texel coordinates")
    level = check_level(level, [texel])
    return _meshio.albedo_of(texel.level(texel.levels if level is None else level), U)


BAKE_HOLDS = ("density", "extinction", "isotropic")
BAKE_FILTERS = ("point", "box", "transmittance")


def bake(shell, resolution: int = 128, path=None, threads: int | None = None, interpolation: str = "trilinear",
         holds: str = "density", eye=None, filter: str = "point", sggx: bool = False, progress: bool = False):
    """The explicit route's other half: the deformed shell resampled on a scene-space grid.

    Every grid point takes the density and albedo the renderer reads at its texel point
    (its cell found through the core's cell BVH, its texel coordinates by Newton's
    ``invT``): trilinear between the voxel centres (the albedo weighted by density), or the
    voxel's own with ``interpolation="nearest"``; points outside the shell get density 0 and
    cell -1.

    What a scene-space grid cannot hold: vtex's extinction per scene length along a ray of
    direction ``D`` is ``kappa * density_scale * rho * |J^-1 D|`` (``J = dT/dU``), which depends
    on ``D`` wherever ``J`` is not a similarity. `holds` says what the grid stores:

    - ``"density"``: the texel density ``rho`` in [0, 1], nothing of the cell's scale (for
      tools that set their own extinction; exact only for similarity cells of scale 1);
    - ``"extinction"``: ``sigma_t = kappa * density_scale * rho * |J^-1 D|`` with
      ``D = (x - eye) / |x - eye|``: exact for the straight camera rays from `eye` (vtex's
      rays are straight in the scene), in the point data ``sigma_t``;
    - ``"isotropic"``: ``sigma_t = kappa * density_scale * rho * det(J)^(-1/3)``, exact for
      similarity cells, off where the cells stretch (docs: "Getting texels in and out").

    `filter` says how a grid coarser than the texel's voxels reads it: ``"point"`` samples the
    finest level at the grid points (strands thinner than the spacing fall between them or
    not, at random); ``"box"`` reads the octree level whose voxel spans the grid spacing in the
    scene (two levels blended), its inner nodes' mean density (the mass kept, the light not:
    by Jensen's inequality a mean density is more opaque than the voxels it stands for);
    ``"transmittance"`` reads that level's densities that keep their children's mean
    transmittance along the axes (as the renderer's level of detail reads them). The errors of
    each against the renderer are measured in the docs ("Getting texels in and out").

    Parameters
    ----------
    shell : vtex.Shell
        The shell to resample.
    resolution : int
        Grid points along the longest side of the shell's bounding box (cubic spacing).
    path : str or Path, optional
        Also write the grid there: ``.vti`` (VTK), ``.vol`` (Mitsuba 3, with its scene
        snippet) or ``.vdb`` (OpenVDB); see :mod:`vtex.volumes`.
    threads : int, optional
        Worker threads (default: all cores).
    interpolation : {"trilinear", "nearest"}
        How the texel is read between voxel centres, as :func:`vtex.render` reads it.
    holds : {"density", "extinction", "isotropic"}
        What the grid stores (above); ``"extinction"`` needs `eye`.
    eye : (3,) point, optional
        The camera position for ``holds="extinction"``.
    filter : {"point", "box", "transmittance"}
        How the texel is read at the grid's scale (above).
    sggx : bool
        Also bake the SGGX matrix at every point (``sggx``, 6 values, the voxel's own carried
        into the scene: ``J^-T S J^-1`` over its trace); ``.vdb`` and ``.vol`` files ask for it.
    progress : bool
        Show a bar over the grid's points (sampled in slabs of ``z``; the values are the same).

    Returns
    -------
    pyvista.ImageData
        Point data ``density``, ``albedo`` (3) and ``cell``; ``sigma_t`` when `holds` is not
        ``"density"``; ``sggx`` (6) when asked. Field data ``holds`` and ``filter``.

    Examples
    --------
    >>> import vtex
    >>> tex = vtex.Texel.from_grid([[[1.0]]])  # one full voxel
    >>> box = vtex.Shell([vtex.deform.Trilinear.box([0, 0, 0], [2, 1, 1])], tex, kappa=10)
    >>> grid = vtex.explicit.bake(box, resolution=9, holds="isotropic")
    >>> grid.dimensions, float(grid["density"].mean()), round(float(grid["sigma_t"].max()), 3)  # 10 / 2^(1/3)
    ((9, 5, 5), 1.0, 7.937)
    """
    try:
        import pyvista as pv
    except ImportError as exc:
        raise ImportError("bake (Shell.bake) needs pyvista: pip install 'vtex[viz]'") from exc
    settings = RenderSettings(interpolation=interpolation)  # checked as render checks it
    n = as_int(resolution, "resolution", 2, 2048)
    threads = (os.cpu_count() or 1) if threads is None else as_int(threads, "threads", 1, 1024)
    holds = as_choice(holds, "holds", BAKE_HOLDS)
    filter = as_choice(filter, "filter", BAKE_FILTERS)
    if holds == "extinction" and eye is None:
        raise ValueError("holds='extinction' is the extinction seen from a camera: give its position, eye=(x, y, z)")
    if eye is not None:
        if holds != "extinction":
            raise ValueError(f"eye is for holds='extinction' only; holds={holds!r} does not depend on a camera")
        eye = as_vector(eye, "eye")
    if path is not None:
        from . import volumes  # above this module: imported where a file is written
        path = check_writable(path)
        volumes.check_bake_path(path)
        sggx = sggx or path.suffix.lower() in (".vdb", ".vol")
    lo, hi = shell.bounds()
    h = max(float(np.max(hi - lo)), 1e-300) / (n - 1)
    dims = np.maximum(np.ceil((hi - lo) / h - 1e-9).astype(int) + 1, 1)
    if np.prod(dims) > 512 ** 3:
        raise ValueError(f"a {tuple(dims)} grid is over 512^3 points: lower resolution")
    check_memory(int(np.prod(dims)) * BAKE_POINT_BYTES, f"baking a {tuple(int(d) for d in dims)} grid",
                 "lower resolution")
    axes = [lo[a] + h * np.arange(dims[a]) for a in range(3)]
    P = np.ascontiguousarray(np.stack(np.meshgrid(*axes, indexing="ij"), -1).transpose(2, 1, 0, 3).reshape(-1, 3))
    # (x runs fastest, as VTK stores image points)
    density = np.empty(len(P), np.float32)
    albedo = np.empty((len(P), 3), np.float32)
    cell = np.empty(len(P), np.int32)
    U = np.empty((len(P), 3))
    if filter == "transmittance":  # lod > 0 packs the transmittance densities of the inner nodes
        settings = settings.replace(lod=1.0)
    packed, spacing = pack_shells([shell], settings), 0.0 if filter == "point" else h
    # In slabs of z (the points' slowest axis) when a bar is shown, each slab on every thread.
    slab = len(P) if not progress else max(1, -(-len(P) // 64))
    bar = counter(len(P), "bake", "pt", progress)
    bar.set_postfix_str(f"{tuple(int(d) for d in dims)} grid")
    try:
        for a in range(0, len(P), slab):
            b = min(a + slab, len(P))
            _core.sample_points(packed, P[a:b], threads, spacing, density[a:b], albedo[a:b], cell[a:b], U[a:b])
            bar.update(b - a)
    finally:
        bar.close()
    grid = pv.ImageData(dimensions=tuple(int(d) for d in dims), spacing=(h, h, h), origin=tuple(lo.tolist()))
    grid.point_data["density"] = density
    grid.point_data["albedo"] = albedo
    grid.point_data["cell"] = cell
    if holds != "density" or sggx:
        sigma, S = _scene_fields(shell, P, density, cell, U, holds, eye, sggx)
        if sigma is not None:
            grid.point_data["sigma_t"] = sigma
        if S is not None:
            grid.point_data["sggx"] = S
    grid.field_data["holds"] = [holds]
    grid.field_data["filter"] = [filter]
    if path is not None:
        volumes.save_bake(grid, path)
    return grid


def _scene_fields(shell, P, density, cell, U, holds, eye, sggx):
    """Per grid point, from its cell's Jacobian there: ``sigma_t`` (float32, or None for
    ``holds="density"``) and the scene-space SGGX matrix (float32 (N, 6), or None)."""
    from .sggx import sggx_matrix, sggx_pack

    sigma = np.zeros(len(P), np.float32) if holds != "density" else None
    S = np.zeros((len(P), 6), np.float32) if sggx else None
    ds = np.ones(len(shell.deformations)) if shell.density_scale is None else shell.density_scale
    where = np.flatnonzero((density > 0) & (cell >= 0))
    order = where[np.argsort(cell[where], kind="stable")]
    cells, starts = np.unique(cell[order], return_index=True)
    finest = {}
    for c, idx in zip(cells, np.split(order, starts[1:])):
        T = shell.deformations[c]
        J = T.jacobian(U[idx])
        Ji = np.linalg.inv(J) if holds == "extinction" or S is not None else None
        if holds == "isotropic":
            sigma[idx] = shell.kappa * ds[c] * np.abs(np.linalg.det(J)) ** (-1 / 3) * density[idx]
        elif holds == "extinction":
            D = P[idx] - eye
            D /= np.maximum(np.linalg.norm(D, axis=1, keepdims=True), 1e-300)
            g = np.linalg.norm((Ji @ D[..., None])[..., 0], axis=1)
            sigma[idx] = shell.kappa * ds[c] * g * density[idx]
        if S is not None:
            tid = int(shell.texel_ids[c])
            if tid not in finest:
                tex = shell.texels[tid]
                finest[tid] = tex.level(tex.levels)["sggx"]
            s = finest[tid]
            r = s.shape[0]
            Uw = np.column_stack([U[idx, 0] % 1, U[idx, 1] % 1, U[idx, 2]])  # texels repeat in u, v
            i = np.clip(np.floor(Uw * r).astype(int), 0, r - 1)
            M = sggx_matrix(s[i[:, 0], i[:, 1], i[:, 2]]).astype(np.float64)
            M = np.swapaxes(Ji, 1, 2) @ M @ Ji  # normals go by J^-T: S -> J^-T S J^-1
            M /= np.maximum(np.trace(M, axis1=1, axis2=2), 1e-300)[:, None, None]
            S[idx] = sggx_pack(M)
    return sigma, S


def base_mesh(shell, color=(0.35, 0.25, 0.18), resolution: int = 4, **kw) -> Mesh:
    """The base of the shell as an opaque :class:`vtex.Mesh`: the surface the strands grow from.

    Every cell's ``w = 0`` face, `resolution` x `resolution` quads each (prisms: their base
    triangles), exactly.

    Parameters
    ----------
    shell : vtex.Shell
        The shell.
    color : (3,) colour, default (0.35, 0.25, 0.18)
        The mesh's linear albedo.
    resolution : int, default 4
        Quads per side of each cell's base face, 1 to 64.
    **kw
        ``specular`` and ``shininess`` of the :class:`vtex.Mesh`.

    Returns
    -------
    Mesh
        The base faces, unwelded between cells.

    Examples
    --------
    >>> import vtex
    >>> tex = vtex.Texel.from_grid([[[1.0]]])
    >>> base = vtex.explicit.base_mesh(vtex.Shell([vtex.deform.Affine.box([0, 0, 0], [2, 1, 1])], tex), resolution=2)
    >>> base.vertices.shape, base.faces.shape, float(base.vertices[:, 2].max())
    ((9, 3), (8, 3), 0.0)
    """
    if all(isinstance(T, Prism) for T in shell.deformations):
        V = np.concatenate([T.vertices for T in shell.deformations])
        return Mesh(V, np.arange(len(V)).reshape(-1, 3), color, **kw)
    r = as_int(resolution, "resolution", 1, 64)
    g = np.linspace(0, 1, r + 1)
    uu, vv = np.meshgrid(g, g, indexing="ij")
    U = np.stack([uu.ravel(), vv.ravel(), np.zeros(uu.size)], 1)
    quad = grid_faces(r, r)
    verts = np.concatenate([T.forward(U) for T in shell.deformations])
    faces = np.concatenate([quad + k * len(U) for k in range(len(shell.deformations))])
    return Mesh(verts, faces, color, **kw)


def _prism_piece(P: np.ndarray, F: np.ndarray, uvs: np.ndarray):
    """The texel's iso-surface (P, F) repeated over the tiles that the UV triangle `uvs`
    covers and cut to it: what a prism cell shows, in its texel coordinates."""
    from trimesh.intersections import slice_faces_plane

    lo, hi = np.floor(uvs.min(0)).astype(int), np.ceil(uvs.max(0)).astype(int)
    tiles = [(i, j) for i in range(lo[0], hi[0]) for j in range(lo[1], hi[1])]
    V = np.concatenate([P + [i, j, 0] for i, j in tiles])
    Fs = np.concatenate([F + k * len(P) for k in range(len(tiles))])
    for k in range(3):  # keep the side of edge k -> k+1 where the third corner lies
        a, b, c = uvs[k], uvs[(k + 1) % 3], uvs[(k + 2) % 3]
        n = np.array([-(b - a)[1], (b - a)[0], 0.0])
        if n[:2] @ (c - a) < 0:
            n = -n
        V, Fs = slice_faces_plane(V, Fs, n, np.array([*a, 0.0]))[:2]
        if len(Fs) == 0:
            break
    return np.asarray(V, np.float64), np.asarray(Fs, np.int64)


def iso_surface(texel, iso: float, level: int | None) -> tuple[np.ndarray, np.ndarray]:
    """Points in texel space and triangles of ``density = iso`` at a texel level.

    Values are taken at voxel centres and padded by empty voxels so that the surface closes at
    the cube's faces.

    Parameters
    ----------
    texel : Texel
        The texel.
    iso : float
        The density of the surface, above 0.
    level : int or None
        The level; None for the finest.

    Returns
    -------
    points : numpy.ndarray, shape (V, 3)
        Vertices in texel coordinates.
    faces : numpy.ndarray of int, shape (F, 3)
        Triangles.

    Examples
    --------
    >>> import vtex
    >>> P, F = vtex.explicit.iso_surface(vtex.Texel.from_grid([[[1.0]]]), 0.5, None)  # one full voxel
    >>> P.min(0).tolist(), P.max(0).tolist()  # halfway between its centre and the empty padding
    ([0.0, 0.0, 0.0], [1.0, 1.0, 1.0])
    """
    k = texel.levels if level is None else check_level(level, [texel])
    return _meshio.iso_points(texel.level(k)["density"], as_number(iso, "iso", low=0, low_open=True))

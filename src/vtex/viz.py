"""Visual debugging with pyvista: deformed cells, curved rays, octree leaves, texels and AOVs.

When a shell renders wrong, these views show why. The *builders* return pyvista datasets and
plot nothing, so that what they hold can be checked by numbers:

- :func:`cells`: the deformed cells of a shell as an ``UnstructuredGrid`` (hexahedra, and
  wedges for prisms; curved kinds cut into ``resolution^3`` pieces so that their curvature
  shows), with ``min/max det J`` and a fold flag per cell; :func:`iso_lines` draws the
  ``u, v, w`` iso-lines on their faces;
- :func:`ray`: one traced ray (:func:`pixel_ray` gives a pixel's): the scene points ``T(U)`` of
  its slice crossings as a polyline, the crossings with their Newton evaluations, the straight
  ray beside it, and the cells and octree leaves it crossed;
- :func:`leaves`: the octree nodes of one texel instance at a level, carried into scene space
  as deformed boxes with their density;
- :func:`texel`: a texel as a volume and as an iso-surface;
- :func:`aov`: the renderer's per-pixel outputs (evaluations, crossings, cell id) as an image.

:func:`plotter` composes any of them in a ``pyvista.Plotter`` with a legend and scalar bars;
:func:`plot` does that and shows it or writes a screenshot; :func:`show` opens a window when
there is a display, or writes a screenshot off screen. pyvista is an optional
dependency (``pip install 'vtex[viz]'``); ``import vtex`` does not need it.

Examples
--------
>>> import vtex
>>> from vtex import viz
>>> tex = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.4), 8)
>>> shell = vtex.Shell.from_surface(vtex.surfaces.plane(cells=2), 0.3, tex)
>>> grid = viz.cells(shell)
>>> grid.n_cells, bool(grid["folded"].any())
(4, False)
"""

from __future__ import annotations

import os
from pathlib import Path
import sys
from typing import NamedTuple
import warnings

import numpy as np

from . import _core
from ._checks import as_int, as_number, as_vector
from .deform import Deformation, Prism, curved_faces, fold_lattice
from .render import StuckRayWarning
from .scene import Camera, Scene, Shell
from .texel import Texel

__all__ = ["cells", "iso_lines", "ray", "pixel_ray", "leaves", "texel", "aov", "plotter", "plot", "show", "RayView",
           "TexelView", "has_display"]

AOVS = ("evals", "crossings", "cell_id", "depth", "alpha", "evals_per_crossing", "stuck")
MAX_RECORD = 1 << 16  # crossings of one ray kept by ray(): beyond, a walk is lost in the details


def _pv():
    """pyvista, imported on first use (an optional dependency)."""
    try:
        import pyvista
    except ImportError as exc:
        raise ImportError("vtex.viz needs pyvista: pip install 'vtex[viz]'") from exc
    return pyvista


def _tag(ds, view: str):
    ds.field_data["vtex_view"] = np.array([view])
    return ds


def _view(ds) -> str | None:
    try:
        return str(ds.field_data["vtex_view"][0])
    except (KeyError, IndexError, AttributeError):
        return None


def _det(J: np.ndarray) -> np.ndarray:
    """det of (..., 3, 3) matrices, written out (np.linalg.det is slow on many small ones)."""
    return (J[..., 0, 0] * (J[..., 1, 1] * J[..., 2, 2] - J[..., 1, 2] * J[..., 2, 1])
            - J[..., 0, 1] * (J[..., 1, 0] * J[..., 2, 2] - J[..., 1, 2] * J[..., 2, 0])
            + J[..., 0, 2] * (J[..., 1, 0] * J[..., 2, 1] - J[..., 1, 1] * J[..., 2, 0]))


def _curved(T: Deformation) -> bool:
    """Whether T bends straight lines of texel space (trilinear and prism cells are exact as
    VTK's linear hexahedra and wedges of their corners)."""
    return curved_faces(T)


# -- lattices -------------------------------------------------------------------------------
def _cube_lattice(n: int) -> np.ndarray:
    """(n+1)^3 points i/n of the unit cube, i fastest (index i + (n+1)(j + (n+1)k))."""
    return fold_lattice(n)


def _hexes(n: int) -> np.ndarray:
    """(n^3, 8) VTK hexahedra over :func:`_cube_lattice` (bottom face counter-clockwise, then top)."""
    m = n + 1
    i, j, k = (a.ravel() for a in np.meshgrid(np.arange(n), np.arange(n), np.arange(n), indexing="ij"))
    p = lambda a, b, c: (i + a) + m * ((j + b) + m * (k + c))
    return np.stack([p(0, 0, 0), p(1, 0, 0), p(1, 1, 0), p(0, 1, 0),
                     p(0, 0, 1), p(1, 0, 1), p(1, 1, 1), p(0, 1, 1)], 1)


def _triangle_lattice(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Barycentric weights (P, 3) of the points (i/n, j/n), i + j <= n, of a triangle, as the
    core's fold check places them (weights (1 - p - q, p, q)), and its n^2 small triangles
    (T, 3), counter-clockwise like the big one."""
    ij = [(i, j) for j in range(n + 1) for i in range(n + 1 - j)]
    index = {t: a for a, t in enumerate(ij)}
    p, q = np.array(ij, np.float64).T / n
    weights = np.stack([1 - p - q, p, q], 1)
    tris = []
    for j in range(n):
        for i in range(n - j):
            tris.append([index[i, j], index[i + 1, j], index[i, j + 1]])
            if i + j + 1 < n:
                tris.append([index[i + 1, j], index[i + 1, j + 1], index[i, j + 1]])
    return weights, np.array(tris, np.int64)


def _prism_lattice(T: Prism, n: int) -> np.ndarray:
    """Texel coordinates of the (triangle lattice) x (n + 1 heights) of a prism, heights slowest."""
    return fold_lattice(n, T)


def _wedges(n: int) -> np.ndarray:
    """(n^3, 6) VTK wedges over :func:`_prism_lattice`. VTK wants the base triangle turning
    clockwise seen from the top (its normal points away from the top face): (0, 2, 1)."""
    weights, tris = _triangle_lattice(n)
    P = len(weights)
    layers = [np.concatenate([tris[:, [0, 2, 1]] + k * P, tris[:, [0, 2, 1]] + (k + 1) * P], 1) for k in range(n)]
    return np.concatenate(layers)


def _lattice(T: Deformation, n: int) -> np.ndarray:
    return _prism_lattice(T, n) if isinstance(T, Prism) else _cube_lattice(n)


def _det_range(deformations, samples: int, chunk: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """Min and max of det J per cell over the fold check's lattice (that of
    :meth:`Deformation.min_det` with the same `samples`), chunked to bound memory."""
    dmin, dmax = np.empty(len(deformations)), np.empty(len(deformations))
    cube = _cube_lattice(samples)
    for start in range(0, len(deformations), chunk):
        group = deformations[start:start + chunk]
        lattices = [cube if not isinstance(T, Prism) else _prism_lattice(T, samples) for T in group]
        J = np.empty((sum(len(L) for L in lattices), 3, 3))
        at = 0
        for T, L in zip(group, lattices):  # the core's Jacobian; the lattice is ours and valid
            _core.jacobian(T.kind, T.params, L, J[at:at + len(L)])
            at += len(L)
        d = _det(J)
        bounds = np.cumsum([0] + [len(L) for L in lattices])
        dmin[start:start + len(group)] = np.minimum.reduceat(d, bounds[:-1])
        dmax[start:start + len(group)] = np.maximum.reduceat(d, bounds[:-1])
    return dmin, dmax


def _cell_grid(deformations, texel_ids, cell_ids, resolution: int | None, samples: int):
    """The UnstructuredGrid of `deformations` (see :func:`cells`), `cell_ids` naming them."""
    pv = _pv()
    from vtk import VTK_HEXAHEDRON, VTK_WEDGE

    dmin, dmax = _det_range(deformations, samples)
    curved = sum(_curved(T) for T in deformations)
    pieces = {}  # (is prism, n) -> cells of that tessellation
    for c, T in enumerate(deformations):
        n = (resolution or _default_pieces(curved)) if _curved(T) else (resolution or 1)
        pieces.setdefault((isinstance(T, Prism), n), []).append(c)
    points, conn, types, owner, point_U, point_det = [], [], [], [], [], []
    start = 0
    for (prism, n), members in pieces.items():
        local = _wedges(n) if prism else _hexes(n)
        X, U, dets = [], [], []
        for c in members:
            T = deformations[c]
            L = _lattice(T, n)
            x = np.empty_like(L)
            J = np.empty((len(L), 3, 3))
            _core.forward(T.kind, T.params, L, x)
            _core.jacobian(T.kind, T.params, L, J)
            X.append(x)
            U.append(L)
            dets.append(_det(J))
        sizes = np.array([len(u) for u in U])
        offsets = start + np.concatenate([[0], np.cumsum(sizes)[:-1]])
        cells_here = (local[None] + offsets[:, None, None]).reshape(-1, local.shape[1])
        conn.append(np.column_stack([np.full(len(cells_here), local.shape[1]), cells_here]).ravel())
        types.append(np.full(len(cells_here), VTK_WEDGE if prism else VTK_HEXAHEDRON, np.uint8))
        owner.append(np.repeat(members, len(local)))
        points += X
        point_U += U
        point_det += dets
        start += int(sizes.sum())
    owner = np.concatenate(owner)
    grid = pv.UnstructuredGrid(np.concatenate(conn), np.concatenate(types), np.concatenate(points))
    U = np.concatenate(point_U)
    for a, name in enumerate("uvw"):
        grid.point_data[name] = U[:, a]
    grid.point_data["det"] = np.concatenate(point_det)
    grid.cell_data["cell_id"] = np.asarray(cell_ids, np.int64)[owner]
    grid.cell_data["texel_id"] = np.asarray(texel_ids, np.int64)[owner]
    grid.cell_data["det_min"] = dmin[owner]
    grid.cell_data["det_max"] = dmax[owner]
    grid.cell_data["folded"] = ~(dmin[owner] > 0)
    grid.field_data["samples"] = np.array([samples])
    return _tag(grid, "cells")


PIECES_BUDGET = 100_000  # pieces of curved cells by default: a 10,000-cell view stays interactive


def _default_pieces(curved: int) -> int:
    """Pieces per axis of a curved cell by default: 4, fewer when `curved` cells of 4^3 pieces
    would pass PIECES_BUDGET (2 for 10,000 cells), at least 2 so that curvature shows."""
    n = 4
    while n > 2 and curved * n ** 3 > PIECES_BUDGET:
        n -= 1
    return n


def _check_shell(shell, name="shell") -> Shell:
    if not isinstance(shell, Shell):
        raise TypeError(f"{name} must be a vtex.Shell, got {type(shell).__name__}")
    return shell


def _check_resolution(resolution):
    return None if resolution is None else as_int(resolution, "resolution", 1, 32)


# -- cells ----------------------------------------------------------------------------------
def cells(shell: Shell, resolution: int | None = None, samples: int = 8, which=None):
    """The deformed cells of a shell as a pyvista ``UnstructuredGrid``.

    Each cell's map ``T`` is evaluated on a lattice of its texel space: hexahedral cells
    become ``n^3`` hexahedra over an ``(n + 1)^3`` lattice, prisms ``n^3`` wedges over the
    triangle's barycentric lattice times ``n + 1`` heights. Affine, trilinear and prism cells
    are exact with ``n = 1`` (VTK interpolates their corners the same way); curved kinds
    (tricubic, twist, bend, taper) default to ``n = 4``, enough to show how they bend, or to 3
    or 2 when a shell has so many curved cells that ``4^3`` pieces each would pass 100,000
    (``n = 2`` for 10,000 cells).

    Parameters
    ----------
    shell : Shell
    resolution : int, optional
        ``n`` for every cell (1 to 32); by default 1 for straight kinds, 2 to 4 for curved ones.
    samples : int
        Lattice of the fold check: ``det J`` is sampled on the ``(samples + 1)^3`` lattice of
        :meth:`vtex.deform.Deformation.min_det` (prisms: its barycentric lattice), as
        ``Shell(check=True, samples=8)`` does.
    which : sequence of int, optional
        Only these cells (indices into ``shell.deformations``).

    Returns
    -------
    pyvista.UnstructuredGrid
        Cell data, per output cell (pieces of one cell repeat its values): ``cell_id`` (index
        in the shell), ``texel_id``, ``det_min`` and ``det_max`` (over the fold lattice of the
        whole cell), ``folded`` (``det_min <= 0``: the shell's fold check refuses it). Point
        data: ``u``, ``v``, ``w`` (texel coordinates: ``contour`` gives iso-lines, see
        :func:`iso_lines`) and ``det`` (``det J`` at the point). Cells do not share points.

    Examples
    --------
    >>> import vtex
    >>> from vtex import viz
    >>> tex = vtex.Texel.from_grid([[[1.0]]])
    >>> folded = vtex.deform.Trilinear.box([0, 0, 0], [1, 1, 1]).corners
    >>> folded[7] = [-1.0, -1.0, -1.0]  # the top corner pulled through the cell
    >>> shell = vtex.Shell([vtex.deform.Twist(1.0), vtex.deform.Trilinear(folded)], tex, check=False)
    >>> grid = viz.cells(shell)
    >>> grid.n_cells, grid["folded"][[0, -1]].tolist()  # 4^3 pieces of the twist, then one hexahedron
    (65, [False, True])
    """
    _check_shell(shell)
    resolution = _check_resolution(resolution)
    samples = as_int(samples, "samples", 1, 64)
    ids = np.arange(len(shell.deformations)) if which is None else np.unique(np.asarray(which))
    if ids.ndim != 1 or not np.issubdtype(ids.dtype, np.integer) or len(ids) == 0:
        raise ValueError(f"which must be a non-empty sequence of cell indices, got {which!r}")
    if ids.min() < 0 or ids.max() >= len(shell.deformations):
        raise ValueError(f"which must index cells 0..{len(shell.deformations) - 1} of the shell, got "
                         f"[{ids.min()}, {ids.max()}]")
    return _cell_grid([shell.deformations[i] for i in ids], shell.texel_ids[ids], ids, resolution, samples)


def iso_lines(grid, count: int = 4):
    """The iso-lines ``u, v, w = k / count`` on the faces of :func:`cells` (or :func:`leaves`).

    Parameters
    ----------
    grid : pyvista.UnstructuredGrid
        With point data ``u``, ``v``, ``w``.
    count : int
        Lines per unit of texel coordinate (``k / count`` strictly inside each range).

    Returns
    -------
    pyvista.PolyData
        Lines, with point data ``axis`` (0, 1, 2 for ``u, v, w``) and ``value``.

    Examples
    --------
    >>> import vtex
    >>> from vtex import viz
    >>> box = vtex.Shell([vtex.deform.Trilinear.box([0, 0, 0], [2, 1, 1])], vtex.Texel.from_grid([[[1.0]]]))
    >>> lines = viz.iso_lines(viz.cells(box), count=2)  # u = v = w = 1/2: four lines on each axis
    >>> sorted(set(lines["axis"].tolist())), round(float(lines.bounds[1]), 6)
    ([0, 1, 2], 2.0)
    """
    pv = _pv()
    count = as_int(count, "count", 1, 1000)
    for name in "uvw":
        if name not in grid.point_data:
            raise ValueError(f"grid must carry point data u, v, w (from vtex.viz.cells or leaves), lacks {name!r}")
    surface = _surface(grid)
    parts = []
    for a, name in enumerate("uvw"):
        lo, hi = float(surface[name].min()), float(surface[name].max())
        values = np.arange(np.floor(lo * count) + 1, np.ceil(hi * count)) / count
        values = values[(values > lo + 1e-9) & (values < hi - 1e-9)]
        if len(values) == 0:
            continue
        lines = surface.contour(isosurfaces=values.tolist(), scalars=name)
        if lines.n_points == 0:
            continue
        lines.point_data["axis"] = np.full(lines.n_points, a, np.int64)
        lines.point_data["value"] = np.asarray(lines[name], np.float64)
        for other in ("u", "v", "w", "det"):
            if other in lines.point_data:
                del lines.point_data[other]
        parts.append(lines)
    out = pv.merge(parts) if parts else pv.PolyData()
    return _tag(out, "iso_lines")


# -- rays -----------------------------------------------------------------------------------
def pixel_ray(camera: Camera, pixel, size) -> tuple[np.ndarray, np.ndarray]:
    """``(origin, unit direction)`` of the ray through the centre of pixel ``(x, y)`` of a
    ``size = (width, height)`` render: the renderer's pinhole model (row 0 at the top, `fov`
    the vertical field of view, square pixels).

    Examples
    --------
    >>> import vtex
    >>> from vtex import viz
    >>> O, D = viz.pixel_ray(vtex.Camera(eye=(0, -3, 0), target=(0, 0, 0)), (1, 1), (3, 3))
    >>> O.tolist(), D.round(6).tolist()  # the centre pixel looks at the target
    ([0.0, -3.0, 0.0], [0.0, 1.0, 0.0])
    """
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a vtex.Camera, got {type(camera).__name__}")
    w, h = _size(size)
    return camera.ray(_pixel(pixel, (w, h)), (w, h))


def _size(size) -> tuple[int, int]:
    try:
        w, h = size
    except (TypeError, ValueError):
        raise ValueError(f"size must be (width, height), got {size!r}") from None
    return as_int(w, "size[0] (width)", 1, 65536), as_int(h, "size[1] (height)", 1, 65536)


def _pixel(pixel, size) -> tuple[int, int]:
    try:
        x, y = pixel
    except (TypeError, ValueError):
        raise ValueError(f"pixel must be (x, y), got {pixel!r}") from None
    w, h = size
    x, y = as_int(x, "pixel[0] (x)"), as_int(y, "pixel[1] (y)")
    if not (0 <= x < w and 0 <= y < h):
        raise ValueError(f"pixel {(x, y)} lies outside the {w}x{h} image: x must be in [0, {w - 1}], "
                         f"y in [0, {h - 1}] (row 0 at the top)")
    return x, y


class RayView(NamedTuple):
    """What :func:`ray` returns: the datasets of one traced ray, and its record."""

    path: object        #: PolyData polyline through ``T(U)`` of every crossing, in order
    crossings: object   #: PolyData: the same points as vertices (point data as `path`)
    straight: object    #: PolyData line ``origin + t direction`` over the traced range (padded by a quarter)
    cells: object       #: UnstructuredGrid of the cells crossed (:func:`cells`; ``cell_id`` global)
    leaves: object      #: UnstructuredGrid of the octree leaves crossed, as deformed boxes
    texel_path: object  #: PolyData: the crossings ``U`` in texel space, one polyline per cell visit
    origin: np.ndarray
    direction: np.ndarray
    record: dict        #: trace_ray's record as arrays: t, U (K, 3), cell, axis, evals, ...


def _global_cell(scene: Scene, c: int) -> tuple[Shell, int]:
    return scene.cell(c)


def ray(scene: Scene, pixel=None, size=None, *, origin=None, direction=None, resolution: int | None = None,
        samples: int = 8) -> RayView:
    """Trace one ray through a scene's shells and lay out what the curved walk did.

    The core's walker records, for every slice crossing, the cell, the axis of the slice, its
    ray parameter ``t``, its texel-space point ``U`` and the Newton evaluations it took. Here
    the crossings are carried back into scene space through their cells' ``T``: on a good
    shell ``T(U)`` lies on the straight ray at ``origin + t direction`` (point data
    ``residual`` is the distance); where a cell folds, the walk goes astray and it shows.

    Parameters
    ----------
    scene : Scene
    pixel : (x, y), optional
        The ray of that pixel of a `size` render (:func:`pixel_ray`).
    size : (width, height)
        The image size `pixel` refers to.
    origin, direction : (3,) vectors, optional
        An explicit ray instead of a pixel's.
    resolution, samples : int
        As for :func:`cells` (the crossed cells and the leaves are tessellated alike).

    Returns
    -------
    RayView
        ``path`` and ``crossings`` carry point data ``t``, ``cell`` (global index over the
        scene's shells, in order, as the ``cell_id`` AOV), ``axis`` (0, 1, 2: a slice of
        ``u, v, w``; 3 to 5: a prism's side), ``evals`` (Newton evaluations of that crossing)
        and ``residual``. ``leaves`` holds, per segment between crossings, the octree leaf it
        lies in (the leaf holding the segment's midpoint; for a cell's first segment, the leaf
        just before its end point along the ray's texel-space tangent ``J^-1 D``), with cell
        data ``cell``, ``node``, ``level``, ``density`` and ``segment`` (index of its
        crossing).

    Examples
    --------
    >>> import vtex
    >>> from vtex import viz
    >>> tex = vtex.Texel.from_grid([[[0.0]]])  # empty: the ray crosses the cell whole
    >>> scene = vtex.Scene(camera=vtex.Camera(eye=(0.5, -2, 0.5), target=(0.5, 0.5, 0.5)),
    ...                    shells=[vtex.Shell([vtex.deform.Twist(0.8)], tex)])
    >>> view = viz.ray(scene, (16, 12), (32, 24))
    >>> view.path.n_points, float(view.path["residual"].max()) < 1e-9  # leaves through the back face
    (1, True)
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a vtex.Scene, got {type(scene).__name__}")
    if (pixel is None) == (origin is None and direction is None):
        raise ValueError("give either pixel (with size) or origin and direction, not both and not neither")
    if pixel is not None:
        if size is None:
            raise ValueError("pixel needs the image size it refers to: pass size=(width, height)")
        O, D = pixel_ray(scene.camera, pixel, size)
    else:
        if origin is None or direction is None:
            raise ValueError("an explicit ray needs both origin and direction")
        O, D = as_vector(origin, "origin"), as_vector(direction, "direction", nonzero=True)
        D = D / np.linalg.norm(D)
    resolution = _check_resolution(resolution)
    samples = as_int(samples, "samples", 1, 64)
    if not scene.shells:
        raise ValueError("the scene has no shell: there is no curved walk to show")
    pv = _pv()
    from .render import pack

    r = _core.trace_ray(pack(scene), O, D, max_record=MAX_RECORD)
    rec = {"t": np.asarray(r["t"], np.float64), "U": np.asarray(r["U"], np.float64).reshape(-1, 3),
           "cell": np.asarray(r["cell"], np.int64), "axis": np.asarray(r["axis"], np.int64),
           "evals": np.asarray(r["evals"], np.int64), "rgb": np.asarray(r["rgb"]),
           "transmittance": float(r["transmittance"]), "total_evals": int(r["total_evals"]),
           "total_crossings": int(r["total_crossings"]), "truncated": bool(r["truncated"]),
           "stuck": int(r["stuck"])}
    if rec["truncated"]:
        warnings.warn(f"the ray made more than {MAX_RECORD} crossings; the first {MAX_RECORD} are shown",
                      stacklevel=2)
    if rec["stuck"]:
        warnings.warn(f"{rec['stuck']} walk(s) of this ray got stuck and were ended by the core's guard (the "
                      "last crossings shown are where the walk stopped)", StuckRayWarning, stacklevel=2)
    K = len(rec["t"])
    X = np.empty((K, 3))
    for k in range(K):
        shell, local = _global_cell(scene, int(rec["cell"][k]))
        X[k] = shell.deformations[local].forward(rec["U"][k])[0]
    on_ray = O + rec["t"][:, None] * D
    data = {"t": rec["t"], "cell": rec["cell"], "axis": rec["axis"], "evals": rec["evals"],
            "residual": np.linalg.norm(X - on_ray, axis=1) if K else np.zeros(0)}
    path = _polyline(X)
    crossings = pv.PolyData(X if K else np.zeros((0, 3)))
    for name, a in data.items():
        path.point_data[name] = a
        crossings.point_data[name] = a
    # The straight ray over the traced range (as long as the scene is far when nothing was crossed).
    if K:
        t0, t1 = rec["t"].min(), rec["t"].max()
        pad = 0.25 * max(t1 - t0, 1e-3 * (1 + t1))
        t0, t1 = max(t0 - pad, 0.0), t1 + pad
    else:
        b = _scene_bounds(scene)  # (3, 2): axis, then low and high
        corners = np.array([[b[0][i], b[1][j], b[2][k]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
        t0, t1 = 0.0, float(np.max(np.linalg.norm(corners - O, axis=1)))  # as long as the scene is far
    straight = pv.Line(O + t0 * D, O + t1 * D)
    # Cells crossed, and per segment the octree leaf it lies in.
    prism = np.array([isinstance(_global_cell(scene, int(c))[0].deformations[_global_cell(scene, int(c))[1]], Prism)
                      for c in rec["cell"]], bool)
    visit = _visits(rec, prism)
    crossed = list(dict.fromkeys(rec["cell"].tolist()))
    cell_parts, leaf_parts, texel_lines = [], [], []
    for c in crossed:
        shell, local = _global_cell(scene, c)
        g = _cell_grid([shell.deformations[local]], shell.texel_ids[[local]], [c], resolution, samples)
        cell_parts.append(g)
    for k in range(K):
        shell, local = _global_cell(scene, int(rec["cell"][k]))
        T = shell.deformations[local]
        tex = shell.texels[shell.texel_ids[local]]
        U1 = rec["U"][k]
        if k > 0 and visit[k] == visit[k - 1]:
            Um = 0.5 * (rec["U"][k - 1] + U1)
        else:  # the cell's first segment: its start is not recorded; step back along J^-1 D
            Du = np.linalg.lstsq(T.jacobian(U1)[0], D, rcond=None)[0]  # lstsq: J may be singular where cells fold
            Um = U1 - 1e-7 * Du / max(np.abs(Du).max(), 1e-300)
        node, level, lo = _locate(tex, Um, prism=isinstance(T, Prism))
        leaf_parts.append((T, tex, int(rec["cell"][k]), node, level, lo, k))
    for v in np.unique(visit):
        at = np.flatnonzero(visit == v)
        line = _polyline(rec["U"][at])
        line.point_data["cell"] = rec["cell"][at]
        line.point_data["evals"] = rec["evals"][at]
        texel_lines.append(line)
    cells_grid = pv.merge(cell_parts) if cell_parts else pv.UnstructuredGrid()
    _tag(cells_grid, "cells")
    leaves_grid = _leaf_grid(leaf_parts, resolution) if leaf_parts else _tag(pv.UnstructuredGrid(), "leaves")
    texel_path = pv.merge(texel_lines) if texel_lines else pv.PolyData()
    for ds, name in ((path, "ray_path"), (crossings, "ray_crossings"), (straight, "straight_ray"),
                     (texel_path, "texel_path")):
        _tag(ds, name)
    return RayView(path, crossings, straight, cells_grid, leaves_grid, texel_path, O, D, rec)


def _surface(grid):
    """The outer faces of an UnstructuredGrid (faces of pieces that share no points)."""
    try:
        return grid.extract_surface(algorithm="dataset_surface")
    except TypeError:  # pyvista before 0.47 has a single algorithm
        return grid.extract_surface()


def _polyline(X: np.ndarray):
    """One polyline cell through the points X (none for fewer than two points)."""
    pv = _pv()
    if len(X) < 2:
        return pv.PolyData(X if len(X) else np.zeros((0, 3)))
    return pv.PolyData(X, lines=np.concatenate([[len(X)], np.arange(len(X))]))


def _visits(rec: dict, prism: np.ndarray) -> np.ndarray:
    """Index of the cell visit of each crossing: a new visit starts when the cell changes or
    the previous crossing left its cell (on a face ``u, v, w = 0 or 1``; a prism's texel
    repeats in ``u, v``, so there only ``w = 0, 1`` and its sides)."""
    visit = np.zeros(len(rec["t"]), np.int64)
    for k in range(1, len(visit)):
        a, U = int(rec["axis"][k - 1]), rec["U"][k - 1]
        left = a >= 3 or ((a == 2 or not prism[k - 1]) and (U[a] <= 0 or U[a] >= 1))
        visit[k] = visit[k - 1] + (rec["cell"][k] != rec["cell"][k - 1] or left)
    return visit


def _scene_bounds(scene: Scene) -> np.ndarray:
    b = [s.bounds() for s in scene.shells]
    return np.array([np.min([lo for lo, _ in b], 0), np.max([hi for _, hi in b], 0)]).T


# -- octree leaves --------------------------------------------------------------------------
_OFFSETS = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], np.int64)


def _locate(tex: Texel, U: np.ndarray, prism: bool = False, max_level: int | None = None):
    """(node, level, lo) of the octree node holding texel point U: the leaf, or its ancestor
    at `max_level`. Prisms read the texel periodically in (u, v); lo is then in the prism's
    own texel coordinates (the tile the point lies in)."""
    U = np.asarray(U, np.float64).copy()
    tile = np.zeros(3)
    if prism:
        tile[:2] = np.floor(U[:2])
        U -= tile
    U = np.clip(U, 0.0, 1.0)
    node, level, corner = 0, 0, np.zeros(3, np.int64)
    deepest = tex.levels if max_level is None else max_level
    while tex.child[node] >= 0 and level < deepest:
        size = 0.5 ** (level + 1)
        bits = (U >= (2 * corner + 1) * size).astype(np.int64)
        node = int(tex.child[node] + bits[0] + 2 * bits[1] + 4 * bits[2])
        corner = 2 * corner + bits
        level += 1
    return node, level, corner * 0.5 ** level + tile


def _node_corners(tex: Texel) -> np.ndarray:
    """(M, 3) integer corner of every node at its own level."""
    corner = np.zeros((len(tex.child), 3), np.int64)
    for k in range(tex.levels):
        parents = np.flatnonzero((tex.level_of == k) & (tex.child >= 0))
        if len(parents) == 0:
            break
        kids = tex.child[parents][:, None] + np.arange(8)[None]
        corner[kids] = 2 * corner[parents][:, None] + _OFFSETS[None]
    return corner


def _box_hexes(T: Deformation, lo: np.ndarray, size: np.ndarray, n: int):
    """Points and (B n^3, 8) hexahedra of texel boxes [lo, lo + size] carried by T, each cut
    into n^3 pieces."""
    L = _cube_lattice(n)
    U = (lo[:, None, :] + size[:, None, None] * L[None]).reshape(-1, 3)
    X = np.empty_like(U)
    _core.forward(T.kind, T.params, np.ascontiguousarray(U), X)
    local = _hexes(n)
    cells_ = (local[None] + (np.arange(len(lo)) * len(L))[:, None, None]).reshape(-1, 8)
    return X, U, cells_


def _leaf_grid(parts, resolution):
    """An UnstructuredGrid of deformed octree boxes: parts are (T, texel, cell, nodes, levels, lo,
    segment), scalars or arrays."""
    pv = _pv()
    from vtk import VTK_HEXAHEDRON

    points, uvw, conn, data = [], [], [], {k: [] for k in ("cell", "node", "level", "density", "segment")}
    start = 0
    for T, tex, cell, node, level, lo, segment in parts:
        node, level = np.atleast_1d(node), np.atleast_1d(level)
        lo = np.atleast_2d(lo)
        size = 0.5 ** level.astype(np.float64)
        base = (resolution or 4) if _curved(T) else 1
        for n in np.unique(np.maximum(1, np.ceil(base * size - 1e-9)).astype(int)):
            pick = np.flatnonzero(np.maximum(1, np.ceil(base * size - 1e-9)).astype(int) == n)
            X, U, hexes = _box_hexes(T, lo[pick], size[pick], int(n))
            points.append(X)
            uvw.append(U)
            conn.append(hexes + start)
            start += len(X)
            per = n ** 3
            data["cell"].append(np.full(len(pick) * per, cell))
            data["node"].append(np.repeat(node[pick], per))
            data["level"].append(np.repeat(level[pick], per))
            data["density"].append(np.repeat(tex.density[node[pick]].astype(np.float64), per))
            data["segment"].append(np.full(len(pick) * per, segment) if np.isscalar(segment) else
                                   np.repeat(np.atleast_1d(segment)[pick], per))
    hexes = np.concatenate(conn)
    grid = pv.UnstructuredGrid(np.column_stack([np.full(len(hexes), 8), hexes]).ravel(),
                               np.full(len(hexes), VTK_HEXAHEDRON, np.uint8), np.concatenate(points))
    U = np.concatenate(uvw)
    for a, name in enumerate("uvw"):
        grid.point_data[name] = U[:, a]
    for name, arrays in data.items():
        grid.cell_data[name] = np.concatenate(arrays)
    return _tag(grid, "leaves")


def _boxes_meet_triangle(lo, hi, tri) -> np.ndarray:
    """Whether each 2D box [lo, hi] (B, 2) overlaps the triangle `tri` (3, 2) (separating axes)."""
    ok = np.ones(len(lo), bool)
    axes = [np.array([1.0, 0.0]), np.array([0.0, 1.0])]
    for k in range(3):
        e = tri[(k + 1) % 3] - tri[k]
        axes.append(np.array([-e[1], e[0]]))
    for a in axes:
        t = tri @ a
        c = 0.5 * (lo + hi) @ a
        r = 0.5 * (hi - lo) @ np.abs(a)
        ok &= (c + r >= t.min() - 1e-12) & (c - r <= t.max() + 1e-12)
    return ok


def leaves(shell: Shell, cell: int, level: int | None = None, *, empty: bool = False,
           resolution: int | None = None):
    """The octree of one texel instance carried into scene space: the nodes a walk at `level`
    reads (nodes of that level, and leaves above it), as deformed boxes.

    Parameters
    ----------
    shell : Shell
    cell : int
        Which cell (index into ``shell.deformations``); its texel is shown through its ``T``.
    level : int, optional
        Octree level (0: the root); default the finest.
    empty : bool
        Also show nodes of density 0 (by default only those holding matter).
    resolution : int, optional
        Pieces per unit of texel length along each axis for curved cells (default 4, so a
        leaf of size 1/2 is cut in 2^3); straight kinds are exact in one piece.

    Returns
    -------
    pyvista.UnstructuredGrid
        Hexahedra, cell data ``density``, ``level``, ``node``, ``cell``; point data ``u, v, w``.
        A prism shows every tile of the texel its UV triangle meets, whole boxes (they may
        reach past the triangle).

    Examples
    --------
    >>> import numpy as np, vtex
    >>> from vtex import viz
    >>> d = np.zeros((4, 4, 4)); d[0:2, 0:2, 0:2] = 1.0  # one full node of level 1
    >>> tex = vtex.Texel.from_grid(d, normal=np.zeros((4, 4, 4, 3)))  # no normals: one leaf
    >>> shell = vtex.Shell([vtex.deform.Affine.box([0, 0, 0], [2, 2, 1])], tex)
    >>> boxes = viz.leaves(shell, 0)
    >>> boxes.n_cells, round(float(boxes.compute_cell_sizes()["Volume"].sum()), 9)  # 1/8 of the texel, x 4
    (1, 0.5)
    """
    _check_shell(shell)
    cell = as_int(cell, "cell", 0, len(shell.deformations) - 1)
    T = shell.deformations[cell]
    tex = shell.texels[shell.texel_ids[cell]]
    level = tex.levels if level is None else as_int(level, "level", 0, tex.levels)
    if not isinstance(empty, (bool, np.bool_)):
        raise TypeError(f"empty must be True or False, got {empty!r}")
    resolution = _check_resolution(resolution)
    pick = np.flatnonzero((tex.level_of == level) | ((tex.child < 0) & (tex.level_of < level)))
    if not empty:
        pick = pick[tex.density[pick] > 0]
    if len(pick) == 0:
        raise ValueError(f"cell {cell}'s texel holds no matter at level {level}: nothing to show (empty=True "
                         "shows the empty nodes)")
    lv = tex.level_of[pick].astype(np.int64)
    lo = _node_corners(tex)[pick] * (0.5 ** lv)[:, None]
    nodes = pick
    if isinstance(T, Prism):  # every tile the UV triangle meets, boxes that overlap it
        uv = T.uvs
        tiles = [(i, j) for i in range(int(np.floor(uv[:, 0].min())), int(np.ceil(uv[:, 0].max())))
                 for j in range(int(np.floor(uv[:, 1].min())), int(np.ceil(uv[:, 1].max())))]
        shifted = np.concatenate([lo + [i, j, 0] for i, j in tiles])
        nodes, lv = np.tile(pick, len(tiles)), np.tile(lv, len(tiles))
        size = 0.5 ** lv
        keep = _boxes_meet_triangle(shifted[:, :2], shifted[:, :2] + size[:, None], uv)
        lo, nodes, lv = shifted[keep], nodes[keep], lv[keep]
        if len(lo) == 0:
            raise ValueError(f"no node of cell {cell}'s texel with matter meets its UV triangle at level {level}")
    grid = _leaf_grid([(T, tex, cell, nodes, lv, lo, np.full(len(nodes), -1))], resolution)
    del grid.cell_data["segment"]
    return grid


# -- texels and AOVs ------------------------------------------------------------------------
class TexelView(NamedTuple):
    """What :func:`texel` returns."""

    volume: object   #: ImageData over the unit cube, cell data density, normal, albedo, sggx (one voxel a cell)
    surface: object  #: PolyData: the iso-surface ``density = iso`` in texel space


def texel(tex: Texel, level: int | None = None, iso: float = 0.5) -> TexelView:
    """A texel as a volume (its dense level, :meth:`vtex.Texel.to_pyvista`) and as the
    iso-surface ``density = iso`` (marching cubes on voxel centres, closed at the cube's
    faces, as :meth:`vtex.Shell.extract_mesh` uses).

    Examples
    --------
    >>> import vtex
    >>> from vtex import viz
    >>> t = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.3), 16)
    >>> view = viz.texel(t)
    >>> view.volume.n_cells, view.surface.n_points > 0
    (4096, True)
    """
    from .explicit import iso_surface

    if not isinstance(tex, Texel):
        raise TypeError(f"tex must be a vtex.Texel, got {type(tex).__name__}")
    level = tex.levels if level is None else as_int(level, "level", 0, tex.levels)
    iso = as_number(iso, "iso", low=0, low_open=True)
    pv = _pv()
    volume = tex.to_pyvista(level)
    P, F = iso_surface(tex, iso, level)
    surface = pv.PolyData(P, np.column_stack([np.full(len(F), 3), F]).ravel()) if len(F) else pv.PolyData()
    return TexelView(_tag(volume, "texel_volume"), _tag(surface, "texel_surface"))


def aov(image, name: str = "evals"):
    """The renderer's per-pixel outputs as a flat ``ImageData``, one cell a pixel (``x`` to
    the right, row 0 of the image at the top, the plane ``z = 0``), for heat maps.

    Parameters
    ----------
    image : vtex.Image
        From :func:`vtex.render`.
    name : str
        The array to show (the active scalars): ``evals`` (T/J evaluations, Newton's and the
        entries'), ``crossings`` (slice crossings), ``cell_id`` (first cell entered, -1 none),
        ``depth``, ``alpha``, ``evals_per_crossing`` or ``stuck`` (walks a guard ended). Every
        one is stored.

    Examples
    --------
    >>> import numpy as np, vtex
    >>> from vtex import viz
    >>> img = vtex.Image(np.zeros((2, 3, 4), np.float32), {"evals": np.arange(6, dtype=np.float32).reshape(2, 3)})
    >>> grid = viz.aov(img)
    >>> grid.dimensions, grid["evals"].tolist()  # bottom row first, as VTK's y runs up
    ((4, 3, 1), [3.0, 4.0, 5.0, 0.0, 1.0, 2.0])
    """
    from .image import Image

    if not isinstance(image, Image):
        raise TypeError(f"image must be a vtex.Image (from vtex.render), got {type(image).__name__}")
    if name not in AOVS:
        raise ValueError(f"name must be one of {AOVS}, got {name!r}")
    aovs = dict(image.aovs)
    if "evals" in aovs and "crossings" in aovs:
        aovs["evals_per_crossing"] = np.divide(aovs["evals"], aovs["crossings"],
                                               out=np.zeros_like(aovs["evals"]), where=aovs["crossings"] > 0)
    if name not in aovs:
        raise ValueError(f"the image has no {name!r} output (it has {sorted(aovs)})")
    pv = _pv()
    h, w = image.rgba.shape[:2]
    grid = pv.ImageData(dimensions=(w + 1, h + 1, 1), spacing=(1, 1, 1), origin=(0, 0, 0))
    for key, a in aovs.items():
        grid.cell_data[key] = np.asarray(a, np.float32)[::-1].ravel()  # VTK: x fastest, y up
    grid.set_active_scalars(name, preference="cell")
    grid.field_data["aov"] = np.array([name])
    return _tag(grid, "aov")


# -- plotting -------------------------------------------------------------------------------
_TITLES = {"det_min": "min det J", "det_max": "max det J", "det": "det J", "density": "density",
           "evals": "Newton evaluations", "crossings": "slice crossings", "cell_id": "cell id", "depth": "depth",
           "alpha": "alpha", "evals_per_crossing": "evaluations per crossing", "texel_id": "texel id",
           "stuck": "stuck walks"}


def has_display() -> bool:
    """Whether an interactive window can open: a ``DISPLAY`` or ``WAYLAND_DISPLAY`` on Linux
    and other X11 systems (macOS and Windows always have one)."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _camera(plotter, camera, ray_view: RayView | None = None):
    if camera is None and ray_view is not None and ray_view.cells.n_cells:
        # From the side of the ray, which then runs across the picture, left to right.
        D = ray_view.direction
        e = np.cross(D, [0.0, 0.0, 1.0])
        e = e if np.linalg.norm(e) > 1e-3 else np.cross(D, [1.0, 0.0, 0.0])
        e /= np.linalg.norm(e)
        focal = np.asarray(ray_view.cells.center)
        plotter.camera.focal_point, plotter.camera.position = focal, focal - e
        plotter.camera.up = np.cross(-e, D) if np.cross(-e, D) @ [0, 0, 1] >= 0 else -np.cross(-e, D)
        plotter.reset_camera()
        return
    if camera is None:
        plotter.camera_position = "iso"
        plotter.reset_camera()
        return
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a vtex.Camera, got {type(camera).__name__}")
    plotter.camera.position, plotter.camera.focal_point = camera.eye, camera.target
    plotter.camera.up, plotter.camera.view_angle = camera.up, camera.fov
    plotter.reset_camera_clipping_range()


_FONT = [1.0]  # text scale of the plotter being built: small windows get small text


def _bar(title: str, position: int) -> dict:
    """Horizontal scalar bars stacked from the bottom of the panel."""
    f = _FONT[0]
    return {"title": title, "vertical": False, "position_x": 0.3, "position_y": 0.03 + 0.11 * position,
            "height": 0.06, "width": 0.62, "title_font_size": max(5, round(14 * f)),
            "label_font_size": max(5, round(12 * f)), "fmt": "%.3g", "n_labels": 5 if f > 0.5 else 3}


def _text(p, text: str):
    p.add_text(text, position="upper_edge", font_size=max(5, round(11 * _FONT[0])), color="white")


def _add_cells(p, grid, scalars, bars, lines):
    scalars = scalars or "det_min"
    d = np.asarray(grid[scalars], np.float64)
    clim = None
    kw = {}
    if scalars in ("det_min", "det_max", "det"):
        m = float(np.abs(d).max()) or 1.0
        clim, kw = [-m, m], {"cmap": "RdBu"}  # zero, the fold, in the middle (white); folds red
    else:
        kw = {"cmap": "viridis"}
    # Edges of every cell, unless the cells are the many pieces of curved ones (a black mesh of them).
    edges = not np.any(grid.celltypes == _pv().CellType.HEXAHEDRON) or grid.n_cells < 2000
    p.add_mesh(grid, scalars=scalars, clim=clim, show_edges=bool(edges), edge_color="#333333", line_width=1,
               scalar_bar_args=_bar(_TITLES.get(scalars, scalars), len(bars)),
               label=f"cells ({_TITLES.get(scalars, scalars)})", **kw)
    bars.append(scalars)
    folded = np.asarray(grid["folded"], bool)
    if folded.any():
        p.add_mesh(grid.extract_cells(np.flatnonzero(folded)).extract_feature_edges(), color="#ff2020", line_width=3,
                   label=f"folded ({len(np.unique(np.asarray(grid['cell_id'])[folded]))} cells)")
    if lines:
        iso = iso_lines(grid)
        if iso.n_points:
            p.add_mesh(iso, color="black", line_width=1, label="u, v, w iso-lines")


def _add_leaves(p, grid, bars, opacity=1.0, label="octree leaves"):
    if grid.n_cells == 0:
        return
    p.add_mesh(grid, scalars="density", cmap="magma", clim=[0, 1], show_edges=True, edge_color="#222222",
               opacity=opacity, scalar_bar_args=_bar("density", len(bars)), label=label)
    bars.append("density")


def _add_ray(p, view: RayView, bars):
    p.add_mesh(view.straight, color="#bbbbbb", line_width=2, label="straight ray")
    if view.cells.n_cells:
        outline = _surface(view.cells).extract_feature_edges(feature_angle=30, manifold_edges=False)
        p.add_mesh(outline, color="#4060ff", line_width=1, label="cells crossed")
    _add_leaves(p, view.leaves, bars, opacity=0.45, label="leaves crossed")
    if view.path.n_points > 1:
        p.add_mesh(view.path, color="#ffd000", line_width=4, label="crossings T(U)")
    if view.crossings.n_points:
        p.add_mesh(view.crossings, scalars="evals", cmap="viridis", point_size=11, render_points_as_spheres=True,
                   scalar_bar_args=_bar("Newton evaluations", len(bars)), label="slice crossings")
        bars.append("evals")


def _add_texel_volume(p, view: TexelView):
    p.add_volume(view.volume, scalars="density", cmap="bone", opacity="linear", clim=[0, 1],
                 scalar_bar_args=_bar("texel density", 0))  # not the leaves' bar of another panel
    p.add_mesh(_pv().Box((0, 1, 0, 1, 0, 1)), style="wireframe", color="white")
    _text(p, "texel: volume")


def _add_texel_surface(p, view: TexelView):
    if view.surface.n_points:
        p.add_mesh(view.surface, color="#d08040", smooth_shading=True)
    p.add_mesh(_pv().Box((0, 1, 0, 1, 0, 1)), style="wireframe", color="white")
    _text(p, "texel: iso-surface")


def _add_aov(p, grid, bars):
    name = str(grid.field_data["aov"][0])
    d = np.asarray(grid[name], np.float64)
    d = d[np.isfinite(d)]
    top = float(np.percentile(d[d > 0], 99.5)) if np.any(d > 0) else 1.0  # a few hot pixels saturate
    kw = {"cmap": "inferno", "clim": [0, max(top, 1e-9)], "above_color": "white"}
    if name == "cell_id":  # categorical: a colour per cell, the background below the range
        kw = {"cmap": "tab20", "clim": [0, max(float(d.max()), 1.0)], "below_color": "black"}
    # Its own title: pyvista merges scalar bars of one title across panels (the ray's evaluations).
    p.add_mesh(grid, scalars=name, scalar_bar_args=_bar(_TITLES.get(name, name) + " per pixel", len(bars)),
               lighting=False, **kw)
    bars.append(name)
    p.view_xy()
    p.enable_parallel_projection()
    p.reset_camera()


def plotter(*views, camera: Camera | None = None, window_size=(1024, 768), off_screen: bool | None = None,
            scalars: str | None = None, iso: bool = False, legend: bool = True, title: str | None = None):
    """A ``pyvista.Plotter`` showing `views` (anything the builders of this module return),
    with a legend and scalar bars. The 3D views share the first panel; each AOV image, and a
    texel's volume and iso-surface, get panels of their own beside it.

    Parameters
    ----------
    views : datasets or view tuples
        From :func:`cells`, :func:`iso_lines`, :func:`ray`, :func:`leaves`, :func:`texel`, :func:`aov`.
    camera : vtex.Camera, optional
        Look as the render does; default an isometric view of everything.
    window_size : (width, height)
    off_screen : bool, optional
        Default: off screen when there is no display (:func:`has_display`).
    scalars : str, optional
        The cell array that colours :func:`cells` (default ``det_min``).
    iso : bool
        Also draw the ``u, v, w`` iso-lines on the cells.
    legend : bool
    title : str, optional
    """
    pv = _pv()
    if not views:
        raise ValueError("plotter needs at least one view (from vtex.viz.cells, ray, leaves, texel or aov)")
    flat = []
    for i, v in enumerate(views):
        kind = "ray" if isinstance(v, RayView) else "texel" if isinstance(v, TexelView) else _view(v)
        if kind not in ("ray", "texel", "cells", "leaves", "aov", "iso_lines"):
            raise TypeError(f"views[{i}] is not a vtex.viz view (got {type(v).__name__}); build it with "
                            "vtex.viz.cells, ray, leaves, texel or aov")
        flat.append((kind, v))
    w, h = _size(window_size)
    _FONT[0] = min(1.0, max(0.3, h / 700))
    off_screen = (not has_display()) if off_screen is None else bool(off_screen)
    scenes = [(k, v) for k, v in flat if k not in ("aov", "texel")]
    panels = [(k, v) for k, v in flat if k in ("aov", "texel")]
    n = (1 if scenes else 0) + sum(2 if k == "texel" else 1 for k, _ in panels)
    p = pv.Plotter(off_screen=off_screen, window_size=(w, h), shape=(1, n), border=False)
    p.set_background("#1c1e24")
    col = 0
    if scenes:
        bars = []
        for kind, v in scenes:
            if kind == "cells":
                _add_cells(p, v, scalars, bars, iso)
            elif kind == "leaves":
                _add_leaves(p, v, bars)
            elif kind == "ray":
                _add_ray(p, v, bars)
            elif kind == "iso_lines" and v.n_points:
                p.add_mesh(v, color="black", line_width=1, label="u, v, w iso-lines")
        _camera(p, camera, next((v for k, v in scenes if k == "ray"), None))
        if legend and p.renderer._labels:
            p.add_legend(bcolor="#1c1e24", border=False, loc="upper left", face="rectangle",
                         size=(0.3 * _FONT[0] ** 0.5, 0.04 * len(p.renderer._labels)))
        if title:
            _text(p, title)
        col = 1
    for kind, v in panels:
        for add in ((_add_texel_volume, _add_texel_surface) if kind == "texel" else (None,)):
            p.subplot(0, col)
            p.set_background("#1c1e24")
            if add is None:
                _add_aov(p, v, [])
                _text(p, _TITLES.get(str(v.field_data["aov"][0]), "aov"))
            else:
                add(p, v)
                _camera(p, None)
            col += 1
    return p


def plot(*views, screenshot=None, **kw):
    """Compose `views` (see :func:`plotter`) and return the picture as an (H, W, 3) uint8 array,
    off screen; with `screenshot`, also write it there as PNG."""
    path = None if screenshot is None else _png_path(screenshot)
    kw.setdefault("off_screen", True)
    p = plotter(*views, **kw)
    try:
        img = np.asarray(p.screenshot(None, return_img=True))[..., :3]
    finally:
        p.close()
    if path is not None:
        from ._io import atomic_write
        from .image import _png_bytes

        data = _png_bytes(np.ascontiguousarray(img, np.uint8))
        atomic_write(path, lambda tmp: Path(tmp).write_bytes(data), suffix=".png")
    return img


def show(*views, screenshot=None, **kw):
    """Open `views` in an interactive window, or write a screenshot off screen.

    With `screenshot` (a ``.png`` path) the picture is written there and nothing opens;
    without it an interactive window opens, which needs a display (:func:`has_display`):
    without one this raises before any work, naming the fix.

    Returns
    -------
    pathlib.Path or None
        The screenshot written, if any.
    """
    if screenshot is not None:
        path = _png_path(screenshot)
        plot(*views, screenshot=path, **kw)
        return path
    if not has_display():
        raise RuntimeError("no display to open a window on (DISPLAY and WAYLAND_DISPLAY are unset): pass "
                           "screenshot='OUT.png' to write the view to a file instead")
    p = plotter(*views, off_screen=False, **kw)
    p.show()
    return None


def _png_path(path):
    from ._io import check_writable

    path = check_writable(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"screenshot must be a .png file, got {path}")
    return path

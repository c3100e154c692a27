"""One ray through a scene, as the curved walk saw it: the pinhole ray of a pixel, the core's
record of its slice crossings carried back to scene space, the cells and octree leaves it
crossed.

Examples
--------
>>> import vtex
>>> from vtex.viz import rays
>>> O, D = rays.pixel_ray(vtex.Camera(eye=(5, 0, 0), target=(0, 0, 0)), (0, 0), (1, 1))
>>> O.tolist(), D.tolist()
([5.0, 0.0, 0.0], [-1.0, 0.0, 0.0])
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np

from .. import _core
from .._checks import as_int, as_size, as_vector
from .._pack import pack
from ..deform import Prism
from ..render import StuckRayWarning
from ..scene import Camera, Scene
from ..texel import Texel
from ._base import check_resolution, import_pyvista, tag
from .cellgrid import cell_grid, leaf_grid

__all__ = ["pixel_ray", "check_pixel", "ray", "RayView", "MAX_RECORD"]

MAX_RECORD = 1 << 16  # crossings of one ray kept by ray(): beyond, a walk is lost in the details


# -- rays -----------------------------------------------------------------------------------
def pixel_ray(camera: Camera, pixel, size) -> tuple[np.ndarray, np.ndarray]:
    """``(origin, unit direction)`` of the ray through the centre of pixel ``(x, y)``.

    The pixel is one of a ``size = (width, height)`` render: the renderer's pinhole model (row 0 at
    the top, `fov` the vertical field of view, square pixels).

    Parameters
    ----------
    camera : vtex.Camera
        The camera.
    pixel : (int, int)
        ``(x, y)``, inside the image.
    size : (int, int)
        ``(width, height)`` of the render, in pixels.

    Returns
    -------
    origin : numpy.ndarray, shape (3,)
        The eye.
    direction : numpy.ndarray, shape (3,)
        The unit direction.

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
    w, h = as_size(size)
    return camera.ray(check_pixel(pixel, (w, h)), (w, h))


def check_pixel(pixel, size) -> tuple[int, int]:
    """Pixel ``(x, y)`` of a ``size = (width, height)`` image, checked.

    Both must be integers inside the image (row 0 at the top); a ValueError names the range
    otherwise.

    Parameters
    ----------
    pixel : (int, int)
        ``(x, y)``.
    size : (int, int)
        ``(width, height)`` of the image.

    Returns
    -------
    tuple of (int, int)
        ``(x, y)`` as ints.

    Examples
    --------
    >>> from vtex import viz
    >>> viz.check_pixel((3, 1), (4, 2))
    (3, 1)
    >>> viz.check_pixel((4, 1), (4, 2))
    Traceback (most recent call last):
    ...
    ValueError: pixel (4, 1) lies outside the 4x2 image: x must be in [0, 3], y in [0, 1] (row 0 at the top)
    """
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
    """What :func:`ray` returns: the datasets of one traced ray, and its record.

    Parameters
    ----------
    path : pyvista.PolyData
        Polyline through ``T(U)`` of every crossing, in order.
    crossings : pyvista.PolyData
        The same points as vertices (point data as `path`).
    straight : pyvista.PolyData
        The line ``origin + t direction`` over the traced range (padded by a quarter).
    cells : pyvista.UnstructuredGrid
        The cells crossed (:func:`cells`; ``cell_id`` global).
    leaves : pyvista.UnstructuredGrid
        The octree leaves crossed, as deformed boxes.
    texel_path : pyvista.PolyData
        The crossings ``U`` in texel space, one polyline per cell visit.
    origin : numpy.ndarray, shape (3,)
        The ray's origin.
    direction : numpy.ndarray, shape (3,)
        Its unit direction.
    record : dict of str to numpy.ndarray
        The core's record as arrays: ``t``, ``U`` (K, 3), ``cell``, ``axis``, ``evals``, ...
    """

    path: object        #: PolyData polyline through ``T(U)`` of every crossing, in order
    crossings: object   #: PolyData: the same points as vertices (point data as `path`)
    straight: object    #: PolyData line ``origin + t direction`` over the traced range (padded by a quarter)
    cells: object       #: UnstructuredGrid of the cells crossed (:func:`cells`; ``cell_id`` global)
    leaves: object      #: UnstructuredGrid of the octree leaves crossed, as deformed boxes
    texel_path: object  #: PolyData: the crossings ``U`` in texel space, one polyline per cell visit
    origin: np.ndarray
    direction: np.ndarray
    record: dict        #: trace_ray's record as arrays: t, U (K, 3), cell, axis, evals, ...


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
        The scene whose shells the ray walks (meshes are not hit).
    pixel : (x, y), optional
        The ray of that pixel of a `size` render (:func:`pixel_ray`).
    size : (width, height)
        The image size `pixel` refers to.
    origin, direction : (3,) vectors, optional
        An explicit ray instead of a pixel's.
    resolution, samples : int
        As for :func:`vtex.viz.cells` (the crossed cells and the leaves are tessellated alike).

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
    resolution = check_resolution(resolution)
    samples = as_int(samples, "samples", 1, 64)
    if not scene.shells:
        raise ValueError("the scene has no shell: there is no curved walk to show")
    pv = import_pyvista()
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
    crossed = list(dict.fromkeys(rec["cell"].tolist()))
    where = {c: scene.cell(c) for c in crossed}  # global cell -> (shell, local cell)
    X = np.empty((K, 3))
    for c, (shell, local) in where.items():  # the crossings of a cell through its T, in one call
        at = np.flatnonzero(rec["cell"] == c)
        X[at] = shell.deformations[local].forward(rec["U"][at])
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
    T_of = [where[c][0].deformations[where[c][1]] for c in rec["cell"].tolist()]
    tex_of = [where[c][0].texels[where[c][0].texel_ids[where[c][1]]] for c in rec["cell"].tolist()]
    prism = np.array([isinstance(T, Prism) for T in T_of], bool)
    visit = _visits(rec, prism)
    cell_parts, leaf_parts, texel_lines = [], [], []
    for c, (shell, local) in where.items():
        g = cell_grid([shell.deformations[local]], shell.texel_ids[[local]], [c], resolution, samples)
        cell_parts.append(g)
    # A point inside each segment: its midpoint, or for a cell's first segment (its start is not
    # recorded) a step back from its end along J^-1 D.
    Um = rec["U"].copy()
    same = np.flatnonzero(visit[1:] == visit[:-1]) + 1
    Um[same] = 0.5 * (rec["U"][same - 1] + rec["U"][same])
    for k in np.setdiff1d(np.arange(K), same):
        # lstsq: J may be singular where cells fold
        Du = np.linalg.lstsq(T_of[k].jacobian(rec["U"][k])[0], D, rcond=None)[0]
        Um[k] = rec["U"][k] - 1e-7 * Du / max(np.abs(Du).max(), 1e-300)
    node, level, lo = np.empty(K, np.int64), np.empty(K, np.int64), np.empty((K, 3))
    for tex in {id(t): t for t in tex_of}.values():  # one descent per texel
        at = np.flatnonzero([t is tex for t in tex_of])
        node[at], level[at], lo[at] = _locate(tex, Um[at], prism[at])
    for k in range(K):
        leaf_parts.append((T_of[k], tex_of[k], int(rec["cell"][k]), node[k], level[k], lo[k], k))
    for v in np.unique(visit):
        at = np.flatnonzero(visit == v)
        line = _polyline(rec["U"][at])
        line.point_data["cell"] = rec["cell"][at]
        line.point_data["evals"] = rec["evals"][at]
        texel_lines.append(line)
    cells_grid = pv.merge(cell_parts) if cell_parts else pv.UnstructuredGrid()
    tag(cells_grid, "cells")
    leaves_grid = leaf_grid(leaf_parts, resolution) if leaf_parts else tag(pv.UnstructuredGrid(), "leaves")
    texel_path = pv.merge(texel_lines) if texel_lines else pv.PolyData()
    for ds, name in ((path, "ray_path"), (crossings, "ray_crossings"), (straight, "straight_ray"),
                     (texel_path, "texel_path")):
        tag(ds, name)
    return RayView(path, crossings, straight, cells_grid, leaves_grid, texel_path, O, D, rec)


def _locate(tex: Texel, U: np.ndarray, prism: np.ndarray):
    """(node, level, lo) of the octree leaves holding texel points U (n, 3), by the core's
    descent (cpp/octree.h; ties on a split plane go up). Prism points (flags `prism`) read the
    texel periodically in (u, v); their lo is then in the prism's own texel coordinates (the
    tile the point lies in)."""
    U = np.array(U, np.float64)
    tile = np.zeros_like(U)
    tile[prism, :2] = np.floor(U[prism, :2])
    node, level, lo = np.empty(len(U), np.int32), np.empty(len(U), np.int32), np.empty_like(U)
    _core.locate(np.ascontiguousarray(tex.child), 0, U - tile, tex.levels, node, level, lo)
    return node.astype(np.int64), level.astype(np.int64), lo + tile


def _polyline(X: np.ndarray):
    """One polyline cell through the points X (none for fewer than two points)."""
    pv = import_pyvista()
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


"""The deformed cells of a shell as pyvista datasets: each cell's ``T`` evaluated on a lattice
of its texel space, ``det J`` and the fold flag per cell, the ``u, v, w`` iso-lines, and texel
boxes (octree nodes) carried by a cell's ``T``.

Examples
--------
>>> import vtex
>>> from vtex.viz import cellgrid
>>> box = vtex.Shell([vtex.deform.Affine.box([0, 0, 0], [2, 1, 1])], vtex.Texel.from_grid([[[1.0]]]))
>>> grid = cellgrid.cells(box)
>>> grid.n_cells, float(grid["det_min"][0])
(1, 2.0)
"""

from __future__ import annotations

import numpy as np

from .. import _core
from .._checks import as_int
from .._progress import counter
from ..deform import Deformation, Prism, curved_faces, fold_lattice
from ..scene import Shell
from ._base import check_resolution, check_shell, import_pyvista, outer_faces, tag

__all__ = ["cells", "iso_lines", "cell_grid", "leaf_grid", "PIECES_BUDGET"]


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


def _det_range(deformations, samples: int, chunk: int = 256, bar=None) -> tuple[np.ndarray, np.ndarray]:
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
        if bar is not None:
            bar.update(len(group))
    return dmin, dmax


def cell_grid(deformations, texel_ids, cell_ids, resolution: int | None, samples: int, progress: bool = False):
    """The UnstructuredGrid of `deformations` (see :func:`cells`), `cell_ids` naming them.

    Parameters
    ----------
    deformations : sequence of Deformation
        The cells.
    texel_ids, cell_ids : sequences of int
        Per deformation: its texel, and the id its pieces carry as ``cell_id``.
    resolution : int or None
        Pieces per axis, as for :func:`cells`.
    samples : int
        Lattice of the fold check.
    progress : bool
        Show a bar over the cells (twice: their det J range, then their pieces).

    Returns
    -------
    pyvista.UnstructuredGrid
        The pieces, with the cell and point data :func:`cells` describes.

    Examples
    --------
    >>> from vtex import deform
    >>> from vtex.viz.cellgrid import cell_grid
    >>> grid = cell_grid([deform.Affine(), deform.Twist(1.0)], [0, 0], [5, 9], None, 8)
    >>> grid.n_cells, sorted(set(grid["cell_id"].tolist()))  # one hexahedron, then 4^3 pieces
    (65, [5, 9])
    """
    pv = import_pyvista()
    from vtk import VTK_HEXAHEDRON, VTK_WEDGE

    bar = counter(2 * len(deformations), "cells", "cell", progress)
    try:
        bar.set_postfix_str("det J")
        dmin, dmax = _det_range(deformations, samples, bar=bar)
        bar.set_postfix_str("pieces")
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
                bar.update(1)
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
        return tag(grid, "cells")
    finally:
        bar.close()


PIECES_BUDGET = 100_000  # pieces of curved cells by default: a 10,000-cell view stays interactive


def _default_pieces(curved: int) -> int:
    """Pieces per axis of a curved cell by default: 4, fewer when `curved` cells of 4^3 pieces
    would pass PIECES_BUDGET (2 for 10,000 cells), at least 2 so that curvature shows."""
    n = 4
    while n > 2 and curved * n ** 3 > PIECES_BUDGET:
        n -= 1
    return n


# -- cells ----------------------------------------------------------------------------------
def cells(shell: Shell, resolution: int | None = None, samples: int = 8, which=None, progress: bool = False):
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
        The shell whose cells are drawn.
    resolution : int, optional
        ``n`` for every cell (1 to 32); by default 1 for straight kinds, 2 to 4 for curved ones.
    samples : int
        Lattice of the fold check: ``det J`` is sampled on the ``(samples + 1)^3`` lattice of
        :meth:`vtex.deform.Deformation.min_det` (prisms: its barycentric lattice), as
        ``Shell(check=True, samples=8)`` does.
    which : sequence of int, optional
        Only these cells (indices into ``shell.deformations``).
    progress : bool
        Show a bar over the cells (seconds for tens of thousands of curved cells).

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
    check_shell(shell)
    resolution = check_resolution(resolution)
    samples = as_int(samples, "samples", 1, 64)
    ids = np.arange(len(shell.deformations)) if which is None else np.unique(np.asarray(which))
    if ids.ndim != 1 or not np.issubdtype(ids.dtype, np.integer) or len(ids) == 0:
        raise ValueError(f"which must be a non-empty sequence of cell indices, got {which!r}")
    if ids.min() < 0 or ids.max() >= len(shell.deformations):
        raise ValueError(f"which must index cells 0..{len(shell.deformations) - 1} of the shell, got "
                         f"[{ids.min()}, {ids.max()}]")
    return cell_grid([shell.deformations[i] for i in ids], shell.texel_ids[ids], ids, resolution, samples, progress)


def iso_lines(grid, count: int = 4):
    """The iso-lines ``u, v, w = k / count`` on the faces of :func:`cells` (or :func:`vtex.viz.leaves`).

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
    pv = import_pyvista()
    count = as_int(count, "count", 1, 1000)
    for name in "uvw":
        if name not in grid.point_data:
            raise ValueError(f"grid must carry point data u, v, w (from vtex.viz.cells or leaves), lacks {name!r}")
    surface = outer_faces(grid)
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
    return tag(out, "iso_lines")


# -- texel boxes carried by a cell ----------------------------------------------------------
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


def leaf_grid(parts, resolution):
    """An UnstructuredGrid of deformed octree boxes.

    Curved kinds cut each box into pieces, `resolution` (default 4) per unit of texel length.

    Parameters
    ----------
    parts : iterable of tuple
        ``(T, texel, cell, nodes, levels, lo, segment)``: a cell's deformation and texel, its id,
        the nodes (int array) with their levels and lower corners ``lo`` (M, 3) in texel space,
        and the ray segment of each (a scalar or one per node); scalars or arrays.
    resolution : int or None
        Pieces per unit of texel length for curved cells (None: 4).

    Returns
    -------
    pyvista.UnstructuredGrid
        Hexahedra with point data ``u``, ``v``, ``w`` and cell data ``cell``, ``node``,
        ``level``, ``density`` and ``segment``.

    Examples
    --------
    >>> import numpy as np, vtex
    >>> from vtex.viz.cellgrid import leaf_grid
    >>> tex = vtex.Texel.from_grid([[[1.0]]])
    >>> part = (vtex.deform.Affine(), tex, 0, np.array([0]), np.array([0]), np.zeros((1, 3)), np.array([-1]))
    >>> grid = leaf_grid([part], None)
    >>> grid.n_cells, grid["density"].tolist()
    (1, [1.0])
    """
    pv = import_pyvista()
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
    return tag(grid, "leaves")


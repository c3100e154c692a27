"""Texels in the debugger: the octree nodes of one texel instance carried into scene space
through its cell's ``T`` (as deformed boxes with their density), and a texel on its own as a
volume and an iso-surface.

Examples
--------
>>> import vtex
>>> from vtex.viz import texels
>>> shell = vtex.Shell([vtex.deform.Affine.box([0, 0, 0], [1, 1, 1])], vtex.Texel.from_grid([[[1.0]]]))
>>> texels.leaves(shell, 0).n_cells  # one voxel: the root is the only leaf
1
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .._checks import as_int, as_number
from ..deform import Prism
from ..explicit import iso_surface
from ..scene import Shell
from ..texel import Texel
from ._base import check_resolution, check_shell, import_pyvista, tag
from .cellgrid import leaf_grid

__all__ = ["leaves", "texel", "TexelView"]


_OFFSETS = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], np.int64)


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
    """The octree of one texel instance carried into scene space, as deformed boxes.

    Parameters
    ----------
    shell : Shell
        The shell holding the cell.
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
    check_shell(shell)
    cell = as_int(cell, "cell", 0, len(shell.deformations) - 1)
    T = shell.deformations[cell]
    tex = shell.texels[shell.texel_ids[cell]]
    level = tex.levels if level is None else as_int(level, "level", 0, tex.levels)
    if not isinstance(empty, (bool, np.bool_)):
        raise TypeError(f"empty must be True or False, got {empty!r}")
    resolution = check_resolution(resolution)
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
    grid = leaf_grid([(T, tex, cell, nodes, lv, lo, np.full(len(nodes), -1))], resolution)
    del grid.cell_data["segment"]
    return grid


# -- texels and AOVs ------------------------------------------------------------------------
class TexelView(NamedTuple):
    """What :func:`texel` returns.

    Parameters
    ----------
    volume : pyvista.ImageData
        The level over the unit cube, cell data ``density``, ``normal``, ``albedo``, ``sggx`` (one
        voxel a cell).
    surface : pyvista.PolyData
        The iso-surface ``density = iso`` in texel space.
    iso : float, default 0.5
        The density of that surface.
    """

    volume: object   #: ImageData over the unit cube, cell data density, normal, albedo, sggx (one voxel a cell)
    surface: object  #: PolyData: the iso-surface ``density = iso`` in texel space
    iso: float = 0.5  #: the density of that surface


def texel(tex: Texel, level: int | None = None, iso: float | None = None) -> TexelView:
    """A texel as a volume and as the iso-surface ``density = iso``.

    The volume is its dense level (:meth:`vtex.Texel.to_pyvista`); the surface is marching cubes on
    voxel centres, closed at the cube's faces, as :meth:`vtex.Shell.extract_mesh` uses. By default
    `iso` is half the level's largest density, so that thin fibres, whose voxels never reach 1/2,
    still show.

    Parameters
    ----------
    tex : vtex.Texel
        The texel.
    level : int, optional
        The level, 0 to ``tex.levels``; the finest by default.
    iso : float, optional
        The surface's density, positive; half the level's largest by default.

    Returns
    -------
    TexelView
        ``(volume, surface, iso)``.

    Examples
    --------
    >>> import vtex
    >>> from vtex import viz
    >>> t = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.3), 16)
    >>> view = viz.texel(t)
    >>> view.volume.n_cells, view.surface.n_points > 0, view.iso
    (4096, True, 0.5)
    """
    if not isinstance(tex, Texel):
        raise TypeError(f"tex must be a vtex.Texel, got {type(tex).__name__}")
    level = tex.levels if level is None else as_int(level, "level", 0, tex.levels)
    if iso is None:
        peak = float(tex.level(level)["density"].max())
        if peak <= 0:
            raise ValueError("the texel is empty at this level: there is no surface to show")
        iso = peak / 2
    iso = as_number(iso, "iso", low=0, low_open=True)
    pv = import_pyvista()
    volume = tex.to_pyvista(level)
    P, F = iso_surface(tex, iso, level)
    surface = pv.PolyData(P, np.column_stack([np.full(len(F), 3), F]).ravel()) if len(F) else pv.PolyData()
    return TexelView(tag(volume, "texel_volume"), tag(surface, "texel_surface"), iso)


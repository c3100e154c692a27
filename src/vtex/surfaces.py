"""Base surfaces that shells are laid on: grids of quads with a normal per vertex.

Two kinds: quad grids (trilinear and tricubic shells) and triangle meshes (prism shells).

A :class:`QuadGrid` holds ``(nu + 1) x (nv + 1)`` points ``X[i, j]``; quad ``(i, j)`` spans
``X[i:i+2, j:j+2]`` and becomes one cell of a shell, with ``u`` along ``i``, ``v`` along ``j``
and ``w`` along the normal. Normals are oriented so that ``(dX/du, dX/dv, N)`` is right-handed
(cells with positive ``det J``). A grid may wrap around in ``u`` or ``v`` (cylinders, tori):
its last row then repeats its first, and the cells on either side of the seam are neighbours.

Parametric grids keep their formula, so that :meth:`QuadGrid.refined` evaluates it again
rather than interpolating.

A :class:`TriMesh` is any triangle mesh (a `trimesh.Trimesh`, a `pyvista.PolyData`, or
vertices and faces): welded by position, with libigl's angle-weighted vertex normals, and
texel coordinates per face corner from the mesh's UVs or, without them, from a box
projection (see :class:`TriMesh`).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ._checks import MIN_EXTENT, as_array, as_counts, as_int, as_number, as_real, as_vector, check_coordinates
from ._limits import check_memory

__all__ = ["QuadGrid", "TriMesh", "plane", "heightfield", "sphere", "cylinder", "torus", "grid_faces",
           "visible_directions", "check_grid_memory", "mesh_arrays", "GRID_POINT_BYTES"]


def _grid_normals(X: np.ndarray, wrap_u: bool, wrap_v: bool) -> np.ndarray:
    """Unit normals ``dX/du x dX/dv`` by central differences (one-sided at open borders)."""
    def diff(axis, wrap):
        if wrap:  # the last row repeats the first: differences across the seam
            core = np.take(X, range(X.shape[axis] - 1), axis=axis)
            d = (np.roll(core, -1, axis) - np.roll(core, 1, axis)) / 2
            return np.concatenate([d, np.take(d, [0], axis=axis)], axis=axis)
        return np.gradient(X, axis=axis)
    N = np.cross(diff(0, wrap_u), diff(1, wrap_v))
    length = np.linalg.norm(N, axis=-1, keepdims=True)
    if np.any(length <= 1e-300):
        raise ValueError("the grid has degenerate points (zero normal): check for collapsed rows or columns")
    return N / length


class QuadGrid:
    """A base surface as a grid of quads.

    Parameters
    ----------
    points : (nu + 1, nv + 1, 3) array
        The grid's vertices.
    normals : (nu + 1, nv + 1, 3) array, optional
        Unit normals; by default ``dX/du x dX/dv`` by central differences.
    wrap_u, wrap_v : bool
        The grid closes on itself along ``u`` (``points[-1] == points[0]``) or ``v``.
    fn : callable, optional
        ``fn(s, t) -> (points, normals)`` for parameters in ``[0, 1]``: the exact surface,
        used by :meth:`refined`.

    Examples
    --------
    >>> import vtex
    >>> g = vtex.surfaces.plane(size=2, cells=4)
    >>> g.cells, g.points.shape, g.normals[0, 0].tolist()
    ((4, 4), (5, 5, 3), [0.0, 0.0, 1.0])
    """

    def __init__(self, points, normals=None, wrap_u: bool = False, wrap_v: bool = False,
                 fn: Callable | None = None):
        X = as_real(points, "points")
        if X.ndim != 3 or X.shape[2] != 3 or X.shape[0] < 2 or X.shape[1] < 2:
            raise ValueError(f"points must have shape (nu + 1, nv + 1, 3) with nu, nv >= 1, got {X.shape}")
        X = as_array(X, "points", X.shape)
        check_coordinates(X, "points")
        self.wrap_u, self.wrap_v = bool(wrap_u), bool(wrap_v)
        for wrap, axis, name in ((self.wrap_u, 0, "u"), (self.wrap_v, 1, "v")):
            if wrap:
                first, last = np.take(X, 0, axis=axis), np.take(X, -1, axis=axis)
                if not np.allclose(first, last, atol=1e-9 * (1 + np.abs(X).max())):
                    raise ValueError(f"wrap_{name}=True needs the last row along {name} to repeat the first")
        if normals is None:
            N = _grid_normals(X, self.wrap_u, self.wrap_v)
        else:
            N = as_array(normals, "normals", X.shape)
            length = np.linalg.norm(N, axis=-1, keepdims=True)
            if np.any(length < 1e-12):
                raise ValueError("normals must be non-zero")
            N = N / length
        self.points, self.normals, self.fn = X, N, fn

    @property
    def cells(self) -> tuple[int, int]:
        """``(nu, nv)``: quads along ``u`` and ``v``."""
        return self.points.shape[0] - 1, self.points.shape[1] - 1

    def refined(self, a: int, b: int) -> "QuadGrid":
        """Each quad cut into ``a x b``.

        Parametric grids evaluate their formula again; other grids interpolate points and normals
        bilinearly.

        Parameters
        ----------
        a : int
            Quads per quad along ``u``, 1 to 1024.
        b : int
            Quads per quad along ``v``, 1 to 1024.

        Returns
        -------
        QuadGrid
            The finer grid (``self`` when ``a == b == 1``).
        """
        a, b = as_int(a, "tiling[0]", 1, 1 << 10), as_int(b, "tiling[1]", 1, 1 << 10)
        if a == b == 1:
            return self
        nu, nv = self.cells
        check_grid_memory(nu * a, nv * b, f"tiling ({a}, {b}) of a {nu} x {nv} grid")
        s, t = np.linspace(0, 1, nu * a + 1), np.linspace(0, 1, nv * b + 1)
        if self.fn is not None:
            X, N = self.fn(*np.meshgrid(s, t, indexing="ij"))
        else:
            X, N = (_bilinear_resample(F, nu * a + 1, nv * b + 1) for F in (self.points, self.normals))
        return QuadGrid(X, N, self.wrap_u, self.wrap_v, self.fn)

    def triangles(self) -> tuple[np.ndarray, np.ndarray]:
        """``(vertices, faces)``: the grid as a triangle mesh (two triangles per quad).

        Returns
        -------
        vertices : numpy.ndarray, shape ((nu + 1) (nv + 1), 3)
            The grid's points, row by row.
        faces : numpy.ndarray of int, shape (2 nu nv, 3)
            :func:`grid_faces` of the grid.
        """
        return self.points.reshape(-1, 3), grid_faces(*self.cells)

    def __repr__(self) -> str:
        wrap = "".join(w for w, on in (("u", self.wrap_u), ("v", self.wrap_v)) if on) or "none"
        return f"vtex.surfaces.QuadGrid(cells={self.cells}, wrap={wrap})"


GRID_POINT_BYTES = 104  # a grid's points and normals, with the temporaries of making them (measured)


def check_grid_memory(nu: int, nv: int, what: str) -> None:
    """Refuse an (nu + 1) x (nv + 1) grid that will not fit in memory, before making it.

    Parameters
    ----------
    nu : int
        Quads along ``u``.
    nv : int
        Quads along ``v``.
    what : str
        What the error says is being made.

    Raises
    ------
    ValueError
        When the grid would need more memory than is available.
    """
    check_memory((nu + 1) * (nv + 1) * GRID_POINT_BYTES, f"a {nu} x {nv} grid ({what})", "use fewer cells")


def grid_faces(nu: int, nv: int) -> np.ndarray:
    """Two triangles per quad of an ``(nu + 1) x (nv + 1)`` grid of points numbered row by row.

    They are wound like the grid (normal along ``dX/du x dX/dv``).

    Parameters
    ----------
    nu : int
        Quads along ``u``.
    nv : int
        Quads along ``v``.

    Returns
    -------
    numpy.ndarray of int, shape (2 nu nv, 3)
        Vertex indices, the ``(a, b, c)`` triangles of every quad then the ``(a, c, d)`` ones.
    """
    idx = np.arange((nu + 1) * (nv + 1)).reshape(nu + 1, nv + 1)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    return np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])


def _bilinear_resample(F: np.ndarray, m: int, n: int) -> np.ndarray:
    from scipy.interpolate import RegularGridInterpolator

    f = RegularGridInterpolator((np.linspace(0, 1, F.shape[0]), np.linspace(0, 1, F.shape[1])), F)
    s, t = np.meshgrid(np.linspace(0, 1, m), np.linspace(0, 1, n), indexing="ij")
    return f(np.stack([s, t], -1))


def _parametric(fn, cells, wrap_u=False, wrap_v=False) -> QuadGrid:
    nu, nv = as_counts(cells)
    check_grid_memory(nu, nv, f"cells ({nu}, {nv})")
    s, t = np.meshgrid(np.linspace(0, 1, nu + 1), np.linspace(0, 1, nv + 1), indexing="ij")
    X, N = fn(s, t)
    return QuadGrid(X, N, wrap_u, wrap_v, fn)


def plane(size=1.0, cells=8, center=(0.0, 0.0, 0.0)) -> QuadGrid:
    """A horizontal square (or ``(sx, sy)`` rectangle) about `center`, normal ``+z``.

    Parameters
    ----------
    size : float or (float, float), default 1.0
        Side, or ``(sx, sy)``, positive.
    cells : int or (int, int), default 8
        Quads along ``u`` and ``v`` (one number: both).
    center : (3,) point, default (0, 0, 0)
        The surface's centre.

    Returns
    -------
    QuadGrid
        The grid, ``u`` along x and ``v`` along y.

    Examples
    --------
    >>> import vtex
    >>> vtex.surfaces.plane(size=(2, 1), cells=(4, 2)).points[-1, -1].tolist()
    [1.0, 0.5, 0.0]
    """
    sx, sy = np.broadcast_to(as_real(size, "size"), (2,))
    as_number(sx, "size", low=0, low_open=True), as_number(sy, "size", low=0, low_open=True)
    c = as_vector(center, "center")

    def fn(s, t):
        X = np.stack([c[0] + (s - 0.5) * sx, c[1] + (t - 0.5) * sy, np.full_like(s, c[2])], -1)
        return X, np.broadcast_to([0.0, 0.0, 1.0], X.shape).copy()
    return _parametric(fn, cells)


def heightfield(heights, size=1.0, center=(0.0, 0.0, 0.0)) -> QuadGrid:
    """A terrain ``z = center_z + h(x, y)`` over a ``size`` square about `center`.

    Parameters
    ----------
    heights : (nu + 1, nv + 1) array, or callable ``h(x, y)``
        Heights at the grid points; a callable is sampled on a 64 x 64 grid of quads and
        evaluated again by :meth:`QuadGrid.refined`.
    size : float or (float, float), default 1.0
        Side of the square, or ``(sx, sy)``, positive.
    center : (3,) point, default (0, 0, 0)
        The surface's centre.

    Returns
    -------
    QuadGrid
        The terrain, ``u`` along x and ``v`` along y, normals by central differences.

    Examples
    --------
    >>> import numpy as np, vtex
    >>> g = vtex.surfaces.heightfield(lambda x, y: 0.1 * np.sin(3 * x), size=2)
    >>> g.cells
    (64, 64)
    """
    sx, sy = np.broadcast_to(as_real(size, "size"), (2,))
    as_number(sx, "size", low=0, low_open=True), as_number(sy, "size", low=0, low_open=True)
    c = as_vector(center, "center")
    if callable(heights):
        h = heights

        def fn(s, t):
            x, y = c[0] + (s - 0.5) * sx, c[1] + (t - 0.5) * sy
            z = as_real(h(x, y), "heights(x, y)") * np.ones_like(x)
            if not np.all(np.isfinite(z)):
                raise ValueError("heights returned non-finite values")
            X = np.stack([x, y, c[2] + z], -1)
            return X, _grid_normals(X, False, False)
        return _parametric(fn, 64)
    H = as_real(heights, "heights")
    if H.ndim != 2 or H.shape[0] < 2 or H.shape[1] < 2:
        raise ValueError(f"heights must be an (nu + 1, nv + 1) array with nu, nv >= 1, got shape {H.shape}")
    H = as_array(H, "heights", H.shape)
    s, t = np.meshgrid(np.linspace(0, 1, H.shape[0]), np.linspace(0, 1, H.shape[1]), indexing="ij")
    return QuadGrid(np.stack([c[0] + (s - 0.5) * sx, c[1] + (t - 0.5) * sy, c[2] + H], -1))


def sphere(radius: float = 1.0, cells=(32, 16), center=(0.0, 0.0, 0.0), cap: float = 10.0) -> QuadGrid:
    """A sphere in longitude (``u``, wrapping) and latitude (``v``), without its polar caps.

    The caps above ``90 - cap`` degrees are left out, where quads would collapse into triangles
    (and cells fold).

    Parameters
    ----------
    radius : float, default 1.0
        Positive.
    cells : int or (int, int), default (32, 16)
        Quads along ``u`` and ``v`` (one number: both).
    center : (3,) point, default (0, 0, 0)
        The surface's centre.
    cap : float, default 10.0
        Angular radius of each polar cap left out, in degrees, in (0, 90).

    Returns
    -------
    QuadGrid
        The grid, wrapping in ``u``, normals pointing out.

    Examples
    --------
    >>> import vtex
    >>> g = vtex.surfaces.sphere(2.0, cells=(8, 4))
    >>> g.wrap_u, round(float(abs(g.points).max()), 6)
    (True, 2.0)
    """
    r = as_number(radius, "radius", low=0, low_open=True)
    cap = as_number(cap, "cap", low=0, low_open=True)
    if cap >= 90:
        raise ValueError(f"cap must be below 90 degrees, got {cap}")
    c = as_vector(center, "center")
    top = np.radians(90 - cap)

    def fn(s, t):
        phi, theta = 2 * np.pi * s, (2 * t - 1) * top
        N = np.stack([np.cos(theta) * np.cos(phi), np.cos(theta) * np.sin(phi), np.sin(theta)], -1)
        return c + r * N, N
    return _parametric(fn, cells, wrap_u=True)


def cylinder(radius: float = 1.0, height: float = 1.0, cells=(32, 8), center=(0.0, 0.0, 0.0)) -> QuadGrid:
    """The side of a cylinder about ``z`` (``u`` around, wrapping; ``v`` up).

    It runs from ``center_z - height / 2`` to ``center_z + height / 2``.

    Parameters
    ----------
    radius : float, default 1.0
        Positive.
    height : float, default 1.0
        Positive.
    cells : int or (int, int), default (32, 8)
        Quads along ``u`` and ``v`` (one number: both).
    center : (3,) point, default (0, 0, 0)
        The surface's centre.

    Returns
    -------
    QuadGrid
        The grid, wrapping in ``u``, normals pointing out.
    """
    r = as_number(radius, "radius", low=0, low_open=True)
    h = as_number(height, "height", low=0, low_open=True)
    c = as_vector(center, "center")

    def fn(s, t):
        phi = 2 * np.pi * s
        N = np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], -1)
        return c + r * N + np.stack([0 * s, 0 * s, (t - 0.5) * h], -1), N
    return _parametric(fn, cells, wrap_u=True)


def torus(major: float = 1.0, minor: float = 0.35, cells=(48, 16), center=(0.0, 0.0, 0.0)) -> QuadGrid:
    """A torus about ``z``: ``u`` around the ring, ``v`` around the tube (both wrap).

    Parameters
    ----------
    major : float, default 1.0
        Distance from the axis to the tube's centre line, positive.
    minor : float, default 0.35
        The tube's radius, positive and below `major`.
    cells : int or (int, int), default (48, 16)
        Quads along ``u`` and ``v`` (one number: both).
    center : (3,) point, default (0, 0, 0)
        The surface's centre.

    Returns
    -------
    QuadGrid
        The grid, wrapping in ``u`` and ``v``, normals pointing out.

    Examples
    --------
    >>> import vtex
    >>> vtex.surfaces.torus(1.0, 0.25, cells=(16, 8)).cells
    (16, 8)
    """
    R = as_number(major, "major", low=0, low_open=True)
    r = as_number(minor, "minor", low=0, low_open=True)
    if r >= R:
        raise ValueError(f"minor ({r}) must be below major ({R}): a self-intersecting torus has no outside")
    c = as_vector(center, "center")

    def fn(s, t):
        phi, theta = 2 * np.pi * s, 2 * np.pi * t
        N = np.stack([np.cos(theta) * np.cos(phi), np.cos(theta) * np.sin(phi), np.sin(theta)], -1)
        ring = np.stack([R * np.cos(phi), R * np.sin(phi), np.zeros_like(phi)], -1)
        return c + ring + r * N, N
    return _parametric(fn, cells, wrap_u=True, wrap_v=True)


class TriMesh:
    """A triangle mesh as a base surface: one prism cell per triangle.

    Parameters
    ----------
    mesh : trimesh.Trimesh, pyvista.PolyData, or (vertices, faces)
        The surface. Vertices that share a position are welded (UV seams split vertices in
        most files), so that normals, offsets and cell adjacency run across seams.
    uv : (V, 2) array, False or None
        Texel coordinates per vertex of `mesh`. ``None`` takes the mesh's own (trimesh's
        ``visual.uv``, pyvista's active texture coordinates) when it has them; ``False``
        ignores them.

    Notes
    -----
    Without UVs (or for triangles whose UVs are flat), each triangle is projected onto the
    coordinate plane most facing it (a box projection), in units of the bounding box's
    diagonal: texel space is continuous within each of the six projection charts and breaks
    at their borders. Triangles whose UVs are mirrored (mirrored islands of symmetric
    models) get ``u -> -u``: their texel shows mirrored.

    Examples
    --------
    >>> import trimesh, vtex
    >>> m = vtex.surfaces.TriMesh(trimesh.creation.icosphere(1))
    >>> m.faces.shape, m.uvs.shape, m.uv_source
    ((80, 3), (80, 3, 2), 'box projection')
    """

    def __init__(self, mesh, uv=None):
        V, F, own_uv = mesh_arrays(mesh)
        if len(F) == 0:
            raise ValueError("the mesh has no faces: a prism shell needs triangles (check that the file loaded "
                             "as a mesh, not a point cloud)")
        if F.min() < 0 or F.max() >= len(V):
            raise ValueError(f"faces index vertices 0..{len(V) - 1}, got [{F.min()}, {F.max()}]")
        # Only the vertices the faces use, welded by position (UV seams split vertices).
        used = np.unique(F)
        if not np.all(np.isfinite(V[used])):
            bad = used[~np.isfinite(V[used]).all(1)]
            raise ValueError(f"the mesh has {len(bad)} non-finite vertices (first: {bad[:5].tolist()}): "
                             "remove or repair them before mapping")
        check_coordinates(V[used], "the mesh's vertices")
        extent = float(np.ptp(V[used], axis=0).max())
        if extent < MIN_EXTENT:
            raise ValueError(f"the mesh spans {extent:.3g}: below {MIN_EXTENT:g}, areas and normals underflow; "
                             "scale the mesh up")
        welded, inverse = np.unique(V[used], axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        Fw = inverse[np.searchsorted(used, F)]
        e1, e2 = welded[Fw[:, 1]] - welded[Fw[:, 0]], welded[Fw[:, 2]] - welded[Fw[:, 0]]
        area2 = np.linalg.norm(np.cross(e1, e2), axis=1)
        degenerate = np.flatnonzero(area2 <= 1e-12 * extent ** 2)
        if len(degenerate):
            raise ValueError(f"the mesh has {len(degenerate)} degenerate (zero-area) triangles (first: "
                             f"{degenerate[:5].tolist()}): drop them first, e.g. with trimesh "
                             "mesh.update_faces(mesh.nondegenerate_faces())")
        import igl

        self.vertices, self.faces = welded, np.ascontiguousarray(Fw, np.int64)
        N = igl.per_vertex_normals(self.vertices, self.faces,
                                   igl.PerVertexNormalsWeightingType.PER_VERTEX_NORMALS_WEIGHTING_TYPE_ANGLE)
        self.face_normals = np.cross(e1, e2) / area2[:, None]
        self.normals = visible_directions(N, self.face_normals, self.faces)
        self._n_source = len(V)
        self.source_index = np.full(len(welded), -1, np.int64)  # one vertex of `mesh` per welded vertex
        self.source_index[inverse[::-1]] = used[::-1]
        note = ""
        if uv is None:
            uv = own_uv
            if isinstance(uv, str):  # UVs the mesh has but that do not fit it
                uv, note = None, f" ({own_uv})"
        elif uv is not False:
            uv = as_array(uv, "uv", (len(V), 2))
        self.uvs, self.uv_source = _corner_uvs(welded, Fw, None if uv is False or uv is None else uv[F])
        self.uv_source += note

    @property
    def cells(self) -> int:
        """The number of triangles (prism cells)."""
        return len(self.faces)

    def at_vertices(self, value, name: str, width: int | None = None) -> np.ndarray:
        """`value` per welded vertex, from one value, one per vertex of the mesh given, or a function.

        Parameters
        ----------
        value : float, array_like or callable
            One value (or `width` values) for all vertices; one per vertex of the mesh given (before
            welding); or a function of the ``(V, 3)`` welded vertices.
        name : str
            What error messages call it.
        width : int, optional
            Components per vertex (3 for a vector); None for one number.

        Returns
        -------
        numpy.ndarray, shape (V,) or (V, width)
            The values at ``self.vertices``.
        """
        n, tail = len(self.vertices), (() if width is None else (width,))
        if callable(value):
            a = as_real(value(self.vertices), name)
            return as_array(np.broadcast_to(a, (n,) + tail) if a.shape in (tail, (n,) + tail) else a, name,
                            (n,) + tail)
        a = as_real(value, name)
        if a.shape == tail:
            return as_array(np.broadcast_to(a, (n,) + tail), name, (n,) + tail)
        return as_array(a, name, (self._n_source,) + tail)[self.source_index]

    def triangles(self) -> tuple[np.ndarray, np.ndarray]:
        """``(vertices, faces)``.

        Returns
        -------
        vertices : numpy.ndarray, shape (V, 3)
            The welded vertices.
        faces : numpy.ndarray of int64, shape (T, 3)
            The triangles.
        """
        return self.vertices, self.faces

    def __repr__(self) -> str:
        return f"vtex.surfaces.TriMesh({self.cells} triangles, uvs from {self.uv_source})"


def visible_directions(N: np.ndarray, face_normals: np.ndarray, F: np.ndarray, margin: float = 0.2,
                        rounds: int = 30) -> np.ndarray:
    """Vertex directions that every adjacent triangle sees from its front: ``n_f . d >= margin``.

    A prism folds at its base where a corner's offset points into the triangle's back (sharp
    creases, thin parts: angle-weighted normals of a crease can lean past 90 degrees from one
    of its faces). Each round pushes such directions towards the faces they fail, as in the
    offset-direction fixes of shell mapping; where no direction sees every face (a spike
    sharper than a hemisphere) the fold check reports the triangles.

    Parameters
    ----------
    N : numpy.ndarray, shape (V, 3)
        Unit directions per vertex (angle-weighted normals, say).
    face_normals : numpy.ndarray, shape (T, 3)
        Unit normal of each triangle.
    F : numpy.ndarray of int, shape (T, 3)
        The triangles.
    margin : float, default 0.2
        The smallest ``n_f . d`` accepted.
    rounds : int, default 30
        Rounds of pushing at most.

    Returns
    -------
    numpy.ndarray, shape (V, 3)
        Unit directions.
    """
    d = N.copy()
    corners = F.reshape(-1)
    fn = np.repeat(face_normals, 3, axis=0)
    for _ in range(rounds):
        dots = np.einsum("ij,ij->i", fn, d[corners])
        bad = dots < margin
        if not bad.any():
            break
        push = np.zeros_like(d)
        np.add.at(push, corners[bad], (margin - dots[bad])[:, None] * fn[bad])
        d += push
        d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d


def mesh_arrays(mesh):
    """Vertices, faces and per-vertex UVs of a trimesh, a pyvista mesh or a pair.

    Parameters
    ----------
    mesh : trimesh.Trimesh or pyvista.DataSet or (vertices, faces)
        The mesh; a pyvista dataset's surface is triangulated.

    Returns
    -------
    vertices : numpy.ndarray, shape (V, 3)
        float64.
    faces : numpy.ndarray of int64, shape (T, 3)
        The triangles.
    uv : numpy.ndarray, shape (V, 2), str or None
        The mesh's UVs; None without; a str saying why UVs that do not match the vertices were
        ignored.

    Examples
    --------
    >>> from vtex.surfaces import mesh_arrays
    >>> V, F, uv = mesh_arrays(([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]))
    >>> V.shape, F.tolist(), uv
    ((3, 3), [[0, 1, 2]], None)
    """
    if isinstance(mesh, (tuple, list)) and len(mesh) == 2:
        V, F = mesh
        F = np.asarray(F)
        if F.size and (F.ndim != 2 or F.shape[1] != 3 or not np.issubdtype(F.dtype, np.integer)):
            raise ValueError(f"faces must be an integer array of shape (N, 3) (triangles), got {F.dtype} of shape "
                             f"{F.shape}; triangulate quads first")
        return as_array(as_real(V, "vertices"), "vertices", (-1, 3)) if np.size(V) else np.zeros((0, 3)), \
            F.astype(np.int64).reshape(-1, 3), None
    try:
        import trimesh
    except ImportError:  # pragma: no cover - a declared dependency
        trimesh = None
    if trimesh is not None and isinstance(mesh, trimesh.Trimesh):
        uv = getattr(mesh.visual, "uv", None)
        if uv is not None and len(uv) != len(mesh.vertices):  # say so in uv_source, not silently
            uv = f"its {len(uv)} UVs do not match its {len(mesh.vertices)} vertices: ignored"
        elif uv is not None:
            uv = np.asarray(uv, np.float64)
        return np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64).reshape(-1, 3), uv
    try:
        import pyvista as pv
    except ImportError:
        pv = None
    if pv is not None and isinstance(mesh, pv.DataSet):
        surf = mesh.extract_surface() if not isinstance(mesh, pv.PolyData) else mesh
        surf = surf.triangulate()
        uv = surf.active_texture_coordinates
        F = surf.regular_faces if surf.n_cells else np.zeros((0, 3), np.int64)
        return np.asarray(surf.points, np.float64), np.asarray(F, np.int64).reshape(-1, 3), \
            None if uv is None else np.asarray(uv, np.float64)
    raise TypeError("the surface must be a vtex.surfaces.QuadGrid or a triangle mesh (vtex.surfaces.TriMesh, "
                    f"trimesh.Trimesh, a pyvista mesh, or (vertices, faces)), got {type(mesh).__name__}")


def _corner_uvs(V: np.ndarray, F: np.ndarray, uv: np.ndarray | None) -> tuple[np.ndarray, str]:
    """(F, 3, 2) texel coordinates per face corner, counter-clockwise: the mesh's UVs where
    they span the triangle (mirrored ones flipped in u), a box projection elsewhere."""
    def signed_area(t):
        e1, e2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
        return e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]

    P = V[F]
    n = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    axis = np.argmax(np.abs(n), axis=1)
    sign = np.sign(n[np.arange(len(F)), axis])
    # Project onto the plane most facing the triangle, with axes (a1, a2) such that
    # e_a1 x e_a2 = sign * e_axis: the projected triangle is counter-clockwise.
    a1, a2 = (axis + 1) % 3, (axis + 2) % 3
    a1, a2 = np.where(sign > 0, a1, a2), np.where(sign > 0, a2, a1)
    diag = max(float(np.linalg.norm(np.ptp(V, axis=0))), 1e-300)
    box = np.stack([np.take_along_axis(P, np.broadcast_to(a1[:, None, None], (len(F), 3, 1)), 2)[..., 0],
                    np.take_along_axis(P, np.broadcast_to(a2[:, None, None], (len(F), 3, 1)), 2)[..., 0]], -1) / diag
    if uv is None:
        return box, "box projection"
    uv = np.array(uv, np.float64)
    area = signed_area(uv)
    size = np.einsum("fkc,fkc->f", uv - uv.mean(1, keepdims=True), uv - uv.mean(1, keepdims=True))
    flat = ~(np.abs(area) > 1e-10 * np.maximum(size, 1e-300))
    mirrored = ~flat & (area < 0)
    uv[mirrored, :, 0] *= -1
    uv[flat] = box[flat]
    return uv, "mesh UVs" if not flat.any() else f"mesh UVs ({int(flat.sum())} flat triangles box-projected)"

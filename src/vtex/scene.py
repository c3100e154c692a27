"""What a picture is made of: a camera, lights, opaque meshes and shells of deformed texels."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ._checks import (MIN_EXTENT, as_array, as_colour, as_direction, as_int, as_number, as_points, as_real,
                      as_vector, check_coordinates)
from . import _core
from .deform import Deformation, Prism, curved_faces, folded_cells
from .texel import Texel

__all__ = ["Camera", "DirectionalLight", "PointLight", "Mesh", "Shell", "Scene"]


# The largest colour component, light intensity, ambient, background or specular strength:
# shading multiplies them (and sums up to 64 lights), and the products must stay finite in the
# image's float32 (1e6 leaves room: 1e6^3 * 64 < 1e20).
MAX_LIGHT = 1e6


def _colour(value, name, shape=(3,)) -> np.ndarray:
    return as_colour(value, name, shape, high=MAX_LIGHT, why=" (shading multiplies colours and intensities)")


def _strength(value, name) -> float:
    """A light intensity or specular strength: a number in [0, MAX_LIGHT]."""
    return as_number(value, name, low=0, high=MAX_LIGHT)


def _similarity(matrix) -> tuple[np.ndarray, float]:
    """Check that `matrix` is a rotation times a uniform scale; return it and the scale."""
    M = as_array(matrix, "matrix", (3, 3))
    s = abs(np.linalg.det(M)) ** (1 / 3)
    if not s > 0 or not np.allclose(M.T @ M, s * s * np.eye(3), atol=1e-9 * s * s) or np.linalg.det(M) < 0:
        raise ValueError("matrix must be a rotation times a positive uniform scale (a similarity); "
                         "a camera cannot follow shear or mirroring")
    return M, s


@dataclass(frozen=True)
class Camera:
    """A pinhole camera.

    Parameters
    ----------
    eye, target : (3,) points
        Where the camera is and what it looks at: coordinates up to ``1e75`` in absolute
        value, at least ``1e-75`` apart (the range in which the renderer's products stay finite).
    up : (3,) vector
        The up direction of the picture (need not be orthogonal to the view).
    fov : float
        Vertical field of view in degrees, in (0, 180).

    Examples
    --------
    >>> import vtex
    >>> cam = vtex.Camera(eye=(0, -3, 1), target=(0, 0, 0.5))
    >>> [v.round(3).tolist() for v in cam.frame()[:1]]
    [[0.0, 0.986, -0.164]]
    """

    eye: tuple = (0.0, -3.0, 1.0)
    target: tuple = (0.0, 0.0, 0.0)
    up: tuple = (0.0, 0.0, 1.0)
    fov: float = 40.0

    def __post_init__(self):
        eye, target = as_vector(self.eye, "eye"), as_vector(self.target, "target")
        up = as_direction(self.up, "up")
        check_coordinates(np.concatenate([eye, target]), "eye and target")
        if np.array_equal(eye, target):
            raise ValueError(f"eye and target must differ, both are {eye.tolist()}")
        apart = float(np.max(np.abs(target - eye)))
        if apart < MIN_EXTENT:
            raise ValueError(f"eye and target are only {apart:.3g} apart: below {MIN_EXTENT:g}, directions and "
                             "intersections underflow; scale the scene up")
        fwd = as_direction(target - eye, "target - eye")
        if np.linalg.norm(np.cross(fwd, up)) < 1e-6:
            raise ValueError(f"up {up.tolist()} is parallel to the view direction {fwd.round(6).tolist()}; "
                             "pick another up vector")
        fov = as_number(self.fov, "fov", low=0, low_open=True)
        if fov >= 180:
            raise ValueError(f"fov must be below 180 degrees, got {fov}")
        up_given = as_vector(self.up, "up")  # kept as given; frame() normalises it
        for name, v in (("eye", eye), ("target", target), ("up", up_given), ("fov", fov)):
            object.__setattr__(self, name, tuple(v.tolist()) if name != "fov" else v)

    def frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """``(forward, right, up, tan(fov / 2))``, an orthonormal right-handed frame."""
        fwd = as_direction(np.array(self.target) - np.array(self.eye), "target - eye")
        right = as_direction(np.cross(fwd, as_direction(self.up, "up")), "right")
        return fwd, right, np.cross(right, fwd), float(np.tan(np.radians(self.fov) / 2))

    def transformed(self, M: np.ndarray, t: np.ndarray) -> "Camera":
        return Camera(M @ np.array(self.eye) + t, M @ np.array(self.target) + t, M @ np.array(self.up), self.fov)


@dataclass(frozen=True)
class DirectionalLight:
    """A light at infinity shining along ``direction`` (from the light into the scene).
    ``color`` components and ``intensity`` are in ``[0, MAX_LIGHT]`` (1e6)."""

    direction: tuple = (-0.3, 0.5, -1.0)
    color: tuple = (1.0, 1.0, 1.0)
    intensity: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "direction", tuple(as_direction(self.direction, "direction").tolist()))
        object.__setattr__(self, "color", tuple(_colour(self.color, "color").tolist()))
        object.__setattr__(self, "intensity", _strength(self.intensity, "intensity"))

    def packed(self) -> np.ndarray:
        return np.array([0, *(-np.array(self.direction)), *(self.intensity * np.array(self.color))])

    def transformed(self, M, t) -> "DirectionalLight":
        return DirectionalLight(M @ np.array(self.direction), self.color, self.intensity)


@dataclass(frozen=True)
class PointLight:
    """A point light. Its light does not fall off with distance (classic Phong lighting), so
    that a uniformly scaled scene renders the same picture. ``color`` components and
    ``intensity`` are in ``[0, MAX_LIGHT]`` (1e6)."""

    position: tuple = (0.0, 0.0, 3.0)
    color: tuple = (1.0, 1.0, 1.0)
    intensity: float = 1.0

    def __post_init__(self):
        position = as_vector(self.position, "position")
        check_coordinates(position, "position")
        object.__setattr__(self, "position", tuple(position.tolist()))
        object.__setattr__(self, "color", tuple(_colour(self.color, "color").tolist()))
        object.__setattr__(self, "intensity", _strength(self.intensity, "intensity"))

    def packed(self) -> np.ndarray:
        return np.array([1, *self.position, *(self.intensity * np.array(self.color))])

    def transformed(self, M, t) -> "PointLight":
        return PointLight(M @ np.array(self.position) + t, self.color, self.intensity)


class Mesh:
    """An opaque triangle mesh shaded with Phong, receiving shadows.

    Parameters
    ----------
    vertices : (V, 3) array
    faces : (F, 3) int array
    color : (3,) or (F, 3)
        One albedo, or one per face.
    specular, shininess : float
        Phong highlight strength (at most ``MAX_LIGHT``, 1e6) and exponent.
    """

    def __init__(self, vertices, faces, color=(0.7, 0.7, 0.7), specular: float = 0.0, shininess: float = 16.0):
        self.vertices = as_points(vertices, "vertices")
        check_coordinates(self.vertices, "vertices")
        f = np.asarray(faces)
        if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
            raise ValueError(f"faces must be an integer array of shape (F, 3), got {f.dtype} {f.shape}")
        if len(f) == 0:
            raise ValueError("faces is empty: a mesh needs at least one triangle")
        if f.min() < 0 or f.max() >= len(self.vertices):
            raise ValueError(f"faces index vertices 0..{len(self.vertices) - 1}, got indices in [{f.min()}, {f.max()}]")
        self.faces = np.ascontiguousarray(f, dtype=np.int64)
        c = as_real(color, "color")
        self.color = _colour(c, "color", (3,) if c.shape == (3,) else (len(f), 3))  # one, or one a face
        self.specular = _strength(specular, "specular")
        self.shininess = as_number(shininess, "shininess", low=0)

    @classmethod
    def plane(cls, center=(0, 0, 0), size: float = 10.0, tiles: int = 1,
              colors=((0.75, 0.75, 0.75), (0.45, 0.45, 0.5)), **kw) -> "Mesh":
        """A horizontal square (normal +z) of side `size`, checkered in ``tiles x tiles``.

        Examples
        --------
        >>> import vtex
        >>> floor = vtex.Mesh.plane(size=4, tiles=2)
        >>> floor.faces.shape
        (8, 3)
        """
        c = as_vector(center, "center")
        n = as_int(tiles, "tiles", 1, 1024)
        size = as_number(size, "size", low=0, low_open=True)
        g = np.linspace(-size / 2, size / 2, n + 1)
        xx, yy = np.meshgrid(g, g, indexing="ij")
        verts = np.stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)], 1) + c
        faces, cols = [], []
        cols_in = [_colour(col, "colors") for col in colors]
        if not cols_in:
            raise ValueError("colors is empty: give at least one colour for the tiles")
        for i in range(n):
            for j in range(n):
                a, b, d, e = i * (n + 1) + j, (i + 1) * (n + 1) + j, (i + 1) * (n + 1) + j + 1, i * (n + 1) + j + 1
                faces += [[a, b, d], [a, d, e]]
                cols += [cols_in[(i + j) % len(cols_in)]] * 2
        return cls(verts, np.array(faces), np.array(cols), **kw)

    def triangles(self) -> np.ndarray:
        return self.vertices[self.faces]

    def face_colors(self) -> np.ndarray:
        return np.broadcast_to(self.color, (len(self.faces), 3)) if self.color.ndim == 1 else self.color

    def transformed(self, M, t) -> "Mesh":
        return Mesh(self.vertices @ np.asarray(M).T + t, self.faces, self.color, self.specular, self.shininess)


class Shell:
    """A layer of deformed cells, each holding a texel.

    A ray that meets a shell is curved through each cell's texel space (the data are never
    deformed). :meth:`from_cells` is the documented way to build one; the constructor takes
    the same arguments and checks them the same way.

    Parameters
    ----------
    deformations : Deformation or sequence of them
        One map per cell.
    texels : Texel or sequence of them
        The texels the cells show.
    texel_ids : sequence of int, optional
        Index into `texels` per cell; by default cell ``i`` shows texel ``i`` when there are as
        many texels as cells, else texel 0.
    kappa : float
        Extinction per unit of texel length at density 1 (texel space: deforming a cell
        does not change how many micro-elements a ray crosses).
    specular, shininess : float
        Phong highlight strength (at most ``MAX_LIGHT``, 1e6) and exponent.
    check : bool
        Refuse cells that fold (``det J <= 0`` on a ``(samples+1)^3`` lattice), and `neighbors`
        whose faces are not where the table says (see there).
    samples : int
        Lattice size of the fold check.
    density_scale : (C,) array, optional
        Per-cell factor on `kappa` (thinner or denser fur in places).
    neighbors : (C, 6) int array, optional
        The cell across each face ``2 axis + side`` (``-1``: none), for cells that share faces:
        across face ``2a + s`` the neighbour's face ``2a + 1 - s`` must be the same surface with
        the same face coordinates (checked on a 3 x 3 lattice of each face, to 1e-6 of the
        cell's size, with `check`); prisms have neighbours across their sides 0, 1, 2 only, over
        the same edge. A ray then passes from cell to cell without a new intersection, and only
        the outer boundary is intersected. :meth:`from_surface` fills it.
    """

    def __init__(self, deformations, texels, texel_ids=None, kappa: float = 400.0, specular: float = 0.3,
                 shininess: float = 32.0, check: bool = True, samples: int = 8, neighbors=None,
                 density_scale=None):
        deformations = [deformations] if isinstance(deformations, Deformation) else list(deformations)
        texels = [texels] if isinstance(texels, Texel) else list(texels)
        if not deformations:
            raise ValueError("deformations is empty: a shell needs at least one cell")
        if not texels:
            raise ValueError("texels is empty: a shell needs at least one texel")
        for i, d in enumerate(deformations):
            if not isinstance(d, Deformation):
                raise TypeError(f"deformations[{i}] must be a vtex.deform.Deformation, got {type(d).__name__}")
        for i, t in enumerate(texels):
            if not isinstance(t, Texel):
                raise TypeError(f"texels[{i}] must be a vtex.Texel, got {type(t).__name__}")
        if texel_ids is None:
            texel_ids = np.arange(len(deformations)) if len(texels) == len(deformations) else np.zeros(len(deformations))
        ids = np.asarray(texel_ids)
        if ids.shape != (len(deformations),) or not np.issubdtype(ids.dtype, np.number) or \
                not np.all(ids == np.round(ids)):
            raise ValueError(f"texel_ids must hold one integer per cell ({len(deformations)}), got {ids.dtype} "
                             f"of shape {ids.shape}")
        ids = ids.astype(np.int32)
        if ids.min() < 0 or ids.max() >= len(texels):
            raise ValueError(f"texel_ids must index texels 0..{len(texels) - 1}, got [{ids.min()}, {ids.max()}]")
        if check:
            folds = folded_cells(deformations, samples)
            if folds:
                listed = ", ".join(f"cell {i} (min det J = {d:.3g})" for i, d in folds[:10])
                raise ValueError(f"{len(folds)} cell(s) fold (det J <= 0), so the mapping is not bijective: "
                                 f"{listed}. Reduce the distortion or the shell height of those cells.")
        if neighbors is not None:
            nb = np.asarray(neighbors)
            if nb.shape != (len(deformations), 6) or not np.issubdtype(nb.dtype, np.integer):
                raise ValueError(f"neighbors must be an integer array of shape ({len(deformations)}, 6), got "
                                 f"{nb.dtype} of shape {nb.shape}")
            if nb.min() < -1 or nb.max() >= len(deformations) or np.any(nb == np.arange(len(nb))[:, None]):
                raise ValueError("neighbors must hold cell indices of this shell (not the cell itself) or -1")
            if check:
                _check_neighbors(deformations, nb)
            neighbors = np.ascontiguousarray(nb, np.int64)
        self.neighbors = neighbors
        if density_scale is not None:
            density_scale = as_array(density_scale, "density_scale", (len(deformations),))
            if np.any(density_scale < 0):
                raise ValueError("density_scale must be non-negative")
        self.density_scale = density_scale
        self.surface, self.heights = None, None  # the base grid and heights, for shells from_surface
        self._pose = None  # from_surface: what rebuilds the cells at another time (see at())
        self.deformations: list[Deformation] = deformations
        self.texels: list[Texel] = texels
        self.texel_ids = ids
        self.kappa = as_number(kappa, "kappa", low=0)
        self.specular = _strength(specular, "specular")
        self.shininess = as_number(shininess, "shininess", low=0)

    @classmethod
    def from_cells(cls, deformations: Sequence[Deformation] | Deformation, texels: Sequence[Texel] | Texel,
                   texel_ids=None, kappa: float = 400.0, specular: float = 0.3, shininess: float = 32.0,
                   check: bool = True, samples: int = 8) -> "Shell":
        """A shell from explicit cells (arguments as for :class:`Shell`).

        Examples
        --------
        >>> import vtex
        >>> tex = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.4), 16)
        >>> shell = vtex.Shell.from_cells(vtex.deform.Twist(1.0), tex)
        >>> len(shell.deformations)
        1
        """
        return cls(deformations, texels, texel_ids, kappa, specular, shininess, check, samples)

    def transformed(self, M, t) -> "Shell":
        """The shell moved by a similarity (which keeps every det J positive: no new check);
        its motion, if any, moves with it."""
        moved = Shell([d.transformed(M, t) for d in self.deformations], self.texels, self.texel_ids,
                      self.kappa, self.specular, self.shininess, check=False, neighbors=self.neighbors,
                      density_scale=self.density_scale)
        if self._pose is not None:
            pose = self._pose
            moved._pose = lambda time: [d.transformed(M, t) for d in pose(time)]
        return moved

    @classmethod
    def from_surface(cls, surface, height, texels, *, kind: str | None = None, tiling=(1, 1), comb=None,
                     seed: int = 0, rotations: bool | None = None, offsets: bool = False, variants: int | None = None,
                     density_scale=None, folds: str = "raise", motion=None, kappa: float = 400.0,
                     specular: float = 0.3, shininess: float = 32.0) -> "Shell":
        """A shell of texels laid over a base surface (see :mod:`vtex.mapping`).

        Parameters
        ----------
        surface : vtex.surfaces.QuadGrid, vtex.surfaces.TriMesh, trimesh.Trimesh or pyvista mesh
            The base surface: every quad (after `tiling`) or triangle becomes one cell.
        height : float, array or callable
            Shell thickness: one value, one per vertex (of the tiled grid, or of the mesh), or
            ``f(points)``.
        texels : Texel, list of Texel, or TexelLibrary
            Each cell shows one, chosen at random (seeded).
        kind : {"trilinear", "tricubic", "prism"}
            Over a grid (default ``"trilinear"``): trilinear cells through the offset corners,
            or tricubic cells from the B-spline of the grid (neighbours join smoothly). Over a
            mesh, ``"prism"`` (the default there): one prism per triangle, the texel read
            through the mesh's UVs (see :class:`vtex.surfaces.TriMesh` for meshes without).
        tiling : (a, b) or float
            Grids: cells per quad along ``u`` and ``v``. Meshes: texel repeats per unit of UV.
        comb : (3,) vector, array or callable, optional
            Direction the strands lean towards (its tangential part tilts them).
        seed, rotations : int, bool
            Seed of the texel choice, and whether each cell also turns its texel by a random
            quarter turn about ``w`` (default: yes on grids; no on meshes, where a cell is a
            piece of a periodic texel and turning it would cut strands at triangle edges).
        offsets, variants : bool, int, optional
            Per-cell variation over grids, against a visible cell grid and repetition: with
            ``offsets=True`` every texel gets `variants` (default 8, at most 64) distinct seeded
            looks, each a random quarter turn (if `rotations`) and a random shift by whole voxels
            in ``u, v`` (wrapping: texel space is periodic, as :func:`vtex.author.pelt` texels
            are), and each cell shows one look of one texel. At most ``len(texels) x variants``
            copies are rebuilt (each a copy in the renderer, built in about a second for a 64^3
            pelt). `variants` without `offsets` picks that many distinct quarter turns. Neither
            applies to prism shells over meshes: a prism is a piece of one UV-periodic texel,
            and turning or shifting it per triangle would cut strands at every triangle edge
            (give several texels instead; they change at triangle edges).
        density_scale : float, array or callable, optional
            Per-vertex factor on `kappa`; a cell takes the mean of its corners.
        folds : {"raise", "clamp", "ignore"}
            What to do when a height folds a cell: raise :class:`vtex.mapping.FoldError`
            (which cells, and how far their height may go), lower the height there, or keep the
            folded cells with a :class:`vtex.mapping.FoldWarning` (to find them with
            :mod:`vtex.viz`; renders through them are wrong).
        motion : callable, optional
            ``motion(time, points) -> comb`` added to `comb` at each time, such as
            :class:`vtex.mapping.Wind`; :meth:`at` poses the shell (the shell returned is
            the pose at time 0).

        Examples
        --------
        >>> import vtex
        >>> tex = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.4), 16)
        >>> shell = vtex.Shell.from_surface(vtex.surfaces.torus(1, 0.3, cells=(12, 6)), 0.1, tex)
        >>> len(shell.deformations), shell.neighbors[0].tolist()  # every side face is shared
        (72, [66, 6, 5, 1, -1, -1])
        """
        from . import mapping
        from .surfaces import QuadGrid, TriMesh, _cells

        if motion is not None and not callable(motion):
            raise TypeError(f"motion must be callable as motion(time, points), such as vtex.mapping.Wind(), got "
                            f"{type(motion).__name__}")
        if not isinstance(surface, QuadGrid):
            if offsets is not False or variants is not None:
                raise ValueError(f"offsets and variants apply to shells over a QuadGrid, not to prisms over a triangle "
                                 f"mesh (got offsets={offsets!r}, variants={variants!r}): a prism is a piece of one "
                                 "UV-periodic texel, and turning or shifting it per triangle would cut strands at every "
                                 "triangle edge; leave them out, and give several texels for variety")
            shell = cls._from_mesh(surface, height, texels, kind or "prism", tiling, comb, seed, bool(rotations),
                                   density_scale, folds, motion, kappa, specular, shininess)
            if folds == "ignore":
                mapping.warn_folds(shell.deformations, stacklevel=2)
            return shell
        kind = kind or "trilinear"
        rotations = True if rotations is None else rotations
        mapping.check_variation(texels, rotations, offsets, variants)  # before any work
        if kind == "prism":
            raise ValueError("kind='prism' needs a triangle mesh surface; a QuadGrid takes 'trilinear' or "
                             "'tricubic' (or pass vtex.surfaces.TriMesh(grid.triangles()) for prisms)")
        a, b = _cells(tiling, "tiling")
        mapping.check_shell_memory(kind, surface.cells[0] * a * surface.cells[1] * b,
                                   "lower the tiling (cells per quad) or the surface's cells")
        grid = surface.refined(a, b)
        at_points = lambda v: v(grid.points) if callable(v) else v
        comb0 = at_points(comb)

        def pose(h, time):
            c = comb0 if motion is None else _add_comb(comb0, motion(time, grid.points), grid.points.shape)
            return mapping.build(grid, h, kind, c, folds)
        cells, nb, top, h = mapping.build(grid, at_points(height), kind, comb0, folds)
        if motion is not None:  # the rest pose fixes the heights (clamped or not); time 0 is a pose
            cells, nb, top, h = pose(h, 0.0)
        scale = None
        if density_scale is not None:
            ds = mapping._per_vertex(at_points(density_scale), grid.points.shape[:2], "density_scale")
            scale = (0.25 * (ds[:-1, :-1] + ds[1:, :-1] + ds[:-1, 1:] + ds[1:, 1:])).ravel()
        if folds == "ignore":
            mapping.warn_folds(cells, stacklevel=2)
        return cls._laid(cells, nb, grid, h, pose if motion is not None else None, texels, seed, rotations, scale,
                         kappa, specular, shininess, offsets, variants)

    @classmethod
    def _laid(cls, cells, nb, surface, h, pose, texels, seed, rotations, scale, kappa, specular,
              shininess, offsets=False, variants=None) -> "Shell":
        """The shell of `cells` over `surface` (heights `h`), its texels chosen, and posed at
        other times by ``pose(h, time)`` when given."""
        from . import mapping

        chosen, ids = mapping.choose_texels(texels, len(cells), seed, rotations, offsets, variants)
        shell = cls(cells, chosen, ids, kappa, specular, shininess, check=False, neighbors=nb, density_scale=scale)
        shell.surface, shell.heights = surface, h
        if pose is not None:
            shell._pose = lambda time: pose(h, time)[0]
        return shell

    @classmethod
    def _from_mesh(cls, surface, height, texels, kind, tiling, comb, seed, rotations, density_scale, folds,
                   motion, kappa, specular, shininess) -> "Shell":
        from . import mapping
        from .surfaces import TriMesh

        if kind != "prism":
            raise ValueError(f"a triangle mesh takes kind='prism', got {kind!r} (trilinear and tricubic cells "
                             "need a vtex.surfaces.QuadGrid)")
        mesh = surface if isinstance(surface, TriMesh) else TriMesh(surface)
        mapping.check_shell_memory("prism", mesh.cells, "simplify the mesh (fewer triangles)")
        # Per-vertex values are read once, onto the welded vertices; every pose uses those.
        h0 = mesh.at_vertices(height, "height")
        comb0 = None if comb is None else mesh.at_vertices(comb, "comb", 3)

        def pose(h, time):
            c = comb0 if motion is None else _add_comb(comb0, motion(time, mesh.vertices), mesh.vertices.shape)
            return mapping.build_prisms(mesh, h, c, tiling, folds, welded=True)
        cells, nb, _, h = mapping.build_prisms(mesh, h0, comb0, tiling, folds, welded=True)
        if motion is not None:
            cells, nb, _, h = pose(h, 0.0)
        scale = None
        if density_scale is not None:
            ds = mesh.at_vertices(density_scale, "density_scale")
            if np.any(ds < 0):
                raise ValueError(f"density_scale must be non-negative, got a minimum of {ds.min():g}")
            scale = ds[mesh.faces].mean(1)
        return cls._laid(cells, nb, mesh, h, pose if motion is not None else None, texels, seed, rotations, scale,
                         kappa, specular, shininess)

    def at(self, time: float) -> "Shell":
        """The shell posed at `time` by the `motion` it was built with (itself if none): new
        control points, the same texels, texel choice and neighbours.

        Examples
        --------
        >>> import vtex
        >>> tex = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.4), 16)
        >>> grass = vtex.Shell.from_surface(vtex.surfaces.plane(cells=4), 0.2, tex,
        ...                                 motion=vtex.mapping.Wind(strength=0.5, gust=0.0))
        >>> tip = lambda s: s.deformations[0].forward([[0.5, 0.5, 1.0]])[0].round(3).tolist()
        >>> tip(grass.at(0.0)) == tip(grass.at(1.0))  # a steady wind
        True
        >>> tip(grass.at(0.0))  # cell 0's strand rises from (-0.375, -0.375, 0), leaning to +x
        [-0.286, -0.375, 0.179]
        """
        time = as_number(time, "time")
        if self._pose is None:
            return self
        shell = Shell(self._pose(time), self.texels, self.texel_ids, self.kappa, self.specular, self.shininess,
                      check=False, neighbors=self.neighbors, density_scale=self.density_scale)
        shell.surface, shell.heights, shell._pose = self.surface, self.heights, self._pose
        return shell

    def extract_mesh(self, iso: float = 0.5, level: int | None = None):
        """The explicit route: the iso-surface ``density = iso`` of each texel (marching cubes
        through pyvista, once per texel) carried into scene space by every cell's ``T``, as one
        `trimesh.Trimesh` (export with ``.export("fur.ply")``). Memory grows with cells x the
        triangles of a texel, which is what the curved-ray route avoids."""
        import trimesh

        iso = as_number(iso, "iso", low=0, low_open=True)
        surfaces = [_iso_surface(t, iso, level) for t in self.texels]
        verts, faces, start = [], [], 0
        for T, tid in zip(self.deformations, self.texel_ids):
            P, F = surfaces[tid]
            if isinstance(T, Prism) and len(F):
                P, F = _prism_piece(P, F, T.uvs)
            if len(F) == 0:
                continue
            verts.append(T.forward(P))
            faces.append(F + start)
            start += len(P)
        if not faces:
            raise ValueError(f"no texel of the shell reaches density {iso}: nothing to extract")
        return trimesh.Trimesh(np.concatenate(verts), np.concatenate(faces), process=False)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)``: a box around every cell (each sampled on a 5^3 lattice, prisms on
        their six corners, whose convex hull holds them)."""
        g = np.linspace(0, 1, 5)
        lattice = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
        pts = np.concatenate([T.forward(np.concatenate([T.texel_coordinates(np.eye(3), 0.0),
                                                        T.texel_coordinates(np.eye(3), 1.0)]))
                              if isinstance(T, Prism) else T.forward(lattice) for T in self.deformations])
        lo, hi = pts.min(0), pts.max(0)
        pad = 0.02 * (hi - lo) if any(map(curved_faces, self.deformations)) else 0.0  # curved cells may bulge between lattice points
        return lo - pad, hi + pad

    def bake(self, resolution: int = 128, path=None, threads: int | None = None, interpolation: str = "trilinear"):
        """The explicit route's other half: the deformed shell resampled on a scene-space grid.

        Every grid point takes the density and albedo the renderer reads at its texel point
        (its cell found through the core's cell BVH, its texel coordinates by Newton's
        ``invT``), at the texel's finest level: trilinear between the voxel centres (the
        albedo weighted by density), or the voxel's own with ``interpolation="nearest"``;
        points outside the shell get density 0 and cell -1.

        Parameters
        ----------
        resolution : int
            Grid points along the longest side of the shell's bounding box (cubic spacing).
        path : str or Path, optional
            Also write the grid there (``.vti``, VTK's image format).
        threads : int, optional
            Worker threads (default: all cores).
        interpolation : {"trilinear", "nearest"}
            How the texel is read between voxel centres, as :func:`vtex.render` reads it.

        Returns
        -------
        pyvista.ImageData
            Point data ``density``, ``albedo`` (3) and ``cell``.

        Examples
        --------
        >>> import vtex
        >>> tex = vtex.Texel.from_grid([[[1.0]]])  # one full voxel
        >>> box = vtex.Shell([vtex.deform.Trilinear.box([0, 0, 0], [2, 1, 1])], tex)
        >>> grid = box.bake(resolution=9)
        >>> grid.dimensions, float(grid["density"].mean())
        ((9, 5, 5), 1.0)
        """
        import os

        from .render import INTERPOLATIONS, pack

        try:
            import pyvista as pv
        except ImportError as exc:
            raise ImportError("Shell.bake needs pyvista: pip install 'vtex[viz]'") from exc
        if interpolation not in INTERPOLATIONS:
            raise ValueError(f"interpolation must be one of {sorted(INTERPOLATIONS)}, got {interpolation!r}")
        n = as_int(resolution, "resolution", 2, 2048)
        threads = (os.cpu_count() or 1) if threads is None else as_int(threads, "threads", 1, 1024)
        if path is not None:
            from ._io import check_writable

            path = check_writable(path)
            if path.suffix.lower() not in (".vti", ".vtk"):
                raise ValueError(f"path must end in .vti (or .vtk), got {path}")
        lo, hi = self.bounds()
        h = max(float(np.max(hi - lo)), 1e-300) / (n - 1)
        dims = np.maximum(np.ceil((hi - lo) / h - 1e-9).astype(int) + 1, 1)
        if np.prod(dims) > 512 ** 3:
            raise ValueError(f"a {tuple(dims)} grid is over 512^3 points: lower resolution")
        from ._limits import check_memory

        check_memory(int(np.prod(dims)) * BAKE_POINT_BYTES, f"baking a {tuple(int(d) for d in dims)} grid",
                     "lower resolution")
        axes = [lo[a] + h * np.arange(dims[a]) for a in range(3)]
        P = np.ascontiguousarray(np.stack(np.meshgrid(*axes, indexing="ij"), -1).transpose(2, 1, 0, 3).reshape(-1, 3))
        # (x runs fastest, as VTK stores image points)
        density = np.empty(len(P), np.float32)
        albedo = np.empty((len(P), 3), np.float32)
        cell = np.empty(len(P), np.int32)
        U = np.empty((len(P), 3))
        _core.sample_points(pack(Scene(shells=[self]), interpolation=interpolation), P, threads, density, albedo, cell,
                            U)
        grid = pv.ImageData(dimensions=tuple(int(d) for d in dims), spacing=(h, h, h), origin=tuple(lo.tolist()))
        grid.point_data["density"] = density
        grid.point_data["albedo"] = albedo
        grid.point_data["cell"] = cell
        if path is not None:
            from ._io import atomic_write

            atomic_write(path, grid.save, suffix=path.suffix)
        return grid

    def base_mesh(self, color=(0.35, 0.25, 0.18), resolution: int = 4, **kw) -> "Mesh":
        """The base of the shell (every cell's ``w = 0`` face, `resolution` x `resolution`
        quads each; prisms: their base triangles) as an opaque :class:`Mesh`: the surface the
        strands grow from, exactly."""
        from .surfaces import grid_faces

        if all(isinstance(T, Prism) for T in self.deformations):
            V = np.concatenate([T.vertices for T in self.deformations])
            return Mesh(V, np.arange(len(V)).reshape(-1, 3), color, **kw)
        r = as_int(resolution, "resolution", 1, 64)
        g = np.linspace(0, 1, r + 1)
        uu, vv = np.meshgrid(g, g, indexing="ij")
        U = np.stack([uu.ravel(), vv.ravel(), np.zeros(uu.size)], 1)
        quad = grid_faces(r, r)
        verts = np.concatenate([T.forward(U) for T in self.deformations])
        faces = np.concatenate([quad + k * len(U) for k in range(len(self.deformations))])
        return Mesh(verts, faces, color, **kw)


def _check_neighbors(cells: list, nb: np.ndarray) -> None:
    """Refuse a neighbour table that lies: across face ``2a + s`` of a hexahedral cell, the
    neighbour's face ``2a + 1 - s`` must pass through the same points (a 3 x 3 lattice of face
    coordinates); across side ``k`` of a prism, a side of the neighbour must have the same four
    corners (the core finds which). Tolerance: 1e-6 of the face's size."""
    g = np.linspace(0, 1, 3)
    U = np.empty((6, 9, 3))  # the lattice of each face f, at U[f // 2] = f % 2
    for f in range(6):
        U[f][:, [a for a in range(3) if a != f // 2]] = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(9, 2)
        U[f][:, f // 2] = f % 2
    points = {}
    for c in np.unique(np.concatenate([np.flatnonzero((nb >= 0).any(1)), nb[nb >= 0]])):
        T = cells[c]
        if isinstance(T, Prism):  # (3, 4, 3): side k's corners, base k, k + 1 then top k, k + 1
            P, H = (T.forward(T.texel_coordinates(np.eye(3), w)) for w in (0.0, 1.0))  # placed: not T.vertices
            points[c] = np.stack([P, np.roll(P, -1, 0), H, np.roll(H, -1, 0)], 1)
        else:
            points[c] = T.forward(U.reshape(-1, 3)).reshape(6, 9, 3)
    for c, f in zip(*np.nonzero(nb >= 0)):
        T, n = cells[c], cells[int(nb[c, f])]
        label = f"neighbors[{c}, {f}]: cell {c}'s face {f} and cell {nb[c, f]}"
        if isinstance(T, Prism) != isinstance(n, Prism):
            raise ValueError(f"{label} are of different kinds (prism and hexahedron): they cannot share a face")
        if isinstance(T, Prism) and f >= 3:
            raise ValueError(f"{label}: a prism has neighbours across its sides (faces 0, 1, 2) only")
        mine = points[c][f]
        if isinstance(T, Prism):
            theirs = points[int(nb[c, f])]
            theirs = np.concatenate([theirs, theirs[:, [1, 0, 3, 2]]])  # or along the shared edge backwards
            gap = np.abs(theirs - mine).max(axis=(1, 2)).min()
        else:
            gap = np.abs(points[int(nb[c, f])][f ^ 1] - mine).max()
        size = np.ptp(mine, axis=0).max()
        if not gap <= 1e-6 * size + 1e-12 * np.abs(mine).max():
            raise ValueError(f"{label} do not meet: the faces are {gap:.3g} apart (the face is {size:.3g} across), "
                             "so rays crossing there would jump; fix the table or pass -1 there")


BAKE_POINT_BYTES = 228  # Shell.bake's peak per grid point (points, samples, pyvista's copy), measured


def _add_comb(comb, wind: np.ndarray, shape) -> np.ndarray:
    """`comb` (None, a (3,) vector or per point) plus the per-point `wind`."""
    return wind if comb is None else np.broadcast_to(np.asarray(comb, np.float64), shape) + wind


def _prism_piece(P: np.ndarray, F: np.ndarray, uvs: np.ndarray):
    """The texel's iso-surface (P, F) repeated over the tiles that the UV triangle `uvs`
    covers and cut to it: what a prism cell shows, in its texel coordinates."""
    import trimesh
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


def _iso_surface(texel: Texel, iso: float, level: int | None):
    """(points in texel space, triangles) of ``density = iso`` at a texel level, values taken at
    voxel centres and padded by empty voxels so that the surface closes at the cube's faces."""
    try:
        import pyvista as pv
    except ImportError as exc:
        raise ImportError("the explicit route needs pyvista: pip install 'vtex[viz]'") from exc
    k = texel.levels if level is None else level
    d = np.pad(texel.level(k)["density"], 1)
    r = 2 ** k
    grid = pv.ImageData(dimensions=d.shape, spacing=(1 / r,) * 3, origin=(-0.5 / r,) * 3)
    grid.point_data["density"] = d.ravel(order="F")  # VTK runs x fastest
    surf = grid.contour([iso], scalars="density").triangulate()
    if surf.n_cells == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    return np.asarray(surf.points, np.float64), surf.regular_faces.astype(np.int64)


@dataclass
class Scene:
    """Everything rendered together.

    Examples
    --------
    >>> import vtex
    >>> scene = vtex.Scene(camera=vtex.Camera(), lights=[vtex.DirectionalLight()],
    ...                    meshes=[vtex.Mesh.plane()])
    >>> len(scene.meshes)
    1
    """

    camera: Camera = field(default_factory=Camera)
    shells: list = field(default_factory=list)
    meshes: list = field(default_factory=list)
    lights: list = field(default_factory=list)
    ambient: tuple = (0.15, 0.15, 0.17)
    background: tuple = (0.05, 0.06, 0.08)

    def __post_init__(self):
        if not isinstance(self.camera, Camera):
            raise TypeError(f"camera must be a vtex.Camera, got {type(self.camera).__name__}")
        self.shells, self.meshes, self.lights = list(self.shells), list(self.meshes), list(self.lights)
        for name, items, kinds in (("shells", self.shells, (Shell,)), ("meshes", self.meshes, (Mesh,)),
                                   ("lights", self.lights, (DirectionalLight, PointLight))):
            for i, x in enumerate(items):
                if not isinstance(x, kinds):
                    raise TypeError(f"{name}[{i}] must be a {' or '.join(k.__name__ for k in kinds)}, "
                                    f"got {type(x).__name__}")
        self.ambient = tuple(_colour(self.ambient, "ambient").tolist())
        self.background = tuple(_colour(self.background, "background").tolist())

    def at(self, time: float) -> "Scene":
        """The scene with every shell posed at `time` (:meth:`Shell.at`)."""
        return Scene(self.camera, [s.at(time) for s in self.shells], self.meshes, self.lights, self.ambient,
                     self.background)

    def transformed(self, matrix=None, offset=None) -> "Scene":
        """The whole scene moved by a similarity ``X -> matrix X + offset`` (rigid motion and
        uniform scale): the picture it renders is the same."""
        M, _ = _similarity(np.eye(3) if matrix is None else matrix)
        t = np.zeros(3) if offset is None else as_vector(offset, "offset")
        return Scene(self.camera.transformed(M, t), [s.transformed(M, t) for s in self.shells],
                     [m.transformed(M, t) for m in self.meshes], [l.transformed(M, t) for l in self.lights],
                     self.ambient, self.background)

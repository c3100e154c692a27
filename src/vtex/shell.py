"""``Shell``: a layer of deformed cells over a base surface, each holding a texel.

The shell is data (its cells, texels, texel choice, neighbours and materials) and the ways
to build it (:meth:`Shell.from_cells`, :meth:`Shell.from_surface`) and to pose it
(:meth:`Shell.at`). The explicit route (its texels carried into the scene as triangles or a
grid) is :mod:`vtex.explicit`, which its methods call. :mod:`vtex.scene` re-exports it.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from . import explicit, mapping
from ._checks import as_array, as_counts, as_number, as_per_vertex
from ._parts import Mesh, strength
from ._progress import Stages
from .deform import Deformation, Prism, curved_faces, folded_cells
from .surfaces import QuadGrid, TriMesh
from .texel import Texel

__all__ = ["Shell"]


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
    kappa : float, default 400.0
        Extinction per unit of texel length at density 1 (texel space: deforming a cell does not
        change how many micro-elements a ray crosses), non-negative.
    specular : float, default 0.3
        Phong highlight strength, at most ``MAX_LIGHT`` (1e6).
    shininess : float, default 32.0
        Phong exponent, non-negative.
    check : bool, default True
        Refuse cells that fold (``det J <= 0`` on a ``(samples+1)^3`` lattice), and `neighbors`
        whose faces are not where the table says (see there).
    samples : int, default 8
        Lattice size of the fold check.
    neighbors : (C, 6) int array, optional
        The cell across each face ``2 axis + side`` (``-1``: none), for cells that share faces:
        across face ``2a + s`` the neighbour's face ``2a + 1 - s`` must be the same surface with
        the same face coordinates (checked on a 3 x 3 lattice of each face, to 1e-6 of the
        cell's size, with `check`); prisms have neighbours across their sides 0, 1, 2 only, over
        the same edge. A ray then passes from cell to cell without a new intersection, and only
        the outer boundary is intersected. :meth:`from_surface` fills it.
    density_scale : (C,) array, optional
        Per-cell factor on `kappa` (thinner or denser fur in places), non-negative.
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
            n = len(deformations)
            texel_ids = np.arange(n) if len(texels) == n else np.zeros(n)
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
        self.specular = strength(specular, "specular")
        self.shininess = as_number(shininess, "shininess", low=0)

    @classmethod
    def from_cells(cls, deformations: Sequence[Deformation] | Deformation, texels: Sequence[Texel] | Texel,
                   texel_ids=None, kappa: float = 400.0, specular: float = 0.3, shininess: float = 32.0,
                   check: bool = True, samples: int = 8) -> "Shell":
        """A shell from explicit cells (arguments as for :class:`Shell`).

        Parameters
        ----------
        deformations : Deformation or sequence of Deformation
            One map per cell.
        texels : Texel or sequence of Texel
            The texels the cells show.
        texel_ids : sequence of int, optional
            Index into `texels` per cell (default as for :class:`Shell`).
        kappa : float, default 400.0
            Extinction per unit of texel length at density 1 (texel space: deforming a cell does not
            change how many micro-elements a ray crosses), non-negative.
        specular : float, default 0.3
            Phong highlight strength, at most ``MAX_LIGHT`` (1e6).
        shininess : float, default 32.0
            Phong exponent, non-negative.
        check : bool, default True
            Refuse cells that fold.
        samples : int, default 8
            Lattice size of the fold check.

        Returns
        -------
        Shell
            The shell, without a neighbour table.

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
        """The shell moved by a similarity ``X -> M X + t``; its motion, if any, moves with it.

        A similarity keeps every ``det J`` positive: the cells are not checked again.

        Parameters
        ----------
        M : array_like, shape (3, 3)
            A rotation times a positive uniform scale.
        t : array_like, shape (3,)
            Translation applied after `M`.

        Returns
        -------
        Shell
            The moved shell (same texels, texel choice, neighbours and density scale).
        """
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
                     specular: float = 0.3, shininess: float = 32.0, progress: bool = False) -> "Shell":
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
        kappa, specular, shininess : float
            The shell's material: extinction per unit density in texel space, and the
            highlight's weight and exponent.
        progress : bool
            Show a bar over the steps (the cells, then the texels laid on them).

        Returns
        -------
        Shell
            Its ``deformations``, one cell per quad (times the tiling) or triangle, with their
            texels and neighbours.

        Examples
        --------
        >>> import vtex
        >>> tex = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.4), 16)
        >>> shell = vtex.Shell.from_surface(vtex.surfaces.torus(1, 0.3, cells=(12, 6)), 0.1, tex)
        >>> len(shell.deformations), shell.neighbors[0].tolist()  # every side face is shared
        (72, [66, 6, 5, 1, -1, -1])
        """
        if motion is not None and not callable(motion):
            raise TypeError(f"motion must be callable as motion(time, points), such as vtex.mapping.Wind(), got "
                            f"{type(motion).__name__}")
        if not isinstance(surface, QuadGrid):
            if offsets is not False or variants is not None:
                raise ValueError(f"offsets and variants apply to shells over a QuadGrid, not to prisms over a "
                                 f"triangle mesh (got offsets={offsets!r}, variants={variants!r}): a prism is a piece "
                                 "of one UV-periodic texel, and turning or shifting it per triangle would cut strands "
                                 "at every triangle edge; leave them out, and give several texels for variety")
            stages = Stages("shell", ["prisms"], progress)
            stages.next("prisms")
            try:
                shell = cls._from_mesh(surface, height, texels, kind or "prism", tiling, comb, seed, bool(rotations),
                                       density_scale, folds, motion, kappa, specular, shininess)
            finally:
                stages.close()
            if folds == "ignore":
                mapping.warn_folds(shell.deformations, stacklevel=2)
            return shell
        kind = kind or "trilinear"
        rotations = True if rotations is None else rotations
        mapping.check_variation(texels, rotations, offsets, variants)  # before any work
        if kind == "prism":
            raise ValueError("kind='prism' needs a triangle mesh surface; a QuadGrid takes 'trilinear' or "
                             "'tricubic' (or pass vtex.surfaces.TriMesh(grid.triangles()) for prisms)")
        a, b = as_counts(tiling, "tiling")
        mapping.check_shell_memory(kind, surface.cells[0] * a * surface.cells[1] * b,
                                   "lower the tiling (cells per quad) or the surface's cells")
        stages = Stages("shell", ["cells", "texels"], progress)
        stages.next(f"{surface.cells[0] * a} x {surface.cells[1] * b} {kind} cells")
        try:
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
                ds = as_per_vertex(at_points(density_scale), grid.points.shape[:2], "density_scale")
                scale = (0.25 * (ds[:-1, :-1] + ds[1:, :-1] + ds[:-1, 1:] + ds[1:, 1:])).ravel()
            if folds == "ignore":
                mapping.warn_folds(cells, stacklevel=2)
            stages.next("texels laid" + (" (their variants built)" if offsets or variants else ""))
            return cls._laid(cells, nb, grid, h, pose if motion is not None else None, texels, seed, rotations, scale,
                             kappa, specular, shininess, offsets, variants)
        finally:
            stages.close()

    @classmethod
    def _laid(cls, cells, nb, surface, h, pose, texels, seed, rotations, scale, kappa, specular,
              shininess, offsets=False, variants=None) -> "Shell":
        """The shell of `cells` over `surface` (heights `h`), its texels chosen, and posed at
        other times by ``pose(h, time)`` when given."""
        chosen, ids = mapping.choose_texels(texels, len(cells), seed, rotations, offsets, variants)
        shell = cls(cells, chosen, ids, kappa, specular, shininess, check=False, neighbors=nb, density_scale=scale)
        shell.surface, shell.heights = surface, h
        if pose is not None:
            shell._pose = lambda time: pose(h, time)[0]
        return shell

    @classmethod
    def _from_mesh(cls, surface, height, texels, kind, tiling, comb, seed, rotations, density_scale, folds,
                   motion, kappa, specular, shininess) -> "Shell":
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
        """The shell posed at `time` by the `motion` it was built with (itself if none).

        New control points; the same texels, texel choice and neighbours.

        Parameters
        ----------
        time : float
            The time passed to the motion (seconds, for :class:`vtex.mapping.Wind`).

        Returns
        -------
        Shell
            The posed shell, or this one when it has no motion.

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

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)``: a box around every cell.

        Each cell is sampled on a 5^3 lattice (prisms on their six corners, whose convex hull holds
        them); with curved cells the box is padded by 2 % of its size.

        Returns
        -------
        lo : numpy.ndarray, shape (3,)
            The box's lower corner, in scene units.
        hi : numpy.ndarray, shape (3,)
            Its upper corner.
        """
        g = np.linspace(0, 1, 5)
        lattice = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
        pts = np.concatenate([T.forward(np.concatenate([T.texel_coordinates(np.eye(3), 0.0),
                                                        T.texel_coordinates(np.eye(3), 1.0)]))
                              if isinstance(T, Prism) else T.forward(lattice) for T in self.deformations])
        lo, hi = pts.min(0), pts.max(0)
        curved = any(map(curved_faces, self.deformations))
        pad = 0.02 * (hi - lo) if curved else 0.0  # curved cells may bulge between lattice points
        return lo - pad, hi + pad

    def extract_mesh(self, iso: float = 0.5, level: int | None = None, target_faces: int | None = None, path=None,
                     progress: bool = False):
        """The explicit route's triangles, with the texels' albedo as vertex colours (sRGB uint8).

        Decimated to `target_faces` and written to `path` (``.ply``, ``.obj``, ``.glb``, ``.off``,
        ``.stl``) when given: :func:`vtex.explicit.extract_mesh` of this shell.

        Parameters
        ----------
        iso : float, default 0.5
            The density of the surface, above 0.
        level : int, optional
            The texel level extracted (default: the finest).
        target_faces : int, optional
            Decimate to about this many faces (needs fast-simplification, ``vtex[mesh]``).
        path : str or os.PathLike, optional
            Also write the mesh there, atomically.
        progress : bool, default False
            Show a bar over the steps (iso-surfaces, cells, decimation, file).

        Returns
        -------
        trimesh.Trimesh
            The triangles in scene space, unmerged, with ``visual.vertex_colors``.

        Examples
        --------
        >>> import os, tempfile, trimesh, vtex
        >>> tex = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.4), 16, albedo=(1.0, 0.5, 0.0))
        >>> shell = vtex.Shell([vtex.deform.Affine.box([0, 0, 0], [2, 2, 2])], tex)
        >>> with tempfile.TemporaryDirectory() as d:
        ...     mesh = shell.extract_mesh(target_faces=400, path=os.path.join(d, "ball.ply"))
        ...     back = trimesh.load(os.path.join(d, "ball.ply"), process=False)
        >>> len(back.faces), back.visual.vertex_colors[0].tolist()  # sRGB of the linear (1, 0.5, 0)
        (400, [255, 188, 0, 255])
        """
        return explicit.extract_mesh(self, iso, level, target_faces, path, progress)

    def bake(self, resolution: int = 128, path=None, threads: int | None = None, interpolation: str = "trilinear",
             holds: str = "density", eye=None, filter: str = "point", sggx: bool = False, progress: bool = False):
        """The shell resampled on a scene-space grid: :func:`vtex.explicit.bake` of this shell.

        What the grid holds, `holds`, and how it reads the texels, `filter`, are explained there.

        Parameters
        ----------
        resolution : int, default 128
            Grid points along the longest side of the shell's bounding box (2 to 2048).
        path : str or os.PathLike, optional
            Also write the grid there (``.vti``, ``.vol`` or ``.vdb``).
        threads : int, optional
            Worker threads (default: all cores).
        interpolation : {"trilinear", "nearest"}, default "trilinear"
            How the texel is read between voxel centres.
        holds : {"density", "extinction", "isotropic"}, default "density"
            What the grid stores; ``"extinction"`` needs `eye`.
        eye : (3,) point, optional
            The camera position for ``holds="extinction"``.
        filter : {"point", "box", "transmittance"}, default "point"
            How the texel is read at the grid's scale.
        sggx : bool, default False
            Also bake the scene-space SGGX matrix at every point.
        progress : bool, default False
            Show a bar over the grid's points.

        Returns
        -------
        pyvista.ImageData
            Point data ``density``, ``albedo`` and ``cell`` (and ``sigma_t``, ``sggx`` as asked).

        Examples
        --------
        >>> import vtex
        >>> tex = vtex.Texel.from_grid([[[1.0]]])  # one full voxel
        >>> box = vtex.Shell([vtex.deform.Trilinear.box([0, 0, 0], [2, 1, 1])], tex)
        >>> grid = box.bake(resolution=9)
        >>> grid.dimensions, float(grid["density"].mean())
        ((9, 5, 5), 1.0)
        """
        return explicit.bake(self, resolution, path, threads, interpolation, holds, eye, filter, sggx, progress)

    def __repr__(self) -> str:
        """One line: cells by kind, texels, the material.

        Examples
        --------
        >>> import vtex
        >>> vtex.Shell([vtex.deform.Trilinear.box([0, 0, 0], [1, 1, 1])] * 2, vtex.Texel.from_grid([[[1.0]]]))
        vtex.Shell(2 cells (2 Trilinear), 1 texel, kappa=400, specular=0.3, shininess=32)
        """
        kinds: dict[str, int] = {}
        for T in self.deformations:
            kinds[type(T).__name__] = kinds.get(type(T).__name__, 0) + 1
        n, t = len(self.deformations), len(self.texels)
        scale = "" if self.density_scale is None else ", density_scale per cell"
        return (f"vtex.Shell({n} cell{'s' * (n != 1)} ({', '.join(f'{v} {k}' for k, v in kinds.items())}), "
                f"{t} texel{'s' * (t != 1)}, kappa={self.kappa:g}, specular={self.specular:g}, "
                f"shininess={self.shininess:g}{scale})")

    def base_mesh(self, color=(0.35, 0.25, 0.18), resolution: int = 4, **kw) -> Mesh:
        """The shell's base as an opaque :class:`~vtex.Mesh`: :func:`vtex.explicit.base_mesh` of this shell.

        Parameters
        ----------
        color : (3,) colour, default (0.35, 0.25, 0.18)
            The mesh's linear albedo.
        resolution : int, default 4
            Quads per side of each cell's base face (1 to 64); prisms use their base triangles.
        **kw
            ``specular`` and ``shininess`` of the :class:`~vtex.Mesh`.

        Returns
        -------
        Mesh
            Every cell's ``w = 0`` face.
        """
        return explicit.base_mesh(self, color, resolution, **kw)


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


def _add_comb(comb, wind: np.ndarray, shape) -> np.ndarray:
    """`comb` (None, a (3,) vector or per point) plus the per-point `wind`."""
    return wind if comb is None else np.broadcast_to(np.asarray(comb, np.float64), shape) + wind

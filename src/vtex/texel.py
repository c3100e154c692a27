"""Texels: sparse multiscale octrees over the unit cube of texel space.

Each node of the octree holds a density (the fraction of its volume filled by matter), a
unit normal in texel space (zero where the content has no preferred direction) and an albedo.
Inner nodes hold the filtered values of their children: the density mean, the
density-weighted normal and albedo means. Empty regions are pruned into one empty leaf, and
regions whose leaves all hold the same values collapse into one leaf.

Dense fields are indexed ``[i, j, k]`` with ``i`` along ``u``, ``j`` along ``v`` and ``k`` along
``w``; voxel ``(i, j, k)`` covers ``[i, i+1] x [j, j+1] x [k, k+1] / n``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import _octree, _vtexfile
from ._checks import as_array, as_colour, as_int, as_number
from ._io import atomic_write, check_writable
from ._meshio import texel_mesh
from ._octree import normalize
from ._progress import Stages
from ._voxelize import SparseFields, voxelize_mesh
from .implicit import Implicit

# sggx_* stay importable from here, where they were first defined
from .sggx import ISOTROPIC, is_sggx, sggx_from_normals, sggx_matrix, sggx_pack  # noqa: F401

__all__ = ["Texel", "SparseFields"]

_MAX_RESOLUTION = 512


@dataclass(frozen=True, eq=False)
class Texel:
    """A texel: a sparse multiscale octree of density, normal, reflectance ellipsoid and albedo.

    Build one with :meth:`from_grid`, :meth:`from_implicit`, :meth:`from_mesh` or
    :meth:`from_sparse`. Nodes are
    stored flat; the children of node ``n`` are the eight nodes ``child[n] + (x + 2 y + 4 z)``,
    and ``child[n] == -1`` marks a leaf. Node 0 is the root.

    The reflectance ellipsoid of a node (the paper's section 4) is stored as its SGGX matrix
    ``S`` (trace 1): the second moment ``E[n n^T]`` of the normals of the surface inside the
    node. The ellipsoid ``x^T Q x = 1`` with ``Q`` proportional to ``S`` has the same projected
    areas, ``sigma(w) = sqrt(w^T S w)``: a flat patch gives a flat disc along its normal, a round
    surface a round ellipsoid, fibres a long thin one along them. ``S`` filters linearly, so an
    inner node holds the density-weighted mean of its children's. :meth:`ellipsoids` gives
    axes and radii.

    The constructor checks the rules a ``.vtex`` file must keep (value ranges, the octree's
    consistency: :func:`vtex.fileformat.texel_problem`), so that every texel can be saved and
    read back. Arrays of other dtypes are converted to the stored ones (int32 ``child``, int8
    ``level_of``, float32 fields) as read-only copies; arrays of the stored dtypes are kept as
    given.

    Parameters
    ----------
    child : array_like of int, shape (M,)
        First child of each node (its eight children are consecutive), -1 for a leaf; stored int32.
    density : array_like of float, shape (M,)
        Fraction of each node's volume filled by matter, in ``[0, 1]``; stored float32.
    normal : array_like of float, shape (M, 3)
        Texel-space normal per node, unit or zero (no preferred direction).
    albedo : array_like of float, shape (M, 3)
        Linear RGB reflectance per node, non-negative.
    level_of : array_like of int, shape (M,)
        Depth of each node (root 0, the finest ``log2(resolution)``); stored int8.
    resolution : int
        Voxels per axis at the finest level, a power of two up to 512.
    metadata : dict, optional
        Plain-JSON notes (source, mode, scale, ...), saved with the texel; empty by default.
    sggx : array_like of float, shape (M, 6), optional
        SGGX matrices per node (trace 1, see :mod:`vtex.sggx`); by default ``n n^T`` of the normals
        (``I/3`` where the normal is zero).
    """

    child: np.ndarray    #: (M,) int32
    density: np.ndarray  #: (M,) float32
    normal: np.ndarray   #: (M, 3) float32, unit or zero
    albedo: np.ndarray   #: (M, 3) float32
    level_of: np.ndarray  #: (M,) int8, depth of each node (root 0)
    resolution: int      #: voxels per axis at the finest level
    metadata: dict = field(default_factory=dict, compare=False, repr=False)  #: source, mode, ...
    sggx: np.ndarray | None = None  #: (M, 6) float32 SGGX matrices (trace 1); from the normals if not given

    def __post_init__(self):
        for name, (dt, _) in _vtexfile.ARRAYS.items():
            value = getattr(self, name)
            if value is None:  # sggx: from the normals, once they are checked
                continue
            a = np.asarray(value)
            if a.dtype.kind not in ("iu" if np.dtype(dt).kind == "i" else "iuf"):
                kind = "integers" if np.dtype(dt).kind == "i" else "numbers"
                raise TypeError(f"Texel {name} must be an array of {kind}, got dtype {a.dtype}")
            if np.dtype(dt).kind == "i" and a.size and (a.min() < np.iinfo(dt).min or a.max() > np.iinfo(dt).max):
                raise ValueError(f"invalid texel: {name} values must fit {np.dtype(dt)}, got [{a.min()}, {a.max()}]")
            if a.dtype != np.dtype(dt):  # the stored precision, as a file holds it
                a = np.ascontiguousarray(a, dtype=dt)
                a.setflags(write=False)
            object.__setattr__(self, name, a)
        if self.sggx is None:
            s = sggx_from_normals(self.normal) if self.normal.ndim == 2 and self.normal.shape[-1] == 3 else \
                np.zeros((0, 6), np.float32)  # a wrong-shaped normal is refused just below
            s.setflags(write=False)
            object.__setattr__(self, "sggx", s)
        # One set of rules with the loader: a texel that exists can be saved and read back.
        problem = _vtexfile.texel_problem({name: getattr(self, name) for name in _vtexfile.ARRAYS}, self.resolution)
        if problem:
            raise ValueError(f"invalid texel: {problem}")

    # -- construction ---------------------------------------------------------------------
    @classmethod
    def from_grid(cls, density, normal=None, albedo=(0.8, 0.8, 0.8), tolerance: float = 1e-6, sggx=None) -> "Texel":
        """Build a texel from dense fields.

        Parameters
        ----------
        density : array_like, shape (n, n, n)
            Fraction of each voxel filled, in ``[0, 1]``; ``n`` a power of two up to 512.
        normal : array_like, shape (n, n, n, 3), optional
            Texel-space normals; by default the normalised negative density gradient.
        albedo : array_like, shape (n, n, n, 3) or (3,)
            Colour per voxel, or one colour.
        tolerance : float
            Largest spread of values inside a node that still collapses it into a leaf.
        sggx : array_like, shape (n, n, n, 6), optional
            SGGX matrices (``S_xx, S_yy, S_zz, S_xy, S_xz, S_yz``, trace 1) per voxel; by default
            ``n n^T`` of the normals (``I/3`` where there is none).

        Returns
        -------
        Texel
            The octree of the fields, with pruned empty regions and collapsed uniform ones.

        Examples
        --------
        >>> import numpy as np, vtex
        >>> d = np.zeros((8, 8, 8)); d[2:6, 2:6, 2:6] = 1
        >>> t = vtex.Texel.from_grid(d)
        >>> t.resolution, float(t.density[0])  # the root holds the mean density
        (8, 0.125)
        """
        d = np.asarray(density, dtype=np.float64)
        if d.ndim != 3 or len(set(d.shape)) != 1:
            raise ValueError(f"density must be a cube (n, n, n), got shape {d.shape}")
        n = d.shape[0]
        if n < 1 or n > _MAX_RESOLUTION or n & (n - 1):
            raise ValueError(f"density must have a power-of-two size between 1 and {_MAX_RESOLUTION}, got {n}; "
                             "pad the grid with zeros to the next power of two")
        d = as_array(d, "density", (n, n, n))
        if d.min() < 0 or d.max() > 1:
            raise ValueError(f"density must lie in [0, 1], got values in [{d.min():g}, {d.max():g}]")
        # Per-voxel fields are kept in float32, the stored precision: half the memory of float64.
        if normal is None:
            g = np.stack(np.gradient(d), axis=-1) if n > 1 else np.zeros((n, n, n, 3))
            nrm = normalize(-g.astype(np.float32))
        else:
            nrm = normalize(as_array(normal, "normal", (n, n, n, 3), np.float32))
        a = np.asarray(albedo, dtype=np.float32)
        if a.shape == (3,):
            a = np.broadcast_to(a, (n, n, n, 3))
        a = as_array(a, "albedo", (n, n, n, 3), np.float32)
        if a.min() < 0:
            raise ValueError(f"albedo must be non-negative, got a minimum of {a.min():g}")
        tolerance = as_number(tolerance, "tolerance", low=0)
        if sggx is None:
            S = sggx_from_normals(nrm)
        else:
            S = as_array(sggx, "sggx", (n, n, n, 6), np.float32)
            if not is_sggx(S):
                raise ValueError("sggx must hold positive semi-definite matrices of trace 1 "
                                 "(normalise them by their trace)")
        # Voxels equal to empty or full matter with the first voxel's albedo need no statistics.
        bg = a[0, 0, 0]
        plain = np.all(nrm == 0, axis=-1) & np.all(a == bg, axis=-1) & np.all(S == ISOTROPIC, axis=-1)
        cls_grid = np.full((n, n, n), 2, np.uint8)
        cls_grid[plain & (d == 0)] = 0
        cls_grid[plain & (d == 1)] = 1
        index = np.flatnonzero(cls_grid == 2)
        return cls.from_sparse(SparseFields(cls_grid, index, d.reshape(-1)[index], nrm.reshape(-1, 3)[index],
                                            a.reshape(-1, 3)[index], S.reshape(-1, 6)[index], bg), tolerance)

    @classmethod
    def from_implicit(cls, shape: Implicit, resolution: int = 64, albedo=None, progress: bool = False) -> "Texel":
        """Voxelize an implicit shape over the unit cube.

        Density is the antialiased coverage ``clip(1/2 - f / h, 0, 1)`` of each voxel (``h`` the
        voxel size, exact for a plane through the voxel along an axis), normals are the
        normalised gradient of ``f``, and the albedo is the shape's own unless given. The
        shape is sampled slab by slab (about 2M points at a time); ``progress`` shows a bar.

        Parameters
        ----------
        shape : Implicit or callable
            A signed distance over texel space (a plain callable ``f(points (N, 3)) -> (N,)`` is wrapped
            in :class:`vtex.implicit.Implicit`); its distances must be finite.
        resolution : int, default 64
            Voxels per axis, a power of two up to 512.
        albedo : array_like, shape (3,), optional
            One linear RGB colour for the whole texel, instead of the shape's own.
        progress : bool, default False
            Show progress bars (voxelization slabs, octree build).

        Returns
        -------
        Texel
            The voxelized shape (voxels farther than two voxels from the surface carry no normal).

        Examples
        --------
        >>> import vtex
        >>> ball = vtex.implicit.sphere([0.5, 0.5, 0.5], 0.3)
        >>> t = vtex.Texel.from_implicit(ball, resolution=32)
        >>> round(float(t.density[0]), 2)  # the sphere's volume, 4/3 pi 0.3^3
        0.11
        """
        if not isinstance(shape, Implicit):
            if callable(shape):
                shape = Implicit(shape)
            else:
                raise TypeError(f"shape must be a vtex.implicit.Implicit or a callable, got {type(shape).__name__}")
        n = as_int(resolution, "resolution", 1, _MAX_RESOLUTION)
        if n & (n - 1):
            raise ValueError(f"resolution must be a power of two, got {n}")
        fixed = None if albedo is None else as_colour(albedo, "albedo")
        h = 1.0 / n
        c = (np.arange(n) + 0.5) * h
        background = np.array([0.8, 0.8, 0.8]) if fixed is None else fixed  # the colour away from the surface
        # Sparse as it goes: voxels near the surface keep their fields, the others are only
        # empty (0) or full (1) in the class grid, so memory follows the surface.
        classes = np.empty((n, n, n), np.uint8)
        index, density, normal, colour = [], [], [], []
        slab = max(1, 2**21 // (n * n))  # voxels of about 2M points at a time: bounded memory
        starts = range(0, n, slab)
        if progress:
            from tqdm import tqdm
            starts = tqdm(starts, desc="voxelize", unit="slab", leave=False)
        for i0 in starts:
            i1 = min(n, i0 + slab)
            P = np.stack(np.meshgrid(c[i0:i1], c, c, indexing="ij"), -1).reshape(-1, 3)
            f = shape(P)  # one distance per point (checked by Implicit)
            if not np.all(np.isfinite(f)):
                raise ValueError(f"the shape returned non-finite distances at {np.count_nonzero(~np.isfinite(f))} "
                                 "points; distances must be finite")
            d = np.clip(0.5 - f / h, 0, 1)
            near = np.flatnonzero(np.abs(f) < 2 * h)  # normals and colours matter only near the surface
            cls_slab = (d >= 1).astype(np.uint8)
            cls_slab[near] = 2
            classes[i0:i1] = cls_slab.reshape(i1 - i0, n, n)
            q = P[near]
            nrm = normalize(shape.gradient(q, h=0.25 * h))
            cl = shape.albedo(q) if fixed is None else np.broadcast_to(fixed, q.shape)
            index.append(near + i0 * n * n)
            density.append(d[near])
            normal.append(nrm)
            colour.append(cl)
        nrm = np.concatenate(normal)
        return cls.from_sparse(SparseFields(classes, np.concatenate(index), np.concatenate(density), nrm,
                                            np.concatenate(colour), sggx_from_normals(nrm), background),
                               progress=progress)

    @classmethod
    def from_mesh(cls, mesh, resolution: int = 128, mode: str = "auto", bounds=None, keep_aspect: bool = True,
                  thickness: float | None = None, albedo=(0.8, 0.8, 0.8), subsamples: int = 4, seed: int = 0,
                  progress: bool = False) -> "Texel":
        """Voxelize a mesh (a `trimesh.Trimesh` or a file trimesh reads) into a texel.

        Parameters
        ----------
        mesh : trimesh.Trimesh or path
            OBJ, PLY, STL, OFF, GLB/glTF...; scenes are flattened into one mesh.
        resolution : int
            Voxels per axis, a power of two up to 512.
        mode : {"auto", "volume", "surface"}
            ``"volume"``: the fraction of each voxel inside the mesh (exact along ``w`` on
            ``subsamples^2`` columns per voxel; libigl's winding number where a column passes
            through a hole), for closed meshes. ``"surface"``: the
            surface area inside each voxel times `thickness`, for open sheets. ``"auto"``:
            volume when the mesh is watertight. The mode used is in ``metadata["mode"]``.
        bounds : (2, 3) array, optional
            The box of mesh space mapped onto the texel; by default the mesh keeps its aspect,
            centred in ``u, v`` and resting on ``w = 0``.
        keep_aspect : bool
            With `bounds`, scale the three axes alike.
        thickness : float, optional
            Sheet thickness in texel units for ``"surface"`` (default: one voxel). The sheet is
            not spread over neighbouring voxels: a voxel whose share exceeds 1 saturates.
        albedo : (3,) colour
            Used where the mesh has no colours of its own.
        subsamples, seed : int
            Columns per voxel along ``u`` and ``v`` (volume mode); seed of the surface sampling.
        progress : bool
            Show a progress bar.

        Returns
        -------
        Texel
            The voxelized mesh; ``metadata`` records ``source``, ``mode``, and the ``scale`` and
            ``offset`` that map mesh space into texel space.

        Examples
        --------
        >>> import numpy as np, trimesh, vtex
        >>> ball = trimesh.creation.icosphere(subdivisions=4)
        >>> t = vtex.Texel.from_mesh(ball, resolution=32)
        >>> t.metadata["mode"], bool(abs(t.density[0] - np.pi / 6) < 0.01)  # a ball of diameter 1
        ('volume', True)
        """
        f = voxelize_mesh(mesh, resolution, mode, bounds, keep_aspect, thickness, albedo, subsamples, seed, progress)
        texel = cls.from_sparse(f, progress=progress)
        texel.metadata.update(source=str(mesh) if isinstance(mesh, (str, Path)) else "mesh", mode=f.mode,
                              scale=f.scale.tolist(), offset=f.offset.tolist())
        return texel

    @classmethod
    def from_sparse(cls, sparse: SparseFields, tolerance: float = 1e-6, progress: bool = False) -> "Texel":
        """Build a texel from the sparse fields of its finest level, bottom-up.

        What every other constructor ends in: memory follows the voxels listed, not the volume
        (see :mod:`vtex._octree`).

        Parameters
        ----------
        sparse : SparseFields
            A class grid (0 empty, 1 full matter: both with the albedo ``background``, no normal
            and the isotropic SGGX matrix) and the density, normal, albedo and SGGX matrix of
            each class-2 voxel (``index``); what :func:`vtex.author.voxelize_mesh` returns, or
            any tuple of its first seven fields. Its values are checked as the constructor
            checks every node.
        tolerance : float
            Largest spread of values inside a node that still collapses it into a leaf.
        progress : bool
            Show a bar while the octree is built (seconds at 256^3 and above).

        Returns
        -------
        Texel
            The octree built bottom-up from the listed voxels.

        Examples
        --------
        >>> import numpy as np, vtex
        >>> from vtex.texel import SparseFields
        >>> classes = np.zeros((4, 4, 4), np.uint8)
        >>> classes[:, :, 0] = 1                    # a full floor
        >>> classes[1, 2, 1] = 2                    # and one voxel on it, half full, facing w
        >>> index = np.flatnonzero(classes == 2)
        >>> t = vtex.Texel.from_sparse(SparseFields(classes, index, [0.5], [[0, 0, 1.0]], [[0.9, 0.2, 0.1]],
        ...                                         [[0, 0, 1.0, 0, 0, 0]], (0.8, 0.8, 0.8)))
        >>> float(t.density[0]) * 4 ** 3            # 16 full voxels and a half
        16.5
        """
        classes, index, density, normal, albedo, sggx, background = tuple(sparse)[:7]
        classes = np.asarray(classes)
        n = classes.shape[0] if classes.ndim == 3 else 0
        if classes.dtype != np.uint8 or classes.shape != (n, n, n) or n < 1 or n > _MAX_RESOLUTION or n & (n - 1):
            raise ValueError(f"classes must be a uint8 cube (n, n, n), n a power of two up to {_MAX_RESOLUTION}, "
                             f"got dtype {classes.dtype} and shape {classes.shape}")
        index = np.asarray(index)
        if index.ndim != 1 or index.dtype.kind not in "iu":
            raise ValueError(f"index must be a 1-d array of integers, got dtype {index.dtype} and shape {index.shape}")
        m = len(index)
        fields = np.concatenate([as_array(density, "density", (m,))[:, None], as_array(normal, "normal", (m, 3)),
                                 as_array(albedo, "albedo", (m, 3)), as_array(sggx, "sggx", (m, 6))], axis=1)
        if m and (index[0] < 0 or index[-1] >= n ** 3 or np.any(np.diff(index) <= 0)) or classes.max() > 2 or \
                np.count_nonzero(classes == 2) != m or not np.all(classes.flat[index] == 2):
            raise ValueError("index must list the class-2 voxels of classes, flat (C order) and increasing, and "
                             "classes hold only 0, 1 and 2")
        background = as_colour(background, "background")
        tolerance = as_number(tolerance, "tolerance", low=0)
        constants = np.stack([_octree.constant_fields(0, background), _octree.constant_fields(1, background)])
        bar = Stages("texel", ["octree"], progress)
        bar.next(f"octree build, {n}^3")
        try:
            a = _octree.build(classes, index, fields, constants, tolerance)
        finally:
            bar.close()
        return cls(a["child"], a["density"], a["normal"], a["albedo"], a["level_of"], n, sggx=a["sggx"])

    # -- files ----------------------------------------------------------------------------
    def save(self, path, level: int | None = None) -> Path:
        """Write the texel by `path`'s extension, atomically.

        ``.vtex`` holds the whole octree (see :mod:`vtex.fileformat`); ``.vdb`` OpenVDB grids of level
        `level` (default the finest: ``density``, ``albedo``, ``normal``, ``sggx_diag``,
        ``sggx_offdiag``, in texel space); ``.vol`` Mitsuba 3 grids and a scene snippet beside it; see
        :mod:`vtex.volumes`.

        Parameters
        ----------
        path : str or os.PathLike
            The file to write; its extension (``.vtex``, ``.vdb`` or ``.vol``) picks the format.
        level : int, optional
            The level written to ``.vdb`` and ``.vol`` files (0 to :attr:`levels`); not for ``.vtex``.

        Returns
        -------
        pathlib.Path
            The file written (for ``.vol``, the density grid; the other grids lie beside it).

        Examples
        --------
        >>> import tempfile, os, vtex
        >>> t = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.3), 16)
        >>> with tempfile.TemporaryDirectory() as d:
        ...     _ = t.save(os.path.join(d, "ball.vtex")), t.save(os.path.join(d, "ball.vol"))
        ...     print(vtex.Texel.load(os.path.join(d, "ball.vtex")) == t, sorted(os.listdir(d)))
        True ['ball.albedo.vol', 'ball.sggx.vol', 'ball.vol', 'ball.vtex', 'ball.xml']
        """
        ext = Path(path).suffix.lower()
        if ext in (".vdb", ".vol"):
            from . import volumes
            _vtexfile.check_texel(self)
            return volumes.save_texel(self, check_writable(path), level)[0]
        if level is not None:
            raise ValueError(f"level is for .vdb and .vol files; a .vtex file holds every level (got {path})")
        if ext != ".vtex":
            raise ValueError(f"cannot write {path}: unknown texel file type {ext!r}; use .vtex, .vdb or .vol "
                             "(.vti: save_vti)")
        return _vtexfile.save_texel(self, path)

    @classmethod
    def from_vdb(cls, path, grid: str = "density", resolution: int | None = None,
                 backend: str | None = None) -> "Texel":
        """A texel from an OpenVDB file: a fog volume or a level set made by another tool.

        The float grid `grid` becomes the density: a fog volume's values (divided by their
        maximum when it is above 1, recorded in ``metadata["density_divided_by"]``), or a level
        set's coverage ``clip(1/2 - phi / h, 0, 1)`` (``h`` the voxel size). Its active box is
        fitted into the texel cube keeping its aspect, centred in ``u, v`` and resting on
        ``w = 0`` (as :meth:`from_mesh` places a mesh), at `resolution` voxels a side (default:
        the power of two that holds the box without shrinking it); a file vtex wrote comes back
        voxel for voxel. Albedo from a vec3 grid ``albedo`` (or ``Cd``, Houdini's colour) when
        there is one; normals and SGGX as :meth:`from_grid` makes them (the gradient), or the
        file's own ``normal``/``sggx_*`` grids when it is vtex's and not resampled.

        Parameters
        ----------
        path : str or os.PathLike
            The ``.vdb`` file.
        grid : str, default "density"
            The float grid to read as density.
        resolution : int, optional
            Voxels a side (a power of two up to 512).
        backend : {"openvdb", "tinyvdb"}, optional
            The library that reads the file (:func:`vtex.volumes.read_vdb`).

        Returns
        -------
        Texel
            The texel; ``metadata`` records where it came from and how it was scaled.

        Examples
        --------
        >>> import os, tempfile, vtex
        >>> vdb = os.path.join(tempfile.mkdtemp(), "ball.vdb")
        >>> t = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.3), 16)
        >>> if vtex.volumes.vdb_backends()["openvdb"]:  # writing needs OpenVDB
        ...     _ = t.save(vdb)
        ...     back = vtex.Texel.from_vdb(vdb)
        ...     assert back.resolution == 16 and abs(float(back.density[0] - t.density[0])) < 1e-6
        """
        from . import volumes

        got = volumes.texel_fields_from_vdb(path, grid, resolution, backend)
        f = got["fields"]
        density = f["density"]
        filled = density > 0
        albedo = f.get("albedo")
        if albedo is None:
            albedo = (0.8, 0.8, 0.8)
        else:
            albedo = np.where(filled[..., None] & (albedo.max(-1, keepdims=True) > 0), albedo, 0.8)
        normal = f.get("normal")
        if normal is not None:
            norm = np.linalg.norm(normal, axis=-1, keepdims=True)
            normal = np.where(norm > 0, normal / np.where(norm > 0, norm, 1), 0)
        sggx = f.get("sggx")
        if sggx is not None:
            sggx = np.where(filled[..., None] & (sggx[..., :3].sum(-1, keepdims=True) > 0), sggx, ISOTROPIC)
        texel = cls.from_grid(density, normal=normal, albedo=albedo, sggx=sggx)
        texel.metadata.update(got["metadata"])
        return texel

    @classmethod
    def load(cls, path) -> "Texel":
        """Read a ``.vtex`` file, validated.

        Parameters
        ----------
        path : str or os.PathLike
            A ``.vtex`` file (:mod:`vtex.fileformat`).

        Returns
        -------
        Texel
            The texel as saved.

        Raises
        ------
        vtex.fileformat.TexelFileError
            When the file is not a valid ``.vtex`` file.
        """
        return _vtexfile.load(path, cls)

    def __eq__(self, other) -> bool:
        if not isinstance(other, Texel):
            return NotImplemented
        return self.resolution == other.resolution and all(
            np.array_equal(getattr(self, k), getattr(other, k)) for k in ("child", "density", "normal", "albedo",
                                                                           "level_of", "sggx"))

    __hash__ = None

    # -- queries --------------------------------------------------------------------------
    @property
    def levels(self) -> int:
        """Number of levels below the root (``log2(resolution)``)."""
        return int(np.log2(self.resolution))

    def level(self, k: int) -> dict[str, np.ndarray]:
        """Dense fields of level ``k`` (``2^k`` voxels per axis): density, normal, albedo, sggx.

        Where the octree stops above level ``k`` (a pruned or collapsed node), its value fills
        the region it covers.

        Parameters
        ----------
        k : int
            The level, 0 (the root: one voxel) to :attr:`levels`.

        Returns
        -------
        dict of str to numpy.ndarray
            ``density`` (r, r, r), ``normal`` (r, r, r, 3), ``albedo`` (r, r, r, 3) and ``sggx``
            (r, r, r, 6), float32, ``r = 2^k``, indexed ``[i, j, k]`` along ``u, v, w``.
        """
        k = as_int(k, "k", 0, self.levels)
        r = 2 ** k
        out = {"density": np.zeros((r, r, r), np.float32), "normal": np.zeros((r, r, r, 3), np.float32),
               "albedo": np.zeros((r, r, r, 3), np.float32), "sggx": np.zeros((r, r, r, 6), np.float32)}
        # Level by level, vectorised: the nodes of a level with their integer corners; those that
        # stop there (leaves, or level k) fill the block they cover, the others open their children.
        node, corner = np.zeros(1, np.int64), np.zeros((1, 3), np.int64)
        bits = np.array([[b & 1, b >> 1 & 1, b >> 2 & 1] for b in range(8)], np.int64)
        for lv in range(k + 1):
            stop = np.ones(len(node), bool) if lv == k else self.child[node] < 0
            if stop.any():
                s = 2 ** (k - lv)
                g = np.arange(s)
                block = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
                at = (corner[stop][:, None] * s + block[None]).reshape(-1, 3)
                src = np.repeat(node[stop], len(block))
                for name in out:
                    out[name][at[:, 0], at[:, 1], at[:, 2]] = getattr(self, name)[src]
            node, corner = node[~stop], corner[~stop]
            if not len(node):
                break
            node = (self.child[node][:, None] + np.arange(8)[None]).ravel()
            corner = (2 * corner[:, None] + bits[None]).reshape(-1, 3)
        return out

    def ellipsoids(self, k: int | None = None) -> dict[str, np.ndarray]:
        """The reflectance ellipsoids of level ``k``, from the SGGX matrices.

        Returns ``axes`` (r, r, r, 3, 3), each row a unit axis, and ``radii`` (r, r, r, 3),
        scaled so that the largest is 1: the ellipsoid ``x^T Q x = 1`` with ``Q ~ S`` has radii
        ``1 / sqrt(lambda_i)`` for the eigenvalues ``lambda_i`` of ``S`` (clamped at 1e-3 of the
        trace, so that a flat disc has a thickness ratio of about 0.03).

        Parameters
        ----------
        k : int, optional
            The level; the finest by default.

        Returns
        -------
        dict of str to numpy.ndarray
            ``axes`` (r, r, r, 3, 3), each row a unit axis, shortest first, and ``radii`` (r, r, r, 3),
            ascending, scaled so that the largest is 1: the ellipsoid ``x^T Q x = 1`` with ``Q ~ S``
            has radii ``1 / sqrt(lambda_i)`` for the eigenvalues ``lambda_i`` of ``S`` (clamped at 1e-3
            of the trace, so that a flat disc has a thickness ratio of about 0.03). float32.

        Examples
        --------
        >>> import numpy as np, vtex
        >>> d = np.zeros((4, 4, 4)); d[:, :, 1] = 1  # a horizontal sheet
        >>> e = vtex.Texel.from_grid(d, normal=np.broadcast_to([0, 0, 1.0], (4, 4, 4, 3))).ellipsoids()
        >>> np.abs(e["axes"][0, 0, 1, 0]).round(3), e["radii"][0, 0, 1].round(3)  # thin along w
        (array([0., 0., 1.], dtype=float32), array([0.032, 1.   , 1.   ], dtype=float32))
        """
        k = self.levels if k is None else k
        S = sggx_matrix(self.level(k)["sggx"]).astype(np.float64)
        lam, vec = np.linalg.eigh(S)  # ascending eigenvalues, columns are eigenvectors
        lam = np.maximum(lam, 1e-3 * np.maximum(np.trace(S, axis1=-2, axis2=-1), 1e-30)[..., None])
        radii = 1 / np.sqrt(lam)
        radii /= radii.max(axis=-1, keepdims=True)
        order = np.argsort(radii, axis=-1)  # shortest axis first
        radii = np.take_along_axis(radii, order, -1)
        axes = np.take_along_axis(np.swapaxes(vec, -1, -2), order[..., None], -2)
        return {"axes": axes.astype(np.float32), "radii": radii.astype(np.float32)}

    def to_pyvista(self, k: int | None = None):
        """Level ``k`` as a `pyvista.ImageData` over the unit cube.

        The image has cell data ``density``, ``normal``, ``albedo`` and ``sggx``; it needs pyvista
        (``pip install vtex[viz]``).

        Parameters
        ----------
        k : int, optional
            The level; the finest by default.

        Returns
        -------
        pyvista.ImageData
            ``(2^k + 1)^3`` points spaced ``1 / 2^k`` from the origin, one cell per voxel.

        Examples
        --------
        >>> import vtex
        >>> t = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.3), 8)
        >>> grid = t.to_pyvista()
        >>> grid.n_cells, sorted(grid.cell_data.keys())
        (512, ['albedo', 'density', 'normal', 'sggx'])
        """
        try:
            import pyvista as pv
        except ImportError as exc:
            raise ImportError("exporting texels to VTK needs pyvista: pip install 'vtex[viz]'") from exc
        k = self.levels if k is None else as_int(k, "k", 0, self.levels)
        f = self.level(k)
        r = 2 ** k
        grid = pv.ImageData(dimensions=(r + 1,) * 3, spacing=(1 / r,) * 3, origin=(0, 0, 0))
        for name, a in f.items():  # VTK cells run x fastest: Fortran order of our [i, j, k] arrays
            grid.cell_data[name] = a.reshape(r ** 3, -1, order="F").squeeze() if a.ndim == 3 else \
                a.reshape(r ** 3, a.shape[-1], order="F")
        return grid

    def save_vti(self, path, k: int | None = None) -> Path:
        """Write level ``k`` as a VTK image file (``.vti``) for ParaView, atomically.

        Parameters
        ----------
        path : str or os.PathLike
            The file to write, ending in ``.vti``.
        k : int, optional
            The level; the finest by default.

        Returns
        -------
        pathlib.Path
            `path`.
        """
        path = check_writable(path)
        if path.suffix.lower() != ".vti":
            raise ValueError(f"the VTK image file must end in .vti, got {path}")
        grid = self.to_pyvista(k)
        atomic_write(path, grid.save, suffix=".vti")  # VTK picks the writer by extension
        return path

    def extract_mesh(self, iso: float = 0.5, level: int | None = None, target_faces: int | None = None, path=None):
        """The iso-surface ``density = iso`` in texel space, with the albedo as vertex colours.

        The mesh lies in the unit cube, coloured sRGB uint8, decimated to `target_faces` and written to
        `path` (``.ply``, ``.obj``, ``.glb``, ``.off``, ``.stl``) when given. The arguments and the
        colours are those of :func:`vtex.explicit.extract_mesh` (the albedo read as
        :func:`vtex.explicit.albedo_at` reads it, sRGB-encoded); the surface is padded by empty voxels,
        so it closes at the cube's faces, up to half a voxel outside them.

        Parameters
        ----------
        iso : float, default 0.5
            The density of the surface, above 0.
        level : int, optional
            The level extracted (default: the finest; coarser levels give fewer triangles).
        target_faces : int, optional
            Decimate to about this many faces (needs fast-simplification, ``vtex[mesh]``).
        path : str or os.PathLike, optional
            Also write the mesh there, atomically, in the format of its extension.

        Returns
        -------
        trimesh.Trimesh
            The surface, with ``visual.vertex_colors`` (V, 4) uint8.

        Examples
        --------
        >>> import vtex
        >>> t = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.3), 16, albedo=(0.2159,) * 3)
        >>> m = t.extract_mesh()
        >>> bool(m.is_watertight), m.visual.vertex_colors[0].tolist()
        (True, [128, 128, 128, 255])
        """
        return texel_mesh(self, iso, level, target_faces, path)

    def stats(self) -> dict:
        """Node count, bytes used and the ratio to a dense grid at full resolution.

        Returns
        -------
        dict
            ``nodes`` and ``leaves`` (counts), ``bytes`` (the arrays' size), ``dense_bytes`` (a dense
            grid of the same fields at full resolution), ``ratio`` (``bytes / dense_bytes``) and
            ``resolution``.
        """
        nbytes = sum(a.nbytes for a in (self.child, self.density, self.normal, self.albedo, self.sggx))
        dense = self.resolution ** 3 * (4 + 12 + 12 + 24)
        return {"nodes": int(len(self.child)), "leaves": int(np.count_nonzero(self.child < 0)),
                "bytes": int(nbytes), "dense_bytes": int(dense), "ratio": nbytes / dense,
                "resolution": self.resolution}

    def __repr__(self) -> str:
        s = self.stats()
        return f"vtex.Texel(resolution={self.resolution}, nodes={s['nodes']}, {s['ratio']:.1%} of dense)"

"""Authoring tools built on the texel's public API: texels from meshes and from fibres.

- **Meshes**: :func:`mesh_boolean` (union, intersection, difference of closed meshes, through
  manifold3d). The voxelizer behind :meth:`vtex.Texel.from_mesh` lives in
  :mod:`vtex._voxelize` and is importable from here: :func:`load_mesh` (trimesh, scenes
  flattened, degenerate faces dropped), :func:`fit_to_texel` (the mesh's box into the unit
  cube, resting on ``w = 0``) and :func:`voxelize_mesh`, which returns the sparse fields
  (:class:`SparseFields`) that :meth:`vtex.Texel.from_sparse` builds. ``mode="volume"``
  measures each voxel's inside fraction exactly along ``w`` (the core sorts the surface's
  crossings of ``subsamples²`` columns per voxel and integrates where the winding number is
  non-zero; libigl's winding number decides only the columns that do not close, through
  holes); ``mode="surface"`` the area of an open sheet in each voxel times a thickness, from
  jittered stratified samples; ``"auto"`` picks volume for watertight meshes. Normals, SGGX
  matrices and albedo come from samples of the surface.
- **Fibres**: :func:`tuft` (strands rooted in a disc), :func:`clump` (several tufts),
  :func:`pelt` (a tileable pelt: roots over the whole periodic tile from :func:`blue_noise`,
  lean, droop, curl and clumping), and :func:`strands`, which voxelizes any polylines as
  cylinders: density the fibre volume per voxel, an SGGX needle along the tangents, no
  normal, albedo from root to tip, the curves wrapped through the side walls (texel space is
  periodic in ``u``, ``v``).

Examples
--------
>>> import trimesh, vtex
>>> from vtex.author import mesh_boolean, pelt, strands
>>> ring = mesh_boolean(trimesh.creation.cylinder(0.5, 0.2), trimesh.creation.cylinder(0.3, 0.4), "difference")
>>> vtex.Texel.from_mesh(ring, resolution=16).metadata["mode"]
'volume'
>>> strands(pelt(count=50, seed=1), resolution=16).resolution
16
"""

from __future__ import annotations

import numpy as np

from ._checks import as_array, as_colour, as_int, as_number
from ._limits import check_memory
from ._progress import Stages
from ._voxelize import MODES, SparseFields, fit_to_texel, load_mesh, voxelize_mesh  # noqa: F401 (re-exported)
from .sggx import sggx_pack
from .texel import Texel

__all__ = ["load_mesh", "fit_to_texel", "voxelize_mesh", "SparseFields", "mesh_boolean", "tuft", "clump",
           "blue_noise", "pelt", "strands"]

_BOOLEANS = {"union": "__add__", "intersection": "__xor__", "difference": "__sub__"}


def mesh_boolean(a, b, op: str):
    """The union, intersection or difference of two closed meshes, through manifold3d.

    Parameters
    ----------
    a, b : trimesh.Trimesh or path
        Closed (manifold) meshes.
    op : {"union", "intersection", "difference"}
        ``difference`` is ``a - b``.

    Returns
    -------
    trimesh.Trimesh
        Closed, ready for ``Texel.from_mesh(..., mode="volume")``.

    Examples
    --------
    >>> import trimesh
    >>> from vtex.author import mesh_boolean
    >>> cube = trimesh.creation.box(extents=[1, 1, 1])
    >>> ball = trimesh.creation.icosphere(subdivisions=3, radius=0.6)
    >>> round(float(mesh_boolean(cube, ball, "difference").volume), 2)  # the corners the ball leaves
    0.21
    """
    import manifold3d
    import trimesh

    if op not in _BOOLEANS:
        raise ValueError(f"op must be one of {sorted(_BOOLEANS)}, got {op!r}")

    def to_manifold(mesh, name):
        m = load_mesh(mesh)
        how = "watertight inputs (trimesh's mesh.is_watertight tells; mesh.fill_holes() may close small holes)"
        try:
            result = manifold3d.Manifold(manifold3d.Mesh(vert_properties=np.asarray(m.vertices, np.float32),
                                                         tri_verts=np.asarray(m.faces, np.uint32)))
        except Exception as error:  # manifold3d >= 4 raises from the constructor; earlier releases set status()
            raise ValueError(f"{name} is not a closed manifold mesh ({error}); mesh booleans need {how}") from None
        if result.status() != manifold3d.Error.NoError:
            raise ValueError(f"{name} is not a closed manifold mesh ({result.status().name}); mesh booleans need {how}")
        return result

    out = getattr(to_manifold(a, "a"), _BOOLEANS[op])(to_manifold(b, "b")).to_mesh()
    return trimesh.Trimesh(np.asarray(out.vert_properties[:, :3], np.float64), np.asarray(out.tri_verts, np.int64))


# -- fibres ---------------------------------------------------------------------------------

def tuft(count: int = 150, seed: int = 0, center=(0.5, 0.5), spread: float = 0.2, height: float = 0.85,
         lean: float = 0.25, droop: float = 0.15, curl: float = 0.0, segments: int = 24) -> list[np.ndarray]:
    """Polylines of a tuft of hair or grass in texel space.

    Each strand leans outwards by up to `lean` (radians, seeded), droops by `droop` towards its
    tip (a quadratic sag along its lean) and, with `curl` > 0, winds around its own axis (turns
    per strand). Returns a list of ``(segments + 1, 3)`` arrays.

    `count` strands are rooted in a disc of radius `spread` about `center` on ``w = 0``, growing up
    to about `height`.

    Parameters
    ----------
    count : int, default 150
        Strands, 1 to 1000000.
    seed : int, default 0
        Seed of the roots, tilts and lengths.
    center : (float, float), default (0.5, 0.5)
        The tuft's centre in ``(u, v)``.
    spread : float, default 0.2
        Radius of the root disc, in texel units.
    height : float, default 0.85
        Strand length, in texel units (each strand 0.8 to 1 times it).
    lean : float, default 0.25
        Largest outward tilt from ``w``, in radians.
    droop : float, default 0.15
        Sag towards the tip, as a fraction of the length.
    curl : float, default 0.0
        Turns of a helix about the strand's axis (0: straight).
    segments : int, default 24
        Segments per polyline.

    Returns
    -------
    list of numpy.ndarray, shape (segments + 1, 3)
        One polyline per strand, its root first.

    Examples
    --------
    >>> from vtex.author import tuft
    >>> curves = tuft(count=3, seed=1)
    >>> len(curves), curves[0].shape, bool(curves[0][0, 2] == 0.0)
    (3, (25, 3), True)
    """
    count = as_int(count, "count", 1, 1_000_000)
    segments = as_int(segments, "segments", 1, 10_000)
    c = as_array(center, "center", (2,))
    spread, height = as_number(spread, "spread", low=0), as_number(height, "height", low=0, low_open=True)
    lean, droop, curl = as_number(lean, "lean", low=0), as_number(droop, "droop"), as_number(curl, "curl", low=0)
    rng = np.random.default_rng(seed)
    r = spread * np.sqrt(rng.uniform(0, 1, count))
    phi = rng.uniform(0, 2 * np.pi, count)
    roots = np.column_stack([c[0] + r * np.cos(phi), c[1] + r * np.sin(phi), np.zeros(count)])
    tilt = lean * np.sqrt(rng.uniform(0, 1, count))
    away = phi + rng.normal(0, 0.3, count)  # lean roughly away from the tuft's centre
    length = height * rng.uniform(0.8, 1.0, count)
    s = np.linspace(0, 1, segments + 1)
    curves = []
    for i in range(count):
        d = np.array([np.sin(tilt[i]) * np.cos(away[i]), np.sin(tilt[i]) * np.sin(away[i]), np.cos(tilt[i])])
        side = np.array([np.cos(away[i]), np.sin(away[i]), 0.0])
        p = roots[i] + length[i] * (s[:, None] * d[None] + droop * (s ** 2)[:, None] * (side - [0, 0, 1])[None])
        if curl > 0:
            a = 2 * np.pi * curl * s + rng.uniform(0, 2 * np.pi)
            u = np.cross(d, [0.0, 0.0, 1.0]) if abs(d[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
            u /= np.linalg.norm(u)
            v = np.cross(d, u)
            p += 0.03 * length[i] * s[:, None] * (np.cos(a)[:, None] * u + np.sin(a)[:, None] * v)
        curves.append(p)
    return curves


def clump(tufts: int = 5, count: int = 60, seed: int = 0, spread: float = 0.35, **tuft_options) -> list[np.ndarray]:
    """Polylines of a clump: `tufts` seeded tufts of `count` strands each.

    Their centres spread over a disc of radius `spread` about the texel's centre.

    Parameters
    ----------
    tufts : int, default 5
        Tufts, 1 to 10000.
    count : int, default 60
        Strands per tuft.
    seed : int, default 0
        Seed of the centres and of each tuft.
    spread : float, default 0.35
        Radius of the disc of tuft centres, in texel units.
    **tuft_options
        Other keywords of :func:`tuft` (``spread`` of each tuft defaults to 0.08, its ``height`` to
        a seeded 0.7 to 0.95); not ``count``, ``seed`` or ``center``.

    Returns
    -------
    list of numpy.ndarray
        ``tufts * count`` polylines.

    Examples
    --------
    >>> from vtex.author import clump
    >>> len(clump(tufts=3, count=10, seed=4))
    30
    """
    clash = {"count", "seed", "center"} & set(tuft_options)
    if clash:
        raise TypeError(f"clump sets {sorted(clash)} of each tuft itself; use its own count and seed")
    tufts = as_int(tufts, "tufts", 1, 10_000)
    spread = as_number(spread, "spread", low=0)
    rng = np.random.default_rng(seed)
    curves = []
    for i in range(tufts):
        r, phi = spread * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
        centre = (0.5 + r * np.cos(phi), 0.5 + r * np.sin(phi))
        options = {"spread": 0.08, "height": 0.7 + 0.25 * rng.uniform(), **tuft_options}
        curves += tuft(count=count, seed=int(rng.integers(2**31)), center=centre, **options)
    return curves


def _wrapped(d: np.ndarray) -> np.ndarray:
    """Differences on the periodic unit square: the nearest image, in [-1/2, 1/2)."""
    return d - np.floor(d + 0.5)


def blue_noise(count: int, seed: int = 0, radius: float | None = None) -> np.ndarray:
    """`count` points on the periodic unit square with blue-noise spacing (Poisson disc).

    Dart throwing in rounds, vectorised: each round throws a batch of uniform candidates, drops
    those within `radius` of a point already kept (a periodic k-d tree) and, of candidates
    within `radius` of each other, keeps only the first thrown; rounds go on until `count`
    points are kept. The default radius, ``0.75 / sqrt(count)``, is about 90 % of what a
    maximal random packing reaches, so the rounds end quickly; if they stall, the radius
    shrinks by 5 %.

    Returns a ``(count, 2)`` array in ``[0, 1)``.

    The square is a torus: distances wrap around. No two points are closer than `radius`, seeded.

    Parameters
    ----------
    count : int
        Points, 1 to 10000000.
    seed : int, default 0
        Seed of the candidates.
    radius : float, optional
        The smallest distance between points (default ``0.75 / sqrt(count)``); a radius too large
        for `count` discs to pack is refused.

    Returns
    -------
    numpy.ndarray, shape (count, 2)
        The points, in ``[0, 1)``.

    Examples
    --------
    >>> import numpy as np
    >>> from vtex.author import blue_noise
    >>> p = blue_noise(200, seed=1)
    >>> d = p[:, None] - p[None]; d -= np.round(d)                     # nearest images
    >>> gap = np.sqrt((d ** 2).sum(-1) + np.eye(200)).min()             # the closest pair, wrapping
    >>> p.shape, bool(gap >= 0.75 / np.sqrt(200) * 0.95 ** 3)
    ((200, 2), True)
    """
    from scipy.spatial import cKDTree

    count = as_int(count, "count", 1, 10_000_000)
    r = 0.75 / np.sqrt(count) if radius is None else as_number(radius, "radius", low=0, low_open=True)
    if radius is not None and count * np.pi * r * r / 4 > 0.9069:  # discs of radius r/2 cannot pack
        raise ValueError(f"radius={r:g} is too large for {count} points on the unit square (discs of radius "
                         f"radius/2 would cover more than a hexagonal packing can); use at most "
                         f"{np.sqrt(0.9069 * 4 / (np.pi * count)):.4g}, or leave radius out")
    rng = np.random.default_rng(seed)
    kept = np.empty((0, 2))
    stalled = 0
    while len(kept) < count:
        cand = rng.uniform(0, 1, (max(256, 4 * (count - len(kept))), 2))
        if len(kept):
            near, _ = cKDTree(kept, boxsize=1.0).query(cand, distance_upper_bound=r)
            cand = cand[~np.isfinite(near)]
        if len(cand) > 1:
            pairs = cKDTree(cand, boxsize=1.0).query_pairs(r, output_type="ndarray")
            first = np.ones(len(cand), bool)
            first[pairs.max(axis=1)] = False  # of two candidates too close, the later thrown goes
            cand = cand[first]
        kept = np.concatenate([kept, cand[:count - len(kept)]])
        stalled = stalled + 1 if len(cand) < max(1, (count - len(kept)) // 100) else 0
        if stalled >= 3:
            r, stalled = 0.95 * r, 0
    return np.minimum(kept, np.nextafter(1.0, 0.0))


def pelt(count: int = 2000, seed: int = 0, length: float = 0.8, length_variation: float = 0.25,
         lean: float = 0.35, direction: float | None = None, direction_spread: float = 0.5, droop: float = 0.1,
         curl: float = 0.0, curl_radius: float = 0.02, clumps: int = 0, clumping: float = 0.5,
         segments: int = 16) -> list[np.ndarray]:
    """Polylines of a tileable pelt: `count` strands rooted over the whole tile, for :func:`strands`.

    Unlike :func:`tuft` (one tuft in the middle of the tile), the roots cover the periodic unit
    square evenly with blue-noise spacing (:func:`blue_noise`, distances wrapping around), and
    strands may lean through the side walls (:func:`strands` wraps them into the opposite
    side), so a pelt tiled over a surface has the same density next to the cell walls as
    between them: no cell grid shows.

    Parameters
    ----------
    count : int
        Strands, one per root.
    seed : int
        Everything random is drawn from it: the same seed gives the same pelt.
    length, length_variation : float
        Strand length, in texel units (the texel is the unit cube), and its relative spread:
        each strand is ``length * (1 - length_variation * x)``, ``x`` uniform in [0, 1].
        What rises to ``w >= 1`` is cut by :func:`strands`; keep ``length`` below 1.
    lean : float
        Tilt of the strands from ``w``, in radians: each strand tilts by `lean` times a
        seeded factor in [0.6, 1].
    direction : float, optional
        Azimuth of the lean in the ``(u, v)`` plane, in radians (0: towards ``+u``), each
        strand's own drawn from a normal law of spread `direction_spread` about it; ``None``
        (the default): every strand leans its own random way (fur standing up, leaning a little;
        comb it on the surface with ``Shell.from_surface(..., comb=...)``).
    direction_spread : float
        Standard deviation of each strand's azimuth about `direction`, in radians (with a `direction`).
    droop : float
        Sag towards the tip, along the lean: the strand's point at arc parameter ``s`` drops
        by ``droop * length * s^2`` and moves out by as much.
    curl, curl_radius : float
        Turns of a helix about each strand's axis (0: straight) and its radius in texel units
        (reached a quarter of the way up; each strand its own phase).
    clumps, clumping : int, float
        ``clumps > 0`` groups the roots around that many blue-noise clump centres (each root
        joins its nearest, periodically) and draws the strands' tips towards their centre by
        the fraction `clumping` in [0, 1] (quadratically along the strand): wet or matted fur,
        grass tussocks.
    segments : int
        Segments per polyline.

    Returns
    -------
    list of (segments + 1, 3) arrays
        Roots on ``w = 0``, in ``[0, 1)^2``; the rest may leave through the side walls.

    Examples
    --------
    >>> from vtex.author import pelt, strands
    >>> curves = pelt(count=300, seed=2, lean=0.6, direction=0.0, clumps=12, clumping=0.6)
    >>> len(curves), curves[0].shape, bool(all(c[0, 2] == 0 for c in curves))
    (300, (17, 3), True)
    >>> texel = strands(curves, radius=0.006, resolution=32)
    >>> texel.metadata["source"]
    'strands'
    """
    count = as_int(count, "count", 1, 1_000_000)
    segments = as_int(segments, "segments", 1, 1000)
    length = as_number(length, "length", low=0, low_open=True, high=10)
    length_variation = as_number(length_variation, "length_variation", low=0, high=1)
    lean = as_number(lean, "lean", low=0, high=np.pi / 2)
    if direction is not None:
        direction = as_number(direction, "direction")
    direction_spread = as_number(direction_spread, "direction_spread", low=0)
    droop = as_number(droop, "droop", low=-10, high=10)
    curl = as_number(curl, "curl", low=0, high=1000)
    curl_radius = as_number(curl_radius, "curl_radius", low=0, high=1)
    clumps = as_int(clumps, "clumps", 0, count)
    clumping = as_number(clumping, "clumping", low=0, high=1)
    rng = np.random.default_rng(seed)
    seeds = rng.integers(2 ** 63, size=2)
    roots = blue_noise(count, int(seeds[0]))
    L = length * (1 - length_variation * rng.uniform(0, 1, count))
    tilt = lean * rng.uniform(0.6, 1.0, count)
    if direction is None:
        phi = rng.uniform(0, 2 * np.pi, count)
    else:
        phi = direction + rng.normal(0, 1, count) * direction_spread
    side = np.stack([np.cos(phi), np.sin(phi), np.zeros(count)], 1)  # the lean's horizontal direction
    d = np.stack([np.sin(tilt) * np.cos(phi), np.sin(tilt) * np.sin(phi), np.cos(tilt)], 1)
    s = np.linspace(0, 1, segments + 1)
    P = np.zeros((count, segments + 1, 3))
    P[..., :2] = roots[:, None]
    P += L[:, None, None] * (s[None, :, None] * d[:, None] + droop * (s ** 2)[None, :, None]
                             * (side - [0.0, 0.0, 1.0])[:, None])
    if curl > 0 and curl_radius > 0:
        a = 2 * np.pi * curl * s[None] + rng.uniform(0, 2 * np.pi, count)[:, None]
        # an orthonormal frame about each strand's axis d: e1 horizontal, e2 = d x e1
        e1 = np.stack([-np.sin(phi), np.cos(phi), np.zeros(count)], 1)
        e2 = np.cross(d, e1)
        ring = curl_radius * np.minimum(1.0, 4 * s)[None]
        P += (ring * np.cos(a))[..., None] * e1[:, None] + (ring * np.sin(a))[..., None] * e2[:, None]
    if clumps > 0 and clumping > 0:
        from scipy.spatial import cKDTree

        centres = blue_noise(clumps, int(seeds[1]))
        _, which = cKDTree(centres, boxsize=1.0).query(roots)
        pull = _wrapped(centres[which] - roots)  # towards the nearest image of the root's centre
        P[..., :2] += clumping * (s ** 2)[None, :, None] * pull[:, None]
    return list(P)


def strands(curves, radius: float = 0.004, resolution: int = 64, albedo_root=(0.35, 0.22, 0.12),
            albedo_tip=(0.85, 0.7, 0.45), progress: bool = False):
    """A texel from fibres: polylines in texel space, each a cylinder of `radius`.

    Density is the fibre volume inside each voxel over the voxel's (``length * pi r^2 / h^3``,
    from samples every quarter voxel along each curve; a voxel that would exceed 1 saturates).
    The SGGX matrix of a voxel is the length-weighted mean of ``(I - t t^T) / 2`` over the
    tangents ``t`` in it: a long thin ellipsoid along the fibres. Fibres have no single normal,
    so the normal is left zero. The albedo goes from `albedo_root` to `albedo_tip` along each
    strand.

    Texel space is periodic in ``u`` and ``v`` (a shell repeats the texel across the surface):
    a curve leaving through a side wall enters the texel again through the opposite wall, so
    no fibre length is lost there and a tile of fur shows no cut at its walls. Only the parts
    of a curve below ``w = 0`` or at or above ``w = 1`` (through the base or the top) are dropped.

    Parameters
    ----------
    curves : sequence of array_like, shape (k, 3)
        Polylines in texel space, at least one.
    radius : float, default 0.004
        Fibre radius, in texel units.
    resolution : int, default 64
        Voxels per axis, a power of two up to 512.
    albedo_root : (3,) colour, default (0.35, 0.22, 0.12)
        Linear albedo at each strand's first point.
    albedo_tip : (3,) colour, default (0.85, 0.7, 0.45)
        Linear albedo at its last point.
    progress : bool, default False
        Show the stages' progress.

    Returns
    -------
    Texel
        The fibres' texel, ``metadata["source"] == "strands"``.

    Examples
    --------
    >>> import numpy as np
    >>> from vtex.author import strands
    >>> line = np.array([[0.5, 0.5, 0.0], [0.5, 0.5, 1.0]])   # one vertical fibre
    >>> t = strands([line], radius=0.01, resolution=16)
    >>> bool(abs(float(t.density[0]) - np.pi * 0.01 ** 2) < 1e-5)  # its volume, pi r^2 x 1
    True
    >>> across = np.array([[0.75, 0.5, 0.5], [1.25, 0.5, 0.5]])   # through the u = 1 wall: wraps
    >>> bool(abs(float(strands([across], radius=0.01, resolution=16).density[0]) - np.pi * 0.01 ** 2 / 2) < 1e-5)
    True
    """
    n = as_int(resolution, "resolution", 1, 512)
    if n & (n - 1):
        raise ValueError(f"resolution must be a power of two, got {n}")
    radius = as_number(radius, "radius", low=0, low_open=True)
    root, tip = as_colour(albedo_root, "albedo_root"), as_colour(albedo_tip, "albedo_tip")
    curves = list(curves)
    if not curves:
        raise ValueError("curves is empty: give at least one polyline")
    h = 1.0 / n
    bar = Stages("strands", ["check", "sample", "bin"], progress)
    bar.next(f"{len(curves)} curves")
    polylines = []  # (points, segments, lengths, arc length at each point) of each curve
    for i, c in enumerate(curves):
        c = np.asarray(c, dtype=np.float64)
        if c.ndim != 2 or c.shape[1] != 3 or len(c) < 2:
            raise ValueError(f"curves[{i}] must be an (K, 3) polyline with K >= 2, got shape {c.shape}")
        if not np.all(np.isfinite(c)):
            raise ValueError(f"curves[{i}] has non-finite points")
        seg = np.diff(c, axis=0)
        with np.errstate(over="ignore"):
            L = np.linalg.norm(seg, axis=1)
        if not np.isfinite(L.sum()):
            raise ValueError(f"curves[{i}] has coordinates too large: its length overflows")
        polylines.append((c, seg, L, np.concatenate([[0], np.cumsum(L)])))
    samples = sum(max(1, int(np.ceil(p[3][-1] / (0.25 * h)))) for p in polylines if p[3][-1] > 0)
    # About 620 bytes per sample (its point, tangent, weights, voxel, SGGX terms and their copies:
    # the peak measured for 5,000 strands at 256^3) and a few bytes per voxel (the class grid and
    # the octree's pyramid of it).
    check_memory(620.0 * samples + 3.0 * n ** 3, f"strands of {len(curves)} curves at resolution {n} "
                 f"({samples} samples)", "use fewer or shorter curves, or a lower resolution")
    pts, tan, ds, frac = [], [], [], []
    bar.next(f"{samples} samples")
    for c, seg, L, cum in polylines:
        if cum[-1] <= 0:
            continue
        k = max(1, int(np.ceil(cum[-1] / (0.25 * h))))
        at = (np.arange(k) + 0.5) * cum[-1] / k  # midpoints of k equal pieces of arc length
        j = np.clip(np.searchsorted(cum, at, side="right") - 1, 0, len(seg) - 1)
        w = (at - cum[j]) / np.maximum(L[j], 1e-300)
        pts.append(c[j] + w[:, None] * seg[j])
        tan.append(seg[j] / np.maximum(L[j], 1e-300)[:, None])
        ds.append(np.full(k, cum[-1] / k))
        frac.append(at / cum[-1])
    if not pts:
        raise ValueError("every curve has zero length")
    P, T, dS, F = (np.concatenate(x) for x in (pts, tan, ds, frac))
    # Texel space is periodic across the surface: a strand leaving through a side wall enters the
    # same texel through the opposite one (u, v wrap; n is a power of two, so floor(P n) mod n is
    # exact). Only what leaves through the bottom or the top (w < 0 or w >= 1) is dropped.
    inside = (P[:, 2] >= 0) & (P[:, 2] < 1)
    P, T, dS, F = P[inside], T[inside], dS[inside], F[inside]
    bar.next("voxels")
    voxel = np.floor(P * n).astype(np.int64)
    voxel[:, :2] %= n
    flat = np.ravel_multi_index(voxel.T, (n, n, n))
    occupied, inverse = np.unique(flat, return_inverse=True)
    length = np.bincount(inverse, weights=dS, minlength=len(occupied))
    outer = (np.eye(3)[None] - T[:, :, None] * T[:, None, :]) / 2
    packed = sggx_pack(outer)
    S = np.stack([np.bincount(inverse, weights=dS * packed[:, a], minlength=len(occupied)) for a in range(6)], 1)
    colour = (1 - F)[:, None] * root + F[:, None] * tip
    C = np.stack([np.bincount(inverse, weights=dS * colour[:, a], minlength=len(occupied)) for a in range(3)], 1)
    classes = np.zeros((n, n, n), np.uint8)
    classes.flat[occupied] = 2  # only voxels a fibre passes through hold anything
    density = np.clip(length * np.pi * radius ** 2 / h ** 3, 0, 1)
    no_normal = np.zeros((len(occupied), 3))  # fibres have ellipsoids, not normals
    bar.close()
    texel = Texel.from_sparse(SparseFields(classes, occupied, density, no_normal, C / length[:, None],
                                           S / length[:, None], root), progress=progress)
    texel.metadata.update(source="strands", mode="fibres", curves=len(curves), radius=radius)
    return texel

"""Mapping texels onto base surfaces: shells of deformed cells over a quad grid or a mesh.

The shell over a :class:`~vtex.surfaces.QuadGrid` offsets every grid point along its normal
(tilted where the fur is combed) by a height, constant or per vertex. Quad ``(i, j)`` and its
offset become one cell:

- ``kind="trilinear"``: the 8 corners, base and top;
- ``kind="tricubic"``: base and top grids read as uniform bicubic B-spline control nets,
  converted cell by cell into Bezier patches, and joined linearly in ``w``: neighbouring cells
  meet with matching tangents (C^2 across the surface), so strands do not kink at cell borders.

Over a :class:`~vtex.surfaces.TriMesh` every triangle and its offset become one
``kind="prism"`` cell, its texel read through the triangle's texel coordinates (periodic, so
a triangle may show many tiles or part of one).

Cells share their side faces with their neighbours (across seams too, on wrapping grids and
across UV seams of meshes), so a ray passes from cell to cell without new intersections.
Heights that fold a cell (``det J <= 0``) are reported with how far they may go, or clamped,
never rendered silently. A motion such as :class:`Wind` poses the shell at any time
(``Shell.at``) by moving control points only.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ._checks import as_array, as_direction, as_int, as_number, as_per_vertex, as_real
from ._limits import check_memory
from .deform import Prism, Tricubic, Trilinear, check_cell_size
from .library import TexelLibrary, rotated, varied
from .surfaces import QuadGrid, TriMesh, visible_directions
from .texel import Texel

__all__ = ["offset", "shell_cells", "prism_cells", "FoldError", "FoldWarning", "Wind", "build", "build_prisms",
           "choose_texels", "check_variation", "check_shell_memory", "warn_folds", "KINDS", "FOLDS", "MAX_VARIANTS",
           "BYTES_PER_CELL"]

KINDS = ("trilinear", "tricubic", "prism")
FOLDS = ("raise", "clamp", "ignore")
GRID_SAMPLES, PRISM_SAMPLES = 6, 4  # the fold check's det J lattices: (n + 1)^3 points per cell
# Peak bytes per cell of building a shell (tracemalloc, rounded up); rendering adds its own.
BYTES_PER_CELL = {"trilinear": 1024, "tricubic": 4096, "prism": 1280}


def check_shell_memory(kind: str, cells: int, fix: str) -> None:
    """Refuse a shell of `cells` cells of `kind` that will not fit in memory, before building it.

    Parameters
    ----------
    kind : {"trilinear", "tricubic", "prism"}
        The cells' kind (its bytes per cell, :data:`vtex.mapping.BYTES_PER_CELL`).
    cells : int
        How many cells.
    fix : str
        What the error tells the user to do.

    Raises
    ------
    ValueError
        When the shell would need more memory than is available.
    """
    check_memory(cells * BYTES_PER_CELL.get(kind, max(BYTES_PER_CELL.values())), f"a shell of {cells:,} {kind} cells",
                 fix)


class FoldWarning(UserWarning):
    """A shell built with ``folds="ignore"`` keeps cells that fold."""


class FoldError(ValueError):
    """Heights that fold cells; ``cells`` lists ``(cell, min det J, safe height fraction)``.

    Parameters
    ----------
    message : str
        Which cells fold and how to fix it.
    cells : list of (int, float, float)
        ``(cell, min det J, safe height fraction)`` of the folded cells (at most 50), kept as
        ``cells``.
    """

    def __init__(self, message: str, cells: list):
        super().__init__(message)
        self.cells = cells


@dataclass(frozen=True)
class Wind:
    """Wind and gravity on a shell: a comb that changes with time (``Shell.at(time)``).

    Only the cells' control points move: every strand direction is tilted by the tangential
    part of ``comb(X) + wind(t, X)`` and renormalised, so strands lean but keep their length
    (the offset is ``height * normalize(N + c_t)``); texels never change. The wind blows
    along `direction` in gusts that travel across the surface::

        wind(t, X) = strength * (1 - gust + gust * sin(2 pi (frequency t - (X . direction) / wavelength))) * direction
                     + gravity * (0, 0, -1)

    Parameters
    ----------
    direction : (3,) vector
        Where the wind blows to (normalised).
    strength : float
        Mean tilt (``tan`` of the lean angle on a surface facing up, for ``gust = 0``).
    gust : float in [0, 1]
        Fraction of the strength that comes and goes.
    frequency : float
        Gusts per unit of time.
    wavelength : float
        Distance between gust fronts, in scene units.
    gravity : float
        Tilt towards ``-z`` (strands droop on the sides of a body).

    Examples
    --------
    >>> import numpy as np, vtex
    >>> wind = vtex.mapping.Wind(direction=(1, 0, 0), strength=0.5, gust=0.0)
    >>> wind(0.0, np.zeros((1, 3))).tolist()
    [[0.5, 0.0, 0.0]]
    """

    direction: tuple = (1.0, 0.0, 0.0)
    strength: float = 0.4
    gust: float = 0.5
    frequency: float = 0.5
    wavelength: float = 2.0
    gravity: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "direction", tuple(as_direction(self.direction, "direction").tolist()))
        as_number(self.strength, "strength", low=0)
        as_number(self.gust, "gust", low=0, high=1)
        as_number(self.frequency, "frequency", low=0)
        as_number(self.wavelength, "wavelength", low=0, low_open=True)
        as_number(self.gravity, "gravity", low=0)

    def __call__(self, time: float, points: np.ndarray) -> np.ndarray:
        """The comb the wind adds at `time`, per point of `points` (..., 3).

        Parameters
        ----------
        time : float
            The time, in the unit of `frequency`.
        points : numpy.ndarray, shape (..., 3)
            Scene points (the base surface's vertices).

        Returns
        -------
        numpy.ndarray, shape (..., 3)
            ``wind(time, points)``, to add to the comb.
        """
        d = np.asarray(self.direction)
        phase = 2 * np.pi * (self.frequency * time - (points @ d) / self.wavelength)
        amount = self.strength * (1 - self.gust + self.gust * np.sin(phase))
        return amount[..., None] * d + np.array([0.0, 0.0, -self.gravity])


def offset(grid: QuadGrid, height, comb=None) -> tuple[np.ndarray, np.ndarray]:
    """The top grid of a shell: every point moved by `height` along its normal, tilted by `comb`.

    The strand length stays `height`: the direction ``normalize(N + comb_t)`` is unit.
    Returns ``(top, direction)``, both ``(nu + 1, nv + 1, 3)``.

    `comb` tilts by its tangential part (a (3,) vector or one per vertex; ``None``: straight up).

    Parameters
    ----------
    grid : vtex.surfaces.QuadGrid
        The base surface.
    height : float, array_like or callable
        Shell thickness in scene units, positive: one value, one per grid vertex
        (``(nu + 1, nv + 1)``), or a function of the points.
    comb : array_like, shape (3,) or per vertex, optional
        Direction the strands lean towards (its tangential part tilts them); None: along the normal.

    Returns
    -------
    top : numpy.ndarray, shape (nu + 1, nv + 1, 3)
        The offset points.
    direction : numpy.ndarray, shape (nu + 1, nv + 1, 3)
        The unit strand direction at each vertex.

    Examples
    --------
    >>> import vtex
    >>> grid = vtex.surfaces.plane(cells=2)
    >>> top, d = vtex.mapping.offset(grid, 0.5, comb=[1, 0, 0])  # lean 45 degrees towards +x
    >>> d[0, 0].round(3).tolist(), round(float(np.linalg.norm(top[0, 0] - grid.points[0, 0])), 6)
    ([0.707, 0.0, 0.707], 0.5)
    """
    shape = grid.points.shape[:2]
    h = as_per_vertex(height, shape, "height", positive=True)
    d = _strand_directions(grid.normals, comb)
    return grid.points + h[..., None] * d, d


def _strand_directions(N: np.ndarray, comb) -> np.ndarray:
    """Unit ``normalize(N + comb_t)``: the normals tilted by the tangential part of `comb`."""
    if comb is None:
        return N
    c = as_real(comb, "comb")
    c = as_array(np.broadcast_to(c, N.shape) if c.shape == (3,) else c, "comb", N.shape)
    d = N + (c - np.sum(c * N, axis=-1, keepdims=True) * N)  # the tangential part first: a huge normal part cancels
    d = d / np.max(np.abs(d), axis=-1, keepdims=True)  # by the largest component: a huge comb's norm overflows
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _phantom(P: np.ndarray, axis: int, wrap: bool) -> np.ndarray:
    """The control net padded by one point at each end along `axis`: the wrapped neighbours,
    or reflections ``2 P_0 - P_1`` that make the B-spline interpolate the border."""
    if wrap:  # the last row repeats the first: drop it, then wrap around
        core = np.take(P, range(P.shape[axis] - 1), axis=axis)
        return np.concatenate([np.take(core, [-1], axis=axis), core, np.take(core, [0, 1], axis=axis)], axis=axis)
    first = 2 * np.take(P, [0], axis=axis) - np.take(P, [1], axis=axis)
    last = 2 * np.take(P, [-1], axis=axis) - np.take(P, [-2], axis=axis)
    return np.concatenate([first, P, last], axis=axis)


# Uniform cubic B-spline segment (control points p0..p3) as a Bezier segment: b = M p.
_BSPLINE_TO_BEZIER = np.array([[1, 4, 1, 0], [0, 4, 2, 0], [0, 2, 4, 0], [0, 1, 4, 1]], np.float64) / 6


def _bezier_patches(P: np.ndarray, wrap_u: bool, wrap_v: bool) -> np.ndarray:
    """(nu, nv, 4, 4, 3) Bezier control points of the bicubic B-spline surface of the net P."""
    Q = _phantom(_phantom(P, 0, wrap_u), 1, wrap_v)
    nu, nv = P.shape[0] - 1, P.shape[1] - 1
    # windows of 4 x 4 control points, one per cell: Q[i:i+4, j:j+4]
    idx_u = np.arange(nu)[:, None] + np.arange(4)[None]
    idx_v = np.arange(nv)[:, None] + np.arange(4)[None]
    W = Q[idx_u[:, None, :, None], idx_v[None, :, None, :]]  # (nu, nv, 4, 4, 3)
    return np.einsum("ak,bl,ijklc->ijabc", _BSPLINE_TO_BEZIER, _BSPLINE_TO_BEZIER, W)


def _control(grid: QuadGrid, top: np.ndarray, kind: str) -> np.ndarray:
    """Per-cell lattices: (nu, nv, 2, 2, 2, 3) trilinear corners or (nu, nv, 4, 4, 4, 3) Bezier
    control points, indexed ``[i, j, a, b, c]`` (``a`` along ``u``, ``c`` along ``w``)."""
    nu, nv = grid.cells
    X = grid.points
    if kind == "trilinear":
        C = np.empty((nu, nv, 2, 2, 2, 3))
        for a in (0, 1):
            for b in (0, 1):
                C[:, :, a, b, 0] = X[a:nu + a, b:nv + b]
                C[:, :, a, b, 1] = top[a:nu + a, b:nv + b]
        return C
    if kind == "tricubic":
        base = _bezier_patches(X, grid.wrap_u, grid.wrap_v)
        up = _bezier_patches(top, grid.wrap_u, grid.wrap_v)
        k = (np.arange(4) / 3)[:, None]  # w linear: degree elevated to cubic
        return (1 - k) * base[:, :, :, :, None] + k * up[:, :, :, :, None]
    raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")


def shell_cells(grid: QuadGrid, top: np.ndarray, kind: str):
    """The cells of the shell between `grid` and `top`, and their face neighbours.

    Cell ``i nv + j`` lies over quad ``(i, j)``.

    Parameters
    ----------
    grid : vtex.surfaces.QuadGrid
        The base surface.
    top : numpy.ndarray, shape (nu + 1, nv + 1, 3)
        The top grid (:func:`offset`).
    kind : {"trilinear", "tricubic"}
        Trilinear cells through the corners, or tricubic cells from the grids' B-splines.

    Returns
    -------
    cells : list of Deformation
        One cell per quad.
    neighbors : numpy.ndarray of int64, shape (C, 6)
        The cell across each face (-1: none), wrapping where the grid does.
    """
    nu, nv = grid.cells
    C = _control(grid, top, kind)
    make = Trilinear if kind == "trilinear" else Tricubic
    cells = [make(C[i, j]) for i in range(nu) for j in range(nv)]
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    nb = np.full((nu, nv, 6), -1, np.int64)

    def index(ii, jj, ok):
        return np.where(ok, (ii % nu) * nv + (jj % nv), -1)
    nb[..., 0] = index(i - 1, j, (i > 0) | grid.wrap_u)
    nb[..., 1] = index(i + 1, j, (i < nu - 1) | grid.wrap_u)
    nb[..., 2] = index(i, j - 1, (j > 0) | grid.wrap_v)
    nb[..., 3] = index(i, j + 1, (j < nv - 1) | grid.wrap_v)
    nb = nb.reshape(-1, 6)
    if nu == 1:  # a single cell wrapped onto itself would be its own neighbour
        nb[:, 0:2] = -1
    if nv == 1:
        nb[:, 2:4] = -1
    return cells, nb


def _min_dets(cells, samples: int) -> np.ndarray:
    for c, T in enumerate(cells):  # a det J that underflows would read as a fold
        check_cell_size(T, f"cell {c}")
    return np.array([T.min_det(samples)[0] for T in cells])


def _safe_fraction(grid, top, kind, cell: int, samples: int) -> float:
    """The largest fraction of all heights at which `cell` does not fold (bisection)."""
    i, j = divmod(cell, grid.cells[1])
    make = Trilinear if kind == "trilinear" else Tricubic
    lo, hi = 0.0, 1.0
    for _ in range(12):
        f = 0.5 * (lo + hi)
        C = _control(grid, grid.points + f * (top - grid.points), kind)[i, j]
        lo, hi = (f, hi) if make(C).min_det(samples)[0] > 0 else (lo, f)
    return lo


def build(grid: QuadGrid, height, kind: str = "trilinear", comb=None, folds: str = "raise",
          samples: int = GRID_SAMPLES):
    """Cells, neighbours and the top grid of a shell over `grid`, after the fold check.

    ``folds="raise"`` raises :class:`FoldError` naming the folded cells, their smallest
    ``det J`` and the fraction of the height at which each stops folding; ``"clamp"`` lowers
    the heights of the vertices of folded cells to that fraction (times 0.95) and checks again;
    ``"ignore"`` keeps the cells as they are, folds and all, to look at them with
    :mod:`vtex.viz` (renders through folded cells are wrong).

    Parameters
    ----------
    grid : vtex.surfaces.QuadGrid
        The base surface.
    height : float, array_like or callable
        Shell thickness in scene units, positive: one value, one per grid vertex
        (``(nu + 1, nv + 1)``), or a function of the points.
    kind : {"trilinear", "tricubic"}, default "trilinear"
        The cells' kind.
    comb : array_like, shape (3,) or per vertex, optional
        Direction the strands lean towards (its tangential part tilts them); None: along the normal.
    folds : {"raise", "clamp", "ignore"}, default "raise"
        What to do with cells that fold (above).
    samples : int, default 6
        Lattice intervals per axis of the fold check, 1 to 64.

    Returns
    -------
    cells : list of Deformation
        One cell per quad.
    neighbors : numpy.ndarray of int64, shape (C, 6)
        The face neighbours (:func:`shell_cells`).
    top : numpy.ndarray, shape (nu + 1, nv + 1, 3)
        The top grid.
    heights : numpy.ndarray, shape (nu + 1, nv + 1)
        The heights used (lowered where ``folds="clamp"`` did).

    Raises
    ------
    FoldError
        With ``folds="raise"`` (or when clamping six times did not help), naming the folded cells.
    """
    if kind not in KINDS[:2]:
        raise ValueError(f"kind must be one of {KINDS[:2]} over a quad grid, got {kind!r}")
    if folds not in FOLDS:
        raise ValueError(f"folds must be one of {FOLDS}, got {folds!r}")
    samples = as_int(samples, "samples", 1, 64)
    h = as_per_vertex(height, grid.points.shape[:2], "height", positive=True)
    nu, nv = grid.cells

    def make(h):
        top, _ = offset(grid, h, comb)
        return (*shell_cells(grid, top, kind), top)

    def wrap(scale):  # the repeated row of a wrapping grid keeps its twin's height
        if grid.wrap_u:
            scale[0] = scale[-1] = np.minimum(scale[0], scale[-1])
        if grid.wrap_v:
            scale[:, 0] = scale[:, -1] = np.minimum(scale[:, 0], scale[:, -1])
        return scale
    return _fold_loop(h, make, lambda c, cells, top: _safe_fraction(grid, top, kind, c, samples),
                      lambda c: f"cell {c} (i={c // nv}, j={c % nv})",
                      lambda c: (np.array([c // nv, c // nv + 1] * 2), np.repeat([c % nv, c % nv + 1], 2)),
                      folds, samples, "surface", wrap)


def _fold_loop(h, make, safe, label, corners, folds: str, samples: int, what: str, even_out=None):
    """The fold check of a shell, for grids and meshes alike. ``make(h) -> (cells, neighbours,
    top)`` builds the cells from per-vertex heights `h`; cells with ``det J <= 0`` on the
    lattice are reported in a :class:`FoldError` (``label(c)``, their min det J and ``safe(c,
    cells, top)``, the fraction of the height at which each stops folding), or, with
    ``folds="clamp"``, the heights at their ``corners(c)`` are lowered to just under that
    fraction (``even_out`` then evens wrapped copies) and the check runs again, six times at
    most; ``folds="ignore"`` skips the check. Returns ``(cells, neighbours, top, h)``."""
    if folds == "ignore":
        cells, nb, top = make(h)
        return cells, nb, top, h
    for attempt in range(6):
        cells, nb, top = make(h)
        dets = _min_dets(cells, samples)
        folded = np.flatnonzero(~(dets > 0))
        if len(folded) == 0:
            return cells, nb, top, h
        report = [(int(c), float(dets[c]), safe(int(c), cells, top)) for c in folded[:50]]
        if folds == "raise" or attempt == 5:
            listed = ", ".join(f"{label(c)}: min det J {d:.3g}, folds above {f:.0%} of its height"
                               for c, d, f in report[:8])
            base = " Some fold at their base: a crease or spike there is too sharp for one strand direction " \
                "per vertex (split or smooth it)." if any(f == 0 for _, _, f in report) else ""
            fix = f"smooth the {what} there (lowering the height six times did not unfold them)" \
                if folds == "clamp" else \
                f"lower the height there, smooth the {what}, or pass folds='clamp' to lower it automatically"
            raise FoldError(f"{len(folded)} cell(s) of the shell fold (det J <= 0): {listed}.{base} To fix: {fix}.",
                            report)
        scale = np.ones_like(h)
        for c, _, f in report + [(int(c), 0.0, 0.5) for c in folded[50:]]:
            at = corners(c)
            scale[at] = np.minimum(scale[at], 0.95 * max(f, 0.05))
        h = h * (scale if even_out is None else even_out(scale))
    raise AssertionError("unreachable")


def warn_folds(cells, stacklevel: int) -> None:
    """The :class:`FoldWarning` of cells kept with ``folds="ignore"``, if any fold.

    Folds are found on the lattice of the fold check, :func:`build`'s or :func:`build_prisms`'s.

    Parameters
    ----------
    cells : list of Deformation
        The shell's cells.
    stacklevel : int
        The caller's ``stacklevel``, so that the warning points at the user's code.
    """
    samples = PRISM_SAMPLES if cells and isinstance(cells[0], Prism) else GRID_SAMPLES
    folded = int(np.sum(~(_min_dets(cells, samples) > 0)))
    if folded:
        warnings.warn(f"folds='ignore' keeps {folded} folded cell(s) of {len(cells)} (det J <= 0): renders through "
                      f"them are wrong; find them with vtex.viz.cells or `vtex show SCENE --cells`", FoldWarning,
                      stacklevel=stacklevel + 1)


MAX_VARIANTS = 64


def check_variation(texels, rotations, offsets, variants):
    """The texels as a list, and the number of looks per texel, after checking the arguments.

    ``None`` looks means quarter turns only, as without variation. The per-cell variation's
    arguments are checked before any work.

    Parameters
    ----------
    texels : Texel, sequence of Texel or TexelLibrary
        The texels to choose from.
    rotations : bool
        Turn texels by quarter turns.
    offsets : bool
        Shift texels by whole voxels.
    variants : int, optional
        Looks per texel, 1 to :data:`vtex.mapping.MAX_VARIANTS` (8 with `offsets` when not given).

    Returns
    -------
    texels : list of Texel
        The pool.
    looks : int or None
        Looks per texel.
    """
    if isinstance(texels, TexelLibrary):
        pool = texels.texels()
    elif isinstance(texels, Texel):
        pool = [texels]
    else:
        try:
            pool = list(texels)
        except TypeError:
            raise TypeError(f"texels must be a vtex.Texel, a list of them or a vtex.TexelLibrary, got "
                            f"{type(texels).__name__}") from None
    if not pool:
        raise ValueError("texels is empty: give a Texel, a list of them or a TexelLibrary")
    for i, t in enumerate(pool):
        if not isinstance(t, Texel):
            raise TypeError(f"texels[{i}] must be a vtex.Texel, got {type(t).__name__}")
    for name, value in (("rotations", rotations), ("offsets", offsets)):
        if not isinstance(value, (bool, np.bool_)):
            raise TypeError(f"{name} must be True or False, got {type(value).__name__} {value!r}")
    if not offsets and variants is None:
        return pool, None
    k = 8 if variants is None else as_int(variants, "variants", 1, MAX_VARIANTS)
    for i, t in enumerate(pool):  # the looks a texel has: turns x shifts
        space = (4 if rotations else 1) * (t.resolution ** 2 if offsets else 1)
        if k > space:
            raise ValueError(f"variants={k} asks for more distinct looks than texels[{i}] has ({space}: "
                             f"{'4 quarter turns' if rotations else 'no turns (rotations=False)'}"
                             f"{f' x {t.resolution}^2 offsets' if offsets else ', no offsets'}); "
                             f"lower variants, or pass offsets=True or rotations=True")
    return pool, k


def choose_texels(texels, count: int, seed: int, rotations: bool, offsets: bool = False, variants=None):
    """Per-cell texel choice: ``(texels, ids)`` with `texels` the distinct texels used.

    Each cell picks one of the given texels at random (seeded), then one of its looks: with
    neither `offsets` nor `variants`, a random quarter turn about ``w`` if `rotations` (each
    turn made once per texel); with ``offsets=True``, `variants` (default 8) distinct looks per
    texel, each a seeded quarter turn (if `rotations`) and a shift by whole voxels in ``u, v``
    (wrapping: the texel is periodic), so at most ``len(texels) x variants`` texels are rebuilt.
    ``variants`` without `offsets` chooses that many distinct quarter turns.

    Parameters
    ----------
    texels : Texel, sequence of Texel or TexelLibrary
        The texels to choose from.
    count : int
        How many cells.
    seed : int
        Seed of the choice and of the looks.
    rotations : bool
        Turn each cell's texel by a random quarter turn about ``w``.
    offsets : bool, default False
        Shift by whole voxels too (`variants` looks per texel).
    variants : int, optional
        Looks per texel (above).

    Returns
    -------
    texels : list of Texel
        The distinct (turned, shifted) texels used.
    ids : numpy.ndarray of int32, shape (count,)
        Each cell's index into them.

    Examples
    --------
    >>> import vtex
    >>> tex = vtex.Texel.from_implicit(vtex.implicit.sphere([0.3, 0.5, 0.5], 0.2), 16)
    >>> used, ids = vtex.mapping.choose_texels(tex, 100, seed=1, rotations=True, offsets=True, variants=3)
    >>> len(used), ids.shape, sorted(set(ids.tolist()))
    (3, (100,), [0, 1, 2])
    """
    pool, k = check_variation(texels, rotations, offsets, variants)
    rng = np.random.default_rng(seed)
    if k is None:  # quarter turns only: every turn made once per texel
        pick = rng.integers(len(pool), size=count)
        turns = rng.integers(4, size=count) if rotations else np.zeros(count, np.int64)
        key = pick * 4 + turns
        used, ids = np.unique(key, return_inverse=True)
        out = [pool[k // 4] if k % 4 == 0 else rotated(pool[k // 4], int(k % 4)) for k in used]
        return out, ids.astype(np.int32)
    looks = []  # per texel, k distinct (turn, du, dv)
    for t in pool:
        n2 = t.resolution ** 2 if offsets else 1
        drawn = rng.choice((4 if rotations else 1) * n2, size=k, replace=False)
        looks.append([(int(d // n2), int(d % n2 // t.resolution if offsets else 0),
                       int(d % t.resolution if offsets else 0)) for d in drawn])
    pick = rng.integers(len(pool), size=count)
    look = rng.integers(k, size=count)
    used, ids = np.unique(pick * k + look, return_inverse=True)
    out = []
    for key in used:
        t, (q, du, dv) = pool[key // k], looks[key // k][key % k]
        out.append(t if (q, du, dv) == (0, 0, 0) else varied(t, q, du, dv))
    return out, ids.astype(np.int32)


def _mesh_neighbors(F: np.ndarray) -> np.ndarray:
    """(T, 6) prism neighbours: side ``k`` (edge ``F[f, k] -> F[f, k+1]``) is shared with the
    triangle holding the reversed edge, when exactly one does (a manifold, consistently
    oriented edge); ends (faces 4, 5) and face 3 (none) get -1."""
    n = int(F.max()) + 1
    E = np.stack([F, np.roll(F, -1, axis=1)], -1).reshape(-1, 2)
    key, rkey = E[:, 0] * n + E[:, 1], E[:, 1] * n + E[:, 0]
    uniq, counts = np.unique(key, return_counts=True)
    pos = np.minimum(np.searchsorted(uniq, rkey), len(uniq) - 1)
    ok = (uniq[pos] == rkey) & (counts[pos] == 1) & (counts[np.searchsorted(uniq, key)] == 1)
    order = np.argsort(key, kind="stable")  # the row of each unique key (all counts are 1 where ok)
    first = order[np.searchsorted(key[order], rkey[ok])]
    nb = np.full((len(F), 6), -1, np.int64)
    flat = nb[:, :3].reshape(-1).copy()
    flat[np.flatnonzero(ok)] = first // 3
    nb[:, :3] = flat.reshape(-1, 3)
    return nb


def prism_cells(surface: TriMesh, offsets: np.ndarray, tiling=(1.0, 1.0)):
    """The prism cells of a shell over `surface`, and their neighbours.

    Texel coordinates are ``surface.uvs * tiling``.

    Parameters
    ----------
    surface : vtex.surfaces.TriMesh
        The base mesh.
    offsets : numpy.ndarray, shape (V, 3)
        The offset of each vertex to the shell's top, in scene units.
    tiling : (float, float), default (1.0, 1.0)
        Texel repeats per unit of UV, along ``u`` and ``v``.

    Returns
    -------
    cells : list of vtex.deform.Prism
        One prism per triangle.
    neighbors : numpy.ndarray of int64, shape (T, 6)
        The prism across each side (faces 0 to 2; -1: none), and -1 for faces 3 to 5.
    """
    P, H = surface.vertices[surface.faces], offsets[surface.faces]
    uv = surface.uvs * np.asarray(tiling, np.float64)
    cells = [Prism(P[f], H[f], uv[f]) for f in range(len(P))]
    return cells, _mesh_neighbors(surface.faces)


def _tiling(tiling) -> np.ndarray:
    t = np.atleast_1d(as_real(tiling, "tiling"))
    if t.shape == (1,):
        t = np.repeat(t, 2)
    t = as_array(t, "tiling", (2,))
    if np.any(t <= 0):
        raise ValueError(f"tiling must be positive texel repeats per unit of UV, got {t.tolist()}")
    return t


def build_prisms(surface: TriMesh, height, comb=None, tiling=(1.0, 1.0), folds: str = "raise",
                 samples: int = PRISM_SAMPLES, welded: bool = False):
    """Cells, neighbours and per-vertex offsets of a prism shell over `surface`, fold-checked.

    The fold check is :func:`build`'s. `height` and `comb` are per vertex of the mesh given (or a
    number, a vector, a function of the points); with ``welded=True``, arrays already hold one
    value per vertex of `surface` (``surface.vertices``), as the heights this returns do.

    Parameters
    ----------
    surface : vtex.surfaces.TriMesh
        The base mesh.
    height : float, array_like or callable
        Shell thickness in scene units, positive.
    comb : array_like or callable, optional
        Direction the strands lean towards; None: along the normals.
    tiling : float or (float, float), default (1.0, 1.0)
        Texel repeats per unit of UV, positive.
    folds : {"raise", "clamp", "ignore"}, default "raise"
        What to do with cells that fold (above).
    samples : int, default 4
        Lattice intervals of the fold check, 1 to 64.
    welded : bool, default False
        Whether array values are per welded vertex of `surface` already.

    Returns
    -------
    cells : list of vtex.deform.Prism
        One prism per triangle.
    neighbors : numpy.ndarray of int64, shape (T, 6)
        The prism neighbours (:func:`prism_cells`).
    offsets : numpy.ndarray, shape (V, 3)
        The offset of each vertex.
    heights : numpy.ndarray, shape (V,)
        The heights used (lowered where ``folds="clamp"`` did).

    Raises
    ------
    FoldError
        With ``folds="raise"``, naming the folded triangles.
    """
    if folds not in FOLDS:
        raise ValueError(f"folds must be one of {FOLDS}, got {folds!r}")
    samples = as_int(samples, "samples", 1, 64)
    tiling = _tiling(tiling)
    n = len(surface.vertices)
    if welded:
        h = as_array(np.broadcast_to(as_real(height, "height"), (n,)), "height", (n,))
        c = None if comb is None else as_array(np.broadcast_to(as_real(comb, "comb"), (n, 3)), "comb", (n, 3))
    else:
        h = surface.at_vertices(height, "height")
        c = None if comb is None else surface.at_vertices(comb, "comb", 3)
    if np.any(h <= 0):
        raise ValueError(f"height must be positive, got a minimum of {h.min():g}")
    d = _strand_directions(surface.normals, c)
    if comb is not None:  # combing may lean a strand past a neighbouring face: lean it back
        d = visible_directions(d, surface.face_normals, surface.faces)
    F = surface.faces

    def make(h):
        H = h[:, None] * d
        return (*prism_cells(surface, H, tiling), H)

    def safe(c, cells, H):  # bisection on the fraction of the cell's offsets
        lo, hi, T = 0.0, 1.0, cells[c]
        for _ in range(12):
            f = 0.5 * (lo + hi)
            lo, hi = (f, hi) if Prism(T.vertices, f * T.offsets, T.uvs).min_det(samples)[0] > 0 else (lo, f)
        return lo
    return _fold_loop(h, make, safe, lambda c: f"triangle {c}", lambda c: F[c], folds, samples, "mesh")

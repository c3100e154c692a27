"""Shells over base surfaces: surface normals against closed forms, offsets, the face contract
between neighbouring cells (same surface, and matching tangents for tricubic cells), B-spline
reproduction of planes, the fold report and clamp, and the adjacency walk against independent
per-cell intersections."""

from __future__ import annotations

import numpy as np
import pytest

import vtex
from helpers import silhouette_gap, voxel_footprint
from vtex import _core, surfaces
from vtex._pack import pack
from vtex.mapping import FoldError, offset


@pytest.fixture(scope="module")
def ball():
    return vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.4), 16)


@pytest.mark.parametrize("make, radial", [
    (lambda: surfaces.sphere(1.5, cells=(16, 8)), lambda X: X / np.linalg.norm(X, axis=-1, keepdims=True)),
    (lambda: surfaces.cylinder(0.5, 2.0, cells=(16, 4)),
     lambda X: np.concatenate([X[..., :2], 0 * X[..., 2:]], -1) / np.linalg.norm(X[..., :2], axis=-1, keepdims=True)),
])
def test_parametric_normals_are_the_closed_form_radial_ones(make, radial):
    g = make()
    np.testing.assert_allclose(g.normals, radial(g.points), atol=1e-12)


def test_torus_normals_point_away_from_the_tube_axis_and_agree_with_differences():
    g = surfaces.torus(1.0, 0.3, cells=(32, 16))
    ring = g.points.copy()
    ring[..., 2] = 0
    ring = ring / np.linalg.norm(ring, axis=-1, keepdims=True)  # nearest point of the tube's axis circle
    np.testing.assert_allclose(g.normals, (g.points - ring) / 0.3, atol=1e-12)
    numeric = surfaces.QuadGrid(g.points, wrap_u=True, wrap_v=True).normals  # central differences
    assert np.min(np.einsum("ijk,ijk->ij", numeric, g.normals)) > 0.99


def test_heightfield_normals_are_upward_and_match_the_gradient():
    h = lambda x, y: 0.2 * np.sin(2 * x) * np.cos(y)
    g = surfaces.heightfield(h, size=2.0)
    x, y = g.points[..., 0], g.points[..., 1]
    grad = np.stack([-0.4 * np.cos(2 * x) * np.cos(y), 0.2 * np.sin(2 * x) * np.sin(y), np.ones_like(x)], -1)
    grad /= np.linalg.norm(grad, axis=-1, keepdims=True)
    inner = (slice(1, -1), slice(1, -1))
    assert np.min(np.einsum("ijk,ijk->ij", g.normals[inner], grad[inner])) > 0.9995


def test_wrapping_needs_a_repeated_row():
    X = surfaces.plane(cells=4).points
    with pytest.raises(ValueError, match="wrap_u=True needs"):
        surfaces.QuadGrid(X, wrap_u=True)


def test_refined_parametric_grids_evaluate_the_formula():
    g = surfaces.sphere(2.0, cells=(8, 4)).refined(3, 2)
    assert g.cells == (24, 8)
    np.testing.assert_allclose(np.linalg.norm(g.points, axis=-1), 2.0, atol=1e-12)


def test_offset_keeps_the_strand_length_and_leans_with_the_comb():
    g = surfaces.plane(size=2, cells=4)
    top, d = offset(g, 0.3, comb=[1.0, 0.0, 5.0])  # only the tangential part (x) tilts
    np.testing.assert_allclose(np.linalg.norm(top - g.points, axis=-1), 0.3, atol=1e-12)
    np.testing.assert_allclose(d[0, 0], np.array([1.0, 0, 1.0]) / np.sqrt(2), atol=1e-12)


@pytest.mark.parametrize("kind", ["trilinear", "tricubic"])
@pytest.mark.parametrize("make", [lambda: surfaces.torus(1.0, 0.35, cells=(12, 6)),
                                  lambda: surfaces.heightfield(0.1 * np.sin(np.arange(81.0).reshape(9, 9)), size=2)])
def test_neighbours_share_their_faces(kind, make, ball, rng):
    """The adjacency contract: across face 2a + 1 of a cell, face 2a of its neighbour is the same
    surface at the same (p, q); tricubic cells also match their tangents across it."""
    grid = make()
    shell = vtex.Shell.from_surface(grid, 0.05, ball, kind=kind)
    pq = rng.uniform(size=(20, 2))
    for c, nb in enumerate(shell.neighbors):
        for a in (0, 1):  # u and v faces
            n = nb[2 * a + 1]
            if n < 0:
                continue
            here = np.insert(pq, a, 1.0, axis=1)
            there = np.insert(pq, a, 0.0, axis=1)
            np.testing.assert_allclose(shell.deformations[c].forward(here), shell.deformations[n].forward(there),
                                       atol=1e-12)
            if kind == "tricubic":
                J1, J2 = shell.deformations[c].jacobian(here), shell.deformations[n].jacobian(there)
                np.testing.assert_allclose(J1, J2, atol=1e-9)
            assert shell.neighbors[n][2 * a] == c


def test_tricubic_cells_of_a_flat_regular_grid_are_affine(ball, rng):
    """Uniform B-splines reproduce linear functions: over a flat regular grid the tricubic
    shell is the same map as the trilinear one."""
    g = surfaces.plane(size=2, cells=6)
    cubic = vtex.Shell.from_surface(g, 0.2, ball, kind="tricubic")
    linear = vtex.Shell.from_surface(g, 0.2, ball, kind="trilinear")
    U = rng.uniform(size=(50, 3))
    for Tc, Tl in zip(cubic.deformations, linear.deformations):
        np.testing.assert_allclose(Tc.forward(U), Tl.forward(U), atol=1e-12)


def test_a_height_that_folds_is_reported_with_how_far_it_may_go(ball):
    """On a torus of radii 1 and 0.35 the inner equator is concave with radius of curvature
    0.65 along the ring: a height of 0.9 folds the cells there, not those outside."""
    grid = surfaces.torus(1.0, 0.35, cells=(24, 12))
    with pytest.raises(FoldError) as err:
        vtex.Shell.from_surface(grid, 0.9, ball)
    cells = err.value.cells
    assert cells and "folds above" in str(err.value)
    nv = grid.cells[1]
    theta = 2 * np.pi * (np.array([c for c, _, _ in cells]) % nv + 0.5) / nv
    assert np.all(np.cos(theta) < 0)  # all on the inner half of the tube
    for _, d, f in cells:
        assert d <= 0 and 0.3 < f < 1


def test_folds_clamp_lowers_only_the_heights_that_fold(ball):
    grid = surfaces.torus(1.0, 0.35, cells=(24, 12))
    shell = vtex.Shell.from_surface(grid, 0.9, ball, folds="clamp")
    assert all(T.min_det(6)[0] > 0 for T in shell.deformations)
    outer = np.cos(2 * np.pi * np.linspace(0, 1, 13)) > 0.5
    assert np.all(shell.heights[:, outer] == 0.9)
    assert shell.heights[:, ~outer].min() < 0.9


def test_adjacency_walk_matches_independent_cells(ball):
    """The same cells rendered with face adjacency (only the outer boundary intersected) and as
    independent cells (every face intersected): the same picture, fewer boundary primitives."""
    fur = vtex.author.strands(vtex.author.tuft(count=60, seed=3, spread=0.45, height=0.95), radius=0.012,
                              resolution=16)
    joined = vtex.Shell.from_surface(surfaces.torus(1.0, 0.35, cells=(16, 8)), 0.15, fur, kappa=60)
    apart = vtex.Shell(joined.deformations, joined.texels, joined.texel_ids, joined.kappa, check=False)
    images, prims = [], []
    for shell in (joined, apart):
        scene = vtex.Scene(camera=vtex.Camera(eye=(0, -3.2, 2.2), target=(0, 0, 0)), shells=[shell],
                           lights=[vtex.DirectionalLight()])
        images.append(vtex.render(scene, 96, 96, threads=2))
        prims.append(pack(scene).n_boundary_prims)
    assert prims[0] == 2 * len(joined.deformations) and prims[1] == 6 * len(joined.deformations)
    np.testing.assert_allclose(images[0].rgba, images[1].rgba, atol=1e-5)


def test_a_ray_leaves_and_reenters_a_concave_shell():
    """A radial ray through both sides of a torus shell (no base mesh) crosses the shell four
    times: four runs of cells, each leaving where the offset torus ends (closed form: the ray
    runs along grid vertices), and Beer-Lambert over four unit crossings of w."""
    R, r, h, kappa = 1.0, 0.3, 0.1, 0.1
    shell = vtex.Shell.from_surface(surfaces.torus(R, r, cells=(64, 32)), h, vtex.Texel.from_grid(np.ones((2, 2, 2))),
                                    kappa=kappa, rotations=False)
    out = _core.trace_ray(pack(vtex.Scene(shells=[shell])), np.array([-3.0, 1e-9, 1e-9]), np.array([1.0, 0, 0]))
    t = np.array(out["t"])
    breaks = np.flatnonzero(np.diff(t) > 0.05)
    ends = np.append(t[breaks], t[-1])
    np.testing.assert_allclose(ends, [3 - (R + r), 3 - (R - r - h), 3 + (R - r), 3 + (R + r + h)], atol=1e-6)
    assert out["transmittance"] == pytest.approx(np.exp(-4 * kappa), rel=1e-6)


def test_bad_surface_arguments_are_refused(ball):
    g = surfaces.plane(cells=2)
    with pytest.raises(TypeError, match="surface must be"):
        vtex.Shell.from_surface("plane", 0.1, ball)
    with pytest.raises(ValueError, match="height must be positive"):
        vtex.Shell.from_surface(g, -0.1, ball)
    with pytest.raises(ValueError, match="height"):
        vtex.Shell.from_surface(g, np.ones((2, 2)), ball)  # the grid has 3 x 3 vertices
    with pytest.raises(ValueError, match="kind must be one of"):
        vtex.Shell.from_surface(g, 0.1, ball, kind="prism-ish")
    with pytest.raises(ValueError, match="texels is empty"):
        vtex.Shell.from_surface(g, 0.1, [])
    with pytest.raises(ValueError, match="minor"):
        surfaces.torus(1.0, 1.5)


@pytest.mark.parametrize("interpolation", ["nearest", "trilinear"])
@pytest.mark.parametrize("kind", ["trilinear", "tricubic"])
def test_silhouette_matches_the_explicit_route(kind, interpolation):
    """DESIGN.md invariant 8 (tests/helpers.silhouette_gap). Metric: the largest distance from
    a pixel where the two masks differ to the explicit silhouette, against one voxel's
    footprint on screen (trilinear: one and a half, see silhouette_gap) plus a pixel of
    quantisation."""
    pytest.importorskip("pyvista")
    n = 16
    ball = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.35), n)
    shell = vtex.Shell.from_surface(surfaces.torus(1.0, 0.35, cells=(12, 6)), 0.3, ball, kind=kind, kappa=3000,
                                    rotations=False)
    cam = vtex.Camera(eye=(0, -3.5, 2.5), target=(0, 0, 0), fov=35)
    ours, theirs, gap = silhouette_gap(shell, cam, 256, 192, interpolation=interpolation)
    # the cell's 12 edges: the 4 cycles of corners along u, v and w
    U = np.array([[a, b, c] for c in (0, 1) for b in (0, 1) for a in (0, 1)], float)
    X = np.array([T.forward(U) for T in shell.deformations])
    corners = np.concatenate([X[:, [0, 1, 3, 2]], X[:, [4, 5, 7, 6]], X[:, [0, 1, 5, 4]], X[:, [2, 3, 7, 6]]])
    footprint = voxel_footprint(corners, n, cam, 192) * (1.5 if interpolation == "trilinear" else 1.0)
    assert 0.3 < ours.mean() < 0.55
    print(f"{kind}: masks differ on {np.mean(ours != theirs):.2%} of pixels, at most {gap.max():.2f} px from "
          f"the explicit silhouette; voxel footprint {footprint:.2f} px")
    assert gap.max() <= footprint + 1.0, (gap.max(), footprint)


@pytest.fixture
def one_gib(monkeypatch):
    """Pretend 1 GiB of memory is available, so that the estimates decide the same everywhere."""
    from vtex import _limits
    monkeypatch.setattr(_limits, "memory_available", lambda: 2 ** 30)


def test_memory_available_is_read():
    from vtex._limits import memory_available
    assert memory_available() is None or memory_available() > 0


def test_grids_and_shells_that_will_not_fit_are_refused_before_the_work(ball, one_gib):
    with pytest.raises(ValueError, match=r"a 16384 x 16384 grid .* needs about 26\.0 GiB of memory, more than "
                                         r"the 1\.0 GiB available: use fewer cells"):
        surfaces.plane(cells=[16384, 16384])
    with pytest.raises(ValueError, match=r"a shell of 67,108,864 trilinear cells needs about 64\.0 GiB .* lower the "
                                         r"tiling"):
        vtex.Shell.from_surface(surfaces.plane(cells=8), 0.1, ball, tiling=[1024, 1024])
    with pytest.raises(ValueError, match=r"a 8192 x 8192 grid \(tiling \(1024, 1024\) of a 8 x 8 grid\)"):
        surfaces.plane(cells=8).refined(1024, 1024)
    assert len(vtex.Shell.from_surface(surfaces.plane(cells=8), 0.1, ball, tiling=2).deformations) == 256


def test_strand_directions_stay_unit_for_huge_combs():
    grid = surfaces.plane(cells=2)
    for comb in ([1e300, 0, 0], [0.4, 0, -1e300]):  # a lean to the horizon; a huge pull along the normal
        top, d = offset(grid, 0.1, comb=comb)
        np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0)
    np.testing.assert_allclose(d[0, 0], np.array([0.4, 0, 1]) / np.linalg.norm([0.4, 0, 1]))


@pytest.fixture(scope="module")
def lopsided():
    """Two small texels without any symmetry (a ball off-centre, and a box), so that every turn
    and shift of them differs."""
    a = vtex.Texel.from_implicit(vtex.implicit.sphere([0.3, 0.6, 0.4], 0.2), 16)
    b = vtex.Texel.from_implicit(vtex.implicit.box([0.7, 0.25, 0.3], [0.1, 0.2, 0.15]), 16)
    return [a, b]


def test_offsets_give_each_cell_a_turned_and_shifted_copy_of_a_texel(lopsided):
    """Every texel a shell shows is one of the given texels turned by q quarter turns and
    rolled by (du, dv) voxels (oracle: numpy's rot90 and roll of the original's densities); at
    most len(texels) x variants copies; the looks cover several turns and offsets; seeded."""
    grid = surfaces.plane(size=2, cells=12)
    shell = vtex.Shell.from_surface(grid, 0.2, lopsided, offsets=True, variants=5, seed=3)
    again = vtex.Shell.from_surface(grid, 0.2, lopsided, offsets=True, variants=5, seed=3)
    other = vtex.Shell.from_surface(grid, 0.2, lopsided, offsets=True, variants=5, seed=4)
    assert np.array_equal(shell.texel_ids, again.texel_ids)
    assert all(x == y for x, y in zip(shell.texels, again.texels))
    assert not np.array_equal(shell.texel_ids, other.texel_ids) or shell.texels != other.texels
    assert len(shell.texels) <= 2 * 5 and len(shell.texels) >= 6  # 144 cells use nearly all 10 looks
    assert set(shell.texel_ids.tolist()) == set(range(len(shell.texels)))
    originals = [t.level(4)["density"] for t in lopsided]
    looks = set()
    for t in shell.texels:
        q = t.metadata.get("rotation_quarter_turns", 0)
        du, dv = t.metadata.get("shift_voxels", [0, 0])
        made = [np.roll(np.rot90(d, q, axes=(0, 1)), (du, dv), axis=(0, 1)) for d in originals]
        assert sum(np.array_equal(t.level(4)["density"], m) for m in made) == 1
        looks.add((q, du % 16, dv % 16))
    assert len({q for q, _, _ in looks}) >= 2 and len({(du, dv) for _, du, dv in looks}) >= 5


def test_without_offsets_the_texel_choice_is_unchanged(lopsided):
    """Quarter turns only (the default) draw exactly what they drew before offsets existed:
    texel and turn per cell from the seed, each turn made once (oracle: the same draws by hand)."""
    grid = surfaces.plane(size=2, cells=6)
    shell = vtex.Shell.from_surface(grid, 0.2, lopsided, seed=5)
    rng = np.random.default_rng(5)
    pick, turns = rng.integers(2, size=36), rng.integers(4, size=36)
    used, ids = np.unique(pick * 4 + turns, return_inverse=True)
    assert np.array_equal(shell.texel_ids, ids)
    assert [t.metadata.get("rotation_quarter_turns", 0) for t in shell.texels] == [int(k % 4) for k in used]


def test_variants_without_offsets_pick_distinct_turns(lopsided):
    shell = vtex.Shell.from_surface(surfaces.plane(size=2, cells=8), 0.2, lopsided[:1], variants=2, seed=1)
    turns = [t.metadata.get("rotation_quarter_turns", 0) for t in shell.texels]
    assert len(turns) == 2 and len(set(turns)) == 2
    assert all(t.metadata.get("shift_voxels", [0, 0]) == [0, 0] for t in shell.texels)


def test_bad_variation_is_refused_before_the_work(lopsided, monkeypatch):
    grid = surfaces.plane(size=2, cells=4)
    monkeypatch.setattr(vtex.mapping, "build", lambda *a, **k: pytest.fail("built cells before checking"))
    for kw, error, match in [
            ({"offsets": "yes"}, TypeError, r"offsets must be True or False, got str 'yes'"),
            ({"rotations": 1}, TypeError, "rotations must be True or False"),
            ({"offsets": True, "variants": 0}, ValueError, r"variants must be"),
            ({"offsets": True, "variants": 65}, ValueError, r"variants must be"),
            ({"offsets": True, "variants": 2.5}, TypeError, r"variants must be"),
            ({"variants": 5}, ValueError, r"variants=5 asks for more distinct looks than texels\[0\] has \(4"),
            ({"variants": 2, "rotations": False}, ValueError, r"has \(1: no turns")]:
        with pytest.raises(error, match=match):
            vtex.Shell.from_surface(grid, 0.2, lopsided, **kw)
    monkeypatch.undo()
    mesh = surfaces.TriMesh(grid.triangles())
    for kw in ({"offsets": True}, {"variants": 3}):
        with pytest.raises(ValueError, match="offsets and variants apply to shells over a QuadGrid, not to prisms"):
            vtex.Shell.from_surface(mesh, 0.2, lopsided, **kw)

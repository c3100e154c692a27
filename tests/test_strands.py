"""Fibre texels: volumes against length x pi r^2, ellipsoids along the fibres, seeded tufts."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import vtex
from vtex.author import strands, tuft


def bundle(direction, count=40, seed=0, length=0.6):
    """Parallel straight fibres along `direction`, centred in the cube."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    u = np.cross(d, [1.0, 0, 0]) if abs(d[0]) < 0.9 else np.cross(d, [0, 1.0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(d, u)
    rng = np.random.default_rng(seed)
    offs = rng.uniform(-0.15, 0.15, (count, 2))
    return [np.array([0.5 + a * u + b * v - length / 2 * d, 0.5 + a * u + b * v + length / 2 * d])
            for a, b in offs]


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_parallel_fibres_give_needles_along_them(seed):
    """Oracle: every tangent is t, so S = (I - t t^T)/2 exactly and the longest axis is t, under
    random rotations of the bundle."""
    t = Rotation.random(random_state=seed).apply([0, 0, 1.0])
    texel = strands(bundle(t, seed=seed), radius=0.002, resolution=32)
    e = texel.ellipsoids()
    filled = texel.level(texel.levels)["density"] > 0
    assert filled.sum() > 100
    assert np.all(np.abs(e["axes"][filled][:, 2] @ t) > 0.999)
    np.testing.assert_allclose(e["radii"][filled][:, :2], np.sqrt(1e-3 / 0.5), rtol=1e-3)


def test_fibre_volume_is_length_times_cross_section():
    """Total density x h^3 = sum of lengths x pi r^2 (closed form) while no voxel saturates."""
    curves = bundle([1.0, 2.0, 0.5], count=30, seed=4)
    r = 0.002
    texel = strands(curves, radius=r, resolution=32)
    assert float(texel.level(texel.levels)["density"].max()) < 1
    expected = sum(np.linalg.norm(c[1] - c[0]) for c in curves) * np.pi * r ** 2
    assert float(texel.density[0]) == pytest.approx(expected, rel=1e-3)


def test_albedo_runs_from_root_to_tip():
    line = np.array([[0.5, 0.5, 0.0], [0.5, 0.5, 1.0]])
    texel = strands([line], radius=0.01, resolution=8, albedo_root=(1, 0, 0), albedo_tip=(0, 0, 1))
    column = texel.level(3)["albedo"][4, 4]
    np.testing.assert_allclose(column[:, 0], 1 - (np.arange(8) + 0.5) / 8, atol=0.02)
    np.testing.assert_allclose(column[:, 2], (np.arange(8) + 0.5) / 8, atol=0.02)


def test_tufts_are_seeded():
    a, b, c = tuft(count=20, seed=5), tuft(count=20, seed=5), tuft(count=20, seed=6)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))
    roots = np.array([x[0] for x in a])
    assert np.all(roots[:, 2] == 0)
    assert np.all(np.linalg.norm(roots[:, :2] - 0.5, axis=1) <= 0.2 + 1e-12)


def test_tuft_texel_renders_and_casts_a_shadow():
    tex = strands(tuft(count=60, seed=1), resolution=32)
    scene = vtex.Scene(camera=vtex.Camera(eye=(0.5, -2.0, 1.2), target=(0.5, 0.5, 0.4)),
                       shells=[vtex.Shell.from_cells(vtex.deform.Affine(), tex, kappa=300)],
                       meshes=[vtex.Mesh.plane(center=(0.5, 0.5, 0), size=4)],
                       lights=[vtex.DirectionalLight((0.0, 0.6, -1.0))])
    img = vtex.render(scene, 64, 48)
    assert img.aovs["crossings"].max() > 0
    lit = vtex.render(vtex.Scene(camera=scene.camera, meshes=scene.meshes, lights=scene.lights), 64, 48)
    assert img.rgba[..., :3].sum() < lit.rgba[..., :3].sum()  # the tuft hides and shades part of the floor


def test_bad_curves_are_refused():
    with pytest.raises(ValueError, match="empty"):
        strands([], resolution=8)
    with pytest.raises(ValueError, match=r"curves\[0\]"):
        strands([np.zeros((1, 3))], resolution=8)
    with pytest.raises(ValueError, match="non-finite"):
        strands([np.array([[0, 0, 0], [np.nan, 0, 0]])], resolution=8)
    with pytest.raises(ValueError, match="radius"):
        strands([np.array([[0, 0, 0], [1, 1, 1.0]])], radius=0, resolution=8)
    with pytest.raises(ValueError, match="zero length"):
        strands([np.array([[0.5, 0.5, 0.5], [0.5, 0.5, 0.5]])], resolution=8)


def test_clumps_are_seeded_tufts():
    from vtex.author import clump

    a, b = clump(tufts=4, count=10, seed=2), clump(tufts=4, count=10, seed=2)
    assert len(a) == 40 and all(np.array_equal(x, y) for x, y in zip(a, b))
    roots = np.array([c[0] for c in a])
    assert np.all(np.linalg.norm(roots[:, :2] - 0.5, axis=1) <= 0.35 + 0.08 + 1e-12)


def test_clump_refuses_options_it_sets_itself():
    from vtex.author import clump

    with pytest.raises(TypeError, match="clump sets"):
        clump(tufts=2, seed=1, center=(0.5, 0.5))


def _length_in_slab(c: np.ndarray) -> float:
    """Length of a polyline with 0 <= w < 1, each segment clipped in closed form (w linear)."""
    total = 0.0
    for a, b in zip(c[:-1], c[1:]):
        L = np.linalg.norm(b - a)
        if b[2] == a[2]:
            total += L * (0 <= a[2] < 1)
            continue
        t0, t1 = sorted(((0 - a[2]) / (b[2] - a[2]), (1 - a[2]) / (b[2] - a[2])))
        total += L * max(0.0, min(t1, 1.0) - max(t0, 0.0))
    return total


def test_strands_wrap_through_the_side_walls_and_keep_their_length():
    """Oracle: total density x h^3 = pi r^2 x (length inside 0 <= w < 1), clipped in closed form,
    for curves through side walls and corners (kept whole: u, v wrap) and through the base and
    the top (cut there). Samples straddling w = 0 or 1 count whole or not at all: at most half
    a sample (h / 8) of error per crossing."""
    rng = np.random.default_rng(7)
    n, r = 32, 0.002
    h = 1.0 / n
    walls = [np.array([[0.9, 0.5, 0.3], [1.4, 0.5, 0.4]]),        # through u = 1
             np.array([[0.1, 0.2, 0.2], [-0.3, -0.4, 0.7]]),       # through u = 0, v = 0 and the corner's
             np.array([[0.95, 0.97, 0.1], [1.05, 1.02, 0.15], [0.9, 1.3, 0.6], [2.6, -1.7, 0.9]])]  # many tiles
    through_w = [np.concatenate([rng.uniform(-0.5, 1.5, (1, 2)), [[-0.3]]], 1) + np.cumsum(
        rng.normal(0, 0.25, (6, 3)) + [0, 0, 0.25], axis=0) for _ in range(8)]
    only_walls = strands(walls, radius=r, resolution=n)
    assert float(only_walls.level(only_walls.levels)["density"].max()) < 1  # unsaturated: volumes add up
    expected = np.pi * r ** 2 * sum(_length_in_slab(c) for c in walls)
    assert float(only_walls.density[0]) == pytest.approx(expected, rel=1e-6)
    assert sum(_length_in_slab(c) for c in walls) == pytest.approx(sum(np.linalg.norm(np.diff(c, axis=0), axis=1).sum()
                                                                       for c in walls))
    curves = walls + through_w
    texel = strands(curves, radius=r, resolution=n)
    crossings = sum(int(np.sum(np.diff(np.floor(c[:, 2])) != 0)) for c in through_w) + 2 * len(through_w)
    expected = np.pi * r ** 2 * sum(_length_in_slab(c) for c in curves)
    assert abs(float(texel.density[0]) - expected) <= crossings * np.pi * r ** 2 * h / 8
    # where the first fibre went: voxels u in [0.9, 1) and [0, 0.4) of its row, each holding pi r^2 h / h^3
    # times its length per unit of u
    row = strands(walls[:1], radius=r, resolution=n).level(5)["density"][:, n // 2]
    filled = np.flatnonzero(row.max(axis=1) > 0)
    assert set(filled) == set(range(int(0.9 * n), n)) | set(range(0, int(np.ceil(0.4 * n))))


def test_no_fibre_is_lost_at_the_side_walls_of_a_leaning_tuft():
    """A wide leaning tuft whose strands leave through the walls: every strand stays inside
    0 < w < 1, so the texel holds pi r^2 x their whole length."""
    curves = tuft(count=80, seed=3, spread=0.5, lean=0.9, droop=0.0, height=0.8)
    assert all(np.all((c[:, 2] >= 0) & (c[:, 2] < 1)) for c in curves)
    assert sum(np.any((c[:, :2] < 0) | (c[:, :2] >= 1)) for c in curves) > 20
    r = 0.001
    texel = strands(curves, radius=r, resolution=32)
    length = sum(np.linalg.norm(np.diff(c, axis=0), axis=1).sum() for c in curves)
    assert float(texel.density[0]) == pytest.approx(np.pi * r ** 2 * length, rel=1e-6)


def _periodic_gaps(p):
    d = p[:, None] - p[None]
    d -= np.round(d)
    return np.sqrt((d ** 2).sum(-1) + np.eye(len(p)) * 9)


@pytest.mark.parametrize("count", [1, 7, 400, 2500])
def test_blue_noise_is_a_periodic_poisson_disc(count):
    """No two points closer than the radius measured on the torus (wrapping, the oracle an
    all-pairs distance); and no crowding at the walls (which distances that do not wrap would
    give): the strips within 0.05 of the walls hold their share of the points, 19 %, within
    three binomial standard deviations."""
    p = vtex.author.blue_noise(count, seed=3)
    assert p.shape == (count, 2) and np.all((p >= 0) & (p < 1))
    assert np.array_equal(p, vtex.author.blue_noise(count, seed=3))
    if count > 1:
        assert _periodic_gaps(p).min() >= 0.75 / np.sqrt(count) * 0.95 ** 2
    if count >= 400:
        strips = np.count_nonzero(np.any((p < 0.05) | (p >= 0.95), axis=1))
        share = 1 - 0.9 ** 2
        assert abs(strips - share * count) <= 3 * np.sqrt(count * share * (1 - share))


def test_blue_noise_refuses_a_radius_that_cannot_pack():
    with pytest.raises(ValueError, match=r"radius=0.5 is too large for 100 points"):
        vtex.author.blue_noise(100, radius=0.5)
    with pytest.raises(ValueError, match="count must be"):
        vtex.author.blue_noise(0)


def test_pelt_is_seeded_and_its_strands_have_their_lengths_and_leans():
    """With no droop or curl every strand is straight: its length is length x (1 - variation x)
    within [length (1 - variation), length], its tilt from w within [0.6, 1] x lean, and its
    azimuth the given direction (no spread)."""
    a = vtex.author.pelt(count=200, seed=4, lean=0.5, direction=1.0, direction_spread=0.0, droop=0.0)
    b = vtex.author.pelt(count=200, seed=4, lean=0.5, direction=1.0, direction_spread=0.0, droop=0.0)
    c = vtex.author.pelt(count=200, seed=5, lean=0.5, direction=1.0, direction_spread=0.0, droop=0.0)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[0], c[0])
    P = np.array(a)
    assert np.all(P[:, 0, 2] == 0) and np.all((P[:, 0, :2] >= 0) & (P[:, 0, :2] < 1))
    span = P[:, -1] - P[:, 0]
    L = np.linalg.norm(span, axis=1)
    np.testing.assert_allclose(np.linalg.norm(np.diff(P, axis=1), axis=2).sum(1), L, rtol=1e-12)  # straight
    assert np.all((L >= 0.8 * 0.75 - 1e-12) & (L <= 0.8 + 1e-12)) and np.ptp(L) > 0.15
    tilt = np.arctan2(np.linalg.norm(span[:, :2], axis=1), span[:, 2])
    assert np.all((tilt >= 0.6 * 0.5 - 1e-9) & (tilt <= 0.5 + 1e-9))
    np.testing.assert_allclose(np.arctan2(span[:, 1], span[:, 0]), 1.0, atol=1e-9)


def test_pelt_clumping_draws_tips_to_the_nearest_clump_centre():
    """Upright straight strands: a tip moves from above its root towards the nearest image of
    its clump's centre by the fraction `clumping`, so the horizontal distance of tips to their
    centres is (1 - clumping) x that of the roots (oracle: a periodic nearest-centre search by
    brute force over the blue-noise centres, which pelt draws with its own seed)."""
    kw = dict(count=500, seed=9, lean=0.0, droop=0.0, length_variation=0.0)
    free = np.array(vtex.author.pelt(**kw))
    tight = np.array(vtex.author.pelt(**kw, clumps=10, clumping=0.75))
    roots = free[:, 0, :2]
    np.testing.assert_array_equal(tight[:, 0], free[:, 0])  # the same roots
    seeds = np.random.default_rng(9).integers(2 ** 63, size=2)
    centres = vtex.author.blue_noise(10, int(seeds[1]))
    d = centres[None] - roots[:, None]
    d -= np.round(d)
    near = d[np.arange(len(roots)), np.argmin((d ** 2).sum(-1), axis=1)]
    np.testing.assert_allclose(tight[:, -1, :2] - roots, 0.75 * near, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1])
def test_pelt_texel_has_the_same_density_next_to_the_walls(seed):
    """A leaning, clumped, curled pelt: the mean density of the voxel slabs along the four side
    walls (u or v index 0 or n - 1) matches the interior slabs' within 4 standard errors of a
    slab (observed: 1-2 %); cutting the strands at the walls instead halves it."""
    n = 32
    curves = vtex.author.pelt(count=3000, seed=seed, lean=0.6, direction=0.3, clumps=30, clumping=0.4, curl=1.0)
    D = strands(curves, radius=0.002, resolution=n).level(5)["density"]
    assert D.max() < 1
    columns = D.mean(axis=2)
    slabs = np.concatenate([columns.mean(axis=1), columns.mean(axis=0)])  # u slabs, then v slabs
    walls = slabs[[0, n - 1, n, 2 * n - 1]]
    interior = np.concatenate([slabs[2:n - 2], slabs[n + 2:2 * n - 2]])
    spread = interior.std() / interior.mean()
    assert spread < 0.06
    assert abs(walls.mean() / interior.mean() - 1) < 4 * spread / 2


def test_pelt_refuses_bad_input_naming_the_argument():
    for kw, match in [({"count": 0}, "count must be"), ({"lean": 2.0}, "lean must be <="),
                      ({"length_variation": 1.5}, "length_variation must be <="),
                      ({"clumping": -0.1}, "clumping must be >="),
                      ({"clumps": 5, "count": 3}, r"clumps must be in \[0, 3\]"),
                      ({"length": 0}, "length must be >"), ({"direction": float("nan")}, "direction must be finite")]:
        with pytest.raises(ValueError, match=match):
            vtex.author.pelt(**kw)
    with pytest.raises(TypeError, match="segments must be"):
        vtex.author.pelt(segments=2.5)

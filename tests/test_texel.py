"""Texels: the octree keeps the input exactly, filters it with plain means, prunes empty space,
and the voxelisation of a sphere has the sphere's volume and outward normals.

Oracles: numpy block means of the input grid, the closed-form sphere volume, the radial
direction of a sphere.
"""

from __future__ import annotations

import numpy as np
import pytest

import vtex
from helpers import SPHERE_CENTER, SPHERE_RADIUS


def block_mean(grid: np.ndarray, k: int) -> np.ndarray:
    """Means of the (n / 2^k)^3 blocks of a (n, n, n, ...) grid."""
    n = grid.shape[0]
    r, s = 2 ** k, n // 2 ** k
    return grid.reshape(r, s, r, s, r, s, *grid.shape[3:]).mean(axis=(1, 3, 5))


def voxel_centres(n: int) -> np.ndarray:
    c = (np.arange(n) + 0.5) / n
    return np.stack(np.meshgrid(c, c, c, indexing="ij"), -1)


@pytest.fixture
def random_grid(rng) -> np.ndarray:
    """A 16^3 density with an empty octant, a constant octant and random values elsewhere."""
    d = rng.uniform(0, 1, (16, 16, 16))
    d[:8, :8, :8] = 0.0
    d[8:, 8:, 8:] = 0.5
    return d


# == 12. octree contents ======================================================================
def test_root_density_is_grid_mean(random_grid):
    t = vtex.Texel.from_grid(random_grid)
    assert t.resolution == 16 and t.levels == 4
    assert float(t.density[0]) == pytest.approx(random_grid.mean(), rel=1e-6)  # float32 storage


def test_finest_level_reproduces_the_grid_exactly(random_grid):
    t = vtex.Texel.from_grid(random_grid, tolerance=0.0)
    np.testing.assert_array_equal(t.level(t.levels)["density"], random_grid.astype(np.float32))


def test_collapsed_constant_regions_still_reproduce_the_grid(random_grid):
    """With the default tolerance the constant and empty octants collapse into leaves; the
    dense view of the finest level must still be the input."""
    t = vtex.Texel.from_grid(random_grid)
    np.testing.assert_array_equal(t.level(4)["density"], random_grid.astype(np.float32))


@pytest.mark.parametrize("k", [0, 1, 2, 3])
def test_coarse_levels_are_block_means(random_grid, k):
    t = vtex.Texel.from_grid(random_grid)
    np.testing.assert_allclose(t.level(k)["density"], block_mean(random_grid, k), rtol=2e-6, atol=1e-7)


def test_albedo_is_density_weighted_mean(rng):
    d = rng.uniform(0, 1, (8, 8, 8))
    alb = rng.uniform(0, 1, (8, 8, 8, 3))
    t = vtex.Texel.from_grid(d, albedo=alb, tolerance=0.0)
    np.testing.assert_allclose(t.level(3)["albedo"], alb, rtol=1e-6)
    for k in (0, 1, 2):
        expected = block_mean(d[..., None] * alb, k) / block_mean(d, k)[..., None]
        np.testing.assert_allclose(t.level(k)["albedo"], expected, rtol=1e-5)


def test_empty_regions_are_pruned(sphere32):
    s = sphere32.stats()
    assert s["resolution"] == 32
    assert s["nodes"] < 32 ** 3 / 4  # a sparse octree, not a dense grid
    assert s["bytes"] < s["dense_bytes"]
    # the empty corner of the cube is one leaf: far from the sphere every level reads 0
    assert np.all(sphere32.level(5)["density"][:4, :4, :4] == 0)
    assert vtex.Texel.from_grid(np.zeros((8, 8, 8))).stats()["nodes"] == 1


def test_child_layout(random_grid):
    """Children of node n are child[n] + (x + 2y + 4z) with deeper levels; node 0 is the root."""
    t = vtex.Texel.from_grid(random_grid)
    assert t.level_of[0] == 0
    inner = np.flatnonzero(t.child >= 0)
    assert len(inner) > 0
    for n in inner[:50]:
        kids = t.child[n] + np.arange(8)
        assert np.all(t.level_of[kids] == t.level_of[n] + 1)
        # the parent holds the mean of its eight children
        assert t.density[n] == pytest.approx(t.density[kids].mean(dtype=np.float64), rel=1e-5, abs=1e-7)


# == 12. voxelising a sphere ===================================================================
@pytest.mark.parametrize("n", [32, 64])
def test_sphere_volume(n):
    """Mean density = volume of the sphere, 4/3 pi r^3. The coverage clip(1/2 - f/h) is exact
    for an axis-aligned plane and odd-symmetric about the surface for any plane, so the error
    is second order in h/r: we allow (h/r)^2 relative (1.1% at 32^3, 0.3% at 64^3)."""
    t = vtex.Texel.from_implicit(vtex.implicit.sphere(SPHERE_CENTER, 0.3), n)
    exact = 4 / 3 * np.pi * 0.3 ** 3
    assert float(t.density[0]) == pytest.approx(exact, rel=(1 / n / 0.3) ** 2)


def test_sphere_normals_point_outward(sphere32):
    lv = sphere32.level(5)
    P = voxel_centres(32)
    radial = (P - SPHERE_CENTER) / np.linalg.norm(P - SPHERE_CENTER, axis=-1, keepdims=True)
    shell = (lv["density"] > 0) & (lv["density"] < 1)
    assert shell.sum() > 500
    dots = np.sum(lv["normal"] * radial, axis=-1)[shell]
    assert dots.min() > 0.9
    np.testing.assert_allclose(np.linalg.norm(lv["normal"][shell], axis=-1), 1, atol=1e-6)


def test_gradient_normals_of_a_grid_point_outward():
    """from_grid without normals: the normalised negative density gradient (outward for a solid)."""
    P = voxel_centres(32)
    dist = np.linalg.norm(P - SPHERE_CENTER, axis=-1)
    density = np.clip(0.5 - (dist - SPHERE_RADIUS) * 32, 0, 1)
    lv = vtex.Texel.from_grid(density).level(5)
    shell = (density > 0) & (density < 1)
    dots = np.sum(lv["normal"] * (P - SPHERE_CENTER) / dist[..., None], axis=-1)[shell]
    assert dots.min() > 0.9


def test_implicit_albedo_follows_the_nearest_part():
    red, blue = (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)
    shape = vtex.implicit.sphere([0.3, 0.5, 0.5], 0.15, albedo=red) | vtex.implicit.sphere([0.7, 0.5, 0.5], 0.15,
                                                                                         albedo=blue)
    lv = vtex.Texel.from_implicit(shape, 16).level(4)
    assert np.allclose(lv["albedo"][4, 8, 8], red, atol=1e-6) and np.allclose(lv["albedo"][11, 8, 8], blue, atol=1e-6)


def test_implicit_distance_closed_forms():
    box = vtex.implicit.box([0, 0, 0], [1, 2, 3])
    np.testing.assert_allclose(box([[0, 0, 0], [2, 0, 0], [2, 3, 0], [0.5, 0, 0]]),
                               [-1, 1, np.sqrt(2), -0.5], atol=1e-15)
    s = vtex.implicit.sphere([1, 1, 1], 0.5)
    np.testing.assert_allclose(s([[1, 1, 1], [1, 1, 2]]), [-0.5, 0.5], atol=1e-15)
    np.testing.assert_allclose((s - box)([[1, 1, 1]]), [0.0], atol=1e-15)  # carved: max(-0.5, -(box)=0)


# == 10. bad input ==============================================================================
@pytest.mark.parametrize("grid, match", [
    (np.zeros((12, 12, 12)), "power-of-two"),
    (np.zeros((8, 8, 4)), "cube"),
    (np.zeros((8, 8)), "cube"),
    (np.zeros((0, 0, 0)), "power-of-two"),
    (np.zeros((1024, 1, 1)), "cube"),
    (np.full((8, 8, 8), -0.1), r"\[0, 1\]"),
    (np.full((8, 8, 8), 1.5), r"\[0, 1\]"),
    (np.where(np.eye(8)[:, :, None] > 0, np.nan, 0.5) * np.ones((8, 8, 8)), "finite"),
    (np.full((8, 8, 8), np.inf), "finite"),
], ids=["not-pow2", "not-cubic", "2d", "empty", "flat", "negative", "above-one", "nan", "inf"])
def test_from_grid_refuses_bad_density(grid, match):
    with pytest.raises(ValueError, match=match):
        vtex.Texel.from_grid(grid)


def test_from_grid_refuses_bad_fields():
    d = np.full((8, 8, 8), 0.5)
    with pytest.raises(ValueError, match="normal"):
        vtex.Texel.from_grid(d, normal=np.zeros((8, 8, 8, 2)))
    with pytest.raises(ValueError, match="albedo"):
        vtex.Texel.from_grid(d, albedo=(-0.1, 0.5, 0.5))
    with pytest.raises(ValueError, match="albedo"):
        vtex.Texel.from_grid(d, albedo=np.zeros((4, 4, 4, 3)))
    with pytest.raises(ValueError):
        vtex.Texel.from_grid(d, tolerance=-1.0)


def test_from_implicit_refuses_bad_arguments():
    s = vtex.implicit.sphere(SPHERE_CENTER, 0.3)
    with pytest.raises(ValueError, match="power of two"):
        vtex.Texel.from_implicit(s, 48)
    with pytest.raises(ValueError):
        vtex.Texel.from_implicit(s, 1024)
    with pytest.raises(TypeError):
        vtex.Texel.from_implicit(s, 32.0)
    with pytest.raises(TypeError):
        vtex.Texel.from_implicit("sphere", 32)
    with pytest.raises(ValueError):
        vtex.implicit.sphere(SPHERE_CENTER, 0.0)
    with pytest.raises(ValueError):
        vtex.Texel.from_implicit(s, 16).level(5)


def test_from_implicit_refuses_non_finite_distances_and_negative_albedo():
    with pytest.raises(ValueError, match="non-finite"):
        vtex.Texel.from_implicit(lambda p: np.full(len(p), np.nan), 8)
    with pytest.raises(ValueError, match="returned shape"):
        vtex.Texel.from_implicit(lambda p: np.zeros((len(p), 2)), 8)
    with pytest.raises(ValueError, match="albedo must be non-negative"):
        vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.3), 8, albedo=(-1, 0, 0))


def test_octree_build_refuses_fields_that_are_not_finite():
    """A NaN spread is never <= tolerance: finest voxels got children past the end of the arrays."""
    from vtex import _octree

    classes = np.full((4, 4, 4), 2, np.uint8)
    fields = np.tile(_octree.constant_fields(0.5, (0.8, 0.8, 0.8)), (64, 1))
    fields[7, 4] = np.nan
    constants = np.stack([_octree.constant_fields(0, (0.8,) * 3), _octree.constant_fields(1, (0.8,) * 3)])
    with pytest.raises(ValueError, match="not finite at 1 voxels"):
        _octree.build(classes, np.arange(64), fields, constants, 1e-6)

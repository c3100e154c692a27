"""The octree build of the C++ core (vtex._octree.build) against the numpy one it replaced
(vtex._octree.build_numpy, kept as the independent reference): node for node, bit for bit
(np.array_equal on every array, same dtypes), on random sparse grids, all-empty and all-full
ones, a mesh voxelization, collapsing tolerances, resolutions 1 and 2, and the same errors."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from vtex import _core, _octree
from vtex._voxelize import voxelize_mesh
from vtex.sggx import ISOTROPIC, sggx_from_normals

KEYS = ("child", "density", "normal", "albedo", "sggx", "level_of")
BG = (0.8, 0.8, 0.8)


def constants(bg=BG):
    return np.stack([_octree.constant_fields(0, bg), _octree.constant_fields(1, bg)])


def assert_same_octree(args, tol, threads=None):
    got = _octree.build(*args, tol, threads=threads)
    want = _octree.build_numpy(*args, tol)
    assert set(got) == set(want) == set(KEYS)
    for k in KEYS:
        assert got[k].dtype == want[k].dtype, k
        assert got[k].shape == want[k].shape, k
        assert np.array_equal(got[k], want[k]), f"{k}: {np.count_nonzero(got[k] != want[k])} entries differ"
        assert not got[k].flags.writeable, k
    return got


def random_sparse(rng, n, p_mixed=0.3, p_full=0.3, levels=None):
    """A random class grid and fields for its class-2 voxels; `levels` quantises the fields to
    that many values each (so that nodes collapse under a tolerance)."""
    cls = rng.choice(np.array([0, 1, 2], np.uint8), size=(n, n, n), p=[1 - p_mixed - p_full, p_full, p_mixed])
    index = np.flatnonzero(cls == 2)
    m = len(index)
    q = (lambda x: x) if levels is None else (lambda x: np.round(x * (levels - 1)) / (levels - 1))
    density = q(rng.random(m))
    normal = _octree.normalize(rng.normal(size=(m, 3)))
    normal[rng.random(m) < 0.2] = 0
    if levels is not None:  # one normal, so that only the quantised fields vary
        normal[:] = [0, 0, 1]
    albedo = q(rng.random((m, 3)))
    fields = np.concatenate([density[:, None], normal, albedo, sggx_from_normals(normal.astype(np.float32))], axis=1)
    return cls, index, fields, constants()


@pytest.mark.parametrize("n", [1, 2, 4, 16, 32])
@pytest.mark.parametrize("tol", [0.0, 1e-6, 0.3])
def test_random_sparse_grids(rng, n, tol):
    for p_mixed, p_full in [(0.3, 0.3), (0.02, 0.5), (1.0, 0.0), (0.001, 0.0)]:
        assert_same_octree(random_sparse(rng, n, p_mixed, p_full), tol)


def test_quantised_fields_collapse_alike(rng):
    args = random_sparse(rng, 16, 0.9, 0.0, levels=3)
    tight, loose = assert_same_octree(args, 0.0), assert_same_octree(args, 0.5)
    assert len(loose["child"]) < len(tight["child"])  # the tolerance collapsed nodes


@pytest.mark.parametrize("n", [1, 2, 8, 64])
@pytest.mark.parametrize("full", [0, 1])
def test_all_empty_and_all_full(n, full):
    cls = np.full((n, n, n), full, np.uint8)
    got = assert_same_octree((cls, np.zeros(0, np.int64), np.zeros((0, 13)), constants()), 1e-6)
    assert len(got["child"]) == 1 and got["density"][0] == full


def test_constant_classes_that_differ_only_in_albedo(rng):
    """Classes 0 and 1 mixed with no class-2 voxel: a mixed node with no mixed child."""
    cls = rng.integers(0, 2, size=(8, 8, 8)).astype(np.uint8)
    c = np.stack([_octree.constant_fields(0, (0.2, 0.3, 0.4)), _octree.constant_fields(0.5, (0.9, 0.1, 0.0))])
    for tol in (0.0, 0.45, 1.0):
        assert_same_octree((cls, np.zeros(0, np.int64), np.zeros((0, 13)), c), tol)


def test_mesh_voxelization():
    mesh = trimesh.creation.torus(0.3, 0.12, major_sections=48, minor_sections=24)
    f = voxelize_mesh(mesh, 64)
    m = len(f.index)
    fields = np.concatenate([np.asarray(f.density, np.float64)[:, None], f.normal, f.albedo, f.sggx], axis=1)
    assert fields.shape == (m, 13) and m > 1000
    for tol in (1e-6, 0.05):
        assert_same_octree((f.classes, f.index, fields, constants(f.background)), tol)


def test_the_nodes_do_not_depend_on_threads(rng):
    """Levels of 8192 items and more are split between threads (here the finest voxels' rows,
    the 64^3 level's pyramid and the 32^3 level's statistics)."""
    args = random_sparse(rng, 64, 0.5, 0.3)
    one = assert_same_octree(args, 1e-6, threads=1)
    for threads in (2, 4, 7):
        many = _octree.build(*args, 1e-6, threads=threads)
        assert all(np.array_equal(one[k], many[k]) for k in KEYS)


def test_fields_that_are_not_finite_are_refused_alike(rng):
    cls, index, fields, c = random_sparse(rng, 8, 0.5, 0.2)
    fields[3, 5] = np.inf
    fields[9, 0] = np.nan
    for build in (_octree.build, _octree.build_numpy):
        with pytest.raises(ValueError, match="not finite at 2 voxels"):
            build(cls, index, fields, c, 1e-6)
    bad = c.copy()
    bad[1, 4] = np.nan
    for build in (_octree.build, _octree.build_numpy):
        with pytest.raises(ValueError, match="not finite at 0 voxels"):
            build(cls, index, np.full_like(fields, 0.5), bad, 1e-6)


def test_too_many_nodes_is_refused_with_the_numpy_message(rng):
    """2^31 nodes do not fit a 512^3 texel; the core's limit is lowered to see the message."""
    cls, index, fields, c = random_sparse(rng, 8, 1.0, 0.0)
    nodes = len(_octree.build(cls, index, fields, c, 0.0)["child"])
    with pytest.raises(ValueError, match=f"the octree would have {nodes} nodes, more than 32-bit indices hold; "
                                         "lower the resolution"):
        _core.octree_build(cls, index, fields, c, ISOTROPIC.astype(np.float64), 0.0, 1, nodes)
    assert len(_core.octree_build(cls, index, fields, c, ISOTROPIC.astype(np.float64), 0.0, 1, nodes + 1)["child"]) \
        == nodes


def test_an_index_that_does_not_match_the_classes_is_refused(rng):
    cls, index, fields, c = random_sparse(rng, 8, 0.5, 0.2)
    iso = ISOTROPIC.astype(np.float64)
    with pytest.raises(ValueError, match="index lists"):
        _core.octree_build(cls, index[:-1], fields[:-1], c, iso, 0.0)
    shifted = index.copy()
    shifted[0] = np.flatnonzero(cls != 2)[0]
    with pytest.raises(ValueError, match="class-2 voxels|increasing"):
        _core.octree_build(cls, np.sort(shifted), fields, c, iso, 0.0)


@pytest.mark.slow
def test_the_demo_texels_builds():
    """The two builds of vtex.demo.demo_texel(128): 2M listed voxels, threads at work."""
    import vtex.demo

    calls, fast = [], _octree.build
    _octree.build = lambda *args, **kw: calls.append(args) or fast(*args, **kw)
    try:
        vtex.demo.demo_texel(128)
    finally:
        _octree.build = fast
    assert len(calls) == 2 and len(calls[1][1]) > 2_000_000
    for args in calls:
        assert_same_octree(args[:4], args[4])


def test_classes_past_two_are_refused_before_the_core_reads_them():
    """The core reads classes 0, 1 and 2 only: another value is a ValueError, not a crash."""
    from vtex import _octree

    constants = np.stack([_octree.constant_fields(0, (0.5, 0.5, 0.5)), _octree.constant_fields(1, (0.5, 0.5, 0.5))])
    with pytest.raises(ValueError, match="voxel classes must be 0, 1 or 2, got 3"):
        _octree.build(np.full((2, 2, 2), 3, np.uint8), np.zeros(0, np.int64), np.zeros((0, 13)), constants, 0.0)

"""Library variants (vtex.library.rotated, shifted, varied) without dense fields: equal, node
for node, to the densify + rebuild path they replaced (vtex.library._variant_dense, kept as the
reference), and their finest level equal to numpy's rot90/roll of the original's."""

from __future__ import annotations

import numpy as np
import pytest

import vtex
import vtex.demo
from vtex.library import _variant, _variant_dense, rotated, shifted, varied

KEYS = ("child", "density", "normal", "albedo", "sggx", "level_of")


def quantised_texel(n, tol, seed=3):
    """A random texel whose leaves collapse under `tol` (coarse listed leaves) and whose voxel
    (0, 0, 0) differs from the plain background."""
    rng = np.random.default_rng(seed)
    levels = np.array([0.0, 0.5, 1.0])
    d = levels[rng.integers(0, 3, size=(n, n, n))]
    d[: n // 2, : n // 2] = 0  # an empty quarter: plain leaves
    normal = np.zeros((n, n, n, 3))
    normal[d > 0] = [0, 0.6, 0.8]
    normal[::2, 1::2][d[::2, 1::2] > 0] = [1, 0, 0]
    albedo = np.broadcast_to(np.array([0.8, 0.8, 0.8]), (n, n, n, 3)).copy()
    albedo[rng.random((n, n, n)) < 0.1] = [0.1, 0.5, 0.9]
    return vtex.Texel.from_grid(d, normal, albedo, tolerance=tol)


@pytest.fixture(scope="module")
def texels():
    shape = vtex.implicit.sphere([0.3, 0.6, 0.3], 0.2, albedo=(1, 0, 0)) | \
        vtex.implicit.box([0.75, 0.3, 0.2], [0.1, 0.15, 0.2], albedo=(0, 0, 1))
    full = np.ones((4, 4, 4))
    return {"lumpy": vtex.Texel.from_implicit(shape, 32), "demo": vtex.demo.demo_texel(32),
            "quantised": quantised_texel(16, 0.3), "quantised_tight": quantised_texel(8, 0.0, seed=5),
            "n1": vtex.Texel.from_grid(np.full((1, 1, 1), 0.4)), "n2": quantised_texel(2, 0.0, seed=7),
            "empty": vtex.Texel.from_grid(np.zeros((8, 8, 8))),
            "full": vtex.Texel.from_grid(full, normal=np.zeros((4, 4, 4, 3)))}


def assert_equal_texels(a, b):
    assert a.resolution == b.resolution
    for k in KEYS:
        x, y = getattr(a, k), getattr(b, k)
        assert x.dtype == y.dtype and x.shape == y.shape, k
        assert np.array_equal(x, y), f"{k}: {np.count_nonzero(x != y)} entries differ"
    for lv in {0, a.levels // 2, a.levels}:  # and so their dense levels
        fa, fb = a.level(lv), b.level(lv)
        assert all(np.array_equal(fa[k], fb[k]) for k in fa)


LOOKS = [(0, 0, 0), (1, 0, 0), (2, 0, 0), (3, 0, 0), (0, 3, -5), (1, -1, 7), (2, 37, -70), (3, -100, 33), (1, 64, 64)]


@pytest.mark.parametrize("name", ["lumpy", "demo", "quantised", "quantised_tight", "n1", "n2", "empty", "full"])
def test_variants_equal_the_densify_and_rebuild_path(texels, name):
    t = texels[name]
    for q, du, dv in LOOKS:
        assert_equal_texels(_variant(t, q, du, dv), _variant_dense(t, q, du, dv))


def test_the_finest_level_is_numpys_rot90_and_roll(texels):
    """An oracle independent of both paths: densities move as np.rot90 then np.roll move them,
    normals turn by (x, y) -> (-y, x)."""
    t = texels["lumpy"]
    f = t.level(t.levels)
    for q, du, dv in [(1, 0, 0), (3, 5, -9), (2, -40, 3)]:
        g = varied(t, q, du, dv).level(t.levels)
        want = np.roll(np.rot90(f["density"], q, axes=(0, 1)), (du, dv), axis=(0, 1))
        assert np.array_equal(g["density"], want)
        n = np.roll(np.rot90(f["normal"], q, axes=(0, 1)), (du, dv), axis=(0, 1))
        for _ in range(q):
            n = np.stack([-n[..., 1], n[..., 0], n[..., 2]], -1)
        assert np.allclose(g["normal"], n, atol=1e-6)


def test_public_variants_and_their_metadata(texels):
    t = texels["lumpy"]
    t.metadata.update(source="test", rotation_quarter_turns=1, shift_voxels=[2, -1])
    try:
        for q in (-5, -1, 0, 1, 2, 3, 4, 7):
            r = rotated(t, q)
            assert_equal_texels(r, _variant_dense(t, q % 4, 0, 0))
            assert r.metadata["rotation_quarter_turns"] == (1 + q) % 4 and r.metadata["source"] == "test"
            assert r.metadata["shift_voxels"] == [2, -1]
        s = shifted(t, -33, 70)
        assert_equal_texels(s, _variant_dense(t, 0, -33, 70))
        assert s.metadata["shift_voxels"] == [-31, 69] and s.metadata["rotation_quarter_turns"] == 1
        v = varied(t, 3, 5, -100)
        assert_equal_texels(v, _variant_dense(t, 3, 5, -100))
        assert v.metadata["rotation_quarter_turns"] == 0 and v.metadata["shift_voxels"] == [7, -101]
        # two rebuilds renormalise the normals twice (float32): only the densities must agree
        a, b = varied(t, 1, 3, -2), shifted(rotated(t, 1), 3, -2)
        assert np.array_equal(a.level(t.levels)["density"], b.level(t.levels)["density"])
    finally:
        for k in ("source", "rotation_quarter_turns", "shift_voxels"):
            t.metadata.pop(k)


def test_library_variants_equal_the_reference(texels):
    lib = vtex.TexelLibrary()
    lib.add("q", texels["quantised"])
    names = lib.add_variants("q", count=6, seed=2, jitter=5)
    rng = np.random.default_rng(2)
    for name in names:  # the draws of add_variants, replayed
        q, du, dv = int(rng.integers(0, 4)), int(rng.integers(-5, 6)), int(rng.integers(-5, 6))
        ref = _variant_dense(_variant_dense(texels["quantised"], q, 0, 0), 0, du, dv)
        assert_equal_texels(lib[name], ref)


def test_library_load_shows_a_bar_when_asked(texels, tmp_path, capsys):
    lib = vtex.TexelLibrary()
    lib.add("lumpy", texels["lumpy"])
    lib.add("demo", texels["demo"])
    path = lib.save(tmp_path / "two.vtexlib")
    capsys.readouterr()
    assert vtex.TexelLibrary.load(path).names() == ["lumpy", "demo"]
    assert capsys.readouterr().err == ""
    back = vtex.TexelLibrary.load(path, progress=True)
    out = capsys.readouterr()
    assert back.names() == ["lumpy", "demo"] and back["demo"] == texels["demo"]
    assert "library" in out.err and "lumpy" in out.err and "demo" in out.err and "/2" in out.err and out.out == ""


def test_variants_of_an_octree_stored_depth_first(texels):
    """The file format allows any node order that keeps each node's eight children together
    and after it; the sparse path follows the child links, not the storage order."""
    t = texels["lumpy"]
    order, new_child = [0], {}

    def place(node):  # the children's block is allocated when their parent is visited
        if t.child[node] < 0:
            return
        new_child[node] = len(order)
        kids = [int(t.child[node]) + k for k in range(8)]
        order.extend(kids)
        for k in kids:
            place(k)

    place(0)
    order = np.array(order)
    child = np.array([new_child.get(int(o), -1) for o in order], np.int32)
    dfs = vtex.Texel(child, t.density[order], t.normal[order], t.albedo[order], t.level_of[order], t.resolution,
                     sggx=t.sggx[order])
    assert not np.array_equal(dfs.level_of, np.sort(dfs.level_of))  # not level by level
    assert np.array_equal(dfs.level(t.levels)["density"], t.level(t.levels)["density"])
    for q, du, dv in [(0, 0, 0), (1, 5, -3), (3, -40, 17)]:
        assert_equal_texels(_variant(dfs, q, du, dv), _variant_dense(t, q, du, dv))

"""The volume voxelizer's column coverage (C++ core) and the sparse octree it feeds: exact
coverage along w against closed forms, edges and vertices on column centres counted once,
the winding-number fallback at holes, overlapping shells against manifold3d's union, and the
octree's levels against block means of its finest level."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import vtex
from vtex import _core
from vtex._voxelize import _volume_fraction
from vtex.author import mesh_boolean


def coverage(mesh: trimesh.Trimesh, n: int, s: int, threads: int = 2):
    V = np.ascontiguousarray(mesh.vertices, np.float64)
    F = np.ascontiguousarray(mesh.faces, np.int64)
    cov = np.empty((n, n, n), np.float32)
    unbalanced = np.empty((n, n), np.int32)
    _core.column_coverage(V, F, n, s, threads, cov, unbalanced)
    return cov, unbalanced


def overlap(a0, a1, b0, b1):
    return np.clip(np.minimum(a1, b1) - np.maximum(a0, b0), 0, None)


def test_coverage_along_w_is_exact_for_a_box():
    """A box whose u, v faces lie on voxel faces and whose w extent is arbitrary: every voxel's
    coverage is its overlap with [z0, z1] in w, a closed form."""
    n, z0, z1 = 16, 0.3137, 0.8123
    box = trimesh.creation.box(bounds=[[0.25, 0.125, z0], [0.75, 0.5, z1]])
    cov, unbalanced = coverage(box, n, 3)
    k = np.arange(n)
    along_w = overlap(k / n, (k + 1) / n, z0, z1) * n
    inside_uv = np.zeros((n, n))
    inside_uv[4:12, 2:8] = 1
    np.testing.assert_allclose(cov, inside_uv[:, :, None] * along_w[None, None], atol=2e-6)
    assert not unbalanced.any()


def test_edges_and_vertices_on_column_centres_are_counted_once():
    """A box whose corners, edges and face diagonals pass exactly through column centres: the
    top-left rule gives every column through a shared edge or vertex one crossing, so no column
    is unbalanced, and the 8 x 8 columns of the u, v extent count as 7 x 7 half-open ones, the
    box's true area."""
    n, s = 8, 2
    m = n * s
    lo, hi = 3.5 / m, 10.5 / m  # column centres sit at (a + 1/2) / m
    box = trimesh.creation.box(bounds=[[lo, lo, 0.2], [hi, hi, 0.7]])
    cov, unbalanced = coverage(box, n, s)
    assert not unbalanced.any()
    assert cov.sum() / n ** 3 == pytest.approx(box.volume, rel=1e-6)
    for angle in (np.pi / 4, np.pi / 2):  # diagonals, then edges swapped, through the same centres
        turned = box.copy()
        turned.apply_transform(trimesh.transformations.rotation_matrix(angle, [0, 0, 1], [0.5, 0.5, 0]))
        assert not coverage(turned, n, s)[1].any()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_volume_of_rotated_spheres_and_tori_matches_trimesh(seed):
    rng = np.random.default_rng(seed)
    R = trimesh.transformations.random_rotation_matrix(rng.uniform(size=3))
    for mesh in (trimesh.creation.icosphere(subdivisions=4, radius=0.35),
                 trimesh.creation.torus(0.3, 0.1, major_sections=64, minor_sections=32)):
        mesh = mesh.copy()
        mesh.apply_transform(R)
        mesh.apply_translation([0.5, 0.5, 0.5])
        cov, unbalanced = coverage(mesh, 32, 4)
        assert not unbalanced.any()
        assert cov.sum() / 32 ** 3 == pytest.approx(mesh.volume, rel=1e-3)  # u, v sampled by 128 columns


def test_threads_give_identical_coverage():
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.4)
    mesh.apply_translation([0.5, 0.5, 0.5])
    one, _ = coverage(mesh, 16, 4, threads=1)
    three, _ = coverage(mesh, 16, 4, threads=3)
    assert np.array_equal(one, three)


def test_a_hole_falls_back_to_winding_numbers():
    """A sphere missing one face: the columns through the hole do not balance, the winding
    number decides their voxels, and the volume stays that of the closed sphere."""
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.4)
    ball.apply_translation([0.5, 0.5, 0.5])
    top = int(np.argmax(ball.triangles_center[:, 2]))
    holed = trimesh.Trimesh(ball.vertices, np.delete(ball.faces, top, axis=0), process=False)
    n, s = 32, 4
    _, unbalanced = coverage(holed, n, s)
    assert unbalanced.any()
    V, F = np.asarray(holed.vertices), np.asarray(holed.faces, np.int64)
    frac = _volume_fraction(V, F, n, s, progress=False)
    assert frac.sum() / n ** 3 == pytest.approx(ball.volume, rel=0.01)
    texel = vtex.Texel.from_mesh(holed, resolution=n, mode="volume", bounds=[[0, 0, 0], [1, 1, 1]])
    assert float(texel.density[0]) == pytest.approx(ball.volume, rel=0.01)


def test_overlapping_shells_count_once():
    """Two overlapping closed spheres in one mesh (winding number 2 where they overlap) voxelize
    like their union, computed by manifold3d."""
    a = trimesh.creation.icosphere(subdivisions=4, radius=0.25)
    a.apply_translation([0.4, 0.5, 0.5])
    b = a.copy()
    b.apply_translation([0.2, 0, 0])
    both = trimesh.util.concatenate([a, b])
    cov, unbalanced = coverage(both, 32, 4)
    assert not unbalanced.any()
    assert cov.sum() / 32 ** 3 == pytest.approx(mesh_boolean(a, b, "union").volume, rel=1e-3)


def test_mesh_octree_levels_are_block_means_of_the_finest():
    """The sparse build's inner nodes against an independent reduction of its finest level."""
    mesh = trimesh.creation.torus(1.0, 0.35, major_sections=48, minor_sections=24)
    texel = vtex.Texel.from_mesh(mesh, resolution=32)
    fine = texel.level(texel.levels)
    for k in range(texel.levels):
        b = 2 ** (texel.levels - k)
        r = 2 ** k
        mean = fine["density"].reshape(r, b, r, b, r, b).mean(axis=(1, 3, 5))
        np.testing.assert_allclose(texel.level(k)["density"], mean, atol=1e-6)
        dn = (fine["density"][..., None] * fine["normal"]).reshape(r, b, r, b, r, b, 3).sum(axis=(1, 3, 5))
        norm = np.linalg.norm(dn, axis=-1, keepdims=True)
        expected = np.divide(dn, norm, out=np.zeros_like(dn), where=norm > 1e-6)
        got = texel.level(k)["normal"]
        solid = norm[..., 0] > 1e-3
        np.testing.assert_allclose(got[solid], expected[solid], atol=1e-4)


def test_sparse_octree_matches_for_a_grid_and_its_mesh_path():
    """The same fields given densely (from_grid) and sparsely (from_mesh's route, from_sparse of
    voxelize_mesh) build the same octree, node for node; from_mesh is that route."""
    mesh = trimesh.creation.icosphere(subdivisions=3)
    f = vtex.author.voxelize_mesh(mesh, 16)
    sparse = vtex.Texel.from_sparse(f)
    assert sparse == vtex.Texel.from_mesh(mesh, 16)
    n = 16
    d = np.where(f.classes == 1, 1.0, 0.0).ravel()
    nrm, alb, S = np.zeros((n ** 3, 3)), np.tile(f.background, (n ** 3, 1)), np.tile(vtex.sggx.ISOTROPIC, (n ** 3, 1))
    d[f.index], nrm[f.index], alb[f.index], S[f.index] = f.density, f.normal, f.albedo, f.sggx
    dense = vtex.Texel.from_grid(d.reshape(n, n, n), nrm.reshape(n, n, n, 3), alb.reshape(n, n, n, 3),
                                 sggx=S.reshape(n, n, n, 6))
    assert np.array_equal(sparse.child, dense.child)
    for name in ("density", "normal", "albedo", "sggx"):
        np.testing.assert_allclose(getattr(sparse, name), getattr(dense, name), atol=1e-6)


def test_sparse_fields_of_a_mesh_hold_its_volume_in_their_types():
    """SparseFields' fields, dtypes and shapes from a small closed mesh; its volume (class-1
    voxels and the class-2 densities) against trimesh's mesh volume, in texel units."""
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=0.3)
    n = 32
    f = vtex.author.voxelize_mesh(mesh, n, bounds=[[-0.5, -0.5, -0.5], [0.5, 0.5, 0.5]])
    assert f._fields[:7] == ("classes", "index", "density", "normal", "albedo", "sggx", "background")
    assert f.classes.shape == (n, n, n) and f.classes.dtype == np.uint8 and set(np.unique(f.classes)) == {0, 1, 2}
    m = len(f.index)
    assert f.index.dtype == np.int64 and np.all(np.diff(f.index) > 0)
    assert np.array_equal(f.index, np.flatnonzero(f.classes == 2))
    for name, shape in (("density", (m,)), ("normal", (m, 3)), ("albedo", (m, 3)), ("sggx", (m, 6)),
                        ("background", (3,)), ("scale", (3,)), ("offset", (3,))):
        assert getattr(f, name).shape == shape and getattr(f, name).dtype == np.float64, name
    assert f.mode == "volume" and np.all((f.density >= 0) & (f.density <= 1))
    length = np.linalg.norm(f.normal, axis=1)
    assert np.all((np.abs(length - 1) < 1e-6) | (length == 0)) and vtex.sggx.is_sggx(f.sggx)
    volume = (np.count_nonzero(f.classes == 1) + f.density.sum()) / n ** 3
    assert volume == pytest.approx(mesh.volume, rel=0.01)
    t = vtex.Texel.from_sparse(tuple(f)[:7])  # its first seven fields are enough
    assert float(t.density[0]) == pytest.approx(volume, rel=1e-6)


def test_from_sparse_refuses_inconsistent_fields():
    classes = np.zeros((4, 4, 4), np.uint8)
    classes[1, 1, 1] = 2
    good = (classes, np.array([21]), [0.5], [[0, 0, 1.0]], [[0.5] * 3], [[0, 0, 1.0, 0, 0, 0]], (0.8,) * 3)
    assert vtex.Texel.from_sparse(good).resolution == 4
    with pytest.raises(ValueError, match="index must list the class-2 voxels"):
        vtex.Texel.from_sparse((classes, np.array([22]), *good[2:]))
    with pytest.raises(ValueError, match="uint8 cube"):
        vtex.Texel.from_sparse((classes[:3, :3, :3], *good[1:]))
    with pytest.raises(ValueError, match="normal must have shape"):
        vtex.Texel.from_sparse((*good[:3], [[0, 0, 1.0]] * 2, *good[4:]))
    with pytest.raises(ValueError, match="invalid texel: density"):  # the constructor's rules, node by node
        vtex.Texel.from_sparse((*good[:2], [1.5], *good[3:]))


def test_column_coverage_refuses_bad_arrays():
    V = np.zeros((3, 3))
    cov, op = np.empty((4, 4, 4), np.float32), np.empty((4, 4), np.int32)
    with pytest.raises(ValueError, match="out of range"):
        _core.column_coverage(V, np.array([[0, 1, 3]], np.int64), 4, 2, 1, cov, op)
    with pytest.raises(ValueError, match="must be"):
        _core.column_coverage(V, np.array([[0, 1, 2]], np.int64), 8, 2, 1, cov, op)


@pytest.mark.slow
def test_512_cubed_voxelizes_within_memory():
    """The largest resolution: a torus at 512^3 (about 2 GB peak, measured in tools/bench.py),
    its volume still that of the mesh."""
    mesh = trimesh.creation.torus(1.0, 0.35, major_sections=160, minor_sections=80)
    texel = vtex.Texel.from_mesh(mesh, resolution=512)
    assert texel.resolution == 512
    assert float(texel.density[0]) / texel.metadata["scale"][0] ** 3 == pytest.approx(mesh.volume, rel=1e-3)
    assert texel.stats()["ratio"] < 0.05


def test_every_wall_voxel_of_a_unit_box_has_an_outward_normal():
    """The default fit puts a unit box exactly on the texel's walls, the upper ones (u, v, w = 1)
    included: every voxel on every wall holds surface samples, so a non-zero normal, and it
    points out of the box (positive along each wall's outward axis, the mean of the faces at
    edges and corners)."""
    n = 32
    texel = vtex.Texel.from_mesh(trimesh.creation.box(extents=[1, 1, 1]), resolution=n)
    N = texel.level(texel.levels)["normal"]
    for axis in range(3):
        for index, outward in ((0, -1.0), (n - 1, 1.0)):
            wall = np.take(N, index, axis=axis)  # (n, n, 3)
            assert np.all(np.linalg.norm(wall, axis=-1) > 0.99), (axis, index)
            assert np.all(outward * wall[..., axis] > 0.5), (axis, index)
    inner = N[1:-1, 1:-1, 1:-1]
    assert not np.any(inner), "only the voxels on the walls hold the surface"


def test_progress_shows_the_stages_and_the_octree(capsys):
    """progress=True: bars on stderr for the voxelizer's stages and the octree build (the long
    steps of from_mesh, from_implicit and strands), nothing on stdout; nothing without it."""
    import trimesh

    from vtex.author import strands

    ball = trimesh.creation.icosphere(subdivisions=2)
    vtex.Texel.from_mesh(ball, resolution=16)
    assert capsys.readouterr().err == ""
    vtex.Texel.from_mesh(ball, resolution=16, progress=True)
    err = capsys.readouterr().err
    assert "voxelize" in err and "coverage" in err and "octree build, 16^3" in err
    vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.3), 16, progress=True)
    assert "octree build, 16^3" in capsys.readouterr().err
    strands([np.array([[0.5, 0.5, 0.0], [0.5, 0.5, 1.0]])], radius=0.01, resolution=16, progress=True)
    out = capsys.readouterr()
    assert "strands" in out.err and "samples" in out.err and "octree build" in out.err and out.out == ""


def test_progress_bars_of_shells_meshes_bakes_and_cell_views(capsys, tmp_path):
    """progress=True on from_surface, extract_mesh, bake and viz.cells: a bar on stderr naming
    the step, the same results as without it (the bake samples in slabs then), nothing without."""
    pytest.importorskip("pyvista")
    from vtex import viz

    tex = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.4), 16)
    grid = vtex.surfaces.plane(size=2, cells=(4, 4))
    quiet = vtex.Shell.from_surface(grid, 0.3, tex, kind="tricubic")
    shell = vtex.Shell.from_surface(grid, 0.3, tex, kind="tricubic", progress=True)
    err = capsys.readouterr().err
    assert "shell" in err and "4 x 4 tricubic cells" in err and "texels laid" in err
    for a, b in zip(quiet.deformations, shell.deformations):
        np.testing.assert_array_equal(a.params, b.params)
    mesh = shell.extract_mesh(target_faces=300, path=tmp_path / "m.ply", progress=True)
    err = capsys.readouterr().err
    assert f"iso-surfaces of {len(shell.texels)} texel" in err and "16 cells" in err and "decimation to 300" in err
    assert "writing m.ply" in err
    assert len(mesh.faces) == 300
    a, b = shell.bake(resolution=24), shell.bake(resolution=24, progress=True)
    assert "bake" in capsys.readouterr().err
    for name in ("density", "albedo", "cell"):
        np.testing.assert_array_equal(a[name], b[name])
    cells = viz.cells(shell, progress=True)
    assert "cells" in capsys.readouterr().err and cells.n_cells > 0
    viz.cells(shell), shell.bake(resolution=8), shell.extract_mesh()
    assert capsys.readouterr().err == ""

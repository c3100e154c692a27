"""Texels from meshes: volume fractions against trimesh's mesh volumes, surface areas against
closed forms, implicit against mesh voxelization of the same shape, and argument checks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

import vtex
from vtex.author import fit_to_texel, voxelize_mesh


def _pyvista_mesh(name: str) -> Path:
    pv = pytest.importorskip("pyvista")
    return Path(pv.__file__).parent / "examples" / name


def _closed_meshes():
    yield "icosphere", trimesh.creation.icosphere(subdivisions=5)
    yield "torus", trimesh.creation.torus(1.0, 0.35, major_sections=128, minor_sections=64)
    for name in ("ant.ply", "nut.ply", "sphere.ply"):
        yield name, _pyvista_mesh(name)


def texel_volume(texel: vtex.Texel) -> float:
    """Sum of density times voxel volume, in mesh units (undoing the fit's uniform scale)."""
    scale = texel.metadata["scale"][0]
    return float(texel.density[0]) / scale ** 3  # the root holds the mean density of the unit cube


@pytest.mark.slow
@pytest.mark.parametrize("name", ["icosphere", "torus", "ant.ply", "nut.ply", "sphere.ply"])
def test_volume_matches_the_mesh_volume_within_one_percent(name):
    """Acceptance: total density x voxel volume equals trimesh's mesh volume within 1 % at 128^3."""
    mesh = dict(_closed_meshes())[name]
    reference = vtex.author.load_mesh(mesh)
    assert reference.is_volume
    texel = vtex.Texel.from_mesh(mesh, resolution=128)
    assert texel.metadata["mode"] == "volume"
    assert texel_volume(texel) == pytest.approx(reference.volume, rel=0.01)


def test_small_sphere_volume_at_low_resolution():
    """Fast version of the above: 1 % at 32^3 still holds for a sphere (fractional coverage)."""
    ball = trimesh.creation.icosphere(subdivisions=4)
    texel = vtex.Texel.from_mesh(ball, resolution=32)
    assert texel_volume(texel) == pytest.approx(ball.volume, rel=0.01)


def test_mesh_sphere_agrees_with_the_implicit_sphere():
    """The same ball as a mesh (diameter 1, resting on w = 0) and as a signed distance: the
    densities differ only in the boundary voxels, by less than one voxel's coverage on average."""
    n = 64
    mesh = vtex.Texel.from_mesh(trimesh.creation.icosphere(subdivisions=5), resolution=n)
    implicit = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.5), resolution=n)
    a, b = mesh.level(mesh.levels)["density"], implicit.level(implicit.levels)["density"]
    diff = np.abs(a - b)
    boundary = (a > 0) & (a < 1) | (b > 0) & (b < 1)
    assert diff[~boundary].max() == 0  # inside and outside agree exactly
    assert diff[boundary].mean() < 0.1  # stated tolerance: a tenth of a voxel on average at the surface
    assert a.sum() == pytest.approx(b.sum(), rel=0.01)


def test_sphere_normals_point_outward():
    texel = vtex.Texel.from_mesh(trimesh.creation.icosphere(subdivisions=4), resolution=32)
    level = texel.level(texel.levels)
    n = texel.resolution
    c = (np.arange(n) + 0.5) / n
    P = np.stack(np.meshgrid(c, c, c, indexing="ij"), -1)
    radial = P - 0.5
    radial /= np.linalg.norm(radial, axis=-1, keepdims=True)
    has = np.linalg.norm(level["normal"], axis=-1) > 0.5
    assert has.sum() > 1000
    assert np.einsum("...k,...k", level["normal"], radial)[has].min() > 0.9


def test_surface_mode_density_is_area_times_thickness():
    """An open square sheet of side 1 in the plane w = 0.3: total density x h^3 = area x
    thickness (closed form), normals along w."""
    sheet = trimesh.Trimesh([[0, 0, 0.3], [1, 0, 0.3], [1, 1, 0.3], [0, 1, 0.3]], [[0, 1, 2], [0, 2, 3]])
    n, thickness = 32, 0.5 / 32  # half a voxel: no voxel saturates
    texel = vtex.Texel.from_mesh(sheet, resolution=n, mode="surface", thickness=thickness,
                                 bounds=[[0, 0, 0], [1, 1, 1]])
    level = texel.level(texel.levels)
    assert level["density"].sum() / n ** 3 == pytest.approx(1.0 * thickness, rel=0.02)
    filled = level["density"] > 0
    assert np.all(np.abs(level["normal"][filled][:, 2]) > 0.999)
    assert np.all(np.argwhere(filled)[:, 2] == int(0.3 * n))  # one layer of voxels, where the sheet is


def test_auto_mode_chooses_by_watertightness():
    closed = voxelize_mesh(trimesh.creation.box(), 16)
    sheet = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    assert closed.mode == "volume"
    assert voxelize_mesh(sheet, 16).mode == "surface"


def test_open_pyvista_airplane_voxelizes_as_a_surface():
    texel = vtex.Texel.from_mesh(_pyvista_mesh("airplane.ply"), resolution=32)
    assert texel.metadata["mode"] == "surface"
    assert 0 < float(texel.density[0]) < 0.2


def test_face_colours_become_albedo():
    box = trimesh.creation.box()
    box.visual.face_colors = np.tile([255, 0, 0, 255], (len(box.faces), 1))
    texel = vtex.Texel.from_mesh(box, resolution=16)
    level = texel.level(texel.levels)
    surface = np.linalg.norm(level["normal"], axis=-1) > 0
    np.testing.assert_allclose(level["albedo"][surface], np.tile([1.0, 0.0, 0.0], (surface.sum(), 1)), atol=1e-6)


def test_fit_keeps_aspect_and_rests_on_the_floor():
    scale, offset = fit_to_texel(np.array([-1.0, 0.0, 2.0]), np.array([1.0, 0.5, 2.5]))
    lo = scale * np.array([-1.0, 0.0, 2.0]) + offset
    hi = scale * np.array([1.0, 0.5, 2.5]) + offset
    np.testing.assert_allclose(scale, 0.5)
    np.testing.assert_allclose(lo, [0.0, 0.375, 0.0])
    np.testing.assert_allclose(hi, [1.0, 0.625, 0.25])


def test_bad_meshes_are_refused(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        vtex.Texel.from_mesh(tmp_path / "missing.obj", resolution=16)
    with pytest.raises(ValueError, match="no faces"):
        vtex.Texel.from_mesh(trimesh.Trimesh(np.zeros((3, 3)), np.zeros((0, 3), int)), resolution=16)
    bad = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, np.nan, 0]], [[0, 1, 2]], process=False)
    with pytest.raises(ValueError, match="non-finite"):
        vtex.Texel.from_mesh(bad, resolution=16)
    degenerate = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]], process=False)
    with pytest.raises(ValueError, match="degenerate"):
        vtex.Texel.from_mesh(degenerate, resolution=16)
    garbage = tmp_path / "garbage.ply"
    garbage.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\n")
    with pytest.raises(ValueError, match="garbage.ply"):
        vtex.Texel.from_mesh(garbage, resolution=16)
    with pytest.raises(ValueError, match="mode"):
        vtex.Texel.from_mesh(trimesh.creation.box(), resolution=16, mode="solid")
    with pytest.raises(ValueError, match="power of two"):
        vtex.Texel.from_mesh(trimesh.creation.box(), resolution=24)
    with pytest.raises(TypeError, match="trimesh"):
        vtex.Texel.from_mesh(42, resolution=16)


@pytest.mark.parametrize("op", ["union", "intersection", "difference"])
def test_mesh_booleans_agree_with_implicit_csg(op):
    """Acceptance: CSG of implicit shapes and manifold3d's boolean of the equivalent meshes
    voxelize to the same texel (same fit: explicit bounds). Stated tolerance: identical away
    from the surface, within 0.15 of a voxel's coverage on average at it (the implicit coverage
    clip(1/2 - f/h) is a one-dimensional estimate, off at the box's edges and corners, where the
    mesh's sub-sampled coverage is not), and 1 % in volume."""
    from vtex.author import mesh_boolean

    cube_m = trimesh.creation.box(extents=[0.5, 0.5, 0.5])
    cube_m.apply_translation([0.5, 0.5, 0.45])
    ball_m = trimesh.creation.icosphere(subdivisions=5, radius=0.3)
    ball_m.apply_translation([0.62, 0.55, 0.6])
    cube_i = vtex.implicit.box([0.5, 0.5, 0.45], [0.25, 0.25, 0.25])
    ball_i = vtex.implicit.sphere([0.62, 0.55, 0.6], 0.3)
    implicit = {"union": cube_i | ball_i, "intersection": cube_i & ball_i, "difference": cube_i - ball_i}[op]
    n = 64
    a = vtex.Texel.from_mesh(mesh_boolean(cube_m, ball_m, op), resolution=n, mode="volume",
                             bounds=[[0, 0, 0], [1, 1, 1]])
    b = vtex.Texel.from_implicit(implicit, n)
    da, db = a.level(a.levels)["density"], b.level(b.levels)["density"]
    boundary = (da > 0) & (da < 1) | (db > 0) & (db < 1)
    assert np.abs(da - db)[~boundary].max() == 0
    assert np.abs(da - db)[boundary].mean() < 0.15
    assert da.sum() == pytest.approx(db.sum(), rel=0.01)


def test_mesh_boolean_refuses_open_meshes():
    from vtex.author import mesh_boolean

    sheet = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    with pytest.raises(ValueError, match="closed manifold"):
        mesh_boolean(trimesh.creation.box(), sheet, "union")
    with pytest.raises(ValueError, match="op"):
        mesh_boolean(trimesh.creation.box(), trimesh.creation.box(), "xor")


# == reflectance ellipsoids ==========================================================================
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_plane_patch_gives_a_flat_disc_along_its_normal(seed):
    """Oracle: a flat patch's normals are all +-n, so S = n n^T and the ellipsoid is a disc
    whose short axis is n; under random rotations the disc turns with the patch."""
    from scipy.spatial.transform import Rotation

    R = Rotation.random(random_state=seed).as_matrix()
    sheet = trimesh.Trimesh([[-0.3, -0.3, 0], [0.3, -0.3, 0], [0.3, 0.3, 0], [-0.3, 0.3, 0]], [[0, 1, 2], [0, 2, 3]])
    sheet.apply_transform(np.block([[R, np.full((3, 1), 0.5)], [np.zeros((1, 3)), np.ones((1, 1))]]))
    texel = vtex.Texel.from_mesh(sheet, resolution=16, mode="surface", bounds=[[0, 0, 0], [1, 1, 1]])
    e = texel.ellipsoids()
    filled = texel.level(texel.levels)["density"] > 0
    normal = R @ [0, 0, 1]
    assert np.all(np.abs(e["axes"][filled][:, 0] @ normal) > 0.999)
    np.testing.assert_allclose(e["radii"][filled], np.tile([1 / np.sqrt(1000), 1, 1], (filled.sum(), 1)), rtol=1e-3)


def test_sphere_surface_gives_discs_that_filter_into_a_round_ellipsoid():
    """Per voxel, a small patch of the sphere: a disc along the radial direction. Filtered over
    the whole sphere, E[n n^T] = I/3: a round ellipsoid at the root."""
    texel = vtex.Texel.from_mesh(trimesh.creation.icosphere(subdivisions=5), resolution=32, mode="surface")
    root = texel.ellipsoids(0)
    np.testing.assert_allclose(root["radii"][0, 0, 0], [1, 1, 1], rtol=0.02)
    fine = texel.ellipsoids()
    level = texel.level(texel.levels)
    filled = level["density"] > 0.2
    n = texel.resolution
    centres = (np.argwhere(filled) + 0.5) / n - 0.5
    radial = centres / np.linalg.norm(centres, axis=1, keepdims=True)
    assert np.median(np.abs(np.einsum("ij,ij->i", fine["axes"][filled][:, 0], radial))) > 0.99
    assert np.median(fine["radii"][filled][:, 0]) < 0.2  # flat


def test_fibre_matrix_gives_a_long_thin_ellipsoid_along_the_fibre(rng):
    """Oracle: fibres along t have normals spread over the plane orthogonal to t, so
    S = (I - t t^T) / 2 and the ellipsoid is a needle along t."""
    from vtex.texel import sggx_matrix

    t = rng.normal(size=3)
    t /= np.linalg.norm(t)
    S = (np.eye(3) - np.outer(t, t)) / 2
    packed = np.array([S[0, 0], S[1, 1], S[2, 2], S[0, 1], S[0, 2], S[1, 2]])
    np.testing.assert_allclose(sggx_matrix(packed), S)
    d = np.ones((2, 2, 2))
    texel = vtex.Texel.from_grid(d, sggx=np.broadcast_to(packed, (2, 2, 2, 6)))
    e = texel.ellipsoids()
    assert abs(e["axes"][0, 0, 0, 2] @ t) > 0.999  # the longest axis
    np.testing.assert_allclose(e["radii"][0, 0, 0], [np.sqrt(1e-3 / 0.5), np.sqrt(1e-3 / 0.5), 1], rtol=1e-3)


def test_inner_nodes_hold_the_density_weighted_mean_of_sggx(rng):
    n = 8
    d = rng.uniform(0, 1, (n, n, n))
    normals = rng.normal(size=(n, n, n, 3))
    texel = vtex.Texel.from_grid(d, normal=normals, tolerance=0.0)
    from vtex.texel import sggx_from_normals

    S = sggx_from_normals(normals / np.linalg.norm(normals, axis=-1, keepdims=True))
    coarse = texel.level(1)["sggx"]
    for i, j, k in [(0, 0, 0), (1, 0, 1), (1, 1, 1)]:
        block = (slice(4 * i, 4 * i + 4), slice(4 * j, 4 * j + 4), slice(4 * k, 4 * k + 4))
        w = d[block][..., None]
        np.testing.assert_allclose(coarse[i, j, k], (w * S[block]).sum((0, 1, 2)) / w.sum(), rtol=1e-4, atol=1e-6)


def test_a_mesh_wound_inside_out_still_has_an_inside():
    ball = trimesh.creation.icosphere(subdivisions=4)
    inverted = trimesh.Trimesh(ball.vertices, ball.faces[:, ::-1], process=False)
    a = vtex.Texel.from_mesh(ball, resolution=32)
    b = vtex.Texel.from_mesh(inverted, resolution=32, mode="volume")
    assert float(b.density[0]) == pytest.approx(float(a.density[0]), rel=1e-6)


def test_surface_density_per_voxel_is_unbiased_and_tight():
    """A sheet of thickness half a voxel: every voxel it crosses has density 0.5 exactly;
    the jittered stratified area estimate is unbiased, with a few percent of noise."""
    sheet = trimesh.Trimesh([[0, 0, 0.53], [1, 0, 0.53], [1, 1, 0.53], [0, 1, 0.53]], [[0, 1, 2], [0, 2, 3]])
    n = 32
    t = vtex.Texel.from_mesh(sheet, resolution=n, mode="surface", bounds=[[0, 0, 0], [1, 1, 1]],
                             keep_aspect=False, thickness=0.5 / n)
    d = t.level(t.levels)["density"]
    f = d[d > 0]
    assert len(f) == n * n
    assert f.mean() == pytest.approx(0.5, rel=2e-3)
    assert f.std() < 0.05 * 0.5


def test_surface_outside_the_bounds_counts_nowhere():
    """A plane larger than the bounds box: only its part inside the box is voxelized, and no
    face voxel collects the rest."""
    big = trimesh.Trimesh([[-5, -5, 0.53], [5, -5, 0.53], [5, 5, 0.53], [-5, 5, 0.53]], [[0, 1, 2], [0, 2, 3]])
    n = 8  # the sheet at w = 0.53: inside voxel layer 4, off its faces
    t = vtex.Texel.from_mesh(big, resolution=n, mode="surface", bounds=[[-0.5, -0.5, 0], [0.5, 0.5, 1]],
                             keep_aspect=False, thickness=0.5 / n)
    layer = t.level(t.levels)["density"][:, :, n // 2]
    assert layer.mean() == pytest.approx(0.5, rel=0.02)
    assert np.abs(layer - 0.5).max() < 0.2  # the border ring too (it used to saturate at 1)
    box = trimesh.creation.box(extents=[10, 10, 10])
    t = vtex.Texel.from_mesh(box, resolution=n, bounds=[[-0.5, -0.5, -0.5], [0.5, 0.5, 0.5]], mode="volume")
    assert np.all(t.level(t.levels)["density"] == 1)
    assert np.all(np.linalg.norm(t.level(t.levels)["normal"], axis=-1) == 0)  # no surface inside the box


def test_inside_out_mesh_gets_outward_normals():
    ball = trimesh.creation.icosphere(subdivisions=3)
    inverted = trimesh.Trimesh(ball.vertices, ball.faces[:, ::-1], process=False)
    t = vtex.Texel.from_mesh(inverted, resolution=16, mode="volume")
    level = t.level(t.levels)
    has = np.linalg.norm(level["normal"], axis=-1) > 0.5
    centres = (np.argwhere(has) + 0.5) / 16 - 0.5
    radial = centres / np.linalg.norm(centres, axis=1, keepdims=True)
    assert np.einsum("ij,ij->i", level["normal"][has], radial).min() > 0.5


# -- issue 12: builders refuse what the loader would; clear messages for odd paths and meshes --
def test_builders_refuse_negative_albedo_where_it_is_given(tmp_path):
    """These were built and saved, then refused by Texel.load (or reported against the shell)."""
    ball = trimesh.creation.icosphere(subdivisions=2)
    with pytest.raises(ValueError, match=r"albedo must be non-negative, got \[-1.0, 0.0, 0.0\]"):
        vtex.Texel.from_mesh(ball, resolution=8, albedo=(-1, 0, 0))
    curves = vtex.author.tuft(count=3)
    with pytest.raises(ValueError, match="albedo_root must be non-negative"):
        vtex.author.strands(curves, resolution=16, albedo_root=(-1, -1, -1))
    with pytest.raises(ValueError, match="albedo_tip must be non-negative"):
        vtex.author.strands(curves, resolution=16, albedo_tip=(0, -0.5, 0))


def test_mesh_paths_that_are_not_files_say_what_they_are(tmp_path):
    for path, says in ((tmp_path, "is a directory"), ("/dev/zero", "is a device")):
        with pytest.raises(ValueError, match=says):
            vtex.Texel.from_mesh(path, resolution=8)
        with pytest.raises(ValueError, match=says):
            vtex.author.load_mesh(path)


def test_misleading_mesh_messages(tmp_path):
    big = trimesh.creation.icosphere(subdivisions=1)
    big.vertices *= 1e200
    with pytest.raises(ValueError, match="coordinates too large"):
        vtex.Texel.from_mesh(big, resolution=8)
    obj = tmp_path / "nan.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv nan 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    with pytest.raises(ValueError, match="1 non-finite vertices"):
        vtex.author.load_mesh(obj)
    tiny = trimesh.creation.icosphere(subdivisions=2)
    tiny.vertices *= 1e-9
    tiny.export(tmp_path / "tiny.stl")  # STL repeats every vertex: loading has to merge them
    mesh = vtex.author.load_mesh(tmp_path / "tiny.stl")
    assert len(mesh.vertices) == len(tiny.vertices) and mesh.is_watertight
    t = vtex.Texel.from_mesh(tmp_path / "tiny.stl", resolution=16)
    assert t.metadata["mode"] == "volume" and float(t.density[0]) == pytest.approx(np.pi / 6, rel=0.1)
    far = tiny.copy()
    far.vertices += 1e3
    (tmp_path / "far.obj").write_text("".join(f"v {x:.17g} {y:.17g} {z:.17g}\n" for x, y, z in far.vertices)
                                      + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in far.faces))
    with pytest.raises(ValueError, match="too small .* for its distance from the origin"):
        vtex.author.load_mesh(tmp_path / "far.obj")


def test_bounds_outside_the_mesh_are_refused_in_volume_mode_too():
    ball = trimesh.creation.icosphere(subdivisions=2)
    for mode in ("volume", "surface"):
        with pytest.raises(ValueError, match="entirely outside the texel box"):
            vtex.Texel.from_mesh(ball, resolution=8, mode=mode, bounds=[[5, 5, 5], [6, 6, 6]])


def test_strands_estimate_their_memory_before_the_work(monkeypatch):
    from vtex import _limits

    curves = vtex.author.tuft(count=50)
    monkeypatch.setattr(_limits, "memory_available", lambda: 2**20)  # 1 MiB
    with pytest.raises(ValueError, match=r"strands of 50 curves at resolution 64 .* needs about \d+\.\d GiB"):
        vtex.author.strands(curves, resolution=64)
    monkeypatch.setattr(_limits, "memory_available", lambda: 2**40)
    assert vtex.author.strands(curves, resolution=64).resolution == 64


def test_odd_paths_and_overflowing_curves():
    with pytest.raises(ValueError, match="NUL"):
        vtex.author.load_mesh("ball\0.obj")
    with pytest.raises(ValueError, match=r"curves\[1\] has coordinates too large"):
        vtex.author.strands([[[0.5, 0.5, 0], [0.5, 0.5, 1]], [[0, 0, 0], [1e200, 1e200, 0]]], resolution=16)

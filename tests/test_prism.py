"""Prism cells over triangle meshes: the map against its closed form, images against
hexahedral cells that are the same map, periodic texel lookup and UV seams, adjacency,
concave re-entry with Beer-Lambert, the fold report, the silhouette against the explicit
route, and refusals of bad meshes."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import vtex
from vtex import _core, surfaces
from vtex._pack import pack
from vtex.deform import Prism
from vtex.mapping import FoldError


@pytest.fixture(scope="module")
def ball():
    return vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.35), 16)


def random_prism(rng):
    P = rng.normal(size=(3, 3))
    n = np.cross(P[1] - P[0], P[2] - P[0])
    H = 0.3 * n / np.linalg.norm(n) + 0.05 * rng.normal(size=(3, 3))
    uv = np.array([[0, 0], [1, 0], [0, 1]]) @ np.array([[1.3, 0.2], [-0.1, 0.9]]) + rng.normal(size=2)
    return Prism(P, H, uv)


def test_prism_is_the_barycentric_blend_of_its_corners(rng):
    for _ in range(5):
        T = random_prism(rng)
        lam = rng.dirichlet(np.ones(3), 20)
        w = rng.uniform(size=20)
        U = T.texel_coordinates(lam, w)
        expected = lam @ T.vertices + w[:, None] * (lam @ T.offsets)
        np.testing.assert_allclose(T.forward(U), expected, atol=1e-12)
        h = 1e-6
        J = T.jacobian(U)
        for c in range(3):
            e = np.zeros(3)
            e[c] = h
            np.testing.assert_allclose(J[:, :, c], (T.forward(U + e) - T.forward(U - e)) / (2 * h), atol=1e-7)
        assert T.min_det(6)[0] > 0
        r = T.inverse(expected)
        assert r.converged.all()
        np.testing.assert_allclose(r.U, U, atol=1e-9)


def test_mirrored_or_flat_uvs_are_refused():
    P, H = [[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 0, 1]] * 3
    with pytest.raises(ValueError, match="counter-clockwise"):
        Prism(P, H, [[0, 0], [0, 1], [1, 0]])
    with pytest.raises(ValueError, match="counter-clockwise"):
        Prism(P, H, [[0, 0], [1, 1], [2, 2]])


def square(size, h, uv_scale=1.0, shift=(0, 0)):
    """Two prisms over the square [0, size]^2, split on its diagonal, UVs = xy * uv_scale;
    the second triangle's UVs moved by the integer `shift` (a seam: same texel, periodic)."""
    P = np.array([[0, 0, 0], [size, 0, 0], [size, size, 0], [0, size, 0]], float)
    F = np.array([[0, 1, 2], [0, 2, 3]])
    cells = []
    for f, s in zip(F, [(0, 0), shift]):
        cells.append(Prism(P[f], [[0, 0, h]] * 3, P[f][:, :2] * uv_scale + np.array(s, float)))
    # side 2 of triangle 0 (2 -> 0) is side 0 of triangle 1 (0 -> 2)
    nb = np.full((2, 6), -1)
    nb[0, 2], nb[1, 0] = 1, 0
    return cells, nb


def render(shells, eye=(0.9, -1.6, 1.6), target=(0.5, 0.5, 0.1), size=(80, 64), interpolation="trilinear"):
    scene = vtex.Scene(camera=vtex.Camera(eye=eye, target=target, fov=40), shells=shells,
                       lights=[vtex.DirectionalLight(direction=(0.3, -0.5, 1.0))])
    return vtex.render(scene, *size, threads=2, interpolation=interpolation).rgba


def assert_same_picture(got, ref, interpolation):
    """Piecewise constant, the two walks give the same picture to round-off. Trilinear, each
    piece of a step is lit at its middle, so a walk cut elsewhere (at the diagonal) integrates
    the colour along the ray with other points: alpha stays exact, colour differs by that
    quadrature's error (measured: below 1e-4 on average and 0.01 at the worst pixel, where a
    highlight of the 16^3 ball falls)."""
    if interpolation == "nearest":
        np.testing.assert_allclose(got, ref, atol=2e-5)
        return
    np.testing.assert_allclose(got[..., 3], ref[..., 3], atol=2e-5)
    d = np.abs(got - ref)
    assert d.mean() < 1e-4 and d.max() < 0.02, (d.mean(), d.max())


@pytest.mark.parametrize("interpolation", ["nearest", "trilinear"])
def test_two_prisms_over_a_square_render_as_the_box_cell(interpolation, ball):
    """Prisms with UVs = xy over a square are the affine map of the box: the same picture as
    one trilinear cell, whether the diagonal is crossed through adjacency or a UV seam."""
    box = vtex.Shell([vtex.deform.Trilinear.box([0, 0, 0], [1, 1, 0.4])], ball, kappa=80)
    ref = render([box], interpolation=interpolation)
    assert ref[..., 3].mean() > 0.05
    for shift in [(0, 0), (3, -2)]:
        cells, nb = square(1.0, 0.4, shift=shift)
        prisms = vtex.Shell(cells, ball, kappa=80, neighbors=nb)
        assert_same_picture(render([prisms], interpolation=interpolation), ref, interpolation)
        apart = vtex.Shell(cells, ball, kappa=80)  # no adjacency: every side intersected
        assert_same_picture(render([apart], interpolation=interpolation), ref, interpolation)


@pytest.mark.parametrize("interpolation", ["nearest", "trilinear"])
def test_the_texel_repeats_across_a_prism(interpolation, ball):
    """UVs spanning [0, 2]^2: each prism shows parts of four tiles, like four box cells (the
    texel is read periodically in u, v by both, so the trilinear reads across the tiles agree)."""
    boxes = [vtex.deform.Trilinear.box([i, j, 0], [1, 1, 0.4]) for i in (0, 1) for j in (0, 1)]
    view = dict(eye=(1.5, -2.5, 2.8), target=(1, 1, 0.1), interpolation=interpolation)
    ref = render([vtex.Shell(boxes, ball, kappa=80)], **view)
    cells, nb = square(2.0, 0.4)
    got = render([vtex.Shell(cells, ball, kappa=80, neighbors=nb)], **view)
    assert_same_picture(got, ref, interpolation)


def radial_sphere(subdivisions=3):
    """An icosphere whose normals are its (unit) vertices: X = sum lambda_k P_k (1 + w h) is a
    radial scaling, so a ray through the centre keeps its (u, v) and crosses w exactly."""
    m = surfaces.TriMesh(trimesh.creation.icosphere(subdivisions, 1.0))
    m.normals = m.vertices / np.linalg.norm(m.vertices, axis=1, keepdims=True)
    return m


def test_a_ray_through_a_closed_prism_shell_leaves_and_reenters(rng):
    h, kappa = 0.2, 0.15
    shell = vtex.Shell.from_surface(radial_sphere(), h, vtex.Texel.from_grid(np.ones((2, 2, 2))), kappa=kappa)
    scene = pack(vtex.Scene(shells=[shell]))
    for _ in range(4):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        out = _core.trace_ray(scene, -3 * d, d)
        t = np.array(out["t"])
        breaks = np.flatnonzero(np.diff(t) > 0.1)
        assert len(breaks) == 1  # one run of cells in, one out
        ends = [t[breaks[0]], t[-1]]
        # the runs end on the base sphere (radius 1, flat triangles: within the chord sag) and
        # on the offset one; the crossings of w are exact, so the optical depth is too
        assert 3 - 1 - 1e-9 < ends[0] < 3 - 0.99
        assert 3 + 1 - 0.01 < ends[1] - h * 0.99 < 3 + 1 + h
        assert out["transmittance"] == pytest.approx(np.exp(-2 * kappa), rel=1e-6)


def test_mesh_adjacency_matches_independent_cells(ball):
    m = trimesh.creation.icosphere(2, 1.0)
    joined = vtex.Shell.from_surface(m, 0.15, ball, tiling=4, kappa=60)
    assert (joined.neighbors[:, :3] >= 0).all() and (joined.neighbors[:, 3:] == -1).all()
    apart = vtex.Shell(joined.deformations, joined.texels, joined.texel_ids, joined.kappa, check=False)
    a = render([joined], eye=(0, -3.5, 1.2), target=(0, 0, 0), size=(72, 72))
    b = render([apart], eye=(0, -3.5, 1.2), target=(0, 0, 0), size=(72, 72))
    assert a[..., 3].mean() > 0.2
    np.testing.assert_allclose(a, b, atol=1e-5)
    assert pack(vtex.Scene(shells=[joined])).n_boundary_prims == 2 * len(joined.deformations)


def test_mesh_uvs_are_used_and_seams_welded(ball):
    """A UV sphere from pyvista carries texture coordinates and a seam (split vertices): the
    shell takes its UVs and still joins the cells across the seam."""
    pv = pytest.importorskip("pyvista")
    globe = pv.Sphere(radius=1.0, theta_resolution=24, phi_resolution=12)
    globe.texture_map_to_sphere(inplace=True)
    m = surfaces.TriMesh(globe)
    assert m.uv_source.startswith("mesh UVs")
    shell = vtex.Shell.from_surface(m, 0.1, ball, tiling=(8, 4))
    inner = shell.neighbors[:, :3]
    # every edge is shared but those at the poles' fans degenerate in UV: at least 95 % joined
    assert np.mean(inner >= 0) > 0.95


def test_a_height_that_folds_a_prism_is_reported_and_clamped(ball):
    V, F = surfaces.cylinder(0.5, 2.0, cells=(32, 4)).triangles()
    inside_out = (V, F[:, ::-1])  # normals towards the axis: strands longer than the radius cross it
    with pytest.raises(FoldError) as err:
        vtex.Shell.from_surface(inside_out, 0.8, ball)
    c, d, f = err.value.cells[0]
    assert d <= 0 and f == pytest.approx(0.5 / 0.8, abs=0.02)
    assert "triangle" in str(err.value) and "folds='clamp'" in str(err.value)
    clamped = vtex.Shell.from_surface(inside_out, 1.5, ball, folds="clamp")
    assert clamped.heights.max() < 1.0 and all(T.min_det(4)[0] > 0 for T in clamped.deformations)


def test_bad_meshes_are_refused_before_any_work(ball):
    with pytest.raises(ValueError, match="no faces"):
        vtex.Shell.from_surface(trimesh.Trimesh(np.eye(3), np.zeros((0, 3), int)), 0.1, ball)
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float)
    with pytest.raises(ValueError, match="non-finite"):
        vtex.Shell.from_surface((np.where(V == 1, np.nan, V), [[0, 1, 2]]), 0.1, ball)
    with pytest.raises(ValueError, match="degenerate"):
        vtex.Shell.from_surface((V, [[0, 1, 2], [0, 1, 1]]), 0.1, ball)
    with pytest.raises(ValueError, match="kind='prism'"):
        vtex.Shell.from_surface((V, [[0, 1, 2]]), 0.1, ball, kind="tricubic")
    with pytest.raises(ValueError, match="needs a triangle mesh"):
        vtex.Shell.from_surface(surfaces.plane(cells=2), 0.1, ball, kind="prism")
    with pytest.raises(ValueError, match="height"):
        vtex.Shell.from_surface((V, [[0, 1, 2]]), np.ones(3), ball)  # one per vertex: 4
    with pytest.raises(ValueError, match="tiling"):
        vtex.Shell.from_surface((V, [[0, 1, 2]]), 0.1, ball, tiling=-1)


def test_meshes_without_uvs_get_a_box_projection_that_keeps_det_j_positive(ball):
    pv = pytest.importorskip("pyvista")
    from pathlib import Path

    tm = surfaces.TriMesh(pv.read(Path(pv.__file__).parent / "examples" / "ant.ply"))  # a real mesh, no UVs
    e1, e2 = tm.uvs[:, 1] - tm.uvs[:, 0], tm.uvs[:, 2] - tm.uvs[:, 0]
    assert tm.uv_source == "box projection" and np.all(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] > 0)
    size = np.linalg.norm(np.ptp(tm.vertices, axis=0))
    shell = vtex.Shell.from_surface(tm, 0.02 * size, ball, tiling=10, folds="clamp")
    assert len(shell.deformations) == tm.cells and all(T.min_det(3)[0] > 0 for T in shell.deformations)


@pytest.mark.parametrize("interpolation", ["nearest", "trilinear"])
def test_prism_silhouette_matches_the_explicit_route(interpolation):
    """DESIGN.md invariant 8 for prisms (tests/helpers.silhouette_gap): a torus mesh without
    UVs (box projection, the texel tiled and cut by the triangles). Metric as for the
    hexahedral shells: the largest distance from a differing pixel to the explicit
    silhouette, within a voxel's footprint (largest singular value of J over n, at the
    nearest cell) plus a pixel."""
    pytest.importorskip("pyvista")
    from helpers import silhouette_gap

    n = 16
    ball = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.35), n)
    torus = trimesh.creation.torus(1.0, 0.35, major_sections=24, minor_sections=12)
    shell = vtex.Shell.from_surface(torus, 0.3, ball, tiling=8, kappa=3000)
    cam = vtex.Camera(eye=(0, -3.5, 2.5), target=(0, 0, 0), fov=35)
    ours, theirs, gap = silhouette_gap(shell, cam, 256, 192, interpolation=interpolation)
    J = np.concatenate([T.jacobian([T.centre]) for T in shell.deformations])
    voxel = np.linalg.svd(J, compute_uv=False).max() / n
    near = min(np.linalg.norm(T.vertices - cam.eye, axis=1).min() for T in shell.deformations)
    widen = 1.5 if interpolation == "trilinear" else 1
    footprint = voxel / (2 * np.tan(np.radians(cam.fov) / 2) * near) * 192 * widen
    assert 0.4 < ours.mean() < 0.6
    print(f"prism: masks differ on {np.mean(ours != theirs):.2%} of pixels, at most {gap.max():.2f} px from the "
          f"explicit silhouette; voxel footprint {footprint:.2f} px")
    assert gap.max() <= footprint + 1.0, (gap.max(), footprint)


def test_prism_images_do_not_depend_on_threads_or_a_rigid_motion(ball, rng):
    """DESIGN.md invariants 5 and 9 for prism shells."""
    from scipy.spatial.transform import Rotation

    shell = vtex.Shell.from_surface(trimesh.creation.icosphere(2, 1.0), 0.2, ball, tiling=3, kappa=60)
    scene = vtex.Scene(camera=vtex.Camera(eye=(0.3, -3.2, 1.4), target=(0, 0, 0)), shells=[shell],
                       meshes=[shell.base_mesh()], lights=[vtex.DirectionalLight()])
    one = vtex.render(scene, 64, 48, threads=1).rgba
    np.testing.assert_array_equal(vtex.render(scene, 64, 48, threads=2).rgba, one)
    R = Rotation.random(random_state=7).as_matrix() * 1.7
    moved = vtex.render(scene.transformed(R, rng.normal(size=3)), 64, 48, threads=2).rgba
    assert one[..., 3].mean() > 0.2
    assert np.mean(np.abs(moved - one) > 1e-3) < 0.002  # a few silhouette pixels may flip by round-off


def test_the_core_refuses_neighbours_a_prism_cannot_have(ball):
    """Shells are one layer of one kind: a prism's ends have no neighbour, and a prism and a
    hexahedron do not share faces (the face numbers mean different things)."""
    cells, nb = square(1.0, 0.4)
    stacked = nb.copy()
    stacked[0, 5], stacked[1, 4] = 1, 0
    with pytest.raises(ValueError, match="sides"):
        pack(vtex.Scene(shells=[vtex.Shell(cells, ball, neighbors=stacked)]))
    mixed = [cells[0], vtex.deform.Trilinear.box([0, 0, 0], [1, 1, 0.4])]
    with pytest.raises(ValueError, match="different kinds"):
        pack(vtex.Scene(shells=[vtex.Shell(mixed, ball, neighbors=nb)]))


def test_per_vertex_values_follow_their_vertices_through_welding_and_poses(ball):
    """Values given per vertex of the mesh land on those vertices, whether the mesh splits its
    vertices at seams (welded here) or not (reordered by the welding), and a pose at any time
    of a windless motion is the rest pose."""
    ico = trimesh.creation.icosphere(2, 1.0)
    split = (ico.vertices[ico.faces].reshape(-1, 3), np.arange(3 * len(ico.faces)).reshape(-1, 3))
    for mesh, V in ((ico, ico.vertices), (split, split[0])):
        h = np.where(V[:, 2] > 0, 0.2, 0.1)  # taller strands on the upper half
        comb = np.where(V[:, 2:] > 0, [1.0, 0, 0], [0.0, 0, 0])  # combed on the upper half only
        shell = vtex.Shell.from_surface(mesh, h, ball, comb=comb, motion=vtex.mapping.Wind(strength=0.0))
        tm = shell.surface
        np.testing.assert_allclose(shell.heights, np.where(tm.vertices[:, 2] > 0, 0.2, 0.1))
        for T in shell.deformations:
            for P, H in zip(T.vertices, T.offsets):
                n = tm.normals[np.argmin(np.linalg.norm(tm.vertices - P, axis=1))]
                if P[2] < 0:  # not combed: straight along the (pushed) normal
                    np.testing.assert_allclose(H / np.linalg.norm(H), n, atol=1e-9)
        a, b = shell.at(0.0), shell.at(1.0)
        np.testing.assert_allclose(np.concatenate([T.offsets for T in a.deformations]),
                                   np.concatenate([T.offsets for T in b.deformations]), atol=1e-12)


def test_faces_that_are_not_triangles_and_unused_vertices(ball):
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [1e3, 1e3, 1e3]], float)
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        vtex.Shell.from_surface((V, [[0, 1, 3, 2]]), 0.1, ball)
    with pytest.raises(ValueError, match="integer"):
        vtex.Shell.from_surface((V, [[0.0, 1.0, 2.0]]), 0.1, ball)
    # an unused vertex far away neither makes small triangles degenerate nor needs a height
    shell = vtex.Shell.from_surface([V * [1e-3, 1e-3, 1] + [0, 0, 0], [[0, 1, 2], [1, 3, 2]]],
                                    [0.1, 0.1, 0.1, 0.1, 0.0], ball)
    assert len(shell.deformations) == 2 and np.all(np.isfinite(shell.surface.normals))

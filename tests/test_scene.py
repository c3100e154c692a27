"""Scene parts: argument checks raised at construction, the camera frame, and how a similarity
moves each part (checked against the transformation applied by hand)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import vtex
from vtex import deform


# == 10. bad input ==============================================================================
@pytest.mark.parametrize("kwargs, match", [
    (dict(eye=(1, 2, 3), target=(1, 2, 3)), "differ"),
    (dict(eye=(0, 0, 0), target=(0, 0, 5), up=(0, 0, 1)), "parallel"),
    (dict(eye=(0, 0, 0), target=(0, 0, -5), up=(0, 0, 2)), "parallel"),
    (dict(eye=(0, 0, 0), target=(1, 1, 1), up=(3, 3, 3)), "parallel"),
    (dict(up=(0, 0, 0)), "non-zero"),
    (dict(fov=0.0), "fov"),
    (dict(fov=180.0), "fov"),
    (dict(fov=-10.0), "fov"),
    (dict(eye=(0, np.nan, 0)), "finite"),
    (dict(target=(0, 0)), "shape"),
])
def test_camera_refuses_degenerate_views(kwargs, match):
    with pytest.raises(ValueError, match=match):
        vtex.Camera(**kwargs)


def test_camera_frame_is_orthonormal_and_right_handed():
    cam = vtex.Camera(eye=(1.0, -3.0, 2.0), target=(0.2, 0.5, 0.1), up=(0.1, 0.2, 1.0), fov=50.0)
    fwd, right, up, tan_half = cam.frame()
    F = np.stack([right, up, -fwd])
    np.testing.assert_allclose(F @ F.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(F) == pytest.approx(1.0)
    expected_fwd = np.array([-0.8, 3.5, -1.9]) / np.linalg.norm([-0.8, 3.5, -1.9])
    np.testing.assert_allclose(fwd, expected_fwd, atol=1e-14)
    assert np.dot(up, [0.1, 0.2, 1.0]) > 0  # the picture's up follows the given up
    assert tan_half == pytest.approx(np.tan(np.radians(25.0)))


@pytest.mark.parametrize("faces, match", [
    (np.zeros((0, 3), dtype=np.int64), "empty"),
    (np.array([[0, 1, 3]]), "index"),
    (np.array([[0, 1, -1]]), "index"),
    (np.array([[0, 1, 2.0]]), "integer"),
    (np.array([[0, 1]]), "shape"),
    (np.array([0, 1, 2]), "shape"),
    ([], "shape"),
])
def test_mesh_refuses_bad_faces(faces, match):
    with pytest.raises(ValueError, match=match):
        vtex.Mesh(np.eye(3), faces)


def test_mesh_refuses_bad_vertices_and_colours():
    with pytest.raises(ValueError, match="finite"):
        vtex.Mesh([[0, 0, 0], [1, 0, np.nan], [0, 1, 0]], [[0, 1, 2]])
    with pytest.raises(ValueError, match="shape"):
        vtex.Mesh(np.zeros((3, 2)), [[0, 1, 2]])
    with pytest.raises(ValueError, match="non-negative"):
        vtex.Mesh(np.eye(3), [[0, 1, 2]], color=(-1, 0, 0))
    with pytest.raises(ValueError, match="shape"):
        vtex.Mesh(np.eye(3), [[0, 1, 2]], color=np.ones((2, 3)))


def test_plane_mesh_geometry():
    m = vtex.Mesh.plane(center=(1, 2, 3), size=4.0, tiles=3)
    assert m.faces.shape == (18, 3)
    tri = m.triangles()
    np.testing.assert_allclose(tri[..., 2], 3.0)
    areas = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    assert areas.sum() == pytest.approx(16.0)
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.all(normals[:, 2] > 0)  # documented: normal +z
    np.testing.assert_allclose(tri[..., :2].min(axis=(0, 1)), [-1, 0])
    np.testing.assert_allclose(tri[..., :2].max(axis=(0, 1)), [3, 4])


def test_lights_refuse_bad_values():
    with pytest.raises(ValueError, match="non-zero"):
        vtex.DirectionalLight(direction=(0, 0, 0))
    with pytest.raises(ValueError, match="non-negative"):
        vtex.PointLight(color=(1, -1, 1))
    with pytest.raises(ValueError):
        vtex.PointLight(intensity=-1.0)
    np.testing.assert_allclose(np.linalg.norm(vtex.DirectionalLight((3, 4, 0)).direction), 1.0)


def test_shell_refuses_bad_arguments(sphere32):
    T = vtex.deform.Affine()
    with pytest.raises(ValueError, match="empty"):
        vtex.Shell.from_cells([], sphere32)
    with pytest.raises(ValueError, match="empty"):
        vtex.Shell.from_cells(T, [])
    with pytest.raises(TypeError):
        vtex.Shell.from_cells(T, ["texel"])
    with pytest.raises(ValueError, match="texel_ids"):
        vtex.Shell.from_cells([T, T], sphere32, texel_ids=[0, 1])
    with pytest.raises(ValueError, match="texel_ids"):
        vtex.Shell.from_cells([T, T], sphere32, texel_ids=[0])
    with pytest.raises(ValueError):
        vtex.Shell.from_cells(T, sphere32, kappa=-1.0)


def test_scene_refuses_wrong_parts(sphere32):
    with pytest.raises(TypeError):
        vtex.Scene(camera="camera")
    with pytest.raises(TypeError):
        vtex.Scene(lights=[vtex.Mesh.plane()])
    with pytest.raises(TypeError):
        vtex.Scene(shells=[vtex.deform.Affine()])
    with pytest.raises(ValueError):
        vtex.Scene(ambient=(-0.1, 0, 0))


@pytest.mark.parametrize("M", [
    np.diag([1.0, 1.0, 2.0]),                 # anisotropic scale
    np.array([[1, 0.2, 0], [0, 1, 0], [0, 0, 1.0]]),  # shear
    np.diag([1.0, 1.0, -1.0]),                # mirror
    np.zeros((3, 3)),
], ids=["anisotropic", "shear", "mirror", "zero"])
def test_scene_transformed_refuses_non_similarities(M):
    with pytest.raises(ValueError, match="similarity"):
        vtex.Scene().transformed(M, (0, 0, 0))


def test_scene_transformed_moves_every_part(sphere32):
    """Checked against the similarity applied by hand to each documented quantity."""
    R = Rotation.from_rotvec([0.2, -0.5, 0.9]).as_matrix()
    s, t = 1.7, np.array([0.3, -2.0, 5.0])
    M = s * R
    T = vtex.deform.Twist(1.0)
    floor = vtex.Mesh.plane(size=2.0)
    scene = vtex.Scene(camera=vtex.Camera(eye=(0, -3, 1), target=(0, 0, 0.5), up=(0, 0, 1), fov=33.0),
                       shells=[vtex.Shell.from_cells(T, sphere32, kappa=123.0)], meshes=[floor],
                       lights=[vtex.DirectionalLight((1, 2, -3)), vtex.PointLight((1, 1, 4), intensity=0.5)])
    moved = scene.transformed(M, t)
    cam = moved.camera
    np.testing.assert_allclose(cam.eye, M @ [0, -3, 1] + t, atol=1e-12)
    np.testing.assert_allclose(cam.target, M @ [0, 0, 0.5] + t, atol=1e-12)
    assert cam.fov == 33.0
    np.testing.assert_allclose(moved.camera.frame()[0], R @ scene.camera.frame()[0], atol=1e-12)
    np.testing.assert_allclose(moved.camera.frame()[2], R @ scene.camera.frame()[2], atol=1e-12)
    U = np.random.default_rng(3).uniform(0, 1, (20, 3))
    np.testing.assert_allclose(moved.shells[0].deformations[0].forward(U), T.forward(U) @ M.T + t, atol=1e-12)
    assert moved.shells[0].kappa == 123.0 and moved.shells[0].texels[0] is sphere32
    np.testing.assert_allclose(moved.meshes[0].vertices, floor.vertices @ M.T + t, atol=1e-12)
    d = np.array([1, 2, -3]) / np.linalg.norm([1, 2, -3])
    np.testing.assert_allclose(moved.lights[0].direction, R @ d, atol=1e-12)
    np.testing.assert_allclose(moved.lights[1].position, M @ [1, 1, 4] + t, atol=1e-12)
    assert moved.lights[1].intensity == 0.5
    assert moved.ambient == scene.ambient and moved.background == scene.background


def test_shell_constructor_checks_like_from_cells(sphere32):
    """The constructor is public too: it must refuse what from_cells refuses."""
    folded = deform.Trilinear.box([0, 0, 0], [1, 1, 1]).corners
    folded[7] = [-1.0, -1.0, -1.0]
    with pytest.raises(ValueError, match="cell 0"):
        vtex.Shell(deform.Trilinear(folded), sphere32)
    with pytest.raises(ValueError, match="kappa"):
        vtex.Shell(deform.Affine(), sphere32, kappa=-1.0)
    with pytest.raises(ValueError, match="texel_ids"):
        vtex.Shell(deform.Affine(), sphere32, texel_ids=[3])
    with pytest.raises(TypeError, match=r"deformations\[0\]"):
        vtex.Shell(["not a deformation"], sphere32)


def test_plane_refuses_no_colours():
    with pytest.raises(ValueError, match="colors"):
        vtex.Mesh.plane(colors=())


def test_trilinear_box_refuses_non_positive_size():
    with pytest.raises(ValueError, match="size"):
        deform.Trilinear.box([0, 0, 0], [1, 0, 1])


def test_texel_arrays_are_read_only(sphere32):
    with pytest.raises(ValueError):
        sphere32.density[0] = 0.5


TRIANGLE = ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])


@pytest.mark.parametrize("make, words", [
    (lambda t: vtex.Scene(ambient=[1e300] * 3), "ambient must be at most 1e\\+06"),
    (lambda t: vtex.Scene(background=[0, 0, 1e7]), "background must be at most"),
    (lambda t: vtex.DirectionalLight(intensity=1e308), "intensity must be <= 1000000"),
    (lambda t: vtex.PointLight(color=(1e300, 1, 1)), "color must be at most"),
    (lambda t: vtex.Mesh(*TRIANGLE, specular=1e300), "specular must be <="),
    (lambda t: vtex.Mesh(*TRIANGLE, color=[[2e6, 0, 0]]), "color must be at most"),
    (lambda t: vtex.Shell.from_cells(deform.Affine(), t, specular=1e300), "specular must be <="),
])
def test_light_values_that_would_overflow_the_image_are_refused(sphere32, make, words):
    with pytest.raises(ValueError, match=words):
        make(sphere32)


def test_light_values_at_the_bound_render_finite(sphere32):
    top = vtex.scene.MAX_LIGHT
    scene = vtex.Scene(camera=vtex.Camera(eye=(0.5, -2, 0.5), target=(0.5, 0.5, 0.5)), ambient=[top] * 3,
                       shells=[vtex.Shell.from_cells(deform.Affine(), sphere32, specular=top)],
                       meshes=[vtex.Mesh.plane(center=(0, 0, -0.2), specular=top, colors=[(top,) * 3])],
                       lights=[vtex.DirectionalLight(color=(top,) * 3, intensity=top)] * 64)
    assert np.all(np.isfinite(vtex.render(scene, 8, 6).rgba))


@pytest.mark.parametrize("kwargs, words", [
    (dict(eye=(1e300, 1e300, 1e300)), "coordinates beyond 1e\\+75"),
    (dict(eye=(1e-300, 0, 0), target=(0, 0, 0)), "only 1e-300 apart"),
])
def test_camera_coordinates_out_of_range_say_so(kwargs, words):
    with pytest.raises(ValueError, match=words):
        vtex.Camera(**kwargs)


def test_tiny_and_huge_directions_are_normalised_not_refused():
    plain = vtex.Camera(eye=(0, -3, 1), target=(0, 0, 0)).frame()
    for up in ((0, 0, 1e-300), (0, 0, 1e300)):
        for got, want in zip(vtex.Camera(eye=(0, -3, 1), target=(0, 0, 0), up=up).frame(), plain):
            np.testing.assert_allclose(got, want)
    small = vtex.Camera(eye=(0, -3e-60, 1e-60), target=(0, 0, 0)).frame()
    np.testing.assert_allclose(small[0], plain[0])
    assert vtex.DirectionalLight(direction=(0, 0, -1e-300)).direction == (0.0, 0.0, -1.0)
    np.testing.assert_allclose(vtex.DirectionalLight(direction=(0, 1e300, -1e300)).direction,
                               [0, 2 ** -0.5, -2 ** -0.5])
    assert vtex.mapping.Wind(direction=(1e-300, 0, 0)).direction == (1.0, 0.0, 0.0)


@pytest.mark.parametrize("size, words", [(1e-200, "underflow"), (1e200, "overflow")])
def test_cells_too_small_or_large_for_det_j_say_so_not_fold(sphere32, size, words):
    with pytest.raises(ValueError, match=words) as err:
        vtex.Shell(deform.Trilinear.box([0, 0, 0], [size] * 3), sphere32)
    assert "fold (" not in str(err.value)
    with pytest.raises(ValueError, match=words) as err:
        vtex.Shell.from_surface(vtex.surfaces.plane(size=size, cells=2), size / 10, sphere32)
    assert not isinstance(err.value, vtex.mapping.FoldError)


def test_meshes_refuse_coordinates_that_overflow():
    with pytest.raises(ValueError, match="vertices reach 1e\\+300"):
        vtex.Mesh(np.array(TRIANGLE[0]) * 1e300, TRIANGLE[1])
    with pytest.raises(ValueError, match="vertices reach 1e\\+300"):
        vtex.surfaces.TriMesh((np.array(TRIANGLE[0], float) * 1e300, TRIANGLE[1]))
    with pytest.raises(ValueError, match="spans 1e-200"):
        vtex.surfaces.TriMesh((np.array(TRIANGLE[0], float) * 1e-200, TRIANGLE[1]))


@pytest.mark.parametrize("make, name", [
    (lambda t: vtex.Shell.from_surface(vtex.surfaces.plane(cells=2), 1j, t), "height"),
    (lambda t: vtex.Shell.from_surface(vtex.surfaces.plane(cells=2), np.full((3, 3), 0.1 + 0j), t), "height"),
    (lambda t: vtex.Shell.from_surface(vtex.surfaces.TriMesh(TRIANGLE), 0.1j, t), "height"),
    (lambda t: vtex.Shell.from_surface(vtex.surfaces.plane(cells=2), 0.1, t, comb=[1j, 0, 0]), "comb"),
    (lambda t: vtex.Shell.from_surface(vtex.surfaces.plane(cells=2), 0.1, t, density_scale=1j), "density_scale"),
    (lambda t: vtex.surfaces.plane(size=1j), "size"),
    (lambda t: vtex.surfaces.heightfield(np.full((3, 3), 1j)), "heights"),
    (lambda t: vtex.surfaces.QuadGrid(np.zeros((2, 2, 3)) + 1j), "points"),
    (lambda t: vtex.Mesh(np.array(TRIANGLE[0]) + 0j, TRIANGLE[1]), "vertices"),
    (lambda t: deform.Trilinear(np.zeros((8, 3)) + 1j), "corners"),
    (lambda t: vtex.Camera(eye=(1j, 0, 0)), "eye"),
])
def test_complex_numbers_are_refused_by_name_not_cast(sphere32, make, name):
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's ComplexWarning would mean a silent cast
        with pytest.raises(TypeError, match=f"{name} must be real numbers"):
            make(sphere32)


def test_a_neighbour_table_that_lies_is_refused(sphere32):
    boxes = [deform.Trilinear.box([0, 0, 0], [1, 1, 0.5]), deform.Trilinear.box([1, 0, 0], [1, 1, 0.5]),
             deform.Trilinear.box([0, 1, 0], [1, 1, 0.5])]
    nb = np.full((3, 6), -1)
    nb[0, 1], nb[1, 0], nb[0, 3], nb[2, 2] = 1, 0, 2, 0  # +u of 0 is 1, +v of 0 is 2
    vtex.Shell(boxes, sphere32, neighbors=nb)  # the truth is accepted
    lie = nb.copy()
    lie[0, 1], lie[0, 3] = 2, 1  # swapped: cell 2 is not across +u
    with pytest.raises(ValueError, match=r"neighbors\[0, 1\]: cell 0's face 1 and cell 2 do not meet"):
        vtex.Shell(boxes, sphere32, neighbors=lie)
    square = vtex.surfaces.TriMesh(([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]]))
    prisms, pnb = vtex.mapping.prism_cells(square, np.array([[0, 0, 0.3]] * 4))
    vtex.Shell(prisms, sphere32, neighbors=pnb)
    far = prisms + [prisms[1].transformed(offset=(5, 0, 0))]
    lie = np.vstack([pnb, np.full((1, 6), -1)])
    lie[lie == 1] = 2  # cell 0's shared side now names the moved copy
    with pytest.raises(ValueError, match="cell 0's face .* and cell 2 do not meet"):
        vtex.Shell(far, sphere32, neighbors=lie)


# == the pinhole model and the global cell index, written once ====================================
def test_camera_ray_is_the_closed_form_through_pixel_centres():
    cam = vtex.Camera(eye=(0.3, -2.0, 1.1), target=(0.1, 0.4, 0.2), fov=47)
    fwd, right, up, tan_half = cam.frame()
    O, D = cam.ray([[0, 0], [30, 16], [12.25, 5]], (31, 17))
    assert O.tolist() == [0.3, -2.0, 1.1] and D.shape == (3, 3)
    for (x, y), d in zip([(0, 0), (30, 16), (12.25, 5)], D):
        # the pixel's centre (x + 0.5, y + 0.5) on the film at distance 1, row 0 at the top
        film = fwd + (2 * (x + 0.5) / 31 - 1) * tan_half * 31 / 17 * right + (1 - 2 * (y + 0.5) / 17) * tan_half * up
        np.testing.assert_allclose(d, film / np.linalg.norm(film), atol=1e-15)
    _, centre = vtex.Camera(eye=(0, -3, 0), target=(0, 0, 0)).ray((1, 1), (3, 3))  # odd size: the middle pixel
    np.testing.assert_allclose(centre, [0, 1, 0], atol=1e-15)
    grid = np.stack(np.meshgrid(np.arange(4), np.arange(3)), -1)  # (3, 4, 2) of (x, y)
    assert cam.ray(grid, (4, 3))[1].shape == (3, 4, 3)


@pytest.mark.parametrize("pixel, size, match", [((1, 2, 3), (4, 4), "shape"), ((np.nan, 0), (4, 4), "finite"),
                                                ((0, 0), (4,), "width, height"), ((0, 0), (0, 4), "width")])
def test_camera_ray_refuses_bad_pixels_and_sizes(pixel, size, match):
    with pytest.raises(ValueError, match=match):
        vtex.Camera().ray(pixel, size)


def test_camera_ray_is_the_cores_camera():
    """Every pixel's depth from the core, along Camera.ray's direction, lands on the tilted plane
    rendered (a flipped axis or a pixel offset would miss it by far more than float32)."""
    n = np.array([0.3, -0.4, 0.866])
    n /= np.linalg.norm(n)
    t1 = np.cross(n, [1.0, 0.0, 0.0])
    t1 /= np.linalg.norm(t1)
    corners = 50 * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) @ np.stack([t1, np.cross(n, t1)])  # n.X = 0
    plane = vtex.Mesh(corners, [[0, 1, 2], [0, 2, 3]])
    cam = vtex.Camera(eye=(0.4, -2.5, 1.5), target=(0.1, 0.2, 0.0), fov=50)
    img = vtex.render(vtex.Scene(camera=cam, meshes=[plane], lights=[vtex.DirectionalLight()]), 23, 17)
    O, D = cam.ray(np.stack(np.meshgrid(np.arange(23), np.arange(17)), -1), (23, 17))
    depth = img.aovs["depth"].astype(np.float64)
    assert np.isfinite(depth).all()
    np.testing.assert_allclose((O + depth[..., None] * D) @ n, 0, atol=1e-6 * depth.max())


def test_scene_cell_numbers_cells_as_the_cell_id_aov(sphere32):
    """Scene.cell(i) of every pixel's cell_id AOV (the first cell its ray enters) names a cell
    that the pixel's ray passes through."""
    full = vtex.Texel.from_grid(np.ones((2, 2, 2)))
    a = vtex.Shell([deform.Affine.box([x, 0, 0], [0.4, 1, 1]) for x in (0.0, 0.5)], full)
    b = vtex.Shell([deform.Affine.box([x, 0, 0], [0.4, 1, 1]) for x in (1.0, 1.5, 2.0)], full)
    cam = vtex.Camera(eye=(1.2, -4.0, 0.5), target=(1.2, 0.5, 0.5), fov=40)
    scene = vtex.Scene(camera=cam, shells=[a, b], lights=[vtex.DirectionalLight()])
    img = vtex.render(scene, 48, 24)
    ids = img.aovs["cell_id"].astype(int)
    assert set(np.unique(ids)) == {-1, 0, 1, 2, 3, 4}
    ys, xs = np.nonzero(ids >= 0)
    O, D = cam.ray(np.stack([xs, ys], -1), (48, 24))
    for i, d in zip(ids[ys, xs], D):
        shell, local = scene.cell(i)
        assert shell is (a if i < 2 else b) and local == (i if i < 2 else i - 2)
        lo = shell.deformations[local].forward([[0, 0, 0]])[0]
        t = np.sort(np.stack([lo - O, lo + [0.4, 1, 1] - O]) / d, axis=0)  # the ray's slabs of the cell's box
        assert t[0].max() <= t[1].min() + 1e-9  # the ray passes through that cell


@pytest.mark.parametrize("i, error, match", [(3, ValueError, r"0\.\.2"), (-1, ValueError, r"0\.\.2"),
                                             (1.5, TypeError, "integer")])
def test_scene_cell_refuses_what_is_no_cell(sphere32, i, error, match):
    scene = vtex.Scene(shells=[vtex.Shell([deform.Affine()] * 3, sphere32)])
    with pytest.raises(error, match=match):
        scene.cell(i)

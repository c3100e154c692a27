"""Rendered images: the invariants of DESIGN.md section 5 (identity deformation, rigid motion and
uniform scale, the twisted sphere, thread-count independence) and argument checks.

Images are compared with each other (invariances) or with analytic coverage of a sphere by
the camera rays (the pinhole model written out in helpers.pixel_rays), never with stored
numbers from an earlier run.
"""

from __future__ import annotations

import time
import tracemalloc

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import vtex
from helpers import SPHERE_CENTER, SPHERE_RADIUS, closest_approach, make_scene, pixel_rays, random_trilinear
from vtex import deform

W, H = 128, 96


def pixel_difference(a: vtex.Image, b: vtex.Image) -> np.ndarray:
    """(H, W) largest absolute difference over R, G, B, A."""
    return np.abs(a.rgba.astype(np.float64) - b.rgba).max(axis=-1)


# == 5. identity deformation: curved rays == straight rays =====================================
# Tolerance. On an identity cell Newton's crossing solve is exact after one step (the map is
# linear and J = I), so curved crossings equal the straight divisions up to round-off. A pixel
# can then only differ where its ray grazes a voxel edge or corner to within round-off and the
# two paths enter different voxels: a set of measure ~0. We allow a mean difference of 1e-4
# and at most 0.5 % of the pixels (silhouettes, voxel edges) differing by more than 1e-3.
IDENTITY_MEAN, IDENTITY_PIXEL, IDENTITY_FRACTION = 1e-4, 1e-3, 0.005


def assert_same_image(a: vtex.Image, b: vtex.Image):
    d = pixel_difference(a, b)
    assert d.mean() < IDENTITY_MEAN, f"mean difference {d.mean():.3g}"
    assert (d > IDENTITY_PIXEL).mean() <= IDENTITY_FRACTION, f"{(d > IDENTITY_PIXEL).sum()} pixels differ"


def test_identity_trilinear_curved_equals_affine_straight(carved32):
    """Floor 0.05 below the cell (a gap); the floor on the base is the next test."""
    curved = vtex.render(make_scene(deform.Trilinear.box([0, 0, 0], [1, 1, 1]), carved32), W, H, mode="curved")
    straight = vtex.render(make_scene(deform.Affine(), carved32), W, H, mode="straight")
    assert (straight.aovs["cell_id"] == 0).mean() > 0.1  # the cell fills a good part of the picture
    assert 0.05 < (straight.aovs["alpha"][straight.aovs["cell_id"] == 0] < 1).mean() < 0.95  # ... and the floor shows
    assert_same_image(curved, straight)


def test_any_affine_cell_curved_equals_straight(carved32):
    """The same invariant for a rotated, anisotropically scaled affine cell (curved mode runs
    the Newton walker and boundary refinement on it, straight mode divides)."""
    R = Rotation.from_rotvec([0.1, 0.2, 0.4]).as_matrix()
    T = deform.Affine(np.diag([0.8, 1.2, 0.9]) @ R, [0.2, 0.1, 0.3])
    scenes = make_scene(T, carved32)
    assert_same_image(vtex.render(scenes, W, H, mode="curved"), vtex.render(scenes, W, H, mode="straight"))


def test_adjacent_cells_curved_equals_straight(carved32):
    """Two cells sharing a face: a ray leaves one and enters the next at the same t."""
    cells = [deform.Affine.box([0, 0, 0], [1, 1, 1]), deform.Affine.box([1, 0, 0], [1, 1, 1])]
    cam = vtex.Camera(eye=(1.0, -2.5, 1.8), target=(1.0, 0.5, 0.4), fov=40.0)
    scene = make_scene(cells, carved32, camera=cam)
    assert_same_image(vtex.render(scene, W, H, mode="curved"), vtex.render(scene, W, H, mode="straight"))


def test_identity_with_floor_on_the_base(sphere32):
    """The floor is the cell's base (w = 0), as for a shell on its base surface: shadow rays
    from the floor start inside the cell. Regression: at 392e392 curved mode ignored a cell
    containing the ray's origin, so the texel cast no shadow on its own base."""
    curved = vtex.render(make_scene(deform.Trilinear.box([0, 0, 0], [1, 1, 1]), sphere32, floor_z=0.0), W, H,
                         mode="curved")
    straight = vtex.render(make_scene(deform.Affine(), sphere32, floor_z=0.0), W, H, mode="straight")
    assert_same_image(curved, straight)


# == 6. rigid motion and uniform scale =============================================================
# Tolerance. Opacity is integrated over texel-space lengths, normals go through J^-T (a
# similarity scales them uniformly, and they are normalised), the point light does not fall off
# and the Newton tolerances are in texel units: the picture is invariant up to round-off. What
# is not scale-free are the absolute offsets (1e-7 (1 + |P|)) that lift shadow-ray origins off
# surfaces, so a ray grazing an edge may flip. We allow a mean difference of 1e-4 and 0.2 % of
# the pixels differing by more than 1e-2.
def invariance_scene(rng, texel):
    tri = random_trilinear(rng, amplitude=0.15, origin=(0.6, 0.0, 0.0))
    tw = deform.Twist(1.5, offset=(-0.7, 0.0, 0.0))
    cam = vtex.Camera(eye=(0.5, -2.8, 1.6), target=(0.4, 0.5, 0.4), fov=40.0)
    return make_scene([tri, tw], texel, camera=cam, kappa=300.0)


# Tiny and huge scenes too: the offsets that lift shadow rays off a surface are in units of the
# scene's size (a scene 1e-6 across rendered 8 % of its pixels wrong with absolute ones).
# The volume shadows' cache too: its map is laid out from the cells, not the world's axes.
@pytest.mark.parametrize("volume_shadows", ["cache", "exact"])
@pytest.mark.parametrize("scale", [1.0, 2.5, 0.4, 1e-6, 1e6], ids=["rigid", "scale-2.5", "scale-0.4", "1e-6", "1e6"])
def test_rigid_motion_and_uniform_scale_leave_the_image_unchanged(scale, volume_shadows, rng, sphere32):
    scene = invariance_scene(rng, sphere32)
    R = Rotation.from_rotvec([0.3, -0.7, 1.1]).as_matrix()
    t = np.array([3.0, -1.0, 2.0]) * scale  # a motion of the scene's own size
    a = vtex.render(scene, W, H, volume_shadows=volume_shadows)
    b = vtex.render(scene.transformed(scale * R, t), W, H, volume_shadows=volume_shadows)
    assert (a.aovs["cell_id"] >= 0).mean() > 0.1 and len(np.unique(a.aovs["cell_id"])) == 3  # both cells show
    d = pixel_difference(a, b)
    assert d.mean() < 1e-4
    assert (d > 1e-2).mean() <= 0.002
    # depth is a scene length: it scales with the scene
    finite = np.isfinite(a.aovs["depth"]) & np.isfinite(b.aovs["depth"])
    assert finite.mean() > 0.5 and (np.isfinite(a.aovs["depth"]) != np.isfinite(b.aovs["depth"])).mean() < 0.002
    rel = np.abs(b.aovs["depth"][finite] / scale - a.aovs["depth"][finite]) / a.aovs["depth"][finite]
    assert np.quantile(rel, 0.99) < 1e-4


# == 7. the twisted sphere ==========================================================================
SPHERE_CAMERA = vtex.Camera(eye=(0.5, -2.0, 1.2), target=(0.5, 0.5, 0.45), fov=30.0)


def sphere_scene(T, texel):
    return make_scene(T, texel, camera=SPHERE_CAMERA, floor_z=None, kappa=2000.0)


@pytest.fixture(scope="module")
def untwisted_sphere(sphere64):
    return vtex.render(sphere_scene(deform.Affine(), sphere64), W, H, mode="straight")


@pytest.mark.parametrize("rate", [1.0, 1.5, 2.0, 3.0])
def test_twisted_sphere_renders_like_the_sphere(rate, sphere64, untwisted_sphere):
    """A twist about the w axis through the sphere's centre maps the sphere onto itself.

    Coverage oracle: the scene-space object is the sphere itself, so a camera ray whose
    closest approach to the centre is below r - 2h (h a voxel) must be opaque, one above
    r + 2h must see nothing.
    Shading tolerance: the twisted texel's voxels are turned by rate * w against the scene, so
    away from the silhouette a ray lands in a differently placed voxel whose (exact, radial)
    normal differs by up to the angle of one voxel, h / r = 0.045 rad: diffuse terms change by
    up to ~0.05 and the Phong highlight (shininess 32, ks 0.3) by ~0.1; we allow 0.15 per
    pixel and a mean of 0.005 off the silhouette, 0.01 over the whole picture.
    Regression: at 392e392 rays through the middle of the sphere came out transparent from
    rate 2 on (the walker gave up when the curved path missed the predicted exit face).
    """
    img = vtex.render(sphere_scene(deform.Twist(rate, center=(0.5, 0.5)), sphere64), W, H)
    O, D = pixel_rays(SPHERE_CAMERA, W, H)
    dist = closest_approach(O, D, SPHERE_CENTER)
    h = 1 / 64
    deep, outside = dist < SPHERE_RADIUS - 2 * h, dist > SPHERE_RADIUS + 2 * h
    assert deep.mean() > 0.1
    alpha = img.aovs["alpha"]
    assert alpha[deep].min() > 0.99, f"{(alpha[deep] <= 0.99).sum()} rays through the sphere are not opaque"
    assert alpha[outside].max() < 0.01
    d = pixel_difference(img, untwisted_sphere)
    ring = ~deep & ~outside
    assert d.mean() < 0.01
    assert d[~ring].mean() < 0.005 and d[~ring].max() < 0.15


@pytest.mark.parametrize("rate", [1.0, 2.5, -3.0])
def test_inverse_transpose_jacobian_carries_sphere_normals(rate, rng):
    """Closed form: with g(U) = |T(U) - c|^2 = |U - c|^2 for a twist about an axis through c,
    grad_U g = J^T grad_X g, so J^-T (U - c) = T(U) - c: the texel normal at a sphere point is
    carried exactly onto the scene normal at its image (and J itself does not do that)."""
    T = deform.Twist(rate, center=(0.5, 0.5))
    n = rng.normal(size=(200, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    U = SPHERE_CENTER + SPHERE_RADIUS * n
    J = T.jacobian(U)
    N_s = np.linalg.solve(np.transpose(J, (0, 2, 1)), n[..., None])[..., 0]
    radial = (T.forward(U) - SPHERE_CENTER) / SPHERE_RADIUS
    np.testing.assert_allclose(N_s, radial, atol=1e-12)
    # the test discriminates: J n is not the normal (it is for points on the axis only)
    wrong = np.einsum("nij,nj->ni", J, n)
    wrong /= np.linalg.norm(wrong, axis=1, keepdims=True)
    assert np.max(np.linalg.norm(np.cross(wrong, radial), axis=1)) > 0.1


# == 8. thread count ================================================================================
def test_thread_count_does_not_change_the_image(rng, sphere32):
    scene = invariance_scene(rng, sphere32)
    images = [vtex.render(scene, 96, 80, threads=n) for n in (1, 2, 7)]
    for img in images[1:]:
        assert img.rgba.tobytes() == images[0].rgba.tobytes()
        assert img.aovs.keys() == images[0].aovs.keys()
        for name, a in img.aovs.items():
            assert a.tobytes() == images[0].aovs[name].tobytes(), name
    assert (images[0].aovs["cell_id"] >= 0).any()


def test_image_has_the_documented_aovs(sphere32):
    img = vtex.render(sphere_scene(deform.Twist(1.0), sphere32), 40, 30)
    assert img.rgba.shape == (30, 40, 4) and img.rgba.dtype == np.float32
    assert set(img.aovs) == {"depth", "normal", "position", "albedo", "alpha", "evals", "crossings", "cell_id",
                             "stuck"}
    assert all(img.aovs[name].shape == (30, 40, 3) for name in ("normal", "position", "albedo"))
    assert not img.aovs["stuck"].any() and img.metadata["stuck_pixels"] == 0
    np.testing.assert_array_equal(img.aovs["alpha"], img.rgba[..., 3])
    miss = img.aovs["cell_id"] < 0
    assert miss.any() and (~miss).any()
    assert np.all(np.isinf(img.aovs["depth"][miss])) and np.all(img.aovs["crossings"][miss] == 0)
    # depth of an opaque pixel: where its ray enters the sphere (closed form), within 3 voxels:
    # at kappa 2000 one voxel of full density has an optical depth of 62, so half coverage is
    # reached in the antialiased surface voxels
    O, D = pixel_rays(SPHERE_CAMERA, 40, 30)
    dist = closest_approach(O, D, SPHERE_CENTER)
    deep = dist < SPHERE_RADIUS - 2 / 32
    t_enter = np.einsum("hwk,k->hw", D, SPHERE_CENTER - O) - np.sqrt(np.maximum(SPHERE_RADIUS**2 - dist**2, 0))
    assert deep.sum() > 50
    np.testing.assert_allclose(img.aovs["depth"][deep], t_enter[deep], atol=3 / 32)
    hit = img.aovs["alpha"] > 0.5
    assert np.all(img.aovs["evals"][hit] >= img.aovs["crossings"][hit]) and img.metadata["mode"] == "curved"


# == 10. bad input, raised before any work ==========================================================
@pytest.fixture(scope="module")
def small_scene(sphere32):
    return sphere_scene(deform.Affine(), sphere32)


@pytest.mark.parametrize("w, h", [(0, 10), (10, 0), (-4, 10), (10, -1)])
def test_render_refuses_empty_sizes(small_scene, w, h):
    with pytest.raises(ValueError):
        vtex.render(small_scene, w, h)


@pytest.mark.parametrize("w, h", [(64.0, 10), (10, "10"), (True, 10), (None, 10)])
def test_render_refuses_non_integer_sizes(small_scene, w, h):
    with pytest.raises(TypeError):
        vtex.render(small_scene, w, h)


@pytest.mark.parametrize("w, h", [(100_000, 100_000), (65_536, 65_536), (10, 10**9)])
def test_render_refuses_absurd_sizes_without_allocating(small_scene, w, h):
    tracemalloc.start()
    start = time.perf_counter()
    try:
        with pytest.raises(ValueError):
            vtex.render(small_scene, w, h)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert time.perf_counter() - start < 1.0
    assert peak < 1 << 20


def test_straight_mode_refuses_curved_cells(sphere32):
    scene = sphere_scene([deform.Affine(), deform.Twist(1.0, offset=(2, 0, 0))], sphere32)
    with pytest.raises(ValueError, match="curved"):
        vtex.render(scene, 8, 8, mode="straight")


def test_render_refuses_bad_options(small_scene):
    with pytest.raises(ValueError, match="mode"):
        vtex.render(small_scene, 8, 8, mode="bent")
    with pytest.raises(ValueError):
        vtex.render(small_scene, 8, 8, threads=0)
    with pytest.raises(TypeError):
        vtex.render("scene", 8, 8)


# == adaptive supersampling =======================================================================
def test_adaptive_supersampling_refines_edges_only_and_does_not_depend_on_bands_or_threads(sphere64):
    """refine > 0: pixels that differ from a neighbour get the spp samples, the others keep the
    centre's one. The result does not depend on how the rows are split into bands (each band
    traces a row of apron above and below) nor on the threads; unrefined pixels equal the
    1 spp picture; refined ones equal the full-spp picture; the refined set is the edges."""
    scene = make_scene(deform.Affine(), sphere64, camera=SPHERE_CAMERA, kappa=2000.0)
    one = vtex.render(scene, W, H)
    full = vtex.render(scene, W, H, spp=4)
    adaptive = vtex.render(scene, W, H, spp=4, refine=0.1, threads=1)
    banded = vtex.render(scene, W, H, spp=4, refine=0.1, threads=2, progress=True)  # bands of 32 rows
    np.testing.assert_array_equal(adaptive.rgba, banded.rgba)
    same_as_one = np.all(adaptive.rgba == one.rgba, axis=-1)
    same_as_full = np.all(adaptive.rgba == full.rgba, axis=-1)
    assert np.all(same_as_one | same_as_full)
    # what the rule refines, recomputed here from the 1 spp picture
    c = one.rgba.astype(np.float64)
    jump = np.zeros((H, W), bool)
    for axis in (0, 1):
        d = np.abs(np.diff(c, axis=axis)).max(-1) > 0.1
        if axis == 0:
            jump[1:] |= d
            jump[:-1] |= d
        else:
            jump[:, 1:] |= d
            jump[:, :-1] |= d
    changed = ~np.all(full.rgba == one.rgba, axis=-1)  # where refining makes a difference at all
    assert np.array_equal(same_as_full & changed, jump & changed)
    assert 0.02 < jump.mean() < 0.5  # the silhouette and the floor's edges, not the whole picture
    assert (adaptive.aovs["evals"] >= one.aovs["evals"]).all()

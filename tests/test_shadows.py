"""Shadows: a shell's shadow on the ground against its silhouette seen from the light, and
voxels shadowed by another shell (volume_shadows) against Beer-Lambert; the volume shadows'
cache against Beer-Lambert behind a slab, against the exact shadow rays, and across threads."""

from __future__ import annotations

import numpy as np
import pytest

import vtex
from vtex import _core
from vtex._pack import pack


@pytest.fixture(scope="module")
def ball():
    return vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.35), 16)


@pytest.mark.slow
@pytest.mark.parametrize("volume_shadows", ["exact", "cache"])
@pytest.mark.parametrize("shading", ["normal", "ellipsoid"])
def test_the_shadow_on_the_ground_is_the_silhouette_seen_from_the_light(ball, shading, volume_shadows):
    """A point light above a furry torus: every ground point seen by a side camera is in shadow
    exactly when the light, looking at it, sees the shell in front of it. Metric: ground pixels
    whose shadow disagrees with the light's view, as the distance (in the light camera's pixels)
    from where they land to the silhouette seen from the light, within a voxel's footprint
    there plus a pixel. The ground casts shadow rays through the shell ("exact", as without
    volume shadows), or reads the volume shadows' cache ("cache")."""
    from scipy import ndimage

    shell = vtex.Shell.from_surface(vtex.surfaces.torus(1.0, 0.35, cells=(12, 6)), 0.3, ball, kappa=3000,
                                    rotations=False)
    ground = vtex.Mesh.plane(center=(0, 0, -1.2), size=12)
    light = np.array([0.4, -0.3, 4.0])
    lights = [vtex.PointLight(position=tuple(light))]
    W = H = 192
    eye_cam = vtex.Camera(eye=(0.0, -5.0, 3.5), target=(0, 0, -1.0), fov=50)
    lit = vtex.Scene(camera=eye_cam, meshes=[ground], lights=lights, ambient=(0, 0, 0))
    shadowed = vtex.Scene(camera=eye_cam, shells=[shell], meshes=[ground], lights=lights, ambient=(0, 0, 0))
    a = vtex.render(lit, W, H, shading=shading)
    b = vtex.render(shadowed, W, H, shading=shading, volume_shadows=volume_shadows)
    # ground pixels that the shell does not hide from the eye
    eye_ray = vtex.render(vtex.Scene(camera=eye_cam, shells=[shell]), W, H, shading=shading).aovs["alpha"] < 0.01
    ground_px = eye_ray & np.isfinite(a.aovs["depth"])
    in_shadow = b.rgba[..., 0] < 0.5 * a.rgba[..., 0]
    # their ground points, from the depth AOV, seen by a camera at the light
    from helpers import pixel_rays
    O, D = pixel_rays(eye_cam, W, H)
    X = O + D * a.aovs["depth"][..., None]
    light_cam = vtex.Camera(eye=tuple(light), target=(0, 0, -1.2), up=(0, 1, 0), fov=70)
    from_light = vtex.render(vtex.Scene(camera=light_cam, shells=[shell]), W, H, shading=shading).aovs["alpha"] > 0.5
    fwd, right, up, tan_half = light_cam.frame()
    v = X[ground_px] - light
    z = v @ fwd
    px = ((v @ right) / z / tan_half + 1) / 2 * W - 0.5
    py = (1 - (v @ up) / z / tan_half) / 2 * H - 0.5
    i, j = np.clip(np.round(py).astype(int), 0, H - 1), np.clip(np.round(px).astype(int), 0, W - 1)
    expected = from_light[i, j]
    got = in_shadow[ground_px]
    edge = from_light ^ ndimage.binary_erosion(from_light)
    dist = ndimage.distance_transform_edt(~edge)[i, j]
    wrong = got != expected
    assert expected.mean() > 0.05 and got.mean() > 0.05
    # a voxel of the shell (the longest cell edge over 16) at its nearest distance from the light
    U = np.array([[a_, b_, c_] for c_ in (0, 1) for b_ in (0, 1) for a_ in (0, 1)], float)
    corners = np.concatenate([T.forward(U) for T in shell.deformations]).reshape(-1, 8, 3)
    edge_len = np.linalg.norm(corners[:, 1] - corners[:, 0], axis=1).max()
    near = np.linalg.norm(corners.reshape(-1, 3) - light, axis=1).min()
    footprint = edge_len / 16 / (2 * np.tan(np.radians(35)) * near) * H
    print(f"{shading}, {volume_shadows}: {wrong.mean():.2%} of {ground_px.sum()} ground pixels disagree, at most "
          f"{dist[wrong].max() if wrong.any() else 0:.2f} px from the light's silhouette; voxel footprint "
          f"{footprint:.2f} px")
    assert (dist[wrong].max() if wrong.any() else 0) <= footprint + 1.0


def test_a_shell_shadows_the_voxels_of_another(ball):
    """volume_shadows="exact": a box of fur under a full box, a light straight above. With no
    ambient, every pixel of the lower box is dimmed by exactly the upper box's transmittance
    along the vertical, exp(-kappa h) (its texel is full at every level, so the shadow level
    does not matter). About the exact shadow rays (their start's bias): the cache's maps of the
    two scenes differ (the upper box changes their grid), and so does the lower box's own
    shadow in them (test_the_cache_agrees_with_the_exact_rays)."""
    full = vtex.Texel.from_grid(np.ones((4, 4, 4)))
    kappa_up = 1.3
    lower = vtex.Shell([vtex.deform.Affine.box([0, 0, 0], [1, 1, 0.5])], ball, kappa=80)
    upper = vtex.Shell([vtex.deform.Affine.box([-1, -1, 1.0], [3, 3, 0.5])], full, kappa=kappa_up)
    cam = vtex.Camera(eye=(0.5, -2.5, 0.25), target=(0.5, 0.5, 0.25), fov=16)
    light = [vtex.DirectionalLight(direction=(0, 0, -1))]
    dark = dict(lights=light, ambient=(0, 0, 0), background=(0, 0, 0))
    base = vtex.render(vtex.Scene(camera=cam, shells=[lower], **dark), 48, 32, volume_shadows="exact")
    shaded = vtex.render(vtex.Scene(camera=cam, shells=[lower, upper], **dark), 48, 32, volume_shadows="exact")
    seen = (base.aovs["alpha"] > 0.5) & (base.rgba[..., :3].sum(-1) > 1e-3)  # lit voxels in view
    assert seen.mean() > 0.05
    ratio = shaded.rgba[..., :3][seen].sum(1) / base.rgba[..., :3][seen].sum(1)
    # the upper box is 0.5 thick: half a texel length in z, so tau = kappa * 1 (texel units);
    # to the bias of the shadow rays' start offset (1e-7 of the scene's size, which the upper
    # box changes: its lower box's density over it, kappa 80, is a few 1e-5 of tau)
    np.testing.assert_allclose(ratio, np.exp(-kappa_up), rtol=1e-4)
    # with LOD the shadow rays keep the primary cone's radius and read coarser levels: a full
    # texel is the same at every level, so the same dimming
    base_lod = vtex.render(vtex.Scene(camera=cam, shells=[lower], **dark), 48, 32, volume_shadows="exact",
                           lod=4.0)
    shaded_lod = vtex.render(vtex.Scene(camera=cam, shells=[lower, upper], **dark), 48, 32, volume_shadows="exact",
                             lod=4.0)
    seen_lod = (base_lod.aovs["alpha"] > 0.5) & (base_lod.rgba[..., :3].sum(-1) > 1e-3)
    # (to the same bias: read trilinearly, the ball's coarse levels reach a little further up
    # the shadow rays, 1e-5 of tau)
    np.testing.assert_allclose(shaded_lod.rgba[..., :3][seen_lod].sum(1) / base_lod.rgba[..., :3][seen_lod].sum(1),
                               np.exp(-kappa_up), rtol=3e-5)
    # without volume shadows the voxels are lit as before
    off = vtex.render(vtex.Scene(camera=cam, shells=[lower, upper], **dark), 48, 32)
    alone = vtex.render(vtex.Scene(camera=cam, shells=[lower], **dark), 48, 32)
    np.testing.assert_allclose(off.rgba[seen], alone.rgba[seen], atol=1e-6)


@pytest.fixture(scope="module")
def tuft_scene():
    """Fur over a plane seen from the side, lit from above (and a point light beside)."""
    fur = vtex.author.strands(vtex.author.tuft(count=80, seed=1, spread=0.45), radius=0.02, resolution=16)
    shell = vtex.Shell.from_surface(vtex.surfaces.plane(size=2, cells=4), 0.6, fur, kappa=80)
    return lambda lights: vtex.Scene(camera=vtex.Camera(eye=(0, -3.0, 0.3), target=(0, 0, 0.3), fov=30),
                                     shells=[shell], lights=lights, ambient=(0, 0, 0), background=(0, 0, 0))


@pytest.mark.parametrize("volume_shadows", ["cache", "exact"])
def test_volume_shadows_darken_fur_from_within(tuft_scene, volume_shadows):
    """Self-shadowing: lit from above, fur seen from the side darkens with volume shadows, the
    more the deeper (the tips, in the top rows, the least)."""
    scene = tuft_scene([vtex.DirectionalLight(direction=(0, 0, -1))])
    a = vtex.render(scene, 64, 48, shading="ellipsoid")
    b = vtex.render(scene, 64, 48, shading="ellipsoid", volume_shadows=volume_shadows)
    rows = a.aovs["alpha"].mean(1) > 0.2
    dim = b.rgba[..., :3].sum((1, 2))[rows] / a.rgba[..., :3].sum((1, 2))[rows]
    assert np.all(dim <= 1 + 1e-6) and dim[len(dim) // 2] < 0.75 * dim[0] and dim[-1] < 0.5


# -- the cache -----------------------------------------------------------------------------------

SLAB_KAPPA = 1.3
# A full slab over x, y in [-1, 2], z in [1, 1.5]: its texel runs (3, 3, 0.5) per unit of U.
SLAB = vtex.Shell([vtex.deform.Affine.box([-1, -1, 1.0], [3, 3, 0.5])], vtex.Texel.from_grid(np.ones((4, 4, 4))),
                  kappa=SLAB_KAPPA)


def beer_lambert_through_the_slab(P, L):
    """exp(-kappa rho l) from P towards unit directions L: l the length in texel units of the
    part of the ray from P inside the slab (written out: the slab's z range over L's z, and the
    texel's (1/3, 1/3, 2) per unit of scene length)."""
    z = np.clip(P[:, 2], 1.0, 1.5)
    scene_length = np.where(P[:, 2] < 1.5, (1.5 - z) / L[:, 2], 0.0)
    return np.exp(-SLAB_KAPPA * scene_length * np.linalg.norm(L * [1 / 3, 1 / 3, 2], axis=1))


@pytest.mark.parametrize("light", [vtex.DirectionalLight(direction=(0.3, 0.2, -1.0)),
                                   vtex.PointLight(position=(0.5, 0.4, 6.0))], ids=["directional", "point"])
def test_the_cache_reads_beer_lambert_behind_a_slab(rng, light):
    """The cache's read (core.shadow_transmittance, no skip) at points under a slab of density 1
    and inside its lower part, against exp(-kappa rho l) along the ray to the light; the exact
    shadow ray to 1e-5. Under the slab (0.1 under it and more) the neighbouring rays hold the
    same transmittance: the cache's tolerance in depth, 1/256. Inside, they cross the slab's
    faces at other depths than the point's ray: the bilinear read errs more, to 1 % (points 0.1
    inside and more, beyond the neighbour rays' reach of the faces' kinks)."""
    core = pack(vtex.Scene(shells=[SLAB], lights=[light]), shading="normal", volume_shadows="cache")
    figures = _core.build_shadows(core, 64, 64, 1)
    assert figures["maps"][0]["type"] == (0 if isinstance(light, vtex.DirectionalLight) else 1)
    to = np.array(light.packed()[1:4])
    for zs, tol in [((0.4, 0.9), 1 / 256), ((1.1, 1.4), 0.01)]:
        P = np.column_stack([rng.uniform(-0.2, 1.2, 400), rng.uniform(-0.2, 1.2, 400), rng.uniform(*zs, 400)])
        L = np.broadcast_to(to, P.shape) if isinstance(light, vtex.DirectionalLight) else to - P
        L = L / np.linalg.norm(L, axis=1, keepdims=True)
        expected = beer_lambert_through_the_slab(P, L)
        assert expected.max() < 0.9  # every point is in the slab's shadow
        cached, exact = np.empty(len(P)), np.empty(len(P))
        _core.shadow_transmittance(core, P, 0, False, cached)
        _core.shadow_transmittance(core, P, 0, True, exact)
        np.testing.assert_allclose(exact, expected, atol=1e-5)
        np.testing.assert_allclose(cached, expected, atol=tol)
    # beside the slab and above it: lit
    P = np.array([[4.0, 0.5, 1.2], [0.5, 0.5, 1.6], [0.5, 0.5, 3.0]])
    cached = np.empty(3)
    _core.shadow_transmittance(core, P, 0, False, cached)
    np.testing.assert_array_equal(cached, 1.0)


def test_meshes_read_the_cache_under_a_slab():
    """A ground plane under the slab, seen from the side beneath it, the light straight above,
    no ambient: the ground under the slab's middle is dimmed by exp(-kappa rho l) (l = 1 texel
    unit), read from the cache (to its tolerance) as from the exact shadow rays."""
    from helpers import pixel_rays
    cam = vtex.Camera(eye=(0.5, -2.5, 0.4), target=(0.5, 0.5, 0.0), fov=20)
    ground = vtex.Mesh.plane(center=(0.5, 0.5, 0.0), size=8, tiles=1)
    dark = dict(camera=cam, meshes=[ground], lights=[vtex.DirectionalLight(direction=(0, 0, -1))], ambient=(0, 0, 0))
    lit = vtex.render(vtex.Scene(**dark), 48, 32)
    O, D = pixel_rays(cam, 48, 32)
    X = O + D * lit.aovs["depth"][..., None]
    under = np.isfinite(lit.aovs["depth"]) & (np.abs(X[..., 0] - 0.5) < 1) & (np.abs(X[..., 1] - 0.5) < 1)
    assert under.mean() > 0.2
    for mode, tol in [("exact", 1e-5), ("cache", 1 / 256)]:
        img = vtex.render(vtex.Scene(shells=[SLAB], **dark), 48, 32, volume_shadows=mode)
        assert img.aovs["alpha"][under].max() == 1 and img.aovs["cell_id"][under].max() == -1  # the ground, no slab
        ratio = img.rgba[..., :3][under].sum(1) / lit.rgba[..., :3][under].sum(1)
        np.testing.assert_allclose(ratio, np.exp(-SLAB_KAPPA), atol=tol)


def test_the_cache_agrees_with_the_exact_rays(tuft_scene):
    """Fur lit from above and by a point light beside (a dark picture, the background black):
    with the cache the picture is the exact rays' to 8 % of its mean per pixel (strand shadows
    blur between the map's rays; 6 % measured), and as bright on the whole to 3 % (2 % darker
    measured: a neighbour ray runs through the strand a point lies on, where its own ray from
    one voxel towards the light may have left it)."""
    scene = tuft_scene([vtex.DirectionalLight(direction=(0.3, 0.1, -1)), vtex.PointLight(position=(1.5, -1.5, 1.5))])
    exact = vtex.render(scene, 64, 48, shading="ellipsoid", volume_shadows="exact").rgba[..., :3]
    cache = vtex.render(scene, 64, 48, shading="ellipsoid", volume_shadows="cache").rgba[..., :3]
    mean = exact.mean()
    mad = np.abs(cache - exact).mean()
    print(f"cache against exact: MAD {mad:.4f}, {mad / mean:.1%} of the mean {mean:.3f}; mean "
          f"{cache.mean() / mean - 1:+.2%}")
    assert mad < 0.08 * mean and abs(cache.mean() / mean - 1) < 0.03


def test_the_cache_does_not_depend_on_the_threads_or_bands(tuft_scene):
    """The same image on 1 and 3 threads, and rendered in bands of rows (progress: the cache is
    built once, before them): its map's rows are traced in any order, each ray on its own."""
    scene = tuft_scene([vtex.DirectionalLight(direction=(0.3, 0.1, -1)), vtex.PointLight(position=(1.5, -1.5, 1.5))])
    one = vtex.render(scene, 48, 72, shading="ellipsoid", volume_shadows="cache", threads=1)
    three = vtex.render(scene, 48, 72, shading="ellipsoid", volume_shadows="cache", threads=3, progress=True)
    np.testing.assert_array_equal(one.rgba, three.rgba)
    core = pack(scene, shading="ellipsoid", volume_shadows="cache")
    assert _core.build_shadows(core, 48, 72, 1) == _core.build_shadows(core, 48, 72, 3)


def test_the_cache_is_asked_of_scenes_that_read_one():
    core = pack(vtex.Scene(shells=[SLAB], lights=[vtex.DirectionalLight()]), volume_shadows="exact")
    with pytest.raises(ValueError, match="build_shadows: the scene's volume shadows read no cache"):
        _core.build_shadows(core, 8, 8, 1)
    with pytest.raises(ValueError, match="no cache built"):
        _core.shadow_transmittance(core, np.zeros((1, 3)), 0, False, np.empty(1))

"""Shadows: a shell's shadow on the ground against its silhouette seen from the light, and
voxels shadowed by another shell (volume_shadows) against Beer-Lambert."""

from __future__ import annotations

import numpy as np
import pytest

import vtex


@pytest.fixture(scope="module")
def ball():
    return vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.35), 16)


@pytest.mark.slow
@pytest.mark.parametrize("shading", ["normal", "ellipsoid"])
def test_the_shadow_on_the_ground_is_the_silhouette_seen_from_the_light(ball, shading):
    """A point light above a furry torus: every ground point seen by a side camera is in shadow
    exactly when the light, looking at it, sees the shell in front of it. Metric: ground pixels
    whose shadow disagrees with the light's view, as the distance (in the light camera's pixels)
    from where they land to the silhouette seen from the light, within a voxel's footprint
    there plus a pixel."""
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
    b = vtex.render(shadowed, W, H, shading=shading)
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
    print(f"{shading}: {wrong.mean():.2%} of {ground_px.sum()} ground pixels disagree, at most "
          f"{dist[wrong].max() if wrong.any() else 0:.2f} px from the light's silhouette; voxel footprint "
          f"{footprint:.2f} px")
    assert (dist[wrong].max() if wrong.any() else 0) <= footprint + 1.0


def test_a_shell_shadows_the_voxels_of_another(ball):
    """volume_shadows: a box of fur under a full box, a light straight above. With no ambient,
    every pixel of the lower box is dimmed by exactly the upper box's transmittance along
    the vertical, exp(-kappa h) (its texel is full at every level, so the shadow level does
    not matter)."""
    full = vtex.Texel.from_grid(np.ones((4, 4, 4)))
    kappa_up = 1.3
    lower = vtex.Shell([vtex.deform.Affine.box([0, 0, 0], [1, 1, 0.5])], ball, kappa=80)
    upper = vtex.Shell([vtex.deform.Affine.box([-1, -1, 1.0], [3, 3, 0.5])], full, kappa=kappa_up)
    cam = vtex.Camera(eye=(0.5, -2.5, 0.25), target=(0.5, 0.5, 0.25), fov=16)
    light = [vtex.DirectionalLight(direction=(0, 0, -1))]
    dark = dict(lights=light, ambient=(0, 0, 0), background=(0, 0, 0))
    base = vtex.render(vtex.Scene(camera=cam, shells=[lower], **dark), 48, 32, volume_shadows=True)
    shaded = vtex.render(vtex.Scene(camera=cam, shells=[lower, upper], **dark), 48, 32, volume_shadows=True)
    seen = (base.aovs["alpha"] > 0.5) & (base.rgba[..., :3].sum(-1) > 1e-3)  # lit voxels in view
    assert seen.mean() > 0.05
    ratio = shaded.rgba[..., :3][seen].sum(1) / base.rgba[..., :3][seen].sum(1)
    # the upper box is 0.5 thick: half a texel length in z, so tau = kappa * 1 (texel units);
    # to the bias of the shadow rays' start offset (1e-7 of the scene's size, which the upper
    # box changes: its lower box's density over it, kappa 80, is a few 1e-5 of tau)
    np.testing.assert_allclose(ratio, np.exp(-kappa_up), rtol=1e-4)
    # with LOD the shadow rays keep the primary cone's radius and read coarser levels: a full
    # texel is the same at every level, so the same dimming
    base_lod = vtex.render(vtex.Scene(camera=cam, shells=[lower], **dark), 48, 32, volume_shadows=True, lod=4.0)
    shaded_lod = vtex.render(vtex.Scene(camera=cam, shells=[lower, upper], **dark), 48, 32, volume_shadows=True,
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


def test_volume_shadows_darken_fur_from_within(ball):
    """Self-shadowing: lit from above, fur seen from the side darkens with volume shadows, the
    more the deeper (the tips, in the top rows, the least)."""
    fur = vtex.author.strands(vtex.author.tuft(count=80, seed=1, spread=0.45), radius=0.02, resolution=16)
    shell = vtex.Shell.from_surface(vtex.surfaces.plane(size=2, cells=4), 0.6, fur, kappa=80)
    scene = vtex.Scene(camera=vtex.Camera(eye=(0, -3.0, 0.3), target=(0, 0, 0.3), fov=30), shells=[shell],
                       lights=[vtex.DirectionalLight(direction=(0, 0, -1))], ambient=(0, 0, 0), background=(0, 0, 0))
    a = vtex.render(scene, 64, 48, shading="ellipsoid")
    b = vtex.render(scene, 64, 48, shading="ellipsoid", volume_shadows=True)
    rows = a.aovs["alpha"].mean(1) > 0.2
    dim = b.rgba[..., :3].sum((1, 2))[rows] / a.rgba[..., :3].sum((1, 2))[rows]
    assert np.all(dim <= 1 + 1e-6) and dim[len(dim) // 2] < 0.75 * dim[0] and dim[-1] < 0.5

"""Smooth reconstruction: the texel read trilinearly between its voxel centres.

Oracles: closed forms (a density linear in u integrates to its mean), scipy's map_coordinates
on the dense finest level (helpers.trilinear_density) along the exact path of the ray, and the
analytic sphere's Lambert shading; the ``"auto"`` shading against the two models it picks from.
"""

from __future__ import annotations

import numpy as np
import pytest

import vtex
from helpers import path_optical_depth, trilinear_density
from vtex import _core, deform
from vtex._pack import pack


def trace(core, O, D):
    return _core.trace_ray(core, np.asarray(O, np.float64), np.asarray(D, np.float64))


def test_a_density_linear_in_u_integrates_to_its_closed_form():
    """rho = a + b u at the voxel centres of an identity cell. Between the first and the last
    centre trilinear reproduces the line exactly, so a ray along v reads a + b u. Beyond them
    the texel wraps in u: the half voxels at u = 0 and u = 1 ramp linearly to the mean of the
    two end values, a + b / 2, so a ray along u integrates (1 - h)(a + b/2) over the inside and
    h (a + b/2) over the two half voxels: exactly a + b / 2."""
    n, a, b, kappa = 8, 0.2, 0.6, 0.7
    c = (np.arange(n) + 0.5) / n
    dens = np.broadcast_to((a + b * c)[:, None, None], (n, n, n)).copy()
    tex = vtex.Texel.from_grid(dens, tolerance=0.0)
    core = pack(vtex.Scene(shells=[vtex.Shell.from_cells(deform.Affine(), tex, kappa=kappa)]))
    for u in [0.07, 0.37, 0.5, 0.81, 0.93]:
        r = trace(core, [u, -1.0, 0.43], [0, 1, 0])
        assert -np.log(r["transmittance"]) == pytest.approx(kappa * (a + b * u), rel=1e-6)
    r = trace(core, [-1.0, 0.3, 0.6], [1, 0, 0])
    assert -np.log(r["transmittance"]) == pytest.approx(kappa * (a + b / 2), rel=1e-6)
    # in the end half voxels, the ramp between the two ends across the wrap
    xp = np.concatenate([[c[-1] - 1], c, [c[0] + 1]])
    fp = np.concatenate([[dens[-1, 0, 0]], dens[:, 0, 0], [dens[0, 0, 0]]])
    for u in [0.02, 0.05, 0.95, 0.98]:
        r = trace(core, [u, -1.0, 0.43], [0, 1, 0])
        assert -np.log(r["transmittance"]) == pytest.approx(kappa * np.interp(u, xp, fp), rel=1e-6)


def sparse_texel(n=32, seed=3):
    """Random blobs in an empty texel: the octree keeps coarse empty leaves beside fine ones,
    and coarse full ones inside, so the reads cross the bands of coarse leaves."""
    rng = np.random.default_rng(seed)
    g = (np.indices((n, n, n)).transpose(1, 2, 3, 0) + 0.5) / n
    d = np.zeros((n, n, n))
    for _ in range(4):
        centre, radius = rng.uniform(0.2, 0.8, 3), rng.uniform(0.08, 0.2)
        d = np.maximum(d, np.clip((radius - np.linalg.norm(g - centre, axis=-1)) * n * 0.4, 0, 1))
    tex = vtex.Texel.from_grid(d)
    assert tex.stats()["nodes"] < 0.5 * (8 * n ** 3 - 1) / 7  # sparse: coarse leaves exist
    return d, tex


@pytest.mark.parametrize("cell", ["affine", "twist", "trilinear"])
def test_optical_depth_through_a_sparse_octree_matches_the_dense_oracle(cell, rng):
    """Sparse texel (coarse empty and full leaves beside fine ones): -log(transmittance) against
    the dense finest level read trilinearly along the exact texel path (every step of the
    oracle a chord of 1/4000 voxel), for random rays through an affine, a twisted and a random
    trilinear cell. Straight in texel space (affine) the walk is exact to round-off (measured:
    3e-8 over 400 rays); curved, its chords follow the cubic through each step's crossings to
    1/64 voxel, and what is left of the arc's distance to them times the density's gradient
    stays below 0.15 % of tau, or 1e-4 for a ray grazing a blob."""
    d, tex = sparse_texel()
    T = {"affine": deform.Affine(np.diag([1.0, 1.3, 0.8]), [0.1, -0.2, 0.0]),
         "twist": deform.Twist(1.6, center=(0.5, 0.5)),
         "trilinear": deform.Trilinear(deform.Trilinear.box([0, 0, 0], [1, 1, 1]).corners.reshape(2, 2, 2, 3)
                                       .transpose(2, 1, 0, 3) +
                                       rng.uniform(-0.12, 0.12, (2, 2, 2, 3)))}[cell]
    kappa = 2.0
    core = pack(vtex.Scene(shells=[vtex.Shell.from_cells(T, tex, kappa=kappa)]))
    centre = T.forward([[0.5, 0.5, 0.5]])[0]
    checked = 0
    while checked < 12:
        target = centre + rng.uniform(-0.3, 0.3, 3)
        O = target + 2.5 * rng.normal(size=3)
        D = (target - O) / np.linalg.norm(target - O)
        r = trace(core, O, D)
        if not r["t"] or r["transmittance"] > 0.999:
            continue
        t0, t1 = r["t"][0] - 0.05, r["t"][-1] + 0.05
        tau = path_optical_depth(T, d, O, D, kappa, np.linspace(t0, t1, 160_001), "trilinear")
        assert -np.log(r["transmittance"]) == pytest.approx(tau, rel=2e-3, abs=2e-4 if cell != "affine" else 1e-7)
        checked += 1


def test_the_bake_reads_the_texel_trilinearly():
    """Shell.bake samples the same reconstruction: scene points of an identity cell read the
    trilinear density of the dense level."""
    d, tex = sparse_texel(16)
    shell = vtex.Shell.from_cells(deform.Affine(), tex)
    P = np.random.default_rng(5).uniform(0.01, 0.99, (400, 3))
    n = len(P)
    density, albedo, cell, U = (np.empty(n, np.float32), np.empty((n, 3), np.float32), np.empty(n, np.int32),
                                np.empty((n, 3)))
    _core.sample_points(pack(vtex.Scene(shells=[shell])), P, 2, 0.0, density, albedo, cell, U)
    np.testing.assert_allclose(density, trilinear_density(tex.level(tex.levels)["density"], P), atol=2e-6)


# == no voxel facets: the analytic sphere's Lambert shading =========================================

def lambert_scene(ppv, size, resolution=128, kappa=2000.0):
    """An opaque sphere of radius 0.35 at `resolution`^3 in an identity cell, one directional
    light, no ambient, no highlight; the camera 3 units away, framed so that a voxel at the
    sphere's centre covers `ppv` pixels."""
    c, r = np.array([0.5, 0.5, 0.5]), 0.35
    tex = vtex.Texel.from_implicit(vtex.implicit.sphere(c, r), resolution, albedo=(1.0, 1.0, 1.0))
    shell = vtex.Shell.from_cells(deform.Affine(), tex, kappa=kappa, specular=0.0)
    dist = 3.0
    fov = np.degrees(2 * np.arctan(0.5 * size / (resolution * ppv) / dist))
    L = np.array([0.4, -0.7, 0.6]) / np.linalg.norm([0.4, -0.7, 0.6])
    scene = vtex.Scene(camera=vtex.Camera(eye=tuple(c - [0, dist, 0]), target=tuple(c), fov=fov), shells=[shell],
                       lights=[vtex.DirectionalLight(tuple(-L))], ambient=(0, 0, 0))
    return scene, c, r, L


def analytic_lambert(scene, size, c, r, L):
    """max(N.L, 0) of the analytic sphere per pixel centre, and the pixels to compare: on the
    sphere, away from the silhouette (N.V > 0.3) and the terminator (|N.L| > 0.1)."""
    fwd, right, up, th = scene.camera.frame()
    eye = np.array(scene.camera.eye)
    x = (np.arange(size) + 0.5)
    sx, sy = (2 * x[None, :] / size - 1) * th, (1 - 2 * x[:, None] / size) * th
    D = fwd + sx[..., None] * right + sy[..., None] * up
    D /= np.linalg.norm(D, axis=-1, keepdims=True)
    b = D @ (eye - c)
    disc = b * b - ((eye - c) @ (eye - c) - r * r)
    N = (eye + (-b - np.sqrt(np.maximum(disc, 0)))[..., None] * D - c) / r
    keep = (disc > 0) & (-(N * D).sum(-1) > 0.3) & (np.abs(N @ L) > 0.1)
    return np.clip(N @ L, 0, None), keep


def facet_energy(err, keep, ppv):
    """RMS of the error's part finer than 2 voxels (the error less its local mean over a
    (2 ppv + 1)^2 window): the voxel grid's own pattern, what the eye reads as facets."""
    from scipy.ndimage import uniform_filter

    k = 2 * ppv + 1
    e = np.where(keep, err, 0.0)
    w = uniform_filter(keep.astype(float), k)
    inner = keep & (w > 0.999)
    return float(np.sqrt(np.mean((e - uniform_filter(e, k) / np.maximum(w, 1e-9))[inner] ** 2)))


@pytest.mark.slow
@pytest.mark.parametrize("ppv", [2, 4])
def test_a_smooth_sphere_shades_like_the_analytic_one(ppv):
    """At 2 and 4 pixels per voxel (128^3), opaque, one directional light: the trilinear render
    matches the analytic sphere's Lambert shading within 1 % RMS inside the silhouette, and its
    voxel-scale error (facets) is under half that of the piecewise-constant render."""
    size = 256
    scene, c, r, L = lambert_scene(ppv, size)
    lam, keep = analytic_lambert(scene, size, c, r, L)
    assert keep.sum() > 20_000
    smooth = vtex.render(scene, size, size, shading="normal").rgba[..., 0] - lam
    faceted = vtex.render(scene, size, size, shading="normal", interpolation="nearest").rgba[..., 0] - lam
    rms = float(np.sqrt(np.mean(smooth[keep] ** 2)))
    print(f"{ppv} px/voxel: RMS {rms:.4f} (nearest {np.sqrt(np.mean(faceted[keep] ** 2)):.4f}); facets "
          f"{facet_energy(smooth, keep, ppv):.4f} against {facet_energy(faceted, keep, ppv):.4f}")
    assert rms < 0.01
    assert facet_energy(smooth, keep, ppv) < 0.5 * facet_energy(faceted, keep, ppv)


# == shading="auto" =================================================================================

def small_scene(texel, **shell):
    return vtex.Scene(camera=vtex.Camera(eye=(0.5, -1.0, 0.6), target=(0.5, 0.5, 0.4)),
                      shells=[vtex.Shell.from_cells(deform.Trilinear.box([0, 0, 0], [1, 1, 0.8]), texel, **shell)],
                      lights=[vtex.DirectionalLight((0.3, 0.6, -1.0))])


def test_auto_shades_fibres_by_their_ellipsoids_and_surfaces_by_their_normals():
    """Fibres (strands: no normal anywhere) render exactly as shading="ellipsoid"; a surface
    texel (normals on its surface voxels) as shading="normal", up to its interior voxels,
    which have no normal and which the surface hides."""
    fur = vtex.author.strands(vtex.author.tuft(count=40, seed=2), radius=0.01, resolution=32)
    fibres = small_scene(fur, kappa=60)
    np.testing.assert_array_equal(vtex.render(fibres, 48, 36).rgba,
                                  vtex.render(fibres, 48, 36, shading="ellipsoid").rgba)
    ball = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.35), 32)
    solid = small_scene(ball, kappa=400)
    auto, normal = vtex.render(solid, 48, 36).rgba, vtex.render(solid, 48, 36, shading="normal").rgba
    assert auto[..., 3].mean() > 0.2
    assert np.abs(auto - normal).mean() < 1e-3 and np.abs(auto - normal).max() < 0.05
    assert np.abs(vtex.render(solid, 48, 36, shading="ellipsoid").rgba - normal).mean() > 5e-3  # a real choice

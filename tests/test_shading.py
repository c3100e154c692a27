"""The ellipsoidal reflectance model (paper section 4): ellipse sampling against dense
quadrature over the ellipsoid, apparent and mean apparent areas against closed forms and
Monte Carlo, a fibre's highlight on the Kajiya-Kay cone, the core against the numpy
reference, and anisotropic occlusion in renders against Beer-Lambert."""

from __future__ import annotations

import numpy as np
import pytest

import vtex
from vtex import _core
from vtex import shading as sh
from vtex._pack import pack
from vtex.texel import sggx_matrix


def random_quadric(rng, spread=2.0):
    R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    r = np.exp(rng.uniform(-spread, 0, 3))
    return R @ np.diag(1 / r ** 2) @ R.T


def random_jacobian(rng):
    while True:
        J = np.eye(3) + 0.4 * rng.normal(size=(3, 3))
        if np.linalg.det(J) > 0.2:
            return J


def unit(rng):
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def test_apparent_ellipse_area_is_the_closed_form(rng):
    for _ in range(20):
        Q, d = random_quadric(rng), unit(rng)
        l, h, lam_l, lam_h = sh.apparent_ellipse(Q, d)
        assert abs(l @ d) < 1e-12 and abs(h @ d) < 1e-12 and abs(l @ h) < 1e-12
        assert np.pi / np.sqrt(lam_l * lam_h) == pytest.approx(sh.apparent_area(Q, d), rel=1e-10)
        # every lifted sample lies on the ellipsoid, on the side facing d
        M = sh.visible_points(Q, d, 16)
        np.testing.assert_allclose(np.einsum("ki,ij,kj->k", M, Q, M), 1, atol=1e-9)
        assert np.all((M @ Q) @ d >= -1e-9)


def test_mean_apparent_area_is_a_quarter_of_the_surface_and_the_paper_approximates_it(rng):
    for radii in ([1, 1, 1], [1, 0.5, 0.25], [1, 1, 0.03], [1, 0.05, 0.05]):
        Q = np.diag(1 / np.array(radii, float) ** 2)
        W = rng.normal(size=(40000, 3))
        W /= np.linalg.norm(W, axis=1, keepdims=True)
        mc = np.pi * np.sqrt(np.einsum("ki,ij,kj->k", W, Q, W) / np.linalg.det(Q)).mean()
        assert sh.mean_apparent_area(Q) == pytest.approx(mc, rel=0.01)
    # closed forms: a sphere (both pi r^2); a flat disc (exact pi r^2 / 2, the paper pi r^2 / 3:
    # -33 %); a needle of radius b << a (exact pi^2 a b / 4, the paper 2 pi a b / 3: -15 %)
    ratio = lambda r: sh.mean_apparent_area_paper(np.diag(1 / np.array(r) ** 2)) / \
        sh.mean_apparent_area(np.diag(1 / np.array(r) ** 2))
    assert ratio([1.0, 1.0, 1.0]) == pytest.approx(1, rel=1e-12)
    assert sh.mean_apparent_area(np.diag([1, 1, 1e8])) == pytest.approx(np.pi / 2, rel=1e-3)
    assert ratio([1.0, 1.0, 1e-4]) == pytest.approx(2 / 3, rel=1e-3)
    assert sh.mean_apparent_area(np.diag([1, 1e6, 1e6])) == pytest.approx(np.pi ** 2 / 4 * 1e-3, rel=1e-3)
    assert ratio([1.0, 1e-4, 1e-4]) == pytest.approx(8 / (3 * np.pi), rel=1e-3)


def test_ellipse_sampling_converges_to_quadrature_over_the_ellipsoid(rng):
    """Random ellipsoids, Jacobians, views and lights: the mean over the visible normals of
    the outline's samples against the paper's integral over the shape. Error (absolute, in
    units of the light's intensity) falls with the count; at the default it is under 1 %."""
    counts = (8, 16, sh.SAMPLES, 64)
    errors = {n: [] for n in counts}
    for _ in range(40):
        Qs = sh.scene_quadric(random_quadric(rng), np.linalg.inv(random_jacobian(rng)))
        d, L = unit(rng), unit(rng)
        ref = np.array(sh.illumination_quadrature(Qs, d, L, 32.0, 300, 600))
        for n in counts:
            errors[n].append(np.abs(np.array(sh.illumination(Qs, d, L, 32.0, n)) - ref))
    mean = {n: np.mean(e, axis=0) for n, e in errors.items()}
    for n in counts:
        print(f"{n:3d} samples: mean error diffuse {mean[n][0]:.4f}, specular {mean[n][1]:.4f}; "
              f"max {np.max(errors[n], axis=0).round(4).tolist()}")
    assert np.all(mean[sh.SAMPLES] < 0.01)
    assert np.all(mean[64] < mean[8] / 3)


def test_a_fibre_highlight_lies_on_the_kajiya_kay_cone():
    """A long thin ellipsoid along t (a fibre's normals are all normal to t): the averaged
    highlight peaks where the eye makes the angle pi - angle(t, L) with t, whatever its turn
    about t, as Kajiya and Kay's cone of reflection."""
    t = np.array([1.0, 0, 0])
    Q = np.diag(1 / np.array([1.0, 0.02, 0.02]) ** 2)
    theta_L = np.radians(60)
    L = np.array([np.cos(theta_L), 0, np.sin(theta_L)])
    alphas = np.radians(np.linspace(60, 170, 111))
    for beta in np.radians([60, 90, 120, 150]):
        spec = [sh.illumination(Q, np.array([np.cos(a), np.sin(a) * np.cos(beta), np.sin(a) * np.sin(beta)]), L,
                                64.0, 128)[1] for a in alphas]
        peak = np.degrees(alphas[int(np.argmax(spec))])
        assert peak == pytest.approx(180 - np.degrees(np.arccos(t @ L)), abs=3), (np.degrees(beta), peak)
        assert max(spec) > 0.05


def test_the_core_lifts_the_same_normals_as_the_reference(rng):
    for _ in range(10):
        Q, d = random_quadric(rng, 4.0), unit(rng)
        core = np.array(_core.visible_normals(Q, d, 16)).reshape(-1, 2, 3).transpose(1, 0, 2).reshape(-1, 3)
        M = sh.visible_points(Q, d, 16)
        ref = M @ Q
        ref /= np.linalg.norm(ref, axis=1, keepdims=True)
        np.testing.assert_allclose(core, ref, atol=1e-12)


def test_node_matrices_give_the_extinction_ratio(rng):
    S = []
    for _ in range(20):
        A = rng.normal(size=(3, 3))
        M = A @ A.T
        M /= np.trace(M)
        S.append([M[0, 0], M[1, 1], M[2, 2], M[0, 1], M[0, 2], M[1, 2]])
    S = np.array(S + [[1 / 3, 1 / 3, 1 / 3, 0, 0, 0], [0, 0, 1, 0, 0, 0]])
    for mean in ("exact", "paper"):
        P = sggx_matrix(sh.node_ellipsoids(S, mean).astype(np.float64))
        for s, p in zip(S, P):
            w = unit(rng)
            assert np.sqrt(w @ p @ w) == pytest.approx(sh.extinction_ratio(sggx_matrix(s), w, mean == "exact"),
                                                       rel=1e-5)
    assert np.allclose(sggx_matrix(sh.node_ellipsoids(S[-2:-1]).astype(float))[0], np.eye(3), atol=1e-6)  # round: 1


def fibre_texel(axis: int):
    """A full texel whose voxels are fibres along `axis` (SGGX (I - t t^T) / 2)."""
    n = 4
    s = np.full(6, 0.0)
    s[[0, 1, 2]] = 0.5
    s[axis] = 0.0
    return vtex.Texel.from_grid(np.ones((n, n, n)), sggx=np.broadcast_to(s, (n, n, n, 6)).astype(np.float32))


@pytest.mark.parametrize("mean", ["exact", "paper"])
def test_fur_is_more_transparent_along_its_strands(mean):
    """Beer-Lambert through a unit box of fibres along x: along x and along y the optical depth
    is kappa times the closed-form ratio sigma(w) / sigma_mean of the fibre ellipsoid."""
    tex, kappa = fibre_texel(0), 0.7
    box = vtex.Shell([vtex.deform.Affine()], tex, kappa=kappa)
    core = pack(vtex.Scene(shells=[box]), shading="ellipsoid", mean=mean)
    P = sggx_matrix(sh.node_ellipsoids(tex.sggx[:1], mean).astype(np.float64))[0]
    along = _core.trace_ray(core, np.array([-1.0, 0.5, 0.5]), np.array([1.0, 0, 0]))["transmittance"]
    across = _core.trace_ray(core, np.array([0.5, -1.0, 0.5]), np.array([0, 1.0, 0]))["transmittance"]
    assert along == pytest.approx(np.exp(-kappa * np.sqrt(P[0, 0])), rel=1e-6)
    assert across == pytest.approx(np.exp(-kappa * np.sqrt(P[1, 1])), rel=1e-6)
    assert along > across
    # the normal mode keeps isotropic occlusion
    flat = pack(vtex.Scene(shells=[box]), shading="normal")
    assert _core.trace_ray(flat, np.array([-1.0, 0.5, 0.5]), np.array([1.0, 0, 0]))["transmittance"] == \
        pytest.approx(np.exp(-kappa), rel=1e-6)


def test_ellipsoid_images_keep_the_invariances(rng):
    """DESIGN.md invariants 4, 5 and 9 with shading='ellipsoid': a rigid motion with uniform
    scale, the thread count, and curved against straight rays through an identity cell."""
    from scipy.spatial.transform import Rotation

    tex = vtex.author.strands(vtex.author.tuft(count=30, seed=2, spread=0.4), radius=0.03, resolution=16)
    cells = [vtex.deform.Affine()]
    scene = vtex.Scene(camera=vtex.Camera(eye=(0.5, -1.8, 1.2), target=(0.5, 0.5, 0.4)),
                       shells=[vtex.Shell(cells, tex, kappa=60)],
                       lights=[vtex.DirectionalLight(), vtex.PointLight(position=(1.5, -1.0, 2.0), intensity=0.5)])
    a = vtex.render(scene, 48, 40, shading="ellipsoid", threads=1).rgba
    assert a[..., 3].mean() > 0.1
    np.testing.assert_array_equal(vtex.render(scene, 48, 40, shading="ellipsoid", threads=2).rgba, a)
    R = Rotation.random(random_state=3).as_matrix() * 2.5
    moved = vtex.render(scene.transformed(R, rng.normal(size=3)), 48, 40, shading="ellipsoid").rgba
    assert np.mean(np.abs(moved - a) > 1e-3) < 0.003
    straight = vtex.render(scene, 48, 40, shading="ellipsoid", mode="straight").rgba
    np.testing.assert_allclose(straight, a, atol=2e-4)


def test_bad_shading_arguments_are_refused():
    scene = vtex.Scene()
    with pytest.raises(ValueError, match="shading must be one of"):
        vtex.render(scene, 8, 8, shading="toon")
    with pytest.raises(ValueError, match="even"):
        vtex.render(scene, 8, 8, shading="ellipsoid", samples=15)
    with pytest.raises(ValueError, match="mean must be one of"):
        vtex.render(scene, 8, 8, shading="ellipsoid", mean="rough")

"""The analytic (SGGX) mode: its closed forms against independent quadrature and closed forms,
against the paper's sampled mean (both modes of the same ellipsoid), the core against the numpy
reference, and rendered images of the two modes side by side."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import elliprd, elliprf

import vtex
from test_shading import random_jacobian, random_quadric, unit
from vtex import _core
from vtex import shading as sh


def sphere_directions(n_theta=400, n_phi=800):
    """Midpoint rule in (cos theta, phi): directions and the weight of each (sum 4 pi)."""
    ct = -1 + (np.arange(n_theta) + 0.5) * 2 / n_theta
    ph = (np.arange(n_phi) + 0.5) * 2 * np.pi / n_phi
    st = np.sqrt(1 - ct ** 2)
    u = np.stack([np.outer(st, np.cos(ph)), np.outer(st, np.sin(ph)), np.outer(ct, np.ones(n_phi))], -1)
    return u.reshape(-1, 3), 4 * np.pi / (n_theta * n_phi)


def random_cases(rng, n=40):
    for _ in range(n):
        yield sh.scene_quadric(random_quadric(rng), np.linalg.inv(random_jacobian(rng))), unit(rng), unit(rng)


def test_the_core_carlson_integrals_match_scipy(rng):
    x = np.exp(rng.uniform(-9, 9, (3000, 3)))
    core = np.array([_core.carlson(*p) for p in x])
    np.testing.assert_allclose(core[:, 0], elliprf(*x.T), rtol=1e-13)
    np.testing.assert_allclose(core[:, 1], elliprd(*x.T), rtol=1e-13)
    with pytest.raises(ValueError, match="positive"):
        _core.carlson(0.0, 1.0, 1.0)


def test_lobe_moments_and_normal_tensor_match_quadrature(rng):
    u, dw = sphere_directions()
    for c in (1.0, 0.7, 0.0, -0.6, -0.99):
        g = np.arccos(c)
        a, b = np.array([np.cos(g / 2), np.sin(g / 2), 0]), np.array([np.cos(g / 2), -np.sin(g / 2), 0])
        lobe = np.maximum(u @ a, 0) * np.maximum(u @ b, 0)
        M = np.einsum("k,ki,kj->ij", lobe, u, u) * dw
        m = sh.lobe_moments(c)
        np.testing.assert_allclose(M, np.diag(m), atol=2e-5)
        assert m.sum() == pytest.approx(2 / 3 * (np.sin(g) + (np.pi - g) * c), abs=1e-12)
    for _ in range(5):
        lam = np.exp(rng.uniform(-3, 3, 3))
        w = 1 / np.sqrt(u ** 2 @ lam)
        np.testing.assert_allclose(sh.normal_tensor(lam), (u ** 2 * w[:, None]).sum(0) * dw, rtol=2e-4)
        assert sh.normal_tensor(lam).sum() == pytest.approx(4 * np.pi * elliprf(*lam), rel=1e-12)


def test_the_diffuse_closed_form_is_exact_for_a_sphere(rng):
    """A sphere (any size): the mean Lambert over its visible normals, weighted by their apparent
    area, is the Lambert sphere's phase curve 2/(3 pi) (sin g + (pi - g) cos g)."""
    for _ in range(20):
        d, L = unit(rng), unit(rng)
        g = np.arccos(np.clip(d @ L, -1, 1))
        expected = 2 / (3 * np.pi) * (np.sin(g) + (np.pi - g) * np.cos(g))
        assert sh.illumination_sggx(np.exp(rng.uniform(-3, 3)) * np.eye(3), d, L)[0] == pytest.approx(expected,
                                                                                                     abs=1e-12)


def test_analytic_mode_against_quadrature_and_against_the_sampled_mode(rng):
    """Random ellipsoids, Jacobians, views and lights, as the sampled mode's convergence test:
    the closed forms against the paper's integral by dense quadrature, and the two modes
    against each other (the sampled mean at 256 samples, nearly the integral itself)."""
    rows = {}
    for r in (16.0, 32.0, 64.0):
        err_a, err_s, gap, ref_mean = [], [], [], []
        for Q, d, L in random_cases(rng):
            ref = np.array(sh.illumination_quadrature(Q, d, L, r, 300, 600))
            analytic = np.array(sh.illumination_sggx(Q, d, L, r))
            err_a.append(np.abs(analytic - ref))
            err_s.append(np.abs(np.array(sh.illumination(Q, d, L, r, sh.SAMPLES)) - ref))
            gap.append(np.abs(analytic - np.array(sh.illumination(Q, d, L, r, 256))))
            ref_mean.append(ref)
        rows[r] = [np.mean(err_a, 0), np.max(err_a, 0), np.mean(err_s, 0), np.mean(gap, 0), np.mean(ref_mean, 0)]
        print(f"r={r:3.0f}: analytic mean error (diffuse, specular) {rows[r][0].round(4)}, max {rows[r][1].round(4)};"
              f" 16 samples {rows[r][2].round(4)}; analytic - 256 samples {rows[r][3].round(4)};"
              f" mean values {rows[r][4].round(3)}")
    for r, (mean_a, max_a, mean_s, gap, values) in rows.items():
        assert mean_a[0] < 0.005 and max_a[0] < 0.07  # diffuse: under 1 % of the light on average
        assert mean_a[0] < mean_s[0]                  # and closer than the default sampling
        # The highlight: a narrow-lobe form; on average within 30 % of its mean value.
        assert mean_a[1] < 0.3 * values[1] and max_a[1] < 0.08
        assert gap[0] < 0.006 and gap[1] < 0.3 * values[1]


def test_the_highlight_holds_on_cases_it_was_not_fitted_on():
    """shading.ROUGHNESS was fitted on the cases above (the fixture's seed); on forty others the
    highlight keeps within 30 % of its mean value, as there."""
    rng = np.random.default_rng(7)
    for r in (16.0, 64.0):
        cases = list(random_cases(rng))
        ref = np.array([sh.illumination_quadrature(Q, d, L, r, 300, 600)[1] for Q, d, L in cases])
        analytic = np.array([sh.illumination_sggx(Q, d, L, r)[1] for Q, d, L in cases])
        print(f"r={r:3.0f}: held-out highlight mean error {np.abs(analytic - ref).mean():.4f} of mean {ref.mean():.4f}")
        assert np.abs(analytic - ref).mean() < 0.3 * ref.mean()


def test_the_core_closed_forms_are_the_reference(rng):
    for _ in range(200):
        Q, d, L = sh.scene_quadric(random_quadric(rng, 4.0), np.linalg.inv(random_jacobian(rng))), unit(rng), unit(rng)
        for r in (8.0, 64.0):
            np.testing.assert_allclose(_core.illumination_sggx(Q, d, L, r), sh.illumination_sggx(Q, d, L, r),
                                       rtol=1e-10, atol=1e-14)
    with pytest.raises(ValueError, match="positive definite"):
        _core.illumination_sggx(np.diag([1.0, 1.0, 0.0]), np.array([0, 0, 1.0]), np.array([0, 0, 1.0]), 32.0)


def test_bad_quadrics_and_directions_are_refused_by_name():
    z = np.array([0, 0, 1.0])
    for bad in (np.diag([1.0, 1.0, -0.5]), np.diag([1.0, 1.0, 0.0])):
        with pytest.raises(ValueError, match="Q must be positive definite"):
            sh.illumination_sggx(bad, z, z)
    with pytest.raises(ValueError, match="Q must be a symmetric"):
        sh.illumination_sggx(np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]]), z, z)
    with pytest.raises(ValueError, match="lam must be three positive"):
        sh.normal_tensor([-1.0, 1, 1])
    for name, args in (("d", (np.zeros(3), z)), ("L", (z, np.zeros(3)))):
        with pytest.raises(ValueError, match=f"^{name} must be a non-zero vector"):
            sh.illumination_sggx(np.eye(3), *args)
        with pytest.raises(ValueError, match=f": {name} must be a nonzero"):
            _core.illumination_sggx(np.eye(3), *args, 32.0)
    with pytest.raises(ValueError, match="d must be a nonzero"):
        _core.visible_normals(np.eye(3), np.zeros(3), 16)


def test_the_analytic_fibre_highlight_lies_on_the_kajiya_kay_cone():
    Q = np.diag(1 / np.array([1.0, 0.02, 0.02]) ** 2)
    L = np.array([np.cos(np.radians(60)), 0, np.sin(np.radians(60))])
    alphas = np.radians(np.linspace(60, 170, 111))
    for beta in np.radians([60, 90, 120, 150]):
        spec = [sh.illumination_sggx(Q, np.array([np.cos(a), np.sin(a) * np.cos(beta), np.sin(a) * np.sin(beta)]),
                                     L, 64.0)[1] for a in alphas]
        assert np.degrees(alphas[int(np.argmax(spec))]) == pytest.approx(120, abs=3)


@pytest.mark.slow
def test_the_two_modes_render_the_same_fur():
    """A tuft under a light and a point light: the same occlusion (alpha bit for bit), colours
    close; the analytic mode keeps the invariances (thread count, rigid motion)."""
    from scipy.spatial.transform import Rotation

    tex = vtex.author.strands(vtex.author.tuft(count=40, seed=5, spread=0.5), radius=0.03, resolution=32)
    scene = vtex.Scene(camera=vtex.Camera(eye=(0.5, -1.8, 1.2), target=(0.5, 0.5, 0.4)),
                       shells=[vtex.Shell([vtex.deform.Bend(0.8)], tex, kappa=80, specular=0.4)],
                       lights=[vtex.DirectionalLight(), vtex.PointLight(position=(1.5, -1.0, 2.0), intensity=0.5)])
    sampled = vtex.render(scene, 64, 48, shading="ellipsoid", samples=64).rgba
    analytic = vtex.render(scene, 64, 48, shading="sggx", threads=1).rgba
    np.testing.assert_array_equal(analytic[..., 3], sampled[..., 3])
    covered = sampled[..., 3] > 0.05
    assert covered.mean() > 0.1
    diff = np.abs(analytic[..., :3] - sampled[..., :3])[covered].mean() / sampled[..., :3][covered].mean()
    print(f"analytic vs 64 samples: mean difference {diff:.2%} of the mean colour")
    assert diff < 0.03
    np.testing.assert_array_equal(vtex.render(scene, 64, 48, shading="sggx", threads=2).rgba, analytic)
    R = Rotation.random(random_state=4).as_matrix() * 1.7
    moved = vtex.render(scene.transformed(R, np.array([0.3, -2.0, 1.0])), 64, 48, shading="sggx").rgba
    assert np.mean(np.abs(moved - analytic) > 1e-3) < 0.003


def test_sggx_storage_round_trips_and_the_psd_rule_is_eigenvalues(rng):
    """The six-number storage against numpy's symmetric matrices, and is_psd against the
    eigenvalues (an independent oracle); is_sggx also asks for trace 1 and finite numbers."""
    from vtex import sggx

    A = rng.normal(size=(50, 3, 3))
    M = A @ np.swapaxes(A, -1, -2)  # positive semi-definite
    np.testing.assert_array_equal(sggx.sggx_matrix(sggx.sggx_pack(M)), M)
    S = sggx.sggx_pack(M / np.trace(M, axis1=-2, axis2=-1)[:, None, None])
    assert sggx.is_psd(S) and sggx.is_sggx(S)
    bad = np.array([0.5, 0.5, 0.0, 0.6, 0.0, 0.0])  # xy^2 > xx yy: an eigenvalue of -0.1
    assert np.linalg.eigvalsh(sggx.sggx_matrix(bad)).min() < -0.05
    assert not sggx.is_psd(bad) and not sggx.is_psd(np.vstack([S, bad])) and not sggx.is_sggx(bad)
    assert not sggx.is_sggx(2 * S) and not sggx.is_sggx(np.where(S == S[0, 0], np.nan, S))
    n = np.array([[0.0, 0.0, 0.0], [0.6, 0.0, 0.8]])
    np.testing.assert_allclose(sggx.sggx_matrix(sggx.sggx_from_normals(n)),
                               [np.eye(3) / 3, np.outer(n[1], n[1])], atol=1e-7)

"""vtex against an independent renderer: a shell's alpha against Mitsuba 3's transmittance of
the same shell baked into a grid volume (vtex.crosscheck; the derivation is docs/core.md 4b)."""

from __future__ import annotations

import numpy as np
import pytest

import vtex
from vtex.crosscheck import ExtinctionGrid, extinction_grid, mitsuba_alpha

pytest.importorskip("pyvista", reason="Shell.bake needs pyvista (pip install 'vtex[test]')")
mi = pytest.importorskip("mitsuba", reason="the cross-check needs Mitsuba 3 (pip install 'vtex[test]')")

TEXEL_RES = 16


def soft_blob() -> vtex.Texel:
    """A smooth texel: density 0.95 exp(-|p - c|^2 / (2 0.16^2)) (0.003 at the faces' centres).
    from_implicit's density is clip(1/2 - f / h, 0, 1), so f = h (1/2 - g) gives density g."""
    def f(p):
        g = 0.95 * np.exp(-np.sum((p - 0.5) ** 2, axis=1) / (2 * 0.16 ** 2))
        return (0.5 - g) / TEXEL_RES
    return vtex.Texel.from_implicit(vtex.implicit.Implicit(f), TEXEL_RES)


def bowl_shell() -> vtex.Shell:
    """3 x 3 trilinear cells over a gently curved, slightly twisted heightfield, each about a
    0.5 cube (singular values of J within 9 % of each other at the centres)."""
    g = np.linspace(-0.75, 0.75, 4)
    X, Y = np.meshgrid(g, g, indexing="ij")
    surface = vtex.surfaces.heightfield(0.12 * (X ** 2 + Y ** 2) - 0.1 * X * Y, size=1.5)
    return vtex.Shell.from_surface(surface, 0.5, soft_blob(), kappa=6.0)


def test_extinction_factor_is_kappa_scale_over_similarity_scale():
    """A similarity of scale s (rotated, scaled by 0.5): sigma = kappa density_scale rho / s."""
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec([0.3, -0.5, 0.2]).as_matrix()
    cells = [vtex.deform.Affine(0.5 * R, [0, 0, 0]), vtex.deform.Affine(0.5 * R, 0.5 * R @ [1.0, 0, 0])]
    shell = vtex.Shell(cells, vtex.Texel.from_grid([[[0.5]]]), kappa=8.0, density_scale=[1.0, 3.0])
    grid = extinction_grid(shell, resolution=24)
    inside = grid.density > 0
    assert inside.sum() > 500
    # which cell holds a point: its texel coordinate u along the pair's axis, 0..2
    pts = grid.origin + grid.spacing * np.stack(np.meshgrid(*[np.arange(n) for n in grid.sigma.shape[::-1]],
                                                            indexing="ij"), -1).transpose(2, 1, 0, 3)
    u = (pts @ R)[..., 0] / 0.5
    expected = np.where(u < 1, 8.0, 24.0) * 0.5 / 0.5  # kappa ds rho / s
    clear = inside & (np.abs(u - 1) > 1e-6)
    np.testing.assert_allclose(grid.sigma[clear], expected[clear], rtol=1e-6)


def test_view_dependent_extinction_is_inverse_jacobian_of_the_ray():
    """A sheared cell: sigma at x is kappa rho |J^-1 D| with D from the eye to x (J computed
    here by hand), and the isotropic grid uses det(J)^(-1/3)."""
    M = np.array([[1.0, 0.6, 0.0], [0.0, 0.5, 0.0], [0.0, 0.2, 2.0]])
    shell = vtex.Shell([vtex.deform.Affine(M)], vtex.Texel.from_grid([[[1.0]]]), kappa=2.0)
    eye = np.array([0.4, -3.0, 1.5])
    view, iso = extinction_grid(shell, resolution=20, eye=eye), extinction_grid(shell, resolution=20)
    pts = view.origin + view.spacing * np.stack(np.meshgrid(*[np.arange(n) for n in view.sigma.shape[::-1]],
                                                            indexing="ij"), -1).transpose(2, 1, 0, 3)
    D = pts - eye
    D /= np.linalg.norm(D, axis=-1, keepdims=True)
    expected = 2.0 * np.linalg.norm(D @ np.linalg.inv(M).T, axis=-1)
    inside = view.density > 0
    assert inside.sum() > 300
    np.testing.assert_allclose(view.sigma[inside], expected[inside], rtol=1e-5)
    np.testing.assert_allclose(iso.sigma[inside], 2.0 / np.linalg.det(M) ** (1 / 3), rtol=1e-5)


def test_bad_input_is_refused_before_any_work():
    shell = vtex.Shell([vtex.deform.Affine()], vtex.Texel.from_grid([[[1.0]]]))
    with pytest.raises(TypeError, match="shell must be a vtex.Shell"):
        extinction_grid("fur", 16)
    with pytest.raises(ValueError, match="resolution"):
        extinction_grid(shell, 1)
    with pytest.raises(ValueError, match="eye"):
        extinction_grid(shell, 8, eye=(0, 1))
    grid = extinction_grid(shell, 4)
    with pytest.raises(TypeError, match="grid must be a vtex.crosscheck.ExtinctionGrid"):
        mitsuba_alpha(grid.sigma, vtex.Camera(), 8, 8)
    with pytest.raises(TypeError, match="camera must be a vtex.Camera"):
        mitsuba_alpha(grid, (0, -3, 1), 8, 8)
    with pytest.raises(ValueError, match="spp"):
        mitsuba_alpha(grid, vtex.Camera(), 8, 8, spp=0)
    with pytest.raises(ValueError, match="non-negative"):
        mitsuba_alpha(grid._replace(sigma=-grid.sigma - 1), vtex.Camera(), 8, 8)
    assert isinstance(grid, ExtinctionGrid)


@pytest.mark.slow
def test_shell_alpha_matches_mitsuba():
    """The bowl shell's alpha (vtex, 16 stratified spp) against Mitsuba's transmittance of its
    bake (the camera's |J^-1 D| extinction), over the pixels either covers (alpha > 0.01).

    Noise: Mitsuba's volpath with albedo 0 tracks free flights (delta tracking); a sample
    reaches the emitter with probability T, so a pixel's estimate is binomial with standard
    deviation sqrt(T (1 - T) / spp) <= 0.5 / sqrt(6400) = 0.00625: its mean |.| is at most
    0.005, its 99th percentile at most 0.016, against tolerances of 0.01 and 0.05; the mean
    signed difference of N ~ 600 pixels has noise 0.00625 / sqrt(600) = 0.0003. vtex's own
    16 stratified samples of a smooth alpha add far less.

    Fair for either reconstruction of vtex (nearest or trilinear): the texel is smooth and
    the bake's spacing is a quarter of a texel voxel in the scene (0.5 / 16 / 4).
    """
    shell = bowl_shell()
    camera = vtex.Camera(eye=(1.2, -2.6, 1.9), target=(0.0, 0.0, 0.3), fov=26)
    width, height = 48, 36
    lo, hi = shell.bounds()
    voxel = 0.5 / TEXEL_RES  # the texel's voxel in the scene
    grid = extinction_grid(shell, resolution=int(np.ceil(np.max(hi - lo) / (voxel / 4))) + 1, eye=camera.eye)
    assert grid.spacing <= voxel / 2
    ours = vtex.render(vtex.Scene(camera=camera, shells=[shell]), width, height, spp=16, seed=3).aovs["alpha"]
    theirs = mitsuba_alpha(grid, camera, width, height, spp=6400, seed=11)
    covered = np.maximum(ours, theirs) > 0.01
    assert covered.sum() > 400
    alpha = ours[covered]
    assert np.percentile(alpha, 5) < 0.1 and np.percentile(alpha, 95) > 0.6 and alpha.max() < 0.95  # not saturated
    diff = ours.astype(np.float64) - theirs
    err = np.abs(diff[covered])
    print(f"mean |alpha difference| {err.mean():.4f}, p99 {np.percentile(err, 99):.4f}, signed mean "
          f"{diff[covered].mean():+.4f} over {covered.sum()} pixels")
    assert err.mean() < 0.01, f"mean |alpha difference| {err.mean():.4f}"
    assert np.percentile(err, 99) < 0.05, f"99th percentile {np.percentile(err, 99):.4f}"
    assert abs(diff[covered].mean()) < 0.004, f"mean signed difference {diff[covered].mean():.4f}"
    assert np.abs(diff[~covered]).max() < 0.02  # nothing where neither covers

"""Level of detail by ray cones, and supersampling: a distant furry plane at 1 spp with LOD
against 64 spp without, the work saved, and the invariances of stratified, seeded samples."""

from __future__ import annotations

import numpy as np
import pytest

import vtex


@pytest.fixture(scope="module")
def far_fur():
    fur = vtex.author.strands(vtex.author.tuft(count=120, seed=1, spread=0.45), radius=0.01, resolution=64)
    shell = vtex.Shell.from_surface(vtex.surfaces.plane(size=40, cells=80), 0.3, fur, kappa=80)
    return vtex.Scene(camera=vtex.Camera(eye=(0, -30, 8), target=(0, 0, 0), fov=25), shells=[shell],
                      lights=[vtex.DirectionalLight()])


@pytest.mark.slow
@pytest.mark.parametrize("interpolation", ["nearest", "trilinear"])
def test_lod_at_one_sample_approaches_the_supersampled_reference(far_fur, interpolation):
    """The reference is 64 stratified samples per pixel at the finest level. One sample per
    pixel at the finest level aliases (strands much thinner than a pixel); with LOD each ray
    reads the filtered level of its footprint: less error for fewer crossings.

    The coarse levels keep the mean transmittance of their children read as boxes (nearest).
    Read trilinearly, the finest level spreads each strand over the voxels around it, and the
    same optical depth spread wider lets less light through (exp is convex): the trilinear
    reference is 5 % more opaque than the nearest one on this fur (alpha 0.666 against 0.637)
    and 6 % brighter, so LOD's picture, near the nearest reference (within 12 % of its mean,
    alpha within 3 %), sits 15 % below the trilinear one's mean and 6 % below its alpha."""
    kw = dict(shading="ellipsoid", interpolation=interpolation)
    mean_tol, alpha_tol = (0.12, 0.03) if interpolation == "nearest" else (0.2, 0.08)
    ref = vtex.render(far_fur, 128, 96, spp=64, **kw)
    plain = vtex.render(far_fur, 128, 96, **kw)
    lod = vtex.render(far_fur, 128, 96, lod=1.0, **kw)
    err = lambda img: float(np.abs(img.rgba[..., :3] - ref.rgba[..., :3]).mean())
    mean = float(ref.rgba[..., :3].mean())
    print(f"mean |error| per pixel: 1 spp {err(plain):.4f}, 1 spp + LOD {err(lod):.4f} (image mean {mean:.3f}); "
          f"crossings {plain.aovs['crossings'].sum():.3g} -> {lod.aovs['crossings'].sum():.3g}")
    assert err(lod) < 0.6 * err(plain)
    assert err(lod) < 0.25 * mean
    assert abs(float(lod.rgba[..., :3].mean()) - mean) < mean_tol * mean  # filtered levels shift the mean a little
    # coarse nodes keep their children's transmittance, so the coverage is the (nearest) reference's
    mean_alpha = float(ref.aovs["alpha"].mean())
    assert abs(float(lod.aovs["alpha"].mean()) - mean_alpha) < alpha_tol * mean_alpha
    assert lod.aovs["crossings"].sum() < 0.7 * plain.aovs["crossings"].sum()


def test_coarse_nodes_keep_their_childrens_transmittance():
    """Two dense children of eight, side by side: of the twelve columns of two children, one
    holds both, four hold one and seven none, so the root's density is
    -ln((7 + e^-k rho + 4 e^-k rho / 2) / 12) / k, not the mean rho / 4. A full node keeps rho."""
    from vtex._octree import transmittance_density

    rho, kappa = 0.8, 5.0
    grid = np.zeros((2, 2, 2))
    grid[0, 0, 0] = grid[1, 0, 0] = rho
    tex = vtex.Texel.from_grid(grid)
    eff = transmittance_density(tex.child, tex.level_of, tex.density, kappa)
    expected = -np.log((7 + np.exp(-kappa * rho) + 4 * np.exp(-kappa * rho / 2)) / 12) / kappa
    assert tex.density[0] == pytest.approx(rho / 4)
    assert eff[0] == pytest.approx(expected, rel=1e-6) and eff[0] < tex.density[0]
    np.testing.assert_array_equal(eff[1:], tex.density[1:])  # the leaves
    full = vtex.Texel.from_grid(np.full((4, 4, 4), rho))
    np.testing.assert_allclose(transmittance_density(full.child, full.level_of, full.density, kappa), full.density)


def test_transmittance_densities_of_opaque_nodes_do_not_underflow():
    """Seven dense children of eight at kappa 3000: every column's transmittance underflows a
    double, yet the three columns through the empty child see half the depth, so the root keeps
    (k rho / 2 - ln(1/4 + 3/4 e^-(k rho / 2))) / k, about rho / 2, not the cap of a clamped T."""
    from vtex._octree import transmittance_density

    rho, kappa = 1.0, 3000.0
    grid = np.full((2, 2, 2), rho)
    grid[0, 0, 0] = 0
    tex = vtex.Texel.from_grid(grid)
    eff = transmittance_density(tex.child, tex.level_of, tex.density, kappa)
    half = kappa * rho / 2
    assert eff[0] == pytest.approx((half - np.log(0.25 + 0.75 * np.exp(-half))) / kappa, rel=1e-6)


def test_lod_zero_is_the_finest_walk(far_fur):
    np.testing.assert_array_equal(vtex.render(far_fur, 48, 32).rgba, vtex.render(far_fur, 48, 32, lod=0.0).rgba)


def test_supersampling_is_stratified_seeded_and_thread_independent(far_fur):
    one = vtex.render(far_fur, 40, 30, spp=4, seed=7, threads=1).rgba
    np.testing.assert_array_equal(vtex.render(far_fur, 40, 30, spp=4, seed=7, threads=2).rgba, one)
    assert np.abs(vtex.render(far_fur, 40, 30, spp=4, seed=8).rgba - one).max() > 0
    # a uniform colour stays exact under averaging
    flat = vtex.Scene(camera=vtex.Camera(eye=(0, 0, 5), target=(0, 0, 0), up=(0, 1, 0)),
                      meshes=[vtex.Mesh.plane(size=100, colors=[(0.5, 0.5, 0.5)])], lights=[vtex.DirectionalLight()])
    np.testing.assert_allclose(vtex.render(flat, 16, 16, spp=9).rgba, vtex.render(flat, 16, 16).rgba, atol=1e-6)


@pytest.mark.parametrize("kw, words", [({"spp": 3}, "square"), ({"spp": 0}, "spp"), ({"lod": -1.0}, "lod"),
                                        ({"seed": -2}, "seed")])
def test_bad_lod_and_spp_arguments_are_refused(kw, words):
    with pytest.raises(ValueError, match=words):
        vtex.render(vtex.Scene(), 8, 8, **kw)

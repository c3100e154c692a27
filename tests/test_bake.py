"""Shell.bake, the deformed shell resampled on a scene grid: point lookups against the forward
map and the texel's own voxels, the baked mass against a quadrature of density times det J,
and prisms against the box cells they equal."""

from __future__ import annotations

import numpy as np
import pytest

import vtex
from helpers import trilinear_density
from vtex import _core, surfaces
from vtex._pack import pack

pv = pytest.importorskip("pyvista")


@pytest.fixture(scope="module")
def ball():
    return vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.4), 16)


def leaf_density(texel, U):
    """The finest-level density at texel points U (periodic in u, v), by indexing the dense level."""
    d = texel.level(texel.levels)["density"]
    r = d.shape[0]
    i = np.clip(np.floor(np.column_stack([U[:, 0] % 1, U[:, 1] % 1, U[:, 2]]) * r).astype(int), 0, r - 1)
    return d[i[:, 0], i[:, 1], i[:, 2]]


@pytest.mark.parametrize("interpolation", ["nearest", "trilinear"])
@pytest.mark.parametrize("kind", ["trilinear", "tricubic", "prism"])
def test_points_map_back_to_their_texel_voxel(kind, interpolation, ball, rng):
    """Scene points taken back to the texel: the cell and U they came from, and the density
    there: the voxel's (nearest) or trilinear between the voxel centres, wrapped in u, v
    (helpers.trilinear_density, scipy)."""
    if kind == "prism":
        import trimesh
        shell = vtex.Shell.from_surface(trimesh.creation.icosphere(2, 1.0), 0.2, ball, tiling=3)
    else:
        shell = vtex.Shell.from_surface(surfaces.torus(1.0, 0.35, cells=(12, 6)), 0.2, ball, kind=kind,
                                        rotations=False)
    cells = rng.integers(len(shell.deformations), size=300)
    U, X = [], []
    for c in cells:
        T = shell.deformations[c]
        u = T.texel_coordinates(rng.dirichlet(np.ones(3), 1), rng.uniform(0.02, 0.98)) if kind == "prism" else \
            rng.uniform(0.02, 0.98, (1, 3))
        U.append(u[0])
        X.append(T.forward(u)[0])
    U, X = np.array(U), np.array(X)
    n = len(X)
    density, albedo, cell, Uo = np.empty(n, np.float32), np.empty((n, 3), np.float32), np.empty(n, np.int32), \
        np.empty((n, 3))
    scene = pack(vtex.Scene(shells=[shell]), interpolation=interpolation)
    _core.sample_points(scene, X, 2, 0.0, density, albedo, cell, Uo)
    np.testing.assert_array_equal(cell, cells)  # cells do not overlap: the one it came from
    np.testing.assert_allclose(Uo, U, atol=1e-8)
    if interpolation == "nearest":
        np.testing.assert_allclose(density, leaf_density(ball, U), atol=1e-6)
    else:
        expected = trilinear_density(ball.level(ball.levels)["density"], U)
        np.testing.assert_allclose(density, expected, atol=1e-5)
        assert np.ptp(density) > 0.5 and np.mean((expected > 0) & (expected < 1)) > 0.05  # both inside and between


def test_the_baked_mass_is_the_integral_of_density_times_det_j(ball, rng):
    """sum(density) h^3 over the grid against sum over cells of E[rho(U) det J(U)] (midpoint
    quadrature over each texel voxel, det J from the forward Jacobians)."""
    shell = vtex.Shell.from_surface(surfaces.torus(1.0, 0.35, cells=(16, 8)), 0.25, ball, rotations=False)
    grid = shell.bake(resolution=160)
    h = grid.spacing[0]
    baked = float(grid["density"].sum()) * h ** 3
    r = 16
    g = (np.arange(r) + 0.5) / r
    U = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    rho = leaf_density(ball, U)
    exact = sum(float(np.sum(rho * np.linalg.det(T.jacobian(U)))) / r ** 3 for T in shell.deformations)
    assert baked == pytest.approx(exact, rel=0.01)
    assert set(np.unique(grid["cell"])) >= set(range(len(shell.deformations)))


def test_prisms_bake_like_the_box_cells_they_equal(ball):
    from test_prism import square

    cells, nb = square(2.0, 0.4)
    boxes = [vtex.deform.Trilinear.box([i, j, 0], [1, 1, 0.4]) for i in (0, 1) for j in (0, 1)]
    a = vtex.Shell(cells, ball, neighbors=nb).bake(resolution=41)
    b = vtex.Shell(boxes, ball).bake(resolution=41)
    assert a.dimensions == b.dimensions
    np.testing.assert_allclose(a["density"], b["density"], atol=1e-6)


def test_bake_writes_a_vti_file_and_refuses_bad_arguments(ball, tmp_path):
    shell = vtex.Shell([vtex.deform.Trilinear.box([0, 0, 0], [1, 1, 0.5])], ball)
    out = tmp_path / "shell.vti"
    grid = shell.bake(resolution=17, path=out)
    again = pv.read(out)
    np.testing.assert_array_equal(again["density"], grid["density"])
    assert [p.name for p in tmp_path.iterdir()] == ["shell.vti"]  # no temporary left
    with pytest.raises(ValueError, match=".vti"):
        shell.bake(resolution=8, path=tmp_path / "shell.png")
    with pytest.raises(ValueError, match="resolution"):
        shell.bake(resolution=1)
    with pytest.raises(ValueError, match="does not exist"):
        shell.bake(resolution=8, path=tmp_path / "nowhere" / "x.vti")


def test_a_bake_that_will_not_fit_is_refused_before_the_work(ball, monkeypatch):
    from vtex import _limits
    monkeypatch.setattr(_limits, "memory_available", lambda: 2 ** 30)
    cube = vtex.Shell([vtex.deform.Trilinear.box([0, 0, 0], [1, 1, 1])], ball)
    with pytest.raises(ValueError, match=r"baking a \(512, 512, 512\) grid needs about 28\.5 GiB .*lower resolution"):
        cube.bake(512)


@pytest.mark.parametrize("filter", ["box", "transmittance"])
def test_a_coarse_bake_reads_the_octree_level_of_its_spacing(filter, rng):
    """With a spacing of 2^-2.5 texel units on a cell of scale 1, sample_points reads levels 2
    and 3 half and half: trilinear between the voxel centres of each (helpers.trilinear_density,
    scipy), of the nodes' mean density (box) or of the densities that keep their children's
    transmittance (_octree.transmittance_density, kappa 40), blended by density."""
    from vtex._octree import transmittance_density

    d = (rng.random((16, 16, 16)) < 0.15).astype(float)  # sparse voxels: mean and light differ
    tex = vtex.Texel.from_grid(d)
    shell = vtex.Shell([vtex.deform.Trilinear.box([0, 0, 0], [1, 1, 1])], tex, kappa=40)
    X = rng.uniform(0.2, 0.8, (200, 3))  # a coarse voxel (1/4) from the faces
    settings = {"lod": 1.0} if filter == "transmittance" else {}
    scene = pack(vtex.Scene(shells=[shell]), **settings)
    n = len(X)
    density, albedo, cell, U = np.empty(n, np.float32), np.empty((n, 3), np.float32), np.empty(n, np.int32), \
        np.empty((n, 3))
    _core.sample_points(scene, X, 2, 2 ** -2.5, density, albedo, cell, U)
    if filter == "transmittance":
        rho = transmittance_density(tex.child, tex.level_of, tex.density, 40.0)
        tex = vtex.Texel(tex.child, rho, tex.normal, tex.albedo, tex.level_of, tex.resolution, sggx=tex.sggx)
    r2, r3 = (trilinear_density(tex.level(k)["density"], X) for k in (2, 3))
    np.testing.assert_allclose(density, 0.5 * (r2 + r3), atol=1e-5)
    assert np.all(r2 > 0) and np.ptp(r3) > 0.05  # a coarse read everywhere, not the voxels
    if filter == "transmittance":
        box2 = trilinear_density(vtex.Texel.from_grid(d).level(2)["density"], X)
        assert np.all(r2 <= box2 + 1e-6) and np.mean(r2 < box2 - 1e-3) > 0.9  # Jensen: less opaque than the mean


def test_bake_refuses_bad_holds_filter_and_eye(ball):
    box = vtex.Shell([vtex.deform.Trilinear.box([0, 0, 0], [1, 1, 1])], ball)
    with pytest.raises(ValueError, match="holds must be one of"):
        box.bake(resolution=4, holds="sigma")
    with pytest.raises(ValueError, match="filter must be one of"):
        box.bake(resolution=4, filter="gauss")
    with pytest.raises(ValueError, match="give its position, eye="):
        box.bake(resolution=4, holds="extinction")
    with pytest.raises(ValueError, match="eye is for holds='extinction' only"):
        box.bake(resolution=4, eye=(0, 0, 5))
    with pytest.raises(ValueError, match=r"path must end in .vti, .vtk, .vol or .vdb"):
        box.bake(resolution=4, path="grid.npy")


def test_baked_sggx_is_the_texel_s_carried_by_j(ball):
    """A cell stretched 3x along x: a normal n becomes J^-T n, so S -> J^-T S J^-1 (trace 1)."""
    from vtex.sggx import sggx_matrix

    shell = vtex.Shell([vtex.deform.Affine(np.diag([3.0, 1.0, 1.0]), [0, 0, 0])], ball)
    grid = shell.bake(resolution=24, sggx=True)
    S = np.asarray(grid["sggx"], np.float64)
    filled = np.asarray(grid["density"]) > 0.5
    Ji = np.diag([1 / 3, 1.0, 1.0])
    U = np.asarray(grid.points)[filled] / [3, 1, 1]
    i = np.clip(np.floor(U * 16).astype(int), 0, 15)
    M = sggx_matrix(ball.level(4)["sggx"][i[:, 0], i[:, 1], i[:, 2]]).astype(np.float64)
    M = Ji @ M @ Ji
    M /= np.trace(M, axis1=1, axis2=2)[:, None, None]
    np.testing.assert_allclose(sggx_matrix(S[filled]), M, atol=1e-5)

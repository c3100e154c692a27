"""The octree walk along one ray (`vtex._core.trace_ray`): every slice crossing is exact, and
the walk visits every voxel the ray passes through, entering and leaving each cell.

Oracles: dyadic slice positions, an independent Newton inverse of the crossing point
(`Deformation.inverse` at tol 1e-13, itself tested against closed forms in test_deform), Barr's
closed-form inverse sampled densely along the ray, and a 3D-DDA count of the voxel faces a
straight ray crosses, written here in numpy.
"""

from __future__ import annotations

import numpy as np
import pytest

import vtex
from helpers import SPHERE_CENTER, SPHERE_RADIUS, path_optical_depth
from vtex import _core, deform
from vtex._pack import pack


def core_scene(T, texel, kappa, mode="curved"):
    return pack(vtex.Scene(shells=[vtex.Shell.from_cells(T, texel, kappa=kappa)]), mode=mode)


def trace(core, O, D):
    r = _core.trace_ray(core, np.asarray(O, dtype=np.float64), np.asarray(D, dtype=np.float64))
    return (np.asarray(r["t"]), np.asarray(r["U"]).reshape(-1, 3), np.asarray(r["axis"]), np.asarray(r["cell"]),
            r["transmittance"])


def rays_through_cell(T, rng, n):
    """Rays from 3 units away through random points of the cell's interior, unit directions."""
    P = T.forward(rng.uniform(0.1, 0.9, (n, 3)))
    D = rng.normal(size=(n, 3))
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    return P - 3 * D, D


@pytest.fixture(scope="module")
def full_grid16():
    """A 16^3 texel with a random positive density everywhere: a complete octree (no leaf
    above the finest level), so every voxel face is a crossing."""
    d = np.random.default_rng(7).uniform(0.2, 1.0, (16, 16, 16))
    t = vtex.Texel.from_grid(d, tolerance=0.0)
    assert np.all(t.level_of[t.child < 0] == 4)
    return t


# == 13. exactness of every crossing ============================================================
def test_twisted_crossings_are_exact(sphere64, rng):
    T = deform.Twist(1.5, center=(0.5, 0.5))
    core = core_scene(T, sphere64, kappa=1.0)  # thin: rays cross the whole cell
    O, D = rays_through_cell(T, rng, 150)
    n_cross = 0
    for o, d in zip(O, D):
        t, U, axis, cell, _ = trace(core, o, d)
        if len(t) == 0:
            continue
        n_cross += len(t)
        assert np.all(cell == 0) and np.all((axis >= 0) & (axis <= 2))
        # the crossing lies on a slice of the octree: a multiple of 1/2^level (1/64 divides all)
        on_slice = U[np.arange(len(t)), axis] * 64
        np.testing.assert_allclose(on_slice, np.round(on_slice), atol=1e-9, rtol=0)
        assert np.all(U >= -1e-9) and np.all(U <= 1 + 1e-9)
        # the crossing is the texel point of the scene point O + t D (independent inverse)
        inv = T.inverse(o + t[:, None] * d, tol=1e-13)
        assert inv.converged.all()
        np.testing.assert_allclose(U, inv.U, atol=1e-6, rtol=0)
        assert np.all(np.diff(t) > 0), "t must increase strictly along a cell visit"
    assert n_cross > 2000


def test_straight_walk_is_a_3d_dda(full_grid16, rng):
    """Identity cell, straight and curved mode: the crossings are exactly the voxel faces the
    segment crosses (closed-form DDA), in order, then the exit point."""
    n = 16
    for mode, T in (("straight", deform.Affine()), ("curved", deform.Trilinear.box([0, 0, 0], [1, 1, 1]))):
        core = core_scene(T, full_grid16, kappa=1e-3, mode=mode)
        O, D = rays_through_cell(deform.Affine(), rng, 60)
        for o, d in zip(O, D):
            # slab test in numpy
            ta, tb = (0 - o) / d, (1 - o) / d
            t_in, t_out = np.max(np.minimum(ta, tb)), np.min(np.maximum(ta, tb))
            planes = []
            for a in range(3):
                k = np.arange(1, n)
                tk = (k / n - o[a]) / d[a]
                planes.append(tk[(tk > t_in) & (tk < t_out)])
            expected = np.sort(np.concatenate(planes + [[t_out]]))
            t, U, axis, _, _ = trace(core, o, d)
            assert len(t) == len(expected), mode
            np.testing.assert_allclose(t, expected, atol=1e-9, rtol=0)
            np.testing.assert_allclose(U, o + t[:, None] * d, atol=1e-9)


def test_curved_walk_visits_every_voxel_of_the_curved_path(full_grid16, rng):
    """Twisted full grid: the number of crossings equals the number of voxel faces the curved
    texel-space path U(t) = T^-1(O + t D) passes, counted on a dense sampling of Barr's
    closed-form inverse (steps of 1/1000 voxel): no missed voxel, no extra one."""
    T = deform.Twist(1.0, center=(0.5, 0.5))
    core = core_scene(T, full_grid16, kappa=1e-3)
    O, D = rays_through_cell(T, rng, 40)
    for o, d in zip(O, D):
        t, U, *_ = trace(core, o, d)
        assert len(t) > 0
        ts = np.arange(t[0] - 2.0, t[-1] + 2.0, 1 / 16 / 1000)
        Us = T.exact_inverse(o + ts[:, None] * d)
        inside = np.all((Us >= 0) & (Us <= 1), axis=1)
        idx = np.floor(np.clip(Us[inside], 0, 1 - 1e-12) * 16)
        faces = int(np.abs(np.diff(idx, axis=0)).sum())
        assert len(t) == faces + 1  # every face crossed inside, plus the exit


# == optical depth is measured in texel space ====================================================
@pytest.mark.parametrize("mode", ["straight", "curved"])
def test_beer_lambert_in_texel_units(mode, rng):
    """A homogeneous texel (density 0.5) in an affine cell scaled by 3 and rotated: the
    transmittance is exp(-kappa rho L) with L the length of the chord in *texel* units (so the
    picture does not change when the scene is scaled), L from a slab test in numpy."""
    from scipy.spatial.transform import Rotation

    texel = vtex.Texel.from_grid(np.full((8, 8, 8), 0.5))
    A = 3.0 * Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix()
    b = np.array([1.0, -2.0, 0.5])
    T = deform.Affine(A, b)
    core = core_scene(T, texel, kappa=0.8, mode=mode)
    for _ in range(20):
        P = T.forward(rng.uniform(0.2, 0.8, 3))[0]
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        o, u = np.linalg.solve(A, P - 10 * d - b), np.linalg.solve(A, d)  # the ray in texel coordinates
        ta, tb = (0 - o) / u, (1 - o) / u
        L = (np.min(np.maximum(ta, tb)) - np.max(np.minimum(ta, tb))) * np.linalg.norm(u)
        assert trace(core, P - 10 * d, d)[-1] == pytest.approx(np.exp(-0.8 * 0.5 * L), rel=1e-9)


@pytest.mark.parametrize("interpolation", ["nearest", "trilinear"])
def test_optical_depth_follows_the_curved_texel_path(interpolation, rng):
    """Twisted cell, density varying per voxel: -log(transmittance) = kappa * integral of
    rho(U(t)) |dU/dt| dt along the curved texel-space path U(t) = T^-1(O + t D), computed
    from Barr's closed-form inverse sampled every 1/2000 voxel, rho per voxel or trilinear
    between the voxel centres (helpers.trilinear_density, scipy). The walker integrates along
    chords between crossings (trilinear: exactly, by Simpson on each piece between the centres'
    planes; the chords follow the path's cubic through the crossings); inside a 1/16 voxel the
    chord and the arc differ by a relative (curvature x length)^2 / 24 < 1e-4, so we allow 1e-3."""
    d = np.random.default_rng(11).uniform(0.2, 1.0, (16, 16, 16))
    texel = vtex.Texel.from_grid(d, tolerance=0.0)
    T = deform.Twist(1.2, center=(0.5, 0.5))
    kappa = 0.3
    core = pack(vtex.Scene(shells=[vtex.Shell.from_cells(T, texel, kappa=kappa)]), interpolation=interpolation)
    O, D = rays_through_cell(T, rng, 20)
    for o, dd in zip(O, D):
        t, *_, transmittance = trace(core, o, dd)
        ts = np.arange(t[0] - 2.0, t[-1] + 2.0, 1 / 16 / 2000)
        tau = path_optical_depth(T, d, o, dd, kappa, ts, interpolation)
        assert -np.log(transmittance) == pytest.approx(tau, rel=1e-3)


# == walking failures found by these oracles (regressions, and one open bug) ======================
def twisted_sphere_core(sphere64, rate=1.0, kappa=2000.0):
    return core_scene(deform.Twist(rate, center=(0.5, 0.5)), sphere64, kappa=kappa)


def test_curved_walks_leave_through_the_cell_boundary(sphere64, rng):
    """Every walk that enters a curved cell leaves it through the boundary. Regression: at
    392e392 CurvedStepper::next gave up when reach_slice found no root on the predicted exit
    face (the texel-space path turns before reaching it) and the walk ended inside the cell."""
    T = deform.Twist(1.0, center=(0.5, 0.5))
    core = twisted_sphere_core(sphere64, kappa=1.0)
    O, D = rays_through_cell(T, rng, 400)
    stuck = []
    for o, d in zip(O, D):
        t, U, *_ = trace(core, o, d)
        if len(t) and not np.any((np.abs(U[-1]) < 1e-9) | (np.abs(U[-1] - 1) < 1e-9)):
            stuck.append(U[-1])
    assert not stuck, f"{len(stuck)} of 400 walks stopped inside the cell, e.g. at U = {stuck[0]}"


def test_specific_ray_through_the_twisted_sphere_is_opaque(sphere64):
    """Regression (392e392): this ray's first node is a large empty leaf whose predicted exit
    face u = 0.75 the curved path never reaches (u turns back at 0.7666): the walk stopped
    with no crossing and the ray came out unattenuated."""
    T = deform.Twist(1.0, center=(0.5, 0.5))
    O = np.array([0.8282169385347032, -0.8732059480673822, -1.839942482079933])
    D = np.array([-0.01166214315198323, 0.5218963988409099, 0.8529291549091241])
    # oracle: the closed-form inverse along the ray enters the sphere (its image is itself)
    ts = np.linspace(0, 6, 60001)
    Us = T.exact_inverse(O + ts[:, None] * D)
    assert np.min(np.linalg.norm(Us - SPHERE_CENTER, axis=1)) < SPHERE_RADIUS - 0.04  # 2.5 voxels deep
    *_, transmittance = trace(twisted_sphere_core(sphere64), O, D)
    assert transmittance < 1e-3


@pytest.mark.slow
def test_a_solid_twisted_cell_has_no_holes():
    """Every pixel whose ray truly enters a solid Twist(1.5) cell is opaque (bench `twist`'s
    coverage check). Regression: two rays at 128x128 went in and out through the same curved
    face v = 0, inside the sliver between the helicoid and its bilinear pieces: they hit no
    piece, and the cell was skipped. Oracle: Barr's closed-form inverse sampled every 1e-3
    along each pixel ray, a ray entering when 3 samples or more lie in the cell."""
    T = deform.Twist(1.5)
    camera = vtex.Camera(eye=(0.5, -2.4, 0.3), target=(0.5, 0.5, 0.3), fov=32.0)
    solid = vtex.Texel.from_grid(np.ones((2, 2, 2)))
    scene = vtex.Scene(camera=camera, shells=[vtex.Shell.from_cells(T, solid, kappa=600.0)],
                       lights=[vtex.DirectionalLight()])
    size = 128
    alpha = vtex.render(scene, size, size, threads=2).aovs["alpha"].reshape(-1)
    ys, xs = np.mgrid[0:size, 0:size].reshape(2, -1)
    D = camera.ray(np.stack([xs, ys], -1), (size, size))[1]
    eye = np.asarray(camera.eye)
    dist = float(np.linalg.norm(eye - 0.5))
    ts = np.arange(dist - 0.87, dist + 0.87, 1e-3)  # the cell lies within sqrt(3)/2 of its centre
    inside = np.zeros(len(D), np.int64)
    for lo in range(0, len(D), 1024):
        d = D[lo:lo + 1024]
        U = T.exact_inverse((eye + ts[None, :, None] * d[:, None]).reshape(-1, 3)).reshape(len(d), len(ts), 3)
        inside[lo:lo + 1024] = np.all((U >= 0) & (U <= 1), axis=2).sum(1)
    entered = inside >= 3
    assert entered.sum() > 9000
    holes = np.flatnonzero(entered & (alpha < 0.5))
    assert len(holes) == 0, f"holes at (row, col) {[divmod(int(i), size) for i in holes[:10]]}"
    assert not np.any((alpha > 0.5) & (inside == 0))  # and nothing where the ray misses the cell


def test_rays_entering_near_an_edge_are_not_lost(sphere64):
    """Regression (392e392): refine_entry rejected an entry point that Newton moved just past
    the edge of the tessellated face it started from, instead of going on across the edge;
    rays entering within the tessellation's chord error of an edge skipped the cell."""
    T = deform.Twist(1.0, center=(0.5, 0.5))
    core = twisted_sphere_core(sphere64)
    lost = []
    for w in np.linspace(0.03, 0.97, 48) + 0.0013:  # heights off the rows of the face tessellation
        for delta in (1e-5, 1e-4):
            for Ue in ([delta, 1, w], [1, 1 - delta, w], [1 - delta, 0, w], [0, delta, w]):
                Xe = T.forward([Ue])[0]                   # on the cell boundary, next to a vertical edge
                D = (SPHERE_CENTER - Xe) / np.linalg.norm(SPHERE_CENTER - Xe)  # aimed at the centre
                *_, transmittance = trace(core, Xe - D, D)
                if transmittance > 1e-3:
                    lost.append((Ue, transmittance))
    assert not lost, f"{len(lost)} of 384 rays aimed at the sphere's centre were not stopped, e.g. {lost[0]}"


def test_rays_through_tessellation_edges_are_not_lost(sphere32):
    """Regression: a ray through an edge shared by two triangles of a tessellated face could
    slip between them (Moller-Trumbore round-off); the barycentric tests now have slack."""
    T = deform.Twist(0.0)  # the identity, but a Barr kind: faces tessellated 32 x 32
    core = core_scene(T, sphere32, kappa=2000.0)
    lost = 0
    for j in range(1, 32):
        for v in np.linspace(0.1, 0.9, 9):
            Xe = T.forward([[1.0, v, j / 32]])[0]  # on a row of the tessellation of face u = 1
            D = (SPHERE_CENTER - Xe) / np.linalg.norm(SPHERE_CENTER - Xe)
            lost += trace(core, Xe - D, D)[-1] > 1e-3
    assert lost == 0, f"{lost} of 279 rays aimed at the sphere's centre were not stopped"


def test_ray_starting_inside_a_cell(sphere32):
    """Regression (392e392): curved mode ignored a cell containing the ray's origin (shadow
    rays from a floor under a texel, a camera inside a shell); straight mode handled it."""
    O = np.array([0.47, 0.53, 0.02])  # below the sphere, inside the cell, off the octree's split planes
    D = np.array([0.05, -0.03, 1.0]) / np.linalg.norm([0.05, -0.03, 1.0])
    straight = trace(core_scene(deform.Affine(), sphere32, 2000.0, "straight"), O, D)[-1]
    curved = trace(core_scene(deform.Trilinear.box([0, 0, 0], [1, 1, 1]), sphere32, 2000.0), O, D)[-1]
    assert straight < 1e-3  # the oracle path sees the sphere
    assert curved == pytest.approx(straight, abs=1e-6)


# == walks through kinked and strongly curved cells end on the cell boundary ========================
WALK_CELLS = {
    "bend-narrow-range": deform.Bend(1.8, u0=0.5, w0=0.1, wmin=0.2, wmax=0.8),  # J jumps at w = 0.2, 0.8
    "bend": deform.Bend(1.5),
    "twist-3": deform.Twist(3.0),
}


@pytest.fixture(scope="module")
def random_density_texel():
    dens = np.random.default_rng(7).uniform(0.2, 1.0, (16, 16, 16))
    return dens, vtex.Texel.from_grid(dens, tolerance=0.0)


@pytest.mark.parametrize("interpolation", ["nearest", "trilinear"])
@pytest.mark.parametrize("name", sorted(WALK_CELLS))
def test_semi_transparent_walks_reach_the_cell_boundary(name, interpolation, random_density_texel, rng):
    """Regression: the walker used to give up inside the cell (a kink of the bend's Jacobian,
    a path tangent to a slice), silently dropping the rest of the cell's optical depth. Every
    walk of a transparent ray must end on the boundary of the unit cube, and its optical depth
    must match the closed-form path's."""
    dens, tex = random_density_texel
    T = WALK_CELLS[name]
    kappa = 0.3
    core = pack(vtex.Scene(shells=[vtex.Shell.from_cells(T, tex, kappa=kappa)]), interpolation=interpolation)
    centre = T.forward([[0.5, 0.5, 0.5]])[0]
    stuck, rays = [], []
    for _ in range(300):
        target = centre + rng.uniform(-0.6, 0.6, 3)
        O = target + 3.0 * rng.normal(size=3) / 1.0
        D = (target - O) / np.linalg.norm(target - O)
        r = _core.trace_ray(core, O, D)
        if not r["t"]:
            continue
        U = np.reshape(r["U"], (-1, 3))
        last = U[-1]
        if not np.any((np.abs(last) < 1e-9) | (np.abs(last - 1) < 1e-9)):
            stuck.append((O, D, last))
        rays.append((O, D, r["transmittance"]))
    assert len(rays) > 100
    assert not stuck, f"{len(stuck)} of {len(rays)} walks ended inside the cell, e.g. {stuck[0]}"
    for O, D, transmittance in rays[:8]:
        tau = path_optical_depth(T, dens, O, D, kappa, np.arange(0, 12.0, 1e-5), interpolation)
        assert -np.log(transmittance) == pytest.approx(tau, rel=2e-3, abs=1e-4)

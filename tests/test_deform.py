"""Deformations: inverse round trips, Jacobians, Barr's closed forms, folds, argument checks.

Oracles: the round trip itself (T^-1(T(U)) = U), central finite differences, Barr's (1984)
formulas written out here in numpy, Bernstein degree elevation, and det J in closed form.
"""

from __future__ import annotations

import numpy as np
import pytest

import vtex
from helpers import KINDS, make_deformation, random_trilinear, unit_corners
from vtex import deform

N_POINTS = 400


def random_points(rng, n=N_POINTS, low=0.0, high=1.0):
    return rng.uniform(low, high, (n, 3))


def central_difference(T, U, h=1e-6):
    """(N, 3, 3) with column c the central difference of T.forward along U_c."""
    cols = [(T.forward(U + h * e) - T.forward(U - h * e)) / (2 * h) for e in np.eye(3)]
    return np.stack(cols, axis=-1)


# -- Barr's deformations written out (Barr 1984, "Global and local deformations of solid
# primitives"), in the cell's own frame, then the placement X = A f(U) + b ------------------
def barr_twist(U, rate, cu, cv):
    th = rate * U[:, 2]
    x, y = U[:, 0] - cu, U[:, 1] - cv
    return np.column_stack([cu + x * np.cos(th) - y * np.sin(th), cv + x * np.sin(th) + y * np.cos(th), U[:, 2]])


def barr_taper(U, rate, cu, cv):
    r = 1 + rate * U[:, 2]
    return np.column_stack([cu + r * (U[:, 0] - cu), cv + r * (U[:, 1] - cv), U[:, 2]])


def barr_bend(U, k, u0, w0, wmin, wmax):
    """Barr's bend along y about the line z = 1/k, with Barr's (x, y, z) = (v, w, u - u0):
    theta = k (clamp(y) - y0); in range Y = -S (z - 1/k) + y0, Z = C (z - 1/k) + 1/k; outside,
    the end slice continues rigidly: Y += C (y - clamp(y)), Z += S (y - clamp(y))."""
    y, z = U[:, 2], U[:, 0] - u0
    yh = np.clip(y, wmin, wmax)
    th = k * (yh - w0)
    C, S = np.cos(th), np.sin(th)
    Y = -S * (z - 1 / k) + w0 + C * (y - yh)
    Z = C * (z - 1 / k) + 1 / k + S * (y - yh)
    return np.column_stack([u0 + Z, U[:, 1], Y])


def placed(f, T):
    A, b = T.placement
    return lambda U: f(U) @ A.T + b


# == 1. inverse round trips ==================================================================
@pytest.mark.parametrize("placed_", [False, True], ids=["own-frame", "placed"])
@pytest.mark.parametrize("kind", KINDS)
def test_inverse_round_trip(kind, placed_, rng):
    T = make_deformation(kind, rng, placed=placed_)
    assert T.is_bijective(16), "the random cell must not fold (precondition)"
    U = random_points(rng)
    res = T.inverse(T.forward(U))
    np.testing.assert_allclose(res.U, U, atol=1e-6, rtol=0)
    assert res.converged.dtype == bool and res.converged.all()
    assert np.issubdtype(res.iterations.dtype, np.integer)
    assert res.iterations.shape == (N_POINTS,) and res.iterations.min() >= 1


@pytest.mark.parametrize("kind", [k for k in KINDS if k != "affine"])
def test_warm_start_saves_iterations(kind, rng):
    """The paper's improvement: starting Newton from the last U of the same ray. An affine
    map is left out: Newton is exact in one step from any start, so there is nothing to save."""
    T = make_deformation(kind, rng)
    U = random_points(rng, low=0.05, high=0.95)
    X = T.forward(U)
    cold = T.inverse(X).iterations
    near = T.inverse(X, U0=U + rng.normal(0, 1e-6, U.shape))
    voxel = T.inverse(X, U0=U + rng.normal(0, 1e-3, U.shape))
    assert near.converged.all() and voxel.converged.all()
    np.testing.assert_allclose(near.U, U, atol=1e-9)
    assert near.iterations.mean() < cold.mean()
    assert voxel.iterations.mean() <= cold.mean()


@pytest.mark.parametrize("k", [-1.8, 1.8])
def test_inverse_converges_everywhere_in_a_strong_narrow_bend(k, rng):
    """Regression: Newton used to stall at the fold line inside the 0.25 margin (e.g. U =
    (0.0284, 0.7192, 0.0160) for k = -1.8); it now refuses steps into det J <= 0 and restarts
    from the nearest lattice point when it stalls."""
    T = deform.Bend(k, u0=0.5, w0=0.1, wmin=0.2, wmax=0.8)
    assert T.min_det(32)[0] >= 0.1 - 1e-12  # 1 - |k| / 2: a valid cell
    U = random_points(rng, 5000)
    res = T.inverse(T.forward(U))
    bad = ~res.converged | (np.abs(res.U - U).max(axis=1) > 1e-6)
    assert not bad.any(), f"{bad.sum()} of 5000 points not inverted, e.g. U = {U[bad][0]}"


def test_affine_inverse_is_one_newton_step(rng):
    """For an affine map Newton lands on the answer at the first step: one evaluation at
    the start, one after the step, and the next step is ~0."""
    T = make_deformation("affine", rng)
    U = random_points(rng)
    res = T.inverse(T.forward(U))
    assert np.all(res.iterations == 2)


def test_points_outside_the_cell_do_not_converge(rng):
    T = make_deformation("trilinear", rng)
    U = np.array([[2.0, 0.5, 0.5], [0.5, -1.0, 0.5], [0.5, 0.5, 3.0]])
    res = T.inverse(T.forward(U))
    assert not res.converged.any()
    # clipped to the cell grown by its documented margin of 0.25
    assert np.all(res.U >= -0.25 - 1e-12) and np.all(res.U <= 1.25 + 1e-12)


# == 2. Jacobians against central finite differences ========================================
@pytest.mark.parametrize("placed_", [False, True], ids=["own-frame", "placed"])
@pytest.mark.parametrize("kind", KINDS)
def test_jacobian_matches_finite_differences(kind, placed_, rng):
    T = make_deformation(kind, rng, placed=placed_)
    U = random_points(rng, low=0.01, high=0.99)
    if kind == "bend":  # the bend is C1 but not C2 at the ends of its range: step off them
        U = U[np.min(np.abs(U[:, 2:3] - [0.2, 0.8]), axis=1) > 1e-4]
    J = T.jacobian(U)
    assert J.shape == (len(U), 3, 3)
    # central differences: truncation h^2 |T'''| ~ 1e-12, round-off eps |X| / h ~ 1e-10
    scale = 1 + np.abs(J).max()
    np.testing.assert_allclose(J, central_difference(T, U), atol=1e-7 * scale, rtol=0)


def test_jacobian_columns_are_partial_derivatives(rng):
    """Column c is dT/dU_c (not row c): a shear that only moves x with w tells them apart."""
    A = np.array([[1.0, 0.0, 0.7], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    J = deform.Affine(A).jacobian(random_points(rng, 5))
    np.testing.assert_array_equal(J, np.broadcast_to(A, (5, 3, 3)))


def test_det_jacobian_closed_forms(rng):
    """Twist preserves volume (det J = 1), taper scales areas of slices (det J = (1 + k w)^2),
    bend stretches by (1 - k (u - u0)) inside its range; placements multiply by det A."""
    U = random_points(rng, low=0.01, high=0.99)
    tw = deform.Twist(2.0, (0.3, 0.6))
    np.testing.assert_allclose(np.linalg.det(tw.jacobian(U)), 1.0, atol=1e-12)
    tp = deform.Taper(0.7, (0.4, 0.5))
    np.testing.assert_allclose(np.linalg.det(tp.jacobian(U)), (1 + 0.7 * U[:, 2]) ** 2, rtol=1e-12)
    bd = deform.Bend(1.3, u0=0.4, w0=0.1, wmin=0.0, wmax=1.0)
    np.testing.assert_allclose(np.linalg.det(bd.jacobian(U)), 1 - 1.3 * (U[:, 0] - 0.4), rtol=1e-12)
    M = 1.7 * np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    np.testing.assert_allclose(np.linalg.det(tw.transformed(M, [1, 2, 3]).jacobian(U)), 1.7 ** 3, rtol=1e-12)


# == 3. Barr's closed forms ===================================================================
def test_twist_forward_is_barr_twist(rng):
    U = random_points(rng)
    T = deform.Twist(1.7, center=(0.3, 0.6))
    np.testing.assert_allclose(T.forward(U), barr_twist(U, 1.7, 0.3, 0.6), atol=1e-13)
    M, t = np.diag([2.0, 2.0, 2.0]) @ np.array([[0, 0, 1.0], [1, 0, 0], [0, 1, 0]]), np.array([1.0, -2, 0.5])
    Tp = deform.Twist(1.7, center=(0.3, 0.6), matrix=M, offset=t)
    np.testing.assert_allclose(Tp.forward(U), placed(lambda V: barr_twist(V, 1.7, 0.3, 0.6), Tp)(U), atol=1e-12)
    np.testing.assert_allclose(Tp.forward(U), barr_twist(U, 1.7, 0.3, 0.6) @ M.T + t, atol=1e-12)


def test_twist_rotates_slices_by_rate_times_height():
    """Doctest-like fixed points: a half turn at w = 1 for rate pi maps (1, .5, 1) to (0, .5, 1)."""
    X = deform.Twist(np.pi).forward([[1.0, 0.5, 1.0], [1.0, 0.5, 0.5], [0.5, 0.5, 0.3]])
    np.testing.assert_allclose(X, [[0.0, 0.5, 1.0], [0.5, 1.0, 0.5], [0.5, 0.5, 0.3]], atol=1e-15)


def test_taper_forward_is_barr_taper(rng):
    U = random_points(rng)
    for rate in (-0.6, 0.0, 1.3):
        T = deform.Taper(rate, center=(0.4, 0.55))
        np.testing.assert_allclose(T.forward(U), barr_taper(U, rate, 0.4, 0.55), atol=1e-14)


@pytest.mark.parametrize("k, u0, w0, wmin, wmax", [(1.2, 0.5, 0.0, 0.0, 1.0), (-0.9, 0.3, 0.1, 0.2, 0.8),
                                                    (2.0, 0.2, 0.5, 0.2, 0.8), (1e-8, 0.5, 0.0, 0.0, 1.0)])
def test_bend_forward_is_barr_bend(k, u0, w0, wmin, wmax, rng):
    U = np.vstack([random_points(rng), [[0.1, 0.2, 0.0], [0.9, 0.5, 1.0], [0.5, 0.5, wmin], [0.5, 0.5, wmax]]])
    T = deform.Bend(k, u0=u0, w0=w0, wmin=wmin, wmax=wmax)
    tol = 1e-12 if abs(k) > 1e-6 else 1e-7  # Barr's formula itself loses digits in 1/k at tiny k
    np.testing.assert_allclose(T.forward(U), barr_bend(U, k, u0, w0, wmin, wmax), atol=tol)


def test_bend_keeps_the_axis_length_and_bends_towards_plus_u():
    """The bent axis u = u0 is an arc of radius 1/k: arc length preserved, curving to +u."""
    k = 1.5
    w = np.linspace(0, 1, 201)
    X = deform.Bend(k, u0=0.5).forward(np.column_stack([np.full_like(w, 0.5), np.full_like(w, 0.5), w]))
    np.testing.assert_allclose(np.linalg.norm(X[:, [0, 2]] - [0.5 + 1 / k, 0.0], axis=1), 1 / k, atol=1e-13)
    seg = np.linalg.norm(np.diff(X, axis=0), axis=1)
    np.testing.assert_allclose(seg.sum(), 2 / k * np.sin(k / 2 / 200) * 200, rtol=1e-12)  # chords of the arc
    assert np.all(np.diff(X[:, 0]) > 0)


def test_straight_bend_and_zero_twist_are_identities(rng):
    U = random_points(rng)
    for T in (deform.Twist(0.0), deform.Taper(0.0), deform.Bend(0.0)):
        np.testing.assert_allclose(T.forward(U), U, atol=1e-15)


@pytest.mark.parametrize("T", [
    deform.Twist(2.2, (0.4, 0.6)),
    deform.Twist(-1.3, (0.5, 0.5), matrix=2 * np.eye(3), offset=(1, 2, 3)),
    deform.Bend(1.4, u0=0.5, w0=0.0),
    deform.Bend(1.4, u0=0.5, w0=0.0, wmin=0.2, wmax=0.8),
    deform.Bend(-1.1, u0=0.4, w0=0.3, wmin=0.2, wmax=0.8, matrix=np.diag([1, 2, 0.5]), offset=(0, 1, 0)),
    deform.Taper(0.8, (0.3, 0.5)),
    deform.Taper(-0.5, (0.5, 0.5), offset=(3, 0, 0)),
    deform.Affine(np.array([[1.2, 0.3, 0], [0, 0.9, 0.2], [0.1, 0, 1.1]]), (1, -1, 2)),
], ids=["twist", "twist-placed", "bend", "bend-range", "bend-range-placed", "taper", "taper-neg", "affine"])
def test_exact_inverse_matches_newton(T, rng):
    U = random_points(rng)
    # heights below and above a bend's narrow range [0.2, 0.8] (where it moves rigidly)
    U[:50, 2] = rng.uniform(0.0, 0.2, 50)
    U[50:100, 2] = rng.uniform(0.8, 1.0, 50)
    X = T.forward(U)
    exact = T.exact_inverse(X)
    newton = T.inverse(X)
    assert newton.converged.all()
    np.testing.assert_allclose(exact, U, atol=1e-10)
    np.testing.assert_allclose(newton.U, exact, atol=1e-9)


@pytest.mark.parametrize("kind", ["trilinear", "tricubic"])
def test_exact_inverse_is_not_available_for_lattice_cells(kind, rng):
    T = make_deformation(kind, rng)
    with pytest.raises(NotImplementedError):
        T.exact_inverse([[0.5, 0.5, 0.5]])


def test_tricubic_from_trilinear_is_exact_degree_elevation(rng):
    """A multilinear map elevated to the cubic Bernstein basis (control points at i/3) is the
    same map: values and Jacobians agree to round-off everywhere in the cell."""
    for _ in range(3):
        T = random_trilinear(rng, amplitude=0.3)
        C = deform.Tricubic.from_deformation(T)
        U = random_points(rng, low=-0.1, high=1.1)
        np.testing.assert_allclose(C.forward(U), T.forward(U), atol=1e-13)
        np.testing.assert_allclose(C.jacobian(U), T.jacobian(U), atol=1e-12)
    A = deform.Affine(np.array([[1, 0.2, 0], [0, 1, 0.1], [0.3, 0, 2.0]]), (5, 6, 7))
    U = random_points(rng)
    np.testing.assert_allclose(deform.Tricubic.from_deformation(A).forward(U), A.forward(U), atol=1e-13)


def test_identity_lattices(rng):
    """The unit-box trilinear cell and the (i/3, j/3, k/3) Bezier lattice are the identity map
    (linear precision of the Bernstein basis)."""
    U = random_points(rng)
    np.testing.assert_allclose(deform.Trilinear(unit_corners()).forward(U), U, atol=1e-15)
    g = np.arange(4) / 3
    lattice = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1)
    np.testing.assert_allclose(deform.Tricubic(lattice).forward(U), U, atol=1e-14)
    np.testing.assert_allclose(deform.Tricubic(lattice).jacobian(U), np.broadcast_to(np.eye(3), (N_POINTS, 3, 3)),
                               atol=1e-13)


def test_corner_layouts_agree(rng):
    """(2, 2, 2, 3) [a, b, c] corners and (8, 3) corners in the order a + 2b + 4c mean the same
    cell, and a trilinear map interpolates its corners; a Bezier cell interpolates its 8 outer
    control points, [i, j, k] with i along u."""
    grid = rng.normal(size=(2, 2, 2, 3))
    flat = np.array([grid[a, b, c] for c in (0, 1) for b in (0, 1) for a in (0, 1)])
    T1, T2 = deform.Trilinear(grid), deform.Trilinear(flat)
    np.testing.assert_array_equal(T1.params, T2.params)
    for a in (0, 1):
        for b in (0, 1):
            for c in (0, 1):
                np.testing.assert_allclose(T1.forward([[a, b, c]])[0], grid[a, b, c], atol=1e-15)
    P = rng.normal(size=(4, 4, 4, 3))
    C = deform.Tricubic(P)
    for i in (0, 3):
        for j in (0, 3):
            for k in (0, 3):
                np.testing.assert_allclose(C.forward([[i / 3, j / 3, k / 3]])[0], P[i, j, k], atol=1e-14)


def test_transformed_composes_placements(rng):
    """T.transformed(M, t) is X -> M T(U) + t, and transforming twice composes."""
    T = make_deformation("twist", rng)
    M1, t1 = rng.normal(size=(3, 3)), rng.normal(size=3)
    M2, t2 = rng.normal(size=(3, 3)), rng.normal(size=3)
    U = random_points(rng)
    X = T.forward(U)
    np.testing.assert_allclose(T.transformed(M1, t1).forward(U), X @ M1.T + t1, atol=1e-12)
    np.testing.assert_allclose(T.transformed(M1, t1).transformed(M2, t2).forward(U),
                               (X @ M1.T + t1) @ M2.T + t2, atol=1e-11)
    assert type(T.transformed(M1, t1)) is deform.Twist
    np.testing.assert_array_equal(T.forward(U), X)  # immutability: the original is unchanged


def test_params_are_read_only(rng):
    T = make_deformation("trilinear", rng)
    with pytest.raises(ValueError):
        T.params[0] = 2.0


# == 4. folds ===================================================================================
def folded_trilinear() -> deform.Trilinear:
    c = unit_corners()
    c[7] = [-1.0, -1.0, -1.0]  # pull the top corner through the cell
    return deform.Trilinear(c)


def test_folded_cells_reports_the_folded_index(rng):
    cells = [deform.Affine(), random_trilinear(rng), folded_trilinear(), deform.Twist(2.0), folded_trilinear()]
    folds = deform.folded_cells(cells)
    assert [i for i, _ in folds] == [2, 4]
    assert all(d <= 0 for _, d in folds)
    assert deform.folded_cells(cells[:2]) == []


def test_shell_refuses_folded_cells_naming_them(rng, sphere32):
    cells = [deform.Affine(), random_trilinear(rng), folded_trilinear()]
    with pytest.raises(ValueError, match=r"cell 2\b"):
        vtex.Shell.from_cells(cells, sphere32)
    # the check can be turned off on purpose
    assert len(vtex.Shell.from_cells(cells, sphere32, check=False).deformations) == 3


def test_mirrored_cell_is_reported():
    assert [i for i, _ in deform.folded_cells([deform.Affine(np.diag([1.0, 1.0, -1.0]))])] == [0]


@pytest.mark.parametrize("k, u0, folded", [
    (2.5, 0.5, True),    # k (u - u0) = 1.25 at u = 1
    (2.0, 0.5, True),    # k (u - u0) = 1 exactly at u = 1: det J = 0
    (1.9, 0.5, False),
    (-2.5, 0.5, True),   # k (u - u0) = 1.25 at u = 0
    (1.2, 0.0, True),    # k (u - u0) = 1.2 at u = 1
    (1.2, 0.2, False),
])
def test_bend_folds_where_radius_is_smaller_than_the_cell(k, u0, folded):
    """det J = 1 - k (u - u0) in the bent range: it folds iff k (u - u0) >= 1 somewhere."""
    T = deform.Bend(k, u0=u0)
    assert bool(deform.folded_cells([T])) is folded
    assert T.is_bijective() is (not folded)
    worst = max(k * (0 - u0), k * (1 - u0))
    assert T.min_det()[0] == pytest.approx(1 - worst, abs=1e-12)


def test_min_det_reports_where():
    T = folded_trilinear()
    d, where = T.min_det(4)
    assert d < 0 and where.shape == (3,)
    # the determinant at the reported lattice point is the minimum (oracle: finite differences)
    J = central_difference(T, where[None, :])
    assert np.linalg.det(J[0]) == pytest.approx(d, rel=1e-6)


@pytest.mark.parametrize("make", [
    lambda: deform.Trilinear(np.where(np.eye(8, 3) > 0, np.nan, unit_corners())),
    lambda: deform.Trilinear(np.where(np.eye(8, 3) > 0, np.inf, unit_corners())),
    lambda: deform.Tricubic(np.full((64, 3), np.nan)),
    lambda: deform.Affine(np.diag([1.0, np.inf, 1.0])),
    lambda: deform.Affine(offset=(0, np.nan, 0)),
    lambda: deform.Twist(np.nan),
    lambda: deform.Twist(1.0, center=(np.inf, 0.5)),
    lambda: deform.Bend(np.inf),
    lambda: deform.Taper(float("nan")),
], ids=["tri-nan", "tri-inf", "tricubic-nan", "affine-inf", "offset-nan", "twist-nan", "center-inf",
        "bend-inf", "taper-nan"])
def test_non_finite_parameters_are_refused(make):
    with pytest.raises(ValueError, match="finite"):
        make()


@pytest.mark.parametrize("make", [
    lambda: deform.Trilinear(np.zeros((7, 3))),
    lambda: deform.Trilinear(np.zeros((2, 2, 3))),
    lambda: deform.Trilinear(np.zeros((8, 2))),
    lambda: deform.Tricubic(np.zeros((63, 3))),
    lambda: deform.Tricubic(np.zeros((4, 4, 3, 3))),
    lambda: deform.Affine(np.eye(2)),
    lambda: deform.Affine(offset=(1, 2)),
    lambda: deform.Twist(1.0, center=(0.5, 0.5, 0.5)),
    lambda: deform.Taper(0.5, center=0.5),
], ids=["tri-7", "tri-223", "tri-82", "tc-63", "tc-4433", "affine-2x2", "offset-2", "center-3", "center-scalar"])
def test_wrong_shapes_are_refused(make):
    with pytest.raises(ValueError, match="shape"):
        make()


@pytest.mark.parametrize("make, match", [
    (lambda: deform.Affine(np.zeros((3, 3))), "singular"),
    (lambda: deform.Affine.box([0, 0, 0], [1, 0, 1]), "positive"),
    (lambda: deform.Bend(1.0, wmin=0.5, wmax=0.5), "wmin"),
    (lambda: deform.Bend(4.0), "pi"),
    (lambda: deform.Taper(-1.0), "rate"),
])
def test_degenerate_parameters_are_refused(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_evaluation_argument_checks(rng):
    T = make_deformation("twist", rng)
    with pytest.raises(ValueError, match="shape"):
        T.forward(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="finite"):
        T.jacobian([[0.5, np.nan, 0.5]])
    with pytest.raises(ValueError, match="U0"):
        T.inverse(np.zeros((4, 3)), U0=np.zeros((3, 3)))
    with pytest.raises(ValueError):
        T.inverse(np.zeros((4, 3)), tol=0.0)
    with pytest.raises(ValueError):
        T.inverse(np.zeros((4, 3)), max_iter=0)
    with pytest.raises(ValueError):
        T.min_det(0)
    with pytest.raises(TypeError):
        deform.folded_cells([T, "not a cell"])
    # a single point may be given as a (3,) vector
    np.testing.assert_allclose(T.forward([0.2, 0.3, 0.4]), T.forward([[0.2, 0.3, 0.4]]))


# == curved faces and the fold check's lattice, defined once ======================================
@pytest.mark.parametrize("kind", KINDS + ["prism"])
def test_fold_lattice_is_where_the_core_samples_det_j(kind, rng):
    """min det J over fold_lattice is the core's min_det, point for point (the lattice the views
    of vtex.viz colour and the fold check refuse are the same)."""
    T = (deform.Prism([[0, 0, 0], [1, 0, 0.1], [0.2, 1, 0]], [[0, 0, 0.3], [0.05, 0, 0.3], [0, 0.05, 0.4]],
                      [[0, 0], [1.5, 0], [0, 2]]) if kind == "prism" else make_deformation(kind, rng))
    for samples in (1, 3, 8):
        U = deform.fold_lattice(samples, T)
        m = samples + 1
        assert len(U) == (m * (m + 1) // 2 * m if kind == "prism" else m ** 3)
        d, where = T.min_det(samples)
        dets = np.linalg.det(T.jacobian(U))
        assert dets.min() == pytest.approx(d, rel=1e-12)
        assert np.abs(U - where).max(1).min() < 1e-12  # where the core found it is a lattice point


def test_curved_faces_are_those_of_the_cells_that_bulge_past_their_corners(rng):
    assert [deform.curved_faces(make_deformation(k, rng)) for k in KINDS] == \
        [False, False, True, True, True, True, True]
    prism = deform.Prism([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 0, 1]] * 3, [[0, 0], [1, 0], [0, 1]])
    assert not deform.curved_faces(prism)

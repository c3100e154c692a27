"""Slice crossings in closed form (`ExactStepper`, cpp/stepper.h): trilinear, prism and affine
cells are walked without Newton, and their crossings are as exact as Newton's.

Oracles: the forward map at each recorded crossing (T(U) against eye + t D), an independent
tight Newton inverse (`Deformation.inverse` at tol 1e-13), dyadic slice positions, and the
Newton walk of the same cells (the core's `closed_form = False`, the path every other kind
takes), rendered side by side.
"""

from __future__ import annotations

import numpy as np
import pytest

import vtex
import vtex.demo
from helpers import random_trilinear, unit_corners
from vtex import _core, _pack, deform
from vtex._pack import pack


def random_prism(rng):
    """A prism over a random triangle, heights along its normal with some shear, UVs sheared
    and shifted off the unit square (the texel repeats across it)."""
    P = rng.normal(size=(3, 3))
    n = np.cross(P[1] - P[0], P[2] - P[0])
    H = 0.3 * n / np.linalg.norm(n) + 0.05 * rng.normal(size=(3, 3))
    uv = np.array([[0, 0], [1, 0], [0, 1]]) @ np.array([[1.3, 0.2], [-0.1, 0.9]]) + rng.normal(size=2)
    return deform.Prism(P, H, uv)


def placed_affine(rng):
    A = np.eye(3) + 0.3 * rng.normal(size=(3, 3))
    return deform.Affine(A, rng.normal(size=3))


CELLS = {
    "trilinear, strongly distorted": lambda rng: random_trilinear(rng, amplitude=0.3),
    "trilinear, the demo's": lambda rng: vtex.demo.demo_distortion(),
    "prism": random_prism,
    "affine, placed": placed_affine,
    "trilinear, a parallelepiped": lambda rng: deform.Trilinear(unit_corners() @ (np.eye(3) + 0.2 * rng.normal(
        size=(3, 3))).T + rng.normal(size=3)),
}


def newton_core(monkeypatch, scene, **options):
    """The scene packed with every crossing found by Newton (the reference walk)."""
    make = _pack._core_settings

    def newton(settings):
        c = make(settings)
        c.closed_form = False
        return c

    with monkeypatch.context() as m:
        m.setattr(_pack, "_core_settings", newton)
        return pack(scene, **options)


def rays_through(T, rng, n):
    """Rays from 3 units away through random interior points of the cell."""
    if isinstance(T, deform.Prism):
        b = rng.dirichlet(np.ones(3), n)
        U = np.column_stack([b @ T.uvs, rng.uniform(0.1, 0.9, n)])
    else:
        U = rng.uniform(0.1, 0.9, (n, 3))
    P = T.forward(U)
    D = rng.normal(size=(n, 3))
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    return P - 3 * D, D


@pytest.mark.parametrize("name", sorted(CELLS))
def test_closed_form_crossings_are_exact(name, sphere32, rng):
    T = CELLS[name](rng)
    core = pack(vtex.Scene(shells=[vtex.Shell.from_cells(T, sphere32, kappa=0.5)]))  # thin: rays go through
    depth = sphere32.levels
    O, D = rays_through(T, rng, 120)
    crossings = 0
    for o, d in zip(O, D):
        r = _core.trace_ray(core, o, d)
        t, U, axis = np.asarray(r["t"]), np.asarray(r["U"]).reshape(-1, 3), np.asarray(r["axis"])
        assert r["fallbacks"] == 0 and r["stuck"] == 0
        assert np.all(np.asarray(r["evals"]) == 0)  # no Newton iteration at any crossing
        if len(t) == 0:
            continue
        crossings += len(t)
        X = o + t[:, None] * d
        assert np.abs(T.forward(U) - X).max() < 1e-11
        inv = T.inverse(X, U0=U, tol=1e-13)
        assert inv.converged.all() and np.abs(inv.U - U).max() < 1e-10
        face = axis < 3  # on a node face, at a dyadic position (a prism's sides are the others)
        k = U[face, axis[face]] * 2.0 ** depth
        assert np.all(np.abs(k - np.round(k)) < 1e-9)
    assert crossings > 2000


@pytest.mark.parametrize("name", sorted(CELLS))
def test_closed_form_walk_is_newtons(name, sphere32, rng, monkeypatch):
    """The same crossings, and the same picture to the crossing tolerance, as the Newton walk."""
    T = CELLS[name](rng)
    P = T.forward(np.array([[0.5, 0.5, 0.5]] if not isinstance(T, deform.Prism)
                           else [[*T.uvs.mean(0), 0.5]]))[0]
    scene = vtex.Scene(camera=vtex.Camera(eye=P + np.array([0.4, -3.0, 1.1]), target=P, fov=45),
                       shells=[vtex.Shell.from_cells(T, sphere32, kappa=40.0)], lights=[vtex.DirectionalLight()])
    images = []
    for core in (pack(scene, shading="ellipsoid"), newton_core(monkeypatch, scene, shading="ellipsoid")):
        rgba = np.zeros((48, 64, 4), np.float32)
        aov = np.zeros((48, 64, _core.AOVS), np.float32)
        _core.render_rows(core, 0, 48, 2, rgba, aov)
        images.append((rgba, aov))
    (closed, aov_c), (newton, aov_n) = images
    assert aov_c[..., 2].sum() > 2000  # crossings: the cell fills the view
    assert np.abs(closed - newton).max() < 1e-4
    assert np.array_equal(aov_c[..., 2], aov_n[..., 2])  # crossing counts
    # Newton evaluates at every crossing; the closed form only J where a segment is shaded
    assert aov_c[..., 1].sum() < aov_n[..., 1].sum()
    assert aov_c[..., 4].sum() == 0 and aov_n[..., 4].sum() == 0  # nothing stuck


def test_rays_in_a_slice_plane_and_through_corners(sphere32):
    """Rays lying in a slice plane (no crossing of it), and through node corners (zero-length
    crossings): walked as the straight stepper walks them, in the identity trilinear cell."""
    T = deform.Trilinear.box([0, 0, 0], [1, 1, 1])
    closed = pack(vtex.Scene(shells=[vtex.Shell.from_cells(T, sphere32, kappa=3.0)]))
    straight = pack(vtex.Scene(shells=[vtex.Shell.from_cells(deform.Affine(), sphere32, kappa=3.0)]),
                    mode="straight")
    rays = [((0.5, -2.0, 0.5), (0, 1, 0)),  # on the planes u = 1/2 and w = 1/2
            ((0.25, 0.25, -2.0), (0, 0, 1)),  # on u = 1/4 and v = 1/4
            ((-1.0, -1.0, -1.0), (1, 1, 1)),  # through every node's corner on the diagonal
            ((-1.0, 0.5, -1.0), (1, 0, 1))]
    for o, d in rays:
        o, d = np.asarray(o, float), np.asarray(d, float) / np.linalg.norm(d)
        a, b = _core.trace_ray(closed, o, d), _core.trace_ray(straight, o, d)
        assert a["stuck"] == 0 and a["fallbacks"] == 0
        assert a["total_crossings"] == b["total_crossings"]
        np.testing.assert_allclose(a["transmittance"], b["transmittance"], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(a["t"], b["t"], rtol=0, atol=1e-12)

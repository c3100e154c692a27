"""Implicit primitives, transforms and smooth union against closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import vtex
from vtex import implicit as I

C = [0.5, 0.5, 0.5]
PRIMITIVES = {
    # name: (shape, closed-form volume)
    "sphere": (I.sphere(C, 0.3), 4 / 3 * np.pi * 0.3 ** 3),
    "box": (I.box(C, [0.3, 0.2, 0.1]), 8 * 0.3 * 0.2 * 0.1),
    "rounded_box": (I.rounded_box(C, [0.3, 0.25, 0.2], 0.08),
                    # Steiner: inner box volume + faces x r + edges x quarter cylinders + corners x sphere
                    8 * 0.22 * 0.17 * 0.12 + 2 * 0.08 * 4 * (0.22 * 0.17 + 0.22 * 0.12 + 0.17 * 0.12)
                    + np.pi * 0.08 ** 2 * 2 * (0.22 + 0.17 + 0.12) + 4 / 3 * np.pi * 0.08 ** 3),
    "cylinder": (I.cylinder(C, [1, 1, 0], 0.15, 0.25), np.pi * 0.15 ** 2 * 0.5),
    "capsule": (I.capsule([0.3, 0.5, 0.4], [0.7, 0.5, 0.6], 0.12),
                np.pi * 0.12 ** 2 * np.hypot(0.4, 0.2) + 4 / 3 * np.pi * 0.12 ** 3),
    "cone": (I.cone([0.5, 0.5, 0.1], [0, 0, 1], 0.7, 0.3), np.pi * 0.3 ** 2 * 0.7 / 3),
    "torus": (I.torus(C, [0, 1, 1], 0.3, 0.1), 2 * np.pi ** 2 * 0.3 * 0.1 ** 2),
}


@pytest.mark.parametrize("name", sorted(PRIMITIVES))
def test_voxelized_volume_matches_the_closed_form(name):
    shape, volume = PRIMITIVES[name]
    texel = vtex.Texel.from_implicit(shape, 64)
    assert float(texel.density[0]) == pytest.approx(volume, rel=0.01)


@pytest.mark.parametrize("name", sorted(PRIMITIVES))
def test_exact_distances_have_unit_gradient(name, rng):
    """Eikonal property |grad f| = 1 away from the medial axis (checked where the finite
    difference is smooth: most random points)."""
    shape, _ = PRIMITIVES[name]
    P = rng.uniform(0, 1, (2000, 3))
    g = np.linalg.norm(shape.gradient(P, h=1e-6), axis=1)
    assert np.median(np.abs(g - 1)) < 1e-6
    assert np.mean(np.abs(g - 1) < 1e-3) > 0.97


def test_plane_is_a_signed_height():
    p = I.plane([0, 0, 0.25], [0, 0, 2])
    np.testing.assert_allclose(p(np.array([[0.3, 0.1, 0.75], [0, 0, 0.0]])), [0.5, -0.25])


def test_translate_rotate_scale(rng):
    base = I.box(C, [0.2, 0.1, 0.05])
    P = rng.uniform(0, 1, (500, 3))
    np.testing.assert_allclose(I.translate(base, [0.1, 0, 0])(P), base(P - [0.1, 0, 0]))
    R = Rotation.from_rotvec([0.3, -0.5, 0.9]).as_matrix()
    turned = I.rotate(base, R)
    # the turned shape at R (p - c) + c is the shape at p
    np.testing.assert_allclose(turned((P - 0.5) @ R.T + 0.5), base(P), atol=1e-12)
    big = I.scale(I.sphere(C, 0.2), 1.5)
    np.testing.assert_allclose(big(P), np.linalg.norm(P - 0.5, axis=1) - 0.3, atol=1e-12)
    with pytest.raises(ValueError, match="rotation"):
        I.rotate(base, np.diag([1.0, 1.0, -1.0]))


def test_smooth_union_blends_only_where_the_shapes_meet(rng):
    a, b = I.sphere([0.35, 0.5, 0.5], 0.15), I.sphere([0.65, 0.5, 0.5], 0.15)
    smooth, hard = I.smooth_union(a, b, 0.1), a | b
    P = rng.uniform(0, 1, (4000, 3))
    gap = np.abs(a(P) - b(P)) >= 0.1
    np.testing.assert_allclose(smooth(P)[gap], hard(P)[gap], atol=1e-12)  # the two agree away from the seam
    assert np.all(smooth(P) <= hard(P) + 1e-12)                             # the blend only adds material
    assert float(vtex.Texel.from_implicit(smooth, 32).density[0]) > float(vtex.Texel.from_implicit(hard, 32).density[0])


def test_bad_primitive_arguments():
    with pytest.raises(ValueError, match="radius"):
        I.rounded_box(C, [0.1, 0.2, 0.3], 0.15)
    with pytest.raises(ValueError, match="axis"):
        I.cylinder(C, [0, 0, 0], 0.1, 0.1)
    with pytest.raises(ValueError, match="minor"):
        I.torus(C, [0, 0, 1], 0.1, 0.2)
    with pytest.raises(ValueError, match="radius"):
        I.capsule(C, C, -1.0)
    with pytest.raises(ValueError, match="k"):
        I.smooth_union(I.sphere(C, 0.1), I.sphere(C, 0.2), 0.0)
    with pytest.raises(TypeError, match="CSG operand"):
        I.translate("sphere", [0, 0, 0])


def test_bad_albedo_from_a_shape_is_refused_naming_the_shapes_albedo():
    """NaN or inf colours built octrees with dangling child indices; -5 rendered RGB -5.5; a
    wrong shape gave numpy's reshape message."""
    ball = I.sphere([0.5, 0.5, 0.5], 0.3)
    for colour, says in ((np.nan, "negative or not finite"), (np.inf, "negative or not finite"),
                         (-5.0, "negative or not finite")):
        shape = vtex.implicit.Implicit(ball, albedo=lambda p, c=colour: np.full((len(p), 3), c))
        with pytest.raises(ValueError, match="the shape's albedo is " + says):
            vtex.Texel.from_implicit(shape, 16)
    flat = vtex.implicit.Implicit(ball, albedo=lambda p: np.ones(len(p)))
    with pytest.raises(ValueError, match=r"the shape's albedo returned shape \(\d+,\) for \d+ points"):
        vtex.Texel.from_implicit(flat, 16)

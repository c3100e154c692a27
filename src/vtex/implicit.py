"""Implicit shapes as signed distance functions, with CSG, for building texels.

A shape is a vectorised callable ``f(points) -> distances`` (negative inside) carrying an
albedo. Shapes combine with ``|`` (union), ``&`` (intersection) and ``-`` (difference); the
albedo of a combination is the albedo of the part whose surface is nearest.

Examples
--------
>>> import numpy as np, vtex
>>> s = vtex.implicit.sphere([0.5, 0.5, 0.5], 0.25) - vtex.implicit.box([0.5, 0.5, 0.75], [1, 1, 0.25])
>>> s(np.array([[0.5, 0.5, 0.3], [0.5, 0.5, 0.7]])).round(3)   # the upper cap is cut away
array([-0.05,  0.2 ])
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ._checks import as_array, as_colour, as_number, as_points

__all__ = ["Implicit", "sphere", "box", "rounded_box", "cylinder", "capsule", "cone", "torus", "plane", "union",
           "intersection", "difference", "smooth_union", "translate", "rotate", "scale"]

_GREY = (0.8, 0.8, 0.8)


class Implicit:
    """A signed distance function with an albedo.

    Parameters
    ----------
    distance : callable
        ``distance(points (N, 3)) -> (N,)``, negative inside, a (near) Euclidean distance in texel units.
    albedo : callable or array_like, shape (3,), default (0.8, 0.8, 0.8)
        ``albedo(points) -> (N, 3)``, or one linear RGB colour (non-negative) for the whole shape.
    """

    def __init__(self, distance: Callable[[np.ndarray], np.ndarray], albedo=_GREY):
        if not callable(distance):
            raise TypeError(f"distance must be callable, got {type(distance).__name__}")
        self._distance = distance
        if callable(albedo):
            self._albedo = albedo
        else:
            colour = as_colour(albedo, "albedo")
            self._albedo = lambda p: np.broadcast_to(colour, (len(p), 3))

    def __call__(self, points) -> np.ndarray:
        """Signed distances at the points, negative inside.

        Parameters
        ----------
        points : array_like, shape (N, 3)
            Points in texel space (one point may be given as shape (3,)).

        Returns
        -------
        numpy.ndarray, shape (N,)
            The distance function's values, as float64.
        """
        p = as_points(points, "points")
        d = np.asarray(self._distance(p), dtype=np.float64).reshape(-1)
        if d.shape != (len(p),):
            raise ValueError(f"the distance function returned shape {d.shape} for {len(p)} points")
        return d

    def albedo(self, points) -> np.ndarray:
        """Albedo at the points.

        Parameters
        ----------
        points : array_like, shape (N, 3)
            Points in texel space.

        Returns
        -------
        numpy.ndarray, shape (N, 3)
            Linear RGB colours, finite and non-negative.
        """
        p = as_points(points, "points")
        try:
            a = np.asarray(self._albedo(p), dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise TypeError(f"the shape's albedo must give numbers, (N, 3) colours for N points: {exc}") from None
        if a.shape == (3,):  # one colour for every point
            a = np.broadcast_to(a, (len(p), 3))
        if a.shape != (len(p), 3):
            raise ValueError(f"the shape's albedo returned shape {a.shape} for {len(p)} points; "
                             f"it must return ({len(p)}, 3), one colour per point")
        bad = ~np.all(np.isfinite(a) & (a >= 0), axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"the shape's albedo is negative or not finite at {int(bad.sum())} of {len(p)} points "
                             f"(at {p[i].tolist()} it is {a[i].tolist()}); colours must be finite and >= 0")
        return a

    def gradient(self, points, h: float = 1e-4) -> np.ndarray:
        """Central-difference gradient: the outward normal direction of the surface.

        Parameters
        ----------
        points : array_like, shape (N, 3)
            Points in texel space.
        h : float, default 1e-4
            Half the difference step, in texel units.

        Returns
        -------
        numpy.ndarray, shape (N, 3)
            ``(f(p + h e_a) - f(p - h e_a)) / 2h`` per axis ``a``; unit length for an exact distance,
            not normalised.
        """
        p = as_points(points, "points")
        g = np.empty_like(p)
        for a in range(3):
            e = np.zeros(3)
            e[a] = h
            g[:, a] = (self(p + e) - self(p - e)) / (2 * h)
        return g

    def __or__(self, other: "Implicit") -> "Implicit":
        return union(self, other)

    def __and__(self, other: "Implicit") -> "Implicit":
        return intersection(self, other)

    def __sub__(self, other: "Implicit") -> "Implicit":
        return difference(self, other)


def _pick(parts, rule):
    """The albedo of the part whose distance `rule` selects, point by point."""
    def albedo(p):
        d = np.stack([s(p) for s in parts])
        which = rule(d)
        cols = np.stack([s.albedo(p) for s in parts])
        return cols[which, np.arange(len(p))]
    return albedo


def sphere(center, radius: float, albedo=_GREY) -> Implicit:
    """A sphere (exact distance).

    Parameters
    ----------
    center : array_like, shape (3,)
        Its centre, in texel coordinates.
    radius : float
        Its radius, positive, in texel units.
    albedo : callable or array_like, shape (3,), default (0.8, 0.8, 0.8)
        Linear RGB reflectance, non-negative: one colour for the whole shape, or a callable
        ``albedo(points (N, 3)) -> (N, 3)``.

    Returns
    -------
    Implicit
        The sphere.
    """
    c = as_array(center, "center", (3,))
    r = as_number(radius, "radius", low=0, low_open=True)
    return Implicit(lambda p: np.linalg.norm(p - c, axis=1) - r, albedo)


def box(center, half_size, albedo=_GREY) -> Implicit:
    """An axis-aligned box given by its centre and half extents (exact distance).

    Parameters
    ----------
    center : array_like, shape (3,)
        The box's centre, in texel coordinates.
    half_size : array_like, shape (3,)
        Half its edge lengths along x, y, z, each positive.
    albedo : callable or array_like, shape (3,), default (0.8, 0.8, 0.8)
        Linear RGB reflectance, non-negative: one colour for the whole shape, or a callable
        ``albedo(points (N, 3)) -> (N, 3)``.

    Returns
    -------
    Implicit
        The box.
    """
    c = as_array(center, "center", (3,))
    h = as_array(half_size, "half_size", (3,))
    if np.any(h <= 0):
        raise ValueError(f"half_size must be positive, got {h.tolist()}")

    def distance(p):
        q = np.abs(p - c) - h
        return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
    return Implicit(distance, albedo)


def rounded_box(center, half_size, radius: float, albedo=_GREY) -> Implicit:
    """A box with edges and corners rounded by `radius` (within its half extents).

    Parameters
    ----------
    center : array_like, shape (3,)
        The box's centre, in texel coordinates.
    half_size : array_like, shape (3,)
        Half its edge lengths along x, y, z (the rounding stays inside them).
    radius : float
        Radius of the rounded edges and corners, non-negative and below every half extent.
    albedo : callable or array_like, shape (3,), default (0.8, 0.8, 0.8)
        Linear RGB reflectance, non-negative: one colour for the whole shape, or a callable
        ``albedo(points (N, 3)) -> (N, 3)``.

    Returns
    -------
    Implicit
        The rounded box: the box shrunk by `radius`, grown back by `radius`.
    """
    h = as_array(half_size, "half_size", (3,))
    r = as_number(radius, "radius", low=0)
    if np.any(h <= r):
        raise ValueError(f"radius must be below every half extent {h.tolist()}, got {r}")
    inner = box(center, h - r)
    return Implicit(lambda p: inner(p) - r, albedo)


def _axis_frame(axis):
    a = as_array(axis, "axis", (3,))
    n = np.linalg.norm(a)
    if not n > 0:
        raise ValueError(f"axis must be a non-zero vector, got {a.tolist()}")
    return a / n


def _axial(p, c, a):
    """Coordinates of points about the axis through `c` along unit `a`: (distance from the
    axis, signed position along it)."""
    q = p - c
    along = q @ a
    return np.linalg.norm(q - along[:, None] * a, axis=1), along


def cylinder(center, axis, radius: float, half_height: float, albedo=_GREY) -> Implicit:
    """A capped cylinder along `axis` through `center` (exact distance).

    Parameters
    ----------
    center : array_like, shape (3,)
        The middle of the cylinder's axis, in texel coordinates.
    axis : array_like, shape (3,)
        Its direction, non-zero (normalised here).
    radius : float
        Its radius, positive.
    half_height : float
        Half its length along `axis`, positive.
    albedo : callable or array_like, shape (3,), default (0.8, 0.8, 0.8)
        Linear RGB reflectance, non-negative: one colour for the whole shape, or a callable
        ``albedo(points (N, 3)) -> (N, 3)``.

    Returns
    -------
    Implicit
        The capped cylinder.
    """
    c, a = as_array(center, "center", (3,)), _axis_frame(axis)
    r = as_number(radius, "radius", low=0, low_open=True)
    hh = as_number(half_height, "half_height", low=0, low_open=True)

    def distance(p):
        across, along = _axial(p, c, a)
        d = np.stack([across - r, np.abs(along) - hh], 1)
        return np.linalg.norm(np.maximum(d, 0), axis=1) + np.minimum(d.max(axis=1), 0)
    return Implicit(distance, albedo)


def capsule(a, b, radius: float, albedo=_GREY) -> Implicit:
    """All points within `radius` of the segment from `a` to `b`.

    Parameters
    ----------
    a : array_like, shape (3,)
        One end of the segment, in texel coordinates.
    b : array_like, shape (3,)
        The other end (equal to `a`: a sphere).
    radius : float
        The capsule's radius, positive.
    albedo : callable or array_like, shape (3,), default (0.8, 0.8, 0.8)
        Linear RGB reflectance, non-negative: one colour for the whole shape, or a callable
        ``albedo(points (N, 3)) -> (N, 3)``.

    Returns
    -------
    Implicit
        The capsule.
    """
    a, b = as_array(a, "a", (3,)), as_array(b, "b", (3,))
    r = as_number(radius, "radius", low=0, low_open=True)
    ab = b - a
    L2 = float(ab @ ab)

    def distance(p):
        t = np.clip(((p - a) @ ab) / L2, 0, 1) if L2 > 0 else np.zeros(len(p))
        return np.linalg.norm(p - a - t[:, None] * ab, axis=1) - r
    return Implicit(distance, albedo)


def cone(apex, axis, height: float, radius: float, albedo=_GREY) -> Implicit:
    """A solid cone: apex at `apex`, base disc of `radius` at `height` along `axis` (exact).

    Parameters
    ----------
    apex : array_like, shape (3,)
        The tip, in texel coordinates.
    axis : array_like, shape (3,)
        Direction from the apex to the base, non-zero (normalised here).
    height : float
        Distance from the apex to the base along `axis`, positive.
    radius : float
        The base disc's radius, positive.
    albedo : callable or array_like, shape (3,), default (0.8, 0.8, 0.8)
        Linear RGB reflectance, non-negative: one colour for the whole shape, or a callable
        ``albedo(points (N, 3)) -> (N, 3)``.

    Returns
    -------
    Implicit
        The cone.
    """
    c, a = as_array(apex, "apex", (3,)), _axis_frame(axis)
    h = as_number(height, "height", low=0, low_open=True)
    r = as_number(radius, "radius", low=0, low_open=True)

    def distance(p):
        x, y = _axial(p, c, a)  # x from the axis, y along it (0 at the apex)
        # Distance in the (x, y) half-plane to the triangle (0,0), (r,h), (0,h).
        e = np.array([r, h]) / np.hypot(r, h)              # the slanted side's direction
        t = np.clip(x * e[0] + y * e[1], 0, np.hypot(r, h))
        d_side = np.hypot(x - t * e[0], y - t * e[1])
        d_base = np.hypot(np.maximum(x - r, 0), y - h)
        inside = (y <= h) & (y >= 0) & (x * h <= r * y)
        d = np.minimum(d_side, d_base)
        return np.where(inside, -d, d)
    return Implicit(distance, albedo)


def torus(center, axis, major: float, minor: float, albedo=_GREY) -> Implicit:
    """A torus around `axis` through `center` (exact distance).

    Parameters
    ----------
    center : array_like, shape (3,)
        The torus's centre, in texel coordinates.
    axis : array_like, shape (3,)
        The axis it goes around, non-zero (normalised here).
    major : float
        Distance from the axis to the tube's centre line, positive.
    minor : float
        The tube's radius, positive and below `major`.
    albedo : callable or array_like, shape (3,), default (0.8, 0.8, 0.8)
        Linear RGB reflectance, non-negative: one colour for the whole shape, or a callable
        ``albedo(points (N, 3)) -> (N, 3)``.

    Returns
    -------
    Implicit
        The torus.
    """
    c, a = as_array(center, "center", (3,)), _axis_frame(axis)
    R = as_number(major, "major", low=0, low_open=True)
    r = as_number(minor, "minor", low=0, low_open=True)
    if r >= R:
        raise ValueError(f"minor must be below major ({R}), got {r}")

    def distance(p):
        x, y = _axial(p, c, a)
        return np.hypot(x - R, y) - r
    return Implicit(distance, albedo)


def plane(point, normal, albedo=_GREY) -> Implicit:
    """The half-space below the plane through `point` (`normal` points outside).

    Parameters
    ----------
    point : array_like, shape (3,)
        A point of the plane, in texel coordinates.
    normal : array_like, shape (3,)
        The outward normal, non-zero (normalised here).
    albedo : callable or array_like, shape (3,), default (0.8, 0.8, 0.8)
        Linear RGB reflectance, non-negative: one colour for the whole shape, or a callable
        ``albedo(points (N, 3)) -> (N, 3)``.

    Returns
    -------
    Implicit
        The half-space; its distance is exact and signed.
    """
    c, n = as_array(point, "point", (3,)), _axis_frame(normal)
    return Implicit(lambda p: (p - c) @ n, albedo)


def translate(shape: Implicit, offset) -> Implicit:
    """`shape` moved by `offset`.

    Parameters
    ----------
    shape : Implicit
        The shape to move.
    offset : array_like, shape (3,)
        The displacement, in texel units.

    Returns
    -------
    Implicit
        The moved shape, with its albedo moved along.
    """
    _check((shape,))
    t = as_array(offset, "offset", (3,))
    return Implicit(lambda p: shape(p - t), lambda p: shape.albedo(p - t))


def rotate(shape: Implicit, matrix, center=(0.5, 0.5, 0.5)) -> Implicit:
    """`shape` turned by the rotation `matrix` about `center` (distances are kept).

    Parameters
    ----------
    shape : Implicit
        The shape to turn.
    matrix : array_like, shape (3, 3)
        A rotation: orthogonal with determinant +1.
    center : array_like, shape (3,), default (0.5, 0.5, 0.5)
        The fixed point, the texel's centre by default.

    Returns
    -------
    Implicit
        The turned shape, with its albedo turned along.
    """
    _check((shape,))
    R = as_array(matrix, "matrix", (3, 3))
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
        raise ValueError("matrix must be a rotation (orthogonal, det +1)")
    c = as_array(center, "center", (3,))
    back = lambda p: (p - c) @ R + c  # R^T (p - c) + c, row-wise
    return Implicit(lambda p: shape(back(p)), lambda p: shape.albedo(back(p)))


def scale(shape: Implicit, factor: float, center=(0.5, 0.5, 0.5)) -> Implicit:
    """`shape` scaled uniformly by `factor` about `center` (a uniform scale keeps it a distance).

    Parameters
    ----------
    shape : Implicit
        The shape to scale.
    factor : float
        The scale factor, positive (distances are multiplied by it).
    center : array_like, shape (3,), default (0.5, 0.5, 0.5)
        The fixed point, the texel's centre by default.

    Returns
    -------
    Implicit
        The scaled shape.
    """
    _check((shape,))
    s = as_number(factor, "factor", low=0, low_open=True)
    c = as_array(center, "center", (3,))
    back = lambda p: (p - c) / s + c
    return Implicit(lambda p: s * shape(back(p)), lambda p: shape.albedo(back(p)))


def smooth_union(a: Implicit, b: Implicit, k: float) -> Implicit:
    """A union blended over a width `k` (polynomial smooth minimum): fillets where the shapes meet.

    Parameters
    ----------
    a : Implicit
        One shape.
    b : Implicit
        The other.
    k : float
        Blend width in texel units, positive: the distances are blended where they differ by less
        than `k`.

    Returns
    -------
    Implicit
        The blended union; its albedo blends the two with the same weight.
    """
    _check((a, b))
    k = as_number(k, "k", low=0, low_open=True)

    def distance(p):
        da, db = a(p), b(p)
        h = np.clip(0.5 + 0.5 * (db - da) / k, 0, 1)
        return db + (da - db) * h - k * h * (1 - h)

    def albedo(p):
        da, db = a(p), b(p)
        h = np.clip(0.5 + 0.5 * (db - da) / k, 0, 1)[:, None]
        return a.albedo(p) * h + b.albedo(p) * (1 - h)
    return Implicit(distance, albedo)


def _check(shapes):
    for i, s in enumerate(shapes):
        if not isinstance(s, Implicit):
            raise TypeError(f"CSG operand {i} must be a vtex.implicit.Implicit, got {type(s).__name__}")


def union(*shapes: Implicit) -> Implicit:
    """Points inside any of the shapes.

    Parameters
    ----------
    *shapes : Implicit
        The shapes to join.

    Returns
    -------
    Implicit
        Distance the minimum of theirs; albedo that of the nearest part.
    """
    _check(shapes)
    return Implicit(lambda p: np.min([s(p) for s in shapes], axis=0), _pick(shapes, lambda d: d.argmin(0)))


def intersection(*shapes: Implicit) -> Implicit:
    """Points inside all of the shapes.

    Parameters
    ----------
    *shapes : Implicit
        The shapes to intersect.

    Returns
    -------
    Implicit
        Distance the maximum of theirs; albedo that of the part it comes from.
    """
    _check(shapes)
    return Implicit(lambda p: np.max([s(p) for s in shapes], axis=0), _pick(shapes, lambda d: d.argmax(0)))


def difference(a: Implicit, b: Implicit) -> Implicit:
    """Points inside ``a`` and outside ``b``; the carved faces take the albedo of ``b``.

    Parameters
    ----------
    a : Implicit
        The shape to carve.
    b : Implicit
        The shape carved away.

    Returns
    -------
    Implicit
        The intersection of `a` with the outside of `b`.
    """
    _check((a, b))
    neg_b = Implicit(lambda p: -b(p), b.albedo)
    return intersection(a, neg_b)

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

from ._checks import as_array, as_number, as_points

__all__ = ["Implicit", "sphere", "box", "union", "intersection", "difference"]

_GREY = (0.8, 0.8, 0.8)


class Implicit:
    """A signed distance function with an albedo.

    Parameters
    ----------
    distance : callable
        ``distance(points (N, 3)) -> (N,)``, negative inside, a (near) Euclidean distance.
    albedo : callable or (3,) colour
        ``albedo(points) -> (N, 3)``, or one colour for the whole shape.
    """

    def __init__(self, distance: Callable[[np.ndarray], np.ndarray], albedo=_GREY):
        if not callable(distance):
            raise TypeError(f"distance must be callable, got {type(distance).__name__}")
        self._distance = distance
        if callable(albedo):
            self._albedo = albedo
        else:
            colour = as_array(albedo, "albedo", (3,))
            if np.any(colour < 0):
                raise ValueError(f"albedo must be non-negative, got {colour.tolist()}")
            self._albedo = lambda p: np.broadcast_to(colour, (len(p), 3))

    def __call__(self, points) -> np.ndarray:
        p = as_points(points, "points")
        d = np.asarray(self._distance(p), dtype=np.float64).reshape(-1)
        if d.shape != (len(p),):
            raise ValueError(f"the distance function returned shape {d.shape} for {len(p)} points")
        return d

    def albedo(self, points) -> np.ndarray:
        """Albedo (N, 3) at the points."""
        p = as_points(points, "points")
        return np.asarray(self._albedo(p), dtype=np.float64).reshape(len(p), 3)

    def gradient(self, points, h: float = 1e-4) -> np.ndarray:
        """Central-difference gradient (N, 3): the outward normal direction of the surface."""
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
    """A sphere."""
    c = as_array(center, "center", (3,))
    r = as_number(radius, "radius", low=0, low_open=True)
    return Implicit(lambda p: np.linalg.norm(p - c, axis=1) - r, albedo)


def box(center, half_size, albedo=_GREY) -> Implicit:
    """An axis-aligned box given by its centre and half extents (exact distance)."""
    c = as_array(center, "center", (3,))
    h = as_array(half_size, "half_size", (3,))
    if np.any(h <= 0):
        raise ValueError(f"half_size must be positive, got {h.tolist()}")

    def distance(p):
        q = np.abs(p - c) - h
        return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
    return Implicit(distance, albedo)


def _check(shapes):
    for i, s in enumerate(shapes):
        if not isinstance(s, Implicit):
            raise TypeError(f"CSG operand {i} must be a vtex.implicit.Implicit, got {type(s).__name__}")


def union(*shapes: Implicit) -> Implicit:
    """Points inside any of the shapes."""
    _check(shapes)
    return Implicit(lambda p: np.min([s(p) for s in shapes], axis=0), _pick(shapes, lambda d: d.argmin(0)))


def intersection(*shapes: Implicit) -> Implicit:
    """Points inside all of the shapes."""
    _check(shapes)
    return Implicit(lambda p: np.max([s(p) for s in shapes], axis=0), _pick(shapes, lambda d: d.argmax(0)))


def difference(a: Implicit, b: Implicit) -> Implicit:
    """Points inside ``a`` and outside ``b``; the carved faces take the albedo of ``b``."""
    _check((a, b))
    neg_b = Implicit(lambda p: -b(p), b.albedo)
    return intersection(a, neg_b)

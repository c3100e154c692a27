"""Fixtures: seeded randomness and small texels (built once per session)."""

from __future__ import annotations

import numpy as np
import pytest

import vtex
from helpers import SPHERE_CENTER, SPHERE_RADIUS


# -- randomness ---------------------------------------------------------------------------
@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240601)


# -- texels -------------------------------------------------------------------------------
@pytest.fixture(scope="session")
def sphere32() -> vtex.Texel:
    """A sphere of radius 0.35 centred in the texel, 32^3 voxels."""
    return vtex.Texel.from_implicit(vtex.implicit.sphere(SPHERE_CENTER, SPHERE_RADIUS), 32)


@pytest.fixture(scope="session")
def sphere64() -> vtex.Texel:
    """A sphere of radius 0.35 centred in the texel, 64^3 voxels."""
    return vtex.Texel.from_implicit(vtex.implicit.sphere(SPHERE_CENTER, SPHERE_RADIUS), 64)


@pytest.fixture(scope="session")
def carved32() -> vtex.Texel:
    """A sphere with a box carved out of its top (flat faces, edges and a hollow), 32^3."""
    shape = (vtex.implicit.sphere(SPHERE_CENTER, 0.42, albedo=(0.9, 0.4, 0.2))
             - vtex.implicit.box([0.5, 0.45, 0.85], [0.2, 0.25, 0.3], albedo=(0.2, 0.5, 0.9)))
    return vtex.Texel.from_implicit(shape, 32)

"""Sparse bottom-up construction of a texel octree.

The input is a class grid of the finest level: ``0`` and ``1`` mark voxels equal to one of two
constants (empty and full matter, typically), ``2`` marks the voxels given explicitly. A uint8
pyramid of that grid says which nodes are all one constant (homogeneous leaves at once) and
which are mixed; only mixed nodes carry statistics, gathered from their eight children level
by level. Memory therefore follows the surface, not the volume: a 512^3 texel of a closed mesh
costs its class grid (one byte per voxel) plus its surface voxels.

Every inner node holds the filtered values of its children: the density mean, and the
density-weighted means of normal, albedo and SGGX matrix (the plain albedo mean where there is
no matter). A node is a leaf when it holds no matter or when every field varies by at most
``tol`` inside it.
"""

from __future__ import annotations

import os

import numpy as np

from .sggx import ISOTROPIC

# Per-voxel fields, in this order: density, normal (3), albedo (3), SGGX matrix (6:
# S_xx, S_yy, S_zz, S_xy, S_xz, S_yz).
N_FIELDS = 13

# Statistics of a node: the sums of density, of density x normal, density x albedo, albedo and
# density x SGGX; the largest density; the min and max of every field (the collapse test).
_SUMS, _DMAX, _FMIN, _FMAX = slice(0, 16), 16, slice(17, 30), slice(30, 43)
_N_STATS = 43
_CPUS = os.cpu_count() or 1  # (asked once: the call reads /sys)
_ISOTROPIC64 = ISOTROPIC.astype(np.float64)
_CHILD_OFFSETS = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], dtype=np.int64)


def pool(x: np.ndarray, op) -> np.ndarray:
    """Reduce 2x2x2 blocks of a (r, r, r, ...) array with a pairwise ufunc (np.add, np.minimum,
    np.maximum), one axis at a time: elementwise passes, much faster than a strided reduce."""
    for axis in range(3):
        even = x[(slice(None),) * axis + (slice(0, None, 2),)]
        odd = x[(slice(None),) * axis + (slice(1, None, 2),)]
        x = op(even, odd)
    return x


def normalize(v: np.ndarray) -> np.ndarray:
    """Unit vectors along the last axis, zero where the vector is (nearly) zero."""
    n = np.sqrt(np.einsum("...k,...k->...", v, v))[..., None]  # np.linalg.norm is slow on large arrays
    return np.divide(v, n, out=np.zeros_like(v), where=n > 1e-12)


def _voxel_stats(f: np.ndarray, cells: float = 1.0) -> np.ndarray:
    """Statistics of nodes made of `cells` voxels that all hold the fields `f` (m, 13)."""
    d = f[:, :1]
    s = np.empty((len(f), _N_STATS))
    s[:, _SUMS] = cells * np.concatenate([d, d * f[:, 1:4], d * f[:, 4:7], f[:, 4:7], d * f[:, 7:13]], axis=1)
    s[:, _DMAX] = f[:, 0]
    s[:, _FMIN] = s[:, _FMAX] = f
    return s


def _values(s: np.ndarray, cells: float, tol: float):
    """Filtered node values from statistics: (m, 13) fields and the leaf flags."""
    ds = s[:, 0]
    has = ds > 0
    w = np.maximum(ds, 1e-300)[:, None]
    out = np.empty((len(s), N_FIELDS))
    out[:, 0] = ds / cells
    out[:, 1:4] = normalize(s[:, 1:4])
    out[:, 4:7] = np.where(has[:, None], s[:, 4:7] / w, s[:, 7:10] / cells)
    out[:, 7:13] = np.where(has[:, None], s[:, 10:16] / w, ISOTROPIC)  # no matter: no reflectance there
    leaf = (s[:, _DMAX] == 0) | ((s[:, _FMAX] - s[:, _FMIN]).max(axis=1) <= tol)
    return out, leaf


def build(cls: np.ndarray, index: np.ndarray, fields: np.ndarray, constants: np.ndarray, tol: float,
          threads: int | None = None) -> dict:
    """Build the flat octree, in the C++ core (``cpp/octree_build.cpp``): the nodes of
    :func:`build_numpy`, bit for bit, in a fraction of its time.

    Parameters
    ----------
    cls : (n, n, n) uint8
        0 or 1 where a voxel holds exactly ``constants[0]`` or ``constants[1]``, 2 elsewhere.
    index : (m,) int64
        Flat (C order) indices of the class-2 voxels, increasing.
    fields : (m, 13) float
        Their fields (density, normal, albedo, SGGX).
    constants : (2, 13) float
        The fields of classes 0 and 1.
    tol : float
        Largest spread of any field inside a node that still collapses it into a leaf.
    threads : int, optional
        Worker threads (default: all cores); the nodes do not depend on it.

    Returns
    -------
    dict
        Read-only arrays ``child`` (int32), ``density``, ``normal``, ``albedo``, ``sggx``
        (float32) and ``level_of`` (int8), the nodes level by level from the root.
    """
    fields, constants = _checked_fields(fields, constants)
    cls = np.ascontiguousarray(cls, np.uint8)
    if cls.size and cls.max() > 2:  # the core reads classes 0, 1 and 2 only
        raise ValueError(f"voxel classes must be 0, 1 or 2, got {int(cls.max())}")
    from . import _core

    out = _core.octree_build(cls, np.ascontiguousarray(index, np.int64),
                             np.ascontiguousarray(fields.reshape(-1, N_FIELDS)), np.ascontiguousarray(constants),
                             _ISOTROPIC64, float(tol), int(threads or _CPUS))
    for a in out.values():
        a.setflags(write=False)  # a built octree is not edited in place
    return out


def _checked_fields(fields, constants):
    fields, constants = np.asarray(fields, np.float64), np.asarray(constants, np.float64)
    if not np.all(np.isfinite(fields)) or not np.all(np.isfinite(constants)):
        # a NaN spread is never <= tol: a finest voxel would get children past the end
        raise ValueError(f"the texel's fields are not finite at {int(np.count_nonzero(~np.isfinite(fields).all(1)))} "
                         "voxels; densities, normals, albedos and SGGX matrices must be finite")
    return fields, constants


def build_numpy(cls: np.ndarray, index: np.ndarray, fields: np.ndarray, constants: np.ndarray, tol: float) -> dict:
    """Build the flat octree in numpy: the reference that :func:`build` is tested and benchmarked
    against (``tests/test_octree_build.py``, ``tools/bench.py --only prep``).

    Parameters
    ----------
    cls : (n, n, n) uint8
        0 or 1 where a voxel holds exactly ``constants[0]`` or ``constants[1]``, 2 elsewhere.
    index : (m,) int64
        Flat (C order) indices of the class-2 voxels, increasing.
    fields : (m, 13) float
        Their fields (density, normal, albedo, SGGX).
    constants : (2, 13) float
        The fields of classes 0 and 1.
    tol : float
        Largest spread of any field inside a node that still collapses it into a leaf.

    Returns
    -------
    dict of float32/int32/int8 arrays ``child, density, normal, albedo, sggx, level_of``.
    """
    n = cls.shape[0]
    L = int(np.log2(n))
    constants = np.asarray(constants, np.float64)
    # Class pyramid, finest first: a parent is 0 or 1 when all its children are, else 2.
    classes = [cls]
    for _ in range(L):
        lo, hi = pool(classes[-1], np.minimum), pool(classes[-1], np.maximum)
        classes.append(np.where(lo == hi, lo, np.uint8(2)))
    classes = classes[::-1]  # level k (root 0) at index k

    # Bottom-up: statistics of the mixed nodes of each level from their children, keeping only
    # their final values (the statistics of the level below are dropped as soon as used).
    keys, vals, leaves = [None] * (L + 1), [None] * (L + 1), [None] * (L + 1)
    keys[L] = np.asarray(index, np.int64)
    fields, constants = _checked_fields(fields, constants)
    stats = _voxel_stats(fields)
    vals[L], leaves[L] = _values(stats, 1.0, tol)
    leaves[L][:] = True  # finest voxels have no children, whatever their values
    for k in range(L - 1, -1, -1):
        r = 1 << k
        cells_child = float(8 ** (L - k - 1))
        const_stats = _voxel_stats(constants, cells_child)
        keys[k] = np.flatnonzero(classes[k] == 2)
        coords = np.stack(np.unravel_index(keys[k], (r, r, r)), axis=1)
        acc = np.zeros((len(coords), _N_STATS))
        acc[:, _DMAX] = -np.inf
        acc[:, _FMIN], acc[:, _FMAX] = np.inf, -np.inf
        for off in _CHILD_OFFSETS:
            c = 2 * coords + off
            kind = classes[k + 1][c[:, 0], c[:, 1], c[:, 2]]
            child = np.empty((len(c), _N_STATS))
            child[:] = const_stats[np.minimum(kind, 1)]
            mixed = np.flatnonzero(kind == 2)
            flat = np.ravel_multi_index(c[mixed].T, (2 * r,) * 3)
            child[mixed] = stats[np.searchsorted(keys[k + 1], flat)]
            acc[:, _SUMS] += child[:, _SUMS]
            np.maximum(acc[:, _DMAX], child[:, _DMAX], out=acc[:, _DMAX])
            acc[:, _FMIN] = np.minimum(acc[:, _FMIN], child[:, _FMIN])
            acc[:, _FMAX] = np.maximum(acc[:, _FMAX], child[:, _FMAX])
        stats = acc
        vals[k], leaves[k] = _values(stats, float(8 ** (L - k)), tol)
    del stats

    # Top-down: emit the nodes level by level, children of node n at child[n] + (x + 2y + 4z).
    out_child, out_vals, out_level = [], [], []
    coords = np.zeros((1, 3), dtype=np.int64)
    start = 0
    for k in range(L + 1):
        r = 1 << k
        kind = classes[k][coords[:, 0], coords[:, 1], coords[:, 2]]
        v = np.empty((len(coords), N_FIELDS))
        leaf = np.ones(len(coords), bool)
        homogeneous = kind < 2
        cv, _ = _values(_voxel_stats(constants, float(8 ** (L - k))), float(8 ** (L - k)), tol)
        v[homogeneous] = cv[kind[homogeneous]]
        mixed = np.flatnonzero(~homogeneous)
        pos = np.searchsorted(keys[k], np.ravel_multi_index(coords[mixed].T, (r, r, r)))
        v[mixed] = vals[k][pos]
        leaf[mixed] = leaves[k][pos]
        ch = np.full(len(coords), -1, dtype=np.int64)
        inner = np.flatnonzero(~leaf)
        ch[inner] = start + len(coords) + 8 * np.arange(len(inner))
        out_child.append(ch)
        out_vals.append(v)
        out_level.append(np.full(len(coords), k, dtype=np.int8))
        start += len(coords)
        coords = (2 * coords[inner][:, None, :] + _CHILD_OFFSETS[None]).reshape(-1, 3)
        if len(coords) == 0:
            break
    if start >= 2 ** 31:
        raise ValueError(f"the octree would have {start} nodes, more than 32-bit indices hold; lower the resolution")
    V = np.concatenate(out_vals)

    def frozen(a, dt):  # read-only: a built octree is not edited in place
        a = np.ascontiguousarray(a, dtype=dt)
        a.setflags(write=False)
        return a

    return {"child": frozen(np.concatenate(out_child), np.int32), "density": frozen(V[:, 0], np.float32),
            "normal": frozen(V[:, 1:4], np.float32), "albedo": frozen(V[:, 4:7], np.float32),
            "sggx": frozen(V[:, 7:13], np.float32), "level_of": frozen(np.concatenate(out_level), np.int8)}


def constant_fields(density: float, albedo) -> np.ndarray:
    """The 13 fields of a voxel of matter (or none) with no normal and an isotropic SGGX matrix."""
    f = np.zeros(N_FIELDS)
    f[0] = density
    f[4:7] = np.asarray(albedo, np.float32)  # float32 values, so that they compare equal to stored ones
    f[7:13] = ISOTROPIC
    return f


def transmittance_density(child: np.ndarray, level_of: np.ndarray, density: np.ndarray, kappa: float) -> np.ndarray:
    """Densities of the inner nodes that keep their children's mean transmittance, for walks
    that stop above the leaves (LOD, coarse shadow rays).

    The mean density is right for the mass but not for the light: through a node half empty
    and half dense, the mean of ``exp(-kappa rho h)`` over rays is larger than ``exp`` of the mean
    (Jensen), so a coarse node read with its mean density is more opaque than the voxels it
    stands for. Here an inner node of size ``h`` gets ``-ln(T) / (kappa h)``, ``T`` the mean
    transmittance of its twelve axis-aligned columns of two children each (children first, so
    the correction composes down the tree). Leaves keep their density.
    """
    rho = np.asarray(density, np.float64).copy()
    if kappa <= 0 or len(child) == 0:
        return rho.astype(np.float32)
    for k in range(int(level_of.max()) - 1, -1, -1):
        inner = np.flatnonzero((level_of == k) & (child >= 0))
        if len(inner) == 0:
            continue
        r = rho[child[inner][:, None] + np.arange(8)].reshape(-1, 2, 2, 2)  # [z][y][x]: child x + 2y + 4z
        half = 0.5 * kappa * 2.0 ** -k
        depth = half * np.concatenate([(r[:, 0] + r[:, 1]).reshape(-1, 4), (r[:, :, 0] + r[:, :, 1]).reshape(-1, 4),
                                       (r[..., 0] + r[..., 1]).reshape(-1, 4)], axis=1)  # the 12 columns
        least = depth.min(axis=1)  # -ln(mean exp(-depth)) shifted by the least depth, so no column underflows
        rho[inner] = (least - np.log(np.exp(-(depth - least[:, None])).mean(axis=1))) / (2 * half)
    return rho.astype(np.float32)

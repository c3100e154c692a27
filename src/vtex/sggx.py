"""The storage of reflectance ellipsoids: SGGX matrices as six numbers.

A node's reflectance ellipsoid (the paper's section 4) is kept as its SGGX matrix ``S``, the
second moment ``E[n n^T]`` of the normals of the surface inside it: symmetric, positive
semi-definite, of trace 1. Six numbers hold it, in this order::

    S_xx, S_yy, S_zz, S_xy, S_xz, S_yz

:func:`sggx_pack` and :func:`sggx_matrix` convert between that storage and (..., 3, 3)
matrices, :func:`sggx_from_normals` gives the matrix of flat patches, :data:`ISOTROPIC` the
one of no preferred direction, and :func:`is_psd` / :func:`is_sggx` the rules a ``.vtex`` file
keeps.

Examples
--------
>>> import numpy as np
>>> from vtex import sggx
>>> s = sggx.sggx_from_normals(np.array([0.0, 0.0, 1.0]))  # a flat patch facing w
>>> s.tolist(), sggx.sggx_matrix(s)[2, 2].item(), sggx.is_sggx(s)
([0.0, 0.0, 1.0, 0.0, 0.0, 0.0], 1.0, True)
"""

from __future__ import annotations

import numpy as np

__all__ = ["ISOTROPIC", "sggx_from_normals", "sggx_pack", "sggx_matrix", "is_psd", "is_sggx"]

ISOTROPIC = np.array([1 / 3, 1 / 3, 1 / 3, 0, 0, 0], np.float32)  # I/3: no preferred direction


def sggx_from_normals(normal: np.ndarray) -> np.ndarray:
    """SGGX matrices ``n n^T`` of unit normals, ``I/3`` where the normal is zero.

    ``n n^T`` is the SGGX matrix of a flat patch with normal ``n`` (projected area
    ``sigma(w) = |w . n|``): the ellipsoid of the paper's section 4 degenerates into a disc along
    ``n``. Every matrix has trace 1, and means of them keep it.

    Parameters
    ----------
    normal : array_like, shape (..., 3)
        Unit normals; a vector of squared length below 0.5 counts as no normal.

    Returns
    -------
    numpy.ndarray of float32, shape (..., 6)
        The packed matrices (``S_xx, S_yy, S_zz, S_xy, S_xz, S_yz``).

    Examples
    --------
    >>> import numpy as np
    >>> from vtex.sggx import sggx_from_normals
    >>> (3 * sggx_from_normals(np.array([[1.0, 0, 0], [0, 0, 0]]))).round(3).tolist()  # a patch facing u, and none
    [[3.0, 0.0, 0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 1.0, 0.0, 0.0, 0.0]]
    """
    n = np.asarray(normal, np.float32)
    out = np.stack([n[..., 0] ** 2, n[..., 1] ** 2, n[..., 2] ** 2, n[..., 0] * n[..., 1], n[..., 0] * n[..., 2],
                    n[..., 1] * n[..., 2]], -1)
    zero = np.einsum("...k,...k->...", n, n) < 0.5
    out[zero] = ISOTROPIC
    return out


def sggx_pack(m: np.ndarray) -> np.ndarray:
    """The six-number storage of symmetric matrices: the inverse of :func:`sggx_matrix`.

    Parameters
    ----------
    m : array_like, shape (..., 3, 3)
        Symmetric matrices (only the upper triangle is read).

    Returns
    -------
    numpy.ndarray, shape (..., 6)
        ``(m_xx, m_yy, m_zz, m_xy, m_xz, m_yz)``, in the input's dtype.

    Examples
    --------
    >>> import numpy as np
    >>> from vtex.sggx import sggx_pack
    >>> sggx_pack(np.array([[1, 4, 5], [4, 2, 6], [5, 6, 3]])).tolist()
    [1, 2, 3, 4, 5, 6]
    """
    m = np.asarray(m)
    return np.stack([m[..., 0, 0], m[..., 1, 1], m[..., 2, 2], m[..., 0, 1], m[..., 0, 2], m[..., 1, 2]], -1)


def sggx_matrix(s: np.ndarray) -> np.ndarray:
    """Symmetric matrices from their six-number storage.

    Parameters
    ----------
    s : array_like, shape (..., 6)
        ``(S_xx, S_yy, S_zz, S_xy, S_xz, S_yz)``.

    Returns
    -------
    numpy.ndarray, shape (..., 3, 3)
        The symmetric matrices, in the input's dtype.

    Examples
    --------
    >>> import numpy as np
    >>> from vtex.sggx import sggx_matrix
    >>> sggx_matrix(np.array([1, 2, 3, 4, 5, 6])).tolist()
    [[1, 4, 5], [4, 2, 6], [5, 6, 3]]
    """
    s = np.asarray(s)
    m = np.empty(s.shape[:-1] + (3, 3), s.dtype)
    m[..., 0, 0], m[..., 1, 1], m[..., 2, 2] = s[..., 0], s[..., 1], s[..., 2]
    m[..., 0, 1] = m[..., 1, 0] = s[..., 3]
    m[..., 0, 2] = m[..., 2, 0] = s[..., 4]
    m[..., 1, 2] = m[..., 2, 1] = s[..., 5]
    return m


def is_psd(S: np.ndarray) -> bool:
    """Whether stored symmetric matrices are all positive semi-definite.

    Every principal minor must be ``>= 0``, within 1e-5.

    Parameters
    ----------
    S : array_like, shape (..., 6)
        Packed symmetric matrices.

    Returns
    -------
    bool
        True when all are positive semi-definite (and for none).

    Examples
    --------
    >>> from vtex.sggx import is_psd
    >>> is_psd([0.5, 0.5, 0, 0, 0, 0]), is_psd([0.5, 0.5, 0, 0.6, 0, 0])  # xy^2 > xx yy: not
    (True, False)
    """
    S = np.asarray(S).reshape(-1, 6)
    if not len(S):
        return True
    xx, yy, zz, xy, xz, yz = (S[:, i] for i in range(6))  # float32 is enough for entries <= 1
    eps = -1e-5
    minors2 = np.minimum.reduce([xx * yy - xy * xy, xx * zz - xz * xz, yy * zz - yz * yz])
    det = xx * (yy * zz - yz * yz) - xy * (xy * zz - yz * xz) + xz * (xy * yz - yy * xz)
    return bool(S[:, :3].min() >= eps and minors2.min() >= eps and det.min() >= eps)


def is_sggx(S: np.ndarray) -> bool:
    """Whether stored matrices are SGGX matrices as a texel holds them.

    They must be finite, positive semi-definite (:func:`is_psd`) and of trace 1 (within 1e-3).

    Parameters
    ----------
    S : array_like, shape (..., 6)
        Packed symmetric matrices.

    Returns
    -------
    bool
        True when all of them pass.

    Examples
    --------
    >>> from vtex.sggx import ISOTROPIC, is_sggx
    >>> is_sggx(ISOTROPIC), is_sggx(2 * ISOTROPIC)  # I/3, and 2I/3 of trace 2
    (True, False)
    """
    S = np.asarray(S).reshape(-1, 6)
    return bool(np.all(np.isfinite(S)) and is_psd(S) and (not len(S) or np.abs(S[:, :3].sum(1) - 1).max() <= 1e-3))

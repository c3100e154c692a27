"""The ellipsoidal reflectance model in deformed space (Neyret, section 4), in plain numpy.

This module is the readable reference of what the core computes per voxel and ray, and the
oracle its tests compare the core against; it is slow on purpose (one voxel at a time).

A voxel's reflectance ellipsoid is ``x^T Q_o x = 1`` in texel space, with ``Q_o`` proportional
to the voxel's SGGX matrix ``S`` (trace 1; the ellipsoid's projected area along a unit ``w``
is ``pi sqrt(w^T Q w / det Q)``, proportional to SGGX's ``sqrt(w^T S w)``). A flat patch has
``S = n n^T``, a disc with no thickness: :func:`quadric` adds ``eps I`` so that every
ellipsoid has radii (a disc gets a thickness ratio of about ``sqrt(eps)``).

Carried into the scene by the local Jacobian ``J`` (``X = J U`` near the voxel centre), the
ellipsoid is ``Q_s = J^-T Q_o J^-1`` (:func:`scene_quadric`). Seen along ``d`` (unit, towards
the eye), its outline is the ellipse ``Q' = Q - Q d d^T Q / d^T Q d`` in the plane normal to
``d`` (:func:`apparent_ellipse`). Points ``(x, y)`` sampled uniformly over the ellipse lift to
the visible point ``M = x l + y h + z d`` of the ellipsoid, ``z`` the larger root of

    z^2 d^T Q d + 2 z (x d^T Q l + y d^T Q h) + (x^2 l^T Q l + y^2 h^T Q h + 2 x y h^T Q l - 1) = 0,

whose other root gives the visible point over ``(-x, -y)``: half of the ellipse is sampled.
The normal there is ``N = Q M / |Q M|``, and ``Q M = x Q l + y Q h + z Q d``. The voxel's
illumination is the mean of Phong over the samples (:func:`illumination`): the paper's
integral of Phong over the visible normals of the shape, weighted by their apparent area,
written over the apparent ellipse. :func:`illumination_quadrature` computes that integral by
dense quadrature over the ellipsoid's surface, independently.

Occlusion is anisotropic too: a voxel's extinction along a texel-space direction ``w`` is
``kappa rho sigma(w) / sigma_mean`` with ``sigma`` the projected area of its ellipsoid and
``sigma_mean`` the mean of ``sigma`` over all directions, a quarter of the ellipsoid's surface
area (Cauchy; :func:`mean_apparent_area`, through Carlson's ``R_G``). The paper approximates it
by the areas along the three axes, ``pi/3 (r1 r2 + r2 r3 + r1 r3)``
(:func:`mean_apparent_area_paper`). A round voxel keeps ``sigma / sigma_mean = 1``.

The analytic mode (:func:`illumination_sggx`, ``render(shading="sggx")``) reads the same
ellipsoid as an SGGX microflake distribution (Heitz et al. 2015: ``Q_s`` is its matrix ``S``,
up to scale) and replaces the sampling by closed forms:

- Diffuse. Mapping the ellipsoid onto the unit sphere (``M = A u``, ``A = Q^-1/2``) turns the
  integral of ``max(N.L, 0) max(N.d, 0)`` over its surface into
  ``|A^-1 L| |A^-1 d| det A`` times the integral over the sphere of the lobe
  ``(u.L')+ (u.d')+`` (``L' ~ A^-1 L``, ``d' ~ A^-1 d``, unit) weighted by
  ``w(u) = (u^T Q u)^-1/2``. The lobe is projected onto the spherical harmonics of degree
  0 and 2 (a quadratic form ``u^T G u``, from its closed-form second moments,
  :func:`lobe_moments`), and ``w`` integrates against it exactly through the tensor
  ``T = int u u^T w dOmega`` (Carlson's ``R_F`` and ``R_D``, :func:`normal_tensor`). Exact for
  a sphere; what is dropped is the lobe's degree 4 and up.
- Specular. The Blinn lobe ``max(N.H, 0)^r`` is narrow, so its mean over the visible normals
  is ``2 pi / (r + 1)`` times the visible-normal density at ``H``, ``(H.d)+ D(H) / sigma(d)``,
  SGGX's closed form, with ``S`` widened by the lobe itself (``S + b tr(S) I / (r + 2)``,
  ``b = ROUGHNESS``, the width of a Blinn lobe as an added roughness) so that sharp ellipsoids
  keep a finite highlight.
"""

from __future__ import annotations

import numpy as np

from ._checks import as_array, as_vector
from .sggx import sggx_matrix, sggx_pack

__all__ = ["quadric", "scene_quadric", "apparent_area", "apparent_ellipse", "ellipse_samples", "visible_points",
           "illumination", "illumination_quadrature", "radii", "mean_apparent_area", "mean_apparent_area_paper",
           "extinction_ratio", "phong", "lobe_moments", "normal_tensor", "illumination_sggx", "EPS",
           "SAMPLES", "ROUGHNESS", "MEANS", "node_ellipsoids", "texel_ellipsoids"]

EPS = 1e-3      #: ``Q_o = S + EPS trace(S) I``: the thickness floor of flat ellipsoids
SAMPLES = 16    #: default samples per voxel and ray (8 on half the ellipse, each with its mirror)
ROUGHNESS = 1.5  #: the analytic highlight widens ``S`` by ``ROUGHNESS tr(S) / (r + 2)``: a Blinn lobe's width


def quadric(S: np.ndarray, eps: float = EPS) -> np.ndarray:
    """``Q_o`` of a voxel from its SGGX matrix `S`: ``S + eps trace(S) I``.

    Parameters
    ----------
    S : array_like, shape (3, 3)
        The voxel's SGGX matrix (symmetric positive semi-definite).
    eps : float, default EPS
        The thickness floor: a fraction of the trace added to every axis, so that a flat
        (rank-2) ``S`` still gives a closed ellipsoid.

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        ``Q_o``, the ellipsoid ``U^T Q_o U = 1`` in texel space.
    """
    S = np.asarray(S, np.float64)
    return S + eps * np.trace(S) * np.eye(3)


def scene_quadric(Q: np.ndarray, J_inv: np.ndarray) -> np.ndarray:
    """``Q_s = J^-T Q_o J^-1``: the ellipsoid carried into the scene by ``X = J U``.

    Parameters
    ----------
    Q : numpy.ndarray, shape (3, 3)
        The ellipsoid ``Q_o`` in texel space.
    J_inv : numpy.ndarray, shape (3, 3)
        The inverse Jacobian ``J^-1 = dU/dX`` of the deformation at the voxel.

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        ``Q_s``, the same ellipsoid in scene space.
    """
    return J_inv.T @ Q @ J_inv


def apparent_area(Q: np.ndarray, w: np.ndarray) -> float:
    """Area of the ellipsoid's outline seen along the unit `w`: ``pi sqrt(w^T Q w / det Q)``.

    Parameters
    ----------
    Q : numpy.ndarray, shape (3, 3)
        The ellipsoid ``x^T Q x = 1`` (symmetric positive definite, from :func:`quadric`).
    w : array_like, shape (3,)
        The direction of view, normalised here.

    Returns
    -------
    float
        The area of the ellipsoid's orthographic outline, in the units of ``Q``'s length squared.

    Examples
    --------
    >>> import numpy as np
    >>> from vtex import shading
    >>> Q = np.diag([1.0, 1.0, 1 / 0.25 ** 2])  # radii 1, 1, 0.25
    >>> round(shading.apparent_area(Q, [0, 0, 1]) / np.pi, 6), round(shading.apparent_area(Q, [1, 0, 0]) / np.pi, 6)
    (1.0, 0.25)
    """
    w = np.asarray(w, np.float64)
    w = w / np.linalg.norm(w)
    return float(np.pi * np.sqrt(w @ Q @ w / np.linalg.det(Q)))


def apparent_ellipse(Q: np.ndarray, d: np.ndarray):
    """The outline of the ellipsoid seen along `d`: its axes and their eigenvalues.

    Parameters
    ----------
    Q : numpy.ndarray, shape (3, 3)
        The ellipsoid ``x^T Q x = 1`` (symmetric positive definite, from :func:`quadric`).
    d : numpy.ndarray, shape (3,)
        The direction of view, normalised here.

    Returns
    -------
    l : numpy.ndarray, shape (3,)
        The outline's long axis, a unit vector normal to `d` (its largest component positive).
    h : numpy.ndarray, shape (3,)
        The short axis, ``d x l``.
    lam_l : float
        The eigenvalue of ``Q' = Q - Q d d^T Q / d^T Q d`` on `l`: the semi-axis is ``1/sqrt(lam_l)``.
    lam_h : float
        The eigenvalue on `h`, ``>= lam_l``.
    """
    d = d / np.linalg.norm(d)
    Qd = Q @ d
    Qp = Q - np.outer(Qd, Qd) / (d @ Qd)
    # any orthonormal basis (e1, e2) of the plane normal to d, then the 2 x 2 eigenproblem
    a = np.array([1.0, 0, 0]) if abs(d[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(d, a)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d, e1)
    E = np.stack([e1, e2], 1)
    lam, vec = np.linalg.eigh(E.T @ Qp @ E)
    l = E @ vec[:, 0]
    if l[np.argmax(np.abs(l))] < 0:  # a fixed orientation (l, h = d x l, d), as the core's
        l = -l
    return l, np.cross(d, l), float(lam[0]), float(lam[1])


def ellipse_samples(n: int = SAMPLES) -> np.ndarray:
    """Stratified points of the unit half disc (``y >= 0``), uniform in area.

    Radii are ``sqrt((k + 1/2) / m)``, angles by the golden ratio folded onto ``[0, pi)``. Each
    stands for itself and its mirror ``(-x, -y)``.

    Parameters
    ----------
    n : int, default SAMPLES
        Samples of the whole disc; ``n // 2`` (at least 1) are returned.

    Returns
    -------
    numpy.ndarray, shape (n // 2, 2)
        The ``(x, y)`` points.
    """
    m = max(n // 2, 1)
    k = np.arange(m)
    r = np.sqrt((k + 0.5) / m)
    phi = np.pi * ((k * 0.6180339887498949) % 1.0)
    return np.stack([r * np.cos(phi), r * np.sin(phi)], 1)


def visible_points(Q: np.ndarray, d: np.ndarray, n: int = SAMPLES) -> np.ndarray:
    """Visible points ``M`` of the ellipsoid (centre at 0) seen along `d`.

    The points lie over the apparent ellipse's samples (:func:`ellipse_samples`) and their mirrors,
    found by the paper's quadratic in ``z``.

    Parameters
    ----------
    Q : numpy.ndarray, shape (3, 3)
        The ellipsoid ``x^T Q x = 1`` (symmetric positive definite, from :func:`quadric`).
    d : numpy.ndarray, shape (3,)
        The view direction (towards the eye), normalised here.
    n : int, default SAMPLES
        Samples of the outline.

    Returns
    -------
    numpy.ndarray, shape (2 (n // 2), 3)
        The front points, then those over the mirrored samples.
    """
    d = d / np.linalg.norm(d)
    l, h, lam_l, lam_h = apparent_ellipse(Q, d)
    u = ellipse_samples(n)
    x, y = u[:, 0] / np.sqrt(lam_l), u[:, 1] / np.sqrt(lam_h)
    a = d @ Q @ d
    b = x * (d @ Q @ l) + y * (d @ Q @ h)
    c = x * x * (l @ Q @ l) + y * y * (h @ Q @ h) + 2 * x * y * (h @ Q @ l) - 1
    root = np.sqrt(np.maximum(b * b - a * c, 0.0))
    z_front, z_back = (-b + root) / a, (-b - root) / a
    front = x[:, None] * l + y[:, None] * h + z_front[:, None] * d
    mirror = -(x[:, None] * l + y[:, None] * h + z_back[:, None] * d)  # the front point over (-x, -y)
    return np.concatenate([front, mirror])


def phong(N: np.ndarray, d: np.ndarray, L: np.ndarray, shininess: float) -> tuple[np.ndarray, np.ndarray]:
    """Lambert and Blinn-Phong terms per unit normal, zero where the light is behind.

    Lambert is ``max(N.L, 0)`` and the highlight ``max(N.H, 0)^r`` with ``H`` the half vector, both
    zero where ``N.L <= 0`` (the paper's ``1_(vis > 0)``).

    Parameters
    ----------
    N : numpy.ndarray, shape (k, 3)
        Unit normals.
    d : numpy.ndarray, shape (3,)
        The unit view direction (towards the eye).
    L : numpy.ndarray, shape (3,)
        The unit direction towards the light.
    shininess : float
        The exponent ``r``.

    Returns
    -------
    diffuse : numpy.ndarray, shape (k,)
        ``max(N.L, 0)``.
    specular : numpy.ndarray, shape (k,)
        ``max(N.H, 0)^r`` where lit, else 0.
    """
    H = (d + L) / np.linalg.norm(d + L)
    nl = N @ L
    lit = nl > 0
    return np.where(lit, nl, 0.0), np.where(lit, np.maximum(N @ H, 0.0) ** shininess, 0.0)


def illumination(Q: np.ndarray, d: np.ndarray, L: np.ndarray, shininess: float = 32.0, n: int = SAMPLES):
    """Phong ``(diffuse, specular)`` averaged over the visible normals of the ellipsoid `Q`.

    The ellipsoid is seen from `d` and lit from `L` (scene space), sampled by `n` points of its
    outline.

    Parameters
    ----------
    Q : numpy.ndarray, shape (3, 3)
        The ellipsoid ``x^T Q x = 1`` (symmetric positive definite, from :func:`quadric`).
    d : numpy.ndarray, shape (3,)
        The view direction (towards the eye), normalised here.
    L : numpy.ndarray, shape (3,)
        The direction towards the light, normalised here.
    shininess : float, default 32.0
        Phong exponent ``r`` of the highlight.
    n : int, default SAMPLES
        Samples of the outline (:func:`visible_points`).

    Returns
    -------
    diffuse : float
        Mean Lambert term.
    specular : float
        Mean highlight term.

    Examples
    --------
    A flat disc seen and lit along its normal: every visible normal is the disc's (nearly: the
    thickness floor ``EPS`` rounds its rim, which the sharp highlight feels).

    >>> import numpy as np
    >>> from vtex import shading
    >>> up = np.array([0, 0, 1.0])
    >>> [round(x, 3) for x in shading.illumination(shading.quadric(np.diag([0.0, 0, 1])), up, up)]
    [0.998, 0.955]
    >>> [round(x, 3) for x in shading.illumination(shading.quadric(np.diag([0.0, 0, 1]), eps=1e-8), up, up)]
    [1.0, 1.0]
    """
    d, L = d / np.linalg.norm(d), L / np.linalg.norm(L)
    M = visible_points(Q, d, n)
    N = M @ Q  # Q symmetric: rows are (Q M)^T
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    diff, spec = phong(N, d, L, shininess)
    return float(diff.mean()), float(spec.mean())


def illumination_quadrature(Q: np.ndarray, d: np.ndarray, L: np.ndarray, shininess: float = 32.0,
                            n_theta: int = 600, n_phi: int = 1200):
    """The integral of :func:`illumination` by quadrature over the surface.

    ``M = A u`` for ``u`` on the unit sphere (``A = Q^-1/2``), area element ``det A |A^-1 u|
    dOmega``, normal ``~ A^-1 u``, weight ``vis_d = max(N.d, 0)`` (the normal's apparent area),
    midpoint rule in ``(cos theta, phi)``: the reference the sampled and closed forms are tested
    against.

    Parameters
    ----------
    Q : numpy.ndarray, shape (3, 3)
        The ellipsoid ``x^T Q x = 1`` (symmetric positive definite, from :func:`quadric`).
    d : numpy.ndarray, shape (3,)
        The view direction (towards the eye), normalised here.
    L : numpy.ndarray, shape (3,)
        The direction towards the light, normalised here.
    shininess : float, default 32.0
        Phong exponent ``r`` of the highlight.
    n_theta : int, default 600
        Quadrature intervals in ``cos theta``.
    n_phi : int, default 1200
        Quadrature intervals in ``phi``.

    Returns
    -------
    diffuse : float
        Area- and visibility-weighted mean Lambert term.
    specular : float
        The same mean of the highlight term.
    """
    d, L = d / np.linalg.norm(d), L / np.linalg.norm(L)
    lam, V = np.linalg.eigh(Q)
    A_inv = V @ np.diag(np.sqrt(lam)) @ V.T  # Q^(1/2)
    ct = -1 + (np.arange(n_theta) + 0.5) * 2 / n_theta
    ph = (np.arange(n_phi) + 0.5) * 2 * np.pi / n_phi
    st = np.sqrt(1 - ct ** 2)
    u = np.stack([np.outer(st, np.cos(ph)), np.outer(st, np.sin(ph)), np.outer(ct, np.ones(n_phi))], -1).reshape(-1, 3)
    g = u @ A_inv  # A^-T u, A symmetric
    area = np.linalg.norm(g, axis=1) / np.sqrt(np.prod(lam))  # det A |A^-T u|, up to the constant dOmega
    N = g / np.linalg.norm(g, axis=1, keepdims=True)
    w = area * np.maximum(N @ d, 0.0)
    diff, spec = phong(N, d, L, shininess)
    return float((w * diff).sum() / w.sum()), float((w * spec).sum() / w.sum())


def lobe_moments(cos_gamma: float) -> np.ndarray:
    """Second moments ``(m1, m2, m3)`` over the unit sphere of the lobe ``(u.a)+ (u.b)+``.

    In spherical coordinates about the normal, the lobe is ``sin^2(theta) (cos^2(phi) - sin^2(gamma/2))``
    on ``|phi| < h = (pi - gamma) / 2``; the moments are products of an integral in ``theta``
    (4/15 or 16/15) and one in ``phi``.

    ``a`` and ``b`` are unit vectors at the angle ``gamma``; the frame is (bisector of ``a`` and
    ``b``, their difference, their normal), where the moment matrix is diagonal. ``m1 + m2 + m3`` is
    the lobe's integral, ``2/3 (sin gamma + (pi - gamma) cos gamma)``.

    Parameters
    ----------
    cos_gamma : float
        ``a.b``, clipped to ``[-1, 1]``.

    Returns
    -------
    numpy.ndarray, shape (3,)
        ``(m1, m2, m3)``.

    Examples
    --------
    >>> from vtex import shading
    >>> [round(float(m), 6) for m in shading.lobe_moments(1.0)]  # a = b: (u.a)^2 on a hemisphere
    [1.256637, 0.418879, 0.418879]
    """
    c = float(np.clip(cos_gamma, -1.0, 1.0))
    g = np.arccos(c)
    h = (np.pi - g) / 2
    s2 = (1 - c) / 2  # sin^2(gamma / 2)
    sin2h, sin4h = np.sin(g), -np.sin(2 * g)
    phi_c = 3 * h / 4 + sin2h / 2 + sin4h / 16 - s2 * (h + sin2h / 2)   # int cos^2 phi (cos^2 phi - s2)
    phi_s = h / 4 - sin4h / 16 - s2 * (h - sin2h / 2)                  # int sin^2 phi (cos^2 phi - s2)
    phi_0 = h * c + sin2h / 2                                          # int (cos^2 phi - s2)
    return np.array([16 / 15 * phi_c, 16 / 15 * phi_s, 4 / 15 * phi_0])


def normal_tensor(lam) -> np.ndarray:
    """``t_i = int u_i^2 (u^T diag(lam) u)^-1/2 dOmega`` over the unit sphere.

    For positive `lam`: ``2 pi R_F(lam) - 2 pi / 3 lam_i R_D(lam_j, lam_k, lam_i)`` (Carlson's
    symmetric integrals; from ``x^-1/2 = 1/2 int_0^inf (x + s)^-3/2 ds``). Their sum is
    ``int w = 4 pi R_F``.

    Parameters
    ----------
    lam : sequence of float, length 3
        The eigenvalues of a quadric, all positive.

    Returns
    -------
    numpy.ndarray, shape (3,)
        ``(t_1, t_2, t_3)``.

    Examples
    --------
    >>> from vtex import shading
    >>> [round(float(t) * 3 / 4, 6) for t in shading.normal_tensor([1.0, 1, 1])]  # 4 pi / 3 each
    [3.141593, 3.141593, 3.141593]
    """
    from scipy.special import elliprd, elliprf

    x, y, z = (float(v) for v in lam)
    if not min(x, y, z) > 0:
        raise ValueError(f"lam must be three positive eigenvalues of a quadric, got {[x, y, z]}")
    rf = elliprf(x, y, z)
    return 2 * np.pi * rf - 2 * np.pi / 3 * np.array([x * elliprd(y, z, x), y * elliprd(z, x, y), z * elliprd(x, y, z)])


def illumination_sggx(Q: np.ndarray, d: np.ndarray, L: np.ndarray, shininess: float = 32.0,
                      roughness: float = ROUGHNESS) -> tuple[float, float]:
    """Closed-form ``(diffuse, specular)`` of the ellipsoid `Q` seen from `d` and lit from `L`.

    The analytic counterpart of :func:`illumination` (module notes); directions are in scene space.

    Parameters
    ----------
    Q : array_like, shape (3, 3)
        The ellipsoid, symmetric positive definite (from :func:`quadric`).
    d : array_like, shape (3,)
        The view direction (towards the eye), non-zero; normalised here.
    L : array_like, shape (3,)
        The direction towards the light, non-zero; normalised here.
    shininess : float, default 32.0
        Phong exponent ``r`` of the highlight.
    roughness : float, default ROUGHNESS
        Widening of ``S`` for the highlight, ``roughness tr(S) / (r + 2)``: a Blinn lobe's width.

    Returns
    -------
    diffuse : float
        The Lambert term averaged over the visible normals, weighted by apparent area.
    specular : float
        The highlight term.

    Examples
    --------
    A sphere seen and lit from the same side: the mean of ``N.d`` over its visible normals,
    weighted by their apparent area, is 2/3 (the closed form is exact for a sphere).

    >>> import numpy as np
    >>> from vtex import shading
    >>> z = np.array([0, 0, 1.0])
    >>> round(shading.illumination_sggx(np.eye(3), z, z)[0], 12)
    0.666666666667
    """
    d, L = (as_vector(v, name, nonzero=True) for v, name in ((d, "d"), (L, "L")))
    d, L = d / np.linalg.norm(d), L / np.linalg.norm(L)
    Q = as_array(Q, "Q", (3, 3))
    if not np.allclose(Q, Q.T, rtol=1e-9, atol=0):
        raise ValueError(f"Q must be a symmetric 3x3 matrix, got {Q.tolist()}; build it with shading.quadric")
    lam, V = np.linalg.eigh(Q)
    if not lam[0] > 0:
        raise ValueError(f"Q must be positive definite, got eigenvalues {lam.tolist()}; build it with shading.quadric")
    dl, ll = V.T @ d, V.T @ L  # eigen coordinates
    root = np.sqrt(lam)
    Lp, dp = root * ll, root * dl  # A^-1 L, A^-1 d
    a = np.linalg.norm(Lp)
    Lp, dp = Lp / a, dp / np.linalg.norm(dp)
    c = float(Lp @ dp)
    diffuse = 0.0
    if c > -1 + 1e-12:
        m = lobe_moments(c)
        e1 = (Lp + dp) / np.linalg.norm(Lp + dp)
        e2 = Lp - dp
        if e2 @ e2 < 1e-20:  # a = b: the lobe is round about e1, any normal to it will do
            e2 = np.cross(e1, [1.0, 0, 0] if abs(e1[0]) < 0.9 else [0, 1.0, 0])
        e2 /= np.linalg.norm(e2)
        e3 = np.cross(e1, e2)
        g = (15 * m - 3 * m.sum()) / (8 * np.pi)  # the lobe as u^T G u, G = sum g_k e_k e_k^T
        t = normal_tensor(lam)
        diffuse = max(float(a * sum(gk * (t @ e ** 2) for gk, e in zip(g, (e1, e2, e3))) / np.pi), 0.0)
    specular = 0.0
    if np.linalg.norm(d + L) > 1e-12:
        H = V.T @ ((d + L) / np.linalg.norm(d + L))
        lw = lam + roughness * lam.sum() / (shininess + 2)  # S widened by the lobe
        D = 1 / (np.pi * np.sqrt(np.prod(lw)) * np.sum(H ** 2 / lw) ** 2)
        specular = float(2 * np.pi / (shininess + 1) * max(H @ dl, 0.0) * D / np.sqrt(np.sum(lw * dl ** 2)))
    return diffuse, specular


def radii(Q: np.ndarray) -> np.ndarray:
    """Semi-axes ``1 / sqrt(eigenvalues)`` of the ellipsoid ``x^T Q x = 1``, ascending.

    Parameters
    ----------
    Q : numpy.ndarray, shape (3, 3)
        The ellipsoid ``x^T Q x = 1`` (symmetric positive definite, from :func:`quadric`).

    Returns
    -------
    numpy.ndarray, shape (3,)
        The semi-axes, smallest first.
    """
    return np.sort(1 / np.sqrt(np.linalg.eigvalsh(Q)))


def mean_apparent_area(Q: np.ndarray) -> float:
    """Mean of the projected area over all directions: a quarter of the surface area.

    By Cauchy's formula: ``pi a b c R_G(a^-2, b^-2, c^-2)`` with Carlson's symmetric integral ``R_G``.

    Parameters
    ----------
    Q : numpy.ndarray, shape (3, 3)
        The ellipsoid ``x^T Q x = 1`` (symmetric positive definite, from :func:`quadric`).

    Returns
    -------
    float
        The mean outline area.

    Examples
    --------
    >>> import numpy as np
    >>> from vtex import shading
    >>> round(shading.mean_apparent_area(np.eye(3)) / np.pi, 9)  # a unit sphere: pi
    1.0
    """
    from scipy.special import elliprg

    a, b, c = radii(Q)
    return float(np.pi * a * b * c * elliprg(a ** -2, b ** -2, c ** -2))


def mean_apparent_area_paper(Q: np.ndarray) -> float:
    """The paper's approximation from the areas along the three axes, ``pi/3 (r1 r2 + r2 r3 + r1 r3)``.

    Parameters
    ----------
    Q : numpy.ndarray, shape (3, 3)
        The ellipsoid ``x^T Q x = 1`` (symmetric positive definite, from :func:`quadric`).

    Returns
    -------
    float
        ``pi/3 (r1 r2 + r2 r3 + r1 r3)`` of the semi-axes.
    """
    a, b, c = radii(Q)
    return float(np.pi / 3 * (a * b + b * c + a * c))


def extinction_ratio(S: np.ndarray, w: np.ndarray, exact: bool = True, eps: float = EPS) -> float:
    """``sigma(w) / sigma_mean`` of a voxel with SGGX matrix `S` along the texel-space `w`.

    It is the factor on ``kappa rho`` (1 for a round voxel).

    Parameters
    ----------
    S : array_like, shape (3, 3)
        The voxel's SGGX matrix.
    w : array_like, shape (3,)
        The direction, in texel space (normalised here).
    exact : bool, default True
        Divide by Cauchy's mean area (:func:`mean_apparent_area`); False: by the paper's
        approximation (:func:`mean_apparent_area_paper`).
    eps : float, default EPS
        The thickness floor of :func:`quadric`.

    Returns
    -------
    float
        The ratio of the apparent area along `w` to the mean apparent area.
    """
    Q = quadric(S, eps)
    return apparent_area(Q, w) / (mean_apparent_area(Q) if exact else mean_apparent_area_paper(Q))


MEANS = ("exact", "paper")


def node_ellipsoids(S: np.ndarray, mean: str = "exact", eps: float = EPS) -> np.ndarray:
    """The packed matrices ``P`` (xx, yy, zz, xy, xz, yz) that the core reads per node.

    ``P`` is ``Q_o`` scaled so that ``sqrt(w^T P w)`` is ``sigma(w) / sigma_mean`` for a unit `w`.
    Vectorised form of :func:`extinction_ratio` (tested against it); a node with an empty ``S``
    (zero trace) is shaded as round.

    Parameters
    ----------
    S : array_like, shape (M, 6)
        Packed SGGX matrices, one per node.
    mean : {"exact", "paper"}, default "exact"
        ``"exact"`` divides by Cauchy's mean area, ``"paper"`` by the paper's approximation.
    eps : float, default EPS
        The thickness floor of :func:`quadric`.

    Returns
    -------
    numpy.ndarray of float32, shape (M, 6)
        The packed ``P``.
    """
    from scipy.special import elliprg

    if mean not in MEANS:
        raise ValueError(f"mean must be one of {MEANS}, got {mean!r}")
    S = sggx_matrix(np.asarray(S, np.float64))
    tr = np.trace(S, axis1=-2, axis2=-1)
    tr = np.where(tr > 0, tr, 1.0)  # an empty node: shaded as round
    Q = np.where(np.trace(S, axis1=-2, axis2=-1)[..., None, None] > 0, S, np.eye(3) / 3) + \
        (eps * tr)[..., None, None] * np.eye(3)
    Q /= tr[..., None, None]  # scale-free: keeps the numbers near 1
    lam = np.linalg.eigvalsh(Q)
    a, b, c = (1 / np.sqrt(lam)).T
    det = np.prod(lam, axis=-1)
    if mean == "exact":
        m = np.pi * a * b * c * elliprg(lam[:, 0], lam[:, 1], lam[:, 2])
    else:
        m = np.pi / 3 * (a * b + b * c + a * c)
    P = Q * (np.pi ** 2 / (det * m ** 2))[:, None, None]
    return sggx_pack(P).astype(np.float32)


def texel_ellipsoids(texel, mean: str = "exact") -> np.ndarray:
    """:func:`node_ellipsoids` of a texel's nodes, computed once per texel and `mean`.

    Texels are immutable: the result is kept on the texel.

    Parameters
    ----------
    texel : Texel
        The texel whose ``sggx`` is read.
    mean : {"exact", "paper"}, default "exact"
        As in :func:`node_ellipsoids`.

    Returns
    -------
    numpy.ndarray of float32, shape (M, 6)
        One packed matrix per octree node.
    """
    cache = texel.__dict__.setdefault("_node_ellipsoids", {})
    if mean not in cache:
        cache[mean] = node_ellipsoids(texel.sggx, mean)
    return cache[mean]

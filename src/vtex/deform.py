"""Deformations of texel space: the maps ``T`` that carry a texel's unit cube into the scene.

Every deformation maps texel coordinates ``U = (u, v, w)`` in the unit cube (``w`` is the
height above the base surface) to scene points ``X = T(U)``. The maps are evaluated in the
C++ core, vectorised over ``(N, 3)`` arrays:

- :meth:`Deformation.forward` gives ``T(U)``;
- :meth:`Deformation.jacobian` gives ``J = dT/dU`` as ``(N, 3, 3)`` (column ``c`` is ``dT/dU_c``);
- :meth:`Deformation.inverse` inverts ``T`` by Newton's method, the paper's ``invT``
  (section 2): warm start, ``U`` clipped to the cell so that the iteration cannot run away,
  step halving when the residual grows, and the number of evaluations spent per point.

Kinds: :class:`Affine`, :class:`Trilinear` (8 corners), :class:`Tricubic` (4x4x4 Bezier
control points), :class:`Prism` (a triangle and its offsets, read through UVs) and Barr's
:class:`Twist`, :class:`Bend` and :class:`Taper`. Barr's maps and
the affine map also have a closed-form inverse, :meth:`Deformation.exact_inverse`, which is
what the Newton inverse is tested against.

A deformation must be bijective on its cell: :meth:`Deformation.min_det` samples ``det J`` and
:func:`folded_cells` reports, by index, the cells where ``det J <= 0`` (on :func:`fold_lattice`).
:func:`curved_faces` says which cells are not held by their corners.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

from . import _core
from ._checks import as_array, as_int, as_number, as_points, as_real

__all__ = ["Deformation", "Affine", "Trilinear", "Tricubic", "Prism", "Twist", "Bend", "Taper",
           "InverseResult", "folded_cells", "curved_faces", "fold_lattice", "check_cell_size"]


class InverseResult(NamedTuple):
    """What :meth:`Deformation.inverse` returns.

    Parameters
    ----------
    U : numpy.ndarray, shape (N, 3)
        Texel coordinates found for the scene points.
    iterations : numpy.ndarray of int32, shape (N,)
        Evaluations of ``T``/``J`` spent per point (one per Newton step, plus halvings).
    converged : numpy.ndarray of bool, shape (N,)
        Whether the Newton step fell below ``tol`` within ``max_iter`` steps.
    """

    U: np.ndarray           #: (N, 3) texel coordinates
    iterations: np.ndarray  #: (N,) evaluations of T/J spent per point (one per Newton step, plus halvings)
    converged: np.ndarray   #: (N,) bool: the Newton step fell below `tol`


class Deformation:
    """Base class: a map from the unit cube of texel space into scene space.

    A deformation is a base map ``f`` followed by a placement ``X = A f(U) + b``; the
    parameters are one flat block shared with the core. Instances are immutable.

    Parameters
    ----------
    params : array_like of float, shape (P,)
        The flat parameter block: the placement ``A`` (9 values, row-major) and ``b`` (3), then the
        kind's own values; ``P`` is the kind's parameter count. Subclasses build it from their own
        arguments; it must be finite and ``A`` non-singular.
    """

    kind: "_core.Kind | None" = None  # each subclass names its own

    def __init__(self, params: np.ndarray):
        params = np.ascontiguousarray(params, dtype=np.float64)
        if params.shape != (_core.param_count(self.kind),):
            raise ValueError(f"{type(self).__name__} takes {_core.param_count(self.kind)} parameters, "
                             f"got shape {params.shape}")
        if not np.all(np.isfinite(params)):
            raise ValueError(f"{type(self).__name__}: control points and parameters must be finite, "
                             f"got {np.count_nonzero(~np.isfinite(params))} non-finite values")
        if abs(np.linalg.det(params[:9].reshape(3, 3))) < 1e-300:
            raise ValueError(f"{type(self).__name__}: the placement matrix is singular")
        params.setflags(write=False)
        self._params = params

    # -- the parameter block ------------------------------------------------------------
    @property
    def params(self) -> np.ndarray:
        """The flat parameter block passed to the core (read-only)."""
        return self._params

    @property
    def placement(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A, b)`` of the placement ``X = A f(U) + b``."""
        return self._params[:9].reshape(3, 3).copy(), self._params[9:12].copy()

    @staticmethod
    def _block(A, b, extra) -> np.ndarray:
        A = np.eye(3) if A is None else as_array(A, "matrix", (3, 3))
        b = np.zeros(3) if b is None else as_array(b, "offset", (3,))
        return np.concatenate([A.ravel(), b, np.asarray(extra, dtype=np.float64).ravel()])

    # -- evaluation -----------------------------------------------------------------------
    def forward(self, U) -> np.ndarray:
        """Scene points ``T(U)``.

        Parameters
        ----------
        U : array_like, shape (N, 3)
            Texel coordinates.

        Returns
        -------
        numpy.ndarray, shape (N, 3)
            The scene points ``X = T(U)``.

        Examples
        --------
        >>> import numpy as np, vtex
        >>> vtex.deform.Twist(rate=np.pi).forward([[1.0, 0.5, 1.0]]).round(6)
        array([[0. , 0.5, 1. ]])
        """
        U = as_points(U, "U")
        X = np.empty_like(U)
        _core.forward(self.kind, self._params, U, X)
        return X

    def jacobian(self, U) -> np.ndarray:
        """Jacobians ``J = dT/dU`` at ``U``; column ``c`` is ``dT/dU_c``.

        Parameters
        ----------
        U : array_like, shape (N, 3)
            Texel coordinates ``(u, v, w)``; one point may be given as shape (3,).

        Returns
        -------
        numpy.ndarray, shape (N, 3, 3)
            ``J[n, :, c]`` is the derivative of ``T`` along ``U_c`` at point ``n``, in scene units per
            texel unit.
        """
        U = as_points(U, "U")
        J = np.empty((U.shape[0], 3, 3))
        _core.jacobian(self.kind, self._params, U, J)
        return J

    def inverse(self, X, U0=None, tol: float = 1e-10, max_iter: int = 50) -> InverseResult:
        """Texel coordinates ``U`` with ``T(U) = X``, by the paper's Newton ``invT``.

        Parameters
        ----------
        X : array_like, shape (N, 3)
            Scene points.
        U0 : array_like, shape (N, 3), optional
            Warm starts (the last ``U`` of the same ray, say); the cell's centre by default.
        tol : float
            Convergence threshold on the Newton step, in texel units.
        max_iter : int
            Newton steps at most.

        Returns
        -------
        InverseResult
            ``(U, iterations, converged)``. Points outside the cell (beyond a margin of 0.25)
            do not converge; their ``U`` is clipped to the margin.

        Examples
        --------
        >>> import vtex
        >>> T = vtex.deform.Taper(rate=0.5)
        >>> U, iterations, converged = T.inverse(T.forward([[0.2, 0.3, 0.9]]))
        >>> U.round(9), bool(converged[0])
        (array([[0.2, 0.3, 0.9]]), True)
        """
        X = as_points(X, "X")
        U0 = np.tile(self.centre, (len(X), 1)) if U0 is None else as_points(U0, "U0")
        if U0.shape != X.shape:
            raise ValueError(f"U0 must have the shape of X {X.shape}, got {U0.shape}")
        tol = as_number(tol, "tol", low=0, low_open=True)
        max_iter = as_int(max_iter, "max_iter", 1, 10_000)
        U = np.empty_like(X)
        iterations = np.empty(X.shape[0], dtype=np.int32)
        converged = np.empty(X.shape[0], dtype=bool)
        _core.inverse(self.kind, self._params, X, U0, tol, max_iter, U, iterations, converged)
        return InverseResult(U, iterations, converged)

    def exact_inverse(self, X) -> np.ndarray:
        """Closed-form inverse (affine and Barr kinds only): the oracle for :meth:`inverse`.

        Parameters
        ----------
        X : array_like, shape (N, 3)
            Scene points.

        Returns
        -------
        numpy.ndarray, shape (N, 3)
            Texel coordinates ``U`` with ``T(U) = X``.

        Raises
        ------
        NotImplementedError
            For kinds without a closed form (trilinear, tricubic, prism): use :meth:`inverse`.
        """
        X = as_points(X, "X")
        U = np.empty_like(X)
        try:
            _core.exact_inverse(self.kind, self._params, X, U)
        except ValueError as exc:
            raise NotImplementedError(f"{type(self).__name__} has no closed-form inverse; use inverse()") from exc
        return U

    @property
    def centre(self) -> np.ndarray:
        """A point well inside the cell, in ``U`` (Newton's default start)."""
        return np.full(3, 0.5)

    # -- bijectivity --------------------------------------------------------------------------
    def min_det(self, samples: int = 8) -> tuple[float, np.ndarray]:
        """Smallest ``det J`` over a lattice of the cell, and where it occurs.

        Parameters
        ----------
        samples : int, default 8
            Lattice intervals per axis, 1 to 256: ``(samples + 1)^3`` points (see :func:`fold_lattice`).

        Returns
        -------
        min_det : float
            The smallest Jacobian determinant found (``<= 0``: the cell folds or is mirrored).
        where : numpy.ndarray, shape (3,)
            The texel coordinates ``U`` of that lattice point.
        """
        samples = as_int(samples, "samples", 1, 256)
        d, where = _core.min_det(self.kind, self._params, samples)
        return float(d), np.array(where)

    def is_bijective(self, samples: int = 8) -> bool:
        """True when ``det J > 0`` at every lattice point (no fold, no mirror).

        Parameters
        ----------
        samples : int, default 8
            Lattice intervals per axis, as in :meth:`min_det`.

        Returns
        -------
        bool
            Whether :meth:`min_det` is positive.
        """
        return self.min_det(samples)[0] > 0

    # -- placement ----------------------------------------------------------------------------
    def transformed(self, matrix=None, offset=None) -> "Deformation":
        """The same deformation followed by ``X -> matrix X + offset`` (a rigid motion, say).

        Parameters
        ----------
        matrix : array_like, shape (3, 3), optional
            Linear part applied after the deformation; the identity by default.
        offset : array_like, shape (3,), optional
            Translation applied last, in scene units; zero by default.

        Returns
        -------
        Deformation
            A new deformation of the same kind whose placement is ``(matrix A, matrix b + offset)``.
        """
        M = np.eye(3) if matrix is None else as_array(matrix, "matrix", (3, 3))
        t = np.zeros(3) if offset is None else as_array(offset, "offset", (3,))
        A, b = self.placement
        p = self._params.copy()
        p[:9] = (M @ A).ravel()
        p[9:12] = M @ b + t
        out = object.__new__(type(self))
        Deformation.__init__(out, p)
        return out

    def __repr__(self) -> str:
        return f"vtex.deform.{type(self).__name__}({_core.param_count(self.kind)} parameters)"


class Affine(Deformation):
    """``X = matrix U + offset``.

    Parameters
    ----------
    matrix : array_like, shape (3, 3), optional
        The linear map; the identity by default. It must be non-singular.
    offset : array_like, shape (3,), optional
        The image of ``U = 0``, in scene units; zero by default.

    Examples
    --------
    >>> import vtex
    >>> vtex.deform.Affine.box([0, 0, 0], [2, 2, 1]).forward([[1, 1, 1]])
    array([[2., 2., 1.]])
    """

    kind = _core.Kind.Affine

    def __init__(self, matrix=None, offset=None):
        super().__init__(self._block(matrix, offset, []))

    @classmethod
    def box(cls, origin, size) -> "Affine":
        """The unit cube scaled to ``size`` and moved to ``origin`` (its lower corner).

        Parameters
        ----------
        origin : array_like, shape (3,)
            The box's lower corner, the image of ``U = (0, 0, 0)``.
        size : array_like, shape (3,)
            Its positive edge lengths along x, y, z.

        Returns
        -------
        Affine
            ``X = diag(size) U + origin``.
        """
        size = as_array(size, "size", (3,))
        if np.any(size <= 0):
            raise ValueError(f"size must be positive, got {size.tolist()}")
        return cls(np.diag(size), as_array(origin, "origin", (3,)))


def _lattice(points, m: int, name: str) -> np.ndarray:
    """Control points of an m x m x m lattice as (m^3, 3) in the order ``i + m j + m^2 k``,
    from that layout or from (m, m, m, 3) indexed ``[i, j, k]`` (``i`` along ``u``)."""
    c = as_real(points, name)
    if c.shape == (m, m, m, 3):
        c = c.transpose(2, 1, 0, 3).reshape(m ** 3, 3)
    return as_array(c, name, (m ** 3, 3))


class Trilinear(Deformation):
    """Trilinear interpolation of 8 corners.

    Parameters
    ----------
    corners : array_like, shape (2, 2, 2, 3) or (8, 3)
        The corners ``T(a, b, c)`` for ``a, b, c`` in {0, 1}: indexed ``[a, b, c]`` (``a`` along
        ``u``), or flat in the order ``a + 2 b + 4 c``.

    Examples
    --------
    >>> import vtex
    >>> T = vtex.deform.Trilinear.box([0, 0, 0], [1, 1, 1])
    >>> T.forward([[0.25, 0.5, 0.75]])
    array([[0.25, 0.5 , 0.75]])
    """

    kind = _core.Kind.Trilinear

    def __init__(self, corners):
        super().__init__(self._block(None, None, _lattice(corners, 2, "corners")))

    @property
    def corners(self) -> np.ndarray:
        """(8, 3) corners in the order ``a + 2 b + 4 c``."""
        return self._params[12:].reshape(8, 3).copy()

    @classmethod
    def box(cls, origin, size) -> "Trilinear":
        """An axis-aligned box as a trilinear cell (the identity map for a unit box at 0).

        Parameters
        ----------
        origin : array_like, shape (3,)
            The box's lower corner.
        size : array_like, shape (3,)
            Its positive edge lengths along x, y, z.

        Returns
        -------
        Trilinear
            The cell whose corners are ``origin + (a, b, c) * size``.
        """
        size = as_array(size, "size", (3,))
        if np.any(size <= 0):
            raise ValueError(f"size must be positive, got {size.tolist()}")
        g = np.array([[a, b, c] for c in (0, 1) for b in (0, 1) for a in (0, 1)], dtype=np.float64)
        return cls(as_array(origin, "origin", (3,)) + g * size)


class Tricubic(Deformation):
    """Tensor-product cubic map with 4x4x4 Bezier control points.

    Parameters
    ----------
    control : array_like, shape (4, 4, 4, 3) or (64, 3)
        Bezier control points in scene coordinates: indexed ``[i, j, k]`` (``i`` along ``u``), or
        flat in the order ``i + 4 j + 16 k``.
    """

    kind = _core.Kind.Tricubic

    def __init__(self, control):
        super().__init__(self._block(None, None, _lattice(control, 4, "control")))

    @property
    def control(self) -> np.ndarray:
        """(64, 3) control points in the order ``i + 4 j + 16 k``."""
        return self._params[12:].reshape(64, 3).copy()

    @classmethod
    def from_deformation(cls, T: Deformation) -> "Tricubic":
        """A tricubic cell whose control points are ``T(i/3, j/3, k/3)``.

        Exact for trilinear and affine ``T`` (degree elevation of a multilinear map), an interpolating
        approximation otherwise.

        Parameters
        ----------
        T : Deformation
            The deformation to sample.

        Returns
        -------
        Tricubic
            The cell with the 64 sampled control points.
        """
        g = np.arange(4) / 3
        U = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).transpose(2, 1, 0, 3).reshape(64, 3)
        return cls(T.forward(U))


class Prism(Deformation):
    """A prism over a triangle: ``X = sum_k lambda_k (P_k + w H_k)``.

    ``U = (u, v, w)`` is texel space: ``(u, v)`` ranges over the triangle's texel coordinates
    `uvs` (texel space is periodic, so they may leave ``[0, 1]^2``: a large triangle shows
    several tiles), ``lambda_k(u, v)`` are the barycentric weights of that UV triangle and
    ``w`` the height. The map is affine in ``(u, v)`` at each height, so every side is a
    bilinear patch and the ends are flat triangles: the shell's boundary is intersected exactly.

    Parameters
    ----------
    vertices : (3, 3) array
        Base triangle ``P_k``, counter-clockwise seen from its outside (the side `offsets` point to).
    offsets : (3, 3) array
        ``H_k``: the top of the prism is ``P_k + H_k``.
    uvs : (3, 2) array
        Texel coordinates of the three corners, counter-clockwise too (positive area).

    Examples
    --------
    >>> import numpy as np, vtex
    >>> P = vtex.deform.Prism([[0, 0, 0], [2, 0, 0], [0, 2, 0]], [[0, 0, 1]] * 3, [[0, 0], [2, 0], [0, 2]])
    >>> P.forward([[0.5, 0.5, 0.5]])  # texel coordinates are scene x, y here
    array([[0.5, 0.5, 0.5]])
    """

    kind = _core.Kind.Prism

    def __init__(self, vertices, offsets, uvs):
        P = as_array(vertices, "vertices", (3, 3))
        H = as_array(offsets, "offsets", (3, 3))
        T = as_array(uvs, "uvs", (3, 2))
        e1, e2 = T[1] - T[0], T[2] - T[0]
        area = e1[0] * e2[1] - e1[1] * e2[0]
        if not area > 1e-14 * (e1 @ e1 + e2 @ e2):
            raise ValueError(f"uvs must form a counter-clockwise triangle of positive area, got signed area "
                             f"{area / 2:.3g}: flip two corners, or give the triangle UVs of its own")
        super().__init__(self._block(None, None, np.concatenate([P.ravel(), H.ravel(), T.ravel()])))

    @property
    def vertices(self) -> np.ndarray:
        """(3, 3) base triangle."""
        return self._params[12:21].reshape(3, 3).copy()

    @property
    def offsets(self) -> np.ndarray:
        """(3, 3) offsets of the top from the base."""
        return self._params[21:30].reshape(3, 3).copy()

    @property
    def uvs(self) -> np.ndarray:
        """(3, 2) texel coordinates of the corners."""
        return self._params[30:36].reshape(3, 2).copy()

    @property
    def centre(self) -> np.ndarray:
        """The centre of the UV triangle at half height, in ``U`` (Newton's default start)."""
        return np.array([*self.uvs.mean(0), 0.5])

    def texel_coordinates(self, weights, w) -> np.ndarray:
        """``U`` at barycentric `weights` (N, 3) of the triangle and heights `w` (N,).

        Parameters
        ----------
        weights : array_like, shape (N, 3)
            Barycentric weights of the UV triangle's corners (each row summing to 1).
        w : float or array_like, shape (N,)
            Heights in ``[0, 1]``, one for all points or one per point.

        Returns
        -------
        numpy.ndarray, shape (N, 3)
            ``(weights @ uvs, w)``: the texel coordinates of those points.
        """
        weights = as_array(weights, "weights", (-1, 3))
        return np.column_stack([weights @ self.uvs, np.broadcast_to(np.asarray(w, np.float64), len(weights))])


class Twist(Deformation):
    """Barr's twist about the ``w`` axis: the slice at height ``w`` turns by ``rate * w``.

    Parameters
    ----------
    rate : float
        Radians per unit of ``w``.
    center : (float, float), default (0.5, 0.5)
        The axis, in ``(u, v)``.
    matrix : array_like, shape (3, 3), optional
        Linear part of the placement applied after the twist; the identity by default.
    offset : array_like, shape (3,), optional
        Translation of the placement, in scene units; zero by default.
    """

    kind = _core.Kind.Twist

    def __init__(self, rate: float, center=(0.5, 0.5), matrix=None, offset=None):
        rate = as_number(rate, "rate")
        super().__init__(self._block(matrix, offset, [*as_array(center, "center", (2,)), rate]))


class Bend(Deformation):
    """Barr's bend: the ``w`` axis bends towards ``+u`` with curvature ``curvature``.

    The bend acts over ``[wmin, wmax]``, about the line ``u = u0, w = w0``; outside the range the
    cell moves rigidly.

    Folds where ``curvature * (u - u0) >= 1`` (the bend radius is smaller than the cell).

    Parameters
    ----------
    curvature : float
        Curvature of the bent axis, in radians per unit of ``w`` (1 / radius); ``curvature *
        (wmax - wmin)`` must stay below pi.
    u0 : float, default 0.5
        The ``u`` of the line the cell bends about.
    w0 : float, default 0.0
        The ``w`` of that line.
    wmin : float, default 0.0
        Height where the bend starts.
    wmax : float, default 1.0
        Height where it ends; above ``wmin``.
    matrix : array_like, shape (3, 3), optional
        Linear part of the placement applied after the bend; the identity by default.
    offset : array_like, shape (3,), optional
        Translation of the placement, in scene units; zero by default.
    """

    kind = _core.Kind.Bend

    def __init__(self, curvature: float, u0: float = 0.5, w0: float = 0.0, wmin: float = 0.0,
                 wmax: float = 1.0, matrix=None, offset=None):
        k = as_number(curvature, "curvature")
        wmin, wmax = as_number(wmin, "wmin"), as_number(wmax, "wmax")
        if not wmin < wmax:
            raise ValueError(f"wmin must be below wmax, got wmin={wmin}, wmax={wmax}")
        if abs(k) * (wmax - wmin) >= np.pi:
            raise ValueError(f"curvature * (wmax - wmin) must stay below pi (a bend of half a turn), "
                             f"got {abs(k) * (wmax - wmin):.3f}")
        extra = [as_number(u0, "u0"), as_number(w0, "w0"), k, wmin, wmax]
        super().__init__(self._block(matrix, offset, extra))


class Taper(Deformation):
    """Barr's taper along ``w``: ``(u, v)`` scaled by ``1 + rate * w`` about ``center``.

    Parameters
    ----------
    rate : float
        Relative growth of the slice per unit of ``w``; above -1 (the top would shrink to a point).
    center : (float, float), default (0.5, 0.5)
        The ``(u, v)`` the slices are scaled about.
    matrix : array_like, shape (3, 3), optional
        Linear part of the placement applied after the taper; the identity by default.
    offset : array_like, shape (3,), optional
        Translation of the placement, in scene units; zero by default.
    """

    kind = _core.Kind.Taper

    def __init__(self, rate: float, center=(0.5, 0.5), matrix=None, offset=None):
        rate = as_number(rate, "rate")
        if rate <= -1:
            raise ValueError(f"rate must be > -1 (the cell would shrink to a point), got {rate}")
        super().__init__(self._block(matrix, offset, [*as_array(center, "center", (2,)), rate]))


def check_cell_size(T: Deformation, label: str) -> None:
    """Refuse a cell too small, thin or large for its ``det J`` to be computed.

    ``det J`` is about the product of the Jacobian's column sizes: it would underflow to 0 (read as
    a fold) or overflow.

    Parameters
    ----------
    T : Deformation
        The cell.
    label : str
        How the error names the cell (``"cell 3"``, say).

    Raises
    ------
    ValueError
        When the product of the column sizes at the cell's centre is below 1e-300 or above 1e300.
    """
    sizes = np.max(np.abs(T.jacobian([T.centre])[0]), axis=0)  # per column: no squares to underflow
    if not np.all(sizes > 0):  # a flat cell: the fold check reports it
        return
    volume = float(np.sum(np.log10(sizes)))
    if not -300 <= volume <= 300:
        small = volume < -300
        raise ValueError(f"{label} is {' x '.join(f'{x:.3g}' for x in sizes)} across (dT/du, dT/dv, dT/dw): det J, "
                         f"about their product, {'underflows' if small else 'overflows'} and folds cannot be told; "
                         f"scale the scene {'up' if small else 'down'}")


def folded_cells(deformations: Sequence[Deformation], samples: int = 8) -> list[tuple[int, float]]:
    """Cells whose Jacobian determinant is ``<= 0`` somewhere on a sampling lattice.

    Parameters
    ----------
    deformations : sequence of Deformation
        The cells.
    samples : int, default 8
        Lattice intervals per axis, as in :meth:`Deformation.min_det`.

    Returns
    -------
    list of (index, min_det)
        Empty when every cell is bijective.

    Examples
    --------
    >>> import vtex
    >>> corners = vtex.deform.Trilinear.box([0, 0, 0], [1, 1, 1]).corners
    >>> corners[7] = [-1.0, -1.0, -1.0]  # pull the top corner through the cell
    >>> [i for i, _ in vtex.deform.folded_cells([vtex.deform.Affine(), vtex.deform.Trilinear(corners)])]
    [1]
    """
    out = []
    for i, T in enumerate(deformations):
        if not isinstance(T, Deformation):
            raise TypeError(f"deformations[{i}] must be a vtex.deform.Deformation, got {type(T).__name__}")
        check_cell_size(T, f"cell {i}")
        d, _ = T.min_det(samples)
        if not d > 0:
            out.append((i, d))
    return out


def curved_faces(T: Deformation) -> bool:
    """Whether `T`'s cell bulges beyond what its corners make: tricubic and Barr's cells.

    Affine, trilinear and prism cells are the (tri)linear blend of their corners, so the corners'
    hull holds them and VTK's linear hexahedra and wedges of the corners draw them exactly.

    Parameters
    ----------
    T : Deformation
        The cell.

    Returns
    -------
    bool
        True for kinds other than :class:`Affine`, :class:`Trilinear` and :class:`Prism`.

    Examples
    --------
    >>> import vtex
    >>> vtex.deform.curved_faces(vtex.deform.Twist(1.0)), vtex.deform.curved_faces(vtex.deform.Affine())
    (True, False)
    """
    return not isinstance(T, (Affine, Trilinear, Prism))


def fold_lattice(samples: int, T: Deformation | None = None) -> np.ndarray:
    """Texel coordinates where the fold check samples ``det J``.

    The points are those of :meth:`Deformation.min_det`, as the core places them: the
    ``(samples + 1)^3`` points ``i / samples`` of the unit cube, ``i`` fastest (index
    ``i + (n+1)(j + (n+1)k)``); for a prism `T`, the points ``(i, j) / samples`` (``i + j <=
    samples``, ``i`` fastest) of its triangle, weights ``(1 - p - q, p, q)``, at ``samples + 1``
    heights, heights slowest.

    Parameters
    ----------
    samples : int
        Lattice intervals per axis, at least 1.
    T : Deformation, optional
        The cell; only a :class:`Prism` changes the lattice.

    Returns
    -------
    numpy.ndarray, shape (M, 3)
        The texel coordinates, ``M = (samples + 1)^3`` (a prism: ``(samples + 1)^2 (samples + 2) / 2``).

    Examples
    --------
    >>> import vtex
    >>> vtex.deform.fold_lattice(1)[[0, 1, 7]].tolist()
    [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 1.0]]
    """
    n = as_int(samples, "samples", 1)
    if not isinstance(T, Prism):
        g = np.arange(n + 1) / n
        return np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).transpose(2, 1, 0, 3).reshape(-1, 3)
    p, q = np.array([(i, j) for j in range(n + 1) for i in range(n + 1 - j)], np.float64).T / n
    weights = np.stack([1 - p - q, p, q], 1)
    return np.concatenate([T.texel_coordinates(weights, k / n) for k in range(n + 1)])

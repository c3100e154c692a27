"""Argument checks shared by the Python layer: each error names the argument, what came,
and what was expected, and is raised before any work starts."""

from __future__ import annotations

import numbers

import numpy as np


def as_real(value, name: str) -> np.ndarray:
    """`value` as a float64 array, or TypeError naming `name`: complex numbers are refused
    (numpy would drop their imaginary part with a mere warning), as is what is not numbers."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be real numbers, got {type(value).__name__}") from exc
    if np.iscomplexobj(arr):
        raise TypeError(f"{name} must be real numbers, got complex values ({arr.dtype})")
    try:
        return np.asarray(arr, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be real numbers, got {type(value).__name__} of {arr.dtype}") from exc


def _is_complex(value) -> bool:
    try:
        return np.iscomplexobj(np.asarray(value))
    except (TypeError, ValueError):  # not an array of numbers: the caller's cast says so
        return False


def as_points(value, name: str, dim: int = 3) -> np.ndarray:
    """Return `value` as a C-contiguous float64 array of shape (N, dim), or raise."""
    if _is_complex(value):
        raise TypeError(f"{name} must be real numbers, got complex values")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be an array of numbers of shape (N, {dim}), got {type(value).__name__}") from exc
    if arr.ndim == 1 and arr.shape[0] == dim:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise ValueError(f"{name} must have shape (N, {dim}), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise ValueError(f"{name} must be finite; row {bad} is {arr[bad].tolist()}")
    return np.ascontiguousarray(arr)


def as_array(value, name: str, shape: tuple, dtype=np.float64) -> np.ndarray:
    """Return `value` as an array of the given shape (-1 matches any length), finite, or raise."""
    if _is_complex(value) and not np.issubdtype(dtype, np.complexfloating):
        raise TypeError(f"{name} must be real numbers, got complex values")
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be an array of numbers of shape {shape}, got {type(value).__name__}") from exc
    if arr.ndim != len(shape) or any(s != -1 and s != a for s, a in zip(shape, arr.shape)):
        want = "(" + ", ".join("N" if s == -1 else str(s) for s in shape) + (",)" if len(shape) == 1 else ")")
        raise ValueError(f"{name} must have shape {want}, got shape {arr.shape}")
    if np.issubdtype(arr.dtype, np.floating) and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {np.count_nonzero(~np.isfinite(arr))} non-finite values")
    return np.ascontiguousarray(arr)


def as_vector(value, name: str, dim: int = 3, nonzero: bool = False) -> np.ndarray:
    arr = as_array(value, name, (dim,))
    if nonzero and not np.linalg.norm(arr) > 0:
        raise ValueError(f"{name} must be a non-zero vector, got {arr.tolist()}")
    return arr


def as_colour(value, name: str, shape: tuple = (3,), high: float = np.inf, why: str = "") -> np.ndarray:
    """`value` as a finite float64 array of `shape` (a colour, or one per row) with components in
    ``[0, high]``, or ValueError naming `name` (`why` says why the bound is there)."""
    c = as_array(value, name, shape)
    got = c.tolist() if c.size <= 3 else f"values in [{c.min():g}, {c.max():g}]"
    if np.any(c < 0):
        raise ValueError(f"{name} must be non-negative, got {got}")
    if np.any(c > high):
        raise ValueError(f"{name} must be at most {high:g} per component{why}, got {got}")
    return c


def as_number(value, name: str, low: float | None = None, high: float | None = None,
              low_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not np.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    if low is not None and (v < low or (low_open and v == low)):
        raise ValueError(f"{name} must be {'>' if low_open else '>='} {low}, got {v}")
    if high is not None and v > high:
        raise ValueError(f"{name} must be <= {high}, got {v}")
    return v


def as_int(value, name: str, low: int | None = None, high: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer, got {type(value).__name__} {value!r}")
    v = int(value)
    if (low is not None and v < low) or (high is not None and v > high):
        raise ValueError(f"{name} must be in [{low}, {high}], got {v}")
    return v


# Scene coordinates and cell sizes within which the products of the checks and intersections
# stay finite and clear of underflow: det J cubes lengths, and the norm of a cross product
# squares a product of two (a fourth power: (1e75)^4 = 1e300).
MAX_COORDINATE = 1e75
MIN_EXTENT = 1e-75


def check_coordinates(points, name: str) -> None:
    """Refuse `points` (an array of finite coordinates) that reach past :data:`MAX_COORDINATE`."""
    big = float(np.max(np.abs(points), initial=0.0))
    if big > MAX_COORDINATE:
        raise ValueError(f"{name} reach {big:.3g}: coordinates beyond {MAX_COORDINATE:g} overflow in normals, "
                         "determinants and intersections; scale the scene down")


def as_direction(value, name: str) -> np.ndarray:
    """`value` as a unit (3,) vector, or raise; divided by its largest component first, so that
    the norm of a tiny or huge vector neither underflows nor overflows."""
    arr = as_array(value, name, (3,))
    m = float(np.max(np.abs(arr)))
    if m == 0:
        raise ValueError(f"{name} must be a non-zero vector, got {arr.tolist()}")
    arr = arr / m
    return arr / np.linalg.norm(arr)


def as_counts(cells, name="cells") -> tuple[int, int]:
    """A grid's cell counts: one count for both directions, or ``(nu, nv)``, each in [1, 16384]."""
    c = np.atleast_1d(np.asarray(cells))
    if c.shape == (1,):
        c = np.repeat(c, 2)
    if c.shape != (2,):
        raise ValueError(f"{name} must be one count or (nu, nv), got {np.asarray(cells).tolist()}")
    return as_int(c[0], f"{name}[0]", 1, 1 << 14), as_int(c[1], f"{name}[1]", 1, 1 << 14)


def as_per_vertex(value, shape, name: str, positive: bool = False) -> np.ndarray:
    """One value per vertex of a grid of `shape` (a number for all of them), positive or non-negative."""
    a = as_real(value, name)
    if a.ndim == 0:
        a = np.full(shape, float(a))
    a = as_array(a, name, shape)
    if positive and np.any(a <= 0):
        raise ValueError(f"{name} must be positive, got a minimum of {a.min():g}")
    if not positive and np.any(a < 0):
        raise ValueError(f"{name} must be non-negative, got a minimum of {a.min():g}")
    return a


def as_size(size, name: str = "size") -> tuple[int, int]:
    """``(width, height)`` of an image or a window in whole pixels, each in [1, 65536]."""
    try:
        width, height = size
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (width, height), got {size!r}") from None
    return as_int(width, "width", 1, 65536), as_int(height, "height", 1, 65536)


def as_choice(value, name: str, choices: tuple) -> str:
    """`value` if it is one of the strings `choices`, else ValueError naming `name` and them."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {sorted(choices)}, got {value!r}")
    return value

"""Plumbing shared by the views of :mod:`vtex.viz`: pyvista on first use, the tag that names
a dataset's view, outer faces, and the argument checks the builders share. Not an API."""

from __future__ import annotations

import numpy as np

from .._checks import as_int
from ..scene import Shell

__all__ = ["import_pyvista", "tag", "outer_faces", "check_shell", "check_resolution"]


def import_pyvista():
    """pyvista, imported on first use (an optional dependency)."""
    try:
        import pyvista
    except ImportError as exc:
        raise ImportError("vtex.viz needs pyvista: pip install 'vtex[viz]'") from exc
    return pyvista


def tag(ds, view: str):
    """`ds`, marked as a view of kind `view` (what :func:`vtex.viz.plotter` reads back)."""
    ds.field_data["vtex_view"] = np.array([view])
    return ds


def outer_faces(grid):
    """The outer faces of an UnstructuredGrid (faces of pieces that share no points)."""
    try:
        return grid.extract_surface(algorithm="dataset_surface")
    except TypeError:  # pyvista before 0.47 has a single algorithm
        return grid.extract_surface()


def check_shell(shell, name="shell") -> Shell:
    if not isinstance(shell, Shell):
        raise TypeError(f"{name} must be a vtex.Shell, got {type(shell).__name__}")
    return shell


def check_resolution(resolution):
    return None if resolution is None else as_int(resolution, "resolution", 1, 32)

"""The renderer's per-pixel outputs (AOVs: evaluations, crossings, cell id, ...) as flat
pyvista images, for heat maps.

Examples
--------
>>> import numpy as np, vtex
>>> from vtex.viz import images
>>> img = vtex.Image(np.zeros((1, 2, 4), np.float32), {"crossings": np.ones((1, 2), np.float32)})
>>> images.aov(img, "crossings").n_cells
2
"""

from __future__ import annotations

import numpy as np

from ..image import Image
from ._base import import_pyvista, tag

__all__ = ["aov", "AOVS"]

AOVS = ("evals", "crossings", "cell_id", "depth", "alpha", "evals_per_crossing", "stuck")


def aov(image, name: str = "evals"):
    """The renderer's per-pixel outputs as a flat ``ImageData``, one cell a pixel, for heat maps.

    ``x`` runs to the right, row 0 of the image at the top, in the plane ``z = 0``.

    Parameters
    ----------
    image : vtex.Image
        From :func:`vtex.render`.
    name : str
        The array to show (the active scalars): ``evals`` (T/J evaluations, Newton's and the
        entries'), ``crossings`` (slice crossings), ``cell_id`` (first cell entered, -1 none),
        ``depth``, ``alpha``, ``evals_per_crossing`` or ``stuck`` (walks a guard ended). Every
        one is stored, and the three-component AOVs (``normal``, ``position``, ``albedo``) as
        vectors.

    Returns
    -------
    pyvista.ImageData
        ``(W + 1, H + 1, 1)`` points, every AOV as cell data, `name` the active scalars.

    Examples
    --------
    >>> import numpy as np, vtex
    >>> from vtex import viz
    >>> img = vtex.Image(np.zeros((2, 3, 4), np.float32), {"evals": np.arange(6, dtype=np.float32).reshape(2, 3)})
    >>> grid = viz.aov(img)
    >>> grid.dimensions, grid["evals"].tolist()  # bottom row first, as VTK's y runs up
    ((4, 3, 1), [3.0, 4.0, 5.0, 0.0, 1.0, 2.0])
    """
    if not isinstance(image, Image):
        raise TypeError(f"image must be a vtex.Image (from vtex.render), got {type(image).__name__}")
    if name not in AOVS:
        raise ValueError(f"name must be one of {AOVS}, got {name!r}")
    aovs = dict(image.aovs)
    if "evals" in aovs and "crossings" in aovs:
        aovs["evals_per_crossing"] = np.divide(aovs["evals"], aovs["crossings"],
                                               out=np.zeros_like(aovs["evals"]), where=aovs["crossings"] > 0)
    if name not in aovs:
        raise ValueError(f"the image has no {name!r} output (it has {sorted(aovs)})")
    pv = import_pyvista()
    h, w = image.rgba.shape[:2]
    grid = pv.ImageData(dimensions=(w + 1, h + 1, 1), spacing=(1, 1, 1), origin=(0, 0, 0))
    for key, a in aovs.items():
        a = np.asarray(a, np.float32)[::-1]  # VTK: x fastest, y up
        grid.cell_data[key] = a.reshape(h * w, -1) if a.ndim == 3 else a.ravel()
    grid.set_active_scalars(name, preference="cell")
    grid.field_data["aov"] = np.array([name])
    return tag(grid, "aov")


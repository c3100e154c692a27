"""Composing the views of :mod:`vtex.viz` in a ``pyvista.Plotter``: the 3D views in one
panel, each AOV image and texel in panels beside it, with a legend and scalar bars; and
showing that, in a window or as a screenshot.

Examples
--------
>>> import vtex
>>> from vtex.viz import cells, plotting
>>> shell = vtex.Shell([vtex.deform.Twist(0.5)], vtex.Texel.from_grid([[[1.0]]]))
>>> plotting.plot(cells(shell), window_size=(80, 60)).shape
(60, 80, 3)
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from .._checks import as_size
from .._io import atomic_write, check_writable
from ..image import png_bytes
from ..scene import Camera
from ._base import import_pyvista, outer_faces
from .cellgrid import iso_lines
from .rays import RayView
from .style import Style
from .texels import TexelView

__all__ = ["plotter", "plot", "show", "has_display", "png_path"]


def _view(ds) -> str | None:
    try:
        return str(ds.field_data["vtex_view"][0])
    except (KeyError, IndexError, AttributeError):
        return None


# -- plotting -------------------------------------------------------------------------------
_TITLES = {"det_min": "min det J", "det_max": "max det J", "det": "det J", "density": "density",
           "evals": "Newton evaluations", "crossings": "slice crossings", "cell_id": "cell id", "depth": "depth",
           "alpha": "alpha", "evals_per_crossing": "evaluations per crossing", "texel_id": "texel id",
           "stuck": "stuck walks"}


def has_display() -> bool:
    """Whether an interactive window can open.

    On Linux and other X11 systems that needs a ``DISPLAY`` or ``WAYLAND_DISPLAY``; macOS and
    Windows always have one.

    Returns
    -------
    bool
        True when a window can open.
    """
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _camera(plotter, camera, ray_view: RayView | None = None):
    if camera is None and ray_view is not None and ray_view.cells.n_cells:
        # From the side of the ray, which then runs across the picture, left to right.
        D = ray_view.direction
        e = np.cross(D, [0.0, 0.0, 1.0])
        e = e if np.linalg.norm(e) > 1e-3 else np.cross(D, [1.0, 0.0, 0.0])
        e /= np.linalg.norm(e)
        focal = np.asarray(ray_view.cells.center)
        plotter.camera.focal_point, plotter.camera.position = focal, focal - e
        plotter.camera.up = np.cross(-e, D) if np.cross(-e, D) @ [0, 0, 1] >= 0 else -np.cross(-e, D)
        # Framed on the cells the ray crosses (a shell's other cells, drawn faint, are context).
        lo, hi = np.reshape(ray_view.cells.bounds, (3, 2)).T
        mid, half = (lo + hi) / 2, 0.65 * (hi - lo)
        plotter.reset_camera(bounds=np.stack([mid - half, mid + half], axis=1).ravel())
        plotter.reset_camera_clipping_range()
        return
    if camera is None:
        plotter.camera_position = "iso"
        plotter.reset_camera()
        return
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a vtex.Camera, got {type(camera).__name__}")
    plotter.camera.position, plotter.camera.focal_point = camera.eye, camera.target
    plotter.camera.up, plotter.camera.view_angle = camera.up, camera.fov
    plotter.reset_camera()  # the render's direction, framed to fit: the panel's aspect is not the render's


class _Key:
    """The legend's entries and the scalar bars of a picture, gathered while its views are
    added and drawn at the end in a panel of their own, beside the views (never over them)."""

    def __init__(self):
        self.entries: list[tuple[str, str]] = []  # (text, colour)
        self.bars: dict[str, object] = {}  # title -> the mapper whose colours it explains

    def entry(self, text: str, color) -> None:
        self.entries.append((text, color))

    def bar(self, title: str, actor) -> None:
        self.bars.setdefault(title, actor.mapper)  # one bar per title (pyvista merges equal titles)


_LEGEND_SWATCH = {"det_min": "#7b9ff9", "det_max": "#7b9ff9", "det": "#7b9ff9"}


def _density_cmap():
    """plasma without its darkest fifth: the emptiest leaves stay visible on the dark background."""
    from matplotlib import colormaps
    from matplotlib.colors import ListedColormap

    return ListedColormap(colormaps["plasma"](np.linspace(0.2, 1.0, 256)), name="vtex_density")


def _add_cells(p, grid, scalars, key: _Key, lines, style: Style, see_through: bool = False):
    """The cells coloured by `scalars`; `see_through` (a ray is drawn among them): only the
    shell's outer faces, faint, so that the ray inside shows."""
    scalars = scalars or "det_min"
    d = np.asarray(grid[scalars], np.float64)
    clim = None
    kw = {}
    if scalars in ("det_min", "det_max", "det"):
        m = float(np.abs(d).max()) or 1.0
        clim, kw = [-m, m], {"cmap": "coolwarm_r"}  # zero, the fold, in the middle (grey); folds red
    else:
        kw = {"cmap": "viridis"}
    title = _TITLES.get(scalars, scalars)
    if see_through:
        surface = outer_faces(grid.clean(tolerance=1e-9 * max(grid.length, 1e-12)))  # interior faces go
        actor = p.add_mesh(surface, scalars=scalars, clim=clim, opacity=0.25, show_scalar_bar=False, **kw)
    else:
        # Edges of every cell, unless the cells are the many pieces of curved ones (a black mesh of them).
        edges = not np.any(grid.celltypes == import_pyvista().CellType.HEXAHEDRON) or grid.n_cells < 2000
        actor = p.add_mesh(grid, scalars=scalars, clim=clim, show_edges=bool(edges), edge_color="#333333",
                           line_width=1, show_scalar_bar=False, **kw)
    key.entry(f"cells ({title})", _LEGEND_SWATCH.get(scalars, "#20908c"))
    key.bar(title, actor)
    folded = np.asarray(grid["folded"], bool)
    if folded.any():
        p.add_mesh(grid.extract_cells(np.flatnonzero(folded)).extract_feature_edges(), color="#ff2020", line_width=3)
        key.entry(f"folded ({len(np.unique(np.asarray(grid['cell_id'])[folded]))} cells)", "#ff2020")
    if lines:
        iso = iso_lines(grid)
        if iso.n_points:
            p.add_mesh(iso, color="black", line_width=1)
            key.entry("u, v, w iso-lines", "black")


def _add_leaves(p, grid, key: _Key, style: Style, opacity=1.0, label="octree leaves"):
    if grid.n_cells == 0:
        return
    actor = p.add_mesh(grid, scalars="density", cmap=_density_cmap(), clim=[0, 1], show_edges=True,
                       edge_color="#606060", opacity=opacity, show_scalar_bar=False)
    key.entry(label, "#cc4778")  # the map's middle
    key.bar("density", actor)


def _add_ray(p, view: RayView, key: _Key, style: Style):
    p.add_mesh(view.straight, color="#bbbbbb", line_width=2)
    key.entry("straight ray", "#bbbbbb")
    if view.cells.n_cells:
        outline = outer_faces(view.cells).extract_feature_edges(feature_angle=30, manifold_edges=False)
        p.add_mesh(outline, color="#4060ff", line_width=2)
        key.entry("cells crossed", "#4060ff")
    _add_leaves(p, view.leaves, key, style, opacity=0.45, label="leaves crossed")
    if view.path.n_points > 1:
        p.add_mesh(view.path, color="#ffd000", line_width=4)
        key.entry("crossings T(U)", "#ffd000")
    if view.crossings.n_points:
        actor = p.add_mesh(view.crossings, scalars="evals", cmap="viridis", point_size=11,
                           render_points_as_spheres=True, show_scalar_bar=False)
        key.entry("slice crossings", "#7ad151")
        key.bar("Newton evaluations", actor)


def _add_texel_volume(p, view: TexelView, key: _Key, style: Style):
    top = float(np.max(view.volume["density"])) if view.volume.n_cells else 1.0
    # the colours and opacities span the texel's own densities: fibres' (below 0.2) show too
    actor = p.add_volume(view.volume, scalars="density", cmap="bone", opacity="linear",
                         clim=[0, top if top > 0 else 1.0], show_scalar_bar=False)
    key.bar("texel density", actor)  # not the leaves' bar of another panel
    p.add_mesh(import_pyvista().Box((0, 1, 0, 1, 0, 1)), style="wireframe", color="white")
    style.text(p, "texel: volume")


def _add_texel_surface(p, view: TexelView, key: _Key, style: Style):
    if view.surface.n_points:
        p.add_mesh(view.surface, color="#d08040", smooth_shading=True)
    p.add_mesh(import_pyvista().Box((0, 1, 0, 1, 0, 1)), style="wireframe", color="white")
    style.text(p, f"texel: iso-surface {view.iso:.3g}")


def _add_aov(p, grid, key: _Key, style: Style):
    name = str(grid.field_data["aov"][0])
    d = np.asarray(grid[name], np.float64)
    d = d[np.isfinite(d)]
    top = float(np.percentile(d[d > 0], 99.5)) if np.any(d > 0) else 1.0  # a few hot pixels saturate
    kw = {"cmap": "inferno", "clim": [0, max(top, 1e-9)], "above_color": "white"}
    if name == "cell_id":  # categorical: a colour per cell, the background below the range
        kw = {"cmap": "tab20", "clim": [0, max(float(d.max()), 1.0)], "below_color": "black"}
    actor = p.add_mesh(grid, scalars=name, lighting=False, show_scalar_bar=False, **kw)
    # Its own title: pyvista merges scalar bars of one title across panels (the ray's evaluations).
    key.bar(_TITLES.get(name, name) + " per pixel", actor)
    p.view_xy()
    p.enable_parallel_projection()
    p.reset_camera()


def _draw_key(p, key: _Key, style: Style, legend: bool) -> None:
    """The legend (top) and the scalar bars (stacked from the bottom) in the current panel."""
    if legend and key.entries:
        n = len(key.entries)
        room = 0.97 - style.bars_height(len(key.bars))  # above the bars: the legend shrinks to fit
        p.add_legend(labels=[list(e) for e in key.entries], bcolor=style.background, border=False,
                     loc="upper left", face="rectangle", size=(0.95, max(0.05, min(0.55, 0.07 * n, room))))
    for k, (title, mapper) in enumerate(key.bars.items()):
        p.add_scalar_bar(mapper=mapper, color=style.text_color, **style.bar(title, k))


def plotter(*views, camera: Camera | None = None, window_size=(1024, 768), off_screen: bool | None = None,
            scalars: str | None = None, iso: bool = False, legend: bool = True, title: str | None = None,
            style: Style | None = None):
    """A ``pyvista.Plotter`` showing `views`, with a legend and scalar bars.

    `views` are anything the builders of :mod:`vtex.viz` return. The 3D views share the first
    panel; each AOV image, and a texel's volume and iso-surface, get panels of their own beside it.

    Parameters
    ----------
    *views : datasets or view tuples
        From :func:`vtex.viz.cells`, :func:`vtex.viz.iso_lines`, :func:`vtex.viz.ray`,
        :func:`vtex.viz.leaves`, :func:`vtex.viz.texel` or :func:`vtex.viz.aov`; at least one.
    camera : vtex.Camera, optional
        Look from the render's direction (and up), framed to fit the views; default an
        isometric view of everything, or, with a :func:`vtex.viz.ray`, a view from the ray's side
        framed on the cells it crosses (the cells are then drawn faint, so that the ray shows).
    window_size : (int, int), default (1024, 768)
        ``(width, height)`` of the window or screenshot, in pixels.
    off_screen : bool, optional
        Default: off screen when there is no display (:func:`has_display`).
    scalars : str, optional
        The cell array that colours :func:`vtex.viz.cells` (default ``det_min``).
    iso : bool, default False
        Also draw the ``u, v, w`` iso-lines on the cells.
    legend : bool, default True
        Show the legend: with the scalar bars, it is drawn in the key panel, a column left of
        the views, never over them.
    title : str, optional
        Text at the upper edge of the 3D panel.
    style : Style, optional
        Background, text and scalar bars (default :class:`vtex.viz.Style`: text scaled to the window).

    Returns
    -------
    pyvista.Plotter
        The plotter, not shown yet (``show()`` or ``screenshot()`` it, then ``close()``).
    """
    pv = import_pyvista()
    if not views:
        raise ValueError("plotter needs at least one view (from vtex.viz.cells, ray, leaves, texel or aov)")
    flat = []
    for i, v in enumerate(views):
        kind = "ray" if isinstance(v, RayView) else "texel" if isinstance(v, TexelView) else _view(v)
        if kind not in ("ray", "texel", "cells", "leaves", "aov", "iso_lines"):
            raise TypeError(f"views[{i}] is not a vtex.viz view (got {type(v).__name__}); build it with "
                            "vtex.viz.cells, ray, leaves, texel or aov")
        flat.append((kind, v))
    w, h = as_size(window_size, "window_size")
    if style is not None and not isinstance(style, Style):
        raise TypeError(f"style must be a vtex.viz.Style, got {type(style).__name__}")
    style = (Style() if style is None else style).scaled(h)
    off_screen = (not has_display()) if off_screen is None else bool(off_screen)
    scenes = [(k, v) for k, v in flat if k not in ("aov", "texel")]
    panels = [(k, v) for k, v in flat if k in ("aov", "texel")]
    n = (1 if scenes else 0) + sum(2 if k == "texel" else 1 for k, _ in panels)
    # Column 0 is the key (legend and scalar bars), a third of a view's width: nothing covers a view.
    p = pv.Plotter(off_screen=off_screen, window_size=(w, h), shape=(1, n + 1), col_weights=[1] + [3] * n,
                   border=False)
    for col in range(n + 1):
        p.subplot(0, col)
        p.set_background(style.background)
    key, col = _Key(), 1
    if scenes:
        p.subplot(0, col)
        ray_view = next((v for k, v in scenes if k == "ray"), None)
        for kind, v in scenes:
            if kind == "cells":
                _add_cells(p, v, scalars, key, iso, style, see_through=ray_view is not None)
            elif kind == "leaves":
                _add_leaves(p, v, key, style)
            elif kind == "ray":
                _add_ray(p, v, key, style)
            elif kind == "iso_lines" and v.n_points:
                p.add_mesh(v, color="black", line_width=1)
                key.entry("u, v, w iso-lines", "black")
        _camera(p, camera, ray_view)
        if title:
            style.text(p, title)
        col += 1
    for kind, v in panels:
        for add in ((_add_texel_volume, _add_texel_surface) if kind == "texel" else (None,)):
            p.subplot(0, col)
            if add is None:
                _add_aov(p, v, key, style)
                style.text(p, _TITLES.get(str(v.field_data["aov"][0]), "aov"))
            else:
                add(p, v, key, style)
                _camera(p, None)
            col += 1
    p.subplot(0, 0)
    _draw_key(p, key, style, legend)
    return p


def plot(*views, screenshot=None, **kw):
    """Compose `views` (see :func:`plotter`) and return the picture, off screen.

    With `screenshot`, the picture is also written there as PNG.

    Parameters
    ----------
    *views : datasets or view tuples
        As for :func:`plotter`.
    screenshot : str or os.PathLike, optional
        A ``.png`` file to write the picture to (atomically).
    **kw
        :func:`plotter`'s keywords (``off_screen`` defaults to True).

    Returns
    -------
    numpy.ndarray of uint8, shape (H, W, 3)
        The picture.
    """
    path = None if screenshot is None else png_path(screenshot)
    kw.setdefault("off_screen", True)
    p = plotter(*views, **kw)
    try:
        img = np.asarray(p.screenshot(None, return_img=True))[..., :3]
    finally:
        p.close()
    if path is not None:
        data = png_bytes(np.ascontiguousarray(img, np.uint8))
        atomic_write(path, lambda tmp: Path(tmp).write_bytes(data), suffix=".png")
    return img


def show(*views, screenshot=None, **kw):
    """Open `views` in an interactive window, or write a screenshot off screen.

    With `screenshot` (a ``.png`` path) the picture is written there and nothing opens;
    without it an interactive window opens, which needs a display (:func:`has_display`):
    without one this raises before any work, naming the fix.

    Parameters
    ----------
    *views : datasets or view tuples
        As for :func:`plotter`.
    screenshot : str or os.PathLike, optional
        A ``.png`` file: write the view there instead of opening a window.
    **kw
        :func:`plotter`'s keywords.

    Returns
    -------
    pathlib.Path or None
        The screenshot written, if any.
    """
    if screenshot is not None:
        path = png_path(screenshot)
        plot(*views, screenshot=path, **kw)
        return path
    if not has_display():
        raise RuntimeError("no display to open a window on (DISPLAY and WAYLAND_DISPLAY are unset): pass "
                           "screenshot='OUT.png' to write the view to a file instead")
    p = plotter(*views, off_screen=False, **kw)
    p.show()
    return None


def png_path(path):
    """`path` as a ``pathlib.Path`` where a screenshot can be written.

    It must be a ``.png`` file whose folder exists and is writable (checked before any work, as
    :func:`show` does).

    Parameters
    ----------
    path : str or os.PathLike
        The screenshot's file.

    Returns
    -------
    pathlib.Path
        `path`.

    Examples
    --------
    >>> from vtex import viz
    >>> viz.png_path("view.png").name
    'view.png'
    >>> viz.png_path("view.jpg")
    Traceback (most recent call last):
    ...
    ValueError: screenshot must be a .png file, got view.jpg
    """
    path = check_writable(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"screenshot must be a .png file, got {path}")
    return path

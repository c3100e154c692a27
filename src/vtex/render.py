"""``render``: pack a :class:`~vtex.Scene` for the C++ core and render it on worker threads."""

from __future__ import annotations

import os
import time
import warnings

import numpy as np

from . import _core
from ._checks import as_int
from ._pack import pack
from .image import Image
from .scene import Scene
from .settings import MAX_PIXELS, RenderSettings, check_size  # noqa: F401 (MAX_PIXELS, check_size: their old home)

__all__ = ["render", "render_window", "assemble", "warn_stuck", "StuckRayWarning"]


class StuckRayWarning(RuntimeWarning):
    """Some ray walks of a render got stuck and were ended by the core's guards (see ``render``)."""


def render(scene: Scene, width: int, height: int, settings: RenderSettings | None = None, *,
           threads: int | None = None, progress: bool = False, **options) -> Image:
    """Render a scene.

    Parameters
    ----------
    scene : Scene
        What to render: camera, shells, meshes and lights.
    width, height : int
        Image size in pixels (at most 65536 a side and 64 Mpixel in all).
    settings : RenderSettings, optional
        How to render (default: ``RenderSettings()``): the mode, the shading model and its
        samples, shadows, level of detail, samples per pixel and their seed, adaptive
        refinement, interpolation. Each is described there.
    threads : int, optional
        Worker threads over 16x16 tiles (default: all cores). The image does not depend on it.
    progress : bool, default False
        Show a progress bar over bands of rows.
    **options
        Any of those options by name, changing `settings` (``render(scene, w, h, spp=4)``);
        they are checked where the settings are, with the same messages.

    Returns
    -------
    Image
        RGBA (over the scene's background, or with ``film="transparent"`` the content's
        premultiplied colour alone; A the coverage either way; with ``film="auto"``, the
        default, the premultiplied colour is kept too, for the EXR), the camera's matrices, and the
        AOVs ``depth``, ``normal``, ``position``, ``albedo`` (the last three (H, W, 3), where the
        pixel became half covered, as ``depth``), ``alpha``, ``evals``, ``crossings``, ``cell_id``
        and ``stuck`` (walks, primary or shadow, that a guard ended: a walk that stopped moving along its ray
        or spent more Newton evaluations than its crossings allow; 0 on a healthy render).
        :class:`vtex.Image` says what each holds and how the EXR names them.
        ``metadata["stuck_pixels"]`` counts the pixels with one, and a :class:`StuckRayWarning`
        names the first of them.

    Examples
    --------
    >>> import vtex
    >>> tex = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.4), 16)
    >>> scene = vtex.Scene(camera=vtex.Camera(eye=(0.5, -2, 0.5), target=(0.5, 0.5, 0.5)),
    ...                    shells=[vtex.Shell.from_cells(vtex.deform.Affine(), tex)],
    ...                    lights=[vtex.DirectionalLight()])
    >>> img = vtex.render(scene, 32, 24)
    >>> img.rgba.shape, float(img.aovs["alpha"][12, 16])
    ((24, 32, 4), 1.0)
    """
    settings = RenderSettings.of(settings, **options)
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a vtex.Scene, got {type(scene).__name__}")
    width, height = check_size(width, height)
    threads = (os.cpu_count() or 1) if threads is None else as_int(threads, "threads", 1, 1024)
    core = pack(scene, settings)
    rgba, aov, seconds = render_window(core, settings, (width, height), (0, 0, width, height), threads, progress)
    image = assemble(scene.camera, scene.background, settings, rgba, aov, seconds, threads)
    warn_stuck(image, stacklevel=3)
    return image


def render_window(core, settings: RenderSettings, size, window, threads: int, progress: bool = False,
                  build_shadows: bool = True):
    """The core's buffers for a window ``(x0, y0, x1, y1)`` of a frame of `size` ``(w, h)``.

    Each pixel is as a render of the whole frame makes it (vtex.distributed renders tiles so).

    Parameters
    ----------
    core : vtex._core.Scene
        The scene packed for these settings (:func:`vtex._pack.pack`).
    settings : RenderSettings
        The settings `core` was packed with.
    size : tuple of int
        The frame's ``(width, height)``.
    window : tuple of int
        ``(x0, y0, x1, y1)``, the pixels ``x0 <= x < x1``, ``y0 <= y < y1``.
    threads : int
        Worker threads over 16x16 tiles.
    progress : bool, default False
        A progress bar over bands of 32 rows.
    build_shadows : bool, default True
        With cached volume shadows, build the frame's cache in `core` first (the whole frame's,
        whatever the window); False where it is built already (another window of the frame).

    Returns
    -------
    rgba : numpy.ndarray
        ``(y1 - y0, x1 - x0, 4)`` float32.
    aov : numpy.ndarray
        ``(y1 - y0, x1 - x0, _core.AOVS)`` float32, the core's per-pixel channels.
    seconds : float
        The time spent in the core.
    """
    (width, height), (x0, y0, x1, y1) = size, window
    rgba = np.zeros((y1 - y0, x1 - x0, 4), np.float32)
    aov = np.zeros((y1 - y0, x1 - x0, _core.AOVS), np.float32)
    start = time.perf_counter()
    if build_shadows and settings.volume_shadows == "cache":
        _core.build_shadows(core, width, height, threads)  # once per frame, before the bands (they all read it)
    bands = [(y, min(y1, y + 32)) for y in range(y0, y1, 32)] if progress else [(y0, y1)]
    if progress:
        from tqdm import tqdm
        bands = tqdm(bands, desc="render", unit="band", leave=False)
    for ya, yb in bands:  # row slices of C-ordered buffers are contiguous, as the core needs
        _core.render_window(core, width, height, x0, ya, x1, yb, threads, rgba[ya - y0:yb - y0], aov[ya - y0:yb - y0])
    return rgba, aov, time.perf_counter() - start


def assemble(camera, background, settings: RenderSettings, rgba: np.ndarray, aov: np.ndarray, seconds: float,
             threads: int) -> Image:
    """The :class:`~vtex.Image` of a whole frame's buffers.

    They are :func:`render_window`'s, or its tiles put side by side.

    Parameters
    ----------
    camera : Camera
        The frame's camera (its matrices go with the image).
    background : sequence of float
        The scene's background colour (metadata).
    settings : RenderSettings
        The settings it was rendered with.
    rgba, aov : numpy.ndarray
        ``(h, w, 4)`` and ``(h, w, _core.AOVS)`` float32 buffers of the whole frame.
    seconds : float
        Time spent rendering (metadata).
    threads : int
        Threads it was rendered on (metadata).

    Returns
    -------
    Image
        What :func:`render` returns.
    """
    height, width = rgba.shape[:2]
    content = np.ascontiguousarray(aov[..., _core.AOV_COLOUR:_core.AOV_COLOUR + 3])  # premultiplied, no background
    if settings.film == "transparent":
        rgba[..., :3] = content
    three = lambda at: np.ascontiguousarray(aov[..., at:at + 3])
    aovs = {"depth": aov[..., 0], "normal": three(_core.AOV_NORMAL), "position": three(_core.AOV_POSITION),
            "albedo": three(_core.AOV_ALBEDO), "alpha": rgba[..., 3].copy(), "evals": aov[..., 1],
            "crossings": aov[..., 2], "cell_id": aov[..., 3], "stuck": aov[..., 4]}
    stuck = int(np.count_nonzero(aovs["stuck"]))
    return Image(rgba, aovs, {"mode": settings.mode, "shading": settings.shading,
                              "interpolation": settings.interpolation, "seconds": f"{seconds:.3f}",
                              "threads": threads, "stuck_pixels": stuck,
                              "background": " ".join(f"{c:g}" for c in background)},
                 film=settings.film, content=content if settings.film == "auto" else None,
                 world_to_camera=camera.world_to_camera(), world_to_ndc=camera.world_to_ndc((width, height)))


def warn_stuck(image: Image, stacklevel: int = 2) -> None:
    """Warn (:class:`StuckRayWarning`) when walks of `image` got stuck, naming the first pixels.

    Parameters
    ----------
    image : Image
        A render.
    stacklevel : int, default 2
        Passed to :func:`warnings.warn`.
    """
    stuck = image.metadata["stuck_pixels"]
    if stuck:
        ys, xs = np.nonzero(image.aovs["stuck"])
        first = ", ".join(f"({x}, {y})" for x, y in zip(xs[:5].tolist(), ys[:5].tolist()))
        warnings.warn(f"{stuck} pixel(s) hold a ray walk that got stuck and was ended by its guard (first at x, y: "
                      f"{first}); they may be wrong. The AOV 'stuck' counts the walks per pixel; vtex.viz.ray on "
                      "one of them shows where its walk stopped. Folded cells (folds='ignore') are a known cause; "
                      "otherwise, please report the scene.", StuckRayWarning,
                      stacklevel=stacklevel)

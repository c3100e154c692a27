"""Antialiasing: the default where people render, and the crawl measure it was chosen by.

:func:`vtex.render` keeps its explicit options (1 sample per pixel, no ray cones). Where
pictures are made for people to look at, the scene files of ``vtex render``, ``vtex demo``
and the gallery scripts, the options :data:`DEFAULT` are added unless they say otherwise:
ray cones reading prefiltered octree levels (``lod``), and stratified supersampling (``spp``)
in the pixels that differ from a neighbour (``refine``, adaptive).

Crawl is what aliasing looks like when the camera moves: details thinner than a pixel (fur
strands, grass blades, silhouettes) are hit or missed by the one ray of a pixel, and turn on
and off from frame to frame. :func:`crawl` measures it: the scene is rendered, then rendered
again with the camera turned by the angle of half a pixel (yaw about the camera's up, or
pitch about its right); a picture without aliasing then equals the first one resampled half a
pixel over (the mean of each pixel and its neighbour), and the mean absolute difference per
pixel (RGB clipped to [0, 1], pixels away from the border) is the crawl. A well filtered
picture still differs a little (the resampling's blur, the perspective's uneven shift): the
crawl of a many-sample reference is the floor a renderer can reach.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._checks import as_int, as_number
from .render import render
from .scene import Camera, Scene
from .settings import RenderSettings, check_size

__all__ = ["DEFAULT", "with_default", "turned", "crawl_between", "crawl", "AXES"]

#: Options added to :func:`vtex.render`'s where people render (chosen by measuring crawl, time
#: and error of candidates on the gallery scenes and the demo: ``docs/core.md``, "Antialiasing"):
#: ray cones of a pixel's footprint reading prefiltered octree levels (fur and grass), and 4
#: stratified samples where a pixel differs from a neighbour by more than 0.1 (edges and
#: silhouettes), one elsewhere.
DEFAULT = {"spp": 4, "lod": 1.0, "refine": 0.1}

AXES = ("yaw", "pitch")


def with_default(options: dict | None = None) -> dict:
    """``options`` (keyword arguments of :func:`vtex.render`) with :data:`DEFAULT` filled in.

    Only where they do not say: an ``spp``, ``lod`` or ``refine`` given is kept. An ``spp`` given
    without ``refine`` means that many samples in every pixel (``refine = 0``): the adaptive rule
    belongs to the default's own samples.

    Parameters
    ----------
    options : dict, optional
        Render options by name; none by default.

    Returns
    -------
    dict
        A new dict: :data:`DEFAULT` updated by `options`.

    Examples
    --------
    >>> from vtex.antialias import DEFAULT, with_default
    >>> with_default({"shading": "ellipsoid"}) == {"shading": "ellipsoid", **DEFAULT}
    True
    >>> with_default({"spp": 1, "lod": 0.0})
    {'spp': 1, 'lod': 0.0, 'refine': 0.0}
    >>> with_default({"spp": 16})["refine"], with_default({"spp": 16, "refine": 0.05})["refine"]
    (0.0, 0.05)
    """
    if options is not None and not isinstance(options, dict):
        raise TypeError(f"options must be a dict of vtex.render's keyword arguments, got {type(options).__name__}")
    options = dict(options or {})
    if "spp" in options and "refine" not in options:
        options["refine"] = 0.0
    return {**DEFAULT, **options}


def _axis(axis) -> str:
    if axis not in AXES:
        raise ValueError(f"axis must be 'yaw' (turn about the camera's up) or 'pitch' (about its right), got {axis!r}")
    return axis


def turned(camera: Camera, width: int, height: int, axis: str = "yaw", pixels: float = 0.5) -> Camera:
    """The camera turned by the angle `pixels` pixels subtend at the image centre.

    The core's pinhole puts pixel centres at ``(2 (x + 1/2) / width - 1) tan(fov/2) aspect``
    along the right and ``(1 - 2 (y + 1/2) / height) tan(fov/2)`` along the up, at unit
    distance: a pixel is ``2 tan(fov/2) / height`` wide there, and turning by
    ``atan(pixels * 2 tan(fov/2) / height)`` moves the central pixels' rays by `pixels` pixels.
    ``"yaw"`` turns the view to the right about the camera's up (the picture moves left: the
    turned render's pixel ``x`` sees what the first saw at ``x + pixels``); ``"pitch"`` turns it
    up about the camera's right (its row ``y`` sees the first's row ``y - pixels``).

    Parameters
    ----------
    camera : Camera
        The camera to turn (its eye stays, its target turns about it).
    width : int
        The render's width in pixels.
    height : int
        The render's height in pixels (the angle is set by it and the vertical `fov`).
    axis : {"yaw", "pitch"}, default "yaw"
        Turn about the camera's up, or about its right.
    pixels : float, default 0.5
        The shift in pixels at the image centre, at most half the height either way.

    Returns
    -------
    Camera
        The turned camera, same eye, distance to the target and `fov`.

    Examples
    --------
    >>> import numpy as np, vtex
    >>> from vtex.antialias import turned
    >>> cam = vtex.Camera(eye=(0, -3, 0), target=(0, 0, 0), up=(0, 0, 1), fov=90)
    >>> t = turned(cam, 100, 100, "yaw", pixels=50)  # half the picture: 45 degrees / 2
    >>> bool(np.isclose(np.degrees(np.arccos(cam.frame()[0] @ t.frame()[0])), np.degrees(np.arctan(1.0))))
    True
    >>> t.frame()[0].round(3).tolist()  # turned to the right (+x)
    [0.707, 0.707, 0.0]
    """
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a vtex.Camera, got {type(camera).__name__}")
    width, height = check_size(width, height)
    _axis(axis)
    pixels = as_number(pixels, "pixels", low=-height / 2, high=height / 2)
    fwd, right, up, tan_half = camera.frame()
    angle = np.arctan(pixels * 2 * tan_half / height)
    c, s = np.cos(angle), np.sin(angle)
    if axis == "yaw":
        fwd2, up2 = c * fwd + s * right, up
    else:
        fwd2, up2 = c * fwd + s * up, c * up - s * fwd
    eye = np.array(camera.eye)
    dist = float(np.linalg.norm(np.array(camera.target) - eye))
    return Camera(eye=tuple(eye), target=tuple(eye + dist * fwd2), up=tuple(up2), fov=camera.fov)


def _rgb(image, name) -> np.ndarray:
    a = getattr(image, "rgba", image)
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 3 or a.shape[2] not in (3, 4) or min(a.shape[:2]) < 1:
        raise ValueError(f"{name} must be an Image or an (H, W, 3|4) array, got shape {a.shape}")
    return np.clip(a[..., :3], 0.0, 1.0)


def crawl_between(first, second, axis: str = "yaw", border: int | None = None) -> float:
    """The crawl of two renders, the second's camera :func:`turned` half a pixel from the first's.

    The mean over the pixels at least `border` pixels from every edge and over RGB (clipped to
    [0, 1]) of ``|second - (first + first shifted by one pixel) / 2|``: the first render resampled
    half a pixel along the turn.

    Parameters
    ----------
    first : Image or array_like, shape (H, W, 3) or (H, W, 4)
        The render of the first camera (its RGB is read).
    second : Image or array_like, shape (H, W, 3) or (H, W, 4)
        The render of the turned camera, the same size.
    axis : {"yaw", "pitch"}, default "yaw"
        Turn about the camera's up (the picture moves left) or about its right (it moves down).
    border : int, optional
        Pixels left out at every edge (default: 1/32 of the smaller side, at least 2).

    Returns
    -------
    float
        The crawl: a mean absolute difference in [0, 1].

    Examples
    --------
    A picture that is a linear ramp is resampled exactly: no crawl.

    >>> import numpy as np
    >>> from vtex.antialias import crawl_between
    >>> x = np.arange(64.0)[None, :, None] * np.ones((48, 1, 3)) / 64
    >>> crawl_between(x, x + 0.5 / 64, "yaw")
    0.0
    >>> round(crawl_between(x, x, "yaw"), 6)  # not turned: half a pixel of the ramp off
    0.007812
    """
    a, b = _rgb(first, "first"), _rgb(second, "second")
    if a.shape != b.shape:
        raise ValueError(f"first and second must have the same size, got {a.shape[:2]} and {b.shape[:2]}")
    _axis(axis)
    h, w = a.shape[:2]
    border = max(2, min(h, w) // 32) if border is None else as_int(border, "border", 1, (min(h, w) - 1) // 2)
    if axis == "yaw":  # second[:, x] sees first at x + 1/2
        resampled = 0.5 * (a[:, :-1] + a[:, 1:])
        diff = np.abs(b[:, :-1] - resampled)  # column x of diff is column x of the picture
        diff = diff[border:h - border, border:w - border]
    else:  # second[y] sees first at y - 1/2
        resampled = 0.5 * (a[:-1] + a[1:])
        diff = np.abs(b[1:] - resampled)  # row y - 1 of diff is row y of the picture
        diff = diff[border - 1:h - 1 - border, border:w - border]
    if diff.size == 0:
        raise ValueError(f"no pixel is {border} pixels away from the border of a {w}x{h} picture; lower border")
    return float(diff.mean())


def crawl(scene: Scene, width: int, height: int, axis: str = "yaw", border: int | None = None, first=None,
          settings: RenderSettings | None = None, *, threads: int | None = None, **options) -> float:
    """The crawl of a scene: :func:`crawl_between` of it and of its camera turned half a pixel.

    Both renders use `settings` and the :func:`vtex.render` keyword `options` (and `threads`).

    Parameters
    ----------
    scene : Scene
        The scene to render.
    width : int
        Image width in pixels.
    height : int
        Image height in pixels.
    axis : {"yaw", "pitch"}, default "yaw"
        Turn about the camera's up (the picture moves left) or about its right (it moves down).
    border : int, optional
        Pixels left out at every edge (default: 1/32 of the smaller side, at least 2).
    first : Image, optional
        The scene rendered before with the same options, which saves its render.
    settings : RenderSettings, optional
        How to render; ``RenderSettings()`` by default.
    threads : int, optional
        Worker threads (default: all cores).
    **options
        Render options by name, changing `settings`.

    Returns
    -------
    float
        The crawl, as :func:`crawl_between` measures it.

    Examples
    --------
    >>> import vtex
    >>> from vtex.antialias import crawl
    >>> tex = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.4), 16)
    >>> scene = vtex.Scene(camera=vtex.Camera(eye=(0.5, -2, 0.5), target=(0.5, 0.5, 0.5)),
    ...                    shells=[vtex.Shell.from_cells(vtex.deform.Affine(), tex)],
    ...                    lights=[vtex.DirectionalLight()])
    >>> aliased, filtered = crawl(scene, 48, 48), crawl(scene, 48, 48, spp=16)
    >>> bool(filtered < aliased)
    True
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a vtex.Scene, got {type(scene).__name__}")
    width, height = check_size(width, height)
    _axis(axis)
    cam = turned(scene.camera, width, height, axis)
    settings = RenderSettings.of(settings, **options)  # checked before the first render
    if first is None:
        first = render(scene, width, height, settings, threads=threads)
    second = render(dataclasses.replace(scene, camera=cam), width, height, settings, threads=threads)
    return crawl_between(first, second, axis, border)

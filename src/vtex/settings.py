"""``RenderSettings``: how to render, checked once for :func:`vtex.render`, scene files, the
command line and the benchmarks; and :func:`check_size`, the rule for image sizes."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from . import _core
from ._checks import as_choice, as_int, as_number, as_size
from .shading import MEANS

__all__ = ["RenderSettings", "check_size", "MAX_PIXELS", "MAX_SHADOW_LOD", "MODES", "SHADINGS", "INTERPOLATIONS",
           "VOLUME_SHADOWS", "FILMS"]

MAX_PIXELS = 64 * 1024 * 1024  # 5.3 GiB of the core's buffers at 84 bytes a pixel (rgba and 17 AOV floats)
MAX_SHADOW_LOD = 16  # coarser than 16 levels above a voxel is above any texel's root
MODES = ("curved", "straight")
SHADINGS = ("auto", "normal", "ellipsoid", "sggx")
INTERPOLATIONS = ("trilinear", "nearest")
VOLUME_SHADOWS = ("cache", "exact")  # and False
FILMS = ("auto", "opaque", "transparent")


def check_size(width, height) -> tuple[int, int]:
    """``(width, height)`` as ints if :func:`vtex.render` can make an image of that size.

    At most 65536 a side and :data:`vtex.settings.MAX_PIXELS` in all, else ValueError; the one place of the rule,
    for scene files and the command line too.

    Parameters
    ----------
    width : int
        Image width in pixels, positive.
    height : int
        Image height in pixels, positive.

    Returns
    -------
    tuple of (int, int)
        ``(width, height)``.

    Examples
    --------
    >>> from vtex.settings import check_size
    >>> check_size(640, 480)
    (640, 480)
    """
    width, height = as_size((width, height))
    if width * height > MAX_PIXELS:
        raise ValueError(f"image size {width}x{height} is {width * height / 2**20:.0f} Mpixel; at most "
                         f"{MAX_PIXELS // 2**20} Mpixel can be rendered in one call (render tiles of it instead)")
    return width, height


def _volume_shadows(value):
    """`value` of ``volume_shadows`` as kept: False, ``"cache"`` (True's meaning) or ``"exact"``."""
    if isinstance(value, (bool, np.bool_)):
        return "cache" if value else False
    if isinstance(value, str) and value in VOLUME_SHADOWS:
        return value
    raise ValueError(f"volume_shadows must be False, True (meaning 'cache'), 'cache' or 'exact', got "
                     f"{type(value).__name__} {value!r}")


@dataclass(frozen=True)
class RenderSettings:
    """How to render: every option of :func:`vtex.render` but the image size, threads and progress.

    The options are checked when the settings are made (the one place of these rules).

    Parameters
    ----------
    mode : {"curved", "straight"}
        ``"curved"`` walks rays through each cell's texel space with Newton crossings (the
        paper's method); ``"straight"`` is the reference path for affine cells only: the same
        octree walk with exact linear crossings and no Newton.
    shading : {"auto", "normal", "ellipsoid", "sggx"}
        ``"auto"`` (the default): ``"normal"`` for the voxels that have a normal (surfaces) and
        ``"ellipsoid"`` for those that have none (fibres, such as :func:`vtex.author.strands`
        makes), their extinction included. ``"normal"``: Phong with each voxel's normal carried
        by ``J^-T`` (the paper's section 3), isotropic occlusion. ``"ellipsoid"``: the paper's
        section 4 (see :mod:`vtex.shading`): Phong averaged over the visible normals of each
        voxel's reflectance ellipsoid carried into the scene by ``J``, and extinction
        proportional to the ellipsoid's apparent area along the ray (fur is more transparent
        along its strands than across them). ``"sggx"``: the same ellipsoids, occlusion and
        shadows, with the sampled mean replaced by closed forms (the SGGX microflake form,
        :func:`vtex.shading.illumination_sggx`): no samples; against the paper's integral its
        diffuse term errs about a third as much as 16 samples do, its highlight by about a
        quarter of the highlight's mean (``docs/core.md``).
    samples : int
        Visible normals per voxel and ray for ``shading="ellipsoid"`` (even: half the apparent
        ellipse is sampled, each sample with its mirror).
    mean : {"exact", "paper"}
        The mean apparent area that normalises the extinction: a quarter of the ellipsoid's
        surface area (Cauchy), or the paper's ``pi/3 (r1 r2 + r2 r3 + r1 r3)``.
    volume_shadows : {False, True, "cache", "exact"}
        Shadows on the voxels themselves (fur shadowing itself, one shell on another). ``False``
        (the default): only meshes receive shadows (from shells, by shadow rays through them,
        and from meshes). ``"exact"``: a curved shadow ray towards each light from every voxel
        that adds to its pixel, through every shell and mesh. ``"cache"`` (what ``True``
        means): per light, the transmittance through the shells is sampled once per render,
        before the pixels, as a deep shadow map (a grid of curved rays from the light's side,
        each keeping its transmittance along its length), and every voxel and mesh point reads
        it (bilinear between the rays, linear along them) instead of casting its own ray;
        meshes still occlude exactly. It costs a fraction of the exact rays (on the gallery's
        fur torus at 384x384, 1.24x the render without volume shadows, its build included,
        against 5.1x) and its shadows are a little softer: the grid has a node per
        shadow-level voxel, or fewer (at most as many rays per light as the frame has pixels;
        its rays then walk a coarser level to match), so the shadows of single strands blur
        (a mean absolute difference of 0.008 from the exact rays' picture there;
        ``docs/core.md``). The same image whatever the threads.
    shadow_lod : int
        Volume shadows are read this many octree levels coarser than the voxel they fall on
        (filtered densities and ellipsoids): fewer crossings, softer shadows. With ``"exact"``
        and `lod`, the shadow rays also keep the primary ray's cone radius where they start,
        and read the level it matches when that is coarser.
    lod : float
        Level of detail by ray cones: each ray is a cone of radius ``lod`` times half a pixel
        (per sample, with supersampling), and the walk stops at the octree level whose voxel
        matches the cone's diameter in texel space (its radius times the largest singular
        value of ``J^-1``), reading filtered values. ``0`` (the default) walks the finest level.
    spp : int
        Samples per pixel, a square ``k^2``: stratified on a ``k x k`` grid, jittered by a hash
        of the pixel, the sample and `seed` (the same image whatever the thread count).
    seed : int
        Seed of that jitter.
    interpolation : {"trilinear", "nearest"}
        How the texel is read between voxel centres. ``"trilinear"`` (the default): density,
        normal, albedo and ellipsoid trilinearly from the eight centres around each point (the
        colours weighted by density), as VTK and Mitsuba read grids, with the optical depth of
        each step integrated exactly along its chord; no voxel facets however close the camera
        comes. ``"nearest"``: each voxel's values throughout it (piecewise constant; facets
        show once a voxel covers more than a pixel).
    refine : float
        Adaptive supersampling: with ``refine > 0`` every pixel is first traced once through its
        centre, and only the pixels whose sample differs from one of their four neighbours' by
        more than `refine` in a channel (red, green, blue or alpha) get the `spp` stratified
        samples: silhouettes and edges are antialiased at a fraction of the cost. ``0`` (the
        default): every pixel gets `spp` samples. The same image whatever the bands or threads.
        The neighbours are compared over the scene's background, whatever the `film`: the same
        samples either way.
    film : {"auto", "opaque", "transparent"}
        Whether the scene's background is part of the picture. ``"auto"`` (the default): the
        EXR is ready to composite (the content's premultiplied colour and its coverage A, over
        no background) while ``Image.rgba`` and the PNG show the colour over
        :attr:`vtex.Scene.background`. ``"opaque"``: the background everywhere, the EXR too
        (a plate: A = 1, the coverage in its ``alpha`` layer). ``"transparent"``: the
        background left out everywhere: ``Image.rgba`` holds the premultiplied colour, the PNG
        the straight colour with the coverage as alpha. ``C + (1 - A) bg`` over the background
        ``bg`` is the opaque picture: the same render in every case (:meth:`vtex.Image.over`);
        see :class:`vtex.Image`.

    Examples
    --------
    >>> import vtex
    >>> s = vtex.RenderSettings(shading="ellipsoid", spp=4)
    >>> s.replace(spp=9).spp, s.spp
    (9, 4)
    >>> dict(s)["shading"]  # it unpacks as render's keyword arguments: render(scene, w, h, **s)
    'ellipsoid'
    >>> vtex.RenderSettings(spp=3)
    Traceback (most recent call last):
    ...
    ValueError: spp must be a square (k x k strata per pixel): 1, 4, 9, 16, ..., got 3
    """

    mode: str = "curved"
    shading: str = "auto"
    samples: int = 16
    mean: str = "exact"
    volume_shadows: bool | str = False
    shadow_lod: int = 1
    lod: float = 0.0
    spp: int = 1
    seed: int = 0
    interpolation: str = "trilinear"
    refine: float = 0.0
    film: str = "auto"

    def __post_init__(self):
        put = lambda name, value: object.__setattr__(self, name, value)  # frozen: normalise in place once
        put("mode", as_choice(self.mode, "mode", MODES))
        put("shading", as_choice(self.shading, "shading", SHADINGS))
        put("interpolation", as_choice(self.interpolation, "interpolation", INTERPOLATIONS))
        samples = as_int(self.samples, "samples", 2, _core.MAX_ELLIPSE_SAMPLES)
        if samples % 2:
            raise ValueError(f"samples must be even (each sample of half the ellipse has a mirror), got {samples}")
        put("samples", samples)
        put("mean", as_choice(self.mean, "mean", MEANS))
        put("volume_shadows", _volume_shadows(self.volume_shadows))
        put("shadow_lod", as_int(self.shadow_lod, "shadow_lod", 0, MAX_SHADOW_LOD))
        put("lod", as_number(self.lod, "lod", low=0))
        spp = as_int(self.spp, "spp", 1, 1024)
        if round(spp ** 0.5) ** 2 != spp:
            raise ValueError(f"spp must be a square (k x k strata per pixel): 1, 4, 9, 16, ..., got {spp}")
        put("spp", spp)
        put("seed", as_int(self.seed, "seed", 0, 2 ** 32 - 1))
        put("refine", as_number(self.refine, "refine", low=0))
        put("film", as_choice(self.film, "film", FILMS))

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The options' names, in order.

        Returns
        -------
        tuple of str
            ``mode``, ``shading``, ``samples``, ... ``film``: the fields of the dataclass.
        """
        return tuple(f.name for f in dataclasses.fields(cls))

    def replace(self, **changes) -> "RenderSettings":
        """These settings with `changes` made (checked as when made); no changes: ``self``.

        Parameters
        ----------
        **changes
            Options by name, with their new values.

        Returns
        -------
        RenderSettings
            New settings (frozen), or ``self`` when there are no changes.

        Raises
        ------
        TypeError
            When a name is not an option.

        Examples
        --------
        >>> import vtex
        >>> vtex.RenderSettings().replace(lod=1).lod
        1.0
        """
        unknown = sorted(set(changes) - set(self.names()))
        if unknown:
            raise TypeError(f"unknown render option(s) {', '.join(map(repr, unknown))}; the options are "
                            f"{', '.join(self.names())}")
        return dataclasses.replace(self, **changes) if changes else self

    # A RenderSettings unpacks as render's keyword arguments: render(scene, w, h, **settings).
    def keys(self) -> tuple[str, ...]:
        """The options' names, so that ``render(scene, w, h, **settings)`` unpacks them.

        Returns
        -------
        tuple of str
            As :meth:`names`.
        """
        return self.names()

    def __getitem__(self, name: str):
        if name not in self.names():
            raise KeyError(name)
        return getattr(self, name)

    @classmethod
    def of(cls, settings: "RenderSettings | None" = None, **changes) -> "RenderSettings":
        """`settings` (default: ``RenderSettings()``) with `changes` made.

        This is how :func:`vtex.render` reads its arguments.

        Parameters
        ----------
        settings : RenderSettings, optional
            The starting settings; ``RenderSettings()`` by default.
        **changes
            Options by name, as for :meth:`replace`.

        Returns
        -------
        RenderSettings
            The settings with the changes.
        """
        if settings is None:
            settings = cls()
        elif not isinstance(settings, cls):
            raise TypeError(f"settings must be a vtex.RenderSettings, got {type(settings).__name__} {settings!r} "
                            "(render options go by keyword: render(scene, w, h, spp=4))")
        return settings.replace(**changes)

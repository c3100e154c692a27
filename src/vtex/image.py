"""Rendered images: linear float RGBA plus arbitrary output variables (AOVs), saved as
OpenEXR (every AOV a layer of the standard names compositors read, the camera's matrices in
the header) or as sRGB PNG with alpha; both read back by :meth:`Image.load`. Writes are atomic.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from ._io import atomic_write as _atomic_write
from ._io import check_regular_file as _check_regular_file
from ._io import check_writable as _check_writable
from ._io import read_regular_file as _read_regular_file
from ._meshio import decode_srgb as _linear
from ._meshio import encode_srgb as _srgb

__all__ = ["Image", "png_bytes", "frame_complete", "FILMS", "NO_CELL"]

FILMS = ("auto", "opaque", "transparent")  # what Image.film may be (RenderSettings.film's choices)

#: The ``cell_id`` layer's value, in an EXR's 32-bit unsigned channel, for "no cell" (the AOV's -1).
NO_CELL = 0xFFFFFFFF


def png_bytes(pixels8: np.ndarray) -> bytes:
    """An 8-bit RGB or RGBA picture as the bytes of a PNG file marked sRGB.

    The file has an ``sRGB`` chunk (perceptual intent) and is written by Pillow: what
    :meth:`Image.save` and the views' screenshots write.

    Parameters
    ----------
    pixels8 : numpy.ndarray of uint8, shape (h, w, 3) or (h, w, 4)
        The picture, row 0 at the top.

    Returns
    -------
    bytes
        The PNG file's contents.

    Examples
    --------
    >>> import numpy as np
    >>> from vtex.image import png_bytes
    >>> data = png_bytes(np.zeros((2, 3, 4), np.uint8))
    >>> data[:8], b"sRGB" in data
    (b'\\x89PNG\\r\\n\\x1a\\n', True)
    """
    from PIL import Image as PILImage
    from PIL import PngImagePlugin

    pixels8 = np.asarray(pixels8)
    if pixels8.dtype != np.uint8 or pixels8.ndim != 3 or pixels8.shape[2] not in (3, 4):
        raise ValueError(f"pixels8 must be uint8 of shape (h, w, 3 or 4), got {pixels8.dtype} {pixels8.shape}")
    info = PngImagePlugin.PngInfo()
    info.add(b"sRGB", b"\x00")  # the colour is sRGB (perceptual rendering intent)
    out = io.BytesIO()  # uint8 (h, w, 3 or 4): Pillow's RGB or RGBA
    PILImage.fromarray(np.ascontiguousarray(pixels8)).save(out, "PNG", pnginfo=info, compress_level=6)
    return out.getvalue()


# OpenEXR holds attribute and channel names of at most 255 bytes (longer ones it truncates, so
# two long AOV names could become one channel); metadata keys are written as "vtex_<key>".
_EXR_NAME_BYTES = 255
_META_PREFIX = "vtex_"
# The AOVs written under the standard layer names of compositors and denoisers; any other AOV
# keeps its name (a three-component one as <name>.R/.G/.B).
_LAYERS = {"depth": "Z", "normal": "N", "position": "P", "albedo": "albedo"}
_XYZ = ("normal", "position")
_VECTOR_SUFFIXES = (("X", "Y", "Z"), ("R", "G", "B"))
_EXR_MAGIC = b"\x76\x2f\x31\x01"
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _check_exr_name(name, what: str, limit: int = _EXR_NAME_BYTES) -> str:
    """`name` if OpenEXR can hold it unchanged as a name: a non-empty str, no NUL, at most `limit`
    bytes of UTF-8; else ValueError (TypeError for a non-string) naming it."""
    if not isinstance(name, str):
        raise TypeError(f"{what} must be a str, got {type(name).__name__} {name!r}")
    if not name or "\0" in name:
        raise ValueError(f"{what} {name[:80]!r} must be non-empty and hold no NUL character")
    size = len(name.encode("utf-8", "surrogatepass"))
    if size > limit:
        raise ValueError(f"{what} {name[:40]!r}... is {size} bytes of UTF-8; OpenEXR names hold at most {limit}")
    return name


def _channel_names(name: str, components: int) -> list[str]:
    """The EXR channels of AOV `name` with 1 or 3 `components`."""
    layer = _LAYERS.get(name, name)
    if components == 1:
        return [layer]
    return [f"{layer}.{s}" for s in _VECTOR_SUFFIXES[0 if name in _XYZ else 1]]


def _matrix(m, what: str) -> np.ndarray | None:
    if m is None:
        return None
    m = np.asarray(m, np.float64)
    if m.shape != (4, 4) or not np.all(np.isfinite(m)):
        raise ValueError(f"{what} must be a finite (4, 4) matrix or None, got shape {m.shape}")
    return m


class Image:
    """A rendered frame: colour, coverage, the AOVs and the camera that saw them.

    Parameters
    ----------
    rgba : (H, W, 4) array
        Linear RGB and A, the coverage of the content (1 where something opaque or dense was
        hit, 0 where the ray saw nothing). With ``film="opaque"`` or ``"auto"`` the RGB is the
        colour as shown, composited over the scene's background; with ``film="transparent"``
        it is the content's own contribution, premultiplied by its coverage (0 where A is 0).
    aovs : dict of (H, W) or (H, W, 3) arrays, optional
        Kept as float32. A render's (:func:`vtex.render`): ``depth`` (distance along the ray
        where the pixel became half covered, inf if never), ``normal`` (the unit scene-space
        normal the shading used there, facing the camera), ``position`` (the scene point there),
        ``albedo`` (the albedo there; the three are 0 where ``depth`` is inf), ``alpha`` (the
        coverage, rgba's A), ``evals`` (evaluations of T/J), ``crossings`` (slice crossings),
        ``cell_id`` (the first cell the ray entered, -1 for none: whole numbers) and ``stuck``.
    metadata : dict, optional
        Written into the EXR header as strings ``vtex_<key>``.
    film : {"auto", "opaque", "transparent"}
        How the colour relates to the background: see `rgba`. ``"auto"`` images also hold
        `content` and write it to the EXR, which is then a transparent film's.
    content : (H, W, 3) array, optional
        With ``film="auto"`` (required there): the content's premultiplied colour without the
        background, what the EXR's ``R G B`` hold (A the coverage).
    world_to_camera, world_to_ndc : (4, 4) arrays, optional
        The camera's matrices as OpenEXR's standard attributes hold them
        (:meth:`vtex.Camera.world_to_camera`, :meth:`vtex.Camera.world_to_ndc`); a render
        sets them and the EXR header carries them.

    Notes
    -----
    The EXR's channels: ``R G B A`` (premultiplied by A: with an auto film the content without
    the background; with an opaque film the background fills every pixel, so A is 1 and the
    content's coverage is the ``alpha`` layer), ``Z``
    (depth), ``N.X N.Y N.Z`` (normal), ``P.X P.Y P.Z`` (position), ``albedo.R albedo.G albedo.B``,
    and vtex's own ``alpha``, ``evals``, ``crossings``, ``stuck`` (float) and ``cell_id`` (32-bit
    unsigned: the cell's index, :data:`NO_CELL` = 0xFFFFFFFF for -1); any other AOV keeps its
    name (a three-component one as ``<name>.R .G .B``). The PNG is 8-bit sRGB RGBA: with an
    auto or opaque film the colour as shown and alpha 255; with a transparent film the straight
    (un-premultiplied) colour and the coverage as alpha.

    Examples
    --------
    >>> import numpy as np, vtex, tempfile, os
    >>> img = vtex.Image(np.ones((2, 3, 4), np.float32), {"depth": np.zeros((2, 3), np.float32)})
    >>> with tempfile.TemporaryDirectory() as d:
    ...     _ = img.save(os.path.join(d, "x.png")), img.save(os.path.join(d, "x.exr"))
    ...     back = vtex.Image.load(os.path.join(d, "x.exr"))
    ...     sorted(os.listdir(d)), sorted(back.aovs)
    (['x.exr', 'x.png'], ['alpha', 'depth'])
    """

    def __init__(self, rgba: np.ndarray, aovs: dict | None = None, metadata: dict | None = None, *,
                 film: str = "opaque", content=None, world_to_camera=None, world_to_ndc=None):
        rgba = np.asarray(rgba, dtype=np.float32)
        if rgba.ndim != 3 or rgba.shape[2] != 4:
            raise ValueError(f"rgba must have shape (H, W, 4), got {rgba.shape}")
        if film not in FILMS:
            raise ValueError(f"film must be one of {list(FILMS)}, got {film!r}")
        self.rgba = rgba
        self.film = film
        if (content is None) != (film != "auto"):
            raise ValueError("content (the premultiplied colour without background) is given with film='auto' "
                             f"and only then; got film={film!r} and content {'None' if content is None else 'given'}")
        self.content = None if content is None else np.asarray(content, np.float32)
        if self.content is not None and self.content.shape != (*rgba.shape[:2], 3):
            raise ValueError(f"content must have shape {(*rgba.shape[:2], 3)}, got {self.content.shape}")
        self.aovs = {}
        channels = {"R", "G", "B", "A"}
        for name, a in (aovs or {}).items():
            _check_exr_name(name, "AOV name")
            a = np.asarray(a, dtype=np.float32)
            if a.shape not in (rgba.shape[:2], (*rgba.shape[:2], 3)):
                raise ValueError(f"AOV {name!r} must have shape {rgba.shape[:2]} or {(*rgba.shape[:2], 3)}, "
                                 f"got {a.shape}")
            for c in _channel_names(name, 1 if a.ndim == 2 else 3):
                if c in channels:
                    other = "a colour channel" if c in ("R", "G", "B", "A") else "another AOV"
                    raise ValueError(f"AOV name {name!r} clashes with {other} in the EXR (both are written as "
                                     f"channel {c!r}); rename it")
                _check_exr_name(c, "AOV name")
                channels.add(c)
            if name == "cell_id":
                self._check_cell_ids(a)
            self.aovs[name] = a
        self.metadata = dict(metadata or {})
        self.world_to_camera = _matrix(world_to_camera, "world_to_camera")
        self.world_to_ndc = _matrix(world_to_ndc, "world_to_ndc")
        self._check_metadata()

    @staticmethod
    def _check_cell_ids(a: np.ndarray) -> None:
        bad = ~(np.isfinite(a) & (a == np.round(a)) & (a >= -1) & (a < NO_CELL))
        if bad.any():
            y, x = np.argwhere(bad)[0][:2]
            raise ValueError(f"AOV 'cell_id' must hold whole numbers from -1 (no cell) up (the EXR keeps them as "
                             f"32-bit unsigned integers), got {float(a[y, x])} at x={x}, y={y}")

    def _check_metadata(self) -> None:
        for key in self.metadata:
            _check_exr_name(key, "metadata key", _EXR_NAME_BYTES - len(_META_PREFIX))

    @property
    def width(self) -> int:
        """The image's width in pixels."""
        return self.rgba.shape[1]

    @property
    def height(self) -> int:
        """The image's height in pixels."""
        return self.rgba.shape[0]

    def over(self, background) -> "Image":
        """This image composited over a `background` colour with the standard over operator.

        ``C + (1 - A) background``: an opaque film's image (A still the coverage). A transparent render
        over the scene's background is the opaque render of it.

        Parameters
        ----------
        background : (3,) colour
            Linear RGB.

        Returns
        -------
        Image
            An opaque-film image, with the same AOVs, metadata and camera matrices.

        Raises
        ------
        ValueError
            When this image's film is opaque already.

        Examples
        --------
        >>> import numpy as np, vtex
        >>> img = vtex.Image([[[0.25, 0.0, 0.0, 0.5]]], film="transparent")
        >>> img.over((0.0, 0.0, 1.0)).rgba.tolist()
        [[[0.25, 0.0, 0.5, 0.5]]]
        """
        if self.film == "opaque":
            raise ValueError("over: this image's film is opaque (its colour has a background already); render "
                             "with film='auto' or 'transparent' to composite it")
        bg = np.asarray(background, np.float32)
        if bg.shape != (3,) or not np.all(np.isfinite(bg)):
            raise ValueError(f"background must be a finite RGB colour (3 numbers), got {background!r}")
        rgba = self.rgba.copy()
        if self.film == "auto":
            rgba[..., :3] = self.content
        rgba[..., :3] += (1 - rgba[..., 3:]) * bg
        return Image(rgba, self.aovs, self.metadata, film="opaque", world_to_camera=self.world_to_camera,
                     world_to_ndc=self.world_to_ndc)

    def to_srgb8(self) -> np.ndarray:
        """The colour as 8-bit sRGB: linear RGB clipped to [0, 1] and encoded with the sRGB curve.

        Returns
        -------
        numpy.ndarray of uint8, shape (H, W, 3)
            The encoded colour.
        """
        return np.round(_srgb(self.rgba[..., :3]) * 255).astype(np.uint8)

    def __repr__(self) -> str:
        """One line: size, film, AOVs, render time.

        Examples
        --------
        >>> import numpy as np, vtex
        >>> vtex.Image(np.zeros((2, 3, 4)), {"depth": np.zeros((2, 3))})
        vtex.Image(3x2, film='opaque', aovs=['depth'])
        """
        took = f", {self.metadata['seconds']} s" if "seconds" in self.metadata else ""
        return f"vtex.Image({self.width}x{self.height}, film={self.film!r}, aovs={list(self.aovs)}{took})"

    def _repr_png_(self) -> bytes:
        """The PNG of the picture, as Jupyter shows an image inline (:meth:`save`'s ``.png``)."""
        return png_bytes(self.to_srgba8())

    def to_srgba8(self) -> np.ndarray:
        """The PNG's pixels, 8-bit sRGB and alpha.

        With an opaque film, :meth:`to_srgb8` and alpha 255; with a transparent one the straight
        colour (RGB over A, 0 where A is 0) in sRGB and the coverage as alpha.

        Returns
        -------
        numpy.ndarray of uint8, shape (H, W, 4)
            The RGBA pixels.
        """
        if self.film != "transparent":
            return np.concatenate([self.to_srgb8(), np.full((*self.rgba.shape[:2], 1), 255, np.uint8)], axis=2)
        a = np.clip(self.rgba[..., 3:], 0, 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            straight = np.where(a > 0, self.rgba[..., :3] / a, 0)
        return np.concatenate([np.round(_srgb(straight) * 255), np.round(a * 255)], axis=2).astype(np.uint8)

    def save(self, path) -> Path:
        """Write ``.exr`` (every channel) or ``.png`` (8-bit sRGB with alpha), atomically.

        The EXR's channels are described in the class's notes; a PNG refuses non-finite pixels.

        Parameters
        ----------
        path : str or os.PathLike
            The file; its extension, ``.exr`` or ``.png``, picks the format.

        Returns
        -------
        pathlib.Path
            The path written.
        """
        path = _check_writable(path)
        ext = path.suffix.lower()
        self._check_metadata()  # metadata is a plain dict: it may have changed since construction
        if ext == ".exr":
            self._check_exr()
            _atomic_write(path, self._write_exr)
        elif ext == ".png":
            bad = ~np.isfinite(self.rgba)
            if bad.any():  # an 8-bit PNG has no NaN: they would be written as black, silently
                pixels = int(bad.any(axis=2).sum())
                y, x = np.argwhere(bad.any(axis=2))[0]
                raise ValueError(f"cannot write {path}: {pixels} pixels have non-finite RGBA values (the first at "
                                 f"x={x}, y={y}: {self.rgba[y, x].tolist()}); save as .exr to keep them")
            data = png_bytes(self.to_srgba8())
            _atomic_write(path, lambda tmp: Path(tmp).write_bytes(data))
        else:
            raise ValueError(f"cannot write {path}: unknown image type {ext!r}; use .exr or .png")
        return path

    def _check_exr(self) -> None:
        """Refuse, before any file is opened, what the EXR could not hold as it is."""
        if self.film == "opaque" and "alpha" in self.aovs and not np.array_equal(self.aovs["alpha"],
                                                                                 self.rgba[..., 3], equal_nan=True):
            raise ValueError("the AOV 'alpha' differs from rgba's A: an opaque film's EXR holds A = 1 and the "
                             "coverage, rgba's A, as its alpha layer; rename the AOV")
        if "cell_id" in self.aovs:
            self._check_cell_ids(self.aovs["cell_id"])  # the AOV's array may have changed since construction

    def _exr(self) -> tuple[dict, dict]:
        """The EXR's channels and header (checked by :meth:`_check_exr`)."""
        import OpenEXR

        rgba = self.rgba
        colour = self.content if self.film == "auto" else rgba[..., :3]
        channels = {name: np.ascontiguousarray(colour[..., i]) for i, name in enumerate("RGB")}
        if self.film == "opaque":  # the background covers every pixel; the content's coverage is `alpha`
            channels["A"] = np.ones(rgba.shape[:2], np.float32)
            channels["alpha"] = np.ascontiguousarray(rgba[..., 3])
        else:
            channels["A"] = np.ascontiguousarray(rgba[..., 3])
        for name, a in self.aovs.items():
            if name == "cell_id":
                ids = a.astype(np.int64)
                ids[ids < 0] = NO_CELL
                channels["cell_id"] = ids.astype(np.uint32)
                continue
            planes = [a] if a.ndim == 2 else [a[..., i] for i in range(3)]
            for c, plane in zip(_channel_names(name, len(planes)), planes):
                channels[c] = np.ascontiguousarray(plane)
        header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
        for attr, m in (("worldToCamera", self.world_to_camera), ("worldToNDC", self.world_to_ndc)):
            if m is not None:
                header[attr] = np.asarray(m, np.float32)
        header[f"{_META_PREFIX}film"] = "transparent" if self.film == "auto" else self.film  # what the file holds
        for k, v in self.metadata.items():
            header[f"{_META_PREFIX}{k}"] = str(v)
        return channels, header

    def _write_exr(self, tmp: str) -> None:
        import OpenEXR

        channels, header = self._exr()
        with OpenEXR.File(header, channels) as f:
            f.write(tmp)

    @classmethod
    def load(cls, path) -> "Image":
        """An image read from an ``.exr`` or ``.png`` file.

        EXR: every channel comes back as :meth:`save` wrote it (the layers of the class's notes
        into `rgba` and `aovs`, the ``vtex_`` header entries into `metadata` as strings, the
        film, the camera matrices), and any other file's channels too: ``name.X/.Y/.Z`` or
        ``name.R/.G/.B`` triples as (H, W, 3) AOVs, the others by name, as float32 (R, G, B
        missing: 0, A missing: 1). PNG: the colour linearised from sRGB; a PNG with alpha
        below 255 somewhere is a transparent film (RGB premultiplied by it), else an opaque
        one with A = 1 (a PNG does not keep the coverage under an opaque film).

        Parameters
        ----------
        path : str or os.PathLike
            An ``.exr`` or ``.png`` file.

        Returns
        -------
        Image
            The picture, its AOVs, metadata, film and camera matrices as the file holds them.

        Examples
        --------
        >>> import numpy as np, vtex, tempfile, os
        >>> img = vtex.Image(np.full((1, 2, 4), 0.5, np.float32), film="transparent")
        >>> with tempfile.TemporaryDirectory() as d:
        ...     back = vtex.Image.load(img.save(os.path.join(d, "x.png")))
        >>> back.film, back.rgba.round(2).tolist()
        ('transparent', [[[0.5, 0.5, 0.5, 0.5], [0.5, 0.5, 0.5, 0.5]]])
        """
        path = _check_regular_file(path, "image file")
        ext = path.suffix.lower()
        if ext == ".exr":
            return cls._load_exr(path)
        if ext == ".png":
            return cls._load_png(path)
        raise ValueError(f"cannot read {path}: unknown image type {ext!r}; Image.load reads .exr and .png")

    @classmethod
    def _load_png(cls, path: Path) -> "Image":
        from PIL import Image as PILImage

        data = _read_regular_file(path, "image file")
        if not data.startswith(_PNG_MAGIC):
            raise ValueError(f"image file {path} is not a PNG file (no PNG signature)")
        try:
            with PILImage.open(io.BytesIO(data)) as im:
                im.load()  # decode now: a truncated file fails here, not later
                pixels = np.asarray(im.convert("RGBA"))
        except (OSError, SyntaxError, ValueError, EOFError) as exc:
            raise ValueError(f"image file {path} is not a readable PNG file ({exc}): a truncated or corrupt "
                             "file") from None
        a = pixels[..., 3:].astype(np.float64) / 255
        rgb = _linear(pixels[..., :3] / 255.0)
        if np.all(pixels[..., 3] == 255):
            return cls(np.concatenate([rgb, a], axis=2), film="opaque")
        return cls(np.concatenate([rgb * a, a], axis=2), film="transparent")

    @classmethod
    def _load_exr(cls, path: Path) -> "Image":
        import OpenEXR

        with open(path, "rb") as fh:
            if fh.read(4) != _EXR_MAGIC:
                raise ValueError(f"image file {path} is not an OpenEXR file (no EXR magic number)")
        try:
            with OpenEXR.File(str(path), separate_channels=True) as f:
                header = dict(f.header())
                raw = {name: ch.pixels for name, ch in f.channels().items()}
        except (RuntimeError, OSError, ValueError, TypeError) as exc:
            raise ValueError(f"image file {path} is not a readable OpenEXR file ({exc}): a truncated or corrupt "
                             "file") from None
        if any(p.ndim != 2 for p in raw.values()):
            raise ValueError(f"image file {path}: Image.load reads single-part scanline EXRs with 2D channels")
        if not raw:
            raise ValueError(f"image file {path} holds no channels")
        shape = next(iter(raw.values())).shape
        planes = {}
        for name, p in raw.items():
            if name == "cell_id" and p.dtype == np.uint32:
                ids = p.astype(np.int64)
                ids[p == NO_CELL] = -1
                planes[name] = ids.astype(np.float32)
            else:
                planes[name] = np.asarray(p, np.float32)
        film = str(header.get(f"{_META_PREFIX}film", "transparent"))
        film = film if film in FILMS else "transparent"
        rgba = np.zeros((*shape, 4), np.float32)
        for i, c in enumerate("RGBA"):
            rgba[..., i] = planes.pop(c) if c in planes else (1.0 if c == "A" else 0.0)
        if film == "opaque" and "alpha" in planes:
            rgba[..., 3] = planes["alpha"]  # A is 1 there; the coverage is the alpha layer
        inverse = {layer: name for name, layer in _LAYERS.items()}
        aovs = {}
        for name in list(planes):
            if name not in planes:
                continue
            layer, dot, suffix = name.rpartition(".")
            for suffixes in _VECTOR_SUFFIXES:
                names = [f"{layer}.{s}" for s in suffixes]
                if dot and suffix in suffixes and all(n in planes for n in names):
                    key = inverse.get(layer, layer)
                    aovs[key if key not in planes and key not in aovs else layer] = np.stack(
                        [planes.pop(n) for n in names], axis=2)
                    break
            else:
                key = "depth" if name == "Z" and "depth" not in planes else name
                aovs[key] = planes.pop(name)
        metadata = {k[len(_META_PREFIX):]: v for k, v in header.items()
                    if isinstance(k, str) and k.startswith(_META_PREFIX) and k != f"{_META_PREFIX}film"}
        matrices = {attr: np.asarray(header[key], np.float64) if key in header else None
                    for attr, key in (("world_to_camera", "worldToCamera"), ("world_to_ndc", "worldToNDC"))}
        return cls(rgba, aovs, metadata, film=film, **matrices)


def frame_complete(path) -> bool:
    """Whether `path` is an image file that exists and reads back whole.

    What ``vtex render --resume`` and ``vtex.distributed.render_frames(resume=True)`` skip.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.png`` or ``.exr`` file.

    Returns
    -------
    bool
        True when :meth:`Image.load` reads it.
    """
    path = Path(path)
    if not path.is_file():
        return False
    try:
        Image.load(path)
    except Exception:  # truncated, corrupt, or not an image: render it again
        return False
    return True

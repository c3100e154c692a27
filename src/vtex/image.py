"""Rendered images: linear float RGBA plus arbitrary output variables (AOVs), saved as
OpenEXR (every AOV an extra channel) or as tone-mapped sRGB PNG. Writes are atomic."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

from ._io import atomic_write as _atomic_write
from ._io import check_writable as _check_writable
from ._meshio import encode_srgb as _srgb

__all__ = ["Image", "png_bytes"]


def png_bytes(rgb8: np.ndarray) -> bytes:
    """An 8-bit RGB or RGBA picture ``(h, w, 3 or 4)`` as the bytes of a PNG file (no filter,
    deflated; what :meth:`Image.save` and the views' screenshots write).

    Examples
    --------
    >>> import numpy as np
    >>> from vtex.image import png_bytes
    >>> png_bytes(np.zeros((2, 3, 3), np.uint8))[:8]
    b'\\x89PNG\\r\\n\\x1a\\n'
    """
    h, w, c = rgb8.shape
    raw = b"".join(b"\x00" + rgb8[y].tobytes() for y in range(h))  # filter type 0 per row

    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)
    colour_type = {3: 2, 4: 6}[c]
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, colour_type, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))


# OpenEXR holds attribute and channel names of at most 255 bytes (longer ones it truncates, so
# two long AOV names could become one channel); metadata keys are written as "vtex_<key>".
_EXR_NAME_BYTES = 255
_META_PREFIX = "vtex_"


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


class Image:
    """A rendered frame.

    Attributes
    ----------
    rgba : (H, W, 4) float32
        Linear RGB composited over the scene background, and A the coverage of the scene's
        content (1 where something opaque or dense was hit).
    aovs : dict of (H, W) float32
        ``depth`` (distance along the ray where the pixel became half covered, inf if never),
        ``evals`` (evaluations of T/J), ``crossings`` (slice crossings), ``cell_id``
        (first cell the ray entered, -1 for none), ``alpha``.

    Examples
    --------
    >>> import numpy as np, vtex, tempfile, os
    >>> img = vtex.Image(np.ones((2, 3, 4), np.float32), {"depth": np.zeros((2, 3), np.float32)})
    >>> with tempfile.TemporaryDirectory() as d:
    ...     _ = img.save(os.path.join(d, "x.png")), img.save(os.path.join(d, "x.exr"))
    ...     sorted(os.listdir(d))
    ['x.exr', 'x.png']
    """

    def __init__(self, rgba: np.ndarray, aovs: dict | None = None, metadata: dict | None = None):
        rgba = np.asarray(rgba, dtype=np.float32)
        if rgba.ndim != 3 or rgba.shape[2] != 4:
            raise ValueError(f"rgba must have shape (H, W, 4), got {rgba.shape}")
        self.rgba = rgba
        self.aovs = {}
        for name, a in (aovs or {}).items():
            a = np.asarray(a, dtype=np.float32)
            if a.shape != rgba.shape[:2]:
                raise ValueError(f"AOV {name!r} must have shape {rgba.shape[:2]}, got {a.shape}")
            if name in ("R", "G", "B", "A"):
                raise ValueError(f"AOV name {name!r} clashes with a colour channel")
            self.aovs[_check_exr_name(name, "AOV name")] = a
        self.metadata = dict(metadata or {})
        self._check_metadata()

    def _check_metadata(self) -> None:
        for key in self.metadata:
            _check_exr_name(key, "metadata key", _EXR_NAME_BYTES - len(_META_PREFIX))

    @property
    def width(self) -> int:
        return self.rgba.shape[1]

    @property
    def height(self) -> int:
        return self.rgba.shape[0]

    def to_srgb8(self) -> np.ndarray:
        """(H, W, 3) uint8: linear RGB clipped to [0, 1] and encoded with the sRGB curve."""
        return np.round(_srgb(self.rgba[..., :3]) * 255).astype(np.uint8)

    def save(self, path) -> Path:
        """Write ``.exr`` (float channels R, G, B, A and one per AOV) or ``.png`` (sRGB), atomically."""
        path = _check_writable(path)
        ext = path.suffix.lower()
        self._check_metadata()  # metadata is a plain dict: it may have changed since construction
        if ext == ".exr":
            _atomic_write(path, self._write_exr)
        elif ext == ".png":
            bad = ~np.isfinite(self.rgba)
            if bad.any():  # an 8-bit PNG has no NaN: they would be written as black, silently
                pixels = int(bad.any(axis=2).sum())
                y, x = np.argwhere(bad.any(axis=2))[0]
                raise ValueError(f"cannot write {path}: {pixels} pixels have non-finite RGBA values (the first at "
                                 f"x={x}, y={y}: {self.rgba[y, x].tolist()}); save as .exr to keep them")
            data = png_bytes(self.to_srgb8())
            _atomic_write(path, lambda tmp: Path(tmp).write_bytes(data))
        else:
            raise ValueError(f"cannot write {path}: unknown image type {ext!r}; use .exr or .png")
        return path

    def _write_exr(self, tmp: str) -> None:
        import OpenEXR

        channels = {name: np.ascontiguousarray(self.rgba[..., i]) for i, name in enumerate("RGBA")}
        channels.update({name: np.ascontiguousarray(a) for name, a in self.aovs.items()})
        header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
        for k, v in self.metadata.items():
            header[f"{_META_PREFIX}{k}"] = str(v)
        with OpenEXR.File(header, channels) as f:
            f.write(tmp)

"""The ``.vtex`` codec, below the :class:`~vtex.Texel` that uses it: the format's rules
(:func:`texel_problem`), the writer and the validating reader. The layout and the rules are
described in :mod:`vtex.fileformat`, the public face, which builds texels with it.
"""

from __future__ import annotations

import json
import math
import struct
import zlib
from pathlib import Path

import numpy as np

from . import _core
from ._io import atomic_write, check_writable, read_regular_file
from .sggx import is_sggx

__all__ = ["TexelFileError", "save_texel", "load", "texel_to_bytes", "decode", "check_texel", "texel_problem",
           "ARRAYS", "MAGIC", "VERSION"]

MAGIC = b"VTEX\x00\r\n\x1a"
VERSION = 1
_MAX_HEADER = 1 << 20
# name: (dtype, columns) per node; the order is the order in the file.
ARRAYS = {"child": ("<i4", None), "density": ("<f4", None), "normal": ("<f4", 3), "albedo": ("<f4", 3),
           "level_of": ("i1", None), "sggx": ("<f4", 6)}


class TexelFileError(ValueError):
    """A ``.vtex`` file that cannot be read: truncated, corrupted or not a texel file."""

    __module__ = "vtex.fileformat"  # its public home: tracebacks and pickles name it there


def _nonfinite(value, where: str = "metadata") -> str | None:
    """Where `value` holds a number that is not finite (JSON has no inf or NaN), or None."""
    if isinstance(value, float) and not math.isfinite(value):
        return f"{where} is {value}"
    if isinstance(value, dict):
        items = value.items()
    elif isinstance(value, (list, tuple)):
        items = enumerate(value)
    else:
        return None
    for k, v in items:
        found = _nonfinite(v, f"{where}[{k!r}]")
        if found:
            return found
    return None


def _jsonable(value):
    """Metadata must round-trip through JSON: refuse what would not, naming the key."""
    try:
        bad = _nonfinite(value)
    except RecursionError:
        bad = None  # json.dumps below names the problem
    if bad:
        raise ValueError(f"texel metadata must hold finite numbers only: {bad}")
    try:
        return json.loads(json.dumps(value, allow_nan=False))
    except (TypeError, ValueError, RecursionError) as exc:
        raise ValueError(f"texel metadata must be plain JSON (str, numbers, lists, dicts): {exc}") from exc


def check_texel(texel) -> None:
    """Refuse, with ValueError, a texel that the loader would refuse.

    The rules are those of :func:`texel_problem`, and metadata that JSON holds (finite numbers).

    Parameters
    ----------
    texel : Texel
        The texel to check.

    Raises
    ------
    ValueError
        Naming the first rule broken.
    """
    problem = texel_problem({name: getattr(texel, name) for name in ARRAYS}, texel.resolution)
    if problem:
        raise ValueError(f"invalid texel: {problem}")
    _jsonable(texel.metadata)


def save_texel(texel, path) -> Path:
    """Write `texel` to `path` atomically (a temporary file beside it, then a rename).

    Parameters
    ----------
    texel : Texel
        The texel; checked by :func:`check_texel` before the disk is touched.
    path : str or os.PathLike
        The ``.vtex`` file to write.

    Returns
    -------
    pathlib.Path
        `path`.
    """
    path = check_writable(path)
    check_texel(texel)  # refuse before touching the disk

    def write(tmp):
        with open(tmp, "wb") as fh:
            _write(texel, fh)
    atomic_write(path, write)
    return path


def _write(texel, fh) -> None:
    arrays = {name: np.ascontiguousarray(getattr(texel, name), dtype=dt) for name, (dt, _) in ARRAYS.items()}
    meta = _jsonable(texel.metadata)
    # The header's size depends on the offsets it lists: fix the offsets against a generous bound.
    probe = {"format": "vtex", "version": VERSION, "resolution": int(texel.resolution), "nodes": len(texel.child),
             "arrays": {n: {"dtype": a.dtype.str, "shape": list(a.shape), "offset": 2**62, "nbytes": a.nbytes,
                            "crc32": 2**32 - 1} for n, a in arrays.items()}, "metadata": meta}
    start = len(MAGIC) + 4 + len(json.dumps(probe).encode()) + 4 + 64
    offset, entries = -(-start // 8) * 8, {}
    for name, a in arrays.items():
        entries[name] = {"dtype": a.dtype.str, "shape": list(a.shape), "offset": offset, "nbytes": a.nbytes,
                         "crc32": zlib.crc32(a.tobytes())}
        offset = -(-(offset + a.nbytes) // 8) * 8
    blob = json.dumps(dict(probe, arrays=entries)).encode()
    assert len(MAGIC) + 4 + len(blob) + 4 <= start
    written = fh.write(MAGIC + struct.pack("<I", len(blob)) + blob + struct.pack("<I", zlib.crc32(blob)))
    for name, a in arrays.items():
        written += fh.write(b"\0" * (entries[name]["offset"] - written))
        written += fh.write(a.tobytes())


def _no_constants(name):
    raise ValueError(f"{name} is not a number a texel file may hold")


def _fail(path, problem: str):
    raise TexelFileError(f"{path}: {problem}")


def load(path, make):
    """Read and validate a ``.vtex`` file into ``make(...)`` (see :func:`decode`)."""
    path = Path(path)
    return decode(read_regular_file(path, "texel file", TexelFileError), path, make)


def texel_to_bytes(texel) -> bytes:
    """The ``.vtex`` encoding of a texel, in memory (what :func:`save_texel` writes).

    Parameters
    ----------
    texel : Texel
        The texel; checked by :func:`check_texel`.

    Returns
    -------
    bytes
        The file's contents.
    """
    import io

    check_texel(texel)
    buf = io.BytesIO()
    _write(texel, buf)
    return buf.getvalue()


def decode(data: bytes, path, make):
    """Decode and validate ``.vtex`` bytes into ``make(child, density, normal, albedo, level_of,
    resolution, metadata, sggx=sggx)`` (the :class:`~vtex.Texel` constructor, which checks the
    values and the octree); `path` names the source in errors."""
    if len(data) < len(MAGIC) + 4 or data[:len(MAGIC)] != MAGIC:
        _fail(path, "not a .vtex file (wrong magic bytes)")
    (length,) = struct.unpack("<I", data[len(MAGIC):len(MAGIC) + 4])
    if length > _MAX_HEADER or len(MAGIC) + 8 + length > len(data):
        _fail(path, f"truncated or corrupted header (says {length} bytes, the file has {len(data)})")
    blob = data[len(MAGIC) + 4:len(MAGIC) + 4 + length]
    (crc,) = struct.unpack("<I", data[len(MAGIC) + 4 + length:len(MAGIC) + 8 + length])
    if zlib.crc32(blob) != crc:
        _fail(path, "the header is corrupted (checksum mismatch)")
    try:
        header = json.loads(blob.decode("utf-8"), parse_constant=_no_constants)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:  # JSONDecodeError is a ValueError
        _fail(path, f"corrupted header ({type(exc).__name__}: {str(exc)[:200]})")
    if not isinstance(header, dict) or header.get("format") != "vtex":
        _fail(path, "the header does not describe a vtex texel")
    version = header.get("version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        _fail(path, f"bad format version {version!r}")
    if version > VERSION:
        _fail(path, f"format version {version} is newer than this vtex reads ({VERSION}); upgrade vtex")
    n, m = header.get("resolution"), header.get("nodes")
    if not (isinstance(m, int) and not isinstance(m, bool) and m >= 1):
        _fail(path, f"bad node count {m!r}")
    entries = header.get("arrays")
    meta = header.get("metadata", {})
    if not isinstance(entries, dict) or not isinstance(meta, dict):
        _fail(path, "the header's arrays or metadata are not tables")
    try:
        bad = _nonfinite(meta)
    except RecursionError:
        bad = "metadata nested too deeply"
    if bad:  # 1e999 parses as inf, which no save could write back
        _fail(path, f"metadata with a number that is not finite: {bad}")
    arrays, spans = {}, []
    header_end = len(MAGIC) + 8 + length
    for name, (dt, cols) in ARRAYS.items():
        e = entries.get(name)
        shape = [m] if cols is None else [m, cols]
        if not isinstance(e, dict):
            _fail(path, f"array {name!r} is missing")
        if e.get("dtype") != np.dtype(dt).str or e.get("shape") != shape:
            _fail(path, f"array {name!r} has dtype {e.get('dtype')!r} and shape {e.get('shape')!r}; "
                        f"expected {np.dtype(dt).str!r} and {shape}")
        nbytes = int(np.prod(shape)) * np.dtype(dt).itemsize
        off = e.get("offset")
        if e.get("nbytes") != nbytes or not isinstance(off, int) or off < header_end or off + nbytes > len(data):
            _fail(path, f"array {name!r} lies outside the file's data section (truncated?)")
        if off % 8:
            _fail(path, f"array {name!r} is not 8-byte aligned")
        spans.append((off, off + nbytes, name, dt, shape, e.get("crc32")))
    spans.sort()
    for a, b in zip(spans, spans[1:]):
        if b[0] < a[1]:
            _fail(path, f"arrays {a[2]!r} and {b[2]!r} overlap")
    for off, end, name, dt, shape, crc in spans:
        raw = data[off:end]
        if zlib.crc32(raw) != crc:
            _fail(path, f"array {name!r} is corrupted (checksum mismatch)")
        arrays[name] = np.frombuffer(raw, dtype=dt).reshape(shape).copy()
    for a in arrays.values():
        a.setflags(write=False)
    try:  # the constructor checks the values and the octree (texel_problem)
        return make(arrays["child"], arrays["density"], arrays["normal"], arrays["albedo"], arrays["level_of"], n,
                    dict(meta), sggx=arrays["sggx"])
    except ValueError as exc:
        _fail(path, str(exc).removeprefix("invalid texel: "))


def texel_problem(a: dict, n) -> str | None:
    """The first rule of the ``.vtex`` format that arrays `a` and resolution `n` break, or None.

    One set of rules for every texel: the loader refuses a file that breaks one, the
    :class:`~vtex.Texel` constructor and the savers refuse a texel that does.

    Parameters
    ----------
    a : dict of str to numpy.ndarray
        ``child``, ``density``, ``normal``, ``albedo``, ``level_of`` and ``sggx``, in their file
        dtypes and shapes.
    n : int
        The resolution: a power of two in [1, 512].

    Returns
    -------
    str or None
        What is wrong, in words; None when the arrays keep every rule.
    """
    if not (isinstance(n, (int, np.integer)) and not isinstance(n, bool) and 1 <= n <= 512 and n & (n - 1) == 0):
        return f"bad resolution {n!r} (a power of two in [1, 512])"
    m = len(a["child"])
    if m < 1:
        return "no nodes (an octree has at least its root)"
    for name, (dt, cols) in ARRAYS.items():
        shape = (m,) if cols is None else (m, cols)
        if a[name].shape != shape or a[name].dtype != np.dtype(dt):
            return (f"array {name!r} has dtype {a[name].dtype} and shape {a[name].shape}; expected {np.dtype(dt)} "
                    f"and {shape}")
    return _rules(a, n)


def _texel_problem_core(a: dict, n) -> str | None:
    """The value and structure rules of :func:`texel_problem`, checked by the core in one pass."""
    rule = _core.texel_check(int(np.log2(n)), *(np.ascontiguousarray(a[k]) for k in _RULE_ARRAYS))
    return None if rule == 0 else _RULES[rule - 1].format(n=n)


# The arrays the rules read, in the core's order, and each rule in words (cpp/texel_check.h).
_RULE_ARRAYS = ("child", "level_of", "density", "normal", "albedo", "sggx")
_RULES = ("density values outside [0, 1] or not finite", "normals that are neither unit nor zero",
          "albedo values negative or not finite",
          "SGGX matrices that are not finite, not positive semi-definite, or not of trace 1",
          "octree child indices out of range", "inconsistent octree (nodes that are not exactly one node's child)",
          "inconsistent octree levels for resolution {n}")


def _texel_problem_numpy(a: dict, n) -> str | None:
    """The rules :func:`texel_problem` hands to the core, in numpy: its reference (tests, bench).

    Parameters
    ----------
    a : dict of str to numpy.ndarray
        As for :func:`texel_problem`, its shapes and dtypes already checked.
    n : int
        The resolution.

    Returns
    -------
    str or None
        What is wrong, in the words of :func:`texel_problem`; None when the arrays keep every rule.
    """
    m = len(a["child"])
    d, nrm, alb, child, lev = a["density"], a["normal"], a["albedo"], a["child"], a["level_of"]
    if not np.all(np.isfinite(d)) or d.min() < 0 or d.max() > 1:
        return "density values outside [0, 1] or not finite"
    length = np.sqrt(np.einsum("ij,ij->i", nrm.astype(np.float64), nrm))
    if not np.all(np.isfinite(length)) or np.any((length > 1e-6) & (np.abs(length - 1) > 1e-3)):
        return "normals that are neither unit nor zero"
    if not np.all(np.isfinite(alb)) or alb.min() < 0:
        return "albedo values negative or not finite"
    S = a["sggx"]
    if not is_sggx(S):
        return "SGGX matrices that are not finite, not positive semi-definite, or not of trace 1"
    levels = int(np.log2(n))
    inner = np.flatnonzero(child != -1)
    if np.any((child < -1)) or np.any(child[inner] <= inner) or np.any(child[inner].astype(np.int64) + 8 > m):
        return "octree child indices out of range"
    # Every node but the root is the child of exactly one inner node, one level below it.
    kids = (child[inner][:, None] + np.arange(8)[None]).ravel()
    if len(kids) != m - 1 or np.any(np.bincount(kids, minlength=m)[1:] != 1):
        return "inconsistent octree (nodes that are not exactly one node's child)"
    if lev[0] != 0 or np.any(lev[kids] != np.repeat(lev[inner], 8) + 1) or lev.max() > levels:
        return f"inconsistent octree levels for resolution {n}"
    return None


_rules = _texel_problem_core  # tools/bench.py times today's path with the numpy reference here

"""The ``.vtex`` file: one texel, versioned, self-describing, validated on load.

Layout (all little-endian)::

    magic      8 bytes   b"VTEX\\x00\\r\\n\\x1a"   (the \\r\\n and \\x1a catch text-mode mangling)
    length     4 bytes   uint32, the header's size in bytes
    header     JSON      {"format": "vtex", "version": 1, "resolution": n, "nodes": M,
                          "arrays": {name: {"dtype", "shape", "offset", "nbytes", "crc32"}},
                          "metadata": {...}}
    crc32      4 bytes   uint32, CRC-32 of the header bytes
    arrays     raw       each at its offset (from the start of the file, 8-byte aligned)

No pickle: the header is JSON and the arrays are plain numbers. Loading checks everything
before a texel is made: the magic, the header's fields and types, that each array lies in the
data section (past the header, 8-byte aligned, apart from the others) with the dtype and shape
the format says, its CRC-32, the value ranges (density in [0, 1], unit or zero normals,
non-negative finite albedo, positive semi-definite SGGX matrices of trace 1) and the octree's
consistency (every node but the root is the child of exactly one node, one level below it). A truncated or
corrupted file raises :class:`TexelFileError`, naming the file and the problem.

The value and octree rules are one function, :func:`texel_problem`, which the
:class:`~vtex.Texel` constructor and both savers apply too: a texel that exists can be saved and
read back. Metadata must hold finite numbers (JSON has no inf), on load and on save.
"""

from __future__ import annotations

from ._vtexfile import MAGIC, VERSION, TexelFileError, check_texel, decode, save_texel, texel_problem, texel_to_bytes
from .texel import Texel

__all__ = ["TexelFileError", "save_texel", "load_texel", "texel_to_bytes", "texel_from_bytes", "check_texel",
           "texel_problem", "MAGIC", "VERSION"]


def load_texel(path) -> Texel:
    """Read and validate a ``.vtex`` file.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.vtex`` file.

    Returns
    -------
    Texel
        The texel it holds.

    Raises
    ------
    TexelFileError
        Naming the file and the problem, when it is truncated, corrupted or breaks a rule.
    """
    return Texel.load(path)


def texel_from_bytes(data: bytes, path="<bytes>") -> Texel:
    """Decode and validate ``.vtex`` bytes; `path` names the source in errors.

    Parameters
    ----------
    data : bytes
        The contents of a ``.vtex`` file.
    path : str or os.PathLike, default "<bytes>"
        What error messages call the source.

    Returns
    -------
    Texel
        The decoded texel.

    Raises
    ------
    TexelFileError
        When the bytes are not a valid ``.vtex`` file.

    Examples
    --------
    >>> import vtex
    >>> from vtex.fileformat import TexelFileError, texel_from_bytes, texel_to_bytes
    >>> tex = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.3), 8)
    >>> data = texel_to_bytes(tex)
    >>> data[:4], texel_from_bytes(data) == tex
    (b'VTEX', True)
    >>> try:
    ...     texel_from_bytes(data[:-1], "cut.vtex")
    ... except TexelFileError as exc:
    ...     print(str(exc).split(":")[0])
    cut.vtex
    """
    return decode(data, path, Texel)

"""Texel libraries: many named texels with metadata, saved as one file or as a folder.

- one file, ``NAME.vtexlib``: a zip archive (stored, not compressed) of ``<name>.vtex`` members
  and an ``index.json`` listing them with their metadata;
- a folder: the same members as files, and the same ``index.json``, saved atomically as a whole.

Zip members must be stored, as vtex writes them: compressed or oversized ones are refused
before anything is inflated.

Every member is validated by the ``.vtex`` loader when the library is read; a damaged library
raises :class:`~vtex.fileformat.TexelFileError` naming the library and the member.
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import stat
import zipfile
from pathlib import Path

import numpy as np

from . import _octree
from ._checks import as_int
from ._io import (
    atomic_write,
    check_writable,
    cleanup_on_sigterm,
    exchange,
    fsync_dir,
    read_regular_file,
    remove_stale_temporaries,
    temporary_name,
)
from ._progress import Stages
from .fileformat import TexelFileError, texel_from_bytes, texel_to_bytes
from .sggx import ISOTROPIC, sggx_matrix, sggx_pack
from .texel import Texel

__all__ = ["TexelLibrary", "rotated", "shifted", "varied"]

_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,127}$")
_INDEX = "index.json"


def _check_name(name) -> str:
    if not isinstance(name, str) or not _NAME.fullmatch(name) or name.endswith(".vtex"):
        raise ValueError(f"texel names are 1-128 characters of letters, digits, '_', '-' and '.', not starting "
                         f"with '.' or '-' and not ending in '.vtex'; got {name!r}")
    return name


_R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # a quarter turn about w


def _turned(f: dict, q: int) -> dict:
    """Finest-level fields turned about ``w`` by `q` quarter turns (q in 0..3)."""
    if q == 0:
        return f
    R = np.linalg.matrix_power(_R, q)
    packed = sggx_pack(R @ sggx_matrix(f["sggx"]) @ R.T)
    turn = lambda a: np.rot90(a, q, axes=(0, 1))  # (u, v) -> (-v, u) per quarter turn, like R
    return {"density": turn(f["density"]), "normal": turn(f["normal"] @ R.T), "albedo": turn(f["albedo"]),
            "sggx": turn(packed)}


def _variant_dense(texel: Texel, q: int, du: int, dv: int) -> Texel:
    """The texel turned by `q` quarter turns about ``w``, then rolled by ``(du, dv)`` voxels, by
    densifying its finest level and rebuilding it with :meth:`Texel.from_grid` (tolerance 0):
    what :func:`varied` made before :func:`_variant`, kept as its reference (tests, bench)."""
    f = _turned(texel.level(texel.levels), q)
    f = {k: np.roll(v, (du, dv), axis=(0, 1)) for k, v in f.items()}
    return Texel.from_grid(f["density"], f["normal"], f["albedo"], tolerance=0.0, sggx=f["sggx"])


def _variant(texel: Texel, q: int, du: int, dv: int) -> Texel:
    """:func:`_variant_dense` without the dense fields: equal to it node for node.

    ``from_grid`` of the turned and rolled finest level sees each voxel hold its leaf's values,
    turned: so the leaves are classed (empty, full or listed) once each, the core fills the class
    grid (one byte a voxel) from them and lists the voxels of the listed ones with their fields,
    turned (``_core.octree_variant_sparse``), and their normals are normalised as ``from_grid``
    normalises them. The octree is then built from these sparse fields as ``from_grid`` builds
    it (tolerance 0)."""
    from . import _core

    n = texel.resolution
    normal, perm, sign = texel.normal, np.arange(6, dtype=np.int32), np.ones(6, np.float32)
    if q:  # R is a signed permutation: R n and R S R^T move and negate entries, exactly as the products do
        R = np.linalg.matrix_power(_R, q)
        p, s = np.abs(R).argmax(axis=1), R.max(axis=1) + R.min(axis=1)
        normal = normal[:, p] * s.astype(np.float32)
        pairs = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)]  # the stored order of S's entries
        stored = {frozenset(ab): i for i, ab in enumerate(pairs)}
        perm = np.array([stored[frozenset((p[a], p[b]))] for a, b in pairs], np.int32)
        sign = np.array([s[a] * s[b] for a, b in pairs], np.float32)
    # normalize(v) is zero exactly where |v| <= 1e-12 (float32, as it computes it); rows are
    # normalised only where listed. S == I/3 whether turned or not (a turn moves equal entries
    # and negates zeros), so the core tests the stored S.
    no_normal = np.sqrt(np.einsum("...k,...k->...", normal, normal)) <= 1e-12
    # from_grid lists every voxel but the empty and full ones of the albedo that lands on voxel
    # (0, 0, 0); which albedo marks the unlisted ones does not change the octree (an empty or
    # full voxel's statistics are exact in double, listed or not), so the core takes the albedo
    # of the coarsest leaf that can go unlisted: a look whose (0, 0, 0) falls in the fur lists no
    # more voxels than another.
    c = np.ascontiguousarray  # a texel may hold views of the stored dtypes
    classes, index, src, fields, bg = _core.octree_variant_sparse(
        c(texel.child), c(texel.level_of), c(texel.density), c(texel.albedo), c(texel.sggx), no_normal, ISOTROPIC,
        perm, sign, n, q, du % n, dv % n)
    fields[:, 1:4] = _octree.normalize(normal[src])
    # what Texel.from_sparse(SparseFields(classes, index, ...), 0.0) does, its checks aside (the
    # core made the index from the classes)
    constants = np.stack([_octree.constant_fields(0, bg), _octree.constant_fields(1, bg)])
    a = _octree.build(classes, index, fields, constants, 0.0)
    return Texel(a["child"], a["density"], a["normal"], a["albedo"], a["level_of"], n, sggx=a["sggx"])


def _with(texel: Texel, out: Texel, note: dict) -> Texel:
    out.metadata.update(texel.metadata, **note)
    return out


def rotated(texel: Texel, quarter_turns: int) -> Texel:
    """The texel turned about the ``w`` axis by `quarter_turns` x 90 degrees.

    Exact on the grid: densities move, normals and ellipsoids turn with them.

    Parameters
    ----------
    texel : Texel
        The texel to transform (its finest level is used; the result is rebuilt from it).
    quarter_turns : int
        Counter-clockwise quarter turns seen from ``+w``; taken modulo 4 (negative ones turn back).

    Returns
    -------
    Texel
        The turned texel, rebuilt from its finest level with tolerance 0 (no dense grid made); its
        metadata's ``rotation_quarter_turns`` adds the turn (modulo 4).
    """
    q = as_int(quarter_turns, "quarter_turns", -1_000_000, 1_000_000) % 4
    total = (texel.metadata.get("rotation_quarter_turns", 0) + q) % 4
    return _with(texel, _variant(texel, q, 0, 0), {"rotation_quarter_turns": total})


def varied(texel: Texel, quarter_turns: int, du: int, dv: int) -> Texel:
    """The texel turned by `quarter_turns` about ``w``, then moved by ``(du, dv)`` voxels.

    The shift wraps around: ``shifted(rotated(texel, q), du, dv)`` in one rebuild (what a shell's
    per-cell variation makes once per look).

    Parameters
    ----------
    texel : Texel
        The texel to transform (its finest level is used; the result is rebuilt from it).
    quarter_turns : int
        Quarter turns about ``w``, modulo 4, as in :func:`rotated`.
    du : int
        Shift along ``u``, in finest-level voxels (any sign; wraps around).
    dv : int
        Shift along ``v``, in voxels.

    Returns
    -------
    Texel
        The varied texel; its metadata records ``rotation_quarter_turns`` and ``shift_voxels``.

    Examples
    --------
    >>> import vtex
    >>> from vtex.library import rotated, shifted, varied
    >>> t = vtex.Texel.from_implicit(vtex.implicit.sphere([0.3, 0.6, 0.4], 0.2), 16)
    >>> a, b = varied(t, 1, 3, -2), shifted(rotated(t, 1), 3, -2)
    >>> bool((a.level(4)["density"] == b.level(4)["density"]).all()), a.metadata["shift_voxels"]
    (True, [3, -2])
    """
    q = as_int(quarter_turns, "quarter_turns", -1_000_000, 1_000_000) % 4
    du, dv = as_int(du, "du"), as_int(dv, "dv")
    before = texel.metadata.get("shift_voxels", [0, 0])
    return _with(texel, _variant(texel, q, du, dv),
                 {"rotation_quarter_turns": (texel.metadata.get("rotation_quarter_turns", 0) + q) % 4,
                  "shift_voxels": [before[0] + du, before[1] + dv]})


def shifted(texel: Texel, du: int, dv: int) -> Texel:
    """The texel moved by whole voxels in ``u`` and ``v``, wrapping around.

    Texel space is periodic across the base surface.

    Parameters
    ----------
    texel : Texel
        The texel to transform (its finest level is used; the result is rebuilt from it).
    du : int
        Shift along ``u``, in finest-level voxels (any sign).
    dv : int
        Shift along ``v``, in voxels.

    Returns
    -------
    Texel
        The shifted texel; its metadata's ``shift_voxels`` adds ``[du, dv]``.
    """
    du, dv = as_int(du, "du"), as_int(dv, "dv")
    before = texel.metadata.get("shift_voxels", [0, 0])
    return _with(texel, _variant(texel, 0, du, dv), {"shift_voxels": [before[0] + du, before[1] + dv]})


def _check_members(archive: zipfile.ZipFile, size: int) -> None:
    """Refuse, before inflating anything, members that vtex does not write: compressed ones, and
    ones that claim more bytes than the archive holds (a zip bomb inflates a few bytes to GiB)."""
    for info in archive.infolist():
        if info.compress_type != zipfile.ZIP_STORED:
            raise ValueError(f"member {info.filename!r} is compressed; vtex libraries store their members "
                             "(a library zipped by hand: load its folder, or zip it with `zip -0`, then re-save it "
                             "with TexelLibrary.save)")
        if info.file_size > size or info.compress_size != info.file_size:
            raise ValueError(f"member {info.filename!r} claims {info.file_size} bytes, in an archive of {size}")


def _save_folder(path: Path, members: dict) -> None:
    """Write a library folder atomically as a whole: the members into a new hidden folder beside
    it, which then takes the old one's place (swapped in one step where the OS can, else by two
    renames), so a reader (or a save killed at any point) sees the old library or the new one,
    never a mix. Other files in the old folder move into the new one (a save killed hard may
    leave them in the hidden folder, never deletes them)."""
    if path.exists() and not path.is_dir():
        raise ValueError(f"cannot write the library folder {path}: a file is in the way")
    path = Path(os.path.realpath(path))  # a link's folder is replaced, the link kept; "." is a name too
    parent = path.parent if str(path.parent) else Path(".")
    parent.mkdir(parents=True, exist_ok=True)
    # ".old": the sweep of a later save puts it back if a kill came between the two renames
    new, old = Path(temporary_name(path, "dir")), Path(temporary_name(path, ".old"))
    check_writable(new)
    remove_stale_temporaries(parent)
    with cleanup_on_sigterm():
        try:
            new.mkdir()
            for name, data in members.items():
                with open(new / name, "wb") as fh:
                    fh.write(data)
                    fh.flush()
                    os.fsync(fh.fileno())  # whole on disk before the folder is swapped in
            if path.is_dir():
                for entry in os.scandir(path):  # what is not the library's own is the user's: keep it
                    if entry.name != _INDEX and not entry.name.endswith(".vtex"):
                        os.rename(entry.path, new / entry.name)
                if exchange(new, path):  # one step: the path always holds a whole library
                    new, old = old, new  # the old library now lies at new's name: removed below
                else:  # two renames: a kill between them leaves the old library hidden beside it
                    os.rename(path, old)
                    os.rename(new, path)
            else:
                os.rename(new, path)
        except BaseException:
            if old.is_dir() and not path.exists():  # stopped between the two renames: the old library back
                os.rename(old, path)
            if new.is_dir():
                for entry in os.scandir(new):
                    if entry.name not in members and path.is_dir():
                        os.rename(entry.path, path / entry.name)
                shutil.rmtree(new, ignore_errors=True)
            raise
        shutil.rmtree(old, ignore_errors=True)
    fsync_dir(parent)


class TexelLibrary:
    """Named texels with metadata.

    Examples
    --------
    >>> import tempfile, os, vtex
    >>> lib = vtex.TexelLibrary()
    >>> lib.add("ball", vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.3], 0.3), 16), kind="pebble")
    >>> names = lib.add_variants("ball", count=3, seed=1)
    >>> with tempfile.TemporaryDirectory() as d:
    ...     _ = lib.save(os.path.join(d, "rocks.vtexlib"))
    ...     back = vtex.TexelLibrary.load(os.path.join(d, "rocks.vtexlib"))
    >>> back.names() == lib.names(), back.metadata("ball")["kind"]
    (True, 'pebble')
    """

    def __init__(self):
        self._texels: dict[str, Texel] = {}

    # -- contents -----------------------------------------------------------------------
    def add(self, name: str, texel: Texel, replace: bool = False, **metadata) -> None:
        """Add `texel` under `name`; extra keywords are stored in its metadata (plain JSON).

        Parameters
        ----------
        name : str
            1 to 128 letters, digits, ``_``, ``-`` and ``.``, not starting with ``.`` or ``-``, not
            ending in ``.vtex``, and not differing from another name by case only.
        texel : Texel
            The texel; the library keeps a copy whose metadata holds the keywords too.
        replace : bool, default False
            Replace a texel already under `name` (else that is an error).
        **metadata
            JSON-serialisable values stored in the texel's metadata.
        """
        _check_name(name)
        if not isinstance(texel, Texel):
            raise TypeError(f"texel must be a vtex.Texel, got {type(texel).__name__}")
        if name in self._texels and not replace:
            raise ValueError(f"the library already has a texel named {name!r} (pass replace=True)")
        twin = [n for n in self._texels if n.lower() == name.lower() and n != name]
        if twin:  # their files would collide on a case-insensitive file system
            raise ValueError(f"{name!r} differs from {twin[0]!r} only by case; pick another name")
        json.dumps(metadata, allow_nan=False)  # plain JSON, or an error naming what is not
        copy = Texel(texel.child, texel.density, texel.normal, texel.albedo, texel.level_of, texel.resolution,
                     {**texel.metadata, **metadata}, sggx=texel.sggx)
        self._texels[name] = copy

    def add_variants(self, name: str, count: int, seed: int = 0, rotate: bool = True, jitter: int = 0) -> list[str]:
        """Add `count` seeded variants of texel `name`: quarter turns and shifts.

        Each variant gets a random quarter turn about ``w`` (if `rotate`) and a random shift of up to
        `jitter` voxels in ``u, v``, and is stored as ``name.v1`` ... ``name.v<count>`` (replacing
        those names of an earlier call; an earlier call's ``name.v<k>`` past `count` stay) with
        ``variant_of`` and ``variant_seed`` in its metadata.

        Parameters
        ----------
        name : str
            The texel to vary; it must be in the library.
        count : int
            How many variants, 1 to 10000.
        seed : int, default 0
            Seed of the random turns and shifts.
        rotate : bool, default True
            Turn each variant by a random number of quarter turns.
        jitter : int, default 0
            Largest shift in voxels along ``u`` and ``v`` (0 to the texel's resolution); 0 shifts none.

        Returns
        -------
        list of str
            The variants' names.
        """
        base = self[name]
        count = as_int(count, "count", 1, 10_000)
        jitter = as_int(jitter, "jitter", 0, base.resolution)
        rng = np.random.default_rng(seed)
        out = []
        for i in range(1, count + 1):
            t = rotated(base, int(rng.integers(0, 4))) if rotate else base
            if jitter:
                t = shifted(t, int(rng.integers(-jitter, jitter + 1)), int(rng.integers(-jitter, jitter + 1)))
            vname = f"{name}.v{i}"
            self.add(vname, t, replace=True, variant_of=name, variant_seed=seed)
            out.append(vname)
        return out

    def __getitem__(self, name: str) -> Texel:
        try:
            return self._texels[name]
        except KeyError:
            raise KeyError(f"no texel named {name!r} in the library; it has {self.names()}") from None

    def __contains__(self, name) -> bool:
        return name in self._texels

    def __len__(self) -> int:
        return len(self._texels)

    def __iter__(self):
        return iter(self._texels)

    def names(self) -> list[str]:
        """The texels' names in insertion order.

        Returns
        -------
        list of str
            The names.
        """
        return list(self._texels)

    def metadata(self, name: str) -> dict:
        """A copy of the metadata of texel `name`.

        Parameters
        ----------
        name : str
            A texel in the library.

        Returns
        -------
        dict
            Its metadata (plain JSON values).
        """
        return dict(self[name].metadata)

    def texels(self) -> list[Texel]:
        """The texels in insertion order (for ``Shell.from_cells(..., texels=lib.texels())``).

        Returns
        -------
        list of Texel
            The texels, in the order of :meth:`names`.
        """
        return list(self._texels.values())

    # -- files ----------------------------------------------------------------------------
    def save(self, path) -> Path:
        """Save as one ``.vtexlib`` file, or as a folder when `path` has another suffix (or none).

        A folder is replaced as a whole (atomically where the OS can); a file is written atomically.

        Parameters
        ----------
        path : str or os.PathLike
            A ``.vtexlib`` file, or a folder.

        Returns
        -------
        pathlib.Path
            `path`.
        """
        if not self._texels:
            raise ValueError("the library is empty: nothing to save")
        path = Path(path)
        index = {"format": "vtexlib", "version": 1,
                 "texels": [{"name": n, "file": f"{n}.vtex", "metadata": t.metadata} for n, t in self._texels.items()]}
        members = {f"{n}.vtex": texel_to_bytes(t) for n, t in self._texels.items()}
        members[_INDEX] = json.dumps(index, indent=1).encode()
        if path.suffix.lower() == ".vtexlib":
            check_writable(path)

            def write(tmp):
                with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED) as z:
                    for name, data in members.items():
                        z.writestr(name, data)
            atomic_write(path, write)
        else:
            _save_folder(path, members)
        return path

    @classmethod
    def load(cls, path, progress: bool = False) -> "TexelLibrary":
        """Read a ``.vtexlib`` file or a library folder, validating every texel.

        Parameters
        ----------
        path : str or os.PathLike
            A ``.vtexlib`` file or a folder written by :meth:`save`.
        progress : bool
            Show a bar, one stage per texel (many large texels take seconds to validate).

        Returns
        -------
        TexelLibrary
            The library, texels in the index's order.

        Raises
        ------
        vtex.fileformat.TexelFileError
            When the file, the index or a member is damaged, naming the library and the member.
        """
        path = Path(path)
        # Anything the zip module or the file system can raise on a damaged library.
        damaged = (zipfile.BadZipFile, KeyError, OSError, EOFError, NotImplementedError, RuntimeError, ValueError)
        folder = None
        try:
            if path.is_dir():
                # Every member through one handle on the folder: a save swapping a new folder in
                # meanwhile cannot hand this load the old index and the new members.
                if os.open in os.supports_dir_fd:
                    folder = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))

                def read(name):
                    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
                    fd = os.open(name, flags, dir_fd=folder) if folder is not None else os.open(path / name, flags)
                    with os.fdopen(fd, "rb") as fh:
                        if not stat.S_ISREG(os.fstat(fd).st_mode):
                            raise OSError(f"{name} is not a regular file in the library folder")
                        return fh.read()
                try:
                    index_bytes = read(_INDEX)
                except OSError:
                    raise TexelFileError(f"{path}: not a texel library (no {_INDEX})") from None
            else:
                data = read_regular_file(path, "texel library", TexelFileError)
                try:
                    archive = zipfile.ZipFile(io.BytesIO(data))
                    _check_members(archive, len(data))
                    index_bytes = archive.read(_INDEX)
                except damaged as exc:
                    raise TexelFileError(f"{path}: not a texel library or damaged ({exc})") from None
                read = archive.read
            try:
                index = json.loads(index_bytes)
                entries = index["texels"]
                assert index.get("format") == "vtexlib" and isinstance(entries, list)
            except (ValueError, KeyError, TypeError, AssertionError, RecursionError):
                raise TexelFileError(f"{path}: damaged library index") from None
            lib = cls()
            bar = Stages("library", entries, progress)
            try:
                for e in entries:
                    bar.next(str(e.get("name", "?")) if isinstance(e, dict) else "?")
                    try:
                        name, member = _check_name(e["name"]), e["file"]
                        if member != f"{name}.vtex":  # never a path of the index's choosing
                            raise ValueError(f"member {member!r} is not {name}.vtex")
                        data = read(member)
                    except (TypeError, *damaged) as exc:
                        raise TexelFileError(f"{path}: damaged library entry {str(e)[:200]} ({exc})") from None
                    texel = texel_from_bytes(data, f"{path}/{member}")
                    lib._texels[name] = texel
            finally:
                bar.close()
            return lib
        finally:
            if folder is not None:
                os.close(folder)

    def __repr__(self) -> str:
        return f"vtex.TexelLibrary({len(self)} texels: {', '.join(self.names()[:8])}{' ...' if len(self) > 8 else ''})"

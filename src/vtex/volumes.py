"""Volume files other tools read: OpenVDB ``.vdb`` (Blender, Houdini, Mitsuba's converters)
and Mitsuba 3's ``.vol`` grids, of texels (in texel space) and of baked shells (in the scene);
and OpenVDB grids made elsewhere read back as texels (:meth:`vtex.Texel.from_vdb`).

A :class:`Volume` is what both formats hold: dense fields on a regular grid of voxels of one
size, voxel ``(i, j, k)`` centred at ``origin + spacing * (i, j, k)``: ``density`` (or
``sigma_t``, see :func:`vtex.explicit.bake`), ``albedo`` (linear RGB), ``normal`` and the SGGX
matrix ``sggx`` (``S_xx S_yy S_zz S_xy S_xz S_yz``, trace 1).

Libraries: ``.vdb`` files go through OpenVDB itself, its Python module (``pyopenvdb``, or
``openvdb`` from OpenVDB 11): imported here when it can be, else run in a Python that has it
(Debian and Ubuntu: ``apt install python3-openvdb``, for the system Python; or set
``VTEX_OPENVDB_PYTHON`` to one, Blender's say). Without it, ``pip install 'vtex[vdb]'``
installs ``tinyvdb``, which reads the float grids of a file (a fog volume or a level set;
its 0.9 release cannot read vec3 grids nor write a grid with a transform of its own, so it
does not write). ``.vol`` is Mitsuba's plain binary grid, written here.
"""

from __future__ import annotations

import os
import shutil
import struct
import subprocess
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import _openvdb_bridge
from ._checks import as_int
from ._io import atomic_write, check_regular_file, check_writable

__all__ = ["Volume", "texel_volume", "bake_volume", "write_vol", "write_vdb", "read_vdb", "read_vol",
           "mitsuba_snippet", "vdb_backends", "texel_fields_from_vdb", "save_texel", "save_bake", "check_bake_path",
           "VOLUME_EXTENSIONS"]

VOLUME_EXTENSIONS = (".vdb", ".vol")
_BRIDGE = Path(_openvdb_bridge.__file__)
# SGGX's six numbers in two vec3 grids, as Houdini and Blender hold vectors; named in the file too.
_SGGX_GRIDS = {"sggx_diag": slice(0, 3), "sggx_offdiag": slice(3, 6)}
_FIELDS_NOTE = ("density: fraction of a voxel filled, in [0, 1] (texel density, no extinction scale); "
                "sigma_t: extinction per unit of scene length; albedo: linear RGB; normal: unit normal; "
                "sggx_diag: SGGX matrix S_xx S_yy S_zz; sggx_offdiag: S_xy S_xz S_yz (trace 1)")


@dataclass
class Volume:
    """Dense fields on a grid of cubic voxels.

    Voxel ``(i, j, k)`` is centred at ``origin + spacing * (i, j, k)``; arrays are indexed
    ``[i, j, k]`` with ``i`` along x, vector fields with a last axis.

    Parameters
    ----------
    fields : dict of str to numpy.ndarray
        ``density`` or ``sigma_t`` (one of them: the medium), ``albedo`` (3), ``normal`` (3),
        ``sggx`` (6); zero where the medium is.
    origin : array_like, shape (3,)
        The centre of voxel (0, 0, 0).
    spacing : float
        The voxels' side.
    holds : {"density", "extinction", "isotropic"}, default "density"
        What the medium field is (:func:`vtex.explicit.bake`).
    metadata : dict, optional
        Written as file metadata (``vtex_<key>``).
    """

    fields: dict
    origin: np.ndarray
    spacing: float
    holds: str = "density"
    metadata: dict = field(default_factory=dict)

    @property
    def medium(self) -> str:
        """The name of the medium's field: ``density`` or ``sigma_t``."""
        return "density" if self.holds == "density" else "sigma_t"

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(nx, ny, nz)``: voxels along x, y, z (the medium field's first three axes)."""
        return tuple(self.fields[self.medium].shape[:3])

    @property
    def bbox(self) -> tuple[np.ndarray, np.ndarray]:
        """The box the voxels cover (their centres widened by half a voxel)."""
        lo = np.asarray(self.origin, np.float64) - 0.5 * self.spacing
        return lo, lo + self.spacing * np.array(self.shape, np.float64)


def texel_volume(texel, level: int | None = None) -> Volume:
    """A texel's level `level` as a :class:`Volume` over the unit cube of texel space.

    Voxel ``i`` of ``r = 2^level`` is centred at ``(i + 1/2) / r``.

    Parameters
    ----------
    texel : Texel
        The texel.
    level : int, optional
        The level, 0 to ``texel.levels``; the finest by default.

    Returns
    -------
    Volume
        ``density``, ``albedo``, ``normal`` and ``sggx`` (zero where the density is), holding
        ``"density"``; metadata records the resolution, the level and the texel's plain metadata.

    Examples
    --------
    >>> import vtex
    >>> from vtex.volumes import texel_volume
    >>> v = texel_volume(vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.3), 16), level=3)
    >>> v.shape, v.spacing, [b.tolist() for b in v.bbox]
    ((8, 8, 8), 0.125, [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    """
    k = texel.levels if level is None else as_int(level, "level", 0, texel.levels)
    f = texel.level(k)
    r = 2 ** k
    filled = f["density"] > 0
    fields = {"density": f["density"]}
    for name in ("albedo", "normal", "sggx"):
        fields[name] = np.where(filled[..., None], f[name], 0).astype(np.float32)
    meta = {"texel_resolution": r, "texel_level": k, "space": "texel (the unit cube of u, v, w)"}
    meta.update({k: v for k, v in texel.metadata.items() if isinstance(v, (str, int, float))})
    return Volume(fields, np.full(3, 0.5 / r), 1.0 / r, "density", meta)


def bake_volume(grid) -> Volume:
    """A :func:`vtex.explicit.bake` grid as a :class:`Volume` in the scene.

    Parameters
    ----------
    grid : pyvista.ImageData
        What the bake returned (its point data ``density`` or ``sigma_t``, ``albedo``, ``sggx``).

    Returns
    -------
    Volume
        The grid's fields, ``[i, j, k]`` along x, y, z, with its origin, spacing and ``holds``.
    """
    nx, ny, nz = (int(d) for d in grid.dimensions)
    holds = str(grid.field_data["holds"][0]) if "holds" in grid.field_data else "density"
    fields = {}
    for name in ("sigma_t" if holds != "density" else "density", "albedo", "sggx"):
        if name in grid.point_data:
            a = np.asarray(grid.point_data[name], np.float32)
            fields[name] = np.ascontiguousarray(a.reshape(nz, ny, nx, -1).transpose(2, 1, 0, 3).squeeze(-1)
                                                if a.ndim == 1 else a.reshape(nz, ny, nx, -1).transpose(2, 1, 0, 3))
    medium = fields["sigma_t" if holds != "density" else "density"]
    for name in ("albedo", "sggx"):
        if name in fields:
            fields[name] = np.where(medium[..., None] > 0, fields[name], 0).astype(np.float32)
    meta = {"space": "scene", "filter": str(grid.field_data["filter"][0]) if "filter" in grid.field_data else "point"}
    return Volume(fields, np.asarray(grid.origin, np.float64), float(grid.spacing[0]), holds, meta)


# -- Mitsuba 3 --------------------------------------------------------------------------------

def _vol_bytes(data: np.ndarray, lo, hi) -> bytes:
    """Mitsuba's ``.vol``: "VOL", version 3, encoding 1 (float32), x, y, z resolution, channels,
    the bounding box (six float32), then the values with x fastest, channels interleaved."""
    a = np.asarray(data, np.float32)
    if a.ndim == 3:
        a = a[..., None]
    nx, ny, nz, c = a.shape
    head = b"VOL" + bytes([3]) + struct.pack("<5i", 1, nx, ny, nz, c) + struct.pack("<6f", *lo, *hi)
    return head + np.ascontiguousarray(a.transpose(2, 1, 0, 3), "<f4").tobytes()


def read_vol(path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The values and box of a Mitsuba ``.vol`` file of float32 values.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.vol`` file (version 3, encoding 1).

    Returns
    -------
    values : numpy.ndarray of float32, shape (nx, ny, nz, c)
        Indexed ``[i, j, k, c]``.
    bbox_lo : numpy.ndarray, shape (3,)
        The box's lower corner.
    bbox_hi : numpy.ndarray, shape (3,)
        Its upper corner.

    Examples
    --------
    >>> import os, tempfile, numpy as np, vtex
    >>> from vtex.volumes import texel_volume, write_vol, read_vol
    >>> with tempfile.TemporaryDirectory() as d:
    ...     _ = write_vol(os.path.join(d, "ball.vol"), texel_volume(vtex.Texel.from_grid(np.ones((2, 2, 2)))))
    ...     values, lo, hi = read_vol(os.path.join(d, "ball.vol"))
    >>> values.shape, lo.tolist(), hi.tolist()
    ((2, 2, 2, 1), [0.0, 0.0, 0.0], [1.0, 1.0, 1.0])
    """
    path = check_regular_file(path, "volume file")
    data = path.read_bytes()
    if len(data) < 48 or data[:3] != b"VOL" or data[3] != 3:
        raise ValueError(f"volume file {path} is not a Mitsuba .vol file (version 3)")
    enc, nx, ny, nz, c = struct.unpack("<5i", data[4:24])
    if enc != 1:
        raise ValueError(f"volume file {path} holds encoding {enc}; only 1 (float32) is read")
    want = 48 + 4 * nx * ny * nz * c
    if len(data) != want:
        raise ValueError(f"volume file {path} is {len(data)} bytes, a {nx}x{ny}x{nz}x{c} grid needs {want}: truncated?")
    box = np.array(struct.unpack("<6f", data[24:48]), np.float64)
    values = np.frombuffer(data, "<f4", offset=48).reshape(nz, ny, nx, c).transpose(2, 1, 0, 3)
    return np.ascontiguousarray(values, np.float32), box[:3], box[3:]


def _vol_paths(path: Path) -> dict[str, Path]:
    stem = path.with_suffix("")
    return {"medium": path, "albedo": stem.with_name(stem.name + ".albedo.vol"),
            "sggx": stem.with_name(stem.name + ".sggx.vol"), "xml": stem.with_name(stem.name + ".xml")}


def write_vol(path, volume: Volume, kappa: float | None = None) -> list[Path]:
    """Write `volume` as Mitsuba 3 grids beside `path` (``X.vol``), with a scene snippet.

    `kappa` is the snippet's ``scale``: the extinction of density 1, for volumes that hold
    ``density`` (default 1; a shell's ``kappa`` over its cells' size in the scene for an
    isotropic reading). Volumes of ``sigma_t`` use scale 1.

    The medium goes in ``X.vol`` (one channel), ``X.albedo.vol`` (three) and ``X.sggx.vol`` (six,
    for Mitsuba's ``sggx`` phase function) when the volume has them, and ``X.xml``, a scene snippet
    of a ``heterogeneous`` medium of those grids inside a cube of their box
    (:func:`mitsuba_snippet`). Each file atomically; all are checked writable first, and a
    failure part-way removes the files this call wrote (the set is whole or absent).

    Parameters
    ----------
    path : str or os.PathLike
        The medium's file, ending in ``.vol``.
    volume : Volume
        The fields to write.
    kappa : float, optional
        The snippet's ``scale``: the extinction of density 1, for volumes that hold ``density``
        (default 1; a shell's ``kappa`` over its cells' size in the scene for an isotropic
        reading). Volumes of ``sigma_t`` use scale 1.

    Returns
    -------
    list of Path
        The files written.
    """
    path = check_writable(path)
    if path.suffix.lower() != ".vol":
        raise ValueError(f"path must end in .vol, got {path}")
    paths = _vol_paths(path)
    wanted = {"medium": volume.medium, "albedo": "albedo", "sggx": "sggx"}
    todo = [(key, paths[key], volume.fields[name]) for key, name in wanted.items() if name in volume.fields]
    for p in [p for _, p, _ in todo] + [paths["xml"]]:
        check_writable(p)
    lo, hi = volume.bbox
    names = {key: p.name for key, p, _ in todo}
    scale = 1.0 if volume.holds != "density" else (1.0 if kappa is None else float(kappa))
    files = [(p, _vol_bytes(values, lo, hi)) for _, p, values in todo]  # every file made before any is written
    files.append((paths["xml"], mitsuba_snippet(names, lo, hi, scale, volume.holds).encode()))
    done = []
    try:
        for p, blob in files:
            atomic_write(p, lambda tmp, b=blob: Path(tmp).write_bytes(b))
            done.append(p)
    except BaseException:  # a set of grids is whole or absent: no snippet naming a grid that is not there
        for p in done:
            p.unlink(missing_ok=True)
        raise
    return [p for p, _ in files]


def mitsuba_snippet(files: dict, lo, hi, scale: float = 1.0, holds: str = "density", name: str = "vtex") -> str:
    """Mitsuba 3 scene XML for grids written by :func:`write_vol`.

    A ``heterogeneous`` medium (``sigma_t`` from ``files["medium"]``, ``albedo`` from
    ``files["albedo"]`` or 0.8, an ``sggx`` phase from ``files["sggx"]`` or isotropic), the
    interior of a ``cube`` with a ``null`` BSDF over the box ``lo..hi``, as a scene file of its
    own: ``<include filename="X.xml"/>`` it in a scene with a sensor and emitters (file names are
    relative to the snippet's folder, as Mitsuba resolves them).

    Parameters
    ----------
    files : dict of str to str
        File names by role: ``"medium"`` (required), ``"albedo"`` and ``"sggx"``.
    lo : array_like, shape (3,)
        The box's lower corner, in scene units.
    hi : array_like, shape (3,)
        Its upper corner.
    scale : float, default 1.0
        The medium's ``scale`` (Mitsuba multiplies ``sigma_t`` by it).
    holds : {"density", "extinction", "isotropic"}, default "density"
        What the medium grid holds, said in the snippet's comment.
    name : str, default "vtex"
        The ids of the cube (``<name>_box``) and of the medium.

    Returns
    -------
    str
        The XML.

    Examples
    --------
    >>> from vtex.volumes import mitsuba_snippet
    >>> xml = mitsuba_snippet({"medium": "fur.vol"}, [0, 0, 0], [2, 1, 1], scale=40)
    >>> 'value="fur.vol"' in xml, '<float name="scale" value="40"/>' in xml
    (True, True)
    """
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    size, mid = hi - lo, (hi + lo) / 2
    fmt = lambda v: " ".join(f"{x:.9g}" for x in v)

    def grid(param, filename):
        return (f'        <volume name="{param}" type="gridvolume">\n'
                f'            <string name="filename" value="{filename}"/>\n'
                f'            <transform name="to_world"><scale value="{fmt(size)}"/>'
                f'<translate value="{fmt(lo)}"/></transform>\n'
                f'        </volume>\n')
    albedo = grid("albedo", files["albedo"]) if "albedo" in files else '        <rgb name="albedo" value="0.8"/>\n'
    phase = (f'        <phase type="sggx">\n{grid("S", files["sggx"])}        </phase>\n' if "sggx" in files
             else '        <phase type="isotropic"/>\n')
    what = {"density": f"texel density (scale {scale:g} turns it into extinction)",
            "extinction": "extinction per scene unit, exact for camera rays from the bake's eye",
            "isotropic": "extinction per scene unit, the isotropic det(J)^(-1/3) approximation"}[holds]
    return (f'<!-- vtex: {files["medium"]} holds {what} -->\n'
            f'<scene version="3.0.0">\n'
            f'<shape type="cube" id="{name}_box">\n'
            f'    <transform name="to_world"><scale value="{fmt(size / 2)}"/>'
            f'<translate value="{fmt(mid)}"/></transform>\n'
            f'    <bsdf type="null"/>\n'
            f'    <medium type="heterogeneous" name="interior" id="{name}">\n'
            f'{grid("sigma_t", files["medium"])}{albedo}'
            f'        <float name="scale" value="{scale:.9g}"/>\n{phase}'
            f'    </medium>\n'
            f'</shape>\n'
            f'</scene>\n')


# -- OpenVDB ----------------------------------------------------------------------------------

_PYTHON_PROBED: dict[str, bool] = {}


def _bridge_python() -> str | None:
    """A Python that imports OpenVDB's module: ``VTEX_OPENVDB_PYTHON``, else the system's
    ``/usr/bin/python3`` when it does (checked once)."""
    named = os.environ.get("VTEX_OPENVDB_PYTHON")
    for py in ([named] if named else ["/usr/bin/python3"]):
        if py not in _PYTHON_PROBED:
            exe = shutil.which(py) or py
            try:
                ok = os.path.exists(exe) and subprocess.run([exe, str(_BRIDGE), "probe"], capture_output=True,
                                                            timeout=60).returncode == 0
            except (OSError, subprocess.SubprocessError):
                ok = False
            _PYTHON_PROBED[py] = ok
        if _PYTHON_PROBED[py]:
            return py
    return None


def vdb_backends() -> dict[str, str | None]:
    """How ``.vdb`` files can be handled here.

    Returns
    -------
    dict of str to str or None
        ``{"openvdb": how or None, "tinyvdb": version or None}``; ``how`` is ``"in process"`` or
        the Python OpenVDB runs in.
    """
    inproc = _openvdb_bridge.module()
    try:
        import tinyvdb
        tiny = getattr(tinyvdb, "__version__", None) or _version("tinyvdb")
    except ImportError:
        tiny = None
    return {"openvdb": "in process" if inproc is not None else _bridge_python(), "tinyvdb": tiny}


def _version(dist: str) -> str:
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version(dist)
    except PackageNotFoundError:  # run from a source tree
        return "(not installed)"


_NO_OPENVDB = ("OpenVDB's Python module is needed to {what} .vdb files and none was found: on Debian or Ubuntu "
               "`apt install python3-openvdb` (for the system Python, which vtex then runs it in), or set "
               "VTEX_OPENVDB_PYTHON to a Python that imports pyopenvdb/openvdb (Blender's, say){extra}")


def _run_bridge(py: str, args: list[str], path) -> None:
    r = subprocess.run([py, str(_BRIDGE), *args], capture_output=True, text=True)
    if r.returncode != 0:
        lines = [line for line in r.stderr.strip().splitlines() if line.strip()]
        why = lines[-1] if lines else f"exit status {r.returncode}"
        raise ValueError(f"OpenVDB ({py}) could not handle {path}: {why}")


def write_vdb(path, volume: Volume) -> Path:
    """Write `volume` as a sparse OpenVDB file, atomically.

    The float grid ``density`` or ``sigma_t`` (class fog volume), vec3 grids ``albedo``,
    ``normal``, ``sggx_diag`` and ``sggx_offdiag`` when the volume has them; only voxels where a
    grid is non-zero are active. The transform puts voxel ``(i, j, k)`` at ``origin + spacing *
    (i, j, k)`` (OpenVDB centres voxels on integer index points); the file's metadata says what
    each grid holds (``vtex_fields``, ``vtex_holds``) and carries ``volume.metadata``.

    Parameters
    ----------
    path : str or os.PathLike
        The file, ending in ``.vdb``.
    volume : Volume
        The fields to write.

    Returns
    -------
    pathlib.Path
        `path`.

    Raises
    ------
    ImportError
        When no OpenVDB Python module is found (in process or in ``VTEX_OPENVDB_PYTHON``).
    """
    path = check_writable(path)
    if path.suffix.lower() != ".vdb":
        raise ValueError(f"path must end in .vdb, got {path}")
    vdb = _openvdb_bridge.module()
    py = None if vdb is not None else _bridge_python()
    if vdb is None and py is None:
        raise ImportError(_NO_OPENVDB.format(what="write", extra=" (tinyvdb, vtex[vdb], reads .vdb but cannot "
                                                                  "write one with its own transform)"))
    M = np.diag([volume.spacing] * 3 + [1.0])
    M[3, :3] = volume.origin
    grids = []
    medium = volume.fields[volume.medium]
    # the medium grid carries the metadata too: readers that drop the file's (tinyvdb) keep a grid's
    own = {f"vtex_{k}": str(v) for k, v in volume.metadata.items()} | {"vtex_holds": volume.holds}
    grids.append({"name": volume.medium, "kind": "float", "class": "fog volume", "matrix": M,
                  "origin": np.zeros(3, np.int64), "values": medium, "background": 0.0, "meta": own})
    vec = {"albedo": volume.fields.get("albedo"), "normal": volume.fields.get("normal")}
    if "sggx" in volume.fields:
        vec.update({name: volume.fields["sggx"][..., part] for name, part in _SGGX_GRIDS.items()})
    for name, values in vec.items():
        if values is not None:
            grids.append({"name": name, "kind": "vec3", "class": "unknown", "matrix": M,
                          "origin": np.zeros(3, np.int64), "values": values, "background": 0.0, "meta": {}})
    meta = {"creator": f"vtex {_version('vtex')}", "vtex_fields": _FIELDS_NOTE} | own

    def write(tmp):
        if vdb is not None:
            _openvdb_bridge.write(vdb, grids, tmp, meta)
            return
        with tempfile.TemporaryDirectory() as d:
            npz = os.path.join(d, "grids.npz")
            np.savez(npz, **_openvdb_bridge.pack(grids, meta))
            _run_bridge(py, ["write", npz, tmp], path)
    atomic_write(path, write, suffix=".vdb")
    return path


def _check_vdb_header(path: Path) -> None:
    with open(path, "rb") as fh:  # the magic number alone: the library reads the file
        head = fh.read(8)
    if len(head) < 8 or struct.unpack("<q", head)[0] != 0x56444220:
        raise ValueError(f"{path} is not an OpenVDB file (no VDB magic number at its start)")


def read_vdb(path, backend: str | None = None) -> tuple[list[dict], dict]:
    """The grids of an OpenVDB file and its metadata.

    Each grid is a dict: ``name``, ``kind`` (``"float"``, ``"vec3"`` or the library's type name),
    ``class`` (``"fog volume"``, ``"level set"``, ...), ``matrix`` (4x4 index-to-world, row
    vectors: world = [i j k 1] @ matrix), ``linear`` (False for frustum and other non-affine
    maps), ``origin`` (index of ``values[0, 0, 0]``), ``values`` (dense over the active
    voxels' box; None when empty or not read), ``background``, ``active`` (voxel count),
    ``meta``.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.vdb`` file.
    backend : {"openvdb", "tinyvdb"}, optional
        Which library reads it; by default OpenVDB when it is here, else tinyvdb (float grids
        only: its vec3 grids come back with ``values`` None).

    Returns
    -------
    grids : list of dict
        One per grid, as above.
    metadata : dict
        The file's metadata.
    """
    path = check_regular_file(path, "OpenVDB file")
    _check_vdb_header(path)
    have = vdb_backends()
    if backend is None:
        backend = "openvdb" if have["openvdb"] else "tinyvdb" if have["tinyvdb"] else None
        if backend is None:
            raise ImportError(_NO_OPENVDB.format(what="read", extra="; or pip install 'vtex[vdb]' (tinyvdb) to read "
                                                                    "float grids"))
    if backend not in ("openvdb", "tinyvdb"):
        raise ValueError(f"backend must be 'openvdb' or 'tinyvdb', got {backend!r}")
    if not have[backend]:
        raise ImportError(_NO_OPENVDB.format(what="read", extra="") if backend == "openvdb" else
                          "tinyvdb is not installed: pip install 'vtex[vdb]'")
    if backend == "tinyvdb":
        return _read_tinyvdb(path)
    vdb = _openvdb_bridge.module()
    try:
        if vdb is not None:
            return _openvdb_bridge.read(vdb, str(path))
    except Exception as exc:  # OpenVDB's IoError and friends: a damaged file
        raise ValueError(f"OpenVDB could not read {path}: {exc}") from None
    with tempfile.TemporaryDirectory() as d:
        npz = os.path.join(d, "grids.npz")
        _run_bridge(have["openvdb"], ["read", str(path), npz], path)
        with np.load(npz, allow_pickle=False) as f:
            return _openvdb_bridge.unpack(dict(f))


def _tiny_matrix(t: dict) -> tuple[np.ndarray, bool]:
    kind = t.get("type", "")
    if kind in ("uniform_scale", "scale", "uniform_scale_translate", "scale_translate", "translation"):
        M = np.diag(list(t.get("scale", (1.0, 1.0, 1.0))) + [1.0])
        M[3, :3] = t.get("translation", (0.0, 0.0, 0.0))
        return M, True
    if kind == "affine":
        return np.array(t["matrix"], np.float64), True
    return np.eye(4), False


def _read_tinyvdb(path: Path) -> tuple[list[dict], dict]:
    import tinyvdb

    try:
        f = tinyvdb.open(str(path))
        f.read_grids()
    except Exception as exc:  # tinyvdb.VDBError on a damaged file
        raise ValueError(f"tinyvdb could not read {path}: {exc}") from None
    out = []
    for k in range(f.grid_count):
        g = f.grid(k)
        meta = {key: str(v) for key, v in (g.metadata or {}).items()}
        kind = "float" if g.type_name.startswith("Tree_float") else "vec3" if "vec3s" in g.type_name else g.type_name
        M, linear = _tiny_matrix(g.transform)
        rec = {"name": g.name, "kind": kind, "class": meta.get("class", "unknown"), "matrix": M, "linear": linear,
               "origin": np.zeros(3, np.int64), "values": None, "background": 0.0, "active": 0, "meta": meta,
               "unread": kind != "float"}  # tinyvdb 0.9 reads no vec3 grid
        if kind == "float":
            rec["background"] = float(g.float_background())
            s = g.to_sparse()
            ijk = np.frombuffer(s["coords"], np.int32).reshape(-1, 3).astype(np.int64)
            vals = np.frombuffer(s["values"], np.float32)
            rec["active"] = len(vals)
            if len(vals):
                lo = ijk.min(0)
                shape = tuple(ijk.max(0) - lo + 1)
                dense = np.full(shape, rec["background"], np.float32)
                dense[tuple((ijk - lo).T)] = vals
                if rec["class"] == "level set":  # inactive voxels inside are -background: the sign of the band
                    from scipy import ndimage
                    inactive = np.ones(shape, bool)
                    inactive[tuple((ijk - lo).T)] = False
                    if inactive.any():
                        _, near = ndimage.distance_transform_edt(inactive, return_indices=True)
                        sign = np.sign(dense[tuple(near)])
                        dense = np.where(inactive, sign * abs(rec["background"]), dense).astype(np.float32)
                rec["values"], rec["origin"] = dense, lo
        out.append(rec)
    f.close()
    return out, {}


# -- what Texel.save, Shell.bake and vtex convert call ----------------------------------------

def check_bake_path(path: Path) -> None:
    """ValueError unless `path`'s extension is one a bake writes.

    It is checked before the bake's work.

    Parameters
    ----------
    path : pathlib.Path
        The file: ``.vti``, ``.vtk``, ``.vol`` or ``.vdb``.
    """
    if path.suffix.lower() not in (".vti", ".vtk", ".vol", ".vdb"):
        raise ValueError(f"path must end in .vti, .vtk, .vol or .vdb, got {path}")


def save_bake(grid, path: Path, kappa: float | None = None) -> list[Path]:
    """Write a bake grid by `path`'s extension.

    Parameters
    ----------
    grid : pyvista.ImageData
        What :func:`vtex.explicit.bake` returned.
    path : pathlib.Path
        ``.vti`` or ``.vtk`` (VTK), ``.vol`` (Mitsuba 3) or ``.vdb`` (OpenVDB).
    kappa : float, optional
        The Mitsuba snippet's scale (:func:`write_vol`).

    Returns
    -------
    list of pathlib.Path
        The files written.
    """
    ext = path.suffix.lower()
    if ext in (".vti", ".vtk"):
        atomic_write(path, grid.save, suffix=path.suffix)
        return [path]
    vol = bake_volume(grid)
    return write_vol(path, vol, kappa) if ext == ".vol" else [write_vdb(path, vol)]


def save_texel(texel, path: Path, level: int | None = None) -> list[Path]:
    """Write a texel (level `level`, default the finest) as ``.vdb`` or ``.vol``.

    Parameters
    ----------
    texel : Texel
        The texel.
    path : pathlib.Path
        The file: ``.vdb``, or ``.vol`` (with its albedo, SGGX and XML files beside it).
    level : int, optional
        The level; the finest by default.

    Returns
    -------
    list of pathlib.Path
        The files written, the medium's first.
    """
    vol = texel_volume(texel, level)
    return write_vol(path, vol) if path.suffix.lower() == ".vol" else [write_vdb(path, vol)]


def _main_field(grids: list[dict], path, name: str) -> dict:
    """The float grid `name` of a file's grids, or ValueError naming the file and what it holds."""
    floats = [g["name"] for g in grids if g["kind"] == "float"]
    if not floats:
        held = ", ".join(f"{g['name'] or '(unnamed)'} ({g['kind']})" for g in grids) or "no grids"
        raise ValueError(f"{path} has no float grid to read as density (it holds {held})")
    match = [g for g in grids if g["name"] == name]
    if not match:
        raise ValueError(f"{path} has no grid named {name!r}; its float grids: {', '.join(map(repr, floats))} "
                         f"(choose one with grid=...)")
    if match[0]["kind"] != "float":
        raise ValueError(f"grid {name!r} of {path} is a {match[0]['kind']} grid; density needs a float grid "
                         f"(its float grids: {', '.join(map(repr, floats))})")
    return match[0]


def texel_fields_from_vdb(path, grid: str = "density", resolution: int | None = None,
                          backend: str | None = None) -> dict:
    """The dense fields :meth:`vtex.Texel.from_vdb` builds a texel of.

    ``density``, and ``albedo``, ``normal``, ``sggx`` where the file has them, on ``n^3`` voxels,
    with ``metadata`` saying where the grid came from. All checks come before the resampling.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.vdb`` file.
    grid : str, default "density"
        The float grid read as density.
    resolution : int, optional
        Voxels a side, a power of two up to 512 (default: the power of two that holds the grid's
        active box).
    backend : {"openvdb", "tinyvdb"}, optional
        The library that reads the file (:func:`read_vdb`).

    Returns
    -------
    dict
        ``fields`` (dict of the dense arrays), ``resolution`` and ``metadata``.
    """
    n_asked = None if resolution is None else as_int(resolution, "resolution", 1, 512)
    if n_asked is not None and n_asked & (n_asked - 1):
        raise ValueError(f"resolution must be a power of two up to 512, got {n_asked}")
    grids, file_meta = read_vdb(path, backend)
    g = _main_field(grids, path, grid)
    if not g.get("linear", True):
        raise ValueError(f"grid {grid!r} of {path} has a non-linear (frustum) transform; resample it to a "
                         "uniform grid first")
    A = np.asarray(g["matrix"], np.float64)[:3, :3]
    s = float(np.cbrt(abs(np.linalg.det(A))))
    if not s > 0 or not np.allclose(A, s * np.eye(3), rtol=0, atol=1e-6 * s):
        kind = "rotated" if np.allclose(A @ A.T, s * s * np.eye(3), atol=1e-6 * s * s) else "non-uniform or sheared"
        raise ValueError(f"grid {grid!r} of {path} has a {kind} transform (index-to-world {A.round(6).tolist()}); "
                         "a texel needs cubic voxels along the axes: resample it (e.g. Houdini's VDB Resample) first")
    values = g["values"]
    level_set = g["class"] == "level set"
    if values is None or g["active"] == 0 or (not level_set and not np.any(values > 0)):
        raise ValueError(f"grid {grid!r} of {path} is empty: no active voxel holds density")
    if not np.all(np.isfinite(values)):
        raise ValueError(f"grid {grid!r} of {path} holds non-finite values")
    # coverage of a level set: the signed distance (world units) ramped over one voxel
    density = np.clip(0.5 - values / s, 0, 1) if level_set else np.maximum(values, 0).astype(np.float64)
    peak = float(density.max())
    meta = {"source": str(path), "grid": grid, "class": g["class"], "voxel_size": s}
    if peak > 1:  # a fog volume of densities above 1 (Houdini's smoke): keep its shape, say by how much
        density = density / peak
        meta["density_divided_by"] = peak
    if level_set:
        coverage_box = density > 0
        lo_i, hi_i = np.argwhere(coverage_box).min(0), np.argwhere(coverage_box).max(0) + 1
        density = density[tuple(slice(a, b) for a, b in zip(lo_i, hi_i))]
        origin = np.asarray(g["origin"]) + lo_i
    else:
        origin = np.asarray(g["origin"])
    # Where the voxels go: vtex's own files name their texel cube; others' active box is fitted
    # into the cube keeping its aspect, centred in u, v and resting on w = 0 (as from_mesh places a mesh).
    r_file = int(file_meta.get("vtex_texel_resolution", g["meta"].get("vtex_texel_resolution", 0)) or 0)
    exact = (r_file > 0 and np.isclose(s, 1 / r_file) and np.allclose(A, np.eye(3) / r_file)
             and np.allclose(np.asarray(g["matrix"])[3, :3], 0.5 / r_file) and (n_asked in (None, r_file)))
    vec = {x["name"]: x for x in grids if x["kind"] == "vec3" and x["values"] is not None}
    unread = [x["name"] for x in grids if x.get("unread") and x["name"] in ("albedo", "Cd", "color", "normal",
                                                                           "sggx_diag", "sggx_offdiag")]
    if unread:
        warnings.warn(f"{path}: the vec3 grids {unread} are not read (tinyvdb cannot read vec3 grids): the texel "
                      "takes the default albedo and its normals from the density; install OpenVDB's Python module "
                      "to read them", stacklevel=3)
    if exact:
        n, f, offset = r_file, 1.0, np.zeros(3)
    else:
        extent = np.array(density.shape, np.float64)
        n = n_asked or int(min(512, 2 ** int(np.ceil(np.log2(max(extent.max(), 1))))))
        f = n / extent.max()  # texel voxels per file voxel
        offset = np.array([(n - extent[0] * f) / 2, (n - extent[1] * f) / 2, 0.0])
    out = {"density": _resample(density, n, f, offset) if not exact else _paste(density, origin, (n, n, n))}

    def field_of(names, base):  # a vec3 grid on the density's voxels
        for name in names:
            v = vec.get(name)
            if v is not None and np.allclose(v["matrix"], g["matrix"]):
                return _paste(v["values"], np.asarray(v["origin"]) - base, density.shape)
        return None
    extra = {"albedo": field_of(("albedo", "Cd", "color"), origin), "normal": field_of(("normal",), origin)}
    diag, off = field_of(("sggx_diag",), origin), field_of(("sggx_offdiag",), origin)
    if diag is not None and off is not None:
        extra["sggx"] = np.concatenate([diag, off], axis=-1)
    for name, a in extra.items():
        if a is None:
            continue
        if exact:
            out[name] = _paste(a, origin, (n, n, n))
        elif name == "albedo":  # weighted by density, as the octree filters it: no darkening at the edges
            weight = np.maximum(out["density"], 1e-12)
            out[name] = np.stack([_resample(a[..., c] * density, n, f, offset) / weight for c in range(3)], -1)
        else:
            out[name] = np.stack([_resample(a[..., c], n, f, offset) for c in range(a.shape[-1])], -1)
    if "albedo" in out:
        out["albedo"] = np.clip(out["albedo"], 0, 1)
    if not exact:
        out.pop("sggx", None)  # resampled SGGX and normals come from the density's gradient instead
        out.pop("normal", None)
        meta["texel_per_world"] = f / (s * n)  # texel units (the cube's side is 1) per world unit
        meta["world_offset"] = (np.asarray(g["matrix"])[3, :3] + (origin - 0.5) * s - offset / f * s).tolist()
    meta["placement"] = "vtex texel cube" if exact else "active box fitted, aspect kept"
    return {"fields": out, "resolution": n, "metadata": meta}


def _paste(a: np.ndarray, origin, shape) -> np.ndarray:
    """`a` (file voxels from index `origin`) written into a zero block of `shape` (x the
    channels of `a`) whose index 0 is index 0 of the file; what lies outside is cut."""
    out = np.zeros(tuple(shape) + a.shape[3:], np.float32)
    lo = np.asarray(origin, np.int64)
    src = tuple(slice(max(0, -lo[i]), min(a.shape[i], shape[i] - lo[i])) for i in range(3))
    dst = tuple(slice(max(0, lo[i]), max(0, lo[i]) + (src[i].stop - src[i].start)) for i in range(3))
    if all(x.stop > x.start for x in src):
        out[dst] = a[src]
    return out


def _resample(a: np.ndarray, n: int, f: float, offset: np.ndarray) -> np.ndarray:
    """`a` (file voxels, each a box) scaled by `f` into an n^3 block at `offset` (texel voxels):
    each texel voxel the mean of the file's boxes over it, axis by axis (exact overlaps), so
    the mass is kept whether the grid grows or shrinks (a shrink is a box filter, no aliasing)."""
    out = np.asarray(a, np.float64)
    for axis in range(3):
        m = out.shape[axis]
        lo = (np.arange(n)[:, None] - offset[axis]) / f  # texel voxel I spans [lo, lo + 1/f) in file voxels
        overlap = np.clip(np.minimum(lo + 1 / f, np.arange(1, m + 1)[None]) - np.maximum(lo, np.arange(m)[None]), 0,
                          None)
        out = np.moveaxis(np.tensordot(overlap * f, out, axes=([1], [axis])), 0, axis)
    return out.astype(np.float32)

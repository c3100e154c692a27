"""OpenVDB files through OpenVDB's own Python module (``pyopenvdb``, or ``openvdb`` from
OpenVDB 11 on), in this process when it imports here, else in a Python that has it.

This file imports nothing of vtex: :mod:`vtex.volumes` runs it as a script under another
interpreter (Debian's ``python3-openvdb`` is built for the system Python and its NumPy 1.x,
which a vtex environment with NumPy 2 cannot import), passing the grids through a ``.npz``:

    python _openvdb_bridge.py write GRIDS.npz OUT.vdb
    python _openvdb_bridge.py read IN.vdb GRIDS.npz
    python _openvdb_bridge.py probe      (exit status 0 when the module imports)

A grid travels as ``<k>.name``, ``<k>.kind`` ("float" or "vec3"), ``<k>.class`` (OpenVDB's
grid class: "fog volume", "level set", "unknown"), ``<k>.matrix`` (the 4x4 index-to-world
matrix, OpenVDB's row-vector convention: world = [i j k 1] @ M), ``<k>.origin`` (the index of
``values[0, 0, 0]``), ``<k>.values`` (dense over the grid's active box, [i, j, k](, c)),
``<k>.background`` and ``<k>.meta`` (a JSON object of string metadata); the file's own
metadata as ``file.meta``.
"""

from __future__ import annotations

import json
import sys

import numpy as np


def module():
    """OpenVDB's Python module, or None when it does not import here."""
    for name in ("openvdb", "pyopenvdb"):
        try:
            return __import__(name)
        except Exception:  # ImportError, or a build for another NumPy that fails as it loads
            continue
    return None


def write(vdb, grids: list[dict], path: str, file_meta: dict) -> None:
    """Write `grids` (dicts of the fields above; values dense, zero where inactive) to `path`."""
    out = []
    for g in grids:
        values = np.ascontiguousarray(g["values"], np.float32)
        grid = vdb.FloatGrid(float(g.get("background", 0.0))) if g["kind"] == "float" else vdb.Vec3SGrid()
        grid.name = g["name"]
        grid.transform = vdb.createLinearTransform(np.asarray(g["matrix"], np.float64).tolist())
        # tolerance 0: exactly the values that differ from the background become active voxels
        tolerance = 0.0 if g["kind"] == "float" else (0.0, 0.0, 0.0)
        grid.copyFromArray(values, ijk=tuple(int(i) for i in g["origin"]), tolerance=tolerance)
        if g.get("class") == "fog volume":
            grid.gridClass = vdb.GridClass.FOG_VOLUME
        elif g.get("class") == "level set":
            grid.gridClass = vdb.GridClass.LEVEL_SET
        for k, v in g.get("meta", {}).items():
            grid[k] = str(v)
        out.append(grid)
    vdb.write(path, grids=out, metadata={k: str(v) for k, v in file_meta.items()})


def read(vdb, path: str) -> tuple[list[dict], dict]:
    """Every grid of the file at `path` (float and vec3 kinds; others are reported by name
    and type only, with ``values`` None), and the file's metadata."""
    grids, file_meta = vdb.readAll(path)
    out = []
    for grid in grids:
        kind = {"FloatGrid": "float", "Vec3SGrid": "vec3"}.get(type(grid).__name__)
        cls = str(grid.gridClass).split(".")[-1].lower().replace("_", " ")
        meta = {k: str(v) for k, v in grid.metadata.items()}
        g = {"name": grid.name, "kind": kind or type(grid).__name__, "class": cls, "meta": meta,
             "background": float(grid.background) if kind == "float" else 0.0,
             "active": int(grid.activeVoxelCount()), "values": None, "origin": np.zeros(3, np.int64)}
        m = grid.transform
        ijk = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float64)
        w = np.array([m.indexToWorld(tuple(p)) for p in ijk])
        g["matrix"] = np.vstack([np.column_stack([w[1:] - w[0], np.zeros(3)]), [*w[0], 1.0]])
        far = np.array(m.indexToWorld((1000.0, -700.0, 300.0)))  # affine maps keep it on the columns' span
        g["linear"] = bool(np.allclose(far, w[0] + (w[1:] - w[0]).T @ [1000.0, -700.0, 300.0], rtol=1e-9,
                                       atol=1e-9 * (1 + np.abs(far).max())))
        if kind is not None and g["active"] > 0:
            lo, hi = grid.evalActiveVoxelBoundingBox()
            shape = tuple(int(b - a + 1) for a, b in zip(lo, hi)) + (() if kind == "float" else (3,))
            values = np.zeros(shape, np.float32)
            grid.copyToArray(values, ijk=tuple(lo))
            g["values"], g["origin"] = values, np.array(lo, np.int64)
        out.append(g)
    return out, {k: str(v) for k, v in file_meta.items()}


def pack(grids: list[dict], file_meta: dict) -> dict:
    """The ``.npz`` form of grids and file metadata (see the module's docstring)."""
    arrays = {"file.meta": np.array(json.dumps(file_meta)), "count": np.array(len(grids))}
    for k, g in enumerate(grids):
        for key, value in g.items():
            if key == "meta":
                value = json.dumps(value)
            if value is None:
                continue
            arrays[f"{k}.{key}"] = np.asarray(value)
    return arrays


def unpack(arrays) -> tuple[list[dict], dict]:
    """The inverse of :func:`pack`."""
    grids = []
    for k in range(int(arrays["count"])):
        g = {}
        for key in ("name", "kind", "class", "matrix", "origin", "values", "background", "meta", "active", "linear"):
            if f"{k}.{key}" in arrays:
                v = arrays[f"{k}.{key}"]
                g[key] = v.item() if v.ndim == 0 else v
        g["meta"] = json.loads(g.get("meta", "{}"))
        g.setdefault("values", None)
        grids.append(g)
    return grids, json.loads(str(arrays["file.meta"]))


def main(argv: list[str]) -> int:
    vdb = module()
    if vdb is None:
        print("OpenVDB's Python module (pyopenvdb or openvdb) does not import in this Python", file=sys.stderr)
        return 3
    if argv == ["probe"]:
        return 0
    if len(argv) == 3 and argv[0] == "write":
        with np.load(argv[1], allow_pickle=False) as f:
            grids, meta = unpack(dict(f))
        write(vdb, grids, argv[2], meta)
        return 0
    if len(argv) == 3 and argv[0] == "read":
        grids, meta = read(vdb, argv[1])
        np.savez(argv[2], **pack(grids, meta))
        return 0
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

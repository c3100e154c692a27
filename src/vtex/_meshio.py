"""Triangle meshes in and out: a texel's iso-surface and the albedo at its points, the mesh
files the explicit route writes (through trimesh, by extension), their decimation
(fast-simplification), and the colours of meshes from other tools (trimesh's and pyvista's),
with the sRGB conversions between vtex's linear albedo and the 8-bit colours files hold.

Plumbing for :mod:`vtex.explicit` (``extract_mesh``), :meth:`vtex.Texel.extract_mesh` and
:meth:`vtex.Mesh.from_mesh`; below all three (it imports none of vtex's public modules), and
the home of the sRGB curve :class:`vtex.Image` encodes with.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._checks import as_int, as_number
from ._io import atomic_write, check_writable

# The extensions a mesh is written to (trimesh's exporters that write one file), and what each
# keeps of the per-vertex colours. glTF (.gltf) is left out: it writes its buffers beside it.
MESH_FORMATS = {
    ".ply": "vertex colours (uchar red, green, blue, alpha)",
    ".obj": "vertex colours (as extra v columns, in [0, 1])",
    ".glb": "vertex colours (COLOR_0, linear as glTF defines it)",
    ".off": "no colour",
    ".stl": "no colour",
}


def check_mesh_path(path, what: str = "path") -> Path:
    """`path` as a writable Path whose extension is one of :data:`MESH_FORMATS`, checked before
    any work (ValueError listing the extensions otherwise)."""
    path = check_writable(path)
    if path.suffix.lower() not in MESH_FORMATS:
        known = ", ".join(MESH_FORMATS)
        got = f"'{path.suffix}'" if path.suffix else "no extension"
        raise ValueError(f"{what} {path} has {got}: a mesh is written by its extension, one of {known} "
                         "(.ply, .obj and .glb keep the vertex colours, .off and .stl do not)")
    return path


def write_mesh(mesh, path: Path) -> Path:
    """Write the trimesh `mesh` to `path` (checked by :func:`check_mesh_path`) atomically: the
    old file or the new one, whole, never a part."""
    kind = path.suffix.lower()[1:]
    if kind == "glb" and getattr(mesh.visual, "kind", None) == "vertex":
        # glTF's COLOR_0 is linear (the PLY and OBJ readers take sRGB bytes): decode for it alone
        mesh = mesh.copy()
        c = np.asarray(mesh.visual.vertex_colors)
        mesh.visual.vertex_colors = np.concatenate([np.round(linear(c) * 255), c[:, 3:]], axis=1).astype(np.uint8)
    atomic_write(path, lambda tmp: mesh.export(tmp, file_type=kind), suffix=path.suffix)
    return path


def check_target_faces(target_faces) -> int | None:
    """`target_faces` as a positive int (None stays None), and the decimator importable, checked
    before any work."""
    if target_faces is None:
        return None
    n = as_int(target_faces, "target_faces", 1)
    try:
        import fast_simplification  # noqa: F401
    except ImportError as exc:
        raise ImportError("target_faces decimates through fast-simplification: pip install 'vtex[mesh]' (or "
                          "pip install fast-simplification)") from exc
    return n


def decimate(mesh, target: int):
    """`mesh` (a trimesh with vertex colours) decimated to about `target` faces by quadric edge
    collapse (fast-simplification); each new vertex takes the colour of the nearest vertex of
    `mesh` (the decimator keeps no colours). `target` at most the faces of `mesh`."""
    import fast_simplification
    import trimesh
    from scipy.spatial import cKDTree

    n = len(mesh.faces)
    if target > n:
        raise ValueError(f"target_faces must be at most the {n:,} faces the extraction gave, got {target:,}; "
                         "leave it out to keep them all")
    if target == n:
        return mesh
    V, F = fast_simplification.simplify(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64),
                                        target_count=target)
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64).reshape(-1, 3)
    colours = None
    if mesh.visual.kind == "vertex" and len(V):
        nearest = cKDTree(mesh.vertices).query(V)[1]
        colours = np.asarray(mesh.visual.vertex_colors)[nearest]
    return trimesh.Trimesh(V, F, vertex_colors=colours, process=False)


def check_level(level, texels) -> int | None:
    """`level` None, or an int from 0 to the levels of the coarsest of `texels`."""
    if level is None:
        return None
    return as_int(level, "level", 0, min(t.levels for t in texels))


def finish(mesh, target: int | None, path, stages=None):
    """`mesh` decimated to `target` faces (if given), then written to `path` (if given);
    `stages` (a :class:`vtex._progress.Stages`) is told each step."""
    if target is not None:
        if stages is not None:
            stages.next(f"decimation to {target} faces")
        mesh = decimate(mesh, target)
    if path is not None:
        if stages is not None:
            stages.next(f"writing {Path(path).name}")
        write_mesh(mesh, path)
    return mesh


def iso_points(density: np.ndarray, iso: float) -> tuple[np.ndarray, np.ndarray]:
    """(points in texel space, triangles) of ``density = iso`` on a level's dense densities
    (marching cubes through pyvista), values at voxel centres, padded by empty voxels."""
    try:
        import pyvista as pv
    except ImportError as exc:
        raise ImportError("the explicit route needs pyvista: pip install 'vtex[viz]'") from exc
    d = np.pad(density, 1)
    r = density.shape[0]
    grid = pv.ImageData(dimensions=d.shape, spacing=(1 / r,) * 3, origin=(-0.5 / r,) * 3)
    grid.point_data["density"] = d.ravel(order="F")  # VTK runs x fastest
    surf = grid.contour([iso], scalars="density").triangulate()
    if surf.n_cells == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    return np.asarray(surf.points, np.float64), surf.regular_faces.astype(np.int64)


def albedo_of(fields: dict, U: np.ndarray) -> np.ndarray:
    """The albedo at texel points `U` from the dense `fields` of one level (``Texel.level``),
    as the core's ``sample_trilinear`` reads it: trilinear between voxel centres, each voxel
    weighted by its density, wrapping in u, v and clamped in w; where the eight voxels are all
    empty, the albedo of the voxel the point lies in."""
    d, a = fields["density"], fields["albedo"]
    r = d.shape[0]
    U = np.asarray(U, np.float64)
    g = U * r - 0.5
    c = np.floor(g).astype(np.int64)
    f = g - c
    rho = np.zeros(len(g))
    acc = np.zeros((len(g), 3))
    for m in range(8):
        bits = np.array([m & 1, m >> 1 & 1, m >> 2 & 1])
        i, j = (c[:, 0] + bits[0]) & (r - 1), (c[:, 1] + bits[1]) & (r - 1)  # wrapped (r a power of two)
        k = np.clip(c[:, 2] + bits[2], 0, r - 1)
        w = np.prod(np.where(bits, f, 1 - f), axis=1) * d[i, j, k]
        rho += w
        acc += w[:, None] * a[i, j, k]
    empty = rho <= 0
    out = acc / np.where(empty, 1.0, rho)[:, None]
    if empty.any():
        n = np.floor(U[empty] * r).astype(np.int64)
        n[:, :2] &= r - 1
        n[:, 2] = np.clip(n[:, 2], 0, r - 1)
        out[empty] = a[n[:, 0], n[:, 1], n[:, 2]]
    return out


def texel_mesh(texel, iso: float = 0.5, level: int | None = None, target_faces: int | None = None, path=None):
    """:meth:`vtex.Texel.extract_mesh`: the iso-surface of one texel in texel space, coloured."""
    import trimesh

    iso = as_number(iso, "iso", low=0, low_open=True)
    level = check_level(level, [texel])
    target = check_target_faces(target_faces)
    path = None if path is None else check_mesh_path(path)
    f = texel.level(texel.levels if level is None else level)
    P, F = iso_points(f["density"], iso)
    if len(F) == 0:
        raise ValueError(f"the texel does not reach density {iso}: nothing to extract")
    return finish(trimesh.Trimesh(P, F, vertex_colors=srgb8(albedo_of(f, P)), process=False), target, path)


def encode_srgb(linear) -> np.ndarray:
    """The sRGB curve: linear values clipped to [0, 1], encoded (floats in [0, 1])."""
    x = np.clip(linear, 0, 1)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def srgb8(linear) -> np.ndarray:
    """(..., 4) uint8 RGBA of (..., 3) linear colours: clipped to [0, 1], sRGB-encoded, alpha 255.

    Examples
    --------
    >>> from vtex._meshio import srgb8
    >>> srgb8([[0.0, 0.2159, 1.0]]).tolist()  # linear 0.2159 is sRGB 128
    [[0, 128, 255, 255]]
    """
    x = np.asarray(linear, np.float64)
    rgb = np.round(encode_srgb(x) * 255).astype(np.uint8)
    return np.concatenate([rgb, np.full(rgb.shape[:-1] + (1,), 255, np.uint8)], axis=-1)


def decode_srgb(encoded) -> np.ndarray:
    """The sRGB curve undone (IEC 61966-2-1), on encoded values in [0, 1]."""
    x = np.asarray(encoded, np.float64)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def linear(srgb) -> np.ndarray:
    """(..., 3) linear colours of (..., 3 or 4) 8-bit sRGB colours (alpha dropped).

    Examples
    --------
    >>> from vtex._meshio import linear
    >>> linear([[0, 128, 255, 255]]).round(4).tolist()
    [[0.0, 0.2159, 1.0]]
    """
    return decode_srgb(np.asarray(srgb, np.float64)[..., :3] / 255)


def _colour_array(a, n: int):
    """`a` as an (n, 3 or 4) uint8 colour array, or None when it is not one."""
    if a is None:
        return None
    a = np.asarray(a)
    if a.dtype != np.uint8 or a.ndim != 2 or a.shape[0] != n or a.shape[1] not in (3, 4):
        return None
    return a


def mesh_data(mesh, srgb: bool = True):
    """``(vertices, faces, per-face linear colours or None)`` of a `trimesh.Trimesh` or a pyvista
    mesh (its surface, triangulated). Colours: the mesh's face colours, or its vertex colours
    averaged per face (in linear light); 8-bit sRGB colours are decoded (8-bit linear ones, as
    glTF files hold them, with ``srgb=False``), alpha dropped. A trimesh
    with a texture takes the colours trimesh samples from it at the vertices; pyvista colours
    are uint8 arrays of 3 or 4 components (the active scalars first, then the cell data, then
    the point data)."""
    try:
        import trimesh
    except ImportError:  # pragma: no cover - a declared dependency
        trimesh = None
    if trimesh is not None and isinstance(mesh, trimesh.Trimesh):
        V, F = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64).reshape(-1, 3)
        visual = mesh.visual
        if visual.kind == "texture":
            try:
                visual = visual.to_color()
            except Exception:  # no image, or no pillow: the material's colour, if any
                main = getattr(getattr(visual, "material", None), "main_color", None)
                colours = None if main is None else np.broadcast_to(linear(main), (len(F), 3))
                return V, F, colours
        decode = linear if srgb else (lambda c: np.asarray(c, np.float64)[..., :3] / 255)
        if visual.kind == "face":
            return V, F, decode(visual.face_colors)
        if visual.kind == "vertex":
            return V, F, decode(visual.vertex_colors)[F].mean(1) if len(F) else np.zeros((0, 3))
        return V, F, None
    try:
        import pyvista as pv
    except ImportError:
        pv = None
    if pv is not None and isinstance(mesh, pv.DataSet):
        surf = mesh if isinstance(mesh, pv.PolyData) else mesh.extract_surface()
        field, name = surf.active_scalars_info
        first = surf.n_verts + surf.n_lines  # cells run verts, lines, polygons, strips
        if first:  # the polygons and strips alone (VTK's triangulate garbles the cell data of lines)
            polys = pv.PolyData(surf.points, faces=surf.faces if surf.n_cells > first else None)
            if surf.GetNumberOfStrips():
                polys.strips = surf.strips
            for key in surf.point_data.keys():
                polys.point_data[key] = np.array(surf.point_data[key])
            for key in surf.cell_data.keys():
                polys.cell_data[key] = np.array(surf.cell_data[key])[first:]  # a copy: a view is the whole array
            surf = polys
        surf = surf.triangulate()
        F = np.asarray(surf.regular_faces, np.int64).reshape(-1, 3) if surf.n_cells else np.zeros((0, 3), np.int64)
        V = np.asarray(surf.points, np.float64)
        active = [] if name is None else [(name, str(field).upper().endswith("CELL"))]
        for key, at_cells in [*active, *((k, True) for k in surf.cell_data.keys()),
                              *((k, False) for k in surf.point_data.keys())]:
            if at_cells:
                c = _colour_array(surf.cell_data[key], surf.n_cells)
                if c is not None:
                    return V, F, linear(c)
            else:
                c = _colour_array(surf.point_data[key], surf.n_points)
                if c is not None:
                    return V, F, linear(c)[F].mean(1)
        return V, F, None
    hint = ("; for a trimesh.Scene give its file's path, or trimesh.load(path, force='mesh')"
            if trimesh is not None and isinstance(mesh, trimesh.Scene) else "")
    raise TypeError(f"mesh must be a trimesh.Trimesh, a pyvista mesh or a mesh file path, got "
                    f"{type(mesh).__name__}{hint}")

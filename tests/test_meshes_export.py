"""Meshes in and out (issue 16, interop): the explicit route's mesh with the texels' albedo as
vertex colours, decimated and written in every format trimesh writes; one texel's iso-surface;
and vtex.Mesh from trimesh and pyvista meshes (and scene files' mesh files) through one code path."""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest

import vtex
from vtex import _core, _meshio, explicit, surfaces
from vtex._meshio import MESH_FORMATS, linear, srgb8
from vtex._pack import pack

trimesh = pytest.importorskip("trimesh")
pv = pytest.importorskip("pyvista")
pytest.importorskip("fast_simplification")

ALBEDO = (0.6, 0.3, 0.1)
RED, BLUE = (0.8, 0.05, 0.05), (0.05, 0.1, 0.9)
COLOURED = (".ply", ".obj", ".glb")  # the formats that keep vertex colours


@pytest.fixture(scope="module")
def ball():
    """A ball of radius 0.35 in a 16^3 texel, one albedo."""
    return vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.35), 16, albedo=ALBEDO)


@pytest.fixture(scope="module")
def two_colour():
    """A ball of radius 0.35 in a 16^3 texel: red below w = 1/2, blue above."""
    n = 16
    c = (np.arange(n) + 0.5) / n
    U = np.stack(np.meshgrid(c, c, c, indexing="ij"), -1)
    d = np.clip(0.5 - (np.linalg.norm(U - 0.5, axis=-1) - 0.35) * n, 0, 1)
    a = np.where(U[..., 2:] < 0.5, RED, BLUE)
    return vtex.Texel.from_grid(d, albedo=a)


@pytest.fixture(scope="module")
def grid_shell(ball):
    """Four trilinear cells over a plane (each cell 1 x 1 x 0.5)."""
    return vtex.Shell.from_surface(surfaces.plane(size=2, cells=2), 0.5, ball, rotations=False)


def _load(path):
    return trimesh.load(str(path), force="mesh", process=False)


# -- writing: every format, round trips through trimesh.load -------------------------------
@pytest.mark.parametrize("ext", sorted(MESH_FORMATS))
def test_each_format_round_trips_through_trimesh(ext, grid_shell, tmp_path):
    """Faces, vertices and bounds come back from every format; the colours from .ply and .obj
    exactly (sRGB uint8), from .glb as glTF defines them (linear uint8), none from .off and
    .stl (STL repeats every corner)."""
    mesh = grid_shell.extract_mesh(path=tmp_path / f"fur{ext}")
    back = _load(tmp_path / f"fur{ext}")
    assert len(back.faces) == len(mesh.faces) > 1000
    np.testing.assert_allclose(back.bounds, mesh.bounds, atol=1e-5)
    assert len(back.vertices) == (3 * len(mesh.faces) if ext == ".stl" else len(mesh.vertices))
    if ext in COLOURED:
        assert back.visual.kind == "vertex"
        want = mesh.visual.vertex_colors
        if ext == ".glb":
            want = np.concatenate([np.round(linear(want) * 255), want[:, 3:]], axis=1).astype(np.uint8)
        np.testing.assert_array_equal(back.visual.vertex_colors, want)
        np.testing.assert_allclose(back.vertices, mesh.vertices, atol=1e-5)
    else:
        assert back.visual.kind is None  # no colour in the file
    assert os.listdir(tmp_path) == [f"fur{ext}"]  # no temporary file left beside it


def test_the_texel_surface_round_trips_in_texel_space(two_colour, tmp_path):
    """Texel.extract_mesh: the unit cube's surface (up to half a voxel outside it) with its
    colours, written and read back."""
    mesh = two_colour.extract_mesh(path=tmp_path / "ball.ply")
    assert mesh.is_watertight
    np.testing.assert_allclose(mesh.bounds, [[0.15] * 3, [0.85] * 3], atol=1 / 16)
    back = _load(tmp_path / "ball.ply")
    np.testing.assert_array_equal(back.visual.vertex_colors, mesh.visual.vertex_colors)
    assert {tuple(c) for c in mesh.visual.vertex_colors[:, :3].tolist()} >= \
        {tuple(srgb8(RED)[:3].tolist()), tuple(srgb8(BLUE)[:3].tolist())}


# -- colours --------------------------------------------------------------------------------
def test_a_constant_albedo_gives_that_colour_everywhere(grid_shell, ball):
    """Every vertex holds the sRGB encoding of the texel's one albedo, on hexahedra and on
    prisms (whose pieces are cut by the UV triangle: the cut's new vertices too)."""
    want = srgb8(np.float32(ALBEDO))
    assert want.tolist() == [203, 149, 89, 255]
    np.testing.assert_array_equal(np.unique(grid_shell.extract_mesh().visual.vertex_colors, axis=0), [want])
    prisms = vtex.Shell.from_surface(trimesh.creation.icosphere(1, 1.0), 0.2, ball, tiling=2)
    np.testing.assert_array_equal(np.unique(prisms.extract_mesh().visual.vertex_colors, axis=0), [want])


def test_two_colours_land_on_their_sides(two_colour):
    """A cell turned upside down (half a turn about x: w along -z): the red half of the texel (w < 1/2) ends on top,
    the blue one below; away from the middle (a voxel either side) the colours are pure."""
    cell = vtex.deform.Affine(np.diag([2.0, -2.0, -2.0]), [0.0, 2.0, 2.0])  # turned about x: w = 1 - z / 2
    mesh = vtex.Shell([cell], two_colour).extract_mesh()
    z, col = mesh.vertices[:, 2], mesh.visual.vertex_colors
    top, bottom = z > 1 + 2 / 16, z < 1 - 2 / 16
    assert top.sum() > 100 and bottom.sum() > 100
    np.testing.assert_array_equal(np.unique(col[top], axis=0), [srgb8(np.float32(RED))])
    np.testing.assert_array_equal(np.unique(col[bottom], axis=0), [srgb8(np.float32(BLUE))])


def test_the_colours_are_the_albedo_the_renderer_reads(two_colour):
    """albedo_at (the vertex colours before encoding) against the core's own trilinear,
    density-weighted albedo (_core.sample_points, what bake reads) at the surface's vertices."""
    shell = vtex.Shell([vtex.deform.Affine.box([0, 0, 0], [1, 1, 1])], two_colour)
    P, _ = explicit.iso_surface(two_colour, 0.5, None)
    P = P[np.all((P > 1e-6) & (P < 1 - 1e-6), axis=1)]
    n = len(P)
    density, albedo, cell, U = np.empty(n, np.float32), np.empty((n, 3), np.float32), np.empty(n, np.int32), \
        np.empty((n, 3))
    _core.sample_points(pack(vtex.Scene(shells=[shell])), P, 2, 0.0, density, albedo, cell, U)
    assert np.all(cell == 0)
    np.testing.assert_allclose(explicit.albedo_at(two_colour, P), albedo, atol=1e-5)
    np.testing.assert_allclose(density, 0.5, atol=1e-4)  # the iso-surface is where the renderer reads 1/2


def test_srgb_encoding_and_decoding_are_inverse():
    c = np.arange(256, dtype=np.uint8)[:, None].repeat(3, 1)
    np.testing.assert_array_equal(srgb8(linear(c))[:, :3], c)


# -- decimation -----------------------------------------------------------------------------
def test_decimation_hits_its_target_and_stays_on_the_surface(two_colour):
    """target_faces within 1 %; every decimated vertex within a voxel of the full surface and
    every vertex of the full surface within a voxel of the decimated one (distances to dense
    samples of the other surface); the colours carried over (the top still red, the bottom blue)."""
    from scipy.spatial import cKDTree

    cell = vtex.deform.Affine(np.diag([2.0, -2.0, -2.0]), [0.0, 2.0, 2.0])
    shell = vtex.Shell([cell], two_colour)
    full = shell.extract_mesh()
    target = len(full.faces) // 8
    small = shell.extract_mesh(target_faces=target)
    assert abs(len(small.faces) - target) <= 0.01 * target
    voxel = 2 / 16
    dense_full = cKDTree(np.concatenate([full.vertices, trimesh.sample.sample_surface(full, 50_000, seed=1)[0]]))
    dense_small = cKDTree(np.concatenate([small.vertices, trimesh.sample.sample_surface(small, 50_000, seed=1)[0]]))
    assert dense_full.query(small.vertices)[0].max() < voxel
    assert dense_small.query(full.vertices)[0].max() < voxel
    z, col = small.vertices[:, 2], small.visual.vertex_colors
    np.testing.assert_array_equal(np.unique(col[z > 1 + 2 * voxel], axis=0), [srgb8(np.float32(RED))])
    np.testing.assert_array_equal(np.unique(col[z < 1 - 2 * voxel], axis=0), [srgb8(np.float32(BLUE))])


def test_decimation_keeps_a_constant_colour_and_writes_the_decimated_mesh(grid_shell, tmp_path):
    mesh = grid_shell.extract_mesh(target_faces=2000, path=tmp_path / "small.ply")
    back = _load(tmp_path / "small.ply")
    assert len(back.faces) == len(mesh.faces) and abs(len(mesh.faces) - 2000) <= 20
    np.testing.assert_array_equal(np.unique(back.visual.vertex_colors, axis=0), [srgb8(np.float32(ALBEDO))])


def test_target_faces_equal_to_the_faces_changes_nothing(ball):
    full = ball.extract_mesh()
    same = ball.extract_mesh(target_faces=len(full.faces))
    np.testing.assert_array_equal(same.vertices, full.vertices)
    np.testing.assert_array_equal(same.faces, full.faces)


# -- bad inputs: clear errors, before any work, and nothing half-written ---------------------
def _no_extraction(monkeypatch):
    def fail(*a, **k):
        raise AssertionError("extracted before the arguments were checked")
    monkeypatch.setattr(_meshio, "iso_points", fail)


@pytest.mark.parametrize("name", ["fur.xyz", "fur.txt", "fur", "fur.gltf"])
def test_an_unknown_extension_is_refused_before_extraction(name, grid_shell, ball, tmp_path, monkeypatch):
    _no_extraction(monkeypatch)
    for extract in (grid_shell.extract_mesh, ball.extract_mesh):
        with pytest.raises(ValueError, match=r"path .* mesh is written by its extension, one of \.ply, \.obj, "
                                             r"\.glb, \.off, \.stl"):
            extract(path=tmp_path / name)
    assert os.listdir(tmp_path) == []


def test_an_unwritable_path_is_refused_before_extraction(grid_shell, tmp_path, monkeypatch):
    _no_extraction(monkeypatch)
    with pytest.raises(ValueError, match="the folder .* does not exist"):
        grid_shell.extract_mesh(path=tmp_path / "missing" / "fur.ply")


@pytest.mark.parametrize("value, error, words", [
    (0, ValueError, r"target_faces must be in \[1, None\], got 0"),
    (-5, ValueError, r"target_faces must be in \[1, None\], got -5"),
    (1.5, TypeError, "target_faces must be an integer, got float"),
    (True, TypeError, "target_faces must be an integer, got bool"),
])
def test_bad_target_faces_are_refused_before_extraction(value, error, words, grid_shell, monkeypatch):
    _no_extraction(monkeypatch)
    with pytest.raises(error, match=words):
        grid_shell.extract_mesh(target_faces=value)


def test_more_target_faces_than_the_mesh_has_is_refused_and_nothing_is_written(ball, tmp_path):
    n = len(ball.extract_mesh().faces)
    with pytest.raises(ValueError, match=f"target_faces must be at most the {n:,} faces the extraction gave, got "
                                         f"{n + 1:,}"):
        ball.extract_mesh(target_faces=n + 1, path=tmp_path / "ball.ply")
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("level, error, words", [(5, ValueError, r"level must be in \[0, 4\], got 5"),
                                                 (-1, ValueError, r"level must be in \[0, 4\], got -1"),
                                                 (2.0, TypeError, "level must be an integer")])
def test_a_bad_level_is_refused_by_name(level, error, words, grid_shell, ball, monkeypatch):
    _no_extraction(monkeypatch)
    for extract in (grid_shell.extract_mesh, ball.extract_mesh):
        with pytest.raises(error, match=words):
            extract(level=level)


def test_a_coarser_level_gives_fewer_faces(ball):
    assert len(ball.extract_mesh(level=2).faces) < len(ball.extract_mesh().faces) / 4


def test_a_failed_write_leaves_the_old_file_whole(grid_shell, tmp_path, monkeypatch):
    """A writer that fails halfway: the file already there is kept as it was, no temporary left."""
    target = tmp_path / "fur.obj"
    target.write_text("old")

    def broken(self, file_obj=None, file_type=None, **kw):
        Path(file_obj).write_text("half")
        raise OSError("disk full")
    monkeypatch.setattr(trimesh.Trimesh, "export", broken)
    with pytest.raises(OSError, match="disk full"):
        grid_shell.extract_mesh(path=target)
    assert target.read_text() == "old" and os.listdir(tmp_path) == ["fur.obj"]


def test_albedo_at_takes_a_texel_and_texel_points(ball):
    with pytest.raises(TypeError, match="texel must be a vtex.Texel, got Shell"):
        explicit.albedo_at(vtex.Shell([vtex.deform.Affine.box([0, 0, 0], [1, 1, 1])], ball), [[0.5, 0.5, 0.5]])
    with pytest.raises(ValueError, match="points must be finite"):
        explicit.albedo_at(ball, [[0.5, np.nan, 0.5]])


def test_a_texel_that_misses_the_iso_value_says_so():
    with pytest.raises(ValueError, match="does not reach density 0.99"):
        vtex.Texel.from_grid(np.full((2, 2, 2), 0.5)).extract_mesh(iso=0.99)


# -- vtex.Mesh from trimesh and pyvista ------------------------------------------------------
def _scene(mesh):
    return vtex.Scene(camera=vtex.Camera(eye=(2.5, -3.0, 2.0), target=(0, 0, 0)), meshes=[mesh],
                      lights=[vtex.DirectionalLight(direction=(-0.3, 0.5, -1.0))])


def _render(mesh):
    return vtex.render(_scene(mesh), 48, 36, threads=2, spp=1).rgba


def test_a_trimesh_renders_as_its_arrays_do():
    """Mesh.from_mesh(trimesh) and Mesh(vertices, faces): the same picture; without colours the
    given colour (or grey), with face colours those colours (sRGB decoded)."""
    ico = trimesh.creation.icosphere(2, 1.0)
    plain = _render(vtex.Mesh(ico.vertices, ico.faces, (0.7, 0.7, 0.7)))
    np.testing.assert_array_equal(_render(vtex.Mesh.from_mesh(ico)), plain)
    assert np.ptp(plain[..., 0]) > 0.3
    faces = np.random.default_rng(1).integers(0, 256, (len(ico.faces), 4)).astype(np.uint8)
    painted = trimesh.Trimesh(ico.vertices, ico.faces, face_colors=faces, process=False)
    want = _render(vtex.Mesh(ico.vertices, ico.faces, linear(faces)))
    np.testing.assert_array_equal(_render(vtex.Mesh.from_mesh(painted)), want)
    assert not np.array_equal(want, plain)


def test_vertex_colours_are_averaged_per_face_in_linear_light():
    ico = trimesh.creation.icosphere(1, 1.0)
    cols = np.random.default_rng(2).integers(0, 256, (len(ico.vertices), 4)).astype(np.uint8)
    m = vtex.Mesh.from_mesh(trimesh.Trimesh(ico.vertices, ico.faces, vertex_colors=cols, process=False))
    np.testing.assert_allclose(m.color, linear(cols)[ico.faces].mean(1))
    assert vtex.Mesh.from_mesh(trimesh.Trimesh(ico.vertices, ico.faces, vertex_colors=cols), color=RED).color.tolist() \
        == list(RED)  # a colour given wins


def test_a_pyvista_mesh_renders_as_its_arrays_do():
    """pyvista: triangles as they are, quads triangulated (pyvista's triangulate), colours from
    cell or point arrays of uint8 RGB(A)."""
    sphere = pv.Sphere(radius=1.0, theta_resolution=16, phi_resolution=12)
    want = _render(vtex.Mesh(sphere.points, sphere.regular_faces, (0.7, 0.7, 0.7)))
    np.testing.assert_array_equal(_render(vtex.Mesh.from_mesh(sphere)), want)
    box = pv.Box(quads=True)  # six quads
    tri = box.triangulate()
    cols = (np.arange(18).reshape(6, 3) * 13).astype(np.uint8)
    box.cell_data["RGB"] = cols
    m = vtex.Mesh.from_mesh(box)
    assert m.faces.shape == (12, 3)
    np.testing.assert_allclose(m.color, linear(np.repeat(cols, 2, axis=0)))
    np.testing.assert_array_equal(_render(m), _render(vtex.Mesh(tri.points, tri.regular_faces,
                                                                 linear(np.repeat(cols, 2, axis=0)))))
    pts = pv.Sphere(radius=1.0, theta_resolution=8, phi_resolution=6)
    pts.point_data["colors"] = np.full((pts.n_points, 3), [255, 128, 0], np.uint8)
    np.testing.assert_allclose(vtex.Mesh.from_mesh(pts).color, np.broadcast_to(linear([255, 128, 0]), (pts.n_cells, 3)))


def test_a_pyvista_mesh_with_lines_keeps_its_polygons_colours():
    mesh = pv.PolyData(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 1.0]]), faces=[3, 0, 1, 2], lines=[2, 2, 3])
    mesh.cell_data["RGB"] = np.array([[10, 20, 30], [200, 100, 50]], np.uint8)  # the line, then the triangle
    m = vtex.Mesh.from_mesh(mesh)
    assert m.faces.tolist() == [[0, 1, 2]]
    np.testing.assert_allclose(m.color, linear([[200, 100, 50]]))


def test_a_mesh_file_reads_with_its_colours(tmp_path):
    ico = trimesh.creation.icosphere(1, 1.0)
    cols = np.random.default_rng(3).integers(0, 256, (len(ico.vertices), 4)).astype(np.uint8)
    trimesh.Trimesh(ico.vertices, ico.faces, vertex_colors=cols, process=False).export(tmp_path / "ico.ply")
    m = vtex.Mesh.from_mesh(tmp_path / "ico.ply")
    assert m.faces.shape == ico.faces.shape
    np.testing.assert_allclose(m.color, linear(cols)[ico.faces].mean(1))


def test_an_extracted_mesh_comes_back_as_a_mesh_of_its_colour(grid_shell, tmp_path):
    fur = vtex.Mesh.from_mesh(grid_shell.extract_mesh(target_faces=1000, path=tmp_path / "fur.glb"))
    np.testing.assert_allclose(fur.color, linear(srgb8(np.float32(ALBEDO)))[None].repeat(len(fur.faces), 0))
    np.testing.assert_allclose(vtex.Mesh.from_mesh(tmp_path / "fur.glb").color[0], ALBEDO, atol=0.005)


@pytest.mark.parametrize("bad, error, words", [
    (42, TypeError, "mesh must be a trimesh.Trimesh, a pyvista mesh or a mesh file path, got int"),
    ([[0, 0, 0]], TypeError, "got list"),
    ("missing.ply", ValueError, "mesh file missing.ply does not exist"),
    (trimesh.Scene(), TypeError, "got Scene; for a trimesh.Scene give its file's path, or trimesh.load(path, "
                                 "force='mesh')"),
])
def test_bad_meshes_are_refused_by_name(bad, error, words):
    with pytest.raises(error, match=re.escape(words)):
        vtex.Mesh.from_mesh(bad)


def test_an_empty_pyvista_mesh_is_refused():
    with pytest.raises(ValueError, match="faces is empty"):
        vtex.Mesh.from_mesh(pv.PolyData(np.zeros((3, 3))))


def test_a_scene_file_mesh_takes_the_files_colours_unless_it_gives_one(tmp_path):
    from vtex.scenefile import load_scene

    ico = trimesh.creation.icosphere(1, 1.0)
    cols = np.random.default_rng(4).integers(0, 256, (len(ico.vertices), 4)).astype(np.uint8)
    trimesh.Trimesh(ico.vertices, ico.faces, vertex_colors=cols, process=False).export(tmp_path / "ico.ply")
    (tmp_path / "own.toml").write_text('[[meshes]]\nfile = "ico.ply"\nscale = 2.0\n')
    (tmp_path / "given.toml").write_text('[[meshes]]\nfile = "ico.ply"\ncolor = [0.1, 0.2, 0.3]\n')
    own = load_scene(tmp_path / "own.toml")[0].meshes[0]
    np.testing.assert_allclose(own.color, linear(cols)[ico.faces].mean(1))
    np.testing.assert_allclose(np.abs(own.vertices).max(), 2.0)
    assert load_scene(tmp_path / "given.toml")[0].meshes[0].color.tolist() == [0.1, 0.2, 0.3]


# -- the docs' example ------------------------------------------------------------------------
def test_the_docs_example_runs(tmp_path, monkeypatch):
    """The code block of docs/mapping.md's section on mesh files runs as written (from a
    temporary folder: it writes there)."""
    text = (Path(__file__).resolve().parent.parent / "docs" / "mapping.md").read_text()
    section = text[text.index("### Mesh files"):]
    block = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    exec(compile(block, "docs/mapping.md", "exec"), {})

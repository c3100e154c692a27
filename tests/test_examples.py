"""vtex.examples: the shipped meshes are what tools/make_example_meshes.py makes, have the
properties the docs rely on (a closed pebble, an open leaf), and ship in an installed vtex; the
example texels are what their sources say (the pebble's volume against trimesh's, the pelts
against the gallery scenes' own tables)."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
import trimesh

import vtex
from vtex import examples
from vtex.author import pelt, strands

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "gallery" / "data"


def test_the_shipped_meshes_are_what_the_tool_makes(tmp_path):
    run = subprocess.run([sys.executable, str(ROOT / "tools" / "make_example_meshes.py"), str(tmp_path)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    made = sorted(p.name for p in tmp_path.iterdir())
    assert made == [f for f in examples.files() if f.endswith((".ply", ".obj"))]
    assert examples.files() == sorted(p.name for p in DATA.iterdir())
    for name in made:  # the same meshes (trimesh releases write the same numbers with other spacing)
        ours, shipped = (trimesh.load(path, process=False, force="mesh")
                         for path in (tmp_path / name, examples.data_path(name)))
        np.testing.assert_array_equal(ours.faces, shipped.faces, err_msg=name)
        np.testing.assert_allclose(ours.vertices, shipped.vertices, rtol=0, atol=1e-7, err_msg=name)
        if name.endswith(".ply"):  # the pebble's vertex colours
            np.testing.assert_array_equal(ours.visual.vertex_colors, shipped.visual.vertex_colors, err_msg=name)


def test_the_smoke_volume_is_the_openvdb_fixture():
    """tools/make_vdb_fixtures.py writes it with OpenVDB (tests/data/vdb/fog_ball.vdb)."""
    fixture = ROOT / "tests" / "data" / "vdb" / "fog_ball.vdb"
    assert examples.data_path("smoke.vdb").read_bytes() == fixture.read_bytes()
    texel = vtex.Texel.from_vdb(examples.data_path("smoke"), grid="smoke")
    assert texel.metadata["density_divided_by"] == pytest.approx(2.5)


def test_the_meshes_are_small_and_shaped_as_the_docs_say():
    assert sum(examples.data_path(n).stat().st_size for n in examples.files()) < 100_000
    pebble, leaf, stem = examples.mesh("pebble"), examples.mesh("leaf.obj"), examples.mesh("stem")
    assert pebble.is_watertight and pebble.is_winding_consistent and pebble.volume > 0
    assert len(pebble.faces) == 1280 and pebble.visual.vertex_colors.shape == (len(pebble.vertices), 4)
    assert not leaf.is_watertight and len(leaf.faces) == 384 and leaf.visual.kind == "vertex"
    assert stem.is_watertight and stem.volume > 0
    # the stem ends at the leaf's base (x = 0), where the leaf starts
    assert np.isclose(stem.bounds[1, 0], 0.0) and np.isclose(leaf.bounds[0, 0], 0.0)


def test_unknown_names_and_folders_are_refused_with_the_choices(tmp_path):
    with pytest.raises(ValueError, match="no example file 'ant'.*pebble.ply"):
        examples.mesh("ant")
    with pytest.raises(ValueError, match="'smoke' is not an example mesh; the meshes: leaf.obj, pebble.ply, stem.obj"):
        examples.mesh("smoke")
    with pytest.raises(ValueError, match="no example texel 'moss'.*fur, grass, leaf, pebble"):
        examples.texel("moss")
    with pytest.raises(ValueError, match="folder must be an existing folder"):
        examples.copy("leaf", folder=tmp_path / "missing")
    with pytest.raises(ValueError, match="kind must be one of"):
        examples.folder("textures")
    with pytest.raises(ValueError, match="no example file"):  # nothing written when one name is wrong
        examples.copy("leaf", "nope", folder=tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_copy_writes_the_files_for_the_command_line(tmp_path):
    paths = examples.copy("leaf", "stem.obj", folder=tmp_path)
    assert paths == [tmp_path / "leaf.obj", tmp_path / "stem.obj"]
    assert paths[0].read_bytes() == examples.data_path("leaf").read_bytes()


def test_the_pebble_texel_keeps_the_mesh_volume():
    """Oracle: trimesh's signed volume of the mesh, fitted into the cube as from_mesh fits it
    (the largest extent spanning the cube)."""
    mesh = examples.mesh("pebble")
    texel = examples.texel("pebble", resolution=64)
    assert texel.metadata["mode"] == "volume"
    scale = 1.0 / mesh.extents.max()
    fine = texel.level(6)["density"]
    assert abs(fine.sum() / 64 ** 3 - mesh.volume * scale ** 3) < 0.01 * mesh.volume * scale ** 3
    assert examples.texel("leaf", resolution=16).metadata["mode"] == "surface"


@pytest.mark.parametrize("name, scene", [("fur", "fur_torus"), ("grass", "grass_terrain")])
def test_the_pelts_are_the_gallery_scenes(name, scene):
    """The scene file's own [texels] table, read with tomllib and built by hand, gives the same texel."""
    table = dict(next(iter(tomllib.loads(examples.path(scene).read_text())["texels"].values()))["pelt"])
    opts = {k: table.pop(k) for k in ("radius", "albedo_root", "albedo_tip")}
    table.pop("resolution"), table.pop("copies", None)
    expected = strands(pelt(**table), resolution=16, **opts)
    got = examples.texel(name, resolution=16)
    for key in ("density", "albedo", "sggx"):
        np.testing.assert_array_equal(got.level(4)[key], expected.level(4)[key])


def test_an_installed_vtex_holds_the_files():
    installed = Path(vtex.__file__).resolve().parent
    if installed == ROOT / "src" / "vtex":  # a source checkout or an editable install reads gallery/data
        assert examples.folder("data") == DATA
    else:  # a wheel's install, as CI's
        assert examples.folder("data") == installed / "data"
    for p in DATA.iterdir():
        assert (examples.folder("data") / p.name).read_bytes() == p.read_bytes()
    assert isinstance(trimesh.load(examples.data_path("leaf"), force="mesh"), trimesh.Trimesh)


def test_folder_prefers_the_package_s_own_copy(tmp_path):
    """The lookup of an installed vtex, without building a wheel: a copy of the module with
    ``scenes`` and ``data`` folders beside it reads those, not the repository's."""
    import importlib.util
    import shutil

    package = tmp_path / "site" / "vtex"
    (package / "scenes").mkdir(parents=True)
    (package / "data").mkdir()
    shutil.copy(examples.__file__, package / "examples.py")
    (package / "scenes" / "only_here.toml").write_text("")
    shutil.copy(DATA / "leaf.obj", package / "data" / "leaf.obj")
    spec = importlib.util.spec_from_file_location("examples_copy", package / "examples.py")
    copy = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(copy)
    assert copy.folder() == package / "scenes" and copy.names() == ["only_here"]
    assert copy.folder("data") == package / "data" and copy.files() == ["leaf.obj"]
    shutil.rmtree(package / "data")
    with pytest.raises(FileNotFoundError, match="example data are missing.*reinstall vtex"):
        copy.folder("data")  # neither the package's copy nor a repository two folders up

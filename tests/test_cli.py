"""The `vtex` command line: the demo writes a PNG and an EXR of the asked size; bad arguments
exit with argparse's status 2 and a message."""

from __future__ import annotations

import struct
import subprocess
import sys

import numpy as np
import pytest

import vtex
from vtex import cli


def png_size(path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def test_demo_writes_png_and_exr(tmp_path, capsys):
    out = tmp_path / "new" / "folder"  # created on demand
    assert cli.main(["demo", "-o", str(out), "--size", "64x32", "--resolution", "16", "--threads", "2"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["demo.exr", "demo.png"]
    assert png_size(out / "demo.png") == (64, 32)
    import OpenEXR

    with OpenEXR.File(str(out / "demo.exr"), separate_channels=True) as f:
        channels = {name: ch.pixels for name, ch in f.channels().items()}
    assert {"R", "G", "B", "A", "Z", "N.X", "P.X", "albedo.R", "alpha", "evals", "crossings",
            "cell_id"} <= set(channels)
    assert channels["R"].shape == (32, 64)
    # both demo cells show, over a floor that fills the rest of the lower picture
    assert set(np.unique(channels["cell_id"]).tolist()) >= {0xFFFFFFFF, 0, 1}  # 0xFFFFFFFF: no cell
    assert np.all(np.isfinite(channels["R"]))
    printed = capsys.readouterr().out
    assert str((out / "demo.png").resolve()) in printed and str((out / "demo.exr").resolve()) in printed


@pytest.mark.parametrize("size", ["64by32", "0x32", "64x", "x", "64x32x2", "-4x4", "70000x10"])
def test_invalid_size_exits_with_usage_error(size, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["demo", "-o", str(tmp_path), "--size", size, "--resolution", "16"])
    assert exc.value.code == 2
    assert "--size" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv", [["demo", "--resolution", "17"], ["demo", "--resolution", "abc"], [],
                                  ["render"], ["demo", "--threads", "two"]])
def test_other_bad_arguments_exit_with_usage_error(argv):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2


def test_errors_from_the_library_are_reported_not_raised(tmp_path, capsys):
    """--threads 0 passes argparse but the renderer refuses it: status 2 and one message line."""
    code = cli.main(["demo", "-o", str(tmp_path), "--size", "8x8", "--resolution", "16", "--threads", "0"])
    assert code == 2
    err = capsys.readouterr().err
    assert "vtex demo: error:" in err and "threads" in err
    assert list(tmp_path.iterdir()) == []


def test_help_exits_cleanly(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["demo", "--help"])
    assert exc.value.code == 0
    assert "--size" in capsys.readouterr().out


@pytest.mark.slow
def test_module_entry_point(tmp_path):
    """`python -m vtex.cli` in a fresh interpreter, run from another folder."""
    r = subprocess.run([sys.executable, "-m", "vtex.cli", "demo", "-o", str(tmp_path), "--size", "32x16",
                        "--resolution", "16"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert png_size(tmp_path / "demo.png") == (32, 16)
    r = subprocess.run([sys.executable, "-m", "vtex.cli", "demo", "--size", "nope"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "--size" in r.stderr


def test_size_over_the_pixel_limit_is_a_usage_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["demo", "-o", str(tmp_path), "--size", "16384x16384"])
    assert exc.value.code == 2
    assert "Mpixel" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_voxelize_then_info(tmp_path, capsys):
    trimesh = pytest.importorskip("trimesh")
    mesh = tmp_path / "ball.stl"
    trimesh.creation.icosphere(subdivisions=3).export(mesh)
    out = tmp_path / "ball.vtex"
    assert cli.main(["voxelize", str(mesh), "-o", str(out), "--resolution", "16"]) == 0
    texel = vtex.Texel.load(out)
    assert texel.resolution == 16 and texel.metadata["mode"] == "volume"
    assert texel.metadata["source"] == [str(mesh.resolve())]
    capsys.readouterr()
    assert cli.main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "16^3" in text and "volume" in text and str(texel.stats()["nodes"]) in text


def test_voxelize_refuses_a_bad_output_before_work(tmp_path, capsys):
    trimesh = pytest.importorskip("trimesh")
    mesh = tmp_path / "ball.stl"
    trimesh.creation.icosphere(subdivisions=1).export(mesh)
    assert cli.main(["voxelize", str(mesh), "-o", str(tmp_path / "no" / "t.vtex")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert cli.main(["voxelize", str(mesh), "-o", str(tmp_path / "t.png")]) == 2
    assert ".vtex" in capsys.readouterr().err
    assert cli.main(["voxelize", str(tmp_path / "missing.obj"), "-o", str(tmp_path / "t.vtex")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ball.stl"]


def test_info_on_a_broken_file_is_a_clean_error(tmp_path, capsys):
    bad = tmp_path / "bad.vtex"
    bad.write_bytes(b"not a texel")
    assert cli.main(["info", str(bad)]) == 2
    assert "bad.vtex" in capsys.readouterr().err


PLANE = '[render]\nsize = [8, 8]\n\n[[meshes]]\ntype = "plane"\n'


@pytest.fixture
def plane_scene(tmp_path):
    (tmp_path / "plane.toml").write_text(PLANE)
    return tmp_path / "plane.toml"


def _not_built(monkeypatch):
    """Make building a scene fail the test: the outputs must be checked first."""
    monkeypatch.setattr(cli, "build", lambda checked: pytest.fail("the scene was built before the check"))


@pytest.mark.parametrize("output, frames, words", [
    ("out.png", None, "out.png: it is a folder"),
    ("seq/a.png", "0:5", "a_0003.png: it is a folder"),
    ("missing/a.png", None, "does not exist"),
    ("/proc/x.png", None, "cannot write"),  # root passes os.access there: the probe file finds it
])
def test_render_checks_every_output_before_building(plane_scene, monkeypatch, capsys, output, frames, words):
    if output.startswith("/proc") and not __import__("os").path.isdir("/proc"):
        pytest.skip("no /proc here")
    folder = plane_scene.parent
    (folder / "out.png").mkdir()
    (folder / "seq" / "a_0003.png").mkdir(parents=True)
    _not_built(monkeypatch)
    argv = ["render", str(plane_scene), "-o", str(folder / output)] + (["--frames", frames] if frames else [])
    assert cli.main(argv) == 2
    assert words in capsys.readouterr().err
    assert sorted(p.name for p in (folder / "seq").iterdir()) == ["a_0003.png"]


def test_system_errors_are_one_line_and_bugs_keep_their_traceback(plane_scene, monkeypatch, capsys):
    import errno
    import os

    from vtex.image import Image

    def full(self, path):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
    monkeypatch.setattr(Image, "save", full)
    out = plane_scene.parent / "x.png"
    assert cli.main(["render", str(plane_scene), "-o", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]  # after the progress bar
    assert err == f"vtex render: error: {out}: No space left on device"
    for raised, code, words in [(MemoryError("Unable to allocate 8.00 TiB"), 1, "out of memory: Unable to allocate"),
                                (OverflowError("math range error"), 2, "math range error")]:
        monkeypatch.setattr(cli, "render", lambda *a, raised=raised, **k: (_ for _ in ()).throw(raised))
        assert cli.main(["render", str(plane_scene), "-o", str(out)]) == code
        err = capsys.readouterr().err
        assert words in err and "Traceback" not in err
    monkeypatch.setattr(cli, "render", lambda *a, **k: (_ for _ in ()).throw(RuntimeError("a bug")))
    with pytest.raises(RuntimeError, match="a bug"):  # unexpected: the traceback stays visible
        cli.main(["render", str(plane_scene), "-o", str(out)])


@pytest.mark.parametrize("scene, words", [(".", "is a directory"), ("/dev/zero", "is a device, not a regular file")])
def test_a_scene_that_is_not_a_regular_file_says_so(tmp_path, capsys, scene, words):
    if not __import__("os").path.exists(scene):
        pytest.skip(f"no {scene} here")
    assert cli.main(["render", scene, "-o", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert words in err and "does not exist" not in err


def test_info_and_voxelize_say_what_a_path_that_is_not_a_file_is(tmp_path, capsys):
    assert cli.main(["info", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err
    fifo = tmp_path / "fifo"
    __import__("os").mkfifo(fifo)
    assert cli.main(["info", str(fifo)]) == 2  # not read: it would block forever
    assert "is a named pipe (FIFO), not a regular file" in capsys.readouterr().err
    assert cli.main(["voxelize", str(tmp_path), "-o", str(tmp_path / "t.vtex")]) == 2
    assert "mesh file" in capsys.readouterr().err and not (tmp_path / "t.vtex").exists()


FOLDED = """[render]
size = [24, 16]
[camera]
eye = [0.0, -3.0, 2.0]
target = [0.0, 0.0, 0.0]
[texels.fur]
pelt = { count = 40, seed = 1, radius = 0.03, resolution = 16 }
[[shells]]
surface = { type = "torus", major = 1.0, minor = 0.38, cells = [12, 6] }
height = 0.9
texels = ["fur"]
kind = "trilinear"
"""


@pytest.fixture
def folded_scene(tmp_path):
    """A torus whose height (0.9) is past its hole's radius (0.62): the inner cells fold."""
    (tmp_path / "folded.toml").write_text(FOLDED)
    return tmp_path / "folded.toml"


def test_render_folds_option_overrides_the_scene_file(folded_scene, tmp_path, capsys):
    assert cli.main(["render", str(folded_scene), "-o", str(tmp_path / "a.png"), "--spp", "1"]) == 2
    assert "fold" in capsys.readouterr().err
    assert cli.main(["render", str(folded_scene), "-o", str(tmp_path / "c.png"), "--spp", "1", "--folds",
                     "clamp"]) == 0
    with pytest.warns(vtex.mapping.FoldWarning):
        assert cli.main(["render", str(folded_scene), "-o", str(tmp_path / "i.png"), "--spp", "1", "--folds",
                         "ignore"]) == 0
    assert (tmp_path / "c.png").stat().st_size > 100 and (tmp_path / "i.png").stat().st_size > 100


def test_render_shading_option_overrides_the_scene_file(tmp_path):
    scene = tmp_path / "ball.toml"
    scene.write_text(FOLDED.replace("height = 0.9", "height = 0.2") + '[[lights]]\ntype = "directional"\n')
    outs = {}
    for shading in ("ellipsoid", "normal"):
        out = tmp_path / f"{shading}.exr"
        assert cli.main(["render", str(scene), "-o", str(out), "--spp", "1", "--shading", shading]) == 0
        img = vtex.Image.load(out)
        assert img.metadata["shading"] == shading
        outs[shading] = img.rgba
    assert np.abs(outs["ellipsoid"] - outs["normal"]).max() > 0.01  # the model changed the picture


def test_a_bad_shading_or_folds_is_a_usage_error(folded_scene, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["render", str(folded_scene), "-o", str(tmp_path / "x.png"), "--shading", "phong"])
    assert exc.value.code == 2 and "shading must be one of" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        cli.main(["render", str(folded_scene), "-o", str(tmp_path / "x.png"), "--folds", "fix"])
    assert exc.value.code == 2 and "--folds" in capsys.readouterr().err


@pytest.mark.parametrize("where", ["garden.vtexlib", "garden"])
def test_info_lists_every_texel_of_a_library(where, tmp_path, capsys):
    lib = vtex.TexelLibrary()
    lib.add("ball", vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.3), 16), kind="pebble")
    lib.add("box", vtex.Texel.from_grid(np.ones((8, 8, 8))))
    path = lib.save(tmp_path / where)
    assert cli.main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "library     2 texels" in out
    assert "\n  ball\n    resolution  16^3" in out and "\n  box\n    resolution  8^3" in out
    assert "kind        pebble" in out


def test_info_on_a_broken_library_is_a_clean_error(tmp_path, capsys):
    (tmp_path / "bad.vtexlib").write_bytes(b"not a zip")
    assert cli.main(["info", str(tmp_path / "bad.vtexlib")]) == 2
    assert "bad.vtexlib" in capsys.readouterr().err


def test_render_takes_an_example_scene_by_name(tmp_path, capsys):
    assert cli.main(["render", "fur_torus", "-o", str(tmp_path / "fur.png"), "--size", "32x24", "--spp", "1"]) == 0
    assert (tmp_path / "fur.png").stat().st_size > 500
    assert cli.main(["render", "no_such_scene", "-o", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "no example scene 'no_such_scene'" in err and "fur_torus" in err


def test_the_example_scenes_are_the_gallery_s_and_ship_in_the_package():
    """Every gallery scene is an example; an installed (not editable) vtex holds them itself."""
    from pathlib import Path

    gallery = Path(__file__).resolve().parent.parent / "gallery" / "scenes"
    assert vtex.examples.names() == sorted(p.stem for p in gallery.glob("*.toml"))
    installed = Path(vtex.__file__).resolve().parent
    if installed != gallery.parent.parent / "src" / "vtex":  # a wheel's install, as CI's
        assert vtex.examples.folder() == installed / "scenes"
        for p in gallery.glob("*.toml"):
            assert (installed / "scenes" / p.name).read_text() == p.read_text()


def test_a_scene_files_fold_warning_names_the_file_and_the_shells_line(folded_scene):
    line = 1 + folded_scene.read_text().splitlines().index("[[shells]]")
    text = folded_scene.read_text().replace("[[shells]]", '[[shells]]\nfolds = "ignore"', 1)
    folded_scene.write_text(text)
    with pytest.warns(vtex.mapping.FoldWarning) as warned:
        vtex.scenefile.load_scene(folded_scene)
    (w,) = [w for w in warned if issubclass(w.category, vtex.mapping.FoldWarning)]
    assert w.filename == str(folded_scene) and w.lineno == line, (w.filename, w.lineno)
    assert str(w.message).startswith(f"{folded_scene.name}, shells[0]: folds='ignore' keeps")

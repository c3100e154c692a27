"""Scene files: a valid file builds the scene it describes; every malformed one is refused
before anything renders, with the file, the key and its line named."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

import vtex
from vtex.cli import main
from vtex.scenefile import SceneFileError, load_scene

GOOD = """\
[render]
size = [64, 48]

[camera]
eye = [0, -3, 2]
target = [0, 0, 0]
fov = 35

[[lights]]
type = "directional"
direction = [-0.3, 0.5, -1]

[[lights]]
type = "point"
position = [1, -1, 2]
intensity = 0.5

[texels.ball]
file = "ball.vtex"

[texels.fur]
tuft = { count = 20, seed = 1, radius = 0.02, resolution = 16 }

[[shells]]
surface = { type = "torus", major = 1.0, minor = 0.35, cells = [12, 6] }
height = 0.1
texels = ["ball", "fur"]
kind = "tricubic"
base_color = [0.3, 0.2, 0.1]

[[meshes]]
type = "plane"
center = [0, 0, -0.5]
size = 6
"""


@pytest.fixture
def folder(tmp_path):
    vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.4), 16).save(tmp_path / "ball.vtex")
    (tmp_path / "scene.toml").write_text(GOOD)
    return tmp_path


def test_a_valid_scene_builds_what_it_describes(folder):
    scene, options = load_scene(folder / "scene.toml")
    assert options == {"size": (64, 48)}
    assert scene.camera.fov == 35 and scene.camera.eye == (0.0, -3.0, 2.0)
    assert [type(l).__name__ for l in scene.lights] == ["DirectionalLight", "PointLight"]
    (shell,) = scene.shells
    assert len(shell.deformations) == 72 and isinstance(shell.deformations[0], vtex.deform.Tricubic)
    assert len(scene.meshes) == 2  # the shell's base surface and the plane
    np.testing.assert_allclose(scene.meshes[0].color, [0.3, 0.2, 0.1])


def _broken(folder, old, new):
    text = GOOD.replace(old, new)
    assert text != GOOD
    (folder / "bad.toml").write_text(text)
    with pytest.raises(SceneFileError) as err:
        load_scene(folder / "bad.toml")
    return str(err.value)


def _line_of(text, needle):
    return next(k + 1 for k, line in enumerate(GOOD.replace(*text).splitlines()) if needle in line)


@pytest.mark.parametrize("old, new, key, words", [
    ("height = 0.1", "hieght = 0.1", "hieght", "unknown key"),
    ("fov = 35", "fov = \"wide\"", "fov", "must be a positive number"),
    ("kind = \"tricubic\"", "kind = \"bicubic\"", "kind", "must be one of"),
    ("file = \"ball.vtex\"", "file = \"missing.vtex\"", "file", "does not exist"),
    ("texels = [\"ball\", \"fur\"]", "texels = [\"ball\", \"hair\"]", "texels", "which no [texels.hair]"),
    ("type = \"torus\"", "type = \"klein\"", "surface", "must be one of"),
    ("size = 6", "size = 6\ncolour = [1, 0, 0]", "colour", "unknown key"),
    ("count = 20", "count = -20", "tuft", "integer"),
])
def test_malformed_scenes_name_the_key_and_its_line(folder, old, new, key, words):
    message = _broken(folder, old, new)
    assert words in message and "bad.toml" in message
    assert f"line {_line_of((old, new), key + ' =')}" in message or f"line {_line_of((old, new), key)}" in message


def test_a_height_that_folds_is_an_error_of_the_shell(folder):
    message = _broken(folder, "height = 0.1", "height = 0.9")
    assert "shells[0]" in message and "fold" in message


def test_not_toml_and_missing_files_are_refused(folder):
    (folder / "bad.toml").write_text("[camera\neye = 1")
    with pytest.raises(SceneFileError, match="not valid TOML"):
        load_scene(folder / "bad.toml")
    with pytest.raises(SceneFileError, match="does not exist"):
        load_scene(folder / "nothing.toml")


def test_scene_files_never_run_code(folder):
    """Values are data: a string that looks like Python stays a string (and is refused)."""
    message = _broken(folder, "height = 0.1", "height = \"__import__('os').system('false')\"")
    assert "must be a positive number" in message


@pytest.mark.slow
def test_cli_renders_a_scene_file(folder, capsys):
    out = folder / "out.png"
    assert main(["render", str(folder / "scene.toml"), "-o", str(out)]) == 0
    from PIL import Image
    assert Image.open(out).size == (64, 48)


def test_cli_refuses_a_bad_scene_before_rendering(folder, capsys):
    (folder / "bad.toml").write_text(GOOD.replace("height = 0.1", "hieght = 0.1"))
    assert main(["render", str(folder / "bad.toml"), "-o", str(folder / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "hieght" in err and not (folder / "x.png").exists()

"""Scene files: a valid file builds the scene it describes; every malformed one is refused
before anything renders, with the file, the key and its line named."""

from __future__ import annotations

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
    assert options == {"size": (64, 48), "render": vtex.antialias.DEFAULT}  # [render] sets no spp or lod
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


MESHY = """\
[texels.ball]
file = "ball.vtex"

[[shells]]
surface = { type = "icosphere", radius = 1.0, subdivisions = 1 }
height = "heights.npy"
density_scale = 0.5
texels = ["ball"]
tiling = 3.5
wind = { strength = 0.3, gravity = 0.2 }

[[shells]]
surface = { type = "mesh", example = "ant.ply", scale = 0.05 }
height = 0.04
texels = ["ball"]
kind = "prism"
folds = "clamp"
"""


def test_mesh_surfaces_per_vertex_values_and_wind(folder):
    (folder / "meshy.toml").write_text(MESHY)
    np.save(folder / "heights.npy", np.linspace(0.1, 0.2, 42))  # an icosphere of 1 subdivision has 42 vertices
    scene, _ = load_scene(folder / "meshy.toml")
    sphere, ant = scene.shells
    assert isinstance(sphere.deformations[0], vtex.deform.Prism) and len(sphere.deformations) == 80
    np.testing.assert_allclose(sorted(sphere.heights), np.linspace(0.1, 0.2, 42))
    np.testing.assert_allclose(sphere.density_scale, 0.5)
    assert sphere.at(1.0) is not sphere and ant.at(1.0) is ant  # only the first blows in the wind
    assert ant.surface.uv_source == "box projection" and len(ant.deformations) == ant.surface.cells


@pytest.mark.parametrize("old, new, words", [
    ("wind = { strength = 0.3, gravity = 0.2 }", "wind = { strenght = 0.3 }", "unknown key"),
    ("wind = { strength = 0.3, gravity = 0.2 }", "wind = { strength = 0.3, gust = 2 }", "[0, 1]"),
    ('example = "ant.ply"', 'example = "bunny.ply"', "must be one of"),
    ('example = "ant.ply"', 'example = "ant.ply", file = "ant.ply"', "exactly one of file or example"),
    ('height = "heights.npy"', 'height = "heights.txt"', ".npy file"),
    ('height = "heights.npy"', 'height = "other.npy"', "does not exist"),
    ("tiling = 3.5", "tiling = -1", "positive"),
])
def test_malformed_mesh_shells_are_refused(folder, old, new, words):
    np.save(folder / "heights.npy", np.full(42, 0.1))
    text = MESHY.replace(old, new)
    assert text != MESHY
    (folder / "bad.toml").write_text(text)
    with pytest.raises(SceneFileError) as err:
        load_scene(folder / "bad.toml")
    assert words in str(err.value) and "shells[" in str(err.value) and "line" in str(err.value)


def test_a_height_file_of_the_wrong_length_names_the_key(folder):
    (folder / "meshy.toml").write_text(MESHY)
    np.save(folder / "heights.npy", np.full(41, 0.1))
    with pytest.raises(SceneFileError, match=r"shells\[0\].*height"):
        load_scene(folder / "meshy.toml")


def test_a_height_file_that_is_not_npy_says_so(folder):
    """numpy's own message spoke of pickled data (issue 12)."""
    (folder / "meshy.toml").write_text(MESHY)
    (folder / "heights.npy").write_text("0.1 0.2 0.3\n")
    with pytest.raises(SceneFileError, match=r"shells\[0\].*is not a .npy file") as err:
        load_scene(folder / "meshy.toml")
    assert "pickle" not in str(err.value)


def test_a_texel_file_that_is_a_folder_says_so(folder):
    (folder / "dot.toml").write_text(MESHY.replace('file = "ball.vtex"', 'file = "."'))
    np.save(folder / "heights.npy", np.full(42, 0.1))
    with pytest.raises(SceneFileError, match=r"is a directory.*texels.ball.file|texels.ball.file.*is a directory"):
        load_scene(folder / "dot.toml")


SHELL = '[texels.t]\nfile = "ball.vtex"\n\n[[shells]]\nsurface = { type = "plane" }\nheight = 0.1\n'


# Every table and array of the format given the wrong TOML type: (file text, line, what is named).
@pytest.mark.parametrize("text, line, named", [
    ("meshes = [1, 2]", 1, "meshes[0]"),
    ("meshes = 5", 1, "meshes"),
    ('[meshes]\ntype = "plane"', 1, "meshes"),
    ("[shells]\nheight = 1", 1, "shells"),
    ("shells = 5", 1, "shells"),
    ("shells = [1]", 1, "shells[0]"),
    ("camera = 5", 1, "camera"),
    ("[[camera]]\nfov = 30", 1, "camera"),
    ("[[render]]\nsize = [4, 4]", 1, "render"),
    ("render = [1]", 1, "render"),
    ("[[animation]]\nfps = 24", 1, "animation"),
    ("lights = [1]", 1, "lights[0]"),
    ("lights = 5", 1, "lights"),
    ('[lights]\ntype = "point"', 1, "lights"),
    ("[texels]\nt = 5", 2, "texels.t"),
    ("texels = 5", 1, "texels"),
    ('[[texels]]\nfile = "ball.vtex"', 1, "texels"),
    ("[texels.t]\ntuft = 5", 2, "texels.t.tuft"),
    (SHELL + "texels = 5", 7, "shells[0].texels"),
    (SHELL + "texels = [1]", 7, "shells[0].texels"),
    (SHELL + 'texels = [["t"]]', 7, "shells[0].texels"),
    (SHELL + "texels = []", 7, "shells[0].texels"),
    (SHELL.replace('{ type = "plane" }', "5") + 'texels = ["t"]', 5, "shells[0].surface"),
    (SHELL.replace('"plane"', "[1]") + 'texels = ["t"]', 5, "shells[0].surface.type"),
    (SHELL + 'texels = ["t"]\nwind = 5', 8, "shells[0].wind"),
    ('x = 1\n[[lights]]\ntype = "point"\n[[lights]]\ntype = 5', 1, "x"),
    ('[[lights]]\ntype = "point"\n[[lights]]\ntype = 5', 4, "lights[1].type"),
])
def test_wrong_toml_types_name_the_file_and_line(folder, text, line, named):
    (folder / "bad.toml").write_text(text + "\n")
    with pytest.raises(SceneFileError) as err:
        load_scene(folder / "bad.toml")
    assert f"bad.toml, line {line}: {named}:" in str(err.value)


def test_deeply_nested_toml_is_a_scene_file_error(folder):
    (folder / "deep.toml").write_text("a = " + "[" * 2000 + "]" * 2000 + "\n")
    with pytest.raises(SceneFileError, match="nested too deeply"):
        load_scene(folder / "deep.toml")


@pytest.mark.parametrize("size, words", [("[1.9, 2.9]", "two integers"), ("[16384, 16384]", "Mpixel"),
                                         ("[0, 4]", "width"), ("[70000, 1]", "width")])
def test_render_sizes_follow_the_renderers_rule(folder, size, words):
    message = _broken(folder, "size = [64, 48]", f"size = {size}")
    assert "line 2: render.size" in message and words in message


def test_render_sizes_written_as_whole_floats_are_taken(folder):
    (folder / "whole.toml").write_text(GOOD.replace("size = [64, 48]", "size = [64.0, 48.0]"))
    assert load_scene(folder / "whole.toml")[1]["size"] == (64, 48)


def test_a_named_file_that_is_a_folder_says_so(folder):
    message = _broken(folder, 'file = "ball.vtex"', 'file = "."')
    assert "line 19: texels.ball.file" in message and "is a directory" in message


def test_a_mesh_scale_that_overflows_names_the_key(folder):
    trimesh = pytest.importorskip("trimesh")
    trimesh.creation.icosphere(subdivisions=1).export(folder / "ico.ply")
    text = MESHY.replace('example = "ant.ply", scale = 0.05', 'file = "ico.ply", scale = 1e300')
    (folder / "big.toml").write_text(text)
    np.save(folder / "heights.npy", np.full(42, 0.1))
    with pytest.raises(SceneFileError, match=r"line 13: shells\[1\].surface: scale = 1e\+300 put"):
        load_scene(folder / "big.toml")
    (folder / "floor.toml").write_text('[[meshes]]\nfile = "ico.ply"\nscale = 1e300\n')
    with pytest.raises(SceneFileError, match=r"line 1: meshes\[0\]: scale = 1e\+300 put"):
        load_scene(folder / "floor.toml")


def test_a_npy_header_claiming_more_than_the_file_holds_is_refused_before_reading(folder):
    import io
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (2 ** 40,)})
    (folder / "heights.npy").write_bytes(header.getvalue() + bytes(64))
    (folder / "meshy.toml").write_text(MESHY)
    claims = r"line 6: shells\[0\].height: .*claims an array of shape \(1099511627776,\)"
    with pytest.raises(SceneFileError, match=claims):
        load_scene(folder / "meshy.toml")


@pytest.mark.parametrize("old, new, key", [
    ("size = [64, 48]", "size = [64, 48]\nambient = [1e300, 1e300, 1e300]", "ambient"),
    ("intensity = 0.5", "intensity = 1e308", "intensity"),
    ("size = 6", "size = 6\nspecular = 1e300", "specular"),
    ("base_color = [0.3, 0.2, 0.1]", "base_color = [0.3, 0.2, 1e300]", "base_color"),
])
def test_light_values_past_the_bound_are_refused_by_the_schema(folder, old, new, key):
    message = _broken(folder, old, new)
    assert f"line {_line_of((old, new), key + ' =')}" in message and "1e+06" in message


def test_a_grid_shell_that_will_not_fit_is_refused_before_anything_is_built(folder, monkeypatch):
    from vtex import _limits
    monkeypatch.setattr(_limits, "memory_available", lambda: 2 ** 30)
    monkeypatch.setattr(vtex.Texel, "load", lambda path: pytest.fail("a texel was loaded before the check"))
    message = _broken(folder, "major = 1.0, minor = 0.35, cells = [12, 6]", "major = 1.0, minor = 0.35, cells = 16384")
    assert "line 25: shells[0]: a 16384 x 16384 grid" in message and "GiB" in message
    message = _broken(folder, 'kind = "tricubic"', 'kind = "tricubic"\ntiling = [1024, 1024]')
    assert "line 29: shells[0]: a shell of 75,497,472 tricubic cells needs about 288.0 GiB" in message


@pytest.mark.parametrize("old, new, words", [
    ("count = 20,", "count = 20, height = 1e300,", "texels.fur.tuft.height: must be a number in [0, 10]"),
    ("count = 20,", "count = 20, droop = -2147483648,", "texels.fur.tuft.droop"),
    ('kind = "tricubic"', 'kind = "tricubic"\ntiling = 1e300', "shells[0].tiling"),
    ('{ type = "torus", major = 1.0, minor = 0.35, cells = [12, 6] }', '{ type = "icosphere", radius = 1e300 }',
     "vertices reach 1e+300"),
    ('{ type = "torus", major = 1.0, minor = 0.35, cells = [12, 6] }', '{ type = "icosphere", radius = 1e-300 }',
     "spans 2e-300"),
    ('{ type = "torus", major = 1.0, minor = 0.35, cells = [12, 6] }', '{ type = "heightfield", size = 1e300 }',
     "points reach 5e+299"),
])
def test_huge_values_are_scene_file_errors_not_overflows(folder, old, new, words):
    message = _broken(folder, old, new.replace('kind = "tricubic"\n', 'kind = "tricubic"\n'))
    assert words in message and "line" in message


def _every_key():
    """(table, key) for every key of the format: top-level tables, surfaces, wind and tuft."""
    from vtex.scenefile import SURFACES, TABLES, TUFT, WIND
    yield from ((t, k) for t, schema in TABLES.items() for k in schema)
    yield from ((f"surface.{s}", k) for s, schema in SURFACES.items() for k in schema)
    yield from (("wind", k) for k in WIND)
    yield from (("tuft", k) for k in TUFT)


SWEEP = {
    "render": "[render]\nKV\n", "camera": "[camera]\nKV\n", "animation": "[animation]\nKV\n",
    "lights": "[[lights]]\nKV\n", "texels": "[texels.t]\nKV\n", "meshes": "[[meshes]]\nKV\n",
    "shells": "[[shells]]\nKV\n", "wind": SHELL + 'texels = ["t"]\nwind = { KV }\n',
    "tuft": "[texels.t]\ntuft = { KV }\n",
}


@pytest.mark.parametrize("table, key", list(_every_key()))
@pytest.mark.parametrize("value", ["{ a = 1 }", "[{ a = 1 }]", "1979-05-27"])
def test_every_key_refuses_a_wrong_toml_type_with_its_line(folder, table, key, value):
    if table.startswith("surface."):
        text = SHELL.replace('{ type = "plane" }', f'{{ type = "{table[8:]}", {key} = {value} }}') + 'texels = ["t"]\n'
    else:
        text = SWEEP[table].replace("KV", f"{key} = {value}")
    (folder / "bad.toml").write_text(text)
    with pytest.raises(SceneFileError, match=r"bad\.toml, line \d+: "):
        load_scene(folder / "bad.toml")


PELTED = GOOD.replace('tuft = { count = 20, seed = 1, radius = 0.02, resolution = 16 }',
                      'pelt = { count = 60, seed = 7, lean = 0.5, clumps = 4, radius = 0.02, resolution = 16, '
                      'copies = 2 }').replace('kind = "tricubic"', 'kind = "tricubic"\noffsets = true\nvariants = 3')


def test_a_pelt_recipe_builds_its_copies_and_the_shell_varies_per_cell(folder):
    """A pelt = {...} texel with copies = 2 is the pelts of seeds 7 and 8 voxelized (oracle: the
    same calls made here); the shell's offsets and variants reach Shell.from_surface: at most
    (1 ball + 2 pelts) x 3 looks, the same as built by hand."""
    (folder / "pelt.toml").write_text(PELTED)
    scene, _ = load_scene(folder / "pelt.toml")
    (shell,) = scene.shells
    pelts = [vtex.author.strands(vtex.author.pelt(count=60, seed=s, lean=0.5, clumps=4), radius=0.02, resolution=16)
             for s in (7, 8)]
    ball = vtex.Texel.load(folder / "ball.vtex")
    by_hand = vtex.Shell.from_surface(vtex.surfaces.torus(1.0, 0.35, cells=(12, 6)), 0.1, [ball] + pelts,
                                      kind="tricubic", offsets=True, variants=3)
    assert len(shell.texels) <= 9
    assert np.array_equal(shell.texel_ids, by_hand.texel_ids)
    assert all(a == b for a, b in zip(shell.texels, by_hand.texels))


@pytest.mark.parametrize("old, new, words", [
    ("copies = 2", "copies = 0", "texels.fur.pelt.copies: must be an integer in [1, 16]"),
    ("lean = 0.5", "lean = 2.0", "texels.fur.pelt.lean: must be a number in [0, 1.5708]"),
    ("lean = 0.5", "lean = \"steep\"", "texels.fur.pelt.lean: must be a number in [0, 1.5708]"),
    ("clumps = 4", "clumps = 61", "texels.fur.pelt.clumps: must be at most count (60), got 61"),
    ("clumps = 4", "clumsp = 4", "texels.fur.pelt.clumsp: unknown key"),
    ("lean = 0.5", "clumping = 1.5", "texels.fur.pelt.clumping: must be a number in [0, 1]"),
    ("offsets = true", "offsets = 1", "shells[0].offsets: must be true or false, got 1"),
    ("variants = 3", "variants = 0", "shells[0].variants: must be an integer in [1, 64]"),
    ("variants = 3", "variants = 3.0", "shells[0].variants: must be an integer in [1, 64]"),
    ("resolution = 16,", "resolution = 16, tuft = 3,", "texels.fur.pelt.tuft: unknown key"),
])
def test_bad_pelt_and_variation_keys_name_the_file_key_and_line(folder, old, new, words):
    (folder / "bad.toml").write_text(PELTED.replace(old, new))
    with pytest.raises(SceneFileError) as error:
        load_scene(folder / "bad.toml")
    message = str(error.value)
    key = words.split(":")[0].rsplit(".", 1)[-1].split("]")[-1].lstrip(".")
    assert words in message and "bad.toml" in message
    assert f"line {_line(PELTED.replace(old, new), key)}" in message


def _line(text, key):
    return next(k + 1 for k, line in enumerate(text.splitlines()) if f"{key} =" in line)


def test_offsets_over_a_mesh_are_refused_with_the_key(folder):
    text = PELTED.replace('surface = { type = "torus", major = 1.0, minor = 0.35, cells = [12, 6] }',
                          'surface = { type = "icosphere", radius = 1.0, subdivisions = 1 }')
    text = text.replace('kind = "tricubic"', 'kind = "prism"')
    (folder / "bad.toml").write_text(text)
    with pytest.raises(SceneFileError, match=r"bad.toml, line \d+: shells\[0\].offsets: applies to shells over grids"):
        load_scene(folder / "bad.toml")

"""RenderSettings: the render options checked in one place. Each bad option is refused with
the same message by vtex.render, a scene file's [render] table and the command line, before
anything is built or rendered; good ones reach the core unchanged."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import vtex
from vtex import _core, cli
from vtex.scenefile import RENDER_OPTIONS, SceneFileError, load_scene

VOLUME_SHADOWS = "volume_shadows must be False, True (meaning 'cache'), 'cache' or 'exact'"
# (option, bad value as Python and TOML write it, the words of its rule)
BAD = [
    ("shading", "phong", '"phong"', "shading must be one of"),
    ("samples", 3, "3", "samples must be even"),
    ("samples", 2 * _core.MAX_ELLIPSE_SAMPLES, str(2 * _core.MAX_ELLIPSE_SAMPLES),
     f"samples must be in [2, {_core.MAX_ELLIPSE_SAMPLES}]"),
    ("mean", "median", '"median"', "mean must be one of"),
    ("volume_shadows", 1, "1", f"{VOLUME_SHADOWS}, got int 1"),
    ("volume_shadows", "soft", '"soft"', f"{VOLUME_SHADOWS}, got str 'soft'"),
    ("shadow_lod", 17, "17", "shadow_lod must be in [0, 16]"),
    ("lod", -1.0, "-1.0", "lod must be >= 0"),
    ("lod", "far", '"far"', "lod must be a real number"),
    ("spp", 3, "3", "spp must be a square"),
    ("spp", 2048, "2048", "spp must be in [1, 1024]"),
    ("spp", 4.0, "4.0", "spp must be an integer"),
    ("spp", "four", '"four"', "spp must be an integer"),
    ("seed", -1, "-1", "seed must be in [0, 4294967295]"),
    ("interpolation", "cubic", '"cubic"', "interpolation must be one of"),
    ("refine", -0.5, "-0.5", "refine must be >= 0"),
    ("mode", "bent", None, "mode must be one of"),
]
CLI = {"spp": int, "lod": float, "refine": float, "volume_shadows": cli._volume_shadows}  # the options vtex
# render and vtex demo take as flags (--volume-shadows for volume_shadows)


def flag(name):
    return name.replace("_", "-")


def typed(name, value):
    """What the command line reads of ``--name str(value)``: the flag's type, else the text."""
    try:
        return CLI[name](str(value))
    except ValueError:
        return str(value)

SCENE = """
[camera]
eye = [0, -3, 1]
target = [0, 0, 0]
[[lights]]
type = "directional"
direction = [0, -1, 1]
[[meshes]]
type = "plane"
size = 2
"""


def message(name, value) -> str:
    with pytest.raises((TypeError, ValueError)) as exc:
        vtex.RenderSettings(**{name: value})
    return str(exc.value)


@pytest.mark.parametrize("name, value, toml, words", BAD, ids=[f"{b[0]}={b[1]!r}" for b in BAD])
def test_a_bad_option_gets_one_message_everywhere(tmp_path, capsys, name, value, toml, words):
    said = message(name, value)
    assert words in said and name in said
    # vtex.render, before any packing (the scene is never looked at)
    with pytest.raises((TypeError, ValueError)) as exc:
        vtex.render(object(), 8, 8, **{name: value})
    assert str(exc.value) == said
    # a scene file's [render] table: the same words, after the file, line and key
    if toml is not None:
        (tmp_path / "s.toml").write_text(f"[render]\n{name} = {toml}\n" + SCENE)
        with pytest.raises(SceneFileError) as exc:
            load_scene(tmp_path / "s.toml")
        assert str(exc.value) == f"{tmp_path / 's.toml'}, line 2: render.{name}: {said}"
    # the command line: a usage error naming the flag, with the same words, nothing written
    if name in CLI and type(typed(name, value)) is type(value) and typed(name, value) == value:
        out = tmp_path / "out"
        with pytest.raises(SystemExit) as exc:
            cli.main(["render", str(tmp_path / "s.toml"), "-o", str(out / "x.png"), f"--{flag(name)}", str(value)])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert f"argument --{flag(name)}: {said}" in err
        assert not out.exists()


@pytest.mark.parametrize("text, words", [("1e400", "spp must be an integer, got str '1e400'"),
                                         ("nan", "spp must be an integer, got str 'nan'"),
                                         ("4.0", "spp must be an integer, got str '4.0'")])
def test_the_command_line_quotes_what_was_typed(tmp_path, capsys, text, words):
    with pytest.raises(SystemExit):
        cli.main(["demo", "-o", str(tmp_path), "--size", "8x8", "--spp", text])
    assert words in capsys.readouterr().err


def test_every_option_but_the_mode_can_be_set_in_a_scene_file():
    assert set(RENDER_OPTIONS) == set(vtex.RenderSettings.names()) - {"mode"}


def test_unknown_options_are_refused_by_name():
    with pytest.raises(TypeError, match="'sppp'.*the options are mode, shading"):
        vtex.RenderSettings().replace(sppp=4)
    with pytest.raises(TypeError, match="sppp"):
        vtex.render(object(), 8, 8, sppp=4)
    with pytest.raises(TypeError, match="settings must be a vtex.RenderSettings, got dict"):
        vtex.render(object(), 8, 8, {"spp": 4})


def test_settings_are_normalised_and_frozen():
    s = vtex.RenderSettings(samples=np.int64(8), lod=1, volume_shadows=np.bool_(True), seed=np.uint32(7))
    assert (type(s.samples), type(s.lod), type(s.seed)) == (int, float, int)
    # volume shadows: True means the cache
    assert [vtex.RenderSettings(volume_shadows=v).volume_shadows for v in (False, np.bool_(False), True, "cache",
                                                                            "exact")] == \
        [False, False, "cache", "cache", "exact"] and s.volume_shadows == "cache"
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.spp = 4
    assert s.replace() is s and s.replace(spp=4) == dataclasses.replace(s, spp=4)
    assert vtex.RenderSettings.of(s, lod=2.0).lod == 2.0 and s.lod == 1.0


def test_a_settings_object_and_keywords_render_the_same(sphere32):
    """render(scene, w, h, settings) == render(scene, w, h, **settings), and keywords
    change the settings given (independent route: the keywords alone)."""
    scene = vtex.Scene(camera=vtex.Camera(eye=(0.5, -2, 0.5), target=(0.5, 0.5, 0.5)),
                       shells=[vtex.Shell.from_cells(vtex.deform.Affine(), sphere32)], lights=[vtex.DirectionalLight()])
    s = vtex.RenderSettings(shading="sggx", spp=4, lod=1.0, refine=0.05, seed=3)
    a = vtex.render(scene, 24, 16, s, threads=2)
    b = vtex.render(scene, 24, 16, threads=2, **s)
    c = vtex.render(scene, 24, 16, s.replace(spp=1), threads=2, spp=4)
    np.testing.assert_array_equal(a.rgba, b.rgba)
    np.testing.assert_array_equal(a.rgba, c.rgba)
    assert a.metadata["shading"] == "sggx"


@pytest.mark.parametrize("volume_shadows, shadow_lod, core_lod, core_mode",
                         [(False, 3, -1, "Exact"), (True, 0, 0, "Cache"), ("exact", 5, 5, "Exact"),
                          ("cache", 2, 2, "Cache")])
def test_the_core_gets_the_settings_as_its_enums(volume_shadows, shadow_lod, core_lod, core_mode):
    from vtex._pack import _core_settings

    c = _core_settings(vtex.RenderSettings(mode="straight", shading="ellipsoid", interpolation="nearest",
                                           samples=8, volume_shadows=volume_shadows, shadow_lod=shadow_lod,
                                           lod=0.5, spp=9, seed=11, refine=0.2))
    assert (c.mode, c.shade, c.interpolation) == (_core.RayMode.Straight, _core.ShadeMode.Ellipsoid,
                                                  _core.Interpolation.Nearest)
    assert (c.shade_samples, c.shadow_lod, c.lod, c.spp, c.seed, c.refine) == (8, core_lod, 0.5, 9, 11, 0.2)
    assert c.shadow_mode == getattr(_core.ShadowMode, core_mode)


def test_volume_shadows_take_the_cache_or_the_exact_rays_everywhere(tmp_path, capsys):
    """True means the cache; the modes go through a scene file's [render] and the command line
    (--volume-shadows off, cache or exact, as RenderSettings takes them)."""
    for toml, kept in [('"exact"', "exact"), ('"cache"', "cache"), ("true", "cache"), ("false", False)]:
        (tmp_path / "s.toml").write_text(f"[render]\nvolume_shadows = {toml}\n" + SCENE)
        assert load_scene(tmp_path / "s.toml")[1]["render"]["volume_shadows"] == kept
    parse = cli._setting("volume_shadows", cli._volume_shadows)
    assert [parse(t) for t in ("off", "cache", "exact", "on", "False")] == [False, "cache", "exact", "cache", False]
    out = tmp_path / "x.png"
    assert cli.main(["render", str(tmp_path / "s.toml"), "-o", str(out), "--size", "8x8", "--spp", "1",
                     "--volume-shadows", "exact"]) == 0 and out.exists()

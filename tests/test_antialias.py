"""Antialiasing by default where people render, and the crawl measure it is judged by.

The measure is checked against an independent pinhole model (tests/helpers.pixel_rays) and
closed forms on synthetic pictures; the default against spp = 1, lod = 0 and a many-sample
reference (the crawl floor) on a small fur scene and on a silhouette scene."""

from __future__ import annotations

import numpy as np
import pytest

import vtex
import vtex.demo
from helpers import pixel_rays
from vtex import antialias, cli
from vtex.antialias import DEFAULT, crawl, crawl_between, turned
from vtex.scenefile import load_scene


# -- the turn and the measure ---------------------------------------------------------------
@pytest.mark.parametrize("axis, shift", [("yaw", (0.5, 0.0)), ("pitch", (0.0, -0.5))])
@pytest.mark.parametrize("size", [(64, 48), (33, 80)])
def test_a_turn_moves_the_central_rays_by_half_a_pixel(axis, shift, size):
    """The turned camera's ray through the central pixel is the first camera's ray through the
    point half a pixel over (right for yaw, up for pitch), by the pinhole written out in helpers."""
    cam = vtex.Camera(eye=(0.3, -2.0, 1.2), target=(0.5, 0.5, 0.4), fov=38)
    w, h = size
    _, D1 = pixel_rays(turned(cam, w, h, axis), w, h)
    x, y = w // 2, h // 2
    fwd, right, up, th = cam.frame()
    px, py = x + 0.5 + shift[0], y + 0.5 + shift[1]  # the first camera's picture coordinates
    d = fwd + (2 * px / w - 1) * th * w / h * right + (1 - 2 * py / h) * th * up
    d /= np.linalg.norm(d)
    pixel_angle = 2 * th / h
    assert np.arccos(min(1.0, d @ D1[y, x])) < 1e-3 * pixel_angle
    # and the turn is a rotation: the turned frame is orthonormal, the eye unmoved
    t = turned(cam, w, h, axis)
    F = np.array(t.frame()[:3])
    np.testing.assert_allclose(F @ F.T, np.eye(3), atol=1e-12)
    assert t.eye == cam.eye and t.fov == cam.fov


def test_crawl_of_a_picture_that_moves_as_the_turn_says_is_zero():
    """A smooth picture (linear in x and y) shifted half a pixel is its neighbours' mean: the
    turned render of an unaliased scene; anything else is crawl."""
    h, w = 40, 60
    y, x = np.mgrid[0:h, 0:w].astype(float)
    first = np.stack([x / w, y / h, 0.5 + 0 * x], -1) * 0.8
    yawed = np.stack([(x + 0.5) / w, y / h, 0.5 + 0 * x], -1) * 0.8
    pitched = np.stack([x / w, (y - 0.5) / h, 0.5 + 0 * x], -1) * 0.8
    assert crawl_between(first, yawed, "yaw") == pytest.approx(0, abs=1e-12)
    assert crawl_between(first, pitched, "pitch") == pytest.approx(0, abs=1e-12)
    # the wrong way round: one pixel of the ramp's gradient, in one of three channels
    assert crawl_between(first, pitched, "yaw") == pytest.approx((0.8 / w * 0.5 + 0.8 / h * 0.5) / 3)


def test_an_aliased_picture_crawls_by_its_contrast():
    """Noise of contrast c that is re-drawn when the camera turns (what one ray per pixel does
    to sub-pixel detail) crawls by about E|X - (Y + Z)/2| for independent draws: c * 0.5
    for a two-valued noise (0 or c with even odds: the difference is c/2 or c with odds 1/2 and 1/4)."""
    rng = np.random.default_rng(3)
    c = 0.6
    a, b = (c * rng.integers(0, 2, (200, 200, 3)).astype(float) for _ in range(2))
    assert crawl_between(a, b, "yaw") == pytest.approx(c * 0.5, rel=0.03)


@pytest.mark.parametrize("call, words", [
    (lambda: turned("camera", 10, 10), "camera must be a vtex.Camera"),
    (lambda: turned(vtex.Camera(), 10, 10, "roll"), "axis must be 'yaw'"),
    (lambda: turned(vtex.Camera(), 0, 10), "width"),
    (lambda: crawl_between(np.zeros((8, 8, 3)), np.zeros((8, 9, 3))), "same size"),
    (lambda: crawl_between(np.zeros((8, 8)), np.zeros((8, 8))), "first must be an Image"),
    (lambda: crawl_between(np.zeros((8, 8, 3)), np.zeros((8, 8, 3)), border=4), "border"),
    (lambda: antialias.with_default(4), "options must be a dict"),
])
def test_bad_input_is_refused_by_name(call, words):
    with pytest.raises((TypeError, ValueError), match=words):
        call()


# -- where the default applies --------------------------------------------------------------
SCENE = """\
[camera]
eye = [0, -3, 1]
[[meshes]]
type = "plane"
"""


def test_a_scene_file_without_spp_or_lod_gets_the_default(tmp_path):
    (tmp_path / "s.toml").write_text("[render]\nshading = \"sggx\"\n" + SCENE)
    _, options = load_scene(tmp_path / "s.toml")
    assert options["render"] == {"shading": "sggx", **DEFAULT}
    (tmp_path / "bare.toml").write_text(SCENE)
    assert load_scene(tmp_path / "bare.toml")[1]["render"] == DEFAULT


@pytest.mark.parametrize("given, expected", [("spp = 9\nlod = 0.25", {"spp": 9, "lod": 0.25, "refine": 0.0}),
                                             ("spp = 1\nlod = 0", {"spp": 1, "lod": 0.0, "refine": 0.0}),
                                             ("spp = 16", {"spp": 16, "lod": DEFAULT["lod"], "refine": 0.0}),
                                             ("spp = 16\nrefine = 0.2", {"spp": 16, "lod": DEFAULT["lod"],
                                                                          "refine": 0.2}),
                                             ("lod = 0", {**DEFAULT, "lod": 0.0}),
                                             ("refine = 0", {**DEFAULT, "refine": 0.0})])
def test_a_scene_file_that_sets_spp_or_lod_keeps_them(tmp_path, given, expected):
    (tmp_path / "s.toml").write_text(f"[render]\n{given}\n" + SCENE)
    _, options = load_scene(tmp_path / "s.toml")
    assert options["render"] == expected


@pytest.fixture
def captured(monkeypatch):
    """The command line's vtex.render replaced by a recorder of its settings (and a tiny picture)."""
    calls = []

    def fake(scene, w, h, settings=None, *, threads=None, progress=False, **kw):
        calls.append(dict(vtex.RenderSettings.of(settings, **kw)))
        return vtex.Image(np.zeros((h, w, 4), np.float32), {"evals": np.zeros((h, w)), "crossings": np.zeros((h, w)),
                                                             "alpha": np.zeros((h, w))}, {"seconds": "0"})
    monkeypatch.setattr(cli, "render", fake)
    return calls


@pytest.mark.parametrize("extra, expected, text", [
    ([], DEFAULT, f"{DEFAULT['spp']} spp where a neighbour differs by > {DEFAULT['refine']:g}, lod {DEFAULT['lod']:g}"),
    (["--spp", "1", "--lod", "0"], {"spp": 1, "lod": 0.0, "refine": 0.0}, "1 spp, lod 0"),
    (["--spp", "16"], {"spp": 16, "lod": DEFAULT["lod"], "refine": 0.0}, "16 spp, lod 1"),
    (["--spp", "16", "--refine", "0.3"], {"spp": 16, "lod": DEFAULT["lod"], "refine": 0.3},
     "16 spp where a neighbour differs by > 0.3, lod 1")])
def test_vtex_render_antialiases_unless_told(tmp_path, captured, capsys, extra, expected, text):
    (tmp_path / "s.toml").write_text(SCENE)
    assert cli.main(["render", str(tmp_path / "s.toml"), "-o", str(tmp_path / "x.png"), "--size", "8x8", *extra]) == 0
    (kw,) = captured
    assert {k: kw[k] for k in ("spp", "lod", "refine")} == expected
    assert text in capsys.readouterr().out


def test_the_command_line_overrides_what_the_scene_file_sets(tmp_path, captured, capsys):
    (tmp_path / "s.toml").write_text("[render]\nspp = 9\nlod = 0.5\n" + SCENE)
    assert cli.main(["render", str(tmp_path / "s.toml"), "-o", str(tmp_path / "x.png"), "--size", "8x8"]) == 0
    assert cli.main(["render", str(tmp_path / "s.toml"), "-o", str(tmp_path / "x.png"), "--size", "8x8",
                     "--lod", "0"]) == 0
    assert [(kw["spp"], kw["lod"]) for kw in captured] == [(9, 0.5), (9, 0.0)]


def test_vtex_demo_antialiases_unless_told(tmp_path, captured, capsys):
    assert vtex.demo.RENDER == vtex.RenderSettings(shading="ellipsoid", volume_shadows=True, **DEFAULT)
    assert cli.main(["demo", "-o", str(tmp_path), "--size", "8x8", "--resolution", "16"]) == 0
    assert cli.main(["demo", "-o", str(tmp_path), "--size", "8x8", "--resolution", "16", "--spp", "1",
                     "--lod", "0"]) == 0
    assert [(kw["spp"], kw["lod"]) for kw in captured] == [(DEFAULT["spp"], DEFAULT["lod"]), (1, 0.0)]


@pytest.mark.parametrize("argv", [["--spp", "3"], ["--spp", "0"], ["--spp", "four"], ["--lod", "-1"],
                                  ["--lod", "nan"], ["--lod", "inf"], ["--refine", "-0.1"], ["--refine", "nan"]])
def test_bad_spp_or_lod_is_a_usage_error(tmp_path, capsys, argv):
    with pytest.raises(SystemExit) as exc:
        cli.main(["demo", "-o", str(tmp_path), "--size", "8x8", "--resolution", "16", *argv])
    assert exc.value.code == 2
    assert argv[0] in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


# -- what the default does to crawl ---------------------------------------------------------
def _fur_scene():
    """Fibres thinner than a pixel: 120 strands a texel over a 3 x 3 plane of 6 x 6 cells."""
    fur = vtex.author.strands(vtex.author.tuft(count=120, seed=1, spread=0.45), radius=0.012, resolution=32)
    shell = vtex.Shell.from_surface(vtex.surfaces.plane(size=3, cells=6), 0.3, fur, kappa=80)
    return vtex.Scene(camera=vtex.Camera(eye=(0, -3.5, 2.2), target=(0, 0, 0), fov=40), shells=[shell],
                      lights=[vtex.DirectionalLight()])


def _silhouette_scene():
    """An opaque twisted ball against a light background: nothing but silhouettes crawl."""
    tex = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.4), 32)
    shell = vtex.Shell.from_cells([vtex.deform.Twist(rate=1.0)], tex, kappa=4000)
    return vtex.Scene(camera=vtex.Camera(eye=(0.5, -2.2, 0.9), target=(0.5, 0.5, 0.5), fov=40), shells=[shell],
                      lights=[vtex.DirectionalLight()], background=(0.9, 0.9, 0.9))


def _figures(scene, w, h, **options):
    """(crawl yaw, crawl pitch, the unturned picture) of a scene rendered with `options`."""
    first = vtex.render(scene, w, h, **options)
    return (*(crawl(scene, w, h, axis, first=first, **options) for axis in ("yaw", "pitch")), first.rgba[..., :3])


@pytest.mark.slow
def test_the_default_removes_the_crawl_of_fur():
    """Sub-pixel strands at 1 spp without cones crawl at over 2.5 times the floor (the crawl of a
    16 spp reference: the resampling's blur, the perspective and the reference's own noise);
    the default brings both axes within 1.5 times the floor, a third of 1 spp's crawl or less,
    and its picture is nearer the reference than 1 spp's (a blur alone would crawl little but
    stray from the reference)."""
    scene, w, h = _fur_scene(), 96, 64
    *floor, ref = _figures(scene, w, h, shading="ellipsoid", spp=16)
    *raw, raw_pic = _figures(scene, w, h, shading="ellipsoid", spp=1, lod=0.0)
    *aa, aa_pic = _figures(scene, w, h, shading="ellipsoid", **DEFAULT)
    for f, r, a in zip(floor, raw, aa):
        assert r > 2.5 * f  # there is crawl to remove
        assert a < 1.5 * f and a < r / 3, (f, r, a)
    err = lambda pic: float(np.abs(np.clip(pic, 0, 1) - np.clip(ref, 0, 1)).mean())
    assert err(aa_pic) < err(raw_pic)


@pytest.mark.slow
def test_the_default_removes_the_crawl_of_silhouettes():
    """Ray cones filter what is inside the texels, not the edge between a texel and what is
    behind it: on a silhouette scene lod alone crawls as 1 spp does (within 10 %). The default's
    adaptive samples (4 where a pixel differs from a neighbour by more than 0.1) crawl as 4
    samples in every pixel do (within 10 %; measured: 22 % and 14 % below 1 spp's crawl, yaw and
    pitch, with the 64 spp floor 46 % below: at 4 samples the edge's coverage is quantised to
    quarters), at a fraction of their evaluations (the silhouette's pixels, not the picture's)."""
    scene, w, h = _silhouette_scene(), 64, 64
    *floor, _ = _figures(scene, w, h, spp=64)
    *raw, _ = _figures(scene, w, h, spp=1, lod=0.0)
    *cones, _ = _figures(scene, w, h, spp=1, lod=DEFAULT["lod"])
    *aa, _ = _figures(scene, w, h, **DEFAULT)
    *four, _ = _figures(scene, w, h, **{**DEFAULT, "refine": 0.0})
    for f, r, c, a, s in zip(floor, raw, cones, aa, four):
        assert r > 1.5 * f  # jagged: there is crawl to remove
        assert c > 0.9 * r, (f, r, c)
        assert a < 1.1 * s and a < 0.9 * r, (f, r, a, s)
    work = lambda **o: float(vtex.render(scene, w, h, **o).aovs["evals"].sum())
    assert work(**DEFAULT) < 0.6 * work(**{**DEFAULT, "refine": 0.0})

"""Compositing-ready images (issue 16, interop): the transparent film's premultiplied EXR over a
background is the opaque render; the layers compositors and denoisers read (Z, N, P, albedo,
cell_id as UINT32); the camera's matrices in the header, checked by projecting scene points
back to their pixels; PNG with alpha and an sRGB chunk; Image.load of both; the CLI's EXR
sequences; and Debian's exrheader as an independent reader.

The EXRs are read here with OpenEXR directly and the PNGs with Pillow, not with Image.load,
except where Image.load itself is tested.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import vtex
from helpers import make_scene, pixel_rays
from vtex import deform
from vtex.cli import main

W, H = 40, 30
BALL_CENTER = np.array([0.5, 0.5, 0.5])  # sphere32's sphere in the unit cell: radius 0.35


def read_exr(path) -> tuple[dict, dict]:
    import OpenEXR

    with OpenEXR.File(str(path), separate_channels=True) as f:
        return ({name: ch.pixels.copy() for name, ch in f.channels().items()}, dict(f.header()))


@pytest.fixture(scope="module")
def scene(request):
    """A ball in an affine cell over a checkered floor (some pixels see nothing: the sky)."""
    sphere32 = request.getfixturevalue("sphere32")
    return make_scene(deform.Affine(), sphere32, camera=vtex.Camera(eye=(0.5, -2.0, 0.9), target=(0.5, 0.5, 0.5),
                                                                     fov=40.0), floor_z=0.1)


# == 1. premultiplied colour over a transparent background =========================================
@pytest.mark.parametrize("spp, refine", [(1, 0.0), (4, 0.05)])
def test_transparent_exr_over_the_background_is_the_opaque_render(scene, tmp_path, spp, refine):
    """C + (1 - A) bg, the standard over, of the transparent film's EXR is the opaque film's
    picture to float precision (adaptive refinement too: it decides over the background)."""
    opaque = vtex.render(scene, W, H, spp=spp, refine=refine, film="opaque")
    transparent = vtex.render(scene, W, H, spp=spp, refine=refine, film="transparent")
    auto = vtex.render(scene, W, H, spp=spp, refine=refine)  # the default: the PNG's background, the EXR's none
    np.testing.assert_array_equal(auto.rgba, opaque.rgba)
    ch, header = read_exr(transparent.save(tmp_path / "t.exr"))
    ch_auto, header_auto = read_exr(auto.save(tmp_path / "a.exr"))
    assert header_auto["vtex_film"] == "transparent"
    for c in "RGBA":
        np.testing.assert_array_equal(ch_auto[c], ch[c], err_msg=c)
    assert header["vtex_film"] == "transparent"
    C, A = np.stack([ch["R"], ch["G"], ch["B"]], axis=2), ch["A"][..., None]
    sky = A[..., 0] == 0
    assert sky.any() and (A == 1).any() and ((A > 0) & (A < 1)).any()  # nothing, opaque and partial pixels
    assert np.all(C[sky] == 0)  # the background is not in the colour
    bg = np.array(scene.background, np.float32)
    np.testing.assert_allclose(C + (1 - A) * bg, opaque.rgba[..., :3], rtol=0, atol=3e-7)
    np.testing.assert_array_equal(A[..., 0], opaque.rgba[..., 3])
    # vtex's own Image.over does the same
    np.testing.assert_allclose(transparent.over(scene.background).rgba, opaque.rgba, rtol=0, atol=3e-7)


def test_over_another_background_is_the_render_with_that_background(scene, tmp_path):
    bg = (0.9, 0.3, 0.1)
    with_bg = vtex.Scene(scene.camera, scene.shells, scene.meshes, scene.lights, scene.ambient, bg)
    ch, _ = read_exr(vtex.render(scene, W, H, film="transparent").save(tmp_path / "t.exr"))
    C, A = np.stack([ch["R"], ch["G"], ch["B"]], axis=2), ch["A"][..., None]
    np.testing.assert_allclose(C + (1 - A) * np.float32(bg), vtex.render(with_bg, W, H).rgba[..., :3],
                               rtol=0, atol=3e-7)


def test_the_film_changes_only_the_colour(scene):
    opaque, transparent = vtex.render(scene, W, H, film="opaque"), vtex.render(scene, W, H, film="transparent")
    auto = vtex.render(scene, W, H)
    assert (opaque.film, transparent.film, auto.film) == ("opaque", "transparent", "auto")
    for name in opaque.aovs:
        np.testing.assert_array_equal(opaque.aovs[name], transparent.aovs[name], err_msg=name)
        np.testing.assert_array_equal(opaque.aovs[name], auto.aovs[name], err_msg=name)
    np.testing.assert_array_equal(auto.content, transparent.rgba[..., :3])


def test_opaque_film_exr_is_an_opaque_plate_with_the_coverage_as_alpha(scene, tmp_path):
    img = vtex.render(scene, W, H, film="opaque")
    ch, header = read_exr(img.save(tmp_path / "o.exr"))
    assert header["vtex_film"] == "opaque"
    np.testing.assert_array_equal(ch["A"], 1.0)  # the background fills every pixel
    np.testing.assert_array_equal(ch["alpha"], img.rgba[..., 3])
    np.testing.assert_array_equal(np.stack([ch["R"], ch["G"], ch["B"]], axis=2), img.rgba[..., :3])


def test_film_is_checked_where_the_settings_are():
    with pytest.raises(ValueError, match=r"film must be one of \['auto', 'opaque', 'transparent'\], got 'clear'"):
        vtex.RenderSettings(film="clear")
    with pytest.raises(ValueError, match="film"):
        vtex.Image(np.zeros((1, 1, 4)), film="premultiplied")
    with pytest.raises(ValueError, match="film is opaque"):
        vtex.Image(np.zeros((1, 1, 4))).over((0, 0, 0))


# == 2. the standard layers ========================================================================
def test_exr_layers_have_the_standard_names_and_types(scene, tmp_path):
    import OpenEXR

    img = vtex.render(scene, W, H, film="transparent")
    with OpenEXR.File(str(img.save(tmp_path / "l.exr")), separate_channels=True) as f:
        kinds = {name: ch.type() for name, ch in f.channels().items()}
    assert set(kinds) == {"R", "G", "B", "A", "Z", "N.X", "N.Y", "N.Z", "P.X", "P.Y", "P.Z", "albedo.R",
                          "albedo.G", "albedo.B", "alpha", "evals", "crossings", "cell_id", "stuck"}
    assert kinds.pop("cell_id") == OpenEXR.UINT
    assert set(kinds.values()) == {OpenEXR.FLOAT}


def test_cell_id_is_uint32_with_no_cell_as_0xffffffff(scene, tmp_path):
    img = vtex.render(scene, W, H)
    ch, _ = read_exr(img.save(tmp_path / "c.exr"))
    ids = ch["cell_id"]
    assert ids.dtype == np.uint32
    none = img.aovs["cell_id"] == -1
    assert none.any() and (~none).any()
    assert vtex.image.NO_CELL == 0xFFFFFFFF and np.all(ids[none] == 0xFFFFFFFF)
    np.testing.assert_array_equal(ids[~none], img.aovs["cell_id"][~none].astype(np.uint32))


def test_position_is_eye_plus_depth_times_the_ray(scene):
    """P = eye + Z * direction, with the pinhole model written out in the helpers; 0 where Z is inf."""
    img = vtex.render(scene, W, H)
    O, D = pixel_rays(scene.camera, W, H)
    depth, P = img.aovs["depth"], img.aovs["position"]
    hit = np.isfinite(depth)
    assert hit.mean() > 0.3 and (~hit).any()
    np.testing.assert_allclose(P[hit], O + depth[hit, None] * D[hit], rtol=0, atol=2e-6)
    for name in ("position", "normal", "albedo"):
        assert np.all(img.aovs[name][~hit] == 0), name


def test_normal_and_albedo_where_the_ball_and_the_floor_are_hit(scene):
    img = vtex.render(scene, W, H)
    N, P, albedo, cell = img.aovs["normal"], img.aovs["position"], img.aovs["albedo"], img.aovs["cell_id"]
    hit = np.isfinite(img.aovs["depth"])
    np.testing.assert_allclose(np.linalg.norm(N[hit], axis=-1), 1, atol=1e-5)  # unit, scene space
    eye = np.array(scene.camera.eye)
    assert np.all(np.einsum("ij,ij->i", N[hit], eye - P[hit]) > 0)  # facing the camera
    ball = hit & (cell == 0) & (np.abs(P[..., 2] - 0.1) > 1e-3)
    outward = (P[ball] - BALL_CENTER) / np.linalg.norm(P[ball] - BALL_CENTER, axis=-1, keepdims=True)
    assert ball.sum() > 100 and np.quantile(np.einsum("ij,ij->i", N[ball], outward), 0.05) > 0.9
    np.testing.assert_allclose(albedo[ball], 0.8, atol=1e-3)  # the implicit sphere's grey
    floor = hit & (np.abs(P[..., 2] - 0.1) < 1e-4)
    assert floor.sum() > 50
    np.testing.assert_allclose(N[floor], np.broadcast_to([0, 0, 1], N[floor].shape), atol=1e-6)
    colours = np.array([(0.75, 0.75, 0.75), (0.45, 0.45, 0.5)])  # Mesh.plane's checker
    assert np.all(np.min(np.abs(albedo[floor][:, None, :] - colours[None]).max(axis=2), axis=1) < 1e-6)


# == 2. the camera's matrices ======================================================================
def test_world_to_ndc_projects_a_known_point_to_where_it_renders(sphere32, tmp_path):
    """A small ball up and to the right of the view's centre: worldToNDC (read from the file)
    puts its centre at the centre of the pixels it covers, and OpenEXR's NDC has y down."""
    cam = vtex.Camera(eye=(0.3, -3.0, 0.8), target=(0.0, 0.0, 0.2), up=(0, 0, 1), fov=35.0)
    fwd, right, up, _ = cam.frame()
    c = np.array(cam.target) + 0.35 * right + 0.25 * up
    s = 0.2  # the cell's side: the ball's radius is 0.35 s
    shell = vtex.Shell.from_cells(deform.Affine.box(c - s / 2, [s, s, s]), sphere32, kappa=2000.0)
    scene = vtex.Scene(camera=cam, shells=[shell], lights=[vtex.DirectionalLight()])
    w, h = 96, 64
    img = vtex.render(scene, w, h)
    ch, header = read_exr(img.save(tmp_path / "cam.exr"))
    M = np.asarray(header["worldToNDC"], np.float64)
    assert M.shape == (4, 4) and header["worldToNDC"].dtype == np.float32  # an M44f
    hom = np.append(c, 1.0) @ M
    u, v = hom[:2] / hom[3] * (w, h)  # pixel coordinates: pixel (x, y) spans [x, x + 1) x [y, y + 1)
    assert u > w / 2 and v < h / 2  # up and to the right
    A = ch["alpha"]  # the coverage (the A of the default film's EXR too)
    np.testing.assert_array_equal(ch["A"], A)
    ys, xs = np.nonzero(A > 0.5)
    assert len(xs) > 20 and A[int(v), int(u)] > 0.5
    weight = A[ys, xs]
    assert abs(np.average(xs + 0.5, weights=weight) - u) < 0.3
    assert abs(np.average(ys + 0.5, weights=weight) - v) < 0.3
    # every covered pixel's P projects onto its own pixel's centre (one sample per pixel)
    P = np.stack([ch["P.X"], ch["P.Y"], ch["P.Z"]], axis=2)[ys, xs].astype(np.float64)
    hom = np.column_stack([P, np.ones(len(P))]) @ M
    np.testing.assert_allclose(hom[:, :2] / hom[:, 3:] * (w, h), np.column_stack([xs + 0.5, ys + 0.5]), atol=2e-3)
    # worldToCamera: RenderMan's camera space, +z the view direction, |camera(P)| = Z
    V = np.asarray(header["worldToCamera"], np.float64)
    cam_p = (np.column_stack([P, np.ones(len(P))]) @ V)[:, :3]
    assert np.all(cam_p[:, 2] > 0)
    np.testing.assert_allclose(np.linalg.norm(cam_p, axis=1), ch["Z"][ys, xs], rtol=1e-5)
    cc = np.append(c, 1.0) @ V
    assert cc[0] > 0 and cc[1] > 0  # right and up in camera space
    np.testing.assert_allclose(cc[:3], [(c - cam.eye) @ right, (c - cam.eye) @ up, (c - cam.eye) @ fwd], atol=1e-6)


# == 3. PNG with alpha and an sRGB chunk ===========================================================
def png_chunks(data: bytes) -> list[bytes]:
    pos, tags = 8, []
    while pos < len(data):
        length = int.from_bytes(data[pos:pos + 4], "big")
        tags.append(data[pos + 4:pos + 8])
        pos += 12 + length
    return tags


def test_png_is_rgba_marked_srgb(scene, tmp_path):
    from PIL import Image

    img = vtex.render(scene, W, H)
    path = img.save(tmp_path / "o.png")
    tags = png_chunks(path.read_bytes())
    assert b"sRGB" in tags and tags.index(b"sRGB") < tags.index(b"IDAT")
    with Image.open(path) as im:
        assert im.mode == "RGBA" and im.info.get("srgb") == 0
        pixels = np.asarray(im)
    np.testing.assert_array_equal(pixels[..., :3], img.to_srgb8())  # the picture as before
    assert np.all(pixels[..., 3] == 255)  # the default film's PNG shows the background


def test_transparent_png_holds_straight_colour_and_coverage(scene, tmp_path):
    from PIL import Image

    img = vtex.render(scene, W, H, film="transparent")
    with Image.open(img.save(tmp_path / "t.png")) as im:
        pixels = np.asarray(im).astype(np.float64)
    A = img.rgba[..., 3]
    np.testing.assert_array_equal(pixels[..., 3], np.round(np.clip(A, 0, 1) * 255))
    seen = A > 0.05
    straight = np.clip(img.rgba[..., :3][seen] / A[seen, None], 0, 1)
    encoded = np.where(straight <= 0.0031308, 12.92 * straight, 1.055 * straight ** (1 / 2.4) - 0.055)
    np.testing.assert_allclose(pixels[..., :3][seen], np.round(encoded * 255), atol=1)
    assert np.all(pixels[A == 0][:, :3] == 0)


# == 4. Image.load ==================================================================================
@pytest.mark.parametrize("film", ["auto", "opaque", "transparent"])
def test_exr_load_round_trips_every_channel(scene, tmp_path, film):
    img = vtex.render(scene, W, H, film=film)
    back = vtex.Image.load(img.save(tmp_path / "r.exr"))
    if film == "auto":  # the file holds a transparent film's colour
        assert back.film == "transparent"
        np.testing.assert_array_equal(back.rgba[..., :3], img.content)
        np.testing.assert_array_equal(back.rgba[..., 3], img.rgba[..., 3])
    else:
        assert back.film == film
        np.testing.assert_array_equal(back.rgba, img.rgba)
    assert set(back.aovs) == set(img.aovs)
    for name, a in img.aovs.items():
        assert back.aovs[name].shape == a.shape
        np.testing.assert_array_equal(back.aovs[name], a, err_msg=name)
    assert back.metadata == {k: str(v) for k, v in img.metadata.items()}
    np.testing.assert_array_equal(back.world_to_ndc, img.world_to_ndc.astype(np.float32))
    np.testing.assert_array_equal(back.world_to_camera, img.world_to_camera.astype(np.float32))


def test_exr_load_keeps_other_aovs_by_name(tmp_path, rng):
    rgba = rng.uniform(0, 1, (3, 4, 4)).astype(np.float32)
    aovs = {"diffuse": rng.uniform(0, 1, (3, 4, 3)), "mask": rng.uniform(0, 1, (3, 4)),
            "cell_id": rng.integers(-1, 3, (3, 4))}
    img = vtex.Image(rgba, aovs, film="transparent")
    ch, _ = read_exr(img.save(tmp_path / "a.exr"))
    assert {"diffuse.R", "diffuse.G", "diffuse.B", "mask", "cell_id"} <= set(ch)
    back = vtex.Image.load(tmp_path / "a.exr")
    assert set(back.aovs) == set(aovs)
    for name, a in aovs.items():
        np.testing.assert_array_equal(back.aovs[name], np.asarray(a, np.float32))


@pytest.mark.parametrize("film", ["opaque", "transparent"])
def test_png_load_linearises_srgb(scene, tmp_path, film):
    img = vtex.render(scene, W, H, film=film)
    back = vtex.Image.load(img.save(tmp_path / "r.png"))
    assert back.film == film and back.aovs == {}
    if film == "opaque":  # a PNG does not keep the coverage under an opaque film
        np.testing.assert_array_equal(back.rgba[..., 3], 1.0)
        np.testing.assert_array_equal(back.to_srgb8(), img.to_srgb8())
        expected = np.clip(img.rgba[..., :3], 0, 1)
    else:
        A = img.rgba[..., 3:]
        np.testing.assert_allclose(back.rgba[..., 3:], A, atol=0.5 / 255 + 1e-7)
        np.testing.assert_array_equal(back.to_srgba8(), img.to_srgba8())  # the same PNG again
        with np.errstate(divide="ignore", invalid="ignore"):
            expected = np.where(A > 0, np.clip(img.rgba[..., :3] / A, 0, 1), 0) * A  # clipped straight colour
    np.testing.assert_allclose(back.rgba[..., :3], expected, atol=0.01)  # 8 bits of sRGB


def test_load_refuses_what_it_cannot_read(tmp_path, scene):
    img = vtex.render(scene, 8, 6)
    exr, png = img.save(tmp_path / "a.exr"), img.save(tmp_path / "a.png")
    cases = [(tmp_path / "missing.exr", "does not exist"), (tmp_path, "is a directory"),
             (tmp_path / "a.jpg", "unknown image type '.jpg'")]
    (tmp_path / "a.jpg").write_bytes(b"\xff\xd8\xff")
    (tmp_path / "text.exr").write_text("not an image")
    cases.append((tmp_path / "text.exr", "not an OpenEXR file"))
    shutil.copy(png, tmp_path / "png.exr")
    cases.append((tmp_path / "png.exr", "not an OpenEXR file"))
    (tmp_path / "text.png").write_text("not an image")
    cases.append((tmp_path / "text.png", "not a PNG file"))
    for src, dst in ((exr, "cut.exr"), (png, "cut.png")):
        data = Path(src).read_bytes()
        (tmp_path / dst).write_bytes(data[:len(data) // 2])
        cases.append((tmp_path / dst, "truncated or corrupt"))
    for path, says in cases:
        with pytest.raises(ValueError, match=says) as exc:
            vtex.Image.load(path)
        assert str(path) in str(exc.value), path


def test_cell_ids_must_be_whole_numbers():
    with pytest.raises(ValueError, match=r"AOV 'cell_id' must hold whole numbers from -1.*got 0.5 at x=1, y=0"):
        vtex.Image(np.zeros((1, 2, 4)), {"cell_id": [[0, 0.5]]})
    with pytest.raises(ValueError, match="cell_id"):
        vtex.Image(np.zeros((1, 1, 4)), {"cell_id": [[-2]]})


def test_aov_layer_names_may_not_collide():
    plane, vec = np.zeros((2, 2)), np.zeros((2, 2, 3))
    with pytest.raises(ValueError, match="'Z'"):
        vtex.Image(np.zeros((2, 2, 4)), {"depth": plane, "Z": plane})
    with pytest.raises(ValueError, match="'N.X'"):
        vtex.Image(np.zeros((2, 2, 4)), {"normal": vec, "N.X": plane})
    with pytest.raises(ValueError, match=r"must have shape \(2, 2\) or \(2, 2, 3\)"):
        vtex.Image(np.zeros((2, 2, 4)), {"normal": np.zeros((2, 2, 2))})


def test_opaque_exr_refuses_an_alpha_aov_that_is_not_the_coverage(tmp_path):
    img = vtex.Image(np.zeros((2, 2, 4)), {"alpha": np.ones((2, 2))})
    with pytest.raises(ValueError, match="AOV 'alpha' differs from rgba's A"):
        img.save(tmp_path / "x.exr")
    assert list(tmp_path.iterdir()) == []


# == 5. the CLI's EXR sequences =====================================================================
SCENE = """
[camera]
eye = [0, -2.5, 1.5]
target = [0, 0, 0]

[render]
size = [16, 12]
spp = 1
lod = 0

[[lights]]
type = "directional"
direction = [-0.3, 0.5, -1.0]

[texels.blade]
tuft = { count = 12, seed = 2, radius = 0.03, resolution = 16 }

[[shells]]
surface = { type = "plane", size = 2, cells = 2 }
height = 0.4
texels = ["blade"]

[[meshes]]
type = "plane"
center = [0, 0, -0.2]
"""


@pytest.fixture
def scene_file(tmp_path):
    path = tmp_path / "ball.toml"
    path.write_text(SCENE)
    return path


def test_cli_writes_an_exr_sequence_with_every_aov(scene_file, tmp_path, capsys):
    out = tmp_path / "shots"
    out.mkdir()
    assert main(["render", str(scene_file), "-o", str(out / "shot_####.exr"), "--frames", "1:3",
                 "--film", "transparent", "--threads", "1"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["shot_0001.exr", "shot_0002.exr"]
    ch, header = read_exr(out / "shot_0001.exr")
    assert {"R", "G", "B", "A", "Z", "N.X", "N.Y", "N.Z", "P.X", "P.Y", "P.Z", "albedo.R", "albedo.G",
            "albedo.B", "alpha", "evals", "crossings", "cell_id", "stuck"} == set(ch)
    assert header["vtex_film"] == "transparent" and "worldToNDC" in header and ch["R"].shape == (12, 16)
    assert "shot_0001.exr" in capsys.readouterr().out


def test_cli_pads_the_frame_to_the_run_of_hashes(scene_file, tmp_path):
    assert main(["render", str(scene_file), "-o", str(tmp_path / "v#_##.png"), "--frames", "9:11",
                 "--threads", "1"]) == 0
    assert sorted(p.name for p in tmp_path.glob("v*.png")) == ["v#_09.png", "v#_10.png"]


def test_cli_refuses_hashes_in_a_still(scene_file, tmp_path, capsys):
    assert main(["render", str(scene_file), "-o", str(tmp_path / "shot_####.exr")]) == 2
    assert "names a frame sequence" in capsys.readouterr().err and not list(tmp_path.glob("shot*"))


def test_cli_refuses_a_bad_film(scene_file, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["render", str(scene_file), "-o", str(tmp_path / "x.exr"), "--film", "clear"])
    assert exc.value.code == 2 and "film must be one of" in capsys.readouterr().err


def test_scene_file_sets_the_film(scene_file, tmp_path):
    scene_file.write_text(SCENE.replace("lod = 0", 'lod = 0\nfilm = "transparent"'))
    assert main(["render", str(scene_file), "-o", str(tmp_path / "x.exr"), "--threads", "1"]) == 0
    _, header = read_exr(tmp_path / "x.exr")
    assert header["vtex_film"] == "transparent"


# == 6. an independent reader: Debian's exrheader ===================================================
EXRHEADER = shutil.which("exrheader") or ("/usr/bin/exrheader" if os.path.exists("/usr/bin/exrheader") else None)


@pytest.mark.skipif(EXRHEADER is None, reason="exrheader (Debian's openexr package) is not installed")
def test_exrheader_reads_the_layers_and_the_uint32_cell_id(scene, tmp_path):
    path = vtex.render(scene, W, H, film="transparent").save(tmp_path / "frame.exr")
    text = subprocess.run([EXRHEADER, str(path)], check=True, capture_output=True, text=True, timeout=60).stdout
    channels = {}
    for line in text.splitlines():
        name, _, kind = line.strip().partition(", ")
        if kind.endswith("sampling 1 1"):
            channels[name] = kind.rsplit(",", 1)[0]
    assert set(channels) == {"R", "G", "B", "A", "Z", "N.X", "N.Y", "N.Z", "P.X", "P.Y", "P.Z", "albedo.R",
                             "albedo.G", "albedo.B", "alpha", "evals", "crossings", "cell_id", "stuck"}
    assert channels.pop("cell_id") == "32-bit unsigned integer"
    assert set(channels.values()) == {"32-bit floating-point"}
    assert "worldToCamera (type m44f)" in text and "worldToNDC (type m44f)" in text
    assert 'vtex_film (type string): "transparent"' in text

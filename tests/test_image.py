"""Images: EXR read back with OpenEXR directly, PNG decoded here with zlib/struct, the sRGB curve
in closed form, atomic writes and the checks made before writing."""

from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

import vtex
from vtex import deform

AOV_NAMES = ("depth", "alpha", "evals", "crossings", "cell_id", "stuck")
# The EXR's channel of each scalar AOV (depth under the standard name Z), and of the renders' vectors.
EXR_NAMES = {"depth": "Z", "alpha": "alpha", "evals": "evals", "crossings": "crossings", "cell_id": "cell_id",
             "stuck": "stuck"}
VECTOR_LAYERS = {"normal": ("N.X", "N.Y", "N.Z"), "position": ("P.X", "P.Y", "P.Z"),
                 "albedo": ("albedo.R", "albedo.G", "albedo.B")}


def srgb_encode(x: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1: 12.92 x below 0.0031308, else 1.055 x^(1/2.4) - 0.055, on x clipped to [0, 1]."""
    x = np.clip(np.asarray(x, dtype=np.float64), 0, 1)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def decode_png(data: bytes) -> np.ndarray:
    """A small independent PNG decoder: 8-bit greyscale/RGB/RGBA, non-interlaced, all five filters,
    every chunk CRC checked."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG signature"
    pos, chunks = 8, []
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos:pos + 4])
        tag, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + length]
        (crc,) = struct.unpack(">I", data[pos + 8 + length:pos + 12 + length])
        assert zlib.crc32(tag + body) & 0xFFFFFFFF == crc, f"bad CRC in {tag!r}"
        chunks.append((tag, body))
        pos += 12 + length
    assert chunks[0][0] == b"IHDR" and chunks[-1][0] == b"IEND"
    w, h, depth, colour, comp, filt, interlace = struct.unpack(">IIBBBBB", chunks[0][1])
    assert (depth, comp, filt, interlace) == (8, 0, 0, 0)
    c = {0: 1, 2: 3, 6: 4}[colour]
    raw = zlib.decompress(b"".join(body for tag, body in chunks if tag == b"IDAT"))
    assert len(raw) == h * (1 + w * c)
    out = np.zeros((h, w * c), dtype=np.int64)
    prev = np.zeros(w * c, dtype=np.int64)
    for y in range(h):
        f = raw[y * (1 + w * c)]
        line = np.frombuffer(raw, np.uint8, w * c, y * (1 + w * c) + 1).astype(np.int64)
        cur = np.zeros_like(line)
        for i in range(w * c):
            a = cur[i - c] if i >= c else 0
            b = prev[i]
            d = prev[i - c] if i >= c else 0
            if f == 0:
                pred = 0
            elif f == 1:
                pred = a
            elif f == 2:
                pred = b
            elif f == 3:
                pred = (a + b) // 2
            else:
                p = a + b - d
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - d)
                pred = a if pa <= pb and pa <= pc else (b if pb <= pc else d)
            cur[i] = (line[i] + pred) & 0xFF
        out[y], prev = cur, cur
    return out.reshape(h, w, c).astype(np.uint8)


@pytest.fixture
def random_image(rng) -> vtex.Image:
    h, w = 5, 7
    rgba = rng.uniform(-0.5, 2.0, (h, w, 4)).astype(np.float32)
    rgba[0, 0] = [0.0, 0.0031308, 1.0, 0.5]
    aovs = {"depth": np.where(rng.uniform(size=(h, w)) < 0.3, np.inf, rng.uniform(0, 10, (h, w))),
            "alpha": rgba[..., 3], "evals": rng.integers(0, 500, (h, w)), "crossings": rng.integers(0, 100, (h, w)),
            "cell_id": rng.integers(-1, 5, (h, w)), "stuck": rng.integers(0, 2, (h, w))}
    return vtex.Image(rgba, aovs, {"mode": "curved", "seconds": "0.001"})


@pytest.fixture(scope="module")
def rendered(request) -> vtex.Image:
    sphere32 = request.getfixturevalue("sphere32")
    scene = vtex.Scene(camera=vtex.Camera(eye=(0.5, -2.0, 0.9), target=(0.5, 0.5, 0.5)),
                       shells=[vtex.Shell.from_cells(deform.Twist(1.0), sphere32)],
                       lights=[vtex.DirectionalLight()], meshes=[vtex.Mesh.plane(center=(0, 0, -0.1))])
    return vtex.render(scene, 24, 16, film="opaque")  # the plate: the default film's EXR is tests/test_compositing.py's


# == 9. EXR =====================================================================================
def read_exr(path) -> tuple[dict, dict]:
    import OpenEXR

    with OpenEXR.File(str(path), separate_channels=True) as f:
        channels = {name: (ch.pixels.copy(), ch.type()) for name, ch in f.channels().items()}
        header = dict(f.header())
    return channels, header


@pytest.mark.parametrize("which", ["random", "rendered"])
def test_exr_round_trips_every_channel_exactly(which, random_image, rendered, tmp_path):
    """Every channel under its standard or vtex name: float but cell_id (32-bit unsigned, -1 as
    0xFFFFFFFF); an opaque film's A is 1 and its coverage the alpha layer."""
    import OpenEXR

    img = random_image if which == "random" else rendered
    path = img.save(tmp_path / "frame.exr")
    assert Path(path) == tmp_path / "frame.exr"
    channels, header = read_exr(path)
    vectors = [c for name in img.aovs if name in VECTOR_LAYERS for c in VECTOR_LAYERS[name]]
    assert set(channels) == {"R", "G", "B", "A", *EXR_NAMES.values(), *vectors}
    assert img.film == "opaque" and header["vtex_film"] == "opaque"
    for i, name in enumerate("RGB"):
        pixels, kind = channels[name]
        assert kind == OpenEXR.FLOAT and pixels.dtype == np.float32 and pixels.shape == img.rgba.shape[:2]
        np.testing.assert_array_equal(pixels, img.rgba[..., i])
    np.testing.assert_array_equal(channels["A"][0], 1.0)
    np.testing.assert_array_equal(channels["alpha"][0], img.rgba[..., 3])
    for name in AOV_NAMES:
        pixels, kind = channels[EXR_NAMES[name]]
        if name == "cell_id":
            assert kind == OpenEXR.UINT and pixels.dtype == np.uint32
            ids = img.aovs[name].astype(np.int64)
            np.testing.assert_array_equal(pixels.astype(np.int64), np.where(ids < 0, 0xFFFFFFFF, ids))
        else:
            assert kind == OpenEXR.FLOAT
            np.testing.assert_array_equal(pixels, img.aovs[name])  # inf depth survives too
    for name in VECTOR_LAYERS.keys() & img.aovs.keys():
        for i, c in enumerate(VECTOR_LAYERS[name]):
            np.testing.assert_array_equal(channels[c][0], img.aovs[name][..., i])
    assert header["vtex_mode"] == img.metadata["mode"]


def test_exr_of_a_render_has_inf_depth_where_nothing_was_hit(rendered, tmp_path):
    channels, _ = read_exr(rendered.save(tmp_path / "r.exr"))
    depth, alpha = channels["Z"][0], channels["alpha"][0]
    assert np.isinf(depth).any() and np.all(np.isinf(depth[alpha == 0]))
    for c in (*VECTOR_LAYERS["normal"], *VECTOR_LAYERS["position"], *VECTOR_LAYERS["albedo"]):
        assert np.all(channels[c][0][np.isinf(depth)] == 0)  # nothing recorded where nothing was hit


# == 9. PNG and the sRGB curve ====================================================================
def test_srgb_closed_form_anchors():
    np.testing.assert_allclose(srgb_encode([0.0, 1.0, 2.0, -1.0]), [0.0, 1.0, 1.0, 0.0])
    # the two branches meet at the threshold (continuity of the standard's curve)
    assert 12.92 * 0.0031308 == pytest.approx(1.055 * 0.0031308 ** (1 / 2.4) - 0.055, abs=1e-6)
    img = vtex.Image(np.array([[[0.5, 0.0031308, 0.18, 1.0]]], np.float32))
    # 0.5 -> 0.7354 -> 187.5; 0.0031308 -> 0.04045 -> 10.3; 18 % grey -> 0.4614 -> 117.7
    np.testing.assert_array_equal(img.to_srgb8()[0, 0], [188, 10, 118])


def test_to_srgb8_is_the_srgb_curve(rng):
    x = np.concatenate([rng.uniform(-0.2, 1.3, 3000), np.linspace(0, 0.01, 600)]).astype(np.float32)
    rgba = np.ones((1, 1200, 4), np.float32)
    rgba[0, :, :3] = x.reshape(1200, 3)
    got = vtex.Image(rgba).to_srgb8()
    assert got.dtype == np.uint8 and got.shape == (1, 1200, 3)
    expected = np.round(srgb_encode(rgba[..., :3]) * 255)
    diff = np.abs(got.astype(np.int64) - expected)
    # float32 vs float64 evaluation may round a value lying within ~1e-5 of k + 1/2 differently
    assert diff.max() <= 1 and (diff > 0).mean() < 1e-3


@pytest.mark.parametrize("which", ["random", "rendered"])
def test_png_decodes_to_srgb8(which, random_image, rendered, tmp_path):
    img = random_image if which == "random" else rendered
    path = img.save(tmp_path / "frame.png")
    decoded = decode_png(Path(path).read_bytes())
    assert decoded.shape[:2] == (img.height, img.width)
    np.testing.assert_array_equal(decoded[..., :3], img.to_srgb8())


def test_png_agrees_with_pillow(random_image, tmp_path):
    PIL = pytest.importorskip("PIL.Image")
    path = random_image.save(tmp_path / "frame.png")
    with PIL.open(path) as im:
        np.testing.assert_array_equal(np.asarray(im.convert("RGB")), random_image.to_srgb8())


# == 9. atomic writes and checks before writing ==================================================
def test_failing_exr_writer_leaves_nothing(random_image, tmp_path, monkeypatch):
    def broken(self, tmp):
        Path(tmp).write_bytes(b"half an EXR")
        raise RuntimeError("disk full")

    monkeypatch.setattr(vtex.Image, "_write_exr", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        random_image.save(tmp_path / "frame.exr")
    assert list(tmp_path.iterdir()) == []


def test_failing_write_keeps_the_previous_file(random_image, tmp_path, monkeypatch):
    target = tmp_path / "frame.png"
    target.write_bytes(b"previous picture")

    def broken_replace(src, dst):
        raise OSError("rename failed")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="rename failed"):
        random_image.save(target)
    assert target.read_bytes() == b"previous picture"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frame.png"]  # no temporary file left


def test_interrupted_write_leaves_nothing(random_image, tmp_path, monkeypatch):
    """KeyboardInterrupt in the middle of a write cleans up too (BaseException, not Exception)."""
    def interrupted(self, tmp):
        Path(tmp).write_bytes(b"partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(vtex.Image, "_write_exr", interrupted)
    with pytest.raises(KeyboardInterrupt):
        random_image.save(tmp_path / "frame.exr")
    assert list(tmp_path.iterdir()) == []


def test_successful_write_replaces_the_previous_file(random_image, tmp_path):
    target = tmp_path / "frame.png"
    target.write_bytes(b"previous picture")
    random_image.save(target)
    np.testing.assert_array_equal(decode_png(target.read_bytes()), random_image.to_srgba8())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frame.png"]


def test_missing_folder_is_refused_before_writing(random_image, tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        random_image.save(tmp_path / "nowhere" / "frame.png")
    assert list(tmp_path.iterdir()) == []


def test_unwritable_folder_is_refused_before_writing(random_image, tmp_path, monkeypatch):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        if os.access(folder, os.W_OK):  # running as root: permission bits do not bind, simulate them
            real_access = os.access
            monkeypatch.setattr(os, "access", lambda p, mode, *a, **k: False if Path(p) == folder and mode & os.W_OK
                                else real_access(p, mode, *a, **k))
        for name in ("frame.png", "frame.exr"):
            with pytest.raises(ValueError, match="not writable"):
                random_image.save(folder / name)
        assert list(folder.iterdir()) == []
    finally:
        folder.chmod(0o755)


@pytest.mark.parametrize("name", ["frame.jpg", "frame", "frame.exr.bak", "frame.tiff"])
def test_unknown_extension_is_refused_before_writing(random_image, tmp_path, name):
    with pytest.raises(ValueError, match="unknown image type"):
        random_image.save(tmp_path / name)
    assert list(tmp_path.iterdir()) == []


def test_folder_as_target_is_refused(random_image, tmp_path):
    (tmp_path / "x.png").mkdir()
    with pytest.raises(ValueError, match="folder"):
        random_image.save(tmp_path / "x.png")


def test_extension_case_is_ignored(random_image, tmp_path):
    path = random_image.save(tmp_path / "FRAME.PNG")
    np.testing.assert_array_equal(decode_png(Path(path).read_bytes()), random_image.to_srgba8())


# == Image construction ===========================================================================
def test_image_refuses_bad_arrays():
    with pytest.raises(ValueError, match="rgba"):
        vtex.Image(np.zeros((4, 4, 3)))
    with pytest.raises(ValueError, match="AOV"):
        vtex.Image(np.zeros((4, 4, 4)), {"depth": np.zeros((4, 5))})
    with pytest.raises(ValueError, match="clashes"):
        vtex.Image(np.zeros((4, 4, 4)), {"R": np.zeros((4, 4))})


def test_saved_files_get_the_usual_permissions(tmp_path):
    """Atomic writes go through a temporary file: it must end up 0666 less the umask, like
    any new file, not the 0600 of a mkstemp file."""
    import os
    umask = os.umask(0o022)
    try:
        img = vtex.Image(np.zeros((2, 2, 4), np.float32))
        for name in ("p.png", "p.exr"):
            path = img.save(tmp_path / name)
            assert (path.stat().st_mode & 0o777) == 0o644
    finally:
        os.umask(umask)


# == issue 12: nothing silently lost on the way to a file ===========================================
def test_png_refuses_non_finite_pixels_naming_the_count(tmp_path):
    rgba = np.ones((3, 4, 4), np.float32)
    rgba[1, 2, 0] = np.nan
    rgba[2, 3, 3] = np.inf
    img = vtex.Image(rgba)
    with pytest.raises(ValueError, match=r"2 pixels have non-finite RGBA values \(the first at x=2, y=1"):
        img.save(tmp_path / "x.png")
    assert list(tmp_path.iterdir()) == []
    img.save(tmp_path / "x.exr")  # EXR holds them as they are


def test_exr_names_are_checked_at_construction():
    rgba = np.zeros((2, 2, 4), np.float32)
    plane = np.zeros((2, 2), np.float32)
    vtex.Image(rgba, {"a" * 255: plane}, {"k" * 250: 1})  # the longest names OpenEXR keeps whole
    for aovs, metadata, says in (({"a" * 256: plane}, {}, "256 bytes"), ({"é" * 128: plane}, {}, "256 bytes"),
                                 ({"de\0pth": plane}, {}, "NUL"), ({"": plane}, {}, "non-empty"),
                                 ({}, {"k" * 251: 1}, "metadata key"), ({}, {"a\0b": 1}, "NUL")):
        with pytest.raises(ValueError, match=says):
            vtex.Image(rgba, aovs, metadata)
    with pytest.raises(TypeError, match="AOV name must be a str"):
        vtex.Image(rgba, {3: plane})


def test_metadata_keys_added_after_construction_are_checked_at_save(tmp_path):
    img = vtex.Image(np.zeros((2, 2, 4), np.float32))
    img.metadata["x" * 300] = "late"  # metadata is a plain dict: checked again at save
    with pytest.raises(ValueError, match="metadata key"):
        img.save(tmp_path / "x.exr")
    assert list(tmp_path.iterdir()) == []


def test_image_shows_inline_and_says_what_it_holds(rendered):
    """Jupyter's inline picture is the PNG save writes; the repr names size, film and AOVs."""
    import io

    from PIL import Image as PILImage

    png = rendered._repr_png_()
    with PILImage.open(io.BytesIO(png)) as im:
        assert im.size == (rendered.width, rendered.height) and im.mode == "RGBA"
        np.testing.assert_array_equal(np.asarray(im), rendered.to_srgba8())
    text = repr(rendered)
    assert text.startswith("vtex.Image(24x16, film='opaque', aovs=['depth'") and text.endswith(" s)")

"""The .vtex file: exact round trips, and only clean TexelFileErrors for truncated, bit-flipped
and hand-made malformed files."""

from __future__ import annotations

import json
import struct
import zlib

import numpy as np
import pytest

import vtex
from vtex.fileformat import MAGIC, TexelFileError, texel_to_bytes


@pytest.fixture(scope="module")
def texel():
    shape = vtex.implicit.sphere([0.4, 0.5, 0.4], 0.3, albedo=(0.9, 0.2, 0.1)) | \
        vtex.implicit.box([0.75, 0.5, 0.2], [0.1, 0.1, 0.1])
    t = vtex.Texel.from_implicit(shape, 32)
    t.metadata.update(source="test", mode="implicit", scale=[1.0, 1.0, 1.0])
    return t


@pytest.fixture
def saved(texel, tmp_path):
    path = tmp_path / "t.vtex"
    texel.save(path)
    return path


def test_round_trip_is_exact(texel, saved):
    back = vtex.Texel.load(saved)
    assert back == texel
    for name in ("child", "density", "normal", "albedo", "level_of", "sggx"):
        assert getattr(back, name).dtype == getattr(texel, name).dtype
    assert back.metadata == texel.metadata
    assert back.resolution == texel.resolution


def test_round_trip_of_a_mesh_texel(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    t = vtex.Texel.from_mesh(trimesh.creation.icosphere(subdivisions=3), resolution=16)
    t.save(tmp_path / "m.vtex")
    back = vtex.Texel.load(tmp_path / "m.vtex")
    assert back == t and back.metadata == t.metadata


def test_loaded_texel_renders_like_the_original(texel, saved):
    scene = lambda tex: vtex.Scene(camera=vtex.Camera(eye=(0.5, -2, 0.6), target=(0.5, 0.5, 0.4)),
                                   shells=[vtex.Shell.from_cells(vtex.deform.Twist(1.0), tex)],
                                   lights=[vtex.DirectionalLight()])
    a = vtex.render(scene(texel), 48, 32).rgba
    b = vtex.render(scene(vtex.Texel.load(saved)), 48, 32).rgba
    np.testing.assert_array_equal(a, b)


def test_truncated_files_give_clean_errors(saved, tmp_path):
    data = saved.read_bytes()
    cut = tmp_path / "cut.vtex"
    for k in sorted(set(np.linspace(0, len(data) - 1, 120).astype(int)) | {0, 4, 8, 11, 12, len(data) - 1}):
        cut.write_bytes(data[:k])
        with pytest.raises(TexelFileError, match="cut.vtex"):
            vtex.Texel.load(cut)


def test_bit_flips_give_clean_errors_or_the_same_texel(texel, saved, tmp_path):
    """A flipped bit is caught by the magic, the header's checksum or an array's checksum; a
    flip in the alignment padding changes nothing. Never a different texel."""
    data = bytearray(saved.read_bytes())
    rng = np.random.default_rng(3)
    bad = tmp_path / "flip.vtex"
    caught = 0
    for pos in rng.integers(0, len(data), 400):
        flipped = bytearray(data)
        flipped[pos] ^= 1 << int(rng.integers(0, 8))
        bad.write_bytes(bytes(flipped))
        try:
            back = vtex.Texel.load(bad)
        except TexelFileError:
            caught += 1
            continue
        assert back == texel and back.metadata == texel.metadata, f"flip at byte {pos} gave another texel"
    assert caught > 350


def _rewrite(saved, tmp_path, edit_header=None, edit_arrays=None, name="bad.vtex"):
    """A hand-made file with valid checksums: the header and arrays after `edit_*`."""
    data = saved.read_bytes()
    (length,) = struct.unpack("<I", data[8:12])
    header = json.loads(data[12:12 + length])
    arrays = {}
    for k, e in header["arrays"].items():
        raw = data[e["offset"]:e["offset"] + e["nbytes"]]
        arrays[k] = np.frombuffer(raw, dtype=e["dtype"]).reshape(e["shape"]).copy()
    if edit_arrays:
        edit_arrays(arrays)
    for k, a in arrays.items():
        header["arrays"][k]["crc32"] = zlib.crc32(a.tobytes())
    if edit_header:
        edit_header(header)
    blob = json.dumps(header).encode()
    out = bytearray(MAGIC + struct.pack("<I", len(blob)) + blob + struct.pack("<I", zlib.crc32(blob)))
    table = header["arrays"] if isinstance(header["arrays"], dict) else {}
    # Arrays whose (edited) place is sane get written there; the others are left out.
    placed = {k: e for k, e in table.items() if isinstance(e, dict) and isinstance(e.get("offset"), int)
              and len(blob) + 16 <= e["offset"] < 1 << 24 and k in arrays}
    end = max([e["offset"] + arrays[k].nbytes for k, e in placed.items()], default=len(out))
    out += b"\0" * max(0, end - len(out))
    for k, e in placed.items():
        out[e["offset"]:e["offset"] + arrays[k].nbytes] = arrays[k].tobytes()
    path = tmp_path / name
    path.write_bytes(bytes(out))
    return path


def _set(a, key, index, value):
    a[key][index] = value


MALFORMED = {
    "density-nan": (None, lambda a: _set(a, "density", 0, np.nan), "density"),
    "density-above-one": (None, lambda a: _set(a, "density", 3, 1.5), "density"),
    "normal-not-unit": (None, lambda a: _set(a, "normal", 5, [0.5, 0.0, 0.0]), "normals"),
    "albedo-negative": (None, lambda a: _set(a, "albedo", 2, [-0.1, 0.0, 0.0]), "albedo"),
    "sggx-trace": (None, lambda a: _set(a, "sggx", 4, [1.0, 1.0, 1.0, 0.0, 0.0, 0.0]), "SGGX"),
    "sggx-nan": (None, lambda a: _set(a, "sggx", 0, [np.nan] * 6), "SGGX"),
    "child-backwards": (None, lambda a: _set(a, "child", int(np.flatnonzero(a["child"] >= 0)[-1]), 0), "child"),
    "child-shared": (None, lambda a: _set(a, "child", int(np.flatnonzero(a["child"] >= 0)[-1]),
                                           int(a["child"][np.flatnonzero(a["child"] >= 0)[-2]])), "octree"),
    "level-wrong": (None, lambda a: _set(a, "level_of", len(a["level_of"]) - 1, 1), "level"),
    "version-newer": (lambda h: h.update(version=99), None, "newer"),
    "version-zero": (lambda h: h.update(version=0), None, "version"),
    "arrays-overlap": (lambda h: h["arrays"]["albedo"].update(offset=h["arrays"]["normal"]["offset"]), None, "overlap"),
    "array-unaligned": (lambda h: h["arrays"]["level_of"].update(offset=h["arrays"]["level_of"]["offset"] + 1), None,
                        "aligned"),
    "array-in-header": (lambda h: h["arrays"]["density"].update(offset=16), None, "outside"),
    "sggx-not-psd": (None, lambda a: _set(a, "sggx", 1, [1 / 3, 1 / 3, 1 / 3, 0.9, 0.9, 0.9]), "SGGX"),
    "version-string": (lambda h: h.update(version="1"), None, "version"),
    "resolution-odd": (lambda h: h.update(resolution=24), None, "resolution"),
    "resolution-bool": (lambda h: h.update(resolution=True), None, "resolution"),
    "nodes-zero": (lambda h: h.update(nodes=0), None, "node count"),
    "array-missing": (lambda h: h["arrays"].pop("albedo"), None, "albedo"),
    "array-dtype": (lambda h: h["arrays"]["density"].update(dtype="<f8"), None, "density"),
    "array-shape": (lambda h: h["arrays"]["normal"].update(shape=[1, 3]), None, "normal"),
    "array-outside": (lambda h: h["arrays"]["child"].update(offset=10**9), None, "outside"),
    "array-negative-offset": (lambda h: h["arrays"]["child"].update(offset=-8), None, "outside"),
    "not-vtex": (lambda h: h.update(format="png"), None, "vtex"),
    "arrays-not-table": (lambda h: h.update(arrays=[1, 2]), None, "tables"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_hand_made_malformed_files_are_refused(case, saved, tmp_path):
    edit_header, edit_arrays, message = MALFORMED[case]
    path = _rewrite(saved, tmp_path, edit_header, edit_arrays)
    with pytest.raises(TexelFileError, match=message):
        vtex.Texel.load(path)


def test_not_a_vtex_file(tmp_path):
    for name, content in (("empty.vtex", b""), ("text.vtex", b"hello world, this is text"),
                          ("png.vtex", b"\x89PNG\r\n\x1a\n" + b"\0" * 64)):
        (tmp_path / name).write_bytes(content)
        with pytest.raises(TexelFileError, match=name):
            vtex.Texel.load(tmp_path / name)
    with pytest.raises(TexelFileError, match="does not exist"):
        vtex.Texel.load(tmp_path / "missing.vtex")


def test_header_garbage_with_a_valid_checksum(tmp_path):
    blob = b"{not json"
    (tmp_path / "g.vtex").write_bytes(MAGIC + struct.pack("<I", len(blob)) + blob + struct.pack("<I", zlib.crc32(blob)))
    with pytest.raises(TexelFileError, match="corrupted header"):
        vtex.Texel.load(tmp_path / "g.vtex")


def test_save_refuses_bad_targets_and_metadata_before_writing(texel, tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        texel.save(tmp_path / "no" / "such" / "t.vtex")
    odd = vtex.Texel(texel.child, texel.density, texel.normal, texel.albedo, texel.level_of, texel.resolution,
                     {"bad": object()})
    with pytest.raises(ValueError, match="JSON"):
        odd.save(tmp_path / "odd.vtex")
    assert not list(tmp_path.iterdir())


def test_failed_save_leaves_nothing_and_keeps_the_old_file(texel, saved, monkeypatch):
    """The disk fills up halfway through the arrays: the old file stays, no temporary remains."""
    import builtins

    import vtex._vtexfile as ff  # the writer's module

    before = saved.read_bytes()

    class FullDisk:
        def __init__(self, path, mode):
            self.fh, self.written = builtins.open(path, mode), 0

        def write(self, b):
            self.written += len(b)
            if self.written > 2000:
                raise OSError("disk full")
            return self.fh.write(b)

        def tell(self):
            return self.fh.tell()

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.fh.close()

    monkeypatch.setattr(ff, "open", FullDisk, raising=False)
    with pytest.raises(OSError, match="disk full"):
        texel.save(saved)
    monkeypatch.undo()
    assert saved.read_bytes() == before
    assert sorted(p.name for p in saved.parent.iterdir()) == [saved.name]


def test_adversarial_headers_with_valid_checksums(tmp_path):
    """Deep nesting, huge integers and NaN constants in the header are refused cleanly."""
    for name, blob in (("deep", b'{"format": "vtex", "metadata": ' + b"[" * 200000 + b"]" * 200000 + b"}"),
                       ("bigint", b'{"format": "vtex", "version": ' + b"9" * 5000 + b"}"),
                       ("nan", b'{"format": "vtex", "version": 1, "metadata": {"x": NaN}}')):
        path = tmp_path / f"{name}.vtex"
        path.write_bytes(MAGIC + struct.pack("<I", len(blob)) + blob + struct.pack("<I", zlib.crc32(blob)))
        with pytest.raises(TexelFileError, match=f"{name}.vtex"):
            vtex.Texel.load(path)


# -- issue 12: what load refuses, the constructor and save refuse; bounded reads; temp files --
def _fields(texel):
    return dict(child=texel.child, density=texel.density, normal=texel.normal, albedo=texel.albedo,
                level_of=texel.level_of, resolution=texel.resolution, sggx=texel.sggx)


def _chain(levels):
    """An octree of `levels` levels, each inner node's first child inner again."""
    m = 1 + 8 * levels
    child = np.full(m, -1, np.int64)
    level = np.zeros(m, np.int64)
    inner = 0
    for k in range(levels):
        child[inner] = 1 + 8 * k
        level[1 + 8 * k:9 + 8 * k] = k + 1
        inner = 1 + 8 * k
    return child, level, m


def test_constructor_refuses_what_the_loader_refuses(texel):
    """Each of these used to be built, saved, then refused by Texel.load."""
    f = _fields(texel)
    bad_density = np.array(texel.density)
    bad_density[3] = np.nan
    past_end = np.array(texel.child)
    past_end[np.flatnonzero(past_end >= 0)[-1]] = len(past_end) - 2
    negative = np.array(texel.albedo)
    negative[5] = -1
    child, level, m = _chain(1100)
    z = np.zeros(m, np.float32)
    cases = [(dict(f, density=bad_density), "density"), (dict(f, resolution=3), "resolution"),
             (dict(f, child=past_end), "child indices"), (dict(f, albedo=negative), "albedo"),
             (dict(child=child, density=z, normal=np.zeros((m, 3)), albedo=np.zeros((m, 3)), level_of=level,
                   resolution=512), "level_of values must fit int8")]
    for fields, match in cases:
        with pytest.raises(ValueError, match=match):
            vtex.Texel(**fields)
    child, level, m = _chain(12)  # fits int8, but deeper than any resolution allows
    with pytest.raises(ValueError, match="levels"):
        vtex.Texel(child, np.zeros(m), np.zeros((m, 3)), np.zeros((m, 3)), level, 512)


def test_save_refuses_a_texel_changed_after_construction(texel, tmp_path):
    density = np.array(texel.density)
    t = vtex.Texel(**dict(_fields(texel), density=density))
    density[0] = 2.0  # the caller's array, edited in place after the checks
    with pytest.raises(ValueError, match="density"):
        t.save(tmp_path / "x.vtex")
    with pytest.raises(ValueError, match="density"):
        texel_to_bytes(t)  # what a library save encodes
    assert list(tmp_path.iterdir()) == []


def test_metadata_numbers_that_are_not_finite(texel, saved, tmp_path):
    data = saved.read_bytes()
    (length,) = struct.unpack("<I", data[8:12])
    header = json.loads(data[12:12 + length])
    header["metadata"]["scale"] = [1.0, 1.0, "INF"]
    blob = json.dumps(header, separators=(",", ":")).replace('"INF"', "1e999").encode()
    assert len(blob) <= length  # the arrays keep their offsets
    blob = blob + b" " * (length - len(blob))
    (tmp_path / "inf.vtex").write_bytes(data[:8] + data[8:12] + blob + struct.pack("<I", zlib.crc32(blob))
                                        + data[12 + length + 4:])
    with pytest.raises(TexelFileError, match=r"inf.vtex: .*not finite.*scale.*inf"):
        vtex.Texel.load(tmp_path / "inf.vtex")
    t = vtex.Texel(**_fields(texel))
    t.metadata["scale"] = [1.0, float("inf")]
    with pytest.raises(ValueError, match=r"metadata\['scale'\]\[1\] is inf"):
        t.save(tmp_path / "out.vtex")
    assert not (tmp_path / "out.vtex").exists()


def test_load_refuses_what_is_not_a_regular_file_before_opening_it(tmp_path):
    import os
    import signal

    fifo = tmp_path / "pipe.vtex"
    os.mkfifo(fifo)
    (tmp_path / "zero.vtex").symlink_to("/dev/zero")
    old = signal.signal(signal.SIGALRM, lambda *a: pytest.fail("the read blocked or ran on"))
    signal.alarm(10)
    try:
        for path, says in (("/dev/zero", "is a device"), ("/dev/urandom", "is a device"), (fifo, "named pipe"),
                           (tmp_path / "zero.vtex", "is a device"), (tmp_path, "is a directory")):
            with pytest.raises(TexelFileError, match=says):
                vtex.Texel.load(path)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def test_atomic_write_syncs_before_the_rename(tmp_path, monkeypatch):
    import os

    from vtex import _io

    events = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(_io.os, "fsync", lambda fd: (events.append("fsync"), real_fsync(fd))[1])
    monkeypatch.setattr(_io.os, "replace", lambda a, b: (events.append("replace"), real_replace(a, b))[1])
    _io.atomic_write(tmp_path / "f.bin", lambda tmp: open(tmp, "wb").write(b"data"))
    assert events[:2] == ["fsync", "replace"]
    assert (tmp_path / "f.bin").read_bytes() == b"data"


def test_sigterm_during_a_save_leaves_no_temporary_file(tmp_path):
    import subprocess
    import sys

    code = ("import os, signal, sys, time\n"
            "from pathlib import Path\n"
            "from vtex._io import atomic_write\n"
            "def write(tmp):\n"
            "    Path(tmp).write_bytes(b'x' * 1000)\n"
            "    print('writing', flush=True)\n"
            "    time.sleep(30)\n"
            "atomic_write(Path(sys.argv[1]), write)\n")
    # From tmp_path: python -c puts the working folder on sys.path, and the project root's vtex
    # is the source folder, without the compiled core of an installed vtex.
    p = subprocess.Popen([sys.executable, "-c", code, str(tmp_path / "out.exr")], stdout=subprocess.PIPE, text=True,
                         cwd=tmp_path)
    while (line := p.stdout.readline()) and line.strip() != "writing":  # an editable install may print first
        pass
    assert line.strip() == "writing"
    assert len(list(tmp_path.iterdir())) == 1  # the temporary file
    p.terminate()
    assert p.wait(20) == 128 + 15
    assert list(tmp_path.iterdir()) == []


def test_next_save_removes_stale_temporaries_of_its_own_naming(tmp_path):
    import os

    from vtex import _io

    stale = [tmp_path / ".out.exr.0123456789ab.tmp", tmp_path / ".t.vtex.ba9876543210.tmp",
             tmp_path / ".frame.exr.aaaaaaaaaaaa.tmp.vti"]
    foreign = [tmp_path / ".out.exr.tmp", tmp_path / "notes.0123456789ab.tmp", tmp_path / "keep.txt"]
    for p in stale + foreign:
        p.write_bytes(b"old")
        os.utime(p, (_io._STARTED - 3600,) * 2)
    fresh = tmp_path / ".other.exr.cccccccccccc.tmp"  # another live process's, written since this one started
    fresh.write_bytes(b"live")
    _io.atomic_write(tmp_path / "new.bin", lambda tmp: open(tmp, "wb").write(b"data"))
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([p.name for p in foreign] + [fresh.name, "new.bin"])


def test_vtex_info_on_a_fifo_is_refused_not_blocked(tmp_path, capsys):
    import os

    from vtex import cli

    os.mkfifo(tmp_path / "pipe.vtex")
    assert cli.main(["info", str(tmp_path / "pipe.vtex")]) == 2
    assert "named pipe" in capsys.readouterr().err


def test_a_file_larger_than_memory_is_refused_before_reading(saved, monkeypatch):
    from vtex import _limits

    monkeypatch.setattr(_limits, "memory_available", lambda: 1000)
    with pytest.raises(TexelFileError, match=r"t.vtex is [\d.]+ GiB, more than the [\d.]+ GiB of memory available"):
        vtex.Texel.load(saved)


def _arrays(t: vtex.Texel) -> dict:
    return {k: np.array(getattr(t, k)) for k in ("child", "density", "normal", "albedo", "level_of", "sggx")}


def _corruptions(a: dict, rng) -> list[tuple[str, dict]]:
    """Copies of a texel's arrays, each breaking one rule (or two: the first must be named)."""
    m, out = len(a["child"]), []

    def case(name, **arrays):
        b = {k: v.copy() for k, v in a.items()}
        for k, f in arrays.items():
            f(b[k])
        out.append((name, b))

    k = int(rng.integers(m))
    inner = np.flatnonzero(a["child"] >= 0)
    case("density > 1", density=lambda d: d.__setitem__(k, 1.01))
    case("density < 0", density=lambda d: d.__setitem__(k, -1e-7))
    case("density nan", density=lambda d: d.__setitem__(k, np.nan))
    case("normal 0.5", normal=lambda n: n.__setitem__(k, [0.5, 0, 0]))
    case("normal tiny", normal=lambda n: n.__setitem__(k, [1e-7, 0, 0]))  # zero enough: kept
    case("normal inf", normal=lambda n: n.__setitem__(k, [np.inf, 0, 0]))
    case("albedo < 0", albedo=lambda x: x.__setitem__((k, 2), -0.1))
    case("sggx trace", sggx=lambda s: s.__setitem__(k, [0.5, 0.5, 0.5, 0, 0, 0]))
    case("sggx minor", sggx=lambda s: s.__setitem__(k, [0.5, 0.5, 0, 0.6, 0, 0]))
    case("sggx det", sggx=lambda s: s.__setitem__(k, [0.4, 0.3, 0.3, 0.3, 0.3, -0.3]))
    case("sggx nan", sggx=lambda s: s.__setitem__((k, 4), np.nan))
    case("sggx -0 diag", sggx=lambda s: s.__setitem__(k, [-1e-6, 0.5, 0.500001, 0, 0, 0]))  # within 1e-5: kept
    if len(inner):
        i = int(inner[rng.integers(len(inner))])
        case("child before", child=lambda c: c.__setitem__(i, i))
        case("child past end", child=lambda c: c.__setitem__(i, m - 7))
        case("child -2", child=lambda c: c.__setitem__(i, -2))
        case("leaf made", child=lambda c: c.__setitem__(i, -1))
        case("level off", level_of=lambda v: v.__setitem__(int(a["child"][i]) + 3, v[int(a["child"][i]) + 3] + 1))
        case("two parents", child=lambda c: c.__setitem__(int(inner[-1]), int(c[inner[0]])) if len(inner) > 1
             and c[inner[0]] > inner[-1] else None)
        case("density and level", density=lambda d: d.__setitem__(0, 2.0), level_of=lambda v: v.__setitem__(0, 1))
    case("root level", level_of=lambda v: v.__setitem__(0, 1))
    return out


def test_the_cores_texel_rules_equal_their_numpy_reference():
    """texel_problem's value and structure rules, run by the core (cpp/texel_check.cpp), name
    the same first broken rule as the numpy reference, on valid texels and on corruptions."""
    from vtex._vtexfile import _texel_problem_numpy, texel_problem

    rng = np.random.default_rng(3)
    texels = [vtex.Texel.from_grid([[[1.0]]]),
              vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.4), 16),
              vtex.Texel.from_grid(rng.random((8, 8, 8)) ** 3, albedo=rng.random((8, 8, 8, 3))),
              vtex.author.strands(vtex.author.tuft(count=12, seed=2), radius=0.03, resolution=16)]
    named = set()
    for t in texels:
        a = _arrays(t)
        assert texel_problem(a, t.resolution) is None and _texel_problem_numpy(a, t.resolution) is None
        assert texel_problem(a, 2 * t.resolution) is None  # a shallower tree than the resolution allows
        if t.levels:
            assert texel_problem(a, t.resolution // 2) == _texel_problem_numpy(a, t.resolution // 2) is not None
        for name, b in _corruptions(a, rng):
            got, want = texel_problem(b, t.resolution), _texel_problem_numpy(b, t.resolution)
            assert got == want, (name, got, want)
            named.add(None if got is None else got.split(" for resolution")[0])
    assert len(named - {None}) == 7  # every rule met at least once

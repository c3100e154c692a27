"""Texel libraries: round trips as one file and as a folder, exact quarter turns and shifts,
seeded variants, and clean errors for damaged libraries."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest

import vtex
from vtex.fileformat import TexelFileError
from vtex.library import rotated, shifted


@pytest.fixture(scope="module")
def lumpy():
    """An asymmetric texel: a ball and a box, off centre, with normals from the distances."""
    shape = vtex.implicit.sphere([0.3, 0.6, 0.3], 0.2, albedo=(1, 0, 0)) | \
        vtex.implicit.box([0.75, 0.3, 0.2], [0.1, 0.15, 0.2], albedo=(0, 0, 1))
    return vtex.Texel.from_implicit(shape, 32)


@pytest.fixture
def library(lumpy, sphere32):
    lib = vtex.TexelLibrary()
    lib.add("lumpy", lumpy, source="implicit")
    lib.add("ball", sphere32, kind="pebble")
    return lib


@pytest.mark.parametrize("target", ["lib.vtexlib", "lib_folder"])
def test_round_trip(library, tmp_path, target):
    path = library.save(tmp_path / target)
    back = vtex.TexelLibrary.load(path)
    assert back.names() == library.names()
    for name in library:
        assert back[name] == library[name]
        assert back.metadata(name) == library.metadata(name)


def test_four_quarter_turns_are_the_identity(lumpy):
    """Exact in the octree and densities; normals renormalised at each turn differ by an ulp."""
    t = lumpy
    for _ in range(4):
        t = rotated(t, 1)
    assert rotated(lumpy, 4) == rotated(lumpy, 0)
    ref = rotated(lumpy, 0)
    np.testing.assert_array_equal(t.child, ref.child)
    np.testing.assert_array_equal(t.density, ref.density)
    for name in ("normal", "albedo", "sggx"):
        np.testing.assert_allclose(getattr(t, name), getattr(ref, name), atol=1e-6)


def test_a_quarter_turn_moves_voxels_normals_and_ellipsoids(lumpy):
    """Oracle: a quarter turn about w maps (u, v) to (1 - v, u) and turns vectors by
    R = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]."""
    turned = rotated(lumpy, 1)
    a, b = lumpy.level(lumpy.levels), turned.level(turned.levels)
    n = lumpy.resolution
    for i, j, k in [(3, 20, 9), (25, 7, 4), (10, 12, 5)]:
        i2, j2 = n - 1 - j, i
        assert b["density"][i2, j2, k] == a["density"][i, j, k]
        np.testing.assert_allclose(b["normal"][i2, j2, k], [-a["normal"][i, j, k][1], a["normal"][i, j, k][0],
                                                            a["normal"][i, j, k][2]], atol=1e-6)
        np.testing.assert_allclose(b["albedo"][i2, j2, k], a["albedo"][i, j, k])
    # ellipsoid axes turn like vectors (compared up to sign)
    ea, eb = lumpy.ellipsoids(), turned.ellipsoids()
    i, j, k = np.argwhere((a["density"] > 0.2) & (a["density"] < 0.8))[0]
    R = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    assert abs(eb["axes"][n - 1 - j, i, k][0] @ (R @ ea["axes"][i, j, k][0])) > 0.999


def test_a_turned_texel_renders_like_a_turned_cell(lumpy):
    """Invariance: texel turned by a quarter in an identity cell == the texel in a cell turned
    by a quarter about its centre (straight rays: exact crossings on both sides)."""
    R = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    c = np.array([0.5, 0.5, 0.0])
    turned_cell = vtex.deform.Affine(R, c - R @ c)
    cam = vtex.Camera(eye=(0.2, -1.6, 1.3), target=(0.5, 0.5, 0.3))
    light = [vtex.DirectionalLight((0.3, 0.5, -1.0))]
    img = lambda cell, tex: vtex.render(vtex.Scene(camera=cam, shells=[vtex.Shell.from_cells(cell, tex)],
                                                   lights=light), 64, 48, mode="straight").rgba
    diff = np.abs(img(vtex.deform.Affine(), rotated(lumpy, 1)) - img(turned_cell, lumpy))
    assert diff.mean() < 1e-3
    assert np.mean(diff.max(-1) > 1e-2) < 0.01  # only where a ray grazes a voxel edge


def test_shift_wraps_around(lumpy):
    moved = shifted(lumpy, 5, -3)
    a, b = lumpy.level(lumpy.levels)["density"], moved.level(moved.levels)["density"]
    np.testing.assert_array_equal(b, np.roll(a, (5, -3), axis=(0, 1)))
    assert float(moved.density[0]) == pytest.approx(float(lumpy.density[0]), rel=1e-6)


def test_variants_are_seeded_and_named(library):
    names = library.add_variants("lumpy", count=4, seed=7, jitter=3)
    assert names == [f"lumpy.v{i}" for i in range(1, 5)]
    other = vtex.TexelLibrary()
    other.add("lumpy", library["lumpy"])
    other.add_variants("lumpy", count=4, seed=7, jitter=3)
    assert all(other[n] == library[n] for n in names)
    assert library.metadata("lumpy.v2")["variant_of"] == "lumpy"


def test_names_and_contents_are_checked(library, lumpy):
    for bad in ["", ".hidden", "a/b", "x.vtex", "-x", 3]:
        with pytest.raises(ValueError, match="names"):
            library.add(bad, lumpy)
    with pytest.raises(ValueError, match="already"):
        library.add("ball", lumpy)
    with pytest.raises(TypeError, match="vtex.Texel"):
        library.add("new", "not a texel")
    with pytest.raises(KeyError, match="no texel named"):
        library["missing"]
    with pytest.raises(ValueError, match="empty"):
        vtex.TexelLibrary().save("x.vtexlib")


def test_damaged_libraries_give_clean_errors(library, tmp_path):
    path = library.save(tmp_path / "lib.vtexlib")
    data = path.read_bytes()
    (tmp_path / "cut.vtexlib").write_bytes(data[: len(data) // 2])
    with pytest.raises(TexelFileError, match="cut.vtexlib"):
        vtex.TexelLibrary.load(tmp_path / "cut.vtexlib")
    # a member whose bytes are damaged: the .vtex loader names it
    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    blob = bytearray(members["ball.vtex"])
    blob[len(blob) // 2] ^= 0x10
    members["ball.vtex"] = bytes(blob)
    with zipfile.ZipFile(tmp_path / "flip.vtexlib", "w") as z:
        for n, d in members.items():
            z.writestr(n, d)
    with pytest.raises(TexelFileError, match="ball.vtex"):
        vtex.TexelLibrary.load(tmp_path / "flip.vtexlib")
    folder = library.save(tmp_path / "folder")
    (folder / "index.json").unlink()
    with pytest.raises(TexelFileError, match="index.json"):
        vtex.TexelLibrary.load(folder)
    with pytest.raises(TexelFileError, match="does not exist"):
        vtex.TexelLibrary.load(tmp_path / "nothing.vtexlib")


def test_library_texels_tile_a_shell(library):
    cells = [vtex.deform.Affine.box([i, 0, 0], [1, 1, 1]) for i in range(2)]
    shell = vtex.Shell.from_cells(cells, library.texels(), texel_ids=[0, 1])
    assert shell.texels[1] == library["ball"]


def test_vti_export_round_trips_through_vtk(lumpy, tmp_path):
    """Written through pyvista, read back by VTK's own reader: every cell holds the voxel's
    density (index order checked on an asymmetric texel)."""
    pv = pytest.importorskip("pyvista")
    path = lumpy.save_vti(tmp_path / "lumpy.vti")
    grid = pv.read(path)
    n = lumpy.resolution
    assert grid.n_cells == n ** 3
    dense = lumpy.level(lumpy.levels)
    centers = np.asarray(grid.cell_centers().points)
    idx = np.floor(centers * n).astype(int)
    np.testing.assert_array_equal(np.asarray(grid.cell_data["density"]), dense["density"][tuple(idx.T)])
    np.testing.assert_allclose(np.asarray(grid.cell_data["albedo"]), dense["albedo"][tuple(idx.T)])
    with pytest.raises(ValueError, match=".vti"):
        lumpy.save_vti(tmp_path / "lumpy.vtk")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lumpy.vti"]


def test_index_cannot_point_outside_the_library(library, tmp_path):
    import json

    folder = library.save(tmp_path / "lib")
    (tmp_path / "outside.vtex").write_bytes((folder / "ball.vtex").read_bytes())
    index = json.loads((folder / "index.json").read_text())
    index["texels"][1]["file"] = "../outside.vtex"
    (folder / "index.json").write_text(json.dumps(index))
    with pytest.raises(TexelFileError, match="outside.vtex"):
        vtex.TexelLibrary.load(folder)


def test_saving_a_folder_again_removes_stale_members(library, lumpy, tmp_path):
    folder = library.save(tmp_path / "lib")
    small = vtex.TexelLibrary()
    small.add("only", lumpy)
    small.save(folder)
    assert sorted(p.name for p in folder.iterdir()) == ["index.json", "only.vtex"]
    assert vtex.TexelLibrary.load(folder).names() == ["only"]


def test_more_name_and_metadata_checks(library, lumpy):
    with pytest.raises(ValueError, match="names"):
        library.add("ball\n", lumpy)
    with pytest.raises(ValueError, match="case"):
        library.add("Ball", lumpy)
    with pytest.raises(ValueError):
        library.add("scored", lumpy, score=float("nan"))


def test_composed_turns_and_shifts_are_recorded(lumpy):
    t = rotated(rotated(lumpy, 1), 3)
    assert t.metadata["rotation_quarter_turns"] == 0
    assert shifted(shifted(lumpy, 1, 2), 3, -1).metadata["shift_voxels"] == [4, 1]


# -- issue 12: bounded reads, and a folder saved atomically as a whole -----------------------
def test_compressed_or_oversized_members_are_refused_before_inflating(library, tmp_path):
    bomb = tmp_path / "bomb.vtexlib"
    with zipfile.ZipFile(bomb, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("index.json", b'{"format": "vtexlib", "version": 1, "texels": []}')
        z.writestr("x.vtex", b"\0" * (16 << 20))  # 16 MiB that deflate to a few KiB
    assert bomb.stat().st_size < 1 << 20
    with pytest.raises(TexelFileError, match="bomb.vtexlib.*compressed"):
        vtex.TexelLibrary.load(bomb)
    liar = tmp_path / "liar.vtexlib"
    library.save(liar)
    data = bytearray(liar.read_bytes())
    at = data.index(b"PK\x01\x02")  # the first central directory entry: its uncompressed size, 2 GiB
    data[at + 24:at + 28] = (1 << 31).to_bytes(4, "little")
    liar.write_bytes(bytes(data))
    with pytest.raises(TexelFileError, match="claims 2147483648 bytes"):
        vtex.TexelLibrary.load(liar)


def test_library_load_says_what_a_path_is(tmp_path):
    import os

    os.mkfifo(tmp_path / "pipe.vtexlib")
    for path, says in (("/dev/zero", "is a device"), (tmp_path / "pipe.vtexlib", "named pipe"),
                       (tmp_path / "missing.vtexlib", "does not exist")):
        with pytest.raises(TexelFileError, match=says):
            vtex.TexelLibrary.load(path)


def old_and_new(lumpy, sphere32):
    """Two libraries to save over each other: three texels in common by name, one more in the new."""
    old, new = vtex.TexelLibrary(), vtex.TexelLibrary()
    for name in ("a", "b", "c"):
        old.add(name, lumpy)
        new.add(name, sphere32)
    new.add("d", sphere32)
    return old, new


@pytest.mark.parametrize("swap", ["exchange", "two renames"])
def test_interrupted_folder_saves_never_mix_old_and_new(lumpy, sphere32, tmp_path, monkeypatch, swap):
    """Stopped at every rename or replace, the folder loads as the old library or the new one,
    whether the OS swaps folders in one exchange or the save falls back to two renames."""
    import os

    import vtex.library

    old, new = old_and_new(lumpy, sphere32)
    folder = tmp_path / "lib"
    real = {"rename": os.rename, "replace": os.replace}
    outcomes = set()
    for stop in range(1, 12):
        old.save(folder)
        (folder / "notes.txt").write_text("mine")
        calls = [0]

        def fail_at(kind):
            def f(a, b):
                calls[0] += 1
                if calls[0] == stop:
                    raise KeyboardInterrupt
                return real[kind](a, b)
            return f
        monkeypatch.setattr(os, "rename", fail_at("rename"))
        monkeypatch.setattr(os, "replace", fail_at("replace"))
        if swap == "two renames":
            monkeypatch.setattr(vtex.library, "exchange", lambda a, b: False)
        try:
            new.save(folder)
            finished = True
        except KeyboardInterrupt:
            finished = False
        monkeypatch.undo()
        back = vtex.TexelLibrary.load(folder)
        expect = new if finished else old
        assert back.names() == expect.names()
        assert all(back[n] == expect[n] for n in expect.names()), f"mixed library after stopping at call {stop}"
        assert (folder / "notes.txt").read_text() == "mine"
        assert [p.name for p in tmp_path.iterdir()] == ["lib"]  # no hidden folders left
        outcomes.add(finished)
    assert outcomes == {False, True}


def test_folder_saves_killed_hard_leave_a_whole_library(lumpy, sphere32, tmp_path):
    """SIGKILL at random moments of folder saves over an old library: the folder is always there,
    and loads as one library or the other (the swap is one step where the OS can exchange)."""
    import signal
    import subprocess
    import sys
    import time

    old, new = old_and_new(lumpy, sphere32)
    folder = tmp_path / "lib"
    new.save(tmp_path / "new.vtexlib")
    code = ("import sys, vtex\nlib = vtex.TexelLibrary.load(sys.argv[1])\nprint('ready', flush=True)\n"
            "while True:\n    lib.save(sys.argv[2])\n")
    rng = np.random.default_rng(3)
    for _ in range(8):
        old.save(folder)
        p = subprocess.Popen([sys.executable, "-c", code, str(tmp_path / "new.vtexlib"), str(folder)],
                             stdout=subprocess.PIPE, text=True, cwd=tmp_path)  # not the source folder's vtex
        while p.stdout.readline().strip() != "ready":  # (an editable install may print its rebuild first)
            assert p.poll() is None
        time.sleep(rng.uniform(0, 0.05))
        p.send_signal(signal.SIGKILL)
        p.wait()
        back = vtex.TexelLibrary.load(folder)
        expect = new if back.names() == new.names() else old
        assert back.names() == expect.names() and all(back[n] == expect[n] for n in expect.names())


def test_a_save_killed_between_its_two_renames_is_undone_by_the_next(lumpy, tmp_path):
    """Where folders cannot be exchanged, a kill between the two renames leaves the old library
    hidden beside its name: the next save into that folder puts it back, never deletes it."""
    import subprocess
    import sys

    from vtex import _io

    lib = vtex.TexelLibrary()
    lib.add("a", lumpy)
    lib.save(tmp_path / "kept")
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True,
                          check=True, cwd=tmp_path)
    hidden = tmp_path / f".lib.{int(dead.stdout)}-0123456789ab.tmp.old"
    (tmp_path / "kept").rename(hidden)  # as a killed save leaves it: no folder at its name
    _io._SWEPT.clear()  # the next save comes from a new process (each sweeps a folder once)
    _io.atomic_write(tmp_path / "frame.png", lambda tmp: open(tmp, "wb").write(b"png"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frame.png", "lib"]
    assert vtex.TexelLibrary.load(tmp_path / "lib")["a"] == lumpy

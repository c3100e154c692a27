"""Volume files out and in (vtex.volumes): texels and baked shells as OpenVDB .vdb and
Mitsuba .vol, read back by the other libraries (OpenVDB, tinyvdb, Mitsuba 3), and OpenVDB
files made elsewhere (tests/data/vdb, written by OpenVDB itself: tools/make_vdb_fixtures.py)
read as texels."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

import vtex
from vtex import volumes

DATA = Path(__file__).parent / "data" / "vdb"
BACKENDS = volumes.vdb_backends()
needs_writer = pytest.mark.skipif(not BACKENDS["openvdb"], reason="writing .vdb needs OpenVDB's Python module "
                                  "(apt install python3-openvdb, or VTEX_OPENVDB_PYTHON)")
readers = [pytest.param(b, marks=pytest.mark.skipif(not BACKENDS[b], reason=f"{b} is not installed here"))
           for b in ("openvdb", "tinyvdb")]


@pytest.fixture(scope="module")
def ball():
    """A smooth ball with two albedos (its upper half red), 32^3."""
    f = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.45], 0.3), 32).level(5)
    upper = (np.arange(32) >= 15)[None, None, :, None]
    albedo = np.where(upper, [0.8, 0.1, 0.1], [0.2, 0.6, 0.3]) * np.ones((32, 32, 32, 1))
    return vtex.Texel.from_grid(f["density"], normal=f["normal"], albedo=albedo)


# -- out: .vdb ------------------------------------------------------------------------------------

@needs_writer
@pytest.mark.parametrize("backend", readers)
def test_texel_vdb_round_trip_keeps_the_finest_level(ball, tmp_path, backend):
    """texel -> .vdb -> Texel.from_vdb: the same density at the finest level (float precision)
    and, where OpenVDB reads the vec3 grids back, the same normals and albedo where density > 0."""
    path = ball.save(tmp_path / "ball.vdb")
    if backend == "tinyvdb":
        with pytest.warns(UserWarning, match="not read"):
            back = vtex.Texel.from_vdb(path, backend=backend)
    else:
        back = vtex.Texel.from_vdb(path, backend=backend)
    assert back.resolution == ball.resolution
    a, b = ball.level(ball.levels), back.level(back.levels)
    np.testing.assert_array_equal(a["density"], b["density"])
    if backend == "openvdb":
        filled = a["density"] > 0
        np.testing.assert_allclose(b["normal"][filled], a["normal"][filled], atol=1e-6)
        np.testing.assert_allclose(b["albedo"][filled], a["albedo"][filled], atol=1e-7)
        np.testing.assert_allclose(b["sggx"][filled], a["sggx"][filled], atol=1e-6)


@needs_writer
@pytest.mark.skipif(not BACKENDS["tinyvdb"], reason="tinyvdb is not installed here")
def test_a_vdb_written_by_openvdb_reads_the_same_in_tinyvdb(ball, tmp_path):
    """The independent reader: grid names, voxel counts, values and the world-space box of
    the density grid as tinyvdb (its own OpenVDB codec) reads what vtex wrote through OpenVDB."""
    path = ball.save(tmp_path / "ball.vdb", level=4)
    grids, _ = volumes.read_vdb(path, backend="openvdb")
    tiny, _ = volumes.read_vdb(path, backend="tinyvdb")
    assert sorted(g["name"] for g in grids) == sorted(g["name"] for g in tiny) == ["albedo", "density", "normal",
                                                                                   "sggx_diag", "sggx_offdiag"]
    d = ball.level(4)["density"]
    g, t = (next(x for x in found if x["name"] == "density") for found in (grids, tiny))
    assert g["active"] == t["active"] == np.count_nonzero(d)
    np.testing.assert_array_equal(g["values"], t["values"])
    np.testing.assert_allclose(g["matrix"], t["matrix"], atol=1e-12)
    np.testing.assert_allclose(g["matrix"], [[1 / 16, 0, 0, 0], [0, 1 / 16, 0, 0], [0, 0, 1 / 16, 0],
                                             [1 / 32, 1 / 32, 1 / 32, 1]])
    nz = np.argwhere(d > 0)
    lo, hi = nz.min(0), nz.max(0)  # the active voxels' box in the world: index +- 1/2, times the voxel
    for rec in (g, t):
        box_lo = (np.asarray(rec["origin"]) - 0.5) / 16 + 1 / 32
        box_hi = (np.asarray(rec["origin"]) + np.array(rec["values"].shape) - 0.5) / 16 + 1 / 32
        np.testing.assert_allclose(box_lo, lo / 16)
        np.testing.assert_allclose(box_hi, (hi + 1) / 16)


@needs_writer
def test_openvdb_tools_read_the_file(ball, tmp_path):
    """OpenVDB's own reader (the module, in the Python that has it) sees the grids vtex names
    in its metadata, fog-volume class, and only the non-empty voxels active."""
    path = ball.save(tmp_path / "ball.vdb")
    grids, meta = volumes.read_vdb(path, backend="openvdb")
    assert meta["vtex_holds"] == "density" and "sggx_diag" in meta["vtex_fields"]
    density = next(g for g in grids if g["name"] == "density")
    assert density["class"] == "fog volume"
    assert density["active"] == np.count_nonzero(ball.level(5)["density"])


@needs_writer
def test_a_baked_shell_vdb_lands_where_the_shell_is(ball, tmp_path):
    shell = vtex.Shell([vtex.deform.Trilinear.box([1, 2, 3], [2, 1, 1])], ball, kappa=20)
    grid = shell.bake(resolution=24, holds="isotropic", path=tmp_path / "shell.vdb")
    grids, meta = volumes.read_vdb(tmp_path / "shell.vdb", backend="openvdb")
    assert meta["vtex_holds"] == "isotropic"
    sigma = next(g for g in grids if g["name"] == "sigma_t")
    np.testing.assert_allclose(np.asarray(sigma["matrix"])[3, :3], grid.origin)
    np.testing.assert_allclose(np.diag(sigma["matrix"])[:3], grid.spacing)
    nx, ny, nz = grid.dimensions
    full = np.zeros((nx, ny, nz), np.float32)
    v, o = sigma["values"], np.asarray(sigma["origin"])
    full[o[0]:o[0] + v.shape[0], o[1]:o[1] + v.shape[1], o[2]:o[2] + v.shape[2]] = v
    np.testing.assert_array_equal(full, np.asarray(grid["sigma_t"]).reshape(nz, ny, nx).transpose(2, 1, 0))


# -- out: .vol, read by Mitsuba -------------------------------------------------------------------

def test_texel_vol_files_hold_the_level_and_its_box(ball, tmp_path):
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    written = ball.save(tmp_path / "ball.vol", level=4)
    assert written == tmp_path / "ball.vol"
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["ball.albedo.vol", "ball.sggx.vol", "ball.vol", "ball.xml"]
    f = ball.level(4)
    for name, key, c in (("ball.vol", "density", 1), ("ball.albedo.vol", "albedo", 3), ("ball.sggx.vol", "sggx", 6)):
        grid = np.array(mi.VolumeGrid(str(tmp_path / name)))  # Mitsuba's own reader: (z, y, x[, c])
        grid = grid.reshape(16, 16, 16, c).transpose(2, 1, 0, 3)
        want = f[key].reshape(16, 16, 16, c)
        filled = f["density"] > 0
        np.testing.assert_array_equal(grid[filled], want[filled])
        _, lo, hi = volumes.read_vol(tmp_path / name)
        assert lo.tolist() == [0, 0, 0] and hi.tolist() == [1, 1, 1]
    # the snippet's cube and grids cover that box in Mitsuba's scene
    scene = mi.load_file(str(tmp_path / "ball.xml"))
    box = scene.shapes()[0].bbox()
    np.testing.assert_allclose([list(box.min), list(box.max)], [[0, 0, 0], [1, 1, 1]], atol=1e-6)


def _over_pixels(ours, theirs):
    covered = np.maximum(ours, theirs) > 0.01
    diff = ours.astype(np.float64) - theirs
    return covered, diff


@pytest.mark.slow
def test_mitsuba_renders_the_transmittance_bake_of_fur(tmp_path):
    """The fur torus (gallery/scenes/fur_torus.toml) baked at 256 points a side with the
    camera's extinction and the transmittance filter, written as .vol: Mitsuba's
    transmittance of the file within 0.01 of vtex's alpha on the mean over the covered pixels
    (64x64; measured -0.006, point samples -0.003: docs/interop.md)."""
    pytest.importorskip("mitsuba")
    from vtex.crosscheck import mitsuba_alpha
    from vtex.scenefile import load_scene

    scene, _ = load_scene(Path(__file__).resolve().parent.parent / "gallery" / "scenes" / "fur_torus.toml")
    shell, camera = scene.shells[0], scene.camera
    shell.bake(resolution=256, holds="extinction", eye=camera.eye, filter="transmittance",
               path=tmp_path / "fur.vol")
    alone = vtex.Scene(camera=camera, shells=[shell])
    ours = vtex.render(alone, 64, 64, shading="normal", spp=16, seed=1).aovs["alpha"]
    theirs = mitsuba_alpha(tmp_path / "fur.vol", camera, 64, 64, spp=128, seed=1)
    covered, diff = _over_pixels(ours, theirs)
    print(f"mean signed {diff[covered].mean():+.4f}, mean |.| {np.abs(diff[covered]).mean():.4f} over "
          f"{covered.sum()} pixels")
    assert covered.sum() > 2000
    assert abs(diff[covered].mean()) < 0.01  # noise on the mean: 0.044 / sqrt(2600) = 0.001


@pytest.mark.slow
def test_mitsuba_renders_the_vol_export_of_a_curved_shell(ball, tmp_path):
    """A smooth texel on tricubic cells, baked with the camera's extinction and written as .vol:
    Mitsuba's transmittance of the file (mi.VolumeGrid reads it) against vtex's alpha at 64x64."""
    pytest.importorskip("mitsuba")
    from test_mitsuba import soft_blob
    from vtex.crosscheck import mitsuba_alpha

    g = np.linspace(-0.6, 0.6, 4)
    X, Y = np.meshgrid(g, g, indexing="ij")
    surface = vtex.surfaces.heightfield(0.15 * np.sin(2.2 * X) * np.cos(1.7 * Y), size=1.2)
    shell = vtex.Shell.from_surface(surface, 0.4, soft_blob(), kind="tricubic", kappa=6.0)
    camera = vtex.Camera(eye=(0.9, -2.0, 1.6), target=(0.0, 0.0, 0.15), fov=32)
    shell.bake(resolution=160, holds="extinction", eye=camera.eye, path=tmp_path / "shell.vol")
    ours = vtex.render(vtex.Scene(camera=camera, shells=[shell]), 64, 64, spp=16, seed=1).aovs["alpha"]
    theirs = mitsuba_alpha(tmp_path / "shell.vol", camera, 64, 64, spp=1024, seed=2)
    covered, diff = _over_pixels(ours, theirs)
    assert covered.sum() > 800
    print(f"mean signed {diff[covered].mean():+.4f}, mean |.| {np.abs(diff[covered]).mean():.4f} over "
          f"{covered.sum()} pixels")
    assert abs(diff[covered].mean()) < 0.005
    assert np.abs(diff[covered]).mean() < 0.02  # Mitsuba's noise at 1024 spp: mean |.| <= 0.0125
    assert np.abs(diff[~covered]).max() < 0.02


# -- in: other tools' files -----------------------------------------------------------------------

@pytest.mark.parametrize("backend", readers)
def test_a_fog_box_is_fitted_keeping_its_aspect(backend):
    """8 x 4 x 2 full voxels: an 8^3 texel, the block centred in u, v and resting on w = 0,
    its Cd grid the albedo (where the backend reads vec3 grids)."""
    with pytest.warns(UserWarning) if backend == "tinyvdb" else _no_warning():
        t = vtex.Texel.from_vdb(DATA / "fog_box.vdb", backend=backend)
    d = t.level(3)["density"]
    want = np.zeros((8, 8, 8))
    want[:, 2:6, 0:2] = 1
    np.testing.assert_array_equal(d, want)
    if backend == "openvdb":
        np.testing.assert_allclose(t.level(3)["albedo"][want > 0], [[0.9, 0.2, 0.1]] * 64, atol=1e-7)
    assert t.metadata["source"].endswith("fog_box.vdb") and t.metadata["class"] == "fog volume"


class _no_warning:
    def __enter__(self):
        import warnings
        self._w = warnings.catch_warnings()
        self._w.__enter__()
        warnings.simplefilter("error")

    def __exit__(self, *exc):
        return self._w.__exit__(*exc)


@pytest.mark.parametrize("backend", readers)
def test_densities_above_one_are_scaled_and_said(backend):
    t = vtex.Texel.from_vdb(DATA / "fog_ball.vdb", grid="smoke", backend=backend)
    assert t.metadata["density_divided_by"] == 2.5
    d = t.level(t.levels)["density"]
    assert t.resolution == 16 and abs(d.max() - 1.0) < 1e-6
    # the ball's active box, 12 voxels a side, is scaled by f = 16/12 into the texel: its mass (in
    # file voxels) is kept, the resampling averaging the file's voxel boxes over the texel's
    f = t.metadata["texel_per_world"] * t.metadata["voxel_size"] * t.resolution
    assert abs(f - 16 / 12) < 1e-9
    i = np.arange(16) - 7.5
    inside = np.count_nonzero(i[:, None, None] ** 2 + i[None, :, None] ** 2 + i[None, None, :] ** 2 < 36)
    assert abs(d.sum() / f ** 3 / inside - 1) < 1e-5


@pytest.mark.parametrize("backend", readers)
def test_a_level_set_becomes_coverage(backend):
    """createLevelSetSphere(radius 0.5, voxel 0.1): inside the band the coverage ramps over one
    voxel, so the texel's volume (in file voxels: over f^3, its box of 11 voxels scaled into
    16) is the ball's, 4/3 pi 5^3 voxels, within a few percent."""
    t = vtex.Texel.from_vdb(DATA / "level_set.vdb", grid="surface", backend=backend)
    d = t.level(t.levels)["density"].astype(np.float64)
    assert t.metadata["class"] == "level set"
    f = t.metadata["texel_per_world"] * t.metadata["voxel_size"] * t.resolution
    assert abs(d.sum() / f ** 3 / (4 / 3 * np.pi * 5 ** 3) - 1) < 0.05
    c = np.array(d.shape) // 2
    assert d[c[0], c[1], c[2] - 2] == 1.0 and d[0, 0, 0] == 0.0


@pytest.mark.parametrize("backend", readers)
@pytest.mark.parametrize("name, grid, problem", [
    ("vectors_only.vdb", "density", r"has no float grid to read as density \(it holds velocity \(vec3\)\)"),
    ("fog_ball.vdb", "density", "has no grid named 'density'; its float grids: 'smoke'"),
    ("fog_box.vdb", "Cd", "grid 'Cd' of .* is a vec3 grid"),
    ("sheared.vdb", "density", "non-uniform or sheared transform"),
    ("stretched.vdb", "density", "non-uniform or sheared transform"),
    ("empty.vdb", "density", "is empty: no active voxel"),
])
def test_bad_files_are_refused_naming_the_file_and_the_problem(backend, name, grid, problem):
    with pytest.raises(ValueError, match=problem) as err:
        vtex.Texel.from_vdb(DATA / name, grid=grid, backend=backend)
    assert name in str(err.value)


@pytest.mark.parametrize("backend", readers)
def test_truncated_and_foreign_files_are_refused(backend, tmp_path):
    data = (DATA / "fog_ball.vdb").read_bytes()
    (tmp_path / "cut.vdb").write_bytes(data[:len(data) // 2])
    with pytest.raises(ValueError, match="cut.vdb"):
        vtex.Texel.from_vdb(tmp_path / "cut.vdb", grid="smoke", backend=backend)
    (tmp_path / "text.vdb").write_text("not a volume")
    with pytest.raises(ValueError, match="text.vdb is not an OpenVDB file"):
        vtex.Texel.from_vdb(tmp_path / "text.vdb", backend=backend)
    with pytest.raises(ValueError, match="missing.vdb does not exist"):
        vtex.Texel.from_vdb(tmp_path / "missing.vdb", backend=backend)


def test_a_failed_export_leaves_nothing(ball, tmp_path, monkeypatch):
    """An export that fails half-way (here: OpenVDB's writer raising) leaves no file, not even
    a temporary one; a bad extension or level is refused before any work."""
    def broken(*args, **kw):
        raise RuntimeError("disk full")
    monkeypatch.setattr(volumes, "_openvdb_bridge", type("M", (), {"module": staticmethod(lambda: None),
                                                                  "write": broken, "pack": broken}))
    monkeypatch.setattr(volumes, "_bridge_python", lambda: "python-that-fails")
    with pytest.raises(Exception):
        ball.save(tmp_path / "ball.vdb")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="unknown texel file type '.vdbx'"):
        ball.save(tmp_path / "ball.vdbx")
    with pytest.raises(ValueError, match="level must be"):
        ball.save(tmp_path / "ball.vol", level=9)
    assert list(tmp_path.iterdir()) == []


def test_no_openvdb_is_a_clear_error(ball, tmp_path, monkeypatch):
    monkeypatch.setattr(volumes._openvdb_bridge, "module", lambda: None)
    monkeypatch.setattr(volumes, "_bridge_python", lambda: None)
    with pytest.raises(ImportError, match="apt install python3-openvdb"):
        ball.save(tmp_path / "ball.vdb")
    assert list(tmp_path.iterdir()) == []


def test_cli_convert_and_voxelize_take_vdb(tmp_path):
    out = subprocess.run(["vtex", "convert", str(DATA / "fog_box.vdb"), str(tmp_path / "box.vtex")],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    t = vtex.Texel.load(tmp_path / "box.vtex")
    assert t.resolution == 8 and float(t.density[0]) == 0.125
    out = subprocess.run(["vtex", "voxelize", str(DATA / "level_set.vdb"), "-o", str(tmp_path / "ls.vtex"),
                          "--grid", "surface", "--resolution", "32"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert vtex.Texel.load(tmp_path / "ls.vtex").resolution == 32
    out = subprocess.run(["vtex", "convert", str(tmp_path / "box.vtex"), str(tmp_path / "box.vol")],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "box.xml").exists()
    out = subprocess.run(["vtex", "convert", str(tmp_path / "box.vtex"), str(tmp_path / "box.ply")],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    import trimesh
    mesh = trimesh.load(tmp_path / "box.ply", process=False)
    np.testing.assert_allclose(mesh.bounds, [[0, 0.25, 0], [1, 0.75, 0.25]], atol=1 / 16)  # the block's surface
    bad = subprocess.run(["vtex", "convert", str(tmp_path / "box.vtex"), str(tmp_path / "box.xyz")],
                         capture_output=True, text=True)
    assert bad.returncode != 0 and ".xyz" in bad.stderr and not (tmp_path / "box.xyz").exists()


@pytest.mark.parametrize("backend", readers)
def test_a_resampled_grid_says_where_it_came_from(backend):
    """The fog box at 16^3 (f = 2 texel voxels per file voxel): the texel cube's corner and scale
    in the file's world (its 8 x 4 x 2 voxels of 0.5 from index (3, -2, 5), translation
    (1, 2, 3)), and, where OpenVDB reads the Cd grid, its colour kept to the block's edges."""
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tinyvdb's note that it cannot read the Cd grid
        t = vtex.Texel.from_vdb(DATA / "fog_box.vdb", resolution=16, backend=backend)
    assert t.metadata["placement"] == "active box fitted, aspect kept"
    assert t.metadata["texel_per_world"] == pytest.approx(0.25)  # the cube spans 4 world units, 8 file voxels
    np.testing.assert_allclose(t.metadata["world_offset"], [2.25, -0.25, 5.25], atol=1e-6)
    d = t.level(4)["density"]
    assert abs(d.sum() / 8 - 64) < 1e-3  # the file's 64 full voxels, each 2^3 texel voxels
    if backend == "openvdb":
        filled = d > 0.01
        np.testing.assert_allclose(t.level(4)["albedo"][filled], np.broadcast_to([0.9, 0.2, 0.1], (filled.sum(), 3)),
                                   atol=1e-5)


def test_a_vol_export_that_fails_part_way_leaves_no_file(ball, tmp_path, monkeypatch):
    calls = []
    real = volumes.atomic_write

    def failing(path, write, suffix=""):
        calls.append(path)
        if len(calls) == 3:
            raise OSError(28, "No space left on device")
        real(path, write, suffix)
    monkeypatch.setattr(volumes, "atomic_write", failing)
    with pytest.raises(OSError, match="No space left"):
        ball.save(tmp_path / "ball.vol")
    assert list(tmp_path.iterdir()) == []

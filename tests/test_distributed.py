"""vtex.distributed on real clusters started here: a LocalCluster of 2 worker processes, and a
``dask scheduler`` with 2 ``dask worker`` processes on loopback (subprocesses, torn down at the
end). The oracle is :func:`vtex.render` in this process: every frame and tiled still must equal
it bit for bit (RGBA and every AOV)."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import vtex
from vtex.scenefile import SceneFileError, load_scene

distributed = pytest.importorskip("distributed")
from vtex.distributed import FarmError, render_frames, tile_windows  # noqa: E402

SIZE = (56, 40)
FRAMES = range(0, 6)
SCENE = """\
# A texel file and a mesh file to ship, wind (frames differ), cached volume shadows (built per
# frame on the worker, for the whole frame whatever the tile) and adaptive samples (which read
# the pixels just outside a tile).
[render]
size = [56, 40]
background = [0.5, 0.6, 0.8]
spp = 4
refine = 0.05
volume_shadows = "cache"
shading = "ellipsoid"

[animation]
fps = 6
frames = [0, 6]

[camera]
eye = [0.0, -2.6, 1.4]
target = [0.0, 0.0, 0.1]
fov = 40

[[lights]]
type = "directional"
direction = [0.4, 0.5, -1.0]

[texels.blob]
file = "blob.vtex"

[[shells]]
surface = { type = "heightfield", size = 2.0, cells = [6, 6], amplitude = 0.2, frequency = [0.7, 0.5] }
height = 0.35
texels = ["blob"]
kind = "trilinear"
wind = { direction = [1.0, 0.0, 0.0], strength = 0.6, gust = 0.5, frequency = 0.7, wavelength = 1.5 }

[[meshes]]
file = "pebble.ply"
center = [0.6, 0.3, 0.2]
size = 0.5
"""


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    folder = tmp_path_factory.mktemp("farm")
    blob = vtex.implicit.union(vtex.implicit.sphere([0.5, 0.5, 0.35], 0.3), vtex.implicit.sphere([0.3, 0.6, 0.6], 0.2))
    vtex.Texel.from_implicit(blob, 16).save(folder / "blob.vtex")
    (folder / "pebble.ply").write_bytes(vtex.examples.data_path("pebble.ply").read_bytes())
    path = folder / "farm.toml"
    path.write_text(SCENE)
    return path


@pytest.fixture(scope="module")
def reference(scene_file):
    """Frame k rendered by vtex.render in this process, and the still (the scene as built)."""
    scene, options = load_scene(scene_file)
    frames = {k: vtex.render(scene.at(k / options["fps"]), *SIZE, threads=2, **options["render"]) for k in FRAMES}
    frames[None] = vtex.render(scene, *SIZE, threads=2, **options["render"])
    return frames


def same(a: vtex.Image, b: vtex.Image) -> bool:
    """Bit for bit: RGBA, every AOV, the premultiplied colour and the camera's matrices."""
    return (np.array_equal(a.rgba, b.rgba) and a.aovs.keys() == b.aovs.keys()
            and all(np.array_equal(a.aovs[k], b.aovs[k]) for k in a.aovs)
            and (a.content is None) == (b.content is None)
            and (a.content is None or np.array_equal(a.content, b.content))
            and np.array_equal(a.world_to_ndc, b.world_to_ndc) and a.film == b.film)


@pytest.fixture(scope="module")
def local_cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=":0") as cluster, distributed.Client(cluster) as client:
        yield client


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cli_cluster():
    """``dask scheduler`` and two ``dask worker`` processes on loopback, as a user starts them."""
    dask = Path(sys.executable).with_name("dask")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    procs = [subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--dashboard-address", ":0"], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    try:
        for _ in range(2):
            procs.append(subprocess.Popen([str(dask), "worker", address, "--nthreads", "1", "--nworkers", "1",
                                           "--dashboard-address", ":0"], env=env, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL))
        client = distributed.Client(address, timeout=60)
        client.wait_for_workers(2, timeout=120)
        yield client
        client.shutdown()  # the scheduler closes its workers: quicker than a signal to each nanny
    finally:
        for p in reversed(procs):
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture(params=["LocalCluster", "dask scheduler + dask worker"])
def client(request):
    return request.getfixturevalue("local_cluster" if request.param == "LocalCluster" else "cli_cluster")


def test_tile_windows_cover_the_frame_once():
    for size, tiles in [((56, 40), (4, 4)), ((57, 41), (3, 5)), ((7, 3), (7, 3)), ((100, 1), (1, 1))]:
        cover = np.zeros(size[::-1], int)
        for x0, y0, x1, y1 in tile_windows(size, tiles):
            assert x1 > x0 and y1 > y0
            cover[y0:y1, x0:x1] += 1
        assert (cover == 1).all(), (size, tiles)
    assert len(tile_windows((56, 40), "4x2")) == 8
    with pytest.raises(ValueError, match="tiles' columns"):
        tile_windows((4, 4), (5, 1))
    with pytest.raises(ValueError, match="COLUMNSxROWS"):
        tile_windows((4, 4), "4by4")


def test_frames_and_tiles_equal_one_process(client, scene_file, reference):
    """Frames as whole tasks, frames split 2x2, and the still as 1, 4 and 16 tiles (uneven: 56
    and 40 do not divide by 3)."""
    for tiles in (None, (2, 2)):
        images = render_frames(scene_file, FRAMES, client=client, tiles=tiles, progress=False)
        assert len(images) == len(FRAMES)
        for k, image in zip(FRAMES, images):
            assert same(image, reference[k]), (k, tiles)
    scene, options = load_scene(scene_file)  # a built Scene is shipped as itself
    settings = vtex.RenderSettings(**options["render"])
    for tiles in ((1, 1), (2, 2), (4, 4), (3, 3)):
        (still,) = render_frames(scene, None, SIZE, client=client, tiles=tiles, settings=settings, progress=False)
        assert same(still, reference[None]), tiles
        assert still.metadata["tiles"] == tiles[0] * tiles[1]


def test_the_scene_is_shipped_and_built_once_per_worker(local_cluster, scene_file):
    before = local_cluster.run(lambda: dict(__import__("vtex.distributed").distributed._BUILDS))
    render_frames(scene_file, FRAMES, client=local_cluster, tiles=(2, 1), progress=False)
    after = local_cluster.run(lambda: dict(__import__("vtex.distributed").distributed._BUILDS))
    builds = [after[w]["scenes"] - before.get(w, {"scenes": 0})["scenes"] for w in after]
    assert sum(builds) <= len(after) and max(builds) <= 1, builds  # each worker at most once for 12 tasks
    # The frame's packed core is shared by that frame's tiles on a worker: at most a build per tile.
    frames = [after[w]["frames"] - before.get(w, {"frames": 0})["frames"] for w in after]
    assert sum(frames) <= 2 * len(FRAMES)


def test_a_killed_worker_does_not_lose_frames(client, scene_file, tmp_path):
    """SIGKILL one worker once the first frame is written: its tasks go to the other worker (the
    nanny restarts it), and every frame is still right. A size no other test renders, so no
    worker holds these frames packed and the job lasts past the kill."""
    pids = client.run(os.getpid)
    victim = sorted(pids.values())[0]
    out = tmp_path / "f.exr"
    size = (64, 48)
    state = {}

    def kill_after_first_frame():
        try:
            deadline = time.time() + 120
            while time.time() < deadline and not list(tmp_path.glob("f_*.exr")):
                time.sleep(0.01)
            os.kill(victim, signal.SIGKILL)
            state["killed"] = time.time()
        except Exception as exc:  # reported by the assertion below
            state["error"] = repr(exc)

    frames = range(0, 12)  # enough that the victim holds tasks when killed
    killer = threading.Thread(target=kill_after_first_frame, daemon=True)
    killer.start()
    paths = render_frames(scene_file, frames, size, client=client, output=out, progress=False)
    done = time.time()
    killer.join(timeout=130)
    assert "killed" in state, f"the worker was not killed: {state.get('error', 'no frame file appeared')}"
    scene, options = load_scene(scene_file)
    for k, p in zip(frames, paths):
        ref = vtex.render(scene.at(k / options["fps"]), *size, threads=2, **options["render"])
        assert same(vtex.Image.load(p), vtex.Image.load(ref.save(tmp_path / f"ref_{k}.exr"))), k
    client.wait_for_workers(2, timeout=120)  # the nanny's new worker, for the tests after this one
    assert state["killed"] <= done + 5  # the kill came while the job ran (or as it ended), not long after


def test_a_missing_texel_file_is_refused_before_any_task(client, scene_file, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(SCENE.replace('file = "blob.vtex"', 'file = "gone.vtex"'))
    (tmp_path / "pebble.ply").write_bytes(vtex.examples.data_path("pebble.ply").read_bytes())
    tasks = lambda: client.run_on_scheduler(lambda dask_scheduler: len(dask_scheduler.tasks))
    before = tasks()
    with pytest.raises(SceneFileError, match=r"gone\.vtex does not exist"):
        render_frames(bad, FRAMES, client=client, progress=False)
    assert tasks() == before

    class NoClient:  # any use of the client fails the test: the refusal came before it
        def __getattr__(self, name):
            raise AssertionError(f"client.{name} used before the scene was checked")

    with pytest.raises(SceneFileError):
        render_frames(bad, FRAMES, client=NoClient(), progress=False)


def test_a_worker_exception_names_its_frame(local_cluster, scene_file, reference):
    """Frame 2 fails on every worker (an error injected there): one FarmError names it, its
    tile and the workers' errors, and the other frames come back right."""

    def inject():
        import vtex.distributed as farm

        if not hasattr(farm, "_real_worker_frame"):
            farm._real_worker_frame = farm._worker_frame

        def failing(bundle, frame, *rest):
            if frame == 2:
                raise RuntimeError("injected failure of frame 2")
            return farm._real_worker_frame(bundle, frame, *rest)

        farm._worker_frame = failing

    def heal():
        import vtex.distributed as farm

        farm._worker_frame = farm._real_worker_frame

    local_cluster.run(inject)
    try:
        with pytest.raises(FarmError) as caught:
            render_frames(scene_file, FRAMES, client=local_cluster, tiles=(2, 1), progress=False)
    finally:
        local_cluster.run(heal)
    message = str(caught.value)
    assert "frame 2, tile 1 of 2" in message and "frame 2, tile 2 of 2" in message
    assert message.count("RuntimeError: injected failure of frame 2") == 4  # each tile, tried twice
    assert re.search(r"on worker tcp://127\.0\.0\.1:\d+", message)
    assert "5 other frame(s) rendered" in message
    assert {(k, t) for k, t, _ in caught.value.failures} == {(2, 0), (2, 1)}


def test_frames_are_written_as_they_finish(local_cluster, scene_file, reference, tmp_path):
    paths = render_frames(scene_file, FRAMES, client=local_cluster, output=tmp_path / "shot_###.png", progress=False)
    assert [p.name for p in paths] == [f"shot_{k:03d}.png" for k in FRAMES]
    for k, p in zip(FRAMES, paths):
        assert np.array_equal(vtex.Image.load(p).to_srgba8(), vtex.Image.load(reference[k].save(tmp_path / "r.png"))
                              .to_srgba8())
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left


def _vtex(*args, **kw):
    return subprocess.run([str(Path(sys.executable).with_name("vtex")), *args], capture_output=True, text=True,
                          timeout=600, **kw)


@pytest.mark.slow
def test_cli_resume_renders_only_the_missing_frames(scene_file, reference, tmp_path):
    """`vtex render --workers 2` interrupted (SIGINT once two frames are written), then
    `--resume`: the frames written are kept as they are (same bytes, same times), a truncated
    one and the missing ones are rendered, and all equal one process's."""
    out = tmp_path / "wind.png"
    args = [str(scene_file), "-o", str(out), "--frames", "0:6", "--workers", "2"]
    run = subprocess.Popen([str(Path(sys.executable).with_name("vtex")), "render", *args, "--tiles", "1x2"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 300
    while time.time() < deadline and len(list(tmp_path.glob("wind_*.png"))) < 2 and run.poll() is None:
        time.sleep(0.05)
    run.send_signal(signal.SIGINT)
    run.communicate(timeout=120)
    written = sorted(tmp_path.glob("wind_*.png"))
    assert 2 <= len(written) < 6 or run.returncode == 0
    if len(written) == 6:  # it finished before the signal: take frames away by hand
        written[-1].unlink()
        written = written[:-1]
    # A frame cut short (as a copy that stopped would leave it) is not complete: rendered again.
    cut = written[-1]
    cut.write_bytes(cut.read_bytes()[:100])
    kept = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in written[:-1]}
    again = _vtex("render", *args, "--resume")
    assert again.returncode == 0, again.stderr
    assert f"resume: {len(kept)} of 6 frames already written; rendering {6 - len(kept)}" in again.stdout
    for name, (data, mtime) in kept.items():
        assert (tmp_path / name).read_bytes() == data and (tmp_path / name).stat().st_mtime_ns == mtime
    for k in FRAMES:
        got = vtex.Image.load(tmp_path / f"wind_{k:04d}.png").to_srgba8()
        assert np.array_equal(got, vtex.Image.load(reference[k].save(tmp_path / "ref.png")).to_srgba8()), k


@pytest.mark.slow
def test_cli_renders_on_an_existing_scheduler(cli_cluster, scene_file, reference, tmp_path):
    address = cli_cluster.scheduler.address
    out = tmp_path / "still.exr"
    run = _vtex("render", str(scene_file), "-o", str(out), "--frames", "0:2", "--scheduler", address,
                "--tiles", "2x2")
    assert run.returncode == 0, run.stderr
    assert "2 frames" in run.stdout
    for k in (0, 1):
        assert same(vtex.Image.load(tmp_path / f"still_{k:04d}.exr"),
                    vtex.Image.load(reference[k].save(tmp_path / "r.exr")))
    bad = _vtex("render", str(scene_file), "-o", str(out), "--tiles", "0x2", "--scheduler", address)
    assert bad.returncode == 2 and "tiles must be COLUMNSxROWS, each at least 1" in bad.stderr
    big = _vtex("render", str(scene_file), "-o", str(out), "--tiles", "57x1", "--scheduler", address)
    assert big.returncode == 2 and "tiles' columns must be" in big.stderr, big.stderr

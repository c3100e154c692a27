"""Render farms: the frames of a scene, or tiles of its frames, rendered on a Dask cluster.

The unit of work is a tile: a pixel window of one frame (a whole frame when `tiles` is not
given). Each tile is rendered by :func:`vtex.render`'s own loop over the window's pixels, with
the frame's global pixel coordinates and jitter, so a frame put together from tiles rendered on
any number of workers is bit for bit the frame :func:`vtex.render` makes in one process (RGBA
and every AOV; the metadata's timings aside).

How a job runs:

- The client checks everything first (the scene file and every file it names, the settings,
  the size, the tiles, the output paths), before any task is submitted.
- The scene is shipped once to each worker: a scene file as its checked tables plus the bytes
  of the texel, library and mesh files it names (keyed by their content hash), a
  :class:`~vtex.Scene` as itself, both broadcast with ``Client.scatter``. Each worker builds it
  once and keeps it for every task of the job (and its packed frame for the other tiles of
  that frame).
- Tiles come back to the client as they finish and are put into their frame; a frame is
  written (atomically, through a temporary file) as soon as its last tile arrives, so a
  stopped job keeps every frame it finished, and ``resume=True`` skips them.
- A task that fails (an exception, or its worker killed) is tried once more on another worker;
  if it fails again it is reported, naming its frame, its tile and each worker's error, once
  the other frames are done: :class:`FarmError`.

Dask is an optional extra: ``pip install 'vtex[distributed]'``.
"""

from __future__ import annotations

import hashlib
import logging
import os
import pickle
import tempfile
import threading
import traceback
import uuid
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import _core
from ._checks import as_int
from ._io import check_writable, frame_path
from .image import frame_complete
from .render import assemble, render_window, warn_stuck
from .scene import Scene
from .settings import RenderSettings, check_size

__all__ = ["render_frames", "connect", "tile_windows", "worker_environ", "FarmError"]


class FarmError(RuntimeError):
    """Tiles of a render job failed twice (on two workers where there were two).

    The frames not named were rendered (and written).

    Parameters
    ----------
    message : str
        Each failed frame and tile, with the workers' errors.
    failures : list of tuple
        ``(frame, tile, message)`` per failed tile: the frame number (None for a still), the
        tile's index and the workers' errors; kept as ``failures``.
    """

    def __init__(self, message: str, failures: list):
        super().__init__(message)
        self.failures = failures


class _TaskFailure(Exception):
    """A tile's error as the worker saw it: its worker's address and the traceback as text (the
    original exception's class need not unpickle on the client)."""

    def __init__(self, worker: str, text: str):
        super().__init__(worker, text)
        self.worker, self.text = worker, text

    def __str__(self) -> str:
        return f"on worker {self.worker}: {self.text}"


def tile_windows(size, tiles) -> list[tuple[int, int, int, int]]:
    """Split a frame of `size` ``(w, h)`` into `tiles` ``(columns, rows)`` pixel windows.

    Parameters
    ----------
    size : tuple of int
        The frame's ``(width, height)``.
    tiles : tuple of int
        ``(columns, rows)``; each at least 1 and at most the frame's pixels that way.

    Returns
    -------
    list of tuple of int
        ``(x0, y0, x1, y1)`` per tile, row by row from the top left; they cover the frame once.

    Examples
    --------
    >>> from vtex.distributed import tile_windows
    >>> tile_windows((10, 4), (3, 2))
    [(0, 0, 3, 2), (3, 0, 7, 2), (7, 0, 10, 2), (0, 2, 3, 4), (3, 2, 7, 4), (7, 2, 10, 4)]
    """
    width, height = size
    cols, rows = _tiles(tiles, size)
    xs = [round(i * width / cols) for i in range(cols + 1)]
    ys = [round(j * height / rows) for j in range(rows + 1)]
    return [(xs[i], ys[j], xs[i + 1], ys[j + 1]) for j in range(rows) for i in range(cols)]


def _tiles(tiles, size) -> tuple[int, int]:
    if tiles is None:
        return 1, 1
    if isinstance(tiles, str):
        parts = tiles.lower().split("x")
        if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
            raise ValueError(f"tiles must be COLUMNSxROWS (like 4x4), got {tiles!r}")
        tiles = tuple(int(p) for p in parts)
    try:
        cols, rows = tiles
    except (TypeError, ValueError):
        raise ValueError(f"tiles must be (columns, rows), got {tiles!r}") from None
    cols = as_int(cols, "tiles' columns", 1, size[0])
    rows = as_int(rows, "tiles' rows", 1, size[1])
    return cols, rows


# -- what a worker keeps between tasks ---------------------------------------------------------

_LOCK = threading.Lock()
_SCENES: OrderedDict = OrderedDict()  # job key -> built Scene (the last few jobs)
_FRAMES: OrderedDict = OrderedDict()  # (job key, frame, fps, size, settings) -> (scene at that time, packed core)
_BUILDS = {"scenes": 0, "frames": 0}  # how often this worker built each (tests read it)
_KEEP_SCENES, _KEEP_FRAMES = 2, 2


@dataclass
class _Bundle:
    """What is shipped to each worker once: a scene file's checked tables and the files they
    name (``files``: path on the client -> bytes), or a built Scene."""

    key: str
    checked: object = None
    files: dict | None = None
    scene: Scene | None = None


def _worker_scene(bundle: _Bundle) -> Scene:
    with _LOCK:
        if bundle.key in _SCENES:
            _SCENES.move_to_end(bundle.key)
            return _SCENES[bundle.key]
        if bundle.scene is not None:
            scene = bundle.scene
        else:
            from .scenefile import build

            folder = Path(tempfile.gettempdir()) / f"vtex-farm-{bundle.key[:20]}"
            folder.mkdir(parents=True, exist_ok=True)
            local = {}
            for i, (name, data) in enumerate(sorted(bundle.files.items())):
                p = folder / f"{i}-{Path(name).name}"
                if not p.exists() or p.stat().st_size != len(data):
                    tmp = p.with_name(f".{p.name}.{uuid.uuid4().hex}")
                    tmp.write_bytes(data)
                    os.replace(tmp, p)
                local[name] = p
            scene, _ = build(_with_paths(bundle.checked, local))
        _BUILDS["scenes"] += 1
        _SCENES[bundle.key] = scene
        while len(_SCENES) > _KEEP_SCENES:
            _SCENES.popitem(last=False)
        return scene


def _worker_frame(bundle: _Bundle, frame, fps, size, settings: RenderSettings, threads: int):
    """The frame's scene and its packed core (with its volume-shadow cache built), shared by
    the tiles of that frame this worker renders."""
    from ._pack import pack

    key = (bundle.key, frame, fps, size, settings)
    scene = _worker_scene(bundle)
    with _LOCK:
        if key in _FRAMES:
            _FRAMES.move_to_end(key)
            return _FRAMES[key]
        posed = scene if frame is None else scene.at(frame / fps)
        core = pack(posed, settings)
        if settings.volume_shadows == "cache":
            _core.build_shadows(core, size[0], size[1], threads)
        _BUILDS["frames"] += 1
        _FRAMES[key] = (posed, core)
        while len(_FRAMES) > _KEEP_FRAMES:
            _FRAMES.popitem(last=False)
        return posed, core


def _render_tile(bundle: _Bundle, frame, fps, size, settings: RenderSettings, window, threads: int) -> dict:
    """One task: the buffers of one window of one frame, and what the client needs to make
    the frame's Image of them."""
    try:
        posed, core = _worker_frame(bundle, frame, fps, size, settings, threads)
        rgba, aov, seconds = render_window(core, settings, size, window, threads, build_shadows=False)
        return {"rgba": rgba, "aov": aov, "seconds": seconds, "camera": posed.camera,
                "background": tuple(posed.background)}
    except Exception as exc:
        try:
            from distributed import get_worker

            where = get_worker().address
        except Exception:  # run outside a worker (tests call it directly)
            where = "(no worker)"
        text = "".join(traceback.format_exception_only(type(exc), exc)).strip()
        last = traceback.extract_tb(exc.__traceback__)[-1:]
        at = f" (at {Path(last[0].filename).name}:{last[0].lineno})" if last else ""
        raise _TaskFailure(where, text + at) from None


def _with_paths(value, local: dict):
    """`value` (checked tables) with every Path the client named replaced by the worker's copy."""
    if isinstance(value, Path):
        return local.get(str(value), value)
    if isinstance(value, dict):
        return {k: _with_paths(v, local) for k, v in value.items()}
    if isinstance(value, list):
        return [_with_paths(v, local) for v in value]
    if isinstance(value, tuple):
        items = [_with_paths(v, local) for v in value]
        return type(value)(*items) if hasattr(value, "_fields") else tuple(items)
    return value


def _paths(value) -> list[Path]:
    """Every Path in checked tables: the files a scene file names."""
    if isinstance(value, Path):
        return [value]
    if isinstance(value, dict):
        value = list(value.values())
    if isinstance(value, (list, tuple)):
        return [p for v in value for p in _paths(v)]
    return []


# -- the client's side ---------------------------------------------------------------------------

def _bundle(scene):
    """``(bundle, options)`` for a Scene, a scene file's path or a CheckedScene (options: the
    scene file's size, fps, frames and render options; empty for a Scene)."""
    from .scenefile import CheckedScene, check

    if isinstance(scene, Scene):
        return _Bundle(key=uuid.uuid4().hex, scene=scene), {}
    if isinstance(scene, (str, os.PathLike)):
        scene = check(scene)  # every key and file checked here, before anything is shipped
    if not isinstance(scene, CheckedScene):
        raise TypeError(f"scene must be a vtex.Scene, a scene file's path or a vtex.scenefile.CheckedScene, got "
                        f"{type(scene).__name__}")
    tables = scene._replace(src=None)
    files = {str(p): p.read_bytes() for p in dict.fromkeys(_paths(tables))}
    digest = hashlib.sha256("\n".join(scene.src.lines).encode())
    for name in sorted(files):
        digest.update(name.encode())
        digest.update(hashlib.sha256(files[name]).digest())
    digest.update(pickle.dumps(tables))  # overrides applied to the tables (the CLI's --folds)
    return _Bundle(key=digest.hexdigest(), checked=scene, files=files), scene.options


def _dask():
    """The ``distributed`` package, or an ImportError saying how to install it."""
    try:
        import distributed
    except ImportError:
        raise ImportError("rendering on a Dask cluster needs the distributed package: pip install "
                          "'vtex[distributed]'") from None
    return distributed


def connect(address: str, timeout: float = 30):
    """A client of the running Dask scheduler at `address`.

    Parameters
    ----------
    address : str
        The scheduler's address, ``tcp://HOST:8786`` (as ``dask scheduler`` prints it).
    timeout : float, default 30
        Seconds to wait for it.

    Returns
    -------
    distributed.Client
        Connected; the caller closes it.

    Raises
    ------
    ValueError
        When no scheduler answers there in time.
    """
    dask = _dask()
    try:
        return dask.Client(address, timeout=timeout)
    except (OSError, TimeoutError) as exc:
        raise ValueError(f"no Dask scheduler answered at {address!r} within {timeout:g} s ({exc}); start one "
                         "with `dask scheduler` (it prints its address) or check the address") from None


def _client(client, workers):
    """``(client, owned)``: the given client, else the current one, else a LocalCluster of
    `workers` processes (one thread each) that the caller closes."""
    if client is not None:
        return client, None
    dask = _dask()
    Client, LocalCluster, get_client = dask.Client, dask.LocalCluster, dask.get_client

    if workers is None:
        try:
            return get_client(), None
        except ValueError:  # no client in this process
            workers = os.cpu_count() or 1
    with _dask_config().set({"distributed.nanny.pre-spawn-environ": worker_environ()}):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                               silence_logs=logging.ERROR)
    return Client(cluster), cluster


def _dask_config():
    """``dask.config`` (the distributed extra installs dask)."""
    _dask()
    import dask.config

    return dask.config


def worker_environ() -> dict:
    """The environment Dask's nannies give worker processes, less ``MALLOC_TRIM_THRESHOLD_``.

    Dask sets it (to 65536) so that pandas workers hand freed memory back to the system; it also
    turns off glibc's adaptive mmap threshold, so every large buffer a frame's packing makes is
    mapped and unmapped again, page by page: 12 wind frames at 160x96 on 2 workers took 56 s with
    it and 48 s without. The LocalCluster vtex starts goes without it;
    for workers you start, see docs/distributed.md.

    Returns
    -------
    dict
        The ``distributed.nanny.pre-spawn-environ`` setting to start workers with.
    """
    environ = dict(_dask_config().get("distributed.nanny.pre-spawn-environ", default={}) or {})
    environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    return environ


def _dashboard(client) -> str | None:
    try:
        if "dashboard" not in client.scheduler_info().get("services", {}):
            return None
        return client.dashboard_link
    except Exception:  # no dashboard (bokeh not installed), or a scheduler that does not say
        return None


def render_frames(scene, frames=None, size=None, *, client=None, workers=None, tiles=None, output=None,
                  resume: bool = False, fps=None, threads: int = 1, settings: RenderSettings | None = None,
                  progress: bool = True, **render_options) -> list:
    """Render frames of a scene, or tiles of them, on a Dask cluster.

    Each frame is bit for bit what ``vtex.render(scene.at(k / fps), w, h, settings)`` makes in
    one process, whatever the tiles and the workers (see the module's notes for how a job runs).

    Parameters
    ----------
    scene : Scene, str, os.PathLike or vtex.scenefile.CheckedScene
        A built scene, or a scene file (its files are shipped to the workers with it).
    frames : iterable of int, optional
        Frame numbers, rendered at time ``k / fps`` (``range(0, 480)``). None (the default): one
        still of the scene as it is, or a scene file's ``[animation] frames`` where it has them.
    size : tuple of int, optional
        ``(width, height)``; default: the scene file's, else 512x512.
    client : distributed.Client, optional
        The cluster to run on. Default: the current client (``distributed.get_client()``) when
        there is one, else a LocalCluster on this machine, closed at the end.
    workers : int, optional
        With no `client`: start a LocalCluster of that many worker processes (one thread each)
        even when a current client exists. Default: the current client, else one per core.
    tiles : tuple of int or str, optional
        ``(columns, rows)`` or ``"4x4"``: split each frame into that many tasks (for stills too
        big or slow for one worker). Default: one task per frame.
    output : str or os.PathLike, optional
        Write the frames there as they finish (``.png`` or ``.exr``): a still to that path, a
        sequence to ``OUT_0000.png``, ... or, where the name holds ``#``, in their place
        (``shot_####.exr``). Default: return the Images.
    resume : bool, default False
        With `output`: skip frames whose file exists and reads whole.
    fps : float, optional
        Frames per second of the sequence's time (default: the scene file's, else 24).
    threads : int, default 1
        Render threads of each task (the cluster's parallelism is its tasks).
    settings : RenderSettings, optional
        How to render; default: the scene file's ``[render]`` (antialiased where it says
        nothing), else ``RenderSettings()``.
    progress : bool, default True
        One bar for the job (tiles or frames done out of all, with its ETA); the cluster's
        dashboard address is printed when it has one.
    **render_options
        Any of :class:`vtex.RenderSettings`' options by name, in place of `settings`' own.

    Returns
    -------
    list
        Per frame, in order: its :class:`~vtex.Image`, or with `output` the path written (frames
        skipped by `resume` included).

    Raises
    ------
    FarmError
        When tiles failed twice; the other frames were rendered (and written) first.

    Examples
    --------
    >>> import vtex
    >>> from distributed import Client, LocalCluster
    >>> from vtex.distributed import render_frames
    >>> tex = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.4), 16)
    >>> scene = vtex.Scene(camera=vtex.Camera(eye=(0.5, -2, 0.5), target=(0.5, 0.5, 0.5)),
    ...                    shells=[vtex.Shell.from_cells(vtex.deform.Twist(1.0), tex)],
    ...                    lights=[vtex.DirectionalLight()])
    >>> with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=":0") as cluster, \\
    ...         Client(cluster) as client:
    ...     (still,) = render_frames(scene, None, (32, 24), client=client, tiles=(2, 2), progress=False)
    >>> bool((still.rgba == vtex.render(scene, 32, 24).rgba).all())
    True
    """
    # Everything checked before a cluster is started or a task submitted.
    bundle, options = _bundle(scene)
    width, height = check_size(*(size or options.get("size", (512, 512))))
    if settings is None:
        settings = RenderSettings(**options.get("render", {}))
    settings = RenderSettings.of(settings, **render_options)
    fps = float(options.get("fps", 24.0) if fps is None else fps)
    if not np.isfinite(fps) or fps <= 0:
        raise ValueError(f"fps must be a positive number, got {fps}")
    if frames is None and "frames" in options:
        frames = range(*options["frames"])
    numbers = [None] if frames is None else [as_int(k, "frames", 0, 1 << 30) for k in frames]
    if not numbers:
        raise ValueError("frames is empty: give frame numbers (range(0, 480)), or None for one still")
    if len(set(numbers)) != len(numbers):
        raise ValueError("frames holds a frame number twice")
    windows = tile_windows((width, height), tiles)
    threads = as_int(threads, "threads", 1, 1024)
    workers = None if workers is None else as_int(workers, "workers", 1, 4096)
    paths = None
    if output is not None:
        output = Path(output)
        if output.suffix.lower() not in (".png", ".exr"):
            raise ValueError(f"output must end in .png or .exr, got {output}")
        paths = [output if k is None else frame_path(output, k) for k in numbers]
        for p in paths:
            check_writable(p)
    todo = [i for i in range(len(numbers)) if not (resume and paths and frame_complete(paths[i]))]
    results = list(paths) if paths else [None] * len(numbers)
    if progress and resume and paths and len(todo) < len(numbers):
        print(f"resume: {len(numbers) - len(todo)} of {len(numbers)} frames already written; rendering "
              f"{len(todo)}", flush=True)
    if not todo:
        return results

    client, owned = _client(client, workers)
    try:
        return _run(client, bundle, numbers, todo, fps, (width, height), settings, windows, threads, paths, results,
                    progress)
    finally:
        if owned is not None:
            client.close()
            owned.close()


def _run(client, bundle, numbers, todo, fps, size, settings, windows, threads, paths, results, progress):
    as_completed = _dask().as_completed

    if progress:
        link = _dashboard(client)
        if link:
            print(f"dask dashboard: {link}", flush=True)
    shipped = client.scatter(bundle, broadcast=True, hash=False)  # once per worker, not per task
    job = uuid.uuid4().hex[:8]
    width, height = size

    def submit(i, t, attempt, avoid=()):
        k = numbers[i]
        others = [w for w in client.nthreads() if w not in avoid] if avoid else None
        where = {"workers": others, "allow_other_workers": True} if others else {}
        f = client.submit(_render_tile, shipped, k, fps, size, settings, windows[t], threads, pure=False,
                          key=f"vtex-{job}-frame-{'still' if k is None else k}-tile-{t}-try-{attempt}",
                          priority=-i, **where)
        tasks[f] = (i, t, attempt)
        return f

    tasks = {}
    pending = as_completed([submit(i, t, 0) for i in todo for t in range(len(windows))])
    frames = {}  # frame index -> [rgba, aov, tiles left, seconds, camera, background]
    errors = {}  # (frame index, tile) -> messages
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo) * len(windows), desc="tiles" if len(windows) > 1 else "frames",
                   unit="tile" if len(windows) > 1 else "frame")
    try:
        for f in pending:
            i, t, attempt = tasks.pop(f)
            if f.status != "finished":
                exc = f.exception() if f.status == "error" else RuntimeError(f"the task was {f.status}")
                errors.setdefault((i, t), []).append(str(exc))
                f.release()
                if attempt == 0:  # once more, elsewhere where there is elsewhere
                    pending.add(submit(i, t, 1, avoid={exc.worker} if isinstance(exc, _TaskFailure) else set()))
                elif bar is not None:
                    bar.update()
                continue
            r = f.result()
            f.release()
            if i not in frames:
                frames[i] = [np.zeros((height, width, 4), np.float32),
                             np.zeros((height, width, _core.AOVS), np.float32), len(windows), 0.0, None, None]
            buf = frames[i]
            x0, y0, x1, y1 = windows[t]
            buf[0][y0:y1, x0:x1] = r["rgba"]
            buf[1][y0:y1, x0:x1] = r["aov"]
            buf[2] -= 1
            buf[3] += r["seconds"]
            buf[4], buf[5] = r["camera"], r["background"]
            if bar is not None:
                bar.update()
            if buf[2] == 0:
                del frames[i]
                image = assemble(buf[4], buf[5], settings, buf[0], buf[1], buf[3], threads)
                image.metadata["tiles"] = len(windows)
                warn_stuck(image, stacklevel=4)
                results[i] = image.save(paths[i]) if paths else image
    finally:
        if bar is not None:
            bar.close()
        for f in list(tasks):
            f.cancel()
        shipped.release()
    failed = {key: msgs for key, msgs in errors.items() if len(msgs) > 1}
    if failed:
        what = lambda i: "the still" if numbers[i] is None else f"frame {numbers[i]}"
        lines = [f"{what(i)}, tile {t + 1} of {len(windows)} (pixels x {windows[t][0]}:{windows[t][2]}, "
                 f"y {windows[t][1]}:{windows[t][3]}): " + "; then ".join(msgs)
                 for (i, t), msgs in sorted(failed.items())]
        bad = sorted({i for i, _ in failed})
        done = len(todo) - len(bad)
        raise FarmError(f"{len(failed)} tile(s) of {len(bad)} frame(s) failed twice ({done} other frame(s) "
                        "rendered):\n  " + "\n  ".join(lines),
                        [(numbers[i], t, "; then ".join(msgs)) for (i, t), msgs in sorted(failed.items())])
    return results

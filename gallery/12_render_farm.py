"""
Frames and tiles on a Dask cluster
==================================

:mod:`vtex.distributed` renders the frames of a scene, or tiles of a frame, on a Dask cluster:
here a ``LocalCluster`` of two worker processes on this machine, as ``vtex render ...
--workers 2`` starts it. The scene file (the wind over grass of ``grass_wind.toml``) is
shipped once to each worker and built there; each frame comes back, is written as it
finishes, and is the same, bit for bit, as the frame :func:`vtex.render` makes in this
process. A still split into 3 x 2 tiles is checked the same way, and drawn with the tiles'
edges.

Run: ``python gallery/12_render_farm.py [OUT_DIR]`` (``pip install 'vtex[distributed]'``).
"""

# %%
import os
import sys
from pathlib import Path

import numpy as np
import PIL.Image
from distributed import Client, LocalCluster

import vtex
from vtex.distributed import render_frames, tile_windows
from vtex.scenefile import load_scene

# %%
# Four frames on two workers, written as they finish (``farm_0000.exr``, ...), and a still as
# 3 x 2 tiles, a task each; then the same frames rendered here, in one process, to compare,
# and the still drawn with its tiles' edges. (Worker processes start by importing the main
# module afresh: the job goes under ``if __name__ == "__main__"``, as with multiprocessing.)
if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
    out.mkdir(parents=True, exist_ok=True)
    path = vtex.examples.path("grass_wind")
    scene, options = load_scene(path)
    scale = float(os.environ.get("VTEX_GALLERY_SCALE", 1))  # 1; CI's docs build sets 0.5: a quarter of the pixels
    size = tuple(round(scale * n / 2) for n in options["size"])  # half the scene's size: a quick job
    frames, tiles = range(0, 4), (3, 2)
    settings = vtex.RenderSettings(**options["render"])

    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=":0") as cluster, Client(cluster) as client:
        paths = render_frames(path, frames, size, client=client, output=out / "farm.exr", progress=False)
        (still,) = render_frames(path, [0], size, client=client, tiles=tiles, progress=False)
    for k, p in zip(frames, paths):
        # Both read back from EXR: the file keeps the colour without the background (film "auto").
        here = vtex.Image.load(vtex.render(scene.at(k / options["fps"]), *size, settings).save(out / "here.exr"))
        farm = vtex.Image.load(p)
        same = np.array_equal(farm.rgba, here.rgba) and all(np.array_equal(farm.aovs[n], here.aovs[n])
                                                            for n in here.aovs)
        print(f"frame {k}: {p.name}, the same as one process's, bit for bit: {same}")
    (out / "here.exr").unlink()
    here = vtex.render(scene.at(0.0), *size, settings)
    print(f"the still as {tiles[0]} x {tiles[1]} tiles, the same as one process's: "
          f"{np.array_equal(still.rgba, here.rgba)}")
    srgb = still.to_srgba8().copy()
    for x0, y0, x1, y1 in tile_windows(size, tiles):
        srgb[y0, x0:x1] = srgb[y1 - 1, x0:x1] = srgb[y0:y1, x0] = srgb[y0:y1, x1 - 1] = (255, 200, 40, 255)
    PIL.Image.fromarray(np.kron(srgb, np.ones((2, 2, 1), np.uint8))).save(out / "farm_tiles.png")  # 2x, sharp
    print(f"wrote {out / 'farm_tiles.png'}")

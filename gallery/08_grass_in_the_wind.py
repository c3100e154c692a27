"""
Grass in the wind
=================

An animated shell: :class:`vtex.mapping.Wind` tilts every blade by the tangential part of a
comb that changes with time (gusts travelling across the field), ``Shell.at(time)`` rebuilds
the cells' control points, and each frame renders the unchanged texel through them. The
scene file ``gallery/scenes/grass_wind.toml`` holds the wind and the ``[animation]`` frames;
the command line renders the same sequence: ``vtex render grass_wind -o
wind.png``. This script also assembles the frames into ``wind.gif`` (pillow).

Run: ``python gallery/08_grass_in_the_wind.py [OUT_DIR]``.
"""

# %%
import os
import sys
import time
from pathlib import Path

import vtex
from vtex.scenefile import load_scene

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
out.mkdir(parents=True, exist_ok=True)
scenes = vtex.examples.folder()  # the gallery's scene files, shipped with vtex

# %%
scene, options = load_scene(scenes / "grass_wind.toml")
scale = float(os.environ.get("VTEX_GALLERY_SCALE", 1))  # 1; CI's docs build sets 0.5: a quarter of the pixels
w, h = (round(scale * n) for n in options["size"])
first, end = options["frames"]
frames, t0 = [], time.perf_counter()
for k in range(first, end):
    image = vtex.render(scene.at(k / options["fps"]), w, h, **options.get("render", {}))
    frames.append(image.save(out / f"wind_{k:04d}.png"))
seconds = time.perf_counter() - t0

# %%
from PIL import Image  # noqa: E402

gif = [Image.open(f).convert("RGB") for f in frames]
gif[0].save(out / "wind.gif", save_all=True, append_images=gif[1:], duration=int(1000 / options["fps"]), loop=0)
print(f"wrote {len(frames)} frames and {out / 'wind.gif'}: {len(scene.shells[0].deformations)} cells posed and "
      f"rendered per frame, {seconds / len(frames):.2f} s a frame")

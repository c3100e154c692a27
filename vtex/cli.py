"""The ``vtex`` command line: ``vtex demo [-o DIR] [--size WxH] [--threads N]``."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 1024x512, got {text!r}") from None
    if not (1 <= w <= 16384 and 1 <= h <= 16384):
        raise argparse.ArgumentTypeError(f"width and height must be in [1, 16384], got {w}x{h}")
    from .render import MAX_PIXELS
    if w * h > MAX_PIXELS:
        raise argparse.ArgumentTypeError(f"{w}x{h} is {w * h / 2**20:.0f} Mpixel; at most {MAX_PIXELS // 2**20} "
                                         "Mpixel can be rendered")
    return w, h


def _out_dir(text: str) -> Path:
    path = Path(text)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise argparse.ArgumentTypeError(f"cannot create output folder {path}: {exc.strerror}") from None
    if not os.access(path, os.W_OK):
        raise argparse.ArgumentTypeError(f"output folder {path} is not writable")
    return path


def _demo(args) -> int:
    from .demo import demo_scene
    from .render import render

    t0 = time.perf_counter()
    print(f"building the demo texel ({args.resolution}^3 voxels) ...", flush=True)
    scene = demo_scene(args.resolution, progress=True)
    w, h = args.size
    print(f"rendering {w}x{h} with curved rays ...", flush=True)
    image = render(scene, w, h, threads=args.threads, progress=True)
    ev, cr = image.aovs["evals"].sum(), image.aovs["crossings"].sum()
    png = image.save(args.output / "demo.png")
    exr = image.save(args.output / "demo.exr")
    print(f"render: {image.metadata['seconds']} s, {cr / max(image.aovs['alpha'].size, 1):.1f} crossings "
          f"per pixel, {ev / max(cr, 1):.2f} T/J evaluations per crossing")
    print(f"wrote {png.resolve()}")
    print(f"wrote {exr.resolve()}")
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="vtex", description="Volumetric textures rendered by curving rays.")
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="render the paper's figure (a texel before and after a trilinear distortion)")
    demo.add_argument("-o", "--output", type=_out_dir, default=Path("."), help="output folder (default: .)")
    demo.add_argument("--size", type=_size, default=(1024, 512), help="image size WxH (default 1024x512)")
    demo.add_argument("--resolution", type=int, default=128, choices=[16, 32, 64, 128, 256],
                      help="texel resolution (default 128)")
    demo.add_argument("--threads", type=int, default=None, help="worker threads (default: all cores)")
    demo.set_defaults(run=_demo)
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except (ValueError, TypeError) as exc:
        print(f"vtex {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

"""The ``vtex`` command line.

- ``vtex demo [-o DIR] [--size WxH] [--threads N] [--spp N] [--lod X] [--refine X]
  [--volume-shadows off|cache|exact] [--film auto|opaque|transparent]``: the paper's figure.
- ``vtex voxelize MESH... -o OUT.vtex [--resolution N] [--mode auto|volume|surface]``: meshes
  (voxelized together, as one) into a texel file; or one OpenVDB file (``X.vdb [--grid NAME]``).
- ``vtex convert IN OUT [--grid NAME] [--resolution N] [--level K] [--iso X]``: a texel between
  ``.vtex``, ``.vdb``, ``.vol`` (Mitsuba 3) and ``.vti``, or to its iso-surface mesh
  (``.ply .obj .glb .off .stl``): see ``docs/interop.md``.
- ``vtex info FILE.vtex|LIB.vtexlib|LIBRARY_FOLDER``: what a texel file holds (of a library:
  each texel's, by name).
- ``vtex render SCENE.toml -o OUT.png|OUT.exr [--size WxH] [--frames FIRST:END] [--spp N]
  [--lod X] [--refine X] [--volume-shadows off|cache|exact] [--film auto|opaque|transparent]
  [--shading ellipsoid|sggx|normal] [--folds raise|clamp|ignore]``: a
  scene file (see :mod:`vtex.scenefile`), checked whole before rendering starts; ``--frames``
  renders an animation (shells with ``wind``) frame by frame, to ``OUT_0000.exr`` and on, or
  where ``OUT`` holds a run of ``#`` (``shot_####.exr``, as Blender and Nuke name sequences)
  to that name with the frame number in place of the last run, zero-padded to its length
  (``shot_0001.exr``). Each EXR holds every AOV (see :class:`vtex.Image`), its colour ready to
  composite (``--film opaque`` puts the background in it; ``--film transparent`` leaves it out
  of the PNG too). ``--resume`` skips the frames already written whole. On a Dask cluster
  (:mod:`vtex.distributed`, ``pip install 'vtex[distributed]'``): ``--workers N`` starts N
  worker processes on this machine, ``--scheduler tcp://HOST:8786`` uses a running cluster,
  ``--tiles 4x4`` splits each frame into that many tasks; the frames are the same, bit for bit.

- ``vtex show SCENE.toml [--cells] [--ray X Y] [--leaves CELL [--level K]] [--aov NAME]
  [--size WxH] [--screenshot OUT.png] [--window WxH] [--threads N] [--folds raise|clamp|ignore]``:
  the debugging views of
  :mod:`vtex.viz` (the deformed cells coloured by min det J by default), seen from the scene's
  camera, in a window when there is a display; without one, ``--screenshot`` is required (the
  command says so rather than write a file nobody asked for).

``demo`` and ``render`` antialias by default (:data:`vtex.antialias.DEFAULT`, unless the scene
file's [render] sets ``spp`` or ``lod``); ``--spp`` and ``--lod`` override both, and
``--spp 1 --lod 0`` turns antialiasing off.

Exit status: 0 done; 2 bad arguments or input, an output found unwritable before the work
included (one line saying what and how to fix it); 1 the system refused during the work (a
full disk, a write the OS denied, memory); other exceptions are bugs and keep their traceback.

Examples
--------
>>> import tempfile, pathlib, vtex
>>> from vtex.cli import main
>>> f = pathlib.Path(tempfile.mkdtemp()) / "ball.vtex"
>>> _ = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.3), 16).save(f)
>>> main(["info", str(f)])  # doctest: +ELLIPSIS
/.../ball.vtex
  resolution  16^3 (4 levels below the root)
...
0
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from . import viz
from ._io import check_regular_file, check_writable, frame_path
from .antialias import DEFAULT
from .author import load_mesh
from .demo import RENDER, demo_scene
from .image import frame_complete
from .render import render
from .scenefile import build, check
from .settings import RenderSettings, check_size
from .texel import Texel

__all__ = ["main"]


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 1024x512, got {text!r}") from None
    try:
        return check_size(w, h)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _positive(name: str):
    """An argparse type: an integer of at least 1."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = 0
        if value < 1:
            raise argparse.ArgumentTypeError(f"{name} must be a whole number of at least 1, got {text!r}")
        return value
    return parse


def _tile_grid(text: str) -> tuple[int, int]:
    """``4x4`` -> (4, 4): columns by rows, each at least 1 (the frame's size checks the rest)."""
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.isdigit() and int(p) >= 1 for p in parts):
        raise argparse.ArgumentTypeError(f"tiles must be COLUMNSxROWS, each at least 1 (like 4x4), got {text!r}")
    return int(parts[0]), int(parts[1])


def _frames(text: str) -> tuple[int, int]:
    try:
        a, b = (int(x) for x in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"frames must be FIRST:END (integers, END not rendered), got {text!r}")
    if not 0 <= a < b:
        raise argparse.ArgumentTypeError(f"frames must satisfy 0 <= FIRST < END, got {text!r}")
    return a, b


def _setting(name: str, parse):
    """An argparse type: a render option, refused with :class:`vtex.RenderSettings`' own
    message (the one place of the rules)."""
    def parse_option(text: str):
        try:
            value = parse(text)
        except ValueError:
            value = text  # what does not parse goes to RenderSettings as typed, to be refused there
        try:
            return getattr(RenderSettings(**{name: value}), name)
        except (TypeError, ValueError) as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    return parse_option


def _antialiasing(settings, args):
    """`settings` (a :class:`vtex.RenderSettings`) with --spp, --lod and --refine, where given,
    in place of theirs (an --spp without --refine: that many samples in every pixel)."""
    given = {k: getattr(args, k) for k in ("spp", "lod", "refine") if getattr(args, k) is not None}
    if "spp" in given and "refine" not in given:
        given["refine"] = 0.0
    return settings.replace(**given)


def _shadows(settings, args):
    """`settings` with --volume-shadows in place of theirs, where given."""
    return settings if args.volume_shadows is None else settings.replace(volume_shadows=args.volume_shadows)


def _shading(settings, args):
    """`settings` with --shading in place of theirs, where given."""
    return settings if args.shading is None else settings.replace(shading=args.shading)


def _folds(checked, args):
    """The checked scene with --folds in place of every shell's ``folds``, where given."""
    if getattr(args, "folds", None) is not None:
        for shell in checked.shells:
            shell["folds"] = args.folds
    return checked


def _film(settings, args):
    """`settings` with --film in place of theirs, where given."""
    return settings if args.film is None else settings.replace(film=args.film)


def _volume_shadows(text: str):
    """What --volume-shadows means: off (or false) and on (or true) as RenderSettings' False and True,
    other words as typed (cache, exact; the rest refused there)."""
    return {"off": False, "false": False, "on": True, "true": True}.get(text.lower(), text)


def _aa_text(settings) -> str:
    spp, refine = settings.spp, settings.refine
    where = f" where a neighbour differs by > {refine:g}" if refine > 0 and spp > 1 else ""
    return f"{spp} spp{where}, lod {settings.lod:g}"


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
    _writable([args.output / "demo.png", args.output / "demo.exr"])
    settings = _film(_shadows(_antialiasing(RENDER, args), args), args)
    t0 = time.perf_counter()
    print(f"building the demo texel ({args.resolution}^3 voxels) ...", flush=True)
    scene = demo_scene(args.resolution, progress=True)
    w, h = args.size
    print(f"rendering {w}x{h} with curved rays, the ellipsoidal model and shadows on the voxels, "
          f"{_aa_text(settings)} ...", flush=True)
    image = render(scene, w, h, settings, threads=args.threads, progress=True)
    ev, cr = image.aovs["evals"].sum(), image.aovs["crossings"].sum()
    png = image.save(args.output / "demo.png")
    exr = image.save(args.output / "demo.exr")
    print(f"render: {image.metadata['seconds']} s, {cr / max(image.aovs['alpha'].size, 1):.1f} crossings "
          f"per pixel, {ev / max(cr, 1):.2f} T/J evaluations per crossing")
    print(f"wrote {png.resolve()}")
    print(f"wrote {exr.resolve()}")
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


def _voxelize(args) -> int:
    import trimesh

    out = Path(args.output)
    if out.suffix.lower() != ".vtex":
        raise ValueError(f"the output must be a .vtex file, got {out}")
    _writable([out])  # before any work
    vdbs = [m for m in args.meshes if Path(m).suffix.lower() == ".vdb"]
    if vdbs:
        if len(args.meshes) > 1:
            raise ValueError(f"an OpenVDB file is voxelized alone, got {len(args.meshes)} inputs: {args.meshes}")
        _readable(vdbs, "OpenVDB file")
        t0 = time.perf_counter()
        texel = Texel.from_vdb(vdbs[0], grid=args.grid, resolution=args.resolution)
        texel.save(out)
        st = texel.stats()
        print(f"{vdbs[0]}: grid {args.grid!r} ({texel.metadata['class']}), {texel.resolution}^3 in "
              f"{time.perf_counter() - t0:.1f} s; {st['nodes']} nodes ({st['ratio']:.1%} of a dense grid)")
        print(f"wrote {out.resolve()}")
        return 0
    if args.grid != "density":
        raise ValueError("--grid names the float grid of an OpenVDB (.vdb) input; the inputs are meshes")
    _readable(args.meshes, "mesh file")
    meshes = [load_mesh(m) for m in args.meshes]
    mesh = meshes[0] if len(meshes) == 1 else trimesh.util.concatenate(meshes)
    resolution = 128 if args.resolution is None else args.resolution
    t0 = time.perf_counter()
    texel = Texel.from_mesh(mesh, resolution=resolution, mode=args.mode, thickness=args.thickness,
                            progress=True)
    texel.metadata["source"] = [str(Path(m).resolve()) for m in args.meshes]
    texel.save(out)
    st = texel.stats()
    print(f"{', '.join(args.meshes)}: {len(mesh.faces)} triangles, {texel.metadata['mode']} mode, "
          f"{resolution}^3 in {time.perf_counter() - t0:.1f} s; {st['nodes']} nodes "
          f"({st['ratio']:.1%} of a dense grid)")
    print(f"wrote {out.resolve()}")
    return 0


_CONVERT_IN = (".vtex", ".vdb")
_CONVERT_OUT = (".vtex", ".vdb", ".vol", ".vti", ".ply", ".obj", ".glb", ".off", ".stl")


def _convert(args) -> int:
    src, out = Path(args.input), Path(args.output)
    if src.suffix.lower() not in _CONVERT_IN:
        raise ValueError(f"cannot read {src}: convert reads {', '.join(_CONVERT_IN)} files")
    if out.suffix.lower() not in _CONVERT_OUT:
        raise ValueError(f"cannot write {out}: convert writes {', '.join(_CONVERT_OUT)} files")
    if args.level is not None and out.suffix.lower() == ".vtex":
        raise ValueError("--level picks the octree level of a .vdb, .vol or .vti output; a .vtex holds them all")
    _writable([out])
    _readable([src], "input file")
    t0 = time.perf_counter()
    if src.suffix.lower() == ".vdb":
        texel = Texel.from_vdb(src, grid=args.grid, resolution=args.resolution)
    else:
        if args.grid != "density" or args.resolution is not None:
            raise ValueError("--grid and --resolution are for .vdb inputs; a .vtex texel keeps its own")
        texel = Texel.load(src)
    if out.suffix.lower() == ".vti":
        written = [texel.save_vti(out, args.level)]
    elif out.suffix.lower() in (".ply", ".obj", ".glb", ".off", ".stl"):  # the iso-surface, coloured
        texel.extract_mesh(iso=args.iso, level=args.level, path=out)
        written = [out]
    elif out.suffix.lower() == ".vtex":
        written = [texel.save(out)]
    else:
        from . import volumes
        written = volumes.save_texel(texel, out, args.level)
    print(f"{src}: {texel.resolution}^3 texel, converted in {time.perf_counter() - t0:.1f} s")
    for p in written:
        print(f"wrote {Path(p).resolve()}")
    return 0


def _texel_lines(texel, indent: str = "  ") -> list[str]:
    """What `vtex info` says of one texel: resolution, nodes, density, bounds, metadata."""
    st = texel.stats()
    finest = texel.level(texel.levels)["density"]
    filled = np.argwhere(finest > 0)
    lines = [f"resolution  {texel.resolution}^3 ({texel.levels} levels below the root)",
             f"nodes       {st['nodes']} ({st['leaves']} leaves), {st['bytes'] / 2**20:.2f} MiB, "
             f"{st['ratio']:.1%} of a dense grid",
             f"density     mean {float(texel.density[0]):.4f}"]
    if len(filled):
        lo, hi = filled.min(0) / texel.resolution, (filled.max(0) + 1) / texel.resolution
        lines.append(f"bounds      u [{lo[0]:.3f}, {hi[0]:.3f}]  v [{lo[1]:.3f}, {hi[1]:.3f}]  "
                     f"w [{lo[2]:.3f}, {hi[2]:.3f}]")
    else:
        lines.append("bounds      empty")
    lines += [f"{key:<11} {value}" for key, value in sorted(texel.metadata.items())]
    return [indent + line for line in lines]


def _info(args) -> int:
    path = Path(args.file)
    if path.is_dir() or path.suffix.lower() == ".vtexlib":  # a library: every texel, by name
        from .library import TexelLibrary

        if not path.is_dir():
            _readable([path], "texel library")
        elif not (path / "index.json").is_file():
            raise ValueError(f"{path} is a directory, not a texel file, and not a library folder (it has no "
                             "index.json)")
        lib = TexelLibrary.load(path)
        total = sum(t.stats()["bytes"] for t in lib.texels())
        print(f"{args.file}")
        print(f"  library     {len(lib)} texel{'s' * (len(lib) != 1)}, {total / 2**20:.2f} MiB of nodes")
        for name in lib.names():
            print(f"  {name}")
            for line in _texel_lines(lib[name], "    "):
                print(line)
        return 0
    _readable([args.file], "texel file")
    print(f"{args.file}")
    for line in _texel_lines(Texel.load(args.file)):
        print(line)
    return 0


def _scene_file(text: str) -> str:
    """A scene file's path, or the file of the example scene of that name (``fur_torus``)."""
    from . import examples

    p = Path(text)
    if p.suffix == "" and not p.exists() and "/" not in text and "\\" not in text:
        return str(examples.path(text))
    return text


def _writable(paths) -> None:
    """Refuse, before any work, output paths that cannot be written: check_writable's checks,
    then a file actually created in each folder (root passes os.access for /sys and /proc)."""
    for path in paths:
        check_writable(path)
    for folder in dict.fromkeys(Path(p).parent for p in paths):
        try:
            fd, probe = tempfile.mkstemp(prefix=".vtex-probe-", dir=folder)
            os.close(fd)
            os.unlink(probe)
        except OSError as exc:
            raise ValueError(f"cannot write into the folder {folder}: {exc.strerror}") from None


def _readable(paths, what: str) -> None:
    """Refuse input paths that are not regular files, saying what they are (a folder, a device
    or FIFO, which would block or read forever, or nothing)."""
    for path in paths:
        check_regular_file(path, what)


def _render(args) -> int:
    out = Path(args.output)
    if out.suffix.lower() not in (".png", ".exr"):
        raise ValueError(f"-o must end in .png or .exr, got {out}")
    t0 = time.perf_counter()
    args.scene = _scene_file(args.scene)
    checked = _folds(check(args.scene), args)  # the whole file checked, nothing built yet
    options = checked.options
    w, h = args.size or options.get("size", (512, 512))
    frames = args.frames or options.get("frames")
    if frames is None and "#" in out.name:
        raise ValueError(f"-o {out} names a frame sequence (its # stand for the frame number): give --frames "
                         "FIRST:END (or the scene's [animation] frames), or a name without #")
    _writable([out] if frames is None else [frame_path(out, k) for k in range(*frames)])
    settings = _shading(_film(_shadows(_antialiasing(RenderSettings(**options.get("render", {})), args), args), args),
                        args)
    if args.workers is not None or args.scheduler is not None or args.tiles is not None:
        return _render_farm(args, checked, out, (w, h), frames, settings, options)
    scene, _ = build(checked)
    cells = sum(len(s.deformations) for s in scene.shells)
    print(f"{args.scene}: {len(scene.shells)} shell(s), {cells} cells, {len(scene.meshes)} mesh(es), "
          f"{len(scene.lights)} light(s); built in {time.perf_counter() - t0:.1f} s; rendering {w}x{h}, "
          f"{_aa_text(settings)}", flush=True)
    if frames is None:
        if args.resume and frame_complete(out):
            print(f"resume: {out} is already written")
            return 0
        image = render(scene, w, h, settings, threads=args.threads, progress=True)
        path = image.save(out)
        print(f"render: {image.metadata['seconds']} s; wrote {path.resolve()}")
        return 0
    # A sequence: frame k at time k / fps, written to OUT_0000.png and on. Each frame is
    # written whole (Image.save goes through a temporary file), so a stopped run loses none.
    from tqdm import tqdm

    fps = options.get("fps", 24.0)
    first, end = frames
    todo = [k for k in range(first, end) if not (args.resume and frame_complete(frame_path(out, k)))]
    if len(todo) < end - first:
        print(f"resume: {end - first - len(todo)} of {end - first} frames already written; rendering {len(todo)}",
              flush=True)
    if all(s.at(1.0) is s for s in scene.shells):
        print("note: no shell of this scene moves (none has wind): every frame is the same picture", flush=True)
    t0 = time.perf_counter()
    for k in tqdm(todo, desc="frames", unit="frame"):
        image = render(scene.at(k / fps), w, h, settings, threads=args.threads)
        path = image.save(frame_path(out, k))
    print(f"render: {len(todo)} frames in {time.perf_counter() - t0:.1f} s (t = {first / fps:.3f} to "
          f"{(end - 1) / fps:.3f} s at {fps:g} fps); wrote {frame_path(out, first).resolve()}"
          f" and on")
    return 0


def _render_farm(args, checked, out, size, frames, settings, options) -> int:
    """``vtex render`` on a Dask cluster: --workers, --scheduler, --tiles (vtex.distributed)."""
    from .distributed import connect, render_frames

    if args.workers is not None and args.scheduler is not None:
        raise ValueError("give --workers N (a cluster on this machine) or --scheduler ADDRESS (a running one), "
                         "not both")
    numbers = None if frames is None else range(*frames)
    t0 = time.perf_counter()
    client = None if args.scheduler is None else connect(args.scheduler)
    try:
        where = (f"{len(client.nthreads())} worker(s) at {args.scheduler}" if client is not None
                 else f"{args.workers or os.cpu_count() or 1} local worker process(es)")
        print(f"{args.scene}: rendering {size[0]}x{size[1]}, {_aa_text(settings)}, on {where}"
              f"{f', {args.tiles[0]}x{args.tiles[1]} tiles a frame' if args.tiles else ''}", flush=True)
        paths = render_frames(checked, numbers, size, client=client, workers=args.workers, tiles=args.tiles,
                              output=out, resume=args.resume, fps=options.get("fps", 24.0),
                              threads=args.threads or 1, settings=settings, progress=True)
    finally:
        if client is not None:
            client.close()
    what = "1 still" if frames is None else f"{len(paths)} frames"
    print(f"render: {what} in {time.perf_counter() - t0:.1f} s; wrote {paths[0].resolve()}"
          f"{' and on' if len(paths) > 1 else ''}")
    return 0


def _show(args) -> int:
    # Cheap checks first: the output, the display, the view's arguments.
    if args.screenshot is not None:
        _writable([viz.png_path(args.screenshot)])
    else:
        if not viz.has_display():
            raise ValueError("there is no display (DISPLAY and WAYLAND_DISPLAY are unset): pass --screenshot "
                             "OUT.png to write the view to a file")
    if args.level is not None and args.leaves is None:
        raise ValueError("--level goes with --leaves CELL")
    t0 = time.perf_counter()
    args.scene = _scene_file(args.scene)
    scene, options = build(_folds(check(args.scene), args))
    w, h = args.size or options.get("size", (512, 512))
    total = sum(len(s.deformations) for s in scene.shells)
    if not scene.shells:
        raise ValueError(f"{args.scene} has no shell: there are no cells to show")
    if args.leaves is not None and not 0 <= args.leaves < total:
        raise ValueError(f"--leaves must be a cell of the scene, 0..{total - 1} (cells of every shell, in order, "
                         f"as the cell_id AOV numbers them), got {args.leaves}")
    if args.ray is not None:
        viz.check_pixel(args.ray, (w, h))
    views, notes = [], []
    if args.cells or (args.ray is None and args.leaves is None and args.aov is None):
        for s in scene.shells:
            views.append(viz.cells(s, progress=True))
        folded = sum(len(set(v["cell_id"][v["folded"].astype(bool)].tolist())) for v in views)
        notes.append(f"{total} cells, {folded} folded (det J <= 0 on the 9^3 lattice)")
    if args.ray is not None:
        r = viz.ray(scene, tuple(args.ray), (w, h))
        views.append(r)
        rec = r.record
        notes.append(f"ray of pixel {tuple(args.ray)} of {w}x{h}: {len(rec['t'])} crossings in "
                     f"{len(set(rec['cell'].tolist()))} cells, {int(rec['evals'].sum())} Newton evaluations, "
                     f"largest |T(U) - ray| {float(r.path['residual'].max(initial=0)):.2e}")
    if args.leaves is not None:
        shell, local = scene.cell(args.leaves)
        views.append(viz.leaves(shell, local, args.level))
    if args.aov is not None:
        image = render(scene, w, h, RenderSettings(**options.get("render", {})), threads=args.threads)
        views.append(viz.aov(image, args.aov))
        notes.append(f"rendered {w}x{h} for the {args.aov} AOV in {image.metadata['seconds']} s")
    # A ray is looked at from its side (from the scene's camera it is a point), leaves from outside.
    camera = None if args.ray is not None or (args.leaves is not None and not args.cells) else scene.camera
    for n in notes:
        print(n)
    path = viz.show(*views, screenshot=args.screenshot, camera=camera, window_size=args.window,
                    title=Path(args.scene).name)
    if path is not None:
        print(f"wrote {path.resolve()} in {time.perf_counter() - t0:.1f} s")
    return 0


def _aa_arguments(parser, where: str) -> None:
    parser.add_argument("--spp", type=_setting("spp", int), default=None,
                        help=f"samples per pixel, a square: k x k jittered strata (default: {where}, "
                             f"{DEFAULT['spp']}); --spp 1 --lod 0 turns antialiasing off")
    parser.add_argument("--lod", type=_setting("lod", float), default=None,
                        help=f"ray cones of this many half pixels (per sample) that read prefiltered octree "
                             f"levels; 0 walks the finest (default: {where}, {DEFAULT['lod']:g})")
    parser.add_argument("--refine", type=_setting("refine", float), default=None,
                        help=f"adaptive supersampling: the spp samples only where a pixel differs from a "
                             f"neighbour by more than this, one elsewhere; 0: spp everywhere (default: {where}, "
                             f"{DEFAULT['refine']:g}; 0 when --spp is given alone)")


def _shadow_argument(parser, where: str) -> None:
    parser.add_argument("--volume-shadows", type=_setting("volume_shadows", _volume_shadows), default=None,
                        metavar="{off,cache,exact}",
                        help=f"shadows on the voxels: off, cache (read from a cache per light, built once a "
                             f"frame) or exact (a shadow ray from every voxel) (default: {where})")


def _film_argument(parser, where: str) -> None:
    parser.add_argument("--film", type=_setting("film", str), default=None, metavar="{auto,opaque,transparent}",
                        help=f"auto: EXR ready to composite (premultiplied colour and alpha, no background), PNG "
                             f"over the scene's background; opaque: the background in both; transparent: the "
                             f"background left out of both (PNG with alpha) (default: {where})")


def _vdb_input_arguments(parser, resolution_help: str) -> None:
    parser.add_argument("--resolution", type=int, default=None, choices=[16, 32, 64, 128, 256, 512],
                        help=f"voxels per axis ({resolution_help})")
    parser.add_argument("--grid", default="density", help="the float grid of a .vdb input (default density)")


def _folds_argument(parser) -> None:
    parser.add_argument("--folds", choices=["raise", "clamp", "ignore"], default=None,
                        help="what every shell does with cells its height folds (det J <= 0): raise (refuse, "
                             "naming them), clamp (lower the height there until none folds) or ignore (keep them, "
                             "with a warning, to look at them; renders through them are wrong) (default: the "
                             "scene file's, else raise)")


def main(argv=None) -> int:
    """Run the ``vtex`` command line: ``demo``, ``voxelize``, ``convert``, ``info``, ``render``, ``show``.

    Bad input is reported on standard error as ``vtex COMMAND: error: ...``, without a traceback.

    Parameters
    ----------
    argv : list of str, optional
        The arguments after the program's name; ``sys.argv[1:]`` by default.

    Returns
    -------
    int
        The exit status: 0 on success, 2 for bad input (a value, type or missing extra), 1 when
        the system refused (a file, permissions, memory).
    """
    parser = argparse.ArgumentParser(prog="vtex", description="Volumetric textures rendered by curving rays.")
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="render the paper's figure (a texel before and after a trilinear distortion)")
    demo.add_argument("-o", "--output", type=_out_dir, default=Path("."), help="output folder (default: .)")
    demo.add_argument("--size", type=_size, default=(1024, 512), help="image size WxH (default 1024x512)")
    demo.add_argument("--resolution", type=int, default=128, choices=[16, 32, 64, 128, 256],
                      help="texel resolution (default 128)")
    demo.add_argument("--threads", type=int, default=None, help="worker threads (default: all cores)")
    _aa_arguments(demo, "vtex.antialias.DEFAULT's")
    _shadow_argument(demo, "cache")
    _film_argument(demo, "auto")
    demo.set_defaults(run=_demo)
    vox = sub.add_parser("voxelize", help="voxelize meshes (together, as one) into a .vtex texel file")
    vox.add_argument("meshes", nargs="+", metavar="MESH", help="mesh files (OBJ, PLY, STL, OFF, GLB/glTF), or "
                                                               "one OpenVDB file (.vdb: a fog volume or level set)")
    vox.add_argument("-o", "--output", required=True, help="the .vtex file to write")
    _vdb_input_arguments(vox, "default 128 for meshes; for .vdb the power of two that holds its active box")
    vox.add_argument("--mode", default="auto", choices=["auto", "volume", "surface"],
                     help="volume (closed meshes), surface (open sheets) or auto (by watertightness)")
    vox.add_argument("--thickness", type=float, default=None, help="sheet thickness for the surface mode, in "
                                                                   "texel units (default: one voxel)")
    vox.set_defaults(run=_voxelize)
    conv = sub.add_parser("convert", help="convert a texel between .vtex, OpenVDB (.vdb), Mitsuba 3 (.vol and a "
                                          "scene snippet) and VTK (.vti), or to its iso-surface mesh")
    conv.add_argument("input", help="a .vtex or .vdb file")
    conv.add_argument("output", help="the file to write: .vtex, .vdb, .vol or .vti, or the iso-surface as a "
                                     "mesh (.ply, .obj, .glb keep the albedo as vertex colours; .off, .stl)")
    conv.add_argument("--iso", type=float, default=0.5, help="the density of a mesh output's surface (default 0.5)")
    _vdb_input_arguments(conv, "of a .vdb input; default: the power of two that holds its active box")
    conv.add_argument("--level", type=int, default=None, help="octree level written to .vdb/.vol/.vti "
                                                              "(default: the finest)")
    conv.set_defaults(run=_convert)
    info = sub.add_parser("info", help="what a .vtex file (or each texel of a .vtexlib library or library "
                                       "folder) holds: levels, nodes, memory, bounds, source")
    info.add_argument("file", help="a .vtex file, a .vtexlib file or a library folder")
    info.set_defaults(run=_info)
    ren = sub.add_parser("render", help="render a scene file (TOML: camera, lights, texels, shells, meshes)")
    ren.add_argument("scene", help="a .toml scene file, or an example scene's name (fur_torus, grass_terrain, ...: "
                                   "vtex.examples.names())")
    ren.add_argument("-o", "--output", required=True, help="the image to write (.png, or .exr with AOVs)")
    ren.add_argument("--size", type=_size, default=None, help="image size WxH (default: the scene's, else 512x512)")
    ren.add_argument("--threads", type=int, default=None, help="worker threads (default: all cores; on a cluster, "
                                                               "each task's: default 1)")
    ren.add_argument("--frames", type=_frames, default=None, metavar="FIRST:END",
                     help="render frames FIRST..END-1 at time frame/fps to OUT_0000.png, ..., or with -o "
                          "shot_####.exr to shot_0000.exr, ... (default: the scene's [animation] frames, else "
                          "one still)")
    _aa_arguments(ren, "the scene file's, else vtex.antialias.DEFAULT's")
    _shadow_argument(ren, "the scene file's, else off")
    _film_argument(ren, "the scene file's, else auto")
    ren.add_argument("--shading", type=_setting("shading", str), default=None, metavar="{ellipsoid,sggx,normal}",
                     help="the reflectance model: the paper's ellipsoids, analytic SGGX, or a normal per voxel "
                          "(default: the scene file's, else ellipsoid)")
    _folds_argument(ren)
    ren.add_argument("--resume", action="store_true",
                     help="skip the frames (or the still) already written whole by an earlier run")
    farm = ren.add_argument_group("render farm", "render on a Dask cluster (pip install 'vtex[distributed]'); "
                                                 "the frames are the same, bit for bit")
    farm.add_argument("--workers", type=_positive("--workers"), default=None, metavar="N",
                      help="start N worker processes on this machine (a LocalCluster, one thread each)")
    farm.add_argument("--scheduler", default=None, metavar="ADDRESS",
                      help="the scheduler of a running cluster (tcp://HOST:8786)")
    farm.add_argument("--tiles", type=_tile_grid, default=None, metavar="CxR",
                      help="split each frame into C x R tiles, a task each (default: a task per frame)")
    ren.set_defaults(run=_render)
    show = sub.add_parser("show", help="debugging views of a scene file: its cells (min det J, folds), a "
                                       "pixel's curved ray, a cell's octree leaves, an AOV")
    show.add_argument("scene", help="a .toml scene file, or an example scene's name")
    show.add_argument("--cells", action="store_true", help="the deformed cells, coloured by min det J, folds "
                                                           "outlined (the default view)")
    show.add_argument("--ray", type=int, nargs=2, metavar=("X", "Y"), default=None,
                      help="the ray of pixel (X, Y) of the scene's render size (row 0 at the top): its slice "
                           "crossings, Newton evaluations, cells and leaves")
    show.add_argument("--leaves", type=int, metavar="CELL", default=None,
                      help="the octree leaves of cell CELL (numbered over all shells, as the cell_id AOV)")
    show.add_argument("--level", type=int, default=None, help="octree level for --leaves (default: the finest)")
    show.add_argument("--aov", default=None, choices=["evals", "crossings", "cell_id", "depth", "alpha",
                                                      "evals_per_crossing"],
                      help="render the scene and show this AOV as a heat map beside the other views")
    show.add_argument("--size", type=_size, default=None, help="the render size --ray and --aov refer to "
                                                               "(default: the scene's, else 512x512)")
    show.add_argument("--window", type=_size, default=(1024, 768), help="window or screenshot size WxH "
                                                                       "(default 1024x768)")
    show.add_argument("--screenshot", default=None, metavar="OUT.png",
                      help="write the view there, off screen, instead of opening a window (required without "
                           "a display)")
    show.add_argument("--threads", type=int, default=None, help="worker threads for --aov (default: all cores)")
    _folds_argument(show)
    show.set_defaults(run=_show)
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except (ValueError, TypeError, ImportError, OverflowError) as exc:  # bad input: the message says what
        print(f"vtex {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # the system refused (disk full, permissions, /proc): errno text and path
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"vtex {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 1
    except MemoryError as exc:  # numpy's names the size it could not allocate
        print(f"vtex {args.command}: error: out of memory{f': {exc}' if str(exc) else ''} (lower the image size, "
              "resolutions or cell counts)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())

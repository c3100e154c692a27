#!/usr/bin/env python
"""vtex benchmarks: speed as ratios measured side by side in one run, and the walker's figures.

Sections (``--only NAME`` runs one of them):

demo                the paper's demo scene: primary rays per second, T/J evaluations per slice
                    crossing over the whole image, and the exactness of every crossing of a few
                    hundred sampled rays against an independent tight inverse.
twist               the same figures for one Twist(rate=1.5) cell holding the 128^3 demo texel,
                    seen from the side, opaque (kappa=600) and semi-transparent (kappa=50), with
                    the split of the evaluations (entry refinement vs slice crossings) and a
                    coverage check of a solid twisted cell against its closed-form inverse.
curved_vs_straight  curved-ray time over straight-ray time for the same undistorted texels, and
                    for the distorted demo scene against its undistorted straight twin.
vtk                 vtex's straight path against VTK's CPU ray caster
                    (vtkFixedPointVolumeRayCastMapper) on the same 128^3 density volume.
threads             whole-image time of the demo scene on one thread and on all of them.
voxelize            Texel.from_mesh on a ~100k-triangle torus at 128^3, 256^3 and 512^3 against
                    trimesh's voxelized(pitch).fill() at the same pitch: time and peak memory, each
                    run in a child process of its own (peak RSS from wait4).
scale               the same view of a fur shell over a plane with 100, 1,000, 10,000 and 100,000
                    texel instances (cells), by the curved-ray route (one copy of the texel) and by
                    the explicit route (Shell.extract_mesh, rendered by VTK off-screen): time and
                    peak memory of each, in child processes; the explicit one under a memory cap,
                    so that where it runs out is measured, not guessed.
shading             the fur-torus scene (gallery/scenes/fur_torus.toml) before and after the
                    ellipsoidal model: normal shading without volume shadows, then the ellipsoid
                    at 8, 16, 32 and 64 samples (the cost per sample and crossing is the slope),
                    then with volume shadows, then the analytic (SGGX) mode with and without
                    them; same view, side by side.
lod                 a distant furry plane: 1 spp with LOD against 64 spp without, and 1 spp
                    without: time and mean error per pixel against the 64 spp picture.
crawl               antialiasing candidates (spp, lod and refine: 1 spp with lod 0, 0.5 and 1; 4 spp
                    with lod 0 and 1; 4 spp adaptive, refine 0.1 and 0.05; 9 spp adaptive) on the demo and
                    the gallery's fur_torus, grass_terrain and fur_closeup scenes: time over
                    today's default (spp 1, lod 0), crawl under a half-pixel yaw and pitch of the
                    camera (vtex.antialias.crawl_between) beside the floor of a 64 spp reference,
                    and mean error against that reference. Width min(--size, 256) unless
                    --crawl-width is given.
viz                 vtex.viz views of a 10,000-cell shell (100 x 100 cells over a wavy terrain),
                    trilinear and tricubic: building the cells dataset (det J on the 9^3 fold
                    lattice of every cell) and its 1024x768 off-screen screenshot, then a pixel's
                    ray view and one cell's leaves.
mitsuba             the fur-torus scene (gallery/scenes/fur_torus.toml) against Mitsuba 3: the
                    shell baked (Shell.bake) into a grid of scene-space extinction, the camera's
                    |J^-1 D| and the isotropic det(J)^(-1/3), rendered by Mitsuba's volpath
                    (albedo 0, constant emitter), against vtex's alpha (shading="normal"): mean
                    and 99th percentile |alpha difference| over the pixels either covers, and
                    both times.
shadows             the fur-torus scene at 384x384 without volume shadows, with their cache
                    (volume_shadows="cache", its build included) and with the exact shadow rays,
                    rendered in turn: the ratios cache/none and exact/none, and the mean absolute
                    difference of the cache's picture from the exact one.
meshes              the explicit route's mesh files: the fur of gallery/scenes/fur_closeup.toml (its pelt
                    at 32^3, strands twice as thick to keep them a voxel wide) on a 16 x 12 tricubic
                    cylinder (192 cells): Shell.extract_mesh's faces and time, then each format
                    written (.ply, .obj, .glb, .stl: size and time), then decimated to 500k, 100k and
                    20k faces (time, sizes, and how far either surface strays from the other, in
                    voxels: the distance to the nearest of the 16 triangles with the nearest
                    centroids, an upper bound). One run each (the extraction is seconds, the writes
                    are I/O).
prep                texel preparation, side by side: the demo texel's octree builds by the numpy
                    reference (vtex._octree.build_numpy) and by the core (vtex._octree.build), and
                    demo_texel end to end with each; the distinct looks of fur_closeup's shell
                    (library.varied) by today's densify + rebuild (library._variant_dense on the
                    numpy build, and on the core's) and by the sparse path; add_variants likewise.
distributed         frames per second of the wind scene (gallery/scenes/grass_wind.toml, 6 of its frames
                    at its 320x192) on a Dask LocalCluster of 1 and 2 worker processes (one thread
                    each, started as vtex starts them) against one process on 1 and 2 threads, side
                    by side; the scene built beforehand in each (a first job, which ships and builds
                    it on the workers, is timed apart); a still as 4x4 tiles and as one task on 2
                    workers; the overhead per task. One timed run of each (a job is minutes).

Every timing is a warm-up call followed by ``--repeat`` timed calls; the best is reported (the
median goes to the JSON). Times are of the core's ``render_rows`` on a packed scene (packing, the
BVH build and buffer allocation are excluded, as VTK's data upload is); figures are printed as
ratios, never asserted. Run from the project root::

    python tools/bench.py [--size 512] [--repeat 3] [--threads N] [--quick] [--only SECTION]
                          [--json PATH] [--save DIR]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import platform
import shlex
import statistics
import subprocess
import sys
import tempfile
import time

# Off-screen OpenGL for VTK must be chosen before vtk/pyvista is imported.
os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

import numpy as np

CRAWL_SCENES = ("demo", "fur_torus", "grass_terrain", "fur_closeup")
SECTIONS = ("demo", "twist", "curved_vs_straight", "vtk", "threads", "voxelize", "scale", "shading", "lod", "crawl",
            "viz", "mitsuba", "shadows", "meshes", "prep", "distributed")


# ---------------------------------------------------------------------------------------------
# Importing vtex: the editable install rebuilds the core on import and prints cmake lines to
# stdout/stderr; keep them out of the tables (they are shown if the import fails).

@contextlib.contextmanager
def _quiet_build():
    """Send fds 1 and 2 to a temporary file; show what was written there only on failure."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), 1)
        os.dup2(tmp.fileno(), 2)
        failed = False
        try:
            yield
        except BaseException:
            failed = True
            raise
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            if failed:
                tmp.seek(0)
                sys.stderr.write(tmp.read().decode(errors="replace"))


with _quiet_build():
    import vtex
    import vtex.antialias
    import vtex.demo
    from vtex import _core
    from vtex._pack import pack


# ---------------------------------------------------------------------------------------------
# Helpers

def timed(fn, repeat: int) -> dict:
    """Warm up once, then time `repeat` calls: best, median and all of them (seconds)."""
    return timed_together({"fn": fn}, repeat)["fn"]


def timed_together(fns: dict, repeat: int) -> dict:
    """:func:`timed` for several functions, their calls taken in turn (round robin), so that a
    slow spell of the machine slows each alike: ``{name: {"best", "median", "times"}}``."""
    for fn in fns.values():
        fn()
    times = {name: [] for name in fns}
    for _ in range(repeat):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: {"best": min(t), "median": statistics.median(t), "times": t} for name, t in times.items()}


class Frame:
    """A scene packed once, with its buffers: render() runs the core only."""

    def __init__(self, scene: vtex.Scene, size: int, mode: str = "curved", height: int | None = None, **options):
        self.scene, self.size, self.mode = scene, size, mode
        self.height = size if height is None else height  # size is the width (square unless height is given)
        t0 = time.perf_counter()
        self.settings = vtex.RenderSettings(mode=mode, **options)  # checked once, as render() checks it
        self.core = pack(scene, self.settings)
        self.pack_seconds = time.perf_counter() - t0
        self.rgba = np.zeros((self.height, size, 4), np.float32)
        self.aov = np.zeros((self.height, size, _core.AOVS), np.float32)

    def render(self, threads: int) -> "Frame":
        _core.render_rows(self.core, 0, self.height, threads, self.rgba, self.aov)
        return self

    def time(self, threads: int, repeat: int) -> dict:
        return timed(lambda: self.render(threads), repeat)

    @property
    def evals(self) -> np.ndarray:
        return self.aov[..., 1]

    @property
    def crossings(self) -> np.ndarray:
        return self.aov[..., 2]

    @property
    def alpha(self) -> np.ndarray:
        return self.rgba[..., 3]

    def save(self, folder: str | None, name: str) -> None:
        if folder:
            vtex.Image(self.rgba.copy()).save(os.path.join(folder, name + ".png"))


def pixel_directions(camera: vtex.Camera, width: int, height: int, xs, ys) -> np.ndarray:
    """Unit primary-ray directions through pixel centres, exactly as the core's render_rows."""
    return camera.ray(np.stack([xs, ys], -1), (width, height))[1]


def _trace(frame: Frame, pick: np.ndarray):
    """trace_ray for the pixels `pick` ((N, 2) rows of (y, x)): yields (direction, record)."""
    eye = np.array(frame.scene.camera.eye, dtype=np.float64)
    D = pixel_directions(frame.scene.camera, frame.size, frame.size, pick[:, 1], pick[:, 0])
    for d in D:
        yield d, _core.trace_ray(frame.core, eye, d)


def _aborted_visits(r) -> int:
    """Cell visits of one traced ray that ended strictly inside the cell while the ray was still
    transparent: a reach_slice that did not converge ends the walk of that cell (the rest of it
    is skipped). A visit ends on the cell's boundary (U[axis] in {0, 1}) unless the ray turned
    opaque there, and an opaque ray has no later visit and a transmittance of 0. (A ray that
    hits an opaque mesh also ends with transmittance 0, so an aborted last visit before a mesh
    is not seen.)"""
    cells, axes, U = r["cell"], r["axis"], r["U"]
    n, out = len(cells), 0
    for j in range(n):
        if j + 1 < n and cells[j + 1] == cells[j]:
            continue
        on_face = U[3 * j + axes[j]] in (0.0, 1.0)
        if not on_face and (j + 1 < n or r["transmittance"] > 0):
            out += 1
    return out


def account_evals(frame: Frame) -> dict:
    """Where the evaluations of the whole image go: trace_ray for every pixel that spent any or
    crossed a slice, and split them into Newton's (the per-crossing evals: 0 for a crossing in
    closed form, ExactStepper; one per iteration else, `extra` counting those past the first),
    the rest (entry refinement, J for shading, shadow rays: total_evals - sum of the
    per-crossing evals) on rays whose walks went through, and everything spent on rays with a
    failed walk (aborted inside a cell) or with evaluations but no crossing at all (entry
    refinement that failed, or a first reach_slice that ran out of iterations: its 30
    evaluations never reach a crossing record). `fallbacks` counts the crossings of
    closed-form cells that Newton had to find."""
    pick = np.argwhere((frame.evals > 0) | (frame.crossings > 0))
    acc = dict(rays=0, crossings=0, evals=0, extra=0, entry_clean=0, failed_evals=0, aborted_rays=0,
               aborted_visits=0, dropped_rays=0, dropped_30=0, opaque_rays=0, opaque_entry=0, through_rays=0,
               through_entry=0, zeros=0, ones=0, twos=0, threeplus=0, newton=0, fallbacks=0,
               all_crossings=0, walk_evals=0)
    for _, r in _trace(frame, pick):
        ev = r["evals"]
        n, walk, tot = len(ev), sum(ev), int(r["total_evals"])
        acc["rays"] += 1
        acc["crossings"] += n  # the primary walk's, recorded
        acc["all_crossings"] += int(r["total_crossings"])  # and its shadow rays'
        acc["evals"] += tot
        acc["fallbacks"] += int(r["fallbacks"])
        acc["walk_evals"] += walk
        acc["newton"] += sum(1 for e in ev if e > 0)
        acc["extra"] += sum(e - 1 for e in ev if e > 1)
        for e in ev:
            if e == 0:
                acc["zeros"] += 1
            elif e == 1:
                acc["ones"] += 1
            elif e == 2:
                acc["twos"] += 1
            else:
                acc["threeplus"] += 1
        ab = _aborted_visits(r) if n else 0
        if n == 0:
            acc["dropped_rays"] += 1
            acc["dropped_30"] += tot >= 30
            acc["failed_evals"] += tot
        elif ab:
            acc["aborted_rays"] += 1
            acc["aborted_visits"] += ab
            acc["failed_evals"] += tot - walk
        else:
            acc["entry_clean"] += tot - walk
            if r["transmittance"] == 0:
                acc["opaque_rays"] += 1
                acc["opaque_entry"] += tot - walk
            else:
                acc["through_rays"] += 1
                acc["through_entry"] += tot - walk
    c = max(acc["all_crossings"], 1)  # per crossing, as the image's figure
    acc.update(evals_per_crossing=acc["evals"] / c, per_crossing_one=acc["newton"] / c,
               per_crossing_extra_2plus=acc["extra"] / c, per_crossing_entry=acc["entry_clean"] / c,
               per_crossing_failed=acc["failed_evals"] / c,
               entry_per_opaque_ray=acc["opaque_entry"] / max(acc["opaque_rays"], 1),
               entry_per_through_ray=acc["through_entry"] / max(acc["through_rays"], 1),
               aov_evals=int(frame.evals.astype(np.int64).sum()),
               aov_crossings=int(frame.crossings.astype(np.int64).sum()))
    acc["mismatch"] = max(abs(acc["evals"] - acc["aov_evals"]) / max(acc["aov_evals"], 1),
                          abs(acc["all_crossings"] - acc["aov_crossings"]) / max(acc["aov_crossings"], 1))
    return acc


def check_crossings(frame: Frame, n_rays: int, seed: int = 0) -> dict:
    """Trace `n_rays` pixel rays that cross a cell (picked at random among the image's pixels
    with crossings) with trace_ray, and check every recorded crossing against an independent
    tight inverse of its cell: U must equal inverse(eye + t D, U0=U, tol=1e-13).U (and the
    closed-form inverse where the kind has one)."""
    scene = frame.scene
    cells = [T for shell in scene.shells for T in shell.deformations]
    hit = np.argwhere(frame.crossings > 0)
    rng = np.random.default_rng(seed)
    pick = hit[rng.choice(len(hit), size=min(n_rays, len(hit)), replace=False)] if len(hit) else hit
    eye = np.array(scene.camera.eye, dtype=np.float64)
    per_cell = {}  # cell -> lists of X, U
    crossings = 0
    for d, r in _trace(frame, pick):
        t = np.asarray(r["t"], dtype=np.float64)
        U = np.asarray(r["U"], dtype=np.float64).reshape(-1, 3)
        cell = np.asarray(r["cell"], dtype=np.int64)
        crossings += len(t)
        for c in np.unique(cell):
            m = cell == c
            bucket = per_cell.setdefault(int(c), ([], []))
            bucket[0].append(eye + t[m, None] * d)
            bucket[1].append(U[m])
    err = res = 0.0
    err_exact = None
    not_converged = 0
    for c, (Xs, Us) in per_cell.items():
        X, U = np.concatenate(Xs), np.concatenate(Us)
        T = cells[c]
        inv = T.inverse(X, U0=U, tol=1e-13)
        not_converged += int(np.count_nonzero(~inv.converged))
        err = max(err, float(np.abs(inv.U - U).max()))
        res = max(res, float(np.linalg.norm(T.forward(U) - X, axis=1).max()))
        try:
            e = float(np.abs(T.exact_inverse(X) - U).max())
            err_exact = e if err_exact is None else max(err_exact, e)
        except NotImplementedError:
            pass
    return {"rays": int(len(pick)), "crossings": int(crossings), "max_error": err,
            "max_error_closed_form": err_exact, "max_residual_scene": res,
            "tight_inverse_not_converged": not_converged}


def image_figures(frame: Frame, t: dict) -> dict:
    ev, cr = float(frame.evals.sum(dtype=np.float64)), float(frame.crossings.sum(dtype=np.float64))
    px = frame.size * frame.size
    return {"seconds": t["best"], "seconds_median": t["median"], "rays_per_second": px / t["best"],
            "evals": ev, "crossings": cr, "evals_per_crossing": ev / cr if cr else float("nan"),
            "pixels_with_crossings": int(np.count_nonzero(frame.crossings > 0)),
            "pixels_with_evals_but_no_crossing": int(np.count_nonzero((frame.crossings == 0) & (frame.evals > 0))),
            "evals_on_pixels_without_crossing": float(frame.evals[frame.crossings == 0].sum(dtype=np.float64)),
            "crossings_per_hit_pixel": cr / max(np.count_nonzero(frame.crossings > 0), 1)}


def mark(ok: bool | None) -> str:
    return "" if ok is None else ("  [meets target]" if ok else "  [MISSES target]")


def table(title: str, rows: list[tuple[str, str]]) -> None:
    print(f"\n== {title}")
    w = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"  {k:<{w}}  {v}")


def fmt_s(s: float) -> str:
    return f"{s * 1e3:8.1f} ms"


def one_light_scene(camera, cell, texel, kappa, meshes=()) -> vtex.Scene:
    return vtex.Scene(camera=camera, shells=[vtex.Shell.from_cells(cell, texel, kappa=kappa, specular=0.35,
                                                                   shininess=40.0)],
                      meshes=list(meshes), lights=[vtex.DirectionalLight((0.4, 0.8, -0.6), intensity=0.9)])


_PROBE = """
import numpy as np, pyvista as pv
g = pv.ImageData(dimensions=(8, 8, 8))
g.point_data["d"] = np.linspace(0, 1, 512)
pl = pv.Plotter(off_screen=True, window_size=(64, 64))
pl.add_volume(g, scalars="d", mapper="fixed_point", show_scalar_bar=False)
pl.show(auto_close=False)
img = pl.screenshot(None, return_img=True)
print("window", pl.render_window.GetClassName(), "spread", int(img.max()) - int(img.min()))
"""


def _probe_vtk() -> str | None:
    """Render a tiny volume off screen in a child process (a broken OpenGL context can abort the
    process rather than raise); returns why the VTK section must be skipped, or None."""
    import subprocess
    try:
        r = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=120,
                           env=os.environ.copy())
    except subprocess.TimeoutExpired:
        return "a tiny off-screen VTK render did not finish in 120 s"
    import re
    lines = re.sub(r"\x1b\[[0-9;]*m", "", r.stderr).strip().splitlines()
    tail = (lines or ["no message"])[-1][:300]
    window = os.environ.get("VTK_DEFAULT_OPENGL_WINDOW")
    if r.returncode != 0:
        if "No module named" in r.stderr:
            return f"pyvista/vtk not importable ({tail})"
        how = f"killed by signal {-r.returncode}" if r.returncode < 0 else f"exit status {r.returncode}"
        return f"off-screen VTK rendering failed with VTK_DEFAULT_OPENGL_WINDOW={window} ({how}): {tail}"
    words = r.stdout.split()
    if "spread" not in words or words[words.index("spread") + 1] == "0":
        return (f"off-screen VTK rendering with VTK_DEFAULT_OPENGL_WINDOW={window} gave a blank picture "
                f"({r.stdout.strip()!r})")
    return None


# ---------------------------------------------------------------------------------------------
# Sections

class Bench:
    def __init__(self, args):
        self.args = args
        self.size = args.size
        self.res = 32 if args.quick else 128  # texel resolution
        self.n_rays = 50 if args.quick else 300
        self._texel = None
        self.out = {}

    def reproduce(self, *sections: str) -> str:
        a = self.args
        cmd = ["python", "tools/bench.py", "--size", str(a.size), "--repeat", str(a.repeat),
               "--threads", str(a.threads)]
        if a.quick:
            cmd.append("--quick")
        if "crawl" in sections:
            if a.crawl_width:
                cmd += ["--crawl-width", str(a.crawl_width)]
            if list(a.crawl_scenes) != list(CRAWL_SCENES):
                cmd += ["--crawl-scenes", *a.crawl_scenes]
        for name in sections:
            cmd += ["--only", name]
        return shlex.join(cmd)

    @property
    def texel(self) -> vtex.Texel:
        if self._texel is None:
            t0 = time.perf_counter()
            self._texel = vtex.demo.demo_texel(self.res)
            self.out.setdefault("setup", {})["demo_texel_build_seconds"] = time.perf_counter() - t0
        return self._texel

    # -- 1 ------------------------------------------------------------------------------------
    def demo(self):
        a = self.args
        frame = Frame(vtex.demo.demo_scene(self.res, texel=self.texel), self.size)
        t = frame.time(a.threads, a.repeat)
        frame.save(a.save, "demo")
        fig = image_figures(frame, t)
        chk = check_crossings(frame, self.n_rays)
        acc = account_evals(frame)
        fig.update(pack_seconds=frame.pack_seconds, check=chk, accounting=acc)
        self.out["demo"] = fig
        table(f"demo: vtex.demo.demo_scene({self.res}) at {self.size}x{self.size}, curved rays, "
              f"{a.threads} thread(s)   [{self.reproduce('demo')}]", [
            ("render (best of %d)" % a.repeat, f"{fmt_s(t['best'])}   (median {fmt_s(t['median']).strip()}; "
                                                f"pack + BVH {frame.pack_seconds * 1e3:.1f} ms, not included)"),
            ("primary rays / s", f"{fig['rays_per_second'] / 1e6:8.2f} M   (pixels / seconds, floor and shadow "
                                 f"rays included)"),
            ("T/J evals / crossing", f"{fig['evals_per_crossing']:8.3f}     (whole image: {fig['evals']:.0f} evals / "
                                     f"{fig['crossings']:.0f} crossings, shadow rays included)"),
            ("pixels with crossings", f"{fig['pixels_with_crossings']:8d}     "
                                      f"({fig['crossings_per_hit_pixel']:.1f} crossings each)"),
            *self._check_rows(chk, acc, no_mesh=False),
        ])

    def _check_rows(self, chk: dict, acc: dict, no_mesh: bool) -> list[tuple[str, str]]:
        closed = ("" if chk["max_error_closed_form"] is None
                  else f"; vs closed-form inverse {chk['max_error_closed_form']:.2e}")
        rows = [
            ("exactness: sampled rays", f"{chk['rays']:8d}     ({chk['crossings']} crossings, each checked with "
                                        f"inverse(eye + t D, U0=U, tol=1e-13); {chk['tight_inverse_not_converged']} "
                                        f"not converged)"),
            ("  max crossing error", f"{chk['max_error']:8.2e}     texel units{closed}; |T(U) - X| <= "
                                     f"{chk['max_residual_scene']:.1e}" + mark(chk["max_error"] < 1e-6)),
            ("evals, whole image", f"{acc['evals_per_crossing']:8.3f}     = {acc['per_crossing_one']:.3f} "
                                   f"(Newton's first) + {acc['per_crossing_extra_2plus']:.3f} (Newton's 2+) + "
                                   f"{acc['per_crossing_entry']:.3f} (entry refinement, J for shading"
                                   f"{'' if no_mesh else ', shadow rays'}) + "
                                   f"{acc['per_crossing_failed']:.3f} (rays with a failed walk or entry), "
                                   f"per crossing"),
            ("  stepper evals / crossing", f"{acc['walk_evals'] / max(acc['crossings'], 1):8.3f}     (Newton's "
                                           f"iterations per crossing of the primary walks, entry and shading aside; "
                                           f"target: 0 in closed form, <= 1.3 by Newton)"),
            ("  crossings by evals", f"0: {acc['zeros'] / max(acc['crossings'], 1):.1%}   "
                                     f"1: {acc['ones'] / max(acc['crossings'], 1):.1%}   "
                                     f"2: {acc['twos'] / max(acc['crossings'], 1):.1%}   "
                                     f"3+: {acc['threeplus'] / max(acc['crossings'], 1):.1%}   "
                                     f"(trace_ray of all {acc['rays']} pixels that cross or spend evals; "
                                     f"its totals differ from the render's AOVs by {acc['mismatch']:.1e})"),
            ("  Newton fallbacks", f"{acc['fallbacks']:8d}     crossings of trilinear, prism and affine cells "
                                   f"not in closed form ({acc['fallbacks'] / max(acc['all_crossings'], 1):.3%} of all, "
                                   f"shadow rays' included; target < 0.1 %)"
                                   + mark(acc['fallbacks'] <= 1e-3 * acc['all_crossings'])),
        ]
        if no_mesh:
            rows.append(("  entry evals per ray", f"{acc['entry_per_opaque_ray']:8.2f}     on rays stopped opaque "
                                                  f"inside the cell, {acc['entry_per_through_ray']:.2f} on rays that "
                                                  f"leave it (these also refine their exit-face hit)"))
        rows.append(("  failed walks", f"{acc['aborted_rays']:8d}     rays whose walk stopped inside a cell on a "
                                       f"transparent ray; {acc['dropped_rays']} rays with evals but no crossing "
                                       f"({acc['dropped_30']} of them spent >= 30"
                                       + (": a reach_slice out of iterations)" if no_mesh else
                                          ", shadow rays included)")))
        return rows

    # -- 2 ------------------------------------------------------------------------------------
    def twist(self):
        a = self.args
        camera = vtex.Camera(eye=(0.5, -2.4, 0.3), target=(0.5, 0.5, 0.3), fov=32.0)  # level with the content
        cell = vtex.deform.Twist(rate=1.5)
        out = {}
        for kappa in (600.0, 50.0):
            frame = Frame(one_light_scene(camera, cell, self.texel, kappa), self.size)
            t = frame.time(a.threads, a.repeat)
            frame.save(a.save, f"twist_kappa{kappa:g}")
            fig = image_figures(frame, t)
            chk = check_crossings(frame, self.n_rays)
            acc = account_evals(frame)
            fig.update(check=chk, accounting=acc)
            out[f"kappa_{kappa:g}"] = fig
            table(f"twist: one Twist(rate=1.5) cell, demo texel {self.res}^3, side view, kappa={kappa:g}, "
                  f"{self.size}x{self.size}, {a.threads} thread(s)   [{self.reproduce('twist')}]", [
                ("render (best of %d)" % a.repeat, f"{fmt_s(t['best'])}   (median {fmt_s(t['median']).strip()})"),
                ("primary rays / s", f"{fig['rays_per_second'] / 1e6:8.2f} M   ({fig['pixels_with_crossings']} of "
                                     f"{self.size ** 2} pixels cross the cell)"),
                ("T/J evals / crossing", f"{fig['evals_per_crossing']:8.3f}     (whole image; target <= 1.5; a plain "
                                         f"prototype spends 2.2-2.4)" + mark(fig["evals_per_crossing"] <= 1.5)),
                ("crossings per hit pixel", f"{fig['crossings_per_hit_pixel']:8.1f}"),
                *self._check_rows(chk, acc, no_mesh=True),
            ])
        out["coverage"] = cov = self._coverage(camera, cell)
        table(f"twist: coverage of a solid Twist(rate=1.5) cell (one-leaf texel of density 1), "
              f"{cov['size']}x{cov['size']}", [
            ("pixels whose ray truly enters", f"{cov['truth_hit']:8d}     (closed-form inverse sampled every "
                                              f"{cov['step']:.1e} along each ray, >= 3 samples inside)"),
            ("  rendered transparent (holes)", f"{cov['holes']:8d}     ({cov['holes_no_crossing']} with no crossing "
                                               f"at all, {cov['holes'] - cov['holes_no_crossing']} with an aborted "
                                               f"walk)" + mark(cov["holes"] == 0)),
            ("pixels rendered opaque", f"{cov['rendered_hit']:8d}     (of which {cov['false_hits']} where no sample "
                                       f"lies inside the cell)"),
        ])
        self.out["twist"] = out

    def _coverage(self, camera, cell) -> dict:
        """Render a solid twisted cell small and compare its alpha with ray/cell intersection
        found by sampling the closed-form inverse along every pixel ray."""
        size = 48 if self.args.quick else 128
        solid = vtex.Texel.from_grid(np.ones((2, 2, 2)))
        frame = Frame(one_light_scene(camera, cell, solid, 600.0), size).render(self.args.threads)
        frame.save(self.args.save, "twist_solid")
        ys, xs = np.mgrid[0:size, 0:size].reshape(2, -1)
        D = pixel_directions(camera, size, size, xs, ys)
        eye = np.array(camera.eye)
        # The cell lies within the ball of radius sqrt(3)/2 about (0.5, 0.5, 0.5) (radius sqrt(2)/2 about
        # the axis, half height 1/2): sample that span of every ray.
        dist = float(np.linalg.norm(eye - 0.5))
        t = np.arange(dist - 0.87, dist + 0.87, 1e-3)
        step = t[1] - t[0]
        inside_count = np.zeros(len(D), np.int64)
        for lo in range(0, len(D), 512):
            d = D[lo:lo + 512]
            X = (eye[None, None] + t[None, :, None] * d[:, None]).reshape(-1, 3)
            U = cell.exact_inverse(X).reshape(len(d), len(t), 3)
            inside_count[lo:lo + 512] = np.all((U >= 0) & (U <= 1), axis=2).sum(1)
        truth = inside_count >= 3
        alpha = frame.alpha.reshape(-1)
        rendered = alpha > 0.5
        holes = truth & ~rendered
        no_cross = holes & (frame.crossings.reshape(-1) == 0)
        return {"size": size, "step": float(step), "truth_hit": int(truth.sum()), "holes": int(holes.sum()),
                "holes_no_crossing": int(no_cross.sum()), "rendered_hit": int(rendered.sum()),
                "false_hits": int((rendered & (inside_count == 0)).sum()),
                "hole_pixels": [[int(i // size), int(i % size)] for i in np.flatnonzero(holes)[:20]]}

    # -- 3 ------------------------------------------------------------------------------------
    def curved_vs_straight(self):
        a = self.args
        demo = vtex.demo.demo_scene(self.res, texel=self.texel)
        shell = demo.shells[0]
        origins = ([-1.35, 0.0, 0.0], [0.25, 0.0, 0.0])  # the demo's two cells
        lowered = vtex.Mesh.plane(center=(0.0, 0.6, -0.01), size=7.0, tiles=14,
                                  colors=((0.78, 0.76, 0.72), (0.52, 0.52, 0.58)), specular=0.05)
        variants = {"demo floor": demo.meshes,        # z = 0: the cells' bottom faces lie on it
                    "floor 0.01 lower": [lowered],    # shadow rays start outside the cells
                    "no floor": []}

        def scene(cells, meshes):
            sh = vtex.Shell.from_cells(cells, self.texel, kappa=shell.kappa, specular=shell.specular,
                                       shininess=shell.shininess)
            return vtex.Scene(camera=demo.camera, shells=[sh], meshes=meshes, lights=demo.lights,
                              ambient=demo.ambient, background=demo.background)

        configs = {"straight: Affine cells, mode=straight": ([vtex.deform.Affine.box(o, [1, 1, 1]) for o in origins],
                                                             "straight"),
                   "identity Trilinear.box, curved": ([vtex.deform.Trilinear.box(o, [1, 1, 1]) for o in origins],
                                                      "curved"),
                   "Affine cells, curved": ([vtex.deform.Affine.box(o, [1, 1, 1]) for o in origins], "curved"),
                   "distorted demo cells, curved": (list(shell.deformations), "curved")}
        out, secs, ratios = {}, {}, {}
        for vname, meshes in variants.items():
            frames = {k: Frame(scene(cells, meshes), self.size, mode) for k, (cells, mode) in configs.items()}
            ts = {k: fr.time(a.threads, a.repeat) for k, fr in frames.items()}
            slug = vname.replace(" ", "_").replace(".", "")
            for i, fr in enumerate(frames.values()):
                fr.save(a.save, f"cvs_{slug}_{i}")
            keys = list(configs)
            base = ts[keys[0]]["best"]
            r = {"(a) identity Trilinear curved / straight": ts[keys[1]]["best"] / base,
                 "(b) distorted curved / undistorted straight": ts[keys[3]]["best"] / base,
                 "    Affine curved / straight": ts[keys[2]]["best"] / base}
            diff = float(np.abs(frames[keys[1]].rgba - frames[keys[0]].rgba).max())
            secs[vname], ratios[vname] = ts, r
            out[slug] = {"seconds": {k: v["best"] for k, v in ts.items()},
                         "seconds_median": {k: v["median"] for k, v in ts.items()},
                         "ratio_a_identity_trilinear_curved_over_straight":
                             r["(a) identity Trilinear curved / straight"],
                         "ratio_b_distorted_curved_over_undistorted_straight":
                             r["(b) distorted curved / undistorted straight"],
                         "ratio_affine_curved_over_straight": r["    Affine curved / straight"],
                         "max_rgba_diff_identity_curved_vs_straight": diff}
        self.out["curved_vs_straight"] = out
        cols = list(variants)
        w = max(len(k) for k in [*configs, *next(iter(ratios.values()))]) + 2
        print(f"\n== curved_vs_straight: the demo's camera, lights and cells (undistorted: Affine.box / identity "
              f"Trilinear.box at the same places), {self.size}x{self.size}, {a.threads} thread(s); target "
              f"curved/straight <= 1.5   [{self.reproduce('curved_vs_straight')}]")
        print("  " + " " * w + "".join(f"{c:>18}" for c in cols))
        for k in configs:
            print(f"  {k:<{w}}" + "".join(f"{fmt_s(secs[c][k]['best']):>18}" for c in cols))
        for k in next(iter(ratios.values())):
            cells_ = "".join(f"{ratios[c][k]:>17.2f}x" for c in cols)
            tgt = "" if k.startswith("    ") else "   " + " ".join(
                "ok" if ratios[c][k] <= 1.5 else "MISS" for c in cols)
            print(f"  {k:<{w}}" + cells_ + tgt)
        print(f"  {'max |RGBA| diff, (a) vs straight':<{w}}" + "".join(
            f"{out[c.replace(' ', '_').replace('.', '')]['max_rgba_diff_identity_curved_vs_straight']:>18.1e}"
            for c in cols))
        print("  (demo floor: the floor z = 0 is the cells' bottom face, so shadow rays from the floor under a cell "
              "start inside it; 'floor 0.01 lower' avoids that case, 'no floor' times primary rays alone)")

    # -- 4 ------------------------------------------------------------------------------------
    def vtk(self):
        a = self.args
        title = (f"vtk: vtex straight vs VTK vtkFixedPointVolumeRayCastMapper (CPU), {self.res}^3, "
                 f"{self.size}x{self.size}, {a.threads} thread(s)   [{self.reproduce('vtk')}]")
        problem = _probe_vtk()
        if problem:
            table(title, [("skipped", problem)])
            self.out["vtk"] = {"skipped": problem}
            return
        import pyvista as pv
        import vtk as _vtk
        n, kappa = self.res, 600.0
        camera = vtex.Camera(eye=(0.5, -1.7, 1.2), target=(0.5, 0.5, 0.3), fov=38.0)
        light = vtex.DirectionalLight((0.4, 0.8, -0.6), intensity=0.9)
        scene = vtex.Scene(camera=camera, lights=[light],
                           shells=[vtex.Shell.from_cells(vtex.deform.Affine.box([0, 0, 0], [1, 1, 1]), self.texel,
                                                         kappa=kappa, specular=0.2, shininess=10.0)])
        frame = Frame(scene, self.size, "straight")
        t_vtex = frame.time(a.threads, a.repeat)
        frame.save(a.save, "vtk_vtex_straight")

        # Point data at voxel centres: VTK interpolates between sample points, and pyvista's
        # add_volume turns cell data into point data anyway (averaging 8 cells per point).
        density = self.texel.level(self.texel.levels)["density"]
        grid = pv.ImageData(dimensions=(n, n, n), spacing=(1 / n,) * 3, origin=(0.5 / n,) * 3)
        grid.point_data["density"] = np.asarray(density, np.float32).ravel(order="F")
        try:
            t0 = time.perf_counter()
            pl = pv.Plotter(off_screen=True, window_size=(self.size, self.size), lighting="none")
            pl.background_color = scene.background
            pl.add_light(pv.Light(position=tuple(-np.array(light.direction)), focal_point=(0, 0, 0),
                                  light_type="scene light", positional=False, intensity=light.intensity))
            vol = pl.add_volume(grid, scalars="density", mapper="fixed_point", shade=True, show_scalar_bar=False,
                                ambient=0.15, diffuse=0.85, specular=0.2, specular_power=10.0)
            prop, mapper = vol.prop, vol.mapper
            # Opacity per sample of length 1/n matching vtex's tau = kappa * rho * |dU|.
            opacity = _vtk.vtkPiecewiseFunction()
            for x in np.linspace(0, 1, 65):
                opacity.AddPoint(float(x), float(1 - np.exp(-kappa * x / n)))
            colour = _vtk.vtkColorTransferFunction()
            colour.AddRGBPoint(0.0, 0.8, 0.8, 0.8)
            colour.AddRGBPoint(1.0, 0.8, 0.8, 0.8)
            prop.SetScalarOpacity(opacity)
            prop.SetColor(colour)
            prop.SetScalarOpacityUnitDistance(1 / n)
            prop.SetInterpolationTypeToLinear()
            prop.ShadeOn()
            mapper.SetSampleDistance(1 / n)
            mapper.SetImageSampleDistance(1.0)
            mapper.AutoAdjustSampleDistancesOff()
            mapper.SetNumberOfThreads(a.threads)
            pl.camera.position = camera.eye
            pl.camera.focal_point = camera.target
            pl.camera.up = camera.up
            pl.camera.view_angle = camera.fov  # vertical, as vtex's
            pl.camera.clipping_range = (0.1, 10.0)
            pl.show(auto_close=False)  # creates the window and renders once
            first = time.perf_counter() - t0
            win = pl.render_window
            shot = pl.screenshot(os.path.join(a.save, "vtk_fixed_point.png") if a.save else None,
                                 return_img=True)
        except Exception as exc:  # no EGL / OpenGL context in this environment
            msg = f"VTK off-screen rendering failed ({type(exc).__name__}: {exc}); " \
                  f"VTK_DEFAULT_OPENGL_WINDOW={os.environ.get('VTK_DEFAULT_OPENGL_WINDOW')}"
            table(title, [("skipped", msg)])
            self.out["vtk"] = {"skipped": msg}
            return
        covered = float(np.mean(np.any(np.abs(shot.astype(np.float64) - np.asarray(scene.background) * 255) > 8,
                                       axis=-1)))
        if covered < 0.01:
            msg = "VTK rendered an empty picture (off-screen OpenGL context unusable?); timings would be meaningless"
            table(title, [("skipped", msg)])
            self.out["vtk"] = {"skipped": msg}
            pl.close()
            return
        def render_vtk():
            pl.camera.Modified()  # make sure the mapper casts again
            win.Render()

        t_vtk = timed(render_vtk, a.repeat)
        cls = mapper.GetClassName()
        win_cls = win.GetClassName()
        pl.close()
        ratio = t_vtex["best"] / t_vtk["best"]
        vtex_cov = float(np.mean(frame.alpha > 0.5))
        self.out["vtk"] = {
            "vtex_straight_seconds": t_vtex["best"], "vtex_straight_seconds_median": t_vtex["median"],
            "vtk_seconds": t_vtk["best"], "vtk_seconds_median": t_vtk["median"], "vtk_first_render_seconds": first,
            "ratio_vtex_over_vtk": ratio, "vtk_mapper": cls, "vtk_window": win_cls,
            "vtk_sample_distance": 1 / n, "vtk_shade": True, "vtk_threads": a.threads,
            "vtex_pixels_covered": vtex_cov, "vtk_pixels_covered": covered}
        table(title, [
            ("vtex straight (best of %d)" % a.repeat, f"{fmt_s(t_vtex['best'])}   one Affine cell holding the "
                                                      f"texel, one directional light, no mesh"),
            ("VTK Render() (best of %d)" % a.repeat, f"{fmt_s(t_vtk['best'])}   after a warm-up; window creation, "
                                                     f"upload and gradients: first render {first:.2f} s, excluded"),
            ("vtex / VTK time", f"{ratio:8.2f}x     (<= 1: vtex at least as fast)" + mark(ratio <= 1.0)),
            ("pixels covered", f"vtex {vtex_cov:.1%}, VTK {covered:.1%} (same camera: eye {camera.eye}, "
                               f"target {camera.target}, vertical fov {camera.fov:g})"),
            ("vtex computes", "octree walk along the straight ray, exact crossings of every leaf (no sampling "
                              "step), piecewise-constant density, tau = kappa rho |dU|, Phong with the voxels' "
                              "stored normals, early stop at T < 1e-4"),
            ("VTK computes", f"{cls} on {n}^3 point data at voxel centres (origin 0.5/n, spacing 1/n; the "
                             f"texel's finest-level density), trilinear interpolation, sample distance 1/n = "
                             f"{1 / n:.4g} (one voxel), image sample distance 1, auto-adjust off, shade on "
                             f"(gradient normals, 1 light), opacity 1-exp(-kappa rho / n) per 1/n, early ray "
                             f"termination; {win_cls}"),
        ])

    # -- 5 ------------------------------------------------------------------------------------
    def threads(self):
        a = self.args
        one = Frame(vtex.demo.demo_scene(self.res, texel=self.texel), self.size)
        many = Frame(one.scene, self.size)
        # interleaved, one and n threads in turn: a slow spell of the machine slows both alike
        t = timed_together({"1": lambda: one.render(1), "n": lambda: many.render(a.threads)}, max(a.repeat, 5))
        t1, tn = t["1"], t["n"]
        same = bool(np.array_equal(one.rgba, many.rgba) and np.array_equal(one.aov, many.aov))
        speedup = t1["best"] / tn["best"]
        self.out["threads"] = {"seconds_1": t1["best"], f"seconds_{a.threads}": tn["best"], "threads": a.threads,
                               "speedup": speedup, "efficiency": speedup / a.threads, "same_image": same,
                               "cpu_count": os.cpu_count()}
        table(f"threads: demo scene at {self.size}x{self.size}   [{self.reproduce('threads')}]", [
            ("1 thread", f"{fmt_s(t1['best'])}   (best of {len(t1['times'])}, interleaved; median "
                         f"{fmt_s(t1['median']).strip()})"),
            (f"{a.threads} threads", f"{fmt_s(tn['best'])}   (median {fmt_s(tn['median']).strip()})"),
            ("speed-up", f"{speedup:8.2f}x     (efficiency {speedup / a.threads:.0%} of {a.threads} threads, "
                         f"{os.cpu_count()} cores; target >= 0.9 x threads on an idle machine)"
                         + mark(speedup >= 0.9 * a.threads)),
            ("same image and AOVs", "yes" if same else "NO: the image depends on the thread count"),
        ])

    # -- 6 ------------------------------------------------------------------------------------
    def voxelize(self):
        """Each job runs in a fresh child process: its peak RSS (wait4) is its own."""
        resolutions = (32, 64) if self.args.quick else (128, 256, 512)
        mesh_code = ("import trimesh, time, json, numpy as np\n"
                     "mesh = trimesh.creation.torus(1.0, 0.35, major_sections=320, minor_sections=160)\n")
        jobs = {
            "baseline": "t = time.perf_counter()\n",
            "vtex": "import vtex\nt = time.perf_counter()\ntex = vtex.Texel.from_mesh(mesh, resolution={n})\n"
                    "extra = dict(volume=float(tex.density[0]) / tex.metadata['scale'][0] ** 3)\n",
            "trimesh": "t = time.perf_counter()\nv = mesh.voxelized(pitch=float(mesh.extents.max()) / {n}).fill()\n"
                       "extra = dict(volume=float(v.filled_count) * v.pitch[0] ** 3)\n",
        }
        rows, out = [], {}
        for n in resolutions:
            res = {}
            for name, body in jobs.items():
                code = mesh_code + body.format(n=n) + (
                    "print(json.dumps(dict(seconds=time.perf_counter() - t, faces=len(mesh.faces), "
                    "true_volume=float(mesh.volume), **(extra if 'extra' in dir() else {}))))")
                fig, error = run_child(code)
                if error:
                    rows.append((f"{name} {n}^3", f"FAILED: {error}"))
                    continue
                res[name] = fig
            out[n] = res
            if {"vtex", "trimesh", "baseline"} <= res.keys():
                v, t, b = res["vtex"], res["trimesh"], res["baseline"]
                rows += [
                    (f"{n}^3 vtex from_mesh", f"{fmt_s(v['seconds'])}   peak {v['peak_rss_mb']:.0f} MB; volume "
                                              f"error {v['volume'] / v['true_volume'] - 1:+.3%} (fractional coverage, "
                                              f"normals, albedo)"),
                    (f"{n}^3 trimesh fill", f"{fmt_s(t['seconds'])}   peak {t['peak_rss_mb']:.0f} MB; volume error "
                                            f"{t['volume'] / t['true_volume'] - 1:+.2%} (binary occupancy)"),
                    (f"{n}^3 vtex / trimesh", f"{v['seconds'] / t['seconds']:8.2f}x time   (process baseline "
                                              f"{b['peak_rss_mb']:.0f} MB: Python, numpy, trimesh and the mesh)"),
                ]

        faces = next(iter(next(iter(out.values())).values()))["faces"] if out else 0
        self.out["voxelize"] = out
        table(f"voxelize: a torus of {faces} triangles   [{self.reproduce('voxelize')}]", rows)



    # -- 7 ------------------------------------------------------------------------------------
    def scale(self):
        """The curved route's memory must grow with cells, not with instances x voxels."""
        a = self.args
        counts = (100, 1_000) if a.quick else (100, 1_000, 10_000, 100_000)
        size = min(self.size, 384)
        cap_gb = 12.0  # of this machine's memory: the explicit route gets this much address space
        res = 32 if a.quick else 64
        common = (
            "import json, os, time, numpy as np\n"
            "os.environ.setdefault('VTK_DEFAULT_OPENGL_WINDOW', 'vtkEGLRenderWindow')\n"
            "import vtex\n"
            f"tex = vtex.author.strands(vtex.author.tuft(count=40, seed=3, spread=0.45, height=0.9), radius=0.02, "
            f"resolution={res})\n"
            "k = int(round({n} ** 0.5))\n"
            "t0 = time.perf_counter()\n"
            "shell = vtex.Shell.from_surface(vtex.surfaces.plane(size=4.0, cells=(k, k)), 3.2 / k, tex, kappa=60,\n"
            "                                rotations=False)\n"
            "cam = vtex.Camera(eye=(0.0, -4.2, 3.2), target=(0.0, 0.3, 0.0), fov=40)\n"
            "t_build = time.perf_counter() - t0\n")
        curved = common + (
            "scene = vtex.Scene(camera=cam, shells=[shell], lights=[vtex.DirectionalLight()])\n"
            "t0 = time.perf_counter()\n"
            f"img = vtex.render(scene, {size}, {size}, threads={a.threads})\n"
            "print(json.dumps(dict(build=t_build, seconds=time.perf_counter() - t0, cells=len(shell.deformations),\n"
            "                      coverage=float(np.mean(img.rgba[..., 3] > 0.5)))))\n")
        explicit = common + (
            "import resource\n"
            f"resource.setrlimit(resource.RLIMIT_AS, ({int(cap_gb * 2 ** 30)}, resource.RLIM_INFINITY))\n"
            "import pyvista as pv\n"
            "t0 = time.perf_counter()\n"
            "mesh = shell.extract_mesh()\n"
            "t_extract = time.perf_counter() - t0\n"
            f"pl = pv.Plotter(off_screen=True, window_size=({size}, {size}))\n"
            "pl.add_mesh(pv.wrap(mesh), color='white')\n"
            "pl.camera.position, pl.camera.focal_point, pl.camera.up = cam.eye, cam.target, cam.up\n"
            "pl.camera.view_angle = cam.fov\n"
            "shot = pl.screenshot(return_img=True)\n"
            "print(json.dumps(dict(build=t_build, extract=t_extract, seconds=time.perf_counter() - t0,\n"
            "                      triangles=len(mesh.faces))))\n")
        rows, out, ran_out = [], {}, None
        for n in counts:
            fig_c, err_c = run_child(curved.replace("{n}", str(n)))
            fig_e, err_e = (None, "skipped: it ran out at a smaller count") if ran_out else \
                run_child(explicit.replace("{n}", str(n)))
            if err_e and not ran_out and ("MemoryError" in err_e or "bad_alloc" in err_e or "memory" in err_e.lower()):
                ran_out = n
            out[n] = {"curved": fig_c or {"error": err_c}, "explicit": fig_e or {"error": err_e}}
            cur = (f"{fmt_s(fig_c['seconds'])} render + {fig_c['build']:.2f} s build, peak "
                   f"{fig_c['peak_rss_mb']:.0f} MB" if fig_c else f"FAILED: {err_c}")
            exp = (f"{fmt_s(fig_e['seconds'])} ({fig_e['extract']:.1f} s extract), peak {fig_e['peak_rss_mb']:.0f} MB, "
                   f"{fig_e['triangles']:,} triangles" if fig_e else f"{'ran out of memory' if ran_out == n else ''} "
                   f"{err_e[-160:]}")
            rows += [(f"{n:>7,} instances curved", cur), (f"{n:>7,} instances explicit", exp)]
        ok = [n for n in counts if "peak_rss_mb" in out[n]["curved"]]
        if len(ok) >= 2:
            lo, hi = out[ok[0]]["curved"], out[ok[-1]]["curved"]
            per_cell = (hi["peak_rss_mb"] - lo["peak_rss_mb"]) / (ok[-1] - ok[0]) * 1024
            rows.append(("curved memory per cell", f"{per_cell:.2f} kB (from {ok[0]:,} to {ok[-1]:,} cells); one "
                                                   f"{res}^3 texel for all"))
        rows.append(("explicit route", f"runs out of its {cap_gb:g} GB cap at {ran_out:,} instances" if ran_out else
                     f"did not run out up to {counts[-1]:,} instances under a {cap_gb:g} GB cap"))
        self.out["scale"] = {"counts": out, "explicit_runs_out_at": ran_out, "size": size, "texel_resolution": res,
                             "explicit_cap_gb": cap_gb}
        table(f"scale: fur over a 4x4 plane, {res}^3 tuft texel, {size}x{size}, {a.threads} thread(s)   "
              f"[{self.reproduce('scale')}]", rows)


    # -- 8 ------------------------------------------------------------------------------------
    def shading(self):
        from pathlib import Path

        from vtex.scenefile import load_scene

        a = self.args
        scene, _ = load_scene(Path(__file__).resolve().parent.parent / "gallery" / "scenes" / "fur_torus.toml")
        size = min(self.size, 384)
        runs = [("normal, no volume shadows (before)", dict(shading="normal"))]
        runs += [(f"ellipsoid, {n} samples", dict(shading="ellipsoid", samples=n)) for n in (8, 16, 32, 64)]
        runs += [("ellipsoid, 16 samples, volume shadows (after)", dict(shading="ellipsoid", samples=16,
                                                                        volume_shadows=True))]
        runs += [("sggx (analytic)", dict(shading="sggx")),
                 ("sggx (analytic), volume shadows", dict(shading="sggx", volume_shadows=True))]
        rows, out = [], {}
        frames = {name: Frame(scene, size, **opts) for name, opts in runs}
        times = timed_together({name: (lambda f=f: f.render(a.threads)) for name, f in frames.items()}, a.repeat)
        for name, opts in runs:
            frame = frames[name]
            out[name] = {"seconds": times[name]["best"], "crossings": float(frame.crossings.sum()), **opts}
            frame.save(a.save, "shading_" + name.split(",")[0].split(" ")[0] + "_" + str(opts.get("samples", "")) +
                       ("_shadows" if opts.get("volume_shadows") else ""))
        n = np.array([8, 16, 32, 64], float)
        ts = np.array([out[f"ellipsoid, {k} samples"]["seconds"] for k in (8, 16, 32, 64)])
        slope = np.polyfit(n, ts, 1)[0]
        crossings = out["ellipsoid, 16 samples"]["crossings"]
        before = out[runs[0][0]]["seconds"]
        for name, _ in runs:
            rows.append((name, f"{fmt_s(out[name]['seconds'])}   {out[name]['seconds'] / before:5.2f}x the first"))
        rows.append(("cost per sample", f"{slope / crossings * 1e9 * a.threads:.2f} ns per sample and crossing "
                                        f"(slope of time over samples, x {a.threads} threads, {crossings:.3g} "
                                        "crossings a frame)"))
        self.out["shading"] = {"runs": out, "ns_per_sample_and_crossing": slope / crossings * 1e9 * a.threads,
                               "size": size}
        table(f"shading: fur_torus.toml at {size}x{size}, {a.threads} thread(s)   [{self.reproduce('shading')}]",
              rows)

    # -- 9 ------------------------------------------------------------------------------------
    def lod(self):
        a = self.args
        fur = vtex.author.strands(vtex.author.tuft(count=120, seed=1, spread=0.45), radius=0.01,
                                  resolution=32 if a.quick else 64)
        shell = vtex.Shell.from_surface(vtex.surfaces.plane(size=40, cells=80), 0.3, fur, kappa=80)
        scene = vtex.Scene(camera=vtex.Camera(eye=(0, -30, 8), target=(0, 0, 0), fov=25), shells=[shell],
                           lights=[vtex.DirectionalLight()])
        size = min(self.size, 256)
        runs = {"64 spp, no LOD (reference)": dict(spp=64), "1 spp, no LOD": {}, "1 spp, LOD 1": dict(lod=1.0),
                "1 spp, LOD 2": dict(lod=2.0)}
        frames, out = {}, {}
        for name, opts in runs.items():
            f = Frame(scene, size, shading="ellipsoid", **opts)
            t = f.time(a.threads, 1 if opts.get("spp") else a.repeat)
            frames[name] = f.rgba.copy()
            out[name] = {"seconds": t["best"], "crossings": float(f.crossings.sum())}
            f.save(a.save, "lod_" + name.replace(" ", "_").replace(",", ""))
        ref = frames["64 spp, no LOD (reference)"]
        mean = float(ref[..., :3].mean())
        rows = []
        for name in runs:
            err = float(np.abs(frames[name][..., :3] - ref[..., :3]).mean())
            out[name]["mean_abs_error"] = err
            rows.append((name, f"{fmt_s(out[name]['seconds'])}   error {err:.4f} ({err / mean:.1%} of the mean "
                               f"{mean:.3f}), {out[name]['crossings']:.3g} crossings"))
        ratio = out["64 spp, no LOD (reference)"]["seconds"] / out["1 spp, LOD 1"]["seconds"]
        rows.append(("64 spp / (1 spp + LOD 1)", f"{ratio:8.1f}x time"))
        self.out["lod"] = out
        table(f"lod: a distant furry plane, ellipsoid shading, {size}x{size}   [{self.reproduce('lod')}]", rows)

    # -- 10 -----------------------------------------------------------------------------------
    def crawl(self):
        """Each candidate and the reference rendered from the camera, then turned half a pixel in
        yaw and in pitch; the three renders of all of them taken in turn (round robin), each
        candidate's time the best of its three (the same work, a half-pixel apart)."""
        from pathlib import Path

        from vtex.antialias import crawl_between, turned
        from vtex.scenefile import load_scene

        a = self.args
        ref_spp = 16 if a.quick else 64
        scenes = [("demo", (vtex.demo.demo_scene(self.res, texel=self.texel), {"size": (1024, 512),
                                                                                "render": dict(vtex.demo.RENDER)}))]
        folder = Path(__file__).resolve().parent.parent / "gallery" / "scenes"
        scenes += [(n, load_scene(folder / f"{n}.toml")) for n in a.crawl_scenes if n != "demo"]
        scenes = [(n, x) for n, x in scenes if n in a.crawl_scenes]
        # (spp, lod, refine): today's 1 spp, cones alone, samples alone, both, and the adaptive
        # samples of the default (and a tighter and a denser variant of it)
        candidates = [(1, 0.0, 0.0), (1, 0.5, 0.0), (1, 1.0, 0.0), (4, 0.0, 0.0), (4, 1.0, 0.0), (4, 1.0, 0.1),
                      (4, 1.0, 0.05), (9, 1.0, 0.1)]
        out = {"reference_spp": ref_spp, "default": dict(vtex.antialias.DEFAULT), "scenes": {}}
        for name, (scene, options) in scenes:
            how = {k: v for k, v in options.get("render", {}).items() if k not in ("spp", "lod", "refine")}
            fw, fh = options.get("size", (512, 512))
            w = a.crawl_width or (96 if a.quick else min(self.size, 256))
            h = max(16, round(w * fh / fw))
            views = {"base": scene.camera, "yaw": turned(scene.camera, w, h, "yaw"),
                     "pitch": turned(scene.camera, w, h, "pitch")}
            runs = {("ref", ref_spp, 0.0, 0.0): dict(spp=ref_spp, lod=0.0)}
            runs.update({("cand", spp, lod, r): dict(spp=spp, lod=lod, refine=r) for spp, lod, r in candidates})
            pictures, times = {}, {}
            for view, cam in views.items():
                posed = dataclasses.replace(scene, camera=cam)
                for key, opts in runs.items():
                    f = Frame(posed, w, height=h, **how, **opts)
                    t0 = time.perf_counter()
                    f.render(a.threads)
                    times.setdefault(key, []).append(time.perf_counter() - t0)
                    pictures[key, view] = f.rgba.copy()
                    if view == "base":
                        f.save(a.save, f"crawl_{name}_spp{opts['spp']}_lod{opts['lod']:g}_refine"
                                       f"{opts.get('refine', 0.0):g}")
            ref = ("ref", ref_spp, 0.0, 0.0)
            floor = {ax: crawl_between(pictures[ref, "base"], pictures[ref, ax], ax) for ax in ("yaw", "pitch")}
            base = min(times["cand", 1, 0.0, 0.0])
            res, rows = {}, []
            rows.append((f"{ref_spp} spp, lod 0 (reference)",
                         f"{fmt_s(min(times[ref]))}  {min(times[ref]) / base:5.1f}x   crawl yaw {floor['yaw']:.4f} "
                         f"pitch {floor['pitch']:.4f}   (the floor)"))
            first = None
            for spp, lod, refine in candidates:
                key = ("cand", spp, lod, refine)
                c = {ax: crawl_between(pictures[key, "base"], pictures[key, ax], ax) for ax in ("yaw", "pitch")}
                if first is None:
                    first = c
                err = float(np.abs(np.clip(pictures[key, "base"][..., :3], 0, 1) -
                                   np.clip(pictures[ref, "base"][..., :3], 0, 1)).mean())
                left = {ax: (c[ax] - floor[ax]) / max(first[ax] - floor[ax], 1e-12) for ax in c}
                t = min(times[key])
                res[f"spp{spp}_lod{lod:g}_refine{refine:g}"] = {"spp": spp, "lod": lod, "refine": refine, "seconds": t,
                                                               "time_ratio": t / base,
                                               "crawl_yaw": c["yaw"], "crawl_pitch": c["pitch"],
                                               "crawl_yaw_over_floor": c["yaw"] / floor["yaw"],
                                               "crawl_pitch_over_floor": c["pitch"] / floor["pitch"],
                                               "excess_left_yaw": left["yaw"], "excess_left_pitch": left["pitch"],
                                               "mean_abs_error": err}
                chosen = "  <- default" if dict(spp=spp, lod=lod, refine=refine) == vtex.antialias.DEFAULT else ""
                rows.append((f"spp {spp}, lod {lod:g}" + (f", refine {refine:g}" if refine else ""),
                             f"{fmt_s(t)}  {t / base:5.2f}x   crawl yaw {c['yaw']:.4f} "
                             f"({c['yaw'] / floor['yaw']:4.2f}x floor) pitch {c['pitch']:.4f} "
                             f"({c['pitch'] / floor['pitch']:4.2f}x)   excess left "
                             f"{max(left.values()):6.1%}   error {err:.4f}{chosen}"))
            out["scenes"][name] = {"size": [w, h], "render": how, "floor_yaw": floor["yaw"],
                                   "floor_pitch": floor["pitch"], "reference_seconds": min(times[ref]),
                                   "candidates": res}
            table(f"crawl: {name} at {w}x{h}, {how or 'default shading'}, {a.threads} thread(s); time over spp 1 "
                  f"lod 0, crawl (half-pixel turn; x the {ref_spp} spp floor), excess crawl left (of spp 1 lod 0's, "
                  f"over the floor), error against the reference   [{self.reproduce('crawl')}]", rows)
        self.out["crawl"] = out

    # -- 11 -----------------------------------------------------------------------------------
    def viz(self):
        try:
            from vtex import viz
        except ImportError as exc:
            print(f"\nviz: skipped ({exc})")
            return
        a = self.args
        n = 30 if a.quick else 100
        fur = vtex.author.strands(vtex.author.tuft(count=40, seed=1, spread=0.4), radius=0.02, resolution=32)
        g = np.linspace(-2, 2, n + 1)
        X, Y = np.meshgrid(g, g, indexing="ij")
        terrain = vtex.surfaces.heightfield(0.15 * np.sin(2 * X) * np.cos(3 * Y), size=4)
        camera = vtex.Camera(eye=(4.5, -5.0, 4.0), target=(0, 0, 0), fov=35)
        rows, out = [], {}
        for kind in ("trilinear", "tricubic"):
            t0 = time.perf_counter()
            shell = vtex.Shell.from_surface(terrain, 0.12, fur, kind=kind)
            built = time.perf_counter() - t0
            holder = {}
            t_cells = timed(lambda: holder.__setitem__("grid", viz.cells(shell)), a.repeat)
            grid = holder["grid"]
            t_shot = timed(lambda: viz.plot(grid, camera=camera, window_size=(1024, 768)), a.repeat)
            scene = vtex.Scene(camera=camera, shells=[shell], lights=[vtex.DirectionalLight()])
            t_ray = timed(lambda: viz.ray(scene, (512, 384), (1024, 768)), a.repeat)
            t_leaves = timed(lambda: viz.leaves(shell, len(shell.deformations) // 2), a.repeat)
            total = t_cells["best"] + t_shot["best"]
            out[kind] = {"cells": len(shell.deformations), "shell_build_seconds": built,
                         "cells_dataset_seconds": t_cells["best"], "screenshot_seconds": t_shot["best"],
                         "view_seconds": total, "ray_seconds": t_ray["best"], "leaves_seconds": t_leaves["best"],
                         "output_cells": grid.n_cells, "output_points": grid.n_points}
            rows += [(f"{kind}: {len(shell.deformations):,} cells",
                      f"{fmt_s(total)}   = dataset {fmt_s(t_cells['best']).strip()} "
                      f"({grid.n_cells:,} VTK cells, {grid.n_points:,} points) + 1024x768 screenshot "
                      f"{fmt_s(t_shot['best']).strip()}" + mark(total < 5.0)),
                     ("  ray view, leaves view", f"{fmt_s(t_ray['best'])}   (pixel (512, 384): pack + trace + cells + "
                      f"leaves); one cell's leaves {fmt_s(t_leaves['best']).strip()}"),
                     ("  (shell build)", f"{fmt_s(built)}   Shell.from_surface with its fold check, not included")]
        self.out["viz"] = out
        table(f"viz: a {n * n:,}-cell shell over a terrain, off screen (target: a view in under 5 s)   "
              f"[{self.reproduce('viz')}]", rows)


    # -- 12 -----------------------------------------------------------------------------------
    def mitsuba(self):
        from pathlib import Path

        try:
            import mitsuba  # noqa: F401
        except ImportError as exc:
            print(f"\nmitsuba: skipped ({exc}; pip install 'vtex[bench]')")
            return
        from vtex.crosscheck import MITSUBA_VARIANT, extinction_grid, mitsuba_alpha
        from vtex.scenefile import load_scene

        a = self.args
        scene, _ = load_scene(Path(__file__).resolve().parent.parent / "gallery" / "scenes" / "fur_torus.toml")
        shell = scene.shells[0]
        camera = scene.camera
        # Mitsuba's delta tracking steps at the grid's largest extinction (kappa 70 / a cell of ~0.1:
        # ~1000 per unit) through the whole box: ~250 us a sample here, so small sizes.
        size = 32 if a.quick else min(self.size, 64)
        spp = 128
        res = 96 if a.quick else 256
        alone = vtex.Scene(camera=camera, shells=[shell], background=scene.background)  # no floor, no lights
        frame = Frame(alone, size, shading="normal", spp=16, seed=1)
        t_vtex = frame.time(a.threads, a.repeat)
        ours = frame.alpha.astype(np.float64)
        out, rows = {"size": size, "mitsuba_spp": spp, "vtex_spp": 16, "bake_resolution": res,
                     "variant": MITSUBA_VARIANT}, []
        noise = 0.5 / spp ** 0.5
        rows.append(("vtex render, 16 spp", f"{fmt_s(t_vtex['best'])}   (best of {a.repeat}; curved rays, "
                                            f"shading='normal')"))
        sizes = (96,) if a.quick else (64, 128, 256)
        cases = [(f"|J^-1 D|, {filt} filter, {r}^3", camera.eye, filt, r) for r in sizes
                 for filt in ("point", "box", "transmittance")]
        cases.append((f"isotropic det(J)^-1/3, point, {res}^3", None, "point", res))
        for label, eye, filt, r in cases:
            t0 = time.perf_counter()
            grid = extinction_grid(shell, resolution=r, eye=eye, threads=a.threads, filter=filt)
            t_bake = time.perf_counter() - t0
            t0 = time.perf_counter()
            theirs = mitsuba_alpha(grid, camera, size, size, spp=spp, seed=1)
            t_mi = time.perf_counter() - t0
            covered = np.maximum(ours, theirs) > 0.01
            diff = ours - theirs
            err = np.abs(diff[covered])
            key = f"{'view' if eye is not None else 'isotropic'}_{filt}_{r}"
            out[key] = {"mean_abs": float(err.mean()), "p99_abs": float(np.percentile(err, 99)),
                        "mean_signed": float(diff[covered].mean()), "covered_pixels": int(covered.sum()),
                        "bake_seconds": t_bake, "mitsuba_seconds": t_mi, "grid": list(grid.sigma.shape[::-1]),
                        "spacing": grid.spacing}
            rows += [(f"{label}: alpha diff", f"signed mean {diff[covered].mean():+.4f}, mean |.| {err.mean():.4f}, "
                      f"p99 {np.percentile(err, 99):.4f} over {covered.sum()} pixels"),
                     ("  bake, Mitsuba render", f"{fmt_s(t_bake)} bake ({'x'.join(map(str, grid.sigma.shape[::-1]))}"
                      f", spacing {grid.spacing:.4f}), {fmt_s(t_mi).strip()} Mitsuba at {spp} spp "
                      f"({t_mi / t_vtex['best']:.0f}x vtex's time)")]
            if a.save:
                vtex.Image(np.repeat(theirs[..., None], 4, 2).astype(np.float32)).save(
                    os.path.join(a.save, f"mitsuba_{key}.png"))
        rows.append(("Mitsuba noise", f"binomial: sd <= 0.5 / sqrt({spp}) = {noise:.4f} a pixel (mean |.| <= "
                                      f"{0.8 * noise:.4f}, p99 <= {2.58 * noise:.4f})"))
        if a.save:
            alpha = vtex.Image(np.repeat(ours[..., None], 4, 2).astype(np.float32))
            alpha.save(os.path.join(a.save, "mitsuba_vtex.png"))
        self.out["mitsuba"] = out
        table(f"mitsuba: fur_torus.toml's shell, alpha at {size}x{size}, Mitsuba {MITSUBA_VARIANT} volpath against "
              f"vtex, bake at {res}   [{self.reproduce('mitsuba')}]", rows)

    # -- 13 -----------------------------------------------------------------------------------
    def shadows(self):
        """The fur torus without volume shadows, with the cache and with the exact rays, the three
        taken in turn. render_rows builds the cache in each call of the cache's frame (none was
        built before): its build is in its time, as in vtex.render's."""
        from pathlib import Path

        from vtex.scenefile import load_scene

        a = self.args
        scene, _ = load_scene(Path(__file__).resolve().parent.parent / "gallery" / "scenes" / "fur_torus.toml")
        size = 384 if not a.quick else min(self.size, 128)
        runs = {"none": False, "cache": "cache", "exact": "exact"}
        frames = {name: Frame(scene, size, shading="ellipsoid", volume_shadows=v) for name, v in runs.items()}
        times = timed_together({name: (lambda f=f: f.render(a.threads)) for name, f in frames.items()}, a.repeat)
        # The cache alone, built once more on a scene of its own (its figures; not in the times above).
        core = pack(scene, frames["cache"].settings)
        t0 = time.perf_counter()
        cache = _core.build_shadows(core, size, size, a.threads)
        t_build = time.perf_counter() - t0
        none, ours, exact = (frames[k] for k in runs)
        mad = float(np.abs(ours.rgba[..., :3] - exact.rgba[..., :3]).mean())
        mean = float(exact.rgba[..., :3].mean())
        signed = float((ours.rgba[..., :3] - exact.rgba[..., :3]).mean())
        best = {name: times[name]["best"] for name in runs}
        rows = [(name, f"{fmt_s(best[name])}   {best[name] / best['none']:5.2f}x none") for name in runs]
        rows += [("cache / none", f"{best['cache'] / best['none']:5.2f}x  (build included)"
                                  f"{mark(best['cache'] / best['none'] <= 1.4)} <= 1.4x"),
                 ("exact / none", f"{best['exact'] / best['none']:5.2f}x"),
                 ("cache against exact", f"MAD {mad:.4f} over RGB and pixels ({mad / mean:.1%} of the mean "
                                         f"{mean:.3f}){mark(mad <= 0.02)} <= 0.02; signed mean {signed:+.4f}"),
                 ("the cache", f"{fmt_s(t_build).strip()} to build, {cache['rays']:,} rays, {cache['knots']:,} "
                               f"knots, {cache['crossings']:,} crossings; " + ", ".join(
                                   f"{'directional' if m['type'] == 0 else 'point'} {m['size'][0]}x{m['size'][1]} "
                                   f"at level {m['level']}" for m in cache["maps"]))]
        for name, f in frames.items():
            f.save(a.save, f"shadows_{name}")
        self.out["shadows"] = {"size": size, "seconds": best, "median_seconds": {k: times[k]["median"] for k in runs},
                               "cache_over_none": best["cache"] / best["none"],
                               "exact_over_none": best["exact"] / best["none"], "mad_cache_exact": mad,
                               "mean_exact": mean, "signed_cache_exact": signed, "cache_build_seconds": t_build,
                               "cache": cache}
        table(f"shadows: fur_torus.toml at {size}x{size}, ellipsoid shading, {a.threads} thread(s), best of "
              f"{a.repeat}   [{self.reproduce('shadows')}]", rows)


    # -- 14 -----------------------------------------------------------------------------------
    def meshes(self):
        """Faces, file sizes and times of the explicit route's mesh, before and after decimation."""
        from vtex.author import pelt, strands

        a = self.args
        cells = (8, 6) if a.quick else (16, 12)
        targets = (20_000,) if a.quick else (500_000, 100_000, 20_000)
        res = 32
        fur = strands(pelt(count=260, seed=11, length=0.92, length_variation=0.25, lean=0.45, droop=0.3, curl=0.5,
                           curl_radius=0.015, clumps=20, clumping=0.45), radius=0.014, resolution=res,
                      albedo_root=(0.18, 0.10, 0.05), albedo_tip=(0.75, 0.52, 0.28))
        shell = vtex.Shell.from_surface(vtex.surfaces.cylinder(radius=0.5, height=1.4, cells=cells), 0.18, fur,
                                        kind="tricubic", comb=(0.0, 0.0, -1.0), seed=3)
        voxel = max(0.18, 2 * np.pi * 0.5 / cells[0], 1.4 / cells[1]) / res  # the longest cell side over 32
        formats = (".ply", ".obj", ".glb", ".stl")
        out, rows = {"cells": len(shell.deformations), "texel": res, "voxel": voxel}, []

        def write_all(mesh, folder, stem):
            fig = {}
            for ext in formats:
                path = os.path.join(folder, stem + ext)
                t0 = time.perf_counter()
                vtex._meshio.write_mesh(mesh, vtex._meshio.check_mesh_path(path))
                fig[ext] = {"seconds": time.perf_counter() - t0, "bytes": os.path.getsize(path)}
                os.unlink(path)
            return fig

        def sizes(fig):
            return ", ".join(f"{ext} {f['bytes'] / 1e6:.1f} MB ({f['seconds']:.1f} s)" for ext, f in fig.items())

        with tempfile.TemporaryDirectory() as folder:
            t0 = time.perf_counter()
            full = shell.extract_mesh()
            t_extract = time.perf_counter() - t0
            files = write_all(full, folder, "full")
            out["full"] = {"faces": len(full.faces), "vertices": len(full.vertices), "extract_seconds": t_extract,
                           "files": files}
            rows += [("full mesh", f"{len(full.faces):,} faces, {len(full.vertices):,} vertices, extracted in "
                                   f"{t_extract:.1f} s"), ("  files", sizes(files))]
            for n in targets:
                t0 = time.perf_counter()
                small = vtex._meshio.decimate(full, n)
                t_dec = time.perf_counter() - t0
                files = write_all(small, folder, f"small{n}")
                out_d = _distance_to_surface(small.vertices, full) / voxel
                in_d = _distance_to_surface(full.vertices, small) / voxel
                out[n] = {"faces": len(small.faces), "vertices": len(small.vertices), "decimate_seconds": t_dec,
                          "files": files, "max_to_full_voxels": float(out_d.max()),
                          "max_from_full_voxels": float(in_d.max()),
                          "p99_from_full_voxels": float(np.quantile(in_d, 0.99)),
                          "mean_from_full_voxels": float(in_d.mean())}
                rows += [(f"decimated to {n:,}", f"{len(small.faces):,} faces in {t_dec:.1f} s (+ {t_extract:.1f} s "
                                                 f"extraction)"),
                         ("  distances", f"its vertices within {out_d.max():.2f} voxel of the full surface; the full "
                                         f"one's from it: mean {in_d.mean():.3f}, 99 % within "
                                         f"{np.quantile(in_d, 0.99):.2f}, all within {in_d.max():.2f} voxel"),
                         ("  files", sizes(files))]
        self.out["meshes"] = out
        table(f"meshes: fur_closeup's pelt at {res}^3 on {len(shell.deformations)} tricubic cells (voxel "
              f"{voxel:.4f})   [{self.reproduce('meshes')}]", rows)

    # -- 15 -----------------------------------------------------------------------------------
    def prep(self):
        """The octree build (numpy reference against the core's) on the demo texel, and library
        variants (today's densify + rebuild against the sparse path) on fur_closeup's looks."""
        from pathlib import Path

        import vtex.library as lib
        import vtex.mapping
        from vtex import _octree, _vtexfile
        from vtex.scenefile import load_scene

        a = self.args

        @contextlib.contextmanager
        def numpy_build():  # every octree built, and every texel checked, by the numpy references meanwhile
            fast, rules = _octree.build, _vtexfile._rules
            _octree.build, _vtexfile._rules = _octree.build_numpy, _vtexfile._texel_problem_numpy
            try:
                yield
            finally:
                _octree.build, _vtexfile._rules = fast, rules

        def recording(module, name, calls):  # a wrapper of module.name that records its arguments
            real = getattr(module, name)

            def wrapper(*args):
                calls.append(args)
                return real(*args)
            return wrapper

        # 1. The demo texel: its two octree builds (the objects, then objects and floor).
        builds = []
        real_build = _octree.build
        _octree.build = recording(_octree, "build", builds)
        try:
            vtex.demo.demo_texel(self.res)
        finally:
            _octree.build = real_build

        def run_builds(fn):
            return lambda: [fn(*args) for args in builds]

        def demo_numpy():
            with numpy_build():
                vtex.demo.demo_texel(self.res)

        t = timed_together({"numpy": run_builds(_octree.build_numpy), "core": run_builds(_octree.build),
                            "demo_numpy": demo_numpy, "demo_core": lambda: vtex.demo.demo_texel(self.res)}, a.repeat)
        voxels = sum(len(args[1]) for args in builds)
        nodes = sum(len(_octree.build(*args)["child"]) for args in builds)

        # 2. Library variants: the distinct looks fur_closeup's shell makes (varied(texel, q, du, dv)).
        scene_file = Path(__file__).resolve().parent.parent / "gallery" / "scenes" / "fur_closeup.toml"
        looks = []
        real_varied = vtex.mapping.varied
        vtex.mapping.varied = recording(lib, "varied", looks)
        try:
            load_scene(scene_file)
        finally:
            vtex.mapping.varied = real_varied
        if a.quick:
            looks = looks[:4]

        def today():
            with numpy_build():
                for texel, q, du, dv in looks:
                    lib._variant_dense(texel, q, du, dv)

        v = timed_together({"today": today,
                            "dense_core": lambda: [lib._variant_dense(*look) for look in looks],
                            "sparse": lambda: [lib.varied(*look) for look in looks]}, a.repeat)
        same = all(lib.varied(*look) == lib._variant_dense(*look) for look in looks)
        base = looks[0][0] if looks else None

        # 3. TexelLibrary.add_variants on the same texel (quarter turns and jitter, 8 variants).
        def add_variants():
            library = vtex.TexelLibrary()
            library.add("fur", base)
            library.add_variants("fur", count=8, seed=1, jitter=base.resolution)

        def add_variants_today():
            real = lib.rotated, lib.shifted
            lib.rotated = lambda t, q: lib._with(t, lib._variant_dense(t, q % 4, 0, 0), {})
            lib.shifted = lambda t, du, dv: lib._with(t, lib._variant_dense(t, 0, du, dv), {})
            try:
                with numpy_build():
                    add_variants()
            finally:
                lib.rotated, lib.shifted = real

        w = timed_together({"today": add_variants_today, "sparse": add_variants}, a.repeat)
        fig = {"demo": {"resolution": self.res, "builds": len(builds), "listed_voxels": voxels, "nodes": nodes,
                        **{k: t[k] for k in t}},
               "variants": {"looks": len(looks), "resolution": base.resolution, "nodes": len(base.child),
                            "equal": same, **{k: v[k] for k in v}},
               "add_variants": {k: w[k] for k in w}}
        self.out["prep"] = fig

        def ratio(slow, fast, target=None):
            r = slow["best"] / fast["best"]
            return f"{fmt_s(slow['best'])} -> {fmt_s(fast['best']).strip()}   x{r:.1f}" + \
                ("" if target is None else mark(r >= target))

        per = max(len(looks), 1)
        table(f"prep: texel preparation, best of {a.repeat}, numpy reference or today's path -> the core's "
              f"   [{self.reproduce('prep')}]", [
            (f"demo texel octree builds ({len(builds)})", ratio(t["numpy"], t["core"], 5) +
             f"   ({voxels:,} listed voxels, {nodes:,} nodes; numpy's _octree.build_numpy -> _octree.build)"),
            (f"demo_texel({self.res}) end to end", ratio(t["demo_numpy"], t["demo_core"]) +
             "   (sampling the shapes and densifying included)"),
            (f"variant looks of fur_closeup ({len(looks)})", ratio(v["today"], v["sparse"], 20) +
             f"   ({v['sparse']['best'] / per * 1e3:.1f} ms a look; {base.resolution}^3 texel of "
             f"{len(base.child):,} nodes; equal node for node: {same})"),
            ("  densify + rebuild on the core", f"{fmt_s(v['dense_core']['best'])}   (today's path, the core's "
                                                f"build: what the sparse path saves besides the build)"),
            ("add_variants(count=8, jitter=n)", ratio(w["today"], w["sparse"]) +
             "   (a quarter turn and a shift each: two rebuilds per variant)"),
        ])

    def distributed(self):
        """The wind scene's frames on a LocalCluster of 1 and 2 workers against one process."""
        from pathlib import Path

        import dask.config
        from distributed import Client, LocalCluster

        from vtex.distributed import render_frames, worker_environ
        from vtex.scenefile import load_scene

        a = self.args
        path = Path(__file__).resolve().parent.parent / "gallery" / "scenes" / "grass_wind.toml"
        scene, options = load_scene(path)
        w, h = (80, 48) if a.quick else options["size"]
        frames = range(2) if a.quick else range(6)  # half the sequence: a job is minutes
        settings = vtex.RenderSettings(**options["render"])
        fps = options["fps"]

        def once(fn):  # a job is a minute: one timed run of each, taken in turn
            start = time.perf_counter()
            fn()
            return time.perf_counter() - start

        def one_process(threads):  # the frames as `vtex render --frames` renders them
            return lambda: [vtex.render(scene.at(k / fps), w, h, settings, threads=threads) for k in frames]

        single = {n: once(one_process(n)) for n in (1, 2)}
        farm, first = {}, {}
        for n in (1, 2):
            with dask.config.set({"distributed.nanny.pre-spawn-environ": worker_environ()}):  # as vtex starts them
                cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0")
            with cluster, Client(cluster) as client:
                job = lambda frames=frames, tiles=None: render_frames(path, frames, (w, h), client=client,
                                                                      settings=settings, tiles=tiles, progress=False)
                first[n] = once(lambda: job([10, 11][:n]))  # ships the scene and builds it on each worker
                farm[n] = once(job)
                if n == 2:
                    still = once(lambda: job([0], (4, 4)))
                    whole = once(lambda: job([0]))
        here = once(lambda: vtex.render(scene.at(0.0), w, h, settings, threads=2))
        n = len(frames)
        per_task = (farm[1] - single[1]) / n
        self.out["distributed"] = {"frames": n, "size": [w, h], "one_process_s": single, "workers_s": farm,
                                   "first_job_s": first, "still_4x4_s": still, "still_whole_s": whole,
                                   "still_one_process_s": here, "overhead_per_task_s": per_task}
        fmt = lambda t: f"{n / t:6.3f} frames/s ({t:6.1f} s)"
        table(f"distributed: grass_wind, {n} frames at {w}x{h} (spp {settings.spp}, refine {settings.refine:g}), "
              "one timed run each, "
              f"the scene built beforehand   [{self.reproduce('distributed')}]", [
            ("one process, 1 thread", fmt(single[1])),
            ("one process, 2 threads", fmt(single[2])),
            ("LocalCluster, 1 worker", fmt(farm[1]) + f"   x{single[1] / farm[1]:.2f} of one process on 1 thread"),
            ("LocalCluster, 2 workers", fmt(farm[2]) + f"   x{single[2] / farm[2]:.2f} of one process on 2 threads" +
             mark(single[2] / farm[2] >= 0.85)),
            ("overhead per task", f"{per_task * 1e3:8.1f} ms   (1 worker's job less one process's on 1 thread, per "
                                  "frame: submitting, the buffers sent back, stitching, writing nothing)"),
            ("first job (ships, builds)", f"{first[1]:.1f} s for a frame on 1 worker, {first[2]:.1f} s for two on 2 "
                                          "(the scene shipped and built on each worker, then kept for the timed job)"),
            ("a still, 2 workers", f"{still:.2f} s as 4x4 tiles, {whole:.2f} s as one task, {here:.2f} s in one "
                                   "process on 2 threads (each worker poses and packs the frame for its tiles)"),
        ])

def _distance_to_surface(points: np.ndarray, mesh, k: int = 16, chunk: int = 100_000) -> np.ndarray:
    """An upper bound on each point's distance to `mesh`'s surface: the nearest of the `k`
    triangles whose centroids are nearest (exact point-triangle distances; no rtree needed)."""
    import trimesh
    from scipy.spatial import cKDTree

    tri = mesh.triangles
    tree = cKDTree(tri.mean(1))
    k = min(k, len(tri))
    out = np.empty(len(points))
    for s in range(0, len(points), chunk):
        P = points[s:s + chunk]
        idx = tree.query(P, k)[1].reshape(len(P), k)
        Q = trimesh.triangles.closest_point(tri[idx.ravel()], np.repeat(P, k, axis=0))
        out[s:s + chunk] = np.linalg.norm(Q - np.repeat(P, k, axis=0), axis=1).reshape(len(P), k).min(1)
    return out


def run_child(code: str) -> tuple[dict | None, str | None]:
    """Run `code` in a fresh Python; (its last stdout line as JSON plus peak_rss_mb, None) or
    (None, the end of its stderr). Peak memory is the child's own (rusage from wait4)."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:  # files: no pipe deadlock
        proc = subprocess.Popen([sys.executable, "-c", code], stdout=out, stderr=err)
        _, status, usage = os.wait4(proc.pid, 0)
        code_ = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read().decode(errors="replace"), err.read().decode(errors="replace")
    if code_ != 0:
        last = [l for l in stderr.strip().splitlines() if l.strip()][-1:] or [f"exit status {code_}"]
        return None, f"{last[0][-300:]} (exit {code_})"
    fig = json.loads(stdout.strip().splitlines()[-1])
    fig["peak_rss_mb"] = _child_peak_mb(usage)
    return fig, None


def _child_peak_mb(usage) -> float:
    """Peak resident memory of a finished child from its rusage (kB on Linux)."""
    return usage.ru_maxrss / 1024 if usage is not None else float("nan")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", type=int, default=None, help="square image size in pixels (default 512; 128 "
                                                          "with --quick)")
    p.add_argument("--repeat", type=int, default=None, help="timed repeats after one warm-up (default 3; 1 with "
                                                            "--quick)")
    p.add_argument("--threads", type=int, default=os.cpu_count() or 1, help="worker threads (default: all cores)")
    p.add_argument("--quick", action="store_true", help="small sizes: a smoke test of every section")
    p.add_argument("--only", choices=SECTIONS, action="append", help="run this section only (repeatable)")
    p.add_argument("--crawl-width", type=int, default=None, help="picture width of the crawl section (default "
                                                                 "min(--size, 256); 96 with --quick)")
    p.add_argument("--crawl-scenes", nargs="+", default=list(CRAWL_SCENES), choices=CRAWL_SCENES,
                   help="scenes of the crawl section (default: all of them)")
    p.add_argument("--json", metavar="PATH", help="write every figure to this JSON file")
    p.add_argument("--save", metavar="DIR", help="write the rendered pictures as PNG into this folder")
    args = p.parse_args(argv)
    if args.size is None:
        args.size = 128 if args.quick else 512
    if args.repeat is None:
        args.repeat = 1 if args.quick else 3
    if args.size < 16 or args.repeat < 1 or args.threads < 1:
        p.error("--size must be >= 16, --repeat and --threads >= 1")
    if args.save:
        os.makedirs(args.save, exist_ok=True)
    bench = Bench(args)
    sections = args.only or list(SECTIONS)
    start = time.perf_counter()
    print(f"vtex {vtex.__version__} benchmarks: {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}")
    print(f"reproduce: {bench.reproduce(*(args.only or []))}")
    for name in sections:
        getattr(bench, name)()
    bench.out["meta"] = {"argv": sys.argv, "reproduce": bench.reproduce(*(args.only or [])), "size": args.size,
                         "repeat": args.repeat,
                         "threads": args.threads, "quick": args.quick, "texel_resolution": bench.res,
                         "cpu_count": os.cpu_count(), "machine": platform.machine(),
                         "python": platform.python_version(),
                         "vtex": vtex.__version__, "wall_seconds": time.perf_counter() - start}
    print(f"\ntotal {time.perf_counter() - start:.1f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(bench.out, fh, indent=2, default=float)
        print(f"figures written to {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

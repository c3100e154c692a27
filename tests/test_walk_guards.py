"""No ray walk runs away: the fixed spins of the prism walk, the guards that end any other, and
a sweep of every gallery scene over image sizes (issue 12), slow: CI runs it in its
newest-release job."""

import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import vtex
from vtex import _core, implicit, viz
from vtex._pack import pack
from vtex.render import assemble, render_window
from vtex.scenefile import load_scene
from vtex.settings import RenderSettings

SCENES = Path(__file__).resolve().parent.parent / "gallery" / "scenes"
PIXEL_BUDGET = 25_000  # T/J evaluations of one pixel, its shadow rays' included (the worst seen is ~7,000)


def no_stuck(image):
    assert image.metadata["stuck_pixels"] == 0 and not image.aovs["stuck"].any()


@pytest.fixture(scope="module")
def ant():
    return load_scene(SCENES / "fur_ant.toml")[0]


def test_fur_ant_at_256x192_costs_what_240x180_costs(ant):
    # Pixel (94, 73) spun 1.34e8 evaluations in a prism corner: the crossing landed past the
    # other side, heading out through it, and the walk stood still on the side it had crossed.
    per_pixel = {}
    for w, h in ((240, 180), (256, 192)):
        img = vtex.render(ant, w, h, shading="ellipsoid")
        no_stuck(img)
        e, c = img.aovs["evals"], img.aovs["crossings"]
        assert e.sum() / c.sum() < 2 and e.max() < PIXEL_BUDGET
        per_pixel[w] = e.sum() / (w * h)
        if w == 256:
            assert img.aovs["evals"][73, 94] < 2000
    assert per_pixel[256] / per_pixel[240] == pytest.approx(1, abs=0.3)


@pytest.mark.parametrize("volume_shadows", ["exact", "cache"])
@pytest.mark.parametrize("lod", [0.25, 1.0])
def test_coarse_shadow_rays_leave_the_prism_shell(ant, lod, volume_shadows):
    # Shadow rays at coarse levels started just past a prism's side, and stalled on it (the
    # exact rays'; the cache's rays cross the shell whole, at a coarse level too).
    img = vtex.render(ant, 24, 16, shading="ellipsoid", volume_shadows=volume_shadows, lod=lod)
    no_stuck(img)
    assert img.aovs["evals"].max() < PIXEL_BUDGET


def test_show_ray_on_the_spinning_pixel_ends(ant):
    view = viz.ray(ant, (94, 73), (256, 192))
    assert not view.record["truncated"] and view.record["stuck"] == 0
    assert view.record["total_evals"] < 2000 and len(view.record["t"]) > 3


def test_trace_ray_keeps_at_most_max_record_crossings(ant):
    O, D = viz.pixel_ray(ant.camera, (94, 73), (256, 192))
    core = pack(ant)
    whole = _core.trace_ray(core, O, D)
    assert not whole["truncated"] and whole["total_crossings"] >= len(whole["t"]) > 3  # shadow rays' not recorded
    assert not _core.trace_ray(core, O, D, max_record=len(whole["t"]))["truncated"]
    cut = _core.trace_ray(core, O, D, max_record=3)
    assert cut["truncated"] and len(cut["t"]) == 3 and cut["t"] == whole["t"][:3]
    assert cut["total_evals"] == whole["total_evals"]  # the walk is the same, only its record is cut
    with pytest.raises(ValueError, match="max_record"):
        _core.trace_ray(core, O, D, max_record=-1)


def test_viz_ray_says_when_it_shows_part_of_the_walk(ant, monkeypatch):
    monkeypatch.setattr(viz.rays, "MAX_RECORD", 2)  # where ray() reads it
    with pytest.warns(UserWarning, match="the first 2 are shown"):
        view = viz.ray(ant, (94, 73), (256, 192))
    assert view.path.n_points == 2


@pytest.fixture(scope="module")
def folded_scene():
    # Cells folded over a sharp dip, kept with folds="ignore": walks through them cannot be
    # right, and some give up. A guard ends them, and the render says where.
    tex = vtex.Texel.from_implicit(implicit.sphere([0.5, 0.5, 0.5], 0.45), 16)
    X, Y = np.meshgrid(np.linspace(-1, 1, 12), np.linspace(-1, 1, 12))
    terrain = vtex.surfaces.heightfield(-0.6 * np.exp(-(X ** 2 + Y ** 2) / 0.05), size=2)
    with pytest.warns(vtex.mapping.FoldWarning):
        shell = vtex.Shell.from_surface(terrain, 0.8, tex, kind="trilinear", folds="ignore", kappa=120)
    return vtex.Scene(camera=vtex.Camera(eye=(0, -3, 2.5), target=(0, 0, 0)), shells=[shell],
                      lights=[vtex.DirectionalLight()])


def test_stuck_walks_end_and_are_reported(folded_scene):
    with pytest.warns(vtex.StuckRayWarning, match=r"pixel\(s\) hold a ray walk that got stuck") as record:
        img = vtex.render(folded_scene, 96, 72, volume_shadows=True)
    stuck = img.aovs["stuck"]
    assert img.metadata["stuck_pixels"] == np.count_nonzero(stuck) > 0
    ys, xs = np.nonzero(stuck)
    assert f"first at x, y: ({xs[0]}, {ys[0]})" in str(record[0].message)
    assert img.aovs["evals"].max() < 4 * PIXEL_BUDGET  # ended by the guard, not by the 2^20 caps of old
    # The same walks, one ray at a time: trace_ray counts them as the render's AOV does.
    x, y = int(xs[0]), int(ys[0])
    with pytest.warns(vtex.StuckRayWarning):
        view = viz.ray(folded_scene, (x, y), (96, 72))
    assert view.record["stuck"] >= 1


def test_a_healthy_render_warns_of_nothing(ant):
    with warnings.catch_warnings():
        warnings.simplefilter("error", vtex.StuckRayWarning)
        no_stuck(vtex.render(ant, 64, 48, shading="ellipsoid", volume_shadows=True))


@pytest.fixture(scope="module")
def gallery_scenes(tmp_path_factory):
    """Every gallery scene file, leaves_sphere with the library its gallery script writes."""
    out = tmp_path_factory.mktemp("leaves")
    subprocess.run([sys.executable, str(SCENES.parent / "06_leaves_on_a_sphere.py"), str(out)], check=True,
                   cwd=out, capture_output=True, timeout=300,
                   env={**os.environ, "VTEX_GALLERY_SCALE": "0.25"})  # its picture is not looked at here
    paths = sorted(SCENES.glob("*.toml"))
    return [out / p.name if p.name == "leaves_sphere.toml" else p for p in paths]


@pytest.mark.slow
def test_every_gallery_scene_at_a_sweep_of_sizes(gallery_scenes):
    # Sizes move every pixel's ray across the cells: a walk that spins at one size shows here.
    assert len(gallery_scenes) >= 6
    # Each size with the scene's options but one ray a pixel (the adaptive samples move rays
    # inside their pixels, which the sizes do already, and would cost the sweep five times), its
    # ray cones kept; and, at two sizes, without cones for the evaluations per crossing (a
    # cone's coarse walk makes few crossings a visit, each visit's entry costing a few). Each
    # scene is packed once per settings, as vtex.render packs it, and rendered at every size.
    for path in gallery_scenes:
        scene, options = load_scene(path)
        one_ray = RenderSettings(**{**options.get("render", {}), "spp": 1, "refine": 0.0})
        for k, how in enumerate([one_ray, one_ray.replace(lod=0.0)]):
            core = pack(scene, how)  # once: the sizes change the rays, not the scene
            for w in (96, 160, 224, 256, 320) if k == 0 else (160, 256):  # 256x192: where fur_ant's walk spun
                h = w * 3 // 4
                where = f"{path.name} at {w}x{h}{' without cones' if k else ''}"
                rgba, aov, seconds = render_window(core, how, (w, h), (0, 0, w, h), threads=os.cpu_count() or 1)
                img = assemble(scene.camera, scene.background, how, rgba, aov, seconds, 1)
                e, c = img.aovs["evals"], img.aovs["crossings"]
                assert img.metadata["stuck_pixels"] == 0, where
                assert e.max() < PIXEL_BUDGET, (where, np.unravel_index(np.argmax(e), e.shape))
                if k == 1:
                    assert e.sum() / max(c.sum(), 1) < 3, where


@pytest.mark.parametrize("turns", [2, 6])
def test_many_times_twisted_cells_are_walked_whole(turns):
    # Seen along its axis, a ray through Twist(2 pi turns) circles in texel space, crossing the
    # slices again each half turn: the guard of a visit scales with the turning, so it does
    # not cut such walks short (Twist(4 pi) had 485 of 2,304 pixels ended).
    tex = vtex.Texel.from_grid(np.random.default_rng(0).uniform(0, 0.02, (64, 64, 64)))
    shell = vtex.Shell.from_cells([vtex.deform.Twist(2 * np.pi * turns)], tex, kappa=5)
    scene = vtex.Scene(camera=vtex.Camera(eye=(0.5, 0.52, 3.5), target=(0.5, 0.5, 0.5), fov=15), shells=[shell],
                       lights=[vtex.DirectionalLight()])
    img = vtex.render(scene, 48, 48)
    no_stuck(img)
    assert img.aovs["crossings"].max() > 6 * 64 + 64  # more than an unturned visit's bound

"""Acceptance of seamless fur: the cell walls of a shell do not show.

The walls are projected to pixels from the camera (the pinhole model of
``helpers.pixel_rays``), never found in the picture: the mean brightness of the 1-pixel bands
on them must be within 3 % of the bands 2-4 pixels to either side. The same measure on a
single tuft per cell (the old default texel) sees the grid, so the test has teeth; on lines
through the cells' interiors it shows the measure's own spread."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import vtex
from vtex.author import pelt, strands, tuft
from vtex.scenefile import load_scene

SCENES = Path(__file__).resolve().parent.parent / "gallery" / "scenes"
BESIDE = np.array([-4, -3, -2, 2, 3, 4])


def project(camera: vtex.Camera, X, width: int, height: int) -> np.ndarray:
    """(..., 2) pixel coordinates (x right, y down, pixel centres at integers) of scene points."""
    fwd, right, up, th = camera.frame()
    d = np.asarray(X, float) - np.array(camera.eye)
    z = d @ fwd
    return np.stack([((d @ right) / z / (th * width / height) + 1) * width / 2 - 0.5,
                     (1 - (d @ up) / z / th) * height / 2 - 0.5], -1)


def _brightness(image) -> np.ndarray:
    return image.rgba[..., :3].mean(-1)


def plane_band_ratio(texels, **variation) -> float:
    """Fur over a flat 16 x 16 grid seen from straight above, from far away with a narrow field
    (the top and the base of a wall project within half a pixel): the walls are the image lines of
    x, y = -1 + k / 8. Returns mean(bands on the walls) / mean(bands beside them), u and v walls
    pooled."""
    size, cells, height, W = 2.0, 16, 0.25, 384
    shell = vtex.Shell.from_surface(vtex.surfaces.plane(size=size, cells=cells), height, texels, kappa=60, seed=1,
                                    **variation)
    camera = vtex.Camera(eye=(0.0, 0.0, 100.0), target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0), fov=0.9)
    scene = vtex.Scene(camera=camera, shells=[shell], meshes=[shell.base_mesh()],
                       lights=[vtex.DirectionalLight((0.3, 0.4, -1.0))])
    lum = _brightness(vtex.render(scene, W, W, shading="ellipsoid"))
    walls = -size / 2 + size * np.arange(1, cells) / cells
    base = project(camera, np.stack([walls, walls, 0 * walls], 1), W, W)
    top = project(camera, np.stack([walls, walls, height + 0 * walls], 1), W, W)
    in_view = np.all((base > 8) & (base < W - 9), axis=1)
    assert in_view.sum() >= 10 and np.abs(top - base)[in_view].max() < 0.5
    on, beside = [], []
    for x, y in np.floor(base[in_view] + 0.5).astype(int):
        on += [lum[:, x].mean(), lum[y, :].mean()]  # the column of a u wall, the row of a v wall
        beside += [lum[:, x + BESIDE].mean(), lum[y + BESIDE, :].mean()]
    return float(np.mean(on) / np.mean(beside))


@pytest.mark.slow
def test_pelt_fur_on_a_plane_from_above_shows_no_cell_walls():
    """Two pelts with per-cell variation (8 turned and shifted looks each): the wall bands are
    within 3 % of their neighbours (observed: 0.2 %; the interior lines of the same picture
    spread by about 1.4 %). One tuft per cell, turned per cell, shows the grid: its walls are
    more than 3 % off (observed: 6-8 % brighter, the tufts' sparse edges meeting)."""
    pelts = [strands(pelt(count=1200, seed=s, lean=0.4, droop=0.15, clumps=16, clumping=0.35), radius=0.006,
                     resolution=32) for s in (1, 2)]
    ratio = plane_band_ratio(pelts, offsets=True, variants=8)
    assert abs(ratio - 1) < 0.03, f"the cell walls' bands differ from their neighbours by {ratio - 1:+.1%}"
    tufted = plane_band_ratio([strands(tuft(count=300, seed=1, spread=0.5), radius=0.012, resolution=32)])
    print(f"plane from above: walls against beside {ratio - 1:+.2%} (one tuft a cell: {tufted - 1:+.2%})")
    assert abs(tufted - 1) > 0.03, f"the measure misses the grid of tufts ({tufted - 1:+.1%})"


def torus_band_ratio(path: Path, frac: float = 0.0, size=(384, 256)) -> tuple[float, int]:
    """The fur torus scene: each cell's walls ``u = frac`` and ``v = frac`` (frac = 0: the
    walls) at 60 % of the fur's height, carried to the scene by the cell's own map and
    projected to pixels; kept where they face the camera (the cell's w axis within 73 degrees
    of the view) and are not hidden (the pixel's depth within two shell heights of the point).
    Each wall pixel is paired with the pixels 2-4 px to either side across the projected curve
    that are neither wall pixels nor past a silhouette (depth as close); returns the mean of
    the wall pixels over the mean of their pairs' means, and the number of wall pixels."""
    scene, _ = load_scene(path)
    (shell,) = scene.shells
    W, H = size
    image = vtex.render(scene, W, H, shading="ellipsoid")
    lum, depth = _brightness(image), image.aovs["depth"]
    camera, eye = scene.camera, np.array(scene.camera.eye)
    reach = 2 * float(shell.heights.max())
    s = np.linspace(0, 1, 200)
    curves = []
    for T in shell.deformations:
        for axis in (0, 1):
            U = np.zeros((len(s), 3))
            U[:, axis], U[:, 1 - axis], U[:, 2] = frac, s, 0.6
            X = T.forward(U)
            up = T.forward(U + [0, 0, 0.4]) - T.forward(U - [0, 0, 0.6])
            up /= np.linalg.norm(up, axis=1, keepdims=True)
            dist = np.linalg.norm(eye - X, axis=1)
            p = project(camera, X, W, H)
            tangent = np.gradient(p, axis=0)
            tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-12)
            ij = np.floor(p + 0.5).astype(int)
            ok = np.all((ij >= 6) & (ij < [W - 6, H - 6]), axis=1) & (np.sum(up * (eye - X), 1) > 0.3 * dist)
            ok[ok] &= np.abs(depth[ij[ok, 1], ij[ok, 0]] - dist[ok]) < reach
            curves.append((p[ok], ij[ok], dist[ok], np.stack([-tangent[ok, 1], tangent[ok, 0]], 1)))
    wall = np.zeros((H, W), bool)
    for _, ij, _, _ in curves:
        wall[ij[:, 1], ij[:, 0]] = True
    on, beside, seen = [], [], set()
    for p, ij, dist, across in curves:
        for k in range(len(p)):
            if tuple(ij[k]) in seen:
                continue
            seen.add(tuple(ij[k]))
            q = np.floor(p[k] + BESIDE[:, None] * across[k] + 0.5).astype(int)
            q = q[~wall[q[:, 1], q[:, 0]]]
            q = q[np.abs(depth[q[:, 1], q[:, 0]] - dist[k]) < reach]
            if len(q) >= 2:
                on.append(lum[ij[k, 1], ij[k, 0]])
                beside.append(lum[q[:, 1], q[:, 0]].mean())
    return float(np.mean(on) / np.mean(beside)), len(on)


@pytest.mark.slow
def test_the_fur_torus_shows_no_cell_walls():
    """gallery/scenes/fur_torus.toml (pelts, per-cell variation) at 384 x 256: the wall pixels
    (about 10,000) within 3 % of the pixels beside them (observed: +1.7 %; lines through the
    cells' middles, u or v = 1/2, measure +0.7 %, and at 1/4 +1.9 %: the measure's own bias)."""
    ratio, count = torus_band_ratio(SCENES / "fur_torus.toml")
    print(f"fur torus: walls against beside {ratio - 1:+.2%} over {count} wall pixels")
    assert count > 5000
    assert abs(ratio - 1) < 0.03, f"the cell walls' bands differ from their neighbours by {ratio - 1:+.1%}"

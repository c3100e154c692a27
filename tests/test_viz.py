"""vtex.viz: the data behind each view checked against independent computations (the cells'
own forward maps and fold checks, dense texel levels, the pinhole model written out, numpy),
then each view rendered off screen and compared with a cached reference picture.

Reference pictures live in tests/reference_images/ (200x150 PNG). A view matches when the mean
absolute difference over all channels is at most 2 (of 255) and at most 1% of the pixels
differ by more than 40 in some channel: loose enough for anti-aliasing noise, tight enough to
catch a missing actor, a wrong colour map or a moved camera. ``VTEX_UPDATE_REFERENCES=1
pytest tests/test_viz.py`` rewrites them.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
pv = pytest.importorskip("pyvista")

import vtex  # noqa: E402
from helpers import pixel_rays, unit_corners  # noqa: E402
from vtex import deform, viz  # noqa: E402
from vtex.cli import main  # noqa: E402

REFERENCES = Path(__file__).resolve().parent / "reference_images"
SIZE = (200, 150)
MEAN_TOL, PIXEL_TOL, FRACTION_TOL = 2.0, 40, 0.01


# -- scenes ---------------------------------------------------------------------------------
def dimple(height: float, kind: str = "tricubic", cells: int = 12) -> vtex.Shell:
    """A shell over a dimple (a concave bowl): heights past the bowl's radius of curvature
    fold the cells at its bottom. Built knowingly without the fold check."""
    x = np.linspace(-1, 1, cells + 1)
    X, Y = np.meshgrid(x, x, indexing="ij")
    grid = vtex.surfaces.heightfield(-0.35 * np.exp(-(X ** 2 + Y ** 2) / 0.1), size=2)
    top, _ = vtex.mapping.offset(grid, height)
    cells_, nb = vtex.mapping.shell_cells(grid, top, kind)
    tex = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.35), 16)
    return vtex.Shell(cells_, tex, check=False, neighbors=nb)


CAMERA = vtex.Camera(eye=(2.2, -2.8, 2.2), target=(0, 0, -0.05), fov=35)


@pytest.fixture(scope="module")
def folded() -> vtex.Shell:
    return dimple(0.45)


@pytest.fixture(scope="module")
def good() -> vtex.Shell:
    return dimple(0.08)


@pytest.fixture(scope="module")
def mixed_cells(sphere32) -> vtex.Shell:
    """One cell of every kind, one of them folded, side by side."""
    bad = unit_corners() + [3.0, 0, 0]
    bad[7] = [2.8, -0.4, -0.6]  # the top corner pulled through the cell
    cells = [deform.Affine.box([-3, 0, 0], [1, 1, 1]), deform.Trilinear.box([-1.5, 0, 0], [1, 1, 1]),
             deform.Twist(1.2, offset=[0, 0, 0]), deform.Bend(0.8, offset=[1.5, 0, 0]), deform.Trilinear(bad),
             deform.Prism([[4.5, 0, 0], [5.5, 0, 0], [4.5, 1, 0]], [[0, 0, 1], [0.2, 0, 1], [0, 0.2, 1]],
                          [[0, 0], [1.5, 0], [0, 1.5]])]
    return vtex.Shell(cells, sphere32, check=False)


# -- cells ----------------------------------------------------------------------------------
def test_cell_points_are_the_forward_map_of_their_texel_coordinates(mixed_cells):
    grid = viz.cells(mixed_cells)
    U = np.column_stack([grid["u"], grid["v"], grid["w"]])
    owner = np.empty(grid.n_points, np.int64)  # the cell each point belongs to, through the connectivity
    conn = grid.cell_connectivity
    offsets = grid.cell_offsets if hasattr(grid, "cell_offsets") else grid.offset
    for c in range(grid.n_cells):
        owner[conn[offsets[c]:offsets[c + 1]]] = grid["cell_id"][c]
    for i, T in enumerate(mixed_cells.deformations):
        at = owner == i
        np.testing.assert_allclose(grid.points[at], T.forward(U[at]), atol=1e-12)
    # curved kinds are cut into 4^3 pieces, the others are one hexahedron or wedge
    counts = np.bincount(grid["cell_id"])
    assert counts.tolist() == [1, 1, 64, 64, 1, 1]
    assert grid.celltypes[grid["cell_id"] == 5].tolist() == [pv.CellType.WEDGE]


def test_fold_flags_agree_with_the_cells_own_bijectivity_check(mixed_cells, folded):
    for shell, samples in ((mixed_cells, 8), (folded, 8), (folded, 3)):
        grid = viz.cells(shell, samples=samples)
        ids, first = np.unique(grid["cell_id"], return_index=True)
        flags = np.asarray(grid["folded"], bool)[first]
        expected = np.array([not shell.deformations[i].is_bijective(samples) for i in ids])
        np.testing.assert_array_equal(flags, expected)
        np.testing.assert_allclose(grid["det_min"][first], [shell.deformations[i].min_det(samples)[0] for i in ids],
                                   rtol=1e-12, atol=1e-15)
    assert np.asarray(viz.cells(folded)["folded"]).any()
    assert not np.asarray(viz.cells(dimple(0.08))["folded"]).any()
    # the shell's own check (Shell(check=True)) refuses exactly the flagged cells
    grid = viz.cells(folded)
    flagged = sorted(set(grid["cell_id"][np.asarray(grid["folded"], bool)].tolist()))
    with pytest.raises(ValueError, match=f"{len(flagged)} cell\\(s\\) fold"):
        vtex.Shell(folded.deformations, folded.texels)


def test_det_range_against_finite_differences(mixed_cells):
    grid = viz.cells(mixed_cells, samples=4)
    ids, first = np.unique(grid["cell_id"], return_index=True)
    g = np.arange(5) / 4
    lattice = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    h = 1e-6
    for i in ids[:5]:  # hexahedral cells: the (samples + 1)^3 lattice of the unit cube
        T = mixed_cells.deformations[i]
        J = np.stack([(T.forward(lattice + h * e) - T.forward(lattice - h * e)) / (2 * h) for e in np.eye(3)], -1)
        d = np.linalg.det(J)
        assert grid["det_min"][first[i]] == pytest.approx(d.min(), rel=1e-6, abs=1e-8)
        assert grid["det_max"][first[i]] == pytest.approx(d.max(), rel=1e-6, abs=1e-8)


def test_tessellated_volume_converges_to_the_integral_of_det_J(good):
    """Sum of piece volumes (VTK's) against Gauss-Legendre quadrature of det J (numpy)."""
    x, w = np.polynomial.legendre.leggauss(6)
    x, w = (x + 1) / 2, w / 2
    U = np.stack(np.meshgrid(x, x, x, indexing="ij"), -1).reshape(-1, 3)
    W = np.einsum("i,j,k->ijk", w, w, w).ravel()
    exact = sum(float(W @ np.linalg.det(T.jacobian(U))) for T in good.deformations)
    errors = [abs(viz.cells(good, resolution=n).compute_cell_sizes()["Volume"].sum() - exact) / exact for n in (1, 4)]
    assert errors[1] < 1e-3 and errors[1] < errors[0] / 4


def test_iso_lines_lie_on_their_texel_coordinate():
    corners = unit_corners() * [2, 1, 1] + np.random.default_rng(3).uniform(-0.2, 0.2, (8, 3))
    T = deform.Trilinear(corners)
    shell = vtex.Shell([T], vtex.Texel.from_grid([[[1.0]]]))
    lines = viz.iso_lines(viz.cells(shell), count=4)
    assert set(lines["axis"].tolist()) == {0, 1, 2}
    for a in range(3):  # every line vertex inverts (Newton, independently) to its value
        at = lines["axis"] == a
        U = T.inverse(lines.points[at]).U
        np.testing.assert_allclose(U[:, a], lines["value"][at], atol=1e-9)


# -- rays -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def good_scene(good) -> vtex.Scene:
    return vtex.Scene(camera=CAMERA, shells=[good], lights=[vtex.DirectionalLight()])


def test_pixel_ray_is_the_pinhole_model():
    cam = vtex.Camera(eye=(0.3, -2.0, 1.1), target=(0.1, 0.4, 0.2), fov=47)
    O, D = pixel_rays(cam, 31, 17)
    for x, y in [(0, 0), (30, 16), (12, 5)]:
        o, d = viz.pixel_ray(cam, (x, y), (31, 17))
        np.testing.assert_allclose(o, O)
        np.testing.assert_allclose(d, D[y, x], atol=1e-14)


def test_ray_path_is_T_of_the_traversal_points(good_scene, good):
    img = vtex.render(good_scene, 40, 30)
    hit = np.argwhere(img.aovs["crossings"] > 0)
    for y, x in hit[:: max(1, len(hit) // 6)]:
        view = viz.ray(good_scene, (int(x), int(y)), (40, 30))
        rec = view.record
        X = np.array([good.deformations[c].forward(U)[0] for c, U in zip(rec["cell"], rec["U"])])
        np.testing.assert_allclose(view.path.points, X, atol=1e-12)
        np.testing.assert_array_equal(view.crossings["evals"], rec["evals"])
        # on a good shell the crossings lie on the straight ray at their t
        O, D = pixel_rays(good_scene.camera, 40, 30)
        np.testing.assert_allclose(X, O + rec["t"][:, None] * D[y, x], atol=1e-6)
        assert view.path.n_lines == (1 if len(X) > 1 else 0)
        # the first cell crossed is the cell-id AOV of that pixel
        assert rec["cell"][0] == img.aovs["cell_id"][y, x]
        assert sorted(set(view.cells["cell_id"].tolist())) == sorted(set(rec["cell"].tolist()))
        assert rec["evals"].sum() <= rec["total_evals"]


def test_ray_leaves_hold_the_segments(good_scene, good):
    img = vtex.render(good_scene, 40, 30)
    y, x = np.argwhere(img.aovs["crossings"] == img.aovs["crossings"].max())[0]
    view = viz.ray(good_scene, (int(x), int(y)), (40, 30))
    rec, leaves = view.record, view.leaves
    seg, first = np.unique(leaves["segment"], return_index=True)
    assert seg.tolist() == list(range(len(rec["t"])))
    tex = good.texels[0]
    dense = {k: tex.level(k)["density"] for k in range(tex.levels + 1)}
    for k, i in zip(seg, first):
        level, node = int(leaves["level"][i]), int(leaves["node"][i])
        lo = np.array([leaves.extract_cells([i])["u"].min(), leaves.extract_cells([i])["v"].min(),
                       leaves.extract_cells([i])["w"].min()])
        size = 0.5 ** level
        U1 = rec["U"][k]
        # the crossing ends its segment: it lies on the leaf's closed box
        assert np.all(U1 >= lo - 1e-9) and np.all(U1 <= lo + size + 1e-9)
        # the leaf's density is the dense level's value there (an independent lookup)
        ijk = np.minimum((lo / size + 0.5).astype(int), 2 ** level - 1)
        assert leaves["density"][i] == pytest.approx(float(dense[level][tuple(ijk)]))
        assert tex.child[node] < 0 and tex.level_of[node] == level


@pytest.mark.parametrize("x, y", [(5.2, 0.1), (4.7, 0.7)])  # in the texel's tile u = 1; across v = 1
def test_ray_leaves_in_a_prism_lie_in_the_tile_of_the_segment(sphere32, x, y):
    """A prism reads its texel periodically in (u, v): each segment's leaf is a box of the tile
    the segment lies in, holding the crossing that ends it, with the dense level's density."""
    prism = deform.Prism([[4.5, 0, 0], [5.5, 0, 0], [4.5, 1, 0]], [[0, 0, 1], [0.2, 0, 1], [0, 0.2, 1]],
                         [[0, 0], [1.5, 0], [0, 1.5]])
    scene = vtex.Scene(shells=[vtex.Shell([prism], sphere32, check=False)])
    view = viz.ray(scene, origin=(x, y, 3), direction=(0.05, 0.02, -1))
    rec, leaves = view.record, view.leaves
    seg, first = np.unique(leaves["segment"], return_index=True)
    assert seg.tolist() == list(range(len(rec["t"]))) and len(seg) >= 4
    dense = {k: sphere32.level(k)["density"] for k in range(sphere32.levels + 1)}
    tiles = set()
    for k, i in zip(seg, first):
        box = leaves.extract_cells([i])
        lo, size = np.array([box["u"].min(), box["v"].min(), box["w"].min()]), 0.5 ** int(leaves["level"][i])
        U1 = rec["U"][k]
        assert np.all(U1 >= lo - 1e-9) and np.all(U1 <= lo + size + 1e-9)
        if k > 0:  # the segment's midpoint lies in the box: the right tile
            Um = 0.5 * (rec["U"][k - 1] + U1)
            assert np.all(Um >= lo - 1e-12) and np.all(Um <= lo + size + 1e-12)
        tiles.add(tuple(np.floor(lo[:2]).astype(int)))
        ijk = np.minimum(((lo % 1) / size + 0.5).astype(int), 2 ** int(leaves["level"][i]) - 1)
        assert leaves["density"][i] == pytest.approx(float(dense[int(leaves["level"][i])][tuple(ijk)]))
    assert tiles == ({(1, 0)} if x > 5 else {(0, 0), (0, 1)})


def test_explicit_ray_and_argument_errors(good_scene):
    O, D = viz.pixel_ray(good_scene.camera, (20, 15), (40, 30))
    a = viz.ray(good_scene, (20, 15), (40, 30))
    b = viz.ray(good_scene, origin=O, direction=3 * D)
    np.testing.assert_allclose(a.path.points, b.path.points)
    with pytest.raises(ValueError, match="outside the 40x30 image"):
        viz.ray(good_scene, (40, 3), (40, 30))
    with pytest.raises(ValueError, match="size"):
        viz.ray(good_scene, (4, 3))
    with pytest.raises(ValueError, match="not both"):
        viz.ray(good_scene, (4, 3), (40, 30), origin=O, direction=D)
    with pytest.raises(TypeError, match="vtex.Shell"):
        viz.cells(good_scene)
    with pytest.raises(ValueError, match="which must index"):
        viz.cells(good_scene.shells[0], which=[999])


def test_a_ray_that_misses_shows_the_straight_ray_across_the_scene(good_scene):
    """Nothing crossed: no path, and the straight ray is drawn as long as the scene is far."""
    O = np.array(good_scene.camera.eye, float)
    lo, hi = good_scene.shells[0].bounds()
    away = O - 0.5 * (lo + hi)  # pointing away from the shells: nothing to cross
    view = viz.ray(good_scene, origin=O, direction=away)
    assert view.path.n_points == 0 and view.cells.n_cells == 0 and view.leaves.n_cells == 0
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    far = np.max(np.linalg.norm(corners - O, axis=1))
    assert np.linalg.norm(view.straight.points[-1] - O) == pytest.approx(far, rel=1e-6)
    np.testing.assert_allclose(view.straight.points[0], O, atol=1e-6)


# -- leaves, texels, AOVs -------------------------------------------------------------------
def test_leaves_cover_the_texel_with_its_mean_density(sphere32, rng):
    T = deform.Affine(np.diag([2.0, 1.0, 0.5]) + rng.uniform(-0.1, 0.1, (3, 3)), [1, 2, 3])
    shell = vtex.Shell([T], sphere32)
    vol_scale = abs(np.linalg.det(T.placement[0]))
    for level in (2, 4, sphere32.levels):
        boxes = viz.leaves(shell, 0, level, empty=True)
        V = boxes.compute_cell_sizes()["Volume"]
        assert V.sum() == pytest.approx(vol_scale, rel=1e-9)  # the boxes tile the cell
        # node densities are means of their children: sum of density x volume is the root's
        assert float(boxes["density"] @ V) / vol_scale == pytest.approx(float(sphere32.density[0]), rel=1e-5)
    full = viz.leaves(shell, 0)
    assert np.all(full["density"] > 0)
    with pytest.raises(ValueError, match="level must be in"):
        viz.leaves(shell, 0, 9)
    with pytest.raises(ValueError, match="cell must be in"):
        viz.leaves(shell, 1)


def test_prism_leaves_cover_the_uv_triangle(mixed_cells, rng):
    """Every point of the prism where its (periodic) texel holds matter lies in a box shown."""
    T = mixed_cells.deformations[5]
    tex = mixed_cells.texels[0]
    boxes = viz.leaves(mixed_cells, 5, 2)
    uv = T.uvs
    lam = rng.dirichlet([1, 1, 1], 4000)
    U = np.column_stack([lam @ uv, rng.uniform(0, 1, len(lam))])
    dense = tex.level(2)["density"]
    filled = dense[tuple(np.minimum((np.mod(U, 1) * 4).astype(int), 3).T)] > 0
    lo = np.stack([[boxes.extract_cells([c])[a].min() for a in "uvw"] for c in range(boxes.n_cells)])
    hi = lo + 0.5 ** np.asarray(boxes["level"])[:, None]
    inside = np.all((U[:, None] >= lo[None] - 1e-12) & (U[:, None] <= hi[None] + 1e-12), axis=-1).any(1)
    assert filled.any() and np.all(inside[filled])
    assert lo[:, :2].min() >= 0 and hi[:, :2].max() <= 2  # only the tiles the triangle meets


def test_texel_view_surface_is_the_sphere(sphere32):
    view = viz.texel(sphere32)
    r = np.linalg.norm(view.surface.points - 0.5, axis=1)
    assert np.abs(r - 0.35).max() < 1.5 / 32  # within a voxel and a half
    assert view.volume.n_cells == 32 ** 3
    np.testing.assert_allclose(view.volume["density"].reshape(32, 32, 32, order="F"),
                               sphere32.level(5)["density"])


def test_aov_image_orientation(good_scene):
    img = vtex.render(good_scene, 20, 12)
    grid = viz.aov(img, "cell_id")
    assert grid.dimensions == (21, 13, 1)
    cid = grid["cell_id"].reshape(12, 20)  # VTK rows run up
    np.testing.assert_array_equal(cid[::-1], img.aovs["cell_id"])
    epc = viz.aov(img, "evals_per_crossing")["evals_per_crossing"].reshape(12, 20)[::-1]
    c = img.aovs["crossings"]
    np.testing.assert_allclose(epc[c > 0], img.aovs["evals"][c > 0] / c[c > 0])
    with pytest.raises(ValueError, match="name must be one of"):
        viz.aov(img, "normals")


def test_style_sets_background_and_text(good):
    grid = viz.cells(good)
    default = viz.plot(grid, window_size=SIZE)
    np.testing.assert_array_equal(default, viz.plot(grid, window_size=SIZE, style=viz.Style()))
    white = viz.plot(grid, window_size=SIZE, style=viz.Style(background="#ffffff"))
    assert white[0, 0].tolist() == [255, 255, 255] and default[0, 0].tolist() == [28, 30, 36]
    assert viz.Style(font_scale=0.5).scaled(1400).bar("det J", 1)["title_font_size"] == 7
    with pytest.raises(AttributeError):
        viz.Style().background = "red"  # frozen: one style may serve many plotters
    with pytest.raises(TypeError, match="style must be a vtex.viz.Style"):
        viz.plotter(grid, style={"background": "white"})


def test_vtex_imports_without_pyvista(tmp_path):
    code = ("import sys; sys.modules['pyvista'] = None; import vtex, vtex.viz\n"
            "try:\n    vtex.viz.cells(None)\nexcept TypeError:\n    pass\n"
            "tex = vtex.Texel.from_grid([[[1.0]]])\n"
            "try:\n    vtex.viz.cells(vtex.Shell([vtex.deform.Affine()], tex))\n"
            "except ImportError as e:\n    print(e)\n")
    # From another folder: `python -c` puts the working folder first on sys.path, and the project
    # root's vtex/ is the source folder, without the compiled core of an installed (non-editable) vtex.
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert "pip install 'vtex[viz]'" in out.stdout, out.stderr[-2000:]


# -- pictures -------------------------------------------------------------------------------
def compare(name: str, img: np.ndarray) -> None:
    """Against tests/reference_images/NAME.png (rewritten with VTEX_UPDATE_REFERENCES=1)."""
    from PIL import Image

    path = REFERENCES / f"{name}.png"
    if os.environ.get("VTEX_UPDATE_REFERENCES") == "1" or not path.exists():
        if os.environ.get("VTEX_UPDATE_REFERENCES") != "1":
            pytest.fail(f"no reference picture {path}: run VTEX_UPDATE_REFERENCES=1 pytest tests/test_viz.py")
        REFERENCES.mkdir(exist_ok=True)
        Image.fromarray(img).save(path, optimize=True)
        return
    ref = np.asarray(Image.open(path).convert("RGB"))
    assert ref.shape == img.shape, f"{name}: picture is {img.shape}, reference {ref.shape}"
    diff = np.abs(ref.astype(int) - img.astype(int))
    mean, fraction = diff.mean(), (diff.max(-1) > PIXEL_TOL).mean()
    assert mean <= MEAN_TOL and fraction <= FRACTION_TOL, \
        f"{name}: mean difference {mean:.2f} (tolerance {MEAN_TOL}), {fraction:.2%} of pixels off by more than " \
        f"{PIXEL_TOL} (tolerance {FRACTION_TOL:.0%})"


@pytest.fixture(scope="module")
def views(folded, good_scene, sphere32):
    scene = vtex.Scene(camera=CAMERA, shells=[folded], lights=[vtex.DirectionalLight()])
    img = vtex.render(scene, 64, 48)
    return {
        "cells": lambda: viz.plot(viz.cells(folded), camera=CAMERA, window_size=SIZE, iso=True),
        "ray": lambda: viz.plot(viz.ray(good_scene, (100, 75), (200, 150)), window_size=SIZE),
        "leaves": lambda: viz.plot(viz.leaves(folded, 14, 3), window_size=SIZE),
        "texel": lambda: viz.plot(viz.texel(sphere32), window_size=SIZE),
        "aov": lambda: viz.plot(viz.aov(img, "evals"), viz.aov(img, "cell_id"), window_size=SIZE),
        "ray_in_cells": lambda: viz.plot(viz.cells(good_scene.shells[0]), viz.ray(good_scene, (100, 75), (200, 150)),
                                         window_size=SIZE),
    }


@pytest.mark.slow
@pytest.mark.parametrize("name", ["cells", "ray", "leaves", "texel", "aov", "ray_in_cells"])
def test_view_matches_its_reference_picture(views, name):
    img = views[name]()
    assert img.shape == (SIZE[1], SIZE[0], 3)
    again = views[name]()
    np.testing.assert_array_equal(img, again)  # deterministic, or a reference means nothing
    compare(name, img)


def _near(img: np.ndarray, rgb, tol: int) -> np.ndarray:
    return np.abs(img.astype(int) - np.asarray(rgb)).max(axis=-1) <= tol


@pytest.mark.slow
def test_a_ray_shows_through_the_cells_around_it(good_scene):
    """The README's view (a shell's cells and one ray): the cells are drawn faint around the ray
    and the picture looks from the ray's side, so that the ray's path is as visible as alone."""
    view, size = viz.ray(good_scene, (100, 75), (200, 150)), (400, 300)
    alone = viz.plot(view, window_size=size)
    among = viz.plot(viz.cells(good_scene.shells[0]), view, window_size=size)
    path = (255, 208, 0)  # the crossings' polyline
    seen_alone, seen_among = _near(alone, path, 60).sum(), _near(among, path, 60).sum()
    assert seen_alone > 150 and seen_among >= 0.6 * seen_alone, (seen_alone, seen_among)
    background = (28, 30, 36)  # the default Style's
    assert (~_near(among, background, 8)).sum() > 1.5 * (~_near(alone, background, 8)).sum()  # the cells show


@pytest.mark.slow
def test_legend_and_bars_are_drawn_beside_the_views(good_scene):
    """The key (legend and scalar bars) has a panel of its own: no 2D actor over a view, and a
    view's pixels are the same with or without the legend."""
    views = (viz.cells(good_scene.shells[0]), viz.ray(good_scene, (100, 75), (200, 150)))
    p = viz.plotter(*views, window_size=SIZE, off_screen=True)
    try:
        key, view = p.renderers[0], p.renderers[1]
        def overlays(renderer):  # the 2D actors (legend, bars, text) a renderer draws over its view
            props = renderer.GetViewProps()
            items = [props.GetItemAsObject(i) for i in range(props.GetNumberOfItems())]
            return [a.GetClassName() for a in items if a.IsA("vtkActor2D")]

        kinds = overlays(key)
        assert "vtkLegendBoxActor" in kinds and kinds.count("vtkScalarBarActor") == 3, kinds
        assert overlays(view) == []
        assert view.viewport[0] > 0.2 and key.viewport[2] <= view.viewport[0]
    finally:
        p.close()
    with_legend, without = viz.plot(*views, window_size=SIZE), viz.plot(*views, window_size=SIZE, legend=False)
    first = int(round(view.viewport[0] * SIZE[0])) + 1
    np.testing.assert_array_equal(with_legend[:, first:], without[:, first:])
    assert not np.array_equal(with_legend[:, :first], without[:, :first])


@pytest.mark.slow
def test_leaves_have_no_black_floor(folded):
    """Empty and near-empty leaves are coloured, not black on the near-black background."""
    from matplotlib.colors import to_rgb

    from vtex.viz.plotting import _density_cmap

    low = np.asarray(_density_cmap()(0.0)[:3])
    assert low @ [0.2126, 0.7152, 0.0722] > 0.08 and np.abs(low - to_rgb(viz.Style().background)).max() > 0.3
    img = viz.plot(viz.leaves(folded, 14, 3, empty=True), window_size=(400, 300))
    panel = img[:, 110:]
    background = (28, 30, 36)
    leaf = ~_near(panel, background, 8)
    assert leaf.mean() > 0.05
    assert (panel[leaf].max(axis=-1) < 40).mean() < 0.05  # hardly any leaf pixel near black


# -- the command line -----------------------------------------------------------------------
SCENE = """
[render]
size = [80, 60]
[camera]
eye = [2.2, -2.8, 2.2]
target = [0.0, 0.0, -0.05]
fov = 35
[[lights]]
type = "directional"
direction = [-0.3, 0.5, -1.0]
[texels.ball]
file = "ball.vtex"
[[shells]]
surface = { type = "plane", size = 2.0, cells = 4 }
height = 0.3
texels = ["ball"]
"""


@pytest.fixture
def scene_file(tmp_path, sphere32):
    sphere32.save(tmp_path / "ball.vtex")
    path = tmp_path / "scene.toml"
    path.write_text(SCENE)
    return path


def test_folds_ignore_keeps_the_folded_cells_for_the_views():
    """from_surface(folds="ignore") builds the cells the fold check refuses, unchanged: the same
    maps as the building blocks give, and the views flag exactly the cells the FoldError names."""
    x = np.linspace(-1, 1, 13)
    X, Y = np.meshgrid(x, x, indexing="ij")
    grid = vtex.surfaces.heightfield(-0.35 * np.exp(-(X ** 2 + Y ** 2) / 0.1), size=2)
    tex = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.35), 16)
    with pytest.raises(vtex.mapping.FoldError) as refused:
        vtex.Shell.from_surface(grid, 0.45, tex, kind="tricubic")
    with pytest.warns(vtex.mapping.FoldWarning, match=r"keeps (\d+) folded cell") as warned:
        kept = vtex.Shell.from_surface(grid, 0.45, tex, kind="tricubic", folds="ignore")
    assert warned[0].filename == __file__  # the warning points at the caller's line
    for a, b in zip(kept.deformations, dimple(0.45).deformations):
        np.testing.assert_array_equal(a.params, b.params)
    cells = viz.cells(kept, samples=vtex.mapping.GRID_SAMPLES)  # the lattice of the shell's fold check
    flagged = np.unique(cells["cell_id"][cells["folded"]])
    named = sorted(c for c, _, _ in refused.value.cells)  # the first 50 folded cells
    assert f"{len(flagged)} cell(s) of the shell fold" in str(refused.value) and len(flagged) > 0
    assert f"keeps {len(flagged)} folded cell(s)" in str(warned[0].message)
    assert flagged.tolist()[:len(named)] == named


def test_folds_ignore_warns_once_for_mesh_shells_and_motions(recwarn):
    """Prisms over a mesh warn as grid cells do, with the count FoldError gives; a shell in the
    wind warns when built, not again at each pose."""
    tex = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.35), 8)
    torus = vtex.surfaces.torus(1.0, 0.35, cells=(24, 8))
    mesh = vtex.surfaces.TriMesh(torus.triangles())
    with pytest.raises(vtex.mapping.FoldError) as refused:
        vtex.Shell.from_surface(mesh, 0.9, tex)
    count = re.match(r"(\d+) cell", str(refused.value)).group(1)
    vtex.Shell.from_surface(mesh, 0.9, tex, folds="ignore")
    [w] = recwarn.list
    assert issubclass(w.category, vtex.mapping.FoldWarning) and w.filename == __file__
    assert f"keeps {count} folded cell(s) of {len(mesh.faces)}" in str(w.message)
    recwarn.clear()
    windy = vtex.Shell.from_surface(torus, 0.9, tex, folds="ignore", motion=vtex.mapping.Wind(strength=0.3))
    windy.at(0.5), windy.at(1.0)
    assert len(recwarn.list) == 1 and recwarn.list[0].filename == __file__


FOLDED_TORUS = """
[camera]
eye = [0, -4, 3]
target = [0, 0, 0]
[texels.ball]
file = "ball.vtex"
[[shells]]
surface = { type = "torus", major = 1.0, minor = 0.35, cells = [24, 8] }
height = 0.9
folds = "ignore"
texels = ["ball"]
"""


def test_show_looks_at_a_folded_scene_file(tmp_path, sphere32, capsys):
    sphere32.save(tmp_path / "ball.vtex")
    path = tmp_path / "torus.toml"
    path.write_text(FOLDED_TORUS)
    out = tmp_path / "folds.png"
    with pytest.warns(vtex.mapping.FoldWarning):
        assert main(["show", str(path), "--cells", "--screenshot", str(out), "--window", "200x150"]) == 0
    shown = int(re.search(r"(\d+) folded", capsys.readouterr().out).group(1))
    assert out.exists()
    path.write_text(FOLDED_TORUS.replace('folds = "ignore"\n', ""))
    assert main(["show", str(path), "--cells", "--screenshot", str(out)]) == 2
    refused = int(re.search(r"(\d+) cell\(s\) of the shell fold", capsys.readouterr().err).group(1))
    assert shown >= refused > 0  # show's 9^3 lattice finds at least the folds of the check's 7^3


@pytest.mark.slow
def test_show_writes_a_screenshot(scene_file, tmp_path, capsys):
    out = tmp_path / "view.png"
    assert main(["show", str(scene_file), "--cells", "--ray", "40", "30", "--leaves", "5",
                 "--screenshot", str(out), "--window", "240x180"]) == 0
    from PIL import Image
    img = np.asarray(Image.open(out))
    assert img.shape[:2] == (180, 240) and img.std() > 5
    assert "wrote" in capsys.readouterr().out


def test_show_errors(scene_file, tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert main(["show", str(scene_file)]) == 2
    assert "--screenshot" in capsys.readouterr().err
    assert main(["show", str(scene_file), "--ray", "80", "10", "--screenshot", str(tmp_path / "a.png")]) == 2
    assert "outside the 80x60 image" in capsys.readouterr().err
    assert main(["show", str(scene_file), "--leaves", "16", "--screenshot", str(tmp_path / "a.png")]) == 2
    assert "--leaves must be a cell" in capsys.readouterr().err
    assert main(["show", str(scene_file), "--screenshot", str(tmp_path / "a.jpg")]) == 2
    assert ".png" in capsys.readouterr().err
    assert not (tmp_path / "a.png").exists()


def test_a_fibre_texel_shows_its_strands(tmp_path):
    """Fibres never fill half a voxel: the default iso (half the largest density) finds them,
    and the screenshot shows the surface's colour where iso 0.5 showed an empty box."""
    from vtex.author import strands

    curves = [np.array([[x, y, 0.0], [x + 0.1, y, 0.9]]) for x in (0.2, 0.5, 0.8) for y in (0.3, 0.7)]
    fur = strands(curves, radius=0.008, resolution=32)
    peak = float(fur.level(5)["density"].max())
    assert peak < 0.5  # iso 0.5 would find nothing
    view = viz.texel(fur)
    assert view.iso == pytest.approx(peak / 2) and view.surface.n_points > 100
    img = viz.plot(view, window_size=SIZE)
    orange = (img[..., 0].astype(int) - img[..., 2] > 40) & (img[..., 0] > 60)  # the surface's #d08040, shaded
    assert orange.mean() > 0.001, f"only {orange.mean():.2%} of the screenshot shows the strands"
    with pytest.raises(ValueError, match="empty"):
        viz.texel(vtex.Texel.from_grid(np.zeros((4, 4, 4))))

"""Animated shells: wind and gravity move control points only, keep every strand's length,
repeat with the gust period, lean by the closed-form angle; frame sequences from the CLI."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import vtex
from vtex import surfaces
from vtex.cli import main
from vtex.mapping import Wind

CORNERS = np.array([[a, b, c] for c in (0, 1) for b in (0, 1) for a in (0, 1)], float)


@pytest.fixture(scope="module")
def ball():
    return vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.4), 16)


def strands(shell):
    """(base, top) of every cell's corner strands: U = (corner, 0) and (corner, 1)."""
    if isinstance(shell.deformations[0], vtex.deform.Prism):
        lam = np.eye(3)
        U0 = [T.texel_coordinates(lam, 0.0) for T in shell.deformations]
        U1 = [T.texel_coordinates(lam, 1.0) for T in shell.deformations]
    else:
        U0 = [CORNERS[:4]] * len(shell.deformations)
        U1 = [CORNERS[4:]] * len(shell.deformations)
    base = np.concatenate([T.forward(u) for T, u in zip(shell.deformations, U0)])
    top = np.concatenate([T.forward(u) for T, u in zip(shell.deformations, U1)])
    return base, top


@pytest.mark.parametrize("make", [
    lambda tex: vtex.Shell.from_surface(surfaces.plane(size=2, cells=6), 0.3, tex, kind="tricubic",
                                        motion=Wind(strength=0.8, gravity=0.2)),
    lambda tex: vtex.Shell.from_surface(trimesh.creation.icosphere(2, 1.0), 0.2, tex, tiling=4,
                                        motion=Wind(direction=(0, 1, 0), strength=0.6, gravity=0.5)),
], ids=["tricubic plane", "prism sphere"])
def test_wind_moves_only_the_tops_and_keeps_strand_length(make, ball):
    shell = make(ball)
    base0, _ = strands(shell)
    for t in (0.0, 0.37, 1.1):
        posed = shell.at(t)
        base, top = strands(posed)
        np.testing.assert_allclose(base, base0, atol=1e-12)  # the surface does not move
        # the corner strands: exact for trilinear and prism cells; tricubic corners interpolate
        # their B-spline, whose tops are offsets of length height too at the control points
        if isinstance(posed.deformations[0], vtex.deform.Prism):
            np.testing.assert_allclose(np.linalg.norm(top - base, axis=1), 0.2, rtol=1e-12)
        assert all(a is b for a, b in zip(posed.texels, shell.texels)) and len(posed.texels) == len(shell.texels)
        np.testing.assert_array_equal(posed.texel_ids, shell.texel_ids)
        np.testing.assert_array_equal(posed.neighbors, shell.neighbors)
    moved = np.abs(strands(shell.at(0.5))[1] - strands(shell.at(0.0))[1]).max()
    assert moved > 1e-3


def test_trilinear_grass_leans_by_the_closed_form_angle(ball):
    """A steady wind (gust 0) of strength s on a flat field: every strand leans by atan(s)
    towards the wind, with its length kept."""
    s, h = 0.7, 0.25
    grass = vtex.Shell.from_surface(surfaces.plane(size=2, cells=4), h, ball, motion=Wind((1, 1, 0), s, gust=0))
    base, top = strands(grass.at(2.0))
    d = top - base
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), h, rtol=1e-12)
    np.testing.assert_allclose(np.degrees(np.arctan2(np.hypot(d[:, 0], d[:, 1]), d[:, 2])), np.degrees(np.arctan(s)),
                               atol=1e-9)
    np.testing.assert_allclose(d[:, 0], d[:, 1], atol=1e-12)  # along (1, 1)


def test_gusts_repeat_with_their_period_and_travel(ball):
    wind = Wind(strength=0.5, gust=0.8, frequency=0.25, wavelength=1.0)
    grass = vtex.Shell.from_surface(surfaces.plane(size=2, cells=8), 0.2, ball, motion=wind)
    a, b = strands(grass.at(0.3))[1], strands(grass.at(0.3 + 1 / 0.25))[1]
    np.testing.assert_allclose(a, b, atol=1e-12)
    # a gust front moves along +x at wavelength * frequency per unit of time
    X = np.array([[0.0, 0, 0], [0.25, 0, 0]])
    np.testing.assert_allclose(wind(1.0, X[1:]), wind(0.0, X[:1]), atol=1e-12)


def test_gravity_droops_strands_on_the_side_of_a_body(ball):
    m = surfaces.TriMesh(trimesh.creation.icosphere(3, 1.0))
    shell = vtex.Shell.from_surface(m, 0.2, ball, tiling=4, motion=Wind(strength=0.0, gravity=0.6))
    base, top = strands(shell.at(0.0))
    side = np.abs(base[:, 2]) < 0.1  # near the equator the normal is horizontal
    drop = (top - base)[side]
    np.testing.assert_allclose(drop[:, 2] / 0.2, -np.sin(np.arctan(0.6)), atol=0.12)


def test_a_shell_without_motion_is_its_own_pose(ball):
    shell = vtex.Shell.from_surface(surfaces.plane(cells=2), 0.2, ball)
    assert shell.at(3.0) is shell
    with pytest.raises(TypeError, match="motion must be callable"):
        vtex.Shell.from_surface(surfaces.plane(cells=2), 0.2, ball, motion="breeze")
    with pytest.raises(ValueError, match="gust"):
        Wind(gust=1.5)


WINDY = """\
[render]
size = [32, 24]

[animation]
fps = 4
frames = [0, 2]

[camera]
eye = [0, -2.5, 1.5]
target = [0, 0, 0]

[[lights]]
type = "directional"
direction = [-0.3, 0.5, -1]

[texels.blade]
tuft = { count = 12, seed = 2, radius = 0.03, resolution = 16 }

[[shells]]
surface = { type = "plane", size = 2, cells = 4 }
height = 0.4
texels = ["blade"]
kappa = 40
wind = { direction = [1, 0, 0], strength = 0.8, gust = 0.9, frequency = 1.0 }
"""


def test_cli_renders_a_frame_sequence(tmp_path, capsys):
    (tmp_path / "windy.toml").write_text(WINDY)
    out = tmp_path / "grass.png"
    assert main(["render", str(tmp_path / "windy.toml"), "-o", str(out), "--frames", "1:4"]) == 0
    written = sorted(p.name for p in tmp_path.glob("grass_*.png"))
    assert written == ["grass_0001.png", "grass_0002.png", "grass_0003.png"]
    from PIL import Image
    frames = [np.asarray(Image.open(tmp_path / n)) for n in written]
    assert frames[0].shape == (24, 32, 4) or frames[0].shape == (24, 32, 3)
    assert np.abs(frames[0].astype(int) - frames[1].astype(int)).max() > 0  # the grass moved
    # without --frames, the scene's [animation] frames
    assert main(["render", str(tmp_path / "windy.toml"), "-o", str(tmp_path / "g.png")]) == 0
    assert sorted(p.name for p in tmp_path.glob("g_*.png")) == ["g_0000.png", "g_0001.png"]


@pytest.mark.parametrize("frames", ["4:1", "a:b", "3"])
def test_bad_frames_are_a_usage_error(tmp_path, frames, capsys):
    (tmp_path / "windy.toml").write_text(WINDY)
    with pytest.raises(SystemExit) as e:
        main(["render", str(tmp_path / "windy.toml"), "-o", str(tmp_path / "x.png"), "--frames", frames])
    assert e.value.code == 2 and "frames" in capsys.readouterr().err
    assert not list(tmp_path.glob("x*.png"))

"""The gallery scripts run from a clean folder and write what they promise."""

import subprocess
import sys
from pathlib import Path

import pytest

GALLERY = Path(__file__).resolve().parent.parent / "gallery"
SCRIPTS = {"00_demo.py": ["demo.png", "demo.exr"],
           "01_barr_deformations.py": ["barr.png", "barr.exr", "barr_evals.png"],
           "02_texel_from_mesh.py": ["ant.png"], "03_fur_tuft.py": ["tuft.png"],
           "04_texel_library.py": ["library.png", "garden.vtexlib"],
           "05_fur_and_grass.py": ["fur_torus.png", "grass_terrain.png"],
           "06_leaves_on_a_sphere.py": ["leaves_sphere.png", "leaves.vtexlib"],
           "07_fur_on_a_mesh.py": ["fur_ant.png"],
           "08_grass_in_the_wind.py": ["wind_0000.png", "wind_0011.png", "wind.gif"],
           "09_fur_closeup.py": ["fur_closeup.png"],
           "10_debugging_a_shell.py": ["debug_render.png", "debug_cells.png", "debug_ray.png", "debug_leaves.png",
                                       "debug_fixed.png"],
           "11_export_volumes.py": ["fur.vol", "fur.albedo.vol", "fur.sggx.vol", "fur.xml", "fur_mitsuba.png",
                                    "fur_vtex.png"]}


@pytest.mark.slow
@pytest.mark.sweep  # the whole gallery at full size: once in CI, in the newest-release run
@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_gallery_script_runs(script, tmp_path):
    run = subprocess.run([sys.executable, str(GALLERY / script), str(tmp_path)], cwd=tmp_path,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    for name in SCRIPTS[script]:
        assert (tmp_path / name).stat().st_size > 1000, f"{script} did not write {name}"


def test_every_gallery_script_is_tested():
    assert sorted(p.name for p in GALLERY.glob("*.py")) == sorted(SCRIPTS)

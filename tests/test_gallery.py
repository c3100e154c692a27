"""The documentation site builds without warnings, and its gallery runs every script of
``gallery/`` (from a copy of the docs, into folders of the build) showing what each wrote.

One Sphinx build serves every test here (``site``, once per run: the whole gallery, which CI runs
in its newest-release job only). The scripts that render the gallery's scene files render them
at half their width and height here (``VTEX_GALLERY_SCALE=0.5``, which they read; 1 in
``tools/docs.sh``): the same code and pictures in a quarter of the pixels, to fit CI's time."""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
GALLERY = ROOT / "gallery"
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
                                    "fur_vtex.png"],
           "12_render_farm.py": ["farm_0000.exr", "farm_0003.exr", "farm_tiles.png"]}
FRAME = re.compile(r"_\d{4}\.png$")  # frame sequences: the gallery shows their GIF instead


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The site built from copies of docs/ and gallery/: (its docs source folder, its html folder)."""
    tmp = tmp_path_factory.mktemp("site")
    shutil.copytree(ROOT / "docs", tmp / "docs", ignore=shutil.ignore_patterns("_build", "auto_examples",
                                                                                "sg_execution_times.rst"))
    shutil.copytree(GALLERY, tmp / "gallery")
    run = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                          str(tmp / "docs"), str(tmp / "html")], capture_output=True, text=True, timeout=1500,
                         env={**os.environ, "VTEX_GALLERY_SCALE": "0.5"})
    assert run.returncode == 0, f"the docs site does not build without warnings:\n{run.stderr[-4000:]}"
    return tmp / "docs", tmp / "html"


@pytest.mark.slow
@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_gallery_script_runs_and_its_page_shows_its_pictures(script, site):
    docs, html = site
    stem = Path(script).stem
    out = docs / "auto_examples" / "out" / stem
    for name in SCRIPTS[script]:
        assert (out / name).stat().st_size > 1000, f"{script} did not write {name}"
    page = (html / "auto_examples" / f"{stem}.html").read_text()
    shown = set(re.findall(rf"sphx_glr_{stem}_\d+\.(?:png|gif)", page))
    pictures = [n for n in SCRIPTS[script] if n.endswith((".png", ".gif")) and not FRAME.search(n)]
    assert len(shown) >= len(pictures), f"{stem}.html shows {sorted(shown)}; {script} wrote {pictures}"
    for name in shown:
        assert (html / "_images" / name).stat().st_size > 1000


@pytest.mark.slow
def test_api_reference_lists_every_public_name(site):
    import inspect
    import types

    from sphinx.util.inventory import InventoryFile

    import vtex

    _, html = site
    with open(html / "objects.inv", "rb") as f:
        inventory = InventoryFile.load(f, "", lambda base, uri: uri)
    documented = {name for kind, entries in inventory.items() if kind.startswith("py:") for name in entries}
    missing = []
    for name in vtex.__all__:
        obj = getattr(vtex, name)
        if isinstance(obj, types.ModuleType):
            for member in getattr(obj, "__all__", []):
                thing = getattr(obj, member)
                top = member in vtex.__all__ and getattr(vtex, member) is thing
                qualified = f"{obj.__name__}.{member}"
                if (inspect.isclass(thing) or callable(thing)) and not top and qualified not in documented:
                    missing.append(qualified)
        elif f"vtex.{name}" not in documented:
            missing.append(f"vtex.{name}")
    for module in ("vtex.viz", "vtex.library", "vtex.shading", "vtex.sggx", "vtex.scenefile", "vtex.fileformat"):
        assert module in documented, f"the API reference has no page for {module}"
    assert not missing, f"public names missing from the API reference: {missing}"


def test_every_gallery_script_is_tested():
    assert sorted(p.name for p in GALLERY.glob("*.py")) == sorted(SCRIPTS)

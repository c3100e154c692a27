"""sphinx-gallery glue for vtex's gallery scripts.

The scripts write their pictures as files into the folder named by their first argument (they
draw no matplotlib figures), so the gallery runs each one with an output folder of its own
beside its generated page, and after every code block shows the pictures that block wrote.
Frame sequences (``name_0000.png``...) are left out: the script's animated GIF stands for them.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

from sphinx_gallery.scrapers import figure_rst

PICTURES = (".png", ".gif", ".jpg")
FRAME = re.compile(r"_\d{4}$")
_seen: dict[Path, dict[str, int]] = {}  # output folder -> picture name -> mtime_ns when last shown


def out_dir(script_vars: dict) -> Path:
    """The output folder of one script: ``<generated page folder>/out/<script name>``."""
    target = Path(script_vars["target_file"])
    return target.parent / "out" / Path(script_vars["src_file"]).stem


def reset_argv(gallery_conf: dict, script_vars: dict) -> list[str]:
    """The script's arguments: its output folder (made empty, so that each build shows what it wrote)."""
    folder = out_dir(script_vars)
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    _seen[folder] = {}
    return [str(folder)]


def scraper(block, block_vars: dict, gallery_conf: dict) -> str:
    """reST showing the pictures the block wrote or rewrote (copied to sphinx-gallery's image paths)."""
    folder = out_dir(block_vars)
    seen = _seen.setdefault(folder, {})
    new = []
    for p in sorted(folder.glob("*")):
        if p.suffix.lower() not in PICTURES or FRAME.search(p.stem):
            continue
        mtime = p.stat().st_mtime_ns
        if seen.get(p.name) != mtime:
            seen[p.name] = mtime
            new.append(p)
    shown = []
    for p, target in zip(new, block_vars["image_path_iterator"]):
        target = Path(target).with_suffix(p.suffix.lower())
        shutil.copyfile(p, target)
        shown.append(str(target))
    return figure_rst(shown, gallery_conf["src_dir"]) if shown else ""

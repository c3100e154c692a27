"""File writing shared by images and texels: checks before work, atomic replacement."""

from __future__ import annotations

import os
import secrets
from pathlib import Path


def check_writable(path) -> Path:
    """`path` as a Path, or ValueError if it cannot be written (checked before any work)."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ValueError(f"cannot write {path}: the folder {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise ValueError(f"cannot write {path}: the folder {parent} is not writable")
    if path.is_dir():
        raise ValueError(f"cannot write {path}: it is a folder")
    return path


def atomic_write(path: Path, write, suffix: str = "") -> None:
    """Call ``write(tmp_path)`` on a temporary file beside `path`, then rename it into place;
    `suffix` ends the temporary name, for writers that pick the format by extension."""
    parent = path.parent if str(path.parent) else Path(".")
    for _ in range(100):
        tmp = str(parent / f".{path.name}.{secrets.token_hex(6)}.tmp{suffix}")
        try:  # mode 0666 less the umask, like any new file (mkstemp would make it 0600)
            os.close(os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666))
            break
        except FileExistsError:
            continue
    else:
        raise OSError(f"cannot create a temporary file beside {path}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise

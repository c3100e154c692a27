"""The gallery's scene files, shipped with vtex: ``vtex render fur_torus -o fur.png`` works from
``pip install`` alone, and ``vtex.examples.scene("fur_torus")`` gives the scene to Python.

The files are ``gallery/scenes/*.toml`` of the repository (installed into the package as
``vtex/scenes``; from a source checkout they are read where they are). A scene that names
files beside it (``leaves_sphere`` reads the library ``leaves.vtexlib`` that
``gallery/06_leaves_on_a_sphere.py`` writes) needs them there.

Examples
--------
>>> import vtex
>>> "fur_torus" in vtex.examples.names()
True
>>> vtex.examples.path("fur_torus").name
'fur_torus.toml'
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["names", "path", "scene", "folder"]


def folder() -> Path:
    """Where the example scene files are.

    The installed package's ``scenes``, else (a source checkout, an editable install) the
    repository's ``gallery/scenes``.

    Returns
    -------
    pathlib.Path
        The folder holding the ``.toml`` files.

    Raises
    ------
    FileNotFoundError
        When neither holds a scene file.
    """
    here = Path(__file__).resolve().parent
    for candidate in (here / "scenes", here.parent.parent / "gallery" / "scenes"):
        if candidate.is_dir() and any(candidate.glob("*.toml")):
            return candidate
    raise FileNotFoundError(f"vtex's example scenes are missing (looked in {here / 'scenes'}): reinstall vtex")


def names() -> list[str]:
    """The example scenes' names (file names without ``.toml``), sorted.

    Returns
    -------
    list of str
        The names, such as ``"fur_torus"``.
    """
    return sorted(p.stem for p in folder().glob("*.toml"))


def path(name: str) -> Path:
    """The file of example `name`; ValueError listing the names when there is none.

    Parameters
    ----------
    name : str
        An example's name, with or without ``.toml``.

    Returns
    -------
    pathlib.Path
        Its scene file.
    """
    if not isinstance(name, str):
        raise TypeError(f"name must be a str, got {type(name).__name__}")
    p = folder() / f"{name.removesuffix('.toml')}.toml"
    if not p.is_file():
        raise ValueError(f"there is no example scene {name!r}; the examples: {', '.join(names())}")
    return p


def scene(name: str):
    """``(scene, options)`` of example `name`, as :func:`vtex.scenefile.load_scene` reads it.

    Parameters
    ----------
    name : str
        An example's name (see :func:`names`).

    Returns
    -------
    scene : Scene
        The scene, built.
    options : dict
        The file's ``size``, animation and ``render`` options (:func:`vtex.scenefile.load_scene`).
    """
    from .scenefile import load_scene

    return load_scene(path(name))

"""Example data shipped with vtex: the gallery's scene files, a few small meshes, a volume of
another tool, and texels built on the spot, so that the docs' examples and
``vtex render fur_torus -o fur.png`` work from ``pip install`` alone.

- **Scenes** (:func:`names`, :func:`path`, :func:`scene`): the files ``gallery/scenes/*.toml``
  of the repository. A scene that names files beside it (``leaves_sphere`` reads the library
  ``leaves.vtexlib`` that ``gallery/06_leaves_on_a_sphere.py`` writes) needs them there.
- **Files** (:func:`files`, :func:`data_path`, :func:`mesh`, :func:`copy`), in
  ``gallery/data/`` of the repository, 61 kB in all: ``pebble.ply``, a closed pebble of 1,280
  triangles with vertex colours (it voxelizes in ``mode="volume"``); ``leaf.obj``, an open
  sheet of 384 triangles (``mode="surface"``); ``stem.obj``, a thin closed cylinder ending at
  the leaf's base (the three made from formulas by ``tools/make_example_meshes.py``); and
  ``smoke.vdb``, an OpenVDB fog volume (a float grid ``smoke``: a ball of radius 6 voxels of
  value 2.5, as ``tools/make_vdb_fixtures.py`` writes it with OpenVDB).
- **Texels** (:func:`texels`, :func:`texel`): built on the spot, seeded, in a fraction of a
  second at the default 32³: ``pebble`` and ``leaf`` from the meshes, ``fur`` and ``grass``
  the pelts of the gallery's ``fur_torus`` and ``grass_terrain`` scenes.

The files are installed into the package (``vtex/scenes``, ``vtex/data``, by
``CMakeLists.txt``); from a source checkout or an editable install they are read where they
are in the repository.

Examples
--------
>>> import vtex
>>> "fur_torus" in vtex.examples.names()
True
>>> vtex.examples.path("fur_torus").name
'fur_torus.toml'
>>> vtex.examples.files()
['leaf.obj', 'pebble.ply', 'smoke.vdb', 'stem.obj']
>>> vtex.examples.texel("pebble", resolution=16).metadata["mode"]
'volume'
"""

from __future__ import annotations

import shutil
from pathlib import Path

__all__ = ["names", "path", "scene", "folder", "files", "data_path", "mesh", "copy", "texels", "texel"]

_KINDS = {"scenes": "*.toml", "data": "*.*"}

# The texels of texel(): what each is built from. The pelts are the [texels] tables of the
# gallery's scenes (fur_torus.toml, grass_terrain.toml), one copy each.
_PELTS = {
    "fur": dict(pelt=dict(count=320, seed=3, length=0.9, length_variation=0.3, lean=0.35, droop=0.15, clumps=24,
                          clumping=0.4),
                strands=dict(radius=0.008, albedo_root=(0.30, 0.18, 0.10), albedo_tip=(0.90, 0.72, 0.45))),
    "grass": dict(pelt=dict(count=260, seed=5, length=0.9, length_variation=0.4, lean=0.3, droop=0.2, clumps=30,
                            clumping=0.5),
                  strands=dict(radius=0.006, albedo_root=(0.12, 0.28, 0.06), albedo_tip=(0.60, 0.82, 0.30))),
}
_MESH_TEXELS = {"pebble": "pebble.ply", "leaf": "leaf.obj"}


def folder(kind: str = "scenes") -> Path:
    """Where the example files of `kind` are.

    Parameters
    ----------
    kind : {"scenes", "data"}
        The scene files (``*.toml``) or the other files (meshes, a volume).

    Returns
    -------
    pathlib.Path
        The installed package's ``vtex/<kind>`` folder, else (a source checkout, an editable
        install) the repository's ``gallery/<kind>``.

    Raises
    ------
    FileNotFoundError
        When neither holds a file of that kind.

    Examples
    --------
    >>> import vtex
    >>> vtex.examples.folder().name, vtex.examples.folder("data").name
    ('scenes', 'data')
    """
    if kind not in _KINDS:
        raise ValueError(f"kind must be one of {sorted(_KINDS)}, got {kind!r}")
    here = Path(__file__).resolve().parent
    for candidate in (here / kind, here.parent.parent / "gallery" / kind):
        if candidate.is_dir() and any(candidate.glob(_KINDS[kind])):
            return candidate
    raise FileNotFoundError(f"vtex's example {kind} are missing (looked in {here / kind}): reinstall vtex")


def names() -> list[str]:
    """The example scenes' names.

    Returns
    -------
    list of str
        The scene files' names without ``.toml``, sorted: what :func:`path`, :func:`scene`,
        ``vtex render`` and ``vtex show`` take.

    Examples
    --------
    >>> import vtex
    >>> "grass_wind" in vtex.examples.names()
    True
    """
    return sorted(p.stem for p in folder().glob("*.toml"))


def path(name: str) -> Path:
    """The file of example scene `name`.

    Parameters
    ----------
    name : str
        One of :func:`names` (``"fur_torus"``; a trailing ``.toml`` is allowed).

    Returns
    -------
    pathlib.Path
        The scene file.

    Raises
    ------
    ValueError
        When there is no such example; the message lists them.

    Examples
    --------
    >>> import vtex
    >>> vtex.examples.path("fur_torus.toml").suffix
    '.toml'
    """
    if not isinstance(name, str):
        raise TypeError(f"name must be a str, got {type(name).__name__}")
    p = folder() / f"{name.removesuffix('.toml')}.toml"
    if not p.is_file():
        raise ValueError(f"there is no example scene {name!r}; the examples: {', '.join(names())}")
    return p


def scene(name: str):
    """Example scene `name`, built.

    Parameters
    ----------
    name : str
        One of :func:`names`.

    Returns
    -------
    tuple
        ``(scene, options)`` as :func:`vtex.scenefile.load_scene` reads the file: the
        :class:`vtex.Scene` and the render options of its ``[render]`` table.

    Examples
    --------
    >>> import vtex
    >>> scene, options = vtex.examples.scene("fur_torus")
    >>> options["size"]
    (768, 512)
    """
    from .scenefile import load_scene

    return load_scene(path(name))


def files() -> list[str]:
    """The example files' names (meshes and a volume).

    Returns
    -------
    list of str
        Sorted, with their extensions (``"pebble.ply"``): what :func:`data_path` and
        :func:`copy` take (with or without the extension), and of the meshes :func:`mesh`.

    Examples
    --------
    >>> import vtex
    >>> "leaf.obj" in vtex.examples.files()
    True
    """
    return sorted(p.name for p in folder("data").iterdir() if p.is_file() and not p.name.startswith("."))


def data_path(name: str) -> Path:
    """The example file `name`.

    Parameters
    ----------
    name : str
        One of :func:`files`, with or without its extension (``"pebble"`` or ``"pebble.ply"``).

    Returns
    -------
    pathlib.Path
        The shipped file (read it, do not write it: :func:`copy` gives a copy of your own).

    Raises
    ------
    ValueError
        When there is no such file; the message lists them.

    Examples
    --------
    >>> import vtex
    >>> vtex.examples.data_path("pebble").name
    'pebble.ply'
    """
    if not isinstance(name, str):
        raise TypeError(f"name must be a str, got {type(name).__name__}")
    names = files()
    match = [f for f in names if name in (f, f.rsplit(".", 1)[0])]
    if not match:
        raise ValueError(f"there is no example file {name!r}; the example files: {', '.join(names)}")
    return folder("data") / match[0]


def mesh(name: str):
    """Example mesh `name`, loaded.

    Parameters
    ----------
    name : str
        ``"pebble"``, ``"leaf"`` or ``"stem"`` (a mesh of :func:`files`), with or without its
        extension.

    Returns
    -------
    trimesh.Trimesh
        The mesh as the file holds it (vertices not merged), its vertex colours included.

    Examples
    --------
    >>> import vtex
    >>> pebble = vtex.examples.mesh("pebble")
    >>> len(pebble.faces), pebble.is_watertight
    (1280, True)
    """
    import trimesh

    p = data_path(name)
    if p.suffix not in (".ply", ".obj"):
        raise ValueError(f"{name!r} is not an example mesh; the meshes: "
                         f"{', '.join(f for f in files() if f.endswith(('.ply', '.obj')))}")
    return trimesh.load(p, force="mesh", process=False)


def copy(*names: str, folder: str | Path = ".") -> list[Path]:
    """Copies example files into `folder`, to try vtex's commands on files of your own.

    Parameters
    ----------
    *names : str
        Files of :func:`files`, with or without their extensions.
    folder : str or path-like, default "."
        Where to write them (it must exist); a file of the same name there is replaced.

    Returns
    -------
    list of pathlib.Path
        The copies, in the order of `names`.

    Examples
    --------
    >>> import tempfile, vtex
    >>> [p.name for p in vtex.examples.copy("leaf", "stem.obj", folder=tempfile.mkdtemp())]
    ['leaf.obj', 'stem.obj']
    """
    if not names:
        raise TypeError(f"copy needs the names of example files, of: {', '.join(files())}")
    target = Path(folder)
    if not target.is_dir():
        raise ValueError(f"folder must be an existing folder, got {str(folder)!r}: create it first")
    sources = [data_path(n) for n in names]  # every name checked before anything is written
    return [Path(shutil.copyfile(s, target / s.name)) for s in sources]


def texels() -> list[str]:
    """The example texels' names.

    Returns
    -------
    list of str
        What :func:`texel` builds, sorted.

    Examples
    --------
    >>> import vtex
    >>> vtex.examples.texels()
    ['fur', 'grass', 'leaf', 'pebble']
    """
    return sorted([*_PELTS, *_MESH_TEXELS])


def texel(name: str, resolution: int = 32):
    """Example texel `name`, built on the spot (seeded: the same texel every time).

    Parameters
    ----------
    name : str
        ``"pebble"`` (:func:`mesh` ``"pebble"`` voxelized, ``mode="volume"``), ``"leaf"``
        (the leaf sheet, ``mode="surface"``), ``"fur"`` or ``"grass"`` (the tileable pelts of
        the gallery's ``fur_torus`` and ``grass_terrain`` scenes: :func:`vtex.author.pelt`
        voxelized by :func:`vtex.author.strands`).
    resolution : int, default 32
        Voxels a side, a power of two (a fraction of a second at 32, about a second at 128).

    Returns
    -------
    vtex.Texel
        The texel; its ``metadata["mode"]`` says how it was made (``"volume"``, ``"surface"`` or
        ``"fibres"``).

    Examples
    --------
    >>> import vtex
    >>> fur = vtex.examples.texel("fur", resolution=16)
    >>> fur.resolution, float(fur.density.max()) > 0
    (16, True)
    """
    from . import author
    from .texel import Texel

    if name in _MESH_TEXELS:
        return Texel.from_mesh(mesh(_MESH_TEXELS[name]), resolution=resolution)
    if name in _PELTS:
        recipe = _PELTS[name]
        return author.strands(author.pelt(**recipe["pelt"]), resolution=resolution, **recipe["strands"])
    raise ValueError(f"there is no example texel {name!r}; the example texels: {', '.join(texels())}")

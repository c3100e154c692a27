"""Scenes as TOML files: camera, lights, texels, shells over base surfaces, meshes.

A scene file is data only: it names files (relative to the scene file) and parameters, and
never executes code. Every key is checked before anything is built; an error names the
file, the key and its line, and says what was expected::

    [camera]
    eye = [0, -3.2, 2.2]
    target = [0, 0, 0]
    fov = 40

    [[lights]]
    type = "directional"          # or "point" (with position)
    direction = [-0.3, 0.5, -1]
    intensity = 1.0

    [texels.fur]
    file = "fur.vtex"             # or library = "x.vtexlib", or tuft = { ... } or pelt = { ... }
                                  # (strands built here: vtex.author.tuft or vtex.author.pelt)

    [[shells]]
    surface = { type = "torus", major = 1.0, minor = 0.35, cells = [48, 16] }
    height = 0.12
    texels = ["fur"]
    kind = "tricubic"             # or "trilinear"
    base_color = [0.35, 0.25, 0.18]

    [[meshes]]
    type = "plane"                # or file = "bunny.ply" (its own colours unless color is given)
    center = [0, 0, -0.5]
    size = 8

The ``[render]`` table may set ``size = [w, h]``, ``ambient`` and ``background``, and how to
render: ``shading = "ellipsoid"`` (or ``"sggx"``, ``"normal"``; ``"auto"`` by default),
``samples``, ``mean``, ``volume_shadows = true`` (or ``"cache"``, what true means, ``"exact"``,
``false``), ``shadow_lod``, ``lod``, ``spp``, ``refine``,
``interpolation = "nearest"`` (``"trilinear"`` by default), ``seed`` and ``film`` (``"auto"``
by default: the EXR without the background, the PNG with it; ``"opaque"``, ``"transparent"``) (the arguments of
:func:`vtex.render`); where it does not set ``spp``, ``lod`` or ``refine``, they are
antialiasing's defaults, :data:`vtex.antialias.DEFAULT` (``spp = 1`` and ``lod = 0`` turn it
off; an ``spp`` set alone puts that many samples in every pixel). A shell
may blow in the wind (``wind = { direction = [1, 0, 0], strength = 0.4, gust = 0.5,
frequency = 0.5, wavelength = 2.0, gravity = 0.0 }``, see :class:`vtex.mapping.Wind`); the
``[animation]`` table sets ``fps`` (default 24) and the default ``frames = [first, end]`` of
``vtex render --frames``.

A ``pelt = { ... }`` texel takes the arguments of :func:`vtex.author.pelt` (``count``, ``seed``,
``length``, ``length_variation``, ``lean``, ``direction``, ``direction_spread``, ``droop``,
``curl``, ``curl_radius``, ``clumps``, ``clumping``, ``segments``) and of
:func:`vtex.author.strands` (``radius``, ``resolution``, ``albedo_root``, ``albedo_tip``), and
``copies = k`` makes ``k`` pelts of seeds ``seed``, ``seed + 1``, ... for the cells to choose
among. A shell over a grid takes ``offsets = true`` and ``variants = k``, the per-cell
variation of :meth:`vtex.Shell.from_surface` (not over meshes).
"""

from __future__ import annotations

import re
import tomllib
import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np

from . import surfaces
from ._checks import MAX_COORDINATE
from ._io import describe, load_npy
from .antialias import with_default
from .author import clump, load_mesh, pelt, strands, tuft
from .library import TexelLibrary
from .mapping import Wind, check_shell_memory
from .scene import MAX_LIGHT, Camera, DirectionalLight, Mesh, PointLight, Scene, Shell
from .settings import RenderSettings, check_size
from .surfaces import check_grid_memory
from .texel import Texel

__all__ = ["load_scene", "check", "build", "CheckedScene", "SceneFileError", "TABLES", "SURFACES", "WIND", "TUFT",
           "PELT", "PYVISTA_EXAMPLES", "RENDER_OPTIONS"]


class SceneFileError(ValueError):
    """A scene file that cannot be read or does not describe a valid scene."""


# Allowed keys of each table, with what a value must be: a checker returning the value or
# raising ValueError with what was expected.
def _num(v, low=None, positive=False, high=None):
    what = "a positive number" if positive else f"a number >= {low}" if low is not None else "a finite number"
    if high is not None:
        what = f"a number in [{low}, {high:g}]"
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or \
            (positive and v <= 0) or (low is not None and v < low) or (high is not None and v > high):
        raise ValueError(what)
    return float(v)


def _strength(v):
    """A light intensity or specular strength, within the bound the scene's constructors apply."""
    return _num(v, low=0, high=MAX_LIGHT)


def _rgb(v):
    """A colour: three numbers in [0, MAX_LIGHT], the bound of the scene's constructors."""
    a = _vec(v)
    if np.any(a < 0) or np.any(a > MAX_LIGHT):
        raise ValueError(f"a list of 3 numbers in [0, {MAX_LIGHT:g}]")
    return a


def _vec(v, n=3):
    if not isinstance(v, list) or len(v) != n or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                           for x in v):
        raise ValueError(f"a list of {n} numbers")
    a = np.array(v, np.float64)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"a list of {n} finite numbers")
    return a


def _int(v, low=0, high=1 << 20):
    if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high:
        raise ValueError(f"an integer in [{low}, {high}]")
    return v


def _unit(v):
    x = _num(v, low=0)
    if x > 1:
        raise ValueError("a number in [0, 1]")
    return x


def _str(v, choices=None):
    if not isinstance(v, str) or (choices and v not in choices):
        raise ValueError(f"one of {sorted(choices)}" if choices else "a string")
    return v


# The [render] options a scene file may set: those of vtex.RenderSettings but the mode (a
# file's shells are curved; straight rays take affine cells only). Their values are checked
# by RenderSettings itself, so that a file, vtex.render and the command line say the same.
RENDER_OPTIONS = tuple(n for n in RenderSettings.names() if n != "mode")
_SETTING = object()


def _frames(v):
    if not (isinstance(v, list) and len(v) == 2 and all(isinstance(x, int) and not isinstance(x, bool) for x in v)
            and 0 <= v[0] < v[1]):
        raise ValueError("[first, end] frame numbers with 0 <= first < end (end not rendered, as in range())")
    return tuple(v)


def _image_size(v):
    """[w, h] in whole pixels, within what :func:`vtex.render` takes (its own rule, not a copy)."""

    def whole(x):  # 640 or 640.0, not 640.5
        return not isinstance(x, bool) and (isinstance(x, int) or (isinstance(x, float) and x.is_integer()))

    if not (isinstance(v, list) and len(v) == 2 and all(whole(x) for x in v)):
        raise ValueError("[width, height], two integers (whole pixels)")
    try:
        return check_size(*(int(x) for x in v))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"a size vtex.render takes ({exc})") from None


def _names(v):
    if not (isinstance(v, list) and v and all(isinstance(x, str) for x in v)):
        raise ValueError("a non-empty list of texel names (strings)")
    return v


def _cells(v):
    if isinstance(v, int) and not isinstance(v, bool):
        return (_int(v, 1, 1 << 14),) * 2
    if isinstance(v, list) and len(v) == 2:
        return tuple(_int(x, 1, 1 << 14) for x in v)
    raise ValueError("a count or [nu, nv]")


PYVISTA_EXAMPLES = ("ant.ply", "airplane.ply", "nut.ply", "sphere.ply", "globe.vtk")


def _tiling(v):
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return (_num(v, positive=True),) * 2
    if isinstance(v, list) and len(v) == 2:
        return tuple(_num(x, positive=True) for x in v)
    raise ValueError("a positive number or [a, b]")


def _per_vertex(v):
    """A number, or a .npy file of one value per vertex (data only)."""
    if isinstance(v, str):
        if not v.endswith(".npy"):
            raise ValueError("a positive number or a .npy file of one value per vertex")
        return v
    return _num(v, positive=True)


SURFACES = {
    "plane": {"size": _num, "cells": _cells, "center": _vec},
    "heightfield": {"size": _num, "cells": _cells, "center": _vec, "amplitude": _num, "frequency": lambda v: _vec(v, 2),
                    "file": _str},
    "sphere": {"radius": lambda v: _num(v, positive=True), "cells": _cells, "center": _vec, "cap": _num},
    "cylinder": {"radius": lambda v: _num(v, positive=True), "height": lambda v: _num(v, positive=True),
                 "cells": _cells, "center": _vec},
    "torus": {"major": lambda v: _num(v, positive=True), "minor": lambda v: _num(v, positive=True),
              "cells": _cells, "center": _vec},
    # Triangle meshes (prism shells): a file next to the scene, or one of the meshes pyvista ships.
    "mesh": {"file": _str, "example": lambda v: _str(v, set(PYVISTA_EXAMPLES)), "uv": bool,
             "scale": lambda v: _num(v, positive=True), "rotate": _vec, "offset": _vec},
    "icosphere": {"radius": lambda v: _num(v, positive=True), "subdivisions": lambda v: _int(v, 0, 7),
                  "center": _vec},
}
WIND = {"direction": _vec, "strength": lambda v: _num(v, low=0), "gust": lambda v: _unit(v),
        "frequency": lambda v: _num(v, low=0), "wavelength": lambda v: _num(v, positive=True),
        "gravity": lambda v: _num(v, low=0)}
# Strand lengths are in texel units (the texel is the unit cube): past 10 they only cost memory.
TUFT = {"count": lambda v: _int(v, 1, 100_000), "seed": _int, "spread": lambda v: _num(v, low=0, high=10),
        "height": lambda v: _num(v, low=0, high=10), "lean": _num, "droop": lambda v: _num(v, low=-10, high=10),
        "curl": _num, "radius": lambda v: _num(v, positive=True),
        "resolution": lambda v: _int(v, 1, 256), "albedo_root": _vec, "albedo_tip": _vec,
        "tufts": lambda v: _int(v, 1, 1000)}
# A pelt (vtex.author.pelt): strands over the whole tile, periodic; `copies` pelts of seeds
# seed, seed + 1, ... (texel variants that the cells choose among).
PELT = {"count": lambda v: _int(v, 1, 100_000), "seed": _int, "length": lambda v: _num(v, positive=True, high=10),
        "length_variation": _unit, "lean": lambda v: _num(v, low=0, high=np.pi / 2), "direction": _num,
        "direction_spread": lambda v: _num(v, low=0, high=100), "droop": lambda v: _num(v, low=-10, high=10),
        "curl": lambda v: _num(v, low=0, high=1000), "curl_radius": _unit,
        "clumps": lambda v: _int(v, 0, 100_000), "clumping": _unit, "segments": lambda v: _int(v, 1, 1000),
        "radius": lambda v: _num(v, positive=True), "resolution": lambda v: _int(v, 1, 256), "albedo_root": _vec,
        "albedo_tip": _vec, "copies": lambda v: _int(v, 1, 16)}
TABLES = {
    "camera": {"eye": _vec, "target": _vec, "up": _vec, "fov": lambda v: _num(v, positive=True)},
    "render": {"size": _image_size,
               "ambient": _rgb, "background": _rgb,
               # how to render: the options of vtex.RenderSettings, checked by it (its messages)
               **{name: _SETTING for name in RENDER_OPTIONS}},
    "animation": {"fps": lambda v: _num(v, positive=True), "frames": lambda v: _frames(v)},
    "lights": {"type": lambda v: _str(v, {"directional", "point"}), "direction": _vec, "position": _vec,
               "color": _rgb, "intensity": _strength},
    "texels": {"file": _str, "library": _str, "tuft": dict, "pelt": dict},
    "shells": {"surface": dict, "height": _per_vertex, "texels": _names,
               "kind": lambda v: _str(v, {"trilinear", "tricubic", "prism"}), "tiling": _tiling, "comb": _vec,
               "density_scale": _per_vertex,
               "seed": _int, "rotations": bool, "offsets": bool, "variants": lambda v: _int(v, 1, 64),
               "kappa": lambda v: _num(v, low=0), "specular": _strength,
               "shininess": lambda v: _num(v, low=0), "folds": lambda v: _str(v, {"raise", "clamp", "ignore"}),
               "base_color": _rgb, "wind": dict},
    "meshes": {"type": lambda v: _str(v, {"plane"}), "file": _str, "center": _vec, "size": _num,
               "tiles": lambda v: _int(v, 1, 1024), "color": _rgb, "specular": _strength,
               "scale": lambda v: _num(v, positive=True), "offset": _vec},
}


class _Source:
    """The scene file's text, to find the line of a key for error messages."""

    def __init__(self, path: Path, text: str):
        self.path, self.lines = path, text.splitlines()

    def line(self, table: str, index, key: str | None) -> int | None:
        """1-based line of `key` in the `index`-th `[[table]]` (or in `[table]` / `[table.name]`)."""
        if not table:  # a top-level table or key
            return self.top(key) if key else None
        if isinstance(index, int):
            headers = [k for k, l in enumerate(self.lines) if re.match(rf"\s*\[\[\s*{table}\s*\]\]", l)]
        else:
            name = f"{table}.{index}" if index is not None else table
            headers = [k for k, l in enumerate(self.lines) if re.match(rf"\s*\[\s*{re.escape(name)}\s*\]", l)]
            index = 0
        if index < len(headers):
            start = headers[index]
        else:  # written inline (``lights = [{...}]``, ``camera = {...}``): search from there
            top = self.top(table)
            if top is None:
                return None
            start = top - 1
        if key is None:
            return start + 1
        for k in range(start, len(self.lines)):
            if k > start and re.match(r"\s*\[", self.lines[k]):
                break
            if re.match(rf"\s*{re.escape(key)}\s*=", self.lines[k]) or re.search(rf"[{{,]\s*{re.escape(key)}\s*=",
                                                                                 self.lines[k]):
                return k + 1
        return start + 1

    def top(self, name: str) -> int | None:
        """1-based line where the top-level `name` starts: its header (``[name]``, ``[[name]]``,
        ``[name.x]``) or a key ``name = ...`` before the first header (where top-level keys are)."""
        header = re.compile(rf"\s*\[\[?\s*{re.escape(name)}\s*[\].]")
        key = re.compile(rf"\s*{re.escape(name)}\s*[.=]")
        before_headers = True
        for k, l in enumerate(self.lines):
            if header.match(l):
                return k + 1
            before_headers = before_headers and not re.match(r"\s*\[", l)
            if before_headers and key.match(l):
                return k + 1
        return None

    def error(self, where: str, message: str, table="", index=None, key=None) -> SceneFileError:
        line = self.line(table, index, key)
        at = f", line {line}" if line else ""
        return SceneFileError(f"{self.path}{at}: {where}: {message}")


def _got(value) -> str:
    """What came, short: a TOML value of the wrong type may be a whole table or a long array."""
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list) and any(isinstance(x, dict) for x in value):
        return "an array of tables"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _table(src: _Source, value, where: str, form: str, tname="", index=None, key=None) -> dict:
    """`value` if it is a TOML table, else the error saying it must be one (written as `form`)."""
    if not isinstance(value, dict):
        raise src.error(where, f"must be a table ({form}), got {_got(value)}", tname, index, key)
    return value


def _tables(src: _Source, data: dict, name: str) -> list:
    """The array of tables ``[[name]]`` of the file (empty if absent), every element a table."""
    value = data.get(name, [])
    if not isinstance(value, list):
        raise src.error(name, f"must be an array of tables [[{name}]], got {_got(value)}", "", None, name)
    for i, x in enumerate(value):
        _table(src, x, f"{name}[{i}]", f"an element of [[{name}]]", "", None, name)
    return value


def _check(src: _Source, table: dict, schema: dict, where: str, tname: str, index) -> dict:
    out = {}
    for key, value in table.items():
        if key not in schema:
            raise src.error(f"{where}.{key}", f"unknown key; expected one of {sorted(schema)}", tname, index, key)
        kind = schema[key]
        if kind is _SETTING:
            try:
                out[key] = getattr(RenderSettings(**{key: value}), key)
            except (TypeError, ValueError) as exc:
                raise src.error(f"{where}.{key}", str(exc), tname, index, key) from None
            continue
        try:
            if kind in (dict, list, bool):
                if not isinstance(value, kind):
                    raise ValueError({dict: "a table", list: "a list", bool: "true or false"}[kind])
                out[key] = value
            else:
                out[key] = kind(value)
        except ValueError as exc:
            raise src.error(f"{where}.{key}", f"must be {exc}, got {_got(value)}", tname, index, key) from None
    return out


def load_scene(path):
    """Read a scene file into ``(scene, options)``.

    The options hold what the file sets of ``size`` ([render]), ``fps`` and ``frames``
    ([animation]), and ``render``: the keyword arguments of :func:`vtex.render` that [render] sets
    (``shading``, ``samples``, ``mean``, ``volume_shadows``, ``shadow_lod``, ``lod``, ``spp``,
    ``refine``, ``interpolation``, ``seed``), with antialiasing's from
    :data:`vtex.antialias.DEFAULT` where the file does not set them
    (:func:`vtex.antialias.with_default`).

    Parameters
    ----------
    path : str or os.PathLike
        A TOML scene file.

    Returns
    -------
    scene : Scene
        The scene, built.
    options : dict
        As above.

    Raises
    ------
    SceneFileError
        Naming the file, the key and its line, for anything wrong in the file.

    Examples
    --------
    >>> import tempfile, pathlib, vtex
    >>> from vtex.scenefile import load_scene
    >>> f = pathlib.Path(tempfile.mkdtemp()) / "s.toml"
    >>> _ = f.write_text('[camera]\\neye = [0, -3, 1]\\n[[meshes]]\\ntype = "plane"\\n')
    >>> scene, options = load_scene(f)
    >>> len(scene.meshes), options == {"render": vtex.antialias.DEFAULT}
    (1, True)
    """
    return build(check(path))


class CheckedScene(NamedTuple):
    """A scene file read and checked whole, nothing built yet: what :func:`build` takes.

    ``options`` are :func:`load_scene`'s (the CLI reads them before the scene is built).

    Parameters
    ----------
    src : object
        The file's path and text, for error messages that name its lines.
    camera : dict
        The checked [camera] table.
    render_opts : dict
        The checked [render] table.
    lights : list of dict
        The checked [[lights]] tables.
    texel_specs : dict of str to dict
        The checked [texels.NAME] tables, by name.
    shells : list of dict
        The checked [[shells]] tables (their surface as ``(type, table)``, files resolved).
    meshes : list of dict
        The checked [[meshes]] tables.
    options : dict
        ``size``, the animation's ``fps`` and ``frames``, and ``render`` (the render options).
    """

    src: "_Source"
    camera: dict
    render_opts: dict
    lights: list
    texel_specs: dict
    shells: list
    meshes: list
    options: dict


def check(path) -> CheckedScene:
    """Read and check a scene file (every key, type and file it names), building nothing.

    ``load_scene(path) == build(check(path))``, and what is wrong is refused before any work.

    Parameters
    ----------
    path : str or os.PathLike
        A TOML scene file.

    Returns
    -------
    CheckedScene
        The checked tables.

    Raises
    ------
    SceneFileError
        For a missing or unreadable file, invalid TOML, or an unknown key, a wrong type or a
        missing file, naming the key and its line.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from vtex.scenefile import build, check
    >>> f = pathlib.Path(tempfile.mkdtemp()) / "s.toml"
    >>> _ = f.write_text('[render]\\nsize = [64, 48]\\n[[meshes]]\\ntype = "plane"\\n')
    >>> checked = check(f)
    >>> checked.options["size"], len(build(checked)[0].meshes)
    ((64, 48), 1)
    """
    path = Path(path)
    why = describe(path)
    if why:
        raise SceneFileError(f"scene file {path} {why}")
    text = path.read_text(encoding="utf-8", errors="replace")
    src = _Source(path, text)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneFileError(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:  # tomllib parses nested arrays and tables recursively
        raise SceneFileError(f"{path}: arrays or tables nested too deeply to read") from None
    known = {"camera", "render", "animation", "lights", "texels", "shells", "meshes"}
    for key in data:
        if key not in known:
            raise src.error(key, f"unknown table; expected some of {sorted(known)}", "", None, key)
    base = path.parent

    def file_at(name, where, tname, index, key):
        f = (base / name).resolve()
        problem = describe(f)  # "does not exist", "is a directory", "is a device, not a regular file"...
        if problem:
            raise src.error(where, f"file {f} {problem} (paths are relative to the scene file)", tname, index, key)
        return f

    # -- check everything first --------------------------------------------------------------
    single = {name: _table(src, data.get(name, {}), name, f"[{name}]", "", None, name)
              for name in ("camera", "render", "animation")}
    camera = _check(src, single["camera"], TABLES["camera"], "camera", "camera", None)
    render_opts = _check(src, single["render"], TABLES["render"], "render", "render", None)
    animation = _check(src, single["animation"], TABLES["animation"], "animation", "animation", None)
    lights = [_check(src, l, TABLES["lights"], f"lights[{i}]", "lights", i)
              for i, l in enumerate(_tables(src, data, "lights"))]
    texel_specs = _table(src, data.get("texels", {}), "texels", "tables [texels.NAME]", "", None, "texels")
    texel_specs = {n: _check(src, _table(src, t, f"texels.{n}", f"[texels.{n}]", "texels", None, n),
                             TABLES["texels"], f"texels.{n}", "texels", n) for n, t in texel_specs.items()}
    for n, t in texel_specs.items():
        given = [k for k in ("file", "library", "tuft", "pelt") if k in t]
        if len(given) != 1:
            raise src.error(f"texels.{n}", "give exactly one of file, library, tuft or pelt", "texels", n, None)
        if "tuft" in t:
            t["tuft"] = _check(src, t["tuft"], TUFT, f"texels.{n}.tuft", "texels", n)
        elif "pelt" in t:
            t["pelt"] = _check(src, t["pelt"], PELT, f"texels.{n}.pelt", "texels", n)
            if t["pelt"].get("clumps", 0) > t["pelt"].get("count", 2000):
                raise src.error(f"texels.{n}.pelt.clumps", f"must be at most count ({t['pelt'].get('count', 2000)}), "
                                f"got {t['pelt']['clumps']}", "texels", n, "clumps")
        else:
            k = given[0]
            t[k] = file_at(t[k], f"texels.{n}.{k}", "texels", n, k)
    shells = [_check(src, s, TABLES["shells"], f"shells[{i}]", "shells", i)
              for i, s in enumerate(_tables(src, data, "shells"))]
    for i, s in enumerate(shells):
        for key in ("surface", "height", "texels"):
            if key not in s:
                raise src.error(f"shells[{i}]", f"needs {key}", "shells", i, None)
        surf = dict(s["surface"])
        stype = surf.pop("type", None)
        if not isinstance(stype, str) or stype not in SURFACES:
            raise src.error(f"shells[{i}].surface.type", f"must be one of {sorted(SURFACES)}, got {stype!r}", "shells",
                            i, "surface")
        s["surface"] = (stype, _check(src, surf, SURFACES[stype], f"shells[{i}].surface", "shells", i))
        if stype == "mesh" and ("file" in s["surface"][1]) == ("example" in s["surface"][1]):
            raise src.error(f"shells[{i}].surface", "a mesh surface takes exactly one of file or example", "shells",
                            i, "surface")
        if "file" in s["surface"][1]:
            s["surface"][1]["file"] = file_at(s["surface"][1]["file"], f"shells[{i}].surface.file", "shells", i,
                                              "surface")
        for key in ("height", "density_scale"):
            if isinstance(s.get(key), str):
                s[key] = file_at(s[key], f"shells[{i}].{key}", "shells", i, key)
        if "wind" in s:
            s["wind"] = _check(src, s["wind"], WIND, f"shells[{i}].wind", "shells", i)
        if stype in ("mesh", "icosphere") and ("offsets" in s or "variants" in s):
            key = "offsets" if "offsets" in s else "variants"
            raise src.error(f"shells[{i}].{key}", "applies to shells over grids, not to prisms over a mesh (a prism "
                            "is a piece of one UV-periodic texel: turning or shifting it per triangle cuts strands at "
                            "every triangle edge); leave it out", "shells", i, key)
        if "tiling" in s and stype not in ("mesh", "icosphere"):
            try:
                s["tiling"] = _grid_tiling(s["tiling"])
            except ValueError as exc:
                raise src.error(f"shells[{i}].tiling", str(exc), "shells", i, "tiling") from None
        _check_size(src, s, i)
        for name in s["texels"]:
            if name not in texel_specs:
                raise src.error(f"shells[{i}].texels", f"names texel {name!r}, which no [texels.{name}] defines "
                                f"(defined: {sorted(texel_specs)})", "shells", i, "texels")
    meshes = [_check(src, m, TABLES["meshes"], f"meshes[{i}]", "meshes", i)
              for i, m in enumerate(_tables(src, data, "meshes"))]
    for i, m in enumerate(meshes):
        if ("type" in m) == ("file" in m):
            raise src.error(f"meshes[{i}]", "give exactly one of type = \"plane\" or file", "meshes", i, None)
        if "file" in m:
            m["file"] = file_at(m["file"], f"meshes[{i}].file", "meshes", i, "file")

    options = {"size": render_opts["size"]} if "size" in render_opts else {}
    options.update(animation)
    # How to render: what the file says, antialiased by default where it does not say.
    options["render"] = with_default({k: v for k, v in render_opts.items()
                                      if k not in ("size", "ambient", "background")})
    return CheckedScene(src=src, camera=camera, render_opts=render_opts, lights=lights, texel_specs=texel_specs,
                    shells=shells, meshes=meshes, options=options)


def build(checked: CheckedScene):
    """The ``(scene, options)`` of a scene file :func:`check` has read.

    Errors name the file, key and line (see :func:`check` for an example).

    Parameters
    ----------
    checked : CheckedScene
        What :func:`check` returned.

    Returns
    -------
    scene : Scene
        The scene: texels built or read, shells laid, meshes loaded.
    options : dict
        ``checked.options``.
    """
    src, camera, render_opts, lights, texel_specs, shells, meshes, options = checked

    def make(where, tname, index, key, thing):
        """thing(), its errors named by the file, the key and its line, and so are its warnings
        (a FoldWarning points at the shell's line of the scene file, not at vtex's code)."""
        caught = []
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                return thing()
        except (ValueError, TypeError, OverflowError) as exc:  # OverflowError: a value too large to compute with
            raise src.error(where, str(exc), tname, index, key) from None
        finally:  # re-issued under the caller's filters (even when the build fails); vtex's own located
            for w in caught:  # in the scene file, others (numpy's, ...) where they were raised
                if w.category.__module__.split(".")[0] == "vtex":
                    warnings.warn_explicit(f"{src.path.name}, {where}: {w.message}", w.category, str(src.path),
                                           src.line(tname, index, key) or 1)
                else:
                    warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)

    cam = make("camera", "camera", None, None, lambda: Camera(**{k: tuple(v) if k != "fov" else v
                                                                        for k, v in camera.items()}))
    light_objs = []
    for i, l in enumerate(lights):
        kind = l.pop("type", "directional")
        cls = DirectionalLight if kind == "directional" else PointLight
        if kind == "directional" and "position" in l or kind == "point" and "direction" in l:
            raise src.error(f"lights[{i}]", "a directional light has a direction, a point light a position",
                            "lights", i, None)
        light_objs.append(make(f"lights[{i}]", "lights", i, None, lambda: cls(**{k: tuple(v) if isinstance(
            v, np.ndarray) else v for k, v in l.items()})))
    texels = {}
    for n, t in texel_specs.items():
        if "file" in t:
            texels[n] = [make(f"texels.{n}.file", "texels", n, "file", lambda: Texel.load(t["file"]))]
        elif "library" in t:
            texels[n] = make(f"texels.{n}.library", "texels", n, "library",
                              lambda: TexelLibrary.load(t["library"]).texels())
        elif "tuft" in t:
            o = dict(t["tuft"])
            opts = {k: o.pop(k) for k in ("radius", "resolution", "albedo_root", "albedo_tip") if k in o}
            curves = make(f"texels.{n}.tuft", "texels", n, "tuft",
                           lambda: clump(**o) if "tufts" in o else tuft(**o))
            texels[n] = [make(f"texels.{n}.tuft", "texels", n, "tuft", lambda: strands(curves, **opts))]
        else:
            o = dict(t["pelt"])
            opts = {k: o.pop(k) for k in ("radius", "resolution", "albedo_root", "albedo_tip") if k in o}
            copies, first = o.pop("copies", 1), o.pop("seed", 0)
            texels[n] = [make(f"texels.{n}.pelt", "texels", n, "pelt",
                               lambda: strands(pelt(**o, seed=first + c), **opts)) for c in range(copies)]
    shell_objs, mesh_objs = [], []
    for i, s in enumerate(shells):
        stype, sopts = s.pop("surface")
        surface = make(f"shells[{i}].surface", "shells", i, "surface", lambda: _surface(stype, sopts))
        names = s.pop("texels")
        base_color = s.pop("base_color", None)
        if "wind" in s:
            w = s.pop("wind")
            s["motion"] = make(f"shells[{i}].wind", "shells", i, "wind", lambda: Wind(
                **{k: tuple(v) if isinstance(v, np.ndarray) else v for k, v in w.items()}))
        chosen = [t for name in names for t in texels[name]]
        for key in ("height", "density_scale"):
            if isinstance(s.get(key), Path):
                s[key] = make(f"shells[{i}].{key}", "shells", i, key,
                               lambda: load_npy(s[key], f"{key} file"))  # data only: never unpickle
        shell = make(f"shells[{i}]", "shells", i, None,
                      lambda: Shell.from_surface(surface, s.pop("height"), chosen, **s))
        shell_objs.append(shell)
        if base_color is not None:
            mesh_objs.append(make(f"shells[{i}].base_color", "shells", i, "base_color",
                                   lambda: shell.base_mesh(color=base_color)))
    for i, m in enumerate(meshes):
        mesh_objs.append(make(f"meshes[{i}]", "meshes", i, None, lambda: _mesh(m)))
    scene = make("scene", "", None, None, lambda: Scene(
        camera=cam, shells=shell_objs, meshes=mesh_objs, lights=light_objs,
        **{k: tuple(render_opts[k]) for k in ("ambient", "background") if k in render_opts}))
    return scene, options


def _check_size(src: _Source, s: dict, i: int) -> None:
    """Refuse a grid shell whose cells (times its tiling) will not fit in memory, before
    anything is built (the estimate of Shell.from_surface, from the file's numbers)."""
    stype, o = s["surface"]
    kind = s.get("kind", "trilinear")
    if "cells" not in o or stype in ("mesh", "icosphere") or kind == "prism":
        return
    (nu, nv), (a, b) = o["cells"], s.get("tiling", (1, 1))  # the tiling is checked whole numbers by now
    try:
        check_grid_memory(nu, nv, "the surface's cells")
        check_shell_memory(kind, nu * a * nv * b, "lower tiling (cells per quad) or the surface's cells")
    except ValueError as exc:
        raise src.error(f"shells[{i}]", str(exc), "shells", i, "tiling" if "tiling" in s else "surface") from None


def _grid_tiling(t):
    if any(x != int(x) or not 1 <= x <= 1024 for x in t):
        raise ValueError(f"must be whole cells per quad in [1, 1024] on a grid surface, got {[f'{x:g}' for x in t]}")
    return tuple(int(x) for x in t)


def _surface(kind: str, o: dict):
    o = dict(o)
    if kind == "mesh":
        if "example" in o:
            try:
                import pyvista as pv
            except ImportError:
                raise ValueError("example meshes come with pyvista: pip install 'vtex[viz]'") from None

            V, F, uv = surfaces.mesh_arrays(pv.read(Path(pv.__file__).parent / "examples" / o["example"]))
        else:  # as stored: TriMesh refuses what a shell cannot use (no faces, degenerate ones)
            import trimesh

            try:
                loaded = trimesh.load(str(o["file"]), force="mesh", process=False)
            except Exception as exc:  # trimesh raises many kinds on bad files
                raise ValueError(f"cannot read mesh file {o['file']}: {exc}") from None
            V, F, uv = surfaces.mesh_arrays(loaded)
        if "rotate" in o:  # degrees about x, then y, then z
            from scipy.spatial.transform import Rotation

            V = Rotation.from_euler("xyz", o["rotate"], degrees=True).apply(V)
        V = _scaled(V, o)
        return surfaces.TriMesh((V, F), uv=uv if o.get("uv", True) and uv is not None else False)
    if kind == "icosphere":
        import trimesh

        m = trimesh.creation.icosphere(o.get("subdivisions", 3), 1.0)  # scaled here: trimesh's norms overflow
        return surfaces.TriMesh((m.vertices * o.get("radius", 1.0) + o.get("center", np.zeros(3)), m.faces))
    if kind == "heightfield":
        size, center = o.pop("size", 1.0), o.pop("center", (0.0, 0.0, 0.0))
        if "file" in o:
            heights = load_npy(o.pop("file"), "heightfield file")  # data only: never unpickle
        else:
            nu, nv = o.pop("cells", (64, 64))
            amp, freq = o.pop("amplitude", 0.1), o.pop("frequency", np.array([1.0, 1.0]))
            s, t = np.meshgrid(np.linspace(-0.5, 0.5, nu + 1), np.linspace(-0.5, 0.5, nv + 1), indexing="ij")
            heights = amp * np.sin(2 * np.pi * freq[0] * s) * np.cos(2 * np.pi * freq[1] * t)
        if o:
            raise ValueError(f"heightfield does not take {sorted(o)} here")
        return surfaces.heightfield(heights, size=size, center=center)
    make = {"plane": surfaces.plane, "sphere": surfaces.sphere, "cylinder": surfaces.cylinder,
            "torus": surfaces.torus}[kind]
    return make(**o)


def _scaled(V: np.ndarray, o: dict) -> np.ndarray:
    """Vertices times the table's ``scale`` plus its ``offset``, refused by key if too large."""

    with np.errstate(over="ignore", invalid="ignore"):  # overflow is what the check below reports
        V = V * o.get("scale", 1.0) + o.get("offset", np.zeros(3))
    big = float(np.max(np.abs(V), initial=0.0))
    if not big <= MAX_COORDINATE:
        given = " and ".join(f"{k} = {o[k] if k == 'scale' else list(o[k])}" for k in ("scale", "offset") if k in o)
        raise ValueError(f"{given or 'the file'} put(s) vertices at {big:.3g}: coordinates beyond {MAX_COORDINATE:g} "
                         "overflow; lower scale")
    return V


def _mesh(m: dict):
    kw = {k: m[k] for k in ("specular",) if k in m}
    if m.get("type") == "plane":
        return Mesh.plane(center=m.get("center", (0.0, 0.0, 0.0)), size=m.get("size", 10.0),
                               tiles=m.get("tiles", 1), **({"colors": [m["color"]]} if "color" in m else {}), **kw)
    mesh = load_mesh(m["file"])
    mesh.vertices = _scaled(np.asarray(mesh.vertices), m)
    return Mesh.from_mesh(mesh, m.get("color"), **kw)  # the file's own colours where no color is given

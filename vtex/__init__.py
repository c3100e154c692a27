"""vtex: volumetric textures rendered in deformed space by curving rays.

The data flow: implicit shapes or dense grids become :class:`Texel` octrees; cells of
:mod:`vtex.deform` deformations holding texels make a :class:`Shell`; a :class:`Scene` with a
:class:`Camera`, lights and opaque :class:`Mesh` es is rendered by :func:`render` into an
:class:`Image` (EXR with AOVs, or PNG).
"""

try:
    from . import _core
except ImportError as exc:  # the source folder shadows the installed package
    import os as _os
    raise ImportError(
        f"vtex's compiled core is missing from {_os.path.dirname(__file__)}: this is the source folder, not the "
        "installed package. Install with `pip install .` and run from another folder (use `pytest`, not "
        "`python -m pytest`, in the project root).") from exc

from . import antialias, author, deform, implicit, mapping, surfaces
from .image import Image
from .library import TexelLibrary
from .render import StuckRayWarning, render
from .scene import Camera, DirectionalLight, Mesh, PointLight, Scene, Shell
from .texel import Texel

__version__ = "0.1.0"
__all__ = ["antialias", "author", "deform", "implicit", "mapping", "surfaces", "Texel", "TexelLibrary", "Shell", "Camera", "DirectionalLight", "PointLight", "Mesh",
           "Scene", "render", "StuckRayWarning", "Image"]

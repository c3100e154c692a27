"""vtex: volumetric textures rendered in deformed space by curving rays.

The data flow: implicit shapes or dense grids become :class:`Texel` octrees; cells of
:mod:`vtex.deform` deformations holding texels make a :class:`Shell`; a :class:`Scene` with a
:class:`Camera`, lights and opaque :class:`Mesh` es is rendered by :func:`render` into an
:class:`Image` (EXR with AOVs, or PNG).
"""

from . import _core  # noqa: F401 (imported first: a broken build says so at once)

# isort: split
from . import antialias, author, deform, examples, explicit, implicit, mapping, surfaces, volumes
from .image import Image
from .library import TexelLibrary
from .render import StuckRayWarning, render
from .scene import Camera, DirectionalLight, Mesh, PointLight, Scene, Shell
from .settings import RenderSettings
from .texel import Texel

__version__ = "0.1.0"
__all__ = ["antialias", "author", "deform", "examples", "explicit", "implicit", "mapping", "surfaces", "volumes",
           "Texel", "TexelLibrary", "Shell", "Camera", "DirectionalLight", "PointLight", "Mesh", "Scene", "render",
           "RenderSettings", "StuckRayWarning", "Image"]

"""Visual debugging with pyvista: deformed cells, curved rays, octree leaves, texels and AOVs.

When a shell renders wrong, these views show why. The *builders* return pyvista datasets and
plot nothing, so that what they hold can be checked by numbers:

- :func:`cells`: the deformed cells of a shell as an ``UnstructuredGrid`` (hexahedra, and
  wedges for prisms; curved kinds cut into ``resolution^3`` pieces so that their curvature
  shows), with ``min/max det J`` and a fold flag per cell; :func:`iso_lines` draws the
  ``u, v, w`` iso-lines on their faces;
- :func:`ray`: one traced ray (:func:`pixel_ray` gives a pixel's): the scene points ``T(U)`` of
  its slice crossings as a polyline, the crossings with their Newton evaluations, the straight
  ray beside it, and the cells and octree leaves it crossed;
- :func:`leaves`: the octree nodes of one texel instance at a level, carried into scene space
  as deformed boxes with their density;
- :func:`texel`: a texel as a volume and as an iso-surface;
- :func:`aov`: the renderer's per-pixel outputs (evaluations, crossings, cell id) as an image.

:func:`plotter` composes any of them in a ``pyvista.Plotter`` with a legend and scalar bars;
:func:`plot` does that and shows it or writes a screenshot; :func:`show` opens a window when
there is a display, or writes a screenshot off screen; a :class:`Style` sets their
background, text and scalar bars. pyvista is an optional dependency (``pip install
'vtex[viz]'``); ``import vtex`` does not need it, and importing this package does not import
it either (the builders do, on first use).

The package's modules, by concept: :mod:`~vtex.viz.cellgrid` (deformed cells, det J, lattices,
deformed texel boxes), :mod:`~vtex.viz.rays` (pixel rays and traced rays),
:mod:`~vtex.viz.texels` (octree leaves of a texel instance, texel views),
:mod:`~vtex.viz.images` (AOV images), :mod:`~vtex.viz.plotting` (composition and display) and
:mod:`~vtex.viz.style`; everything public is re-exported here.

Examples
--------
>>> import vtex
>>> from vtex import viz
>>> tex = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.4), 8)
>>> shell = vtex.Shell.from_surface(vtex.surfaces.plane(cells=2), 0.3, tex)
>>> grid = viz.cells(shell)
>>> grid.n_cells, bool(grid["folded"].any())
(4, False)
"""

from .cellgrid import PIECES_BUDGET, cells, iso_lines
from .images import AOVS, aov
from .plotting import has_display, plot, plotter, png_path, show
from .rays import MAX_RECORD, RayView, check_pixel, pixel_ray, ray
from .style import Style
from .texels import TexelView, leaves, texel

__all__ = ["cells", "iso_lines", "ray", "pixel_ray", "leaves", "texel", "aov", "plotter", "plot", "show", "RayView",
           "TexelView", "has_display", "Style", "check_pixel", "png_path", "AOVS", "MAX_RECORD",
           "PIECES_BUDGET"]

"""What a picture is made of: a camera, lights, opaque meshes and shells of deformed texels.

:class:`Scene` puts them together. The parts live in modules of their own, below the scene
(:mod:`vtex.shell` for :class:`Shell`, a private one for the camera, lights and meshes), and
are re-exported here: ``vtex.scene.Camera`` and the like are their names.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._checks import as_array, as_int, as_vector
from ._parts import MAX_LIGHT, Camera, DirectionalLight, Mesh, PointLight, colour
from .explicit import BAKE_POINT_BYTES  # noqa: F401 (its old home: Shell.bake was written here)
from .shell import Shell

__all__ = ["Camera", "DirectionalLight", "PointLight", "Mesh", "Shell", "Scene", "MAX_LIGHT"]


def _similarity(matrix) -> tuple[np.ndarray, float]:
    """Check that `matrix` is a rotation times a uniform scale; return it and the scale."""
    M = as_array(matrix, "matrix", (3, 3))
    s = abs(np.linalg.det(M)) ** (1 / 3)
    if not s > 0 or not np.allclose(M.T @ M, s * s * np.eye(3), atol=1e-9 * s * s) or np.linalg.det(M) < 0:
        raise ValueError("matrix must be a rotation times a positive uniform scale (a similarity); "
                         "a camera cannot follow shear or mirroring")
    return M, s


@dataclass
class Scene:
    """Everything rendered together.

    Parameters
    ----------
    camera : Camera, default Camera()
        The view.
    shells : list of Shell, optional
        The volumetric layers; their cells are numbered in this order (:meth:`cell`).
    meshes : list of Mesh, optional
        Opaque triangle meshes.
    lights : list of DirectionalLight or PointLight, optional
        The lights (at most 64 in a render).
    ambient : (3,) colour, default (0.15, 0.15, 0.17)
        Light added everywhere, linear RGB in ``[0, MAX_LIGHT]``.
    background : (3,) colour, default (0.05, 0.06, 0.08)
        The colour of pixels where nothing is hit (their alpha is 0), linear RGB.

    Examples
    --------
    >>> import vtex
    >>> scene = vtex.Scene(camera=vtex.Camera(), lights=[vtex.DirectionalLight()],
    ...                    meshes=[vtex.Mesh.plane()])
    >>> len(scene.meshes)
    1
    """

    camera: Camera = field(default_factory=Camera)
    shells: list = field(default_factory=list)
    meshes: list = field(default_factory=list)
    lights: list = field(default_factory=list)
    ambient: tuple = (0.15, 0.15, 0.17)
    background: tuple = (0.05, 0.06, 0.08)

    def __post_init__(self):
        if not isinstance(self.camera, Camera):
            raise TypeError(f"camera must be a vtex.Camera, got {type(self.camera).__name__}")
        self.shells, self.meshes, self.lights = list(self.shells), list(self.meshes), list(self.lights)
        for name, items, kinds in (("shells", self.shells, (Shell,)), ("meshes", self.meshes, (Mesh,)),
                                   ("lights", self.lights, (DirectionalLight, PointLight))):
            for i, x in enumerate(items):
                if not isinstance(x, kinds):
                    raise TypeError(f"{name}[{i}] must be a {' or '.join(k.__name__ for k in kinds)}, "
                                    f"got {type(x).__name__}")
        self.ambient = tuple(colour(self.ambient, "ambient").tolist())
        self.background = tuple(colour(self.background, "background").tolist())

    def cell(self, i: int) -> tuple[Shell, int]:
        """``(shell, local index)`` of the scene's cell `i`.

        Cells are numbered over all shells in order (``i`` runs over the first shell's cells, then the
        next shell's), as the renderer numbers them in the ``cell_id`` AOV and in
        :func:`vtex.viz.ray`'s records.

        Parameters
        ----------
        i : int
            The scene-wide cell index, 0 to the number of cells minus 1.

        Returns
        -------
        shell : Shell
            The shell holding the cell.
        local : int
            The cell's index in ``shell.deformations``.

        Examples
        --------
        >>> import vtex
        >>> tex = vtex.Texel.from_grid([[[1.0]]])
        >>> a = vtex.Shell([vtex.deform.Affine()] * 2, tex)
        >>> b = vtex.Shell([vtex.deform.Affine.box([2, 0, 0], [3, 1, 1])], tex)
        >>> shell, local = vtex.Scene(shells=[a, b]).cell(2)
        >>> shell is b, local
        (True, 0)
        """
        cells = sum(len(s.deformations) for s in self.shells)
        i = as_int(i, "cell")
        if not 0 <= i < cells:
            raise ValueError(f"cell must be a cell of the scene, 0..{cells - 1} (cells of every shell, in order), "
                             f"got {i}")
        for shell in self.shells:
            if i < len(shell.deformations):
                return shell, i
            i -= len(shell.deformations)

    def at(self, time: float) -> "Scene":
        """The scene with every shell posed at `time` (:meth:`Shell.at`).

        Parameters
        ----------
        time : float
            The time, in the units of the shells' wind (seconds by convention).

        Returns
        -------
        Scene
            A new scene; camera, meshes and lights are shared.
        """
        return Scene(self.camera, [s.at(time) for s in self.shells], self.meshes, self.lights, self.ambient,
                     self.background)

    def transformed(self, matrix=None, offset=None) -> "Scene":
        """The whole scene moved by a similarity ``X -> matrix X + offset``.

        A rigid motion and uniform scale: the picture it renders is the same.

        Parameters
        ----------
        matrix : array_like, shape (3, 3), optional
            A rotation times a positive uniform scale; the identity by default.
        offset : array_like, shape (3,), optional
            Translation applied after `matrix`; zero by default.

        Returns
        -------
        Scene
            The moved camera, shells, meshes and lights.
        """
        M, _ = _similarity(np.eye(3) if matrix is None else matrix)
        t = np.zeros(3) if offset is None else as_vector(offset, "offset")
        return Scene(self.camera.transformed(M, t), [s.transformed(M, t) for s in self.shells],
                     [m.transformed(M, t) for m in self.meshes], [l.transformed(M, t) for l in self.lights],
                     self.ambient, self.background)

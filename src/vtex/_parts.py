"""The parts of a picture that hold no shell: the camera, lights and opaque meshes.

They live below :mod:`vtex.shell` (a shell's base mesh is a :class:`Mesh`), and
:mod:`vtex.scene`, where :class:`~vtex.Scene` puts them together with shells, re-exports
them: ``vtex.scene.Camera`` is their documented name.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._checks import (
    MIN_EXTENT,
    as_colour,
    as_direction,
    as_int,
    as_number,
    as_points,
    as_real,
    as_size,
    as_vector,
    check_coordinates,
)

__all__ = ["MAX_LIGHT", "colour", "strength", "Camera", "DirectionalLight", "PointLight", "Mesh"]


# The largest colour component, light intensity, ambient, background or specular strength:
# shading multiplies them (and sums up to 64 lights), and the products must stay finite in the
# image's float32 (1e6 leaves room: 1e6^3 * 64 < 1e20).
MAX_LIGHT = 1e6


def colour(value, name, shape=(3,)) -> np.ndarray:
    """A colour (or `shape` of them) with components in [0, MAX_LIGHT]."""
    return as_colour(value, name, shape, high=MAX_LIGHT, why=" (shading multiplies colours and intensities)")


def strength(value, name) -> float:
    """A light intensity or specular strength: a number in [0, MAX_LIGHT]."""
    return as_number(value, name, low=0, high=MAX_LIGHT)




@dataclass(frozen=True)
class Camera:
    """A pinhole camera.

    Parameters
    ----------
    eye, target : (3,) points
        Where the camera is and what it looks at: coordinates up to ``1e75`` in absolute
        value, at least ``1e-75`` apart (the range in which the renderer's products stay finite).
    up : (3,) vector
        The up direction of the picture (need not be orthogonal to the view).
    fov : float
        Vertical field of view in degrees, in (0, 180).

    Examples
    --------
    >>> import vtex
    >>> cam = vtex.Camera(eye=(0, -3, 1), target=(0, 0, 0.5))
    >>> [v.round(3).tolist() for v in cam.frame()[:1]]
    [[0.0, 0.986, -0.164]]
    """

    eye: tuple = (0.0, -3.0, 1.0)
    target: tuple = (0.0, 0.0, 0.0)
    up: tuple = (0.0, 0.0, 1.0)
    fov: float = 40.0

    def __post_init__(self):
        eye, target = as_vector(self.eye, "eye"), as_vector(self.target, "target")
        up = as_direction(self.up, "up")
        check_coordinates(np.concatenate([eye, target]), "eye and target")
        if np.array_equal(eye, target):
            raise ValueError(f"eye and target must differ, both are {eye.tolist()}")
        apart = float(np.max(np.abs(target - eye)))
        if apart < MIN_EXTENT:
            raise ValueError(f"eye and target are only {apart:.3g} apart: below {MIN_EXTENT:g}, directions and "
                             "intersections underflow; scale the scene up")
        fwd = as_direction(target - eye, "target - eye")
        if np.linalg.norm(np.cross(fwd, up)) < 1e-6:
            raise ValueError(f"up {up.tolist()} is parallel to the view direction {fwd.round(6).tolist()}; "
                             "pick another up vector")
        fov = as_number(self.fov, "fov", low=0, low_open=True)
        if fov >= 180:
            raise ValueError(f"fov must be below 180 degrees, got {fov}")
        up_given = as_vector(self.up, "up")  # kept as given; frame() normalises it
        for name, v in (("eye", eye), ("target", target), ("up", up_given), ("fov", fov)):
            object.__setattr__(self, name, tuple(v.tolist()) if name != "fov" else v)

    def frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """``(forward, right, up, tan(fov / 2))``, an orthonormal right-handed frame."""
        fwd = as_direction(np.array(self.target) - np.array(self.eye), "target - eye")
        right = as_direction(np.cross(fwd, as_direction(self.up, "up")), "right")
        return fwd, right, np.cross(right, fwd), float(np.tan(np.radians(self.fov) / 2))

    def transformed(self, M: np.ndarray, t: np.ndarray) -> "Camera":
        return Camera(M @ np.array(self.eye) + t, M @ np.array(self.target) + t, M @ np.array(self.up), self.fov)

    def ray(self, pixel, size) -> tuple[np.ndarray, np.ndarray]:
        """``(origin, unit directions)`` of the rays through pixels of a ``size = (width, height)``
        render: the pinhole model, as the core traces a pixel with one sample.

        Pixel ``(x, y)`` (row 0 at the top) covers ``[x, x + 1) x [y, y + 1)`` of the film and its
        ray passes through the centre ``(x + 0.5, y + 0.5)``: the ray's direction is
        ``forward + sx right + sy up`` normalised, with
        ``sx = (2 (x + 0.5) / width - 1) tan(fov / 2) width / height`` and
        ``sy = (1 - 2 (y + 0.5) / height) tan(fov / 2)`` (`fov` vertical, square pixels).

        Parameters
        ----------
        pixel : (2,) or (..., 2) array
            ``(x, y)`` per pixel; fractions are allowed (``(x + 0.5, y + 0.5)`` still).
        size : (width, height)

        Returns
        -------
        origin : (3,) array
            The eye.
        direction : (..., 3) array
            One unit direction per pixel.

        Examples
        --------
        >>> import vtex
        >>> O, D = vtex.Camera(eye=(0, -3, 0), target=(0, 0, 0)).ray([[1, 1], [0, 1]], (3, 3))
        >>> O.tolist(), D.round(3).tolist()  # the centre pixel looks at the target
        ([0.0, -3.0, 0.0], [[0.0, 1.0, 0.0], [-0.236, 0.972, 0.0]])
        """
        width, height = as_size(size)
        p = as_real(pixel, "pixel")
        if p.shape[-1:] != (2,) or not np.all(np.isfinite(p)):
            raise ValueError(f"pixel must be finite (x, y) pairs, shape (..., 2), got shape {p.shape}")
        fwd, right, up, tan_half = self.frame()
        aspect = width / height  # grouped as the core groups it, for the same rays to the last bit
        sx = (2 * (p[..., 0] + 0.5) / width - 1) * tan_half * aspect
        sy = (1 - 2 * (p[..., 1] + 0.5) / height) * tan_half
        D = fwd + sx[..., None] * right + sy[..., None] * up
        return np.array(self.eye, np.float64), D / np.linalg.norm(D, axis=-1, keepdims=True)

    def world_to_camera(self) -> np.ndarray:
        """(4, 4) float64: scene (world) space to the camera's, as OpenEXR's standard
        ``worldToCamera`` attribute holds it (:meth:`vtex.Image.save` writes it).

        OpenEXR's camera space is RenderMan's: the eye at the origin, +x to the right of the
        picture, +y up and +z the viewing direction (left-handed; points in front of the camera
        have z > 0). The matrix is Imath's, for row vectors: ``[x, y, z, 1] @ M`` (the
        translation is its last row).

        Examples
        --------
        >>> import numpy as np, vtex
        >>> cam = vtex.Camera(eye=(0, -3, 0), target=(0, 0, 0))
        >>> (np.array([1.0, 0.0, 0.5, 1.0]) @ cam.world_to_camera()).round(6).tolist()
        [1.0, 0.5, 3.0, 1.0]
        """
        fwd, right, up, _ = self.frame()
        R = np.column_stack([right, up, fwd])  # row vectors: p @ R = (p.right, p.up, p.fwd)
        M = np.eye(4)
        M[:3, :3] = R
        M[3, :3] = -np.array(self.eye) @ R
        return M

    def world_to_ndc(self, size) -> np.ndarray:
        """(4, 4) float64: scene space to the Normalized Device Coordinates of a
        ``size = (width, height)`` render, as OpenEXR's standard ``worldToNDC`` attribute holds it.

        NDC (RenderMan's, as OpenEXR defines it) is the picture's plane: ``(0, 0)`` its upper
        left corner and ``(1, 1)`` its lower right, x to the right and y down. A point ``p``
        maps to ``h = [x, y, z, 1] @ M`` and its NDC are ``h[:2] / h[3]``; pixel ``(i, j)``
        (row 0 at the top) spans ``[i, i + 1) / width`` by ``[j, j + 1) / height``, so the
        point is seen at pixel ``floor(ndc * (width, height))``, as :meth:`ray` traces it.
        ``h[2] / h[3]`` is 1 over the point's distance along the view axis (OpenEXR discards it;
        it keeps the matrix invertible).

        Examples
        --------
        >>> import numpy as np, vtex
        >>> cam = vtex.Camera(eye=(0, -3, 0), target=(0, 0, 0))
        >>> h = np.array([0.0, 0.0, 0.0, 1.0]) @ cam.world_to_ndc((64, 48))
        >>> (h[:2] / h[3]).tolist()  # the target is seen at the picture's centre
        [0.5, 0.5]
        """
        width, height = as_size(size)
        tan_half = self.frame()[3]
        # Camera space (row vectors) to homogeneous NDC: x' = (x / (t a) + z) / 2, y' = (z - y / t) / 2, w = z.
        P = np.zeros((4, 4))
        P[0, 0] = 1 / (2 * tan_half * width / height)
        P[1, 1] = -1 / (2 * tan_half)
        P[2, 0] = P[2, 1] = 0.5
        P[2, 3] = 1.0
        P[3, 2] = 1.0
        return self.world_to_camera() @ P


@dataclass(frozen=True)
class DirectionalLight:
    """A light at infinity shining along ``direction`` (from the light into the scene).
    ``color`` components and ``intensity`` are in ``[0, MAX_LIGHT]`` (1e6)."""

    direction: tuple = (-0.3, 0.5, -1.0)
    color: tuple = (1.0, 1.0, 1.0)
    intensity: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "direction", tuple(as_direction(self.direction, "direction").tolist()))
        object.__setattr__(self, "color", tuple(colour(self.color, "color").tolist()))
        object.__setattr__(self, "intensity", strength(self.intensity, "intensity"))

    def packed(self) -> np.ndarray:
        return np.array([0, *(-np.array(self.direction)), *(self.intensity * np.array(self.color))])

    def transformed(self, M, t) -> "DirectionalLight":
        return DirectionalLight(M @ np.array(self.direction), self.color, self.intensity)


@dataclass(frozen=True)
class PointLight:
    """A point light. Its light does not fall off with distance (classic Phong lighting), so
    that a uniformly scaled scene renders the same picture. ``color`` components and
    ``intensity`` are in ``[0, MAX_LIGHT]`` (1e6)."""

    position: tuple = (0.0, 0.0, 3.0)
    color: tuple = (1.0, 1.0, 1.0)
    intensity: float = 1.0

    def __post_init__(self):
        position = as_vector(self.position, "position")
        check_coordinates(position, "position")
        object.__setattr__(self, "position", tuple(position.tolist()))
        object.__setattr__(self, "color", tuple(colour(self.color, "color").tolist()))
        object.__setattr__(self, "intensity", strength(self.intensity, "intensity"))

    def packed(self) -> np.ndarray:
        return np.array([1, *self.position, *(self.intensity * np.array(self.color))])

    def transformed(self, M, t) -> "PointLight":
        return PointLight(M @ np.array(self.position) + t, self.color, self.intensity)


class Mesh:
    """An opaque triangle mesh shaded with Phong, receiving shadows.

    Parameters
    ----------
    vertices : (V, 3) array
    faces : (F, 3) int array
    color : (3,) or (F, 3)
        One albedo, or one per face.
    specular, shininess : float
        Phong highlight strength (at most ``MAX_LIGHT``, 1e6) and exponent.
    """

    def __init__(self, vertices, faces, color=(0.7, 0.7, 0.7), specular: float = 0.0, shininess: float = 16.0):
        self.vertices = as_points(vertices, "vertices")
        check_coordinates(self.vertices, "vertices")
        f = np.asarray(faces)
        if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
            raise ValueError(f"faces must be an integer array of shape (F, 3), got {f.dtype} {f.shape}")
        if len(f) == 0:
            raise ValueError("faces is empty: a mesh needs at least one triangle")
        if f.min() < 0 or f.max() >= len(self.vertices):
            raise ValueError(f"faces index vertices 0..{len(self.vertices) - 1}, got indices in [{f.min()}, {f.max()}]")
        self.faces = np.ascontiguousarray(f, dtype=np.int64)
        c = as_real(color, "color")
        self.color = colour(c, "color", (3,) if c.shape == (3,) else (len(f), 3))  # one, or one a face
        self.specular = strength(specular, "specular")
        self.shininess = as_number(shininess, "shininess", low=0)

    @classmethod
    def from_mesh(cls, mesh, color=None, specular: float = 0.0, shininess: float = 16.0) -> "Mesh":
        """A mesh of another tool, or a mesh file, as an opaque :class:`Mesh`.

        Parameters
        ----------
        mesh : trimesh.Trimesh, pyvista mesh, or path
            A `trimesh.Trimesh`; a pyvista mesh (`pyvista.PolyData` or any dataset: its surface),
            its polygons triangulated; or a file trimesh reads (``.ply``, ``.obj``, ``.glb``,
            ``.stl``, ``.off``, ...; checked and its duplicate vertices merged as
            :meth:`vtex.Texel.from_mesh` reads it).
        color : (3,) or (F, 3), optional
            The albedo (linear). By default the mesh's own colours: its face colours, or its
            vertex colours averaged per face (in linear light; a trimesh texture is sampled at
            the vertices by trimesh), 8-bit colours read as sRGB and alpha dropped; pyvista
            colours are uint8 arrays of 3 or 4 components (the active scalars, else the first
            cell array, else the first point array). A mesh without colours is grey (0.7).
            A `color` given wins over the mesh's own.
        specular, shininess : float
            As for :class:`Mesh`.

        Examples
        --------
        >>> import numpy as np, trimesh, vtex
        >>> box = trimesh.creation.box()
        >>> box.visual.face_colors = [255, 128, 0, 255]
        >>> m = vtex.Mesh.from_mesh(box)
        >>> m.faces.shape, m.color[0].round(3).tolist()  # sRGB 128 is linear 0.216
        ((12, 3), [1.0, 0.216, 0.0])
        >>> vtex.Mesh.from_mesh(box, color=(0.2, 0.3, 0.4)).color.tolist()
        [0.2, 0.3, 0.4]
        """
        from pathlib import Path

        from ._meshio import mesh_data

        srgb = True
        if isinstance(mesh, (str, Path)):
            from ._voxelize import load_mesh

            srgb = Path(mesh).suffix.lower() not in (".glb", ".gltf")  # glTF's COLOR_0 is linear
            mesh = load_mesh(mesh)
        V, F, own = mesh_data(mesh, srgb)
        if color is None:
            color = (0.7, 0.7, 0.7) if own is None else own
        return cls(V, F, color, specular, shininess)

    @classmethod
    def plane(cls, center=(0, 0, 0), size: float = 10.0, tiles: int = 1,
              colors=((0.75, 0.75, 0.75), (0.45, 0.45, 0.5)), **kw) -> "Mesh":
        """A horizontal square (normal +z) of side `size`, checkered in ``tiles x tiles``.

        Examples
        --------
        >>> import vtex
        >>> floor = vtex.Mesh.plane(size=4, tiles=2)
        >>> floor.faces.shape
        (8, 3)
        """
        c = as_vector(center, "center")
        n = as_int(tiles, "tiles", 1, 1024)
        size = as_number(size, "size", low=0, low_open=True)
        g = np.linspace(-size / 2, size / 2, n + 1)
        xx, yy = np.meshgrid(g, g, indexing="ij")
        verts = np.stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)], 1) + c
        faces, cols = [], []
        cols_in = [colour(col, "colors") for col in colors]
        if not cols_in:
            raise ValueError("colors is empty: give at least one colour for the tiles")
        for i in range(n):
            for j in range(n):
                a, b, d, e = i * (n + 1) + j, (i + 1) * (n + 1) + j, (i + 1) * (n + 1) + j + 1, i * (n + 1) + j + 1
                faces += [[a, b, d], [a, d, e]]
                cols += [cols_in[(i + j) % len(cols_in)]] * 2
        return cls(verts, np.array(faces), np.array(cols), **kw)

    def __repr__(self) -> str:
        """One line: sizes, colour, highlight.

        Examples
        --------
        >>> import vtex
        >>> vtex.Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
        vtex.Mesh(3 vertices, 1 face, color=(0.7, 0.7, 0.7), specular=0, shininess=16)
        >>> vtex.Mesh.plane(size=2, tiles=2)
        vtex.Mesh(9 vertices, 8 faces, a color per face, specular=0, shininess=16)
        """
        c = self.color
        colour = f"color=({', '.join(f'{x:g}' for x in c)})" if c.ndim == 1 else "a color per face"
        nv, nf = len(self.vertices), len(self.faces)
        return (f"vtex.Mesh({nv} vert{'ices' if nv != 1 else 'ex'}, {nf} face{'s' * (nf != 1)}, {colour}, "
                f"specular={self.specular:g}, shininess={self.shininess:g})")

    def triangles(self) -> np.ndarray:
        return self.vertices[self.faces]

    def face_colors(self) -> np.ndarray:
        return np.broadcast_to(self.color, (len(self.faces), 3)) if self.color.ndim == 1 else self.color

    def transformed(self, M, t) -> "Mesh":
        return Mesh(self.vertices @ np.asarray(M).T + t, self.faces, self.color, self.specular, self.shininess)


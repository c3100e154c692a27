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
    eye : (3,) point, default (0, -3, 1)
        Where the camera is: coordinates up to ``1e75`` in absolute value, at least ``1e-75``
        from `target` (the range in which the renderer's products stay finite).
    target : (3,) point, default (0, 0, 0)
        What it looks at.
    up : (3,) vector, default (0, 0, 1)
        The up direction of the picture (need not be orthogonal to the view, must not be parallel
        to it).
    fov : float, default 40.0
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
        """``(forward, right, up, tan(fov / 2))``, an orthonormal right-handed frame.

        Returns
        -------
        forward : numpy.ndarray, shape (3,)
            Unit vector from the eye towards the target.
        right : numpy.ndarray, shape (3,)
            Unit vector to the right of the picture, ``forward x up``.
        up : numpy.ndarray, shape (3,)
            The picture's unit up vector, ``right x forward``.
        tan_half_fov : float
            ``tan(fov / 2)``.
        """
        fwd = as_direction(np.array(self.target) - np.array(self.eye), "target - eye")
        right = as_direction(np.cross(fwd, as_direction(self.up, "up")), "right")
        return fwd, right, np.cross(right, fwd), float(np.tan(np.radians(self.fov) / 2))

    def transformed(self, M: np.ndarray, t: np.ndarray) -> "Camera":
        """The camera moved by ``X -> M X + t`` (its up vector turned by `M`), `fov` kept.

        Parameters
        ----------
        M : array_like, shape (3, 3)
            Linear part of the motion (a rotation, or a rotation and uniform scale).
        t : array_like, shape (3,)
            Translation applied after `M`, in scene units.

        Returns
        -------
        Camera
            The moved camera.
        """
        return Camera(M @ np.array(self.eye) + t, M @ np.array(self.target) + t, M @ np.array(self.up), self.fov)

    def ray(self, pixel, size) -> tuple[np.ndarray, np.ndarray]:
        """Rays through pixels: the pinhole model, as the core traces a pixel with one sample.

        Pixel ``(x, y)`` (row 0 at the top) covers ``[x, x + 1) x [y, y + 1)`` of the film and its
        ray passes through the centre ``(x + 0.5, y + 0.5)``: the ray's direction is
        ``forward + sx right + sy up`` normalised, with
        ``sx = (2 (x + 0.5) / width - 1) tan(fov / 2) width / height`` and
        ``sy = (1 - 2 (y + 0.5) / height) tan(fov / 2)`` (`fov` vertical, square pixels).

        Parameters
        ----------
        pixel : (2,) or (..., 2) array
            ``(x, y)`` per pixel; fractions are allowed (``(x + 0.5, y + 0.5)`` still).
        size : (int, int)
            ``(width, height)`` of the render, in pixels.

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
        """Scene (world) space to the camera's, as OpenEXR's ``worldToCamera`` attribute holds it.

        OpenEXR's camera space is RenderMan's: the eye at the origin, +x to the right of the
        picture, +y up and +z the viewing direction (left-handed; points in front of the camera
        have z > 0). The matrix is Imath's, for row vectors: ``[x, y, z, 1] @ M`` (the
        translation is its last row).

        :meth:`vtex.Image.save` writes it.

        Returns
        -------
        numpy.ndarray, shape (4, 4)
            The float64 matrix, for row vectors.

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
        """Scene space to the Normalized Device Coordinates of a render, as OpenEXR's ``worldToNDC``.

        NDC (RenderMan's, as OpenEXR defines it) is the picture's plane: ``(0, 0)`` its upper
        left corner and ``(1, 1)`` its lower right, x to the right and y down. A point ``p``
        maps to ``h = [x, y, z, 1] @ M`` and its NDC are ``h[:2] / h[3]``; pixel ``(i, j)``
        (row 0 at the top) spans ``[i, i + 1) / width`` by ``[j, j + 1) / height``, so the
        point is seen at pixel ``floor(ndc * (width, height))``, as :meth:`ray` traces it.
        ``h[2] / h[3]`` is 1 over the point's distance along the view axis (OpenEXR discards it;
        it keeps the matrix invertible).

        Parameters
        ----------
        size : (int, int)
            ``(width, height)`` of the render, in pixels.

        Returns
        -------
        numpy.ndarray, shape (4, 4)
            The float64 matrix, for row vectors: ``world_to_camera() @ P``.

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

    Parameters
    ----------
    direction : (3,) vector, default (-0.3, 0.5, -1.0)
        The direction the light travels, non-zero; normalised.
    color : (3,) colour, default (1, 1, 1)
        Linear RGB, components in ``[0, MAX_LIGHT]`` (1e6).
    intensity : float, default 1.0
        Multiplies `color`, in ``[0, MAX_LIGHT]``.
    """

    direction: tuple = (-0.3, 0.5, -1.0)
    color: tuple = (1.0, 1.0, 1.0)
    intensity: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "direction", tuple(as_direction(self.direction, "direction").tolist()))
        object.__setattr__(self, "color", tuple(colour(self.color, "color").tolist()))
        object.__setattr__(self, "intensity", strength(self.intensity, "intensity"))

    def packed(self) -> np.ndarray:
        """The light as the core reads it: kind 0, the direction towards the light, the radiance.

        Returns
        -------
        numpy.ndarray, shape (7,)
            ``[0, -direction, intensity * color]``.
        """
        return np.array([0, *(-np.array(self.direction)), *(self.intensity * np.array(self.color))])

    def transformed(self, M, t) -> "DirectionalLight":
        """The light turned by `M` (a direction: `t` does not move it).

        Parameters
        ----------
        M : array_like, shape (3, 3)
            Linear part of the motion (a rotation, or a rotation and uniform scale).
        t : array_like, shape (3,)
            Translation applied after `M`, in scene units.

        Returns
        -------
        DirectionalLight
            The turned light.
        """
        return DirectionalLight(M @ np.array(self.direction), self.color, self.intensity)


@dataclass(frozen=True)
class PointLight:
    """A point light that does not fall off with distance (classic Phong lighting).

    So a uniformly scaled scene renders the same picture.

    Parameters
    ----------
    position : (3,) point, default (0, 0, 3)
        Where the light is, in scene units.
    color : (3,) colour, default (1, 1, 1)
        Linear RGB, components in ``[0, MAX_LIGHT]`` (1e6).
    intensity : float, default 1.0
        Multiplies `color`, in ``[0, MAX_LIGHT]``.
    """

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
        """The light as the core reads it: kind 1, the position, the radiance.

        Returns
        -------
        numpy.ndarray, shape (7,)
            ``[1, position, intensity * color]``.
        """
        return np.array([1, *self.position, *(self.intensity * np.array(self.color))])

    def transformed(self, M, t) -> "PointLight":
        """The light moved by ``X -> M X + t``.

        Parameters
        ----------
        M : array_like, shape (3, 3)
            Linear part of the motion (a rotation, or a rotation and uniform scale).
        t : array_like, shape (3,)
            Translation applied after `M`, in scene units.

        Returns
        -------
        PointLight
            The moved light.
        """
        return PointLight(M @ np.array(self.position) + t, self.color, self.intensity)


class Mesh:
    """An opaque triangle mesh shaded with Phong, receiving shadows.

    Parameters
    ----------
    vertices : array_like, shape (V, 3)
        Vertex positions in scene units (finite, up to 1e75 in absolute value).
    faces : array_like of int, shape (F, 3)
        Vertex indices of each triangle; at least one triangle.
    color : array_like, shape (3,) or (F, 3), default (0.7, 0.7, 0.7)
        One linear RGB albedo, or one per face.
    specular : float, default 0.0
        Phong highlight strength, at most ``MAX_LIGHT`` (1e6).
    shininess : float, default 16.0
        Phong exponent, non-negative.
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

        Returns
        -------
        Mesh
            The triangles, with one albedo or one per face.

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

        Parameters
        ----------
        center : (3,) point, default (0, 0, 0)
            The square's centre.
        size : float, default 10.0
            Its side, positive.
        tiles : int, default 1
            Tiles per side, 1 to 1024.
        colors : sequence of (3,) colours, default two greys
            The tiles' colours, cycled in a checker pattern.
        **kw
            ``specular`` and ``shininess``, as for :class:`Mesh`.

        Returns
        -------
        Mesh
            ``2 tiles^2`` triangles with a colour per face.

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
        """The corners of every triangle.

        Returns
        -------
        numpy.ndarray, shape (F, 3, 3)
            ``vertices[faces]``.
        """
        return self.vertices[self.faces]

    def face_colors(self) -> np.ndarray:
        """The albedo of every face.

        Returns
        -------
        numpy.ndarray, shape (F, 3)
            One colour per face (a broadcast view when the mesh has one colour).
        """
        return np.broadcast_to(self.color, (len(self.faces), 3)) if self.color.ndim == 1 else self.color

    def transformed(self, M, t) -> "Mesh":
        """The mesh moved by ``X -> M X + t``, colours and highlight kept.

        Parameters
        ----------
        M : array_like, shape (3, 3)
            Linear part of the motion (a rotation, or a rotation and uniform scale).
        t : array_like, shape (3,)
            Translation applied after `M`, in scene units.

        Returns
        -------
        Mesh
            The moved mesh.
        """
        return Mesh(self.vertices @ np.asarray(M).T + t, self.faces, self.color, self.specular, self.shininess)


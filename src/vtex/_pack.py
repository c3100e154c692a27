"""The one boundary module: a :class:`~vtex.Scene` and its :class:`~vtex.RenderSettings`
flattened into the arrays and the settings struct the C++ core takes (its BVHs built there).

Everything that crosses into ``_core.Scene`` is written here, once; the policy (which options
and scenes are valid) is checked before, by ``RenderSettings`` and the scene's classes.
"""

from __future__ import annotations

import numpy as np

from . import _core
from ._octree import transmittance_density
from .deform import Affine
from .settings import RenderSettings
from .shading import texel_ellipsoids

__all__ = ["pack", "pack_shells"]


def _core_settings(settings: RenderSettings) -> "_core.Settings":
    """The core's settings struct of `settings`."""
    c = _core.Settings()
    c.mode = {"curved": _core.RayMode.Curved, "straight": _core.RayMode.Straight}[settings.mode]
    c.shade = {"normal": _core.ShadeMode.Normal, "ellipsoid": _core.ShadeMode.Ellipsoid,
               "sggx": _core.ShadeMode.Sggx, "auto": _core.ShadeMode.Auto}[settings.shading]
    c.interpolation = {"nearest": _core.Interpolation.Nearest,
                       "trilinear": _core.Interpolation.Trilinear}[settings.interpolation]
    c.shade_samples = settings.samples
    c.shadow_lod = settings.shadow_lod if settings.volume_shadows else -1  # the core's "no shadows on voxels"
    c.shadow_mode = _core.ShadowMode.Cache if settings.volume_shadows == "cache" else _core.ShadowMode.Exact
    c.lod, c.spp, c.seed, c.refine = settings.lod, settings.spp, settings.seed, settings.refine
    return c


def _transmittance_density(tex, kappa: float) -> np.ndarray:
    """:func:`vtex._octree.transmittance_density` of a texel for one ``kappa``, kept on the texel."""
    cache = tex.__dict__.setdefault("_transmittance_density", {})
    if kappa not in cache:
        cache[kappa] = transmittance_density(tex.child, tex.level_of, tex.density, kappa)
    return cache[kappa]


def pack(scene, settings: RenderSettings | None = None, **changes) -> "_core.Scene":
    """Flatten a :class:`~vtex.Scene` into the arrays the core takes, and build its BVHs.

    Parameters
    ----------
    scene : Scene
        Read for its shells, meshes, lights, camera, ambient and background (the callers,
        :func:`vtex.render` and the views, check its type).
    settings : RenderSettings, optional
        How to render (default ``RenderSettings()``); `changes` are made to it, as
        :func:`vtex.render` does.

    Examples
    --------
    >>> import vtex
    >>> from vtex._pack import pack
    >>> tex = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.4), 8)
    >>> pack(vtex.Scene(shells=[vtex.Shell.from_cells(vtex.deform.Affine(), tex)]), spp=4).n_cells
    1
    """
    settings = RenderSettings.of(settings, **changes)
    if len(scene.lights) > _core.MAX_LIGHTS:
        raise ValueError(f"at most {_core.MAX_LIGHTS} lights, got {len(scene.lights)}")
    fwd, right, up, tan_half = scene.camera.frame()
    return _packed(scene.shells, scene.meshes, scene.lights, [*scene.camera.eye, *fwd, *right, *up, tan_half],
                   [*scene.ambient, *scene.background], settings)


# A camera for scenes that are sampled, not looked at: at the origin, looking along +y.
_NO_CAMERA = [0, 0, 0, 0, 1, 0, 1, 0, 0, 0, 0, 1, 1]


def pack_shells(shells, settings: RenderSettings | None = None, **changes) -> "_core.Scene":
    """Shells alone packed (no meshes, lights or camera): what sampling their fields at scene
    points needs (``_core.sample_points``, :meth:`vtex.Shell.bake`).

    Examples
    --------
    >>> import vtex
    >>> from vtex._pack import pack_shells
    >>> tex = vtex.Texel.from_implicit(vtex.implicit.sphere([0.5, 0.5, 0.5], 0.4), 8)
    >>> pack_shells([vtex.Shell.from_cells(vtex.deform.Affine(), tex)], interpolation="nearest").n_cells
    1
    """
    return _packed(shells, (), (), _NO_CAMERA, [0.0] * 6, RenderSettings.of(settings, **changes))


def _packed(shells, meshes, lights, camera, shading, settings: RenderSettings) -> "_core.Scene":
    kinds, params, cell_texel, material, neighbor = [], [], [], [], []
    child, dens, norm, alb, ell, roots = [], [], [], [], [], []
    offset = 0
    texel_index = {}
    # Walks that stop above the leaves read transmittance densities.
    coarse = settings.lod > 0 or settings.volume_shadows
    for shell in shells:
        local = []
        # One tree per texel and shell serves cells of different density_scale: correct it for their mean kappa.
        kappa = shell.kappa * (1.0 if shell.density_scale is None else float(np.mean(shell.density_scale)))
        for tex in shell.texels:
            key = (id(tex), kappa) if coarse else id(tex)
            if key not in texel_index:
                texel_index[key] = len(roots)
                roots.append(offset)
                child.append(np.where(tex.child >= 0, tex.child + offset, -1))
                dens.append(_transmittance_density(tex, kappa) if coarse else tex.density)
                norm.append(tex.normal)
                alb.append(tex.albedo)
                ell.append(texel_ellipsoids(tex, settings.mean) if settings.shading != "normal" else
                           np.zeros((len(tex.child), 6), np.float32))
                offset += len(tex.child)
            local.append(texel_index[key])
        scale = np.ones(len(shell.deformations)) if shell.density_scale is None else shell.density_scale
        for T, tid, k in zip(shell.deformations, shell.texel_ids, scale):
            if settings.mode == "straight" and not isinstance(T, Affine):
                raise ValueError(f"mode='straight' follows straight rays through affine cells only; a "
                                 f"{type(T).__name__} cell needs mode='curved'")
            kinds.append(T.kind)
            block = np.zeros(_core.MAX_PARAMS)
            block[:len(T.params)] = T.params
            params.append(block)
            cell_texel.append(local[tid])
            material.append([shell.kappa * k, shell.specular, shell.shininess])
        first = len(kinds) - len(shell.deformations)  # neighbours index the shell's cells: shift them
        nb = np.full((len(shell.deformations), 6), -1, np.int64) if shell.neighbors is None else shell.neighbors
        neighbor.append(np.where(nb >= 0, nb + first, -1))
    tris = [m.triangles() for m in meshes]
    mats = [np.column_stack([m.face_colors(), np.full(len(m.faces), m.specular), np.full(len(m.faces), m.shininess)])
            for m in meshes]
    cat = lambda xs, shape, dt: np.ascontiguousarray(np.concatenate(xs) if xs else np.zeros(shape), dtype=dt)
    return _core.Scene(
        cell_kind=np.array(kinds, np.int32),
        cell_params=np.array(params, np.float64).reshape(-1, _core.MAX_PARAMS),
        cell_texel=np.array(cell_texel, np.int32),
        cell_material=np.array(material, np.float64).reshape(-1, 3),
        cell_neighbor=cat(neighbor, (0, 6), np.int32),
        node_child=cat(child, (0,), np.int32), node_density=cat(dens, (0,), np.float32),
        node_normal=cat(norm, (0, 3), np.float32), node_albedo=cat(alb, (0, 3), np.float32),
        node_ellipsoid=cat(ell, (0, 6), np.float32),
        texel_root=np.array(roots, np.int32),
        mesh_tris=cat(tris, (0, 3, 3), np.float64), mesh_material=cat(mats, (0, 5), np.float32),
        lights=np.array([l.packed() for l in lights], np.float64).reshape(-1, 7),
        camera=np.array(camera, np.float64), shading=np.array(shading, np.float64),
        settings=_core_settings(settings))

"""The contract of `vtex._core`, called directly: array dtypes, shapes and layouts, parameter
counts, row counts and index ranges are refused with TypeError (nanobind: incompatible
ndarray) or ValueError (checked in bindings/module.cpp), never silently misread.

Note on nanobind: an `nb::ndarray` argument without `.noconvert()` accepts arrays of another
dtype or layout by *copying* them. For a const input the copy is read correctly; for an output
the core writes into the temporary copy and the caller's array is never filled.
"""

from __future__ import annotations

import numpy as np
import pytest

import vtex
from vtex import _core, deform
from vtex._pack import pack

TWIST = deform.Twist(1.0)
KIND, PARAMS = TWIST.kind, np.array(TWIST.params)


@pytest.fixture
def U(rng):
    return rng.uniform(0, 1, (6, 3))


# Every array argument of the core is declared .noconvert(): an output of the wrong dtype or
# layout would otherwise be copied, filled and thrown away without an error, and an input
# silently converted. The Python layer converts before calling the core.


# == entry points work with the right arrays ======================================================
def test_forward_and_jacobian_fill_their_outputs(U):
    # Oracle: Barr's twist by rate 1.0 about (0.5, 0.5), written out here.
    th = U[:, 2]
    du, dv = U[:, 0] - 0.5, U[:, 1] - 0.5
    C, S = np.cos(th), np.sin(th)
    X = np.full_like(U, np.nan)
    _core.forward(KIND, PARAMS, U, X)
    np.testing.assert_allclose(X, np.column_stack([0.5 + C * du - S * dv, 0.5 + S * du + C * dv, U[:, 2]]),
                               atol=1e-14)
    J = np.full((len(U), 3, 3), np.nan)
    _core.jacobian(KIND, PARAMS, U, J)
    expected = np.zeros_like(J)
    expected[:, :, 0] = np.column_stack([C, S, 0 * C])
    expected[:, :, 1] = np.column_stack([-S, C, 0 * C])
    expected[:, :, 2] = np.column_stack([-S * du - C * dv, C * du - S * dv, 1 + 0 * C])
    np.testing.assert_allclose(J, expected, atol=1e-14)


def test_inverse_fills_its_outputs(U):
    X = TWIST.forward(U)
    out, it, ok = np.zeros_like(U), np.zeros(len(U), np.int32), np.zeros(len(U), bool)
    _core.inverse(KIND, PARAMS, X, np.full_like(U, 0.5), 1e-12, 50, out, it, ok)
    np.testing.assert_allclose(out, U, atol=1e-10)
    assert ok.all() and it.min() >= 1


def test_param_count_and_max_params():
    counts = {int(k): _core.param_count(k) for k in _core.Kind}
    assert counts == {0: 12, 1: 12 + 24, 2: 12 + 192, 3: 15, 4: 17, 5: 15, 6: 12 + 24}
    assert _core.MAX_PARAMS == max(counts.values())
    assert [d.kind for d in (deform.Affine(), TWIST)] == [_core.Kind.Affine, _core.Kind.Twist]


def test_the_core_exports_its_limits():
    """Python checks against the core's own constants (cpp/render.h, scene.h, shading.h), not copies."""
    assert (_core.MAX_LIGHTS, _core.MAX_ELLIPSE_SAMPLES, _core.AOVS) == (64, 256, 17)
    # the three-component AOVs after the five scalars: colour without background, normal, position, albedo
    assert (_core.AOV_COLOUR, _core.AOV_NORMAL, _core.AOV_POSITION, _core.AOV_ALBEDO) == (5, 8, 11, 14)


def read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


# == wrong shapes and layouts: TypeError ===========================================================
@pytest.mark.parametrize("call", [
    lambda U: _core.forward(KIND, PARAMS, U[:, :2].copy(), np.empty((len(U), 3))),        # (N, 2) input
    lambda U: _core.forward(KIND, PARAMS, U, np.empty((len(U), 2))),                      # (N, 2) output
    lambda U: _core.forward(KIND, PARAMS, U.ravel(), np.empty((len(U), 3))),              # 1-D input
    lambda U: _core.forward(KIND, PARAMS, U.tolist(), np.empty((len(U), 3))),             # a list
    lambda U: _core.forward(KIND, PARAMS.reshape(3, 5), U, np.empty_like(U)),             # 2-D params
    lambda U: _core.jacobian(KIND, PARAMS, U, np.empty((len(U), 3, 2))),                  # J (N, 3, 2)
    lambda U: _core.jacobian(KIND, PARAMS, U, np.empty((len(U), 9))),                     # J flat
    lambda U: _core.inverse(KIND, PARAMS, U, U, 1e-10, 50, np.empty_like(U), np.empty((len(U), 1), np.int32),
                            np.empty(len(U), bool)),                                       # iterations 2-D
    lambda U: _core.forward(KIND, PARAMS, U, read_only(np.empty_like(U))),                # read-only
    lambda U: _core.forward("3", PARAMS, U, np.empty_like(U)),                            # kind as a string
], ids=["in-N2", "out-N2", "in-1d", "in-list", "params-2d", "J-N32", "J-flat", "iters-2d", "out-readonly",
        "kind-str"])
def test_incompatible_arrays_raise_type_error(call, U):
    with pytest.raises(TypeError):
        call(U)


@pytest.mark.parametrize("make_output", [
    pytest.param(lambda n: np.zeros((n, 3), np.float32), id="float32"),
    pytest.param(lambda n: np.zeros((2 * n, 3))[::2], id="strided"),
    pytest.param(lambda n: np.asfortranarray(np.zeros((n, 3))), id="fortran"),
])
def test_forward_refuses_outputs_it_cannot_write(make_output, U):
    """Either refuse the output array, or fill it: never leave it silently untouched."""
    X = make_output(len(U))
    with pytest.raises(TypeError):
        _core.forward(KIND, PARAMS, U, X)


def test_inverse_refuses_int64_iterations(U):
    X = TWIST.forward(U)
    it = np.zeros(len(U), np.int64)
    with pytest.raises(TypeError):
        _core.inverse(KIND, PARAMS, X, np.full_like(U, 0.5), 1e-10, 50, np.empty_like(U), it, np.empty(len(U), bool))


def test_render_rows_refuses_float64_buffers(sphere32):
    core = pack(vtex.Scene(shells=[vtex.Shell.from_cells(deform.Affine(), sphere32)],
                           camera=vtex.Camera(eye=(0.5, -2, 0.5), target=(0.5, 0.5, 0.5))))
    rgba, aov = np.zeros((8, 8, 4)), np.zeros((8, 8, _core.AOVS), np.float32)
    with pytest.raises(TypeError):
        _core.render_rows(core, 0, 8, 1, rgba, aov)


@pytest.mark.parametrize("make_input", [
    pytest.param(lambda U: U.astype(np.float32), id="float32"),
    pytest.param(lambda U: np.asfortranarray(U), id="fortran"),
    pytest.param(lambda U: np.repeat(U, 2, axis=0)[::2], id="strided"),
])
def test_forward_refuses_inputs_of_another_dtype_or_layout(make_input, U):
    with pytest.raises(TypeError):
        _core.forward(KIND, PARAMS, make_input(U), np.empty_like(U))


# == parameter blocks, row counts and kinds: ValueError ===========================================
def test_wrong_parameter_count_raises_value_error(U):
    for params in (PARAMS[:-1].copy(), np.append(PARAMS, 0.0), np.zeros(0)):
        with pytest.raises(ValueError, match="parameters"):
            _core.forward(KIND, params, U, np.empty_like(U))
    with pytest.raises(ValueError, match="parameters"):
        _core.min_det(KIND, PARAMS[:5].copy(), 4)


@pytest.mark.parametrize("kind", [7, -1, 99])
def test_unknown_kind_is_refused_by_type(kind, U):
    """Kinds cross as the bound enum: an int names a member or is refused before any work."""
    with pytest.raises(TypeError):
        _core.forward(kind, PARAMS, U, np.empty_like(U))
    with pytest.raises(TypeError):
        _core.min_det(kind, PARAMS, 4)
    with pytest.raises(TypeError):
        _core.param_count(kind)


def test_singular_placement_raises_value_error(U):
    params = PARAMS.copy()
    params[:9] = 0
    with pytest.raises(ValueError, match="singular"):
        _core.forward(KIND, params, U, np.empty_like(U))


def test_mismatched_output_rows_raise_value_error(U):
    n = len(U)
    X = TWIST.forward(U)
    with pytest.raises(ValueError, match="rows"):
        _core.forward(KIND, PARAMS, U, np.empty((n - 1, 3)))
    with pytest.raises(ValueError, match="rows"):
        _core.jacobian(KIND, PARAMS, U, np.empty((n + 1, 3, 3)))
    with pytest.raises(ValueError, match="rows"):
        _core.exact_inverse(KIND, PARAMS, X, np.empty((n - 1, 3)))
    good = dict(U=np.empty((n, 3)), it=np.empty(n, np.int32), ok=np.empty(n, bool), U0=np.full((n, 3), 0.5))
    for name, bad in (("U0", np.full((n - 1, 3), 0.5)), ("U", np.empty((n - 1, 3))), ("it", np.empty(n + 2, np.int32)),
                      ("ok", np.empty(n - 1, bool))):
        a = dict(good, **{name: bad})
        with pytest.raises(ValueError, match="rows"):
            _core.inverse(KIND, PARAMS, X, a["U0"], 1e-10, 50, a["U"], a["it"], a["ok"])


def test_exact_inverse_of_lattice_kinds_raises_value_error(U):
    T = deform.Trilinear.box([0, 0, 0], [1, 1, 1])
    with pytest.raises(ValueError):
        _core.exact_inverse(T.kind, np.array(T.params), U, np.empty_like(U))


@pytest.mark.parametrize("n", [0, -3, 257])
def test_min_det_lattice_size_is_checked(n):
    with pytest.raises(ValueError, match="lattice"):
        _core.min_det(KIND, PARAMS, n)


# == _core.Scene ===================================================================================
def scene_arrays() -> dict:
    """A minimal valid packed scene: one affine cell showing a two-level texel (a root and
    eight leaves), no meshes, no lights."""
    params = np.zeros((1, _core.MAX_PARAMS))
    params[0, :12] = deform.Affine().params
    child = np.array([1] + [-1] * 8, np.int32)
    return dict(cell_kind=np.array([0], np.int32), cell_params=params, cell_texel=np.array([0], np.int32),
                cell_material=np.array([[100.0, 0.3, 32.0]]), cell_neighbor=np.full((1, 6), -1, np.int32),
                node_child=child,
                node_density=np.full(9, 0.5, np.float32), node_normal=np.zeros((9, 3), np.float32),
                node_albedo=np.full((9, 3), 0.8, np.float32),
                node_ellipsoid=np.zeros((9, 6), np.float32), texel_root=np.array([0], np.int32),
                mesh_tris=np.zeros((0, 3, 3)), mesh_material=np.zeros((0, 5), np.float32),
                lights=np.zeros((0, 7)), camera=np.array([0.5, -2, 0.5, 0, 1, 0, 1, 0, 0, 0, 0, 1, 0.4]),
                shading=np.array([0.1, 0.1, 0.1, 0.0, 0.0, 0.0]), settings=core_settings())


def core_settings(**fields) -> "_core.Settings":
    """The core's settings struct with `fields` set (defaults: curved rays, normal shading)."""
    s = _core.Settings()
    for name, value in fields.items():
        setattr(s, name, value)
    return s


def test_scene_arrays_are_valid():
    s = _core.Scene(**scene_arrays())
    assert s.n_cells == 1
    rgba, aov = np.zeros((4, 4, 4), np.float32), np.zeros((4, 4, _core.AOVS), np.float32)
    _core.render_rows(s, 0, 4, 1, rgba, aov)
    assert rgba[..., 3].max() > 0  # the camera looks at the cell


@pytest.mark.parametrize("change, match", [
    (dict(node_child=np.array([5] + [-1] * 8, np.int32)), "node_child"),    # children past the end
    (dict(node_child=np.array([0] + [-1] * 8, np.int32)), "node_child"),    # a node as its own child
    (dict(node_child=np.array([1, 0] + [-1] * 7, np.int32)), "node_child"),  # pointing backwards
    (dict(node_child=np.array([-2] + [-1] * 8, np.int32)), "node_child"),
    (dict(texel_root=np.array([9], np.int32)), "texel_root"),
    (dict(texel_root=np.array([-1], np.int32)), "texel_root"),
    (dict(cell_texel=np.array([1], np.int32)), "cell_texel"),
    (dict(cell_texel=np.array([-1], np.int32)), "cell_texel"),
    (dict(cell_kind=np.array([7], np.int32)), "kind"),
    (dict(cell_kind=np.array([3], np.int32), settings=core_settings(mode=_core.RayMode.Straight)), "straight"),
    # what memory safety needs of the settings (their policy is RenderSettings', test_settings.py)
    (dict(settings=core_settings(shade_samples=3)), "shade_samples"),
    (dict(settings=core_settings(shade_samples=2 * _core.MAX_ELLIPSE_SAMPLES)), "shade_samples"),
    (dict(settings=core_settings(shadow_lod=-2)), "shadow_lod"),
    (dict(settings=core_settings(lod=float("nan"))), "lod"),
    (dict(settings=core_settings(spp=0)), "spp"),
    (dict(settings=core_settings(refine=float("inf"))), "refine"),
    (dict(cell_params=np.zeros((1, _core.MAX_PARAMS))), "singular"),
    (dict(node_density=np.zeros(8, np.float32)), "node_density"),
    (dict(node_normal=np.zeros((10, 3), np.float32)), "node_normal"),
    (dict(cell_texel=np.array([0, 0], np.int32)), "cell_texel"),
    (dict(mesh_tris=np.zeros((2, 3, 3))), "mesh_material"),
])
def test_scene_refuses_inconsistent_arrays(change, match):
    with pytest.raises(ValueError, match=match):
        _core.Scene(**dict(scene_arrays(), **change))


@pytest.mark.parametrize("change", [
    dict(cell_params=np.zeros((1, 12))),
    dict(camera=np.zeros(12)),
    dict(shading=np.zeros((2, 3))),
    dict(lights=np.zeros((1, 6))),
    dict(node_normal=np.zeros((9, 4), np.float32)),
    dict(mesh_tris=np.zeros((1, 3))),
], ids=["params-12", "camera-12", "shading-2x3", "lights-6", "normal-4", "tris-flat"])
def test_scene_refuses_wrong_shapes(change):
    with pytest.raises(TypeError):
        _core.Scene(**dict(scene_arrays(), **change))


@pytest.mark.parametrize("name, value", [("mode", 2), ("shade", 7), ("interpolation", "trilinear")])
def test_settings_modes_are_the_bound_enums(name, value):
    with pytest.raises(TypeError):
        setattr(_core.Settings(), name, value)


def test_scene_refuses_int64_indices():
    with pytest.raises(TypeError):
        _core.Scene(**dict(scene_arrays(), node_child=scene_arrays()["node_child"].astype(np.int64)))


def test_render_rows_checks_rows_and_buffers():
    s = _core.Scene(**scene_arrays())
    rgba, aov = np.zeros((4, 5, 4), np.float32), np.zeros((4, 5, _core.AOVS), np.float32)
    for y0, y1 in ((-1, 2), (0, 5), (3, 2)):
        with pytest.raises(ValueError, match="row range"):
            _core.render_rows(s, y0, y1, 1, rgba, aov)
    with pytest.raises(ValueError, match="shapes"):
        _core.render_rows(s, 0, 4, 1, rgba, np.zeros((4, 4, _core.AOVS), np.float32))
    with pytest.raises(TypeError):  # an AOV buffer of the old width
        _core.render_rows(s, 0, 4, 1, rgba, np.zeros((4, 5, 4), np.float32))
    with pytest.raises(TypeError):
        _core.render_rows(s, 0, 4, 1, np.zeros((4, 5, 3), np.float32), aov)


def test_trace_ray_contract():
    arrays = scene_arrays()
    arrays["cell_material"] = np.array([[0.1, 0.3, 32.0]])  # thin: the ray crosses the whole cell
    s = _core.Scene(**arrays)
    r = _core.trace_ray(s, np.array([0.3, -2.0, 0.6]), np.array([0.0, 2.0, 0.0]))  # direction need not be unit
    assert {"t", "U", "cell", "axis", "evals", "transmittance"} <= set(r)
    assert len(r["U"]) == 3 * len(r["t"]) == 3 * len(r["cell"]) == 3 * len(r["axis"])
    # crossings of the two-level texel along y: the node face y = 0.5 at t = 2.5, the exit y = 1 at 3
    np.testing.assert_allclose(r["t"], [2.5, 3.0], atol=1e-12)
    np.testing.assert_array_equal(r["axis"], [1, 1])
    np.testing.assert_allclose(np.reshape(r["U"], (-1, 3)), [[0.3, 0.5, 0.6], [0.3, 1.0, 0.6]], atol=1e-12)
    # Beer-Lambert through one texel unit of density 0.5 at kappa 0.1
    assert r["transmittance"] == pytest.approx(np.exp(-0.1 * 0.5 * 1.0), rel=1e-12)
    with pytest.raises(TypeError):
        _core.trace_ray(s, np.zeros(2), np.array([0.0, 1.0, 0.0]))


# == _core.locate ==================================================================================
def leaf_boxes(child):
    """(node, level, lo) of every leaf, by walking the tree from the root: the oracle."""
    out, todo = [], [(0, 0, np.zeros(3))]
    while todo:
        n, level, lo = todo.pop()
        if child[n] < 0:
            out.append((n, level, lo))
            continue
        half = 0.5 ** (level + 1)
        todo += [(child[n] + x + 2 * y + 4 * z, level + 1, lo + half * np.array([x, y, z]))
                 for z in (0, 1) for y in (0, 1) for x in (0, 1)]
    return out


def locate(child, P, max_level=64):
    node, level, lo = np.empty(len(P), np.int32), np.empty(len(P), np.int32), np.empty_like(P)
    _core.locate(child, 0, P, max_level, node, level, lo)
    return node, level, lo


def test_locate_finds_the_leaf_whose_box_holds_the_point(sphere32, rng):
    child = sphere32.child
    P = rng.uniform(0, 1, (500, 3))
    node, level, lo = locate(child, P)
    for n, lv, corner in leaf_boxes(child):  # brute force: the one leaf box each point lies in
        inside = np.all((P >= corner) & (P < corner + 0.5 ** lv), axis=1)
        assert np.all(node[inside] == n) and np.all(level[inside] == lv)
        np.testing.assert_array_equal(lo[inside], np.broadcast_to(corner, (inside.sum(), 3)))
    assert len(np.unique(level)) > 1  # the sphere's octree is adaptive: leaves of several levels
    # Ties on a split plane go up; points outside the cube are clamped onto it.
    node, level, lo = locate(child, np.array([[0.5, 0.5, 0.5], [-1.0, 2.0, 0.25]]))
    assert np.all(lo[0] == 0.5) and lo[1][0] == 0 and lo[1][1] + 0.5 ** level[1] == 1
    # max_level stops at the ancestor of that level.
    node, level, lo = locate(child, P, max_level=2)
    assert level.max() == 2 and np.all(sphere32.level_of[node] == level)
    assert np.all((P >= lo) & (P < lo + 0.5 ** level[:, None]))


@pytest.mark.parametrize("call", [
    lambda c, P: _core.locate(c.astype(np.int64), 0, P, 8, *outs(P)),                        # int64 children
    lambda c, P: _core.locate(c, 0, P.astype(np.float32), 8, *outs(P)),                      # float32 points
    lambda c, P: _core.locate(c, 0, P[:, :2].copy(), 8, *outs(P)),                           # (N, 2) points
    lambda c, P: _core.locate(c, 0, P, 8, np.empty(len(P), np.int64), *outs(P)[1:]),         # int64 node out
    lambda c, P: _core.locate(c, 0, np.asfortranarray(P), 8, *outs(P)),                      # Fortran order
], ids=["child-int64", "P-float32", "P-N2", "node-int64", "P-fortran"])
def test_locate_refuses_wrong_arrays(call, sphere32, U):
    with pytest.raises(TypeError):
        call(sphere32.child, U)


def outs(P):
    return np.empty(len(P), np.int32), np.empty(len(P), np.int32), np.empty_like(P)


def test_locate_checks_the_tree_rows_and_points(sphere32, U):
    child = sphere32.child
    with pytest.raises(ValueError, match="locate lo: output has"):
        _core.locate(child, 0, U, 8, *outs(U)[:2], np.empty((len(U) + 1, 3)))
    with pytest.raises(ValueError, match="root is out of range"):
        _core.locate(child, len(child), U, 8, *outs(U))
    with pytest.raises(ValueError, match="max_level must be >= 0"):
        _core.locate(child, 0, U, -1, *outs(U))
    bad = child.copy()
    bad[0] = 0  # the root its own child: the descent would never end
    with pytest.raises(ValueError, match=r"node_child\[0\] is out of range"):
        _core.locate(bad, 0, U, 8, *outs(U))
    with pytest.raises(ValueError, match="points must be finite"):
        _core.locate(child, 0, np.array([[0.5, np.nan, 0.5]]), 8, *outs(np.zeros((1, 3))))

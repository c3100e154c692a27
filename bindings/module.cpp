// nanobind bindings of the core: array contracts are checked here, maths lives in ../cpp.
// Every entry point parses its arguments, then releases the GIL for the heavy work.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <stdexcept>
#include <string>

#include "deform.h"
#include "lighting.h"
#include "octree_build.h"
#include "texel_check.h"
#include "render.h"
#include "shadowcache.h"
#include "voxelize.h"

namespace nb = nanobind;
using namespace nb::literals;
using namespace vtex;

template <class T, int... S> using Arr = nb::ndarray<const T, nb::shape<S...>, nb::c_contig, nb::device::cpu>;
template <class T, int... S> using Out = nb::ndarray<T, nb::shape<S...>, nb::c_contig, nb::device::cpu>;

namespace {

Deformation make_deformation(Kind kind, Arr<double, -1> params) {
    int n = param_count(kind);
    if (int(params.shape(0)) != n)
        throw std::invalid_argument("kind " + std::to_string(int(kind)) + " takes " + std::to_string(n) +
                                    " parameters, got " + std::to_string(params.shape(0)));
    Deformation T;
    if (!T.init(kind, params.data()))
        throw std::invalid_argument(kind == Kind::Prism ? "the prism's UV triangle is flat or mirrored"
                                                        : "the placement matrix A is singular");
    return T;
}

void check_rows(size_t a, size_t b, const char *what) {
    if (a != b)
        throw std::invalid_argument(std::string(what) + ": output has " + std::to_string(b) + " rows, input " +
                                    std::to_string(a));
}

inline Vec3 row(const double *p, size_t i) { return {p[3 * i], p[3 * i + 1], p[3 * i + 2]}; }
inline void put_row(double *p, size_t i, Vec3 v) {
    p[3 * i] = v.x;
    p[3 * i + 1] = v.y;
    p[3 * i + 2] = v.z;
}

// An octree's child array the descent can follow: each node's 8 children after it and in range,
// so every walk down ends. `what` prefixes the message ("locate: ", or nothing).
void check_children(const int32_t *child, size_t nn, const std::string &what) {
    for (size_t i = 0; i < nn; ++i)
        if (child[i] != -1 && (child[i] <= int32_t(i) || size_t(child[i]) + 8 > nn))
            throw std::invalid_argument(what + "node_child[" + std::to_string(i) + "] is out of range");
}

// A direction argument, normalised; a zero or non-finite vector is refused by name.
inline Vec3 direction_arg(const double *p, const char *fn, const char *name) {
    Vec3 v = row(p, 0);
    double n = norm(v);
    if (!(n > 0 && std::isfinite(n)))
        throw std::invalid_argument(std::string(fn) + ": " + name + " must be a nonzero, finite direction");
    return (1 / n) * v;
}

// A vector moved into a numpy array that owns it, of the given shape.
template <class V> auto owned_array(V &&v, std::initializer_list<size_t> shape) {
    using T = typename V::value_type;
    auto *held = new V(std::move(v));
    nb::capsule owner(held, [](void *p) noexcept { delete static_cast<V *>(p); });
    return nb::ndarray<nb::numpy, T>(held->data(), shape.size(), shape.begin(), owner);
}

}  // namespace

NB_MODULE(_core, m) {
    m.doc() = "vtex C++ core: deformations, inversion and the curved-ray renderer";
    // The core's limits, for Python to check against rather than copy.
    m.attr("MAX_PARAMS") = kMaxParams;
    m.attr("AOVS") = kAovs;
    // Where the aov buffer's three-component AOVs start (cpp/render.h).
    m.attr("AOV_COLOUR") = kAovColour;
    m.attr("AOV_NORMAL") = kAovNormal;
    m.attr("AOV_POSITION") = kAovPosition;
    m.attr("AOV_ALBEDO") = kAovAlbedo;
    m.attr("MAX_LIGHTS") = kMaxLights;
    m.attr("MAX_ELLIPSE_SAMPLES") = kMaxEllipseSamples;

    nb::enum_<Kind>(m, "Kind", nb::is_arithmetic(), "The kind of a cell's deformation (cpp/deform.h).")
        .value("Affine", Kind::Affine)
        .value("Trilinear", Kind::Trilinear)
        .value("Tricubic", Kind::Tricubic)
        .value("Twist", Kind::Twist)
        .value("Bend", Kind::Bend)
        .value("Taper", Kind::Taper)
        .value("Prism", Kind::Prism);
    nb::enum_<RayMode>(m, "RayMode", "Curved rays through texel space, or straight ones (affine cells only).")
        .value("Curved", RayMode::Curved)
        .value("Straight", RayMode::Straight);
    nb::enum_<ShadeMode>(m, "ShadeMode", "How voxels are lit (vtex.RenderSettings.shading).")
        .value("Normal", ShadeMode::Normal)
        .value("Ellipsoid", ShadeMode::Ellipsoid)
        .value("Sggx", ShadeMode::Sggx)
        .value("Auto", ShadeMode::Auto);
    nb::enum_<Interpolation>(m, "Interpolation", "How a texel is read between voxel centres.")
        .value("Nearest", Interpolation::Nearest)
        .value("Trilinear", Interpolation::Trilinear);
    nb::enum_<ShadowMode>(m, "ShadowMode",
                          "How volume shadows are found: shadow rays of their own, or a cache "
                          "(vtex.RenderSettings.volume_shadows).")
        .value("Exact", ShadowMode::Exact)
        .value("Cache", ShadowMode::Cache);

    nb::class_<Settings>(m, "Settings",
                         "How to render, as the core reads it (built from vtex.RenderSettings, "
                         "which checks the policy).")
        .def(nb::init<>())
        .def_rw("mode", &Settings::mode)
        .def_rw("shade", &Settings::shade)
        .def_rw("interpolation", &Settings::interpolation)
        .def_rw("shade_samples", &Settings::shade_samples)
        .def_rw("shadow_lod", &Settings::shadow_lod, "-1: no shadows on voxels")
        .def_rw("shadow_mode", &Settings::shadow_mode, "with shadow_lod >= 0: exact shadow rays, or the cache")
        .def_rw("lod", &Settings::lod)
        .def_rw("spp", &Settings::spp)
        .def_rw("seed", &Settings::seed)
        .def_rw("refine", &Settings::refine)
        .def_rw("closed_form", &Settings::closed_form,
                "crossings of trilinear, prism and affine cells in closed form (false: by Newton)");

    m.def("param_count", [](Kind kind) { return param_count(kind); }, "kind"_a);

    m.def(
        "forward",
        [](Kind kind, Arr<double, -1> params, Arr<double, -1, 3> U, Out<double, -1, 3> X) {
            Deformation T = make_deformation(kind, params);
            check_rows(U.shape(0), X.shape(0), "forward");
            const double *u = U.data();
            double *x = X.data();
            size_t n = U.shape(0);
            nb::gil_scoped_release release;
            for (size_t i = 0; i < n; ++i) {
                Vec3 Xi;
                T.eval(row(u, i), &Xi, nullptr);
                put_row(x, i, Xi);
            }
        },
        "kind"_a, "params"_a.noconvert(), "U"_a.noconvert(), "X"_a.noconvert());

    m.def(
        "jacobian",
        [](Kind kind, Arr<double, -1> params, Arr<double, -1, 3> U, Out<double, -1, 3, 3> J) {
            Deformation T = make_deformation(kind, params);
            check_rows(U.shape(0), J.shape(0), "jacobian");
            const double *u = U.data();
            double *j = J.data();
            size_t n = U.shape(0);
            nb::gil_scoped_release release;
            for (size_t i = 0; i < n; ++i) {
                Mat3 Ji;
                T.eval(row(u, i), nullptr, &Ji);
                for (int r = 0; r < 3; ++r)
                    for (int c = 0; c < 3; ++c) j[9 * i + 3 * r + c] = Ji.m[r][c];
            }
        },
        "kind"_a, "params"_a.noconvert(), "U"_a.noconvert(), "J"_a.noconvert());

    m.def(
        "inverse",
        [](Kind kind, Arr<double, -1> params, Arr<double, -1, 3> X, Arr<double, -1, 3> U0, double tol, int max_iter,
           Out<double, -1, 3> U, Out<int32_t, -1> iters, Out<bool, -1> converged) {
            Deformation T = make_deformation(kind, params);
            size_t n = X.shape(0);
            check_rows(n, U0.shape(0), "inverse U0");
            check_rows(n, U.shape(0), "inverse U");
            check_rows(n, iters.shape(0), "inverse iterations");
            check_rows(n, converged.shape(0), "inverse converged");
            const double *x = X.data(), *u0 = U0.data();
            double *u = U.data();
            int32_t *it = iters.data();
            bool *ok = converged.data();
            nb::gil_scoped_release release;
            for (size_t i = 0; i < n; ++i) {
                InverseResult r = inv_T(T, row(x, i), row(u0, i), tol, max_iter);
                put_row(u, i, r.U);
                it[i] = r.evals;
                ok[i] = r.converged;
            }
        },
        "kind"_a, "params"_a.noconvert(), "X"_a.noconvert(), "U0"_a.noconvert(), "tol"_a, "max_iter"_a,
        "U"_a.noconvert(), "iterations"_a.noconvert(), "converged"_a.noconvert());

    m.def(
        "exact_inverse",
        [](Kind kind, Arr<double, -1> params, Arr<double, -1, 3> X, Out<double, -1, 3> U) {
            Deformation T = make_deformation(kind, params);
            check_rows(X.shape(0), U.shape(0), "exact_inverse");
            if (kind == Kind::Trilinear || kind == Kind::Tricubic || kind == Kind::Prism)
                throw std::invalid_argument("no closed-form inverse for trilinear, tricubic or prism cells");
            const double *x = X.data();
            double *u = U.data();
            size_t n = X.shape(0);
            nb::gil_scoped_release release;
            for (size_t i = 0; i < n; ++i) {
                Vec3 Ui;
                T.exact_inverse(row(x, i), Ui);
                put_row(u, i, Ui);
            }
        },
        "kind"_a, "params"_a.noconvert(), "X"_a.noconvert(), "U"_a.noconvert());

    m.def(
        "min_det",
        [](Kind kind, Arr<double, -1> params, int n) {
            if (n < 1 || n > 256) throw std::invalid_argument("min_det: lattice size must be in [1, 256]");
            Deformation T = make_deformation(kind, params);
            Vec3 where;
            double d;
            {
                nb::gil_scoped_release release;
                d = min_det(T, n, &where);
            }
            return nb::make_tuple(d, nb::make_tuple(where.x, where.y, where.z));
        },
        "kind"_a, "params"_a.noconvert(), "n"_a);

    nb::class_<Scene>(m, "Scene", "A packed scene, ready for the renderer (built by vtex.render).")
        .def(
            "__init__",
            [](Scene *s, Arr<int32_t, -1> cell_kind, Arr<double, -1, kMaxParams> cell_params,
               Arr<int32_t, -1> cell_texel, Arr<double, -1, 3> cell_material, Arr<int32_t, -1, 6> cell_neighbor,
               Arr<int32_t, -1> node_child, Arr<float, -1> node_density, Arr<float, -1, 3> node_normal,
               Arr<float, -1, 3> node_albedo, Arr<float, -1, 6> node_ellipsoid, Arr<int32_t, -1> texel_root,
               Arr<double, -1, 3, 3> mesh_tris, Arr<float, -1, 5> mesh_material, Arr<double, -1, 7> lights,
               Arr<double, 13> camera, Arr<double, 6> shading, const Settings &settings) {
                new (s) Scene();
                size_t nc = cell_kind.shape(0), nn = node_child.shape(0), nt = texel_root.shape(0);
                check_rows(nc, cell_params.shape(0), "cell_params");
                check_rows(nc, cell_texel.shape(0), "cell_texel");
                check_rows(nc, cell_material.shape(0), "cell_material");
                check_rows(nc, cell_neighbor.shape(0), "cell_neighbor");
                check_rows(nn, node_density.shape(0), "node_density");
                check_rows(nn, node_normal.shape(0), "node_normal");
                check_rows(nn, node_albedo.shape(0), "node_albedo");
                check_rows(nn, node_ellipsoid.shape(0), "node_ellipsoid");
                // What memory safety needs of the settings (their policy is vtex.RenderSettings'):
                // the half-disc pattern's size, a level offset and finite cone and threshold.
                const Settings &g = settings;
                if (g.shade_samples < 2 || g.shade_samples > kMaxEllipseSamples || g.shade_samples % 2)
                    throw std::invalid_argument("shade_samples must be even, in [2, " +
                                                std::to_string(kMaxEllipseSamples) + "]");
                if (g.shadow_lod < -1) throw std::invalid_argument("shadow_lod must be -1 (off) or >= 0");
                if (!(g.lod >= 0) || !std::isfinite(g.lod)) throw std::invalid_argument("lod must be finite and >= 0");
                if (g.spp < 1) throw std::invalid_argument("spp must be >= 1");
                if (!(g.refine >= 0) || !std::isfinite(g.refine))
                    throw std::invalid_argument("refine must be finite and >= 0");
                s->settings = g;
                if (lights.shape(0) > size_t(kMaxLights))
                    throw std::invalid_argument("at most " + std::to_string(kMaxLights) + " lights");
                check_rows(mesh_tris.shape(0), mesh_material.shape(0), "mesh_material");
                check_children(node_child.data(), nn, "");
                for (size_t i = 0; i < nt; ++i)
                    if (texel_root.data()[i] < 0 || size_t(texel_root.data()[i]) >= nn)
                        throw std::invalid_argument("texel_root[" + std::to_string(i) + "] is out of range");
                for (size_t i = 0; i < nc; ++i) {
                    Cell c;
                    int kind = cell_kind.data()[i];
                    if (param_count(Kind(kind)) < 0) throw std::invalid_argument("cell_kind: unknown kind");
                    if (!c.T.init(Kind(kind), cell_params.data() + i * kMaxParams))
                        throw std::invalid_argument("cell " + std::to_string(i) +
                                                    (Kind(kind) == Kind::Prism
                                                         ? ": flat or mirrored UV triangle, or a singular placement"
                                                         : ": singular placement"));
                    c.texel = cell_texel.data()[i];
                    if (c.texel < 0 || size_t(c.texel) >= nt)
                        throw std::invalid_argument("cell_texel[" + std::to_string(i) + "] is out of range");
                    if (g.mode == RayMode::Straight && c.T.kind != Kind::Affine)
                        throw std::invalid_argument("straight rays need affine cells; cell " + std::to_string(i) +
                                                    " is not affine");
                    c.kappa = cell_material.data()[3 * i];
                    c.specular = cell_material.data()[3 * i + 1];
                    c.shininess = cell_material.data()[3 * i + 2];
                    for (int f = 0; f < 6; ++f) {
                        int32_t nbr = cell_neighbor.data()[6 * i + f];
                        if (nbr < -1 || nbr >= int32_t(nc) || nbr == int32_t(i))
                            throw std::invalid_argument("cell_neighbor[" + std::to_string(i) + "] is out of range");
                        c.neighbor[f] = nbr;
                    }
                    s->cells.push_back(c);
                }
                s->node_child.assign(node_child.data(), node_child.data() + nn);
                s->node_record.resize(nn);
                for (size_t i = 0; i < nn; ++i) {
                    NodeRecord &r = s->node_record[i];
                    r.density = node_density.data()[i];
                    std::copy_n(node_normal.data() + 3 * i, 3, r.normal);
                    std::copy_n(node_albedo.data() + 3 * i, 3, r.albedo);
                    std::copy_n(node_ellipsoid.data() + 6 * i, 6, r.ellipsoid);
                }
                for (size_t i = 0; i < nt; ++i) {
                    Octree o;
                    o.root = texel_root.data()[i];
                    s->texels.push_back(o);
                }
                const double *mt = mesh_tris.data();
                for (size_t i = 0; i < mesh_tris.shape(0); ++i)
                    s->mesh_tris.push_back({row(mt, 3 * i), row(mt, 3 * i + 1), row(mt, 3 * i + 2)});
                s->mesh_material.assign(mesh_material.data(), mesh_material.data() + 5 * mesh_material.shape(0));
                const double *l = lights.data();
                for (size_t i = 0; i < lights.shape(0); ++i)
                    s->lights.push_back({int32_t(l[7 * i]),
                                         {l[7 * i + 1], l[7 * i + 2], l[7 * i + 3]},
                                         {l[7 * i + 4], l[7 * i + 5], l[7 * i + 6]}});
                const double *c = camera.data();
                s->camera = {{c[0], c[1], c[2]}, {c[3], c[4], c[5]}, {c[6], c[7], c[8]}, {c[9], c[10], c[11]}, c[12]};
                s->ambient = {shading.data()[0], shading.data()[1], shading.data()[2]};
                s->background = {shading.data()[3], shading.data()[4], shading.data()[5]};
                nb::gil_scoped_release release;
                s->finalize();
            },
            "cell_kind"_a.noconvert(), "cell_params"_a.noconvert(), "cell_texel"_a.noconvert(),
            "cell_material"_a.noconvert(), "cell_neighbor"_a.noconvert(), "node_child"_a.noconvert(),
            "node_density"_a.noconvert(), "node_normal"_a.noconvert(), "node_albedo"_a.noconvert(),
            "node_ellipsoid"_a.noconvert(), "texel_root"_a.noconvert(), "mesh_tris"_a.noconvert(),
            "mesh_material"_a.noconvert(), "lights"_a.noconvert(), "camera"_a.noconvert(), "shading"_a.noconvert(),
            "settings"_a)
        .def_prop_ro("n_cells", [](const Scene &s) { return s.cells.size(); })
        .def_prop_ro("n_boundary_prims", [](const Scene &s) { return s.boundary_prims.size(); });

    m.def(
        "column_coverage",
        [](Arr<double, -1, 3> V, Arr<int64_t, -1, 3> F, int n, int s, int threads, Out<float, -1, -1, -1> cov,
           Out<int32_t, -1, -1> open) {
            if (n < 1 || s < 1) throw std::invalid_argument("column_coverage: n and s must be positive");
            if (cov.shape(0) != size_t(n) || cov.shape(1) != size_t(n) || cov.shape(2) != size_t(n) ||
                open.shape(0) != size_t(n) || open.shape(1) != size_t(n))
                throw std::invalid_argument("column_coverage: cov must be (n, n, n) and open (n, n)");
            const int64_t nv = int64_t(V.shape(0)), nf = int64_t(F.shape(0));
            const int64_t *f = F.data();
            for (int64_t i = 0; i < 3 * nf; ++i)
                if (f[i] < 0 || f[i] >= nv) throw std::invalid_argument("column_coverage: face index out of range");
            const double *v = V.data();
            float *c = cov.data();
            int32_t *o = open.data();
            nb::gil_scoped_release release;
            column_coverage(v, nv, f, nf, n, s, threads, c, o);
        },
        "V"_a.noconvert(), "F"_a.noconvert(), "n"_a, "s"_a, "threads"_a, "cov"_a.noconvert(), "open"_a.noconvert());

    m.def(
        "render_rows",
        [](const Scene &s, int y0, int y1, int threads, Out<float, -1, -1, 4> rgba, Out<float, -1, -1, kAovs> aov) {
            int h = int(rgba.shape(0)), w = int(rgba.shape(1));
            if (aov.shape(0) != rgba.shape(0) || aov.shape(1) != rgba.shape(1))
                throw std::invalid_argument("render_rows: rgba and aov shapes differ");
            if (y0 < 0 || y1 > h || y0 > y1) throw std::invalid_argument("render_rows: bad row range");
            float *p = rgba.data(), *a = aov.data();
            std::shared_ptr<const ShadowCache> cache = s.shadow_cache;  // taken under the GIL
            nb::gil_scoped_release release;
            // Not built by build_shadows: one for this call (a caller rendering bands builds it first).
            if (uses_shadow_cache(s) && !cache) cache = build_shadow_cache(s, std::max(threads, 1), int64_t(w) * h);
            render_rows(s, w, h, y0, y1, threads, p, a, cache.get());
        },
        "scene"_a, "y0"_a, "y1"_a, "threads"_a, "rgba"_a.noconvert(), "aov"_a.noconvert());

    m.def(
        "render_window",
        [](const Scene &s, int width, int height, int x0, int y0, int x1, int y1, int threads,
           Out<float, -1, -1, 4> rgba, Out<float, -1, -1, kAovs> aov) {
            if (width < 1 || height < 1) throw std::invalid_argument("render_window: the frame must have pixels");
            if (x0 < 0 || y0 < 0 || x1 > width || y1 > height || x0 >= x1 || y0 >= y1)
                throw std::invalid_argument("render_window: the window must be a non-empty part of the frame");
            if (rgba.shape(0) != size_t(y1 - y0) || rgba.shape(1) != size_t(x1 - x0) || aov.shape(0) != rgba.shape(0) ||
                aov.shape(1) != rgba.shape(1))
                throw std::invalid_argument("render_window: rgba and aov must be the window's size");
            float *p = rgba.data(), *a = aov.data();
            std::shared_ptr<const ShadowCache> cache = s.shadow_cache;  // taken under the GIL
            nb::gil_scoped_release release;
            // The frame's cache (built for width x height, as a whole-frame render builds it).
            if (uses_shadow_cache(s) && !cache)
                cache = build_shadow_cache(s, std::max(threads, 1), int64_t(width) * height);
            render_window(s, width, height, x0, y0, x1, y1, threads, p, a, cache.get());
        },
        "scene"_a, "width"_a, "height"_a, "x0"_a, "y0"_a, "x1"_a, "y1"_a, "threads"_a, "rgba"_a.noconvert(),
        "aov"_a.noconvert(),
        "Renders the window [x0, x1) x [y0, y1) of a width x height frame into window-sized buffers, "
        "each pixel as in the whole frame.");

    m.def(
        "build_shadows",
        [](Scene &s, int width, int height, int threads) {
            if (!uses_shadow_cache(s))
                throw std::invalid_argument("build_shadows: the scene's volume shadows read no cache "
                                            "(settings.shadow_lod >= 0 and shadow_mode Cache do)");
            if (threads < 1) throw std::invalid_argument("build_shadows: threads must be >= 1");
            if (width < 1 || height < 1) throw std::invalid_argument("build_shadows: the frame must have pixels");
            std::shared_ptr<const ShadowCache> c;
            {
                nb::gil_scoped_release release;
                c = build_shadow_cache(s, threads, int64_t(width) * height);
            }
            s.shadow_cache = c;  // under the GIL: a render_rows starting now takes one or the other
            nb::list maps;
            for (const ShadowMap &sm : c->maps) {
                nb::dict d;
                d["type"] = sm.type;
                d["level"] = sm.level;
                d["size"] = nb::make_tuple(sm.nu, sm.nv);
                d["spacing"] = sm.du;
                d["whole"] = sm.whole;
                d["knots"] = sm.t.size();
                maps.append(d);
            }
            nb::dict out;
            out["level"] = c->level;
            out["rays"] = c->rays;
            out["knots"] = c->knots;
            out["evals"] = c->evals;
            out["crossings"] = c->crossings;
            out["stuck"] = c->stuck;
            out["maps"] = maps;
            return out;
        },
        "scene"_a, "width"_a, "height"_a, "threads"_a,
        "Builds the scene's volume-shadow cache for a width x height frame (kept in the scene, "
        "replacing any), for every render_rows of it to read; returns its figures.");

    m.def(
        "shadow_transmittance",
        [](const Scene &s, Arr<double, -1, 3> P, int light, bool exact, Out<double, -1> T) {
            size_t n = P.shape(0);
            check_rows(n, T.shape(0), "shadow_transmittance T");
            if (light < 0 || size_t(light) >= s.lights.size())
                throw std::invalid_argument("shadow_transmittance: light is out of range");
            std::shared_ptr<const ShadowCache> cache = s.shadow_cache;
            if (!cache) throw std::invalid_argument("shadow_transmittance: no cache built (build_shadows)");
            const double *p = P.data();
            for (size_t i = 0; i < 3 * n; ++i)
                if (!std::isfinite(p[i])) throw std::invalid_argument("shadow_transmittance: points must be finite");
            double *out = T.data();
            nb::gil_scoped_release release;
            std::vector<BoundaryHit> scratch;
            const Light &l = s.lights[size_t(light)];
            for (size_t i = 0; i < n; ++i) {
                const Vec3 X = row(p, i);
                Vec3 L = l.type == 0 ? l.v : l.v - X;
                const double dist = l.type == 0 ? INFINITY : norm(L);
                L = normalize(L);
                Accum work;
                bool stuck = false;
                out[i] = exact ? shadow_transmittance(s, scratch, X, L, dist, work, cache->maps[size_t(light)].level)
                               : cached_transmittance(s, *cache, size_t(light), X, L, dist, 0, nullptr, stuck);
            }
        },
        "scene"_a, "points"_a.noconvert(), "light"_a, "exact"_a, "T"_a.noconvert(),
        "The transmittance from each point to a light as volume shadows find it, with no skip: the "
        "cache's read, or (exact) a shadow ray walked at the octree level of the light's map.");

    m.def(
        "visible_normals",
        [](Arr<double, 3, 3> Q, Arr<double, 3> d, int samples) {
            if (samples < 2 || samples > kMaxEllipseSamples || samples % 2)
                throw std::invalid_argument("samples must be even, in [2, " + std::to_string(kMaxEllipseSamples) + "]");
            Mat3 M;
            for (int r = 0; r < 3; ++r)
                for (int c = 0; c < 3; ++c) M.m[r][c] = Q.data()[3 * r + c];
            Vec3 N[kMaxEllipseSamples];
            int n =
                visible_normals(M, direction_arg(d.data(), "visible_normals", "d"), half_disc_pattern(samples / 2), N);
            std::vector<double> out;
            for (int k = 0; k < n; ++k) out.insert(out.end(), {N[k].x, N[k].y, N[k].z});
            return out;
        },
        "Q"_a.noconvert(), "d"_a.noconvert(), "samples"_a);

    m.def(
        "illumination_sggx",
        [](Arr<double, 3, 3> Q, Arr<double, 3> d, Arr<double, 3> L, double shininess) {
            Mat3 M;
            for (int r = 0; r < 3; ++r)
                for (int c = 0; c < 3; ++c) M.m[r][c] = Q.data()[3 * r + c];
            SggxView v;
            if (!sggx_view(M, direction_arg(d.data(), "illumination_sggx", "d"), v))
                throw std::invalid_argument("illumination_sggx: Q must be positive definite");
            double diffuse, specular;
            sggx_terms(v, direction_arg(L.data(), "illumination_sggx", "L"), shininess, diffuse, specular);
            return nb::make_tuple(diffuse, specular);
        },
        "Q"_a.noconvert(), "d"_a.noconvert(), "L"_a.noconvert(), "shininess"_a);

    m.def(
        "carlson",
        [](double x, double y, double z) {
            if (!(x > 0 && y > 0 && z > 0)) throw std::invalid_argument("carlson: arguments must be positive");
            return nb::make_tuple(carlson_rf(x, y, z), carlson_rd(x, y, z));
        },
        "x"_a, "y"_a, "z"_a);

    m.def(
        "sample_points",
        [](const Scene &s, Arr<double, -1, 3> P, int threads, double spacing, Out<float, -1> density,
           Out<float, -1, 3> albedo, Out<int32_t, -1> cell, Out<double, -1, 3> U) {
            size_t n = P.shape(0);
            if (density.shape(0) != n || albedo.shape(0) != n || cell.shape(0) != n || U.shape(0) != n)
                throw std::invalid_argument("sample_points: every output needs one row per point");
            const double *p = P.data();
            for (size_t i = 0; i < 3 * n; ++i)
                if (!std::isfinite(p[i])) throw std::invalid_argument("sample_points: points must be finite");
            float *d = density.data(), *a = albedo.data();
            int32_t *c = cell.data();
            double *u = U.data();
            if (!(spacing >= 0) || !std::isfinite(spacing))
                throw std::invalid_argument("sample_points: spacing must be finite and >= 0");
            nb::gil_scoped_release release;
            sample_points(s, p, n, threads, spacing, d, a, c, u);
        },
        "scene"_a, "points"_a.noconvert(), "threads"_a, "spacing"_a, "density"_a.noconvert(), "albedo"_a.noconvert(),
        "cell"_a.noconvert(), "U"_a.noconvert());

    m.def(
        "trace_ray",
        [](const Scene &s, Arr<double, 3> origin, Arr<double, 3> direction, int64_t max_record) {
            Vec3 O = row(origin.data(), 0), D = row(direction.data(), 0);
            for (int i = 0; i < 3; ++i)
                if (!std::isfinite(O[i]) || !std::isfinite(D[i]))
                    throw std::invalid_argument("trace_ray: origin and direction must be finite");
            if (!(norm(D) > 0)) throw std::invalid_argument("trace_ray: direction must be non-zero");
            if (max_record < 0) throw std::invalid_argument("trace_ray: max_record must be >= 0");
            std::vector<Crossing> rec;
            Accum a;
            {
                nb::gil_scoped_release release;
                a = trace_ray(s, O, D, &rec, size_t(max_record) + 1);  // one more: whether any was left out
            }
            const bool truncated = rec.size() > size_t(max_record);
            if (truncated) rec.pop_back();
            std::vector<double> t, U;
            std::vector<int32_t> cell, axis, evals;
            for (const Crossing &c : rec) {
                t.push_back(c.t);
                U.insert(U.end(), {c.U.x, c.U.y, c.U.z});
                cell.push_back(c.cell);
                axis.push_back(c.axis);
                evals.push_back(c.evals);
            }
            nb::dict out;
            out["t"] = t;
            out["U"] = U;
            out["cell"] = cell;
            out["axis"] = axis;
            out["evals"] = evals;
            out["rgb"] = nb::make_tuple(a.rgb.x, a.rgb.y, a.rgb.z);
            out["transmittance"] = a.T;
            out["total_evals"] = a.evals;
            out["total_crossings"] = a.crossings;
            out["fallbacks"] = a.fallbacks;
            out["truncated"] = truncated;
            out["stuck"] = a.stuck;
            return out;
        },
        "scene"_a, "origin"_a.noconvert(), "direction"_a.noconvert(), "max_record"_a = 1 << 16);

    // The octree descent of cpp/octree.h for many texel points (vtex.viz: the leaf of each ray
    // segment); ties on a split plane go up, as the walk's do for a ray with positive direction.
    m.def(
        "locate",
        [](Arr<int32_t, -1> node_child, int32_t root, Arr<double, -1, 3> U, int max_level, Out<int32_t, -1> node,
           Out<int32_t, -1> level, Out<double, -1, 3> lo) {
            size_t nn = node_child.shape(0), n = U.shape(0);
            check_rows(n, node.shape(0), "locate node");
            check_rows(n, level.shape(0), "locate level");
            check_rows(n, lo.shape(0), "locate lo");
            if (root < 0 || size_t(root) >= nn) throw std::invalid_argument("locate: root is out of range");
            if (max_level < 0) throw std::invalid_argument("locate: max_level must be >= 0");
            const int32_t *child = node_child.data();
            check_children(child, nn, "locate: ");
            const double *u = U.data();
            for (size_t i = 0; i < 3 * n; ++i)
                if (!std::isfinite(u[i])) throw std::invalid_argument("locate: points must be finite");
            Octree t;
            t.child = child;
            t.root = root;
            int32_t *nd = node.data(), *lv = level.data();
            double *l = lo.data();
            nb::gil_scoped_release release;
            for (size_t i = 0; i < n; ++i) {
                Node r = locate(t, row(u, i), {1, 1, 1}, max_level);
                nd[i] = r.index;
                lv[i] = r.level;
                put_row(l, i, r.lo);
            }
        },
        "node_child"_a.noconvert(), "root"_a, "U"_a.noconvert(), "max_level"_a, "node"_a.noconvert(),
        "level"_a.noconvert(), "lo"_a.noconvert());
    // The first rule of the .vtex format a texel's arrays break, 0 for none (cpp/texel_check.h;
    // vtex._vtexfile.texel_problem checks the shapes and dtypes first, and words the rule).
    m.def(
        "texel_check",
        [](int levels, Arr<int32_t, -1> child, Arr<int8_t, -1> level_of, Arr<float, -1> density,
           Arr<float, -1, 3> normal, Arr<float, -1, 3> albedo, Arr<float, -1, 6> sggx) {
            size_t m = child.shape(0);
            check_rows(m, level_of.shape(0), "texel_check level_of");
            check_rows(m, density.shape(0), "texel_check density");
            check_rows(m, normal.shape(0), "texel_check normal");
            check_rows(m, albedo.shape(0), "texel_check albedo");
            check_rows(m, sggx.shape(0), "texel_check sggx");
            if (m == 0) throw std::invalid_argument("texel_check: an octree has at least its root");
            TexelArrays a{
                m, levels, child.data(), level_of.data(), density.data(), normal.data(), albedo.data(), sggx.data()};
            nb::gil_scoped_release release;
            return int(texel_check(a));
        },
        "levels"_a, "child"_a.noconvert(), "level_of"_a.noconvert(), "density"_a.noconvert(), "normal"_a.noconvert(),
        "albedo"_a.noconvert(), "sggx"_a.noconvert());
    // The texel octree's bottom-up build (cpp/octree_build.h; vtex._octree.build checks the
    // fields and wraps the arrays).
    m.def(
        "octree_build",
        [](Arr<uint8_t, -1, -1, -1> cls, Arr<int64_t, -1> index, Arr<double, -1, 13> fields,
           Arr<double, 2, 13> constants, Arr<double, 6> isotropic, double tol, int threads, int64_t max_nodes) {
            size_t n = cls.shape(0);
            if (cls.shape(1) != n || cls.shape(2) != n)
                throw std::invalid_argument("octree_build: cls must be a cube (n, n, n)");
            check_rows(index.shape(0), fields.shape(0), "octree_build fields");
            OctreeInput in;
            in.cls = cls.data();
            in.n = int(n);
            in.index = index.data();
            in.m = int64_t(index.shape(0));
            in.fields = fields.data();
            in.constants = constants.data();
            in.isotropic = isotropic.data();
            in.tol = tol;
            in.threads = threads;
            OctreeNodes t;
            {
                nb::gil_scoped_release release;
                OctreeBuilder b(in);
                if (b.node_count() >= max_nodes)
                    throw std::invalid_argument("the octree would have " + std::to_string(b.node_count()) +
                                                " nodes, more than 32-bit indices hold; lower the resolution");
                t = b.emit();
            }
            size_t M = t.child.size();
            nb::dict out;
            out["child"] = owned_array(std::move(t.child), {M});
            out["density"] = owned_array(std::move(t.density), {M});
            out["normal"] = owned_array(std::move(t.normal), {M, 3});
            out["albedo"] = owned_array(std::move(t.albedo), {M, 3});
            out["sggx"] = owned_array(std::move(t.sggx), {M, 6});
            out["level_of"] = owned_array(std::move(t.level_of), {M});
            return out;
        },
        "cls"_a.noconvert(), "index"_a.noconvert(), "fields"_a.noconvert(), "constants"_a.noconvert(),
        "isotropic"_a.noconvert(), "tol"_a, "threads"_a = 1, "max_nodes"_a = int64_t(1) << 31);

    // The sparse finest level of a texel turned and rolled (vtex.library's variants): the class
    // grid, the listed voxels, their leaves and fields, and the albedo of the unlisted ones
    // (cpp/octree_build.h).
    m.def(
        "octree_variant_sparse",
        [](Arr<int32_t, -1> child, Arr<int8_t, -1> level_of, Arr<float, -1> density, Arr<float, -1, 3> albedo,
           Arr<float, -1, 6> sggx, Arr<bool, -1> no_normal, Arr<float, 6> iso, Arr<int32_t, 6> perm, Arr<float, 6> sign,
           int n, int q, int64_t du, int64_t dv) {
            size_t nn = child.shape(0);
            check_rows(nn, level_of.shape(0), "octree_variant_sparse level_of");
            check_rows(nn, density.shape(0), "octree_variant_sparse density");
            check_rows(nn, albedo.shape(0), "octree_variant_sparse albedo");
            check_rows(nn, sggx.shape(0), "octree_variant_sparse sggx");
            check_rows(nn, no_normal.shape(0), "octree_variant_sparse no_normal");
            if (nn < 1) throw std::invalid_argument("octree_variant_sparse: the octree has no root");
            if (n < 1 || n > 512 || (n & (n - 1)))
                throw std::invalid_argument("octree_variant_sparse: n must be a power of two up to 512");
            if (q < 0 || q > 3 || du < 0 || du >= n || dv < 0 || dv >= n)
                throw std::invalid_argument("octree_variant_sparse: q must be in 0..3 and du, dv in [0, n)");
            for (int j = 0; j < 6; ++j)
                if (perm.data()[j] < 0 || perm.data()[j] > 5)
                    throw std::invalid_argument("octree_variant_sparse: perm must index the 6 SGGX entries");
            check_children(child.data(), nn, "octree_variant_sparse: ");
            VariantSparse v;
            {
                nb::gil_scoped_release release;
                v = octree_variant_sparse(child.data(), level_of.data(), density.data(), albedo.data(), sggx.data(),
                                          reinterpret_cast<const uint8_t *>(no_normal.data()), int64_t(nn), iso.data(),
                                          perm.data(), sign.data(), n, q, du, dv);
            }
            size_t m = v.index.size(), s = size_t(n);
            std::vector<float> bg(v.bg, v.bg + 3);
            return nb::make_tuple(owned_array(std::move(v.cls), {s, s, s}), owned_array(std::move(v.index), {m}),
                                  owned_array(std::move(v.source), {m}), owned_array(std::move(v.fields), {m, 13}),
                                  owned_array(std::move(bg), {3}));
        },
        "child"_a.noconvert(), "level_of"_a.noconvert(), "density"_a.noconvert(), "albedo"_a.noconvert(),
        "sggx"_a.noconvert(), "no_normal"_a.noconvert(), "iso"_a.noconvert(), "perm"_a.noconvert(),
        "sign"_a.noconvert(), "n"_a, "q"_a, "du"_a, "dv"_a);
}

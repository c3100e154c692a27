#include "render.h"

#include <algorithm>
#include <atomic>
#include <cmath>

#include "lighting.h"
#include "parallel.h"
#include "reconstruct.h"
#include "shadowcache.h"
#include "walk.h"

namespace vtex {

namespace {

// The integrator's sink: lights each piece a walk shows (Phong over its normal, its ellipsoid's
// visible normals or their closed form, with J^-1 carrying them to scene space) and composites
// it front to back; the voxels' shadow rays are cast from here, or the cache read.
struct ShadingSink {
    static constexpr bool kShades = true;
    const ShadowCache *cache = nullptr;  // volume shadows read from it, when given
    bool stuck_read = false;  // a cache ray read was ended by a guard (counted once per walk)
    const Cell *cell = nullptr;
    const Segment *seg = nullptr;
    Mat3 J_inv1;  // J^-1 at the segment's end
    int node_level = 0;
    int leaf_level = 0;  // the node's level if a leaf, else (LOD stopped above the leaves) the texel's depth
    double ahead = 0;  // the opacity of the segment's pieces so far
    bool cast = false;  // a segment casts its shadow rays once: its pieces lie within a voxel
    Vec3 normals[kMaxEllipseSamples];  // the visible normals of one voxel
    double vis_ray[kMaxLights];  // per light: the last visibility computed along this ray
    bool have_vis = false;

    void begin(const Walk &w, const Cell &c, const Node &node, const Segment &s, const Mat3 &J_inv_end) {
        cell = &c;
        seg = &s;
        J_inv1 = J_inv_end;
        node_level = node.level;
        const Octree &tree = w.s.texels[c.texel];
        leaf_level = tree.child[node.index] < 0 ? node.level : tree.depth;
        ahead = 0;
        cast = false;
    }
    void end(const Walk &, double) {}

    // Lights and composites one piece of what the segment shows, `weight` its opacity
    // (within the segment, times its LOD level's weight); `ahead` sums those in front.
    void piece(Walk &w, const Piece &look, double weight) {
        if (!(weight > 0)) return;
        const Vec3 No = look.normal, albedo = look.albedo, d = -w.D;
        const double tm = seg->t0 + look.s * (seg->t1 - seg->t0);
        // J^-1 where the piece lies, between the segment's ends (a long segment through a
        // coarse leaf of a curved cell turns: its start's J would turn the normals wrong).
        Mat3 Ji;
        for (int r = 0; r < 3; ++r)
            for (int q = 0; q < 3; ++q) Ji.m[r][q] = (1 - look.s) * seg->J_inv.m[r][q] + look.s * J_inv1.m[r][q];
        // Auto: the voxel's normal where it has one, else its ellipsoid (fibres have no normal).
        const ShadeMode model = w.s.settings.shade != ShadeMode::Auto ? w.s.settings.shade
                                : dot(No, No) > 1e-12                 ? ShadeMode::Normal
                                                                      : ShadeMode::Ellipsoid;
        Vec3 c;
        int n_normals = 0;
        SggxView view;
        bool analytic = false;
        if (model != ShadeMode::Normal) {
            float e[6];
            for (int i = 0; i < 6; ++i) e[i] = float(look.ellipsoid[i]);
            Mat3 Qs = transpose(Ji) * symmetric(e) * Ji;
            if (model == ShadeMode::Sggx)
                analytic = sggx_view(Qs, d, view);
            else
                n_normals = visible_normals(Qs, d, w.s.pattern, normals);
        }
        Vec3 P = w.O + tm * w.D;
        const double *vis = nullptr;
        if (w.s.settings.shadow_lod >= 0 && cache) {
            // The cache read in place of the shadow rays below, once per segment and light, from
            // the same start (one shadow-level voxel towards the light). Reads cost little:
            // no reuse where the segment adds little to the pixel.
            if (!cast) {
                cast = true;
                // The shadow level of the voxel's leaf: the cache was walked at its own level,
                // whatever level LOD shades (with a cone's coarse voxel as the skip, fur_closeup
                // at lod 1 came out 12 % brighter than at lod 0; with the leaf's, 1.5 % darker;
                // the exact rays, which walk that coarse level, 4 % brighter).
                const int level = std::max(0, leaf_level - w.s.settings.shadow_lod);
                // A voxel with a normal is read on its tangent plane (no acne on tilted surfaces).
                const Vec3 Nsurf = dot(No, No) > 1e-12 ? normalize(transpose(Ji) * No) : Vec3{};
                const Vec3 *plane = dot(No, No) > 1e-12 ? &Nsurf : nullptr;
                bool stuck = false;
                for (size_t k = 0; k < w.s.lights.size(); ++k) {
                    double dist;
                    const Vec3 L = to_light(w.s.lights[k], P, dist);
                    // Where the map walked coarser, at least half its voxel: its node holding the
                    // voxel spreads the voxel's own matter over it (a whole voxel: the next's
                    // shadow would be missed; measured on fur, the two biases balance at a half).
                    const int at = std::min(level, cache->maps[k].level + 1);
                    double skip = std::min(std::ldexp(1.0, -at), 0.25) / std::max(norm(Ji * L), 1e-300);
                    vis_ray[k] =
                        skip >= dist ? 1.0 : cached_transmittance(w.s, *cache, k, P, L, dist, skip, plane, stuck);
                }
                if (stuck && !stuck_read) {
                    stuck_read = true;
                    ++w.acc.stuck;
                }
                have_vis = true;
            }
            vis = vis_ray;
        } else if (w.s.settings.shadow_lod >= 0) {
            // Curved shadow rays from the voxel, through every shell, at an octree level
            // shadow_lod coarser than the voxel's; where this segment adds little to the
            // pixel, or has cast them already, the last visibility of the ray is reused.
            if (!have_vis || (!cast && w.acc.T * weight > kShadowWeight)) {
                cast = true;
                int level = std::max(0, node_level - w.s.settings.shadow_lod);
                const int64_t evals0 = w.acc.evals, crossings0 = w.acc.crossings;
                for (size_t k = 0; k < w.s.lights.size(); ++k) {
                    double dist;
                    const Vec3 L = to_light(w.s.lights[k], P, dist);
                    // Start one shadow-level voxel towards the light: a voxel's own coarse
                    // node would otherwise shadow the surface it belongs to (acne).
                    // (At most a quarter texel: coarse trees and LOD would skip whole texels.)
                    double skip = std::min(std::ldexp(1.0, -level), 0.25) / std::max(norm(Ji * L), 1e-300);
                    // With LOD, the shadow ray also keeps the primary cone's radius at P.
                    vis_ray[k] = skip >= dist ? 1.0
                                              : shadow_transmittance(w.s, w.scratch, P + skip * L, L, dist - skip,
                                                                     w.acc, level, w.cone * tm);
                }
                have_vis = true;
                w.shadow_evals += w.acc.evals - evals0;
                w.shadow_crossings += w.acc.crossings - crossings0;
            }
            vis = vis_ray;
        }
        if (n_normals > 0 || analytic) {
            c = phong(w.s, w.scratch, P, normals, n_normals, analytic ? &view : nullptr, d, albedo, cell->specular,
                      cell->shininess, nullptr, vis);
        } else {
            Vec3 Ns = dot(No, No) > 1e-12 ? normalize(transpose(Ji) * No) : d;
            if (dot(Ns, d) < 0) Ns = -Ns;  // normals are undirected: face the viewer
            c = phong(w.s, w.scratch, P, &Ns, 1, nullptr, d, albedo, cell->specular, cell->shininess, nullptr, vis);
        }
        const double T = w.acc.T * (1 - ahead);  // in front of the piece
        w.acc.rgb = w.acc.rgb + (w.acc.T * weight) * c;
        ahead += weight;
        if (T > 0.5 && w.acc.T * (1 - ahead) <= 0.5) {  // half covered here: what the AOVs record
            w.acc.depth = tm;
            w.acc.position = P;
            w.acc.albedo = albedo;
            // The normal of the shading model Normal (the voxel's own by J^-T, else the view
            // direction), whatever the model: the one normal a denoiser's guide can take.
            Vec3 Ns = dot(No, No) > 1e-12 ? normalize(transpose(Ji) * No) : d;
            w.acc.normal = dot(Ns, d) < 0 ? -Ns : Ns;
        }
    }
};

// One primary ray; `cache`: the volume shadows' cache, when they read one (meshes read it too).
Accum trace(const Scene &s, Vec3 O, Vec3 D, std::vector<BoundaryHit> &scratch, std::vector<Crossing> *record,
            const ShadowCache *cache, double cone = 0, size_t max_record = 0) {
    Accum acc;
    int32_t prim = -1;
    double tmax = INFINITY;
    bool mesh = mesh_closest(s, O, D, 0, tmax, prim);
    Walk w{s, scratch, O, D, acc, record};
    w.cone = cone;
    w.max_record = max_record;
    ShadingSink sink;
    sink.cache = cache;
    march_cells(w, sink, 0, tmax);
    if (acc.T > 0 && mesh) {
        const Triangle &tri = s.mesh_tris[prim];
        const float *m = &s.mesh_material[5 * size_t(prim)];
        Vec3 N = normalize(cross(tri.b - tri.a, tri.c - tri.a)), P = O + tmax * D;
        if (dot(N, D) > 0) N = -N;
        if (acc.T > 0.5) {
            acc.depth = tmax;
            acc.position = P;
            acc.normal = N;
            acc.albedo = Vec3{m[0], m[1], m[2]};
        }
        P = P + (1e-7 * (s.extent + max_abs(P))) * N;  // lift off the surface before casting shadow rays
        Vec3 c = phong(s, scratch, P, &N, 1, nullptr, -D, Vec3{m[0], m[1], m[2]}, m[3], m[4], &acc, nullptr, cache);
        acc.rgb = acc.rgb + acc.T * c;
        acc.T = 0;
    }
    return acc;
}

}  // namespace

void sample_points(const Scene &s, const double *P, size_t n, int threads, double spacing, float *density,
                   float *albedo, int32_t *cell, double *U) {
    std::atomic<size_t> next{0};
    constexpr size_t kChunk = 4096;
    const bool trilinear = s.settings.interpolation == Interpolation::Trilinear;
    auto worker = [&]() {
        for (size_t start; (start = next.fetch_add(kChunk)) < n;)
            for (size_t i = start; i < std::min(n, start + kChunk); ++i) {
                Vec3 X{P[3 * i], P[3 * i + 1], P[3 * i + 2]}, Ui;
                int32_t found = -1;
                s.cell_bvh.walk(X, Vec3{1, 1, 1}, 0.0, 0.0, [&](int32_t ci) {
                    const Box &b = s.cell_boxes[ci];
                    for (int a = 0; a < 3; ++a)
                        if (X[a] < b.lo[a] || X[a] > b.hi[a]) return false;
                    const Deformation &T = s.cells[ci].T;
                    InverseResult r = inv_T(T, X, T.centre(), 1e-9, 30, 0.25, true);
                    if (!r.converged || !T.contains(r.U, 1e-9)) return false;
                    found = ci;
                    Ui = r.U;
                    return true;
                });
                cell[i] = found;
                float rho = 0, al[3] = {0, 0, 0};
                if (found >= 0) {
                    const Cell &c = s.cells[found];
                    const Octree &tree = s.texels[c.texel];
                    // The level whose voxel spans `spacing` in the scene (the cell's mean scale
                    // det(J)^(1/3)), between two levels linearly; the finest without a spacing.
                    double level = tree.depth;
                    if (spacing > 0) {
                        Mat3 J;
                        c.T.eval(Ui, nullptr, &J);
                        const double scale = std::cbrt(std::fabs(det(J)));
                        if (scale > 0) level = std::clamp(std::log2(scale / spacing), 0.0, double(tree.depth));
                    }
                    const int L0 = int(std::floor(level)), L1 = std::min(L0 + 1, tree.depth);
                    const double f = level - L0;
                    if (trilinear) {
                        Vec3 a0, a1;
                        const double r0 = sample_trilinear(tree, Ui, L0, a0);
                        const double r1 = f > 0 ? sample_trilinear(tree, Ui, L1, a1) : 0.0;
                        const double w0 = (1 - f) * r0, w1 = f * r1;
                        rho = float(w0 + w1);
                        if (w0 + w1 > 0)
                            for (int k = 0; k < 3; ++k) al[k] = float((w0 * a0[k] + w1 * a1[k]) / (w0 + w1));
                    } else {
                        const int L = f < 0.5 ? L0 : L1;  // the nearer level's voxel
                        const double scale = std::ldexp(1.0, L);
                        auto at = [&](int a) { return int64_t(std::clamp(std::floor(scale * Ui[a]), 0.0, scale - 1)); };
                        const int32_t v = spacing > 0 ? voxel_node(tree, L, at(0), at(1), at(2))
                                                      : locate_in(c.T, tree, Ui, Vec3{}).index;
                        const NodeRecord &node = tree.node[v];
                        rho = node.density;
                        for (int k = 0; k < 3; ++k) al[k] = node.albedo[k];
                    }
                } else {
                    Ui = Vec3{NAN, NAN, NAN};
                }
                density[i] = rho;
                for (int k = 0; k < 3; ++k) {
                    albedo[3 * i + k] = al[k];
                    U[3 * i + k] = Ui[k];
                }
            }
    };
    run_workers(threads, (long long)((n + kChunk - 1) / kChunk), worker);
}

Accum trace_ray(const Scene &scene, Vec3 O, Vec3 D, std::vector<Crossing> *record, size_t max_record) {
    std::vector<BoundaryHit> scratch;
    const ShadowCache *cache = uses_shadow_cache(scene) ? scene.shadow_cache.get() : nullptr;
    return trace(scene, O, normalize(D), scratch, record, cache, 0, max_record);
}

// A hash of (pixel, sample, seed) to [0, 1): jitter that does not depend on the thread.
inline double jitter(uint32_t x, uint32_t y, uint32_t k, uint32_t seed, uint32_t axis) {
    uint32_t h = x * 0x8da6b343u ^ y * 0xd8163841u ^ k * 0xcb1ab31fu ^ seed * 0x165667b1u ^ axis * 0x27d4eb2fu;
    h ^= h >> 16;
    h *= 0x7feb352du;
    h ^= h >> 15;
    h *= 0x846ca68bu;
    h ^= h >> 16;
    return (h >> 8) * (1.0 / 16777216.0);
}

namespace {

// What a pixel's samples add up to.
// rgb is over the background, colour the content's alone; the first sample (the centre's in
// adaptive refinement) gives depth, the first cell and what was hit at depth.
struct PixelSum {
    Vec3 rgb, colour, normal, position, albedo;
    double alpha = 0, evals = 0, crossings = 0, depth = INFINITY, first = -1, stuck = 0;
    int samples = 0;

    void take_first(const PixelSum &o) {
        depth = o.depth;
        first = o.first;
        normal = o.normal;
        position = o.position;
        albedo = o.albedo;
    }
    void write(size_t p, float *rgba, float *aov) const {
        const double inv = 1.0 / samples;
        rgba[4 * p + 0] = float(inv * rgb.x);
        rgba[4 * p + 1] = float(inv * rgb.y);
        rgba[4 * p + 2] = float(inv * rgb.z);
        rgba[4 * p + 3] = float(inv * alpha);
        float *out = aov + kAovs * p;
        out[0] = float(depth);
        out[1] = float(evals);
        out[2] = float(crossings);
        out[3] = float(first);
        out[4] = float(stuck);
        for (int i = 0; i < 3; ++i) {
            out[kAovColour + i] = float(inv * colour[i]);
            out[kAovNormal + i] = float(normal[i]);
            out[kAovPosition + i] = float(position[i]);
            out[kAovAlbedo + i] = float(albedo[i]);
        }
    }
};

// Traces pixel (x, y) with k x k samples: the pixel's centre when k = 1, else stratified and
// jittered by a hash of the pixel, the sample and the seed. Row 0 is the top. Each ray's cone
// is half a sample wide (lod times half a pixel over k, per unit of distance).
PixelSum trace_pixel(const Scene &s, const ShadowCache *cache, int width, int height, int x, int y, int k,
                     std::vector<BoundaryHit> &scratch) {
    const Camera &cam = s.camera;
    const double aspect = double(width) / height, cone = s.settings.lod * cam.tan_half_fov / height / k;
    PixelSum sum;
    for (int j = 0; j < k; ++j)
        for (int i = 0; i < k; ++i) {
            double ox = k == 1 ? 0.5 : (i + jitter(x, y, j * k + i, s.settings.seed, 0)) / k;
            double oy = k == 1 ? 0.5 : (j + jitter(x, y, j * k + i, s.settings.seed, 1)) / k;
            double sx = (2 * (x + ox) / width - 1) * cam.tan_half_fov * aspect;
            double sy = (1 - 2 * (y + oy) / height) * cam.tan_half_fov;
            Vec3 D = normalize(cam.forward + sx * cam.right + sy * cam.up);
            Accum a = trace(s, cam.eye, D, scratch, nullptr, cache, cone);
            sum.rgb = sum.rgb + a.rgb + a.T * s.background;
            sum.colour = sum.colour + a.rgb;
            sum.alpha += 1 - a.T;
            sum.evals += a.evals;
            sum.crossings += a.crossings;
            sum.stuck += a.stuck;
            if (i == 0 && j == 0) {
                sum.depth = a.depth;
                sum.first = a.first_cell;
                sum.normal = a.normal;
                sum.position = a.position;
                sum.albedo = a.albedo;
            }
        }
    sum.samples = k * k;
    return sum;
}

// Runs pixel(x, y) over the window [x0, x1) x [y0, y1) on `threads` workers, 16 x 16 tiles.
template <class F> void over_tiles(int x0, int y0, int x1, int y1, int threads, F &&pixel) {
    constexpr int kTile = 16;
    const int tiles_x = (x1 - x0 + kTile - 1) / kTile, tiles_y = (y1 - y0 + kTile - 1) / kTile;
    std::atomic<int> next{0};
    run_workers(threads, (long long)tiles_x * tiles_y, [&]() {
        std::vector<BoundaryHit> scratch;
        for (int tile; (tile = next.fetch_add(1)) < tiles_x * tiles_y;) {
            const int tx = tile % tiles_x, ty = tile / tiles_x;
            for (int y = y0 + ty * kTile; y < std::min(y1, y0 + (ty + 1) * kTile); ++y)
                for (int x = x0 + tx * kTile; x < std::min(x1, x0 + (tx + 1) * kTile); ++x) pixel(x, y, scratch);
        }
    });
}

}  // namespace

void render_window(const Scene &s, int width, int height, int x0, int y0, int x1, int y1, int threads, float *rgba,
                   float *aov, const ShadowCache *shadows) {
    const ShadowCache *cache = uses_shadow_cache(s) ? shadows : nullptr;
    const int k = std::max(1, int(std::lround(std::sqrt(double(s.settings.spp)))));  // k x k strata
    const int w = x1 - x0;  // the window's buffers: pixel (x, y) of the frame at (y - y0) * w + x - x0
    auto at = [&](int x, int y) { return size_t(y - y0) * w + (x - x0); };
    if (s.settings.refine <= 0 || k == 1) {  // every pixel gets its k x k samples
        over_tiles(x0, y0, x1, y1, threads, [&](int x, int y, std::vector<BoundaryHit> &scratch) {
            trace_pixel(s, cache, width, height, x, y, k, scratch).write(at(x, y), rgba, aov);
        });
        return;
    }
    // Adaptive: one sample at each pixel's centre, over the window and a pixel more on each side
    // inside the frame (so that a window decides as the whole frame does); then k x k samples
    // where a pixel differs from one of its four neighbours by more than `refine` in a channel.
    const int xa = std::max(0, x0 - 1), xb = std::min(width, x1 + 1);
    const int ya = std::max(0, y0 - 1), yb = std::min(height, y1 + 1);
    std::vector<PixelSum> first(size_t(yb - ya) * (xb - xa));
    auto centre = [&](int x, int y) -> PixelSum & { return first[size_t(y - ya) * (xb - xa) + (x - xa)]; };
    over_tiles(xa, ya, xb, yb, threads, [&](int x, int y, std::vector<BoundaryHit> &scratch) {
        centre(x, y) = trace_pixel(s, cache, width, height, x, y, 1, scratch);
    });
    const double refine = s.settings.refine;
    auto differs = [&](const PixelSum &a, int x, int y) {
        if (x < xa || x >= xb || y < ya || y >= yb) return false;
        const PixelSum &b = centre(x, y);
        return std::fabs(a.rgb.x - b.rgb.x) > refine || std::fabs(a.rgb.y - b.rgb.y) > refine ||
               std::fabs(a.rgb.z - b.rgb.z) > refine || std::fabs(a.alpha - b.alpha) > refine;
    };
    over_tiles(x0, y0, x1, y1, threads, [&](int x, int y, std::vector<BoundaryHit> &scratch) {
        const PixelSum &c = centre(x, y);
        PixelSum out = c;
        if (differs(c, x - 1, y) || differs(c, x + 1, y) || differs(c, x, y - 1) || differs(c, x, y + 1)) {
            out = trace_pixel(s, cache, width, height, x, y, k, scratch);
            out.evals += c.evals;  // the work of the centre's sample counts too
            out.crossings += c.crossings;
            out.stuck += c.stuck;
            out.take_first(c);
        }
        out.write(at(x, y), rgba, aov);
    });
}

void render_rows(const Scene &s, int width, int height, int y0, int y1, int threads, float *rgba, float *aov,
                 const ShadowCache *shadows) {
    // Full rows are contiguous in the frame's buffers: the window of those rows starts at row y0.
    render_window(s, width, height, 0, y0, width, y1, threads, rgba + size_t(y0) * width * 4,
                  aov + size_t(y0) * width * kAovs, shadows);
}

}  // namespace vtex

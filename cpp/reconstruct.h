// Trilinear reconstruction of a texel between its voxel centres, and the optical depth of a
// chord through it. Piecewise-constant voxels show as facets once a voxel covers more than a
// pixel; reading the fields trilinearly from the centres, as VTK and Mitsuba read grids,
// removes them.
//
// The grid of octree level L has its voxel (i, j, k) centred at ((i, j, k) + 1/2) / 2^L; its
// value is the node of level L holding it, or the coarser leaf that does (a leaf stands for
// every voxel below it). Between eight centres (a dual cell) every field is trilinear, so along
// a straight chord the extinction is a cubic in the chord's parameter and Simpson's rule
// integrates it exactly: a chord is cut where it crosses the planes of the centres and each
// piece is integrated in closed form.
#pragma once
#include <algorithm>
#include <atomic>
#include <thread>
#include <type_traits>
#include <vector>
#include <cmath>
#include <cstdint>
#include "octree.h"
#include "parallel.h"
#include "shading.h"

namespace vtex {

// Index x of the level's grid folded into it: wrapped (2^level is a power of two, so a mask
// wraps negative indices too) or clamped.
inline int64_t fold_index(int64_t x, int level, bool wrap) {
    const int64_t n = int64_t(1) << level;
    return wrap ? x & (n - 1) : std::clamp<int64_t>(x, 0, n - 1);
}

// The node holding voxel (i, j, k) of level `level` (indices wrap in u, v: texel space is
// periodic across a shell, as a prism reads it and as tiles are authored; in w they are
// clamped to the texel).
// and are clamped to the texel otherwise and always in w).
inline int32_t voxel_node(const Octree &t, int level, int64_t i, int64_t j, int64_t k) {
    i = fold_index(i, level, true);
    j = fold_index(j, level, true);
    k = fold_index(k, level, false);
    int32_t node = t.root;
    for (int l = 0; l < level && t.child[node] >= 0; ++l) {
        const int shift = level - l - 1;
        node = t.child[node] + int((i >> shift) & 1) + 2 * int((j >> shift) & 1) + 4 * int((k >> shift) & 1);
    }
    return node;
}

// Whether a voxel of level L in the index box [b0, b1] (inclusive) holds density, below node
// `node` of level m at coordinates c (inner nodes hold filtered densities: 0 only when every
// voxel below is empty).
inline bool any_density(const Octree &t, int32_t node, int m, const int64_t c[3], int L, const int64_t b0[3],
                        const int64_t b1[3]) {
    if (!(t.node[node].density > 0)) return false;
    if (t.child[node] < 0 || m >= L) return true;
    for (int q = 0; q < 8; ++q) {
        int64_t cc[3];
        bool overlaps = true;
        for (int a = 0; a < 3 && overlaps; ++a) {
            cc[a] = 2 * c[a] + ((q >> a) & 1);
            const int shift = L - m - 1;
            overlaps = (cc[a] << shift) <= b1[a] && (((cc[a] + 1) << shift) - 1) >= b0[a];
        }
        if (overlaps && any_density(t, t.child[node] + q, m + 1, cc, L, b0, b1)) return true;
    }
    return false;
}

// Octree::near for every node of the tree: for each neighbour of the node's level (wrapped in u,
// v; reads are clamped in w, so never ask for one beyond the texel there), whether it holds
// density at all, and in its finest voxels next to the node.
inline void near_masks(const Octree &t, std::vector<uint64_t> &near) {
    struct Place {
        int32_t node;
        int level;
        int64_t c[3];
    };
    std::vector<Place> places, stack{{t.root, 0, {0, 0, 0}}};
    while (!stack.empty()) {
        Place p = stack.back();
        stack.pop_back();
        places.push_back(p);
        if (t.child[p.node] >= 0)
            for (int q = 0; q < 8; ++q)
                stack.push_back({t.child[p.node] + q,
                                 p.level + 1,
                                 {2 * p.c[0] + (q & 1), 2 * p.c[1] + ((q >> 1) & 1), 2 * p.c[2] + ((q >> 2) & 1)}});
    }
    const int L = t.depth;
    auto worker_range = [&](size_t from, size_t to) {
        for (size_t q = from; q < to; ++q) {
            const Place &p = places[q];
            const int64_t n = int64_t(1) << p.level, span = int64_t(1) << (L - p.level);
            uint64_t bits = 0;
            for (int d = 0; d < 27; ++d) {
                const int off[3] = {d % 3 - 1, (d / 3) % 3 - 1, d / 9 - 1};
                int64_t c[3], b0[3], b1[3];
                bool outside = false;
                for (int a = 0; a < 3; ++a) {
                    c[a] = p.c[a] + off[a];
                    if (a == 2 && (c[a] < 0 || c[a] >= n)) outside = true;
                    c[a] &= n - 1;  // wrapped in u, v
                    // The finest voxels of the neighbour next to the node (its whole extent along a
                    // shared axis, its last or first row across one).
                    b0[a] = off[a] < 0 ? ((c[a] + 1) * span - 1) : c[a] * span;
                    b1[a] = off[a] > 0 ? (c[a] * span) : ((c[a] + 1) * span - 1);
                }
                if (outside) continue;
                // The neighbour: the node of that level there, or the coarser leaf holding it.
                int32_t node = t.root;
                int m = 0;
                int64_t cm[3] = {0, 0, 0};
                for (; m < p.level && t.child[node] >= 0; ++m) {
                    const int shift = p.level - m - 1;
                    int q8 = 0;
                    for (int a = 0; a < 3; ++a) {
                        const int64_t bit = (c[a] >> shift) & 1;
                        cm[a] = 2 * cm[a] + bit;
                        q8 |= int(bit) << a;
                    }
                    node = t.child[node] + q8;
                }
                if (!(t.node[node].density > 0)) continue;
                bits |= uint64_t(1) << d;
                if (any_density(t, node, m, cm, L, b0, b1)) bits |= uint64_t(1) << (32 + d);
            }
            near[p.node] = bits;
        }
    };
    std::atomic<size_t> next{0};
    constexpr size_t kChunk = 1024;
    run_workers(int(std::max(1u, std::thread::hardware_concurrency())),
                (long long)((places.size() + kChunk - 1) / kChunk), [&]() {
                    for (size_t start; (start = next.fetch_add(kChunk)) < places.size();)
                        worker_range(start, std::min(places.size(), start + kChunk));
                });
}

// The neighbours of `node` to read on the grid of level L (Octree::near).
inline uint32_t near_mask(const Octree &t, int32_t node, int L) {
    const uint64_t b = t.near[node];
    return uint32_t(L >= t.depth ? b >> 32 : b & 0x7ffffffu);
}

// A thread's memo of voxel_node over one walk through one cell (a stamp per visit tells its
// entries from older ones): neighbouring pieces and steps read mostly the same corners, and a
// lookup is a chain of dependent loads from the root.
struct VoxelMemo {
    static constexpr int kSize = 1024;
    uint64_t key[kSize] = {};  // 0: empty (stamps start at 1)
    int32_t node[kSize] = {};
    uint64_t last_stamp = 0;

    uint64_t new_stamp() {
        if (++last_stamp >= (uint64_t(1) << 30)) {  // the stamp's bits ran out: forget everything
            std::fill(key, key + kSize, 0);
            last_stamp = 1;
        }
        return last_stamp;
    }
    static VoxelMemo &of_thread() {
        thread_local VoxelMemo memo;
        return memo;
    }
    // voxel_node through the memo (texels are at most 512 voxels a side: 10 bits an index).
    int32_t find(uint64_t stamp, const Octree &t, int level, int64_t i, int64_t j, int64_t k) {
        i = fold_index(i, level, true);
        j = fold_index(j, level, true);
        k = fold_index(k, level, false);
        if (level > 10) return voxel_node(t, level, i, j, k);
        const uint64_t kk = stamp << 34 | uint64_t(level) << 30 | uint64_t(i) << 20 | uint64_t(j) << 10 | uint64_t(k);
        const size_t slot = size_t((kk * 0x9E3779B97F4A7C15ull) >> 54) & (kSize - 1);
        if (key[slot] != kk) {
            key[slot] = kk;
            node[slot] = voxel_node(t, level, i, j, k);
        }
        return node[slot];
    }
};

// What a piece of a chord shows: the normal, albedo and ellipsoid there (density-weighted
// means of its eight corners), the piece's middle s along the chord and the opacity it adds
// to the chord (front to back within it); s0, s1: where it begins and ends along the chord
// (NaN where unknown).
struct Piece {
    double s = 0, alpha = 0;
    double s0 = NAN, s1 = NAN;
    Vec3 normal, albedo;
    double ellipsoid[6] = {0, 0, 0, 0, 0, 0};
};

// How a voxel's extinction depends on the chord's direction dU (texel space): isotropic
// (|dU|), by its ellipsoid (sqrt(dU^T P dU)), or by its ellipsoid only where it has no normal.
enum class Extinction { Isotropic, Ellipsoid, Auto };

inline double voxel_extinction(const Octree &t, int32_t v, Vec3 dU, double length, Extinction mode) {
    const NodeRecord &r = t.node[v];
    const float *n = r.normal;
    if (mode == Extinction::Isotropic || (mode == Extinction::Auto && n[0] * n[0] + n[1] * n[1] + n[2] * n[2] > 1e-12f))
        return r.density * length;
    return r.density * std::sqrt(std::max(dot(dU, symmetric(r.ellipsoid) * dU), 0.0));
}

// Optical depth over kappa along the chord U0 + s dU, s in [0, s_end], inside node `n`,
// reconstructed on the grid of level L >= n.level; the chord is in the node's coordinates (a
// prism's tile offset included: indices then wrap). With `shade`, each piece that adds opacity
// is handed to shade(const Piece &), front to back (the renderer lights and composites it).
template <class Shade = std::nullptr_t>
double integrate_chord(const Octree &t, const Node &n, int L, Vec3 U0, Vec3 dU, double s_end, Extinction mode,
                       double kappa, VoxelMemo &memo, uint64_t stamp, Shade &&shade = nullptr) {
    constexpr bool shading = !std::is_same_v<std::decay_t<Shade>, std::nullptr_t>;
    if (!(s_end > 0)) return 0;
    const double scale = std::ldexp(1.0, L), length = norm(dU);
    // Dual-grid coordinates g = U 2^L - 1/2: dual cell c holds the centres c .. c + 1.
    Vec3 g0 = scale * U0 - Vec3{0.5, 0.5, 0.5}, dg = scale * dU;
    // The node's own voxels at level L; a dual cell whose eight corners are all among them is
    // the node's value throughout (the inside of a coarse leaf), read without a lookup.
    int64_t first[3], last[3];
    for (int a = 0; a < 3; ++a) {
        first[a] = int64_t(std::llround(n.lo[a] * scale));
        last[a] = int64_t(std::llround(n.hi[a] * scale)) - 1;
    }
    // The inside: g in [first, last] on every axis, where the dual cells' corners are all the
    // node's (empty for a node at level L).
    double in0 = 0, in1 = -1;
    if (n.level < L) {
        in0 = 0;
        in1 = s_end;
        for (int a = 0; a < 3 && in0 <= in1; ++a) {
            const double lo = double(first[a]), hi = double(last[a]);
            if (dg[a] == 0) {
                if (g0[a] < lo || g0[a] > hi) in1 = -1;
                continue;
            }
            double sa = (lo - g0[a]) / dg[a], sb = (hi - g0[a]) / dg[a];
            if (sa > sb) std::swap(sa, sb);
            in0 = std::max(in0, sa);
            in1 = std::min(in1, sb);
        }
    }
    double tau = 0, T = 1;  // optical depth so far, and the chord's own transmittance (for `shade`)
    const uint32_t near = near_mask(t, n.index, L);
    // One piece [sa, sb] inside dual cell c: Simpson on the trilinear extinction, and the
    // density-weighted fields at its middle.
    auto piece = [&](double sa, double sb, const int64_t c[3], bool inside) {
        if (!(sb > sa)) return;
        int32_t v[8];
        double e[8];
        bool any = false;
        for (int m = 0; m < 8; ++m) {
            // Which of the node's neighbours holds the corner (a clamped index, in the texel;
            // a wrapped one as it lies): an empty one holds only empty voxels, read as such.
            int64_t x[3] = {c[0] + (m & 1), c[1] + ((m >> 1) & 1), c[2] + ((m >> 2) & 1)};
            int bit = 0;
            for (int a = 0, stride = 1; a < 3; ++a, stride *= 3) {
                if (a == 2) x[a] = fold_index(x[a], L, false);
                bit += stride * (x[a] < first[a] ? 0 : x[a] > last[a] ? 2 : 1);
            }
            v[m] = -1;
            e[m] = 0;
            if (inside || bit == 13)
                v[m] = n.index;
            else if (near >> bit & 1)
                v[m] = memo.find(stamp, t, L, x[0], x[1], x[2]);
            if (v[m] >= 0 && t.node[v[m]].density > 0) {
                e[m] = voxel_extinction(t, v[m], dU, length, mode);
                any = true;
            }
        }
        if (!any) return;
        auto weights = [&](double s, double w[8]) {
            double f[3];
            for (int a = 0; a < 3; ++a) f[a] = std::clamp(g0[a] + s * dg[a] - double(c[a]), 0.0, 1.0);
            for (int m = 0; m < 8; ++m)
                w[m] = (m & 1 ? f[0] : 1 - f[0]) * (m & 2 ? f[1] : 1 - f[1]) * (m & 4 ? f[2] : 1 - f[2]);
        };
        auto at = [&](double s) {
            double w[8], sum = 0;
            weights(s, w);
            for (int m = 0; m < 8; ++m) sum += w[m] * e[m];
            return sum;
        };
        const double sm = 0.5 * (sa + sb);
        const double d = (sb - sa) / 6 * (at(sa) + 4 * at(sm) + at(sb));
        tau += d;
        if constexpr (shading) {
            Piece p;
            p.s = sm;
            p.s0 = sa;
            p.s1 = sb;
            p.alpha = T * (1 - std::exp(-kappa * d));
            T -= p.alpha;
            if (!(p.alpha > 0)) return;
            double w[8], total = 0;
            weights(sm, w);
            for (int m = 0; m < 8; ++m) total += w[m] *= v[m] >= 0 ? t.node[v[m]].density : 0.0f;
            if (!(total > 0))  // the middle is clear (density only where a corner's weight is 0 there)
                for (int m = 0; m < 8; ++m) total += w[m] = e[m] > 0 ? 1 : 0;
            for (int m = 0; m < 8; ++m) {
                if (w[m] == 0) continue;
                const NodeRecord &r = t.node[v[m]];
                const double q = w[m] / total;
                p.normal = p.normal + q * Vec3{r.normal[0], r.normal[1], r.normal[2]};
                p.albedo = p.albedo + q * Vec3{r.albedo[0], r.albedo[1], r.albedo[2]};
                for (int k = 0; k < 6; ++k) p.ellipsoid[k] += q * r.ellipsoid[k];
            }
            shade(p);
        }
    };
    // The chord's pieces by a 3D DDA over the dual cells between s0 and s1.
    auto walk = [&](double s0, double s1) {
        if (!(s1 > s0)) return;
        int64_t c[3];
        double next[3], step[3];
        const Vec3 g = g0 + s0 * dg;
        for (int a = 0; a < 3; ++a) {
            c[a] = int64_t(std::floor(g[a]));
            if (dg[a] < 0 && double(c[a]) == g[a]) --c[a];  // on a plane heading down: the cell below
            if (dg[a] == 0) {
                next[a] = INFINITY;
                step[a] = 0;
            } else {
                next[a] = (double(c[a] + (dg[a] > 0 ? 1 : 0)) - g0[a]) / dg[a];
                step[a] = 1 / std::fabs(dg[a]);
            }
        }
        double s = s0;
        for (int guard = 0; s < s1 && guard < 1 << 20; ++guard) {
            int a = next[0] <= next[1] && next[0] <= next[2] ? 0 : next[1] <= next[2] ? 1 : 2;
            const double e = std::min(next[a], s1);
            piece(s, e, c, false);
            s = std::max(s, e);
            c[a] += dg[a] > 0 ? 1 : -1;
            next[a] += step[a];
        }
    };
    if (in1 > in0) {  // before the inside, the inside (one value: no lookups), after it
        walk(0, in0);
        const int64_t c[3] = {first[0], first[1], first[2]};
        piece(in0, in1, c, true);
        walk(in1, s_end);
    } else {
        walk(0, s_end);
    }
    return tau;
}

// The density at U reconstructed on the grid of level L, and the density-weighted albedo there.
inline double sample_trilinear(const Octree &t, Vec3 U, int L, Vec3 &albedo) {
    const double scale = std::ldexp(1.0, L);
    int64_t c[3];
    double f[3];
    for (int a = 0; a < 3; ++a) {
        const double g = scale * U[a] - 0.5;
        c[a] = int64_t(std::floor(g));
        f[a] = g - double(c[a]);
    }
    double rho = 0;
    albedo = Vec3{};
    for (int m = 0; m < 8; ++m) {
        const int32_t v = voxel_node(t, L, c[0] + (m & 1), c[1] + ((m >> 1) & 1), c[2] + ((m >> 2) & 1));
        const double w =
            (m & 1 ? f[0] : 1 - f[0]) * (m & 2 ? f[1] : 1 - f[1]) * (m & 4 ? f[2] : 1 - f[2]) * t.node[v].density;
        const float *a = t.node[v].albedo;
        rho += w;
        albedo = albedo + w * Vec3{a[0], a[1], a[2]};
    }
    if (rho > 0) albedo = (1 / rho) * albedo;
    return rho;
}

}  // namespace vtex

#include "octree_build.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "parallel.h"

namespace vtex {

namespace {

// Statistics of a node (as in _octree.py): the sums of density, density x normal, density x
// albedo, albedo and density x SGGX; the largest density; the min and max of every field.
constexpr int kSums = 16, kDmax = 16, kFmin = 17, kFmax = 30, kStats = 43;

// Statistics of a node of `cells` voxels that all hold the fields f.
inline void voxel_stats(const double *f, double cells, double *s) {
    double d = f[0];
    s[0] = cells * d;
    for (int i = 0; i < 3; ++i) s[1 + i] = cells * (d * f[1 + i]);
    for (int i = 0; i < 3; ++i) s[4 + i] = cells * (d * f[4 + i]);
    for (int i = 0; i < 3; ++i) s[7 + i] = cells * f[4 + i];
    for (int i = 0; i < 6; ++i) s[10 + i] = cells * (d * f[7 + i]);
    s[kDmax] = d;
    for (int i = 0; i < kOctreeFields; ++i) s[kFmin + i] = s[kFmax + i] = f[i];
}

// Filtered values of a node from its statistics; returns whether it is a leaf.
inline bool node_values(const double *s, double cells, double tol, const double *iso, float *out) {
    double ds = s[0];
    bool has = ds > 0;
    double w = std::max(ds, 1e-300);
    out[0] = float(ds / cells);
    double nn = std::sqrt(s[1] * s[1] + s[2] * s[2] + s[3] * s[3]);
    for (int i = 0; i < 3; ++i) out[1 + i] = nn > 1e-12 ? float(s[1 + i] / nn) : 0.0f;
    for (int i = 0; i < 3; ++i) out[4 + i] = float(has ? s[4 + i] / w : s[7 + i] / cells);
    for (int i = 0; i < 6; ++i) out[7 + i] = float(has ? s[10 + i] / w : iso[i]);
    double spread = -std::numeric_limits<double>::infinity();
    for (int i = 0; i < kOctreeFields; ++i) spread = std::max(spread, s[kFmax + i] - s[kFmin + i]);
    return s[kDmax] == 0 || spread <= tol;
}

// The flat index of child `off` (x + 2y + 4z) of node p of a level of 2^k nodes a side.
inline int64_t child_flat(int64_t p, int k, int off) {
    int64_t mask = (int64_t(1) << k) - 1;
    int64_t x = p >> (2 * k), y = p >> k & mask, z = p & mask;
    return ((((2 * x + (off & 1)) << (k + 1)) + 2 * y + (off >> 1 & 1)) << (k + 1)) + 2 * z + (off >> 2 & 1);
}

// Runs body(i) for i in [0, n) on `threads` threads, in chunks taken from a shared counter.
template <class F> void parallel_for(int threads, int64_t n, F &&body) {
    const int64_t chunk = 4096;
    if (threads <= 1 || n < 2 * chunk) {  // small levels: starting threads would cost more
        for (int64_t i = 0; i < n; ++i) body(i);
        return;
    }
    std::atomic<int64_t> next{0};
    run_workers(threads, (n + chunk - 1) / chunk, [&] {
        for (int64_t c; (c = next.fetch_add(chunk)) < n;)
            for (int64_t i = c, e = std::min(n, c + chunk); i < e; ++i) body(i);
    });
}

}  // namespace

OctreeBuilder::OctreeBuilder(const OctreeInput &in) : in_(in) {
    const int64_t n = in.n;
    if (n < 1 || (n & (n - 1)) || n > (1 << 14)) throw std::invalid_argument("octree build: n must be a power of two");
    while ((int64_t(1) << L_) < n) ++L_;
    levels_.resize(L_ + 1);
    const int threads = std::max(1, in.threads);

    // Class pyramid: a parent is 0 or 1 when all its children are, else 2.
    for (int k = L_ - 1; k >= 0; --k) {
        int64_t r = int64_t(1) << k;
        const uint8_t *below = classes(k + 1);
        auto &cls = levels_[k].cls;
        cls.resize(size_t(r * r * r));
        parallel_for(threads, r * r, [&](int64_t xy) {
            int64_t x = xy / r, y = xy % r, R = 2 * r;
            const uint8_t *row[4];  // the four child rows (2x + ox, 2y + oy, .)
            for (int o = 0; o < 4; ++o) row[o] = below + ((2 * x + (o & 1)) * R + 2 * y + (o >> 1)) * R;
            for (int64_t z = 0; z < r; ++z) {
                uint8_t lo = 255, hi = 0;
                for (int o = 0; o < 4; ++o)
                    for (int oz = 0; oz < 2; ++oz) {
                        uint8_t c = row[o][2 * z + oz];
                        lo = std::min(lo, c);
                        hi = std::max(hi, c);
                    }
                cls[size_t(xy * r + z)] = lo == hi ? lo : 2;
            }
        });
    }

    // The mixed nodes of each level in Morton order, top-down: the mixed children of each mixed
    // node, in the order of their parents, then of their offsets.
    if (classes(0)[0] == 2) levels_[0].mixed.push_back(0);
    for (int k = 0; k < L_; ++k) {
        Level &lv = levels_[k];
        const uint8_t *below = classes(k + 1);
        auto &next = levels_[k + 1].mixed;
        lv.first_child.resize(lv.mixed.size() + 1);
        for (size_t i = 0; i < lv.mixed.size(); ++i) {
            lv.first_child[i] = int64_t(next.size());
            for (int off = 0; off < 8; ++off) {
                int64_t c = child_flat(lv.mixed[i], k, off);
                if (below[c] == 2) next.push_back(c);
            }
        }
        lv.first_child.back() = int64_t(next.size());
    }

    // The rows of the finest mixed voxels in `fields`: index is increasing, so each voxel is
    // searched for among the entries of its own (i, j) row.
    const auto &finest = levels_[L_].mixed;
    if (int64_t(finest.size()) != in.m)
        throw std::invalid_argument("octree build: index lists " + std::to_string(in.m) + " voxels, cls has " +
                                    std::to_string(finest.size()) + " of class 2");
    std::vector<int64_t> row_start(size_t(n * n + 1), 0);
    for (int64_t t = 0; t < in.m; ++t) {
        int64_t f = in.index[t];
        if (f < 0 || f >= n * n * n || (t && f <= in.index[t - 1]))
            throw std::invalid_argument("octree build: index must be increasing flat indices of the grid");
        ++row_start[size_t(f / n + 1)];
    }
    for (size_t i = 1; i < row_start.size(); ++i) row_start[i] += row_start[i - 1];

    // The row of each finest mixed voxel in `fields` (their statistics are made from it when
    // used, not stored: the finest level holds most mixed nodes).
    const double *iso = in.isotropic;
    {
        auto &rows = levels_[L_].row;
        rows.resize(finest.size());
        std::atomic<bool> missing{false};
        parallel_for(threads, int64_t(finest.size()), [&](int64_t i) {
            int64_t f = finest[size_t(i)], row = f / n;
            const int64_t *b = in.index + row_start[size_t(row)], *e = in.index + row_start[size_t(row + 1)];
            const int64_t *at = std::lower_bound(b, e, f);
            if (at == e || *at != f)
                missing = true;
            else
                rows[size_t(i)] = at - in.index;
        });
        if (missing) throw std::invalid_argument("octree build: index does not list the class-2 voxels of cls");
    }

    // Bottom-up: the statistics of the mixed nodes of each level from their children; only
    // their values are kept, the statistics of the level below dropped once used.
    Buffer<double> below_stats, stats;
    const int64_t *finest_row = levels_[L_].row.data();
    levels_[L_].value.resize(finest.size() * kOctreeFields);
    float *finest_value = levels_[L_].value.data();
    if (L_ == 0 && !finest.empty()) {  // a single voxel: no level above computes its values
        double s[kStats];
        voxel_stats(in.fields + finest_row[0] * kOctreeFields, 1.0, s);
        node_values(s, 1.0, in.tol, iso, finest_value);
    }
    for (int k = L_ - 1; k >= 0; --k) {
        Level &lv = levels_[k];
        const uint8_t *below = classes(k + 1);
        double cells_child = std::ldexp(1.0, 3 * (L_ - k - 1)), cells = 8 * cells_child;
        double const_stats[2][kStats];
        for (int c = 0; c < 2; ++c) voxel_stats(in.constants + c * kOctreeFields, cells_child, const_stats[c]);
        size_t count = lv.mixed.size();
        stats.resize(count * kStats);
        lv.value.resize(count * kOctreeFields);
        lv.leaf.resize(count);
        parallel_for(threads, int64_t(count), [&](int64_t i) {
            double acc[kStats];  // local, so that it stays in registers (children's stats may not alias it)
            for (int j = 0; j < kSums; ++j) acc[j] = 0;
            acc[kDmax] = -std::numeric_limits<double>::infinity();
            for (int j = 0; j < kOctreeFields; ++j) {
                acc[kFmin + j] = std::numeric_limits<double>::infinity();
                acc[kFmax + j] = -std::numeric_limits<double>::infinity();
            }
            int64_t ci = lv.first_child[size_t(i)];
            bool has_const[2] = {false, false};
            for (int off = 0; off < 8; ++off) {
                uint8_t kind = below[child_flat(lv.mixed[size_t(i)], k, off)];
                if (kind == 2 && k + 1 == L_) {  // a finest voxel: voxel_stats(f, 1) added in place
                    const double *f = in.fields + finest_row[size_t(ci)] * kOctreeFields;
                    double s[kStats];  // and its values, kept for emit() (so the row is read once)
                    voxel_stats(f, 1.0, s);
                    node_values(s, 1.0, in.tol, iso, &finest_value[size_t(ci++) * kOctreeFields]);
                    for (int j = 0; j < kSums; ++j) acc[j] += s[j];
                    acc[kDmax] = std::max(acc[kDmax], s[kDmax]);
                    for (int j = 0; j < kOctreeFields; ++j) {
                        acc[kFmin + j] = std::min(acc[kFmin + j], f[j]);
                        acc[kFmax + j] = std::max(acc[kFmax + j], f[j]);
                    }
                    continue;
                }
                if (kind < 2) {  // sums in child order; the min and max of a constant once
                    for (int j = 0; j < kSums; ++j) acc[j] += const_stats[kind][j];
                    has_const[kind] = true;
                    continue;
                }
                const double *ch = &below_stats[size_t(ci++) * kStats];
                for (int j = 0; j < kSums; ++j) acc[j] += ch[j];
                acc[kDmax] = std::max(acc[kDmax], ch[kDmax]);
                for (int j = 0; j < kOctreeFields; ++j) {
                    acc[kFmin + j] = std::min(acc[kFmin + j], ch[kFmin + j]);
                    acc[kFmax + j] = std::max(acc[kFmax + j], ch[kFmax + j]);
                }
            }
            for (int c = 0; c < 2; ++c)
                if (has_const[c]) {
                    const double *ch = const_stats[c];
                    acc[kDmax] = std::max(acc[kDmax], ch[kDmax]);
                    for (int j = 0; j < kOctreeFields; ++j) {
                        acc[kFmin + j] = std::min(acc[kFmin + j], ch[kFmin + j]);
                        acc[kFmax + j] = std::max(acc[kFmax + j], ch[kFmax + j]);
                    }
                }
            lv.leaf[size_t(i)] = node_values(acc, cells, in.tol, iso, &lv.value[size_t(i) * kOctreeFields]);
            std::copy(acc, acc + kStats, &stats[size_t(i) * kStats]);
        });
        std::swap(stats, below_stats);
    }

    // The values of homogeneous nodes, per level and class (always leaves).
    for (int k = 0; k <= L_; ++k) {
        double cells = std::ldexp(1.0, 3 * (L_ - k)), s[kStats];
        for (int c = 0; c < 2; ++c) {
            voxel_stats(in.constants + c * kOctreeFields, cells, s);
            node_values(s, cells, in.tol, iso, constant_value_[k][c]);
        }
    }

    // Count the nodes: 1 + 8 per inner node reached from the root.
    int64_t inner = 0;
    std::vector<uint8_t> reached(levels_[0].mixed.size(), 1), next;
    for (int k = 0; k < L_; ++k) {  // (the finest level's are all leaves)
        const Level &lv = levels_[k];
        next.assign(levels_[k + 1].mixed.size(), 0);
        for (size_t i = 0; i < lv.mixed.size(); ++i)
            if (reached[i] && !lv.leaf[i]) {
                ++inner;
                std::fill(next.begin() + lv.first_child[i], next.begin() + lv.first_child[i + 1], 1);
            }
        std::swap(reached, next);
    }
    nodes_ = 1 + 8 * inner;
}

OctreeNodes OctreeBuilder::emit() const {
    OctreeNodes out;
    size_t M = size_t(nodes_);
    out.child.resize(M);
    out.density.resize(M);
    out.normal.resize(3 * M);
    out.albedo.resize(3 * M);
    out.sggx.resize(6 * M);
    out.level_of.resize(M);
    struct Item {
        int64_t flat, mixed;  // mixed: the node's place in its level's mixed list, -1 if homogeneous
    };
    std::vector<Item> level{{0, levels_[0].mixed.empty() ? -1 : 0}}, next;
    level.reserve(M);
    next.reserve(M);
    int64_t start = 0;
    for (int k = 0; k <= L_ && !level.empty(); ++k) {
        const Level &lv = levels_[k];
        const uint8_t *cls = classes(k);
        int64_t inner = 0, after = start + int64_t(level.size());
        next.clear();
        for (size_t i = 0; i < level.size(); ++i) {
            size_t o = size_t(start) + i;
            const Item &it = level[i];
            uint8_t kind = cls[it.flat];
            const float *v = kind < 2 ? constant_value_[k][kind] : nullptr;
            bool leaf = kind < 2 || k == L_ || lv.leaf[size_t(it.mixed)];
            if (kind == 2) v = &lv.value[size_t(it.mixed) * kOctreeFields];
            out.density[o] = v[0];
            for (int j = 0; j < 3; ++j) out.normal[3 * o + j] = v[1 + j];
            for (int j = 0; j < 3; ++j) out.albedo[3 * o + j] = v[4 + j];
            for (int j = 0; j < 6; ++j) out.sggx[6 * o + j] = v[7 + j];
            out.level_of[o] = int8_t(k);
            if (leaf) {
                out.child[o] = -1;
                continue;
            }
            out.child[o] = int32_t(after + 8 * inner++);
            int64_t ci = lv.first_child[size_t(it.mixed)];
            const uint8_t *below = classes(k + 1);
            for (int off = 0; off < 8; ++off) {
                int64_t c = child_flat(it.flat, k, off);
                next.push_back({c, below[c] == 2 ? ci++ : -1});
            }
        }
        start = after;
        std::swap(level, next);
    }
    return out;
}

void octree_variant_voxels(const int32_t *child, const uint8_t *kind, int n, int q, int64_t du, int64_t dv,
                           uint8_t *cls, std::vector<int64_t> &index, std::vector<int32_t> &source) {
    int L = 0;
    while ((1 << L) < n) ++L;
    // Where voxel column (i, j) lands, and back.
    auto forward = [&](int64_t i, int64_t j, int64_t &fi, int64_t &fj) {
        for (int t = 0; t < q; ++t) {
            int64_t ti = n - 1 - j;
            j = i;
            i = ti;
        }
        fi = (i + du) % n;
        fj = (j + dv) % n;
    };
    auto back = [&](int64_t i, int64_t j, int64_t &bi, int64_t &bj) {
        i = (i - du + n) % n;
        j = (j - dv + n) % n;
        for (int t = 0; t < q; ++t) {
            int64_t ti = j;
            j = n - 1 - i;
            i = ti;
        }
        bi = i;
        bj = j;
    };
    // Every leaf's block of voxels, column by column along w.
    struct Item {
        int32_t node, level;
        int64_t x, y, z;
    };
    std::vector<Item> stack{{0, 0, 0, 0, 0}};
    while (!stack.empty()) {
        Item it = stack.back();
        stack.pop_back();
        if (child[it.node] >= 0 && it.level < L) {
            for (int off = 0; off < 8; ++off)
                stack.push_back({child[it.node] + off, it.level + 1, 2 * it.x + (off & 1), 2 * it.y + (off >> 1 & 1),
                                 2 * it.z + (off >> 2 & 1)});
            continue;
        }
        int64_t s = int64_t(n) >> it.level;
        for (int64_t a = 0; a < s; ++a)
            for (int64_t b = 0; b < s; ++b) {
                int64_t fi, fj;
                forward(it.x * s + a, it.y * s + b, fi, fj);
                std::fill_n(cls + (fi * n + fj) * n + it.z * s, s, kind[it.node]);
            }
    }
    // The voxels of kind 2 in C order, each traced back to its leaf.
    index.clear();
    source.clear();
    for (int64_t i = 0; i < n; ++i)
        for (int64_t j = 0; j < n; ++j) {
            const uint8_t *col = cls + (i * n + j) * n;
            int64_t bi = -1, bj = -1;
            for (int64_t k = 0; k < n; ++k) {
                if (col[k] != 2) continue;
                if (bi < 0) back(i, j, bi, bj);
                int32_t node = 0;
                for (int lv = 0; lv < L && child[node] >= 0; ++lv) {
                    int sh = L - 1 - lv;
                    node = child[node] + int32_t((bi >> sh & 1) + 2 * (bj >> sh & 1) + 4 * (k >> sh & 1));
                }
                index.push_back((i * n + j) * n + k);
                source.push_back(node);
            }
        }
}

VariantSparse octree_variant_sparse(const int32_t *child, const int8_t *level_of, const float *density,
                                    const float *albedo, const float *sggx, const uint8_t *no_normal, int64_t M,
                                    const float *iso, const int *perm, const float *sign, int n, int q, int64_t du,
                                    int64_t dv) {
    VariantSparse out;
    std::vector<uint8_t> kind(size_t(M), 2);
    int64_t best = 0;
    int best_level = 127;
    for (int64_t i = 0; i < M; ++i) {
        const float *S = sggx + 6 * i;
        bool plain = child[i] < 0 && no_normal[i] && (density[i] == 0 || density[i] == 1);
        for (int j = 0; j < 6 && plain; ++j) plain = S[j] == iso[j];
        kind[size_t(i)] = plain ? 3 : 2;  // 3: plain, of some albedo
        if (plain && level_of[i] < best_level) {
            best = i;
            best_level = level_of[i];
        }
    }
    for (int j = 0; j < 3; ++j) out.bg[j] = albedo[3 * best + j];
    for (int64_t i = 0; i < M; ++i)
        if (kind[size_t(i)] == 3) {
            const float *a = albedo + 3 * i;
            bool same = a[0] == out.bg[0] && a[1] == out.bg[1] && a[2] == out.bg[2];
            kind[size_t(i)] = same ? uint8_t(density[i] == 1) : 2;
        }
    out.cls.resize(size_t(n) * n * n);
    octree_variant_voxels(child, kind.data(), n, q, du, dv, out.cls.data(), out.index, out.source);
    size_t m = out.index.size();
    out.fields.resize(m * kOctreeFields);
    for (size_t t = 0; t < m; ++t) {
        int64_t i = out.source[t];
        double *f = &out.fields[t * kOctreeFields];
        f[0] = density[i];
        f[1] = f[2] = f[3] = 0;
        for (int j = 0; j < 3; ++j) f[4 + j] = albedo[3 * i + j];
        for (int j = 0; j < 6; ++j) f[7 + j] = double(sggx[6 * i + perm[j]] * sign[j]);
    }
    return out;
}

}  // namespace vtex

#include "bvh.h"

#include <algorithm>
#include <numeric>

namespace vtex {

namespace {

// Moller-Trumbore in double precision.
inline bool hit_triangle(const Triangle &T, Vec3 O, Vec3 D, double tmin, double tmax, double &t,
                         double &b1, double &b2) {
    Vec3 e1 = T.b - T.a, e2 = T.c - T.a, p = cross(D, e2);
    double det = dot(e1, p);
    if (std::fabs(det) < 1e-300) return false;
    double inv = 1 / det;
    Vec3 s = O - T.a;
    b1 = dot(s, p) * inv;
    if (b1 < 0 || b1 > 1) return false;
    Vec3 q = cross(s, e1);
    b2 = dot(D, q) * inv;
    if (b2 < 0 || b1 + b2 > 1) return false;
    t = dot(e2, q) * inv;
    return t > tmin && t < tmax;
}

inline bool hit_box(Vec3 lo, Vec3 hi, Vec3 O, Vec3 invD, double tmin, double tmax) {
    for (int a = 0; a < 3; ++a) {
        double t0 = (lo[a] - O[a]) * invD[a], t1 = (hi[a] - O[a]) * invD[a];
        if (t0 > t1) std::swap(t0, t1);
        tmin = std::max(tmin, t0);
        tmax = std::min(tmax, t1);
        if (tmin > tmax) return false;
    }
    return true;
}

}  // namespace

void Bvh::build(std::vector<Triangle> tris) {
    tris_.clear();
    nodes_.clear();
    order_.resize(tris.size());
    std::iota(order_.begin(), order_.end(), 0);
    if (tris.empty()) return;
    std::vector<Vec3> centre(tris.size());
    for (size_t i = 0; i < tris.size(); ++i)
        centre[i] = (1.0 / 3) * (tris[i].a + tris[i].b + tris[i].c);
    // Median split on the longest axis of the centroid bounds; leaves of up to 4 triangles.
    struct Job { int32_t node, first, count; };
    nodes_.push_back({});
    std::vector<Job> stack{{0, 0, int32_t(tris.size())}};
    while (!stack.empty()) {
        Job j = stack.back();
        stack.pop_back();
        Vec3 lo{INFINITY, INFINITY, INFINITY}, hi{-INFINITY, -INFINITY, -INFINITY};
        Vec3 clo = lo, chi = hi;
        for (int32_t i = j.first; i < j.first + j.count; ++i) {
            const Triangle &t = tris[order_[i]];
            for (Vec3 v : {t.a, t.b, t.c})
                for (int a = 0; a < 3; ++a) { lo[a] = std::min(lo[a], v[a]); hi[a] = std::max(hi[a], v[a]); }
            for (int a = 0; a < 3; ++a) {
                clo[a] = std::min(clo[a], centre[order_[i]][a]);
                chi[a] = std::max(chi[a], centre[order_[i]][a]);
            }
        }
        nodes_[j.node].lo = lo;
        nodes_[j.node].hi = hi;
        if (j.count <= 4) {
            nodes_[j.node].first = j.first;
            nodes_[j.node].count = j.count;
            continue;
        }
        Vec3 ext = chi - clo;
        int axis = ext.x > ext.y ? (ext.x > ext.z ? 0 : 2) : (ext.y > ext.z ? 1 : 2);
        int32_t mid = j.first + j.count / 2;
        std::nth_element(order_.begin() + j.first, order_.begin() + mid, order_.begin() + j.first + j.count,
                         [&](int32_t a, int32_t b) { return centre[a][axis] < centre[b][axis]; });
        int32_t left = int32_t(nodes_.size());
        nodes_.push_back({});
        nodes_.push_back({});
        nodes_[j.node].first = left;
        nodes_[j.node].count = 0;
        stack.push_back({left, j.first, mid - j.first});
        stack.push_back({left + 1, mid, j.first + j.count - mid});
    }
    tris_.resize(tris.size());
    for (size_t i = 0; i < tris.size(); ++i) tris_[i] = tris[order_[i]];
}

template <class F> void Bvh::walk(Vec3 O, Vec3 D, double tmin, double &tmax, F &&visit) const {
    if (nodes_.empty()) return;
    Vec3 invD{1 / D.x, 1 / D.y, 1 / D.z};
    int32_t stack[64];
    int sp = 0;
    stack[sp++] = 0;
    while (sp) {
        const BNode &n = nodes_[stack[--sp]];
        if (!hit_box(n.lo, n.hi, O, invD, tmin, tmax)) continue;
        if (n.count == 0) {
            stack[sp++] = n.first;
            stack[sp++] = n.first + 1;
            continue;
        }
        for (int32_t i = n.first; i < n.first + n.count; ++i) {
            double t, b1, b2;
            if (hit_triangle(tris_[i], O, D, tmin, tmax, t, b1, b2))
                if (visit(TriHit{t, i, b1, b2})) return;
        }
    }
}

bool Bvh::closest(Vec3 O, Vec3 D, double tmin, double tmax, TriHit &hit) const {
    bool found = false;
    walk(O, D, tmin, tmax, [&](const TriHit &h) {
        if (h.t < tmax) { hit = h; tmax = h.t; found = true; }
        return false;
    });
    return found;
}

bool Bvh::any(Vec3 O, Vec3 D, double tmin, double tmax) const {
    bool found = false;
    walk(O, D, tmin, tmax, [&](const TriHit &) { found = true; return true; });
    return found;
}

void Bvh::all(Vec3 O, Vec3 D, double tmin, double tmax, std::vector<TriHit> &hits) const {
    walk(O, D, tmin, tmax, [&](const TriHit &h) { hits.push_back(h); return false; });
}

}  // namespace vtex

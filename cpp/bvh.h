// A bounding volume hierarchy over boxes: the primitives are the caller's, and so is the
// ray-primitive test, passed to walk() as a callback. Used for opaque triangles and for the
// boundary patches of cells.
#pragma once
#include <algorithm>
#include <cstdint>
#include <vector>
#include "linalg.h"

namespace vtex {

struct Box {
    Vec3 lo{INFINITY, INFINITY, INFINITY}, hi{-INFINITY, -INFINITY, -INFINITY};
    void grow(Vec3 p) {
        for (int a = 0; a < 3; ++a) {
            lo[a] = std::min(lo[a], p[a]);
            hi[a] = std::max(hi[a], p[a]);
        }
    }
    void grow(const Box &b) {
        grow(b.lo);
        grow(b.hi);
    }
    Vec3 centre() const { return 0.5 * (lo + hi); }
};

inline bool hit_box(const Box &b, Vec3 O, Vec3 invD, double tmin, double tmax) {
    for (int a = 0; a < 3; ++a) {
        double t0 = (b.lo[a] - O[a]) * invD[a], t1 = (b.hi[a] - O[a]) * invD[a];
        if (t0 > t1) std::swap(t0, t1);
        tmin = std::max(tmin, t0);
        tmax = std::min(tmax, t1);
        if (tmin > tmax) return false;
    }
    return true;
}

class Bvh {
public:
    // Median split on the longest axis of the centres; leaves of up to 4 primitives.
    void build(const std::vector<Box> &boxes);
    bool empty() const { return nodes_.empty(); }

    // Calls visit(prim) for every primitive whose box the ray (tmin, tmax) crosses; visit may
    // shrink tmax (closest-hit queries) and returns true to stop the walk.
    template <class F> void walk(Vec3 O, Vec3 D, double tmin, const double &tmax, F &&visit) const {
        if (nodes_.empty()) return;
        Vec3 invD{1 / D.x, 1 / D.y, 1 / D.z};
        int32_t stack[64];
        int sp = 0;
        stack[sp++] = 0;
        while (sp) {
            const Node &n = nodes_[stack[--sp]];
            if (!hit_box(n.box, O, invD, tmin, tmax)) continue;
            if (n.count == 0) {
                stack[sp++] = n.first;
                stack[sp++] = n.first + 1;
                continue;
            }
            for (int32_t i = n.first; i < n.first + n.count; ++i)
                if (visit(order_[i])) return;
        }
    }

private:
    struct Node {
        Box box;
        int32_t first, count;  // leaf: order_[first, first+count); inner: count 0, children first, first+1
    };
    std::vector<Node> nodes_;
    std::vector<int32_t> order_;
};

// Ray-triangle intersection (Moller-Trumbore, double); b1, b2 weigh vertices b and c.
bool hit_triangle(Vec3 a, Vec3 b, Vec3 c, Vec3 O, Vec3 D, double tmin, double tmax, double &t, double &b1, double &b2);

// Ray-bilinear patch intersection, P(p, q) = (1-p)(1-q) P00 + p(1-q) P10 + (1-p) q P01 + p q P11:
// up to two hits in (tmin, tmax), written to t[], p[], q[]; returns their number. Exact for
// the faces of trilinear and affine cells.
int hit_bilinear(const Vec3 P[4], Vec3 O, Vec3 D, double tmin, double tmax, double t[2], double p[2], double q[2]);

}  // namespace vtex

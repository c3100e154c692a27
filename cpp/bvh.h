// A bounding volume hierarchy over triangles: closest-hit, any-hit and all-hits queries.
#pragma once
#include <cstdint>
#include <vector>
#include "linalg.h"

namespace vtex {

struct Triangle {
    Vec3 a, b, c;
};

struct TriHit {
    double t;
    int32_t prim;
    double b1, b2;  // barycentric weights of vertices b and c
};

class Bvh {
public:
    void build(std::vector<Triangle> tris);
    bool empty() const { return tris_.empty(); }
    const Triangle &triangle(int32_t i) const { return tris_[i]; }
    int32_t original_index(int32_t i) const { return order_[i]; }

    bool closest(Vec3 O, Vec3 D, double tmin, double tmax, TriHit &hit) const;
    bool any(Vec3 O, Vec3 D, double tmin, double tmax) const;
    // Appends every hit in (tmin, tmax), in no particular order.
    void all(Vec3 O, Vec3 D, double tmin, double tmax, std::vector<TriHit> &hits) const;

private:
    struct BNode {
        Vec3 lo, hi;
        int32_t first, count;  // leaf: triangles [first, first+count); inner: count = 0, children first, first+1
    };
    template <class F> void walk(Vec3 O, Vec3 D, double tmin, double &tmax, F &&visit) const;
    std::vector<Triangle> tris_;
    std::vector<int32_t> order_;
    std::vector<BNode> nodes_;
};

}  // namespace vtex

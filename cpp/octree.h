// The texel octree as the core sees it: flat node arrays, children of a node stored as eight
// consecutive nodes (index child + (x + 2y + 4z)), every node holding filtered values.
#pragma once
#include <algorithm>
#include <cstdint>
#include "linalg.h"

namespace vtex {

// What a node holds, in one cache line: a walk reading a voxel's neighbours reads eight nodes at
// once, and in one record each costs one memory access instead of four.
struct alignas(64) NodeRecord {
    float density;
    float normal[3];  // texel space, may be zero
    float albedo[3];
    // the reflectance ellipsoid's P (xx, yy, zz, xy, xz, yz), scaled so that sqrt(w^T P w) is
    // its projected area along a unit w over its mean projected area
    float ellipsoid[6];
};

struct Octree {
    const int32_t *child = nullptr;   // first child, or -1 for a leaf
    const NodeRecord *node = nullptr; // per node: filtered values
    // per node, for trilinear reconstruction (reconstruct.h: near_masks): which of the 26
    // neighbours of the node's level hold density, bit dx + 3 dy + 9 dz for the offset
    // (dx, dy, dz) - 1 (wrapped in u, v); bits 0-26 for the whole neighbour, bits 32-58 for
    // its finest voxels next to the node
    const uint64_t *near = nullptr;
    int32_t root = 0;
    int depth = 0;  // levels below the root (set by Scene::finalize)
};

struct Node {
    int32_t index;
    int level;
    Vec3 lo, hi;
};

// The leaf containing U, or its ancestor at max_level (inner nodes hold filtered values); ties
// on a split plane go to the side the direction Du points to, so that a point exactly on a
// slice lands in the node the ray is entering.
inline Node locate(const Octree &t, Vec3 U, Vec3 Du, int max_level = 1 << 30) {
    Node n{t.root, 0, {0, 0, 0}, {1, 1, 1}};
    double size = 1;
    for (int a = 0; a < 3; ++a) U[a] = std::clamp(U[a], 0.0, 1.0);
    while (t.child[n.index] >= 0 && n.level < max_level) {
        size *= 0.5;
        int bits = 0;
        for (int a = 0; a < 3; ++a) {
            double mid = n.lo[a] + size;
            bool up = U[a] > mid || (U[a] == mid && Du[a] > 0);
            if (up) {
                bits |= 1 << a;
                n.lo[a] = mid;
            }
        }
        n.index = t.child[n.index] + bits;
        ++n.level;
    }
    n.hi = n.lo + Vec3{size, size, size};
    return n;
}

}  // namespace vtex

// The flat octree of a texel, built bottom-up from the sparse fields of its finest level: the
// algorithm of src/vtex/_octree.py (its docstring says what the nodes hold), in C++.
//
// A uint8 class pyramid says which nodes are all one of two constants (0, 1) and which are
// mixed (2). The mixed nodes of each level are listed in Morton order (x, the first array axis,
// in the lowest bit), so that the mixed children of the mixed nodes of a level come in the same
// order as their parents: the statistics of a level are gathered from the level below by one
// pass, with no search. Values are computed in double, in the order of the numpy code (children
// 0..7 summed into zero), so that the nodes equal the numpy build's bit for bit.
#pragma once
#include <cstdint>
#include <memory>
#include <utility>
#include <vector>

namespace vtex {

constexpr int kOctreeFields = 13;  // density, normal (3), albedo (3), SGGX (6)

// An allocator whose resize() leaves new elements uninitialised (the build writes every one):
// no pass of zeros over megabytes of output.
template <class T> struct UninitAllocator : std::allocator<T> {
    template <class U> struct rebind { using other = UninitAllocator<U>; };
    UninitAllocator() = default;
    template <class U> UninitAllocator(const UninitAllocator<U> &) {}
    template <class U> void construct(U *) noexcept {}
    template <class U, class... A> void construct(U *p, A &&...a) { ::new ((void *)p) U(std::forward<A>(a)...); }
};
template <class T> using Buffer = std::vector<T, UninitAllocator<T>>;

struct OctreeInput {
    const uint8_t *cls = nullptr;    // n^3 classes, C order [i][j][k]: 0, 1 or 2
    int n = 1;                       // a power of two
    const int64_t *index = nullptr;  // m flat indices of the class-2 voxels, increasing
    int64_t m = 0;
    const double *fields = nullptr;     // m x 13
    const double *constants = nullptr;  // 2 x 13: the fields of classes 0 and 1
    const double *isotropic = nullptr;  // 6: the SGGX matrix of a node without matter
    double tol = 0;
    int threads = 1;
};

struct OctreeNodes {
    Buffer<int32_t> child;
    Buffer<float> density, normal, albedo, sggx;  // M, 3M, 3M, 6M
    Buffer<int8_t> level_of;
};

class OctreeBuilder {
public:
    // Builds the class pyramid and every mixed node's values (throws std::invalid_argument
    // when index does not list the class-2 voxels of cls).
    explicit OctreeBuilder(const OctreeInput &in);
    // How many nodes emit() writes.
    int64_t node_count() const { return nodes_; }
    // The nodes, level by level (root first); the children of node i at child[i] + x + 2y + 4z.
    OctreeNodes emit() const;

private:
    struct Level {
        Buffer<uint8_t> cls;          // r^3 classes (empty for the finest: the input's)
        std::vector<int64_t> mixed;   // flat indices of the mixed nodes, Morton order
        Buffer<int64_t> first_child;  // per mixed node: its first mixed child in the level below
        Buffer<float> value;          // per mixed node: 13 values (float: what is stored)
        Buffer<uint8_t> leaf;         // per mixed node
        Buffer<int64_t> row;          // finest level only: per mixed voxel, its row of fields
    };
    const uint8_t *classes(int k) const { return k == L_ ? in_.cls : levels_[k].cls.data(); }

    OctreeInput in_;
    int L_ = 0;
    std::vector<Level> levels_;
    float constant_value_[16][2][kOctreeFields];  // per level and class
    int64_t nodes_ = 0;
};

// The finest voxels of an octree (child: M nodes, children of node i at child[i] + x + 2y + 4z,
// -1 a leaf) turned by q quarter turns about w, (i, j) -> (n-1-j, i) each, then rolled by
// (du, dv) in [0, n): cls (n^3, C order) gets the kind of the leaf each voxel lands from, and
// index (increasing) and source list the voxels of kind 2 and their leaves.
void octree_variant_voxels(const int32_t *child, const uint8_t *kind, int n, int q, int64_t du, int64_t dv,
                           uint8_t *cls, std::vector<int64_t> &index, std::vector<int32_t> &source);

// The sparse fields Texel.from_grid makes of the finest level of a texel (M nodes) turned by q
// quarter turns about w and rolled by (du, dv): the leaves that have no normal (no_normal: as
// numpy's normalize finds it), the isotropic SGGX matrix `iso` and density 0 or 1 are plain; the
// albedo of the coarsest of them (the first, among equals) marks the unlisted voxels, returned
// in bg; the plain leaves of that albedo are empty or full, the others listed. Fills cls and
// lists the listed voxels (increasing) with their leaves and fields (13 per voxel: density,
// normal left 0 for the caller, albedo, the SGGX matrix moved and negated by `perm`, `sign`).
struct VariantSparse {
    Buffer<uint8_t> cls;
    std::vector<int64_t> index;
    std::vector<int32_t> source;
    Buffer<double> fields;
    float bg[3] = {0, 0, 0};
};
VariantSparse octree_variant_sparse(const int32_t *child, const int8_t *level_of, const float *density,
                                    const float *albedo, const float *sggx, const uint8_t *no_normal, int64_t M,
                                    const float *iso, const int *perm, const float *sign, int n, int q, int64_t du,
                                    int64_t dv);

}  // namespace vtex

// The value and structure rules of the .vtex format that every texel keeps (a Texel is built,
// loaded or saved only when its arrays keep them): vtex._vtexfile.texel_problem in one pass
// over the nodes, in C++, the rules and their arithmetic those of its numpy reference
// (_texel_problem_numpy): float32 where numpy computes in float32, double where it does.
#pragma once
#include <cstddef>
#include <cstdint>

namespace vtex {

enum class TexelRule : int {
    kNone = 0,
    kDensity = 1,     // density outside [0, 1] or not finite
    kNormal = 2,      // a normal neither unit (within 1e-3) nor zero (length <= 1e-6)
    kAlbedo = 3,      // albedo negative or not finite
    kSggx = 4,        // SGGX matrix not finite, not PSD (minors >= -1e-5) or trace not 1 (1e-3)
    kChildRange = 5,  // child index < -1, not after its node, or past the end
    kChildOnce = 6,   // a node that is not exactly one inner node's child (the root: none's)
    kLevels = 7,      // the root not at level 0, a child not one below its parent, or too deep
};

struct TexelArrays {
    size_t m = 0;                      // nodes (>= 1)
    int levels = 0;                    // log2 of the resolution
    const int32_t *child = nullptr;    // m
    const int8_t *level_of = nullptr;  // m
    const float *density = nullptr;    // m
    const float *normal = nullptr;     // 3m
    const float *albedo = nullptr;     // 3m
    const float *sggx = nullptr;       // 6m: xx, yy, zz, xy, xz, yz
};

// The first rule (in the order above) the arrays break, kNone when they keep every one.
TexelRule texel_check(const TexelArrays &a);

}  // namespace vtex

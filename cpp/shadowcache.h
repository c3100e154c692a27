// Volume shadows from a cache (Settings::shadow_mode Cache): per light and frame, the
// transmittance from the light through the cells sampled once, before the film loop, as a deep
// shadow map (Lokovic & Veach 2000; a deep opacity map, Kim & Neumann 2001, keeps fixed layers
// where this keeps knots): a grid of curved rays from the light's side, each holding T(t) along
// it as a compressed piecewise-linear function. A shading point reads it (bilinear over the
// grid, linear in depth) instead of casting a shadow ray of its own; meshes stay exact occluders.
#pragma once
#include <cstdint>
#include <memory>
#include <vector>
#include "scene.h"

namespace vtex {

// The grid's size: a node per shadow-level voxel (its smallest width seen from the light; the
// median over the cells), and kShadowNodesPerCell across a cell at least, within these caps:
// rays a side; per light, between these and at most the frame's pixels (no more rays than one
// shadow ray per pixel would cast); over all lights.
// Where a cap makes the grid coarser, the rays walk a coarser level to match (level_for).
constexpr double kShadowNodesPerVoxel = 1.0, kShadowNodesPerCell = 16;
constexpr int kShadowMaxSide = 2048;
constexpr int64_t kShadowMinRays = int64_t(1) << 12, kShadowMaxRays = int64_t(1) << 18;
constexpr int64_t kShadowMaxTotalRays = int64_t(1) << 20;
// The largest error of a ray's T(t), in transmittance: the exponential inside a segment is cut
// into chords within half of it, and the compression moves knots by at most the other half.
constexpr double kShadowTolerance = 1.0 / 256;

// One light's map. A directional light: parallel rays along -L, from the nodes of a grid on a
// plane perpendicular to L beyond the cells' boxes (node (i, j) at u0 + i du along e1, v0 + j dv
// along e2); t is the distance from that plane. A point light: rays from the light through the
// nodes of an octahedral map of the directions (Engelhardt & Dachsbacher's octahedron, pole
// `axis` towards the cells), over a window of it where the cells lie in the hemisphere around
// the pole, else over all of it; t is the distance from the light.
struct ShadowMap {
    int type = 0;  // the light's: 0 directional, 1 point
    int level = 0;  // the octree level its rays walked
    Vec3 origin;   // directional: on the rays' starting plane, at (u, v) = (0, 0); point: the light
    Vec3 e1, e2, axis;  // the map's frame (directional: axis = L, towards the light)
    double u0 = 0, v0 = 0, du = 1, dv = 1;
    int nu = 0, nv = 0;  // nodes (no cells: none, everything lit)
    bool whole = false;  // point: the map is the whole octahedron (else a window, lit outside)
    double length = 0;   // the rays' length
    std::vector<uint32_t> first;  // ray r = i + nu j has knots [first[r], first[r + 1])
    std::vector<float> t, T;      // the knots: distance along the ray, transmittance from its start
    std::vector<uint8_t> stuck;   // per ray: a guard ended its walk (T beyond it is too high)

    // The transmittance from the light to P moved `skip` towards the light, the rays around
    // read at P's depth, or where they meet the plane through P of `normal` when given (a
    // surface's); `stuck` is set when a ray read was ended by a guard.
    double transmittance(Vec3 P, double skip, const Vec3 *normal, bool &stuck) const;
    // Ray r's T at distance d along it (1 before its first knot, its last T after its last).
    double along(size_t r, double d) const;
    // The direction of node (i, j) of a point light's map, and the grid point of a direction.
    Vec3 direction(double u, double v) const;
};

struct ShadowCache {
    int level = 0;  // the deepest texel's level, shadow_lod coarser (maps may walk coarser)
    std::vector<ShadowMap> maps;  // per light
    int64_t rays = 0, knots = 0, evals = 0, crossings = 0, stuck = 0;  // over all maps
};

// Builds the cache of s's lights for a frame of `pixels` pixels (its rays walk shadow_lod levels
// coarser than the deepest texel, or coarser still under the caps), rows of each map over
// `threads` workers: the same cache whatever the thread count.
std::shared_ptr<const ShadowCache> build_shadow_cache(const Scene &s, int threads, int64_t pixels);

// What a voxel or a mesh point P reads for light `li` (unit direction L towards it, at distance
// dist): 0 when a mesh lies between P + skip L and the light (meshes are exact occluders),
// else the cache's transmittance from P + skip L (ShadowMap::transmittance; `normal`: P's
// surface normal, or null). `stuck` is set when a ray read got stuck.
double cached_transmittance(const Scene &s, const ShadowCache &cache, size_t li, Vec3 P, Vec3 L, double dist,
                            double skip, const Vec3 *normal, bool &stuck);

// Whether s's voxels read their shadows from a cache (volume shadows on, in the cache's mode).
inline bool uses_shadow_cache(const Scene &s) {
    return s.settings.shadow_lod >= 0 && s.settings.shadow_mode == ShadowMode::Cache;
}

}  // namespace vtex

// The walk along one ray: through the cells the ray meets, front to back (entering them by the
// boundary, boundary.h), and in each cell node to node of its texel's octree (stepper.h),
// integrating optical depth and shading what each segment holds.
#pragma once
#include <algorithm>
#include <cmath>
#include <vector>
#include "boundary.h"
#include "octree.h"
#include "scene.h"
#include "stepper.h"

namespace vtex {

constexpr double kOpaque = 1e-4;       // transmittance below which a ray stops (early termination)
constexpr double kSeam = 1e-6;  // relative to a cell's size: a neighbour's face point this far from the ray is off it
// The guards of a walk; past one, the walk ends and counts as stuck (Accum::stuck).
constexpr int kStallSteps = 16;  // crossings in a row that do not move the walk along the ray
constexpr int64_t kEvalsPerCrossing = 32;  // evaluations a walk may spend per crossing made (about 1.5
constexpr int64_t kEvalsAllowance = 4096;  // are usual), plus these for entries and a few hard crossings
constexpr int64_t kEvalsPerVisit = 64;  // and, per ray, these per cell visited (entries into cells)
constexpr double kShadowWeight = 2e-3;  // a voxel adding less to its pixel reuses the ray's last shadow

// The octree leaf holding U. Prisms read the texel periodically in (u, v): the leaf of
// U - floor(U) in its tile, ties on a tile border going the way Du points, as in locate.
inline Node locate_in(const Deformation &T, const Octree &tree, Vec3 U, Vec3 Du, int max_level = 1 << 30) {
    if (!T.is_prism()) return locate(tree, U, Du, max_level);
    Vec3 o{std::floor(U.x), std::floor(U.y), 0};
    if (U.x == o.x && Du.x < 0) o.x -= 1;
    if (U.y == o.y && Du.y < 0) o.y -= 1;
    Node n = locate(tree, U - o, Du, max_level);
    n.lo = n.lo + o;
    n.hi = n.hi + o;
    return n;
}

struct Walk {
    const Scene &s;
    std::vector<BoundaryHit> &scratch;
    Vec3 O, D;
    bool shading;  // false for shadow rays: optical depth only
    Accum &acc;
    std::vector<Crossing> *record;
    Vec3 *normals = nullptr;  // room for the visible normals of one voxel (shading walks)
    int max_level = 1 << 30;  // deepest octree level walked (shadow rays stop coarser)
    double cone = 0;  // the ray's cone radius per unit of t (0: no level of detail)
    double cone0 = 0;  // and at t = 0 (shadow rays: the primary cone where they start)
    double *vis = nullptr;  // per light: the last visibility computed along this ray
    bool have_vis = false;
    size_t max_record = 0;  // crossings recorded at most (when record is set)
    // The walk's guards: it is stuck when it gave up; its budget counts its own evaluations
    // and crossings, those of the shadow rays it cast being taken out of acc's.
    bool stuck = false;
    void give_up() {  // a guard ends the walk, and the ray's result counts it
        stuck = true;
        ++acc.stuck;
    }
    int64_t visits = 0, shadow_evals = 0, shadow_crossings = 0;
    bool over_budget(int64_t stepper_evals) const {
        return acc.evals + stepper_evals - shadow_evals >
               kEvalsPerCrossing * (acc.crossings - shadow_crossings) + kEvalsAllowance + kEvalsPerVisit * visits;
    }
};

// All cells along the ray in (tmin, tmax), front to back, composited into w.acc.
void march_cells(Walk &w, double tmin, double tmax);

}  // namespace vtex

#include "walk.h"

namespace vtex {

bool inside_cell(Walk &w, int ci, Vec3 P, Vec3 &U, Mat3 &J) {
    const Deformation &T = w.s.cells[ci].T;
    InverseResult r = inv_T(T, P, T.centre(), kSliceTol, 20, 0.25, false);
    w.acc.evals += r.evals;
    if (!r.converged || !T.contains(r.U, 1e-6)) return false;
    U = r.U;
    clamp_into(T, U);
    J = r.J;
    return true;
}

int locate_cell(Walk &w, Vec3 P, const int32_t *used, const int32_t *used_end, Vec3 &U, Mat3 &J) {
    int found = -1;
    const Vec3 probe{1, 1, 1};  // a zero-length ray: the boxes that contain P
    w.s.cell_bvh.walk(P, probe, 0.0, 0.0, [&](int32_t ci) {
        const Box &b = w.s.cell_boxes[ci];
        for (int a = 0; a < 3; ++a)
            if (P[a] < b.lo[a] || P[a] > b.hi[a]) return false;
        if (std::find(used, used_end, ci) != used_end) return false;
        if (!inside_cell(w, ci, P, U, J)) return false;
        found = ci;
        return true;
    });
    return found;
}

}  // namespace vtex

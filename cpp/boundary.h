// The cells' outer boundary and the entry of a ray into a cell (paper section 2): the faces
// without a neighbour, tessellated into bilinear patches (exact for affine, trilinear and
// prism cells; adaptive pieces of the curved faces of tricubic and Barr cells) under a BVH
// (Scene::finalize, which also pairs the faces that neighbours share), a straight ray's hits
// on them, and Newton on a hit to the true deformed face.
#pragma once
#include <algorithm>
#include <vector>
#include "scene.h"

namespace vtex {

constexpr double kSliceTol = 3e-4;     // Newton step (texel units) below which a crossing is accepted

// Face f = 2*axis + side of the unit cube, parametrised by the other two axes (p, q).
inline void face_axes(int f, int &a, int &a1, int &a2) {
    a = f / 2;
    a1 = (a + 1) % 3;
    a2 = (a + 2) % 3;
}

// Face coordinates (p, q) clamped to the face: the unit square, or a prism's end triangle.
inline void clamp_to_face(const Deformation &T, int f, double &p, double &q) {
    p = std::clamp(p, 0.0, 1.0);
    q = std::clamp(q, 0.0, 1.0);
    if (T.is_prism() && f >= 3 && p + q > 1) {
        double s = 1 / (p + q);
        p *= s;
        q *= s;
    }
}

// U moved into the cell: the unit cube, or a prism's triangle in (u, v) (sides pushed back in
// turn: twice settles a point near a corner). A walk must start inside its cell: from just
// beyond a side, heading in, every step would find it leaving.
inline void clamp_into(const Deformation &T, Vec3 &U) {
    for (int a = T.is_prism() ? 2 : 0; a < 3; ++a) U[a] = std::clamp(U[a], 0.0, 1.0);
    if (!T.is_prism()) return;
    for (int pass = 0; pass < 2; ++pass)
        for (int k = 0; k < 3; ++k) {
            double e = dot(T.side_g[k], U) - T.side_c[k];
            if (e > 0) U = U - e * T.side_g[k];
        }
}

struct BoundaryHit {
    double t;
    int32_t prim;
    double p, q;
    // On a curved face's piece moved outwards (the piece itself missed): a ray that may enter
    // through the sliver between the piece and the true face. Only Newton on the true face can
    // tell; if it finds no entry, the hit is dropped.
    bool near = false;
};

// Every boundary hit in (tmin, tmax), appended to hits in no particular order.
void boundary_hits(const Scene &s, Vec3 O, Vec3 D, double tmin, double tmax, std::vector<BoundaryHit> &hits);

// Refines a hit on a tessellated face to the true deformed face: Newton on (t, p, q). A ray
// near a cell edge may meet the neighbouring face instead: then go on across the edge.
bool refine_entry(const Deformation &T, Vec3 O, Vec3 D, int &face, double &t, double &p, double &q, Mat3 &J,
                  int64_t &evals);

}  // namespace vtex

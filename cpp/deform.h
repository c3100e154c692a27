// Deformations T: texel space [0,1]^3 -> scene space, and their inversion (the paper's invT).
//
// Every deformation is a base map f (identity, trilinear, tricubic or one of Barr's twist,
// bend, taper) followed by a placement X = A f(U) + b. The parameter block layout is shared
// with the Python layer (src/vtex/deform.py):
//   p[0..8]  A, row-major     p[9..11] b     p[12..] kind-specific (see Kind)
#pragma once
#include <cstdint>
#include "linalg.h"

namespace vtex {

enum class Kind : int32_t {
    Affine = 0,     // no extra parameters: X = A U + b
    Trilinear = 1,  // 8 corners, index a + 2b + 4c (a along u), 24 values
    Tricubic = 2,   // 4x4x4 Bezier control points, index i + 4j + 16k, 192 values
    Twist = 3,      // cu, cv, k: rotation by k*w about the w axis through (cu, cv)
    Bend = 4,       // u0, w0, k, wmin, wmax: the w axis bent towards +u with curvature k
    Taper = 5,      // cu, cv, k: (u, v) scaled by 1 + k*w about (cu, cv)
    // Prism over a triangle: base vertices P0..P2 (9), offsets H0..H2 (9), texel coordinates
    // UV0..UV2 (6). U = (u, v, w) is texel space: (u, v) range over the UV triangle (texel
    // space is periodic, so it may leave [0, 1]^2) and X = sum_k lambda_k(u, v) (P_k + w H_k).
    // Affine in (u, v): the trilinear monomial form without its uv and uvw terms.
    Prism = 6,
};

constexpr int kPlacementSize = 12;
constexpr int kMaxParams = kPlacementSize + 192;
int param_count(Kind kind);  // total block size for a kind, or -1 if unknown

struct Deformation {
    Kind kind = Kind::Affine;
    double p[kMaxParams] = {};
    Mat3 A, A_inv;
    Vec3 b;
    bool placed = false;  // false when the placement is the identity (trilinear and tricubic cells)
    // Trilinear in monomial form, X = c0 + u c1 + v c2 + w c3 + uv c4 + uw c5 + vw c6 + uvw c7:
    // fewer operations per evaluation than the 8 corner weights.
    Vec3 mono[8];
    // The cell's domain in U: the box Newton is clipped to (grown by a margin), [0,1]^3 but for
    // prisms, whose (u, v) box is that of the UV triangle. Prisms add their three side planes,
    // side k (edge from vertex k to k+1) being {U : dot(side_g[k], U) = side_c[k]}, g the unit
    // outward normal (no w part): inside means dot(g, U) <= c.
    Vec3 lo{0, 0, 0}, hi{1, 1, 1};
    Vec3 side_g[3];
    double side_c[3] = {0, 0, 0};
    double uv[3][2] = {};

    // Builds from a parameter block of param_count(kind) doubles; false if A is singular.
    bool init(Kind kind, const double *params);
    bool init_prism();  // the monomial form, domain box and side planes from the vertex block

    // One evaluation of the map at U: fills X = T(U) and/or J = dT/dU (either may be null).
    // T and J share their basis weights, so one call is one evaluation whatever it returns.
    void eval(const Vec3 &U, Vec3 *X, Mat3 *J) const;

    // Closed-form inverse for affine and Barr kinds (test oracle); false for the others.
    bool exact_inverse(const Vec3 &X, Vec3 &U) const;

    bool is_prism() const { return kind == Kind::Prism; }
    // Whether U lies in the cell's domain, give or take `slack` (texel units).
    bool contains(const Vec3 &U, double slack) const;
    // A point of the cell well inside it (Newton's default start).
    Vec3 centre() const;
    // Point (p, q) of face f in U. Hexahedra: face 2a + s is U_a = s over the other two axes
    // in cyclic order. Prisms: side k (0..2) is the edge k -> k+1 at p in [0, 1], w = q; faces
    // 4 (w = 0) and 5 (w = 1) are the triangle at barycentric weights p, q of vertices 1, 2.
    Vec3 face_point(int f, double p, double q) const;
    // The face's plane {dot(g, U) = c}, g its unit outward normal in U.
    void face_plane(int f, Vec3 &g, double &c) const;
};

struct InverseResult {
    Vec3 U;
    Mat3 J;          // Jacobian at the last evaluated point (reused by callers, as the paper suggests)
    int evals = 0;   // evaluations of T/J spent
    bool converged = false;
};

// Newton inversion (invT): U += J^-1 (X - T(U)) from the warm start U0, kept inside the cell
// grown by `margin`, with step halving when the residual grows. Converged when the Newton
// step is below `tol` in texel units; the final step is applied (quadratic convergence).
// When Newton stalls and `restart` is set, it starts once more from the lattice point of the
// cell whose image is nearest to X (5^3 evaluations).
InverseResult inv_T(const Deformation &T, const Vec3 &X, const Vec3 &U0, double tol = 1e-10, int max_iter = 50,
                    double margin = 0.25, bool restart = true);

// Minimum of det J over an (n+1)^3 lattice of the cell (prisms: the lattice points of the
// triangle at n steps per edge, times n + 1 heights), with the lattice point where it occurs.
double min_det(const Deformation &T, int n, Vec3 *where = nullptr);

}  // namespace vtex

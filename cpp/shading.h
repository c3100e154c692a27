// The ellipsoidal reflectance model in deformed space (paper section 4). src/vtex/shading.py is
// the readable numpy reference of the same steps, and the oracle of the tests.
//
// A voxel's ellipsoid x^T Q x = 1 (Q from its SGGX matrix, scaled so that sqrt(w^T Q w) is
// its projected area along a unit w over the mean projected area) is carried into the scene
// as Q_s = J^-T Q J^-1, its outline seen along d sampled on half of the apparent ellipse, each
// sample lifted to the visible point M of the ellipsoid (and its mirror from the other root),
// and the normals N = Q_s M / |Q_s M| averaged through Phong.
#pragma once
#include <vector>
#include "linalg.h"

namespace vtex {

constexpr int kMaxEllipseSamples = 256;  // visible normals per voxel and ray, at most

// Points of the unit half disc (y >= 0), uniform in area: radii sqrt((k + 1/2) / m), angles by
// the golden ratio folded onto [0, pi). Each stands for itself and its mirror.
std::vector<double> half_disc_pattern(int m);

// Symmetric 3x3 from the 6 stored numbers xx, yy, zz, xy, xz, yz.
inline Mat3 symmetric(const float *s) { return {{{s[0], s[3], s[4]}, {s[3], s[1], s[5]}, {s[4], s[5], s[2]}}}; }

// The visible normals of the ellipsoid Q (scene space) seen from d (unit, towards the eye)
// over the samples of `pattern` (m points of the half disc): 2 m unit normals written to N.
// Returns their number, or 0 when the outline is degenerate (Q not positive definite).
int visible_normals(const Mat3 &Q, Vec3 d, const std::vector<double> &pattern, Vec3 *N);

// Carlson's symmetric elliptic integrals R_F(x, y, z) and R_D(x, y, z) (z the distinguished
// argument), by the duplication theorem and the series of DLMF 19.36.1; x, y, z > 0.
double carlson_rf(double x, double y, double z);
double carlson_rd(double x, double y, double z);

// The analytic (SGGX) form of the same ellipsoid (src/vtex/shading.py: illumination_sggx): what its
// closed forms need once per voxel and ray.
constexpr double kSggxRoughness = 1.5;  // shading.ROUGHNESS: a Blinn lobe's width as added roughness
struct SggxView {
    Vec3 lam;  // eigenvalues of Q_s
    Mat3 V;    // its eigenvectors (columns)
    Vec3 t;    // int u_i^2 (u^T diag(lam) u)^-1/2 dOmega
    Vec3 dl;   // d in eigen coordinates
    Vec3 dp;   // Q_s^1/2 d, unit, in eigen coordinates
};
// False when Q is not positive definite.
bool sggx_view(const Mat3 &Q, Vec3 d, SggxView &v);
// Diffuse max(N.L, 0) and highlight max(N.H, 0)^r averaged over the visible normals, closed form.
void sggx_terms(const SggxView &v, Vec3 L, double shininess, double &diffuse, double &specular);

}  // namespace vtex

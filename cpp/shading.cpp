#include "shading.h"

#include <algorithm>
#include <cmath>

namespace vtex {

std::vector<double> half_disc_pattern(int m) {
    std::vector<double> p(2 * size_t(m));
    const double golden = 0.6180339887498949, pi = 3.14159265358979323846;
    for (int k = 0; k < m; ++k) {
        double r = std::sqrt((k + 0.5) / m), phi = pi * std::fmod(k * golden, 1.0);
        p[2 * k] = r * std::cos(phi);
        p[2 * k + 1] = r * std::sin(phi);
    }
    return p;
}

int visible_normals(const Mat3 &Q, Vec3 d, const std::vector<double> &pattern, Vec3 *N) {
    // The apparent ellipse Q' = Q - Q d d^T Q / d^T Q d, on a basis (e1, e2) of the plane normal to d.
    Vec3 Qd = Q * d;
    double dQd = dot(d, Qd);
    if (!(dQd > 0)) return 0;
    Vec3 a = std::fabs(d.x) < 0.9 ? Vec3{1, 0, 0} : Vec3{0, 1, 0};
    Vec3 e1 = normalize(cross(d, a)), e2 = cross(d, e1);
    Vec3 Qe1 = Q * e1, Qe2 = Q * e2;
    double d1 = dot(d, Qe1), d2 = dot(d, Qe2);
    double A = dot(e1, Qe1) - d1 * d1 / dQd, B = dot(e1, Qe2) - d1 * d2 / dQd, C = dot(e2, Qe2) - d2 * d2 / dQd;
    // Its eigenvalues (lam_l <= lam_h) and axes l, h in the plane.
    double mean = 0.5 * (A + C), dev = std::sqrt(0.25 * (A - C) * (A - C) + B * B);
    double lam_l = mean - dev, lam_h = mean + dev;
    if (!(lam_l > 0)) return 0;
    double vx, vy;  // eigenvector of lam_l in (e1, e2)
    if (std::fabs(B) > 1e-300 * (std::fabs(A) + std::fabs(C))) {
        double ax = B, ay = lam_l - A, bx = lam_l - C, by = B;  // two forms; take the better conditioned
        if (ax * ax + ay * ay >= bx * bx + by * by) { vx = ax; vy = ay; } else { vx = bx; vy = by; }
        double n = std::hypot(vx, vy);
        vx /= n;
        vy /= n;
    } else if (A <= C) { vx = 1; vy = 0; } else { vx = 0; vy = 1; }
    Vec3 l = vx * e1 + vy * e2;
    int big = std::fabs(l.x) >= std::fabs(l.y) ? (std::fabs(l.x) >= std::fabs(l.z) ? 0 : 2)
                                                : (std::fabs(l.y) >= std::fabs(l.z) ? 1 : 2);
    if (l[big] < 0) l = -l;  // a fixed orientation (l, h = d x l, d), as vtex/shading.py's
    Vec3 h = cross(d, l);
    // The terms v1^T Q v2 of the quadratic in z, once per voxel and ray.
    Vec3 Ql = Q * l, Qh = Q * h;
    double dQl = dot(d, Ql), dQh = dot(d, Qh), lQl = dot(l, Ql), hQh = dot(h, Qh), hQl = dot(h, Ql);
    double sl = 1 / std::sqrt(lam_l), sh = 1 / std::sqrt(lam_h);
    int m = int(pattern.size() / 2), n = 0;
    for (int k = 0; k < m; ++k) {
        double x = pattern[2 * k] * sl, y = pattern[2 * k + 1] * sh;
        double b = x * dQl + y * dQh, c = x * x * lQl + y * y * hQh + 2 * x * y * hQl - 1;
        double root = std::sqrt(std::max(b * b - dQd * c, 0.0));
        double z_front = (-b + root) / dQd, z_back = (-b - root) / dQd;
        Vec3 inplane = x * Ql + y * Qh;
        N[n++] = normalize(inplane + z_front * Qd);    // Q M at the visible point over (x, y)
        N[n++] = normalize(-(inplane + z_back * Qd));  // and over (-x, -y): -M of the other root
    }
    return n;
}

}  // namespace vtex

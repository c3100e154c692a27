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
        if (ax * ax + ay * ay >= bx * bx + by * by) {
            vx = ax;
            vy = ay;
        } else {
            vx = bx;
            vy = by;
        }
        double n = std::hypot(vx, vy);
        vx /= n;
        vy /= n;
    } else if (A <= C) {
        vx = 1;
        vy = 0;
    } else {
        vx = 0;
        vy = 1;
    }
    Vec3 l = vx * e1 + vy * e2;
    int big = std::fabs(l.x) >= std::fabs(l.y) ? (std::fabs(l.x) >= std::fabs(l.z) ? 0 : 2)
                                               : (std::fabs(l.y) >= std::fabs(l.z) ? 1 : 2);
    if (l[big] < 0) l = -l;  // a fixed orientation (l, h = d x l, d), as src/vtex/shading.py's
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

double carlson_rf(double x, double y, double z) {
    double mu = (x + y + z) / 3, X = 1, Y = 1, Z = 1;
    for (int it = 0; it < 64; ++it) {
        mu = (x + y + z) / 3;
        X = 1 - x / mu;
        Y = 1 - y / mu;
        Z = 1 - z / mu;
        if (std::fmax(std::fabs(X), std::fmax(std::fabs(Y), std::fabs(Z))) < 1e-3) break;
        double sx = std::sqrt(x), sy = std::sqrt(y), sz = std::sqrt(z), l = sx * sy + sy * sz + sz * sx;
        x = 0.25 * (x + l);
        y = 0.25 * (y + l);
        z = 0.25 * (z + l);
    }
    double E2 = X * Y - Z * Z, E3 = X * Y * Z;  // Z = -X - Y, to round-off
    return (1 - E2 / 10 + E3 / 14 + E2 * E2 / 24 - 3 * E2 * E3 / 44) / std::sqrt(mu);
}

double carlson_rd(double x, double y, double z) {
    double sum = 0, scale = 1, mu = (x + y + 3 * z) / 5, X = 1, Y = 1, Z = 1;
    for (int it = 0; it < 64; ++it) {
        mu = (x + y + 3 * z) / 5;
        X = 1 - x / mu;
        Y = 1 - y / mu;
        Z = 1 - z / mu;
        if (std::fmax(std::fabs(X), std::fmax(std::fabs(Y), std::fabs(Z))) < 1e-3) break;
        double sx = std::sqrt(x), sy = std::sqrt(y), sz = std::sqrt(z), l = sx * sy + sy * sz + sz * sx;
        sum += scale / (sz * (z + l));
        scale *= 0.25;
        x = 0.25 * (x + l);
        y = 0.25 * (y + l);
        z = 0.25 * (z + l);
    }
    Z = -(X + Y) / 3;  // X + Y + 3 Z = 0
    double XY = X * Y, Z2 = Z * Z;
    double E2 = XY - 6 * Z2, E3 = (3 * XY - 8 * Z2) * Z, E4 = 3 * (XY - Z2) * Z2, E5 = XY * Z2 * Z;
    double series = 1 - 3 * E2 / 14 + E3 / 6 + 9 * E2 * E2 / 88 - 3 * E4 / 22 - 9 * E2 * E3 / 52 + 3 * E5 / 26;
    return 3 * sum + scale * series / (mu * std::sqrt(mu));
}

bool sggx_view(const Mat3 &Q, Vec3 d, SggxView &v) {
    eigen_sym(Q, v.lam, v.V);
    if (!(v.lam.x > 0 && v.lam.y > 0 && v.lam.z > 0)) return false;
    const double pi = 3.14159265358979323846;
    double x = v.lam.x, y = v.lam.y, z = v.lam.z, rf = carlson_rf(x, y, z);
    v.t = {2 * pi * rf - 2 * pi / 3 * x * carlson_rd(y, z, x), 2 * pi * rf - 2 * pi / 3 * y * carlson_rd(z, x, y),
           2 * pi * rf - 2 * pi / 3 * z * carlson_rd(x, y, z)};
    v.dl = transpose(v.V) * d;
    v.dp = normalize(Vec3{std::sqrt(x), std::sqrt(y), std::sqrt(z)} * v.dl);
    return true;
}

void sggx_terms(const SggxView &v, Vec3 L, double shininess, double &diffuse, double &specular) {
    const double pi = 3.14159265358979323846;
    Vec3 ll = transpose(v.V) * L;
    Vec3 Lp = Vec3{std::sqrt(v.lam.x), std::sqrt(v.lam.y), std::sqrt(v.lam.z)} * ll;
    double a = norm(Lp);
    Lp = (1 / a) * Lp;
    double c = std::fmin(1.0, std::fmax(-1.0, dot(Lp, v.dp)));
    diffuse = 0;
    if (c > -1 + 1e-12) {
        // Second moments of the lobe (u.L')+ (u.d')+ about its bisector, difference and normal.
        double g = std::acos(c), h = 0.5 * (pi - g), s2 = 0.5 * (1 - c), sin2h = std::sin(g), sin4h = -std::sin(2 * g);
        double m1 = 16.0 / 15 * (0.75 * h + 0.5 * sin2h + sin4h / 16 - s2 * (h + 0.5 * sin2h));
        double m2 = 16.0 / 15 * (0.25 * h - sin4h / 16 - s2 * (h - 0.5 * sin2h));
        double m3 = 4.0 / 15 * (h * c + 0.5 * sin2h);
        double sum = m1 + m2 + m3;
        Vec3 e1 = normalize(Lp + v.dp), e2 = Lp - v.dp;
        if (dot(e2, e2) < 1e-20) e2 = cross(e1, std::fabs(e1.x) < 0.9 ? Vec3{1, 0, 0} : Vec3{0, 1, 0});
        e2 = normalize(e2);
        Vec3 e3 = cross(e1, e2);
        // The lobe projected on degrees 0 and 2, u^T G u, against the weight through T.
        auto g_k = [&](double m) { return (15 * m - 3 * sum) / (8 * pi); };
        double tr = g_k(m1) * dot(v.t, e1 * e1) + g_k(m2) * dot(v.t, e2 * e2) + g_k(m3) * dot(v.t, e3 * e3);
        diffuse = std::fmax(a * tr / pi, 0.0);
    }
    specular = 0;
    Vec3 Hs = v.dl + ll;
    double hn = norm(Hs);
    if (hn > 1e-12) {
        Vec3 H = (1 / hn) * Hs;
        double widen = kSggxRoughness * (v.lam.x + v.lam.y + v.lam.z) / (shininess + 2);
        Vec3 lw{v.lam.x + widen, v.lam.y + widen, v.lam.z + widen};
        double q = H.x * H.x / lw.x + H.y * H.y / lw.y + H.z * H.z / lw.z;
        double D = 1 / (pi * std::sqrt(lw.x * lw.y * lw.z) * q * q);
        double sigma = std::sqrt(dot(lw, v.dl * v.dl));
        specular = 2 * pi / (shininess + 1) * std::fmax(dot(H, v.dl), 0.0) * D / sigma;
    }
}

}  // namespace vtex

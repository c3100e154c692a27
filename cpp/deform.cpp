#include "deform.h"

#include <algorithm>

namespace vtex {

int param_count(Kind kind) {
    switch (kind) {
        case Kind::Affine: return kPlacementSize;
        case Kind::Trilinear: return kPlacementSize + 24;
        case Kind::Tricubic: return kPlacementSize + 192;
        case Kind::Twist: return kPlacementSize + 3;
        case Kind::Bend: return kPlacementSize + 5;
        case Kind::Taper: return kPlacementSize + 3;
        case Kind::Prism: return kPlacementSize + 24;
    }
    return -1;
}

bool Deformation::init(Kind k, const double *params) {
    kind = k;
    int n = param_count(k);
    std::copy(params, params + n, p);
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) A.m[r][c] = p[3 * r + c];
    b = {p[9], p[10], p[11]};
    placed = false;
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) placed |= A.m[r][c] != (r == c ? 1.0 : 0.0);
    placed |= b.x != 0 || b.y != 0 || b.z != 0;
    if (kind == Kind::Trilinear) {
        auto P = [this](int a, int b, int c) {
            const double *q = p + kPlacementSize + 3 * (a + 2 * b + 4 * c);
            return Vec3{q[0], q[1], q[2]};
        };
        mono[0] = P(0, 0, 0);
        mono[1] = P(1, 0, 0) - P(0, 0, 0);
        mono[2] = P(0, 1, 0) - P(0, 0, 0);
        mono[3] = P(0, 0, 1) - P(0, 0, 0);
        mono[4] = P(1, 1, 0) - P(1, 0, 0) - P(0, 1, 0) + P(0, 0, 0);
        mono[5] = P(1, 0, 1) - P(1, 0, 0) - P(0, 0, 1) + P(0, 0, 0);
        mono[6] = P(0, 1, 1) - P(0, 1, 0) - P(0, 0, 1) + P(0, 0, 0);
        mono[7] = P(1, 1, 1) - P(1, 1, 0) - P(1, 0, 1) - P(0, 1, 1) + P(1, 0, 0) + P(0, 1, 0) + P(0, 0, 1) - P(0, 0, 0);
    }
    if (kind == Kind::Prism && !init_prism()) return false;
    return inverse(A, A_inv);
}

bool Deformation::init_prism() {
    const double *q = p + kPlacementSize;
    Vec3 P[3], H[3];
    for (int k = 0; k < 3; ++k) {
        P[k] = {q[3 * k], q[3 * k + 1], q[3 * k + 2]};
        H[k] = {q[9 + 3 * k], q[9 + 3 * k + 1], q[9 + 3 * k + 2]};
        uv[k][0] = q[18 + 2 * k];
        uv[k][1] = q[18 + 2 * k + 1];
    }
    // Barycentric weights of vertices 1 and 2 as affine functions of (u, v):
    // a = a0 + au u + av v, b = b0 + bu u + bv v, from the inverse of the UV edge matrix.
    double e1u = uv[1][0] - uv[0][0], e1v = uv[1][1] - uv[0][1];
    double e2u = uv[2][0] - uv[0][0], e2v = uv[2][1] - uv[0][1];
    double d = e1u * e2v - e2u * e1v;
    if (!(d > 1e-14 * (e1u * e1u + e1v * e1v + e2u * e2u + e2v * e2v))) return false;  // flat or mirrored UVs
    double au = e2v / d, av = -e2u / d, bu = -e1v / d, bv = e1u / d;
    double a0 = -(au * uv[0][0] + av * uv[0][1]), b0 = -(bu * uv[0][0] + bv * uv[0][1]);
    Vec3 dP1 = P[1] - P[0], dP2 = P[2] - P[0], dH1 = H[1] - H[0], dH2 = H[2] - H[0];
    mono[0] = P[0] + a0 * dP1 + b0 * dP2;
    mono[1] = au * dP1 + bu * dP2;
    mono[2] = av * dP1 + bv * dP2;
    mono[3] = H[0] + a0 * dH1 + b0 * dH2;
    mono[4] = Vec3{};
    mono[5] = au * dH1 + bu * dH2;
    mono[6] = av * dH1 + bv * dH2;
    mono[7] = Vec3{};
    lo = {std::min({uv[0][0], uv[1][0], uv[2][0]}), std::min({uv[0][1], uv[1][1], uv[2][1]}), 0};
    hi = {std::max({uv[0][0], uv[1][0], uv[2][0]}), std::max({uv[0][1], uv[1][1], uv[2][1]}), 1};
    // Side k lies on the edge k -> k+1, where the weight of vertex k+2 vanishes; outward is
    // where that weight turns negative.
    const double grad[3][3] = {{-au - bu, -av - bv, 1 - a0 - b0}, {au, av, a0}, {bu, bv, b0}};  // (d/du, d/dv, const)
    for (int k = 0; k < 3; ++k) {
        const double *gl = grad[(k + 2) % 3];
        double n = std::hypot(gl[0], gl[1]);
        side_g[k] = {-gl[0] / n, -gl[1] / n, 0};
        side_c[k] = gl[2] / n;
    }
    return true;
}

bool Deformation::contains(const Vec3 &U, double slack) const {
    if (U.z < -slack || U.z > 1 + slack) return false;
    if (!is_prism()) return max_abs(U - Vec3{0.5, 0.5, 0.5}) <= 0.5 + slack;
    for (int k = 0; k < 3; ++k)
        if (dot(side_g[k], U) > side_c[k] + slack) return false;
    return true;
}

Vec3 Deformation::centre() const {
    if (!is_prism()) return {0.5, 0.5, 0.5};
    return {(uv[0][0] + uv[1][0] + uv[2][0]) / 3, (uv[0][1] + uv[1][1] + uv[2][1]) / 3, 0.5};
}

Vec3 Deformation::face_point(int f, double p, double q) const {
    if (is_prism()) {
        if (f < 3) {
            int k1 = (f + 1) % 3;
            return {uv[f][0] + p * (uv[k1][0] - uv[f][0]), uv[f][1] + p * (uv[k1][1] - uv[f][1]), q};
        }
        double l0 = 1 - p - q;
        return {l0 * uv[0][0] + p * uv[1][0] + q * uv[2][0], l0 * uv[0][1] + p * uv[1][1] + q * uv[2][1],
                double(f == 5)};
    }
    int a = f / 2;
    Vec3 U;
    U[a] = f % 2;
    U[(a + 1) % 3] = p;
    U[(a + 2) % 3] = q;
    return U;
}

void Deformation::face_plane(int f, Vec3 &g, double &c) const {
    if (is_prism() && f < 3) {
        g = side_g[f];
        c = side_c[f];
        return;
    }
    int a = f / 2, s = f % 2;
    g = Vec3{};
    g[a] = s ? 1 : -1;
    c = s ? 1 : 0;
}

namespace {

// Cubic Bernstein basis and derivative at x.
inline void bernstein3(double x, double B[4], double dB[4]) {
    double y = 1 - x;
    B[0] = y * y * y;
    B[1] = 3 * x * y * y;
    B[2] = 3 * x * x * y;
    B[3] = x * x * x;
    dB[0] = -3 * y * y;
    dB[1] = 3 * y * y - 6 * x * y;
    dB[2] = 6 * x * y - 3 * x * x;
    dB[3] = 3 * x * x;
}

// sin(t)/t and (1-cos t)/t, stable near t = 0 (Barr's bend at small curvature).
inline double sinc(double t) { return std::fabs(t) < 1e-6 ? 1 - t * t / 6 : std::sin(t) / t; }
inline double cosc(double t) {
    if (std::fabs(t) < 1e-6) return t / 2;
    double s = std::sin(t / 2);
    return 2 * s * s / t;
}

// Base maps f and their Jacobians, in the cell's own frame (before the placement).
void eval_base(const Deformation &T, const Vec3 &U, Vec3 *F, Mat3 *Jf) {
    const double *q = T.p + kPlacementSize;
    switch (T.kind) {
        case Kind::Affine: {
            if (F) *F = U;
            if (Jf) *Jf = Mat3::identity();
            return;
        }
        case Kind::Trilinear:
        case Kind::Prism: {  // a prism is the monomial form with m[4] = m[7] = 0
            const Vec3 *m = T.mono;
            double u = U.x, v = U.y, w = U.z;
            if (F)
                *F = m[0] + u * m[1] + v * m[2] + w * m[3] + (u * v) * m[4] + (u * w) * m[5] + (v * w) * m[6] +
                     (u * v * w) * m[7];
            if (Jf) {
                Jf->set_col(0, m[1] + v * m[4] + w * m[5] + (v * w) * m[7]);
                Jf->set_col(1, m[2] + u * m[4] + w * m[6] + (u * w) * m[7]);
                Jf->set_col(2, m[3] + u * m[5] + v * m[6] + (u * v) * m[7]);
            }
            return;
        }
        case Kind::Tricubic: {
            double Bu[4], Bv[4], Bw[4], dBu[4], dBv[4], dBw[4];
            bernstein3(U.x, Bu, dBu);
            bernstein3(U.y, Bv, dBv);
            bernstein3(U.z, Bw, dBw);
            Vec3 X, du, dv, dw;
            for (int k = 0; k < 4; ++k)
                for (int j = 0; j < 4; ++j) {
                    // Sum over i first: the inner loop reuses the (j, k) weights.
                    Vec3 s, sd;
                    for (int i = 0; i < 4; ++i) {
                        const double *P = q + 3 * (i + 4 * j + 16 * k);
                        Vec3 Pv{P[0], P[1], P[2]};
                        s = s + Bu[i] * Pv;
                        sd = sd + dBu[i] * Pv;
                    }
                    X = X + (Bv[j] * Bw[k]) * s;
                    du = du + (Bv[j] * Bw[k]) * sd;
                    dv = dv + (dBv[j] * Bw[k]) * s;
                    dw = dw + (Bv[j] * dBw[k]) * s;
                }
            if (F) *F = X;
            if (Jf) {
                Jf->set_col(0, du);
                Jf->set_col(1, dv);
                Jf->set_col(2, dw);
            }
            return;
        }
        case Kind::Twist: {
            double cu = q[0], cv = q[1], k = q[2];
            double th = k * U.z, C = std::cos(th), S = std::sin(th);
            double du = U.x - cu, dv = U.y - cv;
            if (F) *F = {cu + C * du - S * dv, cv + S * du + C * dv, U.z};
            if (Jf) {
                Jf->set_col(0, {C, S, 0});
                Jf->set_col(1, {-S, C, 0});
                Jf->set_col(2, {k * (-S * du - C * dv), k * (C * du - S * dv), 1});
            }
            return;
        }
        case Kind::Bend: {
            double u0 = q[0], w0 = q[1], k = q[2], wmin = q[3], wmax = q[4];
            double wh = std::clamp(U.z, wmin, wmax);
            double in = (U.z > wmin && U.z < wmax) ? 1.0 : 0.0;
            double phi = wh - w0, th = k * phi, C = std::cos(th), S = std::sin(th);
            double du = U.x - u0, dw = U.z - wh;
            if (F) *F = {u0 + C * du + phi * cosc(th) + S * dw, U.y, w0 + phi * sinc(th) - S * du + C * dw};
            if (Jf) {
                double g = 1 - in * k * du;
                Jf->set_col(0, {C, 0, -S});
                Jf->set_col(1, {0, 1, 0});
                Jf->set_col(2, {g * S, 0, g * C});
            }
            return;
        }
        case Kind::Taper: {
            double cu = q[0], cv = q[1], k = q[2];
            double s = 1 + k * U.z, du = U.x - cu, dv = U.y - cv;
            if (F) *F = {cu + s * du, cv + s * dv, U.z};
            if (Jf) {
                Jf->set_col(0, {s, 0, 0});
                Jf->set_col(1, {0, s, 0});
                Jf->set_col(2, {k * du, k * dv, 1});
            }
            return;
        }
    }
}

}  // namespace

void Deformation::eval(const Vec3 &U, Vec3 *X, Mat3 *J) const {
    if (!placed) {
        eval_base(*this, U, X, J);
        return;
    }
    if (kind == Kind::Affine) {  // the placement is the whole map
        if (X) *X = A * U + b;
        if (J) *J = A;
        return;
    }
    Vec3 F;
    Mat3 Jf;
    eval_base(*this, U, X ? &F : nullptr, J ? &Jf : nullptr);
    if (X) *X = A * F + b;
    if (J) *J = A * Jf;
}

bool Deformation::exact_inverse(const Vec3 &X, Vec3 &U) const {
    Vec3 F = A_inv * (X - b);
    const double *q = p + kPlacementSize;
    switch (kind) {
        case Kind::Affine: U = F; return true;
        case Kind::Twist: {
            double th = q[2] * F.z, C = std::cos(th), S = std::sin(th);
            double a = F.x - q[0], c = F.y - q[1];
            U = {q[0] + C * a + S * c, q[1] - S * a + C * c, F.z};
            return true;
        }
        case Kind::Taper: {
            double s = 1 + q[2] * F.z;
            U = {q[0] + (F.x - q[0]) / s, q[1] + (F.y - q[1]) / s, F.z};
            return true;
        }
        case Kind::Bend: {
            double u0 = q[0], w0 = q[1], k = q[2], wmin = q[3], wmax = q[4];
            if (std::fabs(k) < 1e-12) {
                U = F;
                return true;
            }
            // In the bent range, F lies on a circle about (u0 + 1/k, w0) at angle k (w - w0).
            double sg = k > 0 ? 1 : -1, cu = u0 + 1 / k;
            double th = std::atan2(sg * (F.z - w0), -sg * (F.x - cu));
            double rho = sg * std::hypot(F.x - cu, F.z - w0);
            double wh = w0 + th / k;
            if (wh > wmin && wh < wmax) {
                U = {u0 + 1 / k - rho, F.y, wh};
                return true;
            }
            // Outside the range the map is rigid: undo the rotation by the end angle.
            double we = wh >= wmax ? wmax : wmin, phi = we - w0, t = k * phi;
            double C = std::cos(t), S = std::sin(t);
            double a = F.x - u0 - phi * cosc(t), c = F.z - w0 - phi * sinc(t);
            U = {u0 + C * a - S * c, F.y, we + S * a + C * c};
            return true;
        }
        default: return false;
    }
}

namespace {

InverseResult newton(const Deformation &T, const Vec3 &X, const Vec3 &U0, double tol, int max_iter, double margin) {
    auto clip = [&T, margin](Vec3 U) {
        for (int i = 0; i < 3; ++i) {
            double m = margin * (T.hi[i] - T.lo[i]);
            U[i] = std::clamp(U[i], T.lo[i] - m, T.hi[i] + m);
        }
        return U;
    };
    InverseResult res;
    Vec3 U = clip(U0), TU;
    T.eval(U, &TU, &res.J);
    res.evals = 1;
    Vec3 r = X - TU;
    double rn = norm(r);
    for (int it = 0; it < max_iter; ++it) {
        Mat3 Ji;
        if (!inverse(res.J, Ji)) break;
        Vec3 dU = Ji * r;
        if (max_abs(dU) < tol) {
            res.U = U + dU;
            res.converged = true;
            return res;
        }
        // Damped step: halve while the residual grows, so that Newton cannot run away.
        double lambda = 1;
        Vec3 Un, TUn;
        Mat3 Jn;
        double rnn = 0;
        for (int h = 0; h < 12; ++h, lambda *= 0.5) {
            Un = clip(U + lambda * dU);
            T.eval(Un, &TUn, &Jn);
            ++res.evals;
            rnn = norm(X - TUn);
            if (rnn < rn && det(Jn) > 0) break;  // descent, and not into a folded margin
        }
        if (!(rnn < rn && det(Jn) > 0)) break;  // no descent left: outside the cell, or at round-off
        U = Un;
        r = X - TUn;
        rn = rnn;
        res.J = Jn;
    }
    res.U = U;
    return res;
}

}  // namespace

InverseResult inv_T(const Deformation &T, const Vec3 &X, const Vec3 &U0, double tol, int max_iter, double margin,
                    bool restart) {
    InverseResult res = newton(T, X, U0, tol, max_iter, margin);
    if (res.converged || !restart) return res;
    // Newton stalled (near a fold of the margin, say): restart once from the lattice point of
    // the cell whose image is nearest to X. Costs 5^3 evaluations, only on failure.
    Vec3 best = T.centre(), size = T.hi - T.lo;
    double best_d = INFINITY;
    for (int k = 0; k < 5; ++k)
        for (int j = 0; j < 5; ++j)
            for (int i = 0; i < 5; ++i) {
                Vec3 U = T.lo + Vec3{0.1 + 0.2 * i, 0.1 + 0.2 * j, 0.1 + 0.2 * k} * size, TU;
                if (!T.contains(U, 0)) continue;
                T.eval(U, &TU, nullptr);
                double d = norm(TU - X);
                if (d < best_d) {
                    best_d = d;
                    best = U;
                }
            }
    InverseResult again = newton(T, X, best, tol, max_iter, margin);
    again.evals += res.evals + 125;
    return again;
}

double min_det(const Deformation &T, int n, Vec3 *where) {
    double best = INFINITY;
    for (int k = 0; k <= n; ++k)
        for (int j = 0; j <= n; ++j)
            for (int i = 0; i <= n; ++i) {
                Vec3 U{double(i) / n, double(j) / n, double(k) / n};
                if (T.is_prism()) {  // barycentric lattice of the triangle
                    if (i + j > n) continue;
                    U = T.face_point(4, double(i) / n, double(j) / n);
                    U.z = double(k) / n;
                }
                Mat3 J;
                T.eval(U, nullptr, &J);
                double d = det(J);
                if (d < best) {
                    best = d;
                    if (where) *where = U;
                }
            }
    return best;
}

}  // namespace vtex

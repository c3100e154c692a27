// Small fixed-size linear algebra for the core: 3-vectors and 3x3 matrices in double.
#pragma once
#include <cmath>

namespace vtex {

struct Vec3 {
    double x = 0, y = 0, z = 0;
    double &operator[](int i) { return (&x)[i]; }
    double operator[](int i) const { return (&x)[i]; }
};

inline Vec3 operator+(Vec3 a, Vec3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline Vec3 operator-(Vec3 a, Vec3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline Vec3 operator-(Vec3 a) { return {-a.x, -a.y, -a.z}; }
inline Vec3 operator*(double s, Vec3 a) { return {s * a.x, s * a.y, s * a.z}; }
inline Vec3 operator*(Vec3 a, Vec3 b) { return {a.x * b.x, a.y * b.y, a.z * b.z}; }
inline double dot(Vec3 a, Vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline Vec3 cross(Vec3 a, Vec3 b) { return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x}; }
inline double norm(Vec3 a) { return std::sqrt(dot(a, a)); }
inline double max_abs(Vec3 a) {
    double x = std::fabs(a.x), y = std::fabs(a.y), z = std::fabs(a.z);
    return x > y ? (x > z ? x : z) : (y > z ? y : z);  // not fmax: that is a library call
}
inline Vec3 normalize(Vec3 a) {
    double n = norm(a);
    return n > 0 ? (1.0 / n) * a : a;
}
// A frame (e1, e2) perpendicular to the unit vector a, (e1, e2, a) orthonormal.
inline void frame_of(Vec3 a, Vec3 &e1, Vec3 &e2) {
    e1 = normalize(cross(a, std::fabs(a.x) < 0.9 ? Vec3{1, 0, 0} : Vec3{0, 1, 0}));
    e2 = cross(a, e1);
}

// Row-major 3x3 matrix; m[r][c]. Jacobians are stored with column c = dT/du_c. Left
// uninitialised by default (hot loops declare many); Mat3::identity() when it matters.
struct Mat3 {
    double m[3][3];
    static Mat3 identity() { return {{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}}; }
    Vec3 col(int c) const { return {m[0][c], m[1][c], m[2][c]}; }
    void set_col(int c, Vec3 v) {
        m[0][c] = v.x;
        m[1][c] = v.y;
        m[2][c] = v.z;
    }
};

inline Vec3 operator*(const Mat3 &A, Vec3 v) {
    return {A.m[0][0] * v.x + A.m[0][1] * v.y + A.m[0][2] * v.z, A.m[1][0] * v.x + A.m[1][1] * v.y + A.m[1][2] * v.z,
            A.m[2][0] * v.x + A.m[2][1] * v.y + A.m[2][2] * v.z};
}
inline Mat3 operator*(const Mat3 &A, const Mat3 &B) {
    Mat3 C;
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) C.m[r][c] = A.m[r][0] * B.m[0][c] + A.m[r][1] * B.m[1][c] + A.m[r][2] * B.m[2][c];
    return C;
}
inline Mat3 transpose(const Mat3 &A) {
    Mat3 T;
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) T.m[r][c] = A.m[c][r];
    return T;
}
inline double det(const Mat3 &A) {
    return A.m[0][0] * (A.m[1][1] * A.m[2][2] - A.m[1][2] * A.m[2][1]) -
           A.m[0][1] * (A.m[1][0] * A.m[2][2] - A.m[1][2] * A.m[2][0]) +
           A.m[0][2] * (A.m[1][0] * A.m[2][1] - A.m[1][1] * A.m[2][0]);
}
// Inverse through the adjugate; returns false (and leaves out untouched) when singular.
inline bool inverse(const Mat3 &A, Mat3 &out) {
    double d = det(A);
    if (!(std::fabs(d) > 1e-300)) return false;
    double s = 1.0 / d;
    const auto &m = A.m;
    out.m[0][0] = s * (m[1][1] * m[2][2] - m[1][2] * m[2][1]);
    out.m[0][1] = s * (m[0][2] * m[2][1] - m[0][1] * m[2][2]);
    out.m[0][2] = s * (m[0][1] * m[1][2] - m[0][2] * m[1][1]);
    out.m[1][0] = s * (m[1][2] * m[2][0] - m[1][0] * m[2][2]);
    out.m[1][1] = s * (m[0][0] * m[2][2] - m[0][2] * m[2][0]);
    out.m[1][2] = s * (m[0][2] * m[1][0] - m[0][0] * m[1][2]);
    out.m[2][0] = s * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    out.m[2][1] = s * (m[0][1] * m[2][0] - m[0][0] * m[2][1]);
    out.m[2][2] = s * (m[0][0] * m[1][1] - m[0][1] * m[1][0]);
    return true;
}
// Largest eigenvalue of a symmetric 3x3 matrix (the trigonometric solution of its cubic).
inline double max_eigen_sym(const Mat3 &A) {
    const auto &m = A.m;
    double p1 = m[0][1] * m[0][1] + m[0][2] * m[0][2] + m[1][2] * m[1][2];
    double q = (m[0][0] + m[1][1] + m[2][2]) / 3;
    if (p1 <= 1e-300) return std::fmax(m[0][0], std::fmax(m[1][1], m[2][2]));
    double a = m[0][0] - q, b = m[1][1] - q, c = m[2][2] - q;
    double p = std::sqrt((a * a + b * b + c * c + 2 * p1) / 6);
    Mat3 B = {
        {{a / p, m[0][1] / p, m[0][2] / p}, {m[1][0] / p, b / p, m[1][2] / p}, {m[2][0] / p, m[2][1] / p, c / p}}};
    double r = std::fmin(1.0, std::fmax(-1.0, det(B) / 2));
    return q + 2 * p * std::cos(std::acos(r) / 3);
}

// Eigen decomposition of a symmetric 3x3 by cyclic Jacobi rotations: A = V diag(lam) V^T, the
// eigenvectors the columns of V (accurate for small eigenvalues too, unlike the cubic).
inline void eigen_sym(const Mat3 &A, Vec3 &lam, Mat3 &V) {
    Mat3 a = A;
    V = Mat3::identity();
    for (int sweep = 0; sweep < 16; ++sweep) {
        double off = a.m[0][1] * a.m[0][1] + a.m[0][2] * a.m[0][2] + a.m[1][2] * a.m[1][2];
        double diag = a.m[0][0] * a.m[0][0] + a.m[1][1] * a.m[1][1] + a.m[2][2] * a.m[2][2];
        if (off <= 1e-32 * diag) break;
        for (int p = 0; p < 2; ++p)
            for (int q = p + 1; q < 3; ++q) {
                double apq = a.m[p][q];
                if (apq == 0) continue;
                // The rotation in the (p, q) plane that zeroes a_pq: tan of its angle t.
                double theta = (a.m[q][q] - a.m[p][p]) / (2 * apq);
                double t = (theta >= 0 ? 1.0 : -1.0) / (std::fabs(theta) + std::sqrt(theta * theta + 1));
                double c = 1 / std::sqrt(t * t + 1), s = t * c;
                for (int k = 0; k < 3; ++k) {  // a <- a R (columns p, q)
                    double akp = a.m[k][p], akq = a.m[k][q];
                    a.m[k][p] = c * akp - s * akq;
                    a.m[k][q] = s * akp + c * akq;
                }
                for (int k = 0; k < 3; ++k) {  // a <- R^T a (rows p, q)
                    double apk = a.m[p][k], aqk = a.m[q][k];
                    a.m[p][k] = c * apk - s * aqk;
                    a.m[q][k] = s * apk + c * aqk;
                }
                for (int k = 0; k < 3; ++k) {
                    double vkp = V.m[k][p], vkq = V.m[k][q];
                    V.m[k][p] = c * vkp - s * vkq;
                    V.m[k][q] = s * vkp + c * vkq;
                }
            }
    }
    lam = {a.m[0][0], a.m[1][1], a.m[2][2]};
}

// Solves [a b c] x = r by Cramer's rule; false when the columns are (nearly) dependent.
inline bool solve_columns(Vec3 a, Vec3 b, Vec3 c, Vec3 r, Vec3 &x) {
    Vec3 bc = cross(b, c);
    double d = dot(a, bc);
    double scale2 = dot(a, a) * dot(b, b) * dot(c, c);  // squared, to avoid three square roots
    if (!(d * d > 1e-28 * scale2)) return false;
    double inv = 1 / d;
    x = {inv * dot(r, bc), inv * dot(a, cross(r, c)), inv * dot(a, cross(b, r))};
    return true;
}

}  // namespace vtex

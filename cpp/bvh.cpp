#include "bvh.h"

#include <numeric>

namespace vtex {

void Bvh::build(const std::vector<Box> &boxes) {
    nodes_.clear();
    order_.resize(boxes.size());
    std::iota(order_.begin(), order_.end(), 0);
    if (boxes.empty()) return;
    struct Job { int32_t node, first, count; };
    nodes_.push_back({});
    std::vector<Job> stack{{0, 0, int32_t(boxes.size())}};
    while (!stack.empty()) {
        Job j = stack.back();
        stack.pop_back();
        Box box, centres;
        for (int32_t i = j.first; i < j.first + j.count; ++i) {
            box.grow(boxes[order_[i]]);
            centres.grow(boxes[order_[i]].centre());
        }
        nodes_[j.node].box = box;
        if (j.count <= 4) {
            nodes_[j.node].first = j.first;
            nodes_[j.node].count = j.count;
            continue;
        }
        Vec3 ext = centres.hi - centres.lo;
        int axis = ext.x > ext.y ? (ext.x > ext.z ? 0 : 2) : (ext.y > ext.z ? 1 : 2);
        int32_t mid = j.first + j.count / 2;
        std::nth_element(order_.begin() + j.first, order_.begin() + mid, order_.begin() + j.first + j.count,
                         [&](int32_t a, int32_t b) { return boxes[a].centre()[axis] < boxes[b].centre()[axis]; });
        int32_t left = int32_t(nodes_.size());
        nodes_.push_back({});
        nodes_.push_back({});
        nodes_[j.node].first = left;
        nodes_[j.node].count = 0;
        stack.push_back({left, j.first, mid - j.first});
        stack.push_back({left + 1, mid, j.first + j.count - mid});
    }
}

bool hit_triangle(Vec3 a, Vec3 b, Vec3 c, Vec3 O, Vec3 D, double tmin, double tmax, double &t, double &b1, double &b2) {
    Vec3 e1 = b - a, e2 = c - a, p = cross(D, e2);
    double det = dot(e1, p);
    if (std::fabs(det) < 1e-300) return false;
    double inv = 1 / det;
    Vec3 s = O - a;
    // A little slack on the barycentric tests, so that a ray through an edge shared by two
    // triangles cannot slip between them (round-off); callers tolerate the double hit.
    constexpr double eps = 1e-9;
    b1 = dot(s, p) * inv;
    if (b1 < -eps || b1 > 1 + eps) return false;
    Vec3 q = cross(s, e1);
    b2 = dot(D, q) * inv;
    if (b2 < -eps || b1 + b2 > 1 + eps) return false;
    t = dot(e2, q) * inv;
    return t > tmin && t < tmax;
}

int hit_bilinear(const Vec3 P[4], Vec3 O, Vec3 D, double tmin, double tmax, double t[2], double p[2], double q[2]) {
    // P(p, q) = A + p B + q C + p q E. Two planes through the ray (normals e1, e2 orthogonal to
    // D) give two bilinear equations a_k + b_k p + c_k q + d_k p q = 0; eliminating p q leaves
    // a line in (p, q), and substituting it back a quadratic.
    Vec3 A = P[0], B = P[1] - P[0], C = P[2] - P[0], E = P[3] - P[2] - P[1] + P[0];
    Vec3 e1 = std::fabs(D.x) > 0.5 ? Vec3{D.y, -D.x, 0} : Vec3{0, D.z, -D.y};
    e1 = normalize(e1);
    Vec3 e2 = cross(D, e1);
    Vec3 AO = A - O;
    double a1 = dot(e1, AO), b1 = dot(e1, B), c1 = dot(e1, C), d1 = dot(e1, E);
    double a2 = dot(e2, AO), b2 = dot(e2, B), c2 = dot(e2, C), d2 = dot(e2, E);
    double scale = norm(B) + norm(C) + 1e-300;
    double ps[2], qs[2];
    int n = 0;
    if (std::fabs(d1) + std::fabs(d2) < 1e-12 * scale) {
        // A parallelogram: the equations are linear.
        double det = b1 * c2 - b2 * c1;
        if (std::fabs(det) < 1e-300) return 0;
        ps[0] = (-a1 * c2 + a2 * c1) / det;
        qs[0] = (-b1 * a2 + b2 * a1) / det;
        n = 1;
    } else {
        double al = a1 * d2 - a2 * d1, be = b1 * d2 - b2 * d1, ga = c1 * d2 - c2 * d1;
        bool solve_q = std::fabs(be) >= std::fabs(ga);  // express the larger-coefficient unknown linearly
        // With p = -(al + ga q) / be substituted in equation k (the one with the larger |d_k|):
        // (-d ga) q^2 + (c be - b ga - d al) q + (a be - b al) = 0, and symmetrically for p.
        bool k1 = std::fabs(d1) >= std::fabs(d2);
        double a = k1 ? a1 : a2, b = k1 ? b1 : b2, c = k1 ? c1 : c2, d = k1 ? d1 : d2;
        if (!solve_q) {
            std::swap(be, ga);
            std::swap(b, c);
        }
        double qa = -d * ga, qb = c * be - b * ga - d * al, qc = a * be - b * al;
        double roots[2];
        int nr = 0;
        if (std::fabs(qa) < 1e-14 * (std::fabs(qb) + std::fabs(qc))) {
            if (qb != 0) roots[nr++] = -qc / qb;
        } else {
            double disc = qb * qb - 4 * qa * qc;
            if (disc < 0) return 0;
            double s = -0.5 * (qb + std::copysign(std::sqrt(disc), qb));
            roots[nr++] = s / qa;
            if (s != 0) roots[nr++] = qc / s;
        }
        if (be == 0) return 0;
        for (int r = 0; r < nr; ++r) {
            double y = roots[r], x = -(al + ga * y) / be;
            ps[n] = solve_q ? x : y;
            qs[n] = solve_q ? y : x;
            ++n;
        }
    }
    int found = 0;
    const double eps = 1e-9;
    for (int r = 0; r < n; ++r) {
        if (!(ps[r] >= -eps && ps[r] <= 1 + eps && qs[r] >= -eps && qs[r] <= 1 + eps)) continue;
        double pp = std::clamp(ps[r], 0.0, 1.0), qq = std::clamp(qs[r], 0.0, 1.0);
        double tt = dot(A + pp * B + qq * C + (pp * qq) * E - O, D) / dot(D, D);
        if (tt > tmin && tt < tmax) {
            t[found] = tt;
            p[found] = pp;
            q[found] = qq;
            ++found;
        }
    }
    return found;
}

}  // namespace vtex

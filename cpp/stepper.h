// Steppers: how a walk goes from a crossing to the next one, the exit of the octree node it
// is in. The curved stepper solves each slice crossing of the curved ray by Newton (the
// paper's reach_slice, warm-started by a second-order predictor); the straight stepper is the
// reference path of an affine cell, exact by division.
#pragma once
#include <algorithm>
#include <cmath>
#include "octree.h"
#include "scene.h"

namespace vtex {

constexpr double kInside = 1e-9;       // slack when checking that a crossing stayed in its node
constexpr double kSideSlack = 1e-9;    // texel units: a crossing this near a prism's side lies on it
constexpr double kStall = 1e-7;  // texel units: a crossing moving the walk less goes nowhere

struct Segment {
    double t0, t1;
    Vec3 U0, U1;
    Mat3 J_inv;  // texel-from-scene Jacobian at the segment's start
};

// One step of a path straight in texel space, U + s Du, to the exit of node n: the nearest face
// ahead and, in a prism (`sides` given), the nearest side it heads out of. Fills seg from
// (t, U, J_inv) and advances t and U; false when the path goes nowhere (Du = 0).
inline bool straight_step(const Node &n, const Deformation *sides, const Vec3 &Du, const Mat3 &J_inv, double &t,
                          Vec3 &U, Segment &seg, int &axis) {
    double s_best = INFINITY, c_best = 0;
    int i_best = -1;
    for (int a = 0; a < 3; ++a) {
        const double v = Du[a];
        if (v == 0) continue;
        const double bound = v > 0 ? n.hi[a] : n.lo[a], s = std::max(0.0, (bound - U[a]) / v);
        if (s < s_best) s_best = s, i_best = a, c_best = bound;
    }
    if (sides)
        for (int k = 0; k < 3; ++k) {
            const double v = dot(sides->side_g[k], Du);
            if (!(v > 0)) continue;
            const double s = std::max(0.0, (sides->side_c[k] - dot(sides->side_g[k], U)) / v);
            if (s < s_best) s_best = s, i_best = 3 + k;
        }
    if (i_best < 0) return false;
    seg.t0 = t;
    seg.U0 = U;
    seg.J_inv = J_inv;
    t += s_best;
    U = U + s_best * Du;
    if (i_best < 3) U[i_best] = c_best;
    seg.t1 = t;
    seg.U1 = U;
    axis = i_best;
    return true;
}

// The curved stepper: reach_slice with a second-order predictor from the previous crossings.
struct CurvedStepper {
    const Deformation &T;
    Vec3 O, D;
    double t;
    Vec3 U, Du;
    Mat3 J_inv;
    bool have_prev = false;
    double t_prev = 0;
    Vec3 Du_prev;
    int64_t evals = 0;
    // Heights w where J jumps (Barr's bend at the ends of its range): extra slices, so that no
    // segment straddles a kink and every chord stays in a smooth piece of the map.
    double kinks[2] = {NAN, NAN};

    void set_jacobian(const Mat3 &J) {
        if (!inverse(J, J_inv)) J_inv = Mat3::identity();
        Du = J_inv * D;
    }

    // A slice is a plane dot(g, U) = c of texel space, g a unit vector: a face of the node
    // (plane ids 0..2: g the axis), or one of a prism's sides (ids 3..5: side_g, side_c).
    void plane(int id, const Node &n, const Vec3 &U, Vec3 &g, double &c) const {
        if (id >= 3) {
            g = T.side_g[id - 3];
            c = T.side_c[id - 3];
            return;
        }
        g = Vec3{};
        g[id] = 1;
        c = U[id] < n.lo[id] || (U[id] <= n.hi[id] && Du[id] < 0) ? n.lo[id] : n.hi[id];
    }

    // Solves T(U) = O + tD with dot(g, U) = c by Newton on (t, U in the plane), warm-started.
    // With r = O + tD - T(U), the step J dU - D dt = r is dU = J^-1 r + Du dt, and
    // dot(g, dU) = 0 gives dt = -dot(g, J^-1 r) / dot(g, Du): one inverse per evaluation
    // serves the step, the next Du and the shading normals.
    // Gives up early when, after a step, the iterate has left the node `n` by more than half
    // its size: the ray meets another face first (the caller tries it next).
    bool reach_slice(const Vec3 &g, double c, double &tt, Vec3 &UU, const Node &n) {
        UU = UU + (c - dot(g, UU)) * g;
        double slack = 0.5 * (n.hi.x - n.lo.x);
        for (int it = 0; it < 8; ++it) {  // quadratic from a prediction: more means no nearby crossing
            Vec3 X;
            Mat3 J, Ji;
            T.eval(UU, &X, &J);
            ++evals;
            if (!inverse(J, Ji)) return false;
            Vec3 Dv = Ji * D;
            double gv = dot(g, Dv);
            if (gv == 0) return false;
            Vec3 ru = Ji * (O + tt * D - X);
            double dt = -dot(g, ru) / gv;
            Vec3 dU = ru + dt * Dv;
            dU = dU - dot(g, dU) * g;  // in the plane, to round-off
            UU = UU + dU;
            tt += dt;
            bool clamped = false;
            for (int a = 0; a < 3; ++a) {
                double m = 0.25 * (T.hi[a] - T.lo[a]), v = std::clamp(UU[a], T.lo[a] - m, T.hi[a] + m);
                clamped |= v != UU[a];
                UU[a] = v;
            }
            if (clamped) UU = UU + (c - dot(g, UU)) * g;  // back onto the slice
            J_inv = Ji;  // the Jacobian of the last evaluation, within a step of UU
            Du = Dv;
            // |dt| in texel units: the t-step times the texel-space speed along the ray.
            // A root beyond the cell's margin (the clamp moved the iterate off the slice) is no
            // crossing of this cell.
            if (std::max(max_abs(dU), std::fabs(dt) * max_abs(Dv)) < kSliceTol) return !clamped;
            for (int q = 0; q < 3; ++q)
                if (UU[q] < n.lo[q] - slack || UU[q] > n.hi[q] + slack) return false;
        }
        return false;
    }

    // Predicted exit distances per slice ahead (the node's faces, a prism's sides), nearest
    // first: the smallest positive root of dot(g, U + s Du + s^2 a / 2) = c (a = 0: the
    // paper's straight-in-the-node estimate).
    struct Face {
        double s, c;
        int i;
    };
    static constexpr int kMaxFaces = 5;  // three node faces, and at most two sides of a triangle ahead
    int predict(const Node &n, Vec3 a, Face faces[kMaxFaces]) const {
        int nf = 0;
        auto add = [&](double delta, double v, double acc, double bound, int id) {
            double curv = 2 * acc * delta, s;
            if (std::fabs(curv) < 1e-8 * v * v)
                s = delta / v;  // straight enough: skip the square root
            else {
                double disc = v * v + curv;
                s = disc >= 0 ? 2 * delta / (v + std::copysign(std::sqrt(disc), v)) : delta / v;
            }
            faces[nf++] = {s >= 0 ? s : 0, bound, id};
        };
        for (int i = 0; i < 3; ++i) {
            double v = Du[i];
            if (v == 0) continue;
            double bound = v > 0 ? n.hi[i] : n.lo[i];
            if (i == 2)
                for (double k : kinks) {
                    if (v > 0 && U.z < k - 1e-12 && k < bound) bound = k;
                    if (v < 0 && U.z > k + 1e-12 && k > bound) bound = k;
                }
            add(bound - U[i], v, a[i], bound, i);
        }
        if (T.is_prism())
            for (int k = 0; k < 3; ++k) {
                double v = dot(T.side_g[k], Du);
                if (v > 0 && nf < kMaxFaces)
                    add(T.side_c[k] - dot(T.side_g[k], U), v, dot(T.side_g[k], a), T.side_c[k], 3 + k);
            }
        for (int x = 1; x < nf; ++x)  // five at most: insertion by hand
            for (int y = x; y > 0 && faces[y].s < faces[y - 1].s; --y) std::swap(faces[y], faces[y - 1]);
        return nf;
    }

    // How far U lies outside node n (and, in a prism, outside its sides) on a slice other
    // than `skip`, and on which (plane id, or -1: inside).
    int outside(const Node &n, const Vec3 &U, int skip, double &excess) const {
        int worst = -1;
        excess = kInside;
        for (int q = 0; q < 3; ++q) {
            double e = q == skip ? 0 : std::max(n.lo[q] - U[q], U[q] - n.hi[q]);
            if (e > excess) {
                excess = e;
                worst = q;
            }
        }
        if (T.is_prism())
            for (int k = 0; k < 3; ++k) {
                double e = 3 + k == skip ? 0 : dot(T.side_g[k], U) - T.side_c[k];
                if (e > excess) {
                    excess = e;
                    worst = 3 + k;
                }
            }
        return worst;
    }

    // Whether a crossing of prism side `id` (plane g, c) at tt goes nowhere: the walk stands
    // on that side already and tt does not move it off. The crossing wanted is the next one,
    // strictly ahead (a ray on a side, heading in, that curves back out through the same side
    // would otherwise solve for the point it stands on, again and again). Node faces need no
    // such test: plane() aims at the face ahead, and a zero-length crossing at a node's corner
    // is a real one.
    bool stalls(int id, const Vec3 &g, double c, double tt) const {
        return id >= 3 && std::fabs(dot(g, U) - c) <= kSideSlack && (tt - t) * max_abs(Du) <= kStall;
    }

    // Solve the crossing on the predicted face. If the solution lies outside the node on
    // another axis, the ray curved out through that face first: aim there, from the solution
    // found. If Newton fails (the ray does not meet that face nearby), try the next face.
    bool solve_predicted(const Node &n, Vec3 a, double &tt, Vec3 &UU, int &i) {
        Face faces[kMaxFaces];
        int nf = predict(n, a, faces), next_face = 1, tries[6] = {0, 0, 0, 0, 0, 0};
        if (nf == 0) return false;
        const Vec3 U0 = U, Du0 = Du;
        i = faces[0].i;
        double c = faces[0].c;
        tt = t + faces[0].s;
        UU = U0 + faces[0].s * Du0 + (0.5 * faces[0].s * faces[0].s) * a;
        for (int attempt = 0; attempt < 6; ++attempt) {
            ++tries[i];
            Vec3 g;
            double unused;
            plane(i, n, UU, g, unused);
            bool ok = reach_slice(g, c, tt, UU, n) && tt >= t && !stalls(i, g, c, tt);
            double excess;
            int worst = ok ? outside(n, UU, i, excess) : -1;
            if (ok && worst < 0) return true;
            if (ok && tries[worst] < 2) {
                i = worst;
                plane(i, n, UU, g, c);
                continue;
            }
            while (next_face < nf && tries[faces[next_face].i]) ++next_face;
            if (next_face >= nf) return false;
            const Face &f = faces[next_face++];
            i = f.i;
            c = f.c;
            tt = t + f.s;
            UU = U0 + f.s * Du0 + (0.5 * f.s * f.s) * a;
        }
        return false;
    }

    // Last resort, when Newton on the faces fails (a kink of the map, a path tangent to a
    // slice): march along the ray with invT until the point leaves the node, bisect the
    // exit, then polish it on the face it crossed. Costs tens of evaluations; rare.
    bool bracket_exit(const Node &n, double &tt, Vec3 &UU, int &i) {
        double size = n.hi.x - n.lo.x, speed = std::max(norm(Du), 1e-300);
        if (T.is_prism()) size = std::min({size, T.hi.x - T.lo.x, T.hi.y - T.lo.y});  // coarse nodes outsize a prism
        double t_in = t, t_out = t, h = 0.25 * size / speed;
        Vec3 U_in = U, U_out = U, Du_in = Du;
        auto inside = [&](const Vec3 &V) {
            double e;
            return outside(n, V, -1, e) < 0;
        };
        // invT at O + t'D from the point predicted along the tangent, kept only when it lands
        // near that prediction: where the map is nearly singular invT has other roots, and a
        // march that jumps to one sees the ray leave where it does not.
        auto follow = [&](double t_to, Vec3 &V, Vec3 &Dv) {
            double ds = t_to - t_in;
            Vec3 guess = U_in + ds * Du_in;
            InverseResult r = inv_T(T, O + t_to * D, guess, 1e-12, 30);
            evals += r.evals;
            if (!r.converged || max_abs(r.U - guess) > 0.5 * std::fabs(ds) * max_abs(Du_in) + 1e-9) return false;
            Mat3 Ji;
            V = r.U;
            Dv = inverse(r.J, Ji) ? Ji * D : Du_in;
            return true;
        };
        bool found = false;
        Vec3 Dv;
        for (int k = 0; k < 64 && !found; ++k) {
            t_out = t_in + h;
            if (!follow(t_out, U_out, Dv)) {  // off the branch: a shorter step
                h *= 0.5;
                if (h * speed < kStall) return false;
                continue;
            }
            if (inside(U_out)) {
                t_in = t_out;
                U_in = U_out;
                Du_in = Dv;
            } else
                found = true;
        }
        if (!found) return false;
        for (int k = 0; k < 40 && (t_out - t_in) * speed > 1e-12; ++k) {  // to 1e-12 texel units
            double tm = 0.5 * (t_in + t_out);
            Vec3 Um;
            if (!follow(tm, Um, Dv)) break;  // the bracket is as tight as the branch allows
            if (inside(Um)) {
                t_in = tm;
                U_in = Um;
                Du_in = Dv;
            } else {
                t_out = tm;
                U_out = Um;
            }
        }
        double excess, c;
        i = outside(n, U_out, -1, excess);
        if (i < 0) return false;
        Vec3 g;
        plane(i, n, U_out, g, c);
        tt = t_out;
        UU = U_out;
        if (!reach_slice(g, c, tt, UU, n) || tt < t || stalls(i, g, c, tt)) {  // keep the bisected point, on the face
            tt = t_out;
            UU = U_out + (c - dot(g, U_out)) * g;
        }
        // Into the node on the other axes (a prism's side runs across u and v: only w then).
        for (int q = i >= 3 ? 2 : 0; q < 3; ++q)
            if (q != i) UU[q] = std::clamp(UU[q], n.lo[q], n.hi[q]);
        return true;
    }

    // J^-1 is kept at every crossing: the sinks' requests cost nothing.
    void jacobian_here() {}
    void jacobians(Segment &) {}

    // Advances to the exit of node n; false when the walk cannot go on.
    bool next(const Node &n, Segment &seg, int &axis) {
        seg.t0 = t;
        seg.U0 = U;
        seg.J_inv = J_inv;
        const Vec3 Du_here = Du;  // reach_slice overwrites Du and J_inv
        const Mat3 J_inv_here = J_inv;
        Vec3 a{};  // dDu/dt, from the last two crossings
        if (have_prev && t > t_prev) a = (1 / (t - t_prev)) * (Du - Du_prev);
        double tt;
        Vec3 UU;
        int i;
        bool ok = solve_predicted(n, a, tt, UU, i);
        if (!ok && have_prev) {  // the curvature estimate may be off after a jump of Du: drop it
            Du = Du_here;
            J_inv = J_inv_here;
            ok = solve_predicted(n, Vec3{}, tt, UU, i);
        }
        if (!ok) {
            Du = Du_here;
            J_inv = J_inv_here;
            ok = bracket_exit(n, tt, UU, i);
            if (ok) {  // reach_slice may not have run at the final point: refresh J there
                Mat3 J;
                T.eval(UU, nullptr, &J);
                ++evals;
                set_jacobian(J);
            }
        }
        if (!ok) {
            Du = Du_here;
            J_inv = J_inv_here;
            return false;
        }
        have_prev = true;
        t_prev = t;
        Du_prev = Du_here;
        t = tt;
        U = UU;
        seg.t1 = t;
        seg.U1 = U;
        axis = i;
        return true;
    }
};

// The exact stepper, for the cells whose base map F is multilinear (trilinear, prism, affine):
// crossings in closed form, no Newton. In the cell's base frame the ray is O' + t D'
// (O' = A^-1 (O - b), D' = A^-1 D), and its preimage in texel space is the curve where two
// scalar trilinear functions vanish, g_k(U) = n_k . (F(U) - O') for two unit vectors n_k normal
// to D'; along it t = h(U) = D' . (F(U) - O') / |D'|^2. On a slice (U_a = c, or a prism's side)
// g_1 and g_2 are bilinear in the slice's two other coordinates, so the crossing is a root of
// one quadratic (a ray against a bilinear patch: Ramsey, Potter & Hansen 2004; Reshetov 2019).
// The velocity needs no J either: it is the curve's tangent grad g_1 x grad g_2, scaled so that
// grad h . Du = 1. J is evaluated only where a sink asks for it (jacobians). Where no slice
// gives a root (a tangency lost to round-off), the crossing falls back to Newton, and counts.
struct ExactStepper : CurvedStepper {
    // c[0] + c[1] u + c[2] v + c[3] w + c[4] uv + c[5] uw + c[6] vw + c[7] uvw
    struct Trilinear {
        double c[8];
        double at(const Vec3 &U) const {
            const double u = U.x, v = U.y, w = U.z;
            return c[0] + u * c[1] + v * c[2] + w * c[3] + u * v * c[4] + u * w * c[5] + v * w * c[6] +
                   u * v * w * c[7];
        }
        Vec3 grad(const Vec3 &U) const {
            const double u = U.x, v = U.y, w = U.z;
            return {c[1] + v * c[4] + w * c[5] + v * w * c[7], c[2] + u * c[4] + w * c[6] + u * w * c[7],
                    c[3] + u * c[5] + v * c[6] + u * v * c[7]};
        }
    };
    // a + b p + c q + e pq: a trilinear function on a slice, (p, q) the slice's coordinates
    struct Bilinear { double a, b, c, e; };

    Trilinear g1, g2, h;
    // An affine map (an Affine cell, or a parallelepiped given as trilinear): the path is
    // straight in texel space too, and each crossing a division, as in the straight stepper.
    bool linear = false;
    bool j_here = true;  // J_inv is J^-1 at U (else it is computed when a sink asks)
    bool j_start = true;  // and at the start of the segment just stepped
    int64_t fallbacks = 0;  // crossings Newton had to find

    // Whether a deformation's crossings have the closed form.
    static bool handles(Kind k) { return k == Kind::Trilinear || k == Kind::Prism || k == Kind::Affine; }

    ExactStepper(const Deformation &T_, Vec3 O_, Vec3 D_, double t_) : CurvedStepper{T_, O_, D_, t_} {
        Vec3 m[8] = {};
        if (T.kind == Kind::Affine)
            m[1] = {1, 0, 0}, m[2] = {0, 1, 0}, m[3] = {0, 0, 1};
        else
            for (int j = 0; j < 8; ++j) m[j] = T.mono[j];
        const Vec3 Ob = T.A_inv * (O - T.b), Db = T.A_inv * D;
        // No uv, uw, vw, uvw terms, to round-off in the corners' coordinates: the map is affine.
        const double size = max_abs(m[1]) + max_abs(m[2]) + max_abs(m[3]);
        linear = std::max({max_abs(m[4]), max_abs(m[5]), max_abs(m[6]), max_abs(m[7])}) <= 1e-13 * size;
        m[0] = m[0] - Ob;
        Vec3 n1, n2;  // unit vectors normal to D'
        frame_of(normalize(Db), n1, n2);
        const double inv_dd = 1 / dot(Db, Db);
        for (int j = 0; j < 8; ++j) {
            g1.c[j] = dot(n1, m[j]);
            g2.c[j] = dot(n2, m[j]);
            h.c[j] = inv_dd * dot(Db, m[j]);
        }
    }

    // The trilinear f on the slice U_a = c, (p, q) the two other axes in order.
    static Bilinear on_axis(const Trilinear &f, int a, double c) {
        const double *s = f.c;
        if (a == 0) return {s[0] + c * s[1], s[2] + c * s[4], s[3] + c * s[5], s[6] + c * s[7]};
        if (a == 1) return {s[0] + c * s[2], s[1] + c * s[4], s[3] + c * s[6], s[5] + c * s[7]};
        return {s[0] + c * s[3], s[1] + c * s[5], s[2] + c * s[6], s[4] + c * s[7]};
    }
    // On a prism's side, the edge (u, v) = P + p E at height w = q (a prism has no uv, uvw terms).
    static Bilinear on_side(const Trilinear &f, double pu, double pv, double eu, double ev) {
        const double *s = f.c;
        return {s[0] + s[1] * pu + s[2] * pv, s[1] * eu + s[2] * ev, s[3] + s[5] * pu + s[6] * pv,
                s[5] * eu + s[6] * ev};
    }

    // The real solutions of f = g = 0 with p in [p_lo, p_hi]: eliminating pq leaves a quadratic
    // in p, and q follows from whichever equation is better conditioned there. Returns how
    // many (0 to 2).
    static int solve(const Bilinear &f, const Bilinear &g, double p_lo, double p_hi, double p[2], double q[2]) {
        const double A = f.b * g.e - g.b * f.e, B = f.a * g.e - g.a * f.e + f.b * g.c - g.b * f.c,
                     C = f.a * g.c - g.a * f.c;
        double r[2];
        int n = 0;
        if (A == 0) {
            if (B != 0) r[n++] = -C / B;
        } else {
            double disc = B * B - 4 * A * C;
            if (disc < 0 && disc > -1e-12 * B * B) disc = 0;  // a tangency lost to round-off
            if (disc >= 0) {
                const double k = -0.5 * (B + std::copysign(std::sqrt(disc), B));
                if (k != 0) {
                    r[n++] = k / A;
                    r[n++] = C / k;
                } else {
                    r[n++] = 0;  // B = C = 0
                }
            }
        }
        int m = 0;
        for (int i = 0; i < n; ++i) {
            if (!(r[i] >= p_lo && r[i] <= p_hi)) continue;
            const double df = f.c + f.e * r[i], dg = g.c + g.e * r[i];
            const bool use_f = std::fabs(df) >= std::fabs(dg);
            const double den = use_f ? df : dg;
            if (den == 0) continue;  // q is free: the curve lies in the slice there
            p[m] = r[i];
            q[m++] = -(use_f ? f.a + f.b * r[i] : g.a + g.b * r[i]) / den;
        }
        return m;
    }

    // The velocity at U on the curve: the tangent of {g1 = g2 = 0}, with grad h . Du = 1.
    bool velocity(const Vec3 &U, Vec3 &v) const {
        const Vec3 tau = cross(g1.grad(U), g2.grad(U));
        const double s = dot(h.grad(U), tau);
        if (!(std::fabs(s) > 1e-300)) return false;
        v = (1 / s) * tau;
        return true;
    }

    // Whether U (on a slice of the node, slice `skip` aside) lies in node n and, for a prism,
    // inside its sides.
    bool in_node(const Node &n, const Vec3 &U, int skip) const {
        for (int q = 0; q < 3; ++q)
            if (q != skip && (U[q] < n.lo[q] - kInside || U[q] > n.hi[q] + kInside)) return false;
        if (T.is_prism())
            for (int k = 0; k < 3; ++k)
                if (3 + k != skip && dot(T.side_g[k], U) > T.side_c[k] + kInside) return false;
        return true;
    }

    // Advances to the exit of node n: the earliest root, over the node's faces and a prism's
    // sides, that lies in the node and ahead. A root at the point the walk stands on is an exit
    // only if the ray heads out there (a corner); else it is where the walk came in. The faces
    // the path heads for are solved first; a face behind only where the velocity at the exit
    // found points to it (the path turned within the node), or where none was found.
    bool next(const Node &n, Segment &seg, int &axis) {
        if (linear) return next_linear(n, seg, axis);
        double t_best = INFINITY;
        Vec3 U_best, v;
        int i_best = -1;
        auto consider = [&](int id, const Vec3 &V, const Vec3 &g_out) {
            if (!in_node(n, V, id)) return;
            double tt;
            if (max_abs(V - U) <= kStall) {
                if (!(dot(g_out, Du) > 0)) return;
                tt = t;
            } else {
                tt = h.at(V);
                if (!(tt >= t)) return;
            }
            if (tt < t_best) {
                t_best = tt;
                U_best = V;
                i_best = id;
            }
        };
        auto face = [&](int a, int hi) {  // the node's face U_a = lo or hi
            const int o1 = a == 0 ? 1 : 0, o2 = a == 2 ? 1 : 2;
            const double c = hi ? n.hi[a] : n.lo[a];
            double p[2], q[2];
            const int m = solve(on_axis(g1, a, c), on_axis(g2, a, c), n.lo[o1] - kInside, n.hi[o1] + kInside, p, q);
            Vec3 g_out{};
            g_out[a] = hi ? 1 : -1;
            for (int r = 0; r < m; ++r) {
                Vec3 V;
                V[a] = c;
                V[o1] = p[r];
                V[o2] = q[r];
                consider(a, V, g_out);
            }
        };
        auto side = [&](int k) {  // the prism's side k, the edge from UV vertex k to k + 1
            const double *P0 = T.uv[k], *P1 = T.uv[(k + 1) % 3];
            const double eu = P1[0] - P0[0], ev = P1[1] - P0[1];
            double p[2], q[2];
            const int m = solve(on_side(g1, P0[0], P0[1], eu, ev), on_side(g2, P0[0], P0[1], eu, ev), -kInside,
                                1 + kInside, p, q);
            for (int r = 0; r < m; ++r) consider(3 + k, {P0[0] + p[r] * eu, P0[1] + p[r] * ev, q[r]}, T.side_g[k]);
        };
        // Which of the slices (faces 2a + hi, sides 6 + k) were solved.
        bool solved[9] = {};
        auto ahead_of = [&](const Vec3 &w, bool all) {
            for (int a = 0; a < 3; ++a)
                for (int hi = 0; hi < 2; ++hi)
                    if (!solved[2 * a + hi] && (all || (hi ? w[a] >= 0 : w[a] <= 0))) {
                        solved[2 * a + hi] = true;
                        face(a, hi);
                    }
            if (T.is_prism())
                for (int k = 0; k < 3; ++k)
                    if (!solved[6 + k] && (all || dot(T.side_g[k], w) >= 0)) {
                        solved[6 + k] = true;
                        side(k);
                    }
        };
        // First the one slice the straight prediction reaches first. Its root is the exit if every
        // coordinate (and a prism's side distance) moves the same way at both ends: a coordinate
        // monotonic between two points in the node cannot have crossed a face in between.
        // (What this misses, a coordinate that turns and turns back within one node, is an
        // inflection of the path at the scale of a voxel.)
        double s_first = INFINITY;
        int first = -1;
        for (int a = 0; a < 3; ++a)
            if (Du[a] != 0) {
                const double sa = ((Du[a] > 0 ? n.hi[a] : n.lo[a]) - U[a]) / Du[a];
                if (sa < s_first) s_first = sa, first = 2 * a + (Du[a] > 0);
            }
        if (T.is_prism())
            for (int k = 0; k < 3; ++k) {
                const double gv = dot(T.side_g[k], Du);
                if (gv > 0 && (T.side_c[k] - dot(T.side_g[k], U)) / gv < s_first)
                    s_first = (T.side_c[k] - dot(T.side_g[k], U)) / gv, first = 6 + k;
            }
        bool have_v = false;
        if (first >= 0) {
            solved[first] = true;
            if (first < 6)
                face(first / 2, first % 2);
            else
                side(first - 6);
            have_v = i_best >= 0 && velocity(U_best, v);
            bool monotonic = have_v;
            for (int a = 0; a < 3 && monotonic; ++a) monotonic = Du[a] != 0 && (Du[a] > 0) == (v[a] > 0);
            if (T.is_prism())
                for (int k = 0; k < 3 && monotonic; ++k) {
                    const double g0 = dot(T.side_g[k], Du), g1v = dot(T.side_g[k], v);
                    monotonic = g0 != 0 && (g0 > 0) == (g1v > 0);
                }
            if (!monotonic) {
                for (bool &x : solved) x = false;
                t_best = INFINITY;
                i_best = -1;
                have_v = false;
            }
        }
        if (!have_v) {  // every slice ahead, then those behind that the path turned to
            ahead_of(Du, false);
            have_v = i_best >= 0 && velocity(U_best, v);
            const int found = i_best;
            ahead_of(v, !have_v);
            if (i_best != found) have_v = i_best >= 0 && velocity(U_best, v);
        }
        if (have_v) {
            seg.t0 = t;
            seg.U0 = U;
            seg.J_inv = J_inv;
            j_start = j_here;
            have_prev = true;
            t_prev = t;
            Du_prev = Du;
            if (i_best < 3) {  // on the face, in the node
                const double c = U_best[i_best];
                for (int q2 = 0; q2 < 3; ++q2) U_best[q2] = std::clamp(U_best[q2], n.lo[q2], n.hi[q2]);
                U_best[i_best] = c;
            } else {
                U_best.z = std::clamp(U_best.z, n.lo.z, n.hi.z);
            }
            t = t_best;
            U = U_best;
            Du = v;
            j_here = false;
            seg.t1 = t;
            seg.U1 = U;
            axis = i_best;
            return true;
        }
        // No root: Newton from here, with J where the walk stands.
        ++fallbacks;
        if (!j_here && !inverse_jacobian(U, J_inv)) return false;
        j_here = true;
        if (!CurvedStepper::next(n, seg, axis)) return false;
        j_start = true;
        return true;
    }

    // The exit of node n along a straight path: the nearest face ahead (and side, in a prism).
    // J is constant: the walk's first J^-1 holds throughout, Du is J^-1 D.
    bool next_linear(const Node &n, Segment &seg, int &axis) {
        return straight_step(n, T.is_prism() ? &T : nullptr, Du, J_inv, t, U, seg, axis);
    }

    // Evaluates J at V (one evaluation) into its inverse Ji; false where J is singular.
    bool inverse_jacobian(const Vec3 &V, Mat3 &Ji) {
        Mat3 J;
        T.eval(V, nullptr, &J);
        ++evals;
        return inverse(J, Ji);
    }

    // J^-1 where the walk stands (a cone's level of detail reads it).
    void jacobian_here() {
        if (j_here) return;
        if (!inverse_jacobian(U, J_inv)) J_inv = Mat3::identity();
        j_here = true;
    }
    // J^-1 at both ends of the segment just stepped, for a sink that shades it.
    void jacobians(Segment &seg) {
        if (!j_start) {
            if (!inverse_jacobian(seg.U0, seg.J_inv)) seg.J_inv = Mat3::identity();
            j_start = true;
        }
        jacobian_here();
    }
};

// The straight stepper: the reference path of an affine cell, exact by division, no Newton.
struct StraightStepper {
    double t;
    Vec3 U, Du;
    Mat3 J_inv;
    int64_t evals = 0;

    void jacobian_here() {}
    void jacobians(Segment &) {}

    bool next(const Node &n, Segment &seg, int &axis) { return straight_step(n, nullptr, Du, J_inv, t, U, seg, axis); }
};

}  // namespace vtex

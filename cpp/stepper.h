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

// The straight stepper: the reference path of an affine cell, exact by division, no Newton.
struct StraightStepper {
    double t;
    Vec3 U, Du;
    Mat3 J_inv;
    int64_t evals = 0;

    bool next(const Node &n, Segment &seg, int &axis) {
        double s_best = INFINITY;
        int i_best = -1;
        double c_best = 0;
        for (int i = 0; i < 3; ++i) {
            double v = Du[i];
            if (v == 0) continue;
            double bound = v > 0 ? n.hi[i] : n.lo[i];
            double s = std::max(0.0, (bound - U[i]) / v);
            if (s < s_best) {
                s_best = s;
                i_best = i;
                c_best = bound;
            }
        }
        if (i_best < 0) return false;
        seg.t0 = t;
        seg.U0 = U;
        seg.J_inv = J_inv;
        t += s_best;
        U = U + s_best * Du;
        U[i_best] = c_best;
        seg.t1 = t;
        seg.U1 = U;
        axis = i_best;
        return true;
    }
};

}  // namespace vtex

#include "render.h"

#include <algorithm>
#include <atomic>
#include <stdexcept>
#include <string>

#include "parallel.h"
#include "reconstruct.h"

namespace vtex {

namespace {

constexpr double kOpaque = 1e-4;       // transmittance below which a ray stops (early termination)
constexpr double kSliceTol = 3e-4;     // Newton step (texel units) below which a crossing is accepted
constexpr double kInside = 1e-9;       // slack when checking that a crossing stayed in its node
constexpr double kSideSlack = 1e-9;    // texel units: a crossing this near a prism's side lies on it
constexpr double kSeam = 1e-6;  // relative to a cell's size: a neighbour's face point this far from the ray is off it
constexpr double kStall = 1e-7;  // texel units: a crossing moving the walk less goes nowhere
// The guards of a walk; past one, the walk ends and counts as stuck (Accum::stuck).
constexpr int kStallSteps = 16;  // crossings in a row that do not move the walk along the ray
constexpr int64_t kEvalsPerCrossing = 32;  // evaluations a walk may spend per crossing made (about 1.5
constexpr int64_t kEvalsAllowance = 4096;  // are usual), plus these for entries and a few hard crossings
constexpr int64_t kEvalsPerVisit = 64;  // and, per ray, these per cell visited (entries into cells)
constexpr double kShadowWeight = 2e-3;  // a voxel adding less to its pixel reuses the ray's last shadow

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

// The octree leaf holding U. Prisms read the texel periodically in (u, v): the leaf of
// U - floor(U) in its tile, ties on a tile border going the way Du points, as in locate.
inline Node locate_in(const Deformation &T, const Octree &tree, Vec3 U, Vec3 Du, int max_level = 1 << 30) {
    if (!T.is_prism()) return locate(tree, U, Du, max_level);
    Vec3 o{std::floor(U.x), std::floor(U.y), 0};
    if (U.x == o.x && Du.x < 0) o.x -= 1;
    if (U.y == o.y && Du.y < 0) o.y -= 1;
    Node n = locate(tree, U - o, Du, max_level);
    n.lo = n.lo + o;
    n.hi = n.hi + o;
    return n;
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

// Curved faces (tricubic and Barr cells) are cut into n x n bilinear patches, n a power of two
// up to kMaxPieces, the smallest whose patches stay within kFlatness x the face's size of the
// true face (sampled on a kProbe x kProbe grid): close enough that entries cost one or two
// Newton evaluations, and few patches for the many small cells of a shell.
constexpr int kMaxPieces = 32, kProbe = 9;
constexpr double kFlatness = 1e-3;

struct BoundaryHit {
    double t;
    int32_t prim;
    double p, q;
};

// ---------------------------------------------------------------------------------------
// Shading: Phong with the normal carried to scene space by J^-T (paper section 3).

double shadow_transmittance(const Scene &s, std::vector<BoundaryHit> &scratch, Vec3 P, Vec3 L, double dist, Accum &work,
                            int max_level = 1 << 30, double cone0 = 0);

bool mesh_closest(const Scene &s, Vec3 O, Vec3 D, double tmin, double &tmax, int32_t &prim) {
    bool found = false;
    s.meshes.walk(O, D, tmin, tmax, [&](int32_t i) {
        const Triangle &T = s.mesh_tris[i];
        double t, b1, b2;
        if (hit_triangle(T.a, T.b, T.c, O, D, tmin, tmax, t, b1, b2)) {
            tmax = t;
            prim = i;
            found = true;
        }
        return false;
    });
    return found;
}

bool mesh_any(const Scene &s, Vec3 O, Vec3 D, double tmin, double tmax) {
    bool found = false;
    s.meshes.walk(O, D, tmin, tmax, [&](int32_t i) {
        const Triangle &T = s.mesh_tris[i];
        double t, b1, b2;
        found = hit_triangle(T.a, T.b, T.c, O, D, tmin, tmax, t, b1, b2);
        return found;
    });
    return found;
}

// Every boundary hit in (tmin, tmax), appended to hits in no particular order.
void boundary_hits(const Scene &s, Vec3 O, Vec3 D, double tmin, double tmax, std::vector<BoundaryHit> &hits) {
    Vec3 invD{1 / D.x, 1 / D.y, 1 / D.z};
    s.boundary.walk(O, D, tmin, tmax, [&](int32_t i) {
        const Scene::BoundaryPrim &b = s.boundary_prims[i];
        if (!hit_box(b.box, O, invD, tmin, tmax)) return false;
        double t[2], p[2], q[2];
        int n = b.triangle ? hit_triangle(b.v[0], b.v[1], b.v[2], O, D, tmin, tmax, t[0], p[0], q[0])
                           : hit_bilinear(b.v, O, D, tmin, tmax, t, p, q);
        for (int k = 0; k < n; ++k) hits.push_back({t[k], i, b.p0 + p[k] * b.dp, b.q0 + q[k] * b.dq});
        return false;
    });
}

// Phong averaged over unit normals N[0..n), facing the viewer: one normal (paper section 3),
// or the visible normals of a voxel's ellipsoid (section 4), or their closed forms (`sg`):
// albedo * (ambient + sum_l c_l vis_l mean(max(N.L, 0))) + sum_l c_l vis_l k_s mean(1(N.L > 0) max(N.H, 0)^r).
// A light's visibility vis_l is vis_given[l] when given; else, when `work` is given, a shadow
// ray's (cast only if some normal faces the light; its evaluations and crossings are added to
// `work`); else 1.
Vec3 phong(const Scene &s, std::vector<BoundaryHit> &scratch, Vec3 P, const Vec3 *N, int n, const SggxView *sg, Vec3 d,
           Vec3 albedo, double ks, double shininess, Accum *work, const double *vis_given) {
    Vec3 c = albedo * s.ambient;
    for (size_t li = 0; li < s.lights.size(); ++li) {
        const Light &l = s.lights[li];
        Vec3 L;
        double dist = INFINITY;
        if (l.type == 0)
            L = l.v;
        else {
            L = l.v - P;
            dist = norm(L);
            L = (1 / dist) * L;
        }
        Vec3 H = normalize(d + L);
        double diff = 0, spec = 0;
        if (sg) {
            sggx_terms(*sg, L, shininess, diff, spec);
            n = 1;
        }
        for (int k = 0; k < n && !sg; ++k) {
            double nl = dot(N[k], L);
            if (nl <= 0) continue;
            diff += nl;
            if (ks > 0) spec += std::pow(std::max(0.0, dot(N[k], H)), shininess);
        }
        // No normal faces this light (the closed form's truncated diffuse can clamp to 0 while its
        // highlight is still lit, so both are asked).
        if (diff <= 0 && spec <= 0) continue;
        double vis = vis_given ? vis_given[li] : work ? shadow_transmittance(s, scratch, P, L, dist, *work) : 1.0;
        if (vis <= 0) continue;
        c = c + (vis * diff / n) * (albedo * l.color) + (vis * (ks * spec) / n) * l.color;
    }
    return c;
}

// ---------------------------------------------------------------------------------------
// Walking a cell: node to node along the ray, each step ending on an exact slice crossing.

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

struct Walk {
    const Scene &s;
    std::vector<BoundaryHit> &scratch;
    Vec3 O, D;
    bool shading;  // false for shadow rays: optical depth only
    Accum &acc;
    std::vector<Crossing> *record;
    Vec3 *normals = nullptr;  // room for the visible normals of one voxel (shading walks)
    int max_level = 1 << 30;  // deepest octree level walked (shadow rays stop coarser)
    double cone = 0;  // the ray's cone radius per unit of t (0: no level of detail)
    double cone0 = 0;  // and at t = 0 (shadow rays: the primary cone where they start)
    double *vis = nullptr;  // per light: the last visibility computed along this ray
    bool have_vis = false;
    size_t max_record = 0;  // crossings recorded at most (when record is set)
    // The walk's guards: it is stuck when it gave up; its budget counts its own evaluations
    // and crossings, those of the shadow rays it cast being taken out of acc's.
    bool stuck = false;
    void give_up() {  // a guard ends the walk, and the ray's result counts it
        stuck = true;
        ++acc.stuck;
    }
    int64_t visits = 0, shadow_evals = 0, shadow_crossings = 0;
    bool over_budget(int64_t stepper_evals) const {
        return acc.evals + stepper_evals - shadow_evals >
               kEvalsPerCrossing * (acc.crossings - shadow_crossings) + kEvalsAllowance + kEvalsPerVisit * visits;
    }
};

// Walks cell `ci` from the entry state of the stepper up to its exit (returned) or tmax.
// `exit_face` gets the face the ray left by, or -1 (stopped inside: opaque, tmax, or stuck).
template <class Stepper> double walk_cell(Walk &w, int ci, Stepper &st, double tmax, int &exit_face) {
    exit_face = -1;
    const Cell &cell = w.s.cells[ci];
    const Octree &tree = w.s.texels[cell.texel];
    if (w.acc.first_cell < 0 && w.shading) w.acc.first_cell = ci;
    ++w.visits;
    // A visit crosses each of the finest slices a few times at most (a curved ray may come
    // back), a prism's texel repeating over the cell's uv extent; and spends a few evaluations
    // per crossing. Past either, or stalled in place, the walk gives up, and says so.
    double span = cell.T.is_prism() ? 1 + std::max(cell.T.hi.x - cell.T.lo.x, cell.T.hi.y - cell.T.lo.y) : 1;
    // A twist or a bend turns the ray in texel space: each half turn may cross the slices again.
    const double *q = cell.T.p + kPlacementSize;
    if (cell.T.kind == Kind::Twist) span *= 1 + std::fabs(q[2]) / M_PI;
    if (cell.T.kind == Kind::Bend)  // bent over the part of [wmin, wmax] inside the cell
        span *= 1 + std::fabs(q[2]) * std::max(0.0, std::min(q[4], 1.0) - std::max(q[3], 0.0)) / M_PI;
    const int64_t max_crossings = int64_t(std::min(6 * std::ldexp(span, std::min(tree.depth, 40)), 1e15)) + 64;
    int stalled = 0;
    VoxelMemo &memo = VoxelMemo::of_thread();
    const uint64_t stamp = memo.new_stamp();  // this visit's entries (the tree is fixed in it)
    auto give_up = [&]() {
        w.give_up();
        return st.t;
    };
    Segment seg;
    for (int64_t n_cross = 0;; ++n_cross) {
        if (n_cross >= max_crossings || st.evals > kEvalsPerCrossing * n_cross + kEvalsAllowance ||
            w.over_budget(st.evals))
            return give_up();
        int max_level = w.max_level;
        double blend = 1;  // weight of the node walked against its parent (LOD between two levels)
        if (w.cone > 0 || w.cone0 > 0) {
            // The continuous level whose voxel is the cone's diameter in texel space, L + f: walk
            // level L + 1 and blend its values with its parent's (at L) by f, as a mipmap does
            // between two levels, so that the level does not switch abruptly along the view.
            double r =
                (w.cone0 + w.cone * st.t) * std::sqrt(std::max(max_eigen_sym(transpose(st.J_inv) * st.J_inv), 0.0));
            if (r > 0) {
                double level = std::max(0.0, -std::log2(2 * r));
                if (level < max_level) {
                    max_level = int(level) + 1;
                    blend = level - std::floor(level);
                }
            }
        }
        Node node = locate_in(cell.T, tree, st.U, st.Du, max_level);
        int axis = 0;
        int64_t e0 = st.evals;
        const Vec3 Du0 = st.Du;  // texel-space velocity where the segment starts
        if (!st.next(node, seg, axis)) return give_up();
        ++w.acc.crossings;
        if (w.record && w.record->size() < w.max_record)
            w.record->push_back({ci, axis, int32_t(st.evals - e0), seg.t1, seg.U1});
        // Crossings that do not move the walk: at a node's corner two or three come at one
        // point; many in a row mean the walk is caught there.
        if (max_abs(seg.U1 - seg.U0) <= kStall && (seg.t1 - seg.t0) * max_abs(st.Du) <= kStall) {
            if (++stalled >= kStallSteps) return give_up();
        } else {
            stalled = 0;
        }
        double t1 = std::min(seg.t1, tmax);
        Node parent{-1, 0, {}, {}};
        if (blend < 1 && node.level == max_level && node.level > 0)
            parent = locate_in(cell.T, tree, 0.5 * (seg.U0 + seg.U1), st.Du, node.level - 1);
        const double wf = parent.index >= 0 ? blend : 1, wc = 1 - wf;  // fine and coarse weights
        auto mix = [&](auto get) {  // a number of the node's record, blended with its parent's
            const double v = get(tree.node[node.index]);
            return parent.index >= 0 ? wf * v + wc * get(tree.node[parent.index]) : v;
        };
        // Trilinear reconstruction reads the neighbours too: a node adds nothing only when it and
        // they are empty (Octree::near).
        const bool smooth = w.s.settings.interpolation == Interpolation::Trilinear;
        const int grid = std::min(max_level, tree.depth);  // the level read (reconstruct.h)
        const bool empty = smooth ? !near_mask(tree, node.index, grid) &&
                                        (parent.index < 0 || !near_mask(tree, parent.index, grid - 1))
                                  : !(mix([](const NodeRecord &r) { return r.density; }) > 0);
        if (!empty && t1 > seg.t0) {
            // Optical depth in texel space: deformation does not change the micro-elements crossed.
            // With ellipsoids, the extinction along the texel-space direction w of the segment
            // is kappa rho sigma(w) / sigma_mean: sqrt(w^T P w) per unit of |w| (anisotropic occlusion).
            double frac = seg.t1 > seg.t0 ? (t1 - seg.t0) / (seg.t1 - seg.t0) : 0;
            Vec3 dU = seg.U1 - seg.U0;
            const Extinction ext = w.s.settings.shade == ShadeMode::Normal ? Extinction::Isotropic
                                   : w.s.settings.shade == ShadeMode::Auto ? Extinction::Auto
                                                                           : Extinction::Ellipsoid;
            // Lights and composites one piece of what the segment shows, `weight` its opacity
            // (within the segment, times its LOD level's weight); `ahead` sums those in front.
            double ahead = 0;
            bool cast = false;  // a step casts its shadow rays once: its pieces lie within a voxel
            auto shade = [&](const Piece &look, double weight) {
                if (!(weight > 0)) return;
                const Vec3 No = look.normal, albedo = look.albedo, d = -w.D;
                const double tm = seg.t0 + look.s * (seg.t1 - seg.t0);
                // J^-1 where the piece lies, between the segment's ends (a long segment through a
                // coarse leaf of a curved cell turns: its start's J would turn the normals wrong).
                Mat3 Ji;
                for (int r = 0; r < 3; ++r)
                    for (int q = 0; q < 3; ++q)
                        Ji.m[r][q] = (1 - look.s) * seg.J_inv.m[r][q] + look.s * st.J_inv.m[r][q];
                // Auto: the voxel's normal where it has one, else its ellipsoid (fibres have no normal).
                const ShadeMode model = w.s.settings.shade != ShadeMode::Auto ? w.s.settings.shade
                                        : dot(No, No) > 1e-12                 ? ShadeMode::Normal
                                                                              : ShadeMode::Ellipsoid;
                Vec3 c;
                int n_normals = 0;
                SggxView view;
                bool analytic = false;
                if (model != ShadeMode::Normal) {
                    float e[6];
                    for (int i = 0; i < 6; ++i) e[i] = float(look.ellipsoid[i]);
                    Mat3 Qs = transpose(Ji) * symmetric(e) * Ji;
                    if (model == ShadeMode::Sggx)
                        analytic = sggx_view(Qs, d, view);
                    else
                        n_normals = visible_normals(Qs, d, w.s.pattern, w.normals);
                }
                Vec3 P = w.O + tm * w.D;
                const double *vis = nullptr;
                if (w.s.settings.shadow_lod >= 0 && w.vis) {
                    // Curved shadow rays from the voxel, through every shell, at an octree level
                    // shadow_lod coarser than the voxel's; where this segment adds little to the
                    // pixel, or has cast them already, the last visibility of the ray is reused.
                    if (!w.have_vis || (!cast && w.acc.T * weight > kShadowWeight)) {
                        cast = true;
                        int level = std::max(0, node.level - w.s.settings.shadow_lod);
                        const int64_t evals0 = w.acc.evals, crossings0 = w.acc.crossings;
                        for (size_t k = 0; k < w.s.lights.size(); ++k) {
                            const Light &l = w.s.lights[k];
                            Vec3 L = l.type == 0 ? l.v : l.v - P;
                            double dist = l.type == 0 ? INFINITY : norm(L);
                            L = normalize(L);
                            // Start one shadow-level voxel towards the light: a voxel's own coarse
                            // node would otherwise shadow the surface it belongs to (acne).
                            // (At most a quarter texel: coarse trees and LOD would skip whole texels.)
                            double skip = std::min(std::ldexp(1.0, -level), 0.25) / std::max(norm(Ji * L), 1e-300);
                            // With LOD, the shadow ray also keeps the primary cone's radius at P.
                            w.vis[k] = skip >= dist ? 1.0
                                                    : shadow_transmittance(w.s, w.scratch, P + skip * L, L, dist - skip,
                                                                           w.acc, level, w.cone * tm);
                        }
                        w.have_vis = true;
                        w.shadow_evals += w.acc.evals - evals0;
                        w.shadow_crossings += w.acc.crossings - crossings0;
                    }
                    vis = w.vis;
                }
                if (n_normals > 0 || analytic) {
                    c = phong(w.s, w.scratch, P, w.normals, n_normals, analytic ? &view : nullptr, d, albedo,
                              cell.specular, cell.shininess, nullptr, vis);
                } else {
                    Vec3 Ns = dot(No, No) > 1e-12 ? normalize(transpose(Ji) * No) : d;
                    if (dot(Ns, d) < 0) Ns = -Ns;  // normals are undirected: face the viewer
                    c = phong(w.s, w.scratch, P, &Ns, 1, nullptr, d, albedo, cell.specular, cell.shininess, nullptr,
                              vis);
                }
                const double T = w.acc.T * (1 - ahead);  // in front of the piece
                w.acc.rgb = w.acc.rgb + (w.acc.T * weight) * c;
                ahead += weight;
                if (T > 0.5 && w.acc.T * (1 - ahead) <= 0.5) w.acc.depth = tm;
            };
            // The segment's opacity, its pieces shaded as they come. Between two LOD levels the
            // opacities are blended (as a mipmap blends filtered values), not the densities under the exp.
            double alpha;
            if (smooth) {
                // The curved path between the two crossings as the cubic (Hermite) through their
                // points and velocities, cut into chords that stay within 1/64 of a voxel of it
                // (the sag of one chord is |Du0 - Du1| dt / 8 for a quadratic path, and k chords
                // sag k^2 times less): a chord off the path reads the wrong voxels.
                const double dt = seg.t1 - seg.t0;
                const double sag = max_abs(st.Du - Du0) * dt / 8, h = std::ldexp(1.0, -grid);
                const int chords = sag > h / 64 ? int(std::min(256.0, std::ceil(std::sqrt(64 * sag / h)))) : 1;
                auto path = [&](double s) {  // the Hermite cubic at s in [0, 1]
                    const double s2 = s * s, s3 = s2 * s;
                    return (2 * s3 - 3 * s2 + 1) * seg.U0 + (s3 - 2 * s2 + s) * dt * Du0 + (-2 * s3 + 3 * s2) * seg.U1 +
                           (s3 - s2) * dt * st.Du;
                };
                auto opacity = [&](const Node &n, int level, double weight) {
                    double tau = 0;
                    for (int k = 0; k < chords; ++k) {
                        const double a = double(k) / chords, b = double(k + 1) / chords;
                        if (a >= frac) break;
                        const Vec3 A = chords == 1 ? seg.U0 : path(a), B = chords == 1 ? seg.U1 : path(b);
                        const double T_in = std::exp(-cell.kappa * tau);  // through the chords before
                        auto lit = [&](const Piece &p) {
                            Piece q = p;
                            q.s = a + p.s * (b - a);
                            shade(q, weight * T_in * p.alpha);
                        };
                        const double end = std::min(1.0, (frac - a) / (b - a));
                        tau += w.shading
                                   ? integrate_chord(tree, n, level, A, B - A, end, ext, cell.kappa, memo, stamp, lit)
                                   : integrate_chord(tree, n, level, A, B - A, end, ext, cell.kappa, memo, stamp);
                    }
                    return weight * (1 - std::exp(-cell.kappa * tau));
                };
                alpha = opacity(node, grid, wf);
                if (parent.index >= 0) alpha += opacity(parent, grid - 1, wc);
            } else {  // piecewise constant: the node's values throughout
                const double length = norm(dU);
                auto opacity = [&](int32_t k) {
                    return 1 - std::exp(-cell.kappa * frac * voxel_extinction(tree, k, dU, length, ext));
                };
                alpha = wf * opacity(node.index) + (parent.index >= 0 ? wc * opacity(parent.index) : 0.0);
                if (w.shading) {
                    Piece look;
                    look.s = 0.5 * frac;
                    for (int k = 0; k < 3; ++k) {
                        look.normal[k] = mix([k](const NodeRecord &r) { return r.normal[k]; });
                        look.albedo[k] = mix([k](const NodeRecord &r) { return r.albedo[k]; });
                    }
                    for (int k = 0; k < 6; ++k)
                        look.ellipsoid[k] = mix([k](const NodeRecord &r) { return r.ellipsoid[k]; });
                    shade(look, alpha);
                }
            }
            w.acc.T *= 1 - alpha;
            if (w.acc.T < kOpaque) {
                w.acc.T = 0;
                return t1;
            }
        }
        if (seg.t1 >= tmax) return tmax;
        // Leaving the cell: the crossing lies on its boundary and the ray points outwards.
        if (cell.T.is_prism()) {
            // A prism's side is an exit when the ray lies on it, or beyond it, heading out (it may
            // touch a side and curve back in). Every side is asked, not only the one crossed: near
            // a corner the crossing can land just past the other side, heading out through it,
            // while it heads in through the one crossed (the walk then stalled at the corner).
            int side = -1;
            double beyond = -kSideSlack;
            for (int k = 0; k < 3; ++k) {
                double e = dot(cell.T.side_g[k], st.U) - cell.T.side_c[k];
                if ((axis == 3 + k || e >= beyond) && dot(cell.T.side_g[k], st.Du) > 0) {
                    side = k;
                    beyond = std::max(e, beyond);
                }
            }
            if (side >= 0) {
                exit_face = side;
                return seg.t1;
            }
            if (axis >= 3) continue;
        }
        double c = st.U[axis];
        bool boundary = !cell.T.is_prism() || axis == 2;  // a prism's texel repeats in u, v
        if (boundary && ((c <= 0 && st.Du[axis] < 0) || (c >= 1 && st.Du[axis] > 0))) {
            exit_face = 2 * axis + (c >= 1 ? 1 : 0);
            return seg.t1;
        }
    }
}

// Refines a hit on a tessellated face to the true deformed face: Newton on (t, p, q). A ray
// near a cell edge may meet the neighbouring face instead: then go on across the edge.
bool refine_entry(const Deformation &T, Vec3 O, Vec3 D, int &face, double &t, double &p, double &q, Mat3 &J,
                  int64_t &evals) {
    constexpr double kEdge = 1e-9, kNear = 0.05;
    for (int faces_tried = 0; faces_tried < 3; ++faces_tried) {
        int a, a1, a2;
        face_axes(face, a, a1, a2);
        bool converged = false;
        for (int it = 0; it < 20 && !converged; ++it) {
            Vec3 X, x;
            T.eval(T.face_point(face, p, q), &X, &J);
            ++evals;
            if (!solve_columns(J.col(a1), J.col(a2), -D, O + t * D - X, x)) return false;
            p += x.x;
            q += x.y;
            t += x.z;
            Mat3 Ji;
            double speed = inverse(J, Ji) ? max_abs(Ji * D) : 1;
            converged = std::max(std::max(std::fabs(x.x), std::fabs(x.y)), std::fabs(x.z) * speed) < kSliceTol;
            if (std::fabs(p - 0.5) > 1 || std::fabs(q - 0.5) > 1) return false;  // ran off the face
        }
        if (!converged) return false;
        double out_p = std::max(-p, p - 1), out_q = std::max(-q, q - 1);
        if (out_p <= kEdge && out_q <= kEdge) return true;
        if (std::max(out_p, out_q) > kNear) return false;  // a different part of the boundary
        Vec3 U = T.face_point(face, std::clamp(p, 0.0, 1.0), std::clamp(q, 0.0, 1.0));
        int na = out_p >= out_q ? a1 : a2;
        double value = out_p >= out_q ? p : q;
        face = 2 * na + (value > 1 ? 1 : 0);
        face_axes(face, a, a1, a2);
        p = U[a1];
        q = U[a2];
    }
    return false;
}

// Whether P lies in cell ci (invT converges inside the cell, 1e-6 of slack); its U and J.
bool inside_cell(Walk &w, int ci, Vec3 P, Vec3 &U, Mat3 &J) {
    const Deformation &T = w.s.cells[ci].T;
    InverseResult r = inv_T(T, P, T.centre(), kSliceTol, 20, 0.25, false);
    w.acc.evals += r.evals;
    if (!r.converged || !T.contains(r.U, 1e-6)) return false;
    U = r.U;
    clamp_into(T, U);
    J = r.J;
    return true;
}

// The cell holding P, among those not yet used on this ray, or -1.
int locate_cell(Walk &w, Vec3 P, const std::vector<int32_t> &used, Vec3 &U, Mat3 &J) {
    int found = -1;
    const Vec3 probe{1, 1, 1};  // a zero-length ray: the boxes that contain P
    w.s.cell_bvh.walk(P, probe, 0.0, 0.0, [&](int32_t ci) {
        const Box &b = w.s.cell_boxes[ci];
        for (int a = 0; a < 3; ++a)
            if (P[a] < b.lo[a] || P[a] > b.hi[a]) return false;
        if (std::find(used.begin(), used.end(), ci) != used.end()) return false;
        if (!inside_cell(w, ci, P, U, J)) return false;
        found = ci;
        return true;
    });
    return found;
}

// Walks cell ci from (t, U) and on through shared faces into its neighbours, until the ray
// leaves through an outer face, stops, or reaches tmax. Each cell walked goes into `done`
// with the t it was left at, so that its later boundary hits before that are skipped.
void walk_connected(Walk &w, int ci, double t, Vec3 U, Mat3 J, double tmax,
                    std::vector<std::pair<int32_t, double>> &done, std::vector<int32_t> &seen) {
    const Scene &s = w.s;
    // A ray visits each cell a few times at most (a curved ray may come back into a cell).
    const size_t max_hops = 4 * s.cells.size() + 16;
    for (size_t hops = 0; ci >= 0; ++hops) {
        if (hops >= max_hops) return w.give_up();
        const Cell &cell = s.cells[ci];
        CurvedStepper st{cell.T, w.O, w.D, t};
        st.U = U;
        st.set_jacobian(J);
        if (cell.T.kind == Kind::Bend) {
            st.kinks[0] = cell.T.p[kPlacementSize + 3];
            st.kinks[1] = cell.T.p[kPlacementSize + 4];
        }
        int exit_face;
        double t_exit = walk_cell(w, ci, st, tmax, exit_face);
        w.acc.evals += st.evals;
        done.push_back({ci, t_exit});
        if (w.acc.T == 0 || exit_face < 0 || w.stuck) return;
        int next = cell.neighbor[exit_face];
        if (next < 0) return;
        // Enter the neighbour through its matching face: the same surface, at the same point.
        const Deformation &Tn = s.cells[next].T;
        int f_in = cell.neighbor_face[exit_face];
        if (cell.T.is_prism()) {  // (p, q) = (where along the edge, w); the neighbour may run it backwards
            const double (*uv)[2] = cell.T.uv;
            int k = exit_face, k1 = (k + 1) % 3;
            double eu = uv[k1][0] - uv[k][0], ev = uv[k1][1] - uv[k][1];
            double p =
                std::clamp(((st.U.x - uv[k][0]) * eu + (st.U.y - uv[k][1]) * ev) / (eu * eu + ev * ev), 0.0, 1.0);
            U = Tn.face_point(f_in, cell.neighbor_flip[exit_face] ? 1 - p : p, st.U.z);
        } else {  // same (p, q) on the opposite face
            U = st.U;
            U[exit_face / 2] = exit_face % 2 ? 0.0 : 1.0;
        }
        Vec3 X, g;
        double c;
        Tn.eval(U, &X, &J);
        ++w.acc.evals;
        // The shared face's point is the ray's only if the walk left exactly on that face: a
        // crossing near a corner may lie just past it. Then invT places it in the neighbour.
        const Vec3 X_ray = w.O + t_exit * w.D;
        const Box &box = s.cell_boxes[ci];
        bool located = false;  // the walk goes on in a cell found by where the point is
        if (norm(X - X_ray) > kSeam * norm(box.hi - box.lo)) {
            InverseResult r = inv_T(Tn, X_ray, U, kSliceTol, 20, 0.25, false);
            w.acc.evals += r.evals;
            if (r.converged && Tn.contains(r.U, 1e-6)) {
                U = r.U;
                clamp_into(Tn, U);
                J = r.J;
            } else {  // not in the neighbour either (a corner of three cells): whichever cell holds it
                next = locate_cell(w, X_ray, std::vector<int32_t>{ci}, U, J);
                // In no cell: the ray left the shell there (past a side near the base or the top,
                // through an outer face): later boundary hits take it up again, if it comes back.
                if (next < 0) return;
                located = true;
            }
        }
        Mat3 J_inv;
        if (!inverse(J, J_inv)) return;
        Tn.face_plane(f_in, g, c);
        if (!located && dot(g, J_inv * w.D) >= 0) return;  // grazing the shared face: no way in
        t = t_exit;
        ci = next;
        if (std::find(seen.begin(), seen.end(), ci) == seen.end()) seen.push_back(ci);
    }
}

// All cells along the ray in (tmin, tmax), front to back, composited into w.acc.
void march_cells(Walk &w, double tmin, double tmax) {
    const Scene &s = w.s;
    if (s.settings.mode == RayMode::Straight) {
        // Reference path: slab test in texel space, then an exact linear walk.
        std::vector<std::pair<double, int>> order;
        for (size_t ci = 0; ci < s.cells.size(); ++ci) {
            const Deformation &T = s.cells[ci].T;
            Vec3 U0 = T.A_inv * (w.O - T.b), Du = T.A_inv * w.D;
            double t0 = tmin, t1 = tmax;
            for (int a = 0; a < 3 && t0 <= t1; ++a) {
                double ta = (0 - U0[a]) / Du[a], tb = (1 - U0[a]) / Du[a];
                if (ta > tb) std::swap(ta, tb);
                if (Du[a] == 0) {
                    ta = U0[a] >= 0 && U0[a] <= 1 ? -INFINITY : INFINITY;
                    tb = -ta;
                }
                t0 = std::max(t0, ta);
                t1 = std::min(t1, tb);
            }
            if (t0 < t1) order.push_back({t0, int(ci)});
        }
        std::sort(order.begin(), order.end());
        for (auto [t0, ci] : order) {
            const Deformation &T = s.cells[ci].T;
            StraightStepper st{t0, T.A_inv * (w.O + t0 * w.D - T.b), T.A_inv * w.D, T.A_inv};
            for (int a = 0; a < 3; ++a) st.U[a] = std::clamp(st.U[a], 0.0, 1.0);
            int exit_face;
            walk_cell(w, ci, st, tmax, exit_face);
            w.acc.evals += st.evals;
            if (w.acc.T == 0 || w.stuck) return;
        }
        return;
    }
    // Hits are collected beyond tmax too: a cell whose only hit lies past the end of the
    // segment (a mesh or a point light inside it) still contains the ray's origin.
    size_t base = w.scratch.size();
    boundary_hits(s, w.O, w.D, tmin, INFINITY, w.scratch);
    std::sort(w.scratch.begin() + base, w.scratch.end(),
              [](const BoundaryHit &x, const BoundaryHit &y) { return x.t < y.t; });
    std::vector<std::pair<int32_t, double>> done;  // cells walked on this ray, and where they were left
    std::vector<int32_t> seen;  // cells with a hit used (walked, or tried from inside)
    for (size_t h = base; h < w.scratch.size(); ++h) {
        BoundaryHit hit = w.scratch[h];
        const Scene::BoundaryPrim &bt = s.boundary_prims[hit.prim];
        bool first_hit = std::find(seen.begin(), seen.end(), bt.cell) == seen.end(), skip = false;
        for (auto &[c, t_exit] : done)
            if (c == bt.cell && hit.t <= t_exit + 1e-9 * (s.extent + std::fabs(t_exit))) skip = true;
        if (skip) continue;
        // Faces are oriented outwards (det J > 0): a hit whose face points along the ray is an
        // exit. The first hit of a cell being an exit means the ray starts inside it.
        // the patch normal dP/dp x dP/dq at the hit
        double hp = (hit.p - bt.p0) / bt.dp, hq = (hit.q - bt.q0) / bt.dq;
        Vec3 E = bt.v[3] - bt.v[2] - bt.v[1] + bt.v[0];
        Vec3 n_f = cross(bt.v[1] - bt.v[0] + hq * E, bt.v[2] - bt.v[0] + hp * E);
        double facing = bt.sign * dot(n_f, w.D) / (norm(n_f) + 1e-300);
        const Cell &cell = s.cells[bt.cell];
        double t = tmin;
        Vec3 U;
        Mat3 J;
        bool start_inside = false;
        if (facing > 1e-3) {
            if (!first_hit) continue;  // an exit of a cell whose walk ended early
            start_inside = true;
        } else {
            if (hit.t >= tmax) {  // an entry beyond the end of the segment: the origin is outside
                seen.push_back(bt.cell);
                continue;
            }
            double p = hit.p, q = hit.q;
            int face = bt.face;
            t = hit.t;
            // Every face of a prism is its patch exactly: no refinement, only J at the hit.
            if (!cell.T.is_prism() && !refine_entry(cell.T, w.O, w.D, face, t, p, q, J, w.acc.evals)) continue;
            if (t >= tmax || t <= tmin) continue;
            clamp_to_face(cell.T, face, p, q);
            U = cell.T.face_point(face, p, q);
            if (cell.T.is_prism()) {
                cell.T.eval(U, nullptr, &J);
                ++w.acc.evals;
            }
            Mat3 J_inv;
            Vec3 g;
            double c;
            cell.T.face_plane(face, g, c);
            bool inward = inverse(J, J_inv) && dot(g, J_inv * w.D) < 0;
            if (!inward) {  // grazing: the refined face says exit after all
                if (!first_hit) continue;
                start_inside = true;
            }
        }
        seen.push_back(bt.cell);
        int ci = bt.cell;
        if (start_inside) {  // walk from the origin, found by invT
            t = tmin;
            if (!inside_cell(w, ci, w.O + tmin * w.D, U, J)) {
                // The origin lies in another cell of the same shell (the ray left through this
                // one's outer face after crossing shared ones): find it.
                ci = locate_cell(w, w.O + tmin * w.D, seen, U, J);
                if (ci < 0) continue;
                seen.push_back(ci);
            }
        }
        walk_connected(w, ci, t, U, J, tmax, done, seen);
        if (w.acc.T == 0 || w.stuck) break;
    }
    w.scratch.resize(base);
}

double shadow_transmittance(const Scene &s, std::vector<BoundaryHit> &scratch, Vec3 P, Vec3 L, double dist, Accum &work,
                            int max_level, double cone0) {
    double eps = 1e-7 * (s.extent + max_abs(P));
    if (mesh_any(s, P, L, eps, dist)) return 0;
    Accum acc;
    Walk w{s, scratch, P, L, false, acc, nullptr};
    w.max_level = max_level;
    w.cone0 = cone0;  // a cylinder of the primary cone's radius at P (the light is far, or a point)
    march_cells(w, eps, dist);
    work.evals += acc.evals;  // every evaluation counts, shadow rays' too
    work.crossings += acc.crossings;
    work.stuck += acc.stuck;
    return acc.T;
}

Accum trace(const Scene &s, Vec3 O, Vec3 D, std::vector<BoundaryHit> &scratch, std::vector<Crossing> *record,
            double cone = 0, size_t max_record = 0) {
    Accum acc;
    int32_t prim = -1;
    double tmax = INFINITY;
    bool mesh = mesh_closest(s, O, D, 0, tmax, prim);
    Vec3 normals[kMaxEllipseSamples];
    double vis[kMaxLights];
    Walk w{s, scratch, O, D, true, acc, record, normals};
    w.vis = vis;
    w.cone = cone;
    w.max_record = max_record;
    march_cells(w, 0, tmax);
    if (acc.T > 0 && mesh) {
        const Triangle &tri = s.mesh_tris[prim];
        const float *m = &s.mesh_material[5 * size_t(prim)];
        Vec3 N = normalize(cross(tri.b - tri.a, tri.c - tri.a)), P = O + tmax * D;
        if (dot(N, D) > 0) N = -N;
        P = P + (1e-7 * (s.extent + max_abs(P))) * N;  // lift off the surface before casting shadow rays
        Vec3 c = phong(s, scratch, P, &N, 1, nullptr, -D, Vec3{m[0], m[1], m[2]}, m[3], m[4], &acc, nullptr);
        acc.rgb = acc.rgb + acc.T * c;
        if (acc.T > 0.5) acc.depth = tmax;
        acc.T = 0;
    }
    return acc;
}

}  // namespace

void Scene::finalize() {
    for (Octree &o : texels) {
        o.child = node_child.data();
        o.node = node_record.data();
        o.depth = 0;  // by a walk over the nodes, each once: the guards of a walk scale with it
        std::vector<char> seen_node(node_child.size(), 0);
        std::vector<std::pair<int32_t, int>> stack{{o.root, 0}};
        while (!stack.empty()) {
            auto [node, level] = stack.back();
            stack.pop_back();
            if (seen_node[node]) continue;
            seen_node[node] = 1;
            o.depth = std::max(o.depth, level);
            if (o.child[node] >= 0)
                for (int k = 0; k < 8; ++k) stack.push_back({o.child[node] + k, level + 1});
        }
    }
    // Trilinear reconstruction reads the voxels around a node: which of its 26 neighbours hold
    // density (Octree::near), so that a walk skips the empty ones without reading them.
    node_near.assign(node_child.size(), ~uint64_t(0));
    if (settings.interpolation == Interpolation::Trilinear)
        for (const Octree &o : texels) near_masks(o, node_near);
    for (Octree &o : texels) o.near = node_near.data();
    pattern = half_disc_pattern(std::max(1, settings.shade_samples / 2));
    boundary_prims.clear();
    cell_boxes.assign(cells.size(), Box{});
    std::vector<Box> boxes;
    // Whether dP/dp x dP/dq of a primitive points out of its cell: compared, at the patch's
    // centre, with the scene-space normal J^-T g of the face's plane.
    auto orient = [](const Deformation &T, BoundaryPrim &b) {
        double pc = b.triangle ? 1.0 / 3 : b.p0 + 0.5 * b.dp, qc = b.triangle ? 1.0 / 3 : b.q0 + 0.5 * b.dq;
        Vec3 E = b.v[3] - b.v[2] - b.v[1] + b.v[0];
        Vec3 n_f = cross(b.v[1] - b.v[0] + 0.5 * E, b.v[2] - b.v[0] + 0.5 * E), g;
        double c;
        Mat3 J, Ji;
        T.eval(T.face_point(b.face, pc, qc), nullptr, &J);
        T.face_plane(b.face, g, c);
        if (inverse(J, Ji))
            b.sign = dot(n_f, transpose(Ji) * g) < 0 ? -1 : 1;
        else
            b.sign = b.face % 2 ? 1 : -1;  // singular at the centre: the cube's face parity
    };
    if (lights.size() > size_t(kMaxLights))
        throw std::invalid_argument("at most " + std::to_string(kMaxLights) + " lights");
    for (size_t ci = 0; ci < cells.size(); ++ci) {
        const Deformation &T = cells[ci].T;
        Box &cell_box = cell_boxes[ci];
        for (int f = 0; f < 6; ++f) {  // a shell is one kind of cell, one layer thick
            int nb = cells[ci].neighbor[f];
            if (nb < 0) continue;
            if (cells[nb].T.is_prism() != T.is_prism())
                throw std::invalid_argument("cell " + std::to_string(ci) + " and its neighbour " + std::to_string(nb) +
                                            " are of different kinds (prism and hexahedron)");
            if (T.is_prism() && f >= 3)
                throw std::invalid_argument("cell " + std::to_string(ci) +
                                            ": a prism has neighbours across its "
                                            "sides (faces 0, 1, 2) only");
        }
        if (T.is_prism()) {
            // Exact faces: three bilinear sides and two flat end triangles; the cell lies in
            // the convex hull of its six corners (X is a convex blend of them).
            for (int f : {0, 1, 2, 4, 5}) {
                bool tri = f >= 4;
                BoundaryPrim b{int32_t(ci), f, true, tri, 1, {}, {}, 0, 0, 1, 1};
                const double pq[4][2] = {{0, 0}, {1, 0}, {0, 1}, {1, 1}};
                for (int v = 0; v < (tri ? 3 : 4); ++v) {
                    T.eval(T.face_point(f, pq[v][0], pq[v][1]), &b.v[v], nullptr);
                    b.box.grow(b.v[v]);
                }
                if (tri) b.v[3] = b.v[1] + b.v[2] - b.v[0];
                cell_box.grow(b.box);
                if (cells[ci].neighbor[f] >= 0) continue;
                orient(T, b);
                boundary_prims.push_back(b);
                boxes.push_back(b.box);
            }
            // The neighbour's side over the same edge: the one whose ends are ours.
            for (int k = 0; k < 3; ++k) {
                int nb = cells[ci].neighbor[k];
                if (nb < 0) continue;
                const Deformation &Tn = cells[nb].T;
                Vec3 a, b, at, bt;  // the edge's ends at the base and at the top
                T.eval(T.face_point(k, 0, 0), &a, nullptr);
                T.eval(T.face_point(k, 1, 0), &b, nullptr);
                T.eval(T.face_point(k, 0, 1), &at, nullptr);
                T.eval(T.face_point(k, 1, 1), &bt, nullptr);
                double best = INFINITY;
                for (int k2 = 0; k2 < 3 && Tn.is_prism(); ++k2) {
                    Vec3 c0, c1, c0t, c1t;
                    Tn.eval(Tn.face_point(k2, 0, 0), &c0, nullptr);
                    Tn.eval(Tn.face_point(k2, 1, 0), &c1, nullptr);
                    Tn.eval(Tn.face_point(k2, 0, 1), &c0t, nullptr);
                    Tn.eval(Tn.face_point(k2, 1, 1), &c1t, nullptr);
                    for (int flip = 0; flip < 2; ++flip) {
                        double d = flip ? norm(c0 - b) + norm(c1 - a) + norm(c0t - bt) + norm(c1t - at)
                                        : norm(c0 - a) + norm(c1 - b) + norm(c0t - at) + norm(c1t - bt);
                        if (d < best) {
                            best = d;
                            cells[ci].neighbor_face[k] = int8_t(k2);
                            cells[ci].neighbor_flip[k] = flip;
                        }
                    }
                }
                // Looser than Shell's check of a given table (1e-6 of the face's size per coordinate),
                // so that what it accepts is found here.
                if (!(best <= 1e-5 * (norm(b - a) + norm(at - a)) + 1e-11 * max_abs(a)))
                    throw std::invalid_argument("cell " + std::to_string(ci) + ": neighbour " + std::to_string(nb) +
                                                " has no side over the same edge");
            }
            Vec3 margin = 1e-9 * (cell_box.hi - cell_box.lo);
            cell_box.lo = cell_box.lo - margin;
            cell_box.hi = cell_box.hi + margin;
            continue;
        }
        bool bilinear = T.kind == Kind::Affine || T.kind == Kind::Trilinear;
        for (int f = 0; f < 6; ++f) {
            // The face sampled on a kProbe x kProbe grid: the cell's box, and how curved it is.
            Vec3 X[kProbe][kProbe];
            for (int j = 0; j < kProbe; ++j)
                for (int i = 0; i < kProbe; ++i) {
                    T.eval(T.face_point(f, double(i) / (kProbe - 1), double(j) / (kProbe - 1)), &X[i][j], nullptr);
                    cell_box.grow(X[i][j]);
                }
            if (cells[ci].neighbor[f] >= 0) continue;  // shared with a neighbour: not outer boundary
            int n = 1;
            if (!bilinear) {
                Box fb;
                for (auto &row : X)
                    for (Vec3 x : row) fb.grow(x);
                double size = norm(fb.hi - fb.lo);
                // Largest distance of the probe points from the bilinear pieces of an m x m cut.
                auto deviation = [&](int m) {
                    int step = (kProbe - 1) / m;
                    double worst = 0;
                    for (int j = 0; j < kProbe; ++j)
                        for (int i = 0; i < kProbe; ++i) {
                            int i0 = std::min(i / step, m - 1) * step, j0 = std::min(j / step, m - 1) * step;
                            double a = double(i - i0) / step, b = double(j - j0) / step;
                            Vec3 bil = (1 - a) * (1 - b) * X[i0][j0] + a * (1 - b) * X[i0 + step][j0] +
                                       (1 - a) * b * X[i0][j0 + step] + a * b * X[i0 + step][j0 + step];
                            worst = std::max(worst, norm(bil - X[i][j]));
                        }
                    return worst;
                };
                const double tol = kFlatness * size;
                double dev = deviation(2);
                n = 2;
                if (dev > tol) {
                    dev = deviation(4);
                    n = 4;
                }
                while (dev > tol && n < kMaxPieces) {  // beyond the probe: deviations shrink as 1/n^2
                    n *= 2;
                    dev /= 4;
                }
            }
            for (int j = 0; j < n; ++j)
                for (int i = 0; i < n; ++i) {
                    double p0 = double(i) / n, q0 = double(j) / n, d = 1.0 / n;
                    BoundaryPrim b{int32_t(ci), f, bilinear, false, 1, {}, {}, p0, q0, d, d};
                    const double pq[4][2] = {{p0, q0}, {p0 + d, q0}, {p0, q0 + d}, {p0 + d, q0 + d}};
                    for (int v = 0; v < 4; ++v) {
                        T.eval(T.face_point(f, pq[v][0], pq[v][1]), &b.v[v], nullptr);
                        b.box.grow(b.v[v]);  // a bilinear patch lies in the convex hull of its corners
                    }
                    orient(T, b);
                    boundary_prims.push_back(b);
                    boxes.push_back(b.box);
                }
        }
        // Curved faces may bulge between probe points: a margin keeps the box around the cell.
        Vec3 margin = (bilinear ? 1e-9 : 0.02) * (cell_box.hi - cell_box.lo);
        cell_box.lo = cell_box.lo - margin;
        cell_box.hi = cell_box.hi + margin;
    }
    Box all;
    for (const Box &b : cell_boxes) all.grow(b);
    if (cells.empty())
        for (const Triangle &t : mesh_tris)
            for (const Vec3 &v : {t.a, t.b, t.c}) all.grow(v);
    extent = all.lo.x <= all.hi.x && norm(all.hi - all.lo) > 0 ? norm(all.hi - all.lo) : 1;
    cell_bvh.build(cell_boxes);
    boundary.build(boxes);
    boxes.clear();
    for (const Triangle &t : mesh_tris) {
        Box box;
        box.grow(t.a);
        box.grow(t.b);
        box.grow(t.c);
        boxes.push_back(box);
    }
    meshes.build(boxes);
}

void sample_points(const Scene &s, const double *P, size_t n, int threads, float *density, float *albedo, int32_t *cell,
                   double *U) {
    std::atomic<size_t> next{0};
    constexpr size_t kChunk = 4096;
    auto worker = [&]() {
        for (size_t start; (start = next.fetch_add(kChunk)) < n;)
            for (size_t i = start; i < std::min(n, start + kChunk); ++i) {
                Vec3 X{P[3 * i], P[3 * i + 1], P[3 * i + 2]}, Ui;
                int32_t found = -1;
                s.cell_bvh.walk(X, Vec3{1, 1, 1}, 0.0, 0.0, [&](int32_t ci) {
                    const Box &b = s.cell_boxes[ci];
                    for (int a = 0; a < 3; ++a)
                        if (X[a] < b.lo[a] || X[a] > b.hi[a]) return false;
                    const Deformation &T = s.cells[ci].T;
                    InverseResult r = inv_T(T, X, T.centre(), 1e-9, 30, 0.25, true);
                    if (!r.converged || !T.contains(r.U, 1e-9)) return false;
                    found = ci;
                    Ui = r.U;
                    return true;
                });
                cell[i] = found;
                float rho = 0, al[3] = {0, 0, 0};
                if (found >= 0) {
                    const Cell &c = s.cells[found];
                    const Octree &tree = s.texels[c.texel];
                    if (s.settings.interpolation == Interpolation::Trilinear) {
                        Vec3 a;
                        rho = float(sample_trilinear(tree, Ui, tree.depth, a));
                        for (int k = 0; k < 3; ++k) al[k] = float(a[k]);
                    } else {
                        Node node = locate_in(c.T, tree, Ui, Vec3{});
                        rho = tree.node[node.index].density;
                        for (int k = 0; k < 3; ++k) al[k] = tree.node[node.index].albedo[k];
                    }
                } else {
                    Ui = Vec3{NAN, NAN, NAN};
                }
                density[i] = rho;
                for (int k = 0; k < 3; ++k) {
                    albedo[3 * i + k] = al[k];
                    U[3 * i + k] = Ui[k];
                }
            }
    };
    run_workers(threads, (long long)((n + kChunk - 1) / kChunk), worker);
}

Accum trace_ray(const Scene &scene, Vec3 O, Vec3 D, std::vector<Crossing> *record, size_t max_record) {
    std::vector<BoundaryHit> scratch;
    return trace(scene, O, normalize(D), scratch, record, 0, max_record);
}

// A hash of (pixel, sample, seed) to [0, 1): jitter that does not depend on the thread.
inline double jitter(uint32_t x, uint32_t y, uint32_t k, uint32_t seed, uint32_t axis) {
    uint32_t h = x * 0x8da6b343u ^ y * 0xd8163841u ^ k * 0xcb1ab31fu ^ seed * 0x165667b1u ^ axis * 0x27d4eb2fu;
    h ^= h >> 16;
    h *= 0x7feb352du;
    h ^= h >> 15;
    h *= 0x846ca68bu;
    h ^= h >> 16;
    return (h >> 8) * (1.0 / 16777216.0);
}

namespace {

// What a pixel's samples add up to.
struct PixelSum {
    Vec3 rgb;
    double alpha = 0, evals = 0, crossings = 0, depth = INFINITY, first = -1, stuck = 0;
    int samples = 0;

    void write(size_t p, float *rgba, float *aov) const {
        const double inv = 1.0 / samples;
        rgba[4 * p + 0] = float(inv * rgb.x);
        rgba[4 * p + 1] = float(inv * rgb.y);
        rgba[4 * p + 2] = float(inv * rgb.z);
        rgba[4 * p + 3] = float(inv * alpha);
        float *out = aov + kAovs * p;
        out[0] = float(depth);
        out[1] = float(evals);
        out[2] = float(crossings);
        out[3] = float(first);
        out[4] = float(stuck);
    }
};

// Traces pixel (x, y) with k x k samples: the pixel's centre when k = 1, else stratified and
// jittered by a hash of the pixel, the sample and the seed. Row 0 is the top. Each ray's cone
// is half a sample wide (lod times half a pixel over k, per unit of distance).
PixelSum trace_pixel(const Scene &s, int width, int height, int x, int y, int k, std::vector<BoundaryHit> &scratch) {
    const Camera &cam = s.camera;
    const double aspect = double(width) / height, cone = s.settings.lod * cam.tan_half_fov / height / k;
    PixelSum sum;
    for (int j = 0; j < k; ++j)
        for (int i = 0; i < k; ++i) {
            double ox = k == 1 ? 0.5 : (i + jitter(x, y, j * k + i, s.settings.seed, 0)) / k;
            double oy = k == 1 ? 0.5 : (j + jitter(x, y, j * k + i, s.settings.seed, 1)) / k;
            double sx = (2 * (x + ox) / width - 1) * cam.tan_half_fov * aspect;
            double sy = (1 - 2 * (y + oy) / height) * cam.tan_half_fov;
            Vec3 D = normalize(cam.forward + sx * cam.right + sy * cam.up);
            Accum a = trace(s, cam.eye, D, scratch, nullptr, cone);
            sum.rgb = sum.rgb + a.rgb + a.T * s.background;
            sum.alpha += 1 - a.T;
            sum.evals += a.evals;
            sum.crossings += a.crossings;
            sum.stuck += a.stuck;
            if (i == 0 && j == 0) {
                sum.depth = a.depth;
                sum.first = a.first_cell;
            }
        }
    sum.samples = k * k;
    return sum;
}

// Runs pixel(x, y) over rows [y0, y1) of a width-wide image on `threads` workers, 16 x 16 tiles.
template <class F> void over_tiles(int width, int y0, int y1, int threads, F &&pixel) {
    constexpr int kTile = 16;
    const int tiles_x = (width + kTile - 1) / kTile, tiles_y = (y1 - y0 + kTile - 1) / kTile;
    std::atomic<int> next{0};
    run_workers(threads, (long long)tiles_x * tiles_y, [&]() {
        std::vector<BoundaryHit> scratch;
        for (int tile; (tile = next.fetch_add(1)) < tiles_x * tiles_y;) {
            const int tx = tile % tiles_x, ty = tile / tiles_x;
            for (int y = y0 + ty * kTile; y < std::min(y1, y0 + (ty + 1) * kTile); ++y)
                for (int x = tx * kTile; x < std::min(width, (tx + 1) * kTile); ++x) pixel(x, y, scratch);
        }
    });
}

}  // namespace

void render_rows(const Scene &s, int width, int height, int y0, int y1, int threads, float *rgba, float *aov) {
    const int k = std::max(1, int(std::lround(std::sqrt(double(s.settings.spp)))));  // k x k strata
    if (s.settings.refine <= 0 || k == 1) {  // every pixel gets its k x k samples
        over_tiles(width, y0, y1, threads, [&](int x, int y, std::vector<BoundaryHit> &scratch) {
            trace_pixel(s, width, height, x, y, k, scratch).write(size_t(y) * width + x, rgba, aov);
        });
        return;
    }
    // Adaptive: one sample at each pixel's centre, over the rows and one more above and below
    // (so that a band of rows decides as the whole image does); then k x k samples where a
    // pixel differs from one of its four neighbours by more than `refine` in a channel.
    const int ya = std::max(0, y0 - 1), yb = std::min(height, y1 + 1);
    std::vector<PixelSum> first(size_t(yb - ya) * width);
    over_tiles(width, ya, yb, threads, [&](int x, int y, std::vector<BoundaryHit> &scratch) {
        first[size_t(y - ya) * width + x] = trace_pixel(s, width, height, x, y, 1, scratch);
    });
    const double refine = s.settings.refine;
    auto differs = [&](const PixelSum &a, int x, int y) {
        if (x < 0 || x >= width || y < ya || y >= yb) return false;
        const PixelSum &b = first[size_t(y - ya) * width + x];
        return std::fabs(a.rgb.x - b.rgb.x) > refine || std::fabs(a.rgb.y - b.rgb.y) > refine ||
               std::fabs(a.rgb.z - b.rgb.z) > refine || std::fabs(a.alpha - b.alpha) > refine;
    };
    over_tiles(width, y0, y1, threads, [&](int x, int y, std::vector<BoundaryHit> &scratch) {
        const PixelSum &c = first[size_t(y - ya) * width + x];
        PixelSum out = c;
        if (differs(c, x - 1, y) || differs(c, x + 1, y) || differs(c, x, y - 1) || differs(c, x, y + 1)) {
            out = trace_pixel(s, width, height, x, y, k, scratch);
            out.evals += c.evals;  // the work of the centre's sample counts too
            out.crossings += c.crossings;
            out.stuck += c.stuck;
            out.depth = c.depth;
            out.first = c.first;
        }
        out.write(size_t(y) * width + x, rgba, aov);
    });
}

}  // namespace vtex

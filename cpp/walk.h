// The walk along one ray: through the cells the ray meets, front to back (entering them by the
// boundary, boundary.h), and in each cell node to node of its texel's octree (stepper.h),
// integrating optical depth and handing what each segment holds to a sink: the integrator's
// shading sink (render.cpp) lights and composites it, a shadow ray's Transmittance keeps only
// the optical depth. As pbrt's majorant iterator takes a callback and OpenVDB's HDDA a tester,
// the walk knows nothing of shading.
#pragma once
#include <algorithm>
#include <cmath>
#include <vector>
#include "boundary.h"
#include "reconstruct.h"
#include "octree.h"
#include "scene.h"
#include "stepper.h"

namespace vtex {

constexpr double kOpaque = 1e-4;       // transmittance below which a ray stops (early termination)
constexpr double kSeam = 1e-6;  // relative to a cell's size: a neighbour's face point this far from the ray is off it
// The guards of a walk; past one, the walk ends and counts as stuck (Accum::stuck).
constexpr int kStallSteps = 16;  // crossings in a row that do not move the walk along the ray
constexpr int64_t kEvalsPerCrossing = 32;  // evaluations a walk may spend per crossing made (about 1.5
constexpr int64_t kEvalsAllowance = 4096;  // are usual), plus these for entries and a few hard crossings
constexpr int64_t kEvalsPerVisit = 64;  // and, per ray, these per cell visited (entries into cells)
constexpr double kShadowWeight = 2e-3;  // a voxel adding less to its pixel reuses the ray's last shadow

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

struct Walk {
    const Scene &s;
    std::vector<BoundaryHit> &scratch;
    Vec3 O, D;
    Accum &acc;
    std::vector<Crossing> *record = nullptr;
    int max_level = 1 << 30;  // deepest octree level walked (shadow rays stop coarser)
    double cone = 0;  // the ray's cone radius per unit of t (0: no level of detail)
    double cone0 = 0;  // and at t = 0 (shadow rays: the primary cone where they start)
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

// A sink takes what the walk crosses. For each segment that holds matter, in order along the ray:
//   begin(w, cell, node, seg, J_inv1)  the segment (J_inv1: J^-1 at its end), before its pieces;
//   piece(w, piece, weight)            each piece it shows, front to back, `weight` the piece's
//                                      opacity in the pixel's terms (only when Sink::kShades);
//   end(w, t1)                         after w.acc.T took the segment's opacity (t1: where it ends).
// kShades false also skips the per-piece work of reconstruction (optical depth only).
struct Transmittance {
    static constexpr bool kShades = false;
    void begin(const Walk &, const Cell &, const Node &, const Segment &, const Mat3 &) {}
    void piece(Walk &, const Piece &, double) {}
    void end(const Walk &, double) {}
};

// Whether P lies in cell ci (invT converges inside the cell, 1e-6 of slack); its U and J.
bool inside_cell(Walk &w, int ci, Vec3 P, Vec3 &U, Mat3 &J);
// The cell holding P, among those not yet used on this ray ([used, used_end)), or -1.
int locate_cell(Walk &w, Vec3 P, const int32_t *used, const int32_t *used_end, Vec3 &U, Mat3 &J);

// A list on the stack up to N entries, on the heap past them: a ray meets few cells, and a
// walk should not allocate per ray (threads would queue on the allocator).
template <class T, size_t N> class SmallList {
public:
    void push_back(const T &v) {
        if (!spilled_ && n_ < N) {
            local_[n_++] = v;
            return;
        }
        if (!spilled_) heap_.assign(local_, local_ + n_);
        spilled_ = true;
        heap_.push_back(v);
        ++n_;
    }
    T *begin() { return spilled_ ? heap_.data() : local_; }
    T *end() { return begin() + n_; }
    const T *begin() const { return spilled_ ? heap_.data() : local_; }
    const T *end() const { return begin() + n_; }

private:
    T local_[N];
    std::vector<T> heap_;
    size_t n_ = 0;
    bool spilled_ = false;
};
using CellsLeft = SmallList<std::pair<int32_t, double>, 16>;  // cells walked on a ray, and where they were left
using CellsSeen = SmallList<int32_t, 16>;

// Walks cell `ci` from the entry state of the stepper up to its exit (returned) or tmax.
// `exit_face` gets the face the ray left by, or -1 (stopped inside: opaque, tmax, or stuck).
template <class Sink, class Stepper>
double walk_cell(Walk &w, Sink &sink, int ci, Stepper &st, double tmax, int &exit_face) {
    exit_face = -1;
    const Cell &cell = w.s.cells[ci];
    const Octree &tree = w.s.texels[cell.texel];
    if (Sink::kShades && w.acc.first_cell < 0) w.acc.first_cell = ci;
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
            st.jacobian_here();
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
            // The sink takes the segment's pieces as they come (shading walks), then its end.
            if constexpr (Sink::kShades) st.jacobians(seg);  // their normals turn by J^-1
            sink.begin(w, cell, node, seg, st.J_inv);
            auto shade = [&](const Piece &look, double weight) { sink.piece(w, look, weight); };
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
                        if constexpr (Sink::kShades)
                            tau += integrate_chord(tree, n, level, A, B - A, end, ext, cell.kappa, memo, stamp, lit);
                        else
                            tau += integrate_chord(tree, n, level, A, B - A, end, ext, cell.kappa, memo, stamp);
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
                if constexpr (Sink::kShades) {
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
            if (w.acc.T < kOpaque) w.acc.T = 0;
            sink.end(w, t1);
            if (w.acc.T == 0) return t1;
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

// Walks cell ci from (t, U) and on through shared faces into its neighbours, until the ray
// leaves through an outer face, stops, or reaches tmax. Each cell walked goes into `done`
// with the t it was left at, so that its later boundary hits before that are skipped.
template <class Sink> void walk_connected(Walk &w, Sink &sink, int ci, double t, Vec3 U, Mat3 J, double tmax,
                                          CellsLeft &done, CellsSeen &seen) {
    const Scene &s = w.s;
    // A ray visits each cell a few times at most (a curved ray may come back into a cell).
    const size_t max_hops = 4 * s.cells.size() + 16;
    for (size_t hops = 0; ci >= 0; ++hops) {
        if (hops >= max_hops) return w.give_up();
        const Cell &cell = s.cells[ci];
        int exit_face;
        double t_exit;
        Vec3 U_exit;  // where the walk left the cell
        auto walk_with = [&](auto &st) {
            st.U = U;
            st.set_jacobian(J);
            t_exit = walk_cell(w, sink, ci, st, tmax, exit_face);
            w.acc.evals += st.evals;
            U_exit = st.U;
        };
        if (s.settings.closed_form && ExactStepper::handles(cell.T.kind)) {
            ExactStepper st{cell.T, w.O, w.D, t};
            walk_with(st);
            w.acc.fallbacks += st.fallbacks;
        } else {
            CurvedStepper st{cell.T, w.O, w.D, t};
            if (cell.T.kind == Kind::Bend) {
                st.kinks[0] = cell.T.p[kPlacementSize + 3];
                st.kinks[1] = cell.T.p[kPlacementSize + 4];
            }
            walk_with(st);
        }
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
                std::clamp(((U_exit.x - uv[k][0]) * eu + (U_exit.y - uv[k][1]) * ev) / (eu * eu + ev * ev), 0.0, 1.0);
            U = Tn.face_point(f_in, cell.neighbor_flip[exit_face] ? 1 - p : p, U_exit.z);
        } else {  // same (p, q) on the opposite face
            U = U_exit;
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
                const int32_t left = ci;  // the cell just walked is not it
                next = locate_cell(w, X_ray, &left, &left + 1, U, J);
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

// All cells along the ray in (tmin, tmax), front to back, composited into w.acc, their matter
// handed to the sink.
template <class Sink> void march_cells(Walk &w, Sink &sink, double tmin, double tmax) {
    const Scene &s = w.s;
    if (s.settings.mode == RayMode::Straight) {
        // Reference path: slab test in texel space, then an exact linear walk.
        SmallList<std::pair<double, int>, 16> order;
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
            walk_cell(w, sink, ci, st, tmax, exit_face);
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
    CellsLeft done;  // cells walked on this ray, and where they were left
    CellsSeen seen;  // cells with a hit used (walked, or tried from inside)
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
        if (hit.near && (facing > 1e-3 || hit.t >= tmax)) continue;  // only an entry can be found there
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
            if (!inward && hit.near) continue;  // Newton found the exit of the sliver, not its entry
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
                ci = locate_cell(w, w.O + tmin * w.D, seen.begin(), seen.end(), U, J);
                if (ci < 0) continue;
                seen.push_back(ci);
            }
        }
        walk_connected(w, sink, ci, t, U, J, tmax, done, seen);
        if (w.acc.T == 0 || w.stuck) break;
    }
    w.scratch.resize(base);
}

}  // namespace vtex

#include "boundary.h"

#include <stdexcept>
#include <string>

#include "reconstruct.h"

namespace vtex {

namespace {

// Curved faces (tricubic and Barr cells) are cut into n x n bilinear patches, n a power of two
// up to kMaxPieces, the smallest whose patches stay within kFlatness x the face's size of the
// true face (sampled on a kProbe x kProbe grid): close enough that entries cost one or two
// Newton evaluations, and few patches for the many small cells of a shell.
constexpr int kMaxPieces = 32, kProbe = 9;
constexpr double kFlatness = 1e-3;

}  // namespace

void boundary_hits(const Scene &s, Vec3 O, Vec3 D, double tmin, double tmax, std::vector<BoundaryHit> &hits) {
    Vec3 invD{1 / D.x, 1 / D.y, 1 / D.z};
    s.boundary.walk(O, D, tmin, tmax, [&](int32_t i) {
        const Scene::BoundaryPrim &b = s.boundary_prims[i];
        if (!hit_box(b.box, O, invD, tmin, tmax)) return false;
        double t[2], p[2], q[2];
        int n = b.triangle ? hit_triangle(b.v[0], b.v[1], b.v[2], O, D, tmin, tmax, t[0], p[0], q[0])
                           : hit_bilinear(b.v, O, D, tmin, tmax, t, p, q);
        for (int k = 0; k < n; ++k) hits.push_back({t[k], i, b.p0 + p[k] * b.dp, b.q0 + q[k] * b.dq});
        if (n == 0 && b.slack > 0) {
            n = hit_bilinear(b.out, O, D, tmin, tmax, t, p, q);
            for (int k = 0; k < n; ++k) hits.push_back({t[k], i, b.p0 + p[k] * b.dp, b.q0 + q[k] * b.dq, true});
        }
        return false;
    });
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
            double slack = 0;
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
                slack = 2 * dev + 1e-9 * size;  // the probe sees the deviation only at its points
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
                    Vec3 E = b.v[3] - b.v[2] - b.v[1] + b.v[0];
                    Vec3 n_out = b.sign * cross(b.v[1] - b.v[0] + 0.5 * E, b.v[2] - b.v[0] + 0.5 * E);
                    if (slack > 0 && norm(n_out) > 0) {
                        n_out = normalize(n_out);
                        b.slack = slack;
                        for (int v = 0; v < 4; ++v) {
                            b.out[v] = b.v[v] + slack * n_out;
                            b.box.grow(b.out[v]);
                        }
                    }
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

}  // namespace vtex

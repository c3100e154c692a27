#include "shadowcache.h"

#include <algorithm>
#include <atomic>
#include <cmath>

#include "lighting.h"
#include "parallel.h"
#include "walk.h"

namespace vtex {

namespace {

// Transmittance below which a cache ray stops: within half the tolerance of 0.
constexpr double kShadowOpaque = 0.5 * kShadowTolerance;

// The octahedral map: a unit direction (in the map's frame) to the square [-1, 1]^2, the
// upper hemisphere inside the diamond |x| + |y| <= 1, the lower one folded over its edges.
void oct_encode(Vec3 d, double &x, double &y) {
    const double s = std::fabs(d.x) + std::fabs(d.y) + std::fabs(d.z);
    x = d.x / s;
    y = d.y / s;
    if (d.z < 0) {
        const double fx = (1 - std::fabs(y)) * (x >= 0 ? 1 : -1), fy = (1 - std::fabs(x)) * (y >= 0 ? 1 : -1);
        x = fx;
        y = fy;
    }
}

Vec3 oct_decode(double x, double y) {
    Vec3 d{x, y, 1 - std::fabs(x) - std::fabs(y)};
    if (d.z < 0) {
        d.x = (1 - std::fabs(y)) * (x >= 0 ? 1 : -1);
        d.y = (1 - std::fabs(x)) * (y >= 0 ? 1 : -1);
    }
    return normalize(d);
}

// The smallest width of a voxel of `size` (texel units) of a cell whose Jacobian is J, seen
// along a unit direction with frame (e1, e2): the voxel holds a ball of diameter `size` in
// texel space, whose shadow is an ellipse at least sigma_min(P J) size wide (P: onto the plane).
double seen_width(const Mat3 &J, Vec3 e1, Vec3 e2, double size) {
    const Vec3 a = transpose(J) * e1, b = transpose(J) * e2;
    const double aa = dot(a, a), bb = dot(b, b), ab = dot(a, b);
    const double tr = aa + bb, disc = std::sqrt(std::max(0.0, (aa - bb) * (aa - bb) + 4 * ab * ab));
    return std::sqrt(std::max(0.0, 0.5 * (tr - disc))) * size;
}

// The smallest stretch of the octahedral map at direction d (of its frame): map units per
// radian (between 1/3, at the octants' centres, and about 1.6), by central differences.
double oct_stretch(Vec3 d) {
    Vec3 t1, t2;
    frame_of(d, t1, t2);
    constexpr double h = 1e-5;
    double J[2][2];
    for (int k = 0; k < 2; ++k) {
        const Vec3 t = k ? t2 : t1;
        double xa, ya, xb, yb;
        oct_encode(normalize(d + h * t), xa, ya);
        oct_encode(normalize(d - h * t), xb, yb);
        J[0][k] = (xa - xb) / (2 * h);
        J[1][k] = (ya - yb) / (2 * h);
    }
    // A fold edge between the two samples makes a jump, not a stretch: ignore such a column.
    const double aa = J[0][0] * J[0][0] + J[1][0] * J[1][0], bb = J[0][1] * J[0][1] + J[1][1] * J[1][1];
    const double ab = J[0][0] * J[0][1] + J[1][0] * J[1][1];
    if (aa > 16 || bb > 16) return 1.0 / 3;
    const double tr = aa + bb, disc = std::sqrt(std::max(0.0, (aa - bb) * (aa - bb) + 4 * ab * ab));
    return std::max(std::sqrt(std::max(0.0, 0.5 * (tr - disc))), 1.0 / 3);
}

// The median of xs (reordered), or 0 for none.
double median(std::vector<double> &xs) {
    if (xs.empty()) return 0;
    std::nth_element(xs.begin(), xs.begin() + xs.size() / 2, xs.end());
    return xs[xs.size() / 2];
}

// Nodes at multiples of h (so that their places do not depend on the window) over [lo, hi],
// one more beyond each end (those rays miss the cells: the map is lit at its border, and a point
// outside it is lit too).
void grid_axis(double lo, double hi, double h, double &start, int &n) {
    const double first = std::floor(lo / h) - 1;
    start = first * h;
    n = int(std::ceil(hi / h) - first) + 2;
}

// A stretch of a ray between two knots of its walk, and its optical depth.
struct Span { double t0, t1, tau; };

// The sink of a cache ray: each segment's pieces and end as spans between knots.
struct Recorder {
    static constexpr bool kShades = true;  // the pieces say where in a segment its opacity lies
    std::vector<Span> *spans = nullptr;
    double t0 = 0, T0 = 1, length = 0;  // the segment's start, T there, and its full length
    double at = 0, T_at = 1;  // the last knot, and T there (relative to T0)
    double ahead = 0;  // the opacity of the segment's pieces so far
    void begin(const Walk &w, const Cell &, const Node &, const Segment &seg, const Mat3 &) {
        t0 = at = seg.t0;
        length = seg.t1 - seg.t0;
        T0 = w.acc.T;
        T_at = 1;
        ahead = 0;
    }
    void add(double t, double T) {  // the span from the last knot to (t, T), T relative to T0
        if (t > at && T < T_at) spans->push_back({at, t, std::log(T_at / std::max(T, 1e-300))});
        if (t > at) at = t;
        T_at = std::min(T_at, T);
    }
    // A piece as knots where it begins, at its middle and where it ends: at the transmittance
    // before it, halfway through it in optical depth (its density read as uniform) and after
    // it. With only the middles, a piece after an empty stretch of its segment spread its
    // opacity over the stretch: a solid surface's shadow began up to a voxel early (a pattern
    // of dots on the demo's floor, where the map's grid and the voxels beat). Its ends are
    // known where its segment is one chord (the piece's s0, s1 are along its chord; where
    // the walk cut a curved segment into chords, only the middle is the segment's).
    void piece(Walk &w, const Piece &p, double weight) {
        const double before = 1 - ahead, after = std::max(0.0, before - weight);
        const bool ends = 0.5 * (p.s0 + p.s1) == p.s;
        if (ends) add(t0 + p.s0 * length, before);
        add(t0 + p.s * length, std::sqrt(before * after));
        if (ends) add(t0 + p.s1 * length, after);
        ahead += weight;
        // Nearly opaque: what is left is within the tolerance of 0, and the walk may stop here
        // (it multiplies T by the segment's opacity, and stops at 0).
        if (T0 * (1 - ahead) < kShadowOpaque) w.acc.T = 0;
    }
    void end(const Walk &w, double t1) {
        // A walk turned opaque (T set to 0) ends here: at 0 from here.
        add(t1, w.acc.T > 0 ? w.acc.T / T0 : 0.5 * std::min(kOpaque, kShadowOpaque) / T0);
    }
};

struct Knot { double t, T; };

// The per-thread work of turning one ray's spans into its knots.
struct RayScratch {
    std::vector<BoundaryHit> hits;
    std::vector<Span> spans;
    std::vector<std::pair<double, double>> events;  // (t, change of d(optical depth)/dt)
    std::vector<Knot> raw;
};

// T(t) of the spans as a polyline within kShadowTolerance of exp(-optical depth): the optical
// depth is piecewise linear in t (the spans are read as of uniform density; spans of cells that
// overlap add up), each stretch's exponential cut into chords within half the tolerance
// (T delta^2 / 8 for a chord across optical depth delta at transmittance T), then compressed
// (Lokovic & Veach's greedy cone: the fewest knots keeping every vertex within the other half).
void knots_of(RayScratch &r, std::vector<float> &t_out, std::vector<float> &T_out) {
    if (r.spans.empty()) return;
    r.events.clear();
    for (const Span &s : r.spans) {
        const double rate = s.tau / (s.t1 - s.t0);
        r.events.push_back({s.t0, rate});
        r.events.push_back({s.t1, -rate});
    }
    std::sort(r.events.begin(), r.events.end(), [](const auto &a, const auto &b) { return a.first < b.first; });
    r.raw.clear();
    double tau = 0, rate = 0;
    constexpr double chord_tol = 0.5 * kShadowTolerance, knot_tol = 0.5 * kShadowTolerance;
    r.raw.push_back({r.events[0].first, 1.0});
    for (size_t k = 0; k < r.events.size(); ++k) {
        rate += r.events[k].second;
        if (k + 1 == r.events.size()) break;
        const double ta = r.events[k].first, tb = r.events[k + 1].first;
        if (!(tb > ta)) continue;
        const double delta = std::max(rate, 0.0) * (tb - ta), Ta = std::exp(-tau);
        if (delta <= 0) {
            r.raw.push_back({tb, Ta});
            continue;
        }
        const int n = int(std::min(64.0, std::ceil(delta * std::sqrt(Ta / (8 * chord_tol)))));
        for (int i = 1; i <= std::max(n, 1); ++i) {
            const double s = double(i) / std::max(n, 1);
            r.raw.push_back({ta + s * (tb - ta), std::exp(-(tau + s * delta))});
        }
        tau += delta;
        if (std::exp(-tau) < kShadowOpaque) break;  // opaque from here on
    }
    if (r.raw.back().T < kShadowOpaque) r.raw.back().T = 0;
    // The greedy cone: from the last knot A, the slopes that keep every vertex since within
    // knot_tol; where none is left, a knot at the previous vertex, on the line of a slope kept.
    auto emit = [&](double t, double T) {
        t_out.push_back(float(t));
        T_out.push_back(float(std::clamp(T, 0.0, 1.0)));
    };
    Knot A = r.raw[0];
    emit(A.t, A.T);
    double lo = -INFINITY, hi = INFINITY;
    bool open = false;  // vertices since A
    for (size_t i = 1; i < r.raw.size(); ++i) {
        const Knot p = r.raw[i];
        const double dt = p.t - A.t;
        if (!(dt > 0)) continue;
        const double a = (p.T - knot_tol - A.T) / dt, b = (p.T + knot_tol - A.T) / dt;
        if (std::max(lo, a) <= std::min(hi, b)) {
            lo = std::max(lo, a);
            hi = std::min(hi, b);
            open = true;
            continue;
        }
        const Knot q = r.raw[i - 1];
        const double slope = std::clamp((q.T - A.T) / (q.t - A.t), lo, hi);
        A = {q.t, A.T + slope * (q.t - A.t)};
        emit(A.t, A.T);
        lo = (p.T - knot_tol - A.T) / (p.t - A.t);
        hi = (p.T + knot_tol - A.T) / (p.t - A.t);
        open = true;
    }
    if (open) {
        const Knot q = r.raw.back();
        const double slope = std::clamp((q.T - A.T) / (q.t - A.t), lo, hi);
        emit(q.t, A.T + slope * (q.t - A.t));
    }
}

// The level a map's rays walk: `level`, or coarser where the caps made the grid spacing h
// coarser than hv, a node per voxel of `level`: the level whose voxels the nodes sample at least
// once, read as a mipmap is, so that thin strands are neither all missed nor all hit between them.
int level_for(int level, double h, double hv) {
    return hv > 0 && h > hv ? std::max(0, level - int(std::floor(std::log2(h / hv) + 1e-9))) : level;
}

// One light's map set up from the cells' outer faces and voxels: its frame, grid, rays' length
// and level. Everything is taken from the cells (their faces' corners, a Jacobian, the voxels),
// never from the world's axes, so that a scene moved, turned or scaled whole gets the same map.
ShadowMap plan_map(const Scene &s, const Light &l, int level, int64_t max_rays) {
    ShadowMap m;
    m.type = l.type;
    m.level = level;
    if (s.cells.empty() || s.boundary_prims.empty()) return m;
    // The corners of the outer faces' patches (a patch lies in their hull) and their middle.
    std::vector<Vec3> pts;
    pts.reserve(4 * s.boundary_prims.size());
    Vec3 mid;
    for (const Scene::BoundaryPrim &b : s.boundary_prims)
        for (const Vec3 &v : b.v) {
            pts.push_back(v);
            mid = mid + v;
        }
    mid = (1.0 / double(pts.size())) * mid;
    const double margin = 1e-2 * s.extent;
    // The map's axis, and a frame about it from the first cell's Jacobian.
    m.axis = l.type == 0 ? normalize(l.v) : normalize(mid - l.v);
    if (!(norm(m.axis) > 0)) m.axis = normalize(s.cells[0].T.A.col(2));
    {
        Mat3 J;
        s.cells[0].T.eval(s.cells[0].T.centre(), nullptr, &J);
        Vec3 best;
        for (int a = 0; a < 3; ++a) {
            const Vec3 e = J.col(a) - dot(J.col(a), m.axis) * m.axis;
            if (norm(e) > 1.01 * norm(best)) best = e;
        }
        if (norm(best) > 0) {
            m.e1 = normalize(best);
            m.e2 = cross(m.axis, m.e1);
        } else {
            frame_of(m.axis, m.e1, m.e2);
        }
    }
    // The window of the map that the cells cover, (xlo, ylo) to (xhi, yhi): map coordinates
    // relative to the middle (directional), or to the pole (point).
    double xlo = INFINITY, xhi = -INFINITY, ylo = INFINITY, yhi = -INFINITY;
    auto local = [&](Vec3 p) {  // a point in the frame of a point light's map
        const Vec3 w = p - m.origin;
        return Vec3{dot(w, m.e1), dot(w, m.e2), dot(w, m.axis)};
    };
    if (l.type == 0) {
        double zlo = INFINITY, zhi = -INFINITY;
        for (const Vec3 &p : pts) {
            const double x = dot(p - mid, m.e1), y = dot(p - mid, m.e2), z = dot(p - mid, m.axis);
            xlo = std::min(xlo, x), xhi = std::max(xhi, x), ylo = std::min(ylo, y), yhi = std::max(yhi, y);
            zlo = std::min(zlo, z), zhi = std::max(zhi, z);
        }
        m.origin = mid + (zhi + margin) * m.axis;  // the rays start beyond the cells, on the light's side
        m.length = zhi - zlo + 2 * margin;
    } else {
        m.origin = l.v;
        // A window of the map holds the cells when all lie in the hemisphere of the pole: a
        // patch's directions are then bounded by its corners' and those where the edges of their
        // hull cross the planes x = 0 and y = 0 of the frame (the map is a central projection
        // on each octant).
        double rmax = 0;
        bool hemisphere = true;
        for (const Vec3 &p : pts) {
            const Vec3 q = local(p);
            rmax = std::max(rmax, norm(q));
            if (!(q.z > 0.05 * norm(q))) hemisphere = false;
        }
        m.length = rmax + margin;
        if (hemisphere) {
            xlo = xhi = ylo = yhi = 0;  // the pole is in it
            auto add = [&](Vec3 p) {
                double x, y;
                oct_encode(p, x, y);
                xlo = std::min(xlo, x), xhi = std::max(xhi, x), ylo = std::min(ylo, y), yhi = std::max(yhi, y);
            };
            for (size_t i = 0; i < pts.size(); i += 4) {
                Vec3 c[4];
                for (int k = 0; k < 4; ++k) add(c[k] = local(pts[i + k]));
                for (int k = 0; k < 4; ++k)
                    for (int j = k + 1; j < 4; ++j)
                        for (int plane = 0; plane < 2; ++plane) {
                            const double pa = c[k][plane], pb = c[j][plane];
                            if ((pa < 0) != (pb < 0)) add(c[k] + (pa / (pa - pb)) * (c[j] - c[k]));
                        }
            }
            xlo = std::max(xlo, -1.0), xhi = std::min(xhi, 1.0), ylo = std::max(ylo, -1.0), yhi = std::min(yhi, 1.0);
        } else {
            m.whole = true;
            xlo = ylo = -1;
            xhi = yhi = 1;
        }
    }
    // Each cell's voxel width seen from the light, in map units (a point light's: over its
    // distance, in radians, times the map's stretch there): at `level` (voxels), and no more than
    // a cell over kShadowNodesPerCell (nodes: a coarse texel's outline is sampled too).
    std::vector<double> voxels, nodes;
    for (const Cell &c : s.cells) {
        Mat3 J;
        Vec3 X, e1 = m.e1, e2 = m.e2;
        c.T.eval(c.T.centre(), &X, &J);
        double scale = 1;
        if (l.type == 1) {
            const double r = norm(X - m.origin);
            if (!(r > 0)) continue;
            frame_of((1 / r) * (X - m.origin), e1, e2);
            scale = oct_stretch(normalize(local(X))) / r;
        }
        const double size = std::ldexp(1.0, -std::min(level, s.texels[c.texel].depth));
        voxels.push_back(scale * seen_width(J, e1, e2, size));
        nodes.push_back(scale * seen_width(J, e1, e2, std::min(size, 1.0 / kShadowNodesPerCell)));
    }
    const double hv = median(voxels) / kShadowNodesPerVoxel;
    // The caps: a coarser grid over the same window.
    double h = std::max({median(nodes) / kShadowNodesPerVoxel, (xhi - xlo) / (kShadowMaxSide - 3),
                         (yhi - ylo) / (kShadowMaxSide - 3), 1e-9 * (l.type == 0 ? s.extent : 1.0)});
    for (;; h *= 1.02) {
        if (m.whole) {  // nodes on both edges of the square: the folds meet at nodes
            m.nu = m.nv = std::max(3, int(std::ceil(2 / h)) + 1);
            m.u0 = m.v0 = -1;
            m.du = m.dv = 2.0 / (m.nu - 1);
        } else {
            grid_axis(xlo, xhi, h, m.u0, m.nu);
            grid_axis(ylo, yhi, h, m.v0, m.nv);
            m.du = m.dv = h;
        }
        if (int64_t(m.nu) * m.nv <= max_rays) break;
    }
    m.level = level_for(level, m.du, hv);
    return m;
}

// The rays of map m, rows over `threads` workers; each row's knots kept apart, then joined in
// order (the same map whatever the threads).
void trace_map(const Scene &s, ShadowMap &m, int threads, ShadowCache &c) {
    if (m.nu == 0) return;
    struct Row {
        std::vector<uint32_t> count;
        std::vector<float> t, T;
        std::vector<uint8_t> stuck;
        int64_t evals = 0, crossings = 0;
    };
    std::vector<Row> rows(m.nv);
    std::atomic<int> next{0};
    const double eps = 1e-7 * (s.extent + max_abs(m.origin));
    run_workers(threads, m.nv, [&]() {
        RayScratch r;
        for (int j; (j = next.fetch_add(1)) < m.nv;) {
            Row &row = rows[j];
            for (int i = 0; i < m.nu; ++i) {
                const double u = m.u0 + i * m.du, v = m.v0 + j * m.dv;
                Vec3 O, D;
                double tmin = 0;
                if (m.type == 0) {
                    O = m.origin + u * m.e1 + v * m.e2;
                    D = -m.axis;
                } else {
                    O = m.origin;
                    D = m.direction(u, v);
                    tmin = eps;
                }
                Accum acc;
                Walk w{s, r.hits, O, D, acc};
                w.max_level = m.level;
                r.spans.clear();
                Recorder rec;
                rec.spans = &r.spans;
                march_cells(w, rec, tmin, m.length);
                const size_t before = row.t.size();
                knots_of(r, row.t, row.T);
                row.count.push_back(uint32_t(row.t.size() - before));
                row.stuck.push_back(acc.stuck > 0);
                row.evals += acc.evals;
                row.crossings += acc.crossings;
            }
        }
    });
    m.first.assign(1, 0);
    for (const Row &row : rows) {
        for (uint32_t n : row.count) m.first.push_back(m.first.back() + n);
        m.t.insert(m.t.end(), row.t.begin(), row.t.end());
        m.T.insert(m.T.end(), row.T.begin(), row.T.end());
        m.stuck.insert(m.stuck.end(), row.stuck.begin(), row.stuck.end());
        c.evals += row.evals;
        c.crossings += row.crossings;
    }
    c.rays += int64_t(m.nu) * m.nv;
    c.knots += int64_t(m.t.size());
    for (uint8_t k : m.stuck) c.stuck += k;
}

}  // namespace

Vec3 ShadowMap::direction(double u, double v) const {
    const Vec3 d = oct_decode(u, v);
    return d.x * e1 + d.y * e2 + d.z * axis;
}

double ShadowMap::along(size_t r, double d) const {
    const uint32_t a = first[r], b = first[r + 1];
    if (a == b || !(d > t[a])) return 1;
    if (d >= t[b - 1]) return T[b - 1];
    const float *k = std::upper_bound(t.data() + a, t.data() + b, float(d)) - 1;  // t[k] <= d < t[k + 1]
    const size_t i = size_t(k - t.data());
    const double f = (d - t[i]) / (double(t[i + 1]) - t[i]);
    return std::clamp(double(T[i]) + f * (double(T[i + 1]) - T[i]), 0.0, 1.0);
}

double ShadowMap::transmittance(Vec3 P, double skip, const Vec3 *normal, bool &stuck_read) const {
    if (nu == 0) return 1;
    double x, y, d;
    if (type == 0) {
        x = dot(P - origin, e1);
        y = dot(P - origin, e2);
        d = dot(origin - P, axis);
    } else {
        const Vec3 w = P - origin;
        const double r = norm(w);
        if (!(r > 0)) return 1;
        oct_encode({dot(w, e1) / r, dot(w, e2) / r, dot(w, axis) / r}, x, y);
        d = r;
    }
    double gx = (x - u0) / du, gy = (y - v0) / dv;
    if (whole) {
        gx = std::clamp(gx, 0.0, nu - 1.0);
        gy = std::clamp(gy, 0.0, nv - 1.0);
    } else if (!(gx >= 0 && gx <= nu - 1 && gy >= 0 && gy <= nv - 1)) {
        return 1;  // beyond the map: no cell between P and the light
    }
    const int i = std::min(int(gx), nu - 2), j = std::min(int(gy), nv - 2);
    const double fx = gx - i, fy = gy - j;
    const double w[4] = {(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy};
    double T = 0;
    for (int k = 0; k < 4; ++k) {
        if (!(w[k] > 0)) continue;
        const int ik = i + (k & 1), jk = j + (k >> 1);
        const size_t r = size_t(ik) + size_t(nu) * jk;
        double dk = d;
        if (normal) {
            // On a surface the ray is read where it meets P's tangent plane (receiver-plane depth,
            // Isidoro 2006): at P's own depth a neighbour ray tilted surface lies under would
            // shadow P with P's own surface (acne). At most twice its distance from P off P's depth.
            const double u = u0 + ik * du, v = v0 + jk * dv;
            const Vec3 O = type == 0 ? origin + u * e1 + v * e2 : origin, D = type == 0 ? -axis : direction(u, v);
            const double dn = dot(D, *normal);
            if (std::fabs(dn) > 1e-12) {
                const double off = norm(O + d * D - P);
                dk = std::clamp(dot(P - O, *normal) / dn, d - 2 * off, d + 2 * off);
            }
        }
        T += w[k] * (dk - skip > 0 ? along(r, dk - skip) : 1.0);
        if (stuck[r]) stuck_read = true;
    }
    return T;
}

std::shared_ptr<const ShadowCache> build_shadow_cache(const Scene &s, int threads, int64_t pixels) {
    auto c = std::make_shared<ShadowCache>();
    int depth = 0;
    for (const Octree &t : s.texels) depth = std::max(depth, t.depth);
    c->level = std::max(0, depth - std::max(0, s.settings.shadow_lod));
    // Rays per light: as many as the frame's pixels at most (the cache costs no more than a
    // shadow ray per pixel), within the caps.
    const int64_t max_rays =
        std::clamp(std::min(pixels, kShadowMaxTotalRays / std::max<int64_t>(1, int64_t(s.lights.size()))),
                   kShadowMinRays, kShadowMaxRays);
    for (const Light &l : s.lights) {
        c->maps.push_back(plan_map(s, l, c->level, max_rays));
        trace_map(s, c->maps.back(), threads, *c);
    }
    return c;
}

double cached_transmittance(const Scene &s, const ShadowCache &cache, size_t li, Vec3 P, Vec3 L, double dist,
                            double skip, const Vec3 *normal, bool &stuck) {
    const Vec3 Q = P + skip * L;
    const double eps = 1e-7 * (s.extent + max_abs(Q));  // as a shadow ray from Q leaves its surface
    if (mesh_any(s, Q, L, eps, dist - skip)) return 0;
    return cache.maps[li].transmittance(P, skip, normal, stuck);
}

}  // namespace vtex

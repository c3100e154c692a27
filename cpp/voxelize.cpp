#include "voxelize.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <utility>
#include <vector>

#include "parallel.h"

namespace vtex {
namespace {

struct P2 { double x, y; };

// Lexicographic order of projected points: edges shared by two triangles are evaluated from
// the same end in both, so their edge functions are bitwise opposite and a column through an
// edge is counted exactly once (or, on a silhouette, twice with opposite signs).
bool before(P2 a, P2 b) { return a.x < b.x || (a.x == b.x && a.y < b.y); }

// Edge function of the directed edge a -> b at p (positive left of it), computed from the
// lexicographically first end.
double edge(P2 a, P2 b, P2 p) {
    if (before(b, a)) return -((a.x - b.x) * (p.y - b.y) - (a.y - b.y) * (p.x - b.x));
    return (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x);
}

// Top-left rule: a point exactly on an edge belongs to the triangle on one side only.
// d is the edge's direction in the counter-clockwise order of its triangle.
bool owns(P2 d) { return d.y > 0 || (d.y == 0 && d.x < 0); }

struct Crossing {
    float z;
    int8_t jump;
};

}  // namespace

void column_coverage(const double *V, int64_t nv, const int64_t *F, int64_t nf, int n, int s, int threads, float *cov,
                     int32_t *open) {
    const int m = n * s;  // columns per axis; column a sits at u = (a + 1/2) / m
    std::vector<P2> p(nv);
    std::vector<float> z(nv);
    for (int64_t i = 0; i < nv; ++i) {
        p[i] = {V[3 * i] * m - 0.5, V[3 * i + 1] * m - 0.5};
        z[i] = float(V[3 * i + 2] * n);  // voxel units along w
    }
    // Two passes over the triangles: count the crossings of every column, then store them.
    std::vector<int64_t> start(size_t(m) * m + 1, 0);
    std::vector<Crossing> cross;
    auto rasterize = [&](bool store, std::vector<int64_t> &fill) {
        for (int64_t f = 0; f < nf; ++f) {
            const int64_t v[3] = {F[3 * f], F[3 * f + 1], F[3 * f + 2]};
            const P2 a = p[v[0]], b = p[v[1]], c = p[v[2]];
            const double area = edge(a, b, c);
            if (area == 0) continue;  // seen edge-on: no column crosses it
            const double sigma = area > 0 ? 1 : -1;
            const int x0 = std::max(0, int(std::ceil(std::min({a.x, b.x, c.x})))),
                      x1 = std::min(m - 1, int(std::floor(std::max({a.x, b.x, c.x})))),
                      y0 = std::max(0, int(std::ceil(std::min({a.y, b.y, c.y})))),
                      y1 = std::min(m - 1, int(std::floor(std::max({a.y, b.y, c.y}))));
            const P2 e[3][2] = {{b, c}, {c, a}, {a, b}};  // edge opposite each vertex
            bool own[3];
            for (int k = 0; k < 3; ++k)
                own[k] = owns({sigma * (e[k][1].x - e[k][0].x), sigma * (e[k][1].y - e[k][0].y)});
            // Going up through a face whose projection turns counter-clockwise (normal +w on
            // an outward mesh) leaves the inside: the winding number drops by one.
            const int8_t jump = int8_t(-sigma);
            for (int x = x0; x <= x1; ++x)
                for (int y = y0; y <= y1; ++y) {
                    const P2 q{double(x), double(y)};
                    double w[3];
                    bool in = true;
                    for (int k = 0; k < 3 && in; ++k) {
                        w[k] = sigma * edge(e[k][0], e[k][1], q);
                        in = w[k] > 0 || (w[k] == 0 && own[k]);
                    }
                    if (!in) continue;
                    const size_t col = size_t(x) * m + y;
                    if (!store) {
                        ++fill[col + 1];
                        continue;
                    }
                    const double sum = w[0] + w[1] + w[2];
                    const float zc = float((w[0] * z[v[0]] + w[1] * z[v[1]] + w[2] * z[v[2]]) / sum);
                    cross[fill[col]++] = {zc, jump};
                }
        }
    };
    rasterize(false, start);
    for (size_t c = 0; c + 1 < start.size(); ++c) start[c + 1] += start[c];
    cross.resize(size_t(start.back()));
    std::vector<int64_t> cursor(start.begin(), start.end() - 1);
    rasterize(true, cursor);

    // Voxel columns, in parallel: sort each column's crossings, integrate the inside intervals.
    std::atomic<int64_t> next{0};
    auto worker = [&]() {
        std::vector<double> acc(n);
        std::vector<Crossing> c;
        for (int64_t vc; (vc = next.fetch_add(1)) < int64_t(n) * n;) {
            const int i = int(vc / n), j = int(vc % n);
            std::fill(acc.begin(), acc.end(), 0.0);
            int unbalanced = 0;
            for (int da = 0; da < s; ++da)
                for (int db = 0; db < s; ++db) {
                    const size_t col = size_t(i * s + da) * m + (j * s + db);
                    c.assign(cross.begin() + start[col], cross.begin() + start[col + 1]);
                    int total = 0;
                    for (const Crossing &x : c) total += x.jump;
                    if (total != 0) {
                        ++unbalanced;
                        continue;
                    }
                    std::sort(c.begin(), c.end(), [](const Crossing &l, const Crossing &r) { return l.z < r.z; });
                    int wind = 0;
                    double lo = 0;
                    for (const Crossing &x : c) {
                        const int before_x = wind;
                        wind += x.jump;
                        if (before_x == 0 && wind != 0) lo = x.z;
                        if (before_x != 0 && wind == 0) {  // an inside interval [lo, x.z], clipped to the box
                            const double a = std::max(lo, 0.0), b = std::min(double(x.z), double(n));
                            for (int k = int(std::floor(a)); k < n && k < b; ++k)
                                acc[k] += std::min(b, k + 1.0) - std::max(a, double(k));
                        }
                    }
                }
            float *out = cov + size_t(vc) * n;
            const double inv = 1.0 / (double(s) * s);
            for (int k = 0; k < n; ++k) {
                double f = acc[k] * inv;
                out[k] = float(f < 1e-6 ? 0.0 : f > 1 - 1e-6 ? 1.0 : f);
            }
            open[vc] = unbalanced;
        }
    };
    run_workers(threads, (long long)n * n, worker);
}

}  // namespace vtex

#include "lighting.h"

#include <algorithm>
#include <cmath>

#include "shadowcache.h"
#include "walk.h"

namespace vtex {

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

// Phong averaged over unit normals N[0..n), facing the viewer: one normal (paper section 3),
// or the visible normals of a voxel's ellipsoid (section 4), or their closed forms (`sg`):
// albedo * (ambient + sum_l c_l vis_l mean(max(N.L, 0))) + sum_l c_l vis_l k_s mean(1(N.L > 0) max(N.H, 0)^r).
// A light's visibility vis_l is vis_given[l] when given; else, when `work` is given, a shadow
// ray's (cast only if some normal faces the light; its evaluations and crossings are added to
// `work`), or the read of `cache` in its stead when given; else 1.
Vec3 phong(const Scene &s, std::vector<BoundaryHit> &scratch, Vec3 P, const Vec3 *N, int n, const SggxView *sg, Vec3 d,
           Vec3 albedo, double ks, double shininess, Accum *work, const double *vis_given, const ShadowCache *cache) {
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
        double vis = 1;
        if (vis_given) {
            vis = vis_given[li];
        } else if (work && cache) {
            bool stuck = false;
            vis = cached_transmittance(s, *cache, li, P, L, dist, 0, nullptr, stuck);
            work->stuck += stuck;
        } else if (work) {
            vis = shadow_transmittance(s, scratch, P, L, dist, *work);
        }
        if (vis <= 0) continue;
        c = c + (vis * diff / n) * (albedo * l.color) + (vis * (ks * spec) / n) * l.color;
    }
    return c;
}

double shadow_transmittance(const Scene &s, std::vector<BoundaryHit> &scratch, Vec3 P, Vec3 L, double dist, Accum &work,
                            int max_level, double cone0) {
    double eps = 1e-7 * (s.extent + max_abs(P));
    if (mesh_any(s, P, L, eps, dist)) return 0;
    Accum acc;
    Walk w{s, scratch, P, L, acc};
    w.max_level = max_level;
    w.cone0 = cone0;  // a cylinder of the primary cone's radius at P (the light is far, or a point)
    Transmittance sink;
    march_cells(w, sink, eps, dist);
    work.evals += acc.evals;  // every evaluation counts, shadow rays' too
    work.crossings += acc.crossings;
    work.fallbacks += acc.fallbacks;
    work.stuck += acc.stuck;
    return acc.T;
}

}  // namespace vtex

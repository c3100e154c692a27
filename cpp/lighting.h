// Lighting: Phong over one normal (paper section 3) or a voxel's visible normals (section 4),
// the opaque meshes as surfaces and occluders, and shadow rays through the cells.
#pragma once
#include <vector>
#include "boundary.h"
#include "scene.h"

namespace vtex {

// The unit direction from P to light l, and how far the light is (INFINITY: a directional one).
inline Vec3 to_light(const Light &l, Vec3 P, double &dist) {
    const Vec3 L = l.type == 0 ? l.v : l.v - P;
    dist = l.type == 0 ? INFINITY : norm(L);
    return normalize(L);
}

// The nearest mesh triangle hit in (tmin, tmax): tmax becomes its distance, prim its index.
bool mesh_closest(const Scene &s, Vec3 O, Vec3 D, double tmin, double &tmax, int32_t &prim);
// Whether any mesh triangle is hit in (tmin, tmax).
bool mesh_any(const Scene &s, Vec3 O, Vec3 D, double tmin, double tmax);

// Phong averaged over unit normals N[0..n), facing the viewer: one normal (paper section 3),
// or the visible normals of a voxel's ellipsoid (section 4), or their closed forms (`sg`):
// albedo * (ambient + sum_l c_l vis_l mean(max(N.L, 0))) + sum_l c_l vis_l k_s mean(1(N.L > 0) max(N.H, 0)^r).
// A light's visibility vis_l is vis_given[l] when given; else, when `work` is given, a shadow
// ray's (cast only if some normal faces the light; its evaluations and crossings are added to
// `work`), or the read of `cache` in its stead when given; else 1.
Vec3 phong(const Scene &s, std::vector<BoundaryHit> &scratch, Vec3 P, const Vec3 *N, int n, const SggxView *sg, Vec3 d,
           Vec3 albedo, double ks, double shininess, Accum *work, const double *vis_given,
           const ShadowCache *cache = nullptr);

// The transmittance from P towards a light (unit direction L, at distance dist): 0 behind a
// mesh, else through the cells along the curved shadow ray, walked no deeper than max_level
// (cone0: the primary ray's cone radius at P). Its evaluations and crossings go into `work`.
double shadow_transmittance(const Scene &s, std::vector<BoundaryHit> &scratch, Vec3 P, Vec3 L, double dist, Accum &work,
                            int max_level = 1 << 30, double cone0 = 0);

}  // namespace vtex

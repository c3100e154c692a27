// The curved-ray renderer: cells (deformations holding texels), opaque triangle meshes,
// lights and a pinhole camera, rendered tile by tile on worker threads.
//
// Per pixel (paper section 2): intersect the straight ray with the tessellated boundary of
// every cell, refine the entry point on the true deformed face by Newton, then walk the
// texel's octree node by node with reach_slice, compositing front to back; shading uses
// N_s = normalize(J^-T N_o) (section 3). Opaque meshes are shaded with shadow rays that
// accumulate optical depth through the cells along curved rays.
#pragma once
#include <cstddef>
#include <vector>
#include "scene.h"

namespace vtex {

// Per pixel: depth, evaluations, crossings, first cell id, stuck walks; then the colour of the
// content alone (premultiplied: what rgba holds less the background's share), and where the
// pixel became half covered (as depth) its scene-space normal, position and albedo.
constexpr int kAovs = 17;
constexpr int kAovColour = 5, kAovNormal = 8, kAovPosition = 11, kAovAlbedo = 14;

// Renders image rows [y0, y1) of a width x height frame into rgba (H*W*4: the colour over the
// scene's background, and the coverage) and aov (H*W*kAovs),
// using `threads` workers over 16x16 tiles. With ShadowMode::Cache the voxels and meshes read
// `shadows` (build_shadow_cache, shadowcache.h); null, they cast exact shadow rays.
void render_rows(const Scene &scene, int width, int height, int y0, int y1, int threads, float *rgba, float *aov,
                 const ShadowCache *shadows = nullptr);

// Renders the window [x0, x1) x [y0, y1) of a width x height frame into window-sized buffers
// (rgba (y1-y0)*(x1-x0)*4, aov (y1-y0)*(x1-x0)*kAovs), each pixel exactly as render_rows
// renders it in the whole frame (same jitter, same global pixel coordinates, adaptive
// refinement deciding on the neighbours just outside the window too): tiles of a frame rendered
// apart and put side by side are the frame, bit for bit.
void render_window(const Scene &scene, int width, int height, int x0, int y0, int x1, int y1, int threads, float *rgba,
                   float *aov, const ShadowCache *shadows = nullptr);

// What the shells hold at scene points P[0..n): the density and albedo there, read as the
// walk reads them (trilinear between the voxel centres, the albedo weighted by density, or the
// voxel's own with Interpolation::Nearest; 0 outside every cell), the cell (or -1) and the
// point's texel-space U. With spacing 0 the finest level is read; with spacing h > 0 the level
// whose voxel spans h in the scene (the cell's scale det(J)^(1/3) there), linearly between two
// levels: with the packed transmittance densities, a bake that keeps the light through it.
// The first cell found holds a point where cells overlap. Rows of points over `threads` workers.
void sample_points(const Scene &scene, const double *P, size_t n, int threads, double spacing, float *density,
                   float *albedo, int32_t *cell, double *U);

// Walks one ray (origin O, direction D) through the scene and returns the accumulated result
// (volume shadows read scene.shadow_cache in ShadowMode::Cache when it is built, else cast
// exact shadow rays); crossings are appended to `record` when it is not null, up to `max_record` of them.
Accum trace_ray(const Scene &scene, Vec3 O, Vec3 D, std::vector<Crossing> *record, size_t max_record = 1 << 16);

}  // namespace vtex

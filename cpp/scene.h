// What the core renders: cells (deformations holding texels), opaque triangle meshes, lights,
// a pinhole camera and the settings, with what Scene::finalize builds over them (boundary.cpp).
// Data only: the walk (walk.h), lighting (lighting.h) and the film loop (render.cpp) read it.
#pragma once
#include <cstdint>
#include <memory>
#include <vector>
#include "bvh.h"
#include "deform.h"
#include "octree.h"
#include "shading.h"

namespace vtex {

struct Triangle { Vec3 a, b, c; };

enum class RayMode : int32_t { Curved = 0, Straight = 1 };

// How voxels are lit: Phong with the voxel's normal carried by J^-T (paper section 3), with
// isotropic occlusion; or the ellipsoidal model of section 4 (Phong averaged over the visible
// normals of the deformed ellipsoid) with anisotropic occlusion, its normals sampled
// (Ellipsoid) or their mean in closed form, read as an SGGX distribution (Sggx).
// Auto: the normal where a voxel has one, the sampled ellipsoid where it has none (fibres).
enum class ShadeMode : int32_t { Normal = 0, Ellipsoid = 1, Sggx = 2, Auto = 3 };

// How the voxels' volume shadows are found (with Settings::shadow_lod >= 0): a shadow ray of
// their own through the cells (Exact), or a read of a transmittance cache built once per frame
// and light (Cache, shadowcache.h), which the meshes read too.
enum class ShadowMode : int32_t { Exact = 0, Cache = 1 };

// How a texel's fields are read between voxel centres: the voxel's own value throughout
// (Nearest), or trilinearly from the eight centres around (reconstruct.h).
enum class Interpolation : int32_t { Nearest = 0, Trilinear = 1 };

struct Cell {
    Deformation T;
    int32_t texel = 0;
    double kappa = 1, specular = 0, shininess = 1;  // optical density scale and Phong terms
    // The cell across each face (2 axis + side), or -1. Across face 2a + s the neighbour's
    // face 2a + (1 - s) is the same surface with the same (p, q): a ray leaving here enters
    // there with U_a = 1 - s and the other coordinates unchanged, without a new intersection.
    int32_t neighbor[6] = {-1, -1, -1, -1, -1, -1};
    // Filled by Scene::finalize: the neighbour's face across each face (hexahedra: the
    // opposite one, 2a + 1 - s; prisms: the neighbour's side over the same edge), and whether
    // that side runs along the edge the other way (then p becomes 1 - p).
    int8_t neighbor_face[6] = {1, 0, 3, 2, 5, 4};
    bool neighbor_flip[6] = {};
};

constexpr int kMaxLights = 64;

struct Light {
    int32_t type = 0;  // 0: directional (v = unit direction towards the light); 1: point (v = position)
    Vec3 v, color;
};

struct Camera {
    Vec3 eye, forward, right, up;  // orthonormal frame
    double tan_half_fov = 0.5;
};

// What a walk along one ray accumulates.
struct Accum {
    Vec3 rgb;
    double T = 1;  // transmittance so far
    double depth = INFINITY;
    // Where the ray became half covered (at `depth`; zero while it has not): the scene-space
    // point, the unit normal the shading used there (facing the viewer) and the albedo.
    Vec3 position, normal, albedo;
    int64_t evals = 0, crossings = 0;
    int64_t fallbacks = 0;  // crossings of closed-form cells (stepper.h) that Newton had to find
    int32_t first_cell = -1;
    // Walks (this ray's, and its shadow rays') ended by a guard: a walk that stopped moving
    // along the ray or spent more evaluations than its crossings allow. Never silent: the
    // renderer reports it per pixel.
    int32_t stuck = 0;
};

// One slice crossing, recorded by trace_ray for debugging and for checking exactness.
struct Crossing {
    int32_t cell, axis, evals;
    double t;
    Vec3 U;
};

// How to render: vtex.RenderSettings as the core reads it (its policy is checked there, once;
// the binding checks only what memory safety needs).
struct Settings {
    RayMode mode = RayMode::Curved;
    ShadeMode shade = ShadeMode::Normal;
    Interpolation interpolation = Interpolation::Trilinear;
    int shade_samples = 16;  // visible normals per voxel and ray (Ellipsoid)
    // Shadows cast on voxels: -1, none (only meshes are shadowed); else shadow rays from each
    // lit voxel, walked shadow_lod octree levels coarser than the voxel.
    int shadow_lod = -1;
    ShadowMode shadow_mode = ShadowMode::Exact;
    // Level of detail: each primary ray is a cone of radius lod * (half a pixel) per unit of
    // distance (over sqrt(spp) with supersampling); the walk stops at the octree level whose
    // voxel matches the cone's diameter in texel space (the radius times the largest singular
    // value of J^-1). 0: always the finest level.
    double lod = 0;
    int spp = 1;  // samples per pixel: stratified k x k jittered (spp = k^2), seeded
    uint32_t seed = 0;
    // Adaptive supersampling: > 0, a pixel gets its spp samples only where its centre's sample
    // differs from a neighbour's by more than this in a channel (colour or alpha); the others
    // keep that one sample. 0: every pixel gets spp samples.
    double refine = 0;
    // Crossings of trilinear, prism and affine cells in closed form (ExactStepper); false: by
    // Newton, as for every other kind (the reference the closed form is tested against).
    bool closed_form = true;
};

struct ShadowCache;

struct Scene {
    std::vector<Cell> cells;
    std::vector<int32_t> node_child;
    std::vector<NodeRecord> node_record;
    std::vector<uint64_t> node_near;  // built by finalize() (Octree::near)
    std::vector<Octree> texels;
    std::vector<Light> lights;
    Camera camera;
    Vec3 ambient, background;
    Settings settings;
    std::vector<double> pattern;  // the half-disc samples of settings.shade_samples, built by finalize()

    std::vector<Triangle> mesh_tris;
    std::vector<float> mesh_material;  // per triangle: r, g, b, specular, shininess

    // Built by finalize(): the outer boundary of the cells (faces without a neighbour) and a
    // BVH over it, a BVH over the cells' boxes (which cell holds a point), one over the meshes.
    // A boundary primitive is a bilinear patch over [p0, p0 + dp] x [q0, q0 + dq] of a face:
    // the whole face of an affine, trilinear or prism cell (then intersected exactly), or one
    // of the n x n pieces of a curved face, n chosen per face from how far it is from
    // bilinear. A prism's end faces are triangles (v[0..2], at (p, q) = (0,0), (1,0), (0,1)).
    struct BoundaryPrim {
        int32_t cell, face;
        bool exact;        // the patch is the face itself
        bool triangle;     // v[0..2] is a triangle (v[3] = v[1] + v[2] - v[0], for its normal)
        double sign;       // +1 when dP/dp x dP/dq points out of the cell, else -1
        Box box;           // tested before the patch itself (BVH leaves hold several)
        Vec3 v[4];         // corners at (p0, q0), (p0 + dp, q0), (p0, q0 + dq), (p0 + dp, q0 + dq)
        double p0, q0, dp, dq;
        // A piece of a curved face: how far the face may lie from it (the box is grown by as
        // much), and the piece moved that far outwards, where rays that miss the piece but
        // graze the face are caught (BoundaryHit::near). 0 for exact patches.
        double slack = 0;
        Vec3 out[4];
    };
    std::vector<BoundaryPrim> boundary_prims;
    std::vector<Box> cell_boxes;
    // The size of the scene (the diagonal of its cells' box, else of its meshes'): the unit of
    // the offsets that keep shadow rays off the surface they leave, so that a scene shrunk or
    // grown whole renders the same picture.
    double extent = 1;
    Bvh boundary, cell_bvh, meshes;
    // The volume shadows' cache of ShadowMode::Cache, once built (build_shadow_cache): it
    // depends on nothing a packed scene can change, so a render may keep it for the next.
    std::shared_ptr<const ShadowCache> shadow_cache;

    // Builds the boundary primitives (curved faces tessellated adaptively) and the BVHs.
    void finalize();
};

}  // namespace vtex

// Exact coverage of a closed triangle mesh along voxel columns (the volume mode of the
// voxelizer). Along a line, the winding number of a mesh changes by +-1 at each crossing of its
// surface, so the inside of a column is a set of intervals found by sorting its crossings: the
// coverage of every voxel along w is exact, and u, v are sampled by s x s columns per voxel.
#pragma once
#include <cstdint>

namespace vtex {

// V: nv x 3 vertices in texel space, F: nf x 3 vertex indices. Fills cov (n^3 floats, index
// (i n + j) n + k for voxel (i, j, k)) with the fraction of each voxel where |winding| > 0,
// counted over the columns whose crossings balance (a closed surface along that line), and
// open (n^2 ints, index i n + j) with the number of columns of voxel column (i, j) that do not
// balance (a hole, or a column grazing an edge of an open mesh): the caller decides those.
// Values within 1e-6 of 0 or 1 are snapped to it. Threads split the voxel columns.
void column_coverage(const double *V, int64_t nv, const int64_t *F, int64_t nf, int n, int s, int threads, float *cov,
                     int32_t *open);

}  // namespace vtex

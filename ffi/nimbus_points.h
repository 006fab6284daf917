/* nimbus_points.h — C API over OpenVDB's point grids and point rasterizers, for interchange
 * (PointDataGrid files as Houdini and points::createPointDataGrid write them) and for
 * cross-checking nimbus's splats against OpenVDB's own rasterizers.
 *
 * Same conventions as nimbus_vdb.h: every entry point is noexcept, catches every exception and
 * reports it as an nvdb_status (code + message); it returns the code (0 on success). Buffers are
 * owned by the caller; lengths are given explicitly. Grids are exchanged through .vdb files (the
 * caller reads rasters back with nvdb_file_read), so no handle crosses this API. */
#ifndef NIMBUS_POINTS_H
#define NIMBUS_POINTS_H

#include "nimbus_vdb.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Write `n` points (positions `p`, 3 doubles each, world units) as a PointDataGrid named `grid`
 *  on a linear transform of voxel size `voxel_size` to `path`. Optional per-point attributes
 *  (NULL to omit): `density` (float), `v` (3 floats, vec3s), `pscale` (float). */
int nvdbp_write_points(const char* path, const char* grid, const double* p, size_t n, double voxel_size,
                       const float* density, const float* v, const float* pscale, nvdb_status* status) NVDB_NOEXCEPT;

/** nvdbp_write_points with the positions stored by `codec` (0 NullCodec, 1 TruncateCodec (half),
 *  2 FixedPointCodec 16-bit, 3 FixedPointCodec 8-bit) and, when `compact`, every attribute whose
 *  values are all equal stored as one uniform value (points::compactAttributes). */
int nvdbp_write_points_codec(const char* path, const char* grid, const double* p, size_t n, double voxel_size,
                             const float* density, const float* v, const float* pscale, int codec, int compact,
                             nvdb_status* status) NVDB_NOEXCEPT;

/** A PointDataGrid read once into memory, for nvdbp_copy_points (opaque). */
typedef struct nvdbp_points nvdbp_points;

/** Read PointDataGrid `grid` of `path` once: `*out` holds it (free with nvdbp_close_points), `n`
 *  its point count, `has` which attributes it has (bits: 1 density, 2 v, 4 pscale, 8 Cd). Fails
 *  when points lie in inactive voxels. */
int nvdbp_open_points(const char* path, const char* grid, nvdbp_points** out, uint64_t* n, uint32_t* has,
                      nvdb_status* status) NVDB_NOEXCEPT;

/** Copy the `n` points of `pts`, in OpenVDB's leaf order, in one parallel pass over the leaves:
 *  world positions into `p` (3n doubles) and each wanted attribute into its buffer (NULL skips
 *  it): `density` (n), `v` (3n), `pscale` (n), `cd` (3n). Fails, naming the attribute, when a
 *  leaf's arrays hold fewer values than its points. */
int nvdbp_copy_points(const nvdbp_points* pts, double* p, float* density, float* v, float* pscale, float* cd,
                      nvdb_status* status) NVDB_NOEXCEPT;

/** Like nvdbp_copy_points, every value widened to double (the layout nimbus's point clouds
 *  use): world positions into `p` (3n), `density` (n), `v` (3n), `pscale` (n), `cd` (3n); NULL
 *  skips an attribute. Both copies are one loop: per leaf, positions voxel by voxel, each
 *  attribute as one run (every point of a leaf lies in an active voxel, so a leaf's points are
 *  its index range). */
int nvdbp_copy_points_f64(const nvdbp_points* pts, double* p, double* density, double* v, double* pscale, double* cd,
                          nvdb_status* status) NVDB_NOEXCEPT;

/** The leaves of `pts`: their count into `*leaves`; when `origins` (3 ints per leaf) and `first`
 *  (leaves + 1) are not NULL, each leaf's origin (index coordinates) and first point in the
 *  copy's order (the last entry is the point count). `*uniform` is 1 when the transform is a
 *  uniform scale (+ translation), with its voxel size into `*voxel_size` and its translation
 *  (world position of index (0,0,0), 3 doubles) into `translation`; else 0. */
int nvdbp_points_layout(const nvdbp_points* pts, uint64_t* leaves, int32_t* origins, uint64_t* first, int* uniform,
                        double* voxel_size, double* translation, nvdb_status* status) NVDB_NOEXCEPT;

/** One leaf of an open point grid as nvdbp_points_leaves hands it out, read in place: every
 *  pointer stays valid until nvdbp_close_points frees the grid. */
typedef struct nvdbp_leaf {
    /** Index coordinates of the leaf's voxel (0, 0, 0) (multiples of 8). */
    int32_t origin[3];
    /** Points in the leaf (offsets[511]). */
    uint32_t count;
    /** 512 end indices, one per voxel in OpenVDB's order (offset = 64 x + 8 y + z): voxel o holds
     *  points offsets[o - 1] .. offsets[o] (from 0 for o = 0); non-decreasing, checked. */
    const uint32_t* offsets;
    /** 3·count voxel-space offsets of the points from their voxel's centre (P). */
    const float* p;
    /** count `density` values, or NULL (not asked for, or absent). */
    const float* density;
    /** 3·count `v` values (world units per second), or NULL (not asked for, or absent). */
    const float* v;
} nvdbp_leaf;

/** The leaves of `pts` read in place (n_leaves must be the count nvdbp_points_layout gives), one
 *  parallel pass: `out[k]` points at leaf k's offsets, P and wanted attributes (`want` bits: 1
 *  density, 2 v) in the grid's own arrays when they are stored raw (NullCodec, not uniform, in
 *  memory); any other array (a compressed codec, a uniform value) is decoded once into a buffer
 *  the handle owns. `decoded` (3 counts: P, density, v) receives how many leaves needed that
 *  copy. Fails, naming the leaf, when a leaf's offsets are not non-decreasing up to its point
 *  count or an array holds fewer values than the leaf's points. */
int nvdbp_points_leaves(nvdbp_points* pts, uint32_t want, nvdbp_leaf* out, uint64_t n_leaves, uint64_t* decoded,
                        nvdb_status* status) NVDB_NOEXCEPT;

/** Free what nvdbp_open_points returned (NULL is fine). */
void nvdbp_close_points(nvdbp_points* pts) NVDB_NOEXCEPT;

/** points::rasterizeTrilinear<false, float> of attribute `attr` of PointDataGrid `grid` of
 *  `in_path` (the weighted average Σwᵢaᵢ/Σwᵢ), written as float grid `out_grid` to `out_path`. */
int nvdbp_rasterize_trilinear(const char* in_path, const char* grid, const char* attr, const char* out_path,
                              const char* out_grid, nvdb_status* status) NVDB_NOEXCEPT;

/** points::FrustumRasterizer in ACCUMULATE mode on the point grid's own linear transform:
 *  attribute `attr` ("" for a uniform density of 1) summed into float grid `out_grid` of
 *  `out_path`. `use_radius` spreads each point over a sphere of its `pscale`; `motion_blur`
 *  smears it along `v` over [shutter_start, shutter_end] frames at `fps` with `samples` steps. */
int nvdbp_frustum_accumulate(const char* in_path, const char* grid, const char* attr, int use_radius,
                             int motion_blur, float fps, float shutter_start, float shutter_end, int samples,
                             const char* out_path, const char* out_grid, nvdb_status* status) NVDB_NOEXCEPT;

/** points::FrustumRasterizer in ACCUMULATE mode into the frustum transform `frustum` (kind
 *  NVDB_MAP_FRUSTUM; any other kind is an error): attribute `attr` ("" for 1 per point) of
 *  PointDataGrid `grid` of `in_path` summed per voxel of the frustum's index space (no radius:
 *  each point or each DDA step of its motion path goes to one voxel), written as float grid
 *  `out_grid` of `out_path` on that transform. `scale_by_voxel_volume` divides each contribution
 *  by OpenVDB's voxelSize(ijk).product() (edge lengths at the voxel, not the Jacobian);
 *  `clip_to_frustum` drops contributions outside the frustum's bbox. `motion_blur` smears along
 *  `v` over [shutter_start, shutter_end] frames at `fps` with `samples` (≥ 2) positions. */
int nvdbp_frustum_accumulate_into(const char* in_path, const char* grid, const char* attr,
                                  const nvdb_transform* frustum, int scale_by_voxel_volume, int clip_to_frustum,
                                  int motion_blur, float fps, float shutter_start, float shutter_end, int samples,
                                  const char* out_path, const char* out_grid, nvdb_status* status) NVDB_NOEXCEPT;

/** tools::ParticlesToLevelSet (no attribute transfer, minimum radius 0 so every sphere is kept):
 *  `n` spheres (world centres `p`, 3 doubles each; world radii `r`) as a narrow-band level set of
 *  voxel size `voxel_size` and half width `half_width` voxels (background half_width·voxel_size),
 *  finalized, written as float grid `out_grid` to `out_path`. */
int nvdbp_particles_to_level_set(const double* p, const double* r, size_t n, double voxel_size, double half_width,
                                 const char* out_path, const char* out_grid, nvdb_status* status) NVDB_NOEXCEPT;

/** Time one OpenVDB rasterization of PointDataGrid `grid` of `in_path`, for benchmarks: `mode` 0
 *  rasterizeTrilinear of `attr`; 1 FrustumRasterizer accumulate of `attr` (nearest voxel); 2 the
 *  same with spheres of `pscale`; 3 the same as 1 with velocity motion blur over [0, 1] frame at
 *  `fps` with 2 samples. Wall seconds of reading the grid from the file into `read_seconds`, of
 *  the rasterize call into `seconds`, the sum of the result's active values into `sum`. */
int nvdbp_time_rasterize(const char* in_path, const char* grid, const char* attr, int mode, float fps,
                         double* read_seconds, double* seconds, double* sum, nvdb_status* status) NVDB_NOEXCEPT;

/** Like nvdbp_time_rasterize, from `n` points in memory (world positions `p`, triples; optional
 *  float `density`, `v` triples and `pscale`): builds the PointDataGrid (point index grid,
 *  createPointDataGrid, the attributes) in a linear transform of `voxel_size`, then rasterizes.
 *  Wall seconds of the build into `build_seconds`, of the rasterization into `raster_seconds`. */
int nvdbp_time_build_rasterize(const double* p, size_t n, double voxel_size, const float* density, const float* v,
                               const float* pscale, const char* attr, int mode, float fps, double* build_seconds,
                               double* raster_seconds, double* sum, nvdb_status* status) NVDB_NOEXCEPT;

#ifdef __cplusplus
}
#endif

#endif

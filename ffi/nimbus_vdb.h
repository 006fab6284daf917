/*
 * nimbus_vdb.h
 *
 * A small C interface to OpenVDB used by nimbus (the Rust crate's `vdb` module is its only
 * caller). The interface is bulk oriented: whole leaves, tiles and point batches cross it in
 * single calls through caller-allocated flat buffers.
 *
 * Conventions
 *  - Every function returns an nvdb_code (NVDB_OK == 0) and, when given a non-NULL status,
 *    fills it with the code and a NUL-terminated message. No C++ exception ever leaves the
 *    library: all of them are turned into a status.
 *  - Handles (nvdb_grid, nvdb_grid_set) are opaque and owned by the caller, who releases them
 *    with the matching nvdb_*_free function. Only nvdb_grid_move_leaves, nvdb_grid_add_leaves
 *    and nvdb_grid_add_tiles change a grid handle (the caller holding it alone); otherwise it
 *    never changes after creation, so its const functions may be called from several threads
 *    at once.
 *  - Strings returned through info structs are owned by the handle and stay valid until it is
 *    freed.
 *  - All coordinates are OpenVDB index coordinates: voxel (i,j,k) has its centre at (i,j,k).
 *  - Matrices are 16 doubles, row-major, in OpenVDB's row-vector convention: a point transforms
 *    as p' = p * M, so the translation is in the last row (elements 12, 13, 14).
 *  - Leaf data is delivered in x-fastest order inside each 8^3 leaf: voxel (x,y,z) relative to
 *    the leaf origin has linear index n = x + 8*y + 64*z. Values of vec3s grids are interleaved
 *    per voxel (3 floats). A leaf's active mask is 8 uint64 words; bit n lives in word n/64 at
 *    bit n%64, so word z holds the z-slab with bit x + 8*y. (OpenVDB's own leaf order is
 *    z-fastest; the library transposes.)
 *  - Only grids of value type "float" and "vec3s" have leaf/tile/sampling functions; handles of
 *    other types can be inspected (name, type, class, transform) so callers can refuse them.
 *
 * Call nvdb_initialize() once before anything else (it is idempotent and thread safe).
 */

#ifndef NIMBUS_VDB_H
#define NIMBUS_VDB_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
#define NVDB_NOEXCEPT noexcept
extern "C" {
#else
#define NVDB_NOEXCEPT
#endif

/* ---------------------------------------------------------------------------------------- */
/* Status                                                                                   */
/* ---------------------------------------------------------------------------------------- */

/** Result codes of every entry point. */
typedef enum nvdb_code {
    NVDB_OK = 0,
    NVDB_ERR_NOT_FOUND = 1,        /**< the file (or a directory on its path) does not exist */
    NVDB_ERR_NOT_VDB = 2,          /**< the file is not a VDB file (bad magic number) */
    NVDB_ERR_CORRUPT = 3,          /**< truncated or corrupted VDB data */
    NVDB_ERR_NO_SUCH_GRID = 4,     /**< a requested grid name is not in the file */
    NVDB_ERR_UNSUPPORTED_TYPE = 5, /**< the grid's value type is not float or vec3s */
    NVDB_ERR_INVALID_ARGUMENT = 6, /**< bad buffer size, misaligned origin, bad matrix, ... */
    NVDB_ERR_WRITE = 7,            /**< the output file could not be written */
    NVDB_ERR_NO_BLOSC = 8,         /**< blosc compression requested but not compiled in */
    NVDB_ERR_OPENVDB = 9,          /**< any other openvdb::Exception */
    NVDB_ERR_STD = 10,             /**< any other std::exception (including bad_alloc) */
    NVDB_ERR_UNKNOWN = 11,         /**< an exception of unknown type */
    NVDB_ERR_CANNOT_OPEN = 12      /**< the file exists but cannot be opened (permission
                                        denied, ...); the message has the OS error */
} nvdb_code;

/** Caller-provided error report. `detail` is the index of the offending requested name for
 *  NVDB_ERR_NO_SUCH_GRID and -1 otherwise. */
typedef struct nvdb_status {
    int32_t code;
    int32_t detail;
    char message[1024];
} nvdb_status;

/* ---------------------------------------------------------------------------------------- */
/* Plain data                                                                               */
/* ---------------------------------------------------------------------------------------- */

/** Grid class (GridBase::getGridClass). */
typedef enum nvdb_grid_class {
    NVDB_CLASS_UNKNOWN = 0,
    NVDB_CLASS_LEVEL_SET = 1,
    NVDB_CLASS_FOG_VOLUME = 2,
    NVDB_CLASS_STAGGERED = 3
} nvdb_grid_class;

/** File compression used by nvdb_file_write. */
typedef enum nvdb_compression {
    NVDB_COMPRESS_NONE = 0,  /**< raw values, no active-mask compression */
    NVDB_COMPRESS_ZIP = 1,   /**< zlib + active-mask compression */
    NVDB_COMPRESS_BLOSC = 2, /**< blosc + active-mask compression */
    NVDB_COMPRESS_ACTIVE = 3 /**< active-mask compression alone (what OpenVDB stores for level
                                  sets and fog volumes when asked for zip) */
} nvdb_compression;

/** Kind of a transform. */
typedef enum nvdb_map_kind {
    NVDB_MAP_LINEAR = 0,  /**< any affine map (scale, translate, unitary, affine ...) */
    NVDB_MAP_FRUSTUM = 1  /**< math::NonlinearFrustumMap */
} nvdb_map_kind;

/** An index-to-world transform.
 *  Linear: `matrix` is the index-to-world matrix (row-vector convention, see top of file) and
 *  `map_type` the OpenVDB map type name ("UniformScaleMap", "AffineMap", ...). On input an
 *  empty `map_type` picks the simplest map that represents the matrix exactly; a given name
 *  reproduces that map type (an error if the matrix does not fit it).
 *  Frustum: `bbox_min`/`bbox_max` is the index-space box mapped to the frustum, `taper` the
 *  near/far plane ratio, `depth` the depth in the secondary map's units and `matrix` the
 *  secondary linear map. `map_type` is "NonlinearFrustumMap" on output and ignored on input. */
typedef struct nvdb_transform {
    int32_t kind;
    char map_type[64];
    double matrix[16];
    double bbox_min[3];
    double bbox_max[3];
    double taper;
    double depth;
} nvdb_transform;

/** Kinds of metadata values that cross the interface. */
typedef enum nvdb_meta_kind {
    NVDB_META_STRING = 0,
    NVDB_META_BOOL = 1,
    NVDB_META_INT32 = 2,
    NVDB_META_INT64 = 3,
    NVDB_META_FLOAT = 4,
    NVDB_META_DOUBLE = 5,
    NVDB_META_VEC3I = 6,
    NVDB_META_VEC3S = 7,
    NVDB_META_VEC3D = 8
} nvdb_meta_kind;

/** One metadata entry. Integers (bool as 0/1, int32, int64, vec3i) use `ints`, reals (float,
 *  double, vec3s, vec3d) use `reals`; floats are widened exactly. Strings are `str_len` bytes
 *  at `str` (also NUL-terminated on output). */
typedef struct nvdb_meta {
    const char* name;
    int32_t kind;
    const char* str;
    size_t str_len;
    int64_t ints[3];
    double reals[3];
} nvdb_meta;

/** Summary of a grid. Strings are owned by the handle. For vec3 grids `vector_type` is the
 *  GridBase::vecTypeToString name; it is "" for other grids. `components` is 1 for float,
 *  3 for vec3s and 0 for any other value type. Background uses `components` floats.
 *  `active_tiles` counts active non-leaf tiles; `inactive_tiles` counts inactive non-leaf tiles
 *  whose value differs from the background; `tile_count` = active_tiles + inactive_tiles is
 *  the number of tiles nvdb_grid_copy_tiles delivers. The active box is empty (min > max)
 *  when the grid has no active value. Statistics are zero for non-float/vec3s grids. */
typedef struct nvdb_grid_info {
    const char* name;
    const char* value_type;
    const char* vector_type;
    int32_t grid_class;
    int32_t components;
    float background[3];
    uint64_t active_voxels;
    uint64_t leaf_count;
    uint64_t active_tiles;
    uint64_t inactive_tiles;
    uint64_t tile_count;
    uint64_t mem_bytes;
    int32_t bbox_min[3];
    int32_t bbox_max[3];
    size_t meta_count;
} nvdb_grid_info;

/** Everything nvdb_grid_create needs besides the voxel data. `value_type` is "float" or
 *  "vec3s"; `vector_type` may be NULL or "" (default: invariant, only for vec3s). */
typedef struct nvdb_grid_desc {
    const char* name;
    const char* value_type;
    int32_t grid_class;
    const char* vector_type;
    float background[3];
    nvdb_transform transform;
    const nvdb_meta* meta;
    size_t meta_count;
} nvdb_grid_desc;

/** Opaque handle to one grid. */
typedef struct nvdb_grid nvdb_grid;

/** Opaque list of grid handles returned by file functions. */
typedef struct nvdb_grid_set nvdb_grid_set;

/** Opaque file-level metadata of a VDB file (an openvdb::MetaMap). */
typedef struct nvdb_file_meta nvdb_file_meta;

/* ---------------------------------------------------------------------------------------- */
/* Library                                                                                  */
/* ---------------------------------------------------------------------------------------- */

/** Register OpenVDB's types (openvdb::initialize). Idempotent. */
int nvdb_initialize(nvdb_status* status) NVDB_NOEXCEPT;

/** Whether this OpenVDB build has blosc compression. */
int nvdb_has_blosc(void) NVDB_NOEXCEPT;

/** Bound the worker threads OpenVDB (through TBB) may use in this process to `n` (>= 1):
 *  installs a process-wide tbb::global_control(max_allowed_parallelism, n), replacing the one
 *  an earlier call installed (the new bound takes effect before the old is released). The
 *  bound holds until the next call or process exit. n < 1 is NVDB_ERR_INVALID_ARGUMENT and
 *  leaves the current bound in place. Thread safe. */
int nvdb_set_max_threads(int32_t n, nvdb_status* status) NVDB_NOEXCEPT;

/** Self-check of exception transport from TBB worker threads: runs a tbb::parallel_for whose
 *  first iteration on the caller waits (once, up to one second) for a worker to join, then one
 *  iteration throws on a thread
 *  other than the caller's: `kind` 0 an openvdb::ValueError, 1 std::bad_alloc, 2 an int (not a
 *  std::exception), 3 nothing. The exception reaches the caller's guard() (oneTBB re-throws it
 *  there), so the status is NVDB_ERR_OPENVDB, NVDB_ERR_STD, NVDB_ERR_UNKNOWN or NVDB_OK.
 *  `*on_worker` is set to 1 when the throw happened on a worker thread (0 when TBB ran every
 *  iteration on the caller, e.g. under a one-thread bound). */
int nvdb_check_worker_exceptions(int32_t kind, int32_t* on_worker,
                                 nvdb_status* status) NVDB_NOEXCEPT;

/** The number of threads OpenVDB (TBB) may use now: tbb::global_control::active_value(
 *  max_allowed_parallelism), i.e. the smallest bound of all live controls in the process (TBB's
 *  default, the hardware concurrency, when there is none). */
int nvdb_max_threads(size_t* out, nvdb_status* status) NVDB_NOEXCEPT;

/* ---------------------------------------------------------------------------------------- */
/* Files                                                                                    */
/* ---------------------------------------------------------------------------------------- */

/** List the grids of `path` reading only metadata, in name order (io::File keeps its grid
 *  descriptors sorted by name): the handles have the grid's name, type, class, metadata and
 *  transform but an empty tree (their statistics are zero). */
int nvdb_file_list(const char* path, nvdb_grid_set** out, nvdb_status* status) NVDB_NOEXCEPT;

/** Read grids of `path`. Grids of any value type are read.
 *  With `names == NULL` all grids in file order: the whole file is parsed through a stream that
 *  throws on short reads, so that truncation is always reported as NVDB_ERR_CORRUPT.
 *  Otherwise one grid per name in the given order (the first grid of that name; as in
 *  io::File, "name[N]" picks the N-th of several grids called "name"), and only those grids
 *  are read, with io::File::readGrid: the other grids' data is neither parsed nor held.
 *  When every named grid is a float or vec3s tree, the file is opened with delayed loading
 *  (mapped, no private copy) and every leaf, its file position first checked against the
 *  damaged-file walk's, is decompressed in parallel before this returns (no leaf is left in
 *  the file); other types are read serially. A missing name is NVDB_ERR_NO_SUCH_GRID with `detail` its index, found
 *  before any voxel data is read. Truncation anywhere in the file is NVDB_ERR_CORRUPT (every
 *  grid descriptor's end offset is checked against the file size first, since io::File's
 *  seeking reader does not notice short reads), and so is damaged data in a grid that is read. */
int nvdb_file_read(const char* path, const char* const* names, size_t name_count,
                   nvdb_grid_set** out, nvdb_status* status) NVDB_NOEXCEPT;

/** nvdb_file_read, except that the leaves of float and vec3s grids read with delayed loading
 *  are only checked (each leaf's file position against the damaged-file walk's), not decoded:
 *  nvdb_grid_move_leaves decodes them from the file straight into its buffers, in tree order
 *  (its errors on damaged data are then NVDB_ERR_CORRUPT naming the file). Meant for handles
 *  that are moved whole into native blocks at once; anything else that reads their values
 *  makes OpenVDB load the leaf from its mapping of the file. */
int nvdb_file_read_deferred(const char* path, const char* const* names, size_t name_count,
                            nvdb_grid_set** out, nvdb_status* status) NVDB_NOEXCEPT;

/** Write `count` grids (of any value type) to `path` (overwriting it). Plain-valued grids
 *  (float, double, int32, int64, vec3s/d/i) have their leaves compressed in parallel, writing
 *  the bytes OpenVDB's serial writer writes. `half` stores float
 *  data as 16-bit half floats. `file_meta` (may be NULL: none) is written as the file-level
 *  metadata, every entry of it, including kinds that nvdb_file_meta_get does not list. The
 *  grids themselves are not modified. */
int nvdb_file_write(const char* path, const nvdb_grid* const* grids, size_t count,
                    int32_t compression, int32_t half, const nvdb_file_meta* file_meta,
                    nvdb_status* status) NVDB_NOEXCEPT;

/** On the calling thread only, make nvdb_file_write use OpenVDB's own serial buffer writer
 *  (on != 0) instead of the shim's parallel one (0, the default), which writes the same bytes:
 *  the reference the parallel writer is tested against. */
void nvdb_set_reference_writer(int32_t on) NVDB_NOEXCEPT;

/** Read the file-level metadata of `path` (io::File::getMetadata) into a new handle, after the
 *  same checks as nvdb_file_list. The handle keeps every entry for nvdb_file_write. */
int nvdb_file_read_meta(const char* path, nvdb_file_meta** out, nvdb_status* status) NVDB_NOEXCEPT;

/** A new file-metadata handle holding `count` entries (kinds of nvdb_meta_kind; names unique
 *  and non-empty; the last of equal names wins, as in openvdb::MetaMap::insertMeta). */
int nvdb_file_meta_create(const nvdb_meta* entries, size_t count, nvdb_file_meta** out,
                          nvdb_status* status) NVDB_NOEXCEPT;

/** Entries of a file-metadata handle whose kind is in nvdb_meta_kind (in name order). */
size_t nvdb_file_meta_len(const nvdb_file_meta* meta) NVDB_NOEXCEPT;

/** Entries of a file-metadata handle of other kinds (matrices, user types...): not listed,
 *  but written back by nvdb_file_write. */
size_t nvdb_file_meta_unlisted(const nvdb_file_meta* meta) NVDB_NOEXCEPT;

/** Listed entry `index` (< nvdb_file_meta_len); pointers are owned by the handle. */
int nvdb_file_meta_get(const nvdb_file_meta* meta, size_t index, nvdb_meta* out,
                       nvdb_status* status) NVDB_NOEXCEPT;

/** Free a file-metadata handle. NULL is ignored. */
void nvdb_file_meta_free(nvdb_file_meta* meta) NVDB_NOEXCEPT;

/** Number of handles in a set. */
size_t nvdb_grid_set_len(const nvdb_grid_set* set) NVDB_NOEXCEPT;

/** Move handle `index` out of the set (NULL if out of range or already taken). */
nvdb_grid* nvdb_grid_set_take(nvdb_grid_set* set, size_t index) NVDB_NOEXCEPT;

/** Free a set and every handle still in it. NULL is ignored. */
void nvdb_grid_set_free(nvdb_grid_set* set) NVDB_NOEXCEPT;

/* ---------------------------------------------------------------------------------------- */
/* Grids                                                                                    */
/* ---------------------------------------------------------------------------------------- */

/** Free a grid handle. NULL is ignored. */
void nvdb_grid_free(nvdb_grid* grid) NVDB_NOEXCEPT;

/** Fill `info` with the grid's summary and statistics. */
int nvdb_grid_get_info(const nvdb_grid* grid, nvdb_grid_info* info,
                       nvdb_status* status) NVDB_NOEXCEPT;

/** What `nimbus info` reports about a float/vec3s grid, computed on OpenVDB's own tree (leaves
 *  reduced in parallel, no copy). Counts are over active values: leaf voxels weigh 1, active
 *  tiles their voxel count. A value with a NaN component counts in `nan_count` only; otherwise
 *  one with an infinite component counts in `inf_count` and stays in the range. The range is
 *  over the value (float) or its length sqrt(x*x + y*y + z*z) in float (vec3s); `has_range` is
 *  0 when no active value is free of NaN. The index box is exact (voxel granularity; empty:
 *  min > max). `tiles_by_level[l-1]` counts the tiles nvdb_grid_copy_tiles delivers at level l
 *  (1: 8^3, 2: 128^3, 3: 4096^3 voxels); `lower_nodes` counts the 128^3 internal nodes that
 *  hold a leaf or a delivered level-1 tile. The window is the box of every leaf node and
 *  delivered tile (empty: min > max). */
typedef struct nvdb_grid_scan {
    uint64_t active_voxels;
    int32_t bbox_min[3];
    int32_t bbox_max[3];
    int32_t window_min[3];
    int32_t window_max[3];
    uint64_t tiles_by_level[3];
    uint64_t lower_nodes;
    uint64_t nan_count;
    uint64_t inf_count;
    int32_t has_range;
    float range_min;
    float range_max;
} nvdb_grid_scan;

/** Fill `out` with the grid's nvdb_grid_scan (float/vec3s grids of the standard 5-4-3 tree). */
int nvdb_grid_scan_values(const nvdb_grid* grid, nvdb_grid_scan* out,
                          nvdb_status* status) NVDB_NOEXCEPT;

/** Metadata entry `index` (< info.meta_count). Grid-level keys with dedicated fields (name,
 *  class, vector_type), the `file_*` statistics and is_saved_as_half_float are left out, and so
 *  are entries of kinds not in nvdb_meta_kind. Pointers are owned by the handle. */
int nvdb_grid_get_meta(const nvdb_grid* grid, size_t index, nvdb_meta* out,
                       nvdb_status* status) NVDB_NOEXCEPT;

/** The grid's transform. */
int nvdb_grid_get_transform(const nvdb_grid* grid, nvdb_transform* out,
                            nvdb_status* status) NVDB_NOEXCEPT;

/** Copy every leaf of a float/vec3s grid: `origins` gets 3*leaf_count int32, `values`
 *  512*C*leaf_count floats (x-fastest, see top of file), `masks` 8*leaf_count words.
 *  `leaf_count` must equal info.leaf_count. Leaves come in tree order. */
int nvdb_grid_copy_leaves(const nvdb_grid* grid, size_t leaf_count, int32_t* origins,
                          float* values, uint64_t* masks, nvdb_status* status) NVDB_NOEXCEPT;

/** Copy the non-leaf tiles of a float/vec3s grid (level >= 1, inactive tiles equal to the
 *  background skipped): `origins` 3*tile_count int32 (the tile's minimum voxel), `dims`
 *  tile_count edge lengths in voxels (8, 128 or 4096 for the standard tree), `values`
 *  C*tile_count floats, `active` tile_count bytes (0/1). `tile_count` must equal
 *  info.tile_count. */
int nvdb_grid_copy_tiles(const nvdb_grid* grid, size_t tile_count, int32_t* origins,
                         int32_t* dims, float* values, uint8_t* active,
                         nvdb_status* status) NVDB_NOEXCEPT;

/** Build a float or vec3s grid from flat buffers laid out as nvdb_grid_copy_leaves and
 *  nvdb_grid_copy_tiles deliver them. Leaf origins must be multiples of 8, tile dims a node
 *  size of the tree and tile origins multiples of it. Tiles stay tiles. */
int nvdb_grid_create(const nvdb_grid_desc* desc, size_t leaf_count, const int32_t* leaf_origins,
                     const float* leaf_values, const uint64_t* leaf_masks, size_t tile_count,
                     const int32_t* tile_origins, const int32_t* tile_dims,
                     const float* tile_values, const uint8_t* tile_active, nvdb_grid** out,
                     nvdb_status* status) NVDB_NOEXCEPT;

/** Union of the index boxes of every leaf node of a float/vec3s grid (min > max when it has
 *  no leaf). */
int nvdb_grid_leaf_bounds(const nvdb_grid* grid, int32_t* min_xyz, int32_t* max_xyz,
                          nvdb_status* status) NVDB_NOEXCEPT;

/** Move up to `count` leaves out of a float/vec3s grid, in tree order: leaf i's origin goes to
 *  origins[3i..3i+3], its 512*C values (x fastest) to values[i] and its 8 mask words to
 *  masks[i], copied in parallel; then the leaves are removed from the tree (each replaced by an
 *  inactive background tile), so their memory is freed as the caller's copy grows. `*moved`
 *  gets the number moved (0 when no leaf is left). The grid's statistics, tiles and leaves are
 *  those of a different grid afterwards: the caller owns the handle alone and frees it after
 *  the last call. If another handle shares the tree, the tree is first copied (the other
 *  handle is never changed). */
int nvdb_grid_move_leaves(nvdb_grid* grid, size_t count, int32_t* origins, float* const* values,
                          uint64_t* const* masks, size_t* moved,
                          nvdb_status* status) NVDB_NOEXCEPT;

/** Add `count` leaves to a float/vec3s grid the caller is building (made by nvdb_grid_create
 *  and not yet shared): leaf i has origin origins[3i..3i+3] (multiples of 8), values values[i]
 *  (512*C floats, x fastest) and mask masks[i] (8 words). Leaves are built in parallel and then
 *  linked into the tree; an existing leaf at the same origin is replaced. With
 *  `skip_background`, a leaf with no active voxel whose values are all bit-identical to the
 *  background is left out. The caller may free its buffers when the call returns. */
int nvdb_grid_add_leaves(nvdb_grid* grid, size_t count, const int32_t* origins,
                         const float* const* values, const uint64_t* const* masks,
                         int32_t skip_background, nvdb_status* status) NVDB_NOEXCEPT;

/** Add `count` tiles to a grid being built, laid out as nvdb_grid_copy_tiles delivers them. */
int nvdb_grid_add_tiles(nvdb_grid* grid, size_t count, const int32_t* origins,
                        const int32_t* dims, const float* values, const uint8_t* active,
                        nvdb_status* status) NVDB_NOEXCEPT;

/* ---------------------------------------------------------------------------------------- */
/* Batched queries (thread safe; each call uses its own accessor)                           */
/* ---------------------------------------------------------------------------------------- */

/** Map `count` world points (3 doubles each) to index space with the grid's transform. */
int nvdb_grid_world_to_index(const nvdb_grid* grid, size_t count, const double* world_xyz,
                             double* index_xyz, nvdb_status* status) NVDB_NOEXCEPT;

/** Map `count` index points (3 doubles each) to world space with the grid's transform. */
int nvdb_grid_index_to_world(const nvdb_grid* grid, size_t count, const double* index_xyz,
                             double* world_xyz, nvdb_status* status) NVDB_NOEXCEPT;

/** Read the values at `count` voxels `ijk` (3 int32 each) through a ValueAccessor:
 *  `values` gets C floats per voxel; `active` (may be NULL) one 0/1 byte per voxel. */
int nvdb_grid_get_values(const nvdb_grid* grid, size_t count, const int32_t* ijk, float* values,
                         uint8_t* active, nvdb_status* status) NVDB_NOEXCEPT;

/** Trilinear samples (tools::BoxSampler) at `count` index-space points (3 doubles each):
 *  `values` gets C floats per point. */
int nvdb_grid_sample_box(const nvdb_grid* grid, size_t count, const double* index_xyz,
                         float* values, nvdb_status* status) NVDB_NOEXCEPT;

/* ---------------------------------------------------------------------------------------- */
/* Level sets                                                                               */
/* ---------------------------------------------------------------------------------------- */

/** Boolean operations of nvdb_level_set_csg. */
typedef enum nvdb_csg_op {
    NVDB_CSG_UNION = 0,        /**< tools::csgUnionCopy: inside either */
    NVDB_CSG_INTERSECTION = 1, /**< tools::csgIntersectionCopy: inside both */
    NVDB_CSG_DIFFERENCE = 2    /**< tools::csgDifferenceCopy: inside a, outside b */
} nvdb_csg_op;

/** Flags of nvdb_mesh_to_level_set (the values of tools::MeshToVolumeFlags). */
typedef enum nvdb_mesh_flags {
    NVDB_MESH_KEEP_INTERSECTING_VOXELS = 0x2, /**< DISABLE_INTERSECTING_VOXEL_REMOVAL */
    NVDB_MESH_NO_RENORMALIZATION = 0x4,       /**< DISABLE_RENORMALIZATION: keep the exact
                                                   distances of the voxels next to the surface */
    NVDB_MESH_NO_BAND_TRIMMING = 0x8          /**< DISABLE_NARROW_BAND_TRIMMING */
} nvdb_mesh_flags;

/** Narrow-band signed distance level set of a triangle mesh (tools::meshToVolume, flags 0,
 *  i.e. what tools::meshToLevelSet does, with separate band widths).
 *  Vertices are world-space xyz triples: exactly one of `xyz_f32` / `xyz_f64` is non-NULL.
 *  `triangles` holds 3*triangle_count vertex indices (each < vertex_count). The transform is
 *  math::Transform::createLinearTransform(voxel_size) (index (i,j,k) at world (i,j,k)*h);
 *  vertices are mapped to index space in double precision, then handed to OpenVDB as Vec3s.
 *  `ext_band` and `int_band` are half widths in voxels (> 0). The result is a float grid of
 *  class level set named `name` with background ext_band*voxel_size.
 *  `flags` is a combination of the nvdb_mesh_flags below (0: OpenVDB's defaults, as
 *  tools::meshToLevelSet). */
int nvdb_mesh_to_level_set(const float* xyz_f32, const double* xyz_f64, size_t vertex_count,
                           const uint32_t* triangles, size_t triangle_count, double voxel_size,
                           float ext_band, float int_band, int32_t flags, const char* name,
                           nvdb_grid** out, nvdb_status* status) NVDB_NOEXCEPT;

/** CSG of two float level-set grids (an nvdb_csg_op) into a new handle; the inputs are not
 *  modified. OpenVDB's CSG works in index space, so when the transforms differ both operands
 *  are first brought onto the finer transform (smaller voxel size; `a`'s on a tie) with
 *  tools::resampleToMatch<tools::BoxSampler>, which rebuilds level sets
 *  (tools::levelSetRebuild) keeping the resampled operand's background in world units.
 *  The result has the target transform, the name and metadata of `a`, and the smaller of the
 *  two backgrounds (world units): when they differ, values beyond it are made inactive at
 *  +-background (as nimbus's native CSG does). */
int nvdb_level_set_csg(const nvdb_grid* a, const nvdb_grid* b, int32_t op, nvdb_grid** out,
                       nvdb_status* status) NVDB_NOEXCEPT;

#ifdef __cplusplus
} /* extern "C" */
#endif

#endif /* NIMBUS_VDB_H */

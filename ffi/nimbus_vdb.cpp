// nimbus_vdb.cpp: implementation of the C interface declared in nimbus_vdb.h.
//
// Layout: the exported entry points come first; every one of them is noexcept and runs its
// body through guard(), which turns every C++ exception into an nvdb_status. The internals
// (handle types, error plumbing, type dispatch, leaf transposition, transform conversion) are
// in the anonymous namespace below the entry points, announced by forward declarations.

#include "nimbus_vdb.h"

#include <openvdb/openvdb.h>
#include <openvdb/io/File.h>
#include <openvdb/io/GridDescriptor.h>
#include <openvdb/io/Stream.h>
#include <openvdb/io/io.h>
#include <openvdb/math/Maps.h>
#include <openvdb/math/Transform.h>
#include <openvdb/tools/ChangeBackground.h>
#include <openvdb/tools/Composite.h>
#include <openvdb/tools/GridTransformer.h>
#include <openvdb/tools/Interpolation.h>
#include <openvdb/tools/MeshToVolume.h>
#include <openvdb/tools/Prune.h>
#include <openvdb/util/NullInterrupter.h>

#include <tbb/blocked_range.h>
#include <tbb/global_control.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <mutex>
#include <thread>
#include <cerrno>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <ios>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <new>
#include <sstream>
#include <string>
#include <type_traits>
#include <vector>

// ---------------------------------------------------------------------------------------------
// Handle types (complete definitions of the opaque structs)
// ---------------------------------------------------------------------------------------------

namespace {
struct MetaEntry {
    std::string name;
    int32_t kind = 0;
    std::string str;
    int64_t ints[3] = {0, 0, 0};
    double reals[3] = {0.0, 0.0, 0.0};
};
} // namespace

/// Where the leaves of a grid read with deferred decoding are in its file (defined below).
struct DeferredLeaves;

struct nvdb_grid {
    openvdb::GridBase::Ptr grid;
    // Set by nvdb_file_read_deferred: the tree's leaves are still in the file (checked against
    // the damaged-file walk) and nvdb_grid_move_leaves decodes them straight into its buffers.
    std::shared_ptr<const DeferredLeaves> deferred;
    std::string name;
    std::string value_type;
    std::string vector_type;
    std::vector<MetaEntry> meta;
    // nvdb_grid_get_info's statistics walk the whole tree: computed once and kept until a
    // function that changes the tree (move/add leaves or tiles) clears `info_valid`.
    mutable std::mutex info_mutex;
    mutable bool info_valid = false;
    mutable nvdb_grid_info info_cache{};
};

struct nvdb_file_meta {
    openvdb::MetaMap map;
    std::vector<MetaEntry> entries;
    size_t unlisted = 0;
};

struct nvdb_grid_set {
    std::vector<nvdb_grid*> grids;
    ~nvdb_grid_set()
    {
        for (nvdb_grid* g : grids) delete g;
    }
};

// ---------------------------------------------------------------------------------------------
// Internals used by the entry points (defined further down)
// ---------------------------------------------------------------------------------------------

namespace {

/// An error raised deliberately by the shim, carrying its status code.
struct Failure {
    nvdb_code code;
    int32_t detail;
    std::string message;
};

[[noreturn]] void raise(nvdb_code code, int32_t detail, const char* fmt, ...);

/// Run `body`, turning every exception into a status. `io_code` is the code reported for
/// openvdb::IoError and std::ios_base::failure, `vdb_code` the one for any other
/// openvdb::Exception; `what` and `path` prefix the message.
template<typename Body>
int guard(nvdb_status* status, nvdb_code io_code, nvdb_code vdb_code, const char* what,
          const char* path, Body&& body) noexcept;

/// guard() for calls whose OpenVDB exceptions are plain library errors.
template<typename Body>
int guard(nvdb_status* status, nvdb_code io_code, const char* what, const char* path,
          Body&& body) noexcept
{
    return guard(status, io_code, NVDB_ERR_OPENVDB, what, path, std::forward<Body>(body));
}

int report(nvdb_status* status, nvdb_code code, int32_t detail, const char* fmt, ...) noexcept;

void check_vdb_file(const char* path);
/// What the damaged-file walk learnt about the grids it walked, for the delayed-loading read.
struct WalkedLeaves {
    /// Every walked grid is a float or vec3s 5-4-3 tree (not an instance) in a file with grid
    /// offsets and format 222 or later: io::File's delayed loading can read it.
    bool delayable = false;
    /// A walked grid: its codec and format version as the walk read them, and the file offset
    /// of each leaf's record (value mask, then compressed values) in file (= tree) order, plus
    /// the grid's end offset (so record n is [pos[n], pos[n + 1])).
    struct Grid {
        uint32_t compression = 0;
        uint32_t version = 0;
        std::vector<int64_t> pos;
    };
    /// The walked grids, keyed by their data offset.
    std::map<int64_t, Grid> grids;
};
} // namespace

/// A grid whose leaves load_delayed checked but left in the file: the path, the walk's record
/// of the grid (codec, version, leaf offsets) and its half-float flag.
struct DeferredLeaves {
    std::string path;
    WalkedLeaves::Grid walk;
    bool half = false;
};

namespace {
void check_structure(const char* path, bool trees, const char* const* names = nullptr,
                     size_t name_count = 0, WalkedLeaves* walked = nullptr);
template<typename GridT> void load_delayed(GridT& grid, const WalkedLeaves& walked,
                                           const char* path,
                                           std::shared_ptr<const DeferredLeaves>* defer);
template<typename GridT>
size_t move_deferred_leaves(GridT& grid, const DeferredLeaves& d, size_t count, int32_t* origins,
                            float* const* values, uint64_t* const* masks);
openvdb::GridPtrVecPtr read_all_grids(const char* path);
std::vector<openvdb::GridBase::Ptr> read_named_grids(
    const char* path, const char* const* names, size_t name_count,
    std::vector<std::shared_ptr<const DeferredLeaves>>* deferred = nullptr);
nvdb_grid* make_handle(const openvdb::GridBase::Ptr& grid);
void push_handle(nvdb_grid_set& set, const openvdb::GridBase::Ptr& grid);
const char* safe(const char* s);

void fill_info(const nvdb_grid& h, nvdb_grid_info* info);
bool to_entry(const openvdb::Metadata& m, MetaEntry& e);
void put_entry(const MetaEntry& m, nvdb_meta* out);
void insert_meta(openvdb::MetaMap& map, const nvdb_meta& m, bool grid_level);
void export_transform(const openvdb::math::Transform& xf, nvdb_transform* out);
openvdb::math::Transform::Ptr import_transform(const nvdb_transform& in);
void apply_desc(openvdb::GridBase& grid, const nvdb_grid_desc& desc);

template<typename Fn> void with_typed_grid(const nvdb_grid& h, Fn&& fn);

template<typename GridT>
void copy_leaves(const GridT& grid, size_t leaf_count, int32_t* origins, float* values,
                 uint64_t* masks);
template<typename GridT>
void copy_tiles(const GridT& grid, size_t tile_count, int32_t* origins, int32_t* dims,
                float* values, uint8_t* active);
template<typename GridT>
openvdb::GridBase::Ptr build_grid(const nvdb_grid_desc& desc, size_t leaf_count,
                                  const int32_t* leaf_origins, const float* leaf_values,
                                  const uint64_t* leaf_masks, size_t tile_count,
                                  const int32_t* tile_origins, const int32_t* tile_dims,
                                  const float* tile_values, const uint8_t* tile_active);

void require(bool ok, const char* what);

template<typename Fn> void with_typed_grid_mut(nvdb_grid& h, Fn&& fn);
template<typename GridT>
void leaf_bounds(const GridT& grid, int32_t* min_xyz, int32_t* max_xyz);
template<typename GridT>
void scan_values(const GridT& grid, nvdb_grid_scan* out);
template<typename GridT>
size_t move_leaves(GridT& grid, size_t count, int32_t* origins, float* const* values,
                   uint64_t* const* masks);
template<typename GridT>
void add_leaves(GridT& grid, size_t count, const int32_t* origins, const float* const* values,
                const uint64_t* const* masks, bool skip_background);
template<typename GridT>
void add_tiles(GridT& grid, size_t count, const int32_t* origins, const int32_t* dims,
               const float* values, const uint8_t* active);

openvdb::GridBase::Ptr writable_copy(const openvdb::GridBase::Ptr& grid);
thread_local bool t_reference_writer = false; // nvdb_set_reference_writer, this thread only
openvdb::FloatGrid::ConstPtr level_set_of(const nvdb_grid& h);
void narrow_band(openvdb::FloatGrid& grid, float background);
openvdb::FloatGrid::Ptr resample_onto(const openvdb::FloatGrid& in,
                                      const openvdb::math::Transform& target);

/// Component access for the two value types that cross the API.
template<typename V> struct Comp;
template<> struct Comp<float> {
    static constexpr int N = 1;
    static float get(const float& v, int) { return v; }
    static void set(float& v, int, float x) { v = x; }
};
template<> struct Comp<openvdb::Vec3s> {
    static constexpr int N = 3;
    static float get(const openvdb::Vec3s& v, int c) { return v[c]; }
    static void set(openvdb::Vec3s& v, int c, float x) { v[c] = x; }
};

} // namespace

// ---------------------------------------------------------------------------------------------
// Entry points
// ---------------------------------------------------------------------------------------------

extern "C" {

int nvdb_initialize(nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_OPENVDB, "initialize", "", [] { openvdb::initialize(); });
}

int nvdb_has_blosc(void) noexcept
{
    try {
        return openvdb::io::Archive::hasBloscCompression() ? 1 : 0;
    } catch (...) {
        return 0;
    }
}

int nvdb_set_max_threads(int32_t n, nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_OPENVDB, "set max threads", "", [&] {
        if (n < 1) {
            raise(NVDB_ERR_INVALID_ARGUMENT, -1,
                  "invalid argument: the thread bound must be at least 1 (got %d)", int(n));
        }
        // Deliberately never freed: a global_control destroyed during static destruction
        // could outlive TBB's own state, and the bound is meant to last until exit anyway.
        static std::mutex mutex;
        static tbb::global_control* control = nullptr;
        auto next = std::make_unique<tbb::global_control>(
            tbb::global_control::max_allowed_parallelism, size_t(n));
        std::lock_guard<std::mutex> lock(mutex);
        // TBB applies the smallest bound of all live controls: install the new one, then drop
        // the old, so there is never a moment without a bound.
        tbb::global_control* old = control;
        control = next.release();
        delete old;
    });
}

int nvdb_check_worker_exceptions(int32_t kind, int32_t* on_worker, nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_OPENVDB, "worker exception check", "", [&] {
        require(on_worker != nullptr, "on_worker must not be NULL");
        require(kind >= 0 && kind <= 3, "kind must be 0, 1, 2 or 3");
        *on_worker = 0;
        const std::thread::id caller = std::this_thread::get_id();
        std::atomic<int> seen_other{0};
        std::atomic<int> thrown{0};
        std::atomic<int> waited{0};
        tbb::parallel_for(tbb::blocked_range<int>(0, 256, 1), [&](const tbb::blocked_range<int>&) {
            const bool other = std::this_thread::get_id() != caller;
            if (other) seen_other.store(1);
            // Let a worker join in: the first iteration on the caller waits (once, at most a
            // second; never a correctness condition).
            if (!other && !waited.exchange(1)) {
                const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(1);
                while (!seen_other.load() && std::chrono::steady_clock::now() < until) {
                    std::this_thread::yield();
                }
            }
            if (!other || kind == 3 || thrown.exchange(1)) return;
            *on_worker = 1;
            switch (kind) {
            case 0: OPENVDB_THROW(openvdb::ValueError, "thrown on a TBB worker thread");
            case 1: throw std::bad_alloc();
            default: throw 15;
            }
        });
    });
}

int nvdb_max_threads(size_t* out, nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_OPENVDB, "max threads", "", [&] {
        require(out != nullptr, "out must not be NULL");
        *out = tbb::global_control::active_value(tbb::global_control::max_allowed_parallelism);
    });
}

int nvdb_file_list(const char* path, nvdb_grid_set** out, nvdb_status* status) noexcept
{
    // Anything OpenVDB throws while parsing a file means the file is damaged.
    return guard(status, NVDB_ERR_CORRUPT, NVDB_ERR_CORRUPT, "cannot list VDB file", path, [&] {
        require(path && out, "path and out must not be NULL");
        *out = nullptr;
        check_vdb_file(path);
        check_structure(path, /*trees=*/false);
        openvdb::io::File file(path);
        file.open(/*delayLoad=*/false);
        openvdb::GridPtrVecPtr grids = file.readAllGridMetadata();
        file.close();
        auto set = std::make_unique<nvdb_grid_set>();
        for (const auto& g : *grids) push_handle(*set, g);
        *out = set.release();
    });
}

namespace {
/// nvdb_file_read and nvdb_file_read_deferred (`defer`: leave checked leaves in the file).
int file_read(const char* path, const char* const* names, size_t name_count, bool defer,
              nvdb_grid_set** out, nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_CORRUPT, NVDB_ERR_CORRUPT, "cannot read VDB file", path, [&] {
        require(path && out, "path and out must not be NULL");
        require(names || name_count == 0, "names is NULL but name_count > 0");
        *out = nullptr;
        check_vdb_file(path);
        auto set = std::make_unique<nvdb_grid_set>();
        if (!names) {
            check_structure(path, /*trees=*/true);
            openvdb::GridPtrVecPtr grids = read_all_grids(path);
            for (const auto& g : *grids) push_handle(*set, g);
        } else {
            std::vector<std::shared_ptr<const DeferredLeaves>> deferred;
            const std::vector<openvdb::GridBase::Ptr> grids =
                read_named_grids(path, names, name_count, defer ? &deferred : nullptr);
            for (size_t i = 0; i < grids.size(); ++i) {
                push_handle(*set, grids[i]);
                if (i < deferred.size()) set->grids.back()->deferred = deferred[i];
            }
        }
        *out = set.release();
    });
}
} // namespace

int nvdb_file_read(const char* path, const char* const* names, size_t name_count,
                   nvdb_grid_set** out, nvdb_status* status) noexcept
{
    return file_read(path, names, name_count, /*defer=*/false, out, status);
}

int nvdb_file_read_deferred(const char* path, const char* const* names, size_t name_count,
                            nvdb_grid_set** out, nvdb_status* status) noexcept
{
    return file_read(path, names, name_count, /*defer=*/true, out, status);
}

int nvdb_file_write(const char* path, const nvdb_grid* const* grids, size_t count,
                    int32_t compression, int32_t half, const nvdb_file_meta* file_meta,
                    nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_WRITE, "cannot write VDB file", path, [&] {
        require(path != nullptr, "path must not be NULL");
        require(grids || count == 0, "grids is NULL but count > 0");
        uint32_t flags = openvdb::io::COMPRESS_NONE;
        switch (compression) {
        case NVDB_COMPRESS_NONE: break;
        case NVDB_COMPRESS_ZIP:
            flags = openvdb::io::COMPRESS_ZIP | openvdb::io::COMPRESS_ACTIVE_MASK;
            break;
        case NVDB_COMPRESS_ACTIVE: flags = openvdb::io::COMPRESS_ACTIVE_MASK; break;
        case NVDB_COMPRESS_BLOSC:
            if (!openvdb::io::Archive::hasBloscCompression()) {
                raise(NVDB_ERR_NO_BLOSC, -1,
                      "cannot write '%s': this OpenVDB build has no blosc compression", path);
            }
            flags = openvdb::io::COMPRESS_BLOSC | openvdb::io::COMPRESS_ACTIVE_MASK;
            break;
        default:
            raise(NVDB_ERR_INVALID_ARGUMENT, -1, "unknown compression code %d", int(compression));
        }
        openvdb::GridCPtrVec out;
        for (size_t i = 0; i < count; ++i) {
            require(grids[i] && grids[i]->grid, "grid handle must not be NULL");
            // A shallow copy shares the tree but owns its metadata, so the half-float flag
            // does not leak into the caller's grid. Copying also copies the transform, which
            // OpenVDB "simplifies" (inexactly); share the original transform instead.
            openvdb::GridBase::Ptr copy = writable_copy(grids[i]->grid);
            copy->setTransform(grids[i]->grid->transformPtr());
            copy->setSaveFloatAsHalf(half != 0);
            out.push_back(copy);
        }
        openvdb::io::File file(path);
        file.setCompression(flags);
        file.write(out, file_meta ? file_meta->map : openvdb::MetaMap());
        file.close();
    });
}

void nvdb_set_reference_writer(int32_t on) noexcept
{
    t_reference_writer = on != 0;
}

int nvdb_file_read_meta(const char* path, nvdb_file_meta** out, nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_CORRUPT, NVDB_ERR_CORRUPT, "cannot read VDB file", path, [&] {
        require(path && out, "path and out must not be NULL");
        *out = nullptr;
        check_vdb_file(path);
        check_structure(path, /*trees=*/false);
        openvdb::io::File file(path);
        file.open(/*delayLoad=*/false);
        openvdb::MetaMap::Ptr map = file.getMetadata();
        file.close();
        auto h = std::make_unique<nvdb_file_meta>();
        if (map) h->map = *map->copyMeta();
        for (auto it = h->map.beginMeta(); it != h->map.endMeta(); ++it) {
            if (!it->second) continue;
            MetaEntry e;
            e.name = it->first;
            if (to_entry(*it->second, e)) {
                h->entries.push_back(std::move(e));
            } else {
                ++h->unlisted;
            }
        }
        *out = h.release();
    });
}

int nvdb_file_meta_create(const nvdb_meta* entries, size_t count, nvdb_file_meta** out,
                          nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_OPENVDB, "file metadata", "", [&] {
        require(out != nullptr, "out must not be NULL");
        require(entries || count == 0, "entries is NULL but count > 0");
        *out = nullptr;
        auto h = std::make_unique<nvdb_file_meta>();
        for (size_t i = 0; i < count; ++i) insert_meta(h->map, entries[i], false);
        for (auto it = h->map.beginMeta(); it != h->map.endMeta(); ++it) {
            MetaEntry e;
            e.name = it->first;
            if (to_entry(*it->second, e)) h->entries.push_back(std::move(e));
        }
        *out = h.release();
    });
}

size_t nvdb_file_meta_len(const nvdb_file_meta* meta) noexcept
{
    return meta ? meta->entries.size() : 0;
}

size_t nvdb_file_meta_unlisted(const nvdb_file_meta* meta) noexcept
{
    return meta ? meta->unlisted : 0;
}

int nvdb_file_meta_get(const nvdb_file_meta* meta, size_t index, nvdb_meta* out,
                       nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_OPENVDB, "file metadata", "", [&] {
        require(meta && out, "meta and out must not be NULL");
        if (index >= meta->entries.size()) {
            raise(NVDB_ERR_INVALID_ARGUMENT, -1, "metadata index %zu out of range (%zu entries)",
                  index, meta->entries.size());
        }
        put_entry(meta->entries[index], out);
    });
}

void nvdb_file_meta_free(nvdb_file_meta* meta) noexcept
{
    delete meta;
}

size_t nvdb_grid_set_len(const nvdb_grid_set* set) noexcept
{
    return set ? set->grids.size() : 0;
}

nvdb_grid* nvdb_grid_set_take(nvdb_grid_set* set, size_t index) noexcept
{
    if (!set || index >= set->grids.size()) return nullptr;
    nvdb_grid* g = set->grids[index];
    set->grids[index] = nullptr;
    return g;
}

void nvdb_grid_set_free(nvdb_grid_set* set) noexcept
{
    delete set;
}

void nvdb_grid_free(nvdb_grid* grid) noexcept
{
    delete grid;
}

int nvdb_grid_get_info(const nvdb_grid* grid, nvdb_grid_info* info, nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_OPENVDB, "grid info", "", [&] {
        require(grid && grid->grid && info, "grid and info must not be NULL");
        std::lock_guard<std::mutex> lock(grid->info_mutex);
        if (!grid->info_valid) {
            fill_info(*grid, &grid->info_cache);
            grid->info_valid = true;
        }
        *info = grid->info_cache;
    });
}

int nvdb_grid_get_meta(const nvdb_grid* grid, size_t index, nvdb_meta* out,
                       nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_OPENVDB, "grid metadata", "", [&] {
        require(grid && out, "grid and out must not be NULL");
        if (index >= grid->meta.size()) {
            raise(NVDB_ERR_INVALID_ARGUMENT, -1, "metadata index %zu out of range (%zu entries)",
                  index, grid->meta.size());
        }
        put_entry(grid->meta[index], out);
    });
}

int nvdb_grid_get_transform(const nvdb_grid* grid, nvdb_transform* out,
                            nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_OPENVDB, "grid transform", "", [&] {
        require(grid && grid->grid && out, "grid and out must not be NULL");
        export_transform(grid->grid->constTransform(), out);
    });
}

int nvdb_grid_copy_leaves(const nvdb_grid* grid, size_t leaf_count, int32_t* origins,
                          float* values, uint64_t* masks, nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_OPENVDB, "copy leaves", "", [&] {
        require(grid && grid->grid, "grid must not be NULL");
        require(leaf_count == 0 || (origins && values && masks), "leaf buffers must not be NULL");
        with_typed_grid(*grid, [&](const auto& g) {
            copy_leaves(g, leaf_count, origins, values, masks);
        });
    });
}

int nvdb_grid_copy_tiles(const nvdb_grid* grid, size_t tile_count, int32_t* origins,
                         int32_t* dims, float* values, uint8_t* active,
                         nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_OPENVDB, "copy tiles", "", [&] {
        require(grid && grid->grid, "grid must not be NULL");
        require(tile_count == 0 || (origins && dims && values && active),
                "tile buffers must not be NULL");
        with_typed_grid(*grid, [&](const auto& g) {
            copy_tiles(g, tile_count, origins, dims, values, active);
        });
    });
}

int nvdb_grid_create(const nvdb_grid_desc* desc, size_t leaf_count, const int32_t* leaf_origins,
                     const float* leaf_values, const uint64_t* leaf_masks, size_t tile_count,
                     const int32_t* tile_origins, const int32_t* tile_dims,
                     const float* tile_values, const uint8_t* tile_active, nvdb_grid** out,
                     nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_OPENVDB, "create grid", "", [&] {
        require(desc && out, "desc and out must not be NULL");
        *out = nullptr;
        require(leaf_count == 0 || (leaf_origins && leaf_values && leaf_masks),
                "leaf buffers must not be NULL");
        require(tile_count == 0 || (tile_origins && tile_dims && tile_values && tile_active),
                "tile buffers must not be NULL");
        const std::string type = safe(desc->value_type);
        openvdb::GridBase::Ptr grid;
        if (type == "float") {
            grid = build_grid<openvdb::FloatGrid>(*desc, leaf_count, leaf_origins, leaf_values,
                                                  leaf_masks, tile_count, tile_origins,
                                                  tile_dims, tile_values, tile_active);
        } else if (type == "vec3s") {
            grid = build_grid<openvdb::Vec3SGrid>(*desc, leaf_count, leaf_origins, leaf_values,
                                                  leaf_masks, tile_count, tile_origins,
                                                  tile_dims, tile_values, tile_active);
        } else {
            raise(NVDB_ERR_UNSUPPORTED_TYPE, -1,
                  "cannot create grid '%s' of value type '%s' (use float or vec3s)",
                  safe(desc->name), type.c_str());
        }
        *out = make_handle(grid);
    });
}

int nvdb_grid_leaf_bounds(const nvdb_grid* grid, int32_t* min_xyz, int32_t* max_xyz,
                          nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_OPENVDB, "leaf bounds", "", [&] {
        require(grid && grid->grid && min_xyz && max_xyz, "arguments must not be NULL");
        with_typed_grid(*grid, [&](const auto& g) { leaf_bounds(g, min_xyz, max_xyz); });
    });
}

int nvdb_grid_scan_values(const nvdb_grid* grid, nvdb_grid_scan* out,
                          nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_OPENVDB, "scan values", "", [&] {
        require(grid && grid->grid && out, "grid and out must not be NULL");
        with_typed_grid(*grid, [&](const auto& g) { scan_values(g, out); });
    });
}

int nvdb_grid_move_leaves(nvdb_grid* grid, size_t count, int32_t* origins, float* const* values,
                          uint64_t* const* masks, size_t* moved, nvdb_status* status) noexcept
{
    auto body = [&] {
        require(grid && grid->grid && moved, "grid and moved must not be NULL");
        *moved = 0;
        require(count == 0 || (origins && values && masks), "leaf buffers must not be NULL");
        // Never change a tree another handle (or a shallow copy) still reads: copy it first.
        if (grid->grid.use_count() > 1 || grid->grid->baseTreePtr().use_count() > 2) {
            grid->grid = grid->grid->deepCopyGrid();
        }
        with_typed_grid_mut(*grid, [&](auto& g) {
            grid->info_valid = false;
            *moved = grid->deferred
                         ? move_deferred_leaves(g, *grid->deferred, count, origins, values, masks)
                         : move_leaves(g, count, origins, values, masks);
        });
    };
    // Decoding deferred leaves is still reading the file: its errors are the read's.
    if (grid && grid->deferred) {
        return guard(status, NVDB_ERR_CORRUPT, NVDB_ERR_CORRUPT, "cannot read VDB file",
                     grid->deferred->path.c_str(), body);
    }
    return guard(status, NVDB_ERR_OPENVDB, "move leaves", "", body);
}

int nvdb_grid_add_leaves(nvdb_grid* grid, size_t count, const int32_t* origins,
                         const float* const* values, const uint64_t* const* masks,
                         int32_t skip_background, nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_OPENVDB, "add leaves", "", [&] {
        require(grid && grid->grid, "grid must not be NULL");
        require(count == 0 || (origins && values && masks), "leaf buffers must not be NULL");
        with_typed_grid_mut(*grid, [&](auto& g) {
            grid->info_valid = false;
            add_leaves(g, count, origins, values, masks, skip_background != 0);
        });
    });
}

int nvdb_grid_add_tiles(nvdb_grid* grid, size_t count, const int32_t* origins,
                        const int32_t* dims, const float* values, const uint8_t* active,
                        nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_OPENVDB, "add tiles", "", [&] {
        require(grid && grid->grid, "grid must not be NULL");
        require(count == 0 || (origins && dims && values && active),
                "tile buffers must not be NULL");
        with_typed_grid_mut(*grid, [&](auto& g) {
            grid->info_valid = false;
            add_tiles(g, count, origins, dims, values, active);
        });
    });
}

int nvdb_grid_world_to_index(const nvdb_grid* grid, size_t count, const double* world_xyz,
                             double* index_xyz, nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_OPENVDB, "world to index", "", [&] {
        require(grid && grid->grid, "grid must not be NULL");
        require(count == 0 || (world_xyz && index_xyz), "point buffers must not be NULL");
        const openvdb::math::Transform& xf = grid->grid->constTransform();
        for (size_t i = 0; i < count; ++i) {
            const openvdb::Vec3d p = xf.worldToIndex(
                openvdb::Vec3d(world_xyz[3 * i], world_xyz[3 * i + 1], world_xyz[3 * i + 2]));
            for (int c = 0; c < 3; ++c) index_xyz[3 * i + c] = p[c];
        }
    });
}

int nvdb_grid_index_to_world(const nvdb_grid* grid, size_t count, const double* index_xyz,
                             double* world_xyz, nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_OPENVDB, "index to world", "", [&] {
        require(grid && grid->grid, "grid must not be NULL");
        require(count == 0 || (world_xyz && index_xyz), "point buffers must not be NULL");
        const openvdb::math::Transform& xf = grid->grid->constTransform();
        for (size_t i = 0; i < count; ++i) {
            const openvdb::Vec3d p = xf.indexToWorld(
                openvdb::Vec3d(index_xyz[3 * i], index_xyz[3 * i + 1], index_xyz[3 * i + 2]));
            for (int c = 0; c < 3; ++c) world_xyz[3 * i + c] = p[c];
        }
    });
}

int nvdb_grid_get_values(const nvdb_grid* grid, size_t count, const int32_t* ijk, float* values,
                         uint8_t* active, nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_OPENVDB, "get values", "", [&] {
        require(grid && grid->grid, "grid must not be NULL");
        require(count == 0 || (ijk && values), "ijk and values must not be NULL");
        with_typed_grid(*grid, [&](const auto& g) {
            using GridT = std::decay_t<decltype(g)>;
            using ValueT = typename GridT::ValueType;
            constexpr int C = Comp<ValueT>::N;
            auto acc = g.getConstAccessor();
            for (size_t i = 0; i < count; ++i) {
                ValueT v;
                const bool on = acc.probeValue(
                    openvdb::Coord(ijk[3 * i], ijk[3 * i + 1], ijk[3 * i + 2]), v);
                for (int c = 0; c < C; ++c) {
                    values[C * i + c] = Comp<ValueT>::get(v, c);
                }
                if (active) active[i] = on ? 1 : 0;
            }
        });
    });
}

int nvdb_grid_sample_box(const nvdb_grid* grid, size_t count, const double* index_xyz,
                         float* values, nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_OPENVDB, "box sample", "", [&] {
        require(grid && grid->grid, "grid must not be NULL");
        require(count == 0 || (index_xyz && values), "point and value buffers must not be NULL");
        with_typed_grid(*grid, [&](const auto& g) {
            using GridT = std::decay_t<decltype(g)>;
            using ValueT = typename GridT::ValueType;
            constexpr int C = Comp<ValueT>::N;
            auto acc = g.getConstAccessor();
            for (size_t i = 0; i < count; ++i) {
                ValueT v;
                openvdb::tools::BoxSampler::sample(
                    acc,
                    openvdb::Vec3R(index_xyz[3 * i], index_xyz[3 * i + 1], index_xyz[3 * i + 2]),
                    v);
                for (int c = 0; c < C; ++c) {
                    values[C * i + c] = Comp<ValueT>::get(v, c);
                }
            }
        });
    });
}

int nvdb_mesh_to_level_set(const float* xyz_f32, const double* xyz_f64, size_t vertex_count,
                           const uint32_t* triangles, size_t triangle_count, double voxel_size,
                           float ext_band, float int_band, int32_t flags, const char* name,
                           nvdb_grid** out, nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_OPENVDB, "mesh to level set", "", [&] {
        require(out != nullptr, "out must not be NULL");
        *out = nullptr;
        require((xyz_f32 == nullptr) != (xyz_f64 == nullptr),
                "exactly one of xyz_f32 and xyz_f64 must be given");
        require(triangle_count == 0 || triangles != nullptr, "triangles must not be NULL");
        require(std::isfinite(voxel_size) && voxel_size > 0.0,
                "voxel size must be finite and > 0");
        require(std::isfinite(ext_band) && ext_band > 0.0f && std::isfinite(int_band) &&
                    int_band > 0.0f,
                "band widths must be finite and > 0");
        require((flags & ~int32_t(NVDB_MESH_KEEP_INTERSECTING_VOXELS |
                                  NVDB_MESH_NO_RENORMALIZATION | NVDB_MESH_NO_BAND_TRIMMING)) ==
                    0,
                "unknown mesh-to-level-set flags");
        if (triangle_count == 0) {
            raise(NVDB_ERR_INVALID_ARGUMENT, -1, "invalid argument: the mesh has no triangles");
        }
        const openvdb::math::Transform::Ptr xf =
            openvdb::math::Transform::createLinearTransform(voxel_size);
        std::vector<openvdb::Vec3s> points(vertex_count);
        for (size_t i = 0; i < vertex_count; ++i) {
            const openvdb::Vec3d w = xyz_f64
                ? openvdb::Vec3d(xyz_f64[3 * i], xyz_f64[3 * i + 1], xyz_f64[3 * i + 2])
                : openvdb::Vec3d(xyz_f32[3 * i], xyz_f32[3 * i + 1], xyz_f32[3 * i + 2]);
            const openvdb::Vec3d p = xf->worldToIndex(w);
            if (!(std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]))) {
                raise(NVDB_ERR_INVALID_ARGUMENT, -1,
                      "invalid argument: vertex %zu has a non-finite coordinate", i);
            }
            points[i] = openvdb::Vec3s(float(p[0]), float(p[1]), float(p[2]));
        }
        std::vector<openvdb::Vec3I> tris(triangle_count);
        for (size_t t = 0; t < triangle_count; ++t) {
            for (int c = 0; c < 3; ++c) {
                const uint32_t v = triangles[3 * t + c];
                if (size_t(v) >= vertex_count) {
                    raise(NVDB_ERR_INVALID_ARGUMENT, -1,
                          "invalid argument: triangle %zu refers to vertex %u of %zu", t,
                          unsigned(v), vertex_count);
                }
                tris[t][c] = v;
            }
        }
        openvdb::tools::QuadAndTriangleDataAdapter<openvdb::Vec3s, openvdb::Vec3I> mesh(points,
                                                                                       tris);
        openvdb::util::NullInterrupter interrupter;
        openvdb::FloatGrid::Ptr grid = openvdb::tools::meshToVolume<openvdb::FloatGrid>(
            interrupter, mesh, *xf, ext_band, int_band, int(flags), nullptr);
        grid->setName(safe(name));
        grid->setGridClass(openvdb::GRID_LEVEL_SET);
        *out = make_handle(grid);
    });
}

int nvdb_level_set_csg(const nvdb_grid* a, const nvdb_grid* b, int32_t op, nvdb_grid** out,
                       nvdb_status* status) noexcept
{
    return guard(status, NVDB_ERR_OPENVDB, "level-set CSG", "", [&] {
        require(a && a->grid && b && b->grid && out, "grids and out must not be NULL");
        *out = nullptr;
        require(op == NVDB_CSG_UNION || op == NVDB_CSG_INTERSECTION || op == NVDB_CSG_DIFFERENCE,
                "unknown CSG operation");
        openvdb::FloatGrid::ConstPtr ga = level_set_of(*a);
        openvdb::FloatGrid::ConstPtr gb = level_set_of(*b);
        const openvdb::math::Transform& ta = ga->constTransform();
        const openvdb::math::Transform& tb = gb->constTransform();
        if (!(ta == tb)) {
            if (!ta.isLinear() || !tb.isLinear()) {
                raise(NVDB_ERR_INVALID_ARGUMENT, -1,
                      "invalid argument: CSG of '%s' and '%s' needs linear transforms",
                      a->name.c_str(), b->name.c_str());
            }
            // Bring both onto the finer transform, the first operand's on a tie (as nimbus's
            // native CSG does), so that neither operand is lost to index-space mismatch.
            if (ta.voxelSize()[0] <= tb.voxelSize()[0]) {
                gb = resample_onto(*gb, ta);
            } else {
                openvdb::FloatGrid::Ptr ra = resample_onto(*ga, tb);
                ra->setName(a->name);
                ga = ra;
            }
        }
        openvdb::FloatGrid::Ptr r;
        switch (op) {
        case NVDB_CSG_UNION: r = openvdb::tools::csgUnionCopy(*ga, *gb); break;
        case NVDB_CSG_INTERSECTION: r = openvdb::tools::csgIntersectionCopy(*ga, *gb); break;
        default: r = openvdb::tools::csgDifferenceCopy(*ga, *gb); break;
        }
        r->setGridClass(openvdb::GRID_LEVEL_SET);
        narrow_band(*r, std::min(ga->background(), gb->background()));
        *out = make_handle(r);
    });
}

} // extern "C"

// ---------------------------------------------------------------------------------------------
// Internals
// ---------------------------------------------------------------------------------------------

namespace {

using openvdb::Coord;
using openvdb::GridBase;

constexpr int kLeafDim = 8;
constexpr int kLeafVoxels = 512;

const char* safe(const char* s)
{
    return s ? s : "";
}

void vformat(char* buf, size_t cap, const char* fmt, va_list ap)
{
    const int n = std::vsnprintf(buf, cap, fmt, ap);
    if (n < 0) std::snprintf(buf, cap, "(error message could not be formatted)");
}

[[noreturn]] void raise(nvdb_code code, int32_t detail, const char* fmt, ...)
{
    char buf[1024];
    va_list ap;
    va_start(ap, fmt);
    vformat(buf, sizeof buf, fmt, ap);
    va_end(ap);
    throw Failure{code, detail, std::string(buf)};
}

void require(bool ok, const char* what)
{
    if (!ok) raise(NVDB_ERR_INVALID_ARGUMENT, -1, "invalid argument: %s", what);
}

int report(nvdb_status* status, nvdb_code code, int32_t detail, const char* fmt, ...) noexcept
{
    if (status) {
        status->code = code;
        status->detail = detail;
        va_list ap;
        va_start(ap, fmt);
        vformat(status->message, sizeof status->message, fmt, ap);
        va_end(ap);
    }
    return code;
}

template<typename Body>
int guard(nvdb_status* status, nvdb_code io_code, nvdb_code vdb_code, const char* what,
          const char* path, Body&& body) noexcept
{
    const char* p = safe(path);
    const char* sep = p[0] ? " '" : "";
    const char* end = p[0] ? "'" : "";
    try {
        body();
        return report(status, NVDB_OK, -1, "ok");
    } catch (const Failure& e) {
        return report(status, e.code, e.detail, "%s", e.message.c_str());
    } catch (const openvdb::IoError& e) {
        return report(status, io_code, -1, "%s%s%s%s: %s", what, sep, p, end, e.what());
    } catch (const openvdb::Exception& e) {
        return report(status, vdb_code, -1, "%s%s%s%s: %s", what, sep, p, end, e.what());
    } catch (const std::ios_base::failure& e) {
        return report(status, io_code, -1, "%s%s%s%s: truncated or unreadable data (%s)", what,
                      sep, p, end, e.what());
    } catch (const std::bad_alloc&) {
        return report(status, NVDB_ERR_STD, -1, "%s%s%s%s: out of memory", what, sep, p, end);
    } catch (const std::exception& e) {
        return report(status, NVDB_ERR_STD, -1, "%s%s%s%s: %s", what, sep, p, end, e.what());
    } catch (...) {
        return report(status, NVDB_ERR_UNKNOWN, -1, "%s%s%s%s: unknown C++ exception", what, sep,
                      p, end);
    }
}

// --- files -----------------------------------------------------------------------------------

/// Classify missing and non-VDB files before OpenVDB sees them: the file must exist, be a
/// regular file, and start with the 64-bit magic number.
void check_vdb_file(const char* path)
{
    struct stat st;
    if (::stat(path, &st) != 0) {
        const int err = errno;
        raise(err == ENOENT || err == ENOTDIR ? NVDB_ERR_NOT_FOUND : NVDB_ERR_CANNOT_OPEN, -1,
              "cannot open VDB file '%s': %s", path, std::strerror(err));
    }
    if (!S_ISREG(st.st_mode)) {
        raise(NVDB_ERR_NOT_VDB, -1, "'%s' is not a VDB file (not a regular file)", path);
    }
    // Open once with the OS call, so that the reason (permission denied, ...) is reported.
    const int fd = ::open(path, O_RDONLY);
    if (fd < 0) {
        const int err = errno;
        raise(NVDB_ERR_CANNOT_OPEN, -1, "cannot open VDB file '%s': %s", path,
              std::strerror(err));
    }
    ::close(fd);
    std::ifstream is(path, std::ios::binary);
    if (!is) {
        raise(NVDB_ERR_CANNOT_OPEN, -1, "cannot open VDB file '%s' for reading", path);
    }
    int64_t magic = 0;
    is.read(reinterpret_cast<char*>(&magic), sizeof magic);
    if (is.gcount() != sizeof magic || magic != int64_t(openvdb::OPENVDB_MAGIC)) {
        raise(NVDB_ERR_NOT_VDB, -1, "'%s' is not a VDB file (bad magic number)", path);
    }
}

/// Walks a file's header, file metadata and grid descriptors the way io::File does, but on a
/// stream that throws on short reads, and checks that every grid ends inside the file.
/// (io::File silently reports a file cut inside its header as holding no grids.)
class StructureCheck : public openvdb::io::Archive
{
public:
    void run(const char* path)
    {
        std::ifstream is;
        is.exceptions(std::ios::failbit | std::ios::badbit);
        is.open(path, std::ios::binary);
        is.seekg(0, std::ios::end);
        const int64_t size = int64_t(is.tellg());
        is.seekg(0, std::ios::beg);

        this->readHeader(is);
        this->setFormatVersion(is);
        this->setLibraryVersion(is);
        this->setDataCompression(is);
        openvdb::MetaMap fileMeta;
        fileMeta.readMeta(is);
        const int32_t count = readGridCount(is);
        if (count < 0) raise(NVDB_ERR_CORRUPT, -1, "'%s' has a negative grid count", path);
        if (!this->inputHasGridOffsets()) return; // nothing to seek by; io::File fails later
        for (int32_t i = 0; i < count; ++i) {
            openvdb::io::GridDescriptor gd;
            gd.read(is);
            if (gd.getEndPos() > size || gd.getEndPos() < int64_t(is.tellg())) {
                raise(NVDB_ERR_CORRUPT, -1,
                      "VDB file '%s' is truncated: grid '%s' ends at byte %lld of %lld", path,
                      openvdb::io::GridDescriptor::nameAsString(gd.uniqueName()).c_str(),
                      static_cast<long long>(gd.getEndPos()), static_cast<long long>(size));
            }
            is.seekg(gd.getEndPos(), std::ios::beg);
        }
    }
};

/// Walks the header, the file metadata, every grid descriptor and every grid's metadata with
/// plain reads, checking each length and count against the bytes left in the file before
/// OpenVDB sees them: OpenVDB allocates a string's length before reading it, so one flipped byte
/// in a length would otherwise allocate gigabytes. Files older than format 218 are left to
/// OpenVDB's own checks.
/// Read-only file buffer for the structure walk: 1 MiB windows filled with pread, so that
/// position queries and seeks cost no system call (std::filebuf makes an lseek for every tellg
/// and seekg and drops its buffer on every seek: two or three system calls per leaf header).
class WindowBuf : public std::streambuf
{
public:
    ~WindowBuf() override
    {
        if (fd_ >= 0) ::close(fd_);
    }
    bool open(const char* path)
    {
        fd_ = ::open(path, O_RDONLY | O_CLOEXEC);
        struct stat st;
        if (fd_ < 0 || ::fstat(fd_, &st) != 0) return false;
        size_ = int64_t(st.st_size);
        buf_.resize(kWindow);
        setg(buf_.data(), buf_.data(), buf_.data());
        return true;
    }

protected:
    int_type underflow() override
    {
        if (gptr() < egptr()) return traits_type::to_int_type(*gptr());
        if (fd_ < 0) return traits_type::eof();
        const int64_t pos = position();
        ssize_t got;
        do {
            got = ::pread(fd_, buf_.data(), buf_.size(), off_t(pos));
        } while (got < 0 && errno == EINTR);
        base_ = pos;
        setg(buf_.data(), buf_.data(), buf_.data() + (got > 0 ? got : 0));
        return got > 0 ? traits_type::to_int_type(*gptr()) : traits_type::eof();
    }
    pos_type seekoff(off_type off, std::ios_base::seekdir dir, std::ios_base::openmode) override
    {
        const int64_t from = dir == std::ios_base::beg ? 0
                             : dir == std::ios_base::cur ? position()
                                                         : size_;
        return seek_to(from + int64_t(off));
    }
    pos_type seekpos(pos_type p, std::ios_base::openmode) override
    {
        return seek_to(int64_t(off_type(p)));
    }

private:
    static constexpr size_t kWindow = size_t(1) << 20;
    int64_t position() const { return base_ + int64_t(gptr() - eback()); }
    pos_type seek_to(int64_t target)
    {
        if (fd_ < 0 || target < 0) return pos_type(off_type(-1));
        const int64_t len = int64_t(egptr() - eback());
        if (target >= base_ && target <= base_ + len) {
            setg(eback(), eback() + (target - base_), egptr());
        } else {
            base_ = target; // the next read fills a window here
            setg(buf_.data(), buf_.data(), buf_.data());
        }
        return pos_type(off_type(target));
    }
    int fd_ = -1;
    int64_t size_ = 0;
    int64_t base_ = 0; ///< file offset of eback()
    std::vector<char> buf_;
};

class LengthCheck
{
public:
    explicit LengthCheck(const char* path) : path_(path)
    {
        is_.exceptions(std::ios::failbit | std::ios::badbit);
        if (!buf_.open(path)) is_.setstate(std::ios::failbit); // throws, as std::ifstream would
        is_.seekg(0, std::ios::end);
        size_ = int64_t(is_.tellg());
        is_.seekg(0, std::ios::beg);
    }

    void run()
    {
        skip(8, "magic number");
        const uint32_t version = u32();
        if (version < openvdb::OPENVDB_FILE_VERSION_BOOST_UUID) return;
        if (version > openvdb::OPENVDB_FILE_VERSION) return; // newer: OpenVDB refuses it itself
        skip(8, "library version");
        bool offsets = true;
        if (version >= 212) offsets = byte() != 0;
        if (version >= openvdb::OPENVDB_FILE_VERSION_SELECTIVE_COMPRESSION &&
            version < openvdb::OPENVDB_FILE_VERSION_NODE_MASK_COMPRESSION) {
            skip(1, "compression flag");
        }
        skip(36, "file UUID");
        meta_map("file metadata");
        const int32_t grids = i32();
        if (grids < 0) corrupt("a negative grid count (%d)", int(grids));
        if (walked_) {
            walked_->delayable =
                offsets && version >= openvdb::OPENVDB_FILE_VERSION_NODE_MASK_COMPRESSION;
        }
        if (!offsets) return;
        for (int32_t g = 0; g < grids; ++g) {
            const std::string name = read_string("grid name");
            const std::string type = read_string("grid type");
            std::string instance;
            if (version >= openvdb::OPENVDB_FILE_VERSION_GRID_INSTANCING) {
                instance = read_string("instance name");
            }
            const int64_t grid_pos = i64(), block_pos = i64(), end_pos = i64();
            const int64_t here = int64_t(is_.tellg());
            if (grid_pos < here || grid_pos > size_ || block_pos < grid_pos || block_pos > size_ ||
                end_pos < block_pos || end_pos > size_) {
                corrupt("grid %d has offsets %lld, %lld, %lld outside its %lld bytes", int(g),
                        (long long)grid_pos, (long long)block_pos, (long long)end_pos,
                        (long long)size_);
            }
            is_.seekg(grid_pos, std::ios::beg);
            uint32_t compression = 0;
            if (version >= openvdb::OPENVDB_FILE_VERSION_NODE_MASK_COMPRESSION) {
                compression = u32();
            }
            meta_map("grid metadata");
            if (walked_ && trees_ && wanted(name) &&
                (!instance.empty() || (type != "Tree_float_5_4_3" && type != "Tree_vec3s_5_4_3"))) {
                walked_->delayable = false;
            }
            if (trees_ && instance.empty() && wanted(name) &&
                version >= openvdb::OPENVDB_FILE_VERSION_NODE_MASK_COMPRESSION) {
                tree(name, type, compression, version, block_pos, end_pos);
            }
            is_.seekg(end_pos, std::ios::beg);
        }
    }

    /// Also walk the trees (topology and leaf buffers) of the grids OpenVDB will read: all of
    /// them, or those of the given names (`name` or OpenVDB's `name[N]`; every grid of that
    /// name is walked), so that damage in another grid does not stop a named read.
    LengthCheck& with_trees(const char* const* names, size_t name_count)
    {
        trees_ = true;
        for (size_t i = 0; names && i < name_count; ++i) {
            std::string n = safe(names[i]);
            const size_t open = n.rfind('[');
            if (open != std::string::npos && n.back() == ']' && open + 2 < n.size() &&
                n.find_first_not_of("0123456789", open + 1) == n.size() - 1) {
                n.resize(open);
            }
            names_.push_back(n);
        }
        return *this;
    }

private:
    [[noreturn]] void corrupt(const char* fmt, ...)
    {
        char buf[512];
        va_list ap;
        va_start(ap, fmt);
        vformat(buf, sizeof buf, fmt, ap);
        va_end(ap);
        raise(NVDB_ERR_CORRUPT, -1, "VDB file '%s' is corrupt: %s", path_, buf);
    }
    int64_t left() { return size_ - int64_t(is_.tellg()); }
    void need(int64_t n, const char* what)
    {
        const int64_t at = int64_t(is_.tellg());
        const int64_t end = limit_ >= 0 ? limit_ : size_;
        if (n < 0 || n > end - at) {
            if (limit_ >= 0) {
                corrupt("grid '%s': %s needs %lld bytes at byte %lld but only %lld are left in "
                        "the grid", grid_.c_str(), what, (long long)n, (long long)at,
                        (long long)(end - at));
            }
            corrupt("%s needs %lld bytes at byte %lld but only %lld are left", what,
                    (long long)n, (long long)at, (long long)(end - at));
        }
    }
    template<typename T> T read(const char* what)
    {
        need(int64_t(sizeof(T)), what);
        T v;
        is_.read(reinterpret_cast<char*>(&v), sizeof v);
        return v;
    }
    uint32_t u32() { return read<uint32_t>("a 32-bit field"); }
    int32_t i32() { return read<int32_t>("a 32-bit count"); }
    int64_t i64() { return read<int64_t>("a 64-bit offset"); }
    char byte() { return read<char>("a flag"); }
    void skip(int64_t n, const char* what)
    {
        need(n, what);
        is_.seekg(n, std::ios::cur);
    }
    void string(const char* what)
    {
        const uint32_t n = u32();
        need(int64_t(n), what);
        is_.seekg(int64_t(n), std::ios::cur);
    }
public:
    /// Record what the delayed-loading read needs (see WalkedLeaves).
    LengthCheck& recording(WalkedLeaves* walked)
    {
        walked_ = walked;
        return *this;
    }

private:

    bool wanted(const std::string& unique_name) const
    {
        if (names_.empty()) return true;
        const std::string base = openvdb::io::GridDescriptor::stripSuffix(unique_name);
        return std::find(names_.begin(), names_.end(), base) != names_.end();
    }

    std::string read_string(const char* what)
    {
        const uint32_t n = u32();
        need(int64_t(n), what);
        std::string out(n, '\0');
        if (n > 0) is_.read(&out[0], n);
        return out;
    }

    /// How a tree type stores its values (only the standard 5-4-3 configuration is walked).
    struct Layout {
        enum Kind { Unknown, Plain, Bool, Mask } kind = Unknown;
        int64_t value_bytes = 0; ///< sizeof(ValueType) (bool and mask: 1)
        int64_t half_bytes = 0;  ///< bytes per value when saved as half (0: not a real type)
        bool half = false;       ///< the descriptor's type ends in _HalfFloat
    };

    static Layout layout_of(std::string type)
    {
        Layout l;
        const std::string half = "_HalfFloat", tail = "_5_4_3", head = "Tree_";
        if (type.size() > half.size() && type.compare(type.size() - half.size(), half.size(), half) == 0) {
            l.half = true;
            type.resize(type.size() - half.size());
        }
        if (type.size() <= head.size() + tail.size() || type.compare(0, head.size(), head) != 0 ||
            type.compare(type.size() - tail.size(), tail.size(), tail) != 0) {
            return l;
        }
        const std::string v = type.substr(head.size(), type.size() - head.size() - tail.size());
        struct Known { const char* name; Layout::Kind kind; int64_t bytes, half_bytes; };
        static const Known known[] = {
            {"float", Layout::Plain, 4, 2},  {"double", Layout::Plain, 8, 2},
            {"int32", Layout::Plain, 4, 0},  {"int64", Layout::Plain, 8, 0},
            {"vec3s", Layout::Plain, 12, 6}, {"vec3d", Layout::Plain, 24, 6},
            {"vec3i", Layout::Plain, 12, 0}, {"bool", Layout::Bool, 1, 0},
            {"mask", Layout::Mask, 1, 0},
        };
        for (const Known& k : known) {
            if (v == k.name) {
                l.kind = k.kind;
                l.value_bytes = k.bytes;
                l.half_bytes = k.half_bytes;
            }
        }
        return l;
    }

    /// Walks a grid's tree as Tree::readTopology and Tree::readBuffers would read it (format
    /// 222 and later), checking every compressed chunk before OpenVDB allocates or reads it:
    /// an uncompressed chunk's (negative) size must be exactly the bytes expected (OpenVDB's
    /// blosc reader copies it into the leaf before comparing: a heap overflow), a compressed
    /// chunk must fit in the grid's bytes, and a blosc chunk's header must give the expected
    /// uncompressed size and the chunk's own length. The topology must end at the grid's
    /// block offset and the buffers at its end offset. Tree types other than the standard
    /// 5-4-3 trees of float, double, int32, int64, vec3s/d/i, bool and mask (e.g. point data)
    /// are left to OpenVDB.
    void tree(const std::string& name, const std::string& type, uint32_t compression,
              uint32_t version, int64_t block_pos, int64_t end_pos)
    {
        const Layout l = layout_of(type);
        if (l.kind == Layout::Unknown) return;
        grid_ = name;
        limit_ = end_pos;
        // Transform: its type name's length is checked first, then OpenVDB reads it.
        {
            const int64_t at = int64_t(is_.tellg());
            read_string("transform type");
            is_.seekg(at, std::ios::beg);
            openvdb::io::setVersion(is_, openvdb::VersionId(openvdb::OPENVDB_LIBRARY_MAJOR_VERSION,
                                                             openvdb::OPENVDB_LIBRARY_MINOR_VERSION),
                                    version);
            openvdb::math::Transform xf;
            try {
                xf.read(is_);
            } catch (const std::exception& e) {
                corrupt("grid '%s' has an unreadable transform (%s)", name.c_str(), e.what());
            }
        }
        leaves_ = 0;
        leaf_masks_.clear();
        skip(4, "the tree's buffer count");
        skip(l.value_bytes, "the background");
        const uint32_t tiles = u32(), children = u32();
        if (tiles != 0 || children != 0) {
            const int64_t tile_bytes = int64_t(tiles) * (12 + l.value_bytes + 1);
            skip(tile_bytes, "the root's tiles");
            for (uint32_t c = 0; c < children; ++c) {
                skip(12, "a root child's origin");
                internal(l, compression, 5);
            }
        }
        if (int64_t(is_.tellg()) != block_pos) {
            corrupt("grid '%s': its topology ends at byte %lld, not at its data (byte %lld)",
                    name.c_str(), (long long)int64_t(is_.tellg()), (long long)block_pos);
        }
        std::vector<int64_t>* positions = nullptr;
        if (walked_ && l.kind == Layout::Plain) {
            WalkedLeaves::Grid& w = walked_->grids[block_pos];
            w.compression = compression;
            w.version = version;
            positions = &w.pos;
            positions->clear();
            positions->reserve(leaves_ + 1);
        }
        for (uint64_t n = 0; n < leaves_; ++n) {
            if (positions) positions->push_back(int64_t(is_.tellg()));
            switch (l.kind) {
            case Layout::Bool: skip(64 + 12 + 64, "a bool leaf"); break; // mask, origin, values
            case Layout::Mask: skip(64 + 12, "a mask leaf"); break; // values, origin
            default: {
                // io::File seeks over this copy of the mask and uses the topology's, io::Stream
                // reads it: they must agree.
                std::vector<uint64_t> m;
                const uint64_t on = mask_count(64, &m);
                if (!std::equal(m.begin(), m.end(), leaf_masks_.begin() + 8 * n)) {
                    corrupt("grid '%s': leaf %llu's value mask differs from its topology",
                            name.c_str(), (unsigned long long)n);
                }
                values(l, compression, 512, on, 64);
            }
            }
        }
        if (int64_t(is_.tellg()) != end_pos) {
            corrupt("grid '%s': its voxel data ends at byte %lld, not at its end (byte %lld)",
                    name.c_str(), (long long)int64_t(is_.tellg()), (long long)end_pos);
        }
        if (positions) positions->push_back(end_pos);
        limit_ = -1;
    }

    /// Reads a node mask of `bytes` bytes and returns its number of set bits (the mask itself
    /// into `bits` when given).
    uint64_t mask_count(int64_t bytes, std::vector<uint64_t>* bits)
    {
        need(bytes, "a node mask");
        std::vector<uint64_t> words(size_t(bytes / 8));
        is_.read(reinterpret_cast<char*>(words.data()), bytes);
        uint64_t on = 0;
        for (uint64_t w : words) on += uint64_t(__builtin_popcountll(w));
        if (bits) *bits = std::move(words);
        return on;
    }

    /// An internal node of level `log2dim` (5: children are level 4; 4: children are leaves).
    void internal(const Layout& l, uint32_t compression, int log2dim)
    {
        const int64_t n = int64_t(1) << (3 * log2dim);
        std::vector<uint64_t> child;
        mask_count(n / 8, &child);
        const uint64_t on = mask_count(n / 8, nullptr);
        values(l, compression, uint64_t(n), on, n / 8);
        for (size_t w = 0; w < child.size(); ++w) {
            for (uint64_t bits = child[w]; bits; bits &= bits - 1) {
                if (log2dim == 5) {
                    internal(l, compression, 4);
                } else {
                    std::vector<uint64_t> m;
                    mask_count(64, &m);
                    leaf_masks_.insert(leaf_masks_.end(), m.begin(), m.end());
                    ++leaves_;
                }
            }
        }
    }

    /// io::readCompressedValues: `count` values of which `on` are active, with a selection
    /// mask of `mask_bytes`.
    void values(const Layout& l, uint32_t compression, uint64_t count, uint64_t on,
                int64_t mask_bytes)
    {
        const int8_t meta = read<int8_t>("a node's compression flag");
        if (meta == 2 || meta == 4 || meta == 5) {
            skip(meta == 5 ? 2 * l.value_bytes : l.value_bytes, "a node's inactive values");
        }
        if (meta == 3 || meta == 4 || meta == 5) skip(mask_bytes, "a node's selection mask");
        uint64_t n = count;
        if ((compression & openvdb::io::COMPRESS_ACTIVE_MASK) && meta != 6) n = on;
        const bool half = l.half && l.half_bytes > 0;
        if (half && n < 1) return;
        chunk(compression, int64_t(n) * (half ? l.half_bytes : l.value_bytes));
    }

    /// One io::readData chunk of `bytes` uncompressed bytes.
    void chunk(uint32_t compression, int64_t bytes)
    {
        const bool blosc = compression & openvdb::io::COMPRESS_BLOSC;
        if (!blosc && !(compression & openvdb::io::COMPRESS_ZIP)) {
            skip(bytes, "uncompressed voxel data");
            return;
        }
        const char* codec = blosc ? "blosc" : "zip";
        const int64_t at = int64_t(is_.tellg());
        const int64_t size = i64();
        if (size <= 0) {
            if (size == INT64_MIN || -size != bytes) {
                corrupt("grid '%s': the %s chunk at byte %lld claims %lld uncompressed bytes where "
                        "%lld are expected", grid_.c_str(), codec, (long long)at,
                        (long long)(size == INT64_MIN ? size : -size), (long long)bytes);
            }
            skip(bytes, "uncompressed voxel data");
            return;
        }
        need(size, blosc ? "a blosc chunk" : "a zip chunk");
        if (blosc) {
            // c-blosc 1.x header: version, versionlz, flags, typesize, nbytes, blocksize, cbytes.
            if (size < 16) {
                corrupt("grid '%s': the blosc chunk at byte %lld has %lld bytes, less than its "
                        "16-byte header", grid_.c_str(), (long long)at, (long long)size);
            }
            uint8_t h[4];
            int32_t nbytes = 0, blocksize = 0, cbytes = 0;
            is_.read(reinterpret_cast<char*>(h), 4);
            is_.read(reinterpret_cast<char*>(&nbytes), 4);
            is_.read(reinterpret_cast<char*>(&blocksize), 4);
            is_.read(reinterpret_cast<char*>(&cbytes), 4);
            if (int64_t(nbytes) != bytes || int64_t(cbytes) != size || h[3] == 0 ||
                (nbytes > 0 && blocksize <= 0)) {
                corrupt("grid '%s': the blosc chunk at byte %lld has a damaged header (%d bytes "
                        "of %d compressed, block %d, type size %d; expected %lld of %lld)",
                        grid_.c_str(), (long long)at, int(nbytes), int(cbytes), int(blocksize),
                        int(h[3]), (long long)bytes, (long long)size);
            }
            is_.seekg(size - 16, std::ios::cur);
        } else {
            is_.seekg(size, std::ios::cur);
        }
    }

    void meta_map(const char* what)
    {
        const int32_t count = i32();
        // Each entry holds at least two string lengths and a value size (12 bytes).
        if (count < 0 || int64_t(count) * 12 > left()) {
            corrupt("%s claims %d entries, more than its %lld bytes hold", what, int(count),
                    (long long)left());
        }
        for (int32_t i = 0; i < count; ++i) {
            string("a metadata name");
            string("a metadata type");
            string("a metadata value");
        }
    }

    const char* path_;
    WindowBuf buf_;
    std::istream is_{&buf_};
    int64_t size_ = 0;
    bool trees_ = false;
    std::vector<std::string> names_; ///< grids whose trees are walked (empty: all)
    int64_t limit_ = -1;    ///< end of the grid being walked (-1: the file's end)
    std::string grid_;      ///< name of the grid being walked
    uint64_t leaves_ = 0;   ///< leaves counted by the topology walk
    WalkedLeaves* walked_ = nullptr; ///< filled for the delayed-loading read (may be NULL)
    std::vector<uint64_t> leaf_masks_; ///< their value masks, 8 words each
};

void check_structure(const char* path, bool trees, const char* const* names, size_t name_count,
                     WalkedLeaves* walked)
{
    LengthCheck check(path);
    check.recording(walked);
    if (trees) check.with_trees(names, name_count);
    check.run();
    StructureCheck().run(path);
}

/// Read every grid of a file through a stream that throws on any short read, so truncated
/// files fail loudly instead of yielding partial trees.
openvdb::GridPtrVecPtr read_all_grids(const char* path)
{
    std::ifstream is;
    is.exceptions(std::ios::failbit | std::ios::badbit);
    is.open(path, std::ios::binary);
    openvdb::io::Stream stream(is, /*delayLoad=*/false);
    openvdb::GridPtrVecPtr grids = stream.getGrids();
    if (!grids) raise(NVDB_ERR_CORRUPT, -1, "cannot read VDB file '%s': no grids", path);
    return grids;
}

/// Read just the named grids, in the given order, with io::File's per-grid reader (the other
/// grids' data is never parsed). Truncation is caught first by check_structure (every grid must
/// end inside the file); an unknown name is NVDB_ERR_NO_SUCH_GRID with `detail` its index,
/// reported before any voxel data is read.
std::vector<openvdb::GridBase::Ptr> read_named_grids(
    const char* path, const char* const* names, size_t name_count,
    std::vector<std::shared_ptr<const DeferredLeaves>>* deferred)
{
    WalkedLeaves walked;
    check_structure(path, /*trees=*/true, names, name_count, &walked);
    openvdb::io::File file(path);
    // Float and vec3s grids are read with delayed loading (io::File maps the file and reads the
    // topology; each leaf's values are decompressed on first access) so that load_delayed can
    // decompress the leaves in parallel, here, before this function returns: no grid leaves
    // it with a buffer still in the file. No private copy of the file (setCopyMaxBytes(0)):
    // the mapping is the input itself (docs/FILES.md: a concurrent truncation is a SIGBUS).
    // Other types are read whole, serially, as before.
    file.setCopyMaxBytes(0);
    file.open(/*delayLoad=*/walked.delayable);
    for (size_t i = 0; i < name_count; ++i) {
        const char* wanted = safe(names[i]);
        if (!file.hasGrid(wanted)) {
            raise(NVDB_ERR_NO_SUCH_GRID, int32_t(i), "no grid named '%s' in '%s'", wanted, path);
        }
    }
    std::vector<openvdb::GridBase::Ptr> grids;
    grids.reserve(name_count);
    for (size_t i = 0; i < name_count; ++i) {
        openvdb::GridBase::Ptr g = file.readGrid(safe(names[i]));
        if (!g) raise(NVDB_ERR_CORRUPT, -1, "cannot read grid '%s' of '%s'", safe(names[i]), path);
        grids.push_back(std::move(g));
    }
    file.close();
    if (walked.delayable) {
        if (deferred) deferred->assign(grids.size(), nullptr);
        for (size_t i = 0; i < grids.size(); ++i) {
            const openvdb::GridBase::Ptr& g = grids[i];
            std::shared_ptr<const DeferredLeaves>* defer = deferred ? &(*deferred)[i] : nullptr;
            if (auto f = GridBase::grid<openvdb::FloatGrid>(g)) {
                load_delayed(*f, walked, path, defer);
            } else if (auto v = GridBase::grid<openvdb::Vec3SGrid>(g)) {
                load_delayed(*v, walked, path, defer);
            } else {
                raise(NVDB_ERR_CORRUPT, -1, "grid '%s' of '%s' is not of its listed type",
                      g->getName().c_str(), path);
            }
        }
    }
    return grids;
}

// --- metadata --------------------------------------------------------------------------------

bool is_reserved_key(const std::string& key)
{
    return key == GridBase::META_GRID_NAME || key == GridBase::META_GRID_CLASS ||
           key == GridBase::META_VECTOR_TYPE || key == GridBase::META_SAVE_HALF_FLOAT;
}

bool is_skipped_key(const std::string& key)
{
    return is_reserved_key(key) || key.rfind("file_", 0) == 0;
}

template<typename T>
const openvdb::TypedMetadata<T>* meta_as(const openvdb::Metadata& m)
{
    return dynamic_cast<const openvdb::TypedMetadata<T>*>(&m);
}

/// Convert one metadata value to a cache entry; false for kinds that do not cross the API.
bool to_entry(const openvdb::Metadata& m, MetaEntry& e)
{
    if (auto s = meta_as<std::string>(m)) {
        e.kind = NVDB_META_STRING;
        e.str = s->value();
    } else if (auto b = meta_as<bool>(m)) {
        e.kind = NVDB_META_BOOL;
        e.ints[0] = b->value() ? 1 : 0;
    } else if (auto i = meta_as<int32_t>(m)) {
        e.kind = NVDB_META_INT32;
        e.ints[0] = i->value();
    } else if (auto l = meta_as<int64_t>(m)) {
        e.kind = NVDB_META_INT64;
        e.ints[0] = l->value();
    } else if (auto f = meta_as<float>(m)) {
        e.kind = NVDB_META_FLOAT;
        e.reals[0] = f->value();
    } else if (auto d = meta_as<double>(m)) {
        e.kind = NVDB_META_DOUBLE;
        e.reals[0] = d->value();
    } else if (auto vi = meta_as<openvdb::Vec3i>(m)) {
        e.kind = NVDB_META_VEC3I;
        for (int c = 0; c < 3; ++c) e.ints[c] = vi->value()[c];
    } else if (auto vs = meta_as<openvdb::Vec3s>(m)) {
        e.kind = NVDB_META_VEC3S;
        for (int c = 0; c < 3; ++c) e.reals[c] = vs->value()[c];
    } else if (auto vd = meta_as<openvdb::Vec3d>(m)) {
        e.kind = NVDB_META_VEC3D;
        for (int c = 0; c < 3; ++c) e.reals[c] = vd->value()[c];
    } else {
        return false;
    }
    return true;
}

void put_entry(const MetaEntry& m, nvdb_meta* out)
{
    out->name = m.name.c_str();
    out->kind = m.kind;
    out->str = m.str.c_str();
    out->str_len = m.str.size();
    for (int i = 0; i < 3; ++i) {
        out->ints[i] = m.ints[i];
        out->reals[i] = m.reals[i];
    }
}

void insert_meta(openvdb::MetaMap& grid, const nvdb_meta& m, bool grid_level)
{
    const std::string key = safe(m.name);
    if (key.empty()) raise(NVDB_ERR_INVALID_ARGUMENT, -1, "metadata entry with an empty name");
    if (grid_level && is_reserved_key(key)) {
        raise(NVDB_ERR_INVALID_ARGUMENT, -1,
              "metadata key '%s' is reserved (set it through the grid description)", key.c_str());
    }
    switch (m.kind) {
    case NVDB_META_STRING:
        grid.insertMeta(key, openvdb::StringMetadata(
                                 m.str ? std::string(m.str, m.str_len) : std::string()));
        break;
    case NVDB_META_BOOL: grid.insertMeta(key, openvdb::BoolMetadata(m.ints[0] != 0)); break;
    case NVDB_META_INT32:
        grid.insertMeta(key, openvdb::Int32Metadata(int32_t(m.ints[0])));
        break;
    case NVDB_META_INT64: grid.insertMeta(key, openvdb::Int64Metadata(m.ints[0])); break;
    case NVDB_META_FLOAT:
        grid.insertMeta(key, openvdb::FloatMetadata(float(m.reals[0])));
        break;
    case NVDB_META_DOUBLE: grid.insertMeta(key, openvdb::DoubleMetadata(m.reals[0])); break;
    case NVDB_META_VEC3I:
        grid.insertMeta(key, openvdb::Vec3IMetadata(openvdb::Vec3i(
                                 int32_t(m.ints[0]), int32_t(m.ints[1]), int32_t(m.ints[2]))));
        break;
    case NVDB_META_VEC3S:
        grid.insertMeta(key, openvdb::Vec3SMetadata(openvdb::Vec3s(
                                 float(m.reals[0]), float(m.reals[1]), float(m.reals[2]))));
        break;
    case NVDB_META_VEC3D:
        grid.insertMeta(key, openvdb::Vec3DMetadata(
                                 openvdb::Vec3d(m.reals[0], m.reals[1], m.reals[2])));
        break;
    default:
        raise(NVDB_ERR_INVALID_ARGUMENT, -1, "metadata '%s' has unknown kind %d", key.c_str(),
              int(m.kind));
    }
}

// --- handles ---------------------------------------------------------------------------------

int32_t class_code(openvdb::GridClass c)
{
    switch (c) {
    case openvdb::GRID_LEVEL_SET: return NVDB_CLASS_LEVEL_SET;
    case openvdb::GRID_FOG_VOLUME: return NVDB_CLASS_FOG_VOLUME;
    case openvdb::GRID_STAGGERED: return NVDB_CLASS_STAGGERED;
    default: return NVDB_CLASS_UNKNOWN;
    }
}

openvdb::GridClass class_from_code(int32_t c)
{
    switch (c) {
    case NVDB_CLASS_UNKNOWN: return openvdb::GRID_UNKNOWN;
    case NVDB_CLASS_LEVEL_SET: return openvdb::GRID_LEVEL_SET;
    case NVDB_CLASS_FOG_VOLUME: return openvdb::GRID_FOG_VOLUME;
    case NVDB_CLASS_STAGGERED: return openvdb::GRID_STAGGERED;
    default: raise(NVDB_ERR_INVALID_ARGUMENT, -1, "unknown grid class code %d", int(c));
    }
}

/// Append a new handle for `grid` to `set`. The handle is owned by a unique_ptr until the set
/// holds it, so nothing leaks when push_back throws (bad_alloc).
void push_handle(nvdb_grid_set& set, const GridBase::Ptr& grid)
{
    std::unique_ptr<nvdb_grid> h(make_handle(grid));
    set.grids.push_back(h.get());
    h.release();
}

nvdb_grid* make_handle(const GridBase::Ptr& grid)
{
    if (!grid) raise(NVDB_ERR_CORRUPT, -1, "OpenVDB returned a null grid");
    auto h = std::make_unique<nvdb_grid>();
    h->grid = grid;
    h->name = grid->getName();
    h->value_type = grid->valueType();
    if (grid->isType<openvdb::Vec3SGrid>() || grid->isType<openvdb::Vec3DGrid>() ||
        grid->isType<openvdb::Vec3IGrid>()) {
        h->vector_type = GridBase::vecTypeToString(grid->getVectorType());
    }
    for (auto it = grid->beginMeta(); it != grid->endMeta(); ++it) {
        if (!it->second || is_skipped_key(it->first)) continue;
        MetaEntry e;
        e.name = it->first;
        if (to_entry(*it->second, e)) h->meta.push_back(std::move(e));
    }
    return h.release();
}

/// Call `fn` with the grid cast to FloatGrid or Vec3SGrid; other types are an error.
template<typename Fn>
void with_typed_grid(const nvdb_grid& h, Fn&& fn)
{
    if (auto f = openvdb::GridBase::constGrid<openvdb::FloatGrid>(h.grid)) {
        fn(*f);
    } else if (auto v = openvdb::GridBase::constGrid<openvdb::Vec3SGrid>(h.grid)) {
        fn(*v);
    } else {
        raise(NVDB_ERR_UNSUPPORTED_TYPE, -1,
              "grid '%s' has value type '%s' (only float and vec3s are supported)",
              h.name.c_str(), h.value_type.c_str());
    }
}

/// `with_typed_grid` for a grid the caller may change (it owns the handle alone).
template<typename Fn>
void with_typed_grid_mut(nvdb_grid& h, Fn&& fn)
{
    if (auto f = openvdb::GridBase::grid<openvdb::FloatGrid>(h.grid)) {
        fn(*f);
    } else if (auto v = openvdb::GridBase::grid<openvdb::Vec3SGrid>(h.grid)) {
        fn(*v);
    } else {
        raise(NVDB_ERR_UNSUPPORTED_TYPE, -1,
              "grid '%s' has value type '%s' (only float and vec3s are supported)",
              h.name.c_str(), h.value_type.c_str());
    }
}

template<typename V>
bool same_bits(const V& a, const V& b)
{
    return std::memcmp(&a, &b, sizeof(V)) == 0;
}

template<typename V>
void put_value(const V& v, float* out)
{
    for (int c = 0; c < Comp<V>::N; ++c) {
        out[c] = Comp<V>::get(v, c);
    }
}

template<typename V>
V get_value(const float* in)
{
    V v;
    for (int c = 0; c < Comp<V>::N; ++c) {
        Comp<V>::set(v, c, in[c]);
    }
    return v;
}

/// Visit the non-leaf tiles that cross the API: active ones, and inactive ones whose value
/// is not bit-identical to the background.
template<typename TreeT, typename Fn>
void for_each_tile(const TreeT& tree, Fn&& fn)
{
    using IterT = typename TreeT::ValueAllCIter;
    IterT it = tree.cbeginValueAll();
    it.setMaxDepth(IterT::getLeafDepth() - 1); // stop above the leaves: tiles only
    const auto& bg = tree.background();
    for (; it; ++it) {
        const bool on = it.isValueOn();
        if (!on && same_bits(*it, bg)) continue;
        openvdb::CoordBBox bb;
        it.getBoundingBox(bb);
        fn(bb.min(), bb.dim().x(), *it, on);
    }
}

void fill_info(const nvdb_grid& h, nvdb_grid_info* info)
{
    const GridBase& g = *h.grid;
    *info = nvdb_grid_info{};
    info->name = h.name.c_str();
    info->value_type = h.value_type.c_str();
    info->vector_type = h.vector_type.c_str();
    info->grid_class = class_code(g.getGridClass());
    info->meta_count = h.meta.size();
    info->active_voxels = g.activeVoxelCount();
    info->leaf_count = g.baseTree().leafCount();
    info->active_tiles = g.baseTree().activeTileCount();
    info->mem_bytes = g.memUsage();
    const openvdb::CoordBBox bb = g.evalActiveVoxelBoundingBox();
    for (int c = 0; c < 3; ++c) {
        info->bbox_min[c] = bb.min()[c];
        info->bbox_max[c] = bb.max()[c];
    }
    if (bb.empty()) {
        for (int c = 0; c < 3; ++c) {
            info->bbox_min[c] = INT32_MAX;
            info->bbox_max[c] = INT32_MIN;
        }
    }
    const bool typed = g.isType<openvdb::FloatGrid>() || g.isType<openvdb::Vec3SGrid>();
    if (!typed) return;
    with_typed_grid(h, [&](const auto& tg) {
        using ValueT = typename std::decay_t<decltype(tg)>::ValueType;
        info->components = Comp<ValueT>::N;
        put_value(tg.background(), info->background);
        uint64_t n = 0, inactive = 0;
        for_each_tile(tg.tree(), [&](const Coord&, int, const ValueT&, bool on) {
            ++n;
            if (!on) ++inactive;
        });
        info->tile_count = n;
        info->inactive_tiles = inactive;
        // Deferred leaves are still in the file: report the memory of the loaded grid, which
        // is what the handle holds once read (and what nvdb_file_read's handle reports).
        if (h.deferred) {
            for (auto it = tg.tree().cbeginLeaf(); it; ++it) {
                info->mem_bytes += it->memUsageIfLoaded() - it->memUsage();
            }
        }
    });
}

// --- value scan (nimbus info) ----------------------------------------------------------------

/// Partial result of the value scan: one per leaf range, joined in any order (every part is a
/// sum, a min/max or a box union, so the join order cannot change the result).
struct ScanPart {
    uint64_t active = 0, nan = 0, inf = 0;
    bool has_range = false;
    float lo = 0.0f, hi = 0.0f;
    openvdb::CoordBBox bbox; // empty by default

    template<typename V>
    void add(const V& v, uint64_t weight)
    {
        active += weight;
        bool is_nan = false, is_inf = false;
        for (int c = 0; c < Comp<V>::N; ++c) {
            const float x = Comp<V>::get(v, c);
            is_nan = is_nan || std::isnan(x);
            is_inf = is_inf || std::isinf(x);
        }
        if (is_nan) {
            nan += weight;
            return;
        }
        if (is_inf) inf += weight;
        const float m = magnitude(v);
        if (!has_range) {
            lo = hi = m;
            has_range = true;
        } else {
            if (m < lo) lo = m;
            if (m > hi) hi = m;
        }
    }

    void join(const ScanPart& o)
    {
        active += o.active;
        nan += o.nan;
        inf += o.inf;
        if (o.has_range) {
            if (!has_range) {
                lo = o.lo;
                hi = o.hi;
                has_range = true;
            } else {
                if (o.lo < lo) lo = o.lo;
                if (o.hi > hi) hi = o.hi;
            }
        }
        bbox.expand(o.bbox);
    }

    static float magnitude(float v) { return v; }
    /// Length in float, summed x, y, z in this order (as glam's `Vec3::length`).
    static float magnitude(const openvdb::Vec3s& v)
    {
        return std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    }
};

/// Add one leaf's active values to `part`: mask words walked with count-trailing-zeros, the
/// exact box from the words (word w is x = w; bits 8y..8y+7 of it are z = 0..7).
template<typename LeafT>
void scan_leaf(const LeafT& leaf, ScanPart& part)
{
    using ValueT = typename LeafT::ValueType;
    const auto& mask = leaf.getValueMask();
    const ValueT* vals = leaf.buffer().data();
    uint64_t acc = 0, count = 0, nan = 0, inf = 0;
    int xlo = 8, xhi = -1;
    float lo = std::numeric_limits<float>::infinity(), hi = -lo;
    for (int w = 0; w < 8; ++w) {
        uint64_t bits = mask.template getWord<uint64_t>(w);
        if (!bits) continue;
        acc |= bits;
        xlo = std::min(xlo, w);
        xhi = w;
        count += static_cast<uint64_t>(__builtin_popcountll(bits));
        if constexpr (std::is_same_v<ValueT, float>) {
            if (bits == ~uint64_t(0)) {
                // A full word: no branches (NaN compares false, so it never enters the range),
                // which the compiler vectorizes.
                const float* p = vals + w * 64;
                for (int i = 0; i < 64; ++i) {
                    const float x = p[i];
                    nan += x != x;
                    inf += std::fabs(x) == std::numeric_limits<float>::infinity();
                    lo = x < lo ? x : lo;
                    hi = x > hi ? x : hi;
                }
                continue;
            }
        }
        while (bits) {
            const ValueT& v = vals[w * 64 + __builtin_ctzll(bits)];
            bits &= bits - 1;
            bool is_nan = false, is_inf = false;
            for (int c = 0; c < Comp<ValueT>::N; ++c) {
                const float x = Comp<ValueT>::get(v, c);
                is_nan |= std::isnan(x);
                is_inf |= std::isinf(x);
            }
            if (is_nan) {
                ++nan;
                continue;
            }
            inf += is_inf;
            const float m = ScanPart::magnitude(v);
            if (m < lo) lo = m;
            if (m > hi) hi = m;
        }
    }
    if (!count) return;
    int ylo = 8, yhi = -1;
    uint64_t zbits = 0;
    for (int y = 0; y < 8; ++y) {
        const uint64_t b = (acc >> (8 * y)) & 0xff;
        if (!b) continue;
        ylo = std::min(ylo, y);
        yhi = y;
        zbits |= b;
    }
    const int zlo = __builtin_ctzll(zbits), zhi = 63 - __builtin_clzll(zbits);
    const Coord o = leaf.origin();
    part.bbox.expand(openvdb::CoordBBox(o.offsetBy(xlo, ylo, zlo), o.offsetBy(xhi, yhi, zhi)));
    part.active += count;
    part.nan += nan;
    part.inf += inf;
    if (count > nan) {
        ScanPart p;
        p.has_range = true;
        p.lo = lo;
        p.hi = hi;
        part.join(p);
    }
}

template<typename GridT>
void scan_values(const GridT& grid, nvdb_grid_scan* out)
{
    using TreeT = typename GridT::TreeType;
    using LeafT = typename TreeT::LeafNodeType;
    using RootT = typename TreeT::RootNodeType;
    using UpperT = typename RootT::ChildNodeType;
    using LowerT = typename UpperT::ChildNodeType;
    using ValueT = typename GridT::ValueType;
    static_assert(LeafT::DIM == kLeafDim, "nimbus expects 8^3 leaves");
    static_assert(LowerT::DIM == 128 && UpperT::DIM == 4096, "nimbus expects the 5-4-3 tree");
    const TreeT& tree = grid.tree();
    const ValueT& bg = tree.background();
    *out = nvdb_grid_scan{};

    // One walk over the internal nodes: leaves gathered, delivered tiles (active, or inactive
    // and not the background) counted and scanned, 128^3 nodes holding a leaf or 8^3 tile counted.
    std::vector<const LeafT*> leaves;
    leaves.reserve(tree.leafCount());
    ScanPart tiles;
    openvdb::CoordBBox window; // every leaf node and delivered tile
    uint64_t lower_nodes = 0;
    auto tile = [&](const auto& it, int level, int dim) {
        const bool on = it.isValueOn();
        if (!on && same_bits(*it, bg)) return false;
        ++out->tiles_by_level[level];
        const openvdb::CoordBBox bb = openvdb::CoordBBox::createCube(it.getCoord(), dim);
        window.expand(bb);
        if (on) {
            const uint64_t d = static_cast<uint64_t>(dim);
            tiles.add(*it, d * d * d);
            tiles.bbox.expand(bb);
        }
        return true;
    };
    for (auto it = tree.root().cbeginValueAll(); it; ++it) tile(it, 2, 4096);
    for (auto up = tree.root().cbeginChildOn(); up; ++up) {
        for (auto it = up->cbeginValueAll(); it; ++it) tile(it, 1, 128);
        for (auto low = up->cbeginChildOn(); low; ++low) {
            bool holds = false;
            for (auto it = low->cbeginValueAll(); it; ++it) holds |= tile(it, 0, 8);
            for (auto leaf = low->cbeginChildOn(); leaf; ++leaf) {
                leaves.push_back(&*leaf);
                window.expand(openvdb::CoordBBox::createCube(leaf->origin(), kLeafDim));
                holds = true;
            }
            lower_nodes += holds;
        }
    }

    ScanPart total = tbb::parallel_reduce(
        tbb::blocked_range<size_t>(0, leaves.size(), 64), ScanPart{},
        [&](const tbb::blocked_range<size_t>& r, ScanPart part) {
            for (size_t i = r.begin(); i != r.end(); ++i) scan_leaf(*leaves[i], part);
            return part;
        },
        [](ScanPart a, const ScanPart& b) {
            a.join(b);
            return a;
        });
    total.join(tiles);

    out->active_voxels = total.active;
    out->lower_nodes = lower_nodes;
    out->nan_count = total.nan;
    out->inf_count = total.inf;
    out->has_range = total.has_range ? 1 : 0;
    out->range_min = total.lo;
    out->range_max = total.hi;
    for (int c = 0; c < 3; ++c) {
        out->bbox_min[c] = total.bbox.empty() ? INT32_MAX : total.bbox.min()[c];
        out->bbox_max[c] = total.bbox.empty() ? INT32_MIN : total.bbox.max()[c];
        out->window_min[c] = window.empty() ? INT32_MAX : window.min()[c];
        out->window_max[c] = window.empty() ? INT32_MIN : window.max()[c];
    }
}

// --- leaves and tiles ------------------------------------------------------------------------

template<typename GridT>
void copy_leaves(const GridT& grid, size_t leaf_count, int32_t* origins, float* values,
                 uint64_t* masks)
{
    using LeafT = typename GridT::TreeType::LeafNodeType;
    using ValueT = typename GridT::ValueType;
    constexpr int C = Comp<ValueT>::N;
    static_assert(LeafT::DIM == kLeafDim, "nimbus expects 8^3 leaves");

    std::vector<const LeafT*> leaves;
    leaves.reserve(leaf_count);
    for (auto it = grid.tree().cbeginLeaf(); it; ++it) leaves.push_back(it.getLeaf());
    if (leaves.size() != leaf_count) {
        raise(NVDB_ERR_INVALID_ARGUMENT, -1, "grid has %zu leaves but buffers hold %zu",
              leaves.size(), leaf_count);
    }
    tbb::parallel_for(tbb::blocked_range<size_t>(0, leaves.size()), [&](const auto& r) {
        for (size_t i = r.begin(); i != r.end(); ++i) {
            const LeafT& leaf = *leaves[i];
            const Coord o = leaf.origin();
            for (int c = 0; c < 3; ++c) origins[3 * i + c] = o[c];
            float* dst = values + size_t(kLeafVoxels) * C * i;
            uint64_t* mask = masks + 8 * i;
            for (int z = 0; z < kLeafDim; ++z) {
                uint64_t word = 0;
                for (int y = 0; y < kLeafDim; ++y) {
                    for (int x = 0; x < kLeafDim; ++x) {
                        const openvdb::Index src = LeafT::coordToOffset(Coord(x, y, z));
                        const int bit = x + kLeafDim * y;
                        const int n = bit + kLeafDim * kLeafDim * z;
                        put_value(leaf.getValue(src), dst + C * n);
                        if (leaf.isValueOn(src)) word |= uint64_t(1) << bit;
                    }
                }
                mask[z] = word;
            }
        }
    });
}

template<typename GridT>
void copy_tiles(const GridT& grid, size_t tile_count, int32_t* origins, int32_t* dims,
                float* values, uint8_t* active)
{
    using ValueT = typename GridT::ValueType;
    constexpr int C = Comp<ValueT>::N;
    size_t i = 0;
    for_each_tile(grid.tree(), [&](const Coord& o, int dim, const ValueT& v, bool on) {
        if (i >= tile_count) {
            raise(NVDB_ERR_INVALID_ARGUMENT, -1, "grid has more than %zu tiles", tile_count);
        }
        for (int c = 0; c < 3; ++c) origins[3 * i + c] = o[c];
        dims[i] = dim;
        put_value(v, values + C * i);
        active[i] = on ? 1 : 0;
        ++i;
    });
    if (i != tile_count) {
        raise(NVDB_ERR_INVALID_ARGUMENT, -1, "grid has %zu tiles but buffers hold %zu", i,
              tile_count);
    }
}

/// Tree level at which a tile of edge `dim` voxels is stored (1 for leaf-sized tiles).
template<typename TreeT>
openvdb::Index tile_level(int32_t dim)
{
    using RootT = typename TreeT::RootNodeType;
    using Upper = typename RootT::ChildNodeType;
    using Lower = typename Upper::ChildNodeType;
    using Leaf = typename Lower::ChildNodeType;
    if (dim == int32_t(Leaf::DIM)) return 1;
    if (dim == int32_t(Lower::DIM)) return 2;
    if (dim == int32_t(Upper::DIM)) return 3;
    raise(NVDB_ERR_INVALID_ARGUMENT, -1, "tile dimension %d is not %u, %u or %u", int(dim),
          unsigned(Leaf::DIM), unsigned(Lower::DIM), unsigned(Upper::DIM));
}

bool aligned(const int32_t* o, int32_t dim)
{
    for (int c = 0; c < 3; ++c) {
        if (((o[c] % dim) + dim) % dim != 0) return false;
    }
    return true;
}

/// Transpose an 8x8 bit matrix held in 8 bytes (bit 8r + c = row r, column c): bit 8c + r of
/// the result is bit 8r + c of `x` (Hacker's Delight's transpose8, three block swaps).
inline uint64_t transpose_bits8(uint64_t x)
{
    uint64_t t = (x ^ (x >> 7)) & 0x00AA00AA00AA00AAull;
    x ^= t ^ (t << 7);
    t = (x ^ (x >> 14)) & 0x0000CCCC0000CCCCull;
    x ^= t ^ (t << 14);
    t = (x ^ (x >> 28)) & 0x00000000F0F0F0F0ull;
    x ^= t ^ (t << 28);
    return x;
}

/// One 8^3 leaf's mask words with the x and z axes swapped: OpenVDB's word x bit 8y + z <->
/// nimbus's word z bit x + 8y (the same map both ways). Per y, byte y of the eight words is an
/// 8x8 bit matrix, transposed whole.
inline void swap_xz_mask(const uint64_t* in, uint64_t* out)
{
    uint64_t res[kLeafDim] = {0, 0, 0, 0, 0, 0, 0, 0};
    for (int y = 0; y < kLeafDim; ++y) {
        uint64_t m = 0;
        for (int a = 0; a < kLeafDim; ++a) m |= ((in[a] >> (kLeafDim * y)) & 0xFFu) << (kLeafDim * a);
        const uint64_t t = transpose_bits8(m);
        for (int b = 0; b < kLeafDim; ++b) res[b] |= ((t >> (kLeafDim * b)) & 0xFFu) << (kLeafDim * y);
    }
    for (int b = 0; b < kLeafDim; ++b) out[b] = res[b];
}

/// One 8^3 leaf's values (C floats each) with the x and z axes swapped: OpenVDB's offset
/// 64x + 8y + z <-> nimbus's x + 8y + 64z (the same map both ways); stores are contiguous.
template<int C>
inline void swap_xz_values(const float* in, float* out)
{
    for (int b = 0; b < kLeafDim; ++b) {
        for (int y = 0; y < kLeafDim; ++y) {
            for (int a = 0; a < kLeafDim; ++a) {
                const float* s = in + C * (kLeafDim * kLeafDim * a + kLeafDim * y + b);
                float* d = out + C * (a + kLeafDim * y + kLeafDim * kLeafDim * b);
                for (int c = 0; c < C; ++c) d[c] = s[c];
            }
        }
    }
}

template<typename LeafT>
void leaf_out_values(const LeafT& leaf, const typename LeafT::ValueType* data, float* dst,
                     uint64_t* mask);

/// The first `count` leaves of `grid` in tree order (the next ones to move), each of which must
/// have non-NULL caller buffers.
template<typename GridT>
std::vector<const typename GridT::TreeType::LeafNodeType*>
leaves_to_move(const GridT& grid, size_t count, float* const* values, uint64_t* const* masks)
{
    std::vector<const typename GridT::TreeType::LeafNodeType*> leaves;
    leaves.reserve(count);
    for (auto it = grid.tree().cbeginLeaf(); it && leaves.size() < count; ++it) {
        leaves.push_back(it.getLeaf());
    }
    for (size_t i = 0; i < leaves.size(); ++i) {
        require(values[i] && masks[i], "leaf buffer pointers must not be NULL");
    }
    return leaves;
}

/// Free `n` moved leaves (their origins in `origins`): a level-1 tile of the background (one
/// leaf's extent) replaces each.
template<typename GridT>
void free_moved_leaves(GridT& grid, size_t n, const int32_t* origins)
{
    const typename GridT::ValueType bg = grid.background();
    for (size_t i = 0; i < n; ++i) {
        const Coord o(origins[3 * i], origins[3 * i + 1], origins[3 * i + 2]);
        grid.tree().addTile(1, o, bg, false);
    }
}

/// Copy one leaf into nimbus's layout (x fastest values, one mask word per z slab).
template<typename LeafT>
void leaf_out(const LeafT& leaf, float* dst, uint64_t* mask)
{
    leaf_out_values(leaf, leaf.buffer().data(), dst, mask); // loaded and allocated
}

/// leaf_out with the leaf's values taken from `data` (OpenVDB's order; the leaf gives its
/// active mask).
template<typename LeafT>
void leaf_out_values(const LeafT& leaf, const typename LeafT::ValueType* data, float* dst,
                     uint64_t* mask)
{
    using ValueT = typename LeafT::ValueType;
    constexpr int C = Comp<ValueT>::N;
    static_assert(sizeof(ValueT) == C * sizeof(float), "values are C packed floats");
    // OpenVDB's offset is 64x + 8y + z (z fastest) and its mask word x holds bit 8y + z;
    // nimbus's offset is x + 8y + 64z and its mask word z holds bit x + 8y.
    uint64_t words[kLeafDim];
    for (int x = 0; x < kLeafDim; ++x) {
        words[x] = leaf.getValueMask().template getWord<uint64_t>(openvdb::Index(x));
    }
    swap_xz_values<C>(reinterpret_cast<const float*>(data), dst);
    swap_xz_mask(words, mask);
}

template<typename GridT>
void leaf_bounds(const GridT& grid, int32_t* min_xyz, int32_t* max_xyz)
{
    openvdb::CoordBBox bb; // empty
    for (auto it = grid.tree().cbeginLeaf(); it; ++it) {
        bb.expand(openvdb::CoordBBox::createCube(it->origin(), kLeafDim));
    }
    for (int c = 0; c < 3; ++c) {
        min_xyz[c] = bb.empty() ? INT32_MAX : bb.min()[c];
        max_xyz[c] = bb.empty() ? INT32_MIN : bb.max()[c];
    }
}

template<typename GridT>
size_t move_leaves(GridT& grid, size_t count, int32_t* origins, float* const* values,
                   uint64_t* const* masks)
{
    using LeafT = typename GridT::TreeType::LeafNodeType;
    using ValueT = typename GridT::ValueType;
    constexpr int C = Comp<ValueT>::N;
    static_assert(LeafT::DIM == kLeafDim, "nimbus expects 8^3 leaves");
    const std::vector<const LeafT*> leaves = leaves_to_move(grid, count, values, masks);
    tbb::parallel_for(tbb::blocked_range<size_t>(0, leaves.size()), [&](const auto& r) {
        for (size_t i = r.begin(); i != r.end(); ++i) {
            const Coord o = leaves[i]->origin();
            for (int c = 0; c < 3; ++c) origins[3 * i + c] = o[c];
            leaf_out(*leaves[i], values[i], masks[i]);
        }
    });
    (void)C;
    free_moved_leaves(grid, leaves.size(), origins);
    return leaves.size();
}

template<typename GridT>
void add_leaves(GridT& grid, size_t count, const int32_t* origins, const float* const* values,
                const uint64_t* const* masks, bool skip_background)
{
    using LeafT = typename GridT::TreeType::LeafNodeType;
    using ValueT = typename GridT::ValueType;
    constexpr int C = Comp<ValueT>::N;
    for (size_t i = 0; i < count; ++i) {
        const int32_t* o = origins + 3 * i;
        if (!aligned(o, kLeafDim)) {
            raise(NVDB_ERR_INVALID_ARGUMENT, -1,
                  "leaf %zu origin (%d, %d, %d) is not a multiple of 8", i, int(o[0]),
                  int(o[1]), int(o[2]));
        }
        require(values[i] && masks[i], "leaf buffer pointers must not be NULL");
    }
    const ValueT bg = grid.background();
    // The leaves are allocated here, on the calling thread, whose heap the caller's freed
    // blocks went back to (so a conversion reuses that memory instead of growing the workers'
    // heaps), and not filled: every value is written below.
    std::vector<std::unique_ptr<LeafT>> built(count);
    for (size_t i = 0; i < count; ++i) {
        const int32_t* o = origins + 3 * i;
        built[i] = std::make_unique<LeafT>(openvdb::PartialCreate(), Coord(o[0], o[1], o[2]), bg,
                                           false);
        built[i]->buffer().allocate();
    }
    tbb::parallel_for(tbb::blocked_range<size_t>(0, count), [&](const auto& r) {
        for (size_t i = r.begin(); i != r.end(); ++i) {
            const float* src = values[i];
            const uint64_t* mask = masks[i];
            std::unique_ptr<LeafT>& leaf = built[i];
            // Straight into the leaf's buffer and mask words (no per-voxel setValueOnly /
            // setOn), the axes swapped as leaf_out swaps them.
            static_assert(sizeof(ValueT) == C * sizeof(float), "values are C packed floats");
            ValueT* data = leaf->buffer().data(); // allocated above
            uint64_t words[kLeafDim];
            swap_xz_mask(mask, words);
            swap_xz_values<C>(src, reinterpret_cast<float*>(data));
            bool all_background = skip_background;
            for (int w = 0; w < kLeafDim && all_background; ++w) all_background = words[w] == 0;
            for (openvdb::Index n = 0; n < LeafT::SIZE && all_background; ++n) {
                all_background = same_bits(data[n], bg);
            }
            typename LeafT::NodeMaskType on;
            for (int x = 0; x < kLeafDim; ++x) {
                on.template getWord<uint64_t>(openvdb::Index(x)) = words[x];
            }
            leaf->setValueMask(on);
            if (all_background) leaf.reset(); // only with skip_background
        }
    });
    for (auto& leaf : built) {
        if (leaf) grid.tree().addLeaf(leaf.release());
    }
}

template<typename GridT>
void add_tiles(GridT& grid, size_t count, const int32_t* origins, const int32_t* dims,
               const float* values, const uint8_t* active)
{
    using TreeT = typename GridT::TreeType;
    using ValueT = typename GridT::ValueType;
    constexpr int C = Comp<ValueT>::N;
    for (size_t i = 0; i < count; ++i) {
        const int32_t* o = origins + 3 * i;
        const openvdb::Index level = tile_level<TreeT>(dims[i]);
        if (!aligned(o, dims[i])) {
            raise(NVDB_ERR_INVALID_ARGUMENT, -1,
                  "tile %zu origin (%d, %d, %d) is not a multiple of its dimension %d", i,
                  int(o[0]), int(o[1]), int(o[2]), int(dims[i]));
        }
        grid.tree().addTile(level, Coord(o[0], o[1], o[2]), get_value<ValueT>(values + C * i),
                            active[i] != 0);
    }
}

template<typename GridT>
GridBase::Ptr build_grid(const nvdb_grid_desc& desc, size_t leaf_count,
                         const int32_t* leaf_origins, const float* leaf_values,
                         const uint64_t* leaf_masks, size_t tile_count,
                         const int32_t* tile_origins, const int32_t* tile_dims,
                         const float* tile_values, const uint8_t* tile_active)
{
    using TreeT = typename GridT::TreeType;
    using LeafT = typename TreeT::LeafNodeType;
    using ValueT = typename GridT::ValueType;
    constexpr int C = Comp<ValueT>::N;

    typename GridT::Ptr grid = GridT::create(get_value<ValueT>(desc.background));
    TreeT& tree = grid->tree();

    for (size_t i = 0; i < leaf_count; ++i) {
        const int32_t* o = leaf_origins + 3 * i;
        if (!aligned(o, kLeafDim)) {
            raise(NVDB_ERR_INVALID_ARGUMENT, -1, "leaf %zu origin (%d, %d, %d) is not a multiple of 8",
                  i, int(o[0]), int(o[1]), int(o[2]));
        }
        LeafT* leaf = tree.touchLeaf(Coord(o[0], o[1], o[2]));
        const float* src = leaf_values + size_t(kLeafVoxels) * C * i;
        const uint64_t* mask = leaf_masks + 8 * i;
        typename LeafT::NodeMaskType on;
        for (int z = 0; z < kLeafDim; ++z) {
            for (int y = 0; y < kLeafDim; ++y) {
                for (int x = 0; x < kLeafDim; ++x) {
                    const openvdb::Index dst = LeafT::coordToOffset(Coord(x, y, z));
                    const int bit = x + kLeafDim * y;
                    const int n = bit + kLeafDim * kLeafDim * z;
                    leaf->setValueOnly(dst, get_value<ValueT>(src + C * n));
                    if ((mask[z] >> bit) & 1u) on.setOn(dst);
                }
            }
        }
        leaf->setValueMask(on);
    }
    for (size_t i = 0; i < tile_count; ++i) {
        const int32_t* o = tile_origins + 3 * i;
        const openvdb::Index level = tile_level<TreeT>(tile_dims[i]);
        if (!aligned(o, tile_dims[i])) {
            raise(NVDB_ERR_INVALID_ARGUMENT, -1,
                  "tile %zu origin (%d, %d, %d) is not a multiple of its dimension %d", i,
                  int(o[0]), int(o[1]), int(o[2]), int(tile_dims[i]));
        }
        tree.addTile(level, Coord(o[0], o[1], o[2]), get_value<ValueT>(tile_values + C * i),
                     tile_active[i] != 0);
    }
    apply_desc(*grid, desc);
    return grid;
}

void apply_desc(GridBase& grid, const nvdb_grid_desc& desc)
{
    grid.setName(safe(desc.name));
    grid.setGridClass(class_from_code(desc.grid_class));
    const std::string vt = safe(desc.vector_type);
    if (!vt.empty()) {
        const openvdb::VecType t = GridBase::stringToVecType(vt);
        if (GridBase::vecTypeToString(t) != vt) {
            raise(NVDB_ERR_INVALID_ARGUMENT, -1, "unknown vector type '%s'", vt.c_str());
        }
        grid.setVectorType(t);
    }
    for (size_t i = 0; i < desc.meta_count; ++i) insert_meta(grid, desc.meta[i], true);
    grid.setTransform(import_transform(desc.transform));
}

// --- transforms ------------------------------------------------------------------------------

void put_matrix(const openvdb::Mat4d& m, double* out)
{
    for (int r = 0; r < 4; ++r) {
        for (int c = 0; c < 4; ++c) out[4 * r + c] = m(r, c);
    }
}

openvdb::Mat4d get_matrix(const double* in)
{
    openvdb::Mat4d m;
    for (int r = 0; r < 4; ++r) {
        for (int c = 0; c < 4; ++c) m(r, c) = in[4 * r + c];
    }
    return m;
}

void set_map_type(nvdb_transform* out, const std::string& name)
{
    std::snprintf(out->map_type, sizeof out->map_type, "%s", name.c_str());
}

void export_transform(const openvdb::math::Transform& xf, nvdb_transform* out)
{
    *out = nvdb_transform{};
    openvdb::math::MapBase::ConstPtr map = xf.baseMap();
    set_map_type(out, map->type());
    if (map->isLinear()) {
        out->kind = NVDB_MAP_LINEAR;
        put_matrix(map->getAffineMap()->getMat4(), out->matrix);
        return;
    }
    if (!map->isType<openvdb::math::NonlinearFrustumMap>()) {
        raise(NVDB_ERR_UNSUPPORTED_TYPE, -1, "unsupported map type '%s'", map->type().c_str());
    }
    auto frustum = std::static_pointer_cast<const openvdb::math::NonlinearFrustumMap>(map);
    out->kind = NVDB_MAP_FRUSTUM;
    const openvdb::BBoxd& bb = frustum->getBBox();
    for (int c = 0; c < 3; ++c) {
        out->bbox_min[c] = bb.min()[c];
        out->bbox_max[c] = bb.max()[c];
    }
    out->taper = frustum->getTaper();
    out->depth = frustum->getDepth();
    put_matrix(frustum->secondMap().getMat4(), out->matrix);
}

struct MatrixParts {
    bool affine;        // last column is (0, 0, 0, 1)
    bool diagonal;      // upper 3x3 has no off-diagonal entries
    bool uniform;       // diagonal entries are identical
    bool unit_scale;    // diagonal entries are all 1
    bool translates;    // last row has a non-zero translation
    openvdb::Vec3d scale;
    openvdb::Vec3d translation;
};

MatrixParts analyse(const openvdb::Mat4d& m)
{
    MatrixParts p{};
    p.affine = m(0, 3) == 0.0 && m(1, 3) == 0.0 && m(2, 3) == 0.0 && m(3, 3) == 1.0;
    p.diagonal = true;
    for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c) {
            if (r != c && m(r, c) != 0.0) p.diagonal = false;
        }
    }
    p.scale = openvdb::Vec3d(m(0, 0), m(1, 1), m(2, 2));
    p.translation = openvdb::Vec3d(m(3, 0), m(3, 1), m(3, 2));
    p.uniform = p.scale[0] == p.scale[1] && p.scale[0] == p.scale[2];
    p.unit_scale = p.uniform && p.scale[0] == 1.0;
    p.translates = p.translation != openvdb::Vec3d(0.0);
    return p;
}

/// The linear map of type `type` (or, when empty, the simplest type) that represents `m`
/// exactly.
openvdb::math::MapBase::Ptr linear_map(const openvdb::Mat4d& m, const std::string& type)
{
    using namespace openvdb::math;
    const MatrixParts p = analyse(m);
    if (!p.affine) {
        raise(NVDB_ERR_INVALID_ARGUMENT, -1,
              "index-to-world matrix is not affine (last column must be 0, 0, 0, 1)");
    }
    std::string t = type;
    if (t.empty()) {
        if (!p.diagonal) t = AffineMap::mapType();
        else if (p.unit_scale && p.translates) t = TranslationMap::mapType();
        else if (p.uniform) t = p.translates ? UniformScaleTranslateMap::mapType()
                                             : UniformScaleMap::mapType();
        else t = p.translates ? ScaleTranslateMap::mapType() : ScaleMap::mapType();
    }
    auto misfit = [&]() {
        raise(NVDB_ERR_INVALID_ARGUMENT, -1, "matrix cannot be represented exactly as a %s",
              t.c_str());
    };
    if (t == AffineMap::mapType()) return std::make_shared<AffineMap>(m);
    if (t == UnitaryMap::mapType()) return std::make_shared<UnitaryMap>(m);
    if (!p.diagonal) misfit();
    if (t == TranslationMap::mapType()) {
        if (!p.unit_scale) misfit();
        return std::make_shared<TranslationMap>(p.translation);
    }
    if (t == UniformScaleMap::mapType()) {
        if (!p.uniform || p.translates) misfit();
        return std::make_shared<UniformScaleMap>(p.scale[0]);
    }
    if (t == ScaleMap::mapType()) {
        if (p.translates) misfit();
        return std::make_shared<ScaleMap>(p.scale);
    }
    if (t == UniformScaleTranslateMap::mapType()) {
        if (!p.uniform) misfit();
        return std::make_shared<UniformScaleTranslateMap>(p.scale[0], p.translation);
    }
    if (t == ScaleTranslateMap::mapType()) {
        return std::make_shared<ScaleTranslateMap>(p.scale, p.translation);
    }
    raise(NVDB_ERR_INVALID_ARGUMENT, -1, "unknown linear map type '%s'", t.c_str());
}

/// A Transform holding exactly `map`. Transform(MapBase::Ptr) would "simplify" every linear
/// map except UniformScaleMap through approximate arithmetic, so the map is passed through
/// OpenVDB's own serialization instead, which installs it unchanged.
openvdb::math::Transform::Ptr exact_transform(const openvdb::math::MapBase& map)
{
    std::stringstream ss(std::ios::in | std::ios::out | std::ios::binary);
    openvdb::writeString(ss, map.type());
    map.write(ss);
    openvdb::io::setCurrentVersion(ss);
    auto xf = std::make_shared<openvdb::math::Transform>();
    xf->read(ss);
    if (xf->mapType() != map.type()) {
        raise(NVDB_ERR_OPENVDB, -1, "transform of type %s came back as %s", map.type().c_str(),
              xf->mapType().c_str());
    }
    return xf;
}

openvdb::math::Transform::Ptr import_transform(const nvdb_transform& in)
{
    using namespace openvdb::math;
    const openvdb::Mat4d m = get_matrix(in.matrix);
    if (in.kind == NVDB_MAP_LINEAR) {
        const std::string type(in.map_type, strnlen(in.map_type, sizeof in.map_type));
        return exact_transform(*linear_map(m, type));
    }
    if (in.kind == NVDB_MAP_FRUSTUM) {
        const openvdb::BBoxd bb(openvdb::Vec3d(in.bbox_min[0], in.bbox_min[1], in.bbox_min[2]),
                                openvdb::Vec3d(in.bbox_max[0], in.bbox_max[1], in.bbox_max[2]));
        MapBase::Ptr second = std::make_shared<AffineMap>(m);
        return exact_transform(NonlinearFrustumMap(bb, in.taper, in.depth, second));
    }
    raise(NVDB_ERR_INVALID_ARGUMENT, -1, "unknown transform kind %d", int(in.kind));
}

// --- level sets ------------------------------------------------------------------------------

/// The handle's grid as a float level set; other types and classes are an error.
// --- delayed loading in parallel ------------------------------------------------------------

// LeafBuffer keeps an out-of-core buffer's file position in a private member (FileInfo itself
// is public). An explicit instantiation may name a private member, so this template hands out a
// pointer to it; load_delayed reads the positions to check them against the damaged-file walk.
template<typename BufT>
struct FileInfoTag {
    using type = typename BufT::FileInfo* BufT::*;
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wnon-template-friend"
    friend type file_info_member(FileInfoTag);
#pragma GCC diagnostic pop
};
template<typename Tag, typename Tag::type M>
struct FileInfoAccess {
    friend typename Tag::type file_info_member(Tag) { return M; }
};
using FloatBuffer = openvdb::FloatTree::LeafNodeType::Buffer;
using Vec3SBuffer = openvdb::Vec3STree::LeafNodeType::Buffer;
template struct FileInfoAccess<FileInfoTag<FloatBuffer>, &FloatBuffer::mFileInfo>;
template struct FileInfoAccess<FileInfoTag<Vec3SBuffer>, &Vec3SBuffer::mFileInfo>;

/// Leaves decompressed per batch: one pread of the batch's records, then the leaves in
/// parallel.
constexpr size_t kLoadBatchLeaves = 2048;

/// A read-only std::streambuf over bytes in memory (one leaf's record).
class MemoryBuf : public std::streambuf
{
public:
    MemoryBuf(const char* data, size_t size)
    {
        char* p = const_cast<char*>(data); // never written: get area only
        setg(p, p, p + size);
    }
};

/// A file opened read-only for pread, closed on scope exit (an error naming it if it cannot be
/// opened).
struct PreadFile {
    int fd;
    explicit PreadFile(const char* path) : fd(::open(path, O_RDONLY | O_CLOEXEC))
    {
        if (fd < 0) {
            raise(NVDB_ERR_CANNOT_OPEN, errno, "cannot open '%s': %s", path, std::strerror(errno));
        }
    }
    PreadFile(const PreadFile&) = delete;
    PreadFile& operator=(const PreadFile&) = delete;
    ~PreadFile() { ::close(fd); }
};

/// Read `size` bytes at `offset` of `fd` into `out` (whole, or an error naming `path`).
void pread_all(int fd, int64_t offset, size_t size, char* out, const char* path)
{
    size_t done = 0;
    while (done < size) {
        const ssize_t n = ::pread(fd, out + done, size - done, off_t(offset + int64_t(done)));
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) {
            raise(NVDB_ERR_CORRUPT, -1, "cannot read VDB file '%s': %s at byte %lld", path,
                  n < 0 ? std::strerror(errno) : "it ended early",
                  (long long)(offset + int64_t(done)));
        }
        done += size_t(n);
    }
}

/// Decode one leaf record (value mask, then compressed values; `size` bytes at `data`) as
/// LeafBuffer::doLoad decodes it, with the walk's codec and format version `w`, the tree's
/// `background` and the grid's half-float flag, into `out` (LeafT::SIZE values).
template<typename LeafT>
void decode_record(const char* data, size_t size, const WalkedLeaves::Grid& w,
                   const void* background, bool half, typename LeafT::ValueType* out)
{
    static const openvdb::VersionId library(openvdb::OPENVDB_LIBRARY_MAJOR_VERSION,
                                            openvdb::OPENVDB_LIBRARY_MINOR_VERSION);
    MemoryBuf record(data, size);
    std::istream is(&record);
    is.exceptions(std::ios::failbit | std::ios::badbit);
    openvdb::io::setVersion(is, library, w.version);
    openvdb::io::setDataCompression(is, w.compression);
    openvdb::io::setGridBackgroundValuePtr(is, background);
    openvdb::io::setHalfFloat(is, half);
    typename LeafT::NodeMaskType mask;
    mask.load(is);
    openvdb::io::readCompressedValues(is, out, LeafT::SIZE, mask, half);
}

/// Decompress every out-of-core leaf of a grid read with delayed loading, in parallel batches.
/// Each leaf's file position (which io::File found by seeking with the file's own per-leaf
/// sizes, the "file_delayed_load" metadata, which the walk does not check) must first be the
/// one the damaged-file walk found for that leaf of that grid. The records are then read with
/// pread (io::File's mapping is never touched: no mapped pages in the resident set, and none
/// of the per-leaf stat calls LeafBuffer::doLoad makes through MappedFile::createBuffer) and
/// decoded as doLoad decodes them: the record's value mask, then io::readCompressedValues with
/// the walk's codec and format version, the tree's background and the grid's half-float flag.
/// The values go into a buffer allocated on this thread, swapped into the leaf (its file
/// reference is dropped with the swapped-out buffer). Exceptions reach the caller through tbb.
/// With `defer`, the leaves are only checked: `*defer` records where they are, and
/// move_deferred_leaves decodes them later, straight into native blocks.
template<typename GridT>
void load_delayed(GridT& grid, const WalkedLeaves& walked, const char* path,
                  std::shared_ptr<const DeferredLeaves>* defer)
{
    using LeafT = typename GridT::TreeType::LeafNodeType;
    using BufT = typename LeafT::Buffer;
    std::vector<LeafT*> leaves;
    leaves.reserve(grid.tree().leafCount());
    for (auto it = grid.tree().beginLeaf(); it; ++it) leaves.push_back(it.getLeaf());
    size_t out_of_core = 0;
    for (LeafT* leaf : leaves) out_of_core += leaf->buffer().isOutOfCore() ? 1 : 0;
    if (out_of_core == 0) return; // OPENVDB_DISABLE_DELAYED_LOAD: read whole already
    const auto member = file_info_member(FileInfoTag<BufT>{});
    auto bad = [&](const char* why) {
        raise(NVDB_ERR_CORRUPT, -1,
              "VDB file '%s' is corrupt: grid '%s': %s (its per-leaf sizes, the "
              "file_delayed_load metadata, disagree with its data)",
              path, grid.getName().c_str(), why);
    };
    if (out_of_core != leaves.size()) bad("some leaves were read and others not");
    auto found = walked.grids.find(int64_t((leaves[0]->buffer().*member)->maskpos));
    if (found == walked.grids.end()) bad("its first leaf is not where its data starts");
    const WalkedLeaves::Grid& w = found->second;
    const std::vector<int64_t>& pos = w.pos;
    if (pos.size() != leaves.size() + 1) bad("its leaf count differs from its topology's");
    const int64_t mask_bytes = int64_t(LeafT::NodeMaskType::memUsage());
    for (size_t n = 0; n < leaves.size(); ++n) {
        const typename BufT::FileInfo* info = leaves[n]->buffer().*member;
        if (!info || int64_t(info->maskpos) != pos[n] ||
            int64_t(info->bufpos) != pos[n] + mask_bytes || pos[n + 1] - pos[n] < mask_bytes) {
            bad("a leaf's data is not where the file's leaves are");
        }
    }
    const bool half = grid.saveFloatAsHalf();
    if (defer) { // checked: move_deferred_leaves decodes them
        auto d = std::make_shared<DeferredLeaves>();
        d->path = path;
        d->walk = w;
        d->half = half;
        *defer = std::move(d);
        return;
    }
    const PreadFile file(path);
    const int fd = file.fd;
    const void* background = &grid.tree().background();
    std::vector<char> bytes;
    std::vector<BufT> fresh;
    for (size_t start = 0; start < leaves.size(); start += kLoadBatchLeaves) {
        const size_t end = std::min(leaves.size(), start + kLoadBatchLeaves);
        bytes.resize(size_t(pos[end] - pos[start]));
        pread_all(fd, pos[start], bytes.size(), bytes.data(), path);
        fresh = std::vector<BufT>(end - start); // allocated here, not in the workers' arenas
        tbb::parallel_for(tbb::blocked_range<size_t>(start, end, 64), [&](const auto& r) {
            for (size_t i = r.begin(); i != r.end(); ++i) {
                BufT& buf = fresh[i - start];
                decode_record<LeafT>(bytes.data() + (pos[i] - pos[start]),
                                     size_t(pos[i + 1] - pos[i]), w, background, half,
                                     buf.data());
                leaves[i]->swap(buf); // `buf` now holds the file reference, freed with `fresh`
            }
        });
    }
}

/// move_leaves for a grid read with deferred decoding: the next `count` leaves (tree order,
/// all still in the file) are decoded straight from their records into the caller's buffers
/// (one pread per batch of kLoadBatchLeaves, leaves in parallel, each through a buffer on the
/// worker's stack): no OpenVDB leaf buffer is ever allocated. Each leaf's record must be the
/// walk's next one (load_delayed checked them in this order at the read). The moved leaves
/// are freed as in move_leaves.
template<typename GridT>
size_t move_deferred_leaves(GridT& grid, const DeferredLeaves& d, size_t count, int32_t* origins,
                            float* const* values, uint64_t* const* masks)
{
    using LeafT = typename GridT::TreeType::LeafNodeType;
    using BufT = typename LeafT::Buffer;
    using ValueT = typename GridT::ValueType;
    const std::vector<const LeafT*> leaves = leaves_to_move(grid, count, values, masks);
    if (leaves.empty()) return 0;
    const auto member = file_info_member(FileInfoTag<BufT>{});
    const std::vector<int64_t>& pos = d.walk.pos;
    auto record_of = [&](const LeafT* leaf) -> size_t {
        const typename BufT::FileInfo* info = leaf->buffer().*member;
        const int64_t at = info && leaf->buffer().isOutOfCore() ? int64_t(info->maskpos) : -1;
        auto it = std::lower_bound(pos.begin(), pos.end(), at);
        if (it == pos.end() || *it != at || it + 1 == pos.end()) {
            raise(NVDB_ERR_CORRUPT, -1, "VDB file '%s': grid '%s': a leaf is not where the "
                  "damaged-file walk found the file's leaves", d.path.c_str(),
                  grid.getName().c_str());
        }
        return size_t(it - pos.begin());
    };
    const size_t first = record_of(leaves.front());
    if (record_of(leaves.back()) != first + leaves.size() - 1) {
        raise(NVDB_ERR_CORRUPT, -1, "VDB file '%s': grid '%s': its leaves are not in the file's "
              "order", d.path.c_str(), grid.getName().c_str());
    }
    const PreadFile file(d.path.c_str());
    const int fd = file.fd;
    const void* background = &grid.tree().background();
    std::vector<char> bytes;
    for (size_t start = 0; start < leaves.size(); start += kLoadBatchLeaves) {
        const size_t end = std::min(leaves.size(), start + kLoadBatchLeaves);
        const int64_t lo = pos[first + start], hi = pos[first + end];
        bytes.resize(size_t(hi - lo));
        pread_all(fd, lo, bytes.size(), bytes.data(), d.path.c_str());
        tbb::parallel_for(tbb::blocked_range<size_t>(start, end, 64), [&](const auto& r) {
            ValueT tmp[LeafT::SIZE];
            for (size_t i = r.begin(); i != r.end(); ++i) {
                const size_t n = first + i;
                if ((leaves[i]->buffer().*member)->maskpos != pos[n]) {
                    raise(NVDB_ERR_CORRUPT, -1, "VDB file '%s': grid '%s': its leaves are not "
                          "in the file's order", d.path.c_str(), grid.getName().c_str());
                }
                decode_record<LeafT>(bytes.data() + (pos[n] - lo), size_t(pos[n + 1] - pos[n]),
                                     d.walk, background, d.half, tmp);
                const Coord o = leaves[i]->origin();
                for (int c = 0; c < 3; ++c) origins[3 * i + c] = o[c];
                leaf_out_values(*leaves[i], tmp, values[i], masks[i]);
            }
        });
    }
    free_moved_leaves(grid, leaves.size(), origins); // and their file references
    return leaves.size();
}

// --- parallel buffer writer ------------------------------------------------------------------

/// Leaves compressed per batch (a batch's compressed bytes are held until written, so this
/// bounds the writer's extra memory to a few MiB) and per task within a batch.
constexpr size_t kWriteBatchLeaves = 1024;
constexpr size_t kWriteTaskLeaves = 64;

/// A grid that writes its leaf buffers the way Grid::writeBuffers does (every leaf's
/// LeafNode::writeBuffers, in the tree's depth-first order, which is the leaf iterator's order)
/// but compresses a batch of leaves in parallel, each task into its own string stream, and
/// then copies the tasks' bytes to the file's stream in leaf order. The per-leaf bytes depend
/// only on the leaf and on the two stream settings LeafNode::writeBuffers reads
/// (io::getDataCompression and io::getGridBackgroundValuePtr, both copied), so the file is byte
/// for byte the serial writer's. Shim-private: it keeps Grid<TreeT>'s type name, so readers
/// see the normal grid type.
template<typename TreeT>
class ParallelWriteGrid final : public openvdb::Grid<TreeT>
{
public:
    using Base = openvdb::Grid<TreeT>;
    /// A shallow copy of `grid` (shares its tree and transform, owns its metadata).
    explicit ParallelWriteGrid(Base& grid) : Base(grid, openvdb::ShallowCopy()) {}

    void writeBuffers(std::ostream& os) const override
    {
        using LeafT = typename TreeT::LeafNodeType;
        std::vector<const LeafT*> leaves;
        leaves.reserve(this->tree().leafCount());
        for (auto it = this->tree().cbeginLeaf(); it; ++it) leaves.push_back(it.getLeaf());
        const uint32_t compression = openvdb::io::getDataCompression(os);
        const void* background = openvdb::io::getGridBackgroundValuePtr(os);
        const bool half = this->saveFloatAsHalf();
        std::vector<std::string> parts;
        for (size_t start = 0; start < leaves.size(); start += kWriteBatchLeaves) {
            const size_t end = std::min(leaves.size(), start + kWriteBatchLeaves);
            const size_t tasks = (end - start + kWriteTaskLeaves - 1) / kWriteTaskLeaves;
            parts.assign(tasks, std::string());
            tbb::parallel_for(tbb::blocked_range<size_t>(0, tasks, 1), [&](const auto& r) {
                for (size_t t = r.begin(); t != r.end(); ++t) {
                    std::ostringstream part(std::ios_base::binary);
                    openvdb::io::setDataCompression(part, compression);
                    openvdb::io::setGridBackgroundValuePtr(part, background);
                    const size_t lo = start + t * kWriteTaskLeaves;
                    const size_t hi = std::min(end, lo + kWriteTaskLeaves);
                    for (size_t i = lo; i < hi; ++i) leaves[i]->writeBuffers(part, half);
                    parts[t] = part.str();
                }
            });
            for (const std::string& p : parts) os.write(p.data(), std::streamsize(p.size()));
        }
    }
};

/// The grid nvdb_file_write hands to io::File::write: a shallow copy, of the parallel writer's
/// type for the plain-valued standard trees (unless this thread asked for the reference
/// writer), else Grid::copyGrid's (bool, mask and point grids keep OpenVDB's writer).
/// `out` = a ParallelWriteGrid sharing `grid`'s tree, when `grid` is a Grid<TreeT>.
template<typename TreeT>
bool parallel_writer_of(const GridBase::Ptr& grid, GridBase::Ptr& out)
{
    auto g = GridBase::grid<openvdb::Grid<TreeT>>(grid);
    if (g) out = std::make_shared<ParallelWriteGrid<TreeT>>(*g);
    return bool(g);
}

openvdb::GridBase::Ptr writable_copy(const openvdb::GridBase::Ptr& grid)
{
    using namespace openvdb;
    GridBase::Ptr out;
    if (!t_reference_writer &&
        (parallel_writer_of<FloatTree>(grid, out) || parallel_writer_of<DoubleTree>(grid, out) ||
         parallel_writer_of<Int32Tree>(grid, out) || parallel_writer_of<Int64Tree>(grid, out) ||
         parallel_writer_of<Vec3STree>(grid, out) || parallel_writer_of<Vec3DTree>(grid, out) ||
         parallel_writer_of<Vec3ITree>(grid, out))) {
        return out;
    }
    return grid->copyGrid();
}

openvdb::FloatGrid::ConstPtr level_set_of(const nvdb_grid& h)
{
    openvdb::FloatGrid::ConstPtr g = GridBase::constGrid<openvdb::FloatGrid>(h.grid);
    if (!g) {
        raise(NVDB_ERR_UNSUPPORTED_TYPE, -1,
              "grid '%s' has value type '%s' (level-set operations need float)", h.name.c_str(),
              h.value_type.c_str());
    }
    if (g->getGridClass() != openvdb::GRID_LEVEL_SET) {
        raise(NVDB_ERR_INVALID_ARGUMENT, -1, "invalid argument: grid '%s' is not a level set",
              h.name.c_str());
    }
    return g;
}

/// Make `grid` a narrow band of half width `background` (world units): active voxels at or
/// beyond +-background become inactive +-background, inactive values are set to +-background
/// by sign and the tree is pruned. Needed when CSG operands have different backgrounds: OpenVDB's
/// CSG keeps the first operand's background and the wider operand's active values.
void narrow_band(openvdb::FloatGrid& grid, float background)
{
    for (auto leaf = grid.tree().beginLeaf(); leaf; ++leaf) {
        for (auto it = leaf->beginValueOn(); it; ++it) {
            const float v = *it;
            if (v >= background) {
                leaf->setValueOff(it.pos(), background);
            } else if (v <= -background) {
                leaf->setValueOff(it.pos(), -background);
            }
        }
    }
    openvdb::tools::changeLevelSetBackground(grid.tree(), background);
    openvdb::tools::pruneLevelSet(grid.tree());
}

/// A copy of level set `in` (name, metadata, world-unit background) on transform `target`,
/// through tools::resampleToMatch (which rebuilds level sets with tools::levelSetRebuild, a
/// half width of background / target voxel size).
openvdb::FloatGrid::Ptr resample_onto(const openvdb::FloatGrid& in,
                                      const openvdb::math::Transform& target)
{
    openvdb::FloatGrid::Ptr out = in.copyWithNewTree();
    out->setTransform(target.copy());
    out->setGridClass(openvdb::GRID_LEVEL_SET);
    openvdb::tools::resampleToMatch<openvdb::tools::BoxSampler>(in, *out);
    return out;
}

} // namespace

// nimbus_points.cpp — OpenVDB point grids and point rasterizers behind the C API of
// nimbus_points.h. Its own translation unit (the points headers are heavy), with its own guard:
// every entry point catches every exception into an nvdb_status.

#include "nimbus_points.h"

#include <openvdb/openvdb.h>
#include <openvdb/points/PointConversion.h>
#include <openvdb/points/PointDataGrid.h>
#include <openvdb/points/PointRasterizeFrustum.h>
#include <openvdb/points/PointRasterizeTrilinear.h>
#include <openvdb/tools/ParticlesToLevelSet.h>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <exception>
#include <memory>
#include <new>
#include <string>
#include <vector>

namespace {

struct PFailure {
    nvdb_code code;
    std::string message;
};

void set_status(nvdb_status* st, nvdb_code code, const std::string& msg) noexcept
{
    if (!st) return;
    st->code = code;
    st->detail = -1;
    std::snprintf(st->message, sizeof st->message, "%s", msg.c_str());
}

template<typename Body>
int pguard(nvdb_status* st, const char* what, const char* path, Body&& body) noexcept
{
    try {
        openvdb::initialize();
        body();
        set_status(st, NVDB_OK, "");
        return NVDB_OK;
    } catch (const PFailure& f) {
        set_status(st, f.code, std::string(what) + " " + path + ": " + f.message);
        return f.code;
    } catch (const openvdb::IoError& e) {
        set_status(st, NVDB_ERR_CORRUPT, std::string(what) + " " + path + ": " + e.what());
        return NVDB_ERR_CORRUPT;
    } catch (const openvdb::Exception& e) {
        set_status(st, NVDB_ERR_OPENVDB, std::string(what) + " " + path + ": " + e.what());
        return NVDB_ERR_OPENVDB;
    } catch (const std::bad_alloc&) {
        set_status(st, NVDB_ERR_STD, std::string(what) + " " + path + ": out of memory");
        return NVDB_ERR_STD;
    } catch (const std::exception& e) {
        set_status(st, NVDB_ERR_STD, std::string(what) + " " + path + ": " + e.what());
        return NVDB_ERR_STD;
    } catch (...) {
        set_status(st, NVDB_ERR_UNKNOWN, std::string(what) + " " + path + ": unknown exception");
        return NVDB_ERR_UNKNOWN;
    }
}

[[noreturn]] void fail(nvdb_code code, const std::string& msg) { throw PFailure{code, msg}; }

/// Positions wrapper for points::createPointDataGrid.
struct Positions {
    using value_type = openvdb::Vec3R;
    using PosType = openvdb::Vec3R;
    const double* p;
    size_t n;
    size_t size() const { return n; }
    void getPos(size_t i, openvdb::Vec3R& xyz) const { xyz = openvdb::Vec3R(p[3 * i], p[3 * i + 1], p[3 * i + 2]); }
};

/// Spheres for tools::ParticlesToLevelSet.
struct Spheres {
    using PosType = openvdb::Vec3R;
    const double* p;
    const double* r;
    size_t n;
    size_t size() const { return n; }
    void getPos(size_t i, openvdb::Vec3R& xyz) const { xyz = openvdb::Vec3R(p[3 * i], p[3 * i + 1], p[3 * i + 2]); }
    void getPosRad(size_t i, openvdb::Vec3R& xyz, openvdb::Real& rad) const { getPos(i, xyz); rad = r[i]; }
};

/// One attribute value per point, for points::populateAttribute.
template<typename T>
struct Values {
    using value_type = T;
    const float* v;
    size_t n;
    size_t size() const { return n; }
    /// Value of point `i` (OpenVDB asks with a stride index, 0 for scalar attributes).
    void get(T& out, size_t i, openvdb::Index = 0) const { out = read(i); }
    T read(size_t i) const;
};
template<> float Values<float>::read(size_t i) const { return v[i]; }
template<> openvdb::Vec3f Values<openvdb::Vec3f>::read(size_t i) const { return openvdb::Vec3f(v[3 * i], v[3 * i + 1], v[3 * i + 2]); }

openvdb::points::PointDataGrid::Ptr read_point_grid(const char* path, const char* grid)
{
    openvdb::io::File file(path);
    file.open(false);
    if (!file.hasGrid(grid)) fail(NVDB_ERR_NO_SUCH_GRID, std::string("no grid '") + grid + "'");
    auto base = file.readGrid(grid);
    file.close();
    auto pg = openvdb::gridPtrCast<openvdb::points::PointDataGrid>(base);
    if (!pg) fail(NVDB_ERR_UNSUPPORTED_TYPE, std::string("grid '") + grid + "' is not a point grid");
    return pg;
}

void write_grid(const char* path, openvdb::GridBase::Ptr g)
{
    openvdb::GridPtrVec v{g};
    openvdb::io::File out(path);
    out.write(v);
    out.close();
}

/// A PointDataGrid of `n` points (world positions `p`, triples) in a linear transform of
/// `voxel_size`, with the optional float attributes (`v` holds triples).
openvdb::points::PointDataGrid::Ptr build_point_grid(const double* p, size_t n, double voxel_size, const float* density,
                                                     const float* v, const float* pscale, int codec = 0, bool compact = false)
{
    using namespace openvdb::points;
    auto xf = openvdb::math::Transform::createLinearTransform(voxel_size);
    Positions pos{p, n};
    auto index = openvdb::tools::createPointIndexGrid<openvdb::tools::PointIndexGrid>(pos, *xf);
    PointDataGrid::Ptr pg;
    switch (codec) {
    case 0: pg = createPointDataGrid<NullCodec, PointDataGrid>(*index, pos, *xf); break;
    case 1: pg = createPointDataGrid<TruncateCodec, PointDataGrid>(*index, pos, *xf); break;
    case 2: pg = createPointDataGrid<FixedPointCodec<false, PositionRange>, PointDataGrid>(*index, pos, *xf); break;
    case 3: pg = createPointDataGrid<FixedPointCodec<true, PositionRange>, PointDataGrid>(*index, pos, *xf); break;
    default: fail(NVDB_ERR_INVALID_ARGUMENT, "position codec must be 0 to 3");
    }
    auto& tree = pg->tree();
    if (density) {
        appendAttribute<float>(tree, "density");
        populateAttribute<PointDataTree, openvdb::tools::PointIndexTree, Values<float>>(tree, index->tree(), "density", Values<float>{density, n});
    }
    if (v) {
        appendAttribute<openvdb::Vec3f>(tree, "v");
        populateAttribute<PointDataTree, openvdb::tools::PointIndexTree, Values<openvdb::Vec3f>>(tree, index->tree(), "v", Values<openvdb::Vec3f>{v, n});
    }
    if (pscale) {
        appendAttribute<float>(tree, "pscale");
        populateAttribute<PointDataTree, openvdb::tools::PointIndexTree, Values<float>>(tree, index->tree(), "pscale", Values<float>{pscale, n});
    }
    if (compact) compactAttributes(tree);
    return pg;
}

/// One timed rasterization (the modes of nvdbp_time_rasterize).
openvdb::FloatGrid::Ptr rasterize_mode(openvdb::points::PointDataGrid::Ptr pg, const char* attr, int mode, float fps)
{
    using namespace openvdb::points;
    if (mode == 0) return openvdb::FloatGrid::create(rasterizeTrilinear<false, float>(pg->tree(), attr));
    PointDataGrid::ConstPtr cg = pg;
    FrustumRasterizerSettings settings(pg->transform());
    settings.useRadius = mode == 2;
    settings.velocityMotionBlur = mode == 3;
    settings.framesPerSecond = fps;
    settings.motionSamples = 2;
    settings.threaded = true;
    settings.camera.setShutter(0.0f, 1.0f);
    FrustumRasterizer<PointDataGrid> raster(settings);
    raster.addPoints(cg);
    return raster.rasterizeDensity(attr, RasterMode::ACCUMULATE);
}

double active_sum(const openvdb::FloatGrid& g)
{
    double s = 0.0;
    for (auto it = g.cbeginValueOn(); it; ++it) s += double(*it) * double(it.getVoxelCount());
    return s;
}

/// Points in the active voxels of `leaf` (the ones the copy visits).
uint64_t active_points(const openvdb::points::PointDataTree::LeafNodeType& leaf)
{
    uint64_t c = 0;
    openvdb::Index start = 0;
    for (openvdb::Index o = 0; o < openvdb::points::PointDataTree::LeafNodeType::SIZE; ++o) {
        const openvdb::Index end = leaf.getValue(o);
        if (leaf.isValueOn(o)) c += end - start;
        start = end;
    }
    return c;
}

/// Attribute `name` of a leaf, checked to hold `Vec3f` (`vec`) or `float`; the message names it.
const openvdb::points::AttributeArray& attribute(const openvdb::points::AttributeSet& set, const char* name, bool vec)
{
    const size_t i = set.descriptor().find(name);
    if (i == openvdb::points::AttributeSet::INVALID_POS) fail(NVDB_ERR_INVALID_ARGUMENT, std::string("attribute '") + name + "' is missing in a leaf");
    const openvdb::points::AttributeArray* a = set.getConst(i);
    const openvdb::Name want = vec ? openvdb::typeNameAsString<openvdb::Vec3f>() : openvdb::typeNameAsString<float>();
    if (a->valueType() != want || a->stride() != 1)
        fail(NVDB_ERR_UNSUPPORTED_TYPE, std::string("attribute '") + name + "' holds " + a->valueType() + " (stride " +
             std::to_string(a->stride()) + "), not " + want + " (stride 1)");
    return *a;
}

/// Call `body(get)` with `get(i)` the value of point `i` of `a`: a direct, inlined decode for the
/// codecs OpenVDB's tools write, else through an `AttributeHandle`.
template<typename T, typename Body>
void for_each_value(const openvdb::points::AttributeArray& a, Body&& body)
{
    using namespace openvdb::points;
    auto typed = [&](auto codec) -> bool {
        using Arr = TypedAttributeArray<T, decltype(codec)>;
        if (!a.isType<Arr>()) return false;
        const Arr& t = static_cast<const Arr&>(a);
        if (t.isOutOfCore()) {
            body([&t](openvdb::Index i) { return t.getUnsafe(i); });
            return true;
        }
        // The decode of getUnsafe, inlined here (getUnsafe is out of line: a call per value).
        using Codec = decltype(codec);
        const typename Arr::StorageType* raw = t.constData();
        if (t.isUniform()) {
            T v;
            Codec::decode(raw[0], v);
            body([v](openvdb::Index) { return v; });
        } else {
            body([raw](openvdb::Index i) {
                T v;
                Codec::decode(raw[i], v);
                return v;
            });
        }
        return true;
    };
    if (typed(NullCodec()) || typed(TruncateCodec()) || typed(FixedPointCodec<false, PositionRange>()) ||
        typed(FixedPointCodec<true, PositionRange>()) || typed(FixedPointCodec<false, UnitRange>()) ||
        typed(FixedPointCodec<true, UnitRange>()))
        return;
    AttributeHandle<T> h(a);
    body([&h](openvdb::Index i) { return h.get(i); });
}

inline void store(float* out, uint64_t k, float x) { out[k] = x; }
inline void store(float* out, uint64_t k, const openvdb::Vec3f& x) { out[3 * k] = x.x(); out[3 * k + 1] = x.y(); out[3 * k + 2] = x.z(); }
inline void store(double* out, uint64_t k, float x) { out[k] = double(x); }
inline void store(double* out, uint64_t k, const openvdb::Vec3f& x) { out[3 * k] = x.x(); out[3 * k + 1] = x.y(); out[3 * k + 2] = x.z(); }

/// Index to world of a transform: without a virtual call per point where the map is a scale (+
/// translate), with the same arithmetic as that map's applyMap; `uniform` when the scale is the
/// same on every axis (then `scale.x()` is the voxel size and `shift` the translation).
struct IndexToWorld {
    const openvdb::math::Transform* xf;
    openvdb::Vec3d scale{1.0}, shift{0.0};
    bool linear = false, translate = false, uniform = false;

    explicit IndexToWorld(const openvdb::math::Transform& t) : xf(&t)
    {
        auto base = t.baseMap();
        if (auto m = std::dynamic_pointer_cast<const openvdb::math::ScaleTranslateMap>(base)) {
            scale = m->getScale(); shift = m->getTranslation(); linear = true;
        } else if (auto m = std::dynamic_pointer_cast<const openvdb::math::ScaleMap>(base)) {
            scale = m->getScale(); linear = true;
        }
        translate = shift != openvdb::Vec3d(0.0);
        uniform = linear && scale.x() == scale.y() && scale.x() == scale.z();
    }
    openvdb::Vec3d operator()(const openvdb::Vec3d& ip) const
    {
        if (!linear) return xf->indexToWorld(ip);
        if (translate) return openvdb::Vec3d(ip.x() * scale.x() + shift.x(), ip.y() * scale.y() + shift.y(), ip.z() * scale.z() + shift.z());
        return openvdb::Vec3d(ip.x() * scale.x(), ip.y() * scale.y(), ip.z() * scale.z());
    }
};

} // namespace

/// A point grid read once, with its leaves and each leaf's first point (prefix sums).
struct nvdbp_points {
    std::string path;
    openvdb::points::PointDataGrid::Ptr grid;
    std::vector<const openvdb::points::PointDataTree::LeafNodeType*> leaves;
    std::vector<uint64_t> first;
    /// Arrays nvdbp_points_leaves decoded (three per leaf: P, density, v; empty when read in place).
    std::vector<std::vector<float>> decoded;
};

namespace {

/// Copy every point of `pts` (positions to world, in double) and the wanted attributes, widened
/// or kept as `T`, in leaf order; both copy entry points are this one loop.
template <typename T>
int copy_points(const nvdbp_points* pts, double* p, T* density, T* v, T* pscale, T* cd, nvdb_status* status) noexcept
{
    return pguard(status, "cannot read points", pts ? pts->path.c_str() : "", [&] {
        if (!pts || !p) fail(NVDB_ERR_INVALID_ARGUMENT, "null argument");
        using namespace openvdb::points;
        const IndexToWorld to_world(pts->grid->transform());
        struct Want { const char* name; T* out; bool vec; };
        const Want wants[4] = {{"density", density, false}, {"v", v, true}, {"pscale", pscale, false}, {"Cd", cd, true}};
        const size_t nl = pts->leaves.size();
        tbb::parallel_for(tbb::blocked_range<size_t>(0, nl, 16), [&](const tbb::blocked_range<size_t>& r) {
            for (size_t li = r.begin(); li != r.end(); ++li) {
                const PointDataTree::LeafNodeType& leaf = *pts->leaves[li];
                const auto& set = leaf.attributeSet();
                const uint64_t k0 = pts->first[li];
                // Every point of the leaf lies in an active voxel (nvdbp_open_points checks it), so
                // its points are 0 .. count in voxel order and point i goes to k0 + i.
                const openvdb::Index count = openvdb::Index(pts->first[li + 1] - k0);
                // Every array must hold the leaf's points (a damaged file may say otherwise).
                auto sized = [&](const AttributeArray& a, const char* name) -> const AttributeArray& {
                    if (a.size() < count || leaf.getValue(PointDataTree::LeafNodeType::SIZE - 1) > count)
                        fail(NVDB_ERR_CORRUPT, std::string("attribute '") + name + "' of a leaf holds " + std::to_string(a.size()) +
                             " values for " + std::to_string(count) + " points");
                    return a;
                };
                openvdb::Index written = 0;
                for_each_value<openvdb::Vec3f>(sized(attribute(set, "P", true), "P"), [&](auto&& get) {
                    openvdb::Index start = 0;
                    for (openvdb::Index o = 0; o < PointDataTree::LeafNodeType::SIZE && start < count; ++o) {
                        const openvdb::Index end = leaf.getValue(o);
                        if (end <= start) continue;
                        const openvdb::Vec3d ijk = leaf.offsetToGlobalCoord(o).asVec3d();
                        for (openvdb::Index i = start; i < end; ++i) {
                            const openvdb::Vec3f lp = get(i);
                            const openvdb::Vec3d w = to_world(openvdb::Vec3d(double(lp.x()) + ijk.x(), double(lp.y()) + ijk.y(), double(lp.z()) + ijk.z()));
                            const uint64_t k = k0 + i;
                            p[3 * k] = w.x(); p[3 * k + 1] = w.y(); p[3 * k + 2] = w.z();
                        }
                        written += end - start;
                        start = end;
                    }
                });
                // Offsets that do not rise to the leaf's count would leave positions unwritten.
                if (written != count) fail(NVDB_ERR_CORRUPT, "a leaf's voxel offsets do not cover its points");
                for (const Want& want : wants) {
                    if (!want.out) continue;
                    const AttributeArray& a = sized(attribute(set, want.name, want.vec), want.name);
                    auto copy = [&](auto&& get) {
                        for (openvdb::Index i = 0; i < count; ++i) store(want.out, k0 + i, get(i));
                    };
                    if (want.vec) for_each_value<openvdb::Vec3f>(a, copy);
                    else for_each_value<float>(a, copy);
                }
            }
        });
    });
}

} // namespace

extern "C" {

int nvdbp_write_points(const char* path, const char* grid, const double* p, size_t n, double voxel_size,
                       const float* density, const float* v, const float* pscale, nvdb_status* status) noexcept
{
    return nvdbp_write_points_codec(path, grid, p, n, voxel_size, density, v, pscale, 0, 0, status);
}

int nvdbp_write_points_codec(const char* path, const char* grid, const double* p, size_t n, double voxel_size,
                             const float* density, const float* v, const float* pscale, int codec, int compact,
                             nvdb_status* status) noexcept
{
    return pguard(status, "cannot write points", path ? path : "", [&] {
        if (!path || !grid || (!p && n)) fail(NVDB_ERR_INVALID_ARGUMENT, "null argument");
        if (!(voxel_size > 0.0)) fail(NVDB_ERR_INVALID_ARGUMENT, "voxel size must be positive");
        auto pg = build_point_grid(p, n, voxel_size, density, v, pscale, codec, compact != 0);
        pg->setName(grid);
        write_grid(path, pg);
    });
}

int nvdbp_open_points(const char* path, const char* grid, nvdbp_points** out, uint64_t* n, uint32_t* has,
                      nvdb_status* status) noexcept
{
    return pguard(status, "cannot read points", path ? path : "", [&] {
        if (!path || !grid || !out || !n || !has) fail(NVDB_ERR_INVALID_ARGUMENT, "null argument");
        *out = nullptr;
        auto h = std::make_unique<nvdbp_points>();
        h->path = path;
        h->grid = read_point_grid(path, grid);
        const auto& tree = h->grid->tree();
        tree.getNodes(h->leaves);
        const size_t nl = h->leaves.size();
        h->first.assign(nl + 1, 0);
        // Points per leaf in its active voxels (what the copy visits), then the prefix sum.
        tbb::parallel_for(tbb::blocked_range<size_t>(0, nl, 64), [&](const tbb::blocked_range<size_t>& r) {
            for (size_t i = r.begin(); i != r.end(); ++i) h->first[i + 1] = active_points(*h->leaves[i]);
        });
        for (size_t i = 0; i < nl; ++i) h->first[i + 1] += h->first[i];
        const uint64_t total = openvdb::points::pointCount(tree);
        if (h->first[nl] != total)
            fail(NVDB_ERR_INVALID_ARGUMENT, "grid '" + std::string(grid) + "' has " + std::to_string(total - h->first[nl]) +
                 " points in inactive voxels (activate them, or drop them)");
        uint32_t bits = 0;
        if (nl) {
            const auto& d = h->leaves[0]->attributeSet().descriptor();
            if (d.find("P") == openvdb::points::AttributeSet::INVALID_POS) fail(NVDB_ERR_INVALID_ARGUMENT, "no attribute 'P'");
            const char* names[4] = {"density", "v", "pscale", "Cd"};
            for (int b = 0; b < 4; ++b)
                if (d.find(names[b]) != openvdb::points::AttributeSet::INVALID_POS) bits |= 1u << b;
        }
        *n = total;
        *has = bits;
        *out = h.release();
    });
}

int nvdbp_copy_points(const nvdbp_points* pts, double* p, float* density, float* v, float* pscale, float* cd,
                      nvdb_status* status) noexcept
{
    return copy_points<float>(pts, p, density, v, pscale, cd, status);
}

int nvdbp_points_leaves(nvdbp_points* pts, uint32_t want, nvdbp_leaf* out, uint64_t n_leaves, uint64_t* decoded,
                        nvdb_status* status) noexcept
{
    return pguard(status, "cannot read points", pts ? pts->path.c_str() : "", [&] {
        if (!pts || !out || !decoded) fail(NVDB_ERR_INVALID_ARGUMENT, "null argument");
        using namespace openvdb::points;
        using Leaf = PointDataTree::LeafNodeType;
        static_assert(sizeof(Leaf::ValueType) == sizeof(uint32_t), "point offsets are 32-bit");
        const size_t nl = pts->leaves.size();
        if (n_leaves != nl) fail(NVDB_ERR_INVALID_ARGUMENT, "the leaf table has " + std::to_string(n_leaves) + " entries for " + std::to_string(nl) + " leaves");
        pts->decoded.assign(3 * nl, std::vector<float>());
        std::atomic<uint64_t> copies[3] = {{0}, {0}, {0}};
        tbb::parallel_for(tbb::blocked_range<size_t>(0, nl, 16), [&](const tbb::blocked_range<size_t>& r) {
            for (size_t li = r.begin(); li != r.end(); ++li) {
                const Leaf& leaf = *pts->leaves[li];
                const uint64_t count = pts->first[li + 1] - pts->first[li];
                // SAFETY of the cast: PointDataIndex32 is a struct of one uint32 (asserted above).
                const uint32_t* offsets = reinterpret_cast<const uint32_t*>(leaf.buffer().data());
                const openvdb::Coord o = leaf.origin();
                // The leaf's origin for messages (built only on an error).
                auto at = [&o] { return "(" + std::to_string(o.x()) + ", " + std::to_string(o.y()) + ", " + std::to_string(o.z()) + ")"; };
                uint32_t prev = 0;
                for (openvdb::Index k = 0; k < Leaf::SIZE; ++k) {
                    if (offsets[k] < prev) fail(NVDB_ERR_CORRUPT, "the leaf at " + at() + " has decreasing point offsets");
                    prev = offsets[k];
                }
                if (prev != count) fail(NVDB_ERR_CORRUPT, "the leaf at " + at() + " indexes " + std::to_string(prev) + " points, its active voxels hold " + std::to_string(count));
                // The array of attribute `name` in place when stored raw, else decoded into slot `s`.
                auto view = [&](const char* name, bool vec, int s) -> const float* {
                    const AttributeArray& a = attribute(leaf.attributeSet(), name, vec);
                    if (a.size() < count)
                        fail(NVDB_ERR_CORRUPT, std::string("attribute '") + name + "' of the leaf at " + at() + " holds " +
                             std::to_string(a.size()) + " values for " + std::to_string(count) + " points");
                    auto raw = [&](auto tag) -> const float* {
                        using Arr = TypedAttributeArray<decltype(tag), NullCodec>;
                        if (!a.isType<Arr>()) return nullptr;
                        const Arr& t = static_cast<const Arr&>(a);
                        if (t.isUniform() || t.isOutOfCore()) return nullptr;
                        return reinterpret_cast<const float*>(t.constData());
                    };
                    const float* in_place = vec ? raw(openvdb::Vec3f()) : raw(float());
                    if (in_place) return in_place;
                    std::vector<float>& buf = pts->decoded[3 * li + s];
                    buf.resize((vec ? 3 : 1) * count);
                    if (vec) for_each_value<openvdb::Vec3f>(a, [&](auto&& get) { for (uint64_t i = 0; i < count; ++i) store(buf.data(), i, get(openvdb::Index(i))); });
                    else for_each_value<float>(a, [&](auto&& get) { for (uint64_t i = 0; i < count; ++i) store(buf.data(), i, get(openvdb::Index(i))); });
                    copies[s].fetch_add(1, std::memory_order_relaxed);
                    return buf.data();
                };
                const auto& d = leaf.attributeSet().descriptor();
                auto has = [&](const char* name) { return d.find(name) != AttributeSet::INVALID_POS; };
                nvdbp_leaf& e = out[li];
                e.origin[0] = o.x(); e.origin[1] = o.y(); e.origin[2] = o.z();
                e.count = uint32_t(count);
                e.offsets = offsets;
                e.p = view("P", true, 0);
                e.density = (want & 1) && has("density") ? view("density", false, 1) : nullptr;
                e.v = (want & 2) && has("v") ? view("v", true, 2) : nullptr;
            }
        });
        for (int s = 0; s < 3; ++s) decoded[s] = copies[s].load();
    });
}

void nvdbp_close_points(nvdbp_points* pts) noexcept { delete pts; }

int nvdbp_copy_points_f64(const nvdbp_points* pts, double* p, double* density, double* v, double* pscale, double* cd,
                          nvdb_status* status) noexcept
{
    return copy_points<double>(pts, p, density, v, pscale, cd, status);
}

int nvdbp_points_layout(const nvdbp_points* pts, uint64_t* leaves, int32_t* origins, uint64_t* first, int* uniform,
                        double* voxel_size, double* translation, nvdb_status* status) noexcept
{
    return pguard(status, "cannot read points", pts ? pts->path.c_str() : "", [&] {
        if (!pts || !leaves || !uniform || !voxel_size || !translation) fail(NVDB_ERR_INVALID_ARGUMENT, "null argument");
        const size_t nl = pts->leaves.size();
        *leaves = nl;
        const IndexToWorld to_world(pts->grid->transform());
        *uniform = to_world.uniform ? 1 : 0;
        *voxel_size = to_world.scale.x();
        for (int k = 0; k < 3; ++k) translation[k] = to_world.shift[k];
        if (origins && first) {
            for (size_t i = 0; i < nl; ++i) {
                const openvdb::Coord c = pts->leaves[i]->origin();
                origins[3 * i] = c.x(); origins[3 * i + 1] = c.y(); origins[3 * i + 2] = c.z();
            }
            std::memcpy(first, pts->first.data(), (nl + 1) * sizeof(uint64_t));
        }
    });
}


int nvdbp_rasterize_trilinear(const char* in_path, const char* grid, const char* attr, const char* out_path,
                              const char* out_grid, nvdb_status* status) noexcept
{
    return pguard(status, "rasterizeTrilinear", in_path ? in_path : "", [&] {
        if (!in_path || !grid || !attr || !out_path || !out_grid) fail(NVDB_ERR_INVALID_ARGUMENT, "null argument");
        auto pg = read_point_grid(in_path, grid);
        auto tree = openvdb::points::rasterizeTrilinear<false, float>(pg->tree(), attr);
        auto out = openvdb::FloatGrid::create(tree);
        out->setTransform(pg->transform().copy());
        out->setName(out_grid);
        write_grid(out_path, out);
    });
}

int nvdbp_frustum_accumulate(const char* in_path, const char* grid, const char* attr, int use_radius,
                             int motion_blur, float fps, float shutter_start, float shutter_end, int samples,
                             const char* out_path, const char* out_grid, nvdb_status* status) noexcept
{
    return pguard(status, "FrustumRasterizer", in_path ? in_path : "", [&] {
        if (!in_path || !grid || !attr || !out_path || !out_grid) fail(NVDB_ERR_INVALID_ARGUMENT, "null argument");
        using namespace openvdb::points;
        auto pg = read_point_grid(in_path, grid);
        FrustumRasterizerSettings settings(pg->transform());
        settings.useRadius = use_radius != 0;
        settings.velocityMotionBlur = motion_blur != 0;
        settings.framesPerSecond = fps;
        settings.motionSamples = samples;
        settings.threaded = true;
        settings.camera.setShutter(shutter_start, shutter_end);
        FrustumRasterizer<PointDataGrid> raster(settings);
        PointDataGrid::ConstPtr cg = pg;
        raster.addPoints(cg);
        openvdb::FloatGrid::Ptr out = std::strlen(attr) == 0
            ? raster.rasterizeUniformDensity(RasterMode::ACCUMULATE)
            : raster.rasterizeDensity(attr, RasterMode::ACCUMULATE);
        out->setName(out_grid);
        write_grid(out_path, out);
    });
}

int nvdbp_particles_to_level_set(const double* p, const double* r, size_t n, double voxel_size, double half_width,
                                 const char* out_path, const char* out_grid, nvdb_status* status) noexcept
{
    return pguard(status, "ParticlesToLevelSet", out_path ? out_path : "", [&] {
        if (!out_path || !out_grid || ((!p || !r) && n)) fail(NVDB_ERR_INVALID_ARGUMENT, "null argument");
        if (!(voxel_size > 0.0)) fail(NVDB_ERR_INVALID_ARGUMENT, "voxel size must be positive");
        if (!(half_width >= 1.0)) fail(NVDB_ERR_INVALID_ARGUMENT, "half width must be at least 1 voxel");
        auto grid = openvdb::createLevelSet<openvdb::FloatGrid>(voxel_size, half_width);
        openvdb::tools::ParticlesToLevelSet<openvdb::FloatGrid> raster(*grid);
        raster.setRmin(0.0);
        Spheres sp{p, r, n};
        raster.rasterizeSpheres(sp);
        raster.finalize(false);
        grid->setName(out_grid);
        write_grid(out_path, grid);
    });
}

int nvdbp_time_rasterize(const char* in_path, const char* grid, const char* attr, int mode, float fps,
                         double* read_seconds, double* seconds, double* sum, nvdb_status* status) noexcept
{
    return pguard(status, "time rasterize", in_path ? in_path : "", [&] {
        if (!in_path || !grid || !attr || !read_seconds || !seconds || !sum) fail(NVDB_ERR_INVALID_ARGUMENT, "null argument");
        if (mode < 0 || mode > 3) fail(NVDB_ERR_INVALID_ARGUMENT, "mode must be 0 to 3");
        const auto t_read = std::chrono::steady_clock::now();
        auto pg = read_point_grid(in_path, grid);
        const auto t0 = std::chrono::steady_clock::now();
        auto out = rasterize_mode(pg, attr, mode, fps);
        const auto t1 = std::chrono::steady_clock::now();
        *read_seconds = std::chrono::duration<double>(t0 - t_read).count();
        *seconds = std::chrono::duration<double>(t1 - t0).count();
        *sum = active_sum(*out);
    });
}

int nvdbp_time_build_rasterize(const double* p, size_t n, double voxel_size, const float* density, const float* v,
                               const float* pscale, const char* attr, int mode, float fps, double* build_seconds,
                               double* raster_seconds, double* sum, nvdb_status* status) noexcept
{
    return pguard(status, "time build + rasterize", attr ? attr : "", [&] {
        if ((!p && n) || !attr || !build_seconds || !raster_seconds || !sum) fail(NVDB_ERR_INVALID_ARGUMENT, "null argument");
        if (mode < 0 || mode > 3) fail(NVDB_ERR_INVALID_ARGUMENT, "mode must be 0 to 3");
        if (!(voxel_size > 0.0)) fail(NVDB_ERR_INVALID_ARGUMENT, "voxel size must be positive");
        const auto t0 = std::chrono::steady_clock::now();
        auto pg = build_point_grid(p, n, voxel_size, density, v, pscale);
        const auto t1 = std::chrono::steady_clock::now();
        auto out = rasterize_mode(pg, attr, mode, fps);
        const auto t2 = std::chrono::steady_clock::now();
        *build_seconds = std::chrono::duration<double>(t1 - t0).count();
        *raster_seconds = std::chrono::duration<double>(t2 - t1).count();
        *sum = active_sum(*out);
    });
}

} // extern "C"

extern "C" {

int nvdbp_frustum_accumulate_into(const char* in_path, const char* grid, const char* attr,
                                  const nvdb_transform* frustum, int scale_by_voxel_volume, int clip_to_frustum,
                                  int motion_blur, float fps, float shutter_start, float shutter_end, int samples,
                                  const char* out_path, const char* out_grid, nvdb_status* status) noexcept
{
    return pguard(status, "FrustumRasterizer", in_path ? in_path : "", [&] {
        if (!in_path || !grid || !attr || !frustum || !out_path || !out_grid) fail(NVDB_ERR_INVALID_ARGUMENT, "null argument");
        if (frustum->kind != NVDB_MAP_FRUSTUM) fail(NVDB_ERR_INVALID_ARGUMENT, "the target transform is not a frustum");
        if (motion_blur && (!(fps > 0.0f) || samples < 2 || !(shutter_end >= shutter_start)))
            fail(NVDB_ERR_INVALID_ARGUMENT, "motion blur needs fps > 0, samples >= 2 and shutter_end >= shutter_start");
        using namespace openvdb;
        using namespace openvdb::points;
        Mat4d m;
        for (int r = 0; r < 4; ++r)
            for (int c = 0; c < 4; ++c) m(r, c) = frustum->matrix[4 * r + c];
        const BBoxd bb(Vec3d(frustum->bbox_min[0], frustum->bbox_min[1], frustum->bbox_min[2]),
                       Vec3d(frustum->bbox_max[0], frustum->bbox_max[1], frustum->bbox_max[2]));
        math::MapBase::Ptr second = std::make_shared<math::AffineMap>(m);
        auto xf = std::make_shared<math::Transform>(
            std::make_shared<math::NonlinearFrustumMap>(bb, frustum->taper, frustum->depth, second));
        auto pg = read_point_grid(in_path, grid);
        FrustumRasterizerSettings settings(*xf);
        settings.scaleByVoxelVolume = scale_by_voxel_volume != 0;
        settings.velocityMotionBlur = motion_blur != 0;
        settings.framesPerSecond = fps;
        settings.motionSamples = samples;
        settings.threaded = true;
        settings.camera.setShutter(shutter_start, shutter_end);
        FrustumRasterizerMask mask(*xf, nullptr, BBoxd(), clip_to_frustum != 0);
        FrustumRasterizer<PointDataGrid> raster(settings, mask);
        PointDataGrid::ConstPtr cg = pg;
        raster.addPoints(cg);
        FloatGrid::Ptr out = std::strlen(attr) == 0
            ? raster.rasterizeUniformDensity(RasterMode::ACCUMULATE)
            : raster.rasterizeDensity(attr, RasterMode::ACCUMULATE);
        out->setName(out_grid);
        write_grid(out_path, out);
    });
}

} // extern "C"

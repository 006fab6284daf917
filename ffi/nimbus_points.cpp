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

#include <chrono>
#include <cstdio>
#include <cstring>
#include <exception>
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
                                                     const float* v, const float* pscale)
{
    using namespace openvdb::points;
    auto xf = openvdb::math::Transform::createLinearTransform(voxel_size);
    Positions pos{p, n};
    auto index = openvdb::tools::createPointIndexGrid<openvdb::tools::PointIndexGrid>(pos, *xf);
    auto pg = createPointDataGrid<NullCodec, PointDataGrid>(*index, pos, *xf);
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

} // namespace

extern "C" {

int nvdbp_write_points(const char* path, const char* grid, const double* p, size_t n, double voxel_size,
                       const float* density, const float* v, const float* pscale, nvdb_status* status) noexcept
{
    return pguard(status, "cannot write points", path ? path : "", [&] {
        if (!path || !grid || (!p && n)) fail(NVDB_ERR_INVALID_ARGUMENT, "null argument");
        if (!(voxel_size > 0.0)) fail(NVDB_ERR_INVALID_ARGUMENT, "voxel size must be positive");
        auto pg = build_point_grid(p, n, voxel_size, density, v, pscale);
        pg->setName(grid);
        write_grid(path, pg);
    });
}

int nvdbp_count_points(const char* path, const char* grid, uint64_t* n, uint32_t* has, nvdb_status* status) noexcept
{
    return pguard(status, "cannot read points", path ? path : "", [&] {
        if (!path || !grid || !n || !has) fail(NVDB_ERR_INVALID_ARGUMENT, "null argument");
        auto pg = read_point_grid(path, grid);
        *n = openvdb::points::pointCount(pg->tree());
        *has = 0;
        auto leaf = pg->tree().cbeginLeaf();
        if (leaf) {
            const auto& d = leaf->attributeSet().descriptor();
            if (d.find("density") != openvdb::points::AttributeSet::INVALID_POS) *has |= 1;
            if (d.find("v") != openvdb::points::AttributeSet::INVALID_POS) *has |= 2;
            if (d.find("pscale") != openvdb::points::AttributeSet::INVALID_POS) *has |= 4;
            if (d.find("Cd") != openvdb::points::AttributeSet::INVALID_POS) *has |= 8;
        }
    });
}

int nvdbp_read_points(const char* path, const char* grid, uint64_t n, double* p, float* density, float* v,
                      float* pscale, float* cd, nvdb_status* status) noexcept
{
    return pguard(status, "cannot read points", path ? path : "", [&] {
        if (!path || !grid || !p) fail(NVDB_ERR_INVALID_ARGUMENT, "null argument");
        using namespace openvdb::points;
        auto pg = read_point_grid(path, grid);
        if (pointCount(pg->tree()) != n) fail(NVDB_ERR_INVALID_ARGUMENT, "point count changed");
        const auto& xf = pg->transform();
        uint64_t k = 0;
        for (auto leaf = pg->tree().cbeginLeaf(); leaf; ++leaf) {
            const auto& set = leaf->attributeSet();
            AttributeHandle<openvdb::Vec3f> ph(leaf->constAttributeArray("P"));
            auto opt = [&](const char* name) -> const AttributeArray* {
                size_t i = set.descriptor().find(name);
                return i == AttributeSet::INVALID_POS ? nullptr : set.getConst(i);
            };
            const AttributeArray* da = density ? opt("density") : nullptr;
            const AttributeArray* va = v ? opt("v") : nullptr;
            const AttributeArray* sa = pscale ? opt("pscale") : nullptr;
            const AttributeArray* ca = cd ? opt("Cd") : nullptr;
            std::unique_ptr<AttributeHandle<float>> dh, sh;
            std::unique_ptr<AttributeHandle<openvdb::Vec3f>> vh, ch;
            if (da) dh.reset(new AttributeHandle<float>(*da));
            if (sa) sh.reset(new AttributeHandle<float>(*sa));
            if (va) vh.reset(new AttributeHandle<openvdb::Vec3f>(*va));
            if (ca) ch.reset(new AttributeHandle<openvdb::Vec3f>(*ca));
            for (auto iter = leaf->beginIndexOn(); iter; ++iter) {
                if (k >= n) fail(NVDB_ERR_INVALID_ARGUMENT, "more points than counted");
                const openvdb::Vec3d ijk = iter.getCoord().asVec3d();
                const openvdb::Vec3d w = xf.indexToWorld(ph.get(*iter) + ijk);
                p[3 * k] = w.x(); p[3 * k + 1] = w.y(); p[3 * k + 2] = w.z();
                if (dh) density[k] = dh->get(*iter);
                if (sh) pscale[k] = sh->get(*iter);
                if (vh) { auto x = vh->get(*iter); v[3 * k] = x.x(); v[3 * k + 1] = x.y(); v[3 * k + 2] = x.z(); }
                if (ch) { auto x = ch->get(*iter); cd[3 * k] = x.x(); cd[3 * k + 1] = x.y(); cd[3 * k + 2] = x.z(); }
                ++k;
            }
        }
        if (k != n) fail(NVDB_ERR_INVALID_ARGUMENT, "fewer points than counted");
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

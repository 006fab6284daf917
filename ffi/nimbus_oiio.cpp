// nimbus_oiio.cpp — the C interface of nimbus_oiio.h over OpenImageIO (deep OpenEXR only).
//
// Every entry point is noexcept and runs its body through guard(), which turns every C++
// exception into a noiio_status, as in nimbus_vdb.cpp.

#include "nimbus_oiio.h"

#include <OpenImageIO/deepdata.h>
#include <OpenImageIO/imageio.h>

#include <cstdarg>
#include <cstdio>
#include <cstring>
#include <exception>
#include <memory>
#include <new>
#include <stdexcept>
#include <string>
#include <vector>

struct noiio_deep {
    OIIO::ImageSpec spec;
    OIIO::DeepData data;
    std::vector<std::string> names;
};

namespace {

/// An error with a code, thrown inside guard() bodies.
struct Failure : std::runtime_error {
    noiio_code code;
    Failure(noiio_code c, const std::string& m) : std::runtime_error(m), code(c) {}
};

void set_status(noiio_status* status, int code, const char* msg) noexcept
{
    if (!status) return;
    status->code = code;
    std::snprintf(status->message, sizeof status->message, "%s", msg ? msg : "");
}

/// Run `body`, turning every exception into a status; returns the code.
template<typename Body> int guard(noiio_status* status, Body&& body) noexcept
{
    try {
        body();
        set_status(status, NOIIO_OK, "");
        return NOIIO_OK;
    } catch (const Failure& f) {
        set_status(status, f.code, f.what());
        return f.code;
    } catch (const std::bad_alloc&) {
        set_status(status, NOIIO_ERR_STD, "out of memory");
        return NOIIO_ERR_STD;
    } catch (const std::exception& e) {
        set_status(status, NOIIO_ERR_STD, e.what());
        return NOIIO_ERR_STD;
    } catch (...) {
        set_status(status, NOIIO_ERR_UNKNOWN, "unknown C++ exception in OpenImageIO");
        return NOIIO_ERR_UNKNOWN;
    }
}

[[noreturn]] void fail(noiio_code code, const std::string& msg) { throw Failure(code, msg); }

const char* const kChannels[6] = {"R", "G", "B", "A", "Z", "ZBack"};
const char* const kChannelsRgbAlpha[9] = {"R", "G", "B", "A", "AR", "AG", "AB", "Z", "ZBack"};

} // namespace

extern "C" {

int noiio_write_deep(const char* path, const noiio_deep_desc* desc, const uint32_t* counts,
                     size_t pixel_count, const float* samples, size_t float_count,
                     noiio_status* status) noexcept
{
    return guard(status, [&] {
        if (!path || !desc || (!counts && pixel_count) || (!samples && float_count))
            fail(NOIIO_ERR_INVALID_ARGUMENT, "NULL argument");
        if (desc->width == 0 || desc->height == 0)
            fail(NOIIO_ERR_INVALID_ARGUMENT, "empty data window");
        if (pixel_count != size_t(desc->width) * desc->height)
            fail(NOIIO_ERR_INVALID_ARGUMENT, "sample counts do not match the data window");
        uint64_t total = 0;
        for (size_t i = 0; i < pixel_count; ++i) total += counts[i];
        const int nc = desc->channel_alpha ? 9 : 6;
        if (float_count != total * uint64_t(nc))
            fail(NOIIO_ERR_INVALID_ARGUMENT,
                 "sample buffer does not hold " + std::to_string(nc) + " floats per sample");
        std::string comp = desc->compression ? desc->compression : "zip";
        if (comp != "none" && comp != "rle" && comp != "zips" && comp != "zip")
            fail(NOIIO_ERR_INVALID_ARGUMENT,
                 "compression '" + comp + "' cannot compress deep OpenEXR (none, rle, zips or zip)");

        OIIO::ImageSpec spec(int(desc->width), int(desc->height), nc, OIIO::TypeDesc::FLOAT);
        spec.x = desc->x;
        spec.y = desc->y;
        spec.full_x = 0;
        spec.full_y = 0;
        spec.full_width = int(desc->full_width);
        spec.full_height = int(desc->full_height);
        spec.deep = true;
        if (desc->channel_alpha)
            spec.channelnames.assign(kChannelsRgbAlpha, kChannelsRgbAlpha + 9);
        else
            spec.channelnames.assign(kChannels, kChannels + 6);
        spec.alpha_channel = 3;
        spec.z_channel = nc - 2;
        spec.attribute("compression", comp);
        if (desc->world_to_camera)
            spec.attribute("worldToCamera", OIIO::TypeMatrix44, desc->world_to_camera);
        if (desc->world_to_ndc)
            spec.attribute("worldToNDC", OIIO::TypeMatrix44, desc->world_to_ndc);
        for (size_t i = 0; i < desc->attr_count; ++i)
            if (desc->attr_names[i] && desc->attr_values[i])
                spec.attribute(desc->attr_names[i], desc->attr_values[i]);

        OIIO::DeepData dd;
        dd.init(spec);
        dd.set_all_samples(OIIO::cspan<unsigned int>(counts, pixel_count));
        const float* s = samples;
        for (size_t p = 0; p < pixel_count; ++p)
            for (uint32_t k = 0; k < counts[p]; ++k)
                for (int c = 0; c < nc; ++c) dd.set_deep_value(int64_t(p), c, int(k), *s++);

        auto out = OIIO::ImageOutput::create("openexr");
        if (!out) fail(NOIIO_ERR_WRITE, "OpenImageIO has no OpenEXR writer: " + OIIO::geterror());
        if (!out->supports("deepdata"))
            fail(NOIIO_ERR_WRITE, "OpenImageIO's OpenEXR writer cannot write deep data");
        if (!out->open(path, spec))
            fail(NOIIO_ERR_WRITE, std::string("cannot open ") + path + ": " + out->geterror());
        if (!out->write_deep_image(dd))
            fail(NOIIO_ERR_WRITE, std::string("cannot write ") + path + ": " + out->geterror());
        if (!out->close())
            fail(NOIIO_ERR_WRITE, std::string("cannot close ") + path + ": " + out->geterror());
    });
}

int noiio_read_deep(const char* path, noiio_deep** out, noiio_status* status) noexcept
{
    return guard(status, [&] {
        if (!path || !out) fail(NOIIO_ERR_INVALID_ARGUMENT, "NULL argument");
        *out = nullptr;
        auto in = OIIO::ImageInput::open(path);
        if (!in) fail(NOIIO_ERR_OPEN, std::string("cannot open ") + path + ": " + OIIO::geterror());
        auto h = std::make_unique<noiio_deep>();
        h->spec = in->spec();
        if (!h->spec.deep) fail(NOIIO_ERR_NOT_DEEP, std::string(path) + " is a flat image, not a deep one");
        if (!in->read_native_deep_image(0, 0, h->data))
            fail(NOIIO_ERR_READ, std::string("cannot read the deep pixels of ") + path + ": " + in->geterror());
        in->close();
        h->names = h->spec.channelnames;
        *out = h.release();
    });
}

int noiio_deep_get_info(const noiio_deep* deep, noiio_deep_info* info, noiio_status* status) noexcept
{
    return guard(status, [&] {
        if (!deep || !info) fail(NOIIO_ERR_INVALID_ARGUMENT, "NULL argument");
        const auto& s = deep->spec;
        info->x = s.x;
        info->y = s.y;
        info->width = uint32_t(s.width);
        info->height = uint32_t(s.height);
        info->full_x = s.full_x;
        info->full_y = s.full_y;
        info->full_width = uint32_t(s.full_width);
        info->full_height = uint32_t(s.full_height);
        info->channels = uint32_t(deep->data.channels());
        uint64_t total = 0;
        for (unsigned n : deep->data.all_samples()) total += n;
        info->total_samples = total;
    });
}

const char* noiio_deep_channel_name(const noiio_deep* deep, uint32_t index) noexcept
{
    if (!deep || index >= deep->names.size()) return nullptr;
    return deep->names[index].c_str();
}

int noiio_deep_get_counts(const noiio_deep* deep, uint32_t* counts, size_t n, noiio_status* status) noexcept
{
    return guard(status, [&] {
        if (!deep || (!counts && n)) fail(NOIIO_ERR_INVALID_ARGUMENT, "NULL argument");
        auto all = deep->data.all_samples();
        if (n != size_t(all.size())) fail(NOIIO_ERR_INVALID_ARGUMENT, "count buffer does not match the pixels");
        for (size_t i = 0; i < n; ++i) counts[i] = all[i];
    });
}

int noiio_deep_get_samples(const noiio_deep* deep, float* samples, size_t n, noiio_status* status) noexcept
{
    return guard(status, [&] {
        if (!deep || (!samples && n)) fail(NOIIO_ERR_INVALID_ARGUMENT, "NULL argument");
        const auto& dd = deep->data;
        const int nc = dd.channels();
        uint64_t total = 0;
        for (unsigned k : dd.all_samples()) total += k;
        if (n != total * uint64_t(nc)) fail(NOIIO_ERR_INVALID_ARGUMENT, "sample buffer does not match the image");
        float* s = samples;
        for (int64_t p = 0; p < dd.pixels(); ++p)
            for (int k = 0; k < dd.samples(p); ++k)
                for (int c = 0; c < nc; ++c) *s++ = dd.deep_value(p, c, k);
    });
}

void noiio_deep_free(noiio_deep* deep) noexcept
{
    delete deep; // the destructors of ImageSpec, DeepData and std::string do not throw
}

} // extern "C"

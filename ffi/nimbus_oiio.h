/*
 * nimbus_oiio.h
 *
 * A small C interface to OpenImageIO used by nimbus for deep OpenEXR images (the Rust crate's
 * `oiio` module is its only caller). The `exr` crate nimbus uses for flat images cannot read or
 * write deep data; OpenImageIO can.
 *
 * Conventions (the same rules as nimbus_vdb.h)
 *  - Every function is noexcept, returns a noiio_code (NOIIO_OK == 0) and, when given a non-NULL
 *    status, fills it with the code and a NUL-terminated message. No C++ exception ever leaves the
 *    library: all of them are turned into a status.
 *  - Handles (noiio_deep) are opaque and owned by the caller, who releases them with
 *    noiio_deep_free. A handle never changes after creation; its functions may be called from
 *    several threads at once.
 *  - Pixel (x, y) of a window has x fastest; row y = 0 is the top of the image (OpenEXR's
 *    increasing-y order). Windows are given in the frame's pixel coordinates.
 *  - Deep samples cross the interface interleaved, one float per channel per sample, pixels in
 *    row-major order and each pixel's samples in order.
 */

#ifndef NIMBUS_OIIO_H
#define NIMBUS_OIIO_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
#define NOIIO_NOEXCEPT noexcept
extern "C" {
#else
#define NOIIO_NOEXCEPT
#endif

/** Result codes of every entry point. */
typedef enum noiio_code {
    NOIIO_OK = 0,
    NOIIO_ERR_OPEN = 1,             /**< the file cannot be opened or is not an image OIIO reads */
    NOIIO_ERR_NOT_DEEP = 2,         /**< the image is flat where a deep image was expected */
    NOIIO_ERR_INVALID_ARGUMENT = 3, /**< bad window, compression, NULL buffer, ... */
    NOIIO_ERR_WRITE = 4,            /**< the output could not be written */
    NOIIO_ERR_READ = 5,             /**< reading the pixels failed (truncated or corrupt file) */
    NOIIO_ERR_STD = 6,              /**< any std::exception (including bad_alloc) */
    NOIIO_ERR_UNKNOWN = 7           /**< any other exception */
} noiio_code;

/** Code and message of the last call. */
typedef struct noiio_status {
    int32_t code;
    char message[1024];
} noiio_status;

/**
 * What a deep image to write looks like. The channels are R, G, B, A, Z, ZBack, or with
 * `channel_alpha` R, G, B, A, AR, AG, AB, Z, ZBack (OpenEXR's per-channel alphas).
 */
typedef struct noiio_deep_desc {
    int32_t x;              /**< data window origin in the frame (pixels) */
    int32_t y;
    uint32_t width;         /**< data window size (pixels, > 0) */
    uint32_t height;
    uint32_t full_width;    /**< display window [0, full_width) x [0, full_height) */
    uint32_t full_height;
    const char* compression; /**< "none", "rle", "zips" or "zip" (deep OpenEXR allows no other) */
    const float* world_to_camera; /**< 16 floats (OpenEXR's row-vector order) or NULL */
    const float* world_to_ndc;    /**< 16 floats or NULL */
    const char* const* attr_names;  /**< extra string attributes (attr_count of them) */
    const char* const* attr_values;
    size_t attr_count;
    uint32_t channel_alpha;  /**< non-zero: AR, AG, AB follow A in every sample */
} noiio_deep_desc;

/**
 * Write a deep scanline OpenEXR file at `path` (the format is OpenEXR whatever the extension, so
 * callers may write a temporary file and rename it). `counts` holds width*height sample counts;
 * `samples` holds 6 floats (R, G, B, A, Z, ZBack) per sample, or 9 (R, G, B, A, AR, AG, AB, Z,
 * ZBack) with `desc->channel_alpha`: sum(counts) times that many floats in all.
 */
int noiio_write_deep(const char* path, const noiio_deep_desc* desc, const uint32_t* counts,
                     size_t pixel_count, const float* samples, size_t float_count,
                     noiio_status* status) NOIIO_NOEXCEPT;

/** A deep image read from a file. */
typedef struct noiio_deep noiio_deep;

/** Shape of a deep image. */
typedef struct noiio_deep_info {
    int32_t x;               /**< data window origin */
    int32_t y;
    uint32_t width;          /**< data window size */
    uint32_t height;
    int32_t full_x;          /**< display window origin and size */
    int32_t full_y;
    uint32_t full_width;
    uint32_t full_height;
    uint32_t channels;       /**< number of channels */
    uint64_t total_samples;  /**< sum of the per-pixel sample counts */
} noiio_deep_info;

/** Read the deep image of file `path` (its first subimage) into a new handle `*out`. */
int noiio_read_deep(const char* path, noiio_deep** out, noiio_status* status) NOIIO_NOEXCEPT;

/** Shape of the image. */
int noiio_deep_get_info(const noiio_deep* deep, noiio_deep_info* info,
                        noiio_status* status) NOIIO_NOEXCEPT;

/** Name of channel `index` (owned by the handle, valid until it is freed), or NULL. */
const char* noiio_deep_channel_name(const noiio_deep* deep, uint32_t index) NOIIO_NOEXCEPT;

/** Copy width*height per-pixel sample counts into `counts` (`n` must be width*height). */
int noiio_deep_get_counts(const noiio_deep* deep, uint32_t* counts, size_t n,
                          noiio_status* status) NOIIO_NOEXCEPT;

/** Copy every sample's channels as floats (channels interleaved, `n` = total_samples*channels). */
int noiio_deep_get_samples(const noiio_deep* deep, float* samples, size_t n,
                           noiio_status* status) NOIIO_NOEXCEPT;

/** Release a handle (NULL is ignored). */
void noiio_deep_free(noiio_deep* deep) NOIIO_NOEXCEPT;

#ifdef __cplusplus
}
#endif

#endif

//! The OpenImageIO bridge: deep OpenEXR images read and written through the C shim in
//! `ffi/nimbus_oiio.{h,cpp}` (the `exr` crate that writes nimbus's flat images has no deep
//! support). The only module of nimbus that talks to OpenImageIO.
//!
//! * [`write_deep`] writes a [`DeepImage`] (channels R, G, B, A, Z, ZBack, 32-bit float,
//!   premultiplied) atomically, with the compositor metadata of [`ExrMetadata`];
//! * [`read_deep`] reads any deep image OpenImageIO reads (A and Z required; R, G, B default to 0
//!   and ZBack to Z), e.g. a surface renderer's deep EXR used as a holdout.

#![warn(missing_docs)]

mod sys;

use crate::output::write_atomic;
use crate::render::deep::{DeepImage, DeepSample};
use crate::render::film::{ExrCompression, ExrMetadata};
use crate::render::PixelWindow;
use std::ffi::{CStr, CString};
use std::path::{Path, PathBuf};

/// Errors of the OpenImageIO bridge, each naming the file.
#[derive(Debug, thiserror::Error)]
pub enum OiioError {
    /// The file cannot be opened or is not an image OpenImageIO reads.
    #[error("cannot open {path}: {message}")]
    Open {
        /// The file.
        path: PathBuf,
        /// OpenImageIO's message.
        message: String,
    },
    /// The image is flat where a deep image was expected.
    #[error("{path} is a flat image: a deep image (deep OpenEXR) is needed")]
    NotDeep {
        /// The file.
        path: PathBuf,
    },
    /// The deep image lacks a channel nimbus needs.
    #[error("{path}: deep image has no '{channel}' channel (its channels: {channels})")]
    MissingChannel {
        /// The file.
        path: PathBuf,
        /// The missing channel.
        channel: &'static str,
        /// The channels it has.
        channels: String,
    },
    /// Writing failed (also: a compression deep OpenEXR does not allow).
    #[error("cannot write deep image {path}: {message}")]
    Write {
        /// The destination.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// Reading the pixels failed.
    #[error("cannot read deep image {path}: {message}")]
    Read {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The atomic output failed.
    #[error(transparent)]
    Output(#[from] crate::error::OutputError),
}

fn new_status() -> sys::noiio_status {
    sys::noiio_status { code: 0, message: [0; 1024] }
}

fn message(st: &sys::noiio_status) -> String {
    // SAFETY: the shim always NUL-terminates the message (snprintf into the buffer); a zeroed
    // buffer is an empty string.
    unsafe { CStr::from_ptr(st.message.as_ptr()) }.to_string_lossy().into_owned()
}

fn c_path(path: &Path) -> Result<CString, OiioError> {
    use std::os::unix::ffi::OsStrExt;
    CString::new(path.as_os_str().as_bytes())
        .map_err(|_| OiioError::Open { path: path.to_path_buf(), message: "the path contains a NUL byte".into() })
}

/// Write `image` as a deep scanline OpenEXR at `path` (atomically) with compression `compression`
/// (deep OpenEXR allows none, rle, zips and zip) and `metadata`.
pub fn write_deep(path: impl AsRef<Path>, image: &DeepImage, compression: ExrCompression, metadata: &ExrMetadata) -> Result<(), OiioError> {
    let path = path.as_ref();
    let werr = |message: String| OiioError::Write { path: path.to_path_buf(), message };
    if !compression.allows_deep() {
        return Err(werr(format!("compression '{}' cannot compress deep OpenEXR: use none, rle, zips or zip", compression.name())));
    }
    let w = image.window;
    let n = (w.width() * w.height()) as usize;
    if image.offsets.len() != n + 1 || image.offsets[n] != image.samples.len() {
        return Err(werr("inconsistent deep image (offsets do not match the window)".into()));
    }
    let counts: Vec<u32> = image.offsets.windows(2).map(|p| (p[1] - p[0]) as u32).collect();
    let data: Vec<f32> = match &image.channel_alpha {
        None => image.samples.iter().flat_map(|s| [s.rgba[0], s.rgba[1], s.rgba[2], s.rgba[3], s.z, s.z_back]).collect(),
        Some(ca) => {
            if ca.len() != image.samples.len() {
                return Err(werr("inconsistent deep image (per-channel alphas do not match the samples)".into()));
            }
            image.samples.iter().zip(ca).flat_map(|(s, a)| [s.rgba[0], s.rgba[1], s.rgba[2], s.rgba[3], a[0], a[1], a[2], s.z, s.z_back]).collect()
        }
    };
    let comp = CString::new(compression.name()).expect("compression names have no NUL");
    let w2c = metadata.world_to_camera_exr();
    let w2n = metadata.world_to_ndc_exr();
    let keys: Vec<CString> = metadata.attributes.iter().map(|(k, _)| CString::new(k.replace('\0', " ")).expect("NUL replaced")).collect();
    let vals: Vec<CString> = metadata.attributes.iter().map(|(_, v)| CString::new(v.replace('\0', " ")).expect("NUL replaced")).collect();
    let key_ptrs: Vec<*const std::os::raw::c_char> = keys.iter().map(|k| k.as_ptr()).collect();
    let val_ptrs: Vec<*const std::os::raw::c_char> = vals.iter().map(|v| v.as_ptr()).collect();
    let desc = sys::noiio_deep_desc {
        x: w.x0 as i32,
        y: w.y0 as i32,
        width: w.width(),
        height: w.height(),
        full_width: image.width,
        full_height: image.height,
        compression: comp.as_ptr(),
        world_to_camera: w2c.as_ref().map_or(std::ptr::null(), |m| m.as_ptr()),
        world_to_ndc: w2n.as_ref().map_or(std::ptr::null(), |m| m.as_ptr()),
        attr_names: key_ptrs.as_ptr(),
        attr_values: val_ptrs.as_ptr(),
        attr_count: key_ptrs.len(),
        channel_alpha: image.channel_alpha.is_some() as u32,
    };
    write_atomic(path, |tmp| {
        let cp = c_path(tmp)?;
        let mut st = new_status();
        // SAFETY: every pointer is valid for the call: `desc` and the strings, matrices and
        // attribute arrays it points into live until it returns; `counts` holds `n` values and
        // `data` `data.len()` floats, as passed; the shim catches every exception.
        let code = unsafe { sys::noiio_write_deep(cp.as_ptr(), &desc, counts.as_ptr(), n, data.as_ptr(), data.len(), &mut st) };
        if code == sys::NOIIO_OK { Ok(()) } else { Err(werr(message(&st))) }
    })
}

/// A deep image handle from the shim, freed on drop.
struct Handle(*mut sys::noiio_deep);

impl Drop for Handle {
    fn drop(&mut self) {
        // SAFETY: the pointer came from noiio_read_deep and is freed exactly once, here.
        unsafe { sys::noiio_deep_free(self.0) }
    }
}

/// Read the deep image of `path`. Needs channels `A` and `Z`; missing `R`, `G`, `B` read 0 and a
/// missing `ZBack` reads `Z`. Samples keep the file's order.
pub fn read_deep(path: impl AsRef<Path>) -> Result<DeepImage, OiioError> {
    let path = path.as_ref();
    let cp = c_path(path)?;
    let mut st = new_status();
    let mut raw: *mut sys::noiio_deep = std::ptr::null_mut();
    // SAFETY: valid C string, out pointer and status; the shim catches every exception.
    let code = unsafe { sys::noiio_read_deep(cp.as_ptr(), &mut raw, &mut st) };
    let p = || path.to_path_buf();
    match code {
        sys::NOIIO_OK => {}
        sys::NOIIO_ERR_NOT_DEEP => return Err(OiioError::NotDeep { path: p() }),
        sys::NOIIO_ERR_OPEN => return Err(OiioError::Open { path: p(), message: message(&st) }),
        _ => return Err(OiioError::Read { path: p(), message: message(&st) }),
    }
    let h = Handle(raw);
    let mut info = sys::noiio_deep_info::default();
    // SAFETY: a live handle, valid out pointers.
    let code = unsafe { sys::noiio_deep_get_info(h.0, &mut info, &mut st) };
    if code != sys::NOIIO_OK {
        return Err(OiioError::Read { path: p(), message: message(&st) });
    }
    let names: Vec<String> = (0..info.channels)
        .map(|i| {
            // SAFETY: a live handle; the name (if any) is owned by it and copied at once.
            let c = unsafe { sys::noiio_deep_channel_name(h.0, i) };
            if c.is_null() { String::new() } else { unsafe { CStr::from_ptr(c) }.to_string_lossy().into_owned() }
        })
        .collect();
    let find = |n: &str| names.iter().position(|c| c == n);
    let need = |n: &'static str| find(n).ok_or_else(|| OiioError::MissingChannel { path: p(), channel: n, channels: names.join(", ") });
    let (ia, iz) = (need("A")?, need("Z")?);
    let izb = find("ZBack");
    let irgb = [find("R"), find("G"), find("B")];
    let npix = info.width as usize * info.height as usize;
    let mut counts = vec![0u32; npix];
    // SAFETY: `counts` holds exactly width*height values.
    let code = unsafe { sys::noiio_deep_get_counts(h.0, counts.as_mut_ptr(), npix, &mut st) };
    if code != sys::NOIIO_OK {
        return Err(OiioError::Read { path: p(), message: message(&st) });
    }
    let nc = info.channels as usize;
    let total = usize::try_from(info.total_samples).map_err(|_| OiioError::Read { path: p(), message: "too many samples".into() })?;
    let mut data = vec![0f32; total * nc];
    // SAFETY: `data` holds exactly total_samples * channels floats.
    let code = unsafe { sys::noiio_deep_get_samples(h.0, data.as_mut_ptr(), data.len(), &mut st) };
    if code != sys::NOIIO_OK {
        return Err(OiioError::Read { path: p(), message: message(&st) });
    }
    let samples = data
        .chunks_exact(nc.max(1))
        .map(|s| {
            let z = s[iz];
            let c = |i: Option<usize>| i.map_or(0.0, |i| s[i]);
            DeepSample { z, z_back: izb.map_or(z, |i| s[i]).max(z), rgba: [c(irgb[0]), c(irgb[1]), c(irgb[2]), s[ia]] }
        })
        .collect();
    // Per-channel alphas when the file has all three (a channel without one uses A).
    let ichan = [find("AR"), find("AG"), find("AB")];
    let channel_alpha = ichan.iter().any(Option::is_some).then(|| {
        data.chunks_exact(nc.max(1)).map(|s| ichan.map(|i| s[i.unwrap_or(ia)])).collect()
    });
    let mut offsets = Vec::with_capacity(npix + 1);
    offsets.push(0);
    let mut acc = 0usize;
    for c in counts {
        acc += c as usize;
        offsets.push(acc);
    }
    // Windows are kept relative to the display window's origin.
    let x0 = info.x - info.full_x;
    let y0 = info.y - info.full_y;
    if x0 < 0 || y0 < 0 {
        return Err(OiioError::Read { path: p(), message: format!("data window starts at {x0},{y0}, outside the display window") });
    }
    let window = PixelWindow { x0: x0 as u32, y0: y0 as u32, x1: x0 as u32 + info.width, y1: y0 as u32 + info.height };
    Ok(DeepImage { width: info.full_width, height: info.full_height, window, offsets, samples, channel_alpha })
}

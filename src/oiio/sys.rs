//! Hand-written declarations of `ffi/nimbus_oiio.h`. Private to `oiio`; the layouts mirror the C
//! structs field by field (`#[repr(C)]`).
//!
//! `build.rs` compiles the shim into its own shared library, loaded here on first use (so a
//! command that writes no deep image never loads OpenImageIO and its dependencies): from the build
//! directory, else beside the executable. If it cannot be loaded, every call fails with
//! `NOIIO_ERR_OPEN` and a message saying so.

#![allow(non_camel_case_types, dead_code)]

use std::os::raw::{c_char, c_int};

pub const NOIIO_OK: c_int = 0;
pub const NOIIO_ERR_OPEN: c_int = 1;
pub const NOIIO_ERR_NOT_DEEP: c_int = 2;
pub const NOIIO_ERR_INVALID_ARGUMENT: c_int = 3;
pub const NOIIO_ERR_WRITE: c_int = 4;
pub const NOIIO_ERR_READ: c_int = 5;

#[repr(C)]
pub struct noiio_status {
    pub code: i32,
    pub message: [c_char; 1024],
}

#[repr(C)]
pub struct noiio_deep_desc {
    pub x: i32,
    pub y: i32,
    pub width: u32,
    pub height: u32,
    pub full_width: u32,
    pub full_height: u32,
    pub compression: *const c_char,
    pub world_to_camera: *const f32,
    pub world_to_ndc: *const f32,
    pub attr_names: *const *const c_char,
    pub attr_values: *const *const c_char,
    pub attr_count: usize,
    pub channel_alpha: u32,
}

#[repr(C)]
#[derive(Default)]
pub struct noiio_deep_info {
    pub x: i32,
    pub y: i32,
    pub width: u32,
    pub height: u32,
    pub full_x: i32,
    pub full_y: i32,
    pub full_width: u32,
    pub full_height: u32,
    pub channels: u32,
    pub total_samples: u64,
}

/// Opaque deep image handle.
#[repr(C)]
pub struct noiio_deep {
    _private: [u8; 0],
}

type WriteDeep = unsafe extern "C" fn(*const c_char, *const noiio_deep_desc, *const u32, usize, *const f32, usize, *mut noiio_status) -> c_int;
type ReadDeep = unsafe extern "C" fn(*const c_char, *mut *mut noiio_deep, *mut noiio_status) -> c_int;
type GetInfo = unsafe extern "C" fn(*const noiio_deep, *mut noiio_deep_info, *mut noiio_status) -> c_int;
type ChannelName = unsafe extern "C" fn(*const noiio_deep, u32) -> *const c_char;
type GetCounts = unsafe extern "C" fn(*const noiio_deep, *mut u32, usize, *mut noiio_status) -> c_int;
type GetSamples = unsafe extern "C" fn(*const noiio_deep, *mut f32, usize, *mut noiio_status) -> c_int;
type Free = unsafe extern "C" fn(*mut noiio_deep);

/// The shim's entry points, resolved once.
struct Api {
    _lib: libloading::Library,
    write_deep: WriteDeep,
    read_deep: ReadDeep,
    get_info: GetInfo,
    channel_name: ChannelName,
    get_counts: GetCounts,
    get_samples: GetSamples,
    free: Free,
}

fn load() -> Result<Api, String> {
    let built = std::path::PathBuf::from(env!("NIMBUS_OIIO_SO"));
    let beside = std::env::current_exe().ok().and_then(|e| Some(e.parent()?.join("libnimbus_oiio.so")));
    let path = if built.is_file() { built } else { beside.filter(|p| p.is_file()).unwrap_or(built) };
    // SAFETY: the library is nimbus's own shim (no initialisers beyond OpenImageIO's own); it stays
    // loaded for the whole process (kept in `Api`, which lives in a static).
    let lib = unsafe { libloading::Library::new(&path) }.map_err(|e| format!("cannot load the OpenImageIO shim {}: {e}", path.display()))?;
    macro_rules! sym {
        ($name:literal) => {
            // SAFETY: the symbol is declared in ffi/nimbus_oiio.h with exactly this signature.
            *unsafe { lib.get($name) }.map_err(|e| format!("the OpenImageIO shim {} lacks a symbol: {e}", path.display()))?
        };
    }
    Ok(Api {
        write_deep: sym!(b"noiio_write_deep\0"),
        read_deep: sym!(b"noiio_read_deep\0"),
        get_info: sym!(b"noiio_deep_get_info\0"),
        channel_name: sym!(b"noiio_deep_channel_name\0"),
        get_counts: sym!(b"noiio_deep_get_counts\0"),
        get_samples: sym!(b"noiio_deep_get_samples\0"),
        free: sym!(b"noiio_deep_free\0"),
        _lib: lib,
    })
}

fn api() -> Result<&'static Api, &'static str> {
    static API: std::sync::OnceLock<Result<Api, String>> = std::sync::OnceLock::new();
    API.get_or_init(load).as_ref().map_err(String::as_str)
}

/// Report a load failure in `status` (when given) and return `NOIIO_ERR_OPEN`.
unsafe fn fail(msg: &str, status: *mut noiio_status) -> c_int {
    // SAFETY: the caller passes a valid status pointer or null.
    if let Some(st) = unsafe { status.as_mut() } {
        st.code = NOIIO_ERR_OPEN;
        let n = msg.len().min(st.message.len() - 1);
        for (d, s) in st.message.iter_mut().zip(msg.bytes().take(n)) {
            *d = s as c_char;
        }
        st.message[n] = 0;
    }
    NOIIO_ERR_OPEN
}

macro_rules! call {
    ($field:ident, $status:expr, $($arg:expr),*) => {
        match api() {
            // SAFETY: the caller upholds the C function's contract (see nimbus_oiio.h).
            Ok(a) => unsafe { (a.$field)($($arg),*) },
            // SAFETY: `status` is the caller's valid status pointer.
            Err(m) => unsafe { fail(m, $status) },
        }
    };
}

/// `noiio_write_deep` of the shim.
pub unsafe fn noiio_write_deep(path: *const c_char, desc: *const noiio_deep_desc, counts: *const u32, pixel_count: usize, samples: *const f32, float_count: usize, status: *mut noiio_status) -> c_int {
    call!(write_deep, status, path, desc, counts, pixel_count, samples, float_count, status)
}
/// `noiio_read_deep` of the shim.
pub unsafe fn noiio_read_deep(path: *const c_char, out: *mut *mut noiio_deep, status: *mut noiio_status) -> c_int {
    call!(read_deep, status, path, out, status)
}
/// `noiio_deep_get_info` of the shim.
pub unsafe fn noiio_deep_get_info(deep: *const noiio_deep, info: *mut noiio_deep_info, status: *mut noiio_status) -> c_int {
    call!(get_info, status, deep, info, status)
}
/// `noiio_deep_channel_name` of the shim (null when the shim cannot be loaded).
pub unsafe fn noiio_deep_channel_name(deep: *const noiio_deep, index: u32) -> *const c_char {
    match api() {
        // SAFETY: the caller upholds the C function's contract.
        Ok(a) => unsafe { (a.channel_name)(deep, index) },
        Err(_) => std::ptr::null(),
    }
}
/// `noiio_deep_get_counts` of the shim.
pub unsafe fn noiio_deep_get_counts(deep: *const noiio_deep, counts: *mut u32, n: usize, status: *mut noiio_status) -> c_int {
    call!(get_counts, status, deep, counts, n, status)
}
/// `noiio_deep_get_samples` of the shim.
pub unsafe fn noiio_deep_get_samples(deep: *const noiio_deep, samples: *mut f32, n: usize, status: *mut noiio_status) -> c_int {
    call!(get_samples, status, deep, samples, n, status)
}
/// `noiio_deep_free` of the shim (a handle only exists if the shim loaded).
pub unsafe fn noiio_deep_free(deep: *mut noiio_deep) {
    if let Ok(a) = api() {
        // SAFETY: `deep` came from noiio_read_deep (or is null, which the shim accepts).
        unsafe { (a.free)(deep) }
    }
}

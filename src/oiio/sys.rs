//! Hand-written declarations of `ffi/nimbus_oiio.h` (compiled by `build.rs`). Private to `oiio`;
//! the layouts mirror the C structs field by field (`#[repr(C)]`).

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

unsafe extern "C" {
    pub fn noiio_write_deep(
        path: *const c_char,
        desc: *const noiio_deep_desc,
        counts: *const u32,
        pixel_count: usize,
        samples: *const f32,
        float_count: usize,
        status: *mut noiio_status,
    ) -> c_int;
    pub fn noiio_read_deep(path: *const c_char, out: *mut *mut noiio_deep, status: *mut noiio_status) -> c_int;
    pub fn noiio_deep_get_info(deep: *const noiio_deep, info: *mut noiio_deep_info, status: *mut noiio_status) -> c_int;
    pub fn noiio_deep_channel_name(deep: *const noiio_deep, index: u32) -> *const c_char;
    pub fn noiio_deep_get_counts(deep: *const noiio_deep, counts: *mut u32, n: usize, status: *mut noiio_status) -> c_int;
    pub fn noiio_deep_get_samples(deep: *const noiio_deep, samples: *mut f32, n: usize, status: *mut noiio_status) -> c_int;
    pub fn noiio_deep_free(deep: *mut noiio_deep);
}

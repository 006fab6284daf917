//! `VdbGrid`: an owned handle to one OpenVDB grid, with conversion from/to `RawGrid` and batched
//! queries through OpenVDB itself (for cross-checks and benchmarks).

use super::VdbFrustum;
use std::ffi::{CStr, CString, c_char};
use std::path::{Path, PathBuf};
use std::ptr::NonNull;

use glam::{DMat4, DVec3, IVec3, Vec3};

use super::error::{Context, Result, VdbError, check, new_status};
use super::raw::{
    GridClass, GridStats, LEAF_MASK_WORDS, LEAF_VOXELS, MetaValue, RawGrid, RawTile, ValueScan, VdbTransform,
};
use super::{init, sys};
use crate::geom::Box3i;

// The batched calls hand glam slices to C as flat arrays.
const _: () = assert!(std::mem::size_of::<IVec3>() == 12 && std::mem::align_of::<IVec3>() == 4);
const _: () = assert!(std::mem::size_of::<DVec3>() == 24 && std::mem::align_of::<DVec3>() == 8);

/// An OpenVDB grid owned by nimbus. Immutable once created; freed on drop.
pub struct VdbGrid {
    ptr: NonNull<sys::nvdb_grid>,
    name: String,
    value_type: String,
    class: GridClass,
    components: usize,
    vector_type: Option<String>,
    background: Vec<f32>,
    source: Option<PathBuf>,
}

// SAFETY: the shim never mutates a grid after creation and its const entry points are
// documented thread safe (each query builds its own accessor), so the handle may move between
// and be shared by threads.
unsafe impl Send for VdbGrid {}
unsafe impl Sync for VdbGrid {}

impl Drop for VdbGrid {
    fn drop(&mut self) {
        // SAFETY: `ptr` came from the shim and is freed exactly once.
        unsafe { sys::nvdb_grid_free(self.ptr.as_ptr()) };
    }
}

impl std::fmt::Debug for VdbGrid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VdbGrid")
            .field("name", &self.name)
            .field("value_type", &self.value_type)
            .field("class", &self.class)
            .field("source", &self.source)
            .finish()
    }
}

/// Copy a NUL-terminated string owned by the shim.
fn c_str(p: *const c_char) -> String {
    if p.is_null() {
        return String::new();
    }
    // SAFETY: the shim returns NUL-terminated strings that live as long as the handle.
    unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
}

/// A `CString` from a Rust string, refusing interior NULs.
pub(crate) fn cstring(s: &str, what: &str) -> Result<CString> {
    CString::new(s).map_err(|_| VdbError::InvalidArgument {
        message: format!("{what} {s:?} contains a NUL byte"),
    })
}

fn class_from_code(code: i32) -> GridClass {
    match code as u32 {
        sys::NVDB_CLASS_LEVEL_SET => GridClass::LevelSet,
        sys::NVDB_CLASS_FOG_VOLUME => GridClass::FogVolume,
        sys::NVDB_CLASS_STAGGERED => GridClass::Staggered,
        _ => GridClass::Unknown,
    }
}

fn class_code(class: GridClass) -> i32 {
    (match class {
        GridClass::LevelSet => sys::NVDB_CLASS_LEVEL_SET,
        GridClass::FogVolume => sys::NVDB_CLASS_FOG_VOLUME,
        GridClass::Staggered => sys::NVDB_CLASS_STAGGERED,
        GridClass::Unknown => sys::NVDB_CLASS_UNKNOWN,
    }) as i32
}

/// Components per voxel of a supported value type name.
fn components_of(value_type: &str) -> Option<usize> {
    match value_type {
        "float" => Some(1),
        "vec3s" => Some(3),
        _ => None,
    }
}

/// OpenVDB's row-major, row-vector matrix equals glam's column-major, column-vector one
/// element for element: `M_glam = M_vdbᵀ`, and transposing swaps row- for column-major order.
fn mat_from_vdb(m: &[f64; 16]) -> DMat4 {
    DMat4::from_cols_array(m)
}

fn mat_to_vdb(m: &DMat4) -> [f64; 16] {
    m.to_cols_array()
}

fn transform_from_sys(t: &sys::nvdb_transform) -> VdbTransform {
    let map_type = c_str(t.map_type.as_ptr());
    if t.kind as u32 == sys::NVDB_MAP_FRUSTUM {
        VdbTransform::Frustum(VdbFrustum {
            bbox_min: DVec3::from_array(t.bbox_min),
            bbox_max: DVec3::from_array(t.bbox_max),
            taper: t.taper,
            depth: t.depth,
            second_map: mat_from_vdb(&t.matrix),
        })
    } else {
        VdbTransform::Linear {
            map_type,
            index_to_world: mat_from_vdb(&t.matrix),
        }
    }
}

fn transform_to_sys(t: &VdbTransform) -> Result<sys::nvdb_transform> {
    let mut out = sys::nvdb_transform::default();
    match t {
        VdbTransform::Linear {
            map_type,
            index_to_world,
        } => {
            out.kind = sys::NVDB_MAP_LINEAR as i32;
            let bytes = map_type.as_bytes();
            if bytes.len() >= out.map_type.len() || bytes.contains(&0) {
                return Err(VdbError::InvalidArgument {
                    message: format!("bad map type name {map_type:?}"),
                });
            }
            for (d, &b) in out.map_type.iter_mut().zip(bytes) {
                *d = b as c_char;
            }
            out.matrix = mat_to_vdb(index_to_world);
        }
        VdbTransform::Frustum(VdbFrustum {
            bbox_min,
            bbox_max,
            taper,
            depth,
            second_map,
        }) => {
            out.kind = sys::NVDB_MAP_FRUSTUM as i32;
            out.bbox_min = bbox_min.to_array();
            out.bbox_max = bbox_max.to_array();
            out.taper = *taper;
            out.depth = *depth;
            out.matrix = mat_to_vdb(second_map);
        }
    }
    Ok(out)
}

pub(crate) fn meta_from_sys(m: &sys::nvdb_meta) -> Option<MetaValue> {
    let i = m.ints;
    let r = m.reals;
    Some(match m.kind as u32 {
        sys::NVDB_META_STRING => {
            let bytes = if m.str_.is_null() {
                &[][..]
            } else {
                // SAFETY: the shim hands out `str_len` bytes owned by the handle.
                unsafe { std::slice::from_raw_parts(m.str_ as *const u8, m.str_len) }
            };
            MetaValue::String(String::from_utf8_lossy(bytes).into_owned())
        }
        sys::NVDB_META_BOOL => MetaValue::Bool(i[0] != 0),
        sys::NVDB_META_INT32 => MetaValue::Int32(i[0] as i32),
        sys::NVDB_META_INT64 => MetaValue::Int64(i[0]),
        sys::NVDB_META_FLOAT => MetaValue::Float(r[0] as f32),
        sys::NVDB_META_DOUBLE => MetaValue::Double(r[0]),
        sys::NVDB_META_VEC3I => MetaValue::Vec3i(IVec3::new(i[0] as i32, i[1] as i32, i[2] as i32)),
        sys::NVDB_META_VEC3S => MetaValue::Vec3s(Vec3::new(r[0] as f32, r[1] as f32, r[2] as f32)),
        sys::NVDB_META_VEC3D => MetaValue::Vec3d(DVec3::from_array(r)),
        _ => return None,
    })
}

/// Fill a shim metadata record (strings must outlive the call; `name` is NUL-terminated).
pub(crate) fn meta_to_sys(name: &CStr, v: &MetaValue) -> sys::nvdb_meta {
    let mut m = sys::nvdb_meta {
        name: name.as_ptr(),
        ..Default::default()
    };
    let (kind, ints, reals) = match v {
        MetaValue::String(s) => {
            m.str_ = s.as_ptr() as *const c_char;
            m.str_len = s.len();
            (sys::NVDB_META_STRING, [0; 3], [0.0; 3])
        }
        MetaValue::Bool(b) => (sys::NVDB_META_BOOL, [*b as i64, 0, 0], [0.0; 3]),
        MetaValue::Int32(x) => (sys::NVDB_META_INT32, [*x as i64, 0, 0], [0.0; 3]),
        MetaValue::Int64(x) => (sys::NVDB_META_INT64, [*x, 0, 0], [0.0; 3]),
        MetaValue::Float(x) => (sys::NVDB_META_FLOAT, [0; 3], [*x as f64, 0.0, 0.0]),
        MetaValue::Double(x) => (sys::NVDB_META_DOUBLE, [0; 3], [*x, 0.0, 0.0]),
        MetaValue::Vec3i(v) => (sys::NVDB_META_VEC3I, v.as_i64vec3().to_array(), [0.0; 3]),
        MetaValue::Vec3s(v) => (sys::NVDB_META_VEC3S, [0; 3], v.as_dvec3().to_array()),
        MetaValue::Vec3d(v) => (sys::NVDB_META_VEC3D, [0; 3], v.to_array()),
    };
    m.kind = kind as i32;
    m.ints = ints;
    m.reals = reals;
    m
}

impl VdbGrid {
    /// Take ownership of a shim handle and cache its description.
    pub(crate) fn from_handle(ptr: NonNull<sys::nvdb_grid>, source: Option<&Path>) -> Result<Self> {
        let mut grid = VdbGrid {
            ptr,
            name: String::new(),
            value_type: String::new(),
            class: GridClass::Unknown,
            components: 0,
            vector_type: None,
            background: Vec::new(),
            source: source.map(Path::to_path_buf),
        };
        let info = grid.info()?;
        grid.name = c_str(info.name);
        grid.value_type = c_str(info.value_type);
        grid.class = class_from_code(info.grid_class);
        grid.components = info.components.max(0) as usize;
        let vt = c_str(info.vector_type);
        grid.vector_type = (!vt.is_empty()).then_some(vt);
        grid.background = info.background[..grid.components.min(3)].to_vec();
        Ok(grid)
    }

    fn ctx(&self) -> Context<'_> {
        Context {
            file: self.source.as_deref(),
            names: None,
            grid: Some(&self.name),
            value_type: Some(&self.value_type),
        }
    }

    fn info(&self) -> Result<sys::nvdb_grid_info> {
        let mut info = sys::nvdb_grid_info::default();
        let mut st = new_status();
        // SAFETY: valid handle and out-pointers.
        let code = unsafe { sys::nvdb_grid_get_info(self.ptr.as_ptr(), &mut info, &mut st) };
        check(code, &st, self.ctx())?;
        Ok(info)
    }

    pub(crate) fn as_ptr(&self) -> *const sys::nvdb_grid {
        self.ptr.as_ptr()
    }

    /// Error unless the grid holds `float` or `vec3s` values.
    pub fn require_supported(&self) -> Result<()> {
        if components_of(&self.value_type).is_some() && self.components > 0 {
            Ok(())
        } else {
            Err(VdbError::UnsupportedType {
                file: self
                    .source
                    .clone()
                    .unwrap_or_else(|| PathBuf::from("<memory>")),
                grid: self.name.clone(),
                value_type: self.value_type.clone(),
            })
        }
    }

    /// Grid name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// OpenVDB value type name (`"float"`, `"vec3s"`, or another type this bridge refuses).
    pub fn value_type(&self) -> &str {
        &self.value_type
    }

    /// Grid class.
    pub fn class(&self) -> GridClass {
        self.class
    }

    /// `f32` components per voxel: 1 (float), 3 (vec3s), 0 (unsupported type).
    pub fn components(&self) -> usize {
        self.components
    }

    /// Vector type name of vec3 grids (`"invariant"`, `"covariant"`, ...); `None` otherwise.
    pub fn vector_type(&self) -> Option<&str> {
        self.vector_type.as_deref()
    }

    /// Background value (`components` floats).
    pub fn background(&self) -> &[f32] {
        &self.background
    }

    /// File the grid was read from, if any.
    pub fn source(&self) -> Option<&Path> {
        self.source.as_deref()
    }

    /// OpenVDB's statistics: counts, memory and the active index-space bounding box.
    pub fn stats(&self) -> Result<GridStats> {
        let i = self.info()?;
        let min = IVec3::from_array(i.bbox_min);
        let max = IVec3::from_array(i.bbox_max);
        let bbox = Box3i::new(min, max);
        Ok(GridStats {
            active_voxels: i.active_voxels,
            leaf_count: i.leaf_count,
            active_tiles: i.active_tiles,
            inactive_tiles: i.inactive_tiles,
            mem_bytes: i.mem_bytes,
            active_bbox: if bbox.is_empty() { Box3i::EMPTY } else { bbox },
        })
    }

    /// Value range, NaN/infinity counts, exact active box and tile/node counts, computed on
    /// OpenVDB's tree in parallel without copying it (float and vec3s grids).
    pub fn scan(&self) -> Result<ValueScan> {
        self.require_supported()?;
        let mut s = sys::nvdb_grid_scan::default();
        let mut st = new_status();
        // SAFETY: valid handle and out-pointers.
        let code = unsafe { sys::nvdb_grid_scan_values(self.ptr.as_ptr(), &mut s, &mut st) };
        check(code, &st, self.ctx())?;
        let bbox = Box3i::new(IVec3::from_array(s.bbox_min), IVec3::from_array(s.bbox_max));
        let window = Box3i::new(IVec3::from_array(s.window_min), IVec3::from_array(s.window_max));
        Ok(ValueScan {
            active_voxels: s.active_voxels,
            active_bbox: if bbox.is_empty() { Box3i::EMPTY } else { bbox },
            window: if window.is_empty() { Box3i::EMPTY } else { window },
            tiles_by_level: s.tiles_by_level,
            lower_nodes: s.lower_nodes,
            nan: s.nan_count,
            inf: s.inf_count,
            range: (s.has_range != 0).then_some((s.range_min, s.range_max)),
        })
    }

    /// User metadata (no `name`/`class`/`vector_type`/`file_*` entries), in OpenVDB's order.
    pub fn metadata(&self) -> Result<Vec<(String, MetaValue)>> {
        let count = self.info()?.meta_count;
        let mut out = Vec::with_capacity(count);
        for idx in 0..count {
            let mut m = sys::nvdb_meta::default();
            let mut st = new_status();
            // SAFETY: valid handle, index in range, out-pointers valid.
            let code = unsafe { sys::nvdb_grid_get_meta(self.ptr.as_ptr(), idx, &mut m, &mut st) };
            check(code, &st, self.ctx())?;
            if let Some(v) = meta_from_sys(&m) {
                out.push((c_str(m.name), v));
            }
        }
        Ok(out)
    }

    /// The grid's index-to-world transform (column-vector convention, see `VdbTransform`).
    pub fn transform(&self) -> Result<VdbTransform> {
        let mut t = sys::nvdb_transform::default();
        let mut st = new_status();
        // SAFETY: valid handle and out-pointer.
        let code = unsafe { sys::nvdb_grid_get_transform(self.ptr.as_ptr(), &mut t, &mut st) };
        check(code, &st, self.ctx())?;
        Ok(transform_from_sys(&t))
    }

    /// Copy the whole grid (leaves, tiles, description) into plain buffers.
    pub fn to_raw(&self) -> Result<RawGrid> {
        self.require_supported()?;
        let info = self.info()?;
        let c = self.components;
        let n = info.leaf_count as usize;
        let mut origins = vec![IVec3::ZERO; n];
        let mut values = vec![0.0f32; n * LEAF_VOXELS * c];
        let mut masks = vec![0u64; n * LEAF_MASK_WORDS];
        let mut st = new_status();
        // SAFETY: buffers are sized for `n` leaves of `c` components as the shim requires.
        let code = unsafe {
            sys::nvdb_grid_copy_leaves(
                self.ptr.as_ptr(),
                n,
                origins.as_mut_ptr() as *mut i32,
                values.as_mut_ptr(),
                masks.as_mut_ptr(),
                &mut st,
            )
        };
        check(code, &st, self.ctx())?;
        let tiles = self.tiles()?;
        Ok(RawGrid {
            name: self.name.clone(),
            value_type: self.value_type.clone(),
            components: c,
            class: self.class,
            vector_type: self.vector_type.clone(),
            background: self.background.clone(),
            transform: self.transform()?,
            leaf_origins: origins,
            leaf_values: values,
            leaf_masks: masks,
            tiles,
            metadata: self.metadata()?,
        })
    }

    /// The non-leaf tiles: every active one and the inactive ones whose value is not the
    /// background (bit for bit).
    pub fn tiles(&self) -> Result<Vec<RawTile>> {
        self.require_supported()?;
        let info = self.info()?;
        let c = self.components;
        let mut st = new_status();
        let t = info.tile_count as usize;
        let mut t_origins = vec![IVec3::ZERO; t];
        let mut t_dims = vec![0i32; t];
        let mut t_values = vec![0.0f32; t * c];
        let mut t_active = vec![0u8; t];
        // SAFETY: buffers are sized for `t` tiles of `c` components.
        let code = unsafe {
            sys::nvdb_grid_copy_tiles(
                self.ptr.as_ptr(),
                t,
                t_origins.as_mut_ptr() as *mut i32,
                t_dims.as_mut_ptr(),
                t_values.as_mut_ptr(),
                t_active.as_mut_ptr(),
                &mut st,
            )
        };
        check(code, &st, self.ctx())?;
        Ok((0..t)
            .map(|i| {
                let mut value = [0.0f32; 3];
                value[..c].copy_from_slice(&t_values[i * c..(i + 1) * c]);
                RawTile {
                    origin: t_origins[i],
                    dim: t_dims[i],
                    value,
                    active: t_active[i] != 0,
                }
            })
            .collect())
    }

    /// Union of the index boxes of every leaf node (`Box3i::EMPTY` when there is none).
    pub fn leaf_bounds(&self) -> Result<Box3i> {
        self.require_supported()?;
        let (mut lo, mut hi) = ([0i32; 3], [0i32; 3]);
        let mut st = new_status();
        // SAFETY: valid handle; both out-arrays hold 3 int32.
        let code = unsafe {
            sys::nvdb_grid_leaf_bounds(self.ptr.as_ptr(), lo.as_mut_ptr(), hi.as_mut_ptr(), &mut st)
        };
        check(code, &st, self.ctx())?;
        let b = Box3i::new(IVec3::from_array(lo), IVec3::from_array(hi));
        Ok(if b.is_empty() { Box3i::EMPTY } else { b })
    }

    /// Checks that `n` leaves' buffers (origins, value and mask lengths) have the layout of
    /// `RawGrid` for this grid's value type (and that the type is one nimbus converts).
    fn check_leaf_buffers(
        &self,
        call: &str,
        origins: usize,
        values: &[impl AsRef<[f32]>],
        masks: &[impl AsRef<[u64]>],
    ) -> Result<()> {
        self.require_supported()?;
        let n = values.len();
        let len = LEAF_VOXELS * self.components;
        if origins != n
            || masks.len() != n
            || values.iter().any(|v| v.as_ref().len() != len)
            || masks.iter().any(|m| m.as_ref().len() != LEAF_MASK_WORDS)
        {
            return Err(VdbError::InvalidArgument {
                message: format!("{call} buffers do not match the leaf count and layout"),
            });
        }
        Ok(())
    }

    /// Move up to `values.len()` leaves out of the grid (tree order) into the caller's buffers
    /// (`512·components` values and 8 mask words each, layout of `RawGrid`) and free them in
    /// OpenVDB; returns how many were moved (0: none left). Afterwards the handle holds a
    /// different grid (fewer leaves): read its statistics and tiles first.
    pub fn move_leaves(
        &mut self,
        origins: &mut [IVec3],
        values: &mut [&mut [f32]],
        masks: &mut [&mut [u64]],
    ) -> Result<usize> {
        let n = values.len();
        self.check_leaf_buffers("move_leaves", origins.len(), values, masks)?;
        let value_ptrs: Vec<*mut f32> = values.iter_mut().map(|v| v.as_mut_ptr()).collect();
        let mask_ptrs: Vec<*mut u64> = masks.iter_mut().map(|m| m.as_mut_ptr()).collect();
        let mut moved = 0usize;
        let mut st = new_status();
        // SAFETY: `&mut self` gives exclusive use of the handle; `origins` holds 3·n int32 and
        // each of the n value/mask pointers addresses a buffer of the checked length, all
        // borrowed mutably for the call.
        let code = unsafe {
            sys::nvdb_grid_move_leaves(
                self.ptr.as_ptr(),
                n,
                origins.as_mut_ptr() as *mut i32,
                value_ptrs.as_ptr(),
                mask_ptrs.as_ptr(),
                &mut moved,
                &mut st,
            )
        };
        check(code, &st, self.ctx())?;
        Ok(moved)
    }

    /// Add leaves to a grid being built (layout of `RawGrid`: `512·components` values and 8
    /// mask words each); with `skip_background`, leaves with no active voxel and only
    /// background values are left out.
    pub fn add_leaves(
        &mut self,
        origins: &[IVec3],
        values: &[&[f32]],
        masks: &[&[u64]],
        skip_background: bool,
    ) -> Result<()> {
        let n = values.len();
        self.check_leaf_buffers("add_leaves", origins.len(), values, masks)?;
        let value_ptrs: Vec<*const f32> = values.iter().map(|v| v.as_ptr()).collect();
        let mask_ptrs: Vec<*const u64> = masks.iter().map(|m| m.as_ptr()).collect();
        let mut st = new_status();
        // SAFETY: `&mut self` gives exclusive use of the handle; `origins` holds 3·n int32 and
        // each pointer addresses a buffer of the checked length that outlives the call.
        let code = unsafe {
            sys::nvdb_grid_add_leaves(
                self.ptr.as_ptr(),
                n,
                origins.as_ptr() as *const i32,
                value_ptrs.as_ptr(),
                mask_ptrs.as_ptr(),
                skip_background as i32,
                &mut st,
            )
        };
        check(code, &st, self.ctx())
    }

    /// Add non-leaf tiles to a grid being built (dims 8, 128 or 4096, origins multiples of them).
    pub fn add_tiles(&mut self, tiles: &[RawTile]) -> Result<()> {
        self.require_supported()?;
        let c = self.components;
        let origins: Vec<IVec3> = tiles.iter().map(|t| t.origin).collect();
        let dims: Vec<i32> = tiles.iter().map(|t| t.dim).collect();
        let values: Vec<f32> = tiles.iter().flat_map(|t| t.value[..c].iter().copied()).collect();
        let active: Vec<u8> = tiles.iter().map(|t| t.active as u8).collect();
        let mut st = new_status();
        // SAFETY: exclusive handle; the four arrays hold `len` tiles of `c` components.
        let code = unsafe {
            sys::nvdb_grid_add_tiles(
                self.ptr.as_ptr(),
                tiles.len(),
                origins.as_ptr() as *const i32,
                dims.as_ptr(),
                values.as_ptr(),
                active.as_ptr(),
                &mut st,
            )
        };
        check(code, &st, self.ctx())
    }

    /// Build an OpenVDB grid from plain buffers (tiles stay tiles).
    pub fn from_raw(raw: &RawGrid) -> Result<VdbGrid> {
        init()?;
        let bad = |message: String| Err(VdbError::InvalidArgument { message });
        let Some(c) = components_of(&raw.value_type) else {
            return Err(VdbError::UnsupportedType {
                file: PathBuf::from("<memory>"),
                grid: raw.name.clone(),
                value_type: raw.value_type.clone(),
            });
        };
        let n = raw.leaf_origins.len();
        if raw.components != c {
            return bad(format!(
                "value type {} has {c} components, not {}",
                raw.value_type, raw.components
            ));
        }
        if raw.background.len() != c {
            return bad(format!(
                "background has {} components, expected {c}",
                raw.background.len()
            ));
        }
        if raw.leaf_values.len() != n * LEAF_VOXELS * c {
            return bad(format!(
                "{} leaf values for {n} leaves of {c} components",
                raw.leaf_values.len()
            ));
        }
        if raw.leaf_masks.len() != n * LEAF_MASK_WORDS {
            return bad(format!(
                "{} mask words for {n} leaves",
                raw.leaf_masks.len()
            ));
        }

        let name = cstring(&raw.name, "grid name")?;
        let value_type = cstring(&raw.value_type, "value type")?;
        let vector_type = match &raw.vector_type {
            Some(v) if c == 3 => Some(cstring(v, "vector type")?),
            _ => None,
        };
        let meta_names = raw
            .metadata
            .iter()
            .map(|(k, _)| cstring(k, "metadata name"))
            .collect::<Result<Vec<_>>>()?;
        let meta: Vec<sys::nvdb_meta> = raw
            .metadata
            .iter()
            .zip(&meta_names)
            .map(|((_, v), k)| meta_to_sys(k, v))
            .collect();
        let mut background = [0.0f32; 3];
        background[..c].copy_from_slice(&raw.background);
        let desc = sys::nvdb_grid_desc {
            name: name.as_ptr(),
            value_type: value_type.as_ptr(),
            grid_class: class_code(raw.class),
            vector_type: vector_type
                .as_ref()
                .map_or(std::ptr::null(), |v| v.as_ptr()),
            background,
            transform: transform_to_sys(&raw.transform)?,
            meta: meta.as_ptr(),
            meta_count: meta.len(),
        };

        let t = raw.tiles.len();
        let t_origins: Vec<IVec3> = raw.tiles.iter().map(|t| t.origin).collect();
        let t_dims: Vec<i32> = raw.tiles.iter().map(|t| t.dim).collect();
        let t_values: Vec<f32> = raw
            .tiles
            .iter()
            .flat_map(|t| t.value[..c].iter().copied())
            .collect();
        let t_active: Vec<u8> = raw.tiles.iter().map(|t| t.active as u8).collect();

        let mut out: *mut sys::nvdb_grid = std::ptr::null_mut();
        let mut st = new_status();
        // SAFETY: every buffer has the length the shim expects for `n` leaves and `t` tiles, and
        // all strings referenced by `desc` and `meta` outlive the call.
        let code = unsafe {
            sys::nvdb_grid_create(
                &desc,
                n,
                raw.leaf_origins.as_ptr() as *const i32,
                raw.leaf_values.as_ptr(),
                raw.leaf_masks.as_ptr(),
                t,
                t_origins.as_ptr() as *const i32,
                t_dims.as_ptr(),
                t_values.as_ptr(),
                t_active.as_ptr(),
                &mut out,
                &mut st,
            )
        };
        let ctx = Context {
            grid: Some(&raw.name),
            value_type: Some(&raw.value_type),
            ..Default::default()
        };
        check(code, &st, ctx)?;
        let ptr = NonNull::new(out).ok_or_else(|| VdbError::Openvdb {
            message: "shim returned no grid".into(),
        })?;
        VdbGrid::from_handle(ptr, None)
    }

    /// Map world-space points to OpenVDB index space through the grid's own transform.
    pub fn world_to_index(&self, world: &[DVec3]) -> Result<Vec<DVec3>> {
        let mut out = vec![DVec3::ZERO; world.len()];
        let mut st = new_status();
        // SAFETY: `world` and `out` both hold `len` points of 3 doubles.
        let code = unsafe {
            sys::nvdb_grid_world_to_index(
                self.ptr.as_ptr(),
                world.len(),
                world.as_ptr() as *const f64,
                out.as_mut_ptr() as *mut f64,
                &mut st,
            )
        };
        check(code, &st, self.ctx())?;
        Ok(out)
    }

    /// Map OpenVDB index-space points to world space through the grid's own transform.
    pub fn index_to_world(&self, index: &[DVec3]) -> Result<Vec<DVec3>> {
        let mut out = vec![DVec3::ZERO; index.len()];
        let mut st = new_status();
        // SAFETY: `index` and `out` both hold `len` points of 3 doubles.
        let code = unsafe {
            sys::nvdb_grid_index_to_world(
                self.ptr.as_ptr(),
                index.len(),
                index.as_ptr() as *const f64,
                out.as_mut_ptr() as *mut f64,
                &mut st,
            )
        };
        check(code, &st, self.ctx())?;
        Ok(out)
    }

    /// Values (`components` floats each) and active states at index voxels `ijk`, read with
    /// one OpenVDB `ValueAccessor` (`probeValue`). `values.len()` must be
    /// `ijk.len() * components`, `active` (if given) `ijk.len()`.
    pub fn get_values_into(
        &self,
        ijk: &[IVec3],
        values: &mut [f32],
        active: Option<&mut [u8]>,
    ) -> Result<()> {
        self.require_supported()?;
        if values.len() != ijk.len() * self.components
            || active.as_ref().is_some_and(|a| a.len() != ijk.len())
        {
            return Err(VdbError::InvalidArgument {
                message: "get_values buffers do not match the voxel count".into(),
            });
        }
        let mut st = new_status();
        let active_ptr = active.map_or(std::ptr::null_mut(), |a| a.as_mut_ptr());
        // SAFETY: buffer sizes checked above.
        let code = unsafe {
            sys::nvdb_grid_get_values(
                self.ptr.as_ptr(),
                ijk.len(),
                ijk.as_ptr() as *const i32,
                values.as_mut_ptr(),
                active_ptr,
                &mut st,
            )
        };
        check(code, &st, self.ctx())
    }

    /// Values (`components` floats per voxel) and active flags at index voxels `ijk`.
    pub fn get_values(&self, ijk: &[IVec3]) -> Result<(Vec<f32>, Vec<bool>)> {
        let mut values = vec![0.0; ijk.len() * self.components];
        let mut active = vec![0u8; ijk.len()];
        self.get_values_into(ijk, &mut values, Some(&mut active))?;
        Ok((values, active.into_iter().map(|a| a != 0).collect()))
    }

    /// Trilinear samples (`tools::BoxSampler`) at OpenVDB index-space points, `components`
    /// floats per point, written into `out` (length `index.len() * components`).
    pub fn sample_box_into(&self, index: &[DVec3], out: &mut [f32]) -> Result<()> {
        self.require_supported()?;
        if out.len() != index.len() * self.components {
            return Err(VdbError::InvalidArgument {
                message: "sample buffer does not match the point count".into(),
            });
        }
        let mut st = new_status();
        // SAFETY: `index` holds `len` points, `out` `len * components` floats.
        let code = unsafe {
            sys::nvdb_grid_sample_box(
                self.ptr.as_ptr(),
                index.len(),
                index.as_ptr() as *const f64,
                out.as_mut_ptr(),
                &mut st,
            )
        };
        check(code, &st, self.ctx())
    }

    /// Trilinear samples (`tools::BoxSampler`) at OpenVDB index-space points.
    pub fn sample_box(&self, index: &[DVec3]) -> Result<Vec<f32>> {
        let mut out = vec![0.0; index.len() * self.components];
        self.sample_box_into(index, &mut out)?;
        Ok(out)
    }
}

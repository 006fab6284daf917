//! OpenVDB point grids and point rasterizers (`ffi/nimbus_points.{h,cpp}`): PointDataGrid files
//! in and out, and OpenVDB's `rasterizeTrilinear` and `FrustumRasterizer` for cross-checking
//! nimbus's splats. Rasters come back through a `.vdb` file, read with `read_file`.

use super::error::{Context, Result, VdbError, check, new_status};
use super::{init, sys};
use glam::{DVec3, IVec3};
use std::ffi::{CString, c_char, c_int};
use std::path::Path;

// Declarations of ffi/nimbus_points.h (written by hand: plain C functions over the
// bindgen-generated nvdb_status).
unsafe extern "C" {
    fn nvdbp_write_points_codec(
        path: *const c_char,
        grid: *const c_char,
        p: *const f64,
        n: usize,
        voxel_size: f64,
        density: *const f32,
        v: *const f32,
        pscale: *const f32,
        codec: c_int,
        compact: c_int,
        status: *mut sys::nvdb_status,
    ) -> c_int;
    fn nvdbp_open_points(path: *const c_char, grid: *const c_char, out: *mut *mut OpenPoints, n: *mut u64, has: *mut u32, status: *mut sys::nvdb_status) -> c_int;
    fn nvdbp_copy_points(pts: *const OpenPoints, p: *mut f64, density: *mut f32, v: *mut f32, pscale: *mut f32, cd: *mut f32, status: *mut sys::nvdb_status) -> c_int;
    fn nvdbp_close_points(pts: *mut OpenPoints);
    fn nvdbp_points_leaves(pts: *mut OpenPoints, want: u32, out: *mut RawLeaf, n_leaves: u64, decoded: *mut u64, status: *mut sys::nvdb_status) -> c_int;
    fn nvdbp_copy_points_f64(pts: *const OpenPoints, p: *mut f64, density: *mut f64, v: *mut f64, pscale: *mut f64, cd: *mut f64, status: *mut sys::nvdb_status) -> c_int;
    fn nvdbp_points_layout(
        pts: *const OpenPoints,
        leaves: *mut u64,
        origins: *mut i32,
        first: *mut u64,
        uniform: *mut c_int,
        voxel_size: *mut f64,
        translation: *mut f64,
        status: *mut sys::nvdb_status,
    ) -> c_int;
    fn nvdbp_rasterize_trilinear(
        in_path: *const c_char,
        grid: *const c_char,
        attr: *const c_char,
        out_path: *const c_char,
        out_grid: *const c_char,
        status: *mut sys::nvdb_status,
    ) -> c_int;
    fn nvdbp_frustum_accumulate(
        in_path: *const c_char,
        grid: *const c_char,
        attr: *const c_char,
        use_radius: c_int,
        motion_blur: c_int,
        fps: f32,
        shutter_start: f32,
        shutter_end: f32,
        samples: c_int,
        out_path: *const c_char,
        out_grid: *const c_char,
        status: *mut sys::nvdb_status,
    ) -> c_int;
    fn nvdbp_time_rasterize(
        in_path: *const c_char,
        grid: *const c_char,
        attr: *const c_char,
        mode: c_int,
        fps: f32,
        read_seconds: *mut f64,
        seconds: *mut f64,
        sum: *mut f64,
        status: *mut sys::nvdb_status,
    ) -> c_int;
    fn nvdbp_time_build_rasterize(
        p: *const f64,
        n: usize,
        voxel_size: f64,
        density: *const f32,
        v: *const f32,
        pscale: *const f32,
        attr: *const c_char,
        mode: c_int,
        fps: f32,
        build_seconds: *mut f64,
        raster_seconds: *mut f64,
        sum: *mut f64,
        status: *mut sys::nvdb_status,
    ) -> c_int;
    fn nvdbp_particles_to_level_set(
        p: *const f64,
        r: *const f64,
        n: usize,
        voxel_size: f64,
        half_width: f64,
        out_path: *const c_char,
        out_grid: *const c_char,
        status: *mut sys::nvdb_status,
    ) -> c_int;
}

/// The shim's opaque `nvdbp_points` (a point grid read once).
#[repr(C)]
struct OpenPoints {
    _private: [u8; 0],
}

/// The shim's `nvdbp_leaf`: one leaf's arrays, read in place.
#[repr(C)]
#[derive(Clone, Copy)]
struct RawLeaf {
    origin: [i32; 3],
    count: u32,
    offsets: *const u32,
    p: *const f32,
    density: *const f32,
    v: *const f32,
}

/// Owns an `nvdbp_points` and frees it on drop.
struct OpenGuard(*mut OpenPoints);

impl Drop for OpenGuard {
    fn drop(&mut self) {
        // SAFETY: the pointer came from nvdbp_open_points (or is NULL, which the shim accepts)
        // and is freed once, here.
        unsafe { nvdbp_close_points(self.0) }
    }
}

fn cs(s: &str) -> Result<CString> {
    CString::new(s).map_err(|_| VdbError::InvalidArgument { message: format!("'{s}' contains a NUL byte") })
}

fn cpath(p: &Path) -> Result<CString> {
    use std::os::unix::ffi::OsStrExt;
    CString::new(p.as_os_str().as_bytes()).map_err(|_| VdbError::InvalidArgument { message: format!("path {} contains a NUL byte", p.display()) })
}

fn ctx<'a>(file: &'a Path, grid: &'a str) -> Context<'a> {
    Context { file: Some(file), names: None, grid: Some(grid), value_type: None }
}

/// Points as OpenVDB stores them: world positions and optional `density`, `v`, `pscale`, `Cd`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct VdbPoints {
    /// World positions (f64 triples).
    pub p: Vec<[f64; 3]>,
    /// `density` per point.
    pub density: Option<Vec<f32>>,
    /// `v` per point (world units per second).
    pub v: Option<Vec<[f32; 3]>>,
    /// `pscale` per point.
    pub pscale: Option<Vec<f32>>,
    /// `Cd` per point.
    pub cd: Option<Vec<[f32; 3]>>,
}

/// Write `pts` as PointDataGrid `grid` (linear transform of `voxel_size`) to `path`.
pub fn write_points(path: &Path, grid: &str, pts: &VdbPoints, voxel_size: f64) -> Result<()> {
    write_points_with(path, grid, pts, voxel_size, PositionCodec::Null, false)
}

/// How [`write_points_with`] stores positions (OpenVDB's attribute codecs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PositionCodec {
    /// 32-bit floats (`NullCodec`).
    Null = 0,
    /// 16-bit floats (`TruncateCodec`).
    Truncate = 1,
    /// 16-bit fixed point over the voxel (`FixedPointCodec<false, PositionRange>`).
    Fixed16 = 2,
    /// 8-bit fixed point over the voxel (`FixedPointCodec<true, PositionRange>`).
    Fixed8 = 3,
}

/// [`write_points`] with the positions stored by `codec`, and with `compact` every attribute whose
/// values are all equal stored as one uniform value (OpenVDB's `compactAttributes`).
pub fn write_points_with(path: &Path, grid: &str, pts: &VdbPoints, voxel_size: f64, codec: PositionCodec, compact: bool) -> Result<()> {
    init()?;
    let n = pts.p.len();
    let bad = |what: &str, len: usize| VdbError::InvalidArgument { message: format!("{what} has {len} values for {n} points") };
    if let Some(d) = &pts.density
        && d.len() != n
    {
        return Err(bad("density", d.len()));
    }
    if let Some(d) = &pts.v
        && d.len() != n
    {
        return Err(bad("v", d.len()));
    }
    if let Some(d) = &pts.pscale
        && d.len() != n
    {
        return Err(bad("pscale", d.len()));
    }
    let (cp, cg) = (cpath(path)?, cs(grid)?);
    let mut st = new_status();
    // SAFETY: every buffer holds `n` records of the documented width (checked above) and
    // outlives the call; optional ones are NULL when absent.
    let code = unsafe {
        nvdbp_write_points_codec(
            cp.as_ptr(),
            cg.as_ptr(),
            pts.p.as_ptr().cast(),
            n,
            voxel_size,
            pts.density.as_ref().map_or(std::ptr::null(), |d| d.as_ptr()),
            pts.v.as_ref().map_or(std::ptr::null(), |d| d.as_ptr().cast()),
            pts.pscale.as_ref().map_or(std::ptr::null(), |d| d.as_ptr()),
            codec as c_int,
            compact as c_int,
            &mut st,
        )
    };
    check(code, &st, ctx(path, grid))
}

/// Open PointDataGrid `grid` of `path` in the shim: the open grid, its point count and the
/// attribute flags (`1` density, `2` v, `4` pscale, `8` Cd).
fn open_points(path: &Path, grid: &str) -> Result<(OpenGuard, usize, u32)> {
    init()?;
    let (cp, cg) = (cpath(path)?, cs(grid)?);
    let (mut n, mut has) = (0u64, 0u32);
    let mut raw: *mut OpenPoints = std::ptr::null_mut();
    let mut st = new_status();
    // SAFETY: valid C strings and out-pointers that outlive the call.
    let code = unsafe { nvdbp_open_points(cp.as_ptr(), cg.as_ptr(), &mut raw, &mut n, &mut has, &mut st) };
    let open = OpenGuard(raw);
    check(code, &st, ctx(path, grid))?;
    let len = usize::try_from(n).map_err(|_| VdbError::InvalidArgument { message: format!("{} has {n} points, more than this machine can address", path.display()) })?;
    Ok((open, len, has))
}

/// Read PointDataGrid `grid` of `path` (points in OpenVDB's leaf order, world positions): the
/// file is read once and the points are copied in one parallel pass over its leaves.
pub fn read_points(path: &Path, grid: &str) -> Result<VdbPoints> {
    let (open, len, has) = open_points(path, grid)?;
    let mut out = VdbPoints {
        p: vec![[0.0; 3]; len],
        density: (has & 1 != 0).then(|| vec![0.0; len]),
        v: (has & 2 != 0).then(|| vec![[0.0; 3]; len]),
        pscale: (has & 4 != 0).then(|| vec![0.0; len]),
        cd: (has & 8 != 0).then(|| vec![[0.0; 3]; len]),
    };
    let mut st = new_status();
    // SAFETY: `open.0` is the live grid opened above; the buffers hold `len` records of the
    // documented widths, `len` being that grid's point count, and outlive the call.
    let code = unsafe {
        nvdbp_copy_points(
            open.0,
            out.p.as_mut_ptr().cast(),
            out.density.as_mut().map_or(std::ptr::null_mut(), |d| d.as_mut_ptr()),
            out.v.as_mut().map_or(std::ptr::null_mut(), |d| d.as_mut_ptr().cast()),
            out.pscale.as_mut().map_or(std::ptr::null_mut(), |d| d.as_mut_ptr()),
            out.cd.as_mut().map_or(std::ptr::null_mut(), |d| d.as_mut_ptr().cast()),
            &mut st,
        )
    };
    check(code, &st, ctx(path, grid))?;
    Ok(out)
}

/// A point grid's leaves in the order [`read_points_f64`] copies them: leaf `k` holds points
/// `first[k]..first[k + 1]` and has its origin (index coordinates) at `origins[k]`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointLeaves {
    /// Leaf origins, index coordinates (multiples of 8).
    pub origins: Vec<IVec3>,
    /// First point of each leaf, then the point count (`origins.len() + 1` entries).
    pub first: Vec<u64>,
}

/// A uniform linear transform (scale, optionally + translation): index `i` is centred on
/// `translation + i · voxel_size` (world units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointLattice {
    /// Voxel edge, world units.
    pub voxel_size: f64,
    /// World position of index (0, 0, 0)'s centre.
    pub translation: DVec3,
}

/// Points as [`read_points_f64`] returns them: world positions and attributes widened to f64,
/// with the file's leaves and, when its transform is a uniform scale (+ translation), its lattice.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct VdbPointsF64 {
    /// World positions.
    pub p: Vec<DVec3>,
    /// `density` per point.
    pub density: Option<Vec<f64>>,
    /// `v` per point (world units per second).
    pub v: Option<Vec<DVec3>>,
    /// `pscale` per point (world units).
    pub pscale: Option<Vec<f64>>,
    /// `Cd` per point.
    pub cd: Option<Vec<DVec3>>,
    /// The leaves, in the order of the points.
    pub leaves: PointLeaves,
    /// The transform's lattice (`None` unless a uniform scale, optionally + translation).
    pub lattice: Option<PointLattice>,
}

/// Read PointDataGrid `grid` of `path` as [`read_points`] does, every value widened to f64 by
/// the shim as it copies (no second pass), with the leaves and the lattice.
pub fn read_points_f64(path: &Path, grid: &str) -> Result<VdbPointsF64> {
    let (open, len, has) = open_points(path, grid)?;
    copy_points_f64(&open, len, has, path, grid)
}

/// The leaf count of an open grid, and its lattice when its transform is a uniform scale (+ translation).
fn layout(open: &OpenGuard, path: &Path, grid: &str) -> Result<(usize, Option<PointLattice>)> {
    let (mut nl, mut uniform, mut h, mut t) = (0u64, 0 as c_int, 0.0f64, [0.0f64; 3]);
    let mut st = new_status();
    // SAFETY: the live grid and out-pointers that outlive the call; NULL arrays ask for the count.
    let code = unsafe { nvdbp_points_layout(open.0, &mut nl, std::ptr::null_mut(), std::ptr::null_mut(), &mut uniform, &mut h, t.as_mut_ptr(), &mut st) };
    check(code, &st, ctx(path, grid))?;
    let nl = usize::try_from(nl).map_err(|_| VdbError::InvalidArgument { message: format!("{} has {nl} leaves", path.display()) })?;
    Ok((nl, (uniform != 0).then_some(PointLattice { voxel_size: h, translation: DVec3::from_array(t) })))
}

/// [`read_points_f64`] of a grid already open: the copy into f64 buffers, the leaves, the lattice.
fn copy_points_f64(open: &OpenGuard, len: usize, has: u32, path: &Path, grid: &str) -> Result<VdbPointsF64> {
    // Uninitialised buffers the shim fills (no pass to zero them first); their lengths are set
    // once it has written every entry.
    let mut p: Vec<DVec3> = Vec::with_capacity(len);
    let mut density: Option<Vec<f64>> = (has & 1 != 0).then(|| Vec::with_capacity(len));
    let mut v: Option<Vec<DVec3>> = (has & 2 != 0).then(|| Vec::with_capacity(len));
    let mut pscale: Option<Vec<f64>> = (has & 4 != 0).then(|| Vec::with_capacity(len));
    let mut cd: Option<Vec<DVec3>> = (has & 8 != 0).then(|| Vec::with_capacity(len));
    let mut st = new_status();
    // SAFETY: `open.0` is the live grid opened above; each buffer has room for `len` records of the
    // documented widths (`DVec3` is `repr(C)`, three f64), `len` being that grid's point count, and
    // outlives the call.
    let code = unsafe {
        nvdbp_copy_points_f64(
            open.0,
            p.as_mut_ptr().cast(),
            density.as_mut().map_or(std::ptr::null_mut(), |d| d.as_mut_ptr()),
            v.as_mut().map_or(std::ptr::null_mut(), |d| d.as_mut_ptr().cast()),
            pscale.as_mut().map_or(std::ptr::null_mut(), |d| d.as_mut_ptr()),
            cd.as_mut().map_or(std::ptr::null_mut(), |d| d.as_mut_ptr().cast()),
            &mut st,
        )
    };
    check(code, &st, ctx(path, grid))?;
    // SAFETY: on success the shim has written all `len` records of every buffer it was given
    // (every point of every leaf: the leaves' first points partition 0..n), and each has capacity
    // `len`.
    unsafe {
        p.set_len(len);
        for b in [density.as_mut(), pscale.as_mut()].into_iter().flatten() {
            b.set_len(len);
        }
        for b in [v.as_mut(), cd.as_mut()].into_iter().flatten() {
            b.set_len(len);
        }
    }
    let (nl, lattice) = layout(open, path, grid)?;
    let (mut uniform, mut h, mut t) = (0 as c_int, 0.0f64, [0.0f64; 3]);
    let mut origins = vec![[0i32; 3]; nl];
    let mut first = vec![0u64; nl + 1];
    let mut st = new_status();
    // SAFETY: `origins` holds 3 ints and `first` one entry per leaf plus one, the count the shim
    // reported for this grid just above; both outlive the call.
    let mut nl_again = nl as u64;
    let code = unsafe { nvdbp_points_layout(open.0, &mut nl_again, origins.as_mut_ptr().cast(), first.as_mut_ptr(), &mut uniform, &mut h, t.as_mut_ptr(), &mut st) };
    check(code, &st, ctx(path, grid))?;
    Ok(VdbPointsF64 {
        p,
        density,
        v,
        pscale,
        cd,
        leaves: PointLeaves { origins: origins.into_iter().map(IVec3::from_array).collect(), first },
        lattice,
    })
}

/// One leaf of a point grid read in place ([`PointGridInPlace::leaf`]): OpenVDB's own arrays.
#[derive(Clone, Copy, Debug)]
pub struct PointLeaf<'a> {
    /// Index coordinates of the leaf's voxel (0, 0, 0) (multiples of 8).
    pub origin: IVec3,
    /// End index of each voxel's points, OpenVDB's voxel order (`64 x + 8 y + z`, leaf-local).
    pub offsets: &'a [u32; 512],
    /// Each point's offset from its voxel's centre, voxel units (OpenVDB's `P`).
    pub p: &'a [[f32; 3]],
    /// `density` per point, when asked for and present.
    pub density: Option<&'a [f32]>,
    /// `v` per point (world units per second), when asked for and present.
    pub v: Option<&'a [[f32; 3]]>,
}

/// A PointDataGrid read once and kept in OpenVDB's memory, its leaves handed out in place
/// (offsets, `P` and the asked-for attributes as OpenVDB stores them; arrays stored with another
/// codec or as a uniform value are decoded once by the shim into buffers this handle owns). The
/// grid is freed once, on drop.
pub struct PointGridInPlace {
    open: OpenGuard,
    path: std::path::PathBuf,
    grid: String,
    len: usize,
    has: u32,
    raw: Vec<RawLeaf>,
    lattice: Option<PointLattice>,
    decoded: [u64; 3],
}

// SAFETY: after `open` the grid and the decoded buffers are never written again (every method
// takes `&self` and only reads them), so reading them from several threads is safe, and the one
// `nvdbp_close_points` call runs on drop, from whichever thread owns the handle.
unsafe impl Send for PointGridInPlace {}
// SAFETY: as for `Send`: shared access only reads immutable memory.
unsafe impl Sync for PointGridInPlace {}

impl std::fmt::Debug for PointGridInPlace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PointGridInPlace").field("path", &self.path).field("grid", &self.grid).field("points", &self.len).field("leaves", &self.raw.len()).finish()
    }
}

impl PointGridInPlace {
    /// Read PointDataGrid `grid` of `path` once and list its leaves in place, with `density` when
    /// `density` and `v` when `velocity` (each only if the file has it).
    pub fn open(path: &Path, grid: &str, density: bool, velocity: bool) -> Result<Self> {
        let (open, len, has) = open_points(path, grid)?;
        let (nl, lattice) = layout(&open, path, grid)?;
        let null = RawLeaf { origin: [0; 3], count: 0, offsets: std::ptr::null(), p: std::ptr::null(), density: std::ptr::null(), v: std::ptr::null() };
        let mut raw = vec![null; nl];
        let mut decoded = [0u64; 3];
        let want = density as u32 | (velocity as u32) << 1;
        let mut st = new_status();
        // SAFETY: `open.0` is the live grid opened above and `raw` holds the `nl` entries its
        // layout reported; `decoded` holds 3 counts; all outlive the call.
        let code = unsafe { nvdbp_points_leaves(open.0, want, raw.as_mut_ptr(), nl as u64, decoded.as_mut_ptr(), &mut st) };
        check(code, &st, ctx(path, grid))?;
        Ok(PointGridInPlace { open, path: path.to_path_buf(), grid: grid.to_string(), len, has: has & want, raw, lattice, decoded })
    }

    /// Points in the grid.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the grid has no points.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Leaves in the grid.
    pub fn leaf_count(&self) -> usize {
        self.raw.len()
    }

    /// The file read.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The transform's lattice (`None` unless a uniform scale, optionally + translation).
    pub fn lattice(&self) -> Option<PointLattice> {
        self.lattice
    }

    /// Whether the leaves carry `density` (asked for and present).
    pub fn has_density(&self) -> bool {
        self.has & 1 != 0
    }

    /// Whether the leaves carry `v` (asked for and present).
    pub fn has_velocity(&self) -> bool {
        self.has & 2 != 0
    }

    /// Leaves whose `P`, `density` and `v` arrays were decoded into a copy (not stored raw).
    pub fn decoded_leaves(&self) -> [u64; 3] {
        self.decoded
    }

    /// Leaf `k` (in the grid's order), its arrays in place.
    pub fn leaf(&self, k: usize) -> PointLeaf<'_> {
        let r = &self.raw[k];
        let n = r.count as usize;
        if n == 0 {
            // An empty leaf's arrays may be empty buffers without an address.
            // SAFETY: as below, for the offsets alone.
            let offsets = unsafe { &*r.offsets.cast::<[u32; 512]>() };
            return PointLeaf { origin: IVec3::from_array(r.origin), offsets, p: &[], density: self.has_density().then_some(&[][..]), v: self.has_velocity().then_some(&[][..]) };
        }
        // SAFETY: the shim filled entry `k` with pointers into this grid's leaf `k` (or into the
        // handle's decoded buffers), alive until `self.open` drops; it checked that the offsets
        // are 512 non-decreasing values ending at `count` and that every array holds at least
        // `count` values (3 floats each for P and v, `[f32; 3]` being three f32); nothing writes
        // them while `self` lives. Pointers are NULL only for absent attributes.
        unsafe {
            PointLeaf {
                origin: IVec3::from_array(r.origin),
                offsets: &*r.offsets.cast::<[u32; 512]>(),
                p: std::slice::from_raw_parts(r.p.cast::<[f32; 3]>(), n),
                density: (!r.density.is_null()).then(|| std::slice::from_raw_parts(r.density, n)),
                v: (!r.v.is_null()).then(|| std::slice::from_raw_parts(r.v.cast::<[f32; 3]>(), n)),
            }
        }
    }

    /// The same points copied as [`read_points_f64`] returns them (world positions, f64; the
    /// attributes the table carries), from the grid already in memory: the copy path, for what
    /// the in-place splat does not cover.
    pub fn copy_f64(&self) -> Result<VdbPointsF64> {
        copy_points_f64(&self.open, self.len, self.has, &self.path, &self.grid)
    }
}

/// OpenVDB's `points::rasterizeTrilinear` (weighted average) of attribute `attr` of point grid
/// `grid` of `input`, written as float grid `out_grid` to `output`.
pub fn rasterize_trilinear(input: &Path, grid: &str, attr: &str, output: &Path, out_grid: &str) -> Result<()> {
    init()?;
    let (ci, cg, ca, co, cog) = (cpath(input)?, cs(grid)?, cs(attr)?, cpath(output)?, cs(out_grid)?);
    let mut st = new_status();
    // SAFETY: valid C strings.
    let code = unsafe { nvdbp_rasterize_trilinear(ci.as_ptr(), cg.as_ptr(), ca.as_ptr(), co.as_ptr(), cog.as_ptr(), &mut st) };
    check(code, &st, ctx(input, grid))
}

/// Motion blur of [`frustum_accumulate`]: shutter in frames, frames per second, samples.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointBlur {
    /// Shutter open, frames.
    pub open: f32,
    /// Shutter close, frames.
    pub close: f32,
    /// Frames per second.
    pub fps: f32,
    /// Motion samples.
    pub samples: i32,
}

/// OpenVDB's `points::FrustumRasterizer` in accumulate mode on the points' own linear transform:
/// attribute `attr` (`""`: 1 per point) summed per voxel, over spheres of `pscale` with
/// `use_radius`, smeared along `v` with `blur`; written as float grid `out_grid` to `output`.
pub fn frustum_accumulate(input: &Path, grid: &str, attr: &str, use_radius: bool, blur: Option<PointBlur>, output: &Path, out_grid: &str) -> Result<()> {
    init()?;
    let (ci, cg, ca, co, cog) = (cpath(input)?, cs(grid)?, cs(attr)?, cpath(output)?, cs(out_grid)?);
    let b = blur.unwrap_or(PointBlur { open: 0.0, close: 0.0, fps: 24.0, samples: 2 });
    let mut st = new_status();
    // SAFETY: valid C strings.
    let code = unsafe {
        nvdbp_frustum_accumulate(
            ci.as_ptr(),
            cg.as_ptr(),
            ca.as_ptr(),
            use_radius as c_int,
            blur.is_some() as c_int,
            b.fps,
            b.open,
            b.close,
            b.samples,
            co.as_ptr(),
            cog.as_ptr(),
            &mut st,
        )
    };
    check(code, &st, ctx(input, grid))
}

// Declaration of the frustum-target entry point of ffi/nimbus_points.h (issue 11).
unsafe extern "C" {
    fn nvdbp_frustum_accumulate_into(
        in_path: *const c_char,
        grid: *const c_char,
        attr: *const c_char,
        frustum: *const sys::nvdb_transform,
        scale_by_voxel_volume: c_int,
        clip_to_frustum: c_int,
        motion_blur: c_int,
        fps: f32,
        shutter_start: f32,
        shutter_end: f32,
        samples: c_int,
        out_path: *const c_char,
        out_grid: *const c_char,
        status: *mut sys::nvdb_status,
    ) -> c_int;
}

/// Options of [`frustum_accumulate_into`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FrustumAccumulate {
    /// Divide each contribution by OpenVDB's `voxelSize(ijk).product()` (a density, not a mass).
    pub scale_by_voxel_volume: bool,
    /// Drop contributions outside the frustum's index bbox.
    pub clip_to_frustum: bool,
    /// Velocity motion blur (`samples` ≥ 2).
    pub blur: Option<PointBlur>,
}

/// OpenVDB's `points::FrustumRasterizer` in accumulate mode into the frustum transform `frustum`
/// (not the points' own): attribute `attr` (`""`: 1 per point) of point grid `grid` of `input`
/// summed per frustum voxel (each point, or each DDA step of its motion path, into one voxel),
/// written as float grid `out_grid` to `output` on that frustum transform.
pub fn frustum_accumulate_into(input: &Path, grid: &str, attr: &str, frustum: &super::VdbFrustum, opts: FrustumAccumulate, output: &Path, out_grid: &str) -> Result<()> {
    init()?;
    let (ci, cg, ca, co, cog) = (cpath(input)?, cs(grid)?, cs(attr)?, cpath(output)?, cs(out_grid)?);
    let mut xf = sys::nvdb_transform { kind: sys::NVDB_MAP_FRUSTUM as i32, ..Default::default() };
    xf.bbox_min = frustum.bbox_min.to_array();
    xf.bbox_max = frustum.bbox_max.to_array();
    xf.taper = frustum.taper;
    xf.depth = frustum.depth;
    // OpenVDB's row-major, row-vector matrix is glam's column-major, column-vector one element
    // for element (as in `vdb::grid`).
    xf.matrix = frustum.second_map.to_cols_array();
    let b = opts.blur.unwrap_or(PointBlur { open: 0.0, close: 0.0, fps: 24.0, samples: 2 });
    let mut st = new_status();
    // SAFETY: valid C strings and a fully initialised transform that outlive the call.
    let code = unsafe {
        nvdbp_frustum_accumulate_into(
            ci.as_ptr(),
            cg.as_ptr(),
            ca.as_ptr(),
            &xf,
            opts.scale_by_voxel_volume as c_int,
            opts.clip_to_frustum as c_int,
            opts.blur.is_some() as c_int,
            b.fps,
            b.open,
            b.close,
            b.samples,
            co.as_ptr(),
            cog.as_ptr(),
            &mut st,
        )
    };
    check(code, &st, ctx(input, grid))
}

/// OpenVDB's `tools::ParticlesToLevelSet` (minimum radius 0: every sphere is kept): spheres of
/// world centres `p` and radii `r` as a narrow-band level set of `voxel_size` and `half_width`
/// voxels, written as float grid `out_grid` to `output`.
pub fn particles_to_level_set(p: &[[f64; 3]], r: &[f64], voxel_size: f64, half_width: f64, output: &Path, out_grid: &str) -> Result<()> {
    init()?;
    if p.len() != r.len() {
        return Err(VdbError::InvalidArgument { message: format!("{} radii for {} spheres", r.len(), p.len()) });
    }
    if !(voxel_size > 0.0 && voxel_size.is_finite() && half_width >= 1.0 && half_width.is_finite()) {
        return Err(VdbError::InvalidArgument { message: format!("voxel size {voxel_size} and half width {half_width}: need > 0 and ≥ 1") });
    }
    if let Some(k) = (0..p.len()).find(|&k| !(p[k].iter().all(|x| x.is_finite()) && r[k] >= 0.0 && r[k].is_finite())) {
        return Err(VdbError::InvalidArgument { message: format!("sphere {} has centre {:?} and radius {}: need finite, radius ≥ 0", k + 1, p[k], r[k]) });
    }
    let (co, cog) = (cpath(output)?, cs(out_grid)?);
    let mut st = new_status();
    // SAFETY: `p` holds `n` triples and `r` `n` values (lengths checked above), both outlive the
    // call; the strings are valid C strings.
    let code = unsafe { nvdbp_particles_to_level_set(p.as_ptr().cast(), r.as_ptr(), p.len(), voxel_size, half_width, co.as_ptr(), cog.as_ptr(), &mut st) };
    check(code, &st, ctx(output, out_grid))
}

/// Which OpenVDB rasterizer [`time_rasterize`] runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TimedRaster {
    /// `points::rasterizeTrilinear` (weighted average).
    Trilinear = 0,
    /// `FrustumRasterizer`, accumulate, nearest voxel.
    Accumulate = 1,
    /// `FrustumRasterizer`, accumulate, spheres of `pscale`.
    AccumulateRadius = 2,
    /// `FrustumRasterizer`, accumulate, velocity motion blur over one frame.
    AccumulateBlur = 3,
}

/// What [`time_rasterize`] measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReadRasterTimes {
    /// Wall seconds reading the PointDataGrid from the file (OpenVDB's `readGrid`).
    pub read: f64,
    /// Wall seconds of the rasterization alone.
    pub raster: f64,
    /// The sum of the result's active values.
    pub sum: f64,
}

/// For benchmarks: read point grid `grid` of `input`, then rasterize its attribute `attr` with
/// OpenVDB (`fps` sets the blur's shutter of one frame), timing both steps.
pub fn time_rasterize(input: &Path, grid: &str, attr: &str, mode: TimedRaster, fps: f32) -> Result<ReadRasterTimes> {
    init()?;
    let (ci, cg, ca) = (cpath(input)?, cs(grid)?, cs(attr)?);
    let mut t = ReadRasterTimes { read: 0.0, raster: 0.0, sum: 0.0 };
    let mut st = new_status();
    // SAFETY: valid C strings and out-pointers that outlive the call.
    let code = unsafe { nvdbp_time_rasterize(ci.as_ptr(), cg.as_ptr(), ca.as_ptr(), mode as c_int, fps, &mut t.read, &mut t.raster, &mut t.sum, &mut st) };
    check(code, &st, ctx(input, grid))?;
    Ok(t)
}

/// What [`time_build_rasterize`] measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BuildRasterTimes {
    /// Wall seconds building the PointDataGrid from the arrays (index grid, grid, attributes).
    pub build: f64,
    /// Wall seconds of the rasterization alone.
    pub raster: f64,
    /// The sum of the result's active values.
    pub sum: f64,
}

/// For benchmarks: build OpenVDB's PointDataGrid from `pts` in memory (linear transform of
/// `voxel_size`; `Cd` is not used), then rasterize attribute `attr` as [`time_rasterize`] does,
/// timing both steps.
pub fn time_build_rasterize(pts: &VdbPoints, voxel_size: f64, attr: &str, mode: TimedRaster, fps: f32) -> Result<BuildRasterTimes> {
    init()?;
    let n = pts.p.len();
    let short = |what: &str, len: usize| VdbError::InvalidArgument { message: format!("{what} has {len} values for {n} points") };
    for (what, len) in [("density", pts.density.as_ref().map(Vec::len)), ("v", pts.v.as_ref().map(Vec::len)), ("pscale", pts.pscale.as_ref().map(Vec::len))] {
        if let Some(l) = len
            && l != n
        {
            return Err(short(what, l));
        }
    }
    let ca = cs(attr)?;
    let (mut t, mut st) = (BuildRasterTimes { build: 0.0, raster: 0.0, sum: 0.0 }, new_status());
    let opt = |o: Option<*const f32>| o.unwrap_or(std::ptr::null());
    // SAFETY: every buffer holds `n` records of the documented width (checked above) and
    // outlives the call; optional ones are NULL when absent; the out-pointers are valid.
    let code = unsafe {
        nvdbp_time_build_rasterize(
            pts.p.as_ptr().cast(),
            n,
            voxel_size,
            opt(pts.density.as_ref().map(|d| d.as_ptr())),
            opt(pts.v.as_ref().map(|v| v.as_ptr().cast())),
            opt(pts.pscale.as_ref().map(|d| d.as_ptr())),
            ca.as_ptr(),
            mode as c_int,
            fps,
            &mut t.build,
            &mut t.raster,
            &mut t.sum,
            &mut st,
        )
    };
    check(code, &st, Context { file: None, names: None, grid: Some(attr), value_type: None })?;
    Ok(t)
}

//! The modeler: turns primitives into a sparse voxel buffer, allocating only what they touch.
//!
//! 1. **Domain.** The union of the primitives' padded world bounds (noise displacement and the edge
//!    filter included), on a grid of cubic voxels of the requested size (or sized so the longest
//!    axis holds the requested count) whose voxel-space origin is the world origin, so two models
//!    of the same voxel size line up voxel for voxel.
//! 2. **Culling.** With a camera, primitives whose bounds lie wholly outside its view (beyond a
//!    padding in screen units) or beyond its clip depths are dropped before anything is allocated.
//! 3. **Estimate.** Each primitive is binned to the 8³ blocks its bounds overlap; the distinct
//!    blocks bound the memory (a dense block is 2 KiB of values plus 64 B of active bits). Above
//!    the limit the modeler refuses, naming the primitive with the most blocks and a voxel size
//!    that would fit.
//! 4. **Fill.** Blocks are filled in parallel, each summing only the primitives binned to it; a
//!    block whose voxels are all zero is never allocated. Values are computed per voxel centre
//!    from the block's list in a fixed order, so the field is the same for any thread count.
//!
//! [`rasterize_frustum`] targets a frustum buffer (`model::frustum`) instead: the same steps with
//! voxel centres and primitive bounds taken through the frustum mapping.

use super::primitive::Primitive;
use super::ModelError;
use crate::camera::Camera;
use crate::field::{Block, DenseBlock, SparseField};
use crate::geom::{Box3i, box_corners, disc_to_cont3};
use crate::mapping::{FrustumMapping, Mapping, MatrixMapping};
use crate::progress::Observer;
use glam::{DVec3, IVec3};
use rayon::prelude::*;
use rustc_hash::FxHashMap;

/// Voxels of a dense 8³ block.
const BLOCK_VOXELS: usize = 512;
/// Bytes a dense f32 block costs (values and active bits).
pub const BLOCK_BYTES: u64 = (BLOCK_VOXELS * 4 + BLOCK_VOXELS / 8) as u64;
/// Largest voxel-space coordinate magnitude of a domain (keeps block indices well inside i32).
const MAX_INDEX: f64 = (1u64 << 29) as f64;

/// How the buffer's voxel size is chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Resolution {
    /// Voxel edge, world units.
    VoxelSize(f64),
    /// Voxels along the longest axis of the primitives' bounds.
    LongestAxis(u32),
}

/// Settings of one modeling run.
#[derive(Clone, Debug)]
pub struct ModelSettings {
    /// Voxel size or count.
    pub resolution: Resolution,
    /// Refuse to allocate more than this many bytes of blocks.
    pub max_memory: u64,
    /// Cull primitives outside this camera's view (with `cull_padding`).
    pub camera: Option<Camera>,
    /// Padding of the view for culling, as a fraction of the frame (0.1 = 10 % on every side).
    pub cull_padding: f64,
}

impl Default for ModelSettings {
    /// 128 voxels along the longest axis, 8 GiB, no camera, 10 % padding.
    fn default() -> Self {
        ModelSettings { resolution: Resolution::LongestAxis(128), max_memory: 8 << 30, camera: None, cull_padding: 0.1 }
    }
}

/// What a modeling run allocated.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ModelReport {
    /// Primitives given.
    pub primitives: usize,
    /// Primitives culled by the camera.
    pub culled: usize,
    /// Voxel edge used, world units.
    pub voxel_size: f64,
    /// The domain in voxels (index box).
    pub domain: Box3i,
    /// 8³ blocks the primitives' bounds overlap (the estimate's basis).
    pub candidate_blocks: usize,
    /// Blocks allocated (holding a non-zero voxel).
    pub allocated_blocks: usize,
    /// Bytes of the allocated blocks.
    pub allocated_bytes: u64,
    /// Bytes a dense f32 buffer over the domain would take.
    pub dense_bytes: u64,
}

/// The voxel size of `settings` for the primitives' bounds.
fn voxel_size(prims: &[&dyn Primitive], res: Resolution) -> Result<f64, ModelError> {
    match res {
        Resolution::VoxelSize(h) => {
            if h > 0.0 && h.is_finite() {
                Ok(h)
            } else {
                Err(ModelError::Invalid(format!("voxel size {h}: must be positive and finite (e.g. 0.05)")))
            }
        }
        Resolution::LongestAxis(n) => {
            if n == 0 {
                return Err(ModelError::Invalid("resolution 0: give at least 1 voxel along the longest axis".into()));
            }
            let (lo, hi) = union_bounds(prims, 0.0);
            let longest = (hi - lo).max_element();
            let h = longest / n as f64;
            if h > 0.0 && h.is_finite() {
                Ok(h)
            } else {
                Err(ModelError::Invalid(format!("the primitives span {longest} world units: no voxel size fits {n} voxels")))
            }
        }
    }
}

fn union_bounds(prims: &[&dyn Primitive], voxel: f64) -> (DVec3, DVec3) {
    prims.iter().fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(lo, hi), p| {
        let (a, b) = p.world_bounds(voxel);
        (lo.min(a), hi.max(b))
    })
}

/// True when the world box `[lo, hi]` lies wholly outside `cam`'s view padded by `pad` (a fraction
/// of the frame) or beyond its clip depths.
pub fn outside_view(cam: &Camera, lo: DVec3, hi: DVec3, pad: f64) -> bool {
    let s: Vec<DVec3> = box_corners(lo, hi).iter().map(|&c| cam.world_to_screen(c)).collect();
    if s.iter().all(|p| p.z < cam.near()) || s.iter().all(|p| p.z > cam.far()) {
        return true;
    }
    // Corners behind a perspective eye project through it: only test the frame when all are in front.
    if cam.is_perspective() && s.iter().any(|p| p.z <= 0.0) {
        return false;
    }
    let (a, b) = (-pad, 1.0 + pad);
    s.iter().all(|p| p.x < a) || s.iter().all(|p| p.x > b) || s.iter().all(|p| p.y < a) || s.iter().all(|p| p.y > b)
}

/// Index box of the voxels whose centres can lie in the world box `[lo, hi]` (voxel `h`).
fn index_box(lo: DVec3, hi: DVec3, h: f64) -> Result<Box3i, ModelError> {
    let (a, b) = (lo / h, hi / h);
    if !(a.is_finite() && b.is_finite()) || a.abs().max_element() > MAX_INDEX || b.abs().max_element() > MAX_INDEX {
        return Err(ModelError::Invalid(format!(
            "the domain [{lo}, {hi}] at voxel size {h} needs voxel indices beyond ±2^29: use a larger voxel size"
        )));
    }
    Ok(Box3i::new((a - 0.5).floor().as_ivec3(), (b - 0.5).ceil().as_ivec3()))
}

/// Where the modeler rasterizes to: a uniform grid of cubic voxels or a frustum buffer.
enum Target<'a> {
    /// Cubic voxels of edge `h`, voxel-space origin at the world origin.
    Uniform(f64),
    /// A frustum buffer (its extents are the buffer).
    Frustum(&'a FrustumMapping),
}

impl Target<'_> {
    /// Index box of the voxels whose centres can lie in the world box `[lo, hi]`.
    fn index_box(&self, lo: DVec3, hi: DVec3) -> Result<Box3i, ModelError> {
        match self {
            Target::Uniform(h) => index_box(lo, hi, *h),
            Target::Frustum(m) => Ok(super::frustum::frustum_index_box(m, lo, hi)),
        }
    }
    /// World centre of voxel `ijk` and the voxel size the primitives filter with there: on a
    /// frustum the pixel footprint (the longer of the x, y edges), not the longest edge — far
    /// slices are longer than a pixel is wide, and filtering by them blurred the detail the
    /// camera resolves (docs/BENCHMARKS.md, frustum buffers).
    #[inline]
    fn centre(&self, ijk: IVec3) -> (DVec3, f64) {
        match self {
            Target::Uniform(h) => (disc_to_cont3(ijk) * *h, *h),
            Target::Frustum(m) => {
                let ws = m.voxel_to_world(disc_to_cont3(ijk));
                let s = m.voxel_size(ws);
                (ws, s.x.max(s.y))
            }
        }
    }
}

/// The longest voxel edge of a frustum buffer (at the corners of its extents: x, y sizes grow
/// with depth, z sizes are largest at one end).
pub fn frustum_max_voxel(m: &FrustumMapping) -> f64 {
    let (lo, hi) = m.extents().cont_bounds();
    box_corners(lo, hi).iter().map(|vs| m.voxel_size(m.voxel_to_world(*vs)).max_element()).fold(0.0, f64::max)
}

/// Rasterize `prims` (summed) into a sparse density field; see the module doc. `names` label the
/// primitives in errors. Progress goes to `observer` (stage `model`, one unit per block).
pub fn rasterize(
    prims: &[&dyn Primitive],
    names: &[String],
    settings: &ModelSettings,
    observer: &dyn Observer,
) -> Result<(SparseField<f32>, ModelReport), ModelError> {
    let h = voxel_size(prims, settings.resolution)?;
    rasterize_into(prims, names, settings, Target::Uniform(h), h, observer)
}

/// Rasterize `prims` (summed) into a frustum buffer on `map` (`settings.resolution` is unused):
/// voxel centres through the mapping, primitive bounds binned through it
/// ([`super::frustum::frustum_index_box`]), culling and the memory estimate as for
/// [`rasterize`]. Primitives whose bounds miss the buffer count as culled. The report's
/// `voxel_size` is the shortest voxel edge (at the near plane).
pub fn rasterize_frustum(
    prims: &[&dyn Primitive],
    names: &[String],
    settings: &ModelSettings,
    map: &FrustumMapping,
    observer: &dyn Observer,
) -> Result<(SparseField<f32>, ModelReport), ModelError> {
    let hmax = frustum_max_voxel(map);
    if !(hmax > 0.0 && hmax.is_finite()) {
        return Err(ModelError::Invalid(format!("frustum buffer: voxel size {hmax} at its corners is not positive and finite")));
    }
    rasterize_into(prims, names, settings, Target::Frustum(map), hmax, observer)
}

fn rasterize_into(
    prims: &[&dyn Primitive],
    names: &[String],
    settings: &ModelSettings,
    target: Target<'_>,
    h: f64,
    observer: &dyn Observer,
) -> Result<(SparseField<f32>, ModelReport), ModelError> {
    if !(settings.cull_padding >= 0.0 && settings.cull_padding.is_finite()) {
        return Err(ModelError::Invalid(format!("cull padding {}: must be finite and ≥ 0", settings.cull_padding)));
    }
    let all = prims.len();
    let mut kept: Vec<usize> = (0..all)
        .filter(|&i| {
            let (lo, hi) = prims[i].world_bounds(h);
            settings.camera.as_ref().is_none_or(|c| !outside_view(c, lo, hi, settings.cull_padding))
        })
        .collect();
    // Bin each primitive to the blocks its bounds overlap.
    let mut bins: FxHashMap<IVec3, Vec<u32>> = FxHashMap::default();
    let mut domain = Box3i::EMPTY;
    let (mut worst, mut worst_blocks) = (0usize, 0u64);
    let mut missed = Vec::new();
    for &i in &kept {
        let (lo, hi) = prims[i].world_bounds(h);
        let ib = target.index_box(lo, hi)?;
        if ib.is_empty() {
            missed.push(i);
            continue;
        }
        domain = domain.union(&ib);
        let bb = Box3i::new(ib.min >> 3, ib.max >> 3);
        let n = bb.volume();
        if n > worst_blocks {
            (worst, worst_blocks) = (i, n);
        }
        // Refuse before binning what cannot fit: one primitive's blocks, or the distinct ones so far.
        let need = n.max(bins.len() as u64).saturating_mul(BLOCK_BYTES);
        if need > settings.max_memory {
            return Err(too_much_for(&target, names.get(worst).map_or("?", |s| s), h, need, settings.max_memory));
        }
        for bc in bb.iter() {
            bins.entry(bc).or_default().push(i as u32);
        }
    }
    kept.retain(|i| !missed.contains(i));
    let candidate_bytes = bins.len() as u64 * BLOCK_BYTES;
    if candidate_bytes > settings.max_memory {
        return Err(too_much_for(&target, names.get(worst).map_or("?", |s| s), h, candidate_bytes, settings.max_memory));
    }
    let (extents, mut field) = match &target {
        Target::Uniform(h) => {
            let extents = if domain.is_empty() { Box3i::from_res(IVec3::ONE) } else { domain };
            let mut field = SparseField::new(extents, extents, 0.0f32);
            field.set_mapping(Mapping::Matrix(MatrixMapping::uniform(*h, DVec3::ZERO, extents)));
            (extents, field)
        }
        Target::Frustum(m) => {
            let extents = m.extents();
            let mut field = SparseField::new(extents, extents, 0.0f32);
            field.set_mapping_exact(Mapping::Frustum((*m).clone()));
            (extents, field)
        }
    };
    let mut blocks: Vec<(IVec3, Vec<u32>)> = bins.into_iter().collect();
    blocks.sort_unstable_by_key(|(bc, _)| (bc.z, bc.y, bc.x));
    observer.start("model", blocks.len() as u64);
    let filled: Vec<(IVec3, DenseBlock<f32>)> = blocks
        .par_iter()
        .filter_map(|(bc, list)| {
            let mut values = vec![0.0f32; BLOCK_VOXELS];
            let mut any = false;
            for (n, v) in values.iter_mut().enumerate() {
                let ijk = (*bc << 3) + IVec3::new((n & 7) as i32, ((n >> 3) & 7) as i32, (n >> 6) as i32);
                if !extents.contains(ijk) {
                    continue;
                }
                let (ws_p, hv) = target.centre(ijk);
                let d: f64 = list.iter().map(|&i| prims[i as usize].density(ws_p, hv)).sum();
                if d > 0.0 {
                    *v = d as f32;
                    any = true;
                }
            }
            observer.advance("model", 1);
            any.then(|| {
                let active = values.iter().enumerate().fold(vec![0u64; BLOCK_VOXELS / 64], |mut w, (n, v)| {
                    if *v > 0.0 {
                        w[n / 64] |= 1 << (n % 64);
                    }
                    w
                });
                (*bc, DenseBlock { values: values.into_boxed_slice(), active: active.into_boxed_slice() })
            })
        })
        .collect();
    observer.finish("model");
    let allocated = filled.len();
    for (bc, b) in filled {
        field.set_block(bc, Block::Dense(b));
    }
    let d = extents.dims().as_dvec3();
    let voxel_size = match &target {
        Target::Uniform(h) => *h,
        Target::Frustum(m) => {
            let (lo, hi) = m.extents().cont_bounds();
            box_corners(lo, hi).iter().map(|vs| m.voxel_size(m.voxel_to_world(*vs)).min_element()).fold(f64::INFINITY, f64::min)
        }
    };
    let report = ModelReport {
        primitives: all,
        culled: all - kept.len(),
        voxel_size,
        domain,
        candidate_blocks: blocks.len(),
        allocated_blocks: allocated,
        allocated_bytes: allocated as u64 * BLOCK_BYTES,
        dense_bytes: (d.x * d.y * d.z * 4.0) as u64,
    };
    Ok((field, report))
}

fn too_much_for(target: &Target<'_>, name: &str, h: f64, need: u64, limit: u64) -> ModelError {
    match target {
        Target::Uniform(h) => too_much(name, *h, need, limit),
        Target::Frustum(_) => {
            let f = (need as f64 / limit as f64).cbrt() * 1.05;
            let _ = h;
            ModelError::Invalid(format!(
                "{name}: the frustum buffer needs {:.0} MiB of voxel blocks, above the limit of {:.0} MiB; divide xy_multiplier and z_slices by at least {f:.2} (or raise max_memory_mib)",
                need as f64 / (1 << 20) as f64,
                limit as f64 / (1 << 20) as f64
            ))
        }
    }
}

fn too_much(name: &str, h: f64, need: u64, limit: u64) -> ModelError {
    let fit = h * (need as f64 / limit as f64).cbrt() * 1.05;
    ModelError::TooMuchMemory {
        primitive: name.to_string(),
        voxel_size: h,
        need_mib: need as f64 / (1 << 20) as f64,
        limit_mib: limit as f64 / (1 << 20) as f64,
        fit,
    }
}

/// `dst += k · src` voxel by voxel, both on the same voxel grid (same voxel size and origin, e.g.
/// the modeler's, voxel-space origin at the world origin); `dst`'s extents and data window grow to cover `src`'s.
pub fn add_scaled(dst: &mut SparseField<f32>, src: &SparseField<f32>, k: f64) {
    let w = dst.data_window().union(&src.data_window());
    if w != dst.data_window() {
        let mut grown = SparseField::new(w, w, 0.0f32);
        let h = dst.mapping().voxel_size(DVec3::ZERO).x;
        // The lattice's origin kept (voxel-space origin in world space).
        grown.set_mapping(Mapping::Matrix(MatrixMapping::uniform(h, dst.mapping().voxel_to_world(DVec3::ZERO), w)));
        for (bc, b) in dst.blocks() {
            grown.set_block(bc, b.clone());
        }
        *dst = grown;
    }
    for (bc, b) in src.blocks() {
        if let Block::Dense(d) = b {
            for (n, v) in d.values.iter().enumerate() {
                if *v != 0.0 {
                    let ijk = (bc << 3) + IVec3::new((n & 7) as i32, ((n >> 3) & 7) as i32, (n >> 6) as i32);
                    let old = dst.value(ijk);
                    dst.set(ijk, (old as f64 + k * *v as f64) as f32);
                }
            }
        }
    }
}

/// `src × k` as a new field on `src`'s lattice, bit for bit what [`add_scaled`] of `src` into an
/// empty field gives (each non-zero value `(k · v) as f32`; zero voxels inactive).
pub fn scaled(mut src: SparseField<f32>, k: f64) -> SparseField<f32> {
    let bcs: Vec<IVec3> = src.blocks().filter(|(_, b)| matches!(b, Block::Dense(_))).map(|(bc, _)| bc).collect();
    for bc in bcs {
        let Some(Block::Dense(mut d)) = src.block(bc) else { continue };
        for (n, v) in d.values.iter_mut().enumerate() {
            if *v != 0.0 {
                *v = (0.0 + k * *v as f64) as f32;
            } else {
                d.active[n / 64] &= !(1u64 << (n % 64));
            }
        }
        src.set_block(bc, Block::Dense(d));
    }
    src
}

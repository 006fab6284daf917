//! Splatting points into sparse voxel buffers (PVR's splatting layer), mass-conserving, in
//! parallel and bit-identical for any thread count.
//!
//! * [`splat_mass`]: each point carries a mass (its `density`, default 1) distributed over the
//!   voxels around it with weights that sum to 1 — nearest (the containing voxel) or trilinear
//!   (the 8 voxels whose centres surround it, tent weights) — so the grid's sum equals the
//!   points' total mass. Values are mass per voxel.
//! * Motion smear: with a shutter duration `dt` (seconds), a point with velocity `v` becomes `N`
//!   sub-samples evenly spread along `[p, p + v·dt]` (centred samples), each of mass `m/N`, with
//!   `N = ceil(|v|·dt / (h/2))` so sub-samples are at most half a voxel apart.
//! * Spheres: a point with a radius (`pscale`, world units) of at least [`MIN_SPHERE_VOXELS`]
//!   voxels spreads its mass over the voxels whose centres lie inside the sphere, with cone weights
//!   `1 − d/r` (OpenVDB's `FrustumRasterizer` kernel) divided by their sum over the sphere, so the
//!   mass is conserved exactly; smaller radii use the filter. With a smear each sub-sample is such
//!   a sphere.
//! * [`transfer_average`]: OpenVDB's `rasterizeTrilinear` transfer (PIC/FLIP): per voxel
//!   `Σ wᵢ aᵢ / Σ wᵢ` of a point attribute with trilinear weights, not mass-conserving.
//!
//! Points are binned to the 8³ blocks their footprints touch; each block then sums its own
//! points in point order, so the result never depends on scheduling. Only touched blocks are
//! allocated; the bins' and blocks' memory is estimated first and refused over the limit.

use super::ModelError;
use super::points::PointCloud;
use crate::field::{Block, DenseBlock, SparseField};
use crate::geom::Box3i;
use crate::mapping::{Mapping, MatrixMapping};
use glam::{DVec3, IVec3};
use rayon::prelude::*;

/// How a point spreads over voxels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SplatFilter {
    /// All of it into the voxel containing the point.
    Nearest,
    /// Tent weights over the 8 voxels whose centres surround the point.
    Trilinear,
}

impl std::str::FromStr for SplatFilter {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim() {
            "nearest" => Ok(SplatFilter::Nearest),
            "trilinear" => Ok(SplatFilter::Trilinear),
            _ => Err(format!("splat filter '{s}': expected nearest or trilinear")),
        }
    }
}

/// Settings of a splat.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SplatSettings {
    /// Voxel edge, world units (voxel-space origin at the world origin).
    pub voxel_size: f64,
    /// Nearest or trilinear.
    pub filter: SplatFilter,
    /// Shutter duration in seconds for the motion smear along each point's velocity (0: none).
    pub shutter_seconds: f64,
    /// Refuse more than this many bytes of blocks and bins.
    pub max_memory: u64,
}

/// What a splat did.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SplatReport {
    /// Points splatted.
    pub points: usize,
    /// Sub-samples splatted (points × their smear samples).
    pub samples: u64,
    /// The voxel box the footprints cover.
    pub domain: Box3i,
    /// Blocks allocated.
    pub allocated_blocks: usize,
    /// Bytes of the allocated blocks.
    pub allocated_bytes: u64,
}

/// Smallest radius, in voxels, splatted as a sphere: from one voxel on the voxel centre nearest to
/// the point lies inside, so the normalising sum is positive. Smaller points use the filter.
pub const MIN_SPHERE_VOXELS: f64 = 1.0;

/// Voxel-space radius of point `i` (0 when it has none or it is below [`MIN_SPHERE_VOXELS`]).
#[inline]
fn sphere_radius(pc: &PointCloud, i: usize, inv_h: f64) -> f64 {
    let r = pc.pscale.as_ref().map_or(0.0, |s| s[i] * inv_h);
    if r >= MIN_SPHERE_VOXELS { r } else { 0.0 }
}

/// The voxels whose centres can lie within `r` of voxel-space `vs` (conservative).
#[inline]
pub(crate) fn sphere_box(vs: DVec3, r: f64) -> Box3i {
    Box3i::new((vs - r - 0.5).floor().as_ivec3(), (vs + r - 0.5).ceil().as_ivec3())
}

/// Cone weights `1 − d/r` of the voxels of `within` whose centres lie closer than `r` to `vs`
/// (voxel space, centres at `i + ½`), unnormalised; OpenVDB's `rasterVoxelSphere` kernel.
#[inline]
pub(crate) fn sphere_footprint(vs: DVec3, r: f64, within: Box3i, mut f: impl FnMut(IVec3, f64)) {
    let b = sphere_box(vs, r).intersect(&within);
    if b.is_empty() {
        return;
    }
    let r2 = r * r;
    for z in b.min.z..=b.max.z {
        let dz = z as f64 + 0.5 - vs.z;
        for y in b.min.y..=b.max.y {
            let dy = y as f64 + 0.5 - vs.y;
            let d2yz = dy * dy + dz * dz;
            if d2yz >= r2 {
                continue;
            }
            for x in b.min.x..=b.max.x {
                let dx = x as f64 + 0.5 - vs.x;
                let d2 = dx * dx + d2yz;
                if d2 < r2 {
                    f(IVec3::new(x, y, z), 1.0 - d2.sqrt() / r);
                }
            }
        }
    }
}

/// The sum of [`sphere_footprint`]'s weights over the whole sphere (positive for `r ≥ 1`).
#[inline]
pub(crate) fn sphere_weight_sum(vs: DVec3, r: f64) -> f64 {
    let mut s = 0.0;
    sphere_footprint(vs, r, sphere_box(vs, r), |_, w| s += w);
    s
}

/// Sub-samples of point `i`: `(position, weight)` with the weights summing to 1.
#[inline]
fn sub_samples(pc: &PointCloud, i: usize, s: &SplatSettings) -> (usize, DVec3, DVec3) {
    let p = pc.p[i];
    let d = match &pc.v {
        Some(v) if s.shutter_seconds > 0.0 => v[i] * s.shutter_seconds,
        _ => DVec3::ZERO,
    };
    let n = (d.length() / (0.5 * s.voxel_size)).ceil().max(1.0) as usize;
    (n, p, d)
}

/// The `k`-th of `n` centred sub-sample positions along `p + d·t`, `t ∈ [0, 1]`.
#[inline]
fn sub_position(p: DVec3, d: DVec3, k: usize, n: usize) -> DVec3 {
    p + d * ((k as f64 + 0.5) / n as f64)
}

/// Points binned per 8³ block: block coordinates and the indices of the points whose footprint
/// reaches the block, in index order.
type Bins = Vec<(IVec3, Vec<u32>)>;
/// Per block, the weighted sums of an attribute and of the weights (empty unless averaging).
type BlockSums = Vec<(IVec3, Vec<f64>, Vec<f64>)>;

/// Voxels and weights a sample at voxel-space `vs` reaches.
#[inline]
pub(crate) fn footprint(vs: DVec3, filter: SplatFilter, mut f: impl FnMut(IVec3, f64)) {
    match filter {
        SplatFilter::Nearest => f(vs.floor().as_ivec3(), 1.0),
        SplatFilter::Trilinear => {
            let b = (vs - 0.5).floor();
            let t = vs - 0.5 - b;
            let b = b.as_ivec3();
            for k in 0..8 {
                let o = IVec3::new(k & 1, (k >> 1) & 1, (k >> 2) & 1);
                let w = (if o.x == 1 { t.x } else { 1.0 - t.x }) * (if o.y == 1 { t.y } else { 1.0 - t.y }) * (if o.z == 1 { t.z } else { 1.0 - t.z });
                f(b + o, w);
            }
        }
    }
}

/// The voxel box a point's sub-samples reach.
fn point_box(pc: &PointCloud, i: usize, s: &SplatSettings) -> Box3i {
    let (_, p, d) = sub_samples(pc, i, s);
    let (a, b) = (p / s.voxel_size, (p + d) / s.voxel_size);
    let (lo, hi) = (a.min(b), a.max(b));
    let r = sphere_radius(pc, i, 1.0 / s.voxel_size);
    if r > 0.0 {
        return sphere_box(lo, r).union(&sphere_box(hi, r));
    }
    match s.filter {
        SplatFilter::Nearest => Box3i::new(lo.floor().as_ivec3(), hi.floor().as_ivec3()),
        SplatFilter::Trilinear => Box3i::new((lo - 0.5).floor().as_ivec3(), (hi - 0.5).floor().as_ivec3() + IVec3::ONE),
    }
}

fn check(pc: &PointCloud, s: &SplatSettings) -> Result<(), ModelError> {
    pc.validate("points").map_err(ModelError::Invalid)?;
    if !(s.voxel_size > 0.0 && s.voxel_size.is_finite()) {
        return Err(ModelError::Invalid(format!("splat voxel size {}: must be positive and finite", s.voxel_size)));
    }
    if !(s.shutter_seconds >= 0.0 && s.shutter_seconds.is_finite()) {
        return Err(ModelError::Invalid(format!("shutter {} s: must be finite and ≥ 0", s.shutter_seconds)));
    }
    let reach = pc.p.iter().enumerate().fold(0.0f64, |a, (i, p)| {
        let d = pc.v.as_ref().map_or(0.0, |v| (v[i] * s.shutter_seconds).abs().max_element());
        a.max(p.abs().max_element() + d + pc.pscale.as_ref().map_or(0.0, |r| r[i]))
    }) / s.voxel_size;
    if reach > (1u64 << 29) as f64 {
        return Err(ModelError::Invalid(format!(
            "points reach {reach:.3e} voxels from the origin at voxel size {}: use a larger voxel size",
            s.voxel_size
        )));
    }
    Ok(())
}

/// Bin every point to the blocks its footprint touches (points in index order within a bin).
fn bin(pc: &PointCloud, s: &SplatSettings) -> Result<(Bins, Box3i, u64), ModelError> {
    if pc.len() > u32::MAX as usize {
        return Err(ModelError::Invalid(format!("{} points: at most {} per splat", pc.len(), u32::MAX)));
    }
    // Every (block, point) pair, made in parallel, then sorted: each block's points end up in
    // index order whatever the scheduling.
    let per_point: Vec<(Box3i, u64)> = (0..pc.len()).into_par_iter().map(|i| (point_box(pc, i, s), sub_samples(pc, i, s).0 as u64)).collect();
    let (dom, samples) = per_point.iter().fold((Box3i::EMPTY, 0u64), |(d, n), (b, k)| (d.union(b), n + k));
    let entries: u64 = per_point.iter().fold(0u64, |a, (b, _)| a.saturating_add(Box3i::new(b.min >> 3, b.max >> 3).volume()));
    let need = entries.saturating_mul(16);
    if need > s.max_memory {
        return Err(ModelError::Invalid(format!(
            "splatting needs {:.0} MiB for binning {} points at voxel size {}, above the limit of {:.0} MiB: use a larger voxel size",
            need as f64 / (1 << 20) as f64,
            pc.len(),
            s.voxel_size,
            s.max_memory as f64 / (1 << 20) as f64
        )));
    }
    let mut pairs: Vec<(i32, i32, i32, u32)> = per_point
        .par_iter()
        .enumerate()
        .flat_map_iter(|(i, (b, _))| Box3i::new(b.min >> 3, b.max >> 3).iter().map(move |bc| (bc.z, bc.y, bc.x, i as u32)))
        .collect();
    drop(per_point);
    pairs.par_sort_unstable();
    let mut v: Vec<(IVec3, Vec<u32>)> = Vec::new();
    for (z, y, x, i) in pairs {
        let bc = IVec3::new(x, y, z);
        match v.last_mut() {
            Some((last, list)) if *last == bc => list.push(i),
            _ => v.push((bc, vec![i])),
        }
    }
    let blocks = v.len() as u64 * super::modeler::BLOCK_BYTES;
    if blocks > s.max_memory {
        return Err(ModelError::Invalid(format!(
            "splatting needs {:.0} MiB of blocks at voxel size {}, above the limit of {:.0} MiB: use a larger voxel size",
            blocks as f64 / (1 << 20) as f64,
            s.voxel_size,
            s.max_memory as f64 / (1 << 20) as f64
        )));
    }
    Ok((v, dom, samples))
}

/// Per sub-sample of every sphere point, the sum of its cone weights (index: `offsets[i] + k`),
/// computed once so that blocks sharing a sphere do not recompute it; empty without spheres.
fn sphere_sums(pc: &PointCloud, s: &SplatSettings) -> (Vec<u64>, Vec<f64>) {
    if pc.pscale.is_none() {
        return (Vec::new(), Vec::new());
    }
    let inv_h = 1.0 / s.voxel_size;
    let counts: Vec<u64> = (0..pc.len()).into_par_iter().map(|i| if sphere_radius(pc, i, inv_h) > 0.0 { sub_samples(pc, i, s).0 as u64 } else { 0 }).collect();
    let mut offsets = Vec::with_capacity(counts.len());
    let mut acc = 0u64;
    for c in &counts {
        offsets.push(acc);
        acc += c;
    }
    let sums = (0..pc.len())
        .into_par_iter()
        .flat_map_iter(|i| {
            let r = sphere_radius(pc, i, inv_h);
            let (n, p, d) = sub_samples(pc, i, s);
            let n = if r > 0.0 { n } else { 0 };
            (0..n).map(move |k| sphere_weight_sum(sub_position(p, d, k, n) * inv_h, r))
        })
        .collect();
    (offsets, sums)
}

/// Per block, `num` and (for averages) `den` sums over its points.
fn accumulate(
    pc: &PointCloud,
    s: &SplatSettings,
    bins: &[(IVec3, Vec<u32>)],
    value: impl Fn(usize) -> f64 + Sync,
    average: bool,
) -> BlockSums {
    let inv_h = 1.0 / s.voxel_size;
    let (offsets, sums) = sphere_sums(pc, s);
    bins.par_iter()
        .map(|(bc, list)| {
            let (mut num, mut den) = (vec![0.0f64; 512], if average { vec![0.0f64; 512] } else { Vec::new() });
            let base: IVec3 = *bc << 3i32;
            let block = Box3i::new(base, base + IVec3::splat(7));
            for &i in list {
                let i = i as usize;
                let (n, p, d) = sub_samples(pc, i, s);
                let a = value(i);
                let w_sub = 1.0 / n as f64;
                let r = sphere_radius(pc, i, inv_h);
                for k in 0..n {
                    let vs = sub_position(p, d, k, n) * inv_h;
                    let mut add = |ijk: IVec3, w: f64| {
                        let l = ijk - base;
                        if l.cmpge(IVec3::ZERO).all() && l.cmplt(IVec3::splat(8)).all() {
                            let o = (l.x + 8 * (l.y + 8 * l.z)) as usize;
                            num[o] += w * w_sub * a;
                            if average {
                                den[o] += w * w_sub;
                            }
                        }
                    };
                    if r > 0.0 {
                        let inv_sum = 1.0 / sums[offsets[i] as usize + k];
                        sphere_footprint(vs, r, block, |ijk, w| add(ijk, w * inv_sum));
                    } else {
                        footprint(vs, s.filter, add);
                    }
                }
            }
            (*bc, num, den)
        })
        .collect()
}

fn field_from(blocks: BlockSums, dom: Box3i, s: &SplatSettings, average: bool) -> (SparseField<f32>, usize) {
    let extents = if dom.is_empty() { Box3i::from_res(IVec3::ONE) } else { dom };
    let mut field = SparseField::new(extents, extents, 0.0f32);
    field.set_mapping(Mapping::Matrix(MatrixMapping::uniform(s.voxel_size, DVec3::ZERO, extents)));
    let mut n = 0;
    for (bc, num, den) in blocks {
        let mut active = vec![0u64; 8];
        let values: Vec<f32> = (0..512)
            .map(|o| {
                let touched = if average { den[o] > 0.0 } else { num[o] != 0.0 };
                if touched {
                    active[o / 64] |= 1 << (o % 64);
                }
                if average { if den[o] > 0.0 { (num[o] / den[o]) as f32 } else { 0.0 } } else { num[o] as f32 }
            })
            .collect();
        if active.iter().any(|w| *w != 0) {
            field.set_block(bc, Block::Dense(DenseBlock { values: values.into_boxed_slice(), active: active.into_boxed_slice() }));
            n += 1;
        }
    }
    (field, n)
}

/// Splat the points' mass (`density`, default 1 per point); see the module doc.
pub fn splat_mass(pc: &PointCloud, s: &SplatSettings) -> Result<(SparseField<f32>, SplatReport), ModelError> {
    check(pc, s)?;
    let (bins, dom, samples) = bin(pc, s)?;
    let mass = |i: usize| pc.density.as_ref().map_or(1.0, |d| d[i]);
    let blocks = accumulate(pc, s, &bins, mass, false);
    let (field, n) = field_from(blocks, dom, s, false);
    let report = SplatReport { points: pc.len(), samples, domain: dom, allocated_blocks: n, allocated_bytes: n as u64 * super::modeler::BLOCK_BYTES };
    Ok((field, report))
}

/// The weighted average `Σ wᵢ aᵢ / Σ wᵢ` of `attr` (one value per point) over the voxels the
/// points reach, trilinear weights (OpenVDB's `rasterizeTrilinear` transfer); voxels no point
/// reaches stay inactive at 0.
pub fn transfer_average(pc: &PointCloud, attr: &[f64], s: &SplatSettings) -> Result<SparseField<f32>, ModelError> {
    check(pc, s)?;
    if attr.len() != pc.len() {
        return Err(ModelError::Invalid(format!("attribute has {} values for {} points", attr.len(), pc.len())));
    }
    let (bins, dom, _) = bin(pc, s)?;
    let blocks = accumulate(pc, s, &bins, |i| attr[i], true);
    Ok(field_from(blocks, dom, s, true).0)
}

/// [`transfer_average`] of a vector attribute (e.g. velocity `v` or colour `Cd`), per component
/// with the same weights.
pub fn transfer_average_vec3(pc: &PointCloud, attr: &[DVec3], s: &SplatSettings) -> Result<SparseField<glam::Vec3>, ModelError> {
    check(pc, s)?;
    if attr.len() != pc.len() {
        return Err(ModelError::Invalid(format!("attribute has {} values for {} points", attr.len(), pc.len())));
    }
    let (bins, dom, _) = bin(pc, s)?;
    let comps: Vec<BlockSums> = (0..3).map(|c| accumulate(pc, s, &bins, |i| attr[i][c], true)).collect();
    let extents = if dom.is_empty() { Box3i::from_res(IVec3::ONE) } else { dom };
    let mut field = SparseField::new(extents, extents, glam::Vec3::ZERO);
    field.set_mapping(Mapping::Matrix(MatrixMapping::uniform(s.voxel_size, DVec3::ZERO, extents)));
    for (k, (bc, nx, den)) in comps[0].iter().enumerate() {
        let (ny, nz) = (&comps[1][k].1, &comps[2][k].1);
        let mut active = vec![0u64; 8];
        let values: Vec<glam::Vec3> = (0..512)
            .map(|o| {
                if den[o] > 0.0 {
                    active[o / 64] |= 1 << (o % 64);
                    glam::Vec3::new((nx[o] / den[o]) as f32, (ny[o] / den[o]) as f32, (nz[o] / den[o]) as f32)
                } else {
                    glam::Vec3::ZERO
                }
            })
            .collect();
        if active.iter().any(|w| *w != 0) {
            field.set_block(*bc, Block::Dense(DenseBlock { values: values.into_boxed_slice(), active: active.into_boxed_slice() }));
        }
    }
    Ok(field)
}

//! Splatting points into sparse voxel buffers (PVR's splatting layer), mass-conserving, in
//! parallel and bit-identical for any thread count.
//!
//! * [`splat_mass`]: each point carries a mass (its `density`, default 1) distributed over the
//!   voxels around it with weights that sum to 1 — nearest (the containing voxel) or trilinear
//!   (the 8 voxels whose centres surround it, tent weights) — so the grid's sum equals the
//!   points' total mass. Values are mass per voxel.
//! * Motion smear: with a shutter duration `dt` (seconds), a point with velocity `v` is smeared
//!   along its segment `[p, p + v·dt]`. With the nearest filter this is the exact chord smear
//!   (OpenVDB's `FrustumRasterizer` motion blur): a 3D DDA (Amanatides–Woo) walks the voxels the
//!   segment crosses and gives each `m × (length inside it) / (segment length)`; a zero-length
//!   segment is the nearest splat. With the trilinear filter (and for spheres) the point becomes
//!   `N = ceil(|v|·dt / (h/2))` sub-samples evenly spread along the segment (centred samples),
//!   each of mass `m/N`, at most half a voxel apart.
//! * Spheres: a point with a radius (`pscale`, world units) of at least [`MIN_SPHERE_VOXELS`]
//!   voxels spreads its mass over the voxels whose centres lie inside the sphere, with cone weights
//!   `1 − d/r` (OpenVDB's `FrustumRasterizer` kernel) divided by their sum over the sphere, so the
//!   mass is conserved exactly; smaller radii use the filter. With a smear each sub-sample is such
//!   a sphere.
//! * [`transfer_average`]: OpenVDB's `rasterizeTrilinear` transfer (PIC/FLIP): per voxel
//!   `Σ wᵢ aᵢ / Σ wᵢ` of a point attribute with trilinear weights, not mass-conserving.
//!
//! Binning: every point gets a *home* block (the block containing it — its start when smeared —
//! or, on the sphere fast path, the lowest block its footprint reaches); a stable counting sort
//! by home block (a dense block index over the footprints' block box, or the sorted list of
//! touched blocks when that box is too sparse) makes a contiguous copy of the points in home
//! order, and a point whose footprint reaches further is also listed in those other blocks.
//! Points that come grouped per block ([`LeafRuns`], a `.vdb` points file's leaves on the file's
//! own lattice, [`SplatSettings::origin`]) skip the sort: when every point's home is its run's
//! block, the runs are the home bins and the points are read in place; otherwise they are sorted.
//! Each block then sums its home points in order and then its listed neighbours in the points'
//! order (both depend only on the points, never on scheduling or on the binning), so results are
//! bit-identical for any thread count and with or without the runs. Only touched blocks are
//! allocated; the bins' and blocks' memory is estimated first and refused over the limit.
//!
//! Sphere fast path: when every point is an unsmeared sphere whose footprint box is at most 16
//! voxels wide, the neighbour lists are not built and each sphere is evaluated
//! once, from the tile (2×2×2 blocks) of its home block: its weights row by row into a buffer,
//! their sum, then `w/Σ` added into each block it reaches. Tiles run by parity class, so the tiles
//! running at once write disjoint blocks and every voxel receives its additions in an order fixed
//! by the points (class, tile, block, sorted index): bit-identical for any thread count, and equal
//! to the gather path to f64 rounding of the order of the sums.

use super::ModelError;
use super::points::PointCloud;
// `ifloor` / `iceil` are exact here: the splat's reach check keeps voxel coordinates below 2²⁹.
use crate::field::interp::{iceil, ifloor};
use crate::field::{Block, DenseBlock, SparseField};
use crate::geom::Box3i;
use crate::mapping::{Mapping, MatrixMapping};
use glam::{DVec3, IVec3};
use rayon::prelude::*;
use std::borrow::Cow;
use std::sync::atomic::{AtomicU32, Ordering::Relaxed};

/// One chunk's pass 1: domain box, block box, pair count, sub-sample count, whether every point
/// lies in its run's block, and (with runs) its points' other blocks.
type ChunkPass = (Box3i, Box3i, u64, u64, bool, Option<Vec<(IVec3, u32)>>);
/// A sphere's home tile key: parity class, tile (z, y, x), point index.
type TileKey = (i32, (i32, i32, i32), usize);
/// One row of a sphere's footprint: y, z and the x range `x0..=x1` (voxels).
type SphereRow = (i32, i32, i32, i32);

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
    /// Voxel edge, world units.
    pub voxel_size: f64,
    /// World position of the lattice's voxel-space origin: voxel `i` covers
    /// `[origin + i·h, origin + (i + 1)·h)` (zero: the world origin). An OpenVDB linear transform
    /// of voxel size `h` and translation `t` is the lattice of origin `t − h/2`.
    pub origin: DVec3,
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
    /// Smear samples (points × `N = ceil(|v|·dt / (h/2))`, 1 without a smear): the sub-samples
    /// splatted for trilinear and spheres; for the nearest filter's exact chord smear, the same
    /// count as a measure of the smear's resolution.
    pub samples: u64,
    /// The voxel box the footprints cover.
    pub domain: Box3i,
    /// Blocks allocated.
    pub allocated_blocks: usize,
    /// Bytes of the allocated blocks.
    pub allocated_bytes: u64,
    /// The points' leaf runs were the bins (every point in its run's block: no counting sort).
    pub leaf_runs: bool,
    /// The points were splatted from a `.vdb` grid's leaves in place (`model::leafsplat`), not copied.
    pub in_place: bool,
}

/// Points grouped per 8³ block, as a `.vdb` points file stores them (OpenVDB's leaves are
/// nimbus's blocks when the lattices agree): run `k` is the points `first[k]..first[k + 1]`,
/// which should all lie in the block whose origin (voxel coordinates of the splat's lattice) is
/// `origins[k]`. The splat checks it point by point and bins by sorting when it does not hold.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LeafRuns {
    /// Each run's block origin, voxel coordinates (multiples of 8).
    pub origins: Vec<IVec3>,
    /// First point of each run, then the point count (`origins.len() + 1` entries).
    pub first: Vec<u64>,
}

/// Smallest radius, in voxels, splatted as a sphere: from one voxel on the voxel centre nearest to
/// the point lies inside, so the normalising sum is positive. Smaller points use the filter.
pub const MIN_SPHERE_VOXELS: f64 = 1.0;

#[inline(always)]
pub(crate) fn floor3(v: DVec3) -> IVec3 {
    IVec3::new(ifloor(v.x), ifloor(v.y), ifloor(v.z))
}

#[inline(always)]
fn ceil3(v: DVec3) -> IVec3 {
    IVec3::new(iceil(v.x), iceil(v.y), iceil(v.z))
}

/// Voxel-space radius of point `i` (0 when it has none or it is below [`MIN_SPHERE_VOXELS`]).
#[inline]
fn sphere_radius(pc: &PointCloud, i: usize, inv_h: f64) -> f64 {
    let r = pc.pscale.as_ref().map_or(0.0, |s| s[i] * inv_h);
    if r >= MIN_SPHERE_VOXELS { r } else { 0.0 }
}

/// The voxels whose centres can lie within `r` of voxel-space `vs` (conservative).
#[inline]
pub(crate) fn sphere_box(vs: DVec3, r: f64) -> Box3i {
    Box3i::new(floor3(vs - r - 0.5), ceil3(vs + r - 0.5))
}

/// The rows of voxels of `within` whose centres lie closer than `r` to `vs` (voxel space,
/// centres at `i + ½`): calls `f(y, z, x0, x1, d2yz)` for each non-empty row `x0..=x1` (ascending
/// z, then y), `d2yz` being the row's squared distance in y and z. A row's voxels are an interval
/// around the column nearest to the centre (the squared distance is convex in x), found by
/// walking out from that column with the per-voxel test `dx² + d2yz < r²`: the voxels are exactly
/// those the test accepts, with no square root and no test beyond each end.
#[inline(always)]
fn sphere_rows(vs: DVec3, r: f64, within: Box3i, mut f: impl FnMut(i32, i32, i32, i32, f64)) {
    let b = sphere_box(vs, r).intersect(&within);
    if b.is_empty() {
        return;
    }
    let r2 = r * r;
    let xm = ifloor(vs.x);
    for z in b.min.z..=b.max.z {
        let dz = z as f64 + 0.5 - vs.z;
        let dz2 = dz * dz;
        if dz2 >= r2 {
            continue;
        }
        for y in b.min.y..=b.max.y {
            let dy = y as f64 + 0.5 - vs.y;
            let d2yz = dy * dy + dz2;
            if d2yz >= r2 {
                continue;
            }
            let inside = |x: i32| {
                let dx = x as f64 + 0.5 - vs.x;
                dx * dx + d2yz < r2
            };
            if !inside(xm) {
                continue;
            }
            let (mut x0, mut x1) = (xm, xm);
            while x0 > b.min.x && inside(x0 - 1) {
                x0 -= 1;
            }
            while x1 < b.max.x && inside(x1 + 1) {
                x1 += 1;
            }
            let (x0, x1) = (x0.max(b.min.x), x1.min(b.max.x));
            if x0 <= x1 {
                f(y, z, x0, x1, d2yz);
            }
        }
    }
}

/// The sum over the whole sphere of the cone weights `1 − d/r` of the voxels whose centres lie
/// closer than `r` to `vs` (OpenVDB's `rasterVoxelSphere` kernel; positive for `r ≥ 1`).
#[inline]
pub(crate) fn sphere_weight_sum(vs: DVec3, r: f64) -> f64 {
    let inv_r = 1.0 / r;
    let mut s = 0.0;
    sphere_rows(vs, r, sphere_box(vs, r), |_, _, x0, x1, d2yz| {
        for x in x0..=x1 {
            let dx = x as f64 + 0.5 - vs.x;
            s += 1.0 - (dx * dx + d2yz).sqrt() * inv_r;
        }
    });
    s
}

/// Voxels and weights a sample at voxel-space `vs` reaches.
#[inline]
pub(crate) fn footprint(vs: DVec3, filter: SplatFilter, mut f: impl FnMut(IVec3, f64)) {
    match filter {
        SplatFilter::Nearest => f(floor3(vs), 1.0),
        SplatFilter::Trilinear => {
            let b = floor3(vs - 0.5);
            let t = vs - 0.5 - b.as_dvec3();
            for k in 0..8 {
                let o = IVec3::new(k & 1, (k >> 1) & 1, (k >> 2) & 1);
                let w = (if o.x == 1 { t.x } else { 1.0 - t.x }) * (if o.y == 1 { t.y } else { 1.0 - t.y }) * (if o.z == 1 { t.z } else { 1.0 - t.z });
                f(b + o, w);
            }
        }
    }
}

/// Number of smear sub-samples of a point moving `d` (world units) during the shutter: at most
/// half a voxel apart.
#[inline]
pub(crate) fn sample_count(d: DVec3, h: f64) -> usize {
    (d.length() / (0.5 * h)).ceil().max(1.0) as usize
}

/// The `k`-th of `n` centred sub-sample positions along `p + d·t`, `t ∈ [0, 1]`, in voxel space.
#[inline(always)]
fn sub_position(p: DVec3, d: DVec3, k: usize, n: usize, inv_h: f64) -> DVec3 {
    (p + d * ((k as f64 + 0.5) / n as f64)) * inv_h
}

/// What the splat reads of each point, with the settings.
struct Src<'a> {
    pc: &'a PointCloud,
    s: &'a SplatSettings,
    inv_h: f64,
    /// Velocity and a positive shutter.
    smear: bool,
    /// Home block: the lowest block of the footprint (the sphere fast path's tiles need it), else
    /// the block containing the point (its start, when smeared).
    min_home: bool,
}

impl Src<'_> {
    /// Position of point `i` relative to the lattice origin, world units.
    #[inline(always)]
    fn rel(&self, i: usize) -> DVec3 {
        self.pc.p[i] - self.s.origin
    }

    /// World-space smear vector of point `i` (velocity × shutter, zero without a smear).
    #[inline]
    fn smear_of(&self, i: usize) -> DVec3 {
        match &self.pc.v {
            Some(v) if self.smear => v[i] * self.s.shutter_seconds,
            _ => DVec3::ZERO,
        }
    }

    /// The voxel box point `i`'s sub-samples reach, and their count. The sub-samples lie between
    /// `p·(1/h)` and `(p + d)·(1/h)` (floating-point rounding is monotone), and every footprint
    /// grows monotonically with the position, so the box is exact at its ends.
    #[inline]
    fn point_box(&self, i: usize) -> (Box3i, usize) {
        let p = self.rel(i);
        let d = self.smear_of(i);
        let n = if self.smear { sample_count(d, self.s.voxel_size) } else { 1 };
        let a = p * self.inv_h;
        let (lo, hi) = if self.smear {
            let b = (p + d) * self.inv_h;
            (a.min(b), a.max(b))
        } else {
            (a, a)
        };
        let r = sphere_radius(self.pc, i, self.inv_h);
        let b = if r > 0.0 {
            sphere_box(lo, r).union(&sphere_box(hi, r))
        } else {
            match self.s.filter {
                SplatFilter::Nearest => Box3i::new(floor3(lo), floor3(hi)),
                SplatFilter::Trilinear => Box3i::new(floor3(lo - 0.5), floor3(hi - 0.5) + IVec3::ONE),
            }
        };
        (b, n)
    }

    /// The 8³ blocks point `i` reaches.
    #[inline]
    fn block_box(&self, i: usize) -> Box3i {
        let b = self.point_box(i).0;
        Box3i::new(b.min >> 3, b.max >> 3)
    }

    /// The home block of point `i` whose blocks are `bl` (see [`Src::min_home`]); inside `bl`.
    #[inline]
    fn home(&self, i: usize, bl: &Box3i) -> IVec3 {
        if self.min_home { bl.min } else { floor3(self.rel(i) * self.inv_h) >> 3 }
    }
}

fn check(pc: &PointCloud, s: &SplatSettings) -> Result<(), ModelError> {
    // Every value in range, and the points' reach, in one parallel pass; when a value is out of
    // range, the cloud's own check names the first such point.
    let n = pc.len();
    let lengths_ok = [pc.v.as_ref().map(Vec::len), pc.pscale.as_ref().map(Vec::len), pc.density.as_ref().map(Vec::len), pc.cd.as_ref().map(Vec::len)]
        .iter()
        .all(|l| l.is_none_or(|l| l == n));
    let nonneg = |x: f64| x.is_finite() && x >= 0.0;
    let (valid, reach) = if n == 0 || !lengths_ok {
        (false, 0.0)
    } else {
        (0..n)
            .into_par_iter()
            .with_min_len(1 << 12)
            .map(|i| {
                let p = pc.p[i];
                let ok = p.is_finite()
                    && pc.v.as_ref().is_none_or(|v| v[i].is_finite())
                    && pc.pscale.as_ref().is_none_or(|r| nonneg(r[i]))
                    && pc.density.as_ref().is_none_or(|d| nonneg(d[i]))
                    && pc.cd.as_ref().is_none_or(|c| c[i].is_finite() && c[i].cmpge(DVec3::ZERO).all());
                let d = pc.v.as_ref().map_or(0.0, |v| (v[i] * s.shutter_seconds).abs().max_element());
                (ok, (p - s.origin).abs().max_element() + d + pc.pscale.as_ref().map_or(0.0, |r| r[i]))
            })
            .reduce(|| (true, 0.0f64), |a, b| (a.0 && b.0, a.1.max(b.1)))
    };
    if !valid {
        pc.validate("points").map_err(ModelError::Invalid)?;
        return Err(ModelError::Invalid("points: a value is out of range".into()));
    }
    if !(s.voxel_size > 0.0 && s.voxel_size.is_finite()) {
        return Err(ModelError::Invalid(format!("splat voxel size {}: must be positive and finite", s.voxel_size)));
    }
    if !(s.shutter_seconds >= 0.0 && s.shutter_seconds.is_finite()) {
        return Err(ModelError::Invalid(format!("shutter {} s: must be finite and ≥ 0", s.shutter_seconds)));
    }
    if !s.origin.is_finite() {
        return Err(ModelError::Invalid(format!("splat lattice origin {}: must be finite (e.g. 0, 0, 0)", s.origin)));
    }
    let reach = reach / s.voxel_size;
    if reach > (1u64 << 29) as f64 {
        return Err(ModelError::Invalid(format!(
            "points reach {reach:.3e} voxels from the lattice origin at voxel size {}: use a larger voxel size",
            s.voxel_size
        )));
    }
    if pc.len() > u32::MAX as usize {
        return Err(ModelError::Invalid(format!("{} points: at most {} per splat", pc.len(), u32::MAX)));
    }
    Ok(())
}

/// Block coordinates → a dense id: linear in the blocks' box when it is small enough, otherwise
/// the position in the sorted list of the touched blocks.
enum BlockIndex {
    /// Every block of the box `min .. min + dims`, x fastest.
    Dense { min: IVec3, dims: IVec3 },
    /// The touched blocks as `(z, y, x)`, sorted.
    Sorted(Vec<(i32, i32, i32)>),
}

impl BlockIndex {
    fn len(&self) -> usize {
        match self {
            BlockIndex::Dense { dims, .. } => dims.x as usize * dims.y as usize * dims.z as usize,
            BlockIndex::Sorted(v) => v.len(),
        }
    }
    #[inline]
    fn id(&self, bc: IVec3) -> usize {
        match self {
            BlockIndex::Dense { min, dims } => {
                let l = bc - *min;
                l.x as usize + dims.x as usize * (l.y as usize + dims.y as usize * l.z as usize)
            }
            // Every block asked for was collected into the list.
            BlockIndex::Sorted(v) => v.binary_search(&(bc.z, bc.y, bc.x)).unwrap_or_else(|k| k.min(v.len() - 1)),
        }
    }
    fn coord(&self, id: usize) -> IVec3 {
        match self {
            BlockIndex::Dense { min, dims } => {
                let (dx, dy) = (dims.x as usize, dims.y as usize);
                *min + IVec3::new((id % dx) as i32, ((id / dx) % dy) as i32, (id / (dx * dy)) as i32)
            }
            BlockIndex::Sorted(v) => IVec3::new(v[id].2, v[id].1, v[id].0),
        }
    }
}

/// The points in home-block order with what the blocks need of them.
struct Binned {
    /// Block ids → coordinates.
    index: BlockIndex,
    /// Per block id, the range of its home points in the sorted arrays.
    home: Vec<std::ops::Range<usize>>,
    /// Per block id, the range of its neighbour list in `others`.
    other_start: Vec<usize>,
    /// Sorted indices of points reaching a block that is not their home, per block, in the
    /// points' own order.
    others: Vec<u32>,
    /// Original index of each sorted point; `None` when the leaf runs were the bins (the sorted
    /// order is the points' own).
    perm: Option<Vec<u32>>,
    /// Voxel box of all footprints.
    domain: Box3i,
    /// Sub-samples in all.
    samples: u64,
}

fn mib(b: u64) -> f64 {
    b as f64 / (1 << 20) as f64
}

/// Whether `runs` partition the `n` points in order (else they are ignored).
fn runs_partition(runs: &LeafRuns, n: usize) -> bool {
    runs.first.len() == runs.origins.len() + 1
        && runs.first.first() == Some(&0)
        && runs.first.last() == Some(&(n as u64))
        && runs.first.windows(2).all(|w| w[0] <= w[1])
}

/// Bin the points (see the module doc), refusing over the memory limit before allocating.
/// `neighbours`: build the per-block lists of points reaching a block that is not their home (the
/// sphere fast path writes from the home block and needs none); `acc_bytes` per touched block are
/// counted with the blocks against the limit. With `runs` whose every point's home is its run's
/// block, the runs are the home bins and the points keep their order (no counting sort, no
/// permutation); otherwise the points are sorted.
fn bin(src: &Src, bytes_per_point: u64, neighbours: bool, acc_bytes: u64, runs: Option<&LeafRuns>) -> Result<Binned, ModelError> {
    let (pc, s) = (src.pc, src.s);
    let n = pc.len();
    let runs = runs.filter(|r| runs_partition(r, n));
    let nchunks = (rayon::current_num_threads() * 2).min(n.div_ceil(1 << 14)).max(1);
    // Chunks of points in order, each with its runs (whole runs when there are runs).
    let chunks: Vec<(std::ops::Range<usize>, std::ops::Range<usize>)> = match runs {
        None => {
            let csize = n.div_ceil(nchunks);
            (0..nchunks).map(|c| (c * csize..((c + 1) * csize).min(n), 0..0)).collect()
        }
        Some(r) => {
            let (target, nr) = (n.div_ceil(nchunks) as u64, r.origins.len());
            let mut v = Vec::with_capacity(nchunks + 1);
            let mut k0 = 0;
            while k0 < nr {
                let k1 = (k0 + 1 + r.first[k0 + 1..nr].partition_point(|&f| f < r.first[k0] + target)).min(nr);
                v.push((r.first[k0] as usize..r.first[k1] as usize, k0..k1));
                k0 = k1;
            }
            v
        }
    };
    let nchunks = chunks.len();
    // Pass 1: domain, sub-samples, block boxes, (block, point) pairs, and whether every point's
    // home is its run's block; with runs, each chunk also lists its points' other blocks (while
    // they stay under 4 per point), so the neighbour lists need no second pass over the points.
    let per_chunk: Vec<ChunkPass> = chunks
        .par_iter()
        .map(|(pts, rs)| {
            let (mut d, mut bb, mut k, mut e, mut ok) = (Box3i::EMPTY, Box3i::EMPTY, 0u64, 0u64, true);
            let cap = 4 * pts.len() + 64;
            let mut extra: Option<Vec<(IVec3, u32)>> = runs.map(|_| Vec::new());
            let mut visit = |i: usize| {
                let (b, ns) = src.point_box(i);
                d = d.union(&b);
                let bl = Box3i::new(b.min >> 3, b.max >> 3);
                bb = bb.union(&bl);
                k += ns as u64;
                e = e.saturating_add(bl.volume());
                bl
            };
            match runs {
                None => pts.clone().for_each(|i| {
                    visit(i);
                }),
                Some(r) => {
                    for run in rs.clone() {
                        let o = r.origins[run];
                        let leaf = o >> 3;
                        ok &= leaf << 3 == o;
                        for i in r.first[run] as usize..r.first[run + 1] as usize {
                            let bl = visit(i);
                            ok &= src.home(i, &bl) == leaf;
                            if bl.min != bl.max
                                && let Some(x) = extra.as_mut()
                            {
                                if x.len() + (bl.volume() as usize) > cap {
                                    extra = None;
                                } else {
                                    x.extend(bl.iter().filter(|b| *b != leaf).map(|b| (b, i as u32)));
                                }
                            }
                        }
                    }
                }
            }
            (d, bb, k, e, ok, extra)
        })
        .collect();
    let (domain, blocks_box, samples, pairs, in_runs) = per_chunk.iter().fold((Box3i::EMPTY, Box3i::EMPTY, 0u64, 0u64, true), |a, b| {
        (a.0.union(&b.0), a.1.union(&b.1), a.2 + b.2, a.3.saturating_add(b.3), a.4 && b.4)
    });
    // Every chunk's other blocks, when each chunk kept its list.
    let extra: Option<Vec<Vec<(IVec3, u32)>>> = per_chunk.into_iter().map(|c| c.5).collect();
    let need = pairs.saturating_mul(4).saturating_add((n as u64).saturating_mul(bytes_per_point + 4));
    if need > s.max_memory {
        return Err(ModelError::Invalid(format!(
            "splatting needs {:.0} MiB for binning {} points at voxel size {}, above the limit of {:.0} MiB: use a larger voxel size",
            mib(need),
            n,
            s.voxel_size,
            mib(s.max_memory)
        )));
    }
    // A dense index while the blocks' box is not much larger than the pairs (4 counters per
    // block and chunk), else the sorted list of touched blocks.
    let dense_limit = (pairs / nchunks as u64).max(1 << 16);
    let index = if blocks_box.volume() <= dense_limit {
        BlockIndex::Dense { min: blocks_box.min, dims: blocks_box.dims() }
    } else {
        let mut v: Vec<(i32, i32, i32)> =
            (0..n).into_par_iter().flat_map_iter(|i| src.block_box(i).iter().map(|b| (b.z, b.y, b.x))).collect();
        v.par_sort_unstable();
        v.dedup();
        BlockIndex::Sorted(v)
    };
    let nb = index.len();
    // The runs as home bins: one run per block (a tree has one leaf per block).
    let mut home: Vec<std::ops::Range<usize>> = Vec::new();
    let mut grouped = false;
    if let Some(r) = runs.filter(|_| in_runs) {
        home = vec![0..0; nb];
        grouped = true;
        for (k, o) in r.origins.iter().enumerate() {
            let pts = r.first[k] as usize..r.first[k + 1] as usize;
            if pts.is_empty() {
                continue;
            }
            let slot = &mut home[index.id(*o >> 3)];
            if slot.start != slot.end {
                grouped = false;
                break;
            }
            *slot = pts;
        }
    }
    // Pass 2: per chunk and block, home points (when sorting) and neighbour entries (none when
    // every point reaches one block).
    let count_others = pairs > n as u64;
    let mut hist: Vec<(Vec<usize>, Vec<usize>)> = if grouped && !count_others {
        Vec::new()
    } else {
        chunks
            .par_iter()
            .enumerate()
            .map(|(c, (pts, _))| {
                let (mut h, mut o) = (vec![0usize; if grouped { 0 } else { nb }], vec![0usize; if count_others { nb } else { 0 }]);
                if let Some(x) = extra.as_ref().filter(|_| grouped) {
                    for (b, _) in &x[c] {
                        o[index.id(*b)] += 1;
                    }
                    return (h, o);
                }
                for i in pts.clone() {
                    let bl = src.block_box(i);
                    let hb = src.home(i, &bl);
                    if !grouped {
                        h[index.id(hb)] += 1;
                    }
                    if bl.min != bl.max {
                        for b in bl.iter().filter(|b| *b != hb) {
                            o[index.id(b)] += 1;
                        }
                    }
                }
                (h, o)
            })
            .collect()
    };
    let mut other_start = Vec::with_capacity(nb + 1);
    if !grouped {
        home = Vec::with_capacity(nb);
    }
    let (mut ah, mut ao) = (0usize, 0usize);
    let mut touched = 0u64;
    for b in 0..nb {
        other_start.push(ao);
        let (h0, o0) = (ah, ao);
        // Counts become each chunk's first slot (chunks in index order: a stable sort).
        for (h, o) in hist.iter_mut() {
            if !grouped {
                let ch = h[b];
                h[b] = ah;
                ah += ch;
            }
            if count_others {
                let co = o[b];
                o[b] = ao;
                ao += co;
            }
        }
        if !grouped {
            home.push(h0..ah);
        }
        touched += (!home[b].is_empty() || ao > o0) as u64;
    }
    other_start.push(ao);
    let blocks = touched * (super::modeler::BLOCK_BYTES + acc_bytes);
    if blocks > s.max_memory {
        return Err(ModelError::Invalid(format!(
            "splatting needs {:.0} MiB of blocks at voxel size {}, above the limit of {:.0} MiB: use a larger voxel size",
            mib(blocks),
            s.voxel_size,
            mib(s.max_memory)
        )));
    }
    // Pass 3: scatter. Slots are disjoint by construction; relaxed atomic stores are plain stores.
    // Each chunk fills its slots in point order, so every neighbour list is in the points' order.
    let perm: Vec<AtomicU32> = (0..if grouped { 0 } else { n }).map(|_| AtomicU32::new(0)).collect();
    let others: Vec<AtomicU32> = (0..if neighbours { ao } else { 0 }).map(|_| AtomicU32::new(0)).collect();
    if !hist.is_empty() && (!grouped || neighbours) {
        hist.into_par_iter().zip(chunks.par_iter()).enumerate().for_each(|(c, ((mut h, mut o), (pts, _)))| {
            if let Some(x) = extra.as_ref().filter(|_| grouped) {
                // The listed other blocks, in point order (as the points' own pass gives them).
                if neighbours {
                    for (bc, j) in &x[c] {
                        let b = index.id(*bc);
                        others[o[b]].store(*j, Relaxed);
                        o[b] += 1;
                    }
                }
                return;
            }
            for i in pts.clone() {
                let bl = src.block_box(i);
                let hb = src.home(i, &bl);
                let j = if grouped {
                    i
                } else {
                    let b = index.id(hb);
                    let j = h[b];
                    h[b] += 1;
                    perm[j].store(i as u32, Relaxed);
                    j
                };
                if neighbours && bl.min != bl.max {
                    for bc in bl.iter().filter(|b| *b != hb) {
                        let b = index.id(bc);
                        others[o[b]].store(j as u32, Relaxed);
                        o[b] += 1;
                    }
                }
            }
        });
    }
    let perm = (!grouped).then(|| perm.into_iter().map(AtomicU32::into_inner).collect());
    let others: Vec<u32> = others.into_iter().map(AtomicU32::into_inner).collect();
    Ok(Binned { index, home, other_start, others, perm, domain, samples })
}

/// The points' data in sorted order, in what the block loop reads.
struct Sorted<'a, const C: usize> {
    /// World positions (borrowed when the order is the points' own).
    p: Cow<'a, [DVec3]>,
    /// The lattice origin, world units.
    origin: DVec3,
    /// Smear vectors (world units) are `d[j] · d_scale`, when smearing: the velocities borrowed
    /// and the shutter when the order is the points' own, else the products (and 1).
    d: Option<Cow<'a, [DVec3]>>,
    /// See `d`.
    d_scale: f64,
    /// Voxel radii, when some point is a sphere.
    r: Option<Vec<f64>>,
    /// Per sorted sphere point, the index of its first sub-sample's entry in `inv_sums`.
    sum_at: Vec<u64>,
    /// Per sub-sample of the sphere points, one over the sum of its cone weights.
    inv_sums: Vec<f64>,
    /// The attribute values (per channel; borrowed when the order is the points' own and the
    /// caller has them as one slice).
    a: [Cow<'a, [f64]>; C],
}

impl<const C: usize> Sorted<'_, C> {
    /// Sorted point `j`'s position relative to the lattice origin, world units.
    #[inline(always)]
    fn rel(&self, j: usize) -> DVec3 {
        self.p[j] - self.origin
    }

    /// Sorted point `j`'s smear vector, world units (`None` without a smear).
    #[inline(always)]
    fn smear(&self, j: usize) -> Option<DVec3> {
        self.d.as_ref().map(|d| d[j] * self.d_scale)
    }
}

/// `perm`: the original index of each sorted point (`None`: the points' own order). `sums`:
/// compute each sphere sub-sample's reciprocal weight sum (the gather path needs them before
/// any block; the sphere fast path sums each sphere as it splats it).
/// `direct`: channel 0's values as one slice per point (borrowed, not copied, in the points' own
/// order).
fn sort_points<'a, const C: usize>(src: &Src<'a>, perm: Option<&[u32]>, value: impl Fn(usize, usize) -> f64 + Sync, direct: Option<&'a [f64]>, sums: bool) -> Sorted<'a, C> {
    let pc = src.pc;
    let gather = |f: &(dyn Fn(usize) -> f64 + Sync)| -> Vec<f64> {
        match perm {
            Some(perm) => perm.par_iter().map(|&i| f(i as usize)).collect(),
            None => (0..pc.len()).into_par_iter().map(f).collect(),
        }
    };
    let gather3 = |f: &(dyn Fn(usize) -> DVec3 + Sync)| -> Vec<DVec3> {
        match perm {
            Some(perm) => perm.par_iter().map(|&i| f(i as usize)).collect(),
            None => (0..pc.len()).into_par_iter().map(f).collect(),
        }
    };
    let p: Cow<'a, [DVec3]> = if perm.is_none() { Cow::Borrowed(&pc.p[..]) } else { Cow::Owned(gather3(&|i| pc.p[i])) };
    let (d, d_scale): (Option<Cow<'a, [DVec3]>>, f64) = match (&pc.v, perm) {
        (Some(v), None) if src.smear => (Some(Cow::Borrowed(&v[..])), src.s.shutter_seconds),
        _ => (src.smear.then(|| Cow::Owned(gather3(&|i| src.smear_of(i)))), 1.0),
    };
    let dj = |j: usize| d.as_ref().map(|d| d[j] * d_scale);
    let spheres = (0..pc.len()).into_par_iter().any(|i| sphere_radius(pc, i, src.inv_h) > 0.0);
    let r = spheres.then(|| gather(&|i| sphere_radius(pc, i, src.inv_h)));
    let a = std::array::from_fn(|c| match direct {
        Some(v) if c == 0 && perm.is_none() => Cow::Borrowed(v),
        _ => Cow::Owned(gather(&|i| value(i, c))),
    });
    let (mut sum_at, mut inv_sums) = (Vec::new(), Vec::new());
    if let Some(r) = r.as_ref().filter(|_| sums) {
        let h = src.s.voxel_size;
        let count = |j: usize| if r[j] > 0.0 { dj(j).map_or(1, |d| sample_count(d, h)) as u64 } else { 0 };
        let mut acc = 0u64;
        sum_at = (0..p.len())
            .map(|j| {
                let o = acc;
                acc += count(j);
                o
            })
            .collect();
        inv_sums = (0..p.len())
            .into_par_iter()
            .flat_map_iter(|j| {
                let (pj, dvj, rj) = (p[j] - src.s.origin, dj(j).unwrap_or(DVec3::ZERO), r[j]);
                let n = dj(j).map_or(1, |d| sample_count(d, h));
                let n = if rj > 0.0 { n } else { 0 };
                (0..n).map(move |k| 1.0 / sphere_weight_sum(sub_position(pj, dvj, k, n, src.inv_h), rj))
            })
            .collect();
    }
    Sorted { p, origin: src.s.origin, d, d_scale, r, sum_at, inv_sums, a }
}

/// The exact chord smear of the voxel-space segment `a + dv·t`, `t ∈ [0, 1]`, clipped to the
/// voxels `lo..=hi`: calls `f(voxel, t_out − t_in)` for each voxel the clipped segment crosses (a
/// 3D DDA, Amanatides–Woo). Every parameter is a plane crossing `(plane − a)/dv` (or 0, 1), the
/// same expression in every block, so the shares of neighbouring blocks meet exactly and sum to 1
/// over the whole segment (to rounding). `dv` must be non-zero.
#[inline]
pub(crate) fn chord_shares(a: DVec3, dv: DVec3, lo: IVec3, hi: IVec3, mut f: impl FnMut(IVec3, f64)) {
    // Parameter of the crossing of plane `x = c` along axis `k`.
    let tp = |k: usize, c: i32| (c as f64 - a[k]) / dv[k];
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for k in 0..3 {
        if dv[k] == 0.0 {
            let c = ifloor(a[k]);
            if c < lo[k] || c > hi[k] {
                return;
            }
        } else if dv[k] > 0.0 {
            t0 = t0.max(tp(k, lo[k]));
            t1 = t1.min(tp(k, hi[k] + 1));
        } else {
            t0 = t0.max(tp(k, hi[k] + 1));
            t1 = t1.min(tp(k, lo[k]));
        }
    }
    if !(t0 < t1) {
        return;
    }
    // The voxel containing the parameter t0 (entered at or before t0, left after it), found from
    // the same plane crossings as the steps, then the next crossing on each axis.
    let mut c = IVec3::ZERO;
    let mut tn = DVec3::splat(f64::INFINITY);
    let mut step = IVec3::ZERO;
    for k in 0..3 {
        let mut ck = ifloor(a[k] + dv[k] * t0).clamp(lo[k], hi[k]);
        if dv[k] > 0.0 {
            while ck < hi[k] && tp(k, ck + 1) <= t0 {
                ck += 1;
            }
            while ck > lo[k] && tp(k, ck) > t0 {
                ck -= 1;
            }
            tn[k] = tp(k, ck + 1);
            step[k] = 1;
        } else if dv[k] < 0.0 {
            while ck > lo[k] && tp(k, ck) <= t0 {
                ck -= 1;
            }
            while ck < hi[k] && tp(k, ck + 1) > t0 {
                ck += 1;
            }
            tn[k] = tp(k, ck);
            step[k] = -1;
        } else {
            ck = ifloor(a[k]);
        }
        c[k] = ck;
    }
    let mut t = t0;
    loop {
        let k = crate::geom::min_axis(tn);
        let end = tn[k].min(t1);
        if end > t {
            f(c, end - t);
            t = end;
        }
        if tn[k] >= t1 {
            return;
        }
        c[k] += step[k];
        if c[k] < lo[k] || c[k] > hi[k] {
            return;
        }
        tn[k] = if step[k] > 0 { tp(k, c[k] + 1) } else { tp(k, c[k]) };
    }
}

/// The sub-samples `k0..k1` of a smeared point (voxel-space start `a`, displacement `dv`, `n`
/// samples) that can reach the voxels `lo..=hi` with a footprint of radius `reach`; conservative
/// by a sample on each side (each sample's voxels are still checked).
#[inline]
fn sample_range(a: DVec3, dv: DVec3, n: usize, lo: IVec3, hi: IVec3, reach: f64) -> (usize, usize) {
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for ax in 0..3 {
        if dv[ax].abs() > 1e-9 {
            let u = (lo[ax] as f64 - reach - a[ax]) / dv[ax];
            let v = (hi[ax] as f64 + 1.0 + reach - a[ax]) / dv[ax];
            t0 = t0.max(u.min(v));
            t1 = t1.min(u.max(v));
        }
    }
    if t0 > t1 {
        return (0, 0);
    }
    let k0 = (t0 * n as f64 - 1.5).max(0.0) as usize;
    let k1 = ((t1 * n as f64 + 1.5).max(0.0) as usize).min(n);
    (k0, k1)
}

/// One block's splat: home points, then neighbours, each in sorted order. Returns the block's
/// values (`C` channels, channel-major) and active bits when a voxel is touched.
fn splat_block<const C: usize>(src: &Src, st: &Sorted<'_, C>, bc: IVec3, points: impl Iterator<Item = usize>, average: bool) -> Option<(IVec3, Vec<f32>, Box<[u64]>)> {
    let inv_h = src.inv_h;
    let h = src.s.voxel_size;
    let mut num = [[0.0f64; C]; 512];
    let mut den = [0.0f64; 512];
    let base: IVec3 = bc << 3i32;
    let block = Box3i::new(base, base + IVec3::splat(7));
    for j in points {
        let p = st.rel(j);
        let a: [f64; C] = std::array::from_fn(|c| st.a[c][j]);
        let (n, d) = match st.smear(j) {
            Some(d) => (sample_count(d, h), d),
            None => (1, DVec3::ZERO),
        };
        let r = st.r.as_ref().map_or(0.0, |r| r[j]);
        // The nearest filter's exact chord smear (see the module docs) weighs by chord shares.
        let chord = r == 0.0 && src.s.filter == SplatFilter::Nearest && d != DVec3::ZERO;
        let w_sub = if chord { 1.0 } else { 1.0 / n as f64 };
        let mut add = |o: usize, w: f64| {
            let ws = w * w_sub;
            for c in 0..C {
                num[o][c] += ws * a[c];
            }
            if average {
                den[o] += ws;
            }
        };
        if chord {
            chord_shares(p * inv_h, d * inv_h, block.min, block.max, |ijk, share| {
                let l = ijk - base;
                add((l.x + 8 * (l.y + 8 * l.z)) as usize, share)
            });
            continue;
        }
        let (k0, k1) = if n > 1 { sample_range(p * inv_h, d * inv_h, n, block.min, block.max, r + 1.5) } else { (0, 1) };
        for k in k0..k1 {
            let vs = if st.d.is_some() { sub_position(p, d, k, n, inv_h) } else { p * inv_h };
            if r > 0.0 {
                // The block's rows of the ball, weights `(1 − d/r)/Σ` (one square root per voxel
                // and one per row, no test outside the ball).
                let inv_sum = st.inv_sums[st.sum_at[j] as usize + k];
                let inv_r = 1.0 / r;
                sphere_rows(vs, r, block, |y, z, x0, x1, d2yz| {
                    let row = (8 * (y - base.y) + 64 * (z - base.z) - base.x) as isize;
                    for x in x0..=x1 {
                        let dx = x as f64 + 0.5 - vs.x;
                        let w = 1.0 - (dx * dx + d2yz).sqrt() * inv_r;
                        // In 0..512 by construction; the mask lets the compiler drop the check.
                        add((row + x as isize) as usize & 511, w * inv_sum);
                    }
                });
                continue;
            }
            match src.s.filter {
                SplatFilter::Nearest => {
                    let l = floor3(vs) - base;
                    if (l.x as u32) < 8 && (l.y as u32) < 8 && (l.z as u32) < 8 {
                        add((l.x + 8 * (l.y + 8 * l.z)) as usize, 1.0);
                    }
                }
                SplatFilter::Trilinear => add_trilinear(vs, base, &mut add),
            }
        }
    }
    finish_block::<C>(bc, average, |o, c| num[o][c], |o| den[o])
}

/// The trilinear footprint of voxel-space `vs` inside the block at voxel `base`: `add(o, w)` for
/// each of the 8 corners in the block (`o` its index in the block, x fastest), in corner order.
#[inline(always)]
pub(crate) fn add_trilinear(vs: DVec3, base: IVec3, mut add: impl FnMut(usize, f64)) {
    let b = floor3(vs - 0.5);
    let t = vs - 0.5 - b.as_dvec3();
    let l = b - base;
    let (wx, wy, wz) = ([1.0 - t.x, t.x], [1.0 - t.y, t.y], [1.0 - t.z, t.z]);
    if (l.x as u32) < 7 && (l.y as u32) < 7 && (l.z as u32) < 7 {
        // The whole stencil inside the block: no per-corner test.
        let o = (l.x + 8 * (l.y + 8 * l.z)) as usize;
        for k in 0..8 {
            let (x, y, z) = (k & 1, (k >> 1) & 1, k >> 2);
            add(o + x + 8 * y + 64 * z, wx[x] * wy[y] * wz[z]);
        }
    } else {
        footprint(vs, SplatFilter::Trilinear, |ijk, w| {
            let c = ijk - base;
            if (c.x as u32) < 8 && (c.y as u32) < 8 && (c.z as u32) < 8 {
                add((c.x + 8 * (c.y + 8 * c.z)) as usize, w);
            }
        });
    }
}

/// Block `bc`'s `f32` values (`C` channels, channel-major) and active bits from its sums:
/// `num(o, c)` is channel `c`'s mass at voxel `o`, `den(o)` its weight sum (read when
/// `average`, whose values are `num / den`). A voxel is active when it received weight
/// (`average`) or non-zero mass; `None` when no voxel is.
pub(crate) fn finish_block<const C: usize>(
    bc: IVec3,
    average: bool,
    num: impl Fn(usize, usize) -> f64,
    den: impl Fn(usize) -> f64,
) -> Option<(IVec3, Vec<f32>, Box<[u64]>)> {
    let mut active = vec![0u64; 8].into_boxed_slice();
    let mut values = vec![0.0f32; 512 * C];
    for o in 0..512 {
        let touched = if average { den(o) > 0.0 } else { (0..C).any(|c| num(o, c) != 0.0) };
        if touched {
            active[o / 64] |= 1 << (o % 64);
            for c in 0..C {
                values[c * 512 + o] = if average { (num(o, c) / den(o)) as f32 } else { num(o, c) as f32 };
            }
        }
    }
    active.iter().any(|w| *w != 0).then_some((bc, values, active))
}

/// Tiles of the sphere fast path: 2×2×2 blocks (16³ voxels). A sphere whose footprint box is at
/// most `TILE_REACH` voxels wide and starts in a tile writes only that tile's blocks and the next
/// two blocks up on each axis, so tiles of one parity class (8 classes) never write the same
/// block.
const TILE_REACH: i32 = 16;

/// Whether every point is an unsmeared sphere whose footprint box fits [`TILE_REACH`].
fn spheres_fit_tiles(src: &Src) -> bool {
    let pc = src.pc;
    pc.pscale.is_some()
        && (0..pc.len()).into_par_iter().all(|i| {
            sphere_radius(pc, i, src.inv_h) > 0.0 && {
                let b = src.point_box(i).0;
                (b.max - b.min).max_element() < TILE_REACH
            }
        })
}

/// f64 accumulators of one block: `C` channels of mass (channel-major), then the weights.
type Acc = Option<Box<[f64]>>;

/// The sphere fast path: each sphere is evaluated once, from its home block's tile: its cone
/// weights row by row into a buffer, their sum, then `w/Σ` added into every block it reaches.
/// Tiles are processed by parity class, the tiles of a class in parallel (they write disjoint
/// blocks, each block locked by one tile at a time), each tile's home points in block-id and
/// sorted order: every voxel receives its contributions in an order fixed by the points, so the
/// result is bit-identical for any thread count.
fn splat_spheres_at_home<const C: usize>(src: &Src, st: &Sorted<'_, C>, home: &[std::ops::Range<usize>], index: &BlockIndex, average: bool) -> Vec<(IVec3, Vec<f32>, Box<[u64]>)> {
    use std::sync::Mutex;
    let nb = index.len();
    let store: Vec<Mutex<Acc>> = (0..nb).map(|_| Mutex::new(None)).collect();
    // Home blocks grouped by tile, in (class, tile, block id) order.
    let mut keyed: Vec<TileKey> = (0..nb)
        .filter(|&b| !home[b].is_empty())
        .map(|b| {
            let t = index.coord(b) >> 1i32;
            ((t.x & 1) | (t.y & 1) << 1 | (t.z & 1) << 2, (t.z, t.y, t.x), b)
        })
        .collect();
    keyed.sort_unstable();
    let inv_h = src.inv_h;
    for class in 0..8 {
        let lo = keyed.partition_point(|k| k.0 < class);
        let hi = keyed.partition_point(|k| k.0 <= class);
        let mut tiles: Vec<&[TileKey]> = Vec::new();
        let mut rest = &keyed[lo..hi];
        while let Some(first) = rest.first() {
            let n = rest.iter().take_while(|k| k.1 == first.1).count();
            tiles.push(&rest[..n]);
            rest = &rest[n..];
        }
        tiles.into_par_iter().for_each(|tile| {
            let t = tile[0].1;
            let t0 = IVec3::new(t.2, t.1, t.0) << 1i32;
            // The 4³ blocks this tile can write, locked on first use (no other tile of the class
            // touches them).
            let mut held: Vec<Option<std::sync::MutexGuard<'_, Acc>>> = (0..64).map(|_| None).collect();
            let (mut rows, mut ws): (Vec<SphereRow>, Vec<f64>) = (Vec::new(), Vec::new());
            for &(_, _, b) in tile {
                for j in home[b].clone() {
                    let (vs, r) = (st.rel(j) * inv_h, st.r.as_ref().map_or(0.0, |r| r[j]));
                    let a: [f64; C] = std::array::from_fn(|c| st.a[c][j]);
                    let inv_r = 1.0 / r;
                    rows.clear();
                    ws.clear();
                    sphere_rows(vs, r, sphere_box(vs, r), |y, z, x0, x1, d2yz| {
                        rows.push((y, z, x0, x1));
                        for x in x0..=x1 {
                            let dx = x as f64 + 0.5 - vs.x;
                            ws.push(1.0 - (dx * dx + d2yz).sqrt() * inv_r);
                        }
                    });
                    let inv_sum = 1.0 / ws.iter().fold(0.0, |s, w| s + w);
                    for w in ws.iter_mut() {
                        *w *= inv_sum;
                    }
                    let mut k = 0;
                    for &(y, z, x0, x1) in &rows {
                        let mut x = x0;
                        while x <= x1 {
                            // The row's run inside one block.
                            let bc = IVec3::new(x >> 3, y >> 3, z >> 3);
                            let end = x1.min((bc.x << 3) + 7);
                            let rel = bc - t0;
                            let slot = &mut held[(rel.x + 4 * (rel.y + 4 * rel.z)) as usize & 63];
                            let guard = slot.get_or_insert_with(|| store[index.id(bc)].lock().unwrap_or_else(|e| e.into_inner()));
                            let acc = guard.get_or_insert_with(|| vec![0.0; 512 * (C + 1)].into_boxed_slice());
                            // The run's voxels and weights as slices of one length (no index checks).
                            let (o0, len) = (((x & 7) + 8 * ((y & 7) + 8 * (z & 7))) as usize, (end - x + 1) as usize);
                            let run = &ws[k..k + len];
                            for c in 0..C {
                                for (v, w) in acc[c * 512 + o0..c * 512 + o0 + len].iter_mut().zip(run) {
                                    *v += w * a[c];
                                }
                            }
                            if average {
                                for (v, w) in acc[C * 512 + o0..C * 512 + o0 + len].iter_mut().zip(run) {
                                    *v += w;
                                }
                            }
                            k += len;
                            x = end + 1;
                        }
                    }
                }
            }
        });
    }
    store
        .into_par_iter()
        .enumerate()
        .filter_map(|(b, m)| {
            let acc = m.into_inner().unwrap_or_else(|e| e.into_inner())?;
            finish_block::<C>(index.coord(b), average, |o, c| acc[c * 512 + o], |o| acc[C * 512 + o])
        })
        .collect()
}

/// What [`splat_all`] returns: `(block, values, active)` of the touched blocks, the domain, the
/// sub-sample count and whether the leaf runs were the bins.
type Splatted = (Vec<(IVec3, Vec<f32>, Box<[u64]>)>, Box3i, u64, bool);

/// Bin (by the leaf runs when every point lies in its run's block, else by sorting) and splat
/// every block.
fn splat_all<const C: usize>(
    pc: &PointCloud,
    s: &SplatSettings,
    value: impl Fn(usize, usize) -> f64 + Sync,
    direct: Option<&[f64]>,
    average: bool,
    runs: Option<&LeafRuns>,
) -> Result<Splatted, ModelError> {
    let smear = pc.v.is_some() && s.shutter_seconds > 0.0;
    let mut src = Src { pc, s, inv_h: 1.0 / s.voxel_size, smear, min_home: false };
    let per_point = 24 + 8 * C as u64 + if smear { 24 } else { 0 } + if pc.pscale.is_some() { 24 } else { 0 };
    let fast = !smear && spheres_fit_tiles(&src);
    src.min_home = fast;
    let acc_bytes = if fast { 512 * 8 * (C as u64 + 1) } else { 0 };
    let bins = bin(&src, per_point, !fast, acc_bytes, runs)?;
    let st = sort_points::<C>(&src, bins.perm.as_deref(), value, direct, !fast);
    let leaf_runs = bins.perm.is_none();
    if fast {
        return Ok((splat_spheres_at_home::<C>(&src, &st, &bins.home, &bins.index, average), bins.domain, bins.samples, leaf_runs));
    }
    let (home, os, others) = (&bins.home, &bins.other_start, &bins.others);
    let ids: Vec<usize> = (0..bins.index.len()).filter(|&b| !home[b].is_empty() || os[b + 1] > os[b]).collect();
    let blocks = ids
        .into_par_iter()
        .with_max_len(4)
        .filter_map(|b| {
            let pts = home[b].clone().chain(others[os[b]..os[b + 1]].iter().map(|&j| j as usize));
            splat_block::<C>(&src, &st, bins.index.coord(b), pts, average)
        })
        .collect();
    Ok((blocks, bins.domain, bins.samples, leaf_runs))
}

fn new_field<T: crate::value::Value>(dom: Box3i, s: &SplatSettings, background: T) -> SparseField<T> {
    let extents = if dom.is_empty() { Box3i::from_res(IVec3::ONE) } else { dom };
    let mut field = SparseField::new(extents, extents, background);
    field.set_mapping(Mapping::Matrix(MatrixMapping::uniform(s.voxel_size, s.origin, extents)));
    field
}

pub(crate) fn scalar_field(blocks: Vec<(IVec3, Vec<f32>, Box<[u64]>)>, dom: Box3i, s: &SplatSettings) -> (SparseField<f32>, usize) {
    let mut field = new_field(dom, s, 0.0f32);
    let n = blocks.len();
    for (bc, values, active) in blocks {
        field.set_block(bc, Block::Dense(DenseBlock { values: values.into_boxed_slice(), active }));
    }
    (field, n)
}

/// Splat the points' mass (`density`, default 1 per point); see the module doc.
pub fn splat_mass(pc: &PointCloud, s: &SplatSettings) -> Result<(SparseField<f32>, SplatReport), ModelError> {
    splat_mass_runs(pc, None, s)
}

/// [`splat_mass`] of points grouped in leaf runs (a `.vdb` points file's order): when every
/// point lies in its run's block, the runs are the bins and the counting sort is skipped; the
/// grid is bit-identical to [`splat_mass`] of the same points either way.
pub fn splat_mass_runs(pc: &PointCloud, runs: Option<&LeafRuns>, s: &SplatSettings) -> Result<(SparseField<f32>, SplatReport), ModelError> {
    check(pc, s)?;
    let mass = |i: usize, _| pc.density.as_ref().map_or(1.0, |d| d[i]);
    let (blocks, dom, samples, leaf_runs) = splat_all::<1>(pc, s, mass, pc.density.as_deref(), false, runs)?;
    let (field, n) = scalar_field(blocks, dom, s);
    let report = SplatReport { points: pc.len(), samples, domain: dom, allocated_blocks: n, allocated_bytes: n as u64 * super::modeler::BLOCK_BYTES, leaf_runs, in_place: false };
    Ok((field, report))
}

/// The weighted average `Σ wᵢ aᵢ / Σ wᵢ` of `attr` (one value per point) over the voxels the
/// points reach, trilinear weights (OpenVDB's `rasterizeTrilinear` transfer); voxels no point
/// reaches stay inactive at 0.
pub fn transfer_average(pc: &PointCloud, attr: &[f64], s: &SplatSettings) -> Result<SparseField<f32>, ModelError> {
    transfer_average_runs(pc, attr, None, s)
}

/// [`transfer_average`] of points grouped in leaf runs (see [`splat_mass_runs`]); bit-identical
/// to it.
pub fn transfer_average_runs(pc: &PointCloud, attr: &[f64], runs: Option<&LeafRuns>, s: &SplatSettings) -> Result<SparseField<f32>, ModelError> {
    check(pc, s)?;
    if attr.len() != pc.len() {
        return Err(ModelError::Invalid(format!("attribute has {} values for {} points", attr.len(), pc.len())));
    }
    let (blocks, dom, _, _) = splat_all::<1>(pc, s, |i, _| attr[i], Some(attr), true, runs)?;
    Ok(scalar_field(blocks, dom, s).0)
}

/// [`transfer_average`] of a vector attribute (e.g. velocity `v` or colour `Cd`), per component
/// with the same weights.
pub fn transfer_average_vec3(pc: &PointCloud, attr: &[DVec3], s: &SplatSettings) -> Result<SparseField<glam::Vec3>, ModelError> {
    transfer_average_vec3_runs(pc, attr, None, s)
}

/// [`transfer_average_vec3`] of points grouped in leaf runs (see [`splat_mass_runs`]);
/// bit-identical to it.
pub fn transfer_average_vec3_runs(pc: &PointCloud, attr: &[DVec3], runs: Option<&LeafRuns>, s: &SplatSettings) -> Result<SparseField<glam::Vec3>, ModelError> {
    check(pc, s)?;
    if attr.len() != pc.len() {
        return Err(ModelError::Invalid(format!("attribute has {} values for {} points", attr.len(), pc.len())));
    }
    let (blocks, dom, _, _) = splat_all::<3>(pc, s, |i, c| attr[i][c], None, true, runs)?;
    let mut field = new_field(dom, s, glam::Vec3::ZERO);
    for (bc, v, active) in blocks {
        let values: Vec<glam::Vec3> = (0..512).map(|o| glam::Vec3::new(v[o], v[512 + o], v[1024 + o])).collect();
        field.set_block(bc, Block::Dense(DenseBlock { values: values.into_boxed_slice(), active }));
    }
    Ok(field)
}

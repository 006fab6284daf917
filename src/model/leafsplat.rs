//! Splatting a `.vdb` points file from its leaves in place, on the file's own lattice
//! (`SplatSettings::origin` = translation − h/2, so an OpenVDB leaf is exactly one 8³ block).
//!
//! The points are never copied: each point's voxel-space position is `vs = ijk + ½ + P`, with
//! `ijk` its voxel (from the leaf's offsets array) and `P` OpenVDB's offset from the voxel
//! centre, both read from the grid's own arrays ([`PointGridInPlace`]). `vs` is exact in f64
//! (integer voxel + ½ + an f32), so the nearest voxel `ijk + floor(½ + P)` is OpenVDB's own
//! `Coord::round(ijk + P)` bit for bit; the trilinear and chord-smear weights differ from the
//! copy path's `(p − o)/h` in the last bits only.
//!
//! * Nearest, no smear: one pass per leaf into its own block (a point with a `P` component of
//!   exactly +½ on the leaf's upper face belongs to the next block: then the copy path runs).
//! * Trilinear (mass or weighted average) and the nearest chord smear: each block gathers, in a
//!   fixed order (its own leaf, then every other leaf that can reach it, in leaf order), the
//!   points of each leaf's voxels that can reach it (for trilinear, the leaf's face layer),
//!   their footprints clipped to the block. Which leaves reach a block comes from each leaf's
//!   extent (for the smear, from its points' segments in a first pass).
//!
//! Each block's sums depend only on the points, so the grid is bit-identical for any thread
//! count. Not covered here, and splatted by the copy path (`read_points_f64`'s copy from the same
//! grid, then `splat_mass_runs` / `transfer_average_runs`): a lattice other than the file's,
//! the trilinear smear, a point whose `P` lies outside `[−½, ½]` or is not finite, a density
//! that is negative or not finite, a velocity that is not finite (the copy path refuses these by
//! name), and reaches beyond 2²⁰ voxels. Spheres (`pscale`) are not read here: their splat is
//! `splat_mass_runs` of the copy.

use super::ModelError;
use super::points::PointCloud;
use super::splat::{LeafRuns, SplatFilter, SplatReport, SplatSettings, add_trilinear, chord_shares, finish_block, floor3, sample_count, scalar_field};
use crate::field::SparseField;
use crate::geom::Box3i;
use crate::vdb::points::{PointGridInPlace, PointLeaf};
use glam::{DVec3, IVec3};
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering::Relaxed};

/// One block's values (channel-major), active bits, at its block coordinates.
type BlockOut = (IVec3, Vec<f32>, Box<[u64]>);
/// A block task's result: the block (when touched), the footprints' voxel box of its own leaf's
/// points and their sub-sample count.
type BlockTask = (Option<BlockOut>, Box3i, u64);

/// Reach beyond a leaf, in voxels, above which the copy path runs.
const MAX_EXT: i32 = 1 << 20;

/// What the in-place splat does per point.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Kind {
    /// The containing voxel, no smear.
    Nearest,
    /// Tent weights over 8 voxels, no smear.
    Trilinear,
    /// The nearest filter's exact chord smear along `v · shutter`.
    Chord,
}

/// The in-place splat's view of the grid and settings.
struct Ctx<'a> {
    g: &'a PointGridInPlace,
    kind: Kind,
    average: bool,
    /// Voxel-space smear per unit velocity: shutter seconds ÷ voxel size.
    shutter: f64,
    inv_h: f64,
    h: f64,
}

impl Ctx<'_> {
    /// Point `i` of `leaf` at voxel `ijk` (global): its voxel-space position, or `None` when `P`
    /// is not finite or leaves `[−½, ½]`.
    #[inline(always)]
    fn vs(leaf: &PointLeaf, ijk: IVec3, i: usize) -> Option<DVec3> {
        let p = leaf.p[i];
        let ok = p.iter().all(|c| c.abs() <= 0.5);
        ok.then(|| ijk.as_dvec3() + 0.5 + DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
    }

    /// The mass (or averaged value) of point `i`, or `None` when negative or not finite.
    #[inline(always)]
    fn value(&self, leaf: &PointLeaf, i: usize) -> Option<f64> {
        let d = leaf.density.map_or(1.0, |d| d[i] as f64);
        (d.is_finite() && d >= 0.0).then_some(d)
    }

    /// Point `i`'s smear in voxel space (zero without a smear), or `None` when not finite.
    #[inline(always)]
    fn smear(&self, leaf: &PointLeaf, i: usize) -> Option<DVec3> {
        match (self.kind, leaf.v) {
            (Kind::Chord, Some(v)) => {
                let w = DVec3::new(v[i][0] as f64, v[i][1] as f64, v[i][2] as f64);
                w.is_finite().then(|| w * self.shutter * self.inv_h)
            }
            _ => Some(DVec3::ZERO),
        }
    }
}

/// The global voxel of leaf-local offset `o` (OpenVDB's order: `64 x + 8 y + z`).
#[inline(always)]
fn voxel(origin: IVec3, o: usize) -> IVec3 {
    origin + IVec3::new((o >> 6) as i32, ((o >> 3) & 7) as i32, (o & 7) as i32)
}

/// Calls `f(ijk, i)` for every point `i` of `leaf` (its voxel `ijk`, global) in the leaf's
/// order, stopping at the first `false`; whether every call returned `true`.
#[inline(always)]
fn each_point(leaf: &PointLeaf, mut f: impl FnMut(IVec3, usize) -> bool) -> bool {
    let mut start = 0usize;
    for (o, &end) in leaf.offsets.iter().enumerate() {
        let end = end as usize;
        if end != start {
            let ijk = voxel(leaf.origin, o);
            if !(start..end).all(|i| f(ijk, i)) {
                return false;
            }
            start = end;
        }
    }
    true
}

/// The nearest splat of one leaf into its own block. `None` in the block slot with `bad` set when
/// a value is out of range or a point's voxel lies outside the leaf.
fn nearest_leaf(c: &Ctx, leaf: &PointLeaf, bad: &AtomicBool) -> BlockTask {
    let (mut num, mut den) = ([0.0f64; 512], [0.0f64; 512]);
    let (mut lo, mut hi) = (IVec3::splat(i32::MAX), IVec3::splat(i32::MIN));
    let ok = each_point(leaf, |ijk, i| {
        let (Some(vs), Some(m)) = (Ctx::vs(leaf, ijk, i), c.value(leaf, i)) else { return false };
        let v = floor3(vs);
        let l = v - leaf.origin;
        if (l.x as u32) >= 8 || (l.y as u32) >= 8 || (l.z as u32) >= 8 {
            return false;
        }
        lo = lo.min(v);
        hi = hi.max(v);
        let k = (l.x + 8 * (l.y + 8 * l.z)) as usize;
        num[k] += m;
        if c.average {
            den[k] += 1.0;
        }
        true
    });
    if !ok {
        bad.store(true, Relaxed);
        return (None, Box3i::EMPTY, 0);
    }
    let n = leaf.p.len() as u64;
    let dom = if n == 0 { Box3i::EMPTY } else { Box3i::new(lo, hi) };
    (finish_block::<1>(leaf.origin >> 3, c.average, |o, _| num[o], |o| den[o]), dom, n)
}

/// How far a leaf's points reach beyond its voxels, below and above (voxels, per axis), for the
/// gather kinds; `None` when a point's `P` or `v` is out of range (the copy path runs).
fn leaf_ext(c: &Ctx, leaf: &PointLeaf) -> Option<(IVec3, IVec3)> {
    if c.kind == Kind::Trilinear {
        // vs − ½ = ijk + P with P in [−½, ½]: the corners lie in ijk − 1 ..= ijk + 1.
        return Some((IVec3::ONE, IVec3::ONE));
    }
    let (mut lo, mut hi) = (IVec3::ZERO, IVec3::ZERO);
    let ok = each_point(leaf, |ijk, i| {
        let (Some(vs), Some(d)) = (Ctx::vs(leaf, ijk, i), c.smear(leaf, i)) else { return false };
        if d.abs().max_element() > MAX_EXT as f64 {
            return false;
        }
        let (a, b) = (floor3(vs.min(vs + d)), floor3(vs.max(vs + d)));
        lo = lo.max(ijk - a);
        hi = hi.max(b - ijk);
        true
    });
    ok.then_some((lo, hi))
}

/// One block's gather: the points of `leaves` (its own leaf first, when it has one) that can
/// reach it, in order; `own` validates and measures the own leaf's points (each point is the own
/// point of exactly one block). Sets `bad` when a value is out of range.
fn gather_block(c: &Ctx, bc: IVec3, leaves: &[u32], own: bool, ext: &[(IVec3, IVec3)], bad: &AtomicBool) -> BlockTask {
    let (mut num, mut den) = ([0.0f64; 512], [0.0f64; 512]);
    let base = bc << 3i32;
    let block = Box3i::new(base, base + IVec3::splat(7));
    let (mut lo, mut hi) = (IVec3::splat(i32::MAX), IVec3::splat(i32::MIN));
    let mut samples = 0u64;
    for (n, &k) in leaves.iter().enumerate() {
        let leaf = c.g.leaf(k as usize);
        let is_own = own && n == 0;
        let (el, eh) = ext[k as usize];
        // The leaf's voxels whose points can reach the block (all of them for its own block).
        let a = (base - eh).max(leaf.origin) - leaf.origin;
        let b = (base + 7 + el).min(leaf.origin + 7) - leaf.origin;
        if a.cmpgt(b).any() {
            continue;
        }
        for x in a.x..=b.x {
            for y in a.y..=b.y {
                let row = (64 * x + 8 * y) as usize;
                let (z0, z1) = (row + a.z as usize, row + b.z as usize);
                let mut start = if z0 == 0 { 0 } else { leaf.offsets[z0 - 1] as usize };
                for o in z0..=z1 {
                    let end = leaf.offsets[o] as usize;
                    if end == start {
                        continue;
                    }
                    let ijk = voxel(leaf.origin, o);
                    for i in start..end {
                        let (Some(vs), Some(m), Some(d)) = (Ctx::vs(&leaf, ijk, i), c.value(&leaf, i), c.smear(&leaf, i)) else {
                            bad.store(true, Relaxed);
                            return (None, Box3i::EMPTY, 0);
                        };
                        let mut add = |o: usize, w: f64| {
                            num[o] += w * m;
                            if c.average {
                                den[o] += w;
                            }
                        };
                        match c.kind {
                            Kind::Chord if d != DVec3::ZERO => {
                                chord_shares(vs, d, block.min, block.max, |v, share| {
                                    let l = v - base;
                                    add((l.x + 8 * (l.y + 8 * l.z)) as usize, share)
                                });
                            }
                            Kind::Chord | Kind::Nearest => {
                                let l = floor3(vs) - base;
                                if (l.x as u32) < 8 && (l.y as u32) < 8 && (l.z as u32) < 8 {
                                    add((l.x + 8 * (l.y + 8 * l.z)) as usize, 1.0);
                                }
                            }
                            Kind::Trilinear => add_trilinear(vs, base, &mut add),
                        }
                        if is_own {
                            let (p, q) = match c.kind {
                                Kind::Trilinear => (floor3(vs - 0.5), floor3(vs - 0.5) + IVec3::ONE),
                                _ => (floor3(vs.min(vs + d)), floor3(vs.max(vs + d))),
                            };
                            lo = lo.min(p);
                            hi = hi.max(q);
                            samples += if c.kind == Kind::Chord { sample_count(d * c.h, c.h) as u64 } else { 1 };
                        }
                    }
                    start = end;
                }
            }
        }
    }
    let dom = if lo.x > hi.x { Box3i::EMPTY } else { Box3i::new(lo, hi) };
    (finish_block::<1>(bc, c.average, |o, _| num[o], |o| den[o]), dom, samples)
}

/// The in-place splat: the blocks, the footprints' voxel box and the sub-sample count, or
/// `None` when the copy path must run instead (see the module doc).
fn splat_in_place(g: &PointGridInPlace, s: &SplatSettings, average: bool) -> Result<Option<(Vec<BlockOut>, Box3i, u64)>, ModelError> {
    let Some(lat) = g.lattice() else { return Ok(None) };
    if lat.voxel_size != s.voxel_size || lat.translation - 0.5 * lat.voxel_size != s.origin {
        return Ok(None);
    }
    if !(s.shutter_seconds >= 0.0 && s.shutter_seconds.is_finite()) {
        return Err(ModelError::Invalid(format!("shutter {} s: must be finite and ≥ 0", s.shutter_seconds)));
    }
    let smear = g.has_velocity() && s.shutter_seconds > 0.0;
    let kind = match (s.filter, smear) {
        (SplatFilter::Nearest, false) => Kind::Nearest,
        (SplatFilter::Trilinear, false) => Kind::Trilinear,
        (SplatFilter::Nearest, true) => Kind::Chord,
        (SplatFilter::Trilinear, true) => return Ok(None),
    };
    let nl = g.leaf_count();
    // Leaf origins far from the lattice origin: the copy path's reach check names them.
    if (0..nl).any(|k| g.leaf(k).origin.abs().max_element() > (1 << 29) - 2 * MAX_EXT) {
        return Ok(None);
    }
    let c = Ctx { g, kind, average, shutter: s.shutter_seconds, inv_h: 1.0 / s.voxel_size, h: s.voxel_size };
    let bad = AtomicBool::new(false);
    let block_bytes = super::modeler::BLOCK_BYTES;
    let refuse = |blocks: u64| {
        ModelError::Invalid(format!(
            "splatting needs {:.0} MiB of blocks at voxel size {}, above the limit of {:.0} MiB: use a larger voxel size",
            (blocks * block_bytes) as f64 / (1 << 20) as f64,
            s.voxel_size,
            s.max_memory as f64 / (1 << 20) as f64
        ))
    };
    let tasks: Vec<BlockTask> = if kind == Kind::Nearest {
        if nl as u64 * block_bytes > s.max_memory {
            return Err(refuse(nl as u64));
        }
        (0..nl).into_par_iter().map(|k| nearest_leaf(&c, &g.leaf(k), &bad)).collect()
    } else {
        let ext: Vec<Option<(IVec3, IVec3)>> = (0..nl).into_par_iter().map(|k| leaf_ext(&c, &g.leaf(k))).collect();
        let Some(ext) = ext.into_iter().collect::<Option<Vec<_>>>() else { return Ok(None) };
        let reach = |k: usize| {
            let (o, (el, eh)) = (g.leaf(k).origin, ext[k]);
            Box3i::new((o - el) >> 3, (o + 7 + eh) >> 3)
        };
        let pairs_n: u64 = (0..nl).map(|k| reach(k).volume()).sum();
        if pairs_n.saturating_mul(16) > s.max_memory {
            return Err(refuse(pairs_n));
        }
        // (block z, y, x, leaf), sorted: each block's leaves in leaf order.
        let mut pairs: Vec<(i32, i32, i32, u32)> = (0..nl).into_par_iter().flat_map_iter(|k| reach(k).iter().map(move |b| (b.z, b.y, b.x, k as u32))).collect();
        pairs.par_sort_unstable();
        let mut groups: Vec<(IVec3, usize, usize)> = Vec::new();
        for (j, p) in pairs.iter().enumerate() {
            match groups.last_mut() {
                Some(g) if (g.0.z, g.0.y, g.0.x) == (p.0, p.1, p.2) => g.2 = j + 1,
                _ => groups.push((IVec3::new(p.2, p.1, p.0), j, j + 1)),
            }
        }
        if groups.len() as u64 * block_bytes > s.max_memory {
            return Err(refuse(groups.len() as u64));
        }
        groups
            .into_par_iter()
            .map(|(bc, j0, j1)| {
                let mut leaves: Vec<u32> = pairs[j0..j1].iter().map(|p| p.3).collect();
                // The block's own leaf first (a tree has at most one leaf per block).
                let own = leaves.iter().position(|&k| g.leaf(k as usize).origin >> 3 == bc);
                if let Some(q) = own {
                    let k = leaves.remove(q);
                    leaves.insert(0, k);
                }
                gather_block(&c, bc, &leaves, own.is_some(), &ext, &bad)
            })
            .collect()
    };
    if bad.load(Relaxed) {
        return Ok(None);
    }
    let (mut dom, mut samples) = (Box3i::EMPTY, 0u64);
    let mut blocks = Vec::with_capacity(tasks.len());
    for (b, d, n) in tasks {
        dom = dom.union(&d);
        samples += n;
        blocks.extend(b);
    }
    Ok(Some((blocks, dom, samples)))
}

/// The copy path from the same grid: `read_points_f64`'s copy, then the leaf-run splat.
fn copy_path(g: &PointGridInPlace, s: &SplatSettings, average: bool) -> Result<(SparseField<f32>, SplatReport), ModelError> {
    let vp = g.copy_f64().map_err(|e| ModelError::Invalid(e.to_string()))?;
    let runs = LeafRuns { origins: vp.leaves.origins, first: vp.leaves.first };
    let pc = PointCloud { p: vp.p, v: vp.v, pscale: None, density: vp.density, cd: None };
    if average {
        let attr = pc.density.as_deref().ok_or_else(|| no_density(g))?;
        let field = super::transfer_average_runs(&pc, attr, Some(&runs), s)?;
        let n = field.blocks().count();
        let report = SplatReport { points: pc.len(), samples: pc.len() as u64, domain: field.data_window(), allocated_blocks: n, allocated_bytes: n as u64 * super::modeler::BLOCK_BYTES, leaf_runs: false, in_place: false };
        Ok((field, report))
    } else {
        super::splat_mass_runs(&pc, Some(&runs), s)
    }
}

fn no_density(g: &PointGridInPlace) -> ModelError {
    ModelError::Invalid(format!("{}: the weighted average needs a 'density' attribute (open the grid with density)", g.path().display()))
}

/// Dispatch: in place when it applies, else the copy path.
fn splat_leaves(g: &PointGridInPlace, s: &SplatSettings, average: bool) -> Result<(SparseField<f32>, SplatReport), ModelError> {
    if !(s.voxel_size > 0.0 && s.voxel_size.is_finite() && s.origin.is_finite()) {
        return Err(ModelError::Invalid(format!("splat voxel size {} and origin {}: need a positive, finite size and a finite origin", s.voxel_size, s.origin)));
    }
    if average && !g.has_density() {
        return Err(no_density(g));
    }
    if g.is_empty() {
        return Err(ModelError::Invalid(format!("{}: the point grid is empty", g.path().display())));
    }
    match splat_in_place(g, s, average)? {
        Some((blocks, dom, samples)) => {
            let (field, n) = scalar_field(blocks, dom, s);
            let report = SplatReport { points: g.len(), samples, domain: dom, allocated_blocks: n, allocated_bytes: n as u64 * super::modeler::BLOCK_BYTES, leaf_runs: true, in_place: true };
            Ok((field, report))
        }
        None => copy_path(g, s, average),
    }
}

/// Splat the mass (`density`, default 1) of a `.vdb` file's points read in place (see the module
/// doc; `v` smears when the grid was opened with it and `s.shutter_seconds > 0`); the report's
/// `in_place` says whether the in-place path ran (else the copy path did).
pub fn splat_mass_leaves(g: &PointGridInPlace, s: &SplatSettings) -> Result<(SparseField<f32>, SplatReport), ModelError> {
    splat_leaves(g, s, false)
}

/// The weighted average `Σ wᵢ dᵢ / Σ wᵢ` of the points' `density` (OpenVDB's
/// `rasterizeTrilinear` transfer with `s.filter` trilinear), read in place as in
/// [`splat_mass_leaves`].
pub fn transfer_average_leaves(g: &PointGridInPlace, s: &SplatSettings) -> Result<(SparseField<f32>, SplatReport), ModelError> {
    splat_leaves(g, s, true)
}

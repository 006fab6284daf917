//! A level set's band laid out for sphere tracing: the blocks a surface ray reads, each padded with
//! the first voxel layer of its +x, +y, +z neighbours ((e+1)³ values for blocks of edge e), found
//! through a dense block index instead of the field's hashed chunk table.
//!
//! A trilinear read at `vs_p` has its 8 corners in `[i, i+1]³` with `i = floor(vs_p − 0.5)`; they
//! all lie in the padded copy of the block holding `i`, so every read is one index load and 8 loads
//! from one array, with no neighbour case. The values are those of the field and the blend is
//! [`blend8`] with the weights of [`trilinear_corner`], so a read equals
//! [`crate::field::SparseAccessor::trilinear`] bit for bit (tested below). A block whose 2×2×2
//! neighbourhood reads one value everywhere (absent, tiles, uniform blocks of equal value) stores
//! only that value: the blend of 8 equal finite values is that value exactly.
//!
//! # Sign classes and the band walk
//! Every read whose lower corner lies in block `B` (edge `e`) blends only `B`'s padded values, so on
//! the region `[e·B + 0.5, e·B + e + 0.5)³` (voxel space) φ lies within their range. Per block two
//! bits record whether φ may be at or below the isovalue there ([`MAY_BE_BELOW`]) and whether it may
//! be at or above it ([`MAY_BE_ABOVE`]), with a margin of 16 ulps of the block's largest magnitude
//! for the rounding of the blend. A ray that starts above the isovalue cannot cross it in a region
//! without [`MAY_BE_BELOW`] (and the other way round), so [`PaddedBand::walk`] yields only the
//! ray's pieces over blocks it must trace, by a 3D DDA over this half-voxel-shifted block grid. (A
//! second, coarse level of 4³ blocks carrying the union of their classes was tried and was slower
//! on the bunny: nearly every coarse cell the rays cross holds band, so each descent only adds a
//! DDA set-up.)
//! That is exact (no Lipschitz assumption): the outer band layers on the ray's side, and saturated
//! regions, are skipped whole; the sphere tracer runs only where the sign may change.
//!
//! Hand-written: it is a cache of one field's values in the order one sampler reads them, which no
//! crate provides.

use crate::field::SparseField;
use crate::field::interp::{blend8, fast_floor, trilinear_corner};
use crate::geom::Box3i;
use glam::{DVec3, IVec3};
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};

/// `n` zeroed atomics from one zeroed allocation (the kernel's zero pages until written).
fn zeroed_atomics(n: usize) -> Box<[AtomicU32]> {
    const _: () = assert!(std::mem::align_of::<u32>() == std::mem::align_of::<AtomicU32>());
    let zeros = vec![0u32; n].into_boxed_slice();
    let len = zeros.len();
    let ptr = Box::into_raw(zeros) as *mut AtomicU32;
    // SAFETY: `AtomicU32` has the size and bit validity of `u32` (std docs) and, checked above, its
    // alignment here, so the allocation of `len` `u32`s is a valid allocation of `len` `AtomicU32`s
    // with the same layout; ownership passes from the leaked box to the new one.
    unsafe { Box::from_raw(std::ptr::slice_from_raw_parts_mut(ptr, len)) }
}

/// Slot marker of a block that reads one value everywhere.
const CONST: u32 = u32::MAX;

/// Class bit: φ may be ≤ the isovalue somewhere in the block's read region.
pub(crate) const MAY_BE_BELOW: u8 = 1;
/// Class bit: φ may be ≥ the isovalue somewhere in the block's read region.
pub(crate) const MAY_BE_ABOVE: u8 = 2;

/// Class bits of a block whose reads lie in `[lo, hi]`, largest magnitude `mag`, at `iso`.
fn class_of(lo: f32, hi: f32, mag: f32, iso: f32) -> u8 {
    let margin = 16.0 * f32::EPSILON * mag.max(iso.abs()) + f32::MIN_POSITIVE;
    let mut c = 0;
    if !(lo > iso + margin) {
        c |= MAY_BE_BELOW;
    }
    if !(hi < iso - margin) {
        c |= MAY_BE_ABOVE;
    }
    c
}

/// Largest block index the padded band builds (entries of `slot`), about 256 MiB of index.
const MAX_BLOCKS: u64 = 1 << 25;

/// Padded copy of a level set's blocks around a voxel box (see the module docs).
#[derive(Debug)]
pub(crate) struct PaddedBand {
    log2: i32,
    mask: i32,
    /// Padded block edge (block edge + 1).
    pe: usize,
    /// Block coordinates of the first block of the index and the index's size in blocks.
    origin: IVec3,
    dims: IVec3,
    /// Per block (x fastest): its slot in `data` (units of `pe³` values), with [`COPIED`] set once
    /// the slot's values are in place, or [`CONST`]; one load tells a read all it needs.
    slot: Vec<AtomicU32>,
    /// Per block: the value every read gives when the slot is [`CONST`].
    value: Vec<f32>,
    /// Per block: [`MAY_BE_BELOW`] and [`MAY_BE_ABOVE`] at the isovalue.
    class: Vec<u8>,
    /// Per slot: the index of its block (x fastest over `dims`).
    block_of: Vec<u32>,
    /// Per slot: a thread has taken the copy (its values are in place once the slot's entry
    /// carries [`COPIED`]; until then other threads read through the field).
    claimed: Vec<AtomicBool>,
    /// Padded blocks, `pe³` values each (f32 bits), x fastest; a slot's values are read only once
    /// its block's `slot` entry carries [`COPIED`]. Zeroed by the allocator, so pages no ray
    /// reaches are never touched.
    data: Box<[AtomicU32]>,
}

/// Bit of a `slot` entry: the slot's padded values are in place (published with `Release`).
const COPIED: u32 = 1 << 31;


/// What block `bc` reads: its dense values (x fastest) or one value everywhere.
type BlockRead<'a> = Result<&'a [f32], f32>;

/// Hand each of the `pe²` rows of a padded block (`pe = edge + 1`) to `row(z, y, main, last)`: its
/// first `edge` values (`main`: a slice of the block or of its +y/+z neighbour, or one value) and
/// the first value of the same row of the +x neighbour. `nb[d]` is the block at offset `d` (bits
/// +x, +y, +z).
#[inline]
fn for_each_row(nb: &[BlockRead; 8], log2: i32, mut row: impl FnMut(usize, usize, BlockRead, f32)) {
    let edge = 1usize << log2;
    for z in 0..=edge {
        for y in 0..=edge {
            let (hi, lo) = ((y >> log2) << 1 | (z >> log2) << 2, (y & (edge - 1)) << log2 | (z & (edge - 1)) << (2 * log2));
            let main = match nb[hi] {
                Ok(vals) => Ok(&vals[lo..lo + edge]),
                Err(v) => Err(v),
            };
            let last = match nb[hi | 1] {
                Ok(vals) => vals[lo],
                Err(v) => v,
            };
            row(z, y, main, last);
        }
    }
}

/// Running range of values: smallest, largest, and whether a NaN was seen.
struct Range {
    lo: f32,
    hi: f32,
    nan: bool,
}

impl Range {
    #[inline]
    fn take(&mut self, vals: &[f32]) {
        // Eight independent lanes so that it vectorizes; NaNs are caught apart, the comparisons
        // only order numbers.
        let (mut lo, mut hi, mut nan) = ([self.lo; 8], [self.hi; 8], [false; 8]);
        let mut chunks = vals.chunks_exact(8);
        for c in &mut chunks {
            for j in 0..8 {
                lo[j] = if c[j] < lo[j] { c[j] } else { lo[j] };
                hi[j] = if c[j] > hi[j] { c[j] } else { hi[j] };
                nan[j] |= c[j].is_nan();
            }
        }
        for &v in chunks.remainder() {
            lo[0] = if v < lo[0] { v } else { lo[0] };
            hi[0] = if v > hi[0] { v } else { hi[0] };
            nan[0] |= v.is_nan();
        }
        for j in 0..8 {
            self.lo = if lo[j] < self.lo { lo[j] } else { self.lo };
            self.hi = if hi[j] > self.hi { hi[j] } else { self.hi };
            self.nan |= nan[j];
        }
    }
}

/// Class bits at `iso` of the padded block whose neighbourhood is `nb` (offset bits +x, +y, +z;
/// blocks of edge `2^log2`), from the range of exactly the values its copy holds: the block, the
/// first layer of its +x, +y, +z neighbours, the first row of the edge neighbours and the first
/// value of the corner one. A NaN anywhere traces the block (surfaces refuse non-finite values).
fn class_of_padded(nb: &[BlockRead; 8], log2: i32, iso: f32) -> u8 {
    let e = 1usize << log2;
    let mut r = Range { lo: f32::INFINITY, hi: f32::NEG_INFINITY, nan: false };
    // Voxel (x, y, z) of a block is at x + e·y + e²·z.
    let mut part = |d: usize, xs: usize, ys: usize, zs: usize| match nb[d] {
        Err(v) => r.take(&[v]),
        Ok(vals) if xs == e && ys == e => r.take(&vals[..e * e * zs]),
        Ok(vals) => {
            for z in 0..zs {
                for y in 0..ys {
                    let row = (y << log2) | (z << (2 * log2));
                    if xs == 1 {
                        r.take(&vals[row..row + 1]);
                    } else {
                        r.take(&vals[row..row + xs]);
                    }
                }
            }
        }
    };
    part(0, e, e, e);
    part(1, 1, e, e);
    part(2, e, 1, e);
    part(3, 1, 1, e);
    part(4, e, e, 1);
    part(5, 1, e, 1);
    part(6, e, 1, 1);
    part(7, 1, 1, 1);
    if r.nan {
        return MAY_BE_BELOW | MAY_BE_ABOVE;
    }
    // The largest magnitude of numbers in [lo, hi] is that of an end.
    class_of(r.lo, r.hi, r.lo.abs().max(r.hi.abs()), iso)
}

impl PaddedBand {
    /// The padded band of `field` for reads whose lower corner lies in `cover` (voxels), classed at
    /// `iso` (units of the field), every block copied now, or `None` when the block index would
    /// exceed [`MAX_BLOCKS`] or the padded values `max_bytes`.
    pub(crate) fn new(field: &SparseField<f32>, cover: Box3i, iso: f32, max_bytes: usize) -> Option<Self> {
        let band = Self::new_lazy(field, cover, iso, max_bytes)?;
        (0..band.block_of.len()).into_par_iter().for_each(|s| band.copy_slot(field, s));
        Some(band)
    }

    /// [`PaddedBand::new`] without the copy: each block is copied from `field` on the first read
    /// that needs it ([`PaddedBand::trilinear_or_copy`]), so blocks no ray reaches cost nothing.
    /// The index, the uniform values and the sign classes are complete.
    pub(crate) fn new_lazy(field: &SparseField<f32>, cover: Box3i, iso: f32, max_bytes: usize) -> Option<Self> {
        if cover.is_empty() {
            return None;
        }
        let log2 = field.block_size().log2() as i32;
        let edge = 1usize << log2;
        let pe = edge + 1;
        let origin = cover.min >> log2;
        let dims = (cover.max >> log2) - origin + IVec3::ONE;
        let n = dims.x as u64 * dims.y as u64 * dims.z as u64;
        if n > MAX_BLOCKS {
            return None;
        }
        let (nx, ny) = (dims.x as usize, dims.y as usize);
        // One chunk-table lookup per block of the index grown by one block towards +x, +y, +z (the
        // padded layer's neighbours); every later neighbourhood read indexes this array.
        let (ex, ey) = (nx + 1, ny + 1);
        let ez = dims.z as usize + 1;
        let reads: Vec<BlockRead> = (0..ex * ey * ez)
            .into_par_iter()
            .map(|k| field.block_values(origin + IVec3::new((k % ex) as i32, ((k / ex) % ey) as i32, (k / (ex * ey)) as i32)))
            .collect();
        // Index in `reads` of the block at offset `d` (bits: +x, +y, +z) from index block `k`.
        let read_of = |k: usize, d: usize| {
            let (x, y, z) = (k % nx + (d & 1), (k / nx) % ny + ((d >> 1) & 1), k / (nx * ny) + (d >> 2));
            x + ex * (y + ey * z)
        };
        // Per block: one value everywhere (Some) or a padded copy needed (None).
        let uniform: Vec<Option<f32>> = (0..n as usize)
            .into_par_iter()
            .map(|k| {
                let mut one: Option<f32> = None;
                for d in 0..8 {
                    match reads[read_of(k, d)] {
                        Ok(_) => return None,
                        Err(v) => match one {
                            None => one = Some(v),
                            Some(u) if u.to_bits() == v.to_bits() && v.is_finite() => {}
                            Some(_) => return None,
                        },
                    }
                }
                one
            })
            .collect();
        let padded = uniform.iter().filter(|u| u.is_none()).count();
        let per = pe * pe * pe;
        if padded.saturating_mul(per).saturating_mul(4) > max_bytes || padded >= COPIED as usize {
            return None;
        }
        let mut slot = vec![CONST; n as usize];
        let mut value = vec![0.0f32; n as usize];
        let mut class = vec![0u8; n as usize];
        let mut block_of = Vec::with_capacity(padded);
        for (k, u) in uniform.iter().enumerate() {
            match u {
                Some(v) => {
                    value[k] = *v;
                    class[k] = class_of(*v, *v, v.abs(), iso);
                }
                None => {
                    slot[k] = block_of.len() as u32;
                    block_of.push(k as u32);
                }
            }
        }
        let classes: Vec<u8> = block_of
            .par_iter()
            .map(|&k| class_of_padded(&std::array::from_fn(|d| reads[read_of(k as usize, d)]), log2, iso))
            .collect();
        for (&k, c) in block_of.iter().zip(classes) {
            class[k as usize] = c;
        }
        let claimed = (0..padded).map(|_| AtomicBool::new(false)).collect();
        let slot = slot.into_iter().map(AtomicU32::new).collect();
        Some(PaddedBand { log2, mask: edge as i32 - 1, pe, origin, dims, slot, value, class, block_of, claimed, data: zeroed_atomics(padded * per) })
    }

    /// Copy slot `s`'s padded values from `field` unless another thread has (or is): the thread
    /// that claims the slot writes them, then publishes them by setting [`COPIED`] in its entry.
    fn copy_slot(&self, field: &SparseField<f32>, s: usize) {
        if self.claimed[s].swap(true, Ordering::Relaxed) {
            return;
        }
        let k = self.block_of[s] as usize;
        let (nx, ny) = (self.dims.x as usize, self.dims.y as usize);
        let b = self.origin + IVec3::new((k % nx) as i32, ((k / nx) % ny) as i32, (k / (nx * ny)) as i32);
        let nb: [BlockRead; 8] = std::array::from_fn(|d| field.block_values(b + IVec3::new((d & 1) as i32, ((d >> 1) & 1) as i32, (d >> 2) as i32)));
        let pe = self.pe;
        let out = &self.data[s * pe * pe * pe..(s + 1) * pe * pe * pe];
        for_each_row(&nb, self.log2, |z, y, main, last| {
            let row = &out[(z * pe + y) * pe..(z * pe + y + 1) * pe];
            match main {
                Ok(vals) => row.iter().zip(vals).for_each(|(o, v)| o.store(v.to_bits(), Ordering::Relaxed)),
                Err(v) => row[..pe - 1].iter().for_each(|o| o.store(v.to_bits(), Ordering::Relaxed)),
            }
            row[pe - 1].store(last.to_bits(), Ordering::Relaxed);
        });
        self.slot[k].store(s as u32 | COPIED, Ordering::Release);
    }

    /// Bytes held (index and padded values).
    pub(crate) fn memory_bytes(&self) -> usize {
        self.slot.len() * 9 + self.block_of.len() * 5 + self.data.len() * 4
    }

    /// Trilinear φ at continuous voxel-space point `vs_p`, equal bit for bit to the field
    /// accessor's; `None` when the read's lower corner lies outside the covered blocks or its block
    /// is not copied yet (only in a lazy band).
    #[inline]
    pub(crate) fn trilinear(&self, vs_p: DVec3) -> Option<f32> {
        self.read(vs_p, None)
    }

    /// [`PaddedBand::trilinear`] that copies the read's block from `field` (the field the band was
    /// built from) on its first read; `None` only outside the covered blocks, or while another
    /// thread copies the block.
    #[inline]
    pub(crate) fn trilinear_or_copy(&self, field: &SparseField<f32>, vs_p: DVec3) -> Option<f32> {
        self.read(vs_p, Some(field))
    }

    #[inline]
    fn read(&self, vs_p: DVec3, copy_from: Option<&SparseField<f32>>) -> Option<f32> {
        let (i, t) = trilinear_corner(vs_p);
        let b = (i >> self.log2) - self.origin;
        if !(b.cmpge(IVec3::ZERO).all() && b.cmplt(self.dims).all()) {
            return None;
        }
        let k = b.x as usize + self.dims.x as usize * (b.y as usize + self.dims.y as usize * b.z as usize);
        let mut s = self.slot[k].load(Ordering::Acquire);
        if s == CONST {
            return Some(self.value[k]);
        }
        if s & COPIED == 0 {
            self.copy_slot(copy_from?, s as usize);
            s = self.slot[k].load(Ordering::Acquire);
            if s & COPIED == 0 {
                return None;
            }
        }
        let s = s & !COPIED;
        let o = i & IVec3::splat(self.mask);
        let (sy, sz) = (self.pe, self.pe * self.pe);
        let n = s as usize * sz * self.pe + o.x as usize + o.y as usize * sy + o.z as usize * sz;
        let d = &self.data[n..n + sz + sy + 2];
        let v = |j: usize| f32::from_bits(d[j].load(Ordering::Relaxed));
        let c = [v(0), v(1), v(sy), v(sy + 1), v(sz), v(sz + 1), v(sz + sy), v(sz + sy + 1)];
        Some(blend8(&c, t))
    }

    /// The pieces of the ray `o + t·d` (voxel space) over `[t0, t1]` that cross blocks whose class
    /// has a bit of `need`, in order, merged where they touch (see the module docs). Parts of the
    /// interval outside the block index (only by rounding) are yielded too.
    pub(crate) fn walk(&self, o: DVec3, d: DVec3, t0: f64, t1: f64, need: u8) -> BandWalk<'_> {
        // The read regions are the block grid shifted by half a voxel.
        let os = o - DVec3::splat(0.5);
        let edge = (1i64 << self.log2) as f64;
        BandWalk {
            band: self,
            need,
            t: t0,
            t1,
            dda: Dda::new(os, d, t0, t1, edge, self.origin, self.dims),
            state: if t0 < t1 { WalkState::Cells } else { WalkState::Done },
        }
    }
}

/// One level of a 3D DDA (Amanatides–Woo) over cells of `edge` voxels, `[lo, lo + dims)` in cell
/// coordinates, along `os + t·d`.
#[derive(Clone, Copy, Debug)]
struct Dda {
    c: IVec3,
    lo: IVec3,
    dims: IVec3,
    idx: usize,
    step: IVec3,
    t_next: DVec3,
    t_delta: DVec3,
}

impl Dda {
    /// At the cell of the point just past `t` (toward `t_end`), clamped into the grid: a wrong pick
    /// by rounding assigns a sliver to a neighbour, whose class margin covers it.
    #[inline]
    fn new(os: DVec3, d: DVec3, t: f64, t_end: f64, edge: f64, lo: IVec3, dims: IVec3) -> Dda {
        let p = (os + d * (t + 0.5 * (t_end - t).clamp(0.0, 1e-6))) / edge;
        let c = DVec3::new(fast_floor(p.x), fast_floor(p.y), fast_floor(p.z));
        let c = if c.is_finite() { c.as_ivec3() } else { lo };
        let c = c.clamp(lo, lo + dims - IVec3::ONE);
        let l = c - lo;
        let mut w = Dda {
            c,
            lo,
            dims,
            idx: l.x as usize + dims.x as usize * (l.y as usize + dims.y as usize * l.z as usize),
            step: IVec3::ZERO,
            t_next: DVec3::splat(f64::INFINITY),
            t_delta: DVec3::splat(f64::INFINITY),
        };
        for a in 0..3 {
            if d[a] > 0.0 {
                w.step[a] = 1;
                w.t_next[a] = ((c[a] as f64 + 1.0) * edge - os[a]) / d[a];
                w.t_delta[a] = edge / d[a];
            } else if d[a] < 0.0 {
                w.step[a] = -1;
                w.t_next[a] = (c[a] as f64 * edge - os[a]) / d[a];
                w.t_delta[a] = -edge / d[a];
            }
        }
        w
    }

    /// Ray parameter where the current cell ends.
    #[inline]
    fn exit(&self) -> f64 {
        self.t_next.min_element()
    }

    /// Step into the next cell; false when that leaves the grid.
    #[inline]
    fn advance(&mut self) -> bool {
        let tn = self.t_next;
        let a = crate::geom::min_axis(tn);
        self.c[a] += self.step[a];
        let l = self.c[a] - self.lo[a];
        if l < 0 || l >= self.dims[a] {
            return false;
        }
        let stride = match a {
            0 => 1,
            1 => self.dims.x as isize,
            _ => self.dims.x as isize * self.dims.y as isize,
        };
        self.idx = (self.idx as isize + self.step[a] as isize * stride) as usize;
        self.t_next[a] += self.t_delta[a];
        true
    }
}

/// Where a [`BandWalk`] is.
#[derive(Clone, Copy, Debug, PartialEq)]
enum WalkState {
    /// Stepping through the grid.
    Cells,
    /// Left the grid before the end (rounding): the rest is yielded as one piece.
    Outside,
    Done,
}

/// Lazy DDA over a [`PaddedBand`]'s blocks along a ray: yields the pieces that must be traced.
pub(crate) struct BandWalk<'a> {
    band: &'a PaddedBand,
    need: u8,
    t: f64,
    t1: f64,
    dda: Dda,
    state: WalkState,
}

impl Iterator for BandWalk<'_> {
    type Item = (f64, f64);

    fn next(&mut self) -> Option<(f64, f64)> {
        let mut run: Option<f64> = None;
        loop {
            match self.state {
                WalkState::Done => return run.map(|a| (a, self.t1)),
                WalkState::Outside => {
                    self.state = WalkState::Done;
                    return Some((run.unwrap_or(self.t), self.t1));
                }
                WalkState::Cells => {}
            }
            let t_here = self.t;
            let trace = self.band.class[self.dda.idx] & self.need != 0;
            let t_exit = self.dda.exit().min(self.t1);
            self.t = t_exit;
            if t_exit >= self.t1 {
                self.state = WalkState::Done;
            } else if !self.dda.advance() {
                self.state = WalkState::Outside;
            }
            if trace {
                run.get_or_insert(t_here);
            } else if let Some(a) = run {
                return Some((a, t_here));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::rng::test_uniform as next;
    use crate::levelset::{LevelSetGrid, sphere_level_set, union};

    #[test]
    fn padded_reads_equal_the_accessor_bit_for_bit() {
        let grid = LevelSetGrid::openvdb(0.05);
        let a = sphere_level_set(grid, DVec3::ZERO, 1.0, 3.0, 3.0).unwrap();
        let b = sphere_level_set(grid, DVec3::new(1.7, 0.4, -0.3), 0.6, 3.0, 3.0).unwrap();
        let mut field = union(&a, &b).field;
        // Uniform blocks of a value inside the band next to dense ones, so every block kind occurs.
        field.fill_box(Box3i::new(IVec3::splat(-8), IVec3::splat(7)), -0.01, true);
        let active = field.active_bbox();
        let cover = active.dilate(2);
        let band = PaddedBand::new(&field, cover, 0.0, usize::MAX).expect("small grid");
        let slots = |b: &PaddedBand| -> Vec<u32> { b.slot.iter().map(|s| s.load(Ordering::Relaxed)).map(|s| if s == CONST { s } else { s & !COPIED }).collect() };
        assert!(slots(&band).contains(&CONST) && slots(&band).iter().any(|&s| s != CONST));
        assert!(band.slot.iter().all(|s| { let s = s.load(Ordering::Relaxed); s == CONST || s & COPIED != 0 }));
        let mut acc = field.accessor();
        let (lo, hi) = active.cont_bounds();
        let mut seed = 3u64;
        let (mut inside, mut outside) = (0, 0);
        for k in 0..200_000 {
            let u = DVec3::new(next(&mut seed), next(&mut seed), next(&mut seed));
            // Mostly near voxel and block faces, where the neighbour cases are.
            let mut p = lo - 3.0 + u * (hi - lo + 6.0);
            if k % 2 == 0 {
                p = (p * 0.125).round() * 8.0 + (u - 0.5) * 1.2;
            }
            let want = acc.trilinear(p);
            match band.trilinear(p) {
                Some(v) => {
                    inside += 1;
                    assert_eq!(v.to_bits(), want.to_bits(), "at {p}: {v} vs {want}");
                }
                None => outside += 1,
            }
        }
        assert!(inside > 150_000 && outside > 0, "{inside} {outside}");
        // A lazy band copies blocks on first read: the same values, and before any read the same
        // index and classes; afterwards only the blocks read are copied, equal to the eager copy.
        let lazy = PaddedBand::new_lazy(&field, cover, 0.0, usize::MAX).unwrap();
        assert_eq!((slots(&lazy), &lazy.class), (slots(&band), &band.class));
        assert!(lazy.slot.iter().all(|s| { let s = s.load(Ordering::Relaxed); s == CONST || s & COPIED == 0 }));
        assert!(lazy.claimed.iter().all(|c| !c.load(Ordering::Relaxed)));
        let mut copied_reads = 0;
        for _ in 0..20_000 {
            let u = DVec3::new(next(&mut seed), next(&mut seed), next(&mut seed));
            let p = lo + u * (hi - lo) * 0.5;
            let want = acc.trilinear(p);
            if let Some(v) = lazy.trilinear_or_copy(&field, p) {
                copied_reads += 1;
                assert_eq!(v.to_bits(), want.to_bits(), "lazy at {p}: {v} vs {want}");
                assert_eq!(lazy.trilinear(p).map(f32::to_bits), Some(want.to_bits()));
            }
        }
        let ready: Vec<usize> = (0..lazy.block_of.len()).filter(|&s| lazy.slot[lazy.block_of[s] as usize].load(Ordering::Relaxed) & COPIED != 0).collect();
        assert!(copied_reads > 15_000 && !ready.is_empty() && ready.len() < lazy.block_of.len(), "{copied_reads} {}", ready.len());
        let per = band.pe.pow(3);
        for &s in &ready {
            let (a, b) = (&lazy.data[s * per..(s + 1) * per], &band.data[s * per..(s + 1) * per]);
            assert!(a.iter().zip(b).all(|(x, y)| x.load(Ordering::Relaxed) == y.load(Ordering::Relaxed)), "slot {s}");
        }
        // The classes (taken from the field without the copy) are those of the copied values.
        for (s, &k) in band.block_of.iter().enumerate() {
            let vals: Vec<f32> = band.data[s * per..(s + 1) * per].iter().map(|v| f32::from_bits(v.load(Ordering::Relaxed))).collect();
            let (lo, hi) = vals.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
            let mag = vals.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            assert_eq!(band.class[k as usize], class_of(lo, hi, mag, 0.0), "block {k}");
        }
        // Off the walk's pieces φ is strictly on the ray's side of the isovalue (sign classes).
        for iso in [0.0f32, 0.1, -0.12] {
            let band = PaddedBand::new(&field, cover, iso, usize::MAX).unwrap();
            let (mut skipped, mut pieces) = (0, 0);
            for _ in 0..3000 {
                let o = lo - 4.0 + DVec3::new(next(&mut seed), next(&mut seed), next(&mut seed)) * (hi - lo + 8.0);
                let q = lo + DVec3::new(next(&mut seed), next(&mut seed), next(&mut seed)) * (hi - lo);
                let d = (q - o).normalize();
                let Some((t0, t1)) = crate::render::medium::slab(o, d, lo, hi) else { continue };
                for (need, above) in [(MAY_BE_BELOW, true), (MAY_BE_ABOVE, false)] {
                    let ps: Vec<(f64, f64)> = band.walk(o, d, t0.max(0.0), t1, need).collect();
                    pieces += ps.len();
                    assert!(ps.windows(2).all(|w| w[0].1 <= w[1].0 && w[0].0 <= w[0].1), "{ps:?}");
                    for k in 0..400 {
                        let t = t0.max(0.0) + (t1 - t0.max(0.0)) * (k as f64 + 0.5) / 400.0;
                        if ps.iter().any(|&(a, b)| t >= a && t <= b) {
                            continue;
                        }
                        skipped += 1;
                        let v = acc.trilinear(o + d * t);
                        assert!(if above { v > iso } else { v < iso }, "iso {iso}: φ {v} at t {t} off the pieces {ps:?}");
                    }
                }
            }
            assert!(skipped > 100_000 && pieces > 1000, "iso {iso}: {skipped} skipped samples, {pieces} pieces");
        }
        // A budget below the padded values refuses; the index cap refuses huge covers.
        assert!(PaddedBand::new(&field, cover, 0.0, 1024).is_none());
        assert!(PaddedBand::new(&field, Box3i::new(IVec3::splat(-1 << 20), IVec3::splat(1 << 20)), 0.0, usize::MAX).is_none());
    }
}

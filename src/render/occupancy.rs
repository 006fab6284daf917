//! Coarse occupancy grid for empty-space skipping.
//!
//! Voxel space is cut into cubic cells of `2^shift` voxels (at least one field block, larger when the
//! data window is huge, so the grid stays ≤ 2^24 cells). A cell is occupied when a block overlapping
//! it holds a positive value. A trilinear read at `p` only uses voxels whose centres are less than one
//! voxel from `p` on each axis, and clamping to the data window only moves reads closer, so density
//! can be non-zero only within half a voxel of an occupied cell. The same holds for nearest and for
//! the monotonic cubic: its 4³ support is wider, but its value lies within the range of those same
//! 8 voxels (`field::interp`), so it is ≤ 0 (reads as 0) wherever they all are. Along a ray, an
//! unoccupied cell is therefore dead except for a 0.5-voxel margin on the sides facing occupied
//! neighbours; the live intervals are found with a 3D DDA over the cells.

use crate::geom::Box3i;
use glam::{DVec3, IVec3};

/// Largest number of cells of an occupancy grid.
const MAX_CELLS: i64 = 1 << 24;
/// Extra margin (voxels) kept around live regions against rounding.
const EPS: f64 = 1e-6;

/// Bit grid of occupied cells over a voxel-space box.
#[derive(Clone, Debug)]
pub(crate) struct Occupancy {
    shift: i32,
    cmin: IVec3,
    dims: IVec3,
    bits: Vec<u64>,
    /// Per cell, once [`Occupancy::finish`] ran: [`OCCUPIED`], or the sides to shrink the dead
    /// core by (bits 0–2: low x, y, z; bits 3–5: high x, y, z) with [`NEAR`] when any neighbour
    /// (face, edge or corner) is occupied. Empty before `finish` (then computed per visit).
    flags: Vec<u8>,
}

/// Flag: the cell itself is occupied.
const OCCUPIED: u8 = 0x80;
/// Flag: some neighbour of the cell is occupied.
const NEAR: u8 = 0x40;

impl Occupancy {
    /// Empty grid covering voxel box `domain` (non-empty) with cells of at least `2^min_shift` voxels.
    pub(crate) fn new(domain: Box3i, min_shift: i32) -> Self {
        let mut shift = min_shift;
        loop {
            let cmin = domain.min >> shift;
            let cmax = domain.max >> shift;
            let d = cmax - cmin + IVec3::ONE;
            let n = d.x as i64 * d.y as i64 * d.z as i64;
            if n <= MAX_CELLS || shift >= 30 {
                let words = (n as usize).div_ceil(64);
                return Occupancy { shift, cmin, dims: d, bits: vec![0; words], flags: Vec::new() };
            }
            shift += 1;
        }
    }

    #[inline]
    fn index(&self, c: IVec3) -> Option<usize> {
        let l = c - self.cmin;
        if l.cmplt(IVec3::ZERO).any() || l.cmpge(self.dims).any() {
            return None;
        }
        Some(l.x as usize + self.dims.x as usize * (l.y as usize + self.dims.y as usize * l.z as usize))
    }

    /// True when cell `c` (cell coordinates = voxel >> shift) is occupied.
    #[inline]
    pub(crate) fn occupied(&self, c: IVec3) -> bool {
        self.index(c).is_some_and(|i| (self.bits[i >> 6] >> (i & 63)) & 1 != 0)
    }

    /// Mark every cell overlapping voxel box `b` as occupied (drops flags from [`Occupancy::finish`]).
    pub(crate) fn mark_box(&mut self, b: Box3i) {
        if b.is_empty() {
            return;
        }
        self.flags.clear();
        let cb = Box3i::new(b.min >> self.shift, b.max >> self.shift);
        for c in cb.iter() {
            if let Some(i) = self.index(c) {
                self.bits[i >> 6] |= 1 << (i & 63);
            }
        }
    }

    /// Append the live sub-intervals of `[t0, t1]` along the voxel-space ray `o + t·d`, in order,
    /// merging touching ones.
    pub(crate) fn live_intervals(&self, o: DVec3, d: DVec3, t0: f64, t1: f64, out: &mut Vec<(f64, f64)>) {
        if !(t0 < t1) {
            return;
        }
        // Merge only with intervals appended by this call (`out` may hold other media's).
        let base = out.len();
        let out = &mut Merger { out, base };
        let edge = (1i64 << self.shift) as f64;
        // A point just past the entry picks the first cell; a wrong pick by rounding only costs an
        // empty step of the DDA (or a sliver assigned to a neighbour, handled geometrically).
        let start = o + d * (t0 + 0.5 * (t1 - t0).min(1e-6));
        let mut c = (start / edge).floor().as_ivec3().clamp(self.cmin, self.cmin + self.dims - IVec3::ONE);
        let mut step = IVec3::ZERO;
        let mut t_next = DVec3::splat(f64::INFINITY);
        let mut t_delta = DVec3::splat(f64::INFINITY);
        for a in 0..3 {
            if d[a] > 0.0 {
                step[a] = 1;
                t_next[a] = ((c[a] as f64 + 1.0) * edge - o[a]) / d[a];
                t_delta[a] = edge / d[a];
            } else if d[a] < 0.0 {
                step[a] = -1;
                t_next[a] = (c[a] as f64 * edge - o[a]) / d[a];
                t_delta[a] = -edge / d[a];
            }
        }
        let mut t = t0;
        loop {
            let t_exit = t_next.min_element().min(t1);
            if t_exit > t {
                self.cell_live(c, o, d, t, t_exit, edge, out);
            }
            if t_exit >= t1 {
                break;
            }
            let a = if t_next.x <= t_next.y && t_next.x <= t_next.z {
                0
            } else if t_next.y <= t_next.z {
                1
            } else {
                2
            };
            c[a] += step[a];
            let l = c[a] - self.cmin[a];
            if l < 0 || l >= self.dims[a] {
                // Left the grid: the rest of the interval lies outside the domain (only rounding
                // can leave a sliver); keep it live to stay conservative.
                out.push(t_exit, t1);
                break;
            }
            t = t_exit;
            t_next[a] += t_delta[a];
        }
    }

    /// Precompute every cell's flags (one byte per cell) so that the DDA reads one byte per cell
    /// instead of probing 26 neighbours; call after the last [`Occupancy::mark_box`].
    pub(crate) fn finish(&mut self) {
        let n = (self.dims.x as usize) * (self.dims.y as usize) * (self.dims.z as usize);
        let mut flags = vec![0u8; n];
        for (i, f) in flags.iter_mut().enumerate() {
            let (dx, dy) = (self.dims.x as usize, self.dims.y as usize);
            let l = IVec3::new((i % dx) as i32, ((i / dx) % dy) as i32, (i / (dx * dy)) as i32);
            *f = self.compute_flags(self.cmin + l);
        }
        self.flags = flags;
    }

    /// The flags of cell `c` (see the `flags` field), computed from the bit grid.
    fn compute_flags(&self, c: IVec3) -> u8 {
        if self.occupied(c) {
            return OCCUPIED;
        }
        let mut f = 0u8;
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let n = IVec3::new(dx, dy, dz);
                    if n == IVec3::ZERO || !self.occupied(c + n) {
                        continue;
                    }
                    f |= NEAR;
                    for a in 0..3 {
                        if n[a] < 0 {
                            f |= 1 << a;
                        } else if n[a] > 0 {
                            f |= 8 << a;
                        }
                    }
                }
            }
        }
        f
    }

    /// Live part of the ray inside cell `c` over `[ta, tb]`.
    #[allow(clippy::too_many_arguments)]
    fn cell_live(&self, c: IVec3, o: DVec3, d: DVec3, ta: f64, tb: f64, edge: f64, out: &mut Merger<'_>) {
        let f = match self.index(c) {
            Some(i) if !self.flags.is_empty() => self.flags[i],
            _ => self.compute_flags(c),
        };
        if f & OCCUPIED != 0 {
            out.push(ta, tb);
            return;
        }
        // Dead core: the cell box shrunk by half a voxel (+EPS) on every side that touches an
        // occupied neighbour (face, edge or corner).
        if f & NEAR == 0 {
            return;
        }
        let bit = |b: u8| if f & b != 0 { 1.0 } else { 0.0 };
        let shrink_lo = DVec3::new(bit(1), bit(2), bit(4));
        let shrink_hi = DVec3::new(bit(8), bit(16), bit(32));
        let lo = c.as_dvec3() * edge + shrink_lo * (0.5 + EPS);
        let hi = (c + IVec3::ONE).as_dvec3() * edge - shrink_hi * (0.5 + EPS);
        match super::medium::slab(o, d, lo, hi) {
            Some((da, db)) if da < tb && db > ta => {
                if da > ta {
                    out.push(ta, da);
                }
                if db < tb {
                    out.push(db, tb);
                }
            }
            _ => out.push(ta, tb),
        }
    }
}

/// Appends intervals in increasing order, merging touching ones among those it appended.
struct Merger<'a> {
    out: &'a mut Vec<(f64, f64)>,
    base: usize,
}

impl Merger<'_> {
    /// Append `[a, b]`, merging with the last appended interval when they touch.
    #[inline]
    fn push(&mut self, a: f64, b: f64) {
        if !(b > a) {
            return;
        }
        if self.out.len() > self.base {
            let last = self.out.last_mut().expect("non-empty");
            if a <= last.1 {
                last.1 = last.1.max(b);
                return;
            }
        }
        self.out.push((a, b));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic uniform numbers in [0, 1).
    fn next(s: &mut u64) -> f64 {
        *s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*s >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn precomputed_flags_give_the_same_intervals_as_probing_neighbours() {
        let mut seed = 7u64;
        let domain = Box3i::new(IVec3::splat(-20), IVec3::splat(43));
        let mut occ = Occupancy::new(domain, 3);
        for _ in 0..12 {
            let c = IVec3::new((next(&mut seed) * 64.0) as i32 - 20, (next(&mut seed) * 64.0) as i32 - 20, (next(&mut seed) * 64.0) as i32 - 20);
            occ.mark_box(Box3i::new(c, c + IVec3::splat((next(&mut seed) * 6.0) as i32)));
        }
        let probing = occ.clone();
        occ.finish();
        assert!(!occ.flags.is_empty() && probing.flags.is_empty());
        let (mut a, mut b) = (Vec::new(), Vec::new());
        let mut nonempty = 0;
        for _ in 0..2000 {
            let o = DVec3::new(next(&mut seed), next(&mut seed), next(&mut seed)) * 90.0 - 25.0;
            let d = (DVec3::new(next(&mut seed), next(&mut seed), next(&mut seed)) - 0.5).normalize();
            a.clear();
            b.clear();
            occ.live_intervals(o, d, 0.0, 120.0, &mut a);
            probing.live_intervals(o, d, 0.0, 120.0, &mut b);
            assert_eq!(a, b, "ray {o:?} + t {d:?}");
            nonempty += usize::from(!a.is_empty() && a != [(0.0, 120.0)]);
        }
        assert!(nonempty > 100, "rays must cross occupied and empty cells: {nonempty}");
    }
}

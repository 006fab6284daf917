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
}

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
                return Occupancy { shift, cmin, dims: d, bits: vec![0; words] };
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

    /// Mark every cell overlapping voxel box `b` as occupied.
    pub(crate) fn mark_box(&mut self, b: Box3i) {
        if b.is_empty() {
            return;
        }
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

    /// Live part of the ray inside cell `c` over `[ta, tb]`.
    #[allow(clippy::too_many_arguments)]
    fn cell_live(&self, c: IVec3, o: DVec3, d: DVec3, ta: f64, tb: f64, edge: f64, out: &mut Merger<'_>) {
        if self.occupied(c) {
            out.push(ta, tb);
            return;
        }
        // Dead core: the cell box shrunk by half a voxel (+EPS) on every side that touches an
        // occupied neighbour (face, edge or corner).
        let mut shrink_lo = IVec3::ZERO;
        let mut shrink_hi = IVec3::ZERO;
        let mut any = false;
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let n = IVec3::new(dx, dy, dz);
                    if n == IVec3::ZERO || !self.occupied(c + n) {
                        continue;
                    }
                    any = true;
                    for a in 0..3 {
                        if n[a] < 0 {
                            shrink_lo[a] = 1;
                        } else if n[a] > 0 {
                            shrink_hi[a] = 1;
                        }
                    }
                }
            }
        }
        if !any {
            return;
        }
        let lo = c.as_dvec3() * edge + shrink_lo.as_dvec3() * (0.5 + EPS);
        let hi = (c + IVec3::ONE).as_dvec3() * edge - shrink_hi.as_dvec3() * (0.5 + EPS);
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

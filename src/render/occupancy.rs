//! Coarse occupancy grid for empty-space skipping, shared by fog volumes and level-set surfaces.
//!
//! Voxel space is cut into cubic cells of `2^shift` voxels (at least one field block, larger when the
//! data window is huge, so the grid stays ≤ 2^24 cells). A cell is *occupied* (live) when a block or
//! chunk tile overlapping it satisfies a per-block predicate ([`Occupancy::mark_field`]):
//!
//! * fog volumes (`render/medium.rs`): the block holds a positive value, so density may be non-zero;
//! * level sets (`render/surface.rs`): the block holds per-voxel values, or a uniform value strictly
//!   inside the band (`|φ| < background`); elsewhere φ is saturated (`|φ| ≥ background`).
//!
//! A trilinear read at `p` only uses voxels whose centres are less than one voxel from `p` on each
//! axis (voxels outside the data window read the background, as in OpenVDB's samplers), so a read
//! can see a live block's voxels only within half a voxel of a live cell. The same holds for nearest and for the monotonic
//! cubic: its 4³ support is wider, but its value lies within the range of those same 8 voxels
//! (`field::interp`), so it is ≤ 0 (reads as 0) wherever they all are. An unoccupied cell is
//! therefore *dead* except for a 0.5-voxel margin on the sides facing occupied neighbours (face, edge
//! or corner): on its dead core every read sees only non-live voxels (density 0; a saturated φ).
//! Along a ray, the live intervals (everything but the dead cores) are found with a 3D DDA over the
//! cells, either all at once ([`Occupancy::live_intervals`]) or lazily ([`Occupancy::walk`]).

use crate::field::{Block, SparseField};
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
        Self::with_border(domain, min_shift, 0)
    }

    /// Like [`Occupancy::new`], with `border` more cells on every side of the domain (not counted
    /// against the cell limit), for reads that reach beyond the domain's faces.
    pub(crate) fn with_border(domain: Box3i, min_shift: i32, border: i32) -> Self {
        let mut shift = min_shift;
        loop {
            let cmin = domain.min >> shift;
            let cmax = domain.max >> shift;
            let d = cmax - cmin + IVec3::ONE;
            let n = d.x as i64 * d.y as i64 * d.z as i64;
            if n <= MAX_CELLS || shift >= 30 {
                let (cmin, d) = (cmin - IVec3::splat(border), d + IVec3::splat(2 * border));
                let n = d.x as i64 * d.y as i64 * d.z as i64;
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

    /// Mark every cell within `vs_r` voxels (per axis, a box) of an occupied cell as occupied, so
    /// that a medium read at `p − δ` with `|δ| ≤ vs_r` per axis (deformation blur) is live wherever
    /// the undeformed medium is (drops flags from [`Occupancy::finish`]). Separable: one pass per
    /// axis, each linear in the cell count.
    pub(crate) fn dilate(&mut self, vs_r: DVec3) {
        if !(vs_r.max_element() > 0.0) {
            return;
        }
        let edge = (1i64 << self.shift) as f64;
        let k = (vs_r + DVec3::splat(EPS)) / edge;
        self.flags.clear();
        let d = self.dims.as_i64vec3();
        let n = (d.x * d.y * d.z) as usize;
        let mut cur: Vec<bool> = (0..n).map(|i| (self.bits[i >> 6] >> (i & 63)) & 1 != 0).collect();
        let stride = [1i64, d.x, d.x * d.y];
        for a in 0..3 {
            let r = if vs_r[a] > 0.0 { k[a].ceil().min(d[a] as f64) as i64 } else { 0 };
            if r == 0 {
                continue;
            }
            let len = d[a];
            let mut next = vec![false; n];
            // Every line along axis `a`: a cell is live when a live cell lies within r of it.
            for start in 0..n as i64 {
                let l = [start % d.x, (start / d.x) % d.y, start / (d.x * d.y)];
                if l[a] != 0 {
                    continue;
                }
                let mut last = i64::MIN / 2;
                for i in 0..len {
                    if cur[(start + i * stride[a]) as usize] {
                        last = i;
                    }
                    if i - last <= r {
                        next[(start + i * stride[a]) as usize] = true;
                    }
                }
                last = i64::MAX / 2;
                for i in (0..len).rev() {
                    if cur[(start + i * stride[a]) as usize] {
                        last = i;
                    }
                    if last - i <= r {
                        next[(start + i * stride[a]) as usize] = true;
                    }
                }
            }
            cur = next;
        }
        for (i, live) in cur.into_iter().enumerate() {
            if live {
                self.bits[i >> 6] |= 1 << (i & 63);
            }
        }
    }

    /// Mark the cells of every block and chunk tile of `g` (clipped to its data window) whose values
    /// satisfy `live` (see the module docs for the predicates of media and level sets).
    pub(crate) fn mark_field(&mut self, g: &SparseField<f32>, live: impl Fn(BlockValues<'_>) -> bool) {
        let dw = g.data_window();
        for (bc, b) in g.blocks() {
            let v = match b {
                Block::Uniform { value, .. } => BlockValues::Uniform(*value),
                Block::Dense(d) => BlockValues::Voxels(&d.values),
            };
            if live(v) {
                self.mark_box(g.block_box(bc).intersect(&dw));
            }
        }
        for (bx, v, _) in g.chunk_tiles() {
            if live(BlockValues::Uniform(v)) {
                self.mark_box(bx.intersect(&dw));
            }
        }
    }

    /// Append the live sub-intervals of `[t0, t1]` along the voxel-space ray `o + t·d`, in order,
    /// merging touching ones.
    pub(crate) fn live_intervals(&self, o: DVec3, d: DVec3, t0: f64, t1: f64, out: &mut Vec<(f64, f64)>) {
        // Merge only with intervals appended by this call (`out` may hold other media's).
        let base = out.len();
        let out = &mut Merger { out, base };
        for (a, b) in self.walk(o, d, t0, t1) {
            out.push(a, b);
        }
    }

    /// The live pieces of `[t0, t1]` along the voxel-space ray `o + t·d`, in order, produced cell by
    /// cell as the DDA advances (so a caller that stops early does not walk the rest of the ray).
    /// Pieces are non-empty and may touch (at most two per cell, not merged); their union is the
    /// union of [`Occupancy::live_intervals`].
    pub(crate) fn walk(&self, o: DVec3, d: DVec3, t0: f64, t1: f64) -> Walk<'_> {
        self.walk_along(o, &self.direction(d), t0, t1)
    }

    /// What a walk along voxel-space direction `d` forms from the direction alone (its inverse,
    /// steps and cell crossing lengths), for rays that share it (a distant light's shadow rays).
    pub(crate) fn direction(&self, d: DVec3) -> WalkDir {
        let edge = (1i64 << self.shift) as f64;
        let mut w = WalkDir { d, inv: DVec3::ONE / d, step: IVec3::ZERO, t_delta: DVec3::splat(f64::INFINITY) };
        for a in 0..3 {
            if d[a] > 0.0 {
                w.step[a] = 1;
                w.t_delta[a] = edge / d[a];
            } else if d[a] < 0.0 {
                w.step[a] = -1;
                w.t_delta[a] = -edge / d[a];
            }
        }
        w
    }

    /// [`Occupancy::walk`] along the direction `dir` made by [`Occupancy::direction`]: the same
    /// pieces bit for bit.
    pub(crate) fn walk_along(&self, o: DVec3, dir: &WalkDir, t0: f64, t1: f64) -> Walk<'_> {
        let edge = (1i64 << self.shift) as f64;
        let d = dir.d;
        let mut w = Walk {
            occ: self,
            o,
            d,
            t1,
            edge,
            c: IVec3::ZERO,
            step: dir.step,
            t_next: DVec3::splat(f64::INFINITY),
            t_delta: dir.t_delta,
            t: t0,
            done: !(t0 < t1),
            queue: Pieces::default(),
            inv: dir.inv,
            idx: 0,
            stride: [1, self.dims.x as isize, self.dims.x as isize * self.dims.y as isize],
        };
        if w.done {
            return w;
        }
        // A point just past the entry picks the first cell; a wrong pick by rounding only costs an
        // empty step of the DDA (or a sliver assigned to a neighbour, handled geometrically).
        let start = o + d * (t0 + 0.5 * (t1 - t0).min(1e-6));
        let s = start / edge;
        let ff = crate::field::interp::fast_floor;
        w.c = DVec3::new(ff(s.x), ff(s.y), ff(s.z)).as_ivec3().clamp(self.cmin, self.cmin + self.dims - IVec3::ONE);
        w.idx = self.index(w.c).expect("clamped into the grid");
        for a in 0..3 {
            if d[a] > 0.0 {
                w.t_next[a] = ((w.c[a] as f64 + 1.0) * edge - o[a]) / d[a];
            } else if d[a] < 0.0 {
                w.t_next[a] = (w.c[a] as f64 * edge - o[a]) / d[a];
            }
        }
        w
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

    /// Live part of the ray inside cell `c` (flags `f`) over `[ta, tb]`; `inv` is `1/d` per axis.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn cell_live(&self, c: IVec3, f: u8, o: DVec3, d: DVec3, inv: DVec3, ta: f64, tb: f64, edge: f64, out: &mut Pieces) {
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
        match slab_inv(o, d, inv, lo, hi) {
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

/// What a block or chunk tile holds, as seen by the predicate of [`Occupancy::mark_field`].
#[derive(Clone, Copy, Debug)]
pub(crate) enum BlockValues<'a> {
    /// Every voxel has this value.
    Uniform(f32),
    /// Per-voxel values (read by the fog predicate, "holds a positive value").
    Voxels(&'a [f32]),
}

/// The per-direction part of a [`Walk`] (see [`Occupancy::direction`]).
#[derive(Clone, Copy, Debug)]
pub(crate) struct WalkDir {
    d: DVec3,
    inv: DVec3,
    step: IVec3,
    t_delta: DVec3,
}

impl WalkDir {
    /// The voxel-space direction and its inverse `1/d` per axis.
    #[inline]
    pub(crate) fn dir_inv(&self) -> (DVec3, DVec3) {
        (self.d, self.inv)
    }
}

/// Lazy DDA over the cells of an [`Occupancy`] along a ray: yields its live pieces in order
/// (see [`Occupancy::walk`]).
pub(crate) struct Walk<'a> {
    occ: &'a Occupancy,
    o: DVec3,
    d: DVec3,
    t1: f64,
    edge: f64,
    /// Current cell, per-axis step, parameter of the next crossing of each axis' cell planes and
    /// the parameter length of a cell along each axis.
    c: IVec3,
    step: IVec3,
    t_next: DVec3,
    t_delta: DVec3,
    /// Where the ray enters the current cell.
    t: f64,
    done: bool,
    /// Pieces of the last visited cell not yet handed out.
    queue: Pieces,
    /// `1/d` per axis, formed once per ray for the dead-core slab tests (as `slab` forms it).
    inv: DVec3,
    /// Linear index of the current cell and the index stride of a step along each axis, so a step
    /// costs one add instead of a bounds-checked index computation.
    idx: usize,
    stride: [isize; 3],
}

impl Iterator for Walk<'_> {
    type Item = (f64, f64);

    #[inline]
    fn next(&mut self) -> Option<(f64, f64)> {
        loop {
            if let Some(p) = self.queue.pop_front() {
                return Some(p);
            }
            if self.done {
                return None;
            }
            self.advance();
        }
    }
}

impl Walk<'_> {
    /// Visit the current cell (queueing its live pieces) and step to the next one.
    #[inline]
    fn advance(&mut self) {
        let occ = self.occ;
        let t_exit = self.t_next.min_element().min(self.t1);
        if t_exit > self.t {
            let f = if occ.flags.is_empty() { occ.compute_flags(self.c) } else { occ.flags[self.idx] };
            occ.cell_live(self.c, f, self.o, self.d, self.inv, self.t, t_exit, self.edge, &mut self.queue);
        }
        if t_exit >= self.t1 {
            self.done = true;
            return;
        }
        let t_next = self.t_next;
        let a = crate::geom::min_axis(t_next);
        self.c[a] += self.step[a];
        let l = self.c[a] - occ.cmin[a];
        if l < 0 || l >= occ.dims[a] {
            // Left the grid: the rest of the interval lies outside the domain (only rounding
            // can leave a sliver); keep it live to stay conservative.
            self.queue.push(t_exit, self.t1);
            self.done = true;
            return;
        }
        self.idx = (self.idx as isize + self.step[a] as isize * self.stride[a]) as usize;
        self.t = t_exit;
        self.t_next[a] += self.t_delta[a];
    }
}

/// [`super::medium::slab`] with the inverse direction `inv` (`1/d` per axis, formed once per ray;
/// unused where `d` is 0): the same interval bit for bit, without three divisions per cell.
#[inline]
pub(crate) fn slab_inv(o: DVec3, d: DVec3, inv: DVec3, lo: DVec3, hi: DVec3) -> Option<(f64, f64)> {
    let mut t0 = f64::NEG_INFINITY;
    let mut t1 = f64::INFINITY;
    for a in 0..3 {
        if d[a] == 0.0 {
            if o[a] < lo[a] || o[a] > hi[a] {
                return None;
            }
        } else {
            let (mut ta, mut tb) = ((lo[a] - o[a]) * inv[a], (hi[a] - o[a]) * inv[a]);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
        }
    }
    if t0 <= t1 { Some((t0, t1)) } else { None }
}

/// The non-empty live pieces of one DDA step, in order (at most two in a cell, plus the rest of the
/// ray when it leaves the grid).
#[derive(Clone, Copy, Debug, Default)]
struct Pieces {
    v: [(f64, f64); 3],
    len: u8,
    head: u8,
}

impl Pieces {
    /// Queue `[a, b]` unless it is empty.
    #[inline]
    fn push(&mut self, a: f64, b: f64) {
        if !(b > a) {
            return;
        }
        if self.head == self.len {
            (self.head, self.len) = (0, 0);
        }
        self.v[self.len as usize] = (a, b);
        self.len += 1;
    }

    #[inline]
    fn pop_front(&mut self) -> Option<(f64, f64)> {
        (self.head < self.len).then(|| {
            self.head += 1;
            self.v[self.head as usize - 1]
        })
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
    use crate::render::rng::test_uniform as next;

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

    #[test]
    fn the_lazy_walk_covers_the_same_intervals_and_mark_field_marks_positive_blocks() {
        use crate::field::SparseField;
        let mut seed = 3u64;
        let dw = Box3i::new(IVec3::splat(-20), IVec3::splat(43));
        let mut g = SparseField::new(dw, dw, 0.0f32);
        let mut by_box = Occupancy::new(dw, 3);
        for k in 0..40 {
            let c = IVec3::new((next(&mut seed) * 64.0) as i32 - 20, (next(&mut seed) * 64.0) as i32 - 20, (next(&mut seed) * 64.0) as i32 - 20);
            // Positive voxels, uniform positive blocks, and blocks of zeros or negatives (not marked).
            let v = [1.0, 0.0, -2.0, 0.5][k % 4];
            if k % 3 == 0 {
                g.set(c, v);
            } else {
                let bc = c >> 3;
                g.fill_box(g.block_box(bc).intersect(&dw), v, true);
            }
            if v > 0.0 {
                by_box.mark_box(g.block_box(c >> 3).intersect(&dw));
            }
        }
        let mut occ = Occupancy::new(dw, 3);
        occ.mark_field(&g, |v| match v {
            BlockValues::Uniform(x) => x > 0.0,
            BlockValues::Voxels(xs) => xs.iter().any(|x| *x > 0.0),
        });
        assert_eq!(occ.bits, by_box.bits);
        occ.finish();
        let (mut a, mut merged) = (Vec::new(), Vec::new());
        for _ in 0..2000 {
            let o = DVec3::new(next(&mut seed), next(&mut seed), next(&mut seed)) * 90.0 - 25.0;
            let d = (DVec3::new(next(&mut seed), next(&mut seed), next(&mut seed)) - 0.5).normalize();
            a.clear();
            merged.clear();
            occ.live_intervals(o, d, 0.0, 120.0, &mut a);
            for (p, q) in occ.walk(o, d, 0.0, 120.0) {
                assert!(q > p && merged.last().is_none_or(|l: &(f64, f64)| p >= l.0), "pieces in order");
                match merged.last_mut() {
                    Some(l) if p <= l.1 => l.1 = l.1.max(q),
                    _ => merged.push((p, q)),
                }
            }
            assert_eq!(a, merged);
        }
    }
}

/// Empty-space skipping on a frustum mapping. Rays are straight in the frustum's *projective
/// voxel space* (`FrustumMapping::world_to_projective`: voxel x, y and the voxel z a `Perspective`
/// depth distribution would give; voxel space itself for that distribution), parametrised by
/// `τ ∈ [0, 1]` between the clip points, and `t` is a monotone Möbius function of `τ`
/// (`u = τ·s_a / (s_b − τ·(s_b − s_a))`, `s` the projective scale at the ends, both > 0 inside the
/// frustum). Cells are marked in that space from every live block dilated by one voxel on each
/// side (in voxel space, then z mapped monotonically), so a trilinear or cubic read anywhere
/// outside the marked cells and the occupancy's own half-voxel margins sees no live voxel.
#[derive(Clone, Debug)]
pub(crate) struct FrustumOccupancy {
    occ: Occupancy,
    map: crate::mapping::FrustumMapping,
    placement_inv: glam::DMat4,
}

impl FrustumOccupancy {
    /// Skipping structure of `grids` (window `window`) on `map` placed by the inverse placement
    /// `placement_inv` (world → the mapping's world); `None` when some grid's background is not
    /// provably empty (positive or NaN).
    pub(crate) fn build(grids: &[&SparseField<f32>], window: Box3i, map: &crate::mapping::FrustumMapping, placement_inv: glam::DMat4) -> Option<Self> {
        if window.is_empty() || grids.iter().any(|g| g.background() > 0.0 || g.background().is_nan()) {
            return None;
        }
        let log2 = grids.iter().map(|g| g.block_size().log2()).max().unwrap_or(3) as i32;
        let dom = Box3i::new(window.min - IVec3::ONE, window.max + IVec3::ONE);
        let mut occ = Occupancy::new(dom, log2);
        let (zlo, zhi) = (map.vs_box().0.z, map.vs_box().1.z);
        let mut mark = |b: Box3i| {
            if b.is_empty() {
                return;
            }
            let pz = |z: f64| map.projective_z(z.clamp(zlo, zhi));
            let (a, c) = (pz(b.min.z as f64 - 1.0), pz(b.max.z as f64 + 2.0));
            let z0 = (a.floor() as i32 - 1).max(dom.min.z);
            let z1 = (c.floor() as i32 + 1).min(dom.max.z);
            occ.mark_box(Box3i::new(IVec3::new(b.min.x - 1, b.min.y - 1, z0), IVec3::new(b.max.x + 1, b.max.y + 1, z1)));
        };
        for g in grids {
            let dw = g.data_window();
            for (bc, b) in g.blocks() {
                let live = match b {
                    Block::Uniform { value, .. } => *value > 0.0,
                    Block::Dense(d) => d.values.iter().any(|x| *x > 0.0),
                };
                if live {
                    mark(g.block_box(bc).intersect(&dw));
                }
            }
            for (bx, v, _) in g.chunk_tiles() {
                if v > 0.0 {
                    mark(bx.intersect(&dw));
                }
            }
        }
        occ.finish();
        Some(FrustumOccupancy { occ, map: map.clone(), placement_inv })
    }

    /// Append the live sub-intervals of `[t0, t1]` along the world ray `origin + t·dir` (the whole
    /// interval when an end is not in front of the apex plane).
    pub(crate) fn live_intervals(&self, origin: DVec3, dir: DVec3, t0: f64, t1: f64, out: &mut Vec<(f64, f64)>) {
        let at = |t: f64| self.map.world_to_projective(self.placement_inv.transform_point3(origin + dir * t));
        let ((na, sa), (nb, sb)) = (at(t0), at(t1));
        if !(sa > 0.0 && sb > 0.0 && t1 > t0 && na.is_finite() && nb.is_finite()) {
            out.push((t0, t1));
            return;
        }
        let (pa, pb) = (na / sa, nb / sb);
        let base = out.len();
        self.occ.live_intervals(pa, pb - pa, 0.0, 1.0, out);
        let len = t1 - t0;
        let slack = 1e-9 * len;
        let to_t = |tau: f64| {
            let tau = tau.clamp(0.0, 1.0);
            let u = tau * sa / (sb - tau * (sb - sa));
            t0 + u.clamp(0.0, 1.0) * len
        };
        for iv in &mut out[base..] {
            *iv = ((to_t(iv.0) - slack).max(t0), (to_t(iv.1) + slack).min(t1));
        }
    }
}

//! Exact narrow-band distances by scattering triangles into 8³ blocks (voxel space).
//!
//! Every triangle is binned into the blocks whose voxel centres its band-dilated bounding box
//! touches and whose voxel-centre box, grown by the band, the triangle itself meets (separating
//! axes: a sliver's bounding box covers many blocks it never comes near); a block then takes, for each of its voxels, the minimum exact point–triangle distance
//! over its own triangle list. A voxel closer than the band to some triangle lies in that
//! triangle's dilated box, so the minimum equals the true nearest-triangle distance for every band
//! voxel. Per triangle, only the voxels within the band of its plane are visited (the loop runs
//! along the axis closest to the normal), and a voxel is skipped when its plane distance already
//! exceeds its best distance so far.

use super::bvh::closest_point_on_triangle;
use super::{BLOG2, BVOX, centre_box};
use crate::field::interp::{iceil, ifloor};
use crate::geom::Box3i;
use glam::{DVec3, IVec3};
use rayon::prelude::*;

/// A triangle with what the scatter loop needs precomputed (voxel space).
struct Tri {
    a: DVec3,
    b: DVec3,
    c: DVec3,
    /// Edge vectors `b − a`, `c − a` and their products `ab·ab`, `ab·ac`, `ac·ac`.
    ab: DVec3,
    ac: DVec3,
    abab: f64,
    abac: f64,
    acac: f64,
    /// Unit normal (zero for degenerate triangles, which then get no plane culling).
    n: DVec3,
    /// Unit in-plane outward normals of the edges `ab`, `bc`, `ca` and their offsets `m·a`,
    /// `m·b`, `m·c`: `m·p − off` is the signed distance of `p`'s projection past the edge line.
    /// All zero when the bound is not used (degenerate or inexact plane, see `edge_frame`).
    m: [DVec3; 3],
    moff: [f64; 3],
    /// Voxels whose centres lie in the band-dilated bounding box (inclusive).
    vox: Box3i,
    /// Bounding box corners.
    lo: DVec3,
    hi: DVec3,
}

/// How a unit segment between two voxel centres meets the surface.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Crossing {
    /// Net change of the winding number from the start to the end (sum of ±1 over the triangle
    /// interiors crossed).
    Step(i32),
    /// The segment touches a triangle edge, vertex or plane too closely to decide.
    Unsure,
}

impl Tri {
    /// Squared distance from `p` to the triangle, given its plane distance `sd = n·(p − a)`
    /// (Ericson's Voronoi-region walk, with the dot products of `p − b` and `p − c` derived from
    /// those of `p − a`).
    #[inline]
    fn dist2(&self, p: DVec3, sd: f64) -> f64 {
        let ap = p - self.a;
        let d1 = self.ab.dot(ap);
        let d2 = self.ac.dot(ap);
        if d1 <= 0.0 && d2 <= 0.0 {
            return ap.length_squared();
        }
        let d3 = d1 - self.abab;
        let d4 = d2 - self.abac;
        if d3 >= 0.0 && d4 <= d3 {
            return (ap - self.ab).length_squared();
        }
        let vc = d1 * d4 - d3 * d2;
        if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
            return (ap - self.ab * (d1 / (d1 - d3))).length_squared();
        }
        let d5 = d1 - self.abac;
        let d6 = d2 - self.acac;
        if d6 >= 0.0 && d5 <= d6 {
            return (ap - self.ac).length_squared();
        }
        let vb = d5 * d2 - d1 * d6;
        if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
            return (ap - self.ac * (d2 / (d2 - d6))).length_squared();
        }
        let va = d3 * d6 - d5 * d4;
        if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
            let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
            return (ap - self.ab - (self.ac - self.ab) * w).length_squared();
        }
        if self.n == DVec3::ZERO {
            // Degenerate triangle: the general routine handles its edges.
            return (p - closest_point_on_triangle(p, self.a, self.b, self.c)).length_squared();
        }
        // Inside the face region: the distance to the plane.
        sd * sd
    }
}

/// Largest error (voxel units) of a triangle's plane and edge lines at its own corners for which
/// the distance bound of `scatter` is used; beyond it the triangle is never culled by the bound.
const FRAME_SLACK: f64 = 1e-8;

/// The in-plane outward edge normals of triangle `abc` with unit normal `n` and their offsets
/// (see `Tri::m`), or zeros when `n` is zero or the plane and edge lines miss the corners by more
/// than `FRAME_SLACK` (a sliver whose normal is inexact).
fn edge_frame(a: DVec3, b: DVec3, c: DVec3, n: DVec3) -> ([DVec3; 3], [f64; 3]) {
    const NONE: ([DVec3; 3], [f64; 3]) = ([DVec3::ZERO; 3], [0.0; 3]);
    if n == DVec3::ZERO {
        return NONE;
    }
    let corners = [a, b, c];
    let mut m = [DVec3::ZERO; 3];
    let mut moff = [0.0; 3];
    for i in 0..3 {
        let (p, q) = (corners[i], corners[(i + 1) % 3]);
        let e = (q - p).cross(n);
        let l = e.length();
        if !(l > 0.0 && (e / l).is_finite()) {
            return NONE;
        }
        m[i] = e / l;
        moff[i] = m[i].dot(p);
    }
    // Every corner on the plane and on the inner side of (or on) every edge line, within the slack.
    let na = n.dot(a);
    for &p in &corners {
        let off_plane = (n.dot(p) - na).abs();
        let past_edge = (0..3).map(|i| m[i].dot(p) - moff[i]).fold(f64::NEG_INFINITY, f64::max);
        if !(off_plane <= FRAME_SLACK && past_edge <= FRAME_SLACK) {
            return NONE;
        }
    }
    (m, moff)
}

/// Range of `ceil_i32` and `floor_i32`: voxel coordinates stay within 2^24 (`check_mesh_extent`).
const LIMIT: f64 = (1u32 << 30) as f64;

/// Smallest integer `>= x`, clamped to `±2^30` (so that subtracting a voxel coordinate cannot
/// overflow), without the library call `f64::ceil` is on the baseline x86-64.
#[inline]
fn ceil_i32(x: f64) -> i32 {
    iceil(x.clamp(-LIMIT, LIMIT))
}

/// Largest integer `<= x`, clamped to `±2^30`.
#[inline]
fn floor_i32(x: f64) -> i32 {
    ifloor(x.clamp(-LIMIT, LIMIT))
}

/// Separating-axis test (Akenine-Möller 2001): does triangle `t` meet the box `centre ± half`?
/// Conservative on ties (touching counts as meeting).
fn tri_box_overlap(t: &Tri, centre: DVec3, half: DVec3) -> bool {
    let v = [t.a - centre, t.b - centre, t.c - centre];
    // Box face normals: the bounding boxes overlap.
    if (t.lo - centre).cmpgt(half).any() || (centre - t.hi).cmpgt(half).any() {
        return false;
    }
    let e = [v[1] - v[0], v[2] - v[1], v[0] - v[2]];
    // The nine edge × axis directions.
    for ed in e {
        for k in 0..3 {
            let mut axis = DVec3::ZERO;
            axis[k] = 1.0;
            let a = ed.cross(axis);
            let p = [a.dot(v[0]), a.dot(v[1]), a.dot(v[2])];
            let r = half.dot(a.abs());
            let (lo, hi) = (p[0].min(p[1]).min(p[2]), p[0].max(p[1]).max(p[2]));
            let tol = 1e-9 * (r + hi.abs().max(lo.abs()));
            if lo > r + tol || hi < -r - tol {
                return false;
            }
        }
    }
    // The triangle's plane.
    let n = e[0].cross(e[1]);
    let d = n.dot(v[0]);
    let r = half.dot(n.abs());
    d.abs() <= r * (1.0 + 1e-9) + 1e-12 * n.length()
}

/// Triangles binned into 8³ blocks: for each candidate block, the triangles that can come within
/// the band of one of its voxels.
pub(crate) struct Bins {
    tris: Vec<Tri>,
    /// Box of block coordinates that the dense index spans.
    blocks: Box3i,
    /// Per block of `blocks` (x fastest): index into `starts`, or `u32::MAX` when it has no
    /// triangle.
    slot: Vec<u32>,
    /// Triangle ids of bin `k` are `ids[starts[k]..starts[k + 1]]`.
    starts: Vec<u32>,
    ids: Vec<u32>,
    band: f64,
    /// Distance past an edge line (voxels) from which the scatter's bound exceeds `band²`
    /// with its margin.
    ecut: f64,
}

impl Bins {
    /// Bin voxel-space triangles `tris` with half band `band` (voxels) over the block box
    /// `blocks` (which must hold every touched block).
    pub(crate) fn new(tris: &[[DVec3; 3]], band: f64, blocks: Box3i) -> Bins {
        let tris: Vec<Tri> = tris
            .par_iter()
            .map(|t| {
                let [a, b, c] = *t;
                let n = (b - a).cross(c - a);
                let l = n.length();
                let n = if l > 0.0 && (n / l).is_finite() {
                    n / l
                } else {
                    DVec3::ZERO
                };
                let (lo, hi) = (a.min(b).min(c), a.max(b).max(c));
                let (ab, ac) = (b - a, c - a);
                let (m, moff) = edge_frame(a, b, c, n);
                Tri {
                    a,
                    b,
                    c,
                    ab,
                    ac,
                    abab: ab.dot(ab),
                    abac: ab.dot(ac),
                    acac: ac.dot(ac),
                    n,
                    m,
                    moff,
                    vox: centre_box(lo - DVec3::splat(band), hi + DVec3::splat(band)),
                    lo,
                    hi,
                }
            })
            .collect();
        let d = blocks.dims().as_i64vec3();
        let key = |bc: IVec3| -> u64 {
            let r = (bc - blocks.min).as_i64vec3();
            ((r.z * d.y + r.y) * d.x + r.x) as u64
        };
        // (block key << 32 | triangle id), sorted: bins in block order, triangles in id order.
        let mut pairs: Vec<u64> = tris
            .par_iter()
            .enumerate()
            .flat_map_iter(|(i, t)| {
                let bb = if t.vox.is_empty() {
                    Box3i::EMPTY
                } else {
                    Box3i::new(t.vox.min >> BLOG2 as i32, t.vox.max >> BLOG2 as i32)
                };
                // Only the blocks whose band-dilated voxel-centre box the triangle meets (a
                // sliver's bounding box covers many blocks it never comes near).
                let half = DVec3::splat(3.5 + band + 1e-6);
                let many = bb.volume() > 1;
                bb.iter()
                    .filter(move |&bc| {
                        !many || tri_box_overlap(t, (bc << BLOG2 as i32).as_dvec3() + DVec3::splat(4.0), half)
                    })
                    .map(move |bc| (key(bc) << 32) | i as u64)
            })
            .collect();
        pairs.par_sort_unstable();
        let mut slot = vec![u32::MAX; blocks.volume() as usize];
        let mut starts = Vec::new();
        let mut ids = Vec::with_capacity(pairs.len());
        let mut last = u64::MAX;
        for &p in &pairs {
            let k = p >> 32;
            if k != last {
                slot[k as usize] = starts.len() as u32;
                starts.push(ids.len() as u32);
                last = k;
            }
            ids.push(p as u32);
        }
        starts.push(ids.len() as u32);
        Bins {
            tris,
            blocks,
            slot,
            starts,
            ids,
            band,
            ecut: (band * band * (1.0 + 1e-6) + 1e-6).sqrt(),
        }
    }

    /// Dense index of block `bc` in the block box (x fastest).
    #[inline]
    pub(crate) fn index(&self, bc: IVec3) -> usize {
        let d = self.blocks.dims();
        let r = bc - self.blocks.min;
        ((r.z as usize * d.y as usize) + r.y as usize) * d.x as usize + r.x as usize
    }

    /// True when some triangle's band-dilated box touches a voxel centre of block `bc`.
    #[inline]
    pub(crate) fn is_candidate(&self, bc: IVec3) -> bool {
        self.blocks.contains(bc) && self.slot[self.index(bc)] != u32::MAX
    }

    /// Exact unsigned distances (voxel units) of the voxels of block `bc` to the nearest triangle,
    /// infinite for voxels not strictly within the band; `None` when no voxel is in the band.
    pub(crate) fn block_distances(&self, bc: IVec3) -> Option<[f64; BVOX]> {
        if !self.blocks.contains(bc) {
            return None;
        }
        let s = self.slot[self.index(bc)];
        if s == u32::MAX {
            return None;
        }
        let ids = &self.ids[self.starts[s as usize] as usize..self.starts[s as usize + 1] as usize];
        let band2 = self.band * self.band;
        let mut best = [band2; BVOX];
        let o = bc << BLOG2 as i32;
        let bbox = Box3i::new(o, o + IVec3::splat(7));
        for &i in ids {
            self.scatter(&self.tris[i as usize], o, &bbox, &mut best);
        }
        let mut any = false;
        let mut dist = [f64::INFINITY; BVOX];
        for (d, &b) in dist.iter_mut().zip(best.iter()) {
            if b < band2 {
                *d = b.sqrt();
                any = true;
            }
        }
        any.then_some(dist)
    }

    /// Winding-number change along the unit segment from voxel-space point `p` (a voxel centre of
    /// block `bc`) to `p ± e_axis` (`+` when `forward`), counted over the triangles binned to `bc`
    /// (every triangle that meets such a segment is, when the band exceeds one voxel). Crossing a
    /// triangle's interior along its right-hand normal lowers the winding number by one.
    pub(crate) fn crossing(&self, bc: IVec3, p: DVec3, axis: usize, forward: bool) -> Crossing {
        match self.crossings(bc, p, axis, forward) {
            (_, _, true) => Crossing::Unsure,
            (step, _, false) => Crossing::Step(step),
        }
    }

    /// Index of candidate block `bc` among the candidate blocks (0..`candidate_count`).
    #[inline]
    pub(crate) fn candidate_index(&self, bc: IVec3) -> Option<usize> {
        if !self.blocks.contains(bc) {
            return None;
        }
        let s = self.slot[self.index(bc)];
        (s != u32::MAX).then_some(s as usize)
    }

    /// Largest triangle id binned to block `bc` (`None` when none is).
    pub(crate) fn last_id(&self, bc: IVec3) -> Option<u32> {
        let s = self.candidate_index(bc)?;
        let end = self.starts[s + 1] as usize;
        (end > self.starts[s] as usize).then(|| self.ids[end - 1])
    }

    /// Number of candidate blocks.
    pub(crate) fn candidate_count(&self) -> usize {
        self.starts.len() - 1
    }

    /// True when some triangle binned to `bc` meets the unit segment from `p` to `p + e_axis`
    /// (interior, edge, vertex or plane).
    pub(crate) fn blocked(&self, bc: IVec3, p: DVec3, axis: usize) -> bool {
        let (_, hits, unsure) = self.crossings(bc, p, axis, true);
        unsure || hits > 0
    }

    /// (net winding change, triangle interiors crossed, whether some contact was undecidable)
    /// along the unit segment from `p` (see `crossing`).
    fn crossings(&self, bc: IVec3, p: DVec3, axis: usize, forward: bool) -> (i32, u32, bool) {
        let s = self.slot[self.index(bc)];
        if s == u32::MAX {
            return (0, 0, false);
        }
        let mut hits = 0u32;
        let ids = &self.ids[self.starts[s as usize] as usize..self.starts[s as usize + 1] as usize];
        let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
        let (s0, s1) = if forward {
            (p[axis], p[axis] + 1.0)
        } else {
            (p[axis] - 1.0, p[axis])
        };
        let mut step = 0;
        for &i in ids {
            let t = &self.tris[i as usize];
            if t.lo[u] > p[u] || t.hi[u] < p[u] || t.lo[v] > p[v] || t.hi[v] < p[v] {
                continue;
            }
            if t.lo[axis] > s1 || t.hi[axis] < s0 {
                continue;
            }
            // Signed areas of the projected triangle's edges seen from the line through p.
            let (au, av) = (t.a[u] - p[u], t.a[v] - p[v]);
            let (bu, bv) = (t.b[u] - p[u], t.b[v] - p[v]);
            let (cu, cv) = (t.c[u] - p[u], t.c[v] - p[v]);
            let w0 = bu * cv - bv * cu;
            let w1 = cu * av - cv * au;
            let w2 = au * bv - av * bu;
            let m = au
                .abs()
                .max(av.abs())
                .max(bu.abs())
                .max(bv.abs())
                .max(cu.abs())
                .max(cv.abs());
            let eps = 1e-9 * (1.0 + m * m);
            let pos = (w0 > eps) as u8 + (w1 > eps) as u8 + (w2 > eps) as u8;
            let neg = (w0 < -eps) as u8 + (w1 < -eps) as u8 + (w2 < -eps) as u8;
            if pos > 0 && neg > 0 {
                continue; // the line misses the triangle
            }
            if pos + neg < 3 {
                return (step, hits, true); // through an edge or vertex, or in the plane
            }
            let sum = w0 + w1 + w2;
            let x = (w0 * t.a[axis] + w1 * t.b[axis] + w2 * t.c[axis]) / sum;
            let tol = 1e-9 * (1.0 + x.abs());
            if (x - s0).abs() <= tol || (x - s1).abs() <= tol {
                return (step, hits, true);
            }
            if x > s0 && x < s1 {
                // sum has the sign of the normal's `axis` component.
                let up = (sum > 0.0) == forward;
                step += if up { -1 } else { 1 };
                hits += 1;
            }
        }
        (step, hits, false)
    }

    /// Lower the squared distances `best` of the voxels of the block at voxel origin `o` (box
    /// `bbox`) that triangle `t` comes closer to.
    #[inline]
    fn scatter(&self, t: &Tri, o: IVec3, bbox: &Box3i, best: &mut [f64; BVOX]) {
        let r = t.vox.intersect(bbox);
        if r.is_empty() {
            return;
        }
        // Innermost axis w: the one closest to the normal (the band slab is thinnest along it).
        let an = t.n.abs();
        let w = if an.x >= an.y && an.x >= an.z {
            0
        } else if an.y >= an.z {
            1
        } else {
            2
        };
        let (u, v) = ((w + 1) % 3, (w + 2) % 3);
        const STRIDE: [usize; 3] = [1, 8, 64];
        let (su, sv, sw) = (STRIDE[u], STRIDE[v], STRIDE[w]);
        let n = t.n;
        let na = n.dot(t.a);
        let nw = n[w];
        // Slab |n·p − n·a| < band, with a small margin (the exact test comes after).
        let slab = self.band + 1e-6;
        let inv_nw = 1.0 / nw;
        let (m, moff) = (&t.m, &t.moff);
        // Past an edge line by `ecut` or more, the bound below exceeds every squared distance
        // still in the band: those voxels are not visited (with a margin, as the slab).
        let ecut = self.ecut + 1e-6;
        let inv_mw = [0, 1, 2].map(|i| if m[i][w].abs() > 1e-3 { 1.0 / m[i][w] } else { 0.0 });
        let (rmin, rmax) = (r.min - o, r.max - o);
        for iv in rmin[v]..=rmax[v] {
            let pv = (o[v] + iv) as f64 + 0.5;
            for iu in rmin[u]..=rmax[u] {
                let pu = (o[u] + iu) as f64 + 0.5;
                let rest = n[u] * pu + n[v] * pv - na;
                // The edge lines' parts of the bound, as `rest` for the plane.
                let erest = [0, 1, 2].map(|i| m[i][u] * pu + m[i][v] * pv - moff[i]);
                let (mut lo, mut hi) = (rmin[w], rmax[w]);
                if nw.abs() > 1e-3 {
                    // Voxel centres i + 0.5 with |rest + nw·(i + 0.5)| < slab.
                    let a = (-slab - rest) * inv_nw - 0.5;
                    let b = (slab - rest) * inv_nw - 0.5;
                    lo = lo.max(ceil_i32(a.min(b)) - o[w]);
                    hi = hi.min(floor_i32(a.max(b)) - o[w]);
                }
                for i in 0..3 {
                    // Voxel centres i + 0.5 with erest + m_w·(i + 0.5) < ecut.
                    if inv_mw[i] > 0.0 {
                        hi = hi.min(floor_i32((ecut - erest[i]) * inv_mw[i] - 0.5) - o[w]);
                    } else if inv_mw[i] < 0.0 {
                        lo = lo.max(ceil_i32((ecut - erest[i]) * inv_mw[i] - 0.5) - o[w]);
                    } else if lo <= hi {
                        // Nearly parallel to the column: skip it when both ends are past.
                        let at = |iw: i32| erest[i] + m[i][w] * ((o[w] + iw) as f64 + 0.5);
                        if at(lo) >= ecut && at(hi) >= ecut {
                            hi = lo - 1;
                        }
                    }
                }
                let base = iu as usize * su + iv as usize * sv;
                for iw in lo..=hi {
                    let k = base + iw as usize * sw;
                    let pw = (o[w] + iw) as f64 + 0.5;
                    let sd = rest + nw * pw;
                    if sd * sd >= best[k] {
                        continue;
                    }
                    // Lower bound of the squared distance: the plane's part plus the farthest
                    // edge line's (exact in the face and edge regions). It holds within the
                    // rounding of `dist2` and the frame's slack many times over, so a voxel it
                    // skips is one `dist2` would not have lowered: the values are unchanged.
                    let e = (erest[0] + m[0][w] * pw).max(erest[1] + m[1][w] * pw).max(erest[2] + m[2][w] * pw);
                    let lb = sd * sd + if e > 0.0 { e * e } else { 0.0 };
                    if lb > best[k] * (1.0 + 1e-6) + 1e-6 {
                        continue;
                    }
                    let mut p = DVec3::ZERO;
                    p[u] = pu;
                    p[v] = pv;
                    p[w] = pw;
                    let d2 = t.dist2(p, sd);
                    if d2 < best[k] {
                        best[k] = d2;
                    }
                }
            }
        }
    }
}

//! Signs of open meshes without evaluating the winding number at every voxel: the mesh's holes
//! are closed by patch surfaces, and the winding number splits into an integer part and the
//! patches' own (small, mostly smooth) winding number.
//!
//! With `P` a set of triangles whose boundary cancels the mesh's boundary edges, `M ∪ P` is
//! closed, so `W = w_{M∪P}` is an integer that changes by ±1 across each triangle of `M` or `P`,
//! and `w_M = W − w_P` exactly. `W` is carried through a block by crossing counts as on closed
//! meshes; `w_P` is bounded over a whole block by a traversal of the patches' BVH
//! (`Bvh::winding_bounds`, refined only until it tells every `W − 1/2` of the block apart), else
//! split into far clusters bounded as one interval and the near triangles summed per voxel
//! (`Bvh::winding_split`), else bounded per voxel; and summed exactly over `P` where no bound
//! tells `W − w_P` from 1/2. The sign is therefore that of the exact winding number of `M`.
//!
//! The patch of each boundary loop is a cone on a coarser loop, repeatedly: every one or two
//! edges of a loop get one inner vertex (moved towards the loop's centroid by their length), so
//! a loop of `n` edges is closed by about `3n` triangles of about its edges' size, and a big
//! opening (an open room) is not spanned by slivers that would sit near every block.

use super::bvh::{Bvh, solid_angle, solid_angle_sum};
use super::scatter::{Bins, Crossing};
use super::{BLOCK_RADIUS, BLOG2, BVOX, CarryTree, block_voxel, far_groups};
use crate::geom::Box3i;
use crate::mesh::TriMesh;
use glam::{DVec3, IVec3};
use rayon::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};

/// Loops this short are closed by a fan from their centroid.
const FAN_LOOP: usize = 6;
/// Width (winding-number units) below which a block's far patch clusters are bounded as one
/// interval; the leaves still wider are summed per voxel.
const SPLIT_WIDTH: f64 = 0.1;
/// Cluster refinements tried on a block before it is decided voxel by voxel.
const SPLIT_BUDGET: usize = 1000;
/// Cluster refinements tried for one interval over a whole block.
const BALL_BUDGET: usize = 48;
/// Radius of the ball around an octant's (4³ voxels') centre that holds its voxel centres.
const OCTANT_RADIUS: f64 = 1.5 * 1.732_050_807_568_877_4 * (1.0 + 1e-12);
/// Sum of magnitude bounds (winding-number units) of the near triangles bounded once over an
/// octant instead of voxel by voxel.
const OCTANT_FAR: f64 = 0.2;
/// Cluster refinements tried at a voxel before the exact sum over all patch triangles.
const POINT_BUDGET: usize = 96;

/// How often each way of deciding the signs of open meshes was taken, summed over the process
/// (for benchmarks, and for tests that check which paths a mesh takes).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct OpenSignCounts {
    /// Band blocks decided by one interval over the whole block.
    pub blocks_bounded: u64,
    /// Band blocks split into far clusters (one interval) and near patch triangles.
    pub blocks_split: u64,
    /// Band blocks decided voxel by voxel (neither of the above).
    pub blocks_per_voxel: u64,
    /// Near patch triangles over the split blocks (the per-voxel list lengths, summed).
    pub near_triangles: u64,
    /// Voxels of split blocks decided by the near triangles' magnitude bounds.
    pub voxels_bounded: u64,
    /// Voxels of split blocks decided by the near triangles' solid angles.
    pub voxels_summed: u64,
    /// Points decided by a traversal of the patches at the point.
    pub point_traversals: u64,
    /// Points that needed the exact sum over all patch triangles.
    pub point_exact: u64,
    /// Near patch triangles bounded or summed voxel by voxel, over the octants of split blocks
    /// (the other near triangles of an octant are bounded once for all its voxels).
    pub octant_near_triangles: u64,
    /// Voxels of split blocks that needed the solid angles of all the block's near triangles.
    pub voxels_summed_all: u64,
}

/// The process's counts so far (see `OpenSignCounts`).
pub fn open_sign_counts() -> OpenSignCounts {
    let c = |k: usize| COUNTS[k].load(Ordering::Relaxed);
    OpenSignCounts {
        blocks_bounded: c(0),
        blocks_split: c(1),
        blocks_per_voxel: c(2),
        near_triangles: c(3),
        voxels_bounded: c(4),
        voxels_summed: c(5),
        point_traversals: c(6),
        point_exact: c(7),
        octant_near_triangles: c(8),
        voxels_summed_all: c(9),
    }
}

/// The counters of `OpenSignCounts`, in its field order; each block adds its own once.
static COUNTS: [AtomicU64; 10] = [const { AtomicU64::new(0) }; 10];

/// Add a block's counts to the process's.
fn add_counts(local: &[u64; 10]) {
    for (c, &v) in COUNTS.iter().zip(local) {
        if v > 0 {
            c.fetch_add(v, Ordering::Relaxed);
        }
    }
}

/// Triangles (world units, as the mesh) whose boundary is the reverse of `mesh`'s boundary
/// edges, so that `mesh` plus them has no boundary edge. Empty for closed meshes.
pub fn hole_patches(mesh: &TriMesh) -> TriMesh {
    let mut positions = mesh.positions.clone();
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    for ring in boundary_loops(mesh) {
        close_loop(&mut positions, &mut triangles, ring);
    }
    TriMesh { positions, triangles }
}

/// The patches of `mesh`'s holes in voxel space (`to_voxel` maps a world point there): the
/// closing triangles of `hole_patches` (for the closed surface's integer winding number) and,
/// for the patches' winding number, triangles with the same solid angle off the patches:
/// a loop in a coordinate plane whose corners (exactly collinear corners merged) make a convex
/// polygon is one fan over those corners (its cone patch lies in the same plane, so both are
/// the same region of the plane), any other loop its cone patch.
pub(crate) fn open_patches(mesh: &TriMesh, to_voxel: impl Fn(DVec3) -> DVec3) -> (Vec<[DVec3; 3]>, Vec<[DVec3; 3]>) {
    let mut positions = mesh.positions.clone();
    let (mut closing, mut winding) = (Vec::new(), Vec::new());
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    for ring in boundary_loops(mesh) {
        let corners: Vec<DVec3> = ring.iter().map(|&i| to_voxel(mesh.positions[i as usize])).collect();
        triangles.clear();
        close_loop(&mut positions, &mut triangles, ring);
        let cone = triangles.iter().map(|t| t.map(|i| to_voxel(positions[i as usize])));
        closing.extend(cone.clone());
        match planar_fan(&corners) {
            Some(fan) => winding.extend(fan),
            None => winding.extend(cone),
        }
    }
    (closing, winding)
}

/// The boundary of `mesh` as closed loops of vertex ids (`ring[j] → ring[j + 1]` a boundary
/// edge as the mesh uses it).
fn boundary_loops(mesh: &TriMesh) -> Vec<Vec<u32>> {
    let nv = mesh.positions.len();
    // Directed boundary edges as the mesh uses them (multiplicity |k|).
    let mut out: Vec<Vec<u32>> = vec![Vec::new(); nv];
    for (a, b, k) in mesh.boundary_edges() {
        let (from, to) = if k > 0 { (a, b) } else { (b, a) };
        for _ in 0..k.unsigned_abs() {
            out[from as usize].push(to);
        }
    }
    let mut loops = Vec::new();
    // Every vertex has as many outgoing boundary edges as incoming ones (each triangle enters
    // and leaves each of its corners once), so a walk along unused outgoing edges can only stop
    // where it started: the boundary splits into closed loops.
    for start in 0..nv {
        while let Some(next) = out[start].pop() {
            let mut ring = vec![start as u32];
            let mut v = next;
            while v as usize != start {
                ring.push(v);
                v = match out[v as usize].pop() {
                    Some(w) => w,
                    None => break, // cannot happen (balanced edges); closed at `start` anyway
                };
            }
            loops.push(ring);
        }
    }
    loops
}

/// The coordinate axis on which all of `pts` have exactly the same value, if any.
fn flat_axis(pts: impl Iterator<Item = DVec3> + Clone) -> Option<usize> {
    let first = pts.clone().next()?;
    (0..3).find(|&a| pts.clone().all(|p| p[a] == first[a]))
}

/// A fan of triangles spanning the loop `q` (holding `q[j + 1] → q[j]`, like the cone patches)
/// when `q` lies in a coordinate plane and its corners, exactly collinear ones merged, make a
/// strictly convex polygon; `None` otherwise.
fn planar_fan(q: &[DVec3]) -> Option<Vec<[DVec3; 3]>> {
    let axis = flat_axis(q.iter().copied())?;
    let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
    // Merge corners lying exactly on the axis-parallel segment between their neighbours.
    let between = |a: f64, b: f64, c: f64| (a <= b && b <= c) || (c <= b && b <= a);
    let on_segment = |a: DVec3, b: DVec3, c: DVec3| {
        (a[u] == b[u] && b[u] == c[u] && between(a[v], b[v], c[v]))
            || (a[v] == b[v] && b[v] == c[v] && between(a[u], b[u], c[u]))
    };
    let mut k: Vec<DVec3> = q.to_vec();
    loop {
        let m = k.len();
        if m < 3 {
            return None;
        }
        let Some(j) = (0..m).find(|&j| on_segment(k[(j + m - 1) % m], k[j], k[(j + 1) % m])) else { break };
        k.remove(j);
    }
    // Strictly convex: every turn the same way, well away from collinear, one turn in all.
    let m = k.len();
    let (mut turn, mut sign) = (0.0f64, 0.0f64);
    for j in 0..m {
        let (a, b, c) = (k[(j + m - 1) % m], k[j], k[(j + 1) % m]);
        let (e1, e2) = ((b[u] - a[u], b[v] - a[v]), (c[u] - b[u], c[v] - b[v]));
        let cross = e1.0 * e2.1 - e1.1 * e2.0;
        let dot = e1.0 * e2.0 + e1.1 * e2.1;
        let scale = (e1.0.hypot(e1.1)) * (e2.0.hypot(e2.1));
        if cross.is_nan() || cross.abs() <= 1e-9 * scale || (sign != 0.0 && cross.signum() != sign) {
            return None;
        }
        sign = cross.signum();
        turn += cross.atan2(dot);
    }
    if (turn.abs() - 2.0 * std::f64::consts::PI).abs() > 1e-6 {
        return None;
    }
    Some((1..m - 1).map(|j| [k[0], k[j + 1], k[j]]).collect())
}

/// Append triangles closing `ring` (its edges `ring[j] → ring[j + 1]` are the mesh's boundary
/// edges, so the triangles hold `ring[j + 1] → ring[j]`).
fn close_loop(positions: &mut Vec<DVec3>, triangles: &mut Vec<[u32; 3]>, mut ring: Vec<u32>) {
    loop {
        let n = ring.len();
        if n < 2 {
            return;
        }
        let p = |i: u32, pos: &Vec<DVec3>| pos[i as usize];
        if n == 3 {
            triangles.push([ring[0], ring[2], ring[1]]);
            return;
        }
        // New vertices of a loop in a coordinate plane stay exactly in that plane.
        let flat = flat_axis(ring.iter().map(|&i| p(i, positions))).map(|a| (a, p(ring[0], positions)[a]));
        let snap = |mut x: DVec3| {
            if let Some((a, c)) = flat {
                x[a] = c;
            }
            x
        };
        let g = snap(ring.iter().map(|&i| p(i, positions)).sum::<DVec3>() / n as f64);
        if n <= FAN_LOOP {
            let c = positions.len() as u32;
            positions.push(g);
            for j in 0..n {
                triangles.push([ring[(j + 1) % n], ring[j], c]);
            }
            return;
        }
        // Groups of two edges (the last one of one edge when n is odd), one inner vertex each.
        let groups = n.div_ceil(2);
        let first = positions.len() as u32;
        for i in 0..groups {
            let s = 2 * i;
            let e = (s + 2).min(n);
            let m = (s..=e).map(|j| p(ring[j % n], positions)).sum::<DVec3>() / (e - s + 1) as f64;
            let len = (p(ring[e % n], positions) - p(ring[s], positions)).length();
            let to_g = g - m;
            let dist = to_g.length();
            let u = if dist > len { m + to_g * (len / dist) } else { g };
            positions.push(snap(u));
        }
        let mut inner = Vec::with_capacity(groups);
        for i in 0..groups {
            let (s, e) = (2 * i, (2 * i + 2).min(n));
            let u = first + i as u32;
            let u_next = first + ((i + 1) % groups) as u32;
            for j in s..e {
                triangles.push([ring[(j + 1) % n], ring[j], u]);
            }
            triangles.push([ring[e % n], u, u_next]);
            inner.push(u);
        }
        ring = inner;
    }
}

/// Inside/outside of an open mesh's voxels by `w_M = W − w_P` (see the module docs); voxel space.
pub(crate) struct OpenSigns {
    /// The mesh's triangles then the patches', binned with the band.
    bins: Bins,
    /// Triangle ids from here on (in `bins`) are patch triangles.
    first_patch: u32,
    /// BVH of the mesh and its patches (a closed surface: integer winding numbers).
    closed: Bvh,
    /// BVH of triangles with the patches' solid angle (`open_patches`: planar loops' fans).
    patch: Bvh,
    /// Block box of the level set.
    blocks: Box3i,
    /// Per block (x fastest): its face-connected group of non-candidates of `bins`, or `u32::MAX`.
    label: Vec<u32>,
    /// Per group: the integer winding number `W` of the closed surface there.
    group_w: Vec<i32>,
}

impl OpenSigns {
    /// Signs for the mesh with voxel-space triangles `tris` whose hole patches are `patch`
    /// (voxel space) and `winding` triangles with the patches' solid angle (`open_patches`),
    /// for half band `band` (> 1 voxel) over the block box `blocks`.
    pub(crate) fn new(
        tris: &[[DVec3; 3]],
        patch: Vec<[DVec3; 3]>,
        winding: Vec<[DVec3; 3]>,
        band: f64,
        blocks: Box3i,
    ) -> OpenSigns {
        let mut all = tris.to_vec();
        all.extend(patch.iter().copied());
        let bins = Bins::new(&all, band, blocks);
        let closed = Bvh::new(all);
        let (label, seeds) = far_groups(&bins, blocks);
        let group_w = seeds
            .par_iter()
            .map(|&bc| closed.winding_number(block_centre(bc)).round() as i32)
            .collect();
        OpenSigns { bins, first_patch: tris.len() as u32, closed, patch: Bvh::new(winding), blocks, label, group_w }
    }

    /// Exact inside test at `p` given the closed surface's integer winding number `w` there.
    fn inside_with(&self, w: i32, p: DVec3, counts: &mut [u64; 10]) -> bool {
        let w = w as f64;
        counts[6] += 1;
        if let Some((lo, hi)) = self.patch.winding_bounds(p, 0.0, &[w - 0.5], POINT_BUDGET) {
            if w - hi > 0.5 {
                return true;
            }
            if w - lo < 0.5 {
                return false;
            }
        }
        counts[7] += 1;
        w - self.patch.winding_number_exact(p) > 0.5
    }

    /// Inside/outside of block `bc` as a whole, at its centre (for blocks without band voxels).
    pub(crate) fn far_inside(&self, bc: IVec3) -> bool {
        let c = block_centre(bc);
        let r = bc - self.blocks.min;
        let d = self.blocks.dims();
        let k = ((r.z as usize * d.y as usize) + r.y as usize) * d.x as usize + r.x as usize;
        let w = match self.label.get(k) {
            Some(&g) if g != u32::MAX => self.group_w[g as usize],
            _ => self.closed.winding_number(c).round() as i32,
        };
        let mut counts = [0u64; 10];
        let inside = self.inside_with(w, c, &mut counts);
        add_counts(&counts);
        inside
    }

    /// Inside/outside of the voxels of block `bc`, given their distances to the mesh `dist`
    /// (voxel units, infinite beyond the band).
    pub(crate) fn block_inside(&self, bc: IVec3, dist: &[f64; BVOX]) -> [bool; BVOX] {
        let centre = |n: usize| block_voxel(bc, n).as_dvec3() + DVec3::splat(0.5);
        // The mesh's distances tell which unit segments no triangle meets only when no patch
        // triangle is binned to the block.
        let near_patch = self.bins.last_id(bc).is_some_and(|i| i >= self.first_patch);
        let w = carried_windings(
            dist,
            near_patch,
            |n| self.closed.winding_number(centre(n)).round() as i32,
            |n, axis| self.bins.crossing(bc, centre(n), axis, true),
        );
        let decide = |lo: f64, hi: f64, n: usize| -> Option<bool> {
            let w = w[n] as f64;
            if w - hi > 0.5 {
                Some(true)
            } else if w - lo < 0.5 {
                Some(false)
            } else {
                None
            }
        };
        let mut inside = [false; BVOX];
        let mut counts = [0u64; 10];
        // One interval for the whole block when it tells every `W − 1/2` apart.
        let mut ts: Vec<f64> = Vec::with_capacity(2);
        for &k in w.iter() {
            let t = k as f64 - 0.5;
            if !ts.contains(&t) {
                ts.push(t);
            }
        }
        if let Some((lo, hi)) = self.patch.winding_bounds(block_centre(bc), BLOCK_RADIUS, &ts, BALL_BUDGET) {
            counts[0] += 1;
            for (n, s) in inside.iter_mut().enumerate() {
                *s = decide(lo, hi, n).unwrap_or_else(|| self.inside_with(w[n], centre(n), &mut counts));
            }
            add_counts(&counts);
            return inside;
        }
        let mut near = Vec::new();
        let split = self.patch.winding_split(block_centre(bc), BLOCK_RADIUS, SPLIT_WIDTH, SPLIT_BUDGET, &mut near);
        let Some((flo, fhi)) = split else {
            counts[2] += 1;
            for (n, s) in inside.iter_mut().enumerate() {
                *s = self.inside_with(w[n], centre(n), &mut counts);
            }
            add_counts(&counts);
            return inside;
        };
        // The near triangles: (corners, centroid, radius around it, area).
        let near: Vec<([DVec3; 3], DVec3, f64, f64)> = near
            .iter()
            .map(|&k| {
                let t = *self.patch.triangle(k);
                let g = (t[0] + t[1] + t[2]) / 3.0;
                let r = t.iter().map(|p| (*p - g).length()).fold(0.0, f64::max);
                (t, g, r, 0.5 * (t[1] - t[0]).cross(t[2] - t[0]).length())
            })
            .collect();
        counts[1] += 1;
        counts[3] += near.len() as u64;
        let four_pi = 4.0 * std::f64::consts::PI;
        let two_pi = 2.0 * std::f64::consts::PI;
        // |Ω| ≤ area / d² (d the distance to the triangle's ball around its centroid), ≤ 2π.
        let magnitude = |(_, g, r, a): &([DVec3; 3], DVec3, f64, f64), p: DVec3, rho: f64| {
            let d = (p - *g).length() - r - rho;
            if d > 0.0 { (a / (d * d)).min(two_pi) } else { two_pi }
        };
        // Per octant (4³ voxels): the near triangles with the smallest magnitude bounds over
        // the octant, as long as those bounds add up to at most OCTANT_FAR, bounded as one
        // interval `±far`; the others (`list`) bounded, then summed, voxel by voxel.
        let origin = (bc << BLOG2 as i32).as_dvec3();
        let mut octants: Vec<(f64, Vec<usize>)> = Vec::with_capacity(8);
        let mut order: Vec<(f64, usize)> = Vec::with_capacity(near.len());
        for o in 0..8 {
            let c = origin + DVec3::new((o & 1) as f64, ((o >> 1) & 1) as f64, (o >> 2) as f64) * 4.0 + DVec3::splat(2.0);
            order.clear();
            order.extend(near.iter().enumerate().map(|(k, t)| (magnitude(t, c, OCTANT_RADIUS), k)));
            order.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut far = 0.0;
            let mut split = order.len();
            for (j, &(m, _)) in order.iter().enumerate() {
                if far + m > OCTANT_FAR * four_pi {
                    split = j;
                    break;
                }
                far += m;
            }
            let mut list: Vec<usize> = order[split..].iter().map(|&(_, k)| k).collect();
            list.sort_unstable();
            counts[8] += list.len() as u64;
            octants.push((far, list));
        }
        let all: Vec<usize> = (0..near.len()).collect();
        for (n, s) in inside.iter_mut().enumerate() {
            let p = centre(n);
            let (x, y, z) = (n & 7, (n >> 3) & 7, n >> 6);
            let (far, list) = &octants[(x >> 2) | ((y >> 2) << 1) | ((z >> 2) << 2)];
            // Magnitude bounds first.
            let b = (far + list.iter().map(|&k| magnitude(&near[k], p, 0.0)).sum::<f64>()) / four_pi;
            if let Some(v) = decide(flo - b * (1.0 + 1e-12), fhi + b * (1.0 + 1e-12), n) {
                *s = v;
                counts[4] += 1;
                continue;
            }
            counts[5] += 1;
            // The octant's list summed, its other near triangles bounded.
            let sum = |ks: &[usize]| {
                solid_angle_sum(p, ks.iter().map(|&k| &near[k].0)).unwrap_or_else(|| {
                    ks.iter().map(|&k| near[k].0).map(|t| solid_angle(p, t[0], t[1], t[2])).sum::<f64>()
                }) / four_pi
            };
            let e = sum(list);
            let (f, m) = (far / four_pi * (1.0 + 1e-12), 1e-12 * (1.0 + e.abs()));
            if let Some(v) = decide(flo + e - f - m, fhi + e + f + m, n) {
                *s = v;
                continue;
            }
            // All near triangles summed.
            counts[9] += 1;
            let e = sum(&all);
            let m = 1e-12 * (1.0 + e.abs());
            *s = match decide(flo + e - m, fhi + e + m, n) {
                Some(v) => v,
                None => self.inside_with(w[n], p, &mut counts),
            };
        }
        add_counts(&counts);
        inside
    }
}

/// Voxel-space centre of block `bc`.
fn block_centre(bc: IVec3) -> DVec3 {
    (bc << BLOG2 as i32).as_dvec3() + DVec3::splat(4.0)
}

/// The closed surface's integer winding number at every voxel of a block: carried along a
/// spanning tree of the block (predecessor in x, else y, else z) by the crossings of the unit
/// segments (`crossing(n, axis)` from voxel `n` forwards), evaluated (`winding_at`) once per
/// group of voxels joined by decidable steps, at its voxel farthest from the surface. A step
/// between voxels whose distances add up to more than one voxel crosses nothing, unless
/// `test_all` (distances that do not cover every triangle).
fn carried_windings(
    dist: &[f64; BVOX],
    test_all: bool,
    winding_at: impl Fn(usize) -> i32,
    crossing: impl Fn(usize, usize) -> Crossing,
) -> [i32; BVOX] {
    let tree = CarryTree::new(dist, test_all, crossing);
    let base: Vec<i32> = tree.probe.iter().map(|&n| winding_at(n) - tree.off[n]).collect();
    std::array::from_fn(|n| base[tree.anchor[n] as usize] + tree.off[n])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes::box_mesh_subdivided;
    use super::super::bvh::solid_angle;

    fn without(mut m: TriMesh, drop: impl Fn(usize) -> bool) -> TriMesh {
        m.triangles = m.triangles.iter().enumerate().filter(|(i, _)| !drop(*i)).map(|(_, t)| *t).collect();
        m
    }

    #[test]
    fn patches_close_every_hole() {
        let b = box_mesh_subdivided(DVec3::splat(-0.5), DVec3::splat(0.5), 20);
        // An open top (one loop of 80 edges) and scattered single-triangle holes.
        let top = |m: &TriMesh, t: usize| m.triangle(t).iter().all(|p| p.z > 0.5 - 1e-12);
        let open = without(b.clone(), |t| top(&b, t) || t % 37 == 5);
        let loops = open.boundary_edge_count();
        assert!(loops > 200, "{loops}");
        let patch = hole_patches(&open);
        let mut closed = open.clone();
        closed.triangles.extend(patch.triangles.iter().copied());
        closed.positions = patch.positions.clone();
        assert_eq!(closed.boundary_edge_count(), 0);
        // Well-shaped: no patch triangle much longer than the open top's edges (1/20), except
        // those of the few innermost rings.
        let long = (0..patch.face_count())
            .filter(|&t| {
                let [a, b, c] = patch.triangle(t);
                (a - b).length().max((b - c).length()).max((c - a).length()) > 0.3
            })
            .count();
        assert!(long < 40, "{long} long patch triangles of {}", patch.face_count());
        assert!(hole_patches(&b).triangles.is_empty());
    }

    /// A deterministic stream of numbers in [0, 1) (splitmix64).
    fn uniform(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = *seed;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// The cone patch `close_loop` builds for the loop through `corners`.
    fn cone(corners: &[DVec3]) -> Vec<[DVec3; 3]> {
        let mut positions = corners.to_vec();
        let mut triangles = Vec::new();
        close_loop(&mut positions, &mut triangles, (0..corners.len() as u32).collect());
        triangles.iter().map(|t| t.map(|i| positions[i as usize])).collect()
    }

    fn omega(p: DVec3, tris: &[[DVec3; 3]]) -> f64 {
        tris.iter().map(|t| solid_angle(p, t[0], t[1], t[2])).sum()
    }

    #[test]
    fn planar_fans_have_the_cone_patches_solid_angle() {
        let mut seed = 7u64;
        let mut r = move || uniform(&mut seed);
        let mut loops: Vec<Vec<DVec3>> = Vec::new();
        // Rectangles in each coordinate plane with 1..40 exactly collinear corners per side
        // (an open room's rim), both orientations; random convex polygons.
        for case in 0..24 {
            let (axis, n) = (case % 3, 1 + (case * 7) % 40);
            let (c, w, h) = (r() * 3.0 - 1.5, 0.5 + r(), 0.3 + r());
            let (x0, y0) = (r() - 0.5, r() - 0.5);
            let mut q = Vec::new();
            for side in 0..4 {
                for k in 0..n {
                    let t = k as f64 / n as f64;
                    let (x, y) = match side {
                        0 => (x0 + w * t, y0),
                        1 => (x0 + w, y0 + h * t),
                        2 => (x0 + w * (1.0 - t), y0 + h),
                        _ => (x0, y0 + h * (1.0 - t)),
                    };
                    let mut p = DVec3::ZERO;
                    (p[axis], p[(axis + 1) % 3], p[(axis + 2) % 3]) = (c, x, y);
                    q.push(p);
                }
            }
            if case % 2 == 1 {
                q.reverse();
            }
            loops.push(q);
        }
        for case in 0..24 {
            let m = 3 + case * 5;
            let mut angles: Vec<f64> = (0..m).map(|_| r() * std::f64::consts::TAU).collect();
            angles.sort_by(f64::total_cmp);
            let (ax, ay) = (0.4 + r(), 0.4 + r());
            let q: Vec<DVec3> = angles.iter().map(|&a| DVec3::new(ax * a.cos(), 0.7, ay * a.sin())).collect();
            loops.push(q);
        }
        let mut points = 0;
        for q in &loops {
            let fan = planar_fan(q).expect("a convex loop in a coordinate plane has a fan");
            let cone = cone(q);
            let axis = flat_axis(q.iter().copied()).unwrap();
            let lo = q.iter().fold(DVec3::splat(f64::INFINITY), |a, p| a.min(*p));
            let hi = q.iter().fold(DVec3::splat(f64::NEG_INFINITY), |a, p| a.max(*p));
            let mut check = |p: DVec3, in_plane: bool| {
                let (mut f, c) = (omega(p, &fan), omega(p, &cone));
                // In the plane inside the polygon the solid angle is ±2π, the limit from either
                // side (the sign of a zero triple product decides): the two may differ by 4π.
                if in_plane && (f - c).abs() > 6.0 {
                    f -= (f - c).signum() * 4.0 * std::f64::consts::PI;
                }
                // Rounding of a solid angle grows as 1/distance to the triangle's edges, here
                // the loop's (ε · size / distance): the tolerance is 1e-12 plus that.
                let edge = (0..q.len())
                    .map(|j| {
                        let (a, b) = (q[j], q[(j + 1) % q.len()]);
                        let t = ((p - a).dot(b - a) / (b - a).length_squared()).clamp(0.0, 1.0);
                        (p - (a + (b - a) * t)).length()
                    })
                    .fold(f64::INFINITY, f64::min);
                let tol = 1e-12 + 1e-14 * q.len() as f64 / edge;
                assert!((f - c).abs() < tol, "at {p}: fan {f}, cone {c}, loop of {}, {edge} from its edges", q.len());
                points += 1;
            };
            for k in 0..200 {
                let s = DVec3::new(r(), r(), r());
                let mut p = lo - DVec3::splat(0.5) + (hi - lo + DVec3::ONE) * s;
                match k % 4 {
                    // In the plane (inside or outside the polygon).
                    0 => p[axis] = q[0][axis],
                    // Near an edge, just off the plane.
                    1 => {
                        let j = k % q.len();
                        let t = r();
                        p = q[j] * (1.0 - t) + q[(j + 1) % q.len()] * t;
                        p[axis] += (r() - 0.5) * 1e-6;
                        p[(axis + 1) % 3] += (r() - 0.5) * 1e-6;
                    }
                    _ => {}
                }
                check(p, k % 4 == 0);
            }
        }
        assert!(points >= 9000);
        // No fan off a coordinate plane, for a non-convex or a doubled loop.
        let sq = |x: f64, y: f64| DVec3::new(x, y, 0.25);
        assert!(planar_fan(&[sq(0.0, 0.0), sq(1.0, 0.0), sq(1.0, 1.0), DVec3::new(0.0, 1.0, 0.2500001)]).is_none());
        let l_shape = [sq(0.0, 0.0), sq(2.0, 0.0), sq(2.0, 1.0), sq(1.0, 1.0), sq(1.0, 2.0), sq(0.0, 2.0)];
        assert!(planar_fan(&l_shape).is_none());
        // A pentagon gone round twice.
        let twice: Vec<DVec3> = (0..10).map(|k| sq((k as f64 * 1.2566).cos(), (k as f64 * 1.2566).sin())).collect();
        assert!(planar_fan(&twice).is_none());
        // The rim of a subdivided rectangle merges to its four corners: two triangles.
        assert_eq!(planar_fan(&loops[1]).unwrap().len(), 2);
    }
}

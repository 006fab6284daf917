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

use super::bvh::{Bvh, solid_angle};
use super::scatter::{Bins, Crossing};
use super::{BLOCK_RADIUS, BLOG2, BVOX, block_voxel, far_groups};
use crate::geom::Box3i;
use crate::mesh::TriMesh;
use glam::{DVec3, IVec3};
use rayon::prelude::*;

/// Loops this short are closed by a fan from their centroid.
const FAN_LOOP: usize = 6;
/// Width (winding-number units) below which a block's far patch clusters are bounded as one
/// interval; the leaves still wider are summed per voxel.
const SPLIT_WIDTH: f64 = 0.1;
/// Cluster refinements tried on a block before it is decided voxel by voxel.
const SPLIT_BUDGET: usize = 1000;
/// Cluster refinements tried for one interval over a whole block.
const BALL_BUDGET: usize = 48;
/// Cluster refinements tried at a voxel before the exact sum over all patch triangles.
const POINT_BUDGET: usize = 96;

/// Triangles (world units, as the mesh) whose boundary is the reverse of `mesh`'s boundary
/// edges, so that `mesh` plus them has no boundary edge. Empty for closed meshes.
pub fn hole_patches(mesh: &TriMesh) -> TriMesh {
    let nv = mesh.positions.len();
    // Directed boundary edges as the mesh uses them (multiplicity |k|).
    let mut out: Vec<Vec<u32>> = vec![Vec::new(); nv];
    for (a, b, k) in mesh.boundary_edges() {
        let (from, to) = if k > 0 { (a, b) } else { (b, a) };
        for _ in 0..k.unsigned_abs() {
            out[from as usize].push(to);
        }
    }
    let mut positions = mesh.positions.clone();
    let mut triangles: Vec<[u32; 3]> = Vec::new();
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
            close_loop(&mut positions, &mut triangles, ring);
        }
    }
    TriMesh { positions, triangles }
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
        let g = ring.iter().map(|&i| p(i, positions)).sum::<DVec3>() / n as f64;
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
            positions.push(u);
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
    /// BVH of the patches alone.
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
    /// (voxel space), for half band `band` (> 1 voxel) over the block box `blocks`.
    pub(crate) fn new(tris: &[[DVec3; 3]], patch: Vec<[DVec3; 3]>, band: f64, blocks: Box3i) -> OpenSigns {
        let mut all = tris.to_vec();
        all.extend(patch.iter().copied());
        let bins = Bins::new(&all, band, blocks);
        let closed = Bvh::new(all);
        let (label, seeds) = far_groups(&bins, blocks);
        let group_w = seeds
            .par_iter()
            .map(|&bc| closed.winding_number(block_centre(bc)).round() as i32)
            .collect();
        OpenSigns { bins, first_patch: tris.len() as u32, closed, patch: Bvh::new(patch), blocks, label, group_w }
    }

    /// Exact inside test at `p` given the closed surface's integer winding number `w` there.
    fn inside_with(&self, w: i32, p: DVec3) -> bool {
        let w = w as f64;
        if let Some((lo, hi)) = self.patch.winding_bounds(p, 0.0, &[w - 0.5], POINT_BUDGET) {
            if w - hi > 0.5 {
                return true;
            }
            if w - lo < 0.5 {
                return false;
            }
        }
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
        self.inside_with(w, c)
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
        // One interval for the whole block when it tells every `W − 1/2` apart.
        let mut ts: Vec<f64> = Vec::with_capacity(2);
        for &k in w.iter() {
            let t = k as f64 - 0.5;
            if !ts.contains(&t) {
                ts.push(t);
            }
        }
        if let Some((lo, hi)) = self.patch.winding_bounds(block_centre(bc), BLOCK_RADIUS, &ts, BALL_BUDGET) {
            for (n, s) in inside.iter_mut().enumerate() {
                *s = decide(lo, hi, n).unwrap_or_else(|| self.inside_with(w[n], centre(n)));
            }
            return inside;
        }
        let mut near = Vec::new();
        let split = self.patch.winding_split(block_centre(bc), BLOCK_RADIUS, SPLIT_WIDTH, SPLIT_BUDGET, &mut near);
        let Some((flo, fhi)) = split else {
            for (n, s) in inside.iter_mut().enumerate() {
                *s = self.inside_with(w[n], centre(n));
            }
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
        let four_pi = 4.0 * std::f64::consts::PI;
        for (n, s) in inside.iter_mut().enumerate() {
            let p = centre(n);
            // Magnitude bounds of the near triangles first (|Ω| ≤ area / distance², ≤ 2π).
            let b: f64 = near
                .iter()
                .map(|(_, g, r, a)| {
                    let d = (p - *g).length() - r;
                    if d > 0.0 { (a / (d * d)).min(2.0 * std::f64::consts::PI) } else { 2.0 * std::f64::consts::PI }
                })
                .sum::<f64>()
                / four_pi;
            if let Some(v) = decide(flo - b * (1.0 + 1e-12), fhi + b * (1.0 + 1e-12), n) {
                *s = v;
                continue;
            }
            let e: f64 = near.iter().map(|(t, ..)| solid_angle(p, t[0], t[1], t[2])).sum::<f64>() / four_pi;
            let m = 1e-12 * (1.0 + e.abs());
            *s = match decide(flo + e - m, fhi + e + m, n) {
                Some(v) => v,
                None => self.inside_with(w[n], p),
            };
        }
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
    let mut anchor = [0u16; BVOX];
    let mut off = [0i32; BVOX];
    let mut probe: Vec<usize> = Vec::with_capacity(1);
    for n in 0..BVOX {
        let (x, y, z) = (n & 7, (n >> 3) & 7, n >> 6);
        let parent = if x > 0 {
            Some((n - 1, 0))
        } else if y > 0 {
            Some((n - 8, 1))
        } else if z > 0 {
            Some((n - 64, 2))
        } else {
            None
        };
        let step = parent.and_then(|(p, axis)| {
            if !test_all && dist[p] + dist[n] > 1.0 + 1e-9 {
                return Some((p, 0));
            }
            match crossing(p, axis) {
                Crossing::Step(k) => Some((p, k)),
                Crossing::Unsure => None,
            }
        });
        match step {
            Some((p, k)) => {
                anchor[n] = anchor[p];
                off[n] = off[p] + k;
                let a = anchor[n] as usize;
                if dist[n] > dist[probe[a]] {
                    probe[a] = n;
                }
            }
            None => {
                anchor[n] = probe.len() as u16;
                off[n] = 0;
                probe.push(n);
            }
        }
    }
    let base: Vec<i32> = probe.iter().map(|&n| winding_at(n) - off[n]).collect();
    let mut w = [0i32; BVOX];
    for n in 0..BVOX {
        w[n] = base[anchor[n] as usize] + off[n];
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes::box_mesh_subdivided;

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
}

//! Triangle BVH in voxel space: exact nearest-triangle queries and the fast (hierarchical)
//! generalized winding number of Barill et al. 2018 (first-order dipole far field).

use glam::DVec3;

/// Leaf size of the BVH (triangles per leaf at most).
const LEAF: usize = 4;
/// Far-field acceptance: a cluster is approximated when the query is farther than `BETA × radius`.
const BETA: f64 = 2.0;

pub use crate::geom::closest_point_on_triangle;

/// Signed solid angle (steradians) of triangle `abc` seen from `p`; positive when `p` is on the
/// side opposite to the right-hand normal (van Oosterom & Strackee 1983).
#[inline]
pub fn solid_angle(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> f64 {
    let (a, b, c) = (a - p, b - p, c - p);
    let (la, lb, lc) = (a.length(), b.length(), c.length());
    let num = a.dot(b.cross(c));
    let den = la * lb * lc + a.dot(b) * lc + a.dot(c) * lb + b.dot(c) * la;
    2.0 * num.atan2(den)
}

/// Sum (steradians) of the signed solid angles of `tris` seen from `p`, as `solid_angle` summed
/// but with one `atan2` in all: each half angle is the argument of `den + i·num` (van Oosterom
/// & Strackee), so their sum is the argument of the product (kept near unit size) plus the
/// whole turns counted as the product goes round. `None` when `p` lies in a triangle's plane
/// inside it, or a factor or the product comes near the branch cut at ±π, where a turn could
/// be miscounted: the caller then sums `solid_angle` one by one.
pub fn solid_angle_sum<'a>(p: DVec3, tris: impl Iterator<Item = &'a [DVec3; 3]>) -> Option<f64> {
    let (mut re, mut im) = (1.0f64, 0.0f64);
    let mut turns = 0i32;
    for t in tris {
        let (a, b, c) = (t[0] - p, t[1] - p, t[2] - p);
        let (la, lb, lc) = (a.length(), b.length(), c.length());
        let num = a.dot(b.cross(c));
        let den = la * lb * lc + a.dot(b) * lc + a.dot(c) * lb + b.dot(c) * la;
        if num == 0.0 {
            if den > 0.0 {
                continue; // in the plane, outside the triangle: no solid angle
            }
            return None;
        }
        // The product's argument is in [0, π) (upper) or (−π, 0); the factor's likewise.
        let (z_up, u_up) = (im > 0.0 || (im == 0.0 && re > 0.0), num > 0.0);
        let (r, i) = (re * den - im * num, re * num + im * den);
        if i == 0.0 || (r < 0.0 && i.abs() <= 1e-8 * r.abs()) || !(r.is_finite() && i.is_finite()) {
            return None;
        }
        // Two upper (lower) arguments sum to [0, 2π) ((−2π, 0)); a lower (upper) result went
        // round once; mixed arguments sum to (−π, π), away from the cut.
        if z_up && u_up && i < 0.0 {
            turns += 1;
        } else if !z_up && !u_up && i > 0.0 {
            turns -= 1;
        }
        let s = r.abs().max(i.abs());
        if s <= 1e-200 {
            return None;
        }
        (re, im) = (r / s, i / s);
    }
    Some(2.0 * (im.atan2(re) + 2.0 * std::f64::consts::PI * turns as f64))
}

#[derive(Clone, Debug)]
struct Node {
    lo: DVec3,
    hi: DVec3,
    /// Leaf: first triangle; interior: left child (right child is `right`).
    start: u32,
    /// Leaf: number of triangles; 0 for interior nodes.
    count: u32,
    right: u32,
    /// Sum of area vectors (½ (b−a)×(c−a)) of the node's triangles.
    area: DVec3,
    /// Area-weighted centroid of the node's triangles.
    centre: DVec3,
    /// Radius of a ball around `centre` holding all of the node's triangles.
    radius: f64,
    /// Sum of the triangles' (unsigned) areas.
    abs_area: f64,
    /// Number of triangles below the node.
    tris: u32,
}

/// Bounding volume hierarchy over triangles (coordinates in any consistent space).
#[derive(Clone, Debug)]
pub struct Bvh {
    nodes: Vec<Node>,
    tris: Vec<[DVec3; 3]>,
    ids: Vec<u32>,
}

#[inline]
fn box_dist2(p: DVec3, lo: DVec3, hi: DVec3) -> f64 {
    let d = (lo - p).max(p - hi).max(DVec3::ZERO);
    d.length_squared()
}

impl Bvh {
    /// Build over `tris` (median split on the longest axis of the centroid bounds).
    pub fn new(tris: Vec<[DVec3; 3]>) -> Self {
        let mut ids: Vec<u32> = (0..tris.len() as u32).collect();
        let cents: Vec<DVec3> = tris.iter().map(|t| (t[0] + t[1] + t[2]) / 3.0).collect();
        let mut nodes = Vec::with_capacity(2 * tris.len() / LEAF + 1);
        if !tris.is_empty() {
            build(&tris, &cents, &mut ids, 0, &mut nodes);
        }
        let tris_sorted = ids.iter().map(|&i| tris[i as usize]).collect();
        Bvh {
            nodes,
            tris: tris_sorted,
            ids,
        }
    }

    /// Number of triangles.
    pub fn len(&self) -> usize {
        self.tris.len()
    }

    /// True without triangles.
    pub fn is_empty(&self) -> bool {
        self.tris.is_empty()
    }

    /// Nearest triangle to `p` strictly closer than `sqrt(max_d2)`: (squared distance, triangle id).
    /// `hint` (a triangle id likely to be close) only speeds the search up.
    pub fn nearest(&self, p: DVec3, max_d2: f64, hint: Option<u32>) -> Option<(f64, u32)> {
        if self.nodes.is_empty() {
            return None;
        }
        let mut best = max_d2;
        let mut best_id: Option<u32> = None;
        if let Some(h) = hint {
            let t = &self.tris[h as usize];
            let d2 = (p - closest_point_on_triangle(p, t[0], t[1], t[2])).length_squared();
            if d2 < best {
                best = d2;
                best_id = Some(h);
            }
        }
        let mut stack: [u32; 64] = [0; 64];
        let mut sp = 0usize;
        if box_dist2(p, self.nodes[0].lo, self.nodes[0].hi) < best {
            stack[0] = 0;
            sp = 1;
        }
        while sp > 0 {
            sp -= 1;
            let n = &self.nodes[stack[sp] as usize];
            if box_dist2(p, n.lo, n.hi) >= best {
                continue;
            }
            if n.count > 0 {
                for k in n.start..n.start + n.count {
                    let t = &self.tris[k as usize];
                    let d2 = (p - closest_point_on_triangle(p, t[0], t[1], t[2])).length_squared();
                    if d2 < best {
                        best = d2;
                        best_id = Some(k);
                    }
                }
                continue;
            }
            let (l, r) = (n.start as usize, n.right as usize);
            let dl = box_dist2(p, self.nodes[l].lo, self.nodes[l].hi);
            let dr = box_dist2(p, self.nodes[r].lo, self.nodes[r].hi);
            // Push the farther child first so that the nearer one is visited first.
            let (first, df, second, ds) = if dl <= dr {
                (l, dl, r, dr)
            } else {
                (r, dr, l, dl)
            };
            if ds < best {
                stack[sp] = second as u32;
                sp += 1;
            }
            if df < best {
                stack[sp] = first as u32;
                sp += 1;
            }
        }
        best_id.map(|k| (best, k))
    }

    /// Nearest ray parameter `t ∈ [t_min, t_max]` where the ray `origin + t·dir` crosses a
    /// triangle (either side; Möller–Trumbore, edges inclusive), if any.
    pub fn ray_hit(&self, origin: DVec3, dir: DVec3, t_min: f64, t_max: f64) -> Option<f64> {
        if self.nodes.is_empty() || t_min.is_nan() || t_max.is_nan() || t_min > t_max {
            return None;
        }
        let inv = dir.recip();
        let slab = |lo: DVec3, hi: DVec3, best: f64| -> bool {
            let a = (lo - origin) * inv;
            let b = (hi - origin) * inv;
            // NaN (0 · ∞ on a slab plane) counts as inside: min/max ignore it.
            let near = a.min(b).max_element().max(t_min);
            let far = a.max(b).min_element().min(best);
            near <= far
        };
        let mut best = t_max;
        let mut found = false;
        let mut stack: [u32; 64] = [0; 64];
        let mut sp = 0usize;
        if slab(self.nodes[0].lo, self.nodes[0].hi, best) {
            stack[0] = 0;
            sp = 1;
        }
        while sp > 0 {
            sp -= 1;
            let n = &self.nodes[stack[sp] as usize];
            if !slab(n.lo, n.hi, best) {
                continue;
            }
            if n.count > 0 {
                for k in n.start..n.start + n.count {
                    let [a, b, c] = self.tris[k as usize];
                    let (e1, e2) = (b - a, c - a);
                    let p = dir.cross(e2);
                    let det = e1.dot(p);
                    if det == 0.0 || !det.is_finite() {
                        continue;
                    }
                    let s = origin - a;
                    let u = s.dot(p) / det;
                    if !(0.0..=1.0).contains(&u) {
                        continue;
                    }
                    let q = s.cross(e1);
                    let v = dir.dot(q) / det;
                    if !(v >= 0.0 && u + v <= 1.0) {
                        continue;
                    }
                    let t = e2.dot(q) / det;
                    if t >= t_min && t <= best {
                        best = t;
                        found = true;
                    }
                }
                continue;
            }
            if sp + 2 <= stack.len() {
                stack[sp] = n.start;
                stack[sp + 1] = n.right;
                sp += 2;
            }
        }
        found.then_some(best)
    }

    /// Original index (in the list given to `new`) of BVH triangle `k` returned by `nearest`.
    pub fn original_id(&self, k: u32) -> u32 {
        self.ids[k as usize]
    }

    /// Generalized winding number at `p`: 1 inside a closed outward-oriented surface, 0 outside,
    /// fractional near holes; exact near `p`, dipole-approximated for far clusters.
    pub fn winding_number(&self, p: DVec3) -> f64 {
        if self.nodes.is_empty() {
            return 0.0;
        }
        let mut sum = 0.0;
        let mut stack: [u32; 64] = [0; 64];
        let mut sp = 1usize;
        while sp > 0 {
            sp -= 1;
            let n = &self.nodes[stack[sp] as usize];
            let d = n.centre - p;
            let dist2 = d.length_squared();
            if dist2 > (BETA * n.radius) * (BETA * n.radius) {
                sum += d.dot(n.area) / (dist2 * dist2.sqrt());
                continue;
            }
            if n.count > 0 {
                for k in n.start..n.start + n.count {
                    let t = &self.tris[k as usize];
                    sum += solid_angle(p, t[0], t[1], t[2]);
                }
                continue;
            }
            stack[sp] = n.start;
            stack[sp + 1] = n.right;
            sp += 2;
        }
        sum / (4.0 * std::f64::consts::PI)
    }
}

impl Bvh {
    /// Exact generalized winding number at `p`: the solid angles of all triangles, summed.
    pub fn winding_number_exact(&self, p: DVec3) -> f64 {
        let sum = solid_angle_sum(p, self.tris.iter())
            .unwrap_or_else(|| self.tris.iter().map(|t| solid_angle(p, t[0], t[1], t[2])).sum::<f64>());
        sum / (4.0 * std::f64::consts::PI)
    }

    /// An interval `(lo, hi)` holding the generalized winding number at every point of the ball
    /// `|x − c| ≤ rho` that lies on no triangle, refined (widest cluster first) only until no
    /// value of `thresholds` lies in it; `None` when `budget` refinements do not suffice or the
    /// ball comes too near a leaf (for a point, `rho = 0`, leaves are summed exactly).
    ///
    /// A cluster of triangles (area vector `A`, unsigned area `a`, within `R` of its centre
    /// `c_n`) whose nearest point is `D = |c_n − c| − R − rho > 0` away from the ball contributes
    /// at most `a / D²` in magnitude (4π units), and within `2 a (R + rho) / D³` of its dipole
    /// term `(c_n − c)·A / |c_n − c|³` at `c` (the kernel `z / |z|³` has a Jacobian of norm
    /// `2 / |z|³`); a cluster that meets the ball is bounded by 2π per triangle.
    pub fn winding_bounds(&self, c: DVec3, rho: f64, thresholds: &[f64], budget: usize) -> Option<(f64, f64)> {
        if self.nodes.is_empty() {
            return Some((0.0, 0.0));
        }
        let four_pi = 4.0 * std::f64::consts::PI;
        let bound = |k: u32| self.cluster_bound(k, c, rho);
        // Clusters still open, widest first: (width, node, lo, hi); the interval is their sum
        // plus the exact solid angles of the leaves summed so far.
        let mut heap: std::collections::BinaryHeap<Open> = std::collections::BinaryHeap::with_capacity(64);
        let (l0, h0) = bound(0);
        heap.push(Open(h0 - l0, 0, l0, h0));
        // Running sums over the heap (refreshed before a decision: they drift by rounding).
        let (mut lo, mut hi, mut exact) = (l0, h0, 0.0f64);
        let mut steps = 0usize;
        let interval = |lo: f64, hi: f64, exact: f64, open: usize| {
            let margin = 1e-12 * (hi.abs() + lo.abs() + exact.abs()) + 1e-12 * open as f64;
            ((lo + exact) / four_pi - margin, (hi + exact) / four_pi + margin)
        };
        loop {
            let (l, h) = interval(lo, hi, exact, heap.len());
            if !thresholds.iter().any(|&t| t >= l && t <= h) {
                (lo, hi) = heap.iter().fold((0.0, 0.0), |(l, h), x| (l + x.2, h + x.3));
                let (l, h) = interval(lo, hi, exact, heap.len());
                if !thresholds.iter().any(|&t| t >= l && t <= h) {
                    return Some((l, h));
                }
            }
            steps += 1;
            let top = match heap.peek() {
                Some(x) if x.0 > 0.0 && steps <= budget => *x,
                _ => return None,
            };
            let n = &self.nodes[top.1 as usize];
            if n.count > 0 && rho > 0.0 {
                return None; // a leaf near the ball: no tighter bound
            }
            heap.pop();
            lo -= top.2;
            hi -= top.3;
            if n.count > 0 {
                // A leaf, for a point: its exact solid angles.
                for t in n.start..n.start + n.count {
                    let t = &self.tris[t as usize];
                    exact += solid_angle(c, t[0], t[1], t[2]);
                }
                continue;
            }
            for child in [n.start, n.right] {
                let (cl, ch) = bound(child);
                lo += cl;
                hi += ch;
                heap.push(Open(ch - cl, child, cl, ch));
            }
        }
    }
}

impl Bvh {
    /// The winding number over the ball `|x − c| ≤ rho` split into a far part, bounded by an
    /// interval `(lo, hi)` of width below `tau` (the cluster bounds of `winding_bounds`), and the
    /// triangles of the leaves left near the ball (`near`, indices for `triangle`), whose solid
    /// angles the caller sums itself; `None` when `budget` refinements do not get there.
    pub fn winding_split(&self, c: DVec3, rho: f64, tau: f64, budget: usize, near: &mut Vec<u32>) -> Option<(f64, f64)> {
        near.clear();
        if self.nodes.is_empty() {
            return Some((0.0, 0.0));
        }
        let four_pi = 4.0 * std::f64::consts::PI;
        let mut heap: std::collections::BinaryHeap<Open> = std::collections::BinaryHeap::with_capacity(64);
        let (l0, h0) = self.cluster_bound(0, c, rho);
        heap.push(Open(h0 - l0, 0, l0, h0));
        let mut width = h0 - l0;
        for _ in 0..budget {
            if width < tau * four_pi {
                let (lo, hi) = heap.iter().fold((0.0, 0.0), |(l, h), x| (l + x.2, h + x.3));
                let margin = 1e-12 * (hi.abs() + lo.abs()) + 1e-12 * heap.len() as f64;
                if hi - lo < tau * four_pi {
                    return Some((lo / four_pi - margin, hi / four_pi + margin));
                }
                width = hi - lo;
            }
            let Some(top) = heap.pop() else { return Some((0.0, 0.0)) };
            width -= top.0;
            let n = &self.nodes[top.1 as usize];
            if n.count > 0 {
                near.extend(n.start..n.start + n.count);
                continue;
            }
            for child in [n.start, n.right] {
                let (cl, ch) = self.cluster_bound(child, c, rho);
                width += ch - cl;
                heap.push(Open(ch - cl, child, cl, ch));
            }
        }
        None
    }

    /// Corners of triangle `k` (an index from `winding_split`).
    pub fn triangle(&self, k: u32) -> &[DVec3; 3] {
        &self.tris[k as usize]
    }

    /// Bounds (4π units) of node `k`'s solid angle over the ball `|x − c| ≤ rho` (see
    /// `winding_bounds`).
    fn cluster_bound(&self, k: u32, c: DVec3, rho: f64) -> (f64, f64) {
        let n = &self.nodes[k as usize];
        let d = n.centre - c;
        let r = d.length();
        let reach = n.radius + rho;
        let gap = r - reach;
        let cap = 2.0 * std::f64::consts::PI * n.tris as f64;
        if gap > 0.0 {
            let m = (n.abs_area / (gap * gap)).min(cap);
            let v = d.dot(n.area) / (r * r * r);
            let e = 2.0 * n.abs_area * reach / (gap * gap * gap);
            ((v - e).max(-m), (v + e).min(m))
        } else {
            (-cap, cap)
        }
    }
}

/// An open cluster of `Bvh::winding_bounds`: (width, node, lo, hi), ordered by width.
#[derive(Clone, Copy)]
struct Open(f64, u32, f64, f64);

impl PartialEq for Open {
    fn eq(&self, o: &Self) -> bool {
        self.0.total_cmp(&o.0).is_eq()
    }
}
impl Eq for Open {}
impl PartialOrd for Open {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Open {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&o.0)
    }
}

/// Build the subtree over `ids` (whose first element is triangle slot `offset`); returns its node index.
fn build(
    tris: &[[DVec3; 3]],
    cents: &[DVec3],
    ids: &mut [u32],
    offset: usize,
    nodes: &mut Vec<Node>,
) -> u32 {
    let mut lo = DVec3::splat(f64::INFINITY);
    let mut hi = DVec3::splat(f64::NEG_INFINITY);
    let mut clo = lo;
    let mut chi = hi;
    let mut area = DVec3::ZERO;
    let mut wsum = 0.0;
    let mut abs_area = 0.0;
    let mut csum = DVec3::ZERO;
    for &i in ids.iter() {
        let t = &tris[i as usize];
        for v in t {
            lo = lo.min(*v);
            hi = hi.max(*v);
        }
        let c = cents[i as usize];
        clo = clo.min(c);
        chi = chi.max(c);
        let av = 0.5 * (t[1] - t[0]).cross(t[2] - t[0]);
        let a = av.length();
        area += av;
        abs_area += a;
        wsum += a;
        csum += c * a;
    }
    let centre = if wsum > 0.0 {
        csum / wsum
    } else {
        (lo + hi) * 0.5
    };
    // Farthest bounding-box corner from the centre bounds the distance to any triangle point.
    let radius = (centre - lo).abs().max((hi - centre).abs()).length();
    let me = nodes.len();
    nodes.push(Node {
        lo,
        hi,
        start: offset as u32,
        count: ids.len() as u32,
        right: 0,
        area,
        centre,
        radius,
        abs_area,
        tris: ids.len() as u32,
    });
    if ids.len() <= LEAF {
        return me as u32;
    }
    let ext = chi - clo;
    let axis = if ext.x >= ext.y && ext.x >= ext.z {
        0
    } else if ext.y >= ext.z {
        1
    } else {
        2
    };
    let mid = ids.len() / 2;
    ids.select_nth_unstable_by(mid, |&a, &b| {
        cents[a as usize][axis].total_cmp(&cents[b as usize][axis])
    });
    let (l, r) = ids.split_at_mut(mid);
    let li = build(tris, cents, l, offset, nodes);
    let ri = build(tris, cents, r, offset + mid, nodes);
    nodes[me].start = li;
    nodes[me].count = 0;
    nodes[me].right = ri;
    me as u32
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic stream of numbers in [0, 1) (splitmix64).
    fn uniform(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = *seed;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn one_atan2_sum_equals_the_sum_of_solid_angles() {
        let mut seed = 15u64;
        let mut r = || 4.0 * uniform(&mut seed) - 2.0;
        let (mut summed, mut refused) = (0, 0);
        for case in 0..2000 {
            // Up to 400 triangles: random ones, and fans around the query point (several turns).
            let n = 1 + case % 400;
            let p = DVec3::new(r(), r(), r());
            let tris: Vec<[DVec3; 3]> = (0..n)
                .map(|k| {
                    if case % 3 == 0 {
                        // Fan of a closed cone around p: its solid angles add up to ±4π per
                        // sweep, so the product goes round many times.
                        let a = k as f64 * 0.7;
                        let q = |a: f64| p + DVec3::new(a.cos(), a.sin(), 0.3);
                        [p + DVec3::new(0.0, 0.0, -1.0), q(a), q(a + 0.7)]
                    } else {
                        [DVec3::new(r(), r(), r()), DVec3::new(r(), r(), r()), DVec3::new(r(), r(), r())]
                    }
                })
                .collect();
            let plain: f64 = tris.iter().map(|t| solid_angle(p, t[0], t[1], t[2])).sum();
            match solid_angle_sum(p, tris.iter()) {
                Some(s) => {
                    assert!((s - plain).abs() < 1e-11 * (1.0 + n as f64), "case {case}: {s} vs {plain}");
                    summed += 1;
                }
                None => refused += 1,
            }
        }
        assert!(summed > 1900, "{summed} summed, {refused} refused");
        // A point in a triangle's plane, inside it, is left to the plain sum; outside it adds 0.
        let t = [DVec3::ZERO, DVec3::X, DVec3::Y];
        assert_eq!(solid_angle_sum(DVec3::new(0.25, 0.25, 0.0), [t].iter()), None);
        assert_eq!(solid_angle_sum(DVec3::new(2.0, 2.0, 0.0), [t].iter()), Some(0.0));
    }
}

//! Sweep-line triangulation of a weakly simple polygon in O(n log n): monotone decomposition
//! (de Berg et al., *Computational Geometry*, ch. 3) followed by the linear stack algorithm on
//! every y-monotone piece (a strictly convex piece is cut ring by ring instead), then a linear
//! budget of Lawson flips towards Delaunay for triangle shapes (`improve`). O(n log n) overall:
//! the sort and O(log n) expected per event in the status, linear pieces, flips and verification.
//!
//! Geometry is decided by exact predicates on a symbolically perturbed polygon. The plane
//! coordinates are the input's f64 values (no rounding before a test); orientation is
//! `robust::orient2d` (exact sign). Corner `i` is moved by `ε·d_i`, with `d_i` pointing into
//! the polygon's interior angle at `i` (an infinitesimal inward offset), so a weakly simple
//! outline — one that touches itself at a corner visited twice, or runs twice along a bridge
//! edge joining a hole to the outline — becomes simple, while an outline that really crosses
//! itself still crosses. When the exact orientation is 0, the sign of the ε and ε² terms decide
//! (computed in f64: a wrong sign there can only make the result fail the sweep's crossing tests
//! or the caller's verification, never pass a wrong tiling; see `polygon`). The sweep visits
//! corners by (y, ε·dy, x, ε·dx, index): a fixed linear order of the perturbed points, so ties of
//! y, collinear corners and repeated coordinates are all ordered consistently.
//!
//! The status holds every edge that crosses the sweep line (`sweep_status`), so the sweep is
//! also Shamos–Hoey's test for crossings: each edge is tested against its neighbours when it
//! enters and the two edges that become neighbours when one leaves. A crossing stops the
//! sweep with the corner where it was found.

use super::sweep_status::Status;
use glam::DVec2;
use robust::{Coord, orient2d};
use std::cmp::Ordering;

/// Why the sweep stopped (corner positions in the ring, 0-based).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum SweepError {
    /// Two edges cross (or overlap), found at this corner's event.
    Crossing(usize),
}

/// Corner kinds of the monotone decomposition (sweeping from top to bottom).
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Kind {
    Start,
    End,
    Split,
    Merge,
    /// The interior is right of the corner (the outline runs down through it).
    RegularDown,
    /// The interior is left of the corner (the outline runs up through it).
    RegularUp,
}

/// The perturbed polygon and the work counter.
struct Geometry<'a> {
    q: &'a [DVec2],
    d: Vec<DVec2>,
    work: u64,
}

impl Geometry<'_> {
    /// Sign of the perturbed orientation of corners `a`, `b`, `c` (positive: counter-clockwise).
    fn orient(&mut self, a: usize, b: usize, c: usize) -> Ordering {
        self.work += 1;
        let (qa, qb, qc) = (self.q[a], self.q[b], self.q[c]);
        let exact = orient2d(Coord { x: qa.x, y: qa.y }, Coord { x: qb.x, y: qb.y }, Coord { x: qc.x, y: qc.y });
        if exact != 0.0 {
            return exact.total_cmp(&0.0);
        }
        let (da, db, dc) = (self.d[a], self.d[b], self.d[c]);
        let e1 = (db - da).perp_dot(qc - qa) + (qb - qa).perp_dot(dc - da);
        if e1 != 0.0 {
            return e1.total_cmp(&0.0);
        }
        (db - da).perp_dot(dc - da).total_cmp(&0.0)
    }

    /// Sweep order: `a` before `b` when `a` is above (sweep from top to bottom).
    fn above(&mut self, a: usize, b: usize) -> bool {
        self.work += 1;
        self.key_cmp(a, b) == Ordering::Greater
    }

    /// Order of corners by (y, dy, x, dx, index).
    fn key_cmp(&self, a: usize, b: usize) -> Ordering {
        let (qa, qb, da, db) = (self.q[a], self.q[b], self.d[a], self.d[b]);
        qa.y.total_cmp(&qb.y)
            .then(da.y.total_cmp(&db.y))
            .then(qa.x.total_cmp(&qb.x))
            .then(da.x.total_cmp(&db.x))
            .then(a.cmp(&b))
    }

    /// Corner `a`'s sweep key: (y, dy, x, dx) as [`total_order`] keys, and `a`; ordered as
    /// [`Self::key_cmp`] orders corners.
    fn key(&self, a: usize) -> ([u64; 4], u32) {
        let (qa, da) = (self.q[a], self.d[a]);
        ([qa.y, da.y, qa.x, da.x].map(total_order), a as u32)
    }
}

/// A key whose unsigned order is `f64::total_cmp`'s (negative values flipped, the sign bit set
/// on the others), so sorts compare integers in place instead of looking corners up.
fn total_order(x: f64) -> u64 {
    let b = x.to_bits();
    if b >> 63 == 1 { !b } else { b | 1 << 63 }
}

/// Direction into the interior angle at each corner of the counter-clockwise outline `q`
/// (no two consecutive corners equal): the sum of the unit directions to the two neighbours at
/// a convex corner, its opposite at a reflex one, the inward normal on a straight run and the
/// forward direction at a spike (right for the tip of a slit into the polygon; an outward spike
/// has no interior angle and fails the sweep or the verification).
fn inward_directions(q: &[DVec2]) -> Vec<DVec2> {
    let n = q.len();
    (0..n)
        .map(|i| {
            let (u, v, w) = (q[(i + n - 1) % n], q[i], q[(i + 1) % n]);
            let h1 = (v - u).normalize();
            let h2 = (w - v).normalize();
            let o = orient2d(Coord { x: u.x, y: u.y }, Coord { x: v.x, y: v.y }, Coord { x: w.x, y: w.y });
            if o > 0.0 {
                h2 - h1
            } else if o < 0.0 {
                h1 - h2
            } else if h1.dot(h2) > 0.0 {
                h1.perp()
            } else {
                h1
            }
        })
        .collect()
}

/// Where the outline visits one point several times, the visits must move apart. A visit whose
/// interior angle holds none of the other visits' edges (a keyhole's bridge ends) keeps its
/// inward direction; one whose interior angle holds another visit's edge while its outer angle
/// holds none (two lobes touching at a corner: each visit's interior angle spans the other
/// lobe) moves outwards, into the gap its two edges leave free. Visits whose edges interleave
/// cross, and stay as they are (the sweep finds the crossing). O(k log k) for k visits.
fn separate_visits(g: &mut Geometry) {
    let q = g.q;
    let n = q.len();
    // By (x, y, index) in `total_cmp` order, keys sorted in place.
    let mut keyed: Vec<(u64, u64, u32)> = q.iter().enumerate().map(|(i, p)| (total_order(p.x), total_order(p.y), i as u32)).collect();
    keyed.sort_unstable();
    let by_place: Vec<u32> = keyed.into_iter().map(|k| k.2).collect();
    g.work += (n as f64 * (n as f64).log2().max(1.0)) as u64;
    let mut i = 0;
    while i < n {
        let mut j = i + 1;
        while j < n && q[by_place[j] as usize] == q[by_place[i] as usize] {
            j += 1;
        }
        if j - i > 1 {
            flip_visits(g, &by_place[i..j]);
        }
        i = j;
    }
}

/// [`separate_visits`] at one point visited by the ring positions `visits`.
fn flip_visits(g: &mut Geometry, visits: &[u32]) {
    let (q, n) = (g.q, g.q.len());
    let p = q[visits[0] as usize];
    // Every visit's two edges as directions from p (to the next and the previous corner),
    // sorted counter-clockwise from +x; equal directions share a class.
    let mut dirs: Vec<(usize, usize, bool)> = Vec::with_capacity(2 * visits.len()); // (to, visit, out)
    for (k, &v) in visits.iter().enumerate() {
        let v = v as usize;
        dirs.push(((v + 1) % n, k, true));
        dirs.push(((v + n - 1) % n, k, false));
    }
    let upper = |x: DVec2| x.y > p.y || (x.y == p.y && x.x > p.x);
    let turn = |a: DVec2, b: DVec2| orient2d(Coord { x: p.x, y: p.y }, Coord { x: a.x, y: a.y }, Coord { x: b.x, y: b.y });
    let cmp = |a: usize, b: usize| {
        let (qa, qb) = (q[a], q[b]);
        upper(qb).cmp(&upper(qa)).then_with(|| 0f64.total_cmp(&turn(qa, qb)))
    };
    dirs.sort_by(|x, y| cmp(x.0, y.0));
    g.work += dirs.len() as u64 * 2;
    let mut class = vec![0usize; dirs.len()];
    let mut counts = vec![1usize];
    for i in 1..dirs.len() {
        if cmp(dirs[i - 1].0, dirs[i].0) == Ordering::Equal {
            *counts.last_mut().unwrap() += 1;
        } else {
            counts.push(1);
        }
        class[i] = counts.len() - 1;
    }
    let c = counts.len();
    let mut prefix = vec![0usize; 2 * c + 1];
    for i in 0..2 * c {
        prefix[i + 1] = prefix[i] + counts[i % c];
    }
    // Edges strictly inside the counter-clockwise angle from class `from` to class `to`.
    let between = |from: usize, to: usize| {
        let to = if to > from { to } else { to + c };
        prefix[to] - prefix[from + 1]
    };
    let mut out_class = vec![0usize; visits.len()];
    let mut in_class = vec![0usize; visits.len()];
    for (i, &(_, k, out)) in dirs.iter().enumerate() {
        if out {
            out_class[k] = class[i];
        } else {
            in_class[k] = class[i];
        }
    }
    for (k, &v) in visits.iter().enumerate() {
        let (o, i) = (out_class[k], in_class[k]);
        if o == i {
            continue;
        }
        // The interior angle runs counter-clockwise from the outgoing edge to the incoming one.
        if between(o, i) > 0 && between(i, o) == 0 {
            g.d[v as usize] = -g.d[v as usize];
        }
    }
}

/// Triangles (ring positions, counter-clockwise) of the counter-clockwise outline `q` (no two
/// consecutive corners equal, at least 3), and the work done: predicate evaluations (orientation
/// tests and sweep-order comparisons).
pub(crate) fn triangulate(q: &[DVec2]) -> (Result<Vec<[u32; 3]>, SweepError>, u64) {
    let mut g = Geometry { q, d: inward_directions(q), work: 0 };
    separate_visits(&mut g);
    let r = decompose(&mut g).and_then(|diagonals| pieces(&mut g, &diagonals)).map(|(mut t, halved)| {
        improve(&mut g, &mut t, &halved);
        t
    });
    (r, g.work)
}

/// The monotone decomposition's diagonals (pairs of ring positions).
fn decompose(g: &mut Geometry) -> Result<Vec<[u32; 2]>, SweepError> {
    let n = g.q.len();
    // Sweep order, top first: keys sorted in place (each comparison counted as work).
    let mut keyed: Vec<([u64; 4], u32)> = (0..n).map(|i| g.key(i)).collect();
    let mut compared = 0u64;
    keyed.sort_unstable_by(|a, b| {
        compared += 1;
        b.cmp(a)
    });
    g.work += compared;
    let order: Vec<u32> = keyed.into_iter().map(|k| k.1).collect();
    // Edge e runs from corner e to corner e + 1; its top and bottom in sweep order.
    let next = |i: usize| (i + 1) % n;
    let prev = |i: usize| (i + n - 1) % n;
    let mut top = vec![0u32; n];
    let mut bottom = vec![0u32; n];
    for e in 0..n {
        let (a, b) = (e, next(e));
        let (t, bo) = if g.above(a, b) { (a, b) } else { (b, a) };
        top[e] = t as u32;
        bottom[e] = bo as u32;
    }
    let mut kinds = vec![Kind::RegularDown; n];
    for (i, kind) in kinds.iter_mut().enumerate() {
        let (u, w) = (prev(i), next(i));
        let (ua, wa) = (g.above(u, i), g.above(w, i));
        *kind = match (ua, wa) {
            (false, false) | (true, true) => {
                let convex = match g.orient(u, i, w) {
                    Ordering::Greater => true,
                    Ordering::Less => false,
                    Ordering::Equal => return Err(SweepError::Crossing(i)),
                };
                match (ua, convex) {
                    (false, true) => Kind::Start,
                    (false, false) => Kind::Split,
                    (true, true) => Kind::End,
                    (true, false) => Kind::Merge,
                }
            }
            (true, false) => Kind::RegularDown,
            (false, true) => Kind::RegularUp,
        };
    }
    let mut status = Status::new(n);
    let mut helper = vec![u32::MAX; n];
    let mut diagonals = Vec::new();
    // Edges sharing a corner are neighbours along the outline and never cross.
    let adjacent = |e: usize, f: usize| e == f || next(e) == f || next(f) == e;
    // Shamos–Hoey's test of two edges on the perturbed polygon. Where even the perturbation
    // leaves a corner on the other edge's line (collinear runs move together), the corner must
    // not lie inside the other edge (sweep order along the line), and collinear edges must not
    // overlap.
    let crosses = |g: &mut Geometry, e: usize, f: usize| -> bool {
        if adjacent(e, f) {
            return false;
        }
        let (a, b, c, d) = (e, next(e), f, next(f));
        let (o1, o2) = (g.orient(a, b, c), g.orient(a, b, d));
        let (o3, o4) = (g.orient(c, d, a), g.orient(c, d, b));
        let inside = |g: &mut Geometry, x: usize, p: usize, q: usize| {
            let (lo, hi) = if g.above(p, q) { (q, p) } else { (p, q) };
            g.above(x, lo) && g.above(hi, x)
        };
        if o1 == Ordering::Equal && o2 == Ordering::Equal {
            // One line: overlap of the two sweep intervals.
            return inside(g, c, a, b) || inside(g, d, a, b) || inside(g, a, c, d) || inside(g, b, c, d);
        }
        for (o, x, p, q) in [(o1, c, a, b), (o2, d, a, b), (o3, a, c, d), (o4, b, c, d)] {
            if o == Ordering::Equal && inside(g, x, p, q) {
                return true;
            }
        }
        let strict = |x: Ordering, y: Ordering| x != Ordering::Equal && y != Ordering::Equal && x != y;
        strict(o1, o2) && strict(o3, o4)
    };
    for &v in &order {
        let v = v as usize;
        let (ein, eout) = (prev(v), v);
        let kind = kinds[v];
        let is_merge = |h: u32| h != u32::MAX && kinds[h as usize] == Kind::Merge;
        // Edges that end here leave the status (their former neighbours are tested).
        let remove = |g: &mut Geometry, status: &mut Status, e: usize| -> Result<(), SweepError> {
            let (p, s) = (status.prev(e as u32), status.next(e as u32));
            status.remove(e as u32);
            if let (Some(p), Some(s)) = (p, s)
                && crosses(g, p as usize, s as usize)
            {
                return Err(SweepError::Crossing(v));
            }
            Ok(())
        };
        // Edges that start here enter the status.
        let insert = |g: &mut Geometry, status: &mut Status, e: usize| -> Result<(), SweepError> {
            let (t, b) = (top[e] as usize, bottom[e] as usize);
            status.insert(e as u32, |o| {
                let (ot, ob) = (top[o as usize] as usize, bottom[o as usize] as usize);
                let probe = if ot == t { b } else { t };
                match g.orient(ob, ot, probe) {
                    Ordering::Greater => Ok(true),
                    Ordering::Less => Ok(false),
                    Ordering::Equal => Err(SweepError::Crossing(v)),
                }
            })?;
            for o in [status.prev(e as u32), status.next(e as u32)].into_iter().flatten() {
                if crosses(g, e, o as usize) {
                    return Err(SweepError::Crossing(v));
                }
            }
            Ok(())
        };
        // The edge directly left of v; it must have the interior on its right (run downwards).
        let left_of = |g: &mut Geometry, status: &Status| -> Result<usize, SweepError> {
            let e = status.last_where(|o| {
                let (ot, ob) = (top[o as usize] as usize, bottom[o as usize] as usize);
                match g.orient(ob, ot, v) {
                    Ordering::Less => Ok(true),
                    Ordering::Greater => Ok(false),
                    Ordering::Equal => Err(SweepError::Crossing(v)),
                }
            })?;
            match e {
                Some(e) if top[e as usize] as usize == e as usize => Ok(e as usize),
                _ => Err(SweepError::Crossing(v)),
            }
        };
        let mut diagonal = |a: usize, h: u32| diagonals.push([a as u32, h]);
        match kind {
            Kind::Start => {
                insert(g, &mut status, ein)?;
                insert(g, &mut status, eout)?;
                helper[eout] = v as u32;
            }
            Kind::End => {
                if is_merge(helper[ein]) {
                    diagonal(v, helper[ein]);
                }
                remove(g, &mut status, ein)?;
                remove(g, &mut status, eout)?;
            }
            Kind::Split => {
                let ej = left_of(g, &status)?;
                if helper[ej] == u32::MAX {
                    return Err(SweepError::Crossing(v));
                }
                diagonal(v, helper[ej]);
                helper[ej] = v as u32;
                insert(g, &mut status, ein)?;
                insert(g, &mut status, eout)?;
                helper[eout] = v as u32;
            }
            Kind::Merge => {
                if is_merge(helper[ein]) {
                    diagonal(v, helper[ein]);
                }
                remove(g, &mut status, ein)?;
                remove(g, &mut status, eout)?;
                let ej = left_of(g, &status)?;
                if is_merge(helper[ej]) {
                    diagonal(v, helper[ej]);
                }
                helper[ej] = v as u32;
            }
            Kind::RegularDown => {
                if is_merge(helper[ein]) {
                    diagonal(v, helper[ein]);
                }
                remove(g, &mut status, ein)?;
                insert(g, &mut status, eout)?;
                helper[eout] = v as u32;
            }
            Kind::RegularUp => {
                remove(g, &mut status, eout)?;
                let ej = left_of(g, &status)?;
                if is_merge(helper[ej]) {
                    diagonal(v, helper[ej]);
                }
                helper[ej] = v as u32;
                insert(g, &mut status, ein)?;
            }
        }
    }
    Ok(diagonals)
}

/// Splits the outline along `diagonals` into its monotone pieces and triangulates each.
fn pieces(g: &mut Geometry, diagonals: &[[u32; 2]]) -> Result<(Vec<[u32; 3]>, Vec<bool>), SweepError> {
    let n = g.q.len();
    // Each corner's neighbours (outline both ways and diagonals), counter-clockwise around it.
    let mut start = vec![0u32; n + 1];
    for i in 0..n {
        start[i + 1] = 2;
    }
    for &[a, b] in diagonals {
        start[a as usize + 1] += 1;
        start[b as usize + 1] += 1;
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut nb = vec![0u32; start[n] as usize];
    let mut put = |a: usize, b: usize| {
        nb[fill[a] as usize] = b as u32;
        fill[a] += 1;
    };
    for i in 0..n {
        put(i, (i + 1) % n);
        put(i, (i + n - 1) % n);
    }
    for &[a, b] in diagonals {
        put(a as usize, b as usize);
        put(b as usize, a as usize);
    }
    for v in 0..n {
        let s = &mut nb[start[v] as usize..start[v + 1] as usize];
        if s.len() == 2 {
            // Only the outline's two edges: either order is a cyclic order.
            continue;
        }
        // Upper half-plane first, then counter-clockwise within a half.
        s.sort_unstable_by(|&a, &b| {
            let (a, b) = (a as usize, b as usize);
            let (ha, hb) = (!g.above(a, v), !g.above(b, v));
            ha.cmp(&hb).then_with(|| match g.orient(v, a, b) {
                Ordering::Greater => Ordering::Less,
                Ordering::Less => Ordering::Greater,
                Ordering::Equal => a.cmp(&b),
            })
        });
    }
    // Half-edges u → v with the piece on their left: outline edges forwards and diagonals
    // both ways. The next half-edge of a piece leaves v just clockwise of v → u.
    let slot = |v: usize, u: usize| -> Option<usize> {
        (start[v] as usize..start[v + 1] as usize).find(|&k| nb[k] as usize == u)
    };
    let mut used = vec![false; nb.len()];
    let mut out = Vec::with_capacity(n - 2);
    let mut piece: Vec<u32> = Vec::new();
    let mut halved: Vec<bool> = Vec::with_capacity(n - 2);
    for u0 in 0..n {
        for k0 in start[u0] as usize..start[u0 + 1] as usize {
            let v0 = nb[k0] as usize;
            if used[k0] || v0 == (u0 + n - 1) % n {
                continue;
            }
            piece.clear();
            let (mut u, mut k) = (u0, k0);
            loop {
                if used[k] || piece.len() > n {
                    return Err(SweepError::Crossing(u));
                }
                used[k] = true;
                piece.push(u as u32);
                let v = nb[k] as usize;
                let back = slot(v, u).ok_or(SweepError::Crossing(v))?;
                let (lo, hi) = (start[v] as usize, start[v + 1] as usize);
                let kn = if back == lo { hi - 1 } else { back - 1 };
                // Never out along an outline edge backwards (that is the outside).
                if nb[kn] as usize == (v + n - 1) % n {
                    return Err(SweepError::Crossing(v));
                }
                u = v;
                k = kn;
                if u == u0 && k == k0 {
                    break;
                }
            }
            let k = piece.len();
            let convex = (0..k).all(|i| g.orient(piece[(i + k - 1) % k] as usize, piece[i] as usize, piece[(i + 1) % k] as usize) == Ordering::Greater);
            let before = out.len();
            if convex {
                halve(&piece, &mut out);
            } else {
                monotone(g, &piece, &mut out)?;
            }
            halved.resize(before, false);
            halved.resize(out.len(), convex);
        }
    }
    Ok((out, halved))
}

/// Most edge flips [`improve`] makes, per corner: a linear budget keeps the whole O(n log n).
const FLIPS_PER_CORNER: usize = 32;

/// No neighbour: the edge is on the outline.
pub(crate) const NONE: u32 = u32::MAX;

/// An inner edge `(a, b, t)`: corners `a < b`, `t` a triangle holding `a → b`.
pub(crate) type InnerEdge = (u32, u32, u32);

/// Each triangle's neighbours, `nbr[t][e]` across the edge from corner `e` to corner `e + 1` of
/// triangle `t` ([`NONE`] where no triangle has the edge the other way), and the inner edges
/// `(a, b, t)` with `a < b`, `t` the triangle holding `a → b`, in ascending `(a, b)`. Half-edges
/// are bucketed by their smaller corner (counting sort over the `n` corners), then sorted by the
/// larger within a bucket. Err: a corner of a half-edge that occurs twice (not a tiling).
pub(crate) fn adjacency(n: usize, tris: &[[u32; 3]]) -> Result<(Vec<[u32; 3]>, Vec<InnerEdge>), usize> {
    let mut start = vec![0u32; n + 1];
    for t in tris {
        for e in 0..3 {
            start[t[e].min(t[(e + 1) % 3]) as usize + 1] += 1;
        }
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    // (larger corner, half-edge id 3·t + e) per bucket.
    let mut fill = start.clone();
    let mut half = vec![(0u32, 0u32); start[n] as usize];
    for (k, t) in tris.iter().enumerate() {
        for e in 0..3 {
            let (a, b) = (t[e], t[(e + 1) % 3]);
            let slot = &mut fill[a.min(b) as usize];
            half[*slot as usize] = (a.max(b), 3 * k as u32 + e as u32);
            *slot += 1;
        }
    }
    let mut nbr = vec![[NONE; 3]; tris.len()];
    let mut inner = Vec::with_capacity(tris.len() * 3 / 2);
    let corner = |h: u32| tris[h as usize / 3][h as usize % 3];
    for a in 0..n {
        let bucket = &mut half[start[a] as usize..start[a + 1] as usize];
        bucket.sort_unstable();
        let mut i = 0;
        while i < bucket.len() {
            let (b, h) = bucket[i];
            if i + 1 < bucket.len() && bucket[i + 1].0 == b {
                let g = bucket[i + 1].1;
                if (i + 2 < bucket.len() && bucket[i + 2].0 == b) || corner(h) == corner(g) {
                    return Err(a);
                }
                nbr[h as usize / 3][h as usize % 3] = g / 3;
                nbr[g as usize / 3][g as usize % 3] = h / 3;
                let forward = if corner(h) as usize == a { h } else { g };
                inner.push((a as u32, b, forward / 3));
                i += 2;
            } else {
                i += 1;
            }
        }
    }
    Ok((nbr, inner))
}

/// Improves triangle shapes by Lawson's flips towards the Delaunay triangulation (an inner edge
/// whose opposite corner lies strictly inside the other triangle's circumcircle, exact
/// `robust::incircle`, is swapped for the other diagonal of its quad when both new triangles
/// are strictly counter-clockwise, exact), at most [`FLIPS_PER_CORNER`] per corner. The stack
/// algorithm fans a corner to a whole collinear run of the other chain; flips spread such fans.
/// Outline edges never flip; edges between two triangles of convex pieces cut ring by ring
/// (`halved`) are kept (their corners are often nearly cocircular, where flips only shuffle).
///
/// The edges to test wait on a stack (last in, first out), first every inner edge in ascending
/// corner order, then the four outer edges of every flipped quad; each entry names a triangle
/// that held the edge when it was pushed, and the triangles know their neighbours (`adjacency`),
/// so a flip costs O(1). An entry whose triangle no longer holds its edge is skipped: the edge is
/// gone, or it moved to another triangle in a flip that pushed it again (that later entry was
/// tested first, and nothing around the edge changed since, or it would have been pushed once
/// more), or it is a flip's new diagonal (locally Delaunay: the incircle sign is antisymmetric).
/// Testing such an edge again could only keep it, so the flips and the triangles are those of a
/// search by corner pair (the edge hash map of b6fe885; `tests/mesh_polygons.rs` checks).
fn improve(g: &mut Geometry, tris: &mut [[u32; 3]], halved: &[bool]) {
    let q = g.q;
    if halved.iter().all(|&h| h) {
        // Every edge is kept (all pieces convex, cut ring by ring).
        return;
    }
    let c = |i: u32| Coord { x: q[i as usize].x, y: q[i as usize].y };
    let Ok((nbr, mut queue)) = adjacency(q.len(), tris) else {
        // Not a tiling: left to the caller's verification.
        return;
    };
    // Corners, neighbours and the kept flag of a triangle side by side (one cache line mostly).
    let mut tr: Vec<Flip> = tris.iter().zip(&nbr).zip(halved).map(|((&v, &nb), &keep)| Flip { v, nb, keep }).collect();
    drop(nbr);
    let mut budget = FLIPS_PER_CORNER * q.len();
    // The slot of the edge from corner x to corner y in triangle t.
    let slot = |t: &[u32; 3], x: u32, y: u32| (0..3).find(|&e| t[e] == x && t[(e + 1) % 3] == y);
    while let Some((a, b, tag)) = queue.pop() {
        if budget == 0 {
            break;
        }
        let t = &tr[tag as usize];
        let (t1, e1, t2) = if let Some(e) = slot(&t.v, a, b) {
            (tag, e, t.nb[e])
        } else if let Some(e) = slot(&t.v, b, a) {
            let o = t.nb[e];
            if o == NONE {
                continue;
            }
            let Some(e1) = slot(&tr[o as usize].v, a, b) else { continue };
            (o, e1, tag)
        } else {
            continue;
        };
        if t2 == NONE {
            continue;
        }
        let (f1, f2) = (tr[t1 as usize], tr[t2 as usize]);
        if f1.keep && f2.keep {
            continue;
        }
        let Some(e2) = slot(&f2.v, b, a) else { continue };
        let (cc, d) = (f1.v[(e1 + 2) % 3], f2.v[(e2 + 2) % 3]);
        g.work += 1;
        // (a, b, cc) and (b, a, d) are counter-clockwise; flip when d is inside abc's circle.
        if orient2d(c(a), c(b), c(cc)) <= 0.0 || robust::incircle(c(a), c(b), c(cc), c(d)) <= 0.0 {
            continue;
        }
        if orient2d(c(a), c(d), c(cc)) <= 0.0 || orient2d(c(d), c(b), c(cc)) <= 0.0 {
            continue;
        }
        budget -= 1;
        let (n_bc, n_ca) = (f1.nb[(e1 + 1) % 3], f1.nb[(e1 + 2) % 3]);
        let (n_ad, n_db) = (f2.nb[(e2 + 1) % 3], f2.nb[(e2 + 2) % 3]);
        tr[t1 as usize] = Flip { v: [a, d, cc], nb: [n_ad, t2, n_ca], keep: false };
        tr[t2 as usize] = Flip { v: [d, b, cc], nb: [n_db, n_bc, t1], keep: false };
        // The two outer edges that changed triangles: their other side points at the new one.
        for (o, x, y, was, now) in [(n_ad, d, a, t2, t1), (n_bc, cc, b, t1, t2)] {
            if o != NONE
                && let Some(e) = slot(&tr[o as usize].v, x, y)
                && tr[o as usize].nb[e] == was
            {
                tr[o as usize].nb[e] = now;
            }
        }
        for (x, y, t) in [(a, d, t1), (d, b, t2), (b, cc, t2), (cc, a, t1)] {
            queue.push((x.min(y), x.max(y), t));
        }
    }
    for (t, f) in tris.iter_mut().zip(&tr) {
        *t = f.v;
    }
}

/// One triangle of [`improve`]: its corners, its neighbours (as in [`adjacency`]) and whether
/// its edges to other kept triangles stay.
#[derive(Clone, Copy)]
struct Flip {
    v: [u32; 3],
    nb: [u32; 3],
    keep: bool,
}

/// Triangulates the strictly convex piece `c` (counter-clockwise) by cutting off every other
/// corner, ring after ring: the triangles grow from the outline inwards (the shapes ear clipping
/// gave) instead of the stack algorithm's strips across the whole piece, which a level set bins
/// into a whole row of blocks each. O(k).
fn halve(c: &[u32], out: &mut Vec<[u32; 3]>) {
    let mut ring = c.to_vec();
    let mut kept = Vec::with_capacity(ring.len() / 2 + 2);
    while ring.len() > 3 {
        kept.clear();
        let len = ring.len();
        let mut j = 0;
        while j + 2 < len {
            out.push([ring[j], ring[j + 1], ring[j + 2]]);
            kept.push(ring[j]);
            j += 2;
        }
        kept.extend_from_slice(&ring[j..]);
        std::mem::swap(&mut ring, &mut kept);
    }
    if ring.len() == 3 {
        out.push([ring[0], ring[1], ring[2]]);
    }
}

/// Triangulates the y-monotone piece `c` (ring positions, counter-clockwise) with the stack
/// algorithm, appending counter-clockwise triangles to `out`.
fn monotone(g: &mut Geometry, c: &[u32], out: &mut Vec<[u32; 3]>) -> Result<(), SweepError> {
    let k = c.len();
    if k < 3 {
        return Err(SweepError::Crossing(c.first().copied().unwrap_or(0) as usize));
    }
    if k == 3 {
        out.push([c[0], c[1], c[2]]);
        return Ok(());
    }
    let at = |i: usize| c[i % k] as usize;
    let (mut t, mut b) = (0, 0);
    for i in 1..k {
        if g.above(at(i), at(t)) {
            t = i;
        }
        if g.above(at(b), at(i)) {
            b = i;
        }
    }
    // Left chain: from the top forwards to the bottom (true); right chain: the rest.
    let mut sorted: Vec<(u32, bool)> = Vec::with_capacity(k);
    let (mut l, mut r) = (t, t + k); // l walks forwards from the top, r backwards
    let lend = if b >= t { b } else { b + k };
    sorted.push((c[t], true));
    l += 1;
    r -= 1;
    let rend = lend; // both chains end at the bottom
    while l < lend || r > rend {
        let take_left = if l >= lend {
            false
        } else if r <= rend {
            true
        } else {
            g.above(at(l), at(r))
        };
        if take_left {
            sorted.push((c[l % k], true));
            l += 1;
        } else {
            sorted.push((c[r % k], false));
            r -= 1;
        }
    }
    sorted.push((c[b], true));
    // Monotone: the merged sequence must descend.
    for w in sorted.windows(2) {
        if !g.above(w[0].0 as usize, w[1].0 as usize) {
            return Err(SweepError::Crossing(w[1].0 as usize));
        }
    }
    let mut stack: Vec<(u32, bool)> = vec![sorted[0], sorted[1]];
    for &(u, left) in &sorted[2..k - 1] {
        let top = *stack.last().unwrap();
        if top.1 != left {
            for i in 0..stack.len() - 1 {
                let (hi, lo) = (stack[i].0, stack[i + 1].0);
                out.push(if left { [u, lo, hi] } else { [u, hi, lo] });
            }
            stack.clear();
            stack.push(top);
            stack.push((u, left));
        } else {
            let mut last = stack.pop().unwrap();
            while let Some(&s) = stack.last() {
                let ok = if left {
                    g.orient(s.0 as usize, last.0 as usize, u as usize) == Ordering::Greater
                } else {
                    g.orient(u as usize, last.0 as usize, s.0 as usize) == Ordering::Greater
                };
                if !ok {
                    break;
                }
                out.push(if left { [s.0, last.0, u] } else { [u, last.0, s.0] });
                last = stack.pop().unwrap();
            }
            stack.push(last);
            stack.push((u, left));
        }
    }
    let u = sorted[k - 1].0;
    let chain_left = stack.last().unwrap().1;
    for i in 0..stack.len() - 1 {
        let (hi, lo) = (stack[i].0, stack[i + 1].0);
        out.push(if chain_left { [u, hi, lo] } else { [u, lo, hi] });
    }
    Ok(())
}

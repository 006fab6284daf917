//! Polygon triangulation for OBJ faces with more than three corners.
//!
//! Small convex polygons keep the fan from their first corner (what `tobj` and most tools do,
//! so quads triangulate as before). Every other polygon (non-convex, or more than
//! [`FAN_MAX`] corners) is projected onto the plane of its Newell normal and triangulated by
//! ear clipping with a z-order hash (`earcutr`, a port of Mapbox's earcut: O(n log n) on
//! typical polygons). Its ear order clips every other corner around the ring, so a big convex
//! polygon becomes nested rings of triangles of growing size instead of a fan of slivers that
//! all meet at one corner and each span the polygon (which made an 8 000-corner cap bin every
//! sliver into every block of a level set). Triangles keep the polygon's orientation.

use glam::{DVec2, DVec3};

/// Largest polygon (corners) that is fan-triangulated when it is convex.
pub const FAN_MAX: usize = 8;

/// Triangles (corner indices, oriented as the polygon) of the polygon with corners `corners`
/// (indices into `positions`, in order). A polygon with no area in its projection, or one the
/// ear clipper cannot triangulate, gets the fan (the behaviour of every OBJ loader). Every
/// corner stays on the outline (no T-junctions); a few centroids may be appended to
/// `positions` (see `restore_ring_corners`).
pub fn triangulate(positions: &mut Vec<DVec3>, corners: &[u32]) -> Vec<[u32; 3]> {
    let n = corners.len();
    if n < 3 {
        return Vec::new();
    }
    let fan = || (1..n - 1).map(|i| [corners[0], corners[i], corners[i + 1]]).collect();
    if n == 3 {
        return fan();
    }
    // Coordinates relative to the first corner (meshes far from the origin keep their digits).
    let o = positions[corners[0] as usize];
    let p: Vec<DVec3> = corners.iter().map(|&c| positions[c as usize] - o).collect();
    // Newell normal; project along its largest component.
    let mut nrm = DVec3::ZERO;
    for i in 0..n {
        let (a, b) = (p[i], p[(i + 1) % n]);
        nrm += DVec3::new(
            (a.y - b.y) * (a.z + b.z),
            (a.z - b.z) * (a.x + b.x),
            (a.x - b.x) * (a.y + b.y),
        );
    }
    let axis = nrm.abs().max_position();
    let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
    let q: Vec<DVec2> = p.iter().map(|x| DVec2::new(x[u], x[v])).collect();
    let area2: f64 = (0..n).map(|i| q[i].perp_dot(q[(i + 1) % n])).sum();
    if !(area2.abs() > 0.0 && area2.is_finite()) {
        return fan();
    }
    if n <= FAN_MAX && is_convex(&q, area2) {
        return fan();
    }
    // Corners (nearly) collinear with their neighbours confuse the ear clipper (it then emits
    // overlapping triangles): clip the simplified outline, and put them back afterwards.
    let keep = simplify(&q);
    if keep.len() < 3 {
        return fan();
    }
    let flat: Vec<f64> = keep.iter().flat_map(|&i| [q[i].x, q[i].y]).collect();
    let Ok(idx) = earcutr::earcut(&flat, &[], 2) else {
        return fan();
    };
    if idx.is_empty() || idx.len() % 3 != 0 || idx.iter().any(|&i| i >= keep.len()) {
        return fan();
    }
    let idx: Vec<usize> = idx.iter().map(|&i| keep[i]).collect();
    // Ring positions, oriented as the polygon. The clipper's triangles must share one
    // orientation and add up to the polygon's area; otherwise (self-intersecting outlines)
    // the fan is kept.
    let signed = |t: &[usize]| (q[t[1]] - q[t[0]]).perp_dot(q[t[2]] - q[t[0]]);
    let pos = idx.chunks_exact(3).filter(|t| signed(t) > 0.0).count();
    let neg = idx.chunks_exact(3).filter(|t| signed(t) < 0.0).count();
    let sum: f64 = idx.chunks_exact(3).map(signed).sum();
    let simplified: f64 = (0..keep.len()).map(|i| q[keep[i]].perp_dot(q[keep[(i + 1) % keep.len()]])).sum();
    if pos.min(neg) > 0 || (sum.abs() - simplified.abs()).abs() > 1e-9 * simplified.abs() {
        return fan();
    }
    let flip = (sum > 0.0) != (area2 > 0.0);
    let ring: Vec<[usize; 3]> = idx
        .chunks_exact(3)
        .filter(|t| signed(t) != 0.0)
        .map(|t| if flip { [t[0], t[2], t[1]] } else { [t[0], t[1], t[2]] })
        .collect();
    restore_ring_corners(positions, corners, &ring)
}

/// The ear clipper drops corners that are collinear with their neighbours (or repeat one), so a
/// triangle edge can span several polygon edges: a T-junction that would open the mesh where a
/// neighbouring face uses those corners. Each triangle edge on the boundary that is not a polygon
/// edge gets the dropped corners back (the ring between its ends): a triangle with one such edge
/// becomes a fan from its opposite corner, one with more a fan from its centroid (a new vertex).
fn restore_ring_corners(positions: &mut Vec<DVec3>, corners: &[u32], ring: &[[usize; 3]]) -> Vec<[u32; 3]> {
    let n = corners.len();
    let edges: rustc_hash::FxHashSet<(usize, usize)> =
        ring.iter().flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])]).collect();
    // A boundary edge a → b that skips ring corners: the corners strictly between.
    let skipped = |a: usize, b: usize| -> usize {
        if edges.contains(&(b, a)) {
            0
        } else {
            (b + n - a) % n - 1
        }
    };
    // The boundary must walk the ring exactly once (it does for a simple polygon); otherwise
    // (self-intersecting outlines) keep the fan.
    let walked: usize = ring
        .iter()
        .flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])])
        .filter(|&(a, b)| !edges.contains(&(b, a)))
        .map(|(a, b)| (b + n - a) % n)
        .sum();
    if walked != n {
        return (1..n - 1).map(|i| [corners[0], corners[i], corners[i + 1]]).collect();
    }
    let mut out = Vec::with_capacity(ring.len() + 8);
    for t in ring {
        let gaps = [skipped(t[0], t[1]), skipped(t[1], t[2]), skipped(t[2], t[0])];
        let split = gaps.iter().filter(|&&g| g > 0).count();
        if split == 0 {
            out.push(t.map(|i| corners[i]));
            continue;
        }
        // The triangle's outline with the skipped corners.
        let mut outline: Vec<usize> = Vec::new();
        for k in 0..3 {
            let a = t[k];
            outline.push(a);
            for j in 1..=gaps[k] {
                outline.push((a + j) % n);
            }
        }
        if split == 1 {
            // Fan from the corner opposite the split edge (the one after it in the outline).
            let k = gaps.iter().position(|&g| g > 0).unwrap_or(0);
            let apex = t[(k + 2) % 3];
            let start = outline.iter().position(|&i| i == apex).unwrap_or(0);
            let m = outline.len();
            for j in 1..m - 1 {
                let (b, c) = (outline[(start + j) % m], outline[(start + j + 1) % m]);
                out.push([corners[apex], corners[b], corners[c]]);
            }
        } else {
            let c = (positions[corners[t[0]] as usize]
                + positions[corners[t[1]] as usize]
                + positions[corners[t[2]] as usize])
                / 3.0;
            let ci = positions.len() as u32;
            positions.push(c);
            let m = outline.len();
            for j in 0..m {
                out.push([ci, corners[outline[j]], corners[outline[(j + 1) % m]]]);
            }
        }
    }
    out
}

/// Ring positions of the corners of `q` that are not (nearly) collinear with their kept
/// neighbours: a corner goes when the triangle it makes with them has less than 1e-12 of the
/// area of the square on its longer side (repeated corners go too).
fn simplify(q: &[DVec2]) -> Vec<usize> {
    let n = q.len();
    let mut next: Vec<usize> = (1..=n).map(|i| i % n).collect();
    let mut prev: Vec<usize> = (0..n).map(|i| (i + n - 1) % n).collect();
    let mut alive = n;
    let flat = |a: usize, b: usize, c: usize| {
        let (u, w) = (q[b] - q[a], q[c] - q[b]);
        u.perp_dot(w).abs() <= 1e-12 * u.length_squared().max(w.length_squared())
    };
    // Each removal re-checks the previous corner, so the loop ends after O(n) steps.
    let mut i = 0;
    let mut steps = 0;
    while alive > 3 && steps < 3 * n {
        steps += 1;
        let (a, c) = (prev[i], next[i]);
        if flat(a, i, c) {
            next[a] = c;
            prev[c] = a;
            alive -= 1;
            next[i] = usize::MAX;
            i = a;
        } else {
            i = c;
        }
    }
    (0..n).filter(|&i| next[i] != usize::MAX).collect()
}

/// True when every turn of the projected polygon `q` (signed doubled area `area2`) goes the
/// polygon's way, strictly.
fn is_convex(q: &[DVec2], area2: f64) -> bool {
    let n = q.len();
    (0..n).all(|i| {
        let (a, b, c) = (q[i], q[(i + 1) % n], q[(i + 2) % n]);
        let t = (b - a).perp_dot(c - b);
        t != 0.0 && (t > 0.0) == (area2 > 0.0)
    })
}

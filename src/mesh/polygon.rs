//! Polygon triangulation for OBJ faces with more than three corners.
//!
//! Small convex polygons keep the fan from their first corner (what `tobj` and most tools do,
//! so quads triangulate as before). Every other polygon (non-convex, or more than [`FAN_MAX`]
//! corners) is projected onto a coordinate plane (the one across the largest component of its
//! Newell normal: coordinates are copied, not computed, so exact predicates see the file's
//! numbers) and triangulated by a sweep line (`mesh::sweep`): monotone decomposition, then the
//! stack algorithm on every monotone piece, O(n log n) for any outline. Every corner stays a
//! corner (collinear ones included: the side faces of a prism share them, so no T-junction opens
//! the mesh), no vertex is added, and the triangles keep the polygon's orientation.
//!
//! Weakly simple outlines triangulate: an outline may touch itself (a corner visited twice, a
//! hole joined to the outline by a bridge edge walked both ways — a keyhole). An outline that
//! crosses itself is refused ([`PolygonError`]; the loader names the file and line), never
//! fanned. Every result is verified before it is returned: n − 2 triangles, none turned against
//! the polygon (exact orientation), their areas adding up to the polygon's (relative 1e-9),
//! every outline edge used once in its direction and every other edge once each way. A result
//! that fails is refused as well. Consecutive repeated corners are dropped (a zero-length edge),
//! and a polygon whose corners all lie on one line becomes its fan of zero-area triangles, which
//! the loader drops and counts as degenerate. A warped quad (no one plane) whose projection
//! crosses keeps its fan.

use super::sweep;
use glam::{DVec2, DVec3};
use robust::{Coord, orient2d};

/// Largest polygon (corners) that is fan-triangulated when it is convex.
pub const FAN_MAX: usize = 8;

/// Why a polygon cannot be triangulated (corner numbers are 1-based positions in the face).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PolygonError {
    /// Two edges of the outline cross (touching is fine: a corner visited twice, a bridge edge
    /// walked both ways).
    #[error(
        "{corners}-corner polygon: its outline crosses itself (near corner {corner}); an outline may touch itself but not cross: split it into simple polygons"
    )]
    SelfIntersecting {
        /// Number of corners of the face.
        corners: usize,
        /// A corner next to the crossing (1-based).
        corner: usize,
    },
    /// The outline encloses no area although its corners are not all on one line (a
    /// figure-eight whose lobes cancel, for instance).
    #[error("{corners}-corner polygon: its outline encloses no area but its corners are not on one line (a self-crossing outline?)")]
    NoArea {
        /// Number of corners of the face.
        corners: usize,
    },
}

/// Triangles (corner indices, oriented as the polygon) of the polygon with corners `corners`
/// (indices into `positions`, in order). Every corner stays on the outline (no T-junctions)
/// and no vertex is added. Errors on outlines that cross themselves (see the module
/// documentation).
pub fn triangulate(positions: &[DVec3], corners: &[u32]) -> Result<Vec<[u32; 3]>, PolygonError> {
    triangulate_counting(positions, corners).0
}

/// [`triangulate`], also returning the work of the sweep: its predicate evaluations
/// (orientation tests and sweep-order comparisons), counted independently of time, for the
/// scaling tests and benches (0 on the small-polygon fast path). Same triangles.
pub fn triangulate_counting(positions: &[DVec3], corners: &[u32]) -> (Result<Vec<[u32; 3]>, PolygonError>, u64) {
    let (r, work) = triangulate_outline(positions, corners);
    if r.is_err() && corners.len() == 4 && warped_quad(positions, corners) {
        return (Ok(vec![[corners[0], corners[1], corners[2]], [corners[0], corners[2], corners[3]]]), work);
    }
    (r, work)
}

/// True when the quad `c` (indices into `positions`) is warped: the normals of its two fan
/// triangles are neither parallel nor opposite (sine of their angle above 1e-6). A warped quad
/// has no one plane, so a crossing in the Newell plane is no proof of a wrong outline; it keeps
/// the fan (two triangles, as every loader does). A planar bow tie has opposite normals.
fn warped_quad(positions: &[DVec3], c: &[u32]) -> bool {
    let [a, b, cc, d] = [c[0], c[1], c[2], c[3]].map(|i| positions[i as usize]);
    let (n1, n2) = ((b - a).cross(cc - a), (cc - a).cross(d - a));
    let (l1, l2) = (n1.length(), n2.length());
    l1 > 0.0 && l2 > 0.0 && (n1 / l1).cross(n2 / l2).length() > 1e-6
}

fn triangulate_outline(positions: &[DVec3], corners: &[u32]) -> (Result<Vec<[u32; 3]>, PolygonError>, u64) {
    let n = corners.len();
    if n < 3 {
        return (Ok(Vec::new()), 0);
    }
    let fan = |c: &[u32]| (1..c.len() - 1).map(|i| [c[0], c[i], c[i + 1]]).collect::<Vec<_>>();
    if n == 3 {
        return (Ok(fan(corners)), 0);
    }
    // Coordinates relative to the first corner (meshes far from the origin keep their digits).
    let o = positions[corners[0] as usize];
    let p: Vec<DVec3> = corners.iter().map(|&c| positions[c as usize] - o).collect();
    // Fast path, as before: a small strictly convex polygon is its fan.
    let (q, area2) = project_relative(&p);
    if n <= FAN_MAX && area2.is_finite() && area2 != 0.0 && is_convex(&q, area2) {
        return (Ok(fan(corners)), 0);
    }
    // Drop consecutive repeated corners (same vertex or same position): zero-length edges.
    let ring: Vec<usize> = (0..n)
        .filter(|&i| {
            let j = (i + 1) % n;
            corners[i] != corners[j] && p[i] != p[j]
        })
        .collect();
    if ring.len() < 3 {
        // At most two distinct places: the corners are on a line.
        return (Ok(fan(corners)), 0);
    }
    let m = ring.len();
    let all_on_a_line = || {
        let a = p[0];
        let far = p.iter().copied().max_by(|x, y| (*x - a).length_squared().total_cmp(&(*y - a).length_squared()));
        let d = far.unwrap_or(a) - a;
        p.iter().all(|&x| d.cross(x - a).length_squared() <= 1e-24 * d.length_squared() * d.length_squared())
    };
    let no_area = || if all_on_a_line() { Ok(fan(corners)) } else { Err(PolygonError::NoArea { corners: n }) };
    // The plane: the file's own coordinates on the two axes across the Newell normal's largest
    // component, swapped when that component is negative (so the outline runs
    // counter-clockwise); exact predicates then decide on the numbers of the file.
    let pr: Vec<DVec3> = ring.iter().map(|&i| p[i]).collect();
    let nrm = newell(&pr);
    if !(nrm.is_finite() && nrm != DVec3::ZERO) {
        return (no_area(), 0);
    }
    let axis = nrm.abs().max_position();
    let (mut u, mut v) = ((axis + 1) % 3, (axis + 2) % 3);
    if nrm[axis] < 0.0 {
        std::mem::swap(&mut u, &mut v);
    }
    let qa: Vec<DVec2> = ring.iter().map(|&i| {
        let x = positions[corners[i] as usize];
        DVec2::new(x[u], x[v])
    }).collect();
    let qr: Vec<DVec2> = pr.iter().map(|x| DVec2::new(x[u], x[v])).collect();
    let area2 = shoelace(&qr);
    if !(area2.is_finite() && area2 > 0.0) {
        return (no_area(), 0);
    }
    let lift = |t: &[u32; 3]| t.map(|k| corners[ring[k as usize]]);
    if m == 3 {
        return (Ok(vec![lift(&[0, 1, 2])]), 0);
    }
    let (tris, work) = sweep::triangulate(&qa);
    let crossing = |k: usize| PolygonError::SelfIntersecting { corners: n, corner: ring[k % m] + 1 };
    let tris = match tris {
        Ok(t) => t,
        Err(sweep::SweepError::Crossing(k)) => return (Err(crossing(k)), work),
    };
    if let Err(k) = verify(&qa, &qr, area2, &tris) {
        return (Err(crossing(k)), work);
    }
    (Ok(tris.iter().map(lift).collect()), work)
}

/// Checks that `tris` (ring positions) tile the counter-clockwise outline `qa` (`qr`: the same
/// relative to its first corner, doubled area `area2`): m − 2 triangles, none clockwise (exact),
/// doubled areas adding up to `area2` (relative 1e-9), each outline edge used once forwards and
/// never backwards, every other edge once each way. On failure, a ring position near the fault.
fn verify(qa: &[DVec2], qr: &[DVec2], area2: f64, tris: &[[u32; 3]]) -> Result<(), usize> {
    let m = qa.len();
    if tris.len() != m - 2 {
        return Err(0);
    }
    let c = |i: u32| Coord { x: qa[i as usize].x, y: qa[i as usize].y };
    let mut sum = 0.0;
    for t in tris {
        if orient2d(c(t[0]), c(t[1]), c(t[2])) < 0.0 {
            return Err(t[0] as usize);
        }
        let [a, b, cc] = t.map(|i| qr[i as usize]);
        sum += (b - a).perp_dot(cc - a);
    }
    // Negated on purpose: a NaN area fails the check too.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    let area_off = !((sum - area2).abs() <= 1e-9 * area2);
    if area_off {
        return Err(0);
    }
    // No half-edge twice; the unpaired ones are outline edges forwards, all m of them, and no
    // outline edge has a twin (none is used backwards).
    let (nbr, _) = sweep::adjacency(m, tris)?;
    let forward = |a: u32, b: u32| b as usize == (a as usize + 1) % m;
    let mut outline = 0;
    for (t, nb) in tris.iter().zip(&nbr) {
        for e in 0..3 {
            let (a, b) = (t[e], t[(e + 1) % 3]);
            if forward(a, b) != (nb[e] == sweep::NONE) {
                return Err(a as usize);
            }
            outline += forward(a, b) as usize;
        }
    }
    if outline != m {
        return Err(0);
    }
    Ok(())
}

/// Newell's normal of the outline `p` (twice the vector area).
fn newell(p: &[DVec3]) -> DVec3 {
    let n = p.len();
    let mut nrm = DVec3::ZERO;
    for i in 0..n {
        let (a, b) = (p[i], p[(i + 1) % n]);
        nrm += DVec3::new((a.y - b.y) * (a.z + b.z), (a.z - b.z) * (a.x + b.x), (a.x - b.x) * (a.y + b.y));
    }
    nrm
}

/// The polygon `p` projected along its Newell normal's largest component (right-handed, so the
/// outline runs counter-clockwise when the normal's component is positive), and the projected
/// outline's signed doubled area: the small polygons' convexity test.
fn project_relative(p: &[DVec3]) -> (Vec<DVec2>, f64) {
    let axis = newell(p).abs().max_position();
    let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
    let q: Vec<DVec2> = p.iter().map(|x| DVec2::new(x[u], x[v])).collect();
    let area2 = shoelace(&q);
    (q, area2)
}

/// Signed doubled area of the outline `q`.
fn shoelace(q: &[DVec2]) -> f64 {
    (0..q.len()).map(|i| q[i].perp_dot(q[(i + 1) % q.len()])).sum()
}

/// True when every turn of the projected polygon `q` (signed doubled area `area2`) goes the
/// polygon's way, strictly, and the turns add up to one revolution (from five corners on, an
/// outline that turns one way can wind twice: a pentagram).
fn is_convex(q: &[DVec2], area2: f64) -> bool {
    let n = q.len();
    let mut turned = 0.0;
    let one_way = (0..n).all(|i| {
        let (a, b, c) = (q[i], q[(i + 1) % n], q[(i + 2) % n]);
        let t = (b - a).perp_dot(c - b);
        if n >= 5 {
            turned += t.atan2((b - a).dot(c - b));
        }
        t != 0.0 && (t > 0.0) == (area2 > 0.0)
    });
    one_way && (n < 5 || turned.abs() < 3.0 * std::f64::consts::PI)
}

//! OBJ polygons: big n-gons (8 000 corners, convex and a non-convex star) triangulated into a
//! closed mesh and converted to the level set of the analytic prism; the sweep-line
//! triangulation tiles convex, star, comb, collinear-run, spiky-ellipse and keyhole outlines of
//! 10 to 10^6 corners exactly, with work bounded by c·n·log2 n, and refuses crossing outlines.

use glam::{DVec2, DVec3};
use nimbus::levelset::{LevelSetParams, mesh_to_level_set};
use nimbus::mesh::polygon::{PolygonError, triangulate, triangulate_counting};
use nimbus::mesh::{ObjMesh, ObjOptions, load_obj_str};
use std::fmt::Write;
use std::path::Path;

#[path = "common/ngon_shapes.rs"]
mod ngon_shapes;
use ngon_shapes::comb;

const N: usize = 8000;
const Z0: f64 = -0.3137;
const Z1: f64 = 0.2863;
const OFF: DVec2 = DVec2::new(0.0123, 0.0071);

/// The 8 000 corners of a circle of radius 1 (convex).
fn circle() -> Vec<DVec2> {
    (0..N)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / N as f64;
            DVec2::new(a.cos(), a.sin()) + OFF
        })
        .collect()
}

/// The 32 corners of a 16-pointed star (radii 1 and 0.5).
fn star_corners() -> Vec<DVec2> {
    (0..32)
        .map(|k| {
            let a = std::f64::consts::PI * k as f64 / 16.0;
            let r = if k % 2 == 0 { 1.0 } else { 0.5 };
            DVec2::new(r * a.cos(), r * a.sin()) + OFF
        })
        .collect()
}

/// The star with each edge cut into 250 collinear pieces: 8 000 corners, non-convex.
fn star() -> Vec<DVec2> {
    let c = star_corners();
    let per = N / c.len();
    (0..c.len())
        .flat_map(|k| {
            let (a, b) = (c[k], c[(k + 1) % c.len()]);
            (0..per).map(move |j| a + (b - a) * (j as f64 / per as f64))
        })
        .collect()
}

/// OBJ text of the prism over `pts` between Z0 and Z1: two n-gon caps and one quad per side.
fn prism_obj(pts: &[DVec2]) -> String {
    let n = pts.len();
    let mut s = String::new();
    for z in [Z0, Z1] {
        for p in pts {
            writeln!(s, "v {:.17} {:.17} {z}", p.x, p.y).unwrap();
        }
    }
    s.push('f');
    for i in (0..n).rev() {
        write!(s, " {}", i + 1).unwrap();
    }
    s.push_str("\nf");
    for i in 0..n {
        write!(s, " {}", n + i + 1).unwrap();
    }
    s.push('\n');
    for i in 0..n {
        let j = (i + 1) % n;
        writeln!(s, "f {} {} {} {}", i + 1, j + 1, n + j + 1, n + i + 1).unwrap();
    }
    s
}

fn load(text: &str) -> ObjMesh {
    load_obj_str(text, Path::new("prism.obj"), &ObjOptions::default()).unwrap()
}

fn area(pts: &[DVec2]) -> f64 {
    (0..pts.len()).map(|i| pts[i].perp_dot(pts[(i + 1) % pts.len()])).sum::<f64>() / 2.0
}

/// Signed distance to the polygon `poly` (2D, counter-clockwise), negative inside.
fn polygon_sdf(poly: &[DVec2], p: DVec2) -> f64 {
    let n = poly.len();
    let mut d2 = f64::INFINITY;
    let mut inside = false;
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        let t = ((p - a).dot(b - a) / (b - a).length_squared()).clamp(0.0, 1.0);
        d2 = d2.min((p - a - (b - a) * t).length_squared());
        if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x) {
            inside = !inside;
        }
    }
    if inside { -d2.sqrt() } else { d2.sqrt() }
}

/// Signed distance to the prism over a 2D signed distance `d2`.
fn prism_sdf(d2: f64, z: f64) -> f64 {
    let dz = (z - 0.5 * (Z0 + Z1)).abs() - 0.5 * (Z1 - Z0);
    let w = DVec2::new(d2, dz);
    w.max_element().min(0.0) + w.max(DVec2::ZERO).length()
}

#[test]
fn big_ngon_caps_close_the_prism_with_well_shaped_triangles() {
    for (name, pts) in [("circle", circle()), ("star", star())] {
        let m = load(&prism_obj(&pts));
        let mesh = &m.mesh;
        assert_eq!(mesh.boundary_edge_count(), 0, "{name}: caps do not close the prism (T-junctions)");
        let vol = area(&pts) * (Z1 - Z0);
        assert!((mesh.signed_volume() - vol).abs() < 1e-9 * vol, "{name}: volume {} != {vol}", mesh.signed_volume());
        if name != "circle" {
            continue; // the star's collinear corners make slivers whatever the triangulation
        }
        // The caps' triangles: no fan of slivers. Their bounding boxes add up to a few polygon
        // areas (a fan from one corner adds up to hundreds).
        let cap: f64 = (0..mesh.face_count())
            .map(|t| mesh.triangle(t))
            .filter(|t| t.iter().all(|p| p.z == Z1))
            .map(|t| {
                let (lo, hi) = (t[0].min(t[1]).min(t[2]), t[0].max(t[1]).max(t[2]));
                (hi.x - lo.x) * (hi.y - lo.y)
            })
            .sum();
        assert!(cap < 4.0 * area(&pts), "{name}: cap triangles' boxes cover {cap} for an area of {}", area(&pts));
    }
}

#[test]
fn big_ngon_prisms_convert_to_the_analytic_prism() {
    let corners = star_corners();
    for (name, pts) in [("circle", circle()), ("star", star())] {
        let m = load(&prism_obj(&pts));
        assert_level_set_of_prism(name, &m, |p| match name {
            // The inscribed 8 000-gon is within 1e-7 of the circle.
            "circle" => (p - OFF).length() - 1.0,
            _ => polygon_sdf(&corners, p),
        });
    }
}

/// The native level set (`--dim 64`) of the prism `m` between Z0 and Z1 over the 2D region of
/// signed distance `d2` equals the analytic distance to 1e-3 voxel on every active voxel, is
/// active within 2.9 voxels of the surface and has the analytic sign elsewhere.
fn assert_level_set_of_prism(name: &str, m: &ObjMesh, d2: impl Fn(DVec2) -> f64) {
    let ls = mesh_to_level_set(&m.mesh, &LevelSetParams::with_resolution(64)).unwrap();
    ls.validate().unwrap();
    let h = ls.voxel_size();
    let (mut active, mut worst) = (0u64, 0f64);
    for v in ls.field.data_window().iter() {
        let got = ls.field.value(v) as f64;
        let p = ls.grid.voxel_centre(v);
        let want = prism_sdf(d2(DVec2::new(p.x, p.y)), p.z);
        if ls.field.is_active(v) {
            active += 1;
            worst = worst.max((got - want).abs());
        } else if want.abs() < 2.9 * h {
            panic!("{name}: voxel {v} at distance {want} is not active ({got})");
        } else {
            assert_eq!(got < 0.0, want < 0.0, "{name}: voxel {v}: sign of {got} against {want}");
        }
    }
    assert!(active > 10_000, "{name}: {active} active voxels");
    assert!(worst < 1e-3 * h, "{name}: worst error {worst} (voxel {h})");
}

#[test]
fn small_polygons_keep_their_fan_and_non_convex_ones_are_cut_correctly() {
    let mut pos = vec![
        DVec3::new(0.0, 0.0, 0.0),
        DVec3::new(1.0, 0.0, 0.0),
        DVec3::new(1.0, 1.0, 0.0),
        DVec3::new(0.0, 1.0, 0.0),
    ];
    // A convex quad: the fan from its first corner, as tobj and every loader does.
    assert_eq!(triangulate(&pos, &[0, 1, 2, 3]).unwrap(), vec![[0, 1, 2], [0, 2, 3]]);
    // A dart (reflex corner 3): the fan from corner 0 would cover the notch; the sweep keeps
    // the area and the orientation.
    pos.push(DVec3::new(0.5, 0.2, 0.0));
    let t = triangulate(&pos, &[0, 1, 2, 4]).unwrap();
    let signed = |t: &[u32; 3]| {
        let [a, b, c] = t.map(|i| pos[i as usize]);
        (b - a).cross(c - a).z / 2.0
    };
    let total: f64 = t.iter().map(signed).sum();
    assert!(t.iter().all(|t| signed(t) > 0.0), "{t:?}");
    assert!((total - 0.35).abs() < 1e-12, "area {total}");
    // Fewer than three corners: nothing; corners on one line: the fan of zero-area triangles
    // (dropped later as degenerate).
    assert!(triangulate(&pos, &[0, 1]).unwrap().is_empty());
    let line = [0u32, 1, 0, 1];
    assert_eq!(triangulate(&pos, &line).unwrap().len(), 2);
}

// ---------------------------------------------------------------------------------------------
// Big polygons: exact area, watertight boundary, n log n work.

/// `n` corners on the unit circle (convex).
fn convex(n: usize) -> Vec<DVec2> {
    (0..n).map(|i| DVec2::from_angle(std::f64::consts::TAU * i as f64 / n as f64)).collect()
}

/// A star of `n / 2` points (radii 1 and 0.6, x scaled by `sx`): every other corner reflex.
fn spiky_scaled(n: usize, sx: f64) -> Vec<DVec2> {
    (0..n)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / n as f64;
            let r = if i % 2 == 0 { 1.0 } else { 0.6 };
            DVec2::new(sx * r * a.cos(), r * a.sin())
        })
        .collect()
}

/// The spiky star (round).
fn spiky(n: usize) -> Vec<DVec2> {
    spiky_scaled(n, 1.0)
}

/// The spiky star squeezed into an ellipse (x × 0.8): quadratic for the constrained Delaunay
/// triangulation of branch `ngon` (44 s at 10^5 corners).
fn spiky_ellipse(n: usize) -> Vec<DVec2> {
    spiky_scaled(n, 0.8)
}

/// The 16-pointed star of the prism tests with each edge cut into `per` collinear pieces.
fn collinear_star(per: usize) -> Vec<DVec2> {
    let c = star_corners();
    (0..c.len())
        .flat_map(|k| {
            let (a, b) = (c[k], c[(k + 1) % c.len()]);
            (0..per).map(move |j| a + (b - a) * (j as f64 / per as f64))
        })
        .collect()
}

/// A keyhole of `n` corners: a circle of n / 2 corners (radius 1) and a hole of n / 2 − 2 corners
/// (radius 0.5), joined by a bridge walked both ways, so its two ends are each visited twice
/// (as separate vertices at one place here; through the loader below as one vertex).
fn keyhole(n: usize) -> Vec<DVec2> {
    let (a, b) = (n / 2, n / 2 - 2);
    let tau = std::f64::consts::TAU;
    let mut p: Vec<DVec2> = (0..=a).map(|i| DVec2::from_angle(tau * (i % a) as f64 / a as f64)).collect();
    p.extend((0..=b).map(|i| 0.5 * DVec2::from_angle(-tau * (i % b) as f64 / b as f64)));
    p
}

/// The polygon `pts` placed on a tilted plane far from the origin (so the projection and the
/// lift back are exercised), as 3D positions and corner indices.
fn tilted(pts: &[DVec2]) -> (Vec<DVec3>, Vec<u32>) {
    let (o, u, v) = (DVec3::new(100.25, -40.5, 7.0), DVec3::new(0.8, 0.0, 0.6), DVec3::new(0.0, 1.0, 0.0));
    let pos = pts.iter().map(|p| o + u * p.x + v * p.y).collect();
    (pos, (0..pts.len() as u32).collect())
}

/// Checks that `tris` tile the polygon (`pos`, `corners`, area `want`): n − 2 triangles, none
/// flipped (normal `nrm`), areas adding up to `want` to 1e-9 relative, every polygon edge used
/// as often in its direction as the outline walks it (once, or twice for the two ends of a bridge
/// walked both ways when its corners are shared vertices) and never more, every other edge as
/// often each way (triangles with a vertex twice skipped: zero area, an edge both ways).
fn assert_tiles(name: &str, pos: &[DVec3], corners: &[u32], tris: &[[u32; 3]], want: f64, nrm: DVec3) {
    let n = corners.len();
    assert_eq!(tris.len(), n - 2, "{name}: {} triangles for {n} corners", tris.len());
    let mut sum = 0.0;
    let mut edges = std::collections::HashMap::<(u32, u32), i64>::new();
    for t in tris {
        let [a, b, c] = t.map(|i| pos[i as usize]);
        let s = (b - a).cross(c - a).dot(nrm) / 2.0;
        assert!(s >= 0.0, "{name}: triangle {t:?} is flipped ({s})");
        sum += s;
        if t[0] == t[1] || t[1] == t[2] || t[2] == t[0] {
            // A corner visited twice, twice in one triangle: no area, and its other two edges
            // are one edge both ways (the loader drops it as degenerate).
            continue;
        }
        for k in 0..3 {
            *edges.entry((t[k], t[(k + 1) % 3])).or_default() += 1;
        }
    }
    assert!((sum - want).abs() <= 1e-9 * want, "{name}: triangles cover {sum}, polygon {want}");
    // Outline edges: each triangle edge count minus the outline's own count; what remains must
    // pair up (a, b) with (b, a).
    let mut outline = std::collections::HashMap::<(u32, u32), i64>::new();
    for i in 0..n {
        *outline.entry((corners[i], corners[(i + 1) % n])).or_default() += 1;
    }
    for (e, k) in &outline {
        let got = edges.get(e).copied().unwrap_or(0);
        assert!(got >= *k, "{name}: boundary edge {e:?} used {got} times, walked {k} times");
        *edges.get_mut(e).unwrap() -= k;
    }
    for (&(a, b), &k) in &edges {
        assert!(k == 0 || edges.get(&(b, a)) == Some(&k), "{name}: edge ({a}, {b}) used {k} times, ({b}, {a}) {:?}", edges.get(&(b, a)));
        assert!(k <= 1, "{name}: inner edge ({a}, {b}) used {k} times");
    }
}

/// The shapes of the tiling and work tests at about `n` corners.
fn shapes(n: usize) -> Vec<(&'static str, Vec<DVec2>)> {
    vec![
        ("convex", convex(n)),
        ("spiky star", spiky(n)),
        ("spiky ellipse", spiky_ellipse(n)),
        ("collinear star", collinear_star(n.div_ceil(32))),
        ("axis-aligned comb", comb((n / 4).max(2))),
        ("keyhole", keyhole(n.max(10))),
    ]
}

#[test]
fn big_polygons_are_tiled_exactly_and_watertight() {
    let nrm = DVec3::new(0.8, 0.0, 0.6).cross(DVec3::Y);
    for n in [10usize, 100, 1000, 10_000, 100_000, 1_000_000] {
        for (kind, pts) in shapes(n) {
            let name = format!("{kind} of {} corners", pts.len());
            // (The keyhole's shoelace is the circle's minus the hole's: the bridge cancels.)
            let want = area(&pts);
            assert!(want > 0.0);
            let (pos, corners) = tilted(&pts);
            let tris = triangulate(&pos, &corners).unwrap();
            assert_tiles(&name, &pos, &corners, &tris, want, nrm);
            if n > 100_000 {
                continue;
            }
            // The other orientation: triangles follow it.
            let rev: Vec<u32> = corners.iter().rev().copied().collect();
            let tris = triangulate(&pos, &rev).unwrap();
            assert_tiles(&format!("{name}, reversed"), &pos, &rev, &tris, want, -nrm);
        }
    }
    // The keyhole's area is the ring's minus the hole's.
    let k = keyhole(1000);
    let (ring, hole) = (convex(500), convex(498).iter().map(|p| 0.5 * *p).collect::<Vec<_>>());
    assert!((area(&k) - (area(&ring) - area(&hole))).abs() < 1e-12);
}

#[test]
fn triangulation_work_is_bounded_by_n_log_n() {
    // Work = predicate evaluations of the sweep (orientation tests, sweep-order comparisons,
    // incircle tests of the shape flips), not time. Per n log2 n it stays below 20 on every shape
    // from 10^3 to 10^6 corners, including the spiky ellipse and the axis-aligned comb that were
    // quadratic for the constrained Delaunay triangulation (quadratic work would grow 1000× over
    // this range; the flips' linear budget, 32 per corner, weighs most at 10^3).
    for n in [1_000usize, 10_000, 100_000, 1_000_000] {
        for (kind, pts) in shapes(n) {
            let (pos, corners) = tilted(&pts);
            let (tris, work) = triangulate_counting(&pos, &corners);
            assert_eq!(tris.unwrap().len(), pts.len() - 2);
            let m = pts.len() as f64;
            let per = work as f64 / (m * m.log2());
            assert!(per < 20.0, "{kind} of {m} corners: work / (n log2 n) = {per}");
            assert!(per > 1.0, "{kind} of {m} corners: work {work} not counted?");
        }
    }
}

#[test]
fn self_touching_outlines_are_tiled() {
    let nrm = DVec3::Z;
    let p = |x: f64, y: f64| DVec3::new(x, y, 0.0);
    // Two squares touching at (1, 1), one outline visiting that vertex twice.
    let pos = vec![p(0.0, 0.0), p(1.0, 0.0), p(1.0, 1.0), p(2.0, 1.0), p(2.0, 2.0), p(1.0, 2.0), p(0.0, 1.0), p(0.5, 0.0)];
    let touching = [0u32, 1, 2, 3, 4, 5, 2, 6];
    let t = triangulate(&pos, &touching).unwrap();
    assert_tiles("two squares touching", &pos, &touching, &t, 2.0, nrm);
    // A corner that touches another edge between its ends (two triangles meeting at (0.5, 0)
    // on the bottom edge) is refused, not guessed; with the touching point also a corner of
    // that edge (one vertex visited twice) it is tiled.
    let on_edge = [0u32, 1, 2, 7, 6];
    assert!(matches!(triangulate(&pos, &on_edge), Err(PolygonError::SelfIntersecting { .. })), "{:?}", triangulate(&pos, &on_edge));
    let split = [0u32, 7, 1, 2, 7, 6];
    let t = triangulate(&pos, &split).unwrap();
    assert_tiles("corner on an edge, split there", &pos, &split, &t, 0.5, nrm);
    // A square with a square hole joined by a bridge from (0, 0) to (1, 1), each end one vertex
    // visited twice (the way exporters write a keyhole).
    let pos = vec![p(0.0, 0.0), p(4.0, 0.0), p(4.0, 4.0), p(0.0, 4.0), p(1.0, 1.0), p(1.0, 3.0), p(3.0, 3.0), p(3.0, 1.0)];
    let key = [0u32, 1, 2, 3, 0, 4, 5, 6, 7, 4];
    let t = triangulate(&pos, &key).unwrap();
    assert_tiles("square keyhole", &pos, &key, &t, 12.0, nrm);
    // An axis-aligned keyhole: the bridge (1, 0)–(1, 1) is vertical, collinear with the hole's
    // left side, and starts on the outline's bottom side between two collinear corners (exact
    // ties of x and y everywhere); both orientations.
    let pos = vec![p(0.0, 0.0), p(1.0, 0.0), p(4.0, 0.0), p(4.0, 4.0), p(0.0, 4.0), p(1.0, 1.0), p(1.0, 3.0), p(3.0, 3.0), p(3.0, 1.0)];
    let key = [0u32, 1, 5, 6, 7, 8, 5, 1, 2, 3, 4];
    let t = triangulate(&pos, &key).unwrap();
    assert_tiles("axis-aligned keyhole", &pos, &key, &t, 12.0, nrm);
    let rev: Vec<u32> = key.iter().rev().copied().collect();
    let t = triangulate(&pos, &rev).unwrap();
    assert_tiles("axis-aligned keyhole, reversed", &pos, &rev, &t, 12.0, -nrm);
}

#[test]
fn crossing_outlines_are_refused_with_file_and_line() {
    let sq = |x: f64, y: f64| [DVec3::new(x, y, 0.0), DVec3::new(x + 1.0, y, 0.0), DVec3::new(x + 1.0, y + 1.0, 0.0), DVec3::new(x, y + 1.0, 0.0)];
    // A bow tie (edges cross).
    let pos: Vec<DVec3> = sq(0.0, 0.0).to_vec();
    assert!(matches!(triangulate(&pos, &[0, 1, 3, 2]), Err(PolygonError::SelfIntersecting { .. }) | Err(PolygonError::NoArea { .. })));
    // A pentagram turns one way at every corner but winds twice: not a convex fan.
    let star: Vec<DVec3> = (0..5).map(|k| DVec2::from_angle(std::f64::consts::TAU * (2 * k) as f64 / 5.0).extend(0.0)).collect();
    assert!(matches!(triangulate(&star, &[0, 1, 2, 3, 4]), Err(PolygonError::SelfIntersecting { .. })));
    // Figure-eights: lobes of opposite turn crossing at (1.5, 0.5); equal lobes enclose no
    // area, a wider right lobe does.
    for right in [3.0, 5.0] {
        let f8: Vec<DVec3> = [(0.0, 0.0), (1.0, 0.0), (2.0, 1.0), (right, 1.0), (right, 0.0), (2.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
            .iter()
            .map(|&(x, y)| DVec3::new(x, y, 0.0))
            .collect();
        let r = triangulate(&f8, &[0, 1, 2, 3, 4, 5, 6, 7]);
        assert!(matches!(r, Err(PolygonError::SelfIntersecting { .. }) | Err(PolygonError::NoArea { .. })), "figure-eight to {right}: {r:?}");
    }
    // Big crossing outlines too: a 1 000-corner circle with 10 corners pulled across the
    // other side.
    let mut big: Vec<DVec3> = convex(1000).iter().map(|p| p.extend(0.0)).collect();
    for q in &mut big[500..510] {
        q.x = -q.x * 1.5;
    }
    let c: Vec<u32> = (0..1000).collect();
    assert!(matches!(triangulate(&big, &c), Err(PolygonError::SelfIntersecting { .. })), "{:?}", triangulate(&big, &c).map(|t| t.len()));
    // Consecutive repeated corners are only a zero-length edge.
    let t = triangulate(&pos, &[0, 1, 1, 2, 3, 3, 3]).unwrap();
    assert_eq!(t.len(), 2);
    // A planar bow tie is refused, a warped quad (one corner far off the others' plane) keeps
    // the fan even though its projection crosses.
    let warped = [DVec3::new(0.0, 0.0, 0.0), DVec3::new(1.0, 0.0, 0.0), DVec3::new(0.0, 1.0, 0.0), DVec3::new(1.0, 1.0, 1e30)];
    assert_eq!(triangulate(&warped, &[0, 1, 3, 2]).unwrap(), vec![[0, 1, 3], [0, 3, 2]]);
    // Through the loader: the error names the file and the face's line, once; the bow tie and
    // an unequal figure-eight.
    for (face, what) in [("f 1 2 4 3 5", "bow tie"), ("f 6 7 8 9 10 11 12 13", "figure-eight")] {
        let obj = format!("# {what}\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0.5 2 0\nv 0 0 1\nv 1 0 1\nv 2 1 1\nv 5 1 1\nv 5 0 1\nv 2 0 1\nv 1 1 1\nv 0 1 1\nf 1 2 3\n\n{face}\n");
        let err = load_obj_str(&obj, Path::new("tie.obj"), &ObjOptions::default()).unwrap_err();
        let msg = err.to_string();
        assert!(msg.starts_with("tie.obj:17: "), "{what}: {msg}");
        assert!(msg.contains("crosses"), "{what}: {msg}");
        assert_eq!(msg.matches("crosses").count(), 1, "{what}: {msg}");
        assert!(std::error::Error::source(&err).is_none(), "the reason is in the message only");
    }
}

/// OBJ text of the prism between Z0 and Z1 over the keyhole region `outer` minus `hole` (both
/// counter-clockwise): caps that are one keyhole polygon each (outline, bridge from outer corner
/// 0 to hole corner 0, hole backwards, bridge back; the bridge's ends are single vertices
/// visited twice), one side quad per outline and hole edge.
fn keyhole_prism_obj(outer: &[DVec2], hole: &[DVec2]) -> String {
    let (a, b) = (outer.len(), hole.len());
    let n = a + b;
    let mut s = String::new();
    for z in [Z0, Z1] {
        for p in outer.iter().chain(hole) {
            writeln!(s, "v {:.17} {:.17} {z}", p.x, p.y).unwrap();
        }
    }
    // The top cap's ring (1-based, layer 0): outer 0..a, back to 0, hole 0, a−1 … 1 backwards,
    // hole 0 again.
    let mut ring: Vec<usize> = (0..a).collect();
    ring.push(0);
    ring.push(a);
    ring.extend((1..b).rev().map(|j| a + j));
    ring.push(a);
    s.push('f');
    for &i in ring.iter().rev() {
        write!(s, " {}", i + 1).unwrap();
    }
    s.push_str("\nf");
    for &i in &ring {
        write!(s, " {}", n + i + 1).unwrap();
    }
    s.push('\n');
    let mut side = |i: usize, j: usize| writeln!(s, "f {} {} {} {}", i + 1, j + 1, n + j + 1, n + i + 1).unwrap();
    for i in 0..a {
        side(i, (i + 1) % a);
    }
    for j in 0..b {
        side(a + (j + 1) % b, a + j);
    }
    s
}

#[test]
fn keyhole_prism_converts_to_the_analytic_prism_with_a_hole() {
    // A 40-gon of radius 1 with a 24-gon hole of radius 0.45 (off-centre), joined by a bridge;
    // the level set is the analytic distance to the prism over the region between them.
    let outer: Vec<DVec2> = convex(40).iter().map(|p| *p + OFF).collect();
    let hole: Vec<DVec2> = convex(24).iter().map(|p| 0.45 * *p + OFF + DVec2::new(0.21, 0.07)).collect();
    let m = load(&keyhole_prism_obj(&outer, &hole));
    assert_eq!(m.mesh.boundary_edge_count(), 0, "keyhole prism is not closed");
    let vol = (area(&outer) - area(&hole)) * (Z1 - Z0);
    assert!((m.mesh.signed_volume() - vol).abs() < 1e-9 * vol, "volume {} != {vol}", m.mesh.signed_volume());
    assert_level_set_of_prism("keyhole prism", &m, |p| polygon_sdf(&outer, p).max(-polygon_sdf(&hole, p)));
}

/// FNV-1a over the triangles' corner indices: a fingerprint of one exact triangulation.
fn fingerprint(tris: &[[u32; 3]]) -> u64 {
    tris.iter().flatten().flat_map(|i| i.to_le_bytes()).fold(0xcbf2_9ce4_8422_2325, |h, b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

#[test]
fn triangulations_are_those_of_the_edge_map_flips() {
    // Fingerprints of every test shape's triangulation at 10^3 to 10^5 corners as the sweep of
    // b6fe885 made them (Lawson flips on an edge hash map): the flips on triangle adjacency
    // arrays must give the same triangles, corner order included.
    let want: [[u64; 6]; 3] = [
        [0x5b58f2861ea1b5c2, 0x75d879b47016ea5f, 0xa0371b7ef081d6cf, 0x929b06fb3f0526d9, 0xa2ac6112aa389d51, 0x657a46127cf12b7a],
        [0x9c818e23bee401e6, 0xad76ab5cc00de8cd, 0x1d165541c07ec4e1, 0x7c77afb4835f1c3f, 0x71bbfd35ef6766f3, 0xe86f5096a6d95c12],
        [0xd531d09ddb5be827, 0x151f45705b5f9229, 0xbf00e2f4a6d93127, 0xc18bedd7f985673a, 0x770c63d44bd0885f, 0xb332ce8864566ae8],
    ];
    let mut got = [[0u64; 6]; 3];
    for (row, n) in [1_000usize, 10_000, 100_000].into_iter().enumerate() {
        for (col, (_, pts)) in shapes(n).into_iter().enumerate() {
            let (pos, corners) = tilted(&pts);
            got[row][col] = fingerprint(&triangulate(&pos, &corners).unwrap());
        }
    }
    assert_eq!(got, want, "fingerprints {got:#x?}");
}

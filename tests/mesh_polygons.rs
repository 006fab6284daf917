//! Big OBJ polygons (8 000 corners, convex and a non-convex star): triangulated into a closed
//! mesh with well-shaped triangles, and converted to the level set of the analytic prism.

use glam::{DVec2, DVec3};
use nimbus::levelset::{LevelSetParams, mesh_to_level_set};
use nimbus::mesh::polygon::triangulate;
use nimbus::mesh::{ObjMesh, ObjOptions, load_obj_str};
use std::fmt::Write;
use std::path::Path;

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
        let ls = mesh_to_level_set(&m.mesh, &LevelSetParams::with_resolution(64)).unwrap();
        ls.validate().unwrap();
        let h = ls.voxel_size();
        let (mut active, mut worst) = (0u64, 0f64);
        for v in ls.field.data_window().iter() {
            let got = ls.field.value(v) as f64;
            let p = ls.grid.voxel_centre(v);
            let d2 = match name {
                // The inscribed 8 000-gon is within 1e-7 of the circle.
                "circle" => (DVec2::new(p.x, p.y) - OFF).length() - 1.0,
                _ => polygon_sdf(&corners, DVec2::new(p.x, p.y)),
            };
            let want = prism_sdf(d2, p.z);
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
    assert_eq!(triangulate(&mut pos, &[0, 1, 2, 3]), vec![[0, 1, 2], [0, 2, 3]]);
    // A dart (reflex corner 3): the fan from corner 0 would cover the notch; ear clipping
    // keeps the area and the orientation.
    pos.push(DVec3::new(0.5, 0.2, 0.0));
    let t = triangulate(&mut pos, &[0, 1, 2, 4]);
    let signed = |t: &[u32; 3]| {
        let [a, b, c] = t.map(|i| pos[i as usize]);
        (b - a).cross(c - a).z / 2.0
    };
    let total: f64 = t.iter().map(signed).sum();
    assert!(t.iter().all(|t| signed(t) > 0.0), "{t:?}");
    assert!((total - 0.35).abs() < 1e-12, "area {total}");
    // Fewer than three corners: nothing; a polygon without area: the fan (dropped later).
    assert!(triangulate(&mut pos, &[0, 1]).is_empty());
    let line = [0u32, 1, 0, 1];
    assert_eq!(triangulate(&mut pos, &line).len(), 2);
}


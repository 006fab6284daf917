//! Triangulation-only figures for big n-gons (issue 15): `mesh::polygon::triangulate` on
//! polygons of 10³…10⁶ corners, in process. Prints per shape and size the wall time (best of
//! 3), the sweep's predicate evaluations (its work, counted) and work / (n log2 n).
//! Usage: `cargo run --release --example ngon_triangulation [MAX_CORNERS]` (`NGON_ONLY=comb`
//! runs the shapes whose name contains `comb`).

use glam::{DVec2, DVec3};
use nimbus::mesh::polygon::{triangulate, triangulate_counting};
use std::f64::consts::TAU;
use std::time::Instant;

#[path = "../tests/common/ngon_shapes.rs"]
mod ngon_shapes;

fn ring(n: usize, r: impl Fn(usize) -> f64, sx: f64) -> Vec<DVec2> {
    (0..n)
        .map(|i| {
            let a = TAU * i as f64 / n as f64;
            DVec2::new(sx * r(i) * a.cos(), r(i) * a.sin())
        })
        .collect()
}

/// The 16-pointed star (radii 1, 0.5) with each edge cut into n / 32 collinear pieces.
fn collinear_star(n: usize) -> Vec<DVec2> {
    let c = ring(32, |k| if k % 2 == 0 { 1.0 } else { 0.5 }, 1.0);
    let per = n / 32;
    (0..32).flat_map(|k| (0..per).map(move |j| (k, j))).map(|(k, j)| c[k] + (c[(k + 1) % 32] - c[k]) * (j as f64 / per as f64)).collect()
}

/// A comb of n / 4 teeth (the tests' axis-aligned comb).
fn comb(n: usize) -> Vec<DVec2> {
    ngon_shapes::comb(n / 4)
}

/// A circle of n / 2 corners with a circular hole of n / 2 − 2 corners joined to it by a bridge
/// edge walked both ways (each end corner visited twice).
fn keyhole(n: usize) -> Vec<DVec2> {
    let (a, b) = (n / 2, n / 2 - 2);
    let mut p: Vec<DVec2> = (0..=a).map(|i| DVec2::from_angle(TAU * (i % a) as f64 / a as f64)).collect();
    p.extend((0..=b).map(|i| 0.5 * DVec2::from_angle(-TAU * (i % b) as f64 / b as f64)));
    p
}

/// Makes an outline of about `n` corners.
type Outline = Box<dyn Fn(usize) -> Vec<DVec2>>;

fn main() {
    let max: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(1_000_000);
    let shapes: Vec<(&str, Outline, usize)> = vec![
        ("convex (circle)", Box::new(|n| ring(n, |_| 1.0, 1.0)), max),
        ("spiky star (radii 1, 0.6)", Box::new(|n| ring(n, |i| if i % 2 == 0 { 1.0 } else { 0.6 }, 1.0)), max),
        ("16-star, collinear runs", Box::new(collinear_star), max),
        ("comb", Box::new(comb), max),
        ("comb, turned 0.1 rad", Box::new(|n| comb(n).into_iter().map(|p| DVec2::new(p.x * 0.1f64.cos() - p.y * 0.1f64.sin(), p.x * 0.1f64.sin() + p.y * 0.1f64.cos())).collect()), max),
        // The constrained Delaunay triangulation's worst case (branch `ngon`): the spiky star
        // squeezed to an ellipse (x × 0.8), whose Delaunay edges run across many spikes.
        ("spiky ellipse", Box::new(|n| ring(n, |i| if i % 2 == 0 { 1.0 } else { 0.6 }, 0.8)), max),
        ("keyhole (circle, hole, bridge)", Box::new(keyhole), max),
    ];
    println!("| polygon | corners | ms | predicate evaluations | per n log2 n |");
    println!("|---|---|---|---|---|");
    let only = std::env::var("NGON_ONLY").unwrap_or_default();
    for (name, make, top) in &shapes {
        if !name.contains(only.as_str()) {
            continue;
        }
        let mut n = 1000;
        while n <= *top {
            let pts = make(n);
            let pos: Vec<DVec3> = pts.iter().map(|p| DVec3::new(p.x + 3.0, p.y - 2.0, 0.5)).collect();
            let corners: Vec<u32> = (0..pts.len() as u32).collect();
            // Time the uncounted path (best of 3), count on the counted one.
            let mut best = f64::INFINITY;
            for _ in 0..3 {
                let t = Instant::now();
                let tris = triangulate(&pos, &corners).expect("simple polygon");
                best = best.min(t.elapsed().as_secs_f64());
                assert_eq!(tris.len(), pts.len() - 2);
            }
            let (_, work) = triangulate_counting(&pos, &corners);
            let m = pts.len() as f64;
            println!("| {name} | {} | {:.1} | {work} | {:.1} |", pts.len(), best * 1e3, work as f64 / (m * m.log2()));
            n *= if *top < max { 3 } else { 10 };
            if *top < max && n > 1000 && n < 3000 { n = 3000; }
        }
    }
}

//! Polygon outlines shared by `tests/mesh_polygons.rs` and `examples/ngon_triangulation.rs`.

use glam::DVec2;

/// An axis-aligned comb of `k` teeth (height 1, width 0.5/k) on a 1 × 0.1 back: 4k + 3 corners,
/// 2k − 1 reflex, every tooth tip at one y and every gap at another (exact ties); quadratic for
/// branch `ngon` (80 s at 10^6 corners).
pub fn comb(k: usize) -> Vec<DVec2> {
    let mut p = vec![DVec2::new(0.0, -0.1), DVec2::new(1.0, -0.1)];
    for j in (0..k).rev() {
        let (x0, x1) = ((j as f64 + 0.5) / k as f64, (j + 1) as f64 / k as f64);
        p.extend([DVec2::new(x1, 0.0), DVec2::new(x1, 1.0), DVec2::new(x0, 1.0), DVec2::new(x0, 0.0)]);
    }
    p.push(DVec2::new(0.0, 0.0));
    p
}


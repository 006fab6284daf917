//! Rasterization primitives: density functions with world-space bounds, sampled at voxel centres
//! (PVR's rasterization layer). Each primitive's bounds are padded by the largest displacement its
//! noise can make, so the modeler never clips one.
//!
//! Spaces: a sphere-based primitive's local space is `ls_p = (ws_p − centre) / radius` (so the
//! primitive's surface is `|ls_p| = 1`) and its noise space is local space. A line's noise space
//! is its local frame (tangent, normal, binormal) in units of the local radius, with the arc
//! length as the tangent coordinate.
//!
//! Edges are filtered over the voxel: the step from density to 0 is a linear ramp one voxel wide
//! (`filter width = voxel size`), centred on the surface, so the same primitive rasterized at any
//! resolution holds the same mass to first order and never aliases its edge.

use super::noise::{Fractal, FractalParams};
use glam::DVec3;

/// A rasterization primitive: density at a world point, and the world box outside which it is 0.
pub trait Primitive: Send + Sync {
    /// World-space box `(lo, hi)` outside which the density is exactly 0 (displacement and the
    /// edge filter of a buffer of voxel size `voxel` included).
    fn world_bounds(&self, voxel: f64) -> (DVec3, DVec3);
    /// Density at world point `ws_p` for a buffer of voxel edge `voxel` (world units); ≥ 0.
    fn density(&self, ws_p: DVec3, voxel: f64) -> f64;
}

/// `1` inside, `0` outside, a linear ramp of width `w` centred on `d = 0` (`d` signed distance,
/// negative inside).
#[inline]
fn ramp(d: f64, w: f64) -> f64 {
    if w <= 0.0 {
        return if d < 0.0 { 1.0 } else { 0.0 };
    }
    (0.5 - d / w).clamp(0.0, 1.0)
}

/// A sphere of constant density with a one-voxel filtered edge.
#[derive(Clone, Debug, PartialEq)]
pub struct Sphere {
    /// World-space centre.
    pub centre: DVec3,
    /// Radius, world units (> 0).
    pub radius: f64,
    /// Density inside (≥ 0).
    pub density: f64,
}

impl Primitive for Sphere {
    fn world_bounds(&self, voxel: f64) -> (DVec3, DVec3) {
        let r = self.radius + voxel;
        (self.centre - r, self.centre + r)
    }
    fn density(&self, ws_p: DVec3, voxel: f64) -> f64 {
        self.density * ramp((ws_p - self.centre).length() - self.radius, voxel)
    }
}

/// A solid-noise point: `density · max(0, (1 − |ls_p|) + fbm(ls_p))`, the noise windowed by the
/// sphere (non-zero up to `amplitude` radii beyond it).
#[derive(Clone, Debug)]
pub struct NoisePoint {
    /// World-space centre.
    pub centre: DVec3,
    /// Radius, world units (> 0).
    pub radius: f64,
    /// Density scale (≥ 0).
    pub density: f64,
    /// The fractal (its amplitude in local units).
    pub noise: Fractal,
}

impl Primitive for NoisePoint {
    fn world_bounds(&self, voxel: f64) -> (DVec3, DVec3) {
        let r = self.radius * (1.0 + self.noise.max_amplitude()) + voxel;
        (self.centre - r, self.centre + r)
    }
    fn density(&self, ws_p: DVec3, voxel: f64) -> f64 {
        let ls = (ws_p - self.centre) / self.radius;
        let window = 1.0 - ls.length();
        if window + self.noise.max_amplitude() <= 0.0 {
            return 0.0;
        }
        self.density * (window + self.noise.eval(ls, voxel / self.radius)).max(0.0)
    }
}

/// A pyroclastic point: the sphere's distance displaced outward by `|fbm|` (3D: at the point,
/// overhangs possible; 2D: at the point projected onto the sphere, no overhangs), thresholded
/// with a one-voxel ramp.
#[derive(Clone, Debug)]
pub struct PyroclasticPoint {
    /// World-space centre.
    pub centre: DVec3,
    /// Radius of the undisplaced sphere, world units (> 0).
    pub radius: f64,
    /// Density inside (≥ 0).
    pub density: f64,
    /// The displacement fractal (amplitude in radii).
    pub noise: Fractal,
    /// Displace along the normal only (noise looked up on the unit sphere).
    pub displace_2d: bool,
}

impl Primitive for PyroclasticPoint {
    fn world_bounds(&self, voxel: f64) -> (DVec3, DVec3) {
        let r = self.radius * (1.0 + self.noise.max_amplitude()) + voxel;
        (self.centre - r, self.centre + r)
    }
    fn density(&self, ws_p: DVec3, voxel: f64) -> f64 {
        let ls = (ws_p - self.centre) / self.radius;
        let len = ls.length();
        let d = len - 1.0;
        let w = voxel / self.radius;
        // Outside the largest displacement plus the ramp, or deep inside: no noise needed.
        if d - self.noise.max_amplitude() >= 0.5 * w {
            return 0.0;
        }
        if d <= -0.5 * w {
            return self.density;
        }
        let ns = if self.displace_2d && len > 0.0 { ls / len } else { ls };
        let disp = self.noise.eval(ns, w).abs();
        self.density * ramp(d - disp, w)
    }
}

/// A pyroclastic line: a polyline with per-vertex radius and density; the distance to the closest
/// point of the line, in units of the local radius, is displaced by `|fbm|` looked up at
/// `s·T + offset/r` (s the arc length in radii along the segment's tangent T, offset the vector
/// from the closest point), a frame that moves with the line.
#[derive(Clone, Debug)]
pub struct PyroclasticLine {
    /// Vertices: world position, radius (> 0), density (≥ 0).
    pub vertices: Vec<(DVec3, f64, f64)>,
    /// The displacement fractal (amplitude in local radii).
    pub noise: Fractal,
    /// Cumulative arc length at each vertex, world units.
    arc: Vec<f64>,
    max_radius: f64,
}

impl PyroclasticLine {
    /// A line through `vertices` (at least 2; radii > 0) with displacement `noise`.
    pub fn new(vertices: Vec<(DVec3, f64, f64)>, noise: Fractal) -> Result<Self, String> {
        if vertices.len() < 2 {
            return Err(format!("a line needs at least 2 vertices, got {}", vertices.len()));
        }
        for (i, (p, r, d)) in vertices.iter().enumerate() {
            if !p.is_finite() || !(*r > 0.0 && r.is_finite()) || !(*d >= 0.0 && d.is_finite()) {
                return Err(format!("vertex {}: position must be finite, radius positive, density ≥ 0 (got {p}, {r}, {d})", i + 1));
            }
        }
        let mut arc = vec![0.0];
        for w in vertices.windows(2) {
            arc.push(arc.last().copied().unwrap_or(0.0) + (w[1].0 - w[0].0).length());
        }
        let max_radius = vertices.iter().map(|v| v.1).fold(0.0, f64::max);
        Ok(PyroclasticLine { vertices, noise, arc, max_radius })
    }

    /// Closest point parameters: `(distance, segment, t ∈ [0,1], offset vector)`.
    fn closest(&self, ws_p: DVec3) -> (f64, usize, f64, DVec3) {
        let mut best = (f64::INFINITY, 0, 0.0, DVec3::ZERO);
        for (i, w) in self.vertices.windows(2).enumerate() {
            let (a, b) = (w[0].0, w[1].0);
            let ab = b - a;
            let l2 = ab.length_squared();
            let t = if l2 > 0.0 { ((ws_p - a).dot(ab) / l2).clamp(0.0, 1.0) } else { 0.0 };
            let off = ws_p - (a + ab * t);
            let d = off.length();
            if d < best.0 {
                best = (d, i, t, off);
            }
        }
        best
    }
}

impl Primitive for PyroclasticLine {
    fn world_bounds(&self, voxel: f64) -> (DVec3, DVec3) {
        let pad = self.max_radius * (1.0 + self.noise.max_amplitude()) + voxel;
        let (mut lo, mut hi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
        for (p, _, _) in &self.vertices {
            lo = lo.min(*p - pad);
            hi = hi.max(*p + pad);
        }
        (lo, hi)
    }
    fn density(&self, ws_p: DVec3, voxel: f64) -> f64 {
        let (dist, i, t, off) = self.closest(ws_p);
        let (v0, v1) = (self.vertices[i], self.vertices[i + 1]);
        let r = v0.1 + (v1.1 - v0.1) * t;
        let dens = v0.2 + (v1.2 - v0.2) * t;
        let d = dist / r - 1.0;
        let w = voxel / r;
        if d - self.noise.max_amplitude() >= 0.5 * w {
            return 0.0;
        }
        // Noise space: arc length and the offset across the line, both in local radii.
        let s = (self.arc[i] + (self.arc[i + 1] - self.arc[i]) * t) / r;
        let tangent = (v1.0 - v0.0).normalize_or_zero();
        let across = off - tangent * off.dot(tangent);
        let ns = tangent * s + across / r;
        let disp = self.noise.eval(ns, w).abs();
        dens * ramp(d - disp, w)
    }
}

/// Build a fractal from `params`, naming the primitive in the error.
pub fn fractal(params: FractalParams) -> Result<Fractal, String> {
    Fractal::new(params)
}

/// A level set (signed distances in world units, negative inside, e.g. a mesh converted with
/// `levelset::mesh_to_level_set`) whose surface is displaced outward by `|fbm|` (amplitude in
/// world units, noise looked up at the world point scaled by `1/noise_scale`), as fog: density 1
/// inside the displaced surface with a one-voxel ramp. The level set's band must reach the
/// largest displacement plus a voxel outside the surface.
#[derive(Clone, Debug)]
pub struct LevelSetPrimitive {
    /// The signed distance field, placed by its mapping (must be linear).
    pub sdf: crate::field::SparseField<f32>,
    /// Density inside (≥ 0).
    pub density: f64,
    /// Displacement noise (amplitude in world units).
    pub noise: Fractal,
    /// World length of one noise-space unit.
    pub noise_scale: f64,
    world_to_voxel: glam::DMat4,
    bounds: (DVec3, DVec3),
}

impl LevelSetPrimitive {
    /// The displaced level set of `sdf` (linear mapping, active voxels); errors name the problem.
    pub fn new(sdf: crate::field::SparseField<f32>, density: f64, noise: Fractal, noise_scale: f64) -> Result<Self, String> {
        let m = sdf.mapping().voxel_to_world_matrix().ok_or("the level set's transform is not linear")?;
        let bbox = sdf.active_bbox();
        if bbox.is_empty() {
            return Err("the level set has no active voxels".into());
        }
        if !(noise_scale > 0.0 && noise_scale.is_finite()) || !(density >= 0.0 && density.is_finite()) {
            return Err(format!("noise_scale {noise_scale} must be positive and density {density} ≥ 0"));
        }
        let (lo, hi) = bbox.cont_bounds();
        let (mut a, mut b) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
        for c in crate::geom::box_corners(lo, hi) {
            let w = m.transform_point3(c);
            a = a.min(w);
            b = b.max(w);
        }
        let pad = noise.max_amplitude();
        Ok(LevelSetPrimitive { sdf, density, noise, noise_scale, world_to_voxel: m.inverse(), bounds: (a - pad, b + pad) })
    }
}

impl Primitive for LevelSetPrimitive {
    fn world_bounds(&self, voxel: f64) -> (DVec3, DVec3) {
        (self.bounds.0 - voxel, self.bounds.1 + voxel)
    }
    fn density(&self, ws_p: DVec3, voxel: f64) -> f64 {
        let vs = self.world_to_voxel.transform_point3(ws_p);
        let phi = self.sdf.sample(vs, crate::field::Interpolation::Trilinear, crate::field::Outside::Background) as f64;
        if phi - self.noise.max_amplitude() >= 0.5 * voxel {
            return 0.0;
        }
        let disp = self.noise.eval(ws_p / self.noise_scale, voxel / self.noise_scale).abs();
        self.density * ramp(phi - disp, voxel)
    }
}

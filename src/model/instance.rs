//! Instancers (PVR's instantiation layer): primitives that scatter points — deterministically,
//! each point a hash of the seed and its index — displace them with vector noise, modulate their
//! mass with scalar noise, and hand them to the splatter.

use super::noise::Fractal;
use super::points::PointCloud;
use glam::DVec3;
use rayon::prelude::*;

/// SplitMix64 finaliser.
#[inline]
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[inline]
fn unit(h: u64) -> f64 {
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Points scattered in a ball (or on its surface), displaced and modulated by noise.
#[derive(Clone, Debug)]
pub struct SphereInstancer {
    /// World centre.
    pub centre: DVec3,
    /// Radius, world units (> 0).
    pub radius: f64,
    /// Number of points.
    pub count: u64,
    /// Scatter on the sphere's surface instead of in its volume.
    pub surface: bool,
    /// Mass of each point before modulation.
    pub mass: f64,
    /// Seed of the scatter.
    pub seed: u64,
    /// Vector noise displacing each point (amplitude in radii), if any.
    pub displacement: Option<Fractal>,
    /// Scalar noise modulating each point's mass by `max(0, 1 + noise)`, if any.
    pub modulation: Option<Fractal>,
    /// Velocity given to every point, world units per second.
    pub velocity: DVec3,
}

/// Largest point count an instancer makes in one go.
pub const MAX_POINTS: u64 = 1 << 32;

impl SphereInstancer {
    /// The `i`-th point: position and mass.
    #[inline]
    pub fn point(&self, i: u64) -> (DVec3, f64) {
        let h = mix(self.seed ^ mix(i));
        let (u, v, w) = (unit(mix(h ^ 1)), unit(mix(h ^ 2)), unit(mix(h ^ 3)));
        let z = 2.0 * u - 1.0;
        let phi = std::f64::consts::TAU * v;
        let s = (1.0 - z * z).max(0.0).sqrt();
        let dir = DVec3::new(s * phi.cos(), s * phi.sin(), z);
        let r = if self.surface { 1.0 } else { w.cbrt() };
        let mut ls = dir * r;
        if let Some(d) = &self.displacement {
            ls += d.eval_vec(ls, 0.0);
        }
        let m = match &self.modulation {
            Some(n) => self.mass * (1.0 + n.eval(ls, 0.0)).max(0.0),
            None => self.mass,
        };
        (self.centre + ls * self.radius, m)
    }

    /// All points, made in parallel (the same for any thread count).
    pub fn points(&self) -> Result<PointCloud, String> {
        if self.count == 0 || self.count > MAX_POINTS {
            return Err(format!("instancer count {}: must be 1 to {MAX_POINTS}", self.count));
        }
        if !(self.radius > 0.0 && self.radius.is_finite()) || !self.centre.is_finite() || !(self.mass >= 0.0 && self.mass.is_finite()) || !self.velocity.is_finite() {
            return Err("instancer: centre and velocity must be finite, radius positive, mass ≥ 0".into());
        }
        let (p, m): (Vec<DVec3>, Vec<f64>) = (0..self.count).into_par_iter().map(|i| self.point(i)).unzip();
        let v = (self.velocity != DVec3::ZERO).then(|| vec![self.velocity; p.len()]);
        Ok(PointCloud { p, v, pscale: None, density: Some(m), cd: None })
    }
}

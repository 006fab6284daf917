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
        (self.centre + ls * self.radius, modulated(self.mass, &self.modulation, ls))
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

/// A uniform point of the unit ball from three uniforms.
#[inline]
fn in_ball(u: f64, v: f64, w: f64) -> DVec3 {
    let z = 2.0 * u - 1.0;
    let phi = std::f64::consts::TAU * v;
    let s = (1.0 - z * z).max(0.0).sqrt();
    DVec3::new(s * phi.cos(), s * phi.sin(), z) * w.cbrt()
}

/// The index `k` with `cum[k] ≤ x < cum[k + 1]` of a non-decreasing table starting at 0.
#[inline]
fn pick(cum: &[f64], x: f64) -> usize {
    cum.partition_point(|c| *c <= x).clamp(1, cum.len() - 1) - 1
}

/// The shared checks of the instancers.
/// `mass · max(0, 1 + noise(p))` with a modulation noise, `mass` without.
#[inline]
fn modulated(mass: f64, modulation: &Option<Fractal>, p: DVec3) -> f64 {
    match modulation {
        Some(n) => mass * (1.0 + n.eval(p, 0.0)).max(0.0),
        None => mass,
    }
}

fn check_common(what: &str, count: u64, mass: f64, velocity: DVec3) -> Result<(), String> {
    if count == 0 || count > MAX_POINTS {
        return Err(format!("{what}: count {count} must be 1 to {MAX_POINTS}"));
    }
    if !(mass >= 0.0 && mass.is_finite()) {
        return Err(format!("{what}: mass {mass} must be finite and ≥ 0"));
    }
    if !velocity.is_finite() {
        return Err(format!("{what}: velocity {velocity} must be finite"));
    }
    Ok(())
}

/// Points and masses made in parallel from a per-index function (the same for any thread count).
fn cloud(count: u64, velocity: DVec3, f: impl Fn(u64) -> (DVec3, f64) + Sync + Send) -> PointCloud {
    let (p, m): (Vec<DVec3>, Vec<f64>) = (0..count).into_par_iter().map(f).unzip();
    let v = (velocity != DVec3::ZERO).then(|| vec![velocity; p.len()]);
    PointCloud { p, v, pscale: None, density: Some(m), cd: None }
}

/// Points scattered along a polyline with a radius per vertex (PVR's curve instancer): point `i`
/// is uniform in arc length, then uniform in the ball of the local radius (linear between
/// vertices) around that point of the curve; displaced by vector noise (amplitude in local radii,
/// evaluated at the world position) and its mass modulated by `max(0, 1 + noise)`.
#[derive(Clone, Debug)]
pub struct CurveInstancer {
    /// Vertices (at least 2, finite, not all at one place).
    pub vertices: Vec<DVec3>,
    /// Radius per vertex, world units (finite, ≥ 0, one per vertex).
    pub radius: Vec<f64>,
    /// Number of points.
    pub count: u64,
    /// Mass of each point before modulation.
    pub mass: f64,
    /// Seed of the scatter.
    pub seed: u64,
    /// Vector noise displacing each point (amplitude in local radii), if any.
    pub displacement: Option<Fractal>,
    /// Scalar noise modulating each point's mass by `max(0, 1 + noise)`, if any.
    pub modulation: Option<Fractal>,
    /// Velocity given to every point, world units per second.
    pub velocity: DVec3,
}

impl CurveInstancer {
    /// Check the curve and return the cumulative arc length at each vertex.
    fn lengths(&self) -> Result<Vec<f64>, String> {
        let n = self.vertices.len();
        if n < 2 {
            return Err(format!("curve instancer: {n} vertices, give at least 2"));
        }
        if self.radius.len() != n {
            return Err(format!("curve instancer: {} radii for {n} vertices (give one per vertex)", self.radius.len()));
        }
        if let Some(k) = self.vertices.iter().position(|p| !p.is_finite()) {
            return Err(format!("curve instancer: vertex {} is {} (must be finite)", k + 1, self.vertices[k]));
        }
        if let Some(k) = self.radius.iter().position(|r| !(*r >= 0.0 && r.is_finite())) {
            return Err(format!("curve instancer: radius {} of vertex {} must be finite and ≥ 0", self.radius[k], k + 1));
        }
        check_common("curve instancer", self.count, self.mass, self.velocity)?;
        let mut cum = vec![0.0];
        for w in self.vertices.windows(2) {
            cum.push(cum.last().copied().unwrap_or(0.0) + (w[1] - w[0]).length());
        }
        let total = cum[n - 1];
        if !(total > 0.0 && total.is_finite()) {
            return Err(format!("curve instancer: the curve's length is {total} (its vertices must not all coincide)"));
        }
        Ok(cum)
    }

    /// The `i`-th point (position, mass), given the cumulative lengths of [`Self::lengths`].
    #[inline]
    fn point_on(&self, cum: &[f64], i: u64) -> (DVec3, f64) {
        let h = mix(self.seed ^ mix(i));
        let s = unit(mix(h ^ 4)) * cum[cum.len() - 1];
        let k = pick(cum, s);
        let seg = cum[k + 1] - cum[k];
        let t = if seg > 0.0 { ((s - cum[k]) / seg).clamp(0.0, 1.0) } else { 0.0 };
        let axis = self.vertices[k].lerp(self.vertices[k + 1], t);
        let r = self.radius[k] + (self.radius[k + 1] - self.radius[k]) * t;
        let mut ws = axis + in_ball(unit(mix(h ^ 1)), unit(mix(h ^ 2)), unit(mix(h ^ 3))) * r;
        if let Some(d) = &self.displacement {
            ws += d.eval_vec(ws, 0.0) * r;
        }
        (ws, modulated(self.mass, &self.modulation, ws))
    }

    /// The `i`-th point: position and mass.
    pub fn point(&self, i: u64) -> Result<(DVec3, f64), String> {
        Ok(self.point_on(&self.lengths()?, i))
    }

    /// All points, made in parallel (the same for any thread count).
    pub fn points(&self) -> Result<PointCloud, String> {
        let cum = self.lengths()?;
        Ok(cloud(self.count, self.velocity, |i| self.point_on(&cum, i)))
    }
}

/// Points scattered on a triangle mesh (PVR's surface instancer): point `i` picks a triangle with
/// probability proportional to its area, a uniform point on it, and an offset along the
/// triangle's normal uniform in `[−thickness/2, thickness/2]`; then displaced by vector noise
/// (amplitude in world units, at the world position) and its mass modulated by
/// `max(0, 1 + noise)`.
#[derive(Clone, Debug)]
pub struct SurfaceInstancer {
    /// The mesh (e.g. from [`crate::mesh::load_obj`]).
    pub mesh: crate::mesh::TriMesh,
    /// Thickness of the shell along the normals, world units (finite, ≥ 0).
    pub thickness: f64,
    /// Number of points.
    pub count: u64,
    /// Mass of each point before modulation.
    pub mass: f64,
    /// Seed of the scatter.
    pub seed: u64,
    /// Vector noise displacing each point (amplitude in world units), if any.
    pub displacement: Option<Fractal>,
    /// Scalar noise modulating each point's mass by `max(0, 1 + noise)`, if any.
    pub modulation: Option<Fractal>,
    /// Velocity given to every point, world units per second.
    pub velocity: DVec3,
}

impl SurfaceInstancer {
    /// Check the mesh and return the cumulative area at each triangle (length triangles + 1).
    fn areas(&self) -> Result<Vec<f64>, String> {
        if self.mesh.triangles.is_empty() {
            return Err("surface instancer: the mesh has no triangles".into());
        }
        if let Some(k) = self.mesh.positions.iter().position(|p| !p.is_finite()) {
            return Err(format!("surface instancer: mesh vertex {} is {} (must be finite)", k + 1, self.mesh.positions[k]));
        }
        let nv = self.mesh.positions.len();
        if let Some(t) = self.mesh.triangles.iter().position(|t| t.iter().any(|&v| v as usize >= nv)) {
            return Err(format!("surface instancer: triangle {} refers to a vertex beyond the {nv} the mesh has", t + 1));
        }
        if !(self.thickness >= 0.0 && self.thickness.is_finite()) {
            return Err(format!("surface instancer: thickness {} must be finite and ≥ 0", self.thickness));
        }
        check_common("surface instancer", self.count, self.mass, self.velocity)?;
        let mut cum = Vec::with_capacity(self.mesh.triangles.len() + 1);
        cum.push(0.0);
        for t in 0..self.mesh.triangles.len() {
            let [a, b, c] = self.mesh.triangle(t);
            cum.push(cum[t] + 0.5 * (b - a).cross(c - a).length());
        }
        let total = cum[cum.len() - 1];
        if !(total > 0.0 && total.is_finite()) {
            return Err(format!("surface instancer: the mesh's area is {total} (every triangle is degenerate)"));
        }
        Ok(cum)
    }

    #[inline]
    fn point_on(&self, cum: &[f64], i: u64) -> (DVec3, f64) {
        let h = mix(self.seed ^ mix(i));
        let t = pick(cum, unit(mix(h ^ 4)) * cum[cum.len() - 1]);
        let [a, b, c] = self.mesh.triangle(t);
        // Uniform on the triangle: (1 − √u, √u (1 − v), √u v).
        let (su, v) = (unit(mix(h ^ 1)).sqrt(), unit(mix(h ^ 2)));
        let on = a * (1.0 - su) + b * (su * (1.0 - v)) + c * (su * v);
        let n = (b - a).cross(c - a).normalize_or_zero();
        let mut ws = on + n * ((unit(mix(h ^ 3)) - 0.5) * self.thickness);
        if let Some(d) = &self.displacement {
            ws += d.eval_vec(ws, 0.0);
        }
        (ws, modulated(self.mass, &self.modulation, ws))
    }

    /// The `i`-th point: position and mass.
    pub fn point(&self, i: u64) -> Result<(DVec3, f64), String> {
        Ok(self.point_on(&self.areas()?, i))
    }

    /// All points, made in parallel (the same for any thread count).
    pub fn points(&self) -> Result<PointCloud, String> {
        let cum = self.areas()?;
        Ok(cloud(self.count, self.velocity, |i| self.point_on(&cum, i)))
    }
}

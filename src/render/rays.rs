//! Rays, camera samples, and the ray-generator interface through which a camera plugs into the
//! renderer. There is one camera model, [`crate::camera::Camera`] (field of view in degrees); it is
//! a [`RayGenerator`] whose rays are clipped to its near/far depths.

use crate::camera::Camera;
use glam::{DVec2, DVec3};

/// A world-space ray `origin + t·dir` restricted to `t ∈ [t_min, t_max]` (world units, `dir` unit),
/// at time `time` (frames, within the shutter).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    /// World-space origin.
    pub origin: DVec3,
    /// Unit world-space direction.
    pub dir: DVec3,
    /// Start of the valid parameter range (world units from the origin, ≥ 0).
    pub t_min: f64,
    /// End of the valid parameter range (world units; may be infinite).
    pub t_max: f64,
    /// Time of the ray (frames); shadow rays inherit it from the camera ray.
    pub time: f64,
}

impl Ray {
    /// Ray over `[0, ∞)` at time 0; `dir` is normalised.
    pub fn new(origin: DVec3, dir: DVec3) -> Self {
        Ray { origin, dir: dir.normalize(), t_min: 0.0, t_max: f64::INFINITY, time: 0.0 }
    }
    /// The same ray at time `time` (frames).
    pub fn at_time(self, time: f64) -> Self {
        Ray { time, ..self }
    }
    /// World-space point at parameter `t`.
    #[inline]
    pub fn at(&self, t: f64) -> DVec3 {
        self.origin + self.dir * t
    }
}

/// Where on the film, the lens and the shutter one camera ray is taken.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraSample {
    /// Film position in normalised screen coordinates `[0,1]²`, x right, y **up**: pixel `(px, py)`
    /// of a `w × h` image (row 0 at the top) covers `[px/w, (px+1)/w] × [1−(py+1)/h, 1−py/h]`.
    pub film: DVec2,
    /// Lens position in `[0,1]²` (unused by pinhole and orthographic cameras).
    pub lens: DVec2,
    /// Time in frames, within the shutter interval.
    pub time: f64,
}

impl CameraSample {
    /// A sample at screen point `(sx, sy)`, the lens centre, time 0.
    pub fn at_screen(sx: f64, sy: f64) -> Self {
        CameraSample { film: DVec2::new(sx, sy), lens: DVec2::splat(0.5), time: 0.0 }
    }
}

/// Maps camera samples to world-space rays.
pub trait RayGenerator: Send + Sync {
    /// World-space ray of camera sample `s` (its time is `s.time`).
    fn ray(&self, s: &CameraSample) -> Ray;
    /// Camera depth (world units along the view axis) of the point at parameter `t` of `ray`, a ray
    /// this generator made; the default is the ray distance `t`.
    fn depth(&self, ray: &Ray, t: f64) -> f64 {
        let _ = ray;
        t
    }
    /// Whether [`RayGenerator::ray`] reads [`CameraSample::lens`]; when false the renderer does not
    /// draw lens positions and hands it the lens centre (the default is true).
    fn uses_lens(&self) -> bool {
        true
    }
}

/// Adapter for any closure `(sx, sy) -> (origin, unit dir)`: rays over `[0, ∞)` at the sample's time.
pub struct FnRays<F>(pub F);

impl<F> RayGenerator for FnRays<F>
where
    F: Fn(f64, f64) -> (DVec3, DVec3) + Send + Sync,
{
    fn ray(&self, s: &CameraSample) -> Ray {
        let (o, d) = (self.0)(s.film.x, s.film.y);
        Ray::new(o, d).at_time(s.time)
    }

    fn uses_lens(&self) -> bool {
        false
    }
}

/// The camera's rays, clipped to its `[near, far]` depths along the view axis.
///
/// Perspective: rays start at the eye with `t_min = near / cos θ`, `t_max = far / cos θ` (θ between
/// the ray and the view axis). Orthographic: ray distance equals depth, so the origin moves to the
/// near plane (near may be negative) and `t ∈ [0, far − near]`.
///
/// A moving camera ([`Camera::with_motion`]) makes each ray from its pose at the sample's time.
impl RayGenerator for Camera {
    fn ray(&self, s: &CameraSample) -> Ray {
        if self.is_moving() {
            return RayGenerator::ray(&self.at_time(s.time), s);
        }
        let (o, d) = Camera::ray(self, s.film.x, s.film.y);
        if self.is_perspective() {
            let cos = d.dot(self.ws_view_dir());
            Ray { origin: o, dir: d, t_min: self.near() / cos, t_max: self.far() / cos, time: s.time }
        } else {
            Ray { origin: o + d * self.near(), dir: d, t_min: 0.0, t_max: self.far() - self.near(), time: s.time }
        }
    }

    fn depth(&self, ray: &Ray, t: f64) -> f64 {
        if self.is_moving() {
            return RayGenerator::depth(&self.at_time(ray.time), ray, t);
        }
        if self.is_perspective() { t * ray.dir.dot(self.ws_view_dir()) } else { self.near() + t }
    }

    /// A pinhole (or orthographic) camera: the lens position is never read.
    fn uses_lens(&self) -> bool {
        false
    }
}

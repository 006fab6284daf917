//! Rays and the ray-generator interface through which a camera plugs into the renderer.

use super::error::{RenderError, invalid};
use glam::DVec3;

/// A world-space ray `origin + t·dir` restricted to `t ∈ [t_min, t_max]` (world units, `dir` unit).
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
}

impl Ray {
    /// Ray over `[0, ∞)`; `dir` is normalised.
    pub fn new(origin: DVec3, dir: DVec3) -> Self {
        Ray { origin, dir: dir.normalize(), t_min: 0.0, t_max: f64::INFINITY }
    }
    /// World-space point at parameter `t`.
    #[inline]
    pub fn at(&self, t: f64) -> DVec3 {
        self.origin + self.dir * t
    }
}

/// Maps screen coordinates to world-space rays.
///
/// Screen coordinates are in `[0,1]²`, x to the right, y up; pixel `(px, py)` of a `w × h` image
/// (row 0 at the top) has its centre at `sx = (px+0.5)/w`, `sy = 1 − (py+0.5)/h`.
pub trait RayGenerator: Send + Sync {
    /// World-space ray through screen point `(sx, sy)`.
    fn ray(&self, sx: f64, sy: f64) -> Ray;
}

/// Adapter for any closure `(sx, sy) -> (origin, unit dir)`, e.g. `|x, y| camera.ray(x, y)`.
pub struct FnRays<F>(pub F);

impl<F> RayGenerator for FnRays<F>
where
    F: Fn(f64, f64) -> (DVec3, DVec3) + Send + Sync,
{
    fn ray(&self, sx: f64, sy: f64) -> Ray {
        let (o, d) = (self.0)(sx, sy);
        Ray::new(o, d)
    }
}

/// A simple orthographic view: parallel rays over a `width × height` (world units) rectangle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrthographicRays {
    centre: DVec3,
    right: DVec3,
    up: DVec3,
    dir: DVec3,
}

impl OrthographicRays {
    /// Rays along `forward`, the frame centred at world-space `centre`, `up` roughly up, frame size
    /// `width × height` world units.
    pub fn new(centre: DVec3, forward: DVec3, up: DVec3, width: f64, height: f64) -> Result<Self, RenderError> {
        let f = forward.normalize_or_zero();
        let r = f.cross(up).normalize_or_zero();
        if f == DVec3::ZERO || r == DVec3::ZERO || !f.is_finite() || !r.is_finite() {
            return Err(invalid("forward/up", "must be non-zero and not parallel"));
        }
        if !(width > 0.0 && height > 0.0 && width.is_finite() && height.is_finite()) {
            return Err(invalid("width/height", "must be positive and finite"));
        }
        let u = r.cross(f);
        Ok(OrthographicRays { centre, right: r * width, up: u * height, dir: f })
    }
}

impl RayGenerator for OrthographicRays {
    fn ray(&self, sx: f64, sy: f64) -> Ray {
        let o = self.centre + self.right * (sx - 0.5) + self.up * (sy - 0.5);
        Ray { origin: o, dir: self.dir, t_min: 0.0, t_max: f64::INFINITY }
    }
}

/// Pinhole perspective view (horizontal field of view `fov_x` radians, square pixels).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PerspectiveRays {
    eye: DVec3,
    forward: DVec3,
    right: DVec3,
    up: DVec3,
}

impl PerspectiveRays {
    /// Camera at world-space `eye` looking at `target`, `up` roughly up, horizontal field of view
    /// `fov_x` (radians, in (0, π)), image aspect `width / height`.
    pub fn look_at(eye: DVec3, target: DVec3, up: DVec3, fov_x: f64, aspect: f64) -> Result<Self, RenderError> {
        let f = (target - eye).normalize_or_zero();
        let r = f.cross(up).normalize_or_zero();
        if f == DVec3::ZERO || r == DVec3::ZERO || !f.is_finite() || !r.is_finite() {
            return Err(invalid("eye/target/up", "must give a non-degenerate frame"));
        }
        if !(fov_x > 0.0 && fov_x < std::f64::consts::PI) {
            return Err(invalid("fov_x", format!("{fov_x} is not in (0, π)")));
        }
        if !(aspect > 0.0 && aspect.is_finite()) {
            return Err(invalid("aspect", "must be positive and finite"));
        }
        let half_w = (0.5 * fov_x).tan();
        let u = r.cross(f);
        Ok(PerspectiveRays { eye, forward: f, right: r * (2.0 * half_w), up: u * (2.0 * half_w / aspect) })
    }
}

impl RayGenerator for PerspectiveRays {
    fn ray(&self, sx: f64, sy: f64) -> Ray {
        let d = self.forward + self.right * (sx - 0.5) + self.up * (sy - 0.5);
        Ray::new(self.eye, d)
    }
}

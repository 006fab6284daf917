//! Light sources, all in world space.
//!
//! Units: radiance L is the renderer's unit of "colour" (linear RGB). A light is described by what
//! it delivers at a point:
//! * distant light: `irradiance` E (RGB) on a surface facing the light, i.e. radiance × solid angle
//!   for a light at infinity; the same everywhere (no falloff);
//! * point light: radiant `intensity` I (RGB, per steradian); irradiance at distance r is I / r²;
//! * spot light: a point light whose intensity is scaled by an angular falloff around its axis.
//!
//! In-scattered radiance at a point is `σs · p(cosθ) · E · T_shadow` summed over lights, where E is
//! the irradiance delivered by the light (before shadowing) and T_shadow the transmittance toward it.

use super::error::{RenderError, invalid};
use glam::DVec3;

/// A light source (world space; see the module docs for units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Light {
    /// Light from infinitely far away.
    Distant {
        /// Unit world-space direction pointing *toward* the light.
        direction: DVec3,
        /// Irradiance (RGB) on a surface facing the light.
        irradiance: DVec3,
    },
    /// Isotropic point light.
    Point {
        /// World-space position.
        position: DVec3,
        /// Radiant intensity (RGB per steradian); irradiance falls off as 1/r².
        intensity: DVec3,
    },
    /// Point light restricted to a cone with a smooth edge.
    Spot {
        /// World-space position.
        position: DVec3,
        /// Unit world-space direction the spot shines along.
        axis: DVec3,
        /// Radiant intensity on the axis (RGB per steradian); 1/r² falloff.
        intensity: DVec3,
        /// Half-angle of the cone in radians, in (0, π).
        cone_angle: f64,
        /// Width of the soft edge in radians, in [0, cone_angle]: the falloff is
        /// `1 − smoothstep(cone_angle − soft_edge, cone_angle, angle)`.
        soft_edge: f64,
    },
}

/// What a light delivers at a point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LightSample {
    /// Unit world-space direction from the point toward the light.
    pub to_light: DVec3,
    /// World-space distance to the light (`f64::INFINITY` for a distant light).
    pub distance: f64,
    /// Irradiance (RGB) the light delivers at the point before any shadowing.
    pub irradiance: DVec3,
}

fn check_colour(name: &'static str, c: DVec3) -> Result<(), RenderError> {
    if c.is_finite() && c.cmpge(DVec3::ZERO).all() {
        Ok(())
    } else {
        Err(invalid(name, format!("{c} must be finite and non-negative")))
    }
}

fn unit_dir(name: &'static str, d: DVec3) -> Result<DVec3, RenderError> {
    let n = d.normalize_or_zero();
    if n == DVec3::ZERO || !n.is_finite() {
        return Err(invalid(name, format!("{d} cannot be normalised")));
    }
    Ok(n)
}

/// `smoothstep(e0, e1, x)`: 0 below e0, 1 above e1, cubic Hermite in between.
#[inline]
pub(crate) fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    if x <= e0 {
        return 0.0;
    }
    if x >= e1 {
        return 1.0;
    }
    let t = (x - e0) / (e1 - e0);
    t * t * (3.0 - 2.0 * t)
}

impl Light {
    /// True for a distant light.
    pub fn is_distant(&self) -> bool {
        matches!(self, Light::Distant { .. })
    }
    /// Distant light; `toward_light` (world space) is normalised, `irradiance` is RGB ≥ 0.
    pub fn distant(toward_light: DVec3, irradiance: DVec3) -> Result<Self, RenderError> {
        check_colour("irradiance", irradiance)?;
        Ok(Light::Distant { direction: unit_dir("direction", toward_light)?, irradiance })
    }

    /// Point light at world-space `position` with radiant intensity `intensity` (RGB ≥ 0).
    pub fn point(position: DVec3, intensity: DVec3) -> Result<Self, RenderError> {
        check_colour("intensity", intensity)?;
        if !position.is_finite() {
            return Err(invalid("position", "must be finite"));
        }
        Ok(Light::Point { position, intensity })
    }

    /// Spot light; angles in radians, `cone_angle` ∈ (0, π), `soft_edge` ∈ [0, cone_angle].
    pub fn spot(
        position: DVec3,
        axis: DVec3,
        intensity: DVec3,
        cone_angle: f64,
        soft_edge: f64,
    ) -> Result<Self, RenderError> {
        check_colour("intensity", intensity)?;
        if !position.is_finite() {
            return Err(invalid("position", "must be finite"));
        }
        if !(cone_angle > 0.0 && cone_angle < std::f64::consts::PI) {
            return Err(invalid("cone_angle", format!("{cone_angle} is not in (0, π)")));
        }
        if !(0.0..=cone_angle).contains(&soft_edge) {
            return Err(invalid("soft_edge", format!("{soft_edge} is not in [0, cone_angle]")));
        }
        Ok(Light::Spot { position, axis: unit_dir("axis", axis)?, intensity, cone_angle, soft_edge })
    }

    /// Check a light built directly from the enum (finite, non-negative, unit directions).
    pub fn validate(&self) -> Result<(), RenderError> {
        let rebuilt = match *self {
            Light::Distant { direction, irradiance } => Light::distant(direction, irradiance)?,
            Light::Point { position, intensity } => Light::point(position, intensity)?,
            Light::Spot { position, axis, intensity, cone_angle, soft_edge } => {
                Light::spot(position, axis, intensity, cone_angle, soft_edge)?
            }
        };
        let _ = rebuilt;
        Ok(())
    }

    /// Unshadowed illumination at world-space point `ws_p`; `None` where the light delivers nothing
    /// (outside a spot's cone, or at a point light's own position).
    #[inline]
    pub fn sample(&self, ws_p: DVec3) -> Option<LightSample> {
        match *self {
            Light::Distant { direction, irradiance } => {
                Some(LightSample { to_light: direction, distance: f64::INFINITY, irradiance })
            }
            Light::Point { position, intensity } => point_sample(position, intensity, ws_p),
            Light::Spot { position, axis, intensity, cone_angle, soft_edge } => {
                let s = point_sample(position, intensity, ws_p)?;
                // Angle between the spot axis and the direction from the light to the point.
                let angle = (-s.to_light).dot(axis).clamp(-1.0, 1.0).acos();
                let f = if soft_edge > 0.0 {
                    1.0 - smoothstep(cone_angle - soft_edge, cone_angle, angle)
                } else if angle <= cone_angle {
                    1.0
                } else {
                    0.0
                };
                if f <= 0.0 { None } else { Some(LightSample { irradiance: s.irradiance * f, ..s }) }
            }
        }
    }
}

#[inline]
fn point_sample(position: DVec3, intensity: DVec3, ws_p: DVec3) -> Option<LightSample> {
    let d = position - ws_p;
    let r2 = d.length_squared();
    if !(r2 > 0.0) {
        return None;
    }
    let r = r2.sqrt();
    Some(LightSample { to_light: d / r, distance: r, irradiance: intensity / r2 })
}

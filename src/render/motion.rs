//! Transform motion: a placement given at two or more times (frames), interpolated without
//! shearing: translation and scale linearly, rotation by quaternion slerp (the shortest arc
//! between consecutive keys, so a turn of 180° or more needs intermediate keys). Before the first
//! key and after the last the placement holds still.
//!
//! Volumes use it for object motion ([`crate::render::VoxelVolume::with_motion`]); the camera's
//! rigid motion (`crate::camera::Camera::with_motion`) interpolates its poses the same way.

use super::error::{RenderError, invalid};
use glam::{DMat4, DQuat, DVec3};

/// A placement without shear: `T · R · S` (scale, then rotate, then translate).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Xform {
    /// Translation (world units).
    pub translate: DVec3,
    /// Rotation (unit quaternion).
    pub rotate: DQuat,
    /// Scale per axis (non-zero).
    pub scale: DVec3,
}

impl Xform {
    /// The identity placement.
    pub const IDENTITY: Xform = Xform { translate: DVec3::ZERO, rotate: DQuat::IDENTITY, scale: DVec3::ONE };

    /// Placement from a translation, rotations about X, then Y, then Z (degrees, as the scene's
    /// `rotate`) and a scale.
    pub fn from_trs_degrees(translate: DVec3, rotate_deg: DVec3, scale: DVec3) -> Self {
        let r = rotate_deg * (std::f64::consts::PI / 180.0);
        Xform { translate, rotate: DQuat::from_euler(glam::EulerRot::ZYX, r.z, r.y, r.x), scale }
    }

    /// The affine matrix `T · R · S`.
    pub fn matrix(&self) -> DMat4 {
        DMat4::from_scale_rotation_translation(self.scale, self.rotate, self.translate)
    }

    /// The interpolation between `self` (u = 0) and `b` (u = 1).
    pub fn lerp(&self, b: &Xform, u: f64) -> Xform {
        Xform { translate: self.translate.lerp(b.translate, u), rotate: self.rotate.slerp(b.rotate, u).normalize(), scale: self.scale.lerp(b.scale, u) }
    }
}

/// A placement keyed at two or more strictly increasing times (frames).
#[derive(Clone, Debug, PartialEq)]
pub struct MotionKeys {
    keys: Vec<(f64, Xform)>,
}

/// Index of the segment of `times` (sorted, at least two) holding `t` and the fraction along it,
/// clamped to 0 before the first time and 1 after the last.
pub fn segment(times: impl ExactSizeIterator<Item = f64>, t: f64) -> (usize, f64) {
    let n = times.len();
    let mut prev = f64::NAN;
    for (i, ti) in times.enumerate() {
        if t < ti {
            if i == 0 {
                return (0, 0.0);
            }
            return (i - 1, (t - prev) / (ti - prev));
        }
        prev = ti;
    }
    (n.saturating_sub(2), if n >= 2 { 1.0 } else { 0.0 })
}

impl MotionKeys {
    /// Keys `(time, placement)`: at least two, times finite and strictly increasing, every
    /// component finite, scales non-zero and of the same sign per axis across the keys (a scale
    /// crossing zero would flatten the volume between keys).
    pub fn new(keys: Vec<(f64, Xform)>) -> Result<Self, RenderError> {
        if keys.len() < 2 {
            return Err(invalid("motion", format!("{} key(s): give at least two times", keys.len())));
        }
        for (i, (t, x)) in keys.iter().enumerate() {
            if !t.is_finite() {
                return Err(invalid("motion", format!("key {}: time {t} must be finite", i + 1)));
            }
            if i > 0 && !(*t > keys[i - 1].0) {
                return Err(invalid("motion", format!("key {}: time {t} must be later than key {}'s {}", i + 1, i, keys[i - 1].0)));
            }
            if !x.translate.is_finite() || !x.rotate.is_finite() || !x.scale.is_finite() || x.scale.cmpeq(DVec3::ZERO).any() {
                return Err(invalid("motion", format!("key {} (time {t}): translate/rotate must be finite, scale finite and non-zero", i + 1)));
            }
            if (x.rotate.length() - 1.0).abs() > 1e-6 {
                return Err(invalid("motion", format!("key {} (time {t}): rotation quaternion is not unit", i + 1)));
            }
            if i > 0 && (x.scale * keys[0].1.scale).cmplt(DVec3::ZERO).any() {
                return Err(invalid("motion", format!("key {} (time {t}): scale {} changes sign from key 1's {}", i + 1, x.scale, keys[0].1.scale)));
            }
        }
        Ok(MotionKeys { keys })
    }

    /// The keys.
    pub fn keys(&self) -> &[(f64, Xform)] {
        &self.keys
    }

    /// The placement at time `t` (frames), clamped to the first and last keys.
    pub fn at(&self, t: f64) -> Xform {
        let (i, u) = segment(self.keys.iter().map(|k| k.0), t);
        if u <= 0.0 {
            return self.keys[i].1;
        }
        if u >= 1.0 {
            return self.keys[i + 1].1;
        }
        self.keys[i].1.lerp(&self.keys[i + 1].1, u)
    }

    /// The matrix of the placement at time `t`.
    pub fn matrix_at(&self, t: f64) -> DMat4 {
        self.at(t).matrix()
    }

    /// Times at which a swept region is sampled over `[t0, t1]`: the ends, every key inside and
    /// `per_segment` evenly spaced times in each key segment.
    pub fn sweep_times(&self, t0: f64, t1: f64, per_segment: usize) -> Vec<f64> {
        let mut ts = vec![t0, t1];
        for w in self.keys.windows(2) {
            let (a, b) = (w[0].0.max(t0), w[1].0.min(t1));
            if a <= b {
                for k in 0..=per_segment {
                    ts.push(a + (b - a) * k as f64 / per_segment.max(1) as f64);
                }
            }
        }
        ts.sort_by(f64::total_cmp);
        ts.dedup();
        ts
    }
}

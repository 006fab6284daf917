//! The one camera model: pinhole or orthographic, shared by frustum mappings and the renderer
//! (field of view in degrees). Re-exported at the crate root as `nimbus::camera`.
//!
//! Conventions (the same as OpenVDB's `vdb_render` cameras):
//! * camera space is right-handed; the camera looks down its **−Z** axis with **+Y** up and +X right;
//! * `depth` is the camera-space distance along the view axis (`depth = −z_camera`), world units;
//! * normalised screen coordinates `(sx, sy)` run over `[0,1]²` across the image, x right, y **up**;
//!   `(0.5, 0.5)` is the image centre (on the view axis);
//! * pixel `(px, py)` of a `w × h` image, row 0 at the **top**, has its centre at
//!   `sx = (px + 0.5) / w`, `sy = 1 − (py + 0.5) / h` (see [`pixel_to_screen`]);
//! * `aspect = width / height` of the image, so the frame height is `frame width / aspect`.
//!
//! Camera motion: [`Camera::with_motion`] keys the rigid placement at two or more times (frames);
//! [`Camera::at_time`] interpolates it like `render::motion` does volumes (position linearly,
//! orientation by quaternion slerp along the shortest arc), holding still outside the keys.

use super::MappingError;
use glam::{DMat3, DMat4, DQuat, DVec3, DVec4};
use std::sync::Arc;

/// Tolerance used to decide whether a camera-to-world matrix is rigid (orthonormal, det +1).
const RIGID_TOL: f64 = 1e-9;

/// How the camera projects: perspective (pinhole) or orthographic (parallel).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Projection {
    /// Pinhole camera with horizontal field of view `fov_x_deg` in degrees, in `(0, 180)`.
    Perspective {
        /// Full horizontal field of view, degrees.
        fov_x_deg: f64,
    },
    /// Parallel projection whose frame is `frame_width` world units wide.
    Orthographic {
        /// Full width of the frame, world units.
        frame_width: f64,
    },
}

impl Projection {
    /// Perspective projection from a focal length and horizontal aperture (both mm), as
    /// `vdb_render`: `fov_x = 2·atan(aperture / (2·focal))`.
    pub fn from_focal_length(focal_mm: f64, aperture_mm: f64) -> Result<Self, MappingError> {
        if !(focal_mm.is_finite() && focal_mm > 0.0) {
            return Err(MappingError::BadCamera(format!(
                "focal length {focal_mm} mm must be > 0"
            )));
        }
        if !(aperture_mm.is_finite() && aperture_mm > 0.0) {
            return Err(MappingError::BadCamera(format!(
                "aperture {aperture_mm} mm must be > 0"
            )));
        }
        let fov_x_deg = (2.0 * (aperture_mm / (2.0 * focal_mm)).atan()).to_degrees();
        Ok(Projection::Perspective { fov_x_deg })
    }

    /// Check the projection's parameter (fov in (0,180) degrees, frame width > 0, finite).
    fn validate(&self) -> Result<(), MappingError> {
        match *self {
            Projection::Perspective { fov_x_deg } => {
                if !(fov_x_deg.is_finite() && fov_x_deg > 0.0 && fov_x_deg < 180.0) {
                    return Err(MappingError::BadCamera(format!(
                        "field of view {fov_x_deg} degrees must lie in (0, 180)"
                    )));
                }
            }
            Projection::Orthographic { frame_width } => {
                if !(frame_width.is_finite() && frame_width > 0.0) {
                    return Err(MappingError::BadCamera(format!(
                        "orthographic frame width {frame_width} must be finite and > 0"
                    )));
                }
            }
        }
        Ok(())
    }
}

/// Normalised screen coordinates `(sx, sy)` of the centre of pixel `(px, py)` in a `width × height`
/// image whose row 0 is at the top: `sx = (px+0.5)/width`, `sy = 1 − (py+0.5)/height`.
pub fn pixel_to_screen(px: f64, py: f64, width: u32, height: u32) -> (f64, f64) {
    ((px + 0.5) / width as f64, 1.0 - (py + 0.5) / height as f64)
}

/// A camera: rigid camera-to-world placement, projection, image aspect and near/far clip depths.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    camera_to_world: DMat4,
    world_to_camera: DMat4,
    projection: Projection,
    aspect: f64,
    near: f64,
    far: f64,
    /// `tan(fov_x/2)` of a perspective projection (0 for orthographic), formed once: every camera
    /// ray needs it.
    tan_half_fov: f64,
    /// Keyed poses `(time, position, orientation)`, strictly increasing times; `None`: static.
    motion: Option<Arc<[(f64, DVec3, DQuat)]>>,
}

/// `tan(fov_x/2)` of a perspective projection, 0 for orthographic.
fn tan_half_fov(p: Projection) -> f64 {
    match p {
        Projection::Perspective { fov_x_deg } => (0.5 * fov_x_deg).to_radians().tan(),
        Projection::Orthographic { .. } => 0.0,
    }
}

/// The rigid inverse of a rigid matrix: transpose the rotation, rotate the negated translation.
fn rigid_inverse(m: &DMat4) -> DMat4 {
    let r = DMat3::from_mat4(*m).transpose();
    let t = -(r * m.w_axis.truncate());
    DMat4::from_cols(r.x_axis.extend(0.0), r.y_axis.extend(0.0), r.z_axis.extend(0.0), t.extend(1.0))
}

impl Camera {
    /// Camera from a rigid camera-to-world matrix (glam column-vector convention), a projection,
    /// image aspect (width/height) and near/far clip depths (world units along the view axis).
    ///
    /// Errors: non-finite values, a non-rigid matrix, fov outside (0,180), frame width ≤ 0,
    /// aspect ≤ 0, near ≤ 0 for perspective (near may be 0 or negative for orthographic), far ≤ near.
    pub fn new(
        camera_to_world: DMat4,
        projection: Projection,
        aspect: f64,
        near: f64,
        far: f64,
    ) -> Result<Self, MappingError> {
        if !camera_to_world.is_finite() {
            return Err(MappingError::NonFinite("camera-to-world matrix"));
        }
        if !is_rigid(&camera_to_world) {
            return Err(MappingError::NotRigid);
        }
        projection.validate()?;
        if !(aspect.is_finite() && aspect > 0.0) {
            return Err(MappingError::BadCamera(format!(
                "aspect {aspect} must be finite and > 0"
            )));
        }
        if !near.is_finite() || !far.is_finite() {
            return Err(MappingError::BadNearFar { near, far });
        }
        if matches!(projection, Projection::Perspective { .. }) && near <= 0.0 {
            return Err(MappingError::BadNearFar { near, far });
        }
        if far <= near {
            return Err(MappingError::BadNearFar { near, far });
        }
        let world_to_camera = rigid_inverse(&camera_to_world);
        Ok(Camera {
            camera_to_world,
            world_to_camera,
            projection,
            aspect,
            near,
            far,
            tan_half_fov: tan_half_fov(projection),
            motion: None,
        })
    }

    /// This camera moving through the rigid camera-to-world placements `poses` `(time in frames,
    /// matrix)`: at least two, times finite and strictly increasing, every matrix rigid. Its own
    /// placement stays what [`Camera::camera_to_world`] reports (the pose of the scene file).
    pub fn with_motion(mut self, poses: &[(f64, DMat4)]) -> Result<Self, MappingError> {
        if poses.len() < 2 {
            return Err(MappingError::BadCamera(format!("camera motion has {} key(s): give at least two times", poses.len())));
        }
        let mut keys = Vec::with_capacity(poses.len());
        for (i, (t, m)) in poses.iter().enumerate() {
            if !t.is_finite() || (i > 0 && *t <= poses[i - 1].0) {
                return Err(MappingError::BadCamera(format!("camera motion key {}: time {t} must be finite and later than the key before", i + 1)));
            }
            if !m.is_finite() {
                return Err(MappingError::NonFinite("camera motion matrix"));
            }
            if !is_rigid(m) {
                return Err(MappingError::NotRigid);
            }
            keys.push((*t, m.w_axis.truncate(), DQuat::from_mat3(&DMat3::from_mat4(*m)).normalize()));
        }
        self.motion = Some(keys.into());
        Ok(self)
    }

    /// True when the camera has keyed motion.
    pub fn is_moving(&self) -> bool {
        self.motion.is_some()
    }

    /// The keyed poses' times (frames), empty for a static camera.
    pub fn motion_times(&self) -> Vec<f64> {
        self.motion.as_deref().map_or(Vec::new(), |k| k.iter().map(|p| p.0).collect())
    }

    /// The static camera at time `time` (frames): the interpolated pose of a moving camera (held
    /// at the first or last key outside them), this camera otherwise.
    pub fn at_time(&self, time: f64) -> Camera {
        let Some(k) = self.motion.as_deref() else {
            return self.clone();
        };
        let n = k.len();
        let i = k.iter().position(|p| time < p.0).unwrap_or(n);
        let (pos, rot) = match i {
            0 => (k[0].1, k[0].2),
            i if i == n => (k[n - 1].1, k[n - 1].2),
            i => {
                let (a, b) = (&k[i - 1], &k[i]);
                let u = (time - a.0) / (b.0 - a.0);
                (a.1.lerp(b.1, u), a.2.slerp(b.2, u).normalize())
            }
        };
        let camera_to_world = DMat4::from_rotation_translation(rot, pos);
        Camera {
            camera_to_world,
            world_to_camera: rigid_inverse(&camera_to_world),
            projection: self.projection,
            aspect: self.aspect,
            near: self.near,
            far: self.far,
            tan_half_fov: self.tan_half_fov,
            motion: None,
        }
    }

    /// Camera placed like `vdb_render -rotate rx,ry,rz -translate tx,ty,tz`: rotate by `rotate_deg`
    /// (degrees) about X, then Y, then Z (world axes), then translate by `ws_translate`.
    pub fn from_translate_rotate(
        ws_translate: DVec3,
        rotate_deg: DVec3,
        projection: Projection,
        aspect: f64,
        near: f64,
        far: f64,
    ) -> Result<Self, MappingError> {
        if !ws_translate.is_finite() || !rotate_deg.is_finite() {
            return Err(MappingError::NonFinite("camera translate/rotate"));
        }
        let m = DMat4::from_translation(ws_translate)
            * DMat4::from_rotation_z(rotate_deg.z.to_radians())
            * DMat4::from_rotation_y(rotate_deg.y.to_radians())
            * DMat4::from_rotation_x(rotate_deg.x.to_radians());
        Camera::new(m, projection, aspect, near, far)
    }

    /// Camera at `ws_eye` looking at `ws_target`, its +Y in the plane of the view direction and
    /// `ws_up`. Errors when eye and target coincide or `ws_up` is parallel to the view direction.
    pub fn look_at(
        ws_eye: DVec3,
        ws_target: DVec3,
        ws_up: DVec3,
        projection: Projection,
        aspect: f64,
        near: f64,
        far: f64,
    ) -> Result<Self, MappingError> {
        if !ws_eye.is_finite() || !ws_target.is_finite() || !ws_up.is_finite() {
            return Err(MappingError::NonFinite("look-at eye/target/up"));
        }
        let back = ws_eye - ws_target; // camera +Z points away from the target
        let len = back.length();
        // Relative to the coordinates' own rounding only: a camera 1e15 from the origin looking at
        // a target 100 away is as valid as one at the origin (no absolute tolerance).
        if len.is_nan() || len <= 8.0 * f64::EPSILON * ws_eye.abs().max_element().max(ws_target.abs().max_element()) {
            return Err(MappingError::BadCamera(
                "look-at eye and target coincide".into(),
            ));
        }
        let z = back / len;
        let x = ws_up.cross(z);
        if x.length() <= 1e-12 * ws_up.length().max(f64::MIN_POSITIVE) || ws_up.length() == 0.0 {
            return Err(MappingError::BadCamera(
                "look-at up vector is parallel to the view".into(),
            ));
        }
        let x = x.normalize();
        let y = z.cross(x);
        let m = DMat4::from_cols(
            x.extend(0.0),
            y.extend(0.0),
            z.extend(0.0),
            ws_eye.extend(1.0),
        );
        Camera::new(m, projection, aspect, near, far)
    }

    /// Perspective camera at `ws_eye` looking at `ws_target` with horizontal field of view
    /// `fov_x_deg` (degrees) and image aspect `aspect`, clipping only at depth 1e-9 (near) and
    /// 1e300 (far).
    pub fn perspective(ws_eye: DVec3, ws_target: DVec3, ws_up: DVec3, fov_x_deg: f64, aspect: f64) -> Result<Self, MappingError> {
        Camera::look_at(ws_eye, ws_target, ws_up, Projection::Perspective { fov_x_deg }, aspect, 1e-9, 1e300)
    }

    /// Orthographic camera whose `width × height` (world units) frame is centred at `ws_centre`,
    /// looking along `ws_forward` with `ws_up` roughly up; rays start in the frame's plane.
    pub fn orthographic(ws_centre: DVec3, ws_forward: DVec3, ws_up: DVec3, width: f64, height: f64) -> Result<Self, MappingError> {
        if !(height > 0.0 && height.is_finite()) {
            return Err(MappingError::BadCamera(format!("orthographic frame height {height} must be finite and > 0")));
        }
        let proj = Projection::Orthographic { frame_width: width };
        Camera::look_at(ws_centre, ws_centre + ws_forward, ws_up, proj, width / height, 0.0, 1e300)
    }

    /// Rigid camera-to-world matrix (column-vector convention: `ws_p = M · cs_p`).
    pub fn camera_to_world(&self) -> DMat4 {
        self.camera_to_world
    }

    /// World-to-camera matrix, the inverse of [`Camera::camera_to_world`].
    pub fn world_to_camera(&self) -> DMat4 {
        self.world_to_camera
    }

    /// The camera's projection.
    pub fn projection(&self) -> Projection {
        self.projection
    }

    /// Image aspect ratio, width / height (dimensionless).
    pub fn aspect(&self) -> f64 {
        self.aspect
    }

    /// Near clip depth, world units along the view axis.
    pub fn near(&self) -> f64 {
        self.near
    }

    /// Far clip depth, world units along the view axis.
    pub fn far(&self) -> f64 {
        self.far
    }

    /// World-space position of the camera (the eye for perspective).
    pub fn ws_position(&self) -> DVec3 {
        self.camera_to_world.w_axis.truncate()
    }

    /// Unit world-space view direction (the camera's −Z axis).
    pub fn ws_view_dir(&self) -> DVec3 {
        -self.camera_to_world.z_axis.truncate()
    }

    /// True for a perspective (pinhole) camera.
    pub fn is_perspective(&self) -> bool {
        matches!(self.projection, Projection::Perspective { .. })
    }

    /// Full frame width in world units at camera depth `depth` (constant for orthographic).
    pub fn frame_width_at(&self, depth: f64) -> f64 {
        match self.projection {
            Projection::Perspective { .. } => 2.0 * depth * self.tan_half_fov,
            Projection::Orthographic { frame_width } => frame_width,
        }
    }

    /// Full frame height in world units at camera depth `depth` (`frame_width_at / aspect`).
    pub fn frame_height_at(&self, depth: f64) -> f64 {
        self.frame_width_at(depth) / self.aspect
    }

    /// Camera-space point of screen coordinates `(sx, sy)` at view depth `depth` (world units).
    pub fn screen_to_camera(&self, sx: f64, sy: f64, depth: f64) -> DVec3 {
        let w = self.frame_width_at(depth);
        let h = w / self.aspect;
        DVec3::new((sx - 0.5) * w, (sy - 0.5) * h, -depth)
    }

    /// World-space point of normalised screen coordinates `(sx, sy)` at view depth `depth`.
    pub fn screen_to_world(&self, sx: f64, sy: f64, depth: f64) -> DVec3 {
        self.camera_to_world
            .transform_point3(self.screen_to_camera(sx, sy, depth))
    }

    /// Normalised screen coordinates `(x, y)` and view depth `z` (world units) of world point `ws_p`.
    ///
    /// For a perspective camera, points at depth 0 (in the eye's plane) give non-finite x, y.
    pub fn world_to_screen(&self, ws_p: DVec3) -> DVec3 {
        let cs_p = self.world_to_camera.transform_point3(ws_p);
        let depth = -cs_p.z;
        let w = self.frame_width_at(depth);
        let h = w / self.aspect;
        DVec3::new(cs_p.x / w + 0.5, cs_p.y / h + 0.5, depth)
    }

    /// World-space ray through screen point `(sx, sy)`: `(origin, unit direction)`.
    ///
    /// Perspective: the origin is the eye and the ray reaches depth `d` at distance
    /// `d / dir·view_dir`. Orthographic: the origin lies in the camera's z = 0 plane and the
    /// direction is the view direction, so ray distance equals depth. Clip to `[near, far]` yourself.
    pub fn ray(&self, sx: f64, sy: f64) -> (DVec3, DVec3) {
        match self.projection {
            Projection::Perspective { .. } => {
                let dir = self
                    .camera_to_world
                    .transform_vector3(self.screen_to_camera(sx, sy, 1.0));
                (self.ws_position(), dir.normalize())
            }
            Projection::Orthographic { .. } => {
                (self.screen_to_world(sx, sy, 0.0), self.ws_view_dir())
            }
        }
    }
}

/// True when `m` is affine with an orthonormal, right-handed (det +1) linear part.
fn is_rigid(m: &DMat4) -> bool {
    if m.row(3) != DVec4::new(0.0, 0.0, 0.0, 1.0) {
        return false;
    }
    let r = DMat3::from_mat4(*m);
    let rtr = r.transpose() * r;
    let err = (rtr - DMat3::IDENTITY)
        .to_cols_array()
        .iter()
        .fold(0.0f64, |a, v| a.max(v.abs()));
    err < RIGID_TOL && (r.determinant() - 1.0).abs() < RIGID_TOL
}

#[cfg(test)]
mod tests {
    use super::*;

    fn persp() -> Projection {
        Projection::Perspective { fov_x_deg: 60.0 }
    }

    #[test]
    fn screen_round_trip_and_centre_is_on_axis() {
        let cam = Camera::from_translate_rotate(
            DVec3::new(3.0, -2.0, 10.0),
            DVec3::new(10.0, 35.0, -20.0),
            persp(),
            1.5,
            0.1,
            100.0,
        )
        .unwrap();
        let ws_p = cam.screen_to_world(0.2, 0.7, 5.0);
        let s = cam.world_to_screen(ws_p);
        assert!((s - DVec3::new(0.2, 0.7, 5.0)).length() < 1e-12);
        let c = cam.screen_to_world(0.5, 0.5, 4.0);
        assert!((c - (cam.ws_position() + 4.0 * cam.ws_view_dir())).length() < 1e-12);
    }

    #[test]
    fn rotate_matches_vdb_render_order() {
        // Rotating 90 degrees about Y turns the view direction (−Z) into −X.
        let cam = Camera::from_translate_rotate(
            DVec3::ZERO,
            DVec3::new(0.0, 90.0, 0.0),
            persp(),
            1.0,
            0.1,
            10.0,
        )
        .unwrap();
        assert!((cam.ws_view_dir() - DVec3::new(-1.0, 0.0, 0.0)).length() < 1e-12);
        // X then Y: X by 90 sends −Z to +Y; Y then leaves +Y alone.
        let cam = Camera::from_translate_rotate(
            DVec3::ZERO,
            DVec3::new(90.0, 90.0, 0.0),
            persp(),
            1.0,
            0.1,
            10.0,
        )
        .unwrap();
        assert!((cam.ws_view_dir() - DVec3::new(0.0, 1.0, 0.0)).length() < 1e-12);
    }

    #[test]
    fn focal_length_gives_fov() {
        // focal = aperture / 2 → 2·atan(1) = 90 degrees.
        let p = Projection::from_focal_length(18.0, 36.0).unwrap();
        assert_eq!(p, Projection::Perspective { fov_x_deg: 90.0 });
        // Houdini default (50 mm, 41.2136 mm aperture): 2·atan(0.412136) ≈ 44.7966 degrees.
        let Projection::Perspective { fov_x_deg } =
            Projection::from_focal_length(50.0, 41.2136).unwrap()
        else {
            panic!()
        };
        assert!((fov_x_deg - 44.7966).abs() < 1e-3, "{fov_x_deg}");
    }

    #[test]
    fn look_at_points_at_target_and_rays_hit_screen_points() {
        let target = DVec3::new(1.0, 2.0, 3.0);
        let cam = Camera::look_at(
            DVec3::new(10.0, 5.0, -4.0),
            target,
            DVec3::Y,
            persp(),
            2.0,
            0.5,
            50.0,
        )
        .unwrap();
        let s = cam.world_to_screen(target);
        assert!((s.x - 0.5).abs() < 1e-12 && (s.y - 0.5).abs() < 1e-12);
        let (o, d) = cam.ray(0.9, 0.1);
        assert!((d.length() - 1.0).abs() < 1e-12);
        let hit = cam.world_to_screen(o + 7.0 * d);
        assert!((hit.x - 0.9).abs() < 1e-12 && (hit.y - 0.1).abs() < 1e-12);
        let ortho = Camera::look_at(
            DVec3::new(10.0, 5.0, -4.0),
            target,
            DVec3::Y,
            Projection::Orthographic { frame_width: 3.0 },
            2.0,
            0.0,
            50.0,
        )
        .unwrap();
        let (o, d) = ortho.ray(0.25, 0.75);
        let hit = ortho.world_to_screen(o + 7.0 * d);
        assert!((hit - DVec3::new(0.25, 0.75, 7.0)).length() < 1e-12);
    }

    #[test]
    fn pixel_convention_has_row_zero_at_top() {
        assert_eq!(pixel_to_screen(0.0, 0.0, 4, 2), (0.125, 0.75));
        assert_eq!(pixel_to_screen(3.0, 1.0, 4, 2), (0.875, 0.25));
    }

    #[test]
    fn invalid_cameras_are_rejected() {
        let id = DMat4::IDENTITY;
        assert!(Camera::new(id, persp(), 1.0, 0.0, 1.0).is_err());
        assert!(Camera::new(id, persp(), 1.0, 2.0, 1.0).is_err());
        assert!(Camera::new(id, persp(), 1.0, 1.0, f64::NAN).is_err());
        assert!(
            Camera::new(
                id,
                Projection::Perspective { fov_x_deg: 180.0 },
                1.0,
                1.0,
                2.0
            )
            .is_err()
        );
        assert!(
            Camera::new(
                id,
                Projection::Orthographic { frame_width: 0.0 },
                1.0,
                1.0,
                2.0
            )
            .is_err()
        );
        assert!(Camera::new(id, persp(), 0.0, 1.0, 2.0).is_err());
        assert!(Camera::new(DMat4::from_scale(DVec3::splat(2.0)), persp(), 1.0, 1.0, 2.0).is_err());
        assert!(Camera::look_at(DVec3::ZERO, DVec3::Y, DVec3::Y, persp(), 1.0, 1.0, 2.0).is_err());
        assert!(Projection::from_focal_length(0.0, 36.0).is_err());
        // Orthographic cameras may start at depth 0.
        assert!(
            Camera::new(
                id,
                Projection::Orthographic { frame_width: 1.0 },
                1.0,
                0.0,
                2.0
            )
            .is_ok()
        );
    }
}

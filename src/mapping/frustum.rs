//! Frustum mappings: voxels laid out in a camera's (or any given frustum's) view volume.
//!
//! # General form
//! A frustum mapping takes local `ls = (u, v, w) ∈ [0,1]³` to world space in three steps:
//! 1. depth fraction `t = t(w)` from the [`ZDistribution`] (`t = w` for `Uniform`);
//! 2. *normalised frustum* coordinates `fs = ((u − ½)·s, (v − ½)·s, t)` with the taper scale
//!    `s(t) = 1 + k·t`, `k = 1/taper − 1`, where `taper` = near-face width / far-face width
//!    (`taper = 1` is a box, `taper = near/far` for a perspective camera);
//! 3. `ws = A · fs` for an arbitrary invertible affine `A` (the *frustum-to-world* matrix).
//!
//! Local space spans a continuous voxel box (the extents' local box by default).
//!
//! # Camera frustum
//! [`FrustumMapping::new`] builds the form from a [`Camera`]: local `u, v` are the camera's
//! normalised screen coordinates and local `w` runs from the near (w = 0) to the far (w = 1) plane.
//! With near/far depths `n, f`, near-plane frame `W × H` and camera-to-world `C`:
//! `taper = n/f` (1 for orthographic) and
//! `A = C · [W·x̂ | H·ŷ | −(f−n)·ẑ | (0, 0, −n)]`, so depth `d = n + t·(f − n)`.
//!
//! Conversion to and from OpenVDB's frustum transform lives in the OpenVDB bridge
//! (`crate::vdb::frustum_from_vdb` / `frustum_to_vdb`), built on
//! [`FrustumMapping::from_parts_in_box`] and the accessors here.

use super::{MappingError, is_affine, is_singular, local_box};
use super::camera::Camera;
use crate::geom::Box3i;
use glam::{DAffine3, DMat3, DMat4, DVec3};

/// How local z is distributed between the near (z = 0) and far (z = 1) faces.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum ZDistribution {
    /// Local z is linear in depth: `t = w` (OpenVDB's frustum layout).
    #[default]
    Uniform,
    /// Local z is linear in 1/distance-from-apex (a perspective camera's NDC-like depth):
    /// `w = f·(d − n) / (d·(f − n))` for camera depth `d`; generally `t = w / (1 + k·(1 − w))`,
    /// `w = t·(1 + k) / (1 + k·t)` with `k = 1/taper − 1`. Identical to `Uniform` when taper = 1.
    Perspective,
}

/// Frustum-shaped mapping (see the module docs for the exact formulas).
#[derive(Clone, Debug, PartialEq)]
pub struct FrustumMapping {
    extents: Box3i,
    vs_box_min: DVec3,
    vs_box_max: DVec3,
    taper: f64,
    k: f64,
    z_distribution: ZDistribution,
    frustum_to_world: DAffine3,
    world_to_frustum: DAffine3,
    camera: Option<Camera>,
}

impl FrustumMapping {
    /// Frustum over `camera`'s view volume between its near and far planes; local x, y are the
    /// camera's normalised screen coordinates, local z runs near → far per `z_distribution`.
    pub fn new(
        camera: &Camera,
        extents: Box3i,
        z_distribution: ZDistribution,
    ) -> Result<Self, MappingError> {
        let n = camera.near();
        let f = camera.far();
        let w = camera.frame_width_at(n);
        let h = camera.frame_height_at(n);
        let taper = if camera.is_perspective() { n / f } else { 1.0 };
        let cam_from_fs = DMat4::from_cols(
            DVec3::new(w, 0.0, 0.0).extend(0.0),
            DVec3::new(0.0, h, 0.0).extend(0.0),
            DVec3::new(0.0, 0.0, -(f - n)).extend(0.0),
            DVec3::new(0.0, 0.0, -n).extend(1.0),
        );
        let a = camera.camera_to_world() * cam_from_fs;
        let (lo, hi) = local_box(extents);
        let mut m = Self::build(a, taper, z_distribution, extents, lo, hi)?;
        m.camera = Some(camera.clone());
        Ok(m)
    }

    /// As [`FrustumMapping::new`], but local space spans the continuous voxel-space box
    /// `vs_box = (min, max)` instead of the extents' box (frustum buffers pad the frame: their
    /// extents reach beyond the box that local `[0,1]²` = the camera's screen spans). Errors as
    /// `new`, and for a box with a non-finite or zero-size axis.
    pub fn camera_in_box(
        camera: &Camera,
        extents: Box3i,
        z_distribution: ZDistribution,
        vs_box: (DVec3, DVec3),
    ) -> Result<Self, MappingError> {
        let mut m = Self::new(camera, extents, z_distribution)?;
        let (lo, hi) = vs_box;
        if !lo.is_finite() || !hi.is_finite() {
            return Err(MappingError::NonFinite("voxel-space box"));
        }
        if (hi - lo).abs().min_element() == 0.0 {
            return Err(MappingError::BadFrustum(format!("voxel-space box size {} has a zero axis", hi - lo)));
        }
        m.vs_box_min = lo;
        m.vs_box_max = hi;
        Ok(m)
    }

    /// General frustum from its frustum-to-world affine `A`, taper (near/far face width, > 0) and
    /// z distribution, over the extents' local box. Errors for invalid taper or matrix.
    pub fn from_parts(
        frustum_to_world: DMat4,
        taper: f64,
        z_distribution: ZDistribution,
        extents: Box3i,
    ) -> Result<Self, MappingError> {
        let (lo, hi) = local_box(extents);
        Self::build(frustum_to_world, taper, z_distribution, extents, lo, hi)
    }

    /// Validate and assemble the general form.
    fn build(
        a: DMat4,
        taper: f64,
        z_distribution: ZDistribution,
        extents: Box3i,
        vs_box_min: DVec3,
        vs_box_max: DVec3,
    ) -> Result<Self, MappingError> {
        if !a.is_finite() {
            return Err(MappingError::NonFinite("frustum-to-world matrix"));
        }
        if !is_affine(&a) {
            return Err(MappingError::NotAffine("frustum-to-world"));
        }
        if is_singular(&a) {
            return Err(MappingError::SingularMatrix("frustum-to-world"));
        }
        if !(taper.is_finite() && taper > 0.0) {
            return Err(MappingError::BadFrustum(format!(
                "taper {taper} must be finite and > 0"
            )));
        }
        let k = 1.0 / taper - 1.0;
        if !k.is_finite() {
            return Err(MappingError::BadFrustum(format!(
                "taper {taper} is too small"
            )));
        }
        let frustum_to_world =
            DAffine3::from_mat3_translation(DMat3::from_mat4(a), a.w_axis.truncate());
        let world_to_frustum = frustum_to_world.inverse();
        if !world_to_frustum.is_finite() {
            return Err(MappingError::SingularMatrix("frustum-to-world"));
        }
        Ok(FrustumMapping {
            extents,
            vs_box_min,
            vs_box_max,
            taper,
            k,
            z_distribution,
            frustum_to_world,
            world_to_frustum,
            camera: None,
        })
    }

    /// General frustum as [`FrustumMapping::from_parts`], but with local space spanning the
    /// continuous voxel-space box `vs_box = (min, max)` instead of the extents' box; `extents`
    /// is only recorded (until `set_extents`). Errors for a box with a non-finite or zero-size
    /// axis, and as `from_parts` for the taper and matrix.
    pub fn from_parts_in_box(
        frustum_to_world: DMat4,
        taper: f64,
        z_distribution: ZDistribution,
        extents: Box3i,
        vs_box: (DVec3, DVec3),
    ) -> Result<Self, MappingError> {
        let (lo, hi) = vs_box;
        if !lo.is_finite() || !hi.is_finite() {
            return Err(MappingError::NonFinite("voxel-space box"));
        }
        if (hi - lo).abs().min_element() == 0.0 {
            return Err(MappingError::BadFrustum(format!(
                "voxel-space box size {} has a zero axis",
                hi - lo
            )));
        }
        Self::build(frustum_to_world, taper, z_distribution, extents, lo, hi)
    }

    /// The field extents (integer voxel box).
    pub fn extents(&self) -> Box3i {
        self.extents
    }

    /// Re-fit to new extents: local-to-world stays, the local box becomes the new extents' box.
    pub fn set_extents(&mut self, extents: Box3i) {
        let (lo, hi) = local_box(extents);
        self.extents = extents;
        self.vs_box_min = lo;
        self.vs_box_max = hi;
    }

    /// The camera the frustum was built from, if any (`None` for frustums built from parts).
    pub fn camera(&self) -> Option<&Camera> {
        self.camera.as_ref()
    }

    /// Continuous voxel-space box `(min, max)` that local `[0,1]³` spans.
    pub fn vs_box(&self) -> (DVec3, DVec3) {
        (self.vs_box_min, self.vs_box_max)
    }

    /// Near-face width / far-face width (dimensionless; 1 for a box-shaped frustum).
    pub fn taper(&self) -> f64 {
        self.taper
    }

    /// The local z distribution.
    pub fn z_distribution(&self) -> ZDistribution {
        self.z_distribution
    }

    /// Frustum-to-world affine `A` (normalised frustum coordinates → world, column-vector).
    pub fn frustum_to_world_matrix(&self) -> DMat4 {
        DMat4::from(self.frustum_to_world)
    }

    /// Depth fraction `t ∈ [0,1]` (near → far) of local z `w`.
    fn depth_fraction(&self, w: f64) -> f64 {
        match self.z_distribution {
            ZDistribution::Uniform => w,
            ZDistribution::Perspective => w / (1.0 + self.k * (1.0 - w)),
        }
    }

    /// d t / d w of [`Self::depth_fraction`].
    fn depth_fraction_derivative(&self, w: f64) -> f64 {
        match self.z_distribution {
            ZDistribution::Uniform => 1.0,
            ZDistribution::Perspective => {
                let q = 1.0 + self.k * (1.0 - w);
                (1.0 + self.k) / (q * q)
            }
        }
    }

    /// Local-space point → world-space point.
    pub fn local_to_world(&self, ls_p: DVec3) -> DVec3 {
        let t = self.depth_fraction(ls_p.z);
        let s = 1.0 + self.k * t;
        let fs = DVec3::new((ls_p.x - 0.5) * s, (ls_p.y - 0.5) * s, t);
        self.frustum_to_world.transform_point3(fs)
    }

    /// World-space point → local-space point (non-finite at the frustum's apex plane).
    pub fn world_to_local(&self, ws_p: DVec3) -> DVec3 {
        let fs = self.world_to_frustum.transform_point3(ws_p);
        let t = fs.z;
        let s = 1.0 + self.k * t;
        let w = match self.z_distribution {
            ZDistribution::Uniform => t,
            ZDistribution::Perspective => t * (1.0 + self.k) / s,
        };
        DVec3::new(fs.x / s + 0.5, fs.y / s + 0.5, w)
    }

    /// Continuous voxel-space point → local-space point.
    pub fn voxel_to_local(&self, vs_p: DVec3) -> DVec3 {
        (vs_p - self.vs_box_min) / (self.vs_box_max - self.vs_box_min)
    }

    /// Local-space point → continuous voxel-space point.
    pub fn local_to_voxel(&self, ls_p: DVec3) -> DVec3 {
        self.vs_box_min + ls_p * (self.vs_box_max - self.vs_box_min)
    }

    /// World-space point → continuous voxel-space point.
    pub fn world_to_voxel(&self, ws_p: DVec3) -> DVec3 {
        self.local_to_voxel(self.world_to_local(ws_p))
    }

    /// Continuous voxel-space point → world-space point.
    pub fn voxel_to_world(&self, vs_p: DVec3) -> DVec3 {
        self.local_to_world(self.voxel_to_local(vs_p))
    }

    /// Columns of the voxel-to-world Jacobian at `ws_p`: the world vectors of one voxel step
    /// along each voxel axis there (x, y grow linearly with the taper scale).
    fn jacobian(&self, ws_p: DVec3) -> [DVec3; 3] {
        let ls = self.world_to_local(ws_p);
        let t = self.depth_fraction(ls.z);
        let s = 1.0 + self.k * t;
        let dt = self.depth_fraction_derivative(ls.z);
        let size = self.vs_box_max - self.vs_box_min;
        let a = self.frustum_to_world.matrix3;
        [
            a * DVec3::new(s, 0.0, 0.0) / size.x,
            a * DVec3::new(0.0, s, 0.0) / size.y,
            a * DVec3::new((ls.x - 0.5) * self.k, (ls.y - 0.5) * self.k, 1.0) * (dt / size.z),
        ]
    }

    /// World length of one voxel step along each voxel axis at `ws_p` (world units): the column
    /// lengths of the voxel-to-world Jacobian there. x, y sizes grow linearly with the taper scale.
    pub fn voxel_size(&self, ws_p: DVec3) -> DVec3 {
        let [jx, jy, jz] = self.jacobian(ws_p);
        DVec3::new(jx.length(), jy.length(), jz.length())
    }

    /// World volume of one voxel at `ws_p` (world units³): `|det J|` of the voxel-to-world
    /// Jacobian there (the columns of [`FrustumMapping::voxel_size`]).
    pub fn voxel_volume(&self, ws_p: DVec3) -> f64 {
        let [jx, jy, jz] = self.jacobian(ws_p);
        jx.dot(jy.cross(jz)).abs()
    }

    /// The frustum's apex (world point where the lines of constant local x, y meet), `None` for a
    /// box-shaped frustum (taper 1).
    pub fn apex(&self) -> Option<DVec3> {
        (!self.is_linear()).then(|| self.frustum_to_world.transform_point3(DVec3::new(0.0, 0.0, -1.0 / self.k)))
    }

    /// *Projective voxel space*: continuous voxel x, y and, for z, the voxel z the point would
    /// have under `ZDistribution::Perspective` (identical to voxel space for that distribution).
    /// A world line maps to a line in it. Returns `(numerator, s)` with the point = numerator / s
    /// and `s > 0` in front of the apex plane; both are affine in `ws_p`.
    pub fn world_to_projective(&self, ws_p: DVec3) -> (DVec3, f64) {
        let fs = self.world_to_frustum.transform_point3(ws_p);
        let s = 1.0 + self.k * fs.z;
        let size = self.vs_box_max - self.vs_box_min;
        let l = DVec3::new(fs.x + 0.5 * s, fs.y + 0.5 * s, fs.z * (1.0 + self.k));
        (self.vs_box_min * s + l * size, s)
    }

    /// Depth fraction `t` (0 at the near face, 1 at the far face; affine in `ws_p`) of a world point.
    pub fn depth_fraction_at(&self, ws_p: DVec3) -> f64 {
        self.world_to_frustum.transform_point3(ws_p).z
    }

    /// Local z of depth fraction `t` (the inverse of the z distribution).
    pub fn local_z_of_depth_fraction(&self, t: f64) -> f64 {
        match self.z_distribution {
            ZDistribution::Uniform => t,
            ZDistribution::Perspective => t * (1.0 + self.k) / (1.0 + self.k * t),
        }
    }

    /// The projective voxel z (see [`FrustumMapping::world_to_projective`]) of continuous voxel z
    /// `vs_z`; increasing in `vs_z`.
    pub fn projective_z(&self, vs_z: f64) -> f64 {
        let (lo, hi) = (self.vs_box_min.z, self.vs_box_max.z);
        let t = self.depth_fraction((vs_z - lo) / (hi - lo));
        lo + (hi - lo) * t * (1.0 + self.k) / (1.0 + self.k * t)
    }

    /// True when voxel-to-world is affine (taper exactly 1).
    pub fn is_linear(&self) -> bool {
        self.k == 0.0
    }

    /// The affine voxel-to-world matrix when [`FrustumMapping::is_linear`], else `None`.
    pub fn voxel_to_world_matrix(&self) -> Option<DMat4> {
        if !self.is_linear() {
            return None;
        }
        let local_from_voxel = DMat4::from_scale(DVec3::ONE / (self.vs_box_max - self.vs_box_min))
            * DMat4::from_translation(-self.vs_box_min);
        let fs_from_local = DMat4::from_translation(DVec3::new(-0.5, -0.5, 0.0));
        Some(DMat4::from(self.frustum_to_world) * fs_from_local * local_from_voxel)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Projection;
    use glam::IVec3;

    fn cam() -> Camera {
        Camera::from_translate_rotate(
            DVec3::new(5.0, 1.0, 20.0),
            DVec3::new(-15.0, 30.0, 5.0),
            Projection::Perspective { fov_x_deg: 50.0 },
            16.0 / 9.0,
            2.0,
            40.0,
        )
        .unwrap()
    }

    #[test]
    fn camera_frustum_local_xy_is_screen_and_z_is_depth_fraction() {
        let c = cam();
        let m = FrustumMapping::new(
            &c,
            Box3i::from_res(IVec3::new(64, 36, 50)),
            ZDistribution::Uniform,
        )
        .unwrap();
        for &(sx, sy, d) in &[(0.1, 0.9, 2.0), (0.5, 0.5, 21.0), (0.77, 0.03, 40.0)] {
            let ws = c.screen_to_world(sx, sy, d);
            let ls = m.world_to_local(ws);
            let want = DVec3::new(sx, sy, (d - 2.0) / 38.0);
            assert!((ls - want).length() < 1e-12, "{ls} vs {want}");
            assert!((m.local_to_world(ls) - ws).length() < 1e-9);
        }
    }

    #[test]
    fn perspective_distribution_is_ndc_depth() {
        let c = cam();
        let m = FrustumMapping::new(
            &c,
            Box3i::from_res(IVec3::splat(8)),
            ZDistribution::Perspective,
        )
        .unwrap();
        let (n, f) = (2.0, 40.0);
        for d in [2.0, 3.0, 10.0, 39.0, 40.0] {
            let ls = m.world_to_local(c.screen_to_world(0.3, 0.6, d));
            let want = f * (d - n) / (d * (f - n));
            assert!((ls.z - want).abs() < 1e-12, "{d}: {} vs {want}", ls.z);
            assert!((ls.x - 0.3).abs() < 1e-12 && (ls.y - 0.6).abs() < 1e-12);
        }
    }

    #[test]
    fn voxel_size_matches_finite_differences() {
        let c = cam();
        for zd in [ZDistribution::Uniform, ZDistribution::Perspective] {
            let m = FrustumMapping::new(&c, Box3i::from_res(IVec3::new(40, 30, 20)), zd).unwrap();
            let vs = DVec3::new(7.3, 21.1, 13.7);
            let ws = m.voxel_to_world(vs);
            let got = m.voxel_size(ws);
            let h = 1e-5;
            for a in 0..3 {
                let mut e = DVec3::ZERO;
                e[a] = h;
                let fd = (m.voxel_to_world(vs + e) - m.voxel_to_world(vs - e)).length() / (2.0 * h);
                assert!(
                    (fd - got[a]).abs() < 1e-6 * fd.max(1.0),
                    "{zd:?} axis {a}: {fd} vs {}",
                    got[a]
                );
            }
        }
    }

    #[test]
    fn from_parts_in_box_spans_the_given_box() {
        let e = Box3i::from_res(IVec3::splat(4));
        let a = DMat4::from_scale(DVec3::new(2.0, 3.0, 4.0));
        let bx = (DVec3::new(-1.5, 0.5, 2.0), DVec3::new(10.5, 5.5, 9.0));
        let m = FrustumMapping::from_parts_in_box(a, 0.5, ZDistribution::Uniform, e, bx).unwrap();
        assert_eq!(m.vs_box(), bx);
        assert_eq!(m.extents(), e);
        assert_eq!(m.voxel_to_local(bx.0), DVec3::ZERO);
        assert_eq!(m.voxel_to_local(bx.1), DVec3::ONE);
        let flat = (bx.0, DVec3::new(10.5, 0.5, 9.0));
        assert!(
            FrustumMapping::from_parts_in_box(a, 0.5, ZDistribution::Uniform, e, flat).is_err()
        );
        let nan = (bx.0, DVec3::new(f64::NAN, 5.5, 9.0));
        assert!(
            FrustumMapping::from_parts_in_box(a, 0.5, ZDistribution::Uniform, e, nan).is_err()
        );
        assert!(FrustumMapping::from_parts_in_box(a, 0.0, ZDistribution::Uniform, e, bx).is_err());
    }

    #[test]
    fn invalid_frustums_are_rejected() {
        let e = Box3i::from_res(IVec3::splat(4));
        assert!(
            FrustumMapping::from_parts(DMat4::IDENTITY, 0.0, ZDistribution::Uniform, e).is_err()
        );
        assert!(
            FrustumMapping::from_parts(DMat4::IDENTITY, f64::NAN, ZDistribution::Uniform, e)
                .is_err()
        );
        assert!(FrustumMapping::from_parts(DMat4::ZERO, 0.5, ZDistribution::Uniform, e).is_err());
    }
}

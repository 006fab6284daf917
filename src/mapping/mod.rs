//! Mappings between world, local and voxel space.
//!
//! * voxel space (`vs_`): continuous voxel coordinates, voxel `i` centred at `i + 0.5` (see `crate::geom`);
//! * local space (`ls_`): `[0,1]³` over the mapping's continuous voxel-space box. For a
//!   [`MatrixMapping`] that box is always the extents' continuous bounds `[min, max+1]`; a
//!   [`FrustumMapping`] starts with that box too (except [`FrustumMapping::from_parts_in_box`],
//!   which is given its box) and resets to it on `set_extents`;
//! * world space (`ws_`): scene units.
//!
//! Empty extents: the local box falls back to a single voxel at the origin, continuous `[0,1]³`,
//! so no mapping ever divides by zero (see [`local_box`]).
//!
//! `set_extents` follows Field3D: the local-to-world transform stays fixed and the voxel
//! transform changes (the field keeps its world-space footprint, its voxels change size).

pub mod camera;
mod frustum;
mod matrix;

pub use frustum::{FrustumMapping, ZDistribution};
pub use matrix::MatrixMapping;

use crate::geom::Box3i;
use glam::{DMat4, DVec3};

/// Errors raised when building or converting a mapping or a camera.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MappingError {
    /// A matrix has no inverse (zero or near-zero volume).
    #[error("{0} matrix is singular")]
    SingularMatrix(&'static str),
    /// A matrix that must be affine has a projective last row.
    #[error("{0} matrix is not affine (last row must be 0 0 0 1)")]
    NotAffine(&'static str),
    /// An input holds NaN or infinity.
    #[error("{0} is not finite")]
    NonFinite(&'static str),
    /// A camera-to-world matrix is not a rotation plus translation.
    #[error("camera-to-world matrix is not rigid (orthonormal rotation + translation)")]
    NotRigid,
    /// Near/far clip depths are out of order or not allowed for the projection.
    #[error(
        "bad near/far depths: near {near}, far {far} (need far > near, and near > 0 for perspective)"
    )]
    BadNearFar {
        /// Near clip depth, world units.
        near: f64,
        /// Far clip depth, world units.
        far: f64,
    },
    /// A camera parameter (fov, frame width, aspect, focal length, look-at) is invalid.
    #[error("bad camera: {0}")]
    BadCamera(String),
    /// A voxel size is not finite and positive.
    #[error("voxel size {0} must be finite and > 0")]
    BadVoxelSize(f64),
    /// A frustum parameter (taper, depth, box) is invalid.
    #[error("bad frustum: {0}")]
    BadFrustum(String),
}

/// Continuous voxel-space box `(min, max)` that local `[0,1]³` spans for `extents`:
/// `[min, max+1]`, or `[0,1]³` (one voxel at the origin) when `extents` is empty.
pub fn local_box(extents: Box3i) -> (DVec3, DVec3) {
    if extents.is_empty() {
        (DVec3::ZERO, DVec3::ONE)
    } else {
        extents.cont_bounds()
    }
}

/// A mapping between world, local and voxel space.
#[derive(Clone, Debug, PartialEq)]
pub enum Mapping {
    /// Affine local-to-world transform.
    Matrix(MatrixMapping),
    /// Camera-frustum-shaped (projective in x, y) mapping.
    Frustum(FrustumMapping),
}

impl From<MatrixMapping> for Mapping {
    fn from(m: MatrixMapping) -> Self {
        Mapping::Matrix(m)
    }
}

impl From<FrustumMapping> for Mapping {
    fn from(m: FrustumMapping) -> Self {
        Mapping::Frustum(m)
    }
}

impl Mapping {
    /// Unit voxels (1 world unit) with the voxel-space origin at the world origin.
    pub fn unit(extents: Box3i) -> Self {
        Mapping::Matrix(MatrixMapping::uniform(1.0, DVec3::ZERO, extents))
    }

    /// The field extents (integer voxel box) the mapping was built for.
    pub fn extents(&self) -> Box3i {
        match self {
            Mapping::Matrix(m) => m.extents(),
            Mapping::Frustum(m) => m.extents(),
        }
    }

    /// Re-fit the mapping to new extents: local-to-world stays, voxel-to-world changes (Field3D).
    pub fn set_extents(&mut self, extents: Box3i) {
        match self {
            Mapping::Matrix(m) => m.set_extents(extents),
            Mapping::Frustum(m) => m.set_extents(extents),
        }
    }

    /// World-space point → continuous voxel-space point.
    pub fn world_to_voxel(&self, ws_p: DVec3) -> DVec3 {
        match self {
            Mapping::Matrix(m) => m.world_to_voxel(ws_p),
            Mapping::Frustum(m) => m.world_to_voxel(ws_p),
        }
    }

    /// Continuous voxel-space point → world-space point.
    pub fn voxel_to_world(&self, vs_p: DVec3) -> DVec3 {
        match self {
            Mapping::Matrix(m) => m.voxel_to_world(vs_p),
            Mapping::Frustum(m) => m.voxel_to_world(vs_p),
        }
    }

    /// World-space point → local-space point (`[0,1]³` over the local box).
    pub fn world_to_local(&self, ws_p: DVec3) -> DVec3 {
        match self {
            Mapping::Matrix(m) => m.world_to_local(ws_p),
            Mapping::Frustum(m) => m.world_to_local(ws_p),
        }
    }

    /// Local-space point → world-space point.
    pub fn local_to_world(&self, ls_p: DVec3) -> DVec3 {
        match self {
            Mapping::Matrix(m) => m.local_to_world(ls_p),
            Mapping::Frustum(m) => m.local_to_world(ls_p),
        }
    }

    /// Continuous voxel-space point → local-space point (affine for every mapping).
    pub fn voxel_to_local(&self, vs_p: DVec3) -> DVec3 {
        match self {
            Mapping::Matrix(m) => m.voxel_to_local(vs_p),
            Mapping::Frustum(m) => m.voxel_to_local(vs_p),
        }
    }

    /// Local-space point → continuous voxel-space point (affine for every mapping).
    pub fn local_to_voxel(&self, ls_p: DVec3) -> DVec3 {
        match self {
            Mapping::Matrix(m) => m.local_to_voxel(ls_p),
            Mapping::Frustum(m) => m.local_to_voxel(ls_p),
        }
    }

    /// World length of one voxel step along each voxel axis at `ws_p` (world units; the
    /// Jacobian column lengths of voxel-to-world there, constant for a matrix mapping).
    pub fn voxel_size(&self, ws_p: DVec3) -> DVec3 {
        match self {
            Mapping::Matrix(m) => m.voxel_size(),
            Mapping::Frustum(m) => m.voxel_size(ws_p),
        }
    }

    /// True when `self` and `other` put every voxel at the same world position, within `tol` world
    /// units at the corners of both mappings' extents (the extents themselves may differ).
    pub fn same_voxel_space(&self, other: &Mapping, tol: f64) -> bool {
        let mut pts = Vec::with_capacity(16);
        for e in [self.extents(), other.extents()] {
            let (lo, hi) = local_box(e);
            pts.extend(crate::geom::box_corners(lo, hi));
        }
        pts.iter().all(|&vs| (self.voxel_to_world(vs) - other.voxel_to_world(vs)).abs().max_element() <= tol)
    }

    /// [`Mapping::same_voxel_space`] to a millionth of `other`'s voxel (at its voxel origin): the
    /// rule for channel grids sharing a density grid's voxels, lenient enough for a transform
    /// that went through a `.vdb` file and lost its last bits.
    pub fn same_voxels(&self, other: &Mapping) -> bool {
        let tol = 1e-6 * other.voxel_size(other.voxel_to_world(DVec3::ZERO)).min_element();
        self.same_voxel_space(other, tol)
    }

    /// True when voxel-to-world is affine (always for `Matrix`; for `Frustum` only with taper 1
    /// and uniform z), i.e. exactly when [`Mapping::voxel_to_world_matrix`] is `Some`.
    pub fn is_linear(&self) -> bool {
        match self {
            Mapping::Matrix(_) => true,
            Mapping::Frustum(m) => m.is_linear(),
        }
    }

    /// The affine voxel-to-world matrix (glam column-vector convention) when the mapping is linear.
    pub fn voxel_to_world_matrix(&self) -> Option<DMat4> {
        match self {
            Mapping::Matrix(m) => Some(m.voxel_to_world_matrix()),
            Mapping::Frustum(m) => m.voxel_to_world_matrix(),
        }
    }
}

/// Affine map taking local `[0,1]³` to the continuous voxel box `(vs_min, vs_max)`.
pub(crate) fn local_to_voxel_matrix(vs_min: DVec3, vs_max: DVec3) -> DMat4 {
    DMat4::from_translation(vs_min) * DMat4::from_scale(vs_max - vs_min)
}

/// True when `m`'s last row is exactly `0 0 0 1` (an affine, non-projective matrix).
pub(crate) fn is_affine(m: &DMat4) -> bool {
    m.row(3) == glam::DVec4::new(0.0, 0.0, 0.0, 1.0)
}

/// True when the 3×3 linear part of `m` is numerically singular (relative to its column lengths).
pub(crate) fn is_singular(m: &DMat4) -> bool {
    let a = glam::DMat3::from_mat4(*m);
    let scale = a.x_axis.length() * a.y_axis.length() * a.z_axis.length();
    let det = a.determinant();
    scale.is_nan() || scale <= 0.0 || !det.is_finite() || det.abs() <= 1e-12 * scale
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::IVec3;

    #[test]
    fn empty_extents_fall_back_to_one_voxel() {
        let m = Mapping::unit(Box3i::EMPTY);
        let p = m.voxel_to_local(DVec3::splat(0.25));
        assert!(p.is_finite());
        assert_eq!(p, DVec3::splat(0.25));
    }

    #[test]
    fn unit_mapping_is_identity_between_voxel_and_world() {
        let m = Mapping::unit(Box3i::new(IVec3::new(-4, 2, 7), IVec3::new(10, 20, 30)));
        let p = DVec3::new(1.25, -3.5, 99.0);
        assert_eq!(m.world_to_voxel(p), p);
        assert_eq!(m.voxel_to_world(p), p);
        assert_eq!(m.voxel_size(p), DVec3::ONE);
        assert!(m.is_linear());
    }
}

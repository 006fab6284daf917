//! Affine mappings stored as f64 matrices.

use super::{MappingError, is_affine, is_singular, local_box, local_to_voxel_matrix};
use crate::geom::Box3i;
use glam::{DAffine3, DMat3, DMat4, DVec3};

/// Affine mapping: an f64 local-to-world transform over the extents' local box.
///
/// All four transforms (local↔world, voxel↔world) are cached in f64, so grids far from the origin
/// (translations of 1e6 and more) keep sub-nanometre round trips.
#[derive(Clone, Debug, PartialEq)]
pub struct MatrixMapping {
    extents: Box3i,
    local_to_world: DAffine3,
    world_to_local: DAffine3,
    voxel_to_world: DAffine3,
    world_to_voxel: DAffine3,
    /// OpenVDB index-to-world matrix this mapping was built from, kept bit-exact for write-back.
    index_to_world: Option<DMat4>,
}

/// Affine part of a 4×4 matrix that has already been checked to be affine.
fn to_affine(m: &DMat4) -> DAffine3 {
    DAffine3::from_mat3_translation(DMat3::from_mat4(*m), m.w_axis.truncate())
}

/// Check that `m` is finite, affine and non-singular; `what` names it in the error.
fn check_matrix(m: &DMat4, what: &'static str) -> Result<DAffine3, MappingError> {
    if !m.is_finite() {
        return Err(MappingError::NonFinite(what));
    }
    if !is_affine(m) {
        return Err(MappingError::NotAffine(what));
    }
    if is_singular(m) {
        return Err(MappingError::SingularMatrix(what));
    }
    let a = to_affine(m);
    if !a.inverse().is_finite() {
        return Err(MappingError::SingularMatrix(what));
    }
    Ok(a)
}

/// Affine local-to-voxel map for `extents` (local `[0,1]³` onto `local_box(extents)`).
fn local_to_voxel(extents: Box3i) -> DAffine3 {
    let (lo, hi) = local_box(extents);
    to_affine(&local_to_voxel_matrix(lo, hi))
}

impl MatrixMapping {
    /// Mapping from an affine local-to-world matrix (local `[0,1]³` over the extents' local box).
    /// Errors for non-finite, projective or singular matrices.
    pub fn new(local_to_world: DMat4, extents: Box3i) -> Result<Self, MappingError> {
        let l2w = check_matrix(&local_to_world, "local-to-world")?;
        Ok(Self::from_local(l2w, extents))
    }

    /// Mapping from an affine voxel-to-world matrix (continuous voxel space, centres at i+0.5).
    /// The voxel transform is kept exactly as given. Errors as [`MatrixMapping::new`].
    pub fn from_voxel_to_world(
        voxel_to_world: DMat4,
        extents: Box3i,
    ) -> Result<Self, MappingError> {
        let v2w = check_matrix(&voxel_to_world, "voxel-to-world")?;
        let l2w = v2w * local_to_voxel(extents);
        Ok(MatrixMapping {
            extents,
            local_to_world: l2w,
            world_to_local: l2w.inverse(),
            voxel_to_world: v2w,
            world_to_voxel: v2w.inverse(),
            index_to_world: None,
        })
    }

    /// Mapping from an OpenVDB index-to-world matrix (voxel centres at integer index coordinates).
    ///
    /// nimbus's voxel-to-world is `index_to_world · translate(−0.5)`; the given matrix is also kept
    /// exactly, so [`MatrixMapping::index_to_world_matrix`] returns it bit for bit.
    pub fn from_index_to_world(
        index_to_world: DMat4,
        extents: Box3i,
    ) -> Result<Self, MappingError> {
        check_matrix(&index_to_world, "index-to-world")?;
        let v2w = index_to_world * DMat4::from_translation(DVec3::splat(-0.5));
        let mut m = Self::from_voxel_to_world(v2w, extents)?;
        m.index_to_world = Some(index_to_world);
        Ok(m)
    }

    /// OpenVDB index-to-world matrix (`voxel_to_world · translate(+0.5)`, or the exact matrix this
    /// mapping was built from).
    pub fn index_to_world_matrix(&self) -> DMat4 {
        self.index_to_world.unwrap_or_else(|| {
            self.voxel_to_world_matrix() * DMat4::from_translation(DVec3::splat(0.5))
        })
    }

    /// Cubic voxels of `voxel_size` world units, voxel-space point 0 at `ws_origin`.
    /// Errors when the size is not finite and positive or the origin is not finite.
    pub fn try_uniform(
        voxel_size: f64,
        ws_origin: DVec3,
        extents: Box3i,
    ) -> Result<Self, MappingError> {
        if !(voxel_size.is_finite() && voxel_size > 0.0) {
            return Err(MappingError::BadVoxelSize(voxel_size));
        }
        if !ws_origin.is_finite() {
            return Err(MappingError::NonFinite("world-space origin"));
        }
        let v2w = DMat4::from_translation(ws_origin) * DMat4::from_scale(DVec3::splat(voxel_size));
        Self::from_voxel_to_world(v2w, extents)
    }

    /// Cubic voxels of `voxel_size` world units, voxel-space point 0 at `ws_origin`.
    ///
    /// Panics when `voxel_size` is not finite and positive or `ws_origin` is not finite; use
    /// [`MatrixMapping::try_uniform`] for untrusted input.
    pub fn uniform(voxel_size: f64, ws_origin: DVec3, extents: Box3i) -> Self {
        match Self::try_uniform(voxel_size, ws_origin, extents) {
            Ok(m) => m,
            Err(e) => panic!("MatrixMapping::uniform: {e}"),
        }
    }

    /// Build from a checked local-to-world transform.
    fn from_local(l2w: DAffine3, extents: Box3i) -> Self {
        let v2w = l2w * local_to_voxel(extents).inverse();
        MatrixMapping {
            extents,
            local_to_world: l2w,
            world_to_local: l2w.inverse(),
            voxel_to_world: v2w,
            world_to_voxel: v2w.inverse(),
            index_to_world: None,
        }
    }

    /// The field extents (integer voxel box).
    pub fn extents(&self) -> Box3i {
        self.extents
    }

    /// Re-fit to new extents keeping local-to-world fixed (the voxel transform changes).
    pub fn set_extents(&mut self, extents: Box3i) {
        if extents == self.extents {
            return; // nothing changes; keeps the voxel transform bit-exact
        }
        *self = Self::from_local(self.local_to_world, extents);
    }

    /// Local-to-world matrix (column-vector convention: `ws_p = M · ls_p`).
    pub fn local_to_world_matrix(&self) -> DMat4 {
        DMat4::from(self.local_to_world)
    }

    /// World-to-local matrix (cached inverse of local-to-world).
    pub fn world_to_local_matrix(&self) -> DMat4 {
        DMat4::from(self.world_to_local)
    }

    /// Voxel-to-world matrix (continuous voxel space, column-vector convention).
    pub fn voxel_to_world_matrix(&self) -> DMat4 {
        DMat4::from(self.voxel_to_world)
    }

    /// World-to-voxel matrix (cached inverse of voxel-to-world).
    pub fn world_to_voxel_matrix(&self) -> DMat4 {
        DMat4::from(self.world_to_voxel)
    }

    /// World-space point → continuous voxel-space point.
    pub fn world_to_voxel(&self, ws_p: DVec3) -> DVec3 {
        self.world_to_voxel.transform_point3(ws_p)
    }

    /// Continuous voxel-space point → world-space point.
    pub fn voxel_to_world(&self, vs_p: DVec3) -> DVec3 {
        self.voxel_to_world.transform_point3(vs_p)
    }

    /// World-space point → local-space point.
    pub fn world_to_local(&self, ws_p: DVec3) -> DVec3 {
        self.world_to_local.transform_point3(ws_p)
    }

    /// Local-space point → world-space point.
    pub fn local_to_world(&self, ls_p: DVec3) -> DVec3 {
        self.local_to_world.transform_point3(ls_p)
    }

    /// Continuous voxel-space point → local-space point.
    pub fn voxel_to_local(&self, vs_p: DVec3) -> DVec3 {
        let (lo, hi) = local_box(self.extents);
        (vs_p - lo) / (hi - lo)
    }

    /// Local-space point → continuous voxel-space point.
    pub fn local_to_voxel(&self, ls_p: DVec3) -> DVec3 {
        let (lo, hi) = local_box(self.extents);
        lo + ls_p * (hi - lo)
    }

    /// World length of one voxel step along each voxel axis (world units, same everywhere).
    pub fn voxel_size(&self) -> DVec3 {
        let m = self.voxel_to_world.matrix3;
        DVec3::new(m.x_axis.length(), m.y_axis.length(), m.z_axis.length())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::IVec3;

    #[test]
    fn rejects_bad_matrices() {
        let e = Box3i::from_res(IVec3::splat(4));
        assert!(matches!(
            MatrixMapping::new(DMat4::from_scale(DVec3::new(1.0, 0.0, 1.0)), e),
            Err(MappingError::SingularMatrix(_))
        ));
        let mut p = DMat4::IDENTITY;
        p.x_axis.w = 0.5;
        assert!(matches!(
            MatrixMapping::new(p, e),
            Err(MappingError::NotAffine(_))
        ));
        let mut n = DMat4::IDENTITY;
        n.w_axis.x = f64::NAN;
        assert!(matches!(
            MatrixMapping::from_voxel_to_world(n, e),
            Err(MappingError::NonFinite(_))
        ));
        assert!(MatrixMapping::try_uniform(0.0, DVec3::ZERO, e).is_err());
        assert!(MatrixMapping::try_uniform(-1.0, DVec3::ZERO, e).is_err());
        assert!(MatrixMapping::try_uniform(f64::INFINITY, DVec3::ZERO, e).is_err());
    }

    #[test]
    fn uniform_puts_voxel_origin_at_ws_origin() {
        let e = Box3i::new(IVec3::new(-3, 0, 5), IVec3::new(4, 9, 12));
        let o = DVec3::new(1.0e6, -2.0e6, 3.5e6);
        let m = MatrixMapping::uniform(0.1, o, e);
        assert_eq!(m.voxel_to_world(DVec3::ZERO), o);
        assert!(
            (m.voxel_to_world(DVec3::new(1.0, 2.0, 3.0)) - (o + DVec3::new(0.1, 0.2, 0.3)))
                .length()
                < 1e-9
        );
    }
}

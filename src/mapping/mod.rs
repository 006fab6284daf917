//! Mappings between world, local and voxel space.
//!
//! * voxel space: continuous voxel coordinates, voxel `i` centred at `i + 0.5` (see `crate::geom`);
//! * local space: `[0,1]³` over the mapping's voxel-space box (by default the field's extents);
//! * world space: scene units.
//!
//! STUB: the full implementation is being written; signatures here are the contract.

use crate::geom::Box3i;
use glam::{DMat4, DVec3};

/// A mapping between world, local and voxel space.
#[derive(Clone, Debug, PartialEq)]
pub enum Mapping {
    /// Affine local-to-world transform.
    Matrix(MatrixMapping),
}

/// Affine mapping stored as an f64 local-to-world matrix.
#[derive(Clone, Debug, PartialEq)]
pub struct MatrixMapping {
    local_to_world: DMat4,
    extents: Box3i,
}

impl MatrixMapping {
    /// Mapping with cubic voxels of `voxel_size` world units, voxel-space origin at `ws_origin`.
    pub fn uniform(voxel_size: f64, ws_origin: DVec3, extents: Box3i) -> Self {
        let _ = (voxel_size, ws_origin);
        MatrixMapping { local_to_world: DMat4::IDENTITY, extents }
    }
}

impl Mapping {
    /// Identity-like default: unit voxels with the voxel-space origin at the world origin.
    pub fn unit(extents: Box3i) -> Self {
        Mapping::Matrix(MatrixMapping::uniform(1.0, DVec3::ZERO, extents))
    }
    /// Re-fit the mapping's local space to new extents (local-to-world stays, Field3D semantics).
    pub fn set_extents(&mut self, extents: Box3i) {
        match self {
            Mapping::Matrix(m) => m.extents = extents,
        }
    }
}

impl Mapping {
    /// STUB: world to continuous voxel space.
    pub fn world_to_voxel(&self, ws_p: DVec3) -> DVec3 {
        ws_p
    }
}

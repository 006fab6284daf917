//! nimbus: production volume rendering toolkit that speaks OpenVDB.
//!
//! Pipeline order of the modules:
//! `geom`, `value` → `field` (voxel containers) + `mapping` (spaces) → `vdb` (the only OpenVDB bridge)
//! → modeling / level sets → `render`. See `docs/ARCHITECTURE.md`.

pub mod error;
pub mod field;
pub mod geom;
pub mod mapping;
pub mod render;
pub mod value;

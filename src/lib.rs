//! nimbus: production volume rendering toolkit that speaks OpenVDB.
//!
//! Pipeline order of the modules:
//! `geom`, `value` → `field` (voxel containers) + `mapping` (spaces) → `vdb` (the only OpenVDB bridge)
//! → modeling / level sets → `render`. See `docs/ARCHITECTURE.md`.

pub mod camera;
pub mod commands;
pub mod convert;
pub mod demo;
pub mod error;
pub mod field;
pub mod geom;
pub mod grid;
pub mod info;
pub mod levelset;
pub mod mapping;
pub mod mesh;
pub mod output;
pub mod progress;
pub mod render;
pub mod scene;
pub mod tradeoff;
pub mod value;
pub mod vdb;

//! nimbus: production volume rendering toolkit that speaks OpenVDB.
//!
//! The pipeline, and the modules that carry it (`docs/ARCHITECTURE.md` draws it):
//!
//! * data: [`geom`], [`value`] → [`field`] (tiled sparse voxel buffers) + [`mapping`] (world /
//!   local / voxel spaces, matrix and camera frustum) + [`camera`] → [`grid`] (named fields);
//! * files: [`vdb`] (the only OpenVDB bridge: `.vdb` I/O, OpenVDB's level-set tools), [`mesh`] (OBJ);
//! * modeling: [`model`] (noise, rasterization primitives, the sparse modeler), [`levelset`]
//!   (mesh → SDF, CSG, fog);
//! * [`scene`]: the scene as typed data → [`scene::Loader`] (reads only the named grids, once) →
//!   [`scene::prepare`] (the render core's inputs);
//! * [`render`]: the render core (camera samples with time, media with RGB coefficients, lights,
//!   the integrator) writing into a [`render::Film`] (RGBA, passes, crop); EXR/PNG writers.
//!
//! Long work reports through a [`progress::Observer`]; the library never prints.
//!
//! # Example: a volume built in memory, rendered
//!
//! The same program is `examples/render_in_memory.rs` (`cargo run --release --example
//! render_in_memory -- out.exr`):
//!
#![doc = concat!("```no_run\n", include_str!("../examples/render_in_memory.rs"), "\n```")]

pub use mapping::camera;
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
pub mod model;
pub mod oiio;
pub mod output;
pub mod progress;
pub mod render;
pub mod scene;
pub mod tradeoff;
pub mod value;
pub mod vdb;

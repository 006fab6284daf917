//! Physically based volume renderer: uniform raymarching with single scattering.
//!
//! Spaces and units: everything the renderer exposes is in world space and world units. Absorption,
//! scattering and extinction coefficients are per world unit, step lengths are world units, ray
//! parameters are world distances along unit directions. Volumes live in their own continuous voxel
//! space (voxel `i` centred at `i + 0.5`, see `crate::geom`) and are placed by an affine
//! voxel-to-world matrix; the renderer converts rays, never coefficients.
//!
//! * [`Medium`] is what the integrator marches; [`VoxelVolume`] implements it for a
//!   `SparseField<f32>` and gives empty-space skipping from its block structure.
//! * [`Light`]: distant, point and spot lights; [`PhaseFunction`]: isotropic, Henyey–Greenstein,
//!   double HG, Schlick.
//! * [`LightingStrategy`]: per light, brute-force shadow rays, voxelized lighting or a deep shadow
//!   map ([`lighting`]).
//! * [`LevelSetSurface`]: a level set rendered as an opaque surface (sphere tracing, shaders
//!   matching `vdb_render`'s plus Lambert under the scene's lights); volumes in front of it are
//!   integrated up to the hit, see [`surface`].
//! * [`Integrator`]/[`Tracer`] integrate single rays; [`render`] renders an [`Image`] through any
//!   [`RayGenerator`] (a camera) in parallel tiles.
//!
//! The integration scheme, its order of convergence and the alpha convention are described in
//! [`integrate`].

// Negated comparisons (`!(x > 0.0)`) are deliberate: they also reject NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod deep;
mod column;
mod error;
pub mod film;
mod fog_fast;
pub mod holdout;
mod image;
pub mod integrate;
mod light;
pub mod lighting;
mod medium;
pub mod motion;
mod occupancy;
mod phase;
mod rays;
mod renderer;
mod rng;
pub mod surface;
mod surface_band;

pub use error::RenderError;
pub use image::Image;
pub use film::{ExrCompression, ExrMetadata, ExrOptions, Film, Pass, PassImage, PixelWindow, SampleSink};
pub use deep::{DeepAlpha, DeepImage, DeepSample, DeepSink};
pub use holdout::{Holdout, HoldoutMap, RayHoldout};
pub use integrate::{Integrator, MAX_SAMPLES_PER_AXIS, MAX_STEPS_PER_RAY, RayRecord, RaySample, RenderSettings, Scene, Segment, TAU_SUB, TAU_THIN, Tracer, exp_shadow_mean, segment_weights};
pub use light::{Light, LightSample};
pub use medium::{Deformation, Material, Medium, MediumSample, MediumSampler, NonFinite, VelocityLayout, VoxelVolume, count_non_finite};
pub use motion::{MotionKeys, Xform};
pub use phase::PhaseFunction;
pub use surface::{LevelSetSurface, SurfaceHit, SurfaceSampler, SurfaceShader};
pub use rays::{CameraSample, FnRays, Ray, RayGenerator};
pub use lighting::{LightingStats, LightingStrategy, RenderStats};
pub use renderer::{permute, render, render_film, render_with_progress, render_with_stats, sample_time, tile_count};

//! The scene layer: what a render reads, as typed in-memory data, and the stages that turn it into
//! an image.
//!
//! * [`spec`]: the scene as data ([`SceneSpec`]: camera, lights, volumes with named channels, film,
//!   shutter, render settings), from a TOML file (`docs/SCENE.md`) or built in code;
//! * [`patch`]: [`ScenePatch`], overrides such as the command line's flags;
//! * [`load`]: the [`Loader`], a per-file cache that reads only the grids a scene names;
//! * [`build`]: scene → render core ([`prepare`] gives a [`Prepared`] scene, camera and settings);
//! * [`holdout`]: the scene's `[[holdout]]`s → the render core's holdout map;
//! * [`job`]: [`RenderJob`], prepare + render + write the EXR/PNG (and deep EXR) outputs.
//!
//! Notes and progress go to a [`crate::progress::Observer`]; nothing here prints.

pub mod build;
mod error;
pub mod holdout;
pub mod job;
pub mod load;
pub mod patch;
pub mod spec;

pub use build::{Prepared, lighting_strategy, prepare};
pub use error::SceneError;
pub use job::{DeepReport, JobReport, RenderJob};
pub use load::{Loader, SharedData, SharedGrid};
pub use patch::ScenePatch;
pub use spec::{
    CameraKeySpec, CameraSpec, ChannelRef, ChannelsSpec, FilmSpec, HoldoutSpec, LightShape, LightSpec, LightingKind, LightingSpec, MaterialSpec,
    ProjectionKind, RenderAs, RenderSpec, ScaleSpec, SceneSpec, ShaderKind, ShutterSpec, VolumeKeySpec, VolumeSpec, DEFAULT_FPS,
};

//! Errors of loading, building and rendering a scene, each naming what it is about.

use crate::mapping::MappingError;
use crate::render::RenderError;
use crate::vdb::VdbError;
use std::path::PathBuf;

/// Errors of a scene, each naming the file, volume, light or option it is about.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The scene file could not be read.
    #[error("cannot read scene file {path}: {source}")]
    SceneIo {
        /// The scene file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The scene file is not valid TOML or does not match the scene schema.
    #[error("{path}:{line}:{column}: {message}")]
    SceneSyntax {
        /// The scene file.
        path: PathBuf,
        /// 1-based line of the error.
        line: usize,
        /// 1-based column of the error.
        column: usize,
        /// What is wrong (prefixed by the table it is in).
        message: String,
    },
    /// Reading a `.vdb` failed (missing file, unknown grid, ...).
    #[error(transparent)]
    Vdb(#[from] VdbError),
    /// A volume cannot be rendered (no float grid, no active voxels, a channel of the wrong type, ...).
    #[error("{source_name}: {reason}")]
    Volume {
        /// The volume's `.vdb` file, or `in-memory grids`.
        source_name: String,
        /// What is wrong.
        reason: String,
    },
    /// The camera cannot be built from the options.
    #[error("camera: {0}")]
    Camera(#[from] MappingError),
    /// An option or scene value is out of range.
    #[error("{0}")]
    Invalid(String),
    /// Building the scene, rendering or writing an image failed.
    #[error(transparent)]
    Render(#[from] RenderError),
    /// Modeling a volume failed (a primitive out of range, too much memory, ...).
    #[error("volume {volume}: {source}")]
    Model {
        /// 1-based volume number.
        volume: usize,
        /// What went wrong.
        source: crate::model::ModelError,
    },
    /// Reading or writing a deep image through OpenImageIO failed.
    #[error(transparent)]
    Oiio(#[from] crate::oiio::OiioError),
    /// The thread pool could not be built.
    #[error("cannot build a thread pool: {0}")]
    Threads(String),
}

pub(crate) fn invalid(msg: impl Into<String>) -> SceneError {
    SceneError::Invalid(msg.into())
}

//! Typed errors of the renderer.

use crate::error::OutputError;
use std::path::PathBuf;

/// Errors raised when building a scene, rendering or writing images.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// A parameter is out of its valid range (negative coefficient, zero step, |g| ≥ 1, ...).
    #[error("invalid {name}: {reason}")]
    InvalidParameter {
        /// Name of the offending parameter.
        name: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A voxel-to-world matrix is not a finite, invertible affine transform.
    #[error("voxel-to-world matrix is not a finite invertible affine transform")]
    BadTransform,
    /// Creating, writing or renaming an output file failed.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// The image encoder (EXR or PNG) failed.
    #[error("cannot encode {path}: {message}")]
    Encode {
        /// Destination file.
        path: PathBuf,
        /// Encoder message.
        message: String,
    },
}

/// Shorthand for an `InvalidParameter` error.
pub(crate) fn invalid(name: &'static str, reason: impl Into<String>) -> RenderError {
    RenderError::InvalidParameter { name, reason: reason.into() }
}

//! Typed errors of the nimbus library.

use std::path::PathBuf;

/// Errors raised by field construction and access.
#[derive(Debug, thiserror::Error)]
pub enum FieldError {
    /// Block size is not one of 8, 16 or 32.
    #[error("unsupported block size {0} (use 8, 16 or 32)")]
    BlockSize(usize),
    /// A dense field would need more voxels than memory allows.
    #[error("dense field of {0} voxels is too large")]
    TooLarge(u64),
}

/// Errors when writing an output file atomically.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// Creating, writing or renaming the output failed; `action` says which step.
    #[error("cannot write {path}: cannot {action}: {source}")]
    Io {
        /// The destination file.
        path: PathBuf,
        /// The step that failed (e.g. `create a temporary file`).
        action: &'static str,
        /// The operating system's error.
        source: std::io::Error,
    },
}

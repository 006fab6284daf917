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
    /// A buffer does not match the data window.
    #[error("buffer holds {got} values but the data window needs {want}")]
    BufferSize { got: usize, want: usize },
}

/// Errors when writing an output file atomically.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// Creating, writing or renaming the output failed.
    #[error("cannot write {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

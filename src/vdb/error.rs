//! Typed errors of the OpenVDB bridge and their construction from shim status reports.

use std::path::{Path, PathBuf};

use super::sys;

/// Errors raised by the OpenVDB bridge; file paths and grid names are carried where they apply.
#[derive(Debug, thiserror::Error)]
pub enum VdbError {
    /// The file does not exist or cannot be opened.
    #[error("VDB file {} not found: {message}", file.display())]
    NotFound {
        /// The file asked for.
        file: PathBuf,
        /// OpenVDB bridge's explanation (includes the OS error).
        message: String,
    },
    /// The file exists but cannot be opened (permission denied, ...).
    #[error("cannot open VDB file {}: {message}", file.display())]
    CannotOpen {
        /// The file asked for.
        file: PathBuf,
        /// The OS error, as the bridge reports it.
        message: String,
    },
    /// The file exists but is not a VDB file.
    #[error("{} is not a VDB file: {message}", file.display())]
    NotVdb {
        /// The offending file.
        file: PathBuf,
        /// Why it was rejected.
        message: String,
    },
    /// The file is a VDB file but truncated or corrupted.
    #[error("VDB file {} is truncated or corrupt: {message}", file.display())]
    Corrupt {
        /// The damaged file.
        file: PathBuf,
        /// OpenVDB's report of what failed.
        message: String,
    },
    /// A grid's value type is neither `float` nor `vec3s`.
    #[error("grid {grid:?} in {} has unsupported value type {value_type:?} (nimbus handles float and vec3s)", file.display())]
    UnsupportedType {
        /// File the grid came from (`<memory>` for grids built in memory).
        file: PathBuf,
        /// Grid name.
        grid: String,
        /// OpenVDB value type name, e.g. `int32`.
        value_type: String,
    },
    /// A requested grid name is not in the file.
    #[error("no grid named {grid:?} in {}", file.display())]
    NoSuchGrid {
        /// The file searched.
        file: PathBuf,
        /// The missing grid name.
        grid: String,
    },
    /// Writing the output file failed (nothing is left at the destination).
    #[error("cannot write VDB file {}: {message}", file.display())]
    Write {
        /// The destination path.
        file: PathBuf,
        /// What failed.
        message: String,
    },
    /// Blosc compression was requested but this OpenVDB build lacks it.
    #[error("cannot write VDB file {}: OpenVDB was built without blosc compression", file.display())]
    NoBlosc {
        /// The destination path.
        file: PathBuf,
    },
    /// A buffer, matrix, name or other argument is malformed.
    #[error("invalid argument: {message}")]
    InvalidArgument {
        /// What is wrong.
        message: String,
    },
    /// A grid's transform has no nimbus mapping, or a mapping has no OpenVDB transform.
    #[error("grid {grid:?}: {message}")]
    Transform {
        /// Grid name.
        grid: String,
        /// Why the transform could not be converted.
        message: String,
    },
    /// Any other OpenVDB or C++ failure.
    #[error("OpenVDB error: {message}")]
    Openvdb {
        /// The exception's message.
        message: String,
    },
}

impl From<crate::error::OutputError> for VdbError {
    /// A failed temporary-file step of an atomic write is a write error on the destination.
    fn from(e: crate::error::OutputError) -> Self {
        let crate::error::OutputError::Io { path, action, source } = e;
        VdbError::Write { file: path, message: format!("cannot {action}: {source}") }
    }
}

/// Result type of the OpenVDB bridge.
pub type Result<T> = std::result::Result<T, VdbError>;

/// What a failing call was about, used to fill the error's path and grid fields.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Context<'a> {
    /// File the call read or wrote.
    pub file: Option<&'a Path>,
    /// Grid names requested by the call (`detail` indexes them).
    pub names: Option<&'a [String]>,
    /// Name of the grid the call worked on.
    pub grid: Option<&'a str>,
    /// Value type of the grid the call worked on.
    pub value_type: Option<&'a str>,
}

/// A zeroed status record for one call.
pub(crate) fn new_status() -> sys::nvdb_status {
    sys::nvdb_status {
        code: 0,
        detail: -1,
        message: [0; 1024],
    }
}

/// Message text of a status record.
pub(crate) fn message_of(status: &sys::nvdb_status) -> String {
    let bytes: Vec<u8> = status
        .message
        .iter()
        .take_while(|&&c| c != 0)
        .map(|&c| c as u8)
        .collect();
    String::from_utf8_lossy(&bytes).into_owned()
}

/// Turn a shim return code plus status into a `Result`.
pub(crate) fn check(code: i32, status: &sys::nvdb_status, ctx: Context<'_>) -> Result<()> {
    if code == sys::NVDB_OK as i32 {
        return Ok(());
    }
    let message = message_of(status);
    let file = || ctx.file.map(Path::to_path_buf).unwrap_or_default();
    let grid = || {
        let from_names = usize::try_from(status.detail)
            .ok()
            .and_then(|i| ctx.names.and_then(|n| n.get(i)))
            .cloned();
        from_names
            .or_else(|| ctx.grid.map(str::to_owned))
            .unwrap_or_default()
    };
    Err(match code as u32 {
        sys::NVDB_ERR_NOT_FOUND => VdbError::NotFound {
            file: file(),
            message,
        },
        sys::NVDB_ERR_CANNOT_OPEN => VdbError::CannotOpen {
            file: file(),
            message,
        },
        sys::NVDB_ERR_NOT_VDB => VdbError::NotVdb {
            file: file(),
            message,
        },
        sys::NVDB_ERR_CORRUPT => VdbError::Corrupt {
            file: file(),
            message,
        },
        sys::NVDB_ERR_NO_SUCH_GRID => VdbError::NoSuchGrid {
            file: file(),
            grid: grid(),
        },
        sys::NVDB_ERR_UNSUPPORTED_TYPE => {
            let value_type = ctx.value_type.map(str::to_owned).unwrap_or(message);
            VdbError::UnsupportedType {
                file: file(),
                grid: grid(),
                value_type,
            }
        }
        sys::NVDB_ERR_INVALID_ARGUMENT => VdbError::InvalidArgument { message },
        sys::NVDB_ERR_WRITE => VdbError::Write {
            file: file(),
            message,
        },
        sys::NVDB_ERR_NO_BLOSC => VdbError::NoBlosc { file: file() },
        _ => VdbError::Openvdb { message },
    })
}

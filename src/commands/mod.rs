#![warn(missing_docs)]
//! Library side of the level-set commands of the `nimbus` binary (`mesh2ls`, `csg`, `diff`):
//! each takes paths and options, does the work and returns a report; `main` only parses
//! arguments, prints and picks the exit code.

mod diff;
mod levelset;

pub use diff::{Category, DiffOptions, DiffReport, GridDiff, NonFinite, ValueStats, diff_files, diff_grids};
pub use levelset::{
    CsgReport, Engine, Mesh2LsOptions, Mesh2LsReport, csg_files, csg_grids, mesh_to_level_set_grid,
    mesh2ls, pick_grid,
};

use std::path::PathBuf;

/// Errors of the level-set commands; each names the file or grid concerned.
#[derive(Debug, thiserror::Error)]
pub enum CommandError {
    /// Loading the mesh failed (the error names the file and line).
    #[error(transparent)]
    Mesh(#[from] crate::mesh::MeshError),
    /// Building or combining level sets failed.
    // The level-set error is part of the message and deliberately not a `source`: anyhow's
    // `{:#}` would print it a second time.
    #[error("{}: {error}", what)]
    LevelSet {
        /// The file or grid concerned.
        what: String,
        /// The level-set error.
        error: crate::levelset::LevelSetError,
    },
    /// Reading, writing or an OpenVDB operation failed.
    #[error(transparent)]
    Vdb(#[from] crate::vdb::VdbError),
    /// A file has no float grid to work on.
    #[error("{}: no float grid{}", file.display(), name.as_ref().map(|n| format!(" named {n:?}")).unwrap_or_default())]
    NoGrid {
        /// The file searched.
        file: PathBuf,
        /// The grid name asked for, if any.
        name: Option<String>,
    },
    /// Two grids cannot be compared or combined.
    #[error("{0}")]
    Incompatible(String),
    /// The output is one of the inputs (same device and inode).
    #[error("the output {} is the input file {} (same device and inode); write to another path", output.display(), input.display())]
    SameFile {
        /// The input path as given.
        input: PathBuf,
        /// The output path as given.
        output: PathBuf,
    },
}

/// Refuse an `output` that is one of `inputs` (whatever the spelling or symlink).
pub(crate) fn refuse_same_file(inputs: &[&std::path::Path], output: &std::path::Path) -> Result<(), CommandError> {
    match inputs.iter().find(|i| crate::output::same_file(i, output)) {
        Some(i) => Err(CommandError::SameFile { input: i.to_path_buf(), output: output.to_path_buf() }),
        None => Ok(()),
    }
}

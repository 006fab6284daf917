//! `nimbus convert`: read grids through the native fields and write them again.
//!
//! Nothing is lost without a word: file-level metadata is always kept; grids of value types that
//! nimbus does not convert (bool, int32, double, points, ...) are listed in the report and, with
//! [`ConvertOptions::pass_through`], copied through OpenVDB unchanged. The output may never be the
//! input (same device and inode, whatever the spelling or symlink), and a grid may be asked for
//! only once.

use crate::vdb::{self, VdbError, WriteOptions};
use std::path::{Path, PathBuf};

/// What `convert` writes.
#[derive(Clone, Debug, Default)]
pub struct ConvertOptions {
    /// Grids to convert, in this order; empty: every float and vec3s grid.
    pub names: Vec<String>,
    /// Compression and half floats of the output.
    pub write: WriteOptions,
    /// Also copy the grids nimbus does not convert, unchanged, through OpenVDB (only when
    /// `names` is empty).
    pub pass_through: bool,
}

/// What a conversion did.
#[derive(Clone, Debug, Default)]
pub struct ConvertReport {
    /// Names of the grids converted through native fields.
    pub written: Vec<String>,
    /// Grids copied unchanged through OpenVDB: (name, value type).
    pub passed_through: Vec<(String, String)>,
    /// Grids left out because of their type: (name, value type).
    pub skipped: Vec<(String, String)>,
    /// File-level metadata entries kept (listed kinds plus other kinds).
    pub file_metadata: usize,
}

/// Errors of `convert`.
#[derive(Debug, thiserror::Error)]
pub enum ConvertError {
    /// Reading or writing failed.
    #[error(transparent)]
    Vdb(#[from] VdbError),
    /// The output is the input file: writing it would replace the input while reading it.
    #[error("the output {} is the input file {} (same device and inode); write to another path", output.display(), input.display())]
    SameFile {
        /// The input path as given.
        input: PathBuf,
        /// The output path as given.
        output: PathBuf,
    },
    /// A grid was asked for more than once.
    #[error("grid {0:?} is asked for more than once (each --grid once)")]
    DuplicateGrid(String),
    /// `pass_through` together with named grids.
    #[error("passing other grids through applies to whole-file conversions; leave out --grid")]
    PassThroughWithNames,
}

/// Convert `input` to `output` (see the module documentation).
pub fn convert(input: &Path, output: &Path, opts: &ConvertOptions) -> Result<ConvertReport, ConvertError> {
    if crate::output::same_file(input, output) {
        return Err(ConvertError::SameFile { input: input.to_path_buf(), output: output.to_path_buf() });
    }
    for (i, n) in opts.names.iter().enumerate() {
        if opts.names[..i].contains(n) {
            return Err(ConvertError::DuplicateGrid(n.clone()));
        }
    }
    if opts.pass_through && !opts.names.is_empty() {
        return Err(ConvertError::PassThroughWithNames);
    }
    let pick = (!opts.names.is_empty()).then_some(&opts.names[..]);
    let file = vdb::read_file(input, pick)?;
    let meta = vdb::read_file_metadata(input)?;
    let grids: Vec<_> = file.grids.into_iter().map(|(g, _)| g).collect();
    let (passed, skipped): (Vec<_>, Vec<_>) = if opts.pass_through {
        (file.skipped, Vec::new())
    } else {
        (Vec::new(), file.skipped)
    };
    let names: Vec<String> = passed.iter().map(|d| d.name.clone()).collect();
    let others = vdb::read_grids_opaque(input, &names)?;
    let written = grids.iter().map(|g| g.name.clone()).collect();
    vdb::write_file_owned(output, grids, &others, Some(&meta), opts.write)?;
    Ok(ConvertReport {
        written,
        passed_through: passed.into_iter().map(|d| (d.name, d.value_type)).collect(),
        skipped: skipped.into_iter().map(|d| (d.name, d.value_type)).collect(),
        file_metadata: meta.entries().len() + meta.unlisted(),
    })
}

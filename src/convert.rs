//! `nimbus convert`: read grids through the native fields and write them again.

use crate::vdb::{self, VdbError, WriteOptions};
use std::path::Path;

/// What a conversion did.
#[derive(Clone, Debug, Default)]
pub struct ConvertReport {
    /// Names of the grids written.
    pub written: Vec<String>,
    /// Grids left out because of their type: (name, value type).
    pub skipped: Vec<(String, String)>,
}

/// Convert `input` to `output`: all float/vec3 grids, or only `names` (each must exist and be supported).
pub fn convert(
    input: &Path,
    output: &Path,
    names: &[String],
    opts: WriteOptions,
) -> Result<ConvertReport, VdbError> {
    let pick = (!names.is_empty()).then_some(names);
    let file = vdb::read_file(input, pick)?;
    let grids: Vec<_> = file.grids.into_iter().map(|(g, _)| g).collect();
    vdb::write_file(output, &grids, opts)?;
    Ok(ConvertReport {
        written: grids.iter().map(|g| g.name.clone()).collect(),
        skipped: file
            .skipped
            .into_iter()
            .map(|d| (d.name, d.value_type))
            .collect(),
    })
}

//! Atomic output: files are written to a temporary sibling and renamed into place.
//!
//! A failed or interrupted write never leaves a partial file at the destination, and an existing
//! file there stays untouched until the new one is complete.

use crate::error::OutputError;
use std::path::{Path, PathBuf};

/// Write `dest` atomically: `write` fills the temporary path; on success it is renamed to `dest`.
///
/// The temporary file lives in `dest`'s directory (so the rename is atomic) and is removed if
/// `write` fails. Errors of `write` are passed through; I/O errors of the temporary file become `E`
/// through `From<OutputError>`.
pub fn write_atomic<E, F>(dest: &Path, write: F) -> Result<(), E>
where
    F: FnOnce(&Path) -> Result<(), E>,
    E: From<OutputError>,
{
    let io_err = |source| OutputError::Io {
        path: dest.to_path_buf(),
        source,
    };
    let dir = match dest.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = dest
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = tempfile::Builder::new()
        .prefix(&format!(".{name}."))
        .suffix(".tmp")
        .tempfile_in(&dir)
        .map_err(io_err)?
        .into_temp_path();
    write(&tmp)?;
    tmp.persist(dest).map_err(|e| io_err(e.error))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failed_write_leaves_nothing_and_keeps_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let dest = dir.path().join("out.bin");
        std::fs::write(&dest, b"old").unwrap();
        let r: Result<(), OutputError> = write_atomic(&dest, |p| {
            std::fs::write(p, b"partial").unwrap();
            Err(OutputError::Io {
                path: p.to_path_buf(),
                source: std::io::Error::other("boom"),
            })
        });
        assert!(r.is_err());
        assert_eq!(std::fs::read(&dest).unwrap(), b"old");
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            1,
            "temporary file left behind"
        );
        write_atomic::<OutputError, _>(&dest, |p| {
            std::fs::write(p, b"new").map_err(|source| OutputError::Io {
                path: p.into(),
                source,
            })
        })
        .unwrap();
        assert_eq!(std::fs::read(&dest).unwrap(), b"new");
    }
}

//! Atomic output: files are written to a temporary sibling and renamed into place.
//!
//! A failed or interrupted write never leaves a partial file at the destination, and an existing
//! file there stays untouched until the new one is complete. The finished file gets the ordinary
//! permissions of an output (`rw-r--r--`), not the private ones of a temporary file.

use crate::error::OutputError;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Permissions of a finished output file.
const OUTPUT_MODE: u32 = 0o644;

/// Write `dest` atomically: `write` fills the temporary path; on success it is renamed to `dest`.
///
/// The temporary file lives in `dest`'s directory (so the rename is atomic) and is removed if
/// `write` fails. Errors of `write` are passed through; I/O errors of the temporary file become `E`
/// through `From<OutputError>`, naming `dest`.
pub fn write_atomic<E, F>(dest: &Path, write: F) -> Result<(), E>
where
    F: FnOnce(&Path) -> Result<(), E>,
    E: From<OutputError>,
{
    let dir = match dest.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = dest.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = tempfile::Builder::new()
        .prefix(&format!(".{name}."))
        .suffix(".tmp")
        .tempfile_in(&dir)
        .map_err(|source| io_error(dest, "create a temporary file", source))?
        .into_temp_path();
    write(&tmp)?;
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&tmp, std::fs::Permissions::from_mode(OUTPUT_MODE))
            .map_err(|source| io_error(dest, "set permissions", source))?;
    }
    tmp.persist(dest).map_err(|e| io_error(dest, "rename the temporary file into place", e.error))?;
    Ok(())
}

/// Like [`write_atomic`] for writers that stream: `write` fills a buffered writer, which is flushed
/// and synced to disk before the rename.
pub fn write_atomic_stream<E, F>(dest: &Path, write: F) -> Result<(), E>
where
    F: FnOnce(&mut BufWriter<std::fs::File>) -> Result<(), E>,
    E: From<OutputError>,
{
    write_atomic(dest, |tmp| {
        let file = std::fs::File::create(tmp).map_err(|source| io_error(dest, "open the temporary file", source))?;
        let mut w = BufWriter::new(file);
        write(&mut w)?;
        w.flush().map_err(|source| io_error(dest, "write", source))?;
        w.get_ref().sync_all().map_err(|source| io_error(dest, "sync", source))?;
        Ok(())
    })
}

fn io_error(dest: &Path, action: &'static str, source: std::io::Error) -> OutputError {
    OutputError::Io { path: dest.to_path_buf(), action, source }
}

/// Write the text file `dest` atomically.
pub fn write_text_atomic(dest: &Path, text: &str) -> Result<(), OutputError> {
    write_atomic_stream(dest, |w| w.write_all(text.as_bytes()).map_err(|source| io_error(dest, "write", source)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    fn fail(p: &Path) -> OutputError {
        OutputError::Io { path: p.to_path_buf(), action: "test", source: std::io::Error::other("boom") }
    }

    #[test]
    fn failed_write_leaves_nothing_and_keeps_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let dest = dir.path().join("out.bin");
        std::fs::write(&dest, b"old").unwrap();
        let r: Result<(), OutputError> = write_atomic(&dest, |p| {
            std::fs::write(p, b"partial").unwrap();
            Err(fail(p))
        });
        assert!(r.is_err());
        let r: Result<(), OutputError> = write_atomic_stream(&dest, |w| {
            w.write_all(b"partial").unwrap();
            Err(fail(&dest))
        });
        assert!(r.is_err());
        assert_eq!(std::fs::read(&dest).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "temporary file left behind");
    }

    #[test]
    fn finished_files_have_output_permissions() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a.bin");
        let b = dir.path().join("b.bin");
        write_atomic::<OutputError, _>(&a, |p| std::fs::write(p, b"new").map_err(|_| fail(p))).unwrap();
        write_atomic_stream::<OutputError, _>(&b, |w| w.write_all(b"streamed").map_err(|_| fail(&b))).unwrap();
        assert_eq!(std::fs::read(&a).unwrap(), b"new");
        assert_eq!(std::fs::read(&b).unwrap(), b"streamed");
        for p in [&a, &b] {
            assert_eq!(std::fs::metadata(p).unwrap().permissions().mode() & 0o777, OUTPUT_MODE);
        }
    }
}

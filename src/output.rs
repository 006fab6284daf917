//! Atomic output: files are written to a temporary sibling and renamed into place.
//!
//! A failed or interrupted write never leaves a partial file at the destination, and an existing
//! file there stays untouched until the new one is complete. What sits at the destination decides
//! how it is replaced, and nothing that is not a regular file is ever unlinked:
//!
//! * nothing, or a **regular file**: the new file is written next to it and renamed over it
//!   (atomic). A new file gets the ordinary permissions of an output (`rw-r--r--`); a replaced
//!   file keeps its own permission bits.
//! * a **symbolic link** (a chain of them, relative or absolute, dangling or not): it is followed
//!   and its final target is what gets replaced or created; the link itself stays.
//! * a **device node or FIFO**: the complete output is first written to a temporary file in the
//!   system's temporary directory, then copied into the destination, opened for writing in place
//!   (without creating or truncating it). `nimbus convert in.vdb /dev/null` writes to the device.
//! * a **socket** or a **directory**: refused with an error naming the path.
//!
//! [`same_file`] tells whether an output would overwrite an input (same device and inode, through
//! any symlink or spelling of the path); commands that read and write files refuse that.

use crate::error::OutputError;
use std::io::{BufWriter, Write};
use std::os::unix::fs::{FileTypeExt, MetadataExt};
use std::path::{Path, PathBuf};

/// Permissions of a finished output file.
const OUTPUT_MODE: u32 = 0o644;

/// Symbolic links followed before giving up (Linux's own limit, `MAXSYMLINKS`).
const MAX_SYMLINKS: usize = 40;

/// Where an output really goes, once symlinks are followed.
#[derive(Debug)]
enum Target {
    /// A regular file (existing, with its permission bits) or a new one: replaced by a rename.
    File { path: PathBuf, mode: Option<u32> },
    /// A device node or FIFO: written in place, never unlinked.
    InPlace(PathBuf),
}

/// Follow `dest` through symlinks to what it names, and classify it.
fn resolve(dest: &Path) -> Result<Target, OutputError> {
    let mut p = dest.to_path_buf();
    for _ in 0..=MAX_SYMLINKS {
        let meta = match std::fs::symlink_metadata(&p) {
            Ok(m) => m,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Ok(Target::File { path: p, mode: None });
            }
            Err(source) => return Err(io_error(dest, "inspect the destination", source)),
        };
        let ft = meta.file_type();
        if ft.is_symlink() {
            let link = std::fs::read_link(&p).map_err(|source| io_error(dest, "read the symbolic link", source))?;
            p = if link.is_absolute() {
                link
            } else {
                p.parent().map_or_else(|| PathBuf::from("."), Path::to_path_buf).join(link)
            };
        } else if ft.is_file() {
            use std::os::unix::fs::PermissionsExt;
            return Ok(Target::File { path: p, mode: Some(meta.permissions().mode() & 0o7777) });
        } else if ft.is_dir() {
            return Err(refusal(dest, &p, "is a directory"));
        } else if ft.is_socket() {
            return Err(refusal(dest, &p, "is a socket (nimbus writes regular files, devices and FIFOs)"));
        } else {
            // Character or block device, FIFO.
            return Ok(Target::InPlace(p));
        }
    }
    Err(refusal(dest, dest, "has too many levels of symbolic links"))
}

fn refusal(dest: &Path, target: &Path, why: &str) -> OutputError {
    let what = if target == dest { dest.display().to_string() } else { format!("{} (the target of the link)", target.display()) };
    OutputError::Io {
        path: dest.to_path_buf(),
        action: "write there",
        source: std::io::Error::other(format!("{what} {why}")),
    }
}

/// Whether `a` and `b` are the same existing file (same device and inode; symlinks followed).
///
/// `false` when either does not exist. Commands use it to refuse writing an output over one of
/// their inputs, whatever path spelling or link leads there.
pub fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
        _ => false,
    }
}

/// Write `dest` atomically: `write` fills the temporary path; on success it is renamed to `dest`.
///
/// The temporary file lives in the directory of the file finally replaced (so the rename is
/// atomic) and is removed if `write` fails. A symlink at `dest` is followed; a device node or FIFO
/// is written in place once the output is complete (see the module documentation). Errors of
/// `write` are passed through; I/O errors of the temporary file become `E` through
/// `From<OutputError>`, naming `dest`.
pub fn write_atomic<E, F>(dest: &Path, write: F) -> Result<(), E>
where
    F: FnOnce(&Path) -> Result<(), E>,
    E: From<OutputError>,
{
    if dest.file_name().is_none() {
        return Err(OutputError::Io {
            path: dest.to_path_buf(),
            action: "write there",
            source: std::io::Error::other("the path has no file name"),
        }
        .into());
    }
    match resolve(dest)? {
        Target::File { path, mode } => replace_file(dest, &path, mode, write),
        Target::InPlace(path) => write_in_place(dest, &path, write),
    }
}

/// Write into a temporary sibling of `path`, then rename it over `path`.
fn replace_file<E, F>(dest: &Path, path: &Path, mode: Option<u32>, write: F) -> Result<(), E>
where
    F: FnOnce(&Path) -> Result<(), E>,
    E: From<OutputError>,
{
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = tempfile::Builder::new()
        .prefix(&format!(".{name}."))
        .suffix(".tmp")
        .tempfile_in(&dir)
        .map_err(|source| io_error(dest, "create a temporary file", source))?
        .into_temp_path();
    write(&tmp)?;
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&tmp, std::fs::Permissions::from_mode(mode.unwrap_or(OUTPUT_MODE)))
            .map_err(|source| io_error(dest, "set permissions", source))?;
    }
    tmp.persist(path).map_err(|e| io_error(dest, "rename the temporary file into place", e.error))?;
    Ok(())
}

/// Write the complete output to a temporary file, then copy it into the device or FIFO `path`
/// (opened for writing, neither created nor truncated nor unlinked).
fn write_in_place<E, F>(dest: &Path, path: &Path, write: F) -> Result<(), E>
where
    F: FnOnce(&Path) -> Result<(), E>,
    E: From<OutputError>,
{
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = tempfile::Builder::new()
        .prefix(&format!("nimbus-{name}."))
        .suffix(".tmp")
        .tempfile()
        .map_err(|source| io_error(dest, "create a temporary file", source))?
        .into_temp_path();
    write(&tmp)?;
    let mut src = std::fs::File::open(&tmp).map_err(|source| io_error(dest, "reopen the temporary file", source))?;
    let mut out = std::fs::OpenOptions::new()
        .write(true)
        .open(path)
        .map_err(|source| io_error(dest, "open the device or FIFO for writing", source))?;
    std::io::copy(&mut src, &mut out).map_err(|source| io_error(dest, "write", source))?;
    out.flush().map_err(|source| io_error(dest, "write", source))?;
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

    /// What each writer variant writes, to be checked at the destination.
    fn write_all_variants(dest: &Path) -> Vec<Vec<u8>> {
        write_atomic::<OutputError, _>(dest, |p| std::fs::write(p, b"path").map_err(|_| fail(p))).unwrap();
        let a = b"path".to_vec();
        write_atomic_stream::<OutputError, _>(dest, |w| w.write_all(b"stream").map_err(|_| fail(dest))).unwrap();
        write_text_atomic(dest, "text").unwrap();
        vec![a, b"stream".to_vec(), b"text".to_vec()]
    }

    #[test]
    fn symlinks_are_followed_and_kept() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("target.bin");
        std::fs::write(&target, b"old").unwrap();
        std::fs::set_permissions(&target, std::fs::Permissions::from_mode(0o600)).unwrap();
        std::fs::create_dir(dir.path().join("sub")).unwrap();
        // A relative link to a relative link to the file.
        let link1 = dir.path().join("sub/link1");
        std::os::unix::fs::symlink("../target.bin", &link1).unwrap();
        let link2 = dir.path().join("link2");
        std::os::unix::fs::symlink("sub/link1", &link2).unwrap();
        write_text_atomic(&link2, "new").unwrap();
        assert!(std::fs::symlink_metadata(&link2).unwrap().file_type().is_symlink());
        assert!(std::fs::symlink_metadata(&link1).unwrap().file_type().is_symlink());
        assert_eq!(std::fs::read(&target).unwrap(), b"new");
        assert_eq!(std::fs::metadata(&target).unwrap().permissions().mode() & 0o777, 0o600, "mode kept");
        // A dangling link: its target is created.
        let dangling = dir.path().join("dangling");
        std::os::unix::fs::symlink("sub/created.bin", &dangling).unwrap();
        write_text_atomic(&dangling, "made").unwrap();
        assert!(std::fs::symlink_metadata(&dangling).unwrap().file_type().is_symlink());
        assert_eq!(std::fs::read(dir.path().join("sub/created.bin")).unwrap(), b"made");
        // A loop is refused, naming the path.
        let (la, lb) = (dir.path().join("la"), dir.path().join("lb"));
        std::os::unix::fs::symlink("lb", &la).unwrap();
        std::os::unix::fs::symlink("la", &lb).unwrap();
        let e = write_text_atomic(&la, "x").unwrap_err().to_string();
        assert!(e.contains("la") && e.contains("symbolic links"), "{e}");
        assert!(std::fs::symlink_metadata(&la).unwrap().file_type().is_symlink());
    }

    #[test]
    fn fifo_is_written_in_place_never_unlinked() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("pipe");
        let st = std::process::Command::new("mkfifo").arg(&fifo).status().unwrap();
        assert!(st.success());
        for expected in [b"path".to_vec(), b"stream".to_vec(), b"text".to_vec()] {
            let f2 = fifo.clone();
            let reader = std::thread::spawn(move || std::fs::read(&f2).unwrap());
            match expected.as_slice() {
                b"path" => write_atomic::<OutputError, _>(&fifo, |p| std::fs::write(p, b"path").map_err(|_| fail(p))).unwrap(),
                b"stream" => write_atomic_stream::<OutputError, _>(&fifo, |w| w.write_all(b"stream").map_err(|_| fail(&fifo))).unwrap(),
                _ => write_text_atomic(&fifo, "text").unwrap(),
            }
            assert_eq!(reader.join().unwrap(), expected);
            assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo(), "FIFO replaced");
        }
        // A failed write never opens the FIFO (a reader would block) and leaves it in place.
        let r: Result<(), OutputError> = write_atomic(&fifo, |p| Err(fail(p)));
        assert!(r.is_err());
        assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "nothing left next to the FIFO");
    }

    #[test]
    fn device_node_is_written_in_place_never_unlinked() {
        // A private copy of the null device (character device 1:3), made inside a temporary
        // folder; the system's /dev is never touched. Needs root (CAP_MKNOD), as `make test` runs.
        let dir = tempfile::tempdir().unwrap();
        let dev = dir.path().join("null");
        let made = std::process::Command::new("mknod").arg(&dev).args(["c", "1", "3"]).status().unwrap();
        if !made.success() {
            assert_ne!(current_uid(), 0, "mknod failed as root");
            eprintln!("skipped: mknod needs root");
            return;
        }
        let before = std::fs::symlink_metadata(&dev).unwrap();
        // Through a symlink too.
        let link = dir.path().join("link");
        std::os::unix::fs::symlink(&dev, &link).unwrap();
        for p in [&dev, &link] {
            write_all_variants(p);
            let after = std::fs::symlink_metadata(&dev).unwrap();
            assert!(after.file_type().is_char_device(), "device replaced by a regular file");
            assert_eq!((after.ino(), after.rdev()), (before.ino(), before.rdev()));
        }
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2, "nothing left next to the device");
    }

    /// The real user id (from /proc, without a libc dependency).
    fn current_uid() -> u32 {
        std::fs::metadata("/proc/self").map(|m| m.uid()).unwrap_or(u32::MAX)
    }

    #[test]
    fn sockets_and_directories_are_refused_and_left_alone() {
        let dir = tempfile::tempdir().unwrap();
        let sock = dir.path().join("sock");
        let _l = std::os::unix::net::UnixListener::bind(&sock).unwrap();
        let e = write_text_atomic(&sock, "x").unwrap_err().to_string();
        assert!(e.contains("sock") && e.contains("socket"), "{e}");
        assert!(std::fs::symlink_metadata(&sock).unwrap().file_type().is_socket());
        let sub = dir.path().join("sub");
        std::fs::create_dir(&sub).unwrap();
        let e = write_text_atomic(&sub, "x").unwrap_err().to_string();
        assert!(e.contains("directory"), "{e}");
        assert!(sub.is_dir());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2, "no temporary file left");
    }

    #[test]
    fn same_file_sees_through_links_and_spellings() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a.vdb");
        std::fs::write(&a, b"x").unwrap();
        let link = dir.path().join("l.vdb");
        std::os::unix::fs::symlink("a.vdb", &link).unwrap();
        let hard = dir.path().join("h.vdb");
        std::fs::hard_link(&a, &hard).unwrap();
        let odd = dir.path().join(".").join("a.vdb");
        for p in [&a, &link, &hard, &odd] {
            assert!(same_file(&a, p), "{}", p.display());
        }
        let b = dir.path().join("b.vdb");
        std::fs::write(&b, b"x").unwrap();
        assert!(!same_file(&a, &b));
        assert!(!same_file(&a, &dir.path().join("missing.vdb")));
    }
}

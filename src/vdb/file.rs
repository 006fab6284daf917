//! Reading, listing and (atomically) writing `.vdb` files.

use std::ffi::{CString, c_char};
use std::path::Path;
use std::ptr::NonNull;

use super::error::{Context, Result, VdbError, check, new_status};
use super::grid::{VdbGrid, cstring};
use super::raw::{Compression, GridDesc, MetaValue, WriteOptions};
use super::{init, sys};

fn path_cstring(path: &Path) -> Result<CString> {
    use std::os::unix::ffi::OsStrExt;
    CString::new(path.as_os_str().as_bytes()).map_err(|_| VdbError::InvalidArgument {
        message: format!("path {} contains a NUL byte", path.display()),
    })
}

/// Owns a shim grid set until its handles are taken.
struct GridSet(*mut sys::nvdb_grid_set);

impl Drop for GridSet {
    fn drop(&mut self) {
        // SAFETY: the set came from the shim; NULL is accepted.
        unsafe { sys::nvdb_grid_set_free(self.0) };
    }
}

impl GridSet {
    /// Move every handle out of the set into `VdbGrid`s.
    fn into_grids(self, source: &Path) -> Result<Vec<VdbGrid>> {
        // SAFETY: valid set pointer.
        let len = unsafe { sys::nvdb_grid_set_len(self.0) };
        let mut out = Vec::with_capacity(len);
        for i in 0..len {
            // SAFETY: index in range; each handle is taken once.
            let ptr = unsafe { sys::nvdb_grid_set_take(self.0, i) };
            let ptr = NonNull::new(ptr).ok_or_else(|| VdbError::Openvdb {
                message: format!("grid {i} of {} missing", source.display()),
            })?;
            out.push(VdbGrid::from_handle(ptr, Some(source))?);
        }
        Ok(out)
    }
}

/// Name, value type and class of every grid in a file (in name order), read from metadata only.
pub fn list_grids(path: impl AsRef<Path>) -> Result<Vec<GridDesc>> {
    init()?;
    let path = path.as_ref();
    let cpath = path_cstring(path)?;
    let mut set: *mut sys::nvdb_grid_set = std::ptr::null_mut();
    let mut st = new_status();
    // SAFETY: valid C string and out-pointers.
    let code = unsafe { sys::nvdb_file_list(cpath.as_ptr(), &mut set, &mut st) };
    let set = GridSet(set);
    check(
        code,
        &st,
        Context {
            file: Some(path),
            ..Default::default()
        },
    )?;
    Ok(set
        .into_grids(path)?
        .iter()
        .map(|g| GridDesc {
            name: g.name().to_owned(),
            value_type: g.value_type().to_owned(),
            class: g.class(),
        })
        .collect())
}

/// Read grids of a file: all (in file order) or the named ones (in the given order).
///
/// Grids whose value type is not `float` or `vec3s` are an `UnsupportedType` error naming the
/// file and grid; ask for the supported grids by name to skip them.
pub fn read_grids(path: impl AsRef<Path>, names: Option<&[String]>) -> Result<Vec<VdbGrid>> {
    read_grids_impl(path.as_ref(), names, false)
}

/// [`read_grids`] of named grids whose leaves are checked but left in the file until
/// `VdbGrid::move_leaves` decodes them straight into native blocks (`nvdb_file_read_deferred`):
/// for handles that are moved whole at once (`grid_from_handle`).
pub(crate) fn read_grids_deferred(path: &Path, names: &[String]) -> Result<Vec<VdbGrid>> {
    read_grids_impl(path, Some(names), true)
}

/// [`read_grids`], the leaves left in the file with `defer` (named grids only).
fn read_grids_impl(path: &Path, names: Option<&[String]>, defer: bool) -> Result<Vec<VdbGrid>> {
    init()?;
    let cpath = path_cstring(path)?;
    let cnames = names
        .unwrap_or_default()
        .iter()
        .map(|n| cstring(n, "grid name"))
        .collect::<Result<Vec<_>>>()?;
    let name_ptrs: Vec<*const c_char> = cnames.iter().map(|c| c.as_ptr()).collect();
    let mut set: *mut sys::nvdb_grid_set = std::ptr::null_mut();
    let mut st = new_status();
    let read = if defer { sys::nvdb_file_read_deferred } else { sys::nvdb_file_read };
    // SAFETY: the name array holds `len` valid C strings (or is NULL for "all grids"); both
    // entry points take the same arguments.
    let code = unsafe {
        read(
            cpath.as_ptr(),
            if names.is_some() {
                name_ptrs.as_ptr()
            } else {
                std::ptr::null()
            },
            name_ptrs.len(),
            &mut set,
            &mut st,
        )
    };
    let set = GridSet(set);
    check(
        code,
        &st,
        Context {
            file: Some(path),
            names,
            ..Default::default()
        },
    )?;
    let grids = set.into_grids(path)?;
    for g in &grids {
        g.require_supported()?;
    }
    Ok(grids)
}

/// Read the named grids of a file whatever their value type (bool, int32, double, points...),
/// as opaque handles that [`write_grids_with`] can write back unchanged. Only their name, type,
/// class, transform and metadata can be inspected.
pub fn read_grids_opaque(path: impl AsRef<Path>, names: &[String]) -> Result<Vec<VdbGrid>> {
    init()?;
    let path = path.as_ref();
    if names.is_empty() {
        return Ok(Vec::new());
    }
    let cpath = path_cstring(path)?;
    let cnames = names.iter().map(|n| cstring(n, "grid name")).collect::<Result<Vec<_>>>()?;
    let name_ptrs: Vec<*const c_char> = cnames.iter().map(|c| c.as_ptr()).collect();
    let mut set: *mut sys::nvdb_grid_set = std::ptr::null_mut();
    let mut st = new_status();
    // SAFETY: the name array holds `len` valid C strings that outlive the call.
    let code = unsafe { sys::nvdb_file_read(cpath.as_ptr(), name_ptrs.as_ptr(), name_ptrs.len(), &mut set, &mut st) };
    let set = GridSet(set);
    check(code, &st, Context { file: Some(path), names: Some(names), ..Default::default() })?;
    set.into_grids(path)
}

/// The file-level metadata of a `.vdb` file (OpenVDB's file `MetaMap`), kept whole so that it
/// can be written back unchanged.
pub struct FileMetadata {
    ptr: NonNull<sys::nvdb_file_meta>,
    entries: Vec<(String, MetaValue)>,
    unlisted: usize,
}

// SAFETY: the handle is never mutated after creation; the shim only reads it.
unsafe impl Send for FileMetadata {}
unsafe impl Sync for FileMetadata {}

impl Drop for FileMetadata {
    fn drop(&mut self) {
        // SAFETY: the pointer came from the shim and is freed exactly once.
        unsafe { sys::nvdb_file_meta_free(self.ptr.as_ptr()) };
    }
}

impl std::fmt::Debug for FileMetadata {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FileMetadata").field("entries", &self.entries).field("unlisted", &self.unlisted).finish()
    }
}

impl FileMetadata {
    /// Entries of the kinds nimbus knows (strings, numbers, 3-vectors), in name order.
    pub fn entries(&self) -> &[(String, MetaValue)] {
        &self.entries
    }
    /// Entries of other kinds (matrices, user types): not listed, but written back.
    pub fn unlisted(&self) -> usize {
        self.unlisted
    }
    /// Whether the file has no file-level metadata at all.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty() && self.unlisted == 0
    }
}

/// Read the file-level metadata of `path`.
pub fn read_file_metadata(path: impl AsRef<Path>) -> Result<FileMetadata> {
    init()?;
    let path = path.as_ref();
    let cpath = path_cstring(path)?;
    let mut ptr: *mut sys::nvdb_file_meta = std::ptr::null_mut();
    let mut st = new_status();
    // SAFETY: valid C string and out-pointers.
    let code = unsafe { sys::nvdb_file_read_meta(cpath.as_ptr(), &mut ptr, &mut st) };
    // Own the handle before checking, so that nothing leaks on error.
    let owned = NonNull::new(ptr);
    check(code, &st, Context { file: Some(path), ..Default::default() })?;
    let ptr = owned.ok_or_else(|| VdbError::Openvdb { message: "file metadata handle missing".into() })?;
    FileMetadata::from_ptr(ptr, Some(path))
}

impl FileMetadata {
    /// File-level metadata holding `entries` (names non-empty; a later equal name wins).
    pub fn new(entries: &[(String, MetaValue)]) -> Result<FileMetadata> {
        init()?;
        let names = entries.iter().map(|(k, _)| cstring(k, "metadata name")).collect::<Result<Vec<_>>>()?;
        let sys_entries: Vec<sys::nvdb_meta> =
            entries.iter().zip(&names).map(|((_, v), k)| super::grid::meta_to_sys(k, v)).collect();
        let mut ptr: *mut sys::nvdb_file_meta = std::ptr::null_mut();
        let mut st = new_status();
        // SAFETY: `sys_entries` holds `len` records whose strings (`names`, the values' strings)
        // outlive the call.
        let code = unsafe { sys::nvdb_file_meta_create(sys_entries.as_ptr(), sys_entries.len(), &mut ptr, &mut st) };
        let owned = NonNull::new(ptr);
        check(code, &st, Context::default())?;
        let ptr = owned.ok_or_else(|| VdbError::Openvdb { message: "file metadata handle missing".into() })?;
        FileMetadata::from_ptr(ptr, None)
    }

    /// Take ownership of a shim handle and cache its listed entries.
    fn from_ptr(ptr: NonNull<sys::nvdb_file_meta>, path: Option<&Path>) -> Result<FileMetadata> {
    let mut meta = FileMetadata { ptr, entries: Vec::new(), unlisted: 0 };
    // SAFETY: valid handle.
    let (len, unlisted) = unsafe { (sys::nvdb_file_meta_len(ptr.as_ptr()), sys::nvdb_file_meta_unlisted(ptr.as_ptr())) };
    meta.unlisted = unlisted;
    for i in 0..len {
        let mut m = sys::nvdb_meta::default();
        let mut st = new_status();
        // SAFETY: index in range; the entry's pointers stay valid while `meta` lives.
        let code = unsafe { sys::nvdb_file_meta_get(ptr.as_ptr(), i, &mut m, &mut st) };
        check(code, &st, Context { file: path, ..Default::default() })?;
        if let Some(v) = super::grid::meta_from_sys(&m) {
            let name = if m.name.is_null() {
                String::new()
            } else {
                // SAFETY: NUL-terminated name owned by the handle.
                unsafe { std::ffi::CStr::from_ptr(m.name) }.to_string_lossy().into_owned()
            };
            meta.entries.push((name, v));
        }
    }
    Ok(meta)
    }
}

/// On the calling thread, write `.vdb` files with OpenVDB's own serial buffer writer (`true`)
/// instead of the shim's parallel one (`false`, the default), which writes the same bytes: the
/// reference the parallel writer is tested against (`tests/files.rs`).
pub fn set_reference_writer(on: bool) {
    // SAFETY: sets a thread-local flag in the shim; no pointers, cannot fail.
    unsafe { sys::nvdb_set_reference_writer(on as i32) };
}

/// Write grids to `path` atomically: into a temporary file in the same directory, then renamed
/// over `path`. On failure nothing is left behind and an existing `path` is untouched. (See
/// `crate::output` for symlinks, devices and FIFOs.)
pub fn write_grids(
    path: impl AsRef<Path>,
    grids: &[&VdbGrid],
    options: WriteOptions,
) -> Result<()> {
    write_grids_with(path, grids, None, options)
}

/// [`write_grids`] with file-level metadata (`None`: none). Grids of any value type are written.
pub fn write_grids_with(
    path: impl AsRef<Path>,
    grids: &[&VdbGrid],
    file_meta: Option<&FileMetadata>,
    options: WriteOptions,
) -> Result<()> {
    init()?;
    let path = path.as_ref();
    let classes: Vec<_> = grids.iter().map(|g| g.class()).collect();
    let options = WriteOptions { compression: options.compression.resolve(&classes), ..options };
    if options.compression == Compression::Blosc && !super::has_blosc() {
        return Err(VdbError::NoBlosc {
            file: path.to_path_buf(),
        });
    }
    if path.file_name().is_none() {
        return Err(VdbError::Write {
            file: path.to_path_buf(),
            message: "the path has no file name".into(),
        });
    }
    let handles: Vec<*const sys::nvdb_grid> = grids.iter().map(|g| g.as_ptr()).collect();
    let compression = match options.compression {
        Compression::None => sys::NVDB_COMPRESS_NONE,
        Compression::ActiveMask => sys::NVDB_COMPRESS_ACTIVE,
        Compression::Auto => unreachable!("resolved above"),
        Compression::Zip => sys::NVDB_COMPRESS_ZIP,
        Compression::Blosc => sys::NVDB_COMPRESS_BLOSC,
    } as i32;
    crate::output::write_atomic(path, |tmp| {
        let ctmp = path_cstring(tmp)?;
        let mut st = new_status();
        // SAFETY: `handles` holds `len` live grid handles borrowed for the call; `file_meta` is a
        // live handle or NULL.
        let code = unsafe {
            sys::nvdb_file_write(
                ctmp.as_ptr(),
                handles.as_ptr(),
                handles.len(),
                compression,
                options.half as i32,
                file_meta.map_or(std::ptr::null(), |m| m.ptr.as_ptr() as *const _),
                &mut st,
            )
        };
        // Report errors against the destination, not the temporary name.
        check(
            code,
            &st,
            Context {
                file: Some(path),
                ..Default::default()
            },
        )
    })
}

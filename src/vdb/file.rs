//! Reading, listing and (atomically) writing `.vdb` files.

use std::ffi::{CString, c_char};
use std::path::Path;
use std::ptr::NonNull;

use super::error::{Context, Result, VdbError, check, new_status};
use super::grid::{VdbGrid, cstring};
use super::raw::{Compression, GridDesc, WriteOptions};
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
    init()?;
    let path = path.as_ref();
    let cpath = path_cstring(path)?;
    let cnames = names
        .unwrap_or_default()
        .iter()
        .map(|n| cstring(n, "grid name"))
        .collect::<Result<Vec<_>>>()?;
    let name_ptrs: Vec<*const c_char> = cnames.iter().map(|c| c.as_ptr()).collect();
    let mut set: *mut sys::nvdb_grid_set = std::ptr::null_mut();
    let mut st = new_status();
    // SAFETY: the name array holds `len` valid C strings (or is NULL for "all grids").
    let code = unsafe {
        sys::nvdb_file_read(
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

/// Write grids to `path` atomically: into a temporary file in the same directory, then renamed
/// over `path`. On failure nothing is left behind and an existing `path` is untouched.
pub fn write_grids(
    path: impl AsRef<Path>,
    grids: &[&VdbGrid],
    options: WriteOptions,
) -> Result<()> {
    init()?;
    let path = path.as_ref();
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
        Compression::Zip => sys::NVDB_COMPRESS_ZIP,
        Compression::Blosc => sys::NVDB_COMPRESS_BLOSC,
    } as i32;
    crate::output::write_atomic(path, |tmp| {
        let ctmp = path_cstring(tmp)?;
        let mut st = new_status();
        // SAFETY: `handles` holds `len` live grid handles borrowed for the call.
        let code = unsafe {
            sys::nvdb_file_write(
                ctmp.as_ptr(),
                handles.as_ptr(),
                handles.len(),
                compression,
                options.half as i32,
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

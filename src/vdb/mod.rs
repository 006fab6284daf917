//! The OpenVDB bridge: the only module of nimbus that talks to OpenVDB (through the C shim in
//! `ffi/nimbus_vdb.{h,cpp}`).
//!
//! Everything here works in OpenVDB **index space**, where voxel `ijk` is centred at `ijk`;
//! nimbus's native fields centre voxel `i` at `i + 0.5` and convert when they take data from
//! `RawGrid`. Transforms use glam's column-vector convention (see `VdbTransform`).
//!
//! * `list_grids` reads a file's grid descriptions from metadata only;
//! * `read_grids` loads grids into `VdbGrid` handles (float and vec3s only);
//! * `VdbGrid::to_raw` / `VdbGrid::from_raw` copy whole grids as flat leaf buffers and tiles;
//!   `grid_from_handle` / `grid_into_handle` move leaves straight between OpenVDB leaves and
//!   native blocks in batches, freeing each side's batch once the other holds it;
//! * `write_grids` writes handles atomically (temporary file, then rename), `write_grids_with`
//!   also file-level metadata (`read_file_metadata`) and grids of any type (`read_grids_opaque`);
//! * `set_max_threads` bounds the threads OpenVDB's own (TBB) algorithms use;
//! * [`points`]: PointDataGrid files and OpenVDB's point rasterizers (cross-checks).

#![warn(missing_docs)]

mod error;
mod file;
mod frustum;
mod grid;
pub mod points;
mod raw;
mod sys;
mod threads;

use std::sync::OnceLock;

pub use error::{Result, VdbError};
pub use file::{
    FileMetadata, list_grids, read_file_metadata, read_grids, read_grids_opaque, set_reference_writer,
    write_grids, write_grids_with,
};
pub use frustum::{UnsupportedForOpenVdb, VdbFrustum, frustum_from_vdb, frustum_to_vdb};
pub use grid::VdbGrid;
pub use threads::{WorkerThrow, check_worker_exceptions, max_threads, set_max_threads};
pub use raw::{
    Compression, GridClass, GridDesc, GridStats, LEAF_DIM, LEAF_MASK_WORDS, LEAF_VOXELS, MetaValue,
    RawGrid, RawTile, ValueScan, VdbTransform, WriteOptions, leaf_offset,
};

/// Initialise OpenVDB once per process (registers its grid, metadata and map types).
pub(crate) fn init() -> Result<()> {
    static INIT: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    INIT.get_or_init(|| {
        let mut st = error::new_status();
        // SAFETY: the status pointer is valid; nvdb_initialize is idempotent.
        let code = unsafe { sys::nvdb_initialize(&mut st) };
        if code == sys::NVDB_OK as i32 {
            Ok(())
        } else {
            Err(error::message_of(&st))
        }
    })
    .clone()
    .map_err(|message| VdbError::Openvdb { message })
}

/// Whether the linked OpenVDB can write blosc-compressed files.
pub fn has_blosc() -> bool {
    // SAFETY: no arguments; never throws.
    unsafe { sys::nvdb_has_blosc() != 0 }
}

mod levelset;
mod native;
pub use levelset::{MeshToVolumeOptions, csg, mesh_to_level_set, mesh_to_level_set_with};
pub use native::{
    VdbFile, VdbValue, grid_from_handle, grid_from_raw, grid_into_handle, grid_to_handle, handle_mapping, read_handles,
    grid_to_raw, index_to_world_matrix, mapping_from_vdb, mapping_to_vdb, read_file, write_file,
    write_file_owned, write_file_with,
};

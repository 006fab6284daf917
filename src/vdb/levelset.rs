//! OpenVDB's level-set tools through the shim: mesh → level set (`tools::meshToVolume`) and CSG
//! (`tools::csg*Copy`, resampling onto the finer transform first when the transforms differ).
//!
//! Inputs and outputs are native nimbus types (`TriMesh`, `Grid`); OpenVDB handles stay inside.

use std::ptr::NonNull;

use super::error::{Context, Result, VdbError, check, new_status};
use super::grid::cstring;
use super::{VdbGrid, grid_from_handle, grid_to_handle, init, sys};
use crate::grid::{Grid, GridClass};
use crate::levelset::CsgOp;
use crate::mesh::TriMesh;

/// Take a fresh handle returned by the shim.
fn take(out: *mut sys::nvdb_grid) -> Result<VdbGrid> {
    let ptr = NonNull::new(out).ok_or_else(|| VdbError::Openvdb {
        message: "shim returned no grid".into(),
    })?;
    VdbGrid::from_handle(ptr, None)
}

/// Options of OpenVDB's `tools::meshToVolume` (its `MeshToVolumeFlags`, negated).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MeshToVolumeOptions {
    /// Renormalize the voxels next to the surface (smooths bumps of self-intersecting meshes, but
    /// replaces their exact distances by a first-order estimate). OpenVDB's default: true.
    pub renormalize: bool,
    /// Remove voxels created by self-intersecting parts of the mesh. Default: true.
    pub remove_intersecting_voxels: bool,
    /// Trim active voxels beyond the band limits. Default: true.
    pub trim_band: bool,
}

impl Default for MeshToVolumeOptions {
    /// OpenVDB's defaults, i.e. what `tools::meshToLevelSet` does.
    fn default() -> Self {
        MeshToVolumeOptions {
            renormalize: true,
            remove_intersecting_voxels: true,
            trim_band: true,
        }
    }
}

/// Narrow-band level set of `mesh` by OpenVDB with its default options (see
/// [`mesh_to_level_set_with`]).
pub fn mesh_to_level_set(
    mesh: &TriMesh,
    voxel_size: f64,
    ext_band: f64,
    int_band: f64,
    name: &str,
) -> Result<Grid> {
    mesh_to_level_set_with(
        mesh,
        voxel_size,
        ext_band,
        int_band,
        name,
        MeshToVolumeOptions::default(),
    )
}

/// Narrow-band level set of `mesh` (world units) by OpenVDB's `tools::meshToVolume` on the
/// transform `createLinearTransform(voxel_size)` (OpenVDB voxel `ijk` centred at world
/// `ijk·voxel_size`, as the native `LevelSetGrid::openvdb`); bands are half widths in voxels.
/// The grid is named `name`, class level set, background `ext_band × voxel_size` (world units).
pub fn mesh_to_level_set_with(
    mesh: &TriMesh,
    voxel_size: f64,
    ext_band: f64,
    int_band: f64,
    name: &str,
    opts: MeshToVolumeOptions,
) -> Result<Grid> {
    init()?;
    let mut flags = 0;
    if !opts.renormalize {
        flags |= sys::NVDB_MESH_NO_RENORMALIZATION;
    }
    if !opts.remove_intersecting_voxels {
        flags |= sys::NVDB_MESH_KEEP_INTERSECTING_VOXELS;
    }
    if !opts.trim_band {
        flags |= sys::NVDB_MESH_NO_BAND_TRIMMING;
    }
    let xyz: Vec<f64> = mesh.positions.iter().flat_map(|p| p.to_array()).collect();
    let tris: Vec<u32> = mesh.triangles.iter().flatten().copied().collect();
    let cname = cstring(name, "grid name")?;
    let mut out: *mut sys::nvdb_grid = std::ptr::null_mut();
    let mut st = new_status();
    // SAFETY: `xyz` holds 3 doubles per vertex and `tris` 3 indices per triangle; the shim checks
    // the indices against the vertex count; `cname` outlives the call.
    let code = unsafe {
        sys::nvdb_mesh_to_level_set(
            std::ptr::null(),
            xyz.as_ptr(),
            mesh.positions.len(),
            tris.as_ptr(),
            mesh.triangles.len(),
            voxel_size,
            ext_band as f32,
            int_band as f32,
            flags as i32,
            cname.as_ptr(),
            &mut out,
            &mut st,
        )
    };
    check(
        code,
        &st,
        Context {
            grid: Some(name),
            ..Default::default()
        },
    )?;
    grid_from_handle(take(out)?)
}

/// CSG of two level-set grids by OpenVDB (`tools::csgUnionCopy` / `csgIntersectionCopy` /
/// `csgDifferenceCopy`). Different transforms: both are first brought onto the finer one (the
/// first operand's on a tie) with `tools::resampleToMatch` (a level-set rebuild), as the native
/// `levelset::csg` does. The result carries `a`'s name and the target transform.
pub fn csg(a: &Grid, b: &Grid, op: CsgOp) -> Result<Grid> {
    init()?;
    for g in [a, b] {
        if g.class != GridClass::LevelSet || g.as_float().is_none() {
            return Err(VdbError::InvalidArgument {
                message: format!("grid {:?} is not a float level set", g.name),
            });
        }
    }
    let (ha, hb) = (grid_to_handle(a)?, grid_to_handle(b)?);
    let code_op = match op {
        CsgOp::Union => sys::NVDB_CSG_UNION,
        CsgOp::Intersection => sys::NVDB_CSG_INTERSECTION,
        CsgOp::Difference => sys::NVDB_CSG_DIFFERENCE,
    } as i32;
    let mut out: *mut sys::nvdb_grid = std::ptr::null_mut();
    let mut st = new_status();
    // SAFETY: both handles are valid for the call; the shim does not modify them.
    let code =
        unsafe { sys::nvdb_level_set_csg(ha.as_ptr(), hb.as_ptr(), code_op, &mut out, &mut st) };
    check(
        code,
        &st,
        Context {
            grid: Some(&a.name),
            ..Default::default()
        },
    )?;
    let mut g = grid_from_handle(take(out)?)?;
    g.name = a.name.clone();
    Ok(g)
}

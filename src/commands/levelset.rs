//! `nimbus mesh2ls` and `nimbus csg`.

use super::CommandError;
use crate::grid::{Grid, GridClass};
use crate::levelset::{self, CsgOp, LevelSetError, LevelSetParams, Sign, VoxelSizing};
use crate::mesh::{ObjOptions, TriMesh, load_obj};
use crate::vdb::{self, WriteOptions};
use std::path::Path;

/// Which implementation builds or combines level sets.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Engine {
    /// nimbus's own `levelset` module.
    Native,
    /// OpenVDB's tools through the shim.
    OpenVdb,
}

/// Options of `mesh2ls`.
#[derive(Clone, Debug)]
pub struct Mesh2LsOptions {
    /// Voxel size (world units) or voxels along the mesh's longest axis.
    pub voxel: VoxelSizing,
    /// Exterior half band (voxels).
    pub ext_band: f64,
    /// Interior half band (voxels).
    pub int_band: f64,
    /// Engine that builds the level set.
    pub engine: Engine,
    /// Sign rule (`None`: the engine's own, winding number for native, flood fill for OpenVDB,
    /// which has no other).
    pub sign: Option<Sign>,
    /// Name of the output grid.
    pub name: String,
}

/// What `mesh2ls` did.
#[derive(Clone, Debug)]
pub struct Mesh2LsReport {
    /// Triangles converted.
    pub triangles: usize,
    /// Voxel size used (world units).
    pub voxel_size: f64,
    /// Active voxels of the level set.
    pub active_voxels: u64,
    /// What the OBJ loader warned about (missing materials, non-UTF-8 bytes, ...).
    pub warnings: Vec<String>,
}

/// Voxel size (world units) that `sizing` gives for `mesh` (the native rule for `--dim`).
fn voxel_size_for(mesh: &TriMesh, sizing: VoxelSizing) -> Result<f64, LevelSetError> {
    let (lo, hi) = mesh.bounds().ok_or(LevelSetError::EmptyMesh)?;
    let h = match sizing {
        VoxelSizing::Size(h) => h,
        VoxelSizing::LongestAxis(0) => {
            return Err(LevelSetError::InvalidParams(
                "resolution must be at least 1".into(),
            ));
        }
        VoxelSizing::LongestAxis(n) => (hi - lo).max_element() / n as f64,
    };
    if !(h.is_finite() && h > 0.0) {
        return Err(LevelSetError::InvalidParams(format!(
            "voxel size {h} must be finite and positive (flat mesh?)"
        )));
    }
    Ok(h)
}

/// Level-set grid (class level set, background `ext_band × voxel size`) of a mesh by `opts.engine`.
pub fn mesh_to_level_set_grid(mesh: &TriMesh, opts: &Mesh2LsOptions) -> Result<Grid, CommandError> {
    let ls_err = |error| CommandError::LevelSet {
        what: format!("grid {:?}", opts.name),
        error,
    };
    if mesh.face_count() == 0 {
        return Err(ls_err(LevelSetError::EmptyMesh));
    }
    let h = voxel_size_for(mesh, opts.voxel).map_err(ls_err)?;
    // The same estimate and limits for both engines, before any work (OpenVDB has none).
    let (lo, hi) = mesh.bounds().ok_or(LevelSetError::EmptyMesh).map_err(ls_err)?;
    levelset::check_mesh_extent(lo, hi, h, opts.ext_band, opts.int_band).map_err(ls_err)?;
    match opts.engine {
        Engine::Native => {
            let params = LevelSetParams::with_voxel_size(h)
                .bands(opts.ext_band, opts.int_band)
                .sign(opts.sign.unwrap_or_default());
            let ls = levelset::mesh_to_level_set(mesh, &params).map_err(ls_err)?;
            Ok(ls.into_grid(opts.name.clone()))
        }
        Engine::OpenVdb => {
            if opts.sign == Some(Sign::Winding) {
                return Err(ls_err(LevelSetError::InvalidParams(
                    "OpenVDB's meshToVolume always flood-fills: use --sign flood with --engine openvdb, or --engine native for --sign winding".into(),
                )));
            }
            if !(opts.ext_band > 0.0 && opts.int_band > 0.0) {
                return Err(ls_err(LevelSetError::InvalidParams(format!(
                    "bands must be positive (ext {}, int {})",
                    opts.ext_band, opts.int_band
                ))));
            }
            Ok(vdb::mesh_to_level_set(
                mesh,
                h,
                opts.ext_band,
                opts.int_band,
                &opts.name,
            )?)
        }
    }
}

/// Load the OBJ `input`, convert it to a level set and write it to `output` (atomically, with
/// `write`'s codec: `WriteOptions::default()` is OpenVDB's own default, `Compression::Auto`).
pub fn mesh2ls(
    input: &Path,
    output: &Path,
    opts: &Mesh2LsOptions,
    write: WriteOptions,
) -> Result<Mesh2LsReport, CommandError> {
    super::refuse_same_file(&[input], output)?;
    let obj = load_obj(input, &ObjOptions::default())?;
    let grid = mesh_to_level_set_grid(&obj.mesh, opts).map_err(|e| match e {
        CommandError::LevelSet { error, .. } => CommandError::LevelSet {
            what: input.display().to_string(),
            error,
        },
        e => e,
    })?;
    let voxel_size = voxel_size_for(&obj.mesh, opts.voxel).unwrap_or(f64::NAN);
    let active_voxels = grid.active_voxel_count();
    vdb::write_file_owned(output, vec![grid], &[], None, write)?;
    Ok(Mesh2LsReport {
        triangles: obj.mesh.face_count(),
        voxel_size,
        active_voxels,
        warnings: obj.warnings,
    })
}

/// The float grid named `name` of `file`, or its first float level set (else first float grid).
pub fn pick_grid(file: &Path, name: Option<&str>) -> Result<Grid, CommandError> {
    let names = name.map(|n| vec![n.to_string()]);
    let f = vdb::read_file(file, names.as_deref())?;
    let mut floats: Vec<Grid> = f
        .grids
        .into_iter()
        .map(|(g, _)| g)
        .filter(|g| g.as_float().is_some())
        .collect();
    let pos = floats
        .iter()
        .position(|g| g.class == GridClass::LevelSet)
        .unwrap_or(0);
    if floats.is_empty() {
        return Err(CommandError::NoGrid {
            file: file.to_path_buf(),
            name: name.map(str::to_string),
        });
    }
    Ok(floats.swap_remove(pos))
}

/// CSG of two level-set grids by `engine` (any affine transforms: the native engine samples
/// one operand onto the other's transform, OpenVDB's `resampleToMatch` rebuilds it); the result
/// is named after `a`.
pub fn csg_grids(a: &Grid, b: &Grid, op: CsgOp, engine: Engine) -> Result<Grid, CommandError> {
    match engine {
        Engine::Native => levelset::csg_grids(a, b, op).map_err(|error| CommandError::LevelSet {
            what: "csg".into(),
            error,
        }),
        Engine::OpenVdb => Ok(vdb::csg(a, b, op)?),
    }
}

/// The level set of `file` that `csg` combines ([`pick_grid`]), checked: float values, an
/// affine mapping (any rotation or scale), finite values and the level-set class; the error
/// names the file, the level-set error the grid (once).
fn csg_operand(file: &Path, grid: Option<&str>) -> Result<Grid, CommandError> {
    let g = pick_grid(file, grid)?;
    levelset::check_affine_operand(&g).map_err(|error| CommandError::LevelSet {
        what: file.display().to_string(),
        error,
    })?;
    if g.class != GridClass::LevelSet {
        return Err(CommandError::Incompatible(format!(
            "{}: grid {:?} is a {}, not a level set",
            file.display(),
            g.name,
            g.class.as_str()
        )));
    }
    Ok(g)
}

/// What `csg` did.
#[derive(Clone, Debug)]
pub struct CsgReport {
    /// Name of the grid written.
    pub grid: String,
    /// Voxel size of the result (world units).
    pub voxel_size: f64,
    /// Active voxels of the result.
    pub active_voxels: u64,
}

/// Read one level set from each of `a` and `b` (`grid`: by name), combine, write `output`
/// (atomically, with `write`'s codec: `WriteOptions::default()` is OpenVDB's own default,
/// `Compression::Auto`).
pub fn csg_files(
    a: &Path,
    b: &Path,
    output: &Path,
    op: CsgOp,
    engine: Engine,
    grid: Option<&str>,
    write: WriteOptions,
) -> Result<CsgReport, CommandError> {
    super::refuse_same_file(&[a, b], output)?;
    // One after the other: reading both at once (rayon::join) raised the peak by a third (both
    // files in both forms) and gained nothing on the loaded 2-core machine.
    let ga = csg_operand(a, grid)?;
    let gb = csg_operand(b, grid)?;
    let r = match engine {
        // Equal transforms: the union is built in the operands' own blocks, each freed as
        // consumed (checked above: finite values).
        Engine::Native => levelset::csg_grids_owned_checked(ga, gb, op)
            .map_err(|error| CommandError::LevelSet { what: "csg".into(), error })?,
        Engine::OpenVdb => {
            let r = csg_grids(&ga, &gb, op, engine)?;
            drop((ga, gb));
            r
        }
    };
    let voxel_size = match r.as_float().map(|f| f.mapping()) {
        Some(crate::mapping::Mapping::Matrix(m)) => m.voxel_size().min_element(),
        _ => f64::NAN,
    };
    let report = CsgReport {
        grid: r.name.clone(),
        voxel_size,
        active_voxels: r.active_voxel_count(),
    };
    vdb::write_file_owned(output, vec![r], &[], None, write)?;
    Ok(report)
}

#![warn(missing_docs)]
//! Native narrow-band level sets with OpenVDB conventions: mesh → SDF, CSG, resampling, fog.
//!
//! Conventions (as OpenVDB's `tools::meshToVolume`):
//! * values are signed **world-space** distances, negative inside;
//! * `background = ext_band × voxel_size` (exterior, inactive);
//! * band voxels (`-int_band·h < d < ext_band·h`) are active and hold the exact distance from the
//!   voxel **centre** to the surface;
//! * interior voxels beyond the band are inactive with value `-int_band × voxel_size`, stored as
//!   uniform blocks (or chunk tiles), never densely;
//! * voxel `i` of nimbus is centred at voxel-space `i + 0.5`; the grid has
//!   `ws_origin = -0.5·voxel_size` so that world = `i·voxel_size`, i.e. nimbus voxel `i` is OpenVDB
//!   voxel `i` under a plain uniform-scale OpenVDB transform.
//!
//! Sign: the generalized winding number `w` (Jacobson et al. 2013) evaluated hierarchically over a
//! BVH (Barill et al. 2018); a point is inside where `w > 1/2`. This is exact for closed meshes in
//! any arrangement (nested shells: an inner shell of opposite orientation cancels the outer one,
//! giving a hollow shell; touching or close parts stay separate). **Open meshes**: a point is inside
//! where the surface wraps more than half of the sphere of directions around it, i.e. holes are
//! closed by the `w = 1/2` surface spanning them (the centre of a box with one face removed has
//! `w = 5/6`: inside). Distances are always to the actual triangles, so across such a spanning
//! surface (away from the rim) the sign flips without a zero crossing.
//!
//! Distances: every triangle is binned into the 8³ blocks whose voxel centres its band-dilated
//! bounding box touches; each such block takes the exact minimum point–triangle distance over its
//! list, visiting per triangle only the voxels within the band of its plane (`scatter`). Every
//! voxel within the band of some triangle is reached by it, so band distances are exact.
//!
//! Signs on closed meshes (no boundary edges) use the fact that the winding number is an integer
//! that changes by ±1 across each triangle: inside a band block it is carried from voxel to
//! neighbouring voxel, adding the triangles crossed by the unit segment between them (no test
//! when their distances sum to more than one voxel), and is evaluated once per block, at the
//! voxel farthest from the surface, plus once per crossing that cannot be decided (segment
//! through an edge, a vertex or ending on a triangle). Blocks no triangle's band reaches are
//! grouped into face-connected regions that no surface separates, and get one winding number per
//! region. On open meshes the holes are closed by patches (`patch`): the closed surface's integer
//! winding number is carried the same way and the patches' own winding number is bounded per
//! block (exact signs); blocks outside the band take the sign at their centre.

mod bvh;
mod csg;
mod fog;
mod patch;
mod scatter;

pub use bvh::{Bvh, closest_point_on_triangle, solid_angle};
pub use csg::{CsgOp, check_affine_operand, csg, csg_grids, csg_grids_owned, csg_in_place, difference, intersection, resample, union};
pub(crate) use csg::csg_grids_owned_checked;
pub use fog::sdf_to_fog;
pub use patch::{OpenSignCounts, hole_patches, open_sign_counts};

use crate::field::sparse::{Block, DenseBlock};
use crate::field::{Interpolation, Outside, SparseField};
use crate::geom::Box3i;
use crate::grid::{Grid, GridClass};
use crate::mapping::{Mapping, MatrixMapping};
use crate::mesh::TriMesh;
use glam::{DVec3, IVec3};
use rayon::prelude::*;
use rustc_hash::FxHashSet;

/// log2 of the block edge used by level sets (8³ blocks = OpenVDB leaves).
const BLOG2: u32 = 3;
/// Voxels per block.
const BVOX: usize = 512;
/// Largest distance (voxels) from a block's centre to one of its voxel centres: 3.5·√3, rounded up.
const BLOCK_RADIUS: f64 = 6.0622;
/// Largest number of blocks a level set may span (guards against absurd resolutions).
const MAX_BLOCKS: u64 = 1 << 27;

/// Errors of level-set construction.
#[derive(Debug, thiserror::Error)]
pub enum LevelSetError {
    /// The mesh has no triangles.
    #[error("mesh has no triangles")]
    EmptyMesh,
    /// The mesh has a NaN or infinite coordinate.
    #[error("mesh has a non-finite vertex coordinate")]
    NonFinite,
    /// A parameter is out of range.
    #[error("invalid level-set parameter: {0}")]
    InvalidParams(String),
    /// The grid would need too many blocks.
    #[error("level set would span {0} blocks (limit {MAX_BLOCKS}); use a larger voxel size")]
    TooLarge(u64),
    /// A grid's mapping is not a uniform scale plus translation (rotated, sheared, non-uniform
    /// or frustum).
    #[error("grid {grid:?} cannot be used as a level set: {reason}")]
    UnsupportedMapping {
        /// Grid name (`<field>` for bare fields).
        grid: String,
        /// What is wrong with the mapping.
        reason: String,
    },
    /// A grid holds NaN or infinite values, which no signed distance has.
    #[error("grid {grid:?} holds {count} NaN or infinite values: a level set's distances must be finite")]
    NonFiniteValues {
        /// Grid name (`<field>` for bare fields).
        grid: String,
        /// Number of non-finite stored values (and 1 for a non-finite background).
        count: u64,
    },
    /// A grid does not hold scalar (float) values.
    #[error("grid {grid:?} is not a float grid and cannot be a level set")]
    NotScalar {
        /// Grid name.
        grid: String,
    },
}

/// Number of non-finite values stored in `f` (blocks and chunk tiles).
fn non_finite_count(f: &SparseField<f32>) -> u64 {
    let bvox = f.block_size().voxels() as u64;
    let blocks: u64 = f
        .par_blocks()
        .map(|(_, b)| match b {
            crate::field::Block::Uniform { value, .. } => if value.is_finite() { 0 } else { bvox },
            crate::field::Block::Dense(d) => d.values.iter().filter(|v| !v.is_finite()).count() as u64,
        })
        .sum();
    blocks + f.chunk_tiles().filter(|(_, v, _)| !v.is_finite()).map(|(b, _, _)| b.volume()).sum::<u64>()
}

/// How the voxel size of a mesh level set is chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum VoxelSizing {
    /// Voxel edge length in world units.
    Size(f64),
    /// Number of voxels along the longest axis of the mesh's bounding box.
    LongestAxis(u32),
}

/// How `mesh_to_level_set` decides inside from outside.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Sign {
    /// Inside where the generalized winding number exceeds 1/2: exact for closed meshes; an
    /// open room counts as inside where its walls wrap more than half the directions around a
    /// point (holes closed by the `w = 1/2` surface spanning them).
    #[default]
    Winding,
    /// Outside wherever a path of voxel steps that crosses no triangle reaches the border of
    /// the grid (a flood fill from outside, as OpenVDB does): an open room is outside,
    /// inside and out, so its band is positive on both sides of its walls.
    Flood,
}

/// Parameters of `mesh_to_level_set`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LevelSetParams {
    /// Voxel size (world units) or resolution along the mesh's longest axis.
    pub voxel: VoxelSizing,
    /// Exterior narrow-band half width (voxels); background = `ext_band × voxel_size`.
    pub ext_band: f64,
    /// Interior narrow-band half width (voxels); interior value = `-int_band × voxel_size`.
    pub int_band: f64,
    /// How inside is told from outside.
    pub sign: Sign,
}

impl LevelSetParams {
    /// Parameters with a voxel size (world units) and OpenVDB's default 3-voxel half bands.
    pub fn with_voxel_size(voxel_size: f64) -> Self {
        LevelSetParams {
            voxel: VoxelSizing::Size(voxel_size),
            ext_band: 3.0,
            int_band: 3.0,
            sign: Sign::Winding,
        }
    }
    /// Parameters with `n` voxels along the longest axis and 3-voxel half bands.
    pub fn with_resolution(n: u32) -> Self {
        LevelSetParams {
            voxel: VoxelSizing::LongestAxis(n),
            ext_band: 3.0,
            int_band: 3.0,
            sign: Sign::Winding,
        }
    }
    /// The same parameters with another sign rule.
    pub fn sign(mut self, sign: Sign) -> Self {
        self.sign = sign;
        self
    }
    /// The same parameters with other half bands (voxels).
    pub fn bands(mut self, ext_band: f64, int_band: f64) -> Self {
        self.ext_band = ext_band;
        self.int_band = int_band;
        self
    }
}

/// A uniform world ↔ voxel transform: `ws_p = ws_origin + vs_p × voxel_size`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LevelSetGrid {
    /// Voxel edge length (world units).
    pub voxel_size: f64,
    /// World position of voxel-space origin (the corner of voxel 0).
    pub ws_origin: DVec3,
}

impl LevelSetGrid {
    /// Grid with `ws_origin = -0.5·voxel_size`: nimbus voxel `i` is centred at world `i·voxel_size`,
    /// exactly where OpenVDB voxel `i` is under a uniform-scale transform.
    pub fn openvdb(voxel_size: f64) -> Self {
        LevelSetGrid {
            voxel_size,
            ws_origin: DVec3::splat(-0.5 * voxel_size),
        }
    }
    /// Continuous voxel-space point of world point `ws_p`.
    #[inline]
    pub fn world_to_voxel(&self, ws_p: DVec3) -> DVec3 {
        (ws_p - self.ws_origin) / self.voxel_size
    }
    /// World point of continuous voxel-space point `vs_p`.
    #[inline]
    pub fn voxel_to_world(&self, vs_p: DVec3) -> DVec3 {
        self.ws_origin + vs_p * self.voxel_size
    }
    /// World position of the centre of voxel `ijk`.
    #[inline]
    pub fn voxel_centre(&self, ijk: IVec3) -> DVec3 {
        self.voxel_to_world(ijk.as_dvec3() + DVec3::splat(0.5))
    }
    /// The voxel whose cell contains world point `ws_p`.
    pub fn voxel_at(&self, ws_p: DVec3) -> IVec3 {
        self.world_to_voxel(ws_p).floor().as_ivec3()
    }
    /// The uniform grid of a mapping: uniform scale plus translation only (relative tolerance
    /// 1e-9 on the matrix); the reason otherwise.
    pub fn from_mapping(m: &Mapping) -> Result<LevelSetGrid, String> {
        let Mapping::Matrix(mm) = m else {
            return Err("frustum mappings are not supported (need a uniform scale)".into());
        };
        let v2w = mm.voxel_to_world_matrix();
        let (x, y, z) = (
            v2w.x_axis.truncate(),
            v2w.y_axis.truncate(),
            v2w.z_axis.truncate(),
        );
        let h = x.x;
        let tol = 1e-9 * h.abs().max(f64::MIN_POSITIVE);
        let off = [x.y, x.z, y.x, y.z, z.x, z.y];
        if off.iter().any(|v| v.abs() > tol) {
            return Err(format!(
                "its voxel-to-world matrix is rotated or sheared (axes {x}, {y}, {z})"
            ));
        }
        if (y.y - h).abs() > tol || (z.z - h).abs() > tol {
            return Err(format!(
                "its voxel size is not uniform ({}, {}, {})",
                x.x, y.y, z.z
            ));
        }
        if !(h.is_finite() && h > 0.0) {
            return Err(format!("its voxel size {h} is not positive"));
        }
        Ok(LevelSetGrid {
            voxel_size: h,
            ws_origin: v2w.w_axis.truncate(),
        })
    }
    /// The same grid as a nimbus `Mapping` whose local space spans `extents`.
    pub fn mapping(&self, extents: Box3i) -> Mapping {
        Mapping::Matrix(MatrixMapping::uniform(
            self.voxel_size,
            self.ws_origin,
            extents,
        ))
    }
    /// True when both grids have the same voxel size and origin (to 1e-9 of a voxel).
    pub fn same_as(&self, other: &LevelSetGrid) -> bool {
        let tol = 1e-9 * self.voxel_size.max(other.voxel_size);
        (self.voxel_size - other.voxel_size).abs() <= 1e-12 * self.voxel_size
            && (self.ws_origin - other.ws_origin).abs().max_element() <= tol
    }
}

/// A narrow-band level set: the field (which also carries the mapping) and its uniform grid.
#[derive(Clone, Debug)]
pub struct LevelSet {
    /// Signed world-space distances; background = exterior value (positive).
    pub field: SparseField<f32>,
    /// The world ↔ voxel transform of `field`.
    pub grid: LevelSetGrid,
    /// Value of inactive interior voxels (world units, negative).
    pub interior: f32,
}

impl LevelSet {
    /// Exterior value of inactive voxels (world units, positive): the field's background.
    pub fn background(&self) -> f32 {
        self.field.background()
    }
    /// Voxel edge length (world units).
    pub fn voxel_size(&self) -> f64 {
        self.grid.voxel_size
    }
    /// Stored signed distance of voxel `ijk` (world units).
    pub fn value(&self, ijk: IVec3) -> f32 {
        self.field.value(ijk)
    }
    /// Trilinearly interpolated signed distance at world point `ws_p` (world units).
    pub fn sample_world(&self, ws_p: DVec3) -> f32 {
        self.field.sample(
            self.grid.world_to_voxel(ws_p),
            Interpolation::Trilinear,
            Outside::Background,
        )
    }
    /// Take the field out.
    pub fn into_field(self) -> SparseField<f32> {
        self.field
    }
    /// Level set of a float grid (any class), reading voxel size and origin (world units) back
    /// from its mapping; see [`LevelSet::from_field`].
    pub fn from_grid(grid: &Grid) -> Result<LevelSet, LevelSetError> {
        let f = grid.as_float().ok_or_else(|| LevelSetError::NotScalar {
            grid: grid.name.clone(),
        })?;
        Self::from_field_named(f.clone(), &grid.name)
    }
    /// Level set of a float field whose mapping must be a uniform scale plus translation
    /// (rotations, shears, non-uniform scales and frustums are refused). The interior value is
    /// the most negative inactive value stored (world units), or `−background` when none is.
    pub fn from_field(field: SparseField<f32>) -> Result<LevelSet, LevelSetError> {
        Self::from_field_named(field, "<field>")
    }
    fn from_field_named(field: SparseField<f32>, name: &str) -> Result<LevelSet, LevelSetError> {
        let grid = LevelSetGrid::from_mapping(field.mapping()).map_err(|reason| {
            LevelSetError::UnsupportedMapping {
                grid: name.to_string(),
                reason,
            }
        })?;
        let bg = field.background();
        let bad = non_finite_count(&field) + u64::from(!bg.is_finite());
        if bad > 0 {
            return Err(LevelSetError::NonFiniteValues { grid: name.to_string(), count: bad });
        }
        let mut interior = -bg;
        let mut note = |v: f32, a: bool| {
            if !a && v < 0.0 && v < interior {
                interior = v;
            }
        };
        for (_, b) in field.blocks() {
            match b {
                Block::Uniform { value, active } => note(*value, *active),
                Block::Dense(d) => {
                    for n in 0..d.values.len() {
                        note(d.values[n], d.is_active(n));
                    }
                }
            }
        }
        for (_, v, a) in field.chunk_tiles() {
            note(v, a);
        }
        Ok(LevelSet {
            field,
            grid,
            interior,
        })
    }
    /// The level set as a grid named `name` of class level set (world-unit distances).
    pub fn into_grid(self, name: impl Into<String>) -> Grid {
        Grid::float(name, GridClass::LevelSet, self.field)
    }
    /// Check the narrow-band invariants: active values lie strictly between `interior` and the
    /// background, inactive values are exactly one of the two; returns the first violation.
    pub fn validate(&self) -> Result<(), String> {
        let (bg, int) = (self.background(), self.interior);
        let check = |ijk: IVec3, v: f32, a: bool| -> Result<(), String> {
            if a && !(v > int && v < bg) {
                return Err(format!(
                    "active voxel {ijk} has value {v} outside ({int}, {bg})"
                ));
            }
            if !a && v != bg && v != int {
                return Err(format!(
                    "inactive voxel {ijk} has value {v}, neither {bg} nor {int}"
                ));
            }
            Ok(())
        };
        for (bc, b) in self.field.blocks() {
            match b {
                Block::Uniform { value, active } => check(bc << BLOG2 as i32, *value, *active)?,
                Block::Dense(d) => {
                    for n in 0..d.values.len() {
                        check(self.field.block_voxel(bc, n), d.values[n], d.is_active(n))?;
                    }
                }
            }
        }
        for (bx, v, a) in self.field.chunk_tiles() {
            check(bx.min, v, a)?;
        }
        Ok(())
    }
}

/// What a block-evaluation callback returns: signed world-space distances of a block.
pub(crate) enum BlockSdf {
    /// The whole block is beyond the band, inside or outside.
    Far {
        /// True for interior.
        inside: bool,
    },
    /// One signed distance for every voxel of the block (world units, x fastest).
    Values(Vec<f64>),
}

/// Build a level set on `grid` from per-block signed distances (world units) for `coords`
/// (8³ block coordinates, all inside `window`): values are clamped into the band
/// `(interior, background)`, band voxels are active, the rest inactive at `background`/`interior`.
pub(crate) fn assemble<F>(
    grid: LevelSetGrid,
    background: f32,
    interior: f32,
    window: Box3i,
    coords: &[IVec3],
    f: F,
) -> LevelSet
where
    F: Fn(IVec3) -> BlockSdf + Sync,
{
    let results: Vec<(IVec3, Block<f32>)> = coords
        .par_iter()
        .filter_map(|&bc| {
            let block = match f(bc) {
                BlockSdf::Far { inside: true } => Block::Uniform {
                    value: interior,
                    active: false,
                },
                BlockSdf::Far { inside: false } => return None,
                BlockSdf::Values(vals) => {
                    let mut d = DenseBlock {
                        values: vec![0.0f32; BVOX].into(),
                        active: vec![0u64; BVOX / 64].into(),
                    };
                    for (n, &v) in vals.iter().enumerate() {
                        let v32 = v as f32;
                        if v32 < background && v32 > interior {
                            d.values[n] = v32;
                            d.set_active(n, true);
                        } else {
                            d.values[n] = if v < 0.0 { interior } else { background };
                        }
                    }
                    match d.as_uniform() {
                        Some((v, false)) if v == background => return None,
                        Some((value, active)) => Block::Uniform { value, active },
                        None => Block::Dense(d),
                    }
                }
            };
            Some((bc, block))
        })
        .collect();
    finish_field(grid, background, interior, window, results)
}

/// The level set holding computed blocks `results` (any order): inserted in z, y, x order, chunks
/// (16³ blocks) that are wholly inactive interior become one chunk tile.
pub(crate) fn finish_field(
    grid: LevelSetGrid,
    background: f32,
    interior: f32,
    window: Box3i,
    mut results: Vec<(IVec3, Block<f32>)>,
) -> LevelSet {
    results.par_sort_unstable_by_key(|(bc, _)| (bc.z, bc.y, bc.x));
    let mut field = SparseField::new(window, window, background);
    field.set_mapping(grid.mapping(window));
    // Chunks (16³ blocks) that are wholly interior become one chunk tile.
    let mut per_chunk: rustc_hash::FxHashMap<IVec3, u32> = Default::default();
    for (bc, b) in &results {
        if matches!(b, Block::Uniform { active: false, value } if *value == interior) {
            *per_chunk.entry(*bc >> 4).or_insert(0) += 1;
        }
    }
    let full: FxHashSet<IVec3> = per_chunk
        .into_iter()
        .filter(|&(_, n)| n == 4096)
        .map(|(c, _)| c)
        .collect();
    for cc in &full {
        let cv = 8 << 4;
        field.fill_box(
            Box3i::new(*cc * cv, *cc * cv + IVec3::splat(cv - 1)),
            interior,
            false,
        );
    }
    for (bc, b) in results {
        if !full.contains(&(bc >> 4)) {
            field.set_block(bc, b);
        }
    }
    LevelSet {
        field,
        grid,
        interior,
    }
}

/// Voxel coordinate of offset `n` inside 8³ block `bc`.
#[inline]
pub(crate) fn block_voxel(bc: IVec3, n: usize) -> IVec3 {
    (bc << BLOG2 as i32) + IVec3::new((n & 7) as i32, ((n >> 3) & 7) as i32, (n >> 6) as i32)
}

pub use crate::geom::point_triangle_distance;

/// Exact unsigned distance (world units) from `p` to the mesh by brute force (for tests/checks).
pub fn mesh_distance_brute_force(mesh: &TriMesh, p: DVec3) -> f64 {
    (0..mesh.face_count())
        .map(|t| {
            let [a, b, c] = mesh.triangle(t);
            point_triangle_distance(p, a, b, c)
        })
        .fold(f64::INFINITY, f64::min)
}

/// Generalized winding number of the mesh at world point `p` (exact sum over all triangles).
pub fn winding_number_brute_force(mesh: &TriMesh, p: DVec3) -> f64 {
    (0..mesh.face_count())
        .map(|t| {
            let [a, b, c] = mesh.triangle(t);
            solid_angle(p, a, b, c)
        })
        .sum::<f64>()
        / (4.0 * std::f64::consts::PI)
}

/// Voxel box (inclusive) of the voxels whose centres lie in the voxel-space box `[lo, hi]`.
fn centre_box(lo: DVec3, hi: DVec3) -> Box3i {
    Box3i::new(
        (lo - DVec3::splat(0.5)).ceil().as_ivec3(),
        (hi - DVec3::splat(0.5)).floor().as_ivec3(),
    )
}

fn check_bands(ext: f64, int: f64) -> Result<(), LevelSetError> {
    if !(ext.is_finite() && ext > 0.0 && int.is_finite() && int > 0.0) {
        return Err(LevelSetError::InvalidParams(format!(
            "bands must be positive and finite (ext {ext}, int {int})"
        )));
    }
    Ok(())
}

/// Largest |index coordinate| (voxels) a level set may reach: OpenVDB's coordinates are 32-bit,
/// and its mesh conversion works in single precision, exact to one voxel up to 2^24.
const MAX_INDEX: f64 = (1u64 << 24) as f64;

/// The estimate and limits every mesh → level set conversion (either engine) passes before any
/// work: bands positive and finite, mesh bounds finite and inside OpenVDB's index range (2^24
/// voxels from the origin, where single precision still resolves a voxel), and at most
/// `MAX_BLOCKS` 8³ blocks in the band-dilated bounding box (computed in f64, so no overflow).
pub fn check_mesh_extent(lo: DVec3, hi: DVec3, h: f64, ext_band: f64, int_band: f64) -> Result<(), LevelSetError> {
    check_bands(ext_band, int_band)?;
    if !(lo.is_finite() && hi.is_finite()) {
        return Err(LevelSetError::NonFinite);
    }
    if !(h.is_finite() && h > 0.0) {
        return Err(LevelSetError::InvalidParams(format!("voxel size {h} must be finite and positive")));
    }
    let band = ext_band.max(int_band);
    let reach = (lo.abs().max(hi.abs()) / h).max_element() + band + 8.0;
    if reach.is_nan() || reach > MAX_INDEX {
        return Err(LevelSetError::InvalidParams(format!(
            "the mesh reaches {reach:.3e} voxels from the origin (limit {MAX_INDEX:.3e} = 2^24, where single precision still resolves a voxel); use a voxel size of at least {:.3e} or move the mesh nearer the origin",
            (lo.abs().max(hi.abs())).max_element() / (MAX_INDEX - band - 8.0).max(1.0)
        )));
    }
    let blocks = ((hi - lo) / h + DVec3::splat(2.0 * band + 1.0)) / 8.0 + DVec3::ONE;
    let n = blocks.x.ceil() * blocks.y.ceil() * blocks.z.ceil();
    if n.is_nan() || n > MAX_BLOCKS as f64 {
        return Err(LevelSetError::TooLarge(n.min(u64::MAX as f64) as u64));
    }
    Ok(())
}

fn check_block_count(b: &Box3i) -> Result<(), LevelSetError> {
    let n = b.volume();
    if n > MAX_BLOCKS {
        Err(LevelSetError::TooLarge(n))
    } else {
        Ok(())
    }
}

/// Convert a triangle mesh (world units) to a narrow-band signed distance level set.
///
/// Distances are exact Euclidean distances from voxel centres to the nearest triangle (per-block
/// triangle lists, blocks in parallel); signs come from the generalized winding number
/// (`w > 1/2` = inside, see the module docs for how few evaluations closed meshes need and for
/// open meshes). Only blocks within the band of some triangle are allocated densely.
pub fn mesh_to_level_set(
    mesh: &TriMesh,
    params: &LevelSetParams,
) -> Result<LevelSet, LevelSetError> {
    check_bands(params.ext_band, params.int_band)?;
    let (lo, hi) = mesh.bounds().ok_or(LevelSetError::EmptyMesh)?;
    if !(lo.is_finite() && hi.is_finite()) {
        return Err(LevelSetError::NonFinite);
    }
    let h = match params.voxel {
        VoxelSizing::Size(h) => h,
        VoxelSizing::LongestAxis(n) => {
            if n == 0 {
                return Err(LevelSetError::InvalidParams(
                    "resolution must be at least 1".into(),
                ));
            }
            (hi - lo).max_element() / n as f64
        }
    };
    if !(h.is_finite() && h > 0.0) {
        return Err(LevelSetError::InvalidParams(format!(
            "voxel size {h} must be positive (flat mesh?)"
        )));
    }
    let grid = LevelSetGrid::openvdb(h);
    let band = params.ext_band.max(params.int_band);
    let vlo = grid.world_to_voxel(lo);
    let vhi = grid.world_to_voxel(hi);
    let all = centre_box(vlo - DVec3::splat(band), vhi + DVec3::splat(band));
    let all_blocks = Box3i::new(all.min >> BLOG2 as i32, all.max >> BLOG2 as i32);
    check_block_count(&all_blocks)?;

    let tris: Vec<[DVec3; 3]> = (0..mesh.face_count())
        .into_par_iter()
        .map(|t| mesh.triangle(t).map(|p| grid.world_to_voxel(p)))
        .collect();
    // Triangles binned into the blocks their band-dilated bounding boxes touch (candidates).
    // (The BVH for the winding numbers is built on the other core meanwhile.)
    let (bins, bvh) = rayon::join(|| scatter::Bins::new(&tris, band, all_blocks), || Bvh::new(tris.clone()));
    let coords: Vec<IVec3> = all_blocks.iter().collect();
    let window = Box3i::new(
        all_blocks.min << BLOG2 as i32,
        (all_blocks.max << BLOG2 as i32) + IVec3::splat(7),
    );
    let (ext_w, int_w) = (params.ext_band * h, params.int_band * h);
    // Sign propagation between neighbouring voxels is exact only for closed meshes (and needs the
    // band to reach beyond one voxel, so that voxels without a distance are more than 1 away).
    let closed = band > 1.0 && mesh.boundary_edge_count() == 0;
    let far2 = (band + BLOCK_RADIUS) * (band + BLOCK_RADIUS);
    let winding_inside = |p: DVec3| bvh.winding_number(p) > 0.5;
    if params.sign == Sign::Flood {
        if band <= 1.0 {
            return Err(LevelSetError::InvalidParams(format!(
                "--sign flood needs a band above one voxel (got {band}); use bands of at least 1.5"
            )));
        }
        let flood = Flood::new(&bins, all_blocks);
        return Ok(assemble(grid, ext_w as f32, -(int_w as f32), window, &coords, |bc| {
            match bins.candidate_index(bc) {
                None => BlockSdf::Far { inside: !flood.far_outside[bins.index(bc)] },
                Some(c) => {
                    let dist = &flood.dist[c * BVOX..(c + 1) * BVOX];
                    BlockSdf::Values(
                        (0..BVOX)
                            .map(|n| if flood.outside(c, n) { dist[n] * h } else { -dist[n] * h })
                            .collect(),
                    )
                }
            }
        }));
    }
    let far_inside = closed.then(|| far_block_signs(&bins, all_blocks, winding_inside));
    // Open meshes: holes closed by patches, `w = W − w_patches` with `W` an integer carried
    // by crossing counts (`patch`); exact signs, few evaluations.
    let open = (!closed && band > 1.0).then(|| {
        let (closing, winding) = patch::open_patches(mesh, |p| grid.world_to_voxel(p));
        patch::OpenSigns::new(&tris, closing, winding, band, all_blocks)
    });
    let far_sign = |bc: IVec3| -> bool {
        match (&far_inside, &open) {
            (Some(v), _) => v[bins.index(bc)],
            (None, Some(o)) => o.far_inside(bc),
            (None, None) => winding_inside((bc << BLOG2 as i32).as_dvec3() + DVec3::splat(4.0)),
        }
    };
    Ok(assemble(
        grid,
        ext_w as f32,
        -(int_w as f32),
        window,
        &coords,
        |bc| {
            let centre = (bc << BLOG2 as i32).as_dvec3() + DVec3::splat(4.0);
            if !bins.is_candidate(bc) {
                return BlockSdf::Far { inside: far_sign(bc) };
            }
            // Unsigned distances (voxel units; infinite beyond the band).
            let dist = match bins.block_distances(bc) {
                Some(d) => d,
                None if bvh.nearest(centre, far2, None).is_none() => {
                    return BlockSdf::Far { inside: far_sign(bc) };
                }
                None => [f64::INFINITY; BVOX],
            };
            let inside = match &open {
                Some(o) => o.block_inside(bc, &dist),
                None => block_signs(
                    bc,
                    &dist,
                    if closed { 0.0 } else { f64::INFINITY },
                    |p| bvh.winding_number(p),
                    |p, axis, forward| bins.crossing(bc, p, axis, forward),
                ),
            };
            BlockSdf::Values(
                (0..BVOX)
                    .map(|n| if inside[n] { -dist[n] * h } else { dist[n] * h })
                    .collect(),
            )
        },
    ))
}

/// Face-connected groups of the blocks of `blocks` that are not candidates of `bins`: a label
/// per block (x fastest; `u32::MAX` for candidates) and one seed block per group.
fn far_groups(bins: &scatter::Bins, blocks: Box3i) -> (Vec<u32>, Vec<IVec3>) {
    let d = blocks.dims();
    let (nx, ny) = (d.x as usize, d.y as usize);
    let total = blocks.volume() as usize;
    // Candidate flags by dense index, found in parallel (the walk below is serial).
    let mut cand = vec![false; total];
    cand.par_chunks_mut(nx).enumerate().for_each(|(row, c)| {
        let (y, z) = ((row % ny) as i32, (row / ny) as i32);
        for (x, f) in c.iter_mut().enumerate() {
            *f = bins.is_candidate(blocks.min + IVec3::new(x as i32, y, z));
        }
    });
    let mut label = vec![u32::MAX; total];
    let mut seeds: Vec<IVec3> = Vec::new();
    // Queue entries carry their block's offset in the box (no division per visit).
    let mut queue: Vec<(usize, [u32; 3])> = Vec::new();
    for (start, bc) in blocks.iter().enumerate() {
        if label[start] != u32::MAX || cand[start] {
            continue;
        }
        let g = seeds.len() as u32;
        seeds.push(bc);
        label[start] = g;
        let r0 = bc - blocks.min;
        queue.push((start, [r0.x as u32, r0.y as u32, r0.z as u32]));
        while let Some((k, r)) = queue.pop() {
            for (axis, step) in [(0usize, 1usize), (1, nx), (2, nx * ny)] {
                let c = r[axis];
                if c > 0 {
                    let q = k - step;
                    if label[q] == u32::MAX && !cand[q] {
                        label[q] = g;
                        let mut rq = r;
                        rq[axis] -= 1;
                        queue.push((q, rq));
                    }
                }
                if (c as i32) + 1 < d[axis] {
                    let q = k + step;
                    if label[q] == u32::MAX && !cand[q] {
                        label[q] = g;
                        let mut rq = r;
                        rq[axis] += 1;
                        queue.push((q, rq));
                    }
                }
            }
        }
    }
    (label, seeds)
}

/// The flood fill of `Sign::Flood`: what a path of voxel steps crossing no triangle reaches from
/// the border of the block box. Nodes are the voxels of candidate blocks and the face-connected
/// groups of the other blocks (no surface comes within a voxel of those, so a step into or
/// out of them never crosses one). Steps between candidate voxels are tested against the
/// triangles binned to the block (every triangle meeting a unit step is, with bands above one
/// voxel), skipped when the two distances add up to more than a voxel.
struct Flood {
    /// Unsigned distances (voxel units, infinite beyond the band) of every candidate block.
    dist: Vec<f64>,
    /// Per block of the box (x fastest): reached from outside (non-candidate blocks only).
    far_outside: Vec<bool>,
    /// Per candidate voxel (block index × 512 + voxel): reached from outside.
    voxel_outside: Vec<u64>,
}

impl Flood {
    fn new(bins: &scatter::Bins, blocks: Box3i) -> Flood {
        let cands: Vec<IVec3> = blocks.iter().filter(|&bc| bins.is_candidate(bc)).collect();
        let mut dist = vec![f64::INFINITY; cands.len() * BVOX];
        dist.par_chunks_mut(BVOX).zip(cands.par_iter()).for_each(|(d, &bc)| {
            if let Some(v) = bins.block_distances(bc) {
                d.copy_from_slice(&v);
            }
        });
        debug_assert_eq!(cands.len(), bins.candidate_count());
        debug_assert!(cands.iter().enumerate().all(|(i, &bc)| bins.candidate_index(bc) == Some(i)));
        let (label, seeds) = far_groups(bins, blocks);
        let mut group_blocks: Vec<Vec<IVec3>> = vec![Vec::new(); seeds.len()];
        for (k, bc) in blocks.iter().enumerate() {
            if label[k] != u32::MAX {
                group_blocks[label[k] as usize].push(bc);
            }
        }
        let mut group_out = vec![false; seeds.len()];
        let mut vox = vec![0u64; cands.len() * BVOX / 64];
        let window = Box3i::new(blocks.min << BLOG2 as i32, (blocks.max << BLOG2 as i32) + IVec3::splat(7));
        enum Node {
            Group(u32),
            Voxel(usize, IVec3),
        }
        let mut queue: Vec<Node> = Vec::new();
        let bidx = |bc: IVec3| -> usize {
            let d = blocks.dims();
            let r = bc - blocks.min;
            ((r.z as usize * d.y as usize) + r.y as usize) * d.x as usize + r.x as usize
        };
        let local = |v: IVec3| -> usize {
            let l = v & IVec3::splat(7);
            (l.x + 8 * l.y + 64 * l.z) as usize
        };
        // Visit voxel `v` of candidate block `c` (false when already reached).
        let mark = |vox: &mut Vec<u64>, c: usize, v: IVec3| -> bool {
            let k = c * BVOX + local(v);
            let (w, b) = (k / 64, 1u64 << (k % 64));
            if vox[w] & b != 0 {
                return false;
            }
            vox[w] |= b;
            true
        };
        // Seeds: every block on the border of the box.
        for bc in blocks.iter() {
            let border = (0..3).any(|a| bc[a] == blocks.min[a] || bc[a] == blocks.max[a]);
            if !border {
                continue;
            }
            match bins.candidate_index(bc) {
                None => {
                    let g = label[bidx(bc)];
                    if !group_out[g as usize] {
                        group_out[g as usize] = true;
                        queue.push(Node::Group(g));
                    }
                }
                Some(c) => {
                    for n in 0..BVOX {
                        let v = block_voxel(bc, n);
                        let on_border = (0..3).any(|a| v[a] == window.min[a] || v[a] == window.max[a]);
                        if on_border && mark(&mut vox, c, v) {
                            queue.push(Node::Voxel(c, v));
                        }
                    }
                }
            }
        }
        let centre = |v: IVec3| v.as_dvec3() + DVec3::splat(0.5);
        while let Some(node) = queue.pop() {
            match node {
                Node::Group(g) => {
                    for &bc in &group_blocks[g as usize] {
                        for axis in 0..3 {
                            for dir in [-1i32, 1] {
                                let nb = bc + IVec3::AXES[axis] * dir;
                                if !blocks.contains(nb) {
                                    continue;
                                }
                                let Some(c) = bins.candidate_index(nb) else { continue };
                                // The face of `nb` that touches `bc`.
                                let o = nb << BLOG2 as i32;
                                let fixed = if dir > 0 { 0 } else { 7 };
                                let (u, w) = ((axis + 1) % 3, (axis + 2) % 3);
                                for i in 0..8 {
                                    for j in 0..8 {
                                        let mut v = o;
                                        v[axis] += fixed;
                                        v[u] += i;
                                        v[w] += j;
                                        if mark(&mut vox, c, v) {
                                            queue.push(Node::Voxel(c, v));
                                        }
                                    }
                                }
                            }
                        }
                    }
                }
                Node::Voxel(c, v) => {
                    let bc = v >> BLOG2 as i32;
                    let dv = dist[c * BVOX + local(v)];
                    for axis in 0..3 {
                        for dir in [-1i32, 1] {
                            let q = v + IVec3::AXES[axis] * dir;
                            if !window.contains(q) {
                                continue;
                            }
                            let qb = q >> BLOG2 as i32;
                            match bins.candidate_index(qb) {
                                None => {
                                    let g = label[bidx(qb)];
                                    if !group_out[g as usize] {
                                        group_out[g as usize] = true;
                                        queue.push(Node::Group(g));
                                    }
                                }
                                Some(cq) => {
                                    let k = cq * BVOX + local(q);
                                    if vox[k / 64] & (1u64 << (k % 64)) != 0 {
                                        continue;
                                    }
                                    let far = dv + dist[k] > 1.0 + 1e-9;
                                    let start = if dir > 0 { v } else { q };
                                    if far || !bins.blocked(bc, centre(start), axis) {
                                        mark(&mut vox, cq, q);
                                        queue.push(Node::Voxel(cq, q));
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
        let far_outside = label.iter().map(|&g| g != u32::MAX && group_out[g as usize]).collect();
        Flood { dist, far_outside, voxel_outside: vox }
    }

    /// Whether voxel `n` of candidate block `c` was reached from outside.
    fn outside(&self, c: usize, n: usize) -> bool {
        let k = c * BVOX + n;
        self.voxel_outside[k / 64] & (1u64 << (k % 64)) != 0
    }
}

/// Inside/outside of every block of `blocks` that is not a candidate of `bins` (x fastest; the
/// entries of candidate blocks are unspecified), for a closed mesh and a band above one voxel.
///
/// No surface passes between the centres of two face-adjacent non-candidate blocks (a surface
/// point there would be within one voxel, per axis, of a voxel centre of one of them), so the
/// winding number is constant over each face-connected group of them and is evaluated once per
/// group.
fn far_block_signs(
    bins: &scatter::Bins,
    blocks: Box3i,
    inside_at: impl Fn(DVec3) -> bool + Sync,
) -> Vec<bool> {
    let (label, seeds) = far_groups(bins, blocks);
    let group_inside: Vec<bool> = seeds
        .par_iter()
        .map(|&bc| inside_at((bc << BLOG2 as i32).as_dvec3() + DVec3::splat(4.0)))
        .collect();
    label
        .iter()
        .map(|&g| g != u32::MAX && group_inside[g as usize])
        .collect()
}

/// A block's voxels joined along a spanning tree (predecessor in x, else y, else z), each with an
/// integer winding-number offset from its group's root ("anchor"): a step adds the crossings of
/// the unit segment from its predecessor, and a crossing that cannot be decided starts a new group.
/// Shared by the closed-mesh signs (`block_signs`) and the open meshes' integer part
/// (`patch::carried_windings`).
pub(crate) struct CarryTree {
    /// Group of each voxel (an index into `probe`).
    pub(crate) anchor: [u16; BVOX],
    /// Winding-number offset of each voxel from its group's value at the probe.
    pub(crate) off: [i32; BVOX],
    /// Per group: its voxel farthest from the surface, where the winding number is evaluated.
    pub(crate) probe: Vec<usize>,
}

impl CarryTree {
    /// The tree of a block with unsigned voxel distances `dist`; `crossing(p, axis)` is the
    /// crossing of the unit segment from voxel `p` forwards along `axis`. A step between voxels
    /// whose distances add up to more than one voxel crosses nothing (a crossing point on the
    /// segment would make them sum to at most 1), unless `test_all` (distances that do not cover
    /// every triangle).
    pub(crate) fn new(dist: &[f64; BVOX], test_all: bool, crossing: impl Fn(usize, usize) -> scatter::Crossing) -> Self {
        let mut anchor = [0u16; BVOX];
        let mut off = [0i32; BVOX];
        let mut probe: Vec<usize> = Vec::with_capacity(1);
        for n in 0..BVOX {
            let (x, y, z) = (n & 7, (n >> 3) & 7, n >> 6);
            let parent = if x > 0 {
                Some((n - 1, 0))
            } else if y > 0 {
                Some((n - 8, 1))
            } else if z > 0 {
                Some((n - 64, 2))
            } else {
                None
            };
            let step = parent.and_then(|(p, axis)| {
                if !test_all && dist[p] + dist[n] > 1.0 + 1e-9 {
                    return Some((p, 0));
                }
                match crossing(p, axis) {
                    scatter::Crossing::Step(k) => Some((p, k)),
                    scatter::Crossing::Unsure => None,
                }
            });
            match step {
                Some((p, k)) => {
                    anchor[n] = anchor[p];
                    off[n] = off[p] + k;
                    let a = anchor[n] as usize;
                    if dist[n] > dist[probe[a]] {
                        probe[a] = n;
                    }
                }
                None => {
                    anchor[n] = probe.len() as u16;
                    off[n] = 0;
                    probe.push(n);
                }
            }
        }
        CarryTree { anchor, off, probe }
    }
}

/// Inside/outside of the voxels of block `bc` given their unsigned distances `dist` (voxel units).
///
/// For a closed mesh the winding number is constant between crossings of the surface and changes
/// by ±1 at each crossing of a triangle's interior. Going along a spanning tree of the block, a
/// voxel's winding number is its neighbour's plus the crossings of the unit segment between them
/// (`crossing`; none when their distances add up to more than one voxel). The winding number
/// itself is evaluated once, at the voxel farthest from the surface, plus once more per crossing
/// that cannot be decided (through an edge or a vertex). For open meshes every voxel is
/// evaluated.
fn block_signs(
    bc: IVec3,
    dist: &[f64; BVOX],
    slack: f64,
    winding_at: impl Fn(DVec3) -> f64,
    crossing: impl Fn(DVec3, usize, bool) -> scatter::Crossing,
) -> [bool; BVOX] {
    let centre = |n: usize| block_voxel(bc, n).as_dvec3() + DVec3::splat(0.5);
    let mut inside = [false; BVOX];
    if !slack.is_finite() || slack >= 0.5 {
        for (n, s) in inside.iter_mut().enumerate() {
            *s = winding_at(centre(n)) > 0.5;
        }
        return inside;
    }
    let tree = CarryTree::new(dist, false, |p, axis| crossing(centre(p), axis, true));
    let base: Vec<f64> = tree
        .probe
        .iter()
        .map(|&n| winding_at(centre(n)) - tree.off[n] as f64)
        .collect();
    for n in 0..BVOX {
        let w = base[tree.anchor[n] as usize] + tree.off[n] as f64;
        inside[n] = if slack == 0.0 || (w - 0.5).abs() > slack {
            w > 0.5
        } else {
            winding_at(centre(n)) > 0.5
        };
    }
    inside
}

/// Narrow-band level set of an analytic signed distance function `sdf` (world → world units,
/// negative inside, exact or at least 1-Lipschitz) whose surface lies in the world box `[lo, hi]`.
pub fn level_set_from_sdf<F>(
    grid: LevelSetGrid,
    lo: DVec3,
    hi: DVec3,
    ext_band: f64,
    int_band: f64,
    sdf: F,
) -> Result<LevelSet, LevelSetError>
where
    F: Fn(DVec3) -> f64 + Sync,
{
    check_bands(ext_band, int_band)?;
    let h = grid.voxel_size;
    let band = ext_band.max(int_band);
    let all = centre_box(
        grid.world_to_voxel(lo) - DVec3::splat(band),
        grid.world_to_voxel(hi) + DVec3::splat(band),
    );
    let all_blocks = Box3i::new(all.min >> BLOG2 as i32, all.max >> BLOG2 as i32);
    check_block_count(&all_blocks)?;
    let coords: Vec<IVec3> = all_blocks.iter().collect();
    let window = Box3i::new(
        all_blocks.min << BLOG2 as i32,
        (all_blocks.max << BLOG2 as i32) + IVec3::splat(7),
    );
    Ok(assemble(
        grid,
        (ext_band * h) as f32,
        -((int_band * h) as f32),
        window,
        &coords,
        |bc| {
            let centre = grid.voxel_to_world((bc << BLOG2 as i32).as_dvec3() + DVec3::splat(4.0));
            let s = sdf(centre);
            if s.abs() >= (band + BLOCK_RADIUS) * h {
                return BlockSdf::Far { inside: s < 0.0 };
            }
            BlockSdf::Values(
                (0..BVOX)
                    .map(|n| sdf(grid.voxel_centre(block_voxel(bc, n))))
                    .collect(),
            )
        },
    ))
}

/// Narrow-band level set of a sphere (world centre and radius) on `grid`.
pub fn sphere_level_set(
    grid: LevelSetGrid,
    centre: DVec3,
    radius: f64,
    ext_band: f64,
    int_band: f64,
) -> Result<LevelSet, LevelSetError> {
    let r = DVec3::splat(radius);
    level_set_from_sdf(grid, centre - r, centre + r, ext_band, int_band, |p| {
        (p - centre).length() - radius
    })
}

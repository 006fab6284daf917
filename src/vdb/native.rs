//! Conversion between OpenVDB's plain grid data (`RawGrid`) and native nimbus grids.
//!
//! Index conventions: OpenVDB puts the centre of voxel `ijk` at index coordinate `ijk`; nimbus puts it
//! at continuous coordinate `ijk + 0.5`. The discrete indices are kept identical (so 8³ blocks are
//! OpenVDB leaves), and the mappings absorb the half-voxel shift:
//! `nimbus voxel_to_world = OpenVDB index_to_world · translate(−0.5)`; for frustum maps the
//! continuous voxel box of the frustum is OpenVDB's index bbox shifted by +0.5.

use super::frustum::{UnsupportedForOpenVdb, frustum_from_vdb, frustum_to_vdb};
use super::{GridDesc, GridStats, RawGrid, RawTile, VdbError, VdbGrid, VdbTransform, WriteOptions};
use crate::field::{Block, BlockSize, DenseBlock, SparseField};
use crate::geom::Box3i;
use crate::grid::{FieldData, Grid};
use crate::mapping::{Mapping, MatrixMapping};
use crate::value::Value;
use glam::{DMat4, IVec3, Vec3};
use std::path::{Path, PathBuf};

/// Voxels per OpenVDB leaf.
const LEAF_VOXELS: usize = 512;

/// A voxel value type with an OpenVDB grid value type.
pub trait VdbValue: Value {
    /// Name of the value type as OpenVDB spells it (`float`, `vec3s`).
    const VDB_TYPE: &'static str;
}

impl VdbValue for f32 {
    const VDB_TYPE: &'static str = "float";
}

impl VdbValue for Vec3 {
    const VDB_TYPE: &'static str = "vec3s";
}

/// Native mapping for an OpenVDB transform, with local space over `extents`.
pub fn mapping_from_vdb(
    t: &VdbTransform,
    extents: Box3i,
) -> Result<Mapping, crate::mapping::MappingError> {
    Ok(match t {
        VdbTransform::Linear { index_to_world, .. } => Mapping::Matrix(
            MatrixMapping::from_index_to_world(*index_to_world, extents)?,
        ),
        VdbTransform::Frustum(f) => Mapping::Frustum(frustum_from_vdb(f, extents)?),
    })
}

/// [`mapping_from_vdb`] for grid `grid`, its error naming the grid.
fn grid_mapping(grid: &str, t: &VdbTransform, extents: Box3i) -> Result<Mapping, VdbError> {
    mapping_from_vdb(t, extents).map_err(|e| VdbError::Transform {
        grid: grid.to_owned(),
        message: e.to_string(),
    })
}

/// Smallest |determinant| of a linear index-to-world map that OpenVDB's maps accept (`ScaleMap`
/// and `AffineMap` throw "Non-zero scale values required" below 3 × its double tolerance, 1e-15).
pub const MIN_VOXEL_VOLUME: f64 = 3e-15;

/// OpenVDB transform for a native mapping; refuses voxels too small for OpenVDB's maps
/// ([`MIN_VOXEL_VOLUME`], cubic voxels of about 1.45e-5 world units).
pub fn mapping_to_vdb(m: &Mapping) -> Result<VdbTransform, UnsupportedForOpenVdb> {
    Ok(match m {
        Mapping::Matrix(mm) => {
            let index_to_world = mm.index_to_world_matrix();
            let det = glam::DMat3::from_mat4(index_to_world).determinant();
            if det.is_nan() || det.abs() < MIN_VOXEL_VOLUME {
                return Err(UnsupportedForOpenVdb(
                    "the voxels are too small for OpenVDB's transforms, which need a voxel volume of at least 3e-15 cubic world units: use a voxel size of at least 1.45e-5 (or scale the scene up)",
                ));
            }
            VdbTransform::Linear { map_type: String::new(), index_to_world }
        }
        Mapping::Frustum(f) => VdbTransform::Frustum(frustum_to_vdb(f)?),
    })
}

/// Voxel box of an OpenVDB tile.
fn tile_box(t: &RawTile) -> Box3i {
    Box3i::new(t.origin, t.origin + IVec3::splat(t.dim - 1))
}

/// Data window holding every leaf and tile of the raw grid.
fn raw_window(raw: &RawGrid) -> Box3i {
    let mut b = Box3i::EMPTY;
    for o in &raw.leaf_origins {
        b = b.union(&Box3i::new(*o, *o + IVec3::splat(7)));
    }
    for t in &raw.tiles {
        b = b.union(&tile_box(t));
    }
    b
}

fn field_from_raw<T: Value>(raw: &RawGrid, bsize: BlockSize) -> Result<SparseField<T>, VdbError> {
    let c = T::COMPONENTS;
    let bg = T::from_components(&raw.background[..c]);
    let dw = raw_window(raw);
    let mut f = SparseField::with_block_size(dw, dw, bg, bsize);
    for t in &raw.tiles {
        f.fill_box(tile_box(t), T::from_components(&t.value[..c]), t.active);
    }
    for (li, &origin) in raw.leaf_origins.iter().enumerate() {
        let vals = &raw.leaf_values[li * LEAF_VOXELS * c..(li + 1) * LEAF_VOXELS * c];
        let mask = &raw.leaf_masks[li * 8..(li + 1) * 8];
        if bsize == BlockSize::B8 {
            let values: Box<[T]> = vals.chunks_exact(c).map(T::from_components).collect();
            let block = DenseBlock {
                values,
                active: mask.to_vec().into_boxed_slice(),
            };
            f.set_block(origin >> 3, Block::Dense(block));
        } else {
            for n in 0..LEAF_VOXELS {
                let ijk =
                    origin + IVec3::new((n & 7) as i32, ((n >> 3) & 7) as i32, (n >> 6) as i32);
                let v = T::from_components(&vals[n * c..(n + 1) * c]);
                let on = (mask[n >> 6] >> (n & 63)) & 1 != 0;
                f.set_value_only(ijk, v);
                f.set_active(ijk, on);
            }
        }
    }
    let mapping = grid_mapping(&raw.name, &raw.transform, dw)?;
    f.set_mapping_exact(mapping);
    f.shrink_to_fit();
    Ok(f)
}

/// Native grid from OpenVDB's plain data, with blocks of `bsize` (8³ keeps leaves as they are).
pub fn grid_from_raw(raw: &RawGrid, bsize: BlockSize) -> Result<Grid, VdbError> {
    let field = match raw.value_type.as_str() {
        "float" => FieldData::Float(field_from_raw::<f32>(raw, bsize)?),
        "vec3s" => FieldData::Vec3(field_from_raw::<Vec3>(raw, bsize)?),
        other => {
            return Err(VdbError::UnsupportedType {
                file: PathBuf::from("<memory>"),
                grid: raw.name.clone(),
                value_type: other.to_string(),
            });
        }
    };
    Ok(Grid {
        name: raw.name.clone(),
        class: raw.class,
        field,
        vector_type: raw.vector_type.clone(),
        metadata: raw.metadata.clone(),
    })
}

/// Leaves moved across the FFI per call (8192 leaves of floats = 16 MiB): the bound on what both
/// sides hold twice while a grid moves between OpenVDB and nimbus.
const BATCH: usize = 8192;

/// The `f32` components of voxel values, in place (`f32`, or glam's `Vec3`: three `f32`).
fn components_mut<T: VdbValue>(v: &mut [T]) -> &mut [f32] {
    assert!(std::mem::size_of::<T>() == 4 * T::COMPONENTS && std::mem::align_of::<T>() == 4);
    // SAFETY: the two `VdbValue` types are plain `f32` components without padding (checked
    // above), so the slice reinterprets as `len · COMPONENTS` floats.
    unsafe { std::slice::from_raw_parts_mut(v.as_mut_ptr() as *mut f32, v.len() * T::COMPONENTS) }
}

/// [`components_mut`] for shared slices.
fn components<T: VdbValue>(v: &[T]) -> &[f32] {
    assert!(std::mem::size_of::<T>() == 4 * T::COMPONENTS && std::mem::align_of::<T>() == 4);
    // SAFETY: as in `components_mut`.
    unsafe { std::slice::from_raw_parts(v.as_ptr() as *const f32, v.len() * T::COMPONENTS) }
}

/// Native field of an OpenVDB handle, its leaves moved straight into 8³ dense blocks batch by
/// batch (OpenVDB frees each batch once copied); tiles stay tiles. The handle is consumed.
fn field_from_handle<T: VdbValue>(mut h: VdbGrid, leaf_count: u64) -> Result<SparseField<T>, VdbError> {
    let c = T::COMPONENTS;
    let bg = T::from_components(&h.background()[..c]);
    let tiles = h.tiles()?;
    let dw = tiles_window(&h, &tiles)?;
    let transform = h.transform()?;
    let name = h.name().to_owned();
    let mut f = SparseField::with_block_size(dw, dw, bg, BlockSize::B8);
    for t in &tiles {
        f.fill_box(tile_box(t), T::from_components(&t.value[..c]), t.active);
    }
    let zero = T::from_components(&[0.0; 3][..c]);
    let mut left = leaf_count as usize;
    let mut origins = Vec::new();
    while left > 0 {
        let n = left.min(BATCH);
        let mut blocks: Vec<DenseBlock<T>> = (0..n)
            .map(|_| DenseBlock {
                values: vec![zero; LEAF_VOXELS].into_boxed_slice(),
                active: vec![0u64; 8].into_boxed_slice(),
            })
            .collect();
        origins.clear();
        origins.resize(n, IVec3::ZERO);
        let moved = {
            let (mut vals, mut masks): (Vec<&mut [f32]>, Vec<&mut [u64]>) =
                blocks.iter_mut().map(|b| (components_mut(&mut b.values), &mut b.active[..])).unzip();
            h.move_leaves(&mut origins, &mut vals, &mut masks)?
        };
        if moved != n {
            return Err(VdbError::Openvdb {
                message: format!("grid {name:?}: {} of {leaf_count} leaves found", leaf_count as usize - left + moved),
            });
        }
        for (o, b) in origins.iter().zip(blocks) {
            f.set_block(*o >> 3, Block::Dense(b));
        }
        left -= n;
    }
    drop(h);
    let mapping = grid_mapping(&name, &transform, dw)?;
    f.set_mapping_exact(mapping);
    f.shrink_to_fit();
    Ok(f)
}

/// Data window of a handle's native field: its leaves' bounds and its `tiles`' boxes.
fn tiles_window(h: &VdbGrid, tiles: &[RawTile]) -> Result<Box3i, VdbError> {
    let mut dw = h.leaf_bounds()?;
    for t in tiles {
        dw = dw.union(&tile_box(t));
    }
    Ok(dw)
}

/// The native mapping that [`grid_from_handle`] gives the handle's grid, without converting it;
/// `window` is its data window (`ValueScan::window`).
pub fn handle_mapping(h: &VdbGrid, window: Box3i) -> Result<Mapping, VdbError> {
    grid_mapping(h.name(), &h.transform()?, window)
}

/// Native grid (8³ blocks = leaves) of an OpenVDB handle, which it consumes: leaves move in
/// batches and OpenVDB frees each batch once copied, so the two copies never coexist whole.
pub fn grid_from_handle(h: VdbGrid) -> Result<Grid, VdbError> {
    h.require_supported()?;
    let name = h.name().to_owned();
    let class = h.class();
    let vector_type = h.vector_type().map(str::to_owned);
    let metadata = h.metadata()?;
    let leaf_count = h.stats()?.leaf_count;
    let field = match h.value_type() {
        "float" => FieldData::Float(field_from_handle::<f32>(h, leaf_count)?),
        _ => FieldData::Vec3(field_from_handle::<Vec3>(h, leaf_count)?),
    };
    Ok(Grid { name, class, field, vector_type, metadata })
}

/// An empty OpenVDB grid with `g`'s name, class, background, transform and metadata.
fn empty_handle(g: &Grid) -> Result<VdbGrid, VdbError> {
    let mut raw = grid_to_raw_desc(g)?;
    if raw.components == 1 {
        raw.background.truncate(1);
    }
    VdbGrid::from_raw(&raw)
}

/// Leaves of `blocks` into `h` in batches of [`BATCH`] (owned blocks are freed after each
/// batch), uniform blocks and `chunk_tiles` as tiles.
fn add_blocks<T: VdbValue, B: std::borrow::Borrow<Block<T>>>(
    h: &mut VdbGrid,
    bg: T,
    blocks: impl Iterator<Item = (IVec3, B)>,
    chunk_tiles: &[(Box3i, T, bool)],
) -> Result<(), VdbError> {
    let mut tiles: Vec<RawTile> = Vec::new();
    let mut batch: Vec<(IVec3, B)> = Vec::with_capacity(BATCH);
    let flush = |h: &mut VdbGrid, batch: &mut Vec<(IVec3, B)>| -> Result<(), VdbError> {
        let origins: Vec<IVec3> = batch.iter().map(|(bc, _)| *bc << 3).collect();
        let (vals, masks): (Vec<&[f32]>, Vec<&[u64]>) = batch
            .iter()
            .filter_map(|(_, b)| match b.borrow() {
                Block::Dense(d) => Some((components(&d.values), &d.active[..])),
                Block::Uniform { .. } => None,
            })
            .unzip();
        h.add_leaves(&origins, &vals, &masks, true)?;
        batch.clear();
        Ok(())
    };
    for (bc, b) in blocks {
        match b.borrow() {
            Block::Uniform { value, active } => {
                if *active || !value.bits_eq(bg) {
                    push_tiles(&mut tiles, Box3i::new(bc << 3, (bc << 3) + IVec3::splat(7)), 8, *value, *active);
                }
            }
            Block::Dense(_) => {
                batch.push((bc, b));
                if batch.len() == BATCH {
                    flush(h, &mut batch)?;
                }
            }
        }
    }
    flush(h, &mut batch)?;
    for &(bx, value, active) in chunk_tiles {
        if active || !value.bits_eq(bg) {
            push_tiles(&mut tiles, bx, 128, value, active);
        }
    }
    h.add_tiles(&tiles)
}

/// Block size of a grid's field.
fn block_size(g: &Grid) -> BlockSize {
    match &g.field {
        FieldData::Float(f) => f.block_size(),
        FieldData::Vec3(f) => f.block_size(),
    }
}

/// OpenVDB handle of a native grid, leaves copied straight from its blocks (no flat copy).
pub fn grid_to_handle(g: &Grid) -> Result<VdbGrid, VdbError> {
    if block_size(g) != BlockSize::B8 {
        return VdbGrid::from_raw(&grid_to_raw(g)?);
    }
    let mut h = empty_handle(g)?;
    match &g.field {
        FieldData::Float(f) => add_field(&mut h, f)?,
        FieldData::Vec3(f) => add_field(&mut h, f)?,
    }
    Ok(h)
}

/// [`grid_to_handle`] that consumes the grid: each batch of blocks is freed once OpenVDB holds
/// it, so the two copies never coexist whole.
pub fn grid_into_handle(g: Grid) -> Result<VdbGrid, VdbError> {
    if block_size(&g) != BlockSize::B8 {
        return VdbGrid::from_raw(&grid_to_raw(&g)?);
    }
    let mut h = empty_handle(&g)?;
    match g.field {
        FieldData::Float(f) => add_field_owned(&mut h, f)?,
        FieldData::Vec3(f) => add_field_owned(&mut h, f)?,
    }
    Ok(h)
}

/// A field's blocks and chunk tiles into `h` ([`add_blocks`]).
fn add_field<T: VdbValue>(h: &mut VdbGrid, f: &SparseField<T>) -> Result<(), VdbError> {
    let ct: Vec<_> = f.chunk_tiles().collect();
    add_blocks(h, f.background(), f.blocks(), &ct)
}

/// [`add_field`] that consumes the field, freeing its blocks batch by batch.
fn add_field_owned<T: VdbValue>(h: &mut VdbGrid, f: SparseField<T>) -> Result<(), VdbError> {
    let bg = f.background();
    let ct: Vec<_> = f.chunk_tiles().collect();
    let (coords, blocks) = f.into_blocks();
    add_blocks(h, bg, coords.into_iter().zip(blocks), &ct)
}

/// Push one 8³ leaf from block `bc`'s storage; skips leaves that hold only inactive background.
fn push_leaf<T: Value>(
    raw: &mut RawGrid,
    f: &SparseField<T>,
    origin: IVec3,
    read: impl Fn(IVec3) -> (T, bool),
) {
    let c = T::COMPONENTS;
    let bg = f.background();
    let mut mask = [0u64; 8];
    let start = raw.leaf_values.len();
    let mut any = false;
    for n in 0..LEAF_VOXELS {
        let ijk = origin + IVec3::new((n & 7) as i32, ((n >> 3) & 7) as i32, (n >> 6) as i32);
        let (v, on) = read(ijk);
        if on {
            mask[n >> 6] |= 1 << (n & 63);
        }
        any |= on || !v.bits_eq(bg);
        for k in 0..c {
            raw.leaf_values.push(v.component(k));
        }
    }
    if any {
        raw.leaf_origins.push(origin);
        raw.leaf_masks.extend_from_slice(&mask);
    } else {
        raw.leaf_values.truncate(start);
    }
}

/// Emit OpenVDB tiles covering `bx` (a multiple of `dim` on each axis, `dim` = 8 or 128).
fn push_tiles<T: Value>(tiles: &mut Vec<RawTile>, bx: Box3i, dim: i32, value: T, active: bool) {
    let mut v = [0f32; 3];
    for (k, x) in v.iter_mut().enumerate().take(T::COMPONENTS) {
        *x = value.component(k);
    }
    let n = bx.dims() / dim;
    for o in Box3i::from_res(n).iter() {
        tiles.push(RawTile {
            origin: bx.min + o * dim,
            dim,
            value: v,
            active,
        });
    }
}

fn field_to_raw<T: Value>(f: &SparseField<T>, raw: &mut RawGrid) {
    let bg = f.background();
    let edge = f.block_size().edge();
    for (bc, b) in f.blocks() {
        let bx = f.block_box(bc);
        match b {
            Block::Uniform { value, active } => {
                if *active || !value.bits_eq(bg) {
                    push_tiles(&mut raw.tiles, bx, 8, *value, *active);
                }
            }
            Block::Dense(d) => {
                for lo in Box3i::from_res(IVec3::splat(edge / 8)).iter() {
                    let origin = bx.min + lo * 8;
                    push_leaf(raw, f, origin, |ijk| {
                        let n = crate::field::sparse::offset_in_block(f.block_size().log2(), ijk);
                        (d.values[n], d.is_active(n))
                    });
                }
            }
        }
    }
    for (bx, value, active) in f.chunk_tiles() {
        if active || !value.bits_eq(bg) {
            push_tiles(&mut raw.tiles, bx, 128, value, active);
        }
    }
}

/// OpenVDB plain data for a native grid.
pub fn grid_to_raw(g: &Grid) -> Result<RawGrid, VdbError> {
    let mut raw = grid_to_raw_desc(g)?;
    match &g.field {
        FieldData::Float(f) => {
            raw.background.truncate(1);
            field_to_raw(f, &mut raw)
        }
        FieldData::Vec3(f) => field_to_raw(f, &mut raw),
    }
    Ok(raw)
}

/// `RawGrid` with `g`'s description (background with 3 components) and no voxels.
fn grid_to_raw_desc(g: &Grid) -> Result<RawGrid, VdbError> {
    let transform = mapping_to_vdb(g.mapping()).map_err(|e| VdbError::Transform {
        grid: g.name.clone(),
        message: e.to_string(),
    })?;
    let bg = g.background3();
    let mut raw = RawGrid {
        name: g.name.clone(),
        value_type: g.value_type().to_string(),
        components: 1,
        class: g.class,
        vector_type: g.vector_type.clone(),
        background: vec![bg.x as f32, bg.y as f32, bg.z as f32],
        transform,
        leaf_origins: Vec::new(),
        leaf_values: Vec::new(),
        leaf_masks: Vec::new(),
        tiles: Vec::new(),
        metadata: g.metadata.clone(),
    };
    if matches!(g.field, FieldData::Vec3(_)) {
        raw.components = 3;
    }
    Ok(raw)
}

/// A `.vdb` file read into native grids.
#[derive(Debug)]
pub struct VdbFile {
    /// Float and vec3s grids in file order, each with OpenVDB's statistics of it.
    pub grids: Vec<(Grid, GridStats)>,
    /// Grids of other value types, not read (only listed).
    pub skipped: Vec<GridDesc>,
}

/// Value types that nimbus converts into native fields.
fn supported(value_type: &str) -> bool {
    matches!(value_type, "float" | "vec3s")
}

/// Each listed grid with the name that reads exactly it: its own name for the first grid of a
/// name, `name[N]` for the N-th further grid of that name (OpenVDB's convention). Without this, a
/// file with two grids called `density` would read the first one twice.
fn unique_names(listed: Vec<GridDesc>) -> Vec<(String, GridDesc)> {
    let mut seen: std::collections::HashMap<String, usize> = std::collections::HashMap::new();
    listed
        .into_iter()
        .map(|d| {
            let k = seen.entry(d.name.clone()).or_insert(0);
            let u = if *k == 0 { d.name.clone() } else { format!("{}[{k}]", d.name) };
            *k += 1;
            (u, d)
        })
        .collect()
}

/// OpenVDB handles of a `.vdb`'s float and vec3s grids (validated open, not converted) and the
/// other grids listed; `names` as in [`read_file`].
pub fn read_handles(path: &Path, names: Option<&[String]>) -> Result<(Vec<VdbGrid>, Vec<GridDesc>), VdbError> {
    read_handles_impl(path, names, false)
}

/// [`read_handles`]; with `defer` the leaves stay in the file until [`grid_from_handle`] moves
/// them (decoded straight into native blocks).
fn read_handles_impl(
    path: &Path,
    names: Option<&[String]>,
    defer: bool,
) -> Result<(Vec<VdbGrid>, Vec<GridDesc>), VdbError> {
    let listed = unique_names(super::list_grids(path)?);
    let (wanted, skipped): (Vec<String>, Vec<GridDesc>) = match names {
        Some(names) => {
            for n in names {
                match listed.iter().find(|(u, d)| u == n || &d.name == n).map(|(_, d)| d) {
                    None => {
                        return Err(VdbError::NoSuchGrid {
                            file: path.to_path_buf(),
                            grid: n.clone(),
                        });
                    }
                    Some(d) if !supported(&d.value_type) => {
                        return Err(VdbError::UnsupportedType {
                            file: path.to_path_buf(),
                            grid: n.clone(),
                            value_type: d.value_type.clone(),
                        });
                    }
                    Some(_) => {}
                }
            }
            (names.to_vec(), Vec::new())
        }
        None => {
            let (ok, other): (Vec<_>, Vec<_>) =
                listed.into_iter().partition(|(_, d)| supported(&d.value_type));
            (
                ok.into_iter().map(|(u, _)| u).collect(),
                other
                    .into_iter()
                    .map(|(u, d)| GridDesc { name: u, ..d })
                    .collect(),
            )
        }
    };
    let handles = if wanted.is_empty() {
        Vec::new()
    } else if defer {
        super::file::read_grids_deferred(path, &wanted)?
    } else {
        super::read_grids(path, Some(&wanted))?
    };
    Ok((handles, skipped))
}

/// Read a `.vdb` into native grids (8³ blocks, leaves copied whole, tiles kept as tiles).
///
/// With `names`, exactly those grids are read: a missing name is `NoSuchGrid`, an unsupported type
/// `UnsupportedType`, both naming the file. Without, every float and vec3s grid is read and the
/// others are listed in `skipped`.
pub fn read_file(path: &Path, names: Option<&[String]>) -> Result<VdbFile, VdbError> {
    // The leaves are decoded from the file straight into native blocks (no OpenVDB buffers).
    let (handles, skipped) = read_handles_impl(path, names, true)?;
    let mut grids = Vec::with_capacity(handles.len());
    for h in handles {
        let stats = h.stats()?;
        let grid = grid_from_handle(h).map_err(|e| match e {
            VdbError::UnsupportedType {
                grid, value_type, ..
            } => VdbError::UnsupportedType {
                file: path.to_path_buf(),
                grid,
                value_type,
            },
            e => e,
        })?;
        grids.push((grid, stats));
    }
    Ok(VdbFile { grids, skipped })
}

/// Write native grids to a `.vdb` through OpenVDB, atomically.
pub fn write_file(path: &Path, grids: &[Grid], opts: WriteOptions) -> Result<(), VdbError> {
    write_file_with(path, grids, &[], None, opts)
}

/// [`write_file`] plus grids passed through as OpenVDB handles (written after the native ones,
/// unchanged) and file-level metadata.
pub fn write_file_with(
    path: &Path,
    grids: &[Grid],
    pass_through: &[VdbGrid],
    file_meta: Option<&super::FileMetadata>,
    opts: WriteOptions,
) -> Result<(), VdbError> {
    let handles = grids.iter().map(grid_to_handle).collect::<Result<Vec<_>, _>>()?;
    let refs: Vec<&VdbGrid> = handles.iter().chain(pass_through).collect();
    super::write_grids_with(path, &refs, file_meta, opts)
}

/// [`write_file_with`] that consumes the grids: each one's blocks are freed batch by batch as
/// OpenVDB takes them, so a file's worth of voxels is held once, not twice.
pub fn write_file_owned(
    path: &Path,
    grids: Vec<Grid>,
    pass_through: &[VdbGrid],
    file_meta: Option<&super::FileMetadata>,
    opts: WriteOptions,
) -> Result<(), VdbError> {
    let handles = grids.into_iter().map(grid_into_handle).collect::<Result<Vec<_>, _>>()?;
    let refs: Vec<&VdbGrid> = handles.iter().chain(pass_through).collect();
    super::write_grids_with(path, &refs, file_meta, opts)
}

/// OpenVDB index-to-world matrix (column-vector convention) of a linear mapping; `None` for frustums.
pub fn index_to_world_matrix(m: &Mapping) -> Option<DMat4> {
    match m {
        Mapping::Matrix(mm) => Some(mm.index_to_world_matrix()),
        Mapping::Frustum(_) => None,
    }
}

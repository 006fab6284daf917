//! Plain-data description of an OpenVDB grid, the exchange format between the bridge and
//! nimbus's native fields.
//!
//! All coordinates here are OpenVDB **index** coordinates: the centre of voxel `ijk` is at index
//! point `ijk` (nimbus puts it at `ijk + 0.5`; the native side converts).

use glam::{DMat4, DVec3, IVec3};

use crate::geom::Box3i;

/// Number of voxels along each edge of a leaf.
pub const LEAF_DIM: usize = 8;
/// Number of voxels in a leaf (`8³`).
pub const LEAF_VOXELS: usize = LEAF_DIM * LEAF_DIM * LEAF_DIM;
/// Number of `u64` words in a leaf's active mask.
pub const LEAF_MASK_WORDS: usize = LEAF_VOXELS / 64;

/// Linear index of voxel `(x, y, z)` (each in `0..8`, relative to the leaf origin) inside a
/// leaf's value block and mask: x fastest, `x + 8·y + 64·z`.
#[inline]
pub const fn leaf_offset(x: usize, y: usize, z: usize) -> usize {
    x + LEAF_DIM * (y + LEAF_DIM * z)
}

pub use crate::grid::{GridClass, MetaValue};

/// The index-to-world transform of a grid.
///
/// Matrices use glam's column-vector convention: `world = m.transform_point3(index)`, the
/// translation is in the last column. (OpenVDB multiplies row vectors, `p' = p·M`; the bridge
/// transposes.)
#[derive(Clone, Debug, PartialEq)]
pub enum VdbTransform {
    /// Any affine map. `map_type` is OpenVDB's map type name (`"UniformScaleMap"`,
    /// `"ScaleTranslateMap"`, `"AffineMap"`, ...); empty means "simplest exact map".
    Linear {
        /// OpenVDB map type name, or empty.
        map_type: String,
        /// Index-to-world matrix (world units per index unit).
        index_to_world: DMat4,
    },
    /// OpenVDB's `NonlinearFrustumMap`.
    /// OpenVDB's `NonlinearFrustumMap`: index bbox, taper, depth and secondary linear map.
    Frustum(super::VdbFrustum),
}

impl VdbTransform {
    /// Linear transform with cubic voxels of `voxel_size` world units and no translation.
    pub fn uniform(voxel_size: f64) -> Self {
        VdbTransform::Linear {
            map_type: String::new(),
            index_to_world: DMat4::from_scale(DVec3::splat(voxel_size)),
        }
    }
}

/// A constant non-leaf tile.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RawTile {
    /// Minimum index coordinate covered by the tile.
    pub origin: IVec3,
    /// Edge length of the tile in voxels (8, 128 or 4096 in the standard tree).
    pub dim: i32,
    /// Tile value; only the first `components` entries are used (the rest are 0).
    pub value: [f32; 3],
    /// Whether the tile's voxels are active.
    pub active: bool,
}

/// A whole grid as flat buffers plus its description.
///
/// Leaf `n` has origin `leaf_origins[n]`, values `leaf_values[n·512·C .. (n+1)·512·C]` and mask
/// `leaf_masks[n·8 .. (n+1)·8]`, where `C = components`. Inside a leaf, voxel `(x, y, z)` sits at
/// `leaf_offset(x, y, z)` (x fastest); a vec3 voxel's 3 components are consecutive. Its active
/// bit is bit `(x + 8·y)` of mask word `z`.
#[derive(Clone, Debug, PartialEq)]
pub struct RawGrid {
    /// Grid name.
    pub name: String,
    /// OpenVDB value type name: `"float"` or `"vec3s"`.
    pub value_type: String,
    /// Number of `f32` components per voxel (1 or 3).
    pub components: usize,
    /// Grid class.
    pub class: GridClass,
    /// OpenVDB vector type name of vec3 grids (`"invariant"`, `"covariant"`, ...); always
    /// `Some` for vec3 grids read from OpenVDB, `None` on input means invariant.
    pub vector_type: Option<String>,
    /// Background value, `components` floats.
    pub background: Vec<f32>,
    /// Index-to-world transform.
    pub transform: VdbTransform,
    /// Minimum index coordinate of every leaf (multiples of 8).
    pub leaf_origins: Vec<IVec3>,
    /// Voxel values of all leaves, `512·components` per leaf, x fastest.
    pub leaf_values: Vec<f32>,
    /// Active masks of all leaves, 8 words per leaf.
    pub leaf_masks: Vec<u64>,
    /// Non-leaf tiles: all active ones and the inactive ones whose value is not the background.
    pub tiles: Vec<RawTile>,
    /// User metadata (without `name`, `class`, `vector_type` and the `file_*` statistics).
    pub metadata: Vec<(String, MetaValue)>,
}

impl RawGrid {
    /// Values of leaf `n` (`512·components` floats).
    pub fn leaf_values(&self, n: usize) -> &[f32] {
        let len = LEAF_VOXELS * self.components;
        &self.leaf_values[n * len..(n + 1) * len]
    }

    /// Active mask of leaf `n` (8 words).
    pub fn leaf_mask(&self, n: usize) -> &[u64] {
        &self.leaf_masks[n * LEAF_MASK_WORDS..(n + 1) * LEAF_MASK_WORDS]
    }

    /// Whether voxel `(x, y, z)` of leaf `n` is active.
    pub fn leaf_voxel_active(&self, n: usize, x: usize, y: usize, z: usize) -> bool {
        (self.leaf_mask(n)[z] >> (x + LEAF_DIM * y)) & 1 == 1
    }

    /// Number of active voxels in leaves (tiles not counted).
    pub fn active_leaf_voxels(&self) -> u64 {
        self.leaf_masks
            .iter()
            .map(|w| u64::from(w.count_ones()))
            .sum()
    }
}

/// Statistics of a grid as OpenVDB reports them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GridStats {
    /// Active voxels, including the voxels of active tiles.
    pub active_voxels: u64,
    /// Number of leaf nodes.
    pub leaf_count: u64,
    /// Number of active non-leaf tiles.
    pub active_tiles: u64,
    /// Number of inactive non-leaf tiles whose value differs from the background.
    pub inactive_tiles: u64,
    /// In-memory size of the grid (`memUsage()`), bytes.
    pub mem_bytes: u64,
    /// Index-space bounding box of the active voxels (`Box3i::EMPTY` when none).
    pub active_bbox: Box3i,
}

/// What `nimbus info` needs of a float/vec3s grid's values, computed by the shim on OpenVDB's
/// tree in parallel (no copy): see `nvdb_grid_scan` in `ffi/nimbus_vdb.h`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ValueScan {
    /// Active voxels, including the voxels of active tiles.
    pub active_voxels: u64,
    /// Exact index-space box of the active voxels (`Box3i::EMPTY` when none).
    pub active_bbox: Box3i,
    /// Box of every leaf node and delivered tile: the native field's data window.
    pub window: Box3i,
    /// Tiles that `VdbGrid::tiles` delivers, by level: 8³, 128³ and 4096³ voxels.
    pub tiles_by_level: [u64; 3],
    /// 128³ internal nodes holding a leaf or a delivered 8³ tile.
    pub lower_nodes: u64,
    /// Active voxels with a NaN (vec3: in any component).
    pub nan: u64,
    /// Active voxels with an infinity and no NaN (vec3: in any component).
    pub inf: u64,
    /// Smallest and largest active value (vec3: length in `f32`), NaNs left out.
    pub range: Option<(f32, f32)>,
}

/// What `list_grids` reports about one grid of a file, read from metadata only.
#[derive(Clone, Debug, PartialEq)]
pub struct GridDesc {
    /// Grid name.
    pub name: String,
    /// OpenVDB value type name (`"float"`, `"vec3s"`, `"int32"`, ...).
    pub value_type: String,
    /// Grid class.
    pub class: GridClass,
}

/// Compression of a written file.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Compression {
    /// What OpenVDB's own tools write: blosc plus active-mask compression when OpenVDB has
    /// blosc; without it, active-mask compression alone when every grid is a level set or fog
    /// volume (OpenVDB never zips those), zip plus active mask otherwise.
    #[default]
    Auto,
    /// Raw values.
    None,
    /// Active-mask compression alone: inactive values that equal the background (or its
    /// negation) are not stored; no byte codec. The fastest to write and read.
    ActiveMask,
    /// zlib plus active-mask compression (OpenVDB stores level sets and fog volumes without
    /// the zlib part, after deflating every leaf to size it).
    Zip,
    /// blosc plus active-mask compression (needs an OpenVDB built with blosc).
    Blosc,
}

impl Compression {
    /// The codec `Auto` stands for, for grids of these classes (other values: themselves).
    pub fn resolve(self, classes: &[GridClass]) -> Compression {
        match self {
            Compression::Auto if super::has_blosc() => Compression::Blosc,
            Compression::Auto
                if classes.iter().all(|c| matches!(c, GridClass::LevelSet | GridClass::FogVolume)) =>
            {
                Compression::ActiveMask
            }
            Compression::Auto => Compression::Zip,
            c => c,
        }
    }
}

/// Options of `write_grids`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct WriteOptions {
    /// File compression.
    pub compression: Compression,
    /// Store float data as 16-bit half floats (lossy).
    pub half: bool,
}

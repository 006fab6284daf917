//! `nimbus info`: what is in a `.vdb` file, computed on OpenVDB's own tree by the shim (no native
//! copy); [`describe_native`] computes the same report from native fields, for cross-checks.

use crate::geom::Box3i;
use crate::grid::{FieldData, Grid};
use crate::mapping::Mapping;
use crate::field::{BlockSize, SparseField};
use crate::vdb::{self, GridStats, VdbError, VdbGrid};
use glam::{DMat4, DVec3};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::Path;

/// Description of one grid, as `nimbus info` prints it (text or JSON).
#[derive(Clone, Debug, Serialize)]
pub struct GridReport {
    /// Grid name.
    pub name: String,
    /// OpenVDB value type (`float`, `vec3s`).
    pub value_type: String,
    /// Grid class (`fog volume`, `level set`, …).
    pub class: String,
    /// Background value (1 or 3 components).
    #[serde(serialize_with = "lossless::f32_slice")]
    pub background: Vec<f32>,
    /// World length of one voxel along each index axis at the grid's active-box centre.
    pub voxel_size: [f64; 3],
    /// Active voxels' index bounding box `[min, max]` (inclusive; same integers as OpenVDB).
    pub index_bbox: Option<[[i32; 3]; 2]>,
    /// World-space bounds of the active voxels' cells `[min, max]`.
    pub world_bbox: Option<[[f64; 3]; 2]>,
    /// Number of active voxels (including those of active tiles).
    pub active_voxels: u64,
    /// OpenVDB: number of leaf nodes.
    pub vdb_leaf_nodes: u64,
    /// OpenVDB: active tiles above leaf level.
    pub vdb_active_tiles: u64,
    /// nimbus: dense blocks.
    pub dense_blocks: usize,
    /// nimbus: uniform blocks (tiles of one block).
    pub uniform_blocks: usize,
    /// nimbus: uniform chunk tiles (16³ blocks each).
    pub chunk_tiles: usize,
    /// Block edge length of the native field (voxels).
    pub block_edge: i32,
    /// OpenVDB in-memory size of the grid, bytes.
    pub memory_openvdb: u64,
    /// nimbus in-memory size of the native field, bytes.
    pub memory_nimbus: u64,
    /// Smallest and largest active value (vector grids: length), NaNs left out and counted in
    /// `active_nan`; infinities included. In JSON, non-finite numbers are the strings `"NaN"`,
    /// `"Infinity"` and `"-Infinity"` (JSON numbers cannot hold them).
    #[serde(serialize_with = "lossless::opt_f32_pair")]
    pub value_range: Option<[f32; 2]>,
    /// Active voxels holding NaN (vector grids: in any component).
    pub active_nan: u64,
    /// Active voxels holding +infinity or −infinity (vector grids: in any component, no NaN).
    pub active_inf: u64,
    /// Transform kind: `linear` or `frustum`.
    pub transform: String,
    /// OpenVDB index-to-world matrix in OpenVDB's row-vector layout (as `vdb_print` prints it);
    /// `None` for frustum transforms.
    pub index_to_world: Option<[[f64; 4]; 4]>,
    /// User metadata.
    pub metadata: Vec<(String, crate::grid::MetaValue)>,
}

/// A grid that nimbus does not convert (other value types), listed by `info`.
#[derive(Clone, Debug, Serialize)]
pub struct SkippedGrid {
    /// Grid name.
    pub name: String,
    /// OpenVDB value type.
    pub value_type: String,
}

/// Everything `nimbus info` reports about a file.
#[derive(Clone, Debug, Serialize)]
pub struct FileReport {
    /// The file as given.
    pub file: String,
    /// Float and vec3 grids, in file order.
    pub grids: Vec<GridReport>,
    /// Grids of other types.
    pub skipped: Vec<SkippedGrid>,
}

/// Read `path` and describe every grid, computed on OpenVDB's tree (no native copy is built).
pub fn describe(path: &Path) -> Result<FileReport, VdbError> {
    let (handles, skipped) = vdb::read_handles(path, None)?;
    let grids = handles.iter().map(report_handle).collect::<Result<Vec<_>, _>>()?;
    Ok(FileReport {
        file: path.display().to_string(),
        grids,
        skipped: skipped_grids(skipped),
    })
}

/// [`describe`] through native fields (every grid converted): the reference the OpenVDB-side
/// computation is tested against.
pub fn describe_native(path: &Path) -> Result<FileReport, VdbError> {
    let file = vdb::read_file(path, None)?;
    Ok(FileReport {
        file: path.display().to_string(),
        grids: file.grids.iter().map(|(g, s)| report_grid(g, s)).collect(),
        skipped: skipped_grids(file.skipped),
    })
}

fn skipped_grids(d: Vec<vdb::GridDesc>) -> Vec<SkippedGrid> {
    d.into_iter()
        .map(|d| SkippedGrid {
            name: d.name,
            value_type: d.value_type,
        })
        .collect()
}

/// Native 128³ chunk tiles per OpenVDB tile of level 1, 2, 3 (8³ tiles are uniform blocks).
const CHUNKS_PER_TILE: [u64; 3] = [0, 1, 32 * 32 * 32];

/// One grid's report from its OpenVDB handle: values scanned by the shim, the native layout
/// (8³ blocks = leaves, 8³ tiles = uniform blocks, larger tiles = 128³ chunk tiles) counted.
fn report_handle(h: &VdbGrid) -> Result<GridReport, VdbError> {
    let s = h.stats()?;
    let v = h.scan()?;
    let m = vdb::handle_mapping(h, v.window)?;
    let dense = s.leaf_count as usize;
    let uniform = v.tiles_by_level[0] as usize;
    let tiles = (1..3).map(|l| v.tiles_by_level[l] * CHUNKS_PER_TILE[l]).sum::<u64>() as usize;
    let tables = v.lower_nodes as usize;
    let memory_nimbus = if h.components() == 1 {
        SparseField::<f32>::memory_bytes_of_layout(BlockSize::B8, dense, uniform, tables, tiles)
    } else {
        SparseField::<glam::Vec3>::memory_bytes_of_layout(BlockSize::B8, dense, uniform, tables, tiles)
    };
    Ok(GridReport {
        name: h.name().to_owned(),
        value_type: h.value_type().to_owned(),
        class: h.class().as_str().to_string(),
        background: h.background().to_vec(),
        voxel_size: m.voxel_size(box_centre(&m, v.active_bbox)).to_array(),
        index_bbox: bbox_pair(v.active_bbox),
        world_bbox: (!v.active_bbox.is_empty()).then(|| world_bounds(&m, v.active_bbox)),
        active_voxels: v.active_voxels,
        vdb_leaf_nodes: s.leaf_count,
        vdb_active_tiles: s.active_tiles,
        dense_blocks: dense,
        uniform_blocks: uniform,
        chunk_tiles: tiles,
        block_edge: BlockSize::B8.edge(),
        memory_openvdb: s.mem_bytes,
        memory_nimbus: memory_nimbus as u64,
        value_range: v.range.map(|(a, b)| [a, b]),
        active_nan: v.nan,
        active_inf: v.inf,
        transform: transform_kind(&m),
        index_to_world: vdb::index_to_world_matrix(&m).map(vdb_rows),
        metadata: h.metadata()?,
    })
}

/// World position of the centre of box `b` (origin when empty).
fn box_centre(m: &Mapping, b: Box3i) -> DVec3 {
    if b.is_empty() {
        DVec3::ZERO
    } else {
        let (lo, hi) = b.cont_bounds();
        m.voxel_to_world((lo + hi) * 0.5)
    }
}

/// `[min, max]` of a non-empty box.
fn bbox_pair(b: Box3i) -> Option<[[i32; 3]; 2]> {
    (!b.is_empty()).then(|| [b.min.to_array(), b.max.to_array()])
}

/// `linear` or `frustum`.
fn transform_kind(m: &Mapping) -> String {
    if m.is_linear() { "linear" } else { "frustum" }.into()
}

/// Rows of OpenVDB's row-vector matrix for a glam (column-vector) matrix.
fn vdb_rows(m: DMat4) -> [[f64; 4]; 4] {
    // Row i of OpenVDB's matrix is column i of glam's.
    [
        m.x_axis.to_array(),
        m.y_axis.to_array(),
        m.z_axis.to_array(),
        m.w_axis.to_array(),
    ]
}

/// World bounds of the cells of box `b` (continuous corners `[min, max+1]`).
fn world_bounds(m: &Mapping, b: Box3i) -> [[f64; 3]; 2] {
    let (lo, hi) = b.cont_bounds();
    let mut wmin = DVec3::splat(f64::INFINITY);
    let mut wmax = DVec3::splat(f64::NEG_INFINITY);
    for c in 0..8 {
        let p = DVec3::new(
            if c & 1 == 0 { lo.x } else { hi.x },
            if c & 2 == 0 { lo.y } else { hi.y },
            if c & 4 == 0 { lo.z } else { hi.z },
        );
        let w = m.voxel_to_world(p);
        wmin = wmin.min(w);
        wmax = wmax.max(w);
    }
    [wmin.to_array(), wmax.to_array()]
}

/// Range of the active values by magnitude (NaNs left out), and the NaN and infinity counts.
fn active_values<T: crate::value::Value>(f: &crate::field::SparseField<T>) -> (Option<(f32, f32)>, u64, u64) {
    use crate::field::Block;
    let (mut r, mut nan, mut inf): (Option<(f32, f32)>, u64, u64) = (None, 0, 0);
    let mut add = |v: T, w: u64| {
        let c = (0..T::COMPONENTS).map(|k| v.component(k));
        if c.clone().any(f32::is_nan) {
            nan += w;
            return;
        }
        if c.into_iter().any(f32::is_infinite) {
            inf += w;
        }
        let m = v.magnitude();
        r = Some(match r {
            None => (m, m),
            Some((lo, hi)) => (lo.min(m), hi.max(m)),
        });
    };
    let n = f.block_size().edge().pow(3) as u64;
    for (_, b) in f.blocks() {
        match b {
            Block::Uniform { value, active: true } => add(*value, n),
            Block::Uniform { .. } => {}
            Block::Dense(d) => (0..d.values.len()).filter(|&i| d.is_active(i)).for_each(|i| add(d.values[i], 1)),
        }
    }
    for (bx, v, a) in f.chunk_tiles() {
        if a {
            add(v, bx.volume());
        }
    }
    (r, nan, inf)
}

fn report_grid(g: &Grid, s: &GridStats) -> GridReport {
    let ((range, nan, inf), bbox, (dense, uniform), tiles, edge) = match &g.field {
        FieldData::Float(f) => (active_values(f), f.active_bbox(), f.block_counts(), f.chunk_tile_count(), f.block_size().edge()),
        FieldData::Vec3(f) => (active_values(f), f.active_bbox(), f.block_counts(), f.chunk_tile_count(), f.block_size().edge()),
    };
    let m = g.mapping();
    let centre = box_centre(m, bbox);
    let bg = g.background3();
    GridReport {
        name: g.name.clone(),
        value_type: g.value_type().to_string(),
        class: g.class.as_str().to_string(),
        background: if g.value_type() == "float" {
            vec![bg.x as f32]
        } else {
            vec![bg.x as f32, bg.y as f32, bg.z as f32]
        },
        voxel_size: m.voxel_size(centre).to_array(),
        index_bbox: bbox_pair(bbox),
        world_bbox: (!bbox.is_empty()).then(|| world_bounds(m, bbox)),
        active_voxels: g.active_voxel_count(),
        vdb_leaf_nodes: s.leaf_count,
        vdb_active_tiles: s.active_tiles,
        dense_blocks: dense,
        uniform_blocks: uniform,
        chunk_tiles: tiles,
        block_edge: edge,
        memory_openvdb: s.mem_bytes,
        memory_nimbus: g.memory_bytes() as u64,
        value_range: range.map(|(a, b)| [a, b]),
        active_nan: nan,
        active_inf: inf,
        transform: transform_kind(m),
        index_to_world: vdb::index_to_world_matrix(m).map(vdb_rows),
        metadata: g.metadata.clone(),
    }
}

/// Bytes in a human unit (KiB, MiB, …).
fn human_bytes(b: u64) -> String {
    let units = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = b as f64;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < units.len() {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{b} B")
    } else {
        format!("{v:.2} {}", units[u])
    }
}

impl FileReport {
    /// Human-readable report, one block per grid.
    pub fn to_text(&self) -> String {
        let mut o = String::new();
        let _ = writeln!(o, "{}: {} grid(s)", self.file, self.grids.len());
        for g in &self.grids {
            let _ = writeln!(o, "\n{} ({} {})", g.name, g.value_type, g.class);
            let _ = writeln!(o, "  background:        {:?}", g.background);
            let vs = g.voxel_size;
            let _ = writeln!(o, "  voxel size:        {} x {} x {}", vs[0], vs[1], vs[2]);
            match (g.index_bbox, g.world_bbox) {
                (Some(ib), Some(wb)) => {
                    let _ = writeln!(o, "  index bbox:        {:?} -> {:?}", ib[0], ib[1]);
                    let _ = writeln!(o, "  world bbox:        {:?} -> {:?}", wb[0], wb[1]);
                }
                _ => {
                    let _ = writeln!(o, "  index bbox:        empty");
                }
            }
            let _ = writeln!(o, "  active voxels:     {}", g.active_voxels);
            let _ = writeln!(
                o,
                "  OpenVDB nodes:     {} leaves, {} active tiles",
                g.vdb_leaf_nodes, g.vdb_active_tiles
            );
            let _ = writeln!(
                o,
                "  nimbus blocks:     {} dense, {} uniform, {} chunk tiles ({}^3 blocks)",
                g.dense_blocks, g.uniform_blocks, g.chunk_tiles, g.block_edge
            );
            let _ = writeln!(
                o,
                "  memory:            OpenVDB {}, nimbus {}",
                human_bytes(g.memory_openvdb),
                human_bytes(g.memory_nimbus)
            );
            match g.value_range {
                Some([a, b]) => {
                    let _ = writeln!(o, "  value range:       [{a}, {b}]");
                }
                None if g.active_nan > 0 => {
                    let _ = writeln!(o, "  value range:       none (every active value is NaN)");
                }
                None => {
                    let _ = writeln!(o, "  value range:       no active values");
                }
            }
            if g.active_nan + g.active_inf > 0 {
                let _ = writeln!(o, "  non-finite:        {} NaN, {} infinite active voxels", g.active_nan, g.active_inf);
            }
            let _ = writeln!(o, "  transform:         {}", g.transform);
            if let Some(m) = g.index_to_world {
                let _ = writeln!(o, "  index to world (OpenVDB row-vector layout):");
                for r in m {
                    let _ = writeln!(o, "    [{}, {}, {}, {}]", r[0], r[1], r[2], r[3]);
                }
            }
            for (k, v) in &g.metadata {
                let _ = writeln!(
                    o,
                    "  meta {k}: {}",
                    serde_json::to_string(v).unwrap_or_default()
                );
            }
        }
        for s in &self.skipped {
            let _ = writeln!(
                o,
                "\n{} ({}): not converted (nimbus reads float and vec3s grids)",
                s.name, s.value_type
            );
        }
        o
    }
}

/// Serde helpers that keep JSON lossless for floats: finite values are numbers, NaN and the
/// infinities are the strings `"NaN"`, `"Infinity"` and `"-Infinity"` (serde_json would write
/// `null`, which a reader cannot tell from a missing value).
pub mod lossless {
    use serde::Serializer;
    use serde::ser::SerializeSeq;

    fn num<S: Serializer>(v: f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            s.serialize_f64(v)
        } else if v.is_nan() {
            s.serialize_str("NaN")
        } else if v > 0.0 {
            s.serialize_str("Infinity")
        } else {
            s.serialize_str("-Infinity")
        }
    }

    struct Num(f64);
    impl serde::Serialize for Num {
        fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            num(self.0, s)
        }
    }

    /// One `f64`.
    pub fn f64<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        num(*v, s)
    }

    /// A slice of `f32` (each widened exactly to `f64`).
    pub fn f32_slice<S: Serializer>(v: &[f32], s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(Some(v.len()))?;
        for x in v {
            seq.serialize_element(&Num(*x as f64))?;
        }
        seq.end()
    }

    /// An optional `[min, max]` of `f32`.
    pub fn opt_f32_pair<S: Serializer>(v: &Option<[f32; 2]>, s: S) -> Result<S::Ok, S::Error> {
        match v {
            None => s.serialize_none(),
            Some(p) => f32_slice(p, s),
        }
    }

    /// A pair of `f64` lists.
    pub fn f64_pair_vec<S: Serializer>(v: &[Vec<f64>; 2], s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(Some(2))?;
        for list in v {
            let l: Vec<Num> = list.iter().map(|x| Num(*x)).collect();
            seq.serialize_element(&l)?;
        }
        seq.end()
    }
}

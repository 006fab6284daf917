//! `nimbus info`: what is in a `.vdb` file, computed from the native fields and OpenVDB's own stats.

use crate::geom::Box3i;
use crate::grid::{FieldData, Grid};
use crate::mapping::Mapping;
use crate::vdb::{self, GridStats, VdbError};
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
    /// Smallest and largest active value (vector grids: length).
    pub value_range: Option<[f32; 2]>,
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

/// Read `path` and describe every grid.
pub fn describe(path: &Path) -> Result<FileReport, VdbError> {
    let file = vdb::read_file(path, None)?;
    Ok(FileReport {
        file: path.display().to_string(),
        grids: file.grids.iter().map(|(g, s)| report_grid(g, s)).collect(),
        skipped: file
            .skipped
            .into_iter()
            .map(|d| SkippedGrid {
                name: d.name,
                value_type: d.value_type,
            })
            .collect(),
    })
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

fn report_grid(g: &Grid, s: &GridStats) -> GridReport {
    let (bbox, range, (dense, uniform), tiles, edge) = match &g.field {
        FieldData::Float(f) => (
            f.active_bbox(),
            f.active_value_range(),
            f.block_counts(),
            f.chunk_tile_count(),
            f.block_size().edge(),
        ),
        FieldData::Vec3(f) => (
            f.active_bbox(),
            f.active_value_range(),
            f.block_counts(),
            f.chunk_tile_count(),
            f.block_size().edge(),
        ),
    };
    let m = g.mapping();
    let centre = if bbox.is_empty() {
        DVec3::ZERO
    } else {
        let (lo, hi) = bbox.cont_bounds();
        m.voxel_to_world((lo + hi) * 0.5)
    };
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
        index_bbox: (!bbox.is_empty()).then(|| [bbox.min.to_array(), bbox.max.to_array()]),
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
        transform: if m.is_linear() {
            "linear".into()
        } else {
            "frustum".into()
        },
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
                None => {
                    let _ = writeln!(o, "  value range:       no active values");
                }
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

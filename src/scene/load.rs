//! The loader: turns the grids a scene names into shared in-memory fields, reading each `.vdb`
//! grid at most once per [`Loader`] (a cache shared across the volumes of a scene and across the
//! renders of a `tradeoff` sweep). Named grids are read on their own through OpenVDB's per-grid
//! read; a volume without a grid name lists the file and reads only its first float grid.

use super::SceneError;
use crate::field::SparseField;
use crate::grid::{FieldData, Grid, GridClass};
use crate::vdb;
use glam::Vec3;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The voxels of a shared grid.
#[derive(Clone)]
pub enum SharedData {
    /// Scalar field.
    Float(Arc<SparseField<f32>>),
    /// Vector field.
    Vec3(Arc<SparseField<Vec3>>),
}

/// A grid whose field is shared (`Arc`) by every volume and render that uses it.
#[derive(Clone)]
pub struct SharedGrid {
    /// Grid name.
    pub name: String,
    /// Semantic class (fog volume, level set, ...).
    pub class: GridClass,
    /// The voxels.
    pub data: SharedData,
}

impl From<Grid> for SharedGrid {
    /// Move a grid's field behind an `Arc` (no copy of the voxels).
    fn from(g: Grid) -> Self {
        let data = match g.field {
            FieldData::Float(f) => SharedData::Float(Arc::new(f)),
            FieldData::Vec3(f) => SharedData::Vec3(Arc::new(f)),
        };
        SharedGrid { name: g.name, class: g.class, data }
    }
}

impl std::fmt::Debug for SharedGrid {
    /// Name, class, type and active voxels (not the voxels themselves).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let active = match &self.data {
            SharedData::Float(g) => g.active_voxel_count(),
            SharedData::Vec3(g) => g.active_voxel_count(),
        };
        write!(f, "SharedGrid({:?}, {}, {}, {active} active)", self.name, self.class.as_str(), self.value_type())
    }
}

impl SharedGrid {
    /// The scalar field, if this is a float grid.
    pub fn as_float(&self) -> Option<&Arc<SparseField<f32>>> {
        match &self.data {
            SharedData::Float(f) => Some(f),
            SharedData::Vec3(_) => None,
        }
    }
    /// The vector field, if this is a vec3 grid.
    pub fn as_vec3(&self) -> Option<&Arc<SparseField<Vec3>>> {
        match &self.data {
            SharedData::Vec3(f) => Some(f),
            SharedData::Float(_) => None,
        }
    }
    /// OpenVDB's name of the value type (`float`, `vec3s`).
    pub fn value_type(&self) -> &'static str {
        match self.data {
            SharedData::Float(_) => "float",
            SharedData::Vec3(_) => "vec3s",
        }
    }
}

/// The grids of one file read so far.
#[derive(Default)]
struct FileCache {
    grids: HashMap<String, Arc<SharedGrid>>,
    /// Name of the first float grid, once listed (`Some(None)`: the file has none).
    first_float: Option<Option<String>>,
}

/// Reads the grids scenes name, each at most once; see the module doc.
#[derive(Default)]
pub struct Loader {
    files: HashMap<PathBuf, FileCache>,
    derived: HashMap<(PathBuf, String, &'static str), Arc<SparseField<f32>>>,
    modeled: HashMap<String, Arc<SharedGrid>>,
    reads: usize,
}

/// The cache key of a file: its canonical path when it exists (so two spellings share an entry).
fn key(path: &Path) -> PathBuf {
    std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf())
}

impl Loader {
    /// An empty loader.
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of grid reads from `.vdb` files so far (a grid served from the cache does not count).
    pub fn reads(&self) -> usize {
        self.reads
    }

    /// Grid `name` of `path`, or its first float grid when `name` is `None`.
    ///
    /// Errors: the file cannot be read, the named grid does not exist, or (without a name) the file
    /// has no float grid (a [`SceneError::Volume`] naming the file).
    pub fn grid(&mut self, path: &Path, name: Option<&str>) -> Result<Arc<SharedGrid>, SceneError> {
        let k = key(path);
        let entry = self.files.entry(k).or_default();
        let name = match name {
            Some(n) => n.to_string(),
            None => {
                if entry.first_float.is_none() {
                    let listed = vdb::list_grids(path)?;
                    entry.first_float = Some(listed.into_iter().find(|d| d.value_type == "float").map(|d| d.name));
                }
                match entry.first_float.clone().flatten() {
                    Some(n) => n,
                    None => {
                        return Err(SceneError::Volume {
                            source_name: path.display().to_string(),
                            reason: "has no float grid to render".into(),
                        });
                    }
                }
            }
        };
        if let Some(g) = entry.grids.get(&name) {
            return Ok(g.clone());
        }
        let file = vdb::read_file(path, Some(std::slice::from_ref(&name)))?;
        self.reads += 1;
        let Some((g, _)) = file.grids.into_iter().find(|(g, _)| g.name == name) else {
            let ty = file.skipped.iter().find(|d| d.name == name).map_or("unknown".to_string(), |d| d.value_type.clone());
            return Err(SceneError::Volume {
                source_name: path.display().to_string(),
                reason: format!("grid '{name}' is of type {ty}: nimbus renders float and vec3s grids"),
            });
        };
        let g = Arc::new(SharedGrid::from(g));
        entry.grids.insert(name, g.clone());
        Ok(g)
    }

    /// A grid built by `make` (e.g. a modeled volume) under `key`, built once and shared after.
    pub fn built(&mut self, key: String, make: impl FnOnce() -> Result<SharedGrid, SceneError>) -> Result<Arc<SharedGrid>, SceneError> {
        if let Some(g) = self.modeled.get(&key) {
            return Ok(g.clone());
        }
        let g = Arc::new(make()?);
        self.modeled.insert(key, g.clone());
        Ok(g)
    }

    /// The grid built under `key`, if any.
    pub fn built_get(&self, key: &str) -> Option<Arc<SharedGrid>> {
        self.modeled.get(key).cloned()
    }

    /// A field derived from grid `name` of `path` by `what` (e.g. `sdf_to_fog`), computed once by
    /// `make` and shared afterwards.
    pub fn derived(
        &mut self,
        path: &Path,
        name: &str,
        what: &'static str,
        make: impl FnOnce() -> SparseField<f32>,
    ) -> Arc<SparseField<f32>> {
        self.derived.entry((key(path), name.to_string(), what)).or_insert_with(|| Arc::new(make())).clone()
    }
}

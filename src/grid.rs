//! `Grid`: a named native field with its class and metadata — what a `.vdb` grid becomes in nimbus.

use crate::field::SparseField;
use crate::mapping::Mapping;
use glam::{DVec3, IVec3, Vec3};

/// How a grid's values are meant, as OpenVDB's `class` metadata says.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
pub enum GridClass {
    /// Density-like values; active tiles inside, background 0 outside.
    FogVolume,
    /// Signed distance in world units, negative inside, in a narrow band of active voxels.
    LevelSet,
    /// Staggered (MAC) vector grid; kept for round trips, not interpreted.
    Staggered,
    /// No class given.
    Unknown,
}

impl GridClass {
    /// Name as printed by OpenVDB's tools (`fog volume`, `level set`, `unknown`).
    pub fn as_str(self) -> &'static str {
        match self {
            GridClass::FogVolume => "fog volume",
            GridClass::LevelSet => "level set",
            GridClass::Staggered => "staggered",
            GridClass::Unknown => "unknown",
        }
    }
}

/// A metadata value kept with a grid and written back to `.vdb`.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(untagged)]
pub enum MetaValue {
    /// Text.
    String(String),
    /// Boolean.
    Bool(bool),
    /// 32-bit integer.
    Int32(i32),
    /// 64-bit integer.
    Int64(i64),
    /// Single-precision float.
    Float(f32),
    /// Double-precision float.
    Double(f64),
    /// 32-bit integer 3-vector.
    Vec3i(IVec3),
    /// Single-precision 3-vector.
    Vec3s(Vec3),
    /// Double-precision 3-vector.
    Vec3d(DVec3),
}

/// The voxel data of a grid.
#[derive(Clone, Debug)]
pub enum FieldData {
    /// Scalar field (`float` in OpenVDB).
    Float(SparseField<f32>),
    /// Vector field (`vec3s` in OpenVDB).
    Vec3(SparseField<Vec3>),
}

/// A named sparse field with class and metadata.
#[derive(Clone, Debug)]
pub struct Grid {
    /// Grid name (unique within a file by convention, not enforced).
    pub name: String,
    /// Semantic class of the values.
    pub class: GridClass,
    /// The voxels.
    pub field: FieldData,
    /// OpenVDB vector type of a vec3 grid (`invariant`, `covariant`, …), kept for round trips.
    pub vector_type: Option<String>,
    /// User metadata other than name and class.
    pub metadata: Vec<(String, MetaValue)>,
}

impl Grid {
    /// A float grid with no metadata.
    pub fn float(name: impl Into<String>, class: GridClass, field: SparseField<f32>) -> Self {
        Grid {
            name: name.into(),
            class,
            field: FieldData::Float(field),
            vector_type: None,
            metadata: Vec::new(),
        }
    }

    /// A vec3 grid with no metadata.
    pub fn vec3(name: impl Into<String>, class: GridClass, field: SparseField<Vec3>) -> Self {
        Grid {
            name: name.into(),
            class,
            field: FieldData::Vec3(field),
            vector_type: None,
            metadata: Vec::new(),
        }
    }

    /// Value type as OpenVDB names it (`float`, `vec3s`).
    pub fn value_type(&self) -> &'static str {
        match &self.field {
            FieldData::Float(_) => "float",
            FieldData::Vec3(_) => "vec3s",
        }
    }

    /// The grid's mapping to world space.
    pub fn mapping(&self) -> &Mapping {
        match &self.field {
            FieldData::Float(f) => f.mapping(),
            FieldData::Vec3(f) => f.mapping(),
        }
    }

    /// The float field, if this is a scalar grid.
    pub fn as_float(&self) -> Option<&SparseField<f32>> {
        match &self.field {
            FieldData::Float(f) => Some(f),
            FieldData::Vec3(_) => None,
        }
    }

    /// Number of active voxels.
    pub fn active_voxel_count(&self) -> u64 {
        match &self.field {
            FieldData::Float(f) => f.active_voxel_count(),
            FieldData::Vec3(f) => f.active_voxel_count(),
        }
    }

    /// Heap bytes of the native field.
    pub fn memory_bytes(&self) -> usize {
        match &self.field {
            FieldData::Float(f) => f.memory_bytes(),
            FieldData::Vec3(f) => f.memory_bytes(),
        }
    }

    /// Background value as a 3-vector (scalars repeated).
    pub fn background3(&self) -> DVec3 {
        match &self.field {
            FieldData::Float(f) => DVec3::splat(f.background() as f64),
            FieldData::Vec3(f) => f.background().as_dvec3(),
        }
    }
}

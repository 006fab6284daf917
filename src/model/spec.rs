//! Primitives and model settings as scene data: a volume's `model` table (`docs/SCENE.md`).

use super::noise::{Fractal, FractalParams};
use super::primitive::{NoisePoint, Primitive, PyroclasticLine, PyroclasticPoint, Sphere};
use super::{ModelError, Resolution};
use glam::DVec3;
use serde::Deserialize;

/// One primitive of a model, as the scene file spells it (`type = "…"`).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum PrimitiveSpec {
    /// Constant density with a one-voxel filtered edge.
    Sphere {
        /// World centre.
        center: DVec3,
        /// Radius, world units.
        radius: f64,
        /// Density inside (default 1).
        density: Option<f64>,
    },
    /// fBm windowed by a sphere: `density · max(0, 1 − |p/r| + fbm)`.
    NoisePoint {
        /// World centre.
        center: DVec3,
        /// Radius, world units.
        radius: f64,
        /// Density scale (default 1).
        density: Option<f64>,
        /// The fractal (amplitude in radii).
        #[serde(default)]
        noise: FractalParams,
    },
    /// A sphere displaced by `|fbm|`: billowing, pyroclastic puffs.
    Pyroclastic {
        /// World centre.
        center: DVec3,
        /// Radius of the undisplaced sphere, world units.
        radius: f64,
        /// Density inside (default 1).
        density: Option<f64>,
        /// The displacement fractal (amplitude in radii; default amplitude 0.3).
        #[serde(default = "pyro_noise")]
        noise: FractalParams,
        /// Displace along the normal only (no overhangs; default false).
        #[serde(default)]
        displace_2d: bool,
    },
    /// A polyline with per-vertex radius and density, displaced by `|fbm|`.
    PyroclasticLine {
        /// Vertex positions (at least 2).
        points: Vec<DVec3>,
        /// Radius per vertex, or one for all.
        radius: Vec<f64>,
        /// Density per vertex, or one for all (default 1).
        #[serde(default)]
        density: Vec<f64>,
        /// The displacement fractal (amplitude in local radii; default amplitude 0.3).
        #[serde(default = "pyro_noise")]
        noise: FractalParams,
    },
}

fn pyro_noise() -> FractalParams {
    FractalParams { amplitude: 0.3, frequency: 2.0, ..FractalParams::default() }
}

/// A volume's model: primitives and how to rasterize them.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ModelSpec {
    /// Voxel edge, world units (or `resolution`).
    pub voxel_size: Option<f64>,
    /// Voxels along the longest axis of the primitives' bounds (default 128).
    pub resolution: Option<u32>,
    /// Memory limit of the buffer, MiB (default: half the machine's memory).
    pub max_memory_mib: Option<f64>,
    /// Cull primitives outside the render camera's view (default true), with this padding in
    /// fractions of the frame (default 0.1).
    pub cull: Option<bool>,
    /// Padding of the culling view, fraction of the frame.
    pub cull_padding: Option<f64>,
    /// The primitives (`[[volume.model.primitive]]`).
    #[serde(rename = "primitive", default)]
    pub primitives: Vec<PrimitiveSpec>,
}

fn check_pos(what: &str, key: &str, v: f64) -> Result<(), ModelError> {
    if v > 0.0 && v.is_finite() {
        Ok(())
    } else {
        Err(ModelError::Invalid(format!("{what}: {key} {v} must be positive and finite")))
    }
}

fn check_nonneg(what: &str, key: &str, v: f64) -> Result<(), ModelError> {
    if v >= 0.0 && v.is_finite() {
        Ok(())
    } else {
        Err(ModelError::Invalid(format!("{what}: {key} {v} must be finite and ≥ 0")))
    }
}

fn check_point(what: &str, key: &str, p: DVec3) -> Result<(), ModelError> {
    if p.is_finite() { Ok(()) } else { Err(ModelError::Invalid(format!("{what}: {key} {p} must be finite"))) }
}

fn fractal(what: &str, p: FractalParams) -> Result<Fractal, ModelError> {
    Fractal::new(p).map_err(|e| ModelError::Invalid(format!("{what}: {e}")))
}

impl PrimitiveSpec {
    /// The primitive's kind as the scene spells it.
    pub fn kind(&self) -> &'static str {
        match self {
            PrimitiveSpec::Sphere { .. } => "sphere",
            PrimitiveSpec::NoisePoint { .. } => "noise_point",
            PrimitiveSpec::Pyroclastic { .. } => "pyroclastic",
            PrimitiveSpec::PyroclasticLine { .. } => "pyroclastic_line",
        }
    }

    /// The primitive, checked; `what` names it in errors (e.g. `primitive 2 (pyroclastic)`).
    pub fn build(&self, what: &str) -> Result<Box<dyn Primitive>, ModelError> {
        Ok(match self {
            PrimitiveSpec::Sphere { center, radius, density } => {
                check_point(what, "center", *center)?;
                check_pos(what, "radius", *radius)?;
                let density = density.unwrap_or(1.0);
                check_nonneg(what, "density", density)?;
                Box::new(Sphere { centre: *center, radius: *radius, density })
            }
            PrimitiveSpec::NoisePoint { center, radius, density, noise } => {
                check_point(what, "center", *center)?;
                check_pos(what, "radius", *radius)?;
                let density = density.unwrap_or(1.0);
                check_nonneg(what, "density", density)?;
                Box::new(NoisePoint { centre: *center, radius: *radius, density, noise: fractal(what, *noise)? })
            }
            PrimitiveSpec::Pyroclastic { center, radius, density, noise, displace_2d } => {
                check_point(what, "center", *center)?;
                check_pos(what, "radius", *radius)?;
                let density = density.unwrap_or(1.0);
                check_nonneg(what, "density", density)?;
                Box::new(PyroclasticPoint { centre: *center, radius: *radius, density, noise: fractal(what, *noise)?, displace_2d: *displace_2d })
            }
            PrimitiveSpec::PyroclasticLine { points, radius, density, noise } => {
                let n = points.len();
                let per = |v: &Vec<f64>, key: &str, default: f64| -> Result<Vec<f64>, ModelError> {
                    match v.len() {
                        0 => Ok(vec![default; n]),
                        1 => Ok(vec![v[0]; n]),
                        k if k == n => Ok(v.clone()),
                        k => Err(ModelError::Invalid(format!("{what}: {key} has {k} values for {n} points (give 1 or {n})"))),
                    }
                };
                if radius.is_empty() {
                    return Err(ModelError::Invalid(format!("{what}: radius is missing")));
                }
                let (r, d) = (per(radius, "radius", 1.0)?, per(density, "density", 1.0)?);
                let verts = points.iter().zip(r).zip(d).map(|((p, r), d)| (*p, r, d)).collect();
                Box::new(PyroclasticLine::new(verts, fractal(what, *noise)?).map_err(|e| ModelError::Invalid(format!("{what}: {e}")))?)
            }
        })
    }
}

impl ModelSpec {
    /// The resolution to rasterize at (`voxel_size`, else `resolution`, else 128 voxels).
    pub fn resolution(&self) -> Result<Resolution, ModelError> {
        match (self.voxel_size, self.resolution) {
            (Some(_), Some(_)) => Err(ModelError::Invalid("model: give voxel_size or resolution, not both".into())),
            (Some(h), None) => Ok(Resolution::VoxelSize(h)),
            (None, r) => Ok(Resolution::LongestAxis(r.unwrap_or(128))),
        }
    }

    /// Memory limit in bytes: `max_memory_mib`, else half the machine's memory (8 GiB when it
    /// cannot be read).
    pub fn max_memory(&self) -> Result<u64, ModelError> {
        match self.max_memory_mib {
            Some(m) if m > 0.0 && m.is_finite() => Ok((m * (1u64 << 20) as f64) as u64),
            Some(m) => Err(ModelError::Invalid(format!("model: max_memory_mib {m} must be positive and finite"))),
            None => Ok(default_max_memory()),
        }
    }
}

/// Half of `MemTotal` from `/proc/meminfo`, or 8 GiB.
pub fn default_max_memory() -> u64 {
    std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|t| t.lines().find(|l| l.starts_with("MemTotal:")).and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok()))
        .map_or(8 << 30, |kib| kib * 1024 / 2)
}

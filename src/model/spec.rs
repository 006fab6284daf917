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
    /// Points from a PLY or CSV file, splatted (mass per point = its `density`, default 1, times
    /// `mass`; density in the buffer = mass / voxel volume).
    Points {
        /// The point file: `.ply`, `.csv` or an OpenVDB `.vdb` PointDataGrid (relative paths are
        /// relative to the scene file).
        file: std::path::PathBuf,
        /// The PointDataGrid to read from a `.vdb` file (default `points`).
        grid: Option<String>,
        /// Radius, world units, of points without a `pscale` (default 0: no sphere).
        point_radius: Option<f64>,
        /// `nearest` or `trilinear` (default).
        filter: Option<String>,
        /// Motion smear over this shutter duration in seconds along each point's `v` (default 0).
        shutter_seconds: Option<f64>,
        /// Mass multiplier (default 1).
        mass: Option<f64>,
    },
    /// Points scattered in (or on) a sphere, displaced by vector noise, mass modulated by scalar
    /// noise, splatted.
    SphereInstancer {
        /// World centre.
        center: DVec3,
        /// Radius, world units.
        radius: f64,
        /// Number of points.
        count: u64,
        /// On the surface instead of in the volume (default false).
        #[serde(default)]
        surface: bool,
        /// Total mass of the points (default 1); each point gets total / count before modulation.
        mass: Option<f64>,
        /// Scatter seed (default 0).
        #[serde(default)]
        seed: u64,
        /// Vector displacement noise (amplitude in radii); none by default.
        displacement: Option<FractalParams>,
        /// Mass modulation noise: mass × max(0, 1 + noise); none by default.
        modulation: Option<FractalParams>,
        /// `nearest` or `trilinear` (default).
        filter: Option<String>,
        /// Velocity of every point, world units per second (default 0).
        velocity: Option<DVec3>,
        /// Motion smear over this shutter duration in seconds along the velocity (default 0).
        shutter_seconds: Option<f64>,
        /// Radius of every point, world units: splatted as a sphere (default 0: the filter).
        point_radius: Option<f64>,
    },
    /// Points scattered along a polyline with a radius per vertex, displaced by vector noise (in
    /// local radii), mass modulated by scalar noise, splatted.
    CurveInstancer {
        /// Vertex positions (at least 2).
        points: Vec<DVec3>,
        /// Radius per vertex, or one for all.
        radius: Vec<f64>,
        /// Number of points.
        count: u64,
        /// Total mass of the points (default 1); each point gets total / count before modulation.
        mass: Option<f64>,
        /// Scatter seed (default 0).
        #[serde(default)]
        seed: u64,
        /// Vector displacement noise (amplitude in local radii); none by default.
        displacement: Option<FractalParams>,
        /// Mass modulation noise: mass × max(0, 1 + noise); none by default.
        modulation: Option<FractalParams>,
        /// `nearest` or `trilinear` (default).
        filter: Option<String>,
        /// Velocity of every point, world units per second (default 0).
        velocity: Option<DVec3>,
        /// Motion smear over this shutter duration in seconds along the velocity (default 0).
        shutter_seconds: Option<f64>,
        /// Radius of every point, world units: splatted as a sphere (default 0: the filter).
        point_radius: Option<f64>,
    },
    /// Points scattered on a triangle mesh (OBJ), area-weighted, in a shell of `thickness` along
    /// the normals, displaced by vector noise (world units), mass modulated by scalar noise.
    SurfaceInstancer {
        /// The OBJ mesh (relative paths are relative to the scene file).
        mesh: std::path::PathBuf,
        /// Thickness of the shell, world units (default 0: on the surface).
        thickness: Option<f64>,
        /// Number of points.
        count: u64,
        /// Total mass of the points (default 1); each point gets total / count before modulation.
        mass: Option<f64>,
        /// Scatter seed (default 0).
        #[serde(default)]
        seed: u64,
        /// Vector displacement noise (amplitude in world units); none by default.
        displacement: Option<FractalParams>,
        /// Mass modulation noise: mass × max(0, 1 + noise); none by default.
        modulation: Option<FractalParams>,
        /// `nearest` or `trilinear` (default).
        filter: Option<String>,
        /// Velocity of every point, world units per second (default 0).
        velocity: Option<DVec3>,
        /// Motion smear over this shutter duration in seconds along the velocity (default 0).
        shutter_seconds: Option<f64>,
        /// Radius of every point, world units: splatted as a sphere (default 0: the filter).
        point_radius: Option<f64>,
    },
    /// A triangle mesh (OBJ) converted to a level set at the model's voxel size, its surface
    /// displaced by `|fbm|` (amplitude in world units), as fog.
    LevelSet {
        /// The OBJ mesh (relative paths are relative to the scene file).
        mesh: std::path::PathBuf,
        /// Density inside (default 1).
        density: Option<f64>,
        /// The displacement fractal (amplitude in world units; default none).
        #[serde(default = "no_noise")]
        noise: FractalParams,
        /// World length of one noise-space unit (default 1).
        noise_scale: Option<f64>,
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

fn no_noise() -> FractalParams {
    FractalParams { amplitude: 0.0, ..FractalParams::default() }
}

fn pyro_noise() -> FractalParams {
    FractalParams { amplitude: 0.3, frequency: 2.0, ..FractalParams::default() }
}

/// Where a model's voxels lie.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum ModelLattice {
    /// Voxel `i` covers `[i·h, (i + 1)·h)` (the default).
    World,
    /// The voxels of the model's `.vdb` points files (all on one uniform transform).
    Points,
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
    /// Rasterize into a frustum buffer tied to the render camera (`[volume.model.frustum]`)
    /// instead of a uniform one.
    pub frustum: Option<super::frustum::FrustumSpec>,
    /// `"points"`: the buffer's voxels are the `.vdb` points file's (its voxel size, voxel
    /// centres on its index points), so the splat bins by the file's leaves instead of sorting.
    pub lattice: Option<ModelLattice>,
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
            PrimitiveSpec::Points { .. } => "points",
            PrimitiveSpec::LevelSet { .. } => "level_set",
            PrimitiveSpec::SphereInstancer { .. } => "sphere_instancer",
            PrimitiveSpec::CurveInstancer { .. } => "curve_instancer",
            PrimitiveSpec::SurfaceInstancer { .. } => "surface_instancer",
        }
    }

    /// The file the primitive reads (point file or mesh), for resolving relative paths.
    pub fn file_mut(&mut self) -> Option<&mut std::path::PathBuf> {
        match self {
            PrimitiveSpec::Points { file, .. } | PrimitiveSpec::LevelSet { mesh: file, .. } | PrimitiveSpec::SurfaceInstancer { mesh: file, .. } => Some(file),
            _ => None,
        }
    }

    /// Every fractal of the primitive (its noise, displacement and modulation), for sweeps.
    pub fn noises_mut(&mut self) -> Vec<&mut FractalParams> {
        match self {
            PrimitiveSpec::Sphere { .. } | PrimitiveSpec::Points { .. } => Vec::new(),
            PrimitiveSpec::NoisePoint { noise, .. }
            | PrimitiveSpec::Pyroclastic { noise, .. }
            | PrimitiveSpec::PyroclasticLine { noise, .. }
            | PrimitiveSpec::LevelSet { noise, .. } => vec![noise],
            PrimitiveSpec::SphereInstancer { displacement, modulation, .. }
            | PrimitiveSpec::CurveInstancer { displacement, modulation, .. }
            | PrimitiveSpec::SurfaceInstancer { displacement, modulation, .. } => displacement.iter_mut().chain(modulation.iter_mut()).collect(),
        }
    }

    /// The splat filter of a point primitive (`None` for the others).
    pub fn filter_mut(&mut self) -> Option<&mut Option<String>> {
        match self {
            PrimitiveSpec::Points { filter, .. }
            | PrimitiveSpec::SphereInstancer { filter, .. }
            | PrimitiveSpec::CurveInstancer { filter, .. }
            | PrimitiveSpec::SurfaceInstancer { filter, .. } => Some(filter),
            _ => None,
        }
    }

    /// True for primitives that make points to splat rather than a density function.
    pub fn is_points(&self) -> bool {
        matches!(
            self,
            PrimitiveSpec::Points { .. } | PrimitiveSpec::SphereInstancer { .. } | PrimitiveSpec::CurveInstancer { .. } | PrimitiveSpec::SurfaceInstancer { .. }
        )
    }

    /// The points of a point primitive (read or scattered), the filter and the smear, checked;
    /// `base` resolves relative files.
    pub fn points(&self, what: &str, base: &std::path::Path) -> Result<(super::PointCloud, super::SplatFilter, f64), ModelError> {
        let inv = |m: String| ModelError::Invalid(format!("{what}: {m}"));
        let filter = |f: &Option<String>| f.as_deref().unwrap_or("trilinear").parse::<super::SplatFilter>().map_err(inv);
        // A default radius fills `pscale` where the points have none.
        let radius = |pc: &mut super::PointCloud, r: &Option<f64>| -> Result<(), ModelError> {
            if let Some(r) = *r {
                check_nonneg(what, "point_radius", r)?;
                if pc.pscale.is_none() && r > 0.0 {
                    pc.pscale = Some(vec![r; pc.p.len()]);
                }
            }
            Ok(())
        };
        let common = |sh: &Option<f64>, v: &Option<DVec3>, mass: &Option<f64>, count: u64| -> Result<(f64, DVec3, f64), ModelError> {
            let sh = sh.unwrap_or(0.0);
            check_nonneg(what, "shutter_seconds", sh)?;
            let velocity = v.unwrap_or(DVec3::ZERO);
            check_point(what, "velocity", velocity)?;
            let total = mass.unwrap_or(1.0);
            check_nonneg(what, "mass", total)?;
            if count == 0 || count > super::instance::MAX_POINTS {
                return Err(inv(format!("count {count}: must be 1 to {}", super::instance::MAX_POINTS)));
            }
            Ok((sh, velocity, total / count as f64))
        };
        let noise = |p: &Option<FractalParams>| p.map(|p| fractal(what, p)).transpose();
        match self {
            PrimitiveSpec::Points { .. } => {
                let f = self.point_file(what, base)?;
                Ok((f.cloud, f.filter, f.shutter_seconds))
            }
            PrimitiveSpec::SphereInstancer { center, radius: r, count, surface, mass, seed, displacement, modulation, filter: fl, velocity, shutter_seconds, point_radius } => {
                check_point(what, "center", *center)?;
                check_pos(what, "radius", *r)?;
                let (sh, velocity, m) = common(shutter_seconds, velocity, mass, *count)?;
                let inst = super::SphereInstancer {
                    centre: *center,
                    radius: *r,
                    count: *count,
                    surface: *surface,
                    mass: m,
                    seed: *seed,
                    displacement: noise(displacement)?,
                    modulation: noise(modulation)?,
                    velocity,
                };
                let mut pc = inst.points().map_err(inv)?;
                radius(&mut pc, point_radius)?;
                Ok((pc, filter(fl)?, sh))
            }
            PrimitiveSpec::CurveInstancer { points, radius: r, count, mass, seed, displacement, modulation, filter: fl, velocity, shutter_seconds, point_radius } => {
                let (sh, velocity, m) = common(shutter_seconds, velocity, mass, *count)?;
                let n = points.len();
                let radii = match r.len() {
                    0 => return Err(inv("radius is missing".into())),
                    1 => vec![r[0]; n],
                    k if k == n => r.clone(),
                    k => return Err(inv(format!("radius has {k} values for {n} points (give 1 or {n})"))),
                };
                let inst = super::CurveInstancer {
                    vertices: points.clone(),
                    radius: radii,
                    count: *count,
                    mass: m,
                    seed: *seed,
                    displacement: noise(displacement)?,
                    modulation: noise(modulation)?,
                    velocity,
                };
                let mut pc = inst.points().map_err(inv)?;
                radius(&mut pc, point_radius)?;
                Ok((pc, filter(fl)?, sh))
            }
            PrimitiveSpec::SurfaceInstancer { mesh, thickness, count, mass, seed, displacement, modulation, filter: fl, velocity, shutter_seconds, point_radius } => {
                let (sh, velocity, m) = common(shutter_seconds, velocity, mass, *count)?;
                let thickness = thickness.unwrap_or(0.0);
                check_nonneg(what, "thickness", thickness)?;
                let path = if mesh.is_relative() { base.join(mesh) } else { mesh.clone() };
                let obj = crate::mesh::load_obj(&path, &crate::mesh::ObjOptions::default()).map_err(|e| inv(e.to_string()))?;
                let inst = super::SurfaceInstancer {
                    mesh: obj.mesh,
                    thickness,
                    count: *count,
                    mass: m,
                    seed: *seed,
                    displacement: noise(displacement)?,
                    modulation: noise(modulation)?,
                    velocity,
                };
                let mut pc = inst.points().map_err(|e| inv(format!("{}: {e}", path.display())))?;
                radius(&mut pc, point_radius)?;
                Ok((pc, filter(fl)?, sh))
            }
            _ => Err(inv("not a point primitive".into())),
        }
    }

    /// The points of a `points` primitive (read, checked, `mass` and `point_radius` applied) with
    /// its filter and smear and, for a `.vdb` file, the file's leaf runs and lattice (what
    /// [`super::splat_mass_runs`] needs to skip re-sorting the points).
    pub fn point_file(&self, what: &str, base: &std::path::Path) -> Result<PointFile, ModelError> {
        let inv = |m: String| ModelError::Invalid(format!("{what}: {m}"));
        let PrimitiveSpec::Points { file, grid, point_radius, filter: fl, shutter_seconds, mass } = self else {
            return Err(inv("not a points primitive".into()));
        };
        let path = if file.is_relative() { base.join(file) } else { file.clone() };
        let is_vdb = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("vdb"));
        if grid.is_some() && !is_vdb {
            return Err(inv(format!("grid = {grid:?} applies to .vdb point files only, not {}", path.display())));
        }
        let (mut pc, vdb) = if is_vdb {
            let (pc, runs, lattice) = read_vdb_points(&path, grid.as_deref().unwrap_or("points")).map_err(inv)?;
            (pc, Some((runs, lattice)))
        } else {
            (super::load_points(&path).map_err(|e| inv(e.to_string()))?, None)
        };
        let k = mass.unwrap_or(1.0);
        check_nonneg(what, "mass", k)?;
        let sh = shutter_seconds.unwrap_or(0.0);
        check_nonneg(what, "shutter_seconds", sh)?;
        pc.validate(&path.display().to_string()).map_err(inv)?;
        if k != 1.0 {
            let m = pc.density.get_or_insert_with(|| vec![1.0; pc.p.len()]);
            m.iter_mut().for_each(|x| *x *= k);
        }
        if let Some(r) = *point_radius {
            check_nonneg(what, "point_radius", r)?;
            if pc.pscale.is_none() && r > 0.0 {
                pc.pscale = Some(vec![r; pc.p.len()]);
            }
        }
        let filter = fl.as_deref().unwrap_or("trilinear").parse::<super::SplatFilter>().map_err(inv)?;
        let (runs, lattice) = vdb.map_or((None, None), |(r, l)| (Some(r), l));
        Ok(PointFile { path, cloud: pc, filter, shutter_seconds: sh, runs, lattice })
    }

    /// The primitive, checked, for a buffer of voxel size `voxel` when known (a level set needs it);
    /// `what` names it in errors (e.g. `primitive 2 (pyroclastic)`). Point primitives are not
    /// density functions: see [`PrimitiveSpec::points`].
    pub fn build(&self, what: &str, voxel: Option<f64>) -> Result<Box<dyn Primitive>, ModelError> {
        Ok(match self {
            PrimitiveSpec::LevelSet { mesh, density, noise, noise_scale } => {
                let inv = |m: String| ModelError::Invalid(format!("{what}: {m}"));
                let h = voxel.ok_or_else(|| inv("a level-set primitive needs the model's voxel_size (not resolution)".into()))?;
                let density = density.unwrap_or(1.0);
                check_nonneg(what, "density", density)?;
                let scale = noise_scale.unwrap_or(1.0);
                check_pos(what, "noise_scale", scale)?;
                let noise = fractal(what, *noise)?;
                let obj = crate::mesh::load_obj(mesh, &crate::mesh::ObjOptions::default()).map_err(|e| inv(e.to_string()))?;
                // Outside band: the displacement plus two voxels; inside: the same (deeper is 1).
                let band = (noise.max_amplitude() / h).ceil() + 2.0;
                let ls = crate::levelset::mesh_to_level_set(&obj.mesh, &crate::levelset::LevelSetParams::with_voxel_size(h).bands(band, band))
                    .map_err(|e| inv(e.to_string()))?;
                Box::new(super::primitive::LevelSetPrimitive::new(ls.into_field(), density, noise, scale).map_err(inv)?)
            }
            PrimitiveSpec::Points { .. } | PrimitiveSpec::SphereInstancer { .. } | PrimitiveSpec::CurveInstancer { .. } | PrimitiveSpec::SurfaceInstancer { .. } => {
                return Err(ModelError::Invalid(format!("{what}: a point primitive is splatted, not rasterized")));
            }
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

/// A `points` primitive's points as [`PrimitiveSpec::point_file`] reads them.
#[derive(Clone, Debug)]
pub struct PointFile {
    /// The file read.
    pub path: std::path::PathBuf,
    /// The points, `mass` and `point_radius` applied.
    pub cloud: super::PointCloud,
    /// The splat filter.
    pub filter: super::SplatFilter,
    /// The smear's shutter, seconds.
    pub shutter_seconds: f64,
    /// A `.vdb` file's leaf runs (its points in leaf order).
    pub runs: Option<super::LeafRuns>,
    /// A `.vdb` file's lattice when its transform is a uniform scale (+ translation).
    pub lattice: Option<crate::vdb::points::PointLattice>,
}

/// A PointDataGrid's points through the OpenVDB bridge, with `v`, `pscale`, `density`, `Cd`
/// (widened to f64 by the shim), its leaf runs and its lattice.
fn read_vdb_points(path: &std::path::Path, grid: &str) -> Result<(super::PointCloud, super::LeafRuns, Option<crate::vdb::points::PointLattice>), String> {
    let vp = crate::vdb::points::read_points_f64(path, grid).map_err(|e| e.to_string())?;
    let pc = super::PointCloud { p: vp.p, v: vp.v, pscale: vp.pscale, density: vp.density, cd: vp.cd };
    Ok((pc, super::LeafRuns { origins: vp.leaves.origins, first: vp.leaves.first }, vp.lattice))
}

/// Half of `MemTotal` from `/proc/meminfo`, or 8 GiB.
pub fn default_max_memory() -> u64 {
    std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|t| t.lines().find(|l| l.starts_with("MemTotal:")).and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok()))
        .map_or(8 << 30, |kib| kib * 1024 / 2)
}

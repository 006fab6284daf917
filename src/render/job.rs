//! `nimbus render`: a render job built from command-line options and/or a TOML scene file.
//!
//! A [`RenderJob`] loads its volumes (OpenVDB float grids; level sets become opaque
//! [`LevelSetSurface`]s, or fog through [`crate::levelset::sdf_to_fog`] with `render_as = "fog"` /
//! `--as-fog`), places the camera (by default framing the active voxels'
//! world bounding box), renders with a progress bar over tiles and writes the EXR (and optional PNG
//! preview) atomically. Every check happens before anything is written, so a failed job leaves no
//! output file. The scene-file format is described in `docs/SCENE.md`, the options in
//! `docs/RENDER.md`.

use super::lighting::MAX_DSM_RESOLUTION;
use super::{
    LevelSetSurface, Light, LightingStats, LightingStrategy, Material, PhaseFunction, Ray, RayGenerator,
    RenderError, RenderSettings, Scene, SurfaceShader, VoxelVolume, render_with_stats,
};
use crate::camera::{Camera, Projection};
use crate::field::Interpolation;
use crate::grid::GridClass;
use crate::levelset::sdf_to_fog;
use crate::mapping::MappingError;
use crate::vdb::{self, VdbError};
use glam::{DMat4, DVec3};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Errors of a render job, each naming what it was about.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    /// The scene file could not be read.
    #[error("cannot read scene file {path}: {source}")]
    SceneIo {
        /// The scene file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The scene file is not valid TOML or does not match the scene schema.
    #[error("{path}:{line}:{column}: {message}")]
    SceneSyntax {
        /// The scene file.
        path: PathBuf,
        /// 1-based line of the error.
        line: usize,
        /// 1-based column of the error.
        column: usize,
        /// What is wrong.
        message: String,
    },
    /// Reading a `.vdb` failed (missing file, unknown grid, ...).
    #[error(transparent)]
    Vdb(#[from] VdbError),
    /// A volume cannot be rendered (no float grid, no active voxels, frustum mapping, ...).
    #[error("{file}: {reason}")]
    Volume {
        /// The `.vdb` file.
        file: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The camera cannot be built from the options.
    #[error("camera: {0}")]
    Camera(#[from] MappingError),
    /// An option or scene value is out of range.
    #[error("{0}")]
    Invalid(String),
    /// Building the scene, rendering or writing an image failed.
    #[error(transparent)]
    Render(#[from] RenderError),
    /// The thread pool could not be built.
    #[error("cannot build a thread pool: {0}")]
    Threads(String),
}

fn invalid(msg: impl Into<String>) -> JobError {
    JobError::Invalid(msg.into())
}

/// Parse `N` comma-separated finite-or-not floats (NaN is parsed; ranges are checked later).
fn parse_floats(s: &str, counts: &[usize]) -> Result<Vec<f64>, String> {
    let v: Result<Vec<f64>, _> = s.split(',').map(|t| t.trim().parse::<f64>()).collect();
    let v = v.map_err(|e| format!("'{s}': {e}"))?;
    if !counts.contains(&v.len()) {
        let want: Vec<String> = counts.iter().map(|c| c.to_string()).collect();
        return Err(format!("'{s}': expected {} comma-separated numbers", want.join(" or ")));
    }
    Ok(v)
}

/// Parse `X,Y,Z` into a vector.
pub fn parse_vec3(s: &str) -> Result<DVec3, String> {
    let v = parse_floats(s, &[3])?;
    Ok(DVec3::new(v[0], v[1], v[2]))
}

/// Parse `WxH` into a width and height in pixels (0 is accepted here and rejected when rendering).
pub fn parse_res(s: &str) -> Result<[u32; 2], String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(|| format!("'{s}': expected WxH, e.g. 640x480"))?;
    let p = |t: &str| t.trim().parse::<u32>().map_err(|e| format!("'{s}': {e}"));
    Ok([p(w)?, p(h)?])
}

/// Parse `X,Y,Z[,R,G,B]`: a vector and an optional colour.
pub fn parse_light(s: &str) -> Result<(DVec3, Option<DVec3>), String> {
    let v = parse_floats(s, &[3, 6])?;
    let c = (v.len() == 6).then(|| DVec3::new(v[3], v[4], v[5]));
    Ok((DVec3::new(v[0], v[1], v[2]), c))
}

/// Parse a phase function: `iso`, `hg:G`, `dhg:G1,G2,W` or `schlick:K`.
pub fn parse_phase(s: &str) -> Result<PhaseFunction, String> {
    let (name, rest) = s.split_once(':').unwrap_or((s, ""));
    let nums = |n: usize| parse_floats(rest, &[n]);
    let r = match name.trim() {
        "iso" | "isotropic" if rest.is_empty() => Ok(PhaseFunction::Isotropic),
        "hg" => PhaseFunction::henyey_greenstein(nums(1)?[0]),
        "dhg" => {
            let v = nums(3)?;
            PhaseFunction::double_henyey_greenstein(v[0], v[1], v[2])
        }
        "schlick" => PhaseFunction::schlick(nums(1)?[0]),
        _ => return Err(format!("'{s}': expected iso, hg:G, dhg:G1,G2,W or schlick:K")),
    };
    r.map_err(|e| format!("'{s}': {e}"))
}

/// Parse an interpolation name: `nearest`, `trilinear` or `cubic`.
pub fn parse_interp(s: &str) -> Result<Interpolation, String> {
    Interpolation::from_name(s.trim()).ok_or_else(|| format!("'{s}': expected nearest, trilinear or cubic"))
}

/// Camera section of a scene file (all optional; see `docs/SCENE.md`).
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// `persp` (default) or `ortho`.
    pub projection: Option<String>,
    /// Camera position (world units).
    pub translate: Option<DVec3>,
    /// Camera rotation about X, then Y, then Z (degrees), as vdb_render's `-rotate`.
    pub rotate: Option<DVec3>,
    /// Point the camera looks at (overrides `rotate`).
    pub lookat: Option<DVec3>,
    /// Up vector used with `lookat` (default 0,1,0).
    pub up: Option<DVec3>,
    /// Horizontal field of view in degrees.
    pub fov: Option<f64>,
    /// Focal length in mm (with `aperture`, instead of `fov`).
    pub focal: Option<f64>,
    /// Horizontal aperture in mm (default 41.2, as vdb_render).
    pub aperture: Option<f64>,
    /// Orthographic frame width in world units.
    pub frame: Option<f64>,
    /// Near clip depth along the view axis (world units, default 0.001).
    pub near: Option<f64>,
    /// Far clip depth along the view axis (world units, default 3.4e38).
    pub far: Option<f64>,
}

/// A light of a scene file.
#[derive(Clone, Debug, Deserialize)]
#[serde(tag = "type", rename_all = "lowercase", deny_unknown_fields)]
pub enum LightSpec {
    /// Distant light: `direction` toward the light, `color` = irradiance.
    Distant {
        /// World direction toward the light.
        direction: DVec3,
        /// Irradiance RGB (default 1,1,1).
        color: Option<DVec3>,
        /// Lighting strategy of this light: `brute`, `voxel` or `dsm` (default: `[render] lighting`).
        lighting: Option<String>,
        /// Voxel-lighting scale or deep-shadow-map resolution of this light.
        lighting_res: Option<f64>,
        /// Deep-shadow-map compression tolerance of this light.
        dsm_tolerance: Option<f64>,
    },
    /// Point light: `position`, `color` = radiant intensity.
    Point {
        /// World position.
        position: DVec3,
        /// Intensity RGB (default 1,1,1).
        color: Option<DVec3>,
        /// Lighting strategy of this light: `brute`, `voxel` or `dsm` (default: `[render] lighting`).
        lighting: Option<String>,
        /// Voxel-lighting scale or deep-shadow-map resolution of this light.
        lighting_res: Option<f64>,
        /// Deep-shadow-map compression tolerance of this light.
        dsm_tolerance: Option<f64>,
    },
    /// Spot light shining along `axis` with a cone half-angle and soft edge in degrees.
    Spot {
        /// World position.
        position: DVec3,
        /// Direction the spot shines along.
        axis: DVec3,
        /// Intensity RGB on the axis (default 1,1,1).
        color: Option<DVec3>,
        /// Cone half-angle, degrees.
        cone_angle: f64,
        /// Soft edge width, degrees (default 0).
        soft_edge: Option<f64>,
        /// Lighting strategy of this light: `brute`, `voxel` or `dsm` (default: `[render] lighting`).
        lighting: Option<String>,
        /// Voxel-lighting scale or deep-shadow-map resolution of this light.
        lighting_res: Option<f64>,
        /// Deep-shadow-map compression tolerance of this light.
        dsm_tolerance: Option<f64>,
    },
}

impl LightSpec {
    /// The light's own `lighting`, `lighting_res` and `dsm_tolerance` keys.
    pub fn lighting_keys_mut(&mut self) -> (&mut Option<String>, &mut Option<f64>, &mut Option<f64>) {
        match self {
            LightSpec::Distant { lighting, lighting_res, dsm_tolerance, .. }
            | LightSpec::Point { lighting, lighting_res, dsm_tolerance, .. }
            | LightSpec::Spot { lighting, lighting_res, dsm_tolerance, .. } => (lighting, lighting_res, dsm_tolerance),
        }
    }
    /// The light's own `lighting`, `lighting_res` and `dsm_tolerance` keys.
    pub fn lighting_keys(&self) -> (Option<&str>, Option<f64>, Option<f64>) {
        match self {
            LightSpec::Distant { lighting, lighting_res, dsm_tolerance, .. }
            | LightSpec::Point { lighting, lighting_res, dsm_tolerance, .. }
            | LightSpec::Spot { lighting, lighting_res, dsm_tolerance, .. } => {
                (lighting.as_deref(), *lighting_res, *dsm_tolerance)
            }
        }
    }
}

/// Material of a volume (all optional; coefficients per world unit at density 1).
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialSpec {
    /// Absorption σa RGB per world unit (default 0.1 per voxel, i.e. 0.1 / voxel size).
    pub absorb: Option<DVec3>,
    /// Scattering σs RGB per world unit (default 1.5 per voxel, i.e. 1.5 / voxel size).
    pub scatter: Option<DVec3>,
    /// Emission RGB per world unit at density 1 (default 0).
    pub emission: Option<DVec3>,
    /// Density multiplier (default 1).
    pub density_mult: Option<f64>,
    /// Phase function: `iso`, `hg:G`, `dhg:G1,G2,W` or `schlick:K` (default iso).
    pub phase: Option<String>,
}

/// Scale of a volume: one number or one per axis.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(untagged)]
pub enum ScaleSpec {
    /// Uniform scale.
    Uniform(f64),
    /// Per-axis scale.
    Axes(DVec3),
}

/// Check a surface shader name (`diffuse`, `headlight`, `matte`, `normal`, `position`).
pub fn parse_shader(s: &str) -> Result<String, String> {
    SurfaceShader::from_name(s, DVec3::ONE).map(|_| s.to_string())
}

/// A volume of a scene file.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VolumeSpec {
    /// `.vdb` file (relative paths are relative to the scene file).
    pub file: PathBuf,
    /// Grid name (default: the first float grid).
    pub grid: Option<String>,
    /// Translation applied after the grid's own mapping (world units).
    pub translate: Option<DVec3>,
    /// Rotation about X, then Y, then Z (degrees) applied after the grid's mapping.
    pub rotate: Option<DVec3>,
    /// Scale applied after the grid's mapping (about the world origin).
    pub scale: Option<ScaleSpec>,
    /// Optical properties (volumes rendered as fog).
    #[serde(default)]
    pub material: MaterialSpec,
    /// Sampling of the grid: `nearest`, `trilinear` (default) or `cubic` (monotonic).
    pub interpolation: Option<String>,
    /// `surface` (the default for level sets) or `fog` (level sets through sdf_to_fog).
    pub render_as: Option<String>,
    /// Surface shader: `diffuse` (default), `headlight`, `matte`, `normal` or `position`.
    pub shader: Option<String>,
    /// Isovalue of the surface, in the grid's value units (world units of the stored distances).
    pub isovalue: Option<f64>,
    /// Surface colour, linear RGB (default 1,1,1).
    pub color: Option<DVec3>,
}

/// Render settings of a scene file (all optional).
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenderSpec {
    /// Image size `[width, height]` in pixels (default 640×360).
    pub res: Option<[u32; 2]>,
    /// Camera-ray step in world units.
    pub step: Option<f64>,
    /// Camera-ray step in voxels of the finest volume (default 1).
    pub step_voxels: Option<f64>,
    /// Shadow-ray step in world units.
    pub shadow_step: Option<f64>,
    /// Shadow-ray step in voxels of the finest volume (default 3).
    pub shadow_step_voxels: Option<f64>,
    /// N for N×N samples per pixel (default 1).
    pub samples: Option<u32>,
    /// Random seed (default 0).
    pub seed: Option<u64>,
    /// Early-termination transmittance (default 1e-4).
    pub cutoff: Option<f64>,
    /// Russian-roulette survival probability once below the cutoff (default: none).
    pub roulette: Option<f64>,
    /// Lighting strategy of every light without its own: `brute` (default), `voxel` or `dsm`.
    pub lighting: Option<String>,
    /// Voxel-lighting scale (buffer voxel / density voxel, default 1) or deep-shadow-map
    /// resolution in pixels (default 512).
    pub lighting_res: Option<f64>,
    /// Deep-shadow-map compression tolerance, absolute transmittance (default 0.002).
    pub dsm_tolerance: Option<f64>,
}

/// A whole scene file.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneSpec {
    /// Camera placement and projection.
    #[serde(default)]
    pub camera: CameraSpec,
    /// Lights (`[[light]]`); none means the default distant light.
    #[serde(default, rename = "light")]
    pub lights: Vec<LightSpec>,
    /// Volumes (`[[volume]]`), at least one.
    #[serde(default, rename = "volume")]
    pub volumes: Vec<VolumeSpec>,
    /// Render settings.
    #[serde(default)]
    pub render: RenderSpec,
}

/// 1-based line and column of byte `offset` in `text`.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

impl SceneSpec {
    /// Parse scene TOML; `path` names the file in errors (line:column of the problem) and is the
    /// base of relative volume paths.
    pub fn parse(text: &str, path: &Path) -> Result<Self, JobError> {
        let mut spec: SceneSpec = toml::from_str(text).map_err(|e| {
            let (line, column) = e.span().map_or((1, 1), |s| line_col(text, s.start));
            JobError::SceneSyntax { path: path.to_path_buf(), line, column, message: e.message().trim().to_string() }
        })?;
        let base = path.parent().unwrap_or(Path::new(""));
        for v in &mut spec.volumes {
            if v.file.is_relative() {
                v.file = base.join(&v.file);
            }
        }
        Ok(spec)
    }

    /// Read and parse a scene file.
    pub fn load(path: &Path) -> Result<Self, JobError> {
        let text = std::fs::read_to_string(path).map_err(|source| JobError::SceneIo { path: path.to_path_buf(), source })?;
        Self::parse(&text, path)
    }
}

/// Options of `nimbus render` (each overrides the scene file's value when INPUT is a `.toml`).
#[derive(Clone, Debug, Default, clap::Args)]
pub struct RenderArgs {
    /// A .vdb file (renders its first float grid, or --grid) or a scene .toml (docs/SCENE.md).
    /// Level-set grids are rendered as opaque surfaces (or as fog with --as-fog).
    pub input: PathBuf,
    /// Output EXR (linear, premultiplied RGBA; written atomically).
    #[arg(short, long, value_name = "OUT.exr")]
    pub output: PathBuf,
    /// Also write an 8-bit sRGB PNG preview.
    #[arg(long, value_name = "PREVIEW.png")]
    pub png: Option<PathBuf>,
    /// Grid to render from a .vdb input (default: the first float grid).
    #[arg(long, value_name = "NAME")]
    pub grid: Option<String>,
    /// Image size in pixels (default 640x360).
    #[arg(long, value_name = "WxH", value_parser = parse_res)]
    pub res: Option<[u32; 2]>,
    /// Camera position (default: framing the volumes from +Z).
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub translate: Option<DVec3>,
    /// Camera rotation in degrees about X, then Y, then Z.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub rotate: Option<DVec3>,
    /// Point the camera at X,Y,Z (overrides --rotate).
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub lookat: Option<DVec3>,
    /// Up vector for --lookat (default 0,1,0).
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub up: Option<DVec3>,
    /// Horizontal field of view in degrees (default: from --focal 50 --aperture 41.2, 44.7°).
    #[arg(long, value_name = "DEG", allow_hyphen_values = true)]
    pub fov: Option<f64>,
    /// Focal length in mm.
    #[arg(long, value_name = "MM", allow_hyphen_values = true)]
    pub focal: Option<f64>,
    /// Horizontal aperture in mm (default 41.2).
    #[arg(long, value_name = "MM", allow_hyphen_values = true)]
    pub aperture: Option<f64>,
    /// Near clip depth along the view axis, world units (default 0.001).
    #[arg(long, allow_hyphen_values = true)]
    pub near: Option<f64>,
    /// Far clip depth along the view axis, world units (default 3.4e38).
    #[arg(long, allow_hyphen_values = true)]
    pub far: Option<f64>,
    /// Projection: persp or ortho.
    #[arg(long, value_name = "persp|ortho")]
    pub camera: Option<String>,
    /// Orthographic frame width in world units (default: fits the volumes).
    #[arg(long, value_name = "W", allow_hyphen_values = true)]
    pub frame: Option<f64>,
    /// Camera-ray step in world units.
    #[arg(long, value_name = "LEN", conflicts_with = "step_voxels", allow_hyphen_values = true)]
    pub step: Option<f64>,
    /// Camera-ray step in voxels of the finest volume (default 1).
    #[arg(long, value_name = "N", allow_hyphen_values = true)]
    pub step_voxels: Option<f64>,
    /// Shadow-ray step in world units.
    #[arg(long, value_name = "LEN", conflicts_with = "shadow_step_voxels", allow_hyphen_values = true)]
    pub shadow_step: Option<f64>,
    /// Shadow-ray step in voxels of the finest volume (default 3).
    #[arg(long, value_name = "N", allow_hyphen_values = true)]
    pub shadow_step_voxels: Option<f64>,
    /// Absorption σa per world unit at density 1 (default 0.1 per voxel = 0.1/voxel size).
    #[arg(long, value_name = "R,G,B", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub absorb: Option<DVec3>,
    /// Scattering σs per world unit at density 1 (default 1.5 per voxel = 1.5/voxel size).
    #[arg(long, value_name = "R,G,B", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub scatter: Option<DVec3>,
    /// Emitted radiance per world unit at density 1 (default 0).
    #[arg(long, value_name = "R,G,B", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub emission: Option<DVec3>,
    /// Density multiplier (default 1).
    #[arg(long, value_name = "X", allow_hyphen_values = true)]
    pub density_mult: Option<f64>,
    /// Phase function: iso, hg:G, dhg:G1,G2,W or schlick:K (default iso).
    #[arg(long, value_parser = parse_phase, allow_hyphen_values = true)]
    pub phase: Option<PhaseFunction>,
    /// Grid interpolation of every volume: nearest, trilinear (default) or cubic (monotonic).
    #[arg(long, value_name = "nearest|trilinear|cubic", value_parser = parse_interp)]
    pub interp: Option<Interpolation>,
    /// Distant light: direction toward it and irradiance (default 0.3,0.3,0 with 0.7,0.7,0.7).
    #[arg(long, value_name = "X,Y,Z[,R,G,B]", value_parser = parse_light, allow_hyphen_values = true)]
    pub light: Vec<(DVec3, Option<DVec3>)>,
    /// Point light: position and radiant intensity (default colour 1,1,1); repeatable.
    #[arg(long, value_name = "X,Y,Z[,R,G,B]", value_parser = parse_light, allow_hyphen_values = true)]
    pub point_light: Vec<(DVec3, Option<DVec3>)>,
    /// N for N×N stratified samples per pixel (default 1).
    #[arg(long, value_name = "N")]
    pub samples: Option<u32>,
    /// Random seed (default 0).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Rendering threads (default: all cores); the image does not depend on it.
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
    /// Rays stop once every channel of the transmittance is below T (default 1e-4).
    #[arg(long, value_name = "T", allow_hyphen_values = true)]
    pub cutoff: Option<f64>,
    /// Russian roulette below the cutoff with survival probability Q (default: stop).
    #[arg(long, value_name = "Q", allow_hyphen_values = true)]
    pub roulette: Option<f64>,
    /// Write 16-bit half-float EXR channels instead of 32-bit floats.
    #[arg(long)]
    pub half: bool,
    /// Lighting strategy of every light: brute (shadow rays), voxel (voxelized) or dsm (deep shadow maps).
    #[arg(long, value_name = "brute|voxel|dsm", value_parser = ["brute", "voxel", "dsm"])]
    pub lighting: Option<String>,
    /// Voxel-lighting scale (buffer voxel in density voxels, default 1) or DSM resolution (default 512).
    #[arg(long, value_name = "F", allow_hyphen_values = true)]
    pub lighting_res: Option<f64>,
    /// Deep-shadow-map compression tolerance, absolute transmittance (default 0.002).
    #[arg(long, value_name = "F", allow_hyphen_values = true)]
    pub dsm_tolerance: Option<f64>,
    /// Render level sets as fog volumes (sdf_to_fog: 0 outside, ramping to 1 over the interior
    /// band) instead of surfaces.
    #[arg(long)]
    pub as_fog: bool,
    /// Level-set surface shader: diffuse (Lambert under the lights, default), headlight
    /// (vdb_render's diffuse), matte, normal or position.
    #[arg(long, value_name = "NAME", value_parser = parse_shader)]
    pub shader: Option<String>,
    /// Level-set isovalue, in the grid's value units (default 0).
    #[arg(long, value_name = "F", allow_hyphen_values = true)]
    pub isovalue: Option<f64>,
    /// Level-set surface colour (default 1,1,1).
    #[arg(long, value_name = "R,G,B", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub color: Option<DVec3>,
}

/// One loaded volume with its world placement, before the material is attached.
struct Loaded {
    /// Grid name (for messages).
    name: String,
    /// `Some(native voxel size)`: a level set rendered as a surface (its values count that as a voxel).
    surface: Option<f64>,
    field: crate::field::SparseField<f32>,
    voxel_to_world: DMat4,
    material: MaterialSpec,
    interpolation: Interpolation,
    /// World-space corners of the active voxels' box.
    ws_lo: DVec3,
    ws_hi: DVec3,
    voxel_size: f64,
}

/// Per-axis lengths of the linear part: the world size of one voxel along each voxel axis.
fn voxel_size_of(m: &DMat4) -> f64 {
    let s = [m.x_axis.truncate().length(), m.y_axis.truncate().length(), m.z_axis.truncate().length()];
    s.into_iter().fold(f64::INFINITY, f64::min)
}

fn user_transform(v: &VolumeSpec) -> Result<DMat4, JobError> {
    let t = v.translate.unwrap_or(DVec3::ZERO);
    let r = v.rotate.unwrap_or(DVec3::ZERO);
    let s = match v.scale {
        None => DVec3::ONE,
        Some(ScaleSpec::Uniform(k)) => DVec3::splat(k),
        Some(ScaleSpec::Axes(a)) => a,
    };
    if !t.is_finite() || !r.is_finite() || !s.is_finite() || s.cmpeq(DVec3::ZERO).any() {
        return Err(invalid(format!("volume {}: translate/rotate must be finite, scale finite and non-zero", v.file.display())));
    }
    Ok(DMat4::from_translation(t)
        * DMat4::from_rotation_z(r.z.to_radians())
        * DMat4::from_rotation_y(r.y.to_radians())
        * DMat4::from_rotation_x(r.x.to_radians())
        * DMat4::from_scale(s))
}

/// Load one volume: read the grid, decide surface or fog (converting a level set to fog if asked),
/// check it has active voxels.
fn load_volume(v: &VolumeSpec, notes: &mut Vec<String>) -> Result<Loaded, JobError> {
    let file = &v.file;
    let vol_err = |reason: String| JobError::Volume { file: file.clone(), reason };
    let interpolation = match &v.interpolation {
        None => Interpolation::Trilinear,
        Some(s) => parse_interp(s).map_err(|e| vol_err(format!("interpolation {e}")))?,
    };
    let names = v.grid.clone().map(|g| vec![g]);
    let vdb = vdb::read_file(file, names.as_deref())?;
    let grid = vdb
        .grids
        .into_iter()
        .map(|(g, _)| g)
        .find(|g| g.as_float().is_some())
        .ok_or_else(|| match &v.grid {
            Some(n) => vol_err(format!("grid '{n}' is not a float grid")),
            None => vol_err("has no float grid to render".into()),
        })?;
    let m = grid
        .mapping()
        .voxel_to_world_matrix()
        .ok_or_else(|| vol_err(format!("grid '{}' has a non-linear (frustum) transform", grid.name)))?;
    let field = grid.as_float().cloned().expect("checked float");
    let is_ls = grid.class == GridClass::LevelSet;
    let as_surface = match v.render_as.as_deref() {
        None => is_ls,
        Some("fog") => false,
        Some("surface") if is_ls => true,
        Some("surface") => {
            return Err(vol_err(format!("grid '{}' is not a level set: it can only render as fog", grid.name)));
        }
        Some(r) => return Err(vol_err(format!("render_as '{r}': expected surface or fog"))),
    };
    let (field, surface) = if as_surface {
        notes.push(format!(
            "grid '{}' of {} is a level set: rendering its surface with the {} shader \
             (--as-fog or render_as = \"fog\" renders it as fog)",
            grid.name,
            file.display(),
            v.shader.as_deref().unwrap_or("diffuse")
        ));
        (field, Some(voxel_size_of(&m)))
    } else if is_ls {
        notes.push(format!(
            "grid '{}' of {} is a level set: rendering it as a fog volume (sdf_to_fog)",
            grid.name,
            file.display()
        ));
        (sdf_to_fog(&field, None), None)
    } else {
        (field, None)
    };
    if surface.is_none() && (v.shader.is_some() || v.isovalue.is_some() || v.color.is_some()) {
        notes.push(format!(
            "grid '{}' of {} renders as fog: shader, isovalue and color are ignored",
            grid.name,
            file.display()
        ));
    }
    let bbox = field.active_bbox();
    if bbox.is_empty() {
        return Err(vol_err(format!("grid '{}' has no active voxels: nothing to render", grid.name)));
    }
    let m = user_transform(v)? * m;
    let (lo, hi) = bbox.cont_bounds();
    let mut ws_lo = DVec3::INFINITY;
    let mut ws_hi = DVec3::NEG_INFINITY;
    for i in 0..8 {
        let c = DVec3::new(
            if i & 1 == 0 { lo.x } else { hi.x },
            if i & 2 == 0 { lo.y } else { hi.y },
            if i & 4 == 0 { lo.z } else { hi.z },
        );
        let w = m.transform_point3(c);
        ws_lo = ws_lo.min(w);
        ws_hi = ws_hi.max(w);
    }
    let voxel_size = voxel_size_of(&m);
    if !(voxel_size > 0.0 && voxel_size.is_finite()) {
        return Err(vol_err("degenerate voxel-to-world transform".into()));
    }
    Ok(Loaded { name: grid.name.clone(), surface, field, voxel_to_world: m, material: v.material.clone(), interpolation, ws_lo, ws_hi, voxel_size })
}

/// A camera whose rays are clipped to its `[near, far]` depths along the view axis.
pub struct ClippedCamera(pub Camera);

impl RayGenerator for ClippedCamera {
    fn ray(&self, sx: f64, sy: f64) -> Ray {
        let c = &self.0;
        let (o, d) = c.ray(sx, sy);
        if c.is_perspective() {
            let cos = d.dot(c.ws_view_dir());
            Ray { origin: o, dir: d, t_min: c.near() / cos, t_max: c.far() / cos }
        } else {
            // Orthographic: distance equals depth; move the origin to the near plane (near may be < 0).
            Ray { origin: o + d * c.near(), dir: d, t_min: 0.0, t_max: c.far() - c.near() }
        }
    }
}

/// A render job ready to run: the merged scene description plus output options.
#[derive(Clone, Debug)]
pub struct RenderJob {
    /// The scene (from the scene file, or built from a `.vdb` input) with options applied.
    pub spec: SceneSpec,
    /// Output EXR path.
    pub output: PathBuf,
    /// Optional PNG preview path.
    pub png: Option<PathBuf>,
    /// Rendering threads (`None`: rayon's default pool).
    pub threads: Option<usize>,
    /// Write half-float EXR channels.
    pub half: bool,
}

/// What a finished job did.
#[derive(Clone, Debug)]
pub struct JobReport {
    /// Notes for the user (how level sets are rendered, ignored options, ...).
    pub notes: Vec<String>,
    /// Files written, EXR first.
    pub written: Vec<PathBuf>,
    /// Image size in pixels.
    pub size: (u32, u32),
    /// World camera-ray step used.
    pub step: f64,
    /// World shadow-ray step used.
    pub shadow_step: f64,
    /// What each precomputed light (voxelized or deep shadow map) cost.
    pub lighting: Vec<LightingStats>,
}

impl RenderJob {
    /// Build a job from command-line options: a `.toml` input is read as a scene file and the given
    /// options override it; any other input is a `.vdb` rendered with the options alone.
    pub fn from_args(a: &RenderArgs) -> Result<Self, JobError> {
        let is_scene = a.input.extension().is_some_and(|e| e.eq_ignore_ascii_case("toml"));
        let mut spec = if is_scene {
            if a.grid.is_some() {
                return Err(invalid("--grid applies to a .vdb input; name grids in the scene file instead"));
            }
            SceneSpec::load(&a.input)?
        } else {
            SceneSpec {
                volumes: vec![VolumeSpec { file: a.input.clone(), grid: a.grid.clone(), ..VolumeSpec::default() }],
                ..SceneSpec::default()
            }
        };
        let c = &mut spec.camera;
        macro_rules! over {
            ($dst:expr, $src:expr) => {
                if let Some(v) = $src.clone() {
                    $dst = Some(v);
                }
            };
        }
        over!(c.projection, a.camera);
        over!(c.translate, a.translate);
        over!(c.rotate, a.rotate);
        over!(c.lookat, a.lookat);
        over!(c.up, a.up);
        over!(c.near, a.near);
        over!(c.far, a.far);
        over!(c.frame, a.frame);
        if a.fov.is_some() {
            (c.fov, c.focal, c.aperture) = (a.fov, None, None);
        }
        if a.focal.is_some() || a.aperture.is_some() {
            c.fov = None;
            over!(c.focal, a.focal);
            over!(c.aperture, a.aperture);
        }
        let r = &mut spec.render;
        over!(r.res, a.res);
        if a.step.is_some() || a.step_voxels.is_some() {
            (r.step, r.step_voxels) = (a.step, a.step_voxels);
        }
        if a.shadow_step.is_some() || a.shadow_step_voxels.is_some() {
            (r.shadow_step, r.shadow_step_voxels) = (a.shadow_step, a.shadow_step_voxels);
        }
        over!(r.samples, a.samples);
        over!(r.seed, a.seed);
        over!(r.cutoff, a.cutoff);
        over!(r.roulette, a.roulette);
        for v in &mut spec.volumes {
            let m = &mut v.material;
            over!(m.absorb, a.absorb);
            over!(m.scatter, a.scatter);
            over!(m.emission, a.emission);
            over!(m.density_mult, a.density_mult);
            if let Some(p) = a.phase {
                m.phase = Some(phase_to_string(p));
            }
            if let Some(i) = a.interp {
                v.interpolation = Some(i.name().to_string());
            }
            if a.as_fog {
                v.render_as = Some("fog".into());
            }
            over!(v.shader, a.shader);
            over!(v.isovalue, a.isovalue);
            over!(v.color, a.color);
        }
        if !a.light.is_empty() || !a.point_light.is_empty() {
            spec.lights = a
                .light
                .iter()
                .map(|&(d, c)| LightSpec::Distant {
                    direction: d,
                    color: c,
                    lighting: None,
                    lighting_res: None,
                    dsm_tolerance: None,
                })
                .chain(a.point_light.iter().map(|&(p, c)| LightSpec::Point {
                    position: p,
                    color: c,
                    lighting: None,
                    lighting_res: None,
                    dsm_tolerance: None,
                }))
                .collect();
        }
        // Lighting options override [render] and every light's own keys (`--lighting` drops all of
        // a light's lighting keys: its resolution and tolerance belonged to its own strategy).
        let r = &mut spec.render;
        if a.lighting.is_some() {
            (r.lighting, r.lighting_res, r.dsm_tolerance) = (a.lighting.clone(), None, None);
        }
        over!(r.lighting_res, a.lighting_res);
        over!(r.dsm_tolerance, a.dsm_tolerance);
        for l in &mut spec.lights {
            let (kind, res, tol) = l.lighting_keys_mut();
            if a.lighting.is_some() {
                (*kind, *res, *tol) = (None, None, None);
            }
            if a.lighting_res.is_some() {
                *res = None;
            }
            if a.dsm_tolerance.is_some() {
                *tol = None;
            }
        }
        if a.threads == Some(0) {
            return Err(invalid("--threads must be at least 1"));
        }
        Ok(RenderJob { spec, output: a.output.clone(), png: a.png.clone(), threads: a.threads, half: a.half })
    }

    /// Load the volumes, build camera, lights and settings, render, and write the outputs.
    ///
    /// Notes (how level sets are rendered, ignored options) are printed to stderr as soon as they
    /// arise and returned.
    pub fn run(&self) -> Result<JobReport, JobError> {
        let (scene, rays, settings, notes) = self.prepare()?;
        let pb = crate::progress::bar(super::tile_count(&settings), "render");
        let go = || render_with_stats(&scene, &rays, &settings, &|_, _| pb.inc(1));
        let (img, stats) = match self.threads {
            None => go(),
            Some(n) => rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map_err(|e| JobError::Threads(e.to_string()))?
                .install(go),
        }?;
        pb.finish_and_clear();
        let mut written = Vec::new();
        if self.half {
            img.write_exr_half(&self.output)?;
        } else {
            img.write_exr(&self.output)?;
        }
        written.push(self.output.clone());
        if let Some(p) = &self.png {
            img.write_png(p)?;
            written.push(p.clone());
        }
        Ok(JobReport {
            notes,
            written,
            size: (img.width, img.height),
            step: settings.step,
            shadow_step: settings.shadow_step,
            lighting: stats.lighting,
        })
    }

    /// Everything before rendering: scene, clipped camera rays, settings and notes. All checks
    /// (image size, lights, materials, camera, steps) happen here.
    pub fn prepare(&self) -> Result<(Scene, ClippedCamera, RenderSettings, Vec<String>), JobError> {
        self.prepare_with(&mut |n| eprintln!("nimbus: note: {n}"))
    }

    /// [`RenderJob::prepare`], handing each note to `on_note` as soon as it arises instead of printing it.
    pub fn prepare_with(&self, on_note: &mut dyn FnMut(&str)) -> Result<(Scene, ClippedCamera, RenderSettings, Vec<String>), JobError> {
        let spec = &self.spec;
        let r = &spec.render;
        let [width, height] = r.res.unwrap_or([640, 360]);
        if width == 0 || height == 0 {
            return Err(invalid(format!("image size {width}x{height}: width and height must be positive")));
        }
        if spec.volumes.is_empty() {
            return Err(invalid("the scene has no volume ([[volume]] with a file)"));
        }
        let lights = build_lights(&spec.lights)?;
        let lighting = lighting_strategies(r, &spec.lights)?;
        let mut notes = Vec::new();
        let mut loaded = Vec::new();
        for v in &spec.volumes {
            let before = notes.len();
            loaded.push(load_volume(v, &mut notes)?);
            for n in &notes[before..] {
                on_note(n);
            }
        }
        // Steps follow the finest fog volume (any volume when all are surfaces).
        let fog_voxel = loaded.iter().filter(|l| l.surface.is_none()).map(|l| l.voxel_size).fold(f64::INFINITY, f64::min);
        let any_voxel = loaded.iter().map(|l| l.voxel_size).fold(f64::INFINITY, f64::min);
        let voxel = if fog_voxel.is_finite() { fog_voxel } else { any_voxel };
        let step = pick_step("step", r.step, r.step_voxels, 1.0, voxel)?;
        let shadow_step = pick_step("shadow step", r.shadow_step, r.shadow_step_voxels, 3.0, voxel)?;
        let mut scene = Scene::new();
        scene.lights = lights;
        scene.lighting = lighting;
        let (mut lo, mut hi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
        for (l, v) in loaded.into_iter().zip(&spec.volumes) {
            lo = lo.min(l.ws_lo);
            hi = hi.max(l.ws_hi);
            if let Some(native_voxel) = l.surface {
                scene.surfaces.push(build_surface(v, &l.name, l.field, l.voxel_to_world, native_voxel)?);
                continue;
            }
            let material = build_material(&l.material, l.voxel_size)?;
            let vol = VoxelVolume::new(l.field, l.voxel_to_world, material)?.with_interpolation(l.interpolation);
            scene.media.push(Box::new(vol));
        }
        let settings = RenderSettings {
            width,
            height,
            samples_per_axis: r.samples.unwrap_or(1),
            step,
            shadow_step,
            min_transmittance: r.cutoff.unwrap_or(1e-4),
            roulette: r.roulette,
            seed: r.seed.unwrap_or(0),
            ..RenderSettings::default()
        };
        settings.validate()?;
        let camera = build_camera(&spec.camera, width as f64 / height as f64, lo, hi)?;
        Ok((scene, ClippedCamera(camera), settings, notes))
    }
}

fn phase_to_string(p: PhaseFunction) -> String {
    match p {
        PhaseFunction::Isotropic => "iso".into(),
        PhaseFunction::HenyeyGreenstein { g } => format!("hg:{g}"),
        PhaseFunction::DoubleHenyeyGreenstein { g1, g2, weight } => format!("dhg:{g1},{g2},{weight}"),
        PhaseFunction::Schlick { k } => format!("schlick:{k}"),
    }
}

fn pick_step(name: &str, world: Option<f64>, voxels: Option<f64>, default_voxels: f64, voxel: f64) -> Result<f64, JobError> {
    let s = match (world, voxels) {
        (Some(_), Some(_)) => return Err(invalid(format!("give the {name} in world units or in voxels, not both"))),
        (Some(w), None) => w,
        (None, v) => v.unwrap_or(default_voxels) * voxel,
    };
    if !(s > 0.0 && s.is_finite()) {
        return Err(invalid(format!("{name} {s} must be positive and finite")));
    }
    Ok(s)
}

/// The surface of level set `field` with the volume's shader, colour and isovalue.
fn build_surface(
    v: &VolumeSpec,
    grid: &str,
    field: crate::field::SparseField<f32>,
    voxel_to_world: DMat4,
    native_voxel: f64,
) -> Result<LevelSetSurface, JobError> {
    let name = format!("{} grid '{grid}'", v.file.display());
    let color = v.color.unwrap_or(DVec3::ONE);
    let shader = SurfaceShader::from_name(v.shader.as_deref().unwrap_or("diffuse"), color)
        .map_err(|e| invalid(format!("volume {name}: shader {e}")))?;
    let surface = LevelSetSurface::new(field, voxel_to_world, v.isovalue.unwrap_or(0.0), shader)
        .and_then(|s| s.with_value_voxel(native_voxel))
        .map_err(|e| invalid(format!("volume {name}: {e}")))?;
    Ok(surface)
}

fn build_material(m: &MaterialSpec, voxel_size: f64) -> Result<Material, JobError> {
    let phase = match &m.phase {
        None => PhaseFunction::Isotropic,
        Some(s) => parse_phase(s).map_err(|e| invalid(format!("phase {e}")))?,
    };
    let mat = Material {
        absorption: m.absorb.unwrap_or(DVec3::splat(0.1 / voxel_size)),
        scattering: m.scatter.unwrap_or(DVec3::splat(1.5 / voxel_size)),
        density_multiplier: m.density_mult.unwrap_or(1.0),
        emission: m.emission.unwrap_or(DVec3::ZERO),
        phase,
        holdout: false,
    };
    mat.validate()?;
    Ok(mat)
}

/// Lighting strategy named `kind` (`brute`, `voxel`, `dsm`) with its resolution (`voxel`: scale,
/// default 1; `dsm`: pixels, default 512) and `dsm` tolerance (default 0.002).
pub fn parse_lighting(kind: &str, res: Option<f64>, tolerance: Option<f64>) -> Result<LightingStrategy, String> {
    let s = match kind {
        "brute" => LightingStrategy::BruteForce,
        "voxel" => {
            let scale = res.unwrap_or(1.0);
            if !(scale > 0.0 && scale.is_finite()) {
                return Err(format!("lighting_res {scale}: the voxel-lighting scale must be positive and finite"));
            }
            LightingStrategy::Voxelized { scale }
        }
        "dsm" => {
            let r = res.unwrap_or(512.0);
            if !(r >= 1.0 && r <= MAX_DSM_RESOLUTION as f64 && r.fract() == 0.0) {
                return Err(format!(
                    "lighting_res {r}: the deep-shadow-map resolution must be a whole number of pixels in [1, {MAX_DSM_RESOLUTION}]"
                ));
            }
            let tolerance = tolerance.unwrap_or(0.002);
            if !(0.0..1.0).contains(&tolerance) {
                return Err(format!("dsm_tolerance {tolerance} is not in [0, 1)"));
            }
            LightingStrategy::DeepShadowMap { resolution: r as u32, tolerance }
        }
        _ => return Err(format!("lighting '{kind}': expected brute, voxel or dsm")),
    };
    Ok(s)
}

/// Strategy of each light: its own keys, else `[render]`'s (`lighting_res` only carries over to a
/// light using the same strategy as `[render]`).
fn lighting_strategies(r: &RenderSpec, lights: &[LightSpec]) -> Result<Vec<LightingStrategy>, JobError> {
    let default_kind = r.lighting.as_deref().unwrap_or("brute");
    let render_level = parse_lighting(default_kind, r.lighting_res, r.dsm_tolerance)
        .map_err(|e| invalid(format!("[render] {e}")))?;
    if lights.is_empty() {
        return Ok(vec![render_level]);
    }
    lights
        .iter()
        .enumerate()
        .map(|(i, l)| {
            let (kind, res, tol) = l.lighting_keys();
            let k = kind.unwrap_or(default_kind);
            let res = res.or(if k == default_kind { r.lighting_res } else { None });
            parse_lighting(k, res, tol.or(r.dsm_tolerance)).map_err(|e| invalid(format!("light {}: {e}", i + 1)))
        })
        .collect()
}

/// Lights of the spec (the vdb_render default distant light when there are none).
fn build_lights(specs: &[LightSpec]) -> Result<Vec<Light>, JobError> {
    if specs.is_empty() {
        return Ok(vec![Light::distant(DVec3::new(0.3, 0.3, 0.0), DVec3::splat(0.7))?]);
    }
    specs
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let one = DVec3::ONE;
            match *s {
                LightSpec::Distant { direction, color, .. } => Light::distant(direction, color.unwrap_or(one)),
                LightSpec::Point { position, color, .. } => Light::point(position, color.unwrap_or(one)),
                LightSpec::Spot { position, axis, color, cone_angle, soft_edge, .. } => Light::spot(
                    position,
                    axis,
                    color.unwrap_or(one),
                    cone_angle.to_radians(),
                    soft_edge.unwrap_or(0.0).to_radians(),
                ),
            }
            .map_err(|e| invalid(format!("light {}: {e}", i + 1)))
        })
        .collect()
}

/// The camera of the spec; unplaced cameras frame the world box `[lo, hi]` from +Z.
fn build_camera(c: &CameraSpec, aspect: f64, lo: DVec3, hi: DVec3) -> Result<Camera, JobError> {
    let ortho = match c.projection.as_deref() {
        None | Some("persp") | Some("perspective") => false,
        Some("ortho") | Some("orthographic") => true,
        Some(p) => return Err(invalid(format!("camera '{p}': expected persp or ortho"))),
    };
    let centre = 0.5 * (lo + hi);
    let radius = (0.5 * (hi - lo).length()).max(1e-9);
    let projection = if ortho {
        Projection::Orthographic { frame_width: c.frame.unwrap_or(2.0 * radius * aspect.max(1.0)) }
    } else if let Some(f) = c.fov {
        Projection::Perspective { fov_x_deg: f }
    } else {
        Projection::from_focal_length(c.focal.unwrap_or(50.0), c.aperture.unwrap_or(41.2))?
    };
    let near = c.near.unwrap_or(0.001);
    let far = c.far.unwrap_or(3.4e38);
    let up = c.up.unwrap_or(DVec3::Y);
    let eye = match c.translate {
        Some(t) => t,
        None => {
            let dist = match projection {
                Projection::Perspective { fov_x_deg } => {
                    let half_x = 0.5 * fov_x_deg.to_radians();
                    let half_y = (half_x.tan() / aspect).atan();
                    radius / half_x.min(half_y).sin()
                }
                Projection::Orthographic { .. } => 2.0 * radius + near.max(0.0),
            };
            centre + DVec3::new(0.0, 0.0, dist)
        }
    };
    let cam = match (c.lookat, c.rotate, c.translate) {
        (Some(target), _, _) => Camera::look_at(eye, target, up, projection, aspect, near, far)?,
        (None, Some(rot), _) => Camera::from_translate_rotate(eye, rot, projection, aspect, near, far)?,
        (None, None, Some(_)) => Camera::from_translate_rotate(eye, DVec3::ZERO, projection, aspect, near, far)?,
        (None, None, None) => Camera::look_at(eye, centre, up, projection, aspect, near, far)?,
    };
    Ok(cam)
}

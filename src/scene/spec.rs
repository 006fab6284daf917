//! The scene as typed data: camera, lights, volumes with their channels, film, shutter and render
//! settings. This is what a scene TOML file deserialises into (`docs/SCENE.md`), and what library
//! users build in code; every enumerated choice is a real enum.

use super::SceneError;
use crate::field::Interpolation;
use super::load::SharedGrid;
use crate::grid::Grid;
use crate::render::{ExrCompression, Pass, PhaseFunction, PixelWindow};
use glam::DVec3;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// An enum of named choices parsed from (and printed as) its scene/CLI spelling.
macro_rules! named_enum {
    ($(#[$m:meta])* $name:ident, $what:literal, $expect:literal, { $($(#[$vm:meta])* $var:ident => [$first:literal $(, $alias:literal)*]),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        pub enum $name { $($(#[$vm])* $var),+ }
        impl $name {
            /// The name the scene file and the command line use.
            pub fn name(self) -> &'static str {
                match self { $($name::$var => $first),+ }
            }
        }
        impl std::str::FromStr for $name {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                match s.trim() {
                    $($first $(| $alias)* => Ok($name::$var),)+
                    _ => Err(format!(concat!($what, " '{}': expected ", $expect), s)),
                }
            }
        }
        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.name())
            }
        }
        impl<'de> Deserialize<'de> for $name {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                String::deserialize(d)?.parse().map_err(serde::de::Error::custom)
            }
        }
    };
}

named_enum!(
    /// Camera projection.
    ProjectionKind, "camera", "persp or ortho", {
        /// Pinhole perspective.
        Persp => ["persp", "perspective"],
        /// Orthographic (parallel rays).
        Ortho => ["ortho", "orthographic"],
    }
);

named_enum!(
    /// How the shadow transmittance toward a light is computed (see `render::lighting`).
    LightingKind, "lighting", "brute, voxel or dsm", {
        /// A shadow raymarch per sample.
        Brute => ["brute"],
        /// Voxelized lighting buffers.
        Voxel => ["voxel"],
        /// Deep shadow maps.
        Dsm => ["dsm"],
    }
);

named_enum!(
    /// How a level-set grid is rendered.
    RenderAs, "render_as", "surface or fog", {
        /// An opaque surface at the isovalue.
        Surface => ["surface"],
        /// A fog volume through `sdf_to_fog`.
        Fog => ["fog"],
    }
);

named_enum!(
    /// Surface shader of a level set rendered as a surface (see `render::SurfaceShader`).
    ShaderKind, "shader", "diffuse, headlight, matte, normal or position", {
        /// Lambert lit by the scene's lights.
        Diffuse => ["diffuse"],
        /// vdb_render's `diffuse`: a two-sided headlight.
        Headlight => ["headlight"],
        /// Flat colour.
        Matte => ["matte"],
        /// World normal as colour.
        Normal => ["normal"],
        /// Position in the active box as colour.
        Position => ["position"],
    }
);

/// Camera section of a scene file (all optional; see `docs/SCENE.md`).
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// Projection (default perspective).
    pub projection: Option<ProjectionKind>,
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
    /// Camera motion (`[[camera.motion]]`): the placement at two or more times.
    #[serde(default)]
    pub motion: Vec<CameraKeySpec>,
}

/// One key of a camera's motion: its placement at `time` (frames); keys not given are the
/// camera's own (`translate`, `rotate`, `lookat`, `up`).
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CameraKeySpec {
    /// Time of the key, frames.
    pub time: f64,
    /// Camera position (world units).
    pub translate: Option<DVec3>,
    /// Camera rotation about X, then Y, then Z (degrees).
    pub rotate: Option<DVec3>,
    /// Point the camera looks at.
    pub lookat: Option<DVec3>,
    /// Up vector used with `lookat`.
    pub up: Option<DVec3>,
}

/// One key of a volume's motion: its placement at `time` (frames); keys not given are the
/// volume's own (`translate`, `rotate`, `scale`).
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct VolumeKeySpec {
    /// Time of the key, frames.
    pub time: f64,
    /// Translation (world units).
    pub translate: Option<DVec3>,
    /// Rotation about X, then Y, then Z (degrees).
    pub rotate: Option<DVec3>,
    /// Scale (about the world origin), one number or one per axis.
    pub scale: Option<ScaleSpec>,
}

/// The lighting keys a light may carry (each defaults to `[render]`'s).
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LightingSpec {
    /// Lighting strategy of this light.
    pub lighting: Option<LightingKind>,
    /// Voxel-lighting scale (`voxel`) or deep-shadow-map resolution in pixels (`dsm`).
    pub lighting_res: Option<f64>,
    /// Deep-shadow-map compression tolerance of this light.
    pub dsm_tolerance: Option<f64>,
}

/// The kind of a light and its placement.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(tag = "type", rename_all = "lowercase", deny_unknown_fields)]
pub enum LightShape {
    /// Distant light: `direction` toward the light, `color` = irradiance.
    Distant {
        /// World direction toward the light.
        direction: DVec3,
    },
    /// Point light: `position`, `color` = radiant intensity.
    Point {
        /// World position.
        position: DVec3,
    },
    /// Spot light shining along `axis` with a cone half-angle and soft edge in degrees.
    Spot {
        /// World position.
        position: DVec3,
        /// Direction the spot shines along.
        axis: DVec3,
        /// Cone half-angle, degrees.
        cone_angle: f64,
        /// Soft edge width, degrees (default 0).
        soft_edge: Option<f64>,
    },
}

/// A light of a scene file: its shape, colour and lighting keys.
#[derive(Clone, Debug, PartialEq)]
pub struct LightSpec {
    /// Kind and placement.
    pub shape: LightShape,
    /// Irradiance (distant) or intensity (point, spot) RGB (default 1,1,1).
    pub color: Option<DVec3>,
    /// Lighting strategy keys of this light.
    pub lighting: LightingSpec,
}

impl<'de> Deserialize<'de> for LightSpec {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        // Pull the shared keys out of the table, then read the shape from what is left (serde's
        // flatten does not combine with deny_unknown_fields).
        let mut t = toml::Table::deserialize(d)?;
        let take = |t: &mut toml::Table, k: &str| t.remove(k);
        let color = take(&mut t, "color").map(|v| v.try_into::<DVec3>()).transpose().map_err(serde::de::Error::custom)?;
        let mut lt = toml::Table::new();
        for k in ["lighting", "lighting_res", "dsm_tolerance"] {
            if let Some(v) = take(&mut t, k) {
                lt.insert(k.into(), v);
            }
        }
        let lighting = LightingSpec::deserialize(lt).map_err(serde::de::Error::custom)?;
        let shape = LightShape::deserialize(t).map_err(serde::de::Error::custom)?;
        Ok(LightSpec { shape, color, lighting })
    }
}

/// Material of a volume (all optional; coefficients per world unit at density 1).
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MaterialSpec {
    /// Absorption σa RGB per world unit (default 0.1 per voxel, i.e. 0.1 / voxel size).
    pub absorb: Option<DVec3>,
    /// Scattering σs RGB per world unit (default 1.5 per voxel, i.e. 1.5 / voxel size).
    pub scatter: Option<DVec3>,
    /// Emission RGB per world unit at density (or emission channel value) 1 (default 0).
    pub emission: Option<DVec3>,
    /// Density multiplier (default 1).
    pub density_mult: Option<f64>,
    /// Phase function (default isotropic).
    pub phase: Option<PhaseFunction>,
    /// A holdout (matte) medium: attenuates but adds no radiance and no alpha (default false).
    pub holdout: Option<bool>,
}

/// Scale of a volume: one number or one per axis.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum ScaleSpec {
    /// Uniform scale.
    Uniform(f64),
    /// Per-axis scale.
    Axes(DVec3),
}

/// Where a channel's grid comes from: a grid name in the volume's own source, or a grid of another
/// file.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum ChannelRef {
    /// A grid of the volume's own file (or in-memory grids).
    Name(String),
    /// A grid of another `.vdb` file (relative paths are relative to the scene file).
    InFile {
        /// The `.vdb` file.
        file: PathBuf,
        /// The grid's name.
        grid: String,
    },
}

/// The optional channels of a volume besides its density (`grid`).
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ChannelsSpec {
    /// Float grid whose value replaces the density as the weight of the material's emission.
    pub emission: Option<ChannelRef>,
    /// Vec3 grid tinting the scattering per RGB channel (σs = scatter·color·ρ).
    pub color: Option<ChannelRef>,
    /// Vec3 velocity grid (world units per second), for motion blur.
    pub velocity: Option<ChannelRef>,
}

/// A volume of a scene: a source (a `.vdb` file, or grids in memory), its channels, placement,
/// material and how it renders.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VolumeSpec {
    /// `.vdb` file (relative paths are relative to the scene file); `None` for in-memory grids.
    pub file: Option<PathBuf>,
    /// Grids held in memory (set in code, never in a file); names are looked up here first.
    #[serde(skip)]
    pub grids: Vec<Arc<SharedGrid>>,
    /// Primitives rasterized into this volume's density (instead of a file).
    pub model: Option<crate::model::ModelSpec>,
    /// Density grid name (default: the first float grid).
    pub grid: Option<String>,
    /// Optional channels (emission, color, velocity).
    #[serde(default)]
    pub channels: ChannelsSpec,
    /// Translation applied after the grid's own mapping (world units).
    pub translate: Option<DVec3>,
    /// Rotation about X, then Y, then Z (degrees) applied after the grid's mapping.
    pub rotate: Option<DVec3>,
    /// Scale applied after the grid's mapping (about the world origin).
    pub scale: Option<ScaleSpec>,
    /// Object motion (`[[volume.motion]]`): the placement at two or more times, interpolated
    /// (translation and scale linearly, rotation by slerp).
    #[serde(default)]
    pub motion: Vec<VolumeKeySpec>,
    /// Optical properties (volumes rendered as fog).
    #[serde(default)]
    pub material: MaterialSpec,
    /// Sampling of the grids (default trilinear).
    pub interpolation: Option<Interpolation>,
    /// For level sets: `surface` (the default) or `fog`.
    pub render_as: Option<RenderAs>,
    /// Surface shader (default diffuse).
    pub shader: Option<ShaderKind>,
    /// Isovalue of the surface, in the grid's value units (world units of the stored distances).
    pub isovalue: Option<f64>,
    /// Surface colour, linear RGB (default 1,1,1).
    pub color: Option<DVec3>,
}

impl VolumeSpec {
    /// A volume of grid `grid` (or the first float grid) of the `.vdb` file `file`.
    pub fn from_file(file: impl Into<PathBuf>, grid: Option<String>) -> Self {
        VolumeSpec { file: Some(file.into()), grid, ..VolumeSpec::default() }
    }
    /// A volume of grids held in memory (moved behind `Arc`s, not copied); the density is grid
    /// `density` (by name) or the first float grid, channels name the others.
    pub fn from_grids(grids: Vec<Grid>, density: Option<String>) -> Self {
        let grids = grids.into_iter().map(|g| Arc::new(SharedGrid::from(g))).collect();
        VolumeSpec { grids, grid: density, ..VolumeSpec::default() }
    }
    /// How messages name the volume: its file, `model`, or `in-memory grids`.
    pub fn source_name(&self) -> String {
        match (&self.file, &self.model) {
            (Some(f), _) => f.display().to_string(),
            (None, Some(_)) => "model".into(),
            (None, None) => "in-memory grids".into(),
        }
    }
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
    /// Lighting strategy of every light without its own (default brute), with its keys.
    pub lighting: Option<LightingKind>,
    /// Voxel-lighting scale (buffer voxel / density voxel, default 1) or deep-shadow-map
    /// resolution in pixels (default 512).
    pub lighting_res: Option<f64>,
    /// Deep-shadow-map compression tolerance, absolute transmittance (default 0.002).
    pub dsm_tolerance: Option<f64>,
    /// Render even when the estimated work, memory or thread count exceeds nimbus's limits
    /// (`scene::build::Limits`; default false).
    pub no_limits: Option<bool>,
}

/// What the film records besides RGBA, and which part of the frame.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FilmSpec {
    /// Render only the window `[x0, y0, x1, y1]` (pixels, ends exclusive, row 0 at the top).
    pub crop: Option<[u32; 4]>,
    /// Extra passes: `depth`, `alpha`, `light1`, `light2`, ...
    #[serde(default)]
    pub passes: Vec<Pass>,
    /// Also write a deep EXR here (relative paths are relative to the working directory, like
    /// `-o`).
    pub deep: Option<PathBuf>,
    /// Merge tolerance of the deep samples, absolute on alpha and premultiplied radiance
    /// (default 0.001; 0 merges only exactly collinear pieces).
    pub deep_tolerance: Option<f64>,
    /// EXR compression of the flat and deep images (default zip).
    pub compression: Option<ExrCompression>,
    /// N for the N×N jittered rays per pixel that trace the geometric holdouts (default 4).
    pub holdout_samples: Option<u32>,
    /// Geometric holdouts (planes, level sets, meshes) also block shadow rays, so they cast
    /// shadows on the volumes (default false: holdouts act on camera rays only).
    pub holdout_shadows: Option<bool>,
    /// Alpha of the deep EXR: `grey` (default, channel A) or `rgb` (also AR, AG, AB).
    pub deep_alpha: Option<crate::render::DeepAlpha>,
}

impl FilmSpec {
    /// The crop as a pixel window.
    pub fn window(&self) -> Option<PixelWindow> {
        self.crop.map(|[x0, y0, x1, y1]| PixelWindow { x0, y0, x1, y1 })
    }
}

/// A holdout object (`[[holdout]]`, see `render::holdout`): it hides what lies behind it from the
/// camera and adds neither colour nor alpha.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(tag = "type", rename_all = "lowercase", deny_unknown_fields)]
pub enum HoldoutSpec {
    /// The plane through `point` with normal `normal` (world): everything behind it is held out.
    Plane {
        /// A point of the plane.
        point: DVec3,
        /// The plane's normal (non-zero).
        normal: DVec3,
    },
    /// An opaque level set of a `.vdb` file (relative to the scene file).
    Levelset {
        /// The `.vdb` file.
        file: PathBuf,
        /// Level-set grid name (default: the first float grid).
        grid: Option<String>,
        /// Isovalue of its surface (default 0).
        isovalue: Option<f64>,
    },
    /// A triangle mesh from an OBJ file (world units, relative to the scene file), ray traced.
    Mesh {
        /// The `.obj` file.
        file: PathBuf,
    },
    /// A deep EXR of the same camera and resolution (relative to the scene file): per pixel,
    /// holdout transmittance over depth.
    Deep {
        /// The deep `.exr` file.
        file: PathBuf,
    },
}

impl HoldoutSpec {
    /// The holdout's file, if it has one.
    pub fn file_mut(&mut self) -> Option<&mut PathBuf> {
        match self {
            HoldoutSpec::Plane { .. } => None,
            HoldoutSpec::Levelset { file, .. } | HoldoutSpec::Mesh { file } | HoldoutSpec::Deep { file } => Some(file),
        }
    }
}

/// The shutter interval in frames (time 0 is the frame the grids and the placements without
/// motion describe).
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ShutterSpec {
    /// Opening time, frames (default 0).
    pub open: Option<f64>,
    /// Closing time, frames (default: `open`, an instantaneous shutter).
    pub close: Option<f64>,
    /// Centre the interval on frame 0: `[open, close]` becomes `[open − c, close − c]` with
    /// `c = (open + close)/2` (default false).
    pub centered: Option<bool>,
    /// Frame rate, frames per second: velocity grids (world units per second) move the density
    /// by `v·t/fps` at time `t` frames (default 24).
    pub fps: Option<f64>,
}

/// Default frame rate of the shutter, frames per second.
pub const DEFAULT_FPS: f64 = 24.0;

impl ShutterSpec {
    /// The shutter `[open, close]` in frames (centred if asked) and the frame rate; errors name
    /// the key and a value that works.
    pub fn resolve(&self) -> Result<([f64; 2], f64), SceneError> {
        let open = self.open.unwrap_or(0.0);
        let close = self.close.unwrap_or(open);
        if !(open.is_finite() && close.is_finite()) {
            return Err(SceneError::Invalid(format!("[shutter] open = {open}, close = {close}: times must be finite frames (e.g. open = 0, close = 0.5)")));
        }
        if close < open {
            return Err(SceneError::Invalid(format!("[shutter] close = {close} is before open = {open}: need close ≥ open (e.g. close = {open})")));
        }
        let fps = self.fps.unwrap_or(DEFAULT_FPS);
        if !(fps > 0.0 && fps <= 1e9) {
            return Err(SceneError::Invalid(format!("[shutter] fps = {fps:?}: the frame rate must be positive and at most 1e9 frames per second (e.g. 24)")));
        }
        let c = if self.centered.unwrap_or(false) { 0.5 * open + 0.5 * close } else { 0.0 };
        Ok(([open - c, close - c], fps))
    }
}

/// A whole scene.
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
    /// Crop window and extra passes.
    #[serde(default)]
    pub film: FilmSpec,
    /// Shutter interval.
    #[serde(default)]
    pub shutter: ShutterSpec,
    /// Holdouts (`[[holdout]]`).
    #[serde(default, rename = "holdout")]
    pub holdouts: Vec<HoldoutSpec>,
}

/// 1-based line and column of byte `offset` in `text`.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

/// The `[table]` or `[[array]]` header in force at byte `offset` of `text`, if any, with the
/// table's `file = …` line when it has one (so an error in a volume names its file).
fn table_at(text: &str, offset: usize) -> Option<String> {
    let offset = offset.min(text.len());
    let (start, header) = text[..offset]
        .match_indices('\n')
        .map(|(i, _)| i + 1)
        .chain(std::iter::once(0))
        .filter(|&i| text[i..].trim_start().starts_with('['))
        .max()
        .map(|i| (i, text[i..].lines().next().unwrap_or("").trim()))?;
    let end = if header.starts_with("[[") { header.find("]]").map(|i| i + 2) } else { header.find(']').map(|i| i + 1) };
    let mut name = header[..end.unwrap_or(header.len())].to_string();
    let body = text[start..].lines().skip(1).take_while(|l| !l.trim_start().starts_with('['));
    if let Some(f) = body.map(str::trim).find(|l| l.starts_with("file") && l[4..].trim_start().starts_with('=')) {
        name.push_str(&format!(" ({f})"));
    }
    Some(name)
}

impl SceneSpec {
    /// Parse scene TOML; `path` names the file in errors (line:column of the problem, and the table
    /// it is in) and is the base of relative paths.
    pub fn parse(text: &str, path: &Path) -> Result<Self, SceneError> {
        let mut spec: SceneSpec = toml::from_str(text).map_err(|e| {
            let start = e.span().map_or(0, |s| s.start);
            let (line, column) = e.span().map_or((1, 1), |_| line_col(text, start));
            let msg = e.message().trim().to_string();
            let message = match table_at(text, start) {
                Some(t) if e.span().is_some() => format!("{t} {msg}"),
                _ => msg,
            };
            SceneError::SceneSyntax { path: path.to_path_buf(), line, column, message }
        })?;
        let base = path.parent().unwrap_or(Path::new(""));
        let rebase = |f: &mut PathBuf| {
            if f.is_relative() {
                *f = base.join(&*f);
            }
        };
        for h in &mut spec.holdouts {
            if let Some(f) = h.file_mut() {
                rebase(f);
            }
        }
        for v in &mut spec.volumes {
            if let Some(f) = &mut v.file {
                rebase(f);
            }
            for p in v.model.iter_mut().flat_map(|m| m.primitives.iter_mut()) {
                if let Some(file) = p.file_mut() {
                    rebase(file);
                }
            }
            for c in [&mut v.channels.emission, &mut v.channels.color, &mut v.channels.velocity].into_iter().flatten() {
                if let ChannelRef::InFile { file, .. } = c {
                    rebase(file);
                }
            }
        }
        Ok(spec)
    }

    /// Read and parse a scene file.
    pub fn load(path: &Path) -> Result<Self, SceneError> {
        let text = std::fs::read_to_string(path).map_err(|source| SceneError::SceneIo { path: path.to_path_buf(), source })?;
        Self::parse(&text, path)
    }

    /// The scene of a command-line input: a `.toml` is a scene file; any other path is a `.vdb`
    /// rendered on its own (grid `grid`, or its first float grid) with the default scene.
    pub fn from_input(input: &Path, grid: Option<String>) -> Result<Self, SceneError> {
        let is_scene = input.extension().is_some_and(|e| e.eq_ignore_ascii_case("toml"));
        if is_scene {
            if grid.is_some() {
                return Err(SceneError::Invalid("--grid applies to a .vdb input; name grids in the scene file instead".into()));
            }
            Self::load(input)
        } else {
            Ok(SceneSpec { volumes: vec![VolumeSpec::from_file(input, grid)], ..SceneSpec::default() })
        }
    }
}

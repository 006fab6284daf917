//! `nimbus render`'s flags (binary side): clap definitions, and the patch they make over the scene.

use glam::DVec3;
use nimbus::field::Interpolation;
use nimbus::render::{ExrCompression, Pass, PhaseFunction};
use nimbus::scene::{HoldoutSpec, LightingKind, ProjectionKind, RenderJob, SceneError, ScenePatch, SceneSpec, ShaderKind};
use std::path::PathBuf;

/// Any `FromStr` type as a clap value parser (its error names the choices).
pub fn from_str<T: std::str::FromStr<Err = String>>(s: &str) -> Result<T, String> {
    s.parse()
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

/// `x` with 4 significant digits: fixed point between 1e-3 and 1e5, scientific outside, so that
/// small voxels never print as `0.0000`.
pub fn sig4(x: f64) -> String {
    let a = x.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        format!("{x:.3e}")
    } else {
        let digits = if a == 0.0 { 4 } else { (3 - a.log10().floor() as i32).clamp(0, 6) as usize };
        format!("{x:.digits$}")
    }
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


/// Parse `X0,Y0,X1,Y1` (pixels).
pub fn parse_crop(s: &str) -> Result<[u32; 4], String> {
    let v: Result<Vec<u32>, _> = s.split(',').map(|t| t.trim().parse::<u32>()).collect();
    match v {
        Ok(v) if v.len() == 4 => Ok([v[0], v[1], v[2], v[3]]),
        _ => Err(format!("'{s}': expected X0,Y0,X1,Y1, four whole numbers of pixels")),
    }
}

/// Parse `OPEN,CLOSE` (frames).
pub fn parse_shutter(s: &str) -> Result<[f64; 2], String> {
    let v = parse_floats(s, &[2])?;
    Ok([v[0], v[1]])
}

/// Parse `X,Y,Z,NX,NY,NZ`: a holdout plane's point and normal.
pub fn parse_plane(s: &str) -> Result<HoldoutSpec, String> {
    let v = parse_floats(s, &[6])?;
    Ok(HoldoutSpec::Plane { point: DVec3::new(v[0], v[1], v[2]), normal: DVec3::new(v[3], v[4], v[5]) })
}

/// Parse `FILE.vdb[:GRID]`: a holdout level set.
pub fn parse_levelset(s: &str) -> Result<HoldoutSpec, String> {
    let (file, grid) = match s.rsplit_once(':') {
        Some((f, g)) if f.to_ascii_lowercase().ends_with(".vdb") && !g.is_empty() => (f, Some(g.to_string())),
        _ => (s, None),
    };
    if file.is_empty() {
        return Err("expected FILE.vdb or FILE.vdb:GRID".into());
    }
    Ok(HoldoutSpec::Levelset { file: file.into(), grid, isovalue: None })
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
    #[arg(long, value_name = "persp|ortho", value_parser = from_str::<ProjectionKind>)]
    pub camera: Option<ProjectionKind>,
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
    #[arg(long, value_parser = from_str::<PhaseFunction>, allow_hyphen_values = true)]
    pub phase: Option<PhaseFunction>,
    /// Grid interpolation of every volume: nearest, trilinear (default) or cubic (monotonic).
    #[arg(long, value_name = "nearest|trilinear|cubic", value_parser = from_str::<Interpolation>)]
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
    /// Render even when the estimated work (1e13 medium samples), memory (the machine's RAM) or
    /// --threads (8 per core) exceed nimbus's limits.
    #[arg(long)]
    pub no_limits: bool,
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
    #[arg(long, value_name = "brute|voxel|dsm", value_parser = from_str::<LightingKind>)]
    pub lighting: Option<LightingKind>,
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
    #[arg(long, value_name = "NAME", value_parser = from_str::<ShaderKind>)]
    pub shader: Option<ShaderKind>,
    /// Level-set isovalue, in the grid's value units (default 0).
    #[arg(long, value_name = "F", allow_hyphen_values = true)]
    pub isovalue: Option<f64>,
    /// Level-set surface colour (default 1,1,1).
    #[arg(long, value_name = "R,G,B", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub color: Option<DVec3>,
    /// Render only the window X0,Y0,X1,Y1 of the frame (pixels, ends exclusive, row 0 at the
    /// top); the EXR's data window is the crop inside the full display window.
    #[arg(long, value_name = "X0,Y0,X1,Y1", value_parser = parse_crop)]
    pub crop: Option<[u32; 4]>,
    /// Extra pass written as EXR channels: depth (Z), alpha, lightN (repeatable).
    #[arg(long = "pass", value_name = "NAME", value_parser = from_str::<Pass>)]
    pub passes: Vec<Pass>,
    /// Shutter interval in frames (each sample gets a time in it).
    #[arg(long, value_name = "OPEN,CLOSE", value_parser = parse_shutter, allow_hyphen_values = true)]
    pub shutter: Option<[f64; 2]>,
    /// Centre the shutter interval on frame 0 ([shutter] centered = true).
    #[arg(long)]
    pub shutter_centered: bool,
    /// Frame rate in frames per second: velocity grids (world units per second) move the density
    /// by v·t/fps at time t frames (default 24).
    #[arg(long, value_name = "F", allow_hyphen_values = true)]
    pub fps: Option<f64>,
    /// Also write a deep EXR (per pixel and sample: R, G, B, A premultiplied, Z, ZBack) through
    /// OpenImageIO; it flattens to the flat image.
    #[arg(long, value_name = "OUT.exr")]
    pub deep: Option<PathBuf>,
    /// Merge tolerance of the deep samples, absolute on alpha and premultiplied radiance
    /// (default 0.001; 0 keeps every piece that is not exactly collinear).
    #[arg(long, value_name = "F", allow_hyphen_values = true)]
    pub deep_tolerance: Option<f64>,
    /// EXR compression: none, rle, zips, zip (default), piz, pxr24, b44, b44a (deep: the first four).
    #[arg(long, value_name = "NAME", value_parser = from_str::<ExrCompression>)]
    pub compression: Option<ExrCompression>,
    /// Holdout plane through X,Y,Z with normal NX,NY,NZ: hides everything behind it (repeatable).
    #[arg(long, value_name = "X,Y,Z,NX,NY,NZ", value_parser = parse_plane, allow_hyphen_values = true)]
    pub holdout_plane: Vec<HoldoutSpec>,
    /// Holdout level set FILE.vdb (its first float grid, or :GRID), opaque (repeatable).
    #[arg(long, value_name = "FILE.vdb[:GRID]", value_parser = parse_levelset)]
    pub holdout_levelset: Vec<HoldoutSpec>,
    /// Holdout triangle mesh FILE.obj (world units), ray traced (repeatable).
    #[arg(long, value_name = "FILE.obj")]
    pub holdout_obj: Vec<PathBuf>,
    /// Holdout deep EXR of the same camera and resolution (repeatable).
    #[arg(long, value_name = "FILE.exr")]
    pub holdout_deep: Vec<PathBuf>,
    /// N for the N×N jittered rays per pixel tracing geometric holdouts (default 4).
    #[arg(long, value_name = "N")]
    pub holdout_samples: Option<u32>,
    /// Geometric holdouts also block shadow rays (they cast shadows on the volumes).
    #[arg(long)]
    pub holdout_shadows: bool,
    /// Alpha of the deep EXR: grey (default, A) or rgb (also AR, AG, AB, for chromatic media).
    #[arg(long, value_name = "grey|rgb", value_parser = from_str::<nimbus::render::DeepAlpha>)]
    pub deep_alpha: Option<nimbus::render::DeepAlpha>,
}

impl RenderArgs {
    /// The flags as a patch over the scene.
    pub fn patch(&self) -> ScenePatch {
        let a = self;
        ScenePatch {
            res: a.res,
            translate: a.translate,
            rotate: a.rotate,
            lookat: a.lookat,
            up: a.up,
            fov: a.fov,
            focal: a.focal,
            aperture: a.aperture,
            near: a.near,
            far: a.far,
            projection: a.camera,
            frame: a.frame,
            step: a.step,
            step_voxels: a.step_voxels,
            shadow_step: a.shadow_step,
            shadow_step_voxels: a.shadow_step_voxels,
            absorb: a.absorb,
            scatter: a.scatter,
            emission: a.emission,
            density_mult: a.density_mult,
            phase: a.phase,
            interp: a.interp,
            lights: a.light.clone(),
            point_lights: a.point_light.clone(),
            samples: a.samples,
            no_limits: a.no_limits,
            seed: a.seed,
            cutoff: a.cutoff,
            roulette: a.roulette,
            lighting: a.lighting,
            lighting_res: a.lighting_res,
            dsm_tolerance: a.dsm_tolerance,
            as_fog: a.as_fog,
            shader: a.shader,
            isovalue: a.isovalue,
            color: a.color,
            crop: a.crop,
            passes: a.passes.clone(),
            shutter: a.shutter,
            shutter_centered: a.shutter_centered,
            fps: a.fps,
            deep: a.deep.clone(),
            deep_tolerance: a.deep_tolerance,
            compression: a.compression,
            holdouts: a
                .holdout_plane
                .iter()
                .chain(&a.holdout_levelset)
                .cloned()
                .chain(a.holdout_obj.iter().map(|f| HoldoutSpec::Mesh { file: f.clone() }))
                .chain(a.holdout_deep.iter().map(|f| HoldoutSpec::Deep { file: f.clone() }))
                .collect(),
            holdout_samples: a.holdout_samples,
            holdout_shadows: a.holdout_shadows.then_some(true),
            deep_alpha: a.deep_alpha,
        }
    }

    /// The render job these flags describe: the input's scene with the flags applied.
    pub fn job(&self) -> Result<RenderJob, SceneError> {
        let mut spec = SceneSpec::from_input(&self.input, self.grid.clone())?;
        self.patch().apply(&mut spec)?;
        Ok(RenderJob { spec, output: self.output.clone(), png: self.png.clone(), threads: self.threads, half: self.half })
    }
}


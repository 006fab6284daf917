//! Scene → render core: loads the grids a [`SceneSpec`] names (through a [`Loader`]), decides how
//! each volume renders (fog, or a level set as a surface), builds materials, lights, lighting
//! strategies, the camera (by default framing the volumes' active voxels from +Z) and the render
//! settings. Every check happens here, before anything is rendered or written.

use super::error::invalid;
use super::load::{Loader, SharedGrid};
use super::spec::{CameraSpec, ChannelRef, LightShape, LightSpec, LightingKind, MaterialSpec, ProjectionKind, RenderAs, RenderSpec, SceneSpec, ScaleSpec, ShaderKind, VolumeSpec};
use super::SceneError;
use crate::camera::{Camera, Projection};
use crate::field::SparseField;
use crate::geom::box_corners;
use crate::grid::GridClass;
use crate::levelset::sdf_to_fog;
use crate::progress::Observer;
use crate::render::lighting::MAX_DSM_RESOLUTION;
use crate::render::{Deformation, LevelSetSurface, Light, LightingStrategy, Material, MotionKeys, PhaseFunction, RenderSettings, Scene, SurfaceShader, VelocityLayout, VoxelVolume, Xform};
use glam::{DMat4, DVec3};
use std::sync::Arc;

/// A scene ready to render: the render core's scene, the camera, the settings and the notes that
/// were reported while building it.
pub struct Prepared {
    /// Media, surfaces, lights and lighting strategies.
    pub scene: Scene,
    /// The camera (a `RayGenerator` clipped to its near/far depths).
    pub camera: Camera,
    /// Image, step, sampling, crop, passes and shutter settings.
    pub settings: RenderSettings,
    /// Notes for the user, in the order they were reported.
    pub notes: Vec<String>,
}

/// Build the render core's inputs from `spec`, reading grids through `loader` and reporting each
/// note to `observer` as it arises.
pub fn prepare(spec: &SceneSpec, loader: &mut Loader, observer: &dyn Observer) -> Result<Prepared, SceneError> {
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
    let (shutter, fps) = spec.shutter.resolve()?;
    let mut notes = Vec::new();
    let mut note = |n: String| {
        observer.note(&n);
        notes.push(n);
    };
    let aspect = width as f64 / height as f64;
    let cull_camera = placed_camera(&spec.camera, aspect)?;
    let mut loaded = Vec::new();
    for (i, v) in spec.volumes.iter().enumerate() {
        let modeled = match v.model {
            Some(_) => model_volume(i, v, loader, &mut note, cull_camera.as_ref(), [width, height])?,
            None => [None, None, None],
        };
        loaded.push(load_volume(v, modeled, loader, &mut note, (shutter, fps))?);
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
    let apexes: Vec<(usize, DVec3)> = loaded.iter().enumerate().filter_map(|(i, l)| l.apex.map(|a| (i, a))).collect();
    for l in loaded {
        lo = lo.min(l.ws_lo);
        hi = hi.max(l.ws_hi);
        match l.surface {
            Some(s) => scene.surfaces.push(s),
            None => scene.media.push(Box::new(l.volume.expect("fog volumes carry a medium"))),
        }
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
        crop: spec.film.window(),
        passes: spec.film.passes.clone(),
        shutter,
        ..RenderSettings::default()
    };
    settings.validate()?;
    let camera = build_moving_camera(&spec.camera, aspect, lo, hi, any_voxel)?;
    for (i, apex) in apexes {
        let eye = camera.ws_position();
        if camera.is_perspective() && (apex - eye).length() > 1e-6 * (1.0 + eye.length().max(apex.length())) {
            note(format!(
                "volume {}: its frustum buffer's apex {apex} is not the render camera's eye {eye}: the buffer was made for another camera, so its detail does not follow this view (rendered through the generic path, which is exact)",
                i + 1
            ));
        }
    }
    let estimate = Estimate::of(&scene, &settings, lo, hi);
    if !r.no_limits.unwrap_or(false) {
        estimate.check(&Limits::default(), &settings)?;
    }
    Ok(Prepared { scene, camera, settings, notes })
}

/// What nimbus refuses to start without `--no-limits` (`render.no_limits = true`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Largest estimated number of medium samples (camera and shadow steps over every ray).
    pub work: f64,
    /// Largest estimated bytes of the render's own buffers.
    pub bytes: f64,
    /// Largest number of render threads per available core.
    pub threads_per_core: usize,
}

/// Default work limit: about an hour or more of marching on a small machine.
pub const MAX_WORK: f64 = 1e13;

impl Default for Limits {
    /// [`MAX_WORK`] medium samples, the machine's RAM (16 GiB when unknown), 8 threads per core.
    fn default() -> Self {
        Limits { work: MAX_WORK, bytes: physical_memory().unwrap_or(16u64 << 30) as f64, threads_per_core: 8 }
    }
}

/// Total RAM in bytes (Linux `/proc/meminfo`), if known.
pub fn physical_memory() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = s.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// An upper estimate of a render's work and memory, made before anything is allocated: every
/// camera ray is taken to cross the scene's whole diagonal, and at every step to march a shadow
/// ray across it to each brute-force light.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// Camera rays (window pixels × N²).
    pub rays: f64,
    /// Camera steps per ray.
    pub steps_per_ray: f64,
    /// Medium samples per camera step (1 plus the shadow steps toward brute-force lights).
    pub samples_per_step: f64,
    /// Bytes of the image, pass and tile buffers, the surfaces' copies of their level sets, the
    /// voxelized-lighting buffers and the deep shadow maps.
    pub bytes: f64,
}

impl Estimate {
    /// Estimate for `scene` rendered with `settings`, the scene's world box being `[lo, hi]`.
    pub fn of(scene: &Scene, settings: &RenderSettings, lo: DVec3, hi: DVec3) -> Self {
        let diag = (hi - lo).length();
        let win = settings.window();
        let px = win.width() as f64 * win.height() as f64;
        let n = settings.samples_per_axis as f64;
        let rays = px * n * n;
        let steps_per_ray = diag / settings.step + 1.0;
        let brute = (0..scene.lights.len()).filter(|&i| matches!(scene.lighting.get(i), None | Some(LightingStrategy::BruteForce))).count();
        let samples_per_step = 1.0 + brute as f64 * (diag / settings.shadow_step + 1.0);
        // Tile output, image, EXR copy (16 bytes each), passes, per-pixel pass accumulators.
        let pass_floats: usize = settings.passes.iter().map(|p| p.channels()).sum();
        let per_px = 48.0 + 8.0 * pass_floats as f64 + if settings.passes.is_empty() { 0.0 } else { 56.0 + 24.0 * scene.lights.len() as f64 };
        let mut bytes = px * per_px;
        bytes += scene.surfaces.iter().map(|s| s.field().memory_bytes() as f64).sum::<f64>();
        for (i, s) in scene.lighting.iter().enumerate().take(scene.lights.len()) {
            match *s {
                LightingStrategy::BruteForce => {}
                LightingStrategy::Voxelized { scale } => {
                    for m in &scene.media {
                        if let Some((g, _)) = m.voxel_grid() {
                            let (dense, _) = g.block_counts();
                            let voxels = (dense as f64 + 1.0) * g.block_size().voxels() as f64 / (scale * scale * scale).max(1e-300);
                            bytes += voxels * 12.0;
                        }
                    }
                }
                LightingStrategy::DeepShadowMap { resolution, .. } => {
                    let faces = if scene.lights[i].is_distant() { 1.0 } else { 6.0 };
                    // Offsets plus a few compressed vertices (depth + RGB) per pixel.
                    bytes += faces * (resolution as f64).powi(2) * (4.0 + 4.0 * 16.0);
                }
            }
        }
        Estimate { rays, steps_per_ray, samples_per_step, bytes }
    }

    /// Estimated medium samples: rays × steps per ray × samples per step.
    pub fn work(&self) -> f64 {
        self.rays * self.steps_per_ray * self.samples_per_step
    }

    /// Refuse an estimate beyond `limits`, naming the setting to change and a value that fits.
    pub fn check(&self, limits: &Limits, settings: &RenderSettings) -> Result<(), SceneError> {
        let work = self.work();
        if work.is_nan() || work > limits.work {
            let k = limits.work / work;
            let n = settings.samples_per_axis;
            let hint = if n > 1 && self.rays / (n as f64 * n as f64) * self.steps_per_ray * self.samples_per_step <= limits.work {
                format!("--samples {} or fewer", ((n as f64 * k.sqrt()).floor() as u64).max(1))
            } else if self.samples_per_step > self.steps_per_ray {
                format!("--shadow-step (now {:.3e} world units) of at least {:.3e}", settings.shadow_step, settings.shadow_step / k)
            } else {
                format!("--step (now {:.3e} world units) of at least {:.3e}, or a smaller --res", settings.step, settings.step / k)
            };
            return Err(invalid(format!(
                "this render would take about {work:.2e} medium samples ({:.3e} camera rays × {:.3e} steps × {:.3e} samples per step), \
                 more than the limit of {:.0e}: use {hint}, or pass --no-limits (render.no_limits = true) to render anyway",
                self.rays, self.steps_per_ray, self.samples_per_step, limits.work
            )));
        }
        if self.bytes.is_nan() || self.bytes > limits.bytes {
            return Err(invalid(format!(
                "this render would need about {:.2e} bytes of buffers (image and passes, surfaces, lighting), more than this \
                 machine's {:.2e}: use a smaller --res, --crop, --lighting-res, or pass --no-limits (render.no_limits = true)",
                self.bytes, limits.bytes
            )));
        }
        Ok(())
    }
}

/// Refuse more than `limits.threads_per_core` threads per available core (`no_limits` lifts it).
pub fn check_threads(threads: usize, limits: &Limits) -> Result<(), SceneError> {
    if threads == 0 {
        return Err(invalid("--threads must be at least 1"));
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let max = cores.saturating_mul(limits.threads_per_core);
    if threads > max {
        return Err(invalid(format!(
            "--threads {threads}: this machine has {cores} core(s); use at most {max} (images do not depend on it), or pass --no-limits"
        )));
    }
    Ok(())
}

/// The camera when its placement does not depend on the volumes (a `translate` is given, and an
/// orthographic camera has its `frame`): modeled volumes cull against it.
fn placed_camera(c: &CameraSpec, aspect: f64) -> Result<Option<Camera>, SceneError> {
    // A moving camera sees more than any one of its poses: no culling.
    if !c.motion.is_empty() || c.translate.is_none() || (c.projection == Some(ProjectionKind::Ortho) && c.frame.is_none()) {
        return Ok(None);
    }
    // The box is unused once the camera is placed; the culling camera clips at its own near plane
    // when one is given, at a billionth of a world unit otherwise.
    build_camera(c, aspect, DVec3::ZERO, DVec3::ONE, 1e-7).map(Some)
}

/// The loader key of volume `v`'s model (its whole spec: the same model is rasterized once).
fn model_key(v: &VolumeSpec, camera: Option<&Camera>, res: [u32; 2]) -> String {
    let frustum_res = v.model.as_ref().and_then(|m| m.frustum.as_ref()).map(|_| res);
    format!("{:?} {:?} {frustum_res:?}", v.model, camera.map(|c| (c.camera_to_world(), c.projection(), c.aspect(), c.near(), c.far())))
}

/// Rasterize volume `i`'s model (once per loader) into an in-memory density grid, and report what
/// it allocated as a note.
fn model_volume(i: usize, v: &VolumeSpec, loader: &mut Loader, note: &mut dyn FnMut(String), camera: Option<&Camera>, res: [u32; 2]) -> Result<[Option<Arc<SharedGrid>>; 3], SceneError> {
    if v.file.is_some() || !v.grids.is_empty() {
        return Err(invalid(format!("volume {}: give a file, in-memory grids or a model, not several", i + 1)));
    }
    let mut report = None;
    let key = model_key(v, camera, res);
    let mut channels = (None, None);
    let g = loader.built(key.clone(), || {
        let m = rasterize_volume(i, v, camera, res, SplatEngine::Native, &crate::progress::Silent)?;
        report = Some(m.report);
        channels = (m.velocity, m.color);
        Ok(SharedGrid { name: v.grid.clone().unwrap_or_else(|| "density".into()), class: GridClass::FogVolume, data: crate::scene::SharedData::Float(Arc::new(m.density)) })
    })?;
    let mut vec3 = |suffix: &str, f: Option<SparseField<glam::Vec3>>| -> Result<Option<Arc<SharedGrid>>, SceneError> {
        let k = format!("{key}/{suffix}");
        match f {
            Some(f) => loader.built(k, || Ok(SharedGrid { name: suffix.into(), class: GridClass::Unknown, data: crate::scene::SharedData::Vec3(Arc::new(f)) })).map(Some),
            None => Ok(loader.built_get(&k)),
        }
    };
    let velocity = vec3("v", channels.0)?;
    let color = vec3("Cd", channels.1)?;
    if let Some(r) = report {
        note(format!(
            "volume {}: modeled {} primitive(s) ({} culled) at voxel size {:.4e}: {} blocks, {:.1} MiB allocated of a {:.1} MiB dense domain",
            i + 1,
            r.primitives,
            r.culled,
            r.voxel_size,
            r.allocated_blocks,
            r.allocated_bytes as f64 / (1 << 20) as f64,
            r.dense_bytes as f64 / (1 << 20) as f64
        ));
    }
    Ok([Some(g), velocity, color])
}

/// Rasterize the model of volume `i` (culling against `camera` unless the model says not to).
/// A modeled volume's grids: density, and the velocity and colour its points carried.
struct ModeledGrids {
    density: SparseField<f32>,
    velocity: Option<SparseField<glam::Vec3>>,
    color: Option<SparseField<glam::Vec3>>,
    report: crate::model::ModelReport,
}

fn rasterize_volume(
    i: usize,
    v: &VolumeSpec,
    camera: Option<&Camera>,
    res: [u32; 2],
    engine: SplatEngine,
    observer: &dyn Observer,
) -> Result<ModeledGrids, SceneError> {
    let m = v.model.as_ref().ok_or_else(|| invalid(format!("volume {} has no model", i + 1)))?;
    let merr = |source| SceneError::Model { volume: i + 1, source };
    if m.primitives.is_empty() {
        return Err(merr(crate::model::ModelError::Invalid("model has no primitive ([[volume.model.primitive]])".into())));
    }
    let names: Vec<String> = m.primitives.iter().enumerate().map(|(k, p)| format!("primitive {} ({})", k + 1, p.kind())).collect();
    let (splats, rasters): (Vec<usize>, Vec<usize>) = (0..m.primitives.len()).partition(|&k| m.primitives[k].is_points());
    if m.lattice == Some(crate::model::spec::ModelLattice::Points) {
        return rasterize_on_points_lattice(m, &names, engine).map_err(merr);
    }
    let resolution = m.resolution().map_err(merr)?;
    let voxel = match resolution {
        crate::model::Resolution::VoxelSize(h) => Some(h),
        crate::model::Resolution::LongestAxis(_) => None,
    };
    let prims = rasters.iter().map(|&k| m.primitives[k].build(&names[k], voxel)).collect::<Result<Vec<_>, _>>().map_err(merr)?;
    let refs: Vec<&dyn crate::model::Primitive> = prims.iter().map(|b| b.as_ref()).collect();
    let raster_names: Vec<String> = rasters.iter().map(|&k| names[k].clone()).collect();
    let max_memory = m.max_memory().map_err(merr)?;
    if let Some(fs) = &m.frustum {
        let fb = fs.buffer().map_err(merr)?;
        let cam = camera.ok_or_else(|| {
            merr(crate::model::ModelError::Invalid(
                "frustum buffer: it is tied to the render camera, so [camera] needs its translate (and frame for an orthographic camera)".into(),
            ))
        })?;
        return rasterize_frustum_volume(m, &names, &splats, &refs, &raster_names, &fb, cam, res, max_memory, engine, observer).map_err(merr);
    }
    if engine == SplatEngine::OpenVdb && !splats.is_empty() {
        return Err(merr(crate::model::ModelError::Invalid(format!(
            "{}: --engine openvdb splats points into frustum buffers only ([volume.model.frustum]); this model has a uniform buffer (use --engine native)",
            names[splats[0]]
        ))));
    }
    if !splats.is_empty() && !matches!(resolution, crate::model::Resolution::VoxelSize(_)) {
        return Err(merr(crate::model::ModelError::Invalid(format!("{}: a model with points needs voxel_size (not resolution)", names[splats[0]]))));
    }
    let settings = crate::model::ModelSettings {
        resolution,
        max_memory,
        camera: if m.cull.unwrap_or(true) { camera.cloned() } else { None },
        cull_padding: m.cull_padding.unwrap_or(0.1),
    };
    let (mut field, mut report) = crate::model::rasterize(&refs, &raster_names, &settings, observer).map_err(merr)?;
    report.primitives = m.primitives.len();
    let h = report.voxel_size;
    let (mut velocity, mut color) = (None, None);
    for &k in &splats {
        // Scene files resolve relative point files when parsed; in-code specs are relative to the
        // working directory.
        let (pc, filter, shutter_seconds) = m.primitives[k].points(&names[k], std::path::Path::new(".")).map_err(merr)?;
        let s = crate::model::SplatSettings { voxel_size: h, origin: glam::DVec3::ZERO, filter, shutter_seconds, max_memory: max_memory.saturating_sub(report.allocated_bytes) };
        let (g, _) = crate::model::splat_mass(&pc, &s).map_err(merr)?;
        crate::model::modeler::add_scaled(&mut field, &g, 1.0 / (h * h * h));
        // The first point set carrying velocity (colour) gives the volume its channel.
        let avg = crate::model::SplatSettings { filter: crate::model::SplatFilter::Trilinear, shutter_seconds: 0.0, ..s };
        if velocity.is_none()
            && let Some(vv) = &pc.v
        {
            velocity = Some(crate::model::transfer_average_vec3(&pc, vv, &avg).map_err(merr)?);
        }
        if color.is_none()
            && let Some(cd) = &pc.cd
        {
            color = Some(crate::model::transfer_average_vec3(&pc, cd, &avg).map_err(merr)?);
        }
    }
    if !splats.is_empty() {
        report.allocated_blocks = field.blocks().filter(|(_, b)| matches!(b, crate::field::Block::Dense(_))).count();
        report.allocated_bytes = report.allocated_blocks as u64 * crate::model::modeler::BLOCK_BYTES;
        report.domain = field.data_window();
        let d = report.domain.dims().as_dvec3();
        report.dense_bytes = (d.x * d.y * d.z * 4.0) as u64;
    }
    Ok(ModeledGrids { density: field, velocity, color, report })
}

/// The `lattice = "points"` branch of [`rasterize_volume`]: every primitive a `.vdb` points file,
/// all on one uniform transform; the buffer's voxels are the files' (voxel size and origin from
/// the transform), so each file's leaves are the splat's blocks and its points are binned by
/// their leaf runs, not sorted.
fn rasterize_on_points_lattice(m: &crate::model::ModelSpec, names: &[String], engine: SplatEngine) -> Result<ModeledGrids, crate::model::ModelError> {
    use crate::model::{ModelError, SplatFilter, SplatSettings};
    let inv = |k: usize, msg: String| ModelError::Invalid(format!("{}: {msg}", names[k]));
    if m.frustum.is_some() || m.resolution.is_some() {
        return Err(ModelError::Invalid("model: lattice = \"points\" takes the voxels from the points file; remove [volume.model.frustum] and resolution".into()));
    }
    if engine == SplatEngine::OpenVdb {
        return Err(ModelError::Invalid("model: --engine openvdb splats into frustum buffers only; lattice = \"points\" is a uniform buffer (use --engine native)".into()));
    }
    let max_memory = m.max_memory()?;
    let mut files = Vec::with_capacity(m.primitives.len());
    for (k, p) in m.primitives.iter().enumerate() {
        let is_vdb = matches!(p, crate::model::PrimitiveSpec::Points { file, .. } if file.extension().is_some_and(|e| e.eq_ignore_ascii_case("vdb")));
        if !is_vdb {
            return Err(inv(k, "lattice = \"points\" needs every primitive to be a points primitive with a .vdb file (or use the default lattice)".into()));
        }
        files.push(p.point_file(&names[k], std::path::Path::new("."))?);
    }
    let lat = files[0].lattice.ok_or_else(|| {
        inv(0, format!("{}: lattice = \"points\" needs a uniform linear transform (scale + translation), the file has another", files[0].path.display()))
    })?;
    for (k, f) in files.iter().enumerate() {
        if f.lattice != Some(lat) {
            return Err(inv(k, format!("{} is on another transform than {} (voxel size and translation must be equal for lattice = \"points\")", f.path.display(), files[0].path.display())));
        }
    }
    let h = lat.voxel_size;
    if let Some(v) = m.voxel_size
        && v != h
    {
        return Err(ModelError::Invalid(format!("model: voxel_size {v} differs from the points file's voxel size {h} with lattice = \"points\" (give {h} or omit voxel_size)")));
    }
    // OpenVDB centres index i on translation + i·h: nimbus's voxel i covers [o + i·h, o + (i+1)·h).
    let origin = lat.translation - 0.5 * h;
    let (mut field, mut velocity, mut color): (Option<SparseField<f32>>, _, _) = (None, None, None);
    let mut used = 0u64;
    for f in &files {
        let s = SplatSettings { voxel_size: h, origin, filter: f.filter, shutter_seconds: f.shutter_seconds, max_memory: max_memory.saturating_sub(used) };
        let (g, rep) = crate::model::splat_mass_runs(&f.cloud, f.runs.as_ref(), &s)?;
        used += rep.allocated_bytes;
        match field.as_mut() {
            None => field = Some(crate::model::modeler::scaled(g, 1.0 / (h * h * h))),
            Some(d) => crate::model::modeler::add_scaled(d, &g, 1.0 / (h * h * h)),
        }
        let avg = SplatSettings { filter: SplatFilter::Trilinear, shutter_seconds: 0.0, ..s };
        if velocity.is_none()
            && let Some(vv) = &f.cloud.v
        {
            velocity = Some(crate::model::transfer_average_vec3_runs(&f.cloud, vv, f.runs.as_ref(), &avg)?);
        }
        if color.is_none()
            && let Some(cd) = &f.cloud.cd
        {
            color = Some(crate::model::transfer_average_vec3_runs(&f.cloud, cd, f.runs.as_ref(), &avg)?);
        }
    }
    let field = field.expect("a model has a primitive");
    let allocated_blocks = field.blocks().filter(|(_, b)| matches!(b, crate::field::Block::Dense(_))).count();
    let domain = field.data_window();
    let d = domain.dims().as_dvec3();
    let report = crate::model::ModelReport {
        primitives: m.primitives.len(),
        culled: 0,
        voxel_size: h,
        domain,
        candidate_blocks: 0,
        allocated_blocks,
        allocated_bytes: allocated_blocks as u64 * crate::model::modeler::BLOCK_BYTES,
        dense_bytes: (d.x * d.y * d.z * 4.0) as u64,
    };
    Ok(ModeledGrids { density: field, velocity, color, report })
}

/// The frustum-buffer branch of [`rasterize_volume`]: near/far fitted to the primitives' and
/// points' bounds, primitives rasterized and points splatted into the same buffer.
#[allow(clippy::too_many_arguments)]
fn rasterize_frustum_volume(
    m: &crate::model::ModelSpec,
    names: &[String],
    splats: &[usize],
    refs: &[&dyn crate::model::Primitive],
    raster_names: &[String],
    fb: &crate::model::FrustumBuffer,
    cam: &Camera,
    res: [u32; 2],
    max_memory: u64,
    engine: SplatEngine,
    observer: &dyn Observer,
) -> Result<ModeledGrids, crate::model::ModelError> {
    use crate::model::frustum::{splat_mass_frustum, transfer_average_vec3_frustum};
    let clouds = splats.iter().map(|&k| m.primitives[k].points(&names[k], std::path::Path::new("."))).collect::<Result<Vec<_>, _>>()?;
    let (mut lo, mut hi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
    for p in refs {
        let (a, b) = p.world_bounds(0.0);
        (lo, hi) = (lo.min(a), hi.max(b));
    }
    for (pc, _, sh) in &clouds {
        for (i, p) in pc.p.iter().enumerate() {
            let q = pc.v.as_ref().map_or(*p, |v| *p + v[i] * *sh);
            (lo, hi) = (lo.min(p.min(q)), hi.max(p.max(q)));
        }
    }
    let map = fb.mapping(cam, res, Some((lo, hi)))?;
    let settings = crate::model::ModelSettings { max_memory, camera: None, ..crate::model::ModelSettings::default() };
    let (mut field, mut report) = crate::model::rasterize_frustum(refs, raster_names, &settings, &map, observer)?;
    report.primitives = m.primitives.len();
    let (mut velocity, mut color) = (None, None);
    for (k, (pc, filter, shutter_seconds)) in clouds.iter().enumerate() {
        let g = match engine {
            SplatEngine::Native => splat_mass_frustum(pc, &map, *filter, *shutter_seconds, max_memory.saturating_sub(report.allocated_bytes))?.0,
            SplatEngine::OpenVdb => splat_frustum_openvdb(pc, *filter, *shutter_seconds, &map, &names[splats[k]])?,
        };
        crate::model::modeler::add_scaled(&mut field, &g, 1.0);
        if velocity.is_none()
            && let Some(vv) = &pc.v
        {
            velocity = Some(transfer_average_vec3_frustum(pc, vv, &map, max_memory)?);
        }
        if color.is_none()
            && let Some(cd) = &pc.cd
        {
            color = Some(transfer_average_vec3_frustum(pc, cd, &map, max_memory)?);
        }
    }
    if !clouds.is_empty() {
        report.allocated_blocks = field.blocks().filter(|(_, b)| matches!(b, crate::field::Block::Dense(_))).count();
        report.allocated_bytes = report.allocated_blocks as u64 * crate::model::modeler::BLOCK_BYTES;
    }
    Ok(ModeledGrids { density: field, velocity, color, report })
}

/// Which splatter puts points into frustum buffers (`nimbus model --engine`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SplatEngine {
    /// nimbus's splat ([`crate::model::frustum::splat_mass_frustum`]).
    #[default]
    Native,
    /// OpenVDB's `points::FrustumRasterizer` (accumulate, no radius) on the buffer's frustum
    /// transform: `filter = "nearest"` and `distribution = "uniform"` only.
    OpenVdb,
}

/// Points splatted into the frustum buffer on `map` by OpenVDB's `FrustumRasterizer` through a
/// temporary PointDataGrid file: each point's mass into its voxel (or along the voxel-space
/// chord of its smear, two motion samples), divided by the voxel's world volume as nimbus's
/// splat does (docs/BENCHMARKS.md, cross-check). `what` names the primitive in errors.
fn splat_frustum_openvdb(pc: &crate::model::PointCloud, filter: crate::model::SplatFilter, shutter: f64, map: &crate::mapping::FrustumMapping, what: &str) -> Result<SparseField<f32>, crate::model::ModelError> {
    use crate::model::ModelError;
    use crate::vdb::points::{FrustumAccumulate, PointBlur, VdbPoints, frustum_accumulate_into, write_points};
    if filter != crate::model::SplatFilter::Nearest {
        return Err(ModelError::Invalid(format!("{what}: --engine openvdb accumulates each point into one voxel (OpenVDB's FrustumRasterizer without radius): give filter = \"nearest\"")));
    }
    let f = crate::vdb::frustum_to_vdb(map).map_err(|e| ModelError::Invalid(format!("{what}: --engine openvdb needs distribution = \"uniform\" in [volume.model.frustum] ({e})")))?;
    let pc = crate::model::frustum::points_reaching(pc, map, shutter);
    if pc.is_empty() {
        let e = map.extents();
        let mut f = SparseField::new(e, e, 0.0f32);
        f.set_mapping_exact(crate::mapping::Mapping::Frustum(map.clone()));
        return Ok(f);
    }
    let io = |e: String| ModelError::Invalid(format!("{what}: OpenVDB's frustum rasterizer: {e}"));
    let dir = tempfile::tempdir().map_err(|e| io(format!("temporary directory: {e}")))?;
    let blur = (shutter > 0.0 && pc.v.is_some()).then_some(PointBlur { open: 0.0, close: (shutter * 24.0) as f32, fps: 24.0, samples: 2 });
    let pts = VdbPoints {
        p: pc.p.iter().map(|p| p.to_array()).collect(),
        density: pc.density.as_ref().map(|m| m.iter().map(|x| *x as f32).collect()),
        v: pc.v.as_ref().filter(|_| blur.is_some()).map(|v| v.iter().map(|x| x.as_vec3().to_array()).collect()),
        pscale: None,
        cd: None,
    };
    // The points' own transform only stores positions: a voxel of the buffer's near-plane size.
    let (lo, hi) = map.vs_box();
    let h = map.voxel_size(map.voxel_to_world(DVec3::new(0.5 * (lo.x + hi.x), 0.5 * (lo.y + hi.y), lo.z))).min_element();
    let (inp, out) = (dir.path().join("points.vdb"), dir.path().join("raster.vdb"));
    write_points(&inp, "points", &pts, h).map_err(|e| io(e.to_string()))?;
    let attr = if pts.density.is_some() { "density" } else { "" };
    frustum_accumulate_into(&inp, "points", attr, &f, FrustumAccumulate { blur, ..Default::default() }, &out, "density").map_err(|e| io(e.to_string()))?;
    let g = crate::vdb::read_file(&out, None).map_err(|e| io(e.to_string()))?;
    let mass = g.grids.first().and_then(|(g, _)| g.as_float()).ok_or_else(|| io("no float grid came back".into()))?;
    Ok(crate::model::frustum::mass_to_density_frustum(mass, map))
}

/// Model every volume of `spec` that has a model, returning each grid (named `density`, or
/// `density_N` for volume N when there are several) with what it allocated.
pub fn model_volumes(spec: &SceneSpec, observer: &dyn Observer) -> Result<Vec<(crate::grid::Grid, crate::model::ModelReport)>, SceneError> {
    model_volumes_with(spec, SplatEngine::Native, observer)
}

/// [`model_volumes`] with points splatted into frustum buffers by `engine`.
pub fn model_volumes_with(spec: &SceneSpec, engine: SplatEngine, observer: &dyn Observer) -> Result<Vec<(crate::grid::Grid, crate::model::ModelReport)>, SceneError> {
    let [w, h] = spec.render.res.unwrap_or([640, 360]);
    let camera = placed_camera(&spec.camera, w.max(1) as f64 / h.max(1) as f64)?;
    let modeled: Vec<usize> = (0..spec.volumes.len()).filter(|&i| spec.volumes[i].model.is_some()).collect();
    if modeled.is_empty() {
        return Err(invalid("the scene has no modeled volume ([[volume]] with a model)"));
    }
    let mut out = Vec::new();
    for &i in &modeled {
        let v = &spec.volumes[i];
        let g = rasterize_volume(i, v, camera.as_ref(), [w, h], engine, observer)?;
        let suffix = if modeled.len() > 1 { format!("_{}", i + 1) } else { String::new() };
        let name = v.grid.clone().unwrap_or_else(|| format!("density{suffix}"));
        out.push((crate::grid::Grid::float(name, GridClass::FogVolume, g.density), g.report.clone()));
        if let Some(f) = g.velocity {
            // The weighted-average transfer gives voxel-centre values: not a staggered grid.
            out.push((crate::grid::Grid::vec3(format!("v{suffix}"), GridClass::Unknown, f), g.report.clone()));
        }
        if let Some(f) = g.color {
            out.push((crate::grid::Grid::vec3(format!("Cd{suffix}"), GridClass::Unknown, f), g.report.clone()));
        }
    }
    Ok(out)
}

/// One loaded volume: a medium or a surface, with its world box and finest voxel.
struct Loaded {
    volume: Option<VoxelVolume>,
    surface: Option<LevelSetSurface>,
    /// World-space corners of the active voxels' box.
    ws_lo: DVec3,
    ws_hi: DVec3,
    voxel_size: f64,
    /// World apex of a frustum-mapped (tapered) medium.
    apex: Option<DVec3>,
}

/// Per-axis lengths of the linear part: the world size of one voxel along each voxel axis.
fn voxel_size_of(m: &DMat4) -> f64 {
    let s = [m.x_axis.truncate().length(), m.y_axis.truncate().length(), m.z_axis.truncate().length()];
    s.into_iter().fold(f64::INFINITY, f64::min)
}

/// The volume's object motion (`[[volume.motion]]`), `None` without keys. Keys inherit the
/// volume's `translate`/`rotate`/`scale` for what they leave out.
fn volume_motion(v: &VolumeSpec) -> Result<Option<MotionKeys>, SceneError> {
    if v.motion.is_empty() {
        return Ok(None);
    }
    let keys = v
        .motion
        .iter()
        .map(|k| {
            let s = match k.scale.or(v.scale) {
                None => DVec3::ONE,
                Some(ScaleSpec::Uniform(x)) => DVec3::splat(x),
                Some(ScaleSpec::Axes(a)) => a,
            };
            let r = k.rotate.or(v.rotate).unwrap_or(DVec3::ZERO);
            (k.time, Xform::from_trs_degrees(k.translate.or(v.translate).unwrap_or(DVec3::ZERO), r, s))
        })
        .collect();
    MotionKeys::new(keys).map(Some).map_err(|e| invalid(format!("volume {}: [[volume.motion]] {e}", v.source_name())))
}

/// The camera of the spec with its motion keys (`[[camera.motion]]`), each key a full camera
/// spec: the camera's own keys overridden by the key's.
fn build_moving_camera(c: &CameraSpec, aspect: f64, lo: DVec3, hi: DVec3, voxel: f64) -> Result<Camera, SceneError> {
    let cam = build_camera(c, aspect, lo, hi, voxel)?;
    if c.motion.is_empty() {
        return Ok(cam);
    }
    let mut poses = Vec::with_capacity(c.motion.len());
    for (i, k) in c.motion.iter().enumerate() {
        let mut kc = CameraSpec { motion: Vec::new(), ..c.clone() };
        if k.translate.is_some() {
            kc.translate = k.translate;
        }
        if k.rotate.is_some() {
            (kc.rotate, kc.lookat) = (k.rotate, None);
        }
        if k.lookat.is_some() {
            kc.lookat = k.lookat;
        }
        if k.up.is_some() {
            kc.up = k.up;
        }
        // An unplaced camera keeps the framing eye of the camera itself.
        if kc.translate.is_none() {
            kc.translate = Some(cam.ws_position());
            if kc.lookat.is_none() && kc.rotate.is_none() {
                kc.lookat = Some(0.5 * (lo + hi));
            }
        }
        let kcam = build_camera(&kc, aspect, lo, hi, voxel).map_err(|e| invalid(format!("[[camera.motion]] key {} (time {}): {e}", i + 1, k.time)))?;
        poses.push((k.time, kcam.camera_to_world()));
    }
    cam.with_motion(&poses).map_err(|e| invalid(format!("[[camera.motion]]: {e}")))
}

/// The volume's own placement: `T · Rz·Ry·Rx · S`, applied after the grid's mapping.
fn user_transform(v: &VolumeSpec) -> Result<DMat4, SceneError> {
    let t = v.translate.unwrap_or(DVec3::ZERO);
    let r = v.rotate.unwrap_or(DVec3::ZERO);
    let s = match v.scale {
        None => DVec3::ONE,
        Some(ScaleSpec::Uniform(k)) => DVec3::splat(k),
        Some(ScaleSpec::Axes(a)) => a,
    };
    if !t.is_finite() || !r.is_finite() || !s.is_finite() || s.cmpeq(DVec3::ZERO).any() {
        return Err(invalid(format!("volume {}: translate/rotate must be finite, scale finite and non-zero", v.source_name())));
    }
    Ok(DMat4::from_translation(t)
        * DMat4::from_rotation_z(r.z.to_radians())
        * DMat4::from_rotation_y(r.y.to_radians())
        * DMat4::from_rotation_x(r.x.to_radians())
        * DMat4::from_scale(s))
}

/// Grid `name` (or the first float grid) of volume `v`: from its in-memory grids, else its file.
fn resolve(v: &VolumeSpec, loader: &mut Loader, name: Option<&str>) -> Result<Arc<SharedGrid>, SceneError> {
    if v.model.is_some() {
        return Err(SceneError::Volume {
            source_name: v.source_name(),
            reason: format!("a modeled volume has no grid '{}' of its own: name channels of a file as {{ file = …, grid = … }}", name.unwrap_or("density")),
        });
    }
    if !v.grids.is_empty() || v.file.is_none() {
        let found = match name {
            Some(n) => v.grids.iter().find(|g| g.name == n),
            None => v.grids.iter().find(|g| g.as_float().is_some()),
        };
        return found.cloned().ok_or_else(|| SceneError::Volume {
            source_name: v.source_name(),
            reason: match name {
                Some(n) => format!("no grid named '{n}'"),
                None => "has no float grid to render".into(),
            },
        });
    }
    let file = v.file.as_deref().expect("checked above");
    loader.grid(file, name)
}

/// Grid of a channel reference of volume `v`.
fn channel(v: &VolumeSpec, loader: &mut Loader, c: &ChannelRef) -> Result<Arc<SharedGrid>, SceneError> {
    match c {
        ChannelRef::Name(n) => resolve(v, loader, Some(n)),
        ChannelRef::InFile { file, grid } => loader.grid(file, Some(grid)),
    }
}

/// Load one volume: read its grids, decide surface or fog (converting a level set to fog if asked),
/// attach channels, check it has active voxels.
fn load_volume(
    v: &VolumeSpec,
    [density, model_velocity, model_color]: [Option<Arc<SharedGrid>>; 3],
    loader: &mut Loader,
    note: &mut dyn FnMut(String),
    (shutter, fps): ([f64; 2], f64),
) -> Result<Loaded, SceneError> {
    let src = v.source_name();
    let vol_err = |reason: String| SceneError::Volume { source_name: src.clone(), reason };
    let grid = match density {
        Some(g) => g,
        None => resolve(v, loader, v.grid.as_deref())?,
    };
    let Some(field) = grid.as_float().cloned() else {
        return Err(vol_err(match &v.grid {
            Some(n) => format!("grid '{n}' is not a float grid"),
            None => "has no float grid to render".into(),
        }));
    };
    let is_ls = grid.class == GridClass::LevelSet;
    let as_surface = match v.render_as {
        None => is_ls,
        Some(RenderAs::Fog) => false,
        Some(RenderAs::Surface) if is_ls => true,
        Some(RenderAs::Surface) => {
            return Err(vol_err(format!("grid '{}' is not a level set: it can only render as fog", grid.name)));
        }
    };
    let shader_name = v.shader.unwrap_or(ShaderKind::Diffuse).name();
    let motion = volume_motion(v)?;
    let placement = if motion.is_some() { DMat4::IDENTITY } else { user_transform(v)? };
    let bbox = field.active_bbox();
    if as_surface && motion.is_some() {
        return Err(vol_err(format!(
            "grid '{}' is a level set rendered as a surface: object motion ([[volume.motion]]) applies to fog volumes (render_as = \"fog\")",
            grid.name
        )));
    }
    if as_surface {
        note(format!(
            "grid '{}' of {src} is a level set: rendering its surface with the {shader_name} shader \
             (--as-fog or render_as = \"fog\" renders it as fog)",
            grid.name
        ));
        if bbox.is_empty() {
            return Err(vol_err(format!("grid '{}' has no active voxels: nothing to render", grid.name)));
        }
        let m = field
            .mapping()
            .voxel_to_world_matrix()
            .ok_or_else(|| vol_err(format!("grid '{}' has a frustum transform: a level set on a frustum cannot render as a surface (render_as = \"fog\" can)", grid.name)))?;
        let native_voxel = voxel_size_of(&m);
        let m = placement * m;
        let (ws_lo, ws_hi) = world_box(bbox.cont_bounds(), |c| m.transform_point3(c));
        let voxel_size = voxel_size_of(&m);
        if !(voxel_size > 0.0 && voxel_size.is_finite()) {
            return Err(vol_err("degenerate voxel-to-world transform".into()));
        }
        let name = format!("{src} grid '{}'", grid.name);
        let color = v.color.unwrap_or(DVec3::ONE);
        let shader = SurfaceShader::from_name(shader_name, color).map_err(|e| invalid(format!("volume {name}: shader {e}")))?;
        // The surface shares the loader's field (no copy).
        let surface = LevelSetSurface::new(Arc::clone(&field), m, v.isovalue.unwrap_or(0.0), shader)
            .and_then(|s| s.with_value_voxel(native_voxel))
            .map_err(|e| invalid(format!("volume {name}: {e}")))?;
        return Ok(Loaded { volume: None, surface: Some(surface), ws_lo, ws_hi, voxel_size, apex: None });
    }
    let field = if is_ls {
        note(format!("grid '{}' of {src} is a level set: rendering it as a fog volume (sdf_to_fog)", grid.name));
        match &v.file {
            Some(f) if v.grids.is_empty() => loader.derived(f, &grid.name, "sdf_to_fog", || sdf_to_fog(&field, None)),
            _ => Arc::new(sdf_to_fog(&field, None)),
        }
    } else {
        field
    };
    if v.shader.is_some() || v.isovalue.is_some() || v.color.is_some() {
        note(format!("grid '{}' of {src} renders as fog: shader, isovalue and color are ignored", grid.name));
    }
    let bbox = field.active_bbox();
    if bbox.is_empty() {
        return Err(vol_err(format!("grid '{}' has no active voxels: nothing to render", grid.name)));
    }
    // The default coefficients are per voxel of the placed grid.
    let probe = VoxelVolume::from_mapping(field.clone(), placement, Material::default()).map_err(|e| vol_err(format!("grid '{}': {e}", grid.name)))?;
    let mut voxel_size = probe.min_voxel_size();
    if let Some(k) = &motion {
        // The finest voxel over the motion (column lengths vary with a changing scale).
        for t in k.sweep_times(k.keys()[0].0, k.keys()[k.keys().len() - 1].0, 16) {
            let p = VoxelVolume::from_mapping(field.clone(), k.matrix_at(t), Material::default()).map_err(|e| vol_err(format!("grid '{}': {e}", grid.name)))?;
            voxel_size = voxel_size.min(p.min_voxel_size());
        }
    }
    if !(voxel_size > 0.0 && voxel_size.is_finite()) {
        return Err(vol_err("degenerate voxel-to-world transform".into()));
    }
    drop(probe);
    let material = build_material(&v.material, voxel_size)?;
    let mut vol = VoxelVolume::from_mapping(field.clone(), placement, material)?.with_interpolation(v.interpolation.unwrap_or_default());
    let (mut ws_lo, mut ws_hi) = world_box(bbox.cont_bounds(), |c| vol.voxel_to_world_point(c));
    if let Some(k) = motion {
        // Default framing sees the volume at every key.
        for (_, x) in k.keys() {
            let m = x.matrix();
            let (a, b) = world_box(bbox.cont_bounds(), |c| m.transform_point3(vol.voxel_to_world_point(c)));
            (ws_lo, ws_hi) = (ws_lo.min(a), ws_hi.max(b));
        }
        vol = vol.with_motion(k);
    }
    // Deformation blur whenever a sample time differs from frame 0.
    let deforming = shutter != [0.0, 0.0];
    let deform = |vol: VoxelVolume, g: &SharedGrid| -> Result<VoxelVolume, SceneError> {
        let f = g.as_vec3().expect("a velocity is vec3").clone();
        if !deforming {
            return Ok(vol.with_velocity_grid(f)?);
        }
        let layout = if g.class == GridClass::Staggered { VelocityLayout::Staggered } else { VelocityLayout::CellCentred };
        vol.with_deformation(f, Deformation { layout, fps, shutter })
            .map_err(|e| vol_err(format!("velocity channel grid '{}': {e}", g.name)))
    };
    let ch = &v.channels;
    // Channels must put their voxels where the density's are (`Mapping::same_voxels`), and be of
    // the channel's type.
    let channel_grid = |loader: &mut Loader, name: &str, c: &ChannelRef, want: &str| -> Result<Arc<SharedGrid>, SceneError> {
        let g = channel(v, loader, c)?;
        if g.value_type() != want {
            return Err(vol_err(format!("{name} channel grid '{}' is {}, not {want}", g.name, g.value_type())));
        }
        let m = match &g.data {
            crate::scene::SharedData::Float(f) => f.mapping(),
            crate::scene::SharedData::Vec3(f) => f.mapping(),
        };
        if !m.same_voxels(field.mapping()) {
            return Err(vol_err(format!(
                "{name} channel grid '{}' has another transform than the density grid '{}': channels must share the density's voxels",
                g.name, grid.name
            )));
        }
        Ok(g)
    };
    if let Some(c) = &ch.emission {
        let g = channel_grid(loader, "emission", c, "float")?;
        vol = vol.with_emission_grid(g.as_float().expect("checked float").clone());
    }
    let model_color = model_color.filter(|_| ch.color.is_none());
    if let Some(g) = model_color {
        let f = g.as_vec3().expect("a modeled colour is vec3");
        vol = vol.with_color_grid(f.clone())?;
    }
    if let Some(c) = &ch.color {
        let g = channel_grid(loader, "color", c, "vec3s")?;
        vol = vol.with_color_grid(g.as_vec3().expect("checked vec3s").clone())?;
    }
    let model_velocity = model_velocity.filter(|_| ch.velocity.is_none());
    if let Some(g) = model_velocity {
        let smeared = v.model.iter().flat_map(|m| m.primitives.iter()).any(|p| {
            matches!(p, crate::model::PrimitiveSpec::Points { shutter_seconds: Some(s), .. } | crate::model::PrimitiveSpec::SphereInstancer { shutter_seconds: Some(s), .. } if *s > 0.0)
        });
        if deforming && smeared {
            note(format!(
                "warning: volume {src}: points smeared at modeling time (shutter_seconds > 0) are blurred again by the render shutter; set shutter_seconds = 0 for render-time blur only"
            ));
        }
        vol = deform(vol, &g)?;
    }
    if let Some(c) = &ch.velocity {
        let g = channel_grid(loader, "velocity", c, "vec3s")?;
        vol = deform(vol, &g)?;
    }
    let nf = vol.non_finite();
    if nf.total() > 0 {
        note(format!(
            "warning: grid '{}' of {src} holds non-finite voxels: {} NaN and {} −Inf read as 0, {} +Inf read as opaque (docs/STABILITY.md)",
            grid.name, nf.nan, nf.neg_inf, nf.pos_inf
        ));
    }
    let apex = match field.mapping() {
        crate::mapping::Mapping::Frustum(f) => f.apex().map(|a| placement.transform_point3(a)),
        _ => None,
    };
    Ok(Loaded { volume: Some(vol), surface: None, ws_lo, ws_hi, voxel_size, apex })
}

/// World-space axis-aligned box of the voxel box `(lo, hi)` under `to_world`.
fn world_box((lo, hi): (DVec3, DVec3), to_world: impl Fn(DVec3) -> DVec3) -> (DVec3, DVec3) {
    box_corners(lo, hi).into_iter().map(to_world).fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(a, b), w| (a.min(w), b.max(w)))
}

fn pick_step(name: &str, world: Option<f64>, voxels: Option<f64>, default_voxels: f64, voxel: f64) -> Result<f64, SceneError> {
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

fn build_material(m: &MaterialSpec, voxel_size: f64) -> Result<Material, SceneError> {
    let mat = Material {
        absorption: m.absorb.unwrap_or(DVec3::splat(0.1 / voxel_size)),
        scattering: m.scatter.unwrap_or(DVec3::splat(1.5 / voxel_size)),
        density_multiplier: m.density_mult.unwrap_or(1.0),
        emission: m.emission.unwrap_or(DVec3::ZERO),
        phase: m.phase.unwrap_or(PhaseFunction::Isotropic),
        holdout: m.holdout.unwrap_or(false),
    };
    mat.validate()?;
    Ok(mat)
}

/// The lighting strategy `kind` with its resolution (`voxel`: scale, default 1; `dsm`: pixels,
/// default 512) and `dsm` tolerance (default 0.002).
pub fn lighting_strategy(kind: LightingKind, res: Option<f64>, tolerance: Option<f64>) -> Result<LightingStrategy, String> {
    let s = match kind {
        LightingKind::Brute => LightingStrategy::BruteForce,
        LightingKind::Voxel => {
            let scale = res.unwrap_or(1.0);
            if !(scale > 0.0 && scale.is_finite()) {
                return Err(format!("lighting_res {scale}: the voxel-lighting scale must be positive and finite"));
            }
            LightingStrategy::Voxelized { scale }
        }
        LightingKind::Dsm => {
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
    };
    Ok(s)
}

/// Strategy of each light: its own keys, else `[render]`'s (`lighting_res` only carries over to a
/// light using the same strategy as `[render]`).
fn lighting_strategies(r: &RenderSpec, lights: &[LightSpec]) -> Result<Vec<LightingStrategy>, SceneError> {
    let default_kind = r.lighting.unwrap_or(LightingKind::Brute);
    let render_level = lighting_strategy(default_kind, r.lighting_res, r.dsm_tolerance).map_err(|e| invalid(format!("[render] {e}")))?;
    if lights.is_empty() {
        return Ok(vec![render_level]);
    }
    lights
        .iter()
        .enumerate()
        .map(|(i, l)| {
            let k = l.lighting.lighting.unwrap_or(default_kind);
            let res = l.lighting.lighting_res.or(if k == default_kind { r.lighting_res } else { None });
            lighting_strategy(k, res, l.lighting.dsm_tolerance.or(r.dsm_tolerance)).map_err(|e| invalid(format!("light {}: {e}", i + 1)))
        })
        .collect()
}

/// Lights of the spec (the vdb_render default distant light when there are none).
fn build_lights(specs: &[LightSpec]) -> Result<Vec<Light>, SceneError> {
    if specs.is_empty() {
        return Ok(vec![Light::distant(DVec3::new(0.3, 0.3, 0.0), DVec3::splat(0.7))?]);
    }
    specs
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let color = s.color.unwrap_or(DVec3::ONE);
            match s.shape {
                LightShape::Distant { direction } => Light::distant(direction, color),
                LightShape::Point { position } => Light::point(position, color),
                LightShape::Spot { position, axis, cone_angle, soft_edge } => {
                    Light::spot(position, axis, color, cone_angle.to_radians(), soft_edge.unwrap_or(0.0).to_radians())
                }
            }
            .map_err(|e| invalid(format!("light {}: {e}", i + 1)))
        })
        .collect()
}

/// The default near clip depth for a scene whose finest voxel is `voxel` world units: a hundredth
/// of a voxel (0.001 for voxels of 0.1), so tiny and huge scenes are clipped alike.
pub fn default_near(voxel: f64) -> f64 {
    if voxel > 0.0 && voxel.is_finite() { 0.01 * voxel } else { 0.001 }
}

/// The camera of the spec; unplaced cameras frame the world box `[lo, hi]` from +Z; the default
/// near plane follows the finest voxel `voxel`.
fn build_camera(c: &CameraSpec, aspect: f64, lo: DVec3, hi: DVec3, voxel: f64) -> Result<Camera, SceneError> {
    let ortho = c.projection == Some(ProjectionKind::Ortho);
    let centre = 0.5 * (lo + hi);
    let radius = (0.5 * (hi - lo).length()).max(f64::MIN_POSITIVE);
    let projection = if ortho {
        Projection::Orthographic { frame_width: c.frame.unwrap_or(2.0 * radius * aspect.max(1.0)) }
    } else if let Some(f) = c.fov {
        Projection::Perspective { fov_x_deg: f }
    } else {
        Projection::from_focal_length(c.focal.unwrap_or(50.0), c.aperture.unwrap_or(41.2))?
    };
    let near = c.near.unwrap_or(default_near(voxel));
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

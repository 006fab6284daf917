//! A render job: a scene plus where its outputs go. Prepares the scene through a [`Loader`],
//! builds its holdout map, renders it into a film (on a pool of `threads` threads when given) and
//! writes the EXR (with its passes, crop window, compression and compositor metadata), the deep EXR
//! when `[film] deep` is set (through OpenImageIO) and an optional PNG preview, atomically. Every
//! option is checked before rendering, so a failed job writes nothing.

use super::build::{Prepared, prepare};
use super::load::Loader;
use super::spec::SceneSpec;
use super::SceneError;
use crate::progress::Observer;
use crate::render::{DeepSink, ExrMetadata, ExrOptions, LightingStats, RenderSettings, SampleSink, render_film};
use std::path::PathBuf;
use std::sync::Arc;

/// Default merge tolerance of deep output.
pub const DEFAULT_DEEP_TOLERANCE: f64 = 1e-3;

/// What writing the deep EXR cost.
#[derive(Clone, Debug)]
pub struct DeepReport {
    /// The deep EXR.
    pub path: PathBuf,
    /// Its size in bytes.
    pub bytes: u64,
    /// Deep samples written.
    pub samples: usize,
    /// Seconds spent writing it (OpenImageIO, compression included).
    pub write_seconds: f64,
    /// The merge tolerance used.
    pub tolerance: f64,
}

/// A render job ready to run: the scene and its outputs.
#[derive(Clone, Debug)]
pub struct RenderJob {
    /// The scene.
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
    /// Size of the rendered window in pixels (the frame, or the crop).
    pub size: (u32, u32),
    /// World camera-ray step used.
    pub step: f64,
    /// World shadow-ray step used.
    pub shadow_step: f64,
    /// What each precomputed light (voxelized or deep shadow map) cost.
    pub lighting: Vec<LightingStats>,
    /// Grid reads from `.vdb` files this job made.
    pub grid_reads: usize,
    /// The deep EXR, when one was asked for.
    pub deep: Option<DeepReport>,
    /// Seconds spent writing the flat EXR.
    pub exr_write_seconds: f64,
}

/// The header attributes of a render: the camera and the settings that made the image, the
/// settings as one `nimbus/settings` text attribute (one custom attribute, so that the `exr`
/// crate's unordered attribute map cannot change the file's bytes from run to run).
pub fn render_metadata(camera: &crate::camera::Camera, st: &RenderSettings) -> ExrMetadata {
    let mut m = ExrMetadata::for_camera(camera);
    let w = st.window();
    let settings = format!(
        "samples={0}x{0} step={1} shadow_step={2} cutoff={3} roulette={4} seed={5} shutter={6},{7} crop={8},{9},{10},{11}",
        st.samples_per_axis,
        st.step,
        st.shadow_step,
        st.min_transmittance,
        st.roulette.map_or("none".into(), |q| q.to_string()),
        st.seed,
        st.shutter[0],
        st.shutter[1],
        w.x0,
        w.y0,
        w.x1,
        w.y1
    );
    m.attributes.push(("nimbus/settings".into(), settings));
    m.attributes.push(("software".into(), format!("nimbus {}", env!("CARGO_PKG_VERSION"))));
    m
}

impl RenderJob {
    /// A job rendering `spec` to `output` with default options.
    pub fn new(spec: SceneSpec, output: impl Into<PathBuf>) -> Self {
        RenderJob { spec, output: output.into(), png: None, threads: None, half: false }
    }

    /// Prepare the scene (reading grids through `loader`), render and write the outputs, reporting
    /// notes and progress to `observer`.
    pub fn run(&self, loader: &mut Loader, observer: &dyn Observer) -> Result<JobReport, SceneError> {
        if let Some(n) = self.threads {
            let limits = super::build::Limits::default();
            let lim = if self.spec.render.no_limits.unwrap_or(false) { super::build::Limits { threads_per_core: usize::MAX, ..limits } } else { limits };
            super::build::check_threads(n, &lim)?;
        }
        let film_spec = &self.spec.film;
        let compression = film_spec.compression.unwrap_or_default();
        let tolerance = film_spec.deep_tolerance.unwrap_or(DEFAULT_DEEP_TOLERANCE);
        if !(tolerance >= 0.0 && tolerance.is_finite()) {
            return Err(SceneError::Invalid(format!("deep tolerance {tolerance} must be finite and ≥ 0 (default {DEFAULT_DEEP_TOLERANCE})")));
        }
        if let Some(d) = &film_spec.deep {
            if !compression.allows_deep() {
                return Err(SceneError::Invalid(format!(
                    "compression {} cannot compress a deep EXR ({}): use none, rle, zips or zip",
                    compression.name(),
                    d.display()
                )));
            }
            if d == &self.output || self.png.as_ref() == Some(d) {
                return Err(SceneError::Invalid(format!("the deep EXR {} must be another file than the other outputs", d.display())));
            }
        }
        let reads_before = loader.reads();
        let Prepared { mut scene, camera, settings, mut notes } = prepare(&self.spec, loader, observer)?;
        let holdouts = super::holdout::build_holdouts(&self.spec, loader, &camera, &settings)?;
        for n in &holdouts.notes {
            observer.note(n);
        }
        notes.extend(holdouts.notes);
        scene.holdout = holdouts.map.map(Arc::new);
        scene.shadow_holdouts = holdouts.shadow;
        let win = settings.window();
        let sink = match &film_spec.deep {
            Some(_) => Some(
                DeepSink::new(&camera, settings.width, settings.height, win, settings.samples_per_axis, tolerance, settings.roulette)?
                    .with_alpha(film_spec.deep_alpha.unwrap_or_default()),
            ),
            None => None,
        };
        let go = || render_film(&scene, &camera, &settings, sink.as_ref().map(|s| s as &dyn SampleSink), observer);
        let (film, stats) = match self.threads {
            None => go(),
            Some(n) => rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map_err(|e| SceneError::Threads(e.to_string()))?
                .install(go),
        }?;
        let mut written = Vec::new();
        let metadata = render_metadata(&camera, &settings);
        let clock = std::time::Instant::now();
        film.write_exr_with(&self.output, &ExrOptions { half: self.half, compression, metadata: metadata.clone() })?;
        let exr_write_seconds = clock.elapsed().as_secs_f64();
        written.push(self.output.clone());
        let mut deep = None;
        if let (Some(sink), Some(path)) = (sink, &film_spec.deep) {
            let img = sink.finish();
            let clock = std::time::Instant::now();
            crate::oiio::write_deep(path, &img, compression, &metadata)?;
            let write_seconds = clock.elapsed().as_secs_f64();
            let bytes = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
            written.push(path.clone());
            deep = Some(DeepReport { path: path.clone(), bytes, samples: img.sample_count(), write_seconds, tolerance });
        }
        if let Some(p) = &self.png {
            film.image.write_png(p)?;
            written.push(p.clone());
        }
        Ok(JobReport {
            notes,
            written,
            size: (film.image.width, film.image.height),
            step: settings.step,
            shadow_step: settings.shadow_step,
            lighting: stats.lighting,
            grid_reads: loader.reads() - reads_before,
            deep,
            exr_write_seconds,
        })
    }
}

//! A render job: a scene plus where its outputs go. Prepares the scene through a [`Loader`],
//! renders it into a film (on a pool of `threads` threads when given) and writes the EXR (with its
//! passes and crop window) and an optional PNG preview, atomically. A failed job writes nothing.

use super::build::{Prepared, prepare};
use super::load::Loader;
use super::spec::SceneSpec;
use super::SceneError;
use crate::progress::Observer;
use crate::render::{LightingStats, render_film};
use std::path::PathBuf;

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
        let reads_before = loader.reads();
        let Prepared { scene, camera, settings, notes } = prepare(&self.spec, loader, observer)?;
        let go = || render_film(&scene, &camera, &settings, None, observer);
        let (film, stats) = match self.threads {
            None => go(),
            Some(n) => rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map_err(|e| SceneError::Threads(e.to_string()))?
                .install(go),
        }?;
        let mut written = Vec::new();
        film.write_exr(&self.output, self.half)?;
        written.push(self.output.clone());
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
        })
    }
}

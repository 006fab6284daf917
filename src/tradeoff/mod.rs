//! `nimbus tradeoff`: what each speed–accuracy setting of a scene costs and what it buys.
//!
//! A sweep renders a converged reference (brute-force shadows, small steps, many samples; cached in
//! the output directory), the scene's own settings (the *baseline*), and variations of the baseline
//! one knob at a time ([`sweep::settings`]). Each setting is timed (wall time of the render alone,
//! precomputed lighting included, scene loading excluded; best of `repeat`, after one untimed
//! warm-up render), its heap measured (peak live bytes during the render, when the binary's
//! counting allocator is installed: a [`HeapMeter`]) and its image compared with the
//! reference ([`metrics::image_error`]). The results go to `DIR/tradeoff.csv` and `DIR/tradeoff.md`;
//! the `nimbus` binary adds `DIR/tradeoff.png` (error against time, log–log, Pareto front marked).
//!
//! Every setting renders from one [`Loader`], so each grid of the scene's `.vdb` files is read once
//! for the whole sweep ([`TradeoffReport::grid_reads`]).

pub mod metrics;
pub mod reference;
pub mod report;
pub mod sweep;

use crate::error::OutputError;
use crate::progress::Observer;
use crate::render::{Image, RenderError, render_film};
use crate::scene::{Loader, SceneError, SceneSpec, prepare};
use metrics::ImageError;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Errors of a tradeoff sweep.
#[derive(Debug, thiserror::Error)]
pub enum TradeoffError {
    /// Loading the scene or preparing a render failed.
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// A render failed.
    #[error(transparent)]
    Render(#[from] RenderError),
    /// Writing a result file failed.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// The output directory cannot be created.
    #[error("cannot create the output directory {path}: {source}")]
    Dir {
        /// The directory.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The cached reference image cannot be read.
    #[error("cannot read the reference image {path}: {message}")]
    Reference {
        /// The image.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// An option is out of range.
    #[error("{0}")]
    Invalid(String),
}

/// Options of a sweep (the `nimbus tradeoff` arguments).
#[derive(Clone, Debug)]
pub struct TradeoffOptions {
    /// Scene file (.toml, docs/SCENE.md).
    pub scene: PathBuf,
    /// Output directory: cached reference, tradeoff.csv, tradeoff.md (created if missing).
    pub out_dir: PathBuf,
    /// Small sweep with a cheaper reference, at half the scene's resolution unless `res` is given.
    pub quick: bool,
    /// Report the fastest setting whose RGB RMSE is at most this.
    pub target_rmse: Option<f64>,
    /// Image size for every render (default: the scene's; halved with `quick`).
    pub res: Option<[u32; 2]>,
    /// Rendering threads (default: all cores).
    pub threads: Option<usize>,
    /// Renders per setting; the fastest counts.
    pub repeat: u32,
    /// Render the reference again even if the cached one matches.
    pub fresh_reference: bool,
}

/// Measures the heap during a render: the `nimbus` binary's counting allocator implements it.
pub trait HeapMeter: Sync {
    /// Reset the peak to the bytes live now, and return them.
    fn reset_peak(&self) -> usize;
    /// Peak live bytes since the last reset.
    fn peak(&self) -> usize;
}

/// One measured setting.
#[derive(Clone, Debug)]
pub struct Row {
    /// Knob varied (`baseline` for the scene's own settings).
    pub knob: &'static str,
    /// Its value.
    pub value: String,
    /// Wall time of the render (seconds; best of `repeat`).
    pub seconds: f64,
    /// Peak live heap during the render, bytes (scene data included); `None` if not measured.
    pub peak_heap: Option<usize>,
    /// Peak live heap above what was live when the render started, bytes; `None` if not measured.
    pub extra_heap: Option<usize>,
    /// Error against the reference.
    pub error: ImageError,
    /// RGB RMSE against the baseline's image: the knob's own effect, without the baseline's error.
    pub rmse_vs_baseline: f64,
    /// On the Pareto front of (time, RMSE).
    pub pareto: bool,
    /// Seconds of the render spent building precomputed lighting (included in `seconds`).
    pub precompute_seconds: f64,
    /// Heap bytes of the precomputed lighting structures.
    pub precompute_bytes: usize,
}

/// Everything a sweep measured.
#[derive(Clone, Debug)]
pub struct TradeoffReport {
    /// Scene file.
    pub scene: PathBuf,
    /// Image size of every render.
    pub res: [u32; 2],
    /// Reference settings used.
    pub reference: sweep::ReferenceSettings,
    /// Seconds the reference took, or `None` when the cached one was reused.
    pub reference_seconds: Option<f64>,
    /// Largest RGB value of the reference (to read RMSE figures against).
    pub reference_peak: f64,
    /// Measured settings, baseline first.
    pub rows: Vec<Row>,
    /// The RMSE target asked for.
    pub target_rmse: Option<f64>,
    /// Index into `rows` of the fastest setting within the target, if any.
    pub fastest_within_target: Option<usize>,
    /// Threads used.
    pub threads: usize,
    /// Files written (CSV, Markdown).
    pub written: Vec<PathBuf>,
    /// Grid reads from `.vdb` files over the whole sweep (each grid is read once).
    pub grid_reads: usize,
}

/// A render's image, best wall time and heap figures.
struct Measured {
    image: Image,
    seconds: f64,
    precompute_seconds: f64,
    precompute_bytes: usize,
    peak_heap: Option<usize>,
    extra_heap: Option<usize>,
}

/// Prepare `spec` through `loader` (loading excluded from the timing) and render it `repeat` times.
fn measure(spec: &SceneSpec, loader: &mut Loader, pool: &rayon::ThreadPool, repeat: u32, heap: Option<&dyn HeapMeter>) -> Result<Measured, TradeoffError> {
    // The notes (level sets as surfaces, ...) were reported once when the baseline was checked.
    let p = prepare(spec, loader, &crate::progress::Silent)?;
    let mut best: Option<Measured> = None;
    for _ in 0..repeat.max(1) {
        let before = heap.map(|h| h.reset_peak());
        let t = Instant::now();
        let (film, stats) = pool.install(|| render_film(&p.scene, &p.camera, &p.settings, None, &crate::progress::Silent))?;
        let seconds = t.elapsed().as_secs_f64();
        let image = film.image;
        let precompute_seconds = stats.lighting.iter().fold(0.0, |a, l| a + l.build_seconds);
        let precompute_bytes = stats.lighting.iter().map(|l| l.bytes).sum();
        let (peak_heap, extra_heap) = match (heap, before) {
            (Some(h), Some(before)) => {
                let peak = h.peak();
                (Some(peak), Some(peak.saturating_sub(before)))
            }
            _ => (None, None),
        };
        if best.as_ref().is_none_or(|b| seconds < b.seconds) {
            best = Some(Measured { image, seconds, precompute_seconds, precompute_bytes, peak_heap, extra_heap });
        }
    }
    Ok(best.expect("at least one render"))
}

fn check(opts: &TradeoffOptions) -> Result<(), TradeoffError> {
    if opts.repeat == 0 {
        return Err(TradeoffError::Invalid("--repeat must be at least 1".into()));
    }
    if opts.threads == Some(0) {
        return Err(TradeoffError::Invalid("--threads must be at least 1".into()));
    }
    if let Some(t) = opts.target_rmse
        && !(t > 0.0 && t.is_finite())
    {
        return Err(TradeoffError::Invalid(format!("--target-rmse {t} must be positive and finite")));
    }
    if let Some([w, h]) = opts.res
        && (w == 0 || h == 0)
    {
        return Err(TradeoffError::Invalid(format!("--res {w}x{h}: width and height must be positive")));
    }
    Ok(())
}

/// Image size of the sweep: `--res`, else the scene's (640×360 by default), halved with `--quick`.
fn sweep_res(opts: &TradeoffOptions, spec: &SceneSpec) -> [u32; 2] {
    if let Some(r) = opts.res {
        return r;
    }
    let [w, h] = spec.render.res.unwrap_or([640, 360]);
    if opts.quick { [w.div_ceil(2), h.div_ceil(2)] } else { [w, h] }
}

/// Run the sweep, write CSV and Markdown into `opts.out_dir`, and return what was measured.
/// Progress (stage `tradeoff`, one unit per render) and the scene's notes go to `observer`; `heap`
/// measures each render's peak heap when given.
pub fn run(opts: &TradeoffOptions, observer: &dyn Observer, heap: Option<&dyn HeapMeter>) -> Result<TradeoffReport, TradeoffError> {
    check(opts)?;
    let mut base = SceneSpec::load(&opts.scene)?;
    let res = sweep_res(opts, &base);
    base.render.res = Some(res);
    let mut loader = Loader::new();
    // Fail on a bad scene before anything is written or the long reference render starts.
    prepare(&base, &mut loader, observer)?;
    let dir = &opts.out_dir;
    std::fs::create_dir_all(dir).map_err(|source| TradeoffError::Dir { path: dir.clone(), source })?;
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(n) = opts.threads {
        pool = pool.num_threads(n);
    }
    let pool = pool.build().map_err(|e| TradeoffError::Invalid(format!("cannot build a thread pool: {e}")))?;

    let ref_settings = if opts.quick { sweep::ReferenceSettings::QUICK } else { sweep::ReferenceSettings::FULL };
    let ref_spec = ref_settings.apply(&base);
    let settings = sweep::settings(&base, opts.quick);

    observer.start("tradeoff", settings.len() as u64 + 1);
    let key = reference::key(&ref_spec);
    let cached = if opts.fresh_reference { None } else { reference::load(dir, &key) };
    let (reference, reference_seconds) = match cached {
        Some(img) if (img.width, img.height) == (res[0], res[1]) => (img, None),
        _ => {
            let m = measure(&ref_spec, &mut loader, &pool, 1, heap)?;
            reference::store(dir, &key, &m.image)?;
            (m.image, Some(m.seconds))
        }
    };
    observer.advance("tradeoff", 1);
    let reference_peak = reference.pixels.iter().flat_map(|p| [p[0], p[1], p[2]]).fold(0f32, f32::max) as f64;

    // One untimed render first, so the baseline is not charged for a cold start (thread pool,
    // page faults, caches) that later settings would not pay.
    measure(&settings[0].spec, &mut loader, &pool, 1, heap)?;
    let mut rows = Vec::with_capacity(settings.len());
    let mut baseline: Option<Image> = None;
    for s in &settings {
        let m = measure(&s.spec, &mut loader, &pool, opts.repeat, heap)?;
        let error = metrics::image_error(&m.image, &reference).expect("same image size as the reference");
        let base_img = baseline.get_or_insert_with(|| m.image.clone());
        let rmse_vs_baseline = metrics::image_error(&m.image, base_img).expect("same image size").rmse;
        rows.push(Row {
            knob: s.knob,
            value: s.value.clone(),
            seconds: m.seconds,
            peak_heap: m.peak_heap,
            extra_heap: m.extra_heap,
            error,
            rmse_vs_baseline,
            pareto: false,
            precompute_seconds: m.precompute_seconds,
            precompute_bytes: m.precompute_bytes,
        });
        observer.advance("tradeoff", 1);
    }
    observer.finish("tradeoff");
    let points: Vec<(f64, f64)> = rows.iter().map(|r| (r.seconds, r.error.rmse)).collect();
    for i in metrics::pareto_front(&points) {
        rows[i].pareto = true;
    }
    let fastest_within_target = opts.target_rmse.and_then(|t| {
        (0..rows.len())
            .filter(|&i| rows[i].error.rmse <= t)
            .min_by(|&a, &b| rows[a].seconds.total_cmp(&rows[b].seconds))
    });
    let mut rep = TradeoffReport {
        scene: opts.scene.clone(),
        res,
        reference: ref_settings,
        reference_seconds,
        reference_peak,
        rows,
        target_rmse: opts.target_rmse,
        fastest_within_target,
        threads: pool.current_num_threads(),
        written: Vec::new(),
        grid_reads: loader.reads(),
    };
    rep.written = write_results(&rep, dir)?;
    Ok(rep)
}

/// Write `tradeoff.csv` and `tradeoff.md` into `dir`; returns their paths.
fn write_results(rep: &TradeoffReport, dir: &Path) -> Result<Vec<PathBuf>, TradeoffError> {
    let (csv, md) = (dir.join("tradeoff.csv"), dir.join("tradeoff.md"));
    crate::output::write_text_atomic(&csv, &report::csv(rep))?;
    crate::output::write_text_atomic(&md, &report::markdown(rep))?;
    Ok(vec![csv, md])
}

//! Lighting-strategy benchmark: brute-force shadow rays vs voxelized lighting vs deep shadow maps on
//! the bundled bunny fog scene (`data/scenes/bunny.toml`, two distant lights), same camera, steps and
//! samples. Reports render wall time (best of N, including building the precomputed lighting), the
//! build time and heap bytes of the lights' structures (summed over lights), and each image's RMSE
//! against a converged reference (brute force with a quarter of the shadow step) and against the
//! brute-force image at the scene's shadow step.
//!
//! `NIMBUS_BENCH_RES=WxH` (default 320x150), `NIMBUS_BENCH_SAMPLES=N` (N×N per pixel, default 1) and
//! `NIMBUS_BENCH_REPS=N` (default 3) and `NIMBUS_BENCH_SHADOW_VOXELS=N` (shadow step in voxels,
//! default the scene's 1) change the run.

mod common;

use nimbus::scene::{Loader, Prepared, SceneSpec, prepare};
use nimbus::render::{Image, LightingStrategy, RenderStats, render_with_stats};
use std::path::Path;

fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// RMSE over pixels and RGB channels (the metric `nimbus tradeoff` reports).
fn rmse(a: &Image, b: &Image) -> f64 {
    nimbus::tradeoff::metrics::image_error(a, b).expect("same image size").rmse
}

fn main() {
    let res = std::env::var("NIMBUS_BENCH_RES").unwrap_or_else(|_| "320x150".into());
    let (w, h) = res.split_once('x').expect("NIMBUS_BENCH_RES=WxH");
    let (w, h): (u32, u32) = (w.parse().expect("width"), h.parse().expect("height"));
    let samples: u32 = env_or("NIMBUS_BENCH_SAMPLES", 1);
    let reps: usize = env_or("NIMBUS_BENCH_REPS", 3);
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/scenes/bunny.toml");
    let mut spec = SceneSpec::load(&path).expect("bunny scene");
    spec.render.res = Some([w, h]);
    spec.render.samples = Some(samples);
    if let Ok(v) = std::env::var("NIMBUS_BENCH_SHADOW_VOXELS") {
        spec.render.shadow_step_voxels = Some(v.parse().expect("NIMBUS_BENCH_SHADOW_VOXELS=N"));
    }
    let Prepared { mut scene, camera: rays, settings, .. } = prepare(&spec, &mut Loader::new(), &nimbus::progress::Silent).expect("prepare");
    let nl = scene.lights.len();
    println!(
        "Lighting strategies: bunny fog {w}x{h}, {samples}x{samples} samples, step {:.4}, shadow step {:.4} world units, {nl} lights, {} threads, best of {reps}",
        settings.step,
        settings.shadow_step,
        rayon::current_num_threads()
    );
    // Converged reference: brute force with a quarter of the shadow step.
    let fine = nimbus::render::RenderSettings { shadow_step: settings.shadow_step / 4.0, ..settings.clone() };
    scene.lighting.clear();
    let t_ref = std::time::Instant::now();
    let (reference, _) = render_with_stats(&scene, &rays, &fine, &|_, _| {}).unwrap();
    let t_ref = t_ref.elapsed().as_secs_f64();
    let mean = reference.pixels.iter().map(|p| (p[0] + p[1] + p[2]) as f64).sum::<f64>() / (3 * reference.pixels.len()) as f64;
    println!("reference: brute force, shadow step {:.4}: {t_ref:.2} s, mean rgb {mean:.4}", fine.shadow_step);
    let strategies = [
        LightingStrategy::BruteForce,
        LightingStrategy::Voxelized { scale: 2.0 },
        LightingStrategy::Voxelized { scale: 1.0 },
        LightingStrategy::DeepShadowMap { resolution: 256, tolerance: 0.002 },
        LightingStrategy::DeepShadowMap { resolution: 512, tolerance: 0.002 },
        LightingStrategy::DeepShadowMap { resolution: 512, tolerance: 0.01 },
        LightingStrategy::DeepShadowMap { resolution: 1024, tolerance: 0.002 },
    ];
    let mut brute: Option<Image> = None;
    println!(
        "{:<22} {:>9} {:>9} {:>9} {:>12} {:>9} {:>12}",
        "strategy", "render s", "build s", "MiB", "RMSE vs ref", "rel.", "RMSE vs brute"
    );
    for s in strategies {
        scene.lighting = vec![s; nl];
        // Best of `reps`, keeping the lighting stats of the best run.
        let mut best: Option<(f64, Image, RenderStats)> = None;
        for _ in 0..reps {
            let t = std::time::Instant::now();
            let (img, stats) = render_with_stats(&scene, &rays, &settings, &|_, _| {}).unwrap();
            let t = t.elapsed().as_secs_f64();
            if best.as_ref().is_none_or(|b| t < b.0) {
                best = Some((t, img, stats));
            }
        }
        let (t, img, stats) = best.unwrap();
        let build = stats.lighting.iter().map(|l| l.build_seconds).fold(0.0, |a, b| a + b);
        let mib = stats.lighting.iter().map(|l| l.bytes).sum::<usize>() as f64 / (1024.0 * 1024.0);
        let e = rmse(&img, &reference);
        let brute = brute.get_or_insert_with(|| img.clone());
        println!(
            "{:<22} {:>9.3} {:>9.3} {:>9.2} {:>12.3e} {:>8.2}% {:>12.3e}",
            s.describe(),
            t,
            build,
            mib,
            e,
            100.0 * e / mean,
            rmse(&img, brute)
        );
    }
}

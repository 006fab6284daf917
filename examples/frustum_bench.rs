//! Frustum buffers against uniform buffers on `data/scenes/receding_frustum.toml` (issue 11):
//! each row models and renders the scene with one buffer and reports the model's blocks, the
//! model and render times and the RMSE against a fine uniform reference; sweeps of the frame
//! padding (light leak at the frame's edge) and of the Z slices (slicing artefacts). Writes each
//! image as `OUT/<row>.exr` for the pictures of docs/BENCHMARKS.md.
//!
//! `cargo run --release --example frustum_bench -- OUT_DIR [REFERENCE_VOXEL] [SAMPLES] [all|memory]`
//!
//! `SAMPLES` is N for N×N samples per pixel (default 1) for every row and the reference: the
//! error "in the image" is that of anti-aliased pixels, which a buffer with pixel-sized voxels
//! can match, not of one point sample per pixel, which sees the reference's sub-pixel detail.
//! `memory` runs only the frustum-against-uniform rows (equal-error points). `time` renders the
//! default frustum buffer `ROUNDS` times (5th argument, default 5) with the column walk and with
//! the generic path forced, interleaved (A B A B …), and prints each render time, the best of
//! each and their ratio (the image is the same: the two are compared too); a 6th argument `dsm`
//! looks the shadows up in deep shadow maps, so the camera rays' own samples dominate.

use nimbus::model::ModelSpec;
use nimbus::scene::{Loader, SceneSpec, prepare};
use std::time::Instant;

#[path = "common/column_timing.rs"]
mod column_timing;
use column_timing::time_column_walk;

fn run(spec: &SceneSpec, out: &std::path::Path, name: &str) -> (Vec<[f32; 4]>, f64, f64, String) {
    let t = Instant::now();
    let mut loader = Loader::new();
    let p = prepare(spec, &mut loader, &nimbus::progress::Silent).expect("prepare");
    let t_model = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let img = nimbus::render::render(&p.scene, &p.camera, &p.settings).expect("render");
    let t_render = t.elapsed().as_secs_f64();
    img.write_exr(out.join(format!("{name}.exr"))).expect("write");
    img.write_png(out.join(format!("{}.png", name.replace([' ', '%'], "_")))).expect("write png");
    let note = p.notes.iter().find(|n| n.contains("modeled")).cloned().unwrap_or_default();
    (img.pixels.clone(), t_model, t_render, note)
}

fn rmse(a: &[[f32; 4]], b: &[[f32; 4]]) -> f64 {
    (a.iter().zip(b).map(|(p, q)| (0..4).map(|c| ((p[c] - q[c]) as f64).powi(2)).sum::<f64>()).sum::<f64>() / (4 * a.len()) as f64).sqrt()
}

/// RMSE over the columns within `w` pixels of the left edge (where the off-frame puff's shadow falls).
fn rmse_left(a: &[[f32; 4]], b: &[[f32; 4]], width: usize, w: usize) -> f64 {
    let (mut s, mut n) = (0.0, 0);
    for (i, (p, q)) in a.iter().zip(b).enumerate() {
        if i % width < w {
            s += (0..4).map(|c| ((p[c] - q[c]) as f64).powi(2)).sum::<f64>();
            n += 4;
        }
    }
    (s / n as f64).sqrt()
}

fn main() {
    let mut args = std::env::args().skip(1);
    let out = std::path::PathBuf::from(args.next().unwrap_or_else(|| "frustum_bench".into()));
    let h_ref: f64 = args.next().map_or(0.03, |a| a.parse().expect("reference voxel"));
    let samples: u32 = args.next().map_or(1, |a| a.parse().expect("samples"));
    let mode = args.next();
    let memory_only = mode.as_deref() == Some("memory");
    let time_only = mode.as_deref() == Some("time");
    let rounds: usize = args.next().map_or(5, |a| a.parse().expect("rounds"));
    let dsm = args.next().as_deref() == Some("dsm");
    std::fs::create_dir_all(&out).unwrap();
    let base = SceneSpec::load(std::path::Path::new("data/scenes/receding_frustum.toml")).unwrap();
    let width = 96;
    let with_model = |f: &dyn Fn(&mut ModelSpec)| {
        let mut s = base.clone();
        // Fixed steps in world units for every row (the reference's voxel), so only the buffer differs.
        s.render.step = Some(h_ref);
        s.render.res = Some([96, 54]);
        s.render.step_voxels = None;
        s.render.shadow_step = Some(2.0 * h_ref);
        s.render.shadow_step_voxels = None;
        s.render.samples = Some(samples);
        f(s.volumes[0].model.as_mut().unwrap());
        s
    };
    let uniform = |h: f64| with_model(&|m: &mut ModelSpec| {
        m.frustum = None;
        m.voxel_size = Some(h);
    });
    let frustum = |f: &dyn Fn(&mut nimbus::model::FrustumSpec)| with_model(&|m: &mut ModelSpec| f(m.frustum.as_mut().unwrap()));
    if time_only {
        let mut spec = frustum(&|_| {});
        if dsm {
            spec.render.lighting = Some(nimbus::scene::spec::LightingKind::Dsm);
        }
        time_column_walk(&spec, rounds);
        return;
    }
    let (reference, tm, tr, note) = run(&uniform(h_ref), &out, "reference");
    println!("reference uniform {h_ref}: model {tm:.2} s, render {tr:.2} s; {note}");
    println!("| buffer | model s | render s | note | RMSE | RMSE left 24 px |");
    println!("|---|---|---|---|---|---|");
    let row = |name: &str, spec: SceneSpec| {
        let (img, tm, tr, note) = run(&spec, &out, name);
        let mib = note.split(" blocks, ").nth(1).and_then(|t| t.split(" MiB").next()).unwrap_or("?");
        let blocks = note.split(": ").nth(1).and_then(|t| t.split(' ').next()).unwrap_or("?");
        println!("| {name} | {tm:.2} | {tr:.2} | {blocks} blocks, {mib} MiB | {:.2e} | {:.2e} |", rmse(&img, &reference), rmse_left(&img, &reference, width, 24));
    };
    let hs: &[f64] = if memory_only { &[0.045, 0.06, 0.09, 0.12] } else { &[0.06, 0.12] };
    for h in hs {
        row(&format!("uniform {h}"), uniform(*h));
    }
    row("frustum xy 1 z 256 pad 25%", frustum(&|_| {}));
    row("frustum xy 2 z 256 pad 25%", frustum(&|f| f.xy_multiplier = Some(2.0)));
    if memory_only {
        row("frustum xy 1 z 512", frustum(&|f| f.z_slices = Some(512)));
        row("frustum xy 1.5 z 384", frustum(&|f| (f.xy_multiplier, f.z_slices) = (Some(1.5), Some(384))));
        row("frustum xy 2 z 512", frustum(&|f| (f.xy_multiplier, f.z_slices) = (Some(2.0), Some(512))));
        row("frustum uniform-in-depth z 512", frustum(&|f| (f.distribution, f.z_slices) = (Some("uniform".into()), Some(512))));
        return;
    }
    for pad in [0.0, 10.0, 25.0] {
        row(&format!("frustum pad {pad}%"), frustum(&|f| f.padding_percent = Some(pad)));
    }
    for z in [16, 64, 256] {
        row(&format!("frustum z {z}"), frustum(&|f| f.z_slices = Some(z)));
    }
    row("frustum uniform-in-depth z 256", frustum(&|f| f.distribution = Some("uniform".into())));
}


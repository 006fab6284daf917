//! Frustum buffers against uniform buffers on a scene that recedes deep into the distance,
//! `data/scenes/deep_frustum.toml` (six puffs from depth 5 to 90, each about the same size on
//! screen; issue 11). Each row models and renders the scene with one buffer and reports the
//! model's blocks, the model and render times and the RMSE (premultiplied RGBA) against a
//! converged reference: every puff modeled into its own uniform buffer whose voxels are a third of
//! a pixel at the puff's nearest depth (neither a frustum nor one uniform voxel size). A second
//! reference at half a pixel shows how far the reference itself is from convergence.
//!
//! `cargo run --release --example frustum_deep -- OUT_DIR [SAMPLES] [ROWS]`
//!
//! `SAMPLES` is N for N×N samples per pixel (default 2) for every row and the reference (the
//! error of anti-aliased pixels). `ROWS` is `all` (default), `reference`, `frustum`, `slices`, `linear` (uniform-in-depth
//! frustums) or `uniform`; `time` / `time-dsm` instead render the xy 1, uniform-in-depth z 1024
//! buffer three times with the column walk and three with the generic path, interleaved. Steps are the
//! scene's (0.02 / 0.06 world units) for every row, so only the buffer differs.

use nimbus::model::{ModelSpec, PrimitiveSpec};
use nimbus::scene::{Loader, SceneSpec, prepare};
use std::time::Instant;

#[path = "common/column_timing.rs"]
mod column_timing;

fn run(spec: &SceneSpec, out: &std::path::Path, name: &str) -> (Vec<[f32; 4]>, f64, f64, f64) {
    let t = Instant::now();
    let mut loader = Loader::new();
    let p = prepare(spec, &mut loader, &nimbus::progress::Silent).expect("prepare");
    let t_model = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let img = nimbus::render::render(&p.scene, &p.camera, &p.settings).expect("render");
    let t_render = t.elapsed().as_secs_f64();
    img.write_exr(out.join(format!("{}.exr", name.replace([' ', '%', '/'], "_")))).expect("write");
    img.write_png(out.join(format!("{}.png", name.replace([' ', '%', '/'], "_")))).expect("write png");
    // Sum the blocks' MiB over every volume's "modeled …: N blocks, X MiB allocated" note.
    let mib = p
        .notes
        .iter()
        .filter(|n| n.contains("modeled"))
        .filter_map(|n| n.split(" blocks, ").nth(1).and_then(|t| t.split(" MiB").next()).and_then(|m| m.parse::<f64>().ok()))
        .sum();
    (img.pixels.clone(), t_model, t_render, mib)
}

fn rmse(a: &[[f32; 4]], b: &[[f32; 4]]) -> f64 {
    (a.iter().zip(b).map(|(p, q)| (0..4).map(|c| ((p[c] - q[c]) as f64).powi(2)).sum::<f64>()).sum::<f64>() / (4 * a.len()) as f64).sqrt()
}

fn main() {
    let mut args = std::env::args().skip(1);
    let out = std::path::PathBuf::from(args.next().unwrap_or_else(|| "frustum_deep".into()));
    let samples: u32 = args.next().map_or(2, |a| a.parse().expect("samples"));
    let rows = args.next().unwrap_or_else(|| "all".into());
    std::fs::create_dir_all(&out).unwrap();
    let mut base = SceneSpec::load(std::path::Path::new("data/scenes/deep_frustum.toml")).unwrap();
    base.render.samples = Some(samples);
    let [width, _] = base.render.res.expect("the scene sets res");
    let eye = base.camera.translate.expect("the scene places the camera");
    let fov = base.camera.fov.expect("the scene sets fov");
    // Width of one pixel per unit of depth.
    let pixel_per_depth = 2.0 * (0.5 * fov).to_radians().tan() / width as f64;
    let with_model = |f: &dyn Fn(&mut ModelSpec)| {
        let mut s = base.clone();
        f(s.volumes[0].model.as_mut().unwrap());
        s
    };
    // One uniform volume per puff, voxels `1/per_pixel` of a pixel at its nearest depth (the
    // displaced sphere reaches 1 + amplitude radii).
    let per_puff = |per_pixel: f64| {
        let mut s = base.clone();
        let v = s.volumes.remove(0);
        let model = v.model.clone().unwrap();
        for p in &model.primitives {
            let PrimitiveSpec::Pyroclastic { center, radius, noise, .. } = p else { panic!("the scene holds pyroclastic puffs") };
            let reach = radius * (1.0 + noise.amplitude);
            let near = ((*center - eye).length() - reach).max(0.1);
            let mut vi = v.clone();
            let m = vi.model.as_mut().unwrap();
            m.frustum = None;
            m.voxel_size = Some(near * pixel_per_depth / per_pixel);
            m.primitives = vec![p.clone()];
            s.volumes.push(vi);
        }
        s
    };
    let uniform = |h: f64| with_model(&|m: &mut ModelSpec| {
        m.frustum = None;
        m.voxel_size = Some(h);
    });
    let frustum = |xy: f64, z: i64, dist: &str| {
        let dist = dist.to_string();
        with_model(&move |m: &mut ModelSpec| {
            let f = m.frustum.as_mut().unwrap();
            (f.xy_multiplier, f.z_slices, f.distribution) = (Some(xy), Some(z), Some(dist.clone()));
        })
    };
    if let Some(rest) = rows.strip_prefix("time") {
        // `time[-dsm]`: the xy 1, uniform-in-depth z 1024 buffer, column walk against generic.
        let mut spec = frustum(1.0, 1024, "uniform");
        if rest == "-dsm" {
            spec.render.lighting = Some(nimbus::scene::spec::LightingKind::Dsm);
        }
        column_timing::time_column_walk(&spec, 3);
        return;
    }
    let (reference, tm, tr, mib) = run(&per_puff(3.0), &out, "reference");
    println!("reference (per puff, 1/3 pixel): model {tm:.2} s, render {tr:.2} s, {mib:.1} MiB; {width} px wide, {samples}x{samples} samples");
    println!("| buffer | model s | render s | blocks MiB | RMSE |");
    println!("|---|---|---|---|---|");
    let row = |name: &str, spec: SceneSpec| {
        let (img, tm, tr, mib) = run(&spec, &out, name);
        println!("| {name} | {tm:.2} | {tr:.2} | {mib:.1} | {:.3e} |", rmse(&img, &reference));
    };
    if rows == "all" || rows == "reference" {
        row("per puff, 1/2 pixel", per_puff(2.0));
    }
    if rows == "all" || rows == "frustum" {
        row("frustum xy 1, z 512", frustum(1.0, 512, "depth"));
        row("frustum xy 1, z 1024", frustum(1.0, 1024, "depth"));
        row("frustum xy 1.5, z 1024", frustum(1.5, 1024, "depth"));
        row("frustum xy 2, z 1024", frustum(2.0, 1024, "depth"));
        row("frustum xy 1, uniform in depth, z 1024", frustum(1.0, 1024, "uniform"));
    }
    if rows == "all" || rows == "slices" {
        row("frustum xy 1, z 256", frustum(1.0, 256, "depth"));
        row("frustum xy 1.5, z 512", frustum(1.5, 512, "depth"));
        row("frustum xy 2, z 512", frustum(2.0, 512, "depth"));
    }
    if rows == "all" || rows == "linear" {
        row("frustum xy 1.5, uniform in depth, z 1024", frustum(1.5, 1024, "uniform"));
        row("frustum xy 2, uniform in depth, z 1024", frustum(2.0, 1024, "uniform"));
    }
    if rows == "all" || rows == "uniform" {
        for h in [0.135, 0.09, 0.06, 0.045, 0.03] {
            row(&format!("uniform {h}"), uniform(h));
        }
    }
}

//! Renderer benchmark: `nimbus render` against OpenVDB's `vdb_render` on the same fog volume
//! (`data/bunny_fog.vdb`), same image size, camera and world step, in the same run. Reports wall
//! times and each image's RMSE against a converged nimbus reference (small steps, 2×2 samples).
//!
//! vdb_render's light is rescaled to nimbus's units (irradiance 4π·colour with an isotropic phase)
//! and `-gain 0` turns off its shadow brightening, so both solve the same single-scattering problem.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

/// Image size; `NIMBUS_BENCH_RES=WxH` overrides the default.
fn res() -> String {
    std::env::var("NIMBUS_BENCH_RES").unwrap_or_else(|_| "192x192".to_string())
}
const CAMERA: [&str; 6] = ["--translate", "0,5,30", "--lookat", "0,4.8,0", "--fov", "40"];
const VOXEL: f64 = 0.081_207_588_315_010_07;

fn run(cmd: &mut Command) -> f64 {
    let t = Instant::now();
    let out = cmd.output().expect("run renderer");
    assert!(out.status.success(), "{:?} failed: {}", cmd, String::from_utf8_lossy(&out.stderr));
    t.elapsed().as_secs_f64()
}

fn read_rgba(p: &Path) -> Vec<[f32; 4]> {
    use exr::prelude::*;
    let img = read_first_rgba_layer_from_file(
        p,
        |res, _| (res.width(), vec![[0f32; 4]; res.width() * res.height()]),
        |(w, px), pos, (r, g, b, a): (f32, f32, f32, f32)| px[pos.y() * *w + pos.x()] = [r, g, b, a],
    )
    .expect("read exr");
    img.layer_data.channel_data.pixels.1
}

fn rmse(a: &[[f32; 4]], b: &[[f32; 4]], ch: std::ops::Range<usize>) -> f64 {
    let n = (a.len() * ch.len()) as f64;
    let s: f64 = a.iter().zip(b).map(|(p, q)| ch.clone().map(|k| ((p[k] - q[k]) as f64).powi(2)).sum::<f64>()).sum();
    (s / n).sqrt()
}

fn nimbus(vdb: &Path, out: &Path, step_vox: f64, shadow_vox: f64, samples: u32) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_nimbus"));
    let (sa, ss) = (0.1 / VOXEL, 1.5 / VOXEL);
    c.args(["render", vdb.to_str().unwrap(), "-o", out.to_str().unwrap(), "--res", &res()])
        .args(CAMERA)
        .args(["--absorb", &format!("{sa},{sa},{sa}"), "--scatter", &format!("{ss},{ss},{ss}")])
        .args(["--light", &format!("0.3,0.3,0,{0},{0},{0}", 4.0 * std::f64::consts::PI * 0.7)])
        .args(["--step-voxels", &step_vox.to_string(), "--shadow-step-voxels", &shadow_vox.to_string()])
        .args(["--samples", &samples.to_string(), "--threads", "2"]);
    c
}

fn main() {
    if Command::new("vdb_render").arg("-version").output().is_err() {
        eprintln!("vdb_render not found (Debian package libopenvdb-tools): skipping");
        return;
    }
    let vdb = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/bunny_fog.vdb");
    let dir = tempfile::tempdir().unwrap();
    let (refp, nimp, vdbp) = (dir.path().join("ref.exr"), dir.path().join("nimbus.exr"), dir.path().join("out.exr"));
    let t_ref = run(&mut nimbus(&vdb, &refp, 0.1, 0.25, 2));
    let reference = read_rgba(&refp);
    println!("Renderer: bunny fog {}, step 1 voxel ({VOXEL:.4} world), shadow step 3 voxels, 2 threads", res());
    println!("reference: nimbus step 0.1 voxel, shadow 0.25 voxel, 2x2 samples: {t_ref:.2} s");
    let reps = 3;
    let (mut tn, mut tv) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..reps {
        tn = tn.min(run(&mut nimbus(&vdb, &nimp, 1.0, 3.0, 1)));
        tv = tv.min(run(Command::new("vdb_render")
            .args([vdb.to_str().unwrap(), vdbp.to_str().unwrap(), "-res", &res()])
            .args(["-translate", "0,5,30", "-lookat", "0,4.8,0", "-fov", "40"])
            .args(["-absorb", "0.1,0.1,0.1", "-scatter", "1.5,1.5,1.5", "-light", "0.3,0.3,0,0.7,0.7,0.7"])
            .args(["-step", "1", "-shadowstep", "3", "-gain", "0", "-cutoff", "1e-6", "-cpus", "2"])));
    }
    let (n, v) = (read_rgba(&nimp), read_rgba(&vdbp));
    let peak = reference.iter().map(|p| p[0]).fold(0f32, f32::max);
    println!("{:<12} {:>9} {:>12} {:>12}", "renderer", "wall s", "RMSE rgb", "RMSE alpha");
    println!("{:<12} {:>9.3} {:>12.3e} {:>12.3e}", "nimbus", tn, rmse(&n, &reference, 0..3), rmse(&n, &reference, 3..4));
    println!("{:<12} {:>9.3} {:>12.3e} {:>12.3e}", "vdb_render", tv, rmse(&v, &reference, 0..3), rmse(&v, &reference, 3..4));
    println!("time ratio nimbus / vdb_render: {:.2} (best of {reps}); reference peak red {peak:.3}", tn / tv);
}

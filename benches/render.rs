//! Renderer benchmark: `nimbus render` against OpenVDB's `vdb_render` on the same fog volume
//! (`data/bunny_fog.vdb`), same image size, camera and world step, in the same run. Reports wall
//! times and each image's RMSE against a converged nimbus reference (small steps, 2×2 samples).
//!
//! vdb_render's light is rescaled to nimbus's units (irradiance 4π·colour with an isotropic phase)
//! and `-gain 0` turns off its shadow brightening, so both solve the same single-scattering problem.
//!
//! Second case: the bunny as a level set (`nimbus mesh2ls data/bunny.obj --dim 256`) rendered as a
//! surface, `vdb_render -shader diffuse` against `nimbus render --shader headlight` (the same
//! shading) and `--shader diffuse` (Lambert under the default light, with shadow rays), one sample
//! per pixel; reports times and the headlight image's agreement with vdb_render.
//! `NIMBUS_BENCH_CASE=surface` runs only this case.

mod common;

use common::read_rgba;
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
    let dir = tempfile::tempdir().unwrap();
    let reps = 3;
    // NIMBUS_BENCH_CASE=surface runs only the level-set case.
    if std::env::var("NIMBUS_BENCH_CASE").is_ok_and(|c| c == "surface") {
        surface_case(dir.path(), reps);
        return;
    }
    let vdb = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/bunny_fog.vdb");
    let (refp, nimp, vdbp) = (dir.path().join("ref.exr"), dir.path().join("nimbus.exr"), dir.path().join("out.exr"));
    let t_ref = run(&mut nimbus(&vdb, &refp, 0.1, 0.25, 2));
    let reference = read_rgba(&refp);
    println!("Renderer: bunny fog {}, step 1 voxel ({VOXEL:.4} world), shadow step 3 voxels, 2 threads", res());
    println!("reference: nimbus step 0.1 voxel, shadow 0.25 voxel, 2x2 samples: {t_ref:.2} s");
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
    surface_case(dir.path(), reps);
}

/// The bunny level set as a surface: nimbus (headlight, diffuse) against `vdb_render -shader diffuse`.
fn surface_case(dir: &Path, reps: usize) {
    let obj = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/bunny.obj");
    let ls = dir.join("bunny_ls.vdb");
    let bin = env!("CARGO_BIN_EXE_nimbus");
    run(Command::new(bin).args(["mesh2ls", obj.to_str().unwrap(), "-o", ls.to_str().unwrap(), "--dim", "256"]));
    let (vp, hp, dp) = (dir.join("ls_vdb.exr"), dir.join("ls_head.exr"), dir.join("ls_diffuse.exr"));
    let cam = ["0,5,30", "0,4.8,0", "40"];
    let nimbus_ls = |out: &Path, shader: &str| {
        let mut c = Command::new(bin);
        c.args(["render", ls.to_str().unwrap(), "-o", out.to_str().unwrap(), "--res", &res(), "--shader", shader])
            .args(["--translate", cam[0], "--lookat", cam[1], "--fov", cam[2], "--threads", "2"]);
        c
    };
    let (mut th, mut td, mut tv) = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
    for _ in 0..reps {
        th = th.min(run(&mut nimbus_ls(&hp, "headlight")));
        td = td.min(run(&mut nimbus_ls(&dp, "diffuse")));
        tv = tv.min(run(Command::new("vdb_render")
            .args([ls.to_str().unwrap(), vp.to_str().unwrap(), "-res", &res(), "-shader", "diffuse"])
            .args(["-translate", cam[0], "-lookat", cam[1], "-fov", cam[2], "-cpus", "2"])));
    }
    let (v, h) = (read_rgba(&vp), read_rgba(&hp));
    // vdb_render writes alpha 1 everywhere: its coverage is "any colour".
    let cov_v = |p: &[f32; 4]| p[0] + p[1] + p[2] > 0.0;
    let covered = v.iter().filter(|p| cov_v(p)).count();
    let differ = v.iter().zip(&h).filter(|(a, b)| cov_v(a) != (b[3] > 0.0)).count();
    let both: Vec<(&[f32; 4], &[f32; 4])> = v.iter().zip(&h).filter(|(a, b)| cov_v(a) && b[3] > 0.0).collect();
    let rmse_rgb = (both.iter().map(|(a, b)| (0..3).map(|k| ((a[k] - b[k]) as f64).powi(2)).sum::<f64>()).sum::<f64>()
        / (3 * both.len()).max(1) as f64)
        .sqrt();
    println!();
    println!("Level-set surface: bunny mesh2ls --dim 256, {}, 1 sample per pixel, 2 threads", res());
    println!("{:<26} {:>9}", "renderer", "wall s");
    println!("{:<26} {:>9.3}", "vdb_render -shader diffuse", tv);
    println!("{:<26} {:>9.3}", "nimbus --shader headlight", th);
    println!("{:<26} {:>9.3}", "nimbus --shader diffuse", td);
    println!(
        "time ratio nimbus headlight / vdb_render: {:.2}, diffuse (lit, shadowed) / vdb_render: {:.2} (best of {reps})",
        th / tv,
        td / tv
    );
    println!(
        "headlight vs vdb_render: {covered} covered pixels, {differ} differ in coverage, RGB RMSE {rmse_rgb:.2e} where both hit"
    );
    // With 4×4 samples per pixel, over pixels nimbus covers fully: what is left besides jitter.
    let h4p = dir.join("ls_head4.exr");
    run(nimbus_ls(&h4p, "headlight").args(["--samples", "4"]));
    let h4 = read_rgba(&h4p);
    let full: Vec<(&[f32; 4], &[f32; 4])> = v.iter().zip(&h4).filter(|(a, b)| cov_v(a) && b[3] == 1.0).collect();
    let rmse4 = (full.iter().map(|(a, b)| (0..3).map(|k| ((a[k] - b[k]) as f64).powi(2)).sum::<f64>()).sum::<f64>()
        / (3 * full.len()).max(1) as f64)
        .sqrt();
    println!("headlight 4x4 samples vs vdb_render: RGB RMSE {rmse4:.2e} over {} fully covered pixels", full.len());
}

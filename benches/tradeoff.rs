//! Error/time plane of the vdb_render-compatible bunny scene (`data/scenes/bunny_vdb_render.toml`):
//! runs `nimbus tradeoff` (full sweep, reference cached in `target/tradeoff-bench`), then places
//! OpenVDB's `vdb_render` in the same plane — its defaults (gain 0.2, cutoff 0.005) and the
//! physically matched variant (gain 0, cutoff 1e-6) — by its image's RMSE against the same
//! reference and its own ray-tracing time (`-v`, file reading excluded like nimbus's). Finally the
//! speed-up of precomputed lighting over brute force at equal error: brute force's time at a given
//! RMSE is interpolated (log–log) along its shadow-step curve.
//!
//! The same equal-error comparison is made on the bundled `data/scenes/bunny.toml` (two lights,
//! 2×2 samples) at 240×180, where more shading samples share each precomputed structure.
//!
//! `NIMBUS_BENCH_RES=WxH` sets the vdb_render scene's image size (default 320x240).

mod common;

use common::read_rgba;
use std::path::{Path, PathBuf};
use std::process::Command;

const CAMERA: [&str; 6] = ["-translate", "0,5,30", "-lookat", "0,4.8,0", "-fov", "40"];

fn res() -> String {
    std::env::var("NIMBUS_BENCH_RES").unwrap_or_else(|_| "320x240".to_string())
}

fn rmse(a: &[[f32; 4]], b: &[[f32; 4]]) -> f64 {
    let s: f64 = a.iter().zip(b).map(|(p, q)| (0..3).map(|c| (p[c] as f64 - q[c] as f64).powi(2)).sum::<f64>()).sum();
    (s / (3 * a.len()) as f64).sqrt()
}

/// `(knob, value, seconds, rmse)` rows of tradeoff.csv.
fn read_csv(p: &Path) -> Vec<(String, String, f64, f64)> {
    let t = std::fs::read_to_string(p).expect("tradeoff.csv");
    t.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].to_string(), f[1].trim_matches('"').to_string(), f[2].parse().unwrap(), f[6].parse().unwrap())
        })
        .collect()
}

/// Best (of 3) ray-tracing time reported by `vdb_render -v`, and its image.
fn vdb_render(vdb: &Path, out: &Path, extra: &[&str]) -> (f64, Vec<[f32; 4]>) {
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let o = Command::new("vdb_render")
            .args([vdb.to_str().unwrap(), out.to_str().unwrap(), "-res", &res(), "-v", "-cpus", "2"])
            .args(CAMERA)
            .args(extra)
            .output()
            .expect("run vdb_render");
        assert!(o.status.success(), "vdb_render failed: {}", String::from_utf8_lossy(&o.stderr));
        let log = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
        let t = log
            .lines()
            .skip_while(|l| !l.contains("ray-tracing"))
            .find_map(|l| l.split("completed in ").nth(1).and_then(|r| r.trim_end_matches(" sec").trim().parse::<f64>().ok()))
            .expect("vdb_render -v timing");
        best = best.min(t);
    }
    (best, read_rgba(out))
}

/// Brute force's time at RMSE `e`, interpolated log–log between the two brute-force points that
/// bracket it; `None` outside their range.
fn brute_time_at(brute: &[(f64, f64)], e: f64) -> Option<f64> {
    let mut pts = brute.to_vec();
    pts.sort_by(|a, b| a.1.total_cmp(&b.1));
    pts.windows(2).find_map(|w| {
        let ((t0, e0), (t1, e1)) = (w[0], w[1]);
        (e0 <= e && e <= e1 && e1 > e0).then(|| {
            let u = (e.ln() - e0.ln()) / (e1.ln() - e0.ln());
            (t0.ln() + u * (t1.ln() - t0.ln())).exp()
        })
    })
}

/// Run the full sweep of `scene` at `res` into `dir` (reference cached there); its CSV rows.
fn sweep(scene: &Path, dir: &Path, res: &str) -> Vec<(String, String, f64, f64)> {
    let o = Command::new(env!("CARGO_BIN_EXE_nimbus"))
        .args(["tradeoff", scene.to_str().unwrap(), "-o", dir.to_str().unwrap(), "--res", res, "--threads", "2"])
        .status()
        .expect("run nimbus tradeoff");
    assert!(o.success());
    read_csv(&dir.join("tradeoff.csv"))
}

/// Print each precomputed-lighting row's speed-up over brute force at equal RMSE.
fn equal_error(name: &str, rows: &[(String, String, f64, f64)]) {
    let brute: Vec<(f64, f64)> =
        rows.iter().filter(|r| r.0 == "baseline" || r.0 == "shadow_step").map(|r| (r.2, r.3)).collect();
    println!("\n{name}: precomputed lighting at equal error (brute force's time interpolated along its shadow-step curve)");
    println!("| lighting | time s | RMSE | brute force at that RMSE, s | speed-up |\n|---|---:|---:|---:|---:|");
    for r in rows.iter().filter(|r| r.0 == "lighting") {
        match brute_time_at(&brute, r.3) {
            Some(tb) => println!("| {} | {:.3} | {:.3e} | {tb:.3} | {:.2}× |", r.1, r.2, r.3, tb / r.2),
            None => println!("| {} | {:.3} | {:.3e} | outside the brute-force curve | |", r.1, r.2, r.3),
        }
    }
}

fn main() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let scene = root.join("data/scenes/bunny_vdb_render.toml");
    let vdb = root.join("data/bunny_fog.vdb");
    let dir = root.join("target/tradeoff-bench/bunny_vdb_render");
    let rows = sweep(&scene, &dir, &res());
    let reference = read_rgba(&dir.join("reference.exr"));
    println!("\nScene data/scenes/bunny_vdb_render.toml at {}, 2 threads; RMSE against the nimbus reference", res());
    println!("| renderer / setting | time s | RMSE |\n|---|---:|---:|");
    for r in &rows {
        if r.0 == "baseline" || r.0 == "step" {
            let what = if r.0 == "baseline" { "vdb_render's default steps (1 / 3 voxels), 1 sample".to_string() } else { format!("step {}", r.1) };
            println!("| nimbus, {what} | {:.3} | {:.3e} |", r.2, r.3);
        }
    }
    if Command::new("vdb_render").arg("-version").output().is_err() {
        println!("vdb_render not found (Debian package libopenvdb-tools): skipping it");
    } else {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("vr.exr");
        for (what, extra) in [
            ("defaults (gain 0.2, cutoff 0.005)", &[][..]),
            ("gain 0, cutoff 1e-6 (nimbus's model)", &["-gain", "0", "-cutoff", "1e-6"][..]),
            ("gain 0, cutoff 1e-6, steps 0.5 / 1 voxel", &["-gain", "0", "-cutoff", "1e-6", "-step", "0.5", "-shadowstep", "1"][..]),
            ("defaults, steps 2 / 3 voxels", &["-step", "2"][..]),
        ] {
            let (t, img) = vdb_render(&vdb, &out, extra);
            println!("| vdb_render {what} | {t:.3} | {:.3e} |", rmse(&img, &reference));
        }
    }
    equal_error("bunny_vdb_render.toml (1 light, 1 sample)", &rows);
    let rows = sweep(&root.join("data/scenes/bunny.toml"), &root.join("target/tradeoff-bench/bunny"), "240x180");
    equal_error("bunny.toml at 240x180 (2 lights, 2x2 samples)", &rows);
}

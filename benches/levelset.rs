//! Level-set benchmark: nimbus's native engine against OpenVDB (through the shim) in the same
//! run — mesh → level set on the bunny at 128, 256 and 512 voxels along its longest axis (time
//! and peak memory, each engine measured in its own child process), and CSG of two level sets.
//! Prints a Markdown table for docs/BENCHMARKS.md ("Level sets").
//!
//! Run: `cargo bench --bench levelset`. Both engines use all cores (rayon / TBB).
//! Child mode (used internally): `levelset --child native|openvdb N` prints
//! `seconds baseline_hwm_kib peak_hwm_kib active_voxels`.

mod common;

use common::time_best;
use glam::DVec3;
use nimbus::commands::{Engine, Mesh2LsOptions, csg_grids, mesh_to_level_set_grid};
use nimbus::grid::Grid;
use nimbus::levelset::{CsgOp, LevelSetGrid, VoxelSizing, sphere_level_set};
use nimbus::mesh::{ObjOptions, TriMesh, load_obj};
use std::hint::black_box;
use std::path::Path;
use std::process::Command;
use std::time::Instant;

/// Peak resident set size of this process (KiB), from `VmHWM` in /proc/self/status.
fn vm_hwm_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1).and_then(|v| v.parse().ok()))
        })
        .unwrap_or(0)
}

fn bunny() -> TriMesh {
    load_obj(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("data/bunny.obj"),
        &ObjOptions::default(),
    )
    .expect("data/bunny.obj")
    .mesh
}

fn engine_of(s: &str) -> Engine {
    match s {
        "native" => Engine::Native,
        "openvdb" => Engine::OpenVdb,
        other => panic!("unknown engine {other}"),
    }
}

fn opts(n: u32, engine: Engine) -> Mesh2LsOptions {
    Mesh2LsOptions {
        voxel: VoxelSizing::LongestAxis(n),
        ext_band: 3.0,
        int_band: 3.0,
        engine,
        sign: None,
        name: "ls".into(),
    }
}

/// Child: convert the bunny once per repetition, print best time and memory high-water marks.
fn child(engine: Engine, n: u32) {
    let mesh = bunny();
    let base = vm_hwm_kib();
    let reps = if n >= 512 { 1 } else { 3 };
    let mut best = f64::INFINITY;
    let mut active = 0;
    for _ in 0..reps {
        let t = Instant::now();
        let g = mesh_to_level_set_grid(&mesh, &opts(n, engine)).expect("mesh to level set");
        best = best.min(t.elapsed().as_secs_f64());
        active = g.active_voxel_count();
        black_box(g);
    }
    println!("{best} {base} {} {active}", vm_hwm_kib());
}

struct ChildResult {
    seconds: f64,
    peak_mib: f64,
    extra_mib: f64,
    active: u64,
}

fn run_child(engine: &str, n: u32) -> ChildResult {
    let exe = std::env::current_exe().expect("bench binary path");
    let out = Command::new(exe)
        .args(["--child", engine, &n.to_string()])
        .output()
        .expect("re-run the bench binary");
    assert!(
        out.status.success(),
        "child {engine} {n} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let f: Vec<f64> = text
        .split_whitespace()
        .map(|x| x.parse().expect("number"))
        .collect();
    ChildResult {
        seconds: f[0],
        peak_mib: f[2] / 1024.0,
        extra_mib: (f[2] - f[1]) / 1024.0,
        active: f[3] as u64,
    }
}


fn csg_row(label: &str, a: &Grid, b: &Grid) {
    for (op, name) in [
        (CsgOp::Union, "union"),
        (CsgOp::Intersection, "intersection"),
        (CsgOp::Difference, "difference"),
    ] {
        let tn = time_best(3, || {
            black_box(csg_grids(a, b, op, Engine::Native).unwrap());
        });
        let to = time_best(3, || {
            black_box(csg_grids(a, b, op, Engine::OpenVdb).unwrap());
        });
        println!(
            "| {label} | {name} | {:.1} | {:.1} | {:.2} |",
            tn * 1e3,
            to * 1e3,
            to / tn
        );
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--child") {
        child(
            engine_of(&args[i + 1]),
            args[i + 2].parse().expect("resolution"),
        );
        return;
    }
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!("### Mesh → level set (bunny, 3 + 3 voxel bands, {threads} hardware threads)\n");
    println!(
        "| voxels (longest axis) | active voxels | native s | OpenVDB s | OpenVDB / native | native peak MiB (Δ) | OpenVDB peak MiB (Δ) |"
    );
    println!("|---|---|---|---|---|---|---|");
    for n in [128u32, 256, 512] {
        let na = run_child("native", n);
        let ov = run_child("openvdb", n);
        println!(
            "| {n} | {} / {} | {:.3} | {:.3} | {:.2} | {:.0} (+{:.0}) | {:.0} (+{:.0}) |",
            na.active,
            ov.active,
            na.seconds,
            ov.seconds,
            ov.seconds / na.seconds,
            na.peak_mib,
            na.extra_mib,
            ov.peak_mib,
            ov.extra_mib
        );
    }

    println!("\n### CSG (ms, best of 3; OpenVDB times include native ⇄ OpenVDB conversion)\n");
    println!("| operands | op | native ms | OpenVDB ms | OpenVDB / native |");
    println!("|---|---|---|---|---|");
    let mesh = bunny();
    let (lo, hi) = mesh.bounds().unwrap();
    let shift = DVec3::new((hi - lo).x * 0.3, (hi - lo).y * 0.1, 0.0);
    let a = mesh_to_level_set_grid(&mesh, &opts(256, Engine::Native)).unwrap();
    let mut o = opts(256, Engine::Native);
    o.voxel = VoxelSizing::Size((hi - lo).max_element() / 256.0);
    let b = mesh_to_level_set_grid(&mesh.translated(shift), &o).unwrap();
    csg_row("two bunnies, 256, same transform", &a, &b);
    let s1 = sphere_level_set(LevelSetGrid::openvdb(0.01), DVec3::ZERO, 1.0, 3.0, 3.0)
        .unwrap()
        .into_grid("a");
    let s2 = sphere_level_set(
        LevelSetGrid::openvdb(0.013),
        DVec3::new(0.7, 0.2, 0.0),
        0.8,
        3.0,
        3.0,
    )
    .unwrap()
    .into_grid("b");
    csg_row(
        "spheres r=1 (h 0.01) and r=0.8 (h 0.013, resampled)",
        &s1,
        &s2,
    );
}

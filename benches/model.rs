//! Modeling throughput: noise samples per second (nimbus's band-limited fBm against the `noise`
//! crate's `Fbm<Perlin>` on the same points, same run), splat points per second, and an
//! instancing run, and splat throughput against OpenVDB's `points::rasterizeTrilinear` and
//! `points::FrustumRasterizer` on the same points, interleaved in the same run.
//! `cargo bench --bench model [-- noise|instance|splat]` (default all); `NIMBUS_BENCH_POINTS` sets
//! the instancer's point count (default 10⁷), `NIMBUS_BENCH_SPLAT_POINTS` the comparison's (4·10⁶).

use glam::DVec3;
use nimbus::model::{Fractal, FractalParams, SphereInstancer, SplatFilter, SplatSettings, splat_mass};
use ::noise::{Fbm, MultiFractal, NoiseFn, Perlin as CratePerlin};
use std::time::Instant;

fn best<T>(reps: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut out = None;
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let t = Instant::now();
        let r = f();
        best = best.min(t.elapsed().as_secs_f64());
        out = Some(r);
    }
    (best, out.expect("one rep"))
}

fn main() {
    let which: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    let on = |w: &str| which.is_empty() || which.iter().any(|a| a == w);
    if on("noise") {
        noise_bench();
    }
    if on("instance") {
        instance_bench();
    }
    if on("splat") {
        splat_bench();
    }
}

fn noise_bench() {
    let n = 2_000_000usize;
    let pts: Vec<DVec3> = (0..n).map(|i| DVec3::new(i as f64 * 0.0137, (i % 997) as f64 * 0.031, (i % 113) as f64 * 0.17)).collect();
    let ours = Fractal::new(FractalParams { octaves: 6, ..FractalParams::default() }).unwrap();
    let theirs: Fbm<CratePerlin> = Fbm::new(0).set_octaves(6).set_frequency(1.0).set_lacunarity(2.0).set_persistence(0.5);
    println!("Noise, {n} points, 6 octaves, one thread, best of 3:");
    let (t, s1) = best(3, || pts.iter().map(|p| ours.eval(*p, 0.0)).sum::<f64>());
    println!("  nimbus fBm (scalar)            {:8.2} M samples/s", n as f64 / t / 1e6);
    let (t2, s2) = best(3, || pts.iter().map(|p| theirs.get([p.x, p.y, p.z])).sum::<f64>());
    println!("  noise crate Fbm<Perlin>        {:8.2} M samples/s   (nimbus / crate: {:.2}x)", n as f64 / t2 / 1e6, t2 / t);
    let (t3, s3) = best(3, || pts.iter().map(|p| ours.eval_vec(*p, 0.0).x).sum::<f64>());
    println!("  nimbus vector fBm (3 channels) {:8.2} M samples/s", n as f64 / t3 / 1e6);
    let (t4, s4) = best(3, || pts.iter().map(|p| theirs.get([p.x, p.y, p.z]) + theirs.get([p.y, p.z, p.x]) + theirs.get([p.z, p.x, p.y])).sum::<f64>());
    println!("  noise crate, 3 channels        {:8.2} M samples/s   (nimbus / crate: {:.2}x)", n as f64 / t4 / 1e6, t4 / t3);
    let _ = (s1, s2, s3, s4);
}

fn instance_bench() {

    let count: u64 = std::env::var("NIMBUS_BENCH_POINTS").ok().and_then(|v| v.parse().ok()).unwrap_or(10_000_000);
    let inst = SphereInstancer {
        centre: DVec3::ZERO,
        radius: 1.0,
        count,
        surface: false,
        mass: 1.0 / count as f64,
        seed: 1,
        displacement: Some(Fractal::new(FractalParams { octaves: 4, amplitude: 0.3, ..FractalParams::default() }).unwrap()),
        modulation: None,
        velocity: DVec3::new(0.0, 2.0, 0.0),
    };
    let threads = rayon::current_num_threads();
    println!("Instancing {count} points ({threads} threads):");
    let (tp, pc) = best(1, || inst.points().unwrap());
    println!("  scatter + displace             {:8.2} s  ({:.2} M points/s)", tp, count as f64 / tp / 1e6);
    for (filter, shutter) in [(SplatFilter::Nearest, 0.0), (SplatFilter::Trilinear, 0.0), (SplatFilter::Trilinear, 0.02)] {
        let s = SplatSettings { voxel_size: 0.01, origin: DVec3::ZERO, filter, shutter_seconds: shutter, max_memory: 16 << 30 };
        let (ts, (f, r)) = best(1, || splat_mass(&pc, &s).unwrap());
        let d = r.domain.dims().as_dvec3();
        println!(
            "  splat {filter:?}, smear {shutter} s     {:8.2} s  ({:.2} M points/s, {} samples), {} blocks = {:.0} MiB of a {:.0} MiB dense domain",
            ts,
            count as f64 / ts / 1e6,
            r.samples,
            r.allocated_blocks,
            r.allocated_bytes as f64 / (1 << 20) as f64,
            d.x * d.y * d.z * 4.0 / (1 << 20) as f64
        );
        drop(f);
    }
}

/// nimbus's splats against OpenVDB's rasterizers on the same points, two comparisons: from the
/// arrays in memory (nimbus splats them; OpenVDB builds its PointDataGrid from them, then
/// rasterizes) and from the same `.vdb` points file (nimbus reads it through `vdb::points` and
/// splats; OpenVDB reads its grid and rasterizes); OpenVDB's rasterize call alone is reported
/// too. Each round runs every transfer back to back, nimbus and OpenVDB interleaved.
fn splat_bench() {
    use nimbus::model::transfer_average;
    use nimbus::vdb::points::{TimedRaster, VdbPoints, time_build_rasterize, time_rasterize, write_points};
    let count: u64 = std::env::var("NIMBUS_BENCH_SPLAT_POINTS").ok().and_then(|v| v.parse().ok()).unwrap_or(4_000_000);
    let h = 0.01;
    let inst = SphereInstancer {
        centre: DVec3::ZERO,
        radius: 1.0,
        count,
        surface: false,
        mass: 1.0,
        seed: 3,
        displacement: Some(Fractal::new(FractalParams { octaves: 3, amplitude: 0.3, ..FractalParams::default() }).unwrap()),
        modulation: None,
        velocity: DVec3::new(0.0, 2.0, 0.0),
    };
    let mut pc = inst.points().unwrap();
    let fps = 24.0f32;
    let radius = 2.5 * h;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pts.vdb");
    // OpenVDB centres voxel i at i·h: shift by −h/2 for the same voxels.
    let vp = VdbPoints {
        p: pc.p.iter().map(|p| (*p - 0.5 * h).to_array()).collect(),
        density: Some(vec![1.0; pc.len()]),
        v: pc.v.as_ref().map(|v| v.iter().map(|x| x.as_vec3().to_array()).collect()),
        pscale: Some(vec![radius as f32; pc.len()]),
        cd: None,
    };
    write_points(&path, "points", &vp, h).unwrap();
    pc.density = Some(vec![1.0; pc.len()]);
    let mut spheres = pc.clone();
    spheres.pscale = Some(vec![radius; pc.len()]);
    let still = nimbus::model::PointCloud { v: None, ..pc.clone() };
    let attr = vec![1.0; pc.len()];
    let set = |filter, shutter| SplatSettings { voxel_size: h, origin: DVec3::ZERO, filter, shutter_seconds: shutter, max_memory: 16 << 30 };
    let threads = rayon::current_num_threads();
    println!("Splats against OpenVDB, {count} points in a unit ball, voxel {h}, {threads} threads (both), best of 3 interleaved rounds:");
    let names = ["weighted average (rasterizeTrilinear)", "nearest accumulate (FrustumRasterizer)", "spheres r = 2.5 voxels (FrustumRasterizer, useRadius)", "nearest + motion blur 1 frame (FrustumRasterizer)"];
    let modes = [TimedRaster::Trilinear, TimedRaster::Accumulate, TimedRaster::AccumulateRadius, TimedRaster::AccumulateBlur];
    // Per transfer, best of the rounds: [nimbus from the arrays, OpenVDB rasterize alone, OpenVDB
    // build + rasterize, OpenVDB read + rasterize, nimbus read + splat in place, nimbus's read
    // alone, OpenVDB's read alone, nimbus read + splat the earlier way (read_points_f64's copy,
    // binned by the leaf runs), of which read].
    let mut best = [[f64::INFINITY; 9]; 4];
    // `NIMBUS_BENCH_SPLAT_ROWS` (e.g. "2" or "0,3") picks transfers, `NIMBUS_BENCH_SPLAT_ROUNDS` the
    // rounds, `NIMBUS_BENCH_SPLAT_ONLY_NIMBUS` skips OpenVDB and the file (for profiling).
    let rows: Vec<usize> = std::env::var("NIMBUS_BENCH_SPLAT_ROWS").ok().map_or((0..4).collect(), |v| v.split(',').filter_map(|x| x.trim().parse().ok()).filter(|k| *k < 4).collect());
    let rounds: usize = std::env::var("NIMBUS_BENCH_SPLAT_ROUNDS").ok().and_then(|v| v.parse().ok()).unwrap_or(3);
    let only_nimbus = std::env::var("NIMBUS_BENCH_SPLAT_ONLY_NIMBUS").is_ok();
    // `NIMBUS_BENCH_SPLAT_FILE_ONLY` runs only the rows from the file (OpenVDB read + rasterize,
    // nimbus read + splat both ways), interleaved.
    let file_only = std::env::var("NIMBUS_BENCH_SPLAT_FILE_ONLY").is_ok();
    // One transfer of nimbus on the file's points, binned by its leaf runs on its own lattice.
    let run_runs = |k: usize, pc: &nimbus::model::PointCloud, runs: &nimbus::model::LeafRuns, s: &dyn Fn(SplatFilter, f64) -> SplatSettings| -> (f64, bool) {
        match k {
            0 => {
                let f = nimbus::model::transfer_average_runs(pc, pc.density.as_deref().unwrap(), Some(runs), &s(SplatFilter::Trilinear, 0.0)).unwrap();
                (f.data_window().iter().filter(|ijk| f.is_active(*ijk)).count() as f64, true)
            }
            1 => splat_runs(pc, runs, &s(SplatFilter::Nearest, 0.0)),
            2 => splat_runs(pc, runs, &s(SplatFilter::Trilinear, 0.0)),
            _ => splat_runs(pc, runs, &s(SplatFilter::Nearest, 1.0 / fps as f64)),
        }
    };
    let mut grouped = [true; 4];
    // One transfer of nimbus on a point cloud (the file's attributes as read).
    let run = |k: usize, pc: &nimbus::model::PointCloud, attr: &[f64]| -> f64 {
        match k {
            0 => {
                let f = transfer_average(pc, attr, &set(SplatFilter::Trilinear, 0.0)).unwrap();
                f.data_window().iter().filter(|ijk| f.is_active(*ijk)).count() as f64
            }
            1 => splat_sum(pc, &set(SplatFilter::Nearest, 0.0)),
            2 => splat_sum(pc, &set(SplatFilter::Trilinear, 0.0)),
            _ => splat_sum(pc, &set(SplatFilter::Nearest, 1.0 / fps as f64)),
        }
    };
    for _round in 0..rounds {
        for &k in &rows {
            if file_only {
                let tv = time_rasterize(&path, "points", "density", modes[k], fps).unwrap();
                best[k][3] = best[k][3].min(tv.read + tv.raster);
                best[k][6] = best[k][6].min(tv.read);
                let (a, b, c) = nimbus_in_place(k, &path, fps, &run_runs);
                best[k][4] = best[k][4].min(a);
                best[k][5] = best[k][5].min(b);
                grouped[k] &= c;
                let tv = time_rasterize(&path, "points", "density", modes[k], fps).unwrap();
                best[k][3] = best[k][3].min(tv.read + tv.raster);
                best[k][6] = best[k][6].min(tv.read);
                let (a, b, _) = nimbus_from_file(k, &path, &run_runs);
                best[k][7] = best[k][7].min(a);
                best[k][8] = best[k][8].min(b);
                continue;
            }
            let t = Instant::now();
            let sum = match k {
                0 => run(0, &still, &attr),
                1 => run(1, &still, &attr),
                2 => run(2, &spheres, &attr),
                _ => run(3, &pc, &attr),
            };
            best[k][0] = best[k][0].min(t.elapsed().as_secs_f64());
            if only_nimbus {
                continue;
            }
            let tv = time_rasterize(&path, "points", "density", modes[k], fps).unwrap();
            best[k][1] = best[k][1].min(tv.raster);
            best[k][3] = best[k][3].min(tv.read + tv.raster);
            best[k][6] = best[k][6].min(tv.read);
            let tb = time_build_rasterize(&vp, h, "density", modes[k], fps).unwrap();
            best[k][2] = best[k][2].min(tb.build + tb.raster);
            let (a, b, c) = nimbus_in_place(k, &path, fps, &run_runs);
            best[k][4] = best[k][4].min(a);
            best[k][5] = best[k][5].min(b);
            grouped[k] &= c;
            let (a, b, _) = nimbus_from_file(k, &path, &run_runs);
            best[k][7] = best[k][7].min(a);
            best[k][8] = best[k][8].min(b);
            let _ = (sum, tv.sum, tb.sum);
        }
    }
    if file_only {
        println!("(NIMBUS_BENCH_SPLAT_FILE_ONLY: the rows from the file only; OpenVDB run twice per round)");
    } else {
    println!("From the arrays in memory (OpenVDB builds its PointDataGrid, then rasterizes), and OpenVDB's rasterize call alone:");
    println!("| transfer | nimbus | OpenVDB build + rasterize | OpenVDB rasterize alone | nimbus points/s | nimbus speed / OpenVDB build + rasterize | / OpenVDB rasterize alone |");
    println!("|---|---:|---:|---:|---:|---:|---:|");
    for &k in &rows {
        let [a, b, c, ..] = best[k];
        println!("| {} | {:.2} s | {:.2} s | {:.2} s | {:.2} M | {:.2}× | {:.2}× |", names[k], a, c, b, count as f64 / a / 1e6, c / a, b / a);
    }
    }
    println!("From the same .vdb points file (nimbus: the grid's leaves read in place, PointGridInPlace + splat_mass_leaves / transfer_average_leaves, spheres by the copy path; OpenVDB: read + rasterize; before: read_points_f64's copy + splat by the leaf runs):");
    println!("| transfer | nimbus read + splat | of which read | in place | before: read + splat | of which read | OpenVDB read + rasterize | of which read | OpenVDB / nimbus | OpenVDB / before |");
    println!("|---|---:|---:|---|---:|---:|---:|---:|---:|---:|");
    for &k in &rows {
        let [_, _, _, d, e, f, g, b, bf] = best[k];
        println!("| {} | {:.3} s | {:.3} s | {} | {:.3} s | {:.3} s | {:.3} s | {:.3} s | {:.2}× | {:.2}× |", names[k], e, f, if grouped[k] { "yes" } else { "no" }, b, bf, d, g, d / e, d / b);
    }
}

/// Splat and drop the grid (the timing includes building the sparse field), returning its block count.
fn splat_sum(pc: &nimbus::model::PointCloud, s: &SplatSettings) -> f64 {
    let (f, r) = splat_mass(pc, s).unwrap();
    drop(f);
    r.allocated_blocks as f64
}

/// [`splat_sum`] by leaf runs: the block count and whether the runs were the bins.
fn splat_runs(pc: &nimbus::model::PointCloud, runs: &nimbus::model::LeafRuns, s: &SplatSettings) -> (f64, bool) {
    let (f, r) = nimbus::model::splat_mass_runs(pc, Some(runs), s).unwrap();
    drop(f);
    (r.allocated_blocks as f64, r.leaf_runs)
}

/// nimbus from the file as a `lattice = "points"` scene does it: `read_points_f64` (values
/// widened by the shim, the leaf runs and the lattice), the attributes the transfer uses kept,
/// the splat on the file's lattice binned by the runs. Seconds in all, of which reading, and
/// whether the runs were the bins.
type RunRuns<'a> = dyn Fn(usize, &nimbus::model::PointCloud, &nimbus::model::LeafRuns, &dyn Fn(SplatFilter, f64) -> SplatSettings) -> (f64, bool) + 'a;
fn nimbus_from_file(k: usize, path: &std::path::Path, run_runs: &RunRuns<'_>) -> (f64, f64, bool) {
    let t = Instant::now();
    let vp = nimbus::vdb::points::read_points_f64(path, "points").unwrap();
    let lat = vp.lattice.unwrap();
    let runs = nimbus::model::LeafRuns { origins: vp.leaves.origins, first: vp.leaves.first };
    let pc = nimbus::model::PointCloud { p: vp.p, v: if k == 3 { vp.v } else { None }, pscale: if k == 2 { vp.pscale } else { None }, density: vp.density, cd: None };
    let read = t.elapsed().as_secs_f64();
    let (h, origin) = (lat.voxel_size, lat.translation - 0.5 * lat.voxel_size);
    let s = move |filter, shutter| SplatSettings { voxel_size: h, origin, filter, shutter_seconds: shutter, max_memory: 16 << 30 };
    let (_, grouped) = run_runs(k, &pc, &runs, &s);
    (t.elapsed().as_secs_f64(), read, grouped)
}

/// nimbus from the file read in place (`PointGridInPlace`: OpenVDB's leaf arrays, no copy), on
/// the file's lattice; the sphere row takes the copy path ([`nimbus_from_file`]). Seconds in all,
/// of which reading, and whether the in-place path ran.
fn nimbus_in_place(k: usize, path: &std::path::Path, fps: f32, run_runs: &RunRuns<'_>) -> (f64, f64, bool) {
    if k == 2 {
        let (a, b, _) = nimbus_from_file(k, path, run_runs);
        return (a, b, false);
    }
    let t = Instant::now();
    let g = nimbus::vdb::points::PointGridInPlace::open(path, "points", true, k == 3).unwrap();
    let read = t.elapsed().as_secs_f64();
    let lat = g.lattice().unwrap();
    let (h, origin) = (lat.voxel_size, lat.translation - 0.5 * lat.voxel_size);
    let s = |filter, shutter| SplatSettings { voxel_size: h, origin, filter, shutter_seconds: shutter, max_memory: 16 << 30 };
    let (f, r) = match k {
        0 => nimbus::model::transfer_average_leaves(&g, &s(SplatFilter::Trilinear, 0.0)).unwrap(),
        1 => nimbus::model::splat_mass_leaves(&g, &s(SplatFilter::Nearest, 0.0)).unwrap(),
        _ => nimbus::model::splat_mass_leaves(&g, &s(SplatFilter::Nearest, 1.0 / fps as f64)).unwrap(),
    };
    drop(f);
    let total = t.elapsed().as_secs_f64();
    drop(g);
    (total, read, r.in_place)
}

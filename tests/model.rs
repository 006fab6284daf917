//! Volume modeling: primitives against closed forms, band-limited noise against aliasing, sparse
//! allocation and the memory limit, bad input, determinism, culling, and `nimbus model`.

mod common;

use common::{nimbus, s, stderr};
use glam::DVec3;
use nimbus::camera::Camera;
use nimbus::model::*;

fn rasterize_one(p: &dyn Primitive, h: f64) -> (nimbus::field::SparseField<f32>, ModelReport) {
    let settings = ModelSettings { resolution: Resolution::VoxelSize(h), ..ModelSettings::default() };
    rasterize(&[p], &["p".into()], &settings, &nimbus::progress::Silent).unwrap()
}

fn mass(f: &nimbus::field::SparseField<f32>, h: f64) -> f64 {
    f.data_window().iter().map(|ijk| f.value(ijk) as f64).sum::<f64>() * h * h * h
}

#[test]
fn sphere_mass_matches_the_ball_at_every_resolution() {
    let sphere = Sphere { centre: DVec3::new(0.3, -0.2, 0.1), radius: 0.8, density: 2.0 };
    let want = 2.0 * 4.0 / 3.0 * std::f64::consts::PI * 0.8f64.powi(3);
    for h in [0.1, 0.05, 0.02] {
        let (f, r) = rasterize_one(&sphere, h);
        let rel = (mass(&f, h) - want).abs() / want;
        eprintln!("h {h}: mass {:.5} vs {want:.5} (rel {rel:.2e}), {} blocks", mass(&f, h), r.allocated_blocks);
        // The one-voxel ramp is centred on the surface: the error is second order in h/r.
        assert!(rel < 0.5 * (h / 0.8) * (h / 0.8) + 1e-3, "h {h}: relative mass error {rel}");
        // The mapping puts voxel centres at (i + 0.5)·h from the world origin.
        let c = f.mapping().voxel_to_world(DVec3::splat(0.5));
        assert!((c - DVec3::splat(0.5 * h)).length() < 1e-12);
    }
}

/// Fraction of the energy of `f` sampled at `n` points `dx` apart along x that lies above
/// frequency `f_cut` (cycles per unit), by a direct DFT.
fn energy_above(f: impl Fn(f64) -> f64, n: usize, dx: f64, f_cut: f64) -> f64 {
    let v: Vec<f64> = (0..n).map(|i| f(i as f64 * dx)).collect();
    let mean = v.iter().sum::<f64>() / n as f64;
    let (mut above, mut total) = (0.0, 0.0);
    for k in 1..n / 2 {
        let (mut re, mut im) = (0.0, 0.0);
        for (i, x) in v.iter().enumerate() {
            let a = std::f64::consts::TAU * (k * i) as f64 / n as f64;
            re += (x - mean) * a.cos();
            im -= (x - mean) * a.sin();
        }
        let e = re * re + im * im;
        total += e;
        if k as f64 / (n as f64 * dx) > f_cut {
            above += e;
        }
    }
    above / total
}

#[test]
fn band_limited_noise_keeps_its_energy_below_the_buffer_nyquist() {
    // Octaves from 1 to 128 cycles per unit; a buffer of voxel h = 1/16 has Nyquist 8.
    let params = FractalParams { octaves: 8, frequency: 1.0, amplitude: 1.0, gain: 0.75, seed: 4, ..FractalParams::default() };
    let f = Fractal::new(params).unwrap();
    let h = 1.0 / 16.0;
    let line = |x: f64| DVec3::new(x, 0.37, -0.61);
    // What a coarse rasterization evaluates, sampled 8× finer than the buffer: the energy above the
    // buffer's Nyquist frequency is what sampling at h would alias.
    let (n, dx, f_n) = (2048, h / 8.0, 0.5 / h);
    let limited = energy_above(|x| f.eval(line(x), h), n, dx, f_n);
    let unlimited = energy_above(|x| f.eval(line(x), 0.0), n, dx, f_n);
    eprintln!("energy above Nyquist: band-limited {limited:.4}, unlimited {unlimited:.4}");
    // Perlin octaves are not strictly band-limited: each leaks a little past twice its frequency.
    assert!(limited < 0.02, "band-limited: {limited} of the energy above Nyquist");
    assert!(unlimited > 5.0 * limited, "unlimited {unlimited} vs band-limited {limited}");
    // A fine buffer keeps every octave: the band limit changes nothing below Nyquist.
    let fine = h / 64.0; // Nyquist 512: every octave (up to 128) is below half of it
    for i in 0..100 {
        let p = line(i as f64 * 0.013);
        assert_eq!(f.eval(p, fine), f.eval(p, 0.0));
    }
}

#[test]
fn only_touched_blocks_are_allocated() {
    // Two small spheres 173 units apart: the domain is 2000³ voxels (32 GB dense), the blocks a few hundred.
    let a = Sphere { centre: DVec3::ZERO, radius: 0.5, density: 1.0 };
    let b = Sphere { centre: DVec3::splat(100.0), radius: 0.5, density: 1.0 };
    let settings = ModelSettings { resolution: Resolution::VoxelSize(0.05), ..ModelSettings::default() };
    let (f, r) = rasterize(&[&a, &b], &["a".into(), "b".into()], &settings, &nimbus::progress::Silent).unwrap();
    eprintln!("{r:?}");
    let ball_blocks = 2.0 * 4.0 / 3.0 * std::f64::consts::PI * (0.55f64 / 0.4).powi(3);
    assert!((r.allocated_blocks as f64) < 4.0 * ball_blocks + 64.0, "{} blocks", r.allocated_blocks);
    assert!(r.allocated_bytes * 1000 < r.dense_bytes, "allocated {} of dense {}", r.allocated_bytes, r.dense_bytes);
    assert_eq!(f.blocks().count(), r.allocated_blocks);
    // Memory of the field follows the blocks, not the domain.
    assert!(f.memory_bytes() < 4 * r.allocated_bytes as usize + (1 << 20));
}

#[test]
fn the_memory_limit_refuses_with_a_voxel_size_that_fits() {
    let p = Sphere { centre: DVec3::ZERO, radius: 1.0, density: 1.0 };
    let tight = ModelSettings { resolution: Resolution::VoxelSize(0.005), max_memory: 64 << 20, ..ModelSettings::default() };
    let e = rasterize(&[&p], &["primitive 1 (sphere)".into()], &tight, &nimbus::progress::Silent).unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("primitive 1 (sphere)") && msg.contains("voxel size 0.005") && msg.contains("64 MiB"), "{msg}");
    let ModelError::TooMuchMemory { fit, .. } = e else { panic!("{msg}") };
    let ok = ModelSettings { resolution: Resolution::VoxelSize(fit), ..tight };
    let (_, r) = rasterize(&[&p], &["s".into()], &ok, &nimbus::progress::Silent).unwrap();
    assert!(r.allocated_bytes <= 64 << 20, "the suggested voxel size {fit} fits: {} bytes", r.allocated_bytes);
    // Indices beyond ±2^29 are refused before anything is allocated.
    let far = Sphere { centre: DVec3::new(1e9, 0.0, 0.0), radius: 1.0, density: 1.0 };
    let e = rasterize(&[&far], &["far".into()], &ModelSettings { resolution: Resolution::VoxelSize(0.01), ..ModelSettings::default() }, &nimbus::progress::Silent).unwrap_err();
    assert!(e.to_string().contains("2^29"), "{e}");
}

#[test]
fn pyroclastic_2d_has_no_overhangs_and_3d_does() {
    let noise = Fractal::new(FractalParams { octaves: 4, frequency: 2.0, amplitude: 0.5, seed: 9, ..FractalParams::default() }).unwrap();
    let mk = |displace_2d| PyroclasticPoint { centre: DVec3::ZERO, radius: 1.0, density: 1.0, noise: noise.clone(), displace_2d };
    let (p2, p3) = (mk(true), mk(false));
    let mut overhangs = 0;
    for k in 0..400 {
        let (th, ph) = (k as f64 * 0.618 * std::f64::consts::TAU, ((k as f64 + 0.5) / 400.0 * 2.0 - 1.0).acos());
        let dir = DVec3::new(ph.sin() * th.cos(), ph.sin() * th.sin(), ph.cos());
        let (mut last2, mut last3, mut rose3) = (f64::INFINITY, f64::INFINITY, false);
        for i in 0..300 {
            let q = dir * (0.5 + i as f64 * 0.005);
            let (d2, d3) = (p2.density(q, 0.01), p3.density(q, 0.01));
            assert!(d2 <= last2 + 1e-12, "2D displacement rose along a ray at {q}");
            if d3 > last3 + 1e-9 {
                rose3 = true;
            }
            (last2, last3) = (d2, d3);
        }
        overhangs += rose3 as u32;
    }
    assert!(overhangs > 0, "3D displacement makes overhangs");
}

#[test]
fn the_model_is_the_same_for_any_thread_count() {
    let noise = Fractal::new(FractalParams { octaves: 5, amplitude: 0.4, seed: 2, ..FractalParams::default() }).unwrap();
    let p = PyroclasticPoint { centre: DVec3::ZERO, radius: 0.7, density: 1.0, noise, displace_2d: false };
    let run = |n| {
        rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap().install(|| rasterize_one(&p, 0.03).0)
    };
    let (a, b) = (run(1), run(2));
    let w = a.data_window().union(&b.data_window());
    assert!(w.iter().all(|ijk| a.value(ijk).to_bits() == b.value(ijk).to_bits()));
}

#[test]
fn primitives_outside_the_camera_are_culled() {
    let cam = Camera::perspective(DVec3::new(0.0, 0.0, 5.0), DVec3::ZERO, DVec3::Y, 40.0, 1.0).unwrap();
    let front = Sphere { centre: DVec3::ZERO, radius: 0.5, density: 1.0 };
    let behind = Sphere { centre: DVec3::new(0.0, 0.0, 9.0), radius: 0.5, density: 1.0 };
    let aside = Sphere { centre: DVec3::new(30.0, 0.0, 0.0), radius: 0.5, density: 1.0 };
    let settings = ModelSettings { resolution: Resolution::VoxelSize(0.05), camera: Some(cam), ..ModelSettings::default() };
    let names: Vec<String> = ["front", "behind", "aside"].map(String::from).to_vec();
    let (f, r) = rasterize(&[&front, &behind, &aside], &names, &settings, &nimbus::progress::Silent).unwrap();
    assert_eq!(r.culled, 2);
    let (g, _) = rasterize_one(&front, 0.05);
    assert!(g.data_window().iter().all(|ijk| f.value(ijk) == g.value(ijk)));
    assert!(nimbus::model::modeler::outside_view(&settings.camera.clone().unwrap(), DVec3::splat(20.0), DVec3::splat(21.0), 0.1));
}

#[test]
fn bad_primitives_name_the_primitive_and_the_key() {
    let good_noise = FractalParams::default();
    for (spec, needle) in [
        (PrimitiveSpec::Sphere { center: DVec3::ZERO, radius: -1.0, density: None }, "radius -1"),
        (PrimitiveSpec::Sphere { center: DVec3::NAN, radius: 1.0, density: None }, "center"),
        (PrimitiveSpec::Sphere { center: DVec3::ZERO, radius: 1.0, density: Some(f64::INFINITY) }, "density inf"),
        (PrimitiveSpec::NoisePoint { center: DVec3::ZERO, radius: 1.0, density: None, noise: FractalParams { octaves: 0, ..good_noise } }, "octaves 0"),
        (PrimitiveSpec::Pyroclastic { center: DVec3::ZERO, radius: 1.0, density: None, noise: FractalParams { gain: 2.0, ..good_noise }, displace_2d: false }, "gain 2"),
        (PrimitiveSpec::PyroclasticLine { points: vec![DVec3::ZERO], radius: vec![1.0], density: vec![], noise: good_noise }, "at least 2 vertices"),
        (PrimitiveSpec::PyroclasticLine { points: vec![DVec3::ZERO, DVec3::X, DVec3::Y], radius: vec![1.0, 2.0], density: vec![], noise: good_noise }, "radius has 2 values for 3 points"),
    ] {
        let e = spec.build("primitive 3 (x)", Some(0.1)).err().expect("refused").to_string();
        assert!(e.contains("primitive 3 (x)") && e.contains(needle), "{e} lacks {needle:?}");
    }
}

fn write(dir: &std::path::Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn nimbus_model_writes_a_grid_openvdb_reads_and_render_uses_it() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write(
        dir.path(),
        "cloud.toml",
        "[[volume]]\n[volume.model]\nvoxel_size = 0.05\n[[volume.model.primitive]]\ntype = \"pyroclastic\"\ncenter = [0.0, 0.0, 0.0]\nradius = 0.6\n\
         [render]\nres = [32, 24]\n",
    );
    let out = dir.path().join("cloud.vdb");
    let o = nimbus(&["model", s(&scene), "-o", s(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let e = stderr(&o);
    let blocks: usize = e.split(" of ").next().unwrap().rsplit(", ").next().unwrap().split(' ').next().unwrap().parse().unwrap();
    assert!(blocks > 0, "{e}");
    let listed = std::process::Command::new("vdb_print").args(["-l", s(&out)]).output().unwrap();
    let text = String::from_utf8_lossy(&listed.stdout);
    assert!(text.contains("density") && text.contains("float"), "{text}");
    let info = nimbus::vdb::read_file(&out, None).unwrap();
    let g = &info.grids[0].0;
    assert_eq!(g.name, "density");
    assert!(g.active_voxel_count() > 1000);
    // The render of the scene models the same grid in memory.
    let exr = dir.path().join("cloud.exr");
    let o = nimbus(&["render", s(&scene), "-o", s(&exr)]);
    assert!(o.status.success() && stderr(&o).contains("modeled 1 primitive"), "{}", stderr(&o));
    // Bad input: a negative radius names the volume, primitive and key; nothing is written.
    let bad = write(dir.path(), "bad.toml", "[[volume]]\n[volume.model]\n[[volume.model.primitive]]\ntype = \"sphere\"\ncenter = [0.0, 0.0, 0.0]\nradius = -2.0\n");
    let out2 = dir.path().join("bad.vdb");
    let o = nimbus(&["model", s(&bad), "-o", s(&out2)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("volume 1: primitive 1 (sphere): radius -2"), "{}", stderr(&o));
    assert!(!out2.exists());
    // An unknown primitive type is a scene error naming the line.
    let unk = write(dir.path(), "unk.toml", "[[volume]]\n[volume.model]\n[[volume.model.primitive]]\ntype = \"teapot\"\n");
    let o = nimbus(&["model", s(&unk), "-o", s(&out2)]);
    assert!(!o.status.success() && stderr(&o).contains("unk.toml:4") && stderr(&o).contains("teapot"), "{}", stderr(&o));
    // A memory limit below the model's need is refused with a voxel size that fits.
    let o = nimbus(&["model", s(&scene), "-o", s(&out2), "--voxel-size", "0.002", "--max-memory", "16"]);
    assert!(!o.status.success() && stderr(&o).contains("use a voxel size of at least"), "{}", stderr(&o));
}

use nimbus::model::points::{load_csv, load_ply};

fn uni(r: &mut common::Lcg, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * r.next_f64()
}

fn cloud(n: usize, seed: u64, with_v: bool) -> PointCloud {
    let mut r = common::Lcg(seed);
    let mut pc = PointCloud::default();
    let (mut m, mut v) = (Vec::new(), Vec::new());
    for _ in 0..n {
        pc.p.push(DVec3::new(uni(&mut r, -1.0, 1.0), uni(&mut r, -0.5, 0.5), uni(&mut r, 2.0, 3.0)));
        m.push(uni(&mut r, 0.1, 2.0));
        v.push(DVec3::new(uni(&mut r, -3.0, 3.0), uni(&mut r, 0.0, 5.0), 0.0));
    }
    pc.density = Some(m);
    pc.v = with_v.then_some(v);
    pc
}

fn splat_settings(h: f64, filter: SplatFilter, shutter: f64) -> SplatSettings {
    SplatSettings { voxel_size: h, origin: DVec3::ZERO, filter, shutter_seconds: shutter, max_memory: 1 << 30 }
}

fn grid_sum(f: &nimbus::field::SparseField<f32>) -> f64 {
    f.data_window().iter().map(|ijk| f.value(ijk) as f64).sum()
}

#[test]
fn splats_conserve_mass_with_and_without_smear() {
    let pc = cloud(20000, 3, true);
    let total: f64 = pc.density.as_ref().unwrap().iter().sum();
    for filter in [SplatFilter::Nearest, SplatFilter::Trilinear] {
        for shutter in [0.0, 0.04] {
            let (f, r) = splat_mass(&pc, &splat_settings(0.03, filter, shutter)).unwrap();
            let rel = (grid_sum(&f) - total).abs() / total;
            assert!(rel < 1e-6, "{filter:?} shutter {shutter}: grid {} vs points {total} (rel {rel:e})", grid_sum(&f));
            if shutter > 0.0 {
                assert!(r.samples > 4 * r.points as u64, "smear sub-samples {}", r.samples);
            } else {
                assert_eq!(r.samples, r.points as u64);
            }
        }
    }
}

#[test]
fn the_smear_has_the_length_of_velocity_times_shutter() {
    let h = 0.01;
    let pc = PointCloud { p: vec![DVec3::new(0.105, 0.205, 0.305)], v: Some(vec![DVec3::new(2.0, 0.0, 0.0)]), density: Some(vec![3.0]), ..PointCloud::default() };
    let (f, r) = splat_mass(&pc, &splat_settings(h, SplatFilter::Nearest, 0.1)).unwrap();
    // 0.2 world units = 20 voxels, sampled every half voxel: 40 sub-samples from the middle of
    // voxel 10 to the middle of voxel 30, so 21 voxels.
    assert_eq!(r.samples, 40);
    let bb = f.active_bbox();
    assert_eq!((bb.min.x, bb.max.x, bb.max.y - bb.min.y, bb.max.z - bb.min.z), (10, 30, 0, 0), "{bb:?}");
    let (mut m, mut mx) = (0.0, 0.0);
    for ijk in bb.iter() {
        let v = f.value(ijk) as f64;
        m += v;
        mx += v * (ijk.x as f64 + 0.5) * h;
    }
    assert!((m - 3.0).abs() < 1e-6 && (mx / m - (0.105 + 0.1)).abs() < 0.5 * h, "mass {m}, centroid {}", mx / m);
}

/// The exact chord shares of the voxel-space segment `[a, b]` (brute force: every plane crossing,
/// sorted; each piece to the voxel containing its middle).
fn segment_shares(a: DVec3, b: DVec3, mut f: impl FnMut(glam::IVec3, f64)) {
    let d = b - a;
    let mut ts = vec![0.0, 1.0];
    for k in 0..3 {
        if d[k] != 0.0 {
            let (lo, hi) = (a[k].min(b[k]), a[k].max(b[k]));
            let mut x = lo.floor() + 1.0;
            while x < hi {
                ts.push((x - a[k]) / d[k]);
                x += 1.0;
            }
        }
    }
    ts.sort_by(f64::total_cmp);
    for w in ts.windows(2) {
        if w[1] > w[0] {
            f((a + d * (0.5 * (w[0] + w[1]))).floor().as_ivec3(), w[1] - w[0]);
        }
    }
}

#[test]
fn nearest_smear_is_the_exact_chord_smear() {
    // Random segments (some several blocks long, crossing block edges in every direction), plus
    // segments along an axis, starting and ending on voxel planes and diagonal through corners,
    // and a zero velocity (the nearest splat).
    let h = 0.02;
    let mut pc = cloud(3000, 11, true);
    let v = pc.v.as_mut().unwrap();
    for (i, vi) in v.iter_mut().enumerate() {
        vi.z = [0.0, -4.0, 7.0][i % 3];
    }
    let special = [
        (DVec3::new(0.1, 0.2, 2.5), DVec3::new(3.0, 0.0, 0.0)),
        (DVec3::new(0.1, 0.2, 2.5), DVec3::new(-3.0, 0.0, 0.0)),
        (DVec3::new(0.1, 0.2, 2.5), DVec3::new(2.0, 2.0, 2.0)),
        (DVec3::new(0.1, 0.2, 2.5), DVec3::new(-2.0, 2.0, -2.0)),
        (DVec3::new(0.13, -0.07, 2.21), DVec3::ZERO),
        (DVec3::new(0.13, -0.07, 2.21), DVec3::new(1e-9, 0.0, 0.0)),
    ];
    for (p, vi) in special {
        pc.p.push(p);
        v.push(vi);
        pc.density.as_mut().unwrap().push(1.5);
    }
    let shutter = 0.05;
    let (f, _) = splat_mass(&pc, &splat_settings(h, SplatFilter::Nearest, shutter)).unwrap();
    let mut exact = std::collections::HashMap::<glam::IVec3, f64>::new();
    let (v, m) = (pc.v.as_ref().unwrap(), pc.density.as_ref().unwrap());
    for i in 0..pc.len() {
        let (a, b) = (pc.p[i] / h, (pc.p[i] + v[i] * shutter) / h);
        if a == b {
            *exact.entry(a.floor().as_ivec3()).or_default() += m[i];
        } else {
            segment_shares(a, b, |ijk, w| *exact.entry(ijk).or_default() += m[i] * w);
        }
    }
    let mut worst = 0.0f64;
    for ijk in f.active_bbox().iter() {
        let (x, y) = (exact.get(&ijk).copied().unwrap_or(0.0), f.value(ijk) as f64);
        worst = worst.max((x - y).abs() / x.max(1e-3));
    }
    // Every exact voxel of non-negligible share is in the grid.
    assert!(exact.iter().all(|(k, x)| *x < 1e-9 || f.active_bbox().contains(*k)));
    assert!(worst < 1e-5, "{} voxels, worst relative {worst:e}", exact.len());
    let total: f64 = m.iter().sum();
    assert!((grid_sum(&f) - total).abs() < 1e-6 * total);
}

#[test]
fn trilinear_splat_equals_the_brute_force_sum() {
    let pc = cloud(300, 5, false);
    let h = 0.07;
    let (f, _) = splat_mass(&pc, &splat_settings(h, SplatFilter::Trilinear, 0.0)).unwrap();
    let m = pc.density.as_ref().unwrap();
    let mut brute: std::collections::HashMap<glam::IVec3, f64> = Default::default();
    for (p, mi) in pc.p.iter().zip(m) {
        let vs = *p / h;
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let ijk = (vs - 0.5).floor().as_ivec3() + glam::IVec3::new(dx, dy, dz) + glam::IVec3::ONE;
                    let c = ijk.as_dvec3() + 0.5;
                    let w = (1.0 - (vs - c).abs()).max(DVec3::ZERO);
                    let w = w.x * w.y * w.z;
                    if w > 0.0 {
                        *brute.entry(ijk).or_default() += w * mi;
                    }
                }
            }
        }
    }
    for ijk in f.data_window().iter() {
        let want = brute.get(&ijk).copied().unwrap_or(0.0);
        assert!((f.value(ijk) as f64 - want).abs() <= 1e-6 * want.max(1.0), "{ijk}: {} vs {want}", f.value(ijk));
    }
    assert!(brute.keys().all(|k| f.data_window().contains(*k)), "nothing is lost outside the domain");
}

#[test]
fn the_weighted_average_transfer_matches_its_definition() {
    let pc = cloud(500, 9, false);
    let h = 0.1;
    let s = splat_settings(h, SplatFilter::Trilinear, 0.0);
    let attr: Vec<f64> = pc.p.iter().map(|p| 2.0 + p.x - 0.5 * p.y).collect();
    let avg = transfer_average(&pc, &attr, &s).unwrap();
    let (mut num, mut den): (std::collections::HashMap<glam::IVec3, f64>, std::collections::HashMap<glam::IVec3, f64>) = Default::default();
    for (p, a) in pc.p.iter().zip(&attr) {
        let vs = *p / h;
        let b = (vs - 0.5).floor().as_ivec3();
        for k in 0..8 {
            let o = glam::IVec3::new(k & 1, (k >> 1) & 1, (k >> 2) & 1);
            let c = (b + o).as_dvec3() + 0.5;
            let w = (1.0 - (vs - c).abs()).max(DVec3::ZERO);
            let w = w.x * w.y * w.z;
            *num.entry(b + o).or_default() += w * a;
            *den.entry(b + o).or_default() += w;
        }
    }
    let mut checked = 0;
    for (k, d) in &den {
        if *d > 0.0 {
            let want = num[k] / d;
            assert!((avg.value(*k) as f64 - want).abs() < 1e-5, "{k}: {} vs {want}", avg.value(*k));
            checked += 1;
        }
    }
    assert!(checked > 100);
    // A constant attribute transfers exactly.
    let c = transfer_average(&pc, &vec![0.75; pc.len()], &s).unwrap();
    assert!(den.keys().all(|k| den[k] == 0.0 || c.value(*k) == 0.75));
}

#[test]
fn splats_are_the_same_for_any_thread_count() {
    let pc = cloud(50000, 11, true);
    let run = |n| {
        rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap().install(|| splat_mass(&pc, &splat_settings(0.02, SplatFilter::Trilinear, 0.03)).unwrap().0)
    };
    let (a, b) = (run(1), run(2));
    assert!(a.data_window().iter().all(|ijk| a.value(ijk).to_bits() == b.value(ijk).to_bits()));
}

#[test]
fn far_apart_clusters_splat_as_each_cluster_alone() {
    // Two clusters 400 units apart at voxel 0.02: the blocks' box is far too sparse for a dense
    // block index, so the splat takes its sorted block list; each cluster's voxels must still be
    // bit-identical to splatting that cluster alone (a small, dense-index splat), with and without
    // a smear, for both filters.
    let a = cloud(3000, 21, true);
    let mut b = cloud(2000, 22, true);
    b.p.iter_mut().for_each(|p| *p += DVec3::new(400.0, -300.0, 250.0));
    let join = |x: &Option<Vec<f64>>, y: &Option<Vec<f64>>| Some([x.clone().unwrap(), y.clone().unwrap()].concat());
    let both = PointCloud {
        p: [a.p.clone(), b.p.clone()].concat(),
        v: Some([a.v.clone().unwrap(), b.v.clone().unwrap()].concat()),
        density: join(&a.density, &b.density),
        ..PointCloud::default()
    };
    for filter in [SplatFilter::Nearest, SplatFilter::Trilinear] {
        for shutter in [0.0, 0.03] {
            let s = splat_settings(0.02, filter, shutter);
            let (fb, rb) = splat_mass(&both, &s).unwrap();
            let mut blocks = 0;
            for part in [&a, &b] {
                let (f, r) = splat_mass(part, &s).unwrap();
                blocks += r.allocated_blocks;
                let bb = f.active_bbox();
                assert!(bb.iter().all(|ijk| f.value(ijk).to_bits() == fb.value(ijk).to_bits()), "{filter:?} shutter {shutter}");
            }
            assert_eq!(rb.allocated_blocks, blocks, "{filter:?} shutter {shutter}");
            let total: f64 = both.density.as_ref().unwrap().iter().sum();
            assert!((grid_sum_active(&fb) - total).abs() < 1e-6 * total, "{filter:?} shutter {shutter}");
        }
    }
}

/// Sum over the active voxels only (the far-apart domain is too large to walk densely).
fn grid_sum_active(f: &nimbus::field::SparseField<f32>) -> f64 {
    let mut s = 0.0;
    f.for_each_active(|_, v| s += v as f64);
    s
}

#[test]
fn point_files_read_back_every_attribute() {
    let dir = tempfile::tempdir().unwrap();
    let csv = write(dir.path(), "p.csv", "x,y,z,vx,vy,vz,pscale,density,r,g,b\n0.5,1,2,0,1,0,0.1,2,1,0.5,0.25\n-1,0,3.5,1,0,0,0.2,1,0,0,1\n");
    let pc = load_csv(&csv).unwrap();
    assert_eq!(pc.p, vec![DVec3::new(0.5, 1.0, 2.0), DVec3::new(-1.0, 0.0, 3.5)]);
    assert_eq!(pc.v.as_ref().unwrap()[0], DVec3::Y);
    assert_eq!(pc.pscale, Some(vec![0.1, 0.2]));
    assert_eq!(pc.density, Some(vec![2.0, 1.0]));
    assert_eq!(pc.cd.as_ref().unwrap()[0], DVec3::new(1.0, 0.5, 0.25));
    // ASCII and binary PLY of the same points, with 8-bit colours.
    let ascii = write(dir.path(), "a.ply", "ply\nformat ascii 1.0\ncomment test\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n0.5 1 2 255 0 51\n-1 0 3.5 0 255 0\n");
    let mut bin = b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n".to_vec();
    for (p, c) in [([0.5f32, 1.0, 2.0], [255u8, 0, 51]), ([-1.0, 0.0, 3.5], [0, 255, 0])] {
        for x in p {
            bin.extend(x.to_le_bytes());
        }
        bin.extend(c);
    }
    let binp = dir.path().join("b.ply");
    std::fs::write(&binp, &bin).unwrap();
    for p in [&ascii, &binp] {
        let pc = load_ply(p).unwrap();
        assert_eq!(pc.p, vec![DVec3::new(0.5, 1.0, 2.0), DVec3::new(-1.0, 0.0, 3.5)], "{}", p.display());
        assert_eq!(pc.cd.as_ref().unwrap()[0], DVec3::new(1.0, 0.0, 0.2));
    }
    // Bad files name the file and the line or vertex.
    for (name, text, needle) in [
        ("rag.csv", "x,y,z\n1,2,3\n1,2\n", "line 3"),
        ("nan.csv", "x,y,z\n1,2,abc\n", "'abc' is not a number"),
        ("nox.csv", "a,b,c\n1,2,3\n", "no x, y, z"),
        ("trunc.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n", "ends after 1 of 3"),
        ("huge.ply", "ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n", "cannot fit"),
        ("noply.ply", "hello\n", "not a PLY file"),
    ] {
        let p = write(dir.path(), name, text);
        let e = nimbus::model::load_points(&p).unwrap_err().to_string();
        assert!(e.contains(name) && e.contains(needle), "{e} lacks {needle:?}");
    }
    // Values out of range are refused when the cloud is used.
    let neg = PointCloud { p: vec![DVec3::ZERO], pscale: Some(vec![-1.0]), ..PointCloud::default() };
    assert!(neg.validate("points.csv").unwrap_err().contains("pscale -1"));
    let empty = PointCloud::default();
    assert!(empty.validate("points.csv").unwrap_err().contains("no points"));
    let nan = PointCloud { p: vec![DVec3::new(f64::NAN, 0.0, 0.0)], ..PointCloud::default() };
    assert!(splat_mass(&nan, &splat_settings(0.1, SplatFilter::Nearest, 0.0)).is_err());
}

#[test]
fn the_splat_lattice_origin_is_checked_at_its_edges() {
    let pc = PointCloud { p: vec![DVec3::new(0.105, 0.205, 0.305)], density: Some(vec![3.0]), ..PointCloud::default() };
    let at = |origin: DVec3| splat_mass(&pc, &SplatSettings { origin, ..splat_settings(0.1, SplatFilter::Nearest, 0.0) });
    // Non-finite origins are refused by name, with a value that works.
    for bad in [DVec3::new(f64::NAN, 0.0, 0.0), DVec3::new(0.0, f64::INFINITY, 0.0), DVec3::new(0.0, 0.0, f64::NEG_INFINITY)] {
        let e = at(bad).unwrap_err().to_string();
        assert!(e.contains("origin") && e.contains("finite"), "{e}");
    }
    // An origin so far away that voxel indices cannot be formed is refused, not wrapped.
    let e = at(DVec3::splat(-1e300)).unwrap_err().to_string();
    assert!(e.contains("lattice origin") && e.contains("voxel size"), "{e}");
    // Zero and a half-voxel shift: the point lands in the voxel that holds it on each lattice,
    // with all of its mass.
    for (origin, voxel) in [(DVec3::ZERO, glam::IVec3::new(1, 2, 3)), (DVec3::splat(-0.05), glam::IVec3::new(1, 2, 3)), (DVec3::splat(0.06), glam::IVec3::new(0, 1, 2))] {
        let (f, _) = at(origin).unwrap();
        assert_eq!(f.value(voxel), 3.0, "origin {origin}");
        let mut total = 0.0;
        f.for_each_active(|_, v| total += v as f64);
        assert_eq!(total, 3.0, "origin {origin}");
    }
}

#[test]
fn instanced_points_are_deterministic_and_inside_their_bounds() {
    let disp = Fractal::new(FractalParams { octaves: 3, amplitude: 0.2, seed: 1, ..FractalParams::default() }).unwrap();
    let inst = SphereInstancer { centre: DVec3::new(1.0, 2.0, 3.0), radius: 0.5, count: 20000, surface: false, mass: 0.01, seed: 7, displacement: Some(disp), modulation: None, velocity: DVec3::ZERO };
    let pc = inst.points().unwrap();
    assert_eq!(pc.len(), 20000);
    assert_eq!(pc, inst.points().unwrap());
    let maxr = pc.p.iter().map(|p| (*p - inst.centre).length()).fold(0.0, f64::max);
    // Displacement at most the amplitude per axis: within radius·(1 + √3·0.2).
    assert!(maxr <= 0.5 * (1.0 + 3f64.sqrt() * 0.2) + 1e-9 && maxr > 0.45, "max radius {maxr}");
    let surf = SphereInstancer { surface: true, displacement: None, ..inst.clone() }.points().unwrap();
    assert!(surf.p.iter().all(|p| ((*p - inst.centre).length() - 0.5).abs() < 1e-12));
    assert!(SphereInstancer { count: 0, ..inst.clone() }.points().is_err());
    assert!(SphereInstancer { radius: f64::NAN, ..inst }.points().is_err());
}

#[test]
fn a_level_set_primitive_holds_the_mesh_volume_and_grows_with_displacement() {
    let dir = tempfile::tempdir().unwrap();
    // A unit cube as an OBJ (volume 1).
    let obj = write(
        dir.path(),
        "cube.obj",
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n\
         f 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n",
    );
    let h = 0.05;
    let mk = |amp: f64| PrimitiveSpec::LevelSet {
        mesh: obj.clone(),
        density: None,
        noise: FractalParams { amplitude: amp, seed: 3, ..FractalParams::default() },
        noise_scale: Some(0.5),
    };
    let plain = mk(0.0).build("primitive 1 (level_set)", Some(h)).unwrap();
    let (f, _) = rasterize_one(plain.as_ref(), h);
    let m = mass(&f, h);
    assert!((m - 1.0).abs() < 0.03, "cube volume {m}");
    let bumpy = mk(0.1).build("primitive 1 (level_set)", Some(h)).unwrap();
    let (g, _) = rasterize_one(bumpy.as_ref(), h);
    let mb = mass(&g, h);
    // |fbm| ≤ 0.1 pushes the surface out by at most 0.1: the volume grows, below (1.2)³.
    assert!(mb > m + 0.01 && mb < 1.2f64.powi(3), "displaced volume {mb} vs {m}");
    assert!(mk(0.0).build("p", None).err().unwrap().to_string().contains("voxel_size"));
    let missing = PrimitiveSpec::LevelSet { mesh: dir.path().join("nope.obj"), density: None, noise: FractalParams::default(), noise_scale: None };
    assert!(missing.build("primitive 2 (level_set)", Some(h)).err().unwrap().to_string().contains("nope.obj"));
}

#[test]
fn points_with_velocity_and_colour_give_the_volume_its_channels() {
    let dir = tempfile::tempdir().unwrap();
    let mut csv = String::from("x,y,z,vx,vy,vz,density,r,g,b\n");
    let mut r = common::Lcg(17);
    for _ in 0..4000 {
        let (x, y, z) = (r.next_f64() - 0.5, r.next_f64() - 0.5, r.next_f64() - 0.5);
        csv.push_str(&format!("{x},{y},{z},1.5,0,0,1,1,0.1,0.1\n"));
    }
    write(dir.path(), "pts.csv", &csv);
    let scene = write(
        dir.path(),
        "pts.toml",
        "[[volume]]\nmaterial = { scatter = [20.0, 20.0, 20.0], absorb = [1.0, 1.0, 1.0] }\n[volume.model]\nvoxel_size = 0.05\n\
         [[volume.model.primitive]]\ntype = \"points\"\nfile = \"pts.csv\"\nmass = 0.00002\n[render]\nres = [24, 24]\n",
    );
    let out = dir.path().join("pts.vdb");
    let o = nimbus(&["model", s(&scene), "-o", s(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let f = nimbus::vdb::read_file(&out, None).unwrap();
    let mut names: Vec<&str> = f.grids.iter().map(|(g, _)| g.name.as_str()).collect();
    names.sort();
    assert_eq!(names, ["Cd", "density", "v"]);
    let grid = |n: &str| &f.grids.iter().find(|(g, _)| g.name == n).unwrap().0;
    // Every point moves at (1.5, 0, 0) and is red: the averages are exactly that where active.
    for (g, want) in [(grid("v"), glam::Vec3::new(1.5, 0.0, 0.0)), (grid("Cd"), glam::Vec3::new(1.0, 0.1, 0.1))] {
        let nimbus::grid::FieldData::Vec3(v) = &g.field else { panic!("vec3") };
        let active: Vec<_> = v.data_window().iter().filter(|ijk| v.is_active(*ijk)).collect();
        assert!(active.len() > 100);
        assert!(active.iter().all(|ijk| (v.value(*ijk) - want).abs().max_element() < 1e-5), "{}", g.name);
    }
    // Rendered, the colour channel tints the scattering red.
    let exr = dir.path().join("pts.exr");
    let o = nimbus(&["render", s(&scene), "-o", s(&exr)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let px = common::read_rgba(&exr);
    let (rs, gs) = px.iter().fold((0.0, 0.0), |(a, b), p| (a + p[0] as f64, b + p[1] as f64));
    // Optically thin (about 0.3 along a ray): radiance follows σs, so red over green is near the
    // tint's 10; a thick medium would saturate every channel.
    assert!(rs > 3.0 * gs && rs > 0.0, "red {rs} vs green {gs}");
}

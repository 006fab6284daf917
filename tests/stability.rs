//! Numerical stability at the extremes (docs/STABILITY.md names each test here): optical depths,
//! sample counts, steps, non-finite voxels, scene scales. Every test checks a closed form, a round
//! trip or a clear refusal.

use glam::{DVec3, IVec3};
use nimbus::field::SparseField;
use nimbus::geom::Box3i;
use nimbus::render::*;

/// A `res` voxel field holding `value` everywhere in its window (background 0).
fn const_field(res: IVec3, value: f32) -> SparseField<f32> {
    let b = Box3i::from_res(res);
    let mut f = SparseField::new(b, b, 0.0);
    f.fill_box(b, value, true);
    f
}

/// A homogeneous slab `0 ≤ y ≤ 1` (32 × 8 × 32 voxels of 0.125) of optical depth `tau_voxel` per
/// voxel and albedo 0.8, lit by a distant light from `to_light` (irradiance 1), and the closed-form
/// radiance seen straight down: with μ the light's cosine to +Y, a point at depth z receives
/// `exp(−σt z/μ)` and is seen through `exp(−σt z)`, so
/// `L = σs·p(−μ)·(1 − exp(−σt H (1 + 1/μ))) / (σt (1 + 1/μ))`.
fn thick_slab(tau_voxel: f64, to_light: DVec3) -> (Scene, f64) {
    let voxel = 0.125;
    let st = tau_voxel / voxel;
    let mat = Material { absorption: DVec3::splat(0.2 * st), scattering: DVec3::splat(0.8 * st), ..Material::default() };
    // Nearest reads: a slab with sharp faces, as the closed form assumes.
    let vol = VoxelVolume::with_voxel_size(const_field(IVec3::new(32, 8, 32), 1.0), voxel, DVec3::ZERO, mat)
        .unwrap()
        .with_interpolation(nimbus::field::Interpolation::Nearest);
    let dir = to_light.normalize();
    let scene = Scene::new().with_medium(vol).with_light(Light::distant(dir, DVec3::ONE).unwrap());
    let mu = dir.y;
    let k = 1.0 + 1.0 / mu;
    let p = PhaseFunction::Isotropic.eval(-mu);
    let want = 0.8 * st * p * -(-st * k).exp_m1() / (st * k);
    (scene, want)
}

/// Issue 14 item 3: single scattering is right at any optical depth per step (the default step of
/// one voxel, shadow step three voxels), within 1 %, for light from above and from 30° off.
#[test]
fn thick_lit_slab_matches_closed_form_at_every_optical_depth() {
    for to_light in [DVec3::Y, DVec3::new(0.5, 0.866, 0.0)] {
        for tau in [0.01, 1.0, 10.0, 100.0, 1e4] {
            let (scene, want) = thick_slab(tau, to_light);
            let s = RenderSettings { step: 0.125, shadow_step: 0.375, ..RenderSettings::default() };
            let integ = Integrator::new(&scene, &s).unwrap();
            let mut tr = integ.tracer();
            for (i, jitter) in [0.5, 0.137, 0.93].into_iter().enumerate() {
                let ray = Ray::new(DVec3::new(2.0 + 0.01 * i as f64, 3.0, 2.0), DVec3::NEG_Y);
                let r = tr.trace(&ray, jitter, 7 + i as u64);
                let err = (r.radiance.x - want).abs() / want;
                assert!(err < 0.01, "τ {tau}/voxel, light {to_light}, jitter {jitter}: {} vs {want} ({:.3} %)", r.radiance.x, 100.0 * err);
            }
        }
    }
}

/// Between the optical depths the issue names, and on both sides of the scheme's switch
/// (`TAU_THIN`): the worst error over 50 jitters of the lit slab's single scattering at one-voxel
/// steps stays below 0.6 % at every optical depth per step (the midpoint rule alone: 1.04 % at 0.29).
#[test]
fn single_scattering_error_is_bounded_at_every_optical_depth_per_step() {
    for tau in [0.05, 0.1, 0.15, 0.19, 0.2, 0.21, 0.25, 0.29, 0.31, 0.5, 0.7, 1.0, 3.0, 10.0, 30.0] {
        let (scene, want) = thick_slab(tau, DVec3::Y);
        let s = RenderSettings { step: 0.125, shadow_step: 0.375, ..RenderSettings::default() };
        let integ = Integrator::new(&scene, &s).unwrap();
        let mut tr = integ.tracer();
        let mut worst: f64 = 0.0;
        for i in 0..50 {
            let r = tr.trace(&Ray::new(DVec3::new(2.0, 3.0, 2.0), DVec3::NEG_Y), i as f64 / 50.0, i);
            worst = worst.max((r.radiance.x - want).abs() / want);
        }
        eprintln!("tau {tau}: worst {:.3} %", worst * 100.0);
        assert!(worst < 6e-3, "τ {tau} per step: worst error {:.3} %", worst * 100.0);
    }
}

// ---------------------------------------------------------------------------------------------
// Issue 14 items 1, 2, 4, 5, 7 and the work limits, through the library and the binary.

/// A 16³ box of density `value` in voxels of `voxel`, as a .vdb file in `dir`.
fn box_file(dir: &std::path::Path, voxel: f64, origin: DVec3, value: f32) -> std::path::PathBuf {
    use nimbus::grid::{Grid, GridClass};
    use nimbus::mapping::{Mapping, MatrixMapping};
    let b = Box3i::from_res(IVec3::splat(16));
    let mut f = const_field(IVec3::splat(16), value);
    f.set_mapping(Mapping::Matrix(MatrixMapping::uniform(voxel, origin, b)));
    let path = dir.join(format!("box_{voxel}_{}.vdb", origin.x));
    nimbus::vdb::write_file(&path, &[Grid::float("density", GridClass::FogVolume, f)], Default::default()).unwrap();
    path
}

fn nimbus(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_nimbus")).args(args).output().unwrap()
}

/// Mean alpha of an EXR.
fn mean_alpha(p: &std::path::Path) -> f64 {
    use exr::prelude::*;
    let img = read_first_rgba_layer_from_file(
        p,
        |res, _| vec![0f32; res.width() * res.height()],
        |px: &mut Vec<f32>, pos, (_r, _g, _b, a): (f32, f32, f32, f32)| px[pos.y() * 8 + pos.x()] = a,
    )
    .unwrap();
    let v = &img.layer_data.channel_data.pixels;
    v.iter().map(|a| *a as f64).sum::<f64>() / v.len() as f64
}

/// Item 1: N ≥ 65536 is refused (N² would wrap in 32 bits), and a large N still averages right.
#[test]
fn samples_per_axis_is_bounded_and_large_counts_average_right() {
    let s = RenderSettings { samples_per_axis: 65536, ..RenderSettings::default() };
    let e = s.validate().unwrap_err().to_string();
    assert!(e.contains("samples_per_axis") && e.contains("65535"), "{e}");
    assert!(RenderSettings { samples_per_axis: MAX_SAMPLES_PER_AXIS, ..RenderSettings::default() }.validate().is_ok());
    // 300² = 90000 samples of a 1×1 image of an absorbing box: alpha = 1 − exp(−σ·1.6).
    let mat = Material { absorption: DVec3::splat(0.5), scattering: DVec3::ZERO, ..Material::default() };
    let vol = VoxelVolume::with_voxel_size(const_field(IVec3::splat(16), 1.0), 0.1, DVec3::ZERO, mat)
        .unwrap()
        .with_interpolation(nimbus::field::Interpolation::Nearest);
    let scene = Scene::new().with_medium(vol);
    let cam = nimbus::camera::Camera::orthographic(DVec3::new(0.8, 0.8, 5.0), DVec3::NEG_Z, DVec3::Y, 1.0, 1.0).unwrap();
    let st = RenderSettings { width: 1, height: 1, samples_per_axis: 300, step: 0.1, shadow_step: 0.1, ..RenderSettings::default() };
    let img = render(&scene, &cam, &st).unwrap();
    let want = 1.0 - (-0.5f64 * 1.6).exp();
    assert!((img.pixels[0][3] as f64 - want).abs() < 1e-5, "{} vs {want}", img.pixels[0][3]);
}

/// Item 2: `+Inf` voxels are opaque, NaN voxels read 0 and are counted, in the renderer; level
/// sets with NaN are refused.
#[test]
fn infinite_voxels_are_opaque_and_nan_voxels_are_counted() {
    let cam = nimbus::camera::Camera::orthographic(DVec3::new(0.8, 0.8, 5.0), DVec3::NEG_Z, DVec3::Y, 0.2, 0.2).unwrap();
    let st = RenderSettings { width: 4, height: 4, step: 0.1, shadow_step: 0.3, ..RenderSettings::default() };
    let mat = Material { absorption: DVec3::splat(0.1), scattering: DVec3::splat(1.0), ..Material::default() };
    for (value, opaque) in [(f32::INFINITY, true), (f32::NAN, false), (f32::NEG_INFINITY, false)] {
        let mut f = const_field(IVec3::splat(16), 0.0);
        f.fill_box(Box3i::new(IVec3::new(6, 6, 6), IVec3::new(9, 9, 9)), value, true);
        let vol = VoxelVolume::with_voxel_size(f, 0.1, DVec3::ZERO, mat).unwrap();
        let nf = vol.non_finite();
        assert_eq!(nf.total(), 64, "{value}: {nf:?}");
        let scene = Scene::new().with_medium(vol).with_light(Light::distant(DVec3::Z, DVec3::ONE).unwrap());
        let img = render(&scene, &cam, &st).unwrap();
        for p in &img.pixels {
            assert!(p.iter().all(|v| v.is_finite()), "{value}: {p:?}");
            if opaque {
                assert_eq!(p[3], 1.0, "{value}: {p:?}");
                assert!(p[0] > 0.0, "an opaque scatterer lit from the camera still scatters: {p:?}");
            } else {
                assert_eq!(*p, [0.0; 4], "{value}: {p:?}");
            }
        }
    }
    let grid = nimbus::levelset::LevelSetGrid::openvdb(0.1);
    let mut ls = nimbus::levelset::sphere_level_set(grid, DVec3::ZERO, 1.0, 3.0, 3.0).unwrap().into_field();
    ls.set(IVec3::new(10, 0, 0), f32::NAN);
    let e = nimbus::levelset::LevelSet::from_field(ls.clone()).map(|_| ()).expect_err("NaN level set refused").to_string();
    assert!(e.contains("NaN"), "{e}");
    let m = ls.mapping().voxel_to_world_matrix().unwrap();
    let e = LevelSetSurface::new(ls, m, 0.0, SurfaceShader::from_name("normal", DVec3::ONE).unwrap()).map(|_| ()).expect_err("refused").to_string();
    assert!(e.contains("1 NaN"), "{e}");
}

/// Item 4: a step that would take more than 2⁴⁰ steps across the scene is refused, naming the
/// step and a value that works; so is a camera so far away that lattice indices lose exactness.
#[test]
fn absurd_steps_are_refused() {
    let vol = VoxelVolume::with_voxel_size(const_field(IVec3::splat(16), 1.0), 0.1, DVec3::ZERO, Material::default()).unwrap();
    let scene = Scene::new().with_medium(vol);
    for (step, shadow) in [(1e-300, 0.1), (0.1, 1e-300), (1e-12, 0.1)] {
        let st = RenderSettings { step, shadow_step: shadow, ..RenderSettings::default() };
        let e = Integrator::new(&scene, &st).err().expect("refused").to_string();
        assert!(e.contains("step") && e.contains("use at least"), "{e}");
    }
    let far = nimbus::camera::Camera::orthographic(DVec3::new(0.8, 0.8, 1e12), DVec3::NEG_Z, DVec3::Y, 1.0, 1.0).unwrap();
    let st = RenderSettings { width: 2, height: 2, step: 1e-3, shadow_step: 1e-3, ..RenderSettings::default() };
    assert!(render(&scene, &far, &st).is_err());
}

/// Item 7: `look_at` accepts cameras far from the origin (no absolute tolerance) and tiny ones.
#[test]
fn look_at_has_no_absolute_tolerance() {
    use nimbus::camera::{Camera, Projection};
    let p = Projection::Perspective { fov_x_deg: 40.0 };
    for (eye, target) in [
        (DVec3::new(1e15, 0.0, 100.0), DVec3::new(1e15, 0.0, 0.0)),
        (DVec3::new(0.0, 0.0, 1e-13), DVec3::ZERO),
        (DVec3::splat(1e9), DVec3::splat(1e9) - DVec3::new(0.0, 0.0, 1e-3)),
    ] {
        let c = Camera::look_at(eye, target, DVec3::Y, p, 1.0, 1e-20, 1e300).unwrap_or_else(|e| panic!("{eye} → {target}: {e}"));
        assert!((c.ws_view_dir() - (target - eye).normalize()).length() < 1e-6);
    }
    assert!(Camera::look_at(DVec3::ONE, DVec3::ONE, DVec3::Y, p, 1.0, 0.1, 10.0).is_err());
}

/// Item 5 (and 7's progress line): the default near plane follows the scene, so volumes of tiny
/// voxels render like ordinary ones, and the step is printed in significant digits.
#[test]
fn tiny_and_huge_scenes_render_alike() {
    let dir = tempfile::tempdir().unwrap();
    let mut alphas = Vec::new();
    // 2e-5 is near the smallest voxel OpenVDB can write (its scale maps need a determinant above
    // 3e-15); the old default near plane of 0.001 clipped this whole volume.
    for (voxel, origin) in [(0.1, 0.0), (2e-5, 0.0), (1e4, 0.0), (0.1, 1e9)] {
        let f = box_file(dir.path(), voxel, DVec3::splat(origin), 1.0);
        let out = dir.path().join(format!("v{voxel}_{origin}.exr"));
        let o = nimbus(&["render", f.to_str().unwrap(), "-o", out.to_str().unwrap(), "--res", "8x8"]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "voxel {voxel} at {origin}: {err}");
        assert!(!err.contains("step 0.0000"), "{err}");
        alphas.push(mean_alpha(&out));
    }
    for a in &alphas {
        assert!(*a > 0.05 && (a - alphas[0]).abs() < 1e-3 * alphas[0].max(1e-3) + 1e-4, "{alphas:?}");
    }
}

/// Unbounded work: refused before rendering with the flag to change and a value that works;
/// `--no-limits` lifts the refusal.
#[test]
fn unbounded_work_is_refused_with_a_value_that_works() {
    let dir = tempfile::tempdir().unwrap();
    let f = box_file(dir.path(), 0.1, DVec3::ZERO, 1.0);
    let out = dir.path().join("x.exr");
    let (fs, os) = (f.to_str().unwrap(), out.to_str().unwrap());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let too_many = (8 * cores + 1).to_string();
    for (args, needle) in [
        (vec!["--samples", "65535"], "--samples"),
        (vec!["--samples", "65536"], "65535"),
        (vec!["--step-voxels", "1e-6"], "--step"),
        (vec!["--shadow-step-voxels", "1e-7"], "--shadow-step"),
        (vec!["--threads", "100000"], "--threads"),
        (vec!["--threads", &too_many], "use at most"),
        (vec!["--res", "1000000x1000000", "--step-voxels", "1000", "--shadow-step-voxels", "1000"], "bytes"),
    ] {
        let mut a = vec!["render", fs, "-o", os];
        a.extend(&args);
        let o = nimbus(&a);
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert!(e.contains(needle), "{args:?}: {e}");
        assert!(!out.exists());
    }
    let o = nimbus(&["render", fs, "-o", os, "--res", "4x4", "--threads", &too_many, "--no-limits"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// Threads: one and two threads give the same bytes (the image never depends on them).
#[test]
fn one_and_two_threads_are_byte_identical() {
    let dir = tempfile::tempdir().unwrap();
    let f = box_file(dir.path(), 0.1, DVec3::ZERO, 1.0);
    let mut files = Vec::new();
    for t in ["1", "2"] {
        let out = dir.path().join(format!("t{t}.exr"));
        let o = nimbus(&["render", f.to_str().unwrap(), "-o", out.to_str().unwrap(), "--res", "24x16", "--threads", t, "--samples", "2"]);
        assert!(o.status.success());
        files.push(std::fs::read(out).unwrap());
    }
    assert_eq!(files[0], files[1]);
}

/// Writes the inputs docs/STABILITY.md compares against `vdb_render` into `$NIMBUS_STABILITY_DIR`
/// (run by hand: `cargo test --release --test stability -- --ignored write_comparison_inputs`).
#[test]
#[ignore]
fn write_comparison_inputs() {
    use nimbus::grid::{Grid, GridClass};
    use nimbus::mapping::{Mapping, MatrixMapping};
    let dir = std::path::PathBuf::from(std::env::var("NIMBUS_STABILITY_DIR").unwrap_or("/tmp/nimbus-stability".into()));
    std::fs::create_dir_all(&dir).unwrap();
    for (name, v) in [("inf", f32::INFINITY), ("nan", f32::NAN)] {
        let b = Box3i::from_res(IVec3::splat(16));
        let mut f = const_field(IVec3::splat(16), 1.0);
        f.fill_box(Box3i::new(IVec3::splat(6), IVec3::splat(9)), v, true);
        f.set_mapping(Mapping::Matrix(MatrixMapping::uniform(0.1, DVec3::ZERO, b)));
        nimbus::vdb::write_file(&dir.join(format!("{name}.vdb")), &[Grid::float("density", GridClass::FogVolume, f)], Default::default()).unwrap();
    }
    box_file(&dir, 2e-5, DVec3::ZERO, 1.0);
    box_file(&dir, 0.1, DVec3::ZERO, 1.0);
}

/// Item 6: reads near the edges of the data window follow OpenVDB's `tools::BoxSampler`: voxels
/// outside the window read the background (no clamped plateau), inactive voxels read their stored
/// value. One 8³ leaf with values at a corner, an edge, a face and an inactive voxel inside,
/// sampled at random points over the leaf and a voxel and a half around it, and at its corners.
#[test]
fn samples_at_leaf_edges_and_corners_match_openvdb_box_sampler() {
    use nimbus::field::Interpolation;
    use nimbus::grid::{Grid, GridClass};
    let b = Box3i::from_res(IVec3::splat(8));
    let mut f = SparseField::new(b, b, 0.0f32);
    for (ijk, v) in [(IVec3::splat(7), 1.0), (IVec3::new(0, 3, 5), 0.5), (IVec3::new(7, 0, 4), 2.0), (IVec3::new(0, 0, 0), 0.75)] {
        f.set_value_only(ijk, v);
        f.set_active(ijk, true);
    }
    f.set_value_only(IVec3::new(3, 3, 3), 0.25);
    f.set_mapping(nimbus::mapping::Mapping::Matrix(nimbus::mapping::MatrixMapping::uniform(1.0, DVec3::ZERO, b)));
    let grid = Grid::float("density", GridClass::FogVolume, f.clone());
    let vdb = nimbus::vdb::VdbGrid::from_raw(&nimbus::vdb::grid_to_raw(&grid).unwrap()).unwrap();
    let mat = Material { absorption: DVec3::ONE, scattering: DVec3::ZERO, ..Material::default() };
    let vol = VoxelVolume::with_voxel_size(f, 1.0, DVec3::ZERO, mat).unwrap().with_interpolation(Interpolation::Trilinear);
    let mut s = vol.sampler();
    // OpenVDB index space has voxel centres at integers; nimbus voxel space at i + 0.5, and here
    // world = voxel space.
    let mut rng = 0x1234_5678u64;
    let mut next = || {
        rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (rng >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut index: Vec<DVec3> = (0..4000).map(|_| DVec3::new(next(), next(), next()) * 11.0 - 1.5).collect();
    for c in 0..8 {
        let corner = DVec3::new((c & 1) as f64, ((c >> 1) & 1) as f64, ((c >> 2) & 1) as f64) * 7.0;
        for d in [-0.75, -0.5, -0.25, 0.0, 0.25, 0.5, 0.75] {
            index.push(corner + (corner - 3.5).signum() * d);
        }
    }
    let want = vdb.sample_box(&index).unwrap();
    let mut worst = 0.0f64;
    let mut edge_nonzero = 0;
    for (p, w) in index.iter().zip(&want) {
        let got = s.sample(*p + 0.5, 0.0).density;
        worst = worst.max((got - *w as f64).abs());
        if p.max_element() > 7.0 && *w > 0.0 {
            edge_nonzero += 1;
        }
    }
    eprintln!("max |nimbus − BoxSampler| {worst:.2e} over {} points ({edge_nonzero} beyond the last voxel centres)", index.len());
    assert!(worst < 1e-6, "nimbus and OpenVDB sample the grid differently: {worst}");
    assert!(edge_nonzero > 20, "the points must probe the ramp beyond the window's last voxel centres");
    // The corner voxel's value falls to half at the window's face and to 0 half a voxel beyond.
    let at = |vs: DVec3, s: &mut Box<dyn MediumSampler + '_>| s.sample(vs, 0.0).density;
    assert!((at(DVec3::splat(7.5), &mut s) - 1.0).abs() < 1e-12);
    assert!((at(DVec3::new(8.0, 7.5, 7.5), &mut s) - 0.5).abs() < 1e-12);
    assert_eq!(at(DVec3::new(8.5, 7.5, 7.5), &mut s), 0.0);
}

// ---------------------------------------------------------------------------------------------
// Extremes the table lists: HG g near ±1, a light inside a volume, one-voxel grids, level-set
// bands of 1 and 100 voxels.

/// `∫ f(x) dx` over `[a, b]` by composite Simpson with `n` (even) intervals.
fn simpson(f: impl Fn(f64) -> f64, a: f64, b: f64, n: usize) -> f64 {
    let h = (b - a) / n as f64;
    let mut s = f(a) + f(b);
    for i in 1..n {
        s += f(a + i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    s * h / 3.0
}

/// Henyey–Greenstein at g = ±0.999 and ±0.99: normalised and of mean cosine g (integrated in
/// w = ln(1 + g² − 2gμ), where the peak is smooth), and a lit slab seen along the light (forward
/// peak) and against it (backward peak) renders its closed form.
#[test]
fn henyey_greenstein_near_plus_minus_one_is_normalised_and_renders_its_closed_form() {
    for g in [0.999, -0.999, 0.99, -0.99] {
        let p = PhaseFunction::henyey_greenstein(g).unwrap();
        let mu = |w: f64| (1.0 + g * g - w.exp()) / (2.0 * g);
        // dμ = −e^w/(2g) dw; integrate over μ from −1 to 1.
        let (w0, w1) = ((1.0 + g * g + 2.0 * g).ln(), (1.0 + g * g - 2.0 * g).ln());
        let jac = |w: f64| w.exp() / (2.0 * g).abs();
        let norm = simpson(|w| 2.0 * std::f64::consts::PI * p.eval(mu(w)) * jac(w), w0.min(w1), w0.max(w1), 20_000);
        let mean = simpson(|w| 2.0 * std::f64::consts::PI * p.eval(mu(w)) * mu(w) * jac(w), w0.min(w1), w0.max(w1), 20_000);
        assert!((norm - 1.0).abs() < 1e-6, "g {g}: ∫p = {norm}");
        assert!((mean - g).abs() < 1e-6, "g {g}: mean cosine {mean}");
    }
    // Slab 0 ≤ y ≤ 1, σt = 0.8 (σs = 0.64), lit from straight above with irradiance 1.
    let st = 0.8;
    let make = |g: f64| {
        let mat = Material { absorption: DVec3::splat(0.2 * st), scattering: DVec3::splat(0.8 * st), phase: PhaseFunction::henyey_greenstein(g).unwrap(), ..Material::default() };
        let vol = VoxelVolume::with_voxel_size(const_field(IVec3::new(32, 8, 32), 1.0), 0.125, DVec3::ZERO, mat).unwrap().with_interpolation(nimbus::field::Interpolation::Nearest);
        Scene::new().with_medium(vol).with_light(Light::distant(DVec3::Y, DVec3::ONE).unwrap())
    };
    let s = RenderSettings { step: 0.01, shadow_step: 0.01, min_transmittance: 1e-9, ..RenderSettings::default() };
    // Seen from below looking up (scattering straight on, cos θ = 1): every depth is seen through
    // the whole slab, L = σs p(1) H e^{−σt H}.
    let fwd = make(0.999);
    let r = Integrator::new(&fwd, &s).unwrap().tracer().trace(&Ray::new(DVec3::new(2.0, -2.0, 2.0), DVec3::Y), 0.3, 1);
    let want = 0.8 * st * PhaseFunction::henyey_greenstein(0.999).unwrap().eval(1.0) * (-st).exp();
    assert!(r.radiance.is_finite() && ((r.radiance.x - want) / want).abs() < 1e-3, "forward: {} vs {want}", r.radiance.x);
    // Seen from above (cos θ = −1): the thick_slab closed form with p(−1).
    let back = make(-0.999);
    let r = Integrator::new(&back, &s).unwrap().tracer().trace(&Ray::new(DVec3::new(2.0, 3.0, 2.0), DVec3::NEG_Y), 0.3, 1);
    let want = 0.8 * st * PhaseFunction::henyey_greenstein(-0.999).unwrap().eval(-1.0) * -(-2.0 * st).exp_m1() / (2.0 * st);
    assert!(((r.radiance.x - want) / want).abs() < 1e-3, "backward: {} vs {want}", r.radiance.x);
}

/// A point light inside a homogeneous box: a ray passing 0.3 from the light matches the quadrature
/// of `σs p I e^{−σt r}/r² · e^{−σt (exit distance)}`; a ray through the light itself (where the
/// integral diverges as 1/r²) stays finite.
#[test]
fn a_light_inside_a_volume_matches_quadrature_and_stays_finite_through_it() {
    let (sa, ss) = (0.5, 0.5);
    let st = sa + ss;
    let mat = Material { absorption: DVec3::splat(sa), scattering: DVec3::splat(ss), ..Material::default() };
    let vol = VoxelVolume::with_voxel_size(const_field(IVec3::splat(16), 1.0), 0.1, DVec3::ZERO, mat).unwrap().with_interpolation(nimbus::field::Interpolation::Nearest);
    let light = DVec3::splat(0.8);
    let scene = Scene::new().with_medium(vol).with_light(Light::point(light, DVec3::ONE).unwrap());
    let s = RenderSettings { step: 0.002, shadow_step: 0.002, min_transmittance: 1e-9, ..RenderSettings::default() };
    let integ = Integrator::new(&scene, &s).unwrap();
    let b = 0.3;
    let p = PhaseFunction::Isotropic.eval(0.0);
    // The ray runs down −Z at x = 0.8 + b, y = 0.8 from z = 5: at box depth z it has crossed
    // (1.6 − z) of the box; the light is at r = √(b² + (z − 0.8)²), wholly inside the box.
    let want = simpson(|z| {
        let r2 = b * b + (z - 0.8) * (z - 0.8);
        ss * p * (-st * r2.sqrt()).exp() / r2 * (-st * (1.6 - z)).exp()
    }, 0.0, 1.6, 20_000);
    let r = integ.tracer().trace(&Ray::new(DVec3::new(0.8 + b, 0.8, 5.0), DVec3::NEG_Z), 0.4, 1);
    assert!(((r.radiance.x - want) / want).abs() < 5e-3, "{} vs {want}", r.radiance.x);
    let through = integ.tracer().trace(&Ray::new(DVec3::new(0.8, 0.8, 5.0), DVec3::NEG_Z), 0.4, 1);
    assert!(through.radiance.is_finite() && through.radiance.x > want, "through the light: {}", through.radiance);
    assert!((through.transmittance.x - (-st * 1.6f64).exp()).abs() < 1e-9);
}

/// A grid of one voxel: with trilinear reads (OpenVDB's BoxSampler) it is a tent reaching the
/// neighbouring voxel centres, whose integral along an axis through its centre is one voxel, so
/// T = exp(−σ h) as for the nearest-read cube; off-axis the tent is lower.
#[test]
fn a_one_voxel_grid_is_a_tent_of_one_voxel_s_optical_depth() {
    use nimbus::field::Interpolation;
    let (h, sigma) = (0.1, 4.0);
    let b = Box3i::from_res(IVec3::ONE);
    for interp in [Interpolation::Trilinear, Interpolation::Nearest] {
        let vol = VoxelVolume::with_voxel_size(const_field(IVec3::ONE, 1.0), h, DVec3::ZERO, Material { absorption: DVec3::splat(sigma), scattering: DVec3::ZERO, ..Material::default() })
            .unwrap()
            .with_interpolation(interp);
        assert_eq!(b.volume(), 1);
        let scene = Scene::new().with_medium(vol);
        let s = RenderSettings { step: h / 200.0, ..RenderSettings::default() };
        let integ = Integrator::new(&scene, &s).unwrap();
        let r = integ.tracer().trace(&Ray::new(DVec3::new(0.05, 0.05, 1.0), DVec3::NEG_Z), 0.5, 0);
        let want = (-sigma * h).exp();
        assert!((r.transmittance.x - want).abs() < 1e-5, "{interp:?}: T {} vs {want}", r.transmittance.x);
        // A quarter voxel off the centre in x: the tent's cross-section is (1 − 0.25) there.
        let r = integ.tracer().trace(&Ray::new(DVec3::new(0.075, 0.05, 1.0), DVec3::NEG_Z), 0.5, 0);
        let want = if interp == Interpolation::Nearest { (-sigma * h).exp() } else { (-sigma * h * 0.75).exp() };
        assert!((r.transmittance.x - want).abs() < 1e-5, "{interp:?} off-centre: T {} vs {want}", r.transmittance.x);
    }
}

/// Level sets with bands of 1 and of 100 voxels each side are the same sphere to the renderer:
/// hits within 0.06 voxel of the analytic sphere (measured: 0.019–0.024 voxel for both bands, the
/// trilinear interpolant's own error on a sphere of 10 voxels, and 0.049 voxel for the 1-voxel band
/// at a grazing 0.95 offset, where the saturated band corners pull the crossing), and the two bands
/// agree within 0.01 voxel away from grazing.
#[test]
fn level_set_bands_of_1_and_100_voxels_give_the_same_surface() {
    use nimbus::levelset::{LevelSetGrid, sphere_level_set};
    let (h, radius) = (0.1, 1.0);
    let centre = DVec3::new(0.03, -0.02, 0.01);
    let offsets = [0.0, 0.3, 0.7, 0.95];
    let mut hits = Vec::new();
    for band in [1.0, 100.0] {
        let ls = sphere_level_set(LevelSetGrid::openvdb(h), centre, radius, band, band).unwrap();
        let m = ls.field.mapping().voxel_to_world_matrix().unwrap();
        let surf = LevelSetSurface::new(ls.field, m, 0.0, SurfaceShader::Matte { color: DVec3::ONE }).unwrap();
        let mut s = surf.sampler();
        let mut ts = Vec::new();
        for off in offsets {
            let o = centre + DVec3::new(off, 0.0, 5.0);
            let hit = s.intersect(&Ray::new(o, DVec3::NEG_Z)).unwrap_or_else(|| panic!("band {band}: no hit at offset {off}"));
            let want = 5.0 - (radius * radius - off * off).sqrt();
            eprintln!("band {band}, offset {off}: |t − analytic| = {:.4} voxel", (hit.t - want).abs() / h);
            assert!((hit.t - want).abs() < 0.06 * h, "band {band}, offset {off}: t {} vs {want}", hit.t);
            ts.push(hit.t);
        }
        assert!(s.intersect(&Ray::new(centre + DVec3::new(1.05, 0.0, 5.0), DVec3::NEG_Z)).is_none(), "band {band}: a miss");
        hits.push(ts);
    }
    for k in 0..3 {
        assert!((hits[0][k] - hits[1][k]).abs() < 0.01 * h, "offset {}: bands 1 and 100 differ by {}", offsets[k], (hits[0][k] - hits[1][k]).abs());
    }
}

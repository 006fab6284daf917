//! Precomputed lighting (nimbus::render::lighting): voxelized lighting and deep shadow maps converge
//! to brute-force shadow rays; compression and lookups meet their tolerances.

#[path = "common/rng.rs"]
mod rng;

use glam::{DVec3, IVec3};
use nimbus::field::SparseField;
use nimbus::geom::{Box3i, disc_to_cont3};
use nimbus::render::lighting::{DeepShadowMap, VoxelLighting, dsm};
use nimbus::render::*;
use nimbus::scene::{LightingKind, Loader, RenderJob, ScenePatch, SceneSpec};
use rng::Lcg;
use std::sync::OnceLock;

/// Voxels per axis of the test volume (voxel edge 2/N world units, box [0, 2]³).
const N: i32 = 32;

/// Two overlapping blobs modulated by a smooth ripple: heterogeneous, with empty blocks around.
fn blob_field(n: i32) -> SparseField<f32> {
    let b = Box3i::from_res(IVec3::splat(n));
    let mut f = SparseField::new(b, b, 0.0);
    f.par_fill(b, |ijk| {
        let p = disc_to_cont3(ijk) / n as f64;
        let blob = |c: DVec3, r: f64| (1.0 - ((p - c).length() / r).powi(2)).max(0.0);
        let ripple = 0.7 + 0.3 * (17.0 * p.x).sin() * (13.0 * p.y).cos() * (11.0 * p.z).sin();
        let d = (blob(DVec3::new(0.4, 0.45, 0.5), 0.3) + 0.8 * blob(DVec3::new(0.68, 0.62, 0.45), 0.2)) * ripple;
        (d > 0.0).then_some(d as f32)
    });
    f
}

fn test_scene() -> Scene {
    let mat = Material {
        absorption: DVec3::new(0.5, 0.8, 1.2),
        scattering: DVec3::splat(5.0),
        ..Material::default()
    };
    let vol = VoxelVolume::with_voxel_size(blob_field(N), 2.0 / N as f64, DVec3::ZERO, mat).unwrap();
    Scene::new()
        .with_medium(vol)
        .with_light(Light::distant(DVec3::new(0.5, 0.8, 0.4), DVec3::splat(2.0)).unwrap())
        .with_light(Light::point(DVec3::new(3.2, 2.6, 2.4), DVec3::splat(12.0)).unwrap())
}

fn test_settings() -> RenderSettings {
    RenderSettings {
        width: 32,
        height: 32,
        samples_per_axis: 1,
        step: 1.0 / 32.0,
        shadow_step: 1.0 / 32.0,
        min_transmittance: 1e-4,
        ..RenderSettings::default()
    }
}

fn camera() -> nimbus::camera::Camera {
    nimbus::camera::Camera::orthographic(DVec3::new(1.0, 1.0, 5.0), DVec3::NEG_Z, DVec3::Y, 2.0, 2.0).unwrap()
}

/// Brute-force image of the test scene (computed once per test binary) and its mean RGB.
fn reference() -> &'static (Image, f64) {
    static R: OnceLock<(Image, f64)> = OnceLock::new();
    R.get_or_init(|| {
        let img = render(&test_scene(), &camera(), &test_settings()).unwrap();
        let mean = img.pixels.iter().map(|p| (p[0] + p[1] + p[2]) as f64).sum::<f64>() / (3 * img.pixels.len()) as f64;
        (img, mean)
    })
}

/// RMSE over pixels and RGB channels (the metric `nimbus tradeoff` reports).
fn rmse(a: &Image, b: &Image) -> f64 {
    nimbus::tradeoff::metrics::image_error(a, b).expect("same image size").rmse
}

/// Render the test scene with `strategy` for both lights; RMSE vs brute force and total bytes.
fn with_strategy(strategy: LightingStrategy) -> (f64, usize) {
    let mut scene = test_scene();
    scene.set_lighting(0, strategy);
    scene.set_lighting(1, strategy);
    let (img, stats) = render_with_stats(&scene, &camera(), &test_settings(), &|_, _| {}).unwrap();
    assert_eq!(stats.lighting.len(), 2);
    assert!(stats.lighting.iter().all(|s| s.bytes > 0 && s.build_seconds >= 0.0));
    (rmse(&img, &reference().0), stats.lighting.iter().map(|s| s.bytes).sum())
}

#[test]
fn reference_scene_is_lit_and_shadowed() {
    // Guard for the convergence tests: the scene has real shadows (one-piece shadow rays change the
    // image by far more than the thresholds below).
    let (img, mean) = reference();
    assert!(*mean > 0.02, "mean {mean}");
    let crude = {
        let mat = Material { absorption: DVec3::new(0.5, 0.8, 1.2), scattering: DVec3::splat(5.0), ..Material::default() };
        let vol = VoxelVolume::with_voxel_size(blob_field(N), 2.0 / N as f64, DVec3::ZERO, mat).unwrap();
        let s = Scene::new()
            .with_medium(vol)
            .with_light(Light::distant(DVec3::new(0.5, 0.8, 0.4), DVec3::splat(2.0)).unwrap())
            .with_light(Light::point(DVec3::new(3.2, 2.6, 2.4), DVec3::splat(12.0)).unwrap());
        let st = RenderSettings { shadow_step: 100.0, ..test_settings() };
        render(&s, &camera(), &st).unwrap()
    };
    let d = rmse(img, &crude);
    println!("mean {mean:.4}, brute vs one-piece shadow rays RMSE {d:.4}");
    assert!(d > 0.01, "{d}");
}

#[test]
fn explicit_brute_force_is_bit_identical() {
    let mut scene = test_scene();
    scene.set_lighting(1, LightingStrategy::BruteForce);
    let (img, stats) = render_with_stats(&scene, &camera(), &test_settings(), &|_, _| {}).unwrap();
    assert!(stats.lighting.is_empty());
    assert_eq!(img, reference().0);
}

#[test]
fn voxelized_converges_to_brute_force() {
    let mean = reference().1;
    let mut errs = Vec::new();
    for scale in [4.0, 2.0, 1.0, 0.5] {
        let (e, bytes) = with_strategy(LightingStrategy::Voxelized { scale });
        println!("voxel scale {scale}: RMSE {e:.3e} ({:.2}% of mean), {bytes} bytes", 100.0 * e / mean);
        errs.push(e);
    }
    for w in errs.windows(2) {
        assert!(w[1] < w[0], "{errs:?}");
    }
    assert!(errs[3] < 0.01 * mean, "{errs:?} mean {mean}");
}

#[test]
fn deep_shadow_map_converges_to_brute_force() {
    let mean = reference().1;
    let mut errs = Vec::new();
    for resolution in [16, 32, 64, 128] {
        let (e, bytes) = with_strategy(LightingStrategy::DeepShadowMap { resolution, tolerance: 5e-4 });
        println!("dsm {resolution}: RMSE {e:.3e} ({:.2}% of mean), {bytes} bytes", 100.0 * e / mean);
        errs.push(e);
    }
    for w in errs.windows(2) {
        assert!(w[1] < w[0], "{errs:?}");
    }
    assert!(errs[3] < 0.01 * mean, "{errs:?} mean {mean}");
}

#[test]
fn dsm_tolerance_trades_bytes_for_error() {
    let mut prev: Option<(f64, usize)> = None;
    for tolerance in [0.05, 0.01, 0.001] {
        let (e, bytes) = with_strategy(LightingStrategy::DeepShadowMap { resolution: 64, tolerance });
        println!("dsm 64 tol {tolerance}: RMSE {e:.3e}, {bytes} bytes");
        if let Some((pe, pb)) = prev {
            assert!(e < pe, "tol {tolerance}: error {e} not below {pe}");
            assert!(bytes > pb, "tol {tolerance}: {bytes} bytes not above {pb}");
        }
        prev = Some((e, bytes));
    }
}

#[test]
fn compression_stays_within_tolerance() {
    // Transmittance records of a random heterogeneous ray: products of exponentials over random
    // steps with random coefficients (zero in places), per channel.
    let mut rng = Lcg(7);
    let mut samples = vec![(0.0, DVec3::ONE)];
    let (mut z, mut t) = (0.0, DVec3::ONE);
    for _ in 0..2000 {
        let h = 0.001 + 0.02 * rng.next_f64();
        let s = if rng.next_f64() < 0.3 { DVec3::ZERO } else { DVec3::new(rng.next_f64(), 2.0 * rng.next_f64(), 3.0 * rng.next_f64()) };
        z += h;
        t *= (-s * h).exp();
        samples.push((z, t));
    }
    for tol in [0.1, 0.01, 0.001, 0.0] {
        let v = dsm::compress(&samples, tol);
        assert_eq!(v[0], samples[0]);
        assert_eq!(*v.last().unwrap(), *samples.last().unwrap());
        let worst = samples.iter().map(|&(z, t)| (dsm::eval(&v, z) - t).abs().max_element()).fold(0.0, f64::max);
        println!("tol {tol}: {} of {} vertices kept, worst error {worst:.2e}", v.len(), samples.len());
        assert!(worst <= tol + 1e-12, "tol {tol}: worst {worst}");
        if tol >= 0.01 {
            assert!(v.len() * 10 < samples.len(), "tol {tol}: {} vertices", v.len());
        }
    }
    assert_eq!(dsm::eval(&samples, -1.0), DVec3::ONE);
    assert_eq!(dsm::eval(&samples, 1e9), samples.last().unwrap().1);
}

#[test]
fn dsm_pixels_are_within_tolerance_of_their_records() {
    let scene = test_scene();
    let st = test_settings();
    for (light, tol) in [(0, 0.01), (1, 0.002)] {
        let map = DeepShadowMap::build(&scene, &st, light, 24, tol).unwrap();
        let (mut worst, mut records, mut nonempty) = (0.0f64, 0usize, 0usize);
        for py in 0..24 {
            for px in 0..24 {
                let f = map.pixel_function(0, px, py);
                let s = map.pixel_samples(&scene, &st, 0, px, py);
                if f.is_empty() {
                    assert!(s.iter().all(|r| r.1 == DVec3::ONE));
                    continue;
                }
                nonempty += 1;
                records += s.len();
                for &(z, t) in &s {
                    worst = worst.max((dsm::eval(&f, z) - t).abs().max_element());
                }
            }
        }
        println!(
            "light {light} ({}): {nonempty} pixels with density, {records} records -> {} vertices, worst {worst:.2e} (tol {tol})",
            map.projection_name(),
            map.vertex_count()
        );
        assert!(nonempty > 50);
        assert!(map.vertex_count() * 2 < records);
        assert!(worst <= tol, "worst {worst} tol {tol}");
    }
}

/// A 16×16×8 box of voxels of 0.1 (world [0,1.6]×[0,1.6]×[0,0.8]) of constant density 1, absorbing,
/// read with nearest interpolation so that its faces are sharp (trilinear reads fall to the
/// background over the voxel straddling each face, as OpenVDB's `BoxSampler` does).
fn slab(sigma: DVec3) -> Scene {
    let b = Box3i::from_res(IVec3::new(16, 16, 8));
    let mut f = SparseField::new(b, b, 0.0);
    f.fill_box(b, 1.0, true);
    let mat = Material { absorption: sigma, scattering: DVec3::ZERO, ..Material::default() };
    Scene::new().with_medium(VoxelVolume::with_voxel_size(f, 0.1, DVec3::ZERO, mat).unwrap().with_interpolation(nimbus::field::Interpolation::Nearest))
}

#[test]
fn dsm_reproduces_homogeneous_slab_exponential() {
    let sigma = DVec3::new(0.8, 1.6, 3.2);
    let st = RenderSettings { shadow_step: 0.05, min_transmittance: 1e-6, ..test_settings() };
    let mut rng = Lcg(11);
    let tol = 0.002;
    // Distant light straight above (ortho map), a point light above (one frustum) and a point light
    // inside the slab (cube map): T = exp(−σ · path length inside the slab).
    let above = DVec3::new(0.8, 0.8, 3.0);
    let inside = DVec3::new(0.8, 0.8, 0.4);
    let cases = [
        (Light::distant(DVec3::Z, DVec3::ONE).unwrap(), 64, "ortho"),
        (Light::point(above, DVec3::ONE).unwrap(), 256, "persp"),
        (Light::point(inside, DVec3::ONE).unwrap(), 128, "cube"),
    ];
    for (light, res, kind) in cases {
        let scene = slab(sigma).with_light(light);
        let map = DeepShadowMap::build(&scene, &st, 0, res, tol).unwrap();
        assert_eq!(map.projection_name(), kind);
        let mut worst = 0.0f64;
        for _ in 0..400 {
            let (p, len) = match kind {
                "ortho" => {
                    let p = DVec3::new(0.1 + 1.4 * rng.next_f64(), 0.1 + 1.4 * rng.next_f64(), 0.8 * rng.next_f64());
                    (p, 0.8 - p.z)
                }
                "persp" => {
                    // Points whose line to the light leaves through the top face.
                    let p = DVec3::new(0.4 + 0.8 * rng.next_f64(), 0.4 + 0.8 * rng.next_f64(), 0.8 * rng.next_f64());
                    let d = above - p;
                    (p, (0.8 - p.z) * d.length() / d.z)
                }
                _ => {
                    // Points within 0.35 of the light: the whole path lies inside the slab.
                    let dir = DVec3::new(rng.next_f64() - 0.5, rng.next_f64() - 0.5, rng.next_f64() - 0.5).normalize();
                    let r = 0.02 + 0.33 * rng.next_f64();
                    (inside + dir * r, r)
                }
            };
            let want = (-sigma * len).exp();
            worst = worst.max((map.transmittance(p) - want).abs().max_element());
        }
        println!("{kind} {res}²: worst |T − exp| {worst:.2e} (tol {tol}), {} bytes", map.bytes());
        assert!(worst <= tol, "{kind}: worst {worst}");
    }
}

#[test]
fn voxelized_buffer_allocates_only_near_density() {
    // Two small blobs in opposite corners of a 128³ window (voxel 1/64).
    let n = 128;
    let b = Box3i::from_res(IVec3::splat(n));
    let mut f = SparseField::new(b, b, 0.0f32);
    let centres = [DVec3::splat(12.0), DVec3::splat(110.0)];
    f.par_fill(b, |ijk| {
        let p = disc_to_cont3(ijk);
        let d = centres.iter().map(|c| (1.0 - (p - *c).length() / 7.0).max(0.0)).sum::<f64>();
        (d > 0.0).then_some(d as f32)
    });
    let density_blocks: Vec<IVec3> = f.blocks().map(|(bc, _)| bc).collect();
    let vol = VoxelVolume::with_voxel_size(f, 1.0 / 64.0, DVec3::ZERO, Material::default()).unwrap();
    let scene = Scene::new().with_medium(vol).with_light(Light::distant(DVec3::new(0.3, 0.9, 0.2), DVec3::ONE).unwrap());
    let st = RenderSettings { shadow_step: 1.0 / 32.0, ..test_settings() };
    let integ = Integrator::new(&scene, &st).unwrap();
    let window_blocks = (n / 8).pow(3) as usize;
    for scale in [1.0, 2.0, 0.5] {
        let vl = VoxelLighting::build(&integ, 0, scale).unwrap();
        let buf = vl.buffer(0).unwrap();
        let allocated = buf.block_counts().0 + buf.block_counts().1;
        let w2b = vl.buffer_to_world(0).unwrap().inverse();
        // Every trilinear stencil at a point with density lands in allocated blocks.
        let mut rng = Lcg(3);
        let mut checked = 0;
        for _ in 0..4000 {
            let c = centres[rng.range(0, 1) as usize];
            let vs = c + DVec3::new(rng.next_f64() - 0.5, rng.next_f64() - 0.5, rng.next_f64() - 0.5) * 16.0;
            let ws = vs / 64.0;
            if scene.media[0].density(ws) <= 0.0 {
                continue;
            }
            checked += 1;
            let q = w2b.transform_point3(ws);
            let i0 = (q - 0.5).floor().as_ivec3();
            for k in 0..8 {
                let ijk = i0 + IVec3::new(k & 1, (k >> 1) & 1, k >> 2);
                assert!(buf.block(ijk >> 3).is_some(), "scale {scale}: voxel {ijk} of the stencil at {ws} unallocated");
            }
        }
        // At most the density blocks dilated by one block (in buffer blocks), far below the window.
        let bound = (density_blocks.len() as f64 * (3.0f64).powi(3) / scale.powi(3)).ceil() as usize + 27;
        println!(
            "scale {scale}: {allocated} buffer blocks (density {} blocks, window {window_blocks}), {checked} stencils checked, {} bytes",
            density_blocks.len(),
            vl.bytes()
        );
        assert!(checked > 500);
        assert!(allocated <= bound, "scale {scale}: {allocated} > {bound}");
        if scale == 1.0 {
            assert!(allocated >= density_blocks.len());
            assert!(allocated * 20 < window_blocks, "{allocated}");
        }
    }
}

#[test]
fn bad_strategies_are_rejected() {
    let st = test_settings();
    for s in [
        LightingStrategy::Voxelized { scale: 0.0 },
        LightingStrategy::Voxelized { scale: f64::NAN },
        LightingStrategy::DeepShadowMap { resolution: 0, tolerance: 0.01 },
        LightingStrategy::DeepShadowMap { resolution: 64, tolerance: -0.1 },
        LightingStrategy::DeepShadowMap { resolution: 64, tolerance: 1.0 },
    ] {
        let mut scene = test_scene();
        scene.set_lighting(0, s);
        let e = render(&scene, &camera(), &st).unwrap_err();
        assert!(matches!(e, RenderError::InvalidParameter { .. }), "{s:?}: {e}");
    }
    let mut scene = test_scene();
    scene.lighting = vec![LightingStrategy::BruteForce; 3];
    assert!(render(&scene, &camera(), &st).is_err());
}

/// A scene file around the bundled bunny fog with two lights, written into `dir`.
fn bunny_scene(dir: &std::path::Path, render: &str, light1: &str) -> std::path::PathBuf {
    let vdb = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/bunny_fog.vdb");
    let text = format!(
        "[[light]]\ntype = \"distant\"\ndirection = [0.3, 0.6, 0.5]\n{light1}\n\
         [[light]]\ntype = \"point\"\nposition = [0.0, 12.0, 8.0]\ncolor = [200.0, 200.0, 200.0]\n\
         [[volume]]\nfile = {vdb:?}\n\
         [render]\nres = [40, 20]\n{render}\n"
    );
    let p = dir.join("scene.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// The lighting strategies of scene `path` with the command-line patch `patch` applied.
fn job_strategies((path, patch): &(std::path::PathBuf, ScenePatch)) -> Result<Vec<LightingStrategy>, String> {
    let mut spec = SceneSpec::from_input(path, None).map_err(|e| e.to_string())?;
    patch.apply(&mut spec).map_err(|e| e.to_string())?;
    let job = RenderJob::new(spec, "unused.exr");
    nimbus::scene::prepare(&job.spec, &mut Loader::new(), &nimbus::progress::Silent)
        .map(|p| p.scene.lighting)
        .map_err(|e| e.to_string())
}

#[test]
fn scene_and_cli_lighting_keys() {
    let dir = tempfile::tempdir().unwrap();
    let args = |p: std::path::PathBuf| (p, ScenePatch::default());
    // [render] sets the default; a light's own keys win; lighting_res carries over only to lights
    // using the [render] strategy.
    let p = bunny_scene(dir.path(), "lighting = \"dsm\"\nlighting_res = 64\ndsm_tolerance = 0.01", "lighting = \"voxel\"");
    assert_eq!(
        job_strategies(&args(p.clone())).unwrap(),
        vec![
            LightingStrategy::Voxelized { scale: 1.0 },
            LightingStrategy::DeepShadowMap { resolution: 64, tolerance: 0.01 }
        ]
    );
    let p2 = bunny_scene(dir.path(), "", "lighting = \"voxel\"\nlighting_res = 2.5");
    assert_eq!(
        job_strategies(&args(p2.clone())).unwrap(),
        vec![LightingStrategy::Voxelized { scale: 2.5 }, LightingStrategy::BruteForce]
    );
    // The command line overrides [render] and every light's keys.
    let mut a = args(p2);
    a.1.lighting = Some(LightingKind::Dsm);
    a.1.dsm_tolerance = Some(0.05);
    assert_eq!(job_strategies(&a).unwrap(), vec![LightingStrategy::DeepShadowMap { resolution: 512, tolerance: 0.05 }; 2]);
    a.1.lighting_res = Some(100.0);
    assert_eq!(job_strategies(&a).unwrap(), vec![LightingStrategy::DeepShadowMap { resolution: 100, tolerance: 0.05 }; 2]);
    // Bad values name where they come from.
    for (render, light1, needle) in [
        ("lighting = \"fast\"", "", "[render] lighting 'fast': expected brute, voxel or dsm"),
        ("", "lighting = \"dsm\"\nlighting_res = 12.5", "light 1: lighting_res 12.5"),
        ("lighting = \"voxel\"\nlighting_res = -1", "", "[render] lighting_res -1"),
        ("lighting = \"dsm\"\ndsm_tolerance = 2", "", "dsm_tolerance 2 is not in [0, 1)"),
    ] {
        let e = job_strategies(&args(bunny_scene(dir.path(), render, light1))).unwrap_err();
        assert!(e.contains(needle), "{e} lacks {needle:?}");
    }
}

#[test]
fn cli_reports_precomputed_lights() {
    let dir = tempfile::tempdir().unwrap();
    let p = bunny_scene(dir.path(), "", "lighting = \"voxel\"\nlighting_res = 4");
    let out = dir.path().join("b.exr");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_nimbus"))
        .args(["render", p.to_str().unwrap(), "-o", out.to_str().unwrap()])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{e}");
    assert!(e.contains("lighting: light 1 voxel scale 4:") && e.contains("MiB, built in"), "{e}");
    assert!(!e.contains("lighting: light 2"), "{e}");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_nimbus"))
        .args(["render", p.to_str().unwrap(), "-o", out.to_str().unwrap(), "--lighting", "dsm", "--lighting-res", "32"])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{e}");
    assert!(e.contains("lighting: light 1 dsm 32² tol 0.002 ortho:"), "{e}");
    assert!(e.contains("lighting: light 2 dsm 32² tol 0.002 persp:"), "{e}");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_nimbus"))
        .args(["render", p.to_str().unwrap(), "-o", out.to_str().unwrap(), "--lighting", "dsm", "--lighting-res", "0"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("deep-shadow-map resolution"));
}

/// An opaque sphere (level set, radius 0.25) between the distant light and the blobs: it must
/// shadow the volume under every strategy, including a deep shadow map whose pixel rays start at
/// the media's bounds while the sphere pokes out of them.
#[test]
fn surfaces_shadow_precomputed_lighting() {
    use nimbus::levelset::{LevelSetGrid, sphere_level_set};
    let dir = DVec3::new(0.5, 0.8, 0.4).normalize();
    let centre = DVec3::new(0.8, 0.9, 1.0) + 1.25 * dir;
    let ls = sphere_level_set(LevelSetGrid::openvdb(0.025), centre, 0.25, 3.0, 3.0).unwrap();
    let m = ls.field.mapping().voxel_to_world_matrix().unwrap();
    let occluder = || LevelSetSurface::new(ls.field.clone(), m, 0.0, SurfaceShader::Matte { color: DVec3::splat(0.5) }).unwrap();
    let mat = Material { absorption: DVec3::new(0.5, 0.8, 1.2), scattering: DVec3::splat(5.0), ..Material::default() };
    let scene = |surface: bool, strategy: LightingStrategy| {
        let vol = VoxelVolume::with_voxel_size(blob_field(N), 2.0 / N as f64, DVec3::ZERO, mat).unwrap();
        let mut s = Scene::new().with_medium(vol).with_light(Light::distant(dir, DVec3::splat(2.0)).unwrap());
        if surface {
            s = s.with_surface(occluder());
        }
        s.set_lighting(0, strategy);
        s
    };
    let cam = nimbus::camera::Camera::orthographic(DVec3::new(1.0, 1.0, 5.0), DVec3::NEG_Z, DVec3::Y, 3.0, 3.0).unwrap();
    let st = test_settings();
    let img = |s: &Scene| render(s, &cam, &st).unwrap();
    let brute = img(&scene(true, LightingStrategy::BruteForce));
    let mean = brute.pixels.iter().map(|p| (p[0] + p[1] + p[2]) as f64).sum::<f64>() / (3 * brute.pixels.len()) as f64;
    let unshadowed = rmse(&img(&scene(false, LightingStrategy::BruteForce)), &brute) / mean;
    let dsm = rmse(&img(&scene(true, LightingStrategy::DeepShadowMap { resolution: 128, tolerance: 5e-4 })), &brute) / mean;
    let vox = rmse(&img(&scene(true, LightingStrategy::Voxelized { scale: 0.5 })), &brute) / mean;
    eprintln!("occluder: without it {unshadowed:.4}, dsm 128 {dsm:.4}, voxel 0.5 {vox:.4} (RMSE / mean)");
    assert!(unshadowed > 0.05, "the sphere must cast a visible shadow: {unshadowed}");
    // Observed 0.027 and 0.024; a map that ignores the sphere gives 0.49.
    assert!(dsm < 0.06, "deep shadow map misses the occluder: {dsm}");
    assert!(vox < 0.06, "voxelized lighting misses the occluder: {vox}");
}

/// An absurdly fine voxel-lighting buffer is refused with a clear error before anything large is
/// allocated (without the early bound this scale would ask for ~10¹¹ buffer voxels).
#[test]
fn absurd_voxel_scale_is_refused_up_front() {
    let mut scene = test_scene();
    scene.set_lighting(0, LightingStrategy::Voxelized { scale: 1e-3 });
    let err = render_with_stats(&scene, &camera(), &test_settings(), &|_, _| {}).unwrap_err().to_string();
    assert!(err.contains("buffer voxels") && err.contains("larger scale"), "{err}");
}

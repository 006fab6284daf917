//! Renderer tests against closed forms (nimbus::render).

use glam::{DMat4, DQuat, DVec3, IVec3};
use nimbus::field::{Interpolation, SparseField};
use nimbus::geom::Box3i;
use nimbus::render::*;
use std::f64::consts::PI;

/// A `res` voxel field holding `value` everywhere in its window (background 0). The closed-form
/// box tests read it with nearest interpolation, which makes a box with sharp faces; trilinear
/// reads, like OpenVDB's `BoxSampler`, fall to the background over the voxel straddling each face.
fn const_field(res: IVec3, value: f32) -> SparseField<f32> {
    let b = Box3i::from_res(res);
    let mut f = SparseField::new(b, b, 0.0);
    f.fill_box(b, value, true);
    f
}

fn absorber(sigma_a: DVec3) -> Material {
    Material { absorption: sigma_a, scattering: DVec3::ZERO, ..Material::default() }
}

fn settings(step: f64) -> RenderSettings {
    RenderSettings {
        width: 6,
        height: 6,
        samples_per_axis: 2,
        step,
        shadow_step: step,
        min_transmittance: 1e-6,
        ..RenderSettings::default()
    }
}

/// Orthographic view down −z over the central `w × w` of the box `[0, 1.6]³`.
fn ortho_z(w: f64) -> nimbus::camera::Camera {
    nimbus::camera::Camera::orthographic(DVec3::new(0.8, 0.8, 5.0), DVec3::NEG_Z, DVec3::Y, w, w).unwrap()
}

fn mean(v: DVec3) -> f64 {
    (v.x + v.y + v.z) / 3.0
}

/// Steps that do and do not divide the 1.6 path length, one longer than it.
const STEPS: [f64; 6] = [0.1, 0.07, 0.33, 0.013, 1.0, 2.5];

#[test]
fn absorbing_box_alpha_is_beer_lambert() {
    // 16³ voxels of 0.1: a box of side L = 1.6; every pixel's ray crosses exactly L.
    let sigma = DVec3::new(0.5, 1.5, 3.0);
    let len = 1.6;
    let vol = VoxelVolume::with_voxel_size(const_field(IVec3::splat(16), 1.0), 0.1, DVec3::ZERO, absorber(sigma)).unwrap().with_interpolation(Interpolation::Nearest);
    let scene = Scene::new().with_medium(vol);
    let want_t = (-sigma * len).exp();
    let want_alpha = 1.0 - mean(want_t);
    for step in STEPS {
        let img = render(&scene, &ortho_z(1.2), &settings(step)).unwrap();
        for p in &img.pixels {
            assert!((p[3] as f64 - want_alpha).abs() < 1e-5, "step {step}: alpha {} want {want_alpha}", p[3]);
            assert_eq!(&p[..3], &[0.0, 0.0, 0.0]);
        }
        // Per-channel transmittance of single rays with several jitters.
        let integ = Integrator::new(&scene, &settings(step)).unwrap();
        let mut tr = integ.tracer();
        for j in [0.0, 0.31, 0.5, 0.999] {
            let r = tr.trace(&Ray::new(DVec3::new(0.3, 1.1, 4.0), DVec3::NEG_Z), j, 7);
            assert!((r.transmittance - want_t).abs().max_element() < 1e-12, "step {step}: {:?}", r.transmittance);
        }
    }
}

#[test]
fn transformed_box_uses_world_space_path_length() {
    // Non-uniform voxel scale (0.1, 0.2, 0.05), rotated 30° about z, translated. A ray along the
    // rotated x axis through the box centre crosses 20 voxels × 0.1 = 2 world units.
    let rot = DQuat::from_rotation_z(PI / 6.0);
    let m = DMat4::from_translation(DVec3::new(3.0, -1.0, 2.0))
        * DMat4::from_quat(rot)
        * DMat4::from_scale(DVec3::new(0.1, 0.2, 0.05));
    let sigma = DVec3::new(0.4, 0.8, 1.2);
    let vol = VoxelVolume::new(const_field(IVec3::new(20, 10, 40), 1.0), m, absorber(sigma)).unwrap().with_interpolation(Interpolation::Nearest);
    let centre = m.transform_point3(DVec3::new(10.0, 5.0, 20.0));
    let axis = rot * DVec3::X;
    let scene = Scene::new().with_medium(vol);
    let integ = Integrator::new(&scene, &settings(0.037)).unwrap();
    let r = integ.tracer().trace(&Ray::new(centre - axis * 7.0, axis), 0.25, 1);
    assert!((r.transmittance - (-sigma * 2.0).exp()).abs().max_element() < 1e-12);
}

#[test]
fn emissive_box_matches_closed_form() {
    // L = (e/σt)(1 − exp(−σt·L)) per channel; σt = 0 gives e·L.
    let len = 1.6;
    for (sigma, e) in [
        (DVec3::new(0.5, 1.0, 2.0), DVec3::new(1.0, 2.0, 3.0)),
        (DVec3::ZERO, DVec3::new(0.25, 0.5, 1.0)),
    ] {
        let mat = Material { emission: e, ..absorber(sigma) };
        let vol = VoxelVolume::with_voxel_size(const_field(IVec3::splat(16), 1.0), 0.1, DVec3::ZERO, mat).unwrap().with_interpolation(Interpolation::Nearest);
        let scene = Scene::new().with_medium(vol);
        let want = DVec3::from_array([0, 1, 2].map(|c| {
            if sigma[c] == 0.0 { e[c] * len } else { e[c] / sigma[c] * (1.0 - (-sigma[c] * len).exp()) }
        }));
        for step in STEPS {
            let img = render(&scene, &ortho_z(1.2), &settings(step)).unwrap();
            for p in &img.pixels {
                for c in 0..3 {
                    assert!((p[c] as f64 - want[c]).abs() < 1e-5 * want[c].max(1.0), "step {step} c{c}: {} vs {}", p[c], want[c]);
                }
            }
        }
    }
}

#[test]
fn extreme_extinction_is_finite_and_bounded() {
    let e = DVec3::new(1.0, 2.0, 3.0);
    for (sigma, step) in [(1e-30, 0.1), (1e-300, 0.1), (1e7, 0.1), (1e12, 0.013), (1e300, 0.5)] {
        let mat = Material { emission: e, ..absorber(DVec3::splat(sigma)) };
        let vol = VoxelVolume::with_voxel_size(const_field(IVec3::splat(16), 1.0), 0.1, DVec3::ZERO, mat).unwrap().with_interpolation(Interpolation::Nearest);
        let scene = Scene::new().with_medium(vol);
        let img = render(&scene, &ortho_z(1.2), &settings(step)).unwrap();
        for p in &img.pixels {
            assert!(p.iter().all(|v| v.is_finite() && *v >= 0.0), "σ {sigma}: {p:?}");
            assert!((0.0..=1.0).contains(&p[3]));
            if sigma < 1.0 {
                // Optically thin: alpha ≈ σL, radiance ≈ e·L.
                assert!(p[3] < 1e-6);
                assert!(((p[0] as f64) - 1.6).abs() < 1e-5);
            } else {
                // Optically thick: alpha = 1, radiance = e/σ (the first piece already absorbs all).
                assert_eq!(p[3], 1.0);
                assert!(((p[2] as f64) - 3.0 / sigma).abs() <= 1e-6 * 3.0 / sigma + f32::MIN_POSITIVE as f64, "σ {sigma}: {p:?}");
            }
        }
    }
}

#[test]
fn segment_weights_limits() {
    assert_eq!(segment_weights(0.0, 0.5), (1.0, 0.5));
    let (t, f) = segment_weights(1e-20, 0.5);
    assert_eq!(t, 1.0);
    assert!((f - 0.5).abs() < 1e-15);
    let (t, f) = segment_weights(2e6, 0.5);
    assert_eq!(t, 0.0);
    assert!((f - 0.5e-6).abs() < 1e-20);
    let (t, f) = segment_weights(f64::INFINITY, 0.5);
    assert_eq!((t, f), (0.0, 0.0));
}

/// Single scattering in a homogeneous slab 0 ≤ y ≤ H, lit from straight above by a distant light of
/// irradiance E, seen by a ray pointing straight down. A point at depth z below the top receives
/// E·exp(−σt·z) (shadow ray straight up) and its in-scattered radiance reaches the top attenuated by
/// exp(−σt·z), so
///   L = ∫₀ᴴ σs·p(cosθ)·E·exp(−2σt·z) dz = σs·p(cosθ)·E·(1 − exp(−2σt·H)) / (2σt),
/// with cosθ = (toward light)·(view direction) = −1 (back-scattering).
fn slab_scene(g: f64) -> (Scene, DVec3, Ray) {
    let sigma_s = DVec3::new(0.8, 1.0, 1.2);
    let sigma_a = DVec3::new(0.2, 0.1, 0.3);
    let e = DVec3::new(1.0, 0.5, 2.0);
    let h = 1.0;
    let phase = PhaseFunction::henyey_greenstein(g).unwrap();
    let mat = Material { absorption: sigma_a, scattering: sigma_s, phase, ..Material::default() };
    // 32 × 8 × 32 voxels of 0.125: x, z ∈ [0, 4], y ∈ [0, 1].
    let vol = VoxelVolume::with_voxel_size(const_field(IVec3::new(32, 8, 32), 1.0), 0.125, DVec3::ZERO, mat).unwrap().with_interpolation(Interpolation::Nearest);
    let scene = Scene::new().with_medium(vol).with_light(Light::distant(DVec3::Y, e).unwrap());
    let st = sigma_s + sigma_a;
    let p = phase.eval(-1.0);
    let want = sigma_s * p * e * (DVec3::ONE - (-2.0 * st * h).exp()) / (2.0 * st);
    (scene, want, Ray::new(DVec3::new(2.0, 3.0, 2.0), DVec3::NEG_Y))
}

/// Observed orders log2(e_i / e_{i+1}) of successive errors.
fn orders(errs: &[f64]) -> Vec<f64> {
    errs.windows(2).map(|w| (w[0] / w[1]).log2()).collect()
}

#[test]
fn lit_slab_converges_at_second_order() {
    let (scene, want, ray) = slab_scene(0.4);
    for jitter in [0.5, 0.137] {
        let mut errs = Vec::new();
        // From Δ = 0.1 (σt·Δ ≤ 0.15: in the asymptotic range, and below `TAU_THIN`, where the
        // midpoint rule is used; thicker pieces switch to the exponential scheme) down to Δ = 0.1/32.
        for i in 0..6 {
            let step = 0.1 / (1 << i) as f64;
            let s = RenderSettings { shadow_step: 0.21, ..settings(step) };
            let integ = Integrator::new(&scene, &s).unwrap();
            let r = integ.tracer().trace(&ray, jitter, 3);
            errs.push((r.radiance - want).abs().max_element() / want.max_element());
        }
        let ord = orders(&errs);
        eprintln!("slab jitter {jitter}: rel errors {errs:?}, orders {ord:?}");
        assert!(errs[5] < 1e-5, "finest error {}", errs[5]);
        for o in &ord {
            assert!((1.8..2.2).contains(o), "order {o} (errors {errs:?})");
        }
    }
}

#[test]
fn lit_slab_image_matches_closed_form() {
    let (scene, want, _) = slab_scene(-0.3);
    let rays = nimbus::camera::Camera::orthographic(DVec3::new(2.0, 3.0, 2.0), DVec3::NEG_Y, DVec3::Z, 1.0, 1.0).unwrap();
    let s = RenderSettings { width: 4, height: 4, shadow_step: 0.2, ..settings(0.005) };
    let img = render(&scene, &rays, &s).unwrap();
    for p in &img.pixels {
        for c in 0..3 {
            assert!((p[c] as f64 - want[c]).abs() < 2e-5 * want[c], "{} vs {}", p[c], want[c]);
        }
    }
}

/// A procedural medium with a smooth (C∞) Gaussian density inside the box `[0, 1]³`.
struct SmoothBlob {
    material: Material,
}

struct SmoothBlobSampler<'a>(&'a Material);

impl MediumSampler for SmoothBlobSampler<'_> {
    fn sample(&mut self, p: DVec3, _time: f64) -> MediumSample {
        let d = (-(p - DVec3::new(0.5, 0.55, 0.45)).length_squared() / (2.0 * 0.2 * 0.2)).exp();
        MediumSample::of_material(self.0, d, d)
    }
}

impl Medium for SmoothBlob {
    fn material(&self) -> &Material {
        &self.material
    }
    fn clip(&self, ray: &Ray) -> Option<(f64, f64)> {
        // Slab test against [0, 1]³ (ray not parallel to any axis here).
        let (a, b) = ((DVec3::ZERO - ray.origin) / ray.dir, (DVec3::ONE - ray.origin) / ray.dir);
        let (t0, t1) = (a.min(b).max_element().max(ray.t_min), a.max(b).min_element().min(ray.t_max));
        (t0 < t1).then_some((t0, t1))
    }
    fn sampler(&self) -> Box<dyn MediumSampler + '_> {
        Box::new(SmoothBlobSampler(&self.material))
    }
}

fn blob_material() -> Material {
    Material {
        absorption: DVec3::new(1.0, 2.0, 3.0),
        scattering: DVec3::splat(3.0),
        emission: DVec3::new(0.5, 0.2, 0.1),
        phase: PhaseFunction::henyey_greenstein(0.5).unwrap(),
        ..Material::default()
    }
}

/// Errors of `trace` at steps `coarsest / 2^i`, i < levels (shadow step = step), against a
/// reference 16 times finer than the finest step: max of the relative radiance error and the
/// absolute transmittance error.
fn step_errors(scene: &Scene, ray: &Ray, coarsest: f64, levels: usize, jitter: f64) -> Vec<f64> {
    let run = |step: f64| {
        let s = RenderSettings { shadow_step: step, ..settings(step) };
        Integrator::new(scene, &s).unwrap().tracer().trace(ray, jitter, 11)
    };
    let reference = run(coarsest / (16 << levels) as f64);
    (0..levels)
        .map(|i| {
            let r = run(coarsest / (1 << i) as f64);
            let e_l = (r.radiance - reference.radiance).abs().max_element() / reference.radiance.max_element();
            let e_t = (r.transmittance - reference.transmittance).abs().max_element();
            e_l.max(e_t)
        })
        .collect()
}

/// Least-squares slope of log2(error) against −log2(step) for halving steps.
fn fitted_order(errs: &[f64]) -> f64 {
    let n = errs.len() as f64;
    let xs: Vec<f64> = (0..errs.len()).map(|i| i as f64).collect();
    let ys: Vec<f64> = errs.iter().map(|e| -e.log2()).collect();
    let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    xs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y - my)).sum::<f64>() / xs.iter().map(|x| (x - mx) * (x - mx)).sum::<f64>()
}

#[test]
fn smooth_heterogeneous_medium_converges_at_second_order() {
    // Absorbing, emitting and scattering smooth medium lit by a distant light; the midpoint scheme
    // (camera and shadow rays) is second order, and with a C∞ density every halving shows it.
    let scene = Scene::new()
        .with_medium(SmoothBlob { material: blob_material() })
        .with_light(Light::distant(DVec3::new(1.0, 1.0, 0.3), DVec3::splat(3.0)).unwrap());
    let ray = Ray::new(DVec3::new(-1.0, 0.45, 0.4), DVec3::new(1.0, 0.1, 0.05));
    for jitter in [0.5, 0.1234] {
        // Coarsest Δ = 0.025 keeps every piece below `TAU_THIN` (the midpoint regime).
        let errs = step_errors(&scene, &ray, 0.025, 5, jitter);
        let ord = orders(&errs);
        eprintln!("smooth medium, jitter {jitter}: errors {errs:?}, orders {ord:?}");
        for o in &ord {
            assert!((1.8..2.2).contains(o), "order {o}, errors {errs:?}");
        }
    }
}

#[test]
fn voxel_grid_converges_at_second_order_overall() {
    // A smooth convex absorbing and emitting field sampled on a 32³ grid of voxel size 1/32 (no
    // lights, to keep the fine reference cheap). Its trilinear interpolant is
    // only C⁰ (slope kinks at the voxel-centre planes), so single halvings fluctuate around order 2
    // as the kinks move within the pieces; the least-squares order over six halvings is still ≈ 2.
    let b = Box3i::from_res(IVec3::splat(32));
    let mut f = SparseField::new(b, b, 0.0);
    f.par_fill(b, |ijk| {
        let p = (ijk.as_dvec3() + 0.5) / 32.0;
        Some(((1.5 * p.x).exp() * (1.0 + 0.5 * p.y) * (1.0 + 0.3 * p.z * p.z)) as f32)
    });
    let mat = Material { absorption: DVec3::new(0.5, 1.0, 1.5), scattering: DVec3::ZERO, ..blob_material() };
    let vol = VoxelVolume::with_voxel_size(f, 1.0 / 32.0, DVec3::ZERO, mat).unwrap();
    let scene = Scene::new().with_medium(vol);
    let ray = Ray::new(DVec3::new(-1.0, 0.45, 0.4), DVec3::new(1.0, 0.1, 0.05));
    for jitter in [0.5, 0.1234] {
        let errs = step_errors(&scene, &ray, 0.1, 7, jitter);
        let slope = fitted_order(&errs);
        eprintln!("voxel grid, jitter {jitter}: errors {errs:?}, orders {:?}, fitted {slope}", orders(&errs));
        assert!((1.6..2.4).contains(&slope), "fitted order {slope}, errors {errs:?}");
        assert!(errs[6] < errs[0] / 1000.0, "errors {errs:?}");
    }
}

/// A sparse scene: two blobs, a uniform block, an allocated all-zero block, negative voxels, an
/// overlapping rotated second volume, and three kinds of light.
fn sparse_scene() -> Scene {
    let dw = Box3i::new(IVec3::splat(-8), IVec3::splat(55));
    let mut f = SparseField::new(dw, dw, 0.0);
    for (c, r) in [(IVec3::splat(5), 6.0), (IVec3::new(40, 30, 45), 5.0)] {
        let region = Box3i::new(c - IVec3::splat(8), c + IVec3::splat(8));
        f.par_fill(region, |ijk| {
            let d = (ijk - c).as_dvec3().length();
            // Zeros inside the region allocate blocks that hold nothing.
            Some((1.0 - d / r).max(0.0) as f32)
        });
    }
    f.fill_box(Box3i::new(IVec3::new(16, 40, 8), IVec3::new(23, 47, 15)), 0.7, true);
    f.fill_box(Box3i::new(IVec3::new(40, 0, 0), IVec3::new(47, 7, 7)), 0.0, true);
    f.fill_box(Box3i::new(IVec3::new(24, 24, 24), IVec3::new(27, 27, 27)), -1.0, true);
    // A lone voxel at a block corner: its influence reaches half a voxel into three empty blocks.
    f.set(IVec3::new(31, 31, 31), 5.0);
    let mat = Material {
        absorption: DVec3::new(0.5, 0.8, 1.0),
        scattering: DVec3::new(2.0, 2.0, 1.5),
        emission: DVec3::new(0.3, 0.1, 0.0),
        phase: PhaseFunction::double_henyey_greenstein(0.6, -0.3, 0.7).unwrap(),
        ..Material::default()
    };
    let a = VoxelVolume::with_voxel_size(f, 0.05, DVec3::splat(-1.0), mat).unwrap();
    assert!(a.has_occupancy());
    let mut g = SparseField::new(Box3i::from_res(IVec3::splat(16)), Box3i::from_res(IVec3::splat(16)), 0.0);
    g.fill_box(Box3i::new(IVec3::new(2, 3, 1), IVec3::new(9, 12, 6)), 1.5, true);
    let m = DMat4::from_translation(DVec3::new(0.6, 0.4, 0.9))
        * DMat4::from_quat(DQuat::from_euler(glam::EulerRot::XYZ, 0.3, -0.5, 0.8))
        * DMat4::from_scale(DVec3::new(0.06, 0.05, 0.08));
    let b = VoxelVolume::new(g, m, Material { phase: PhaseFunction::schlick(-0.4).unwrap(), ..mat }).unwrap();
    Scene::new()
        .with_medium(a)
        .with_medium(b)
        .with_light(Light::distant(DVec3::new(-0.3, 1.0, 0.2), DVec3::new(1.0, 0.9, 0.8)).unwrap())
        .with_light(Light::point(DVec3::new(2.5, 2.0, 0.5), DVec3::splat(4.0)).unwrap())
        .with_light(Light::spot(DVec3::new(0.5, 3.5, 2.0), DVec3::new(0.0, -1.0, -0.3), DVec3::splat(8.0), 0.5, 0.2).unwrap())
}

fn sparse_view() -> nimbus::camera::Camera {
    nimbus::camera::Camera::perspective(DVec3::new(4.5, 3.0, 5.0), DVec3::new(0.6, 0.5, 0.6), DVec3::Y, 0.9f64.to_degrees(), 1.0).unwrap()
}

fn sparse_settings(skip: bool) -> RenderSettings {
    RenderSettings {
        width: 12,
        height: 12,
        samples_per_axis: 2,
        step: 0.04,
        shadow_step: 0.06,
        min_transmittance: 1e-4,
        empty_space_skipping: skip,
        seed: 42,
        tile_size: 5,
        ..RenderSettings::default()
    }
}

#[test]
fn empty_space_skipping_does_not_change_the_image() {
    let scene = sparse_scene();
    let with = render(&scene, &sparse_view(), &sparse_settings(true)).unwrap();
    let without = render(&scene, &sparse_view(), &sparse_settings(false)).unwrap();
    let mut max_diff = 0.0f32;
    for (a, b) in with.pixels.iter().zip(&without.pixels) {
        for c in 0..4 {
            max_diff = max_diff.max((a[c] - b[c]).abs());
        }
    }
    eprintln!("max |skip − no skip| = {max_diff}");
    assert!(max_diff <= 1e-6, "max diff {max_diff}");
    assert!(with.pixels.iter().any(|p| p[3] > 0.05), "scene should be visible");
}

#[test]
fn one_medium_walked_lazily_renders_bit_identically_to_no_skipping() {
    // With one medium, camera and shadow rays walk its occupancy lazily and stop at the cutoff;
    // the pieces, and so every pixel, must be those of the unskipped march bit for bit. A low
    // cutoff and a dense material make rays stop inside the medium.
    let mut scene = sparse_scene();
    scene.media.truncate(1);
    for cutoff in [1e-4, 0.3] {
        let s = |skip| RenderSettings { min_transmittance: cutoff, ..sparse_settings(skip) };
        let with = render(&scene, &sparse_view(), &s(true)).unwrap();
        let without = render(&scene, &sparse_view(), &s(false)).unwrap();
        let same = with.pixels.iter().zip(&without.pixels).all(|(p, q)| (0..4).all(|c| p[c].to_bits() == q[c].to_bits()));
        assert!(same, "cutoff {cutoff}: skipping changed the image");
        assert!(with.pixels.iter().any(|p| p[3] > 0.05), "scene should be visible");
    }
}

#[test]
fn skipping_is_exact_near_an_isolated_voxel_and_does_less_work() {
    let scene = sparse_scene();
    let on = Integrator::new(&scene, &sparse_settings(true)).unwrap();
    let off = Integrator::new(&scene, &sparse_settings(false)).unwrap();
    let (mut ton, mut toff) = (on.tracer(), off.tracer());
    // World position of the corner between voxel 31 and 32 (block boundary) of the first volume.
    let corner = DVec3::splat(-1.0 + 32.0 * 0.05);
    let mut work = (0u64, 0u64);
    for i in 0..40 {
        // Rays grazing the isolated voxel's half-voxel reach into the neighbouring blocks.
        let off_axis = DVec3::new(0.0, (i as f64 - 20.0) * 0.002, 0.011 * (i % 3) as f64);
        let ray = Ray::new(corner + off_axis - DVec3::new(3.0, 0.2, 0.1), DVec3::new(3.0, 0.2, 0.1));
        let (a, b) = (ton.trace(&ray, 0.37, i), toff.trace(&ray, 0.37, i));
        assert!((a.radiance - b.radiance).abs().max_element() <= 1e-9, "{a:?} vs {b:?}");
        assert!((a.transmittance - b.transmittance).abs().max_element() <= 1e-12);
        work.0 += a.pieces + a.shadow_pieces;
        work.1 += b.pieces + b.shadow_pieces;
    }
    eprintln!("pieces with skipping {} / without {}", work.0, work.1);
    assert!(work.0 * 3 < work.1, "skipping should visit far fewer pieces: {work:?}");
}

#[test]
fn one_and_four_threads_give_identical_images() {
    let scene = sparse_scene();
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| render(&scene, &sparse_view(), &sparse_settings(true)).unwrap())
    };
    let (a, b) = (run(1), run(4));
    assert!(a.pixels.iter().zip(&b.pixels).all(|(p, q)| p.map(f32::to_bits) == q.map(f32::to_bits)));
}

fn x_box(res: IVec3, voxel: f64, origin: DVec3, mat: Material) -> VoxelVolume {
    VoxelVolume::with_voxel_size(const_field(res, 1.0), voxel, origin, mat).unwrap().with_interpolation(Interpolation::Nearest)
}

#[test]
fn overlapping_volumes_add_their_coefficients() {
    // A: x ∈ [0, 2]; B: x ∈ [1, 3] (different voxel size). Ray along +x at y = z = 0.5.
    let (sa, ea) = (DVec3::new(0.3, 0.6, 0.9), DVec3::new(1.0, 0.5, 0.2));
    let (sb, eb) = (DVec3::new(0.7, 0.2, 0.4), DVec3::new(0.1, 0.8, 0.3));
    let a = x_box(IVec3::new(20, 10, 10), 0.1, DVec3::ZERO, Material { emission: ea, ..absorber(sa) });
    let b = x_box(IVec3::new(10, 10, 10), 0.2, DVec3::new(1.0, -0.5, -0.5), Material { emission: eb, ..absorber(sb) });
    let scene = Scene::new().with_medium(a).with_medium(b);
    // Three homogeneous segments of length 1: A, A+B, B.
    let mut t = DVec3::ONE;
    let mut l = DVec3::ZERO;
    for (s, e) in [(sa, ea), (sa + sb, ea + eb), (sb, eb)] {
        l += t * e / s * (DVec3::ONE - (-s).exp());
        t *= (-s).exp();
    }
    for step in [0.1, 0.07, 0.33, 1.3] {
        let integ = Integrator::new(&scene, &settings(step)).unwrap();
        let r = integ.tracer().trace(&Ray::new(DVec3::new(-1.0, 0.5, 0.5), DVec3::X), 0.77, 0);
        assert!((r.transmittance - t).abs().max_element() < 1e-12, "step {step}");
        assert!((r.radiance - l).abs().max_element() < 1e-12, "step {step}: {} vs {l}", r.radiance);
        assert!((r.alpha - (1.0 - mean(t))).abs() < 1e-12);
    }
}

#[test]
fn holdout_attenuates_without_adding_radiance_or_alpha() {
    let (sh, sv, e) = (DVec3::new(0.5, 1.0, 1.5), DVec3::new(1.0, 2.0, 0.5), DVec3::new(2.0, 1.0, 1.0));
    let hold = x_box(IVec3::splat(10), 0.1, DVec3::ZERO, Material { holdout: true, emission: DVec3::ONE, ..absorber(sh) });
    let vis = x_box(IVec3::splat(10), 0.1, DVec3::new(2.0, 0.0, 0.0), Material { emission: e, ..absorber(sv) });
    let scene = Scene::new().with_medium(hold).with_medium(vis);
    let integ = Integrator::new(&scene, &settings(0.07)).unwrap();
    let r = integ.tracer().trace(&Ray::new(DVec3::new(-1.0, 0.5, 0.5), DVec3::X), 0.2, 0);
    let th = (-sh).exp();
    let want_l = th * e / sv * (DVec3::ONE - (-sv).exp());
    assert!((r.radiance - want_l).abs().max_element() < 1e-12);
    assert!((r.alpha - mean(th * (DVec3::ONE - (-sv).exp()))).abs() < 1e-12);
    assert!((r.transmittance - th * (-sv).exp()).abs().max_element() < 1e-12);
}

#[test]
fn russian_roulette_is_unbiased_and_cutoff_is_not() {
    // Emissive absorber, σ = 3 over L = 1.6: L = (e/σ)(1 − e^{−4.8}).
    let sigma = DVec3::splat(3.0);
    let vol = x_box(IVec3::splat(16), 0.1, DVec3::ZERO, Material { emission: DVec3::ONE, ..absorber(sigma) });
    let scene = Scene::new().with_medium(vol);
    let want = (1.0 - (-4.8f64).exp()) / 3.0;
    let ray = Ray::new(DVec3::new(0.8, 0.8, -1.0), DVec3::Z);
    let rr = RenderSettings { min_transmittance: 0.5, roulette: Some(0.5), ..settings(0.05) };
    let integ = Integrator::new(&scene, &rr).unwrap();
    let mut tr = integ.tracer();
    let n = 4000;
    let vals: Vec<f64> = (0..n).map(|s| tr.trace(&ray, 0.5, s).radiance.x).collect();
    let m = vals.iter().sum::<f64>() / n as f64;
    let var = vals.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (n as f64 - 1.0);
    let se = (var / n as f64).sqrt();
    eprintln!("roulette mean {m} ± {se}, exact {want}");
    assert!((m - want).abs() < 4.0 * se, "mean {m} ± {se} vs {want}");
    assert!(var > 0.0);
    let cut = RenderSettings { roulette: None, ..rr };
    let biased = Integrator::new(&scene, &cut).unwrap().tracer().trace(&ray, 0.5, 0).radiance.x;
    assert!(biased < 0.7 * want, "a hard cutoff at T = 0.5 drops about half: {biased} vs {want}");
}

/// ∫ f(μ) dμ over [−1, 1] by composite Simpson with `n` (even) intervals.
fn simpson(f: impl Fn(f64) -> f64, n: usize) -> f64 {
    let h = 2.0 / n as f64;
    let mut s = f(-1.0) + f(1.0);
    for i in 1..n {
        s += f(-1.0 + i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    s * h / 3.0
}

#[test]
fn phase_functions_are_normalised() {
    // Rotational symmetry: ∫ p dω = 2π ∫ p(μ) dμ; mean cosine 2π ∫ μ p(μ) dμ.
    let n = 400_000;
    let mut all = vec![(PhaseFunction::Isotropic, Some(0.0))];
    for g in [-0.9, -0.5, 0.0, 0.3, 0.7, 0.9] {
        all.push((PhaseFunction::henyey_greenstein(g).unwrap(), Some(g)));
        all.push((PhaseFunction::schlick(g).unwrap(), None));
    }
    all.push((PhaseFunction::double_henyey_greenstein(0.8, -0.4, 0.7).unwrap(), Some(0.7 * 0.8 - 0.3 * 0.4)));
    all.push((PhaseFunction::double_henyey_greenstein(0.2, 0.9, 0.0).unwrap(), Some(0.9)));
    for (p, mean_cos) in all {
        let norm = 2.0 * PI * simpson(|m| p.eval(m), n);
        assert!((norm - 1.0).abs() < 1e-3, "{p:?}: ∫p dω = {norm}");
        if let Some(g) = mean_cos {
            let mc = 2.0 * PI * simpson(|m| m * p.eval(m), n);
            assert!((mc - g).abs() < 1e-3, "{p:?}: mean cosine {mc}, want {g}");
        }
        assert!(p.eval(0.3) > 0.0);
    }
    // Forward peak for g > 0 (cosθ = 1 is forward scattering).
    let hg = PhaseFunction::henyey_greenstein(0.6).unwrap();
    assert!(hg.eval(1.0) > hg.eval(-1.0));
    assert!(PhaseFunction::henyey_greenstein(1.0).is_err());
    assert!(PhaseFunction::schlick(f64::NAN).is_err());
    assert!(PhaseFunction::double_henyey_greenstein(0.1, 0.2, 1.5).is_err());
}

#[test]
fn lights_follow_their_falloff() {
    let p = Light::point(DVec3::new(0.0, 2.0, 0.0), DVec3::new(4.0, 8.0, 12.0)).unwrap();
    let s = p.sample(DVec3::ZERO).unwrap();
    assert_eq!(s.irradiance, DVec3::new(1.0, 2.0, 3.0));
    assert_eq!(s.distance, 2.0);
    assert_eq!(s.to_light, DVec3::Y);
    let d = Light::distant(DVec3::new(0.0, 0.0, 2.0), DVec3::ONE).unwrap();
    let s = d.sample(DVec3::splat(100.0)).unwrap();
    assert_eq!((s.to_light, s.distance, s.irradiance), (DVec3::Z, f64::INFINITY, DVec3::ONE));
    // Spot along −y from (0, 1, 0): cone 0.5 rad, soft edge 0.2 rad.
    let spot = Light::spot(DVec3::Y, DVec3::NEG_Y, DVec3::ONE, 0.5, 0.2).unwrap();
    let at = |angle: f64| spot.sample(DVec3::new(angle.tan(), 0.0, 0.0)).map(|s| s.irradiance.x * (1.0 + angle.tan().powi(2)));
    assert!((at(0.1).unwrap() - 1.0).abs() < 1e-12, "inside the inner cone: full intensity");
    assert!((at(0.4).unwrap() - 0.5).abs() < 1e-9, "middle of the soft edge: one half");
    assert!(at(0.6).is_none(), "outside the cone");
    assert!(at(0.35).unwrap() > at(0.45).unwrap());
    assert!(Light::spot(DVec3::ZERO, DVec3::Y, DVec3::ONE, 0.5, 0.6).is_err());
    assert!(Light::distant(DVec3::ZERO, DVec3::ONE).is_err());
    assert!(Light::point(DVec3::ZERO, DVec3::splat(-1.0)).is_err());
}

#[test]
fn pixel_convention_row_zero_is_top() {
    // Only screen points with sx < 0.5 and sy > 0.5 (top-left) see the box.
    let vol = x_box(IVec3::splat(10), 0.1, DVec3::ZERO, absorber(DVec3::ONE));
    let scene = Scene::new().with_medium(vol);
    let rays = FnRays(|sx: f64, sy: f64| {
        let y = if sx < 0.5 && sy > 0.5 { 0.5 } else { 5.0 };
        (DVec3::new(0.5, y, -1.0), DVec3::Z)
    });
    let img = render(&scene, &rays, &RenderSettings { width: 2, height: 2, ..settings(0.1) }).unwrap();
    assert!(img.pixel(0, 0)[3] > 0.5);
    assert_eq!([img.pixel(1, 0)[3], img.pixel(0, 1)[3], img.pixel(1, 1)[3]], [0.0; 3]);
}

#[test]
fn writes_exr_and_png_atomically() {
    let scene = sparse_scene();
    let img = render(&scene, &sparse_view(), &RenderSettings { width: 9, height: 7, ..sparse_settings(true) }).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let exr_path = dir.path().join("beauty.exr");
    let png_path = dir.path().join("beauty.png");
    std::fs::write(&exr_path, b"old contents").unwrap();
    img.write_exr(&exr_path).unwrap();
    img.write_png(&png_path).unwrap();
    let mut names: Vec<String> =
        std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    names.sort();
    assert_eq!(names, ["beauty.exr", "beauty.png"], "no temporary files left behind");
    let back = exr::prelude::read_first_rgba_layer_from_file(
        &exr_path,
        |res, _| vec![[0f32; 4]; res.width() * res.height()],
        |px: &mut Vec<[f32; 4]>, pos, (r, g, b, a): (f32, f32, f32, f32)| px[pos.y() * 9 + pos.x()] = [r, g, b, a],
    )
    .unwrap();
    assert_eq!(back.layer_data.size.width(), 9);
    assert_eq!(back.layer_data.channel_data.pixels, img.pixels);
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&png_path).unwrap()));
    let reader = dec.read_info().unwrap();
    assert_eq!((reader.info().width, reader.info().height), (9, 7));
    assert!(img.write_exr(dir.path().join("missing/x.exr")).is_err());
}

#[test]
fn invalid_input_is_a_typed_error() {
    let vol = || x_box(IVec3::splat(4), 0.1, DVec3::ZERO, absorber(DVec3::ONE));
    let scene = Scene::new().with_medium(vol());
    let bad_step = RenderSettings { step: 0.0, ..settings(0.1) };
    assert!(matches!(render(&scene, &ortho_z(1.0), &bad_step), Err(RenderError::InvalidParameter { name: "step", .. })));
    let bad_q = RenderSettings { roulette: Some(0.0), ..settings(0.1) };
    assert!(matches!(Integrator::new(&scene, &bad_q), Err(RenderError::InvalidParameter { .. })));
    let singular = DMat4::from_scale(DVec3::new(1.0, 0.0, 1.0));
    assert!(matches!(VoxelVolume::new(const_field(IVec3::ONE, 1.0), singular, Material::default()), Err(RenderError::BadTransform)));
    let neg = Material { absorption: DVec3::new(-1.0, 0.0, 0.0), ..Material::default() };
    assert!(matches!(
        VoxelVolume::with_voxel_size(const_field(IVec3::ONE, 1.0), 0.1, DVec3::ZERO, neg),
        Err(RenderError::InvalidParameter { name: "absorption", .. })
    ));
}

#[test]
fn emission_grid_emits_where_density_is_empty() {
    // No density anywhere (all blocks unallocated), emission grid constant 2 over 16³ voxels of 0.1:
    // L = e·g·1.6, with and without skipping (the occupancy must include the emission grid).
    let b = Box3i::from_res(IVec3::splat(16));
    let dens = SparseField::new(b, b, 0.0);
    let e = DVec3::new(0.5, 1.0, 0.25);
    let vol = VoxelVolume::with_voxel_size(dens, 0.1, DVec3::ZERO, Material { emission: e, ..absorber(DVec3::ONE) })
        .unwrap()
        .with_emission_grid(const_field(IVec3::splat(16), 2.0))
        .with_interpolation(Interpolation::Nearest);
    let scene = Scene::new().with_medium(vol);
    for skip in [true, false] {
        let s = RenderSettings { empty_space_skipping: skip, ..settings(0.07) };
        let r = Integrator::new(&scene, &s).unwrap().tracer().trace(&Ray::new(DVec3::new(0.8, 0.8, 3.0), DVec3::NEG_Z), 0.4, 0);
        assert!((r.radiance - e * 2.0 * 1.6).abs().max_element() < 1e-12, "skip {skip}: {}", r.radiance);
        assert_eq!(r.alpha, 0.0);
    }
}

#[test]
fn huge_sparse_window_skips_to_the_occupied_blocks() {
    // A 2^17-voxel-wide data window with one occupied 8³ block. The occupancy grid coarsens to
    // ≤ 2^24 cells (here 512-voxel cells), so a ray across the window costs what one 512-voxel
    // cell costs instead of the whole 2^17 voxels.
    let dw = Box3i::new(IVec3::splat(-(1 << 16)), IVec3::splat((1 << 16) - 1));
    let mut f = SparseField::new(dw, dw, 0.0);
    f.fill_box(Box3i::new(IVec3::splat(0), IVec3::splat(7)), 1.0, true);
    let sigma = DVec3::new(1.0, 2.0, 3.0);
    let vol = VoxelVolume::with_voxel_size(f, 0.01, DVec3::ZERO, absorber(sigma)).unwrap();
    let scene = Scene::new().with_medium(vol);
    let ray = Ray::new(DVec3::new(-660.0, 0.04, 0.03), DVec3::X);
    let want = (-sigma * 0.08).exp();
    let (mut pieces, mut ts) = (Vec::new(), Vec::new());
    for skip in [true, false] {
        let s = RenderSettings { empty_space_skipping: skip, ..settings(0.004) };
        let r = Integrator::new(&scene, &s).unwrap().tracer().trace(&ray, 0.6, 0);
        // Inside the window the block's edges fade over ±half a voxel (trilinear against the
        // zero background); the ramps integrate to the same optical depth, up to the midpoint
        // rule's error on their kinks.
        eprintln!("skip {skip}: T {} want {want}", r.transmittance);
        assert!((r.transmittance - want).abs().max_element() < 2e-3, "skip {skip}");
        pieces.push(r.pieces);
        ts.push(r.transmittance);
    }
    assert_eq!(ts[0], ts[1]);
    eprintln!("pieces with / without skipping: {pieces:?}");
    assert!(pieces[0] < 1500 && pieces[1] > 300_000, "{pieces:?}");
}

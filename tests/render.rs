//! Renderer tests against closed forms (nimbus::render).

use glam::{DMat4, DQuat, DVec3, IVec3};
use nimbus::field::SparseField;
use nimbus::geom::Box3i;
use nimbus::render::*;
use std::f64::consts::PI;

/// A `res` voxel field holding `value` everywhere in its window (background 0).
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
fn ortho_z(w: f64) -> OrthographicRays {
    OrthographicRays::new(DVec3::new(0.8, 0.8, 5.0), DVec3::NEG_Z, DVec3::Y, w, w).unwrap()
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
    let vol = VoxelVolume::with_voxel_size(const_field(IVec3::splat(16), 1.0), 0.1, DVec3::ZERO, absorber(sigma)).unwrap();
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
    let vol = VoxelVolume::new(const_field(IVec3::new(20, 10, 40), 1.0), m, absorber(sigma)).unwrap();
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
        let vol = VoxelVolume::with_voxel_size(const_field(IVec3::splat(16), 1.0), 0.1, DVec3::ZERO, mat).unwrap();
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
        let vol = VoxelVolume::with_voxel_size(const_field(IVec3::splat(16), 1.0), 0.1, DVec3::ZERO, mat).unwrap();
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
    let vol = VoxelVolume::with_voxel_size(const_field(IVec3::new(32, 8, 32), 1.0), 0.125, DVec3::ZERO, mat).unwrap();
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
        // From Δ = 0.15 (σt·Δ ≤ 0.23, in the asymptotic range) down to Δ = 0.15/32.
        for i in 0..6 {
            let step = 0.15 / (1 << i) as f64;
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
    let rays = OrthographicRays::new(DVec3::new(2.0, 3.0, 2.0), DVec3::NEG_Y, DVec3::Z, 1.0, 1.0).unwrap();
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

struct SmoothBlobSampler;

impl MediumSampler for SmoothBlobSampler {
    fn sample(&mut self, p: DVec3) -> MediumSample {
        let d = (-(p - DVec3::new(0.5, 0.55, 0.45)).length_squared() / (2.0 * 0.2 * 0.2)).exp();
        MediumSample { density: d, emission: d }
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
        Box::new(SmoothBlobSampler)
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
        let errs = step_errors(&scene, &ray, 0.05, 5, jitter);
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

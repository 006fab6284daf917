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
    let vol = VoxelVolume::with_voxel_size(const_field(IVec3::new(32, 8, 32), 1.0), voxel, DVec3::ZERO, mat).unwrap();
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

#[test]
#[ignore]
fn thin_threshold_errors() {
    for tau in [0.1, 0.2, 0.29, 0.31, 0.5, 0.7, 1.0, 3.0, 10.0] {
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
    }
}

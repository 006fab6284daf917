//! The fog fast path (`render::fog_fast`) against the general tracer: every ray's sample —
//! radiance, transmittance, alpha and the piece counts — bit for bit, on the bundled bunny fog at
//! three steps, an analytic volume on a rotated, anisotropic lattice with emission, a
//! Henyey–Greenstein phase, a point and a distant light and Russian roulette, and an optically
//! thick slab whose pieces are cut at `TAU_SUB`; scenes the fast path does not cover keep the
//! general path.

use glam::{DMat4, DQuat, DVec3, IVec3};
use nimbus::field::SparseField;
use nimbus::geom::Box3i;
use nimbus::render::*;
use std::path::Path;

/// SplitMix64 step: the test's own deterministic numbers.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn unit(z: u64) -> f64 {
    (mix(z) >> 11) as f64 / (1u64 << 53) as f64
}

/// Traces every ray through the fast path and through the general path, asserts the samples are
/// equal bit for bit, and returns how many rays saw light (radiance > 0) and how many were
/// absorbed to below half their transmittance.
fn compare(scene: &Scene, settings: &RenderSettings, rays: &[Ray], name: &str) -> (usize, usize) {
    let fast = Integrator::new(scene, settings).unwrap();
    let mut general = Integrator::new(scene, settings).unwrap();
    general.set_fast_fog(false);
    let (mut tf, mut tg) = (fast.tracer(), general.tracer());
    assert!(tf.uses_fast_fog(), "{name}: the fast path applies");
    assert!(!tg.uses_fast_fog());
    let (mut lit, mut dark) = (0, 0);
    for (i, ray) in rays.iter().enumerate() {
        let (jitter, seed) = (unit(i as u64 ^ 0xA5A5), mix(i as u64 + 17));
        let (a, b) = (tf.trace(ray, jitter, seed), tg.trace(ray, jitter, seed));
        let bits = |s: &RaySample| {
            let (r, t) = (s.radiance, s.transmittance);
            [r.x, r.y, r.z, t.x, t.y, t.z, s.alpha].map(f64::to_bits)
        };
        assert_eq!(bits(&a), bits(&b), "{name}: ray {i}: fast {a:?} vs general {b:?}");
        assert_eq!((a.pieces, a.shadow_pieces), (b.pieces, b.shadow_pieces), "{name}: ray {i}");
        lit += (a.radiance.max_element() > 0.0) as usize;
        dark += (a.transmittance.max_element() < 0.5) as usize;
    }
    (lit, dark)
}

/// Primary rays of `camera` through the centres of a `w × h` grid over the frame.
fn camera_rays(camera: &dyn RayGenerator, w: u32, h: u32) -> Vec<Ray> {
    let mut v = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let s = CameraSample::at_screen((x as f64 + 0.5) / w as f64, 1.0 - (y as f64 + 0.5) / h as f64);
            v.push(camera.ray(&s));
        }
    }
    v
}

#[test]
fn the_bunny_fog_is_the_general_paths_bit_for_bit_at_three_steps() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/scenes/bunny_vdb_render.toml");
    let spec = nimbus::scene::SceneSpec::from_input(&path, None).unwrap();
    let p = nimbus::scene::prepare(&spec, &mut nimbus::scene::Loader::new(), &nimbus::progress::Silent).unwrap();
    let rays = camera_rays(&p.camera, 64, 48);
    for scale in [1.0, 0.5, 2.0] {
        let st = RenderSettings { step: p.settings.step * scale, ..p.settings.clone() };
        let (lit, dark) = compare(&p.scene, &st, &rays, &format!("bunny, step × {scale}"));
        assert!(lit > 300 && dark > 100, "the bunny is seen and lit: {lit} lit, {dark} dark rays");
    }
}

/// A smooth blob (a Gaussian of density up to `peak`) on `n³` voxels, plus a few negative voxels.
fn blob(n: i32, peak: f32) -> SparseField<f32> {
    let w = Box3i::new(IVec3::ZERO, IVec3::splat(n - 1));
    let mut f = SparseField::new(w, w, 0.0f32);
    let c = n as f32 / 2.0;
    for ijk in w.iter() {
        let d = (ijk.as_vec3() + glam::Vec3::splat(0.5) - glam::Vec3::splat(c)) / (0.3 * n as f32);
        let v = peak * (-d.length_squared()).exp();
        if v > 1e-3 {
            f.set(ijk, v);
        }
    }
    f.set(IVec3::new(n / 2, n / 2, 1), -2.0);
    f
}

/// Rays from around `centre` toward random points near it (many graze the volume, some miss).
fn rays_around(centre: DVec3, radius: f64, n: usize) -> Vec<Ray> {
    (0..n)
        .map(|i| {
            let k = i as u64 * 4;
            let dir = DVec3::new(unit(k) - 0.5, unit(k + 1) - 0.5, unit(k + 2) - 0.5).normalize();
            let target = centre + DVec3::new(unit(k + 3) - 0.5, unit(k + 5) - 0.5, unit(k + 6) - 0.5) * radius;
            Ray::new(target - dir * 3.0 * radius, dir)
        })
        .collect()
}

#[test]
fn an_analytic_volume_on_a_rotated_lattice_with_point_light_emission_and_roulette_is_bit_identical() {
    let v2w = DMat4::from_scale_rotation_translation(DVec3::new(0.05, 0.04, 0.06), DQuat::from_rotation_y(0.7) * DQuat::from_rotation_x(0.3), DVec3::new(0.2, -0.1, 0.3));
    let mat = Material {
        absorption: DVec3::splat(0.8),
        scattering: DVec3::splat(6.0),
        emission: DVec3::new(0.3, 0.1, 0.05),
        phase: PhaseFunction::HenyeyGreenstein { g: 0.4 },
        ..Material::default()
    };
    let vol = VoxelVolume::new(blob(40, 3.0), v2w, mat).unwrap();
    let centre = v2w.transform_point3(DVec3::splat(20.0));
    let scene = Scene::new()
        .with_medium(vol)
        .with_light(Light::point(centre + DVec3::new(1.0, 2.5, 0.5), DVec3::new(40.0, 30.0, 20.0)).unwrap())
        .with_light(Light::distant(DVec3::new(-0.2, 1.0, 0.3), DVec3::new(1.0, 2.0, 3.0)).unwrap());
    let rays = rays_around(centre, 1.2, 3000);
    for (step, q, cut) in [(0.03, None, 1e-4), (0.011, Some(0.4), 0.05), (0.1, Some(0.8), 0.2)] {
        let st = RenderSettings { step, shadow_step: 2.5 * step, roulette: q, min_transmittance: cut, ..RenderSettings::default() };
        let (lit, dark) = compare(&scene, &st, &rays, &format!("blob, step {step}, roulette {q:?}"));
        assert!(lit > 500 && dark > 50, "{lit} lit, {dark} dark");
    }
}

#[test]
fn an_optically_thick_slab_cut_at_tau_sub_is_bit_identical() {
    // 24 × 24 × 6 voxels of density 40 (σt 400 per world unit, voxel 0.1): a piece of step 0.05
    // has optical depth 20, so it is cut into sub-pieces of depth ≤ TAU_SUB.
    let w = Box3i::new(IVec3::ZERO, IVec3::new(23, 23, 5));
    let mut f = SparseField::new(w, w, 0.0f32);
    f.fill_box(w, 40.0, true);
    f.set(IVec3::new(3, 4, 2), 0.0);
    let mat = Material { absorption: DVec3::splat(1.0), scattering: DVec3::splat(9.0), ..Material::default() };
    let vol = VoxelVolume::with_voxel_size(f, 0.1, DVec3::ZERO, mat).unwrap();
    let scene = Scene::new().with_medium(vol).with_light(Light::distant(DVec3::new(0.1, 0.2, 1.0), DVec3::splat(5.0)).unwrap());
    let rays = rays_around(DVec3::new(1.2, 1.2, 0.3), 1.0, 2000);
    for q in [None, Some(0.5)] {
        let st = RenderSettings { step: 0.05, shadow_step: 0.02, roulette: q, min_transmittance: 1e-3, ..RenderSettings::default() };
        let (lit, dark) = compare(&scene, &st, &rays, &format!("slab, roulette {q:?}"));
        assert!(lit > 200 && dark > 200, "{lit} lit, {dark} dark");
    }
}

#[test]
fn scenes_outside_the_fast_path_keep_the_general_one() {
    let vol = || VoxelVolume::with_voxel_size(blob(16, 1.0), 0.1, DVec3::ZERO, Material::default()).unwrap();
    let light = Light::distant(DVec3::Y, DVec3::ONE).unwrap();
    let st = RenderSettings::default();
    let two = Scene::new().with_medium(vol()).with_medium(vol()).with_light(light);
    let colour = Material { scattering: DVec3::new(1.0, 2.0, 3.0), ..Material::default() };
    let tinted = Scene::new().with_medium(VoxelVolume::with_voxel_size(blob(16, 1.0), 0.1, DVec3::ZERO, colour).unwrap()).with_light(light);
    let nearest = Scene::new().with_medium(vol().with_interpolation(nimbus::field::Interpolation::Nearest)).with_light(light);
    for (name, scene) in [("two volumes", &two), ("non-grey scattering", &tinted), ("nearest reads", &nearest)] {
        assert!(!Integrator::new(scene, &st).unwrap().tracer().uses_fast_fog(), "{name}");
    }
    let one = Scene::new().with_medium(vol()).with_light(light);
    let off = RenderSettings { empty_space_skipping: false, ..RenderSettings::default() };
    assert!(Integrator::new(&one, &st).unwrap().tracer().uses_fast_fog());
    assert!(!Integrator::new(&one, &off).unwrap().tracer().uses_fast_fog(), "skipping off");
}

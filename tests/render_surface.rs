//! Level sets rendered as surfaces: intersection and normals against the analytic sphere, shaders
//! against their formulas, volumes in front of surfaces, and agreement with `vdb_render`.

mod common;

use common::{nimbus, s, sphere_file, stderr};
use glam::{DMat3, DMat4, DQuat, DVec3, IVec3};
use nimbus::camera::Camera;
use nimbus::field::SparseField;
use nimbus::geom::Box3i;
use nimbus::levelset::{LevelSetGrid, sphere_level_set};
use nimbus::render::*;
use std::path::Path;
use std::process::Command;

const H: f64 = 0.025;
const CENTRE: DVec3 = DVec3::new(0.1, -0.05, 0.02);
const RADIUS: f64 = 1.0;

/// Sphere of radius 1 (40 voxels of 0.025) about `CENTRE`, bands of 3 voxels, and its matrix.
fn sphere() -> (SparseField<f32>, DMat4) {
    let ls = sphere_level_set(LevelSetGrid::openvdb(H), CENTRE, RADIUS, 3.0, 3.0).unwrap();
    let m = ls.field.mapping().voxel_to_world_matrix().unwrap();
    (ls.field, m)
}

fn sphere_surface(shader: SurfaceShader) -> LevelSetSurface {
    let (f, m) = sphere();
    LevelSetSurface::new(f, m, 0.0, shader).unwrap()
}

/// Analytic first intersection of `o + t·d` (unit d) with the sphere `(c, r)`, from outside.
fn ray_sphere(o: DVec3, d: DVec3, c: DVec3, r: f64) -> Option<f64> {
    let oc = o - c;
    let b = oc.dot(d);
    let disc = b * b - (oc.length_squared() - r * r);
    (disc >= 0.0).then(|| -b - disc.sqrt())
}

/// Distance of the line `o + t·d` from the point `c`.
fn line_distance(o: DVec3, d: DVec3, c: DVec3) -> f64 {
    let oc = c - o;
    (oc - d * oc.dot(d)).length()
}

/// Rays from `eye` through an `n × n` grid covering a square slightly wider than the sphere.
fn ray_fan(eye: DVec3, n: usize) -> Vec<Ray> {
    let mut v = Vec::new();
    for j in 0..n {
        for i in 0..n {
            let u = (i as f64 + 0.5) / n as f64 * 2.6 - 1.3;
            let w = (j as f64 + 0.5) / n as f64 * 2.6 - 1.3;
            let target = CENTRE + DVec3::new(u, w, 0.3 * u * w);
            v.push(Ray::new(eye, target - eye));
        }
    }
    v
}

#[test]
fn hits_and_normals_match_the_analytic_sphere() {
    let (field, m) = sphere();
    let shader = SurfaceShader::Matte { color: DVec3::ONE };
    let surf = LevelSetSurface::new(field, m, 0.0, shader).unwrap();
    let mut s = surf.sampler();
    let (mut worst_r, mut worst_t, mut worst_n, mut worst_phi, mut hits) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0);
    for eye in [DVec3::new(0.3, 0.2, 4.0), DVec3::new(-3.0, 2.0, -1.5)] {
        for ray in ray_fan(eye, 48) {
            let clear = line_distance(ray.origin, ray.dir, CENTRE) - RADIUS;
            let hit = s.intersect(&ray);
            if clear > 0.5 * H {
                assert!(hit.is_none(), "ray {ray:?} passes {clear} from the sphere but hit {hit:?}");
                continue;
            }
            if clear > -0.5 * H {
                continue; // silhouette: the trilinear surface may differ from the sphere here
            }
            let h = hit.unwrap_or_else(|| panic!("ray {ray:?} ({clear} inside the silhouette) missed"));
            hits += 1;
            let want = ray_sphere(ray.origin, ray.dir, CENTRE, RADIUS).unwrap();
            let n = (ray.at(want) - CENTRE).normalize();
            // Distance of the hit point from the sphere, and the ray-distance error projected on the
            // normal (an error δ off the surface moves the hit by δ/cosθ along a grazing ray).
            worst_r = worst_r.max(((h.ws_p - CENTRE).length() - RADIUS).abs() / H);
            worst_t = worst_t.max((h.t - want).abs() * -n.dot(ray.dir) / H);
            worst_phi = worst_phi.max(s.value(h.ws_p).abs() / H);
            worst_n = worst_n.max(h.ws_n.dot(n).clamp(-1.0, 1.0).acos());
        }
    }
    eprintln!(
        "{hits} hits: ||p − c| − r| ≤ {worst_r:.2e} voxel, |t − t_sphere|·cosθ ≤ {worst_t:.2e} voxel, \
         |φ(hit)| ≤ {worst_phi:.2e} voxel, normal ≤ {worst_n:.2e} rad"
    );
    assert!(hits > 2000, "{hits}");
    assert!(worst_phi < 1e-4, "refinement leaves |φ| = {worst_phi} voxel");
    assert!(worst_r < 0.01, "hit point {worst_r} voxel off the sphere");
    assert!(worst_t < 0.01, "hit distance off by {worst_t} voxel");
    assert!(worst_n < 1e-2, "normal off by {worst_n} rad");
}

#[test]
fn rays_from_inside_find_the_exit_and_bounded_rays_stop() {
    let surf = sphere_surface(SurfaceShader::Matte { color: DVec3::ONE });
    let mut s = surf.sampler();
    let mut worst = 0.0f64;
    for k in 0..200 {
        let a = k as f64 * 0.7;
        let d = DVec3::new(a.cos() * (0.3 * a).sin(), (0.3 * a).cos(), a.sin() * (0.3 * a).sin());
        let o = CENTRE + DVec3::new(0.2, -0.1, 0.3);
        let ray = Ray::new(o, d);
        let h = s.intersect(&ray).expect("a ray from inside must leave the sphere");
        // Exit point: the positive root of |o + t d − c| = r.
        let oc = o - CENTRE;
        let b = oc.dot(ray.dir);
        let want = -b + (b * b - (oc.length_squared() - RADIUS * RADIUS)).sqrt();
        worst = worst.max((h.t - want).abs() / H);
        // The outward normal points along the ray at the exit.
        assert!(h.ws_n.dot(ray.dir) > 0.0);
        // A ray ending before the surface misses it.
        assert!(s.intersect(&Ray { t_max: want - 0.1 * H, ..ray }).is_none());
    }
    eprintln!("exit hits within {worst:.2e} voxel");
    assert!(worst < 0.01, "{worst}");
}

#[test]
fn rotated_sheared_placement_hits_the_transformed_sphere() {
    // The same level set placed by rotation, uniform scale 1.5 and a translation: the surface is the
    // sphere of radius 1.5 about the transformed centre. φ keeps its stored values, so the surface
    // is told that one voxel of φ is H (with_value_voxel); a sheared, non-uniform placement only needs
    // a safe step, which the hit accuracy against a fine reference checks.
    let (field, m) = sphere();
    let place = DMat4::from_translation(DVec3::new(2.0, -1.0, 0.5))
        * DMat4::from_quat(DQuat::from_euler(glam::EulerRot::XYZ, 0.4, -0.7, 1.1))
        * DMat4::from_scale(DVec3::splat(1.5));
    let surf = LevelSetSurface::new(field.clone(), place * m, 0.0, SurfaceShader::Matte { color: DVec3::ONE })
        .unwrap()
        .with_value_voxel(H)
        .unwrap();
    let c = place.transform_point3(CENTRE);
    let mut s = surf.sampler();
    let mut worst = 0.0f64;
    let eye = c + DVec3::new(0.5, 0.3, 6.0);
    for k in 0..400 {
        let (u, v) = ((k % 20) as f64 / 19.0 - 0.5, (k / 20) as f64 / 19.0 - 0.5);
        let ray = Ray::new(eye, c + DVec3::new(2.0 * u, 2.0 * v, 0.0) - eye);
        if line_distance(ray.origin, ray.dir, c) > 1.5 - 1.5 * H {
            continue;
        }
        let h = s.intersect(&ray).expect("hit");
        let want = ray_sphere(ray.origin, ray.dir, c, 1.5).unwrap();
        let n = (ray.at(want) - c).normalize();
        worst = worst.max((h.t - want).abs() * -n.dot(ray.dir) / (1.5 * H));
        assert!(h.ws_n.dot(n) > 0.9999, "normal {:?} vs {n:?}", h.ws_n);
    }
    eprintln!("rotated/scaled sphere: |t − t_sphere|·cosθ ≤ {worst:.2e} voxel");
    assert!(worst < 0.01, "{worst}");

    // Shear and non-uniform scale: compare with a dense march of the same trilinear φ.
    let shear = DMat4::from_mat3(DMat3::from_cols(
        DVec3::new(1.0, 0.0, 0.0),
        DVec3::new(0.6, 0.5, 0.0),
        DVec3::new(0.0, 0.3, 2.0),
    ));
    let surf = LevelSetSurface::new(field, shear * m, 0.0, SurfaceShader::Matte { color: DVec3::ONE }).unwrap();
    let mut s = surf.sampler();
    let c = shear.transform_point3(CENTRE);
    let eye = c + DVec3::new(-0.4, 0.2, 7.0);
    let mut n = 0;
    for k in 0..100 {
        let (u, v) = ((k % 10) as f64 / 9.0 - 0.5, (k / 10) as f64 / 9.0 - 0.5);
        let ray = Ray::new(eye, c + DVec3::new(1.2 * u, 0.8 * v, 0.0) - eye);
        let got = s.intersect_t(&ray);
        // Reference: march in steps of 1e-3 voxel-lengths from far outside to the first sign change.
        let dt = 1e-3 * surf.min_voxel_length();
        let mut t = 4.0;
        let mut want = None;
        while t < 10.0 {
            if s.value(ray.at(t)) <= 0.0 {
                want = Some(t);
                break;
            }
            t += dt;
        }
        match (got, want) {
            (Some(g), Some(w)) => {
                assert!((g - w).abs() <= dt + 1e-9, "sheared: {g} vs {w}");
                n += 1;
            }
            (None, None) => {}
            other => panic!("sheared: {other:?}"),
        }
    }
    assert!(n > 30, "{n} sheared hits");
}

fn front_camera(w: u32, h: u32) -> Camera {
    let proj = nimbus::camera::Projection::Perspective { fov_x_deg: 40.0 };
    Camera::look_at(CENTRE + DVec3::new(0.3, 0.2, 5.0), CENTRE, DVec3::Y, proj, w as f64 / h as f64, 0.01, 100.0)
        .unwrap()
}

/// A pixel-centre ray, its analytic hit (point, normal) if any, and whether it is off the silhouette.
type PixelRay = (Ray, Option<(DVec3, DVec3)>, bool);

/// Per pixel-centre ray of a `w × h` image: the ray, the analytic hit (point, normal) or `None`,
/// and whether the ray passes more than two voxels from the silhouette.
fn analytic_pixels(cam: &Camera, w: u32, h: u32) -> Vec<PixelRay> {
    let rays = cam.clone();
    let mut v = Vec::new();
    for py in 0..h {
        for px in 0..w {
            let (sx, sy) = nimbus::camera::pixel_to_screen(px as f64, py as f64, w, h);
            let r = RayGenerator::ray(&rays, &CameraSample::at_screen(sx, sy));
            let clear = (line_distance(r.origin, r.dir, CENTRE) - RADIUS).abs() > 2.0 * H;
            let hit = ray_sphere(r.origin, r.dir, CENTRE, RADIUS).map(|t| {
                let p = r.at(t);
                (p, (p - CENTRE).normalize())
            });
            v.push((r, hit, clear));
        }
    }
    v
}

#[test]
fn shaders_match_their_formulas() {
    let (w, h) = (40, 30);
    let px = analytic_pixels(&front_camera(w, h), w, h);
    let color = DVec3::new(0.9, 0.6, 0.3);
    let to_light = DVec3::new(0.4, 0.7, 0.6).normalize();
    let e = DVec3::new(2.0, 1.5, 1.0);
    let surf = sphere_surface(SurfaceShader::Position { color });
    let (lo, hi) = surf.position_box();
    // The active voxels' centres span the band: 3 voxels beyond the radius, to within a voxel.
    for a in 0..3 {
        assert!((hi[a] - lo[a] - 2.0 * (RADIUS + 3.0 * H)).abs() <= 2.0 * H, "position box {lo} {hi}");
    }
    type Want = Box<dyn Fn(DVec3, DVec3, DVec3) -> DVec3>;
    let cases: Vec<(&str, SurfaceShader, Want, f64)> = vec![
        ("matte", SurfaceShader::Matte { color }, Box::new(move |_, _, _| color), 1e-12),
        ("normal", SurfaceShader::Normal { color }, Box::new(move |_, n, _| color * 0.5 * (n + DVec3::ONE)), 5e-4),
        ("position", SurfaceShader::Position { color }, Box::new(move |p, _, _| color * (p - lo) / (hi - lo)), 5e-4),
        ("headlight", SurfaceShader::Headlight { color }, Box::new(move |_, n, d| color * n.dot(d).abs()), 1e-3),
        (
            "diffuse",
            SurfaceShader::Diffuse { color },
            Box::new(move |_, n, _| color * e * n.dot(to_light).max(0.0)),
            1e-3,
        ),
    ];
    let st = RenderSettings::default();
    for (name, shader, want, tol) in cases {
        let (f, m) = sphere();
        let surf = LevelSetSurface::new(f, m, 0.0, shader).unwrap();
        let scene = Scene::new().with_surface(surf).with_light(Light::distant(to_light, e).unwrap());
        let integ = Integrator::new(&scene, &st).unwrap();
        let mut tr = integ.tracer();
        let (mut worst, mut hits) = (0.0f64, 0);
        for (ray, hit, clear) in &px {
            if !clear {
                continue;
            }
            let r = tr.trace(ray, 0.5, 0);
            match hit {
                None => assert!(r.radiance == DVec3::ZERO && r.alpha == 0.0, "{name}: {ray:?} misses the sphere"),
                Some((p, n)) => {
                    hits += 1;
                    assert_eq!(r.alpha, 1.0, "{name}: surfaces are opaque");
                    worst = worst.max((r.radiance - want(*p, *n, ray.dir)).abs().max_element());
                }
            }
        }
        eprintln!("{name}: {hits} pixels, max |error| {worst:.2e} (tolerance {tol:.0e})");
        assert!(hits > 300, "{hits}");
        assert!(worst < tol, "{name}: max error {worst}");
    }
}

#[test]
fn volume_in_front_of_a_surface_attenuates_it_and_adds_its_light() {
    // A homogeneous slab 0 ≤ y ≤ 1 (x, z ∈ [−2, 2]) above a matte sphere at y = −1.5, seen from
    // straight above: L = T·C + L_slab with T = exp(−σt) and L_slab the closed-form single
    // scattering of a slab lit from above (back-scattering: cosθ = −1), the sphere lit through it
    // is not involved (matte).
    let sigma_s = DVec3::new(0.8, 1.0, 1.2);
    let sigma_a = DVec3::new(0.2, 0.1, 0.3);
    let e = DVec3::new(1.0, 0.5, 2.0);
    let mat = Material { absorption: sigma_a, scattering: sigma_s, ..Material::default() };
    let b = Box3i::from_res(IVec3::new(32, 8, 32));
    let mut f = SparseField::new(b, b, 0.0f32);
    f.fill_box(b, 1.0, true);
    // Nearest reads: a slab with sharp faces, as the closed form assumes.
    let slab = VoxelVolume::with_voxel_size(f, 0.125, DVec3::new(-2.0, 0.0, -2.0), mat).unwrap().with_interpolation(nimbus::field::Interpolation::Nearest);
    let ls = sphere_level_set(LevelSetGrid::openvdb(H), DVec3::new(0.0, -1.5, 0.0), 0.4, 3.0, 3.0).unwrap();
    let m = ls.field.mapping().voxel_to_world_matrix().unwrap();
    let color = DVec3::new(0.3, 0.6, 0.9);
    let surf = LevelSetSurface::new(ls.field, m, 0.0, SurfaceShader::Matte { color }).unwrap();
    let scene = Scene::new().with_medium(slab).with_surface(surf).with_light(Light::distant(DVec3::Y, e).unwrap());
    let st = sigma_s + sigma_a;
    let p = PhaseFunction::Isotropic.eval(-1.0);
    let l_slab = sigma_s * p * e * (DVec3::ONE - (-2.0 * st).exp()) / (2.0 * st);
    let t = (-st).exp();
    let s = RenderSettings { step: 0.01, shadow_step: 0.02, min_transmittance: 1e-6, ..RenderSettings::default() };
    let integ = Integrator::new(&scene, &s).unwrap();
    let mut tr = integ.tracer();
    for x in [0.0, 0.1, -0.2] {
        let r = tr.trace(&Ray::new(DVec3::new(x, 3.0, 0.05), DVec3::NEG_Y), 0.37, 1);
        let want = t * color + l_slab;
        eprintln!("slab over matte sphere at x = {x}: {:?} want {want:?}", r.radiance);
        // The slab's own second-order step error is ~3e-5 of L_slab at Δ = 0.01.
        assert!((r.radiance - want).abs().max_element() < 1e-4 * l_slab.max_element(), "{:?} vs {want:?}", r.radiance);
        assert!((r.alpha - 1.0).abs() < 1e-12, "alpha {}", r.alpha);
        assert!((r.transmittance - t).abs().max_element() < 1e-9);
        // Beside the sphere only the slab is seen.
        let r = tr.trace(&Ray::new(DVec3::new(x + 1.0, 3.0, 0.05), DVec3::NEG_Y), 0.37, 1);
        assert!(
            (r.radiance - l_slab).abs().max_element() < 1e-4 * l_slab.max_element(),
            "{:?} vs {l_slab:?}",
            r.radiance
        );
        assert!((r.alpha - (1.0 - (t.x + t.y + t.z) / 3.0)).abs() < 1e-9);
    }
}

#[test]
fn volumes_and_surfaces_shadow_a_diffuse_surface() {
    // A diffuse sphere lit from straight above: the top point gets color·E. An absorbing slab above
    // multiplies the light by exp(−σa·1); a second sphere between the light and the hit blackens it.
    let sphere_at = |c: DVec3, r: f64, shader| {
        let ls = sphere_level_set(LevelSetGrid::openvdb(H), c, r, 3.0, 3.0).unwrap();
        let m = ls.field.mapping().voxel_to_world_matrix().unwrap();
        LevelSetSurface::new(ls.field, m, 0.0, shader).unwrap()
    };
    let color = DVec3::new(0.5, 0.25, 1.0);
    let e = DVec3::splat(2.0);
    let light = Light::distant(DVec3::Y, e).unwrap();
    let diffuse = SurfaceShader::Diffuse { color };
    let top = Ray::new(DVec3::new(0.0, 5.0, 0.0), DVec3::NEG_Y);
    let s = RenderSettings { step: 0.01, shadow_step: 0.01, ..RenderSettings::default() };
    let trace = |scene: &Scene| Integrator::new(scene, &s).unwrap().tracer().trace(&top, 0.5, 0).radiance;

    let lit = trace(&Scene::new().with_surface(sphere_at(DVec3::ZERO, 0.5, diffuse)).with_light(light));
    assert!((lit - color * e).abs().max_element() < 1e-4, "{lit:?}");

    // An absorbing slab 1 ≤ y ≤ 2 above the sphere, seen by a horizontal ray at y = 0.3 that never
    // enters the slab: the hit (x = −0.4, n = (−0.8, 0.6, 0)) is lit through exactly one unit of it.
    let sigma = DVec3::new(0.5, 1.0, 2.0);
    let b = Box3i::from_res(IVec3::new(16, 8, 16));
    let mut f = SparseField::new(b, b, 0.0f32);
    f.fill_box(b, 1.0, true);
    let mat = Material { absorption: sigma, scattering: DVec3::ZERO, ..Material::default() };
    let slab = VoxelVolume::with_voxel_size(f, 0.125, DVec3::new(-1.0, 1.0, -1.0), mat).unwrap();
    let side = Ray::new(DVec3::new(-3.0, 0.3, 0.0), DVec3::X);
    let scene = Scene::new().with_surface(sphere_at(DVec3::ZERO, 0.5, diffuse)).with_medium(slab).with_light(light);
    let integ = Integrator::new(&scene, &s).unwrap();
    let r = integ.tracer().trace(&side, 0.5, 0);
    let want = color * e * 0.6 * (-sigma).exp();
    eprintln!("diffuse under an absorbing slab: {:?} want {want:?}", r.radiance);
    assert!((r.radiance - want).abs().max_element() < 2e-3 * want.max_element(), "{:?} vs {want:?}", r.radiance);
    assert_eq!(r.alpha, 1.0);

    let blocker = sphere_at(DVec3::new(-0.4, 2.0, 0.0), 0.3, SurfaceShader::Matte { color: DVec3::ONE });
    let scene = Scene::new().with_surface(sphere_at(DVec3::ZERO, 0.5, diffuse)).with_surface(blocker).with_light(light);
    let r = Integrator::new(&scene, &s).unwrap().tracer().trace(&side, 0.5, 0);
    assert_eq!(r.radiance, DVec3::ZERO, "the hit is in the blocker's shadow");
    assert_eq!(r.alpha, 1.0);
}

#[test]
fn bad_isovalue_and_colour_are_errors() {
    let (f, m) = sphere();
    let bg = f.background() as f64;
    assert!(LevelSetSurface::new(f.clone(), m, bg, SurfaceShader::Matte { color: DVec3::ONE }).is_err());
    assert!(LevelSetSurface::new(f.clone(), m, f64::NAN, SurfaceShader::Matte { color: DVec3::ONE }).is_err());
    assert!(
        LevelSetSurface::new(f.clone(), m, 0.0, SurfaceShader::Matte { color: DVec3::new(1.0, -1.0, 0.0) }).is_err()
    );
    assert!(LevelSetSurface::new(f, DMat4::ZERO, 0.0, SurfaceShader::Matte { color: DVec3::ONE }).is_err());
    assert!(SurfaceShader::from_name("phong", DVec3::ONE).is_err());
}

// ---------------------------------------------------------------------------------------------
// Command line and vdb_render.

/// Width, height and RGBA pixels (row 0 at the top) of an image.
type Exr = (usize, usize, Vec<[f32; 4]>);

/// Width, height and RGBA pixels (row 0 at the top) of an EXR.
fn read_exr(p: &Path) -> Exr {
    use exr::prelude::*;
    let img = read_first_rgba_layer_from_file(
        p,
        |res, _| (res.width(), res.height(), vec![[0f32; 4]; res.width() * res.height()]),
        |(w, _, px), pos, (r, g, b, a): (f32, f32, f32, f32)| px[pos.y() * *w + pos.x()] = [r, g, b, a],
    )
    .expect("read exr");
    img.layer_data.channel_data.pixels
}

#[test]
fn cli_renders_level_sets_as_surfaces_or_fog() {
    let dir = tempfile::tempdir().unwrap();
    let ls = sphere_file(dir.path(), "ls.vdb");
    let exr = dir.path().join("n.exr");
    let cam = ["--translate", "0,0,4", "--fov", "40", "--res", "32x24"];
    let mut a = vec!["render", s(&ls), "-o", s(&exr), "--shader", "normal"];
    a.extend(cam);
    let o = nimbus(&a);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("surface"), "{}", stderr(&o));
    let img = read_exr(&exr);
    // Centre pixel: the sphere faces the camera, n ≈ +z → rgb ≈ (0.5, 0.5, 1), opaque.
    let c = img.2[12 * 32 + 16];
    assert!((c[0] - 0.5).abs() < 0.05 && (c[1] - 0.5).abs() < 0.05 && c[2] > 0.98 && c[3] == 1.0, "{c:?}");
    assert_eq!(img.2[0], [0.0; 4], "corner misses");

    let fog = dir.path().join("f.exr");
    let mut a = vec!["render", s(&ls), "-o", s(&fog), "--as-fog"];
    a.extend(cam);
    let o = nimbus(&a);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("fog"), "{}", stderr(&o));
    let c = read_exr(&fog).2[12 * 32 + 16];
    assert!(c[3] > 0.5 && c[3] < 1.0, "fog is translucent: {c:?}");

    let bad = dir.path().join("bad.exr");
    let o = nimbus(&["render", s(&ls), "-o", s(&bad), "--shader", "foo"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("foo") && stderr(&o).contains("matte"), "{}", stderr(&o));
    assert!(!bad.exists());
    let o = nimbus(&["render", s(&ls), "-o", s(&bad), "--isovalue", "5"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("isovalue"), "{}", stderr(&o));
    assert!(!bad.exists());
}

#[test]
fn scene_keys_select_shader_colour_isovalue_and_fog() {
    let dir = tempfile::tempdir().unwrap();
    sphere_file(dir.path(), "ls.vdb");
    let scene = dir.path().join("s.toml");
    std::fs::write(
        &scene,
        r#"
[camera]
projection = "ortho"
frame = 4.0
translate = [0.0, 0.0, 4.0]

[[volume]]
file = "ls.vdb"
shader = "matte"
color = [0.2, 0.4, 0.8]
isovalue = 0.05
translate = [-0.8, 0.0, 0.0]

[[volume]]
file = "ls.vdb"
render_as = "fog"
translate = [1.4, 0.0, 0.0]
scale = 0.5

[render]
res = [64, 24]
"#,
    )
    .unwrap();
    let exr = dir.path().join("s.exr");
    let o = nimbus(&["render", s(&scene), "-o", s(&exr)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let img = read_exr(&exr);
    // Orthographic, 16 pixels per world unit, x = −2 at the left edge, row 12 through y ≈ 0.
    let left = img.2[12 * 64 + 19];
    assert_eq!(left, [0.2, 0.4, 0.8, 1.0], "matte colour");
    let right = img.2[12 * 64 + 54];
    assert!(right[3] > 0.1 && right[3] < 1.0, "fog {right:?}");
    // isovalue 0.05 (the band is 0.103) grows the sphere from radius 1 to 1.05: 2.1 · 16 = 33.6
    // opaque pixel centres (r = 1: 32).
    let width = (0..44).filter(|&x| img.2[12 * 64 + x][3] == 1.0).count();
    assert!((33..=34).contains(&width), "surface width {width} pixels");

    // A bad shader name in the scene names the volume.
    std::fs::write(&scene, "[[volume]]\nfile = \"ls.vdb\"\nshader = \"glossy\"\n").unwrap();
    let o = nimbus(&["render", s(&scene), "-o", s(&exr), "--res", "8x8"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("glossy") && stderr(&o).contains("ls.vdb"), "{}", stderr(&o));
    // render_as = "surface" on a fog volume is an error naming the grid.
    common::vdb_tool(dir.path(), &["-quiet", "-sphere", "r=1.0", "d=16", "-ls2fog", "name=fog", "-o", "fog.vdb"]);
    std::fs::write(&scene, "[[volume]]\nfile = \"fog.vdb\"\nrender_as = \"surface\"\n").unwrap();
    let o = nimbus(&["render", s(&scene), "-o", s(&exr), "--res", "8x8"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("not a level set"), "{}", stderr(&o));
}

/// Render `vdb` with `vdb_render -shader vdb_shader` and nimbus `--shader shader`, same camera.
fn both(dir: &Path, vdb: &Path, vdb_shader: &str, shader: &str, cam: &[&str]) -> (Exr, Exr) {
    let v = dir.join(format!("vdb_{vdb_shader}.exr"));
    let n = dir.join(format!("nimbus_{shader}.exr"));
    let mut a = vec![s(vdb), s(&v), "-shader", vdb_shader];
    a.extend(cam.iter().map(|c| if c.starts_with("--") { &c[1..] } else { c }));
    let o = Command::new("vdb_render").args(&a).output().expect("vdb_render must be installed");
    assert!(o.status.success(), "vdb_render {a:?}: {}", stderr(&o));
    let mut a = vec!["render", s(vdb), "-o", s(&n), "--shader", shader, "--samples", "4"];
    a.extend(cam);
    let o = nimbus(&a);
    assert!(o.status.success(), "{}", stderr(&o));
    (read_exr(&v), read_exr(&n))
}

#[test]
fn agrees_with_vdb_render() {
    let dir = tempfile::tempdir().unwrap();
    let ls = sphere_file(dir.path(), "ls.vdb");
    let cam = ["--translate", "0.3,0.2,4", "--rotate", "-3,4,0", "--fov", "40", "--res", "64x48"];
    // nimbus averages 4×4 jittered samples; vdb_render shoots one ray through each pixel centre.
    // nimbus's headlight is vdb_render's diffuse.
    for (vdb_shader, shader, rmse_tol) in [
        ("normal", "normal", 0.01),
        ("position", "position", 2e-3),
        ("matte", "matte", 1e-6),
        ("diffuse", "headlight", 0.01),
    ] {
        let (v, n) = both(dir.path(), &ls, vdb_shader, shader, &cam);
        assert_eq!((v.0, v.1), (n.0, n.1));
        // vdb_render's alpha is 1 everywhere (even on misses): its coverage is "any colour";
        // nimbus's is alpha ≥ 1/2 (the pixel centre is more likely covered than not).
        let cov_v = |p: &[f32; 4]| p[0] + p[1] + p[2] > 0.0;
        let (mut differ, mut sum2, mut count) = (0, 0.0f64, 0);
        for (a, b) in v.2.iter().zip(&n.2) {
            if cov_v(a) != (b[3] >= 0.5) {
                differ += 1;
            }
            // Colours compared where both are fully covered (nimbus alpha 1: no silhouette in the pixel).
            if cov_v(a) && b[3] == 1.0 {
                for k in 0..3 {
                    sum2 += ((a[k] - b[k]) as f64).powi(2);
                }
                count += 3;
            }
        }
        let covered = v.2.iter().filter(|p| cov_v(p)).count();
        let edge = n.2.iter().filter(|p| p[3] > 0.0 && p[3] < 1.0).count();
        let rmse = (sum2 / count as f64).sqrt();
        eprintln!(
            "{vdb_shader}/{shader}: {covered} covered, {edge} silhouette pixels, {differ} differ in coverage, \
             RGB RMSE {rmse:.2e} over {} interior pixels",
            count / 3
        );
        assert!(covered > 500, "{covered}");
        assert!(differ * 10 < edge, "{shader}: {differ} of {edge} silhouette pixels differ in coverage");
        assert!(rmse < rmse_tol, "{shader}: RMSE {rmse}");
    }
}

//! Render-time motion blur (issue 12): shutter times, object motion, camera motion, deformation
//! blur from velocity grids, exact skipping with deformation, lighting with motion, bad input.

use glam::{DMat4, DQuat, DVec2, DVec3, IVec3, Vec3};
use nimbus::field::{Interpolation, SparseField};
use nimbus::geom::Box3i;
use nimbus::grid::{Grid, GridClass};
use nimbus::mapping::{Mapping, MatrixMapping};
use nimbus::render::*;
use nimbus::scene::{ChannelRef, Loader, SceneSpec, VolumeKeySpec, VolumeSpec, prepare};
use std::sync::Mutex;

mod common;
use common::{nimbus, s, stderr};

const VOXEL: f64 = 0.1;
const SIGMA: f64 = 2.0;
/// Box side (8 voxels of 0.1) and its x displacement over the shutter [0, 0.5] frame.
const SIDE: f64 = 0.8;
const SHIFT: f64 = 0.5;
const SHUTTER: [f64; 2] = [0.0, 0.5];
const FPS: f64 = 24.0;

fn absorber() -> Material {
    Material { absorption: DVec3::splat(SIGMA), scattering: DVec3::ZERO, ..Material::default() }
}

/// A unit-density box of 8³ voxels at the origin (voxel 0.1), with `pad` empty voxels around it in
/// its data window.
fn box_field(pad: i32) -> SparseField<f32> {
    let w = Box3i::new(IVec3::splat(-pad), IVec3::splat(7 + pad));
    let mut f = SparseField::new(w, w, 0.0);
    f.fill_box(Box3i::new(IVec3::ZERO, IVec3::splat(7)), 1.0, true);
    f
}

/// A constant velocity field `v` over the box field's window (and as background).
fn const_velocity(pad: i32, v: Vec3) -> SparseField<Vec3> {
    let w = Box3i::new(IVec3::splat(-pad), IVec3::splat(7 + pad));
    let mut f = SparseField::new(w, w, v);
    f.fill_box(w, v, true);
    f
}

/// Velocity (world units per second) that moves the box by SHIFT over the shutter.
fn box_velocity() -> Vec3 {
    Vec3::new((SHIFT / SHUTTER[1] * FPS) as f32, 0.0, 0.0)
}

const W: u32 = 36;
const H: u32 = 6;
/// The camera's frame: x ∈ [X0, X0 + FW], y ∈ [0.25, 0.55] (inside the box in y).
const X0: f64 = -0.2;
const FW: f64 = 1.8;

fn ortho_at(x_offset: f64) -> nimbus::camera::Camera {
    let fh = FW * H as f64 / W as f64;
    nimbus::camera::Camera::orthographic(DVec3::new(X0 + 0.5 * FW + x_offset, 0.4, 3.0), DVec3::NEG_Z, DVec3::Y, FW, fh).unwrap()
}

fn settings(n: u32) -> RenderSettings {
    RenderSettings {
        width: W,
        height: H,
        samples_per_axis: n,
        step: 0.05,
        shadow_step: 0.05,
        min_transmittance: 1e-6,
        shutter: SHUTTER,
        ..RenderSettings::default()
    }
}

/// Closed form: the pixel column's alpha averaged over the pixel and the shutter, for the box
/// `[x, x + SIDE]` translating from x = 0 to x = SHIFT at constant speed.
fn expected_column(px: u32) -> f64 {
    let full = 1.0 - (-SIGMA * SIDE).exp();
    let pw = FW / W as f64;
    let (a, b) = (X0 + px as f64 * pw, X0 + (px + 1) as f64 * pw);
    let n = 20000;
    let mut cover = 0.0;
    for k in 0..n {
        let s = SHIFT * (k as f64 + 0.5) / n as f64;
        cover += ((b.min(s + SIDE) - a.max(s)).max(0.0)) / pw;
    }
    full * cover / n as f64
}

/// Mean alpha of each pixel column.
fn columns(img: &Image) -> Vec<f64> {
    (0..W).map(|x| (0..H).map(|y| img.pixels[(y * W + x) as usize][3] as f64).sum::<f64>() / H as f64).collect()
}

fn assert_matches_closed_form(img: &Image, what: &str) {
    let cols = columns(img);
    let mut worst: f64 = 0.0;
    for (x, c) in cols.iter().enumerate() {
        let want = expected_column(x as u32);
        worst = worst.max((c - want).abs());
        assert!((c - want).abs() < 0.02, "{what}: column {x} alpha {c} want {want} (time average of stationary boxes)");
    }
    // The blur is real: some column is strictly between empty and full.
    let full = 1.0 - (-SIGMA * SIDE).exp();
    assert!(cols.iter().any(|c| *c > 0.2 * full && *c < 0.8 * full), "{what}: no partial column: {cols:?}");
    eprintln!("{what}: worst column error {worst:.4}");
}

#[test]
fn translating_box_by_velocity_grid_is_the_time_average() {
    // The density's window is the box, read with nearest interpolation (sharp faces, as the
    // closed form's box has; trilinear reads would fall to the background over the voxel
    // straddling each face); the velocity's window is larger.
    let vol = VoxelVolume::with_voxel_size(box_field(0), VOXEL, DVec3::ZERO, absorber())
        .unwrap()
        .with_interpolation(Interpolation::Nearest)
        .with_deformation(const_velocity(8, box_velocity()), Deformation { layout: VelocityLayout::CellCentred, fps: FPS, shutter: SHUTTER })
        .unwrap();
    assert!(vol.has_occupancy());
    let scene = Scene::new().with_medium(vol);
    let img = render(&scene, &ortho_at(0.0), &settings(12)).unwrap();
    assert_matches_closed_form(&img, "velocity grid");
    // A staggered constant field is the same field.
    let vol = VoxelVolume::with_voxel_size(box_field(0), VOXEL, DVec3::ZERO, absorber())
        .unwrap()
        .with_interpolation(Interpolation::Nearest)
        .with_deformation(const_velocity(8, box_velocity()), Deformation { layout: VelocityLayout::Staggered, fps: FPS, shutter: SHUTTER })
        .unwrap();
    let simg = render(&Scene::new().with_medium(vol), &ortho_at(0.0), &settings(12)).unwrap();
    assert_eq!(img.pixels, simg.pixels);
}

#[test]
fn translating_box_by_object_motion_is_the_time_average() {
    let keys = MotionKeys::new(vec![
        (0.0, Xform::IDENTITY),
        (SHUTTER[1], Xform { translate: DVec3::new(SHIFT, 0.0, 0.0), ..Xform::IDENTITY }),
    ])
    .unwrap();
    let vol = VoxelVolume::with_voxel_size(box_field(0), VOXEL, DVec3::ZERO, absorber()).unwrap().with_interpolation(Interpolation::Nearest).with_motion(keys);
    let (lo, hi) = vol.world_bounds().unwrap();
    assert!(lo.x <= 0.0 && hi.x >= SIDE + SHIFT, "swept bounds {lo} {hi}");
    let img = render(&Scene::new().with_medium(vol), &ortho_at(0.0), &settings(12)).unwrap();
    assert_matches_closed_form(&img, "object motion");
}

#[test]
fn camera_moving_the_opposite_way_gives_the_same_blur() {
    let vol = VoxelVolume::with_voxel_size(box_field(0), VOXEL, DVec3::ZERO, absorber()).unwrap().with_interpolation(Interpolation::Nearest);
    let cam = ortho_at(0.0);
    let moved = ortho_at(-SHIFT);
    let cam = cam.clone().with_motion(&[(0.0, cam.camera_to_world()), (SHUTTER[1], moved.camera_to_world())]).unwrap();
    let img = render(&Scene::new().with_medium(vol), &cam, &settings(12)).unwrap();
    assert_matches_closed_form(&img, "camera motion");
}

#[test]
fn zero_velocity_and_zero_length_shutter_are_bit_identical_to_unblurred() {
    let plain = VoxelVolume::with_voxel_size(box_field(8), VOXEL, DVec3::ZERO, absorber()).unwrap();
    let still = render(&Scene::new().with_medium(plain), &ortho_at(0.0), &RenderSettings { shutter: [0.0, 0.0], ..settings(3) }).unwrap();
    // Zero velocity, open shutter.
    let zero = VoxelVolume::with_voxel_size(box_field(8), VOXEL, DVec3::ZERO, absorber())
        .unwrap()
        .with_deformation(const_velocity(8, Vec3::ZERO), Deformation { layout: VelocityLayout::CellCentred, fps: FPS, shutter: SHUTTER })
        .unwrap();
    assert_eq!(zero.deformation_reach(), DVec3::ZERO);
    let a = render(&Scene::new().with_medium(zero), &ortho_at(0.0), &settings(3)).unwrap();
    assert_eq!(common_bits(&a), common_bits(&still));
    // A real velocity, zero-length shutter at frame 0.
    let moving = VoxelVolume::with_voxel_size(box_field(8), VOXEL, DVec3::ZERO, absorber())
        .unwrap()
        .with_deformation(const_velocity(8, box_velocity()), Deformation { layout: VelocityLayout::CellCentred, fps: FPS, shutter: [0.0, 0.0] })
        .unwrap();
    let b = render(&Scene::new().with_medium(moving), &ortho_at(0.0), &RenderSettings { shutter: [0.0, 0.0], ..settings(3) }).unwrap();
    assert_eq!(common_bits(&b), common_bits(&still));
    // And the same through the scene layer (velocity channel, `[shutter]` closed or absent).
    let img = |shutter: Option<[f64; 2]>, v: Option<Vec3>| {
        let mut spec = box_scene(v.map(|v| (v, GridClass::Unknown)));
        if let Some([o, c]) = shutter {
            (spec.shutter.open, spec.shutter.close) = (Some(o), Some(c));
        }
        let p = prepare(&spec, &mut Loader::new(), &nimbus::progress::Silent).unwrap();
        common_bits(&render(&p.scene, &p.camera, &p.settings).unwrap())
    };
    let base = img(None, None);
    assert_eq!(img(Some([0.0, 0.5]), Some(Vec3::ZERO)), base);
    assert_eq!(img(Some([0.0, 0.0]), Some(box_velocity())), base);
    assert_ne!(img(Some([0.0, 0.5]), Some(box_velocity())), base, "a real velocity with an open shutter blurs");
}

fn common_bits(i: &Image) -> Vec<[u32; 4]> {
    i.pixels.iter().map(|p| p.map(f32::to_bits)).collect()
}

/// Scene of the box (in-memory grids, uniform voxel 0.1 mapping) with an optional velocity
/// channel `v` of the given class; orthographic camera over the frame.
fn box_scene(v: Option<(Vec3, GridClass)>) -> SceneSpec {
    let map = |e: Box3i| Mapping::Matrix(MatrixMapping::uniform(VOXEL, DVec3::ZERO, e));
    let mut d = box_field(0);
    d.set_mapping(map(d.extents()));
    let mut grids = vec![Grid::float("density", GridClass::FogVolume, d)];
    if let Some((v, class)) = v {
        let mut f = const_velocity(8, v);
        f.set_mapping(map(f.extents()));
        grids.push(Grid::vec3("v", class, f));
    }
    let has_v = grids.len() > 1;
    let mut vs = VolumeSpec::from_grids(grids, Some("density".into()));
    if has_v {
        vs.channels.velocity = Some(ChannelRef::Name("v".into()));
    }
    vs.material.absorb = Some(DVec3::splat(SIGMA));
    vs.material.scatter = Some(DVec3::ZERO);
    vs.interpolation = Some(Interpolation::Nearest);
    let mut spec = SceneSpec { volumes: vec![vs], ..SceneSpec::default() };
    spec.render.res = Some([W, H]);
    spec.render.samples = Some(3);
    spec.render.step = Some(0.05);
    spec.camera.projection = Some(nimbus::scene::ProjectionKind::Ortho);
    spec.camera.frame = Some(FW);
    spec.camera.translate = Some(DVec3::new(X0 + 0.5 * FW, 0.4, 3.0));
    spec.camera.near = Some(0.0);
    spec
}

/// A linear velocity field `v_x = a·x` (world units per second at world x) over a 24³ window,
/// stored cell-centred or staggered (x component at the voxel's lower x face).
fn linear_velocity(a: f32, staggered: bool) -> SparseField<Vec3> {
    let w = Box3i::new(IVec3::splat(-8), IVec3::splat(15));
    let mut f = SparseField::new(w, w, Vec3::ZERO);
    for ijk in w.iter() {
        let x = (ijk.x as f32 + if staggered { 0.0 } else { 0.5 }) * VOXEL as f32;
        f.set(ijk, Vec3::new(a * x, 0.0, 0.0));
    }
    f.set_mapping(Mapping::Matrix(MatrixMapping::uniform(VOXEL, DVec3::ZERO, w)));
    f
}

#[test]
fn staggered_velocity_is_read_at_the_face_centres() {
    // The same linear field written both ways gives the same image (trilinear reads are exact on
    // linear data); misreading the staggered layout shifts the velocity by half a voxel.
    let render_with = |staggered: bool, class: GridClass| {
        let mut spec = box_scene(None);
        spec.volumes[0].grids.push(std::sync::Arc::new(Grid::vec3("v", class, linear_velocity(10.0, staggered)).into()));
        spec.volumes[0].channels.velocity = Some(ChannelRef::Name("v".into()));
        (spec.shutter.open, spec.shutter.close) = (Some(0.0), Some(0.5));
        let p = prepare(&spec, &mut Loader::new(), &nimbus::progress::Silent).unwrap();
        render(&p.scene, &p.camera, &p.settings).unwrap()
    };
    let cell = render_with(false, GridClass::Unknown);
    let stag = render_with(true, GridClass::Staggered);
    let wrong = render_with(true, GridClass::Unknown);
    let diff = |a: &Image, b: &Image| a.pixels.iter().zip(&b.pixels).map(|(p, q)| (p[3] - q[3]).abs()).fold(0.0f32, f32::max);
    assert!(diff(&cell, &stag) < 1e-4, "staggered vs cell-centred: {}", diff(&cell, &stag));
    assert!(diff(&cell, &wrong) > 1e-3, "reading the staggered values as cell-centred must differ: {}", diff(&cell, &wrong));
}

/// Sparse blobs in a 64³ window with a rotating velocity field about the window's z axis.
fn swirl_volume(shutter: [f64; 2], material: Material) -> VoxelVolume {
    let w = Box3i::new(IVec3::ZERO, IVec3::splat(63));
    let mut d = SparseField::new(w, w, 0.0f32);
    for (c, r) in [(IVec3::new(44, 32, 32), 5), (IVec3::new(20, 24, 30), 4), (IVec3::new(32, 50, 36), 3)] {
        for ijk in Box3i::new(c - IVec3::splat(r), c + IVec3::splat(r)).iter() {
            let q = (ijk - c).as_dvec3().length() / r as f64;
            if q < 1.0 {
                d.set(ijk, (1.0 - q * q) as f32);
            }
        }
    }
    let mut v = SparseField::new(w, w, Vec3::ZERO);
    let h = 1.0 / 64.0;
    for ijk in w.iter() {
        let p = (ijk.as_dvec3() + 0.5 - 32.0) * h;
        // ω = 2π/s about z: a quarter turn in 1/4 s.
        let om = 2.0 * std::f64::consts::PI;
        v.set(ijk, Vec3::new((-om * p.y) as f32, (om * p.x) as f32, 0.0));
    }
    VoxelVolume::with_voxel_size(d, h, DVec3::splat(-0.5), material)
        .unwrap()
        .with_deformation(v, Deformation { layout: VelocityLayout::CellCentred, fps: FPS, shutter })
        .unwrap()
}

#[test]
fn skipping_on_and_off_give_the_same_image_with_deformation_blur() {
    let shutter = [-2.0, 2.0];
    let mat = Material { absorption: DVec3::splat(4.0), scattering: DVec3::splat(8.0), ..Material::default() };
    let vol = swirl_volume(shutter, mat);
    assert!(vol.has_occupancy());
    // The blobs sweep several occupancy cells (8 voxels) over the shutter.
    assert!(vol.deformation_reach().max_element() > 8.0, "reach {}", vol.deformation_reach());
    let scene = Scene::new().with_medium(vol).with_light(Light::distant(DVec3::new(0.3, 0.8, 0.5), DVec3::splat(2.0)).unwrap());
    let cam = nimbus::camera::Camera::perspective(DVec3::new(0.3, 0.2, 2.0), DVec3::ZERO, DVec3::Y, 40.0, 1.0).unwrap();
    let st = RenderSettings { width: 32, height: 32, samples_per_axis: 2, step: 1.0 / 64.0, shadow_step: 2.0 / 64.0, shutter, ..RenderSettings::default() };
    let on = render(&scene, &cam, &st).unwrap();
    let off = render(&scene, &cam, &RenderSettings { empty_space_skipping: false, ..st.clone() }).unwrap();
    assert!(on.pixels.iter().any(|p| p[3] > 0.05));
    assert_eq!(common_bits(&on), common_bits(&off));
}

/// A ray generator recording every sample's time by pixel.
struct Recorder(Mutex<Vec<(u32, f64)>>, u32, u32);

impl RayGenerator for Recorder {
    fn ray(&self, s: &CameraSample) -> Ray {
        let (px, py) = ((s.film.x * self.1 as f64) as u32, ((1.0 - s.film.y) * self.2 as f64) as u32);
        self.0.lock().unwrap().push((py * self.1 + px, s.time));
        Ray::new(DVec3::new(0.0, 0.0, 10.0), DVec3::Z).at_time(s.time)
    }
}

#[test]
fn sample_times_are_stratified_per_pixel_and_deterministic() {
    let (w, h, n) = (5u32, 3u32, 4u32);
    let scene = Scene::new().with_medium(VoxelVolume::with_voxel_size(box_field(0), VOXEL, DVec3::ZERO, absorber()).unwrap().with_interpolation(Interpolation::Nearest));
    let st = RenderSettings { width: w, height: h, samples_per_axis: n, shutter: [1.0, 3.0], tile_size: 2, ..RenderSettings::default() };
    let rec = Recorder(Mutex::new(Vec::new()), w, h);
    render(&scene, &rec, &st).unwrap();
    // The first ray is the renderer's own check of the camera's centre.
    let times = rec.0.into_inner().unwrap().split_off(1);
    assert_eq!(times.len(), (w * h * n * n) as usize);
    for p in 0..w * h {
        let mut strata: Vec<u32> = times.iter().filter(|t| t.0 == p).map(|t| ((t.1 - 1.0) / 2.0 * (n * n) as f64).floor() as u32).collect();
        strata.sort();
        assert_eq!(strata, (0..n * n).collect::<Vec<_>>(), "pixel {p}: one sample per time stratum");
    }
    assert!(times.iter().all(|t| (1.0..=3.0).contains(&t.1)));
    // Permutations are bijections for any size.
    for l in [1u32, 2, 3, 7, 16, 100, 1000] {
        let mut v: Vec<u32> = (0..l).map(|i| permute(i, l, 0xBEEF)).collect();
        v.sort();
        assert_eq!(v, (0..l).collect::<Vec<_>>());
    }
    assert_eq!(sample_time(2.0, 2.0, 5, 16, 99, 0.7), 2.0);
    // One thread or two, the same blurred image.
    let vol = || swirl_volume([0.0, 1.0], absorber());
    let scene = Scene::new().with_medium(vol());
    let cam = nimbus::camera::Camera::perspective(DVec3::new(0.0, 0.0, 2.0), DVec3::ZERO, DVec3::Y, 40.0, 1.0).unwrap();
    let st = RenderSettings { width: 16, height: 16, samples_per_axis: 2, step: 1.0 / 64.0, shutter: [0.0, 1.0], ..RenderSettings::default() };
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(|| render(&scene, &cam, &st).unwrap());
    let two = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap().install(|| render(&scene, &cam, &st).unwrap());
    assert_eq!(common_bits(&one), common_bits(&two));
}

#[test]
fn motion_keys_interpolate_without_shear() {
    let a = Xform::from_trs_degrees(DVec3::ZERO, DVec3::ZERO, DVec3::ONE);
    let b = Xform::from_trs_degrees(DVec3::new(2.0, 0.0, 0.0), DVec3::new(0.0, 0.0, 90.0), DVec3::new(3.0, 1.0, 1.0));
    let k = MotionKeys::new(vec![(0.0, a), (2.0, b)]).unwrap();
    let mid = k.at(1.0);
    assert!((mid.translate - DVec3::new(1.0, 0.0, 0.0)).length() < 1e-12);
    assert!((mid.scale - DVec3::new(2.0, 1.0, 1.0)).length() < 1e-12);
    let angle = mid.rotate.angle_between(DQuat::IDENTITY);
    assert!((angle - std::f64::consts::FRAC_PI_4).abs() < 1e-12, "slerp half-way: {angle}");
    // No shear: the linear part's columns are orthogonal.
    let m = k.matrix_at(1.0);
    let (x, y, z) = (m.x_axis.truncate(), m.y_axis.truncate(), m.z_axis.truncate());
    assert!(x.dot(y).abs() < 1e-12 && y.dot(z).abs() < 1e-12 && x.dot(z).abs() < 1e-12);
    // Held still outside the keys; the keys themselves are exact.
    assert_eq!(k.at(-5.0), a);
    assert_eq!(k.at(7.0), b);
    assert!((k.matrix_at(2.0) - b.matrix()).abs().to_cols_array().iter().all(|v| *v < 1e-15));
    // The camera interpolates its poses the same way.
    let c0 = nimbus::camera::Camera::perspective(DVec3::ZERO, DVec3::NEG_Z, DVec3::Y, 40.0, 1.0).unwrap();
    let c1 = DMat4::from_rotation_translation(DQuat::from_rotation_y(std::f64::consts::FRAC_PI_2), DVec3::new(0.0, 4.0, 0.0));
    let mc = c0.clone().with_motion(&[(0.0, c0.camera_to_world()), (1.0, c1)]).unwrap();
    let half = mc.at_time(0.5);
    assert!((half.ws_position() - DVec3::new(0.0, 2.0, 0.0)).length() < 1e-12);
    let dir = half.ws_view_dir();
    let want = DVec3::new(-(std::f64::consts::FRAC_PI_4).sin(), 0.0, -(std::f64::consts::FRAC_PI_4).cos());
    assert!((dir - want).length() < 1e-12, "{dir} vs {want}");
    let r = RayGenerator::ray(&mc, &CameraSample { film: DVec2::splat(0.5), lens: DVec2::splat(0.5), time: 0.5 });
    assert!((r.dir - want).length() < 1e-12 && r.time == 0.5);
}

#[test]
fn bad_motion_keys_are_refused() {
    let x = Xform::IDENTITY;
    let msg = |keys: Vec<(f64, Xform)>| MotionKeys::new(keys).unwrap_err().to_string();
    assert!(msg(vec![(0.0, x)]).contains("at least two"));
    assert!(msg(vec![(0.0, x), (f64::NAN, x)]).contains("finite"));
    assert!(msg(vec![(0.0, x), (f64::INFINITY, x)]).contains("finite"));
    assert!(msg(vec![(1.0, x), (1.0, x)]).contains("later"));
    assert!(msg(vec![(1.0, x), (0.0, x)]).contains("later"));
    assert!(msg(vec![(0.0, x), (1.0, Xform { scale: DVec3::new(0.0, 1.0, 1.0), ..x })]).contains("non-zero"));
    assert!(msg(vec![(0.0, x), (1.0, Xform { scale: DVec3::new(-1.0, 1.0, 1.0), ..x })]).contains("changes sign"));
    assert!(msg(vec![(0.0, x), (1.0, Xform { translate: DVec3::new(f64::NAN, 0.0, 0.0), ..x })]).contains("finite"));
    // Huge but finite keys are accepted, and the render refuses the unreachable scene instead.
    let far = MotionKeys::new(vec![(0.0, x), (1.0, Xform { translate: DVec3::splat(1e300), ..x })]).unwrap();
    let vol = VoxelVolume::with_voxel_size(box_field(0), VOXEL, DVec3::ZERO, absorber()).unwrap().with_interpolation(Interpolation::Nearest).with_motion(far);
    assert!(render(&Scene::new().with_medium(vol), &ortho_at(0.0), &settings(1)).is_err());
    // Camera keys.
    let c = ortho_at(0.0);
    let m = c.camera_to_world();
    assert!(c.clone().with_motion(&[(0.0, m)]).unwrap_err().to_string().contains("at least two"));
    assert!(c.clone().with_motion(&[(0.0, m), (f64::NAN, m)]).is_err());
    assert!(c.clone().with_motion(&[(0.0, m), (1.0, m * DMat4::from_scale(DVec3::splat(2.0)))]).is_err());
}

#[test]
fn bad_velocity_input_is_refused_clearly() {
    let prep = |spec: &SceneSpec| prepare(spec, &mut Loader::new(), &nimbus::progress::Silent).map(|_| ()).map_err(|e| e.to_string());
    let open = |mut s: SceneSpec| {
        (s.shutter.open, s.shutter.close) = (Some(0.0), Some(0.5));
        s
    };
    // Not a vec3 grid.
    let mut spec = open(box_scene(None));
    spec.volumes[0].channels.velocity = Some(ChannelRef::Name("density".into()));
    let e = prep(&spec).unwrap_err();
    assert!(e.contains("velocity channel grid 'density' is float, not vec3s"), "{e}");
    // Another transform: refused (not resampled).
    let mut spec = open(box_scene(None));
    let mut f = const_velocity(8, box_velocity());
    f.set_mapping(Mapping::Matrix(MatrixMapping::uniform(0.2, DVec3::ZERO, f.extents())));
    spec.volumes[0].grids.push(std::sync::Arc::new(Grid::vec3("v", GridClass::Unknown, f).into()));
    spec.volumes[0].channels.velocity = Some(ChannelRef::Name("v".into()));
    let e = prep(&spec).unwrap_err();
    assert!(e.contains("another transform") && e.contains("'v'"), "{e}");
    // NaN and infinite velocities.
    for bad in [f32::NAN, f32::INFINITY] {
        let e = prep(&open(box_scene(Some((Vec3::new(bad, 0.0, 0.0), GridClass::Unknown))))).unwrap_err();
        assert!(e.contains("non-finite") && e.contains("'v'"), "{bad}: {e}");
    }
    // Shutter close < open, non-finite shutters, bad frame rates.
    let mut spec = box_scene(Some((box_velocity(), GridClass::Unknown)));
    (spec.shutter.open, spec.shutter.close) = (Some(1.0), Some(0.5));
    let e = prep(&spec).unwrap_err();
    assert!(e.contains("[shutter] close = 0.5 is before open = 1"), "{e}");
    for (o, c) in [(f64::NAN, 0.0), (0.0, f64::INFINITY), (f64::NEG_INFINITY, 0.0)] {
        (spec.shutter.open, spec.shutter.close) = (Some(o), Some(c));
        assert!(prep(&spec).unwrap_err().contains("must be finite"));
    }
    (spec.shutter.open, spec.shutter.close) = (Some(0.0), Some(0.5));
    for fps in [0.0, -24.0, f64::NAN, f64::INFINITY, 1e300] {
        spec.shutter.fps = Some(fps);
        let e = prep(&spec).unwrap_err();
        assert!(e.contains("fps") && e.contains("e.g. 24"), "fps {fps}: {e}");
    }
    // A tiny frame rate makes the displacement absurd: refused, naming the grid.
    spec.shutter.fps = Some(1e-300);
    let e = prep(&spec).unwrap_err();
    assert!(e.contains("more than 1e9 voxels") && e.contains("'v'"), "{e}");
    // A huge but finite shutter without velocity renders; with it, it is refused.
    spec.shutter.fps = None;
    (spec.shutter.open, spec.shutter.close) = (Some(-1e300), Some(1e300));
    assert!(prep(&spec).unwrap_err().contains("more than 1e9 voxels"));
    let mut still = box_scene(None);
    (still.shutter.open, still.shutter.close) = (Some(-1e300), Some(1e300));
    prep(&still).unwrap();
    // Centred shutters: [0, 0.5] centred is [−0.25, 0.25].
    let mut c = box_scene(None);
    (c.shutter.open, c.shutter.close, c.shutter.centered) = (Some(0.0), Some(0.5), Some(true));
    let p = prepare(&c, &mut Loader::new(), &nimbus::progress::Silent).unwrap();
    assert_eq!(p.settings.shutter, [-0.25, 0.25]);
}

#[test]
fn scene_motion_keys_parse_render_and_refuse() {
    let text = r#"
        [shutter]
        open = 0.0
        close = 0.5
        fps = 24
        [[camera.motion]]
        time = 0.0
        [[camera.motion]]
        time = 0.5
        translate = [0.1, 0.4, 3.0]
    "#;
    let mut spec = SceneSpec::parse(text, std::path::Path::new("motion.toml")).unwrap();
    assert_eq!(spec.camera.motion.len(), 2);
    let b = box_scene(None);
    spec.volumes = b.volumes;
    spec.render = b.render;
    spec.camera = nimbus::scene::CameraSpec { motion: spec.camera.motion.clone(), ..b.camera };
    let p = prepare(&spec, &mut Loader::new(), &nimbus::progress::Silent).unwrap();
    assert!(p.camera.is_moving());
    assert_eq!(p.camera.motion_times(), vec![0.0, 0.5]);
    // Volume keys: the box translating by SHIFT matches the closed form through the scene layer.
    let mut spec = box_scene(None);
    (spec.shutter.open, spec.shutter.close) = (Some(0.0), Some(0.5));
    spec.render.samples = Some(12);
    spec.volumes[0].motion = vec![
        VolumeKeySpec { time: 0.0, ..VolumeKeySpec::default() },
        VolumeKeySpec { time: 0.5, translate: Some(DVec3::new(SHIFT, 0.0, 0.0)), ..VolumeKeySpec::default() },
    ];
    let p = prepare(&spec, &mut Loader::new(), &nimbus::progress::Silent).unwrap();
    assert_matches_closed_form(&render(&p.scene, &p.camera, &p.settings).unwrap(), "scene object motion");
    // Bad keys name the volume and the problem.
    spec.volumes[0].motion.truncate(1);
    let e = prepare(&spec, &mut Loader::new(), &nimbus::progress::Silent).map(|_| ()).unwrap_err().to_string();
    assert!(e.contains("[[volume.motion]]") && e.contains("at least two"), "{e}");
    spec.volumes[0].motion.push(VolumeKeySpec { time: f64::NAN, ..VolumeKeySpec::default() });
    let e = prepare(&spec, &mut Loader::new(), &nimbus::progress::Silent).map(|_| ()).unwrap_err().to_string();
    assert!(e.contains("finite"), "{e}");
    let bad = SceneSpec::parse("[[volume]]\nfile = \"a.vdb\"\n[[volume.motion]]\ntime = 0\nspin = 3\n", std::path::Path::new("m.toml")).unwrap_err().to_string();
    assert!(bad.contains("spin") && bad.contains("m.toml"), "{bad}");
}

/// Mean absolute difference of the RGB of two images relative to the reference's mean.
fn rel_error(a: &Image, reference: &Image) -> f64 {
    let (mut d, mut s) = (0.0, 0.0);
    for (p, q) in a.pixels.iter().zip(&reference.pixels) {
        for c in 0..3 {
            d += (p[c] - q[c]).abs() as f64;
            s += q[c].abs() as f64;
        }
    }
    d / s.max(1e-30)
}

#[test]
fn precomputed_lighting_with_motion_is_close_to_brute_force() {
    // Built at the shutter's centre: the error against brute force grows with the motion. Shutters:
    // closed, a 180° shutter (the swirl turns 7.5°), and an extreme one (a quarter turn).
    let mat = Material { absorption: DVec3::splat(2.0), scattering: DVec3::splat(12.0), ..Material::default() };
    let cam = nimbus::camera::Camera::perspective(DVec3::new(0.0, 0.3, 2.0), DVec3::ZERO, DVec3::Y, 40.0, 1.0).unwrap();
    let light = Light::distant(DVec3::new(0.6, 0.7, 0.2), DVec3::splat(3.0)).unwrap();
    let mut errs = Vec::new();
    for shutter in [[0.0, 0.0], [-0.25, 0.25], [-3.0, 3.0]] {
        let st = RenderSettings { width: 24, height: 24, samples_per_axis: 2, step: 1.0 / 64.0, shadow_step: 1.0 / 64.0, shutter, ..RenderSettings::default() };
        let img = |strategy: LightingStrategy| {
            let mut scene = Scene::new().with_medium(swirl_volume(shutter, mat)).with_light(light);
            scene.set_lighting(0, strategy);
            render(&scene, &cam, &st).unwrap()
        };
        let brute = img(LightingStrategy::BruteForce);
        let voxel = rel_error(&img(LightingStrategy::Voxelized { scale: 1.0 }), &brute);
        let dsm = rel_error(&img(LightingStrategy::DeepShadowMap { resolution: 256, tolerance: 0.002 }), &brute);
        eprintln!("shutter {shutter:?}: voxelized {voxel:.4}, dsm {dsm:.4} mean relative error vs brute force");
        errs.push((voxel, dsm));
    }
    let ((v0, d0), (v1, d1), (v2, d2)) = (errs[0], errs[1], errs[2]);
    assert!(v0 < 0.02 && d0 < 0.02, "static: voxel {v0}, dsm {d0}");
    assert!(v1 < 0.05 && d1 < 0.05, "180° shutter: voxel {v1}, dsm {d1}");
    assert!(v2 < 0.35 && d2 < 0.35, "quarter turn: voxel {v2}, dsm {d2}");
    // The error is the motion's: it grows with the shutter.
    assert!(v2 > v1 && d2 > d1);
}

#[test]
fn cli_motion_flags_at_their_edges() {
    let dir = tempfile::tempdir().unwrap();
    let fog = common::fog_file(dir.path(), "fog.vdb");
    let out = dir.path().join("m.exr");
    // Good: a centred shutter with a frame rate (no velocity: nothing moves, the flags are accepted).
    let o = nimbus(&["render", s(&fog), "-o", s(&out), "--res", "8x6", "--shutter", "0,0.5", "--shutter-centered", "--fps", "30"]);
    assert!(o.status.success(), "{}", stderr(&o));
    // Bad frame rates and shutters: exit 2, the flag named, nothing written.
    std::fs::remove_file(&out).unwrap();
    for (flag, value, needle) in [
        ("--fps", "0", "--fps 0"),
        ("--fps", "-24", "--fps -24"),
        ("--fps", "nan", "--fps NaN"),
        ("--fps", "inf", "--fps inf"),
        ("--fps", "1e300", "--fps 1e300"),
        ("--shutter", "1,0", "close ≥ open"),
        ("--shutter", "nan,1", "close ≥ open"),
    ] {
        let o = nimbus(&["render", s(&fog), "-o", s(&out), "--res", "8x6", flag, value]);
        assert_eq!(o.status.code(), Some(2), "{flag} {value}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{flag} {value}: {}", stderr(&o));
        assert!(!out.exists());
    }
}

//! The scene layer and the render contracts: crops that stitch, film passes, volumes that keep
//! their mapping (frustum grids), spatially varying channels, the loader's cache, internal errors.

mod common;

use common::{nimbus, s, stderr};
use glam::{DVec3, IVec3, Vec3};
use nimbus::camera::{Camera, Projection};
use nimbus::field::{Interpolation, SparseField};
use nimbus::geom::{Box3i, disc_to_cont3};
use nimbus::grid::{Grid, GridClass};
use nimbus::mapping::{FrustumMapping, Mapping, ZDistribution};
use nimbus::render::*;
use nimbus::scene::{ChannelRef, Loader, RenderJob, SceneSpec, VolumeSpec, prepare};

/// A smooth blob of density in `[0, 2]³` sampled at voxel centres of an `n³` grid of edge 2/n.
fn blob(n: i32) -> SparseField<f32> {
    let b = Box3i::from_res(IVec3::splat(n));
    let mut f = SparseField::new(b, b, 0.0f32);
    let h = 2.0 / n as f64;
    for ijk in b.iter() {
        let p = disc_to_cont3(ijk) * h;
        f.set(ijk, (2.0 * (-(p - DVec3::new(1.0, 1.1, 0.9)).length_squared() / 0.3).exp()) as f32);
    }
    f
}

fn blob_scene() -> Scene {
    let mat = Material { absorption: DVec3::splat(0.5), scattering: DVec3::new(2.0, 3.0, 4.0), emission: DVec3::new(0.1, 0.0, 0.2), ..Material::default() };
    Scene::new()
        .with_medium(VoxelVolume::with_voxel_size(blob(24), 2.0 / 24.0, DVec3::ZERO, mat).unwrap())
        .with_light(Light::distant(DVec3::new(0.3, 0.8, 0.4), DVec3::splat(3.0)).unwrap())
        .with_light(Light::point(DVec3::new(-1.0, 2.0, 3.0), DVec3::new(4.0, 2.0, 1.0)).unwrap())
}

fn blob_camera(aspect: f64) -> Camera {
    Camera::look_at(DVec3::new(1.0, 1.0, 5.0), DVec3::ONE, DVec3::Y, Projection::Perspective { fov_x_deg: 35.0 }, aspect, 0.1, 100.0).unwrap()
}

fn blob_settings(w: u32, h: u32) -> RenderSettings {
    RenderSettings { width: w, height: h, samples_per_axis: 2, step: 0.05, shadow_step: 0.1, roulette: Some(0.5), min_transmittance: 0.05, tile_size: 8, ..RenderSettings::default() }
}

#[test]
fn crops_stitch_bit_identically_into_the_full_frame() {
    let (w, h) = (37, 29);
    let scene = blob_scene();
    let cam = blob_camera(w as f64 / h as f64);
    let full = render(&scene, &cam, &blob_settings(w, h)).unwrap();
    assert!(full.pixels.iter().any(|p| p[3] > 0.1), "the blob is in view");
    let mut stitched = Image::new(w, h);
    // Windows that do not line up with the tiles (8 px) and have odd sizes.
    for (x0, y0, x1, y1) in [(0, 0, 13, 11), (13, 0, 37, 11), (0, 11, 5, 29), (5, 11, 37, 29)] {
        let st = RenderSettings { crop: Some(PixelWindow { x0, y0, x1, y1 }), ..blob_settings(w, h) };
        let img = render(&scene, &cam, &st).unwrap();
        assert_eq!((img.width, img.height), (x1 - x0, y1 - y0));
        for y in y0..y1 {
            for x in x0..x1 {
                stitched.pixels[(y * w + x) as usize] = img.pixel(x - x0, y - y0);
            }
        }
    }
    let bits = |i: &Image| i.pixels.iter().flat_map(|p| p.map(f32::to_bits)).collect::<Vec<_>>();
    assert_eq!(bits(&stitched), bits(&full));
    // A crop outside the frame or empty is an error naming the frame.
    for c in [PixelWindow { x0: 0, y0: 0, x1: 38, y1: 5 }, PixelWindow { x0: 4, y0: 3, x1: 4, y1: 9 }] {
        let e = render(&scene, &cam, &RenderSettings { crop: Some(c), ..blob_settings(w, h) }).unwrap_err().to_string();
        assert!(e.contains("37x29"), "{e}");
    }
}

#[test]
fn passes_leave_rgba_unchanged_and_add_up() {
    let (w, h) = (24, 18);
    let scene = blob_scene();
    let cam = blob_camera(w as f64 / h as f64);
    let plain = render(&scene, &cam, &blob_settings(w, h)).unwrap();
    let st = RenderSettings { passes: vec![Pass::Depth, Pass::Alpha, Pass::Light(0), Pass::Light(1)], ..blob_settings(w, h) };
    let (film, _) = render_film(&scene, &cam, &st, None, &nimbus::progress::Silent).unwrap();
    assert_eq!(film.image, plain, "asking for passes changes nothing in RGBA");
    let alpha = &film.pass(Pass::Alpha).unwrap().data;
    let (l0, l1) = (&film.pass(Pass::Light(0)).unwrap().data, &film.pass(Pass::Light(1)).unwrap().data);
    let depth = &film.pass(Pass::Depth).unwrap().data;
    let mut lit = 0;
    for (i, p) in plain.pixels.iter().enumerate() {
        assert_eq!(alpha[i], p[3]);
        // RGB = per-light scattering + emission; where alpha is small, emission is small too.
        for c in 0..3 {
            let sum = l0[3 * i + c] as f64 + l1[3 * i + c] as f64;
            assert!(sum <= p[c] as f64 * (1.0 + 1e-5) + 1e-7, "pixel {i} c{c}: lights {sum} > rgb {}", p[c]);
        }
        if p[3] > 0.5 {
            lit += 1;
            let sum: f64 = (0..3).map(|c| (l0[3 * i + c] + l1[3 * i + c]) as f64).sum();
            assert!(sum > 0.5 * (p[0] + p[1] + p[2]) as f64, "pixel {i}: lights carry most of the radiance");
            // The blob lies 3.4..4.6 world units in front of the camera.
            assert!(depth[i] > 2.9 && depth[i] < 4.6, "depth {}", depth[i]);
        }
        if p[3] == 0.0 {
            assert_eq!(depth[i], f32::INFINITY);
        }
    }
    assert!(lit > 20, "{lit} opaque pixels");
    // A pass naming a light the scene lacks is refused.
    let bad = RenderSettings { passes: vec![Pass::Light(2)], ..blob_settings(w, h) };
    assert!(render_film(&scene, &cam, &bad, None, &nimbus::progress::Silent).unwrap_err().to_string().contains("light3"));
}

#[test]
fn depth_pass_finds_the_front_of_a_slab() {
    // Absorbing slab z ∈ [0, 1.6] seen along −Z from z = 5 (orthographic): depth of 1 % opacity is
    // 5 − 1.6 + (−ln 0.99)/σ.
    let sigma = 2.0;
    let b = Box3i::from_res(IVec3::splat(16));
    // Nearest reads: a slab with sharp faces (trilinear reads ramp over the voxel straddling each).
    let vol = VoxelVolume::with_voxel_size(SparseField::new(b, b, 1.0f32), 0.1, DVec3::ZERO, Material { absorption: DVec3::splat(sigma), scattering: DVec3::ZERO, ..Material::default() })
        .unwrap()
        .with_interpolation(Interpolation::Nearest);
    let scene = Scene::new().with_medium(vol);
    let cam = Camera::orthographic(DVec3::new(0.8, 0.8, 5.0), DVec3::NEG_Z, DVec3::Y, 1.0, 1.0).unwrap();
    let st = RenderSettings { width: 4, height: 4, step: 0.01, passes: vec![Pass::Depth], ..RenderSettings::default() };
    let (film, _) = render_film(&scene, &cam, &st, None, &nimbus::progress::Silent).unwrap();
    let want = 5.0 - 1.6 + -(0.99f64.ln()) / sigma;
    for d in &film.pass(Pass::Depth).unwrap().data {
        assert!((*d as f64 - want).abs() < 1e-4, "depth {d} vs {want}");
    }
}

/// Slab of 32 × 8 × 32 voxels of 0.125 (x, z ∈ [0, 4], y ∈ [0, 1]) lit from straight above, seen
/// straight down: single scattering per column is σs·p·E·(1 − exp(−2σt·H))/(2σt) (tests/render.rs).
#[test]
fn colour_and_emission_channels_vary_in_space() {
    let b = Box3i::from_res(IVec3::new(32, 8, 32));
    let density = SparseField::new(b, b, 1.0f32);
    let mut color = SparseField::new(b, b, Vec3::ONE);
    let mut emis = SparseField::new(b, b, 0.0f32);
    let (red, blue) = (Vec3::new(1.0, 0.3, 0.1), Vec3::new(0.1, 0.4, 1.0));
    for ijk in b.iter() {
        color.set(ijk, if ijk.x < 16 { red } else { blue });
        emis.set(ijk, if ijk.x < 16 { 0.5 } else { 2.0 });
    }
    let (sigma_a, sigma_s, e) = (DVec3::new(0.2, 0.1, 0.3), DVec3::splat(1.5), DVec3::new(1.0, 0.5, 2.0));
    let phase = PhaseFunction::henyey_greenstein(0.3).unwrap();
    let mat = Material { absorption: sigma_a, scattering: sigma_s, phase, ..Material::default() };
    let vol = VoxelVolume::with_voxel_size(density.clone(), 0.125, DVec3::ZERO, mat).unwrap().with_color_grid(color).unwrap().with_interpolation(Interpolation::Nearest);
    let scene = Scene::new().with_medium(vol).with_light(Light::distant(DVec3::Y, e).unwrap());
    let s = RenderSettings { step: 0.002, shadow_step: 0.002, ..RenderSettings::default() };
    let integ = Integrator::new(&scene, &s).unwrap();
    for (x, c) in [(1.0, red), (3.0, blue)] {
        let ss = sigma_s * c.as_dvec3();
        let st = sigma_a + ss;
        let want = ss * phase.eval(-1.0) * e * (DVec3::ONE - (-2.0 * st).exp()) / (2.0 * st);
        let r = integ.tracer().trace(&Ray::new(DVec3::new(x, 3.0, 2.0), DVec3::NEG_Y), 0.5, 1);
        let err = ((r.radiance - want).abs() / want).max_element();
        assert!(err < 1e-4, "x {x}: {} vs {want} (rel {err})", r.radiance);
    }
    // Emission channel: weight 0.5 on the left, 2 on the right, absorber σ: L = e·w/σ·(1 − e^(−σL)).
    let sigma = DVec3::new(0.5, 1.0, 2.0);
    let mat = Material { absorption: sigma, scattering: DVec3::ZERO, emission: DVec3::new(1.0, 2.0, 3.0), ..Material::default() };
    let vol = VoxelVolume::with_voxel_size(density, 0.125, DVec3::ZERO, mat).unwrap().with_emission_grid(emis).with_interpolation(Interpolation::Nearest);
    let scene = Scene::new().with_medium(vol);
    let integ = Integrator::new(&scene, &RenderSettings { step: 0.05, ..RenderSettings::default() }).unwrap();
    for (x, w) in [(1.0, 0.5), (3.0, 2.0)] {
        let want = mat.emission * w / sigma * (DVec3::ONE - (-sigma * 1.0).exp());
        let r = integ.tracer().trace(&Ray::new(DVec3::new(x, 3.0, 2.0), DVec3::NEG_Y), 0.5, 1);
        assert!(((r.radiance - want).abs() / want).max_element() < 1e-6, "x {x}: {} vs {want}", r.radiance);
    }
}

/// The density of a smooth blob at world point `p`, below 1e-3 outside the camera's frustum (so
/// shadow rays that leave the frustum grid see the same medium as on the linear grids).
fn world_blob(p: DVec3) -> f32 {
    (3.0 * (-(p - DVec3::new(0.0, 0.0, -6.0)).length_squared() / 0.3).exp()) as f32
}

/// A camera-frustum grid of `world_blob`: 48 × 36 × 64 voxels between depths 3 and 9.
fn frustum_grid(z: ZDistribution) -> SparseField<f32> {
    let cam = Camera::look_at(DVec3::ZERO, DVec3::NEG_Z, DVec3::Y, Projection::Perspective { fov_x_deg: 40.0 }, 4.0 / 3.0, 3.0, 9.0).unwrap();
    let ext = Box3i::from_res(IVec3::new(48, 36, 64));
    let m = FrustumMapping::new(&cam, ext, z).unwrap();
    let mut f = SparseField::new(ext, ext, 0.0f32);
    for ijk in ext.iter() {
        f.set(ijk, world_blob(m.voxel_to_world(disc_to_cont3(ijk))));
    }
    f.set_mapping(Mapping::Frustum(m));
    f
}

/// The same blob on a linear grid of voxel `h` over [−3, 3] × [−3, 3] × [−9, −3].
fn linear_grid(h: f64) -> SparseField<f32> {
    let n = (6.0 / h).round() as i32;
    let ext = Box3i::from_res(IVec3::splat(n));
    let mut f = SparseField::new(ext, ext, 0.0f32);
    let origin = DVec3::new(-3.0, -3.0, -9.0);
    for ijk in ext.iter() {
        f.set(ijk, world_blob(origin + disc_to_cont3(ijk) * h));
    }
    f.set_mapping(Mapping::Matrix(nimbus::mapping::MatrixMapping::uniform(h, origin, ext)));
    f
}

fn grid_file(dir: &std::path::Path, name: &str, f: SparseField<f32>) -> std::path::PathBuf {
    let p = dir.join(name);
    nimbus::vdb::write_file(&p, &[Grid::float("density", GridClass::FogVolume, f)], nimbus::vdb::WriteOptions::default()).unwrap();
    p
}

#[test]
fn frustum_grids_render_like_the_same_data_on_a_linear_grid() {
    let dir = tempfile::tempdir().unwrap();
    let mut out = Vec::new();
    for (name, f) in [
        ("frustum.vdb", frustum_grid(ZDistribution::Uniform)),
        ("linear_fine.vdb", linear_grid(0.05)),
        ("linear_coarse.vdb", linear_grid(0.2)),
    ] {
        let path = grid_file(dir.path(), name, f);
        let exr = dir.path().join(format!("{name}.exr"));
        // Same camera, same world-unit coefficients and steps for all three.
        let o = nimbus(&[
            "render", s(&path), "-o", s(&exr), "--res", "64x48", "--translate", "0,0,0", "--lookat", "0,0,-1", "--fov", "40",
            "--absorb", "0.3,0.3,0.3", "--scatter", "1.5,1.5,1.5", "--step", "0.02", "--shadow-step", "0.06",
        ]);
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        out.push(common::read_rgba(&exr));
    }
    let rmse = |a: &[[f32; 4]], b: &[[f32; 4]]| {
        (a.iter().zip(b).map(|(p, q)| (0..4).map(|c| ((p[c] - q[c]) as f64).powi(2)).sum::<f64>()).sum::<f64>() / (4 * a.len()) as f64).sqrt()
    };
    let alpha: f64 = out[0].iter().map(|p| p[3] as f64).sum::<f64>() / out[0].len() as f64;
    let (frustum_vs_fine, coarse_vs_fine) = (rmse(&out[0], &out[1]), rmse(&out[2], &out[1]));
    eprintln!("mean alpha {alpha:.3}; RMSE frustum vs fine linear {frustum_vs_fine:.2e}, coarse linear vs fine {coarse_vs_fine:.2e}");
    assert!(alpha > 0.1, "the blob is in view ({alpha})");
    // The frustum grid's voxels (0.04–0.17 wide) sit between the two linear grids: its error is
    // the resampling error of that resolution, below the 0.2-voxel grid's.
    assert!(frustum_vs_fine < coarse_vs_fine && frustum_vs_fine < 5e-3, "frustum {frustum_vs_fine:.2e}, coarse {coarse_vs_fine:.2e}");
}

#[test]
fn in_memory_volumes_and_channels_from_other_files() {
    let dir = tempfile::tempdir().unwrap();
    let density = linear_grid(0.2);
    let mut tint = SparseField::new(density.extents(), density.data_window(), Vec3::ONE);
    tint.fill_box(density.data_window(), Vec3::new(1.0, 0.2, 0.2), true);
    tint.set_mapping(density.mapping().clone());
    let tint_file = dir.path().join("tint.vdb");
    nimbus::vdb::write_file(&tint_file, &[Grid::vec3("Cd", GridClass::Unknown, tint)], nimbus::vdb::WriteOptions::default()).unwrap();
    let mut spec = SceneSpec { volumes: vec![VolumeSpec::from_grids(vec![Grid::float("density", GridClass::FogVolume, density)], None)], ..SceneSpec::default() };
    spec.render.res = Some([16, 12]);
    spec.camera.translate = Some(DVec3::ZERO);
    spec.camera.lookat = Some(DVec3::new(0.0, 0.0, -1.0));
    let mut loader = Loader::new();
    let plain = prepare(&spec, &mut loader, &nimbus::progress::Silent).unwrap();
    let img = render(&plain.scene, &plain.camera, &plain.settings).unwrap();
    spec.volumes[0].channels.color = Some(ChannelRef::InFile { file: tint_file.clone(), grid: "Cd".into() });
    let tinted = prepare(&spec, &mut loader, &nimbus::progress::Silent).unwrap();
    let timg = render(&tinted.scene, &tinted.camera, &tinted.settings).unwrap();
    let sum = |i: &Image, c: usize| i.pixels.iter().map(|p| p[c] as f64).sum::<f64>();
    let (g_over_r, tinted_g_over_r) = (sum(&img, 1) / sum(&img, 0), sum(&timg, 1) / sum(&timg, 0));
    assert!(sum(&img, 0) > 0.0 && tinted_g_over_r < 0.8 * g_over_r && tinted_g_over_r > 0.2 * g_over_r, "the red tint shows (between the thick-medium albedo ratio and the thin-medium 0.2): G/R {g_over_r} → {tinted_g_over_r}");
    // A second preparation reads nothing again; a wrong channel type is an error naming it.
    let reads = loader.reads();
    prepare(&spec, &mut loader, &nimbus::progress::Silent).unwrap();
    assert_eq!(loader.reads(), reads);
    spec.volumes[0].channels.color = None;
    spec.volumes[0].channels.emission = Some(ChannelRef::InFile { file: tint_file, grid: "Cd".into() });
    let e = prepare(&spec, &mut loader, &nimbus::progress::Silent).err().unwrap().to_string();
    assert!(e.contains("emission channel grid 'Cd' is vec3s, not float"), "{e}");
    // Unknown grid of an in-memory source.
    spec.volumes[0].channels.emission = Some(ChannelRef::Name("heat".into()));
    let e = prepare(&spec, &mut loader, &nimbus::progress::Silent).err().unwrap().to_string();
    assert!(e.contains("in-memory grids") && e.contains("heat"), "{e}");
}

#[test]
fn loader_reads_each_grid_once_across_volumes() {
    let scene = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/scenes/two_bunnies.toml");
    let mut spec = SceneSpec::load(&scene).unwrap();
    spec.render.res = Some([8, 4]);
    let mut loader = Loader::new();
    let job = RenderJob::new(spec, tempfile::tempdir().unwrap().path().join("x.exr"));
    let p = prepare(&job.spec, &mut loader, &nimbus::progress::Silent).unwrap();
    assert_eq!(p.scene.media.len(), 2);
    assert_eq!(loader.reads(), 1, "two volumes of one grid read it once");
    prepare(&job.spec, &mut loader, &nimbus::progress::Silent).unwrap();
    assert_eq!(loader.reads(), 1, "a second render reads nothing");
}

#[test]
fn cli_crop_pass_and_shutter_flags() {
    let dir = tempfile::tempdir().unwrap();
    let fog = common::fog_file(dir.path(), "fog.vdb");
    let exr = dir.path().join("crop.exr");
    let o = nimbus(&["render", s(&fog), "-o", s(&exr), "--res", "32x24", "--crop", "8,4,20,16", "--pass", "depth", "--pass", "light1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("rendered 12x12"), "{}", stderr(&o));
    let img = exr::prelude::read_all_flat_layers_from_file(&exr).unwrap();
    let layer = &img.layer_data[0];
    assert_eq!((layer.size.0, layer.size.1), (12, 12));
    assert_eq!((layer.attributes.layer_position.0, layer.attributes.layer_position.1), (8, 4));
    assert_eq!((img.attributes.display_window.size.0, img.attributes.display_window.size.1), (32, 24));
    let names: Vec<String> = layer.channel_data.list.iter().map(|c| c.name.to_string()).collect();
    for n in ["A", "B", "G", "R", "Z", "light1.R", "light1.G", "light1.B"] {
        assert!(names.iter().any(|x| x == n), "{n} in {names:?}");
    }
    // Bad values: the crop outside the frame, an unknown pass, a reversed shutter; nothing written.
    for (flag, value, needle) in [("--crop", "0,0,40,10", "32x24"), ("--pass", "normals", "pass 'normals'"), ("--shutter", "1,0", "close ≥ open")] {
        let out = dir.path().join("bad.exr");
        let o = nimbus(&["render", s(&fog), "-o", s(&out), "--res", "32x24", flag, value]);
        assert!(!o.status.success() && stderr(&o).contains(needle), "{flag} {value}: {}", stderr(&o));
        assert!(!out.exists());
    }
}

#[test]
fn a_panic_is_an_internal_error_with_its_own_exit_code() {
    let dir = tempfile::tempdir().unwrap();
    let fog = common::fog_file(dir.path(), "fog.vdb");
    let out = dir.path().join("x.exr");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_nimbus"))
        .args(["render", s(&fog), "-o", s(&out)])
        .env("NIMBUS_TEST_PANIC", "1")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    assert!(stderr(&o).contains("nimbus: internal error:"), "{}", stderr(&o));
    // A user error is exit code 2.
    let o = nimbus(&["render", s(&dir.path().join("missing.vdb")), "-o", s(&out)]);
    assert_eq!(o.status.code(), Some(2));
}

/// One sample as the sink saw it: pixel, sample index, weight, pieces.
type Seen = (u32, u32, u32, f64, Vec<Segment>);

/// Collects every sample's pieces.
struct Collect(std::sync::Mutex<Vec<Seen>>);

impl SampleSink for Collect {
    fn sample(&self, px: u32, py: u32, index: u32, weight: f64, _ray: &Ray, segments: &[Segment]) {
        self.0.lock().unwrap().push((px, py, index, weight, segments.to_vec()));
    }
}

#[test]
fn the_sample_sink_gets_pieces_that_composite_to_the_pixel() {
    let (w, h) = (12, 9);
    let scene = blob_scene();
    let cam = blob_camera(w as f64 / h as f64);
    // No roulette: the pieces' own transmittances then multiply to the ray's.
    let st = RenderSettings { roulette: None, min_transmittance: 1e-4, ..blob_settings(w, h) };
    let sink = Collect(Default::default());
    let (film, _) = render_film(&scene, &cam, &st, Some(&sink), &nimbus::progress::Silent).unwrap();
    let got = sink.0.into_inner().unwrap();
    assert_eq!(got.len(), (w * h * 4) as usize, "every sample of every pixel");
    let mut per_pixel = vec![DVec3::ZERO; (w * h) as usize];
    let mut deep = 0;
    for (px, py, _, weight, segs) in &got {
        // Front to back: L = Σ T_before · radiance_i with T_before the product of the pieces in front.
        let mut t = DVec3::ONE;
        let mut l = DVec3::ZERO;
        let mut last = f64::NEG_INFINITY;
        for sg in segs {
            assert!(sg.t0 >= last && sg.t1 >= sg.t0, "pieces in ray order");
            last = sg.t1;
            l += t * sg.radiance;
            t *= sg.transmittance;
        }
        deep += segs.len();
        per_pixel[(py * w + px) as usize] += l * *weight;
    }
    assert!(deep > 100, "{deep} pieces");
    for (i, p) in film.image.pixels.iter().enumerate() {
        for c in 0..3 {
            let (a, b) = (per_pixel[i][c], p[c] as f64);
            assert!((a - b).abs() <= 1e-5 * b.abs().max(1e-3), "pixel {i} c{c}: pieces {a} vs image {b}");
        }
    }
}

#[test]
fn zip_exrs_round_trip_every_channel_bit_for_bit() {
    use exr::prelude::f16;
    // A 37x21 crop of a 50x40 frame (ZIP blocks of 16 lines: one partial block), with flat regions
    // (compressible) and noise (blocks that do not shrink are stored raw), depth, alpha and light1.
    let (w, h) = (37usize, 21usize);
    let window = PixelWindow { x0: 5, y0: 7, x1: 5 + w as u32, y1: 7 + h as u32 };
    let mut state = 0x1234_5678_9abc_def0u64;
    let mut next = |i: usize| {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        if i % 7 < 3 { 0.0 } else { ((state >> 40) as f32 / (1u64 << 24) as f32) * 3.0 - 1.0 }
    };
    let pixels: Vec<[f32; 4]> = (0..w * h).map(|i| [next(i), next(i + 1), next(i + 2), next(i + 3).abs()]).collect();
    let passes = vec![
        PassImage { pass: Pass::Depth, data: (0..w * h).map(|i| if i % 5 == 0 { f32::INFINITY } else { 1e5 + next(i) }).collect() },
        PassImage { pass: Pass::Alpha, data: pixels.iter().map(|p| p[3]).collect() },
        PassImage { pass: Pass::Light(0), data: (0..w * h * 3).map(&mut next).collect() },
    ];
    let film = Film { width: 50, height: 40, window, image: Image { width: w as u32, height: h as u32, pixels }, passes };
    let dir = tempfile::tempdir().unwrap();
    for compression in [ExrCompression::Zip, ExrCompression::Zips, ExrCompression::Rle] {
        for half in [false, true] {
            let path = dir.path().join(format!("{}_{half}.exr", compression.name()));
            film.write_exr_with(&path, &ExrOptions { half, compression, metadata: ExrMetadata::default() }).unwrap();
            let img = exr::prelude::read_all_flat_layers_from_file(&path).unwrap();
            let layer = &img.layer_data[0];
            assert_eq!((layer.size.0, layer.size.1), (w, h));
            assert_eq!((layer.attributes.layer_position.0, layer.attributes.layer_position.1), (5, 7));
            assert_eq!((img.attributes.display_window.size.0, img.attributes.display_window.size.1), (50, 40));
            let want = |name: &str, i: usize| -> f32 {
                match name {
                    "R" | "G" | "B" | "A" => film.image.pixels[i]["RGBA".find(name).unwrap()],
                    "Z" => film.passes[0].data[i],
                    "alpha.A" => film.passes[1].data[i],
                    _ => film.passes[2].data[i * 3 + "RGB".find(&name[7..]).unwrap()],
                }
            };
            let names: Vec<String> = layer.channel_data.list.iter().map(|c| c.name.to_string()).collect();
            assert_eq!(names, ["A", "B", "G", "R", "Z", "alpha.A", "light1.B", "light1.G", "light1.R"], "{path:?}");
            for c in &layer.channel_data.list {
                let name = c.name.to_string();
                for i in 0..w * h {
                    let v = want(&name, i);
                    match &c.sample_data {
                        exr::prelude::FlatSamples::F32(s) => {
                            assert!(!half || name == "Z", "{name} is 32-bit only without half (or depth)");
                            assert_eq!(s[i].to_bits(), v.to_bits(), "{path:?} {name} pixel {i}");
                        }
                        exr::prelude::FlatSamples::F16(s) => {
                            assert!(half && name != "Z");
                            assert_eq!(s[i].to_bits(), f16::from_f32(v).to_bits(), "{path:?} {name} pixel {i}");
                        }
                        other => panic!("{name}: unexpected samples {other:?}"),
                    }
                }
            }
        }
    }
}

//! Frustum buffers (issue 11): the spec at its edges, the mapping's frame and padding, conservative
//! binning of world boxes, mass of rasterized and splatted models, empty-space skipping over the
//! frustum's blocks, renders against a fine uniform buffer, `.vdb` output OpenVDB reads back, and a
//! buffer rendered by another camera.

mod common;

use common::{nimbus, s, stderr};
use glam::{DVec3, IVec3};
use nimbus::camera::{Camera, Projection};
use nimbus::geom::{Box3i, disc_to_cont3};
use nimbus::mapping::{Mapping, ZDistribution};
use nimbus::model::frustum::{FrustumBuffer, FramePadding, FrustumSpec, frustum_index_box, splat_mass_frustum};
use nimbus::model::{ModelSettings, Primitive, SplatFilter, Sphere, rasterize_frustum};
use nimbus::render::{Material, Medium, Ray, VoxelVolume};

fn cam(aspect: f64) -> Camera {
    Camera::look_at(DVec3::new(0.0, 1.0, 8.0), DVec3::new(0.0, 0.5, 0.0), DVec3::Y, Projection::Perspective { fov_x_deg: 40.0 }, aspect, 0.1, 100.0).unwrap()
}

fn buffer(z: u32, d: ZDistribution) -> FrustumBuffer {
    FrustumBuffer { xy_multiplier: 1.0, z_slices: z, distribution: d, padding: FramePadding::Pixels(4.0), near: None, far: None }
}

fn uni(r: &mut common::Lcg, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * r.next_f64()
}

/// `Σ value · world volume` over the stored voxels of a frustum-mapped field.
fn world_mass(f: &nimbus::field::SparseField<f32>, m: &nimbus::mapping::FrustumMapping) -> f64 {
    let mut sum = 0.0;
    for (bc, b) in f.blocks() {
        if let nimbus::field::Block::Dense(d) = b {
            for (n, v) in d.values.iter().enumerate() {
                if *v != 0.0 {
                    let ijk = (bc << 3) + IVec3::new((n & 7) as i32, ((n >> 3) & 7) as i32, (n >> 6) as i32);
                    sum += *v as f64 * m.voxel_volume(m.voxel_to_world(disc_to_cont3(ijk)));
                }
            }
        }
    }
    sum
}

fn spec(toml_body: &str) -> Result<FrustumBuffer, String> {
    let f: FrustumSpec = toml::from_str(toml_body).map_err(|e| e.to_string())?;
    f.buffer().map_err(|e| e.to_string())
}

#[test]
fn the_spec_refuses_every_bad_value_with_its_key() {
    assert_eq!(spec("").unwrap(), FrustumBuffer::default());
    let ok = spec("xy_multiplier = 0.5\nz_slices = 1\ndistribution = \"uniform\"\npadding_pixels = 0\nnear = 1.0\nfar = 2.0").unwrap();
    assert_eq!((ok.z_slices, ok.distribution, ok.padding), (1, ZDistribution::Uniform, FramePadding::Pixels(0.0)));
    for (body, key) in [
        ("xy_multiplier = 0", "xy_multiplier 0"),
        ("xy_multiplier = -1", "xy_multiplier -1"),
        ("xy_multiplier = nan", "xy_multiplier NaN"),
        ("xy_multiplier = inf", "xy_multiplier inf"),
        ("xy_multiplier = 1e9", "xy_multiplier 1000000000"),
        ("z_slices = 0", "z_slices 0"),
        ("z_slices = -4", "z_slices -4"),
        ("z_slices = 100000000000", "z_slices 100000000000"),
        ("padding_pixels = -1", "padding_pixels -1"),
        ("padding_pixels = nan", "padding_pixels NaN"),
        ("padding_percent = 1e12", "padding_percent 1000000000000"),
        ("padding_percent = 5\npadding_pixels = 3", "not both"),
        ("distribution = \"log\"", "distribution 'log'"),
        ("near = 0.0", "near 0: the near plane must lie in front of the camera"),
        ("near = -2.0", "near -2: the near plane must lie in front of the camera"),
        ("near = nan", "near NaN"),
        ("far = inf", "far inf"),
        ("near = 3.0\nfar = 3.0", "far 3 must be beyond near 3"),
    ] {
        let e = spec(body).unwrap_err();
        assert!(e.contains(key), "{body}: {e}");
    }
}

#[test]
fn the_mapping_puts_the_frame_on_voxels_and_pads_beyond_it() {
    let c = cam(64.0 / 36.0);
    let b = FrustumBuffer { xy_multiplier: 2.0, padding: FramePadding::Pixels(8.0), near: Some(2.0), far: Some(20.0), ..buffer(50, ZDistribution::Uniform) };
    let m = b.mapping(&c, [64, 36], None).unwrap();
    assert_eq!(m.extents(), Box3i::new(IVec3::new(-16, -16, 0), IVec3::new(128 + 15, 72 + 15, 49)));
    // Screen (0,0) at the near plane is voxel-space (0,0,0); screen (1,1) at the far plane is (128,72,50).
    assert!((m.world_to_voxel(c.screen_to_world(0.0, 0.0, 2.0)) - DVec3::ZERO).length() < 1e-9);
    assert!((m.world_to_voxel(c.screen_to_world(1.0, 1.0, 20.0)) - DVec3::new(128.0, 72.0, 50.0)).length() < 1e-8);
    // Pixel (10, 5)'s centre (row 5 from the top) is the corner of voxel columns 20..22, 60..62.
    let (sx, sy) = nimbus::camera::pixel_to_screen(10.0, 5.0, 64, 36);
    let v = m.world_to_voxel(c.screen_to_world(sx, sy, 7.0));
    assert!((v.x - 21.0).abs() < 1e-9 && (v.y - 61.0).abs() < 1e-9, "{v}");
    // Percent padding: 10 % of 64×36 voxels.
    let p = FrustumBuffer { padding: FramePadding::Percent(10.0), near: Some(1.0), far: Some(5.0), ..buffer(4, ZDistribution::Perspective) };
    assert_eq!(p.mapping(&c, [64, 36], None).unwrap().extents().min, IVec3::new(-7, -4, 0));
    // Near/far fitted to a box: the box's nearest and farthest corner depths.
    let fit = buffer(8, ZDistribution::Uniform).mapping(&c, [64, 36], Some((DVec3::splat(-1.0), DVec3::splat(1.0)))).unwrap();
    let depth = |vs: DVec3| c.world_to_screen(fit.voxel_to_world(vs)).z;
    let corners: Vec<f64> = nimbus::geom::box_corners(DVec3::splat(-1.0), DVec3::splat(1.0)).iter().map(|p| c.world_to_screen(*p).z).collect();
    let (lo, hi) = corners.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), z| (a.min(*z), b.max(*z)));
    assert!((depth(DVec3::new(32.0, 18.0, 0.0)) - lo).abs() < 1e-9 && (depth(DVec3::new(32.0, 18.0, 8.0)) - hi).abs() < 1e-9);
}

#[test]
fn bad_cameras_and_boxes_behind_the_camera_are_refused() {
    let c = cam(2.0);
    let b = buffer(8, ZDistribution::Uniform);
    // Primitives wholly behind the camera: no near/far fits.
    let e = b.mapping(&c, [64, 32], Some((DVec3::new(-1.0, 0.0, 20.0), DVec3::new(1.0, 1.0, 22.0)))).unwrap_err().to_string();
    assert!(e.contains("behind the camera"), "{e}");
    // An image whose aspect is not the camera's.
    let e = b.mapping(&c, [64, 64], None).unwrap_err().to_string();
    assert!(e.contains("aspect"), "{e}");
    let e = b.mapping(&c, [0, 64], None).unwrap_err().to_string();
    assert!(e.contains("image size"), "{e}");
}

#[test]
fn world_boxes_bin_to_every_voxel_whose_centre_they_hold() {
    let c = cam(32.0 / 18.0);
    let mut r = common::Lcg(11);
    for zd in [ZDistribution::Uniform, ZDistribution::Perspective] {
        let m = FrustumBuffer { near: Some(3.0), far: Some(14.0), padding: FramePadding::Pixels(2.0), ..buffer(16, zd) }.mapping(&c, [32, 18], None).unwrap();
        let e = m.extents();
        let centres: Vec<(IVec3, DVec3)> = e.iter().map(|ijk| (ijk, m.voxel_to_world(disc_to_cont3(ijk)))).collect();
        for k in 0..60 {
            // Boxes of every size, some crossing the camera plane (z = 8) or lying behind it.
            let centre = DVec3::new(uni(&mut r, -4.0, 4.0), uni(&mut r, -3.0, 4.0), uni(&mut r, -8.0, 10.0));
            let half = DVec3::new(uni(&mut r, 0.05, 3.0), uni(&mut r, 0.05, 3.0), uni(&mut r, 0.05, 3.0));
            let (lo, hi) = (centre - half, centre + half);
            let ib = frustum_index_box(&m, lo, hi);
            for (ijk, ws) in &centres {
                if ws.cmpge(lo).all() && ws.cmple(hi).all() {
                    assert!(ib.contains(*ijk), "{zd:?} box {k} [{lo}, {hi}] misses voxel {ijk} at {ws}: {ib:?}");
                }
            }
        }
    }
}

#[test]
fn a_rasterized_sphere_keeps_its_mass_and_unseen_primitives_are_culled() {
    let c = cam(64.0 / 36.0);
    let sphere = Sphere { centre: DVec3::new(0.3, 0.6, 0.0), radius: 1.0, density: 2.0 };
    let behind = Sphere { centre: DVec3::new(0.0, 1.0, 30.0), radius: 1.0, density: 1.0 };
    let aside = Sphere { centre: DVec3::new(40.0, 0.0, 0.0), radius: 1.0, density: 1.0 };
    let prims: Vec<&dyn Primitive> = vec![&sphere, &behind, &aside];
    let names: Vec<String> = ["ball", "behind", "aside"].iter().map(|s| s.to_string()).collect();
    let want = 2.0 * 4.0 / 3.0 * std::f64::consts::PI;
    for zd in [ZDistribution::Uniform, ZDistribution::Perspective] {
        let m = FrustumBuffer { xy_multiplier: 2.0, near: Some(6.0), far: Some(10.0), ..buffer(96, zd) }.mapping(&c, [64, 36], None).unwrap();
        let (f, rep) = rasterize_frustum(&prims, &names, &ModelSettings::default(), &m, &nimbus::progress::Silent).unwrap();
        assert_eq!(rep.culled, 2, "{zd:?}");
        assert!(matches!(f.mapping(), Mapping::Frustum(_)));
        let mass = world_mass(&f, &m);
        assert!((mass / want - 1.0).abs() < 0.01, "{zd:?}: mass {mass} vs {want}");
        // Only blocks near the ball are allocated: far fewer than the buffer holds.
        assert!(rep.allocated_blocks * 8 < (f.extents().volume() / 512) as usize, "{rep:?}");
    }
    // The memory limit refuses with the knobs to turn.
    let m = buffer(96, ZDistribution::Uniform).mapping(&c, [64, 36], Some(sphere.world_bounds(0.0))).unwrap();
    let tight = ModelSettings { max_memory: 4096, ..ModelSettings::default() };
    let e = rasterize_frustum(&prims, &names, &tight, &m, &nimbus::progress::Silent).unwrap_err().to_string();
    assert!(e.contains("ball") && e.contains("divide xy_multiplier and z_slices"), "{e}");
}

#[test]
fn splats_into_a_frustum_buffer_conserve_the_mass_inside_it() {
    let c = cam(64.0 / 36.0);
    let m = FrustumBuffer { near: Some(5.0), far: Some(12.0), ..buffer(64, ZDistribution::Uniform) }.mapping(&c, [64, 36], None).unwrap();
    let mut r = common::Lcg(3);
    let n = 4000;
    let p: Vec<DVec3> = (0..n).map(|_| DVec3::new(uni(&mut r, -1.0, 1.0), uni(&mut r, 0.0, 1.5), uni(&mut r, -1.5, 1.5))).collect();
    let v: Vec<DVec3> = (0..n).map(|_| DVec3::new(uni(&mut r, -2.0, 2.0), 0.0, uni(&mut r, -2.0, 2.0))).collect();
    let mass: Vec<f64> = (0..n).map(|_| uni(&mut r, 0.5, 1.5)).collect();
    let total: f64 = mass.iter().sum();
    let pc = nimbus::model::PointCloud { p, v: Some(v), pscale: None, density: Some(mass), cd: None };
    for (filter, shutter) in [(SplatFilter::Nearest, 0.0), (SplatFilter::Trilinear, 0.0), (SplatFilter::Trilinear, 0.2)] {
        let (f, rep) = splat_mass_frustum(&pc, &m, filter, shutter, 1 << 30).unwrap();
        assert!(rep.allocated_blocks > 0);
        let got = world_mass(&f, &m);
        assert!((got / total - 1.0).abs() < 1e-5, "{filter:?} {shutter}: {got} vs {total}");
    }
    // A point behind the camera is dropped, not smeared through the apex.
    let back = nimbus::model::PointCloud { p: vec![DVec3::new(0.0, 1.0, 9.0)], v: None, pscale: None, density: None, cd: None };
    assert_eq!(splat_mass_frustum(&back, &m, SplatFilter::Trilinear, 0.0, 1 << 30).unwrap().1.allocated_blocks, 0);
}

#[test]
fn empty_space_skipping_on_a_frustum_never_skips_density() {
    let c = cam(64.0 / 36.0);
    let balls = [Sphere { centre: DVec3::new(-1.0, 0.5, 0.0), radius: 0.6, density: 1.0 }, Sphere { centre: DVec3::new(1.2, 1.0, -3.0), radius: 0.8, density: 1.0 }];
    let prims: Vec<&dyn Primitive> = balls.iter().map(|b| b as &dyn Primitive).collect();
    let names = vec!["a".to_string(), "b".to_string()];
    for zd in [ZDistribution::Uniform, ZDistribution::Perspective] {
        let m = FrustumBuffer { near: Some(4.0), far: Some(14.0), ..buffer(48, zd) }.mapping(&c, [64, 36], None).unwrap();
        let (f, _) = rasterize_frustum(&prims, &names, &ModelSettings::default(), &m, &nimbus::progress::Silent).unwrap();
        let vol = VoxelVolume::from_mapping(f, glam::DMat4::IDENTITY, Material::default()).unwrap();
        assert!(vol.has_occupancy());
        let mut r = common::Lcg(5);
        let (mut skipped, mut total) = (0.0, 0.0);
        for _ in 0..300 {
            // Primary rays from the eye and shadow-like rays from anywhere.
            let (o, d) = if uni(&mut r, 0.0, 1.0) < 0.5 {
                c.ray(uni(&mut r, -0.1, 1.1), uni(&mut r, -0.1, 1.1))
            } else {
                (DVec3::new(uni(&mut r, -3.0, 3.0), uni(&mut r, -1.0, 3.0), uni(&mut r, -6.0, 4.0)), DVec3::new(uni(&mut r, -1.0, 1.0), uni(&mut r, -1.0, 1.0), uni(&mut r, -1.0, 1.0)))
            };
            let ray = Ray::new(o, d);
            let Some((t0, t1)) = vol.clip(&ray) else { continue };
            let mut live = Vec::new();
            vol.occupied_intervals(&ray, t0, t1, &mut live);
            let mut sampler = vol.sampler();
            let n = 400;
            for k in 0..n {
                let t = t0 + (t1 - t0) * (k as f64 + 0.5) / n as f64;
                let inside = live.iter().any(|(a, b)| t >= *a && t <= *b);
                total += 1.0;
                if !inside {
                    skipped += 1.0;
                    let s = sampler.sample(ray.origin + ray.dir * t, 0.0);
                    assert!(s.sigma_t.max_element() == 0.0, "{zd:?}: density {} skipped at t {t} on [{t0}, {t1}] with live {live:?}", s.sigma_t);
                }
            }
        }
        // Skipping does skip: most of the frustum is empty.
        assert!(skipped / total > 0.2, "{zd:?}: skipped {skipped} of {total}");
    }
}

fn write(dir: &std::path::Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// A scene of three pyroclastic puffs receding from the camera, modeled by `model` (a TOML body
/// for `[volume.model]`), rendered at 96×54.
fn receding(model: &str) -> String {
    format!(
        "[camera]\ntranslate = [0.0, 1.0, 6.0]\nlookat = [0.0, 0.6, 0.0]\nfov = 45.0\n\
         [[light]]\ntype = \"distant\"\ndirection = [0.4, 0.8, 0.35]\ncolor = [6.0, 6.0, 6.0]\n\
         [[volume]]\nmaterial = {{ scatter = [6.0, 6.0, 6.0], absorb = [0.5, 0.5, 0.5] }}\n\
         [volume.model]\n{model}\n\
         [[volume.model.primitive]]\ntype = \"noise_point\"\ncenter = [-0.6, 0.5, 2.0]\nradius = 0.7\nnoise = {{ octaves = 3, frequency = 1.5, amplitude = 0.5, seed = 1 }}\n\
         [[volume.model.primitive]]\ntype = \"noise_point\"\ncenter = [0.8, 0.6, -2.0]\nradius = 1.0\nnoise = {{ octaves = 3, frequency = 1.0, amplitude = 0.5, seed = 2 }}\n\
         [[volume.model.primitive]]\ntype = \"noise_point\"\ncenter = [-1.5, 0.8, -8.0]\nradius = 1.5\nnoise = {{ octaves = 3, frequency = 0.7, amplitude = 0.5, seed = 3 }}\n\
         [render]\nres = [96, 54]\nstep = 0.02\nshadow_step = 0.06\n"
    )
}

fn rmse(a: &[[f32; 4]], b: &[[f32; 4]]) -> f64 {
    (a.iter().zip(b).map(|(p, q)| (0..4).map(|c| ((p[c] - q[c]) as f64).powi(2)).sum::<f64>()).sum::<f64>() / (4 * a.len()) as f64).sqrt()
}

fn render_scene(dir: &std::path::Path, name: &str, text: &str) -> (Vec<[f32; 4]>, String) {
    let scene = write(dir, &format!("{name}.toml"), text);
    let exr = dir.join(format!("{name}.exr"));
    let o = nimbus(&["render", s(&scene), "-o", s(&exr)]);
    assert!(o.status.success(), "{name}: {}", stderr(&o));
    (common::read_rgba(&exr), stderr(&o))
}

#[test]
fn a_frustum_buffer_renders_like_a_fine_uniform_buffer() {
    let dir = tempfile::tempdir().unwrap();
    let (fine, _) = render_scene(dir.path(), "fine", &receding("voxel_size = 0.02"));
    let (frustum, note) = render_scene(dir.path(), "frustum", &receding("[volume.model.frustum]\nxy_multiplier = 1.0\nz_slices = 128\npadding_percent = 10"));
    let (coarse, _) = render_scene(dir.path(), "coarse", &receding("voxel_size = 0.08"));
    assert!(note.contains("modeled 3 primitive(s)"), "{note}");
    assert!(!note.contains("apex"), "the buffer's camera is the render camera: {note}");
    let alpha = fine.iter().map(|p| p[3] as f64).sum::<f64>() / fine.len() as f64;
    assert!(alpha > 0.05, "the puffs are in view ({alpha})");
    let (e_frustum, e_coarse) = (rmse(&frustum, &fine), rmse(&coarse, &fine));
    eprintln!("RMSE vs the 0.02 uniform buffer: frustum 96x54x128 {e_frustum:.2e}, uniform 0.08 {e_coarse:.2e}");
    // Stated tolerance: within 1e-2 RMSE (premultiplied RGBA of values up to ~1); a uniform
    // buffer of 0.08 voxels (coarser near the camera, finer far away) is of the same order.
    assert!(e_frustum < 1e-2 && e_frustum < 2.0 * e_coarse, "frustum {e_frustum:.2e}, coarse {e_coarse:.2e}");
}

#[test]
fn a_uniform_frustum_buffer_is_written_as_an_openvdb_frustum() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write(dir.path(), "f.toml", &receding("[volume.model.frustum]\nz_slices = 64\ndistribution = \"uniform\"\npadding_pixels = 4"));
    let out = dir.path().join("f.vdb");
    let o = nimbus(&["model", s(&scene), "-o", s(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let listed = std::process::Command::new("vdb_print").args(["-m", s(&out)]).output().unwrap();
    let text = String::from_utf8_lossy(&listed.stdout);
    assert!(listed.status.success() && text.contains("density") && text.to_lowercase().contains("frustum"), "{text}");
    // Read back by nimbus: the same frustum and values.
    let back = nimbus::vdb::read_file(&out, None).unwrap();
    let g = &back.grids[0].0;
    let Mapping::Frustum(m) = g.mapping() else { panic!("not a frustum: {:?}", g.mapping()) };
    let c = Camera::look_at(DVec3::new(0.0, 1.0, 6.0), DVec3::new(0.0, 0.6, 0.0), DVec3::Y, Projection::Perspective { fov_x_deg: 45.0 }, 96.0 / 54.0, 0.1, 100.0).unwrap();
    let p = c.screen_to_world(0.25, 0.75, 6.0);
    assert!((m.world_to_voxel(p).truncate() - glam::DVec2::new(24.0, 54.0 * 0.75)).length() < 1e-6, "{}", m.world_to_voxel(p));
    assert!(g.active_voxel_count() > 1000);
    // vdb_render reads the file and its grid, but OpenVDB 10's ray intersector renders only
    // uniform voxels: it stops with exactly that message (docs/RENDER.md), not a read error.
    let img = dir.path().join("f.ppm");
    let r = std::process::Command::new("vdb_render").args([s(&out), s(&img), "-res", "48x27", "-translate", "0,1,6", "-lookat", "0,0.6,0", "-fov", "45"]).output().unwrap();
    let said = format!("{}{}", String::from_utf8_lossy(&r.stdout), String::from_utf8_lossy(&r.stderr));
    assert!(!r.status.success() && said.contains("VolumeRayIntersector only supports uniform voxels"), "{said}");
    // The depth distribution has no OpenVDB transform: refused, nothing written.
    let depth = write(dir.path(), "d.toml", &receding("[volume.model.frustum]\nz_slices = 64"));
    let out2 = dir.path().join("d.vdb");
    let o = nimbus(&["model", s(&depth), "-o", s(&out2)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("OpenVDB frustums are uniform in depth") && !out2.exists(), "{}", stderr(&o));
}

#[test]
fn bad_frustum_input_in_scenes_is_refused_and_another_camera_gets_a_note() {
    let dir = tempfile::tempdir().unwrap();
    for (body, want) in [
        ("[volume.model.frustum]\nnear = 0.0", "near 0: the near plane must lie in front of the camera"),
        ("[volume.model.frustum]\nnear = -1.0", "near -1"),
        ("[volume.model.frustum]\nz_slices = 0", "z_slices 0"),
        ("[volume.model.frustum]\nxy_multiplier = -1.0", "xy_multiplier -1"),
    ] {
        let scene = write(dir.path(), "bad.toml", &receding(body));
        let o = nimbus(&["render", s(&scene), "-o", s(&dir.path().join("bad.exr"))]);
        assert_eq!(o.status.code(), Some(2), "{body}: {}", stderr(&o));
        assert!(stderr(&o).contains(want) && stderr(&o).contains("volume 1"), "{body}: {}", stderr(&o));
        assert!(!dir.path().join("bad.exr").exists());
    }
    // No placed camera: a frustum buffer has nothing to follow.
    let unplaced = receding("[volume.model.frustum]").replace("[camera]\ntranslate = [0.0, 1.0, 6.0]\nlookat = [0.0, 0.6, 0.0]\n", "[camera]\n");
    let scene = write(dir.path(), "unplaced.toml", &unplaced);
    let o = nimbus(&["render", s(&scene), "-o", s(&dir.path().join("u.exr"))]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("tied to the render camera"), "{}", stderr(&o));
    // A buffer written for one camera and rendered from another: generic path, with a note.
    let scene = write(dir.path(), "f.toml", &receding("[volume.model.frustum]\nz_slices = 64\ndistribution = \"uniform\""));
    let vdb = dir.path().join("f.vdb");
    assert!(nimbus(&["model", s(&scene), "-o", s(&vdb)]).status.success());
    let exr = dir.path().join("other.exr");
    let o = nimbus(&["render", s(&vdb), "-o", s(&exr), "--res", "48x27", "--translate", "3,2,5", "--lookat", "0,0.5,0", "--fov", "50"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("is not the render camera's eye"), "{}", stderr(&o));
    let img = common::read_rgba(&exr);
    assert!(img.iter().any(|p| p[3] > 0.05) && img.iter().all(|p| p.iter().all(|c| c.is_finite())));
    // From its own camera there is no note.
    let o = nimbus(&["render", s(&vdb), "-o", s(&exr), "--res", "48x27", "--translate", "0,1,6", "--lookat", "0,0.6,0", "--fov", "45"]);
    assert!(o.status.success() && !stderr(&o).contains("render camera's eye"), "{}", stderr(&o));
}

#[test]
fn primitives_filter_by_the_pixel_footprint_not_the_long_far_slices() {
    // 1/depth slices far away are longer than a pixel is wide; the modeler band-limits each
    // voxel by its footprint (the longer x, y edge), so far detail the camera resolves survives.
    let c = cam(64.0 / 36.0);
    let ball = Sphere { centre: DVec3::new(0.5, 0.8, -14.0), radius: 1.5, density: 2.0 };
    let m = FrustumBuffer { near: Some(4.0), far: Some(30.0), ..buffer(256, ZDistribution::Perspective) }.mapping(&c, [64, 36], None).unwrap();
    let (f, _) = rasterize_frustum(&[&ball as &dyn Primitive], &["ball".to_string()], &ModelSettings::default(), &m, &nimbus::progress::Silent).unwrap();
    let (mut n, mut longer) = (0, 0);
    for (bc, b) in f.blocks() {
        let nimbus::field::Block::Dense(d) = b else { continue };
        for (k, v) in d.values.iter().enumerate() {
            let ijk = (bc << 3) + IVec3::new((k & 7) as i32, ((k >> 3) & 7) as i32, (k >> 6) as i32);
            let ws = m.voxel_to_world(disc_to_cont3(ijk));
            let s = m.voxel_size(ws);
            let want = ball.density(ws, s.x.max(s.y)) as f32;
            assert!((v - want).abs() <= 1e-6, "{ijk}: {v} vs {want}");
            n += (*v > 0.0) as usize;
            longer += (ball.density(ws, s.max_element()) as f32 != want) as usize;
        }
    }
    eprintln!("{n} voxels, {longer} where the longest edge would differ");
    assert!(n > 300 && longer > 50, "{n} voxels, {longer} where the longest edge would differ");
}

/// A noisy frustum buffer of `c` (two noise puffs) with `zd` slices, read with `interp`.
fn column_volume(c: &Camera, zd: ZDistribution, interp: nimbus::field::Interpolation) -> VoxelVolume {
    use nimbus::model::{Fractal, FractalParams, NoisePoint};
    let fractal = |seed| Fractal::new(FractalParams { octaves: 4, frequency: 1.5, amplitude: 0.5, seed, ..FractalParams::default() }).unwrap();
    let puffs = [
        NoisePoint { centre: DVec3::new(-0.8, 0.6, 2.0), radius: 0.8, density: 3.0, noise: fractal(1) },
        NoisePoint { centre: DVec3::new(1.2, 1.0, -4.0), radius: 1.4, density: 2.0, noise: fractal(2) },
    ];
    let prims: Vec<&dyn Primitive> = puffs.iter().map(|b| b as &dyn Primitive).collect();
    let names = vec!["a".to_string(), "b".to_string()];
    let m = FrustumBuffer { near: Some(3.0), far: Some(16.0), ..buffer(96, zd) }.mapping(c, [48, 27], None).unwrap();
    let (f, _) = rasterize_frustum(&prims, &names, &ModelSettings::default(), &m, &nimbus::progress::Silent).unwrap();
    let mat = Material { scattering: DVec3::splat(4.0), absorption: DVec3::splat(0.5), ..Material::default() };
    VoxelVolume::from_mapping(f, glam::DMat4::IDENTITY, mat).unwrap().with_interpolation(interp)
}

/// `vol` lit by one distant light.
fn lit(vol: VoxelVolume) -> nimbus::render::Scene {
    nimbus::render::Scene::new().with_medium(vol).with_light(nimbus::render::Light::distant(DVec3::new(-0.5, 0.8, 0.3), DVec3::splat(5.0)).unwrap())
}

fn column_settings(column_walk: bool) -> nimbus::render::RenderSettings {
    nimbus::render::RenderSettings { width: 48, height: 27, samples_per_axis: 2, step: 0.02, shadow_step: 0.06, column_walk, ..Default::default() }
}

/// Mean alpha of an image (the puffs are in view when it is well above 0).
fn mean_alpha(img: &nimbus::render::Image) -> f64 {
    img.pixels.iter().map(|p| p[3] as f64).sum::<f64>() / img.pixels.len() as f64
}

#[test]
fn primary_rays_of_the_buffers_camera_walk_columns_and_match_the_generic_path() {
    use nimbus::field::Interpolation;
    use nimbus::render::{CameraSample, RayGenerator, render};
    let c = cam(48.0 / 27.0);
    for (zd, interp) in [
        (ZDistribution::Perspective, Interpolation::Trilinear),
        (ZDistribution::Uniform, Interpolation::Trilinear),
        (ZDistribution::Perspective, Interpolation::Nearest),
    ] {
        let vol = column_volume(&c, zd, interp);
        // The camera's own rays (any film point) take the column walk; a shadow-like ray from a
        // point inside the buffer does not.
        let mut r = common::Lcg(3);
        for _ in 0..50 {
            let ray = RayGenerator::ray(&c, &CameraSample::at_screen(uni(&mut r, 0.0, 1.0), uni(&mut r, 0.0, 1.0)));
            assert!(vol.column_walk_applies(&ray), "{zd:?} {interp:?}: {ray:?} is the buffer's own camera's");
            assert!(!vol.column_walk_applies(&Ray::new(ray.at(8.0), DVec3::new(-0.5, 0.8, 0.3))));
        }
        let scene = lit(vol);
        let fast = render(&scene, &c, &column_settings(true)).unwrap();
        let generic = render(&scene, &c, &column_settings(false)).unwrap();
        // Stated bound: 1e-5 relative per pixel and channel (1e-7 absolute near zero). Both read
        // the same voxels with the same f32 weights and blend order; they differ only where the
        // generic path's rounding of world → voxel at a sample moves a weight by one f32 ulp
        // (~6e-8 relative to the values it blends).
        let (mut same, mut worst) = (0, 0.0f64);
        for (p, q) in fast.pixels.iter().zip(&generic.pixels) {
            same += (p == q) as usize;
            for ch in 0..4 {
                let (a, b) = (p[ch] as f64, q[ch] as f64);
                worst = worst.max((a - b).abs() / a.abs().max(b.abs()).max(1e-30));
                assert!((a - b).abs() <= 1e-5 * a.abs().max(b.abs()) + 1e-7, "{zd:?} {interp:?}: {p:?} vs {q:?}");
            }
        }
        eprintln!("{zd:?} {interp:?}: {same} of {} pixels bit-identical, largest relative difference {worst:.1e}", fast.pixels.len());
        assert!(mean_alpha(&generic) > 0.05, "the puffs are in view ({})", mean_alpha(&generic));
    }
}

#[test]
fn other_cameras_and_lens_points_take_the_generic_path_and_render_as_before() {
    use nimbus::field::Interpolation;
    use nimbus::render::{CameraSample, FnRays, RayGenerator, render};
    let c = cam(48.0 / 27.0);
    // Another camera (moved by 0.3 and turned), and the buffer's camera with its rays leaving a
    // 0.05-radius lens (depth of field: rays from lens points, not the eye).
    let other = Camera::look_at(DVec3::new(0.3, 1.2, 8.0), DVec3::new(0.2, 0.5, 0.0), DVec3::Y, Projection::Perspective { fov_x_deg: 45.0 }, 48.0 / 27.0, 0.1, 100.0).unwrap();
    let c2 = c.clone();
    let lens = FnRays(move |sx: f64, sy: f64| {
        let (o, d) = c2.ray(sx, sy);
        let (u, v) = ((sx * 7919.0).fract() - 0.5, (sy * 104729.0).fract() - 0.5);
        let o2 = o + DVec3::new(u, v, 0.0) * 0.1;
        let focus = o + d * 8.0;
        (o2, (focus - o2).normalize())
    });
    let vol = column_volume(&c, ZDistribution::Perspective, Interpolation::Trilinear);
    for (name, rays) in [("other camera", &other as &dyn RayGenerator), ("lens", &lens as &dyn RayGenerator)] {
        let mut r = common::Lcg(4);
        for _ in 0..50 {
            let ray = rays.ray(&CameraSample::at_screen(uni(&mut r, 0.0, 1.0), uni(&mut r, 0.0, 1.0)));
            assert!(!vol.column_walk_applies(&ray), "{name}: {ray:?} does not start at the apex");
        }
    }
    let scene = lit(vol);
    for (name, rays) in [("other camera", &other as &dyn RayGenerator), ("lens", &lens as &dyn RayGenerator)] {
        let on = render(&scene, rays, &column_settings(true)).unwrap();
        let off = render(&scene, rays, &column_settings(false)).unwrap();
        assert!(on.pixels == off.pixels, "{name}: the generic path renders as before, bit for bit");
        assert!(mean_alpha(&off) > 0.05, "{name}: the puffs are in view ({})", mean_alpha(&off));
    }
}

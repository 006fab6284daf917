//! Deep output and holdouts end to end: `nimbus render --deep` files read by OpenImageIO's own
//! tools (`oiiotool --info`, `--flatten`, `--deepmerge`), holdout contracts, and the matte-line
//! comparison of a deep merge against a flat one-sided holdout.

mod common;

use common::{nimbus, s, stderr};
use nimbus::grid::{Grid, GridClass};
use nimbus::levelset::{LevelSetGrid, sphere_level_set};
use nimbus::vdb::{self, WriteOptions};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Width, height and RGBA pixels of a flat EXR (the first layer's R, G, B, A).
fn read_exr(p: &Path) -> (usize, usize, Vec<[f32; 4]>) {
    use exr::prelude::*;
    let img = read_first_rgba_layer_from_file(
        p,
        |res, _| (res.width(), res.height(), vec![[0f32; 4]; res.width() * res.height()]),
        |(w, _, px), pos, (r, g, b, a): (f32, f32, f32, f32)| px[pos.y() * *w + pos.x()] = [r, g, b, a],
    )
    .unwrap_or_else(|e| panic!("read {}: {e}", p.display()));
    img.layer_data.channel_data.pixels
}

fn oiiotool(args: &[&str]) -> String {
    let o = Command::new("oiiotool").args(args).output().expect("oiiotool must be installed (Debian package openimageio-tools)");
    assert!(o.status.success(), "oiiotool {args:?} failed:\n{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn bunny() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/bunny_fog.vdb")
}

const BUNNY: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/bunny_fog.vdb");

/// The bunny fog at a small size; `extra` flags appended.
fn render(out: &Path, extra: &[&str]) {
    let mut args = vec!["render", BUNNY, "-o", s(out), "--res", "64x48", "--step-voxels", "1"];
    if !extra.contains(&"--samples") {
        args.extend(["--samples", "2"]);
    }
    args.extend_from_slice(extra);
    let o = nimbus(&args);
    assert!(o.status.success(), "nimbus {args:?}: {}", stderr(&o));
}

fn max_diff(a: &[[f32; 4]], b: &[[f32; 4]]) -> [f32; 4] {
    assert_eq!(a.len(), b.len());
    let mut m = [0f32; 4];
    for (p, q) in a.iter().zip(b) {
        for c in 0..4 {
            m[c] = m[c].max((p[c] - q[c]).abs());
        }
    }
    m
}

#[test]
fn deep_files_open_in_oiiotool_with_the_expected_channels_and_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let (flat, deep) = (dir.path().join("f.exr"), dir.path().join("d.exr"));
    render(&flat, &["--deep", s(&deep), "--crop", "8,4,60,40"]);
    let info = oiiotool(&["--info", "-v", s(&deep)]);
    assert!(info.contains("deep float openexr"), "{info}");
    assert!(info.contains("channel list: R, G, B, A, Z, ZBack"), "{info}");
    for key in ["worldToCamera", "worldToNDC", "nimbus/settings: \"samples=2x2 ", "crop=8,4,60,40\""] {
        assert!(info.contains(key), "{key} missing:\n{info}");
    }
    let info = oiiotool(&["--info", "-v", s(&flat)]);
    assert!(info.contains("compression: \"zip\""), "flat EXRs are ZIP by default:\n{info}");
    assert!(info.contains("worldToNDC") && info.contains("nimbus/settings") && info.contains("software: \"nimbus"), "{info}");
    // The crop's data window, inside the full display window.
    assert!(info.contains("pixel data origin: x=8, y=4") && info.contains("full/display size: 64 x 48"), "{info}");
    let o = nimbus(&["render", s(&bunny()), "-o", s(&dir.path().join("r.exr")), "--res", "8x8", "--compression", "rle"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(oiiotool(&["--info", "-v", s(&dir.path().join("r.exr"))]).contains("compression: \"rle\""));
}

#[test]
fn flattening_the_deep_image_gives_the_flat_render_within_1e5() {
    let dir = tempfile::tempdir().unwrap();
    for tol in ["0", "0.05"] {
        let (flat, deep, flattened) = (dir.path().join("f.exr"), dir.path().join("d.exr"), dir.path().join("fl.exr"));
        render(&flat, &["--deep", s(&deep), "--deep-tolerance", tol]);
        oiiotool(&[s(&deep), "--flatten", "-o", s(&flattened)]);
        let (a, b) = (read_exr(&flat), read_exr(&flattened));
        assert_eq!((a.0, a.1), (b.0, b.1));
        assert!(a.2.iter().any(|p| p[3] > 0.5), "the bunny is in view");
        let d = max_diff(&a.2, &b.2);
        assert!(d.iter().all(|&e| e <= 1e-5), "tolerance {tol}: oiiotool --flatten differs by {d:?}");
        // nimbus's own reading and flattening agree too.
        let img = nimbus::oiio::read_deep(&deep).unwrap();
        let d = max_diff(&a.2, &img.flatten().pixels);
        assert!(d.iter().all(|&e| e <= 1e-5), "tolerance {tol}: read_deep + flatten differs by {d:?}");
    }
}

#[test]
fn threads_do_not_change_the_deep_image() {
    let dir = tempfile::tempdir().unwrap();
    let mut images = Vec::new();
    for t in ["1", "2"] {
        let deep = dir.path().join(format!("d{t}.exr"));
        render(&dir.path().join("f.exr"), &["--deep", s(&deep), "--threads", t]);
        images.push(nimbus::oiio::read_deep(&deep).unwrap());
    }
    assert!(images[0].sample_count() > 1000);
    assert_eq!(images[0], images[1]);
}

#[test]
fn a_larger_tolerance_merges_more_samples() {
    let dir = tempfile::tempdir().unwrap();
    let mut counts = Vec::new();
    for tol in ["0", "0.01", "1e9"] {
        let deep = dir.path().join(format!("d{tol}.exr"));
        render(&dir.path().join("f.exr"), &["--deep", s(&deep), "--deep-tolerance", tol]);
        counts.push(nimbus::oiio::read_deep(&deep).unwrap().sample_count());
    }
    assert!(counts[0] > counts[1] && counts[1] > counts[2], "{counts:?}");
}

#[test]
fn bad_deep_options_are_refused_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let (flat, deep) = (dir.path().join("f.exr"), dir.path().join("d.exr"));
    for (flags, needle) in [
        (vec!["--deep-tolerance", "-1"], "deep tolerance"),
        (vec!["--deep-tolerance", "NaN"], "deep tolerance"),
        (vec!["--deep-tolerance", "inf"], "deep tolerance"),
        (vec!["--compression", "piz"], "cannot compress a deep EXR"),
        (vec!["--roulette", "0.5"], "roulette"),
        (vec!["--holdout-samples", "0"], "holdout_samples"),
        (vec!["--holdout-samples", "65"], "holdout_samples"),
    ] {
        let mut args = vec!["render", BUNNY, "-o", s(&flat), "--res", "8x8", "--deep", s(&deep)];
        args.extend(flags.iter().copied());
        let o = nimbus(&args);
        assert_eq!(o.status.code(), Some(2), "{flags:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{flags:?}: {}", stderr(&o));
        assert!(!flat.exists() && !deep.exists(), "{flags:?} wrote a file");
    }
    let o = nimbus(&["render", s(&bunny()), "-o", s(&flat), "--compression", "lzw"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("zip"), "names the choices: {}", stderr(&o));
}

/// A level-set sphere (world centre, radius) written to `dir/name`.
fn sphere_vdb(dir: &Path, name: &str, centre: glam::DVec3, radius: f64) -> PathBuf {
    let ls = sphere_level_set(LevelSetGrid::openvdb(0.05), centre, radius, 3.0, 3.0).unwrap();
    let path = dir.join(name);
    vdb::write_file(&path, &[Grid::float("sphere", GridClass::LevelSet, ls.into_field())], WriteOptions::default()).unwrap();
    path
}

#[test]
fn a_holdout_with_transmittance_1_leaves_the_image_bit_identical() {
    let dir = tempfile::tempdir().unwrap();
    let plain = dir.path().join("plain.exr");
    render(&plain, &[]);
    // A plane far behind the bunny (every step lies behind all of it), and a deep image whose
    // samples all have alpha 0.
    let behind = dir.path().join("behind.exr");
    render(&behind, &["--holdout-plane", "0,0,-1000,0,0,1"]);
    let zero_deep = dir.path().join("zero_deep.exr");
    let alpha0 = nimbus::render::DeepImage {
        width: 64,
        height: 48,
        window: nimbus::render::PixelWindow::full(64, 48),
        offsets: (0..=64 * 48).collect(),
        samples: vec![nimbus::render::DeepSample { z: 1.0, z_back: 100.0, rgba: [0.0; 4] }; 64 * 48],
        channel_alpha: None,
    };
    nimbus::oiio::write_deep(&zero_deep, &alpha0, Default::default(), &Default::default()).unwrap();
    let held = dir.path().join("held.exr");
    render(&held, &["--holdout-deep", s(&zero_deep)]);
    let bits = |p: &Path| read_exr(p).2.iter().flat_map(|q| q.map(f32::to_bits)).collect::<Vec<u32>>();
    assert_eq!(bits(&plain), bits(&behind), "plane behind everything");
    assert_eq!(bits(&plain), bits(&held), "deep holdout of alpha 0");
}

#[test]
fn a_holdout_plane_at_the_near_plane_gives_alpha_0() {
    let dir = tempfile::tempdir().unwrap();
    // The default camera looks down −Z from +Z; a scene file puts the near plane at depth 1.
    let scene = dir.path().join("s.toml");
    std::fs::write(
        &scene,
        format!(
            "[camera]\ntranslate = [0.0, 4.8, 30.0]\nnear = 1.0\n[[volume]]\nfile = \"{}\"\n[render]\nres = [32, 24]\n[[holdout]]\ntype = \"plane\"\npoint = [0.0, 0.0, 29.0]\nnormal = [0.0, 0.0, 1.0]\n",
            bunny().display()
        ),
    )
    .unwrap();
    let out = dir.path().join("o.exr");
    let o = nimbus(&["render", s(&scene), "-o", s(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let img = read_exr(&out);
    assert!(img.2.iter().all(|p| *p == [0.0; 4]), "everything held out: max {:?}", max_diff(&img.2, &vec![[0.0; 4]; img.2.len()]));
    // Without the holdout the bunny is there.
    let text = std::fs::read_to_string(&scene).unwrap();
    std::fs::write(&scene, &text[..text.find("[[holdout]]").unwrap()]).unwrap();
    assert!(nimbus(&["render", s(&scene), "-o", s(&out)]).status.success());
    assert!(read_exr(&out).2.iter().any(|p| p[3] > 0.5));
}

#[test]
fn bad_holdouts_are_refused_with_the_file_or_value() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o.exr");
    let obj = dir.path().join("empty.obj");
    std::fs::write(&obj, "# no faces\n").unwrap();
    let flat = dir.path().join("flat.exr");
    render(&flat, &[]);
    for (flags, needle) in [
        (vec!["--holdout-plane", "0,0,0,0,0,0"], "normal"),
        (vec!["--holdout-plane", "0,0,NaN,0,0,1"], "finite"),
        (vec!["--holdout-obj", s(&obj)], "empty.obj"),
        (vec!["--holdout-deep", s(&flat)], "flat image"),
        (vec!["--holdout-deep", "/nonexistent/d.exr"], "/nonexistent/d.exr"),
        (vec!["--holdout-levelset", s(&bunny())], "not a level set"),
    ] {
        let mut args = vec!["render", BUNNY, "-o", s(&out), "--res", "8x8"];
        args.extend(flags.iter().copied());
        let o = nimbus(&args);
        assert_eq!(o.status.code(), Some(2), "{flags:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{flags:?}: {}", stderr(&o));
        assert!(!out.exists());
    }
    // A deep holdout of another resolution.
    let deep = dir.path().join("d.exr");
    render(&dir.path().join("x.exr"), &["--deep", s(&deep)]);
    let o = nimbus(&["render", s(&bunny()), "-o", s(&out), "--res", "32x24", "--holdout-deep", s(&deep)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("64x48"), "{}", stderr(&o));
}

#[test]
fn geometric_holdouts_of_one_sphere_agree_as_level_set_mesh_and_deep_image() {
    let dir = tempfile::tempdir().unwrap();
    let c = glam::DVec3::new(0.0, 4.8, 0.0);
    let vdb = sphere_vdb(dir.path(), "sphere.vdb", c, 2.5);
    // An icosphere-like OBJ of the same sphere (fine UV sphere).
    let obj = dir.path().join("sphere.obj");
    let mut text = String::new();
    let (nu, nv) = (96, 48);
    for j in 0..=nv {
        for i in 0..nu {
            let (th, ph) = (std::f64::consts::PI * j as f64 / nv as f64, 2.0 * std::f64::consts::PI * i as f64 / nu as f64);
            let p = c + 2.5 * glam::DVec3::new(th.sin() * ph.cos(), th.cos(), th.sin() * ph.sin());
            text += &format!("v {} {} {}\n", p.x, p.y, p.z);
        }
    }
    for j in 0..nv {
        for i in 0..nu {
            let (a, b) = (j * nu + i + 1, j * nu + (i + 1) % nu + 1);
            let (c2, d) = (a + nu, b + nu);
            text += &format!("f {a} {b} {d}\nf {a} {d} {c2}\n");
        }
    }
    std::fs::write(&obj, text).unwrap();
    let (ls, mesh) = (dir.path().join("ls.exr"), dir.path().join("mesh.exr"));
    render(&ls, &["--holdout-levelset", s(&vdb), "--holdout-samples", "2"]);
    render(&mesh, &["--holdout-obj", s(&obj), "--holdout-samples", "2"]);
    let plain = dir.path().join("plain.exr");
    render(&plain, &[]);
    let (a, b, p) = (read_exr(&ls).2, read_exr(&mesh).2, read_exr(&plain).2);
    let mean = |x: &[[f32; 4]], y: &[[f32; 4]]| x.iter().zip(y).map(|(u, v)| (u[3] - v[3]).abs() as f64).sum::<f64>() / x.len() as f64;
    eprintln!("mean |alpha| difference: level set vs mesh {:.2e}, holdout vs none {:.2e}", mean(&a, &b), mean(&a, &p));
    assert!(mean(&a, &p) > 0.005, "the sphere holds out a visible part: {}", mean(&a, &p));
    assert!(mean(&a, &b) < 0.1 * mean(&a, &p), "level set vs mesh {} (holdout effect {})", mean(&a, &b), mean(&a, &p));
}

#[test]
fn a_deep_merge_with_a_sphere_has_no_matte_line_where_a_flat_one_sided_holdout_has_one() {
    let dir = tempfile::tempdir().unwrap();
    let c = glam::DVec3::new(0.0, 4.8, 0.0);
    let vdb = sphere_vdb(dir.path(), "sphere.vdb", c, 2.5);
    let grey = ["--absorb", "0.6,0.6,0.6", "--scatter", "8,8,8", "--samples", "4"];
    // The volume, deep and flat.
    let (vol, vol_deep) = (dir.path().join("vol.exr"), dir.path().join("vol_deep.exr"));
    render(&vol, &[&grey[..], &["--deep", s(&vol_deep), "--deep-tolerance", "1e-4"]].concat());
    // The sphere alone, black, deep, under the same camera: the scene keeps the bunny (density
    // 0) so that the default framing is the same; the sphere lies inside the bunny's box.
    let scene = dir.path().join("sphere.toml");
    std::fs::write(
        &scene,
        format!("[[volume]]\nfile = \"{}\"\n[[volume]]\nfile = \"{}\"\nshader = \"matte\"\ncolor = [0.0, 0.0, 0.0]\n", bunny().display(), vdb.display()),
    )
    .unwrap();
    let (sph, sph_deep) = (dir.path().join("sph.exr"), dir.path().join("sph_deep.exr"));
    let o = nimbus(&["render", s(&scene), "-o", s(&sph), "--res", "64x48", "--samples", "4", "--step-voxels", "1", "--density-mult", "0", "--deep", s(&sph_deep), "--deep-tolerance", "0"]);
    assert!(o.status.success(), "{}", stderr(&o));
    // The reference: the volume rendered with the sphere as a geometric holdout.
    let held = dir.path().join("held.exr");
    render(&held, &[&grey[..], &["--holdout-levelset", s(&vdb), "--holdout-samples", "4"]].concat());
    // Deep merge, flattened by OpenImageIO.
    let merged = dir.path().join("merged.exr");
    oiiotool(&[s(&vol_deep), s(&sph_deep), "--deepmerge", "--flatten", "-o", s(&merged)]);
    let (v, sp, h, m) = (read_exr(&vol).2, read_exr(&sph).2, read_exr(&held).2, read_exr(&merged).2);
    // Flat one-sided holdout: the whole volume pixel cut by the sphere's flat matte.
    let flat: Vec<[f32; 4]> = v.iter().zip(&sp).map(|(p, q)| p.map(|c| c * (1.0 - q[3]))).collect();
    // Silhouette pixels: partly covered by the sphere.
    let edge: Vec<usize> = (0..sp.len()).filter(|&i| sp[i][3] > 0.02 && sp[i][3] < 0.98).collect();
    assert!(edge.len() > 20, "{} silhouette pixels", edge.len());
    let err = |x: &[[f32; 4]]| {
        let e: Vec<f64> = edge.iter().map(|&i| (0..3).map(|c| (x[i][c] - h[i][c]).abs() as f64).fold(0.0, f64::max)).collect();
        (e.iter().sum::<f64>() / e.len() as f64, e.iter().cloned().fold(0.0, f64::max))
    };
    let (deep_mean, deep_max) = err(&m);
    let (flat_mean, flat_max) = err(&flat);
    let scale = edge.iter().map(|&i| h[i][0].max(h[i][1]).max(h[i][2]) as f64).fold(0.0, f64::max);
    eprintln!("silhouette ({} px, brightest {scale:.4}): deep merge mean {deep_mean:.2e} max {deep_max:.2e}; flat one-sided mean {flat_mean:.2e} max {flat_max:.2e}", edge.len());
    assert!(flat_mean > 10.0 * deep_mean, "the flat holdout shows a matte line the deep merge does not: deep {deep_mean:.2e}, flat {flat_mean:.2e}");
    assert!(deep_max <= 0.02 * scale.max(1e-3), "deep merge edge error {deep_max:.2e} vs brightness {scale:.3}");
}

/// A homogeneous slab of density 1 on 32 × 8 × 32 voxels of 0.125: world `[0, 4] × [0, 1] × [0, 4]`.
fn slab_vdb(dir: &Path) -> PathBuf {
    use glam::{DVec3, IVec3};
    use nimbus::field::SparseField;
    use nimbus::geom::Box3i;
    use nimbus::mapping::{Mapping, MatrixMapping};
    let b = Box3i::from_res(IVec3::new(32, 8, 32));
    let mut f = SparseField::new(b, b, 0.0f32);
    f.fill_box(b, 1.0, true);
    f.set_mapping(Mapping::Matrix(MatrixMapping::uniform(0.125, DVec3::ZERO, b)));
    let path = dir.join("slab.vdb");
    vdb::write_file(&path, &[Grid::float("density", GridClass::FogVolume, f)], WriteOptions::default()).unwrap();
    path
}

/// A scene seeing the slab straight down −Z through an orthographic camera (rays parallel to any
/// horizontal plane), `material` and `extra` TOML appended.
fn slab_scene(dir: &Path, material: &str, extra: &str) -> PathBuf {
    let slab = slab_vdb(dir);
    let scene = dir.join("slab.toml");
    std::fs::write(
        &scene,
        format!(
            "[camera]\nprojection = \"ortho\"\ntranslate = [2.0, 0.5, 10.0]\nrotate = [0.0, 0.0, 0.0]\nframe = 4.0\n\
             [[volume]]\nfile = \"{}\"\nmaterial = {material}\n[render]\nres = [32, 8]\nsamples = 2\n{extra}",
            slab.display()
        ),
    )
    .unwrap();
    scene
}

#[test]
fn holdout_shadows_cast_the_holdouts_shadow_on_the_volume_with_every_lighting_strategy() {
    let dir = tempfile::tempdir().unwrap();
    // Lit from straight above; a horizontal quad at y = 3 over the left half (x < 2) of the slab,
    // out of the camera's view (its rays run parallel to it, below it).
    let scene = slab_scene(dir.path(), "{ scatter = [2.0, 2.0, 2.0], absorb = [0.5, 0.5, 0.5] }", "[[light]]\ntype = \"distant\"\ndirection = [0.0, 1.0, 0.0]\ncolor = [1.0, 1.0, 1.0]\n");
    let quad = dir.path().join("quad.obj");
    std::fs::write(&quad, "v -1 3 -1\nv 2 3 -1\nv 2 3 5\nv -1 3 5\nf 1 2 3 4\n").unwrap();
    let run = |name: &str, extra: &[&str]| -> Vec<[f32; 4]> {
        let out = dir.path().join(name);
        let mut args = vec!["render", s(&scene), "-o", s(&out)];
        args.extend_from_slice(extra);
        let o = nimbus(&args);
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
        read_exr(&out).2
    };
    let bits = |v: &[[f32; 4]]| v.iter().flat_map(|p| p.map(f32::to_bits)).collect::<Vec<u32>>();
    let plain = run("plain.exr", &[]);
    assert!(plain.iter().all(|p| p[0] > 1e-3), "the slab is lit");
    // Off (the default): camera rays never meet the quad, so the image does not change.
    let off = run("off.exr", &["--holdout-obj", s(&quad)]);
    assert_eq!(bits(&plain), bits(&off), "a holdout out of view without holdout shadows");
    // On: the left half gets no light at all, the right half is untouched; alpha never changes.
    let on = run("on.exr", &["--holdout-obj", s(&quad), "--holdout-shadows"]);
    for y in 0..8 {
        for x in 0..32 {
            let (p, q) = (plain[y * 32 + x], on[y * 32 + x]);
            assert_eq!(p[3].to_bits(), q[3].to_bits(), "alpha at ({x}, {y})");
            if x < 15 {
                assert_eq!([q[0], q[1], q[2]], [0.0; 3], "shadowed pixel ({x}, {y})");
            } else if x > 16 {
                assert_eq!(p.map(f32::to_bits), q.map(f32::to_bits), "lit pixel ({x}, {y})");
            }
        }
    }
    // A plane holdout above everything shadows the whole slab.
    let plane = run("plane.exr", &["--holdout-plane", "0,3,0,0,1,0", "--holdout-shadows"]);
    assert!(plane.iter().zip(&plain).all(|(q, p)| q[0] == 0.0 && q[3] == p[3]), "a plane above casts its shadow everywhere");
    // Precomputed lighting sees the holdout too.
    for strategy in ["voxel", "dsm"] {
        let img = run(&format!("{strategy}.exr"), &["--holdout-obj", s(&quad), "--holdout-shadows", "--lighting", strategy]);
        let mean = |im: &[[f32; 4]], x0: usize, x1: usize| {
            let mut sum = 0.0f64;
            for y in 0..8 {
                for x in x0..x1 {
                    sum += im[y * 32 + x][0] as f64;
                }
            }
            sum / ((x1 - x0) * 8) as f64
        };
        let unheld = run(&format!("{strategy}_unheld.exr"), &["--lighting", strategy]);
        let (dark, lit, lit_unheld) = (mean(&img, 0, 12), mean(&img, 20, 32), mean(&unheld, 20, 32));
        assert!(dark < 0.01 * lit, "{strategy}: shadowed {dark} against lit {lit}");
        assert!((lit - lit_unheld).abs() < 0.01 * lit_unheld, "{strategy}: lit half {lit} against {lit_unheld} without the holdout");
    }
    // A deep holdout cannot cast shadows, and says so.
    let deep = dir.path().join("d.exr");
    let o = nimbus(&["render", s(&scene), "-o", s(&dir.path().join("x.exr")), "--deep", s(&deep)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = nimbus(&["render", s(&scene), "-o", s(&dir.path().join("y.exr")), "--holdout-deep", s(&deep), "--holdout-shadows"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("casts no shadows"), "{}", stderr(&o));
}

#[test]
fn rgb_deep_alpha_flattens_exactly_and_attenuates_each_channel_in_a_deep_merge() {
    let dir = tempfile::tempdir().unwrap();
    // A chromatic emitting, absorbing slab seen through its 4 units of depth: closed form per
    // channel T_c = exp(−4 σ_c), L_c = ε/σ_c (1 − T_c).
    let sigma = [0.6f64, 0.25, 0.05];
    let scene = slab_scene(dir.path(), "{ absorb = [0.6, 0.25, 0.05], scatter = [0.0, 0.0, 0.0], emission = [0.2, 0.2, 0.2] }\ninterpolation = \"nearest\"", "");
    let flat = dir.path().join("flat.exr");
    let (rgb, grey) = (dir.path().join("rgb.exr"), dir.path().join("grey.exr"));
    for (deep, mode) in [(&rgb, "rgb"), (&grey, "grey")] {
        let o = nimbus(&["render", s(&scene), "-o", s(&flat), "--deep", s(deep), "--deep-alpha", mode]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let info = oiiotool(&["--info", "-v", s(&rgb)]);
    assert!(info.contains("channel list: R, G, B, A, AR, AG, AB, Z, ZBack"), "{info}");
    let (_, _, f) = read_exr(&flat);
    // Nearest reads give a slab with sharp faces, as the closed form assumes; interior pixels keep
    // the jittered rays away from its sides.
    let interior = |k: usize| (1..31).contains(&(k % 32)) && (1..7).contains(&(k / 32));
    for (c, s) in sigma.iter().enumerate() {
        let l = 0.2 / s * (1.0 - (-4.0 * s).exp());
        let k = 4 * 32 + 16;
        assert!((f[k][c] as f64 - l).abs() < 1e-4, "flat channel {c}: {} against {l}", f[k][c]);
    }
    let rgb_img = nimbus::oiio::read_deep(&rgb).unwrap();
    let grey_img = nimbus::oiio::read_deep(&grey).unwrap();
    assert!(rgb_img.channel_alpha.is_some() && grey_img.channel_alpha.is_none());
    // Flattening with each channel under its own alpha gives the flat render.
    let d = max_diff(&rgb_img.flatten().pixels, &f);
    assert!(d.iter().all(|&e| e < 1e-5), "rgb flatten against the flat render: {d:?}");
    // A deep merge with an opaque white card behind the slab: what comes through is T_c per
    // channel with per-channel alpha; grey alpha lets the mean through in every channel.
    let behind = |img: &nimbus::render::DeepImage, k: usize| -> [f64; 3] {
        let mut t = [1.0f64; 3];
        for j in img.offsets[k]..img.offsets[k + 1] {
            let a = img.channel_alpha.as_ref().map_or([img.samples[j].rgba[3]; 3], |c| c[j]);
            for c in 0..3 {
                t[c] *= 1.0 - a[c] as f64;
            }
        }
        t
    };
    let (mut err_rgb, mut err_grey) = (0.0f64, 0.0f64);
    for k in (0..32 * 8).filter(|&k| interior(k)) {
        let (tr, tg) = (behind(&rgb_img, k), behind(&grey_img, k));
        for (c, s) in sigma.iter().enumerate() {
            let t = (-4.0 * s).exp();
            err_rgb = err_rgb.max((tr[c] - t).abs());
            err_grey = err_grey.max((tg[c] - t).abs());
        }
    }
    assert!(err_rgb < 1e-4, "per-channel transmittance behind the slab off by {err_rgb}");
    assert!(err_grey > 0.2, "grey alpha cannot carry a chromatic transmittance (off by {err_grey})");
    // Bad values are refused.
    let o = nimbus(&["render", s(&scene), "-o", s(&flat), "--deep", s(&rgb), "--deep-alpha", "purple"]);
    assert!(!o.status.success() && stderr(&o).contains("expected grey or rgb"), "{}", stderr(&o));
}

//! End-to-end tests of `nimbus render`: the binary on vdb_tool volumes and scene files.

mod common;

use common::{fog_file, gradient_file, nimbus, s, sphere_file, stderr};
use nimbus::field::SparseField;
use nimbus::geom::Box3i;
use nimbus::grid::{Grid, GridClass};
use nimbus::vdb::{self, WriteOptions};
use std::path::{Path, PathBuf};
use std::process::Output;

/// Width, height and RGBA pixels (row 0 at the top) of an EXR.
fn read_exr(p: &Path) -> (usize, usize, Vec<[f32; 4]>) {
    use exr::prelude::*;
    let img = read_first_rgba_layer_from_file(
        p,
        |res, _| (res.width(), res.height(), vec![[0f32; 4]; res.width() * res.height()]),
        |(w, _, px), pos, (r, g, b, a): (f32, f32, f32, f32)| px[pos.y() * *w + pos.x()] = [r, g, b, a],
    )
    .expect("read exr");
    img.layer_data.channel_data.pixels
}

fn pixel(img: &(usize, usize, Vec<[f32; 4]>), x: usize, y: usize) -> [f32; 4] {
    img.2[y * img.0 + x]
}

/// Asserts failure with a message containing `needle`, and that `out` was not created.
fn assert_fails(o: &Output, needle: &str, out: &Path) {
    assert!(!o.status.success(), "expected failure, stderr: {}", stderr(o));
    let e = stderr(o);
    assert!(e.contains(needle), "stderr does not mention {needle:?}: {e}");
    assert!(!out.exists(), "{} must not be written on error", out.display());
}

#[test]
fn fog_sphere_renders_to_exr_and_png() {
    let dir = tempfile::tempdir().unwrap();
    let fog = fog_file(dir.path(), "fog.vdb");
    let (exr, png) = (dir.path().join("fog.exr"), dir.path().join("fog.png"));
    let o = nimbus(&["render", s(&fog), "-o", s(&exr), "--png", s(&png), "--res", "64x48"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(png.exists());
    let img = read_exr(&exr);
    assert_eq!((img.0, img.1), (64, 48));
    let c = pixel(&img, 32, 24);
    assert!(c[3] > 0.5, "centre alpha {c:?}");
    assert!(c[0] > 0.0, "centre is lit {c:?}");
    // Default material: σs = 1.5, σa = 0.1 per voxel (grey), isotropic phase, distant light 0.7:
    // single scattering gives L ≤ albedo · 0.7/(4π) · (1 − T) = albedo · 0.7/(4π) · alpha.
    let bound = (1.5 / 1.6) * 0.7 / (4.0 * std::f32::consts::PI);
    for p in &img.2 {
        assert!((0.0..=1.0).contains(&p[3]), "alpha {p:?}");
        for ch in &p[..3] {
            assert!(*ch >= 0.0 && *ch <= p[3] * bound * 1.0001 + 1e-7, "premultiplied bound {p:?}");
        }
    }
    // Corners are outside the sphere's silhouette.
    assert_eq!(pixel(&img, 0, 0), [0.0; 4]);
}

#[test]
fn level_set_is_rendered_as_a_surface_with_a_note() {
    let dir = tempfile::tempdir().unwrap();
    let ls = sphere_file(dir.path(), "ls.vdb");
    let exr = dir.path().join("ls.exr");
    let o = nimbus(&["render", s(&ls), "-o", s(&exr), "--res", "32x32"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("level set"), "{}", stderr(&o));
    assert_eq!(pixel(&read_exr(&exr), 16, 16)[3], 1.0, "surfaces are opaque");
}

#[test]
fn threads_do_not_change_the_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let fog = fog_file(dir.path(), "fog.vdb");
    let (a, b) = (dir.path().join("a.exr"), dir.path().join("b.exr"));
    for (out, t) in [(&a, "1"), (&b, "4")] {
        let o = nimbus(&["render", s(&fog), "-o", s(out), "--res", "40x30", "--samples", "2", "--threads", t]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
}

#[test]
fn half_exr_matches_float_to_half_precision() {
    let dir = tempfile::tempdir().unwrap();
    let fog = fog_file(dir.path(), "fog.vdb");
    let (f, h) = (dir.path().join("f.exr"), dir.path().join("h.exr"));
    assert!(nimbus(&["render", s(&fog), "-o", s(&f), "--res", "24x24"]).status.success());
    assert!(nimbus(&["render", s(&fog), "-o", s(&h), "--res", "24x24", "--half"]).status.success());
    let (fi, hi) = (read_exr(&f), read_exr(&h));
    assert!(std::fs::metadata(&h).unwrap().len() < std::fs::metadata(&f).unwrap().len());
    for (p, q) in fi.2.iter().zip(&hi.2) {
        for k in 0..4 {
            assert!((p[k] - q[k]).abs() <= 1e-3 * p[k].abs() + 1e-7, "{p:?} vs {q:?}");
        }
    }
}

fn write_scene(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn scene_file_with_two_volumes() {
    let dir = tempfile::tempdir().unwrap();
    fog_file(dir.path(), "fog.vdb");
    let scene = write_scene(
        dir.path(),
        "two.toml",
        r#"
[camera]
translate = [0.0, 0.0, 8.0]
fov = 60.0

[[light]]
type = "distant"
direction = [0.0, 1.0, 1.0]
color = [2.0, 2.0, 2.0]

[[volume]]
file = "fog.vdb"
translate = [-1.6, 0.0, 0.0]
material = { scatter = [20.0, 20.0, 20.0], absorb = [1.0, 1.0, 1.0] }

[[volume]]
file = "fog.vdb"
grid = "fog"
translate = [1.6, 0.0, 0.0]
scale = 0.5
material = { scatter = [5.0, 5.0, 5.0], emission = [1.0, 0.0, 0.0], phase = "hg:0.3" }

[render]
res = [96, 48]
step_voxels = 0.5
"#,
    );
    let exr = dir.path().join("two.exr");
    let o = nimbus(&["render", s(&scene), "-o", s(&exr)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let img = read_exr(&exr);
    // x = ±1.6 at depth 8 with a 60° fov maps to columns 48 ∓ 1.6/(2·8·tan30°)·96 ≈ 48 ∓ 16.6.
    let left = pixel(&img, 31, 24);
    let right = pixel(&img, 65, 24);
    let gap = pixel(&img, 48, 24);
    assert!(left[3] > 0.5, "left {left:?}");
    assert!(right[3] > 0.1, "right {right:?}");
    assert!(right[0] > right[1], "right volume emits red {right:?}");
    assert_eq!(gap[3], 0.0, "nothing between the volumes {gap:?}");
    // The right volume is scaled by 0.5: its silhouette is half as wide.
    let width = |y: usize, r: std::ops::Range<usize>| r.filter(|&x| pixel(&img, x, y)[3] > 0.0).count();
    let (wl, wr) = (width(24, 0..48), width(24, 48..96));
    assert!(wr * 3 < wl * 2 && wr * 3 > wl, "widths {wl} {wr}");
}

#[test]
fn command_line_overrides_scene_values() {
    let dir = tempfile::tempdir().unwrap();
    fog_file(dir.path(), "fog.vdb");
    let scene = write_scene(dir.path(), "s.toml", "[[volume]]\nfile = \"fog.vdb\"\n[render]\nres = [20, 10]\n");
    let exr = dir.path().join("s.exr");
    let o = nimbus(&["render", s(&scene), "-o", s(&exr), "--res", "12x8"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let img = read_exr(&exr);
    assert_eq!((img.0, img.1), (12, 8));
}

#[test]
fn unknown_grid_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let fog = fog_file(dir.path(), "fog.vdb");
    let exr = dir.path().join("x.exr");
    let o = nimbus(&["render", s(&fog), "-o", s(&exr), "--grid", "nope"]);
    assert_fails(&o, "nope", &exr);
}

#[test]
fn file_without_float_grid_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let g = gradient_file(dir.path(), "grad.vdb");
    let exr = dir.path().join("x.exr");
    assert_fails(&nimbus(&["render", s(&g), "-o", s(&exr)]), "no float grid", &exr);
}

#[test]
fn empty_grid_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let b = Box3i::from_res(glam::IVec3::splat(8));
    let grid = Grid::float("empty", GridClass::FogVolume, SparseField::new(b, b, 0.0f32));
    let path = dir.path().join("empty.vdb");
    vdb::write_file(&path, &[grid], WriteOptions::default()).unwrap();
    let exr = dir.path().join("x.exr");
    assert_fails(&nimbus(&["render", s(&path), "-o", s(&exr)]), "no active voxels", &exr);
}

#[test]
fn camera_inside_the_volume_renders() {
    // Documented result: the camera sees the medium from inside (rays start at the near plane).
    let dir = tempfile::tempdir().unwrap();
    let fog = fog_file(dir.path(), "fog.vdb");
    let exr = dir.path().join("in.exr");
    let o = nimbus(&["render", s(&fog), "-o", s(&exr), "--translate", "0,0,0", "--res", "16x16"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let img = read_exr(&exr);
    // Every ray starts inside the unit sphere of density ~1 and σt = 1.6 per voxel: nearly opaque.
    for p in &img.2 {
        assert!(p[3] > 0.9, "{p:?}");
    }
}

#[test]
fn camera_looking_away_gives_an_empty_image() {
    let dir = tempfile::tempdir().unwrap();
    let fog = fog_file(dir.path(), "fog.vdb");
    for (name, args) in [
        // Behind the volume, looking down −Z away from it.
        ("behind.exr", vec!["--translate", "0,0,-5"]),
        // In front, looking at a point away from it.
        ("away.exr", vec!["--translate", "0,0,5", "--lookat", "0,0,10"]),
        // Facing it, but the far plane is before it.
        ("far.exr", vec!["--translate", "0,0,5", "--far", "3"]),
    ] {
        let exr = dir.path().join(name);
        let mut a = vec!["render", s(&fog), "-o", s(&exr), "--res", "16x16"];
        a.extend(args);
        let o = nimbus(&a);
        assert!(o.status.success(), "{}", stderr(&o));
        let img = read_exr(&exr);
        assert!(img.2.iter().all(|p| *p == [0.0; 4]), "{name} is not empty");
    }
}

#[test]
fn zero_size_image_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let fog = fog_file(dir.path(), "fog.vdb");
    let exr = dir.path().join("x.exr");
    assert_fails(&nimbus(&["render", s(&fog), "-o", s(&exr), "--res", "0x10"]), "0x10", &exr);
}

#[test]
fn bad_light_intensity_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let fog = fog_file(dir.path(), "fog.vdb");
    let exr = dir.path().join("x.exr");
    for l in ["0,1,0,-1,1,1", "0,1,0,nan,1,1"] {
        assert_fails(&nimbus(&["render", s(&fog), "-o", s(&exr), "--light", l]), "light 1", &exr);
    }
    assert_fails(&nimbus(&["render", s(&fog), "-o", s(&exr), "--point-light", "0,3,0,1,-2,1"]), "intensity", &exr);
}

#[test]
fn malformed_scene_names_the_line() {
    let dir = tempfile::tempdir().unwrap();
    fog_file(dir.path(), "fog.vdb");
    let exr = dir.path().join("x.exr");
    let bad = write_scene(dir.path(), "bad.toml", "[[volume]]\nfile = \"fog.vdb\"\nscale = [1.0, 2.0\n");
    assert_fails(&nimbus(&["render", s(&bad), "-o", s(&exr)]), "bad.toml:3:", &exr);
    let unknown = write_scene(dir.path(), "unk.toml", "[[volume]]\nfile = \"fog.vdb\"\n\n[camera]\nzoom = 2\n");
    assert_fails(&nimbus(&["render", s(&unknown), "-o", s(&exr)]), "unk.toml:5:", &exr);
    let novol = write_scene(dir.path(), "novol.toml", "[render]\nres = [8, 8]\n");
    assert_fails(&nimbus(&["render", s(&novol), "-o", s(&exr)]), "no volume", &exr);
}

#[test]
fn interpolation_scene_key_and_option_are_honoured() {
    let dir = tempfile::tempdir().unwrap();
    fog_file(dir.path(), "fog.vdb");
    let render = |name: &str, key: Option<&str>, extra: &[&str]| {
        let key = key.map_or(String::new(), |k| format!("interpolation = \"{k}\"\n"));
        let scene = write_scene(dir.path(), &format!("{name}.toml"), &format!("[[volume]]\nfile = \"fog.vdb\"\n{key}[render]\nres = [24, 16]\n"));
        let exr = dir.path().join(format!("{name}.exr"));
        let o = nimbus(&[&["render", s(&scene), "-o", s(&exr)], extra].concat());
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        read_exr(&exr).2
    };
    let default = render("default", None, &[]);
    let tri = render("tri", Some("trilinear"), &[]);
    let near = render("near", Some("nearest"), &[]);
    let cubic = render("cubic", Some("cubic"), &[]);
    let cli = render("cli", Some("trilinear"), &["--interp", "nearest"]);
    let max_diff = |a: &[[f32; 4]], b: &[[f32; 4]]| {
        a.iter().zip(b).flat_map(|(p, q)| (0..4).map(move |c| (p[c] - q[c]).abs())).fold(0.0f32, f32::max)
    };
    assert_eq!(default, tri, "trilinear is the default");
    assert_eq!(cli, near, "--interp overrides the scene key");
    let (dn, dc) = (max_diff(&near, &tri), max_diff(&cubic, &tri));
    let alpha = |a: &[[f32; 4]]| a.iter().map(|p| p[3] as f64).sum::<f64>();
    eprintln!(
        "max |nearest − trilinear| {dn}, |cubic − trilinear| {dc}; total alpha tri {:.3} near {:.3} cubic {:.3}",
        alpha(&tri),
        alpha(&near),
        alpha(&cubic)
    );
    assert!(dn > 1e-3 && dc > 1e-4, "nearest {dn}, cubic {dc}");
    // Unknown names are errors naming the choices; nothing is written.
    let bad = write_scene(dir.path(), "bad.toml", "[[volume]]\nfile = \"fog.vdb\"\ninterpolation = \"quartic\"\n");
    let exr = dir.path().join("bad.exr");
    assert_fails(&nimbus(&["render", s(&bad), "-o", s(&exr)]), "interpolation 'quartic': expected nearest, trilinear or cubic", &exr);
    let fog = dir.path().join("fog.vdb");
    assert_fails(&nimbus(&["render", s(&fog), "-o", s(&exr), "--interp", "bicubic"]), "expected nearest, trilinear or cubic", &exr);
}

//! Bounded property/fuzz tests of every input nimbus reads: scene TOML (parsed and prepared), OBJ
//! text, and `.vdb` files (truncated, bit-flipped, zeroed, lengths made huge). Each case must end
//! in a value or a typed error: no panic, no crash, no hang, no partial output. `make test` runs
//! `NIMBUS_FUZZ_CASES` (default 2000; `.vdb` files a twentieth of that, each read by a child process) cases per input; `make fuzz` runs 50 000.

mod common;

use common::Lcg;
use nimbus::mesh::{ObjOptions, load_obj_str};
use nimbus::scene::{Loader, SceneSpec};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

fn cases() -> usize {
    std::env::var("NIMBUS_FUZZ_CASES").ok().and_then(|s| s.parse().ok()).unwrap_or(2000)
}

/// Tokens that stress parsers and ranges.
const NASTY: [&str; 24] = [
    "nan", "inf", "-inf", "-1", "0", "1e308", "-1e308", "1e-320", "4294967296", "-2147483649", "\"\"", "[]", "[0,0,0]",
    "[nan,nan,nan]", "[1e300,1e300,1e300]", "{}", "true", "\"\u{feff}\"", "\"ä\"", "=", "[[", "#", "\n", "99999999999999999999",
];

/// One random mutation of `text`: a byte flipped, a token replaced by a nasty one, a line
/// duplicated or removed, or the text cut short.
fn mutate(rng: &mut Lcg, text: &str) -> String {
    let mut b = text.as_bytes().to_vec();
    match rng.range(0, 4) {
        0 if !b.is_empty() => {
            let i = rng.range(0, b.len() as i32 - 1) as usize;
            b[i] ^= 1 << rng.range(0, 7);
        }
        1 => {
            let words: Vec<&str> = text.split(|c: char| c.is_whitespace() || c == ',').collect();
            let w = words[rng.range(0, words.len() as i32 - 1) as usize];
            let n = NASTY[rng.range(0, NASTY.len() as i32 - 1) as usize];
            if !w.is_empty() {
                return text.replacen(w, n, 1);
            }
        }
        2 => {
            let mut lines: Vec<&str> = text.lines().collect();
            let i = rng.range(0, lines.len() as i32 - 1) as usize;
            if rng.next_f64() < 0.5 {
                lines.remove(i);
            } else {
                lines.insert(i, lines[i]);
            }
            return lines.join("\n");
        }
        _ => b.truncate(rng.range(0, b.len() as i32) as usize),
    }
    String::from_utf8_lossy(&b).into_owned()
}

/// A small fog box as a .vdb in `dir`.
fn small_vdb(dir: &Path) -> PathBuf {
    use nimbus::field::SparseField;
    use nimbus::geom::Box3i;
    use nimbus::grid::{Grid, GridClass};
    let b = Box3i::from_res(glam::IVec3::splat(12));
    let mut f = SparseField::new(b, b, 0.0f32);
    f.fill_box(Box3i::new(glam::IVec3::splat(2), glam::IVec3::splat(9)), 1.0, true);
    let p = dir.join("box.vdb");
    nimbus::vdb::write_file(&p, &[Grid::float("density", GridClass::FogVolume, f)], Default::default()).unwrap();
    p
}

const SCENE: &str = r#"
[camera]
fov = 40.0
near = 0.01
[[light]]
type = "point"
position = [0.0, 6.0, 4.0]
color = [60.0, 30.0, 10.0]
[[light]]
type = "spot"
position = [0.0, 20.0, 0.0]
axis = [0.0, -1.0, 0.0]
color = [100.0, 100.0, 100.0]
cone_angle = 20.0
soft_edge = 5.0
[[volume]]
file = "box.vdb"
scale = 0.8
material = { scatter = [12.0, 12.0, 12.0], absorb = [0.5, 0.5, 0.5], density_mult = 1.0, phase = "hg:0.3" }
[render]
res = [16, 8]
step_voxels = 0.75
samples = 2
cutoff = 1e-4
lighting = "dsm"
lighting_res = 64
[film]
crop = [1, 1, 9, 7]
passes = ["depth", "alpha", "light1"]
[shutter]
open = 0.0
close = 0.0
"#;

#[test]
fn scene_toml_never_panics() {
    let dir = tempfile::tempdir().unwrap();
    small_vdb(dir.path());
    let scene_path = dir.path().join("scene.toml");
    let mut rng = Lcg(14);
    let (mut parsed, mut prepared) = (0, 0);
    for i in 0..cases() {
        let text = mutate(&mut rng, SCENE);
        let r = catch_unwind(AssertUnwindSafe(|| {
            let Ok(spec) = SceneSpec::parse(&text, &scene_path) else { return (false, false) };
            let ok = nimbus::scene::prepare(&spec, &mut Loader::new(), &nimbus::progress::Silent).is_ok();
            (true, ok)
        }));
        let (p, q) = r.unwrap_or_else(|_| panic!("case {i} panicked on:\n{text}"));
        parsed += p as usize;
        prepared += q as usize;
    }
    // The mutations are small: many scenes still parse and prepare.
    assert!(parsed > cases() / 10 && prepared > cases() / 20, "{parsed} parsed, {prepared} prepared");
}

#[test]
fn obj_loader_never_panics() {
    let base: Vec<String> = ["blender_cube.obj", "max_box_negative.obj", "zbrush_ngon.obj"]
        .iter()
        .map(|f| String::from_utf8_lossy(&std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/obj").join(f)).unwrap()).into_owned())
        .collect();
    let mut rng = Lcg(15);
    let mut loaded = 0;
    for i in 0..cases() {
        let mut text = base[i % base.len()].clone();
        for _ in 0..rng.range(1, 3) {
            text = mutate(&mut rng, &text);
        }
        let r = catch_unwind(AssertUnwindSafe(|| load_obj_str(&text, Path::new("fuzz.obj"), &ObjOptions::default())));
        match r {
            Err(_) => panic!("case {i} panicked on:\n{text}"),
            Ok(Ok(m)) => {
                loaded += 1;
                assert!(m.mesh.positions.iter().all(|p| p.is_finite()), "case {i}");
                assert!(m.mesh.triangles.iter().flatten().all(|&k| (k as usize) < m.mesh.positions.len()), "case {i}");
            }
            Ok(Err(e)) => assert!(e.to_string().contains("fuzz.obj"), "case {i}: error does not name the file: {e}"),
        }
    }
    assert!(loaded > cases() / 10, "{loaded} loaded");
}

/// Damaged copies of a valid .vdb are read in a child process each (`vdb_read_one`), so that a
/// crash in OpenVDB shows up as a failed case rather than killing the suite.
#[test]
fn damaged_vdb_files_are_errors_not_crashes() {
    let dir = tempfile::tempdir().unwrap();
    let good = std::fs::read(small_vdb(dir.path())).unwrap();
    let mut rng = Lcg(16);
    let n = (cases() / 20).max(40);
    let mut files = Vec::new();
    for i in 0..n {
        let mut b = good.clone();
        match i % 4 {
            0 => b.truncate(rng.range(0, good.len() as i32 - 1) as usize),
            1 => {
                for _ in 0..rng.range(1, 4) {
                    let k = rng.range(0, b.len() as i32 - 1) as usize;
                    b[k] ^= 1 << rng.range(0, 7);
                }
            }
            2 => {
                let k = rng.range(0, b.len() as i32 - 9) as usize;
                let len = rng.range(1, 64) as usize;
                let end = (k + len).min(b.len());
                b[k..end].fill(0);
            }
            _ => {
                // A length or count field made huge: 4 or 8 bytes of 0xff somewhere.
                let k = rng.range(0, b.len() as i32 - 9) as usize;
                let w = if rng.next_f64() < 0.5 { 4 } else { 8 };
                b[k..k + w].fill(0xff);
            }
        }
        let p = dir.path().join(format!("bad{i}.vdb"));
        std::fs::write(&p, &b).unwrap();
        files.push(p);
    }
    let mut crashes = Vec::new();
    for p in &files {
        let exr = p.with_extension("exr");
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_nimbus"))
            .args(["render", p.to_str().unwrap(), "-o", exr.to_str().unwrap(), "--res", "4x4"])
            .output()
            .unwrap();
        match o.status.code() {
            Some(0) => assert!(exr.exists()),
            Some(2) | Some(3) => assert!(!exr.exists(), "{}: failed but wrote its output", p.display()),
            other => crashes.push(format!("{}: exit {other:?}: {}", p.display(), String::from_utf8_lossy(&o.stderr))),
        }
    }
    assert!(crashes.is_empty(), "{} of {n} damaged files crashed nimbus:\n{}", crashes.len(), crashes.join("\n"));
}

/// PLY (ASCII and binary little endian) and CSV point files, mutated like the OBJs, and binary
/// PLYs with bytes flipped: the loaders never panic; a loaded cloud has one entry per point in
/// every attribute; every error names the file.
#[test]
fn point_loaders_never_panic() {
    use nimbus::model::load_points;
    let dir = tempfile::tempdir().unwrap();
    let rows: Vec<[f32; 11]> = (0..6).map(|i| {
        let t = i as f32;
        [t, 0.5 * t, -t, 1.0, 0.0, 0.5, 0.1 + 0.01 * t, 1.0, 0.9, 0.5, 0.1]
    }).collect();
    let names = ["x", "y", "z", "vx", "vy", "vz", "pscale", "density", "r", "g", "b"];
    let csv = std::iter::once(names.join(","))
        .chain(rows.iter().map(|r| r.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(",")))
        .collect::<Vec<_>>()
        .join("\n");
    let header = |format: &str| {
        let mut h = format!("ply\nformat {format} 1.0\nelement vertex {}\n", rows.len());
        for n in names {
            h += &format!("property float {n}\n");
        }
        h + "end_header\n"
    };
    let ply_ascii = header("ascii") + &rows.iter().map(|r| r.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(" ")).collect::<Vec<_>>().join("\n");
    let mut ply_bin = header("binary_little_endian").into_bytes();
    for r in &rows {
        for v in r {
            ply_bin.extend_from_slice(&v.to_le_bytes());
        }
    }
    let mut rng = Lcg(17);
    let mut loaded = 0;
    for i in 0..cases() {
        let (name, bytes): (&str, Vec<u8>) = match i % 3 {
            0 => ("fuzz.csv", { let mut t = csv.clone(); for _ in 0..rng.range(1, 3) { t = mutate(&mut rng, &t); } t.into_bytes() }),
            1 => ("fuzz.ply", { let mut t = ply_ascii.clone(); for _ in 0..rng.range(1, 3) { t = mutate(&mut rng, &t); } t.into_bytes() }),
            _ => ("fuzz.ply", {
                let mut b = ply_bin.clone();
                for _ in 0..rng.range(1, 4) {
                    let k = rng.range(0, b.len() as i32 - 1) as usize;
                    b[k] ^= 1 << rng.range(0, 7);
                }
                if rng.next_f64() < 0.3 {
                    b.truncate(rng.range(0, b.len() as i32) as usize);
                }
                b
            }),
        };
        let path = dir.path().join(name);
        std::fs::write(&path, &bytes).unwrap();
        match catch_unwind(AssertUnwindSafe(|| load_points(&path))) {
            Err(_) => panic!("case {i} ({name}) panicked on:\n{}", String::from_utf8_lossy(&bytes)),
            Ok(Ok(pc)) => {
                loaded += 1;
                let n = pc.len();
                let lens = [pc.v.as_ref().map(Vec::len), pc.pscale.as_ref().map(Vec::len), pc.density.as_ref().map(Vec::len), pc.cd.as_ref().map(Vec::len)];
                assert!(lens.iter().flatten().all(|&l| l == n), "case {i}: attribute lengths {lens:?} for {n} points");
            }
            Ok(Err(e)) => assert!(e.to_string().contains(name), "case {i}: error does not name the file: {e}"),
        }
    }
    assert!(loaded > cases() / 10, "{loaded} loaded");
}

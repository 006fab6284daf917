//! Files users trust nimbus with: `convert` loses nothing and never writes over its input;
//! outputs that are symlinks, FIFOs or device nodes are followed or written in place.

mod common;

use common::{int_grid_file, nimbus, s, stderr, vdb_tool};
use nimbus::vdb::{self, FileMetadata, MetaValue, WriteOptions};
use std::os::unix::fs::{FileTypeExt, MetadataExt};
use std::path::{Path, PathBuf};
use std::process::Command;

fn fog(dir: &Path) -> PathBuf {
    vdb_tool(dir, &["-quiet", "-sphere", "r=1.0", "d=24", "-ls2fog", "name=fog", "-o", "fog.vdb"]);
    dir.join("fog.vdb")
}

/// `ints.vdb` (an int32 grid and a float grid) rewritten with file-level metadata.
fn file_with_metadata(dir: &Path) -> PathBuf {
    let src = int_grid_file(dir, "ints.vdb");
    let grids = vdb::read_grids_opaque(&src, &["ints".into(), "density".into()]).unwrap();
    let meta = FileMetadata::new(&[
        ("creator".into(), MetaValue::String("houdini 20".into())),
        ("frame".into(), MetaValue::Int32(1001)),
        ("fps".into(), MetaValue::Double(23.976)),
    ])
    .unwrap();
    let out = dir.join("meta.vdb");
    let refs: Vec<_> = grids.iter().collect();
    vdb::write_grids_with(&out, &refs, Some(&meta), WriteOptions::default()).unwrap();
    out
}

fn vdb_print_m(p: &Path) -> String {
    let o = Command::new("vdb_print").arg("-m").arg(p).output().expect("vdb_print");
    assert!(o.status.success(), "vdb_print {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn file_metadata_is_kept_and_other_grids_are_listed_or_passed_through() {
    let dir = tempfile::tempdir().unwrap();
    let src = file_with_metadata(dir.path());
    // OpenVDB itself sees the file metadata we wrote.
    let text = vdb_print_m(&src);
    assert!(text.contains("creator: houdini 20") && text.contains("frame: 1001"), "{text}");

    // Default: the int32 grid is left out, with a warning naming it; file metadata is kept.
    let out = dir.path().join("out.vdb");
    let o = nimbus(&["convert", s(&src), s(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("'ints'") && stderr(&o).contains("int32"), "{}", stderr(&o));
    assert!(stderr(&o).contains("3 file metadata entries"), "{}", stderr(&o));
    let meta = vdb::read_file_metadata(&out).unwrap();
    assert_eq!(meta.entries(), vdb::read_file_metadata(&src).unwrap().entries());
    assert_eq!(
        meta.entries().iter().find(|(k, _)| k == "fps").map(|(_, v)| v.clone()),
        Some(MetaValue::Double(23.976))
    );
    let names: Vec<String> = vdb::list_grids(&out).unwrap().into_iter().map(|d| d.name).collect();
    assert_eq!(names, ["density"]);

    // --pass-through: the int32 grid arrives unchanged (OpenVDB's own statistics of it agree).
    let all = dir.path().join("all.vdb");
    let o = nimbus(&["convert", s(&src), s(&all), "--pass-through"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let listed = vdb::list_grids(&all).unwrap();
    let ints = listed.iter().find(|d| d.name == "ints").expect("ints passed through");
    assert_eq!(ints.value_type, "int32");
    let text = vdb_print_m(&all);
    assert!(text.contains("creator: houdini 20"), "{text}");
    let stats = |p: &Path| {
        let o = Command::new("vdb_print").arg("-l").arg(p).output().unwrap();
        let t = String::from_utf8_lossy(&o.stdout).into_owned();
        let i = t.find("Name: ints").expect("ints listed");
        let block = &t[i..];
        let end = block.find("Memory footprint").unwrap();
        block[..end].to_string()
    };
    assert_eq!(stats(&src), stats(&all), "the int32 grid is unchanged");
    assert!(stats(&all).contains("Min value: -3") && stats(&all).contains("Max value: 7"));

    // --pass-through with --grid is refused by the command line.
    let o = nimbus(&["convert", s(&src), s(&all), "--pass-through", "--grid", "density"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

#[test]
fn convert_refuses_to_write_over_its_input() {
    let dir = tempfile::tempdir().unwrap();
    let src = file_with_metadata(dir.path());
    let before = std::fs::read(&src).unwrap();
    let link = dir.path().join("link.vdb");
    std::os::unix::fs::symlink("meta.vdb", &link).unwrap();
    let hard = dir.path().join("hard.vdb");
    std::fs::hard_link(&src, &hard).unwrap();
    let dotted = dir.path().join(".").join("meta.vdb");
    for out in [&src, &link, &hard, &dotted] {
        let o = nimbus(&["convert", s(&src), s(out)]);
        assert_eq!(o.status.code(), Some(2), "{}: {}", out.display(), stderr(&o));
        assert!(stderr(&o).contains("is the input file"), "{}", stderr(&o));
        // Also the other way round: input through the link, output the file.
        let o = nimbus(&["convert", s(out), s(&src)]);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    }
    assert_eq!(std::fs::read(&src).unwrap(), before, "input untouched");
    assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
}

#[test]
fn a_grid_asked_for_twice_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let src = fog(dir.path());
    let out = dir.path().join("out.vdb");
    let o = nimbus(&["convert", s(&src), s(&out), "--grid", "fog", "--grid", "fog"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("\"fog\"") && stderr(&o).contains("more than once"), "{}", stderr(&o));
    assert!(!out.exists());
}

#[test]
fn grids_sharing_a_name_are_all_converted() {
    // Two different grids called "d" (OpenVDB allows it; "d[1]" names the second).
    let dir = tempfile::tempdir().unwrap();
    let src = int_grid_file(dir.path(), "ints.vdb");
    let density = vdb::read_grids(&src, Some(&["density".into()])).unwrap().remove(0);
    let mut raw = density.to_raw().unwrap();
    raw.leaf_values.iter_mut().for_each(|v| *v *= 3.0);
    let tripled = vdb::VdbGrid::from_raw(&raw).unwrap();
    let two = dir.path().join("two.vdb");
    vdb::write_grids(&two, &[&density, &tripled], WriteOptions::default()).unwrap();
    let out = dir.path().join("out.vdb");
    let o = nimbus(&["convert", s(&two), s(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let back = vdb::read_file(&out, None).unwrap();
    let vals: Vec<f32> = back.grids.iter().map(|(g, _)| g.as_float().unwrap().value(glam::IVec3::ZERO)).collect();
    assert_eq!(vals, [0.5, 1.5], "both grids, in file order, each with its own data");
    assert!(back.grids.iter().all(|(g, _)| g.name == "density"));
}

#[test]
fn outputs_through_symlinks_fifos_and_devices_are_never_replaced() {
    let dir = tempfile::tempdir().unwrap();
    let src = fog(dir.path());
    // A symlink: its target is replaced, the link stays.
    let target = dir.path().join("target.vdb");
    std::fs::write(&target, b"old").unwrap();
    let link = dir.path().join("link.vdb");
    std::os::unix::fs::symlink("target.vdb", &link).unwrap();
    let o = nimbus(&["convert", s(&src), s(&link)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
    assert_eq!(vdb::list_grids(&target).unwrap()[0].name, "fog");

    // A FIFO: the whole file flows through it; it stays a FIFO.
    let fifo = dir.path().join("pipe.vdb");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let f2 = fifo.clone();
    let reader = std::thread::spawn(move || std::fs::read(&f2).unwrap());
    let o = nimbus(&["convert", s(&src), s(&fifo)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let bytes = reader.join().unwrap();
    assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo());
    let copy = dir.path().join("from_fifo.vdb");
    std::fs::write(&copy, &bytes).unwrap();
    assert_eq!(vdb::list_grids(&copy).unwrap()[0].name, "fog");

    // A device node (a private null device made in the temporary folder; needs root, as
    // `make test` runs): .vdb, EXR and PNG writers all write into it in place.
    let dev = dir.path().join("null");
    if !Command::new("mknod").arg(&dev).args(["c", "1", "3"]).status().unwrap().success() {
        assert_ne!(std::fs::metadata("/proc/self").unwrap().uid(), 0, "mknod failed as root");
        eprintln!("skipped the device part: mknod needs root");
        return;
    }
    let ino = std::fs::symlink_metadata(&dev).unwrap().ino();
    let o = nimbus(&["convert", s(&src), s(&dev)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = nimbus(&["render", s(&src), "-o", s(&dev), "--png", s(&dev), "--res", "8x8"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let m = std::fs::symlink_metadata(&dev).unwrap();
    assert!(m.file_type().is_char_device() && m.ino() == ino, "device replaced");
}

#[test]
fn mesh2ls_and_csg_refuse_to_write_over_an_input() {
    let dir = tempfile::tempdir().unwrap();
    let obj = dir.path().join("tri.obj");
    std::fs::write(&obj, "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n").unwrap();
    let before = std::fs::read(&obj).unwrap();
    let o = nimbus(&["mesh2ls", s(&obj), "-o", s(&obj), "--dim", "8"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("is the input file"), "{}", stderr(&o));
    assert_eq!(std::fs::read(&obj).unwrap(), before);
    let ls = dir.path().join("ls.vdb");
    let o = nimbus(&["mesh2ls", s(&obj), "-o", s(&ls), "--dim", "8"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let before = std::fs::read(&ls).unwrap();
    let link = dir.path().join("l.vdb");
    std::os::unix::fs::symlink("ls.vdb", &link).unwrap();
    let o = nimbus(&["csg", "union", s(&ls), s(&ls), "-o", s(&link)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("is the input file"), "{}", stderr(&o));
    assert_eq!(std::fs::read(&ls).unwrap(), before);
}

#[test]
fn info_counts_nan_and_inf_and_keeps_them_in_json() {
    use glam::IVec3;
    use nimbus::field::SparseField;
    use nimbus::geom::Box3i;
    use nimbus::grid::{Grid, GridClass};
    let dir = tempfile::tempdir().unwrap();
    let dw = Box3i::new(IVec3::ZERO, IVec3::splat(7));
    let mut f = SparseField::new(dw, dw, f32::NAN);
    f.set(IVec3::new(0, 0, 0), 1.0);
    f.set(IVec3::new(1, 0, 0), f32::NAN);
    f.set(IVec3::new(2, 0, 0), f32::NAN);
    f.set(IVec3::new(3, 0, 0), f32::NEG_INFINITY);
    f.set(IVec3::new(4, 0, 0), 3.0);
    let p = dir.path().join("nan.vdb");
    vdb::write_file(&p, &[Grid::float("d", GridClass::FogVolume, f)], WriteOptions::default()).unwrap();
    let o = nimbus(&["info", "--json", s(&p)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let g = &r["grids"][0];
    assert_eq!(g["active_nan"].as_u64(), Some(2));
    assert_eq!(g["active_inf"].as_u64(), Some(1));
    // The range keeps the infinity and leaves NaN out; nothing is null.
    assert_eq!(g["value_range"], serde_json::json!(["-Infinity", 3.0]));
    assert_eq!(g["background"], serde_json::json!(["NaN"]));
    let o = nimbus(&["info", s(&p)]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("2 NaN, 1 infinite"), "{text}");
}

#[test]
fn a_file_that_cannot_be_read_is_not_reported_as_missing() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    std::fs::set_permissions(dir.path(), std::fs::Permissions::from_mode(0o755)).unwrap();
    let src = fog(dir.path());
    std::fs::set_permissions(&src, std::fs::Permissions::from_mode(0o000)).unwrap();
    // Root reads anything: run nimbus as `nobody` then (setpriv, util-linux).
    let root = std::fs::metadata("/proc/self").unwrap().uid() == 0;
    let mut cmd = if root {
        let mut c = Command::new("setpriv");
        c.args(["--reuid=65534", "--regid=65534", "--clear-groups", env!("CARGO_BIN_EXE_nimbus")]);
        c
    } else {
        Command::new(env!("CARGO_BIN_EXE_nimbus"))
    };
    let o = cmd.args(["info", s(&src)]).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("fog.vdb") && e.contains("Permission denied") && !e.contains("not found"), "{e}");
    // A missing file still says so.
    let o = nimbus(&["info", s(&dir.path().join("missing.vdb"))]);
    assert!(stderr(&o).contains("not found"), "{}", stderr(&o));
}

#[test]
fn a_flipped_byte_in_a_header_length_fails_before_anything_is_allocated() {
    let dir = tempfile::tempdir().unwrap();
    let src = file_with_metadata(dir.path());
    let bytes = std::fs::read(&src).unwrap();
    // The file metadata name "creator" is stored as a 32-bit length (7) then the bytes.
    let at = bytes.windows(11).position(|w| w == b"\x07\x00\x00\x00creator").expect("length of 'creator'");
    // Run with a 2 GiB address-space limit: a 4 GB allocation would fail with "out of memory".
    for (k, byte) in [(3usize, 0xF0u8), (2, 0x10)] {
        let mut bad = bytes.clone();
        bad[at + k] = byte;
        let p = dir.path().join(format!("bad{k}.vdb"));
        std::fs::write(&p, &bad).unwrap();
        for cmd in ["info", "convert"] {
            let mut args = vec!["--as=2147483648", env!("CARGO_BIN_EXE_nimbus"), cmd, s(&p)];
            let out = dir.path().join("out.vdb");
            if cmd == "convert" {
                args.push(s(&out));
            }
            let o = Command::new("prlimit").args(&args).output().expect("prlimit (util-linux)");
            assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
            let e = stderr(&o);
            assert!(e.contains(&format!("bad{k}.vdb")) && e.contains("is corrupt") && e.contains("a metadata name needs"), "{e}");
            assert!(!out.exists());
        }
    }
    // The grid's own metadata is checked too: the length of the grid metadata name "class".
    let at = bytes.windows(9).position(|w| w == b"\x05\x00\x00\x00class").expect("length of 'class'");
    let mut bad = bytes.clone();
    bad[at + 3] = 0x7F;
    let p = dir.path().join("badgrid.vdb");
    std::fs::write(&p, &bad).unwrap();
    let o = nimbus(&["info", s(&p)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("is corrupt"), "{}", stderr(&o));
}

#[test]
fn both_mesh2ls_engines_refuse_what_would_exhaust_the_machine() {
    let dir = tempfile::tempdir().unwrap();
    let unit = dir.path().join("box.obj");
    let cube = |o: f64, far: f64| {
        let mut t = String::new();
        for k in 0..8 {
            let c = |b: usize| if k & b != 0 { 1.0 } else { 0.0 };
            let x = o + c(1);
            let z = if k == 7 { far } else { c(4) };
            t += &format!("v {x} {} {z}\n", c(2));
        }
        for f in ["1 3 4 2", "5 6 8 7", "1 2 6 5", "3 7 8 4", "1 5 7 3", "2 4 8 6"] {
            t += &format!("f {f}\n");
        }
        t
    };
    std::fs::write(&unit, cube(0.0, 1.0)).unwrap();
    let far = dir.path().join("far.obj");
    std::fs::write(&far, cube(0.0, 1e38)).unwrap();
    let out = dir.path().join("out.vdb");
    for engine in ["native", "openvdb"] {
        let cases: [(&Path, &[&str], &str); 6] = [
            (&unit, &["--voxel-size", "1e-6"], "blocks"),
            (&unit, &["--voxel-size", "1e-9"], "voxels from the origin"),
            (&unit, &["--dim", "4000000000"], "voxels from the origin"),
            (&unit, &["--voxel-size", "0.1", "--ext-band", "1e9"], "voxels from the origin"),
            (&unit, &["--voxel-size", "0.1", "--ext-band", "NaN"], "bands"),
            (&far, &["--voxel-size", "0.1"], "voxels from the origin"),
        ];
        for (mesh, extra, needle) in cases {
            let mut args = vec!["mesh2ls", s(mesh), "-o", s(&out), "--engine", engine];
            args.extend_from_slice(extra);
            let o = nimbus(&args);
            assert_eq!(o.status.code(), Some(2), "{engine} {extra:?}: {}", stderr(&o));
            assert!(stderr(&o).contains(needle) && stderr(&o).contains(mesh.file_name().unwrap().to_str().unwrap()), "{engine} {extra:?}: {}", stderr(&o));
            assert!(!out.exists(), "nothing written");
            let e = stderr(&o);
            let first = e.find(needle).unwrap();
            assert!(!e[first + 1..].contains(needle), "the error is printed once: {e}");
        }
        // A sane size still works.
        let o = nimbus(&["mesh2ls", s(&unit), "-o", s(&out), "--engine", engine, "--voxel-size", "0.1"]);
        assert!(o.status.success(), "{engine}: {}", stderr(&o));
        std::fs::remove_file(&out).unwrap();
    }
}

/// A 1e-12-sized mesh converts natively but its voxels are below what OpenVDB's transforms accept
/// ("Non-zero scale values required"): the write is refused naming the limit and a voxel size that
/// works, and nothing is written.
#[test]
fn voxels_too_small_for_openvdb_are_refused_with_the_limit_named() {
    let dir = tempfile::tempdir().unwrap();
    let tiny = dir.path().join("tiny.obj");
    let mut t = String::new();
    for k in 0..8 {
        let c = |b: usize| if k & b != 0 { 1e-12 } else { 0.0 };
        t += &format!("v {} {} {}\n", c(1), c(2), c(4));
    }
    for f in ["1 3 4 2", "5 6 8 7", "1 2 6 5", "3 7 8 4", "1 5 7 3", "2 4 8 6"] {
        t += &format!("f {f}\n");
    }
    std::fs::write(&tiny, t).unwrap();
    let out = dir.path().join("tiny.vdb");
    let o = nimbus(&["mesh2ls", s(&tiny), "-o", s(&out), "--dim", "32"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("too small for OpenVDB") && e.contains("1.45e-5"), "{e}");
    assert!(!out.exists(), "nothing written");
}

/// `info`'s report computed on OpenVDB's tree equals the one computed through native fields,
/// text and JSON (block counts and memory included).
fn assert_info_paths_agree(p: &Path) -> nimbus::info::FileReport {
    let fast = nimbus::info::describe(p).unwrap();
    let native = nimbus::info::describe_native(p).unwrap();
    assert_eq!(fast.to_text(), native.to_text(), "{}", p.display());
    assert_eq!(
        serde_json::to_string(&fast).unwrap(),
        serde_json::to_string(&native).unwrap(),
        "{}",
        p.display()
    );
    fast
}

#[test]
fn info_on_openvdb_tree_agrees_with_native_copy_with_nan_inf_voxels_and_tiles() {
    use glam::{IVec3, Vec3};
    use nimbus::field::SparseField;
    use nimbus::geom::Box3i;
    use nimbus::grid::{Grid, GridClass};
    let dir = tempfile::tempdir().unwrap();
    let dw = Box3i::new(IVec3::splat(-128), IVec3::splat(255));
    let b = |lo: IVec3, edge: i32| Box3i::new(lo, lo + IVec3::splat(edge - 1));
    // Float: voxels (NaN, ±Inf, negative), active 8³ tiles (NaN, +Inf), an inactive non-background
    // 8³ tile, an active 128³ tile, a leaf sharing its 128³ node with a tile.
    let mut f = SparseField::new(dw, dw, 0.0f32);
    f.set(IVec3::new(-3, 5, 7), -2.5);
    f.set(IVec3::new(-2, 5, 7), f32::NAN);
    f.set(IVec3::new(-1, 5, 7), f32::INFINITY);
    f.set(IVec3::new(40, -90, 3), f32::NEG_INFINITY);
    f.set(IVec3::new(41, -90, 3), 7.0);
    // One whole mask word (x = 200 of a leaf, all 64 y, z) with a NaN and an infinity in it.
    for (k, (y, z)) in (8..16).flat_map(|y| (8..16).map(move |z| (y, z))).enumerate() {
        let v = match k {
            0 => f32::NAN,
            9 => f32::INFINITY,
            _ => k as f32 - 30.0,
        };
        f.set(IVec3::new(200, y, z), v);
    }
    f.fill_box(b(IVec3::new(16, 16, 16), 8), f32::NAN, true);
    f.fill_box(b(IVec3::new(-64, 8, 0), 8), f32::INFINITY, true);
    f.fill_box(b(IVec3::new(64, 64, 64), 8), 9.0, false);
    f.fill_box(b(IVec3::new(128, 0, -128), 128), 1.5, true);
    // Vec3: a NaN component, an infinite component, a plain vector, tiles of both kinds.
    let mut v = SparseField::new(dw, dw, Vec3::ZERO);
    v.set(IVec3::new(1, 2, 3), Vec3::new(3.0, 4.0, 0.0));
    v.set(IVec3::new(2, 2, 3), Vec3::new(1.0, f32::NAN, 0.0));
    v.set(IVec3::new(3, 2, 3), Vec3::new(0.0, 0.0, f32::NEG_INFINITY));
    v.set(IVec3::new(-100, 2, 3), Vec3::new(0.1, 0.2, 0.3));
    v.fill_box(b(IVec3::new(8, 8, 8), 8), Vec3::new(f32::NAN, 0.0, 0.0), true);
    v.fill_box(b(IVec3::new(0, 128, 0), 128), Vec3::new(0.5, 0.5, 0.5), true);
    v.fill_box(b(IVec3::new(-8, -8, -8), 8), Vec3::new(1.0, 2.0, 2.0), false);
    let p = dir.path().join("tiles.vdb");
    let grids = [
        Grid::float("density", GridClass::FogVolume, f),
        Grid::vec3("vel", GridClass::Staggered, v),
    ];
    vdb::write_file(&p, &grids, WriteOptions::default()).unwrap();
    let r = assert_info_paths_agree(&p);
    // The scan's window is the native data window: leaf nodes and delivered tiles.
    for h in vdb::read_grids(&p, None).unwrap() {
        let mut want = h.leaf_bounds().unwrap();
        for t in h.tiles().unwrap() {
            want = want.union(&Box3i::new(t.origin, t.origin + IVec3::splat(t.dim - 1)));
        }
        assert_eq!(h.scan().unwrap().window, want, "{}", h.name());
    }
    let (d, vel) = (&r.grids[0], &r.grids[1]);
    // Voxels and tiles both counted; the properties the shim computes, checked by hand.
    assert_eq!((d.active_nan, d.active_inf), (2 + 512, 3 + 512));
    assert_eq!(d.value_range, Some([f32::NEG_INFINITY, f32::INFINITY]));
    assert_eq!(d.active_voxels, 5 + 64 + 2 * 512 + 128 * 128 * 128);
    assert_eq!(d.index_bbox, Some([[-64, -90, -128], [255, 127, 23]]));
    assert_eq!((d.vdb_active_tiles, d.uniform_blocks, d.chunk_tiles), (3, 3, 1));
    assert_eq!((vel.active_nan, vel.active_inf), (1 + 512, 1));
    assert_eq!(vel.value_range, Some([(0.1f32 * 0.1 + 0.2 * 0.2 + 0.3 * 0.3).sqrt(), f32::INFINITY]));
    assert_eq!(vel.active_voxels, 4 + 512 + 128 * 128 * 128);
}

#[test]
fn info_on_openvdb_tree_agrees_with_native_copy_on_openvdb_files() {
    let dir = tempfile::tempdir().unwrap();
    vdb_tool(dir.path(), &["-quiet", "-sphere", "r=3.0", "d=40", "w=3", "name=ls", "-o", "ls.vdb"]);
    assert_info_paths_agree(&dir.path().join("ls.vdb"));
    assert_info_paths_agree(&fog(dir.path()));
    let r = assert_info_paths_agree(&int_grid_file(dir.path(), "ints.vdb"));
    assert_eq!(r.skipped.len(), 1);
    let bunny = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/bunny_fog.vdb");
    assert_info_paths_agree(&bunny);
}

/// A `.vdb` file's bytes with its UUID (header bytes 21..57, random on every write) zeroed.
fn bytes_without_uuid(p: &Path) -> Vec<u8> {
    let mut b = std::fs::read(p).unwrap();
    assert!(b.len() > 57, "{} is {} bytes", p.display(), b.len());
    b[21..57].fill(0);
    b
}

/// Writes `write(path)` once with OpenVDB's serial writer and once with the shim's parallel
/// one; asserts the files are byte for byte equal (UUID aside) and returns the parallel file.
fn assert_parallel_write_identical(dir: &Path, tag: &str, write: &dyn Fn(&Path)) -> PathBuf {
    let (reference, parallel) = (dir.join(format!("{tag}_ref.vdb")), dir.join(format!("{tag}.vdb")));
    vdb::set_reference_writer(true);
    write(&reference);
    vdb::set_reference_writer(false);
    write(&parallel);
    let (a, b) = (bytes_without_uuid(&reference), bytes_without_uuid(&parallel));
    assert_eq!(a.len(), b.len(), "{tag}: file sizes differ");
    if let Some(at) = a.iter().zip(&b).position(|(x, y)| x != y) {
        panic!("{tag}: the parallel writer's file differs from OpenVDB's at byte {at}");
    }
    parallel
}

#[test]
fn parallel_writer_writes_openvdb_bytes_for_every_codec_half_type_and_class() {
    use glam::{IVec3, Vec3};
    use nimbus::field::SparseField;
    use nimbus::geom::Box3i;
    use nimbus::grid::{Grid, GridClass};
    use vdb::Compression;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // More leaves than one write batch (1024) and one read batch (2048): 24³ leaves, every
    // voxel a hashed value; a seventh of the voxels left at the background, some set to an
    // inactive non-background value and some to the negated background, so every kind of
    // active-mask record (no mask, minus background, one or two inactive values) occurs.
    let n = 192;
    let dw = Box3i::new(IVec3::ZERO, IVec3::splat(n - 1));
    let mut big = SparseField::new(dw, dw, 0.25f32);
    let hash = |x: i32, y: i32, z: i32| {
        let mut h = (x as u32).wrapping_mul(0x9E37_79B1) ^ (y as u32).wrapping_mul(0x85EB_CA77);
        h ^= (z as u32).wrapping_mul(0xC2B2_AE3D);
        h ^= h >> 15;
        h.wrapping_mul(0x2C1B_3C6D)
    };
    for z in 0..n {
        for y in 0..n {
            for x in 0..n {
                let h = hash(x, y, z);
                let p = IVec3::new(x, y, z);
                let leaf = hash(x / 8, y / 8, z / 8) % 4;
                match (leaf, h % 7) {
                    (_, 0) => {}
                    (1, 1) => big.fill_box(Box3i::new(p, p), -0.25, false),
                    (2, 1) => big.fill_box(Box3i::new(p, p), 3.0, false),
                    (3, 1 | 2) => big.fill_box(Box3i::new(p, p), if h % 2 == 0 { 3.0 } else { 7.0 }, false),
                    _ => {
                        big.set(p, (h % 1000) as f32 / 100.0 - 5.0);
                    }
                }
            }
        }
    }
    let vw = Box3i::new(IVec3::splat(-64), IVec3::splat(191));
    let mut vel = SparseField::new(vw, vw, Vec3::ZERO);
    for i in 0..4000 {
        let h = hash(i, 7, 11);
        let p = IVec3::new((h % 250) as i32 - 60, (h / 250 % 250) as i32 - 60, (h / 62500 % 250) as i32 - 60);
        vel.set(p, Vec3::new(i as f32, -(i as f32) * 0.5, 1.0 / (i + 1) as f32));
    }
    vel.fill_box(Box3i::new(IVec3::ZERO, IVec3::splat(127)), Vec3::new(0.5, 0.5, 0.5), true);
    vel.fill_box(Box3i::new(IVec3::splat(-64), IVec3::splat(-57)), Vec3::new(1.0, 2.0, 2.0), false);
    let empty = SparseField::new(dw, dw, 0.0f32);
    let native = vec![
        Grid::float("big", GridClass::FogVolume, big),
        Grid::vec3("vel", GridClass::Staggered, vel),
        Grid::float("empty", GridClass::FogVolume, empty),
    ];
    // OpenVDB's own grids: a level set (negative background inside), a fog volume with active
    // tiles, a covariant vec3s gradient, and an int32 grid passed through as an opaque handle.
    vdb_tool(d, &["-quiet", "-sphere", "r=3.0", "d=40", "w=3", "name=ls", "-o", "ls.vdb"]);
    let mut handles = vdb::read_grids(d.join("ls.vdb"), None).unwrap();
    handles.extend(vdb::read_grids(fog(d), None).unwrap());
    handles.extend(vdb::read_grids(common::gradient_file(d, "grad.vdb"), None).unwrap());
    let ints = vdb::read_grids_opaque(int_grid_file(d, "ints.vdb"), &["ints".into()]).unwrap();
    let mut sizes = Vec::new();
    for compression in [Compression::Auto, Compression::Blosc, Compression::ActiveMask, Compression::Zip, Compression::None] {
        for half in [false, true] {
            let opts = WriteOptions { compression, half };
            let tag = format!("{compression:?}_{half}");
            let nat = assert_parallel_write_identical(d, &format!("native_{tag}"), &|p| {
                vdb::write_file(p, &native, opts).unwrap()
            });
            let vdbs = assert_parallel_write_identical(d, &format!("openvdb_{tag}"), &|p| {
                let refs: Vec<&vdb::VdbGrid> = handles.iter().chain(&ints).collect();
                vdb::write_grids(p, &refs, opts).unwrap()
            });
            sizes.push(std::fs::metadata(&nat).unwrap().len());
            if half {
                continue;
            }
            // Read back (through the delayed-loading parallel read): the same grids.
            let back = vdb::read_file(&nat, None).unwrap();
            assert_eq!(back.grids.len(), native.len());
            for want in &native {
                let (g, _) = back.grids.iter().find(|(g, _)| g.name == want.name).unwrap();
                let (got, mut want) = (vdb::grid_to_raw(g).unwrap(), vdb::grid_to_raw(want).unwrap());
                // Writing a vec3 grid records its vector type ("invariant"), reading keeps it.
                want.vector_type = got.vector_type.clone();
                common::assert_same_grid(&got, &want);
            }
            let names: Vec<String> = handles.iter().map(|h| h.name().to_owned()).collect();
            let back = vdb::read_grids(&vdbs, Some(&names[..])).unwrap();
            for (g, want) in back.iter().zip(&handles) {
                assert_eq!(g.name(), want.name());
                common::assert_same_grid(&g.to_raw().unwrap(), &want.to_raw().unwrap());
            }
        }
    }
    // The codecs and half floats do change the bytes (so equal files are not a given).
    sizes.sort();
    sizes.dedup();
    assert!(sizes.len() >= 6, "file sizes {sizes:?}");
}
